"""Dataset formats: the PSD measurements and the laser-tracker points (read, check, write).

``measurements.csv`` (contract): one row per recorded pose, header starting exactly
``set,station,pose,q1,q2,q3,q4,q5,q6,u,v`` — set: integer from 1; station: O, A, B, C or D;
pose: 1 or 2; q in degrees; (u, v): the PSD reading in mm in the PSD's own frame. Optional
columns that may follow: ``placement`` (table placement, from 1; default 1), ``time_s``
(acquisition time in seconds since the start) and the raw outputs of a lateral-effect PSD,
``sum_v``, ``dx_v``, ``dy_v`` (volts: SUM, delta X, delta Y; all three or none). Where u and v
are both blank the reading is computed from the raw outputs, u = s dX / SUM, v = s dY / SUM with
s = the rig's ``[psd] raw_scale_mm`` (L/2 of the detector's formula, 5 mm for the PDP90A); where
u and v are given they are used and the raw columns are only kept for the record. Other columns
are ignored. docs/data-formats.md shows the files as a user fills them in.

``tracker.csv`` (contract): header ``q1,q2,q3,q4,q5,q6,x,y,z`` — degrees; the flange position
measured by the laser tracker, mm, in the tracker frame.

Row numbers in error messages count the header as row 1, as a spreadsheet shows them.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import InputError
from .csvread import Columns, CsvInput, clip
from .fileio import atomic_write_text
from .rig import STATIONS

MEAS_HEADER = ["set", "station", "pose", "q1", "q2", "q3", "q4", "q5", "q6", "u", "v"]
RAW_PSD_COLUMNS = ["sum_v", "dx_v", "dy_v"]
DEFAULT_RAW_SCALE_MM = 5.0
TRACKER_HEADER = ["q1", "q2", "q3", "q4", "q5", "q6", "x", "y", "z"]


@dataclass(frozen=True, eq=False)
class Measurements:
    """Recorded poses. Arrays of length M (rows); q in radians, uv in mm; placement 0-based."""

    set: np.ndarray        # (M,) int, from 1
    station: np.ndarray    # (M,) int index into STATIONS
    pose: np.ndarray       # (M,) int, 1 or 2
    q: np.ndarray          # (M, n) rad
    uv: np.ndarray         # (M, 2) mm
    placement: np.ndarray  # (M,) int, 0-based
    time_s: np.ndarray     # (M,) float, seconds (NaN where unknown)
    rows: np.ndarray | None = None  # (M,) row numbers in the source file (header = row 1), if read

    def __len__(self) -> int:
        return int(self.set.size)

    def set_ids(self) -> np.ndarray:
        return np.unique(self.set)

    def index(self) -> np.ndarray:
        """(S, 5, 2) row indices: [set, station (O..D), pose-1]; sets in increasing id order."""
        ids = self.set_ids()
        out = np.full((ids.size, 5, 2), -1, dtype=int)
        pos = np.searchsorted(ids, self.set)
        out[pos, self.station, self.pose - 1] = np.arange(len(self))
        return out

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        qcols = [f"q{j + 1}" for j in range(self.q.shape[1])]
        w.writerow(MEAS_HEADER[:3] + qcols + MEAS_HEADER[-2:] + ["placement", "time_s"])
        qd = np.degrees(self.q)
        for i in range(len(self)):
            w.writerow([int(self.set[i]), STATIONS[self.station[i]], int(self.pose[i]),
                        *(f"{v:.9f}" for v in qd[i]), f"{self.uv[i, 0]:.7f}", f"{self.uv[i, 1]:.7f}",
                        int(self.placement[i]) + 1,
                        "" if math.isnan(self.time_s[i]) else f"{self.time_s[i]:.3f}"])
        return buf.getvalue()

    def save(self, path: str | Path) -> None:
        atomic_write_text(path, self.to_csv())


@dataclass(frozen=True, eq=False)
class TrackerPoints:
    """Joint vectors q (M, n) [rad] and measured flange positions xyz (M, 3) [mm, tracker frame]."""

    q: np.ndarray
    xyz: np.ndarray
    rows: np.ndarray | None = None  # (M,) row numbers in the source file (header = row 1), if read

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow([f"q{j + 1}" for j in range(self.q.shape[1])] + TRACKER_HEADER[-3:])
        for qi, pi in zip(np.degrees(self.q), self.xyz):
            w.writerow([*(f"{v:.9f}" for v in qi), *(f"{v:.6f}" for v in pi)])
        return buf.getvalue()

    def save(self, path: str | Path) -> None:
        atomic_write_text(path, self.to_csv())


@dataclass(frozen=True, eq=False)
class DistanceSamples:
    """Joint vectors q (M, n) [rad] and measured lengths L (M,) [mm] to a fixed anchor.

    ``rows``: row numbers in the source file (header = row 1), if read from one.
    ``joint_resolution_deg``: the step to which the file's joint angles are rounded, as read from
    the most decimals any joint cell has (``33.9`` -> 0.1 deg); None if unknown (e.g. exponents)."""

    q: np.ndarray
    length: np.ndarray
    rows: np.ndarray | None = None
    joint_resolution_deg: float | None = None
    source: str = ""

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def take(self, index) -> "DistanceSamples":
        """The samples at ``index`` (a slice, an index array or a boolean mask), rows kept."""
        rows = None if self.rows is None else self.rows[index]
        return DistanceSamples(q=self.q[index], length=self.length[index], rows=rows,
                               joint_resolution_deg=self.joint_resolution_deg, source=self.source)

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow([f"q{j + 1}" for j in range(self.q.shape[1])] + ["L"])
        for qi, li in zip(np.degrees(self.q), self.length):
            w.writerow([*(f"{v:.9f}" for v in qi), f"{li:.6f}"])
        return buf.getvalue()

    def save(self, path: str | Path) -> None:
        atomic_write_text(path, self.to_csv())


# ---------------------------------------------------------------------- reading


def _first_bad(checks: list[tuple[np.ndarray, Callable[[int], InputError]]]) -> None:
    """Raise the error of the earliest row (file order) failing any check; within a row, the
    first check in list order. ``checks``: (bad mask over rows, index -> InputError)."""
    best, make = None, None
    for mask, err in checks:
        hits = np.flatnonzero(mask)
        if hits.size and (best is None or hits[0] < best):
            best, make = int(hits[0]), err
    if make is not None:
        raise make(best)


def check_degrees(q_deg: np.ndarray, path: str, lines: np.ndarray, n_joints: int = 6) -> None:
    """Refuse joint columns that look like radians: every |q| within one turn in radians (2 pi, i.e.
    6.3 "degrees") while the robot clearly moved. Real calibration data in degrees spans tens of
    degrees. The error points at the largest joint value of the file (row and column)."""
    a = np.abs(q_deg)
    if a.size and a.max() <= 2 * math.pi + 1e-3 and a.max() > 0.05 and q_deg.shape[0] >= 3:
        i, j = (int(v) for v in np.unravel_index(np.argmax(a), a.shape))
        raise InputError(f"joint angles look like radians: every joint value in the file is within +-2 pi, the "
                         f"largest being q{j + 1} = {q_deg[i, j]:.6g} here; perigon files hold degrees "
                         "(multiply radians by 180/pi)", path=path, row=int(lines[i]), column=f"q{j + 1}")


def read_measurements(path: str | Path, n_joints: int = 6, *, raw_scale_mm: float = DEFAULT_RAW_SCALE_MM,
                      partial: bool = False, upto: int | None = None) -> Measurements:
    """Read and check a measurements CSV (see module docstring); ``raw_scale_mm`` converts raw PSD
    outputs (rows with u, v blank) to a reading in mm. ``partial=True`` accepts sets that are not
    complete yet (a session being acquired or resumed); every other check still applies.
    ``upto``: read only the first ``upto`` bytes (a file whose torn last line is left out). With
    ``partial`` a file of its header only gives no rows instead of an error.

    The header is checked first; the rows are read in chunks (`perigon.csvread`), so a wrong file
    is refused at once and a large one is read in memory proportional to its numbers."""
    path = str(path)
    qcols = [f"q{j + 1}" for j in range(n_joints)]
    with CsvInput(path, upto=upto) as src:
        src.require(MEAS_HEADER[:3] + qcols + ["u", "v"], exact_prefix=True)
        header = src.header
        raw_present = [c for c in RAW_PSD_COLUMNS if c in header]
        if raw_present and len(raw_present) != len(RAW_PSD_COLUMNS):
            missing = [c for c in RAW_PSD_COLUMNS if c not in header]
            raise InputError(f"raw PSD columns come as a set: {', '.join(RAW_PSD_COLUMNS)}; missing "
                             f"{', '.join(missing)}", path=path, row=1)
        optional = [c for c in ("placement", "time_s") if c in header]
        numeric = ["set", "pose", *qcols, "u", "v", *optional, *raw_present]
        blank_ok = tuple(optional) + ("u", "v") + (tuple(RAW_PSD_COLUMNS) if raw_present else ())
        cols = src.read(numeric, blank_ok=blank_ok, text=("station",), convert={"station": _station_codes},
                        allow_empty=partial)
        lines = cols.rows
        uv = _readings(src, cols, bool(raw_present), raw_scale_mm)
        set_v, pose_v, station = cols.col("set"), cols.col("pose"), cols.text["station"].astype(np.int64)
        place_v = cols.col("placement") if "placement" in optional else np.full(lines.size, np.nan)
        time_v = cols.col("time_s") if "time_s" in optional else np.full(lines.size, np.nan)

        def bad_cell(column: str, message: Callable[[str], str]) -> Callable[[int], InputError]:
            def make(i: int) -> InputError:
                cell = src.cell(int(lines[i]), column)
                return InputError(message(cell), path=path, row=int(lines[i]), column=column)
            return make

        with np.errstate(invalid="ignore"):
            whole_set = set_v == np.floor(set_v)
            whole_pose = pose_v == np.floor(pose_v)
            has_pl = ~np.isnan(place_v)
            whole_pl = ~has_pl | (place_v == np.floor(place_v))
        _first_bad([
            (~whole_set, bad_cell("set", lambda c: f"must be a whole number, got {clip(repr(c), 40)}")),
            (whole_set & ((set_v < 1) | (set_v > MAX_ID)),
             bad_cell("set", lambda c: f"set must be an integer from 1, got {clip(repr(c), 40)}")),
            (station < 0, bad_cell("station", lambda c: f"station must be O, A, B, C or D, got {clip(repr(c), 40)}")),
            (~whole_pose, bad_cell("pose", lambda c: f"must be a whole number, got {clip(repr(c), 40)}")),
            (whole_pose & (pose_v != 1) & (pose_v != 2),
             bad_cell("pose", lambda c: f"pose must be 1 or 2, got {clip(repr(c), 40)}")),
            (~whole_pl, bad_cell("placement", lambda c: f"must be a whole number, got {clip(repr(c), 40)}")),
            (has_pl & whole_pl & (place_v < 1), bad_cell("placement", lambda c: "placement counts from 1")),
            (has_pl & whole_pl & (place_v > MAX_ID), bad_cell("placement", lambda c: f"placement {c} is no table "
                                                                                        "placement")),
        ])
        q_deg = cols.num[:, 2:2 + n_joints]
        check_degrees(q_deg, path, lines, n_joints)
        placement = np.where(has_pl, place_v, 1.0).astype(np.int64) - 1
        m = Measurements(set=set_v.astype(np.int64), station=station, pose=pose_v.astype(np.int64),
                         q=np.radians(q_deg), uv=uv, placement=placement, time_s=time_v, rows=lines)
        del cols
        _check_structure(m, path, lines, complete=not partial)
    return m


def _station_codes(cells: np.ndarray) -> np.ndarray:
    """Station index 0..4 (O, A, B, C, D; any case) of stripped cells; -1 for anything else."""
    upper = np.char.upper(cells)
    codes = np.full(cells.shape, -1, dtype=np.int8)
    for k, name in enumerate(STATIONS):
        codes[upper == name] = k
    return codes


def _readings(src: CsvInput, cols: Columns, raw: bool, scale: float) -> np.ndarray:
    """(M, 2) PSD readings [mm]: the u, v cells, or where both are blank the raw PSD outputs
    u = s dX / SUM, v = s dY / SUM."""
    u, v = cols.col("u"), cols.col("v")
    lines, path = cols.rows, src.path
    nu, nv = np.isnan(u), np.isnan(v)

    def one_blank(i: int) -> InputError:
        return InputError("give both u and v (mm), or leave both blank and give sum_v, dx_v, dy_v", path=path,
                          row=int(lines[i]), column="v" if not nu[i] else "u")

    if not raw:
        def no_reading(i: int) -> InputError:
            return InputError("no PSD reading: u is blank (give u and v in mm, or the raw columns sum_v, dx_v, "
                              "dy_v)", path=path, row=int(lines[i]), column="u")

        _first_bad([(nu ^ nv, one_blank), (nu & nv, no_reading)])
        return np.column_stack((u, v))
    total, dx, dy = cols.col("sum_v"), cols.col("dx_v"), cols.col("dy_v")
    need = nu & nv

    def raw_blank(name: str, values: np.ndarray) -> tuple[np.ndarray, Callable[[int], InputError]]:
        return need & np.isnan(values), lambda i: InputError("not a number: ''", path=path, row=int(lines[i]),
                                                              column=name)

    def no_light(i: int) -> InputError:
        return InputError(f"SUM = {total[i]:g} V: no light on the detector, so no position can be computed",
                          path=path, row=int(lines[i]), column="sum_v")

    with np.errstate(invalid="ignore"):
        dark = need & ~np.isnan(total) & ~(total > 0.0)
    _first_bad([(nu ^ nv, one_blank), raw_blank("sum_v", total), raw_blank("dx_v", dx), raw_blank("dy_v", dy),
                (dark, no_light)])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.column_stack((np.where(need, scale * dx / total, u), np.where(need, scale * dy / total, v)))


#: the largest set or placement number a file may hold (an int32; no session has more)
MAX_ID = 2 ** 31 - 1


def _check_structure(m: Measurements, path: str, lines: np.ndarray, complete: bool = True) -> None:
    """Every set has stations O, A, B, C, D with poses 1 and 2, once each, on one placement
    (vectorised: a session of a million rows is checked in a fraction of a second)."""
    n = len(m)
    if n == 0:
        return
    sub = m.station * 2 + (m.pose - 1)                       # 0..9: (station, pose)
    order = np.lexsort((sub, m.set))                         # stable: file order within a key
    s_sorted, k_sorted = m.set[order], sub[order]
    same = np.zeros(n, dtype=bool)
    same[1:] = (s_sorted[1:] == s_sorted[:-1]) & (k_sorted[1:] == k_sorted[:-1])
    if same.any():
        start = np.maximum.accumulate(np.where(~same, np.arange(n), 0))
        dups = np.flatnonzero(same)
        later = order[dups]
        j = int(np.argmin(later))
        i, first = int(later[j]), int(order[start[dups[j]]])
        key = (int(m.set[i]), STATIONS[int(m.station[i])], int(m.pose[i]))
        raise InputError(f"duplicate of row {int(lines[first])} (set {key[0]}, station {key[1]}, "
                         f"pose {key[2]})", path=path, row=int(lines[i]))
    ids, first_row, pos = np.unique(m.set, return_index=True, return_inverse=True)
    have = np.zeros((ids.size, 10), dtype=bool)
    have[pos, sub] = True
    lo = np.full(ids.size, np.iinfo(np.int64).max)
    hi = np.full(ids.size, np.iinfo(np.int64).min)
    np.minimum.at(lo, pos, m.placement)
    np.maximum.at(hi, pos, m.placement)
    incomplete = ~have.all(axis=1) if complete else np.zeros(ids.size, dtype=bool)
    bad = incomplete | (lo != hi)
    if not bad.any():
        return
    k = int(np.flatnonzero(bad)[0])
    s, row = int(ids[k]), int(lines[first_row[k]])
    if incomplete[k]:
        hv = have[k].reshape(5, 2)
        missing = [f"{STATIONS[st]}{p + 1}" for st in range(5) for p in (0, 1) if not hv[st, p]]
        only_one = bool(hv.any(axis=1).all())
        what = ("has only one pose at some stations (each station needs poses 1 and 2)" if only_one
                else "is missing stations")
        raise InputError(f"set {s} {what}: missing {', '.join(missing)} (station+pose); every set needs "
                         "O, A, B, C and D, each at poses 1 and 2", path=path, row=row,
                         column="pose" if only_one else "station")
    raise InputError(f"set {s} mixes table placements", path=path, row=row, column="placement")


def check_limits(q: np.ndarray, model, path: str, lines: np.ndarray | None) -> None:
    """Refuse joint vectors q (M, n) [rad] beyond the robot's joint limits: no real robot recorded them."""
    lines = np.arange(2, q.shape[0] + 2) if lines is None else lines
    outside = ~model.within_limits(q, margin=-1e-9)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        j = int(np.flatnonzero((q[i] < model.limits[:, 0] - 1e-9) | (q[i] > model.limits[:, 1] + 1e-9))[0])
        lo, hi = np.degrees(model.limits[j])
        raise InputError(f"joint {j + 1} = {math.degrees(q[i, j]):.3f} deg is beyond the limits "
                         f"[{lo:g}, {hi:g}] of {model.name}", path=path, row=int(lines[i]), column=f"q{j + 1}")


