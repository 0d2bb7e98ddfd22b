"""Running a study on Dask: pure batches, the default cluster, progress, resume.

A batch is a pure function of (study, batch index): it rebuilds the study's run space, runs
every grid point of its block and writes exactly its own chunk-aligned region of the store,
then marks itself done (``batch_done``). Each run's irregularity is
``irregularity.sample(psd, length, seed, realisation, band, dx)`` with ``length`` the rail
length of the run geometry, so a result does not depend on worker count, batch size or order.

Default cluster: ``LocalCluster(n_workers=2, threads_per_worker=1, processes=True)`` with
NUMBA_NUM_THREADS, OMP_NUM_THREADS, MKL_NUM_THREADS and OPENBLAS_NUM_THREADS = 1 in every
worker, and glibc's MALLOC_TRIM_THRESHOLD_ and MALLOC_MMAP_THRESHOLD_ set so that a worker
reuses freed memory (``WORKER_ENV``, in the environment a worker process starts with); the
workers import the modules a batch needs while they start (preload
:mod:`railsweep.pipeline.execute.workerinit`). The Numba cache is warmed in this process (one short
run) while the cluster starts and **before** any worker runs a kernel (no task is submitted
earlier): several processes compiling the same cached functions at once can crash. A new
store of a study without ``execution.batch_size`` has its batches sized right after that
warm-up from the cost of a run measured here (:func:`measure_run_seconds`: a few hundred steps
of three probe runs; ``space.batch_runs``: about BATCH_SECONDS of work per batch and at least
one batch per worker), so a study of two or more runs keeps both default workers busy, and
Ctrl-C (every batch written is kept) waits on seconds of work, not minutes. The progress bar
moves per finished run: each batch tells its runs as they finish (a cell's realisations
together), through a Dask topic from a worker (:func:`run_batch`, :class:`RunsBar`). A local
study with a single batch left to compute runs it in this process instead, with no cluster (a
cluster would only add its start-up; this process keeps the malloc settings it started with).
The cluster closes quietly (:func:`close_cluster`). With ``scheduler="tcp://host:port"`` an
existing cluster runs the batches; its workers must see the store path and import this
railsweep, and have the environment they were started with (:func:`connect`).

A run that fails (``res.ok`` False, or an exception inside the run) is recorded with its status
code and NaN summaries; the study goes on.

Faults: one ``railsweep run`` writes a store at a time (``store.StoreLock``, taken before
anything else; a killed run's lock is taken over). Every batch carries the study hash and the
lock's token, and writes nothing once its run is over (see ``store``); an existing store is
checked against the study's identity (resumed, grown, or refused naming what changed) and its
completed batches for damage (rerun) before anything is computed. With ``--scheduler`` the
whole connection is bounded (``CONNECT_TIMEOUT_S``, handshake included). A batch that raises is retried by Dask
(``BATCH_RETRIES``), and a batch whose worker dies is rerun by the scheduler: batches are pure
and rewrite their whole region, so a rerun gives the same bytes. A batch whose write fails
(full disk, ...) resets its region and is reported in one line; the study goes on and a rerun
writes only the missing batches.
"""

from __future__ import annotations

import contextlib
import datetime
import importlib.util
import math
import os
import shutil
import sys
import threading
import time
import traceback
from concurrent.futures import CancelledError, Future
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from railsweep.kernels import warmup  # standard library only at import

from .. import faults
from . import workerinit
from .. import store as _store
from ..build import build
from ..errors import ClusterError
from .interrupt import INTERRUPTED, WORKER_PRELOAD, quiet_close
from .labels import failure_line
from ..space import BATCH_SECONDS, KMH, RunSpace, batch_runs, batch_shape, probe_indices
from ..study.sections import with_execution
from ..spec import StudySpec
from ..identity import identity
from ..validation import one_line
from ..variables import (HISTORY_DIMS, LATERAL_HISTORY_CHANNELS, LATERAL_STORED_FROM,
                         STORED_FROM, lateral_scalar_summaries)

HEAP_KEEP_BYTES = 1 << 31      # freed memory a worker keeps for reuse (see WORKER_ENV)
HEAP_MMAP_BYTES = 32 << 20     # allocations above this size are mapped apart (glibc's maximum)
WORKER_ENV = {
    "NUMBA_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    # glibc malloc, read when the process starts: a worker reuses the memory of the previous
    # runs' histories instead of returning it to the system after every run (Dask's nanny sets
    # MALLOC_TRIM_THRESHOLD_ = 64 kB). A run's recorder allocates tens of MB that the kernel
    # then writes for the first time, and on this VM a first touch costs about 7 ms per MB (a
    # 24 000-step standard-case run: 0.3-0.5 s of page faults in a 0.7-1.4 s run); memory
    # freed into the heap is reused without them. A worker keeps at most its peak. Other C
    # libraries ignore both.
    "MALLOC_TRIM_THRESHOLD_": str(HEAP_KEEP_BYTES),
    "MALLOC_MMAP_THRESHOLD_": str(HEAP_MMAP_BYTES),
}
MESSAGES_KEPT = 5    # failure messages a batch sends back (the codes of all runs are stored)
MESSAGES_SHOWN = 10  # failure messages printed per session
BATCH_RETRIES = 2    # Dask retries of a batch that raised (batches are pure, writes idempotent)
CONNECT_TIMEOUT_S = 20.0   # bound on reaching an existing scheduler, handshake included
HANDSHAKE_MARGIN_S = 0.2   # of it, left to the handshake once distributed's connection retries end
DAF_SANITY_BOUND = 10.0    # a DAF above this is flagged (run_warnings); measured wheel-flat
                           # impacts, the harshest common case, stay below ~5
OUT_OF_CONTACT_FRACTION = 0.5   # a wheel out of contact longer than this share of the window
WORKERLESS_TIMEOUT_S = 60.0   # a cluster without any worker this long: the run ends
WATCHDOG_POLL_S = 1.0         # how often the run asks the scheduler for its workers
SPAWN_WAIT_S = 5.0       # bound on waiting for the LocalCluster's worker processes to start
INLINE_MAX_BATCHES = 1   # a local run with at most this many batches to compute runs them in
                         # its own process: one batch has nothing to share out, and a cluster
                         # would cost seconds of start-up


# --- one run ----------------------------------------------------------------------------------



@dataclass
class RunOutcome:
    status: int
    message: str
    values: dict = field(default_factory=dict)   # variable -> scalar or per-wheel array


def _nan_extreme(values: np.ndarray, how) -> float:
    finite = values[np.isfinite(values)]
    return float(how(finite)) if finite.size else math.nan


def summarise(result, vehicle) -> dict:
    """Store variables of one run from its SimulationResult: each store form of the run's
    summaries (``railsweep.pipeline.variables.STORED_FROM``: the max / min over wheels, NaN
    wheels left out, or the run's value), the static wheel loads from ``vehicle``; the
    per-rail forms on two-rail runs only."""
    s = {**result.summaries(), "static_wheel_load": np.asarray(vehicle.wheel_loads, float)}
    out = _stored_forms(s, STORED_FROM)
    if getattr(result, "lateral", None) is not None:
        out.update(summarise_lateral(result, vehicle))
    return out


def _stored_forms(summaries: dict, stored_from: dict) -> dict:
    out = {}
    for name, (run_name, over) in stored_from.items():
        if run_name not in summaries:          # per-rail summaries of a one-rail run
            continue
        value = np.asarray(summaries[run_name], float)
        if over:
            out[name] = _nan_extreme(value, np.max if over == "max" else np.min)
        else:
            out[name] = float(value) if value.ndim == 0 else value
    return out


def summarise_lateral(result, vehicle) -> dict:
    """The store forms (``variables.LATERAL_STORED_FROM``) of the lateral run's summaries
    (``railsweep.kernels.lateral_summaries``: over the vertical run's evaluation window, the
    axle loads from ``vehicle``'s static wheel loads), and a two-way coupled run's passes."""
    from railsweep.kernels.lateral_summaries import lateral_summaries
    summaries = lateral_summaries(result.lateral, result.setup.window, vehicle.wheel_loads)
    out = _stored_forms(summaries, LATERAL_STORED_FROM)
    if result.lateral.coupling == "two_way":   # variables.COUPLING_SUMMARIES
        out["coupling_passes"] = float(result.lateral.passes)
    return out


