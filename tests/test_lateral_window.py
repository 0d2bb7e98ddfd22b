"""The lateral run's moving window (kernels/lateral_window.py) against the whole-track run, the
Winkler beam's closed forms and its own one-call kernel."""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from railsweep.kernels import irregularity as ir
from railsweep.kernels import lateral_run as lr
from railsweep.kernels import lateral_vehicles as lv
from railsweep.kernels import lateral_window as lw
from railsweep.kernels import presets
from railsweep.kernels.lateral_track import LateralTrack, lateral_rail_section

sys.path.insert(0, str(Path(__file__).parent))
import test_lateral_reference as ref  # noqa: E402


def _car_track(n_supports=300):
    track = presets.track("ballasted_uic60", n_supports=n_supports).replace(rails=2, sleeper_mass=320.0,
                                                                            sleeper_roll_inertia=180.0)
    return lr.lateral_track_like(track)


def _random_alignment(length, seed=3, dx=0.05):
    rng = np.random.default_rng(seed)
    values = np.convolve(rng.normal(0.0, 1e-3, int(length / dx)), np.ones(60) / 60, "same") * 6
    profile = ir.RailProfile(0.0, dx, values)
    return profile, profile


@pytest.mark.parametrize("table, alpha", [(False, 0.0), (True, 0.0), (False, -0.1)])
def test_segments_on_the_whole_track__are_the_one_call_run_bit_for_bit(table, alpha):
    # the state the kernel carries between segments (track and vehicle, flange contact set, the
    # wheels' last d_i and forces, HHT's last right-hand side) is all a step needs: cut
    # anywhere, the run is the same to the last bit
    vehicle = ref._bogie_vehicle()
    if table:
        vehicle = replace(vehicle, geometry=ref._hardening_table(vehicle.geometry))
    setup = lr.prepare_lateral(vehicle, ref._track(), ref.SPEED, ref.DT, ref.N_STEPS, ref.START, ref.WHEEL_LOAD,
                               rail_profiles=ref._sharp_alignment(20e-3),
                               friction_coefficient=0.15, alpha=alpha)
    one = lr._run_kernel([setup])
    steps = [0, 1, 7, 64, 65, 200, ref.N_STEPS]
    cut = lr.run_segments([setup], setup.model, steps, [0] * (len(steps) - 1))
    assert one[0][0] == cut[0][0] == lr.OK
    assert np.abs(one[4]).max() > 0.0     # the flanges touch: the contact set is carried too
    for a, b in zip(one[1:], cut[1:]):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("tolerance", [1e-3, 1e-4])
def test_window__follows_the_whole_track_run_within_its_tolerance(tolerance):
    # the tolerance bounds the error (module docstring): the wheels' Y and the wheelsets' lateral
    # displacement within tolerance of their peaks, the trailing wheel starting far enough from
    # the track's own rear end that the whole-track run does not feel it
    vehicle = lv.lateral_vehicle("benchmark_car", 0.15)
    args = (vehicle, _car_track(800), 60.0, 1e-4, 5000, 90.0, 70e3)
    full = lr.run_lateral(*args, rail_profiles=_random_alignment(480.0))
    window = lr.run_lateral(*args, rail_profiles=_random_alignment(480.0), moving_window=tolerance)
    assert full.ok and window.ok and full.window is None
    assert window.window.startswith("lateral moving window")
    plan = lw.plan_lateral_window(lr.prepare_lateral(*args), tolerance)
    assert plan.waves > plan.static_decay + plan.wake   # the rail's waves reach furthest
    assert plan.length < 0.4 * lr.prepare_lateral(*args).model.node_x[-1]
    peak = np.abs(full.lateral_force).max()
    assert peak > 1e3
    assert np.abs(window.lateral_force - full.lateral_force).max() <= tolerance * peak
    lateral = vehicle.wheelset_dofs[:, 0]
    y_full, y_window = full.vehicle_state[:, 0, lateral], window.vehicle_state[:, 0, lateral]
    assert np.abs(y_window - y_full).max() <= tolerance * np.abs(y_full).max()
    # before the window first moves, the two are the same run
    np.testing.assert_allclose(window.lateral_force[:100], full.lateral_force[:100], rtol=0, atol=1e-12 * peak)


def test_window_no_shorter_than_the_track__runs_the_whole_track():
    vehicle = lv.lateral_vehicle("benchmark_car", 0.15)
    args = (vehicle, _car_track(60), 60.0, 1e-4, 50, 30.0, 70e3)
    assert lw.plan_lateral_window(lr.prepare_lateral(*args), 1e-4) is None
    result = lr.run_lateral(*args, rail_profiles=_random_alignment(60.0), moving_window=1e-4)
    plain = lr.run_lateral(*args, rail_profiles=_random_alignment(60.0))
    assert result.window is None
    np.testing.assert_array_equal(result.contact_force, plain.contact_force)


