"""The lateral run's summaries (kernels/lateral_summaries.py) against closed forms: the 20 Hz low
pass keeps a constant, the 2 m sliding mean of a constant is that constant and of a sine of
wavelength 2 m is zero, Prud'homme's ratio is the force over alpha (10 kN + P0/3), and only the
steps in the window count; the estimated maxima (the 0.15 % and 99.85 % values of the 2 m
means sampled every 0.5 m, the larger magnitude) of a constant are that constant, of a ramp the
ramp at 99.85 % of the wheel's stretch in the window, of a sine plus constant numpy's
percentiles of the discrete 2 m mean written out here, of a negative signal its 0.15 % value;
Q's 99.85 % value over every step; the one low pass of the vertical and lateral summaries."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy import signal

from railsweep.kernels import lateral_summaries as ls
from railsweep.kernels import lateral_vehicles as lv
from railsweep.kernels.lateral_run import LateralResult


def _result(lateral_force, vertical_force, speed=50.0, dt=1e-3, x0=0.0, vehicle=None):
    """A LateralResult with the given Y and Q histories (time, wheel) and the vehicle at rest."""
    vehicle = lv.lateral_vehicle("bogie", 0.2) if vehicle is None else vehicle
    n_steps, n_wheels = np.shape(lateral_force)
    time = np.arange(n_steps) * dt
    wheel_x = x0 - np.repeat(vehicle.wheelset_offsets, 2)[None, :] + speed * time[:, None]
    force = np.zeros((n_steps, n_wheels, 2))
    force[:, :, 0] = -np.asarray(lateral_force, float)     # P_y = -Y
    state = np.zeros((n_steps, 3, vehicle.n_dof))
    return LateralResult(vehicle, 0, time, wheel_x, force, np.zeros((n_steps, n_wheels)), state,
                         np.asarray(vertical_force, float), np.zeros((n_steps, n_wheels)))


def test_constant_forces__give_their_own_values_and_prudhommes_ratio():
    n, wheels = 4000, 4
    y = np.tile([3e3, -1e3, 2e3, 5e2], (n, 1))
    q = np.full((n, wheels), 50e3)
    loads = np.full(wheels, 54e3)
    out = ls.lateral_summaries(_result(y, q), (30.0, 150.0), loads)
    np.testing.assert_allclose(out["max_lateral_force"], np.abs(y[0]), rtol=1e-12)
    np.testing.assert_allclose(out["max_derailment_quotient"], np.abs(y[0]) / 50e3, rtol=1e-9)
    shifting = np.abs(y[0, 0::2] + y[0, 1::2])
    np.testing.assert_allclose(out["max_track_shifting_force"], shifting, rtol=1e-9)
    axle = 2 * 54e3
    np.testing.assert_allclose(out["track_shifting_force_ratio"],
                               shifting / (1.0 * (10e3 + axle / 3.0)), rtol=1e-9)
    # the 99.85 % value of a constant is the constant; Prud'homme with Q0 the wheel load:
    # alpha (10 kN + 2 Q0 / 3)
    np.testing.assert_allclose(out["derailment_quotient_p9985"], np.abs(y[0]) / 50e3, rtol=1e-9)
    np.testing.assert_allclose(out["vertical_force_p9985"], 50e3, rtol=1e-9)
    np.testing.assert_allclose(out["track_shifting_force_p9985"], shifting, rtol=1e-9)
    np.testing.assert_allclose(out["track_shifting_force_ratio_p9985"],
                               shifting / (10e3 + 2 * 54e3 / 3.0), rtol=1e-9)
    assert np.all(out["max_wheelset_lateral"] == 0.0)
    assert np.all(out["max_body_lateral_acceleration"] == 0.0)


def test_sine_of_the_sliding_window_length__averages_to_zero_below_the_cutoff():
    # Y/Q = 0.1 sin(2 pi x / 2 m) at 10 m/s: 5 Hz, passed by the 20 Hz low pass, averaged to
    # zero over exactly one wavelength; the raw |Y| keeps its amplitude
    speed, dt, n = 10.0, 1e-3, 6000
    x = speed * np.arange(n) * dt
    ratio = 0.1 * np.sin(2 * np.pi * x / 2.0)
    q = np.full((n, 4), 40e3)
    y = ratio[:, None] * q
    out = ls.lateral_summaries(_result(y, q, speed=speed, dt=dt, x0=0.0), (10.0, 50.0),
                               np.full(4, 40e3))
    assert np.all(out["max_derailment_quotient"] < 1e-3)
    np.testing.assert_allclose(out["max_lateral_force"], 0.1 * 40e3, rtol=1e-4)


def test_a_spike_outside_the_window__is_not_counted_and_an_unloaded_wheel_gives_zero():
    n = 4000
    y = np.zeros((n, 4))
    q = np.full((n, 4), 50e3)
    y[100, 0] = 1e5                       # at x = 5 m: before the window
    q[:, 3] = 0.0                         # wheel 3 never loaded: Y/Q taken as 0 (Y = 0 there)
    out = ls.lateral_summaries(_result(y, q), (30.0, 150.0), np.full(4, 50e3))
    assert np.all(out["max_lateral_force"] == 0.0)
    assert out["max_derailment_quotient"][3] == 0.0


def test_failed_lateral_run__gives_nan():
    result = _result(np.zeros((100, 4)), np.full((100, 4), 5e4))
    failed = SimpleNamespace(**{**result.__dict__, "status": 1, "ok": False})
    out = ls.lateral_summaries(failed, (0.0, 1.0), np.full(4, 5e4))
    assert all(np.all(np.isnan(v)) for v in out.values())


@pytest.mark.parametrize("name, wheelsets, bodies", [("wheelset", 1, 0), ("bogie", 2, 1),
                                                      ("benchmark_car", 4, 3)])
def test_lateral_vehicle_by_name__has_its_wheelsets_and_bodies(name, wheelsets, bodies):
    vehicle = lv.lateral_vehicle(name, 0.2)
    out = ls.lateral_summaries(_result(np.zeros((50, 2 * wheelsets)), np.full((50, 2 * wheelsets), 5e4),
                                       vehicle=vehicle, x0=30.0), (0.0, 100.0), np.full(2 * wheelsets, 5e4))
    assert out["max_track_shifting_force"].shape == (wheelsets,)
    assert out["max_body_lateral_acceleration"].shape == (bodies,)


# --- the 99.85 % values -----------------------------------------------------------------------

SPEED, DT, STEPS = 10.0, 1e-3, 8000       # 0.01 m apart: the 2 m mean holds 200 samples
WINDOW = (20.0, 50.0)                     # far from both ends of the 80 m run (filter edges)


def _inside_steps(wheel: int, vehicle=None) -> np.ndarray:
    """The steps at which the wheel is in WINDOW, from its position written out here."""
    vehicle = lv.lateral_vehicle("bogie", 0.2) if vehicle is None else vehicle
    offset = np.repeat(vehicle.wheelset_offsets, 2)[wheel]
    x = -offset + SPEED * np.arange(STEPS) * DT
    return np.flatnonzero((x >= WINDOW[0]) & (x <= WINDOW[1]))


def _two_metre_mean_in_the_test(values) -> np.ndarray:
    """A history sampled every DT at SPEED through scipy's 4th-order Butterworth at 20 Hz
    forward and backward, then the mean of the 200 samples i - 99 ... i + 100 (2 m) at i."""
    sos = signal.butter(4, 20.0, fs=1.0 / DT, output="sos")
    filtered = signal.sosfiltfilt(sos, values, padlen=27)
    means = np.full(STEPS, np.nan)
    means[99:99 + STEPS - 199] = np.convolve(filtered, np.ones(200) / 200, mode="valid")
    return means


def _percentile_of_sorted_ramp(first: float, last: float) -> float:
    """numpy's linear 99.85 % of n evenly spaced values first ... last: at h = 0.9985 (n - 1)
    of the n - 1 equal gaps, i.e. first + 0.9985 (last - first)."""
    return first + 0.9985 * (last - first)


GRID = np.arange(40, 101) * 0.5           # the 0.5 m sampling positions inside WINDOW [m]


def _offset(wheel: int) -> float:
    return np.repeat(lv.lateral_vehicle("bogie", 0.2).wheelset_offsets, 2)[wheel]


def _estimated_maximum_in_the_test(means, wheel: int) -> float:
    """max(|F1|, |F2|) of the 2 m means (every step) at the GRID positions of the wheel, linear
    between its steps, F1 and F2 numpy's linear 0.15 % and 99.85 % values."""
    x = -_offset(wheel) + SPEED * np.arange(STEPS) * DT
    samples = np.interp(GRID, x, means)
    return max(abs(np.percentile(samples, 0.15)), abs(np.percentile(samples, 99.85)))


