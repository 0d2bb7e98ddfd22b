"""The moving track window (kernels/window.py): every number is checked against the full-track
run of the same inputs computed in the test, or against a closed form."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from railsweep.kernels import integrate, irregularity, presets, simulate, window
from railsweep.kernels.drive import march, simulate_batch
from railsweep.kernels.simulation import (contact_flexibility, contact_vectors, initial_state,
                                          kernel_arrays, pool_slots, prepare, run_length)
from railsweep.kernels.track import assemble

TRACK = presets.track("ballasted_uic60")
CAR = presets.vehicle("full_car_hs")
SPEED = 300.0 / 3.6                 # [m/s] the benchmark standard case (benchmarks/README.md)
DT = 5e-5                           # [s]
# the targets: contact force within 1e-3 of the static wheel load of the full-track
# result, DAF within 1e-4
FORCE_TOLERANCE = 1e-3
DAF_TOLERANCE = 1e-4


def _profile(length, seed=20240501):
    return irregularity.sample(irregularity.psd("german_low"), length, seed, 0, band=(3.0, 25.0))


def _assert_window_matches_full(full, windowed, vehicle):
    """The issue's targets, with the window really moving (shorter than the track)."""
    assert full.ok and windowed.ok, (full.reason, windowed.reason)
    plan = windowed.window_plan
    assert plan is not None and plan.length < full.setup.track.total_length - plan.bay
    a, b = full.to_xarray(), windowed.to_xarray()
    assert set(a.data_vars) == set(b.data_vars)
    np.testing.assert_array_equal(a.time.values, b.time.values)
    loads = vehicle.wheel_loads
    force_error = np.abs(b.contact_force.values - a.contact_force.values) / loads
    assert force_error.max() <= FORCE_TOLERANCE, force_error.max()
    daf_error = np.abs(b.dynamic_amplification.values - a.dynamic_amplification.values)
    assert daf_error.max() <= DAF_TOLERANCE, daf_error.max()
    # the support outputs over the evaluation window are the same variables
    pad = a.pad_force.values
    if pad.size:
        np.testing.assert_allclose(b.pad_force.values, pad,
                                   atol=FORCE_TOLERANCE * np.abs(pad).max())
        np.testing.assert_allclose(float(b.max_pad_force), float(a.max_pad_force),
                                   rtol=FORCE_TOLERANCE)
    # the time each wheel spent in the evaluation window: the same steps (but for a wheel
    # exactly on its end, in or out by the round-off of its position)
    np.testing.assert_allclose(windowed.record.time_in_window, full.record.time_in_window,
                               atol=full.setup.dt * (1 + 1e-9))
    return force_error.max(), daf_error.max()


def test_window_off__is_todays_kernel_bit_for_bit():
    profile = _profile(run_length(CAR, 6.0, 2.0))
    options = dict(contact="hertz", irregularity=profile, dt=DT, evaluation_length=6.0,
                   run_in=2.0, probes=[14.0])
    result = simulate(TRACK, CAR, SPEED, moving_window=None, **options)
    assert result.window_plan is None and "moving_window" not in result.to_xarray().attrs
    # the kernel called directly as before the window existed
    setup = prepare(TRACK, CAR, SPEED, **options)
    u_t, u_v, p = initial_state(setup)
    track_arrays, vehicle_arrays = kernel_arrays(setup)
    record = setup.new_recorder()
    time = np.zeros(record.contact_force.shape[0])
    delta = (contact_vectors(setup, 0.0).T @ np.concatenate([u_t, u_v])
             - contact_flexibility(setup, 0.0) @ p - setup.irregularity_at(0.0))
    state = integrate.kernel_state(u_t, u_v, p.copy(), delta)
    workspace = integrate.smw_workspace(track_arrays, u_v.size, p.size,
                                        np.zeros((pool_slots(setup), setup.model.n_dof)))
    status = integrate.run_smw(track_arrays, vehicle_arrays, setup.wheel_arrays(),
                               setup.support_arrays(), setup.controls(), state, workspace,
                               record, time)
    assert status == result.status == integrate.OK
    np.testing.assert_array_equal(time, result.time)
    for name in record._fields:
        np.testing.assert_array_equal(getattr(result.record, name), getattr(record, name),
                                      err_msg=name)


