"""Refuse before touching anything: what every command checks before its first write.

* **The output** (`claim_output_file`, `claim_output_folder`): --out is never an input of the run
  and never a FIFO, device or folder where a file is meant; where it exists it must be a previous
  output of the same kind (a calibrated model for `calibrate`, a plan written by `perigon plan`, a
  session folder with its truth.toml for `simulate`, ...) unless ``--force`` is given; the folder
  it goes into must be writable; then it is locked (`perigon.fileio.claim_output`) for the rest of
  the run, so a second process writing the same --out is refused.
* **Inputs that must agree** (`check_rig_robot`, `check_plan_robot`, `check_same_robot`,
  `check_tracker_fits`): a rig naming another robot than --robot, plan joint hints for another
  number of joints, a model of another robot than --nominal, tracker points that no rigid
  registration (and tool offset) puts on the robot.

Each refusal is an InputError (exit 2) naming the file; nothing has been written when it is raised.
"""
from __future__ import annotations

import json
import math
import os
import stat
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .errors import InputError
from .fileio import claim_output, refuse_overwrite_input

SNIFF_BYTES = 4096
#: a TOML file larger than this is not a model perigon wrote (robot files are a few kB)
MAX_MODEL_BYTES = 4 * 1024 * 1024


# ---------------------------------------------------------------------------------------------- kinds


def _head(path: Path, n: int = SNIFF_BYTES) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(n)
    except OSError:
        return b""


def _starts_with(prefix: bytes) -> Callable[[Path], bool]:
    return lambda p: _head(p, len(prefix) + 3).lstrip(b"\xef\xbb\xbf").startswith(prefix)


def _contains(marker: bytes) -> Callable[[Path], bool]:
    return lambda p: marker in _head(p)


def _is_calibrated_model(p: Path) -> bool:
    try:
        if p.stat().st_size > MAX_MODEL_BYTES:
            return False
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, ValueError, RecursionError):
        return False
    cal = doc.get("calibration")
    return isinstance(doc.get("joints"), list) and isinstance(cal, dict) and "method" in cal


def _is_export_json(p: Path) -> bool:
    try:
        if p.stat().st_size > MAX_MODEL_BYTES:
            return False
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return False
    return isinstance(doc, dict) and {"name", "convention", "convention_formula", "units", "joints"} <= set(doc)


@dataclass(frozen=True)
class FileKind:
    what: str                          # "a calibrated model written by perigon calibrate"
    recognise: Callable[[Path], bool]


@dataclass(frozen=True)
class FolderKind:
    what: str                          # "a session folder written by perigon simulate"
    marker: str                        # the file that says a folder is one (e.g. truth.toml)
    recognise: Callable[[Path], bool]  # applied to the marker file


FILE_KINDS: dict[str, FileKind] = {
    "model": FileKind("a calibrated model written by perigon calibrate", _is_calibrated_model),
    "plan": FileKind("a pose plan written by perigon plan", _starts_with(b"# perigon pose plan")),
    "compensation": FileKind("a table written by perigon compensate",
                             _starts_with(b"row,x,y,z,roll,pitch,yaw,")),
    "urdf": FileKind("a URDF written by perigon export", _contains(b"<!-- Written by perigon")),
    "json": FileKind("a JSON model written by perigon export", _is_export_json),
    "dh-table": FileKind("a DH table written by perigon export",
                         _starts_with(b"joint,a_mm,alpha_deg,d_mm,theta_deg,beta_deg,min_deg,max_deg")),
    "iso9283-poses": FileKind("a pose table written by perigon iso9283 poses",
                              _starts_with(b"pose,x_cmd,y_cmd,z_cmd,roll,pitch,yaw,")),
}

FOLDER_KINDS: dict[str, FolderKind] = {
    "simulation": FolderKind("a session folder written by perigon simulate", "truth.toml",
                             _starts_with(b"# perigon simulation truth")),
    "demo": FolderKind("a report folder written by perigon demo", "report.html",
                       _contains(b"<title>perigon demo")),
    "reproduce": FolderKind("a report folder written by perigon reproduce", "reproduce.html",
                            _contains(b"<title>perigon reproduce")),
    "montecarlo": FolderKind("a folder written by perigon montecarlo", "montecarlo.csv",
                             _starts_with(b"trial_seed,method,")),
    "report": FolderKind("a report folder written by perigon report", "report.html",
                         _contains(b"<title>perigon report")),
}


def _first_line(path: Path) -> str:
    text = _head(path, 200).decode("utf-8", "replace").lstrip("\ufeff")
    line = text.splitlines()[0] if text.strip() else "(empty)"
    line = line if line.isprintable() else line.encode("unicode_escape").decode("ascii")
    return line if len(line) <= 60 else line[:57] + "..."


