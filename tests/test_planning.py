"""Pose planning, the full-rig estimator and the identifiable floor (issue 6's targets).

Every target is checked on simulated sessions of the default ER3B-C30 with the paper's Table 1
errors, using the PSD rig only (the laser tracker only validates).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from perigon.calibrate import Session, calibrate
from perigon.floor import floor_validation
from perigon.model import load_robot
from perigon.plan import load_plan, paper_plan
from perigon.planning import plan_index, plan_poses
from perigon.rig import default_rig
from perigon.sim.run import simulate
from perigon.sim.world import NoiseSettings, robot_errors
from perigon.validate import validate

NOMINAL = load_robot("er3b-c30")
RIG = default_rig()
SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def plan10():
    return plan_poses(NOMINAL, RIG, n_sets=10, seed=0)


@pytest.fixture(scope="module")
def plan50():
    """The known-tool-length scenario: laser mounting known, I-optimal, 50 sets."""
    return plan_poses(NOMINAL, RIG, n_sets=50, seed=0, laser_free=False, index="I")


@pytest.fixture(scope="module")
def known_tool(tmp_path_factory):
    """Paper Table 1 errors with the d6 error removed (a separate TCP measurement knows the tool length)."""
    true = robot_errors(NOMINAL, "paper-table1")
    vec = true.vector()
    k = NOMINAL.param_index("d6")
    vec[k] = NOMINAL.vector()[k]
    path = tmp_path_factory.mktemp("truth") / "known-d6.toml"
    true.with_vector(vec).save(path)
    return str(path)


def run(plan, seed, errors="paper-table1", method="combined", noise=NoiseSettings(), world=None, **options):
    sim = simulate(NOMINAL, RIG, seed=seed, plan=plan, errors=errors, noise=noise, world_options=world)
    rig = plan.apply_to(RIG) if plan else RIG
    ses = Session(nominal=NOMINAL, nominal_id="er3b-c30", rig=rig, measurements=sim.measurements)
    cal = calibrate(ses, method, **options)
    reg = validate(NOMINAL, cal.model, sim.tracker).summary()["registered"]["calibrated"]
    return sim, ses, cal, reg


def test_planned_plan_sees_more_than_the_papers(plan10):
    assert plan10.value > 1.0 and plan10.paper_value < 1e-6
    assert plan10.seen == len(plan10.columns) > plan10.paper_seen
    plan = plan10.plan
    assert plan.n_sets == 10 and 1 < len(plan.placements) <= 3
    tilts = [math.degrees(t.tilt) for s in plan.sets for t in s.targets]
    assert max(tilts) > 5.0 and max(tilts) <= 20.0
    # the index is what plan_index recomputes for the written plan
    again = plan_index(NOMINAL, RIG, plan, "O1", visible_names=plan10.columns)
    assert again == pytest.approx(plan10.value, rel=1e-6)


def test_plan_file_round_trip_and_acquisition(plan10, tmp_path):
    path = tmp_path / "plan.toml"
    plan10.plan.save(path)
    plan = load_plan(path)
    assert plan.n_sets == 10 and len(plan.placements) == len(plan10.plan.placements)
    assert all(t.q_hint is not None for s in plan.sets for t in s.targets)
    sim = simulate(NOMINAL, RIG, seed=0, plan=plan)
    assert len(sim.measurements) == 100
    assert set(sim.measurements.placement.tolist()) == set(range(len(plan.placements)))


def test_combined_on_a_planned_set_is_within_1_2_of_the_floor(plan10):
    for seed in SEEDS:
        sim, ses, cal, reg = run(plan10.plan, seed)
        floor = floor_validation(ses, sim).summary()["registered"]["calibrated"]["mean_mm"]
        assert reg["mean_mm"] <= 1.2 * floor, (seed, reg["mean_mm"], floor)
        assert {"d6", "theta6", "theta1", "d1"} <= set(cal.unidentifiable())


# The 50-set plan is not stable under rounding: the greedy choice among nearly equal candidates (and
# the reachability tests) flips when the kinematics change in the 13th digit. Planning with one link
# length moved by +-1e-12 mm, these validation figures ranged over max 0.047-0.085 mm and mean
# 0.024-0.036 mm (measured on two kinematics implementations that agree to 3e-13 mm). The bounds
# below cover that spread; tighter ones would test the rounding, not the method.
KNOWN_TOOL_MAX_MM, KNOWN_TOOL_MEAN_MM = 0.09, 0.04


def test_known_tool_length_reaches_tracker_class_accuracy(plan50, known_tool):
    means = []
    for seed in SEEDS:
        _, _, cal, reg = run(plan50.plan, seed, errors=known_tool, laser_free=False)
        assert reg["max_mm"] <= KNOWN_TOOL_MAX_MM, (seed, reg)
        means.append(reg["mean_mm"])
    assert np.mean(means) <= KNOWN_TOOL_MEAN_MM, means


def test_cheap_table_the_closure_keeps_combined_on_target_while_pec_degrades(plan50, known_tool):
    cheap = replace(NoiseSettings(), indexing_sigma_rad=math.radians(0.05))
    means = []
    for seed in SEEDS:
        _, _, cal, reg = run(plan50.plan, seed, errors=known_tool, noise=cheap, laser_free=False)
        assert reg["max_mm"] <= KNOWN_TOOL_MAX_MM, (seed, reg)
        means.append(reg["mean_mm"])
        # the estimated interval errors are the table's
        eps = cal.nuisance()["indexing"]
        assert abs(eps["eps_AB_deg"]) > 0.005 or abs(eps["eps_BC_deg"]) > 0.005
    assert np.mean(means) <= KNOWN_TOOL_MEAN_MM, means
    pec_good = np.mean([run(None, s, method="pec")[3]["mean_mm"] for s in SEEDS])
    pec_cheap = np.mean([run(None, s, method="pec", noise=cheap)[3]["mean_mm"] for s in SEEDS])
    assert pec_cheap > 1.2 * pec_good, (pec_good, pec_cheap)


def test_laser_mounting_error_is_recovered(plan10):
    """0.2 mm and 0.1 deg of mounting error. A beam cannot tell the laser's offset from the flange's a6
    (nor its tilt from alpha6): the estimate is their sum, recovered to within 10 %."""
    for seed in SEEDS:
        sim, _, cal, _ = run(plan10.plan, seed, world={"laser_offset_mm": (0.2, 0.0), "laser_tilt_deg": (0.1, 0.0)})
        laser = cal.nuisance()["laser"]
        a6 = sim.world.robot.vector()[NOMINAL.param_index("a6")] - NOMINAL.vector()[NOMINAL.param_index("a6")]
        alpha6 = math.degrees(sim.world.robot.vector()[NOMINAL.param_index("alpha6")]
                              - NOMINAL.vector()[NOMINAL.param_index("alpha6")])
        assert laser["laser_ox_mm"] == pytest.approx(0.2 + a6, rel=0.10)
        assert laser["laser_tx_deg"] == pytest.approx(0.1 + alpha6, rel=0.10)
        assert "a6" in cal.unidentifiable()


def test_paper_plan_is_reproduced_by_the_default_simulation():
    a = simulate(NOMINAL, RIG, seed=3, sets=4)
    b = simulate(NOMINAL, RIG, seed=3, plan=paper_plan(4))
    assert np.array_equal(a.measurements.q, b.measurements.q)


def test_laser_drift_is_seen_and_estimated(plan10):
    """A pointing drift of 0.1 deg/h (a diode laser warming up; the acquisition takes ~25 min) biases
    the combined estimate; with --drift the estimator recovers the drift rate and the bias goes."""
    world = {"laser_drift_deg_per_h": (0.1, 0.0)}
    base = [run(plan10.plan, s)[3]["mean_mm"] for s in SEEDS]
    drifting = [run(plan10.plan, s, world=world) for s in SEEDS]
    with_model = [run(plan10.plan, s, world=world, drift=True) for s in SEEDS]
    worse = np.mean([d[3]["mean_mm"] for d in drifting])
    fixed = np.mean([d[3]["mean_mm"] for d in with_model])
    assert worse > np.mean(base) + 0.02
    assert fixed < worse and fixed < np.mean(base) * 1.05
    for _, _, cal, _ in with_model:
        rate = cal.nuisance()["laser"]["laser_drift_tx_deg_per_h"]
        assert rate == pytest.approx(0.1, rel=0.10)
