"""FIGAROH 1.0.2 driver for bench_calibration.py: the 50-point laser-tracker calibration of a
standard-DH robot, run in FIGAROH's own venv (pin 4, numpy 2; needs no perigon).

Reads an .npz written by bench_calibration (DH table [mm, rad], calibration joints [rad] and tracker
points [mm], validation joints), prints one JSON line: best solve time [ms], the calibrated model's
predicted validation points [mm] in its base frame, the number of estimated parameters. The robot
is built as a Pinocchio model in metres (FIGAROH's unit); the calibration is FIGAROH's documented
one: a BaseCalibration subclass with a position cost, its unified YAML configuration
(``full_params``, unknown base frame and reflector offset), ``initialize()`` then ``solve()``.
Usage: python figaroh_tracker.py DATA.npz REPEATS
"""
from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import os
import sys
import tempfile
import time
import warnings

import numpy as np
import pinocchio as pin
from figaroh.calibration.base_calibration import BaseCalibration
from figaroh.calibration.calibration_tools import calc_updated_fkm

CONFIG = """
robot:
  name: dh_robot
  properties: {{joints: {{active_joints: [{joints}]}}}}
tasks:
  calibration:
    enabled: true
    type: kinematic_calibration
    parameters: {{calibration_level: full_params, include_non_geometric: false}}
    kinematics: {{base_frame: universe, tool_frame: flange}}
    measurements:
      markers:
        - {{name: reflector, reference_joint: joint{n}, measurable_dof: [true, true, true, false, false, false]}}
      poses: {{base_pose: [0, 0, 0, 0, 0, 0], tool_pose: [0, 0, 0, 0, 0, 0]}}
    data: {{source_file: {data}, number_of_samples: {samples}}}
"""


def rot(axis: str, t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])}[axis]


class DHRobot:
    """Revolute-z joints whose placements carry the previous joint's Tz(d) Tx(a) Rx(alpha) Ry(beta)
    and this joint's Rz(theta); the last constant part is the frame "flange". Metres."""

    def __init__(self, params: np.ndarray):
        model = pin.Model()
        model.name = "dh_robot"
        parent, previous = 0, pin.SE3.Identity()
        for j, (a, alpha, d, theta, beta) in enumerate(params):
            parent = model.addJoint(parent, pin.JointModelRZ(), previous * pin.SE3(rot("z", theta), np.zeros(3)),
                                    f"joint{j + 1}")
            model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
            model.addBodyFrame(f"link{j + 1}", parent, pin.SE3.Identity(), 0)
            previous = pin.SE3(rot("x", alpha) @ rot("y", beta), np.array([a, 0.0, d]) * 1e-3)
        model.addFrame(pin.Frame("flange", parent, previous, pin.FrameType.OP_FRAME))
        self.model, self.data, self.q0 = model, model.createData(), pin.neutral(model)


class TrackerCalibration(BaseCalibration):
    def cost_function(self, var):
        return self.PEE_measured - calc_updated_fkm(self.model, self.data, var, self.q_measured, self.calib_config)


def calibrate(robot: DHRobot, config: str) -> TrackerCalibration:
    cal = TrackerCalibration(robot, config)
    # FIGAROH 1.0.2's config parser never sets these two, which its parameter selection reads:
    # the tracker frame (base) and the reflector offset (tip) are both unknown here
    cal.calib_config.update(known_baseframe=False, known_tipframe=False)
    cal.initialize()
    cal.solve(enable_logging=False)
    return cal


def main() -> None:
    data = np.load(sys.argv[1])
    repeats = int(sys.argv[2])
    params, q_cal, xyz_cal, q_val = data["params"], data["q_cal"], data["xyz_cal"], data["q_val"]
    n = params.shape[0]
    with tempfile.TemporaryDirectory() as tmp:
        csv, config = os.path.join(tmp, "calibration.csv"), os.path.join(tmp, "figaroh.yaml")
        header = "x1,y1,z1," + ",".join(f"joint{j + 1}" for j in range(n))
        np.savetxt(csv, np.hstack([xyz_cal * 1e-3, q_cal]), delimiter=",", header=header, comments="")
        with open(config, "w") as fh:
            fh.write(CONFIG.format(joints=", ".join(f"joint{j + 1}" for j in range(n)), n=n, data=csv,
                                   samples=len(q_cal)))
        robot = DHRobot(params)
        best = math.inf
        for _ in range(max(1, repeats)):
            with contextlib.redirect_stdout(io.StringIO()):           # FIGAROH prints a report
                t0 = time.perf_counter()
                cal = calibrate(robot, config)
                best = min(best, time.perf_counter() - t0)
    predicted = np.asarray(calc_updated_fkm(cal.model, cal.data, cal.var_, q_val, cal.calib_config))
    predicted = predicted.reshape(3, -1).T * 1e3                       # FIGAROH stacks x..., y..., z...
    import figaroh
    print(json.dumps({"time_ms": best * 1e3, "predicted_mm": predicted.tolist(), "n_params": len(cal.var_),
                      "converged": bool(cal.LM_result.success), "runs": max(1, repeats),
                      "version": f"figaroh {getattr(figaroh, '__version__', '?')}, pinocchio {pin.__version__}"}))


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    logging.disable(logging.CRITICAL)
    main()