def test_static_decay_on_a_winkler_foundation__is_hetenyis_envelope():
    # v(x) = P beta / (2 k) exp(-beta x) (cos beta x + sin beta x) [Hetenyi]: the last x where
    # |v| reaches tol of v(0), from the closed form on a fine grid; the FE reach is a node, so
    # within one element of it
    k, h = 40e6, 0.1
    track = LateralTrack(rail=presets.UIC60, beam="euler_bernoulli", foundation="winkler", winkler_stiffness=k,
                         winkler_damping=30e3, length=60.0, element_length=h)
    beta = (k / (4 * lateral_rail_section(track).bending_stiffness)) ** 0.25
    for tol in (1e-4, 1e-8):
        x = np.linspace(0.0, 60.0 / beta, 600001)
        shape = np.abs(np.exp(-beta * x) * (np.cos(beta * x) + np.sin(beta * x)))
        expected = x[shape > tol].max()
        assert lw.static_decay_length(track, h, tol) == pytest.approx(expected, abs=h)


def test_wake_decay_rate_on_a_winkler_foundation__is_the_closed_form():
    # Winkler: m s^2 + c s + k = 0, underdamped: -Re s = c / (2 m)
    track = LateralTrack(rail=presets.UIC60, foundation="winkler", winkler_stiffness=40e6, winkler_damping=30e3,
                         length=30.0)
    assert lw.wake_decay_rate(track) == pytest.approx(30e3 / (2 * presets.UIC60.mass_per_length), rel=1e-12)


def test_wave_decay_rate_of_a_timoshenko_rail_on_winkler__tends_to_the_shear_waves_closed_form(monkeypatch):
    # E I k^4 + (Z - m w^2)(1 + r k^2) = 0, Z = k_f + i w c: at high frequency the shear branch
    # k^2 ~ (m w^2 - k_f - i w c) / (kappa G A), so Im k -> c / (2 sqrt(m kappa G A)); the
    # bending branch decays as 1 / sqrt(r) (evanescent). The grid floor at the top frequency
    # gives the rate at that one frequency (the minimum over a band lies lower)
    monkeypatch.setattr(lw, "FREQUENCY_FLOOR", 1e6)
    c = 30e3
    track = LateralTrack(rail=presets.UIC60, foundation="winkler", winkler_stiffness=40e6, winkler_damping=c,
                         length=30.0)
    section = lateral_rail_section(track)
    limit = c / (2 * np.sqrt(section.mass_per_length * section.shear_stiffness))
    assert lw.wave_decay_rate(track, 1e6) == pytest.approx(limit, rel=1e-3)
    # Euler-Bernoulli: k^4 = (m w^2 - k_f - i w c) / E I, slowest at the top frequency of the band
    monkeypatch.setattr(lw, "FREQUENCY_FLOOR", 0.1)
    eb = replace(track, beam="euler_bernoulli")
    w = 2 * np.pi * 2000.0
    k = ((section.mass_per_length * w**2 - 40e6 - 1j * w * c) / section.bending_stiffness + 0j) ** 0.25
    assert lw.wave_decay_rate(eb, 2000.0) == pytest.approx(min(abs(k.imag), abs(k.real)), rel=1e-9)


def test_window__refuses_with_one_line_errors():
    vehicle = lv.lateral_vehicle("benchmark_car", 0.15)
    uneven = replace(_car_track(), pad_lateral_stiffness=np.linspace(20e6, 40e6, 300))
    args = (vehicle, uneven, 60.0, 1e-4, 50, 30.0, 70e3)
    with pytest.raises(ValueError, match=r"lateral_track.pad_lateral_stiffness varies along the track"):
        lr.run_lateral(*args, moving_window=1e-4)
    assert lw.window_refusal(uneven).startswith("lateral_track.pad_lateral_stiffness varies along the track")
    assert lw.window_refusal(_car_track()) == ""
    with pytest.raises(ValueError, match=r"moving_window needs solver='smw'"):
        lr.run_lateral(vehicle, _car_track(), 60.0, 1e-4, 50, 30.0, 70e3, moving_window=1e-4, solver="reference")
    with pytest.raises(ValueError, match=r"tolerance must be in \["):
        lr.run_lateral(vehicle, _car_track(), 60.0, 1e-4, 50, 30.0, 70e3, moving_window=0.5)