_STABILITY_LAYERS = ("pad_lateral_stiffness", "pad_lateral_damping", "sleeper_mass",
                     "ballast_lateral_stiffness", "ballast_lateral_damping")
_stability_cache: dict = {}   # {(track kind, vehicle, load, track layers): (v_c, f_c) or None}


def stability_values(options, vehicle, speed: float, kind: str, track) -> dict:
    """The STABILITY_SUMMARIES of one run (``variables``): the linear critical speed [m/s] and
    hunting frequency [Hz] of its lateral vehicle (``options``: the run's LateralOptions) at the
    vertical ``vehicle``'s mean static axle load, on rigid track (``kind`` "rigid") or on the
    flexible lateral track (``options.track``, else the one under the vertical ``track``), from
    :func:`railsweep.kernels.lateral_stability.search_critical_speeds`, and the run's
    ``speed`` [m/s] over it; NaN when none lies in the searched speeds or the search did not
    converge (the flexible track's Newton iteration). Computed once per
    process for each vehicle, load and track (the realisations and speeds of a cell share it)."""
    from railsweep.kernels import lateral_stability
    from railsweep.kernels.lateral_run import lateral_track_like
    lateral = options.vehicle
    axle_load = float(np.mean(np.asarray(vehicle.wheel_loads, float).reshape(-1, 2).sum(axis=1)))
    flexible = None
    if kind == "flexible":
        flexible = options.track if options.track is not None else lateral_track_like(track)
    key = (kind, lateral.name, lateral.mass.tobytes(), lateral.damping.tobytes(),
           lateral.stiffness.tobytes(), repr(lateral.geometry), axle_load,
           None if flexible is None else (flexible.rail, flexible.beam, flexible.sleeper_spacing,
                                          *(np.asarray(flexible.layer(name), float).tobytes()
                                            for name in _STABILITY_LAYERS)))
    if key not in _stability_cache:
        try:
            rigid, on_track = lateral_stability.search_critical_speeds(lateral, axle_load, flexible)
            found = rigid if kind == "rigid" else on_track
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):   # Newton / Brent failed
            found = None
        _stability_cache[key] = None if isinstance(found, str) else found
    found = _stability_cache[key]
    critical, frequency = (math.nan, math.nan) if found is None else found
    return {"critical_speed": float(critical), "hunting_frequency": float(frequency),
            "speed_over_critical": float(speed / critical)}


def resample_histories(result, channels, time_grid: np.ndarray) -> dict:
    """Histories of the named channels on the common time grid (linear; NaN after the end):
    the vertical run's, and the lateral run's (``LATERAL_HISTORY_CHANNELS``) from its own
    result."""
    out = {}
    lateral = [c for c in channels if c in LATERAL_HISTORY_CHANNELS]
    for ds, names in ((result.to_xarray(), [c for c in channels if c not in lateral]),
                      (result.lateral.to_xarray() if lateral else None, lateral)):
        if not names:
            continue
        t = ds["time"].values
        inside = time_grid <= t[-1] + 1e-12
        for channel in names:
            values = ds[channel].values
            grid = np.full((time_grid.size, values.shape[1]), np.nan)
            for w in range(values.shape[1]):
                grid[inside, w] = np.interp(time_grid[inside], t, values[:, w])
            out[channel] = grid
    return out


def error_outcome(error: Exception, invalid=(ValueError,), located: bool = False) -> RunOutcome:
    """The RunOutcome of a run that raised: INVALID_PARAMETERS for the ``invalid`` errors (an
    input the model or the kernel refused), RUN_EXCEPTION otherwise (``located``: with the
    file and line it was raised at)."""
    text = f"{type(error).__name__}: {error}"
    if isinstance(error, invalid):
        return RunOutcome(_store.INVALID_PARAMETERS, text)
    if located:
        where = traceback.extract_tb(error.__traceback__)[-1]
        text += f" ({Path(where.filename).name}:{where.lineno})"
    return RunOutcome(_store.RUN_EXCEPTION, text)


def run_point(study: StudySpec, point, profiles: dict | None = None,
              time_grid: np.ndarray | None = None) -> RunOutcome:
    """Run one grid point; failures come back as a status code and a message, never raise."""
    from railsweep.kernels import simulate
    try:
        track, vehicle, kwargs = build(study, point, profiles)
    except Exception as error:   # noqa: BLE001 - one bad run must not stop the study
        return error_outcome(error, invalid=(ValueError, TypeError))
    try:
        result = simulate(track, vehicle, **kwargs)
    except Exception as error:   # noqa: BLE001
        return error_outcome(error, located=True)
    return _outcome(result, vehicle, study, time_grid, kwargs.get("lateral"))


def _outcome(result, vehicle, study: StudySpec, time_grid, lateral_options=None) -> RunOutcome:
    """The RunOutcome of a finished simulation (as :func:`run_point` makes it); a lateral
    study's run whose lateral run failed has the status LATERAL_FAILED and the lateral
    kernel's reason; with ``[model.lateral] stability`` its :func:`stability_values` (of
    ``lateral_options``, the run's LateralOptions)."""
    if not result.ok:
        return RunOutcome(int(result.status), result.reason)
    lateral = getattr(result, "lateral", None)
    if lateral is not None and not lateral.ok:
        return RunOutcome(_store.LATERAL_FAILED, f"lateral run: {lateral.reason}")
    values = summarise(result, vehicle)
    if study.model.lateral is not None and study.model.lateral.stability is not None:
        values.update(stability_values(lateral_options, vehicle, result.setup.speed,
                                       study.model.lateral.stability, result.setup.track))
    if time_grid is not None:
        values.update(resample_histories(result, study.outputs.histories, time_grid))
    return RunOutcome(_store.OK, "", values)


def _cell_key(point) -> str:
    """The grid cell of a point: everything but the realisation (runs of one cell share the
    track, vehicle, speed and time step, hence the step matrix)."""
    return repr(point.cell())


def run_points(study: StudySpec, points: list, profiles: dict | None = None,
               time_grid: np.ndarray | None = None, fallbacks: list | None = None,
               on_runs=None) -> list:
    """:func:`run_point` of every point, in order. The realisations of one grid cell (points
    equal but for the realisation) run together through the batched kernel
    (``railsweep.kernels.batched``, bit-identical to the single-run kernel) when their
    prepared runs share the step matrix; other points (a Sobol sample is its own cell) and any
    group that cannot be batched take the single-run path (every point does with the
    environment variable RAILSWEEP_SINGLE_RUNS=1, for comparisons). With ``[model] moving_window`` the
    batched kernel marches the cell on the moving window
    (:func:`railsweep.kernels.drive.march`). A cell whose batched run raised
    runs one by one too, and ``fallbacks`` (a list) receives the error's line, so the run
    counts and reports it. ``on_runs(n)``, when given, is told each time runs finish (a run
    of the single-run path, or the realisations of a cell that ran together)."""
    cells = {}
    for i, point in enumerate(points):
        cells.setdefault(_cell_key(point), []).append(i)
    outcomes = [None] * len(points)
    single_runs = os.environ.get(SINGLE_RUNS_ENV) == "1"
    for members in cells.values():
        batch = None
        if len(members) > 1 and not single_runs:
            batch, failed = _run_realisations(study, [points[i] for i in members], profiles,
                                              time_grid)
            if failed and fallbacks is not None:
                fallbacks.append(failed)
        if batch is None:
            batch = []
            for i in members:
                batch.append(run_point(study, points[i], profiles, time_grid))
                if on_runs is not None:
                    on_runs(1)
        elif on_runs is not None:
            on_runs(len(members))
        for i, outcome in zip(members, batch):
            outcomes[i] = outcome
    return outcomes


