"""``monte_carlo.until = { quantile = 0.95, half_width = 0.02 }``: a study grown until its
Monte-Carlo intervals are narrow enough.

:func:`run_until` runs the study (:func:`run.run_study`), then reads the store: in every grid
cell (every dim but ``realisation``) the distribution-free interval of the ``quantile`` of
``output`` over the ok runs (``statistics.quantile_interval``, the report's), its half-width
relative to the estimate. While the widest cell is wider than ``half_width`` and the
realisations are below ``max_realisations``, the study is grown (``store.grow``: the runs kept
bit for bit) to the realisations the widest cell needs, the half-width taken to shrink like
1 / sqrt(n): n (w / half_width)^2, at least ``statistics.realisations_to_bound(quantile)``
(fewer cannot bound the quantile at all) and at least 25 % more than now, rounded up to whole
batches along ``realisation``, at most ``max_realisations``; and run again.

The store then holds more realisations than the study file says. Running the file again
(:func:`grown_study`) takes the store's realisations when that is the only difference, so it
resumes instead of refusing a "shrink"; any other change is checked as usual.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from .. import statistics as rs
from .. import store as _store
from ..identity import identity, identity_differences
from .run import run_study
from ..spec import StudySpec, UntilSpec

GROWTH_MIN = 1.25   # a grown study has at least this factor more realisations


def until_of(study: StudySpec) -> UntilSpec | None:
    return study.monte_carlo.until


def with_realisations(study: StudySpec, realisations: int) -> StudySpec:
    return replace(study, monte_carlo=replace(study.monte_carlo, realisations=int(realisations)))


def grown_study(study: StudySpec) -> StudySpec:
    """The study at its store's realisations when the store is this study grown by an earlier
    adaptive run (the realisations the only difference, the store's more); else the study."""
    path = Path(study.store)
    if until_of(study) is None or not path.exists():
        return study
    try:
        stored = json.loads(_store.root_attrs(path)["identity"])
    except Exception:   # noqa: BLE001 - not readable here: the run says what is wrong
        return study
    differences = identity_differences(stored, identity(study))
    if (len(differences) == 1 and differences[0][0] == "monte_carlo.realisations"
            and isinstance(differences[0][1], int) and differences[0][1] > differences[0][2]):
        return with_realisations(study, differences[0][1])
    return study


def widest_cell(path, until: UntilSpec) -> tuple[float, int]:
    """(largest relative half-width of the quantile's interval over the grid cells, NaN when a
    cell cannot bound it yet; the realisations per cell)."""
    import xarray as xr
    ds = xr.open_zarr(path)
    values = ds[until.output].where(ds["status"] == 0)
    others = [d for d in values.dims if d != "realisation"]
    stacked = np.asarray(values.transpose(*others, "realisation").values, float)
    n = stacked.shape[-1]
    estimate, low, high, _ = rs.quantile_interval(stacked, until.quantile)
    with np.errstate(invalid="ignore", divide="ignore"):
        relative = (high - low) / 2.0 / np.abs(estimate)
    relative = np.asarray(relative, float).reshape(-1)
    if not relative.size or not np.all(np.isfinite(relative)):
        return math.nan, n
    return float(relative.max()), n


def next_realisations(width: float, n: int, until: UntilSpec, chunk: int) -> int:
    """The realisations the widest cell needs (module docstring)."""
    needed = rs.realisations_to_bound(until.quantile)
    if math.isfinite(width):
        needed = max(needed, math.ceil(n * (width / until.half_width) ** 2))
    needed = max(needed, math.ceil(n * GROWTH_MIN))
    needed = math.ceil(needed / chunk) * chunk
    return int(min(needed, until.max_realisations))


def _realisation_chunk(path) -> int:
    attrs = _store.root_attrs(path)
    dims = attrs["batch_dims"]
    dims = json.loads(dims) if isinstance(dims, str) else dims
    return int(attrs["batch_chunks"][list(dims).index("realisation")])


def _words(until: UntilSpec) -> str:
    return (f"{rs.quantile_label(until.quantile)} of {until.output} within "
            f"+-{100 * until.half_width:g} %")


def run_until(study: StudySpec, out, **run_kwargs):
    """Run the study, growing it until its intervals are narrow enough (module docstring);
    returns the last run's summary. ``run_kwargs``: :func:`run.run_study`'s."""
    until = until_of(study)
    study = grown_study(study)
    fresh = run_kwargs.pop("fresh", False)
    while True:
        summary = run_study(study, out=out, fresh=fresh, **run_kwargs)
        fresh = False
        if summary.batches_failed or summary.runs_done < summary.runs_total:
            return summary   # not all runs stored: rerun first
        width, n = widest_cell(summary.store, until)
        said = "not bounded yet" if not math.isfinite(width) else f"+-{100 * width:.2g} %"
        if math.isfinite(width) and width <= until.half_width:
            print(f"until: {_words(until)} reached: widest cell {said} at {n} realisations",
                  file=out, flush=True)
            return summary
        if n >= until.max_realisations:
            print(f"until: {_words(until)} not reached: widest cell {said} at {n} "
                  f"realisations, the most monte_carlo.until.max_realisations allows",
                  file=out, flush=True)
            return summary
        grown = next_realisations(width, n, until, _realisation_chunk(summary.store))
        print(f"until: {_words(until)}: widest cell {said} at {n} realisations; growing to "
              f"{grown}", file=out, flush=True)
        study = with_realisations(study, grown)
