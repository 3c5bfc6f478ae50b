"""The sequential acquisition procedure against the device interfaces, on the direct simulated backend."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from perigon.devices.base import RigDevices, SpotReading
from perigon.devices.simulated import SimulatedRig, simulated_devices
from perigon.errors import AcquisitionError, DeviceError, InputError
from perigon.measurements import Measurements
from perigon.model import load_robot
from perigon.plan import PlanSet, paper_plan
from perigon.procedure import acquisition_order, resume_point, run_procedure
from perigon.rig import STATIONS, Placement, default_rig
from perigon.sim.acquire import acquire
from perigon.sim.world import NoiseSettings, make_world

NOMINAL = load_robot("er3b-c30")
RIG = default_rig()


def _run(world, plan, seed, devices=None, done=None):
    devices = devices or simulated_devices(SimulatedRig(world, NOMINAL, seed=seed))
    rows = []
    run_procedure(devices, NOMINAL, world.rig, plan, on_record=rows.append, done=done, seed=seed)
    return rows


def _as_measurements(rows) -> Measurements:
    return Measurements(set=np.array([p.step.set_id for p in rows]),
                        station=np.array([STATIONS.index(p.step.station) for p in rows]),
                        pose=np.array([p.step.pose for p in rows]), q=np.array([p.q for p in rows]),
                        uv=np.array([p.uv for p in rows]), placement=np.array([p.step.placement for p in rows]),
                        time_s=np.array([p.time_s for p in rows]))


def _batch_index(m: Measurements, p) -> int:
    return int(m.index()[p.step.set_id - 1, STATIONS.index(p.step.station), p.step.pose - 1])


def test_without_noise_the_sequential_procedure_records_what_the_batch_simulation_records():
    plan = paper_plan(3)
    world = make_world(NOMINAL, RIG, "paper-table1", seed=5, noise=NoiseSettings.off())
    batch = acquire(world, NOMINAL, plan, seed=5)
    rows = _run(world, plan, 5)
    assert len(rows) == len(batch) == 30
    for p in rows:
        i = _batch_index(batch, p)
        np.testing.assert_allclose(p.q, batch.q[i], atol=1e-12)
        np.testing.assert_allclose(p.uv, batch.uv[i], atol=1e-12)
        assert p.time_s == batch.time_s[i]


def test_with_noise_every_pose_is_centred_and_agrees_with_the_batch_within_the_repeatability():
    plan = paper_plan(3)
    world = make_world(NOMINAL, RIG, "paper-table1", seed=2)
    batch = acquire(world, NOMINAL, plan, seed=2)
    rows = _run(world, plan, 2)
    flange = NOMINAL.fk(np.array([p.q for p in rows]))[:, :3, 3]
    ref = NOMINAL.fk(batch.q[[_batch_index(batch, p) for p in rows]])[:, :3, 3]
    diff = np.linalg.norm(flange - ref, axis=1)
    assert np.all(np.hypot(*np.array([p.uv for p in rows]).T) <= 1e-3)
    assert 1e-4 < diff.max() < 0.1          # different draws, the same ~0.02 mm repeatability
    assert [p.step.label() for p in rows] == [s.label() for s in acquisition_order(plan)]


def test_the_same_seed_gives_the_same_data_and_another_seed_other_data():
    plan = paper_plan(2)
    world = make_world(NOMINAL, RIG, "paper-table1", seed=1)
    a, b = _run(world, plan, 1), _run(world, plan, 1)
    c = _run(world, plan, 2)
    assert all(np.array_equal(x.q, y.q) and np.array_equal(x.uv, y.uv) for x, y in zip(a, b))
    assert not np.allclose([x.q for x in a], [z.q for z in c], atol=1e-9, rtol=0)


class _Cut(Exception):
    pass


class FailingRobot:
    """Raises DeviceError at the n-th approach (joint move with fine=False or tool move), once."""

    def __init__(self, robot, at: int):
        self.robot, self.at, self.count = robot, at, 0
        self.name = "robot (cut)"

    def _approach(self):
        self.count += 1
        if self.count == self.at:
            raise DeviceError(self.name, "disconnected while the joint move: Connection is closed")

    def joints(self):
        return self.robot.joints()

    def move_joints(self, q, *, fine=False):
        if not fine:
            self._approach()
        self.robot.move_joints(q, fine=fine)

    def move_along_tool(self, d):
        self._approach()
        self.robot.move_along_tool(d)

    def close(self):
        pass


def _devices(world, seed, fail_at=None) -> RigDevices:
    d = simulated_devices(SimulatedRig(world, NOMINAL, seed=seed))
    if fail_at is not None:
        d = replace(d, robot=FailingRobot(d.robot, fail_at))
    return d


def _round_trip(rows) -> Measurements:
    """What a resumed run reads back from measurements.csv (q to 1e-9 deg)."""
    import io
    import tempfile
    from pathlib import Path

    from perigon.measurements import read_measurements

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.csv"
        path.write_text(_as_measurements(rows).to_csv())
        return read_measurements(path, partial=True)


def test_a_failure_mid_set_keeps_the_step_and_a_resume_gives_the_uninterrupted_dataset():
    plan = paper_plan(2)
    world = make_world(NOMINAL, RIG, "paper-table1", seed=4)
    full = _run(world, plan, 4)
    rows = []
    with pytest.raises(AcquisitionError, match=r"^set 2, station A, pose 1: robot \(cut\): disconnected"):
        run_procedure(_devices(world, 4, fail_at=13), NOMINAL, RIG, plan, on_record=rows.append, seed=4)
    assert len(rows) == 12                                 # set 1 and station O of set 2
    done = _round_trip(rows)
    rest = _run(world, plan, 4, devices=_devices(world, 4), done=done)   # a new process: a fresh world state
    assert len(rest) == 8
    for a, b in zip(full, rows + rest):
        assert a.step == b.step
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.uv, b.uv)


def test_a_station_cut_between_its_poses_is_acquired_again_whole_and_the_resume_is_exact():
    """Issue 17: a cut between pose 1 and pose 2 used to give a pose-2 row that differed from the
    uninterrupted run (pose 2 was approached anew from the recorded pose-1 joints)."""
    plan = paper_plan(2)
    world = make_world(NOMINAL, RIG, "paper-table1", seed=4)
    full = _run(world, plan, 4)
    rows = []
    with pytest.raises(AcquisitionError, match=r"^set 1, station C, pose 2: "):
        run_procedure(_devices(world, 4, fail_at=8), NOMINAL, RIG, plan, on_record=rows.append, seed=4)
    assert rows[-1].step.label() == "set 1, station C, pose 1"
    with pytest.raises(ValueError, match="a station is acquired whole"):
        _run(world, plan, 4, devices=_devices(world, 4), done=_round_trip(rows))
    rest = _run(world, plan, 4, devices=_devices(world, 4), done=_round_trip(rows[:-1]))
    got = rows[:-1] + rest
    assert [p.step for p in got] == [p.step for p in full]
    for a, b in zip(full, got):
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.uv, b.uv)
    np.testing.assert_array_equal(rows[-1].q, rest[0].q)     # pose 1 again: the same row as before the cut


def test_resume_refuses_rows_that_do_not_follow_the_plan():
    plan = paper_plan(2)
    order = acquisition_order(plan)
    world = make_world(NOMINAL, RIG, "paper-table1", seed=0)
    rows = _run(world, plan, 0)
    m = _round_trip(rows[:5])
    assert resume_point(order, m) == 5
    swapped = _round_trip([rows[0], rows[2], rows[1]])
    with pytest.raises(InputError, match=r"row 3.*expected set 1, station O, pose 2 .*found set 1, station A"):
        resume_point(order, swapped, "m.csv")
    with pytest.raises(InputError, match="holds 20 poses but the plan has only 10"):
        resume_point(acquisition_order(paper_plan(1)), _round_trip(rows))


class FixedPSD:
    def __init__(self, name, reading):
        self.name, self.reading = name, reading

    def read(self):
        return self.reading

    def close(self):
        pass


def test_no_light_on_the_detector_stops_the_run_naming_the_step_and_the_psd():
    world = make_world(NOMINAL, RIG, "paper-table1", seed=0)
    devices = replace(_devices(world, 0), psd2=FixedPSD("psd2 (dark)", SpotReading(float("nan"), float("nan"), 0.001)))
    rows = []
    with pytest.raises(AcquisitionError, match=r"^set 1, station A, pose 1: no laser spot on psd2 \(dark\)"):
        run_procedure(devices, NOMINAL, RIG, paper_plan(1), on_record=rows.append)
    assert [p.step.station for p in rows] == ["O", "O"]


def test_a_spot_at_the_edge_of_the_aperture_is_an_error_not_a_row():
    world = make_world(NOMINAL, RIG, "paper-table1", seed=0)
    devices = replace(_devices(world, 0), psd1=FixedPSD("psd1 (edge)", SpotReading(0.1, -4.4, 3.0)))
    with pytest.raises(AcquisitionError, match=r"^set 1, station O, pose 1: the spot is outside the PSD aperture"):
        run_procedure(devices, NOMINAL, RIG, paper_plan(1), on_record=lambda p: None)


def test_a_psd_far_from_where_the_rig_file_puts_it_is_missed_by_the_beam():
    world = make_world(NOMINAL, RIG, "paper-table1", seed=0)
    moved = replace(RIG, placements=(replace(RIG.placements[0], center=RIG.placements[0].center + [0, 8.0, 0]),))
    with pytest.raises(AcquisitionError, match=r"^set 1, station O, pose 1: no laser spot on psd1 \(simulated\)"):
        run_procedure(_devices(world, 0), NOMINAL, moved, paper_plan(1), on_record=lambda p: None)


def test_an_unreachable_plan_fails_before_the_robot_moves():
    far = replace(RIG, placements=(Placement(center=np.array([2000.0, 0, 0]), axis=np.array([0, 0, 1.0]),
                                             zero_direction=np.array([1.0, 0, 0])),))
    world = make_world(NOMINAL, far, "paper-table1", seed=0)
    devices = _devices(world, 0)
    with pytest.raises(AcquisitionError, match="unreachable"):
        run_procedure(devices, NOMINAL, far, paper_plan(1), on_record=lambda p: None)
    assert devices.robot.state.approach_key == b"home"


def test_sets_on_another_placement_ask_for_the_table_to_be_moved():
    second = Placement(center=np.array([330.0, 120.0, 20.0]), axis=np.array([0, 0, 1.0]),
                       zero_direction=np.array([0.0, 1.0, 0]))
    rig = replace(RIG, placements=RIG.placements + (second,))
    plan = paper_plan(2)
    plan = replace(plan, sets=(plan.sets[0], PlanSet(placement=1, targets=plan.sets[1].targets)))
    world = make_world(NOMINAL, rig, "paper-table1", seed=0)
    devices = _devices(world, 0)
    asked = []
    inner = devices.change_placement
    devices = replace(devices, change_placement=lambda p: (asked.append(p), inner(p)))
    rows = []
    run_procedure(devices, NOMINAL, rig, plan, on_record=rows.append)
    assert asked == [1]
    assert {p.step.placement for p in rows[10:]} == {1}
    assert np.all(np.hypot(*np.array([p.uv for p in rows]).T) <= 1e-3)
    with pytest.raises(AcquisitionError, match="set 2, station O, pose 1: the plan moves the table to placement 2"):
        run_procedure(replace(_devices(world, 0), change_placement=None), NOMINAL, rig, plan, on_record=lambda p: None)
