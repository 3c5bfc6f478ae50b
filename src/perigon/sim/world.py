"""The true world of a simulation: the robot as it really is, the real table, PSDs and laser.

Only this module knows the truth; the acquisition procedure sees it through PSD readings alone.

Noise and error models (defaults in brackets):

* robot parameters: nominal + errors (``paper-table1``: the "preset errors" column of the paper's
  Table 1, starred entries zero; ``random``: every length +-0.3 mm, every angle +-0.05 deg, uniform,
  from the seed (`random_robot`); ``none``; or a robot TOML holding the true parameters);
* robot repeatability: the realised joint angles differ from the recorded (commanded) ones by
  eps ~ N(0, sigma_q^2) per joint, drawn once per approach to a pose and held during the small
  corrective moves of the centring servo (a robot returns to a pose with this scatter; its small
  moves are far finer). [sigma_q = 2e-5 rad = 0.0011 deg, which gives about 0.02 mm RMS scatter at
  the flange of the ER3B-C30 over its working poses — its specified repeatability];
* rotary table: the four indexing intervals AB, BC, CD, DA are 90 deg + eps_k with sum(eps) = 0
  (systematic, drawn once per seed) [sigma 0.003 deg], plus a random repeat error per indexing
  [0.0003 deg, about one arc-second];
* PSD: Gaussian reading noise [sigma = 0.375 um, the PDP90A's 0.75 um accuracy read as 2 sigma];
* laser mounting error: lateral offset (ox, oy) [0 mm] and tilt (tx, ty) [0 deg]; optional linear
  pointing drift of the tilt in time [0 deg/h];
* laser tracker (Leica AT960): maximum permissible error +-(15 um + 6 um/m) read as 2 sigma per
  axis, distance measured from the tracker at ``tracker_position_mm``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model import RobotModel, load_robot
from ..rig import Placement, Rig, beam_lines, intersect_plane

#: the "preset errors" column of the paper's Table 1 (mm and degrees; starred entries are zero)
PAPER_TABLE1_ERRORS = {
    "a1": 0.2, "alpha1": 0.03, "d1": 0.5, "theta1": 0.04,
    "a2": 0.2, "alpha2": -0.05, "d2": 0.0, "theta2": 0.02,
    "a3": 0.1, "alpha3": 0.04, "d3": 0.5, "theta3": 0.07,
    "a4": -0.2, "alpha4": 0.0, "d4": 0.3, "theta4": 0.0,
    "a5": -0.6, "alpha5": 0.0, "d5": -0.5, "theta5": 0.0,
    "a6": 0.2, "alpha6": 0.0, "d6": 0.2, "theta6": 0.0,
}

DEFAULT_JOINT_NOISE_RAD = 1.35e-5
DEFAULT_PSD_NOISE_MM = 0.375e-3
DEFAULT_INDEXING_SIGMA_DEG = 0.003
DEFAULT_INDEXING_REPEAT_DEG = 0.0003


@dataclass(frozen=True)
class NoiseSettings:
    """Noise levels of a simulation (mm and radians)."""

    joint_rad: float = DEFAULT_JOINT_NOISE_RAD
    psd_mm: float = DEFAULT_PSD_NOISE_MM
    indexing_sigma_rad: float = math.radians(DEFAULT_INDEXING_SIGMA_DEG)
    indexing_repeat_rad: float = math.radians(DEFAULT_INDEXING_REPEAT_DEG)
    tracker_mpe_mm: tuple[float, float] = (0.015, 0.006)    # a + b * distance[m], read as 2 sigma
    tracker_position_mm: tuple[float, float, float] = (1800.0, -300.0, 700.0)

    @classmethod
    def off(cls) -> "NoiseSettings":
        return cls(joint_rad=0.0, psd_mm=0.0, indexing_sigma_rad=0.0, indexing_repeat_rad=0.0,
                   tracker_mpe_mm=(0.0, 0.0))


@dataclass(frozen=True, eq=False)
class World:
    """The truth: true robot, true table placements, indexing errors, laser mounting, noise."""

    robot: RobotModel
    rig: Rig                        # the nominal rig (what the user believes)
    placements: tuple[Placement, ...]
    radius_mm: float
    indexing_error: np.ndarray      # (4,) rad, interval errors AB, BC, CD, DA; sum 0
    laser_offset_mm: np.ndarray     # (2,) true
    laser_tilt: np.ndarray          # (2,) rad, true at t = 0
    laser_tilt_rate: np.ndarray = field(default_factory=lambda: np.zeros(2))   # rad/s
    noise: NoiseSettings = NoiseSettings()
    #: PSD1's true offset from the table axis [mm], in the plate frame (e1, e2) at table angle 0
    psd1_offset_mm: np.ndarray = field(default_factory=lambda: np.zeros(2))
    #: the tracker reflector's true offset in the flange frame [mm]
    tracker_tool_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    # ---------------------------------------------------------------- table
    def station_angles(self) -> np.ndarray:
        """True table angles [rad] of stations A, B, C, D (A defines the table's zero)."""
        nominal = self.rig.angles
        cum = np.concatenate(([0.0], np.cumsum(self.indexing_error[:3])))
        return nominal + cum

    def psd_frame(self, placement: np.ndarray, station: np.ndarray, repeat: np.ndarray):
        """True PSD centres, u, v and normal (each (P, 3)) for stations 0..4 (O..D).

        ``repeat`` (P,) [rad] is the random indexing error of that visit (ignored for O, which is
        read with the table at angle 0 and sits on the axis)."""
        placement, station = np.asarray(placement), np.asarray(station)
        centers = np.array([p.center for p in self.placements])[placement]
        axes = np.array([p.axis for p in self.placements])[placement]
        e1 = np.array([p.e1 for p in self.placements])[placement]
        e2 = np.array([p.e2 for p in self.placements])[placement]
        ang = np.concatenate(([0.0], self.station_angles()))[station] + np.where(station > 0, repeat, 0.0)
        c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
        u = c * e1 + s * e2
        psd1 = self.psd1_offset_mm[0] * e1 + self.psd1_offset_mm[1] * e2
        radial = np.where((station > 0)[:, None], self.radius_mm * u, psd1)
        return centers + radial, u, np.cross(axes, u), axes

    # ---------------------------------------------------------------- laser
    def true_beams(self, q_real: np.ndarray, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True beam origins and directions (P, 3) for realised joints q_real (P, n) [rad]."""
        flange = self.robot.fk(q_real)
        if not np.any(self.laser_tilt_rate):
            return beam_lines(flange, self.laser_offset_mm, self.laser_tilt)
        tilts = self.laser_tilt[None, :] + np.asarray(time_s)[:, None] * self.laser_tilt_rate[None, :]
        tx, ty = tilts[:, 0], tilts[:, 1]
        local_dir = np.stack((np.sin(ty) * np.cos(tx), -np.sin(tx), np.cos(ty) * np.cos(tx)), axis=1)
        local_o = np.array([self.laser_offset_mm[0], self.laser_offset_mm[1], 0.0])
        r = flange[:, :3, :3]
        return flange[:, :3, 3] + r @ local_o, np.einsum("nij,nj->ni", r, local_dir)

    def read_psd(self, q_real, placement, station, repeat, time_s, noise: np.ndarray):
        """PSD readings (P, 2) [mm] of the true beams on the true PSDs, plus ``noise`` (P, 2)."""
        return self.read_psd_frames(q_real, self.psd_frame(placement, station, repeat), time_s, noise)

    def read_psd_frames(self, q_real, frames, time_s, noise: np.ndarray):
        """`read_psd` on PSDs whose true frames are known: ``frames`` the (centres, u, v, normals) of
        `psd_frame`, each (P, 3) [mm and unit vectors] (a servo reads the same PSDs many times)."""
        origin, direction = self.true_beams(q_real, time_s)
        center, u, v, n = frames
        hit, _ = intersect_plane(origin, direction, n, center)
        d = hit - center
        return np.stack((np.einsum("ij,ij->i", d, u), np.einsum("ij,ij->i", d, v)), axis=1) + noise


#: the random-robot distribution (``--errors random``): every DH length (a, d) off by a uniform
#: +-0.3 mm, every angle (alpha, theta, and Hayati's beta where it is a parameter of the model) by a
#: uniform +-0.05 deg, independently, drawn from the simulation seed
RANDOM_LENGTH_MM = 0.3
RANDOM_ANGLE_DEG = 0.05


def random_robot(nominal: RobotModel, seed: int, *, length_mm: float = RANDOM_LENGTH_MM,
                 angle_deg: float = RANDOM_ANGLE_DEG) -> RobotModel:
    """A true robot drawn from the random-robot distribution (see `RANDOM_LENGTH_MM`): every a, d
    of ``nominal`` plus U(-length_mm, length_mm) [mm], every alpha, theta plus U(-angle_deg,
    angle_deg) [deg], and beta likewise where the model has one (a nearly parallel pair of axes,
    see `identify.default_candidates`). Seeded: the same seed gives the same robot."""
    from ..identify import default_candidates

    rng = np.random.default_rng(np.random.SeedSequence([seed, 4]))
    names = nominal.param_names()
    draw = rng.uniform(-1.0, 1.0, len(names))      # one draw per parameter, whatever is used
    angle = math.radians(angle_deg)
    betas = {n for n in default_candidates(nominal) if n.startswith("beta")}
    vec = nominal.vector()
    for k, name in enumerate(names):
        if name.startswith("beta") and name not in betas:
            continue
        vec[k] += draw[k] * (length_mm if nominal.is_length(name) else angle)
    return nominal.with_vector(vec, name=f"{nominal.name} (true: random errors, seed {seed})")


def robot_errors(nominal: RobotModel, spec: str, seed: int = 0) -> RobotModel:
    """The true robot for an error spec: ``paper-table1``, ``none``, ``random`` (drawn from ``seed``,
    see `random_robot`) or a robot TOML path."""
    if spec == "random":
        return random_robot(nominal, seed)
    if spec == "none":
        return nominal.with_vector(nominal.vector(), name=f"{nominal.name} (true = nominal)")
    if spec == "paper-table1":
        if nominal.convention not in ("dh", "mdh"):
            raise InputError("--errors paper-table1 names DH parameters; for a URDF-born robot use random, none or "
                             "a robot TOML of true parameters")
        if nominal.n_joints != 6:
            raise InputError("--errors paper-table1 needs a 6-joint robot")
        vec = nominal.vector()
        index = {name: k for k, name in enumerate(nominal.param_names())}     # a 6-joint DH table's
        for name, err in PAPER_TABLE1_ERRORS.items():
            vec[index[name]] += err if nominal.is_length(name) else math.radians(err)
        return nominal.with_vector(vec, name=f"{nominal.name} (true: paper Table 1 errors)")
    path = Path(spec)
    if not path.exists():
        raise InputError(f"--errors must be paper-table1, none, random or a robot TOML file; no file {spec!r}")
    true = load_robot(path)
    if (true.n_joints != nominal.n_joints or true.convention != nominal.convention
            or true.param_names() != nominal.param_names()):
        raise InputError(f"true robot has {true.n_joints} joints ({true.convention}); the nominal "
                         f"{nominal.name} has {nominal.n_joints} ({nominal.convention})", path=spec)
    return true


def make_world(nominal: RobotModel, rig: Rig, errors: str = "paper-table1", *, seed: int = 0,
               noise: NoiseSettings = NoiseSettings(), indexing_error_deg=None,
               laser_offset_mm=(0.0, 0.0), laser_tilt_deg=(0.0, 0.0), laser_drift_deg_per_h=(0.0, 0.0),
               placement_error_mm: float = 0.0, placement_tilt_deg: float = 0.0, radius_error_mm: float = 0.0,
               psd1_offset_mm=(0.0, 0.0), tracker_tool_mm=(0.0, 0.0, 0.0)) -> World:
    """Build the true world. Systematic indexing errors are drawn from the seed unless given.

    Rig errors the user does not know of: ``placement_error_mm`` and ``placement_tilt_deg`` (sigma of
    a random shift of each table placement's centre per axis, and of the tilt of its axis about two
    horizontal directions), ``radius_error_mm`` (true plate radius minus rig.toml's),
    ``psd1_offset_mm`` (PSD1 off the table axis, plate frame). ``tracker_tool_mm``: where the tracker's
    reflector sits in the flange frame."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    if indexing_error_deg is None:
        eps = rng.normal(0.0, noise.indexing_sigma_rad, 4)
        eps -= eps.mean()
    else:
        eps = np.radians(np.asarray(indexing_error_deg, dtype=float))
        if eps.shape != (4,) or abs(eps.sum()) > 1e-12:
            raise InputError("indexing errors must be four interval errors (AB, BC, CD, DA) summing to 0")
    places = rig.placements
    if placement_error_mm:
        places = tuple(replace(p, center=p.center + rng.normal(0.0, placement_error_mm, 3)) for p in places)
    if placement_tilt_deg:
        tilted = []
        for p in places:
            e2 = np.cross(p.axis, p.zero_direction)
            ta, tb = np.radians(rng.normal(0.0, placement_tilt_deg, 2))
            axis = p.axis + ta * p.zero_direction + tb * e2
            axis /= np.linalg.norm(axis)
            zero = p.zero_direction - (p.zero_direction @ axis) * axis
            tilted.append(Placement(center=p.center, axis=axis, zero_direction=zero / np.linalg.norm(zero)))
        places = tuple(tilted)
    return World(robot=robot_errors(nominal, errors, seed), rig=rig, placements=places,
                 radius_mm=rig.radius_mm + float(radius_error_mm), indexing_error=eps,
                 laser_offset_mm=rig.laser_offset_mm + np.asarray(laser_offset_mm, float),
                 laser_tilt=rig.laser_tilt + np.radians(np.asarray(laser_tilt_deg, float)),
                 laser_tilt_rate=np.radians(np.asarray(laser_drift_deg_per_h, float)) / 3600.0,
                 noise=noise, psd1_offset_mm=np.asarray(psd1_offset_mm, float),
                 tracker_tool_mm=np.asarray(tracker_tool_mm, float))
