"""The parameter groups beyond geometry, as definitions: which terms, their features, the drift's
time basis, and the words and tables a calibration writes about them (see `perigon.modelgroups`
for what each group models, and `perigon.constraints.groups` for the constraint that fits them).

Nothing here reads files or runs a calibration: the constraint, the tracker method and the
commands that evaluate a calibrated model all build on these definitions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .constraints.base import Option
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


#: the tracker method's options for the groups (perigon.registry)
GROUP_OPTIONS = (
    Option("--model", "model", "text",
           "The model: geometric, or parameter groups beyond geometry joined by '+': compliance (joint compliance "
           "under gravity), harmonics (joint-angle-dependent errors), drift (the tracker frame moving during the "
           "session); e.g. compliance+drift (see perigon.modelgroups).", "geometric"),
    Option("--gravity", "gravity", "xyz",
           "--model compliance: gravity direction X,Y,Z in the robot base frame [default: the tracker's -z axis, a "
           "levelled tracker]."),
    Option("--drift-step", "drift_step", "float",
           "--model drift: knot spacing on the data's time axis (time_s in s, else the pose number or row) "
           "[default: 100 poses]."),
)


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
        if need_lever and nominal.convention not in ("dh", "mdh"):
            from .errors import InputError

            raise InputError("the compliance group is written on DH link frames; this robot is URDF-born: use the "
                             "geometric model (or the harmonics and drift groups)")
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


TRACKER_DATA = "tracker_data"


def session_data(session):
    """The `perigon.trackerdata.TrackerData` a session's tracker points were read from, or None."""
    got = session.data(TRACKER_DATA) if hasattr(session, "data") else []
    return got[0] if got else None




def frame_doc(rot: np.ndarray, trans: np.ndarray) -> dict:
    """The tracker -> base transform as a TOML table (rotation matrix, translation mm)."""
    return {"rotation": [[_r(v) for v in row] for row in rot], "translation_mm": [_r(v) for v in trans],
            "note": "base = rotation @ tracker + translation_mm (the tracker frame the calibration estimated)"}


def point_residuals(cal) -> np.ndarray:
    """(N,) residual [mm] at each tracker point of a tracker calibration (measured minus model)."""
    raw = cal.problem.raw_residuals(cal.solution.x)
    for c, r in zip(cal.problem.constraints, raw):
        if getattr(c, "kind", "") == "tracker":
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


