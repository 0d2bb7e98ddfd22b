"""Study throughput through the pipeline CLI: runs/s with 1 and 2 Dask workers, Dask overhead as
a fraction of kernel time, and peak memory per worker.

    python benchmarks/bench_throughput.py [--quick]
    python benchmarks/bench_throughput.py --paths [--quick] [--rounds N]

(``--paths``: the batched path with the moving window against the single-run full-track path,
see :func:`compare_paths`; the rest of this docstring describes the default measurement.)

A temporary study of the standard case (full_car_hs on ballasted_uic60, hertz, German low
3-25 m, 300 km/h, dt = 5e-5 s, 60 m evaluation window, 20 m run-in) with 200 irregularity
realisations in batches of 10 is written to a temp directory and run four ways (--quick: a
light smoke version, 4 speeds x 8 realisations of dt = 1e-4 s over a 10 m window, whose
~0.2 s runs make the command's fixed start-up cost dominate the speed-up):

1. serially in this process: ``railsweep.pipeline.execute.run.run_batch`` for every batch (the exact
   Dask task body: ``simulate`` per run, summaries, store writes), timing the kernel
   (``integrate.run_smw`` and ``batched.run_smw_batch``), ``simulate`` and each batch; the
   script starts itself again with the workers' glibc malloc settings if it was started
   without them (:func:`with_worker_malloc`), so this process reuses freed memory as they do;
2. ``railsweep run STUDY.toml --workers 1 --fresh --no-progress`` in a subprocess;
3. the same with ``--workers 2`` (2 and 3 alternate over the rounds below);
4. a 1-run copy of the study with 1 and 2 workers: the fixed cost of the command (interpreter,
   imports, Numba cache load, store creation; its one batch runs in the command, so no
   LocalCluster is started: benchmarks/bench_startup.py measures the cluster path too).

While a CLI runs, the RSS and CPU time of every process of its tree are sampled every 0.2 s.
Every measurement prints how many cores other processes kept busy meanwhile; a serial or 1-run
measurement with more than 0.15 such cores is repeated while the script's extra-time budget
lasts, and the cleanest is kept.

Derived (targets in brackets):

* the 1- and 2-worker commands run in 3 rounds (1 with --quick), the order flipped every round
  so each round's two runs are adjacent in time (this machine's speed drifts by 10-30 % within
  minutes); the median round's speed-up decides and its runs fill the tables;
* machine ceiling: the standard-case kernel alone and as two processes at once, alternated
  (3 rounds, 1 with --quick): 2 / (pair time / lone time) is the most 2 workers can give here;
* throughput = runs / CLI wall time; speed-up 2 vs 1 worker [>= 1.85], also with the fixed
  cost removed (steady state);
* Dask overhead (1 worker) = (CLI wall - fixed cost - serial task time) / serial kernel time
  [<= 3 %]: what Dask adds on top of the same tasks run in-process; also in CPU time (worker
  CPU - the 1-run study's worker start-up - in-process task CPU) / kernel time, which other
  processes' load does not inflate;
* memory: peak RSS of every Dask worker and its growth while it ran tasks after its first, and
  the RSS of this process after every batch of the serial run (growth from the first batch to
  the end, slope in MB per 100 runs) [bounded: growth < max(20 MB, 5 % of peak) everywhere].

Results go to benchmarks/results.json under "throughput". Needs the pipeline
(railsweep.pipeline.execute.run / study / space / store and the ``railsweep`` command).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common  # noqa: E402

TARGET_SPEEDUP = 1.85
ROUNDS = 3            # alternating (1 worker, 2 workers) rounds of the full study; 1 with --quick
TARGET_OVERHEAD = 0.03
MEMORY_GROWTH_MB = 20.0
MEMORY_GROWTH_FRACTION = 0.05

STUDY = """\
[study]
name = "{name}"
description = "railsweep benchmark: study throughput"

[model]
contact = "hertz"
integrator = "newmark"
dt = {dt}
evaluation_length = {evaluation_length}
run_in = {run_in}
boundary = {boundary}
{model_extra}
[model.track]
preset = "ballasted_uic60"

[model.vehicle]
preset = "full_car_hs"

[axes]
speed_kmh = {speeds}

[monte_carlo]
realisations = {realisations}
seed = {seed}
psd = "{psd}"
band_m = [{band[0]}, {band[1]}]
dx_m = 0.05

[outputs]
store = "{store}"

