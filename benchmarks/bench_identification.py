"""Benchmark: identification speed (issue 4) and its steadiness (issue 16). Targets: `calibrate
--method pec` on 10 sets <= 0.2 s; `--method tracker` on 50 points <= 30 ms of solver time; the
solver's time steady (identify.solve runs with one BLAS thread).

"calibrate" is the whole in-process calibration (constraints, QR selection, solve, covariance,
model); "solver" is identify.solve alone on the selected parameters (best of 7). The spread line
times 25 tracker solves one after the other and prints min / median / max: with two OpenBLAS
threads on a shared 2-core machine the same solve took between 17 and 229 ms.
Run: python benchmarks/bench_identification.py
"""
from __future__ import annotations

import os
import time

import numpy as np

from perigon import kinematics, predict
from perigon.calibrate import Session, build_constraints, calibrate
from perigon.identify import Problem, default_candidates, select_parameters, solve
from perigon.model import load_robot
from perigon.rig import default_rig
from perigon.sim.run import simulate


def cold() -> None:
    """Forget perigon's kept constants and answers, so that a repeat computes as on new data."""
    kinematics.clear_caches()
    predict.clear_caches()


def best_of(fn, repeats: int = 7) -> float:
    fn()
    out = []
    for _ in range(repeats):
        cold()
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def spread_ms(fn, runs: int = 25) -> tuple[float, float, float]:
    fn()
    times = []
    for _ in range(runs):
        cold()
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return min(times), float(np.median(times)), max(times)


def main() -> None:
    nominal, rig = load_robot("er3b-c30"), default_rig()
    sim = simulate(nominal, rig, sets=10, seed=0, tracker_points=50)
    ses = Session(nominal=nominal, nominal_id="er3b-c30", rig=rig, measurements=sim.measurements,
                  tracker=sim.tracker_calibration)
    print("identification, ER3B-C30, paper Table 1 errors, 10 sets (100 poses), 50 tracker points")
    print(f"{'method':10}  {'calibrate (ms)':>14}  {'solver (ms)':>11}  {'target':>14}  verdict")
    targets = {"pec": ("calibrate", 200.0), "tracker": ("solver", 30.0), "radius": (None, None),
               "combined": (None, None)}
    for method, (what, limit) in targets.items():
        t_cal = best_of(lambda: calibrate(ses, method)) * 1e3
        cons = build_constraints(method, ses)
        problem = Problem(nominal, cons, default_candidates(nominal))
        sel = select_parameters(problem)
        t_sol = best_of(lambda: solve(problem, sel.kept)) * 1e3
        if what is None:
            print(f"{method:10}  {t_cal:14.1f}  {t_sol:11.1f}  {'-':>14}")
            continue
        value = t_cal if what == "calibrate" else t_sol
        print(f"{method:10}  {t_cal:14.1f}  {t_sol:11.1f}  {what + ' <= ' + f'{limit:g}':>14}  "
              f"{'met' if value <= limit else 'MISSED'}")
    problem = Problem(nominal, build_constraints("tracker", ses), default_candidates(nominal))
    sel = select_parameters(problem)
    lo, med, hi = spread_ms(lambda: solve(problem, sel.kept))
    print(f"tracker solver, 25 runs in a row: min {lo:.1f} ms, median {med:.1f} ms, max {hi:.1f} ms "
          f"(max/median {hi / med:.2f}; load average {os.getloadavg()[0]:.2f} at the end)")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
