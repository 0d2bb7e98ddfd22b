"""The vertical and the lateral run of one vehicle together (``LateralOptions.coupling``).

One way (the default): the lateral run takes each wheel's Q(t) from the vertical run and adds the
roll load transfer of its wheelset's lateral forces itself
(:func:`~railsweep.kernels.lateral_run.transferred_loads`, from the last step's forces); the
vertical run does not see it.

Two way: the transfer loads the vertical run's wheels instead
(:func:`~railsweep.kernels.simulation.with_wheel_load`), so the track and vehicle take it: the
rails' pad forces under a wheelset differ by it, and the wheelset's roll on the track responds
to it dynamically, where the quasi-static transfer of the one-way run holds within 3 % only up
to 10 Hz (lateral_run's module docstring). The two runs alternate (a block Gauss-Seidel iteration
of the coupled system, each run exact for the other's last history):

1. the vertical run without the transfer, the lateral run on its Q;
2. the vertical run with the wheel loads +/- (r0 sum Y + M_w) / (2 b) of the last lateral run
   (:meth:`~railsweep.kernels.lateral_run.LateralResult.transfer_history`: its forces and frame
   moments at every step), then the lateral run on its Q, which now carries the transfer;
3. step 2 again while the last lateral run's transfer differs from the one the last vertical
   run carried by more than :data:`TOLERANCE` of the largest static wheel load at some step and
   wheel, at most :data:`MAX_PASSES` vertical runs; a run that does not settle gets the lateral
   status ``COUPLING_NOT_CONVERGED``.

The test is on the transfer, the one thing the lateral run gives the vertical one: once it
repeats, the last vertical run carried (within the tolerance) the transfer of the lateral run
on its own Q, so the two are the coupled system's solution, and a further pass would change Q
only by the response to that difference. A run whose transfer is within the tolerance of zero
settles after step 1. The transfer is some 5 % of Q and depends on Q only through the creep
coefficients and the saturation, so each pass shrinks its change by some four orders: two
passes. Each run settles on its own: a batch's runs that settled leave it, so a run gets the
same passes, and bit for bit the same results, alone or in any batch.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .lateral_run import (COUPLING_NOT_CONVERGED, LateralOptions, run_batch_from_vertical,
                          vertical_wheels)
from .simulation import with_wheel_load

TOLERANCE = 1e-3    # of the largest static wheel load: the transfer's largest change between two passes
MAX_PASSES = 8      # vertical runs of a two-way coupled run at most
EXPECTED_PASSES = 2   # what a study's cost estimate takes (tests/test_coupling.py's runs: 2)


def couple(setups: list, results: list, options: list, solve) -> list:
    """The vertical ``results`` of the prepared runs ``setups`` with their lateral runs of
    ``options`` (:class:`~railsweep.kernels.lateral_run.LateralOptions`, one per run, all with
    the same coupling, None for a run without one) as ``result.lateral``; a run whose vertical
    run failed keeps its result without one. ``solve(setups)``: the vertical solver of the runs
    (a list of results, in order); two-way coupled runs are solved again with their wheel loads
    (module docstring), their last vertical results returned in their place. The lateral runs go
    together (:func:`lateral_pass`)."""
    results = list(results)
    runs = _with_lateral(results, options)
    if not runs:
        return results
    couplings = {options[r].coupling for r in runs}
    if len(couplings) > 1:
        raise ValueError(f"coupling differs between the runs of a batch ({sorted(couplings)})")
    if couplings == {"two_way"}:
        return _two_way(setups, results, options, runs, solve)
    for r, lateral_result in lateral_pass(results, options).items():
        results[r].lateral = lateral_result
    return results


def _with_lateral(results: list, options: list) -> list:
    """The indices of the runs with lateral options whose vertical run is ok."""
    return [r for r, (result, option) in enumerate(zip(results, options))
            if option is not None and result.ok]


def lateral_pass(results: list, options: list) -> dict:
    """{run index: LateralResult}: one lateral run of each vertical result that is ok and has
    options (None: none), stepped together by
    :func:`~railsweep.kernels.lateral_run.run_batch_from_vertical` (a ValueError when they differ
    in more than their rails). The options' coupling is not acted on: one pass."""
    runs = _with_lateral(results, options)
    if not runs:
        return {}
    return dict(zip(runs, run_batch_from_vertical([results[r] for r in runs], [options[r] for r in runs])))


def _passes(options: LateralOptions) -> LateralOptions:
    """The options of one lateral pass of a two-way coupled run: Q as the vertical run has it."""
    return dataclasses.replace(options, load_transfer=False, coupling="one_way")


def _two_way(setups, results, options, runs, solve) -> list:
    for r in runs:
        if setups[r].n_rails != 2:
            raise ValueError("LateralOptions.coupling 'two_way' needs the vertical run on two rails "
                             "(a one-rail run has no wheelset roll to load)")
    wheels = {r: vertical_wheels(setups[r].vehicle, options[r].vehicle) for r in runs}
    one_pass = [None if option is None else _passes(option) for option in options]
    carried = {r: 0.0 for r in runs}   # the transfer each run's last vertical run carried
    lateral = lateral_pass(results, one_pass)
    passes = dict.fromkeys(runs, 1)
    pending = _unsettled([r for r in runs if lateral[r].ok], lateral, carried, setups, passes)
    while pending:
        loaded = []
        for r in pending:
            load = np.zeros((setups[r].n_steps + 1, setups[r].vehicle.n_wheels))
            load[:, wheels[r]] = carried[r]
            loaded.append(with_wheel_load(setups[r], load))
        for r, result in zip(pending, solve(loaded)):
            results[r] = result
            passes[r] += 1
            if not result.ok:
                del lateral[r]
        running = [r for r in pending if results[r].ok]
        lateral.update(lateral_pass(results, [one_pass[r] if r in running else None
                                              for r in range(len(results))]))
        pending = _unsettled([r for r in running if lateral[r].ok], lateral, carried, setups, passes)
    for r, lateral_result in lateral.items():
        results[r].lateral = dataclasses.replace(lateral_result, load_transfer=True, coupling="two_way",
                                                 passes=passes[r])
    return results


def _unsettled(runs, lateral, carried, setups, passes) -> list:
    """The runs whose last lateral run's transfer differs from the one their last vertical run
    carried by more than TOLERANCE of the largest static wheel load at some step and wheel, and
    that may pass again: their next vertical run carries the new transfer (``carried[r]``, set
    here); those that may not get the status COUPLING_NOT_CONVERGED."""
    going = []
    for r in runs:
        limit = TOLERANCE * setups[r].vehicle.wheel_loads.max()
        transfer = lateral[r].transfer_history()
        if np.abs(transfer - carried[r]).max() <= limit:
            continue
        if passes[r] < MAX_PASSES:
            going.append(r)
            carried[r] = transfer
        else:
            lateral[r] = dataclasses.replace(lateral[r], status=COUPLING_NOT_CONVERGED)
    return going
