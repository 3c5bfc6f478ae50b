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
from .groupterms import (DEFAULT_DRIFT_STEP, GROUP_OPTIONS, GROUPS, JOINT_GROUPS, OUTLIER_FACTOR,  # noqa: F401
                         TRACKER_DATA, JointTerms, apply_drift, drift_knots, frame_doc, gravity_from_tracker,
                         hat_basis, joint_terms, knot_centres, model_label, outlier_note, parse_model,
                         point_residuals, session_data, table_for_model, without_zero_terms)
from .model import RobotModel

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


def commanded_joints(model: RobotModel, q_target: np.ndarray, nominal: RobotModel, iterations: int = 20) -> np.ndarray:
    """The joint angles q (N, n) [rad] to command so that a model with joint corrections is at
    ``q_target`` (its geometry's joints): q + dq(q) = q_target, by fixed-point iteration (dq changes
    by far less than q, so each step gains orders of magnitude)."""
    q_target = np.atleast_2d(np.asarray(q_target, dtype=float))
    q = q_target.copy()
    for _ in range(iterations):
        new = q_target - (corrected_joints(model, q, nominal=nominal) - q)
        done = np.nanmax(np.abs(new - q)) < 1e-13 if np.isfinite(new).any() else True
        q = new
        if done:
            break
    return q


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



# ---------------------------------------------------------------------- calibration


def calibrate_tracker(session, *, groups=(), data=None, params: str = "auto", loss: str | None = None,
                      threshold: float | None = None, prior: str | None = "default", workspace=None,
                      tracker_frame: str = "estimate", tool_mm=(0.0, 0.0, 0.0), tool_free: bool = True,
                      gravity=None, drift_step: float | None = None, baseline: bool = True):
    """A laser-tracker calibration with the parameter groups ``groups`` through the one pipeline
    (`perigon.calibrate.calibrate`, method ``tracker``, option ``model``). ``data``: the
    `perigon.trackerdata.TrackerData` the session's points came from (the drift group needs its
    times; without it the row order is the time); ``baseline``: with groups, also fit the geometric
    model to the same data (`add_baseline`, for the report)."""
    from .calibrate import calibrate
    from .identify import DEFAULT_THRESHOLD

    if data is not None:
        session.datasets[TRACKER_DATA] = [data]
    options = {"model": model_label(groups), "tracker_frame": tracker_frame, "tool": tuple(tool_mm),
               "fixed": set() if tool_free else {"tool"}}
    if gravity is not None:
        options["gravity"] = tuple(gravity)
    if drift_step is not None:
        options["drift_step"] = float(drift_step)
    threshold = DEFAULT_THRESHOLD if threshold is None else threshold
    cal = calibrate(session, "tracker", params=params, loss=loss, threshold=threshold, prior=prior,
                    workspace=workspace, **options)
    if groups and baseline:
        add_baseline(cal, options, params=params, loss=loss, threshold=threshold, prior=prior, workspace=workspace)
    return cal


def add_baseline(cal, options: dict, **calibrate_kw) -> None:
    """Fit the geometric model (no groups) to the same data as the grouped calibration ``cal`` and
    store it in [calibration.model_groups.baseline], so that a report can say on held-out points
    what the groups earn."""
    from dataclasses import replace

    from .calibrate import calibrate

    table = cal.extra.get("model_groups")
    if not table:
        return
    plain = {k: v for k, v in options.items() if k not in ("model", "gravity", "drift_step")}
    geo = calibrate(cal.session, "tracker", **calibrate_kw, **plain)
    table["baseline"] = {"joints": geo.model.to_toml_dict()["joints"], "tracker_tool_mm": geo.extra["tracker_tool_mm"],
                         "residual_rms_mm": round(float(geo.residual_rms), 9),
                         "note": "the geometric model (no groups) fitted to the same data, for comparison"}
    cal.model = replace(cal.model, calibration=cal.calibration_table())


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
