"""Figures of the report (seaborn FacetGrid / matplotlib, PNG).

One colour per level of the hue axis in every figure: the hue axis is the stiffness ratio, else
the PSD, else the first other sweep axis with more than one level (never speed, which is the
x axis); numeric levels take seaborn's "viridis" palette, named levels its "colorblind"
palette, in axis order (:func:`hue_colours`; the analysis notebook uses the same rule).
Titles and labels are words with units; every text drawn is recorded for the HTML and tests.
"""

from __future__ import annotations

import functools
import json
import textwrap
from pathlib import Path

import numpy as np

from . import data as rd

DPI = 80
SPEED = "speed_kmh"
STATIC_COLOUR = "0.35"


def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


@functools.cache
def _grid_class():
    """seaborn's FacetGrid laid out once, by :func:`facet_grid`'s caller, instead of after its
    construction, after each map and around its legend: a tight layout measures every tick
    label (about 0.5 s a figure), and only the last one counts."""
    import seaborn as sns

    class Grid(sns.FacetGrid):
        deferred = True

        def tight_layout(self, *args, **kwargs):
            if not self.deferred:
                super().tight_layout(*args, **kwargs)
            return self

        def laid_out(self):
            """The figure after its one tight layout (within the legend's rect)."""
            self.deferred = False
            self.tight_layout()
            return self.figure

    return Grid


def facet_grid(data, **kwargs):
    """A seaborn FacetGrid (its arguments) whose layout waits for ``grid.laid_out()``."""
    return _grid_class()(data, **kwargs)


def hue_dim(design: rd.Design) -> str | None:
    others = [d for d in design.sweep if d != SPEED and design.sizes[d] > 1]
    for preferred in ("stiffness_ratio", "psd"):
        if preferred in others:
            return preferred
    return others[0] if others else None


def hue_colours(ds, design: rd.Design) -> dict:
    """level text -> colour of the hue axis (empty without a hue axis)."""
    import seaborn as sns
    dim = hue_dim(design)
    if dim is None:
        return {}
    levels = list(ds[dim].values)
    numeric = np.issubdtype(np.asarray(levels).dtype, np.number)
    palette = sns.color_palette("viridis" if numeric else "colorblind", len(levels))
    return {rd.level_text(v): palette[i] for i, v in enumerate(levels)}


def wheel_colours(n_wheels: int) -> list:
    """One colour per wheel (index from the front), the same in every figure: matplotlib's
    "tab10" (at least 27 CIELAB units apart, any two of its ten), "husl" beyond ten wheels."""
    import seaborn as sns
    return sns.color_palette("tab10" if n_wheels <= 10 else "husl", max(n_wheels, 2))


def legend_beside(ax, **kwargs):
    """The axes' legend right of it, where it covers no curve or peak."""
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                     **{"fontsize": 8, **kwargs})


def curve_columns(table) -> list:
    """The statistics of a convergence table (its ``column`` words, in report order) whose
    half-width is known at two or more numbers of realisations: a curve. A quantile first
    estimated at the last n has a single point, which the figure leaves out."""
    known = np.isfinite(table["half_width_percent"]) | np.isfinite(
        table["large_sample_half_width_percent"])
    sizes = table[known].groupby("column")["n"].nunique()
    return [c for c in rd.QUANTILE_COLUMNS if sizes.get(c, 0) >= 2]


def wrap(text: str, width: int = 60) -> str:
    return "\n".join(textwrap.wrap(text, width)) or text


