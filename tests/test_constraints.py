"""Every constraint's analytic Jacobian against central finite differences, for every block."""
from __future__ import annotations

import math

import numpy as np
import pytest

from perigon.calibrate import Session, build_constraints
from perigon.constraints.base import ROBOT, State
from perigon.constraints.pec import INTERVALS, PecAngles
from perigon.constraints.pec_paper import g_and_h
from perigon.constraints.spots import BeamSpots
from perigon.identify import Problem, default_candidates
from perigon.model import load_robot
from perigon.rig import default_rig
from perigon.sim.run import simulate
from perigon.sim.world import NoiseSettings

NOMINAL = load_robot("er3b-c30")
RIG = default_rig()
SIM = simulate(NOMINAL, RIG, sets=3, seed=11, tracker_points=12)
SESSION = Session(nominal=NOMINAL, nominal_id="er3b-c30", rig=RIG, measurements=SIM.measurements,
                  tracker=SIM.tracker_calibration)


def fd_check(problem: Problem, x: np.ndarray, h_len=1e-4, h_ang=1e-4, tol=1e-6, atol=1e-6):
    """Central differences on the whitened residuals. Steps are large enough that round-off (the
    residuals are whitened by sigmas of a few um) stays below ``atol``; truncation error is O(h^2).
    Each column must agree to ``tol`` relative to its largest entry plus ``atol`` (whitened units)."""
    _, jac = problem.evaluate(x)
    worst = 0.0
    for k in range(problem.n):
        h = h_len if problem.units[k] == "mm" else h_ang
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        fd = (problem.evaluate(xp, False)[0] - problem.evaluate(xm, False)[0]) / (2 * h)
        err = np.abs(fd - jac[:, k]).max()
        bound = tol * np.abs(jac[:, k]).max() + atol
        worst = max(worst, err / bound)
        assert err <= bound, (problem.names[k], err, np.abs(jac[:, k]).max())
    return worst


def perturbed(problem: Problem, rng) -> np.ndarray:
    """A random point away from the nominal (so no derivative is checked only at a special value)."""
    x = problem.x0 + problem.typical * rng.normal(0.0, 3.0, problem.n)
    return x


@pytest.mark.parametrize("method", ["pec", "radius", "tracker", "combined"])
def test_jacobians_match_finite_differences(method):
    cons = build_constraints(method, SESSION)
    problem = Problem(NOMINAL, cons, default_candidates(NOMINAL) + [f"beta{j}" for j in (1, 3, 4, 5)])
    rng = np.random.default_rng(1)
    fd_check(problem, perturbed(problem, rng))


def test_spots_with_laser_plane_and_drift_blocks():
    spots = BeamSpots(SIM.measurements, RIG, NOMINAL, plane_mode="placement", laser_free=True, plane_free=True,
                      drift=True)
    problem = Problem(NOMINAL, [PecAngles(spots, RIG, indexing_free=True)], default_candidates(NOMINAL))
    rng = np.random.default_rng(2)
    x = perturbed(problem, rng)
    fd_check(problem, x)


def test_pec_residual_is_the_exact_angle_deviation():
    """At the truth, noise off, the pec residual of each interval equals the table's indexing error."""
    sim = simulate(NOMINAL, RIG, sets=2, seed=3, noise=NoiseSettings.off(), errors="paper-table1",
                   world_options={"indexing_error_deg": [0.02, -0.01, 0.005, -0.015]})
    spots = BeamSpots(sim.measurements, RIG, NOMINAL, plane_mode="set")
    pec = PecAngles(spots, RIG)
    vals = {b: b.x0 for b in pec.blocks()}
    state = State(robot=sim.world.robot, values=vals, want_jacobian=False)
    r, _ = pec.evaluate(state)
    assert len(INTERVALS) == 4
    expected = np.tile(np.radians([0.02, -0.01, 0.005, -0.015]), 2)
    assert np.allclose(r, expected, atol=2e-7)          # 1 um servo tolerance over R = 100 mm
    # and the four angles of a set always add up to 360 deg: the closure alone carries nothing
    assert abs(r[:4].sum()) < 1e-12


def test_printed_paper_equations_vanish_at_sixty_degrees_not_ninety():
    """H of eq. (11) is |AB|^2 - 2 OA.OB: 2 R^2 at the rig's right angles (so eqs. 10-14 push away)."""
    spots = BeamSpots(SIM.measurements, RIG, NOMINAL, plane_mode="set")
    vals = {b: b.x0 for b in spots.blocks()}
    cols = np.arange(30)
    _, h = g_and_h(spots, SIM.world.robot, vals, cols)
    assert np.allclose(h, 2 * RIG.radius_mm ** 2, rtol=1e-3)
    # G is minus the derivative of H: check one column by finite differences
    g, h0 = g_and_h(spots, NOMINAL, vals, cols)
    k = NOMINAL.param_index("a2")
    vec = NOMINAL.vector()
    vec[k] += 1e-5
    _, h1 = g_and_h(spots, NOMINAL.with_vector(vec), vals, cols)
    assert np.allclose(-(h1 - h0) / 1e-5, g[:, k], rtol=1e-3, atol=1e-6)


