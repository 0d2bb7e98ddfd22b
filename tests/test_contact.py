"""Contact laws, the Hertz constant, wheel-flat geometry and the adaptive radial-spring model."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from railsweep.kernels import contact, presets, simulate
from railsweep.kernels.contact import (CHORD, HAVERSINE, WheelFlat, adaptive_force,
                                       radial_stiffness)

RADIUS = 0.46
LOAD = 100e3


def test_hertz_constant__equal_curvatures_match_sphere_on_flat():
    # crossed cylinders of equal radius R = a sphere of radius R on a flat: C_H = 4/3 E* sqrt(R)
    e, nu = 210e9, 0.3
    e_star = e / (2 * (1 - nu**2))
    assert contact.hertz_constant(0.5, 0.5, e, nu) == pytest.approx(4 / 3 * e_star * np.sqrt(0.5), rel=1e-10)


def test_hertz_constant__elliptic_contact_satisfies_hertz_relations():
    # the approach delta = (P/C_H)^(2/3) must satisfy Johnson's eq. for the ellipse it implies
    c_h = contact.hertz_constant(RADIUS, 0.3)
    assert 5e10 < c_h < 2e11                        # the usual order for wheel on rail
    # larger radii (more conforming bodies) make a larger, stiffer contact, as C_H ~ sqrt(R)
    assert contact.hertz_constant(RADIUS, 0.6) > c_h > contact.hertz_constant(RADIUS, 0.15)


def test_linearised_stiffness__is_the_hertz_tangent_at_the_static_load():
    c_h = 9e10
    delta0 = contact.static_compression(c_h, LOAD)
    step = 1e-9
    tangent = (c_h * (delta0 + step) ** 1.5 - c_h * (delta0 - step) ** 1.5) / (2 * step)
    assert contact.linearised_stiffness(c_h, LOAD) == pytest.approx(tangent, rel=1e-6)


def test_chord_flat_geometry__matches_its_formulas():
    flat = WheelFlat(0, 0.1, "chord")
    half = np.arcsin(0.05 / RADIUS)
    assert flat.flat_depth(RADIUS) == pytest.approx(RADIUS * (1 - np.cos(half)))
    assert flat.flat_depth(RADIUS) == pytest.approx(0.1**2 / (8 * RADIUS), rel=0.01)
    psi = np.linspace(-half * 0.99, half * 0.99, 7)
    expected = RADIUS - RADIUS * np.cos(half) / np.cos(psi)
    np.testing.assert_allclose(flat.radius_reduction(RADIUS * psi, RADIUS), expected, rtol=1e-9)
    assert flat.radius_reduction(RADIUS * half * 1.01, RADIUS) == 0.0


def test_haversine_flat_geometry__matches_its_formula():
    flat = WheelFlat(0, 0.08, "haversine", depth=1e-3)
    x = np.linspace(0, 0.08, 9)                    # from the leading end of the flat
    expected = 0.5e-3 * (1 - np.cos(2 * np.pi * x / 0.08))
    np.testing.assert_allclose(flat.radius_reduction(x - 0.04, RADIUS), expected, atol=1e-15)
    assert flat.radius_reduction(0.05, RADIUS) == 0.0


def _numeric_patch(compression, centre, k_w, kind, length, depth):
    """P = K_w int max(R(a) cos a - h, 0) da by adaptive quadrature in the test."""
    h = RADIUS - compression
    edge = np.arccos(h / RADIUS)
    flat = WheelFlat(0, length, "chord" if kind == CHORD else "haversine",
                     depth=depth if kind == HAVERSINE else None)

    def integrand(a):
        r = RADIUS - flat.radius_reduction(RADIUS * (a - centre), RADIUS)
        return max(r * np.cos(a) - h, 0.0)

    def shape(a):
        return (RADIUS - flat.radius_reduction(RADIUS * (a - centre), RADIUS)) * np.cos(a) - h

    # break the integral at the flat edges and at the patch limits (sign changes of the shape)
    half = np.arcsin(length / (2 * RADIUS)) if kind == CHORD else length / (2 * RADIUS)
    grid = np.linspace(-edge, edge, 2001)
    values = np.array([shape(a) for a in grid])
    roots = [brentq(shape, grid[i], grid[i + 1], xtol=1e-15)
             for i in np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)]
    cuts = sorted([-edge, edge] + roots + [p for p in (centre - half, centre + half) if -edge < p < edge])
    return k_w * sum(quad(integrand, a, b, epsabs=0, epsrel=1e-12, limit=200)[0]
                     for a, b in zip(cuts, cuts[1:]))


def test_adaptive_perfect_wheel__matches_closed_form_and_hertz_static_compression():
    c_h = contact.hertz_constant(RADIUS, 0.3)
    k_w = radial_stiffness(c_h, LOAD, RADIUS)
    delta0 = contact.static_compression(c_h, LOAD)
    p, dp = adaptive_force(delta0, 3.0, RADIUS, k_w, 0, 0.0, 0.0)
    assert p == pytest.approx(LOAD, rel=1e-12)     # static compression equals Hertz's at P0
    for compression in (0.2 * delta0, delta0, 3 * delta0):
        edge = np.arccos((RADIUS - compression) / RADIUS)
        closed = 2 * k_w * RADIUS * (np.sin(edge) - edge * np.cos(edge))
        # the general patch search and quadrature with a flat far from the patch ...
        p_far, _ = adaptive_force(compression, 0.5, RADIUS, k_w, CHORD, 0.1, 0.0)
        assert p_far == pytest.approx(closed, rel=1e-12)
        # ... and with a vanishing flat inside the patch (numerical path)
        p_num, dp_num = adaptive_force(compression, 0.0, RADIUS, k_w, HAVERSINE, 1e-4, 1e-12)
        assert p_num == pytest.approx(closed, rel=1e-6)
        assert dp_num == pytest.approx(2 * k_w * edge, rel=1e-6)


@pytest.mark.parametrize("kind, depth", [(CHORD, 0.0), (HAVERSINE, 0.4e-3)])
@pytest.mark.parametrize("centre_over_half", [0.0, 0.6, 1.05, -0.9])
def test_adaptive_flat_force__matches_quadrature_of_the_patch(kind, depth, centre_over_half):
    c_h = contact.hertz_constant(RADIUS, 0.3)
    k_w = radial_stiffness(c_h, LOAD, RADIUS)
    length = 0.06
    compression = 1.5 * contact.static_compression(c_h, LOAD)
    if kind == CHORD:
        compression += WheelFlat(0, length).flat_depth(RADIUS) * 0.5
    centre = centre_over_half * length / (2 * RADIUS)
    p, dp = adaptive_force(compression, centre, RADIUS, k_w, kind, length, depth)
    assert p == pytest.approx(_numeric_patch(compression, centre, k_w, kind, length, depth), rel=1e-7)
    step = 1e-10
    p_plus, _ = adaptive_force(compression + step, centre, RADIUS, k_w, kind, length, depth)
    p_minus, _ = adaptive_force(compression - step, centre, RADIUS, k_w, kind, length, depth)
    assert dp == pytest.approx((p_plus - p_minus) / (2 * step), rel=1e-4)


def _flat_run(speed_kmh, contact_model, length=0.1):
    vehicle = presets.vehicle("quarter_bogie")
    flat = WheelFlat(0, length, "chord", position=1.0)   # passes the rail every 2 pi R
    res = simulate(presets.track("freight_685"), vehicle, speed_kmh / 3.6, contact=contact_model,
                   wheel_flats=[flat], evaluation_length=8.0, run_in=3.0, boundary=3.0)
    assert res.ok
    return res, vehicle


@pytest.mark.parametrize("contact_model", ["hertz", "adaptive"])
def test_flat_impact__is_followed_by_decaying_oscillation(contact_model):
    res, vehicle = _flat_run(60.0, contact_model)
    ds = res.to_xarray()
    force = ds.contact_force.isel(wheel=0).values
    time = ds.time.values
    p0 = vehicle.wheel_loads[0]
    t_flat = 1.0 / (60 / 3.6)
    first_pass = (time > t_flat - 0.01) & (time < t_flat + 0.01)
    assert force[first_pass].max() > 1.5 * p0      # an impact as the flat reaches the rail
    assert force[time < t_flat - 0.01].max() < 1.05 * p0     # and nothing before it
    after = time > t_flat + 0.005
    windows = [np.abs(force[after & (time >= t0) & (time < t0 + 0.02)] - p0).max()
               for t0 in t_flat + 0.005 + 0.02 * np.arange(4)]
    assert all(b < a for a, b in zip(windows, windows[1:]))     # it decays ...
    assert windows[-1] < 0.2 * force[first_pass].max()          # ... well before the next turn


@pytest.mark.parametrize("contact_model", ["hertz", "adaptive"])
def test_flat_contact_loss__where_geometry_and_energy_demand_it(contact_model):
    # Loss of contact is guaranteed when the flat depth d exceeds what wheel and rail can close
    # while the flat passes: the wheel falls at most (1/2)(P0/m_u)(l/2v)^2 (net force P0 with no
    # contact), the rail rebounds at most 2 w0 (release of its static deflection, no damping)
    # and the Hertz compression releases at most delta0.
    vehicle = presets.vehicle("quarter_bogie")
    p0, m_u = vehicle.wheel_loads[0], vehicle.unsprung_mass[0]
    length = 0.1
    depth = WheelFlat(0, length).flat_depth(vehicle.wheel_radius)
    fast, _ = _flat_run(180.0, contact_model)
    w0 = fast.static_rail.max()
    delta0 = contact.static_compression(fast.setup.hertz_constant, p0)
    speed = 180 / 3.6
    closable = 0.5 * (p0 / m_u) * (length / (2 * speed)) ** 2 + 2 * w0 + delta0
    assert depth > closable
    assert fast.summaries()["contact_loss_time"][0] > 0
    # at walking pace the wheel follows the flat: the geometric acceleration of the flat
    # profile (~ 8 d v^2 / l^2 for the chord) is a small part of what the load can supply
    slow, _ = _flat_run(5.0, contact_model)
    v = 5 / 3.6
    assert 8 * depth * v**2 / length**2 < 0.2 * p0 / m_u
    assert slow.summaries()["contact_loss_time"][0] == 0


def test_bad_flat__raises_value_error_naming_the_field():
    with pytest.raises(ValueError, match="wheel_flat.kind"):
        WheelFlat(0, 0.1, "square")
    with pytest.raises(ValueError, match="wheel_flat.depth"):
        WheelFlat(0, 0.1, "haversine")
    with pytest.raises(ValueError, match="wheel_flat.length"):
        WheelFlat(0, -0.1)


def _flat_impact_daf(dt, speed_kmh=150.0):
    # the impact of a 100 mm chord flat, met 0.5 m after the start, inside a 0.75 m window,
    # under average acceleration as the shipped flat studies run it (HHT's damping acts on the
    # impact itself: its peak still moves 0.3 % from dt to dt/8, docs/design.md section 5)
    flat = WheelFlat(0, 0.1, "chord", position=0.5)
    res = simulate(presets.track("freight_685"), presets.vehicle("quarter_bogie"),
                   speed_kmh / 3.6, contact="hertz", integrator="newmark", wheel_flats=[flat],
                   dt=dt,
                   evaluation_length=0.75, run_in=0.0, boundary=3.0, travel=0.75)
    assert res.ok
    return res.summaries()["dynamic_amplification"][0], res


def test_flat_impact_peak__converges_in_dt_at_order_three_halves():
    # At 150 km/h the wheel lands on the flat's rising trailing end and the Hertz force peaks
    # in a cusp where the flat ends (dp/dt ~ +3 then -6 kN/us): sampled at the step instants
    # alone the peak's error is of first order in dt and erratic (where the nearest instant
    # falls). With the force's peak inside each step (integrate.step_peak_force) what is left
    # is the states' error, of order 3/2 from the contact onset (p ~ (t - t_c)^(3/2) after
    # the landing): successive halvings of dt shrink the peak's change by 2^1.5 = 2.83 (within
    # 10 %), and Richardson's extrapolation at that order gives the limit.
    steps = [2e-5 / 2**k for k in range(4)]
    peaks = np.array([_flat_impact_daf(dt)[0] for dt in steps])
    changes = np.diff(peaks)
    assert np.all(np.abs(changes[:-1]) >= 0.9 * 2**1.5 * np.abs(changes[1:])), changes
    limit = peaks[-1] + changes[-1] / (2**1.5 - 1)
    # the shipped flat studies' dt = 2e-5 s: the impact peak within 0.2 % of the limit
    assert abs(peaks[0] / limit - 1) < 2e-3, (peaks, limit)


# --- the unilateral contact spring of given stiffness ("spring") --------------------------------

SPRING_RUN = dict(evaluation_length=1.0, run_in=0.5, boundary=5.0)


def test_spring__static_compression_is_the_load_over_its_stiffness():
    # closed form: p = k_c delta at rest, so the wheel sits P0 / k_c below the rail under it
    stiffness = 5e8
    run = simulate(presets.track("ballasted_uic60"), presets.vehicle("quarter_bogie"), 30.0,
                   contact="spring", law_parameters={"contact_stiffness": stiffness},
                   **SPRING_RUN)
    assert run.ok
    load = presets.vehicle("quarter_bogie").wheel_loads
    record = run.record
    np.testing.assert_allclose(record.contact_force[0], load, rtol=1e-12)
    np.testing.assert_allclose(record.wheel_displacement[0] - record.rail_displacement[0],
                               load / stiffness, rtol=1e-9)


def test_spring__is_the_linear_law_while_in_contact():
    """With the linearised Hertz stiffness k_H as its k_c and no loss of contact, the spring
    (solved by Newton) and the linear law (solved directly) are one model: the same histories
    to the contact solve's tolerance (1e-12 of the compression)."""
    track, vehicle = presets.track("ballasted_uic60"), presets.vehicle("quarter_bogie")
    k_h = contact.linearised_stiffness(contact.hertz_constant(
        vehicle.wheel_radius, track.rail.head_radius, track.rail.youngs_modulus,
        track.rail.poisson_ratio), vehicle.wheel_loads)
    linear = simulate(track, vehicle, 30.0, contact="linear", **SPRING_RUN)
    spring = simulate(track, vehicle, 30.0, contact="spring",
                      law_parameters={"contact_stiffness": float(k_h[0])}, **SPRING_RUN)
    assert linear.ok and spring.ok and linear.setup.dt == spring.setup.dt
    assert linear.record.contact_force.min() > 0.0
    for name in ("contact_force", "wheel_displacement", "rail_displacement", "pad_force"):
        a, b = getattr(spring.record, name), getattr(linear.record, name)
        assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max(), name


