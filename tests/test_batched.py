"""Batched realisations (kernels/batched.py): every run of a batch equals its single run."""

import dataclasses

import numpy as np
import pytest

from railsweep.kernels import integrate, irregularity, presets, simulate
from railsweep.kernels.drive import check_shared_step_matrix, march, simulate_batch
from railsweep.kernels.contact import WheelFlat
from railsweep.kernels.simulation import prepare, run_length

TRACK = presets.track("ballasted_uic60", elements_per_bay=2)
VEHICLE = presets.vehicle("full_car_hs")
SHORT = dict(evaluation_length=4.0, run_in=2.0, boundary=3.0)
SPEED = 60.0
LENGTH = run_length(VEHICLE, **SHORT)
RTOL = 1e-12


def _profiles(n, seed=11):
    return [irregularity.sample(irregularity.psd("german_low"), LENGTH, seed, r, band=(3, 25))
            for r in range(n)]


def _assert_same_run(single, batched):
    """Status, time, every recorded history and summary of two results agree to 1e-12."""
    assert batched.status == single.status, (batched.reason, single.reason)
    np.testing.assert_array_equal(batched.time, single.time)
    for name in single.record._fields:
        a, b = getattr(single.record, name), getattr(batched.record, name)
        scale = float(np.nanmax(np.abs(a))) if np.size(a) and np.isfinite(a).any() else 1.0
        np.testing.assert_allclose(b, a, rtol=RTOL, atol=RTOL * scale, err_msg=name)
    single_summary, batched_summary = single.summaries(), batched.summaries()
    assert single_summary.keys() == batched_summary.keys()
    for name, value in single_summary.items():
        np.testing.assert_allclose(batched_summary[name], value, rtol=RTOL, err_msg=name)


LAW_OPTIONS = {"hertz": {}, "linear": {},
               "spring": {"law_parameters": {"contact_stiffness": 1.5e9}}}


@pytest.mark.parametrize("contact,integrator", [
    ("hertz", "newmark"), ("hertz", "hht"), ("linear", "newmark"), ("linear", "hht"),
    ("spring", "hht")])
def test_every_run_of_a_batch__equals_its_single_run(contact, integrator):
    profiles = _profiles(3)
    options = dict(SHORT, **LAW_OPTIONS[contact])
    batch = simulate_batch(TRACK, VEHICLE, SPEED, contact=contact, irregularities=profiles,
                           integrator=integrator, **options)
    assert len(batch) == len(profiles)
    for profile, batched in zip(profiles, batch):
        single = simulate(TRACK, VEHICLE, SPEED, contact=contact, irregularity=profile,
                          integrator=integrator, **options)
        assert single.ok
        _assert_same_run(single, batched)
        np.testing.assert_allclose(batched.to_xarray().pad_force.values,
                                   single.to_xarray().pad_force.values, rtol=RTOL)
    # the runs really differ (a batch that copied one run into all would pass the above)
    assert not np.allclose(batch[0].record.contact_force, batch[1].record.contact_force)


@pytest.mark.parametrize("contact,integrator", [("hertz", "newmark"), ("hertz", "hht"),
                                                ("adaptive", "newmark")])
def test_wheel_flat_batch__equals_single_runs(contact, integrator):
    # per-run defects: a chord flat on wheel 0, none, a haversine flat on wheel 2
    flats = [[WheelFlat(0, 0.05, position=2.0)], [],
             [WheelFlat(2, 0.06, "haversine", depth=4e-4, position=1.5)]]
    profiles = _profiles(3, seed=5)
    batch = simulate_batch(TRACK, VEHICLE, SPEED, contact=contact, irregularities=profiles,
                           wheel_flats=flats, integrator=integrator, **SHORT)
    for profile, flat, batched in zip(profiles, flats, batch):
        single = simulate(TRACK, VEHICLE, SPEED, contact=contact, irregularity=profile,
                          wheel_flats=flat, integrator=integrator, **SHORT)
        assert single.ok
        _assert_same_run(single, batched)
    impact = batch[0].record.contact_force[:, 0].max() / batch[1].record.contact_force[:, 0].max()
    assert impact > 1.2          # the flat's impact is in run 0 only


