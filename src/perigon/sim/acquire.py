"""The acquisition procedure of paper section III, run against a simulated true world.

For each set and station (O, then A, B, C, D as the table turns) the controller (perigon.controller,
shared with the device procedure and the planner), which knows only the nominal robot and rig:

1. commands the pose of the plan: beam along the target direction (vertical incidence unless the
   plan tilts it) through the nominal PSD centre at stand-off s1, turned by the planned roll;
2. reads the PSD and servos the robot in small corrective moves computed with the nominal model
   (a lateral move of the flange by minus the reading, orientation held) until the spot is centred
   to ``tol_mm`` (1 um, as the data-processing module does); records joints and reading: pose 1;
3. moves along the (nominal) beam axis to stand-off s2, re-centres, records: pose 2.

A spot outside the aperture, an unreachable pose or a servo that does not converge raises
AcquisitionError naming the set and station: never a silent row.

All targets are processed as one NumPy batch (the poses are independent given the pre-drawn noise,
so the batch gives exactly what a pose-by-pose run with the same draws gives).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from ..controller import (ServoSettings, commanded_joints, joint_hints, move_along_beam, nominal_targets,
                          outside_aperture, pose_one_starts, servo_failed, servo_step, unreachable,
                          wrist_flipped)
from ..errors import AcquisitionError
from ..measurements import Measurements
from ..model import RobotModel
from ..plan import Plan
from ..rig import STATIONS, Rig
from .world import World

POSE_DURATION_S = 15.0   # simulated time per recorded pose (move, servo, settle), for drift and time_s


def _streams(seed: int, n_sets: int, n_joints: int, max_iter: int):
    """Pre-drawn noise, indexed by (set, station, pose[, iteration]); independent of batching."""
    ss = np.random.SeedSequence([seed, 2])
    g_joint, g_psd, g_table = (np.random.default_rng(s) for s in ss.spawn(3))
    joint = g_joint.standard_normal((n_sets, 5, 2, n_joints))
    psd = g_psd.standard_normal((n_sets, 5, 2, max_iter + 1, 2))
    table = g_table.standard_normal((n_sets, 5))
    return joint, psd, table


def _servo(world: World, nominal: RobotModel, rig: Rig, q_cmd, eps, placement, station, repeat,
           time_s, psd_noise, labels, settings: ServoSettings, pose: int, axes):
    """Centre the spot on every PSD at once (``axes``: the nominal (u, v) axes (P, 2, 3) of each PSD,
    `Rig.psd_uv_axes`); returns recorded joints, readings and iteration counts."""
    q_cmd = q_cmd.copy()
    n_p = q_cmd.shape[0]
    eu, ev = axes[:, 0], axes[:, 1]
    frames = world.psd_frame(placement, station, repeat)     # the true PSDs stay where they are
    active = np.ones(n_p, dtype=bool)
    reading = np.zeros((n_p, 2))
    iters = np.zeros(n_p, dtype=int)
    half = rig.half_aperture_mm()
    for it in range(settings.max_iter + 1):
        idx = np.flatnonzero(active)
        uv = world.read_psd_frames(q_cmd[idx] + eps[idx], [f[idx] for f in frames], time_s[idx],
                                   world.noise.psd_mm * psd_noise[idx, it])
        off = np.abs(uv).max(axis=1) > half
        if off.any():
            i = idx[np.flatnonzero(off)[0]]
            raise AcquisitionError(f"{labels[i]}, pose {pose}: {outside_aperture(uv[np.flatnonzero(off)[0]], rig)}")
        reading[idx] = uv
        done = np.hypot(uv[:, 0], uv[:, 1]) <= settings.tol_mm
        iters[idx] = it
        active[idx[done]] = False
        idx = idx[~done]
        if idx.size == 0:
            return q_cmd, reading, iters
        if it == settings.max_iter:
            break
        q_cmd[idx] = servo_step(nominal, q_cmd[idx], reading[idx], eu[idx], ev[idx])
    i = int(np.flatnonzero(active)[0])
    raise AcquisitionError(f"{labels[i]}, pose {pose}: {servo_failed(settings, reading[i])}")


def acquire(world: World, nominal: RobotModel, plan: Plan, *, seed: int = 0,
            servo: ServoSettings = ServoSettings(),
            progress: Callable[[int, int], None] | None = None, chunk_sets: int = 10) -> Measurements:
    """Run the procedure for every set of ``plan``; returns the recorded measurements.

    ``progress(done_sets, total_sets)`` is called after each chunk of ``chunk_sets`` sets.
    """
    rig = world.rig
    n_sets, n = plan.n_sets, nominal.n_joints
    j_noise, p_noise, t_noise = _streams(seed, n_sets, n, servo.max_iter)
    targets, moves, _, stations, placements = nominal_targets(nominal, rig, plan)
    flipped = wrist_flipped(plan)
    hints, has_hint = joint_hints(plan, n)
    flipped &= ~has_hint          # a hint already says which configuration to take
    if flipped.any() and nominal.n_joints != 6:
        raise AcquisitionError("the plan asks for a flipped wrist, defined for 6-axis arms only")
    labels = [f"set {i // 5 + 1}, station {STATIONS[stations[i]]}" for i in range(5 * n_sets)]
    starts, first = pose_one_starts(nominal, targets, hints, has_hint, seed)
    if not first.success.all():
        raise unreachable(labels[0], "the first pose", nominal, first.position_error_mm[0])
    out_q = np.zeros((n_sets, 5, 2, n))
    out_uv = np.zeros((n_sets, 5, 2, 2))
    sigma_q = world.noise.joint_rad
    repeat_all = world.noise.indexing_repeat_rad * t_noise
    for start in range(0, n_sets, chunk_sets):
        stop = min(n_sets, start + chunk_sets)
        sl = slice(5 * start, 5 * stop)
        lab = labels[sl]
        st, pl = stations[sl], placements[sl]
        rep = repeat_all[start:stop].reshape(-1)
        seq = np.arange(5 * start, 5 * stop)
        axes = rig.psd_uv_axes(pl, st)
        for pose in (1, 2):
            if pose == 1:
                q_cmd, ok, err = commanded_joints(nominal, targets[sl], starts[sl], flipped[sl], seed=seed)
                if not ok.all():
                    i = int(np.flatnonzero(~ok)[0])
                    what = "the commanded pose" + (" with the flipped wrist" if flipped[sl][i] else "")
                    raise unreachable(lab[i], what, nominal, err[i])
            else:
                res = move_along_beam(nominal, rig, q_cmd, moves[sl], seed=seed)
                if not res.success.all():
                    i = int(np.flatnonzero(~res.success)[0])
                    raise unreachable(f"{lab[i]}, pose 2", "the move along the beam", nominal,
                                      res.position_error_mm[i])
                q_cmd = res.q
            eps = sigma_q * j_noise[start:stop, :, pose - 1].reshape(-1, n)
            noise = p_noise[start:stop, :, pose - 1].reshape(-1, servo.max_iter + 1, 2)
            time_s = (2 * seq + (pose - 1)) * POSE_DURATION_S
            q_rec, uv, _ = _servo(world, nominal, rig, q_cmd, eps, pl, st, rep, time_s, noise, lab,
                                  servo, pose, axes)
            if not nominal.within_limits(q_rec).all():
                i = int(np.flatnonzero(~nominal.within_limits(q_rec))[0])
                raise AcquisitionError(f"{lab[i]}, pose {pose}: the servo drove a joint beyond its limits")
            out_q[start:stop, :, pose - 1] = q_rec.reshape(stop - start, 5, n)
            out_uv[start:stop, :, pose - 1] = uv.reshape(stop - start, 5, 2)
            q_cmd = q_rec
        if progress is not None:
            progress(stop, n_sets)
    set_ids = np.repeat(np.arange(1, n_sets + 1), 10)
    sta = np.tile(np.repeat(np.arange(5), 2), n_sets)
    pose_ids = np.tile([1, 2], 5 * n_sets)
    place = np.repeat(placements, 2)
    # stations of each set are stored in plan order; rows are written O, A, B, C, D by station index
    order_station = stations.reshape(n_sets, 5)
    q_rows = np.zeros((n_sets, 5, 2, n))
    uv_rows = np.zeros((n_sets, 5, 2, 2))
    rows = (np.arange(n_sets)[:, None], order_station)      # set s, its k-th target's station
    q_rows[rows] = out_q
    uv_rows[rows] = out_uv
    times = np.zeros((n_sets, 5, 2))
    seq_all = np.arange(5 * n_sets).reshape(n_sets, 5)
    times[rows + (0,)] = 2 * seq_all * POSE_DURATION_S
    times[rows + (1,)] = (2 * seq_all + 1) * POSE_DURATION_S
    return Measurements(set=set_ids, station=sta, pose=pose_ids, q=q_rows.reshape(-1, n),
                        uv=uv_rows.reshape(-1, 2), placement=place, time_s=times.reshape(-1))
