"""The calibration rig as the user knows it: rotary table, two PSDs, laser (paper section II).

Geometry, all in the robot base frame, mm and degrees in the file (mm and radians here):

* the rotary table turns about ``axis`` (unit vector pointing from the plate towards the robot, i.e.
  against the incoming beam) through ``center`` (the centre O of the PSD surface on the plate);
  one or more table *placements* (the same table put at several places in the workspace);
* PSD1 sits at O; PSD2 sits on the circle of radius R about O. At table angle phi the PSD2 centre is
  O + R (cos(phi) e1 + sin(phi) e2) with e1 = ``zero_direction`` and e2 = axis x e1, so the four
  nominal stations A, B, C, D are phi = 0, 90, 180, 270 deg. The paper does not give R: perigon's
  default is 100 mm (an invar plate of ~250 mm diameter), stated wherever it is used;
* each PSD reads (u, v) in mm in its own frame: u along the plate's radial direction e1 turned by
  the table angle, v = axis x u. Model: Thorlabs PDP90A, 9 mm x 9 mm aperture, accuracy 0.75 um;
* the laser beam leaves the flange at flange + R_flange (ox, oy, 0) along R_flange Ry(ty) Rx(tx) z
  (``offset_mm`` = (ox, oy), ``tilt_deg`` = (tx, ty)); nominally on the flange z axis.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .fileio import atomic_write_text, toml_dumps

STATIONS = ("O", "A", "B", "C", "D")
DEFAULT_RADIUS_MM = 100.0
#: defaults of the rig file's [noise] table: the robot's repeatability as a joint-angle noise (1.35e-5
#: rad: about 0.02 mm at the flange of the ER3B-C30 over its working poses, its specified
#: repeatability), the PSD's reading noise (the PDP90A's 0.75 um accuracy read as 2 sigma) and a laser
#: tracker's per-axis noise (the AT960's 15 um + 6 um/m at about 1.5 m, read as 2 sigma)
DEFAULT_JOINT_SIGMA_RAD = 1.35e-5
DEFAULT_PSD_SIGMA_MM = 0.375e-3
DEFAULT_TRACKER_SIGMA_MM = 0.012


def per_station(placements: np.ndarray, stations: np.ndarray, fn) -> np.ndarray:
    """``fn(placement, station name)`` of every target (placement and station indices (T,) each),
    stacked (T, ...), computed once per distinct (placement, station): the rig's nominal geometry
    of a station is the same for every set that visits it."""
    keys, where = np.unique(placements * len(STATIONS) + stations, return_inverse=True)
    values = np.array([fn(k // len(STATIONS), STATIONS[k % len(STATIONS)]) for k in keys.tolist()])
    return values[where.reshape(-1)]


@dataclass(frozen=True)
class RigNoise:
    """The noise the estimator assumes (rig file [noise]; mm and radians here, deg and um in the file).

    joint_sigma_rad: the robot's repeatability as an independent noise on each joint per approach to
    a pose (propagated to every measured point through the joint Jacobian); psd_sigma_mm: PSD reading
    noise per axis; tracker_sigma_mm: laser-tracker noise per axis."""

    joint_sigma_rad: float = DEFAULT_JOINT_SIGMA_RAD
    psd_sigma_mm: float = DEFAULT_PSD_SIGMA_MM
    tracker_sigma_mm: float = DEFAULT_TRACKER_SIGMA_MM

    def to_toml_dict(self) -> dict[str, float]:
        return {"joint_sigma_deg": float(math.degrees(self.joint_sigma_rad)),
                "psd_sigma_um": round(self.psd_sigma_mm * 1e3, 12),
                "tracker_sigma_mm": float(self.tracker_sigma_mm)}


@dataclass(frozen=True, eq=False)
class Placement:
    """One placement of the rotary table: centre O [mm], axis (unit), zero direction e1 (unit)."""

    center: np.ndarray
    axis: np.ndarray
    zero_direction: np.ndarray

    @property
    def e1(self) -> np.ndarray:
        return self.zero_direction

    @cached_property
    def e2(self) -> np.ndarray:
        return np.cross(self.axis, self.zero_direction)


@dataclass(frozen=True, eq=False)
class Rig:
    """The PEC rig: table placements, plate radius, indexing angles, PSD and laser models."""

    placements: tuple[Placement, ...]
    radius_mm: float = DEFAULT_RADIUS_MM
    #: how well R is known (standard deviation [mm]; file: table.radius_sd_um): the estimators hold R
    #: (it fixes the scale, no angle measurement finds it), and carry this into their covariance
    radius_sd_mm: float = 0.0
    angles: np.ndarray = field(default_factory=lambda: np.radians([0.0, 90.0, 180.0, 270.0]))
    psd_aperture_mm: float = 9.0
    psd_accuracy_um: float = 0.75
    #: L/2 of the lateral-effect PSD's position formula u = (L/2) * dX / SUM [mm]; used only for
    #: measurement rows that give the raw outputs instead of u, v (PDP90A: L = 10 mm)
    psd_raw_scale_mm: float = 5.0
    spot_mm: float = 0.5
    laser_offset_mm: np.ndarray = field(default_factory=lambda: np.zeros(2))
    laser_tilt: np.ndarray = field(default_factory=lambda: np.zeros(2))
    robot: str = "er3b-c30"
    name: str = "PEC rig"
    noise: RigNoise = RigNoise()

    # ------------------------------------------------------------------ geometry
    def station_point(self, placement: int, station: str, table_angle_offset: float = 0.0) -> np.ndarray:
        """Nominal PSD centre [mm] of ``station`` (O, A..D) for a placement."""
        p = self.placements[placement]
        if station == "O":
            return p.center.copy()
        phi = self.angles[STATIONS.index(station) - 1] + table_angle_offset
        return p.center + self.radius_mm * (math.cos(phi) * p.e1 + math.sin(phi) * p.e2)

    def psd_axes(self, placement: int, station: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nominal (u, v, normal) unit vectors of the PSD at ``station``; O is read at table angle 0."""
        p = self.placements[placement]
        phi = 0.0 if station == "O" else self.angles[STATIONS.index(station) - 1]
        c, s = math.cos(phi), math.sin(phi)
        return c * p.e1 + s * p.e2, c * p.e2 - s * p.e1, p.axis.copy()

    def psd_uv_axes(self, placements: np.ndarray, stations: np.ndarray) -> np.ndarray:
        """Nominal (u, v) axes (T, 2, 3) of the PSDs of T targets (placement and station indices
        (T,) each), computed once per distinct PSD (`psd_axes`, `per_station`)."""
        return per_station(placements, stations, lambda pl, st: self.psd_axes(pl, st)[:2]).reshape(-1, 2, 3)

    def half_aperture_mm(self) -> float:
        """Largest |u| or |v| [mm] at which the whole spot is still on the detector."""
        return 0.5 * self.psd_aperture_mm - 0.5 * self.spot_mm

    # ------------------------------------------------------------------ files
    def to_toml_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "robot": self.robot,
            "table": {
                "radius_mm": float(self.radius_mm),
                **({"radius_sd_um": round(self.radius_sd_mm * 1e3, 12)} if self.radius_sd_mm > 0 else {}),
                "angles_deg": [round(math.degrees(a), 12) for a in self.angles],
                "placements": [
                    {"center_mm": [float(v) for v in p.center], "axis": [float(v) for v in p.axis],
                     "zero_direction": [float(v) for v in p.zero_direction]}
                    for p in self.placements
                ],
            },
            "psd": {"model": "Thorlabs PDP90A", "aperture_mm": float(self.psd_aperture_mm),
                    "accuracy_um": float(self.psd_accuracy_um)},
            "laser": {"model": "X650N5", "spot_mm": float(self.spot_mm),
                      "offset_mm": [float(v) for v in self.laser_offset_mm],
                      "tilt_deg": [round(math.degrees(v), 12) for v in self.laser_tilt]},
            "noise": self.noise.to_toml_dict(),
        }

    def save(self, path: str | Path) -> None:
        header = ("# perigon rig: the calibration rig as the user knows it (nominal values).\n"
                  "# Lengths in mm, angles in degrees, positions in the robot base frame.\n"
                  "# radius_mm: the paper does not give R; 100 mm is perigon's default. radius_sd_um (optional):\n"
                  "# how well R is known (one standard deviation); the calibration's uncertainty includes it.\n"
                  "# [noise]: what the estimator assumes: joint_sigma_deg = the robot's repeatability as joint\n"
                  "# noise per approach, psd_sigma_um = PSD reading noise, tracker_sigma_mm = tracker noise per axis.\n")
        atomic_write_text(path, header + toml_dumps(self.to_toml_dict()))