def test_ramp__estimated_maximum_is_the_ramp_at_99_85_percent_of_the_wheels_stretch():
    # Y/Q = s t: the zero-phase low pass passes a ramp unchanged away from the run's ends (its
    # symmetric impulse response sums to 1) and the centred mean of 200 samples is the ramp half
    # a step later, s (t + dt / 2), a straight line in the wheel's position: its values every
    # 0.5 m from 20 to 50 m are evenly spaced, so F2 = s (t(20 m) + dt / 2 + 0.9985 (30 m / v))
    # and |F1| < F2; sum Y of two equal ramps is twice that in force; Q = q0 + r t low-passed
    # (no mean, every step) gives q0 + r (t_i0 + 0.9985 (t_i1 - t_i0)) over its steps
    time = np.arange(STEPS) * DT
    slope, q0, rate = 0.02, 40e3, 1e3
    q = np.repeat((q0 + rate * time)[:, None], 4, axis=1)
    y = slope * time[:, None] * q                   # Y/Q = s t exactly
    out = ls.lateral_summaries(_result(y, q, speed=SPEED, dt=DT), WINDOW, np.full(4, 40e3))
    for wheel in range(4):
        start = (WINDOW[0] + _offset(wheel)) / SPEED
        expected = slope * (start + DT / 2 + 0.9985 * (WINDOW[1] - WINDOW[0]) / SPEED)
        assert out["derailment_quotient_p9985"][wheel] == pytest.approx(expected, rel=1e-9)
        steps = _inside_steps(wheel)
        assert np.all(np.diff(steps) == 1)
        t0, t1 = time[steps[0]], time[steps[-1]]
        assert out["vertical_force_p9985"][wheel] == pytest.approx(
            q0 + rate * _percentile_of_sorted_ramp(t0, t1), rel=1e-9)
    # sum Y of a wheelset: Y_left + Y_right = 2 s t Q, its own low pass and 2 m mean: not a ramp
    # (Q varies), so checked against the same computed in the test
    means = _two_metre_mean_in_the_test(2 * y[:, 0])
    for wheelset in range(2):
        expected = _estimated_maximum_in_the_test(means, 2 * wheelset)
        assert out["track_shifting_force_p9985"][wheelset] == pytest.approx(expected, rel=1e-12)
        assert out["track_shifting_force_ratio_p9985"][wheelset] == pytest.approx(
            expected / (10e3 + 2 * 40e3 / 3.0), rel=1e-12)


