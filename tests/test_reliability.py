"""Reliability: bad input is refused in one line without touching any store; numerical, process
and storage faults lose no data and leave consistent stores (each fault provoked for real)."""

import hashlib
import io
import json
import os
import shutil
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

from railsweep.kernels.integrate import NEWTON_FAILED, STATIC_FAILED
from railsweep.pipeline.execute import run as pipeline_run
from railsweep.pipeline import store
from railsweep.pipeline.cli import main
from railsweep.pipeline.space import RunSpace
from railsweep.pipeline.study import load_study

from processes import free_port, start, stop, wait_for

BIN = Path(sys.executable).parent
RAILSWEEP = [str(BIN / "railsweep")] if (BIN / "railsweep").exists() else [
    sys.executable, "-m", "railsweep.pipeline.cli"]
DASK = BIN / "dask"

# 2 speeds x 8 realisations of a quarter bogie over a 5 m window: 16 runs in 8 batches of 2.
STUDY = """\
[study]
name = "reliability"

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
realisations = 8
seed = 7
psd = "german_low"
band_m = [3.0, 25.0]
dx_m = 0.05

[outputs]
store = "{store}"
histories = ["contact_force"]
history_dt = 0.002

[execution]
batch_size = 2
workers = 2
"""
N_RUNS, N_BATCHES = 16, 8


def write(directory: Path, name: str, text: str = STUDY, store_path=None) -> Path:
    path = directory / f"{name}.toml"
    store_path = directory / f"{name}.zarr" if store_path is None else Path(store_path)
    path.write_text(text.replace("{store}", store_path.as_posix()))
    return path


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("reliability")


@pytest.fixture(scope="module")
def reference(root):
    """The study run once, uninterrupted, on the default LocalCluster."""
    study = load_study(write(root, "reference"))
    summary = pipeline_run.run_study(study, progress=False, dashboard_address=":0",
                                     out=io.StringIO())
    assert summary.runs_done == N_RUNS and not summary.batches_failed
    return Path(summary.store)


def tree_digest(path: Path) -> str:
    """sha256 over the names and bytes of every file under ``path``."""
    digest = hashlib.sha256()
    for file in sorted(p for p in path.rglob("*") if p.is_file()):
        digest.update(str(file.relative_to(path)).encode() + b"\0" + file.read_bytes())
    return digest.hexdigest()


def assert_identical_stores(path_a, path_b):
    """Every variable, coordinate and attribute equal, and batch_done; the stored study
    JSON may differ only by its store path; the run log (``store.LOG_ATTRS``) is not data."""
    a, b = xr.open_zarr(path_a).load(), xr.open_zarr(path_b).load()
    for name in store.LOG_ATTRS:
        a.attrs.pop(name), b.attrs.pop(name)
    assert set(a.variables) == set(b.variables)
    for name in a.variables:
        xr.testing.assert_identical(a[name], b[name])
        assert a[name].dtype == b[name].dtype, name
    np.testing.assert_array_equal(batch_done(path_a), batch_done(path_b))
    assert batch_done(path_a).all()
    study_a, study_b = json.loads(a.attrs.pop("study")), json.loads(b.attrs.pop("study"))
    study_a["outputs"].pop("store"), study_b["outputs"].pop("store")
    assert study_a == study_b
    assert a.attrs == b.attrs


def batch_done(path: Path):
    if not (path / store.BATCH_DONE / "zarr.json").exists():
        return None
    return zarr.open_array(path / store.BATCH_DONE, mode="r")[:]


def batch_values(path: Path, space: RunSpace, batch: int) -> dict:
    """{variable: bytes of the batch's region} of every per-run variable and the batch's done
    flag, read through Zarr (several batches share a shard file, so a batch is its values, not
    its files)."""
    group = zarr.open_group(path, mode="r")
    region = tuple(space.batch_region(batch).values())
    values = {"batch_done": np.asarray(group[store.BATCH_DONE][batch]).tobytes()}
    for name, array in group.arrays():
        dims = tuple(array.metadata.dimension_names or ())
        if dims[:len(space.names)] == space.names:
            values[name] = np.asarray(array[region]).tobytes()
    return values


def one_line_error(capsys, command: str = "run") -> str:
    captured = capsys.readouterr()
    # the --fresh notice (said before the run starts) is not part of the error's one line
    err = "\n".join(line for line in captured.err.strip().splitlines()
                    if not line.startswith("--fresh: "))
    assert err.count("\n") == 0, err
    assert err.startswith(f"railsweep {command}: error: "), err
    return err


# --- bad input ----------------------------------------------------------------------------------

def _sobol(parameter: str, spec: str) -> tuple:
    return ("[outputs]", f'[sensitivity]\nn = 8\n[sensitivity.parameters."{parameter}"]\n'
                         f"{spec}\n\n[outputs]")