def _run_realisations(study: StudySpec, points: list, profiles, time_grid):
    """(outcomes, None) of the realisations of one cell through the batched kernel; (None,
    None) when they cannot be batched (they do not share a step matrix, or building a run
    raised what the single-run path reports in its own words); (None, the error's line) when
    the batched kernel itself raised. The caller runs the last two one by one. Per-run input
    errors give the outcome :func:`run_point` gives."""
    from railsweep.kernels import drive
    from railsweep.kernels.simulation import prepare, warn_rigid_reimpacts
    outcomes = [None] * len(points)
    members, setups, vehicles, laterals = [], [], [], []
    for i, point in enumerate(points):
        try:
            track, vehicle, kwargs = build(study, point, profiles)
        except (ValueError, TypeError) as error:
            outcomes[i] = error_outcome(error, invalid=(ValueError, TypeError))
            continue
        except Exception:   # noqa: BLE001 - the single-run path reports it in its own words
            return None, None
        options = dict(kwargs)
        speed = options.pop("speed")
        lateral = options.pop("lateral", None)   # run after the vertical one, as simulate does
        try:
            setups.append(prepare(track, vehicle, speed, **options))
        except ValueError as error:
            outcomes[i] = error_outcome(error)
            continue
        except Exception:   # noqa: BLE001 - the single-run path reports it in its own words
            return None, None
        members.append(i)
        vehicles.append(vehicle)
        laterals.append(lateral)
    if len(setups) < 2:
        return None, None
    try:
        drive.check_shared_step_matrix(setups)
    except ValueError:   # the runs do not share the step matrix: one by one
        return None, None
    try:
        # the store keeps summaries and per-wheel histories only: no support histories
        # (tens of MB per run, written and first touched for nothing)
        results = drive.march(setups, batched=True, support_histories=time_grid is not None)
    except Exception as error:   # noqa: BLE001 - counted, reported; the runs go one by one
        return None, f"{type(error).__name__}: {one_line(error)}"
    def solve(batch):   # the vertical runs again (two-way coupling), as the first time
        return drive.march(batch, batched=True, support_histories=time_grid is not None)

    results = _lateral_runs(setups, results, laterals, solve)
    for i, setup, result, vehicle, lateral in zip(members, setups, results, vehicles, laterals):
        if lateral is not None and result.ok and result.lateral is None:
            from railsweep.kernels.coupling import couple
            try:   # the batch could not take it: alone, so its own error is reported
                result, = couple([setup], [result], [lateral], solve)
            except Exception as error:   # noqa: BLE001 - one bad run must not stop the study
                outcomes[i] = error_outcome(error)
                continue
        warn_rigid_reimpacts(result)
        outcomes[i] = _outcome(result, vehicle, study, time_grid, lateral)
    return outcomes, None


def _lateral_runs(setups: list, results: list, laterals: list, solve) -> list:
    """The vertical results of a cell's runs with the lateral runs of those that ran
    (``result.lateral``), stepped together (``coupling.couple``: a two-way coupled run's last
    vertical result in its place, ``solve(setups)`` its vertical solver); the results as they
    were, without lateral runs, where that raised, for the caller to run them one by one. A
    cell without lateral runs does not import the lateral kernels (their SciPy parts)."""
    if all(lateral is None for lateral in laterals):
        return results
    from railsweep.kernels.coupling import couple
    try:
        return couple(setups, results, laterals, solve)
    except Exception:   # noqa: BLE001 - each run alone says what is wrong with it
        for result in results:
            result.lateral = None
        return results


# --- one batch --------------------------------------------------------------------------------

SINGLE_RUNS_ENV = "RAILSWEEP_SINGLE_RUNS"   # "1": every run through the single-run path
                                           # (benchmarks/bench_throughput.py --paths compares)


def compute_batch(study: StudySpec, space: RunSpace, batch: int,
                  on_runs=None) -> tuple[dict, dict]:
    """Run one batch; returns (arrays for the store, report). ``on_runs(n)``: told as runs
    finish (:func:`run_points`)."""
    start = time.perf_counter()
    region = space.batch_region(batch)
    block = tuple(s.stop - s.start for s in region.values())
    offset = tuple(s.start for s in region.values())
    n_wheels = _store.nominal_vehicle(study).n_wheels
    time_grid = _store.history_time(study)
    arrays = {name: np.full(block, np.nan) for name in _store.SCALAR_SUMMARIES}
    for name in _store.WHEEL_SUMMARIES:
        arrays[name] = np.full(block + (n_wheels,), np.nan)
    per_rail = _store.nominal_rails(study) == 2
    for name in (_store.RAIL_SUMMARIES if per_rail else ()):
        arrays[name] = np.full(block + (2,), np.nan)
    lateral = study.model.lateral is not None
    for name in lateral_scalar_summaries(study):
        arrays[name] = np.full(block, np.nan)
    for name in (_store.LATERAL_WHEEL_SUMMARIES if lateral else ()):
        arrays[name] = np.full(block + (n_wheels,), np.nan)
    n_wheelsets = _store.nominal_wheelsets(study)
    for name in (_store.LATERAL_WHEELSET_SUMMARIES if lateral else ()):
        arrays[name] = np.full(block + (n_wheelsets,), np.nan)
    for channel in study.outputs.histories:
        width = n_wheels if HISTORY_DIMS[channel] == "wheel" else n_wheelsets
        arrays[channel] = np.full(block + (time_grid.size, width), np.nan)
    arrays["status"] = np.full(block, _store.NOT_RUN, dtype="int8")
    failures, messages = {}, []
    profiles = {}
    indices = list(space.batch_indices(batch))
    fallbacks = []
    outcomes = run_points(study, [space.point(index) for index in indices], profiles, time_grid,
                          fallbacks, on_runs)
    for index, outcome in zip(indices, outcomes):
        local = tuple(i - o for i, o in zip(index, offset))
        arrays["status"][local] = outcome.status
        if outcome.status != _store.OK:
            failures[outcome.status] = failures.get(outcome.status, 0) + 1
            if len(messages) < MESSAGES_KEPT:
                messages.append((index, outcome.status, outcome.message))
            continue
        for name, value in outcome.values.items():
            value = np.asarray(value, float)
            if name in _store.RAIL_SUMMARIES:
                if not per_rail:
                    continue
                if value.shape != (2,):
                    raise RuntimeError(f"{name}: run gave {value.shape}, store has 2 rails")
            elif name in _store.LATERAL_WHEELSET_SUMMARIES or HISTORY_DIMS.get(name) == "wheelset":
                if value.shape[-1:] != (n_wheelsets,):   # a summary, or (time, wheelset)
                    raise RuntimeError(f"{name}: run gave {value.shape}, store has "
                                       f"{n_wheelsets} wheelsets")
            elif value.shape[-1:] != (n_wheels,) and value.ndim:
                raise RuntimeError(f"{name}: run gave {value.shape}, store has {n_wheels} wheels")
            arrays[name][local] = value
    report = {"batch": batch, "runs": int(np.prod(block)), "failures": failures,
              "messages": messages, "fallbacks": fallbacks,
              "seconds": time.perf_counter() - start}
    return arrays, report


def plausibility(study: StudySpec, space: RunSpace, batch: int, arrays: dict) -> np.ndarray:
    """``run_warnings`` bits of a batch's ok runs, from their summaries: OUT_OF_CONTACT when a
    wheel is out of contact for more than OUT_OF_CONTACT_FRACTION of the evaluation window's
    duration (evaluation_length / speed), DAF_ABOVE_BOUND when the DAF exceeds
    DAF_SANITY_BOUND. Failed runs get no flags (their status says why)."""
    region = space.batch_region(batch)
    offset = tuple(s.start for s in region.values())
    flags = np.zeros(arrays["status"].shape, "int8")
    loss = arrays.get("contact_loss_time_per_wheel")
    daf = arrays.get("dynamic_amplification")
    for index in space.batch_indices(batch):
        local = tuple(i - o for i, o in zip(index, offset))
        if arrays["status"][local] != _store.OK:
            continue
        speed = space.point(index)["speed_kmh"] * KMH
        window = study.model.geometry.evaluation_length / speed
        if loss is not None and np.nanmax(np.append(loss[local], 0.0)) > (
                OUT_OF_CONTACT_FRACTION * window):
            flags[local] |= _store.OUT_OF_CONTACT
        if daf is not None and np.isfinite(daf[local]) and daf[local] > DAF_SANITY_BOUND:
            flags[local] |= _store.DAF_ABOVE_BOUND
    return flags


