"""Nominal spot points: where the model's laser beam meets the PSD plane (paper eq. 3, read well).

Intersecting the two nominal beam lines of a station (the paper's eq. 3) is ill-conditioned: the
lines are almost parallel, so their closest point slides by metres along the beam. The well-posed
reading used here: the spot of each recorded pose is where its model beam meets the PSD plane,
minus the (tiny) PSD reading, i.e. the model's estimate of the PSD centre hit by that pose.

Planes, two modes:

* ``"set"`` (pec, radius): per set, normal = the set's mean nominal beam direction (reversed, so it
  points from the plate towards the laser), through the rig's nominal table centre; fixed. With the
  beam (nominally) perpendicular to the plate, angles in that plane do not depend on where along
  the normal the plane is put.
* ``"placement"``: one plane per table placement, normal from the rig's axis, with a nuisance block
  ``psd_plane`` of two tilts [rad] and an offset along the normal [mm] per placement (free in
  the combined estimator).

The laser mounting (offset ox, oy [mm], tilt tx, ty [rad]; beam = R_flange Ry(ty) Rx(tx) z from
flange + R_flange (ox, oy, 0)) is the nuisance block ``laser`` (fixed at the rig's nominal values
unless freed).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .. import lru
from ..measurements import Measurements
from ..model import RobotModel
from ..rig import Rig, beam_lines
from ..transforms import norm
from .base import Block, GroupColumns, Null, State, kept_per_state, perpendicular_basis, skew, starting_values

LASER = "laser"
PLANE = "psd_plane"
#: poses per block of the robot-parameter Jacobian (bounds the memory of a long session)
JACOBIAN_BLOCK = 4096
#: spot covariances kept (`BeamSpots.spot_covariance`): the methods of one session (pec, radius,
#: combined) build spots of their own on the same poses, weighed with the same nominal robot
SPOT_COVARIANCE_CACHE_SIZE = 4
_SPOT_COVARIANCES: dict[tuple, tuple] = {}


class _SpotPoints(NamedTuple):
    """One evaluation's spots and the intermediate values their Jacobian reuses (poses M)."""

    c: np.ndarray           # (M, 3) model spot less the PSD reading [mm]
    spot: np.ndarray        # (M, 3) where the beam meets the plane [mm]
    r: np.ndarray           # (M, 3, 3) flange rotations
    p: np.ndarray           # (M, 3) flange positions [mm]
    u: np.ndarray           # (M, 3) beam directions
    tilt_trig: tuple        # cos tx, sin tx, cos ty, sin ty of the laser tilts (floats, or (M,) with drift)
    n: np.ndarray           # (M, 3) plane normals
    n_norm: np.ndarray      # (M, 1) |n_raw|
    nu: np.ndarray          # (M,) n.u
    t: np.ndarray           # (M,) beam parameter of the spot [mm]


