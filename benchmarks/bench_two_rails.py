"""Per-step cost of the two-rail standard case next to the one-rail one, measured side by side.

One rail: the benchmark's standard case (ballasted_uic60, full_car_hs, nonlinear Hertz, German
low 3-25 m, 300 km/h, dt = 5e-5 s). Two rails: full_car_hs_3d on ballasted_uic60 with
rails=2, the left and right profiles of irregularity.sample_two_rails with the same vertical
realisation (their mean is the one-rail profile) and the German low cross-level, otherwise the
same run.

    python benchmarks/bench_two_rails.py [--quick]

Printed (and written to benchmarks/results.json under "two_rails"): track DOFs and step-matrix
half-bandwidths, kernel seconds per step of each case and their ratio (median of alternating
pairs), and each case's kernel time over one bare banded solve with its own K0 factor.

Targets (issue 12): two-rail per step <= 2.5x the one-rail kernel; two-rail kernel <= 2x its own
bare banded solve.

Memory: every run allocates its recorder, which the kernel fills step by step. The two-rail
case's histories (pad force and sleeper acceleration of 200 rail seats over 24 001 steps, 38 MB
each) lie above glibc's 32 MB mmap limit, so by default each run gets fresh pages from the
system and the kernel takes their first-touch faults, while the one-rail case's arrays (19 MB)
are recycled from the heap after the first run. On this VM that first touch costs up to ~1 s
per 77 MB (pages the hypervisor has not backed yet), 10-40 us per two-rail step, at random. The
script therefore serves both cases from the heap and keeps freed memory in the process
(mallopt M_MMAP_MAX = 0, M_TRIM_THRESHOLD = 2 GB), so both kernels write to resident pages and
the ratios compare the kernels; RAILSWEEP_BENCH_FRESH_MEMORY=1 keeps glibc's defaults (the
first-touch faults then land in the two-rail timings).
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common  # noqa: E402
from bench_kernel import repeated_band_solves  # noqa: E402

from railsweep.kernels import irregularity, prepare, presets  # noqa: E402
from railsweep.kernels.simulation import run_length  # noqa: E402

TARGET_TWO_RAIL_RATIO = 2.5
TARGET_FLOOR_RATIO = 2.0
M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4          # glibc mallopt parameters (malloc.h)


def keep_memory_resident() -> str:
    """Serve every allocation from the heap and never hand freed memory back (glibc mallopt),
    so that runs recycle resident pages instead of faulting in fresh ones (module docstring,
    "Memory"); returns a note for the printout."""
    if os.environ.get("RAILSWEEP_BENCH_FRESH_MEMORY"):
        return "glibc defaults (RAILSWEEP_BENCH_FRESH_MEMORY): runs may fault in fresh pages"
    try:
        libc = ctypes.CDLL("libc.so.6")
        ok = libc.mallopt(M_MMAP_MAX, 0) == 1 and libc.mallopt(M_TRIM_THRESHOLD, 2**31 - 1) == 1
    except OSError:
        ok = False
    return ("recorders on recycled heap memory (mallopt M_MMAP_MAX 0, M_TRIM_THRESHOLD 2 GB)"
            if ok else "mallopt unavailable: glibc defaults, runs may fault in fresh pages")


def setups(evaluation_length: float):
    track, vehicle, options, note = common.standard_case(evaluation_length)
    speed = common.SPEED
    one = prepare(track, vehicle, speed, **options)
    vehicle_3d = presets.vehicle("full_car_hs_3d")
    length = run_length(vehicle_3d, evaluation_length, options["run_in"])
    pair = irregularity.sample_two_rails(
        irregularity.psd(common.PSD_NAME), irregularity.cross_level_psd(common.PSD_NAME),
        length, common.SEED, 0, band=common.BAND)
    two = prepare(presets.track("ballasted_uic60", rails=2), vehicle_3d, speed,
                  **{**options, "irregularity": pair})
    return one, two, note


def main(argv=None) -> int:
    args = common.start(__doc__, "two rails vs one rail, per step", argv)
    memory = keep_memory_resident()
    quick = args.quick
    one, two, note = setups(10.0 if quick else common.EVALUATION_LENGTH)
    floors = {}
    for name, setup in (("one rail", one), ("two rails", two)):
        factor, bandwidth = common.step_factor(setup)
        rhs = setup.model.gravity_load.copy()
        repeated_band_solves(factor, rhs, 10)
        floors[name] = (factor, rhs, bandwidth)
        common.time_fast(setup, repeats=1)           # compile / warm up
    kernel = {"one rail": [], "two rails": []}
    floor = {"one rail": [], "two rails": []}
    load = common.LoadMonitor().start()
    for _ in range(3 if quick else 5):
        for name, setup in (("one rail", one), ("two rails", two)):
            _, seconds, _ = common.time_fast(setup, repeats=1)
            kernel[name].append(seconds / setup.n_steps)
            factor, rhs, _ = floors[name]
            start = time.perf_counter()
            repeated_band_solves(factor, rhs, setup.n_steps)
            floor[name].append((time.perf_counter() - start) / setup.n_steps)
    load.stop()
    pair_ratio = float(np.median(np.array(kernel["two rails"]) / np.array(kernel["one rail"])))
    floor_ratio = {name: float(np.median(np.array(kernel[name]) / np.array(floor[name])))
                   for name in kernel}
    rows = []
    for name, setup in (("one rail", one), ("two rails", two)):
        rows.append([name, setup.model.n_dof, floors[name][2], setup.vehicle.n_wheels,
                     f"{1e6 * min(kernel[name]):.1f}", f"{1e6 * min(floor[name]):.1f}",
                     f"{floor_ratio[name]:.2f}"])
    print(f"\nirregularity: {note}; two rails: sample_two_rails with the German low cross-level")
    common.table(["case", "track DOFs", "half band", "wheels", "kernel us/step",
                  "band solve us/step", "kernel / solve (median)"], rows)
    print(f"\ntwo-rail kernel / one-rail kernel per step: {pair_ratio:.2f} (median of "
          f"{len(kernel['one rail'])} alternating pairs; target <= {TARGET_TWO_RAIL_RATIO}): "
          f"{common.verdict(pair_ratio <= TARGET_TWO_RAIL_RATIO)}")
    print(f"two-rail kernel / its bare banded solve: {floor_ratio['two rails']:.2f} (target <= "
          f"{TARGET_FLOOR_RATIO}): {common.verdict(floor_ratio['two rails'] <= TARGET_FLOOR_RATIO)}")
    print(f"other processes kept {load.foreign_cores:.2f} cores busy; memory: {memory}")
    common.write_results("two_rails", {
        "quick": quick, "n_steps": two.n_steps,
        "one_rail_dofs": one.model.n_dof, "two_rail_dofs": two.model.n_dof,
        "one_rail_half_bandwidth": floors["one rail"][2],
        "two_rail_half_bandwidth": floors["two rails"][2],
        "kernel_step_seconds": kernel, "band_solve_step_seconds": floor,
        "two_over_one_rail": pair_ratio, "kernel_over_band_solve": floor_ratio,
        "other_cores_busy": load.foreign_cores, "memory": memory,
        "environment": common.environment(),
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