def run_batch(study_json: str, batch: int, store_path: str, batch_chunks,
              study_hash: str | None = None, token: str | None = None,
              runs_topic: str | None = None, on_runs=None) -> dict:
    """The Dask task: compute one batch and write its region, then its ``batch_done`` flag.

    With ``token`` (the run's lock token) the write happens only while that run still holds the
    store and the store is the study's (``study_hash``); otherwise the results are discarded
    and the report says so (``discarded``). Runs finished inside the batch are told as they
    finish, so the progress bar moves per run: ``on_runs(batch, n)`` in the command's own
    process, or on a Dask worker an event ``[batch, n]`` under ``runs_topic``
    (``Worker.log_event``, which the command's client subscribes to)."""
    study = StudySpec.from_json(study_json)
    space = RunSpace(study, tuple(batch_chunks))
    arrays, report = compute_batch(study, space, batch, _runs_teller(batch, runs_topic, on_runs))
    arrays["run_warnings"] = plausibility(study, space, batch, arrays)
    report["warnings"] = int((arrays["run_warnings"] != 0).sum())
    faults.hold_batch(study.name, batch, "waiting")
    try:
        _store.write_batch(store_path, space, batch, arrays, study_hash=study_hash, token=token)
    except _store.StaleBatch as error:
        report["discarded"] = str(error)
    faults.hold_batch(study.name, batch, "ended")
    return report


def _runs_teller(batch: int, runs_topic: str | None, on_runs):
    """``tell(n)`` of a batch's finished runs (see :func:`run_batch`), or None."""
    if on_runs is not None:
        return lambda n: on_runs(batch, n)
    if runs_topic is None:
        return None
    try:
        from distributed import get_worker
        worker = get_worker()
    except (ImportError, ValueError):   # not on a Dask worker: nobody to tell
        return None

    def tell(n: int) -> None:
        with contextlib.suppress(Exception):   # progress only: never fail the batch
            worker.log_event(runs_topic, [int(batch), int(n)])
    return tell


class RunsBar:
    """The progress bar of a run, moved per finished run: runs told by the batches as they
    finish (:meth:`runs`, from any thread) and the rest of a batch when its report comes
    (:meth:`batch_over`), a batch never counted beyond its own runs (a retried batch tells its
    runs again). One lock orders the bar's updates and the lines written above it."""

    def __init__(self, bar, space: RunSpace):
        self.bar, self.space = bar, space
        self.shown = {}
        self.lock = threading.Lock()

    def runs(self, batch: int, n: int) -> None:
        with self.lock:
            self._add(int(batch), int(n))

    def batch_over(self, batch: int) -> None:
        with self.lock:
            self._add(int(batch), self.space.batch_runs(int(batch)))

    def _add(self, batch: int, n: int) -> None:
        before = self.shown.get(batch, 0)
        step = max(0, min(n, self.space.batch_runs(batch) - before))
        if step:
            self.shown[batch] = before + step
            self.bar.update(step)

    def event(self, event) -> None:
        """A Dask topic event ``(timestamp, [batch, n])`` (``Client.subscribe_topic``)."""
        with contextlib.suppress(Exception):
            batch, n = event[1]
            self.runs(batch, n)

    def write(self, text: str, file=None) -> None:
        with self.lock:
            self.bar.write(text, file=file)


# --- the study --------------------------------------------------------------------------------

WARM_UP_GEOMETRY = dict(warmup.SHORT, record_every=1)   # a run of a few ms


def warm_numba_cache(study: StudySpec) -> None:
    """Compile (or load from the cache) the kernels in this process with one short run of the
    study's own model, falling back to a generic quarter-bogie run; and, when the study's
    batches hold several realisations of a grid cell (:func:`run_points` runs them through the
    batched kernel), the batched kernel too, with two short realisations of its first cell. So
    after a change of the kernels' sources the workers load what this process compiled
    instead of each compiling it at once (measured: 11.6 s for the batched kernel alone)."""
    from railsweep.kernels import simulate
    space = RunSpace(study)
    point = space.point((0,) * len(space.shape))
    try:
        track, vehicle, kwargs = build(study, point)
        kwargs.update(WARM_UP_GEOMETRY, irregularity=None)
        simulate(track, vehicle, **kwargs)
    except Exception:   # noqa: BLE001 - the warm-up only needs the kernels compiled
        warmup.warm("single")   # the generic quarter-bogie run of `railsweep compile`
        return
    if "realisation" in space.names and space.chunks[space.names.index("realisation")] > 1:
        _warm_batched(study, space)


def _prepared(study: StudySpec, point, **overrides) -> tuple:
    """(the prepared vertical run, its LateralOptions or None) of a grid point as a batch builds
    it (:func:`~railsweep.pipeline.build.build`, then ``simulation.prepare``; ``overrides`` join
    the options): what the warm-up and the cost probes run."""
    from railsweep.kernels.simulation import prepare
    track, vehicle, kwargs = build(study, point)
    options = dict(kwargs, **overrides)
    lateral = options.pop("lateral", None)
    return prepare(track, vehicle, options.pop("speed"), **options), lateral

def _warm_batched(study: StudySpec, space: RunSpace) -> None:
    """Two short realisations of the grid's first cell through the batched kernel (as
    :func:`_run_realisations` prepares them); any failure is left to the batches."""
    from railsweep.kernels import drive
    axis = space.names.index("realisation")
    setups = []
    try:
        for realisation in (0, 1):
            index = [0] * len(space.shape)
            index[axis] = realisation
            setups.append(_prepared(study, space.point(tuple(index)), **WARM_UP_GEOMETRY)[0])
        drive.check_shared_step_matrix(setups)
        drive.march(setups, batched=True)
    except Exception:   # noqa: BLE001 - not batchable: the batches take the single-run path
        pass


COST_PROBE_STEPS = 300   # time steps of each timed probe run (a fraction of a whole run)


def measure_run_seconds(study: StudySpec, space: RunSpace | None = None) -> list:
    """[s] the cost of one run at each of the grid's probe points (``space.probe_indices``),
    measured here without running whole runs: a point's run is built and prepared as a batch
    builds it (timed), one step of it runs untimed (loading any kernel the warm-up did not, so
    no compile is timed) and then timed (t_1: the static equilibrium, the recorder, one step),
    then COST_PROBE_STEPS = k of its n steps (t_k), and the run costs t_1 + (t_k - t_1)(n - 1)
    / (k - 1) (t_k itself when k = n). The first steps compute the first influence columns
    and cost more than the average step, so this errs high. A point that cannot be built or
    run is left out (its batch reports it). Call after :func:`warm_numba_cache`."""
    import dataclasses

    from railsweep.kernels.solve import run_prepared
    space = RunSpace(study) if space is None else space
    seconds = []
    for index in probe_indices(space):
        try:
            start = time.perf_counter()
            setup, lateral = _prepared(study, space.point(index))
            built = time.perf_counter() - start
            one_step = dataclasses.replace(setup, n_steps=1)
            first = run_prepared(one_step)
            start = time.perf_counter()
            run_prepared(one_step)
            fixed = time.perf_counter() - start
            steps = min(setup.n_steps, COST_PROBE_STEPS)
            start = time.perf_counter()
            result = run_prepared(dataclasses.replace(setup, n_steps=steps))
            stepping = time.perf_counter() - start
            sideways = 0.0
            if lateral is not None and result.ok:   # its steps timed alike, scaled to n
                from railsweep.kernels.lateral_run import run_from_vertical
                run_from_vertical(first, lateral)
                start = time.perf_counter()
                run_from_vertical(result, lateral)
                sideways = (time.perf_counter() - start) * setup.n_steps / steps
        except Exception:   # noqa: BLE001 - the batch that runs this point reports it
            continue
        if steps < setup.n_steps:
            stepping = fixed + max(stepping - fixed, 0.0) * (setup.n_steps - 1) / (steps - 1)
        passes = 1
        if lateral is not None and lateral.coupling == "two_way":
            from railsweep.kernels.coupling import EXPECTED_PASSES
            passes = EXPECTED_PASSES
        seconds.append(built + passes * (stepping + sideways))
    return seconds


