"""Two rails on common sleepers, vehicles with roll, cross-level (kernels/track.py, "Two rails").

References are computed here: the one-rail model (symmetric and decoupled limits), the closed
form of a rigid sleeper rolling on its supports, a direct sparse solve of a track assembled here
in heave/roll coordinates, the slow reference solver, and the cross-level spectra themselves.
"""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from railsweep.kernels import irregularity as ir
from railsweep.kernels import presets, simulate
from railsweep.kernels.contact import WheelFlat
from railsweep.kernels.simulation import prepare, static_equilibrium
from railsweep.kernels.elements import beam_element_matrices
from railsweep.kernels.track import GRAVITY, Track, assemble, sleeper_heave_roll
from railsweep.kernels.vehicle import Vehicle, freight_wheelset, moving_force
from two_rail_studies import two_rail_study


def _relative(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(b).max())


# -- track --------------------------------------------------------------------------------------

def test_two_rail_track__rails_1_default_and_validation():
    track = presets.track("ballasted_uic60")
    assert track.rails == 1
    two = presets.track("freight_685", rails=2)
    assert (two.sleeper_mass, two.sleeper_roll_inertia, two.rail_seat_distance) == (270.0, 90.0, 1.505)
    assert two.ballast_stiffness == presets.track("freight_685").ballast_stiffness   # per rail seat
    with pytest.raises(ValueError, match="track.rails must be 1 or 2"):
        track.replace(rails=3)
    with pytest.raises(ValueError, match="sleeper_roll_inertia must be > 0"):
        track.replace(rails=2)
    with pytest.raises(ValueError, match="shape"):
        two.replace(n_supports=None, pad_stiffness=np.ones((5, 3)) * 1e8)
    with pytest.raises(ValueError, match="winkler_stiffness must be > 0"):
        two.replace(foundation="winkler", winkler_stiffness=-1e7)
    assert presets.track("freight_685", rails=2, rail_youngs_modulus=200e9).rail.youngs_modulus \
        == 200e9
    sized = two.replace(n_supports=None, ballast_stiffness=np.full((12, 2), 40e6))
    assert sized.n_supports == 12 and sized.layer("pad_stiffness").shape == (12, 2)
    assert sized.layer("sleeper_mass").shape == (12,)


def test_two_rail_track__dofs_by_position_half_bandwidth_reported():
    for name, expected in (("ballasted_uic60", 7), ("freight_685", 6)):
        model = assemble(presets.track(name, rails=2, n_supports=20))
        one = assemble(presets.track(name, n_supports=20))
        step = abs(model.stiffness) + abs(model.mass) + abs(model.damping)
        coo = step.tocoo()
        assert model.half_bandwidth == int(np.abs(coo.row - coo.col).max()) == expected
        assert model.n_dof == 2 * one.n_dof


def _seat_load_solution(track, loads_left, loads_right):
    """Static solution of a two-rail track under rail nodal loads at the support nodes."""
    model = assemble(track.replace(self_weight=False))
    force = np.zeros(model.n_dof)
    force[model.support_rail_dof[:, 0]] = loads_left
    force[model.support_rail_dof[:, 1]] = loads_right
    return model, spla.spsolve(model.stiffness.tocsc(), force)


