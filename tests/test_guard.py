"""perigon.guard: apply only what the data confirm, never move what only the prior determines, and say so."""
from __future__ import annotations

import numpy as np
import pytest

from perigon.calibrate import Session, calibrate
from perigon.guard import confident_correction, guarded_components
from perigon.model import load_robot
from perigon.predict import default_workspace
from perigon.rig import default_rig
from perigon.sim.run import simulate
from perigon.validate import validate

NOMINAL = load_robot("er3b-c30")
RIG = default_rig()


def test_each_component_keeps_its_gain_sigma_risks_above_zero():
    """gamma maximises the mean gain 2 eta gamma - gamma^2 subject to (gain) >= sigma * (risk sd 2 |gamma|)."""
    eta = np.linspace(-4.0, 4.0, 161)
    for sigma in (0.5, 1.0, 1.5):
        gamma = guarded_components(eta, sigma)
        assert np.all(np.sign(gamma) * np.sign(eta) >= 0) and np.all(np.abs(gamma) <= np.abs(eta) + 1e-15)
        applied = gamma != 0
        ratio = (2 * eta[applied] * gamma[applied] - gamma[applied] ** 2) / (2 * np.abs(gamma[applied]))
        assert np.all(ratio >= sigma - 1e-12)
        # no larger |gamma| keeps the ratio (or gains more): a brute-force search on a fine grid
        for e, g in zip(eta[::10], gamma[::10]):
            cand = np.sign(e) * np.linspace(0.0, abs(e), 2001)
            ok = (cand == 0) | ((2 * e * cand - cand ** 2) >= sigma * 2 * np.abs(cand) - 1e-12)
            best = cand[ok][np.argmax((2 * e * cand - cand ** 2)[ok])]
            assert abs(best - g) < 2.5e-3 * max(abs(e), 1.0)
    assert np.array_equal(guarded_components(eta, 0.0), eta)


def _random_case(seed: int):
    """Workspace configurations, a random posterior over the robot's parameter vector (mm, rad) and
    an estimate drawn from it."""
    q = default_workspace(NOMINAL)[:40]
    k = NOMINAL.vector().size
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((k, k))
    post = a @ a.T * 1e-4 + 1e-6 * np.eye(k)
    return q, k, post, rng.multivariate_normal(np.zeros(k), post)


def test_sigma_zero_applies_everything_and_nothing_outside_the_weighed_parameters_moves():
    q, k, post, delta = _random_case(3)
    weighed = np.array([0, 2, 5, 7, 9, 12, 14])
    full = confident_correction(NOMINAL, delta, post, weighed, q, 0.0)
    assert np.array_equal(full.applied, delta) and not full.withheld.any()
    g = confident_correction(NOMINAL, delta, post, weighed, q, 1.0)
    others = np.setdiff1d(np.arange(k), weighed)
    assert np.array_equal(g.applied[others], delta[others])
    np.testing.assert_allclose(g.applied + g.withheld, delta, atol=1e-15)
    # base-frame parameters (theta1, d1) change no registered error: applied as estimated, not counted
    assert 0 < g.whole + g.partly + g.none < weighed.size and g.partly + g.none > 0


def test_the_components_are_the_estimate_in_posterior_sd_along_registered_error_axes():
    """The guard's own account: with sigma huge nothing the registered error weighs is applied (only
    what it cannot see at all, as estimated); with the posterior scaled down (the data determine
    everything tightly) everything is."""
    from perigon.predict import _projected_jacobians

    q, k, post, delta = _random_case(4)
    gram = _projected_jacobians(NOMINAL, q)["registered_gram"]
    weighed = np.arange(k)
    g = confident_correction(NOMINAL, delta, post, weighed, q, 1e6)
    assert g.applied @ gram @ g.applied < 1e-20 * (delta @ gram @ delta) and g.whole == g.partly == 0
    assert 0 < g.none < k
    tight = confident_correction(NOMINAL, delta, post * 1e-6, weighed, q, 1.0)
    assert tight.whole == g.none and np.allclose(tight.applied, delta, atol=1e-15)