def measure_cell_ratio(study: StudySpec, realisations: int, space: RunSpace | None = None) -> float | None:
    """The cost of a grid cell's first ``realisations`` runs stepped together, per run, over the
    cost of one of them alone: the first probe point's cell, COST_PROBE_STEPS steps of each run,
    the vertical runs through the batched kernel and their lateral runs (a ``[model.lateral]``
    study) through the lateral batch, as :func:`run_points` runs a batch's cell, timed here after
    an untimed step of each way (the kernels loaded); at most 1. None when the study has one
    realisation a cell or its cell's runs cannot go together (a batch then runs them one by
    one). What the estimate of a study's wall time scales the cost of a run alone by."""
    import dataclasses

    from railsweep.kernels import drive
    from railsweep.kernels.solve import run_prepared
    space = RunSpace(study) if space is None else space
    if realisations < 2 or space.shape[-1] < 2:
        return None
    cell = probe_indices(space)[0][:-1]
    setups, laterals = [], []
    try:
        for r in range(min(int(realisations), space.shape[-1])):
            setup, lateral = _prepared(study, space.point(cell + (r,)))
            laterals.append(lateral)
            setups.append(dataclasses.replace(setup, n_steps=min(setup.n_steps, COST_PROBE_STEPS)))
        drive.check_shared_step_matrix(setups)
        lateral_runs = any(lateral is not None for lateral in laterals)
        if lateral_runs:   # the lateral kernels (and their SciPy parts) for a lateral study only
            from railsweep.kernels.coupling import lateral_pass
            from railsweep.kernels.lateral_run import run_from_vertical

        def alone(steps=None):
            setup = setups[0] if steps is None else dataclasses.replace(setups[0], n_steps=steps)
            result = run_prepared(setup)
            if laterals[0] is not None and result.ok:
                run_from_vertical(result, laterals[0])

        def together(steps=None):   # one pass of each way, as alone (two-way runs: each pass alike)
            batch = setups if steps is None else [dataclasses.replace(s, n_steps=steps) for s in setups]
            results = drive.march(batch, batched=True, support_histories=False)
            if lateral_runs:
                lateral_pass(results, laterals)

        alone(1)
        together(1)
        start = time.perf_counter()
        alone()
        one = time.perf_counter() - start
        start = time.perf_counter()
        together()
        all_of_them = time.perf_counter() - start
    except Exception:   # noqa: BLE001 - a batch that cannot run goes one by one: no ratio
        return None
    return min(1.0, all_of_them / (len(setups) * one))

def batch_space(study: StudySpec, seconds_per_run: float | None = None) -> RunSpace:
    """The run space of a new store: batches of the study's ``batch_size``, or without one
    of ``space.batch_runs`` runs at ``seconds_per_run`` [s] (a few seconds of work each, but a
    cell's realisations together; at least one batch per worker)."""
    space = RunSpace(study)
    if study.execution.batch_size is not None:
        return space
    runs = batch_runs(space.size, study.execution.workers, seconds_per_run, realisations=space.shape[-1])
    return RunSpace(study, batch_shape(space.shape, runs))


def measured_batch_space(study: StudySpec) -> tuple[RunSpace, float | None]:
    """(run space of a new store, the measured seconds per run or None): the cost is measured
    (:func:`measure_run_seconds`) only when the study gives no ``batch_size`` and has more than
    one run. Call after :func:`warm_numba_cache`."""
    space = RunSpace(study)
    if study.execution.batch_size is not None or space.size < 2:
        return space, None
    seconds = measure_run_seconds(study, space)
    per_run = float(np.mean(seconds)) if seconds else None
    return batch_space(study, per_run), per_run


@dataclass
class StudySummary:
    store: str
    runs_total: int
    runs_done: int
    runs_this_session: int
    failures: dict
    batches_failed: list
    wall_time: float
    warnings: dict = field(default_factory=dict)   # plausibility warning -> runs

    @property
    def runs_per_second(self) -> float:
        return self.runs_this_session / self.wall_time if self.wall_time > 0 else math.nan

    def lines(self) -> list:
        total_failed = sum(self.failures.values())
        out = [f"runs: {self.runs_done}/{self.runs_total} done ({self.runs_this_session} this "
               f"session), {total_failed} failed; wall time {self.wall_time:.1f} s, "
               f"{self.runs_per_second:.2f} runs/s",
               f"store: {self.store}"]
        for reason, count in sorted(self.failures.items(), key=lambda kv: -kv[1]):
            out.append(f"  failed: {count} x {reason}")
        for meaning, count in sorted(self.warnings.items(), key=lambda kv: -kv[1]):
            out.append(f"  warning: {count} ok run(s) with {meaning}")
        if self.batches_failed:
            out.append(f"  {len(self.batches_failed)} batch(es) raised and are not stored "
                       f"(first: {self.batches_failed[0]}); rerun to retry them")
        return out


@dataclass
class StorePlan:
    """What a run does with its store: ``action`` is "new" (create it), "resume" (same study)
    or "grow" (same study, more runs: ``grows`` lists the fields, old and new)."""
    space: RunSpace
    done: np.ndarray
    action: str
    grows: list = field(default_factory=list)
    attrs: dict = field(default_factory=dict)   # root attributes to write again (damaged)

    @property
    def new(self) -> bool:
        return self.action == "new"


def plan_store(study: StudySpec, path: Path, fresh: bool, ident: dict | None = None,
               force: bool = False) -> StorePlan:
    """Check an existing store against the study (identity: definition, resolved model,
    railsweep and kernel versions) and say what the run will do with it. Nothing is written
    here; a refused store raises StoreError (a foreign Zarr store even with ``fresh`` unless
    ``force``)."""
    ident = identity(study) if ident is None else ident
    space = RunSpace(study)
    if path.exists() and not fresh:
        ds = _store.open_store(path)
        grows = _store.growth_of(path, ds, study, ident)
        attrs = _store.attr_repairs(ds.attrs, study)
        if grows and attrs:
            raise _store.StoreError(f"{path}: attribute(s) {', '.join(attrs)} unreadable; run "
                                    f"the study the store was made with once (it repairs them), "
                                    f"then this one")
        stored_json = attrs["study"] if "study" in attrs else ds.attrs["study"]
        stored = _store.stored_space(ds, StudySpec.from_json(stored_json))
        if grows:
            return StorePlan(stored, np.zeros(0, bool), "grow", grows)
        return StorePlan(stored, _store.read_batch_done(path, stored.n_batches), "resume",
                         attrs=attrs)
    if path.exists() and not _store.looks_like_store(path):
        raise _store.StoreError(f"{path}: exists and is not a Zarr store; not deleting it")
    if path.exists() and not force and not _store.is_railsweep_store(path):
        raise _store.StoreError(f"{path}: a Zarr store that railsweep did not write; --fresh "
                                f"deletes only railsweep stores (add --force to delete it)")
    return StorePlan(space, np.zeros(space.n_batches, bool), "new")


def prepare_store(study: StudySpec, path: Path, fresh: bool) -> tuple[RunSpace, np.ndarray, bool]:
    """(run space, done mask, new store?): :func:`plan_store` without growth details."""
    plan = plan_store(study, path, fresh)
    return plan.space, plan.done, plan.new


def local_cluster(workers: int, dashboard_address: str | None):
    """The default cluster: ``workers`` single-threaded worker processes on 127.0.0.1 with
    WORKER_ENV, each with the preload ``interrupt.WORKER_PRELOAD`` (quiet on Ctrl-C; imports what a
    batch needs while the cluster starts) after any configured preloads.

    WORKER_ENV goes in twice: into the nannies' ``distributed.nanny.pre-spawn-environ``, the
    environment a worker process starts with (glibc reads the MALLOC_ variables only then;
    ours replace Dask's MALLOC_TRIM_THRESHOLD_ = 64 kB), and as ``env``, set inside the worker
    once it runs. A MALLOC_ variable exported where `railsweep run` starts is kept at the
    spawn (Dask's rule for pre-spawn variables)."""
    import dask
    from distributed import LocalCluster

    preload = list(dask.config.get("distributed.worker.preload", []) or [])
    pre_spawn = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **WORKER_ENV}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": pre_spawn}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                            host="127.0.0.1", env=dict(WORKER_ENV),
                            dashboard_address=dashboard_address,
                            preload=preload + [WORKER_PRELOAD])