@pytest.mark.parametrize("ballast_mass", [0.0, 300.0])
def test_antisymmetric_static_load__rigid_sleeper_rolls_on_its_supports(ballast_mass):
    """Equal and opposite loads on the two rails: every sleeper rolls about its centre without
    heave, with roll angle phi = M / k_roll, M = (F_r - F_l) d / 2 from its two pad forces and
    k_roll = 2 k (d/2)^2 (k: the support under one seat, ballast in series with subgrade)."""
    extra = dict(ballast_mass=ballast_mass, subgrade_stiffness=80e6) if ballast_mass else {}
    track = presets.track("freight_685", rails=2, n_supports=30, **extra)
    n = track.n_supports
    loads = np.zeros(n)
    loads[n // 2] = 100e3
    model, u = _seat_load_solution(track, loads, -loads)
    seats = u[model.sleeper_dof]
    heave, roll = sleeper_heave_roll(seats, track.rail_seat_distance)
    kb = track.ballast_stiffness
    k_seat = kb * 80e6 / (kb + 80e6) if ballast_mass else kb
    d = track.rail_seat_distance
    pad = track.pad_stiffness * (u[model.support_rail_dof] - seats)
    moment = (pad[:, 1] - pad[:, 0]) * d / 2
    k_roll = 2 * k_seat * (d / 2) ** 2
    np.testing.assert_allclose(roll, moment / k_roll, rtol=1e-9, atol=1e-12 * abs(roll).max())
    assert np.abs(heave).max() <= 1e-12 * np.abs(roll).max() * d
    assert abs(roll[n // 2]) > 0.5 * abs(roll).max()
    w = model.rail_displacement(u)
    np.testing.assert_allclose(w[:, 1], -w[:, 0], atol=1e-12 * np.abs(w).max())


def _hand_assembled(track, load_node, load):
    """The same two-rail track assembled independently in heave / roll coordinates: rails
    (w, theta) node by node for the left then the right rail, then per sleeper (heave, roll);
    the pads act on z -+ (d/2) phi. Returns (rail w (n_nodes, 2), heave, roll)."""
    n_s, per_bay = track.n_supports, track.elements_per_bay
    n_nodes = (n_s - 1) * per_bay + 1
    h = track.sleeper_spacing / per_bay
    k_el, _, _, _ = beam_element_matrices(track.rail, h, track.beam, track.has_rotary_inertia)
    n = 4 * n_nodes + 2 * n_s
    k = sp.lil_matrix((n, n))
    for rail in range(2):
        base = rail * 2 * n_nodes
        for e in range(n_nodes - 1):
            dofs = base + np.array([2 * e, 2 * e + 1, 2 * e + 2, 2 * e + 3])
            for a in range(4):
                for b in range(4):
                    k[dofs[a], dofs[b]] += k_el[a, b]
    kp = track.layer("pad_stiffness")
    kb = track.layer("ballast_stiffness")
    d = track.rail_seat_distance
    for j in range(n_s):
        heave, roll = 4 * n_nodes + 2 * j, 4 * n_nodes + 2 * j + 1
        for rail, y in ((0, -d / 2), (1, d / 2)):
            w = rail * 2 * n_nodes + 2 * (j * per_bay)
            # pad: rail w minus the seat point z + y phi
            b = {w: 1.0, heave: -1.0, roll: -y}
            for p, bp in b.items():
                for q, bq in b.items():
                    k[p, q] += kp[j, rail] * bp * bq
            # ballast under the seat: z + y phi to ground
            s = {heave: 1.0, roll: y}
            for p, bp in s.items():
                for q, bq in s.items():
                    k[p, q] += kb[j, rail] * bp * bq
    force = np.zeros(n)
    force[2 * load_node] = load            # left rail w at the load node
    u = spla.spsolve(k.tocsc(), force)
    w = np.stack([u[0:2 * n_nodes:2], u[2 * n_nodes:4 * n_nodes:2]], 1)
    return w, u[4 * n_nodes::2], u[4 * n_nodes + 1::2]


def test_static_wheel_load_on_one_rail__matches_direct_sparse_solve():
    """A 100 kN static wheel load on the left rail of a two-rail track whose left and right
    supports differ (a soft, nearly hanging left seat), against the track assembled in
    heave / roll coordinates here and solved directly."""
    n_s = 25
    kb = np.full((n_s, 2), 40e6)
    kb[12, 0] = 2e6
    kb[13, 1] = 80e6
    kp = np.full((n_s, 2), 140e6)
    kp[11, 0] = 70e6
    track = presets.track("freight_685", rails=2, n_supports=n_s, ballast_stiffness=kb,
                          pad_stiffness=kp, self_weight=False, beam="euler_bernoulli")
    load = 100e3
    x_load = 12 * track.sleeper_spacing
    vehicle = moving_force(load)
    setup = prepare(track, vehicle, 0.0, duration=1e-3, start=x_load)
    u, p = static_equilibrium(setup)
    model = setup.model
    w = model.rail_displacement(u[:model.n_dof])
    heave, roll = sleeper_heave_roll(u[model.sleeper_dof], track.rail_seat_distance)
    w_ref, heave_ref, roll_ref = _hand_assembled(track, 12 * track.elements_per_bay, load)
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-9 * np.abs(w_ref).max())
    np.testing.assert_allclose(heave, heave_ref, rtol=0, atol=1e-9 * np.abs(heave_ref).max())
    np.testing.assert_allclose(roll, roll_ref, rtol=0, atol=1e-9 * np.abs(roll_ref).max())
    # with the support springs under the rail seats a rigid sleeper loaded at one seat pivots
    # about the other (force and moment balance give z_r = 0): statically the right rail stays
    # put and the rails couple only through the sleepers' inertia and the vehicle
    assert np.abs(w_ref[:, 1]).max() <= 1e-12 * np.abs(w_ref[:, 0]).max()
    np.testing.assert_allclose(roll_ref, -2 * heave_ref / track.rail_seat_distance, rtol=1e-9)
    # the same wheel on the right rail of a mirrored track gives the mirrored answer
    mirrored = track.replace(ballast_stiffness=kb[:, ::-1], pad_stiffness=kp[:, ::-1])
    right = prepare(mirrored, vehicle.replace(wheel_rails=[1]), 0.0, duration=1e-3, start=x_load)
    u_r, _ = static_equilibrium(right)
    np.testing.assert_allclose(right.model.rail_displacement(u_r[:model.n_dof])[:, ::-1], w,
                               rtol=0, atol=1e-12 * np.abs(w).max())


# -- symmetry: identical rails == one rail ------------------------------------------------------

SYMMETRY_CASES = [
    ("linear", "newmark"), ("linear", "hht"), ("hertz", "newmark"), ("hertz", "hht"),
    ("rigid", "hht"), ("adaptive", "newmark"), ("adaptive", "hht"),
]


@pytest.fixture(scope="module")
def symmetric_pair():
    one = presets.track("ballasted_uic60", n_supports=80)
    two = one.replace(rails=2, sleeper_mass=2 * 160.0, sleeper_roll_inertia=180.0)
    profile = ir.sinusoid(0.2e-3, 3.0, one.total_length)
    return one, two, profile


@pytest.mark.slow
@pytest.mark.parametrize("contact, integrator", SYMMETRY_CASES)
def test_identical_rails__equal_one_rail_model(symmetric_pair, contact, integrator):
    """full_car_hs_3d on two identical rails with one profile == full_car_hs on one rail (the
    half car: half the masses and pitch inertias, the same springs per side, half sleepers)
    for contact, pad and ballast forces to 1e-9 of their peaks."""
    one, two, profile = symmetric_pair
    opts = dict(dt=1e-4, start=25.0, travel=3.0, window=(25.0, 30.0), irregularity=profile,
                contact=contact, integrator=integrator)
    flats_one, flats_two = (), ()
    if contact == "adaptive":
        flats_one = (WheelFlat(0, 0.05, position=0.5),)
        flats_two = (WheelFlat(0, 0.05, position=0.5), WheelFlat(1, 0.05, position=0.5))
    r1 = simulate(one, presets.vehicle("full_car_hs"), 40.0, wheel_flats=flats_one, **opts)
    r2 = simulate(two, presets.vehicle("full_car_hs_3d"), 40.0, wheel_flats=flats_two, **opts)
    assert r1.ok and r2.ok
    rec1, rec2 = r1.record, r2.record
    for side in (0, 1):
        assert _relative(rec2.contact_force[:, side::2], rec1.contact_force) <= 1e-9
        assert _relative(rec2.pad_force[:, side::2], rec1.pad_force) <= 1e-9
        assert _relative(rec2.max_ballast[side::2], rec1.max_ballast) <= 1e-9
    if contact == "adaptive":
        assert rec1.min_contact.min() < 0.5 * rec1.max_contact.max()   # the flat was hit


def test_identical_rails__same_default_time_step_as_one_rail_model(symmetric_pair):
    """The default dt rule sees the same physics on one rail and on two identical rails under a
    symmetric car: the unsprung mass per wheel is half the wheelset on both (the wheelset's
    in-phase mass per contact, whatever its roll inertia), so the default dt agrees to the last
    bit and so do the runs (contact and pad forces to 1e-9 of their peaks, as above)."""
    one, two, profile = symmetric_pair
    opts = dict(start=25.0, travel=1.5, window=(25.0, 30.0), irregularity=profile)
    car, car_3d = presets.vehicle("full_car_hs"), presets.vehicle("full_car_hs_3d")
    np.testing.assert_array_equal(car_3d.unsprung_mass[0::2], car.unsprung_mass)
    np.testing.assert_array_equal(car_3d.unsprung_mass[1::2], car.unsprung_mass)
    dt_one = prepare(one, car, 40.0, **opts).dt
    assert prepare(two, car_3d, 40.0, **opts).dt == dt_one
    r1, r2 = simulate(one, car, 40.0, **opts), simulate(two, car_3d, 40.0, **opts)
    assert r1.ok and r2.ok and r1.setup.dt == r2.setup.dt == dt_one
    for side in (0, 1):
        assert _relative(r2.record.contact_force[:, side::2], r1.record.contact_force) <= 1e-9
        assert _relative(r2.record.pad_force[:, side::2], r1.record.pad_force) <= 1e-9


@pytest.mark.slow
def test_identical_rails_on_a_continuous_foundation__equal_one_rail_model():
    """Two rails, each on its own exact-Winkler-element foundation, equal the one-rail model
    under the symmetric car; the fast kernel equals the reference."""
    one = Track(rail=presets.UIC60, foundation="winkler", length=60.0,
                winkler_stiffness=100e6 / 0.6, winkler_damping=50e3)
    two = one.replace(rails=2)
    model = assemble(two)
    assert model.n_dof == 2 * assemble(one).n_dof and model.half_bandwidth == 5
    profile = ir.sinusoid(0.2e-3, 3.0, 60.0)
    opts = dict(dt=1e-4, start=25.0, travel=2.0, window=(25.0, 30.0), irregularity=profile)
    r1 = simulate(one, presets.vehicle("full_car_hs"), 40.0, **opts)
    r2 = simulate(two, presets.vehicle("full_car_hs_3d"), 40.0, **opts)
    slow = simulate(two, presets.vehicle("full_car_hs_3d"), 40.0, solver="reference",
                    **dict(opts, travel=0.5))
    fast = simulate(two, presets.vehicle("full_car_hs_3d"), 40.0, **dict(opts, travel=0.5))
    assert r1.ok and r2.ok and slow.ok
    for side in (0, 1):
        assert _relative(r2.record.contact_force[:, side::2], r1.record.contact_force) <= 1e-9
        assert _relative(r2.record.rail_displacement[:, side::2], r1.record.rail_displacement) <= 1e-9
    assert _relative(fast.record.contact_force, slow.record.contact_force) <= 1e-9


# -- fast kernel vs reference, loss of contact on one wheel -------------------------------------

@pytest.fixture(scope="module")
def freight():
    return presets.track("freight_685", rails=2, n_supports=60), presets.vehicle("freight_wagon")


def _left_flat(depth=1.5e-3, length=0.1, position=1.0):
    return (WheelFlat(0, length, kind="haversine", depth=depth, position=position),)


@pytest.mark.slow
@pytest.mark.parametrize("contact, integrator", [("hertz", "newmark"), ("hertz", "hht"),
                                                 ("adaptive", "newmark")])
def test_fast_vs_reference__loss_of_contact_on_one_wheel_only(freight, contact, integrator):
    """A 1.5 mm haversine flat on the left wheel (Hertz: a profile deviation; adaptive: the
    radial-spring patch) lifts the left wheel off the rail, the right one stays in contact."""
    track, wagon = freight
    x0 = 15.0
    # the flat hits early (0.3 m) so that the comparison ends 400 steps after the loss of
    # contact: the two solvers' round-off drifts apart by ~1e-13 of the force per step
    opts = dict(dt=5e-5, start=x0, travel=0.7, window=(x0, x0 + 2.0), contact=contact,
                integrator=integrator, wheel_flats=_left_flat(position=0.3))
    fast = simulate(track, wagon, 20.0, **opts)
    slow = simulate(track, wagon, 20.0, solver="reference", **opts)
    assert fast.ok and slow.ok
    assert fast.record.loss_time[0] > 0 and fast.record.loss_time[1] == 0
    assert _relative(fast.record.contact_force, slow.record.contact_force) <= 1e-9
    assert _relative(fast.record.pad_force, slow.record.pad_force) <= 1e-9


# -- a flat on the left wheel -------------------------------------------------------------------

def _flat_run(track, wagon, contact="hertz", depth=1.5e-3, speed=20.0, **extra):
    x0 = 15.0
    return simulate(track, wagon, speed, contact=contact, dt=5e-5, start=x0, travel=0.7,
                    window=(x0, x0 + 2.0), wheel_flats=_left_flat(depth=depth, position=0.3),
                    **extra)


@pytest.mark.slow
def test_left_flat__right_wheel_force_varies_below_left_peak(freight):
    track, wagon = freight
    result = _flat_run(track, wagon)
    force = result.record.contact_force
    static = wagon.wheel_loads
    left, right = force[:, 0], force[:, 1]
    assert left.max() > 1.5 * static[0]
    assert right.max() - right.min() > 0.02 * static[1]      # the impact reaches the other wheel
    assert right.max() < left.max()


def _decoupled_wagon(track):
    """freight_wagon with every roll inertia m (d/2)^2 and every spring over a rail, so its left
    and right halves do not interact: the exact one-rail limit."""
    d = 1.505
    p = dict(presets._FREIGHT_WAGON)
    p.update(secondary_lateral_distance=d, bearing_lateral_distance=d, contact_distance=d,
             wheelset_roll_inertia=p["wheelset_mass"] * d**2 / 4,
             bolster_roll_inertia=(p["body_mass"] + p["bolster_mass"]) * d**2 / 4)
    wagon = freight_wheelset(**p)
    return wagon, track.replace(sleeper_roll_inertia=track.sleeper_mass * track.rail_seat_distance**2 / 4)


def _one_rail_half_wagon():
    """The left half of the decoupled wagon as a one-rail vehicle: bolster and body half,
    side frame, half wheelset, with the same primary and secondary springs."""
    p = presets._FREIGHT_WAGON
    top = (p["body_mass"] + p["bolster_mass"]) / 2
    masses = np.array([top, p["side_frame_mass"], p["wheelset_mass"] / 2])
    k = np.zeros((3, 3))
    c = np.zeros((3, 3))
    for (i, j), stiff, damp in (((0, 1), p["secondary_stiffness"], p["secondary_damping"]),
                                ((1, 2), p["primary_stiffness"], p["primary_damping"])):
        b = np.zeros(3)
        b[i], b[j] = 1.0, -1.0
        k += stiff * np.outer(b, b)
        c += damp * np.outer(b, b)
    return Vehicle("half_wagon", np.diag(masses), c, k, masses * GRAVITY, [2], [0.0],
                   wheel_radius=p["wheel_radius"])


@pytest.mark.slow
def test_left_flat__decoupled_roll_limit_equals_one_rail_model(freight):
    """The one-rail limit stated and tested: with every roll inertia equal to m (d/2)^2 (wheelset,
    bolster with the body share, sleepers) and the springs over the rails, a wheelset with a flat
    on its left wheel is exactly the one-rail model with that flat on the left and the smooth
    one-rail model on the right (to 1e-9). A very high roll inertia is not that limit: it locks
    the wheelset's roll and makes the right wheel share the impact."""
    track, _ = freight
    wagon, track = _decoupled_wagon(track)
    one_rail = presets.track("freight_685", n_supports=track.n_supports)
    half = _one_rail_half_wagon()
    two = _flat_run(track, wagon)
    left = _flat_run(one_rail, half)
    x0 = 15.0
    right = simulate(one_rail, half, 20.0, contact="hertz", dt=5e-5, start=x0, travel=0.7,
                     window=(x0, x0 + 2.0))
    assert _relative(two.record.contact_force[:, 0], left.record.contact_force[:, 0]) <= 1e-9
    assert _relative(two.record.contact_force[:, 1], right.record.contact_force[:, 0]) <= 1e-9
    # and the preset's coupled wagon differs from it: the right wheel feels the flat
    coupled = _flat_run(*freight)
    assert np.ptp(coupled.record.contact_force[:, 1]) > 10 * np.ptp(right.record.contact_force[:, 0])


@pytest.mark.slow
def test_left_flat__mean_of_the_wheels_is_one_rail_half_flat_for_any_roll_inertia(freight):
    """Superposition with linearised contact: a flat of depth f on the left wheel is a flat f/2
    on both wheels (symmetric: the one-rail model, whatever the roll inertias) plus an
    antisymmetric part, so (F_l + F_r)/2 equals the one-rail force under a flat of depth f/2;
    checked with the preset roll inertias and with them 1000 times higher."""
    track, wagon = freight
    depth = 0.4e-3
    symmetric = presets.track("freight_685", n_supports=track.n_supports)
    half = _one_rail_half_wagon()
    # the one-rail half of the *preset* wagon in symmetric motion: bolster roll, springs and
    # roll inertias play no part; the one-rail model needs only the masses per side
    reference = _flat_run(symmetric, half, contact="linear", depth=depth / 2,
                          hertz_constant=None)
    spread = {}
    for factor in (1.0, 1000.0):
        heavy = wagon.replace() if factor == 1.0 else freight_wheelset(**{
            **presets._FREIGHT_WAGON,
            "wheelset_roll_inertia": factor * presets._FREIGHT_WAGON["wheelset_roll_inertia"],
            "bolster_roll_inertia": factor * presets._FREIGHT_WAGON["bolster_roll_inertia"]})
        heavy_track = track.replace(sleeper_roll_inertia=factor * track.sleeper_roll_inertia)
        result = _flat_run(heavy_track, heavy, contact="linear", depth=depth)
        mean = result.record.contact_force.mean(axis=1)
        assert _relative(mean, reference.record.contact_force[:, 0]) <= 1e-9
        peaks = result.record.contact_force.max(axis=0)
        spread[factor] = abs(peaks[0] - peaks[1]) / reference.record.contact_force[:, 0].max()
    # very high roll inertias: the wheelset hardly rolls, the two wheels share the impact and
    # their peaks close in on the one-rail half-depth result (the rails still deflect apart,
    # so they do not reach it: the exact one-rail limit is the decoupled one above)
    assert spread[1000.0] < 0.6 * spread[1.0]


# -- cross-level -------------------------------------------------------------------------------

@pytest.mark.parametrize("family", ["fra4", "german_low"])
def test_cross_level_psd__welch_estimate_within_tolerance(family):
    """Sampled left/right profiles: the mean profile matches the vertical PSD and the cross-level
    (right - left) the cross-level PSD within the Welch check's 20 % band-average tolerance
    (the tolerance of the one-rail check in test_irregularity.py); the cross-level spectrum
    evaluates its formula."""
    vertical, cross = ir.psd(family), ir.cross_level_psd(family)
    dx = 0.05
    pairs = [ir.sample_two_rails(vertical, cross, 500.0, seed=3, realisation=i, dx=dx)
             for i in range(12)]
    checks = ir.welch_check_two_rails(pairs, dx, vertical, cross)
    for omega, estimate, target in checks.values():
        assert omega.size >= 15
        assert np.mean(estimate) == pytest.approx(np.mean(target), rel=0.20)
    omega = np.array([0.3, 1.0, 2.0])
    if family == "fra4":
        k, a_v, om_c, om_s = 0.25, 0.5376e-4, 0.8245, 1.1312
        expected = 4 * k * a_v * om_c**2 / ((omega**2 + om_c**2) * (omega**2 + om_s**2))
    else:
        a_v, om_c, om_r, om_s, b = 4.032e-7, 0.8246, 0.0206, 0.4380, 0.75
        expected = (2 * b) ** 2 * a_v / b**2 * om_c**2 * omega**2 / (
            (omega**2 + om_r**2) * (omega**2 + om_c**2) * (omega**2 + om_s**2))
    np.testing.assert_allclose(cross(omega), expected, rtol=1e-12)


def test_two_rail_profiles__reproducible_and_mean_is_the_one_rail_profile():
    vertical, cross = ir.psd("german_high"), ir.cross_level_psd("german_high")
    left, right = ir.sample_two_rails(vertical, cross, 80.0, seed=11, realisation=4)
    again = ir.sample_two_rails(vertical, cross, 80.0, seed=11, realisation=4)
    np.testing.assert_array_equal(left.values, again[0].values)
    np.testing.assert_array_equal(right.values, again[1].values)
    one_rail = ir.sample(vertical, 80.0, seed=11, realisation=4)
    np.testing.assert_allclose(0.5 * (left.values + right.values), one_rail.values,
                               rtol=0, atol=1e-15)
    other = ir.sample_two_rails(vertical, cross, 80.0, seed=11, realisation=5)
    assert not np.allclose(other[1].values - other[0].values, right.values - left.values)
    # a user table is a cross-level spectrum as well
    table = ir.psd_from_table((np.array([0.2, 1.0, 3.0]), np.array([1e-6, 1e-7, 1e-9])),
                              column="omega")
    l2, r2 = ir.sample_two_rails(vertical, table, 80.0, seed=1, realisation=0, band=(3.0, 25.0))
    assert np.std(r2.values - l2.values) > 0


def test_two_rail_run__left_right_profiles_and_dataset(freight):
    track, wagon = freight
    length = track.total_length
    left, right = ir.sample_two_rails(ir.psd("fra5"), ir.cross_level_psd("fra5"), length, 2, 0)
    result = simulate(track, wagon, 20.0, irregularity=(left, right), dt=1e-4, start=15.0,
                      travel=1.0, window=(15.0, 16.0))
    ds = result.to_xarray()
    assert ds.pad_force.dims == ("time", "support", "rail")
    assert list(ds.wheel_rail.values) == ["left", "right"]
    x = 15.0 + 20.0 * ds.time.values
    np.testing.assert_allclose(ds.irregularity.values[:, 0], left(x), atol=1e-15)
    np.testing.assert_allclose(ds.irregularity.values[:, 1], right(x), atol=1e-15)
    for name, variable in ds.variables.items():
        assert "units" in variable.attrs and "long_name" in variable.attrs, name
    where = dict(start=25.0, travel=1.0, window=(25.0, 26.0))
    with pytest.raises(ValueError, match="rails = 1"):
        simulate(presets.track("freight_685", n_supports=60), wagon, 20.0, **where)
    with pytest.raises(ValueError, match="one-rail-side"):
        simulate(track, presets.vehicle("full_car_hs"), 20.0, **where)
    with pytest.raises(ValueError, match="share one grid"):
        simulate(track, wagon, 20.0, irregularity=(left, ir.RailProfile(0.0, 0.1, right.values)),
                 **where)


def test_defects_on_one_rail__hanging_seat_and_transition_under_one_rail(freight):
    track, _ = freight
    hanging = ir.hanging_sleeper(track, [20, 21], factor=0.0, rail=0)
    kb = hanging.layer("ballast_stiffness")
    assert kb[20, 0] < 1e-3 * kb[20, 1] and kb[21, 0] < 1e-3 * kb[21, 1]
    np.testing.assert_array_equal(kb[:20], track.layer("ballast_stiffness")[:20])
    both = ir.hanging_sleeper(track, [20], factor=0.5)
    assert both.layer("ballast_stiffness")[20, 0] == both.layer("ballast_stiffness")[20, 1]
    stiff = ir.stiffness_transition(track, 20.0, 4.0, layers=("ballast_stiffness",), rail=1)
    kb = stiff.layer("ballast_stiffness")
    x = track.support_positions()
    np.testing.assert_array_equal(kb[x > 20.0, 1], 4 * track.ballast_stiffness)
    np.testing.assert_array_equal(kb[:, 0], track.ballast_stiffness)
    with pytest.raises(ValueError, match="two-rail track"):
        ir.hanging_sleeper(presets.track("freight_685", n_supports=30), [3], rail=0)
    with pytest.raises(ValueError, match="0 \\(left\\) or 1 \\(right\\)"):
        ir.hanging_sleeper(track, [3], rail=2)
    # a hanging left seat: the left rail dips over it, the right rail far less
    model = assemble(hanging)
    gravity = spla.spsolve(model.stiffness.tocsc(), model.gravity_load)
    w = model.rail_displacement(gravity)
    node = 20 * track.elements_per_bay
    assert w[node, 0] > 1.5 * w[node, 1]


def test_batched_two_rails__bit_identical_to_single_runs(freight):
    from railsweep.kernels.drive import simulate_batch
    track, wagon = freight
    pairs = [ir.sample_two_rails(ir.psd("fra5"), ir.cross_level_psd("fra5"), track.total_length,
                                 2, i) for i in range(3)]
    opts = dict(dt=1e-4, start=15.0, travel=1.0, window=(15.0, 16.0))
    batch = simulate_batch(track, wagon, 20.0, irregularities=pairs, moving_window=None, **opts)
    for result, pair in zip(batch, pairs):
        single = simulate(track, wagon, 20.0, irregularity=pair, **opts)
        assert result.ok
        np.testing.assert_array_equal(result.record.contact_force, single.record.contact_force)
        np.testing.assert_array_equal(result.record.pad_force, single.record.pad_force)


def test_response_functions__refuse_two_rails(freight):
    from railsweep.kernels import static_deflection
    with pytest.raises(ValueError, match="one-rail tracks only"):
        static_deflection(freight[0], {10.0: 100e3})


# -- pipeline ----------------------------------------------------------------------------------

TWO_RAIL_STUDY = two_rail_study("two_rail_tiny", """
[model.wheel_flat]
wheel = 0
length_m = 0.1
kind = "haversine"
depth_m = 1.5e-3
position_m = 1.5
[axes]
speed_kmh = [120, 160]
[monte_carlo]
realisations = 2
seed = 5
psd = "fra5"
cross_level_psd = "fra5"
[outputs]
store = "two_rail_tiny.zarr"
[execution]
batch_size = 4
workers = 1
""")


def test_pipeline_two_rails__study_runs_with_a_flat_on_the_left_wheel(tmp_path):
    """A study on two-rail freight_685 with freight_wagon: per-wheel results for the left
    (flat) and the right wheel; the same vertical profile on both rails."""
    from railsweep.pipeline.execute import run as pipeline_run
    from railsweep.pipeline import store
    from railsweep.pipeline.space import RunSpace

    text = TWO_RAIL_STUDY.replace('cross_level_psd = "fra5"\n', "")
    study = load_study_text(tmp_path, text)
    space = RunSpace(study)
    assert store.nominal_vehicle(study).n_rails == 2
    track, vehicle, kwargs = pipeline_run.build(study, space.point((0, 1)))
    assert track.rails == 2 and vehicle.name == "freight_wagon"
    arrays, report = pipeline_run.compute_batch(study, space, 0)
    assert not report["failures"]
    daf = arrays["dynamic_amplification_per_wheel"]
    assert np.all(np.isfinite(daf)) and np.all(daf[..., 0] > daf[..., 1])


def load_study_text(tmp_path, text):
    from railsweep.pipeline.study import load_study
    path = tmp_path / "other.toml"
    path.write_text(text)
    return load_study(path)


def test_freight_wheel_flat_study__loads_with_the_issue_grid():
    from pathlib import Path

    from railsweep.pipeline.study import load_study
    from railsweep.pipeline import store
    study = load_study(Path(__file__).resolve().parents[1] / "studies" / "freight_wheel_flat.toml")
    assert store.nominal_vehicle(study).name == "freight_wagon"
    assert store.nominal_vehicle(study).n_rails == 2


def test_failed_two_rail_run__dataset_still_builds(freight):
    from railsweep.kernels.integrate import STATIC_FAILED
    from railsweep.kernels.simulation import failed_result
    track, wagon = freight
    setup = prepare(track, wagon, 20.0, start=15.0, travel=1.0, window=(15.0, 16.0))
    ds = failed_result(setup, STATIC_FAILED, "smw").to_xarray()
    assert ds.static_rail_displacement.dims == ("node", "rail")
    assert ds.attrs["status"] != "ok"


@pytest.mark.slow
def test_adaptive_flat_on_two_rails__contact_solve_does_not_stall():
    """freight_wagon, 100 mm x 1.5 mm haversine flat on the left wheel, adaptive contact at
    20 km/h: at the second impact the contact solution sits on a ~1 N step of the adaptive
    patch quadrature, where Newton stalled (status "contact Newton iteration did not
    converge"); the coordinate-descent fallback of solve_contact finishes the run."""
    wagon = presets.vehicle("freight_wagon")
    track = presets.track("freight_685", rails=2)
    flat = (WheelFlat(0, 0.1, kind="haversine", depth=1.5e-3, position=1.137),)
    result = simulate(track, wagon, 20 / 3.6, contact="adaptive", wheel_flats=flat, dt=2e-5,
                      evaluation_length=10.0, run_in=5.0, boundary=5.0)
    assert result.ok, result.reason
    force = result.record.contact_force
    assert force[:, 0].max() > 1.5 * wagon.wheel_loads[0]
    assert np.all(np.isfinite(force))


# -- study files: cross-level PSD, defects and flats on one rail -------------------------------

SMALL_TWO_RAIL_STUDY = two_rail_study("two_rail_small", """
[axes]
speed_kmh = [120]
[monte_carlo]
realisations = 3
seed = 7
psd = "fra5"
cross_level_psd = "fra4"
[outputs]
store = "small.zarr"
""")


def test_study_cross_level_psd__rails_sampled_from_vertical_and_cross_level(tmp_path):
    """With rails = 2 and monte_carlo.cross_level_psd the run's (left, right) profiles are
    irregularity.sample_two_rails of (psd, cross-level, seed, realisation): reproducible per
    realisation, their mean the one-rail profile; without it both rails carry that profile."""
    from railsweep.pipeline.build import build
    from railsweep.pipeline.spec import StudySpec
    study = load_study_text(tmp_path, SMALL_TWO_RAIL_STUDY)
    assert StudySpec.from_json(study.to_json()) == study
    for realisation in (0, 2):
        inputs = build(study, study.point((0, realisation)))
        left, right = inputs.kwargs["irregularity"]
        ref_left, ref_right = ir.sample_two_rails(ir.psd("fra5"), ir.cross_level_psd("fra4"),
                                                  inputs.length, 7, realisation,
                                                  band=(3.0, 25.0), dx=0.05)
        np.testing.assert_array_equal(left.values, ref_left.values)
        np.testing.assert_array_equal(right.values, ref_right.values)
        one_rail = ir.sample(ir.psd("fra5"), inputs.length, 7, realisation, dx=0.05)
        np.testing.assert_allclose(0.5 * (left.values + right.values), one_rail.values,
                                   rtol=0, atol=1e-15)
    same = load_study_text(tmp_path, SMALL_TWO_RAIL_STUDY.replace('cross_level_psd = "fra4"\n',
                                                                  ""))
    assert "cross_level_psd" not in same.to_data()["monte_carlo"]   # the hash of before
    profile = build(same, same.point((0, 2))).kwargs["irregularity"]
    assert isinstance(profile, ir.RailProfile)
    np.testing.assert_array_equal(profile.values, one_rail.values)
    # the cross-level is part of the definition: a different spectrum, a different study
    other = load_study_text(tmp_path, SMALL_TWO_RAIL_STUDY.replace('"fra4"', '"german_low"'))
    assert len({study.hash, same.hash, other.hash}) == 3


def test_study_cross_level_psd__user_table_and_target_std(tmp_path):
    from railsweep.pipeline.build import build
    from railsweep.pipeline.spec import StudySpec
    wavelengths = [1.0, 3.0, 10.0, 30.0, 100.0]
    densities = [1e-9, 3e-8, 1e-6, 2e-5, 1e-4]
    text = SMALL_TWO_RAIL_STUDY.replace(
        'cross_level_psd = "fra4"',
        f"cross_level_psd = {{ wavelength_m = {wavelengths}, density = {densities} }}\n"
        f"cross_level_std_mm = 0.7")
    study = load_study_text(tmp_path, text)
    assert StudySpec.from_json(study.to_json()) == study
    inputs = build(study, study.point((0, 1)))
    left, right = inputs.kwargs["irregularity"]
    table = ir.psd_from_table((np.array(wavelengths), np.array(densities)))
    ref = ir.sample_two_rails(ir.psd("fra5"), table, inputs.length, 7, 1, dx=0.05,
                              cross_level_std=0.7e-3)
    np.testing.assert_array_equal(right.values - left.values, ref[1].values - ref[0].values)
    assert np.std(right.values - left.values) == pytest.approx(0.7e-3, rel=1e-12)


@pytest.mark.parametrize("change, message", [
    (("rails = 2\n", ""), "monte_carlo.cross_level_psd: needs a two-rail track; model.track has "
                          "rails = 1"),
    (('"fra4"', '"chinese_hsr"'), "monte_carlo.cross_level_psd: 'chinese_hsr' is not one of"),
    (('psd = "fra5"', 'psd = "none"'), "monte_carlo.cross_level_psd: needs a random vertical"),
    (('cross_level_psd = "fra4"', 'cross_level_psd = 3'),
     "monte_carlo.cross_level_psd: expected a cross-level spectrum name"),
    (('cross_level_psd = "fra4"', 'cross_level_psd = { wavelength_m = [1, 10], density = [1e-6] }'),
     "monte_carlo.cross_level_psd.density: 1 values is outside \\[2, 10000\\]"),
    (('cross_level_psd = "fra4"',
      'cross_level_psd = { wavelength_m = [1, 10], density = [1e-6, -1] }'),
     "monte_carlo.cross_level_psd.density\\[1\\]: -1 is outside \\(0, inf\\]"),
    (('cross_level_psd = "fra4"',
      'cross_level_psd = { wavelength_m = [4, 10], density = [1e-6, 1e-5] }'),
     "monte_carlo.cross_level_psd: with band_m \\[3.0, 25.0\\]"),
    (('cross_level_psd = "fra4"', 'cross_level_std_mm = 1.0'),
     "monte_carlo.cross_level_std_mm: given without monte_carlo.cross_level_psd"),
    (('cross_level_psd = "fra4"', 'cross_level_psd = "fra4"\ncross_level_std_mm = -1'),
     "monte_carlo.cross_level_std_mm: -1 is outside \\(0, 100\\] mm"),
])
def test_study_cross_level_psd__bad_input_one_line_error(tmp_path, change, message):
    from railsweep.pipeline.study import StudyError
    text = SMALL_TWO_RAIL_STUDY.replace(*change)
    if change[0] == "rails = 2\n":
        text = text.replace('preset = "freight_wagon"', 'preset = "quarter_bogie"')
    with pytest.raises(StudyError, match=message) as error:
        load_study_text(tmp_path, text)
    assert "\n" not in str(error.value)
    assert not (tmp_path / "small.zarr").exists()


def test_study_schema__cross_level_rail_and_wheelset_keys():
    import tomllib

    import jsonschema
    from railsweep.pipeline.study.schema import study_schema
    validator = jsonschema.Draft202012Validator(study_schema())
    text = SMALL_TWO_RAIL_STUDY + ('[model.irregularity.dipped_joint]\ntotal_angle_mrad = 10.0\n'
                                   'length_m = 1.0\nposition_m = 1.0\nrail = "right"\n'
                                   '[model.wheel_flat]\nwheelset = 0\nrail = "left"\n'
                                   'length_m = 0.1\nkind = "chord"\n')
    raw = tomllib.loads(text)
    assert validator.is_valid(raw)
    raw["monte_carlo"]["cross_level_psd"] = "chinese_hsr"
    assert not validator.is_valid(raw)
    raw["monte_carlo"]["cross_level_psd"] = {"wavelength_m": [1.0, 10.0], "density": [1e-6, 1e-7]}
    assert validator.is_valid(raw)
    raw["model"]["irregularity"]["dipped_joint"]["rail"] = "middle"
    assert not validator.is_valid(raw)


DEFECT_STUDY = two_rail_study("two_rail_defects", """
[model.irregularity.dipped_joint]
total_angle_mrad = 12.0
length_m = 1.0
position_m = 1.2
rail = "right"
[model.irregularity.hanging_sleepers]
position_m = 0.7
count = 2
factor = 0.0
rail = "left"
[axes]
speed_kmh = [120]
"irregularity.dipped_joint.total_angle_mrad" = [8.0, 16.0]
[monte_carlo]
realisations = 2
seed = 3
psd = "german_high"
cross_level_psd = "german_high"
[outputs]
store = "defects.zarr"
""", evaluation_length=3.0)


def _api_defect_run(study, angle, realisation):
    """The same run through the Python API only: the sized two-rail track with the left seats
    voided, the sampled (left, right) pair, the dip added to the right rail."""
    from railsweep.kernels.simulation import evaluation_window, run_length
    from railsweep.pipeline.model import DEFECT_DX
    wagon = presets.vehicle("freight_wagon")
    length = run_length(wagon, 3.0, 1.0, 3.0)
    window_start, _ = evaluation_window(wagon, 3.0, 1.0, 3.0)
    track = presets.track("freight_685", rails=2).sized_for(length)
    first = int(round((window_start + 0.7) / track.sleeper_spacing))
    track = ir.hanging_sleeper(track, [first, first + 1], 0.0, rail=0)
    left, right = ir.sample_two_rails(ir.psd("german_high"), ir.cross_level_psd("german_high"),
                                      length, 3, realisation, dx=0.05)
    dx = min(DEFECT_DX, 1.0 / 40)
    before = int(np.ceil(0.5 / dx)) + 2
    position = window_start + 1.2
    dip = ir.dipped_joint(position, angle * 1e-3, 1.0, grid_length=2 * before * dx, dx=dx,
                          x0=position - before * dx)
    pair = ir.rail_pair(ir.combine(left), ir.combine(right, dip))
    # every step recorded (the default): the study records its histories every 1000 steps
    # and must store the summaries of every step all the same
    return simulate(track, wagon, 120 / 3.6, contact="hertz", irregularity=pair, dt=1e-4,
                    evaluation_length=3.0, run_in=1.0, boundary=3.0)


def test_study_defects_on_one_rail__axis_runs_equal_python_api_runs(tmp_path):
    """A dipped joint under the right rail (its angle an axis) and two hanging seats under the
    left rail, on sampled left / right profiles: every run of the study equals the run built
    with the kernel API to 1e-12, and the right wheel sees the dip, the left one does not."""
    from railsweep.pipeline.execute import run as pipeline_run
    from railsweep.pipeline.space import RunSpace
    study = load_study_text(tmp_path, DEFECT_STUDY)
    space = RunSpace(study)
    for index in ((0, 0, 0), (0, 1, 1)):
        point = space.point(index)
        outcome = pipeline_run.run_point(study, point)
        assert outcome.status == 0, outcome.message
        angle = point.fields["irregularity.dipped_joint.total_angle_mrad"]
        reference = _api_defect_run(study, angle, point.realisation).summaries()
        np.testing.assert_allclose(outcome.values["dynamic_amplification_per_wheel"],
                                   reference["dynamic_amplification"], rtol=1e-12, atol=0)
        assert outcome.values["max_pad_force"] == pytest.approx(reference["max_pad_force"],
                                                                rel=1e-12)
        for name in ("max_body_acceleration", "max_contact_force_lowpass",
                     "max_rail_foot_stress", "max_suspension_force"):   # from every step
            # nan on both sides where the rail section has no foot section modulus
            np.testing.assert_allclose(outcome.values[name], np.max(reference[name]),
                                       rtol=1e-12, atol=0, err_msg=name)
    track, _, kwargs = pipeline_run.build(study, space.point((0, 1, 0)))
    kb = track.layer("ballast_stiffness")
    voided = np.flatnonzero(kb[:, 0] < 1e-3 * kb[:, 1])
    assert voided.size == 2 and np.all(kb[:, 1] == kb[0, 1])
    left, right = kwargs["irregularity"]
    assert np.max(right.values - left.values) - np.min(right.values - left.values) > 4e-3


@pytest.mark.parametrize("change, message", [
    (('rail = "right"', 'rail = "middle"'),
     "model.irregularity.dipped_joint.rail: 'middle' is not one of left, right"),
    (("rails = 2\n", ""), "model.irregularity.dipped_joint.rail: 'right' needs a two-rail "
                          "track; model.track has rails = 1"),
    (('"irregularity.dipped_joint.total_angle_mrad" = [8.0, 16.0]',
      '"irregularity.dipped_joint.rail" = ["left", "right"]'),
     "dipped_joint field 'rail' cannot vary"),
])
def test_study_defect_rail__bad_input_one_line_error(tmp_path, change, message):
    from railsweep.pipeline.study import StudyError
    text = DEFECT_STUDY.replace(*change)
    if change[0] == "rails = 2\n":
        text = text.replace('preset = "freight_wagon"', 'preset = "quarter_bogie"').replace(
            'cross_level_psd = "german_high"\n', "")
    with pytest.raises(StudyError, match=message) as error:
        load_study_text(tmp_path, text)
    assert "\n" not in str(error.value)


def test_study_wheel_flat__by_wheelset_and_rail(tmp_path):
    """[model.wheel_flat] wheelset = 0, rail = "right" is the right wheel (index 1) of the
    first wheelset; the stored definition holds the wheel index, so `wheel = 1` is the same
    study (same hash)."""
    flat = ('[model.wheel_flat]\nwheelset = 0\nrail = "right"\nlength_m = 0.1\n'
            'kind = "chord"\n[axes]')
    text = SMALL_TWO_RAIL_STUDY.replace("[axes]", flat)
    study = load_study_text(tmp_path, text)
    assert study.model.wheel_flat.wheel == 1
    by_index = load_study_text(tmp_path, text.replace('wheelset = 0\nrail = "right"', "wheel = 1"))
    assert by_index.hash == study.hash
    from railsweep.pipeline.study import StudyError
    for bad, message in ((('wheelset = 0', 'wheelset = 1'),
                          "model.wheel_flat.wheelset: 1 is outside \\[0, 0\\]"),
                         (('rail = "right"', 'rail = "up"'),
                          "model.wheel_flat.rail: 'up' is not one of left, right"),
                         (('wheelset = 0\n', 'wheel = 0\nwheelset = 0\n'),
                          "model.wheel_flat.wheel: give wheel or wheelset and rail, not both"),
                         (('rail = "right"\n', ''),
                          "model.wheel_flat.rail: missing")):
        with pytest.raises(StudyError, match=message):
            load_study_text(tmp_path, text.replace(*bad))
    one_rail = text.replace("rails = 2\n", "").replace('preset = "freight_wagon"',
                                                       'preset = "quarter_bogie"').replace(
        'cross_level_psd = "fra4"\n', "")
    with pytest.raises(StudyError, match="model.wheel_flat.rail: 'right' needs a two-rail "
                                         "vehicle"):
        load_study_text(tmp_path, one_rail)


def test_irregularity_cli__cross_level_checked_against_its_spectrum(tmp_path, capsys):
    """`railsweep irregularity --cross-level-psd fra4`: sigma of r_right - r_left against
    sqrt(int_band S_c dOmega) (quadrature of the spectrum, computed here) within 3 %, the mean
    profile against the vertical one, both figures written; a bad name is one line."""
    from railsweep.pipeline.cli import main
    plot = tmp_path / "psd.png"
    code = main(["irregularity", "--psd", "fra5", "--cross-level-psd", "fra4",
                 "--realisations", "8", "--length", "600", "--plot", str(plot)])
    out = capsys.readouterr().out
    assert code == 0
    line = next(l for l in out.splitlines() if l.startswith("cross-level sigma sampled"))
    sampled = float(line.split("=")[1].split("mm")[0])
    expected = ir.band_std(ir.cross_level_psd("fra4"), (3.0, 25.0)) * 1e3
    assert sampled == pytest.approx(expected, rel=0.03)
    assert plot.exists() and (tmp_path / "psd_cross_level.png").exists()
    assert main(["irregularity", "--cross-level-psd", "bumpy"]) == 2
    err = capsys.readouterr().err.strip()
    assert "cross_level_psd must be one of" in err and "\n" not in err


# -- results on two rails: per-rail maxima, probes on both rails -------------------------------

def test_two_rail_results__seat_maxima_per_rail_and_probes_on_both_rails(freight):
    """max_*_per_rail are the maxima of the recorded rail-seat histories of each rail (every
    step recorded); a probe placed where a wheel is at one recorded step reads, on that wheel's
    rail, the rail displacement recorded under the wheel (same nodal interpolation and clamped-
    element term) and on the other rail a different value."""
    track, wagon = freight
    left, right = ir.sample_two_rails(ir.psd("fra5"), ir.cross_level_psd("fra5"),
                                      track.total_length, 4, 0)
    opts = dict(dt=1e-4, start=15.0, travel=1.0, window=(15.0, 16.0))
    setup = prepare(track, wagon, 20.0, irregularity=(left, right), **opts)
    row = 37
    x_probe = float(setup.x_start[0] + 20.0 * row * setup.dt)
    ds = simulate(track, wagon, 20.0, irregularity=(left, right), probes=[x_probe, 15.5],
                  **opts).to_xarray()
    assert ds.probe_displacement.dims == ("time", "probe", "rail")
    assert list(ds.rail.values) == ["left", "right"]
    for wheel in (0, 1):
        rail = str(ds.wheel_rail.values[wheel])
        here = float(ds.probe_displacement.isel(time=row, probe=0).sel(rail=rail))
        under = float(ds.rail_displacement.isel(time=row, wheel=wheel))
        assert here == pytest.approx(under, rel=1e-12, abs=1e-18)
    other = ds.probe_displacement.isel(time=row, probe=0)
    assert abs(float(other[0] - other[1])) > 1e-7
    for name, history in (("max_pad_force_per_rail", "pad_force"),
                          ("max_sleeper_acceleration_per_rail", "sleeper_acceleration")):
        values = ds[history] if name.startswith("max_pad") else abs(ds[history])
        np.testing.assert_array_equal(ds[name].values,
                                      values.max(("time", "support")).values)
        assert ds[name].dims == ("rail",)
        assert ds[name].attrs["units"] and ds[name].attrs["long_name"]
    assert float(ds.max_pad_force) == float(ds.max_pad_force_per_rail.max())
    assert float(ds.max_ballast_force) == float(ds.max_ballast_force_per_rail.max())
    one = simulate(presets.track("freight_685", n_supports=60), presets.vehicle("quarter_bogie"),
                   20.0, probes=[15.5], **opts).to_xarray()
    assert "rail" not in one.dims and "max_pad_force_per_rail" not in one


# -- railsweep track on two rails -----------------------------------------------------------------

def test_track_check_two_rails__static_per_rail_equals_one_rail_track():
    """Springs act per rail seat, so a static load on the left rail deflects it as the one-rail
    track (response.static_deflection, same margins) and leaves the right rail at rest."""
    from railsweep.kernels import static_deflection
    from railsweep.pipeline.checks.track import two_rail_static
    two = presets.track("freight_685", rails=2)
    one = presets.track("freight_685")
    for x in (0.0, one.sleeper_spacing / 2):
        static = two_rail_static(two, x, 100e3)
        reference = static_deflection(one, {x: 100e3})
        assert static["deflection"][0] == pytest.approx(
            float(reference.deflection_under_load[0]), rel=1e-10)
        assert abs(static["deflection"][1]) < 1e-12 * static["deflection"][0]
        assert static["pad_force_max"][0] == pytest.approx(float(reference.pad_force.max()),
                                                           rel=1e-10)
        assert static["ballast_force_max"][0] == pytest.approx(
            float(reference.ballast_force.max()), rel=1e-10)


def test_track_check_two_rails__receptance_is_heave_plus_roll_of_one_rail_tracks():
    """A unit load on the left rail is half a symmetric pair (sleeper heave: per seat the
    one-rail track with sleeper mass m/2) plus half an antisymmetric pair (sleeper roll: per
    seat sleeper mass 2 J / d^2): direct = (a_heave + a_roll) / 2, cross = (a_heave - a_roll)
    / 2, each a one-rail response.receptance computed here."""
    from railsweep.kernels import receptance
    from railsweep.pipeline.checks.track import two_rail_receptance
    two = presets.track("freight_685", rails=2)
    one = presets.track("freight_685")
    heave = one.replace(sleeper_mass=two.sleeper_mass / 2)
    roll = one.replace(sleeper_mass=2 * two.sleeper_roll_inertia / two.rail_seat_distance**2)
    frequencies = np.geomspace(30.0, 2000.0, 12)
    for x in (0.0, one.sleeper_spacing / 2):
        values = two_rail_receptance(two, frequencies, x)
        a_heave = receptance(heave, frequencies, x).receptance.values[:, 0]
        a_roll = receptance(roll, frequencies, x).receptance.values[:, 0]
        np.testing.assert_allclose(values[:, 0], 0.5 * (a_heave + a_roll), rtol=1e-8)
        np.testing.assert_allclose(values[:, 1], 0.5 * (a_heave - a_roll), rtol=1e-7,
                                   atol=1e-9 * np.abs(a_heave).max())


def test_track_cli_two_rails__tables_per_rail_and_one_line_refusals(capsys, tmp_path):
    from railsweep.pipeline.cli import main
    csv = tmp_path / "r.csv"
    assert main(["track", "--track", "freight_685", "--rails", "2", "--points", "20",
                 "--csv", str(csv)]) == 0
    out = capsys.readouterr().out
    assert "on the left rail" in out and "cross (right)" in out
    header = csv.read_text().splitlines()[0]
    assert "support_right_magnitude_m_per_N" in header and "midspan_left_phase_rad" in header
    for argv, message in ((["--rails", "3"], "track.rails must be 1 or 2, got 3"),
                          (["--rails", "2", "--modes", "4"], "takes one-rail tracks only"),
                          (["--rails", "2", "--loss-factor", "pad=0.2"], "one-rail tracks only")):
        assert main(["track", "--track", "freight_685", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err


def test_defect_rail_on_a_winkler_track__refused_in_one_line(tmp_path):
    from railsweep.pipeline.study import StudyError
    winkler = presets.track("freight_685", rails=2, foundation="winkler",
                            winkler_stiffness=5e7, winkler_damping=5e4).sized_for(30.0)
    with pytest.raises(ValueError, match="stiffness_transition.rail needs discrete supports"):
        ir.stiffness_transition(winkler, 10.0, 2.0, rail=0)
    text = DEFECT_STUDY.replace('rails = 2\n', 'rails = 2\nfoundation = "winkler"\n'
                                'winkler_stiffness = 5e7\nwinkler_damping = 5e4\n')
    with pytest.raises(StudyError, match="model.irregularity.hanging_sleepers.rail: a Winkler "
                                         "foundation lies under both rails") as error:
        load_study_text(tmp_path, text)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("line, message", [
    ("rails = 3", "model.track: track.rails must be 1 or 2"),
    ("rails = 2.5", "model.track.rails: expected an integer"),
    ("rail_seat_distance = 150.0", "model.track.rail_seat_distance: 150 is outside \\[0.1, 10\\] m"),
    ("sleeper_roll_inertia = 1e7", "model.track.sleeper_roll_inertia: 1e\\+07 is outside"),
])
def test_study_two_rail_track_fields__bad_values_one_line(tmp_path, line, message):
    from railsweep.pipeline.study import StudyError
    text = SMALL_TWO_RAIL_STUDY.replace("rails = 2", line if line.startswith("rails")
                                        else f"rails = 2\n{line}")
    with pytest.raises(StudyError, match=message) as error:
        load_study_text(tmp_path, text)
    assert "\n" not in str(error.value)
