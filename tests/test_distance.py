"""Distance constraint |p - anchor| = L + offset: Jacobian, sphere fit, recovery, files, CLI, IRB 120 data."""
from __future__ import annotations

import importlib.util
import json
import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from perigon.calibrate import Session, calibrate
from perigon.cli import main
from perigon.constraints.base import ROBOT, State
from perigon.constraints.distance import (DistanceLengths, fit_anchor_offset,
                                          length_residuals, load_distance_session, residual_stats, sphere_fit)
from perigon.errors import InputError
from perigon.measurements import DistanceSamples, read_distance
from perigon.model import load_robot

REPO = Path(__file__).resolve().parents[1]
IRB_DATA = REPO / "data" / "irb120-draw-wire" / "samples.csv"
ANCHOR_TRUE = np.array([250.0, -450.0, 10.0])
OFFSET_TRUE = 6.0


def _poses(count: int, seed: int) -> np.ndarray:
    """Joint vectors [rad] of the IRB 120 spread over a working region in front of the anchor."""
    rng = np.random.default_rng(seed)
    lo = np.radians([-100, -10, -45, -60, 30, -90])
    hi = np.radians([-30, 55, 15, 60, 100, 90])
    return rng.uniform(lo, hi, size=(count, 6))


def _true_robot():
    nominal = load_robot("abb-irb120")
    vec = nominal.vector()
    errors = {"a2": 0.4, "a3": -0.3, "d4": 0.5, "alpha2": 0.05, "theta2": 0.04, "theta3": -0.05, "d6": 0.3}
    for name, err in errors.items():
        k = nominal.param_index(name)
        vec[k] += err if nominal.is_length(name) else math.radians(err)
    return nominal, nominal.with_vector(vec, name="true")


def _samples(robot, q_true, *, resolution_deg=None, noise_mm=0.0, seed=0) -> DistanceSamples:
    """Lengths read at the true joints; the file holds the joints rounded to ``resolution_deg``."""
    p = robot.fk(q_true)[:, :3, 3]
    rng = np.random.default_rng(seed)
    length = np.linalg.norm(p - ANCHOR_TRUE, axis=1) - OFFSET_TRUE + noise_mm * rng.standard_normal(len(p))
    qd = np.degrees(q_true)
    if resolution_deg:
        qd = np.round(qd / resolution_deg) * resolution_deg
    return DistanceSamples(q=np.radians(qd), length=length, joint_resolution_deg=resolution_deg)


# ---------------------------------------------------------------------- model


def test_jacobian_matches_finite_differences():
    nominal, true = _true_robot()
    samples = _samples(true, _poses(25, 1), resolution_deg=0.1)
    con = DistanceLengths(samples, nominal)
    # a tool offset off the flange centre, so the lever terms of the Jacobian are exercised too
    values = {con.anchor: ANCHOR_TRUE + [1.0, -2.0, 3.0], con.offset: np.array([4.0]),
              con.tool: np.array([12.0, -5.0, 30.0])}
    model = true
    r, jac = con.evaluate(State(robot=model, values=values))
    # robot block: every one of the 5n parameters
    vec = model.vector()
    h = 1e-6
    num = np.zeros((r.size, vec.size))
    for k in range(vec.size):
        vp, vm = vec.copy(), vec.copy()
        vp[k] += h
        vm[k] -= h
        rp, _ = con.evaluate(State(robot=model.with_vector(vp), values=values, want_jacobian=False))
        rm, _ = con.evaluate(State(robot=model.with_vector(vm), values=values, want_jacobian=False))
        num[:, k] = (rp - rm) / (2 * h)
    assert np.max(np.abs(jac[ROBOT] - num)) < 1e-5 * max(1.0, np.abs(num).max())
    for block, size in ((con.anchor, 3), (con.offset, 1), (con.tool, 3)):
        numb = np.zeros((r.size, size))
        for k in range(size):
            vp = {**values, block: values[block].copy()}
            vm = {**values, block: values[block].copy()}
            vp[block][k] += h
            vm[block][k] -= h
            numb[:, k] = (con.evaluate(State(robot=model, values=vp, want_jacobian=False))[0]
                          - con.evaluate(State(robot=model, values=vm, want_jacobian=False))[0]) / (2 * h)
        assert np.allclose(jac[block], numb, atol=1e-7)


