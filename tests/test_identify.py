"""Identification: recovery on noise-free data, identifiability reports, uncertainty honesty."""
from __future__ import annotations

import numpy as np
import pytest

from perigon.calibrate import Session, build_constraints, calibrate
from perigon.constraints.base import ROBOT
from perigon.errors import InputError
from perigon.identify import (PAPER_PARAMS, Problem, default_candidates, parse_params, select_nuisance,
                              select_parameters)
from perigon.model import load_robot
from perigon.rig import default_rig
from perigon.sim.run import simulate
from perigon.sim.tracker import measure, sample_configurations
from perigon.sim.world import NoiseSettings
from perigon.validate import position_errors

NOMINAL = load_robot("er3b-c30")
RIG = default_rig()


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """Noise off; the true robot is paper Table 1 with d3's error carried by d2 (joints 2 and 3 are
    parallel, so only their sum is identifiable: with d3 at nominal the truth lies exactly in the
    identifiable subspace)."""
    from perigon.sim.world import robot_errors

    true = robot_errors(NOMINAL, "paper-table1")
    vec = true.vector()
    names = NOMINAL.param_names()
    vec[names.index("d2")] += vec[names.index("d3")] - NOMINAL.vector()[names.index("d3")]
    vec[names.index("d3")] = NOMINAL.vector()[names.index("d3")]
    path = tmp_path_factory.mktemp("truth") / "true.toml"
    true.with_vector(vec).save(path)
    sim = simulate(NOMINAL, RIG, sets=10, seed=1, noise=NoiseSettings.off(), tracker_points=50, errors=str(path))
    ses = Session(nominal=NOMINAL, nominal_id="er3b-c30", rig=RIG, measurements=sim.measurements,
                  tracker=sim.tracker_calibration)
    return sim, ses


@pytest.fixture(scope="module")
def noisy():
    sim = simulate(NOMINAL, RIG, sets=10, seed=2)
    ses = Session(nominal=NOMINAL, nominal_id="er3b-c30", rig=RIG, measurements=sim.measurements,
                  tracker=sim.tracker_calibration)
    return sim, ses


def test_tracker_recovers_the_truth_in_the_identifiable_subspace(clean):
    """--prior none and the reflector known (at the flange, as simulated): the exact algebra."""
    sim, ses = clean
    cal = calibrate(ses, "tracker", prior="none", fixed={"tool"})
    assert cal.solution.converged
    assert cal.residual_rms < 1e-9
    # everything a flange position can show is the truth: new configurations, registered
    rng = np.random.default_rng(7)
    q = sample_configurations(NOMINAL, 200, rng)
    pts = measure(sim.world, q, rng)
    assert position_errors(cal.model, pts, registered=True).max() < 1e-6
    # and every identified parameter is the true one to 1e-6 (theta1 and d1 are absorbed by the
    # estimated tracker frame; the rest of what is dropped has no effect on a flange position)
    names = NOMINAL.param_names()
    true, est = sim.world.robot.vector(), cal.model.vector()
    free = cal.free_names()
    assert len(free) >= 17
    for n in free:
        k = names.index(n)
        assert abs(est[k] - true[k]) < 1e-6, n


def test_tracker_with_the_prior_and_the_reflector_free_still_places_the_tool_point(clean):
    """Default prior, reflector offset estimated: noise-free data pin every position after the base
    and TCP fit to well below a micrometre, though the last link's parameters now stay at the prior."""
    from perigon.validate import tool_registered_errors

    sim, ses = clean
    cal = calibrate(ses, "tracker")
    assert cal.solution.converged
    rng = np.random.default_rng(7)
    q = sample_configurations(NOMINAL, 200, rng)
    pts = measure(sim.world, q, rng)
    errors, _ = tool_registered_errors(cal.model, pts)
    assert errors.max() < 0.005          # the prior's pull on noise-free data: a few um (noise floor 0.023 mm)
    assert {"a6", "d6", "theta6"} <= set(cal.unidentifiable())
    assert "reflector" in dict(cal.dropped())["d6"]


