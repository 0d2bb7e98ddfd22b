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
``lateral`` option (one-way, the study's), without it, and with it two-way coupled
(``coupling="two_way"``: the vertical and lateral runs repeated until the load transfer settles,
kernels/coupling.py), in rounds that run the three calls in rotated order (5 rounds, 3 with
``--quick``) after a warm-up call of each; the median of the per-round ratios.
Inside the lateral call, ``coupling.run_batch_from_vertical`` (the lateral run: its inputs, the
kernel, the result) and ``lateral_run._call_kernel`` (the kernel, summed over the segments of a
windowed run) are timed too. The lateral run takes the study's window choice as the pipeline
does (``lateral_window``: where the lateral window is shorter than the track). For diagnosis,
the lateral kernel per step on the whole lateral track against its floor: one bare banded solve of the same step matrix
(``banded.band_solve`` with the kernel's factor, n_steps solves in one njit loop, the
right-hand side copied back each time; the copy is timed too); and where a kernel step goes:
the kernel run once more with its counts (condensed solves, flange contact-set repeats,
influence columns, re-solved rows), and its passes timed alone over as many steps in njit loops
on the run's own bands (the predictor: b and y = S0^-1 b, ``mass_product``, ``add_band_rows``,
``forward_substitute`` and ``back_substitute_into``; Newmark's update, ``advance_track``; the recording, ``_record``),
the re-solve of u1 estimated from its rows at the bare solve's cost per row, and the rest of
the step (influence columns, the condensed contact with its flange and saturation iterations,
the vehicle, HHT's two passes over the last step's right-hand side) what remains of the
kernel's time. The lateral run takes the vertical run's integrator (the study's HHT-alpha).

Points: 220 km/h (the grid's last speed; the issue's 3.3x was measured there) and, without
``--quick``, 120 km/h (its first: more steps over the same track, the same vertical window).

The lateral moving window (``run_lateral(..., moving_window="auto")``, a study's default on a
uniform track): the lateral run
alone of the Manchester car at 216 km/h, constant wheel loads of 70 kN and an alignment profile,
over the same steps (the car travels ~60 m, ~30 m with ``--quick``) on lateral tracks of two
lengths under ballasted_uic60, windowed and on the whole track, in alternated rounds (process
CPU time of ``run_lateral``, medians): the window's cost on the long track over the short one
(a run's cost set by the vehicle, not the track) and the window against the whole track.

The batch (``lateral_run.run_lateral_batch``: a study cell's realisations stepped together, the
realisations innermost in the banded passes): 16 lateral runs of the Manchester car at 216 km/h
on the whole ~180 m lateral track and on its lateral window, each with its own alignment and
wheel loads (the vertical runs' Q(t) replaced by constant loads drawn per wheel), stepped
together against the same runs one by one, in alternated rounds (process CPU, medians).

Target (issue 25): with the lateral run, the call costs <= 2.5x the vertical run alone.
Section ``lateral`` of benchmarks/results.json.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common  # noqa: E402
from bench_kernel import repeated_band_solves, repeated_copies  # noqa: E402

from railsweep.kernels import coupling, lateral_run, simulate  # noqa: E402
from railsweep.kernels import banded  # noqa: E402
from railsweep.kernels.banded import band_factor  # noqa: E402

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
    """Wrap ``coupling.run_batch_from_vertical`` (the lateral runs of a ``simulate`` call, which
    ``coupling.lateral_pass`` makes) and ``lateral_run._call_kernel`` so every call's process
    CPU time [s] is appended to the yielded dict's lists."""
    places = {"lateral_runs": (coupling, "run_batch_from_vertical"), "_call_kernel": (lateral_run, "_call_kernel")}
    originals = {name: getattr(module, attribute) for name, (module, attribute) in places.items()}
    times = {name: [] for name in places}

    def timer(name, original):
        def timed(*args, **kwargs):
            start = time.process_time()
            value = original(*args, **kwargs)
            times[name].append(time.process_time() - start)
            return value
        return timed

    for name, (module, attribute) in places.items():
        setattr(module, attribute, timer(name, originals[name]))
    try:
        yield times
    finally:
        for name, (module, attribute) in places.items():
            setattr(module, attribute, originals[name])


def timed_call(track, vehicle, kwargs):
    """(result, process CPU seconds) of one simulate call."""
    start = time.process_time()
    result = simulate(track, vehicle, **kwargs)
    seconds = time.process_time() - start
    if not result.ok or (result.lateral is not None and not result.lateral.ok):
        reason = result.reason if not result.ok else result.lateral.reason
        raise RuntimeError(f"benchmark run failed: {reason}")
    return result, seconds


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
    repeated_band_solves(factor, rhs, 2)
    repeated_copies(rhs, 2)
    start = time.process_time()
    repeated_band_solves(factor, rhs, n_steps)
    solves = time.process_time() - start
    start = time.process_time()
    repeated_copies(rhs, n_steps)
    copies = time.process_time() - start
    return (solves - copies) / n_steps, model.n_dof, model.half_bandwidth


@njit   # not cached: Numba's cache would keep the kernels' code it inlines after they change
def _predictor_passes(factor, mass_diagonals, damping_rows, inertia, viscous, n_steps):
    rhs, forward, solution = np.empty(inertia.size), np.empty(inertia.size), np.empty(inertia.size)
    for _ in range(n_steps):
        banded.mass_product(mass_diagonals, inertia, rhs)
        banded.add_band_rows(damping_rows, viscous, rhs)
        banded.forward_substitute(factor, rhs, forward)
        banded.back_substitute_into(factor, forward, solution)
    return solution


@njit(cache=True)
def _update_passes(displacement, n_steps, dt):
    n = displacement.size
    u, v, a = np.zeros(n), np.zeros(n), np.zeros(n)
    inertia, viscous = np.empty(n), np.empty(n)
    c0, c1 = 4.0 / dt**2, 2.0 / dt
    history = lateral_run.history_coefficients(c0, c1, 4.0 / dt, 1.0, 1.0, 0.0, 0.0)
    for _ in range(n_steps):
        u[:] = 0.0   # the same work every pass, the state kept from growing
        lateral_run.advance_track(displacement, u, v, a, inertia, viscous, c0, 4.0 / dt, 1.0, dt, 0.5, history)
    return inertia


def step_split(result, options, floor: float) -> dict:
    """The lateral kernel's counts per step and its passes timed alone, process CPU [s/step]."""
    setup = result.setup
    start, loads = lateral_run.vertical_wheel_loads(result, options.vehicle)
    lateral_setup = lateral_run.prepare_lateral(
        options.vehicle, lateral_run.lateral_track_like(setup.track), setup.speed, setup.dt, loads.shape[0] - 1,
        start, loads, rail_profiles=options.rail_profiles, friction_coefficient=options.friction_coefficient,
        initial=options.initial, flange_contact=options.flange_contact, alpha=setup.alpha,
        load_transfer=options.load_transfer)
    n_steps = lateral_setup.n_steps
    counts = np.zeros(len(lateral_run.COUNTS), np.int64)
    begin = time.process_time()
    status, out_force, out_rail, out_vehicle, *_ = lateral_run._run_kernel([lateral_setup], counts)
    status = status[0]
    kernel = (time.process_time() - begin) / n_steps
    model = lateral_setup.model
    stiffness, mass, damping = (np.ascontiguousarray(band) for band in model.lower_bands())
    dt = lateral_setup.dt
    factor, _ = band_factor(stiffness + 4.0 / dt**2 * mass + 2.0 / dt * damping)
    damping_rows = banded.band_rows(damping)
    rng = np.random.default_rng(1)
    inertia, viscous = rng.standard_normal((2, model.n_dof))
    displacement = 1e-4 * rng.standard_normal(model.n_dof)
    p = np.zeros(2 * lateral_setup.loads.shape[1])
    u, uv = np.zeros((model.n_dof, 1)), np.zeros(options.vehicle.n_dof)
    record = lambda: [lateral_run._record(t, 0, p, u, uv, uv, uv, lateral_setup.dofs[t],  # noqa: E731
                                          lateral_setup.shapes[t], lateral_setup.flexibility[t], out_force,
                                          out_rail, out_vehicle) for t in range(n_steps)]
    parts = {}
    for name, call in (("predictor", lambda: _predictor_passes(factor, np.ascontiguousarray(mass.T), damping_rows, inertia,
                                                      viscous, n_steps)),
                       ("update", lambda: _update_passes(displacement, n_steps, dt))):
        call()
        begin = time.process_time()
        call()
        parts[name] = (time.process_time() - begin) / n_steps
    record()
    begin = time.process_time()
    record()
    python_loop = (time.process_time() - begin) / n_steps   # _record called from Python: an upper bound
    per_step = {name: int(value) / n_steps for name, value in zip(lateral_run.COUNTS, counts)}
    parts["resolve (est.)"] = per_step["resolved_rows"] * floor / (2 * model.n_dof)
    parts["rest"] = kernel - sum(parts.values())
    return {"kernel_s_per_step": kernel, "status": int(status), "counts_per_step": per_step,
            "parts_s_per_step": parts, "record_from_python_s_per_step": python_loop}


def measure(speed_kmh: float, rounds: int) -> dict:
    track, vehicle, kwargs = run_inputs(speed_kmh)
    vertical_kwargs = {key: value for key, value in kwargs.items() if key != "lateral"}
    two_way_kwargs = {**kwargs, "lateral": dataclasses.replace(kwargs["lateral"], coupling="two_way")}
    calls = {"lateral": kwargs, "vertical": vertical_kwargs, "two_way": two_way_kwargs}
    for options in calls.values():               # compile / load every path once
        timed_call(track, vehicle, options)
    seconds = {name: [] for name in calls}
    parts = {"lateral_runs": [], "_call_kernel": []}
    result = passes = None
    names = list(calls)
    with common.LoadMonitor() as load:
        for round_ in range(rounds):
            shift = round_ % len(names)           # each call first, second and last in turn
            for name in names[shift:] + names[:shift]:
                with lateral_timers() as times:
                    outcome, cpu = timed_call(track, vehicle, calls[name])
                seconds[name].append(cpu)
                if name == "lateral":
                    result = outcome
                    for part in parts:
                        parts[part].append(sum(times[part]))
                elif name == "two_way":
                    passes = outcome.lateral.passes
    ratios = np.array(seconds["lateral"]) / np.array(seconds["vertical"])
    two_way_ratios = np.array(seconds["two_way"]) / np.array(seconds["vertical"])
    lateral = result.lateral
    n_steps = lateral.time.size - 1
    floor, n_dof, half_bandwidth = solve_floor(result, n_steps)
    kernel = float(np.median(parts["_call_kernel"]))
    entry = {
        "speed_kmh": speed_kmh, "realisation": REALISATION, "steps": n_steps,
        "lateral_track_dofs": n_dof, "lateral_half_bandwidth": half_bandwidth,
        "moving_window": str(kwargs.get("moving_window")),
        "lateral_window": lateral.window or "the whole lateral track",
        "with_lateral_s": float(np.median(seconds["lateral"])),
        "vertical_s": float(np.median(seconds["vertical"])),
        "ratio": float(np.median(ratios)), "ratios": ratios.tolist(),
        "two_way_s": float(np.median(seconds["two_way"])), "two_way_passes": passes,
        "two_way_ratio": float(np.median(two_way_ratios)), "two_way_ratios": two_way_ratios.tolist(),
        "lateral_run_s": float(np.median(parts["lateral_runs"])),
        "lateral_kernel_s": kernel,
        "lateral_kernel_us_per_step": kernel / n_steps * 1e6,
        "bare_solve_us_per_step": floor * 1e6,
        "kernel_over_bare_solve": kernel / n_steps / floor,
        "steps_in_flange_contact": int(np.count_nonzero(np.any(lateral.flange_force != 0.0, axis=1))),
        "load": load.as_dict(),
    }
    print(f"\n{speed_kmh:g} km/h, realisation {REALISATION}: {n_steps} steps, lateral track {n_dof} DOFs "
          f"(half bandwidth {half_bandwidth}), vertical run on the moving window: {entry['moving_window']}, "
          f"lateral run on {entry['lateral_window']}; "
          f"{entry['steps_in_flange_contact']} steps with a flange in contact")
    common.table(["round", "with lateral s", "vertical alone s", "ratio", "two-way s", "two-way ratio"],
                 [[r + 1, a, b, a / b, c, c / b] for r, (a, b, c) in
                  enumerate(zip(seconds["lateral"], seconds["vertical"], seconds["two_way"]))])
    print(f"median: with lateral {entry['with_lateral_s']:.2f} s, vertical alone {entry['vertical_s']:.2f} s, "
          f"ratio {entry['ratio']:.3f} (target <= {TARGET_RATIO}: {common.verdict(entry['ratio'] <= TARGET_RATIO)})")
    print(f"two-way coupled ({passes} passes of both runs): {entry['two_way_s']:.2f} s, "
          f"{entry['two_way_ratio']:.3f}x the vertical run alone (no target: each pass is a vertical and a "
          f"lateral run)")
    print(f"the lateral run {entry['lateral_run_s']:.2f} s: kernel {kernel:.2f} s "
          f"({entry['lateral_kernel_us_per_step']:.1f} us/step = {entry['kernel_over_bare_solve']:.2f}x one bare "
          f"banded solve of the whole lateral track's step matrix, {entry['bare_solve_us_per_step']:.1f} us), its inputs and result "
          f"{entry['lateral_run_s'] - kernel:.2f} s")
    if not hasattr(lateral_run, "COUNTS"):    # an earlier revision's kernel, without its counts
        print("(this code's lateral kernel counts no work: no split of its step)")
        print(load.line())
        return entry
    split = step_split(result, kwargs["lateral"], floor)
    entry["step_split"] = split
    counts = split["counts_per_step"]
    print(f"a kernel step ({split['kernel_s_per_step'] * 1e6:.1f} us, the kernel run again with its counts): "
          f"{counts['condensed_solves']:.4f} condensed solves, {counts['flange_repeats']:.4f} flange contact-set "
          f"repeats, {counts['influence_columns']:.3f} influence columns, {counts['resolved_rows']:.0f} of "
          f"{n_dof} rows re-solved")
    words = {"predictor": "b = M h_m + C h_c and y = S0^-1 b (the predictor's passes, timed alone)",
             "update": "Newmark's update with the next history terms (advance_track, timed alone)",
             "resolve (est.)": "u1 from y over the re-solved rows (at the bare solve's cost per row)",
             "rest": "the rest: columns, condensation, contact / flange solves, vehicle, recording"}
    common.table(["part", "us/step", "share"],
                 [[words[name], value * 1e6, value / split["kernel_s_per_step"]]
                  for name, value in split["parts_s_per_step"].items()])
    print(f"(recording alone, _record called from a Python loop: at most "
          f"{split['record_from_python_s_per_step'] * 1e6:.2f} us/step with the call's overhead)")
    print(load.line())
    return entry


def alternated_medians(calls: dict, rounds: int) -> dict:
    """The median process CPU seconds of each call, over ``rounds`` rounds that run every call,
    the order reversed every other round."""
    times = {key: [] for key in calls}
    for r in range(rounds):
        for key in (list(calls) if r % 2 == 0 else list(calls)[::-1]):
            start = time.process_time()
            calls[key]()
            times[key].append(time.process_time() - start)
    return {key: float(np.median(values)) for key, values in times.items()}


WINDOW_TRACK_SUPPORTS = (300, 1200)   # ~180 m and ~720 m of lateral track, both longer than the window
WINDOW = "auto"                        # the default tolerance, a study's


def window_costs(quick: bool, rounds: int) -> dict:
    """CPU seconds of the lateral run windowed and on the whole track, on both track lengths
    (module docstring), and their ratios."""
    from railsweep.kernels import irregularity, lateral_vehicles, presets
    vehicle = lateral_vehicles.lateral_vehicle("benchmark_car", 0.15)
    n_steps = 5000 if quick else 10000
    rng = np.random.default_rng(3)
    calls = {}
    for supports in WINDOW_TRACK_SUPPORTS:
        track = presets.track("ballasted_uic60", n_supports=supports).replace(rails=2, sleeper_mass=320.0,
                                                                              sleeper_roll_inertia=180.0)
        lateral_track = lateral_run.lateral_track_like(track)
        values = np.convolve(rng.normal(0.0, 1e-3, int(track.total_length / 0.05)), np.ones(60) / 60, "same") * 6
        profile = irregularity.RailProfile(0.0, 0.05, values)
        for window in (WINDOW, None):
            calls[(supports, window)] = (lambda lt=lateral_track, p=profile, w=window: lateral_run.run_lateral(
                vehicle, lt, 60.0, 1e-4, n_steps, 30.0, 70e3, rail_profiles=(p, p), moving_window=w))
    plans = {}
    for (supports, window), call in calls.items():
        result = call()                                   # warm-up
        if window is not None:
            plans[f"{supports} supports"] = result.window or "the whole track (no shorter window)"
    median = alternated_medians(calls, rounds)
    short, long = WINDOW_TRACK_SUPPORTS
    out = {"n_steps": n_steps, "seconds": {f"{s} supports, {'window' if w else 'whole track'}": t
                                           for (s, w), t in median.items()},
           "plans": plans,
           "window_long_over_short": median[(long, WINDOW)] / median[(short, WINDOW)],
           "window_over_whole_short": median[(short, WINDOW)] / median[(short, None)],
           "window_over_whole_long": median[(long, WINDOW)] / median[(long, None)]}
    print(f"\nlateral moving window, {n_steps} steps at 216 km/h (CPU s, median of {rounds}):")
    for name, plan in plans.items():
        print(f"  {name}: {plan}")
    for name, value in out["seconds"].items():
        print(f"  {name:32s} {value:.3f}")
    print(f"  window: long track / short track {out['window_long_over_short']:.3f}; window / whole track "
          f"{out['window_over_whole_short']:.3f} (short), {out['window_over_whole_long']:.3f} (long)")
    return out



BATCH_REALISATIONS = 16   # the lateral runs of one cell stepped together, as a study's batch runs them


def batch_costs(quick: bool, rounds: int) -> dict:
    """CPU seconds of BATCH_REALISATIONS lateral runs stepped together
    (``lateral_run.run_lateral_batch``, as a study cell's) against the same runs one by one, on
    the whole ~180 m lateral track and on the lateral window (module docstring), and their
    ratios."""
    from railsweep.kernels import irregularity, lateral_vehicles, presets
    vehicle = lateral_vehicles.lateral_vehicle("benchmark_car", 0.15)
    n_steps = 2500 if quick else 5000
    track = presets.track("ballasted_uic60", n_supports=WINDOW_TRACK_SUPPORTS[0]).replace(
        rails=2, sleeper_mass=320.0, sleeper_roll_inertia=180.0)
    rng = np.random.default_rng(5)
    first = None
    setups = []
    for _ in range(BATCH_REALISATIONS):
        values = np.convolve(rng.normal(0.0, 1e-3, int(track.total_length / 0.05)), np.ones(60) / 60, "same") * 6
        profile = irregularity.RailProfile(0.0, 0.05, values)
        loads = 70e3 * (1.0 + 0.1 * rng.standard_normal(2 * vehicle.n_wheelsets))
        if first is None:
            first = lateral_run.prepare_lateral(vehicle, lateral_run.lateral_track_like(track), 60.0, 1e-4, n_steps,
                                                30.0, loads, rail_profiles=(profile, profile), alpha=-0.1)
            setups.append(first)
        else:
            setups.append(lateral_run.with_realisation(first, loads, (profile, profile)))
    calls = {}
    for window in (None, 1e-3):
        calls[("together", window)] = lambda w=window: lateral_run.run_lateral_batch(setups, w)
        calls[("one by one", window)] = lambda w=window: [lateral_run.run_lateral_batch([s], w) for s in setups]
    for call in calls.values():
        call()                                            # warm-up
    median = alternated_medians(calls, rounds)
    per_step = {key: value / (BATCH_REALISATIONS * n_steps) for key, value in median.items()}
    out = {"realisations": BATCH_REALISATIONS, "n_steps": n_steps,
           "us_per_realisation_step": {f"{how}, {'window' if w else 'whole track'}": t * 1e6
                                       for (how, w), t in per_step.items()},
           "together_over_alone_whole": median[("together", None)] / median[("one by one", None)],
           "together_over_alone_window": median[("together", 1e-3)] / median[("one by one", 1e-3)]}
    print(f"\n{BATCH_REALISATIONS} lateral runs stepped together vs one by one, {n_steps} steps at 216 km/h "
          f"(CPU, median of {rounds}):")
    for name, value in out["us_per_realisation_step"].items():
        print(f"  {name:32s} {value:6.1f} us per realisation-step")
    print(f"  together / one by one: {out['together_over_alone_whole']:.3f} (whole track), "
          f"{out['together_over_alone_window']:.3f} (window)")
    return out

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
          f"(target <= {TARGET_RATIO}: {common.verdict(first['ratio'] <= TARGET_RATIO)}); two-way coupled "
          f"{first['two_way_ratio']:.3f} ({first['two_way_passes']} passes)")
    section["window"] = window_costs(bool(args.quick), rounds)
    section["batch"] = batch_costs(bool(args.quick), rounds)
    section["environment"] = common.environment()
    common.write_results("lateral", section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
