"""Tests of railsweep.pipeline.report.write: statistics against closed forms, the sections each kind
of study gets (synthetic stores written by the store module), every output shown in words,
the quantile-shown rule, links, an incomplete store, a tiny real study and the notebook."""

import json
import math
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from scipy import stats

from railsweep.pipeline import store
from railsweep.pipeline.report import write as report
from railsweep.pipeline.report import data as report_data
from railsweep.pipeline.report import psd as report_psd
from railsweep.pipeline import statistics as report_stats
from railsweep.pipeline.space import RunSpace
from railsweep.pipeline.study import parse_study
from two_rail_studies import two_rail_study

REPO = Path(__file__).resolve().parents[1]

STUDY_TOML = """
[study]
name = "{name}"
description = "synthetic {name} study"

[model]
evaluation_length = 3.0
run_in = 2.0
boundary = 2.0

[model.track]
preset = "ballasted_uic60"

[model.vehicle]
preset = "quarter_bogie"

[axes]
{axes}

[monte_carlo]
realisations = {realisations}
seed = 7
psd = "{psd}"
band_m = [3.0, 25.0]

{extra}

[outputs]
store = "{store}"

[execution]
batch_size = {batch_size}
workers = 1
"""

RATIO_AXIS = """
[axes.stiffness_ratio]
values = [0.5, 1.0, 2.0]
layers = ["ballast_stiffness", "subgrade_stiffness"]
"""

SOBOL_EXTRA = """
[sensitivity]
method = "sobol"
n = 32
second_order = false
seed = 5

[sensitivity.parameters."track.pad_stiffness"]
distribution = "uniform"
lower = 6e7
upper = 2e8

[sensitivity.parameters."track.ballast_stiffness"]
distribution = "uniform"
lower = 5e7
upper = 2e8
"""

EXPONENTIAL_SCALE = 0.1   # synthetic DAF = 1 + Exponential(scale) (+ an axis effect)


def _write_synthetic(path: Path, name: str, axes: str, realisations: int, psd="german_low",
                     extra="", batch_size=100000, skip_batches=(), daf=None, loss=None,
                     seed=12345, flags=None):
    """A store made by the store module (template + region writes) with random summaries;
    ``daf(point_arrays, rng, block) -> array`` may set the DAF; returns (path, space)."""
    text = STUDY_TOML.format(name=name, axes=axes, realisations=realisations, psd=psd,
                             extra=extra, store=path.as_posix(), batch_size=batch_size)
    space = RunSpace(parse_study(tomllib.loads(text)))
    store.create(path, space)
    rng = np.random.default_rng(seed)
    ds = xr.open_zarr(path)
    n_wheels = ds.sizes["wheel"]
    for batch in range(space.n_batches):
        if batch in skip_batches:
            continue
        region = space.batch_region(batch)
        block = tuple(s.stop - s.start for s in region.values())
        coords = {d: ds[d].values[region[d]] for d in region}
        values = {n: rng.uniform(0.5, 1.5, block) for n in store.SCALAR_SUMMARIES}
        values["max_pad_force"] = rng.uniform(5e4, 9e4, block)
        values["max_ballast_force"] = rng.uniform(3e4, 6e4, block)
        values["min_contact_force"] = rng.uniform(2e4, 4e4, block)
        values["max_sleeper_displacement"] = rng.uniform(5e-4, 1e-3, block)
        values["dynamic_amplification"] = (1.0 + rng.exponential(EXPONENTIAL_SCALE, block)
                                           if daf is None else daf(coords, rng, block))
        values["contact_loss_time"] = (np.zeros(block) if loss is None
                                       else loss(coords, rng, block))
        for wheel_name in store.WHEEL_SUMMARIES:
            values[wheel_name] = rng.uniform(0.5, 1.5, block + (n_wheels,))
        values["dynamic_amplification_per_wheel"] = np.repeat(
            values["dynamic_amplification"][..., None], n_wheels, -1)
        values["static_wheel_load"] = np.full(block + (n_wheels,), 60e3)
        values["max_contact_force_per_wheel"] = (values["dynamic_amplification_per_wheel"]
                                                 * values["static_wheel_load"])
        values["max_contact_force"] = values["dynamic_amplification"] * 60e3
        values["status"] = np.zeros(block, dtype="int8")
        if flags is not None:
            values["run_warnings"] = flags(block)
        store.write_batch(path, space, batch, values)
    return path, space


def _sections(page: str) -> set:
    return set(re.findall(r'<section id="([^"]+)"', page))


FIGURES = {}   # report directory -> {PNG name: figure_geometry of the figure saved there}


def figure_geometry(fig) -> dict:
    """What the figure tests check of a figure as it was saved, in display pixels: the legends'
    boxes, every plotted point inside its axes (with each line's maximum), every drawn text's
    box, and each axes' count of finite plotted points and its notes."""
    from matplotlib.text import Text
    fig.canvas.draw()   # at the figure's own dpi: axis labels are placed in pixels when drawn
    renderer = fig.canvas.get_renderer()
    legends = [legend for legend in fig.legends] + [ax.get_legend() for ax in fig.axes
                                                    if ax.get_legend() is not None]
    points, peaks, panels = [], [], []
    for ax in fig.axes:
        box = ax.get_window_extent(renderer)
        finite_count, xs = 0, set()
        for line in ax.get_lines():
            xy = np.asarray(line.get_xydata(), float)
            xy = xy[np.isfinite(xy).all(axis=1)] if xy.size else xy.reshape(0, 2)
            if not len(xy):
                continue
            shown = line.get_transform().transform(xy)
            inside = ((shown[:, 0] >= box.x0 - 0.5) & (shown[:, 0] <= box.x1 + 0.5)
                      & (shown[:, 1] >= box.y0 - 0.5) & (shown[:, 1] <= box.y1 + 0.5))
            if line.get_transform() is ax.transData:   # data, not a reference line
                finite_count += int(inside.sum())
                xs |= set(np.round(xy[inside, 0], 9))
            points += [tuple(p) for p in shown[inside]]
            if inside.any():
                peaks.append(tuple(shown[inside][np.argmax(xy[inside, 1])]))
        for collection in ax.collections:
            offsets = np.asarray(collection.get_offsets(), float)
            if offsets.size and collection.get_offset_transform() is not None:
                offsets = offsets[np.isfinite(offsets).all(axis=1)]
                points += [tuple(p) for p in collection.get_offset_transform().transform(offsets)]
        panels.append({"finite_points": finite_count, "distinct_x": len(xs),
                       "notes": [t.get_text() for t in ax.texts],
                       "title": ax.get_title()})
    texts = []
    candidates = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    for ax in fig.axes:   # tick labels only where a tick is drawn (inside the view)
        shown_ticks = set()
        for axis in (ax.xaxis, ax.yaxis):
            low, high = sorted(axis.get_view_interval())
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not (low - 1e-9 * abs(high) <= tick.get_loc() <= high + 1e-9 * abs(high)):
                    shown_ticks |= {id(tick.label1), id(tick.label2)}
        candidates = [t for t in candidates if id(t) not in shown_ticks]
    for text in candidates:
        extent = text.get_window_extent(renderer)
        if extent.width > 0 and extent.height > 0:
            texts.append((text.get_text(), (extent.x0, extent.y0, extent.x1, extent.y1)))
    return {"size": tuple(fig.get_size_inches() * fig.dpi),
            "legends": [tuple(lg.get_window_extent(renderer).extents) for lg in legends],
            "points": points, "peaks": peaks, "panels": panels, "texts": texts,
            "suptitle": fig._suptitle.get_text() if fig._suptitle is not None else ""}


def _measuring_savefig(into: dict):
    """matplotlib's Figure.savefig, recording :func:`figure_geometry` by file name after it."""
    from matplotlib.figure import Figure
    original = Figure.savefig

    def savefig(self, fname, *args, **kwargs):
        result = original(self, fname, *args, **kwargs)
        into[Path(str(fname)).name] = figure_geometry(self)
        return result
    return savefig


def _report(path: Path, out: Path) -> str:
    """Write the report with every warning recorded (fails on any warning) and the geometry of
    each figure in FIGURES[out]."""
    from matplotlib.figure import Figure
    geometry = FIGURES.setdefault(Path(out), {})
    with warnings.catch_warnings(record=True) as caught, pytest.MonkeyPatch.context() as patch:
        warnings.simplefilter("always")
        patch.setattr(Figure, "savefig", _measuring_savefig(geometry))
        assert report.main(str(path), str(out)) == 0
    assert not caught, [f"{w.category.__name__}: {w.message}" for w in caught]
    return (out / "index.html").read_text()


ALWAYS = {"header", "outputs", "contact-loss", "histories"}


@pytest.fixture(scope="module")
def random_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("random")
    path, _ = _write_synthetic(root / "random.zarr", "random", "speed_kmh = [100, 200]", 20)
    out = root / "report"
    return path, out, _report(path, out)


