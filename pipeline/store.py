"""The study's Zarr store (through xarray): template, per-batch region writes, resume state.

Layout (``xr.open_zarr(path)`` opens it):

* dims: the run grid's dims (sweep axes in file order, ``sample`` for Sobol studies,
  ``realisation``), plus ``wheel``, ``batch`` and, with histories, ``time``. Every dim has a
  coordinate with ``units`` and ``long_name``; ``speed_kmh`` also carries ``speed`` [m/s];
  ``sample`` carries one coordinate per uncertain parameter (its sampled values); ``wheel``
  carries ``wheel_offset`` [m]. No MultiIndex.
* per-run summaries (grid dims): ``dynamic_amplification``, ``min_contact_force``,
  ``unloading_ratio``, ``contact_loss_time`` (extreme over the wheels) and the same four with
  the ``wheel`` dim (``*_per_wheel``), ``static_wheel_load`` (grid, wheel), ``max_pad_force``,
  ``max_sleeper_displacement``, ``max_ballast_force``; ``status`` (int8: 0 ok, > 0 failure code,
  -1 not run; codes in ``flag_values`` / ``flag_meanings`` and the ``failure_reasons`` attr).
* optional histories (grid dims, time, wheel), resampled to ``outputs.history_dt``.
* ``batch_done(batch)`` int8: 1 once a batch's data are written (written after the data).
* attrs: ``study`` (canonical JSON of the parsed study), ``study_hash``, ``study_name``,
  ``railsweep_version``, ``batch_chunks`` / ``batch_dims`` (the batch = chunk shape),
  ``failure_reasons`` (JSON code table), ``realisation_role``, ``sobol_problem`` (JSON SALib
  problem, Sobol studies only).

Chunks: per-run variables are chunked exactly by the batch shape along the grid dims (whole
``wheel`` and ``time``), so each batch writes one chunk per variable and no two batches share a
chunk; ``batch_done`` has one chunk per batch. The template is written once with
``compute=False`` (coordinates and metadata, consolidated); batches only write data chunks
(``region=...``, no metadata change), so the consolidated metadata stays valid.

Writer lock: one ``railsweep run`` writes a store at a time. It holds ``STORE.lock`` (a file
next to the store, holding pid, host and start time) with an exclusive ``flock`` for the whole
run; the kernel drops the flock when the process dies, so the lock of a killed run is stale and
the next run takes it over (with a note naming the dead pid). A lock file naming another host
is never taken over: flock is not shared by every network file system.

Consistency (:func:`verify`): a batch marked done holds a status >= 0 for every run, finite
summaries for the ok runs and NaN for the failed ones; a batch not marked done holds nothing
(status -1, every value the NaN fill). A batch whose write fails removes what it wrote, so a
full disk or an unwritable chunk leaves the batch "not run", never half there and marked done.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import json
import os
import shutil
import socket
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

from .space import RunSpace, sobol_problem
from .study import Study, canonical_json

NOT_RUN = -1
OK = 0
INVALID_PARAMETERS = 10
RUN_EXCEPTION = 11
PIPELINE_REASONS = {
    NOT_RUN: "not run",
    INVALID_PARAMETERS: "model rejected the run parameters",
    RUN_EXCEPTION: "exception inside the run",
}

SCALAR_SUMMARIES = {
    "dynamic_amplification": ("1", "dynamic amplification factor: max over wheels of the max "
                                   "contact force / static wheel load in the window"),
    "min_contact_force": ("N", "minimum contact force over wheels in the window"),
    "unloading_ratio": ("1", "max over wheels of 1 - min contact force / static wheel load"),
    "contact_loss_time": ("s", "longest time without contact of any wheel in the window"),
    "max_pad_force": ("N", "maximum rail pad force over the window supports"),
    "max_sleeper_displacement": ("m", "maximum sleeper displacement (downward) over the "
                                      "window supports"),
    "max_ballast_force": ("N", "maximum ballast force over the window supports"),
}
WHEEL_SUMMARIES = {
    "dynamic_amplification_per_wheel": ("1", "max contact force / static wheel load in the "
                                             "window, per wheel"),
    "min_contact_force_per_wheel": ("N", "minimum contact force in the window, per wheel"),
    "unloading_ratio_per_wheel": ("1", "1 - min contact force / static wheel load, per wheel"),
    "contact_loss_time_per_wheel": ("s", "time without contact in the window, per wheel"),
    "static_wheel_load": ("N", "nominal static wheel load of the run's vehicle"),
}
HISTORY_ATTRS = {
    "contact_force": ("N", "wheel-rail contact force (compression positive)"),
    "wheel_displacement": ("m", "wheel vertical displacement (downward positive)"),
    "rail_displacement": ("m", "rail vertical displacement under the wheel"),
    "irregularity": ("m", "rail irregularity plus wheel defect seen by the wheel"),
}


class StoreError(RuntimeError):
    """A store that cannot be used for this study (one-line message)."""


class BatchWriteError(RuntimeError):
    """A batch could not be written; its region was reset to "not run" (one-line message)."""


def status_reasons() -> dict:
    """Code table of ``status``: kernel status codes and the pipeline's own."""
    from railsweep.kernels.integrate import STATUS_REASONS
    table = dict(STATUS_REASONS)
    table.update(PIPELINE_REASONS)
    return dict(sorted(table.items()))


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("railsweep")
    except PackageNotFoundError:
        return "unknown"


