"""Running studies on Dask: results independent of workers, batch size, interruption and
cluster; failed runs recorded, not fatal."""

import io
import itertools
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import zarr

from railsweep.kernels import presets
from railsweep.pipeline.execute import run as pipeline_run
from railsweep.pipeline import store
from railsweep.pipeline.cli import main
from railsweep.pipeline.space import RunSpace
from railsweep.pipeline.study import load_study
from conftest import TINY_STUDY

DASK = Path(sys.executable).parent / "dask"


@pytest.fixture(scope="module")
def reference(module_write_study):
    """The tiny study run once, uninterrupted, on the default 2-worker LocalCluster."""
    study = load_study(module_write_study("reference", batch_size=8))
    summary = pipeline_run.run_study(study, progress=False, dashboard_address=":0",
                                     out=io.StringIO())
    assert summary.runs_done == summary.runs_total == 32
    return Path(summary.store)


def results(path) -> xr.Dataset:
    """The store's results (its batch bookkeeping, which depends on the batch size, is in the
    bookkeeping group, which open_zarr does not open)."""
    return xr.open_zarr(path).load()


def assert_same_results(path_a, path_b):
    a, b = results(path_a), results(path_b)
    assert a.attrs["study_hash"] == b.attrs["study_hash"]
    xr.testing.assert_equal(a, b)
    for name in a.data_vars:
        assert a[name].dtype == b[name].dtype, name


def old_layout(path: Path) -> None:
    """Turn a store into the layout written before the bookkeeping group: ``batch_done`` and
    its ``batch`` coordinate in the root group (as xarray wrote them there), no group."""
    import shutil
    done = zarr.open_array(path / store.BATCH_DONE, mode="r")[:]
    attrs = store.root_attrs(path)
    xr.Dataset({"batch_done": (("batch",), done, {"units": "1"})},
               coords={"batch": ("batch", np.arange(done.size), {"units": "1"})}).to_zarr(
        path, mode="a", consolidated=False)
    shutil.rmtree(path / store.BOOKKEEPING)
    store.update_attrs(path, attrs)   # (xarray's append wrote the root's attributes anew)
    zarr.consolidate_metadata(str(path))


def test_store_of_the_old_layout__is_resumed_and_its_bookkeeping_moved_out_of_the_results(
        reference, module_write_study):
    """A store written with batch_done in its root (``batch`` dim on the results) is read as
    it is, and the next run moves its bookkeeping to the group without rerunning anything."""
    import shutil
    study_path = module_write_study("old_layout", batch_size=8)
    path = Path(load_study(study_path).store)
    shutil.copytree(reference, path)
    old_layout(path)
    assert xr.open_zarr(path).sizes["batch"] == 4
    assert store.read_batch_done(path, 4).all() and store.verify(path) == []
    out = io.StringIO()
    summary = pipeline_run.run_study(load_study(study_path), progress=False, out=out)
    assert summary.runs_done == 32 and summary.runs_this_session == 0, out.getvalue()
    assert "batch_done moved to the store's bookkeeping group" in out.getvalue()
    ds = xr.open_zarr(path)
    assert "batch" not in ds.dims and "batch_done" not in ds
    assert store.read_batch_done(path, 4).all() and store.verify(path) == []
    assert_same_results(reference, path)
    assert store.move_bookkeeping(path) == []


def test_small_study_on_local_cluster__store_has_dims_coords_units_and_no_missing_runs(reference):
    ds = xr.open_zarr(reference)
    assert dict(ds["status"].sizes) == {"speed_kmh": 2, "stiffness_ratio": 2, "realisation": 8}
    assert ds["speed_kmh"].values.tolist() == [160.0, 320.0]
    assert ds["stiffness_ratio"].values.tolist() == [0.5, 2.0]
    assert ds["realisation"].values.tolist() == list(range(8))
    for name in list(ds.coords) + list(ds.data_vars):
        assert {"units", "long_name"} <= set(ds[name].attrs), name
    assert (ds["status"].values == 0).all()
    assert store.read_batch_done(reference, 4).all()
    for name in store.SCALAR_SUMMARIES:
        assert np.isfinite(ds[name].values).all(), name
    daf = ds["dynamic_amplification"].values
    assert (daf > 1.0).all() and (daf < 3.0).all()
    np.testing.assert_array_equal(daf, ds["dynamic_amplification_per_wheel"].max("wheel").values)
    unloading = 1 - ds["min_contact_force_per_wheel"] / ds["static_wheel_load"]
    np.testing.assert_allclose(ds["unloading_ratio_per_wheel"].values, unloading.values)
    # different realisations see different profiles; a softer track changes the forces
    assert np.unique(daf[0, 0]).size == 8
    assert not np.allclose(daf[:, 0], daf[:, 1])
    history = ds["contact_force"].isel(speed_kmh=1, stiffness_ratio=0, realisation=0, wheel=0)
    assert np.isfinite(history.values[:10]).all() and np.isnan(history.values[-1])