def probe_scheduler(address: str, timeout: float | None = None) -> None:
    """Check, within ``timeout`` seconds in all (default CONNECT_TIMEOUT_S), that a tcp://
    address answers like a Dask scheduler, through distributed's own comm-level connect
    (``distributed.comm.connect``: the connection, retried as distributed retries it, then the
    Dask handshake, read and decoded by distributed), closed at once. ClusterError (one line)
    otherwise; other protocols are left to distributed.

    distributed's timeout bounds the connection, not the handshake (dask/distributed#7698;
    distributed 2026.11.0, checked with the two servers of tests/test_reliability.py): against
    a server that accepts and never answers, ``Client(address, timeout=2)`` was still waiting
    after 120 s. So the whole connect runs under one ``asyncio.wait_for`` of ``timeout``, and
    distributed's connection retries end HANDSHAKE_MARGIN_S before it (or sooner, after its
    own ``distributed.comm.timeouts.connect``), so that a connection that never came is told
    from a handshake that never came. Against a server that answers with an HTTP reply the
    handshake's decoding raises (MemoryError allocating the 3 EiB frame the reply's first 8
    bytes announce): it does not speak the Dask protocol."""
    import asyncio

    import dask
    from dask.utils import parse_timedelta
    from distributed.comm import CommClosedError
    from distributed.comm import connect as comm_connect

    if not address.startswith("tcp://"):
        return
    timeout = CONNECT_TIMEOUT_S if timeout is None else timeout
    connection_s = min(parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"),
                                       "seconds"),
                       max(timeout - HANDSHAKE_MARGIN_S, timeout / 2))

    async def handshake():
        comm = await asyncio.wait_for(comm_connect(address, timeout=connection_s), timeout)
        await comm.close()

    what = f"the Dask scheduler at {address}"
    try:
        asyncio.run(handshake())
    except asyncio.TimeoutError:
        raise ClusterError(f"cannot connect to {what}: no Dask handshake within {timeout:g} s "
                           f"(is it a Dask scheduler?)") from None
    except CommClosedError:
        raise ClusterError(f"cannot connect to {what}: it closed the connection without a Dask "
                           f"handshake") from None
    except OSError as error:   # no connection within the bound
        reason = error   # the system's reason of the last attempt, if it failed with one
        while reason is not None and not (isinstance(reason, OSError) and reason.strerror):
            reason = reason.__cause__ or reason.__context__
        why = _store.describe_error(reason) if reason is not None else (
            "nothing accepted it; is the scheduler running?")
        raise ClusterError(f"cannot connect to {what}: no connection within {connection_s:.3g} "
                           f"s ({why})") from None
    except Exception as error:   # noqa: BLE001 - what distributed's decoding of a reply raised
        raise ClusterError(f"cannot connect to {what}: it does not speak the Dask protocol "
                           f"({type(error).__name__} decoding its reply as a Dask "
                           f"handshake)") from None


def connect(scheduler: str | None, workers: int, dashboard_address: str | None):
    """(client, cluster or None): the existing scheduler, or a new LocalCluster.

    The workers of an existing scheduler run with the environment they were started with:
    start them with WORKER_ENV (``env NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 ...
    MALLOC_TRIM_THRESHOLD_=2147483648 MALLOC_MMAP_THRESHOLD_=33554432 dask worker ...``; the
    nanny passes an exported MALLOC_TRIM_THRESHOLD_ on instead of its 64 kB) or the same in
    their ``distributed.nanny.pre-spawn-environ``. Without the MALLOC_ pair every run's
    histories fault in fresh pages (see WORKER_ENV); results do not change."""
    from distributed import Client
    try:
        if scheduler:
            probe_scheduler(scheduler)
            return Client(scheduler, timeout=CONNECT_TIMEOUT_S), None
        cluster = local_cluster(workers, dashboard_address)
        try:
            return Client(cluster), cluster
        except BaseException:
            cluster.close()
            raise
    except (OSError, TimeoutError, ValueError, MemoryError) as error:
        where = f"the Dask scheduler at {scheduler}" if scheduler else "a LocalCluster"
        raise ClusterError(f"cannot connect to {where} ({type(error).__name__}: "
                           f"{' '.join(str(error).split())})") from None


QUIET_CLOSE_TIMEOUT_S = 5.0   # bound on silencing the LocalCluster's workers before the close


def close_cluster(client, cluster) -> None:
    """Close the client, then the LocalCluster (``cluster``; None with an existing scheduler,
    which is left running), quietly: distributed's loggers in this process
    (``interrupt.quiet_close``) and, through ``Client.run``, in the LocalCluster's workers
    (``workerinit.silence``) are silenced first, so a comm the close breaks (a worker's
    heartbeat to the closing scheduler: ``CommClosedError ... ConnectionPool.heartbeat_worker
    ... Stream is closed``) prints no traceback; the results are stored by then. The workers
    of an existing scheduler are not touched. Errors of the close itself are not reported."""
    def silence_workers():
        return client.run(workerinit.silence, on_error="ignore")

    with quiet_close():
        if client is not None and cluster is not None:
            futures_wait([in_background(silence_workers)], timeout=QUIET_CLOSE_TIMEOUT_S)
        if client is not None:
            with contextlib.suppress(Exception):
                client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()


def _create_store(path: Path, space: RunSpace, fresh: bool, ident: dict | None = None,
                  force: bool = False, partial: Path | None = None) -> None:
    """Delete the old store (``fresh``) and put the template in place, whole or not at all
    (``partial``: a template already written aside by ``store.create_aside``)."""
    try:
        if partial is None:
            partial = _store.create_aside(path, space, ident)
        if fresh:
            _store.remove(path, foreign=force)
        _store.install(partial, path)
    except _store.StoreError:
        raise
    except Exception as error:   # noqa: BLE001 - install() leaves no half-made store
        raise _store.StoreError(f"{path}: cannot create the store "
                                f"({_store.describe_error(error)})") from None


def _wait_for_worker_processes(starter: Future, workers: int,
                               timeout: float = SPAWN_WAIT_S) -> None:
    """Wait (at most ``timeout`` s) until the LocalCluster being started by ``starter`` has
    started its worker processes (children of this process), so that they import while this
    process warms the kernels: the warm-up holds the GIL most of the time, and the cluster's
    thread, starved of it, would otherwise spawn the workers only after it (measured: 5.3 s
    later on a loaded machine)."""
    import multiprocessing
    deadline = time.monotonic() + timeout
    while (not starter.done() and time.monotonic() < deadline
           and len(multiprocessing.active_children()) < workers):
        time.sleep(0.02)


def _template_aside(path: Path, space: RunSpace, ident: dict) -> Path:
    """The store's template written under a hidden name (``store.create_aside``), or
    StoreError in one line."""
    try:
        return _store.create_aside(path, space, ident)
    except Exception as error:   # noqa: BLE001 - create_aside() leaves nothing behind
        raise _store.StoreError(f"{path}: cannot create the store "
                                f"({_store.describe_error(error)})") from None


def in_background(function, *args) -> Future:
    """``function(*args)`` run in a daemon thread, as a :class:`concurrent.futures.Future`.
    A daemon thread, not a ThreadPoolExecutor's: a connect that hangs must not keep the
    interpreter from exiting. ``railsweep run`` starts its cluster this way while it warms the
    kernels and writes the store's template; :func:`wait_for` waits for it."""
    future = Future()

    def run():
        future.set_running_or_notify_cancel()
        try:
            future.set_result(function(*args))
        except BaseException as error:   # noqa: BLE001 - the future holds it
            future.set_exception(error)

    threading.Thread(target=run, daemon=True, name=f"railsweep-{function.__name__}").start()
    return future