def test_segments_on_a_window_as_long_as_the_track__reproduce_the_full_run():
    """The segment machinery alone (restarts, record views, the first row of each segment
    counted once, support / probe maps, static corrections) with nothing truncated."""
    options = dict(contact="hertz", irregularity=_profile(run_length(CAR, 6.0, 2.0)), dt=DT,
                   evaluation_length=6.0, run_in=2.0, probes=[13.0, 31.3], record_every=3)
    full = simulate(TRACK, CAR, SPEED, **options)
    setup = prepare(TRACK, CAR, SPEED, moving_window=1e-3, **options)
    plan = window.plan_window(setup, 1e-3)
    bays = int(round(setup.track.total_length / plan.bay))
    (segmented,) = march([setup], dataclasses.replace(plan, bays=bays, segment_steps=48))
    assert segmented.ok and segmented.setup.n_steps > 5 * 48
    h = full.setup.model.element_length
    for name in full.record._fields:
        a, b = getattr(full.record, name), getattr(segmented.record, name)
        scale = float(np.nanmax(np.abs(a))) if np.size(a) else 1.0
        # a wheel exactly on an end of the evaluation window at a step is inside or outside by
        # round-off of its position (the window's coordinates differ by the offset): one step
        slack = DT * (1 + 1e-9) if name in ("time_in_window", "loss_time") else 0.0
        if name == "rail_moment":
            # the FE curvature jumps at a node: a wheel on a node (to round-off) takes either side
            x = full.setup.x_start[None, :] + SPEED * full.step_time[:, None]   # every step
            on_node = np.abs(x / h - np.rint(x / h)) < 1e-9
            a, b = a[~on_node], b[~on_node]
        np.testing.assert_allclose(b, a, rtol=1e-7, atol=1e-7 * scale + slack, err_msg=name)
    np.testing.assert_allclose(segmented.time, full.time, rtol=1e-12)
    np.testing.assert_allclose(segmented.static_rail, full.static_rail, rtol=1e-9, atol=1e-15)


def test_window_standard_case__matches_full_track():
    """The benchmark standard case: full car, 300 km/h, German low-disturbance 3-25 m, 140 m."""
    profile = _profile(run_length(CAR))
    options = dict(contact="hertz", irregularity=profile, dt=DT)
    full = simulate(TRACK, CAR, SPEED, **options)
    windowed = simulate(TRACK, CAR, SPEED, moving_window="auto", **options)
    _assert_window_matches_full(full, windowed, CAR)
    assert "moving_window" in windowed.to_xarray().attrs


@pytest.mark.slow
def test_window_600m_track__matches_full_track():
    """The standard case's run on a 600 m track (the same 60 m statistics window after a 20 m
    run-in, the rest of the rail ahead of the train)."""
    track = TRACK.sized_for(600.0)
    options = dict(contact="hertz", irregularity=_profile(600.0), dt=DT)
    full = simulate(track, CAR, SPEED, **options)
    assert full.setup.track.total_length == pytest.approx(600.0, abs=0.6)
    windowed = simulate(track, CAR, SPEED, moving_window="auto", **options)
    _assert_window_matches_full(full, windowed, CAR)
    assert windowed.window_plan.length < 0.2 * full.setup.track.total_length


@pytest.mark.parametrize("case", [pytest.param("two_rails", marks=pytest.mark.slow),
                                  "winkler", "winkler_hht", "hht_probes"])
def test_window_other_tracks__match_full_track(case):
    vehicle, track, options = CAR, TRACK, {}
    if case == "two_rails":
        vehicle, track = presets.vehicle("full_car_hs_3d"), presets.track("ballasted_uic60",
                                                                           rails=2)
    elif case.startswith("winkler"):
        # with HHT the moving field's rates (inertia and foundation damping) shift with the state
        track = TRACK.replace(foundation="winkler", winkler_stiffness=80e6, winkler_damping=60e3)
        options = dict(integrator="hht") if case == "winkler_hht" else {}
    else:
        options = dict(integrator="hht", probes=[40.0, 52.3], record_every=2)
    length = run_length(vehicle, 20.0)
    full = simulate(track, vehicle, 250 / 3.6, irregularity=_profile(length),
                    evaluation_length=20.0, **options)
    windowed = simulate(track, vehicle, 250 / 3.6, irregularity=_profile(length),
                        evaluation_length=20.0, moving_window="auto", **options)
    _assert_window_matches_full(full, windowed, vehicle)
    if options.get("probes"):
        a, b = full.to_xarray(), windowed.to_xarray()
        scale = np.abs(a.probe_displacement.values).max()
        np.testing.assert_allclose(b.probe_displacement.values, a.probe_displacement.values,
                                   atol=FORCE_TOLERANCE * scale)


