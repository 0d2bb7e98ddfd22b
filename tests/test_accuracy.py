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


# Rigid contact makes the wheel follow the rail deflection under it exactly. On a Timoshenko rail
# the field under the wheel carries the shear kink (slope jump p / (kappa G A)) inside the element
# as the clamped-element field; when the wheel crosses a node the nodal field must take the kink
# over, which the quasi-static kinematics ask as a jump of the nodal velocities (the kink's
# momentum, rho A h v p / (kappa G A) = p (v / c_s)^2 h / v per crossing, c_s = 2033 m/s for
# UIC60). The consistent nodal masses cannot jump, so the rail under the wheel lags for a moment;
# a Hertz wheel absorbs that (4 vs 16 per bay agree to 0.13 %), a rigid one takes it as a force
# spike that grows with N_s = h / (v dt), the steps per element crossing (the momentum within
# one step would be p (v / c_s)^2 N_s: 0.068 p at 4 per bay and the default dt, N_s = 28.08;
# measured on the uniform foundation 0.119 p, about as N_s^0.6). The continuous beam has no node: the kink's
# momentum flux is a steady p (v / c_s)^2 (0.24 % at 360 km/h). The uniform-foundation tests
# below show the same artefact without any support. Measured here (quarter_bogie, HHT,
# 360 km/h, 20 m window), the DAF is a function of N_s rather than of the mesh:
# - N_s = 28 / 14 / 7 / 3.5: 4 per bay 1.142 / 1.106 / 1.082 / 1.065, 8 per bay - / 1.116 /
#   1.082 / 1.063, 16 per bay - / - / 1.087 / -; at the default dt N_s is 28 at 4 per bay and 7
#   at 16, hence 1.142 vs 1.087;
# - at a fixed mesh the DAF grows as dt falls (4 per bay 1.142 / 1.182 / 1.243 / 1.549 at dt /
#   1, 2, 4, 8; 16 per bay 1.087 / 1.122 / 1.163 / 1.190) and at a fixed dt it falls with the
#   mesh (dt / 8: 1.549 / 1.240 / 1.190 / 1.089 at 4 / 8 / 16 / 32 per bay; 64 per bay 1.048 /
#   1.052 / 1.068 at 2.3e-5 / 1.2e-5 / 5.9e-6 s, 128 per bay 1.043 / 1.063 at 1.2e-5 / 5.9e-6 s).
# An Euler-Bernoulli (C1 Hermite) rail has no kink and gives 1.0106 for every mesh and step.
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
# Meeting it needs a field under the wheel whose kink does not pass nodes: an enrichment that
# moves with the wheel over a fixed length, or a mesh that moves with it on a uniform track.
@pytest.mark.filterwarnings("ignore:rigid contact on a Timoshenko rail:RuntimeWarning")
@pytest.mark.xfail(strict=True, reason=(
    "Timoshenko rail: DAF 1.142 (4 per bay) vs 1.087 (16) at the default dt; the node "
    "crossings of the shear kink under the wheel make force spikes that scale with the steps "
    "per element crossing (see above)"))
def test_rigid_contact_on_smooth_track__does_not_depend_on_the_mesh():
    daf = {}
    for elements_per_bay in (4, 16):
        track = presets.track("ballasted_uic60", elements_per_bay=elements_per_bay)
        res = simulate(track, presets.vehicle("quarter_bogie"), 360 / 3.6, contact="rigid",
                       integrator="hht", evaluation_length=20.0)
        assert res.ok
        daf[elements_per_bay] = float(np.nanmax(res.summaries()["dynamic_amplification"]))
    assert daf[4] == pytest.approx(daf[16], rel=0.02)


# The same question without supports: on a uniform Winkler foundation a steady moving load has
# DAF 1 exactly (the wheel rides on a deflection basin that moves with it), so under rigid
# contact any force change on a smooth rail is the mesh. A C1 Hermite (Euler-Bernoulli) rail
# meets it at every mesh. A Timoshenko rail does not: the contact force rings after every node
# crossing (a decaying oscillation near 3.5 kHz at 4 elements per bay, peaks beating with the
# crossing's phase inside the step), max |p / P - 1| 0.134 at 4 per bay, falling with the mesh
# (DAF 1.119 / 1.087 / 1.054 / 1.011 at 4 / 8 / 16 / 32 per bay) and growing as dt falls at a
# fixed mesh (1.119 / 1.141 / 1.191 at dt, dt / 2, dt / 4 with 4 per bay), while equal steps
# per element crossing give equal DAFs on different meshes (N_s = 7: 1.055 / 1.054 / 1.054 at 4 /
# 8 / 16 per bay). So the mesh part of the discrete-support case above is not the supports' slope
# jumps: it is there without them.
def _rigid_on_winkler(beam, elements_per_bay):
    track = Track(rail=presets.UIC60, beam=beam, foundation="winkler", winkler_stiffness=50e6,
                  winkler_damping=30e3, elements_per_bay=elements_per_bay)
    res = simulate(track, presets.vehicle("quarter_bogie"), 360 / 3.6, contact="rigid",
                   integrator="hht", evaluation_length=20.0)
    assert res.ok
    ratio = res.record.contact_force[: res.time.size] / res.setup.vehicle.wheel_loads
    return np.abs(ratio[res.wheel_in_window()] - 1).max()


@pytest.mark.parametrize("elements_per_bay", [2, 4, 16])
def test_rigid_contact_on_uniform_winkler_foundation__euler_bernoulli_daf_is_one(elements_per_bay):
    assert _rigid_on_winkler("euler_bernoulli", elements_per_bay) <= 1e-3


@pytest.mark.filterwarnings("ignore:rigid contact on a Timoshenko rail:RuntimeWarning")
@pytest.mark.xfail(strict=True, reason=(
    "Timoshenko rail under rigid contact: max |p / P - 1| 0.134 at 4 elements per bay (ringing "
    "after each node crossing; see above)"))
@pytest.mark.parametrize("elements_per_bay", [4, 16])
def test_rigid_contact_on_uniform_winkler_foundation__timoshenko_daf_is_one(elements_per_bay):
    assert _rigid_on_winkler("timoshenko", elements_per_bay) <= 5e-3
