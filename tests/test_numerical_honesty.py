"""Numerical honesty: what the data cannot determine is said and held at nominal, a solver that
does not converge says so and exits 1, and near-singular inverse kinematics is reported."""
from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import perigon.calibrate
from perigon import identify
from perigon.cli import main
from perigon.model import load_robot
from perigon.poses import xyzrpy_from_pose

NOMINAL = load_robot("er3b-c30")


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("honest")
    assert main(["simulate", "--out", str(d), "--seed", "9", "--sets", "6", "--tracker-points", "20"]) == 0
    return d


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------------------------------------- rank deficiency


@pytest.mark.parametrize("method, params, null", [
    ("pec", "theta1,a2,d3,d6", {"theta1", "d6"}),          # base rotation, motion along the beam
    ("pec", "auto", {"theta1", "d1", "d6", "theta6"}),
    ("tracker", "theta1,d1,a2,alpha2,theta6", {"theta1", "d1", "theta6"}),   # the frame absorbs theta1, d1
])
def test_rank_deficient_problems_name_what_is_dropped_and_hold_it_at_nominal(session, tmp_path, capsys, method,
                                                                             params, null):
    """--prior none: what the data cannot determine is held exactly at nominal, with no std."""
    out = tmp_path / "m.toml"
    code, text, err = run(capsys, "calibrate", str(session), "--method", method, "--params", params,
                          "--prior", "none", "--out", str(out), "--json")
    assert code == 0, err
    doc = json.loads(text)
    assert doc["prior"] is None
    assert null <= set(doc["unidentifiable"])
    for name in null:
        assert name in doc["reasons"]
    for p in doc["parameters"]:
        if p["status"] != "identified":
            assert p["delta"] == 0.0 and p["std"] is None, p
            assert p["name"] in doc["unidentifiable"]
        else:
            # identified values stay physically sane (no runaway along a null direction)
            assert abs(p["delta"]) < (5.0 if p["unit"] == "mm" else 1.0), p
    model = load_robot(out)
    names = NOMINAL.param_names()
    for name in doc["unidentifiable"]:
        k = names.index(name)
        assert model.vector()[k] == NOMINAL.vector()[k], name
    # and the text output names each dropped parameter under "left out"
    code, text, _ = run(capsys, "calibrate", str(session), "--method", method, "--params", params,
                        "--prior", "none", "--out", str(tmp_path / "m2.toml"))
    assert code == 0
    left_out = text.split("left out (held at nominal) and why:")[1]
    for name in null:
        assert f"  {name}: " in left_out


@pytest.mark.parametrize("method, params, null", [
    ("pec", "theta1,a2,d3,d6", {"theta1", "d6"}),
    ("pec", "auto", {"theta1", "d1", "d6", "theta6"}),
    ("tracker", "theta1,d1,a2,alpha2,theta6", {"theta1", "d1", "theta6"}),
])
def test_with_the_prior_what_the_data_cannot_see_keeps_its_prior(session, tmp_path, capsys, method, params, null):
    """The default prior: a structurally unseen parameter is 'unidentifiable', its posterior std is its
    prior std (the data add nothing), its value stays at nominal to far below its std, and the reason
    says why in words; nothing runs away."""
    out = tmp_path / "m.toml"
    code, text, err = run(capsys, "calibrate", str(session), "--method", method, "--params", params,
                          "--out", str(out), "--json")
    assert code == 0, err
    doc = json.loads(text)
    assert doc["prior"]["length_mm"] == identify.DEFAULT_PRIOR_LENGTH_MM
    assert null <= set(doc["unidentifiable"])
    rows = {p["name"]: p for p in doc["parameters"]}
    for name in null:
        p = rows[name]
        assert p["status"] == "unidentifiable" and p["determined_by"] == "prior"
        assert p["std"] == pytest.approx(p["prior_std"], rel=0.02), p
        assert abs(p["delta"]) < 0.01 * p["prior_std"], p
        assert name in doc["reasons"]
    for p in doc["parameters"]:
        assert abs(p["delta"]) < 5 * p["prior_std"], p
        assert p["std"] <= p["prior_std"] * (1 + 1e-9)          # data never add uncertainty
        assert (p["status"] == "unidentifiable") == (p["determined_by"] == "prior")
    code, text, _ = run(capsys, "calibrate", str(session), "--method", method, "--params", params,
                        "--out", str(tmp_path / "m2.toml"))
    assert code == 0
    part = text.split("not determined by these data (they keep their prior, nominal, values) and why:")[1]
    for name in null:
        assert f"  {name}: " in part


