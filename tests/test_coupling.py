"""Two-way coupling of the vertical and lateral runs (kernels/coupling.py): the roll load
transfer of the lateral forces as wheel loads of the vertical run, the runs repeated until Q
settles."""

import numpy as np
import pytest

from railsweep.kernels import coupling, presets, simulate
from railsweep.kernels import irregularity as ir
from railsweep.kernels import lateral_run as lr
from railsweep.kernels.drive import march
from railsweep.kernels.simulation import prepare
from test_lateral_run import _alignment_bump, _bogie, _roll_moment_transfer, _suspended

TRACK = presets.track("ballasted_uic60", n_supports=80).replace(rails=2, sleeper_mass=320.0,
                                                               sleeper_roll_inertia=180.0)
CAR = presets.vehicle("full_car_hs_3d")
SPEED = 40.0


def _alignment(wavelength, amplitude=3e-3, start=25.1):
    _, alignment = _alignment_bump(TRACK.total_length, amplitude=amplitude, start=start,
                                   wavelength=wavelength)
    profile = ir.RailProfile(0.0, 0.05, -alignment)
    return profile, profile


def _run(coupling_name, rails, travel=1.5, solver="smw", **extra):
    options = lr.LateralOptions(lr.bogie_vehicle(_bogie()), rail_profiles=rails, friction_coefficient=0.35,
                                coupling=coupling_name)
    result = simulate(TRACK, CAR, SPEED, dt=1e-4, start=25.0, travel=travel, window=(25.0, 30.0),
                      lateral=options, solver=solver, **extra)
    assert result.ok and result.lateral.ok, (result.reason, result.lateral.reason)
    return result


def test_two_way__settles_on_the_fixed_point_of_the_two_runs():
    # the last vertical run carries the transfer of the lateral run on its own Q: its wheel
    # loads are the last lateral run's transfer history within the tolerance, and the lateral Q
    # is its contact force bit for bit
    result = _run("two_way", _alignment(1.2))
    lateral = result.lateral
    assert lateral.coupling == "two_way" and lateral.load_transfer
    assert 2 <= lateral.passes <= coupling.MAX_PASSES
    wheels = lr.vertical_wheels(CAR, lateral.vehicle)
    np.testing.assert_array_equal(lateral.vertical_force, result.record.contact_force[:, wheels])
    transfer = lateral.transfer_history()
    assert np.abs(transfer).max() > 500.0
    applied = result.setup.wheel_load[:, wheels]
    assert np.abs(applied - transfer).max() <= coupling.TOLERANCE * CAR.wheel_loads.max()
    assert "two-way coupling" in lateral.to_xarray().attrs["coupling"]
    assert "roll load transfer" in result.to_xarray().attrs["wheel_load"]


def test_two_way__the_rails_take_the_transfer_the_one_way_run_adds_to_Q_alone():
    # a slow alignment wave (12 m at 40 m/s: 3.3 Hz, where the vertical model passes a roll
    # moment to the contacts quasi-statically, b dQ / M = _roll_moment_transfer): the two-way
    # run's left-right difference of Q over the vertical run's own is what the one-way run adds
    # to the lateral Q (2 (r0 / 2b) sum Y ... times that ratio, within 5 % of its peak); and the
    # vertical run itself changes, where the one-way run leaves it as it is without the option
    rails = _alignment(12.0, start=25.5)
    one, two = _run("one_way", rails, travel=6.0), _run("two_way", rails, travel=6.0)
    plain = simulate(TRACK, CAR, SPEED, dt=1e-4, start=25.0, travel=6.0, window=(25.0, 30.0))
    np.testing.assert_array_equal(one.record.contact_force, plain.record.contact_force)
    wheels = lr.vertical_wheels(CAR, two.lateral.vehicle)
    vertical_alone = plain.record.contact_force[:, wheels]
    expected = (one.lateral.vertical_force - vertical_alone)[1:]     # the one-way transfer
    got = (two.lateral.vertical_force - vertical_alone)[1:]
    ratio = _roll_moment_transfer([3.3], "full_car_hs_3d")[0]
    peak = np.abs(expected).max()
    assert peak > 500.0
    assert np.abs(got - ratio * expected).max() < 0.05 * peak
    rail_seats = np.abs(two.record.pad_force - plain.record.pad_force).max()
    assert rail_seats > 0.2 * peak