@pytest.fixture(scope="module")
def deterministic_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("deterministic")
    path, _ = _write_synthetic(root / "det.zarr", "det",
                               'speed_kmh = [60, 120, 180]\n"model.contact" = ["hertz", '
                               '"adaptive"]', 1, psd="none")
    out = root / "report"
    return path, out, _report(path, out)


def _additive_daf(coords, rng, block):
    speed = coords["speed_kmh"][:, None, None]
    ratio = coords["stiffness_ratio"][None, :, None]
    return 1.0 + 1e-3 * speed + 0.1 * ratio + rng.normal(0, 0.01, block)


@pytest.fixture(scope="module")
def grid_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("grid")
    path, _ = _write_synthetic(root / "grid.zarr", "grid", "speed_kmh = [100, 200, 300]\n"
                               + RATIO_AXIS, 6, daf=_additive_daf)
    out = root / "report"
    return path, out, _report(path, out)


@pytest.fixture(scope="module")
def sobol_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("sobol")
    path, _ = _write_synthetic(root / "sobol.zarr", "sobol", "speed_kmh = [200]", 2,
                               extra=SOBOL_EXTRA)
    out = root / "report"
    return path, out, _report(path, out)


MORRIS_EXTRA = SOBOL_EXTRA.replace('method = "sobol"\nn = 32\nsecond_order = false',
                                  'method = "morris"\nn = 6')
MORRIS_DAF_SLOPE = 3e-9   # synthetic DAF = 1 + slope x pad stiffness [1 / (N/m)]


@pytest.fixture(scope="module")
def morris_report(tmp_path_factory):
    """A Morris store whose DAF is 1 + MORRIS_DAF_SLOPE x pad stiffness (ballast stiffness
    without effect), in every realisation."""
    root = tmp_path_factory.mktemp("morris")
    text = STUDY_TOML.format(name="morris", axes="speed_kmh = [200]", realisations=2,
                             psd="german_low", extra=MORRIS_EXTRA,
                             store=(root / "morris.zarr").as_posix(), batch_size=100000)
    pad = RunSpace(parse_study(tomllib.loads(text))).dims[1].extra["track.pad_stiffness"][0]

    def daf(coords, rng, block):
        return np.broadcast_to((1.0 + MORRIS_DAF_SLOPE * pad[coords["sample"]])[None, :, None],
                               block).copy()

    path, _ = _write_synthetic(root / "morris.zarr", "morris", "speed_kmh = [200]", 2,
                               extra=MORRIS_EXTRA, daf=daf)
    out = root / "report"
    return path, out, _report(path, out)


LATIN_EXTRA = SOBOL_EXTRA.replace('method = "sobol"\nn = 32\nsecond_order = false',
                                 'method = "latin"\nn = 16').replace(
    'distribution = "uniform"\nlower = 5e7\nupper = 2e8',
    'distribution = "lognormal"\nlog_mean = 18.42\nlog_std = 0.3')


@pytest.fixture(scope="module")
def latin_report(tmp_path_factory):
    """A Latin hypercube store whose DAF grows with the pad stiffness (the same in every
    realisation), the ballast stiffness (lognormal) without effect."""
    root = tmp_path_factory.mktemp("latin")
    text = STUDY_TOML.format(name="latin", axes="speed_kmh = [200]", realisations=2,
                             psd="german_low", extra=LATIN_EXTRA,
                             store=(root / "latin.zarr").as_posix(), batch_size=100000)
    pad = RunSpace(parse_study(tomllib.loads(text))).dims[1].extra["track.pad_stiffness"][0]

    def daf(coords, rng, block):
        return np.broadcast_to((1.0 + MORRIS_DAF_SLOPE * pad[coords["sample"]])[None, :, None],
                               block).copy()

    path, _ = _write_synthetic(root / "latin.zarr", "latin", "speed_kmh = [200]", 2,
                               extra=LATIN_EXTRA, daf=daf)
    out = root / "report"
    return path, out, _report(path, out)


KINDS = ["random_report", "deterministic_report", "grid_report", "sobol_report",
         "morris_report", "latin_report"]


def test_latin_study__one_sample_in_each_equal_probability_stratum_of_every_parameter():
    text = STUDY_TOML.format(name="l", axes="speed_kmh = [200]", realisations=1, psd="none",
                             extra=LATIN_EXTRA, store="l.zarr", batch_size=1)
    space = RunSpace(parse_study(tomllib.loads(text)))
    extra = space.dims[1].extra
    pad, ballast = extra["track.pad_stiffness"][0], extra["track.ballast_stiffness"][0]
    assert pad.size == ballast.size == 16
    probabilities = {"pad": (pad - 6e7) / 1.4e8,
                     "ballast": stats.norm.cdf((np.log(ballast) - 18.42) / 0.3)}
    for name, p in probabilities.items():
        assert sorted(np.floor(p * 16).astype(int)) == list(range(16)), name
    again = RunSpace(parse_study(tomllib.loads(text))).dims[1].extra
    np.testing.assert_array_equal(again["track.pad_stiffness"][0], pad)   # seeded


def test_latin_study__quantiles_over_the_runs_and_rank_correlations(latin_report):
    """The DAF is monotone in the pad stiffness: Spearman's rho 1; the median and P95 over
    the 16 x 2 runs are numpy's, computed here from the store."""
    path, out, page = latin_report
    assert _sections(page) == ALWAYS | {"latin", "irregularity"}
    assert "Latin hypercube uncertainty study" in page
    correlations = pd.read_csv(out / "latin_correlations.csv")
    daf = correlations[correlations["output"] == "dynamic_amplification"].set_index(
        "parameter")
    assert daf.loc["track.pad_stiffness", "spearman"] == pytest.approx(1.0)
    assert abs(daf.loc["track.ballast_stiffness", "spearman"]) < 0.9
    quantiles = pd.read_csv(out / "latin_quantiles.csv").set_index("output")
    values = xr.open_zarr(path)["dynamic_amplification"].values.reshape(-1)
    assert quantiles.loc["dynamic_amplification", "median"] == pytest.approx(
        np.median(values))
    assert quantiles.loc["dynamic_amplification", "P95"] == pytest.approx(
        np.quantile(values, 0.95))
    assert quantiles.loc["dynamic_amplification", "runs"] == 32


def test_morris_study__trajectories_of_d_plus_1_points_on_the_parameters_bounds():
    """n = 6 trajectories of (2 + 1) points; each step moves one parameter by 2/3 of its range
    (4 levels), the values on the 4-level grid within the uniform bounds."""
    text = STUDY_TOML.format(name="m", axes="speed_kmh = [200]", realisations=1, psd="none",
                             extra=MORRIS_EXTRA, store="m.zarr", batch_size=1)
    space = RunSpace(parse_study(tomllib.loads(text)))
    extra = space.dims[1].extra
    pad = extra["track.pad_stiffness"][0].reshape(6, 3)
    ballast = extra["track.ballast_stiffness"][0].reshape(6, 3)
    for values, (low, high) in ((pad, (6e7, 2e8)), (ballast, (5e7, 2e8))):
        levels = (values - low) / (high - low)
        np.testing.assert_allclose(levels * 3, np.round(levels * 3), atol=1e-9)
    steps = np.stack([np.diff(pad, axis=1) / 1.4e8, np.diff(ballast, axis=1) / 1.5e8])
    moved = np.abs(steps) > 1e-12
    assert (moved.sum(axis=0) == 1).all()        # one parameter per step
    np.testing.assert_allclose(np.abs(steps[moved]), 2 / 3)


def test_morris_study__mu_star_of_a_linear_output_is_slope_times_range(morris_report):
    """DAF = 1 + a x pad: every elementary effect of the pad is a (upper - lower), of the
    ballast 0, so mu* = a (upper - lower), sigma = 0, and mu* of the ballast is 0."""
    _, out, page = morris_report
    assert _sections(page) == ALWAYS | {"morris", "irregularity"}
    assert (out / "morris_measures.png").is_file()
    table = pd.read_csv(out / "morris_measures.csv")
    daf = table[table["output"] == "dynamic_amplification"].set_index("parameter")
    assert daf.loc["track.pad_stiffness", "mu_star"] == pytest.approx(
        MORRIS_DAF_SLOPE * (2e8 - 6e7), rel=1e-9)
    assert daf.loc["track.pad_stiffness", "sigma"] == pytest.approx(0, abs=1e-9)
    assert daf.loc["track.ballast_stiffness", "mu_star"] == pytest.approx(0, abs=1e-12)
    assert "Morris screening study" in page and "Morris trajectories" in page


# --- statistics ---------------------------------------------------------------------------