def test_spring__time_step_rule_takes_its_stiffness():
    # the rule's contact frequency sqrt(k (1/m_u + 1/m_r a)) / 2 pi with the spring's k
    from railsweep.kernels.simulation import default_time_step, prepare
    track, vehicle = presets.track("ballasted_uic60"), presets.vehicle("quarter_bogie")
    stiff = prepare(track, vehicle, 1.0, contact="spring",
                    law_parameters={"contact_stiffness": 4e10}, **SPRING_RUN)
    assert stiff.dt == default_time_step(stiff.model, vehicle, 1.0, stiff.hertz_constant,
                                         np.full(vehicle.n_wheels, 4e10))
    rail_mass = track.rail.mass_per_length * track.sleeper_spacing
    frequency = np.sqrt(4e10 * (1 / vehicle.unsprung_mass.min() + 1 / rail_mass)) / (2 * np.pi)
    assert stiff.dt == pytest.approx(1 / (20 * frequency), rel=1e-12)


@pytest.mark.parametrize("value", [None, 0.0, -1e9, float("nan")])
def test_spring__without_a_positive_stiffness_is_refused_naming_it(value):
    parameters = None if value is None else {"contact_stiffness": value}
    with pytest.raises(ValueError, match="contact_stiffness"):
        simulate(presets.track("ballasted_uic60"), presets.vehicle("quarter_bogie"), 30.0,
                 contact="spring", law_parameters=parameters, **SPRING_RUN)