def test_tracker_with_known_frame_residual_is_zero_at_truth_without_noise():
    sim = simulate(NOMINAL, RIG, sets=1, seed=0, noise=NoiseSettings.off(), tracker_points=20)
    ses = Session(nominal=NOMINAL, nominal_id="er3b-c30", rig=RIG, tracker=sim.tracker_calibration)
    cons = build_constraints("tracker", ses, tracker_frame="known")
    vals = {b: b.x0 for b in cons[0].blocks()}
    r, _ = cons[0].evaluate(State(robot=sim.world.robot, values=vals, want_jacobian=False))
    assert np.abs(r).max() < 1e-9
    r_nom, _ = cons[0].evaluate(State(robot=NOMINAL, values=vals, want_jacobian=False))
    assert np.abs(r_nom).max() > 0.3


def table_truth_values(con, sim):
    """The table-geometry blocks at the simulated truth (plane tilts and offset, table shift and zero
    angle per placement, PSD1 offset, radius, indexing errors, laser mounting)."""
    spots, w = con.spots, sim.world
    vals = {b: b.x0.copy() for b in con.blocks()}
    for p, (nominal_pl, true_pl) in enumerate(zip(RIG.placements, w.placements)):
        n0, ea, eb = spots.n0_group[p], spots.ea_group[p], spots.eb_group[p]
        axis = true_pl.axis
        a, b = axis @ ea / (axis @ n0), axis @ eb / (axis @ n0)
        h = axis @ (true_pl.center - nominal_pl.center)
        e1 = nominal_pl.zero_direction - (nominal_pl.zero_direction @ axis) * axis
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        shift = true_pl.center - nominal_pl.center - h * axis
        gamma = math.atan2(true_pl.zero_direction @ e2, true_pl.zero_direction @ e1)
        vals[spots.plane][3 * p:3 * p + 3] = (a, b, h)
        vals[con.table][3 * p:3 * p + 3] = (shift @ e1, shift @ e2, gamma)
    vals[con.psd1][:] = w.psd1_offset_mm
    vals[con.radius][:] = w.radius_mm
    vals[con.indexing][:] = w.indexing_error[:3]
    vals[spots.laser][:4] = (*w.laser_offset_mm, *w.laser_tilt)
    return vals


def test_table_geometry_is_zero_for_the_truth_and_not_for_the_nominal():
    """Every recorded spot lies on its PSD's true centre (to the servo's 1 um), with the rig off in
    every way the estimator models: placement shift and tilt, radius, PSD1 off the axis, indexing."""
    from perigon.constraints.table import TableGeometry

    world = {"placement_error_mm": 0.3, "placement_tilt_deg": 0.05, "radius_error_mm": 0.01,
             "psd1_offset_mm": (0.04, -0.03), "laser_offset_mm": (0.1, -0.05), "laser_tilt_deg": (0.05, 0.02)}
    sim = simulate(NOMINAL, RIG, sets=3, seed=4, errors="random", noise=NoiseSettings.off(), world_options=world)
    spots = BeamSpots(sim.measurements, RIG, NOMINAL, plane_mode="placement", laser_free=True, plane_free=True)
    con = TableGeometry(spots, RIG, NOMINAL)
    vals = table_truth_values(con, sim)
    r_true, _ = con.evaluate(State(robot=sim.world.robot, values=vals, want_jacobian=False))
    nominal_vals = {b: b.x0 for b in con.blocks()}
    r_nom, _ = con.evaluate(State(robot=NOMINAL, values=nominal_vals, want_jacobian=False))
    assert np.abs(r_true).max() < 2e-3          # the servo's 1 um tolerance, nothing else
    assert np.abs(r_nom).max() > 0.05
    assert r_true.size == 2 * len(sim.measurements)


def test_table_geometry_whitening_counts_each_pose_once():
    """Whitened by each pose's own covariance (the joint noise through the spot's joint Jacobian, plus
    the PSD noise), simulated noise gives whitened residuals of unit variance at the truth."""
    from perigon.constraints.table import TableGeometry

    sim = simulate(NOMINAL, RIG, sets=20, seed=6, errors="random")
    spots = BeamSpots(sim.measurements, RIG, NOMINAL, plane_mode="placement", laser_free=True, plane_free=True)
    con = TableGeometry(spots, RIG, NOMINAL)
    r, _ = con.evaluate(State(robot=sim.world.robot, values=table_truth_values(con, sim), want_jacobian=False))
    z = con.whiten(r)
    assert 0.8 < np.std(z) < 1.2, np.std(z)