@pytest.mark.slow
@pytest.mark.own_cluster
def test_one_worker_two_workers_and_other_batch_sizes__give_identical_stores(
        module_write_study, reference):
    one_worker = load_study(module_write_study("one_worker", batch_size=8))
    pipeline_run.run_study(one_worker, workers=1, progress=False, dashboard_address=":0",
                           out=io.StringIO())
    assert_same_results(reference, one_worker.store)
    small_batches = load_study(module_write_study("batch_3", batch_size=3))
    summary = pipeline_run.run_study(small_batches, workers=2, progress=False,
                                     dashboard_address=":0", out=io.StringIO())
    assert xr.open_zarr(summary.store).attrs["batch_chunks"] == [1, 1, 3]
    assert_same_results(reference, small_batches.store)


def test_batch__is_a_pure_function_of_study_and_batch_index(module_write_study):
    study = load_study(module_write_study("pure", batch_size=4))
    space = RunSpace(study)
    first, _ = pipeline_run.compute_batch(study, space, 5)
    again, _ = pipeline_run.compute_batch(study, RunSpace(study), 5)
    single = RunSpace(study, batch_chunks=(1, 1, 1))
    index = space.batch_indices(5)[2]
    alone, _ = pipeline_run.compute_batch(study, single, int(np.ravel_multi_index(
        index, single.batch_grid)))
    for name in first:
        np.testing.assert_array_equal(first[name], again[name])
    assert alone["dynamic_amplification"][0, 0, 0] == first["dynamic_amplification"][0, 0, 2]


def test_failed_runs__are_recorded_with_status_and_nan_and_the_batch_goes_on(
        module_write_study, monkeypatch):
    import railsweep.kernels
    from railsweep.kernels.integrate import DIVERGED

    study = load_study(module_write_study("failing", batch_size=8))
    real_build, real_simulate = pipeline_run.build, railsweep.kernels.simulate
    current = {}

    def build(study_, point, profiles=None):
        current["realisation"] = point["realisation"]
        if point["realisation"] == 2:
            raise RuntimeError("solver exploded")
        track, vehicle, kwargs = real_build(study_, point, profiles)
        if point["realisation"] == 5:
            kwargs["evaluation_length"] = -1.0    # the kernel refuses it (ValueError)
        return track, vehicle, kwargs

    def simulate(track, vehicle, **kwargs):
        result = real_simulate(track, vehicle, **kwargs)
        if current["realisation"] == 6:
            result.status = DIVERGED              # as the kernel reports a diverged run
        return result

    monkeypatch.setattr(pipeline_run, "build", build)
    monkeypatch.setattr(railsweep.kernels, "simulate", simulate)
    arrays, report = pipeline_run.compute_batch(study, RunSpace(study), 0)
    status = arrays["status"][0, 0]
    assert status[2] == store.RUN_EXCEPTION
    assert status[5] == store.INVALID_PARAMETERS
    assert status[6] == DIVERGED
    assert (status[[0, 1, 3, 4, 7]] == store.OK).all()
    assert np.isnan(arrays["dynamic_amplification"][0, 0, [2, 5, 6]]).all()
    assert np.isnan(arrays["dynamic_amplification_per_wheel"][0, 0, [2, 5, 6]]).all()
    assert np.isfinite(arrays["dynamic_amplification"][0, 0, [0, 1, 3, 4, 7]]).all()
    assert report["failures"] == {store.RUN_EXCEPTION: 1, store.INVALID_PARAMETERS: 1,
                                  DIVERGED: 1}
    assert any("solver exploded" in message for _, _, message in report["messages"])


def test_full_car_batch__keeps_one_value_per_wheel(tiny_study_text, module_write_study):
    text = (tiny_study_text.replace('preset = "quarter_bogie"', 'preset = "full_car_hs"')
            .replace("evaluation_length = 5.0", "evaluation_length = 3.0"))
    study = load_study(module_write_study("full_car", batch_size=2, text=text))
    arrays, report = pipeline_run.compute_batch(study, RunSpace(study), 0)
    assert report["failures"] == {}
    assert arrays["dynamic_amplification_per_wheel"].shape == (1, 1, 2, 4)
    assert arrays["contact_force"].shape[-1] == 4
    np.testing.assert_array_equal(arrays["dynamic_amplification"],
                                  arrays["dynamic_amplification_per_wheel"].max(axis=-1))


def test_history__is_the_run_resampled_on_the_common_time_grid(module_write_study):
    from railsweep.kernels import simulate

    study = load_study(module_write_study("history"))
    space = RunSpace(study)
    point = space.point((1, 1, 3))
    grid = store.history_time(study)
    outcome = pipeline_run.run_point(study, point, {}, grid)
    track, vehicle, kwargs = pipeline_run.build(study, point)
    direct = simulate(track, vehicle, **kwargs).to_xarray()
    t = direct["time"].values
    inside = grid <= t[-1]
    expected = np.interp(grid[inside], t, direct["contact_force"].values[:, 0])
    np.testing.assert_array_equal(outcome.values["contact_force"][inside, 0], expected)
    assert np.isnan(outcome.values["contact_force"][~inside]).all()
    assert outcome.values["dynamic_amplification"] == pytest.approx(
        float(direct["dynamic_amplification"].max()), rel=0, abs=0)