def check_tracker_against(points: TrackerPoints, model, path: str) -> None:
    """Checks of tracker points that need the robot: joint limits."""
    check_limits(points.q, model, path, points.rows)


def check_against(m: Measurements, model, rig, path: str) -> None:
    """Checks that need the robot and the rig: joint limits, aperture, placements."""
    lines = _lines_of(m)
    check_limits(m.q, model, path, lines)
    half = 0.5 * rig.psd_aperture_mm
    bad = np.abs(m.uv) > half
    if bad.any():
        i, c = (int(v) for v in np.argwhere(bad)[0])
        raise InputError(f"PSD reading {m.uv[i, c]:.4f} mm is outside the {rig.psd_aperture_mm:g} mm aperture",
                         path=path, row=int(lines[i]), column="uv"[c])
    if m.placement.max() >= len(rig.placements):
        i = int(np.argmax(m.placement))
        raise InputError(f"placement {m.placement[i] + 1} but the rig has {len(rig.placements)}",
                         path=path, row=int(lines[i]), column="placement")


def _lines_of(m: Measurements) -> np.ndarray:
    return m.rows if m.rows is not None else np.arange(2, len(m) + 2)


#: fewest tracker points a file may hold: a rigid registration (validation) or the tracker frame
#: (calibration) is defined by three non-collinear points; with fewer every error is zero or arbitrary
MIN_TRACKER_POINTS = 3