def test_single_run_batch__equals_simulate():
    profile = _profiles(1)[0]
    (batched,) = simulate_batch(TRACK, VEHICLE, SPEED, irregularities=[profile], **SHORT)
    _assert_same_run(simulate(TRACK, VEHICLE, SPEED, irregularity=profile, **SHORT), batched)


@pytest.mark.parametrize("contact", ["hertz", "linear"])
def test_failing_runs__stop_alone_and_keep_their_status(contact):
    setup = prepare(TRACK, VEHICLE, SPEED, **SHORT)
    bump = dict(start=setup.window[0] - 1.0, extent=2.0)
    profiles = _profiles(4)
    # run 1 gains energy without bound, run 3 is thrown beyond 1 m
    profiles[1] = irregularity.sinusoid(0.5, 0.5, LENGTH, dx=0.01, **bump)
    profiles[3] = irregularity.sinusoid(2.0, 0.2, LENGTH, dx=0.01, **bump)
    batch = simulate_batch(TRACK, VEHICLE, SPEED, contact=contact, irregularities=profiles,
                           integrator="hht", **SHORT)
    singles = [simulate(TRACK, VEHICLE, SPEED, contact=contact, irregularity=profile,
                        integrator="hht", **SHORT) for profile in profiles]
    assert [s.ok for s in singles] == [True, False, True, False]
    assert singles[3].status == integrate.DIVERGED
    for single, batched in zip(singles, batch):
        _assert_same_run(single, batched)
    assert [b.reason for b in batch] == [s.reason for s in singles]


def test_contact_newton_failure__stops_only_that_run():
    # few Newton iterations: the smooth runs converge, the rough ones fail at different steps
    def setup(amplitude):
        profile = (irregularity.sinusoid(amplitude, 0.5, LENGTH, dx=0.01, start=24.0, extent=2.0)
                   if amplitude else None)
        return dataclasses.replace(prepare(TRACK, VEHICLE, SPEED, irregularity=profile, **SHORT),
                                   max_iter=4)

    setups = [setup(a) for a in (0.0, 1e-3, 1e-5, 1e-2)]
    batch = march(setups, batched=True)
    singles = [march([s])[0] for s in setups]
    assert [s.status for s in singles] == [integrate.OK, integrate.NEWTON_FAILED, integrate.OK,
                                           integrate.NEWTON_FAILED]
    assert singles[1].time.max() != singles[3].time.max()     # they fail at different steps
    for single, batched in zip(singles, batch):
        _assert_same_run(single, batched)


def test_batch_sharing_check__refuses_runs_with_different_step_matrices():
    base = prepare(TRACK, VEHICLE, SPEED, **SHORT)
    other_dt = prepare(TRACK, VEHICLE, SPEED, dt=base.dt / 2, **SHORT)
    with pytest.raises(ValueError, match="dt"):
        check_shared_step_matrix([base, other_dt])
    stiffer = TRACK.replace(pad_stiffness=2 * np.max(TRACK.pad_stiffness))
    with pytest.raises(ValueError, match="step matrix K0"):
        check_shared_step_matrix([base, prepare(stiffer, VEHICLE, SPEED, dt=base.dt, **SHORT)])
    check_shared_step_matrix([base, prepare(TRACK, VEHICLE, SPEED, irregularity=_profiles(1)[0],
                                            **SHORT)])


def test_simulate_batch__refuses_inconsistent_run_lists():
    with pytest.raises(ValueError, match="same number of runs"):
        simulate_batch(TRACK, VEHICLE, SPEED, irregularities=_profiles(2), wheel_flats=[[]],
                       **SHORT)
    with pytest.raises(ValueError, match="one entry per run"):
        simulate_batch(TRACK, VEHICLE, SPEED, **SHORT)


