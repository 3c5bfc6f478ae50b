"""One controller (perigon.controller) behind the simulator, the device procedure and the planner:
for the same plan they command the same joints."""
from __future__ import annotations

import numpy as np
import pytest

from perigon.controller import per_station, planned_joints, servo_step
from perigon.devices.simulated import SimulatedRig, simulated_devices
from perigon.errors import AcquisitionError
from perigon.model import load_robot
from perigon.plan import paper_plan
from perigon.planning import nominal_joints, shipped_plan
from perigon.procedure import run_procedure
from perigon.rig import STATIONS, default_rig
from perigon.sim.acquire import acquire
from perigon.sim.world import NoiseSettings, make_world

NOMINAL = load_robot("er3b-c30")
RIG = default_rig()


@pytest.mark.parametrize("which", ["planned", "paper"])
def test_simulator_procedure_and_planner_command_identical_joints(which):
    """A perfect robot without noise: no servo move is needed, so every recorded joint vector is the
    commanded one; the batch simulator, the step-by-step device procedure and the planner's
    judgement of the plan all give the controller's own joints."""
    plan = shipped_plan(NOMINAL, RIG, 10) if which == "planned" else paper_plan(10)
    rig = plan.apply_to(RIG)
    world = make_world(NOMINAL, rig, "none", seed=1, noise=NoiseSettings.off())
    batch = acquire(world, NOMINAL, plan, seed=1)
    rows = []
    run_procedure(simulated_devices(SimulatedRig(world, NOMINAL, seed=1)), NOMINAL, rig, plan,
                  on_record=rows.append, seed=1)
    q_planner, ok = nominal_joints(NOMINAL, rig, plan, strict=False)
    planned, _ = planned_joints(NOMINAL, rig, plan, seed=1)
    assert ok.all()
    order = np.array([[STATIONS.index(t.station) for t in ps.targets] for ps in plan.sets])
    from_batch = batch.q.reshape(plan.n_sets, 5, 2, -1)[np.arange(plan.n_sets)[:, None], order]   # plan order
    from_procedure = np.array([p.q for p in rows]).reshape(plan.n_sets, 5, 2, -1)
    np.testing.assert_allclose(from_batch, q_planner, atol=1e-9)
    np.testing.assert_allclose(from_procedure, q_planner, atol=1e-9)
    np.testing.assert_allclose(q_planner[:, :, 0].reshape(-1, 6), planned.q, atol=1e-9)


def test_the_servo_law_moves_the_flange_by_minus_the_reading_holding_its_orientation():
    plan = paper_plan(1)
    planned, _ = planned_joints(NOMINAL, RIG, plan)
    q = planned.q[:2]
    e_u, e_v, _ = RIG.psd_axes(0, "A")
    reading = np.array([[0.02, -0.01], [0.0, 0.03]])
    q_new = servo_step(NOMINAL, q, reading, np.tile(e_u, (2, 1)), np.tile(e_v, (2, 1)))
    before, after = NOMINAL.fk(q), NOMINAL.fk(q_new)
    moved = after[:, :3, 3] - before[:, :3, 3]
    np.testing.assert_allclose(moved, -(reading[:, :1] * e_u + reading[:, 1:] * e_v), atol=1e-5)
    np.testing.assert_allclose(after[:, :3, :3], before[:, :3, :3], atol=1e-6)


def test_an_unreachable_target_is_named_by_set_and_station():
    far = RIG.placements[0].__class__(center=np.array([2000.0, 0.0, 0.0]), axis=np.array([0.0, 0.0, 1.0]),
                                      zero_direction=np.array([1.0, 0.0, 0.0]))
    from dataclasses import replace

    rig = replace(RIG, placements=(far,))
    with pytest.raises(AcquisitionError, match=r"set 1, station O: the first pose is unreachable for ER3B-C30"):
        planned_joints(NOMINAL, rig, paper_plan(1))


def test_per_station_gives_every_target_its_stations_value():
    placements = np.array([0, 1, 0, 0, 1, 1])
    stations = np.array([0, 2, 2, 4, 2, 0])
    got = per_station(placements, stations, lambda pl, st: (pl, STATIONS.index(st), ord(st)))
    np.testing.assert_array_equal(got, [(pl, st, ord(STATIONS[st])) for pl, st in zip(placements, stations)])
    assert per_station(np.zeros(0, int), np.zeros(0, int), lambda pl, st: 0).shape == (0,)
