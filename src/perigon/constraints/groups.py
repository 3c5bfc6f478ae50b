"""Laser-tracker positions with the parameter groups beyond geometry (`perigon.modelgroups`).

The residual is that of `TrackerPositions` (three rows per point, mm, whitened per point by the
same covariance), evaluated at the corrected joints and, with the drift group, at the drifted
measured positions::

    r_i = W_i + sum_k B_ik (w_k x (W_i - c_k) + d_k) - (p_i(delta, q_i + dq_i) + R_i t),   W_i = R_tb x_i + t_tb
    dq_i = phi(q_i) c        (joint groups, block ``joint_model``: c in rad per m or rad)
    B_ik: hat weights of time t_i at knot k  (drift group, block ``tracker_drift``: w_k, d_k in rad, mm)

Jacobians (analytic): the robot, frame and tool blocks as `TrackerPositions` gives them at the
corrected joints, the frame's turned by (I + [w]x); dr/dc = -J_pt(q_i + dq_i) phi(q_i), with J_pt
the measured point's joint Jacobian (v - [R t]x w); dr/d(w_k, d_k) = B_ik [-[W_i - c_k]x | I] with W_i the
measured position in the base frame and c_k the middle of the points knot k acts on (fixed).
"""
from __future__ import annotations

import numpy as np

from ..measurements import TrackerPoints
from ..model import RobotModel
from ..modelgroups import (TYPICAL_COMPLIANCE_RAD_PER_M, TYPICAL_DRIFT_MM, TYPICAL_DRIFT_RAD, TYPICAL_HARMONIC_RAD,
                           JointTerms, apply_drift, hat_basis, knot_centres)
from .base import ROBOT, Block, State, skew
from .tracker import FRAME, TOOL, TrackerPositions

JOINT_MODEL = "joint_model"
DRIFT = "tracker_drift"


class TrackerWithGroups:
    """`TrackerPositions` plus joint corrections (``terms``) and a drift of the tracker frame over
    ``time`` with ``knots`` (module docstring). The last knot's drift is held at zero."""

    name = "tracker"
    unit = "mm"

    def __init__(self, points: TrackerPoints, nominal: RobotModel, *, terms: JointTerms | None = None,
                 time: np.ndarray | None = None, knots: np.ndarray | None = None, estimate_frame: bool = True,
                 tool_mm=(0.0, 0.0, 0.0), tool_free: bool = True, noise=None):
        self.inner = TrackerPositions(points, nominal, estimate_frame=estimate_frame, tool_mm=tool_mm,
                                      tool_free=tool_free, noise=noise)
        self.points = points
        self.terms = terms if terms is not None and terms.size else None
        self.phi = self.terms.features(nominal, points.q) if self.terms is not None else None
        self.knots = None if knots is None else np.asarray(knots, dtype=float)
        self.basis = None if self.knots is None else hat_basis(np.asarray(time, dtype=float), self.knots)
        # each knot's drift turns about the middle of the points it acts on (nominal model, base frame)
        self.centres = None
        if self.basis is not None:
            f = nominal.fk(points.q)
            self.centres = knot_centres(self.basis, f[:, :3, 3] + f[:, :3, :3] @ np.asarray(tool_mm, dtype=float))
        self.m = self.inner.m

    @property
    def r0(self) -> np.ndarray:
        return self.inner.r0

    def frame(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.frame(values)

    def blocks(self) -> list[Block]:
        out = self.inner.blocks()
        if self.terms is not None:
            typical = np.array([TYPICAL_COMPLIANCE_RAD_PER_M if g == "compliance" else TYPICAL_HARMONIC_RAD
                                for g in self.terms.group])
            units = ["rad/m" if g == "compliance" else "rad" for g in self.terms.group]
            out.append(Block(JOINT_MODEL, list(self.terms.names), np.zeros(self.terms.size), units,
                             np.ones(self.terms.size, dtype=bool), typical,
                             "joint corrections: compliance under gravity, joint-angle harmonics"))
        if self.knots is not None:
            k = self.knots.size
            names = [f"drift{i + 1}_{c}" for i in range(k) for c in ("rx", "ry", "rz", "tx", "ty", "tz")]
            free = np.ones(6 * k, dtype=bool)
            free[-6:] = False                       # zero at the last knot: the frame as the session ended
            typical = np.tile([TYPICAL_DRIFT_RAD] * 3 + [TYPICAL_DRIFT_MM] * 3, k)
            out.append(Block(DRIFT, names, np.zeros(6 * k), (["rad"] * 3 + ["mm"] * 3) * k, free,
                             typical, "drift of the tracker frame over the session (piecewise linear in time)"))
        return out

    def sigma(self) -> np.ndarray:
        return self.inner.sigma()

    def whiten(self, rows: np.ndarray) -> np.ndarray:
        return self.inner.whiten(rows)

    def corrected_q(self, values: dict) -> np.ndarray:
        if self.phi is None:
            return self.points.q
        return self.points.q + self.phi @ values[JOINT_MODEL]

    def evaluate(self, state: State):
        q_eff = self.corrected_q(state.values)
        self.inner.points = TrackerPoints(q=q_eff, xyz=self.points.xyz, rows=self.points.rows)
        try:
            r, jac = self.inner.evaluate(state)
        finally:
            self.inner.points = self.points
        n = len(self.points)
        wd = None
        if self.basis is not None:
            rot, trans = self.inner.frame(state.values[FRAME])
            world = self.points.xyz @ rot.T + trans
            d = state.values[DRIFT].reshape(-1, 6)
            wd = self.basis @ d
            r = r + (apply_drift(world, self.basis, d, self.centres) - world).reshape(-1)
        if not state.want_jacobian:
            return r, {}
        jac = dict(jac)
        if self.phi is not None:
            robot = state.robot
            frames = robot.fk(q_eff)
            lever = frames[:, :3, :3] @ state.values[TOOL]
            jq = robot.joint_jacobian(q_eff)
            jpt = jq[:, :3] - skew(lever) @ jq[:, 3:]                      # (N, 3, n)
            jac[JOINT_MODEL] = -(jpt @ self.phi).reshape(3 * n, -1)
        if wd is not None:
            turn = np.eye(3)[None] + skew(wd[:, :3])                        # (N, 3, 3)
            jac[FRAME] = (turn @ jac[FRAME].reshape(n, 3, 6)).reshape(3 * n, 6)
            k = self.basis.shape[1]
            jd = np.zeros((n, 3, k, 6))
            rel = world[:, None, :] - self.centres[None, :, :]                 # (N, K, 3)
            jd[..., :3] = -skew(rel).transpose(0, 2, 1, 3)                     # (N, 3, K, 3)
            jd[..., 3:] = np.eye(3)[None, :, None, :]
            jac[DRIFT] = (jd * self.basis[:, None, :, None]).reshape(3 * n, -1)
        return r, jac


__all__ = ["TrackerWithGroups", "JOINT_MODEL", "DRIFT", "ROBOT"]