def read_tracker(path: str | Path, n_joints: int = 6, min_points: int = MIN_TRACKER_POINTS) -> TrackerPoints:
    """Read a tracker CSV (header q1..q6,x,y,z; degrees and mm) of at least ``min_points`` rows; the
    header is checked first and the rows are read in chunks (`perigon.csvread`)."""
    path = str(path)
    cols = [f"q{j + 1}" for j in range(n_joints)] + ["x", "y", "z"]
    with CsvInput(path) as src:
        src.require(cols, exact_prefix=False)
        got = src.read(cols)
    lines, num = got.rows, got.num
    if len(lines) < min_points:
        raise InputError(f"only {len(lines)} tracker point(s); at least {min_points} are needed (a rigid "
                         "registration of the tracker frame is defined by 3 points)", path=path)
    check_degrees(num[:, :n_joints], path, lines, n_joints)
    _check_metres(num[:, n_joints:], num[:, :n_joints], path, "x")
    _check_duplicates(num, path, lines)
    _check_spread(num[:, n_joints:], path, min_points)
    return TrackerPoints(q=np.radians(num[:, :n_joints]), xyz=num[:, n_joints:], rows=lines)


#: tracker points whose positions stay within this distance (mm) of one line (or one point) do not
#: determine a rigid registration: it can turn freely about that line
COLLINEAR_MM = 1.0


