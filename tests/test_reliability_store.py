"""Reliability of the store, round 2: orphaned batches cannot write, resume knows what changed,
studies grow, stores are whole or absent, damage is repaired, implausible runs are flagged and
every invocation is logged (each fault provoked for real)."""

import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import zarr

from railsweep.pipeline.execute import run as pipeline_run
from railsweep.pipeline import store
from railsweep.pipeline import identity as identity_module
from railsweep.pipeline.cli import main
from railsweep.pipeline.space import RunSpace
from railsweep.pipeline.study import load_study

from processes import free_port, start, stop, wait_for

BIN = Path(sys.executable).parent
RAILSWEEP = [str(BIN / "railsweep")] if (BIN / "railsweep").exists() else [
    sys.executable, "-m", "railsweep.pipeline.cli"]
DASK = BIN / "dask"

# 2 speeds x REALISATIONS of a quarter bogie over a 5 m window, batches of 5 runs.
STUDY = """\
[study]
name = "{name}"
description = "store reliability"

[model]
contact = "hertz"
evaluation_length = 5.0
run_in = 3.0
boundary = 3.0

[model.track]
preset = "ballasted_uic60"

[model.vehicle]
preset = "quarter_bogie"

[axes]
speed_kmh = [160, 320]

[monte_carlo]
realisations = {realisations}
seed = 7
psd = "german_low"

[outputs]
store = "{store}"

[execution]
batch_size = 5
workers = 2
"""


def write(directory: Path, name: str, realisations: int = 10, store_path=None,
          text: str = STUDY, study_name: str = "grow") -> Path:
    path = directory / f"{name}.toml"
    store_path = directory / f"{name}.zarr" if store_path is None else Path(store_path)
    path.write_text(text.format(name=study_name, realisations=realisations,
                                store=store_path.as_posix()))
    return path


def run(path, **kwargs):
    out = io.StringIO()
    summary = pipeline_run.run_study(load_study(path), progress=False, dashboard_address=":0",
                                     out=out, **kwargs)
    return summary, out.getvalue()


def data_of(path) -> xr.Dataset:
    """The store's data: every variable and coordinate; attributes without the run log and the
    study JSON's store path."""
    ds = xr.open_zarr(path).load()
    for name in store.LOG_ATTRS:
        ds.attrs.pop(name)
    definition = json.loads(ds.attrs.pop("study"))
    definition["outputs"].pop("store")
    ds.attrs["study"] = definition
    return ds


def assert_same_data(path_a, path_b):
    a, b = data_of(path_a), data_of(path_b)
    assert set(a.variables) == set(b.variables)
    for name in a.variables:
        xr.testing.assert_identical(a[name], b[name])
        assert a[name].dtype == b[name].dtype, name
    assert a.attrs == b.attrs


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("store_reliability")


@pytest.fixture(scope="module")
def fresh10(root):
    """The 10-realisation study run once, uninterrupted."""
    summary, _ = run(write(root, "fresh10"))
    assert summary.runs_done == 20 and not summary.batches_failed
    return Path(summary.store)


# --- resume identity ----------------------------------------------------------------------------

def test_changed_preset_value__resume_refused_naming_the_value_old_and_new(root, monkeypatch):
    from railsweep.kernels import presets
    path = write(root, "preset_change")
    study = load_study(path)
    store.create(root / "preset_change.zarr", RunSpace(study))
    old = presets._TRACKS["ballasted_uic60"]["pad_stiffness"]
    monkeypatch.setitem(presets._TRACKS["ballasted_uic60"], "pad_stiffness", old * 1.5)
    with pytest.raises(store.StoreError) as error:
        pipeline_run.plan_store(load_study(path), root / "preset_change.zarr", fresh=False)
    message = str(error.value)
    assert "\n" not in message
    assert f"resolved.track.pad_stiffness {old!r} -> {old * 1.5!r}" in message, message