def test_shift__moves_the_trains_part_one_bay_and_leaves_the_entering_bay_static():
    setup = prepare(TRACK, CAR, SPEED, moving_window=1e-3, dt=DT)
    plan = window.plan_window(setup, 1e-3)
    win = window.WindowModel(setup, plan)
    model = win.model
    rng = np.random.default_rng(3)
    static = win.gravity_window
    state = static + rng.normal(size=model.n_dof)
    before = state.copy()
    win.shift(state, 1, static)
    epb = TRACK.elements_per_bay
    train, train_before = state - static, before - static
    # rail w / theta: node n takes node n + epb (the train's part); the last bay's nodes are
    # at the static state
    for dof_map in (model.node_w_dof, model.node_theta_dof):
        n = dof_map.size
        np.testing.assert_allclose(train[dof_map[:n - epb]], train_before[dof_map[epb:]],
                                   rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(state[dof_map[n - epb:]], static[dof_map[n - epb:]])
    for dof_map in (model.sleeper_dof, model.ballast_dof):
        np.testing.assert_allclose(train[dof_map[:-1]], train_before[dof_map[1:]],
                                   rtol=1e-12, atol=1e-15)
        assert state[dof_map[-1]] == static[dof_map[-1]]
    velocity = rng.normal(size=model.n_dof)
    moved = velocity.copy()
    win.shift(moved, 2, None)
    w = model.node_w_dof
    np.testing.assert_array_equal(moved[w[:-2 * epb]], velocity[w[2 * epb:]])
    np.testing.assert_array_equal(moved[w[-2 * epb:]], 0.0)


def test_static_decay_length__matches_the_winkler_closed_form():
    """Euler-Bernoulli beam on a Winkler foundation under a point load P [1]:
    w(x) = P beta / (2 k) exp(-beta x) (cos beta x + sin beta x), beta = (k / 4 EI)^(1/4);
    the decay length is the last x where |w| > tolerance w(0) (the measure is at nodes: within
    one element)."""
    k = 60e6
    track = TRACK.replace(foundation="winkler", beam="euler_bernoulli", winkler_stiffness=k,
                          winkler_damping=40e3)
    beta = (k / (4 * track.rail.bending_stiffness)) ** 0.25
    for tolerance in (1e-2, 1e-3, 1e-4):
        x = np.linspace(0.0, 40.0 / beta, 400001)
        w = np.exp(-beta * x) * (np.cos(beta * x) + np.sin(beta * x))
        expected = x[np.abs(w) > tolerance].max()
        measured = window.static_decay_length(track, tolerance)
        assert abs(measured - expected) <= track.element_length + 1e-9, (tolerance, measured,
                                                                         expected)


def test_wake_decay_rate__matches_the_damped_oscillator():
    """Rail on a Winkler foundation moving in phase: m w'' + c w' + k w = 0 per metre,
    sigma = c / (2 m) while underdamped; a pad - sleeper - ballast chain with the sleeper's
    damping removed keeps its slowest decay at or below the rail mode's."""
    track = TRACK.replace(foundation="winkler", winkler_stiffness=80e6, winkler_damping=30e3)
    mass = track.rail.mass_per_length
    assert window.wake_decay_rate(track) == pytest.approx(30e3 / (2 * mass), rel=1e-9)
    undamped = TRACK.replace(pad_damping=0.0, ballast_damping=0.0, subgrade_damping=0.0)
    assert window.wake_decay_rate(undamped) == pytest.approx(0.0, abs=1e-9)


def test_window_length__grows_with_speed_and_falls_with_tolerance():
    slow = window.plan_window(prepare(TRACK, CAR, 20.0, moving_window=1e-3, dt=DT), 1e-3)
    fast = window.plan_window(prepare(TRACK, CAR, 80.0, moving_window=1e-3, dt=DT), 1e-3)
    loose = window.plan_window(prepare(TRACK, CAR, 80.0, moving_window=1e-2, dt=DT), 1e-2)
    assert slow.length < fast.length and loose.length < fast.length
    sigma = window.wake_decay_rate(TRACK)
    assert fast.wake == pytest.approx(80.0 * np.log(1e3) / sigma)
    assert fast.behind == pytest.approx(fast.static_decay + fast.wake)


@pytest.mark.parametrize("value,message", [
    (0.5, "moving_window tolerance must be in"),
    ("big", "moving_window must be None, 'auto' or a tolerance"),
    (True, "moving_window must be None, 'auto' or a tolerance"),
])
def test_bad_window_option__refused_in_one_line(value, message):
    with pytest.raises(ValueError, match=message):
        prepare(TRACK, CAR, SPEED, moving_window=value)


def test_non_uniform_track__refused_in_one_line():
    n = 240
    pads = np.full(n, 100e6)
    pads[100:] = 300e6            # a stiffness transition
    with pytest.raises(ValueError, match="moving_window needs a uniform track: "
                                         "track.pad_stiffness varies"):
        prepare(TRACK.replace(pad_stiffness=pads, n_supports=n), CAR, SPEED,
                moving_window="auto")
    with pytest.raises(ValueError, match="needs a moving train"):
        prepare(TRACK, CAR, 0.0, duration=0.1, moving_window="auto")
    undamped = TRACK.replace(pad_damping=0.0, ballast_damping=0.0, subgrade_damping=0.0)
    with pytest.raises(ValueError, match="undamped mode"):
        simulate(undamped, CAR, SPEED, dt=DT, moving_window="auto")


# a short windowed case (tolerance 0.1: a 46 m window on a 66 m track, 43 segments)
BATCH_CASE = dict(dt=DT, evaluation_length=4.0, run_in=2.0, moving_window=0.1)


def _assert_same_run(single, batched):
    """Status, time, every recorded history and summary of two results agree to 1e-12."""
    assert batched.status == single.status, (batched.reason, single.reason)
    np.testing.assert_array_equal(batched.time, single.time)
    for name in single.record._fields:
        a, b = getattr(single.record, name), getattr(batched.record, name)
        finite = np.abs(a[np.isfinite(a)]) if np.size(a) else np.zeros(0)
        scale = float(finite.max()) if finite.size else 1.0
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * scale, err_msg=name)
    np.testing.assert_allclose(batched.static_rail, single.static_rail, rtol=1e-12)
    for name, value in single.summaries().items():
        np.testing.assert_allclose(batched.summaries()[name], value, rtol=1e-12, err_msg=name)


