"""RobotModel: a kinematic parameter table with names and limits, read from and written to TOML.

The robot-file schema (a contract other tools rely on)::

    name = "ER3B-C30"
    convention = "dh"          # "dh" (paper eq. 1) or "mdh"
    [[joints]]
    a = 0.0                    # mm
    alpha = 90.0               # deg
    d = 367.5                  # mm
    theta = 0.0                # deg, offset added to the joint angle
    limits = [-170.0, 170.0]   # deg, optional
    beta = 0.0                 # deg, optional (Hayati)

A calibrated model is the same schema plus a ``[calibration]`` table (method, nominal robot name,
date, statistics). Files hold mm and degrees; the model holds mm and radians.
"""
from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import kinematics
from .chain_links import current_urdf_links, urdf_links  # noqa: F401  (re-exported)
from .errors import InputError
from .fileio import atomic_write_text, read_input_text, toml_dumps
from .kinematics import LENGTH_KINDS, PARAM_KINDS

JOINT_KEYS = {"a", "alpha", "d", "theta", "beta", "limits"}
TOP_KEYS = {"name", "convention", "joints", "calibration", "description", "source", "prior"}
#: [prior] keys besides per-parameter names: the standard deviation of every length / every angle
PRIOR_KEYS = {"length_mm", "angle_deg"}


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A serial robot's kinematic model.

    params: (n, 5) array, columns a [mm], alpha [rad], d [mm], theta [rad], beta [rad].
    limits: (n, 2) joint limits [rad], or None where the file gives none (then +-inf).
    """

    name: str
    convention: str
    params: np.ndarray
    limits: np.ndarray
    description: str = ""
    calibration: dict[str, Any] = field(default_factory=dict)
    #: the robot file's [prior] table (file units: mm for a and d, deg for angles): standard deviations
    #: of each parameter's deviation from this nominal value (``length_mm``, ``angle_deg`` and
    #: per-parameter entries such as ``d6 = 1.0``); empty: perigon's defaults (see identify.Prior)
    prior: dict[str, float] = field(default_factory=dict)

    @property
    def n_joints(self) -> int:
        return int(self.params.shape[0])

    # ------------------------------------------------------------------ parameter vector and names
    def vector(self) -> np.ndarray:
        """Flat kind-major parameter vector (5n,): a..., alpha..., d..., theta..., beta... (mm, rad)."""
        return self.params.T.reshape(-1).copy()

    def with_vector(self, vec: np.ndarray, **changes: Any) -> "RobotModel":
        """A copy with the parameters taken from a flat kind-major vector."""
        vec = np.asarray(vec, dtype=float)
        params = vec.reshape(5, self.n_joints).T.copy()
        return replace(self, params=params, **changes)

    def param_names(self) -> list[str]:
        """Names in vector order: a1..an, alpha1..alphan, d1.., theta1.., beta1.."""
        return [f"{kind}{j + 1}" for kind in PARAM_KINDS for j in range(self.n_joints)]

    def param_index(self, name: str) -> int:
        names = self.param_names()
        if name not in names:
            raise InputError(f"unknown parameter {name!r}; names are a1..a{self.n_joints}, "
                             f"alpha1.., d1.., theta1.., beta1..")
        return names.index(name)

    @staticmethod
    def is_length(name: str) -> bool:
        return name.rstrip("0123456789") in LENGTH_KINDS

    def names_hint(self) -> str:
        return f"a1..a{self.n_joints}, alpha1.., d1.., theta1.., beta1.."

    def joint_units(self) -> list[str]:
        """File unit of each joint value (every DH joint here is revolute: degrees)."""
        return ["deg"] * self.n_joints

    # ------------------------------------------------------------------ identifiability in words
    # (the same questions a URDF-born model answers in its own parameters, see perigon.urdf_model)
    def base_null_names(self) -> list[tuple[str, str]]:
        """Parameters that move the whole arm rigidly: (name, what)."""
        return [("theta1", "turns the whole arm about the base axis"),
                ("d1", "shifts the whole arm along the base axis")]

    def flange_names(self) -> list[str]:
        """The last link's parameters: a constant change of the flange frame."""
        return [f"{k}{self.n_joints}" for k in PARAM_KINDS]

    def flange_turn_names(self) -> list[str]:
        return [f"{k}{self.n_joints}" for k in ("alpha", "theta", "beta")]

    def beam_null_names(self) -> list[tuple[str, str]]:
        """A laser along the flange z axis: the last joint's d and theta."""
        n = self.n_joints
        return [(f"d{n}", "moves the flange along the laser beam"), (f"theta{n}", "turns the flange about the laser beam")]

    # ------------------------------------------------------------------ kinematics (radians in)
    def fk(self, q: np.ndarray) -> np.ndarray:
        """Flange poses (N, 4, 4) [mm] for joint vectors q (N, n) [rad]."""
        return kinematics.forward(self.convention, self.params, q)

    def param_jacobian(self, q: np.ndarray) -> np.ndarray:
        return kinematics.param_jacobian(self.convention, self.params, q)

    def joint_jacobian(self, q: np.ndarray) -> np.ndarray:
        return kinematics.joint_jacobian(self.convention, self.params, q)

    def ik(self, target: np.ndarray, q0: np.ndarray, **kw: Any) -> kinematics.IKResult:
        return kinematics.inverse(self.convention, self.params, target, q0, self.limits, **kw)

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) True where every joint of q (N, n) [rad] is inside its limits shrunk by margin [rad]."""
        q = np.atleast_2d(q)
        return np.all((q >= self.limits[:, 0] + margin) & (q <= self.limits[:, 1] - margin), axis=1)

    def finite_limits(self) -> np.ndarray:
        """Limits with infinite ends replaced by +-pi (for sampling)."""
        lim = self.limits.copy()
        lim[~np.isfinite(lim[:, 0]), 0] = -math.pi
        lim[~np.isfinite(lim[:, 1]), 1] = math.pi
        return lim

    # ------------------------------------------------------------------ files
    def to_toml_dict(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"name": self.name, "convention": self.convention}
        if self.description:
            doc["description"] = self.description
        joints = []
        for j in range(self.n_joints):
            a, alpha, d, theta, beta = self.params[j]
            row: dict[str, Any] = {"a": _num(a), "alpha": _num(math.degrees(alpha)), "d": _num(d),
                                   "theta": _num(math.degrees(theta))}
            if beta != 0.0:
                row["beta"] = _num(math.degrees(beta))
            lo, hi = self.limits[j]
            if np.isfinite(lo) or np.isfinite(hi):
                row["limits"] = [_num(math.degrees(lo)), _num(math.degrees(hi))]
            joints.append(row)
        doc["joints"] = joints
        if self.prior:
            doc["prior"] = dict(self.prior)
        if self.calibration:
            doc["calibration"] = self.calibration
        return doc

    def save(self, path: str | Path) -> None:
        """Write the model as a robot TOML file (atomically)."""
        atomic_write_text(path, toml_dumps(self.to_toml_dict()))


def _num(x: float) -> float:
    """Round away the last-bit noise of deg<->rad conversion (1e-12 is far below any tolerance)."""
    v = round(float(x), 12)
    return 0.0 if v == 0.0 else v


# ---------------------------------------------------------------------- parsing


def builtin_names() -> list[str]:
    """Names of the robots shipped with perigon."""
    return list(_builtin_names())


@functools.lru_cache(maxsize=1)
def _builtin_names() -> tuple[str, ...]:
    """The installed package's robot files do not change while it runs: listed once."""
    return tuple(sorted(p.name[:-5] for p in resources.files("perigon.robots").iterdir()
                        if p.name.endswith(".toml")))


