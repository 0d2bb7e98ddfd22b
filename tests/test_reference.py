"""The fast SMW kernel against the slow reference solver (full sparse refactorisation per step)."""

import numpy as np
import pytest

from railsweep.kernels import irregularity, presets, simulate
from railsweep.kernels.contact import WheelFlat
from railsweep.kernels.integrate import COLUMNS_PER_WHEEL

TRACK = presets.track("ballasted_uic60", elements_per_bay=2)
SHORT = dict(evaluation_length=2.0, run_in=1.0, boundary=3.0, travel=1.0, dt=1e-4)


def _both(vehicle, contact, integrator, amplitude, **extra):
    profile = irregularity.sinusoid(amplitude, 0.9, 200.0, dx=0.01)
    kwargs = dict(SHORT, irregularity=profile, integrator=integrator, contact=contact, **extra)
    fast = simulate(TRACK, vehicle, 83.3, **kwargs)
    slow = simulate(TRACK, vehicle, 83.3, solver="reference", **kwargs)
    assert fast.ok and slow.ok, (fast.reason, slow.reason)
    return fast.record, slow.record


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


CASES = [
    ("moving_force", "force", "newmark", 0.0),
    ("moving_force", "force", "hht", 0.0),
    ("quarter_bogie", "linear", "newmark", 2e-4),
    ("quarter_bogie", "linear", "hht", 2e-4),
    ("quarter_bogie", "hertz", "newmark", 2e-4),
    ("quarter_bogie", "hertz", "hht", 2e-4),
    ("quarter_bogie", "rigid", "hht", 1e-5),
    ("full_car_hs", "linear", "newmark", 2e-4),
    ("full_car_hs", "hertz", "newmark", 2e-4),
    ("full_car_hs", "hertz", "hht", 2e-4),
    ("full_car_hs", "rigid", "hht", 1e-5),
]


@pytest.mark.parametrize("vehicle_name, contact, integrator, amplitude", CASES)
def test_fast_kernel__matches_reference_solver(vehicle_name, contact, integrator, amplitude):
    fast, slow = _both(presets.vehicle(vehicle_name), contact, integrator, amplitude)
    assert _relative(fast.contact_force, slow.contact_force) <= 1e-9
    assert _relative(fast.rail_displacement, slow.rail_displacement) <= 1e-9
    assert _relative(fast.wheel_displacement, slow.wheel_displacement) <= 1e-9
    if fast.pad_force.size:
        assert _relative(fast.pad_force, slow.pad_force) <= 1e-9
    # the recorded engineering outputs follow the same states
    assert _relative(fast.rail_moment, slow.rail_moment) <= 1e-9
    if fast.vehicle_acceleration.size:
        assert _relative(fast.vehicle_acceleration, slow.vehicle_acceleration) <= 1e-7


@pytest.mark.parametrize("elements_per_bay", [1, 3])
def test_fast_kernel__matches_reference_with_the_load_deep_inside_elements(elements_per_bay):
    # long elements: the clamped-element flexibility is a large share of the contact
    # compliance, in the kernel's condensation and in the reference's series law alike
    track = presets.track("ballasted_uic60", elements_per_bay=elements_per_bay)
    profile = irregularity.sinusoid(2e-4, 0.9, 200.0, dx=0.01)
    for contact, integrator in (("hertz", "newmark"), ("linear", "hht"), ("rigid", "hht")):
        kwargs = dict(SHORT, irregularity=profile if contact != "rigid" else None,
                      integrator=integrator, contact=contact)
        fast = simulate(track, presets.vehicle("quarter_bogie"), 83.3, **kwargs).record
        slow = simulate(track, presets.vehicle("quarter_bogie"), 83.3, solver="reference",
                        **kwargs).record
        assert _relative(fast.contact_force, slow.contact_force) <= 1e-9, contact
        assert _relative(fast.rail_displacement, slow.rail_displacement) <= 1e-9, contact


@pytest.mark.parametrize("integrator", ["newmark", "hht"])
def test_fast_kernel__matches_reference_through_loss_of_contact(integrator):
    # a 2 mm, 0.9 m sinusoid at 300 km/h throws the wheels off the rail repeatedly
    fast, slow = _both(presets.vehicle("full_car_hs"), "hertz", integrator, 2e-3)
    assert (slow.contact_force == 0.0).sum() > 10          # contact really is lost
    assert _relative(fast.contact_force, slow.contact_force) <= 1e-9
    assert _relative(fast.rail_displacement, slow.rail_displacement) <= 1e-9


@pytest.mark.parametrize("integrator", ["newmark", "hht"])
def test_fast_kernel__matches_reference_for_the_contact_spring_through_loss_of_contact(integrator):
    # the unilateral spring p = k_c max(delta, 0) loses contact as Hertz does; its kink at 0
    # is met by the kernel's Newton as by the reference's
    fast, slow = _both(presets.vehicle("full_car_hs"), "spring", integrator, 2e-3,
                       law_parameters={"contact_stiffness": 1.5e9})
    assert (slow.contact_force == 0.0).sum() > 10          # contact really is lost
    assert fast.contact_force.min() == 0.0                 # a spring that never pulls
    assert _relative(fast.contact_force, slow.contact_force) <= 1e-9
    assert _relative(fast.rail_displacement, slow.rail_displacement) <= 1e-9