@pytest.mark.parametrize("integrator,options", [("newmark", {}),
                                                ("hht", dict(probes=[30.0, 41.3],
                                                             record_every=3))])
def test_windowed_batch__every_run_equals_its_single_windowed_run(integrator, options):
    """Realisations sharing the step matrix and the window march through the batched kernel
    segment by segment; run 1 diverges (a 2 m bump) and stops alone, the others go on."""
    length = run_length(CAR, 4.0, 2.0)
    setup = prepare(TRACK, CAR, SPEED, **BATCH_CASE)
    profiles = [_profile(length, seed) for seed in (1, 2, 3)]
    profiles[1] = irregularity.sinusoid(2.0, 0.2, length, dx=0.01, start=setup.window[0] - 1.0,
                                        extent=2.0)
    batch = simulate_batch(TRACK, CAR, SPEED, irregularities=profiles, integrator=integrator,
                           **BATCH_CASE, **options)
    singles = [simulate(TRACK, CAR, SPEED, irregularity=profile, integrator=integrator,
                        **BATCH_CASE, **options) for profile in profiles]
    assert [s.ok for s in singles] == [True, False, True]
    assert singles[1].status == integrate.DIVERGED
    plan = singles[0].window_plan
    assert plan.length < setup.track.total_length - plan.bay     # the window really moves
    assert setup.n_steps > 20 * plan.segment_steps
    for single, batched in zip(singles, batch):
        assert batched.window_plan == single.window_plan
        _assert_same_run(single, batched)
        np.testing.assert_allclose(batched.to_xarray().pad_force.values,
                                   single.to_xarray().pad_force.values, rtol=1e-12)
    # the runs really differ (a batch that copied one run into all would pass the above)
    assert not np.allclose(batch[0].record.contact_force, batch[2].record.contact_force)