def nominal_vehicle(study: Study):
    from .model import build_vehicle
    return build_vehicle(study.model["vehicle"])


def history_time(study: Study) -> np.ndarray | None:
    """Common time grid [s] of the histories: 0 .. the longest run (slowest speed)."""
    outputs = study.outputs
    if not outputs["histories"]:
        return None
    model = study.model
    vehicle = nominal_vehicle(study)
    speeds = [v for a in study.axes if a["kind"] == "speed" for v in a["values"]]
    duration = (vehicle.length + model["run_in"] + model["evaluation_length"]) / (
        min(speeds) / 3.6)
    n = int(np.floor(duration / outputs["history_dt"] + 1e-9)) + 1
    return np.arange(n) * outputs["history_dt"]


def template(space: RunSpace) -> xr.Dataset:
    """The store's dataset with dask-backed, chunk-aligned, not yet computed variables."""
    import dask.array as da

    study = space.study
    vehicle = nominal_vehicle(study)
    n_wheels = vehicle.n_wheels
    grid_dims = space.names
    grid_shape = space.shape
    chunks = space.chunks
    coords = {}
    for dim in space.dims:
        coords[dim.name] = (dim.name, dim.values, dict(dim.attrs))
        for name, (values, attrs) in dim.extra.items():
            coords[name] = (dim.name, values, dict(attrs))
    coords["wheel"] = ("wheel", np.arange(n_wheels),
                       {"units": "1", "long_name": "wheel index from the front"})
    coords["wheel_offset"] = ("wheel", vehicle.wheel_offsets,
                              {"units": "m", "long_name": "distance behind the leading wheel "
                                                          "(nominal vehicle)"})
    coords["batch"] = ("batch", np.arange(space.n_batches),
                       {"units": "1", "long_name": "batch index (one chunk of the run grid)"})

    data = {}
    for name, (units, long_name) in SCALAR_SUMMARIES.items():
        data[name] = (grid_dims, da.full(grid_shape, np.nan, chunks=chunks),
                      {"units": units, "long_name": long_name})
    wheel_dims = grid_dims + ("wheel",)
    for name, (units, long_name) in WHEEL_SUMMARIES.items():
        data[name] = (wheel_dims, da.full(grid_shape + (n_wheels,), np.nan,
                                          chunks=chunks + (n_wheels,)),
                      {"units": units, "long_name": long_name})
    reasons = status_reasons()
    data["status"] = (grid_dims, da.full(grid_shape, NOT_RUN, dtype="int8", chunks=chunks), {
        "units": "1", "long_name": "run status (0 ok, > 0 failure code, -1 not run)",
        "flag_values": list(reasons), "flag_meanings": json.dumps(reasons),
    })
    time = history_time(study)
    if time is not None:
        coords["time"] = ("time", time, {"units": "s", "long_name": "time since the run start "
                                                                  "(histories resampled)"})
        for channel in study.outputs["histories"]:
            units, long_name = HISTORY_ATTRS[channel]
            shape = grid_shape + (time.size, n_wheels)
            data[channel] = (grid_dims + ("time", "wheel"),
                             da.full(shape, np.nan, chunks=chunks + (time.size, n_wheels)),
                             {"units": units, "long_name": long_name + ", linear resampling; "
                              "NaN after the run ends"})
    data["batch_done"] = (("batch",), da.zeros(space.n_batches, dtype="int8", chunks=1),
                          {"units": "1", "long_name": "1 once the batch's runs are written"})
    attrs = {
        "title": f"railsweep study {study.name}",
        "study_name": study.name,
        "study": study.to_json(),
        "study_hash": study.hash,
        "railsweep_version": package_version(),
        "batch_dims": list(grid_dims),
        "batch_chunks": [int(c) for c in chunks],
        "failure_reasons": json.dumps({str(k): v for k, v in reasons.items()}),
        "realisation_role": "replication (every sample point runs every realisation with the "
                            "same profiles); not a Sobol input",
    }
    problem = sobol_problem(study)
    if problem is not None:
        attrs["sobol_problem"] = canonical_json(problem)
        attrs["sobol_second_order"] = int(study.sensitivity["second_order"])
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _encoding() -> dict:
    """Zarr fill values of the integer variables (-1: not run; 0: batch not done)."""
    return {"status": {"fill_value": NOT_RUN}, "batch_done": {"fill_value": 0}}


