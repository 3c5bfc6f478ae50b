"""The simulated rig and its acquisition procedure (issue 3's done-when, checked from the truth)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from perigon.errors import AcquisitionError
from perigon.model import load_robot
from perigon.plan import PlanSet, Plan, Target, paper_plan
from perigon.rig import STATIONS, default_rig, intersect_plane
from perigon.sim.acquire import acquire
from perigon.sim.run import simulate, write_simulation
from perigon.sim.tracker import sample_configurations
from perigon.sim.world import NoiseSettings, make_world

NOMINAL = load_robot("er3b-c30")
RIG = default_rig()


def true_hits(world, meas):
    """Where each recorded pose's TRUE beam (realised = recorded joints, noise off) meets its true PSD."""
    origin, direction = world.true_beams(meas.q, meas.time_s)
    center, u, v, n = world.psd_frame(meas.placement, meas.station, np.zeros(len(meas)))
    hit, _ = intersect_plane(origin, direction, n, center)
    return hit, center


def test_noise_free_truth_equals_nominal_hits_every_psd_centre():
    world = make_world(NOMINAL, RIG, "none", noise=NoiseSettings.off())
    meas = acquire(world, NOMINAL, paper_plan(4))
    hit, center = true_hits(world, meas)
    assert np.linalg.norm(hit - center, axis=1).max() < 1e-6
    # the stations are where the rig says: |OA| = ... = |OD| = R and the commanded angles
    o = center[meas.station == 0][0]
    pts = {k: center[meas.station == STATIONS.index(k)][0] for k in "ABCD"}
    for k, p in pts.items():
        assert abs(np.linalg.norm(p - o) - RIG.radius_mm) < 1e-9
    ang = [math.degrees(math.atan2(*(pts[k] - o)[[1, 0]])) % 360 for k in "ABCD"]
    assert np.allclose(ang, [0.0, 90.0, 180.0, 270.0], atol=1e-9)


def test_with_errors_true_beam_within_noise_but_nominal_beam_misses():
    world = make_world(NOMINAL, RIG, "paper-table1", seed=3)
    meas = acquire(world, NOMINAL, paper_plan(3), seed=3)
    # the servo centres the TRUE spot: realised joints = recorded + repeatability noise, so check
    # the recorded readings (the true spot seen by the PSD) and, separately, the true beam at the
    # recorded joints, which differs by the repeatability only (tens of um)
    assert np.abs(meas.uv).max() <= 1e-3
    hit, center = true_hits(world, meas)
    miss_true = np.linalg.norm(hit - center, axis=1)
    assert miss_true.max() < 0.05            # repeatability (0.02 mm class), not kinematic error
    # the nominal model's beam at the same joints misses by the sub-mm the Table 1 errors imply
    flange = NOMINAL.fk(meas.q)
    from perigon.rig import beam_lines

    o, d = beam_lines(flange, RIG.laser_offset_mm, RIG.laser_tilt)
    _, _, _, n = world.psd_frame(meas.placement, meas.station, np.zeros(len(meas)))
    hit_nom, _ = intersect_plane(o, d, n, center)
    miss_nom = np.linalg.norm(hit_nom - center, axis=1)
    assert 0.1 < np.median(miss_nom) < 2.0
    assert np.median(miss_nom) > 10 * np.median(miss_true)


def test_noise_off_true_beam_hits_centre_to_servo_tolerance_with_errors():
    world = make_world(NOMINAL, RIG, "paper-table1", noise=NoiseSettings.off())
    meas = acquire(world, NOMINAL, paper_plan(2))
    hit, center = true_hits(world, meas)
    assert np.linalg.norm(hit - center, axis=1).max() <= 1e-3 + 1e-9


def test_same_seed_same_bytes_and_other_seed_differs(tmp_path):
    a, b, c = (tmp_path / x for x in "abc")
    for out, seed in ((a, 5), (b, 5), (c, 6)):
        write_simulation(simulate(NOMINAL, RIG, sets=3, seed=seed, tracker_points=10), out)
    for name in ("measurements.csv", "tracker.csv", "tracker-calibration.csv", "truth.toml", "rig.toml", "plan.toml"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "measurements.csv").read_bytes() != (c / "measurements.csv").read_bytes()


