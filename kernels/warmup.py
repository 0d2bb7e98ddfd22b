"""Compile the kernels into Numba's on-disk cache before the first run.

    python -m railsweep.kernels.warmup [--jobs N]

A cold cache (after an install or a change of the kernels' sources) costs minutes of
compilation in the first run that calls each kernel. This module pays it up front, in groups
that run in their own processes so that a machine with two cores compiles two groups at once:

- ``single``: the single-run integrator (:func:`railsweep.kernels.integrate.run_smw` and its
  helpers), through a short :func:`railsweep.kernels.simulate` on discrete supports, and the
  summaries' zero-phase filter (:mod:`railsweep.kernels.filters`);
- ``batched``: the batched kernel (:func:`railsweep.kernels.batched.run_smw_batch`), through a
  short batch of two realisations;
- ``reference``: the helpers of the reference solver and of the moving window (element
  couplings, banded products), through a short reference run and a windowed run;
- ``lateral``: the lateral time-domain kernel (:func:`railsweep.kernels.lateral_run.run_lateral`),
  through a few steps of the benchmark bogie over a short lateral track.

Each group is a few runs of a quarter bogie over a metre of track (the lateral group: a few
steps of a bogie); a group compiles what it calls, whatever the contact law or integrator of a
later run (they are run-time codes, not types). `make venv` runs this after installing, so that the first `railsweep run` loads the
kernels instead of compiling them, and `make test` runs it before the tests.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

GROUPS = ("single", "batched", "reference", "lateral")
SHORT = dict(evaluation_length=0.6, run_in=0.0, boundary=1.0)   # [m] a run of a few ms


def _model():
    from . import presets
    return presets.track("ballasted_uic60"), presets.vehicle("quarter_bogie")


def warm(group: str) -> None:
    """Compile (or load) the kernels of one group in this process."""
    from .drive import simulate_batch
    from .solve import simulate
    track, vehicle = _model()
    if group == "single":
        import numpy as np

        from .filters import MIN_FILTERED_ROWS, butterworth_lowpass
        simulate(track, vehicle, 50.0, **SHORT)
        butterworth_lowpass(np.zeros((2 * MIN_FILTERED_ROWS, 1)), 1e-3, 20.0)
    elif group == "batched":
        simulate_batch(track, vehicle, 50.0, irregularities=[None, None], **SHORT)
    elif group == "reference":
        simulate(track, vehicle, 50.0, solver="reference", **SHORT)
        simulate(track, vehicle, 50.0, moving_window="auto", **SHORT)
    elif group == "lateral":
        _warm_lateral()
    else:
        raise ValueError(f"warm-up group {group!r}: accepted: {', '.join(GROUPS)}")


def _warm_lateral() -> None:
    """A few steps of the benchmark bogie on a short lateral track (the kernel's one signature)."""
    from .lateral_run import bogie_vehicle, run_lateral
    from .lateral_track import LateralTrack
    from .lateral_vehicles import benchmark_bogie
    from .presets import UIC60
    vehicle = bogie_vehicle(benchmark_bogie(0.2))
    track = LateralTrack(rail=UIC60, rails=2, n_supports=12)
    run_lateral(vehicle, track, 30.0, 1e-3, 5, 4.0, 50e3, friction_coefficient=0.3)


def warm_all(jobs: int = 2, out=None) -> float:
    """Every group, ``jobs`` processes at a time (1: in this process, one after the other);
    returns the wall time [s]."""
    out = sys.stderr if out is None else out
    start = time.perf_counter()
    if jobs <= 1:
        for group in GROUPS:
            warm(group)
    else:
        pending = list(GROUPS)
        running = []
        while pending or running:
            while pending and len(running) < jobs:
                group = pending.pop(0)
                running.append((group, subprocess.Popen(
                    [sys.executable, "-m", "railsweep.kernels.warmup", "--group", group])))
            group, process = running.pop(0)
            if process.wait() != 0:
                raise RuntimeError(f"warm-up group {group} failed (exit {process.returncode})")
    from . import cache
    seconds = time.perf_counter() - start
    print(f"kernels compiled in {seconds:.0f} s: {cache.cached_functions()} of the "
          f"{cache.cacheable_functions()} cacheable kernel functions are in the cache (the "
          f"others compile on first use)", file=out)
    return seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m railsweep.kernels.warmup",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2,
                        help="groups compiled at once, each in its own process (default 2)")
    parser.add_argument("--group", choices=GROUPS, help="compile one group in this process")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"argument --jobs: expected an integer >= 1, got {args.jobs}")
    if args.group:
        warm(args.group)
        return 0
    warm_all(args.jobs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