def test_stiffness_transition__scales_layers_from_position_m_into_the_window(
        module_write_study, tiny_study_text):
    text = tiny_study_text.replace(
        'layers = ["ballast_stiffness", "subgrade_stiffness"]',
        'layers = ["ballast_stiffness"]\nmode = "transition"\nposition_m = 2.0\n'
        'ramp_length_m = 1.2')
    study = load_study(module_write_study("transition", text=text))
    point = RunSpace(study).point((0, 1, 0))           # ratio 2
    track, vehicle, _ = pipeline_run.build(study, point)
    model = study.model
    change = model.geometry.boundary + vehicle.length + model.geometry.run_in + 2.0
    x = track.support_positions()
    preset = presets.track("ballasted_uic60")
    factor = track.layer("ballast_stiffness") / preset.ballast_stiffness
    np.testing.assert_allclose(factor[x <= change], 1.0)
    np.testing.assert_allclose(factor[x >= change + 1.2], 2.0)
    ramp = (x > change) & (x < change + 1.2)
    np.testing.assert_allclose(factor[ramp], 1.0 + (x[ramp] - change) / 1.2)
    np.testing.assert_allclose(track.layer("subgrade_stiffness"), preset.subgrade_stiffness)


SPRING_STUDY = """\
[study]
name = "spring"
[model]
contact = "spring"
evaluation_length = 2.0
run_in = 1.0
boundary = 3.0
[model.track]
preset = "ballasted_uic60"
[model.vehicle]
preset = "quarter_bogie"
[axes]
speed_kmh = [160]
"model.contact_stiffness" = [5e8, 2e9]
[monte_carlo]
realisations = 2
seed = 3
psd = "german_low"
[outputs]
store = "{store}"
[execution]
batch_size = {batch_size}
"""


def test_contact_spring_study__sweeps_its_stiffness_into_the_store_as_the_kernel_runs_it(
        write_study):
    """The law table's parameter is a study axis: stored with its unit, and each run is the
    kernel's run of the point's inputs (its stiffness reaches ``simulate``)."""
    from railsweep.kernels import simulate
    study = load_study(write_study("spring", text=SPRING_STUDY, batch_size=4))
    summary = pipeline_run.run_study(study, progress=False, dashboard_address=":0",
                                     out=io.StringIO())     # one batch: in the command
    assert summary.runs_done == summary.runs_total == 4
    ds = xr.open_zarr(summary.store)
    axis = ds["contact_stiffness"]
    assert axis.attrs["units"] == "N/m" and axis.attrs["long_name"]
    np.testing.assert_array_equal(axis.values, [5e8, 2e9])
    space = RunSpace(study)
    for index in itertools.product(*(range(n) for n in space.shape)):
        point = space.point(index)
        track, vehicle, kwargs = pipeline_run.build(study, point)
        stiffness = point["fields"]["model.contact_stiffness"]
        assert kwargs["law_parameters"] == {"contact_stiffness": stiffness}
        expected = simulate(track, vehicle, **kwargs).summaries()["dynamic_amplification"]
        stored = ds["dynamic_amplification"].sel(contact_stiffness=stiffness, speed_kmh=160,
                                                 realisation=point["realisation"]).values
        np.testing.assert_array_equal(stored, expected)


def test_sobol_point__sets_track_vehicle_and_contact_fields():
    study = load_study(Path(__file__).parent.parent / "studies" / "sobol_track.toml")
    point = RunSpace(study).point((1, 7, 0))
    track, vehicle, kwargs = pipeline_run.build(study, point)
    fields = point["fields"]
    assert track.pad_stiffness == fields["track.pad_stiffness"]
    assert track.sleeper_mass == fields["track.sleeper_mass"]
    np.testing.assert_allclose(vehicle.unsprung_mass, fields["vehicle.wheelset_mass"])
    assert kwargs["hertz_constant"] == fields["model.hertz_constant"]
    assert kwargs["speed"] == pytest.approx(280 / 3.6)


@pytest.mark.slow
@pytest.mark.own_cluster
def test_interrupted_study__resumes_to_the_same_store_as_an_uninterrupted_run(
        module_write_study, reference):
    path = module_write_study("interrupted", batch_size=1)
    study = load_study(path)
    store_path = Path(study.store)
    log = open(path.with_suffix(".log"), "w")
    railsweep = Path(sys.executable).parent / "railsweep"
    command = [str(railsweep)] if railsweep.exists() else [sys.executable, "-m",
                                                          "railsweep.pipeline.cli"]
    proc = subprocess.Popen(
        command + ["run", str(path), "--no-progress"],
        stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        done = None
        while time.monotonic() < deadline:
            assert proc.poll() is None, "the study ended before it could be interrupted"
            if (store_path / store.BATCH_DONE / "zarr.json").exists():
                done = zarr.open_array(store_path / store.BATCH_DONE, mode="r")[:]
                if done.sum() >= 1:
                    break
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        log.close()
    done = zarr.open_array(store_path / store.BATCH_DONE, mode="r")[:]
    assert 1 <= done.sum() < done.size, "kill should leave the study part done"
    out = io.StringIO()
    summary = pipeline_run.run_study(study, progress=False, dashboard_address=":0", out=out)
    assert "resuming" in out.getvalue()
    assert summary.runs_this_session == 32 - int(done.sum())
    assert_same_results(reference, store_path)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.slow
def test_existing_dask_scheduler_and_workers__give_identical_results(module_write_study, reference,
                                                                    tmp_path):
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, **pipeline_run.WORKER_ENV}
    log = open(tmp_path / "cluster.log", "w")
    processes = [subprocess.Popen(
        [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)]
    try:
        for _ in range(2):
            processes.append(subprocess.Popen(
                [str(DASK), "worker", address, "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--host", "127.0.0.1"],
                stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True))
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=90)
            assert len(client.scheduler_info()["workers"]) == 2
        study = load_study(module_write_study("external", batch_size=5))
        out = io.StringIO()
        summary = pipeline_run.run_study(study, scheduler=address, progress=False, out=out)
        assert summary.runs_done == 32 and not summary.batches_failed
        assert_same_results(reference, study.store)
    finally:
        for proc in reversed(processes):
            if proc.poll() is None:
                proc.terminate()
        for proc in processes:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=20)
        log.close()


