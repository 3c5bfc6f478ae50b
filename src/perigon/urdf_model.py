"""A serial robot born from a URDF chain: its calibratable parameterisation and kinematics.

The chain from ``base_link`` to ``tip_link`` of a URDF, fixed joints folded in: joint j (1..n,
revolute, continuous or prismatic) moves link j about / along its unit ``axis``; its origin is the
transform from its parent link (every fixed joint since the previous movable joint folded in)

    O_j = Trans(x_j, y_j, z_j) R_ref,j Rx(rx_j) Ry(ry_j) Rz(rz_j)

followed by the joint motion Rot(axis_j, q_j + dq_j) (revolute) or Trans(axis_j (q_j + dq_j))
(prismatic). The flange (tip link) pose is T = O_1 M_1 ... O_n M_n O_tip, where O_tip (same form)
is the fixed transform from the last movable joint's child to the tip link when fixed joints lie
between them (then the model has a tip origin; otherwise the tip link is the last child).

Parameters (the vector, kind-major like the DH one): the origin positions x, y, z [mm, parent link
frame, absolute], the origin's small rotation errors rx, ry, rz [rad] about its own axes (applied
after R_ref, the URDF's rpy, so there is no gimbal lock however the URDF turns its frames), and
the joint zero offsets dq [rad; mm for prismatic]. Names: ``x1 .. xn, x_tip, y1 .., rx1 .., dq1 ..``.

A URDF chain is redundant (7 parameters per revolute joint where a line in space has 4): see
`UrdfModel.merged_words`. Analytic Jacobians: every parameter is a screw fixed in a link frame,
as in perigon.kinematics.

The files hold mm and degrees (metres and radians only inside a .urdf file); the model holds mm
and radians.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .transforms import rx, ry, rz

CONVENTION = "urdf"
ORIGIN_KINDS = ("x", "y", "z", "rx", "ry", "rz")
KINDS = ORIGIN_KINDS + ("dq",)
MOVABLE = ("revolute", "continuous", "prismatic")
#: suffix of the tip origin's parameter names
TIP = "_tip"


def rpy_matrix(rpy) -> np.ndarray:
    """URDF rpy [rad] -> rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    return rz(y) @ ry(p) @ rx(r)


def matrix_rpy(m: np.ndarray) -> tuple[float, float, float]:
    """Rotation -> URDF rpy [rad] (roll, pitch, yaw), R = Rz(yaw) Ry(pitch) Rx(roll); at pitch
    +-90 deg (gimbal lock) the roll carries the whole turn about the common axis."""
    m = np.asarray(m, dtype=float)
    cp = math.hypot(m[0, 0], m[1, 0])
    pitch = math.atan2(-m[2, 0], cp)
    if cp > 1e-6:
        return math.atan2(m[2, 1], m[2, 2]), pitch, math.atan2(m[1, 0], m[0, 0])
    # near gimbal lock: yaw from the rows that stay well conditioned, roll from the rest
    yaw = 0.0 if cp < 1e-12 else math.atan2(m[1, 0], m[0, 0])
    rest = (rz(yaw) @ ry(pitch)).T @ m             # = Rx(roll) up to rounding
    return math.atan2(rest[2, 1], rest[1, 1]), pitch, yaw


