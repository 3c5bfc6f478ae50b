"""The acquisition procedure of paper section III, run against a simulated true world.

For each set and station (O, then A, B, C, D as the table turns) the "controller", which knows only
the nominal robot and rig:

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

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import AcquisitionError, InputError
from ..kinematics import frame_from_z
from ..measurements import Measurements
from ..model import RobotModel
from ..plan import Plan, beam_directions
from ..rig import STATIONS, Rig, laser_direction_local, laser_mount_rotation
from .world import World

POSE_DURATION_S = 15.0   # simulated time per recorded pose (move, servo, settle), for drift and time_s


@dataclass(frozen=True)
class ServoSettings:
    tol_mm: float = 1e-3
    max_iter: int = 30


def _streams(seed: int, n_sets: int, n_joints: int, max_iter: int):
    """Pre-drawn noise, indexed by (set, station, pose[, iteration]); independent of batching."""
    ss = np.random.SeedSequence([seed, 2])
    g_joint, g_psd, g_table = (np.random.default_rng(s) for s in ss.spawn(3))
    joint = g_joint.standard_normal((n_sets, 5, 2, n_joints))
    psd = g_psd.standard_normal((n_sets, 5, 2, max_iter + 1, 2))
    table = g_table.standard_normal((n_sets, 5))
    return joint, psd, table


def nominal_targets(nominal: RobotModel, rig: Rig, plan: Plan):
    """Flange target poses (S*5, 4, 4) for pose 1 and the pose-2 moves (S*5,) [mm], and beam directions."""
    mount = laser_mount_rotation(rig.laser_tilt)
    local_o = np.array([rig.laser_offset_mm[0], rig.laser_offset_mm[1], 0.0])
    poses, moves, dirs, stations, placements = [], [], [], [], []
    for ps in plan.sets:
        w = beam_directions(rig, ps)
        e1 = rig.placements[ps.placement].e1
        rolls = np.array([t.roll for t in ps.targets])
        r_beam = frame_from_z(w, rolls, x_ref=e1)
        r_flange = r_beam @ mount.T
        for k, t in enumerate(ps.targets):
            point = rig.station_point(ps.placement, t.station)
            origin = point - t.standoffs[0] * w[k]
            tf = np.eye(4)
            tf[:3, :3] = r_flange[k]
            tf[:3, 3] = origin - r_flange[k] @ local_o
            poses.append(tf)
            moves.append(t.standoffs[1] - t.standoffs[0])
            dirs.append(w[k])
            stations.append(STATIONS.index(t.station))
            placements.append(ps.placement)
    return (np.array(poses), np.array(moves), np.array(dirs), np.array(stations), np.array(placements))


def joint_hints(plan: Plan, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """(S*5, n) starting joints from the plan's q_hint_deg and (S*5,) whether each target has one."""
    hints = np.zeros((sum(len(ps.targets) for ps in plan.sets), n_joints))
    has = np.zeros(hints.shape[0], dtype=bool)
    i = 0
    for ps in plan.sets:
        for t in ps.targets:
            if t.q_hint is not None:
                if len(t.q_hint) != n_joints:
                    raise InputError(f"plan: set {i // 5 + 1}, station {t.station}: q_hint_deg has "
                                     f"{len(t.q_hint)} joint angles, the robot has {n_joints} joints")
                hints[i] = t.q_hint
                has[i] = True
            i += 1
    return hints, has


def wrist_flipped(plan: Plan) -> np.ndarray:
    """(S*5,) True where the plan asks for the flipped wrist configuration."""
    return np.array([t.wrist == "flipped" for ps in plan.sets for t in ps.targets])