def _special(path: Path) -> str | None:
    """What ``path`` is if it exists and is not a regular file (None otherwise)."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    if stat.S_ISREG(st.st_mode):
        return None
    if stat.S_ISDIR(st.st_mode):
        return "a folder"
    if stat.S_ISFIFO(st.st_mode):
        return "a FIFO (named pipe)"
    return "a device or socket"


# ---------------------------------------------------------------------------------------------- outputs


def check_output_file(out: str | Path, kind: str, *, inputs: Iterable[str | Path | None] = (),
                      force: bool = False) -> Path:
    """Refuse an --out file that must not be written (see module docstring); returns its path."""
    k = FILE_KINDS[kind]
    out = Path(out)
    refuse_overwrite_input(out, *inputs)
    special = _special(out)
    if special == "a folder":
        raise InputError("is a folder; --out names the file to write", path=str(out))
    if special is not None:
        raise InputError(f"is {special}, not a regular file; perigon writes its outputs as regular files "
                         "(give a file name)", path=str(out))
    if os.path.lexists(out) and not force and not k.recognise(out):
        raise InputError(f"exists and is not {k.what} (it begins {_first_line(out)!r}); perigon never replaces "
                         "a file it did not write as such: choose another --out, or pass --force to replace it",
                         path=str(out))
    return out


def check_output_folder(out: str | Path, kind: str, names: Iterable[str] | None, *,
                        inputs: Iterable[str | Path | None] = (), force: bool = False) -> Path:
    """Refuse an --out folder whose files must not be replaced (see module docstring). ``names``: the
    files the command writes into it; None when they are not known before the run (a report: then
    only its marker file is checked, and the command checks the names again before it writes)."""
    k = FOLDER_KINDS[kind]
    out = Path(out)
    inputs = list(inputs)
    special = _special(out)
    if os.path.lexists(out) and special != "a folder":
        raise InputError("is a file; --out names a folder", path=str(out))
    if special != "a folder":
        return out
    names = [k.marker] if names is None else list(names)
    for name in names:
        refuse_overwrite_input(out / name, *inputs)
    existing = [n for n in names if os.path.lexists(out / n)]
    for n in existing:
        s = _special(out / n)
        if s is not None:
            raise InputError(f"is {s}, not a regular file; perigon writes its outputs as regular files",
                             path=str(out / n))
    marker = out / k.marker
    if existing and not force and not (marker.is_file() and k.recognise(marker)):
        shown = ", ".join(existing[:4]) + (f" and {len(existing) - 4} more" if len(existing) > 4 else "")
        raise InputError(f"holds {shown} and is not {k.what} (no {k.marker} of its own); perigon never "
                         "replaces files it did not write: choose another --out, or pass --force to replace "
                         "the files of the same names", path=str(out))
    return out


def _check_space(out: Path) -> None:
    """Refuse at once when the file system the output goes to is full (a later write would fail)."""
    try:
        st = os.statvfs(out.parent if not out.is_dir() else out)
    except OSError:
        return
    if st.f_bavail == 0 and st.f_blocks > 0:
        raise InputError(f"no space left on the file system holding {out.parent}", path=str(out))


def claim_output_file(out: str | Path, kind: str, *, inputs: Iterable[str | Path | None] = (),
                      force: bool = False) -> Path:
    """`check_output_file`, then lock ``out`` for the rest of the run (a second writer is refused)."""
    out = check_output_file(out, kind, inputs=inputs, force=force)
    claim_output(out)
    _check_space(out)
    return out


def claim_output_folder(out: str | Path, kind: str, names: Iterable[str] | None, *,
                        inputs: Iterable[str | Path | None] = (), force: bool = False) -> Path:
    """`check_output_folder`, then lock ``out`` for the rest of the run."""
    out = check_output_folder(out, kind, names, inputs=inputs, force=force)
    claim_output(out)
    _check_space(out)
    return out


# ---------------------------------------------------------------------------------------------- inputs

#: two robot tables describe the same robot when no length differs by more than this (mm) and no
#: angle by more than SAME_ROBOT_DEG: a calibration moves parameters by tenths of a mm, another
#: robot differs by tens or hundreds
SAME_ROBOT_MM = 5.0
SAME_ROBOT_DEG = 1.0


def robot_difference(a, b) -> str | None:
    """Why robot models ``a`` and ``b`` are not the same robot (None when they are)."""
    from .kinematics import PARAM_KINDS

    if a.n_joints != b.n_joints:
        return f"{a.n_joints} joints against {b.n_joints}"
    if a.convention != b.convention:
        return f"the {a.convention} convention against {b.convention}"
    if a.convention == "urdf":
        return _urdf_difference(a, b)
    for j in range(a.n_joints):
        for k, kind in enumerate(PARAM_KINDS):
            x, y = a.params[j, k], b.params[j, k]
            if kind in ("a", "d"):
                if abs(x - y) > SAME_ROBOT_MM:
                    return f"{kind}{j + 1} = {x:.3f} mm against {y:.3f} mm"
            else:
                d = abs((x - y + math.pi) % (2 * math.pi) - math.pi)
                if math.degrees(d) > SAME_ROBOT_DEG:
                    return f"{kind}{j + 1} = {math.degrees(x):.3f} deg against {math.degrees(y):.3f} deg"
    return None


def _urdf_difference(a, b) -> str | None:
    """`robot_difference` for URDF-born models: the same joints, and origins within the same bounds."""
    if a.joint_names != b.joint_names:
        return f"joints {', '.join(a.joint_names)} against {', '.join(b.joint_names)}"
    if a.n_origins != b.n_origins:
        return "a tip origin against none"
    oa, ob = a.offsets_folded().origins(), b.offsets_folded().origins()
    for j in range(a.n_origins):
        label = a.origin_labels()[j]
        dist = float(np.linalg.norm(oa[j, :3, 3] - ob[j, :3, 3]))
        if dist > SAME_ROBOT_MM:
            return f"origin {label} {dist:.3f} mm apart"
        turn = float(np.degrees(np.arccos(np.clip((np.trace(oa[j, :3, :3].T @ ob[j, :3, :3]) - 1) / 2, -1, 1))))
        if turn > SAME_ROBOT_DEG:
            return f"origin {label} turned {turn:.3f} deg"
    return None


def check_rig_robot(rig, rig_path: str | Path, robot_spec: str, nominal, *, flag: str = "--robot") -> None:
    """Refuse a rig file naming another robot than the one given with ``flag``."""
    from .model import builtin_names, load_robot

    named = getattr(rig, "robot", None)
    if not named:
        return
    builtins = builtin_names()
    if named in builtins and robot_spec in builtins:
        if named != robot_spec:
            raise InputError(f"names robot {named!r}, but {flag} is {robot_spec!r}; the rig was set up for "
                             f"one robot: give {flag} {named}, or correct the rig's robot", path=str(rig_path))
        return
    spec = named
    if named not in builtins:
        p = Path(named)
        spec = str(p if p.is_absolute() else Path(rig_path).parent / p)
        if not Path(spec).is_file():
            return                          # reported where the rig's robot is loaded, if it is needed
    try:
        rig_robot = load_robot(spec)
    except InputError:
        return
    why = robot_difference(rig_robot, nominal)
    if why is not None:
        raise InputError(f"names robot {named!r} ({rig_robot.name}), which is not {flag} {robot_spec!r} "
                         f"({nominal.name}): {why}", path=str(rig_path))


def check_plan_robot(plan, plan_path: str | Path, nominal) -> None:
    """Refuse plan joint hints (q_hint_deg) of another length than the robot's joints."""
    for i, s in enumerate(plan.sets):
        for t in s.targets:
            if t.q_hint is not None and len(t.q_hint) != nominal.n_joints:
                raise InputError(f"set {i + 1}, station {t.station}: q_hint_deg has {len(t.q_hint)} joint "
                                 f"angles, {nominal.name} has {nominal.n_joints} joints", path=str(plan_path),
                                 column="q_hint_deg")


