"""Time and peak memory of `perigon calibrate` on long sessions (issue 17: linear in the number of sets).

For 1000, 2000 and 4000 sets of the paper's plan (random robot, seed 1) the session is simulated
once, then each method runs as its own `perigon calibrate` process; the peak resident memory is that
process's (ru_maxrss of the child), the time its wall clock. Targets: pec and combined on 4000 sets
<= 300 MB and <= 10 s. Run:  python benchmarks/bench_long_session.py [--sets 1000,2000,4000]
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

METHODS = ("pec", "combined")


def run_child(argv: list[str]) -> tuple[float, float]:
    """(wall seconds, peak MB) of one command in a fresh process (its own peak, from wait4)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {proc.stderr.read().decode()[-500:]}")
    return seconds, usage.ru_maxrss / 1024.0


def main(argv: list[str]) -> int:
    sets = [1000, 2000, 4000]
    if "--sets" in argv:
        sets = [int(v) for v in argv[argv.index("--sets") + 1].split(",")]
    exe = [str(Path(sys.executable).parent / "perigon")]           # the installed command of this venv
    print(f"{'sets':>6} {'method':<9} {'time (s)':>9} {'peak (MB)':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in sets:
            folder = Path(tmp) / f"s{n}"
            subprocess.run(exe + ["simulate", "--sets", str(n), "--errors", "random", "--seed", "1",
                                  "--out", str(folder)], check=True, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
            for method in METHODS:
                seconds, peak = run_child(exe + ["calibrate", str(folder), "--method", method,
                                                 "--out", str(Path(tmp) / f"m{n}{method}.toml")])
                print(f"{n:>6} {method:<9} {seconds:9.2f} {peak:10.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