def test_run_fresh__replaces_the_store_of_another_study(module_write_study, tiny_study_text,
                                                        capsys):
    other_text = tiny_study_text.replace("seed = 11", "seed = 5")
    other = load_study(module_write_study("fresh", text=other_text))
    store.create(other.store, RunSpace(other))
    one_run = (tiny_study_text.replace("speed_kmh = [160, 320]", "speed_kmh = [200]")
               .replace("values = [0.5, 2.0]", "values = [1.0]")
               .replace("realisations = 8", "realisations = 1"))
    path = module_write_study("fresh", text=one_run)
    assert main(["run", str(path), "--no-progress"]) == 2
    assert "different study definition" in capsys.readouterr().err
    assert xr.open_zarr(other.store).attrs["study_hash"] == other.hash
    assert main(["run", str(path), "--no-progress", "--fresh", "--workers", "1"]) == 0
    ds = xr.open_zarr(other.store)
    assert ds.attrs["study_hash"] == load_study(path).hash
    assert ds["status"].values.tolist() == [[[0]]]


def test_realisations_of_a_cell__run_batched_and_equal_the_single_run_path(module_write_study,
                                                                            monkeypatch):
    from railsweep.kernels import batched
    study = load_study(module_write_study("batched_cells", batch_size=8))
    space = RunSpace(study)
    points = [space.point(index) for index in space.batch_indices(0)]
    cells = {pipeline_run._cell_key(p) for p in points}
    assert len(cells) < len(points)              # the batch holds several realisations a cell
    calls = []
    original = batched.run_smw_batch

    def counting(*args):
        calls.append(args[10].shape[1])          # u_t (n_dofs, R)
        return original(*args)

    monkeypatch.setattr(batched, "run_smw_batch", counting)
    grouped = pipeline_run.run_points(study, points, {}, store.history_time(study))
    assert calls and max(calls) > 1
    for point, outcome in zip(points, grouped):
        single = pipeline_run.run_point(study, point, {}, store.history_time(study))
        assert outcome.status == single.status and outcome.message == single.message
        assert outcome.values.keys() == single.values.keys()
        for name, value in single.values.items():
            np.testing.assert_array_equal(outcome.values[name], value, err_msg=name)


# --- start-up ---------------------------------------------------------------------------------

def _no_cluster(*args, **kwargs):
    raise AssertionError("a study with one batch to compute must not start a cluster")


def test_one_batch_local_study__runs_in_the_command_and_equals_the_cluster_run(
        module_write_study, reference, monkeypatch):
    """32 runs in one batch of 32: nothing to share out, so no cluster is started (connect
    fails the test if called), and the store equals the 4-batch study run on the cluster."""
    study = load_study(module_write_study("one_batch", batch_size=32))
    monkeypatch.setattr(pipeline_run, "connect", _no_cluster)
    out = io.StringIO()
    summary = pipeline_run.run_study(study, progress=False, out=out)
    assert "running 1 batch(es) in this process" in out.getvalue()
    assert "dashboard:" not in out.getvalue()
    assert summary.runs_this_session == summary.runs_done == 32 and not summary.batches_failed
    assert_same_results(reference, summary.store)
    assert store.verify(summary.store) == []
    assert not store.lock_path(summary.store).exists()
    assert not store.write_lock_path(summary.store).exists()


def test_resume_with_one_batch_left__runs_it_in_the_command(module_write_study, reference,
                                                            monkeypatch):
    study = load_study(module_write_study("last_batch", batch_size=8))
    space = RunSpace(study)
    summary = pipeline_run.run_study(study, progress=False, dashboard_address=":0",
                                     out=io.StringIO())
    store.mark_not_done(summary.store, space, [2])
    monkeypatch.setattr(pipeline_run, "connect", _no_cluster)
    summary = pipeline_run.run_study(study, progress=False, out=io.StringIO())
    assert summary.runs_this_session == 8 and summary.runs_done == 32
    assert_same_results(reference, summary.store)