def test_files_follow_the_contract(tmp_path):
    import tomllib

    write_simulation(simulate(NOMINAL, RIG, sets=2, seed=1, tracker_points=7), tmp_path)
    lines = (tmp_path / "measurements.csv").read_text().splitlines()
    assert lines[0].startswith("set,station,pose,q1,q2,q3,q4,q5,q6,u,v")
    assert len(lines) == 1 + 2 * 5 * 2
    assert [ln.split(",")[1] for ln in lines[1:11]] == ["O", "O", "A", "A", "B", "B", "C", "C", "D", "D"]
    assert (tmp_path / "tracker.csv").read_text().splitlines()[0] == "q1,q2,q3,q4,q5,q6,x,y,z"
    assert len((tmp_path / "tracker.csv").read_text().splitlines()) == 8
    truth = tomllib.loads((tmp_path / "truth.toml").read_text())
    assert truth["robot"]["convention"] == "dh" and len(truth["robot"]["joints"]) == 6
    assert set(truth["stations"]) == set(STATIONS)
    assert set(truth["laser"]) >= {"offset_mm", "tilt_deg"}
    assert "axis" in truth["table"] and len(truth["table"]["indexing_error_deg"]) == 4
    assert abs(sum(truth["table"]["indexing_error_deg"])) < 1e-12
    # the preset errors are in the truth file: d1 = 367.5 + 0.5
    assert truth["robot"]["joints"][0]["d"] == pytest.approx(368.0)
    rig = tomllib.loads((tmp_path / "rig.toml").read_text())
    assert rig["robot"] == "er3b-c30" and rig["table"]["radius_mm"] == 100.0


def test_unreachable_pose_names_set_and_station():
    far = replace(RIG, placements=(replace(RIG.placements[0], center=np.array([1500.0, 0.0, 0.0])),))
    world = make_world(NOMINAL, far, "none", noise=NoiseSettings.off())
    with pytest.raises(AcquisitionError, match=r"set 1, station O: .*unreachable"):
        acquire(world, NOMINAL, paper_plan(1))


def test_spot_outside_aperture_is_an_error_naming_the_station():
    # the user's rig says the table is 6 mm from where it really is: the first spot misses the PSD
    world = make_world(NOMINAL, RIG, "none", noise=NoiseSettings.off())
    moved = replace(world, placements=(replace(RIG.placements[0], center=RIG.placements[0].center + [6.0, 0, 0]),))
    with pytest.raises(AcquisitionError, match=r"set 1, station O, pose 1: the spot is outside the PSD aperture"):
        acquire(moved, NOMINAL, paper_plan(1))


def test_servo_that_cannot_converge_is_reported():
    from perigon.sim.acquire import ServoSettings

    world = make_world(NOMINAL, RIG, "paper-table1", noise=NoiseSettings.off())
    with pytest.raises(AcquisitionError, match=r"did not converge"):
        acquire(world, NOMINAL, paper_plan(1), servo=ServoSettings(tol_mm=1e-3, max_iter=0))


def test_indexing_errors_move_the_stations_and_sum_to_zero():
    world = make_world(NOMINAL, RIG, "none", noise=replace(NoiseSettings.off(), indexing_sigma_rad=math.radians(0.05)),
                       seed=2)
    assert abs(world.indexing_error.sum()) < 1e-15
    assert np.abs(world.indexing_error).max() > math.radians(0.005)
    ang = world.station_angles()
    intervals = np.diff(np.concatenate((ang, [ang[0] + 2 * math.pi])))
    assert np.allclose(intervals, math.pi / 2 + world.indexing_error)


def test_laser_mounting_error_changes_where_the_beam_goes():
    world = make_world(NOMINAL, RIG, "none", laser_offset_mm=(0.2, -0.1), laser_tilt_deg=(0.1, 0.0))
    q = NOMINAL.ik(NOMINAL.fk(np.radians([[0, -60, -10, 0, -70, 0]])), np.zeros(6)).q
    o, d = world.true_beams(q, np.zeros(1))
    flange = NOMINAL.fk(q)[0]
    assert np.allclose(o[0], flange[:3, 3] + flange[:3, :3] @ [0.2, -0.1, 0.0])
    tx = math.radians(0.1)
    assert np.allclose(d[0], flange[:3, :3] @ [0.0, -math.sin(tx), math.cos(tx)])