def test_realisations_to_bound__matches_quantile_test_smallest_bounded_n():
    for q in (0.5, 0.95, 0.05, 0.99):
        n = report_stats.realisations_to_bound(q, 0.95)
        assert max(q, 1 - q) ** n <= 0.025 < max(q, 1 - q) ** (n - 1)
        low, high = report_stats.interval_ranks(n, q, 0.95)
        assert np.isfinite(low) and np.isfinite(high)
        low, high = report_stats.interval_ranks(n - 1, q, 0.95)
        assert not (np.isfinite(low) and np.isfinite(high))


def test_quantile_interval__covers_exponential_quantiles_at_stated_confidence():
    rng = np.random.default_rng(1)
    cells, n = 400, 100
    sample = rng.exponential(1.0, (cells, n))
    for q in (0.5, 0.9):
        est, low, high, count = report_stats.quantile_interval(sample, q)
        truth = -math.log(1 - q)
        covered = ((low <= truth) & (truth <= high)).mean()
        assert covered >= 0.95 - 3 * math.sqrt(0.95 * 0.05 / cells), (q, covered)
        assert np.all(low <= est) and np.all(est <= high) and np.all(count == n)


def test_quantile_interval__n20_estimates_p95_and_refuses_p9985():
    sample = np.random.default_rng(2).exponential(1.0, (3, 20))
    est, low, high, _ = report_stats.quantile_interval(sample, 0.95)
    assert np.all(np.isfinite(est)) and np.allclose(est, np.quantile(sample, 0.95, axis=1))
    assert np.all(np.isfinite(low)) and np.all(np.isnan(high))   # 0.95^20 > 0.025
    est, *_ = report_stats.quantile_interval(sample, 0.9985)
    assert np.all(np.isnan(est))
    assert report_stats.realisations_to_estimate(0.95) == 20
    assert report_stats.realisations_to_estimate(0.9985) == 667


def test_proportion_upper_bound__no_event_is_one_minus_alpha_to_the_one_over_n():
    for n in (20, 300):
        assert report_stats.proportion_upper_bound(0, n) == pytest.approx(1 - 0.05 ** (1 / n))
    p, low, high = report_stats.proportion_interval(3, 10)
    assert p == 0.3 and low == pytest.approx(stats.beta.ppf(0.025, 3, 8))
    assert high == pytest.approx(stats.beta.ppf(0.975, 4, 7))


def test_main_effects_anova__balanced_two_way_matches_hand_sums_of_squares():
    rng = np.random.default_rng(3)
    a_levels, b_levels, reps = 3, 4, 5
    a_effect = np.array([0.0, 1.0, 3.0])[:, None, None]
    b_effect = np.array([0.0, -1.0, 0.5, 2.0])[None, :, None]
    y = a_effect + b_effect + rng.normal(0, 0.7, (a_levels, b_levels, reps))
    codes = np.stack(np.meshgrid(np.arange(a_levels), np.arange(b_levels), np.arange(reps),
                                 indexing="ij"), -1).reshape(-1, 3)[:, :2]
    rows = report_stats.main_effects_anova(codes, y.ravel(), ["a", "b"])
    grand = y.mean()
    ss_a = b_levels * reps * ((y.mean(axis=(1, 2)) - grand) ** 2).sum()
    ss_b = a_levels * reps * ((y.mean(axis=(0, 2)) - grand) ** 2).sum()
    ss_total = ((y - grand) ** 2).sum()
    ss_res = ss_total - ss_a - ss_b
    df_res = y.size - 1 - (a_levels - 1) - (b_levels - 1)
    by_source = {r["source"]: r for r in rows}
    assert by_source["a"]["sum_sq"] == pytest.approx(ss_a)
    assert by_source["b"]["sum_sq"] == pytest.approx(ss_b)
    assert by_source["interactions and scatter"]["sum_sq"] == pytest.approx(ss_res)
    f_a = (ss_a / (a_levels - 1)) / (ss_res / df_res)
    assert by_source["a"]["F"] == pytest.approx(f_a)
    assert by_source["a"]["p_value"] == pytest.approx(stats.f.sf(f_a, a_levels - 1, df_res))
    assert sum(r["share"] for r in rows) == pytest.approx(1.0)


