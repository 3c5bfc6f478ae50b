"""Pose plans: what the robot is asked to do at each set and station (data, not code).

A plan is a list of sets; each set names a table placement and holds one target per station
(O, A, B, C, D, measured in that order). A target gives:

* ``roll_deg``: turn of the beam frame about the beam, from the placement's zero direction e1;
* ``tilt_deg``, ``tilt_azimuth_deg``: the beam's tilt away from vertical incidence (0 = the beam
  along -axis, perpendicular to the plate) and the direction of that tilt in the plate plane;
* ``standoff_mm``: [s1, s2], the distance along the beam from the laser exit to the PSD centre for
  pose 1 and pose 2 (pose 2 is reached by moving along the beam axis, paper section III);
* ``wrist``: ``"default"`` or ``"flipped"``: which of the two wrist configurations of a 6-axis arm
  with a spherical wrist reaches the pose (flipped: joint 4 turned by 180 deg, joint 5 mirrored,
  joint 6 turned by 180 deg). The same flange pose from the other wrist configuration is a different
  joint vector, so it tells the calibration something new;
* ``q_hint_deg`` (optional): joint angles near which to look for pose 1 (e.g. those `perigon plan`
  found), so that the robot takes the configuration the plan was judged with.

TOML: ``[[sets]]`` with set-level values that every ``[[sets.targets]]`` inherits unless it sets
its own; a set without ``targets`` measures all five stations with the set-level values.
A plan may carry its own ``[[placements]]`` (``center_mm``, ``axis``, ``zero_direction``, as in
rig.toml): where `perigon plan` asks the user to put the table. They then replace the rig's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .fileio import atomic_write_text, toml_dumps
from .model import _short_repr
from .rig import STATIONS

#: a stand-off below this is no real pose (the laser would touch the PSD): most likely metres
MIN_STANDOFF_MM = 5.0
TARGET_KEYS = ("roll_deg", "tilt_deg", "tilt_azimuth_deg", "standoff_mm", "wrist", "q_hint_deg")
WRISTS = ("default", "flipped")


@dataclass(frozen=True)
class Target:
    """One station's target within a set (angles in radians, stand-offs in mm)."""

    station: str
    roll: float = 0.0
    tilt: float = 0.0
    tilt_azimuth: float = 0.0
    standoffs: tuple[float, float] = (150.0, 200.0)
    wrist: str = "default"
    q_hint: tuple[float, ...] | None = None      # radians


@dataclass(frozen=True)
class PlanSet:
    placement: int                 # 0-based index into Rig.placements
    targets: tuple[Target, ...]    # in measuring order


@dataclass(frozen=True)
class Plan:
    name: str
    sets: tuple[PlanSet, ...]
    placements: tuple | None = None      # rig.Placement objects, replacing the rig's when given
    notes: str = ""

    @property
    def n_sets(self) -> int:
        return len(self.sets)

    def apply_to(self, rig):
        """The rig with this plan's table placements (unchanged if the plan has none)."""
        from dataclasses import replace

        return rig if not self.placements else replace(rig, placements=tuple(self.placements))

    def to_toml_dict(self) -> dict[str, Any]:
        sets = []
        for s in self.sets:
            sets.append({
                "placement": s.placement + 1,
                "targets": [{"station": t.station, "roll_deg": _r(math.degrees(t.roll)),
                             "tilt_deg": _r(math.degrees(t.tilt)),
                             "tilt_azimuth_deg": _r(math.degrees(t.tilt_azimuth)),
                             "standoff_mm": [_r(t.standoffs[0]), _r(t.standoffs[1])], "wrist": t.wrist,
                             **({"q_hint_deg": [_r(math.degrees(v)) for v in t.q_hint]} if t.q_hint else {})}
                            for t in s.targets],
            })
        doc: dict[str, Any] = {"name": self.name}
        if self.notes:
            doc["notes"] = self.notes
        if self.placements:
            doc["placements"] = [{"center_mm": [_r(v) for v in p.center], "axis": [_r(v) for v in p.axis],
                                  "zero_direction": [_r(v) for v in p.zero_direction]} for p in self.placements]
        doc["sets"] = sets
        return doc

    def save(self, path: str | Path, comment: str = "") -> None:
        head = "# perigon pose plan: angles in degrees, stand-offs in mm; placements count from 1.\n"
        if comment:
            head += "".join(f"# {line}\n" for line in comment.splitlines())
        atomic_write_text(path, head + toml_dumps(self.to_toml_dict()))