def test_sine_plus_constant__estimated_maximum_of_its_samples_every_half_metre():
    # Y/Q = c + a sin(w t), 2 Hz (5 m wavelength at 10 m/s): the low pass keeps it to
    # 1 / (1 + (2/20)^8) = 1 - 1e-8, and the mean of the 200 samples i - 99 ... i + 100 is
    # c + a D sin(w (t_i + dt/2)), D = sin(200 w dt / 2) / (200 sin(w dt / 2)) (Dirichlet kernel);
    # sampled every 0.5 m (ten samples a wavelength) its F2 lies below the crest c + a D
    time = np.arange(STEPS) * DT
    c, a, omega = 0.3, 0.1, 2 * np.pi * 2.0
    q = np.full((STEPS, 4), 60e3)
    ratio = c + a * np.sin(omega * time)
    y = ratio[:, None] * q
    out = ls.lateral_summaries(_result(y, q, speed=SPEED, dt=DT), WINDOW, np.full(4, 60e3))
    gain = np.sin(200 * omega * DT / 2) / (200 * np.sin(omega * DT / 2))
    means = _two_metre_mean_in_the_test(ratio)
    for wheel in range(4):
        stored = out["derailment_quotient_p9985"][wheel]
        assert stored == pytest.approx(_estimated_maximum_in_the_test(means, wheel), rel=1e-12)
        at = (GRID + _offset(wheel)) / SPEED
        closed = c + a * gain * np.sin(omega * (at + DT / 2))
        assert stored == pytest.approx(np.percentile(closed, 99.85), rel=1e-7)
        assert np.percentile(closed, 99.85) > abs(np.percentile(closed, 0.15))
        assert c + a * gain * 0.9 < stored < out["max_derailment_quotient"][wheel] < c + a * gain