def _check_spread(xyz: np.ndarray, path: str, min_points: int) -> None:
    """Refuse tracker positions that are (nearly) collinear: a registration of the tracker frame
    needs points spanning a plane; along a line it is undetermined (turns freely about it)."""
    if min_points < 3 or xyz.shape[0] < 3:
        return
    centred = xyz - xyz.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    spread = float(sv[1] / math.sqrt(xyz.shape[0]))            # RMS distance from the best-fit line
    if spread < COLLINEAR_MM:
        what = "one point" if sv[0] / math.sqrt(xyz.shape[0]) < COLLINEAR_MM else "one line"
        raise InputError(f"the tracker positions lie on {what} (RMS {spread:.3g} mm off it): a registration of the "
                         "tracker frame needs points that span a plane; measure poses spread over the workspace",
                         path=path, column="x,y,z")


def read_distance(path: str | Path, n_joints: int = 6) -> DistanceSamples:
    """Read a distance CSV (columns q1..q6 in degrees and L in mm, in any order; other columns,
    e.g. the controller's x, y, z, are ignored). Errors name the file, row and column."""
    path = str(path)
    cols = [f"q{j + 1}" for j in range(n_joints)] + ["L"]
    with CsvInput(path) as src:
        src.require(cols, exact_prefix=False)
        got = src.read(cols, text=tuple(cols[:n_joints]))
    lines, num = got.rows, got.num
    check_degrees(num[:, :n_joints], path, lines, n_joints)
    _check_metres(num[:, -1:], num[:, :n_joints], path, "L")
    if np.any(num[:, -1] <= 0):
        i = int(np.flatnonzero(num[:, -1] <= 0)[0])
        raise InputError(f"length must be positive (mm), got {num[i, -1]:g}", path=path, row=int(lines[i]),
                         column="L")
    resolution = _resolution([c for name in cols[:n_joints] for c in got.text[name]])
    return DistanceSamples(q=np.radians(num[:, :n_joints]), length=num[:, -1], rows=lines,
                           joint_resolution_deg=resolution, source=path)