def test_robot_block_jacobian_uses_every_parameter_column():
    cons = build_constraints("tracker", SESSION)
    problem = Problem(NOMINAL, cons, default_candidates(NOMINAL))
    _, jac = problem.evaluate(problem.x0)
    cols = [problem.names.index(n) for n in ("a2", "d4", "alpha2", "theta3")]
    assert np.all(np.linalg.norm(jac[:, cols], axis=0) > 1.0)
    assert problem.names[: 5 * 6] == NOMINAL.param_names()
    assert ROBOT in problem.offsets and problem.offsets[ROBOT] == 0
    assert math.isclose(problem.typical[problem.names.index("a1")], 0.1)


@pytest.mark.parametrize("method", ["pec", "radius", "tracker", "combined"])
def test_kept_intermediates_give_the_fresh_evaluation(method):
    """What an evaluation keeps for the next (the residual-only evaluation's spots, stations and
    angles for a Jacobian at the same point; the normals and table frame of the last plane values)
    gives the very numbers a fresh problem computes, along a solver-like sequence of points."""
    rng = np.random.default_rng(5)
    cands = default_candidates(NOMINAL)
    kept = Problem(NOMINAL, build_constraints(method, SESSION), cands)
    x0 = perturbed(kept, rng)
    x1 = x0.copy()
    x1[kept.robot.size:] += 0.5 * kept.typical[kept.robot.size:] * rng.normal(size=kept.n - kept.robot.size)
    steps = [(x0, False, True), (x0, True, True), (x1, False, True), (x1, True, False), (x0, False, True),
             (x1, True, True), (x0, True, True)]
    for x, jacobian, robot_jacobian in steps:
        fresh = Problem(NOMINAL, build_constraints(method, SESSION), cands)
        r_kept, j_kept = kept.evaluate(x, jacobian=jacobian, robot_jacobian=robot_jacobian)
        r_new, j_new = fresh.evaluate(x, jacobian=jacobian, robot_jacobian=robot_jacobian)
        assert np.array_equal(r_kept, r_new)
        assert (j_kept is None) == (j_new is None)
        if jacobian:
            assert np.array_equal(j_kept, j_new)


def test_group_columns_scatter_each_row_into_its_group():
    from perigon.constraints.base import GroupColumns

    rng = np.random.default_rng(2)
    group = rng.integers(0, 4, 9)
    d = rng.normal(size=(9, 3))
    ref = np.zeros((9, 12))
    np.put_along_axis(ref, 3 * group[:, None] + np.arange(3), d, axis=1)
    scatter = GroupColumns(group, 3, 4)
    assert np.array_equal(scatter(d), ref)
    assert np.array_equal(scatter(np.asfortranarray(d)), ref)       # any memory layout of the rows



def test_kept_spot_covariance_is_the_computed_one_and_never_stale():
    """The spot covariance kept across spots of the same poses (pec, radius and combined each build
    their own) is the very array a fresh computation gives; other joints, another starting laser
    tilt, other noise or another robot object (even with the same numbers) are computed anew."""
    from dataclasses import replace

    from perigon.constraints import spots as spots_module

    cache = spots_module._SPOT_COVARIANCES
    noise = (RIG.noise.joint_sigma_rad, RIG.noise.psd_sigma_mm)

    def spots(meas=SIM.measurements, rig=RIG):
        return BeamSpots(meas, rig, NOMINAL, plane_mode="placement")

    def fresh(s, robot, js, ps):
        cache.clear()
        return s.spot_covariance(robot, js, ps)

    first = fresh(spots(), NOMINAL, *noise)
    kept = spots().spot_covariance(NOMINAL, *noise)
    assert np.array_equal(kept, first) and not kept.flags.writeable
    other = simulate(NOMINAL, RIG, sets=3, seed=12, tracker_points=0).measurements
    tilted = replace(RIG, laser_tilt=(RIG.laser_tilt[0] + 2e-2, RIG.laser_tilt[1]))
    twin = replace(NOMINAL)
    variants = [(spots(other), NOMINAL, *noise), (spots(rig=tilted), NOMINAL, *noise),
                (spots(), NOMINAL, 2 * noise[0], noise[1]), (spots(), twin, *noise)]
    for s, robot, js, ps in variants:
        fresh(spots(), NOMINAL, *noise)              # the first one is kept when the variant is asked for
        got = s.spot_covariance(robot, js, ps)
        assert len(cache) == 2                       # computed anew, not served from the first entry
        assert np.array_equal(got, fresh(s, robot, js, ps))
        if robot is NOMINAL:
            assert not np.array_equal(got, first)
    cache.clear()