def test_with_guard_risk_all_the_doubt_of_the_parameters_it_does_not_move_counts():
    """risk="all": a component's risk includes the registered error that the parameters outside ``weighed`` may
    carry (those only the prior determines), through the registered error's coupling: with no doubt
    there (their posterior rows zero) the least is withheld; the larger their doubt, the more of the
    same estimate is withheld."""
    q, k, post, delta = _random_case(5)
    weighed = np.arange(0, k, 2)
    unseen = np.setdiff1d(np.arange(k), weighed)
    alone = post.copy()
    alone[unseen, :] = 0.0
    alone[:, unseen] = 0.0
    base = confident_correction(NOMINAL, delta, alone, weighed, q, 1.0, "all")
    shares = []
    for scale in (1.0, 30.0, 1000.0):
        doubt = alone.copy()
        doubt[np.ix_(unseen, unseen)] = post[np.ix_(unseen, unseen)] * scale
        g = confident_correction(NOMINAL, delta, doubt, weighed, q, 1.0, "all")
        # the default counts the weighed parameters' doubt only: the unseen block changes nothing
        default = confident_correction(NOMINAL, delta, doubt, weighed, q, 1.0)
        np.testing.assert_array_equal(default.applied, confident_correction(NOMINAL, delta, alone, weighed, q, 1.0).applied)
        shares.append(float(np.linalg.norm(g.withheld)))
        assert g.whole <= base.whole and g.none >= base.none
    assert np.linalg.norm(base.withheld) <= shares[0] <= shares[1] <= shares[2]
    assert shares[2] > shares[0]


@pytest.fixture(scope="module")
def weak():
    """The paper's plan on a random robot: a session that can hardly correct the robot."""
    sim = simulate(NOMINAL, RIG, errors="random", sets=10, seed=311, tracker_points=50)
    return sim, Session.from_simulation(sim, tracker=False, nominal_id="er3b-c30")


def test_on_a_weak_session_the_guard_holds_back_reports_it_and_predicts_with_it(weak):
    sim, session = weak
    full = calibrate(session, "pec", guard=0.0)
    cal = calibrate(session, "pec")
    doc = cal.extra["guard"]
    assert doc["guarded"] and doc["predicted_ratio"] > 0.3 and doc["sigma"] == 1.0
    assert doc["withheld"] + doc["applied_in_part"] > 0 and doc["withheld_change"]
    assert any("the guard applied" in n for n in cal.notes)
    # what only the prior determines is never moved by the guard
    det = cal.determination()
    names = NOMINAL.param_names()
    for i, name in enumerate(names):
        if det.get(name) == "prior":
            assert cal.model.vector()[i] == full.model.vector()[i], name
    # the prediction counts what was withheld: it is a known error of the model
    assert cal.extra["predicted"]["model_only"]["after_mm"] > full.extra["predicted"]["model_only"]["after_mm"]
    # the guarded model is the unguarded one minus what the report says was withheld
    withheld = cal.withheld
    np.testing.assert_allclose(cal.model.vector() + withheld, full.model.vector(), atol=1e-9)
    # and it is a model: it validates like any other; on this draw both improve the robot, the guard
    # less (it gave up a gain it could not be sure of)
    v = validate(NOMINAL, cal.model, sim.tracker).summary()
    w = validate(NOMINAL, full.model, sim.tracker).summary()
    for frame in ("registered", "registered_tool"):
        assert w[frame]["calibrated"]["mean_mm"] < v[frame]["calibrated"]["mean_mm"] < v[frame]["nominal"]["mean_mm"]


def test_a_session_that_determines_the_robot_is_left_as_estimated(tmp_path):
    """A planned session (or a tracker) determines every combination the error weighs: the guard
    records that it did not act, and the model is the posterior mean."""
    sim = simulate(NOMINAL, RIG, errors="random", sets=6, seed=5, tracker_points=30)
    session = Session.from_simulation(sim, nominal_id="er3b-c30")
    cal = calibrate(session, "tracker")
    assert cal.extra["guard"]["guarded"] is False and cal.extra["guard"]["predicted_ratio"] < 0.3
    assert cal.withheld is None
    full = calibrate(session, "tracker", guard=0.0)
    assert np.array_equal(cal.model.vector(), full.model.vector())


def test_prior_none_has_nothing_to_guard(weak):
    _, session = weak
    cal = calibrate(session, "pec", prior="none")
    assert "guard" not in cal.extra and cal.withheld is None


