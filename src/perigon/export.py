"""Export a (calibrated) robot model for other tools: URDF, JSON, or a DH table (CSV).

* `to_urdf`  — a chain base_link -> link1 ... linkN -> flange of revolute joints about their local
  z axes whose fixed origins reproduce the perigon chain exactly (both conventions, including
  Hayati's beta and the theta offsets); joint angle 0 in the URDF is q = 0 in perigon. URDF
  requires metres and radians, so the file holds those (and says so in a comment).
* `to_json`  — the parameter table in mm and degrees, limits and the ``[calibration]`` table.
* `to_dh_table` — CSV ``joint,a_mm,alpha_deg,d_mm,theta_deg,beta_deg,min_deg,max_deg``.

Each function takes a `RobotModel` and returns text; writing files is the caller's business.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
from typing import Any, Callable
from xml.sax.saxutils import quoteattr

import numpy as np

from .kinematics import A, ALPHA, BETA, D, THETA
from .model import RobotModel
from .poses import matrix_to_rpy
from .transforms import homogeneous, rx, ry, rz

#: the formula of joint j's transform in each convention (paper eq. 1 and Craig)
CONVENTION_FORMULAS = {
    "dh": "T_j = Rz(theta_j + q_j) Tz(d_j) Tx(a_j) Rx(alpha_j) Ry(beta_j)",
    "mdh": "T_j = Rx(alpha_j) Tx(a_j) Ry(beta_j) Rz(theta_j + q_j) Tz(d_j)",
}

DH_TABLE_HEADER = ("joint", "a_mm", "alpha_deg", "d_mm", "theta_deg", "beta_deg", "min_deg", "max_deg")


# ---------------------------------------------------------------------- elementary transforms


def _rx(t: float) -> np.ndarray:
    return homogeneous(rx(t))


def _ry(t: float) -> np.ndarray:
    return homogeneous(ry(t))


def _rz(t: float) -> np.ndarray:
    return homogeneous(rz(t))


def _tx(v: float) -> np.ndarray:
    return homogeneous(translation=(v, 0.0, 0.0))


def _tz(v: float) -> np.ndarray:
    return homogeneous(translation=(0.0, 0.0, v))


def joint_origins(model: RobotModel) -> list[np.ndarray]:
    """Fixed transforms (4, 4) [mm] of a chain of pure z rotations equivalent to the model.

    Returns n + 1 matrices O_1..O_n, O_flange such that for every q (rad)
    ``fk(q) = O_1 Rz(q_1) O_2 Rz(q_2) ... O_n Rz(q_n) O_flange``.

    * dh: T_j = Rz(theta_j) Rz(q_j) C_j with C_j = Tz(d_j) Tx(a_j) Rx(alpha_j) Ry(beta_j). Joint j turns
      about z of frame j-1, so O_1 = Rz(theta_1), O_j = C_{j-1} Rz(theta_j) and O_flange = C_n.
    * mdh: T_j = M_j Rz(theta_j) Tz(d_j) Rz(q_j) with M_j = Rx(alpha_j) Tx(a_j) Ry(beta_j) (Tz and Rz
      about the same axis commute). The constant part precedes the joint: O_j = M_j Rz(theta_j)
      Tz(d_j) and O_flange = I (the flange is frame n).
    """
    p = model.params
    n = model.n_joints
    origins = []
    if model.convention == "dh":
        prev = np.eye(4)
        for j in range(n):
            origins.append(prev @ _rz(p[j, THETA]))
            prev = _tz(p[j, D]) @ _tx(p[j, A]) @ _rx(p[j, ALPHA]) @ _ry(p[j, BETA])
        origins.append(prev)
    elif model.convention == "mdh":
        for j in range(n):
            origins.append(_rx(p[j, ALPHA]) @ _tx(p[j, A]) @ _ry(p[j, BETA]) @ _rz(p[j, THETA])
                           @ _tz(p[j, D]))
        origins.append(np.eye(4))
    else:  # pragma: no cover - RobotModel only holds known conventions
        raise ValueError(f"unknown convention {model.convention!r}")
    return origins


# ---------------------------------------------------------------------- number formatting


def _num(x: float, places: int = 12) -> float:
    """Round away last-bit noise (deg<->rad, cos(pi/2)); never returns -0.0."""
    v = round(float(x), places)
    return 0.0 if v == 0.0 else v


def _fmt(x: float, places: int = 12) -> str:
    return repr(_num(x, places))


# ---------------------------------------------------------------------- fitted points


def fitted_points(model: RobotModel) -> list[dict[str, Any]]:
    """Points a calibration fitted beside the kinematic table, as fixed frames of a URDF: the measured
    point on the flange (the tracker's reflector, the draw wire's attachment, the touch probe's stylus:
    parent ``flange``) and fixed points in the cell (a draw wire's anchor: parent ``base_link``). Each
    is {name, parent, xyz_mm, what}; none for a model without them."""
    cal = model.calibration or {}
    out: list[dict[str, Any]] = []

    def xyz(v) -> list[float] | None:
        if isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) for x in v):
            return [float(x) for x in v]
        return None

    tool = xyz(cal.get("tracker_tool_mm"))
    if tool is not None:
        out.append({"name": "reflector", "parent": "flange", "xyz_mm": tool,
                    "what": "the laser tracker's reflector, as the calibration estimated it"})
    if cal.get("method") == "distance":
        sensors = cal.get("sensors") if isinstance(cal.get("sensors"), list) else None
        entries = sensors or [{"anchor_mm": cal.get("anchor_mm"), "tool_mm": cal.get("tool_mm")}]
        for i, e in enumerate(entries):
            suffix = "" if len(entries) == 1 else f"_{i + 1}"
            a, t = xyz(e.get("anchor_mm")), xyz(e.get("tool_mm"))
            if a is not None:
                out.append({"name": f"wire_anchor{suffix}", "parent": "base_link", "xyz_mm": a,
                            "what": "where the draw wire leaves its housing (fitted), base frame"})
            if t is not None and any(t):
                out.append({"name": f"wire_attachment{suffix}", "parent": "flange", "xyz_mm": t,
                            "what": "where the draw wire is attached (fitted), flange frame"})
    stylus = (cal.get("nuisance") or {}).get("stylus")
    if isinstance(stylus, dict) and all(f"stylus_{c}_mm" in stylus for c in "xyz"):
        out.append({"name": "stylus", "parent": "flange", "xyz_mm": [float(stylus[f"stylus_{c}_mm"]) for c in "xyz"],
                    "what": "the touch probe's stylus ball centre (fitted), flange frame"})
    return out


def not_exported(model: RobotModel, fmt: str) -> list[str]:
    """What a format cannot carry of a calibrated model, in words (for a note on stderr)."""
    notes = []
    points = fitted_points(model)
    if points and fmt == "dh-table":
        notes.append("a DH table holds the joints only; the fitted " + ", ".join(
            f"{p['name']} ({', '.join(f'{v:.3f}' for v in p['xyz_mm'])}) mm in the {p['parent']} frame"
            for p in points) + " are in --format urdf (as fixed frames) and json (fitted_points)")
    groups = (model.calibration or {}).get("model_groups") or {}
    if groups.get("joint_terms") and fmt in ("urdf", "dh-table"):
        notes.append(f"the model's joint corrections ({groups.get('model', '')}: compliance or harmonics, "
                     "[calibration.model_groups]) cannot be written into a " + ("URDF" if fmt == "urdf" else "DH table")
                     + ": a tool using this export gets the geometry only; --format json keeps them")
    return notes


# ---------------------------------------------------------------------- URDF


def to_urdf(model: RobotModel) -> str:
    """URDF text of the model (see module docstring). Lengths in metres, angles in radians."""
    origins = joint_origins(model)
    n = model.n_joints
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Written by perigon from the kinematic model "
        f"({model.convention} convention: {CONVENTION_FORMULAS[model.convention]}).",
        "     Units: origin xyz in METRES, origin rpy in RADIANS (fixed-axis roll-pitch-yaw,",
        "     R = Rz(yaw) Ry(pitch) Rx(roll)), joint limits in RADIANS. perigon itself uses mm.",
        "     Every joint turns about its local z axis; the theta offsets and Hayati's beta are",
        "     folded into the joint origins, so joint angle 0 here is q = 0 in perigon.",
        "     Kinematics only: the links carry no inertia or geometry, and effort and velocity",
        "     limits are placeholders (0) to be filled in from the robot's datasheet. -->",
        f"<robot name={quoteattr(model.name)}>",
        '  <link name="base_link"/>',
    ]
    links = ["base_link"] + [f"link{j + 1}" for j in range(n)] + ["flange"]
    for j in range(n):
        lines += _urdf_joint(f"joint{j + 1}", links[j], links[j + 1], origins[j], model.limits[j])
        lines.append(f'  <link name="{links[j + 1]}"/>')
    lines += _urdf_joint("flange_fixed", links[n], "flange", origins[n], None)
    lines.append('  <link name="flange"/>')
    for p in fitted_points(model):
        origin = np.eye(4)
        origin[:3, 3] = p["xyz_mm"]
        lines.append(f"  <!-- {p['what']} -->")
        lines += _urdf_joint(f"{p['name']}_fixed", p["parent"], p["name"], origin, None)
        lines.append(f'  <link name="{p["name"]}"/>')
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def _urdf_joint(name: str, parent: str, child: str, origin: np.ndarray,
                limits: np.ndarray | None) -> list[str]:
    xyz = " ".join(_fmt(v / 1000.0, 15) for v in origin[:3, 3])          # mm -> m
    rpy = " ".join(_fmt(v, 15) for v in matrix_to_rpy(origin[:3, :3])[0])
    if limits is None:
        kind = "fixed"
    elif np.all(np.isfinite(limits)):
        kind = "revolute"
    else:
        kind = "continuous"
    out = [f'  <joint name="{name}" type="{kind}">',
           f'    <parent link="{parent}"/>',
           f'    <child link="{child}"/>',
           f'    <origin xyz="{xyz}" rpy="{rpy}"/>']
    if kind != "fixed":
        out.append('    <axis xyz="0 0 1"/>')
    if kind == "revolute":
        out.append(f'    <limit lower="{_fmt(limits[0], 15)}" upper="{_fmt(limits[1], 15)}" '
                   'effort="0" velocity="0"/>')
    out.append("  </joint>")
    return out


# ---------------------------------------------------------------------- JSON and DH table


def _limits_deg(lim: np.ndarray) -> list[float] | None:
    if not np.all(np.isfinite(lim)):
        return None
    return [_num(math.degrees(lim[0])), _num(math.degrees(lim[1]))]


def _joint_rows(model: RobotModel) -> list[dict[str, Any]]:
    rows = []
    for j in range(model.n_joints):
        a, alpha, d, theta, beta = model.params[j]
        rows.append({"joint": j + 1, "a_mm": _num(a), "alpha_deg": _num(math.degrees(alpha)),
                     "d_mm": _num(d), "theta_deg": _num(math.degrees(theta)),
                     "beta_deg": _num(math.degrees(beta)),
                     "limits_deg": _limits_deg(model.limits[j])})
    return rows


def _json_default(obj: Any) -> Any:
    """TOML dates and times (the only non-JSON types a robot file can hold) as ISO 8601 text."""
    if isinstance(obj, (_dt.datetime, _dt.date, _dt.time)):
        return obj.isoformat()
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


def to_json(model: RobotModel) -> str:
    """JSON text: name, convention, units, joints (a_mm, alpha_deg, d_mm, theta_deg, beta_deg,
    limits_deg = [min, max] or null when unlimited) and the calibration table."""
    doc: dict[str, Any] = {
        "name": model.name,
        "convention": model.convention,
        "convention_formula": CONVENTION_FORMULAS[model.convention],
        "units": {"length": "mm", "angle": "deg"},
        "joints": _joint_rows(model),
        "fitted_points": fitted_points(model),
        "calibration": model.calibration,
    }
    if model.description:
        doc["description"] = model.description
    return json.dumps(doc, indent=2, allow_nan=False, default=_json_default) + "\n"


def to_dh_table(model: RobotModel) -> str:
    """CSV text, header ``joint,a_mm,alpha_deg,d_mm,theta_deg,beta_deg,min_deg,max_deg``, one row per
    joint; min_deg and max_deg are empty for an unlimited joint. The convention is not in the
    table: the rows mean what `CONVENTION_FORMULAS[model.convention]` says."""
    lines = [",".join(DH_TABLE_HEADER)]
    for row in _joint_rows(model):
        lim = row["limits_deg"]
        cells = [str(row["joint"])] + [repr(row[k]) for k in DH_TABLE_HEADER[1:6]]
        cells += ["", ""] if lim is None else [repr(lim[0]), repr(lim[1])]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


#: format name -> function RobotModel -> text
FORMATS: dict[str, Callable[[RobotModel], str]] = {
    "urdf": to_urdf,
    "json": to_json,
    "dh-table": to_dh_table,
}


def export(model: RobotModel, fmt: str) -> str:
    """The model as text in format ``fmt`` (one of `FORMATS`). A URDF-born model: ``urdf`` is its
    source file with the corrected joint origins (perigon.urdf_file), ``json`` its model TOML as
    JSON; ``dh-table`` is refused (it has no DH table)."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; expected one of {sorted(FORMATS)}")
    if model.convention == "urdf":
        return _export_urdf_born(model, fmt)
    return FORMATS[fmt](model)


def _export_urdf_born(model, fmt: str) -> str:
    from .errors import InputError
    from .urdf_file import calibrated_urdf_text

    if fmt == "urdf":
        return calibrated_urdf_text(model)
    if fmt == "json":
        doc = model.to_toml_dict()
        doc["units"] = {"length": "mm", "angle": "deg", "prismatic joint values": "mm"}
        return json.dumps(doc, indent=2, allow_nan=False, default=_json_default) + "\n"
    raise InputError(f"--format {fmt}: {model.name} is a URDF-born model (joint origins, not a DH table); "
                     "export it as urdf or json")