def test_pec_drives_its_residual_to_zero_and_matches_the_truth_projection(clean):
    sim, ses = clean
    cal = calibrate(ses, "pec", prior="none")
    assert cal.solution.converged
    # table indexing errors are part of the (noise-free) world: a few thousandths of a degree
    cons = build_constraints("pec", ses)
    problem = Problem(NOMINAL, cons, default_candidates(NOMINAL))
    r_fit = problem.raw_residuals(cal.solution.x)[0]
    r_nom = problem.raw_residuals(problem.x0)[0]
    assert np.sqrt(np.mean(r_fit ** 2)) < 0.05 * np.sqrt(np.mean(r_nom ** 2))
    # first-order check: the identified change equals the least-squares projection of the true
    # error onto the kept columns (J_K^+ J delta_true)
    _, jac = problem.evaluate(problem.x0)
    kept = cal.solution.free
    delta_true = np.zeros(problem.n)
    delta_true[:30] = sim.world.robot.vector() - NOMINAL.vector()
    proj = np.linalg.lstsq(jac[:, kept], jac @ delta_true, rcond=None)[0]
    est = (cal.solution.x - problem.x0)[kept]
    assert np.allclose(est, proj, rtol=0.05, atol=0.05 * np.abs(proj).max())


@pytest.mark.parametrize("prior", ["none", "default"])
def test_pec_report_names_what_no_relative_constraint_can_see(noisy, prior):
    _, ses = noisy
    cal = calibrate(ses, "pec", prior=prior)
    dropped = set(cal.unidentifiable())
    assert {"theta1", "d1", "d6", "theta6"} <= dropped
    reasons = dict(cal.dropped())
    assert "base axis" in reasons["theta1"] and "base axis" in reasons["d1"]
    assert "beam" in reasons["d6"] and "beam" in reasons["theta6"]
    assert any(name == "uniform scale" for name, _ in cal.selection.directions)
    # what is left out stays at nominal: exactly without a prior, to far below its sd with one
    names = NOMINAL.param_names()
    sd = dict(zip(names, identify_prior_sd()))
    for n in dropped:
        k = names.index(n)
        if prior == "none":
            assert cal.model.vector()[k] == NOMINAL.vector()[k]
        else:
            # a parameter the data cannot determine on its own still moves within a combination that
            # they do determine (split between its members by their prior variances), never far
            assert abs(cal.model.vector()[k] - NOMINAL.vector()[k]) < sd[n]
    for n in ("theta1", "d6", "theta6"):
        k = names.index(n)
        assert abs(cal.model.vector()[k] - NOMINAL.vector()[k]) < 0.01 * sd[n]


def identify_prior_sd():
    from perigon.identify import Prior

    return Prior().sd(NOMINAL)


def test_radius_sees_the_scale_but_not_the_base(noisy):
    _, ses = noisy
    cal = calibrate(ses, "radius")
    assert {"theta1", "d1", "d6", "theta6"} <= set(cal.unidentifiable())
    assert not any(name == "uniform scale" for name, _ in cal.selection.directions)


def test_tracker_with_estimated_frame_names_theta1_and_d1(noisy):
    _, ses = noisy
    cal = calibrate(ses, "tracker", fixed={"tool"})
    dropped = set(cal.unidentifiable())
    assert {"theta1", "d1"} <= dropped
    assert "tracker frame" in dict(cal.dropped())["theta1"]
    assert "d6" not in dropped        # a tracker on the flange point itself sees d6 ...
    free_tool = calibrate(ses, "tracker")
    assert "d6" in set(free_tool.unidentifiable())      # ... a reflector of unknown offset does not
    known = calibrate(ses, "tracker", tracker_frame="known", fixed={"tool"})
    assert "theta1" not in set(known.unidentifiable())


def test_tracker_standard_deviations_are_honest():
    """Over repeated noisy sessions the spread of (estimate - truth) / std is about one."""
    z = []
    for seed in range(12):
        sim = simulate(NOMINAL, RIG, sets=1, seed=100 + seed, tracker_points=50)
        ses = Session(nominal=NOMINAL, nominal_id="er3b-c30", rig=RIG, tracker=sim.tracker_calibration)
        cal = calibrate(ses, "tracker")
        std = cal.robot_std()
        names = NOMINAL.param_names()
        true, est = sim.world.robot.vector(), cal.model.vector()
        for n in ("a2", "a3", "d4", "alpha2", "theta2"):
            k = names.index(n)
            z.append((est[k] - true[k]) / std[n])
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.5 < rms < 2.0


def test_selection_orders_nuisance_blocks_first(noisy):
    _, ses = noisy
    cons = build_constraints("tracker", ses)
    problem = Problem(NOMINAL, cons, default_candidates(NOMINAL))
    sel = select_parameters(problem)
    frame = [k for k, b in enumerate(problem.block_of) if b == "tracker_frame"]
    assert sel.kept[frame].all()
    assert not sel.kept[problem.names.index("theta1")]
    assert all(problem.block_of[k] == ROBOT or sel.kept[k] or not problem.free0[k] for k in range(problem.n))