@pytest.mark.parametrize("integrator", ["newmark", "hht"])
def test_general_row_pass__equals_single_runs(integrator):
    # the pass for bands wider than the unrolled one (forced here on a 6-wide band)
    setups = [prepare(TRACK, VEHICLE, SPEED, irregularity=profile, integrator=integrator,
                      **SHORT) for profile in _profiles(2)]
    for setup, batched in zip(setups, march(setups, batched=True, force_general=True)):
        _assert_same_run(march([setup])[0], batched)


@pytest.mark.parametrize("integrator", ["newmark", "hht"])
def test_winkler_foundation_batch__equals_single_runs(integrator):
    # the exact Winkler element (shape functions, flexibility) and the foundation damping of the
    # field moving with the wheels flow into the batched kernel (with HHT: the field's rates)
    from railsweep.kernels.track import Track
    track = Track(rail=presets.UIC60, foundation="winkler", winkler_stiffness=50e6,
                  winkler_damping=30e3, sleeper_spacing=0.6, elements_per_bay=2)
    profiles = _profiles(2, seed=3)
    options = dict(SHORT, integrator=integrator)
    batch = simulate_batch(track, VEHICLE, SPEED, irregularities=profiles, moving_window=None,
                           **options)   # the whole track, as simulate's default
    for profile, batched in zip(profiles, batch):
        _assert_same_run(simulate(track, VEHICLE, SPEED, irregularity=profile, **options),
                         batched)


def _assert_same_but_support_histories(full, lean):
    """``lean`` (a batch run without support histories) equals ``full`` in status, time,
    summaries and every record but the pad force / sleeper acceleration histories, which
    have no rows; the supports' maxima are the same."""
    assert lean.status == full.status
    np.testing.assert_array_equal(lean.time, full.time)
    for name in full.record._fields:
        a, b = getattr(full.record, name), getattr(lean.record, name)
        if name in ("pad_force", "sleeper_acceleration"):
            assert b.shape == (0, a.shape[1]), name
            continue
        np.testing.assert_array_equal(b, a, err_msg=name)
    for name, value in full.summaries().items():
        np.testing.assert_array_equal(lean.summaries()[name], value, err_msg=name)


@pytest.mark.parametrize("integrator", ["newmark", "hht"])
def test_batch_without_support_histories__keeps_every_summary_and_other_record(integrator):
    # run 1 is thrown beyond 1 m and stops alone: its maxima freeze at its failure either way
    setup = prepare(TRACK, VEHICLE, SPEED, **SHORT)
    profiles = _profiles(3)
    profiles[1] = irregularity.sinusoid(2.0, 0.2, LENGTH, dx=0.01, start=setup.window[0] - 1.0,
                                        extent=2.0)
    setups = [prepare(TRACK, VEHICLE, SPEED, irregularity=profile, integrator=integrator,
                      **SHORT) for profile in profiles]
    full = march(setups, batched=True)
    lean = march(setups, batched=True, support_histories=False)
    assert [r.ok for r in full] == [True, False, True]
    assert full[0].record.pad_force.shape[0] == full[0].time.size        # full has histories
    for a, b in zip(full, lean):
        _assert_same_but_support_histories(a, b)
    # the maxima are those of the recorded history (the same expressions every step)
    np.testing.assert_array_equal(full[0].record.max_pad, full[0].record.pad_force.max(axis=0))


def test_unrolled_row_pass__compiles_with_numba_noalias_flag():
    """The batched row pass relies on Numba's private ``noalias`` compiler flag (registered by
    banded._noalias_option; benchmarks/README.md: 9.2 -> 7.2 us per realisation-step at
    R = 16, results bit-identical). Should a Numba release drop or rename it, the kernel still
    runs without it, slower: this test says so instead of the benchmark drifting silently."""
    from numba.core import compiler

    from railsweep.kernels import banded, batched
    assert "noalias" in compiler.Flags.options, "this Numba has no 'noalias' compiler flag"
    assert banded.NOALIAS == {"_noalias": True}
    assert batched._rhs_and_forward_fast.targetoptions.get("_noalias") is True
    assert banded.forward_substitute_many.targetoptions.get("_noalias") is True   # the lateral batch's


