"""Per realisation-step cost of the batched kernel against its honest floor, a banded substitution
of as many right-hand sides with the same K0 (issue 29, target 2), and against one bare banded
solve of the full track and the single-run SMW kernel.

Standard case (README.md): ballasted_uic60, full_car_hs, nonlinear Hertz contact, German
low-disturbance irregularity 3-25 m (realisation r of the benchmark seed for run r), 300 km/h,
60 m evaluation window, dt = 5e-5 s. ``--quick`` runs 1 500 steps of it (same 140 m track)
instead of the whole run.

    python benchmarks/bench_batched.py [--quick] [--wait-quiet 300]

Each round times, one after the other (so every ratio compares timings taken under the same
machine state; the order of the batch sizes flips every round):

* the floor: ``n_steps`` bare ``band_solve`` calls with the same K0 factor in one njit loop;
* the R-right-hand-side floor, R = 16 and 32: ``n_steps`` forward and back substitutions of an
  (n, R) block with the same K0 factor, the realisations innermost (:func:`multi_rhs_solves`:
  the loop over R vectorises as the batched kernel's does; the block is copied back each step,
  as the single floor's right-hand side is);
* the single-run kernel ``integrate.run_smw`` on realisation 0;
* the batched kernel ``batched.run_smw_batch`` on realisations 0 .. R-1 for R = 1, 4, 8, 16;
* the same R = 16 realisations with ``moving_window = "auto"``: the batched kernel on the moving
  window (``drive.march`` of the batch, the pipeline's path for a study with
  ``[model] moving_window``), its segments' ``run_smw_batch`` calls summed ("kernel"), and the
  whole march ("whole": window set-up, static equilibria on the window and the segments'
  bookkeeping included; with ``--quick`` these are spread over 1 500 steps instead of 24 000);
* the single-run and the R = 16 batched kernels with Newmark's average acceleration instead of
  the default HHT-alpha (``integrator = "newmark"``; same realisations): what HHT's extra terms
  (alpha K u, the damping product apart from the forward substitution, the moving field's HHT
  terms) cost per step.

Kernel time only for the full-track rows (static equilibria, factorisation and result wrapping
excluded). Every ratio is against the bare solve of the FULL track (the floor row), so the
window rows say what a realisation-step of the windowed batch costs against the full-track
floor; the window's accuracy against the full track is bench_window's (contact force within
1e-3 of the static wheel load, DAF within 1e-4). The verdicts use the median over the rounds of
each round's ratio. Before timing, every batched run is checked against its single run (max
|difference| of the contact force; windowed: against its single windowed run).

Target: batched kernel per realisation-step <= 1.3x the R-right-hand-side floor per right-hand
side, at R = 16 and R = 32 (full track). Also printed, as before: the ratio to one bare
single-right-hand-side solve (the earlier target was 0.7x of it at R = 16; that compares a
vectorised batch with a scalar floor), and the moving window's rows.
"""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common  # noqa: E402
from bench_kernel import repeated_band_solves  # noqa: E402

from railsweep.kernels import batched, prepare  # noqa: E402
from railsweep.kernels.drive import march  # noqa: E402
from railsweep.kernels.simulation import run_length  # noqa: E402

BATCH_SIZES = (1, 4, 8, 16, 32)
MULTI_RHS = (16, 32)             # the right-hand sides of the honest floors
TARGET_MULTI_RHS_RATIO = 1.3     # batched kernel / R-right-hand-side floor, per right-hand side
WINDOW_RUNS = 16                 # realisations of the windowed rows
NEWMARK_RUNS = 16                # realisations of the average-acceleration batch row
TARGET_WINDOW_OVERHEAD = 0.15    # issue 29: the window's bookkeeping <= 15 % of its kernel


@njit(cache=True)
def multi_rhs_solves(factor, block, n_steps):
    """n_steps solves (L L^T) X = B of the (n, R) block ``block`` with the factor of
    :func:`railsweep.kernels.banded.band_factor` (factor[j, k] = L[j + k, j], factor[j, 0] =
    1 / L[j, j]), the right-hand sides innermost: forward z_i = (b_i - sum_j L_ij z_j) / L_ii,
    back x_i = (z_i - sum_k L_{i+k, i} x_{i+k}) / L_ii. The block is copied back each step."""
    n, width = factor.shape
    n_r = block.shape[1]
    x = block.copy()
    for _ in range(n_steps):
        x[:, :] = block
        for i in range(n):
            for j in range(max(0, i - width + 1), i):
                f = factor[j, i - j]
                for r in range(n_r):
                    x[i, r] -= f * x[j, r]
            f0 = factor[i, 0]
            for r in range(n_r):
                x[i, r] *= f0
        for i in range(n - 1, -1, -1):
            for k in range(1, min(width, n - i)):
                f = factor[i, k]
                for r in range(n_r):
                    x[i, r] -= f * x[i + k, r]
            f0 = factor[i, 0]
            for r in range(n_r):
                x[i, r] *= f0
    return x