class BeamSpots:
    """Model spot points C (M, 3) [mm] of every recorded pose and their Jacobians."""

    def __init__(self, meas: Measurements, rig: Rig, nominal: RobotModel, *, plane_mode: str = "set",
                 laser_free: bool = False, plane_free: bool = False, drift: bool = False):
        self.meas, self.rig, self.nominal = meas, rig, nominal
        self.q = meas.q
        self.index = meas.index()                     # (S, 5, 2)
        self.set_ids = meas.set_ids()
        self.plane_mode = plane_mode
        self.laser_free, self.plane_free, self.drift = laser_free, plane_free, drift
        m = len(meas)
        # reading correction: the spot sits at (u, v) from the PSD centre, in nominal PSD axes
        at = rig.psd_uv_axes(meas.placement.astype(int), meas.station.astype(int))     # (M, 2, 3): u, v
        eu, ev = at[:, 0], at[:, 1]
        self.correction = meas.uv[:, :1] * eu + meas.uv[:, 1:] * ev
        centers = np.array([pl.center for pl in rig.placements])
        self.c0 = centers[meas.placement]
        if plane_mode == "set":
            flange = nominal.fk(meas.q)
            _, dirs = beam_lines(flange, rig.laser_offset_mm, rig.laser_tilt)
            set_pos = np.searchsorted(self.set_ids, meas.set)
            normals = np.zeros((self.set_ids.size, 3))
            np.add.at(normals, set_pos, -dirs)
            normals /= np.linalg.norm(normals, axis=1, keepdims=True)
            self.group = set_pos
            self.n_groups = self.set_ids.size
            self.n0_group = normals
        elif plane_mode == "placement":
            self.group = meas.placement.astype(int)
            self.n_groups = len(rig.placements)
            self.n0_group = np.array([pl.axis for pl in rig.placements])
        else:
            raise ValueError(f"unknown plane mode {plane_mode!r}")
        ea, eb = perpendicular_basis(self.n0_group)
        self.ea_group, self.eb_group = ea, eb
        # the same per pose (M, 3): the starting normal and the plane's tilt axes of each pose's group
        self.n0, self.ea, self.eb = self.n0_group[self.group], ea[self.group], eb[self.group]
        #: (M, 2, 3) each pose's in-plane axes (ea, eb), the rows of its spot's in-plane components
        self.basis = np.stack((self.ea, self.eb), axis=1)
        self.time_h = np.nan_to_num(meas.time_s, nan=0.0) / 3600.0
        self.m = m
        # each set's station points are the means of these two poses (S, 5); each set's measuring normal
        self._first, self._second = self.index[:, :, 0].copy(), self.index[:, :, 1].copy()
        self.set_normals = self.n0_group[self.group[self.index[:, 0, 0]]]
        self.laser, self.plane = self._make_blocks()
        #: (M, k, 3) rows onto which the robot-parameter Jacobian of the spots is projected as it is
        #: computed (a constraint that needs only in-plane components sets it, e.g. the table geometry),
        #: so that the full (M, 3, K) array of a long session is never made; None: all three components
        self.robot_rows: np.ndarray | None = None
        self._spot_state: State | None = None
        self._plane_memo: list | None = None

    # ------------------------------------------------------------------ blocks
    def blocks(self) -> list[Block]:
        """The laser-mounting and PSD-plane blocks, the same objects for every constraint on these spots."""
        return [self.laser, self.plane]

    def _make_blocks(self) -> tuple[Block, Block]:
        ox, oy = self.rig.laser_offset_mm
        tx, ty = self.rig.laser_tilt
        names = ["laser_ox", "laser_oy", "laser_tx", "laser_ty"]
        units = ["mm", "mm", "rad", "rad"]
        x0 = [ox, oy, tx, ty]
        typical = [0.1, 0.1, 1e-3, 1e-3]
        free = [self.laser_free] * 4
        if self.drift:
            names += ["laser_drift_tx", "laser_drift_ty"]
            units += ["rad/h", "rad/h"]
            x0 += [0.0, 0.0]
            typical += [1e-4, 1e-4]
            free += [True, True]
        laser = Block(LASER, names, np.array(x0, float), units, np.array(free), np.array(typical),
                      "laser mounting: offset (ox, oy) in the flange frame and tilt (tx, ty)")
        label = "set" if self.plane_mode == "set" else "placement"
        pnames, punits = [], []
        for g in range(self.n_groups):
            gid = int(self.set_ids[g]) if self.plane_mode == "set" else g + 1
            pnames += [f"plane{gid}_tilt_a", f"plane{gid}_tilt_b", f"plane{gid}_offset"]
            punits += ["rad", "rad", "mm"]
        plane = Block(PLANE, pnames, np.zeros(3 * self.n_groups), punits,
                      np.full(3 * self.n_groups, self.plane_free), np.tile([1e-3, 1e-3, 1.0], self.n_groups),
                      f"PSD plane per {label}: two tilts of the normal and an offset along it")
        return laser, plane

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, state: State):
        """(C (M,3), dC/drobot (M,3,K) or None, dC/dlaser (M,3,L) or None, dC/dplane (M,3,3) or None,
        the current plane normals n (M, 3))."""
        return self.evaluate_with_tilts(state)[:5]

    def evaluate_with_tilts(self, state: State):
        """`evaluate`'s five, and the derivatives of the normals n with respect to their plane's two
        tilts, dn/d(tilt a, tilt b) (M, 2, 3) [1/rad] (None without Jacobian); once per evaluation
        (kept in the state's cache for every constraint on these spots)."""
        key = ("spots", id(self), state.want_jacobian, state.robot_jacobian)
        if key in state.cache:
            return state.cache[key]
        pts = self._points(state)
        out = (pts.c, None, None, None, pts.n, None)
        if state.want_jacobian:
            n, u, nu, spot = pts.n, pts.u, pts.nu, pts.spot
            proj = np.eye(3)[None] - u[:, :, None] * n[:, None, :] / nu[:, None, None]   # (M,3,3)
            d_robot = self._robot_jacobian(state, proj, spot - pts.p)
            d_laser = np.einsum("mij,mjk->mik", proj, self._laser_columns(pts, state.values[self.laser].size))
            dn = self._plane_geometry(state, tilts=True)[3]
            out = (pts.c, d_robot, d_laser, self._plane_columns(u, nu, dn, spot), n, dn)
        state.cache[key] = out
        return out

    @kept_per_state("spot points")
    def _points(self, state: State) -> "_SpotPoints":
        """The spots and what their Jacobian reuses, at the state's values."""
        lv = state.values[self.laser]
        ox, oy, tx, ty = lv[:4]
        frames = state.robot.fk(self.q)
        r, p = frames[:, :3, :3], frames[:, :3, 3]
        if self.drift:
            tx_i = tx + lv[4] * self.time_h
            ty_i = ty + lv[5] * self.time_h
            cx, sx, cy, sy = np.cos(tx_i), np.sin(tx_i), np.cos(ty_i), np.sin(ty_i)
            l_d = np.stack((sy * cx, -sx, cy * cx), axis=1)                  # (M, 3)
            u = np.einsum("mij,mj->mi", r, l_d)
        else:                                                               # one direction for every pose
            cx, sx, cy, sy = math.cos(tx), math.sin(tx), math.cos(ty), math.sin(ty)
            u = np.einsum("mij,j->mi", r, np.array((sy * cx, -sx, cy * cx)))
        b = p + r @ np.array([ox, oy, 0.0])
        pv, n, n_norm, _ = self._plane_geometry(state, tilts=False)
        nu = np.einsum("mi,mi->m", n, u)
        t = (pv[:, 2] - np.einsum("mi,mi->m", n, b - self.c0)) / nu
        spot = b + t[:, None] * u
        return _SpotPoints(spot - self.correction, spot, r, p, u, (cx, sx, cy, sy), n, n_norm, nu, t)

    def plane_values(self, state: State) -> np.ndarray:
        """(M, 3) each pose's plane block values: tilt a, tilt b [rad], offset [mm]."""
        return state.values[self.plane].reshape(-1, 3)[self.group]

    def normals(self, pv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each pose's plane normal n (M, 3) for plane values pv (M, 3), and |n_raw| (M, 1) of the
        tilted normal n_raw = n0 + tilt_a ea + tilt_b eb before it is made unit."""
        n_raw = self.n0 + pv[:, :1] * self.ea + pv[:, 1:2] * self.eb
        n_norm = norm(n_raw, keepdims=True)
        return n_raw / n_norm, n_norm

    def _plane_geometry(self, state: State, tilts: bool) -> tuple:
        """Each pose's plane values pv (M, 3), normal n (M, 3), |n_raw| (M, 1) and, with ``tilts``,
        dn/d(tilts) (M, 2, 3) (else None): functions of the plane block's values alone, the last ones
        kept (read-only): a solve that holds the planes, or evaluates the Jacobian where it has just
        evaluated the residuals, asks for the same again."""
        values = state.values[self.plane]
        key = values.tobytes()
        memo = self._plane_memo
        if memo is None or memo[0] != key:
            pv = self.plane_values(state)
            memo = self._plane_memo = [key, pv, *self.normals(pv), None]
            for a in memo[1:4]:
                a.setflags(write=False)
        if tilts and memo[4] is None:
            memo[4] = self._tilt_derivatives(memo[2], memo[3])
            memo[4].setflags(write=False)
        return tuple(memo[1:])

    def _laser_columns(self, pts: "_SpotPoints", size: int) -> np.ndarray:
        """(M, 3, L) derivative of the beam point at the spot's beam parameter t [mm] with respect to
        the laser block (ox, oy [mm], tx, ty [rad], drifts [rad/h]), before the projection onto the plane."""
        r, t = pts.r, pts.t
        cx, sx, cy, sy = pts.tilt_trig
        dl = np.zeros((self.m, 3, size))
        dl[:, :, 0] = r[:, :, 0]
        dl[:, :, 1] = r[:, :, 1]
        if self.drift:
            d_ltx = np.stack((-sy * sx, -cx, -cy * sx), axis=1)
            d_lty = np.stack((cy * cx, np.zeros_like(cx), -sy * cx), axis=1)
            du_tx = np.einsum("mij,mj->mi", r, d_ltx)
            du_ty = np.einsum("mij,mj->mi", r, d_lty)
        else:
            du_tx = np.einsum("mij,j->mi", r, np.array((-sy * sx, -cx, -cy * sx)))
            du_ty = np.einsum("mij,j->mi", r, np.array((cy * cx, 0.0, -sy * cx)))
        np.multiply(t[:, None], du_tx, out=dl[:, :, 2])
        np.multiply(t[:, None], du_ty, out=dl[:, :, 3])
        if self.drift:
            dl[:, :, 4] = dl[:, :, 2] * self.time_h[:, None]
            dl[:, :, 5] = dl[:, :, 3] * self.time_h[:, None]
        return dl

    def _tilt_derivatives(self, n: np.ndarray, n_norm: np.ndarray) -> np.ndarray:
        """(M, 2, 3) dn/d(tilt a, tilt b) = (I - n n^T) (ea, eb) / |n_raw| [1/rad] of unit normals n (M, 3)."""
        ne = np.einsum("mki,mi->mk", self.basis, n)
        return (self.basis - ne[:, :, None] * n[:, None, :]) / n_norm[:, :, None]

    def _plane_columns(self, u, nu, dn, spot) -> np.ndarray:
        """(M, 3, 3) derivative of the spots [mm] with respect to their plane's two tilts [rad] and offset
        [mm]: dP/dh = u / (n.u); dP/dn = -u (P - c0)^T / (n.u), through dn (M, 2, 3) = dn/d(tilts)."""
        d_plane = np.empty((self.m, 3, 3))
        d_plane[:, :, 2] = u / nu[:, None]
        along = np.einsum("mki,mi->mk", dn, spot - self.c0) / nu[:, None]             # (M, 2)
        np.multiply(-u[:, :, None], along[:, None, :], out=d_plane[:, :, :2])
        return d_plane

    def _robot_jacobian(self, state: State, proj: np.ndarray, arm: np.ndarray) -> np.ndarray:
        """(M, 3, K) derivative of the spots with respect to the robot parameters (or (M, k, K) onto
        ``robot_rows``), proj (J_p - [arm]x J_w) with arm = spot - flange (M, 3) [mm], computed over
        blocks of poses so that the (N, 6, K) parameter Jacobian of a long session (thousands of
        sets) never exists whole; (M, ., 0) where the robot is held."""
        rows = 3 if self.robot_rows is None else self.robot_rows.shape[1]
        if not state.robot_jacobian:
            return np.empty((self.m, rows, 0))
        k = state.robot.vector().size
        if self.robot_rows is not None:
            proj = self.robot_rows @ proj
        lever = skew(arm)
        out = np.empty((self.m, rows, k))
        for start in range(0, self.m, JACOBIAN_BLOCK):
            sl = slice(start, min(start + JACOBIAN_BLOCK, self.m))
            jr = state.param_jacobian(self.q[sl])                                    # (B, 6, K)
            np.matmul(proj[sl], jr[:, :3] - lever[sl] @ jr[:, 3:], out=out[sl])
        return out

    def joint_sensitivity(self, robot: RobotModel) -> np.ndarray:
        """(M, 3, n) derivative of each model spot [mm] with respect to the pose's joint angles [rad],
        at the laser's and planes' starting values: how a joint-angle error (the robot's
        repeatability) moves the spot in the PSD plane."""
        state = self.spot_state() if robot is self.nominal else \
            State(robot=robot, values=starting_values(self.blocks()), want_jacobian=False)
        pts = self._points(state)           # the beam at the laser's starting values (the rig's tilt)
        u, n, nu = pts.u, pts.n, pts.nu
        proj = np.eye(3)[None] - u[:, :, None] * n[:, None, :] / nu[:, None, None]
        spot = pts.c + self.correction
        jq = robot.joint_jacobian(self.q)
        return proj @ (jq[:, :3] - skew(spot - pts.p) @ jq[:, 3:])

    def spot_covariance(self, robot: RobotModel, joint_sigma_rad: float, psd_sigma_mm: float) -> np.ndarray:
        """(M, 2, 2) covariance [mm^2] of each model spot in the plane basis (ea, eb) of its group: the
        joint noise of one approach to the pose through `joint_sensitivity`, plus the PSD's reading
        noise on each axis. Read-only; kept for this robot object (its parameters' bytes compared)
        and the bytes of everything else it depends on (`_starting_geometry`)."""
        def compute():
            s2 = np.einsum("mai,min->man", self.basis, self.joint_sensitivity(robot))
            cov = joint_sigma_rad ** 2 * np.einsum("man,mbn->mab", s2, s2) + psd_sigma_mm ** 2 * np.eye(2)[None]
            cov.setflags(write=False)
            return cov

        key = (id(robot), float(joint_sigma_rad), float(psd_sigma_mm), self._starting_geometry())
        table = np.asarray(robot.vector(), dtype=float).tobytes()
        return lru.kept_for_model(_SPOT_COVARIANCES, robot, key, table, compute, SPOT_COVARIANCE_CACHE_SIZE)

    def _starting_geometry(self) -> tuple:
        """The bytes of what the spots at the blocks' starting values and their plane bases depend on,
        besides the robot: the poses' joints, reading corrections, centres, planes (groups, starting
        normals and tilt axes), the laser's and planes' starting values and the drift's times."""
        arrays = (self.q, self.correction, self.c0, self.group, self.n0, self.ea, self.eb, self.laser.x0,
                  self.plane.x0, self.time_h)
        return (self.drift,) + tuple((a.dtype.str, a.shape, a.tobytes()) for a in arrays)

    def station_covariance(self, noise) -> np.ndarray:
        """(S, 5, 3, 3) covariance [mm^2] of each station point (the mean of its two poses' spots),
        from the nominal robot and the rig's [noise] (see `spot_covariance`), in base-frame axes."""
        c2 = self.spot_covariance(self.nominal, noise.joint_sigma_rad, noise.psd_sigma_mm)
        c3 = np.einsum("mai,mab,mbj->mij", self.basis, c2, self.basis)
        return 0.25 * (c3[self._first] + c3[self._second])

    def beam_nulls(self, nominal: RobotModel) -> list[Null]:
        """What no constraint on beam spots can see: a move of the flange along the beam, a turn
        about it (the last joint's d and theta, the beam lying along the flange z axis)."""
        (shift, shift_what), (turn, turn_what) = nominal.beam_null_names() or ((None, ""), (None, ""))
        if shift is None:
            return []
        return [Null(shift, shift_what, f"a beam (a line) cannot see it, so any {shift} error stays in every flange position"),
                Null(turn, turn_what, "a beam (a line) cannot see it")]

    def plane_columns(self, d_rows: np.ndarray, row_group: np.ndarray) -> np.ndarray:
        """(R, 3) derivatives w.r.t. each row's own plane -> (R, 3 * n_groups) block Jacobian."""
        return self.plane_scatter(row_group)(d_rows)

    def plane_scatter(self, row_group: np.ndarray) -> GroupColumns:
        """`plane_columns` for rows of fixed plane groups, its positions computed once."""
        return GroupColumns(row_group, 3, self.n_groups)

    def station_points(self, state: State):
        """Per set and station, the mean of the two poses' spots: X (S, 5, 3), dX/drobot (S, 5, 3, K),
        dX/dlaser (S, 5, 3, L), dX/dplane (S, 5, 3, 3) (w.r.t. the set's own plane group), and the
        set's fixed measuring normal (S, 3)."""
        x, dx, (k, l), normal = self.station_derivatives(state)
        if dx is None:
            return x, None, None, None, normal
        return x, dx[..., :k], dx[..., k:k + l], dx[..., k + l:], normal

    def station_derivatives(self, state: State):
        """`station_points` with the three derivatives side by side: X (S, 5, 3), dX/d(robot, laser,
        plane) (S, 5, 3, K + L + 3) or None, the sizes (K, L), and the measuring normal (S, 3)."""
        c, d_r, d_l, d_p, _ = self.evaluate(state)
        first, second = self._first, self._second
        x = 0.5 * (c[first] + c[second])
        # angles are measured about the group's fixed starting normal: the points lie in the current
        # plane, tilted from it by ~1e-3 rad at most, which changes an angle only to second order,
        # and keeps the Jacobian exact (no derivative through the measuring normal)
        normal = self.set_normals
        if d_r is None:
            return x, None, (0, 0), normal
        k, l = d_r.shape[2], d_l.shape[2]
        dx = np.empty(x.shape + (k + l + 3,))
        for d, cols in ((d_r, slice(0, k)), (d_l, slice(k, k + l)), (d_p, slice(k + l, None))):
            np.add(d[first], d[second], out=dx[..., cols])     # no joined (M, 3, K + L + 3) copy first
        dx *= 0.5
        return x, dx, (k, l), normal

    def spot_state(self) -> State:
        """The nominal robot with every block at its starting value, spots only (no Jacobian): one
        state, kept, so that the weights of the constraints on these spots evaluate them once."""
        if self._spot_state is None:
            self._spot_state = State(robot=self.nominal, values=starting_values(self.blocks()), want_jacobian=False)
        return self._spot_state

    def set_groups(self) -> np.ndarray:
        """Plane group of each set (S,)."""
        return self.group[self.index[:, 0, 0]]

