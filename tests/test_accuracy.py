"""Accuracy on seeded random robots, every method (issue 12): the figures of bench_accuracy, on a few
draws of the same distribution (every DH length +-0.3 mm, every angle +-0.05 deg, uniform; laser
mounting +-0.2 mm / +-0.1 deg), besides Table 1. What is asserted is what a user is promised: no
method makes these robots worse, and the predicted accuracy is close to the measured one."""
from __future__ import annotations

import json

import numpy as np
import pytest

from perigon.calibrate import Session, calibrate
from perigon.cli import main
from perigon.model import load_robot
from perigon.rig import default_rig
from perigon.sim.run import simulate
from perigon.validate import validate

NOMINAL = load_robot("er3b-c30")
RIG = default_rig()
SEEDS = (21, 22, 23)


def laser(seed):
    rng = np.random.default_rng([seed, 5])
    return {"laser_offset_mm": tuple(rng.uniform(-0.2, 0.2, 2)), "laser_tilt_deg": tuple(rng.uniform(-0.1, 0.1, 2))}


@pytest.fixture(scope="module")
def sessions():
    return {s: simulate(NOMINAL, RIG, errors="random", seed=s, world_options=laser(s)) for s in SEEDS}


def outcome(sim, method, **options):
    ses = Session(nominal=NOMINAL, nominal_id="er3b-c30", rig=sim.world.rig, measurements=sim.measurements,
                  tracker=sim.tracker_calibration if method == "tracker" else None)
    cal = calibrate(ses, method, workspace=(sim.tracker.q, "validation points"), **options)
    v = validate(NOMINAL, cal.model, sim.tracker, calibrated_tool_mm=cal.extra.get("tracker_tool_mm")).summary()
    return cal, v


@pytest.mark.parametrize("method, min_reduction_pct", [("pec", 5.0), ("radius", 10.0), ("combined", 20.0),
                                                       ("tracker", 90.0)])
def test_no_method_makes_a_random_robot_worse_after_base_and_tcp_fit(sessions, method, min_reduction_pct):
    reductions = []
    for seed, sim in sessions.items():
        _, v = outcome(sim, method)
        t = v["registered_tool"]
        red = 100 * (1 - t["calibrated"]["mean_mm"] / t["nominal"]["mean_mm"])
        assert red > -5.0, (method, seed, red)
        reductions.append(red)
    assert np.mean(reductions) >= min_reduction_pct, (method, reductions)


def test_the_prior_stops_what_hard_selection_leaks(sessions):
    """pec on the paper plan: hard selection (--prior none) lets unseen errors leak into what it keeps;
    with the prior the same data do better on these draws, registered and with the TCP fitted."""
    gains = []
    for sim in sessions.values():
        _, hard = outcome(sim, "pec", prior="none")
        _, soft = outcome(sim, "pec")
        gains.append(hard["registered_tool"]["calibrated"]["mean_mm"] - soft["registered_tool"]["calibrated"]["mean_mm"])
    assert np.mean(gains) > 0, gains


def test_predicted_accuracy_matches_the_measured_on_a_planned_session(sessions):
    from perigon.planning import shipped_plan

    plan = shipped_plan(NOMINAL, RIG, 10)
    for seed in SEEDS:
        sim = simulate(NOMINAL, RIG, errors="random", seed=seed, plan=plan, world_options=laser(seed))
        cal, v = outcome(sim, "combined")
        measured = v["registered_tool"]["calibrated"]["rms_mm"]
        predicted = cal.extra["predicted"]["after_tool_mm"]
        assert predicted == pytest.approx(measured, rel=0.3), (seed, predicted, measured)


def test_the_predicted_interval_holds_one_robots_error_on_the_paper_plan():
    """On the paper plan one robot's error after calibration rests on 1-4 directions the data barely
    see, so a single predicted number is within +-30 % of the measured on only about half the robots;
    the predicted 90 % interval must hold the measured RMS (base and TCP fitted) as often as a 90 %
    interval should: at least the 5th percentile of Binomial(draws, 0.9) over 12 seeded random robots
    x pec, radius, combined (36 draws: >= 30)."""
    from scipy.stats import binom

    held, draws, directions = 0, 0, []
    for seed in range(31, 43):
        sim = simulate(NOMINAL, RIG, errors="random", seed=seed, world_options=laser(seed))
        for method in ("pec", "radius", "combined"):
            cal, v = outcome(sim, method)
            pred = cal.extra["predicted"]
            low, high = pred["after_tool_interval_mm"]
            assert low < pred["after_tool_mm"] < high
            held += low <= v["registered_tool"]["calibrated"]["rms_mm"] <= high
            draws += 1
            directions.append(pred["after_tool_directions"])
    assert held >= binom.ppf(0.05, draws, 0.9), (held, draws)
    assert max(directions) < 6, directions          # why one number cannot do: few directions


def test_tracker_with_an_unknown_reflector_offset(tmp_path, capsys):
    """A tracker measures a reflector 20, -10, 60 mm from the flange: estimated, and the TCP-aware
    validation is tracker class (bench_accuracy: 0.021-0.026 mm over 40 random robots)."""
    sim = tmp_path / "sim"
    assert main(["simulate", "--out", str(sim), "--errors", "random", "--seed", "5",
                 "--tracker-tool", "20,-10,60"]) == 0
    capsys.readouterr()
    model = tmp_path / "m.toml"
    assert main(["calibrate", str(sim), "--method", "tracker", "--out", str(model), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert np.allclose(doc["tracker_tool_mm"], (20, -10, 60), atol=0.5)
    assert {"a6", "d6", "theta6"} <= set(doc["unidentifiable"])
    assert main(["validate", str(model), str(sim / "tracker.csv"), "--json"]) == 0
    val = json.loads(capsys.readouterr().out)
    assert val["registered_tool"]["calibrated"]["mean_mm"] <= 0.03
    assert np.allclose(val["calibrated_tool_mm"], doc["tracker_tool_mm"])
    # the nominal model with the reflector at the flange is off by the reflector's 60 mm, until the
    # TCP fit finds it
    assert val["absolute"]["nominal"]["mean_mm"] > 50
    assert np.allclose(val["registered_tool"]["tool_mm"]["nominal"], (20, -10, 60), atol=1.0)


def test_a_prediction_includes_what_the_model_does_not_explain():
    """Tracker points with 0.2 mm per axis of error no model parameter explains (undeclared in the
    noise model): the data scatter about 15 times the declared noise, and the predicted error after
    base and TCP fit takes that scatter in, matching the held-out figure instead of promising the
    noise floor."""
    from dataclasses import replace as dc_replace

    sim = simulate(NOMINAL, RIG, errors="random", seed=31)
    rng = np.random.default_rng(5)

    def spoil(points):
        return dc_replace(points, xyz=points.xyz + rng.normal(0.0, 0.2, points.xyz.shape))

    ses = Session(nominal=NOMINAL, nominal_id="er3b-c30", rig=sim.world.rig, tracker=spoil(sim.tracker_calibration))
    held = spoil(sim.tracker)
    cal = calibrate(ses, "tracker", workspace=(held.q, "held-out points"))
    pred = cal.extra["predicted"]
    assert cal.solution.sigma_hat > 5 and pred["unexplained_mm"] > 0.2
    assert any("does not explain" in n for n in cal.notes)
    measured = validate(NOMINAL, cal.model, held, calibrated_tool_mm=cal.extra["tracker_tool_mm"]).summary()
    assert pred["after_tool_mm"] == pytest.approx(measured["registered_tool"]["calibrated"]["rms_mm"], rel=0.3)