@pytest.mark.parametrize("method", ["pec", "radius", "tracker", "combined"])
def test_the_nuisance_step_selects_what_the_full_selection_selects(noisy, method):
    """calibrate's first step fits the nuisance the data determine (`select_nuisance`): the same
    columns as the nuisance part of `select_parameters`, which also finds the robot's (on these
    vertical beams pec and radius see none of their free nuisance, the laser mounting)."""
    _, ses = noisy
    problem = Problem(NOMINAL, build_constraints(method, ses), default_candidates(NOMINAL))
    is_robot = np.array([b == ROBOT for b in problem.block_of])
    full = select_parameters(problem).kept
    nuisance = select_nuisance(problem)
    np.testing.assert_array_equal(nuisance, full & ~is_robot)
    assert not nuisance[is_robot].any()
    assert nuisance.any() == (method in ("tracker", "combined"))


@pytest.mark.parametrize("method", ["pec", "radius", "tracker", "combined"])
def test_an_evaluation_that_holds_the_robot_gives_the_same_nuisance_columns(noisy, method):
    """The nuisance-only solve evaluates without the arm's parameter Jacobian (robot_jacobian=False):
    the same residuals, the same nuisance columns to the last bit, the robot's columns zero (away
    from nominal, so that no column is trivially zero)."""
    _, ses = noisy
    problem = Problem(NOMINAL, build_constraints(method, ses), default_candidates(NOMINAL))
    x = problem.x0 + 0.3 * problem.typical * np.random.default_rng(5).standard_normal(problem.n)
    r_full, j_full = problem.evaluate(x)
    r_held, j_held = problem.evaluate(x, robot_jacobian=False)
    k = problem.robot.size
    np.testing.assert_array_equal(r_held, r_full)
    np.testing.assert_array_equal(j_held[:, k:], j_full[:, k:])
    assert not j_held[:, :k].any() and np.abs(j_full[:, :k]).max() > 0


@pytest.mark.parametrize("method", ["pec", "radius", "tracker", "combined"])
def test_whitening_raw_residuals_gives_the_rows_evaluate_gives(noisy, method):
    """`Problem.whiten_raw` of the raw rows is the whitened evaluation, to the last bit (the
    calibration's residual figures use it instead of evaluating twice)."""
    _, ses = noisy
    problem = Problem(NOMINAL, build_constraints(method, ses), default_candidates(NOMINAL))
    x = problem.x0 + 0.3 * problem.typical * np.random.default_rng(6).standard_normal(problem.n)
    raw, _ = problem.evaluate(x, jacobian=False, whiten=False)
    white, _ = problem.evaluate(x, jacobian=False)
    assert np.abs(white - raw).max() > 0
    np.testing.assert_array_equal(problem.whiten_raw(raw), white)


def test_the_solver_runs_the_iteration_least_squares_lm_runs():
    """`_levenberg_marquardt` (MINPACK through leastsq) takes least_squares(method="lm",
    x_scale=1.0)'s steps exactly: the same point, evaluations, status and words (a scaled
    Rosenbrock-like problem with residuals of different size)."""
    from scipy.optimize import least_squares

    from perigon.identify import SOLVER_TOL, _levenberg_marquardt

    def fun(z):
        return np.array([10.0 * (z[1] - z[0] ** 2), 1.0 - z[0], 0.3 * (z[2] - z[0] * z[1]), 0.01 * z[2] ** 3])

    def jac(z):
        return np.array([[-20.0 * z[0], 10.0, 0.0], [-1.0, 0.0, 0.0], [-0.3 * z[1], -0.3 * z[0], 0.3],
                         [0.0, 0.0, 0.03 * z[2] ** 2]])

    for z0, cap in ((np.array([-1.2, 1.0, 0.5]), 200), (np.array([3.0, -2.0, 1.0]), 5)):
        ref = least_squares(fun, z0, jac=jac, method="lm", xtol=SOLVER_TOL, ftol=SOLVER_TOL, gtol=SOLVER_TOL,
                            max_nfev=cap, x_scale=1.0)
        z, status, message, nfev, njev, cost = _levenberg_marquardt(fun, jac, z0, cap)
        np.testing.assert_array_equal(z, ref.x)
        assert (status, message, nfev, njev) == (ref.status, ref.message, ref.nfev, ref.njev)
        assert cost == pytest.approx(ref.cost, rel=1e-12, abs=1e-300)
    assert status == 0          # the second start runs out of evaluations: said as least_squares says it


