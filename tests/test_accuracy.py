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


# The static compliance under a wheel is exact anywhere in an element (exact Winkler element and
# its clamped-element Green's function); what a moving wheel adds is inertia. With a Timoshenko
# rail the field under the wheel carries the shear kink (slope jump P / (kappa G A)); its inertia
# reaches the nodes through the kinetic coupling of the clamped-element field moving with the
# wheel, and the foundation damping through its damping coupling (integrate.contact_force_weights),
# not as impulses at node crossings (without them max |DAF-1| was 0.0124 here, a v/h harmonic of
# 0.0042 of the wheel load; with the inertia alone 0.0043, a v/h harmonic of 5.4e-4).
@pytest.mark.parametrize("beam", ["euler_bernoulli", "timoshenko"])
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


# Rigid contact makes the wheel follow the rail deflection under it exactly, so every slope jump
# of the rail under the wheel's path is a velocity jump of the wheel, an impulse resolved only by
# dt. A Timoshenko rail has such jumps: physically over each support (the pad force is a point
# force: slope jump R / (kappa G A)), and in the mesh at every node (the IIE element's shear
# strain is constant per element). The Euler-Bernoulli (C1 Hermite) rail gives 1.0106 for every
# mesh and step below. Measured (quarter_bogie, HHT, 360 km/h, 20 m window), the two parts separate:
# - the mesh part is the phase of the node crossings inside a time step. With the default dt
#   (28.08 steps per element at 4 per bay) the DAF is 1.142 / 1.116 / 1.087 at 4 / 8 / 16 per
#   bay; with a whole number of steps per element (every crossing on a step) 1.082 (28 steps)
#   and 1.083 (56) at 4 per bay, 1.056 (7) and 1.061 (14) at 16 per bay; 28.5 steps per element
#   gives 1.147 (4 per bay) and 1.072 (16). At dt = 4.6875e-5 s (a whole number of steps per
#   element for every mesh): 1.071 / 1.057 / 1.053 / 1.043 / 1.039 at 4 / 8 / 16 / 32 / 64 per bay;
# - the physical part grows as dt falls at a fixed mesh (crossings on steps): 16 per bay 1.053
#   (8 steps per element), 1.056 (7), 1.061 (14), 1.069 (16); 32 per bay 1.043 (4), 1.064 (8):
#   the velocity jump over each support, which a point pad force makes, has no dt-converged
#   impulse under rigid contact (a pad of finite width would remove the kink).
# So even with every node crossing on a step the 4 vs 16 per bay spread is 2.5 % (1.082 vs
# 1.056 at 28 / 7 steps per element) and it depends on dt: the 2 % target has no converged
# answer to meet.
# Two remedies were tried and do not meet it (quarter_bogie, HHT, 360 km/h, 3 m window):
# - pads of finite width: the rail on 0.15 m wide pad patches (a Winkler foundation along the
#   track, k = k_pad / b over the pad's elements, the exact beam-on-foundation element, rigid
#   base) gives 1.167 / 1.119 / 1.092 at 4 / 8 / 16 per bay, while Hertz contact on the same
#   tracks at 300 km/h agrees to 0.13 % (peak 1.0450 vs 1.0463 at 4 / 16 per bay, v/h harmonic
#   1e-4 of the wheel load): without the support kinks the node crossings still make force
#   spikes under rigid contact (+3 to +9 % of the wheel load at each node at 4 per bay);
# - the rail field's own inertia inside the element under the wheel added to the compression
#   (delta += m^T a, m the kinetic coupling of the moving field, the transposed partner of its
#   nodal term), implicit: 1.199 vs 1.098 (4 / 16 per bay), lagged one step: 1.111 vs 1.081.
#   The implicit term is not small beside N at this dt (c0 m up to 0.41 at 4 per bay, 0.025 at
#   16, where N is at most 1): the quasi-static interior correction does not hold at the
#   frequencies rigid contact excites (up to 1 / dt, where a 0.15 m Timoshenko element's own
#   shear mode lies, sqrt(kappa G A / rho A) / 2 h = 6.8 kHz).
@pytest.mark.xfail(strict=True, reason=(
    "Timoshenko rail: DAF 1.142 (4 per bay) vs 1.087 (16) at the default dt; 1.082 vs 1.056 with "
    "every node crossing on a step; the supports' slope jumps under point pad forces are "
    "impulses that grow as dt falls (see above)"))
def test_rigid_contact_on_smooth_track__does_not_depend_on_the_mesh():
    daf = {}
    for elements_per_bay in (4, 16):
        track = presets.track("ballasted_uic60", elements_per_bay=elements_per_bay)
        res = simulate(track, presets.vehicle("quarter_bogie"), 360 / 3.6, contact="rigid",
                       integrator="hht", evaluation_length=20.0)
        assert res.ok
        daf[elements_per_bay] = float(np.nanmax(res.summaries()["dynamic_amplification"]))
    assert daf[4] == pytest.approx(daf[16], rel=0.02)