@dataclass(frozen=True, eq=False)
class UrdfModel:
    """A serial robot from a URDF chain (module docstring). Offers RobotModel's interface.

    xyz (m, 3) [mm] and ref_rot (m, 3, 3) the origins (m = n + 1 with a tip origin, else n),
    rot (m, 3) [rad] their rotation errors, offsets (n,) [rad or mm], axes (n, 3) unit joint axes
    in the joint frame, joint_types (n,) "revolute" or "prismatic", limits (n, 2) [rad or mm]
    (the fixed joints folded into each origin are `urdf_file.read_urdf_chain`'s second answer)."""

    name: str
    urdf: str
    base_link: str
    tip_link: str
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    links: tuple[str, ...]               # parent link of joint 1, child links of joints 1..n
    axes: np.ndarray
    xyz: np.ndarray
    ref_rot: np.ndarray
    rot: np.ndarray
    offsets: np.ndarray
    limits: np.ndarray
    has_tip: bool
    description: str = ""
    calibration: dict[str, Any] = field(default_factory=dict)
    prior: dict[str, float] = field(default_factory=dict)

    convention = CONVENTION

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_origins(self) -> int:
        return self.xyz.shape[0]

    # ------------------------------------------------------------------ parameter vector and names
    def vector(self) -> np.ndarray:
        """Kind-major (7n + 6 or 7n,): x.., y.., z.., rx.., ry.., rz.. of every origin, then dq.. (mm, rad)."""
        return np.concatenate((self.xyz.T.reshape(-1), self.rot.T.reshape(-1), self.offsets))

    def with_vector(self, vec: np.ndarray, **changes: Any) -> "UrdfModel":
        vec = np.asarray(vec, dtype=float)
        m, n = self.n_origins, self.n_joints
        if vec.shape != (6 * m + n,):
            raise ValueError(f"vector must have {6 * m + n} entries, got {vec.shape}")
        xyz = vec[:3 * m].reshape(3, m).T.copy()
        rot = vec[3 * m:6 * m].reshape(3, m).T.copy()
        return replace(self, xyz=xyz, rot=rot, offsets=vec[6 * m:].copy(), **changes)

    def origin_labels(self) -> list[str]:
        """Suffix of each origin's parameter names: "1".."n" and "_tip"."""
        return [str(j + 1) for j in range(self.n_joints)] + ([TIP] if self.has_tip else [])

    def param_names(self) -> list[str]:
        labels = self.origin_labels()
        return ([f"{k}{s}" for k in ORIGIN_KINDS for s in labels]
                + [f"dq{j + 1}" for j in range(self.n_joints)])

    def param_index(self, name: str) -> int:
        names = self.param_names()
        if name not in names:
            raise InputError(f"unknown parameter {name!r}; names are {self.names_hint()}")
        return names.index(name)

    def names_hint(self) -> str:
        n = self.n_joints
        tip = ", x_tip.. rz_tip (the tip origin)" if self.has_tip else ""
        return f"x1..x{n}, y.., z.., rx.., ry.., rz.. (joint origins){tip}, dq1..dq{n} (joint offsets)"

    def is_length(self, name: str) -> bool:
        kind = name.rstrip("0123456789")
        if kind.endswith(TIP):
            kind = kind[:-len(TIP)]
        if kind in ("x", "y", "z"):
            return True
        if kind == "dq":
            return self.joint_types[int(name[2:]) - 1] == "prismatic"
        return False

    def joint_units(self) -> list[str]:
        """File unit of each joint value: "deg" (revolute) or "mm" (prismatic)."""
        return ["mm" if t == "prismatic" else "deg" for t in self.joint_types]

    # ------------------------------------------------------------------ structure
    def origin_rotations(self) -> np.ndarray:
        """(m, 3, 3) R_ref Rx(rx) Ry(ry) Rz(rz) of every origin (computed once per model)."""
        return self._constants[0].copy()

    @cached_property
    def _constants(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The origin rotations, the rx/ry/rz screw axes and the joint axes in each parent frame:
        everything that does not depend on the joint values (the model is immutable)."""
        rots = np.array([r0 @ rx(a) @ ry(b) @ rz(c) for r0, (a, b, c) in zip(self.ref_rot, self.rot)])
        rot_axes = np.empty((self.n_origins, 3, 3))
        for i, (r0, (a, b, _)) in enumerate(zip(self.ref_rot, self.rot)):
            rot_axes[i, :, 0] = r0[:, 0]
            r1 = r0 @ rx(a)
            rot_axes[i, :, 1] = r1[:, 1]
            rot_axes[i, :, 2] = (r1 @ ry(b))[:, 2]
        joint_axes = np.einsum("jab,jb->ja", rots[:self.n_joints], self.axes)
        motion = np.array([_skew(a) for a in self.axes])
        return rots, rot_axes, joint_axes, motion, np.einsum("jab,jbc->jac", motion, motion)

    def origins(self) -> np.ndarray:
        """(m, 4, 4) every origin transform [mm] (fixed joints folded in)."""
        out = np.tile(np.eye(4), (self.n_origins, 1, 1))
        out[:, :3, :3] = self.origin_rotations()
        out[:, :3, 3] = self.xyz
        return out

    def offsets_folded(self) -> "UrdfModel":
        """The same kinematics with every joint zero offset folded into its origin (O Rot(a, dq), or
        O Trans(a dq) for a prismatic joint) and the offsets zero: what a URDF can hold."""
        o = self.origins()
        for j in range(self.n_joints):
            a, d = self.axes[j], self.offsets[j]
            if self.joint_types[j] == "prismatic":
                o[j, :3, 3] += o[j, :3, :3] @ (a * d)
            else:
                k = _skew(a)
                o[j, :3, :3] = o[j, :3, :3] @ (np.eye(3) + math.sin(d) * k + (1.0 - math.cos(d)) * (k @ k))
        return replace(self, xyz=o[:, :3, 3].copy(), ref_rot=o[:, :3, :3].copy(), rot=np.zeros_like(self.rot),
                       offsets=np.zeros_like(self.offsets))

    def _screws(self) -> tuple[np.ndarray, np.ndarray]:
        """Constant directions in each origin's parent frame: (m, 3, 3) of the rx, ry, rz screw axes
        (columns) and (n, 3) of each joint axis."""
        return self._constants[1], self._constants[2]

    # ------------------------------------------------------------------ kinematics (radians in)
    def _walk(self, q: np.ndarray):
        """Frames along the chain for q (N, n): per origin the parent rotation (N, 3, 3) and the
        origin point (N, 3); the flange pose (N, 4, 4)."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[None, :]
        n = self.n_joints
        if q.ndim != 2 or q.shape[1] != n:
            raise ValueError(f"q must have shape (N, {n}), got {q.shape}")
        big_n = q.shape[0]
        rots, _, _, skews, skews2 = self._constants
        r = np.broadcast_to(np.eye(3), (big_n, 3, 3))
        t = np.zeros((big_n, 3))
        parents, points = [], []
        for j in range(self.n_origins):
            parents.append(r)
            o = t + r @ self.xyz[j]
            points.append(o)
            rc = r @ rots[j]
            if j < n:
                phi = q[:, j] + self.offsets[j]
                a = self.axes[j]
                if self.joint_types[j] == "prismatic":
                    t = o + (rc @ a) * phi[:, None]
                    r = rc
                else:
                    s, c = np.sin(phi)[:, None, None], np.cos(phi)[:, None, None]
                    motion = np.eye(3) + s * skews[j] + (1.0 - c) * skews2[j]
                    r = rc @ motion
                    t = o
            else:
                r, t = rc, o
        pose = np.zeros((big_n, 4, 4))
        pose[:, :3, :3] = r
        pose[:, :3, 3] = t
        pose[:, 3, 3] = 1.0
        return parents, points, pose

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Tip-link poses (N, 4, 4) [mm] for joint vectors q (N, n) [rad; mm for prismatic]."""
        return self._walk(q)[2]

    def param_jacobian(self, q: np.ndarray) -> np.ndarray:
        """(N, 6, P): d(tip position) [mm per mm or per rad] then the world-frame angular displacement
        [rad per mm or per rad] for every parameter, in vector order."""
        parents, points, pose = self._walk(q)
        big_n, m, n = pose.shape[0], self.n_origins, self.n_joints
        tip = pose[:, :3, 3]
        rot_axes, joint_axes = self._screws()
        out = np.zeros((big_n, 6, 6 * m + n))
        for j in range(m):
            rp, o = parents[j], points[j]
            lever = tip - o
            for k in range(3):                                   # x, y, z along the parent axes
                out[:, :3, k * m + j] = rp[:, :, k]
            u = rp @ rot_axes[j]                                 # (N, 3, 3): columns rx, ry, rz
            for k in range(3):
                uk = u[:, :, k]
                out[:, :3, (3 + k) * m + j] = np.cross(uk, lever)
                out[:, 3:, (3 + k) * m + j] = uk
            if j < n:
                ua = rp @ joint_axes[j]
                col = 6 * m + j
                if self.joint_types[j] == "prismatic":
                    out[:, :3, col] = ua
                else:
                    out[:, :3, col] = np.cross(ua, lever)
                    out[:, 3:, col] = ua
        return out

    def joint_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Geometric joint Jacobian (N, 6, n): tip linear velocity [mm per rad or mm per mm], angular
        velocity [rad per rad or per mm]."""
        parents, points, pose = self._walk(q)
        _, joint_axes = self._screws()
        tip = pose[:, :3, 3]
        out = np.zeros((pose.shape[0], 6, self.n_joints))
        for j in range(self.n_joints):
            ua = parents[j] @ joint_axes[j]
            if self.joint_types[j] == "prismatic":
                out[:, :3, j] = ua
            else:
                out[:, :3, j] = np.cross(ua, tip - points[j])
                out[:, 3:, j] = ua
        return out

    def ik(self, target: np.ndarray, q0: np.ndarray, **kw: Any):
        from .kinematics import inverse_generic

        return inverse_generic(self.fk, self.joint_jacobian, self.n_joints, target, q0, self.limits, **kw)

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> np.ndarray:
        q = np.atleast_2d(q)
        return np.all((q >= self.limits[:, 0] + margin) & (q <= self.limits[:, 1] - margin), axis=1)

    def home(self) -> np.ndarray:
        """(n,) the controller's and planner's IK start [rad; mm]: the middle of each joint's limits
        (0 for a continuous joint), e.g. the Panda's elbow bent instead of its singular zero pose."""
        lim = self.limits
        mid = np.where(np.isfinite(lim).all(axis=1), lim.mean(axis=1), 0.0)
        return np.clip(mid, lim[:, 0], lim[:, 1])

    def finite_limits(self) -> np.ndarray:
        lim = self.limits.copy()
        lim[~np.isfinite(lim[:, 0]), 0] = -math.pi
        lim[~np.isfinite(lim[:, 1]), 1] = math.pi
        return lim

    # ------------------------------------------------------------------ identifiability in words
    def default_candidates(self) -> list[str]:
        """Every origin parameter and joint offset: the prior and the selection say which the data
        determine (a URDF chain is redundant, see `merged_words`)."""
        return self.param_names()

    def merged_words(self, name: str) -> str | None:
        """Why a parameter is (structurally) a combination of others, in words, or None."""
        kind, label = _split(name)
        if label is None:
            return None
        if label == TIP:
            return None
        j = int(label) - 1
        axis_name = self.joint_names[j]
        prismatic = self.joint_types[j] == "prismatic"
        along = _axis_component(self.axes[j])
        if kind == "dq" and not prismatic:
            return (f"joint {j + 1} ({axis_name}): its zero offset and its origin's rotation about the joint axis "
                    "turn the same frame about the same line (merged)")
        if kind == "dq" and prismatic:
            return (f"joint {j + 1} ({axis_name}, prismatic): its zero offset is a shift of its origin along the "
                    "joint axis (merged)")
        if kind in ("rx", "ry", "rz") and along == kind[1]:
            return (f"joint {j + 1} ({axis_name}): a rotation of its origin about the joint axis is the same as "
                    f"its zero offset dq{j + 1} (merged)")
        if kind in ("x", "y", "z"):
            nxt = f"joint {j + 2}'s origin" if j + 1 < self.n_joints else ("the tip origin" if self.has_tip else None)
            if prismatic:
                return (f"joint {j + 1} ({axis_name}, prismatic): a shift of its origin moves everything after it "
                        f"the same way whatever the joint value, as a shift of {nxt or 'the tip'} does (merged)")
            if nxt is not None:
                return (f"joint {j + 1} ({axis_name}): a shift of its origin along the joint axis is the same as "
                        f"the same shift of {nxt} (merged); across it the shifts merge with the other joints' "
                        "origins where axes are parallel")
        return None

    def base_null_names(self) -> list[tuple[str, str]]:
        """Parameters that move the whole arm rigidly: (name, what), for measurements blind to where the
        robot stands (relative ones, or a fitted base frame)."""
        out = [(f"{k}1", f"{'shifts' if k in 'xyz' else 'turns'} joint 1's origin, and with it the whole arm")
               for k in ORIGIN_KINDS]
        if self.joint_types[0] != "prismatic":
            out.append(("dq1", "turns the whole arm about joint 1's axis"))
        else:
            out.append(("dq1", "shifts the whole arm along joint 1's axis"))
        return out

    def flange_names(self) -> list[str]:
        """Parameters that change the flange frame by a constant transform: the tip origin's."""
        if not self.has_tip:
            return []
        return [f"{k}{TIP}" for k in ORIGIN_KINDS]

    def flange_turn_names(self) -> list[str]:
        if not self.has_tip:
            return []
        return [f"{k}{TIP}" for k in ("rx", "ry", "rz")]

    def beam_null_names(self) -> list[tuple[str, str]]:
        """A laser along the flange z axis: the tip origin's shift along z and turn about z."""
        if not self.has_tip:
            return []
        return [(f"z{TIP}", "moves the flange along the laser beam"),
                (f"rz{TIP}", "turns the flange about the laser beam")]

    # ------------------------------------------------------------------ files
    def to_toml_dict(self) -> dict[str, Any]:
        """The model TOML (mm, deg): the source URDF and links, and the chain's origins as they stand."""
        doc: dict[str, Any] = {"name": self.name, "convention": CONVENTION, "urdf": self.urdf,
                               "base_link": self.base_link, "tip_link": self.tip_link}
        if self.description:
            doc["description"] = self.description
        rots = self.origin_rotations()
        joints = []
        for j in range(self.n_joints):
            prismatic = self.joint_types[j] == "prismatic"
            conv = (lambda v: v) if prismatic else math.degrees
            row: dict[str, Any] = {"name": self.joint_names[j], "type": self.joint_types[j],
                                   "parent": self.links[j], "child": self.links[j + 1],
                                   "xyz": [_num(v) for v in self.xyz[j]],
                                   "rpy": [_num(math.degrees(v)) for v in matrix_rpy(rots[j])],
                                   "axis": [_num(v) for v in self.axes[j]],
                                   "offset": _num(conv(self.offsets[j]))}
            lo, hi = self.limits[j]
            if np.isfinite(lo) or np.isfinite(hi):
                row["limits"] = [_num(conv(lo)), _num(conv(hi))]
            joints.append(row)
        doc["joints"] = joints
        if self.has_tip:
            doc["tip"] = {"xyz": [_num(v) for v in self.xyz[-1]],
                          "rpy": [_num(math.degrees(v)) for v in matrix_rpy(rots[-1])]}
        if self.prior:
            doc["prior"] = dict(self.prior)
        if self.calibration:
            doc["calibration"] = self.calibration
        return doc

    def save(self, path: str | Path) -> None:
        from .fileio import atomic_write_text, toml_dumps

        atomic_write_text(path, toml_dumps(self.to_toml_dict()))


def _num(x: float) -> float:
    """Full precision (a URDF round trip is exact to 1e-9 m), without -0.0."""
    v = float(x)
    return 0.0 if v == 0.0 else v


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _split(name: str) -> tuple[str, str | None]:
    if name.endswith(TIP):
        return name[:-len(TIP)], TIP
    kind = name.rstrip("0123456789")
    return kind, (name[len(kind):] or None)


def _axis_component(axis: np.ndarray) -> str | None:
    """"x", "y" or "z" when the joint axis is (+-) that axis of its frame."""
    for k, c in enumerate("xyz"):
        if abs(abs(axis[k]) - 1.0) < 1e-12:
            return c
    return None


# ---------------------------------------------------------------------- reading the model TOML

TOP_KEYS = {"name", "convention", "urdf", "base_link", "tip_link", "description", "joints", "tip",
            "calibration", "prior"}
JOINT_KEYS = {"name", "type", "parent", "child", "xyz", "rpy", "axis", "offset", "limits"}


def model_from_toml_dict(doc: dict[str, Any], source: str) -> UrdfModel:
    """A UrdfModel from a model TOML written by `UrdfModel.to_toml_dict` (mm, deg); its [prior] is
    checked by the caller (perigon.model, which knows the [prior] keys of every robot file)."""
    unknown = set(doc) - TOP_KEYS
    if unknown:
        raise InputError(f"unknown key(s) {sorted(unknown, key=str)} in a URDF-born robot file", path=source)
    for key in ("urdf", "base_link", "tip_link"):
        if not isinstance(doc.get(key), str) or not doc.get(key):
            raise InputError(f"field {key!r} must be a non-empty string (the source URDF and its chain)", path=source)
    joints = doc.get("joints")
    if not isinstance(joints, list) or not joints or not all(isinstance(j, dict) for j in joints):
        raise InputError("'joints' must be a non-empty array of tables ([[joints]])", path=source)
    n = len(joints)
    tip = doc.get("tip")
    if tip is not None and not isinstance(tip, dict):
        raise InputError("'tip' must be a table", path=source)
    m = n + (1 if tip is not None else 0)
    xyz, ref = np.zeros((m, 3)), np.zeros((m, 3, 3))
    axes, offsets, limits = np.zeros((n, 3)), np.zeros(n), np.tile([-np.inf, np.inf], (n, 1))
    names, types, links = [], [], []

    def triple(table, key, where):
        v = table.get(key)
        if (not isinstance(v, list) or len(v) != 3
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
            raise InputError(f"{where}: '{key}' must be three finite numbers", path=source)
        return np.array(v, dtype=float)

    for j, row in enumerate(joints):
        where = f"joint {j + 1}"
        extra = set(row) - JOINT_KEYS
        if extra:
            raise InputError(f"{where}: unknown key(s) {sorted(extra, key=str)}", path=source)
        for key in ("name", "type", "parent", "child"):
            if not isinstance(row.get(key), str) or not row.get(key):
                raise InputError(f"{where}: field {key!r} must be a non-empty string", path=source)
        if row["type"] not in ("revolute", "prismatic"):
            raise InputError(f"{where}: type must be revolute or prismatic, got {row['type']!r}", path=source)
        if j == 0:
            links.append(row["parent"])
        elif row["parent"] != links[-1]:
            raise InputError(f"{where}: parent {row['parent']!r} is not joint {j}'s child {links[-1]!r}", path=source)
        links.append(row["child"])
        names.append(row["name"])
        types.append(row["type"])
        prismatic = row["type"] == "prismatic"
        xyz[j] = triple(row, "xyz", where)
        ref[j] = rpy_matrix(np.radians(triple(row, "rpy", where)))
        a = triple(row, "axis", where)
        if not abs(np.linalg.norm(a) - 1.0) < 1e-9:
            raise InputError(f"{where}: 'axis' must be a unit vector", path=source)
        axes[j] = a
        off = row.get("offset", 0.0)
        if isinstance(off, bool) or not isinstance(off, (int, float)) or not math.isfinite(off):
            raise InputError(f"{where}: 'offset' must be a finite number", path=source)
        offsets[j] = off if prismatic else math.radians(off)
        if "limits" in row:
            lim = row["limits"]
            if (not isinstance(lim, list) or len(lim) != 2
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in lim)
                    or not lim[0] < lim[1]):
                raise InputError(f"{where}: 'limits' must be [low, high] with low < high", path=source)
            limits[j] = lim if prismatic else np.radians(lim)
    if tip is not None:
        extra = set(tip) - {"xyz", "rpy"}
        if extra:
            raise InputError(f"tip: unknown key(s) {sorted(extra, key=str)}", path=source)
        xyz[-1] = triple(tip, "xyz", "tip")
        ref[-1] = rpy_matrix(np.radians(triple(tip, "rpy", "tip")))
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise InputError("field 'name' must be a non-empty string", path=source)
    cal = doc.get("calibration", {})
    if not isinstance(cal, dict):
        raise InputError("'calibration' must be a table", path=source)
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise InputError("field 'description' must be a string", path=source)
    return UrdfModel(name=name, urdf=doc["urdf"], base_link=doc["base_link"], tip_link=doc["tip_link"],
                      joint_names=tuple(names), joint_types=tuple(types), links=tuple(links), axes=axes,
                      xyz=xyz, ref_rot=ref, rot=np.zeros((m, 3)), offsets=offsets, limits=limits,
                      has_tip=tip is not None, description=description, calibration=cal)
