"""``railsweep report`` against ``railsweep run`` on the same 300-run store (#27 item 9: the
report took 73.5 s where the run took 46.7 s), and the report's convergence tables with the
large-sample half-width's density from ``scipy.stats.gaussian_kde`` against
``report_stats.kernel_density`` (the same estimate written out for 1-D samples).

    python benchmarks/bench_report.py [--rounds 2] [--quick] [--wait-quiet SECONDS]

``--quick``: one round. Each round, in one temporary directory: ``railsweep run --fresh
--no-progress`` of studies/quick.toml (300 runs, 2 workers) then ``railsweep report`` of its
store, both wall times of the command in a fresh process (the report's imports included); then
in this process the convergence tables of every output of that store, alternately with
gaussian_kde and with kernel_density (three times each, best kept). Prints each round's times
and the ratios report / run and gaussian_kde / kernel_density; nothing is asserted. Results go
to benchmarks/results.json under "report".
"""

from __future__ import annotations

import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import REPO, environment, machine_load, start, table, write_results

STUDY = REPO / "studies" / "quick.toml"


def railsweep_command() -> list[str]:
    script = Path(sys.executable).with_name("railsweep")
    return [str(script)] if script.exists() else [sys.executable, "-m", "railsweep.pipeline.cli"]


def timed(argv: list) -> float:
    start_time = time.perf_counter()
    subprocess.run(railsweep_command() + argv, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - start_time


def convergence_seconds(store: Path, repeats: int = 3) -> tuple[float, float]:
    """Best wall times [s] of every output's convergence table with scipy's gaussian_kde and
    with kernel_density, alternated."""
    import numpy as np
    import xarray as xr
    from scipy import stats

    from railsweep.pipeline.report import data as report_data
    from railsweep.pipeline import statistics as report_stats
    ds = xr.open_zarr(store).load()
    outputs = report_data.outputs(ds)
    own = report_stats.kernel_density

    def scipy_density(sample, x):
        return float(stats.gaussian_kde(np.asarray(sample, float))(x)[0])

    times = {"gaussian_kde": [], "kernel_density": []}
    for _ in range(repeats):
        for name, density in (("gaussian_kde", scipy_density), ("kernel_density", own)):
            report_stats.kernel_density = density
            try:
                begin = time.perf_counter()
                for output in outputs:
                    report_data.convergence_table(ds, output)
                times[name].append(time.perf_counter() - begin)
            finally:
                report_stats.kernel_density = own
    return min(times["gaussian_kde"]), min(times["kernel_density"])


def main(argv=None) -> int:
    import argparse
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="one round")
    parser.add_argument("--wait-quiet", type=float, default=0.0, metavar="SECONDS")
    args = parser.parse_args(argv)
    start(__doc__, "railsweep report vs railsweep run, 300-run store",
          ["--quick"] * args.quick + ["--wait-quiet", str(args.wait_quiet)])
    rounds = 1 if args.quick else max(1, args.rounds)
    rows, data = [], []
    with tempfile.TemporaryDirectory(prefix="bench_report_") as tmp:
        tmp = Path(tmp)
        study = tmp / "quick.toml"
        text = re.sub(r'(?m)^store = .*$', f'store = "{(tmp / "quick.zarr").as_posix()}"',
                      STUDY.read_text())
        study.write_text(text)
        for k in range(rounds):
            load = machine_load()
            run = timed(["run", str(study), "--fresh", "--no-progress"])
            shutil.rmtree(tmp / "report", ignore_errors=True)
            report = timed(["report", str(tmp / "quick.zarr"), "-o", str(tmp / "report")])
            kde, own = convergence_seconds(tmp / "quick.zarr")
            rows.append([k + 1, run, report, report / run, kde, own, kde / own, load])
            data.append({"run_s": run, "report_s": report, "report_over_run": report / run,
                         "convergence_gaussian_kde_s": kde, "convergence_kernel_density_s": own,
                         "load_at_start": load})
    table(["round", "run [s]", "report [s]", "report / run", "conv. gaussian_kde [s]",
           "conv. kernel_density [s]", "kde / own", "load at start"], rows)
    ratio = statistics.median(d["report_over_run"] for d in data)
    print(f"\nmedian report / run: {ratio:.3g} (< 1: the report is faster than the run)")
    write_results("report", {"environment": environment(), "rounds": data,
                             "median_report_over_run": ratio})
    return 0


if __name__ == "__main__":
    sys.exit(main())