def test_two_way__the_vertical_run_amplifies_the_transfer_as_its_roll_response_does():
    # a sinusoidal alignment of 30 Hz at 40 m/s (1.33 m, tapered in over two wavelengths): the
    # one-way run adds the quasi-static transfer to Q; in the two-way run the vertical run
    # responds to it, b dQ / M = _roll_moment_transfer at 30 Hz (the wheelset's roll on the
    # track: 1.46 for this car, computed in the test from the vertical model's own matrices in
    # the frequency domain). The amplitude of the two-way transfer over the one-way one, in the
    # steady second half of the run, is that ratio within 6 % on both wheelsets of the bogie
    speed, frequency = SPEED, 30.0
    wavelength = speed / frequency
    x = np.arange(0.0, TRACK.total_length, 0.01)
    start = 25.2
    taper = np.clip((x - start) / (2 * wavelength), 0.0, 1.0)
    alignment = np.where(x > start, 1e-3 * taper * np.sin(2 * np.pi * (x - start) / wavelength), 0.0)
    profile = ir.RailProfile(0.0, 0.01, -alignment)
    one, two = (_run(name, (profile, profile), travel=14.0) for name in ("one_way", "two_way"))
    plain = simulate(TRACK, CAR, SPEED, dt=1e-4, start=25.0, travel=14.0, window=(25.0, 30.0))
    wheels = lr.vertical_wheels(CAR, two.lateral.vehicle)
    alone = plain.record.contact_force[:, wheels]
    quasi_static = (one.lateral.vertical_force - alone)[1:]
    dynamic = (two.lateral.vertical_force - alone)[1:]
    ratio = _roll_moment_transfer([frequency], "full_car_hs_3d")[0]
    assert ratio > 1.3                   # the roll resonance above: the one-way run misses it
    steady = slice(quasi_static.shape[0] // 2, None)
    for wheel in (0, 2):                  # the left wheel of each wheelset
        amplitude = np.abs(dynamic[steady, wheel]).max() / np.abs(quasi_static[steady, wheel]).max()
        assert abs(amplitude / ratio - 1.0) < 0.06, (wheel, amplitude, ratio)


def test_two_way__fast_kernel_matches_the_reference_solver():
    fast = _run("two_way", _alignment(1.2), travel=0.6)
    slow = _run("two_way", _alignment(1.2), travel=0.6, solver="reference")
    assert fast.lateral.passes == slow.lateral.passes
    scale = np.abs(slow.record.contact_force).max()
    assert np.abs(fast.record.contact_force - slow.record.contact_force).max() <= 1e-8 * scale
    assert np.abs(fast.lateral.lateral_force - slow.lateral.lateral_force).max() <= 1e-7 * np.abs(
        slow.lateral.lateral_force).max()


def test_two_way__a_batch_is_its_runs_alone_bit_for_bit():
    # each run settles on its own: in a batch it gets the passes and the numbers it gets alone
    vehicle = lr.bogie_vehicle(_bogie())
    runs = [_alignment(1.2), _alignment(2.5, amplitude=1e-3), _alignment(0.8, amplitude=4e-3)]
    options = [lr.LateralOptions(vehicle, rail_profiles=r, friction_coefficient=0.35, coupling="two_way")
               for r in runs]
    setups = [prepare(TRACK, CAR, SPEED, dt=1e-4, start=25.0, travel=1.0, window=(25.0, 30.0)) for _ in runs]

    def batched(s):
        return march(s, batched=True)

    together = coupling.couple(setups, batched(setups), options, batched)
    for setup, option, batch_result in zip(setups, options, together):
        alone, = coupling.couple([setup], march([setup]), [option], lambda s: [march([x])[0] for x in s])
        assert alone.lateral.passes == batch_result.lateral.passes
        np.testing.assert_array_equal(alone.record.contact_force, batch_result.record.contact_force)
        np.testing.assert_array_equal(alone.lateral.lateral_force, batch_result.lateral.lateral_force)


def test_two_way__without_lateral_excitation_is_the_vertical_run_after_one_pass():
    # no alignment, centred wheelsets: the lateral run has no force, its transfer is zero, so
    # the first pass settles and the vertical run is the one without the option, bit for bit
    flat = ir.RailProfile(0.0, 0.05, np.zeros(2))
    two = _run("two_way", (flat, flat), travel=0.5)
    plain = simulate(TRACK, CAR, SPEED, dt=1e-4, start=25.0, travel=0.5, window=(25.0, 30.0))
    assert two.lateral.passes == 1 and two.setup.wheel_load is None
    assert np.all(two.lateral.lateral_force == 0.0)
    np.testing.assert_array_equal(two.record.contact_force, plain.record.contact_force)
    np.testing.assert_array_equal(two.record.pad_force, plain.record.pad_force)


def test_two_way__not_settled_in_max_passes_is_a_failed_lateral_run(monkeypatch):
    monkeypatch.setattr(coupling, "MAX_PASSES", 2)
    monkeypatch.setattr(coupling, "TOLERANCE", 0.0)   # no transfer repeats to the last bit
    options = lr.LateralOptions(lr.bogie_vehicle(_bogie()), rail_profiles=_alignment(1.2),
                                friction_coefficient=0.35, coupling="two_way")
    result = simulate(TRACK, CAR, SPEED, dt=1e-4, start=25.0, travel=1.0, window=(25.0, 30.0),
                      lateral=options)
    assert result.ok and result.lateral.status == lr.COUPLING_NOT_CONVERGED and result.lateral.passes == 2
    assert result.lateral.reason == "two-way coupling with the vertical run did not converge"


def test_two_way__refused_without_the_transfer_or_on_one_rail():
    vehicle = lr.bogie_vehicle(_bogie())
    with pytest.raises(ValueError, match=r"^LateralOptions\.coupling must be one of "
                                         r"\('one_way', 'two_way'\)"):
        lr.LateralOptions(vehicle, coupling="both")
    with pytest.raises(ValueError, match="needs load_transfer = True"):
        lr.LateralOptions(vehicle, coupling="two_way", load_transfer=False)
    options = lr.LateralOptions(lr.wheelset_vehicle(_suspended(lateral_damping=1e4)), coupling="two_way")
    with pytest.raises(ValueError, match="'two_way' needs the vertical run on two rails"):
        simulate(presets.track("ballasted_uic60", n_supports=80), presets.vehicle("quarter_bogie"), SPEED,
                 dt=1e-4, start=25.0, travel=0.2, window=(25.0, 30.0), lateral=options)