def _r(x: float) -> float:
    v = round(float(x), 9)
    return 0.0 if v == 0.0 else v


def _golden(i: int) -> float:
    """Low-discrepancy sequence in [0, 1) (golden-ratio additive recurrence)."""
    return (0.5 + i * 0.6180339887498949) % 1.0


def paper_plan(n_sets: int = 10, *, roll_range_deg=(-90.0, 90.0), standoff_range_mm=(100.0, 200.0),
               move_mm: float = 50.0, placement: int = 0, alternate_wrist: bool = True) -> Plan:
    """The paper's procedure: vertical incidence on one table placement; each set varies the roll
    about the beam (evenly over ``roll_range_deg``) and the first stand-off (spread over
    ``standoff_range_mm`` in a golden-ratio order, so roll and stand-off are not tied); pose 2 is
    ``move_mm`` further back along the beam. The paper does not say how its sets differ; with a
    vertical beam on a fixed table, the roll only turns joint 6 and the stand-off only moves the
    wrist up and down, so by default every other set uses the flipped wrist configuration."""
    if n_sets < 1:
        raise InputError("the number of sets must be at least 1")
    sets = []
    for s in range(n_sets):
        frac = 0.5 if n_sets == 1 else s / (n_sets - 1)
        roll = math.radians(roll_range_deg[0] + frac * (roll_range_deg[1] - roll_range_deg[0]))
        s1 = standoff_range_mm[0] + _golden(s) * (standoff_range_mm[1] - standoff_range_mm[0])
        wrist = "flipped" if alternate_wrist and s % 2 == 1 else "default"
        targets = tuple(Target(station=k, roll=roll, standoffs=(s1, s1 + move_mm), wrist=wrist) for k in STATIONS)
        sets.append(PlanSet(placement=placement, targets=targets))
    wrist_text = ", wrist configuration alternated" if alternate_wrist and n_sets > 1 else ""
    return Plan(name=f"paper: {n_sets} sets, vertical incidence, roll and stand-off varied per set{wrist_text}",
                sets=tuple(sets))


def _num(v: Any, where: str, source: str) -> float:
    from .model import _as_float, _short_repr

    f = _as_float(v)
    if f is None or not math.isfinite(f):
        raise InputError(f"{where} must be a finite number, got {_short_repr(v)}", path=source)
    return f


PLAN_KEYS = {"name", "sets", "description", "placements", "notes"}
SET_KEYS = {"placement", "targets", *TARGET_KEYS}


def _no_unknown_keys(table: dict, allowed: set[str], where: str, source: str) -> None:
    """A misspelt key would silently fall back to a default: refuse it."""
    unknown = sorted((k for k in table if k not in allowed), key=str)
    if unknown:
        raise InputError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; allowed: "
                         f"{', '.join(sorted(allowed))}", path=source)


def _target(raw: dict[str, Any], base: dict[str, Any], where: str, source: str) -> Target:
    _no_unknown_keys(raw, {"station", *TARGET_KEYS}, where, source)
    merged = {**base, **raw}
    station = merged.get("station")
    if station not in STATIONS:
        raise InputError(f"{where}: station must be one of O, A, B, C, D, got {_short_repr(station)}", path=source)
    so = merged.get("standoff_mm", [150.0, 200.0])
    if not isinstance(so, list) or len(so) != 2:
        raise InputError(f"{where}: standoff_mm must be [pose1, pose2] in mm", path=source)
    s1, s2 = (_num(v, f"{where}.standoff_mm", source) for v in so)
    if s1 <= 0 or s2 <= 0 or s1 == s2:
        raise InputError(f"{where}: standoff_mm must be two different positive distances, got {so}",
                         path=source)
    if min(s1, s2) < MIN_STANDOFF_MM:
        raise InputError(f"{where}: standoff_mm = {so} puts the laser within {MIN_STANDOFF_MM:g} mm of the PSD "
                         "(metres?); plan files hold mm", path=source)
    wrist = merged.get("wrist", "default")
    if wrist not in WRISTS:
        raise InputError(f"{where}: wrist must be \"default\" or \"flipped\", got {_short_repr(wrist)}", path=source)
    hint = merged.get("q_hint_deg")
    if hint is not None:
        if not isinstance(hint, list) or not hint:
            raise InputError(f"{where}: q_hint_deg must be a list of joint angles in degrees", path=source)
        hint = tuple(math.radians(_num(v, f"{where}.q_hint_deg", source)) for v in hint)
    tilt = _num(merged.get("tilt_deg", 0.0), f"{where}.tilt_deg", source)
    if not 0.0 <= tilt < 60.0:
        raise InputError(f"{where}: tilt_deg must be in [0, 60), got {tilt}", path=source)
    return Target(station=station, roll=math.radians(_num(merged.get("roll_deg", 0.0), f"{where}.roll_deg", source)),
                  tilt=math.radians(tilt),
                  tilt_azimuth=math.radians(_num(merged.get("tilt_azimuth_deg", 0.0),
                                                 f"{where}.tilt_azimuth_deg", source)),
                  standoffs=(s1, s2), wrist=wrist, q_hint=hint)


