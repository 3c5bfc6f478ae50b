"""The geometric radius constraint |X_k - X_O| = R, k = A..D (the paper's comparison method, IV-C).

X are the station points (mean of the two poses' model spots, see spots.py); R is the plate radius
(block ``radius``, fixed to the rig's value by default: the known length that fixes the scale).
"""
from __future__ import annotations

import numpy as np

from ..rig import Rig
from ..transforms import norm
from .base import ROBOT, Block, Method, Option, State, relative_nulls
from .pec import apply_set_whitener, set_whitener
from .spots import BeamSpots

RADIUS = "radius"


def radius_block(rig: Rig, free: bool) -> Block:
    """The plate radius R [mm] (fixed by default: the known length that fixes the scale)."""
    return Block(RADIUS, ["radius"], np.array([rig.radius_mm]), ["mm"], np.array([free]), np.array([0.01]),
                 "plate radius R (fixes the scale)")


class RadiusDistances:
    """Four distance residuals per set [mm], whitened per set (they share O; see pec.set_whitener)
    with the station points' noise from the rig's [noise] table."""

    kind = "radius"
    unit = "mm"

    def __init__(self, spots: BeamSpots, rig: Rig, *, radius_free: bool = False):
        if spots.robot_rows is not None:
            raise ValueError("these spots give in-plane rows only (a table geometry uses them)")
        self.spots, self.rig = spots, rig
        self.radius_free = radius_free
        self.radius = radius_block(rig, radius_free)
        self.n_sets = spots.index.shape[0]
        x = spots.station_points(spots.spot_state())[0]
        self.plane_columns = spots.plane_scatter(np.repeat(spots.set_groups(), 4))   # each row's plane
        d = x[:, 1:] - x[:, :1]
        unit = d / np.linalg.norm(d, axis=2, keepdims=True)
        self.whitener = set_whitener(unit, None, spots.station_covariance(rig.noise))

    def whiten(self, rows: np.ndarray) -> np.ndarray:
        return apply_set_whitener(self.whitener, rows)

    def blocks(self) -> list[Block]:
        return self.spots.blocks() + [self.radius]

    def nulls(self, nominal) -> list:
        return self.spots.beam_nulls(nominal) + relative_nulls(nominal=nominal, why="no constraint between measured points can see it")

    def sigma(self) -> np.ndarray:
        return np.ones(4 * self.n_sets)

    def evaluate(self, state: State):
        x, dx, (k, l), _ = self.spots.station_derivatives(state)
        s = x.shape[0]
        d = x[:, 1:] - x[:, :1]
        dist = norm(d)
        r = (dist - state.values[self.radius][0]).reshape(-1)
        if not state.want_jacobian:
            return r, {}
        unit = d / dist[..., None]
        # the chain rule through the unit vectors, robot, laser and plane columns side by side
        dr = np.einsum("ski,skic->skc", unit, dx[:, 1:] - dx[:, :1]).reshape(4 * s, -1)
        jac = {ROBOT: dr[:, :k], self.spots.laser: dr[:, k:k + l],
               self.spots.plane: self.plane_columns(dr[:, k + l:]),
               self.radius: -np.ones((4 * s, 1))}
        return r, jac



# ---------------------------------------------------------------------- the method

FREE_RADIUS = Option("--free-radius", "free_radius", "flag",
                     "Estimate the plate radius R too (loses the scale: nothing else fixes it).", False)


def _load(paths, robot, options):
    from ..session import load_psd_folder

    return load_psd_folder(paths, robot, options, method="radius")


def build(session, options) -> list:
    """radius: |X_k - X_O| = R on the plate plane of each placement; the laser mounting free unless fixed."""
    spots = BeamSpots(session.measurements, session.rig, session.nominal, plane_mode="placement",
                      laser_free="laser" not in options["fixed"], plane_free=False)
    return [RadiusDistances(spots, session.rig, radius_free=bool(options["free_radius"]))]


METHOD = Method("radius", "the geometric radius constraint (the paper's comparison method, IV-C)",
                "a session folder (measurements.csv, rig.toml)", _load, build, options=(FREE_RADIUS,),
                fixable=("laser",))