def wait_for(future: Future, timeout: float | None = None, what: str = "the task"):
    """``future.result()``, waited for in short slices so that Ctrl-C still reaches the main
    thread and a Ctrl-C whose KeyboardInterrupt was lost (``interrupt.INTERRUPTED``) ends the
    wait; TimeoutError naming ``what`` after ``timeout`` s."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while not future.done():
        if INTERRUPTED.is_set():
            raise KeyboardInterrupt
        if deadline is not None and time.monotonic() > deadline:
            raise TimeoutError(f"{what} still running after {timeout:g} s")
        futures_wait([future], timeout=0.05)
    return future.result()


def _damage(path: Path, space: RunSpace, done: np.ndarray, out) -> tuple[np.ndarray, dict,
                                                                         bool]:
    """Check an existing store for damage: its structure (``store.structure_damage``: lost
    metadata, coordinates, shard files that do not decode) and its completed batches
    (``store.damaged_batches``), saying what is damaged and why: (done mask without the damaged
    batches, {batch: reason}, whether anything needs repair). Nothing is written here;
    ``store.mark_not_done`` repairs once the cluster is reached."""
    structure = _store.structure_damage(path, space)   # its repair says what it did
    damaged = _store.damaged_batches(path, space, done)
    if not damaged:
        return done, damaged, bool(structure)
    shown = ", ".join(f"{b} ({why})" for b, why in list(damaged.items())[:5])
    more = f" and {len(damaged) - 5} more" if len(damaged) > 5 else ""
    print(f"repairing: {len(damaged)} completed batch(es) damaged, rerunning them: "
          f"{shown}{more}", file=out)
    done = done.copy()
    done[list(damaged)] = False
    return done, damaged, True


def _utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _log_run(path: Path, study_file: str, started: str, wall: float, computed: int,
             total: int, workers, scheduler, outcome: str, study_warnings=()) -> None:
    """Append this invocation to the store's ``history`` and ``run_log`` attrs, with the
    study file's warnings (legal values outside the model's validated range) counted on the
    history line and listed in the entry."""
    version = _store.package_version()
    study_warnings = [str(w) for w in study_warnings]
    entry = {"started": started, "finished": _utc_now(), "wall_time_s": round(wall, 3),
             "runs_computed": int(computed), "runs_total": int(total),
             "railsweep_version": version, "workers": workers,
             "scheduler": scheduler or "LocalCluster", "outcome": outcome,
             "study_warnings": study_warnings}
    notes = [] if outcome == "completed" else [outcome]
    if study_warnings:
        notes.append(f"{len(study_warnings)} study warning" + "s" * (len(study_warnings) > 1))
    line = (f"{started} railsweep {version} run {study_file}: {computed} of {total} runs "
            f"computed in {wall:.1f} s" + (f" ({'; '.join(notes)})" if notes else ""))
    _store.append_run_log(path, entry, line)


def run_study(study: StudySpec, scheduler: str | None = None, workers: int | None = None,
              fresh: bool = False, batch_size: int | None = None, progress: bool = True,
              dashboard_address: str | None = "127.0.0.1:8787", out=None, force: bool = False,
              study_file: str | None = None, study_warnings=()) -> StudySummary:
    """Run (or resume, or grow) a study into its store; returns the summary (also printed).

    Order: check the settings and the store path; take the store's writer lock
    (``StoreLock``); check an existing store against the study's identity; start or reach the
    cluster; only then delete (``fresh``), create, grow or repair the store. So a refused
    argument, store, lock or cluster leaves an existing store unchanged and makes none. The
    cluster starts in a thread while this process warms the kernels and writes a new store's
    template under a hidden name (renamed into place once the cluster is reached, removed if
    it is not); a new store without ``batch_size`` measures a run's cost once the cluster has
    started (its workers done importing, so the timing is not shared with them) and then
    writes its template. A local run with at most ``INLINE_MAX_BATCHES`` batches to compute
    starts no cluster: it runs them here (:func:`_run_inline`, the same task). Each
    batch is submitted with ``retries=BATCH_RETRIES`` and carries the lock's token: a batch
    still running when this run ends (interrupt, external cluster) cannot write any more,
    and the lock is released only after the batch writes in flight are over (at most
    ``store.WRITE_DRAIN_S``). Every invocation that reaches its store appends to the store's
    run log (``history``, ``run_log``).
    """
    from tqdm import tqdm

    out = sys.stdout if out is None else out
    started = time.perf_counter()
    started_utc = _utc_now()
    study = with_execution(study, batch_size=batch_size, workers=workers)
    path = _store.check_store_path(study.store, study_file)
    ident = identity(study)
    batches_failed, runs_session, outcome = [], 0, "interrupted"
    with _store.StoreLock(path) as lock:
        if lock.note:
            print(lock.note, file=out)
        if lock.drain_note:
            print(lock.drain_note, file=out)
        for note in _store.recover(path):
            print(note, file=out)
        plan = plan_store(study, path, fresh, ident, force)
        if plan.action in ("resume", "grow"):
            for note in _store.move_bookkeeping(path):
                print(note, file=out)
        space, done = plan.space, plan.done
        if plan.action == "resume" and space.chunks != RunSpace(study).chunks and batch_size:
            print(f"note: resuming with the store's batch shape {space.chunks} "
                  f"(batch size {math.prod(space.chunks)}); use --fresh for batch size "
                  f"{batch_size}", file=out)
        damaged, repair = {}, False
        if plan.action == "resume":
            done, damaged, repair = _damage(path, space, done, out)
            repair = repair or bool(plan.attrs)
        client = cluster = None
        futures = []
        store_ready = False   # the store is this run's: the run log may be appended to it
        # a new store without execution.batch_size has its batches sized from a run's cost,
        # measured once the kernels are warm; until then they number at least min(runs,
        # workers) (space.batch_runs)
        sizing = plan.new and study.execution.batch_size is None and space.size > 1
        batches = (min(space.size, study.execution.workers) if sizing
                   else int((~done).sum()))
        inline = scheduler is None and plan.action != "grow" and batches <= INLINE_MAX_BATCHES
        starter = partial = per_run = None
        warmed = False
        try:
            if sizing and inline:   # one worker: the batches decide whether a cluster starts
                warm_numba_cache(study)
                warmed = True
                space, per_run = measured_batch_space(study)
                done, sizing = np.zeros(space.n_batches, bool), False
                inline = space.n_batches <= INLINE_MAX_BATCHES
            if not inline and (plan.action == "grow" or not done.all()):
                if scheduler and workers is not None:
                    print(f"note: --workers {workers} ignored; the cluster at {scheduler} has "
                          f"its own workers", file=out)
                # the cluster starts (worker processes import the kernels) while this process
                # loads or compiles the kernels and writes the store's template aside; no
                # worker runs a kernel before the warm-up is over (tasks come after it)
                starter = in_background(connect, scheduler, study.execution.workers,
                                        dashboard_address)
                if not scheduler:
                    _wait_for_worker_processes(starter, study.execution.workers)
                if not warmed:
                    warm_numba_cache(study)
                if plan.new and not sizing:
                    partial = _template_aside(path, space, ident)
                client, cluster = wait_for(starter, what="the cluster's start")
                if sizing:   # measured once the workers have started (and stopped importing)
                    space, per_run = measured_batch_space(study)
                    done = np.zeros(space.n_batches, bool)
            if plan.new:
                path.parent.mkdir(parents=True, exist_ok=True)
                _create_store(path, space, fresh, ident, force, partial)
                partial = None
            elif repair:
                if plan.attrs:
                    _store.update_attrs(path, plan.attrs)
                    print(f"repairing: attribute(s) {', '.join(plan.attrs)} written again from "
                          f"the study definition", file=out)
                for note in _store.mark_not_done(path, space, damaged):
                    print(note, file=out)
            elif plan.action == "grow":
                space, done, notes = _store.grow(path, study, ident, plan.grows)
                for note in notes:
                    print(note, file=out)
            store_ready = True
            pending = [b for b in range(space.n_batches) if not done[b]]
            runs_done_before = sum(space.batch_runs(b) for b in range(space.n_batches)
                                   if done[b])
            print(f"study {study.name} ({study.hash[:12]}): {space.size} runs in "
                  f"{space.n_batches} batches of up to {math.prod(space.chunks)}; dims "
                  f"{dict(zip(space.names, space.shape))}", file=out)
            if per_run is not None:
                print(f"batch size {math.prod(space.chunks)} from {per_run:.3g} s per run "
                      f"measured here (about {BATCH_SECONDS:g} s of work per batch, but a cell's "
                      f"realisations together; at least one batch per worker; "
                      f"execution.batch_size sets it)", file=out)
            if runs_done_before:
                print(f"resuming: {space.n_batches - len(pending)} batches "
                      f"({runs_done_before} runs) already in {path}", file=out)
            if pending and inline:
                batches_failed, runs_session = _run_inline(
                    study, space, path, pending, runs_done_before, progress, out, tqdm,
                    lock.token)
            elif pending:
                from distributed import as_completed
                batches_failed, runs_session = _run_batches(
                    client, study, space, path, pending, runs_done_before, progress, out,
                    as_completed, tqdm, lock.token, futures)
            outcome = "completed" if not batches_failed else (
                f"{len(batches_failed)} batch(es) not stored")
        finally:
            if starter is not None and client is None:   # interrupted while it started
                with contextlib.suppress(BaseException):
                    client, cluster = wait_for(starter, CONNECT_TIMEOUT_S + 30.0,
                                               "the cluster's start")
            if partial is not None:
                shutil.rmtree(partial, ignore_errors=True)
            if futures and client is not None:
                with contextlib.suppress(Exception):
                    client.cancel(futures)
            lock.revoke()   # from here on no batch of this run writes
            close_cluster(client, cluster)
            if store_ready:
                with contextlib.suppress(Exception):
                    total = int(np.prod(_store.stored_space(
                        _store.open_store(path), study).shape))
                    _log_run(path, study_file or study.store, started_utc,
                             time.perf_counter() - started, runs_session, total,
                             None if scheduler else study.execution.workers, scheduler,
                             outcome, study_warnings)
    if lock.drain_note:
        print(lock.drain_note, file=out)
    final = _store.progress(_store.open_store(path), path)
    summary = StudySummary(
        store=str(path), runs_total=final["runs_total"], runs_done=final["runs_done"],
        runs_this_session=runs_session, failures=final["failures"],
        batches_failed=batches_failed, wall_time=time.perf_counter() - started,
        warnings=final["warnings"])
    for line in summary.lines():
        print(line, file=out)
    return summary


def _run_batches(client, study, space, path, pending, runs_done_before, progress, out,
                 as_completed, tqdm, token=None, futures=None) -> tuple[list, int]:
    """Submit the pending batches and collect them as they finish: (failed batches, runs).
    ``futures`` (a list) receives the submitted futures, so the caller can cancel them."""
    served = importlib.util.find_spec("bokeh") is not None
    print(f"dashboard: {client.dashboard_link}"
          + ("" if served else " (not served: install bokeh to view it)"), file=out, flush=True)
    study_json = study.to_json()
    chunks = list(space.chunks)
    futures = [] if futures is None else futures
    name = f"railsweep-batch-{token[:12] if token else study.hash[:12]}"
    topic = f"{name}-runs"   # the batches' finished runs (run_batch), for the bar
    reasons = _store.status_reasons()
    batches_failed, runs_session, shown = [], 0, [0]
    bar = RunsBar(tqdm(total=space.size, initial=runs_done_before, unit="run", desc=study.name,
                       disable=not progress, file=sys.stderr, dynamic_ncols=True), space)
    client.subscribe_topic(topic, bar.event)
    futures += [client.submit(run_batch, study_json, b, str(path), chunks, study.hash, token,
                              topic, key=f"{name}-{b}", pure=False, retries=BATCH_RETRIES)
                for b in pending]
    watchdog = _WorkerWatchdog(client, futures)
    try:
        with bar.bar, watchdog:
            for future in as_completed(futures):
                if INTERRUPTED.is_set():   # a Ctrl-C whose KeyboardInterrupt was lost
                    raise KeyboardInterrupt
                try:
                    report = future.result()
                except (Exception, CancelledError) as raised:   # noqa: BLE001 - report, go on
                    batch = int(future.key.rsplit("-", 1)[1])
                    error = (ClusterError(f"batch {batch}: {watchdog.message}")
                             if watchdog.message else raised)
                    _batch_raised(error, batch, space, bar, batches_failed)
                    continue
                runs_session += _take_report(report, space, bar, batches_failed, reasons,
                                             shown)
    finally:
        with contextlib.suppress(Exception):
            client.unsubscribe_topic(topic)
    if watchdog.message:
        print(f"error: {watchdog.message}", file=out)
    return batches_failed, runs_session


class _WorkerWatchdog:
    """While the batches run: a thread that asks the scheduler for its workers every
    WATCHDOG_POLL_S and, when it has had none for WORKERLESS_TIMEOUT_S (every worker killed
    and none restarted), cancels the batches left, so the run ends with a message instead of
    waiting for ever (``message``). After a Ctrl-C (``interrupt.INTERRUPTED``) whose
    KeyboardInterrupt the main thread lost, it cancels them too, so the batch loop wakes."""

    def __init__(self, client, futures):
        self.client, self.futures = client, futures
        self.message = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True,
                                        name="railsweep-worker-watchdog")

    def _watch(self) -> None:
        since = None
        while not self._stop.wait(WATCHDOG_POLL_S):
            if INTERRUPTED.is_set():
                # Ctrl-C, and the main thread still waits (its KeyboardInterrupt was lost in a
                # gc callback): cancel what is left, so the batch loop wakes and ends the run
                with contextlib.suppress(Exception):
                    self.client.cancel([f for f in self.futures if not f.done()])
                return
            try:
                workers = len(self.client.scheduler_info().get("workers", {}))
            except Exception:   # noqa: BLE001 - the scheduler gone: as_completed says so
                return
            if workers:
                since = None
                continue
            since = time.monotonic() if since is None else since
            if time.monotonic() - since >= WORKERLESS_TIMEOUT_S:
                self.message = (f"the cluster has had no worker for {WORKERLESS_TIMEOUT_S:g} s "
                                f"(workers killed and not restarted); the batches left were "
                                f"cancelled: run again to compute them")
                with contextlib.suppress(Exception):
                    self.client.cancel([f for f in self.futures if not f.done()])
                return

    def __enter__(self) -> "_WorkerWatchdog":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(WATCHDOG_POLL_S + 5.0)


def _batch_raised(error: BaseException, batch: int, space, bar, batches_failed: list) -> None:
    message = " ".join(str(error).split())
    if not isinstance(error, _store.BatchWriteError):
        message = f"batch {batch}: {type(error).__name__}: {message}"
    batches_failed.append(message)
    bar.write(f"error: {message}", file=sys.stderr)
    bar.batch_over(batch)


def _take_report(report: dict, space, bar, batches_failed: list, reasons: dict,
                 shown: list) -> int:
    """Show one batch's report (failure lines, progress); returns the runs it stored."""
    if report.get("discarded"):
        batches_failed.append(report["discarded"])
        bar.write(f"error: {report['discarded']}", file=sys.stderr)
        bar.batch_over(report["batch"])
        return 0
    for line in report.get("fallbacks", ())[:1]:
        bar.write(f"note: batch {report['batch']}: the batched kernel raised ({line}); "
                  f"{len(report['fallbacks'])} cell(s) of it ran one run at a time",
                  file=sys.stderr)
    for index, code, message in report["messages"]:
        shown[0] += 1
        if shown[0] <= MESSAGES_SHOWN:
            bar.write(failure_line(space, index, str(reasons.get(code, code)), message),
                      file=sys.stderr)
        if shown[0] == MESSAGES_SHOWN:
            bar.write("(further failure messages not shown; `railsweep status` counts them "
                      "by reason)", file=sys.stderr)
    bar.batch_over(report["batch"])
    return report["runs"]


