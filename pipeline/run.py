"""Running a study on Dask: pure batches, the default cluster, progress, resume.

A batch is a pure function of (study, batch index): it rebuilds the study's run space, runs
every grid point of its block and writes exactly its own chunk-aligned region of the store,
then marks itself done (``batch_done``). Each run's irregularity is
``irregularity.sample(psd, length, seed, realisation, band, dx)`` with ``length`` the rail
length of the run geometry, so a result does not depend on worker count, batch size or order.

Default cluster: ``LocalCluster(n_workers=2, threads_per_worker=1, processes=True)`` with
NUMBA_NUM_THREADS, OMP_NUM_THREADS, MKL_NUM_THREADS and OPENBLAS_NUM_THREADS = 1 in every
worker. The Numba cache is warmed in this process (one short run) **before** any worker
starts: several processes compiling the same cached functions at once can crash. With
``scheduler="tcp://host:port"`` an existing cluster runs the batches; its workers must see the
store path and import this railsweep.

A run that fails (``res.ok`` False, or an exception inside the run) is recorded with its status
code and NaN summaries; the study goes on.

Faults: one ``railsweep run`` writes a store at a time (``store.StoreLock``, taken before
anything else; a killed run's lock is taken over). A batch that raises is retried by Dask
(``BATCH_RETRIES``), and a batch whose worker dies is rerun by the scheduler: batches are pure
and rewrite their whole region, so a rerun gives the same bytes. A batch whose write fails
(full disk, ...) resets its region and is reported in one line; the study goes on and a rerun
writes only the missing batches.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import shutil
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import store as _store
from .plan import failure_line
from .space import KMH, RunSpace
from .study import NO_PSD, Study

WORKER_ENV = {
    "NUMBA_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}
MESSAGES_KEPT = 5    # failure messages a batch sends back (the codes of all runs are stored)
MESSAGES_SHOWN = 10  # failure messages printed per session
BATCH_RETRIES = 2    # Dask retries of a batch that raised (batches are pure, writes idempotent)


class ClusterError(RuntimeError):
    """The Dask cluster cannot be started or reached (one-line message)."""


# --- one run ----------------------------------------------------------------------------------

def build_run(study: Study, point: dict, profiles: dict | None = None):
    """(track, vehicle, simulate keyword arguments) of one grid point.

    Order (``railsweep.pipeline.model.build_model``): preset or custom model, study overrides,
    swept / sampled fields, then the stiffness ratio on the track sized for the run (uniform:
    the layers times the ratio; transition: ``irregularity.stiffness_transition`` at the window
    start + position_m), then the support defects; the rail profile is the random profile of
    (psd, seed, realisation) plus the deterministic defects.
    """
    from railsweep.kernels import irregularity

    from .model import build_model, rail_profile

    model = study.model
    stiffness_axis = next((a for a in study.axes if a["kind"] == "stiffness_ratio"), None)
    track, vehicle, settings, window_start, length, sections = build_model(
        model, point["fields"], stiffness_axis, point["stiffness_ratio"])
    profile = None
    if point["psd"] != NO_PSD:
        mc = study.monte_carlo
        key = (point["psd"], length, point["realisation"])
        if profiles is not None and key in profiles:
            profile = profiles[key]
        else:
            target = None if mc["target_std_mm"] is None else mc["target_std_mm"] * 1e-3
            profile = irregularity.sample(irregularity.psd(point["psd"]), length, mc["seed"],
                                          point["realisation"], band=tuple(mc["band_m"]),
                                          dx=mc["dx_m"], x0=0.0, target_std=target)
            if profiles is not None:
                profiles[key] = profile
    profile = rail_profile(profile, sections, window_start, length)
    kwargs = dict(
        speed=point["speed_kmh"] * KMH, contact=settings["contact"], irregularity=profile,
        integrator=settings["integrator"], dt=settings["dt"],
        evaluation_length=model["evaluation_length"], run_in=model["run_in"],
        boundary=model["boundary"], hertz_constant=settings["hertz_constant"],
        record_every=1 if study.outputs["histories"] else 1000,
    )
    if settings["integrator"] == "hht":
        kwargs["alpha"] = settings["hht_alpha"]
    if settings["wheel_flat"] is not None:
        kwargs["wheel_flats"] = [settings["wheel_flat"]]
    return track, vehicle, kwargs


@dataclass
class RunOutcome:
    status: int
    message: str
    values: dict = field(default_factory=dict)   # variable -> scalar or per-wheel array


def _nan_extreme(values: np.ndarray, how) -> float:
    finite = values[np.isfinite(values)]
    return float(how(finite)) if finite.size else math.nan


def summarise(result, vehicle) -> dict:
    """Store variables of one run from its SimulationResult."""
    s = result.summaries()
    static = np.asarray(vehicle.wheel_loads, float)
    daf = np.asarray(s["dynamic_amplification"], float)
    min_force = np.asarray(s["min_contact_force"], float)
    unloading = 1.0 - min_force / static
    loss = np.asarray(s["contact_loss_time"], float)
    return {
        "dynamic_amplification": _nan_extreme(daf, np.max),
        "min_contact_force": _nan_extreme(min_force, np.min),
        "unloading_ratio": _nan_extreme(unloading, np.max),
        "contact_loss_time": _nan_extreme(loss, np.max),
        "max_pad_force": float(s["max_pad_force"]),
        "max_sleeper_displacement": float(s["max_sleeper_displacement"]),
        "max_ballast_force": float(s["max_ballast_force"]),
        "dynamic_amplification_per_wheel": daf,
        "min_contact_force_per_wheel": min_force,
        "unloading_ratio_per_wheel": unloading,
        "contact_loss_time_per_wheel": loss,
        "static_wheel_load": static,
    }


def resample_histories(result, channels, time_grid: np.ndarray) -> dict:
    """Histories of the named channels on the common time grid (linear; NaN after the end)."""
    ds = result.to_xarray()
    t = ds["time"].values
    out = {}
    for channel in channels:
        values = ds[channel].values
        grid = np.full((time_grid.size, values.shape[1]), np.nan)
        inside = time_grid <= t[-1] + 1e-12
        for w in range(values.shape[1]):
            grid[inside, w] = np.interp(time_grid[inside], t, values[:, w])
        out[channel] = grid
    return out


def run_point(study: Study, point: dict, profiles: dict | None = None,
              time_grid: np.ndarray | None = None) -> RunOutcome:
    """Run one grid point; failures come back as a status code and a message, never raise."""
    from railsweep.kernels import simulate
    try:
        track, vehicle, kwargs = build_run(study, point, profiles)
    except (ValueError, TypeError) as error:
        return RunOutcome(_store.INVALID_PARAMETERS, f"{type(error).__name__}: {error}")
    except Exception as error:   # noqa: BLE001 - one bad run must not stop the study
        return RunOutcome(_store.RUN_EXCEPTION, f"{type(error).__name__}: {error}")
    try:
        result = simulate(track, vehicle, **kwargs)
    except ValueError as error:
        return RunOutcome(_store.INVALID_PARAMETERS, f"ValueError: {error}")
    except Exception as error:   # noqa: BLE001
        where = traceback.extract_tb(error.__traceback__)[-1]
        return RunOutcome(_store.RUN_EXCEPTION, f"{type(error).__name__}: {error} "
                                                f"({Path(where.filename).name}:{where.lineno})")
    if not result.ok:
        return RunOutcome(int(result.status), result.reason)
    values = summarise(result, vehicle)
    if time_grid is not None:
        values.update(resample_histories(result, study.outputs["histories"], time_grid))
    return RunOutcome(_store.OK, "", values)


# --- one batch --------------------------------------------------------------------------------

def compute_batch(study: Study, space: RunSpace, batch: int) -> tuple[dict, dict]:
    """Run one batch; returns (arrays for the store, report)."""
    start = time.perf_counter()
    region = space.batch_region(batch)
    block = tuple(s.stop - s.start for s in region.values())
    offset = tuple(s.start for s in region.values())
    n_wheels = _store.nominal_vehicle(study).n_wheels
    time_grid = _store.history_time(study)
    arrays = {name: np.full(block, np.nan) for name in _store.SCALAR_SUMMARIES}
    for name in _store.WHEEL_SUMMARIES:
        arrays[name] = np.full(block + (n_wheels,), np.nan)
    for channel in study.outputs["histories"]:
        arrays[channel] = np.full(block + (time_grid.size, n_wheels), np.nan)
    arrays["status"] = np.full(block, _store.NOT_RUN, dtype="int8")
    failures, messages = {}, []
    profiles = {}
    for index in space.batch_indices(batch):
        local = tuple(i - o for i, o in zip(index, offset))
        outcome = run_point(study, space.point(index), profiles, time_grid)
        arrays["status"][local] = outcome.status
        if outcome.status != _store.OK:
            failures[outcome.status] = failures.get(outcome.status, 0) + 1
            if len(messages) < MESSAGES_KEPT:
                messages.append((index, outcome.status, outcome.message))
            continue
        for name, value in outcome.values.items():
            value = np.asarray(value, float)
            if value.shape[-1:] != (n_wheels,) and value.ndim:
                raise RuntimeError(f"{name}: run gave {value.shape}, store has {n_wheels} wheels")
            arrays[name][local] = value
    report = {"batch": batch, "runs": int(np.prod(block)), "failures": failures,
              "messages": messages, "seconds": time.perf_counter() - start}
    return arrays, report


def run_batch(study_json: str, batch: int, store_path: str, batch_chunks) -> dict:
    """The Dask task: compute one batch and write its region, then its ``batch_done`` flag."""
    study = Study.from_json(study_json)
    space = RunSpace(study, tuple(batch_chunks))
    arrays, report = compute_batch(study, space, batch)
    _store.write_batch(store_path, space, batch, arrays)
    return report


# --- the study --------------------------------------------------------------------------------

def warm_numba_cache(study: Study) -> None:
    """Compile (or load from the cache) the kernels in this process with one short run of the
    study's own model, falling back to a generic quarter-bogie run."""
    from railsweep.kernels import presets, simulate
    space = RunSpace(study)
    point = space.point((0,) * len(space.shape))
    try:
        track, vehicle, kwargs = build_run(study, point)
        kwargs.update(evaluation_length=0.6, run_in=0.0, boundary=1.0, irregularity=None,
                      record_every=1)
        simulate(track, vehicle, **kwargs)
        return
    except Exception:   # noqa: BLE001 - the warm-up only needs the kernels compiled
        pass
    simulate(presets.track("ballasted_uic60"), presets.vehicle("quarter_bogie"), speed=50.0,
             evaluation_length=0.6, run_in=0.0, boundary=1.0)