class Figures:
    """Saves figures into a directory and records their texts (title, labels, legends)."""

    on_save = None   # on_save(filename), when set: told as each figure is written (progress)

    def __init__(self, outdir: Path, ds, design: rd.Design):
        self.outdir = Path(outdir)
        self.ds = ds
        self.design = design
        self.hue = hue_dim(design)
        self.colours = hue_colours(ds, design)
        self.hue_label = rd.axis_label(ds, self.hue) if self.hue else None
        self.records = []

    # -- helpers ------------------------------------------------------------------------------
    def save(self, fig, filename: str, title: str, caption: str) -> dict:
        """Save ``fig`` with ``title`` drawn above it (what it shows, short, so the PNG stands on
        its own) and record ``caption`` (how to read it: what the lines, bands and marks are),
        which the page prints under the figure instead of repeating the title."""
        lines = wrap(title, 110)
        height = fig.get_size_inches()[1]
        fig.suptitle(lines, y=1.0 + (0.12 + 0.2 * lines.count("\n")) / height, va="bottom",
                     fontsize=11)
        texts = [title]
        for ax in fig.axes:
            texts += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
            legend = ax.get_legend()
            if legend is not None:
                texts.append(legend.get_title().get_text())
        for legend in fig.legends:
            texts.append(legend.get_title().get_text())
        fig.savefig(self.outdir / filename, dpi=DPI, bbox_inches="tight")
        pyplot().close(fig)
        if self.on_save is not None:
            self.on_save(filename)
        record = {"file": filename, "title": title, "caption": caption,
                  "texts": [t for t in texts if t]}
        self.records.append(record)
        return record

    def write_index(self) -> str:
        (self.outdir / "figures.json").write_text(json.dumps(self.records, indent=1),
                                                  encoding="utf-8")
        return "figures.json"

    def facet_columns(self, frame, exclude=()) -> list:
        """Dims of a tidy table shown as facets (not speed, not the hue axis)."""
        dims = [d for d in self.design.sweep if d != SPEED and d != self.hue and d in frame]
        extra = [c for c in frame.columns if c in ("wheel", "rail") or (
            c in self.ds.dims and c not in self.design.sweep and c not in rd.REPLICATION_DIMS)]
        return [d for d in dims + extra if d not in exclude and frame[d].nunique() > 1]

    def with_labels(self, frame, exclude=()):
        """A copy with 'hue' (level text) and 'facet' (words; not the dims ``exclude``) columns."""
        frame = frame.copy()
        frame["hue"] = frame[self.hue].map(rd.level_text) if self.hue else "all"
        facets = self.facet_columns(frame, exclude)
        if facets:
            frame["facet"] = frame.apply(lambda r: ", ".join(
                f"{self._dim_words(d)} {rd.level_text(r[d])}" for d in facets), axis=1)
        else:
            frame["facet"] = ""
        return frame

    def _dim_words(self, dim: str) -> str:
        if dim in ("wheel",):
            return "wheel"
        return rd.axis_label(self.ds, dim).split(" [")[0]

    def _palette(self, frame):
        if not self.hue:
            return {"all": "C0"}
        return {k: v for k, v in self.colours.items() if k in set(frame["hue"])}

    def _legend(self, grid):
        """The hue levels' legend right of the panels, where it covers no curve; the saved
        figure's tight bounding box takes it in (seaborn's add_legend draws the whole figure
        twice to make room for it: a quarter of the report's time)."""
        if self.hue:
            from matplotlib.lines import Line2D
            handles = [Line2D([], [], color=self.colours[name], marker="o", ms=3.5, label=name)
                       for name in grid.hue_names if name in self.colours]
            grid.figure.legend(handles=handles, title=wrap(self.hue_label, 28),
                               loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)

    # -- figures ------------------------------------------------------------------------------
    def envelope(self, table, output: rd.Output, confidence: float, filename: str) -> dict:
        plt = pyplot()
        frame = self.with_labels(table)
        # a statistic the realisations cannot estimate anywhere gets no empty panel (the
        # section says once which statistics need more realisations)
        order = [s for s in dict.fromkeys(frame["statistic"])
                 if np.isfinite(frame.loc[frame["statistic"] == s, "estimate"]).any()]
        frame = frame[frame["statistic"].isin(order)]
        grid = facet_grid(frame, row="facet" if frame["facet"].nunique() > 1 else None,
                             col="statistic", col_order=order, hue="hue",
                             palette=self._palette(frame), height=2.9, aspect=1.25,
                             sharey=False, margin_titles=True)
        xs = SPEED in frame

        def draw(data, color=None, label=None, **kwargs):
            ax = plt.gca()
            data = data.sort_values(SPEED) if xs else data
            x = data[SPEED] if xs else np.arange(len(data))
            both = np.isfinite(data["lower"]) & np.isfinite(data["upper"])
            ax.fill_between(x, data["lower"].where(both), data["upper"].where(both),
                            color=color, alpha=0.2, lw=0)
            lone = np.isfinite(data["lower"]) & ~both & np.isfinite(data["estimate"])
            if lone.any():
                ax.plot(x, data["lower"].where(lone), ls=":", color=color, lw=1.2)
            ax.plot(x, data["estimate"], marker="o", ms=3.5, color=color, label=label)
            if data["estimate"].isna().all() and len(data):
                note = data["note"].iloc[0]
                ax.text(0.5, 0.5, note, transform=ax.transAxes, ha="center", va="center",
                        fontsize=9, color="0.3", wrap=True)
                ax.set_yticks([])

        grid.map_dataframe(draw)
        self._legend(grid)
        grid.set_titles(row_template="{row_name}", col_template="{col_name}")
        grid.set_axis_labels("speed [km/h]" if xs else "", wrap(output.label, 34))
        title = f"{output.title} [{output.shown}] vs speed: quantiles over the realisations"
        caption = (f"Each panel one statistic over the realisations of a grid cell (lines and "
                   f"dots); shaded: its {confidence:.0%} distribution-free interval, dotted: "
                   f"the lower bound alone where the realisations bound only that side"
                   + (f"; one colour per {self.hue_label}" if self.hue else "") + ".")
        return self.save(grid.laid_out(), filename, title, caption)

    def values_axis(self) -> str:
        """The x axis of the deterministic values: the speed, or where the study has one speed
        the numeric sweep axis of the most levels (not the hue's while another has levels),
        so that a one-speed grid is drawn against what it varies."""
        if self.design.sizes.get(SPEED, 1) > 1:
            return SPEED
        numeric = [d for d in self.design.sweep if d != SPEED and self.design.sizes[d] > 1
                   and np.issubdtype(np.asarray(self.design.levels[d]).dtype, np.number)]
        others = [d for d in numeric if d != self.hue] or numeric
        return max(others, key=lambda d: self.design.sizes[d]) if others else SPEED

    def values(self, table, output: rd.Output, filename: str) -> dict:
        import seaborn as sns
        x = self.values_axis()
        frame = self.with_labels(table, exclude=(x,))
        xs = x in frame and frame[x].nunique() > 1
        grid = facet_grid(frame, col="facet" if frame["facet"].nunique() > 1 else None,
                             col_wrap=3 if frame["facet"].nunique() > 3 else None, hue="hue",
                             palette=self._palette(frame), height=3.2, aspect=1.35,
                             sharey=False)
        if xs:
            grid.map_dataframe(sns.lineplot, x=x, y="value", marker="o",
                               estimator=None)
        else:
            grid.map_dataframe(sns.scatterplot, x=x, y="value")
        self._legend(grid)
        grid.set_titles(col_template="{col_name}")
        label = rd.axis_label(self.ds, x)
        grid.set_axis_labels(label, wrap(output.label, 38))
        return self.save(grid.laid_out(), filename,
                         f"{output.title} [{output.shown}] vs {label.split(' [')[0]}",
                         "One run per grid point"
                         + (f", one colour per {self.hue_label}" if self.hue else "") + ".")

    def convergence(self, table, outputs: list, target: float, confidence: float,
                    filename: str) -> dict:
        frame = self.with_labels(table)
        frame["curve"] = frame.apply(lambda r: " ".join(
            rd.level_text(r[d]) for d in self.design.sweep if d in r), axis=1)
        columns = curve_columns(frame)
        frame = frame[frame["column"].isin(columns)]
        quantities = [o.title for o in outputs]
        if len(columns) == 1:   # one statistic: the outputs' panels two abreast, not stacked
            grid = facet_grid(frame, col="quantity", col_order=quantities,
                              col_wrap=min(2, len(quantities)), hue="hue",
                              palette=self._palette(frame), height=2.6, aspect=1.5,
                              sharey=False)
        else:
            grid = facet_grid(frame, row="quantity", col="column", col_order=columns,
                              hue="hue", palette=self._palette(frame), height=2.4, aspect=1.6,
                              sharey=False, row_order=quantities, margin_titles=True)

        def draw(data, color=None, label=None, **kwargs):
            ax = pyplot().gca()
            for k, (_, curve) in enumerate(data.groupby("curve", sort=False)):
                curve = curve.sort_values("n")
                free = curve["half_width_percent"]
                ax.plot(curve["n"], free, marker=".", lw=0.9, color=color,
                        label=label if k == 0 else None)
                large = curve["large_sample_half_width_percent"].where(free.isna())
                ax.plot(curve["n"], large, ls="--", marker="x", ms=4, lw=0.8, color=color)

        grid.map_dataframe(draw)
        for ax in grid.axes.flat:
            ax.axhline(100 * target, color=STATIC_COLOUR, ls="-", lw=1.2, alpha=0.6)
            ax.set_ylim(bottom=0)
        self._legend(grid)
        grid.set_titles(row_template="{row_name}", col_template="{col_name}", size=9)
        grid.set_axis_labels("realisations", "half-width [%]")
        which = (f"the {columns[0].split(' (')[0]}" if len(columns) == 1 else "each quantile")
        title = (f"Monte-Carlo convergence: half-width of the {confidence:.0%} interval of "
                 f"{which} vs the number of realisations")
        caption = (f"Half-width in % of the quantile's estimate, one line per grid cell (every "
                   f"speed); solid: the distribution-free interval, dashed: the large-sample "
                   f"estimate where n cannot bound it yet; grey: the +-{100 * target:g} % "
                   f"target.")
        return self.save(grid.laid_out(), filename, title, caption)

    def anova(self, frame, filename: str) -> dict:
        import seaborn as sns
        plt = pyplot()
        pivot = frame.pivot(index="quantity", columns="source", values="share")
        sources = [s for s in dict.fromkeys(frame["source"]) if s in pivot.columns]
        pivot = pivot.loc[list(dict.fromkeys(frame["quantity"])), sources]
        fig, ax = plt.subplots(figsize=(2.0 + 1.6 * len(sources), 0.9 + 0.42 * len(pivot)))
        sns.heatmap(pivot * 100, annot=True, fmt=".0f", vmin=0, vmax=100, cmap="viridis",
                    ax=ax, cbar_kws={"label": "share of the variance [%]"})
        ax.set_xlabel("source of variation")
        ax.set_ylabel("output")
        ax.set_xticklabels([wrap(t.get_text(), 18) for t in ax.get_xticklabels()], rotation=0)
        return self.save(fig, filename, "Main effects: share of each output's variance [%]",
                         "The share explained by each swept axis alone (main-effects ANOVA of "
                         "the full factorial); 'interactions and scatter' is what the main "
                         "effects leave.")

    def sobol(self, frame, filename: str) -> dict:
        import seaborn as sns
        plt = pyplot()
        frame, cols = self._parameter_frame(frame)
        long = frame.melt(id_vars=["quantity", "cell", "parameter words"],
                          value_vars=["S1", "ST"], var_name="index", value_name="value")
        long["conf"] = frame.melt(id_vars=["quantity"], value_vars=["S1_conf", "ST_conf"])[
            "value"].values
        long["index"] = long["index"].map({"S1": "first order S1", "ST": "total ST"})
        grid = facet_grid(long, row="quantity", col="cell" if cols else None, height=2.4,
                             aspect=1.6, sharey=False)
        colours = dict(zip(["first order S1", "total ST"], sns.color_palette("dark", 2)))

        def bars(data, **kwargs):
            ax = plt.gca()
            params = list(dict.fromkeys(data["parameter words"]))
            x = np.arange(len(params))
            for idx, offset in (("first order S1", -0.2), ("total ST", 0.2)):
                part = data[data["index"] == idx].set_index("parameter words").reindex(params)
                ax.bar(x + offset, part["value"], 0.4, yerr=part["conf"], capsize=2,
                       color=colours[idx], label=idx)
            ax.set_xticks(x, [wrap(p, 14) for p in params], rotation=60, fontsize=7)
            ax.axhline(0, color="0.5", lw=0.6)

        grid.map_dataframe(bars)
        grid.add_legend(title="Sobol index")
        grid.set_titles(template="{row_name}: {col_name}" if cols else "{row_name}", size=9)
        grid.set_axis_labels("uncertain parameter", "index [-]")
        return self.save(grid.laid_out(), filename, "Sobol indices per output and speed",
                         "First-order (S1) and total (ST) indices of each uncertain parameter "
                         "with their 95 % bootstrap intervals (error bars).")

    def morris(self, frame, filename: str) -> dict:
        """Morris' plot per output and speed: each uncertain parameter at (mu*, sigma), mu*'s
        bootstrap interval as a horizontal bar, one colour per parameter (the legend right of
        the panels)."""
        plt = pyplot()
        frame, cols = self._parameter_frame(frame)
        frame["quantity"] = frame["quantity"] + " [" + frame["units"] + "]"
        grid = facet_grid(frame, row="quantity", col="cell" if cols else None, height=2.6,
                          aspect=1.4, sharex=False, sharey=False)
        names = list(dict.fromkeys(frame["parameter words"]))
        colours = dict(zip(names, wheel_colours(len(names))))

        def draw(data, **kwargs):
            ax = plt.gca()
            for _, row in data.iterrows():
                ax.errorbar(row["mu_star"], row["sigma"], xerr=row["mu_star_conf"], fmt="o",
                            ms=4.5, capsize=2, color=colours[row["parameter words"]])
            ax.set_xlim(left=0)
            ax.set_ylim(bottom=0)

        grid.map_dataframe(draw)
        from matplotlib.lines import Line2D
        grid.figure.legend(handles=[Line2D([], [], color=colours[n], marker="o", ls="", ms=4.5,
                                           label=wrap(n, 24)) for n in names],
                           title="uncertain parameter", loc="center left",
                           bbox_to_anchor=(1.0, 0.5), frameon=False)
        grid.set_titles(template="{row_name}: {col_name}" if cols else "{row_name}", size=9)
        grid.set_axis_labels("mu* (mean |elementary effect|)", "sigma")
        return self.save(grid.laid_out(), filename, "Morris screening per output and speed",
                         "Each uncertain parameter at its mean absolute elementary effect mu* "
                         "(the output's change for a move across the parameter's range; bar: "
                         "95 % bootstrap interval) and the effects' standard deviation sigma "
                         "(large: nonlinear or interacting), one colour per parameter. "
                         "Parameters near the origin can be fixed.")

    def _parameter_frame(self, frame):
        """(a copy of a per-parameter table with the parameter in words and the grid cell of
        each row in words, the sweep dims it has) for the Morris and Latin panels."""
        frame = frame.copy()
        frame["parameter words"] = frame["parameter"].map(rd.words)
        cols = [d for d in self.design.sweep if d in frame]
        frame["cell"] = frame.apply(lambda r: rd.point_words(self.ds, {d: r[d] for d in cols}),
                                    axis=1) if cols else ""
        return frame, cols

    def latin(self, frame, filename: str) -> dict:
        """Spearman's rank correlation of each uncertain parameter with each output (a bar per
        parameter, one colour per parameter), per output and speed."""
        plt = pyplot()
        frame, cols = self._parameter_frame(frame)
        grid = facet_grid(frame, row="quantity", col="cell" if cols else None, height=1.6,
                          aspect=2.6, sharex=True, sharey=True)
        names = list(dict.fromkeys(frame["parameter words"]))
        colours = wheel_colours(len(names))

        def bars(data, **kwargs):
            ax = plt.gca()
            part = data.set_index("parameter words").reindex(names)
            ax.barh(np.arange(len(names)), part["spearman"], color=colours[:len(names)])
            ax.set_yticks(np.arange(len(names)), [wrap(n, 22) for n in names], fontsize=7)
            ax.axvline(0, color="0.5", lw=0.6)
            ax.set_xlim(-1, 1)

        grid.map_dataframe(bars)
        grid.set_titles(template="{row_name}: {col_name}" if cols else "{row_name}", size=9)
        grid.set_axis_labels("Spearman rank correlation", "")
        return self.save(grid.laid_out(), filename,
                         "Rank correlation of each uncertain parameter with each output",
                         "Spearman's rank correlation between a parameter's sampled values "
                         "and the output (mean over the realisations at each Latin hypercube "
                         "sample): +1 the output grows with the parameter, 0 no monotone "
                         "effect.")

    def contact_loss(self, table, confidence: float, filename: str) -> dict:
        plt = pyplot()
        frame = self.with_labels(table)
        grid = facet_grid(frame, col="facet" if frame["facet"].nunique() > 1 else None,
                             hue="hue", palette=self._palette(frame), height=3.0, aspect=1.4)

        levels = list(self._palette(frame))
        span = float(np.ptp(frame[SPEED])) or 1.0

        def draw(data, color=None, label=None, **kwargs):
            data = data.sort_values(SPEED)
            ax = plt.gca()
            k = levels.index(label) if label in levels else 0
            dodge = (k - (len(levels) - 1) / 2) * 0.012 * span     # bars side by side
            ax.errorbar(data[SPEED] + dodge, 100 * data["probability"],
                        yerr=[100 * (data["probability"] - data["lower"]),
                              100 * (data["upper"] - data["probability"])],
                        marker="o", ms=4, capsize=3, color=color, label=label)

        grid.map_dataframe(draw)
        self._legend(grid)
        grid.set_titles(col_template="{col_name}")
        grid.set_axis_labels("speed [km/h]", "runs with loss of contact [%]")
        return self.save(grid.laid_out(), filename, "Probability of loss of wheel-rail contact "
                                                    "per run vs speed",
                         f"Fraction of the runs of each grid cell that lost contact on any "
                         f"wheel, with its {confidence:.0%} Clopper-Pearson interval (error "
                         f"bars).")

    def history(self, runs: list, quantity: str, units: str, window: tuple, sleepers,
                static_kn, filename: str) -> dict:
        """runs: [(label, position [m] (time, wheel), values (time, wheel))]."""
        plt = pyplot()
        fig, axes = plt.subplots(len(runs), 1, figsize=(11, 3.2 * len(runs)), sharex=True,
                                 squeeze=False)
        colours = wheel_colours(runs[0][2].shape[1])
        for ax, (label, position, data) in zip(axes[:, 0], runs):
            ax.axvspan(*window, color="0.92", zorder=0, label="evaluation window")
            for w in range(data.shape[1]):
                ax.plot(position[:, w], data[:, w], lw=0.8, color=colours[w],
                        label=f"wheel {w}")
            if static_kn is not None:
                ax.axhline(static_kn, color=STATIC_COLOUR, ls="--", lw=0.9,
                           label="static wheel load")
            finite = np.isfinite(data)
            if finite.any():
                low = np.nanmin(data)
                ax.plot(sleepers, np.full(len(sleepers), low), "|", color="0.45", ms=6,
                        label="sleepers")
            ax.set_title(wrap(label, 120), fontsize=9)
            ax.set_ylabel(wrap(f"{quantity} [{units}]", 24))
        axes[-1, 0].set_xlabel("position of the wheel along the track [m]")
        lo, hi = window
        axes[-1, 0].set_xlim(lo - 0.25 * (hi - lo), hi + 0.05 * (hi - lo))
        legend_beside(axes[0, 0])
        return self.save(fig, filename, f"{quantity[0].upper() + quantity[1:]} [{units}] of "
                                        f"the worst and the median run vs position along the "
                                        f"track",
                         "Each wheel against its own position along the track; shaded: the "
                         "evaluation window (statistics are taken there only); ticks: the "
                         "sleepers" + ("; dashed: the static wheel load" if static_kn is not None
                                       else "") + ".")
