"""Reliability of the store, round 3: every damage of a finished store is repaired by
`railsweep run` to the undamaged store or refused in one line saying what to do (never a
traceback); lock files follow no symbolic link; a stalled writer cannot write into the next
run's store (each damage made for real on a copy of one finished store)."""

import io
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from railsweep.pipeline.execute import run as pipeline_run
from railsweep.pipeline import store
from railsweep.pipeline.cli import main
from railsweep.pipeline.study import load_study

from test_reliability_store import STUDY, assert_same_data


def write(directory: Path, name: str, store_path=None) -> Path:
    """The 20-run study of test_reliability_store (2 speeds x 10 realisations, batches of 5:
    4 batches, whose chunks of each small variable share one shard file)."""
    path = directory / f"{name}.toml"
    store_path = directory / f"{name}.zarr" if store_path is None else Path(store_path)
    path.write_text(STUDY.format(name="grow", realisations=10, store=store_path.as_posix()))
    return path


def run(path, **kwargs):
    out = io.StringIO()
    summary = pipeline_run.run_study(load_study(path), progress=False, dashboard_address=":0",
                                     out=out, **kwargs)
    return summary, out.getvalue()


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("store_repair")


@pytest.fixture(scope="module")
def finished(root):
    """The study run once, uninterrupted: the undamaged store every damage is compared with."""
    summary, _ = run(write(root, "finished"))
    assert summary.runs_done == 20 and not summary.batches_failed
    return Path(summary.store)


