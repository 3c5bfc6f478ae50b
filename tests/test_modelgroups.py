"""Parameter groups beyond geometry: exact Jacobians, recovery on simulated robots (seeded random
robots and Table 1), no harm where the truth has no such effect, the model file round trip."""
from __future__ import annotations

import math

import numpy as np
import pytest

from perigon.calibrate import Session
from perigon.constraints.groups import DRIFT, JOINT_MODEL, TrackerWithGroups
from perigon.constraints.tracker import TrackerPositions
from perigon.identify import Problem
from perigon.measurements import TrackerPoints
from perigon.model import load_robot
from perigon.modelgroups import (calibrate_tracker, corrected_joints, drift_knots, hat_basis, joint_terms,
                                 parse_model, without_zero_terms)
from perigon.sim.tracker import sample_configurations
from perigon.sim.world import random_robot, robot_errors
from perigon.validate import tool_registered_errors

TOOL = np.array([20.0, -10.0, 60.0])
NOISE_MM = 0.01


def _truth(kind: str, seed: int):
    nominal = load_robot("er3b-c30")
    true = robot_errors(nominal, "paper-table1") if kind == "table1" else random_robot(nominal, seed)
    return nominal, true


def _measure(true, nominal, q, rng, *, coef=None, terms=None, frame_drift=None, time=None):
    """Tracker readings (tracker frame = a rotated, shifted base frame) of a robot whose joints deflect
    by terms/coef (the truth's compliance) and whose tracker frame drifts (rad, mm per knot)."""
    q_true = q if terms is None else q + terms.features(nominal, q) @ coef
    f = true.fk(q_true)
    p = f[:, :3, 3] + f[:, :3, :3] @ TOOL
    if frame_drift is not None:
        knots, values = frame_drift
        from perigon.modelgroups import apply_drift

        # the measured points move by the inverse drift (the model moves them back)
        from perigon.modelgroups import knot_centres

        b = hat_basis(time, knots)
        p = apply_drift(p, b, -values, knot_centres(b, p))
    c, s = math.cos(0.3), math.sin(0.3)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    xyz = (p - np.array([1500.0, -200.0, 300.0])) @ rot        # tracker = rot^T (base - t)
    return TrackerPoints(q=q, xyz=xyz + NOISE_MM * rng.standard_normal(xyz.shape))


def _held_out(cal, nominal, points):
    q = corrected_joints(cal.model, points.q, nominal=nominal)
    e, _ = tool_registered_errors(cal.model, TrackerPoints(q=q, xyz=points.xyz), cal.extra["tracker_tool_mm"])
    return float(np.sqrt(np.mean(e ** 2)))


def test_parse_model():
    assert parse_model(None) == ()
    assert parse_model("geometric") == ()
    assert parse_model("drift+compliance") == ("compliance", "drift")
    with pytest.raises(ValueError, match="unknown group"):
        parse_model("geometric+thermal")


def test_jacobian_of_every_block_matches_finite_differences():
    nominal, true = _truth("random", 3)
    rng = np.random.default_rng(1)
    q = sample_configurations(nominal, 25, rng)
    points = _measure(true, nominal, q, rng)
    terms = without_zero_terms(joint_terms(nominal, ("compliance", "harmonics"), gravity=(0.1, 0.0, -1.0),
                                           tip_mm=TOOL), nominal, q)
    assert "c4_wrist" not in terms.names and "c2_wrist" in terms.names     # the wrist centre is on axis 4
    time = np.arange(25, dtype=float)
    inner = TrackerPositions(points, nominal, tool_mm=TOOL * 0.9)
    con = TrackerWithGroups(inner, nominal, terms=terms, time=time, knots=np.array([0.0, 10.0, 24.0]))
    prob = Problem(nominal, [con], nominal.param_names())
    x = prob.x0.copy()
    rng2 = np.random.default_rng(7)
    x += prob.typical * rng2.uniform(-3, 3, prob.n)            # away from the start, every block moved
    _, jac = prob.evaluate(x)
    fd = np.zeros_like(jac)
    for k in range(prob.n):
        h = prob.typical[k] * 1e-3
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        fd[:, k] = (prob.evaluate(xp, jacobian=False)[0] - prob.evaluate(xm, jacobian=False)[0]) / (2 * h)
    scale = np.abs(fd).max(axis=0) + 1e-12
    worst = np.max(np.abs(jac - fd) / scale)
    assert worst < 1e-5, worst
    for block in (JOINT_MODEL, DRIFT, "tracker_frame", "tracker_tool", "robot"):
        o = prob.offsets[block]
        assert np.abs(jac[:, o]).max() > 0 or block == DRIFT


# a compliance that a mid-size arm could have: shoulder 0.3 deg per m of lever of the wrist's weight, etc.
TRUE_COMPLIANCE = {"c2_wrist": 0.3, "c2_tip": 0.1, "c3_wrist": 0.15, "c5_tip": 0.2}


