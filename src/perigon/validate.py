"""Validation against laser-tracker points: position errors of a model, three ways.

A tracker measures a reflector (or a probe tip) at an offset ``tool`` [mm] in the flange frame, so
the model's point is p + R tool. Three figures answer three questions:

* **absolute** (tracker frame = robot base frame, the reflector where ``tool`` says): how far the
  point really is from where the model puts it in the base frame. Relative constraints (PEC, radius,
  the table geometry) cannot see the base frame (theta1, d1), so for them this mixes the calibration
  with an unknown base placement.
* **registered** (best-fit rigid transform of the measured points onto the model's points, then
  errors): how well the model's *shape* of the workspace matches reality, independent of where the
  base frame is: what a user gets after a standard base-frame registration.
* **registered_tool** (base frame *and* the measured point's offset in the flange frame fitted, 6 + 3
  unknowns): what a user gets after the base registration and the TCP teach-in that every robot
  program starts with. The last link's errors (d6, a6, alpha6, theta6) and a tool's mounting are one
  constant transform in the flange frame, which the TCP absorbs. **This is the figure to read** for
  how accurately a calibrated robot will move a taught tool; the other two say how much of that the
  base and TCP set-up would have to make up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .constraints.tracker import kabsch
from .measurements import TrackerPoints
from .model import RobotModel

FRAMES = ("absolute", "registered", "registered_tool")
#: Gauss-Newton iterations of the TCP fit at most (it converges in about five)
TOOL_FIT_ITERATIONS = 50


@dataclass(frozen=True)
class ErrorStats:
    mean_mm: float
    max_mm: float
    rms_mm: float

    def as_dict(self) -> dict[str, float]:
        return {"mean_mm": self.mean_mm, "max_mm": self.max_mm, "rms_mm": self.rms_mm}


def stats(errors: np.ndarray) -> ErrorStats:
    return ErrorStats(float(np.mean(errors)), float(np.max(errors)), float(np.sqrt(np.mean(errors ** 2))))


def model_points(model: RobotModel, q: np.ndarray, tool_mm=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The model's measured point (N, 3) [mm]: flange origin + R_flange tool, base frame."""
    t = model.fk(q)
    return t[:, :3, 3] + t[:, :3, :3] @ np.asarray(tool_mm, dtype=float)