# from the last [model] key to the first axis: a case that sets both a model key and an axis
_MODEL_TO_AXES = STUDY[STUDY.index("boundary = 3.0"):STUDY.index("speed_kmh = [160, 320]")]
BAD_STUDIES = {
    # model: track overrides (type, kernel check, sanity range, unknown name)
    "pad_stiffness_string": ('preset = "ballasted_uic60"',
                             'preset = "ballasted_uic60"\npad_stiffness = "stiff"',
                             "model.track.pad_stiffness: expected a number in N/m, got string "
                             "'stiff'"),
    "pad_stiffness_huge": ('preset = "ballasted_uic60"',
                           'preset = "ballasted_uic60"\npad_stiffness = 1e13',
                           "model.track.pad_stiffness: 1e+13 is outside [10000, 1e+11] N/m"),
    "sleeper_mass_negative": ('preset = "ballasted_uic60"',
                              'preset = "ballasted_uic60"\nsleeper_mass = -160.0',
                              "model.track: track.sleeper_mass must be > 0 kg and finite, got "
                              "-160"),
    "track_override_unknown": ('preset = "ballasted_uic60"',
                               'preset = "ballasted_uic60"\nsleeper_colour = 1',
                               "model.track: unknown key 'sleeper_colour'"),
    "rail_modulus_in_mpa": ('preset = "ballasted_uic60"',
                            'preset = "ballasted_uic60"\nrail_youngs_modulus = 2.1e5',
                            "model.track.rail_youngs_modulus: 210000 is outside [1e+09, 1e+13] "
                            "Pa"),
    "elements_per_bay_float": ('preset = "ballasted_uic60"',
                               'preset = "ballasted_uic60"\nelements_per_bay = 2.5',
                               "model.track.elements_per_bay: expected an integer, got 2.5"),
    "self_weight_string": ('preset = "ballasted_uic60"',
                           'preset = "ballasted_uic60"\nself_weight = "no"',
                           "model.track.self_weight: expected true or false, got string 'no'"),
    "beam_unknown": ('preset = "ballasted_uic60"', 'preset = "ballasted_uic60"\nbeam = "wooden"',
                     "model.track: track.beam must be one of ('timoshenko', 'euler_bernoulli'), "
                     "got 'wooden'"),
    # model: vehicle overrides and preset
    "vehicle_override_unknown": ('preset = "quarter_bogie"',
                                 'preset = "quarter_bogie"\nbogey_mass = 900.0',
                                 "model.vehicle: unknown quarter_bogie parameter(s) "
                                 "['bogey_mass']"),
    "wheel_radius_in_cm": ('preset = "quarter_bogie"',
                           'preset = "quarter_bogie"\nwheel_radius = 46.0',
                           "model.vehicle.wheel_radius: 46 is outside [0.1, 2] m"),
    "primary_stiffness_negative": ('preset = "quarter_bogie"',
                                   'preset = "quarter_bogie"\nprimary_stiffness = -1.0',
                                   "model.vehicle: vehicle.primary_stiffness must be > 0 N/m, "
                                   "got -1"),
    "train_cars_float": ('preset = "quarter_bogie"', 'preset = "train_hs"\ncars = 2.5',
                         "model.vehicle.cars: expected an integer, got 2.5"),
    "vehicle_preset_unknown": ('preset = "quarter_bogie"', 'preset = "tgv"',
                               "model.vehicle.preset: 'tgv' is not one of full_car_hs"),
    # model settings
    "dt_above_the_accuracy_rule": ('contact = "hertz"', 'contact = "hertz"\ndt = 0.005',
                                   "model.dt: 0.005 s is outside ["),
    "dt_far_below_the_rule": ('contact = "hertz"', 'contact = "hertz"\ndt = 1e-9',
                              "model.dt: 1e-09 s is outside ["),
    "rigid_contact_with_newmark": ('contact = "hertz"', 'contact = "rigid"\nintegrator = "newmark"',
                                   "model.contact = 'rigid' with model.integrator = 'newmark', "
                                   "vehicle 'quarter_bogie': the kernel refuses the run: contact "
                                   "'rigid' needs integrator 'hht'"),
    "integrator_unknown": ('contact = "hertz"', 'contact = "hertz"\nintegrator = "euler"',
                           "model.integrator: 'euler' is not one of newmark, hht"),
    "hht_alpha_out_of_range": ('contact = "hertz"', 'contact = "hertz"\nhht_alpha = -0.5',
                               "model.hht_alpha: -0.5 is outside [-0.333333, 0]"),
    "hertz_constant_negative": ('contact = "hertz"', 'contact = "hertz"\nhertz_constant = -1e11',
                                "model.hertz_constant: -1e+11 is outside (0, 1e+14] N/m^1.5"),
    "run_in_negative": ("run_in = 3.0", "run_in = -3.0",
                        "model.run_in: -3 is outside [0, 10000] m"),
    "wheel_flat_too_long": ('[model.track]', '[model.wheel_flat]\nwheel = 0\nlength_m = 0.9\n'
                                             'kind = "chord"\n\n[model.track]',
                            "model.wheel_flat.length_m: 0.9 is outside (0, 0.5] m"),
    "wheel_flat_on_a_moving_force": (
        'preset = "quarter_bogie"',
        'preset = "moving_force"\n\n[model.wheel_flat]\nwheel = 0\nlength_m = 0.1\nkind = "chord"',
        "the kernel refuses the run: wheel_flats need a vehicle with wheels"),
    # axes
    "speed_zero": ("speed_kmh = [160, 320]", "speed_kmh = [0, 320]",
                   "axes.speed_kmh[0]: 0 is outside (0, 600] km/h"),
    "speed_just_above_600": ("speed_kmh = [160, 320]", "speed_kmh = [160, 600.5]",
                             "axes.speed_kmh[1]: 600.5 is outside (0, 600] km/h"),
    "speed_range_negative_step": ("speed_kmh = [160, 320]",
                                  "speed_kmh = { start = 100, stop = 300, step = -50 }",
                                  "axes.speed_kmh.step: -50 is outside (0, inf]"),
    "dt_axis_value_above_the_rule": ("speed_kmh = [160, 320]",
                                     'speed_kmh = [160, 320]\n"model.dt" = [5e-5, 1e-3]',
                                     "axes.\"model.dt\"[1]: 0.001 s is outside ["),
    "field_axis_value_string": ("speed_kmh = [160, 320]",
                                'speed_kmh = [160, 320]\n"track.pad_stiffness" = [1e8, "soft"]',
                                "axes.\"track.pad_stiffness\"[1]: expected a number in N/m, got "
                                "string 'soft'"),
    "stiffness_ratio_too_large": ("speed_kmh = [160, 320]",
                                  "speed_kmh = [160, 320]\nstiffness_ratio = [0.5, 200.0]",
                                  "axes.stiffness_ratio.values[1]: 200 is outside (0, 100] (-)"),
    "contact_axis_with_rigid_and_newmark": (_MODEL_TO_AXES + "speed_kmh = [160, 320]",
                                            _MODEL_TO_AXES.replace(
                                                "boundary = 3.0",
                                                'boundary = 3.0\nintegrator = "newmark"', 1)
                                            + 'speed_kmh = [160, 320]\n'
                                            '"model.contact" = ["hertz", "rigid"]',
                                            "model.contact = 'rigid' with model.integrator = "
                                            "'newmark'"),
    "psd_axis_unknown": ("speed_kmh = [160, 320]",
                         'speed_kmh = [160, 320]\npsd = ["german_low", "cobblestones"]',
                         "axes.psd[1]: 'cobblestones' is not one of fra1"),
    "axis_unknown_root": ("speed_kmh = [160, 320]",
                          'speed_kmh = [160, 320]\n"rail.height" = [0.17]',
                          "axes.\"rail.height\": unknown axis 'rail.height'"),
    # Monte Carlo and irregularity
    "realisations_negative": ("realisations = 8", "realisations = -4",
                              "monte_carlo.realisations: -4 is outside [1, 1e+06]"),
    "band_reversed": ("band_m = [3.0, 25.0]", "band_m = [25.0, 3.0]",
                      "monte_carlo.band_m[1]: 3 is outside (25, 1000] m"),
    "band_outside_psd_validity": ('psd = "german_low"\nband_m = [3.0, 25.0]',
                                  'psd = "chinese_hsr"\nband_m = [1.0, 25.0]',
                                  "band_m [1.0, 25.0] / dx_m 0.05 with psd 'chinese_hsr': "
                                  "irregularity.band must lie within the validity of psd "
                                  "'chinese_hsr', wavelengths 2 - 200 m"),
    "dx_too_coarse_for_the_band": ("dx_m = 0.05", "dx_m = 0.9",
                                   "irregularity.dx must be <= lambda_min / 4 = 0.75 m"),
    "target_std_negative": ("dx_m = 0.05", "dx_m = 0.05\ntarget_std_mm = -1.0",
                            "monte_carlo.target_std_mm: -1 is outside (0, 100] mm"),
    "seed_string": ("seed = 7", 'seed = "abc"',
                    "monte_carlo.seed: expected an integer, got string 'abc'"),
    # sensitivity
    "sobol_n_not_power_of_2": ("[outputs]",
                               '[sensitivity]\nn = 100\n'
                               '[sensitivity.parameters."track.pad_stiffness"]\n'
                               'distribution = "uniform"\nlower = 6e7\nupper = 2e8\n\n[outputs]',
                               "sensitivity.n: 100 is not a power of 2"),
    "sobol_sample_outside_hht_alpha_range": (
        *_sobol("model.hht_alpha", 'distribution = "uniform"\nlower = -0.5\nupper = 0.0'),
        "sensitivity.parameters.\"model.hht_alpha\": -0.4"),
    "sobol_lognormal_reaching_absurd_stiffness": (
        *_sobol("track.pad_stiffness", 'distribution = "lognormal"\nlog_mean = 30.0\n'
                                       'log_std = 0.1'),
        "is outside [10000, 1e+11] N/m (a sampled value of the lognormal distribution)"),
    # outputs, execution, structure
    "history_dt_too_fine": ("history_dt = 0.002", "history_dt = 1e-8",
                            # (3 m run-in + 5 m window) / (160 km/h) = 0.18 s
                            "outputs.history_dt: 1e-08 s gives 1.8e+07 samples per run (0.18 s "
                            "at 160 km/h)"),
    "batch_size_float": ("batch_size = 2", "batch_size = 2.5",
                         "execution.batch_size: expected an integer, got 2.5"),
    "unknown_table": ("[execution]", "[postprocess]\nplots = true\n\n[execution]",
                      "study file: unknown key 'postprocess'"),
    "store_path_empty": ('store = "{store}"', 'store = ""', "outputs.store: empty path"),
    # round 2: overflow, sizes estimated before allocating, paths, names
    "speed_range_overflow": ("speed_kmh = [160, 320]",
                             "speed_kmh = { start = -1e308, stop = 1e308, step = 1e308 }",
                             "axes.speed_kmh: inf values is outside [1, 10000]"),
    "speed_range_step_1e-300": ("speed_kmh = [160, 320]",
                                "speed_kmh = { start = 1, stop = 300, step = 1e-300 }",
                                "axes.speed_kmh: 2.99e+302 values is outside [1, 10000]"),
    "dx_1e-7_needs_tens_of_gb": ("dx_m = 0.05", "dx_m = 1e-7",
                                 "monte_carlo.dx_m: 1e-07 m gives >= 5e+08 profile samples per "
                                 "run (~16 GB"),
    "store_path_root": ('store = "{store}"', 'store = "/"',
                        "outputs.store '/': names no directory of its own"),
    "store_path_dot": ('store = "{store}"', 'store = "."',
                       "outputs.store '.': names no directory of its own"),
    "store_path_nul_byte": ('store = "{store}"', 'store = "a\\u0000b.zarr"',
                            "contains a NUL byte"),
    "name_with_trailing_newline": ('name = "reliability"', 'name = "rt\\n"',
                                   "study.name: 'rt\\n' may only hold letters"),
}


