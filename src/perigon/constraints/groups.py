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

from ..errors import InputError
from ..measurements import TrackerPoints
from ..model import RobotModel
from ..groupterms import (DEFAULT_DRIFT_STEP, JOINT_GROUPS, TYPICAL_COMPLIANCE_RAD_PER_M, TYPICAL_DRIFT_MM,
                          TYPICAL_DRIFT_RAD, TYPICAL_HARMONIC_RAD, JointTerms, apply_drift, drift_knots, frame_doc,
                          gravity_from_tracker, hat_basis, joint_terms, knot_centres, model_label, outlier_note,
                          session_data, table_for_model, without_zero_terms)
from .base import ROBOT, Block, State, skew

JOINT_MODEL = "joint_model"
DRIFT = "tracker_drift"


class TrackerWithGroups:
    """A `TrackerPositions` constraint (``inner``, its blocks, whitening and frame kept) plus joint
    corrections (``terms``) and a drift of the tracker frame over ``time`` with ``knots`` (module
    docstring). The last knot's drift is held at zero."""

    kind = "tracker"
    unit = "mm"

    def __init__(self, inner, nominal: RobotModel, *, terms: JointTerms | None = None,
                 time: np.ndarray | None = None, knots: np.ndarray | None = None):
        self.inner = inner                  # the plain tracker constraint (TrackerPositions) it extends
        points = inner.points
        tool_mm = inner.tool0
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
        self.joint_block = self.drift_block = None
        if self.terms is not None:
            typical = np.array([TYPICAL_COMPLIANCE_RAD_PER_M if g == "compliance" else TYPICAL_HARMONIC_RAD
                                for g in self.terms.group])
            # compliance coefficients are rad per m of lever: "rad" here is the turn of the joint when the
            # weight's lever arm is 1 m (the [calibration.nuisance] table shows them in deg)
            self.joint_block = Block(JOINT_MODEL, list(self.terms.names), np.zeros(self.terms.size),
                                     ["rad"] * self.terms.size, np.ones(self.terms.size, dtype=bool), typical,
                                     "joint corrections: compliance under gravity, joint-angle harmonics")
        if self.knots is not None:
            k = self.knots.size
            names = [f"drift{i + 1}_{c}" for i in range(k) for c in ("rx", "ry", "rz", "tx", "ty", "tz")]
            free = np.ones(6 * k, dtype=bool)
            free[-6:] = False                       # zero at the last knot: the frame as the session ended
            typical = np.tile([TYPICAL_DRIFT_RAD] * 3 + [TYPICAL_DRIFT_MM] * 3, k)
            self.drift_block = Block(DRIFT, names, np.zeros(6 * k), (["rad"] * 3 + ["mm"] * 3) * k, free, typical,
                                     "drift of the tracker frame over the session (piecewise linear in time)")

    @property
    def r0(self) -> np.ndarray:
        return self.inner.r0

    @property
    def frame_block(self) -> Block:
        return self.inner.frame_block

    @property
    def tool(self) -> Block:
        return self.inner.tool

    def frame(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.frame(values)

    def nulls(self, nominal):
        return self.inner.nulls(nominal)

    def blocks(self) -> list[Block]:
        return self.inner.blocks() + [b for b in (self.joint_block, self.drift_block) if b is not None]

    def sigma(self) -> np.ndarray:
        return self.inner.sigma()

    def whiten(self, rows: np.ndarray) -> np.ndarray:
        return self.inner.whiten(rows)

    def corrected_q(self, values: dict) -> np.ndarray:
        """q + dq at block values keyed by Block (as in a State) or by display name (Problem.values)."""
        if self.phi is None:
            return self.points.q
        c = values[self.joint_block] if self.joint_block in values else values[JOINT_MODEL]
        return self.points.q + self.phi @ c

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
            rot, trans = self.inner.frame(state.values[self.inner.frame_block])
            world = self.points.xyz @ rot.T + trans
            d = state.values[self.drift_block].reshape(-1, 6)
            wd = self.basis @ d
            r = r + (apply_drift(world, self.basis, d, self.centres) - world).reshape(-1)
        if not state.want_jacobian:
            return r, {}
        jac = dict(jac)
        if self.phi is not None:
            robot = state.robot
            frames = robot.fk(q_eff)
            lever = frames[:, :3, :3] @ state.values[self.inner.tool]
            jq = robot.joint_jacobian(q_eff)
            jpt = jq[:, :3] - skew(lever) @ jq[:, 3:]                      # (N, 3, n)
            jac[self.joint_block] = -(jpt @ self.phi).reshape(3 * n, -1)
        if wd is not None:
            turn = np.eye(3)[None] + skew(wd[:, :3])                        # (N, 3, 3)
            fb = self.inner.frame_block
            jac[fb] = (turn @ jac[fb].reshape(n, 3, 6)).reshape(3 * n, 6)
            k = self.basis.shape[1]
            jd = np.zeros((n, 3, k, 6))
            rel = world[:, None, :] - self.centres[None, :, :]                 # (N, K, 3)
            jd[..., :3] = -skew(rel).transpose(0, 2, 1, 3)                     # (N, 3, K, 3)
            jd[..., 3:] = np.eye(3)[None, :, None, :]
            jac[self.drift_block] = (jd * self.basis[:, None, :, None]).reshape(3 * n, -1)
        return r, jac




def with_groups(inner, session, options, groups) -> "TrackerWithGroups":
    """The tracker method's constraint with the parameter groups ``groups`` (perigon.modelgroups), around
    the plain tracker constraint ``inner`` the method built with the same options."""
    gravity, drift_step = options.get("gravity"), options.get("drift_step")
    nominal, points = session.nominal, session.tracker
    tool0 = np.asarray(options.get("tool") or (0.0, 0.0, 0.0), dtype=float)
    frame_mode = options.get("tracker_frame", "estimate")
    if gravity is not None:
        g = np.asarray(gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)) or np.linalg.norm(g) == 0:
            raise InputError("--gravity: give a non-zero direction X,Y,Z in the robot base frame")
        g_from = "--gravity"
    elif frame_mode == "known":
        g, g_from = np.array([0.0, 0.0, -1.0]), "the base frame's -z (tracker frame = base frame)"
    else:
        # the initial registration of the tracker frame (the nominal model): a levelled tracker's z is up
        g, g_from = gravity_from_tracker(inner.r0), "the tracker's -z axis (a levelled tracker), in the base frame"
    terms = None
    if set(groups) & set(JOINT_GROUPS):
        terms = without_zero_terms(joint_terms(nominal, groups, g / np.linalg.norm(g), tool0), nominal, points.q)
    time = knots = None
    axis = "row"
    if "drift" in groups:
        data = session_data(session)
        if data is not None:
            time, axis = data.time, data.time_axis
        else:
            time = np.arange(len(points), dtype=float)
        if drift_step is not None:
            step = float(drift_step)
        elif axis == "s":                       # about DEFAULT_DRIFT_STEP points per interval
            step = max(float(np.ptp(time)) * DEFAULT_DRIFT_STEP / len(points), 1e-9)
        else:
            step = DEFAULT_DRIFT_STEP
        knots = drift_knots(time, step)
        if knots.size < 2:
            raise InputError("--model drift: the points have a single acquisition time; a drift needs a session "
                             "spread over time")
    elif drift_step is not None:
        raise InputError("--drift-step applies to --model drift")
    if gravity is not None and terms is None:
        raise InputError("--gravity applies to --model compliance")
    con = TrackerWithGroups(inner, nominal, terms=terms, time=time, knots=knots)
    con.groups, con.gravity_from, con.time_axis = groups, g_from, axis
    return con