@pytest.mark.slow
def test_sigint_while_a_batch_runs_in_the_command__exits_130_and_the_batch_writes_nothing(
        module_write_study, tmp_path):
    """Ctrl-C while the one batch of a study runs in the command (held before its write):
    exit 130 at once, the lock released, nothing written, and the held batch, let go, writes
    nothing either (its token is revoked)."""
    path = module_write_study("inline_sigint", batch_size=32)
    store_path = Path(load_study(path).store)
    hold = tmp_path / "hold"
    hold.mkdir()
    (hold / "tiny").touch()   # the study's name: its batches wait while this file exists
    railsweep = Path(sys.executable).parent / "railsweep"
    command = [str(railsweep)] if railsweep.exists() else [sys.executable, "-m",
                                                          "railsweep.pipeline.cli"]
    log = path.with_suffix(".log")
    with open(log, "w") as out:
        proc = subprocess.Popen(command + ["run", str(path), "--no-progress"], stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, "RAILSWEEP_TEST_HOLD_DIR": str(hold)})
    try:
        deadline = time.monotonic() + 300
        while not (hold / "tiny.0.waiting").exists():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGINT)
        start = time.monotonic()
        assert proc.wait(timeout=60) == 130, log.read_text()
        assert time.monotonic() - start < 10.0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    assert "interrupted: 0 of 32 runs kept" in log.read_text()
    assert not store.lock_path(store_path).exists()
    assert not zarr.open_array(store_path / store.BATCH_DONE, mode="r")[:].any()
    assert (zarr.open_array(store_path / "status", mode="r")[...] == store.NOT_RUN).all()


@pytest.mark.slow
@pytest.mark.own_cluster
@pytest.mark.parametrize("batch_size", [32, 8])   # one batch (run inline), 4 (on a cluster)
def test_ctrl_c_lost_in_a_gc_callback__still_ends_the_run(module_write_study, tmp_path,
                                                          monkeypatch, capsys, batch_size):
    """The interpreter drops a KeyboardInterrupt raised inside a gc callback (Dask runs gc
    callbacks in the main thread): the handler's flag, which it sets before raising, is what
    the run's waits look at. Here the flag is set and no exception raised (the raise lost):
    the run still ends with exit 130 within seconds, its lock released, nothing written."""
    import threading

    from railsweep.pipeline.execute import interrupt
    path = module_write_study(f"lost_sigint_{batch_size}", batch_size=batch_size)
    store_path = Path(load_study(path).store)
    hold = tmp_path / "hold"
    hold.mkdir()
    (hold / "tiny").touch()   # the study's name: its batches wait while this file exists
    monkeypatch.setenv("RAILSWEEP_TEST_HOLD_DIR", str(hold))

    def lose_an_interrupt():
        deadline = time.monotonic() + 300
        while not list(hold.glob("tiny.*.waiting")) and time.monotonic() < deadline:
            time.sleep(0.02)
        timer["at"] = time.monotonic()
        interrupt.INTERRUPTED.set()

    timer = {}
    thread = threading.Thread(target=lose_an_interrupt, daemon=True)
    thread.start()
    try:
        assert main(["run", str(path), "--no-progress"]) == 130
        assert time.monotonic() - timer["at"] < 10.0
    finally:
        (hold / "tiny").unlink()
        interrupt.INTERRUPTED.clear()
        thread.join(5)
    assert "interrupted: 0 of 32 runs kept" in capsys.readouterr().err
    assert not store.lock_path(store_path).exists()
    assert not zarr.open_array(store_path / store.BATCH_DONE, mode="r")[:].any()


def test_batched_kernel_raising__runs_one_by_one_counted_and_reported(module_write_study,
                                                                      monkeypatch, capsys):
    """A cell whose batched kernel raises runs one run at a time (the same values), and the
    batch's report counts it with the error's line, which the run prints as a note."""
    from railsweep.kernels import batched
    study = load_study(module_write_study("fallback", batch_size=8))
    space = RunSpace(study)
    expected, _ = pipeline_run.compute_batch(study, space, 0)

    def broken(*args, **kwargs):
        raise RuntimeError("a kernel\nfault")

    monkeypatch.setattr(batched, "run_smw_batch", broken)
    arrays, report = pipeline_run.compute_batch(study, space, 0)
    assert report["fallbacks"] == ["RuntimeError: a kernel fault"]
    for name, values in expected.items():
        np.testing.assert_array_equal(arrays[name], values, err_msg=name)

    class Bar:
        def write(self, text, file=None):
            print(text, file=file)

        def update(self, n):
            pass

    bar = pipeline_run.RunsBar(Bar(), space)
    assert pipeline_run._take_report(report, space, bar, [], {}, [0]) == report["runs"]
    assert capsys.readouterr().err == (
        "note: batch 0: the batched kernel raised (RuntimeError: a kernel fault); 1 cell(s) "
        "of it ran one run at a time\n")


def test_warm_up__loads_the_batched_kernel_the_batches_use(module_write_study):
    """After warm_numba_cache, a batch of realisations runs no kernel specialisation the
    warm-up did not compile or load (so workers never compile at once)."""
    from railsweep.kernels import batched, integrate
    study = load_study(module_write_study("warm", batch_size=8))
    space = RunSpace(study)
    pipeline_run.warm_numba_cache(study)
    compiled = (set(batched.run_smw_batch.signatures), set(integrate.run_smw.signatures))
    assert compiled[0] and compiled[1]
    pipeline_run.compute_batch(study, space, 0)
    assert (set(batched.run_smw_batch.signatures), set(integrate.run_smw.signatures)) == compiled