[execution]
batch_size = {batch_size}
workers = 2
"""


# Put on PYTHONPATH (as sitecustomize) for the `railsweep run` subprocesses: in every process of
# the command (CLI, scheduler, Dask workers) it logs the start and end of each pipeline task and
# each kernel call, so Dask's own time can be told apart from the tasks' time inside the workers.
TASK_LOG_HOOK = '''"""benchmarks/bench_throughput.py: log pipeline task and kernel times (see there)."""
import os


def _install(log):
    import functools
    import time

    started = time.time()
    from railsweep.kernels import batched, integrate
    from railsweep.pipeline.execute import run
    with open(log, "a") as out:
        out.write(f"{os.getpid()} imports {started:.6f} {time.time():.6f} -1\\n")

    def wrap(module, name, tag):
        original = getattr(module, name)

        @functools.wraps(original)
        def timed(*args, **kwargs):
            start = time.time()
            try:
                return original(*args, **kwargs)
            finally:
                batch = args[1] if tag == "task" else -1
                with open(log, "a") as out:
                    out.write(f"{os.getpid()} {tag} {start:.6f} {time.time():.6f} {batch}\\n")

        setattr(module, name, timed)

    wrap(integrate, "run_smw", "kernel")
    wrap(batched, "run_smw_batch", "kernel")     # the realisations of a grid cell run batched
    wrap(run, "run_batch", "task")
    for name in ("warm_numba_cache", "connect", "local_cluster", "_create_store"):
        if hasattr(run, name):
            wrap(run, name, name.strip("_"))


if os.environ.get("RAILSWEEP_BENCH_LOG"):
    try:
        _install(os.environ["RAILSWEEP_BENCH_LOG"])
    except Exception:   # the measurement must never break the command it measures
        pass
'''


class PipelineMissing(RuntimeError):
    pass


def find_pipeline() -> Path:
    """The ``railsweep`` executable next to this interpreter, after checking the modules."""
    missing = []
    for module in ("railsweep.pipeline.execute.run", "railsweep.pipeline.study",
                   "railsweep.pipeline.space", "railsweep.pipeline.store",
                   "railsweep.pipeline.cli"):
        try:
            __import__(module)
        except ImportError as error:
            missing.append(f"{module} ({error})")
    if missing:
        raise PipelineMissing("the pipeline is not available yet: cannot import "
                              + "; ".join(missing))
    exe = Path(sys.executable).parent / "railsweep"
    if not exe.exists():
        found = shutil.which("railsweep")
        if found is None:
            raise PipelineMissing("the `railsweep` command is not installed (pip install -e .)")
        exe = Path(found)
    return exe


# the standard case of benchmarks/README.md as a study, and the light --quick version
PATHS_BATCH_SIZE = 20    # --paths: runs per batch unless --batch-size says otherwise
FULL_CASE = dict(speeds=[common.SPEED_KMH], realisations=200, batch_size=10, dt=common.DT,
                 evaluation_length=common.EVALUATION_LENGTH, run_in=20.0, boundary=10.0)
QUICK_CASE = dict(speeds=[240, 280, 320, 360], realisations=8, batch_size=4, dt=1e-4,
                  evaluation_length=10.0, run_in=5.0, boundary=5.0)


def write_study(directory: Path, name: str, case: dict, **changes) -> Path:
    """The study file of ``case`` (FULL_CASE / QUICK_CASE) with ``changes`` applied."""
    case = {"model_extra": "", **case, **changes}
    path = directory / f"{name}.toml"
    store = (directory / f"{name}.zarr").as_posix()
    path.write_text(STUDY.format(name=name, store=store, seed=common.SEED, psd=common.PSD_NAME,
                                 band=common.BAND, **case))
    return path


# --- in-process serial run ------------------------------------------------------------------

def run_serial(toml: Path, store: Path) -> dict:
    from railsweep import kernels
    from railsweep.pipeline import store as store_mod
    from railsweep.pipeline.execute.run import run_batch, warm_numba_cache
    from railsweep.pipeline.space import RunSpace
    from railsweep.pipeline.study import load_study

    study = load_study(toml)
    space = RunSpace(study)
    warm_numba_cache(study)
    if store.exists():
        shutil.rmtree(store)
    store_mod.create(store, space)
    simulate_times = []
    original = kernels.simulate

    def timed_simulate(*args, **kwargs):
        start = time.perf_counter()
        result = original(*args, **kwargs)
        simulate_times.append(time.perf_counter() - start)
        return result

    kernels.simulate = timed_simulate
    import psutil
    me = psutil.Process()
    batch_times, failures, rss_after = [], 0, []
    runs_done = []
    study_json = study.to_json()
    cpu0 = common._self_cpu()
    try:
        with common.kernel_timer() as kernel_times:
            start_all = time.perf_counter()
            for batch in range(space.n_batches):
                start = time.perf_counter()
                report = run_batch(study_json, batch, str(store), list(space.chunks))
                batch_times.append(time.perf_counter() - start)
                failures += sum(report["failures"].values())
                rss_after.append(me.memory_info().rss / 1e6)
                runs_done.append(sum(space.batch_runs(b) for b in range(batch + 1)))
            wall = time.perf_counter() - start_all
    finally:
        kernels.simulate = original
    cpu = common._self_cpu() - cpu0
    return {"runs": space.size, "batches": space.n_batches, "batch_chunks": list(space.chunks),
            "wall_s": wall, "cpu_s": cpu, "tasks_s": float(sum(batch_times)),
            "simulate_s": float(sum(simulate_times)), "kernel_s": float(sum(kernel_times)),
            "failed_runs": failures, "batch_s": batch_times,
            "batch_s_min": float(min(batch_times)),
            "batch_s_max": float(max(batch_times)), "rss_after_batch_mb": rss_after,
            "runs_after_batch": runs_done}


def serial_memory_growth(serial: dict) -> dict:
    """RSS of this process after each batch of the serial run: growth from the first batch to
    the end and the fitted slope [MB per 100 runs]."""
    rss = np.asarray(serial["rss_after_batch_mb"])
    runs = np.asarray(serial["runs_after_batch"], float)
    slope = float(np.polyfit(runs, rss, 1)[0] * 100) if rss.size > 2 else float("nan")
    return {"after_first_batch_mb": float(rss[0]), "at_end_mb": float(rss[-1]),
            "growth_mb": float(rss[-1] - rss[0]), "slope_mb_per_100_runs": slope,
            "runs": int(runs[-1])}


# --- the CLI in a subprocess ------------------------------------------------------------------

def _worker_processes(root):
    import psutil
    found = []
    with contextlib.suppress(psutil.Error):
        for child in root.children(recursive=True):
            with contextlib.suppress(psutil.Error):
                cmd = " ".join(child.cmdline())
                if "spawn_main" in cmd and "resource_tracker" not in cmd:
                    found.append(child)
    return found


def run_cli(exe: Path, toml: Path, workers: int, cwd: Path, extra_env: dict | None = None) -> dict:
    """Wall time, output lines (with times), worker RSS / CPU samples and the in-worker task
    and kernel times (TASK_LOG_HOOK) of one ``railsweep run`` (``extra_env``: environment
    variables added for the command)."""
    import psutil
    cmd = [str(exe), "run", str(toml), "--workers", str(workers), "--fresh", "--no-progress"]
    hook_dir = cwd / "hook"
    hook_dir.mkdir(exist_ok=True)
    (hook_dir / "sitecustomize.py").write_text(TASK_LOG_HOOK)
    log = cwd / f"tasks-{toml.stem}-{workers}.log"
    log.unlink(missing_ok=True)
    env = dict(os.environ, **(extra_env or {}), RAILSWEEP_BENCH_LOG=str(log), PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join(filter(None, [str(hook_dir),
                                                        os.environ.get("PYTHONPATH")])))
    start = time.perf_counter()
    epoch_start = time.time()
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, bufsize=1, env=env)
    lines = []

    def reader():
        for line in proc.stdout:
            lines.append((time.perf_counter() - start, line.rstrip()))

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    root = psutil.Process(proc.pid)
    samples = {}          # pid -> list of (t, rss bytes)
    cpu_seen = {}         # pid -> last seen user + system CPU time of every process in the tree
    main_peak = 0
    system0, _ = common._system_cpu()
    self0 = common._self_cpu()
    while proc.poll() is None:
        now = time.perf_counter() - start
        with contextlib.suppress(psutil.Error):
            main_peak = max(main_peak, root.memory_info().rss)
        with contextlib.suppress(psutil.Error):
            tree = [root] + root.children(recursive=True)
            for p in tree:
                with contextlib.suppress(psutil.Error):
                    t = p.cpu_times()
                    cpu_seen[p.pid] = t.user + t.system
        for worker in _worker_processes(root):
            with contextlib.suppress(psutil.Error):
                samples.setdefault(worker.pid, []).append((now, worker.memory_info().rss))
        time.sleep(0.2)
    wall = time.perf_counter() - start
    epoch_end = time.time()
    system1, _ = common._system_cpu()
    tree_cpu = sum(cpu_seen.values())
    worker_pids = set(samples)
    workers_cpu = sum(v for pid, v in cpu_seen.items() if pid in worker_pids)
    self_cpu = common._self_cpu() - self0
    thread.join(timeout=5)
    if proc.returncode != 0:
        text = "\n".join(line for _, line in lines[-30:])
        raise RuntimeError(f"`{' '.join(cmd)}` exited with {proc.returncode}:\n{text}")
    failed = next((int(m.group(1)) for _, line in lines
                   if (m := re.search(r"^runs: .*?(\d+) failed", line))), 0)
    if failed:
        print(f"WARNING: `railsweep run` reports {failed} failed runs; its timings do not "
              f"describe working runs", flush=True)
    ready = next((t for t, line in lines if line.startswith("dashboard:")), float("nan"))
    planned = next((t for t, line in lines if line.startswith("study ")), float("nan"))
    return {"workers": workers, "wall_s": wall, "cluster_ready_s": ready, "failed_runs": failed,
            "study_line_s": planned,
            "own_cores": (tree_cpu + self_cpu) / wall, "workers_cpu_s": workers_cpu,
            "main_cpu_s": cpu_seen.get(proc.pid, float("nan")),
            "foreign_cores": max(system1 - system0 - tree_cpu - self_cpu, 0.0) / wall,
            "output": [line for _, line in lines], "rss_samples": samples,
            "main_process_peak_mb": main_peak / 1e6,
            "tasks": task_times(log, epoch_start, epoch_end)}


def task_times(log: Path, epoch_start: float, epoch_end: float) -> dict:
    """Per worker: task (run_batch) and kernel time, the idle gaps between its tasks, and when
    the first task started / the last ended relative to the command's start [s]."""
    if not log.exists():
        return {}
    events = {}
    for line in log.read_text().splitlines():
        pid, tag, t0, t1, batch = line.split()
        events.setdefault(int(pid), []).append((tag, float(t0), float(t1), int(batch)))
    workers = {}
    phases = {}
    for pid, items in events.items():
        tasks = sorted((t0, t1, b) for tag, t0, t1, b in items if tag == "task")
        if not tasks:         # the command's own process: its start-up phases
            for tag, t0, t1, _ in items:
                if tag in ("imports", "warm_numba_cache", "connect", "local_cluster", "create_store"):
                    phases.setdefault(tag, (t0 - epoch_start, t1 - t0))
            continue
        kernel = sum(t1 - t0 for tag, t0, t1, _ in items if tag == "kernel")
        busy = sum(t1 - t0 for t0, t1, _ in tasks)
        span = tasks[-1][1] - tasks[0][0]
        workers[pid] = {"pid": pid, "tasks": len(tasks), "task_s": busy, "kernel_s": kernel,
                        "gaps_s": span - busy, "first_start_s": tasks[0][0] - epoch_start,
                        "last_end_s": tasks[-1][1] - epoch_start,
                        "first_task_s": tasks[0][1] - tasks[0][0],
                        "first_batch": tasks[0][2],
                        "batch_s": {b: t1 - t0 for t0, t1, b in tasks}}
    if not workers:
        return {}
    first = min(w["first_start_s"] for w in workers.values())
    last = max(w["last_end_s"] for w in workers.values())
    return {"workers": list(workers.values()), "phases": phases,
            "task_s": sum(w["task_s"] for w in workers.values()),
            "kernel_s": sum(w["kernel_s"] for w in workers.values()),
            "gaps_s": sum(w["gaps_s"] for w in workers.values()),
            "startup_s": first, "shutdown_s": (epoch_end - epoch_start) - last,
            "working_s": last - first,
            "tail_s": last - min(w["last_end_s"] for w in workers.values())}