def _run_inline(study, space, path, pending, runs_done_before, progress, out, tqdm,
                token=None) -> tuple[list, int]:
    """The pending batches (at most ``INLINE_MAX_BATCHES``) run in this process, each the same
    :func:`run_batch` a Dask worker runs (token, study hash, region write, ``batch_done``),
    retried like a Dask task (``BATCH_RETRIES``). The batch runs in a thread (the kernels
    release the GIL), so Ctrl-C and SIGTERM reach the main thread at once: the run then ends
    as with a cluster, the lock's token is revoked and the batch, should it finish, writes
    nothing. This process has the malloc settings it started with (glibc's defaults unless
    the MALLOC_ variables of WORKER_ENV were exported before `railsweep run`). Returns
    (failed batches, runs)."""
    print(f"running {len(pending)} batch(es) in this process (nothing to share out over "
          f"workers, no cluster started)", file=out, flush=True)
    study_json = study.to_json()
    chunks = list(space.chunks)
    reasons = _store.status_reasons()
    batches_failed, runs_session, shown = [], 0, [0]
    bar = RunsBar(tqdm(total=space.size, initial=runs_done_before, unit="run", desc=study.name,
                       disable=not progress, file=sys.stderr, dynamic_ncols=True), space)
    with bar.bar:
        for batch in pending:
            for attempt in range(BATCH_RETRIES + 1):
                task = in_background(run_batch, study_json, batch, str(path), chunks,
                                     study.hash, token, None, bar.runs)
                try:
                    report = wait_for(task, what=f"batch {batch}")
                except Exception as error:   # noqa: BLE001 - retried, then reported
                    if attempt < BATCH_RETRIES:
                        continue
                    _batch_raised(error, batch, space, bar, batches_failed)
                    break
                runs_session += _take_report(report, space, bar, batches_failed, reasons,
                                             shown)
                break
    return batches_failed, runs_session
