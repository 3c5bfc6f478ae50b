"""The controller of the acquisition: what the robot is commanded to do, whatever is behind it.

One module for the simulated rig (perigon.sim.acquire, all poses in one batch), the device procedure
(perigon.procedure, one pose at a time against real drivers or emulators) and the planner
(perigon.planning, which judges a plan by the joints it will be commanded with):

* the targets of a plan (`nominal_targets`: the beam along the planned direction through the
  nominal PSD centre at the first stand-off, turned by the roll; the pose-2 moves along the beam);
* the commanded pose-1 joints (`planned_joints`): the plan's joint hints, else the IK solution of
  the plan's first pose from the controller's `home`; the other wrist configuration where the plan
  asks; an unreachable target is an AcquisitionError naming the set and station (`unreachable`);
* the pose-2 move along the nominal beam (`move_along_beam`, nominal IK from pose 1);
* the centring servo law (`servo_step`): a lateral move of the flange by minus the reading in the
  nominal PSD axes, orientation held, through the nominal joint Jacobian, until |(u, v)| <= tol;
  and the words of its failures (`outside_aperture`, `servo_failed`).

Everything the controller computes uses the nominal robot and rig only, as a real one does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import AcquisitionError, InputError
from .kinematics import frame_from_z
from .model import RobotModel
from .plan import Plan, beam_directions
from .rig import STATIONS, Rig, laser_direction_local, laser_mount_rotation, per_station


@dataclass(frozen=True)
class ServoSettings:
    tol_mm: float = 1e-3
    max_iter: int = 30


def nominal_targets(nominal: RobotModel, rig: Rig, plan: Plan):
    """Flange target poses (S*5, 4, 4) for pose 1 and the pose-2 moves (S*5,) [mm], and beam directions,
    stations and placements of every target, in plan order (one pass over all targets)."""
    mount = laser_mount_rotation(rig.laser_tilt)
    local_o = np.array([rig.laser_offset_mm[0], rig.laser_offset_mm[1], 0.0])
    targets = [(ps.placement, t) for ps in plan.sets for t in ps.targets]
    placements = np.array([pl for pl, _ in targets], dtype=int)
    stations = np.array([STATIONS.index(t.station) for _, t in targets], dtype=int)
    dirs = beam_directions(rig, placements, np.array([t.tilt for _, t in targets], dtype=float),
                           np.array([t.tilt_azimuth for _, t in targets], dtype=float))
    e1 = np.array([p.e1 for p in rig.placements]).reshape(-1, 3)[placements]
    rolls = np.array([t.roll for _, t in targets])
    r_flange = frame_from_z(dirs, rolls, x_ref=e1) @ mount.T if targets else np.zeros((0, 3, 3))
    points = per_station(placements, stations, rig.station_point).reshape(-1, 3)
    s1 = np.array([t.standoffs[0] for _, t in targets])
    moves = np.array([t.standoffs[1] - t.standoffs[0] for _, t in targets])
    poses = np.tile(np.eye(4), (len(targets), 1, 1))
    poses[:, :3, :3] = r_flange
    poses[:, :3, 3] = points - s1[:, None] * dirs - r_flange @ local_o
    return poses, moves, dirs, stations, placements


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
    # the joint zero offsets: DH theta; a URDF-born model's dq (zero at nominal)
    t = nominal.params[:, 3] if nominal.convention in ("dh", "mdh") else nominal.offsets
    out[:, 3] = q[:, 3] + math.pi
    out[:, 4] = -(q[:, 4] + t[4]) - t[4]
    out[:, 5] = q[:, 5] + math.pi
    lim = nominal.limits
    for j in (3, 4, 5):
        for _ in range(2):
            out[:, j] = np.where(out[:, j] > lim[j, 1], out[:, j] - 2 * math.pi, out[:, j])
            out[:, j] = np.where(out[:, j] < lim[j, 0], out[:, j] + 2 * math.pi, out[:, j])
    return out


def home(nominal: RobotModel) -> np.ndarray:
    """The IK start of a plan's first pose: the zero joint vector clipped into the limits, or the
    model's own home where it has one (a URDF-born model: the middle of its limits)."""
    own = getattr(nominal, "home", None)
    if own is not None:
        return own()
    lim = nominal.finite_limits()
    return np.clip(np.zeros(nominal.n_joints), lim[:, 0], lim[:, 1])


def pose_one_starts(nominal: RobotModel, targets: np.ndarray, hints: np.ndarray, has_hint: np.ndarray,
                    seed: int = 0):
    """IK starts (T, n) [rad] of the pose-1 targets, as the controller takes them: a target's joint hint
    where the plan gives one, else the IK solution of the plan's first pose from the controller's
    home (the zero joint vector clipped into the limits). Returns (starts, the first pose's IKResult)."""
    first = nominal.ik(targets[:1], home(nominal), seed=seed, restarts=6)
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


