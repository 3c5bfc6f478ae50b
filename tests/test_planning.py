"""Pose planning and the full-rig estimator on planned sessions (issues 6 and 12).

Accuracy is checked on seeded random robots (every DH length +-0.3 mm, every angle +-0.05 deg) as
well as on the paper's Table 1, using the PSD rig only (the laser tracker only validates).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from perigon.calibrate import Session, calibrate
from perigon.cli import main
from perigon.model import load_robot
from perigon.plan import Plan, load_plan, paper_plan
from perigon.planning import nominal_joints, plan_index, plan_poses, shipped_plan
from perigon.rig import Placement, default_rig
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
    ses = Session(nominal=NOMINAL, nominal_id="er3b-c30", rig=sim.world.rig, measurements=sim.measurements)
    cal = calibrate(ses, method, **options)
    v = validate(NOMINAL, cal.model, sim.tracker).summary()
    return sim, ses, cal, v


def test_planned_plan_predicts_far_better_than_the_papers(plan10):
    assert plan10.index == "I" and plan10.predicted_mm is not None
    assert plan10.predicted_mm < 0.2 * plan10.paper_predicted_mm
    assert plan10.value == pytest.approx(1.0 / plan10.predicted_mm)
    assert plan10.seen > plan10.paper_seen
    plan = plan10.plan
    assert plan.n_sets == 10 and 1 <= len(plan.placements) <= 3
    tilts = [math.degrees(t.tilt) for s in plan.sets for t in s.targets]
    assert max(tilts) > 10.0 and max(tilts) <= 45.0
    # the index is what plan_index recomputes for the written plan
    again = plan_index(NOMINAL, RIG, plan, "I")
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


def test_the_shipped_plan_is_what_the_planner_makes(plan10):
    """The demo reads its planned session from a file: it must be the planner's own output. The
    greedy choice among nearly equal candidates can flip with the last digits of the kinematics (a
    other platform's libm), so where the sets differ the two plans must predict the same accuracy."""
    shipped = shipped_plan(NOMINAL, RIG, 10)
    assert shipped.n_sets == plan10.plan.n_sets == 10

    def same(a, b):
        return (a.placement == b.placement and all(
            (ta.station, ta.wrist) == (tb.station, tb.wrist) and abs(ta.roll - tb.roll) < 1e-9
            and abs(ta.tilt - tb.tilt) < 1e-9 and np.allclose(ta.q_hint, tb.q_hint, atol=1e-9)
            for ta, tb in zip(a.targets, b.targets)))

    if not all(same(a, b) for a, b in zip(shipped.sets, plan10.plan.sets)):
        again = plan_index(NOMINAL, RIG, shipped, "I", detail=True)[2]
        assert again == pytest.approx(plan10.predicted_mm, rel=0.05)


def test_the_plan_does_not_hang_on_a_lucky_seed():
    """The greedy choice is only as good as its candidate pool: with 60 second-round candidates per
    placement, seeds 2, 4 and 7 gave plans predicting 0.030, 0.026 and 0.026 mm against 0.019 for
    seed 0. With the larger pool every seed's plan predicts at most 0.022 mm (default rig)."""
    for seed in (2, 4, 7):
        res = plan_poses(NOMINAL, RIG, n_sets=10, seed=seed)
        assert res.predicted_mm <= 0.022, seed


def test_one_placement_still_gives_the_sets_asked_for():
    """Issue 12: --sets 10 --placements 1 used to return 6 sets silently."""
    res = plan_poses(NOMINAL, RIG, n_sets=10, max_placements=1, seed=0)
    assert res.plan.n_sets == 10 and len(res.plan.placements) == 1


def test_a_plan_is_kept_when_the_papers_plan_cannot_be_judged():
    """The paper's plan (vertical beams on the rig's own placement) can be out of reach where the
    planner's other placements are not: the plan is returned and the comparison said unavailable."""
    far = replace(RIG, placements=(Placement(center=np.array([700.0, 0.0, -300.0]), axis=np.array([0.0, 0.0, 1.0]),
                                             zero_direction=np.array([1.0, 0.0, 0.0])),))
    res = plan_poses(NOMINAL, far, n_sets=4, seed=0, candidates=200)
    assert res.plan.n_sets == 4
    assert res.paper_value is None and "could not be judged" in res.paper_note


def test_the_planner_skips_the_second_poses_of_sets_already_out_of_reach():
    """nominal_joints solves no pose 2 of a candidate set whose pose 1 is out of reach somewhere:
    every feasible set keeps the joints an unskipped move along the beam gives it."""
    import numpy as np

    from perigon.controller import commanded_joints, joint_hints, move_along_beam, nominal_targets, wrist_flipped
    from perigon.planning import candidate_placements, planner_home, random_sets

    rig = RIG
    places = candidate_placements(rig)
    big = replace(rig, placements=tuple(places))
    sets = random_sets(60, len(places), np.random.default_rng(5), max_tilt_deg=45.0)
    plan = Plan("candidates", tuple(sets))
    q, feasible = nominal_joints(NOMINAL, big, plan, start=planner_home(NOMINAL))
    targets, moves, _, _, _ = nominal_targets(NOMINAL, big, plan)
    hints, has_hint = joint_hints(plan, 6)
    q1, ok, _ = commanded_joints(NOMINAL, targets, np.where(has_hint[:, None], hints, planner_home(NOMINAL)),
                                 wrist_flipped(plan) & ~has_hint)
    whole = move_along_beam(NOMINAL, big, q1, moves)
    set_in = ok.reshape(60, 5).all(axis=1)
    assert 0 < feasible.sum() and (~set_in).sum() > 0          # both kinds are in the pool
    assert not feasible[~set_in].any()
    np.testing.assert_allclose(q[feasible, :, 1].reshape(-1, 6), whole.q.reshape(60, 5, 6)[feasible].reshape(-1, 6),
                               rtol=0, atol=1e-12)


def test_the_papers_plan_is_judged_on_the_joints_the_acquisition_commands():
    plan = paper_plan(10)
    q, ok = nominal_joints(NOMINAL, RIG, plan, strict=False)
    assert ok.all()
    sim = simulate(NOMINAL, RIG, seed=0, plan=plan, errors="none", noise=NoiseSettings.off())
    meas = sim.measurements
    acquired = meas.q.reshape(10, 5, 2, -1)      # rows are set, station O..D, pose
    assert np.abs(acquired - q).max() < 1e-6


def test_plan_cli_reports_progress_and_the_prediction(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    RIG.save(rig)
    out = tmp_path / "plan.toml"
    assert main(["plan", "--robot", "er3b-c30", "--rig", str(rig), "--out", str(out), "--sets", "4",
                 "--candidates", "100"]) == 0
    text, err = capsys.readouterr()
    assert "predicted error after base+TCP fit (mm)" in text
    assert "set 4 of 4 chosen" in err and "solving the IK" in err
    assert load_plan(out).n_sets == 4


def test_combined_on_a_planned_session_nears_the_noise_floor_on_random_robots(plan10):
    """Random robots (the benchmark's distribution), laser mounting and d6 unknown: after the base and
    TCP fit the PSD rig alone lands within 1.6 x the noise floor (bench_accuracy: 0.024-0.033 mm)."""
    for seed in SEEDS:
        sim, _, cal, v = run(plan10.plan, seed, errors="random",
                             world={"laser_offset_mm": (0.15, -0.1), "laser_tilt_deg": (0.05, 0.08)})
        floor = validate(NOMINAL, sim.world.robot, sim.tracker).summary()["registered_tool"]["calibrated"]["mean_mm"]
        after = v["registered_tool"]["calibrated"]["mean_mm"]
        assert after <= 1.6 * floor, (seed, after, floor)
        assert {"d6", "theta6", "theta1", "d1"} <= set(cal.unidentifiable())


def test_combined_planned_on_table1_reaches_tracker_class():
    _, _, _, v = run(shipped_plan(NOMINAL, RIG, 10), 0)
    assert v["registered_tool"]["calibrated"]["mean_mm"] <= 0.040


def test_rig_errors_the_user_does_not_know_are_estimated_or_harmless(plan10):
    """Plate radius 5 um off rig.toml, PSD1 0.05 mm off the table axis, the table 0.5 mm / 0.05 deg away
    from the plan: combined estimates PSD1's offset and stays near the noise floor."""
    world = {"radius_error_mm": 0.005, "psd1_offset_mm": (0.05, 0.0), "placement_error_mm": 0.5,
             "placement_tilt_deg": 0.05}
    for seed in SEEDS[:2]:
        sim, _, cal, v = run(plan10.plan, seed, errors="random", world=world)
        assert v["registered_tool"]["calibrated"]["mean_mm"] <= 0.045
        psd1 = cal.nuisance()["psd1"]
        assert psd1["psd1_offset_a_mm"] == pytest.approx(0.05, abs=0.01)
        assert abs(psd1["psd1_offset_b_mm"]) < 0.01


def test_cheap_table_the_closure_keeps_combined_on_target_while_pec_degrades(plan10):
    """A table with 0.05 deg indexing errors: combined estimates them (their sum is 0, the closure) and
    stays where it was; pec, which takes every interval as 90 deg, degrades."""
    cheap = replace(NoiseSettings(), indexing_sigma_rad=math.radians(0.05))
    for seed in SEEDS[:2]:
        _, _, cal, good = run(plan10.plan, seed)
        _, _, cal_c, bad_table = run(plan10.plan, seed, noise=cheap)
        g = good["registered_tool"]["calibrated"]["mean_mm"]
        c = bad_table["registered_tool"]["calibrated"]["mean_mm"]
        assert c <= 1.15 * g + 0.003, (seed, g, c)
        eps = cal_c.nuisance()["indexing"]
        assert max(abs(eps["eps_AB_deg"]), abs(eps["eps_BC_deg"]), abs(eps["eps_CD_deg"])) > 0.01
    pec_good = np.mean([run(None, s, method="pec")[3]["registered"]["calibrated"]["mean_mm"] for s in SEEDS])
    pec_cheap = np.mean([run(None, s, method="pec", noise=cheap)[3]["registered"]["calibrated"]["mean_mm"]
                         for s in SEEDS])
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

    def tool(v):
        return v["registered_tool"]["calibrated"]["mean_mm"]

    base = [tool(run(plan10.plan, s)[3]) for s in SEEDS]
    drifting = [run(plan10.plan, s, world=world) for s in SEEDS]
    with_model = [run(plan10.plan, s, world=world, drift=True) for s in SEEDS]
    worse = np.mean([tool(d[3]) for d in drifting])
    fixed = np.mean([tool(d[3]) for d in with_model])
    assert worse > np.mean(base) + 0.01
    assert fixed < worse and fixed < np.mean(base) * 1.1
    for _, _, cal, _ in with_model:
        rate = cal.nuisance()["laser"]["laser_drift_tx_deg_per_h"]
        assert rate == pytest.approx(0.1, rel=0.10)


def test_known_tool_length_and_mounting_reach_tracker_class_after_base_fit(plan10, known_tool):
    """With d6 known (a TCP measurement) and the laser mounting known, the registered figure itself
    (no TCP fit) is tracker class."""
    means = []
    for seed in SEEDS:
        _, _, _, v = run(plan10.plan, seed, errors=known_tool, fixed={"laser"})
        means.append(v["registered"]["calibrated"]["mean_mm"])
    assert np.mean(means) <= 0.04, means


def test_plan_sets_are_honoured_for_plan_objects_without_placements():
    """A plan without its own placements uses the rig's (the paper's plan)."""
    plan = Plan("x", paper_plan(2).sets)
    q, ok = nominal_joints(NOMINAL, RIG, plan)
    assert q.shape == (2, 5, 2, 6) and ok.all()


def test_the_plans_interval_is_the_spread_of_one_robots_predicted_error():
    """Objective.predicted_interval_mm: the 5th and 95th percentiles of sqrt(z^T W z) for z drawn from
    the posterior (M + P)^-1 (checked against 200 000 draws of z itself); the expected RMS,
    `predicted_mm`, lies inside; and the paper's plan, which rests on fewer directions, has the wider
    interval relative to its expected figure."""
    import numpy as np

    from perigon.planning import Objective

    rng = np.random.default_rng(3)
    a = rng.normal(size=(8, 8))
    marginal = a @ a.T * 4.0
    b = rng.normal(size=(8, 8))
    w = b @ b.T * 1e-4
    obj = Objective("I", np.arange(8), np.full(8, 0.5), w)
    lo, hi = obj.predicted_interval_mm(marginal)
    cov = np.linalg.inv(marginal + np.diag(np.full(8, 0.5)))
    z = rng.multivariate_normal(np.zeros(8), cov, size=200_000)
    brute = np.quantile(np.sqrt(np.einsum("ki,ij,kj->k", z, w, z)), (0.05, 0.95))
    np.testing.assert_allclose((lo, hi), brute, rtol=0.02)
    assert lo < obj.predicted_mm(marginal) < hi
    plan = shipped_plan(NOMINAL, RIG, 10)
    _, _, mine, (mlo, mhi) = plan_index(NOMINAL, RIG, plan, "I", detail=True)
    _, _, paper, (plo, phi) = plan_index(NOMINAL, RIG, paper_plan(10, alternate_wrist=True), "I", detail=True)
    assert mlo < mine < mhi and plo < paper < phi
    assert phi / plo > mhi / mlo
