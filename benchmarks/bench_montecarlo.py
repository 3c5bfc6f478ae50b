"""Benchmark: `perigon montecarlo --trials 1000` as a user runs it (issue 16). Target: <= 30 s on 2 cores.

Runs the command itself in a fresh process (imports, worker start-up, the figure, the report and the
files included), with the default 10 sets, 50 + 50 tracker points and the methods pec, radius,
tracker and combined, two workers, and prints, for each of ``--repeat`` runs, the wall time from
start to exit and the CPU time the command and its workers used (user + system, from the operating
system's accounting of the finished child processes), then the best run against the target, then
the per-method summary the command printed.

The wall time is only as good as the two cores were free: the load average at the start and end of
each run is printed, and on a machine shared with other work the wall time of a run can be up to
twice its CPU time over two cores. The CPU time per trial is the figure that other work changes
least; "CPU / 2" is what the run would take on two otherwise idle cores if the trials kept both busy.

Run: python benchmarks/bench_montecarlo.py [TRIALS] [--repeat R]
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

TARGET_S = 30.0
TARGET_TRIALS = 1000


def children_cpu_s() -> float:
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def run_once(trials: int, workers: int) -> tuple[float, float, float, float, str]:
    """(wall s, CPU s, load at start, load at end, the command's output) of one run."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-c", "import sys; from perigon.cli import main; sys.exit(main())",
               "montecarlo", "--trials", str(trials), "--workers", str(workers), "--out", os.path.join(tmp, "mc")]
        load = os.getloadavg()[0]
        cpu0 = children_cpu_s()
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True)
        elapsed = time.perf_counter() - t0
        cpu = children_cpu_s() - cpu0
    if res.returncode != 0:
        print(res.stderr, file=sys.stderr)
        raise SystemExit(1)
    return elapsed, cpu, load, os.getloadavg()[0], res.stdout


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trials", nargs="?", type=int, default=TARGET_TRIALS)
    parser.add_argument("--repeat", type=int, default=1, help="runs; the best wall time is judged")
    args = parser.parse_args()
    trials = args.trials
    workers = min(2, os.cpu_count() or 1)
    runs = []
    for _ in range(args.repeat):
        wall, cpu, load0, load1, out = run_once(trials, workers)
        runs.append((wall, cpu, out))
        print(f"perigon montecarlo --trials {trials} --workers {workers}: {wall:.1f} s wall, start to exit "
              f"({wall / trials * 1e3:.1f} ms per trial); CPU {cpu:.1f} s ({cpu / trials * 1e3:.1f} ms per trial, "
              f"CPU / 2 = {cpu / 2:.1f} s); load average {load0:.2f} at the start, {load1:.2f} at the end")
    wall, cpu, out = min(runs)
    scale = TARGET_TRIALS / trials
    verdict = "met" if wall * scale <= TARGET_S else "MISSED"
    note = "" if trials == TARGET_TRIALS else f" (scaled from {trials} trials)"
    print(f"target {TARGET_TRIALS} trials <= {TARGET_S:g} s on 2 cores: best of {len(runs)} runs "
          f"{wall * scale:.1f} s wall{note} -> {verdict}")
    print()
    print(out.rstrip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