def test_sobol_indices__ishigami_analytic_values_inside_confidence_intervals():
    from SALib.sample import sobol as sobol_sample
    a, b = 7.0, 0.1
    problem = {"num_vars": 3, "names": ["x1", "x2", "x3"], "bounds": [[-np.pi, np.pi]] * 3}
    x = sobol_sample.sample(problem, 4096, calc_second_order=False, seed=11)
    y = np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])
    variance = a**2 / 8 + b * np.pi**4 / 5 + b**2 * np.pi**8 / 18 + 0.5
    v1 = 0.5 * (1 + b * np.pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = 8 * b**2 * np.pi**8 / 225
    s1 = np.array([v1, v2, 0.0]) / variance
    st = np.array([v1 + v13, v2, v13]) / variance
    result = report_stats.sobol_indices(problem, y, second_order=False)
    assert np.all(np.abs(result["S1"] - s1) <= result["S1_conf"] + 0.02)
    assert np.all(np.abs(result["ST"] - st) <= result["ST_conf"] + 0.02)


def test_kernel_density__is_scipys_gaussian_kde_at_its_default_bandwidth():
    rng = np.random.default_rng(5)
    for n in (3, 20, 200):
        for sample in (rng.normal(2.0, 0.3, n), rng.lognormal(0.0, 1.0, n)):
            for x in (np.quantile(sample, 0.5), np.quantile(sample, 0.95), sample.max() + 1):
                expected = float(stats.gaussian_kde(sample)(x)[0])
                assert report_stats.kernel_density(sample, x) == pytest.approx(
                    expected, rel=1e-10, abs=1e-300)


def test_realisations_needed__shrinks_like_one_over_n():
    # large-sample half-width of the median of N(mu, 1): z sqrt(0.25 / n) / phi(0)
    n, mu, target = 2000, 10.0, 0.002
    sample = np.random.default_rng(4).normal(mu, 1.0, n)
    half = report_stats.asymptotic_half_width(sample, 0.5)
    expected = stats.norm.ppf(0.975) * math.sqrt(0.25 / n) / stats.norm.pdf(0)
    assert half == pytest.approx(expected, rel=0.1)
    needed = n * (expected / (target * mu)) ** 2
    assert needed == pytest.approx(0.25 * (stats.norm.ppf(0.975) / stats.norm.pdf(0)
                                           / (target * mu)) ** 2)


def test_welch_ratio_dof__independent_periodograms_give_two_per_value():
    """K non-overlapping rectangular segments of P records at M bins of equal target: K M P
    independent chi2(2) / 2 periodogram values, nu = 2 K M P, and the 95 % interval is
    chi2.ppf(0.025 | 0.975, nu) / nu."""
    segments, bins, records, nperseg = 5, 7, 3, 64
    dof = report_psd.welch_ratio_dof(np.full(bins, 2.5), nperseg, segments * nperseg, records,
                                       window="boxcar", noverlap=0)
    nu = 2 * segments * bins * records
    assert dof == pytest.approx(nu, rel=1e-12)
    low, high = report_psd.welch_ratio_interval(dof)
    assert low == pytest.approx(stats.chi2.ppf(0.025, nu) / nu)
    assert high == pytest.approx(stats.chi2.ppf(0.975, nu) / nu)


def test_welch_ratio_interval__covers_95_percent_of_gaussian_band_means():
    """Gaussian white noise through the check's Welch estimate (filters.welch: Hann,
    half-overlapping segments): the band mean / true density falls inside the interval in 95 %
    of 800 trials (within 3 binomial standard deviations), though overlap and the window make nu
    well below 2 K M."""
    from railsweep.kernels.filters import welch
    rng = np.random.default_rng(8)
    nperseg, n, records, trials = 128, 640, 3, 800
    f = np.fft.rfftfreq(nperseg)
    band = (f >= 0.05) & (f <= 0.3)
    dof = report_psd.welch_ratio_dof(np.ones(band.sum()), nperseg, n, records)
    segments = (n - nperseg) // (nperseg // 2) + 1
    assert dof < 0.8 * 2 * segments * band.sum() * records
    low, high = report_psd.welch_ratio_interval(dof)
    _, density = welch(rng.normal(size=(trials, records, n)), 1.0, nperseg)
    ratio = density.mean(axis=1)[:, band].mean(axis=1) / 2.0   # one-sided white density 2
    covered = float(((ratio >= low) & (ratio <= high)).mean())
    assert abs(covered - 0.95) <= 3 * math.sqrt(0.95 * 0.05 / trials), covered


# --- sections by kind of study ------------------------------------------------------------

def test_random_study__envelopes_and_convergence_only(random_report):
    _, out, page = random_report
    assert _sections(page) == ALWAYS | {"envelopes", "convergence", "irregularity"}
    assert "random study (20 irregularity realisations" in page


def test_random_study_n20__shows_p95_and_refuses_p9985(random_report):
    _, out, page = random_report
    table = pd.read_csv(out / "envelopes.csv")
    daf = table[table["output"] == "dynamic_amplification"]
    p95 = daf[daf["statistic"] == "P95"]
    assert len(p95) == 2 and np.isfinite(p95["estimate"]).all()
    assert (p95["note"] == "interval needs >= 72 realisations").all()
    p9985 = daf[daf["statistic"] == "P99.85"]
    assert p9985["estimate"].isna().all()
    assert (p9985["note"] == "needs >= 667 realisations").all()
    assert "needs &gt;= 667 realisations" in page


def test_deterministic_study__values_vs_axes_no_quantiles(deterministic_report):
    path, out, page = deterministic_report
    assert _sections(page) == ALWAYS | {"values", "main-effects"}
    values = pd.read_csv(out / "values.csv")
    assert set(values["contact"]) == {"hertz", "adaptive"}
    assert "P95" not in page and "quantile" not in page.replace("no quantiles", "")
    peak = values[values["output"] == report_data.PEAK_FORCE]
    ds = xr.open_zarr(path)
    assert peak["value"].max() == pytest.approx(float(ds["max_contact_force"].max()) / 1e3)  # kN
    # every output the report names is a variable of the store (#27 item 10)
    assert set(values["output"]) <= set(ds.data_vars)
    assert {o.name for o in report_data.outputs(ds)} <= set(ds.data_vars)
    assert (peak["units"] == "kN").all()
    shares = pd.read_csv(out / "main_effects.csv")
    assert {"speed", "contact law"} <= set(shares["source"])


def test_grid_study__main_effects_match_the_additive_design(grid_report):
    path, out, page = grid_report
    assert _sections(page) == ALWAYS | {"envelopes", "convergence", "main-effects",
                                        "irregularity"}
    table = pd.read_csv(out / "main_effects.csv")
    daf = table[table["output"] == "dynamic_amplification"].set_index("source")
    ds = xr.open_zarr(path)
    y = ds["dynamic_amplification"].values
    total = ((y - y.mean()) ** 2).sum()
    speed_ss = y[0].size * ((y.mean(axis=(1, 2)) - y.mean()) ** 2).sum()   # balanced design
    assert daf.loc["speed", "share"] == pytest.approx(speed_ss / total, rel=1e-9)
    assert "factor on ballast + subgrade stiffness" in daf.index
    assert "stiffness_ratio" not in daf.index


def test_sobol_study__indices_and_nothing_of_a_grid(sobol_report):
    _, out, page = sobol_report
    assert _sections(page) == ALWAYS | {"sobol", "irregularity"}
    table = pd.read_csv(out / "sobol_indices.csv")
    assert set(table["parameter"]) == {"track.pad_stiffness", "track.ballast_stiffness"}
    assert {"S1", "S1_conf", "ST", "ST_conf", "units"} <= set(table.columns)


@pytest.mark.parametrize("kind", KINDS)
def test_every_stored_output_appears_in_words_with_units(kind, request):
    path, out, page = request.getfixturevalue(kind)
    ds = xr.open_zarr(path)
    grid = set(ds["status"].dims)
    import html
    for name, var in ds.data_vars.items():
        if name == "status" or not grid <= set(var.dims):
            continue
        assert var.attrs["long_name"] in html.unescape(page), name
    csvs = [pd.read_csv(f) for f in out.glob("*.csv")]
    named = set().union(*(set(c["output"]) for c in csvs if "output" in c))
    expected = {o.name for o in report_data.outputs(ds)}
    assert expected <= named
    assert all("units" in c.columns for c in csvs if "output" in c)


@pytest.mark.parametrize("kind", KINDS)
def test_figure_titles_and_labels_are_words(kind, request):
    path, out, page = request.getfixturevalue(kind)
    ds = xr.open_zarr(path)
    raw = [n for n in list(ds.data_vars) + list(ds.coords) if "_" in n or "." in n]
    records = json.loads((out / "figures.json").read_text())
    assert records
    for record in records:
        for text in record["texts"]:
            for name in raw:
                assert name not in text, (record["file"], text)
            assert "facet" not in text and "_hue" not in text, text


@pytest.mark.parametrize("kind", KINDS)
def test_html_refers_only_to_files_that_exist(kind, request):
    _, out, page = request.getfixturevalue(kind)
    links = re.findall(r'(?:src|href)="([^"#][^"]*)"', page)
    assert links
    for link in links:
        assert not link.startswith(("/", "http")) and (out / link).is_file(), link


def test_contact_loss__sentence_with_upper_bound_when_none_happened(random_report):
    _, out, page = random_report
    n = 2 * 20
    bound = 100 * (1 - 0.05 ** (1 / n))
    assert f"No loss of contact in {n} runs" in page
    assert f"{bound:.2g} %" in page
    assert not (out / "contact_loss.png").exists()


def test_contact_loss__figure_when_some_run_lost_contact(tmp_path):
    def loss(coords, rng, block):
        return np.where(rng.uniform(size=block) < 0.3, 1e-3, 0.0)
    path, _ = _write_synthetic(tmp_path / "loss.zarr", "loss", "speed_kmh = [100, 200]", 10,
                               loss=loss)
    r = report.Context(xr.open_zarr(path), tmp_path)
    report._contact_loss(r)
    n, k, _, table = report_data.contact_loss(xr.open_zarr(path))
    assert k > 0 and (tmp_path / "contact_loss.png").is_file()
    assert (table["lower"] <= table["probability"]).all()
    assert (table["probability"] <= table["upper"]).all()


@pytest.mark.slow
def test_incomplete_store__says_what_is_missing_without_warnings(tmp_path):
    path, space = _write_synthetic(tmp_path / "partial.zarr", "partial",
                                   "speed_kmh = [100, 200, 300]", 4, batch_size=4,
                                   skip_batches=(1, 2))
    page = _report(path, tmp_path / "report")
    missing = 8
    assert f"{missing} missing (not run) of 12" in page
    assert f"{missing} of 12 runs are missing" in page
    cells = pd.read_csv(tmp_path / "report" / "missing_runs.csv")
    assert set(cells["speed_kmh"]) == {200.0, 300.0} and (cells["missing_runs"] == 4).all()


def test_header__opens_with_the_key_results_the_store_holds(random_report):
    """The key-results paragraph comes first and names the largest P95 DAF over the grid and
    where it is (numpy's linear quantile over the realisations of each speed, computed here
    from the store)."""
    path, _, page = random_report
    ds = xr.open_zarr(path)
    daf = ds["dynamic_amplification"].where(ds["status"] == 0).load()
    p95 = daf.quantile(0.95, "realisation")
    worst = int(np.argmax(p95.values))
    header = page[page.index('<section id="header">'):page.index('<section id="outputs">')]
    match = re.search(r"<p>Key results \(largest over the grid\): (.*?)</p>", header)
    assert match and header.index("Key results") < header.index("<table")
    text = match.group(1)
    assert (f"P95 DAF (max over wheels) {float(p95.max()):.3g} " in text
            and f"at speed {float(p95['speed_kmh'][worst]):g} km/h" in text), text
    assert "P95 peak rail pad force" in text and "kN" in text
    assert "40 of 40 runs ok" in text


@pytest.mark.slow
def test_outputs__run_warnings_is_not_summarised_as_an_output(tmp_path):
    path, _ = _write_synthetic(tmp_path / "flags.zarr", "flags", "speed_kmh = [100]", 20,
                               flags=lambda block: np.zeros(block, dtype="uint8"))
    assert "run_warnings" in xr.open_zarr(path)
    page = _report(path, tmp_path / "report")
    assert "run_warnings" not in set(pd.read_csv(tmp_path / "report" / "envelopes.csv")[
        "output"])
    outputs = page[page.index('<section id="outputs">'):]
    outputs = outputs[:outputs.index("</section>")]
    assert "<td>run_warnings</td>" in outputs and "counted in the header, not summarised" in \
        outputs
    envelopes = page[page.index('<section id="envelopes">'):]
    long_name = xr.open_zarr(path)["run_warnings"].attrs["long_name"]
    assert long_name not in envelopes[:envelopes.index("</section>")]


def test_model_description__names_every_support_layer_the_time_step_and_the_flat(tmp_path):
    """The model rows give the ballast mass and the subgrade (which a stiffness axis
    scales), the time step as numbers (the kernel's rule, with no dt in the study) and the
    flat's wheel with its rail and position."""
    from railsweep.kernels import presets
    from railsweep.pipeline.report import data as report_data
    path, _ = _write_synthetic(tmp_path / "m.zarr", "m", "speed_kmh = [100, 200]\n" + RATIO_AXIS,
                               2)
    rows = dict(report_data.model_rows(xr.open_zarr(path)))
    track = presets.track("ballasted_uic60")
    assert f"ballast mass {track.ballast_mass:g} kg" in rows["track"]
    assert f"subgrade {track.subgrade_stiffness / 1e6:g} MN/m" in rows["track"]
    assert re.search(r"\d ms at 100 km/h, [\d.e-]+ ms at 200 km/h", rows["time step"]), \
        rows["time step"]
    from railsweep.pipeline.study import load_study
    from railsweep.pipeline.report import data as rd
    study = load_study(REPO / "studies" / "first_wheel_flat.toml")
    flat = study.model.wheel_flat
    text = (f"on {rd._wheel_words(study, flat.wheel)}")
    assert text == "on wheel 0 (left rail)"


@pytest.mark.slow
def test_report_main__shows_progress_and_warns_on_an_incomplete_store(tmp_path, capsys):
    path, _ = _write_synthetic(tmp_path / "partial.zarr", "partial",
                               "speed_kmh = [100, 200, 300]", 4, batch_size=4,
                               skip_batches=(1, 2))
    assert report.main(str(path), str(tmp_path / "report")) == 0
    captured = capsys.readouterr()
    assert "report: study (1/" in captured.err and "report: envelopes vs speed (" in captured.err
    figures = re.findall(r"^report: .*?: (\S+\.png) \([\d.]+ s\)$", captured.err, re.M)
    assert figures and sorted(figures) == sorted(p.name for p in (tmp_path / "report").glob(
        "*.png"))   # one progress line per figure, as it is written
    assert f"warning: {path} is incomplete: 4 of 12 runs done (8 not run yet)" in captured.err
    assert captured.out.strip() == f"report written to {tmp_path / 'report' / 'index.html'}"
    complete, _ = _write_synthetic(tmp_path / "complete.zarr", "complete",
                                   "speed_kmh = [100]", 4, batch_size=4)
    assert report.main(str(complete), str(tmp_path / "report2")) == 0
    assert "incomplete" not in capsys.readouterr().err


def test_report__writes_only_the_sections_asked_for(tmp_path, capsys):
    # --section: the header and the sections asked for, in report order, each as the whole
    # report has it; an id the study's report has not is refused in one line, nothing written
    path, _ = _write_synthetic(tmp_path / "s.zarr", "s", "speed_kmh = [100, 200]", 4)
    whole = report.write_report(path, tmp_path / "whole").read_text()
    part = report.write_report(path, tmp_path / "part", sections=["convergence", "outputs"]).read_text()
    ids = re.findall(r'<section id="([^"]+)"', part)
    assert ids == ["header", "outputs", "convergence"]
    assert len(re.findall(r'<section id="([^"]+)"', whole)) > len(ids)
    for id_ in ("outputs", "convergence"):
        def body(page):
            return re.search(rf'<section id="{id_}".*?</section>', page, re.S).group(0)
        assert body(part) == body(whole)
    assert not list((tmp_path / "part").glob("envelope_*.png"))
    assert report.main(str(path), str(tmp_path / "bad"), ["envelopes", "sobol"]) == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith("railsweep report: error: section 'sobol': not a section of this "
                           "study's report; its sections: header, outputs, envelopes")
    assert "\n" not in line and not (tmp_path / "bad").exists()


def test_report_main__of_a_store_without_runs__warns_and_exits_1(tmp_path, capsys):
    """#27 item 9: a 0-of-N store said only 'report written' and exited 0. It says on the
    terminal that no run is done, writes the report of what the study is, and exits 1."""
    path, space = _write_synthetic(tmp_path / "empty.zarr", "empty", "speed_kmh = [100, 200]",
                                   3, batch_size=3, skip_batches=(0, 1))
    assert report.main(str(path), str(tmp_path / "report")) == 1
    captured = capsys.readouterr()
    warnings = [line for line in captured.err.splitlines() if line.startswith("warning: ")]
    assert warnings == [f"warning: {path} has no results: 0 of 6 runs done; the report says "
                        f"only what the study is; run it with `railsweep run` on its study "
                        f"file"]
    assert captured.out.strip() == f"report written to {tmp_path / 'report' / 'index.html'}"
    assert "No successful run in the store yet" in (tmp_path / "report" / "index.html"
                                                    ).read_text()


def test_header__wall_time_is_the_sum_of_the_run_log(tmp_path):
    import zarr
    path, _ = _write_synthetic(tmp_path / "log.zarr", "log", "speed_kmh = [100]", 1,
                               psd="none")
    log = [{"started": "2026-01-01T00:00:00Z", "finished": "2026-01-01T00:01:00Z",
            "wall_time_s": 60.5, "runs_computed": 1, "runs_total": 2,
            "railsweep_version": "0.1.0", "workers": 1, "scheduler": "local"},
           {"started": "2026-01-01T01:00:00Z", "finished": "2026-01-01T01:00:30Z",
            "wall_time_s": 29.5, "runs_computed": 1, "runs_total": 2,
            "railsweep_version": "0.1.0", "workers": 1, "scheduler": "local"}]
    group = zarr.open_group(str(path), mode="r+")
    group.attrs["run_log"] = json.dumps(log)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")    # zarr: consolidated metadata is not in format 3
        zarr.consolidate_metadata(str(path))
    ds = xr.open_zarr(path)
    assert report_data.wall_time_text(ds).startswith("90.0 s over 2 invocation(s)")


# --- a real tiny study and the notebook ----------------------------------------------------

TINY_TOML = STUDY_TOML.format(name="tiny", axes="speed_kmh = [120, 240]\n" + RATIO_AXIS.replace(
    "[0.5, 1.0, 2.0]", "[0.5, 2.0]"), realisations=3, psd="german_high", extra="",
    store="{store}", batch_size=3)


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    from railsweep.pipeline import cli
    folder = tmp_path_factory.mktemp("tiny")
    path = folder / "tiny.zarr"
    toml = folder / "tiny.toml"
    toml.write_text(TINY_TOML.format(store=path.as_posix()))
    assert cli.main(["run", str(toml), "--workers", "1"]) == 0
    return path


@pytest.mark.slow
def test_report_of_tiny_study__resimulated_histories_and_header(tiny_store, tmp_path):
    out = tmp_path / "report"
    page = _report(tiny_store, out)
    ds = xr.open_zarr(tiny_store)
    assert ds.attrs["study_hash"] in page and ds.attrs["railsweep_version"] in page
    assert "12 ok, 0 failed, 0 missing" in page
    assert "quarter_bogie" in page and "nonlinear Hertz" in page and "german high" in page
    assert _sections(page) == ALWAYS | {"envelopes", "convergence", "main-effects",
                                        "irregularity"}
    assert "re-simulated from the study definition" in page
    histories = pd.read_csv(out / "time_histories.csv")
    assert set(histories["quantity"]) >= {"contact force", "rail displacement under the wheel"}
    table = pd.read_csv(out / "envelopes.csv")
    daf = table[(table["output"] == "dynamic_amplification") & (table["statistic"] == "max")]
    assert daf["estimate"].max() == pytest.approx(float(ds["dynamic_amplification"].max()))


@pytest.mark.slow
def test_analysis_notebook__executes_against_tiny_store(tiny_store, monkeypatch):
    from notebooks import run_analysis_notebook
    # the main-effects heatmap's tick labels leave the figure to the cells (#27: they filled
    # 70 % of its width): measured on the drawn figure, in a cell run after the notebook's
    outputs, printed, source = run_analysis_notebook(tiny_store, monkeypatch, (
        "fig.draw_without_rendering()\n"
        "labels = max(t.get_window_extent().width for t in ax.get_yticklabels())\n"
        "cells = ax.get_window_extent().width\n"
        "print('WIDTHS', labels / fig.bbox.width, cells / fig.bbox.width)"))
    assert not [o for o in outputs if o.get("output_type") == "error"]
    labels, cells = map(float, printed.split("WIDTHS")[1].split())
    assert labels < 0.3 and cells > 0.4, printed
    assert "report" not in re.findall(r"from railsweep\.pipeline import (\w+)", source)


@pytest.mark.slow
def test_header__counts_runs_flagged_implausible(tmp_path):
    def flags(block):
        out = np.zeros(block, dtype="int8")
        out.flat[:3] = store.DAF_ABOVE_BOUND
        out.flat[3] = store.OUT_OF_CONTACT | store.DAF_ABOVE_BOUND
        return out
    path, space = _write_synthetic(tmp_path / "flagged.zarr", "flagged", "speed_kmh = [100]", 20,
                                   flags=flags)
    page = _report(path, tmp_path / "report")
    total = space.size
    assert f"4 of the {total} ok runs are flagged as implausible" in page
    assert f"4 with {store.WARNING_FLAGS[store.DAF_ABOVE_BOUND]}" in page
    assert f"1 with {store.WARNING_FLAGS[store.OUT_OF_CONTACT]}" in page


def test_header__says_when_no_run_is_flagged(random_report):
    _, _, page = random_report
    assert "No ok run is flagged as implausible" in page


TWO_RAIL_TOML = two_rail_study("two_rail_report", """
[model.wheel_flat]
wheelset = 0
rail = "left"
length_m = 0.1
kind = "haversine"
depth_m = 1.5e-3
[axes]
speed_kmh = [100, 140]
"wheel_flat.position_m" = [1.0, 1.3]
[monte_carlo]
psd = "none"
[outputs]
store = "{store}"
[execution]
batch_size = 2
workers = 1
""")


@pytest.mark.slow
def test_two_rail_report__rails_section_flat_wheel_other_wheel_and_seat_forces(tmp_path):
    """The report of a two-rail study with a flat on the left wheel has the `rails` section:
    the peak force of the flat wheel and of the other wheel vs speed (the stored DAF x static
    load, largest over the flat position), and the pad / ballast force of each rail vs speed
    (the stored per-rail maxima)."""
    from railsweep.pipeline import cli
    path = tmp_path / "two.zarr"
    toml = tmp_path / "two.toml"
    toml.write_text(TWO_RAIL_TOML.format(store=path.as_posix()))
    assert cli.main(["run", str(toml), "--workers", "1", "--no-progress"]) == 0
    out = tmp_path / "report"
    page = _report(path, out)
    assert "rails" in _sections(page)
    ds = xr.open_zarr(path)
    peaks = pd.read_csv(out / "rails_peak_contact_force.csv")
    stored = ds["max_contact_force_per_wheel"].max("realisation")
    assert len(peaks) == 2 * 2 * 2    # speeds x flat positions (the hue) x wheels
    for row in peaks.itertuples():
        expected = float(stored.sel(speed_kmh=row.speed_kmh, wheel=row.wheel,
                                    wheel_flat_position_m=row.wheel_flat_position_m)) / 1e3
        assert row.peak_contact_force_kN == pytest.approx(expected, rel=1e-12)
    cells = ["speed_kmh", "wheel_flat_position_m"]
    flat = peaks[peaks["flat"]].set_index(cells)
    assert set(flat["wheel"]) == {0} and set(flat["rail"]) == {"left"}
    other = peaks[~peaks["flat"]].set_index(cells)["peak_contact_force_kN"]
    assert np.all(flat["peak_contact_force_kN"] > other.loc[flat.index])
    seats = pd.read_csv(out / "rails_seat_forces.csv")
    assert set(seats["rail"]) == {"left", "right"}
    pad = seats[seats["quantity"] == "maximum rail pad force"]
    assert len(pad) == 2 * 2 * 2
    for row in pad.itertuples():
        expected = float(ds["max_pad_force_per_rail"].sel(
            speed_kmh=row.speed_kmh, rail=row.rail,
            wheel_flat_position_m=row.wheel_flat_position_m).max()) / 1e3
        assert row.value_kN == pytest.approx(expected, rel=1e-12)
    one_rail = _report(*_write_synthetic(tmp_path / "one.zarr", "one", "speed_kmh = [100]", 2)
                       [:1], tmp_path / "one_report")
    assert "rails" not in _sections(one_rail)


@pytest.mark.slow
def test_two_rail_random_report__irregularity_section_checks_the_cross_level(tmp_path):
    """A two-rail study with a cross-level PSD: the irregularity section regenerates the left /
    right pairs from the stored definition and shows the Welch estimate of r_right - r_left
    against the cross-level spectrum (the same numbers irregularity.welch_check_two_rails
    gives on the pairs sampled here)."""
    from railsweep.kernels import irregularity
    from railsweep.pipeline import cli
    text = TWO_RAIL_TOML.replace('"wheel_flat.position_m" = [1.0, 1.3]\n', "").replace(
        'psd = "none"', 'realisations = 2\nseed = 3\npsd = "fra5"\ncross_level_psd = "fra4"')
    path = tmp_path / "random.zarr"
    toml = tmp_path / "random.toml"
    toml.write_text(text.format(store=path.as_posix()).replace("speed_kmh = [100, 140]",
                                                               "speed_kmh = [120]"))
    assert cli.main(["run", str(toml), "--workers", "1", "--no-progress"]) == 0
    out = tmp_path / "report"
    page = _report(path, out)
    assert {"irregularity", "rails"} <= _sections(page)
    assert "Cross-level (right minus left rail" in page
    study = report_data.study_of(xr.open_zarr(path))
    length = study.model.geometry.track_length(store.nominal_vehicle(study).length)
    pairs = [irregularity.sample_two_rails(irregularity.psd("fra5"),
                                           irregularity.cross_level_psd("fra4"), length, 3, r)
             for r in range(2)]
    omega, estimate, target = irregularity.welch_check_two_rails(
        pairs, 0.05, irregularity.psd("fra5"), irregularity.cross_level_psd("fra4"))["cross_level"]
    table = pd.read_csv(out / "psd_check_cross_level.csv")
    np.testing.assert_allclose(table["omega_rad_per_m"], omega, rtol=1e-12)
    np.testing.assert_allclose(table["welch"], estimate, rtol=1e-9)
    np.testing.assert_allclose(table["target"], target, rtol=1e-12)


# --- print ----------------------------------------------------------------------------------

PRINT_TOOLS = ("chromium", "pdftotext")   # Debian: apt-get install -y chromium poppler-utils


def _table_rows(page: str, table_id_prefix: str) -> list:
    import html
    match = re.search(rf'<table class="data[^"]*" id="({table_id_prefix}-t\d+)">(.*?)</table>',
                      page, re.S)
    assert match, table_id_prefix
    rows = re.findall(r"<tr>(.*?)</tr>", match.group(2), re.S)
    return [[html.unescape(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)]
            for row in rows if "<td" in row]


def test_report_printed__holds_every_envelope_row(random_report, tmp_path):
    """Chromium's print of the report (headless, to PDF) holds every row of the paged
    envelope table, not only the page shown on screen: each row's statistic, estimate,
    interval and unit, as many times as the table has them."""
    import collections
    import shutil
    import subprocess
    missing = [tool for tool in PRINT_TOOLS if shutil.which(tool) is None]
    if missing:
        pytest.skip(f"{' and '.join(missing)} not installed (Debian: apt-get install -y "
                    f"chromium poppler-utils): the print test needs a real browser")
    _, out, page = random_report
    rows = _table_rows(page, "envelopes")
    assert len(rows) > rh_page_rows()   # paged on screen
    pdf = tmp_path / "report.pdf"
    subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu",
                    "--no-pdf-header-footer", f"--print-to-pdf={pdf}",
                    (out / "index.html").as_uri()], check=True, capture_output=True,
                   timeout=300)
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], check=True,
                          capture_output=True, text=True).stdout
    lines = [" ".join(line.split()) for line in text.splitlines()]
    wanted = collections.Counter(" ".join(cells[1:6]) for cells in rows)
    printed = {signature: sum(signature in line for line in lines) for signature in wanted}
    short = {s: (n, printed[s]) for s, n in wanted.items() if printed[s] < n}
    assert not short, f"{len(short)} of {len(wanted)} row kinds not printed: {short}"