def _full_car_cell(tiny_study_text, histories: bool) -> str:
    """The tiny study as one cell of two realisations of a full car at 280 km/h, with or
    without stored histories (without: the runs record their histories every 1000 steps)."""
    text = (tiny_study_text.replace('preset = "quarter_bogie"', 'preset = "full_car_hs"')
            .replace("evaluation_length = 5.0", "evaluation_length = 4.0")
            .replace("speed_kmh = [160, 320]", "speed_kmh = [280]")
            .replace("values = [0.5, 2.0]", "values = [1.0]")
            .replace("realisations = 8", "realisations = 2"))
    if not histories:
        text = text.replace('histories = ["contact_force"]\n', "").replace(
            "history_dt = 0.002\n", "")
    return text


def test_study_summaries__are_the_same_with_and_without_histories_and_those_of_every_step(
        tiny_study_text, module_write_study):
    """A study stores the same summaries whether it keeps histories or not (1e-12), and they
    are the summaries of the run simulated with every step recorded (the issue's body
    acceleration moved 39 % between the two, taken from the rows recorded every 1000 steps)."""
    from railsweep.kernels import simulate
    kept = load_study(module_write_study("with_histories", batch_size=2,
                                         text=_full_car_cell(tiny_study_text, True)))
    none = load_study(module_write_study("without_histories", batch_size=2,
                                         text=_full_car_cell(tiny_study_text, False)))
    assert kept.outputs.histories and not none.outputs.histories
    with_histories, _ = pipeline_run.compute_batch(kept, RunSpace(kept), 0)
    without, _ = pipeline_run.compute_batch(none, RunSpace(none), 0)
    names = list(store.SCALAR_SUMMARIES) + list(store.WHEEL_SUMMARIES)
    for name in names:
        assert np.isfinite(without[name]).all(), name
        np.testing.assert_allclose(without[name], with_histories[name], rtol=1e-12, atol=0,
                                   err_msg=name)
    space = RunSpace(none)
    for index in space.batch_indices(0):
        track, vehicle, kwargs = pipeline_run.build(none, space.point(index))
        kwargs["record_every"] = 1
        direct = pipeline_run.summarise(simulate(track, vehicle, **kwargs), vehicle)
        for name in names:
            np.testing.assert_allclose(without[name][index], direct[name], rtol=1e-12, atol=0,
                                       err_msg=name)


# --- batches sized from a run's cost ------------------------------------------------------------

# the tiny study without batch_size, 2 speeds x 1 stiffness ratio x 3 realisations: 6 runs
SIX_RUNS_GIVEN_BATCHES = TINY_STUDY.replace("values = [0.5, 2.0]", "values = [1.0]").replace(
    "realisations = 8", "realisations = 3")
SIX_RUNS = SIX_RUNS_GIVEN_BATCHES.replace("batch_size = {batch_size}\n", "")
REPORTED_SECONDS_PER_RUN = 19.0   # the 6-run study: 19 s a run on its machine


def test_six_expensive_runs__are_shared_over_both_workers_one_cell_a_batch(
        module_write_study, monkeypatch):
    """The reported study (6 runs of 19 s, no batch_size) ran as one batch of 6 in the command
    with the second core idle: sized from the measured cost it is a batch per grid cell on the
    cluster, two batches of the cell's 3 realisations (they run together in the batched
    kernels), one per worker."""
    measured = []

    def measure(study, space=None):
        measured.append(study.name)
        return [REPORTED_SECONDS_PER_RUN] * 3

    monkeypatch.setattr(pipeline_run, "measure_run_seconds", measure)
    monkeypatch.setattr(pipeline_run, "_run_inline", _no_inline)
    study = load_study(module_write_study("six_runs", SIX_RUNS))
    assert study.execution.batch_size is None
    out = io.StringIO()
    summary = pipeline_run.run_study(study, progress=False, dashboard_address=":0", out=out)
    assert measured == ["tiny"]
    assert "dashboard:" in out.getvalue()
    assert "in 2 batches of up to 3" in out.getvalue()
    assert f"batch size 3 from {REPORTED_SECONDS_PER_RUN:.3g} s per run" in out.getvalue()
    ds = xr.open_zarr(summary.store)
    assert ds.attrs["batch_chunks"] == [1, 1, 3]
    assert store.read_batch_done(study.store, 2).all()
    assert summary.runs_this_session == summary.runs_done == 6 and not summary.batches_failed


def _no_inline(*args, **kwargs):
    raise AssertionError("a study of >= 2 runs on 2 workers must not run in the command")


def test_given_batch_size__is_kept_and_no_cost_is_measured(module_write_study, monkeypatch):
    def measure(study, space=None):
        raise AssertionError("a study that gives batch_size needs no measured cost")

    monkeypatch.setattr(pipeline_run, "measure_run_seconds", measure)
    monkeypatch.setattr(pipeline_run, "connect", _no_cluster)
    study = load_study(module_write_study("six_runs_given", SIX_RUNS.replace(
        "workers = 2", "batch_size = 6\nworkers = 2")))
    summary = pipeline_run.run_study(study, progress=False, out=io.StringIO())
    assert xr.open_zarr(summary.store).attrs["batch_chunks"] == [2, 1, 3]
    assert summary.runs_done == 6


