"""A study's plan before it runs (``railsweep run --dry-run``): size, time and store state.

- :func:`load`: a study file and its warnings (``study.StudyWarning``) as lines.
- :func:`estimate`: runs, batches, disk size (uncompressed upper bound of the store's
  variables) and the wall time from the cost of a run measured on this machine
  (``run.measure_run_seconds``: the grid's first, middle and last points, a few hundred time
  steps of each, the kernels warmed first so no compile is timed), scaled by what a cell's
  realisations cost per run when a batch steps them together (``run.measure_cell_ratio``),
  divided over the workers, plus the fixed start-up cost.
- :func:`dry_run`: all of the above, printed; nothing is written (no store, no lock). Its
  batches are the ones the run will use: an existing store's own (kept when it is resumed or
  grown), for a new store the study's ``batch_size`` or, without one, batches sized from the
  measured cost by the rule the run applies (``run.batch_space``).

The plan sits above the run (:mod:`.run`): it times probe runs and asks the store what a run
would do. How runs and the grid are named is in :mod:`.labels`; Ctrl-C in :mod:`.interrupt`.
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np

from .. import package_version
from ..study import overrides
from .. import store as _store
from .labels import header_lines
from .run import (
    COST_PROBE_STEPS,
    batch_space,
    measure_cell_ratio,
    measure_run_seconds,
    plan_store,
    warm_numba_cache,
)
from ..statistics import quantile_label
from ..space import BATCH_SECONDS, RunSpace
from ..study.sections import with_execution
from ..spec import StudySpec
from ..study import StudyWarning, load_study
from ..variables import HISTORY_DIMS, lateral_scalar_summaries

FIXED_COST_S = 7.5            # [s] start-up of `railsweep run` (cluster, imports): README table


def load(path, settings=()) -> tuple[StudySpec, list]:
    """(study with its store resolved, warning lines) of a study file, with the ``--set
    KEY=VALUE`` ``settings`` applied to its table before it is validated
    (:mod:`.overrides`); each setting gets a note line (old and new value)."""
    changes = []

    def override(raw: dict) -> None:
        changes.extend(overrides.apply(raw, settings))

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", StudyWarning)
        study = load_study(path, override if settings else None)
    _store.check_store_path(study.store, study_file=path)
    lines = [f"note: --set {key} = {overrides.words(new)} (the study file: "
             f"{'not set' if old is None else overrides.words(old)})"
             for key, old, new in changes]
    lines += [f"warning: {w.message}" for w in caught if issubclass(w.category, StudyWarning)]
    return study, lines


# --- size and time ----------------------------------------------------------------------------

def store_bytes(study: StudySpec, space: RunSpace) -> int:
    """Upper bound of the store's size: every per-run variable uncompressed (8-byte floats,
    1-byte status); summaries of failed or repeated runs compress far below this."""
    n_wheels = _store.nominal_vehicle(study).n_wheels
    per_run = 8 * (len(_store.SCALAR_SUMMARIES) + n_wheels * len(_store.WHEEL_SUMMARIES)) + 1
    if _store.nominal_rails(study) == 2:
        per_run += 8 * 2 * len(_store.RAIL_SUMMARIES)
    if study.model.lateral is not None:
        per_run += 8 * (len(lateral_scalar_summaries(study))
                        + n_wheels * len(_store.LATERAL_WHEEL_SUMMARIES)
                        + _store.nominal_wheelsets(study) * len(_store.LATERAL_WHEELSET_SUMMARIES))
    time_grid = _store.history_time(study)
    if time_grid is not None:
        widths = {"wheel": n_wheels, "wheelset": _store.nominal_wheelsets(study)}
        per_run += 8 * time_grid.size * sum(widths[HISTORY_DIMS[channel]]
                                            for channel in study.outputs.histories)
    return per_run * space.size


def _size_text(n_bytes: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n_bytes < 1000 or unit == "TB":
            return f"{n_bytes:.3g} {unit}"
        n_bytes /= 1000
    return ""


def _time_text(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def estimate(study: StudySpec, workers: int | None = None, space: RunSpace | None = None) -> dict:
    """Runs, batches, disk size and a wall-time estimate from the cost of a run measured here
    (``run.measure_run_seconds`` after the kernels' warm-up), scaled by what a batch's
    realisations of one cell cost together per run over that cost alone
    (``run.measure_cell_ratio``, ``cell_ratio``: None when they do not run together).
    ``space``: the batches the run will use (an existing store's); None: a new store's, sized as
    the run sizes them (``run.batch_space`` at the measured cost)."""
    workers = study.execution.workers if workers is None else workers
    warm_numba_cache(study)
    seconds = measure_run_seconds(study, RunSpace(study))
    per_run = float(np.mean(seconds)) if seconds else math.nan
    if space is None:
        space = batch_space(study, per_run if seconds else None)
    together = space.chunks[-1]   # a batch's realisations of one cell, which run together
    ratio = measure_cell_ratio(study, together) if seconds else None
    parallel = max(1, min(workers, space.n_batches))
    wall = FIXED_COST_S + space.size * per_run * (1.0 if ratio is None else ratio) / parallel
    return {"runs": space.size, "batches": space.n_batches,
            "batch_runs": math.prod(space.chunks), "bytes": store_bytes(study, space),
            "probe_seconds": seconds, "seconds_per_run": per_run, "workers": parallel,
            "cell_ratio": ratio, "cell_runs": together, "wall_seconds": wall, "space": space}


def store_state(study: StudySpec, path: Path, fresh: bool = False) -> tuple:
    """(what ``railsweep run`` would do with the store, runs it would compute or None when
    refused, the batches it would use or None for a new store's, sized from the measured
    cost, and the done mask of those batches or None), from ``run.plan_store`` (read-only). A
    grown store keeps its batch shape and its completed batches whose region is unchanged
    (``store.kept_batches``, as ``store.grow``); a batch that gains runs is rerun whole."""
    total = RunSpace(study).size
    if fresh and path.exists():
        return "exists; --fresh deletes it and starts over", total, None, None
    try:
        plan = plan_store(study, path, fresh)
    except _store.StoreError as error:
        return f"refused: {' '.join(str(error).split())}", None, None, None
    if plan.action == "new":
        return "does not exist yet (a run creates it)", total, None, None
    if plan.action == "grow":   # the batches store.grow keeps; a batch gaining runs reruns
        changes = "; ".join(f"{name}: {old} -> {new}" for name, old, new in plan.grows)
        grown = RunSpace(study, plan.space.chunks)
        done_old = _store.read_batch_done(path, plan.space.n_batches)
        kept, _ = _store.kept_batches(plan.space, grown, done_old)
        to_run = sum(grown.batch_runs(b) for b in range(grown.n_batches) if not kept[b])
        return (f"exists with {plan.space.size} runs; the run grows it ({changes}), keeping "
                f"{int(kept.sum())} of {grown.n_batches} batches "
                f"({grown.size - to_run} runs)", to_run, grown, kept)
    done = sum(plan.space.batch_runs(b) for b in range(plan.space.n_batches) if plan.done[b])
    return (f"exists: {done} of {plan.space.size} runs done (`railsweep run` resumes it)",
            plan.space.size - done, plan.space, plan.done)


def _runs_line(space: RunSpace, pending: int, done: np.ndarray | None = None) -> str:
    """``runs: N in B batches of up to K[; P still to run in Q batches]``."""
    line = f"runs: {space.size} in {space.n_batches} batches of up to {math.prod(space.chunks)}"
    if pending == space.size or done is None:
        return line
    return line + f"; {pending} still to run in {int((~done).sum())} batches"


def dry_run(study: StudySpec, workers: int | None = None, batch_size: int | None = None,
            out=None, fresh: bool = False, before_probes=None) -> int:
    """Print the plan of a study (see module docstring); writes nothing. Returns 0.

    When ``railsweep run`` would refuse the store, raises its StoreError (the command's
    one-line error, exit 2) without timing anything; when nothing is left to run, says so
    without probe runs. ``before_probes()`` is called right before the probes (the command
    compiles the kernels there on a cold cache, so the probes time runs, not a compile)."""
    out = sys.stdout if out is None else out
    study = with_execution(study, batch_size=batch_size, workers=workers)
    path = Path(study.store)
    for line in header_lines(study):
        print(line, file=out)
    state, pending, space, done = store_state(study, path, fresh)
    print(f"store state: {state}", file=out, flush=True)
    if pending is None:
        raise _store.StoreError(state.removeprefix("refused: ") + " (dry run: nothing written)")
    if pending == 0:
        print(_runs_line(space, pending, done), file=out)
        print(f"disk: at most {_size_text(store_bytes(study, space))} (uncompressed)", file=out)
        print("time: nothing to run (no probe runs)", file=out)
        print("dry run: nothing written", file=out)
        return 0
    if before_probes is not None:
        before_probes()
    print("timing probe runs on this machine ...", file=out, flush=True)
    sized_here = space is None   # a new store: batches sized from the measured cost
    plan = estimate(study, space=space)
    space = plan["space"]
    probes = ", ".join(f"{s:.2f}" for s in plan["probe_seconds"])
    print(_runs_line(space, pending, done), file=out)
    if sized_here and study.execution.batch_size is None:
        print(f"batch size {plan['batch_runs']}: sized from the cost per run below (about "
              f"{BATCH_SECONDS:g} s of work per batch, but a cell's realisations together; at least "
              f"one batch per worker)",
              file=out)
    print(f"disk: at most {_size_text(plan['bytes'])} (uncompressed)", file=out)
    wall = FIXED_COST_S + (plan["wall_seconds"] - FIXED_COST_S) * pending / max(plan["runs"], 1)
    ratio = plan["cell_ratio"]
    together = ("" if ratio is None else
                f"; a cell's {plan['cell_runs']} realisations run together at {ratio:.2f} of that each, "
                f"measured on them")
    print(f"time: about {_time_text(wall)} on {plan['workers']} worker(s) "
          f"({plan['seconds_per_run']:.2f} s per run measured on {COST_PROBE_STEPS} steps of "
          f"{len(plan['probe_seconds'])} probe runs here: {probes} s{together}; plus "
          f"~{FIXED_COST_S:g} s start-up)", file=out)
    until = study.monte_carlo.until
    if until is not None:   # railsweep.pipeline.execute.adaptive
        n = study.monte_carlo.realisations
        more = (space.size * (until.max_realisations - n) / n * plan["seconds_per_run"]
                * (1.0 if ratio is None else ratio) / plan["workers"])
        print(f"until: the run then grows the study until the "
              f"{quantile_label(until.quantile)} of {until.output} is within "
              f"+-{100 * until.half_width:g} % in every cell, up to "
              f"{until.max_realisations} realisations (at most about {_time_text(more)} "
              f"more)", file=out)
    print("dry run: nothing written", file=out)
    return 0


def default_report_dir(store) -> Path:
    """``report`` without ``-o``: ``NAME_report`` next to the store ``NAME.zarr``."""
    store = Path(store)
    return store.parent / f"{store.stem}_report"


def version() -> str:
    return package_version()


