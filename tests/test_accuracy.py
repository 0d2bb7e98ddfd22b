"""Mesh independence of the dynamic results (issue 11, section 1): a DAF or a sleeper-passing
amplitude must not depend on where a wheel sits inside an element.

The references are the physics itself (a steady moving load on a uniform foundation has DAF 1),
the sleeper-passing harmonic (v / a) against the element-passing one (v / h) of the same run,
and mesh-converged runs (16 elements per bay)."""

import numpy as np
import pytest

from railsweep.kernels import presets, simulate
from railsweep.kernels.contact import WheelFlat
from railsweep.kernels.track import Track

pytestmark = pytest.mark.slow


def _window_force(res, wheel=0):
    inside = res.wheel_in_window()[:, wheel]
    return res.time[inside], res.record.contact_force[: res.time.size][inside, wheel]


def _harmonic_amplitude(time, values, frequency):
    """Amplitude of the harmonic at ``frequency`` [Hz] over a whole number of its periods."""
    periods = int((time[-1] - time[0]) * frequency)
    keep = time <= time[0] + periods / frequency
    t, v = time[keep], values[keep] - values[keep].mean()
    return abs(np.trapezoid(v * np.exp(-2j * np.pi * frequency * t), t)) * 2 * frequency / periods


@pytest.mark.parametrize("beam", [
    "euler_bernoulli",
    # The static compliance under the wheel is now exact anywhere in an element (exact Winkler
    # element), so what remains is inertia: the shear kink of w under the wheel (slope jump
    # P / (kappa G A)) passes a node every h / v, and the nodal velocities jump there while the
    # clamped-element field that carries the kink between nodes has no mass in the model. The
    # rail's inertial reaction to the moving kink, rho A v^2 P / (kappa G A) (104 N here),
    # arrives as impulses at node crossings instead of steadily: a v / h harmonic (amplitude
    # 0.0042 of the wheel load at 555 Hz). It scales with 1 / (kappa G A) (x 0.1 with kappa x 10)
    # and only slowly with h: max |DAF-1| = 0.021 / 0.0124 / 0.0070 at 2 / 4 / 8 elements per
    # bay. Removing it needs the kinetic coupling of the clamped-element field to the nodes.
    pytest.param("timoshenko", marks=pytest.mark.xfail(strict=True, reason=(
        "max |DAF-1| = 0.0124 (0.066 before the exact point-load compliance, 0.013 before the "
        "exact Winkler element): the inertia of the moving shear kink is applied at node "
        "crossings (v/h harmonic), see the comment above"))),
])
def test_smooth_rail_on_uniform_winkler_foundation__full_car_daf_is_one(beam):
    track = Track(rail=presets.UIC60, beam=beam, foundation="winkler", winkler_stiffness=50e6,
                  winkler_damping=30e3)
    res = simulate(track, presets.vehicle("full_car_hs"), 300 / 3.6)
    assert res.ok
    ratio = res.record.contact_force[: res.time.size] / res.setup.vehicle.wheel_loads
    deviation = np.abs(ratio[res.wheel_in_window()] - 1).max()
    assert deviation <= 5e-3


def test_discrete_supports__element_passing_is_small_beside_sleeper_passing():
    speed = 300 / 3.6
    sleeper_passing = {}
    for elements_per_bay in (4, 8):
        track = presets.track("ballasted_uic60", elements_per_bay=elements_per_bay)
        res = simulate(track, presets.vehicle("quarter_bogie"), speed)
        assert res.ok
        t, force = _window_force(res)
        at_sleepers = _harmonic_amplitude(t, force, speed / track.sleeper_spacing)
        at_elements = _harmonic_amplitude(t, force, speed / track.element_length)
        assert at_elements <= 0.25 * at_sleepers, elements_per_bay
        sleeper_passing[elements_per_bay] = at_sleepers
    assert sleeper_passing[8] == pytest.approx(sleeper_passing[4], rel=0.02)


@pytest.mark.parametrize("contact", ["hertz", "adaptive"])
def test_wheel_flat_impact__does_not_depend_on_the_mesh(contact):
    flat = WheelFlat(wheel=0, length=0.05, position=5.0)
    daf = {}
    for elements_per_bay in (4, 16):
        track = presets.track("ballasted_uic60", elements_per_bay=elements_per_bay)
        res = simulate(track, presets.vehicle("quarter_bogie"), 100 / 3.6, contact=contact,
                       wheel_flats=[flat], evaluation_length=10.0, run_in=2.0)
        assert res.ok
        daf[elements_per_bay] = float(np.nanmax(res.summaries()["dynamic_amplification"]))
    assert daf[4] > 2.0                                  # a real impact is being checked
    assert daf[4] == pytest.approx(daf[16], rel=0.02)


@pytest.mark.xfail(strict=True, reason=(
    "rigid contact feels the nodal curvature jumps of the element interpolation directly: "
    "DAF 1.134 (4 per bay) vs 1.091 (16), 3.8 % (15.7 % before the clamped-element term)"))
def test_rigid_contact_on_smooth_track__does_not_depend_on_the_mesh():
    daf = {}
    for elements_per_bay in (4, 16):
        track = presets.track("ballasted_uic60", elements_per_bay=elements_per_bay)
        res = simulate(track, presets.vehicle("quarter_bogie"), 360 / 3.6, contact="rigid",
                       integrator="hht", evaluation_length=20.0)
        assert res.ok
        daf[elements_per_bay] = float(np.nanmax(res.summaries()["dynamic_amplification"]))
    assert daf[4] == pytest.approx(daf[16], rel=0.02)
