"""The PEC angle constraint, consistent form (paper eqs. 5-9, read as exact angles).

For every set, with the station points X_O, X_A..X_D (the mean of the two poses' model spots,
see spots.py), the four angles AOB, BOC, COD, DOA are measured exactly in the PSD plane,
theta = atan2(m . (a x b), a . b) with a, b the in-plane parts of X_k - X_O, X_l - X_O and m the
plane normal, instead of through the printed arctan formula (eq. 6 holds only for a right angle).
The residual of each interval is its angle deviation mu (eq. 7) less the table's indexing error:

    r = theta_kl - (phi_l - phi_k) - eps_kl

where phi are the nominal table angles and eps the interval errors (block ``indexing``: eps_AB,
eps_BC, eps_CD free or fixed, eps_DA = -(eps_AB + eps_BC + eps_CD), the perigon closure). The paper
takes every interval as exact (eps = 0, fixed): that is ``pec``. The Jacobian is the chain rule of
theta through the spot Jacobians: this is eq. (9), G = d r / d delta, H = r, done consistently.
A residual built only from the sum of the four angles would be empty (eq. 8: they always sum to
360 deg); the four rows per set carry the information.
"""
from __future__ import annotations

import math

import numpy as np

from ..rig import Rig
from ..transforms import cross
from .base import ROBOT, Block, Method, State, kept_per_state, relative_nulls
from .spots import BeamSpots

INDEXING = "indexing"
INTERVALS = ("AB", "BC", "CD", "DA")


def indexing_block(free: bool) -> Block:
    return Block(INDEXING, ["eps_AB", "eps_BC", "eps_CD"], np.zeros(3), ["rad"] * 3, np.full(3, free),
                 np.full(3, 1e-4), "rotary-table indexing interval errors; eps_DA = -(eps_AB + eps_BC + eps_CD)")


def indexing_errors(values: np.ndarray) -> np.ndarray:
    """The four interval errors (AB, BC, CD, DA) [rad] from the block's three free values."""
    return np.concatenate((values, [-values.sum()]))


K_FROM = np.array([1, 2, 3, 4])
K_TO = np.array([2, 3, 4, 1])
#: the stations at the ends of the four angles' legs: the from-stations, then the to-stations
_LEGS = np.concatenate((K_FROM, K_TO))