@dataclass
class StudySummary:
    store: str
    runs_total: int
    runs_done: int
    runs_this_session: int
    failures: dict
    batches_failed: list
    wall_time: float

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
        if self.batches_failed:
            out.append(f"  {len(self.batches_failed)} batch(es) raised and are not stored "
                       f"(first: {self.batches_failed[0]}); rerun to retry them")
        return out


def prepare_store(study: Study, path: Path, fresh: bool) -> tuple[RunSpace, np.ndarray, bool]:
    """(run space, done mask, new store?) after checking or replacing an existing store.

    Nothing is written here; a refused store raises StoreError.
    """
    space = RunSpace(study)
    if path.exists() and not fresh:
        ds = _store.check_compatible(path, study)
        stored = _store.stored_space(ds, study)
        return stored, ds["batch_done"].values.astype(bool), False
    if path.exists() and not _store.looks_like_store(path):
        raise _store.StoreError(f"{path}: exists and is not a Zarr store; not deleting it")
    return space, np.zeros(space.n_batches, bool), True


def _cluster(workers: int, dashboard_address: str | None):
    from distributed import LocalCluster
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        env=dict(WORKER_ENV), dashboard_address=dashboard_address)


def _connect(scheduler: str | None, workers: int, dashboard_address: str | None):
    """(client, cluster or None): the existing scheduler, or a new LocalCluster."""
    from distributed import Client
    try:
        if scheduler:
            return Client(scheduler), None
        cluster = _cluster(workers, dashboard_address)
        try:
            return Client(cluster), cluster
        except BaseException:
            cluster.close()
            raise
    except (OSError, TimeoutError, ValueError) as error:
        where = f"the Dask scheduler at {scheduler}" if scheduler else "a LocalCluster"
        raise ClusterError(f"cannot connect to {where} ({type(error).__name__}: "
                           f"{' '.join(str(error).split())})") from None