# ---------------------------------------------------------------------------------------------- no convergence


def test_a_solver_that_runs_out_of_iterations_is_not_converged():
    from perigon.calibrate import Session, build_constraints
    from perigon.rig import default_rig
    from perigon.sim.run import simulate

    sim = simulate(NOMINAL, default_rig(), sets=3, seed=1, tracker_points=10)
    ses = Session(nominal=NOMINAL, nominal_id="er3b-c30", tracker=sim.tracker_calibration)
    cons = build_constraints("tracker", ses)
    problem = identify.Problem(NOMINAL, cons, identify.default_candidates(NOMINAL))
    sel = identify.select_parameters(problem)
    sol = identify.solve(problem, sel.kept, max_nfev=2)
    assert not sol.converged and sol.status == 0 and sol.message
    assert identify.solve(problem, sel.kept).converged


def test_calibrate_that_does_not_converge_exits_1_with_one_line(session, tmp_path, capsys, monkeypatch):
    real = identify.solve
    monkeypatch.setattr(perigon.calibrate, "solve", lambda *a, **k: real(*a, **{**k, "max_nfev": 2}))
    out = tmp_path / "m.toml"
    code, text, err = run(capsys, "calibrate", str(session), "--method", "tracker", "--out", str(out))
    assert code == 1
    lines = err.splitlines()
    assert len(lines) == 1 and "did not converge" in lines[0] and "Traceback" not in err
    assert "NOT converged" in text
    assert load_robot(out).calibration["converged"] is False


def test_pec_paper_does_not_converge_exits_1(session, tmp_path, capsys):
    code, _, err = run(capsys, "calibrate", str(session), "--method", "pec-paper", "--out", str(tmp_path / "p.toml"))
    assert code == 1 and len(err.splitlines()) == 1 and "did not converge" in err


# ---------------------------------------------------------------------------------------------- singularities


def test_inverse_kinematics_flags_a_wrist_singularity():
    q_sing = np.radians([[10.0, 20.0, -30.0, 40.0, 90.0, 50.0]])      # q5 = 90 deg: axes 4 and 6 align
    q_ok = np.radians([[10.0, 20.0, -30.0, 40.0, 60.0, 50.0]])
    start = np.radians([[12.0, 18.0, -28.0, 40.0, 88.0, 50.0], [12.0, 18.0, -28.0, 35.0, 55.0, 45.0]])
    res = NOMINAL.ik(NOMINAL.fk(np.vstack([q_sing, q_ok])), start)
    assert res.success.all()
    assert res.near_singular.tolist() == [True, False]


def test_compensate_reports_near_singular_targets(tmp_path, capsys):
    """Through the CLI (targets rounded through the CSV) the IK used to stop with LinAlgError
    'Singular matrix': its damping vanished in rounding at an exactly singular iterate."""
    params = NOMINAL.params.copy()
    params[:, 3] += np.radians(0.03)                    # theta errors keep the wrist able to align
    calibrated = replace(NOMINAL, name="ER3B-C30 (calibrated)", params=params,
                         calibration={"method": "test", "nominal": "er3b-c30"})
    model_file = tmp_path / "calibrated.toml"
    calibrated.save(model_file)
    q = np.radians([[10.0, 20.0, -30.0, 40.0, 90.0 - 0.03, 50.0],      # axes 4 and 6 aligned
                    [10.0, 20.0, -30.0, 40.0, 60.0, 50.0]])
    rows = xyzrpy_from_pose(calibrated.fk(q))
    rows[:, 3:] = np.degrees(rows[:, 3:])
    targets = tmp_path / "targets.csv"
    targets.write_text("x,y,z,roll,pitch,yaw\n" + "".join(",".join(repr(float(v)) for v in r) + "\n" for r in rows))
    out = tmp_path / "out.csv"
    code, text, err = run(capsys, "compensate", str(model_file), str(targets), "--out", str(out))
    assert code == 0
    assert err.splitlines() == [f"perigon: warning: {targets}, row 2: reached, but near a singularity "
                                "(joint angles ill-conditioned)"]
    assert "1 ok, 1 near_singular, 0 unreachable" in text
    with open(out, newline="") as fh:
        assert [r["status"] for r in csv.DictReader(fh)] == ["near_singular", "ok"]
