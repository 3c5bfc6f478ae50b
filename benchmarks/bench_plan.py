"""Benchmark: `perigon plan` as a user runs it (issue 16). Targets: --sets 10 <= 3 s, --sets 50 <= 15 s,
progress on stderr, peak memory <= 200 MB.

Runs `perigon plan --robot er3b-c30 --rig RIG --out PLAN --sets S` in a fresh process for S = 10 and
50, on the default rig (written with `perigon.rig.default_rig().save`) and on the example rig of
examples/real-rig, ``--repeat`` times each, and prints per run the wall time from start to exit,
the process's peak resident memory (its own getrusage, printed by the child as it exits), the
number of progress lines it wrote on stderr, and the predicted error of the chosen plan (after
base and TCP fit, as the command prints it): the planner's quality, which a faster planner must
not lose. The load average is printed: timings are only as good as the two cores were free; the
best of the repeats is judged.

Run: python benchmarks/bench_plan.py [--repeat R]
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = {10: 3.0, 50: 15.0}
TARGET_MB = 200.0
CHILD = """
import resource, sys
from perigon.cli import main
try:
    rc = main(sys.argv[1:])
except SystemExit as exc:
    rc = exc.code
sys.stderr.write(f"PEAK_RSS_KB {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}\\n")
sys.exit(rc)
"""


def run_plan(rig: Path, sets: int, out: Path) -> tuple[float, float, int, str]:
    """(wall s, peak RSS MB, progress lines on stderr, predicted error printed) of one run."""
    cmd = [sys.executable, "-c", CHILD, "plan", "--robot", "er3b-c30", "--rig", str(rig), "--out", str(out),
           "--sets", str(sets), "--force"]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        print(res.stderr, file=sys.stderr)
        raise SystemExit(1)
    peak_kb = int(re.search(r"PEAK_RSS_KB (\d+)", res.stderr).group(1))
    progress = sum(1 for line in res.stderr.splitlines() if line.startswith("["))
    row = next(line for line in res.stdout.splitlines() if line.startswith("this plan"))
    return wall, peak_kb / 1024.0, progress, row.split()[-1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs of each command; the best wall time is judged")
    args = parser.parse_args()
    verdicts = []
    with tempfile.TemporaryDirectory() as tmp:
        default = Path(tmp) / "rig.toml"
        subprocess.run([sys.executable, "-c", f"from perigon.rig import default_rig; default_rig().save({str(default)!r})"],
                       check=True)
        rigs = {"default rig": default, "examples/real-rig": ROOT / "examples" / "real-rig" / "rig.toml"}
        print(f"perigon plan --robot er3b-c30 --rig RIG --sets S, best of {args.repeat} runs; "
              f"load average {os.getloadavg()[0]:.2f} at the start")
        print(f"{'rig':18s} {'sets':>4s} {'wall (s), each run':>28s} {'best (s)':>9s} {'peak RSS (MB)':>14s} "
              f"{'progress lines':>15s} {'predicted error (mm)':>21s}")
        for label, rig in rigs.items():
            for sets in (10, 50):
                runs = [run_plan(rig, sets, Path(tmp) / "plan.toml") for _ in range(args.repeat)]
                walls = [r[0] for r in runs]
                peak = max(r[1] for r in runs)
                progress = min(r[2] for r in runs)
                predicted = {r[3] for r in runs}
                print(f"{label:18s} {sets:4d} {', '.join(f'{w:.2f}' for w in walls):>28s} {min(walls):9.2f} "
                      f"{peak:14.0f} {progress:15d} {', '.join(sorted(predicted)):>21s}")
                verdicts.append((label, sets, min(walls), peak, progress))
        print(f"load average {os.getloadavg()[0]:.2f} at the end")
    print()
    for label, sets, best, peak, progress in verdicts:
        ok_t, ok_m, ok_p = best <= TARGET_S[sets], peak <= TARGET_MB, progress > 0
        print(f"target {label}, --sets {sets}: <= {TARGET_S[sets]:g} s: {best:.2f} s -> {'met' if ok_t else 'MISSED'}; "
              f"peak <= {TARGET_MB:g} MB: {peak:.0f} MB -> {'met' if ok_m else 'MISSED'}; progress on stderr: "
              f"{progress} lines -> {'met' if ok_p else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
