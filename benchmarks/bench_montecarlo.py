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

With ``--where N`` it also runs N trials in this process and prints where a trial's CPU time goes
(each part's own time, its callees in other parts excluded): the simulation, the constraints'
evaluations (residuals and Jacobians), the solver around them, the identifiability selection, the
report of a calibration (predicted accuracy, the [calibration] table), the rest of `calibrate`
(building the constraints and the problem), the validation, and the rest of the trial.

Run: python benchmarks/bench_montecarlo.py [TRIALS] [--repeat R] [--where N]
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


def where_the_time_goes(trials: int) -> list[str]:
    """CPU time per trial [ms] of each part (exclusive), over ``trials`` trials after one warm-up."""
    from perigon import calibrate as cal_mod, identify, montecarlo, validate
    from perigon.sim import run as sim_run

    own: dict[str, float] = {}
    stack: list[list] = []

    def timed(owner, name, label):
        fn = getattr(owner, name)

        def wrapper(*args, **kwargs):
            stack.append([label, time.process_time(), 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                label_, t0, inner = stack.pop()
                spent = time.process_time() - t0
                own[label_] = own.get(label_, 0.0) + spent - inner
                if stack:
                    stack[-1][2] += spent
        setattr(owner, name, wrapper)

    timed(montecarlo, "run_trial", "rest of the trial")
    timed(sim_run, "simulate", "simulation")
    timed(cal_mod, "calibrate", "calibrate: building constraints and problem")
    timed(identify.Problem, "evaluate", "calibrate: constraint evaluations")
    timed(cal_mod, "solve", "calibrate: solver around them")
    timed(cal_mod, "select_nuisance", "calibrate: selection")
    timed(cal_mod, "select_parameters", "calibrate: selection")
    timed(cal_mod, "finish", "calibrate: report (prediction, table)")
    timed(validate, "model_errors", "validation")
    spec = lambda seed: montecarlo.TrialSpec(seed=seed, methods=("pec", "radius", "tracker", "combined"),
                                             sets=10, tracker_points=50)
    montecarlo.run_trial(spec(0))
    own.clear()
    t0 = time.process_time()
    for seed in range(1, trials + 1):
        montecarlo.run_trial(spec(seed))
    total = (time.process_time() - t0) / trials * 1e3
    lines = [f"where a trial's CPU time goes ({trials} trials in one process, ms per trial, each part without "
             f"its callees): total {total:.1f}"]
    for label, spent in sorted(own.items(), key=lambda kv: -kv[1]):
        lines.append(f"  {label:45s} {spent / trials * 1e3:6.1f}")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trials", nargs="?", type=int, default=TARGET_TRIALS)
    parser.add_argument("--repeat", type=int, default=1, help="runs; the best wall time is judged")
    parser.add_argument("--where", type=int, default=0, metavar="N",
                        help="also run N trials in this process and print where their CPU time goes")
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
    if args.where:
        print()
        for line in where_the_time_goes(args.where):
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