def test_windowed_batch__contact_newton_failures_stop_alone():
    """Few Newton iterations: the smooth run converges, the rough ones fail at different
    steps (in different segments); the last segments march one run alone."""
    length = run_length(CAR, 4.0, 2.0)

    def setup(amplitude, start):
        profile = (irregularity.sinusoid(amplitude, 0.5, length, dx=0.01, start=start,
                                         extent=2.0) if amplitude else None)
        return dataclasses.replace(prepare(TRACK, CAR, SPEED, irregularity=profile,
                                           **BATCH_CASE), max_iter=4)

    x0 = prepare(TRACK, CAR, SPEED, **BATCH_CASE).window[0]
    setups = [setup(1e-2, x0 - 4.0), setup(0.0, 0.0), setup(1e-3, x0 + 1.0)]
    singles = [march([s])[0] for s in setups]
    assert [s.status for s in singles] == [integrate.NEWTON_FAILED, integrate.OK,
                                           integrate.NEWTON_FAILED]
    segment = singles[1].window_plan.segment_steps * DT
    assert abs(singles[0].time.max() - singles[2].time.max()) > segment
    for single, batched in zip(singles, march(setups, batched=True)):
        _assert_same_run(single, batched)


def test_windowed_batch__refuses_runs_with_different_windows():
    length = run_length(CAR, 4.0, 2.0)
    options = dict(BATCH_CASE, irregularity=_profile(length))
    setups = [prepare(TRACK, CAR, SPEED, **options),
              prepare(TRACK, CAR, SPEED, **dict(options, moving_window=0.05))]
    with pytest.raises(ValueError, match="moving_window differs between the runs of a batch"):
        march(setups, batched=True)


def test_window_as_long_as_the_track__is_the_full_track_run():
    """A short track: the planned window covers it all and the run is the plain kernel's."""
    options = dict(irregularity=_profile(run_length(CAR, 4.0, 2.0, 3.0)), dt=DT,
                   evaluation_length=4.0, run_in=2.0, boundary=3.0)
    full = simulate(TRACK, CAR, SPEED, **options)
    windowed = simulate(TRACK, CAR, SPEED, moving_window="auto", **options)
    assert windowed.window_plan.length >= full.setup.track.total_length
    np.testing.assert_array_equal(windowed.record.contact_force, full.record.contact_force)
    assert assemble(windowed.setup.track).n_dof == full.setup.model.n_dof


# --- the study key ----------------------------------------------------------------------------

def _study(tmp_path, model_lines):
    from railsweep.pipeline.study import load_study
    text = (Path(__file__).resolve().parents[1] / "studies" / "quick.toml").read_text()
    text = text.replace("boundary = 5.0             # m\n",
                        "boundary = 5.0             # m\n" + model_lines + "\n")
    path = tmp_path / "study.toml"
    path.write_text(text.replace('store = "../results/quick.zarr"',
                                 f'store = "{tmp_path / "out.zarr"}"'))
    return load_study(path)


@pytest.mark.parametrize("value,expected", [('"auto"', "auto"), ("1e-4", 1e-4)])
def test_study_moving_window__reaches_simulate(tmp_path, value, expected):
    from railsweep.pipeline.build import build
    from railsweep.pipeline.spec import RunPoint
    study = _study(tmp_path, f"moving_window = {value}")
    assert study.model.moving_window == expected
    inputs = build(study, RunPoint(speed_kmh=300.0, stiffness_ratio=1.0, psd="none"))
    assert inputs.kwargs["moving_window"] == expected
    # the window is not part of the hash of a study without it
    plain = _study(tmp_path, "")
    assert "moving_window" not in json.loads(plain.to_json())["model"]
    assert plain.hash != study.hash


@pytest.mark.parametrize("value,message", [
    ('"on"', "model.moving_window: 'on' is not 'auto', 'off' or a tolerance"),
    ("0.5", "model.moving_window: 0.5 is outside"),
])
def test_study_bad_moving_window__refused_in_one_line(tmp_path, value, message):
    from railsweep.pipeline.study import StudyError
    with pytest.raises(StudyError, match=message):
        _study(tmp_path, f"moving_window = {value}")


def test_study_without_moving_window__takes_it_on_a_uniform_track_only(tmp_path):
    # omitted: "auto" where its error bound holds (a uniform track, no wheel flat), the whole
    # track with a hanging sleeper or a wheel flat, and "off" the whole track; the run's
    # header says which
    from railsweep.pipeline.build import build
    from railsweep.pipeline.execute.labels import header_lines
    from railsweep.pipeline.spec import RunPoint
    point = RunPoint(speed_kmh=300.0, stiffness_ratio=1.0, psd="none")
    plain = _study(tmp_path, "")
    assert plain.model.moving_window is None
    assert build(plain, point).kwargs["moving_window"] == "auto"
    assert "moving track window, tolerance 0.001 (the default" in header_lines(plain)[-1]
    off = _study(tmp_path, 'moving_window = "off"')
    assert "moving_window" not in build(off, point).kwargs
    assert header_lines(off)[-1] == 'track: the whole track every step ([model] moving_window = "off")'
    hanging = _study(tmp_path, "[model.irregularity.hanging_sleepers]\nposition_m = 5.0")
    assert "moving_window" not in build(hanging, point).kwargs
    assert "no moving window: track.ballast_stiffness varies" in header_lines(hanging)[-1]
    flat = _study(tmp_path, '[model.wheel_flat]\nwheel = 0\nlength_m = 0.04\nkind = "chord"')
    assert "moving_window" not in build(flat, point).kwargs