def flip_wrist_seed(nominal: RobotModel, q: np.ndarray) -> np.ndarray:
    """Starting joints for the other wrist configuration of a spherical wrist: with e_j = q_j + theta_j,
    (e4, e5, e6) -> (e4 + pi, -e5, e6 + pi), wrapped into the joint limits where a turn allows."""
    out = q.copy()
    t = nominal.params[:, 3]
    out[:, 3] = q[:, 3] + math.pi
    out[:, 4] = -(q[:, 4] + t[4]) - t[4]
    out[:, 5] = q[:, 5] + math.pi
    lim = nominal.limits
    for j in (3, 4, 5):
        for _ in range(2):
            out[:, j] = np.where(out[:, j] > lim[j, 1], out[:, j] - 2 * math.pi, out[:, j])
            out[:, j] = np.where(out[:, j] < lim[j, 0], out[:, j] + 2 * math.pi, out[:, j])
    return out


def _home(nominal: RobotModel) -> np.ndarray:
    lim = nominal.finite_limits()
    return np.clip(np.zeros(nominal.n_joints), lim[:, 0], lim[:, 1])


def pose_one_starts(nominal: RobotModel, targets: np.ndarray, hints: np.ndarray, has_hint: np.ndarray,
                    seed: int = 0):
    """IK starts (T, n) [rad] of the pose-1 targets, as the controller takes them: a target's joint hint
    where the plan gives one, else the IK solution of the plan's first pose from the controller's
    home (the zero joint vector clipped into the limits). Returns (starts, the first pose's IKResult)."""
    first = nominal.ik(targets[:1], _home(nominal), seed=seed, restarts=6)
    return np.where(has_hint[:, None], hints, first.q[0]), first