def compare_tasks(tasks: dict, serial: dict) -> dict:
    """The same batches in the workers and in-process: the first task's extra time (worker
    imports, Numba cache load) and the ratio over all later tasks."""
    in_process = serial["batch_s"]
    warmup, later_worker, later_serial = [], 0.0, 0.0
    for w in tasks["workers"]:
        for batch, seconds in w["batch_s"].items():
            if batch == w["first_batch"]:
                warmup.append(seconds - in_process[batch])
            else:
                later_worker += seconds
                later_serial += in_process[batch]
    return {"first_task_extra_s": warmup,
            "later_tasks_ratio": later_worker / later_serial if later_serial else float("nan")}


def memory_summary(samples: dict, tasks: dict) -> list:
    """Per worker: peak RSS and its growth while the worker ran tasks [MB].

    Only the samples between the end of the worker's first task (imports and Numba cache load
    done) and the end of its last task count: growth = median of the last 30 % of them - median
    of the first 30 % (the whole sampled life when the task log is missing)."""
    windows = {}
    for w in (tasks or {}).get("workers", []):
        windows[w["pid"]] = (w["first_start_s"] + w["first_task_s"], w["last_end_s"])
    out = []
    for pid, series in samples.items():
        t = np.array([x for x, _ in series])
        rss = np.array([r for _, r in series]) / 1e6
        lo, hi = windows.get(pid, (t[0], t[-1]))
        inside = rss[(t >= lo) & (t <= hi)]
        if inside.size < 6:
            continue
        k = max(int(0.3 * inside.size), 1)
        early, late = float(np.median(inside[:k])), float(np.median(inside[-k:]))
        out.append({"pid": pid, "samples": int(inside.size), "peak_mb": float(rss.max()),
                    "early_mb": early, "late_mb": late, "growth_mb": late - early})
    return out


