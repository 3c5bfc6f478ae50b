"""The geometric radius constraint |X_k - X_O| = R, k = A..D (the paper's comparison method, IV-C).

X are the station points (mean of the two poses' model spots, see spots.py); R is the plate radius
(block ``radius``, fixed to the rig's value by default: the known length that fixes the scale).
"""
from __future__ import annotations

import numpy as np

from ..rig import Rig
from .base import ROBOT, Block, State
from .pec import apply_set_whitener, set_whitener
from .spots import LASER, PLANE, BeamSpots

RADIUS = "radius"


class RadiusDistances:
    """Four distance residuals per set [mm], whitened per set (they share O; see pec.set_whitener)
    with the station points' noise from the rig's [noise] table."""

    name = "radius"
    unit = "mm"

    def __init__(self, spots: BeamSpots, rig: Rig, *, radius_free: bool = False):
        self.spots, self.rig = spots, rig
        self.radius_free = radius_free
        self.n_sets = spots.index.shape[0]
        x = spots.station_points(spots.starting_state())[0]
        d = x[:, 1:] - x[:, :1]
        unit = d / np.linalg.norm(d, axis=2, keepdims=True)
        self.whitener = set_whitener(unit, None, spots.station_covariance(rig.noise))

    def whiten(self, rows: np.ndarray) -> np.ndarray:
        return apply_set_whitener(self.whitener, rows)

    def blocks(self) -> list[Block]:
        radius = Block(RADIUS, ["radius"], np.array([self.rig.radius_mm]), ["mm"], np.array([self.radius_free]),
                       np.array([0.01]), "plate radius R (fixes the scale)")
        return self.spots.blocks() + [radius]

    def sigma(self) -> np.ndarray:
        return np.ones(4 * self.n_sets)

    def evaluate(self, state: State):
        x, dxr, dxl, dxp, _ = self.spots.station_points(state)
        s = x.shape[0]
        d = x[:, 1:] - x[:, :1]
        dist = np.linalg.norm(d, axis=2)
        r = (dist - state.values[RADIUS][0]).reshape(-1)
        if not state.want_jacobian:
            return r, {}
        unit = d / dist[..., None]

        def chain(dx):
            return np.einsum("ski,skic->skc", unit, dx[:, 1:] - dx[:, :1]).reshape(4 * s, -1)

        jac = {ROBOT: chain(dxr), LASER: chain(dxl),
               PLANE: self.spots.plane_columns(chain(dxp), np.repeat(self.spots.set_groups(), 4)),
               RADIUS: -np.ones((4 * s, 1))}
        return r, jac