@pytest.mark.parametrize("method", ["pec", "combined", "tracker"])
def test_a_jacobian_over_some_columns_is_those_columns_of_the_whole(noisy, method):
    """``evaluate(columns=...)`` assembles only the asked columns (a long session's solve never makes
    the whole (m, n) matrix): the same numbers, to the last bit, as the whole Jacobian's columns,
    evaluated afresh or from the kept last evaluation, with and without the robot's columns."""
    _, ses = noisy
    problem = Problem(NOMINAL, build_constraints(method, ses), default_candidates(NOMINAL))
    x = problem.x0 + 0.3 * problem.typical * np.random.default_rng(8).standard_normal(problem.n)
    rng = np.random.default_rng(9)
    columns = np.sort(rng.choice(problem.n, size=problem.n // 2, replace=False))
    for robot_jacobian in (True, False):
        problem._last = None
        r_part, j_part = problem.evaluate(x, robot_jacobian=robot_jacobian, columns=columns)
        r_all, j_all = problem.evaluate(x, robot_jacobian=robot_jacobian)
        np.testing.assert_array_equal(r_part, r_all)
        np.testing.assert_array_equal(j_part, j_all[:, columns])
        out = np.full((problem.m, columns.size), np.nan)
        _, kept = problem.evaluate(x, robot_jacobian=robot_jacobian, columns=columns, out=out)
        assert kept is out
        np.testing.assert_array_equal(out, j_all[:, columns])


def test_parse_params():
    assert parse_params("auto", NOMINAL) == ("auto", None)
    mode, names = parse_params("paper", NOMINAL)
    assert mode == "paper" and names == list(PAPER_PARAMS) and len(names) == 17 and "d2" not in names
    assert parse_params("a1, alpha2,d3", NOMINAL) == ("list", ["a1", "alpha2", "d3"])
    for bad in ("a7", "a1,a1", "alpha", ","):
        with pytest.raises(InputError):
            parse_params(bad, NOMINAL)


def test_listed_parameters_that_are_not_identifiable_stay_at_nominal(noisy):
    """A listed parameter faces the same identifiability test: theta1 is null for pec, and left free
    it wandered to tens of degrees (with a std of thousands) and dragged a2 off by millimetres."""
    _, ses = noisy
    cal = calibrate(ses, "pec", params="a2,theta1,d3", prior="none")
    assert set(cal.free_names()) == {"a2", "d3"}
    reasons = dict(cal.dropped())
    assert "listed" in reasons["theta1"] and "NOT identifiable" in reasons["theta1"]
    k = ses.nominal.param_names().index("theta1")
    assert cal.model.vector()[k] == ses.nominal.vector()[k]
    assert "theta1" in cal.unidentifiable()


def test_paper_parameter_set_lets_pec_run_away_along_the_scale(noisy):
    """Eq. (12) keeps every length free: angles cannot fix the scale, and theta1/d1 are null."""
    sim, ses = noisy
    cal = calibrate(ses, "pec", params="paper", prior="none")
    reasons = dict(cal.dropped())
    assert "NOT identifiable" in reasons["theta1"] and "NOT identifiable" in reasons["d1"]


@pytest.mark.parametrize("loss", ["linear", "cauchy"])
def test_refit_reaches_the_nuisance_optimum_a_solve_finds(noisy, loss):
    """identify.refit (the nuisance fitted again to a robot the guard changed) ends where a full
    nuisance-only solve from the same start ends, also with a robust loss (reweighted steps)."""
    from perigon.identify import F_SCALE, refit, robust_residuals, solve

    _, ses = noisy
    problem = Problem(NOMINAL, build_constraints("combined", ses), default_candidates(NOMINAL))
    is_robot = np.array([b == ROBOT for b in problem.block_of])
    nuisance = select_nuisance(problem) & ~is_robot
    start = solve(problem, nuisance, loss=loss, f_scale=F_SCALE).x
    start[:problem.robot.size] += 0.02 * problem.typical[:problem.robot.size] * np.sin(np.arange(problem.robot.size))
    ours = refit(problem, start, nuisance, loss=loss, f_scale=F_SCALE)
    theirs = solve(problem, nuisance, x0=start, loss=loss, f_scale=F_SCALE).x

    def cost(x):
        return float(np.sum(robust_residuals(problem.evaluate(x, jacobian=False)[0], loss, F_SCALE)[0] ** 2))

    assert np.array_equal(ours[is_robot], start[is_robot])
    assert cost(ours) <= cost(theirs) * (1 + 1e-7)
    with pytest.raises(ValueError, match="nuisance unknowns only"):
        refit(problem, start, is_robot, loss=loss)


def test_the_last_evaluation_is_kept_and_handed_out_as_copies(noisy, monkeypatch):
    """Problem.evaluate keeps its last answer (the selection and the solver ask for the same point):
    the same numbers, copies that a caller may scale in place, a robot-held request served with the
    robot's columns zero, a new point computed afresh; a problem beyond MEMO_ELEMENTS keeps none."""
    from perigon import identify

    _, ses = noisy
    problem = Problem(NOMINAL, build_constraints("combined", ses), default_candidates(NOMINAL))
    calls = []
    real = problem._evaluate
    monkeypatch.setattr(problem, "_evaluate", lambda *a: calls.append(a[1:]) or real(*a))
    x = problem.x0 + 0.1 * problem.typical
    r1, j1 = problem.evaluate(x)
    j1 *= 7.0                                               # a caller scaling its copy in place
    r2, j2 = problem.evaluate(x)
    r3, _ = problem.evaluate(x, jacobian=False)
    _, j4 = problem.evaluate(x, robot_jacobian=False)
    assert len(calls) == 1
    fresh_r, fresh_j = real(x, True, True, True)
    np.testing.assert_array_equal(r2, fresh_r)
    np.testing.assert_array_equal(j2, fresh_j)
    np.testing.assert_array_equal(r3, fresh_r)
    k = problem.robot.size
    assert not j4[:, :k].any() and np.array_equal(j4[:, k:], fresh_j[:, k:])
    problem.evaluate(x + 1e-9 * problem.typical)
    assert len(calls) == 2
    # a robot-held answer does not serve a request for the robot's columns
    y = x + 2e-9 * problem.typical
    problem.evaluate(y, robot_jacobian=False)
    problem.evaluate(y)
    assert len(calls) == 4
    monkeypatch.setattr(identify, "MEMO_ELEMENTS", 0)
    z = x + 3e-9 * problem.typical
    problem.evaluate(z)
    problem.evaluate(z)
    assert len(calls) == 6


def test_a_held_radius_known_to_a_tolerance_carries_its_doubt_into_the_covariance():
    """rig.toml table.radius_sd_um: the estimators hold R (it fixes the scale), and the covariance
    gains sd^2 s s^T with s the estimate's change per mm of R, which must be what moving the held R
    does to the estimate (checked by finite differences: the same data with R 1 um larger); the
    estimate itself does not change."""
    from dataclasses import replace

    sim = simulate(NOMINAL, RIG, errors="random", seed=8, sets=6)
    ses = Session.from_simulation(sim, tracker=False, nominal_id="er3b-c30")
    plain = calibrate(ses, "combined", guard=0.0)
    sd = 0.005
    known = calibrate(replace(ses, rig=replace(ses.rig, radius_sd_mm=sd)), "combined", guard=0.0)
    np.testing.assert_array_equal(known.solution.x, plain.solution.x)
    added = known.solution.covariance - plain.solution.covariance
    delta = 0.001
    moved = calibrate(replace(ses, rig=replace(ses.rig, radius_mm=ses.rig.radius_mm + delta)), "combined", guard=0.0)
    assert np.array_equal(moved.solution.free, plain.solution.free)
    s = (moved.solution.x - plain.solution.x)[plain.solution.free] / delta      # per mm of R
    expected = sd * sd * np.outer(s, s)
    assert np.linalg.norm(added - expected) <= 0.01 * np.linalg.norm(expected)
    assert np.all(np.diag(added) >= 0) and np.diag(added).max() > 0
    assert known.extra["predicted"]["after_tool_mm"] > plain.extra["predicted"]["after_tool_mm"]


def test_the_rig_file_says_how_well_r_is_known(tmp_path):
    """table.radius_sd_um (um) reads into Rig.radius_sd_mm (mm) and is written back; absent, R is
    taken as exact (0) and the table keeps its old keys."""
    from dataclasses import replace

    from perigon.rig import load_rig

    import tomllib

    RIG.save(tmp_path / "plain.toml")
    assert "radius_sd_um" not in tomllib.loads((tmp_path / "plain.toml").read_text())["table"]
    assert load_rig(tmp_path / "plain.toml").radius_sd_mm == 0.0
    replace(RIG, radius_sd_mm=0.005).save(tmp_path / "known.toml")
    assert tomllib.loads((tmp_path / "known.toml").read_text())["table"]["radius_sd_um"] == 5.0
    assert load_rig(tmp_path / "known.toml").radius_sd_mm == pytest.approx(0.005, rel=1e-12)