def _truncate(file: Path, size: int | None = None) -> None:
    data = file.read_bytes()
    file.write_bytes(data[:len(data) // 2 if size is None else size])


def _flip_index_byte(file: Path) -> None:
    """One flipped bit inside a shard's chunk index (the last 16 n + 4 bytes of the file)."""
    data = bytearray(file.read_bytes())
    data[-10] ^= 0x10
    file.write_bytes(bytes(data))


def _edit_attrs(store_path: Path, edit) -> None:
    meta = json.loads((store_path / "zarr.json").read_text())
    edit(meta["attributes"])
    (store_path / "zarr.json").write_text(json.dumps(meta))


def _flip_coordinate(store_path: Path) -> None:
    """A changed byte in the first speed (coordinates carry no checksum): 160 -> 13107200."""
    array = zarr.open_array(store_path / "speed_kmh", mode="r+")
    values = array[...]
    values[0] = 13107200.0
    array[...] = values


DAMAGES = {   # how a store is damaged: each on a fresh copy of the finished store
    "data_shard_truncated_to_half": lambda s: _truncate(s / "dynamic_amplification/c/0/0"),
    "flipped_byte_in_a_shard_index": lambda s: _flip_index_byte(
        s / "dynamic_amplification/c/0/0"),
    "status_shard_truncated_to_5_bytes": lambda s: _truncate(s / "status/c/0/0", 5),
    "batch_done_shard_truncated_to_5_bytes": lambda s: _truncate(s / store.BATCH_DONE / "c" / "0", 5),
    "data_shard_truncated_to_5_bytes": lambda s: _truncate(s / "max_pad_force/c/0/0", 5),
    "zero_length_shard": lambda s: _truncate(s / "max_pad_force/c/0/0", 0),
    "per_wheel_shard_truncated_to_5_bytes": lambda s: _truncate(
        s / "min_contact_force_per_wheel/c/0/0/0", 5),
    "deleted_variable_directory": lambda s: shutil.rmtree(s / "dynamic_amplification"),
    "flipped_coordinate_value": _flip_coordinate,
    "deleted_study_attribute": lambda s: _edit_attrs(s, lambda a: a.pop("study")),
    "garbage_failure_reasons": lambda s: _edit_attrs(
        s, lambda a: a.update(failure_reasons="{garbage")),
}


# what a command prints while it works (the report's sections, the kernels' compile notice):
# not part of the one line a damaged store gets
# the report's progress lines: "report: study (1/2) (0.1 s)", "report: page (0.2 s)"
PROGRESS = re.compile(r"^(report: .+ \([\d.]+ s\)$|\s*compiling kernels|kernels compiled)")


def _messages(err: str) -> list:
    return [line for line in err.splitlines() if not PROGRESS.match(line)]


def _one_line_or_nothing(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(_messages(err)) <= 1, err
    return "\n".join(_messages(err)) + ("\n" if _messages(err) else "")


@pytest.mark.parametrize("damage", [   # one kind in the quick tier, every kind in the full one
    pytest.param(name, marks=[] if name == "flipped_coordinate_value" else pytest.mark.slow)
    for name in sorted(DAMAGES)])
def test_damaged_store__verify_finds_it_and_run_repairs_it_to_the_undamaged_store(
        damage, root, finished, capsys):
    store_path = root / f"{damage}.zarr"
    shutil.copytree(finished, store_path)
    DAMAGES[damage](store_path)
    assert store.verify(store_path) != []
    assert main(["status", "--verify", str(store_path)]) == 1
    _one_line_or_nothing(capsys)
    assert main(["report", str(store_path), "-o", str(root / f"{damage}_report")]) in (0, 2)
    _one_line_or_nothing(capsys)

    summary, out = run(write(root, damage))
    assert "repairing:" in out, out
    assert not summary.batches_failed and summary.runs_done == 20, out
    assert store.verify(store_path) == []
    assert_same_data(finished, store_path)


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["missing", "truncated", "garbage"])
def test_damaged_root_metadata__every_command_says_what_is_wrong_and_what_to_do_in_one_line(
        damage, root, finished, capsys):
    store_path = root / f"root_{damage}.zarr"
    shutil.copytree(finished, store_path)
    meta = store_path / "zarr.json"
    if damage == "missing":
        meta.unlink()
    elif damage == "truncated":
        _truncate(meta)
    else:
        meta.write_text("[1, 2, 3]")
    before = sorted((p.name, p.stat().st_size) for p in store_path.rglob("*"))
    path = write(root, f"root_{damage}")
    for argv in (["status", str(store_path)], ["status", "--verify", str(store_path)],
                 ["report", str(store_path), "-o", str(root / f"root_{damage}_report")],
                 ["run", str(path), "--no-progress"]):
        assert main(argv) == 2, argv
        err = _one_line_or_nothing(capsys)
        assert f"the root metadata {meta} is" in err and "--fresh --force" in err, (argv, err)
    assert sorted((p.name, p.stat().st_size) for p in store_path.rglob("*")) == before
    summary, _ = run(path, fresh=True, force=True)    # what the line says to do
    assert summary.runs_done == 20
    assert_same_data(finished, store_path)


@pytest.mark.slow
def test_unrepairable_shard__repeated_runs_do_not_unmark_completed_batches(root, finished):
    """Before: each run on a shard that did not decode unmarked one more completed batch
    (9 runs -> 0 of 24 done). Now the first run rewrites it and the next finds nothing."""
    store_path = root / "repeated.zarr"
    shutil.copytree(finished, store_path)
    _truncate(store_path / store.BATCH_DONE / "c" / "0", 5)
    path = write(root, "repeated")
    run(path)
    for _ in range(2):
        summary, out = run(path)
        assert summary.runs_this_session == 0 and "repairing" not in out, out
    assert store.read_batch_done(store_path, 4).all()
    assert_same_data(finished, store_path)


@pytest.mark.slow
def test_leftover_of_another_store__named_like_a_working_directory_is_not_deleted(root,
                                                                                 finished):
    """A store of its own named ``.x.zarr.partial-abc`` is not a working directory of a run on
    x.zarr (those end in a 12-hex-digit token) and survives it."""
    store_path = root / "x.zarr"
    shutil.copytree(finished, store_path)
    other = root / ".x.zarr.partial-abc"
    shutil.copytree(finished, other)
    leftover = root / ".x.zarr.partial-0123456789ab"
    leftover.mkdir()
    assert store.leftovers(store_path) == [leftover]
    run(write(root, "x"))
    assert other.is_dir() and not leftover.exists()


# --- lock files ---------------------------------------------------------------------------------

@pytest.mark.parametrize("which", ["lock", "write-lock"])
def test_symlinked_lock_file__refused_in_one_line_and_its_target_untouched(which, tmp_path,
                                                                          capsys):
    """Before: with STORE.lock a symbolic link, `run` overwrote the link's target with its
    lock JSON."""
    precious = tmp_path / "precious.txt"
    precious.write_text("not a lock\n")
    path = write(tmp_path, "linked")
    store_path = tmp_path / "linked.zarr"
    link = store.lock_path(store_path) if which == "lock" else store.write_lock_path(store_path)
    link.symlink_to(precious)
    assert main(["run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a symbolic link" in err and str(link) in err, err
    assert precious.read_text() == "not a lock\n"
    assert link.is_symlink() and not store_path.exists()
    assert not store.lock_path(store_path).exists() or which == "lock"


def _not_ours(lock, kind, tmp_path):
    """Put a file that is not a railsweep lock at ``lock``: a hard link to a precious file, a
    FIFO or foreign content; returns the precious file."""
    precious = tmp_path / "precious.txt"
    precious.write_text("not a lock\n")
    if kind == "hard_link":
        os.link(precious, lock)
    elif kind == "fifo":
        os.mkfifo(lock)
    else:
        lock.write_text("not a lock\n")
    return precious


@pytest.mark.parametrize("kind", ["hard_link", "foreign_content"])
def test_lock_file_that_is_not_ours__refused_and_never_truncated(kind, tmp_path):
    store_path = tmp_path / "other.zarr"
    precious = _not_ours(store.lock_path(store_path), kind, tmp_path)
    with pytest.raises(store.StoreError, match="hard links|something other than a railsweep"):
        store.StoreLock(store_path).acquire()
    assert store.lock_path(store_path).read_text() == "not a lock\n"
    assert precious.read_text() == "not a lock\n"


@pytest.mark.parametrize("kind", ["hard_link", "fifo"])
def test_write_lock_file_that_is_not_ours__refused_in_one_line(kind, tmp_path):
    store_path = tmp_path / "other.zarr"
    precious = _not_ours(store.write_lock_path(store_path), kind, tmp_path)
    expected = "hard links" if kind == "hard_link" else "not a regular file"
    with pytest.raises(store.StoreError, match=expected) as refused:
        with store.write_lock(store_path):
            pass
    assert "\n" not in str(refused.value)
    with pytest.raises(store.StoreError, match=expected):
        store.StoreLock(store_path).acquire()
    assert not store.lock_path(store_path).exists()   # the refused run left no lock behind
    assert precious.read_text() == "not a lock\n"


@pytest.mark.parametrize("holder", ["this_process", "an_older_railsweep"])
def test_run_refused_while_the_store_is_locked__the_holder_record_untouched(holder, tmp_path):
    """A run that fails to take the lock opens STORE.lock and must not change it: the holder's
    token is its batches' licence to write (a lock library that truncated the file on open,
    before taking the flock, would erase it). The holder is a StoreLock of this process, or a
    process holding the flock of the same file directly, as railsweep did before filelock."""
    store_path = tmp_path / "held.zarr"
    first = holding = None
    if holder == "this_process":
        first = store.StoreLock(store_path).acquire()
    else:
        code = ("import fcntl, json, os, socket, sys; "
                f"fd = os.open({str(store.lock_path(store_path))!r}, os.O_RDWR | os.O_CREAT); "
                "fcntl.flock(fd, fcntl.LOCK_EX); "
                "record = {'pid': os.getpid(), 'host': socket.gethostname(), 'start': None, "
                "'since': 'then', 'token': 'older'}; "
                "os.pwrite(fd, json.dumps(record).encode(), 0); "
                "print('held', flush=True); sys.stdin.read()")
        holding = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, text=True)
        assert holding.stdout.readline().strip() == "held"
    try:
        before = store.lock_path(store_path).read_bytes()
        with pytest.raises(store.StoreError, match="another `railsweep run` is writing") as error:
            store.StoreLock(store_path).acquire()
        pid = os.getpid() if first else holding.pid
        assert f"pid {pid} on host {socket.gethostname()}" in str(error.value)
        assert store.lock_path(store_path).read_bytes() == before
        token = json.loads(before)["token"]
        assert token == (first.token if first else "older")
    finally:
        if first is not None:
            first.release()
        else:
            holding.communicate("")
    assert not store.lock_path(store_path).exists() or holder == "an_older_railsweep"
    with store.StoreLock(store_path) as lock:   # the holder gone: taken (over)
        assert json.loads(store.lock_path(store_path).read_text())["token"] == lock.token


# --- the fence ----------------------------------------------------------------------------------

def _hold_write_lock(store_path: Path, seconds: float) -> subprocess.Popen:
    """Another process holding the store's write lock for ``seconds`` (a writer stalled in the
    middle of a batch write); it prints "held" once it holds it."""
    code = ("import fcntl, os, sys, time; "
            f"fd = os.open({str(store.write_lock_path(store_path))!r}, os.O_RDWR | os.O_CREAT); "
            "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); "
            f"time.sleep({seconds})")
    process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "held"
    return process


def test_stalled_writer_past_the_drain_bound__next_run_refused_in_one_line_naming_its_pid(
        tmp_path, monkeypatch, capsys):
    """Before: a writer stalled for >= 30 s mid-write lost its marker to the drain, the next
    study ran --fresh, and the writer, resumed, wrote its values into that study's store. Now
    the next run waits for the write lock (WRITE_DRAIN_S) and refuses while it is held."""
    monkeypatch.setattr(store.lock, "WRITE_DRAIN_S", 0.5)
    store_path = tmp_path / "stalled.zarr"
    lock = store.StoreLock(store_path).acquire()
    writer = _hold_write_lock(store_path, 30)
    try:
        started = time.monotonic()
        lock.release()
        assert time.monotonic() - started >= 0.5
        assert f"still holds {store.write_lock_path(store_path)} (pid {writer.pid})" in (
            lock.drain_note)
        assert store.write_lock_path(store_path).exists()   # kept: the next run waits for it
        path = write(tmp_path, "stalled")
        assert main(["run", str(path), "--no-progress", "--fresh"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"(pid {writer.pid})" in err and "end that process" in err
        assert not store_path.exists() and not store.lock_path(store_path).exists()
    finally:
        writer.kill()
        writer.wait()
    with store.StoreLock(store_path):   # the writer gone: the store can be taken again
        pass


def test_batch_write_waiting_for_the_write_lock__discarded_once_its_run_is_over(tmp_path):
    """A batch that announced nothing yet and waits for the write lock while its run ends and
    another run takes the store writes nothing: the owner is checked under the write lock,
    right before the write."""
    path = write(tmp_path, "fence")
    study = load_study(path)
    store_path = tmp_path / "fence.zarr"
    space = pipeline_run.RunSpace(study)
    outcome = {}
    lock = store.StoreLock(store_path).acquire()
    store.create(store_path, space)
    values = {"dynamic_amplification": np.full((1, 5), 1.5)}
    with store.write_lock(store_path):
        def late_batch():
            try:
                store.write_batch(store_path, space, 0, values, study_hash=study.hash,
                                  token=lock.token)
            except store.StaleBatch as error:
                outcome["discarded"] = str(error)
        thread = threading.Thread(target=late_batch)
        thread.start()
        time.sleep(0.3)        # the batch now waits for the write lock
        lock.revoke()
    thread.join(10)
    lock.release()
    assert "the run that made it is over" in outcome.get("discarded", ""), outcome
    assert zarr.open_array(store_path / store.BATCH_DONE, mode="r")[:].tolist() == [0, 0, 0, 0]


# --- a cluster without workers ------------------------------------------------------------------

def test_cluster_that_lost_every_worker__run_ends_with_a_message_instead_of_waiting(
        tmp_path, monkeypatch):
    """Before: a LocalCluster whose workers were all killed (and not restarted) left the run
    waiting for ever. Now the batches left are cancelled after WORKERLESS_TIMEOUT_S and the
    run says why (a cluster of no worker at all stands for it here)."""
    from distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm
    monkeypatch.setattr(pipeline_run, "WORKERLESS_TIMEOUT_S", 1.0)
    monkeypatch.setattr(pipeline_run, "WATCHDOG_POLL_S", 0.1)
    study = load_study(write(tmp_path, "workerless"))
    space = pipeline_run.RunSpace(study)
    out = io.StringIO()
    with LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        started = time.monotonic()
        failed, runs = pipeline_run._run_batches(
            client, study, space, tmp_path / "workerless.zarr", list(range(space.n_batches)),
            0, False, out, as_completed, tqdm)
        assert time.monotonic() - started < 30
    assert runs == 0 and len(failed) == space.n_batches
    assert all("the cluster has had no worker for 1 s" in line for line in failed), failed
    assert "error: the cluster has had no worker for 1 s" in out.getvalue()


# --- readers during a run -----------------------------------------------------------------------

@pytest.mark.slow
def test_status_and_report_while_a_run_writes__no_error_and_no_damage(root, finished, capsys):
    """`status --verify` and `report` while `railsweep run` writes the store: no traceback, at
    most the in-flight batches named, and the finished store equal to one run undisturbed."""
    RAILSWEEP = [str(Path(sys.executable).parent / "railsweep")]
    path = write(root, "read_during")
    store_path = root / "read_during.zarr"
    writer = subprocess.Popen(RAILSWEEP + ["run", str(path), "--no-progress"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    reads = 0
    try:
        while writer.poll() is None:
            if store_path.exists():
                code = main(["status", "--verify", str(store_path)])
                captured = capsys.readouterr()
                assert code in (0, 1) and captured.err == "", captured.err
                code = main(["report", str(store_path), "-o", str(root / "read_during_report")])
                captured = capsys.readouterr()
                assert "Traceback" not in captured.err and len(_messages(captured.err)) <= 1
                reads += 1
            time.sleep(0.2)
    finally:
        out = writer.communicate(timeout=300)[0]
    assert writer.returncode == 0, out
    assert reads >= 1, out
    assert store.verify(store_path) == []
    assert_same_data(finished, store_path)