def check_same_robot(model, model_path: str | Path, nominal, nominal_spec: str) -> None:
    """Refuse a calibrated model that is not a calibration of the robot ``nominal`` (--nominal)."""
    why = robot_difference(model, nominal)
    if why is not None:
        raise InputError(f"is a model of another robot ({model.name}) than --nominal {nominal_spec} "
                         f"({nominal.name}): {why}", path=str(model_path))


#: tracker points that no registration with a tool offset brings within this RMS (mm) of the robot's
#: positions are not of this robot (or not in mm): a real calibration starts within a few mm
GROSS_FIT_MM = 50.0
#: the gross check uses at most this many points, evenly spread over the file
GROSS_FIT_POINTS = 2000


def registered_tool_rms(model, q: np.ndarray, xyz: np.ndarray) -> float:
    """RMS (mm) of ``xyz`` (N, 3) against the model's positions of a point fixed in the flange frame
    (a tool or reflector offset, estimated) after a best-fit rigid registration (estimated): the
    "registered_tool" figure of perigon.validate."""
    from .measurements import TrackerPoints
    from .validate import tool_registered_errors

    errors, _ = tool_registered_errors(model, TrackerPoints(q=q, xyz=xyz))
    return float(np.sqrt(np.mean(errors ** 2)))


def check_tracker_fits(model, points, tracker_path: str | Path, what: str) -> None:
    """Refuse tracker points that belong to another robot than ``model`` (``what`` names it)."""
    if len(points) < 4:
        return
    pick = np.unique(np.linspace(0, len(points) - 1, min(len(points), GROSS_FIT_POINTS)).astype(int))
    rms = registered_tool_rms(model, points.q[pick], points.xyz[pick])
    if not math.isfinite(rms) or rms > GROSS_FIT_MM:
        raise InputError(f"these tracker points do not fit {what}: {rms:.1f} mm RMS even after a best-fit "
                         f"registration and tool offset (a real robot is within a few mm); are they of another "
                         "robot, another joint order, or another unit?", path=str(tracker_path))