def test_signed_tails__the_larger_magnitude_of_f1_and_f2_is_stored():
    # Y/Q = -0.2 + 0.05 sin(w t): all samples negative, F1 = 0.15 % the deeper one; stored |F1|
    time = np.arange(STEPS) * DT
    omega = 2 * np.pi * 2.0
    q = np.full((STEPS, 4), 60e3)
    ratio = -0.2 + 0.05 * np.sin(omega * time)
    out = ls.lateral_summaries(_result(ratio[:, None] * q, q, speed=SPEED, dt=DT), WINDOW,
                               np.full(4, 60e3))
    means = _two_metre_mean_in_the_test(ratio)
    for wheel in range(4):
        x = -_offset(wheel) + SPEED * time
        samples = np.interp(GRID, x, means)
        assert out["derailment_quotient_p9985"][wheel] == pytest.approx(
            -np.percentile(samples, 0.15), rel=1e-12)
        assert -np.percentile(samples, 0.15) > 0.2


def test_estimated_maximum__counts_only_the_samples_in_the_window():
    # |Y/Q| 0.5 over 1 m just before the window, 0.05 elsewhere: the 2 m means at the window's
    # first two 0.5 m samples (20 and 20.5 m, of its 61) reach into it, so the leading wheel's
    # estimated maximum is well above 0.05; the same block 7 m before the window (its low-pass
    # ringing decayed to e^-33 there) leaves every wheel's values at 0.05
    time = np.arange(STEPS) * DT
    q = np.full((STEPS, 4), 50e3)
    for start, reaches in ((12.0, False), (19.0, True)):
        ratio = np.full(STEPS, 0.05)
        x = SPEED * time                              # the leading wheel's position
        ratio[(x >= start) & (x < start + 1.0)] = 0.5
        y = ratio[:, None] * q
        out = ls.lateral_summaries(_result(y, q, speed=SPEED, dt=DT), WINDOW, np.full(4, 50e3))
        if reaches:
            assert out["derailment_quotient_p9985"][0] > 0.1
        else:
            np.testing.assert_allclose(out["derailment_quotient_p9985"], 0.05, rtol=1e-9)


def test_one_low_pass__serves_the_vertical_and_the_lateral_summaries():
    from pathlib import Path

    from railsweep.kernels import filters, simulation
    values = np.random.default_rng(5).normal(size=(500, 3))
    sos = signal.butter(4, 20.0, fs=1e3, output="sos")
    # scipy.signal's filter within rounding (tests/test_filters.py derives the bound)
    np.testing.assert_allclose(ls.lowpass(values, 1e-3),
                               signal.sosfiltfilt(sos, values, axis=0, padlen=27),
                               rtol=0, atol=1e-12 * np.abs(values).max())
    np.testing.assert_array_equal(ls.lowpass(values, 1e-3),
                                  filters.butterworth_lowpass(values, 1e-3, 20.0))
    setup = SimpleNamespace(dt=1e-3, lowpass_cutoff=20.0)
    np.testing.assert_array_equal(simulation._lowpass(SimpleNamespace(setup=setup), values),
                                  ls.lowpass(values, 1e-3))
    assert np.array_equal(ls.lowpass(values, 1e-3, cutoff=600.0), values)   # above Nyquist
    kernels = Path(filters.__file__).parent
    assert [p.name for p in sorted(kernels.glob("*.py"))
            if "zero_phase(" in p.read_text() or "sosfiltfilt(" in p.read_text()] == ["filters.py"]