def test_fast_kernel__matches_reference_for_a_train_with_small_cache():
    # two cars, cache of just over the columns per wheel one step may load (the elements
    # under the wheel at t0, t1, t2): columns are evicted and recomputed all the time
    train = presets.vehicle("train_hs", cars=2, spacing=3.0)
    fast, slow = _both(train, "hertz", "newmark", 2e-4,
                       cache_columns=COLUMNS_PER_WHEEL * train.n_wheels + 1)
    assert _relative(fast.contact_force, slow.contact_force) <= 1e-9


# A wheel flat under nonlinear Hertz: the wheel leaves the rail for ~4 ms over the flat and
# lands on its trailing end (p rising from 0 to ~6 P0 in a few steps), the hardest contact solve
# of a run. The flat is met 0.3 m after the start so a short run covers the impact.
FLATS = {"chord": dict(kind="chord"), "haversine": dict(kind="haversine", depth=1.5e-3)}


def _flat_runs(kind, integrator):
    flat = WheelFlat(0, 0.1, position=0.3, **FLATS[kind])
    kwargs = dict(contact="hertz", wheel_flats=[flat], integrator=integrator,
                  evaluation_length=0.5, run_in=0.0, boundary=3.0, travel=0.5)
    vehicle = presets.vehicle("quarter_bogie")
    fast = simulate(TRACK, vehicle, 70 / 3.6, **kwargs)
    slow = simulate(TRACK, vehicle, 70 / 3.6, solver="reference", **kwargs)
    assert fast.ok and slow.ok, (fast.reason, slow.reason)
    return fast, slow


@pytest.mark.parametrize("integrator", ["newmark", "hht"])
@pytest.mark.parametrize("kind", ["chord", "haversine"])
def test_fast_kernel__matches_reference_through_a_flat_impact(kind, integrator):
    fast, slow = _flat_runs(kind, integrator)
    force = slow.record.contact_force[:, 0]
    p0 = fast.setup.vehicle.wheel_loads[0]
    assert (force == 0.0).sum() > 20 and force.max() > 2.0 * p0     # a real loss and impact
    # Tolerance from what is compared: the two solvers solve the same discrete equations and
    # each stops its compression solve when max |delta + S p - delta_free| <= tol |delta_free|
    # (tol = setup.tolerance), so each step's compressions may differ by 2 tol |delta_free|;
    # with |delta_free| up to twice the compression under load (it carries the rail's and
    # wheel's deflection S p as well) and p ~ delta^(3/2) that is up to 3/2 * 2 * 2 tol = 6 tol
    # of the force; the integrator is energy-stable (no growth of a perturbation), so over n
    # steps these step errors add at most linearly: n * 6 tol of the largest value (linear
    # solves' round-off, ~1e-15 per step, is far below).
    bound = fast.setup.n_steps * 6.0 * fast.setup.tolerance
    assert _relative(fast.record.contact_force, slow.record.contact_force) <= bound
    assert _relative(fast.record.rail_displacement, slow.record.rail_displacement) <= bound
    assert _relative(fast.record.wheel_displacement, slow.record.wheel_displacement) <= bound
    # the force's peak inside the steps (integrate.step_peak_force) from the same states
    daf_fast = fast.summaries()["dynamic_amplification"]
    daf_slow = slow.summaries()["dynamic_amplification"]
    assert daf_fast[0] >= fast.record.contact_force[:, 0].max() / p0    # never below the instants
    assert _relative(daf_fast, daf_slow) <= bound


def test_reference_compression_fallback__reaches_the_root_newton_finds():
    # the reference's Gauss-Seidel fallback (each contact's scalar equation bracketed) against
    # its Newton on delta + S p(delta) = delta_free, Hertz on two coupled contacts, one of them
    # out of contact at the root; residual to the solver's tolerance
    from railsweep.kernels import reference

    c_h = 1e11

    def law(delta):
        d = np.maximum(delta, 0.0)
        return c_h * d**1.5, 1.5 * c_h * np.sqrt(d)

    s_mat = np.array([[4e-10, 3e-10], [2.9e-10, 4e-10]])
    delta_free = np.array([6e-5, 5e-6])
    newton, ok = reference._solve_compression(law, delta_free, s_mat, np.zeros(2), 1e-13, 60)
    assert ok
    fallback = reference._gauss_seidel(law, delta_free, s_mat, np.array([-1e-3, 1e-3]),
                                       1e-13 * 6e-5, 60)
    for delta in (newton, fallback):
        assert np.abs(delta + s_mat @ law(delta)[0] - delta_free).max() <= 1e-13 * 6e-5
    assert newton[1] < 0.0 and fallback[1] < 0.0            # the second wheel off the rail
    np.testing.assert_allclose(fallback, newton, rtol=1e-10)