def _distances(measured: np.ndarray, predicted: np.ndarray, registered: bool,
               fit: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Distances [mm] between measured and predicted points (N, 3), the measured ones first moved by
    the best-fit rigid transform where ``registered`` (``fit``: that transform (R, t) where the
    caller has it already)."""
    if registered:
        r, t = kabsch(measured, predicted) if fit is None else fit
        measured = measured @ r.T + t
    return np.linalg.norm(measured - predicted, axis=1)


def position_errors(model: RobotModel, points: TrackerPoints, *, registered: bool,
                    tool_mm=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Distance [mm] between each measured point and the model's point (``tool_mm`` in the flange frame)."""
    return _distances(points.xyz, model_points(model, points.q, tool_mm), registered)


def tool_registered_errors(model: RobotModel, points: TrackerPoints, tool_mm=(0.0, 0.0, 0.0),
                           iterations: int = TOOL_FIT_ITERATIONS,
                           frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Errors [mm] after fitting the tracker-to-base transform and the point's offset in the flange
    frame together (Gauss-Newton on 9 unknowns from the Kabsch registration at ``tool_mm``), and the
    fitted offset (3,) [mm]. ``frames``: the model's flange frames at ``points.q`` where the caller
    has them already."""
    frames = model.fk(points.q) if frames is None else frames
    tool = np.asarray(tool_mm, dtype=float)
    predicted = frames[:, :3, 3] + frames[:, :3, :3] @ tool
    return _tool_fit(points.xyz, frames, tool, kabsch(points.xyz, predicted), iterations)


def _tool_fit(m: np.ndarray, frames: np.ndarray, tool_mm: np.ndarray, start: tuple[np.ndarray, np.ndarray],
              iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """`tool_registered_errors` from measured points m (N, 3) [mm], the model's flange frames
    (N, 4, 4), the starting offset (3,) [mm] and the Kabsch registration (R0, b0) at it.

    Residual R m_i + b - (p_i + R_i t): small rotation w of the registration (R = exp([w]x) R0),
    translation b, tool t; linear in b and t, so a few iterations converge to 1e-12 mm."""
    rot_f, p = frames[:, :3, :3], frames[:, :3, 3]
    tool = tool_mm.copy()
    rot, b = start
    n = m.shape[0]
    jac = np.zeros((n, 3, 9))
    jac[:, :, 3:6] = np.eye(3)
    jac[:, :, 6:9] = -rot_f
    for _ in range(iterations):
        world = m @ rot.T
        res = (world + b - (p + rot_f @ tool)).reshape(-1)
        # d(exp([w]x) world)/dw at w = 0 is -[world]x
        jac[:, 0, 1], jac[:, 0, 2] = world[:, 2], -world[:, 1]
        jac[:, 1, 0], jac[:, 1, 2] = -world[:, 2], world[:, 0]
        jac[:, 2, 0], jac[:, 2, 1] = world[:, 1], -world[:, 0]
        step, *_ = np.linalg.lstsq(jac.reshape(-1, 9), -res, rcond=None)
        rot = _rotation_matrix(*step[:3].tolist()) @ rot
        b = b + step[3:6]
        tool = tool + step[6:9]
        if np.abs(step).max() < 1e-13:
            break
    errors = np.linalg.norm(m @ rot.T + b - (p + rot_f @ tool), axis=1)
    return errors, tool


def _rotation_matrix(wx: float, wy: float, wz: float) -> np.ndarray:
    """The rotation (3, 3) of rotation vector (wx, wy, wz) [rad]: scipy's
    Rotation.from_rotvec(w).as_matrix() written out (the same quaternion and the same operations,
    hence the same numbers) without its array checks, for one small vector per Gauss-Newton step."""
    angle = math.sqrt(wx * wx + wy * wy + wz * wz)
    if angle <= 1e-3:
        a2 = angle * angle
        scale = 0.5 - a2 / 48 + a2 * a2 / 3840
    else:
        scale = math.sin(angle / 2) / angle
    x, y, z, w = scale * wx, scale * wy, scale * wz, math.cos(angle / 2)
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.array([[x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)],
                     [2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)],
                     [2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2]])


def model_errors(model: RobotModel, points: TrackerPoints, tool_mm=(0.0, 0.0, 0.0)) -> tuple[dict[str, np.ndarray], list[float]]:
    """One model's errors [mm] at every tracker point in the three frames (``FRAMES``), and the
    point offset [mm] the TCP fit finds; the model's frames and the base registration (which
    starts the TCP fit) are computed once for all three."""
    frames = model.fk(points.q)
    tool = np.asarray(tool_mm, dtype=float)
    predicted = frames[:, :3, 3] + frames[:, :3, :3] @ tool
    fit = kabsch(points.xyz, predicted)
    out = {"absolute": _distances(points.xyz, predicted, False),
           "registered": _distances(points.xyz, predicted, True, fit)}
    out["registered_tool"], fitted = _tool_fit(points.xyz, frames, tool, fit, TOOL_FIT_ITERATIONS)
    return out, [float(v) for v in fitted]


@dataclass(frozen=True)
class Validation:
    points: int
    errors: dict[str, dict[str, np.ndarray]]   # [absolute|registered|registered_tool][nominal|calibrated] -> (N,) mm
    tool_mm: dict[str, list[float]]            # fitted point offset in the flange frame, per model [mm]
    nominal_tool_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def summary(self) -> dict:
        """The `validate --json` document (keys are a contract)."""
        out: dict = {"points": self.points}
        for frame in ("absolute", "registered"):
            out[frame] = {name: stats(e).as_dict() for name, e in self.errors[frame].items()}
        tool = {name: stats(e).as_dict() for name, e in self.errors["registered_tool"].items()}
        tool["tool_mm"] = {name: [float(v) for v in t] for name, t in self.tool_mm.items()}
        out["registered_tool"] = tool
        out["nominal_tool_mm"] = [float(v) for v in self.nominal_tool_mm]
        return out


def validate(nominal: RobotModel, calibrated: RobotModel, points: TrackerPoints,
             tool_mm=(0.0, 0.0, 0.0), calibrated_tool_mm=None) -> Validation:
    """Errors of the nominal and the calibrated model at every tracker point, in the three frames.

    ``tool_mm``: the measured point's nominal offset in the flange frame [mm]; ``calibrated_tool_mm``:
    the calibrated model's own estimate of it (a tracker calibration's reflector), default ``tool_mm``."""
    tools = {"nominal": tuple(float(v) for v in tool_mm),
             "calibrated": tuple(float(v) for v in (tool_mm if calibrated_tool_mm is None else calibrated_tool_mm))}
    models = {"nominal": nominal, "calibrated": calibrated}
    errors: dict[str, dict[str, np.ndarray]] = {f: {} for f in FRAMES}
    fitted: dict[str, list[float]] = {}
    for name, model in models.items():
        per_frame, fitted[name] = model_errors(model, points, tools[name])
        for frame in FRAMES:
            errors[frame][name] = per_frame[frame]
    return Validation(points=len(points), errors=errors, tool_mm=fitted, nominal_tool_mm=tools["nominal"])