def rh_page_rows() -> int:
    from railsweep.pipeline.report.page import PAGE_ROWS
    return PAGE_ROWS


# --- figures a reader can use ---------------------------------------------------------------

def test_envelopes__a_quantile_the_realisations_cannot_estimate_is_said_once_not_drawn(
        random_report):
    _, out, page = random_report
    section = page[page.index('<section id="envelopes">'):]
    section = section[:section.index("</section>")]
    assert section.count("Not estimated with these realisations, so not drawn: P99.85 "
                         "(needs &gt;= 667 realisations") == 1
    records = json.loads((out / "figures.json").read_text())
    envelope_texts = [t for r in records if r["file"].startswith("envelope_")
                      for t in r["texts"]]
    assert envelope_texts and not any("P99.85" in t for t in envelope_texts)


def _cielab(rgb) -> np.ndarray:
    """CIE L*a*b* (D65) of an sRGB colour in [0, 1]: the sRGB transfer curve, the sRGB -> XYZ
    matrix of IEC 61966-2-1 and the CIE 1976 L*a*b* formulas."""
    c = np.asarray(rgb, float)
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    to_xyz = np.array([[0.4124564, 0.3575761, 0.1804375],
                       [0.2126729, 0.7151522, 0.0721750],
                       [0.0193339, 0.1191920, 0.9503041]])
    xyz = to_xyz @ linear / np.array([0.95047, 1.0, 1.08883])
    delta = 6 / 29
    f = np.where(xyz > delta ** 3, np.cbrt(xyz), xyz / (3 * delta ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def _delta_e(a, b) -> float:
    """CIE76 colour difference: ~2.3 is just noticeable, > 25 reads as another colour."""
    from matplotlib.colors import to_rgb
    return float(np.linalg.norm(_cielab(to_rgb(a)) - _cielab(to_rgb(b))))


DISTINCT_COLOURS = 25.0   # CIE76 Delta E between any two wheels' colours


def _inside(point, box, margin=1.0) -> bool:
    x0, y0, x1, y1 = box
    return x0 + margin < point[0] < x1 - margin and y0 + margin < point[1] < y1 - margin


def _overlap(a, b, margin=0.5) -> bool:
    return (min(a[2], b[2]) - max(a[0], b[0]) > margin
            and min(a[3], b[3]) - max(a[1], b[1]) > margin)


def _history(runs, static=60.0, window=(0.0, 20.0)):
    """The history figure of ``runs`` drawn by Figures.history; its geometry as saved."""
    from railsweep.pipeline.report import figures as rf
    geometry = {}
    figures = rf.Figures.__new__(rf.Figures)
    figures.outdir, figures.records = Path("/nonexistent"), []
    with pytest.MonkeyPatch.context() as patch:
        from matplotlib.figure import Figure
        patch.setattr(Figure, "savefig", lambda self, fname, *a, **k: geometry.update(
            figure_geometry(self) if self.canvas.draw() is None else {}))
        patch.setattr(rf.Figures, "write_index", lambda self: None)
        figures.history(runs, "contact force", "kN", window, np.arange(0.0, 20.0, 0.6),
                        static, "history_contact_force.png")
    return geometry


def test_history_figure__no_legend_over_a_peak_or_a_flat_impact():
    """The worst run with a 107.8 kN peak late in the window (top right, where a legend inside
    the axes sat), the median run with a 307.9 kN flat impact just after the window's start
    (top left): no legend box holds either peak (display coordinates of the figure as drawn)
    nor any other plotted point."""
    x = np.linspace(-5.0, 21.0, 2000)
    position = np.stack([x - 2.5 * w for w in range(4)], axis=1)
    worst = 60 + 0.0 * position
    worst[:, 1] += 47.8 * np.exp(-((position[:, 1] - 18.0) / 0.3) ** 2)
    flat = 60 + 0.0 * position
    flat[:, 3] += 247.9 * np.exp(-((position[:, 3] - 0.5) / 0.05) ** 2)
    geometry = _history([("worst run", position, worst), ("median run", position, flat)])
    assert geometry["legends"] and len(geometry["peaks"]) >= 8
    tops = sorted(geometry["peaks"], key=lambda p: -p[1])
    assert tops[0][1] > tops[-1][1]        # the peaks stand out where the data put them
    for box in geometry["legends"]:
        assert not [p for p in geometry["peaks"] if _inside(p, box, 0.0)]
        assert not [p for p in geometry["points"] if _inside(p, box)]


@pytest.mark.parametrize("n_wheels", [2, 4, 8])
def test_history_figure__every_two_wheel_colours_are_distinct_in_cielab(n_wheels):
    """Every two wheels' lines differ by more than 25 CIE76 units (seaborn's 'dark' palette,
    drawn before, puts wheels 1 and 3 17 units apart: brown and dark red)."""
    from itertools import combinations

    from railsweep.pipeline.report import figures as rf
    x = np.linspace(0.0, 20.0, 50)
    position = np.stack([x - 2.5 * w for w in range(n_wheels)], axis=1)
    drawn = []
    with pytest.MonkeyPatch.context() as patch:
        from matplotlib.figure import Figure
        patch.setattr(Figure, "savefig", lambda self, *a, **k: drawn.extend(
            line for line in self.axes[0].get_lines()
            if line.get_label().startswith("wheel")))
        figures = rf.Figures.__new__(rf.Figures)
        figures.outdir, figures.records = Path("/nonexistent"), []
        figures.history([("run", position, 60 + 0 * position)], "contact force", "kN",
                        (0.0, 20.0), np.zeros(0), None, "h.png")
    assert len(drawn) == n_wheels
    worst = min(_delta_e(a.get_color(), b.get_color()) for a, b in combinations(drawn, 2))
    assert worst > DISTINCT_COLOURS, worst
    dark = [_delta_e(*pair) for pair in combinations(__import__("seaborn").color_palette(
        "dark", 4), 2)]
    assert min(dark) < DISTINCT_COLOURS    # the criterion tells the old palette apart


@pytest.mark.parametrize("kind", KINDS)
def test_figures__no_legend_covers_a_plotted_point(kind, request):
    """In every figure of the report, as saved, no legend box holds a plotted point (a line's
    vertex, its maximum, a marker) of any panel."""
    _, out, _ = request.getfixturevalue(kind)
    figures = FIGURES[Path(out)]
    assert figures
    for name, geometry in figures.items():
        for box in geometry["legends"]:
            covered = [p for p in geometry["points"] if _inside(p, box)]
            assert not covered, (name, box, covered[:3])


@pytest.mark.parametrize("kind", KINDS)
def test_figures__no_two_texts_overlap(kind, request):
    """In every figure, as saved, no two drawn texts (title, panel and margin titles, axis and
    tick labels, legend entries) overlap."""
    _, out, _ = request.getfixturevalue(kind)
    from itertools import combinations
    for name, geometry in FIGURES[Path(out)].items():
        clashes = [(a[0], b[0]) for a, b in combinations(geometry["texts"], 2)
                   if _overlap(a[1], b[1])]
        assert not clashes, (name, clashes[:5])


@pytest.mark.parametrize("kind", ["random_report", "grid_report"])
def test_convergence_figure__bounded_size_and_aspect(kind, request):
    """convergence.png (770 x 2396 px before: one row per output) is at most 1600 px either
    way and no taller than 1.3 x its width, read from the PNG's header."""
    import struct
    _, out, _ = request.getfixturevalue(kind)
    header = (out / "convergence.png").read_bytes()[:24]
    width, height = struct.unpack(">II", header[16:24])
    assert width <= 1600 and height <= 1600 and height <= 1.3 * width, (width, height)


@pytest.mark.parametrize("kind", ["random_report", "grid_report"])
def test_convergence_figure__every_panel_a_curve_and_the_rest_said_once(kind, request):
    """Every panel of convergence.png holds a curve (half-widths at two or more numbers of
    realisations); a quantile first estimated with all n realisations (P95 from 20: n = 20
    gives one point) gets no panel and is named once in the section's text."""
    _, out, page = request.getfixturevalue(kind)
    panels = FIGURES[Path(out)]["convergence.png"]["panels"]
    assert panels and all(p["distinct_x"] >= 2 for p in panels), panels
    n = 20 if kind == "random_report" else 6
    section = page[page.index('<section id="convergence">'):]
    section = section[:section.index("</section>")]
    titles = " ".join(p["title"] for p in panels)
    if n >= report_stats.realisations_to_estimate(0.95):
        assert "P95" not in titles
        assert section.count("Not drawn, as their half-width is known at one number of "
                             "realisations at most") == 1 and ": P95;" in section
    else:   # not estimated at all: not in the convergence table, so not in the text
        assert "Not drawn" not in section


@pytest.mark.parametrize("kind", KINDS)
def test_figure_captions__say_how_to_read_the_figure_not_its_title_again(kind, request):
    """Each figure's caption on the page differs from the title drawn in its PNG and does not
    contain it: the page says how to read the figure, the PNG what it shows."""
    import html
    _, out, page = request.getfixturevalue(kind)
    figures = re.findall(r'<figure><img src="([^"]+)" alt="([^"]*)"><figcaption>(.*?)'
                         r'</figcaption></figure>', page, re.S)
    assert figures
    squash = lambda text: " ".join(html.unescape(text).split())   # noqa: E731
    for file, alt, caption in figures:
        drawn = squash(FIGURES[Path(out)][file]["suptitle"])
        assert drawn and squash(alt) == drawn, file
        assert squash(caption) and drawn not in squash(caption), (file, caption)


def test_envelope_figures__no_panel_without_an_estimate(random_report):
    """n = 20: P99.85 needs 667 realisations; no envelope figure has a panel without a plotted
    estimate, nor a panel note saying what it would need (the section says it once)."""
    _, out, page = random_report
    envelopes = {name: g for name, g in FIGURES[Path(out)].items()
                 if name.startswith("envelope_")}
    assert envelopes
    needed = report_stats.realisations_to_estimate(0.9985)
    assert needed > 20
    for name, geometry in envelopes.items():
        for panel in geometry["panels"]:
            assert panel["finite_points"] > 0, (name, panel)
            assert not any("needs" in note for note in panel["notes"]), (name, panel)
            assert "P99.85" not in panel["title"]


def test_run_warnings__never_summarised_like_a_physical_output(random_report):
    """The store holds the run_warnings flags; no table, CSV, figure or section summarises them
    with quantiles (median, P95, max) or intervals."""
    import html
    path, out, page = random_report
    ds = xr.open_zarr(path)
    assert "run_warnings" in ds
    long_name = ds["run_warnings"].attrs.get("long_name", "run warnings")
    for table in out.glob("*.csv"):
        frame = pd.read_csv(table)
        for column in ("output", "quantity"):
            if column in frame:
                assert not frame[column].astype(str).str.contains(
                    "run_warnings|" + re.escape(long_name)).any(), table.name
    assert not [f for f in out.glob("*.png") if "run_warnings" in f.name]
    text = html.unescape(page)
    for section in ("envelopes", "convergence"):
        body = text[text.index(f'<section id="{section}">'):]
        assert long_name not in body[:body.index("</section>")], section


def _profile_length(path) -> float:
    study = report_data.study_of(xr.open_zarr(path))
    return study.model.geometry.track_length(store.nominal_vehicle(study).length)


def test_welch_ratio_interval__holds_the_samplers_ratios_at_the_reports_length(random_report):
    """The railsweep sampler's own profiles (spectral representation, german_low, the length
    the random study's runs use, 3 profiles a check as the report draws): 200 further groups
    of realisations fall inside the stated 95 % range at least 95 % of the time (less 3
    binomial standard deviations)."""
    from railsweep.kernels import irregularity
    path, _, _ = random_report
    length, dx, band, groups = _profile_length(path), 0.05, (3.0, 25.0), 200
    spectrum = irregularity.psd("german_low")
    ratios = []
    for group in range(1, groups + 1):
        profiles = [irregularity.sample(spectrum, length, 7, 3 * group + r, band=band, dx=dx)
                    for r in range(3)]
        n = profiles[0].values.size
        nperseg = min(n, 2 ** math.ceil(math.log2(8 * band[1] / dx)))
        _, estimate, target = irregularity.welch_check(profiles, dx, spectrum, band,
                                                       nperseg=nperseg)
        ratios.append(estimate.mean() / target.mean())
    low, high = report_psd.welch_ratio_interval(
        report_psd.welch_ratio_dof(target, nperseg, n, 3))
    covered = float(np.mean([(low <= r <= high) for r in ratios]))
    assert covered >= 0.95 - 3 * math.sqrt(0.95 * 0.05 / groups), (covered, low, high)


def test_irregularity_check__against_wavelength_with_the_expected_scatter(random_report):
    """The PSD check is drawn against wavelength [m] with at least three labelled ticks over
    the 3-25 m band, and its text gives the band-mean Welch / target ratio with the central
    95 % interval of chi2(nu) / nu, nu the Welch estimate's equivalent degrees of freedom for
    3 profiles of the runs' length."""
    from railsweep.kernels import irregularity
    path, out, page = random_report
    geometry = FIGURES[Path(out)]["psd_check.png"]
    texts = [t for t, _ in geometry["texts"]]
    assert "wavelength [m]" in texts
    ticks = {float(t) for t in texts if re.fullmatch(r"\d+(\.\d+)?", t)}
    assert len({t for t in ticks if 3.0 <= t <= 25.0}) >= 3, ticks
    length, dx, band = _profile_length(path), 0.05, (3.0, 25.0)
    profiles = [irregularity.sample(irregularity.psd("german_low"), length, 7, r, band=band,
                                    dx=dx) for r in range(3)]
    n = profiles[0].values.size
    nperseg = min(n, 2 ** math.ceil(math.log2(8 * band[1] / dx)))
    _, estimate, target = irregularity.welch_check(profiles, dx, irregularity.psd("german_low"),
                                                   band, nperseg=nperseg)
    nu = report_psd.welch_ratio_dof(target, nperseg, n, 3)
    low, high = stats.chi2.ppf([0.025, 0.975], nu) / nu
    section = page[page.index('<section id="irregularity">'):]
    match = re.search(r"band-mean Welch / target = ([\d.]+), where 3 profile\(s\) of [\d.]+ m "
                      r"are expected between ([\d.]+) and ([\d.]+) \(95 ?%", section)
    assert match, section[:2000]
    assert float(match.group(1)) == pytest.approx(estimate.mean() / target.mean(), abs=5e-4)
    assert (float(match.group(2)), float(match.group(3))) == (round(low, 2), round(high, 2))
    table = pd.read_csv(out / "psd_check.csv")
    assert np.allclose(table["wavelength_m"], 2 * np.pi / table["omega_rad_per_m"])
    assert table["wavelength_m"].between(3.0 - 1e-9, 25.0 + 1e-9).all()


def test_psdcheck_cli__wavelength_axis_and_the_expected_range(tmp_path, capsys):
    """railsweep irregularity draws against wavelength with several labelled ticks and prints
    the range a correct sampler's band-mean ratio lies in (chi2(nu) / nu, 95 %)."""
    import argparse

    from railsweep.kernels import irregularity
    from railsweep.pipeline.checks import irregularity as psdcheck
    parser = argparse.ArgumentParser(prog="railsweep")
    psdcheck.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["irregularity", "--psd", "german_low", "--band", "3", "25",
                              "--plot", str(tmp_path / "psd.png"), "--realisations", "3",
                              "--length", "300"])
    geometry = {}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(__import__("matplotlib.figure").figure.Figure, "savefig",
                      _measuring_savefig(geometry))
        assert psdcheck.run(args) == 0
    texts = [t for t, _ in geometry["psd.png"]["texts"]]
    assert "wavelength [m]" in texts and not any("angular" in t for t in texts)
    assert len([t for t in texts if re.fullmatch(r"\d+(\.\d+)?", t)]) >= 3
    profiles = [irregularity.sample(irregularity.psd("german_low"), 300.0, 1, i, band=(3, 25))
                for i in range(3)]
    n = profiles[0].values.size
    nperseg = min(n, 2 ** math.ceil(math.log2(8 * 25 / 0.05)))
    _, _, target = irregularity.welch_check(profiles, 0.05, irregularity.psd("german_low"),
                                            (3, 25), nperseg=nperseg)
    nu = report_psd.welch_ratio_dof(target, nperseg, n, 3)
    low, high = stats.chi2.ppf([0.025, 0.975], nu) / nu
    assert f"a correct sampler: {low:.2f} - {high:.2f} (95 %" in capsys.readouterr().out


def test_rails_figures__wheels_apart_in_colour_and_no_legend_over_a_line(tmp_path):
    """The two-rail section's figures (a synthetic two-rail store, a flat on wheel 0): each
    wheel's line has its own colour, more than 25 CIE76 units from every other wheel's (before,
    every wheel of a level shared one colour), and no legend box holds a plotted point."""
    from itertools import combinations

    from railsweep.pipeline.report import figures as rf
    path = tmp_path / "two.zarr"
    space = RunSpace(parse_study(tomllib.loads(TWO_RAIL_TOML.format(store=path.as_posix()))))
    store.create(path, space)
    ds = xr.open_zarr(path)
    rng = np.random.default_rng(3)
    for batch in range(space.n_batches):
        region = space.batch_region(batch)
        block = tuple(s.stop - s.start for s in region.values())
        per_wheel = rng.uniform(1.0, 3.0, block + (ds.sizes["wheel"],))
        per_rail = rng.uniform(5e4, 9e4, block + (ds.sizes["rail"],))
        store.write_batch(path, space, batch, {
            "status": np.zeros(block, "int8"), "dynamic_amplification_per_wheel": per_wheel,
            "static_wheel_load": np.full(per_wheel.shape, 60e3),
            "max_pad_force_per_rail": per_rail, "max_ballast_force_per_rail": 0.6 * per_rail})
    ctx = report.Context(xr.open_zarr(path), tmp_path)
    geometry = {}
    with pytest.MonkeyPatch.context() as patch:
        from matplotlib.figure import Figure
        patch.setattr(Figure, "savefig", _measuring_savefig(geometry))
        lines = []
        original = rf.Figures.save
        patch.setattr(rf.Figures, "save", lambda self, fig, *a: (lines.append(
            [(line.get_label(), line.get_color()) for line in fig.axes[0].get_lines()]),
            original(self, fig, *a))[1])
        report._rails(ctx)
    assert set(geometry) == {"rails_peak_contact_force.png", "rails_seat_forces.png"}
    for name, figure in geometry.items():
        for box in figure["legends"]:
            assert not [p for p in figure["points"] if _inside(p, box)], name
    by_wheel = {}
    for label, colour in lines[0]:
        by_wheel.setdefault(label.split(" (")[0], set()).add(colour)
    assert len(by_wheel) == ds.sizes["wheel"] >= 2
    colours = [next(iter(c)) for c in by_wheel.values()]
    assert all(len(c) == 1 for c in by_wheel.values())   # one colour per wheel at every level
    assert min(_delta_e(a, b) for a, b in combinations(colours, 2)) > DISTINCT_COLOURS