def test_measure_run_seconds__one_cost_per_probe_point_with_a_part_of_each_run(
        module_write_study, monkeypatch):
    """Each probe point's run is prepared as a batch prepares it, then runs one step untimed,
    one timed and COST_PROBE_STEPS timed (never the whole run); a point that fails is left
    out."""
    from railsweep.kernels import solve

    from railsweep.pipeline.space import probe_indices
    study = load_study(module_write_study("measured", SIX_RUNS))
    space = RunSpace(study)
    pipeline_run.warm_numba_cache(study)
    steps, run_prepared = [], solve.run_prepared

    def counting(setup, *args):
        steps.append(setup.n_steps)
        return run_prepared(setup, *args)

    monkeypatch.setattr(solve, "run_prepared", counting)
    seconds = pipeline_run.measure_run_seconds(study, space)
    assert len(seconds) == len(probe_indices(space)) == 3
    assert all(math.isfinite(s) and s > 0 for s in seconds)
    assert steps[0::3] == steps[1::3] == [1] * 3
    assert all(1 < s <= pipeline_run.COST_PROBE_STEPS for s in steps[2::3])
    build_inputs = pipeline_run.build
    monkeypatch.setattr(pipeline_run, "build", lambda study, point, profiles=None: (
        build_inputs(study, point) if point["speed_kmh"] != 320.0 else 1 / 0))
    assert len(pipeline_run.measure_run_seconds(study, space)) == 1   # 160 km/h only


def test_ctrl_c_after_two_batches__keeps_every_batch_written(module_write_study, monkeypatch):
    """Ctrl-C (its flag, as the SIGINT handler sets it) once two one-run batches reported:
    every batch already written stays done, the rest write nothing, and a rerun computes only
    what is missing (the issue: Ctrl-C at 50 s kept 0 of 60 runs). The six runs in batches of
    one (batch_size 1: a measured cost would keep each cell's 3 realisations together)."""
    take_report, reported = pipeline_run._take_report, []

    def interrupt_after_two(report, *args):
        reported.append(report["batch"])
        if len(reported) == 2:
            pipeline_run.INTERRUPTED.set()
        return take_report(report, *args)

    monkeypatch.setattr(pipeline_run, "_take_report", interrupt_after_two)
    study = load_study(module_write_study("six_runs_interrupted", SIX_RUNS_GIVEN_BATCHES, batch_size=1))
    try:
        with pytest.raises(KeyboardInterrupt):
            pipeline_run.run_study(study, progress=False, dashboard_address=":0",
                                   out=io.StringIO())
    finally:
        pipeline_run.INTERRUPTED.clear()
    done = zarr.open_array(Path(study.store) / store.BATCH_DONE, mode="r")[:]
    assert done.size == 6 and done[reported].all() and done.sum() < 6
    monkeypatch.setattr(pipeline_run, "_take_report", take_report)
    summary = pipeline_run.run_study(study, progress=False, dashboard_address=":0",
                                     out=io.StringIO())
    assert summary.runs_this_session == 6 - int(done.sum()) and summary.runs_done == 6


# --- the progress bar, per run -------------------------------------------------------------------

class _Bar:
    """A tqdm stand-in that records its updates (and the store's done batches at each)."""

    made = []

    def __init__(self, *args, total=None, initial=0, **kwargs):
        self.total, self.n, self.updates = total, initial, []
        _Bar.made.append(self)

    def update(self, n):
        self.n += n
        self.updates.append(n)

    def write(self, text, file=None):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.fixture
def recorded_bar(monkeypatch):
    import tqdm
    _Bar.made = []
    monkeypatch.setattr(tqdm, "tqdm", _Bar)
    return _Bar.made


def test_bar_in_the_command__moves_per_cell_of_a_batch_not_per_batch(module_write_study,
                                                                     monkeypatch, recorded_bar):
    """#27 item 2: one batch of 32 runs (4 grid cells of 8 realisations, each cell one call of
    the batched kernel) moves the bar 4 times by 8 as the cells finish, not once by 32 when the
    batch is written."""
    monkeypatch.setattr(pipeline_run, "connect", _no_cluster)
    study = load_study(module_write_study("bar_inline", batch_size=32))
    summary = pipeline_run.run_study(study, progress=False, out=io.StringIO())
    assert summary.runs_done == 32
    (bar,) = recorded_bar
    assert bar.updates == [8, 8, 8, 8] and bar.n == bar.total == 32


def test_single_run_path__moves_the_bar_per_run(module_write_study, monkeypatch, recorded_bar):
    monkeypatch.setattr(pipeline_run, "connect", _no_cluster)
    monkeypatch.setenv(pipeline_run.SINGLE_RUNS_ENV, "1")
    study = load_study(module_write_study("bar_single", batch_size=32))
    pipeline_run.run_study(study, progress=False, out=io.StringIO())
    (bar,) = recorded_bar
    assert bar.updates == [1] * 32