def test_simulate_batch__takes_the_window_on_a_uniform_track_and_the_whole_track_else():
    # not given: "auto" on the uniform 140 m standard track (each run the single windowed run),
    # the whole track on a track with a hanging sleeper
    options = dict(dt=DT, start=40.0, travel=2.0, window=(40.0, 42.0))
    track = TRACK.sized_for(run_length(CAR) + 10.0)
    profiles = [_profile(track.total_length, seed=s) for s in (1, 2)]
    batch = simulate_batch(track, CAR, SPEED, irregularities=profiles, **options)
    for profile, result in zip(profiles, batch):
        assert result.window_plan is not None
        single = simulate(track, CAR, SPEED, irregularity=profile, moving_window="auto", **options)
        np.testing.assert_array_equal(result.record.contact_force, single.record.contact_force)
    hanging = irregularity.hanging_sleeper(track, [60], 0.0)
    batch = simulate_batch(hanging, CAR, SPEED, irregularities=profiles, **options)
    assert all(r.window_plan is None for r in batch)


# --- the pipeline ---------------------------------------------------------------------------

def test_windowed_study__batches_take_the_batched_path(module_write_study, tiny_study_text,
                                                       monkeypatch):
    """A study with ``moving_window``: the realisations of a cell run through the batched
    kernel on the moving window (at 160 km/h a 18.6 m window on a 29.4 m track; at 320 km/h
    the window covers the track and the batch is the full-track one), and every run's stored
    values equal the single-run path's."""
    from railsweep.kernels import batched
    from railsweep.pipeline.execute import run as pipeline_run
    from railsweep.pipeline import store
    from railsweep.pipeline.space import RunSpace
    from railsweep.pipeline.study import load_study
    text = tiny_study_text.replace("evaluation_length = 5.0", "evaluation_length = 20.0\n"
                              "moving_window = 0.1").replace("realisations = 8",
                                                             "realisations = 4")
    study = load_study(module_write_study("windowed_cells", text, batch_size=8))
    space = RunSpace(study)
    points = [space.point(index) for index in space.batch_indices(0)]
    assert len({pipeline_run._cell_key(p) for p in points}) == 2    # 2 cells of 4 runs
    full_dofs = set()
    for point in points:
        track, vehicle, kwargs = pipeline_run.build(study, point)
        full_dofs.add(prepare(track, vehicle, **kwargs).model.n_dof)
    calls = []
    original = batched.run_smw_batch

    def counting(*args):
        calls.append(args[10].shape)          # u_t (n_dofs, R)
        return original(*args)

    monkeypatch.setattr(batched, "run_smw_batch", counting)
    grouped = pipeline_run.run_points(study, points, {}, store.history_time(study))
    assert calls and min(shape[1] for shape in calls) == 4
    # the 160 km/h cell marched on a window shorter than the track, segment by segment
    assert sum(shape[0] < min(full_dofs) for shape in calls) > 10
    for point, outcome in zip(points, grouped):
        single = pipeline_run.run_point(study, point, {}, store.history_time(study))
        assert outcome.status == single.status == 0, (outcome.message, single.message)
        assert outcome.values.keys() == single.values.keys()
        for name, value in single.values.items():
            np.testing.assert_array_equal(outcome.values[name], value, err_msg=name)


def test_windowed_batch_without_support_histories__keeps_every_summary_and_other_record():
    from test_batched import _assert_same_but_support_histories
    length = run_length(CAR, 4.0, 2.0)
    setups = [prepare(TRACK, CAR, SPEED, irregularity=_profile(length, seed), **BATCH_CASE)
              for seed in (1, 2)]
    full = march(setups, batched=True)
    lean = march(setups, batched=True, support_histories=False)
    assert full[0].window_plan.length < setups[0].track.total_length - full[0].window_plan.bay
    for a, b in zip(full, lean):
        assert a.ok
        _assert_same_but_support_histories(a, b)