def bounded(growth_mb: float, peak_mb: float) -> bool:
    return growth_mb < max(MEMORY_GROWTH_MB, MEMORY_GROWTH_FRACTION * peak_mb)


def alternate_cli(exe: Path, toml: Path, tmp: Path, rounds: int):
    """``rounds`` rounds of the study with 1 and with 2 workers, the order flipped every round
    (1, 2 | 2, 1 | ...) so the two runs of a round are adjacent in time: this machine's speed
    drifts by 10-30 % within minutes, and a ratio of runs made far apart would carry the drift.
    Returns {workers: [run_cli results]}, {workers: [LoadMonitor]}."""
    runs, loads = {1: [], 2: []}, {1: [], 2: []}
    for r in range(rounds):
        for w in ((1, 2) if r % 2 == 0 else (2, 1)):
            with common.LoadMonitor() as load:
                value = run_cli(exe, toml, w, tmp)
            load.foreign_cores, load.own_cores = value["foreign_cores"], value["own_cores"]
            runs[w].append(value)
            loads[w].append(load)
            print(f"  round {r + 1}: railsweep run --workers {w}: {value['wall_s']:.1f} s "
                  f"(other processes kept {load.foreign_cores:.2f} cores busy)", flush=True)
    return runs, loads


# One standard-case kernel in a fresh process: set up and warm, wait for the start signal (a
# file), then print the best per-step kernel time of two runs [s].
PROBE = """
import os, sys, time
sys.path.insert(0, {bench!r})
import _common as common
from railsweep.kernels import prepare
track, vehicle, options, _ = common.standard_case()
setup = prepare(track, vehicle, common.SPEED, **options)
common.time_fast(setup, repeats=1)
print("ready", flush=True)
while not os.path.exists({go!r}):
    time.sleep(0.005)
_, kernel, _ = common.time_fast(setup, repeats=2)
print(kernel / setup.n_steps, flush=True)
"""


def _probe_kernels(count: int, tmp: Path) -> list:
    """Per-step kernel time [s] of ``count`` standard-case kernels started together."""
    go = tmp / "probe-go"
    go.unlink(missing_ok=True)
    code = PROBE.format(bench=str(Path(__file__).resolve().parent), go=str(go))
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
             for _ in range(count)]
    for proc in procs:
        if proc.stdout.readline().strip() != "ready":
            raise RuntimeError("kernel probe failed to start")
    go.touch()
    times = [float(proc.stdout.readline()) for proc in procs]
    for proc in procs:
        proc.wait()
    return times


def concurrency_ceiling(rounds: int, tmp: Path) -> dict:
    """What two workers can give on this machine at best: the standard-case kernel run alone
    and as two processes at once, alternated ``rounds`` times (order flipped every round);
    slowdown = mean per-step time of the pair / the adjacent lone run, ceiling = 2 / slowdown
    (median over the rounds)."""
    alone, pairs, slowdowns = [], [], []
    for r in range(rounds):
        for count in ((1, 2) if r % 2 == 0 else (2, 1)):
            times = _probe_kernels(count, tmp)
            (alone if count == 1 else pairs).append(times)
        slowdowns.append(float(np.mean(pairs[-1])) / alone[-1][0])
    slowdown = float(np.median(slowdowns))
    return {"alone_us_per_step": [t[0] * 1e6 for t in alone],
            "pair_us_per_step": [[x * 1e6 for x in t] for t in pairs],
            "slowdowns": slowdowns, "slowdown": slowdown, "ceiling": 2.0 / slowdown}


