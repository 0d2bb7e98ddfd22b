"""The lateral kernel's batch (lateral_run.run_lateral_batch): realisations stepped together are
each their own run, bit for bit, whatever else the batch holds."""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from railsweep.kernels import irregularity as ir
from railsweep.kernels import lateral_run as lr
from railsweep.kernels import lateral_vehicles as lv
from railsweep.kernels import presets, simulate

sys.path.insert(0, str(Path(__file__).parent))
import test_lateral_reference as ref  # noqa: E402
import test_lateral_run as run_tests  # noqa: E402
import test_lateral_window as tw  # noqa: E402

OUTPUTS = ("contact_force", "rail_displacement", "vehicle_state", "flange_force")


def _each_alone(setups, moving_window=None):
    """The batch's results, each checked against its run alone to the last bit."""
    batch = lr.run_lateral_batch(setups, moving_window)
    for setup, together in zip(setups, batch):
        alone = lr.run_lateral_batch([setup], moving_window)[0]
        assert together.status == alone.status
        assert together.window == alone.window
        for name in OUTPUTS:
            np.testing.assert_array_equal(getattr(together, name), getattr(alone, name), err_msg=name)
    return batch


@pytest.mark.parametrize("table, alpha", [(False, 0.0), (True, 0.0), (False, -0.1)])
def test_batch__each_realisation_is_its_own_run_bit_for_bit(table, alpha):
    # other loads and rails per realisation, saturation, flanges (touched in some realisations
    # only), the tabulated geometry and HHT: the batched passes keep each column's own arithmetic
    vehicle = ref._bogie_vehicle()
    if table:
        vehicle = replace(vehicle, geometry=ref._hardening_table(vehicle.geometry))
    first = lr.prepare_lateral(vehicle, ref._track(), ref.SPEED, ref.DT, ref.N_STEPS, ref.START, ref.WHEEL_LOAD,
                               rail_profiles=ref._sharp_alignment(20e-3), friction_coefficient=0.15, alpha=alpha)
    setups = [first] + [lr.with_realisation(first, ref.WHEEL_LOAD * (1.0 + 0.1 * k),
                                            ref._sharp_alignment(20e-3 * (1.0 - 0.3 * k))) for k in (1, 2, 3)]
    batch = _each_alone(setups)
    assert all(result.ok for result in batch)
    touching = [np.abs(result.flange_force).max() > 0.0 for result in batch]
    assert touching[0] and not all(touching)
    assert not np.array_equal(batch[1].contact_force, batch[2].contact_force)


def test_batch_on_the_moving_window__each_realisation_is_its_own_windowed_run():
    vehicle = lv.lateral_vehicle("benchmark_car", 0.15)
    first = lr.prepare_lateral(vehicle, tw._car_track(400), 60.0, 1e-4, 2000, 90.0, 70e3,
                               rail_profiles=tw._random_alignment(240.0, seed=1), alpha=-0.1)
    setups = [first] + [lr.with_realisation(first, 70e3, tw._random_alignment(240.0, seed=k)) for k in (2, 3)]
    batch = _each_alone(setups, 1e-3)
    assert all(result.ok for result in batch)
    assert batch[0].window.startswith("lateral moving window")


def test_batch__a_run_that_fails_stops_alone():
    # max_iter 6 is too few saturation iterations for the stronger defects: those runs fail at
    # their own step (status, and outputs zero from there, as alone); the others run on
    first = lr.prepare_lateral(ref._bogie_vehicle(), ref._track(), ref.SPEED, ref.DT, ref.N_STEPS, ref.START,
                               ref.WHEEL_LOAD, rail_profiles=ref._sharp_alignment(20e-3), friction_coefficient=0.15,
                               max_iter=6)
    setups = [lr.with_realisation(first, ref.WHEEL_LOAD, ref._sharp_alignment(amplitude))
              for amplitude in (0.5e-3, 20e-3, 5e-3)]
    batch = _each_alone(setups)
    assert [result.status for result in batch] == [lr.OK, lr.SATURATION_NOT_CONVERGED, lr.SATURATION_NOT_CONVERGED]
    last = [int(np.flatnonzero(np.any(result.contact_force != 0.0, axis=(1, 2))).max()) for result in batch]
    assert last[0] == ref.N_STEPS and last[1] < last[2] < ref.N_STEPS


def test_batch__refuses_runs_that_differ_in_more_than_loads_and_rails():
    first = lr.prepare_lateral(ref._bogie_vehicle(), ref._track(), ref.SPEED, ref.DT, ref.N_STEPS, ref.START,
                               ref.WHEEL_LOAD)
    other = lr.prepare_lateral(ref._bogie_vehicle(), first.model, ref.SPEED * 1.01, ref.DT, ref.N_STEPS, ref.START,
                               ref.WHEEL_LOAD)
    with pytest.raises(ValueError, match=r"^lateral_run: the runs of a batch must share 'speed'") as error:
        lr.run_lateral_batch([first, other])
    assert "\n" not in str(error.value)
    apart = lr.prepare_lateral(ref._bogie_vehicle(), ref._track(), ref.SPEED, ref.DT, ref.N_STEPS, ref.START,
                               ref.WHEEL_LOAD)
    with pytest.raises(ValueError, match="must share their lateral track model"):
        lr.run_lateral_batch([first, apart])
    with pytest.raises(ValueError, match="at least one run"):
        lr.run_lateral_batch([])


def test_batch_from_vertical__is_each_vertical_runs_own_lateral_run():
    # two realisations of one cell: each its own vertical run's loads and its own alignment
    track = presets.track("ballasted_uic60", n_supports=80).replace(rails=2, sleeper_mass=320.0,
                                                                   sleeper_roll_inertia=180.0)
    car = presets.vehicle("full_car_hs_3d")
    vehicle = lr.bogie_vehicle(run_tests._bogie())
    results, options = [], []
    for amplitude in (0.5e-3, 1e-3):
        left, right = (ir.sinusoid(sign * amplitude, 3.0, track.total_length) for sign in (1.0, -1.0))
        _, alignment = run_tests._alignment_bump(track.total_length, amplitude=3 * amplitude, start=25.1,
                                                 wavelength=1.2)
        profile = ir.RailProfile(0.0, 0.05, -alignment)
        options.append(lr.LateralOptions(vehicle, rail_profiles=(profile, profile), friction_coefficient=0.35))
        results.append(simulate(track, car, 40.0, dt=1e-4, start=25.0, travel=1.5, window=(25.0, 30.0),
                                irregularity=(left, right)))
    batch = lr.run_batch_from_vertical(results, options)
    for result, option, together in zip(results, options, batch):
        alone = lr.run_from_vertical(result, option)
        assert together.ok and alone.ok
        for name in OUTPUTS:
            np.testing.assert_array_equal(getattr(together, name), getattr(alone, name), err_msg=name)
    assert not np.array_equal(batch[0].vertical_force, batch[1].vertical_force)
    assert np.abs(batch[1].lateral_force).max() > 1.5 * np.abs(batch[0].lateral_force).max() > 1e3
    with pytest.raises(ValueError, match=r"must share LateralOptions\.friction_coefficient"):
        lr.run_batch_from_vertical(results, [options[0], replace(options[1], friction_coefficient=0.2)])
