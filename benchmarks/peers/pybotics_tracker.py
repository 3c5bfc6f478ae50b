"""pybotics driver for bench_calibration.py: the 50-point laser-tracker calibration, run in pybotics'
own venv (numpy < 2; needs no perigon).

Reads an .npz written by bench_calibration: the equivalent modified-DH table (n, 4) [alpha, a,
theta, d] (pybotics' column order, rad, mm) and tool transform, a check set (joints and perigon's
flange positions), the calibration joints and tracker points [mm] and the validation joints. Prints
one JSON line: the FK gap to perigon [mm], the best solve time [ms], the predicted validation
points [mm]. Solved as pybotics documents it: `OptimizationHandler` masks and
`scipy.optimize.least_squares(optimize_accuracy, ..., method="lm")`. Free: the world frame (tracker
frame, 6), the tool position (3) and the chain parameters that neither of these nor another
parameter duplicates (link 1 is the world frame's, link 6's theta and d the tool's, link 3's d
duplicates link 2's along the parallel axes 2 and 3): 26 unknowns for the ER3B-C30.
Usage: python pybotics_tracker.py DATA.npz REPEATS
"""
from __future__ import annotations

import json
import math
import sys
import time
import warnings

import numpy as np


def main() -> None:
    import pybotics
    from pybotics.kinematic_chain import MDHKinematicChain
    from pybotics.optimization import OptimizationHandler, optimize_accuracy
    from pybotics.robot import Robot
    from pybotics.tool import Tool
    from scipy.optimize import least_squares

    data = np.load(sys.argv[1])
    repeats = int(sys.argv[2])
    mdh, tool = data["mdh"], data["tool"]

    def make_robot() -> Robot:
        return Robot(MDHKinematicChain.from_parameters(mdh.copy()), tool=Tool(matrix=tool.copy()))

    robot = make_robot()
    theirs = np.array([robot.fk(q)[:3, 3] for q in data["q_check"]])
    gap = float(np.abs(theirs - data["p_check"]).max())
    n = mdh.shape[0]
    chain_mask = np.ones((n, 4), dtype=bool)
    chain_mask[0] = False               # link 1: the world (tracker) frame
    chain_mask[-1, 2:] = False          # link 6 theta, d: the tool position
    chain_mask[2, 3] = False            # link 3 d: along the parallel axes 2 and 3, link 2's d
    tool_mask = [True, True, True, False, False, False]
    q_cal, x_cal = data["q_cal"], data["xyz_cal"]

    def solve():
        handler = OptimizationHandler(robot=make_robot(), kinematic_chain_mask=list(chain_mask.ravel()),
                                      tool_mask=tool_mask, world_mask=True)
        x0 = handler.generate_optimization_vector()
        res = least_squares(fun=optimize_accuracy, x0=x0, args=(handler, q_cal, x_cal), method="lm")
        handler.apply_optimization_vector(res.x)
        return handler.robot, res

    best = math.inf
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        calibrated, res = solve()
        best = min(best, time.perf_counter() - t0)
    predicted = np.array([calibrated.fk(q)[:3, 3] for q in data["q_val"]])
    print(json.dumps({"fk_gap_mm": gap, "time_ms": best * 1e3, "predicted_mm": predicted.tolist(),
                      "n_params": int(res.x.size), "n_evaluations": int(res.nfev), "converged": bool(res.success),
                      "runs": max(1, repeats), "version": f"pybotics {_version()}"}))


def _version() -> str:
    """pybotics's installed version (the package has no __version__ attribute)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pybotics")
    except PackageNotFoundError:
        return "(version unknown)"


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    np.seterr(all="ignore")
    main()