def move_along_beam(nominal: RobotModel, rig: Rig, q1: np.ndarray, moves: np.ndarray, *, seed: int = 0,
                    skip: np.ndarray | None = None):
    """Pose-2 joints: the nominal flange moved back along the nominal beam by ``moves`` [mm];
    ``skip`` (T,) bool: targets not to solve (the planner's candidate sets already out of reach)."""
    t_nom = nominal.fk(q1)
    beam = t_nom[:, :3, :3] @ laser_direction_local(rig.laser_tilt)
    tgt = t_nom.copy()
    tgt[:, :3, 3] -= moves[:, None] * beam
    # skip only where given (a URDF-born model's ik takes it as well)
    return nominal.ik(tgt, q1, seed=seed, restarts=6, **({} if skip is None else {"skip": skip}))


def target_labels(plan: Plan) -> list[str]:
    """"set S, station K" of every flattened target, in plan order."""
    return [f"set {s + 1}, station {t.station}" for s, ps in enumerate(plan.sets) for t in ps.targets]


def unreachable(label: str, what: str, nominal: RobotModel, residual_mm: float) -> AcquisitionError:
    """The error of a pose the nominal robot cannot reach within its limits."""
    return AcquisitionError(f"{label}: {what} is unreachable for {nominal.name} within its joint limits "
                            f"(IK residual {residual_mm:.3g} mm)")


@dataclass(frozen=True)
class PlannedJoints:
    """The commanded pose-1 joints of every target (T, n) [rad], the pose-2 moves (T,) [mm], the
    flange targets (T, 4, 4), which targets take the flipped wrist, and their labels."""

    q: np.ndarray
    moves: np.ndarray
    targets: np.ndarray
    flipped: np.ndarray
    labels: list[str]


def planned_joints(nominal: RobotModel, rig: Rig, plan: Plan, *, seed: int = 0,
                   start: np.ndarray | None = None, check: bool = True) -> tuple[PlannedJoints, np.ndarray]:
    """Pose-1 joints the controller commands for every target of ``plan``, and whether each is
    reachable. ``start`` (n,) replaces the IK start of the targets without a hint (the planner's
    candidates); with ``check`` an unreachable target raises AcquisitionError naming it."""
    targets, moves, _, _, _ = nominal_targets(nominal, rig, plan)
    hints, has_hint = joint_hints(plan, nominal.n_joints)
    flipped = wrist_flipped(plan) & ~has_hint         # a hint already says which configuration to take
    labels = target_labels(plan)
    if flipped.any() and nominal.n_joints != 6:
        raise AcquisitionError("the plan asks for a flipped wrist, defined for 6-axis arms only")
    if start is None:
        starts, first = pose_one_starts(nominal, targets, hints, has_hint, seed)
        if check and not first.success.all():
            raise unreachable(labels[0], "the first pose", nominal, first.position_error_mm[0])
    else:
        starts = np.where(has_hint[:, None], hints, start)
    q, ok, err = commanded_joints(nominal, targets, starts, flipped, seed=seed)
    if check and not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        what = "the commanded pose" + (" with the flipped wrist" if flipped[i] else "")
        raise unreachable(labels[i], what, nominal, err[i])
    return PlannedJoints(q=q, moves=moves, targets=targets, flipped=flipped, labels=labels), ok


def servo_step(nominal: RobotModel, q: np.ndarray, reading: np.ndarray, e_u: np.ndarray,
               e_v: np.ndarray) -> np.ndarray:
    """The next commanded joints (P, n) of the centring servo: the flange moved by -(u e_u + v e_v)
    [mm] (readings (P, 2), nominal PSD axes (P, 3) each), orientation held, through the nominal joint
    Jacobian at the current commanded joints q (P, n)."""
    shift = -(reading[:, :1] * e_u + reading[:, 1:] * e_v)
    twist = np.concatenate((shift, np.zeros_like(shift)), axis=1)
    jac = nominal.joint_jacobian(q)
    if jac.shape[2] == 6:
        return q + np.linalg.solve(jac, twist[:, :, None])[:, :, 0]
    # another number of joints (a 7-axis arm): the least joint motion that makes the move,
    # J^T (J J^T)^-1 twist
    y = np.linalg.solve(jac @ np.swapaxes(jac, 1, 2), twist[:, :, None])
    return q + (np.swapaxes(jac, 1, 2) @ y)[:, :, 0]


def outside_aperture(reading: np.ndarray, rig: Rig) -> str:
    """The words of a spot off the detector."""
    return (f"the spot is outside the PSD aperture (reading {np.round(reading, 3).tolist()} mm, aperture "
            f"{rig.psd_aperture_mm:g} mm)")


def servo_failed(settings: ServoSettings, reading: np.ndarray) -> str:
    """The words of a servo that did not converge."""
    return (f"the centring servo did not converge to {settings.tol_mm * 1e3:g} um in {settings.max_iter} moves "
            f"(last reading {math.hypot(*reading) * 1e3:.2f} um)")