def _create_store(path: Path, space: RunSpace, fresh: bool) -> None:
    """Write the template; a failed write (full disk, ...) removes the half-made store."""
    if fresh:
        _store.remove(path)
    try:
        _store.create(path, space)
    except Exception as error:   # noqa: BLE001 - any failed write: no half-made store
        with contextlib.suppress(Exception):
            if path.exists():
                shutil.rmtree(path)
        raise _store.StoreError(f"{path}: cannot create the store "
                                f"({_store.describe_error(error)})") from None


def run_study(study: Study, scheduler: str | None = None, workers: int | None = None,
              fresh: bool = False, batch_size: int | None = None, progress: bool = True,
              dashboard_address: str | None = ":8787", out=None) -> StudySummary:
    """Run (or resume) a study into its store; returns the summary (also printed to ``out``).

    Order: check the settings; take the store's writer lock (``StoreLock``); check an existing
    store against the study; start or reach the cluster; only then delete (``fresh``) or create
    the store. So a refused argument, store, lock or cluster leaves an existing store unchanged
    and makes none. Each batch is submitted with ``retries=BATCH_RETRIES``: a batch is a pure
    function of (study, batch) and rewrites its whole region, so rerunning it is safe (and a
    batch whose worker died is rerun by the scheduler the same way).
    """
    from distributed import as_completed
    from tqdm import tqdm

    out = sys.stdout if out is None else out
    started = time.perf_counter()
    study = study.with_execution(batch_size=batch_size, workers=workers)
    path = Path(study.store).resolve()
    with _store.StoreLock(path) as lock:
        if lock.note:
            print(lock.note, file=out)
        space, done, new = prepare_store(study, path, fresh)
        if not new and space.chunks != RunSpace(study).chunks and batch_size is not None:
            print(f"note: resuming with the store's batch shape {space.chunks} "
                  f"(batch size {math.prod(space.chunks)}); use --fresh for batch size "
                  f"{batch_size}", file=out)
        pending = [b for b in range(space.n_batches) if not done[b]]
        runs_done_before = sum(space.batch_runs(b) for b in range(space.n_batches) if done[b])
        client = cluster = None
        try:
            if pending:
                warm_numba_cache(study)
                if scheduler and workers is not None:
                    print(f"note: --workers {workers} ignored; the cluster at {scheduler} has "
                          f"its own workers", file=out)
                client, cluster = _connect(scheduler, study.execution["workers"],
                                           dashboard_address)
            if new:
                path.parent.mkdir(parents=True, exist_ok=True)
                _create_store(path, space, fresh)
            print(f"study {study.name} ({study.hash[:12]}): {space.size} runs in "
                  f"{space.n_batches} batches of up to {math.prod(space.chunks)}; dims "
                  f"{dict(zip(space.names, space.shape))}", file=out)
            if runs_done_before:
                print(f"resuming: {space.n_batches - len(pending)} batches "
                      f"({runs_done_before} runs) already in {path}", file=out)
            batches_failed, runs_session = [], 0
            if pending:
                batches_failed, runs_session = _run_batches(
                    client, study, space, path, pending, runs_done_before, progress, out,
                    as_completed, tqdm)
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
    final = _store.progress(_store.open_store(path))
    summary = StudySummary(
        store=str(path), runs_total=final["runs_total"], runs_done=final["runs_done"],
        runs_this_session=runs_session, failures=final["failures"],
        batches_failed=batches_failed, wall_time=time.perf_counter() - started)
    for line in summary.lines():
        print(line, file=out)
    return summary