def _resolution(cells: list[str]) -> float | None:
    """The rounding step of decimal numbers written as text: 10^-(most digits after the point)."""
    most = 0
    for c in cells:
        c = c.strip()
        if "e" in c.lower():
            return None
        if "." in c:
            most = max(most, len(c.split(".", 1)[1]))
    return 10.0 ** -most


#: positions (or lengths) that all lie within this many "mm" while the arm moved are metres
METRES_LIKE_MM = 5.0


def _check_metres(values: np.ndarray, q_deg: np.ndarray, path: str, column: str) -> None:
    """Refuse positions or lengths that look like metres: every value (or the spread of positions)
    within 5 mm although the first joints moved by more than 5 degrees between rows."""
    if values.shape[0] < 3:
        return
    moved = float(np.ptp(q_deg[:, :3], axis=0).max()) > 5.0
    size = float(np.ptp(values, axis=0).max()) if values.shape[1] > 1 else float(np.abs(values).max())
    if moved and size < METRES_LIKE_MM:
        what = "the measured positions span" if values.shape[1] > 1 else "every length is"
        raise InputError(f"{what} under {METRES_LIKE_MM:g} mm while the robot moved: these look like metres; "
                         "perigon files hold mm", path=path, column=column)


def _check_duplicates(num: np.ndarray, path: str, lines: np.ndarray) -> None:
    """Refuse a row equal to an earlier one (the first such row in file order); by a hash of each
    row, then an exact comparison, so that a large file needs no sort of its rows."""
    n = num.shape[0]
    if n < 2:
        return
    rows = np.ascontiguousarray(num + 0.0)                          # -0.0 == 0.0
    words = rows.view(np.uint64)
    mult = np.random.default_rng(0x5EED).integers(1, 2 ** 63, size=words.shape[1], dtype=np.uint64) | np.uint64(1)
    h = (words * mult).sum(axis=1, dtype=np.uint64)
    order = np.argsort(h, kind="stable")
    hs = h[order]
    cand = np.flatnonzero(hs[1:] == hs[:-1])
    if cand.size == 0:
        return
    group = np.maximum.accumulate(np.where(np.r_[True, hs[1:] != hs[:-1]], np.arange(n), 0))
    for c in cand[np.argsort(order[cand + 1], kind="stable")]:      # the earliest later row first
        later = int(order[c + 1])
        for g in range(int(group[c]), int(c) + 1):                  # the earlier rows of equal hash
            earlier = int(order[g])
            if np.array_equal(rows[earlier], rows[later]):
                raise InputError(f"duplicate of row {int(lines[earlier])}", path=path, row=int(lines[later]))