def default_rig(robot: str = "er3b-c30") -> Rig:
    """The default rig for the ER3B-C30: table centre 330 mm in front of the base at floor height,
    axis vertical, R = 100 mm (the paper does not give R)."""
    place = Placement(center=np.array([330.0, 0.0, 0.0]), axis=np.array([0.0, 0.0, 1.0]),
                      zero_direction=np.array([1.0, 0.0, 0.0]))
    return Rig(placements=(place,), robot=robot, name="PEC rig (perigon default)")


def _vec(value: Any, n: int, where: str, source: str) -> np.ndarray:
    from .model import _as_float, _short_repr

    floats = [_as_float(v) for v in value] if isinstance(value, list) else []
    if len(floats) != n or None in floats:
        raise InputError(f"{where} must be a list of {n} numbers, got {_short_repr(value)}", path=source)
    arr = np.array(floats, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where} must be finite, got {_short_repr(value)}", path=source)
    return arr


def _unit(v: np.ndarray, where: str, source: str) -> np.ndarray:
    """v / |v| for a finite v; scaled first so that |v|^2 cannot overflow (a direction has no size)."""
    big = float(np.abs(v).max())
    if big < 1e-9:
        raise InputError(f"{where} must not be the zero vector", path=source)
    v = v / big
    return v / float(np.linalg.norm(v))


