"""The lateral run's cost: one run of studies/hsr_lateral_envelope.toml with its lateral run
against the same run without it (the vertical run alone), measured side by side in one run.

The run is built as the pipeline builds it, ``railsweep.pipeline.build.build(spec, point)`` of
the study loaded by ``railsweep.pipeline.study.load_study``: realisation 0 at a speed of the
grid (the two-rail benchmark car, ballasted_uic60, HHT-alpha, Hertz, FRA class 6 vertical,
cross-level and alignment profiles 3-25 m, the vertical run on the moving window; with the
``lateral=`` option the Manchester car's 15-DOF lateral subsystem on the full two-rail lateral
track with flange contact, one-way coupled through each wheel's Q(t)).

    python benchmarks/bench_lateral.py [--quick] [--wait-quiet SECONDS]

Measured: the process CPU time (``time.process_time``) of the whole ``simulate`` call, with the
``lateral`` option and without it, in alternated rounds (the order flipped every round; 5
rounds, 3 with ``--quick``) after a warm-up call of each; the median of the per-round ratios.
Inside the lateral call, ``lateral_run.run_from_vertical`` (the lateral run: its inputs, the
kernel, the result) and ``lateral_run._run_kernel`` (the kernel) are timed too. For diagnosis,
the lateral kernel per step against its floor: one bare banded solve of the same step matrix
(``banded.band_solve`` with the kernel's factor, n_steps solves in one njit loop, the
right-hand side copied back each time; the copy is timed too).

Points: 220 km/h (the grid's last speed; the issue's 3.3x was measured there) and, without
``--quick``, 120 km/h (its first: more steps over the same track, the same vertical window).

Target (issue 25): with the lateral run, the call costs <= 2.5x the vertical run alone.
Section ``lateral`` of benchmarks/results.json.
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

from railsweep.kernels import lateral_run, simulate  # noqa: E402
from railsweep.kernels.banded import band_factor, band_solve  # noqa: E402

STUDY = common.REPO / "studies" / "hsr_lateral_envelope.toml"
TARGET_RATIO = 2.5
SPEEDS_KMH = (220.0, 120.0)       # --quick: the first only
REALISATION = 0


def run_inputs(speed_kmh: float):
    """(track, vehicle, keyword arguments with ``lateral``) of realisation 0 at ``speed_kmh``
    of the envelope study, through the pipeline's build."""
    from railsweep.pipeline.build import build
    from railsweep.pipeline.space import RunSpace
    from railsweep.pipeline.study import load_study
    spec = load_study(STUDY)
    space = RunSpace(spec)
    speeds = list(space.dims[space.names.index("speed_kmh")].values)
    index = [0] * len(space.names)
    index[space.names.index("speed_kmh")] = speeds.index(speed_kmh)
    index[space.names.index("realisation")] = REALISATION
    track, vehicle, kwargs = build(spec, space.point(tuple(index)))
    if "lateral" not in kwargs:
        raise RuntimeError(f"{STUDY.name} built no lateral option")
    return track, vehicle, kwargs


@contextlib.contextmanager
def lateral_timers():
    """Wrap ``lateral_run.run_from_vertical`` and ``lateral_run._run_kernel`` so every call's
    process CPU time [s] is appended to the yielded dict's lists."""
    names = ("run_from_vertical", "_run_kernel")
    originals = {name: getattr(lateral_run, name) for name in names}
    times = {name: [] for name in names}

    def timer(name, original):
        def timed(*args, **kwargs):
            start = time.process_time()
            value = original(*args, **kwargs)
            times[name].append(time.process_time() - start)
            return value
        return timed

    for name, original in originals.items():
        setattr(lateral_run, name, timer(name, original))
    try:
        yield times
    finally:
        for name, original in originals.items():
            setattr(lateral_run, name, original)


def timed_call(track, vehicle, kwargs):
    """(result, process CPU seconds) of one simulate call."""
    start = time.process_time()
    result = simulate(track, vehicle, **kwargs)
    seconds = time.process_time() - start
    if not result.ok or (result.lateral is not None and not result.lateral.ok):
        reason = result.reason if not result.ok else result.lateral.reason
        raise RuntimeError(f"benchmark run failed: {reason}")
    return result, seconds


@njit(cache=True)
def _bare_solves(factor, rhs, n_steps):
    """n_steps banded solves with the same factor, rhs copied back before each (kept from
    drifting to subnormals); returns the last solution."""
    work = rhs.copy()
    for _ in range(n_steps):
        work[:] = rhs
        band_solve(factor, work)
    return work


@njit(cache=True)
def _bare_copies(rhs, n_steps):
    work = rhs.copy()
    for _ in range(n_steps):
        work[:] = rhs
    return work