def model_from_dict(doc: dict[str, Any], source: str = "<robot>") -> RobotModel:
    """Build a RobotModel from a parsed robot TOML document; errors name the source and field."""
    if not isinstance(doc, dict):
        raise InputError("not a robot file (expected a TOML table)", path=source)
    if doc.get("convention") == "urdf" or "urdf" in doc:
        from .urdf_model import model_from_toml_dict

        born = model_from_toml_dict(doc, source)
        prior = _parse_prior_names(doc.get("prior", {}), set(born.param_names()), born.names_hint(), source)
        return replace(born, prior=prior)
    if "joints" not in doc:
        kind = _guess_kind(doc)
        hint = f" (this looks like a {kind} file)" if kind else ""
        raise InputError(f"not a robot file: no [[joints]] table{hint}", path=source)
    unknown = set(doc) - TOP_KEYS
    if unknown:
        raise InputError(f"unknown key(s) {sorted(unknown, key=str)} in robot file", path=source)
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise InputError("field 'name' must be a non-empty string", path=source)
    convention = doc.get("convention", "dh")
    if convention not in kinematics.CONVENTIONS:
        raise InputError(f"field 'convention' must be \"dh\" or \"mdh\", got {_short_repr(convention)}",
                         path=source)
    joints = doc["joints"]
    if not isinstance(joints, list) or not joints or not all(isinstance(j, dict) for j in joints):
        raise InputError("'joints' must be a non-empty array of tables ([[joints]])", path=source)
    params = np.zeros((len(joints), 5))
    limits = np.tile([-np.inf, np.inf], (len(joints), 1))
    for j, joint in enumerate(joints):
        where = f"joint {j + 1}"
        extra = set(joint) - JOINT_KEYS
        if extra:
            raise InputError(f"{where}: unknown key(s) {sorted(extra, key=str)}", path=source)
        for k, kind in enumerate(PARAM_KINDS):
            if kind not in joint:
                if kind == "beta":
                    continue
                raise InputError(f"{where}: missing field '{kind}'", path=source)
            val = _as_float(joint[kind])
            if val is None or not math.isfinite(val):
                raise InputError(f"{where}: field '{kind}' must be a finite number, "
                                 f"got {_short_repr(joint[kind])}", path=source)
            params[j, k] = val if kind in LENGTH_KINDS else math.radians(val)
        if "limits" in joint:
            lim = joint["limits"]
            ends = [_as_float(v) for v in lim] if isinstance(lim, list) else []
            if len(ends) != 2 or None in ends:
                raise InputError(f"{where}: 'limits' must be [low, high] in degrees", path=source)
            lo, hi = ends
            if math.isnan(lo) or math.isnan(hi) or not lo < hi:
                raise InputError(f"{where}: 'limits' must satisfy low < high, got {lim}", path=source)
            limits[j] = (math.radians(lo), math.radians(hi))
    _check_units(params, source)
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise InputError("field 'description' must be a string", path=source)
    cal = doc.get("calibration", {})
    if not isinstance(cal, dict):
        raise InputError("'calibration' must be a table", path=source)
    prior = _parse_prior(doc.get("prior", {}), len(joints), source)
    return RobotModel(name=name, convention=convention, params=params, limits=limits,
                      description=description, calibration=cal, prior=prior)