def test_wheelset_yaw_and_rail_lateral_displacement__are_the_peaks_inside_the_window():
    # yaw of wheelset k: a ramp psi = k * 1e-4 * t inside the window plus a spike outside it;
    # rail displacement of wheel j: a constant (j + 1) * 1e-5 m, a larger spike outside
    n, wheels = 3000, 4
    result = _result(np.zeros((n, wheels)), np.full((n, wheels), 50e3))
    vehicle = result.vehicle
    window = (30.0, 120.0)
    inside = (result.wheel_x >= window[0]) & (result.wheel_x <= window[1])
    yaw_dofs = vehicle.wheelset_dofs[:, 1]
    for k, dof in enumerate(yaw_dofs):
        result.vehicle_state[:, 0, dof] = -(k + 1) * 1e-4 * result.time
    result.rail_displacement[:] = (np.arange(wheels) + 1) * 1e-5
    outside = np.flatnonzero(~inside[:, 0])[0]
    result.vehicle_state[outside, 0, yaw_dofs] = 1.0
    result.rail_displacement[outside, 0] = 1.0
    out = ls.lateral_summaries(result, window, np.full(wheels, 54e3))
    last_inside = [np.flatnonzero(inside[:, 2 * k])[-1] for k in range(len(yaw_dofs))]
    np.testing.assert_allclose(out["max_wheelset_yaw"], [(k + 1) * 1e-4 * result.time[i]
                                                         for k, i in enumerate(last_inside)], rtol=1e-12)
    np.testing.assert_allclose(out["max_rail_lateral_displacement"], (np.arange(wheels) + 1) * 1e-5,
                               rtol=1e-12)


def _with_body_acceleration(result, acceleration):
    """``result`` with the bogie frame's (the bogie vehicle's one lateral frame DOF) lateral
    acceleration history set."""
    frame = [d for d in range(result.vehicle.n_dof) if result.vehicle.dof_kinds[d] == "lateral"
             and d not in set(result.vehicle.wheelset_dofs[:, 0].tolist())]
    assert len(frame) == 1
    result.vehicle_state[:, 2, frame[0]] = acceleration
    return result


def _steps_with_a_wheel_in_the_window() -> np.ndarray:
    return np.union1d(_inside_steps(0), _inside_steps(3))


def _tapered(values, time):
    """values faded in over the record's first second and out over its last (sin^2): the band's
    0.4 Hz edge rings for seconds after an abrupt start or end (its least damped pole decays at
    2 pi 0.4 sin(pi / 8) = 0.96 1/s), which the fades avoid."""
    end = time[-1]
    fade = np.minimum(np.where(time < 1.0, np.sin(np.pi * time / 2) ** 2, 1.0),
                      np.where(time > end - 1.0, np.sin(np.pi * (end - time) / 2) ** 2, 1.0))
    return values * fade


def test_body_acceleration_at_the_band_centre__keeps_its_rms_and_percentiles():
    # 2 Hz is the centre sqrt(0.4 * 10) of the 0.4-10 Hz band: an analog Butterworth band pass
    # has |H|^2 = 1 / (1 + eps^8), eps = (f^2 - f_l f_u) / (f (f_u - f_l)) = 0 there (the
    # bilinear map at 1 kHz moves it by ~1e-5), so A sin(w t) passes: its r.m.s. and the larger
    # of |F1|, |F2| are those of the sampled sine over the steps with a wheel in the window
    # (within 1e-4 and 1e-3: what is left of the fades' transients there)
    time = np.arange(STEPS) * DT
    acceleration = _tapered(0.4 * np.sin(2 * np.pi * 2.0 * time), time)
    q = np.full((STEPS, 4), 60e3)
    result = _with_body_acceleration(_result(np.zeros((STEPS, 4)), q, speed=SPEED, dt=DT), acceleration)
    out = ls.lateral_summaries(result, WINDOW, np.full(4, 60e3))
    steps = _steps_with_a_wheel_in_the_window()
    assert np.all(np.diff(steps) == 1) and time[steps[0]] > 1.0 and time[steps[-1]] < time[-1] - 1.0
    sampled = acceleration[steps]
    assert out["body_lateral_acceleration_rms"][0] == pytest.approx(np.sqrt(np.mean(sampled**2)), rel=1e-4)
    expected = max(abs(np.percentile(sampled, 0.15)), abs(np.percentile(sampled, 99.85)))
    assert out["body_lateral_acceleration_p9985"][0] == pytest.approx(expected, rel=1e-3)
    assert out["max_body_lateral_acceleration"][0] == pytest.approx(np.abs(sampled).max(), rel=1e-12)