def test_changed_kernel_or_version__resume_refused_naming_it(root, monkeypatch):
    path = write(root, "kernel_change")
    store.create(root / "kernel_change.zarr", RunSpace(load_study(path)))
    real = identity_module.kernel_version()
    monkeypatch.setattr(identity_module, "kernel_version", lambda: "0123456789abcdef")
    with pytest.raises(store.StoreError, match=f'kernel_version "{real}" -> '
                                               f'"0123456789abcdef"'):
        pipeline_run.plan_store(load_study(path), root / "kernel_change.zarr", fresh=False)


def test_changed_description__same_study(root):
    path = write(root, "description")
    store.create(root / "description.zarr", RunSpace(load_study(path)))
    path.write_text(path.read_text().replace('"store reliability"', '"another text"'))
    plan = pipeline_run.plan_store(load_study(path), root / "description.zarr", fresh=False)
    assert plan.action == "resume"


def test_study_name_with_trailing_newline__refused(root, capsys):
    path = write(root, "newline_name", study_name="grow\\n")
    assert main(["run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "study.name: 'grow\\n' may only hold" in err, err
    assert not (root / "newline_name.zarr").exists()


# --- growing a study ----------------------------------------------------------------------------

@pytest.mark.slow
def test_growing_realisations_5_to_10__store_identical_to_a_fresh_10_run(root, fresh10):
    path = write(root, "grown", realisations=5)
    summary, _ = run(path)
    assert summary.runs_done == 10
    store_path = Path(summary.store)
    before = zarr.open_array(store_path / "dynamic_amplification", mode="r")[...]
    path = write(root, "grown", realisations=10)
    summary, out = run(path)
    assert "growing the study (monte_carlo.realisations 5 -> 10): 2 of 4 batches kept" in out, out
    assert summary.runs_this_session == 10 and summary.runs_done == 20
    assert_same_data(fresh10, store_path)
    after = zarr.open_array(store_path / "dynamic_amplification", mode="r")[...]
    assert after[:, :5].tobytes() == before.tobytes()   # the existing runs: the very same bits
    assert store.verify(store_path) == []
    log = json.loads(xr.open_zarr(store_path).attrs["run_log"])
    assert [e["runs_computed"] for e in log] == [10, 10]
    assert [e["runs_total"] for e in log] == [10, 20]


@pytest.mark.slow
def test_speed_list_gaining_a_value__appends_the_runs(root):
    path = write(root, "speeds", realisations=5)
    run(path)
    path.write_text(path.read_text().replace("[160, 320]", "[160, 320, 360]"))
    summary, out = run(path)
    assert "axes.speed_kmh.values [160.0,320.0] -> [160.0,320.0,360.0]" in out, out
    assert summary.runs_this_session == 5 and summary.runs_done == 15
    reference_path = write(root, "speeds_fresh", realisations=5)
    reference_path.write_text(reference_path.read_text().replace("[160, 320]", "[160, 320, 360]"))
    reference, _ = run(reference_path)
    assert_same_data(reference.store, summary.store)


def test_changed_seed__refused_naming_monte_carlo_seed_and_every_other_field(root, capsys):
    path = write(root, "seed_change", realisations=5)
    store.create(root / "seed_change.zarr", RunSpace(load_study(path)))
    path.write_text(path.read_text().replace("seed = 7", "seed = 8")
                    .replace("realisations = 5", "realisations = 6")
                    .replace("evaluation_length = 5.0", "evaluation_length = 6.0"))
    before = sorted(p.name for p in (root / "seed_change.zarr").rglob("*"))
    assert main(["run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    for field in ("monte_carlo.seed 7 -> 8", "monte_carlo.realisations 5 -> 6",
                  "model.evaluation_length 5.0 -> 6.0"):
        assert field in err, err
    assert sorted(p.name for p in (root / "seed_change.zarr").rglob("*")) == before


def test_shrinking_or_reordering__refused(root):
    path = write(root, "shrink", realisations=5)
    store.create(root / "shrink.zarr", RunSpace(load_study(path)))
    for old, new in (("realisations = 5", "realisations = 4"),
                     ("[160, 320]", "[120, 160, 320]")):
        changed = write(root, "shrink_changed", realisations=5, store_path=root / "shrink.zarr")
        changed.write_text(changed.read_text().replace(old, new))
        with pytest.raises(store.StoreError, match="different study definition"):
            pipeline_run.plan_store(load_study(changed), root / "shrink.zarr", fresh=False)


# --- half-made stores ---------------------------------------------------------------------------

def _killed_run(root: Path, path: Path, point: str, extra=()) -> None:
    env = {**os.environ, "RAILSWEEP_FAULT": f"kill-at:{point}"}
    proc = subprocess.Popen(RAILSWEEP + ["run", str(path), "--no-progress", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                            start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=240)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)   # the LocalCluster's workers
        except ProcessLookupError:
            pass
    assert proc.returncode == -signal.SIGKILL, out.decode()


@pytest.mark.slow
@pytest.mark.parametrize("point", ["template-written", "store-renamed"])
def test_sigkill_during_store_creation__no_half_store_and_rerun_identical(root, fresh10,
                                                                         point):
    path = write(root, f"created_{point}")
    store_path = root / f"created_{point}.zarr"
    _killed_run(root, path, point)
    if point == "template-written":
        assert not store_path.exists()
        assert store.leftovers(store_path)   # the half-made template, under a hidden name
    else:
        assert store.verify(store_path) == []
    summary, out = run(path)
    assert summary.runs_done == 20 and not summary.batches_failed
    assert not store.leftovers(store_path)
    assert_same_data(fresh10, store_path)


@pytest.mark.slow
@pytest.mark.parametrize("point", ["grown-template-written", "old-store-moved"])
def test_sigkill_while_growing__old_store_kept_and_rerun_identical(root, fresh10, point):
    path = write(root, f"grow_{point}", realisations=5)
    run(path)
    store_path = root / f"grow_{point}.zarr"
    path = write(root, f"grow_{point}", realisations=10)
    _killed_run(root, path, point)
    summary, out = run(path)
    if point == "old-store-moved":
        assert "restored" in out, out
    assert summary.runs_this_session == 10, out
    assert not store.leftovers(store_path)
    assert_same_data(fresh10, store_path)


@pytest.mark.slow
def test_sigkill_during_fresh__old_store_gone_and_rerun_identical(root, fresh10):
    """--fresh renames the old store aside before deleting it: killed in between, the next run
    removes the leftover and writes the study whole."""
    path = write(root, "fresh_killed")
    store_path = root / "fresh_killed.zarr"
    shutil.copytree(fresh10, store_path)
    _killed_run(root, path, "old-store-renamed-for-deletion", extra=["--fresh"])
    assert not store_path.exists() and store.leftovers(store_path)
    summary, out = run(path)
    assert "removed" in out and summary.runs_this_session == 20, out
    assert not store.leftovers(store_path)
    assert_same_data(fresh10, store_path)


def test_verify__names_a_missing_variable(root):
    path = write(root, "missing_var")
    store_path = root / "missing_var.zarr"
    store.create(store_path, RunSpace(load_study(path)))
    shutil.rmtree(store_path / "max_pad_force")
    meta = json.loads((store_path / "zarr.json").read_text())
    meta["consolidated_metadata"]["metadata"].pop("max_pad_force")
    (store_path / "zarr.json").write_text(json.dumps(meta))
    problems = store.verify(store_path)
    assert len(problems) == 1 and "max_pad_force missing: a half-made store" in problems[0]


# --- damage -------------------------------------------------------------------------------------

DAMAGE = {
    # batch: variable whose chunk of that batch gets one flipped bit
    0: "dynamic_amplification",
    1: "max_pad_force",
    2: "status",
    3: "min_contact_force_per_wheel",
}


def chunk_bytes(store_path: Path, name: str, block: tuple) -> tuple:
    """(file, offset, length) of the stored bytes of one chunk (a batch's block of the grid
    dims; whole trailing dims): its own file, or its place inside its shard (Zarr v3
    sharding-indexed codec: at the end of the shard, one little-endian (offset, length) uint64
    pair per chunk in C order, then a crc32c)."""
    array = zarr.open_array(store_path / name, mode="r")
    coords = tuple(block) + (0,) * (array.ndim - len(block))
    if array.shards is None:
        file = store_path.joinpath(name, "c", *map(str, coords))
        return file, 0, file.stat().st_size
    per_shard = tuple(s // c for s, c in zip(array.shards, array.chunks))
    shard = tuple(c // n for c, n in zip(coords, per_shard))
    local = tuple(c % n for c, n in zip(coords, per_shard))
    file = store_path.joinpath(name, "c", *map(str, shard))
    data = file.read_bytes()
    count = int(np.prod(per_shard))
    index = np.frombuffer(data[-(16 * count + 4):-4], "<u8").reshape(count, 2)
    offset, length = index[int(np.ravel_multi_index(local, per_shard))]
    return file, int(offset), int(length)


def _flip(store_path: Path, name: str, block: tuple) -> None:
    """One flipped bit in the middle of a chunk's compressed bytes."""
    file, offset, length = chunk_bytes(store_path, name, block)
    data = bytearray(file.read_bytes())
    data[offset + length // 2] ^= 0x10
    file.write_bytes(bytes(data))


@pytest.mark.slow
def test_damaged_batches__verify_status_report_say_so_and_run_repairs_them(root, fresh10,
                                                                          capsys):
    store_path = root / "damaged.zarr"
    shutil.copytree(fresh10, store_path)
    path = write(root, "damaged")
    space = RunSpace(load_study(path))
    for batch, variable in DAMAGE.items():
        _flip(store_path, variable, np.unravel_index(batch, space.batch_grid))

    problems = store.verify(store_path)
    for batch in DAMAGE:
        assert any(p.startswith(f"batch {batch} ") for p in problems), (batch, problems)
    assert main(["status", "--verify", str(store_path)]) == 1
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "verify:" in captured.out
    report_code = main(["report", str(store_path), "-o", str(root / "damaged_report")])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    assert report_code in (0, 2) and captured.err.count("\n") <= 1, captured.err

    summary, out = run(path)
    assert ("repairing: 4 completed batch(es) damaged, rerunning them: 0 (dynamic_amplification "
            "chunk unreadable), 1 (max_pad_force chunk unreadable), 2 (status chunk unreadable), 3 "
            "(min_contact_force_per_wheel chunk unreadable)") in out, out
    assert summary.runs_this_session == 20
    assert_same_data(fresh10, store_path)
    assert store.verify(store_path) == []


@pytest.mark.slow
def test_deleted_shard_file__every_batch_with_data_in_it_is_rerun(root, fresh10):
    """A shard holds the chunks of several batches: losing its file loses all of them, and
    the next run reruns exactly those."""
    store_path = root / "shard_lost.zarr"
    shutil.copytree(fresh10, store_path)
    path = write(root, "shard_lost")
    file, _, _ = chunk_bytes(store_path, "dynamic_amplification", (0, 0))
    file.unlink()
    summary, out = run(path)
    assert ("repairing: 4 completed batch(es) damaged, rerunning them: 0 (dynamic_amplification "
            "chunk missing), 1 (dynamic_amplification chunk missing)") in out, out
    assert summary.runs_this_session == 20
    assert_same_data(fresh10, store_path)


def test_damaged_batch_done_chunk__reads_as_not_done_and_status_does_not_raise(root, fresh10,
                                                                               capsys):
    store_path = root / "done_damaged.zarr"
    shutil.copytree(fresh10, store_path)
    _flip(store_path, store.BATCH_DONE, (2,))
    assert store.read_batch_done(store_path, 4).tolist() == [True, True, False, True]
    assert main(["status", "--verify", str(store_path)]) == 1
    captured = capsys.readouterr()
    assert "batch 2 (speed_kmh 1, realisation 0:5): cannot read batch_done" in captured.out
    assert "damaged: 1 batch(es) with unreadable chunks" in captured.out, captured.out
    assert captured.err == ""


def test_chunk_checksum__flipped_bit_fails_the_decode(root):
    path = write(root, "checksum")
    store_path = root / "checksum.zarr"
    space = RunSpace(load_study(path))
    store.create(store_path, space)
    values = {"dynamic_amplification": np.full((1, 5), 1.25)}
    store.write_batch(store_path, space, 0, values)
    _flip(store_path, "dynamic_amplification", (0, 0))
    with pytest.raises(Exception):
        zarr.open_array(store_path / "dynamic_amplification", mode="r")[0, :]


# --- orphaned batches ---------------------------------------------------------------------------

@pytest.mark.slow
def test_orphaned_batch_of_an_interrupted_run__cannot_write_into_the_next_study(root):
    """Run A on an external cluster is interrupted while its batch still runs; study B then
    starts with --fresh on the same path. A's batch, released after B completed, must not
    write into B's store (before: it wrote its runs and marked them done)."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    hold = root / "hold"
    hold.mkdir()
    env = {**os.environ, **pipeline_run.WORKER_ENV, "RAILSWEEP_TEST_HOLD_DIR": str(hold)}
    store_path = root / "orphan.zarr"
    # A: one batch of all 20 runs; B: another seed, 4 batches of 5
    study_a = write(root, "orphan_a", store_path=store_path, study_name="orphan_a")
    study_a.write_text(study_a.read_text().replace("batch_size = 5", "batch_size = 20"))
    study_b = write(root, "orphan_b", store_path=store_path, study_name="orphan_b")
    study_b.write_text(study_b.read_text().replace("seed = 7", "seed = 8"))
    (hold / "orphan_a").touch()
    procs = [start([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                     "--no-dashboard"], root / "orphan_scheduler.log", env)]
    try:
        procs.append(start([str(DASK), "worker", address, "--nthreads", "2", "--no-dashboard",
                             "--host", "127.0.0.1"], root / "orphan_worker.log", env))
        first = start(RAILSWEEP + ["run", str(study_a), "--no-progress", "--scheduler",
                                    address], root / "orphan_a.log")
        wait_for(lambda: (hold / "orphan_a.0.waiting").exists(), 180, what="A's batch")
        os.killpg(first.pid, signal.SIGINT)
        assert first.wait(timeout=120) == 130, (root / "orphan_a.log").read_text()
        second = subprocess.run(RAILSWEEP + ["run", str(study_b), "--no-progress", "--fresh",
                                             "--scheduler", address],
                                capture_output=True, text=True, timeout=300)
        assert second.returncode == 0, second.stdout + second.stderr
        b_store = data_of(store_path)
        (hold / "orphan_a").unlink()            # A's batch goes on to its write
        wait_for(lambda: (hold / "orphan_a.0.ended").exists(), 60, what="A's batch to end")
    finally:
        for proc in reversed(procs):
            stop(proc, signal.SIGTERM)
    assert store.verify(store_path) == []
    after = data_of(store_path)
    for name in after.variables:
        xr.testing.assert_identical(after[name], b_store[name])
    # B's values are B's: the same runs computed here, batch by batch
    study = load_study(study_b)
    space = RunSpace(study)
    arrays, _ = pipeline_run.compute_batch(study, space, 0)
    np.testing.assert_array_equal(after["dynamic_amplification"].values[0, :5],
                                  arrays["dynamic_amplification"][0])


def test_write_of_a_run_that_no_longer_holds_the_store__discarded(root):
    path = write(root, "token")
    store_path = root / "token.zarr"
    study = load_study(path)
    space = RunSpace(study)
    with store.StoreLock(store_path) as lock:
        store.create(store_path, space)
        values = {"dynamic_amplification": np.full((1, 5), 1.5)}
        store.write_batch(store_path, space, 0, values, study_hash=study.hash, token=lock.token)
        with pytest.raises(store.StaleBatch, match="another study"):
            store.write_batch(store_path, space, 1, values, study_hash="0" * 64,
                              token=lock.token)
        with pytest.raises(store.StaleBatch, match="the run that made it is over"):
            store.write_batch(store_path, space, 1, values, study_hash=study.hash,
                              token="another-invocation")
        old_token = lock.token
    with pytest.raises(store.StaleBatch):
        store.write_batch(store_path, space, 2, values, study_hash=study.hash, token=old_token)
    done = zarr.open_array(store_path / store.BATCH_DONE, mode="r")[:]
    assert done.tolist() == [1, 0, 0, 0]
    assert not store.write_lock_path(store_path).exists()


def test_lock_release__waits_for_a_batch_write_in_flight(root):
    """A batch write in flight holds the write lock; the release waits for it."""
    store_path = root / "drain.zarr"
    lock = store.StoreLock(store_path).acquire()
    import threading
    held, done = threading.Event(), threading.Event()

    def batch_write():
        with store.write_lock(store_path):
            held.set()
            time.sleep(0.5)
        done.set()
    threading.Thread(target=batch_write).start()
    held.wait(5)
    started = time.monotonic()
    lock.release()
    assert time.monotonic() - started >= 0.4 and done.is_set()
    assert not store.lock_path(store_path).exists() and not lock.drain_note
    assert not store.write_lock_path(store_path).exists()


# --- plausibility -------------------------------------------------------------------------------

def test_plausibility__flags_out_of_contact_and_absurd_daf(root):
    study = load_study(write(root, "plausible"))
    space = RunSpace(study)
    window = study.model.geometry.evaluation_length / (160 / 3.6)   # batch 0: 160 km/h
    arrays = {"status": np.zeros((1, 5), "int8"),
              "dynamic_amplification": np.array([[1.2, 0.0, 113.0, 1.5, 2.0]]),
              "contact_loss_time_per_wheel": np.array([[[0.0]], [[window]], [[0.0]],
                                                       [[0.4 * window]], [[0.0]]]).reshape(1, 5, 1)}
    arrays["status"][0, 4] = 3     # a failed run gets no flag
    flags = pipeline_run.plausibility(study, space, 0, arrays)
    assert flags.tolist() == [[0, store.OUT_OF_CONTACT, store.DAF_ABOVE_BOUND, 0, 0]]


@pytest.mark.slow
def test_run_log__one_history_line_and_entry_per_invocation_and_status_counts_warnings(
        root, fresh10, capsys):
    store_path = root / "logged.zarr"
    shutil.copytree(fresh10, store_path)
    path = write(root, "logged")
    run(path)                                  # nothing left to compute: still logged
    attrs = xr.open_zarr(store_path).attrs
    lines = attrs["history"].splitlines()
    assert len(lines) == 2 and lines[1].endswith("0 of 20 runs computed in "
                                                 + lines[1].rsplit(" in ", 1)[1])
    assert " railsweep " in lines[0] and ": 20 of 20 runs computed in " in lines[0]
    log = json.loads(attrs["run_log"])
    assert [e["runs_computed"] for e in log] == [20, 0]
    for entry in log:
        assert set(entry) >= {"started", "finished", "wall_time_s", "runs_computed",
                              "runs_total", "railsweep_version", "workers", "scheduler"}
        assert entry["started"].endswith("Z") and entry["finished"] >= entry["started"]
    assert attrs["Conventions"] == "CF-1.10"
    warnings = zarr.open_array(store_path / "run_warnings", mode="r+")
    warnings[0, 0] = store.DAF_ABOVE_BOUND
    assert main(["status", str(store_path)]) == 0
    out = capsys.readouterr().out
    assert "1  dynamic amplification above the sanity bound" in out, out


def test_run_log__counts_the_study_files_warnings(root, capsys):
    """A legal value outside the model's validated range is warned about once on stderr and
    counted in the store's run log: the history line says how many, the entry lists them."""
    text = STUDY.replace('contact = "hertz"', 'contact = "hertz"\nhertz_constant = 3e12')
    path = write(root, "warned", realisations=1, text=text)
    assert main(["run", str(path), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: model.hertz_constant: 3e+12 N/m^1.5 is outside") == 1, err
    attrs = xr.open_zarr(root / "warned.zarr").attrs
    (entry,) = json.loads(attrs["run_log"])
    assert len(entry["study_warnings"]) == 1
    assert entry["study_warnings"][0].startswith("warning: model.hertz_constant: 3e+12")
    assert attrs["history"].endswith(" (1 study warning)")
    assert main(["run", str(path), "--no-progress"]) == 0   # the resume warns and counts too
    log = json.loads(xr.open_zarr(root / "warned.zarr").attrs["run_log"])
    assert [len(e["study_warnings"]) for e in log] == [1, 1]


ABSURD = STUDY.replace('contact = "hertz"', 'contact = "rigid"\nintegrator = "hht"').replace(
    'psd = "german_low"', 'psd = "german_low"\ntarget_std_mm = 60.0')


def test_rigid_contact_on_a_60_mm_irregularity__absurd_runs_flagged(root):
    """The issue's case: a 60 mm std profile under rigid contact throws the wheel off the rail
    (DAF 0 or ~100 were stored as plain "ok"): such runs carry a warning, each for its reason
    (window duration = evaluation_length / speed)."""
    study = load_study(write(root, "absurd", realisations=2, text=ABSURD))
    space = RunSpace(study)
    flagged = 0
    for batch in range(space.n_batches):
        arrays, _ = pipeline_run.compute_batch(study, space, batch)
        flags = pipeline_run.plausibility(study, space, batch, arrays)
        region = space.batch_region(batch)
        speed = space.dims[0].values[region["speed_kmh"]][:, None] / 3.6   # [m/s] per run
        ok = arrays["status"] == store.OK
        off = arrays["contact_loss_time_per_wheel"].max(axis=-1) > 0.5 * 5.0 / speed
        high = arrays["dynamic_amplification"] > pipeline_run.DAF_SANITY_BOUND
        np.testing.assert_array_equal((flags & store.OUT_OF_CONTACT) != 0, ok & off)
        np.testing.assert_array_equal((flags & store.DAF_ABOVE_BOUND) != 0, ok & high)
        flagged += int((flags != 0).sum())
    assert flagged >= 2


# --- smaller items ------------------------------------------------------------------------------

def test_fresh_on_a_zarr_store_railsweep_did_not_write__refused_unless_forced(root, capsys):
    store_path = root / "foreign.zarr"
    xr.Dataset({"precious": ("x", np.arange(3.0))}).to_zarr(store_path, mode="w")
    path = write(root, "foreign")
    before = sorted(p.name for p in store_path.rglob("*"))
    assert main(["run", str(path), "--no-progress", "--fresh"]) == 2
    err = capsys.readouterr().err.strip()
    assert "a Zarr store that railsweep did not write" in err and "--force" in err, err
    assert main(["run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "railsweep did not write" in err and "use --fresh" not in err, err
    assert sorted(p.name for p in store_path.rglob("*")) == before


def test_local_cluster_dashboard__listens_on_127_0_0_1_only():
    import inspect
    assert inspect.signature(pipeline_run.run_study).parameters[
        "dashboard_address"].default.startswith("127.0.0.1:")
    cluster = pipeline_run.local_cluster(1, "127.0.0.1:0")
    try:
        sockets = cluster.scheduler.http_server._sockets.values()
        hosts = {sock.getsockname()[0] for sock in sockets}
        assert hosts == {"127.0.0.1"}, hosts
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    finally:
        cluster.close()


def test_lock_release__does_not_wait_for_a_dead_writer(root):
    """A writer killed while it held the write lock: the kernel dropped its flock, so the
    release does not wait for it."""
    store_path = root / "dead_writer.zarr"
    lock = store.StoreLock(store_path).acquire()
    code = ("import fcntl, os, time; "
            f"fd = os.open({str(store.write_lock_path(store_path))!r}, os.O_RDWR); "
            "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)")
    writer = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert writer.stdout.readline().strip() == "held"
    writer.kill()
    writer.wait()
    started = time.monotonic()
    lock.release()
    assert time.monotonic() - started < 5.0 and not lock.drain_note
    assert not store.write_lock_path(store_path).exists()