def solve_floor(result, n_steps: int) -> float:
    """Process CPU seconds per step of one bare banded solve of the lateral run's step matrix
    (K + c0 M + c1 C, Newmark average acceleration at the run's dt), the copy back left out."""
    from railsweep.kernels.lateral_track import assemble_lateral
    setup = result.setup
    model = assemble_lateral(lateral_run.lateral_track_like(setup.track))
    stiffness, mass, damping = model.lower_bands()
    dt = setup.dt
    factor, ok = band_factor(np.ascontiguousarray(stiffness + 4.0 / dt**2 * mass + 2.0 / dt * damping))
    if not ok:
        raise RuntimeError("the lateral step matrix is not positive definite")
    rhs = np.random.default_rng(0).standard_normal(model.n_dof) * 1e-4
    _bare_solves(factor, rhs, 2)
    _bare_copies(rhs, 2)
    start = time.process_time()
    _bare_solves(factor, rhs, n_steps)
    solves = time.process_time() - start
    start = time.process_time()
    _bare_copies(rhs, n_steps)
    copies = time.process_time() - start
    return (solves - copies) / n_steps, model.n_dof, model.half_bandwidth


def measure(speed_kmh: float, rounds: int) -> dict:
    track, vehicle, kwargs = run_inputs(speed_kmh)
    vertical_kwargs = {key: value for key, value in kwargs.items() if key != "lateral"}
    calls = {"lateral": kwargs, "vertical": vertical_kwargs}
    for options in calls.values():               # compile / load every path once
        timed_call(track, vehicle, options)
    seconds = {"lateral": [], "vertical": []}
    parts = {"run_from_vertical": [], "_run_kernel": []}
    result = None
    with common.LoadMonitor() as load:
        for round_ in range(rounds):
            order = ("lateral", "vertical") if round_ % 2 == 0 else ("vertical", "lateral")
            for name in order:
                with lateral_timers() as times:
                    outcome, cpu = timed_call(track, vehicle, calls[name])
                seconds[name].append(cpu)
                if name == "lateral":
                    result = outcome
                    for part in parts:
                        parts[part].append(sum(times[part]))
    ratios = np.array(seconds["lateral"]) / np.array(seconds["vertical"])
    lateral = result.lateral
    n_steps = lateral.time.size - 1
    floor, n_dof, half_bandwidth = solve_floor(result, n_steps)
    kernel = float(np.median(parts["_run_kernel"]))
    entry = {
        "speed_kmh": speed_kmh, "realisation": REALISATION, "steps": n_steps,
        "lateral_track_dofs": n_dof, "lateral_half_bandwidth": half_bandwidth,
        "moving_window": str(kwargs.get("moving_window")),
        "with_lateral_s": float(np.median(seconds["lateral"])),
        "vertical_s": float(np.median(seconds["vertical"])),
        "ratio": float(np.median(ratios)), "ratios": ratios.tolist(),
        "lateral_run_s": float(np.median(parts["run_from_vertical"])),
        "lateral_kernel_s": kernel,
        "lateral_kernel_us_per_step": kernel / n_steps * 1e6,
        "bare_solve_us_per_step": floor * 1e6,
        "kernel_over_bare_solve": kernel / n_steps / floor,
        "steps_in_flange_contact": int(np.count_nonzero(np.any(lateral.flange_force != 0.0, axis=1))),
        "load": load.as_dict(),
    }
    print(f"\n{speed_kmh:g} km/h, realisation {REALISATION}: {n_steps} steps, lateral track {n_dof} DOFs "
          f"(half bandwidth {half_bandwidth}), vertical run on the moving window: {entry['moving_window']}; "
          f"{entry['steps_in_flange_contact']} steps with a flange in contact")
    common.table(["round", "with lateral s", "vertical alone s", "ratio"],
                 [[r + 1, a, b, a / b] for r, (a, b) in enumerate(zip(seconds["lateral"], seconds["vertical"]))])
    print(f"median: with lateral {entry['with_lateral_s']:.2f} s, vertical alone {entry['vertical_s']:.2f} s, "
          f"ratio {entry['ratio']:.3f} (target <= {TARGET_RATIO}: {common.verdict(entry['ratio'] <= TARGET_RATIO)})")
    print(f"the lateral run {entry['lateral_run_s']:.2f} s: kernel {kernel:.2f} s "
          f"({entry['lateral_kernel_us_per_step']:.1f} us/step = {entry['kernel_over_bare_solve']:.2f}x one bare "
          f"banded solve of its step matrix, {entry['bare_solve_us_per_step']:.1f} us), its inputs and result "
          f"{entry['lateral_run_s'] - kernel:.2f} s")
    print(load.line())
    return entry


def main(argv=None) -> int:
    args = common.start(__doc__, "lateral run: simulate with lateral vs the vertical run alone", argv)
    rounds = 3 if args.quick else 5
    speeds = SPEEDS_KMH[:1] if args.quick else SPEEDS_KMH
    section = {"points": {}, "target_ratio": TARGET_RATIO, "rounds": rounds, "quick": bool(args.quick)}
    for speed in speeds:
        section["points"][f"{speed:g} km/h"] = measure(speed, rounds)
    first = section["points"][f"{speeds[0]:g} km/h"]
    section["ratio"] = first["ratio"]
    print(f"\nwith the lateral run / the vertical run alone at {speeds[0]:g} km/h: {first['ratio']:.3f} "
          f"(target <= {TARGET_RATIO}: {common.verdict(first['ratio'] <= TARGET_RATIO)})")
    section["environment"] = common.environment()
    common.write_results("lateral", section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