@contextlib.contextmanager
def _quiet():
    """Silence zarr's note that consolidated metadata is not in the v3 spec (we want it so
    that ``xr.open_zarr(path)`` opens the store fast and without a warning)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part")
        yield


def looks_like_store(path: Path) -> bool:
    return path.is_dir() and ((path / "zarr.json").exists() or (path / ".zgroup").exists())


def create(path, space: RunSpace) -> None:
    """Write the template (metadata and coordinates) at ``path``."""
    path = Path(path)
    ds = template(space)
    with _quiet():
        ds.to_zarr(path, mode="w", compute=False, consolidated=True, encoding=_encoding())


def remove(path) -> None:
    """Delete a store (only a directory that is a Zarr store)."""
    path = Path(path)
    if not path.exists():
        return
    if not looks_like_store(path):
        raise StoreError(f"{path}: exists and is not a Zarr store; not deleting it")
    shutil.rmtree(path)


def open_store(path) -> xr.Dataset:
    path = Path(path)
    if not looks_like_store(path):
        raise StoreError(f"{path}: not a Zarr store")
    try:
        return xr.open_zarr(path)
    except Exception as error:   # noqa: BLE001 - any reader failure: the store is unusable
        raise StoreError(f"{path}: cannot open the store ({type(error).__name__}: "
                         f"{' '.join(str(error).split())})") from None


def check_compatible(path, study: Study) -> xr.Dataset:
    """Open an existing store and refuse it unless it was made by this study definition."""
    ds = open_store(path)
    found = ds.attrs.get("study_hash")
    if found is None:
        raise StoreError(f"{path}: not a railsweep study store (no study_hash); use --fresh "
                         f"to overwrite it")
    if found != study.hash:
        raise StoreError(f"{path}: made by a different study definition (hash {found[:12]} "
                         f"!= {study.hash[:12]}); use --fresh to delete and rewrite it")
    return ds


def stored_space(ds: xr.Dataset, study: Study) -> RunSpace:
    """The run space with the store's batch shape (the batch size it was created with)."""
    return RunSpace(study, batch_chunks=tuple(ds.attrs["batch_chunks"]))


def completed_batches(path) -> np.ndarray:
    """Boolean mask of the batches whose data are written."""
    ds = open_store(path)
    return ds["batch_done"].values.astype(bool)


def _variable_dims(space: RunSpace, name: str) -> tuple:
    if name in WHEEL_SUMMARIES:
        return space.names + ("wheel",)
    if name in HISTORY_ATTRS:
        return space.names + ("time", "wheel")
    return space.names