def _number(table: dict, key: str, default: float, where: str, source: str, positive=True) -> float:
    if key not in table:
        return default
    from .model import _as_float, _short_repr

    v = _as_float(table[key])
    if v is None or not math.isfinite(v) or (positive and v <= 0):
        raise InputError(f"{where}.{key} must be a {'positive ' if positive else ''}number, "
                         f"got {_short_repr(table[key])}", path=source)
    return v


#: the keys a rig file may hold, per table (a misspelt key would silently fall back to a default)
RIG_KEYS = {"": {"name", "robot", "table", "psd", "laser", "description", "noise"},
            "noise": {"joint_sigma_deg", "psd_sigma_um", "tracker_sigma_mm"},
            "table": {"radius_mm", "radius_sd_um", "angles_deg", "placements", "center_mm", "axis", "zero_direction"},
            "placement": {"center_mm", "axis", "zero_direction"},
            "psd": {"model", "aperture_mm", "accuracy_um", "raw_scale_mm"},
            "laser": {"model", "spot_mm", "offset_mm", "tilt_deg"}}


def _no_unknown_keys(table: dict, kind: str, where: str, source: str) -> None:
    unknown = sorted((k for k in table if k not in RIG_KEYS[kind]), key=str)
    if unknown:
        allowed = ", ".join(sorted(RIG_KEYS[kind]))
        raise InputError(f"unknown key(s) {', '.join(map(repr, unknown))} in {where}; allowed: {allowed}",
                         path=source)


