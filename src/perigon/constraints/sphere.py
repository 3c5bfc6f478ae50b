"""Touch-probe points on a sphere of known radius: |p(delta, q) + R t - c| = r (method ``sphere``).

A touch-trigger probe on the flange (stylus ball centre at ``t`` in the flange frame, unknown)
touches a reference sphere (centre ``c``, unknown, base frame) from many directions; the controller
records the joints at each trigger. Every touch puts the stylus centre at the sphere radius plus
the stylus ball's radius from the centre: ``r`` = the effective radius [mm], known from the
sphere's and the stylus's certificates (``--sphere-radius-mm``). One file, one sphere; several
files are several spheres (several centres), which see more of the arm.

Residual per touch [mm]: r_i = |p_i + R_i t - c| - r, with p_i, R_i the model's flange pose. The
same algebra as a ballbar with one end fixed (perigon.constraints.distance), with the length known
and the same for every row; what differs is what the data are and what is unknown. Analytic
Jacobian, u_i the unit vector from the centre to the stylus: dr/d delta = u_i^T (J_p - [R t]x J_w),
dr/dc = -u_i^T, dr/dt = u_i^T R_i.

Noise per touch: the robot's repeatability through the joint Jacobian along u (the rig's or the
default [noise]) and the probe's own repeatability (``PROBE_SIGMA_MM``).

Identifiability: the centre is free, so theta1 and d1 are not seen; the stylus offset is free, so
neither is the last link's constant transform; with one known length the scale is seen. Initial
values: a linear sphere fit (perigon.constraints.distance.sphere_fit) gives the centre with t = 0.

File: CSV with columns q1..qn (degrees), other columns ignored.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..csvread import CsvInput
from ..errors import InputError
from ..measurements import check_degrees, check_limits
from ..model import RobotModel
from .base import ROBOT, Block, Method, Option, State, flange_transform_nulls, relative_nulls
from .distance import sphere_fit

#: the repeatability of a touch-trigger probe, one sigma [mm]
PROBE_SIGMA_MM = 0.001
#: fewer touches than this cannot determine a centre and a stylus offset with some redundancy
MIN_TOUCHES = 8


@dataclass(frozen=True, eq=False)
class Touches:
    """Joint vectors q (M, n) [rad] of the touches on one sphere; ``rows`` the file's row numbers."""

    q: np.ndarray
    rows: np.ndarray
    source: str

    def __len__(self) -> int:
        return int(self.q.shape[0])


def read_touches(path: str | Path, nominal: RobotModel) -> Touches:
    """A touch CSV: columns q1..qn in degrees (other columns ignored); joints checked for radians and
    against the robot's limits; too few touches refused."""
    path = str(path)
    n = nominal.n_joints
    cols = [f"q{j + 1}" for j in range(n)]
    with CsvInput(path) as src:
        src.require(cols, exact_prefix=False)
        got = src.read(cols)
    if len(got.rows) < MIN_TOUCHES:
        raise InputError(f"only {len(got.rows)} touches; a sphere's centre and the stylus offset need at least "
                         f"{MIN_TOUCHES}", path=path)
    check_degrees(got.num, path, got.rows, n)
    q = np.radians(got.num)
    check_limits(q, nominal, path, got.rows)
    return Touches(q=q, rows=got.rows, source=path)


class SphereTouches:
    """One residual per touch [mm] (module docstring)."""

    kind = "sphere"
    unit = "mm"

    def __init__(self, touches: Touches, nominal: RobotModel, radius_mm: float, noise, *, tool_free: bool = True):
        self.touches, self.radius_mm = touches, float(radius_mm)
        p0 = nominal.fk(touches.q)[:, :3, 3]
        centre, _ = sphere_fit(p0, np.full(len(touches), self.radius_mm))
        self.centre = Block("centre", ["centre_x", "centre_y", "centre_z"], centre, ["mm"] * 3, np.ones(3, bool),
                            np.ones(3), "the sphere's centre (base frame)")
        self.tool = Block("stylus", ["stylus_x", "stylus_y", "stylus_z"], np.zeros(3), ["mm"] * 3,
                          np.full(3, tool_free), np.ones(3), "the stylus ball's centre in the flange frame")
        self.tool_free = tool_free
        u = p0 - centre
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
        jq = np.einsum("mi,mij->mj", u, nominal.joint_jacobian(touches.q)[:, :3])
        self._sigma = np.sqrt(noise.joint_sigma_rad ** 2 * np.einsum("mj,mj->m", jq, jq) + PROBE_SIGMA_MM ** 2)

    def blocks(self) -> list[Block]:
        return [self.centre, self.tool]

    def sigma(self) -> np.ndarray:
        return self._sigma

    def nulls(self, nominal: RobotModel) -> list:
        out = relative_nulls(nominal=nominal, why="the sphere's centre is an unknown point, which moves with it")
        if self.tool_free:
            out += flange_transform_nulls(nominal, "the estimated stylus offset absorbs it")
        return out

    def evaluate(self, state: State):
        t = state.robot.fk(self.touches.q)
        rot = t[:, :3, :3]
        lever = rot @ state.values[self.tool]
        d = t[:, :3, 3] + lever - state.values[self.centre]
        dist = np.linalg.norm(d, axis=1)
        r = dist - self.radius_mm
        if not state.want_jacobian:
            return r, {}
        u = d / np.maximum(dist, 1e-12)[:, None]
        jr = state.param_jacobian(self.touches.q)
        moment = np.cross(lever, u)                       # u . (w x lever) = (lever x u) . w
        d_robot = np.einsum("mi,mik->mk", u, jr[:, :3]) + np.einsum("mi,mik->mk", moment, jr[:, 3:])
        return r, {ROBOT: d_robot, self.centre: -u, self.tool: np.einsum("mi,mij->mj", u, rot)}


# ---------------------------------------------------------------------- the method

RADIUS_OPTION = Option("--sphere-radius-mm", "sphere_radius_mm", "float",
                       "sphere: the effective radius, mm: the reference sphere's radius plus the stylus ball's "
                       "(from their certificates).")


def load(paths, robot: str | None, options: dict):
    """A Session of touch files, one sphere each (``datasets["sphere"]``)."""
    from ..model import builtin_names, load_robot
    from ..session import Session

    if robot is None:
        raise InputError("--method sphere needs --robot")
    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError("--method sphere needs at least one CSV of touches")
    nominal = load_robot(robot)
    touches = [read_touches(p, nominal) for p in paths]
    inputs = list(paths) + ([] if str(robot) in builtin_names() else [Path(robot)])
    return Session(nominal=nominal, nominal_id=str(robot), source=", ".join(map(str, paths)),
                   datasets={"sphere": touches}, inputs=inputs)


def build(session, options) -> list:
    radius = options.get("sphere_radius_mm")
    if radius is None or not math.isfinite(radius) or radius <= 0:
        raise InputError("--method sphere needs --sphere-radius-mm (the sphere's radius plus the stylus ball's, mm)")
    return [SphereTouches(t, session.nominal, radius, session.noise, tool_free="stylus" not in options["fixed"])
            for t in session.data("sphere")]


METHOD = Method("sphere", "touch-probe points on spheres of known radius, one sphere per file",
                "one or more CSV files of touches with columns q1..qn (deg); needs --robot and --sphere-radius-mm",
                load, build, options=(RADIUS_OPTION,), fixable=("stylus",))