def test_sphere_fit_exact_for_varying_and_constant_lengths():
    rng = np.random.default_rng(3)
    pts = rng.uniform([-200, -600, 100], [400, -100, 600], size=(40, 3))
    d = np.linalg.norm(pts - ANCHOR_TRUE, axis=1)
    anchor, offset = sphere_fit(pts, d - OFFSET_TRUE)
    assert np.allclose(anchor, ANCHOR_TRUE, atol=1e-6) and offset == pytest.approx(OFFSET_TRUE, abs=1e-6)
    # a bar of one fixed length: points on a sphere of radius 420 mm, L = 400 mm
    dirs = rng.standard_normal((40, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    sphere = ANCHOR_TRUE + 420.0 * dirs
    anchor, offset = sphere_fit(sphere, np.full(40, 400.0))
    assert np.allclose(anchor, ANCHOR_TRUE, atol=1e-6) and offset == pytest.approx(20.0, abs=1e-6)


def test_sphere_fit_refuses_points_on_a_plane():
    rng = np.random.default_rng(4)
    pts = np.column_stack((rng.uniform(0, 300, 30), rng.uniform(-500, -200, 30), np.full(30, 250.0)))
    with pytest.raises(InputError, match="plane or line"):
        sphere_fit(pts, np.linalg.norm(pts - ANCHOR_TRUE, axis=1))


def test_row_sigma_from_joint_rounding():
    nominal, true = _true_robot()
    q = _poses(200, 2)
    coarse = DistanceLengths(_samples(true, q, resolution_deg=0.1), nominal, sensor_sigma_mm=0.0)
    fine = DistanceLengths(_samples(true, q, resolution_deg=0.001), nominal, sensor_sigma_mm=0.0)
    assert np.allclose(coarse.sigma(), 100.0 * fine.sigma(), rtol=0.02)   # same poses, up to the rounding
    # the predicted sigma is what rounding really does to the lengths of the true robot
    exact = _samples(true, q)
    rounded = _samples(true, q, resolution_deg=0.1)
    r = length_residuals(true, rounded, ANCHOR_TRUE, -OFFSET_TRUE) - length_residuals(true, exact, ANCHOR_TRUE,
                                                                                     -OFFSET_TRUE)
    assert 0.7 < np.sqrt(np.mean(r ** 2)) / np.sqrt(np.mean(coarse.sigma() ** 2)) < 1.3


def test_calibration_recovers_the_robot_and_anchor():
    nominal, true = _true_robot()
    q = _poses(500, 5)
    samples = _samples(true, q, resolution_deg=0.001, noise_mm=0.01, seed=5)
    held = _samples(true, _poses(200, 6), resolution_deg=0.001, noise_mm=0.01, seed=6)
    session = Session(nominal=nominal, nominal_id="abb-irb120", distance=samples)
    cal = calibrate(session, "distance")
    assert cal.solution.converged
    a_nom, o_nom = fit_anchor_offset(samples, nominal)
    before = residual_stats(length_residuals(nominal, held, a_nom, o_nom))["rms_mm"]
    after = residual_stats(length_residuals(cal.model, held, cal.extra["anchor_mm"], tool=cal.extra["tool_mm"], offset=
                                            cal.extra["length_offset_mm"]))["rms_mm"]
    assert before > 0.15 and after < 0.1 * before      # measured: 0.23 -> 0.015 mm
    # the base-frame parameters are not seen, and the reason names the anchor
    reasons = dict(cal.dropped())
    assert "theta1" in cal.unidentifiable() and "d1" in cal.unidentifiable()
    assert "anchor" in reasons["theta1"] and "anchor" in reasons["d1"]
    assert "theta6" in cal.unidentifiable()
    # the [calibration] table carries the anchor, offset and held-in statistics
    table = cal.model.calibration
    assert len(table["anchor_mm"]) == 3 and isinstance(table["length_offset_mm"], float)
    dist = table["distance"]
    assert dist["rows"] == 500 and dist["residual_rms_mm"] < dist["nominal_residual_rms_mm"]
    assert dist["joint_resolution_deg"] == 0.001


def test_fixed_offset_keeps_it_zero():
    nominal, true = _true_robot()
    samples = _samples(true, _poses(300, 8), resolution_deg=0.01)
    samples = replace(samples, length=samples.length + OFFSET_TRUE)     # L is now the whole distance
    cal = calibrate(Session(nominal=nominal, nominal_id="abb-irb120", distance=samples), "distance",
                    fixed={"length_offset"})
    assert cal.extra["length_offset_mm"] == 0.0 and "length_offset_std_mm" not in cal.extra
    assert np.allclose(cal.extra["anchor_mm"], ANCHOR_TRUE, atol=0.5)
    with pytest.raises(InputError, match="--fix"):
        calibrate(Session(nominal=nominal, nominal_id="abb-irb120", distance=samples), "distance", fixed={"anchor"})


# ---------------------------------------------------------------------- files


def _write(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text("\n".join([header] + rows) + "\n")
    return path


def test_read_distance_rows_resolution_and_ignored_columns(tmp_path):
    f = _write(tmp_path / "d.csv", "x,q1,q2,q3,q4,q5,q6,L,note",
               ["1,-60,30.5,-10.25,-15,70,-60,500.1,a", "2,-61,30.4,-10,-15,70,-60,501.2,b"])
    s = read_distance(f)
    assert len(s) == 2 and s.rows.tolist() == [2, 3] and s.joint_resolution_deg == pytest.approx(0.01)
    assert s.q[0, 2] == pytest.approx(math.radians(-10.25)) and s.length.tolist() == [500.1, 501.2]


@pytest.mark.parametrize("rows, row, column, words", [
    (["-1.0,0.5,-0.2,-0.3,1.2,-1.0,500", "-1.1,0.6,-0.2,-0.3,1.3,-1.1,501", "-1.2,0.7,-0.2,-0.3,1.2,-1.2,502"],
     None, "q", "radians"),
    (["-60,30,-10,-15,70,-60,500", "-61,30,-10,-15,70,-60,-3"], 3, "L", "positive"),
    (["-60,30,-10,-15,70,-60,500", "-61,abc,-10,-15,70,-60,501"], 3, "q2", "not a number"),
])
def test_read_distance_errors_name_file_row_column(tmp_path, rows, row, column, words):
    f = _write(tmp_path / "d.csv", "q1,q2,q3,q4,q5,q6,L", rows)
    with pytest.raises(InputError, match=words) as exc:
        read_distance(f)
    assert exc.value.path == str(f) and exc.value.column.startswith(column)
    if row is not None:
        assert exc.value.row == row


def test_joint_limits_checked_with_row_and_column(tmp_path):
    f = _write(tmp_path / "d.csv", "q1,q2,q3,q4,q5,q6,L",
               ["-60,30,-10,-15,70,-60,500", "-61,30,95,-15,70,-60,501", "-62,30,-10,-15,70,-60,502"])
    with pytest.raises(InputError, match="beyond the limits") as exc:
        load_distance_session(f, "abb-irb120")
    assert (exc.value.row, exc.value.column) == (3, "q3")


# ---------------------------------------------------------------------- the real data


def _bench():
    spec = importlib.util.spec_from_file_location("bench_distance", REPO / "benchmarks" / "bench_distance.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_irb120_split_is_the_first_700_rows():
    bench = _bench()
    session = load_distance_session(IRB_DATA, "abb-irb120")
    ident, held = bench.split(session.distance)
    assert bench.IDENTIFICATION_ROWS == 700
    assert (len(ident), len(held)) == (700, 342)
    assert ident.rows[0] == 2 and ident.rows[-1] == 701 and held.rows[0] == 702 and held.rows[-1] == 1043
    assert session.distance.joint_resolution_deg == pytest.approx(0.1)


def test_irb120_held_out_residual_improves_on_the_nominal():
    """Measured: held-out RMS with the default prior 3.75 -> 3.61 mm (linear), 3.88 -> 3.80 mm
    (soft_l1); with --prior none (hard selection, a5 -9.7 mm) 3.75 -> 2.73 mm, 3.88 -> 2.56 mm."""
    res = _bench().run()
    for loss in ("linear", "soft_l1"):
        r = res["results"][loss]
        before, after, hard = r["before"], r["after"], r["after_prior_none"]
        assert 3.4 < before["rms_mm"] < 4.2            # the nominal model on this split
        assert after["converged"] and hard["converged"]
        # the default (prior) never makes the held-out rows worse than the nominal model
        # (the median |r| moves by a few per cent either way: with a plausible DH table these data are
        # mostly not explained by geometry; see bench_distance)
        assert after["rms_mm"] < before["rms_mm"]
        assert after["median_abs_mm"] < 1.05 * before["median_abs_mm"]
        # no physically implausible correction under the prior (a link off by more than 1 mm)
        assert all(abs(v["delta"]) < 1.0 for v in r["largest_changes"] if v["unit"] == "mm")
        # hard selection: the large a5 stand-in for the wire attachment, better held out
        assert hard["rms_mm"] < before["rms_mm"] - 0.7
        assert "a5" in hard["identified"] and hard["identified"]["a5"]["delta"] < -5.0
    assert res["results"]["soft_l1"]["after_prior_none"]["rms_mm"] < res["results"]["linear"]["after_prior_none"]["rms_mm"]
    # the figure of the method notes (~2.6 mm) is the in-sample fit on all rows, not this split
    assert 2.4 < res["reference_all_rows_in_sample"]["rms_mm"] < 2.8


def test_cli_calibrate_distance_writes_anchor_and_offset(tmp_path, capsys):
    out = tmp_path / "m.toml"
    rc = main(["calibrate", str(IRB_DATA), "--method", "distance", "--robot", "abb-irb120", "--out", str(out),
               "--loss", "soft_l1", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["method"] == "distance" and doc["residual_unit"] == "mm" and len(doc["anchor_mm"]) == 3
    table = tomllib.loads(out.read_text())["calibration"]
    assert table["anchor_mm"] == doc["anchor_mm"] and table["length_offset_mm"] == doc["length_offset_mm"]
    assert table["distance"]["rows"] == 1042 and table["distance"]["loss"] == "soft_l1"
    assert table["distance"]["residual_rms_mm"] < table["distance"]["nominal_residual_rms_mm"]
    assert load_robot(out).n_joints == 6


def test_cli_distance_input_errors_exit_2(tmp_path, capsys):
    assert main(["calibrate", str(IRB_DATA), "--method", "distance", "--out", str(tmp_path / "m.toml")]) == 2
    assert "--robot" in capsys.readouterr().err
    bad = _write(tmp_path / "bad.csv", "q1,q2,q3,q4,q5,q6,L", ["-60,30,-10,-15,70,-60,500", "-61,30,-10,-15,70,x,5"])
    assert main(["calibrate", str(bad), "--method", "distance", "--robot", "abb-irb120",
                 "--out", str(tmp_path / "m.toml")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "row 3" in err and "'q6'" in err
    assert main(["calibrate", str(tmp_path), "--method", "distance", "--robot", "abb-irb120",
                 "--out", str(tmp_path / "m.toml")]) == 2


def test_two_wire_sensors_with_different_anchors_in_one_calibration(tmp_path, capsys):
    """Issue 14's worked example: two draw-wire sensors, one file each, anchors 600 mm apart. Each
    gets its own anchor and offset (block names wire[0].anchor, wire[1].anchor: they used to share
    one 'anchor' block and leave a 503 mm residual), and together they see more of the arm."""
    nominal, true = _true_robot()
    anchors = [ANCHOR_TRUE, np.array([-150.0, -500.0, 350.0])]
    offsets = [OFFSET_TRUE, -3.0]
    files = []
    for i, (a, o) in enumerate(zip(anchors, offsets)):
        q = _poses(300, 20 + i)
        p = true.fk(q)[:, :3, 3]
        length = np.linalg.norm(p - a, axis=1) - o + 0.01 * np.random.default_rng(30 + i).standard_normal(len(p))
        rows = [",".join([f"{v:.4f}" for v in np.degrees(qi)] + [f"{li:.4f}"]) for qi, li in zip(q, length)]
        files.append(_write(tmp_path / f"wire{i}.csv", "q1,q2,q3,q4,q5,q6,L", rows))
    out = tmp_path / "m.toml"
    assert main(["calibrate", *map(str, files), "--method", "distance", "--robot", "abb-irb120", "--out", str(out),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["converged"] and doc["residual_unit"] == "mm" and doc["residual_rms"] < 0.05
    assert {"wire[0].anchor", "wire[1].anchor", "wire[0].length_offset", "wire[1].length_offset"} <= set(doc["nuisance"])
    sensors = doc["sensors"]
    assert [s["rows"] for s in sensors] == [300, 300]
    for s, a, o in zip(sensors, anchors, offsets):
        assert np.allclose(s["anchor_mm"], a, atol=1.0) and s["length_offset_mm"] == pytest.approx(o, abs=1.0)
        assert s["residual_rms_mm"] < 0.05 < s["nominal_residual_rms_mm"]
    # the first sensor's figures keep their single-sensor keys
    assert doc["anchor_mm"] == sensors[0]["anchor_mm"]
    # the nominal model held out at new poses of both wires vs the calibrated one
    model = load_robot(out)
    q = _poses(100, 40)
    for a, o in zip(anchors, offsets):
        held = DistanceSamples(q=q, length=np.linalg.norm(true.fk(q)[:, :3, 3] - a, axis=1) - o)
        assert (residual_stats(length_residuals(model, held, *fit_anchor_offset(held, model)))["rms_mm"]
                < 0.2 * residual_stats(length_residuals(nominal, held, *fit_anchor_offset(held, nominal)))["rms_mm"])


def test_a_model_with_no_parameter_identified_says_so_in_words(tmp_path, capsys):
    """issue 13: on the IRB 120 draw-wire data no parameter is determined by the data alone; the model
    file, the printed summary and stderr say so in words instead of passing it off as a calibration."""
    from perigon.cli import main
    from perigon.model import load_robot

    for extra in ([], ["--free-tool"]):
        out = tmp_path / f"m{len(extra)}.toml"
        assert main(["calibrate", "data/irb120-draw-wire/samples.csv", "--method", "distance", "--robot",
                     "abb-irb120", "--out", str(out), *extra]) == 0
        text = capsys.readouterr()
        cal = load_robot(out).calibration
        assert cal["identified"] == []
        assert cal["verdict"].startswith("0 of 25 kinematic parameters identified")
        assert cal["notes"][0] == cal["verdict"]
        assert "perigon: warning: 0 of 25 kinematic parameters identified" in text.err
        assert "it is no calibration" in text.out
    # a calibration whose data determine parameters carries no such words
    out = tmp_path / "pec.toml"
    assert main(["calibrate", "examples/real-rig", "--method", "pec", "--out", str(out)]) == 0
    assert "verdict" not in load_robot(out).calibration
    assert "0 of" not in capsys.readouterr().err