def _reset_region(path, space: RunSpace, batch: int) -> None:
    """Write the fill values (NaN, status -1) over every per-run variable of one batch's region;
    zarr then drops the chunks (``write_empty_chunks`` is off), which needs no space."""
    region = space.batch_region(batch)
    block = tuple(s.stop - s.start for s in region.values())
    ds = open_store(path)
    data = {}
    for name in ds.data_vars:
        if name == "batch_done":
            continue
        dims = ds[name].dims
        if dims[:len(space.names)] != space.names:
            continue
        shape = block + tuple(ds.sizes[d] for d in dims[len(space.names):])
        fill = np.full(shape, NOT_RUN, "int8") if name == "status" else np.full(shape, np.nan)
        data[name] = (dims, fill)
    xr.Dataset(data).to_zarr(path, region=region, consolidated=False)


def write_batch(path, space: RunSpace, batch: int, values: dict) -> None:
    """Write one batch's arrays into its own region, then mark the batch done.

    values: variable name -> array of the batch block's shape (plus wheel / time dims).
    If any write fails (full disk, unwritable chunk, ...), the region is reset to "not run"
    and :class:`BatchWriteError` says why; ``batch_done`` stays 0.
    """
    region = space.batch_region(batch)
    data = {name: (_variable_dims(space, name), array) for name, array in values.items()}
    try:
        xr.Dataset(data).to_zarr(path, region=region, consolidated=False)
        done = xr.Dataset({"batch_done": (("batch",), np.ones(1, "int8"))})
        done.to_zarr(path, region={"batch": slice(batch, batch + 1)}, consolidated=False)
    except Exception as error:   # noqa: BLE001 - any failed write: undo, then say why
        cause = describe_error(error)
        try:
            _reset_region(path, space, batch)
            undone = "its partial data removed"
        except Exception as undo_error:   # noqa: BLE001
            undone = (f"its partial data could not be removed ({describe_error(undo_error)}); "
                      f"rerun `railsweep run` to rewrite it")
        raise BatchWriteError(f"batch {batch}: cannot write to {path}: {cause}; the batch is "
                              f"not marked done, {undone}") from None