@contextlib.contextmanager
def batch_timer():
    """Wrap ``batched.run_smw_batch`` so every call's wall time [s] is appended to the list."""
    original = batched.run_smw_batch
    times = []

    def timed(*args):
        start = time.perf_counter()
        finished = original(*args)
        times.append(time.perf_counter() - start)
        return finished

    batched.run_smw_batch = timed
    try:
        yield times
    finally:
        batched.run_smw_batch = original


def realisation_setups(n_runs: int, quick: bool, moving_window=None, integrator=None):
    """Prepared runs of realisations 0 .. n_runs - 1 of the standard case (``moving_window``,
    ``integrator``: as for :func:`railsweep.kernels.prepare`; None: its default)."""
    track, vehicle, options, _ = common.standard_case()
    if integrator is not None:
        options = {**options, "integrator": integrator}
    length = run_length(vehicle, common.EVALUATION_LENGTH, 20.0)
    track = prepare(track, vehicle, common.SPEED, **options).track      # the standard 140 m
    if quick:
        options = {**options, "travel": 1500 * common.DT * common.SPEED}
    return [prepare(track, vehicle, common.SPEED, moving_window=moving_window,
                    **{**options, "irregularity": common.irregularity_profile(
                        length, realisation=r)[0]}) for r in range(n_runs)]


def time_batch(setups, times: list) -> tuple[float, float]:
    """(kernel seconds, whole seconds) of one batch of ``setups`` (full track or windowed): the
    kernel its ``run_smw_batch`` calls (``times``: the list :func:`batch_timer` fills), the
    whole the march (the runs' start, segments, results)."""
    first = len(times)
    start = time.perf_counter()
    results = march(setups, batched=True)
    whole = time.perf_counter() - start
    if not all(r.ok for r in results):
        raise RuntimeError("a benchmark batch failed")
    return float(sum(times[first:])), whole