def _check_rig_units(radius: float, angles_deg: list, aperture: float, placements: list, source: str) -> None:
    """Refuse geometry that cannot be a real rig, mostly values in the wrong unit."""
    if radius <= aperture:
        raise InputError(f"table.radius_mm = {radius:g} is not larger than the PSD aperture ({aperture:g} mm): "
                         "PSD2 would overlap PSD1 (a radius in metres?)", path=source)
    a = np.asarray(angles_deg, dtype=float)
    if np.abs(a).max() <= 2 * math.pi + 1e-6 and np.abs(a).max() > 0.05:
        raise InputError(f"table.angles_deg = {angles_deg} look like radians; rig files hold degrees", path=source)
    gap = np.abs((a[:, None] - a[None, :] + 180.0) % 360.0 - 180.0)[np.triu_indices(4, 1)]
    if gap.min() < 1.0:
        raise InputError(f"table.angles_deg = {angles_deg}: two stations are less than 1 deg apart", path=source)
    for i, p in enumerate(placements):
        if float(np.linalg.norm(p.center)) < 10.0:
            raise InputError(f"table.placements[{i + 1}].center_mm is within 10 mm of the robot base origin, "
                             "where the robot stands (a position in metres?); rig files hold mm", path=source)


def rig_from_dict(doc: dict[str, Any], source: str = "<rig>") -> Rig:
    """Parse a rig TOML document (see module docstring); errors name the file and field."""
    if not isinstance(doc, dict) or "table" not in doc:
        hint = " (this looks like a robot file)" if isinstance(doc, dict) and "joints" in doc else ""
        raise InputError(f"not a rig file: no [table] section{hint}", path=source)
    _no_unknown_keys(doc, "", "the rig file", source)
    table = doc["table"]
    if not isinstance(table, dict):
        raise InputError("[table] must be a table", path=source)
    _no_unknown_keys(table, "table", "[table]", source)
    radius = _number(table, "radius_mm", DEFAULT_RADIUS_MM, "table", source)
    radius_sd_um = _number(table, "radius_sd_um", 0.0, "table", source, positive=False)
    if radius_sd_um < 0 or radius_sd_um > 1000.0 * radius:
        raise InputError(f"table.radius_sd_um = {radius_sd_um:g} must be a standard deviation in um, at least 0 "
                         "and below R", path=source)
    angles_deg = table.get("angles_deg", [0.0, 90.0, 180.0, 270.0])
    angles = np.radians(_vec(angles_deg, 4, "table.angles_deg", source))
    places_raw = table.get("placements")
    if places_raw is None:
        places_raw = [{k: table[k] for k in ("center_mm", "axis", "zero_direction") if k in table}]
    if not isinstance(places_raw, list) or not places_raw:
        raise InputError("table.placements must be a non-empty array of tables", path=source)
    placements = []
    for i, pr in enumerate(places_raw):
        where = f"table.placements[{i + 1}]"
        if not isinstance(pr, dict) or "center_mm" not in pr:
            raise InputError(f"{where}: missing center_mm", path=source)
        _no_unknown_keys(pr, "placement", where, source)
        center = _vec(pr["center_mm"], 3, f"{where}.center_mm", source)
        axis = _unit(_vec(pr.get("axis", [0.0, 0.0, 1.0]), 3, f"{where}.axis", source), f"{where}.axis", source)
        zero = _vec(pr.get("zero_direction", [1.0, 0.0, 0.0]), 3, f"{where}.zero_direction", source)
        zero = _unit(zero, f"{where}.zero_direction", source)
        zero = zero - (zero @ axis) * axis
        zero = _unit(zero, f"{where}.zero_direction (its part normal to the axis)", source)
        placements.append(Placement(center=center, axis=axis, zero_direction=zero))
    psd = doc.get("psd", {})
    laser = doc.get("laser", {})
    if not isinstance(psd, dict) or not isinstance(laser, dict):
        raise InputError("[psd] and [laser] must be tables", path=source)
    _no_unknown_keys(psd, "psd", "[psd]", source)
    _no_unknown_keys(laser, "laser", "[laser]", source)
    aperture = _number(psd, "aperture_mm", 9.0, "psd", source)
    accuracy = _number(psd, "accuracy_um", 0.75, "psd", source)
    raw_scale = _number(psd, "raw_scale_mm", 5.0, "psd", source)
    spot = _number(laser, "spot_mm", 0.5, "laser", source)
    if spot >= aperture:
        raise InputError("laser.spot_mm must be smaller than psd.aperture_mm", path=source)
    offset = _vec(laser.get("offset_mm", [0.0, 0.0]), 2, "laser.offset_mm", source)
    tilt = np.radians(_vec(laser.get("tilt_deg", [0.0, 0.0]), 2, "laser.tilt_deg", source))
    _check_rig_units(radius, angles_deg, aperture, placements, source)
    noise = noise_from_dict(doc.get("noise", {}), source)
    robot = doc.get("robot", "er3b-c30")
    if not isinstance(robot, str) or not robot:
        raise InputError("field 'robot' must be a robot name", path=source)
    return Rig(placements=tuple(placements), radius_mm=radius, radius_sd_mm=radius_sd_um / 1000.0, angles=angles,
               psd_aperture_mm=aperture,
               psd_accuracy_um=accuracy, psd_raw_scale_mm=raw_scale, spot_mm=spot, laser_offset_mm=offset,
               laser_tilt=tilt, robot=robot, name=str(doc.get("name", "PEC rig")), noise=noise)