@pytest.mark.parametrize("rails", [1, 2])
@pytest.mark.parametrize("alpha", [0.0, -0.1])
def test_unrolled_row_pass__is_the_general_pass_bit_for_bit(alpha, rails):
    """The unrolled row pass (one rail: narrow and full rows; two rails: the wide band's pass;
    with HHT the stiffness terms from the u ring and the rows that take a contact force) and
    its back substitution give the general passes' numbers bit for bit, on the standard
    track's step matrix with random states, moving-field loads and contact forces."""
    from railsweep.kernels import batched
    from railsweep.kernels.integrate import step_constants
    from railsweep.kernels.simulation import kernel_arrays

    vehicle = VEHICLE if rails == 1 else presets.vehicle("full_car_hs_3d")
    setup = prepare(presets.track("ballasted_uic60", rails=rails), vehicle, SPEED, **SHORT)
    track = kernel_arrays(setup)[0]
    row_start, source, value, fast, fast_rows = batched.batch_rows(track)
    assert fast
    mass, d_source, d_value, forward, backward, narrow, narrow_back, stiffness_rows, \
        narrow_hht = fast_rows
    width = batched.FAST_WIDTH if rails == 1 else batched.WIDE_WIDTH
    assert mass.shape[1] == 2 * width - 1
    if rails == 1:
        assert narrow_hht.any() and (~narrow_hht).any() and narrow.any()
    n_t, n_r = track.factor.shape[0], 5
    rng = np.random.default_rng(4)
    u, v, a = (rng.standard_normal((n_t, n_r)) * scale for scale in (1e-4, 1e-2, 1.0))
    field = rng.standard_normal((n_t, n_r)) * 1e3
    field[: n_t // 3] = 0.0                    # the field lives on the span the wheels passed
    scatter_row = np.sort(rng.choice(n_t, 6, replace=False)).astype(np.int64)
    scatter_row[1] = scatter_row[0]            # two wheels' entries on one row
    scatter_force = rng.standard_normal((6, n_r)) * 1e4
    n_scatter = 6 if alpha != 0.0 else 0       # the kernel scatters alpha U(t0) p0 with HHT only
    c = step_constants(5e-5, 0.25, 0.5) if alpha == 0.0 else step_constants(
        5e-5, (1 - alpha) ** 2 / 4, 0.5 - alpha)
    general = np.zeros((n_t, n_r))
    batched._rhs_and_forward(track, row_start, source, value, c, alpha, u, v, a, field,
                             np.zeros((n_t, n_r)), np.zeros((n_t, n_r)), general, scatter_row,
                             scatter_force, n_scatter, np.empty(n_r))
    pad = width - 1
    y_pad = np.zeros((n_t + 2 * pad, n_r))
    rings = [np.zeros((batched.RING, n_r)) for _ in range(3)]
    if rails == 1:
        batched._rhs_and_forward_fast(track, mass, d_source, d_value, forward, narrow,
                                      stiffness_rows, narrow_hht, c, alpha, u, v, a, field,
                                      *rings, y_pad, scatter_row, scatter_force, n_scatter)
    else:
        batched._rhs_and_forward_wide(track, mass, d_source, d_value, forward, stiffness_rows,
                                      c, alpha, u, v, a, field, *rings, y_pad, scatter_row,
                                      scatter_force, n_scatter)
    assert np.isfinite(general).all()
    np.testing.assert_array_equal(y_pad[pad:pad + n_t].view(np.int64), general.view(np.int64))
    batched._backward(track.factor, general)
    if rails == 1:
        batched._backward_fast(backward, narrow_back, y_pad)
    else:
        batched._backward_wide(backward, y_pad)
    np.testing.assert_array_equal(y_pad[pad:pad + n_t].view(np.int64), general.view(np.int64))
