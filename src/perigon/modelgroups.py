"""Parameter groups beyond the geometry, for laser-tracker calibrations (``--model``).

A kinematic (DH) model explains a robot's errors only as far as they are geometric. On real data
more is left (on the CTU Motoman data of examples/ctu-motoman, about 2.3 mm RMS), and each group
here models one candidate cause. None is used unless asked for, and the README and
`benchmarks/bench_ctu.py` show per group what it earns on held-out poses.

* ``compliance`` -- **joint compliance under gravity.** A joint whose drive is elastic deflects by
  its gravity torque over its stiffness. The torques come from the weights of the arm and the tool,
  unknown, so each joint j gets one coefficient per lumped weight k downstream of it::

      dq_j = sum_k c_jk * l_jk(q),   l_jk = ((p_k - o_j) x g) . z_j   [m]

  with o_j, z_j the origin and axis of joint j, g the unit gravity direction (base frame) and p_k
  three points: the elbow (origin of frame 2), the wrist (origin of frame 4) and the measured point
  (flange + R tool). l_jk is the lever arm, in metres, of a unit weight at p_k about axis j; c_jk
  (deg per m; rad per m inside) is that joint's compliance times the weight. The levers are
  computed with the nominal geometry at the recorded joint angles (the difference the calibrated
  geometry makes is second order), so dq is linear in c and its Jacobian exact. Gravity is the
  tracker's -z axis as the initial registration puts it into the base frame (a laser tracker is
  levelled), or ``--gravity X,Y,Z`` (base frame).
* ``harmonics`` -- **joint-angle-dependent errors** (gear and encoder eccentricity):
  dq_j = s1_j sin q_j + c1_j cos q_j + s2_j sin 2 q_j + c2_j cos 2 q_j (deg). The constant term is
  theta_j of the geometry.
* ``drift`` -- **the tracker frame moving during the session** (the tracker or its stand settling,
  the cell warming up): the measured positions, once in the base frame, are turned by a small
  rotation w(t) about the base axes and shifted by d(t) [mm], both piecewise linear in the
  acquisition time t with knots every ``drift_step`` (default: 100 poses; zero at the last knot:
  the frame as the session ended). Time is the data's ``time_s``, else integer point names (the
  pose number), else the row order. This is a property of the measuring session, not of the
  robot: it cleans the robot's parameters of the drift, and it can correct held-out points of the
  *same* session (same time axis, within its time span) before they are compared.

A calibrated model stores the groups in ``[calibration.model_groups]`` (file units: deg per m,
deg, mrad, mm) and `corrected_joints` applies them: every perigon command that evaluates a
calibrated model (validate, report, compensate) uses the corrected joints, q + dq(q).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .model import RobotModel

GROUPS = ("compliance", "harmonics", "drift")
JOINT_GROUPS = ("compliance", "harmonics")
#: lumped weights of the compliance group: (name, frame whose origin it is at; None = the measured point)
MASS_POINTS = (("elbow", 2), ("wrist", 4), ("tip", None))
HARMONIC_TERMS = ("sin1", "cos1", "sin2", "cos2")
#: typical sizes of the unknowns (solver scaling, and the identifiability test: a term is estimated when
#: the data determine it to better than this): compliance 0.1 deg per m of lever (0.1 deg of a shoulder
#: joint at full reach of a 1 m arm), harmonics 0.01 deg, drift 0.1 mrad and 0.1 mm
TYPICAL_COMPLIANCE_RAD_PER_M = math.radians(0.1)
TYPICAL_HARMONIC_RAD = math.radians(0.01)
TYPICAL_DRIFT_RAD = 1e-4
TYPICAL_DRIFT_MM = 0.1
#: a compliance term whose lever stays below this (m) at every point is structurally zero (the weight
#: lies on the joint's axis, e.g. the wrist centre on axis 4) and is left out
ZERO_LEVER_M = 1e-6
DEFAULT_DRIFT_STEP = 100.0
#: a calibration point whose residual is this many times the median residual is named as a likely outlier
OUTLIER_FACTOR = 8.0


def parse_model(spec: str | None) -> tuple[str, ...]:
    """``--model``: "geometric" (the default: no group), or groups joined by "+", e.g.
    "compliance", "compliance+drift", "geometric+harmonics"."""
    if spec is None:
        return ()
    parts = [p.strip().lower() for p in str(spec).split("+") if p.strip()]
    if not parts:
        raise InputError("--model: give geometric, or groups joined by '+' (compliance, harmonics, drift)")
    out = []
    for p in parts:
        if p == "geometric":
            continue
        if p not in GROUPS:
            raise InputError(f"--model: unknown group {p!r}; choose geometric, or any of {', '.join(GROUPS)} joined "
                             "by '+' (e.g. compliance+drift)")
        if p in out:
            raise InputError(f"--model: {p} is named twice")
        out.append(p)
    return tuple(g for g in GROUPS if g in out)


def model_label(groups) -> str:
    return "+".join(("geometric",) + tuple(groups))


# ---------------------------------------------------------------------- joint corrections


@dataclass(frozen=True)
class JointTerms:
    """The joint-correction terms of the joint groups: dq = phi(q) @ c.

    ``names``: one per term (``c2_wrist``, ``h3_sin1``); ``joint``: the joint (0-based) it
    corrects; ``group``: "compliance" or "harmonics"; ``unit``: the file unit of its coefficient
    ("deg/m" or "deg")."""

    names: list[str]
    joint: list[int]
    group: list[str]
    gravity: np.ndarray | None          # (3,) unit vector, base frame
    tip_mm: np.ndarray                  # (3,) the measured point in the flange frame [mm]

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def units(self) -> list[str]:
        return ["deg/m" if g == "compliance" else "deg" for g in self.group]

    def features(self, nominal: RobotModel, q: np.ndarray) -> np.ndarray:
        """phi (N, n, p): dq_j = sum_t phi[:, j, t] c_t (c in rad per m or rad)."""
        from .kinematics import chain_frames

        q = np.atleast_2d(np.asarray(q, dtype=float))
        big_n, n = q.shape
        phi = np.zeros((big_n, n, self.size))
        if not self.size:
            return phi
        need_lever = "compliance" in self.group
        if need_lever:
            f = chain_frames(nominal.convention, nominal.params, q)        # (n + 1, 3, 4, N)
            o = np.moveaxis(f[:, :, 3, :], 2, 1)                           # (n + 1, N, 3)
            z = np.moveaxis(f[:, :, 2, :], 2, 1)
            flange = nominal.fk(q)
            tip = flange[:, :3, 3] + flange[:, :3, :3] @ self.tip_mm
            points = {name: (tip if frame is None else o[min(frame, n)]) for name, frame in MASS_POINTS}
        # joint j (0-based) turns about z of frame j (dh) or frame j + 1 (mdh), through its origin
        axis = 0 if nominal.convention == "dh" else 1
        for t, (name, j, group) in enumerate(zip(self.names, self.joint, self.group)):
            if group == "compliance":
                where = name.split("_", 1)[1]
                a = j + axis
                lever = np.einsum("ni,ni->n", np.cross(points[where] - o[a], self.gravity), z[a]) / 1000.0
                phi[:, j, t] = lever
            else:
                kind = name.split("_", 1)[1]
                h = int(kind[-1])
                phi[:, j, t] = np.sin(h * q[:, j]) if kind.startswith("sin") else np.cos(h * q[:, j])
        return phi


def joint_terms(nominal: RobotModel, groups, gravity=None, tip_mm=(0.0, 0.0, 0.0)) -> JointTerms:
    """The terms of the joint groups among ``groups`` for a robot (see module docstring).

    Compliance: joint j (1-based) gets a term for each weight downstream of it: the elbow for joints
    1..2, the wrist for joints 1..4, the measured point for joints 1..n-1 (the last joint's axis
    carries only the tool, whose lever about it is the tool's own offset: left out)."""
    n = nominal.n_joints
    names, joint, group = [], [], []
    if "compliance" in groups:
        if gravity is None:
            raise InputError("the compliance group needs the gravity direction")
        for j in range(n - 1):
            for name, frame in MASS_POINTS:
                if frame is None or j < min(frame, n):          # the weight moves with joint j
                    names.append(f"c{j + 1}_{name}")
                    joint.append(j)
                    group.append("compliance")
    if "harmonics" in groups:
        for j in range(n):
            for kind in HARMONIC_TERMS:
                names.append(f"h{j + 1}_{kind}")
                joint.append(j)
                group.append("harmonics")
    g = None if gravity is None else np.asarray(gravity, dtype=float) / np.linalg.norm(gravity)
    return JointTerms(names=names, joint=joint, group=group, gravity=g, tip_mm=np.asarray(tip_mm, dtype=float))


def without_zero_terms(terms: JointTerms, nominal: RobotModel, q: np.ndarray) -> JointTerms:
    """The terms whose feature is not identically zero over the joint vectors q (see ZERO_LEVER_M)."""
    phi = terms.features(nominal, q)
    keep = [t for t in range(terms.size) if np.abs(phi[:, terms.joint[t], t]).max() > ZERO_LEVER_M]
    return JointTerms(names=[terms.names[t] for t in keep], joint=[terms.joint[t] for t in keep],
                      group=[terms.group[t] for t in keep], gravity=terms.gravity, tip_mm=terms.tip_mm)


def gravity_from_tracker(rotation: np.ndarray) -> np.ndarray:
    """Gravity (unit, base frame) for a levelled tracker whose frame maps into the base frame by
    ``rotation`` (tracker -> base): minus the tracker's z axis."""
    g = -np.asarray(rotation, dtype=float)[:, 2]
    return g / np.linalg.norm(g)


# ---------------------------------------------------------------------- drift


def drift_knots(time: np.ndarray, step: float = DEFAULT_DRIFT_STEP) -> np.ndarray:
    """Knots from the first to the last time, ``step`` apart (the last interval may be longer)."""
    lo, hi = float(np.min(time)), float(np.max(time))
    if not hi > lo:
        return np.array([lo])
    count = max(int(math.floor((hi - lo) / step)), 1)
    return np.linspace(lo, hi, count + 1)


def hat_basis(time: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(N, K) piecewise-linear interpolation weights of times over knots (each row sums to 1;
    times outside the knots take the end knot's value)."""
    t = np.clip(np.asarray(time, dtype=float), knots[0], knots[-1])
    out = np.zeros((t.size, knots.size))
    if knots.size == 1:
        out[:, 0] = 1.0
        return out
    k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, knots.size - 2)
    w = (t - knots[k]) / (knots[k + 1] - knots[k])
    out[np.arange(t.size), k] = 1.0 - w
    out[np.arange(t.size), k + 1] += w
    return out


def apply_drift(world: np.ndarray, basis: np.ndarray, values: np.ndarray, centres=None) -> np.ndarray:
    """World positions (N, 3) [mm] moved by the drift: p + sum_k B_ik (w_k x (p - c_k) + d_k), with
    (w_k [rad], d_k [mm]) = values (K, 6) and c_k (K, 3) [mm] the middle of the points each knot
    acts on (so that a turn and a shift of the frame are not traded against each other)."""
    values = values.reshape(-1, 6)
    centres = np.zeros((values.shape[0], 3)) if centres is None else np.asarray(centres, dtype=float).reshape(-1, 3)
    w, d = basis @ values[:, :3], basis @ values[:, 3:]
    # sum_k B_ik w_k x (p - c_k) = w_i x p - sum_k B_ik (w_k x c_k)
    return world + np.cross(w, world) - basis @ np.cross(values[:, :3], centres) + d


def knot_centres(basis: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(K, 3) the weighted middle of the points (N, 3) each knot acts on."""
    weight = basis.sum(axis=0)
    return (basis.T @ points) / np.where(weight > 0, weight, 1.0)[:, None]


# ---------------------------------------------------------------------- stored models


def stored_groups(model: RobotModel) -> dict:
    """The ``[calibration.model_groups]`` table of a calibrated model ({} if none)."""
    table = (model.calibration or {}).get("model_groups")
    return table if isinstance(table, dict) else {}


def corrected_joints(model: RobotModel, q: np.ndarray, nominal: RobotModel | None = None,
                     source: str | None = None) -> np.ndarray:
    """q + dq(q) [rad] for a calibrated model with joint groups (q itself for any other model):
    the joint angles at which the model's geometry is to be evaluated."""
    table = stored_groups(model)
    terms = table.get("joint_terms")
    if not terms:
        return np.asarray(q, dtype=float)
    if nominal is None:
        from .calibrate import nominal_of

        nominal = nominal_of(model, source)
    jt, coef = terms_from_table(table, source)
    phi = jt.features(nominal, q)
    return np.atleast_2d(np.asarray(q, dtype=float)) + phi @ coef


def terms_from_table(table: dict, source: str | None = None) -> tuple[JointTerms, np.ndarray]:
    """(JointTerms, coefficients in rad per m or rad) from a model's [calibration.model_groups]."""
    where = f"{source} [calibration.model_groups]" if source else "[calibration.model_groups]"
    try:
        rows = table["joint_terms"]
        names = [str(r["name"]) for r in rows]
        joint = [int(r["joint"]) - 1 for r in rows]
        group = [str(r["group"]) for r in rows]
        value = np.array([float(r["value"]) for r in rows])
        gravity = table.get("gravity_base")
        tip = table.get("tip_mm", [0.0, 0.0, 0.0])
        jt = JointTerms(names=names, joint=joint, group=group,
                        gravity=None if gravity is None else np.asarray(gravity, dtype=float),
                        tip_mm=np.asarray(tip, dtype=float))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"malformed joint_terms ({exc})", path=where) from None
    if "compliance" in group and jt.gravity is None:
        raise InputError("compliance terms without gravity_base", path=where)
    return jt, np.radians(value)


def drift_from_table(table: dict) -> tuple[str, np.ndarray, np.ndarray, np.ndarray] | None:
    """(time axis, knots (K,), values (K, 6) in rad and mm, centres (K, 3) mm) of a stored drift, or None."""
    d = table.get("drift")
    if not isinstance(d, dict):
        return None
    knots = np.asarray(d["knots"], dtype=float)
    rot = np.asarray(d["rotation_mrad"], dtype=float) * 1e-3
    tr = np.asarray(d["translation_mm"], dtype=float)
    centres = np.asarray(d.get("centres_mm", np.zeros((knots.size, 3))), dtype=float)
    return str(d["time_axis"]), knots, np.hstack((rot, tr)), centres


def tracker_frame_from_table(model: RobotModel) -> tuple[np.ndarray, np.ndarray] | None:
    """(rotation (3, 3), translation (3,) [mm]) tracker -> base the calibration estimated, or None."""
    fr = (model.calibration or {}).get("tracker_frame")
    if not isinstance(fr, dict):
        return None
    try:
        return np.asarray(fr["rotation"], dtype=float).reshape(3, 3), np.asarray(fr["translation_mm"], dtype=float)
    except (KeyError, TypeError, ValueError):
        return None


def drift_corrected_xyz(model: RobotModel, data) -> tuple[np.ndarray | None, str]:
    """Tracker positions (N, 3) [mm, tracker frame] of ``data`` (TrackerData) with the calibration
    session's drift removed, or (None, why not). Only for points of the same session: the same time
    axis and times inside the drift's span."""
    table = stored_groups(model)
    drift = drift_from_table(table)
    frame = tracker_frame_from_table(model)
    if drift is None:
        return None, "the model has no drift group"
    axis, knots, values, centres = drift
    if frame is None:
        return None, "the model does not record its tracker frame"
    if data.time_axis != axis:
        return None, f"the drift runs on {axis!r}, these points carry {data.time_axis!r}"
    t = data.time
    # a little beyond the first and last calibration point (half a knot interval) the drift is held at its end value
    margin = 0.5 * float(np.ptp(knots)) / max(knots.size - 1, 1)
    if t.min() < knots[0] - margin or t.max() > knots[-1] + margin:
        return None, (f"these points' times ({t.min():g}..{t.max():g} {axis}) leave the calibration session's "
                      f"({knots[0]:g}..{knots[-1]:g})")
    rot, trans = frame
    world = data.points.xyz @ rot.T + trans
    moved = apply_drift(world, hat_basis(t, knots), values, centres)
    return (moved - trans) @ rot, f"drift of the calibration session removed ({axis} {t.min():g}..{t.max():g})"


def table_for_model(jt: JointTerms | None, coef: np.ndarray | None, std: np.ndarray | None, identified,
                    gravity_from: str, drift: dict | None, groups) -> dict:
    """The [calibration.model_groups] table (file units)."""
    out: dict = {"groups": list(groups), "model": model_label(groups)}
    if jt is not None and jt.size:
        rows = []
        for i, name in enumerate(jt.names):
            row = {"name": name, "group": jt.group[i], "joint": jt.joint[i] + 1, "unit": jt.units[i],
                   "value": _r(math.degrees(coef[i])), "identified": bool(identified[i])}
            if std is not None and math.isfinite(std[i]):
                row["std"] = _r(math.degrees(std[i]))
            rows.append(row)
        out["joint_terms"] = rows
        if jt.gravity is not None:
            out["gravity_base"] = [_r(v) for v in jt.gravity]
            out["gravity_from"] = gravity_from
        out["tip_mm"] = [_r(v) for v in jt.tip_mm]
        out["note"] = ("joint corrections dq = sum of value * feature, added to the recorded joint angles before the "
                       "geometry: compliance features are lever arms in m (value in deg per m), harmonic features "
                       "sin/cos of the joint angle (value in deg); see perigon.modelgroups")
    if drift is not None:
        out["drift"] = drift
    return out


def _r(v: float) -> float:
    v = round(float(v), 12)
    return 0.0 if v == 0.0 else v


# ---------------------------------------------------------------------- calibration


def _group_calibration_class():
    from .calibrate import Calibration
    from .constraints.groups import DRIFT, JOINT_MODEL

    class GroupCalibration(Calibration):
        """A tracker calibration with parameter groups: the groups' values are reported in
        ``model_groups`` (file units), not among the nuisance blocks."""

        def nuisance(self) -> dict[str, dict]:
            out = super().nuisance()
            out.pop(JOINT_MODEL, None)
            out.pop(DRIFT, None)
            return out

    return GroupCalibration


def calibrate_tracker(session, *, groups=(), data=None, params: str = "auto", loss: str = "linear",
                      threshold: float | None = None, prior: str | None = "default", workspace=None,
                      tracker_frame: str = "estimate", tool_mm=(0.0, 0.0, 0.0), tool_free: bool = True,
                      gravity=None, drift_step: float | None = None, baseline: bool = True):
    """A laser-tracker calibration with the parameter groups ``groups`` (module docstring);
    returns a Calibration whose model carries [calibration.model_groups] and the tracker frame.

    ``data``: the `perigon.trackerdata.TrackerData` the session's points came from (the drift group
    needs its times; without it the row order is the time). ``gravity``: (3,) base-frame gravity
    direction for the compliance group (default: the levelled tracker's -z)."""
    from .calibrate import _finish, _noise
    from .constraints.groups import DRIFT, JOINT_MODEL, TrackerWithGroups
    from .constraints.tracker import kabsch
    from .identify import (DEFAULT_THRESHOLD, Problem, default_candidates, parse_params, prior_vector, resolve_prior,
                           select_parameters, solve)

    groups = tuple(groups)
    nominal = session.nominal
    points = session.tracker
    if points is None:
        raise InputError("--method tracker needs tracker points")
    tool0 = np.asarray(tool_mm, dtype=float)
    frames = nominal.fk(points.q)
    r_init, _ = kabsch(points.xyz, frames[:, :3, 3] + frames[:, :3, :3] @ tool0)
    if gravity is not None:
        g = np.asarray(gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)) or np.linalg.norm(g) == 0:
            raise InputError("--gravity: give a non-zero direction X,Y,Z in the robot base frame")
        g_from = "--gravity"
    elif tracker_frame == "known":
        g, g_from = np.array([0.0, 0.0, -1.0]), "the base frame's -z (tracker frame = base frame)"
    else:
        g, g_from = gravity_from_tracker(r_init), "the tracker's -z axis (a levelled tracker), in the base frame"
    terms = None
    if set(groups) & set(JOINT_GROUPS):
        terms = without_zero_terms(joint_terms(nominal, groups, g / np.linalg.norm(g), tool0), nominal, points.q)
    time = knots = None
    axis = "row"
    if "drift" in groups:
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
    con = TrackerWithGroups(points, nominal, terms=terms, time=time, knots=knots,
                            estimate_frame=tracker_frame == "estimate", tool_mm=tool0, tool_free=tool_free,
                            noise=_noise(session))
    kinds = {"position", "frame"} if tracker_frame == "estimate" else {"position"}
    if tool_free:
        kinds.add("tool")
    mode, listed = parse_params(params, nominal)
    candidates = listed if listed is not None else default_candidates(nominal)
    problem = Problem(nominal, [con], candidates)
    threshold = DEFAULT_THRESHOLD if threshold is None else threshold
    selection = select_parameters(problem, threshold=threshold, forced=listed, kinds=kinds)
    prior_obj = resolve_prior(prior, nominal)
    free = selection.kept.copy()
    if prior_obj is not None:
        free |= np.array([b == "robot" and n in set(candidates) for b, n in zip(problem.block_of, problem.names)])
    solution = solve(problem, free, loss=loss, f_scale=3.0, prior_sd=prior_vector(problem, prior_obj))
    vals = problem.values(solution.x)
    label = model_label(groups)
    model = nominal.with_vector(vals["robot"], name=f"{nominal.name} calibrated (tracker, {label})")
    raw = problem.raw_residuals(solution.x)[0]
    rms = float(np.sqrt(np.mean(raw ** 2)))
    cls = _group_calibration_class()
    cal = cls(method="tracker", session=session, model=model, problem=problem, selection=selection,
              solution=solution, params_mode=params, candidates=candidates, residual_rms=rms,
              residual_unit="mm", prior=prior_obj)
    coef = std = None
    drift_doc = None
    if terms is not None:
        o = problem.offsets[JOINT_MODEL]
        coef = vals[JOINT_MODEL].copy()
        std = solution.std[o:o + terms.size]
        kept = solution.free[o:o + terms.size]
        dropped = [n for n, k in zip(terms.names, kept) if not k]
        if dropped:
            cal.notes.append(f"joint terms the data do not determine (held at 0): {', '.join(dropped)}")
    else:
        kept = None
    if knots is not None:
        d = vals[DRIFT].reshape(-1, 6)
        drift_doc = {"time_axis": axis, "knots": [_r(v) for v in knots], "centres_mm": [[_r(v) for v in c] for c in con.centres],
                     "rotation_mrad": [[_r(v * 1e3) for v in row[:3]] for row in d],
                     "translation_mm": [[_r(v) for v in row[3:]] for row in d],
                     "note": ("the measured positions, once in the base frame, are turned by rotation_mrad (about the "
                              "base axes through each knot's centres_mm) and shifted by translation_mm, interpolated linearly between "
                              "the knots of the time axis; zero at the last knot")}
        big = np.abs(d[:, :3]).max() * 1e3, np.abs(d[:, 3:]).max()
        cal.notes.append(f"tracker frame drift over the session: up to {big[0]:.3g} mrad and {big[1]:.3g} mm against "
                         f"its final placement ({knots.size} knots on the {axis} axis)")
    cal.extra["model_groups"] = table_for_model(terms, coef, std, kept if kept is not None else [], g_from, drift_doc,
                                                groups)
    rot, trans = con.frame(vals[FRAME_NAME])
    cal.extra["tracker_frame"] = frame_doc(rot, trans)
    if groups and baseline:
        # the geometric model fitted to the same data, so that a report can say what the groups earn
        geo = calibrate_tracker(session, groups=(), data=data, params=params, loss=loss, threshold=threshold,
                                prior=prior, workspace=workspace, tracker_frame=tracker_frame, tool_mm=tool_mm,
                                tool_free=tool_free, baseline=False)
        cal.extra["model_groups"]["baseline"] = {
            "joints": geo.model.to_toml_dict()["joints"], "tracker_tool_mm": geo.extra["tracker_tool_mm"],
            "residual_rms_mm": _r(geo.residual_rms),
            "note": "the geometric model (no groups) fitted to the same data, for comparison"}
    return _finish(cal, workspace)


FRAME_NAME = "tracker_frame"


def frame_doc(rot: np.ndarray, trans: np.ndarray) -> dict:
    """The tracker -> base transform as a TOML table (rotation matrix, translation mm)."""
    return {"rotation": [[_r(v) for v in row] for row in rot], "translation_mm": [_r(v) for v in trans],
            "note": "base = rotation @ tracker + translation_mm (the tracker frame the calibration estimated)"}


def record_tracker_frame(cal) -> None:
    """Add the estimated tracker frame to a tracker calibration made by `perigon.calibrate` (so that a
    report can give the absolute figure in it later) and rewrite its [calibration] table."""
    from dataclasses import replace

    if cal.problem is None or FRAME_NAME not in cal.problem.offsets:
        return
    con = next((c for c in cal.problem.constraints if hasattr(c, "frame") and hasattr(c, "r0")), None)
    if con is None:
        return
    rot, trans = con.frame(cal.problem.values(cal.solution.x)[FRAME_NAME])
    cal.extra["tracker_frame"] = frame_doc(rot, trans)
    cal.model = replace(cal.model, calibration=cal.calibration_table())


def point_residuals(cal) -> np.ndarray:
    """(N,) residual [mm] at each tracker point of a tracker calibration (measured minus model)."""
    raw = cal.problem.raw_residuals(cal.solution.x)
    for c, r in zip(cal.problem.constraints, raw):
        if getattr(c, "name", "") == "tracker":
            return np.linalg.norm(r.reshape(-1, 3), axis=1)
    raise ValueError("no tracker constraint")


def outlier_note(cal, names: list[str]) -> str | None:
    """Words naming the calibration points whose residual is beyond OUTLIER_FACTOR times the median."""
    try:
        e = point_residuals(cal)
    except ValueError:
        return None
    med = float(np.median(e))
    bad = np.flatnonzero(e > OUTLIER_FACTOR * med)
    if not bad.size or med <= 0:
        return None
    bad = bad[np.argsort(-e[bad])]
    listed = ", ".join(f"{names[i]} ({e[i]:.3g} mm)" for i in bad[:5]) + (", ..." if bad.size > 5 else "")
    return (f"likely outlier(s): point {listed}, more than {OUTLIER_FACTOR:g} times the median residual "
            f"({med:.3g} mm); check them, and leave them out with --exclude {','.join(names[i] for i in bad[:5])} "
            "if they are wrong")


def validate_model(nominal: RobotModel, model: RobotModel, points, *, tool_mm=(0.0, 0.0, 0.0), calibrated_tool_mm=None,
                   source: str | None = None, data=None):
    """`perigon.validate.validate` for a calibrated model that may carry parameter groups: its
    points are evaluated at the corrected joints and, where ``data`` (TrackerData) belongs to the
    calibration session, with that session's drift removed; the nominal model's at the recorded
    joints. Returns (Validation, words on what was applied, or "")."""
    from .measurements import TrackerPoints
    from .validate import Validation, validate

    table = stored_groups(model)
    if not table:
        return validate(nominal, model, points, tool_mm=tool_mm, calibrated_tool_mm=calibrated_tool_mm), ""
    applied = []
    q = corrected_joints(model, points.q, nominal=nominal, source=source)
    if table.get("joint_terms"):
        applied.append(f"the model's joint corrections ({table.get('model', '')})")
    xyz = points.xyz
    if table.get("drift") and data is not None:
        moved, why = drift_corrected_xyz(model, data)
        if moved is not None:
            xyz = moved
        applied.append(why)
    v_nom = validate(nominal, nominal, points, tool_mm=tool_mm, calibrated_tool_mm=tool_mm)
    v_cal = validate(nominal, model, TrackerPoints(q=q, xyz=xyz, rows=points.rows), tool_mm=tool_mm,
                     calibrated_tool_mm=calibrated_tool_mm)
    errors = {f: {"nominal": v_nom.errors[f]["nominal"], "calibrated": v_cal.errors[f]["calibrated"]}
              for f in v_nom.errors}
    tools = {"nominal": v_nom.tool_mm["nominal"], "calibrated": v_cal.tool_mm["calibrated"]}
    return Validation(points=len(points), errors=errors, tool_mm=tools, nominal_tool_mm=v_nom.nominal_tool_mm), \
        "; ".join(applied)
