"""Laser-tracker data as trackers and controllers write it: any header case, point names, units.

Two layouts are read (docs/data-formats.md, "Laser-tracker data"):

* **one file** holding joint angles and measured positions per row (perigon's ``tracker.csv``,
  ``q1..q6,x,y,z``, or any export with such columns);
* **a points file joined by name to a joint log** (``--joints LOG.csv``): the tracker's export,
  e.g. ``Point,X,Y,Z`` in metres, and the controller's log of the joint angles at each named
  point, e.g. ``point,q1,...,q6`` in degrees. Rows are matched by the point name; a measured point
  without a joint row is refused (naming it), joint rows without a measurement are ignored (a log
  may hold every pose of a session while the points file holds a part of it).

Header cells are matched without regard to case or surrounding blanks. A unit may be written into
the header: ``x_m``, ``X [mm]``, ``q1 (rad)``, ``q1_deg`` (suffixes ``_m _mm _deg _rad``, or the unit
in brackets or parentheses). Recognised columns:

* point name: ``point``, ``name``, ``point_id``, ``pose_id``, ``pose``, ``id``, ``label`` (the first
  of these present; optional in the one-file layout);
* positions: ``x``, ``y``, ``z`` (tracker frame);
* joints: ``q1..qn``, ``j1..jn``, ``joint1..jointn``, ``axis1..axisn`` or the names given with
  ``--joint-columns`` (e.g. ``S1,L1,U1,R1,B1,T1``, in the robot's joint order);
* time (optional): ``time_s`` (seconds): the acquisition time of each point, used to follow a drift
  of the tracker frame over a session (`perigon.modelgroups`); without it, integer point names are
  taken as the acquisition order (a pose number), and otherwise the row order.

Units: the flags (``--length-unit mm|m``, ``--angle-unit deg|rad``) win over the header, which wins
over the defaults (mm, degrees); a flag contradicting the header is refused. Whatever the source,
values that look like the other unit are refused with the flag that fixes it: positions spanning
less than 5 "mm" while the arm moved (metres), or more than 100 "m" (millimetres read as metres);
joint values all within +-2 pi "degrees" (radians), or beyond +-2 pi "radians" (degrees).

Every problem is an InputError naming the file, row and column (rows count the header as row 1).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .constraints.base import Option
from .csvread import CsvInput, clip
from .errors import InputError
from .measurements import (MIN_TRACKER_POINTS, TrackerPoints, _check_duplicates, _check_spread, check_limits)

#: the tracker method's options for reading a CSV in the user's layout (perigon.registry)
READER_OPTIONS = (
    Option("--joints", "joints", "text",
           "A joint log joined by point name to the tracker CSV (which then needs only a point-name column and X, Y, "
           "Z, any case): columns point (or name, id, ...) and q1..qN (or --joint-columns)."),
    Option("--length-unit", "length_unit", "choice",
           "Unit of the measured positions where the header does not say it.", "mm", ("mm", "m")),
    Option("--angle-unit", "angle_unit", "choice",
           "Unit of the joint angles where the header does not say it.", "deg", ("deg", "rad")),
    Option("--joint-columns", "joint_columns", "text",
           "Names of the joint columns in joint order, comma-separated (e.g. S,L,U,R,B,T) where they are not q1..qN."),
    Option("--exclude", "exclude", "text",
           "Point names to leave out, comma-separated (e.g. an outlier the calibration names)."),
)

NAME_COLUMNS = ("point", "name", "point_id", "pose_id", "pose", "id", "label")
JOINT_PREFIXES = ("q", "j", "joint", "axis")
TIME_COLUMNS = ("time_s", "time", "t_s")
LENGTH_UNITS = {"mm": 1.0, "m": 1000.0}
ANGLE_UNITS = {"deg": 1.0, "rad": 180.0 / math.pi}
#: positions spanning less than this many "mm" while the arm moved are metres (as measurements.py)
METRES_LIKE_MM = 5.0
#: positions spanning more than this many "metres" are millimetres
MM_LIKE_M = 100.0

_UNIT_RE = re.compile(r"^(?P<base>.*?)(?:\s*[\[(]\s*(?P<u1>[a-z]+)\s*[\])]|_(?P<u2>mm|m|deg|rad|s))$")


def split_unit(cell: str) -> tuple[str, str | None]:
    """(base name, unit or None) of a header cell, lower-cased: ``"X [m]"`` -> ("x", "m"),
    ``"q1_rad"`` -> ("q1", "rad"), ``"time_s"`` -> ("time", "s"), ``"Point"`` -> ("point", None)."""
    text = " ".join(cell.strip().lower().split())
    m = _UNIT_RE.match(text)
    if m and m.group("base"):
        return m.group("base").strip(), m.group("u1") or m.group("u2")
    return text, None


@dataclass(frozen=True, eq=False)
class TrackerData:
    """Tracker points with their names, acquisition times and the units they were read in.

    ``points``: joint vectors (rad) and positions (mm, tracker frame) in file order; ``names``:
    point names (str; row numbers where the file has no name column); ``time``: acquisition time
    of each point in ``time_axis`` units ("s" for a time_s column, "pose number" for integer point
    names, "row" for the row order); ``units``: words on how the file was read."""

    points: TrackerPoints
    names: list[str]
    time: np.ndarray
    time_axis: str
    units: str
    source: str
    joints_source: str | None = None
    #: (M,) row of each point's joint angles in the joint log (None: the joints are in ``source``)
    joint_rows: np.ndarray | None = None
    unmatched_joint_rows: int = 0
    excluded: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.points)

    def take(self, mask) -> "TrackerData":
        """The points selected by a boolean mask or index array (names, times kept)."""
        idx = np.arange(len(self))[mask]
        p = self.points
        pts = TrackerPoints(q=p.q[idx], xyz=p.xyz[idx], rows=None if p.rows is None else p.rows[idx])
        return TrackerData(points=pts, names=[self.names[i] for i in idx], time=self.time[idx],
                           time_axis=self.time_axis, units=self.units, source=self.source,
                           joints_source=self.joints_source,
                           joint_rows=None if self.joint_rows is None else self.joint_rows[idx],
                           unmatched_joint_rows=self.unmatched_joint_rows,
                           excluded=list(self.excluded))


@dataclass
class _Header:
    """Where the columns a reader needs are, by their header text."""

    name: str | None = None
    xyz: list[str] | None = None
    joints: list[str] | None = None
    time: str | None = None
    length_unit: str | None = None        # from the header
    angle_unit: str | None = None


def _find(header: list[str], path: str, n_joints: int, joint_columns: list[str] | None,
          need_xyz: bool, need_joints: bool) -> _Header:
    parsed = [split_unit(h) for h in header]
    bases = [b for b, _ in parsed]
    seen: dict[str, int] = {}
    for i, b in enumerate(bases):
        if b and b in seen:
            raise InputError(f"columns {header[seen[b]]!r} and {header[i]!r} are the same column (headers are read "
                             "without regard to case and unit)", path=path, row=1)
        seen[b] = i
    out = _Header()
    for cand in NAME_COLUMNS:
        if cand in seen:
            out.name = header[seen[cand]]
            break
    if all(c in seen for c in "xyz"):
        out.xyz = [header[seen[c]] for c in "xyz"]
        units = {parsed[seen[c]][1] for c in "xyz"}
        if len(units) > 1:
            raise InputError(f"x, y and z carry different units in the header ({clip(', '.join(header[seen[c]] for c in 'xyz'))})",
                             path=path, row=1)
        unit = units.pop()
        if unit is not None and unit not in LENGTH_UNITS:
            raise InputError(f"unknown length unit {unit!r} in the header (use mm or m)", path=path, row=1,
                             column=header[seen["x"]])
        out.length_unit = unit
    elif need_xyz:
        missing = [c for c in "xyz" if c not in seen]
        raise InputError(f"missing column(s) {', '.join(missing)} (the measured position, any case, e.g. X,Y,Z or "
                         f"x_m,y_m,z_m); header is {clip(','.join(header))}", path=path, row=1)
    if joint_columns:
        wanted = [split_unit(c)[0] for c in joint_columns]
        missing = [c for c, w in zip(joint_columns, wanted) if w not in seen]
        if missing:
            raise InputError(f"--joint-columns: no column {', '.join(repr(m) for m in missing)} in the header "
                             f"({clip(','.join(header))})", path=path, row=1)
        if len(wanted) != n_joints:
            raise InputError(f"--joint-columns names {len(wanted)} columns; the robot has {n_joints} joints")
        idx = [seen[w] for w in wanted]
    else:
        idx = None
        for prefix in JOINT_PREFIXES:
            names = [f"{prefix}{j + 1}" for j in range(n_joints)]
            if all(n in seen for n in names):
                idx = [seen[n] for n in names]
                break
    if idx is not None:
        out.joints = [header[i] for i in idx]
        units = {parsed[i][1] for i in idx}
        if len(units) > 1:
            raise InputError("the joint columns carry different units in the header", path=path, row=1)
        unit = units.pop()
        if unit is not None and unit not in ANGLE_UNITS:
            raise InputError(f"unknown angle unit {unit!r} in the header (use deg or rad)", path=path, row=1,
                             column=header[idx[0]])
        out.angle_unit = unit
    elif need_joints:
        raise InputError(f"no joint columns: expected q1..q{n_joints} (or j1.., joint1.., axis1..; any case), or "
                         f"name them with --joint-columns; header is {clip(','.join(header))}", path=path, row=1)
    for cand in TIME_COLUMNS:
        if cand in seen:
            out.time = header[seen[cand]]
            break
    return out


def _unit(flag: str | None, header_unit: str | None, default: str, what: str, flag_name: str, path: str) -> tuple[str, str]:
    """(unit, where it came from)."""
    if flag is not None and header_unit is not None and flag != header_unit:
        raise InputError(f"{flag_name} {flag} contradicts the header, which gives the {what} in {header_unit}",
                         path=path, row=1)
    if flag is not None:
        return flag, flag_name
    if header_unit is not None:
        return header_unit, "the header"
    return default, "the default"


def _read(path: str, n_joints: int, joint_columns: list[str] | None, need_xyz: bool, need_joints: bool):
    with CsvInput(path) as src:
        h = _find(src.header, path, n_joints, joint_columns, need_xyz, need_joints)
        numeric = (h.xyz or []) + (h.joints or []) + ([h.time] if h.time else [])
        text = (h.name,) if h.name else ()
        got = src.read(numeric, text=text)
    names = [str(s) for s in got.text[h.name]] if h.name else None
    return h, got, names


def _check_names(names: list[str], rows: np.ndarray, path: str, column: str) -> list[str]:
    """Canonical point names (integers written as 13, 13.0 or 013 are one name); refuse blanks and
    duplicates."""
    canon = []
    first: dict[str, int] = {}
    for name, row in zip(names, rows):
        key = name.strip()
        if not key:
            raise InputError("empty point name", path=path, row=int(row), column=column)
        try:
            v = float(key)
            if math.isfinite(v) and v == int(v):
                key = str(int(v))
        except ValueError:
            pass
        if key in first:
            raise InputError(f"point {clip(key, 40)!r} again (first at row {first[key]})", path=path, row=int(row),
                             column=column)
        first[key] = int(row)
        canon.append(key)
    return canon


def _check_lengths(xyz_mm: np.ndarray, q_deg: np.ndarray, unit: str, source: str, path: str, column: str) -> None:
    if xyz_mm.shape[0] < 3:
        return
    span = float(np.ptp(xyz_mm, axis=0).max())
    moved = q_deg.size and float(np.ptp(q_deg[:, :min(3, q_deg.shape[1])], axis=0).max()) > 5.0
    if moved and span < METRES_LIKE_MM:
        hint = "give --length-unit m" if source != "--length-unit" else "check the file and --length-unit"
        raise InputError(f"the measured positions span only {span:.3g} mm (read in {unit}, from {source}) while the "
                         f"robot moved: these look like metres; {hint}", path=path, column=column)
    if unit == "m" and span > MM_LIKE_M * 1000.0:
        raise InputError(f"the measured positions span {span / 1000.0:.4g} m (read in metres, from {source}): these "
                         "look like millimetres; give --length-unit mm", path=path, column=column)


def _check_angles(q_deg: np.ndarray, unit: str, source: str, path: str, rows: np.ndarray, columns: list[str]) -> None:
    a = np.abs(q_deg)
    if not a.size:
        return
    i, j = (int(v) for v in np.unravel_index(np.argmax(a), a.shape))
    if unit == "deg" and a.max() <= 2 * math.pi + 1e-3 and a.max() > 0.05 and q_deg.shape[0] >= 3:
        hint = "give --angle-unit rad" if source != "--angle-unit" else "check the file and --angle-unit"
        raise InputError(f"joint angles look like radians: every joint value is within +-2 pi (read in degrees, from "
                         f"{source}), the largest being {q_deg[i, j]:.6g} here; {hint}", path=path, row=int(rows[i]),
                         column=columns[j])
    if unit == "rad" and a.max() > 360.0 + 1e-6:
        value = q_deg[i, j] / ANGLE_UNITS["rad"]
        raise InputError(f"joint value {value:.6g} rad (read in radians, from {source}) is more than a full turn: "
                         "these look like degrees; give --angle-unit deg", path=path, row=int(rows[i]),
                         column=columns[j])


def read_tracker_data(path: str | Path, n_joints: int = 6, *, joints: str | Path | None = None,
                      length_unit: str | None = None, angle_unit: str | None = None,
                      joint_columns: list[str] | str | None = None, exclude: list[str] | str | None = None,
                      min_points: int = MIN_TRACKER_POINTS) -> TrackerData:
    """Read tracker data in either layout (module docstring); returns `TrackerData` (rad, mm).

    ``joints``: the joint log to join by point name (then ``path`` needs only names and x, y, z);
    ``length_unit`` ("mm" or "m"), ``angle_unit`` ("deg" or "rad"): the units, where the header
    does not say them; ``joint_columns``: the joint columns' names, in joint order; ``exclude``:
    point names to leave out (e.g. an outlier the calibration flagged)."""
    path = str(path)
    if length_unit is not None and length_unit not in LENGTH_UNITS:
        raise InputError(f"--length-unit must be mm or m, got {length_unit!r}")
    if angle_unit is not None and angle_unit not in ANGLE_UNITS:
        raise InputError(f"--angle-unit must be deg or rad, got {angle_unit!r}")
    if isinstance(joint_columns, str):
        joint_columns = [c.strip() for c in joint_columns.split(",") if c.strip()]
    if isinstance(exclude, str):
        exclude = [c.strip() for c in exclude.split(",") if c.strip()]
    h, got, names = _read(path, n_joints, None if joints else joint_columns, need_xyz=True, need_joints=joints is None)
    rows = got.rows
    xyz_raw = np.column_stack([got.col(c) for c in h.xyz])
    l_unit, l_src = _unit(length_unit, h.length_unit, "mm", "positions", "--length-unit", path)
    joints_source = None
    unmatched = 0
    if joints is None:
        if h.joints is None:          # pragma: no cover - need_joints above
            raise InputError("no joint columns", path=path, row=1)
        q_raw = np.column_stack([got.col(c) for c in h.joints])
        a_unit, a_src = _unit(angle_unit, h.angle_unit, "deg", "joint angles", "--angle-unit", path)
        joint_path, joint_rows, joint_cols = path, rows, h.joints
        time = got.col(h.time) if h.time else None
        named = names is not None
        names = _check_names(names, rows, path, h.name) if named else [str(int(r)) for r in rows]
    else:
        if h.name is None:
            raise InputError(f"no point-name column to join with {joints} (one of {', '.join(NAME_COLUMNS)}, any case)",
                             path=path, row=1)
        names = _check_names(names, rows, path, h.name)
        joints_source = str(joints)
        jh, jgot, jnames = _read(joints_source, n_joints, joint_columns, need_xyz=False, need_joints=True)
        if jh.name is None:
            raise InputError(f"no point-name column (one of {', '.join(NAME_COLUMNS)}, any case) to join with {path}",
                             path=joints_source, row=1)
        named = True
        jnames = _check_names(jnames, jgot.rows, joints_source, jh.name)
        where = {n: i for i, n in enumerate(jnames)}
        missing = [(n, int(r)) for n, r in zip(names, rows) if n not in where]
        if missing:
            listed = ", ".join(repr(n) for n, _ in missing[:5]) + (", ..." if len(missing) > 5 else "")
            raise InputError(f"{len(missing)} measured point(s) have no joint angles in {joints_source}: {listed}",
                             path=path, row=missing[0][1], column=h.name)
        pick = np.array([where[n] for n in names], dtype=int)
        unmatched = len(jnames) - len(set(pick.tolist()))
        q_raw = np.column_stack([jgot.col(c) for c in jh.joints])[pick]
        a_unit, a_src = _unit(angle_unit, jh.angle_unit, "deg", "joint angles", "--angle-unit", joints_source)
        joint_path, joint_rows, joint_cols = joints_source, jgot.rows[pick], jh.joints
        time = got.col(h.time) if h.time else (jgot.col(jh.time)[pick] if jh.time else None)
    q_deg = q_raw * ANGLE_UNITS[a_unit]
    xyz = xyz_raw * LENGTH_UNITS[l_unit]
    _check_angles(q_deg, a_unit, a_src, joint_path, joint_rows, joint_cols)
    _check_lengths(xyz, q_deg, l_unit, l_src, path, h.xyz[0])
    if time is not None:
        axis = "s"
    elif named and all(re.fullmatch(r"-?\d+", n) for n in names):
        time, axis = np.array([float(n) for n in names]), "pose number"
    else:
        time, axis = np.arange(len(names), dtype=float), "row"
    excluded: list[str] = []
    if exclude:
        canon = set(_check_names(list(exclude), np.zeros(len(exclude), dtype=int), "--exclude", "point"))
        unknown = sorted(canon - set(names))
        if unknown:
            raise InputError(f"--exclude: no point named {', '.join(repr(u) for u in unknown[:5])} in {path}")
        keep = np.array([n not in canon for n in names])
        excluded = [n for n in names if n in canon]
        rows, q_deg, xyz, time = rows[keep], q_deg[keep], xyz[keep], time[keep]
        joint_rows = joint_rows[keep]
        names = [n for n in names if n not in canon]
    if len(names) < min_points:
        raise InputError(f"only {len(names)} tracker point(s); at least {min_points} are needed (a rigid registration "
                         "of the tracker frame is defined by 3 points)", path=path)
    _check_duplicates(np.hstack((q_deg, xyz)), path, rows)
    _check_spread(xyz, path, min_points)
    units = (f"positions in {l_unit} (from {l_src}), joint angles in {a_unit} (from {a_src}"
             + (f", columns {','.join(joint_cols)}" if joint_cols != [f"q{j + 1}" for j in range(n_joints)] else "")
             + ")")
    points = TrackerPoints(q=np.radians(q_deg), xyz=xyz, rows=rows)
    return TrackerData(points=points, names=names, time=np.asarray(time, dtype=float), time_axis=axis, units=units,
                       source=path, joints_source=joints_source,
                       joint_rows=joint_rows if joints_source else None, unmatched_joint_rows=unmatched,
                       excluded=excluded)


def load_tracker_session(path: str | Path, robot: str | None, options: dict | None = None):
    """A Session for ``perigon calibrate DATA.csv --method tracker --robot R``: the nominal robot and
    the tracker data (joint limits checked; the `TrackerData` in ``datasets["tracker_data"]``)."""
    from .model import builtin_names, load_robot
    from .session import Session

    options = options or {}
    path = Path(path)
    if robot is None:
        raise InputError("--method tracker on a CSV file needs --robot (the nominal robot)", path=str(path))
    if options.get("tracker"):
        raise InputError("--tracker: DATA is the tracker file already", path=str(path))
    nominal = load_robot(robot)
    joints = options.get("joints")
    data = read_tracker_data(path, nominal.n_joints, joints=joints, length_unit=options.get("length_unit"),
                             angle_unit=options.get("angle_unit"), joint_columns=options.get("joint_columns"),
                             exclude=options.get("exclude"))
    check_limits(data.points.q, nominal, data.joints_source or str(path),
                 data.joint_rows if data.joints_source else data.points.rows)
    inputs = [path] + ([Path(joints)] if joints else []) + ([] if str(robot) in builtin_names() else [Path(robot)])
    return Session(nominal=nominal, nominal_id=str(robot), tracker=data.points, source=str(path),
                   datasets={"tracker_data": [data]}, inputs=inputs)


def is_plain_tracker_csv(path: str | Path, n_joints: int = 6) -> bool:
    """Whether a file's header is perigon's own tracker.csv header (``q1..qn,x,y,z``, exact case,
    in any order), which `perigon.measurements.read_tracker` reads."""
    try:
        with CsvInput(path) as src:
            header = src.header
    except InputError:
        return True               # let the plain reader say what is wrong
    want = [f"q{j + 1}" for j in range(n_joints)] + ["x", "y", "z"]
    return all(c in header for c in want)