def _parse_prior(raw: Any, n_joints: int, source: str) -> dict[str, float]:
    """The [prior] table: positive finite standard deviations, keyed by ``length_mm``, ``angle_deg``
    or a parameter name (a1.., alpha1.., d1.., theta1.., beta1..; mm or deg)."""
    names = {f"{k}{j + 1}" for k in PARAM_KINDS for j in range(n_joints)}
    return _parse_prior_names(raw, names, f"a1..a{n_joints}, alpha1.., d1.., theta1.., beta1..", source)


def _parse_prior_names(raw: Any, names: set[str], hint: str, source: str) -> dict[str, float]:
    """`_parse_prior` for any model's parameter ``names`` (``hint`` lists them in words)."""
    if not isinstance(raw, dict):
        raise InputError("'prior' must be a table ([prior])", path=source)
    out: dict[str, float] = {}
    for key, val in raw.items():
        if key not in PRIOR_KEYS and key not in names:
            raise InputError(f"[prior]: unknown key {_short_repr(key)}; use length_mm, angle_deg or a parameter "
                             f"name ({hint})", path=source)
        v = _as_float(val)
        if v is None or not math.isfinite(v) or v <= 0.0:
            raise InputError(f"[prior].{key} must be a positive number (a standard deviation, mm or deg), "
                             f"got {_short_repr(val)}", path=source)
        out[key] = v
    return out


#: a robot whose every link length is below this many "mm" was written in metres
METRES_LIKE_MM = 2.5