def describe_error(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror:
        where = f" ({error.filename})" if error.filename else ""
        name = errno.errorcode.get(error.errno, type(error).__name__)
        return f"{error.strerror} [{name}]{where}"
    return f"{type(error).__name__}: {' '.join(str(error).split())}"


def progress(ds: xr.Dataset) -> dict:
    """Runs done/total and failures by reason, from a store."""
    status = ds["status"].values
    reasons = {int(k): v for k, v in json.loads(ds.attrs["failure_reasons"]).items()}
    done_batches = ds["batch_done"].values.astype(bool)
    codes, counts = np.unique(status[status > 0], return_counts=True)
    return {
        "study_name": ds.attrs.get("study_name", "?"),
        "study_hash": ds.attrs.get("study_hash", "?"),
        "runs_total": int(status.size),
        "runs_done": int((status >= 0).sum()),
        "runs_ok": int((status == 0).sum()),
        "batches_total": int(done_batches.size),
        "batches_done": int(done_batches.sum()),
        "failures": {reasons.get(int(c), f"status {int(c)}"): int(n)
                     for c, n in zip(codes, counts)},
    }


# --- writer lock ----------------------------------------------------------------------------------

def lock_path(path) -> Path:
    """The lock file of a store: ``STORE.lock`` next to it."""
    path = Path(path)
    return path.with_name(path.name + ".lock")


def _process_start(pid: int) -> str | None:
    """Start time of a process in clock ticks since boot (Linux /proc), to tell a reused pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rpartition(")")[2].split()[19]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read_lock(path: Path) -> dict:
    try:
        info = json.loads(path.read_text())
        return info if isinstance(info, dict) else {}
    except (OSError, ValueError):
        return {}


def _holder(info: dict) -> str:
    if not info:
        return "an unknown process"
    return (f"pid {info.get('pid', '?')} on host {info.get('host', '?')} since "
            f"{info.get('since', '?')}")


def lock_holder(path) -> dict | None:
    """The lock file's content if a live process on this host (or any process on another host)
    names itself in it, else None."""
    info = _read_lock(lock_path(path))
    if not info:
        return None
    if info.get("host") != socket.gethostname():
        return info
    pid = info.get("pid")
    if isinstance(pid, int) and _pid_alive(pid) and _process_start(pid) == info.get("start"):
        return info
    return None


class StoreLock:
    """The exclusive writer lock of a store (see the module docstring). ``acquire`` creates the
    store's parent directories if needed; ``release`` removes the lock file and any of those
    directories left empty when no store was made."""

    def __init__(self, path):
        self.store = Path(path)
        self.path = lock_path(path)
        self.note = ""       # set when a stale lock was taken over
        self._fd = None
        self._made_dirs = []

    def acquire(self) -> "StoreLock":
        import fcntl

        parent = self.path.parent
        missing = []
        probe = parent
        while not probe.exists() and probe != probe.parent:
            missing.append(probe)
            probe = probe.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise StoreError(f"{self.store}: cannot create the store's directory {parent} "
                             f"({describe_error(error)})") from None
        self._made_dirs = missing
        for _ in range(100):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as error:
                self._remove_made_dirs()
                raise StoreError(f"{self.store}: cannot create the lock file {self.path} "
                                 f"({describe_error(error)}); is the directory writable?") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                info = _read_lock(self.path)
                raise StoreError(f"{self.store}: another `railsweep run` is writing this store "
                                 f"({_holder(info)}); wait for it to end or stop it") from None
            # the holder may have removed the file between our open and flock: lock the file
            # that is at the path now
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            previous = _read_lock(self.path)
            host = socket.gethostname()
            if previous and previous.get("host") != host:
                os.close(fd)
                raise StoreError(f"{self.store}: locked by a `railsweep run` on another host "
                                 f"({_holder(previous)}); if no run is going on there, delete "
                                 f"{self.path}")
            if previous:
                pid = previous.get("pid")
                alive = (isinstance(pid, int) and _pid_alive(pid)
                         and _process_start(pid) == previous.get("start"))
                gone = "no longer holds it" if alive else "is gone"
                self.note = (f"note: taking over the stale lock {self.path} of pid {pid} "
                             f"(since {previous.get('since', '?')}); that process {gone}")
            info = {"pid": os.getpid(), "host": host, "start": _process_start(os.getpid()),
                    "since": datetime.datetime.now().isoformat(timespec="seconds")}
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(info).encode(), 0)
            os.fsync(fd)
            self._fd = fd
            return self
        raise StoreError(f"{self.store}: could not take the lock {self.path} (it keeps changing)")

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)
            self._fd = None
        if not self.store.exists():
            self._remove_made_dirs()

    def _remove_made_dirs(self) -> None:
        for directory in self._made_dirs:
            try:
                directory.rmdir()
            except OSError:
                break

    def __enter__(self) -> "StoreLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


# --- consistency check ----------------------------------------------------------------------------

def _finite_counts(ds: xr.Dataset, name: str, grid: tuple) -> np.ndarray:
    """Finite values per run (grid shape) of one variable, computed chunk by chunk."""
    var = ds[name]
    extra = [d for d in var.dims if d not in grid]
    finite = np.isfinite(var)
    return (finite.sum(extra) if extra else finite.astype(int)).values


def _region_text(space: RunSpace, batch: int) -> str:
    region = space.batch_region(batch)
    return ", ".join(f"{d} {s.start}" if s.stop - s.start == 1 else f"{d} {s.start}:{s.stop}"
                     for d, s in region.items())


def verify(path) -> list:
    """Problems found in a study store (empty if consistent); see the module docstring.

    Checks the metadata (study JSON against its hash, batch shape against the grid), then every
    batch: done -> every run has a known status >= 0, ok runs have finite summaries (and a
    history that starts), failed runs hold only NaN; not done -> status -1 and only NaN."""
    ds = open_store(path)
    for attr in ("study", "study_hash", "batch_chunks", "batch_dims", "failure_reasons"):
        if attr not in ds.attrs:
            return [f"attribute {attr!r} missing: not a railsweep study store"]
    problems = []
    try:
        study = Study.from_json(ds.attrs["study"])
        if study.hash != ds.attrs["study_hash"]:
            problems.append(f"study_hash {ds.attrs['study_hash'][:12]} does not match the stored "
                            f"study definition (hash {study.hash[:12]})")
        space = stored_space(ds, study)
    except Exception as error:   # noqa: BLE001 - any failure: the metadata are unusable
        return problems + [f"stored study definition unusable ({describe_error(error)})"]
    grid = space.names
    if tuple(ds.attrs["batch_dims"]) != grid or any(
            ds.sizes.get(d) != n for d, n in zip(grid, space.shape)):
        return problems + [f"grid {dict(ds.sizes)} does not match the study's dims "
                           f"{dict(zip(grid, space.shape))}"]
    if ds.sizes.get("batch") != space.n_batches:
        return problems + [f"batch dim {ds.sizes.get('batch')} != {space.n_batches} batches"]
    codes = {int(k) for k in json.loads(ds.attrs["failure_reasons"])}
    try:
        status = ds["status"].values
        done = ds["batch_done"].values
    except Exception as error:   # noqa: BLE001
        return problems + [f"cannot read status / batch_done ({describe_error(error)})"]
    names = [n for n in ds.data_vars if n not in ("status", "batch_done")
             and ds[n].dims[:len(grid)] == grid]
    finite, sizes, unreadable = {}, {}, {}
    for name in names:
        sizes[name] = int(np.prod([ds.sizes[d] for d in ds[name].dims[len(grid):]]))
        try:
            finite[name] = _finite_counts(ds, name, grid)
        except Exception:   # noqa: BLE001 - find the batches whose chunks do not read
            counts = np.zeros(space.shape, int)
            for b in range(space.n_batches):
                region = space.batch_region(b)
                try:
                    counts[tuple(region.values())] = _finite_counts(ds.isel(region), name, grid)
                except Exception as error:   # noqa: BLE001
                    unreadable.setdefault(b, []).append(f"{name} ({describe_error(error)})")
            finite[name] = counts
    summaries = [n for n in names if n in SCALAR_SUMMARIES or n in WHEEL_SUMMARIES]
    histories = [n for n in names if n in HISTORY_ATTRS]
    for b in range(space.n_batches):
        where = f"batch {b} ({_region_text(space, b)})"
        index = tuple(space.batch_region(b).values())
        s = status[index]
        for text in unreadable.get(b, []):
            problems.append(f"{where}: cannot read {text}")
        if done[b] not in (0, 1):
            problems.append(f"{where}: batch_done is {int(done[b])}, expected 0 or 1")
            continue
        if done[b] == 1:
            not_run = int((s == NOT_RUN).sum())
            if not_run:
                problems.append(f"{where}: marked done but {not_run} run(s) have status -1 "
                                f"(not run)")
            unknown = sorted({int(c) for c in np.unique(s)} - codes)
            if unknown:
                problems.append(f"{where}: unknown status code(s) {unknown}")
            ok, failed = s == OK, s > OK
            bad_runs, bad_names = np.zeros(s.shape, bool), []
            for name in summaries:
                bad = ok & (finite[name][index] < sizes[name])
                if bad.any():
                    bad_runs |= bad
                    bad_names.append(name)
            if bad_names:
                problems.append(f"{where}: {int(bad_runs.sum())} ok run(s) with non-finite "
                                f"{', '.join(bad_names)}")
            empty = [name for name in histories if (ok & (finite[name][index] == 0)).any()]
            if empty:
                problems.append(f"{where}: ok run(s) with an all-NaN history of "
                                f"{', '.join(empty)}")
            bad_runs, bad_names = np.zeros(s.shape, bool), []
            for name in names:
                bad = failed & (finite[name][index] > 0)
                if bad.any():
                    bad_runs |= bad
                    bad_names.append(name)
            if bad_names:
                problems.append(f"{where}: {int(bad_runs.sum())} failed run(s) hold data in "
                                f"{', '.join(bad_names)} (expected NaN)")
        else:
            with_status = int((s != NOT_RUN).sum())
            if with_status:
                problems.append(f"{where}: not marked done but {with_status} run(s) have a "
                                f"status (expected -1; an interrupted write: `railsweep run` "
                                f"rewrites it)")
            holding = [name for name in names if (finite[name][index] > 0).any()]
            if holding:
                problems.append(f"{where}: not marked done but holds data in "
                                f"{', '.join(holding)} (expected NaN; an interrupted write: "
                                f"`railsweep run` rewrites it)")
    return problems