def commanded_joints(nominal: RobotModel, targets: np.ndarray, q_start: np.ndarray, flipped: np.ndarray, *,
                     seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose-1 joints the controller commands (nominal IK from ``q_start``; the other wrist
    configuration where ``flipped``). Returns (q, ok, residual_mm); shared by the acquisition and
    the planner so that a plan is judged with the joints the robot will take."""
    res = nominal.ik(targets, q_start, seed=seed, restarts=6)
    q, ok, err = res.q.copy(), res.success.copy(), res.position_error_mm.copy()
    if flipped.any():
        again = nominal.ik(targets[flipped], flip_wrist_seed(nominal, q[flipped]), seed=seed, restarts=0)
        q[flipped] = again.q
        really = np.cos(again.q[:, 3] - res.q[flipped][:, 3]) < -0.5
        ok[flipped] = again.success & really
        err[flipped] = again.position_error_mm
    return q, ok, err


def move_along_beam(nominal: RobotModel, rig: Rig, q1: np.ndarray, moves: np.ndarray, *, seed: int = 0):
    """Pose-2 joints: the nominal flange moved back along the nominal beam by ``moves`` [mm]."""
    t_nom = nominal.fk(q1)
    beam = t_nom[:, :3, :3] @ laser_direction_local(rig.laser_tilt)
    tgt = t_nom.copy()
    tgt[:, :3, 3] -= moves[:, None] * beam
    return nominal.ik(tgt, q1, seed=seed, restarts=6)


def _ik_or_fail(nominal: RobotModel, targets, q0, labels, what: str, seed: int) -> np.ndarray:
    res = nominal.ik(targets, q0, seed=seed, restarts=6)
    if not res.success.all():
        i = int(np.flatnonzero(~res.success)[0])
        raise AcquisitionError(f"{labels[i]}: {what} is unreachable for {nominal.name} within its joint "
                               f"limits (IK residual {res.position_error_mm[i]:.3g} mm)")
    return res.q


def _servo(world: World, nominal: RobotModel, rig: Rig, q_cmd, eps, placement, station, repeat,
           time_s, psd_noise, labels, settings: ServoSettings, pose: int):
    """Centre the spot on every PSD at once; returns recorded joints, readings and iteration counts."""
    q_cmd = q_cmd.copy()
    n_p = q_cmd.shape[0]
    axes = [rig.psd_axes(int(pl), STATIONS[int(st)]) for pl, st in zip(placement, station)]
    eu = np.array([a[0] for a in axes])
    ev = np.array([a[1] for a in axes])
    active = np.ones(n_p, dtype=bool)
    reading = np.zeros((n_p, 2))
    iters = np.zeros(n_p, dtype=int)
    half = rig.half_aperture_mm()
    for it in range(settings.max_iter + 1):
        idx = np.flatnonzero(active)
        uv = world.read_psd(q_cmd[idx] + eps[idx], placement[idx], station[idx], repeat[idx], time_s[idx],
                            world.noise.psd_mm * psd_noise[idx, it])
        off = np.abs(uv).max(axis=1) > half
        if off.any():
            i = idx[np.flatnonzero(off)[0]]
            raise AcquisitionError(f"{labels[i]}, pose {pose}: the spot is outside the PSD aperture "
                                   f"(reading {uv[np.flatnonzero(off)[0]].round(3).tolist()} mm, "
                                   f"aperture {rig.psd_aperture_mm:g} mm)")
        reading[idx] = uv
        done = np.hypot(uv[:, 0], uv[:, 1]) <= settings.tol_mm
        iters[idx] = it
        active[idx[done]] = False
        idx = idx[~done]
        if idx.size == 0:
            return q_cmd, reading, iters
        if it == settings.max_iter:
            break
        shift = -(reading[idx, :1] * eu[idx] + reading[idx, 1:] * ev[idx])
        twist = np.concatenate((shift, np.zeros_like(shift)), axis=1)
        jac = nominal.joint_jacobian(q_cmd[idx])
        q_cmd[idx] += np.linalg.solve(jac, twist[:, :, None])[:, :, 0]
    i = int(np.flatnonzero(active)[0])
    raise AcquisitionError(f"{labels[i]}, pose {pose}: the centring servo did not converge to "
                           f"{settings.tol_mm * 1e3:g} um in {settings.max_iter} moves "
                           f"(last reading {np.hypot(*reading[i]) * 1e3:.2f} um)")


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
        raise AcquisitionError(f"{labels[0]}: the first pose is unreachable for {nominal.name} within its joint "
                               f"limits (IK residual {first.position_error_mm[0]:.3g} mm)")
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
        for pose in (1, 2):
            if pose == 1:
                q_cmd, ok, err = commanded_joints(nominal, targets[sl], starts[sl], flipped[sl], seed=seed)
                if not ok.all():
                    i = int(np.flatnonzero(~ok)[0])
                    what = "the commanded pose" + (" with the flipped wrist" if flipped[sl][i] else "")
                    raise AcquisitionError(f"{lab[i]}: {what} is unreachable for {nominal.name} within its joint "
                                           f"limits (IK residual {err[i]:.3g} mm)")
            else:
                res = move_along_beam(nominal, rig, q_cmd, moves[sl], seed=seed)
                if not res.success.all():
                    i = int(np.flatnonzero(~res.success)[0])
                    raise AcquisitionError(f"{lab[i]}, pose 2: the move along the beam is unreachable for "
                                           f"{nominal.name} within its joint limits (IK residual "
                                           f"{res.position_error_mm[i]:.3g} mm)")
                q_cmd = res.q
            eps = sigma_q * j_noise[start:stop, :, pose - 1].reshape(-1, n)
            noise = p_noise[start:stop, :, pose - 1].reshape(-1, servo.max_iter + 1, 2)
            time_s = (2 * seq + (pose - 1)) * POSE_DURATION_S
            q_rec, uv, _ = _servo(world, nominal, rig, q_cmd, eps, pl, st, rep, time_s, noise, lab,
                                  servo, pose)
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
    for s in range(n_sets):
        q_rows[s, order_station[s]] = out_q[s]
        uv_rows[s, order_station[s]] = out_uv[s]
    times = np.zeros((n_sets, 5, 2))
    seq_all = np.arange(5 * n_sets).reshape(n_sets, 5)
    for s in range(n_sets):
        times[s, order_station[s], 0] = 2 * seq_all[s] * POSE_DURATION_S
        times[s, order_station[s], 1] = (2 * seq_all[s] + 1) * POSE_DURATION_S
    return Measurements(set=set_ids, station=sta, pose=pose_ids, q=q_rows.reshape(-1, n),
                        uv=uv_rows.reshape(-1, 2), placement=place, time_s=times.reshape(-1))