@pytest.mark.parametrize("case", sorted(BAD_STUDIES))
def test_bad_study_field__one_line_error_naming_it_and_no_store_or_lock(case, tmp_path, capsys):
    old, new, expected = BAD_STUDIES[case]
    assert old in STUDY
    path = write(tmp_path, "bad", STUDY.replace(old, new, 1))
    assert main(["run", str(path), "--no-progress"]) == 2
    err = one_line_error(capsys)
    assert expected in err, err
    assert capsys.readouterr().out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


LATIN1 = '[study]\nname = "x"\ndescription = "caf\u00e9"\n'.encode("latin-1")
BAD_FILES = {
    "not_utf8": (LATIN1, f"not UTF-8 text (byte 0xe9 at offset {LATIN1.index(0xe9)}, line 3)"),
    "arrays_nested_100000_deep": (b"x = " + b"[" * 100_000 + b"]" * 100_000,
                                  "tables or arrays nested deeper than 32 levels"),
    "inline_tables_nested_100000_deep": (b"x = " + b"{a = " * 100_000 + b"1" + b"}" * 100_000,
                                         "tables or arrays nested deeper than 32 levels"),
    "directory_not_file": (None, "a directory; railsweep run expects the study file (.toml)"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_unreadable_study_file__one_line_error_and_nothing_written(case, tmp_path, capsys):
    content, expected = BAD_FILES[case]
    path = tmp_path / "bad.toml"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    assert main(["run", str(path), "--no-progress"]) == 2
    err = one_line_error(capsys)
    assert expected in err, err
    assert [p.name for p in tmp_path.iterdir()] == ["bad.toml"]


def _silent_server():
    """A local socket that accepts connections and never answers."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    return server, None


def _garbage_server():
    """A local socket that answers every connection with a non-Dask frame (an HTTP reply, whose
    first 8 bytes read as a length of ~3e18 bytes)."""
    import threading
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)

    def serve():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n" * 4)
                time.sleep(0.5)

    threading.Thread(target=serve, daemon=True).start()
    return server, None


def _scheduler():
    """A real Dask scheduler (a LocalCluster without workers) on a local tcp address."""
    from distributed import LocalCluster
    cluster = LocalCluster(n_workers=0, processes=True, host="127.0.0.1", dashboard_address=":0")
    return cluster, cluster.scheduler_address


@pytest.mark.parametrize("kind, expected", [
    ("silent", "no Dask handshake within 1 s (is it a Dask scheduler?)"),
    ("garbage", "it does not speak the Dask protocol"),
    ("closed_port", "no connection within"),
    ("scheduler", None),
])
def test_probe_scheduler__bounded_by_its_timeout_and_a_real_scheduler_passes(kind, expected):
    """The probe runs in a thread so that an unbounded wait fails the test instead of hanging
    it."""
    import threading

    from railsweep.pipeline.errors import ClusterError

    server = None
    if kind == "scheduler":
        server, address = _scheduler()
    elif kind == "closed_port":
        address = _closed_port()
    else:
        server, _ = (_silent_server if kind == "silent" else _garbage_server)()
        address = "tcp://127.0.0.1:%d" % server.getsockname()[1]
    outcome = {}

    def probe():
        try:
            pipeline_run.probe_scheduler(address, timeout=1.0)
            outcome["error"] = None
        except ClusterError as error:
            outcome["error"] = str(error)

    thread = threading.Thread(target=probe, daemon=True)
    started = time.monotonic()
    try:
        thread.start()
        thread.join(10.0)
        elapsed = time.monotonic() - started
    finally:
        if server is not None:
            server.close()
    assert not thread.is_alive(), f"the probe of a {kind} server still waits after 10 s"
    # within its 1 s bound, with room for a loaded machine (the first probe also imports
    # distributed's comm layer); an unbounded wait is the join's 10 s
    assert elapsed < 1.0 + 3.0, elapsed
    if expected is None:
        assert outcome["error"] is None
    else:
        error = outcome["error"]
        assert error.startswith(f"cannot connect to the Dask scheduler at {address}: "), error
        assert expected in error and "\n" not in error, error


@pytest.mark.slow
@pytest.mark.parametrize("kind, expected", [
    ("silent", "no Dask handshake within 2 s"),
    ("garbage", "it does not speak the Dask protocol"),
])
def test_hostile_scheduler__one_line_error_within_the_timeout(kind, expected, partial_store,
                                                             monkeypatch, capsys):
    study_path, path = partial_store
    monkeypatch.setattr(pipeline_run, "CONNECT_TIMEOUT_S", 2.0)
    server, _ = (_silent_server if kind == "silent" else _garbage_server)()
    before = tree_digest(path)
    try:
        address = "tcp://127.0.0.1:%d" % server.getsockname()[1]
        started = time.monotonic()
        assert main(["run", str(study_path), "--no-progress", "--scheduler", address]) == 2
        elapsed = time.monotonic() - started
    finally:
        server.close()
    err = one_line_error(capsys)
    assert f"cannot connect to the Dask scheduler at {address}: {expected}" in err, err
    assert elapsed < 2.0 + 15.0     # the bound plus the numba warm-up of the run
    assert tree_digest(path) == before


def test_lock_file_with_a_huge_pid__taken_over_as_stale(tmp_path):
    store_path = tmp_path / "huge_pid.zarr"
    store.lock_path(store_path).write_text(json.dumps(
        {"pid": 10**30, "host": socket.gethostname(), "start": "1", "since": "then"}))
    assert store.lock_holder(store_path) is None
    with store.StoreLock(store_path) as lock:
        assert f"of pid {10**30}" in lock.note and "is gone" in lock.note
    assert not store.lock_path(store_path).exists()


def test_irregularity_length_1e12__one_line_error(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["irregularity", "--length", "1e12", "--plot", "psd.png"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--length 1e+12 m at --dx 0.05 m x 20 profile(s) needs" in err
    assert list(tmp_path.iterdir()) == []


def test_dt_limit__is_ten_times_the_kernels_time_step_rule_at_the_fastest_speed(tmp_path,
                                                                               capsys):
    from railsweep.kernels import presets
    from railsweep.kernels.contact import hertz_constant
    from railsweep.kernels.simulation import default_time_step
    from railsweep.kernels.track import assemble

    track = presets.track("ballasted_uic60").sized_for(20.0)
    vehicle = presets.vehicle("quarter_bogie")
    rail = track.rail
    rule = default_time_step(assemble(track), vehicle, 320 / 3.6, hertz_constant(
        vehicle.wheel_radius, rail.head_radius, rail.youngs_modulus, rail.poisson_ratio))
    accepted = write(tmp_path, "accepted", STUDY.replace('contact = "hertz"',
                                                         f'contact = "hertz"\ndt = {9.9 * rule!r}'))
    assert load_study(accepted).model.dt == 9.9 * rule
    refused = write(tmp_path, "refused", STUDY.replace('contact = "hertz"',
                                                       f'contact = "hertz"\ndt = {10.1 * rule!r}'))
    assert main(["run", str(refused), "--no-progress"]) == 2
    err = one_line_error(capsys)
    assert (f"model.dt: {10.1 * rule:g} s is outside [{1e-3 * rule:.3g}, {10 * rule:.3g}] s, "
            f"0.001 to 10 x the kernel's time-step rule {rule:.3g} s") in err, err
    assert "at 320 km/h" in err


@pytest.fixture(scope="module")
def partial_store(root, reference):
    """A copy of the reference store with its last three batches not run (as after an
    interruption), and its study file."""
    path = root / "partial.zarr"
    shutil.copytree(reference, path)
    study_path = write(root, "partial", store_path=path)
    space = RunSpace(load_study(study_path))
    group = zarr.open_group(path, mode="r+")
    for batch in (5, 6, 7):
        store.reset_region(path, space, batch)
        group[store.BATCH_DONE][batch] = 0
    assert store.verify(path) == []
    return study_path, path


def _closed_port() -> str:
    return f"tcp://127.0.0.1:{free_port()}"


BAD_ARGUMENTS = {
    "workers_zero": (["--workers", "0"], "argument --workers: expected an integer >= 1, got 0"),
    "workers_word": (["--workers", "many"],
                     "argument --workers: expected an integer >= 1, got 'many'"),
    "workers_too_many": (["--workers", "500"], "execution.workers: 500 is outside [1, 256]"),
    "batch_size_negative": (["--batch-size", "-1"],
                            "argument --batch-size: expected an integer >= 1, got -1"),
    "batch_size_too_large": (["--batch-size", "200000"],
                             "execution.batch_size: 200000 is outside [1, 100000]"),
    "scheduler_protocol": (["--scheduler", "bogus://10.0.0.1:8786"],
                           "protocol 'bogus' is not one of tcp"),
    "scheduler_port_range": (["--scheduler", "tcp://127.0.0.1:99999"], "PORT in [1, 65535]"),
    "scheduler_without_port": (["--scheduler", "tcp://127.0.0.1"], "expected tcp://HOST:PORT"),
    "unknown_option": (["--colour", "red"], "unrecognized arguments: --colour red"),
    "scheduler_not_listening": (["--scheduler", _closed_port],
                                "cannot connect to the Dask scheduler at tcp://127.0.0.1:"),
    "fresh_with_scheduler_not_listening": (["--fresh", "--scheduler", _closed_port],
                                           "cannot connect to the Dask scheduler"),
    "other_study_definition": (["<other study>"], "made by a different study definition"),
    "same_store_bad_speed": (["<bad study>"], "axes.speed_kmh[1]: 700 is outside (0, 600] km/h"),
}


@pytest.mark.parametrize("case", sorted(BAD_ARGUMENTS))
def test_bad_run_argument__one_line_error_and_existing_store_byte_identical(
        case, partial_store, root, capsys):
    import dask

    study_path, path = partial_store
    args, expected = BAD_ARGUMENTS[case]
    args = [a() if callable(a) else a for a in args]
    if args == ["<other study>"]:
        study_path = write(root, "other", STUDY.replace("seed = 7", "seed = 8"), path)
        args = []
    elif args == ["<bad study>"]:
        study_path = write(root, "bad_speed", STUDY.replace("[160, 320]", "[160, 700]"), path)
        args = []
    before = tree_digest(path)
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        code = main(["run", str(study_path), "--no-progress", *args])
    assert code == 2
    err = one_line_error(capsys)
    assert expected in err, err
    assert tree_digest(path) == before
    assert not store.lock_path(path).exists()


BAD_SIMULATE_ARGUMENTS = {
    "speed_infinite": (["--speed-kmh", "inf"],
                       "argument --speed-kmh: expected a finite number, got 'inf'"),
    "band_reversed": (["--irregularity-psd", "german_low", "--band", "25", "3"],
                      "--band: 25 3 must satisfy 0 < LAMBDA_MIN < LAMBDA_MAX (m)"),
    "dx_too_coarse": (["--irregularity-psd", "german_low", "--dx", "2"],
                      "--dx: 2 is outside (0, 0.75] m"),
    "seed_negative": (["--seed", "-1"], "argument --seed: expected an integer >= 0, got -1"),
    "evaluation_length_zero": (["--evaluation-length", "0"],
                               "--evaluation-length: 0 is outside (0, 10000] m"),
    "run_in_negative": (["--run-in", "-1"], "--run-in: -1 is outside [0, 10000] m"),
    "contact_unknown": (["--contact", "glue"], "argument --contact: invalid choice: 'glue'"),
    "speed_1e-9_needs_exabytes": (["--speed-kmh", "1e-9"], "time steps of"),
    "evaluation_length_10000": (["--evaluation-length", "10000"],
                                "--evaluation-length 10000 m: "),
    "dx_1e-7": (["--irregularity-psd", "german_low", "--dx", "1e-7"],
                "--dx: 1e-07 m needs an irregularity FFT of"),
    "realisation_1e29": (["--irregularity-psd", "german_low", "--realisation", str(10**29)],
                         "argument --realisation: 1e+29 is outside [0, 2**63 - 1]"),
}


@pytest.mark.parametrize("case", sorted(BAD_SIMULATE_ARGUMENTS))
def test_bad_simulate_argument__one_line_error_and_nothing_written(case, tmp_path, monkeypatch,
                                                                   capsys):
    monkeypatch.chdir(tmp_path)
    args, expected = BAD_SIMULATE_ARGUMENTS[case]
    # a later option replaces an earlier one: the bad value wins over the default speed
    assert main(["simulate", "--vehicle", "quarter_bogie", "--out", "run.nc",
                 "--speed-kmh", "200", *args]) == 2
    err = one_line_error(capsys, "simulate")
    assert expected in err, err
    assert list(tmp_path.iterdir()) == []


def test_status_and_verify__leave_the_store_byte_identical(partial_store, capsys):
    _, path = partial_store
    before = tree_digest(path)
    assert main(["status", "--verify", str(path)]) == 0
    out = capsys.readouterr().out
    assert "batches: 5/8 done" in out and "verify: consistent (8 batches checked)" in out
    assert tree_digest(path) == before


@pytest.mark.parametrize("where", ["under_a_file", "proc", "sys"])
def test_unwritable_store_path__one_line_error_and_nothing_created(where, tmp_path, capsys):
    blocker = tmp_path / "somefile.txt"
    blocker.write_text("not a directory")
    target = {"under_a_file": blocker / "sub.zarr",
              "proc": Path("/proc/railsweep-reliability/sub.zarr"),
              "sys": Path("/sys/railsweep-reliability.zarr")}[where]
    path = write(tmp_path, "unwritable", store_path=target)
    assert main(["run", str(path), "--no-progress"]) == 2
    err = one_line_error(capsys)
    assert str(target) in err and ("cannot create" in err), err
    assert blocker.read_text() == "not a directory"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["somefile.txt", "unwritable.toml"]
    assert not target.exists() and not store.lock_path(target).exists()


# --- numerical faults ---------------------------------------------------------------------------

NUMERICAL_FAULTS = """\
[study]
name = "numerical_faults"

[model]
contact = "adaptive"
evaluation_length = 5.0
run_in = 3.0
boundary = 3.0

[model.track]
preset = "ballasted_uic60"

[model.vehicle]
preset = "quarter_bogie"

[axes]
speed_kmh = [160]
"model.dt" = [5e-5, 5e-4]
"model.hertz_constant" = [1e11, 1e3]

[monte_carlo]
realisations = 3
seed = 11
psd = "german_low"
target_std_mm = 10.0

[outputs]
store = "{store}"

[execution]
batch_size = 3
"""


@pytest.mark.slow
def test_runs_that_fail_numerically__recorded_with_reason_and_nan_and_counted(tmp_path,
                                                                              capsys):
    # Genuine kernel failures from accepted inputs: with the adaptive contact, a 10 mm
    # irregularity and dt = 5e-4 s (9.4 x the kernel's rule) the contact Newton iteration does
    # not converge; with a contact stiffness of 1e3 N/m^1.5 no static compression within 5 cm
    # carries the wheel, so the kernel's static equilibrium is not found.
    path = write(tmp_path, "faults", NUMERICAL_FAULTS)
    assert main(["run", str(path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    ds = xr.open_zarr(tmp_path / "faults.zarr")
    status = ds["status"].values[0]     # (dt, hertz_constant, realisation)
    assert (status[0, 0] == store.OK).all()
    # the coarse step breaks the contact Newton on most (not necessarily every) realisation
    assert set(status[1, 0]) <= {store.OK, NEWTON_FAILED}
    n_newton = int((status[1, 0] == NEWTON_FAILED).sum())
    assert n_newton >= 1
    assert (status[:, 1] == STATIC_FAILED).all()
    n_failed = 6 + n_newton
    n_ok = 12 - n_failed
    assert "12/12 done" in out and f"{n_failed} failed" in out
    for name in store.SCALAR_SUMMARIES:
        values = ds[name].values[0]
        assert np.isfinite(values[status == store.OK]).all(), name
        assert np.isnan(values[status != store.OK]).all(), name
    assert batch_done(tmp_path / "faults.zarr").all()

    assert main(["status", "--verify", str(tmp_path / "faults.zarr")]) == 0
    out = capsys.readouterr().out
    assert f"runs: 12/12 done, {n_ok} ok, {n_failed} failed" in out
    assert "     6  static equilibrium not found" in out
    assert f"     {n_newton}  contact Newton iteration did not converge" in out
    assert "verify: consistent" in out

    from railsweep.pipeline.report import write as report
    assert report.main(str(tmp_path / "faults.zarr"), str(tmp_path / "report")) == 0
    page = (tmp_path / "report" / "index.html").read_text()
    assert f"{n_ok} ok, {n_failed} failed" in page
    assert f"{n_newton} x contact Newton iteration did not converge" in page
    assert "6 x static equilibrium not found" in page


@pytest.mark.slow
# --- process faults ---------------------------------------------------------------------------

def test_sigkill_of_run__rerun_takes_the_stale_lock_and_resumes_to_the_identical_store(
        root, reference, capsys):
    path = write(root, "killed")
    store_path = root / "killed.zarr"
    space = RunSpace(load_study(path))
    proc = start(RAILSWEEP + ["run", str(path), "--no-progress"], root / "killed.log")
    try:
        wait_for(lambda: (d := batch_done(store_path)) is not None and d.sum() >= 1,
                 180, proc, "the first batch")
    finally:
        stop(proc, signal.SIGKILL)
    done = batch_done(store_path).astype(bool)
    assert 1 <= done.sum() < N_BATCHES, "the kill should leave the study part done"
    lock = json.loads(store.lock_path(store_path).read_text())
    assert lock["pid"] == proc.pid
    kept = {b: batch_values(store_path, space, b) for b in np.flatnonzero(done)}

    assert main(["run", str(path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert f"taking over the stale lock {store.lock_path(store_path)} of pid {proc.pid}" in out
    runs_left = sum(space.batch_runs(b) for b in np.flatnonzero(~done))
    assert f"({runs_left} this session)" in out
    # batches completed before the kill were neither lost nor changed (nor rerun: the runs
    # of this session are those of the other batches)
    for b, values in kept.items():
        assert values and batch_values(store_path, space, b) == values, b
    assert_identical_stores(reference, store_path)
    assert store.verify(store_path) == []
    assert not store.lock_path(store_path).exists()


@pytest.mark.slow
@pytest.mark.own_cluster
def test_killed_dask_worker__study_completes_with_identical_results(root, reference):
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, **pipeline_run.WORKER_ENV}
    cluster = [start([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                      "--no-dashboard"], root / "scheduler.log", env)]
    path = write(root, "worker_killed")
    store_path = root / "worker_killed.zarr"
    try:
        for i in range(2):      # with a nanny each: a killed worker process is restarted
            cluster.append(start([str(DASK), "worker", address, "--nthreads", "1",
                                  "--no-dashboard", "--host", "127.0.0.1"],
                                 root / f"worker{i}.log", env))
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=90)
            proc = start(RAILSWEEP + ["run", str(path), "--no-progress", "--scheduler", address],
                         root / "worker_killed.log")
            try:
                wait_for(lambda: (d := batch_done(store_path)) is not None and d.sum() >= 1,
                         180, proc, "the first batch")

                def busy_worker():
                    for worker, keys in client.processing().items():
                        if any("railsweep-batch" in str(k) for k in keys):
                            return client.run(os.getpid, workers=[worker])[worker]
                    return None

                pid = wait_for(busy_worker, 30, proc, "a worker running a batch")
                assert batch_done(store_path).sum() < N_BATCHES
                os.kill(pid, signal.SIGKILL)
                assert proc.wait(timeout=180) == 0, (root / "worker_killed.log").read_text()
            finally:
                stop(proc)
            client.wait_for_workers(2, timeout=90)    # the nanny restarted the killed one
            assert pid not in client.run(os.getpid).values()
    finally:
        for proc in reversed(cluster):
            stop(proc, signal.SIGTERM)
    log = (root / "worker_killed.log").read_text()
    assert "batch(es) raised" not in log, log
    assert_identical_stores(reference, store_path)


@pytest.mark.slow
def test_second_run_on_a_store_being_written__is_refused_and_the_first_completes(
        root, reference, capsys):
    path = write(root, "locked")
    store_path = root / "locked.zarr"
    lock_file = store.lock_path(store_path)
    first = start(RAILSWEEP + ["run", str(path), "--no-progress"], root / "locked.log")
    try:
        def holds_lock():
            try:
                return json.loads(lock_file.read_text()).get("pid") == first.pid
            except (OSError, ValueError):
                return False

        wait_for(holds_lock, 60, first, "the first run to take the lock")
        assert main(["run", str(path), "--no-progress"]) == 2
        err = one_line_error(capsys)
        assert "another `railsweep run` is writing this store" in err
        assert f"pid {first.pid} on host {socket.gethostname()}" in err
        wait_for(lambda: (d := batch_done(store_path)) is not None and d.sum() >= 1, 120,
                 first, "the first batch")
        assert main(["status", str(store_path)]) == 0
        assert (f"lock: a `railsweep run` is writing this store (pid {first.pid} on "
                f"{socket.gethostname()}") in capsys.readouterr().out
        assert first.poll() is None
        assert first.wait(timeout=180) == 0, (root / "locked.log").read_text()
    finally:
        stop(first)
    assert not lock_file.exists()
    assert_identical_stores(reference, store_path)


# --- storage faults ---------------------------------------------------------------------------

@pytest.fixture
def tiny_disk(tmp_path):
    """A 232 kB tmpfs: room for the store's template (196 kB in 4 kB pages), not for all of
    its data (288 kB once every batch is written: the first batch creates the shard files)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=232k", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mount
    finally:
        if subprocess.run(["umount", str(mount)]).returncode != 0:
            subprocess.run(["umount", "-l", str(mount)])


@pytest.mark.slow
def test_full_disk__failing_batches_not_marked_done_and_rerun_completes(tiny_disk, tmp_path,
                                                                       reference, capsys):
    store_path = tiny_disk / "full.zarr"
    path = write(tmp_path, "full", store_path=store_path)
    assert main(["run", str(path), "--no-progress"]) == 1
    captured = capsys.readouterr()
    errors = [line for line in captured.err.splitlines() if line.startswith("error: batch")]
    assert errors, captured.err
    # removing a failed batch's partial data rewrites the shard files it shares with other
    # batches, which may itself fail on the full disk: then the line says so, the batch stays
    # not done, verify names it and the rerun rewrites it
    uncleaned = set()
    for line in errors:
        assert "No space left on device [ENOSPC]" in line
        if "its partial data could not be removed" in line:
            assert "rerun `railsweep run` to rewrite it" in line
            uncleaned.add(int(line.split()[2].rstrip(":")))
        else:
            assert "the batch is not marked done, its partial data removed" in line
    assert "batch(es) raised and are not stored" in captured.out
    done = batch_done(store_path).astype(bool)
    assert done.sum() < N_BATCHES
    assert len(errors) == N_BATCHES - done.sum()
    assert not any(done[b] for b in uncleaned)
    status = xr.open_zarr(store_path)["status"].values
    space = RunSpace(load_study(path))
    for b in np.flatnonzero(~done):
        if b not in uncleaned:
            assert (status[tuple(space.batch_region(b).values())] == store.NOT_RUN).all()
    problems = store.verify(store_path)
    assert all(any(p.startswith(f"batch {b} ") for b in uncleaned) for p in problems), problems
    assert not store.lock_path(store_path).exists()
    # the same store moved to a disk with room: the rerun writes only the missing batches
    moved = tmp_path / "moved.zarr"
    shutil.copytree(store_path, moved)
    assert main(["run", str(write(tmp_path, "moved", store_path=moved)), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert f"({sum(space.batch_runs(b) for b in np.flatnonzero(~done))} this session)" in out
    assert_identical_stores(reference, moved)


def test_verify__passes_a_good_store_and_lists_every_corruption(reference, tmp_path, capsys):
    assert main(["status", "--verify", str(reference)]) == 0
    assert "verify: consistent (8 batches checked)" in capsys.readouterr().out
    path = tmp_path / "corrupt.zarr"
    shutil.copytree(reference, path)
    space = RunSpace(load_study(write(tmp_path, "corrupt", store_path=path)))
    group = zarr.open_group(path, mode="r+")
    # batch 0 = (speed 0, realisation 0:2): NaN in a completed ok run
    group["dynamic_amplification"][0, 1] = np.nan
    # batch 1: a failure status whose run still holds data
    group["status"][0, 2] = NEWTON_FAILED
    # batch 2: marked done with a run "not run"
    group["status"][0, 5] = store.NOT_RUN
    # batch 3: data left in a batch not marked done
    group[store.BATCH_DONE][3] = 0
    # batch 6: reset to not run, then data written into it
    store.reset_region(path, space, 6)
    group[store.BATCH_DONE][6] = 0
    group["max_pad_force"][1, 4] = 1.0e5
    assert main(["status", "--verify", str(path)]) == 1
    out = capsys.readouterr().out
    assert "verify: 6 problem(s):" in out
    expected = [
        "batch 0 (speed_kmh 0, realisation 0:2): 1 ok run(s) with non-finite "
        "dynamic_amplification\n",
        "batch 1 (speed_kmh 0, realisation 2:4): 1 failed run(s) hold data in "
        "contact_force, contact_loss_time,",
        "batch 2 (speed_kmh 0, realisation 4:6): marked done but 1 run(s) have status -1",
        "batch 3 (speed_kmh 0, realisation 6:8): not marked done but 2 run(s) have a status",
        "batch 3 (speed_kmh 0, realisation 6:8): not marked done but holds data in",
        "batch 6 (speed_kmh 1, realisation 4:6): not marked done but holds data in "
        "max_pad_force (expected NaN",
    ]
    for line in expected:
        assert line in out, (line, out)


def test_full_disk_when_taking_the_lock__one_line_error_and_no_stray_lock_file(tiny_disk,
                                                                              tmp_path, capsys):
    with open(tiny_disk / "filler", "wb", buffering=0) as filler:
        try:
            while True:
                filler.write(b"\0" * 4096)
        except OSError:
            pass
    store_path = tiny_disk / "locked_out.zarr"
    path = write(tmp_path, "locked_out", store_path=store_path)
    assert main(["run", str(path), "--no-progress"]) == 2
    err = one_line_error(capsys)
    assert f"cannot write the lock file {store.lock_path(store_path)}" in err, err
    assert "No space left on device [ENOSPC]" in err
    assert sorted(p.name for p in tiny_disk.iterdir()) == ["filler"]
