"""The acquisition procedure of paper section III, step by step against the device interfaces.

The same code drives the direct simulated backend, a replayed session log and real hardware
(:mod:`perigon.devices`). It is the sequential form of the batch simulation in
:mod:`perigon.sim.acquire`; both take the commanded joints, the servo law and the words of their
failures from :mod:`perigon.controller`. For each set and station, in plan order (O, A, B, C, D by default):

1. turn the table to the station angle (O is read at 0 deg) and wait until it has settled;
2. pose 1: joint move to the planned pose (nominal IK of the target, all targets solved before the
   robot moves at all); read the station's PSD and servo: a fine joint move of
   J(q)^-1 (-(u e_u + v e_v), 0) with the nominal joint Jacobian J and the nominal PSD axes
   (e_u, e_v), orientation held, until |(u, v)| <= ``tol_mm``; record the joints the controller
   reports and the last reading;
3. pose 2: linear move along the tool axis (the beam) by -(s2 - s1), re-centre, record.

Every recorded pose is handed to ``on_record`` at once (the CLI appends and flushes it to
measurements.csv). A failure stops the run with an AcquisitionError naming the step; a device
failure (DeviceError) keeps the device's own message.

**Resuming.** Rows already recorded must be a prefix of the acquisition order (`acquisition_order`)
that ends with a whole station: a station is always acquired in one go (table turned, pose 1
approached and centred, moved along the beam, pose 2 centred), so a station cut between its poses
is acquired again from pose 1 (`perigon.acquisition` moves its earlier pose-1 row to the session
log). A resumed run then records exactly what the uninterrupted run records, on the simulated
devices whose noise is drawn from the commands (`perigon.devices.simulated`); on a real rig it is
the same procedure from the same state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .devices.base import RigDevices
from .errors import AcquisitionError, DeviceError
from .measurements import Measurements
from .model import RobotModel
from .plan import Plan
from .rig import STATIONS, Rig
from .controller import ServoSettings, outside_aperture, planned_joints, servo_failed, servo_step

MIN_SUM_V = 0.05        # below this sum signal there is no spot on the detector
TABLE_TOLERANCE_DEG = 0.01
SETTLE_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class Step:
    """One recorded pose of the plan: ``index`` counts from 0 in acquisition order (2 per station),
    ``target`` indexes the flattened plan targets, ``set_id`` counts from 1, placement from 0."""

    index: int
    target: int
    set_id: int
    station: str
    pose: int
    placement: int

    def label(self) -> str:
        return f"set {self.set_id}, station {self.station}, pose {self.pose}"


@dataclass(frozen=True)
class RecordedPose:
    step: Step
    q: np.ndarray          # (n,) rad, as the controller reported it
    uv: np.ndarray         # (2,) mm, last reading (|uv| <= tol)
    time_s: float
    moves: int             # servo moves it took


def acquisition_order(plan: Plan) -> list[Step]:
    steps = []
    t = 0
    for s, ps in enumerate(plan.sets):
        for target in ps.targets:
            for pose in (1, 2):
                steps.append(Step(index=len(steps), target=t, set_id=s + 1, station=target.station, pose=pose,
                                  placement=ps.placement))
            t += 1
    return steps


def resume_point(order: list[Step], done: Measurements | None, path: str = "measurements.csv") -> int:
    """Index of the first step still to do, after checking the recorded rows are a prefix of ``order``."""
    from .errors import InputError

    if done is None or len(done) == 0:
        return 0
    if len(done) > len(order):
        raise InputError(f"holds {len(done)} poses but the plan has only {len(order)}", path=path)
    rows = done.rows if done.rows is not None else np.arange(2, len(done) + 2)
    for i in range(len(done)):
        want = order[i]
        got = (int(done.set[i]), STATIONS[int(done.station[i])], int(done.pose[i]), int(done.placement[i]))
        if got != (want.set_id, want.station, want.pose, want.placement):
            raise InputError(f"does not follow the plan's acquisition order: expected {want.label()} "
                             f"(placement {want.placement + 1}) but found set {got[0]}, station {got[1]}, "
                             f"pose {got[2]} (placement {got[3] + 1}); was it acquired with another plan?",
                             path=path, row=int(rows[i]))
    return len(done)


def station_angle_deg(rig: Rig, station: str) -> float:
    return 0.0 if station == "O" else math.degrees(rig.angles[STATIONS.index(station) - 1])


def run_procedure(devices: RigDevices, nominal: RobotModel, rig: Rig, plan: Plan, *,
                  on_record: Callable[[RecordedPose], None], done: Measurements | None = None,
                  servo: ServoSettings = ServoSettings(), seed: int = 0,
                  progress: Callable[[RecordedPose, int], None] | None = None,
                  settle_timeout_s: float = SETTLE_TIMEOUT_S, table_tolerance_deg: float = TABLE_TOLERANCE_DEG,
                  min_sum_v: float = MIN_SUM_V, path: str = "measurements.csv") -> int:
    """Acquire every step of ``plan`` not in ``done``; returns the number of poses recorded now.

    ``progress(pose, total_steps)`` is called after each recorded pose."""
    order = acquisition_order(plan)
    start = resume_point(order, done, path)
    if start % 2:
        raise ValueError("done ends between pose 1 and pose 2 of a station; a station is acquired whole: drop its "
                         "pose-1 row first (perigon.acquisition.acquire_folder does)")
    if start == len(order):
        return 0
    planned, _ = planned_joints(nominal, rig, plan, seed=seed)     # the same joints as the batch simulation
    q_plan, moves = planned.q, planned.moves
    placement = order[start].placement
    recorded = 0
    for step in order[start:]:
        try:
            if step.placement != placement:
                if devices.change_placement is None:
                    raise AcquisitionError(f"the plan moves the table to placement {step.placement + 1}, "
                                           f"which this backend cannot do")
                devices.change_placement(step.placement)
                placement = step.placement
            devices.begin_step(step)
            pose = _acquire_step(devices, nominal, rig, step, q_plan, moves, servo, settle_timeout_s,
                                 table_tolerance_deg, min_sum_v)
        except AcquisitionError as exc:      # DeviceError included: the device names itself
            raise AcquisitionError(f"{step.label()}: {exc}") from exc
        on_record(pose)
        recorded += 1
        if progress is not None:
            progress(pose, len(order))
    return recorded


def _turn_table(devices: RigDevices, rig: Rig, station: str, timeout_s: float, tol_deg: float) -> None:
    angle = station_angle_deg(rig, station)
    devices.table.move_to(angle)
    devices.table.wait_settled(timeout_s)
    got = devices.table.angle()
    off = abs((got - angle + 180.0) % 360.0 - 180.0)
    if not math.isfinite(got) or off > tol_deg:
        raise DeviceError(devices.table.name, f"settled at {got:.5f} deg, not at the commanded {angle:g} deg "
                                              f"(tolerance {tol_deg:g} deg)")


def _check_limits(nominal: RobotModel, q: np.ndarray, what: str) -> None:
    if not nominal.within_limits(q)[0]:
        j = int(np.flatnonzero((q < nominal.limits[:, 0]) | (q > nominal.limits[:, 1]))[0])
        raise AcquisitionError(f"{what} would drive joint {j + 1} to {math.degrees(q[j]):.3f} deg, beyond "
                               f"the limits of {nominal.name}")


def _acquire_step(devices, nominal, rig, step: Step, q_plan, moves, servo, settle_timeout_s, tol_deg,
                  min_sum_v) -> RecordedPose:
    robot = devices.robot
    if step.pose == 1:
        _turn_table(devices, rig, step.station, settle_timeout_s, tol_deg)
        _check_limits(nominal, q_plan[step.target], "the planned pose")
        robot.move_joints(q_plan[step.target], fine=False)
    else:
        robot.move_along_tool(-float(moves[step.target]))
    q, uv, n_moves = _centre(devices, nominal, rig, step, servo, min_sum_v)
    return RecordedPose(step=step, q=q, uv=uv, time_s=float(devices.clock()), moves=n_moves)


def _centre(devices: RigDevices, nominal: RobotModel, rig: Rig, step: Step, servo: ServoSettings,
            min_sum_v: float):
    """The centring servo (perigon.controller.servo_step), one PSD and one robot."""
    psd, robot = devices.psd_for(step.station), devices.robot
    e_u, e_v, _ = rig.psd_axes(step.placement, step.station)
    half = rig.half_aperture_mm()
    uv = np.full(2, np.nan)
    for it in range(servo.max_iter + 1):
        r = psd.read()
        if not (r.sum_v >= min_sum_v) or not (math.isfinite(r.u_mm) and math.isfinite(r.v_mm)):
            raise AcquisitionError(f"no laser spot on {psd.name} (sum signal {r.sum_v:.3g} V, below "
                                   f"{min_sum_v:g} V): the beam misses the detector")
        uv = np.array([r.u_mm, r.v_mm])
        if np.abs(uv).max() > half:
            raise AcquisitionError(outside_aperture(uv, rig))
        if math.hypot(uv[0], uv[1]) <= servo.tol_mm:
            return np.asarray(robot.joints(), dtype=float).copy(), uv, it
        if it == servo.max_iter:
            break
        q = np.asarray(robot.joints(), dtype=float)
        q_new = servo_step(nominal, q[None], uv[None], e_u[None], e_v[None])[0]
        _check_limits(nominal, q_new, "the centring servo")
        robot.move_joints(q_new, fine=True)
    raise AcquisitionError(servo_failed(servo, uv))


# ---------------------------------------------------------------------- measurements.csv, row by row


def pose_row(pose: RecordedPose) -> str:
    """The CSV line of one pose, formatted exactly as `Measurements.to_csv` formats it."""
    return _one(pose).to_csv().splitlines()[1]


def csv_header(n_joints: int = 6) -> str:
    m = Measurements(set=np.zeros(0, int), station=np.zeros(0, int), pose=np.zeros(0, int),
                     q=np.zeros((0, n_joints)), uv=np.zeros((0, 2)), placement=np.zeros(0, int),
                     time_s=np.zeros(0))
    return m.to_csv().splitlines()[0]


def _one(pose: RecordedPose) -> Measurements:
    s = pose.step
    return Measurements(set=np.array([s.set_id]), station=np.array([STATIONS.index(s.station)]),
                        pose=np.array([s.pose]), q=pose.q[None], uv=pose.uv[None],
                        placement=np.array([s.placement]), time_s=np.array([pose.time_s]))