def set_whitener(grad_from: np.ndarray, grad_to: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(S, 4, 4) whitening matrices of a set's four rows, each a function of two station points and
    of O: r_j = f(X_O, X_from(j), X_to(j)) with gradients ``grad_from`` (S, 4, 3) with respect to
    X_from and ``grad_to`` (S, 4, 3) with respect to X_to (then -(sum) for X_O, or only ``grad_from``
    when ``grad_to`` is None), and the station points' covariances ``cov`` (S, 5, 3, 3). The rows
    share O (and each station point appears in two angles), so they are correlated: the whitening
    counts each measurement once."""
    s = grad_from.shape[0]
    g = np.zeros((s, 4, 5, 3))
    rows = np.arange(4)
    g[:, rows, K_FROM] = grad_from
    if grad_to is not None:
        g[:, rows, K_TO] += grad_to
        g[:, :, 0] = -(grad_from + grad_to)
    else:
        g[:, :, 0] = -grad_from
    row_cov = np.einsum("sikx,skxy,sjky->sij", g, cov, g)
    # the four angles of a set always sum to 360 deg (eq. 8): their covariance has rank 3, and the
    # direction of the sum carries neither noise nor information; it gets a zero row
    val, vec = np.linalg.eigh(row_cov)
    keep = val > 1e-9 * val.max(axis=1, keepdims=True)
    inv_sqrt = np.where(keep, 1.0 / np.sqrt(np.where(keep, val, 1.0)), 0.0)
    return np.einsum("sk,sik->ski", inv_sqrt, vec)


def apply_set_whitener(whitener: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Rows (4S,) or (4S, k) times each set's (4, 4) whitener."""
    shaped = rows.reshape((whitener.shape[0], 4) + rows.shape[1:])
    return np.einsum("sab,sb...->sa...", whitener, shaped).reshape(rows.shape)


class PecAngles:
    """Four exact angle residuals per set [rad], whitened per set (see `set_whitener`) with the
    station points' noise from the rig's [noise] table."""

    kind = "pec"
    unit = "rad"
    scale_why = "angle-only constraints cannot see it; a known length (the plate radius R) fixes it"

    def __init__(self, spots: BeamSpots, rig: Rig, *, indexing_free: bool = False):
        if spots.robot_rows is not None:
            raise ValueError("these spots give in-plane rows only (a table geometry uses them)")
        self.spots, self.rig = spots, rig
        self.indexing_free = indexing_free
        phi = np.asarray(rig.angles)
        self.nominal_intervals = np.array([phi[1] - phi[0], phi[2] - phi[1], phi[3] - phi[2],
                                           2 * math.pi + phi[0] - phi[3]])
        self.n_sets = spots.index.shape[0]
        self.indexing = indexing_block(indexing_free)
        _, ga, gb, _ = self._angles(spots.spot_state(), gradients=True)
        self.plane_columns = spots.plane_scatter(np.repeat(spots.set_groups(), 4))   # each row's plane
        #: (4S, 3) d r / d (eps_AB, eps_BC, eps_CD) of every row (constant, read-only)
        self.indexing_rows = np.tile(np.vstack((-np.eye(3), np.ones((1, 3)))), (self.n_sets, 1))
        self.indexing_rows.setflags(write=False)
        self.whitener = set_whitener(ga, gb, spots.station_covariance(rig.noise))

    def blocks(self) -> list[Block]:
        return self.spots.blocks() + [self.indexing]

    def nulls(self, nominal) -> list:
        return self.spots.beam_nulls(nominal) + relative_nulls(nominal=nominal, why="no constraint between measured points can see it")

    def sigma(self) -> np.ndarray:
        return np.ones(4 * self.n_sets)

    def whiten(self, rows: np.ndarray) -> np.ndarray:
        return apply_set_whitener(self.whitener, rows)

    def _angles(self, state: State, gradients: bool):
        """theta (S, 4), d theta / d X_from and d X_to (S, 4, 3) each (None without ``gradients``), and
        the station points' data (`BeamSpots.station_derivatives`). The angles and in-plane legs are
        kept in the state's cache (a Jacobian asked for where the residuals were just evaluated
        starts from them)."""
        pts = self.spots.station_derivatives(state)
        theta, legs, m = self._legs(state, pts)
        if not gradients:
            return theta, None, None, pts
        g = cross(m[:, None, :], legs) / np.einsum("ski,ski->sk", legs, legs)[..., None]
        return theta, -g[:, :4], g[:, 4:], pts

    @kept_per_state("pec angles")
    def _legs(self, state: State, pts) -> tuple:
        """theta (S, 4), the in-plane legs X_from - X_O, X_to - X_O (S, 8, 3) and the measuring
        normals (S, 3), from the station points ``pts`` (`BeamSpots.station_derivatives`) of this state."""
        x, m = pts[0], pts[3]
        legs = x[:, _LEGS] - x[:, :1]                  # (S, 8, 3): X_from - X_O, then X_to - X_O
        legs -= np.einsum("ski,si->sk", legs, m)[..., None] * m[:, None, :]    # in-plane parts
        a_p, b_p = legs[:, :4], legs[:, 4:]
        theta = np.arctan2(np.einsum("ski,si->sk", cross(a_p, b_p), m), np.einsum("ski,ski->sk", a_p, b_p))
        return theta, legs, m

    def evaluate(self, state: State):
        theta, ga, gb, (x, dx, (k, l), _) = self._angles(state, state.want_jacobian)
        s = x.shape[0]
        k_from, k_to = K_FROM, K_TO
        eps = indexing_errors(state.values[self.indexing])
        r = (theta - self.nominal_intervals[None] - eps[None]).reshape(-1)
        if not state.want_jacobian:
            return r, {}

        # the chain rule through the station points, robot, laser and plane columns side by side
        d_a = dx[:, k_from] - dx[:, :1]
        d_b = dx[:, k_to] - dx[:, :1]
        d = (np.einsum("ski,skic->skc", ga, d_a) + np.einsum("ski,skic->skc", gb, d_b)).reshape(4 * s, -1)
        jac = {ROBOT: d[:, :k], self.spots.laser: d[:, k:k + l],
               self.spots.plane: self.plane_columns(d[:, k + l:])}
        jac[self.indexing] = self.indexing_rows
        return r, jac


# ---------------------------------------------------------------------- the method


def _load(paths, robot, options):
    from ..session import load_psd_folder

    return load_psd_folder(paths, robot, options, method="pec")


def build(session, options) -> list:
    """pec: the exact angles on the plate plane of each placement (normal = the rig's table axis),
    every interval taken as 90 deg (a perfect table, as the paper does); the laser mounting free
    unless fixed (where beams are tilted and rolled the data see it; elsewhere the selection leaves
    it at its rig value)."""
    spots = BeamSpots(session.measurements, session.rig, session.nominal, plane_mode="placement",
                      laser_free="laser" not in options["fixed"], plane_free=False)
    return [PecAngles(spots, session.rig, indexing_free=False)]


METHOD = Method("pec", "the paper's method, exact angles (eqs. 5-9 read consistently), a perfect table",
                "a session folder (measurements.csv, rig.toml)", _load, build, fixable=("laser",))