def test_body_acceleration_above_the_band__is_attenuated_by_the_butterworth_gain():
    # 30 Hz: eps = (900 - 4) / (30 * 9.6) = 3.11, |H|^2 = 1 / (1 + eps^8) = 1.1e-4: the r.m.s.
    # is that fraction of the sine's (within 10 %: the fades spread the sine over +/- 1 Hz, where
    # the gain differs by up to a third)
    time = np.arange(STEPS) * DT
    eps = (30.0**2 - 0.4 * 10.0) / (30.0 * (10.0 - 0.4))
    gain = 1.0 / (1.0 + eps**8)
    acceleration = _tapered(0.4 * np.sin(2 * np.pi * 30.0 * time), time)
    q = np.full((STEPS, 4), 60e3)
    result = _with_body_acceleration(_result(np.zeros((STEPS, 4)), q, speed=SPEED, dt=DT), acceleration)
    out = ls.lateral_summaries(result, WINDOW, np.full(4, 60e3))
    sampled = acceleration[_steps_with_a_wheel_in_the_window()]
    assert out["body_lateral_acceleration_rms"][0] == pytest.approx(gain * np.sqrt(np.mean(sampled**2)),
                                                                    rel=0.1)
    assert out["max_body_lateral_acceleration"][0] == pytest.approx(np.abs(sampled).max(), rel=1e-12)


def test_instability_criterion__a_sine_at_f0_has_its_rms_and_halves_prudhommes_limit():
    # sum Y = A sin(2 pi f0 t) on the leading wheelset (left wheel), 0 on the trailing one: the
    # band f0 +/- 2 Hz passes it (zero phase, a gain at f0 within 0.2 % of 1), so each 100 m
    # stretch has the sine's own r.m.s. over its steps (A / sqrt(2) over whole periods), and the
    # ratio is that over alpha (10 kN + P0 / 3) / 2
    vehicle = lv.lateral_vehicle("bogie", 0.2)
    speed, dt, n = 50.0, 1e-3, 8000
    loads = np.full(vehicle.n_wheels, 54e3)
    f0 = ls.hunting_frequency(vehicle, 2 * 54e3, speed)
    assert 1.0 < f0 < 20.0
    t = np.arange(n) * dt
    y = np.zeros((n, vehicle.n_wheels))
    amplitude = 12e3
    y[:, 0] = amplitude * np.sin(2 * np.pi * f0 * t)
    out = ls.lateral_summaries(_result(y, np.full(y.shape, 54e3), speed=speed, dt=dt), (60.0, 340.0), loads)
    rms = out["track_shifting_force_rms"]
    # the r.m.s. of the unfiltered sine over each 100 m stretch's steps (whole and part periods)
    x = _result(y, np.full(y.shape, 54e3), speed=speed, dt=dt).wheel_x[:, 0]
    stretches = [np.sqrt(np.mean(y[(x >= s) & (x < s + 100.0), 0] ** 2)) for s in np.arange(60.0, 241.0, 10.0)]
    assert rms[0] == pytest.approx(max(stretches), rel=2e-3)
    assert max(stretches) == pytest.approx(amplitude / np.sqrt(2), rel=0.02)
    assert rms[1] == 0.0
    limit = 10e3 + 2 * 54e3 / 3.0
    np.testing.assert_allclose(out["track_shifting_force_rms_ratio"], rms / (limit / 2), rtol=1e-12)


def test_instability_criterion__needs_100_m_and_keeps_the_largest_stretch():
    # a window of 99 m has no 100 m stretch; a burst in one stretch gives that stretch's r.m.s.
    values = np.zeros((3001, 1))
    x = np.linspace(0.0, 300.0, 3001)[:, None]
    assert np.isnan(ls.sliding_rms(values, x, (0.0, 99.0))[0])
    values[(x[:, 0] >= 150.0) & (x[:, 0] < 160.0)] = 2.0
    # the stretches [s, s + 100) that hold all of [150, 160): r.m.s. 2 sqrt(10 / 100)
    assert ls.sliding_rms(values, x, (0.0, 300.0))[0] == pytest.approx(2.0 * np.sqrt(100 / 1000), rel=1e-9)


def test_hunting_frequency__at_the_critical_speed_is_the_stability_searchs():
    from railsweep.kernels import lateral_stability as st
    vehicle = lv.lateral_vehicle("bogie", 0.2)
    axle_load = 2 * 54e3
    critical, frequency = st.rigid_critical_speed(vehicle, axle_load, 5.0, 300.0)
    assert ls.hunting_frequency(vehicle, axle_load, critical) == pytest.approx(frequency, rel=1e-6)