def test_the_cli_flag_and_the_json_key(tmp_path, capsys):
    import json

    from perigon.cli import main

    folder = tmp_path / "s"
    assert main(["simulate", "--out", str(folder), "--errors", "random", "--seed", "12", "--sets", "4"]) == 0
    capsys.readouterr()
    assert main(["calibrate", str(folder), "--method", "pec", "--out", str(tmp_path / "a.toml"), "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(["calibrate", str(folder), "--method", "pec", "--guard", "0", "--out", str(tmp_path / "b.toml"),
                 "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert a["guard"]["sigma"] == 1.0 and b["guard"]["sigma"] == 0.0 and b["guard"]["guarded"] is False
    assert load_robot(tmp_path / "a.toml").calibration["guard"]["sigma"] == 1.0
    assert main(["calibrate", str(folder), "--method", "pec", "--guard", "-1", "--out", str(tmp_path / "c.toml")]) == 2
    assert "--guard" in capsys.readouterr().err


@pytest.mark.parametrize("bad", ["nan", "inf"])
def test_a_guard_that_is_no_number_is_refused(weak, bad, tmp_path, capsys):
    from perigon.cli import main
    from perigon.errors import InputError

    _, session = weak
    with pytest.raises(InputError, match="--guard"):
        calibrate(session, "pec", guard=float(bad))
    folder = tmp_path / "s"
    assert main(["simulate", "--out", str(folder), "--seed", "2", "--sets", "3"]) == 0
    capsys.readouterr()
    out = tmp_path / "m.toml"
    assert main(["calibrate", str(folder), "--method", "pec", "--guard", bad, "--out", str(out)]) == 2
    assert "--guard" in capsys.readouterr().err and not out.exists()


def test_the_result_does_not_depend_on_the_basis_of_combinations_the_error_does_not_weigh():
    """d2 - d3 (parallel joints 2 and 3) changes no position: whatever basis LAPACK gives that null
    space, the guard applies it as estimated, so rotating the problem's parameter order gives the
    same correction."""
    sim = simulate(NOMINAL, RIG, errors="random", sets=10, seed=17, tracker_points=20)
    cal = calibrate(Session.from_simulation(sim, tracker=False, nominal_id="er3b-c30"), "pec", guard=0.0)
    _, post = cal.robot_covariances()
    delta = cal.model.vector() - NOMINAL.vector()
    det = cal.determination()
    names = NOMINAL.param_names()
    weighed = np.array([k for k in cal.estimated_robot() if det.get(names[k]) != "prior"])
    q = default_workspace(NOMINAL)
    a = confident_correction(NOMINAL, delta, post, weighed, q, 1.0)
    b = confident_correction(NOMINAL, delta, post, weighed[::-1].copy(), q, 1.0)
    np.testing.assert_allclose(a.applied, b.applied, atol=1e-9)
    assert (a.whole, a.partly, a.none) == (b.whole, b.partly, b.none)


def test_guard_risk_flag_is_recorded_and_withholds_at_least_as_much(tmp_path, capsys):
    """calibrate --guard-risk all on the paper's plan: recorded under guard.risk, and it withholds
    at least what the default withholds; a value that is no choice is refused with exit 2."""
    import json

    from perigon.cli import main

    folder = tmp_path / "s"
    assert main(["simulate", "--out", str(folder), "--errors", "random", "--seed", "311"]) == 0
    capsys.readouterr()
    docs = {}
    for risk in ("estimated", "all"):
        assert main(["calibrate", str(folder), "--method", "pec", "--guard-risk", risk,
                     "--out", str(tmp_path / f"{risk}.toml"), "--json"]) == 0
        docs[risk] = json.loads(capsys.readouterr().out)["guard"]
        assert docs[risk]["risk"] == risk and docs[risk]["guarded"]
    assert load_robot(tmp_path / "all.toml").calibration["guard"]["risk"] == "all"
    assert docs["all"]["applied_whole"] <= docs["estimated"]["applied_whole"]
    assert docs["all"]["withheld"] + docs["all"]["applied_in_part"] >= docs["estimated"]["withheld"]
    assert main(["calibrate", str(folder), "--method", "pec", "--guard-risk", "some", "--out", str(tmp_path / "x.toml")]) == 2
    assert "--guard-risk" in capsys.readouterr().err