def report_tracker(cal, before) -> None:
    """The tracker method's entries: the tracker frame it estimated (so that a report can give the
    absolute figure), the reflector offset it started from, the parameter groups, and notes on the
    data (likely outliers, exclusions, units)."""
    from dataclasses import replace

    problem, solution = cal.problem, cal.solution
    con = next((c for c in problem.constraints if getattr(c, "kind", "") == "tracker"), None)
    if con is None:
        return
    vals = problem.values(solution.x)
    rot, trans = con.frame(vals[problem.name_of(con.frame_block)])
    cal.extra["tracker_frame"] = frame_doc(rot, trans)
    cal.extra["tracker_tool_start_mm"] = [_r(v) for v in con.tool.x0]
    data = session_data(cal.session)
    groups = getattr(con, "groups", ())
    if groups:
        terms = con.terms
        coef = std = kept = None
        if terms is not None:
            o = problem.offsets[problem.name_of(con.joint_block)]
            coef = solution.x[o:o + terms.size].copy()
            std = solution.std[o:o + terms.size]
            kept = solution.free[o:o + terms.size]
            dropped = [n for n, k in zip(terms.names, kept) if not k]
            if dropped:
                cal.notes.append(f"joint terms the data do not determine (held at 0): {', '.join(dropped)}")
        drift_doc = None
        if con.knots is not None:
            d = vals[problem.name_of(con.drift_block)].reshape(-1, 6)
            drift_doc = {"time_axis": con.time_axis, "knots": [_r(v) for v in con.knots],
                         "centres_mm": [[_r(v) for v in c] for c in con.centres],
                         "rotation_mrad": [[_r(v * 1e3) for v in row[:3]] for row in d],
                         "translation_mm": [[_r(v) for v in row[3:]] for row in d],
                         "note": ("the measured positions, once in the base frame, are turned by rotation_mrad (about "
                                  "the base axes through each knot's centres_mm) and shifted by translation_mm, "
                                  "interpolated linearly between the knots of the time axis; zero at the last knot")}
            big = np.abs(d[:, :3]).max() * 1e3, np.abs(d[:, 3:]).max()
            cal.notes.append(f"tracker frame drift over the session: up to {big[0]:.3g} mrad and {big[1]:.3g} mm "
                             f"against its final placement ({con.knots.size} knots on the {con.time_axis} axis)")
        table = table_for_model(terms, coef, std, kept if kept is not None else [], con.gravity_from, drift_doc,
                                groups)
        cal.extra["model_groups"] = table
        cal.model = replace(cal.model, name=f"{cal.session.nominal.name} calibrated (tracker, {model_label(groups)})")
    if data is not None:
        note = outlier_note(cal, data.names)
        if note:
            cal.notes.append(note)
        if data.excluded:
            cal.notes.append(f"left out (--exclude): point {', '.join(data.excluded)}")
        cal.notes.append(f"tracker data {data.source}"
                         + (f" joined by point name to {data.joints_source}" if data.joints_source else "")
                         + f": {len(data)} points, {data.units}")


def _r(v: float) -> float:
    v = round(float(v), 12)
    return 0.0 if v == 0.0 else v


__all__ = ["TrackerWithGroups", "JOINT_MODEL", "DRIFT", "ROBOT", "with_groups", "report_tracker"]