def _check_units(params: np.ndarray, source: str) -> None:
    """Refuse a table whose units look wrong: lengths in metres, or angles in radians (a twist or
    offset of 1.5708 "degrees" is pi/2 written in radians; real tables hold 90)."""
    lengths = np.abs(params[:, [0, 2]])
    if 0.0 < lengths.max() < METRES_LIKE_MM:
        raise InputError(f"every link length (a, d) is below {METRES_LIKE_MM:g} mm (largest "
                         f"{lengths.max():g}): these look like metres; robot files hold mm", path=source)
    for k, kind in ((1, "alpha"), (3, "theta"), (4, "beta")):
        deg = np.degrees(params[:, k])
        for j, v in enumerate(deg):
            # pi/2 or pi written in radians with 2 to 6 decimals (1.57, 1.571, 3.1416, ...): no real twist
            # or offset is 1.57 degrees, while 90 and 180 are everywhere
            for c, name in ((math.pi / 2, "pi/2"), (math.pi, "pi")):
                if abs(abs(v) - c) <= RADIANS_LIKE_TOL:
                    raise InputError(f"joint {j + 1}: {kind} = {v:g} looks like {name} in radians; robot files hold "
                                     "degrees (multiply radians by 180/pi)", path=source)


#: how close (in "degrees") to pi/2 or pi a twist or offset must be to be read as radians: covers
#: values rounded to 2 decimals (1.57 is 0.0008 from pi/2, 3.14 is 0.0016 from pi)
RADIANS_LIKE_TOL = 0.002


def _as_float(val: Any) -> float | None:
    """A TOML number as a float; None for a non-number (bool included) or an integer too large
    for a float (tomllib's integers are unbounded)."""
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        return None
    try:
        return float(val)
    except OverflowError:
        return None


def _short_repr(val: Any, limit: int = 40) -> str:
    """repr() for an error message, cut to ``limit`` characters; never raises (a >4300-digit
    integer or a deeply nested value has no repr)."""
    try:
        text = repr(val)
    except (ValueError, RecursionError):
        text = f"<{type(val).__name__}>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _guess_kind(doc: dict[str, Any]) -> str | None:
    if "table" in doc or "psd" in doc or "laser" in doc:
        return "rig"
    if "sets" in doc:
        return "plan"
    if "robot" in doc and "stations" in doc:
        return "truth"
    if "psd" in doc or "rotary_table" in doc:
        return "devices"
    return None


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file is an InputError naming it."""
    path = Path(path)
    text = read_input_text(path, "a TOML file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"malformed TOML: {exc}", path=str(path)) from None
    except ValueError as exc:            # e.g. an integer beyond Python's 4300-digit limit
        raise InputError(f"malformed TOML: {exc}", path=str(path)) from None
    except RecursionError:
        raise InputError("malformed TOML: values nested too deeply", path=str(path)) from None


def load_robot(spec: str | Path, base_link: str | None = None, tip_link: str | None = None, *,
               allow_prismatic: bool = False):
    """A robot by built-in name (e.g. ``er3b-c30``), by path to a robot TOML file (DH, or a URDF-born
    model), or by path to a URDF (``*.urdf``: the chain from ``base_link`` to ``tip_link``, defaults
    from `urdf_links`, else the root and the single leaf).

    A chain with a prismatic joint is refused unless ``allow_prismatic`` (fk and export): perigon's
    measurement, tracker and plan files hold every joint value in degrees."""
    model = _load_robot(str(spec), base_link, tip_link)
    kinds = getattr(model, "joint_types", ())
    if not allow_prismatic and "prismatic" in kinds:
        j = kinds.index("prismatic")
        raise InputError(f"joint {j + 1} ({model.joint_names[j]}) is prismatic: perigon's measurement, tracker and "
                         "plan files hold joint values in degrees, so a chain with a prismatic joint is supported by "
                         "fk and export only", path=str(spec))
    return model


def _load_robot(spec_str: str, base_link: str | None, tip_link: str | None):
    if spec_str.lower().endswith(".urdf"):
        from .urdf_file import load_urdf_robot

        default_base, default_tip = current_urdf_links()
        return load_urdf_robot(spec_str, base_link or default_base, tip_link or default_tip)
    if spec_str in builtin_names():
        text = resources.files("perigon.robots").joinpath(f"{spec_str}.toml").read_text()
        return model_from_dict(tomllib.loads(text), source=spec_str)
    path = Path(spec_str)
    if not path.exists() and path.suffix != ".toml" and "/" not in spec_str:
        raise InputError(f"unknown robot {spec_str!r}: not a built-in ({', '.join(builtin_names())}) "
                         "and no such file")
    return model_from_dict(read_toml(path), source=spec_str)