def noise_from_dict(table: Any, source: str) -> RigNoise:
    """The [noise] table (deg, um, mm in the file); missing keys take the documented defaults."""
    if not isinstance(table, dict):
        raise InputError("[noise] must be a table", path=source)
    _no_unknown_keys(table, "noise", "[noise]", source)
    joint = _number(table, "joint_sigma_deg", math.degrees(DEFAULT_JOINT_SIGMA_RAD), "noise", source)
    psd = _number(table, "psd_sigma_um", DEFAULT_PSD_SIGMA_MM * 1e3, "noise", source)
    tracker = _number(table, "tracker_sigma_mm", DEFAULT_TRACKER_SIGMA_MM, "noise", source)
    if joint > 0.5:
        raise InputError(f"noise.joint_sigma_deg = {joint:g} deg is no robot's repeatability (radians? arc-seconds?)",
                         path=source)
    if tracker > 5.0:
        raise InputError(f"noise.tracker_sigma_mm = {tracker:g} mm is no tracker's noise (um?)", path=source)
    return RigNoise(math.radians(joint), psd * 1e-3, tracker)


def load_rig(path: str | Path) -> Rig:
    from .model import read_toml

    return rig_from_dict(read_toml(path), source=str(path))


# ---------------------------------------------------------------------- the laser beam


def laser_direction_local(tilt: np.ndarray) -> np.ndarray:
    """Beam direction in the flange frame: Ry(ty) Rx(tx) z for tilt = (tx, ty) [rad]."""
    tx, ty = float(tilt[0]), float(tilt[1])
    return np.array([math.sin(ty) * math.cos(tx), -math.sin(tx), math.cos(ty) * math.cos(tx)])


def laser_mount_rotation(tilt: np.ndarray) -> np.ndarray:
    """Ry(ty) Rx(tx): the rotation taking the flange z axis onto the beam (flange frame)."""
    from .transforms import rx, ry

    return ry(float(tilt[1])) @ rx(float(tilt[0]))


def beam_lines(flange: np.ndarray, offset_mm: np.ndarray, tilt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Beam origins (N, 3) [mm] and unit directions (N, 3) for flange poses (N, 4, 4)."""
    r = flange[:, :3, :3]
    local_o = np.array([offset_mm[0], offset_mm[1], 0.0])
    origin = flange[:, :3, 3] + r @ local_o
    direction = r @ laser_direction_local(tilt)
    return origin, direction


def intersect_plane(origin: np.ndarray, direction: np.ndarray, normal: np.ndarray,
                    point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where lines (origin + t direction) meet planes through ``point`` with ``normal``.

    Shapes broadcast over (N, 3). Returns the points (N, 3) and the line parameters t (N,)."""
    denom = np.einsum("...i,...i->...", direction, normal)
    t = np.einsum("...i,...i->...", point - origin, normal) / denom
    return origin + t[..., None] * direction, t