def plan_from_dict(doc: dict[str, Any], source: str = "<plan>", n_placements: int | None = None) -> Plan:
    """Parse a plan TOML document; errors name the file and the set/target."""
    if not isinstance(doc, dict) or "sets" not in doc:
        raise InputError("not a plan file: no [[sets]] array", path=source)
    _no_unknown_keys(doc, PLAN_KEYS, "plan file", source)
    raw_sets = doc["sets"]
    if not isinstance(raw_sets, list) or not raw_sets:
        raise InputError("'sets' must be a non-empty array of tables", path=source)
    sets = []
    for i, rs in enumerate(raw_sets):
        where = f"set {i + 1}"
        if not isinstance(rs, dict):
            raise InputError(f"{where}: must be a table", path=source)
        _no_unknown_keys(rs, SET_KEYS, where, source)
        placement = rs.get("placement", 1)
        if isinstance(placement, bool) or not isinstance(placement, int) or placement < 1:
            raise InputError(f"{where}: placement must be an integer from 1, got {_short_repr(placement)}", path=source)
        base = {k: rs[k] for k in TARGET_KEYS if k in rs}
        raw_targets = rs.get("targets")
        if raw_targets is None:
            raw_targets = [{"station": k} for k in STATIONS]
        if not isinstance(raw_targets, list) or not all(isinstance(t, dict) for t in raw_targets):
            raise InputError(f"{where}: targets must be an array of tables", path=source)
        targets = tuple(_target(t, base, f"{where}, target {j + 1}", source) for j, t in enumerate(raw_targets))
        stations = [t.station for t in targets]
        if sorted(stations) != sorted(STATIONS) or stations[0] != "O":
            raise InputError(f"{where}: targets must cover O, A, B, C, D once each, O first; got "
                             f"{', '.join(stations)}", path=source)
        sets.append(PlanSet(placement=placement - 1, targets=targets))
    placements = None
    if "placements" in doc:
        from .rig import rig_from_dict

        raw = doc["placements"]
        if not isinstance(raw, list) or not raw:
            raise InputError("'placements' must be a non-empty array of tables", path=source)
        placements = rig_from_dict({"table": {"placements": raw}}, source=source).placements
        n_placements = len(placements)
    if n_placements is not None:
        for i, s in enumerate(sets):
            if s.placement >= n_placements:
                owner = "plan" if placements is not None else "rig"
                raise InputError(f"set {i + 1}: placement {s.placement + 1} but the {owner} has {n_placements}",
                                 path=source)
    return Plan(name=str(doc.get("name", Path(source).stem)), sets=tuple(sets), placements=placements,
                notes=str(doc.get("notes", "")))


def load_plan(path: str | Path, n_placements: int | None = None) -> Plan:
    from .model import read_toml

    return plan_from_dict(read_toml(path), source=str(path), n_placements=n_placements)


def beam_directions(rig, placements: np.ndarray, tilts: np.ndarray, azimuths: np.ndarray) -> np.ndarray:
    """Nominal beam directions (T, 3) of T targets, given their table placements (T,) and beam tilts
    and tilt azimuths (T,) [rad]: -axis tilted by the tilt towards cos(azimuth) e1 + sin(azimuth) e2."""
    axis = np.array([p.axis for p in rig.placements]).reshape(-1, 3)[placements]
    e1 = np.array([p.e1 for p in rig.placements]).reshape(-1, 3)[placements]
    e2 = np.array([p.e2 for p in rig.placements]).reshape(-1, 3)[placements]
    lateral = np.cos(azimuths)[:, None] * e1 + np.sin(azimuths)[:, None] * e2
    return -(np.cos(tilts)[:, None] * axis) + np.sin(tilts)[:, None] * lateral
