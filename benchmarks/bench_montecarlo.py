"""Benchmark: `perigon montecarlo --trials 1000` as a user runs it (issue 16). Target: <= 30 s on 2 cores.

Runs the command itself in a fresh process (imports, worker start-up, the figure and the files
included), with the default 10 sets, 50 + 50 tracker points and the methods pec, radius, tracker and
combined, two workers, and prints the wall time from start to exit; then the per-method summary
the command printed. The machine's load average is printed too: the figure is only as good as the
two cores were free.

Run: python benchmarks/bench_montecarlo.py [TRIALS]
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

TARGET_S = 30.0
TARGET_TRIALS = 1000


def main() -> int:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else TARGET_TRIALS
    workers = min(2, os.cpu_count() or 1)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-c", "import sys; from perigon.cli import main; sys.exit(main())",
               "montecarlo", "--trials", str(trials), "--workers", str(workers), "--out", os.path.join(tmp, "mc")]
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True)
        elapsed = time.perf_counter() - t0
    if res.returncode != 0:
        print(res.stderr, file=sys.stderr)
        return 1
    scaled = elapsed * TARGET_TRIALS / trials
    verdict = "met" if scaled <= TARGET_S else "MISSED"
    print(f"perigon montecarlo --trials {trials} --workers {workers}: {elapsed:.1f} s wall, start to exit "
          f"({elapsed / trials * 1e3:.1f} ms per trial); load average {load:.2f} at the start")
    note = "" if trials == TARGET_TRIALS else f" (scaled from {trials} trials)"
    print(f"target {TARGET_TRIALS} trials <= {TARGET_S:g} s on 2 cores: {scaled:.1f} s{note} -> {verdict}")
    print()
    print(res.stdout.rstrip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
