"""Run every benchmark script in its own subprocess (``--quick`` and ``--wait-quiet`` are passed
through) and print a one-line status per script at the end.

    python benchmarks/run_all.py [--quick] [--wait-quiet SECONDS] [--only kernel,scaling,...]

Each script merges its own section into benchmarks/results.json.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ("kernel", "batched", "scaling", "compile", "throughput", "two_rails", "window",
           "lateral", "startup")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="run all railsweep benchmarks")
    parser.add_argument("--quick", action="store_true", help="each script's --quick mode")
    parser.add_argument("--wait-quiet", type=float, default=0.0, metavar="SECONDS",
                        help="passed to each script: wait for an idle CPU before starting")
    parser.add_argument("--only", default=",".join(SCRIPTS),
                        help=f"comma-separated subset of {', '.join(SCRIPTS)}")
    args = parser.parse_args(argv)
    chosen = [name.strip() for name in args.only.split(",") if name.strip()]
    unknown = [name for name in chosen if name not in SCRIPTS]
    if unknown:
        parser.error(f"--only: unknown benchmark(s) {unknown}; choose from {', '.join(SCRIPTS)}")
    summary = []
    for name in chosen:
        cmd = [sys.executable, str(HERE / f"bench_{name}.py")]
        if args.quick:
            cmd.append("--quick")
        if args.wait_quiet > 0:
            cmd += ["--wait-quiet", str(args.wait_quiet)]
        print(f"\n$ {' '.join(cmd)}", flush=True)
        start = time.perf_counter()
        code = subprocess.call(cmd)
        summary.append((name, code, time.perf_counter() - start))
    print("\nbenchmark      exit  seconds")
    for name, code, seconds in summary:
        print(f"{name:13s}  {code:4d}  {seconds:7.1f}")
    return max((code for _, code, _ in summary), default=0)


if __name__ == "__main__":
    sys.exit(main())