def test_repeatability_model_matches_the_er3b_c30_specification():
    """ISO 9283 RP = mean distance + 3 std over 30 returns; median over the workspace ~ 0.02 mm."""
    rng = np.random.default_rng(0)
    q = sample_configurations(NOMINAL, 40, rng)
    sigma = NoiseSettings().joint_rad
    rps = []
    for qi in q:
        p = NOMINAL.fk(qi + sigma * rng.standard_normal((30, 6)))[:, :3, 3]
        dist = np.linalg.norm(p - p.mean(axis=0), axis=1)
        rps.append(dist.mean() + 3 * dist.std(ddof=1))
    assert 0.015 < np.median(rps) < 0.025


def test_tracker_points_spread_and_noise_level():
    sim = simulate(NOMINAL, RIG, sets=1, seed=4, tracker_points=50)
    p = sim.tracker.xyz
    assert np.ptp(p, axis=0).min() > 200.0          # spread over the workspace, not a cluster
    assert p[:, 2].min() > 50.0
    err = np.linalg.norm(p - sim.world.robot.fk(sim.tracker.q)[:, :3, 3], axis=1)
    assert 0.005 < err.mean() < 0.05                # tracker + repeatability noise, tens of um


def test_plan_targets_are_data(tmp_path):
    """A tilted beam and a second placement come from the plan alone."""
    rig2 = replace(RIG, placements=RIG.placements + (replace(RIG.placements[0], center=np.array([300.0, 150.0, 0.0])),))
    t = tuple(Target(station=k, roll=0.3, tilt=math.radians(10), tilt_azimuth=1.0, standoffs=(150.0, 190.0))
              for k in STATIONS)
    plan = Plan("custom", (PlanSet(0, t), PlanSet(1, t)))
    world = make_world(NOMINAL, rig2, "none", noise=NoiseSettings.off())
    meas = acquire(world, NOMINAL, plan)
    assert set(meas.placement.tolist()) == {0, 1}
    hit, center = true_hits(world, meas)
    assert np.linalg.norm(hit - center, axis=1).max() < 1e-6
    flange = NOMINAL.fk(meas.q)
    z = flange[:, :3, 2]
    assert np.allclose(np.degrees(np.arccos(-z[:, 2])), 10.0, atol=1e-6)


def test_random_robot_follows_the_written_distribution_and_the_seed():
    from perigon.sim.world import RANDOM_ANGLE_DEG, RANDOM_LENGTH_MM, random_robot

    deltas = []
    for seed in range(40):
        true = random_robot(NOMINAL, seed)
        deltas.append(true.vector() - NOMINAL.vector())
    d = np.array(deltas)
    names = NOMINAL.param_names()
    length = np.array([NOMINAL.is_length(n) for n in names])
    beta = np.array([n.startswith("beta") for n in names])
    assert np.abs(d[:, length]).max() <= RANDOM_LENGTH_MM
    assert np.abs(d[:, length]).max() > 0.9 * RANDOM_LENGTH_MM        # uniform, reaches the ends
    angles = ~length & ~beta
    assert np.degrees(np.abs(d[:, angles])).max() <= RANDOM_ANGLE_DEG
    assert np.degrees(np.abs(d[:, angles])).max() > 0.9 * RANDOM_ANGLE_DEG
    # beta only where the model has one (joints 2 and 3 of the ER3B-C30 are parallel)
    used_beta = [n for n, col in zip(names, np.any(d != 0, axis=0)) if n.startswith("beta") and col]
    assert used_beta == ["beta2"]
    np.testing.assert_array_equal(random_robot(NOMINAL, 3).vector(), random_robot(NOMINAL, 3).vector())
    assert not np.array_equal(random_robot(NOMINAL, 3).vector(), random_robot(NOMINAL, 4).vector())
    world = make_world(NOMINAL, RIG, "random", seed=3)
    np.testing.assert_array_equal(world.robot.vector(), random_robot(NOMINAL, 3).vector())


def test_read_psd_on_known_frames_is_read_psd():
    world = make_world(NOMINAL, RIG, seed=4, laser_drift_deg_per_h=(0.01, -0.02))
    rng = np.random.default_rng(5)
    q = rng.uniform(-0.5, 0.5, (7, 6))
    placement, station = np.zeros(7, int), np.array([0, 1, 2, 3, 4, 1, 2])
    repeat, time_s, noise = rng.normal(0, 1e-5, 7), np.arange(7) * 15.0, rng.normal(0, 1e-3, (7, 2))
    frames = world.psd_frame(placement, station, repeat)
    np.testing.assert_array_equal(world.read_psd_frames(q, frames, time_s, noise),
                                  world.read_psd(q, placement, station, repeat, time_s, noise))