@pytest.mark.parametrize("kind,seed", [("table1", 0), ("random", 0), ("random", 1), ("random", 2)])
def test_compliance_is_found_and_earns_its_place_on_held_out_points(kind, seed):
    nominal, true = _truth(kind, seed)
    terms = joint_terms(nominal, ("compliance",), gravity=(0.0, 0.0, -1.0), tip_mm=TOOL)
    coef = np.radians([TRUE_COMPLIANCE.get(n, 0.0) for n in terms.names])
    rng = np.random.default_rng(np.random.SeedSequence([seed, 13]))
    q = sample_configurations(nominal, 160, rng)
    pts = _measure(true, nominal, q, rng, coef=coef, terms=terms)
    train = TrackerPoints(q=pts.q[:100], xyz=pts.xyz[:100])
    test = TrackerPoints(q=pts.q[100:], xyz=pts.xyz[100:])
    session = Session(nominal=nominal, nominal_id="er3b-c30", tracker=train)
    geo = calibrate_tracker(session, groups=(), tool_mm=(0.0, 0.0, 0.0))
    comp = calibrate_tracker(session, groups=("compliance",), tool_mm=(0.0, 0.0, 0.0), gravity=(0.0, 0.0, -1.0))
    e_geo, e_comp = _held_out(geo, nominal, test), _held_out(comp, nominal, test)
    assert e_geo > 0.1                     # the geometry alone cannot explain a compliance
    assert e_comp < 0.05 and e_comp < 0.25 * e_geo, (e_geo, e_comp)
    # the deflection the model puts on each joint is the true one (single coefficients of weights on one
    # line of the arm trade off against each other; their sum over the workspace is what is determined)
    true_dq = terms.features(nominal, test.q) @ coef
    got_dq = corrected_joints(comp.model, test.q, nominal=nominal) - test.q
    assert np.sqrt(np.mean((got_dq - true_dq) ** 2)) < 0.1 * np.sqrt(np.mean(true_dq ** 2))


@pytest.mark.parametrize("kind,seed", [("table1", 0), ("random", 4), ("random", 5)])
def test_compliance_does_not_make_a_stiff_robot_worse(kind, seed):
    nominal, true = _truth(kind, seed)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 14]))
    q = sample_configurations(nominal, 160, rng)
    pts = _measure(true, nominal, q, rng)
    train = TrackerPoints(q=pts.q[:100], xyz=pts.xyz[:100])
    test = TrackerPoints(q=pts.q[100:], xyz=pts.xyz[100:])
    session = Session(nominal=nominal, nominal_id="er3b-c30", tracker=train)
    geo = calibrate_tracker(session, groups=())
    comp = calibrate_tracker(session, groups=("compliance",), gravity=(0.0, 0.0, -1.0))
    e_geo, e_comp = _held_out(geo, nominal, test), _held_out(comp, nominal, test)
    assert e_comp < 1.2 * e_geo + 0.002, (e_geo, e_comp)
    assert e_geo < 0.05


def test_drift_of_the_tracker_frame_is_followed():
    nominal, true = _truth("random", 6)
    rng = np.random.default_rng(66)
    q = sample_configurations(nominal, 240, rng)
    time = np.arange(240, dtype=float)
    knots = drift_knots(time, 60.0)
    values = np.zeros((knots.size, 6))
    values[0] = [3e-4, -2e-4, 1e-4, 0.4, -0.3, 0.2]           # settling: large at the start, zero at the end
    values[1] = [1e-4, -1e-4, 0.0, 0.15, -0.1, 0.05]
    pts = _measure(true, nominal, q, rng, frame_drift=(knots, values), time=time)
    train_mask = np.arange(240) % 3 != 2
    from perigon.trackerdata import TrackerData

    data = TrackerData(points=TrackerPoints(q=pts.q[train_mask], xyz=pts.xyz[train_mask]),
                       names=[str(i) for i in np.flatnonzero(train_mask)], time=time[train_mask],
                       time_axis="pose number", units="", source="sim")
    test = TrackerData(points=TrackerPoints(q=pts.q[~train_mask], xyz=pts.xyz[~train_mask]),
                       names=[str(i) for i in np.flatnonzero(~train_mask)], time=time[~train_mask],
                       time_axis="pose number", units="", source="sim")
    session = Session(nominal=nominal, nominal_id="er3b-c30", tracker=data.points)
    geo = calibrate_tracker(session, groups=(), data=data)
    dr = calibrate_tracker(session, groups=("drift",), data=data, drift_step=60.0)
    from perigon.modelgroups import drift_corrected_xyz

    xyz, why = drift_corrected_xyz(dr.model, test)
    assert xyz is not None, why
    e_geo = _held_out(geo, nominal, test.points)
    e_dr = _held_out(dr, nominal, TrackerPoints(q=test.points.q, xyz=xyz))
    assert e_geo > 0.1 and e_dr < 0.05, (e_geo, e_dr)
    got = np.array(dr.extra["model_groups"]["drift"]["translation_mm"])
    assert np.allclose(got[0], values[0, 3:], atol=0.05)


def test_groups_survive_the_model_file(tmp_path):
    nominal, true = _truth("random", 8)
    terms = joint_terms(nominal, ("compliance",), gravity=(0.0, 0.0, -1.0), tip_mm=TOOL)
    coef = np.radians([TRUE_COMPLIANCE.get(n, 0.0) for n in terms.names])
    rng = np.random.default_rng(8)
    q = sample_configurations(nominal, 80, rng)
    pts = _measure(true, nominal, q, rng, coef=coef, terms=terms)
    cal = calibrate_tracker(Session(nominal=nominal, nominal_id="er3b-c30", tracker=pts),
                            groups=("compliance", "harmonics"), tool_mm=TOOL, gravity=(0.0, 0.0, -1.0))
    path = tmp_path / "m.toml"
    cal.model.save(path)
    loaded = load_robot(path)
    con = cal.problem.constraints[0]
    expected = con.corrected_q(cal.problem.state_values(cal.solution.x))
    assert np.allclose(corrected_joints(loaded, pts.q, source=str(path)), expected, atol=1e-10)
    assert loaded.calibration["model_groups"]["model"] == "geometric+compliance+harmonics"
    assert "tracker_frame" in loaded.calibration
