"""A simulated laser tracker (Leica AT960) measuring a reflector on the flange at spread configurations.

The tracker sees the realised reflector position (recorded joints + the robot's repeatability noise;
the reflector at the world's ``tracker_tool_mm`` in the flange frame, default the flange origin)
with isotropic Gaussian noise of sigma = (a + b * distance) / 2 per axis, where a + b * distance is
the AT960's maximum permissible error (15 um + 6 um/m), read as 2 sigma. The tracker frame is the
robot base frame unless ``tracker_frame`` (the tracker's pose in the base frame, 4x4) is given.
"""
from __future__ import annotations

import numpy as np

from ..measurements import TrackerPoints
from ..model import RobotModel
from .world import NoiseSettings, World


def sample_configurations(nominal: RobotModel, n_points: int, rng: np.random.Generator, *,
                          min_height_mm: float = 50.0, min_radius_mm: float = 200.0) -> np.ndarray:
    """Joint vectors (n_points, n) [rad] spread over the reachable workspace in front of the robot.

    Joints are drawn uniformly over the middle 60 % of each (finite) limit range, capped at
    +-120 deg, and kept where the flange is above ``min_height_mm`` and at least ``min_radius_mm``
    from the base axis (clear of the robot's own body)."""
    lim = nominal.finite_limits()
    mid, half = lim.mean(axis=1), 0.3 * (lim[:, 1] - lim[:, 0])
    half = np.minimum(half, np.radians(120.0))
    lo, hi = mid - half, mid + half
    out = np.zeros((0, nominal.n_joints))
    for _ in range(200):
        q = rng.uniform(lo, hi, size=(4 * n_points + 16, nominal.n_joints))
        p = nominal.fk(q)[:, :3, 3]
        ok = (p[:, 2] > min_height_mm) & (np.hypot(p[:, 0], p[:, 1]) > min_radius_mm)
        out = np.concatenate((out, q[ok]))
        if out.shape[0] >= n_points:
            return out[:n_points]
    raise RuntimeError("could not find reachable tracker configurations")  # pragma: no cover


def tracker_sigma_mm(noise: NoiseSettings, p: np.ndarray) -> np.ndarray:
    """Per-axis standard deviation [mm] of a tracker reading of points p (M, 3) [mm]:
    (a + b * distance from the tracker [m]) / 2, the AT960's MPE read as 2 sigma."""
    a, b = noise.tracker_mpe_mm
    dist_m = np.linalg.norm(p - np.asarray(noise.tracker_position_mm), axis=1) / 1000.0
    return 0.5 * (a + b * dist_m)


def measure(world: World, q: np.ndarray, rng: np.random.Generator,
            tracker_frame: np.ndarray | None = None) -> TrackerPoints:
    """Tracker readings of the reflector position for recorded joints q (M, n) [rad]."""
    eps = world.noise.joint_rad * rng.standard_normal(q.shape)
    frames = world.robot.fk(q + eps)
    p = frames[:, :3, 3] + frames[:, :3, :3] @ world.tracker_tool_mm
    sigma = tracker_sigma_mm(world.noise, p)
    p = p + sigma[:, None] * rng.standard_normal(p.shape)
    if tracker_frame is not None:
        inv = np.linalg.inv(tracker_frame)
        p = p @ inv[:3, :3].T + inv[:3, 3]
    return TrackerPoints(q=q.copy(), xyz=p)


def simulate_tracker(world: World, nominal: RobotModel, n_points: int, seed: int, stream: int,
                     tracker_frame: np.ndarray | None = None) -> TrackerPoints:
    """Configurations and readings from their own seeded stream (``stream`` separates files)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 3, stream]))
    q = sample_configurations(nominal, n_points, rng)
    return measure(world, q, rng, tracker_frame)
