"""Start-up time of the ``railsweep`` command: ``--help``, ``--version`` and ``status STORE``,
each in a fresh process, against the target of 1 s; and the fixed cost of ``railsweep run``.

    python benchmarks/bench_startup.py [--repeat 7] [--store PATH] [--run-rounds 3] [--no-run]
                                       [--quick] [--wait-quiet SECONDS]
                                       [--one-run-rounds 5]

``--quick``: 3 runs per command, one ``railsweep run`` round and 3 one-run rounds.

Without ``--store`` a study store is made for ``status`` in a temporary directory: the template
of studies/quick.toml (metadata, coordinates, no runs computed), which is what ``status``
reads. Each command runs ``--repeat`` times alternating with the others (this VM's speed drifts
within minutes); the median and the range are printed, and the modules the process imported
that the command does not need (numba, scipy, xarray, dask) are named. Nothing is asserted.

``railsweep run`` (#16: fixed cost of a 1-run study <= 3 s on 2 cores): in ``--run-rounds``
rounds, each made of three adjacent measurements (this VM's speed drifts within minutes):

1. the in-process task time of a 1-run study of the standard case (benchmarks/README.md:
   full_car_hs, ballasted_uic60, 300 km/h, 60 m window, dt 5e-5 s), ``run.run_batch`` on a
   warm Numba cache, as bench_throughput measures it;
2. ``railsweep run`` of that 1-run study (``--workers 2 --fresh``): wall time; its fixed cost is
   wall - (1) (interpreter, imports, store, the batch's own Numba cache load, shutdown);
3. ``railsweep run`` of a 2-run copy in 2 batches with 2 workers (the cluster path: a
   LocalCluster of 2 processes, one batch each): wall - (1) is that path's fixed cost.

A ``sitecustomize`` on the commands' PYTHONPATH logs, per process, when the pipeline's
start-up phases (store plan, Numba warm-up, cluster start, template, store install, batches,
cluster close) begin and end, relative to the process's start; the median round's phases are
printed. Results (the commands' medians too) go to benchmarks/results.json under "startup".

A user's one run (#29, target 4; ``--one-run-rounds``, 0 skips it): the issue's script
(``presets.track("ballasted_uic60", length=80.0)``, ``full_car_hs``, 83.3 m/s, Hertz) and the
README's (with ``irregularity.sample`` over ``run_length(vehicle) + 1``), each in a fresh
process on a warm Numba cache, the two alternating round by round. Each process times its
parts: the import with the presets (and the README's profile), the first ``simulate``, the first ``to_xarray``, and then a
second ``simulate`` and ``to_xarray`` of the same run (the kernel's own work: what a first call
costs beyond it is loading). Floors, each in fresh processes: the interpreter, ``import numpy,
numba``, and xarray's own first use after NumPy (``import xarray`` and one Variable, which
imports dask when it is installed). Printed: the medians against the targets (import <= 0.5 s,
simulate + to_xarray <= 1.5 s, to_xarray <= 0.1 s beyond xarray's own first use) and a verdict.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 1.0
RUN_TARGET_S = 3.0   # fixed cost of a 1-run `railsweep run` on 2 cores (#16)
ONE_RUN_TARGETS_S = {"import": 0.5, "simulate_and_to_xarray": 1.5,
                     "to_xarray_beyond_xarray": 0.1}   # a user's one run, warm cache (#29)
HEAVY = ("numba", "scipy", "xarray", "dask", "matplotlib")


def railsweep_command() -> list[str]:
    script = Path(sys.executable).with_name("railsweep")
    return [str(script)] if script.exists() else [sys.executable, "-m", "railsweep.pipeline.cli"]


def make_store(directory: Path) -> Path:
    """The template of studies/quick.toml at directory/quick.zarr (no runs computed)."""
    from railsweep.pipeline import store
    from railsweep.pipeline.execute.plan import load
    from railsweep.pipeline.space import RunSpace

    study, _ = load(ROOT / "studies" / "quick.toml")
    path = directory / "quick.zarr"
    store.create(path, RunSpace(study))
    return path


def heavy_modules(args: list[str]) -> list[str]:
    """The heavy modules a command imports (run in-process under -c with sys.modules dumped)."""
    code = ("import sys, runpy\n"
            f"sys.argv = ['railsweep'] + {args!r}\n"
            "try:\n"
            "    from railsweep.pipeline.cli import main\n"
            "    main(sys.argv[1:])\n"
            "except SystemExit:\n"
            "    pass\n"
            f"print('HEAVY', sorted(m for m in {HEAVY!r} if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    line = next((x for x in out.stdout.splitlines() if x.startswith("HEAVY")), "HEAVY ?")
    return line[len("HEAVY "):]


# sitecustomize of the measured `railsweep run` processes: when railsweep.pipeline.execute.run is
# imported, its start-up phases are wrapped to log "pid phase start end" (epoch seconds) to
# $RAILSWEEP_STARTUP_LOG, and each process logs when its interpreter started ("python") and
# when it began to exit ("exit"). Nothing else is imported or changed.
PHASE_HOOK = r'''
import os, sys, time
_T0 = time.time()
_LOG = os.environ.get("RAILSWEEP_STARTUP_LOG")
PHASES = ("plan_store", "warm_numba_cache", "connect", "_template_aside", "_create_store",
          "_run_inline", "_run_batches", "run_batch", "_log_run")


def _write(tag, start, end):
    with open(_LOG, "a") as out:
        out.write(f"{os.getpid()} {tag} {start:.3f} {end:.3f}\n")


def _wrap(owner, name, tag):
    import functools
    original = getattr(owner, name)

    @functools.wraps(original)
    def timed(*args, **kwargs):
        start = time.time()
        try:
            return original(*args, **kwargs)
        finally:
            _write(tag, start, time.time())
    setattr(owner, name, timed)


class _Finder:
    def find_spec(self, name, path, target=None):
        if name != "railsweep.pipeline.execute.run":
            return None
        import importlib.machinery
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        run_module = spec.loader.exec_module

        def exec_module(module):
            run_module(module)
            for phase in PHASES:
                if hasattr(module, phase):
                    _wrap(module, phase, phase.strip("_"))
            import distributed
            _wrap(distributed.LocalCluster, "close", "cluster_close")
        spec.loader.exec_module = exec_module
        return spec


if _LOG:
    _write("python", _T0, _T0)
    sys.meta_path.insert(0, _Finder())
    import atexit
    atexit.register(lambda: _write("exit", time.time(), time.time()))
'''


def timed_run(exe: list, toml: Path, workers: int, hook_dir: Path) -> tuple[float, list]:
    """Wall time of ``railsweep run TOML --workers N --fresh --no-progress`` and its phase log
    lines (pid, phase, start, end) [s since the command was started]."""
    log = hook_dir / "phases.log"
    log.unlink(missing_ok=True)
    env = dict(os.environ, RAILSWEEP_STARTUP_LOG=str(log),
               PYTHONPATH=os.pathsep.join(filter(None, [str(hook_dir),
                                                        os.environ.get("PYTHONPATH")])))
    start = time.perf_counter()
    epoch = time.time()
    done = subprocess.run(exe + ["run", str(toml), "--workers", str(workers), "--fresh",
                                 "--no-progress"], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"railsweep run {toml.name}: exit {done.returncode}: "
                           f"{done.stderr.strip()[-500:]}")
    rows = [line.split() for line in log.read_text().splitlines()] if log.exists() else []
    return wall, [(int(p), tag, float(a) - epoch, float(b) - epoch) for p, tag, a, b in rows]


def run_fixed_cost(rounds: int) -> dict:
    """The fixed cost of ``railsweep run`` (module docstring), median over the rounds."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import _common as common
    import bench_throughput as throughput

    exe = railsweep_command()
    walls = {"one": [], "two": []}
    tasks, phases = [], {"one": [], "two": []}
    with tempfile.TemporaryDirectory(prefix="bench_startup_run_") as tmp:
        tmp = Path(tmp)
        hook_dir = tmp / "hook"
        hook_dir.mkdir()
        (hook_dir / "sitecustomize.py").write_text(PHASE_HOOK)
        one = throughput.write_study(tmp, "startup_one", throughput.FULL_CASE,
                                     speeds=[common.SPEED_KMH], realisations=1, batch_size=1)
        two = throughput.write_study(tmp, "startup_two", throughput.FULL_CASE,
                                     speeds=[common.SPEED_KMH], realisations=2, batch_size=1)
        timed_run(exe, one, 2, hook_dir)    # compile / load what the runs need, once
        for r in range(rounds):
            serial = throughput.run_serial(one, tmp / "serial.zarr")
            tasks.append(serial["tasks_s"])
            for name, toml in (("one", one), ("two", two))[::1 if r % 2 == 0 else -1]:
                wall, rows = timed_run(exe, toml, 2, hook_dir)
                walls[name].append(wall)
                phases[name].append(rows)
            print(f"  round {r + 1}: task in-process {tasks[-1]:.2f} s; railsweep run: 1 run "
                  f"{walls['one'][-1]:.2f} s, 2 runs on 2 workers {walls['two'][-1]:.2f} s "
                  f"(load average {os.getloadavg()[0]:.1f})", flush=True)
    fixed = {name: [w - t for w, t in zip(walls[name], tasks)] for name in walls}
    out = {"rounds": rounds, "task_s": tasks, "wall_s": walls, "fixed_s": fixed}
    for name, label in (("one", "1-run study (no cluster: one batch runs in the command)"),
                        ("two", "2-run study, 2 batches on a 2-worker LocalCluster")):
        middle = int(np.argsort(fixed[name])[(rounds - 1) // 2])
        median = fixed[name][middle]
        target = "" if name != "one" else (
            f" {'pass' if median <= RUN_TARGET_S else 'over target'} (target <= "
            f"{RUN_TARGET_S:g} s)")
        print(f"fixed cost of `railsweep run`, {label}: median {median:.2f} s (rounds "
              f"{', '.join(f'{v:.2f}' for v in fixed[name])}){target}")
        print("  phases of the median round [s since the command started]:")
        for pid, tag, start, end in sorted(phases[name][middle], key=lambda row: row[2]):
            print(f"    pid {pid:7d} {tag:18s} {start:6.2f} -> {end:6.2f} ({end - start:.2f})")
        out[f"{name}_median_fixed_s"] = median
    return out


# A user's one run, timed part by part inside a fresh process (module docstring); the script
# prints one JSON line of its times [s]. {setup} makes the profile of the README's run.
ONE_RUN = r'''
import json, time
start = time.perf_counter()
from railsweep.kernels import presets, simulate, irregularity
from railsweep.kernels.simulation import run_length
track = presets.track("ballasted_uic60"{track_options})
vehicle = presets.vehicle("full_car_hs")
options = {{}}
{setup}
imported = time.perf_counter()
res = simulate(track, vehicle, speed=83.3, contact="hertz", **options)
simulated = time.perf_counter()
ds = res.to_xarray()
wrapped = time.perf_counter()
again = simulate(track, vehicle, speed=83.3, contact="hertz", **options)
simulated_again = time.perf_counter()
again.to_xarray()
wrapped_again = time.perf_counter()
print(json.dumps({{"import": imported - start, "simulate": simulated - imported,
                  "to_xarray": wrapped - simulated, "warm_simulate": simulated_again - wrapped,
                  "warm_to_xarray": wrapped_again - simulated_again, "ok": bool(res.ok)}}))
'''
ONE_RUN_CASES = {
    "issue": ONE_RUN.format(track_options=", length=80.0", setup=""),
    "readme": ONE_RUN.format(track_options="", setup=(
        "options['irregularity'] = irregularity.sample(irregularity.psd('german_low'), "
        "run_length(vehicle) + 1.0, seed=1, realisation=0, band=(3.0, 25.0))")),
}
ONE_RUN_FLOORS = {   # fresh processes: what any one run pays before railsweep's own code
    "python": "pass",
    "numpy_numba": "import numpy, numba",
    "xarray_first_use": ("import time, numpy\nstart = time.perf_counter()\nimport xarray\n"
                         "xarray.Variable('x', numpy.zeros(1))\n"
                         "print(time.perf_counter() - start)"),
}


def one_run_once(code: str) -> tuple[float, dict]:
    """Wall time of a fresh process running ``code`` and the JSON its last line printed."""
    import json
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"one run: exit {done.returncode}: {done.stderr.strip()[-500:]}")
    lines = done.stdout.strip().splitlines()
    return wall, json.loads(lines[-1]) if lines else {}


def one_run_cost(rounds: int) -> dict:
    """A user's one run in fresh processes, part by part (module docstring): medians over
    ``rounds`` alternating rounds, the floors and the verdict against ONE_RUN_TARGETS_S."""
    for code in ONE_RUN_CASES.values():   # the file cache (and the Numba cache, if cold) once
        one_run_once(code)
    parts = {name: [] for name in ONE_RUN_CASES}
    floors = {name: [] for name in ONE_RUN_FLOORS}
    for r in range(rounds):
        cases = list(ONE_RUN_CASES.items())[::1 if r % 2 == 0 else -1]
        for name, code in cases:
            wall, times = one_run_once(code)
            parts[name].append({"wall": wall, **times})
        for name, code in ONE_RUN_FLOORS.items():
            wall, value = one_run_once(code)
            floors[name].append(value if name == "xarray_first_use" else wall)
    floor = {name: statistics.median(values) for name, values in floors.items()}
    print(f"a user's one run, {rounds} alternating fresh-process rounds on a warm Numba cache "
          f"(load average {os.getloadavg()[0]:.1f}); medians [s]:")
    print(f"  floors: bare python {floor['python']:.3f}, import numpy, numba "
          f"{floor['numpy_numba']:.3f} (process wall), xarray's own first use after NumPy "
          f"{floor['xarray_first_use']:.3f}")
    out = {"rounds": rounds, "targets_s": ONE_RUN_TARGETS_S, "floors_median_s": floor}
    keys = ("wall", "import", "simulate", "to_xarray", "warm_simulate", "warm_to_xarray")
    for name, runs in parts.items():
        median = {key: statistics.median(run[key] for run in runs) for key in keys}
        median["simulate_and_to_xarray"] = statistics.median(
            run["simulate"] + run["to_xarray"] for run in runs)
        median["to_xarray_beyond_xarray"] = median["to_xarray"] - floor["xarray_first_use"]
        median["first_simulate_beyond_kernel"] = statistics.median(
            run["simulate"] - run["warm_simulate"] for run in runs)
        verdicts = {key: median[key] <= target for key, target in ONE_RUN_TARGETS_S.items()}
        print(f"  {name}: process wall {median['wall']:.2f}; import {median['import']:.3f} "
              f"(target <= {ONE_RUN_TARGETS_S['import']:g}), first simulate "
              f"{median['simulate']:.3f} (the same run again {median['warm_simulate']:.3f}), "
              f"first to_xarray {median['to_xarray']:.3f} (again "
              f"{median['warm_to_xarray']:.3f})")
        print(f"    simulate + to_xarray {median['simulate_and_to_xarray']:.3f} (target <= "
              f"{ONE_RUN_TARGETS_S['simulate_and_to_xarray']:g}); to_xarray beyond xarray's own "
              f"first use {median['to_xarray_beyond_xarray']:.3f} (target <= "
              f"{ONE_RUN_TARGETS_S['to_xarray_beyond_xarray']:g}); first simulate beyond the "
              f"run's own work {median['first_simulate_beyond_kernel']:.3f}")
        print("    verdict: " + ", ".join(f"{key} {'pass' if ok else 'over target'}"
                                          for key, ok in verdicts.items()))
        out[name] = {"median_s": median, "pass": verdicts, "rounds_s": runs}
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--store", default=None, help="an existing study store for `status`")
    parser.add_argument("--run-rounds", type=int, default=3,
                        help="rounds of the `railsweep run` fixed-cost measurement")
    parser.add_argument("--no-run", action="store_true",
                        help="skip the `railsweep run` fixed-cost measurement")
    parser.add_argument("--one-run-rounds", type=int, default=5,
                        help="rounds of a user's one run in fresh processes (0: skip it)")
    parser.add_argument("--quick", action="store_true",
                        help="3 runs per command, one `railsweep run` round, 3 one-run rounds")
    parser.add_argument("--wait-quiet", type=float, default=0.0, metavar="SECONDS",
                        help="wait up to SECONDS for the machine's CPU to be idle first")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import _common as common
    if args.quick:
        args.repeat, args.run_rounds = min(args.repeat, 3), 1
        args.one_run_rounds = min(args.one_run_rounds, 3)
    common.wait_quiet(args.wait_quiet)
    temp = None
    if args.store is None:
        temp = Path(tempfile.mkdtemp(prefix="bench_startup_"))
        store_path = make_store(temp)
    else:
        store_path = Path(args.store)
    commands = {"--help": ["--help"], "--version": ["--version"],
                "status": ["status", str(store_path)]}
    base = railsweep_command()
    times = {name: [] for name in commands}
    try:
        for name, extra in commands.items():   # warm the file cache once
            subprocess.run(base + extra, capture_output=True)
        for _ in range(args.repeat):
            for name, extra in commands.items():
                start = time.perf_counter()
                done = subprocess.run(base + extra, capture_output=True, text=True)
                times[name].append(time.perf_counter() - start)
                if done.returncode != 0:
                    print(f"{name}: exit {done.returncode}: {done.stderr.strip()}")
        python = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", "pass"])
            python.append(time.perf_counter() - start)
        print(f"railsweep start-up, {args.repeat} alternating runs each (load average "
              f"{os.getloadavg()[0]:.1f}); target < {TARGET_S:g} s")
        print(f"  {'bare python':12s} median {statistics.median(python):.3f} s")
        result = {"load_average": os.getloadavg()[0], "target_s": TARGET_S,
                  "bare_python_median_s": statistics.median(python)}
        for name, values in times.items():
            median = statistics.median(values)
            result[f"{name.lstrip('-')}_median_s"] = median
            print(f"  {name:12s} median {median:.3f} s (range {min(values):.3f}-{max(values):.3f})"
                  f" {'pass' if median < TARGET_S else 'over target'}; heavy imports: "
                  f"{heavy_modules(commands[name])}")
    finally:
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)
    if not args.no_run:
        result.update(run_fixed_cost(args.run_rounds))
    if args.one_run_rounds > 0:
        result["one_run"] = one_run_cost(args.one_run_rounds)
    common.write_results("startup", {"environment": common.environment(), **result})
    return 0


if __name__ == "__main__":
    sys.exit(main())