class Clean:
    """Measure with as little foreign CPU load as the time allows: repeat a measurement during
    which other processes kept more than ``limit`` cores busy (after waiting up to ``wait`` s
    for an idle CPU), keeping the cleanest, while the extra time (waits and repeats) stays
    within ``budget`` seconds for the whole script; ``at_least`` runs are always made."""

    def __init__(self, wait: float, budget: float, limit: float = 0.15):
        self.wait, self.budget, self.limit = wait, budget, limit
        self.spent = 0.0

    def measure(self, label: str, fn, at_least: int = 1):
        best, runs = None, 0
        while True:
            with common.LoadMonitor() as load:
                value = fn()
            if "foreign_cores" in value:      # a CLI run: its own process-tree accounting
                load.foreign_cores = value["foreign_cores"]
                load.own_cores = value["own_cores"]
            runs += 1
            better = best is None or (load.foreign_cores <= self.limit
                                      and value["wall_s"] < best[0]["wall_s"]) \
                or (best[1].foreign_cores > self.limit
                    and load.foreign_cores < best[1].foreign_cores)
            if better:
                best = (value, load)
            if runs < at_least:
                continue
            if best[1].foreign_cores <= self.limit or self.spent + load.wall > self.budget:
                break
            print(f"  {label}: other processes kept {load.foreign_cores:.2f} cores busy; "
                  f"measuring again", flush=True)
            start = time.perf_counter()
            if self.wait > 0:
                common.wait_quiet(min(self.wait, max(self.budget - self.spent, 0.0)),
                                  verbose=False)
            self.spent += load.wall + time.perf_counter() - start
        return best


# --- the batched path with the moving window against the single-run, full-track path -------

FIRST_ROUND_RUNS_PER_S = {1: 0.70, 2: 1.35}   # README table: the first round's study, 200 runs
TARGET_THROUGHPUT_GAIN = 3.0
PATHS_WORKERS = 2
PATHS_ROUNDS = 2


def compare_paths(argv) -> dict:
    """``--paths [--quick] [--rounds N]``: the study as an engineer runs it, ``railsweep run
    --workers 2``, two ways alternated within each round (the order flipped every round):

    * single: the study as it is, every run through the single-run kernel on the full track
      (RAILSWEEP_SINGLE_RUNS=1: the path of the first round's table);
    * batched + window: the same study with ``moving_window = "auto"`` in [model]; the
      realisations of the cell run through the batched kernel on the moving window.

    Both studies run with ``--batch-size N`` runs per batch (default PATHS_BATCH_SIZE = 20,
    the batch size of the earlier measurements; a study without ``batch_size`` now gets its
    batches from the pipeline's sizing rule; the default measurement above keeps 10): a
    batch's realisations are the R runs of one batched kernel call, so N sets R (10 batches of
    20 share out evenly over 2 workers).

    Runs per core-second = runs / (wall x workers); the median over the rounds of each round's
    ratio (batched + window / single) decides, and both are set against the first round's
    README figures (0.70 runs/s on 1 worker, 1.35 on 2) [target: >= 3x]. Results go to
    benchmarks/results.json under "throughput_paths"."""
    import argparse
    parser = argparse.ArgumentParser(description="bench_throughput --paths")
    common.add_common_arguments(parser)
    parser.add_argument("--rounds", type=int, default=PATHS_ROUNDS)
    parser.add_argument("--batch-size", type=int, default=None,
                        help="runs per batch (default: the pipeline's default batch size)")
    args = parser.parse_args(argv)
    common.wait_quiet(args.wait_quiet)
    common.header("bench_throughput --paths: batched + moving window vs single-run full track",
                  args.quick)
    exe = find_pipeline()
    case = QUICK_CASE if args.quick else FULL_CASE
    if not args.quick:
        case = {**case, "batch_size": int(args.batch_size or PATHS_BATCH_SIZE)}
    elif args.batch_size:
        case = {**case, "batch_size": args.batch_size}
    n_runs = len(case["speeds"]) * case["realisations"]
    workers = PATHS_WORKERS
    ways = {"single": ({}, {"RAILSWEEP_SINGLE_RUNS": "1"}),
            "batched_window": ({"model_extra": 'moving_window = "auto"\n'}, {})}
    out = {"environment": common.environment(), "quick": args.quick, "runs": n_runs,
           "case": case, "workers": workers, "rounds": args.rounds}
    results = {way: [] for way in ways}
    loads = {way: [] for way in ways}
    with tempfile.TemporaryDirectory(prefix="railsweep-bench-") as tmp:
        tmp = Path(tmp)
        tomls = {way: write_study(tmp, f"paths_{way}", case, **changes)
                 for way, (changes, _) in ways.items()}
        print(f"study: {n_runs} runs, batch size {case['batch_size']}, full_car_hs on "
              f"ballasted_uic60, dt {case['dt']:g} s, {case['evaluation_length']:g} m window; "
              f"`railsweep run --workers {workers}`", flush=True)
        for round_index in range(args.rounds):
            order = list(ways) if round_index % 2 == 0 else list(ways)[::-1]
            for way in order:
                load = common.LoadMonitor().start()
                result = run_cli(exe, tomls[way], workers, tmp, extra_env=ways[way][1])
                load.stop()
                result.pop("rss_samples", None)
                results[way].append(result)
                loads[way].append(load)
                print(f"  round {round_index + 1} {way:15s}: {result['wall_s']:7.1f} s wall, "
                      f"{n_runs / result['wall_s']:.2f} runs/s, "
                      f"{n_runs / (result['wall_s'] * workers):.3f} runs per core-second; "
                      f"{load.line()}", flush=True)
    walls = {way: np.array([r["wall_s"] for r in results[way]]) for way in ways}
    ratios = walls["single"] / walls["batched_window"]
    ratio = float(np.median(ratios))
    per_core = {way: float(np.median(n_runs / (walls[way] * workers))) for way in ways}
    first_round = FIRST_ROUND_RUNS_PER_S[workers] / workers
    gain = per_core["batched_window"] / first_round
    rows = [[way, float(np.median(walls[way])), float(np.median(n_runs / walls[way])),
             per_core[way], per_core[way] / first_round] for way in ways]
    print(f"\nmedian over {args.rounds} alternated rounds ({workers} workers)")
    common.table(["path", "wall [s]", "runs/s", "runs per core-second",
                  "x first round"], rows)
    print(f"batched + window / single-run full track, same benchmark run: {ratio:.2f}x "
          f"(rounds: {', '.join(f'{r:.2f}' for r in ratios)})")
    verdict = common.verdict(gain >= TARGET_THROUGHPUT_GAIN) if not args.quick else "quick"
    print(f"target: runs per core-second >= {TARGET_THROUGHPUT_GAIN:g}x the first round's "
          f"({FIRST_ROUND_RUNS_PER_S[workers]:.2f} runs/s on {workers} workers = "
          f"{first_round:.3f} per core-second): {gain:.2f}x -> {verdict}")
    out.update({
        "walls_s": {way: walls[way] for way in ways},
        "runs_per_core_second": per_core, "ratio_per_round": ratios,
        "batched_window_over_single": ratio, "first_round_runs_per_core_second": first_round,
        "gain_over_first_round": gain, "verdict": verdict,
        "load": {way: [load.as_dict() for load in loads[way]] for way in ways},
        "cli": {way: [{k: v for k, v in r.items() if k not in ("output",)}
                      for r in results[way]] for way in ways},
    })
    common.write_results("throughput_paths" + ("_quick" if args.quick else ""), out)
    return out