def main(argv=None) -> dict:
    args = common.start(__doc__, "bench_batched: batched realisations per realisation-step", argv)
    quick = args.quick
    out = {"environment": common.environment(), "quick": quick}
    setups = realisation_setups(max(BATCH_SIZES), quick)
    base = setups[0]
    n_steps = base.n_steps
    out["case"] = {"track": "ballasted_uic60", "vehicle": "full_car_hs", "contact": "hertz",
                   "speed_kmh": common.SPEED_KMH, "dt": base.dt, "n_steps": n_steps,
                   "track_dofs": base.model.n_dof, "track_length_m": base.track.total_length}
    print(f"case: {base.model.n_dof} track DOFs ({base.track.total_length:.1f} m), "
          f"{base.vehicle.n_wheels} wheels, {n_steps} steps of {base.dt:.1e} s")

    # warm-up (compile / load) and the check that every batched run equals its single run
    factor, bandwidth = common.step_factor(base)
    rhs = base.model.gravity_load.copy()
    repeated_band_solves(factor, rhs, 10)
    blocks = {r: np.repeat(rhs[:, None], r, axis=1) * (1.0 + 1e-3 * np.arange(r)) for r in MULTI_RHS}
    from railsweep.kernels.banded import band_solve
    one = rhs.copy()
    band_solve(factor, one)
    for r, block in blocks.items():     # the floor solves what band_solve solves
        np.testing.assert_allclose(multi_rhs_solves(factor, block, 1)[:, 1],
                                   one * (1.0 + 1e-3), rtol=0, atol=1e-12 * np.abs(one).max())
    singles = [march([s])[0] for s in setups[:4]]
    with batch_timer():
        check = march(setups[:4], batched=True)
    deviation = max(float(np.abs(b.record.contact_force - s.record.contact_force).max())
                    for b, s in zip(check, singles))
    if not all(b.ok for b in check):
        raise RuntimeError("a benchmark run failed")
    print(f"batched vs single runs (4 realisations): max |contact force difference| "
          f"{deviation:.3g} N")
    window_setups = realisation_setups(WINDOW_RUNS, quick, moving_window="auto")
    window_singles = [march([s])[0] for s in window_setups[:4]]
    with batch_timer():
        window_check = march(window_setups[:4], batched=True)
    window_deviation = max(float(np.abs(b.record.contact_force - s.record.contact_force).max())
                           for b, s in zip(window_check, window_singles))
    plan = window_check[0].window_plan
    print(f"windowed batch vs single windowed runs (4 realisations): max |contact force "
          f"difference| {window_deviation:.3g} N; {plan.describe()}")

    newmark_setups = realisation_setups(NEWMARK_RUNS, quick, integrator="newmark")
    with batch_timer():
        march(newmark_setups[:2], batched=True)      # compile / load the Newmark kernels
    march(newmark_setups[:1])
    rounds = 4 if quick else 3
    floor, single, per_batch = [], [], {r: [] for r in BATCH_SIZES}
    newmark_single, newmark_batch = [], []
    multi_floor = {r: [] for r in MULTI_RHS}
    window_kernel, window_whole, full_whole = [], [], []
    load = common.LoadMonitor().start()
    with batch_timer() as times:
        for round_index in range(rounds):
            start = time.perf_counter()
            repeated_band_solves(factor, rhs, n_steps)
            floor.append((time.perf_counter() - start) / n_steps)
            for n_rhs, block in blocks.items():
                start = time.perf_counter()
                multi_rhs_solves(factor, block, n_steps)
                multi_floor[n_rhs].append((time.perf_counter() - start) / (n_rhs * n_steps))
            _, kernel_seconds, _ = common.time_fast(base, repeats=1)
            single.append(kernel_seconds / n_steps)
            order = BATCH_SIZES if round_index % 2 == 0 else BATCH_SIZES[::-1]
            for n_runs in order:
                kernel_s, whole_s = time_batch(setups[:n_runs], times)
                per_batch[n_runs].append(kernel_s / (n_runs * n_steps))
                if n_runs == WINDOW_RUNS:
                    full_whole.append(whole_s / (n_runs * n_steps))
            kernel_s, whole_s = time_batch(window_setups, times)
            window_kernel.append(kernel_s / (len(window_setups) * n_steps))
            window_whole.append(whole_s / (len(window_setups) * n_steps))
            _, kernel_seconds, _ = common.time_fast(newmark_setups[0], repeats=1)
            newmark_single.append(kernel_seconds / n_steps)
            kernel_s, _ = time_batch(newmark_setups, times)
            newmark_batch.append(kernel_s / (NEWMARK_RUNS * n_steps))
    load.stop()
    floor_a, single_a = np.array(floor), np.array(single)
    rows, results = [], {}
    rows.append(["bare band_solve (floor)", 1, np.median(floor_a) * 1e6, 1.0, "", ""])
    multi_a = {r: np.array(v) for r, v in multi_floor.items()}
    for n_rhs, values in multi_a.items():
        rows.append([f"{n_rhs}-right-hand-side substitution (floor), per RHS", n_rhs,
                     np.median(values) * 1e6, float(np.median(values / floor_a)), "", 1.0])
    rows.append(["single-run kernel run_smw", 1, np.median(single_a) * 1e6,
                 float(np.median(single_a / floor_a)), 1.0, ""])
    for n_runs in BATCH_SIZES:
        values = np.array(per_batch[n_runs])
        over_floor = float(np.median(values / floor_a))
        over_single = float(np.median(values / single_a))
        entry = {"us_per_realisation_step": values * 1e6, "over_floor_per_round": values / floor_a,
                 "over_floor": over_floor, "over_single": over_single}
        over_multi = ""
        if n_runs in multi_a:
            entry["over_multi_rhs_floor_per_round"] = values / multi_a[n_runs]
            entry["over_multi_rhs_floor"] = over_multi = float(np.median(values / multi_a[n_runs]))
        rows.append([f"batched kernel, R = {n_runs}", n_runs, np.median(values) * 1e6,
                     over_floor, over_single, over_multi])
        results[str(n_runs)] = entry
    n_window = len(window_setups)
    for label, values in (("kernel", window_kernel), ("whole", window_whole)):
        values = np.array(values)
        over_floor = float(np.median(values / floor_a))
        over_single = float(np.median(values / single_a))
        rows.append([f"batched on the {plan.length:.1f} m moving window, R = {n_window} "
                     f"({label})", n_window, np.median(values) * 1e6, over_floor, over_single,
                     float(np.median(values / multi_a[n_window])) if n_window in multi_a else ""])
        results[f"window_{label}"] = {"us_per_realisation_step": values * 1e6,
                                      "over_floor_per_round": values / floor_a,
                                      "over_floor": over_floor, "over_single": over_single}
    results["window_plan"] = plan.describe()
    newmark_single_a, newmark_batch_a = np.array(newmark_single), np.array(newmark_batch)
    rows.append(["single-run kernel, average acceleration (Newmark)", 1,
                 np.median(newmark_single_a) * 1e6, float(np.median(newmark_single_a / floor_a)),
                 float(np.median(newmark_single_a / single_a)), ""])
    rows.append([f"batched kernel, R = {NEWMARK_RUNS}, average acceleration (Newmark)",
                 NEWMARK_RUNS, np.median(newmark_batch_a) * 1e6,
                 float(np.median(newmark_batch_a / floor_a)),
                 float(np.median(newmark_batch_a / single_a)),
                 float(np.median(newmark_batch_a / multi_a[NEWMARK_RUNS]))
                 if NEWMARK_RUNS in multi_a else ""])
    hht_premium = {"single": float(np.median(single_a / newmark_single_a)),
                   "batched": float(np.median(np.array(per_batch[NEWMARK_RUNS]) / newmark_batch_a))}
    results["newmark"] = {"single_us_per_step": newmark_single_a * 1e6,
                          "batched_us_per_realisation_step": newmark_batch_a * 1e6,
                          "hht_over_newmark": hht_premium}
    print(f"\nper realisation-step, median of {rounds} alternated rounds "
          f"({base.model.n_dof} x {bandwidth + 1} band)")
    common.table(["kernel", "R", "us / realisation-step", "x floor", "x single run",
                  "x R-RHS floor"], rows)
    ratios = {r: results[str(r)]["over_multi_rhs_floor"] for r in MULTI_RHS}
    verdict = common.verdict(all(v <= TARGET_MULTI_RHS_RATIO for v in ratios.values()))
    print(f"target batched kernel <= {TARGET_MULTI_RHS_RATIO}x the R-right-hand-side banded "
          f"substitution of the same K0 per right-hand side: "
          + ", ".join(f"R = {r} {v:.2f}x" for r, v in ratios.items()) + f" -> {verdict}")
    window_ratio = results["window_kernel"]["over_floor"]
    full_whole_a, window_whole_a = np.array(full_whole), np.array(window_whole)
    results["full_whole"] = {"us_per_realisation_step": full_whole_a * 1e6,
                             "over_floor": float(np.median(full_whole_a / floor_a))}
    whole_ratio = float(np.median(window_whole_a / full_whole_a))
    overhead = float(np.median(window_whole_a / np.array(window_kernel) - 1.0))
    results["window_whole_over_full_whole"] = whole_ratio
    results["window_overhead_over_kernel"] = overhead
    window_verdict = common.verdict(whole_ratio <= 1.0)
    overhead_verdict = common.verdict(overhead <= TARGET_WINDOW_OVERHEAD)
    print(f"  on the {plan.length:.1f} m moving window ({n_window} runs, the same full-track "
          f"floor): kernel {window_ratio:.2f}x; whole march {np.median(window_whole_a) * 1e6:.2f}"
          f" us per realisation-step against the full-track batch's whole march "
          f"{np.median(full_whole_a) * 1e6:.2f}: {whole_ratio:.2f}x (never slower: "
          f"{window_verdict}); the window's whole march beyond its kernel (the runs' start on "
          f"the window, segment bookkeeping, results) {100 * overhead:.0f} % of its kernel "
          f"time (target <= {100 * TARGET_WINDOW_OVERHEAD:.0f} %: {overhead_verdict})")
    print(f"  HHT-alpha (the default) / average acceleration per step: single run "
          f"{hht_premium['single']:.2f}x, batched R = {NEWMARK_RUNS} {hht_premium['batched']:.2f}x")
    print(load.line())
    out["floor_us_per_step"] = floor_a * 1e6
    out["single_us_per_step"] = single_a * 1e6
    out["single_over_floor"] = float(np.median(single_a / floor_a))
    out["batched"] = results
    out["max_contact_force_difference_N"] = deviation
    out["window_max_contact_force_difference_N"] = window_deviation
    out["window_verdict"] = window_verdict
    out["window_overhead_verdict"] = overhead_verdict
    out["multi_rhs_floor_us_per_rhs_step"] = {str(r): v * 1e6 for r, v in multi_a.items()}
    out["target"] = (f"batched R = {', '.join(map(str, MULTI_RHS))} <= {TARGET_MULTI_RHS_RATIO}x "
                     f"the R-right-hand-side floor")
    out["verdict"] = verdict
    out["load"] = load.as_dict()
    common.write_results("batched", out)
    return out


if __name__ == "__main__":
    main()