def _run_batches(client, study, space, path, pending, runs_done_before, progress, out,
                 as_completed, tqdm) -> tuple[list, int]:
    """Submit the pending batches and collect them as they finish: (failed batches, runs)."""
    served = importlib.util.find_spec("bokeh") is not None
    print(f"dashboard: {client.dashboard_link}"
          + ("" if served else " (not served: install bokeh to view it)"), file=out, flush=True)
    study_json = study.to_json()
    chunks = list(space.chunks)
    futures = [client.submit(run_batch, study_json, b, str(path), chunks,
                             key=f"railsweep-batch-{study.hash[:12]}-{b}", pure=False,
                             retries=BATCH_RETRIES)
               for b in pending]
    reasons = _store.status_reasons()
    batches_failed, runs_session, shown = [], 0, 0
    bar = tqdm(total=space.size, initial=runs_done_before, unit="run", desc=study.name,
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    with bar:
        for future in as_completed(futures):
            try:
                report = future.result()
            except Exception as error:   # noqa: BLE001 - report and go on
                batch = int(future.key.rsplit("-", 1)[1])
                message = " ".join(str(error).split())
                if not isinstance(error, _store.BatchWriteError):
                    message = f"batch {batch}: {type(error).__name__}: {message}"
                batches_failed.append(message)
                bar.write(f"error: {message}", file=sys.stderr)
                bar.update(space.batch_runs(batch))
                continue
            runs_session += report["runs"]
            for index, code, message in report["messages"]:
                shown += 1
                if shown <= MESSAGES_SHOWN:
                    bar.write(failure_line(space, index, str(reasons.get(code, code)),
                                           message), file=sys.stderr)
                if shown == MESSAGES_SHOWN:
                    bar.write("(further failure messages not shown; `railsweep status` "
                              "counts them by reason)", file=sys.stderr)
            bar.update(report["runs"])
    return batches_failed, runs_session