def with_worker_malloc() -> None:
    """Start this script again (``os.execve``) with the glibc malloc settings of the Dask
    workers (the MALLOC_ variables of ``pipeline.execute.run.WORKER_ENV``) unless it started with them:
    glibc reads them only when a process starts. The serial pass then reuses freed memory as
    the workers do, and the ``railsweep run`` commands inherit them, so a batch they run in
    their own process does too."""
    from railsweep.pipeline.execute.run import WORKER_ENV
    malloc = {name: value for name, value in WORKER_ENV.items() if name.startswith("MALLOC_")}
    if any(os.environ.get(name) != value for name, value in malloc.items()):
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **malloc})


def main(argv=None) -> dict:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--paths" in argv:
        return compare_paths([a for a in argv if a != "--paths"])
    args = common.start(__doc__, "bench_throughput: study runs/s, Dask overhead, worker memory", argv)
    quick = args.quick
    try:
        exe = find_pipeline()
        import psutil  # noqa: F401
    except PipelineMissing as error:
        print(f"bench_throughput: cannot run: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    except ImportError:
        print("bench_throughput: cannot run: psutil is not installed (pip install psutil)",
              file=sys.stderr)
        raise SystemExit(2) from None

    case = QUICK_CASE if quick else FULL_CASE
    speeds = case["speeds"]
    n_runs = len(speeds) * case["realisations"]
    out = {"environment": common.environment(), "quick": quick, "runs": n_runs, "case": case}
    with tempfile.TemporaryDirectory(prefix="railsweep-bench-") as tmp:
        tmp = Path(tmp)
        toml = write_study(tmp, "bench_throughput", case)
        one = write_study(tmp, "bench_one_run", case, speeds=[common.SPEED_KMH], realisations=1,
                          batch_size=1)
        speed_text = (f"{speeds[0]:g} km/h" if len(speeds) == 1 else
                      f"{len(speeds)} speeds {speeds[0]:g}-{speeds[-1]:g} km/h")
        print(f"study: {n_runs} runs ({speed_text} x {case['realisations']} realisations), "
              f"batch size {case['batch_size']}; "
              f"full_car_hs on ballasted_uic60, hertz, dt {case['dt']:g} s, "
              f"{case['evaluation_length']:g} m window, {case['run_in']:g} m run-in")
        sys.stdout.flush()

        # --quick repeats nothing unless asked to wait for a quiet machine
        budget = (20.0 if args.wait_quiet > 0 else 0.0) if quick else 150.0
        clean = Clean(args.wait_quiet, budget=budget)
        serial, serial_load = clean.measure("serial in-process",
                                            lambda: run_serial(toml, tmp / "serial.zarr"))
        one_serial = run_serial(one, tmp / "serial_one.zarr")
        rounds = 1 if quick else ROUNDS
        runs, run_loads = alternate_cli(exe, toml, tmp, rounds)
        ceiling = concurrency_ceiling(1 if quick else ROUNDS, tmp)
        cli_one = {}
        for w in (1, 2):
            cli_one[w], _ = clean.measure(f"1-run study --workers {w}",
                                          lambda w=w: run_cli(exe, one, w, tmp),
                                          at_least=1 if quick else 2)

    # --- derived numbers -------------------------------------------------------------------
    # the speed-up of each round (its two runs adjacent in time); the median decides, and the
    # detailed tables below describe the round that gave it
    round_speedups = [runs[1][r]["wall_s"] / runs[2][r]["wall_s"] for r in range(rounds)]
    middle = int(np.argsort(round_speedups)[(rounds - 1) // 2])
    cli = {w: runs[w][middle] for w in (1, 2)}
    loads = {w: run_loads[w][middle] for w in (1, 2)}
    fixed = {w: cli_one[w]["wall_s"] - one_serial["tasks_s"] for w in (1, 2)}
    rate = {w: n_runs / cli[w]["wall_s"] for w in (1, 2)}
    busy = {w: cli[w]["wall_s"] - fixed[w] for w in (1, 2)}
    speedup = round_speedups[middle]
    steady_speedup = busy[1] / busy[2]
    wall_overhead = (busy[1] - serial["tasks_s"]) / serial["kernel_s"]
    pipeline_work = (serial["tasks_s"] - serial["kernel_s"]) / serial["kernel_s"]
    tasks = {w: cli[w]["tasks"] for w in (1, 2)}
    logged = all(tasks[w] for w in (1, 2))
    if logged:
        # Dask's own time: a worker idle between its tasks while the study had work left
        dask_overhead = {w: tasks[w]["gaps_s"] / tasks[w]["kernel_s"] for w in (1, 2)}
        working_speedup = tasks[1]["working_s"] / tasks[2]["working_s"]
        in_worker = {w: compare_tasks(tasks[w], serial) for w in (1, 2)}
    # CPU-time view (insensitive to other processes' load): worker CPU beyond the worker
    # start-up of a 1-run study and beyond the same tasks' CPU in-process
    worker_fixed = {w: cli_one[w]["workers_cpu_s"] - one_serial["cpu_s"] for w in (1, 2)}
    cpu_overhead = {w: (cli[w]["workers_cpu_s"] - worker_fixed[w] - serial["cpu_s"])
                    / serial["kernel_s"] for w in (1, 2)}
    main_cpu = {w: (cli[w]["main_cpu_s"] - cli_one[w]["main_cpu_s"]) / serial["kernel_s"]
                for w in (1, 2)}
    memory = {w: memory_summary(cli[w]["rss_samples"], cli[w]["tasks"]) for w in (1, 2)}
    serial_memory = serial_memory_growth(serial)

    print("\nin-process serial (the Dask task body run_batch for every batch)")
    common.table(["", "seconds", "per run [ms]", "of kernel"],
                 [["kernel (run_smw)", serial["kernel_s"], serial["kernel_s"] / n_runs * 1e3, 1.0],
                  ["simulate", serial["simulate_s"], serial["simulate_s"] / n_runs * 1e3,
                   serial["simulate_s"] / serial["kernel_s"]],
                  ["run_batch (+ profiles, summaries, store)", serial["tasks_s"],
                   serial["tasks_s"] / n_runs * 1e3, serial["tasks_s"] / serial["kernel_s"]]])
    print(serial_load.line())
    if serial["failed_runs"]:
        print(f"WARNING: {serial['failed_runs']} of {n_runs} runs failed in-process; the "
              f"timings below do not describe working runs")
    print("\nrailsweep run (subprocess)")
    rows = []
    for w in (1, 2):
        rows.append([w, n_runs, cli[w]["wall_s"], rate[w], cli[w]["cluster_ready_s"],
                     fixed[w], busy[w], n_runs / busy[w], loads[w].own_cores,
                     loads[w].foreign_cores])
    common.table(["workers", "runs", "wall [s]", "runs/s", "cluster up at [s]",
                  "fixed cost [s]", "wall - fixed [s]", "steady runs/s", "own cores",
                  "other procs' cores"], rows)
    print(f"fixed cost = wall of a 1-run study ({cli_one[1]['wall_s']:.1f} s / "
          f"{cli_one[2]['wall_s']:.1f} s) minus its in-process run_batch time "
          f"({one_serial['tasks_s']:.2f} s)")
    if logged:
        print("\ninside the workers (task and kernel times logged by each worker process)")
        rows = []
        for w in (1, 2):
            t = tasks[w]
            rows.append([w, sum(x["tasks"] for x in t["workers"]), t["task_s"], t["kernel_s"],
                         t["gaps_s"], t["startup_s"], t["working_s"], t["tail_s"],
                         t["shutdown_s"], max(x["first_task_s"] for x in t["workers"])])
        common.table(["workers", "tasks", "task [s]", "kernel [s]", "gaps [s]",
                      "1st task starts [s]", "working [s]", "tail [s]", "shutdown [s]",
                      "1st task [s]"], rows)
        for w in (1, 2):
            t = tasks[w]
            phases = "; ".join(f"{name} {at:.1f} s + {took:.1f} s"
                               for name, (at, took) in sorted(t["phases"].items(),
                                                               key=lambda kv: kv[1][0]))
            print(f"{w} worker(s) start-up, phase at + duration: {phases}; first task at "
                  f"{t['startup_s']:.1f} s; {t['shutdown_s']:.1f} s from the last task end to exit")
        print("gaps: time a worker sat idle between two of its tasks; working: first task start "
              "to last task end; tail: last end - the other worker's last end; 1st task: the "
              "longest first task (it includes the worker's imports and Numba cache load)")
        for w in (1, 2):
            c = in_worker[w]
            print(f"{w} worker(s): first task per worker {', '.join(f'{x:+.2f}' for x in c['first_task_extra_s'])} s "
                  f"longer than the same batch in-process (worker imports + Numba cache load); "
                  f"later tasks in the worker / in-process = {c['later_tasks_ratio']:.3f}")
    print("\nspeed-up 2 vs 1 worker per round (1- and 2-worker runs adjacent in time): "
          + ", ".join(f"{x:.2f}x" for x in round_speedups)
          + (f"; the tables above are round {middle + 1}" if rounds > 1 else ""))
    print(f"speed-up 2 vs 1 worker: {speedup:.2f}x (wall{', median round' if rounds > 1 else ''}); "
          f"{steady_speedup:.2f}x (fixed cost removed)"
          + (f"; {working_speedup:.2f}x (working time)" if logged else "")
          + f"; target >= {TARGET_SPEEDUP} -> {common.verdict(speedup >= TARGET_SPEEDUP)} (wall)"
          + (f", {common.verdict(working_speedup >= TARGET_SPEEDUP)} (working time)"
             if logged else ""))
    print(f"machine ceiling: two standard-case kernels at once run "
          f"{ceiling['slowdown']:.2f}x slower each than one alone (rounds: "
          + ", ".join(f"{x:.2f}" for x in ceiling["slowdowns"])
          + f") -> at most {ceiling['ceiling']:.2f}x from 2 workers on this machine; the study "
          f"reaches {speedup / ceiling['ceiling']:.0%} of it")
    if logged:
        print(f"Dask overhead (gaps between tasks / kernel time in the workers): "
              f"{dask_overhead[1]:.2%} (1 worker), {dask_overhead[2]:.2%} (2 workers); target <= "
              f"{TARGET_OVERHEAD:.0%} -> {common.verdict(dask_overhead[1] <= TARGET_OVERHEAD)}")
    print(f"  from wall times: (1-worker wall - fixed - serial tasks) / kernel = "
          f"{wall_overhead:+.1%} (a difference of ~10 s quantities; machine drift shows here)")
    print(f"  CPU time: worker CPU beyond start-up and beyond the in-process tasks = "
          f"{cpu_overhead[1]:+.1%} (1 worker), {cpu_overhead[2]:+.1%} (2 workers) of kernel time; "
          f"scheduler/client process {main_cpu[1]:.1%} / {main_cpu[2]:.1%}")
    print(f"pipeline work outside the kernel (in-process, no Dask): {pipeline_work:.1%} of kernel "
          f"time (prepare, static equilibrium, factorisation, profile sampling, summaries, store)")
    print("\nworker memory (RSS sampled every 0.2 s; growth while the worker ran tasks after its "
          "first: median of the last 30 % of those samples - median of the first 30 %)")
    rows = []
    for w in (1, 2):
        for i, m in enumerate(memory[w]):
            rows.append([w, i, m["samples"], m["peak_mb"], m["early_mb"], m["late_mb"],
                         m["growth_mb"]])
    common.table(["workers", "worker", "samples", "peak [MB]", "early [MB]", "late [MB]",
                  "growth [MB]"], rows)
    sm = serial_memory
    print(f"in-process task body over {sm['runs']} runs: RSS {sm['after_first_batch_mb']:.0f} MB "
          f"after the first batch -> {sm['at_end_mb']:.0f} MB at the end "
          f"({sm['growth_mb']:+.1f} MB; fitted {sm['slope_mb_per_100_runs']:+.2f} MB per 100 runs)")
    workers_all = memory[1] + memory[2]
    mem_ok = bool(workers_all) and all(bounded(m["growth_mb"], m["peak_mb"]) for m in workers_all)
    mem_ok = mem_ok and bounded(sm["growth_mb"], sm["at_end_mb"])
    print(f"memory bounded (growth < max({MEMORY_GROWTH_MB:.0f} MB, "
          f"{MEMORY_GROWTH_FRACTION:.0%} of peak) in every worker and in-process): "
          f"{common.verdict(mem_ok)}")
    print(f"CLI main process (scheduler, nanny, client) peak RSS: "
          f"{cli[1]['main_process_peak_mb']:.0f} MB / {cli[2]['main_process_peak_mb']:.0f} MB")

    out.update({
        "serial": serial, "serial_one_run": one_serial, "serial_load": serial_load.as_dict(),
        "cli_load": {str(w): loads[w].as_dict() for w in (1, 2)},
        "cli": {str(w): {k: v for k, v in cli[w].items() if k != "rss_samples"} for w in (1, 2)},
        "cli_one_run": {str(w): {k: v for k, v in cli_one[w].items()
                                 if k not in ("rss_samples", "output")} for w in (1, 2)},
        "fixed_cost_s": {str(w): fixed[w] for w in (1, 2)},
        "runs_per_s": {str(w): rate[w] for w in (1, 2)},
        "steady_runs_per_s": {str(w): n_runs / busy[w] for w in (1, 2)},
        "speedup_2_vs_1": speedup, "steady_speedup_2_vs_1": steady_speedup,
        "round_speedups_2_vs_1": round_speedups, "rounds": rounds,
        "round_walls_s": {str(w): [x["wall_s"] for x in runs[w]] for w in (1, 2)},
        "concurrency_ceiling": ceiling,
        "dask_overhead_gaps": ({str(w): dask_overhead[w] for w in (1, 2)} if logged else None),
        "working_speedup_2_vs_1": working_speedup if logged else None,
        "in_worker_over_in_process": ({str(w): in_worker[w] for w in (1, 2)} if logged else None),
        "dask_overhead_from_wall": wall_overhead,
        "pipeline_work_over_kernel": pipeline_work,
        "cpu_overhead_workers": {str(w): cpu_overhead[w] for w in (1, 2)},
        "cpu_scheduler_client": {str(w): main_cpu[w] for w in (1, 2)},
        "memory": {str(w): memory[w] for w in (1, 2)}, "serial_memory": serial_memory,
        "verdicts": {"speedup": common.verdict(speedup >= TARGET_SPEEDUP),
                     "steady_speedup": common.verdict(steady_speedup >= TARGET_SPEEDUP),
                     "dask_overhead": (common.verdict(dask_overhead[1] <= TARGET_OVERHEAD)
                                       if logged else "not measured"),
                     "working_speedup": (common.verdict(working_speedup >= TARGET_SPEEDUP)
                                         if logged else "not measured"),
                     "memory_bounded": common.verdict(mem_ok)},
    })
    common.write_results("throughput", out)
    return out


if __name__ == "__main__":
    with_worker_malloc()
    main()