@pytest.mark.own_cluster
def test_bar_on_a_cluster__counts_a_batchs_runs_before_the_batch_is_written(
        module_write_study, monkeypatch, tmp_path, recorded_bar):
    """Two batches of 16 runs (2 cells each) held by the fault hook after their runs, before
    their write: the bar already shows their 32 runs, in steps of one cell (the workers tell
    each finished cell through a Dask topic), while no batch is in the store yet."""
    import threading

    from railsweep.pipeline import faults
    hold = tmp_path / "hold"
    hold.mkdir()
    monkeypatch.setenv(faults.HOLD_ENV, str(hold))   # the cluster's workers inherit it
    study = load_study(module_write_study("bar_cluster", batch_size=16))
    (hold / study.name).touch()
    outcome = {}
    runner = threading.Thread(target=lambda: outcome.update(summary=pipeline_run.run_study(
        study, progress=False, dashboard_address=":0", out=io.StringIO())))
    runner.start()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (
                recorded_bar and recorded_bar[0].n == 32
                and len(list(hold.glob("*.waiting"))) == 2):
            time.sleep(0.1)
        (bar,) = recorded_bar
        assert bar.n == 32 and sorted(bar.updates) == [8, 8, 8, 8]
        assert not store.read_batch_done(study.store, 2).any()
    finally:
        (hold / study.name).unlink()
        runner.join(120)
    assert outcome["summary"].runs_done == 32 and bar.n == 32


# --- closing the cluster --------------------------------------------------------------------

class _Recorder:
    def __init__(self, name, calls, fail=False):
        self.name, self.calls, self.fail = name, calls, fail

    def run(self, function, on_error="raise"):
        self.calls.append((self.name, "run", function.__name__, on_error))

    def close(self):
        self.calls.append((self.name, "close", logging.getLogger("distributed").level))
        if self.fail:
            raise OSError("stream closed")


def test_close_cluster__silences_the_workers_then_closes_client_before_cluster():
    """The shutdown traceback (``CommClosedError ... ConnectionPool.heartbeat_worker ...
    Stream is closed``, a worker's heartbeat cut by the close): the LocalCluster's workers are
    silenced (Client.run) and this process's distributed loggers are quiet during the close,
    the client closes before the cluster, errors of the close are not raised, and the loggers
    get their level back."""
    calls = []
    before = logging.getLogger("distributed").level
    pipeline_run.close_cluster(_Recorder("client", calls, fail=True),
                               _Recorder("cluster", calls, fail=True))
    assert [c[:2] for c in calls] == [("client", "run"), ("client", "close"),
                                      ("cluster", "close")]
    assert calls[0][2:] == ("silence", "ignore")
    assert calls[1][2] == calls[2][2] == logging.CRITICAL + 1
    assert logging.getLogger("distributed").level == before


def test_close_cluster__leaves_the_workers_of_an_existing_scheduler_alone():
    calls = []
    pipeline_run.close_cluster(_Recorder("client", calls), None)
    assert [c[:2] for c in calls] == [("client", "close")]


def test_worker_silence__turns_off_the_heartbeat_error_log_of_a_worker():
    from railsweep.pipeline.execute import workerinit
    heartbeat = logging.getLogger("distributed.worker")
    levels = {name: logging.getLogger(name).level for name in workerinit.QUIET_LOGGERS}
    try:
        assert heartbeat.isEnabledFor(logging.ERROR)
        workerinit.silence()
        assert not heartbeat.isEnabledFor(logging.CRITICAL)
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)


def _heap_reuse() -> dict:
    """In this process: the environment it started with (/proc/self/environ: what glibc read),
    its environment now, and the page faults of six rounds of allocating, writing and freeing
    two 19 MB arrays (a run's recorder histories)."""
    import resource
    started = dict(item.split("=", 1) for item in
                   Path("/proc/self/environ").read_bytes().decode().split("\0") if "=" in item)
    faults = []
    for _ in range(6):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        first, second = np.ones(19 << 17), np.ones(19 << 17)
        del first, second
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    return {"started": started, "now": dict(os.environ), "faults": faults}


HEAP_REUSE_CODE = f"""
import json, os, resource, numpy as np
from pathlib import Path
{__import__("inspect").getsource(_heap_reuse)}
print(json.dumps(_heap_reuse()["faults"]))
"""


def test_local_cluster_workers__start_with_worker_env_and_reuse_freed_memory(session_cluster):
    """Dask's nanny sets MALLOC_TRIM_THRESHOLD_ = 64 kB in a worker's starting environment;
    WORKER_ENV must win there, where glibc reads it (``env=`` alone sets os.environ only once
    the worker runs). The reference: the same allocations in a process started with Dask's
    setting fault in every round."""
    import json

    from distributed import Client

    if session_cluster is None:
        cluster = pipeline_run.local_cluster(1, ":0")
        client = Client(cluster)
    else:
        (client, _), cluster = session_cluster(None, 2, ":0"), None
    try:
        workers = client.run(_heap_reuse)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    env = {name: value for name, value in os.environ.items() if not name.startswith("MALLOC_")}
    dask_default = subprocess.run([sys.executable, "-c", HEAP_REUSE_CODE], check=True,
                                  capture_output=True, text=True,
                                  env={**env, "MALLOC_TRIM_THRESHOLD_": "65536"})
    reference = json.loads(dask_default.stdout)
    assert min(reference[1:]) > 100, reference      # fresh pages in every round
    for worker in workers.values():
        for name, value in pipeline_run.WORKER_ENV.items():
            assert worker["started"].get(name) == value, (name, worker["started"].get(name))
            assert worker["now"].get(name) == value, name
        assert max(worker["faults"][1:]) * 20 < min(reference[1:]), (worker["faults"], reference)
