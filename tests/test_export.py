"""perigon export: URDF (checked against an independent URDF parser), JSON, DH table; the CLI."""
from __future__ import annotations

import csv
import datetime as dt
import io
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from perigon.cli import main
from perigon.export import DH_TABLE_HEADER, joint_origins, to_dh_table, to_json, to_urdf
from perigon.model import RobotModel, load_robot, model_from_dict

yourdfpy = pytest.importorskip("yourdfpy")


def _perturbed(base: RobotModel, convention: str, seed: int) -> RobotModel:
    """A model in ``convention`` with random parameters everywhere, including every beta."""
    rng = np.random.default_rng(seed)
    n = base.n_joints
    params = base.params.copy()
    params[:, 0] += rng.normal(0.0, 20.0, n)              # a [mm]
    params[:, 1] += rng.normal(0.0, 0.2, n)               # alpha [rad]
    params[:, 2] += rng.normal(0.0, 20.0, n)              # d [mm]
    params[:, 3] += rng.uniform(-math.pi, math.pi, n)     # theta [rad]
    params[:, 4] = rng.uniform(-0.5, 0.5, n)              # beta [rad]
    return replace(base, name=f"random-{convention}", convention=convention, params=params,
                   calibration={"method": "test", "nominal": base.name,
                                "date": dt.datetime(2024, 5, 1, 12, 30)})


MODELS = {
    "er3b-c30": lambda: load_robot("er3b-c30"),
    "ur5e": lambda: load_robot("ur5e"),
    "random-mdh": lambda: _perturbed(load_robot("er3b-c30"), "mdh", 1),
    "random-dh": lambda: _perturbed(load_robot("ur5e"), "dh", 2),
}


def _random_q(model: RobotModel, count: int, seed: int) -> np.ndarray:
    lo, hi = model.finite_limits().T
    return np.random.default_rng(seed).uniform(lo, hi, size=(count, model.n_joints))


def _urdf_flange_poses(urdf, q: np.ndarray) -> np.ndarray:
    out = np.empty((q.shape[0], 4, 4))
    for i, qi in enumerate(q):
        urdf.update_cfg(qi)
        out[i] = urdf.get_transform("flange", "base_link")
    out[:, :3, 3] *= 1000.0                                # URDF metres -> mm
    return out


def _rotation_angle(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    cos = (np.trace(np.swapaxes(r_a, 1, 2) @ r_b, axis1=1, axis2=2) - 1.0) / 2.0
    # arccos is flat at 1: measure the angle via the skew part instead
    skew = r_a @ np.swapaxes(r_b, 1, 2)
    sin = np.linalg.norm(np.stack([skew[:, 2, 1] - skew[:, 1, 2], skew[:, 0, 2] - skew[:, 2, 0],
                                   skew[:, 1, 0] - skew[:, 0, 1]], axis=1), axis=1) / 2.0
    return np.arctan2(sin, cos)


# ---------------------------------------------------------------------- URDF


@pytest.mark.parametrize("name", list(MODELS))
def test_joint_origins_reproduce_the_chain(name):
    model = MODELS[name]()
    q = _random_q(model, 50, 3)
    origins = joint_origins(model)
    c, s = np.cos(q), np.sin(q)
    t = np.broadcast_to(origins[0], (q.shape[0], 4, 4)).copy()
    for j in range(model.n_joints):
        rz = np.zeros((q.shape[0], 4, 4))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = c[:, j], -s[:, j], s[:, j], c[:, j]
        rz[:, 2, 2] = rz[:, 3, 3] = 1.0
        t = t @ rz @ origins[j + 1]
    np.testing.assert_allclose(t, model.fk(q), atol=1e-9)


@pytest.mark.parametrize("name", list(MODELS))
def test_urdf_flange_matches_perigon_fk(name, tmp_path):
    model = MODELS[name]()
    model_file = tmp_path / "model.toml"
    model.save(model_file)
    out = tmp_path / "robot.urdf"
    assert main(["export", str(model_file), "--format", "urdf", "--out", str(out)]) == 0
    urdf = yourdfpy.URDF.load(str(out), load_meshes=False)
    assert urdf.validate()
    assert urdf.actuated_joint_names == [f"joint{j + 1}" for j in range(model.n_joints)]

    loaded = load_robot(model_file)                        # what the file holds, as perigon reads it
    q = _random_q(loaded, 200, 4)
    q[0] = 0.0                                             # zero in URDF is q = 0 in perigon
    want = loaded.fk(q)
    got = _urdf_flange_poses(urdf, q)
    pos_err = np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1)
    rot_err = _rotation_angle(got[:, :3, :3], want[:, :3, :3])
    assert pos_err.max() < 1e-6, pos_err.max()             # mm
    assert rot_err.max() < 1e-9, rot_err.max()             # rad


def test_urdf_limits_and_units_comment():
    model = load_robot("er3b-c30")
    text = to_urdf(model)
    assert "METRES" in text and "RADIANS" in text
    urdf = yourdfpy.URDF.load(io.StringIO(text), load_meshes=False)
    joints = {j.name: j for j in urdf.robot.joints}
    for j in range(model.n_joints):
        joint = joints[f"joint{j + 1}"]
        assert joint.type == "revolute"
        np.testing.assert_allclose([joint.limit.lower, joint.limit.upper], model.limits[j], atol=1e-14)
    assert joints["flange_fixed"].type == "fixed"
    assert joints["flange_fixed"].child == "flange"
    # the flange offset d6 = 78.5 mm sits in the fixed joint, in metres
    np.testing.assert_allclose(joints["flange_fixed"].origin[:3, 3], [0.0, 0.0, 0.0785], atol=1e-15)


def test_urdf_unlimited_joint_is_continuous():
    model = load_robot("ur5e")
    limits = model.limits.copy()
    limits[5] = (-np.inf, np.inf)
    urdf = yourdfpy.URDF.load(io.StringIO(to_urdf(replace(model, limits=limits))), load_meshes=False)
    types = {j.name: j.type for j in urdf.robot.joints}
    assert types["joint6"] == "continuous" and types["joint5"] == "revolute"


def test_urdf_escapes_the_robot_name():
    model = replace(load_robot("ur5e"), name='arm "A" & <B>')
    urdf = yourdfpy.URDF.load(io.StringIO(to_urdf(model)), load_meshes=False)
    assert urdf.robot.name == 'arm "A" & <B>'


# ---------------------------------------------------------------------- JSON and DH table


def test_json_holds_parameters_in_mm_deg_and_the_calibration():
    model = MODELS["random-mdh"]()
    doc = json.loads(to_json(model))
    assert doc["name"] == "random-mdh" and doc["convention"] == "mdh"
    assert doc["units"] == {"length": "mm", "angle": "deg"}
    assert len(doc["joints"]) == model.n_joints
    for j, row in enumerate(doc["joints"]):
        a, alpha, d, theta, beta = model.params[j]
        assert row["joint"] == j + 1
        assert row["a_mm"] == pytest.approx(a, abs=1e-11)
        assert row["d_mm"] == pytest.approx(d, abs=1e-11)
        assert row["alpha_deg"] == pytest.approx(math.degrees(alpha), abs=1e-11)
        assert row["theta_deg"] == pytest.approx(math.degrees(theta), abs=1e-11)
        assert row["beta_deg"] == pytest.approx(math.degrees(beta), abs=1e-11)
        assert row["limits_deg"] == pytest.approx(np.degrees(model.limits[j]), abs=1e-11)
    assert doc["calibration"] == {"method": "test", "nominal": "ER3B-C30", "date": "2024-05-01T12:30:00"}


def test_dh_table_rebuilds_the_same_model():
    model = MODELS["random-dh"]()
    rows = list(csv.DictReader(io.StringIO(to_dh_table(model))))
    assert tuple(rows[0]) == DH_TABLE_HEADER
    assert [int(r["joint"]) for r in rows] == list(range(1, model.n_joints + 1))
    doc = {"name": "rebuilt", "convention": model.convention,
           "joints": [{"a": float(r["a_mm"]), "alpha": float(r["alpha_deg"]), "d": float(r["d_mm"]),
                       "theta": float(r["theta_deg"]), "beta": float(r["beta_deg"]),
                       "limits": [float(r["min_deg"]), float(r["max_deg"])]} for r in rows]}
    rebuilt = model_from_dict(doc)
    q = _random_q(model, 50, 5)
    np.testing.assert_allclose(rebuilt.fk(q), model.fk(q), atol=1e-8)
    np.testing.assert_allclose(rebuilt.limits, model.limits, atol=1e-12)


def test_dh_table_unlimited_joint_has_empty_cells():
    model = load_robot("ur5e")
    limits = model.limits.copy()
    limits[0] = (-np.inf, np.inf)
    rows = list(csv.DictReader(io.StringIO(to_dh_table(replace(model, limits=limits)))))
    assert rows[0]["min_deg"] == "" and rows[0]["max_deg"] == ""
    assert float(rows[1]["min_deg"]) == -360.0


# ---------------------------------------------------------------------- CLI


def test_cli_writes_stdout_without_out(capsys):
    assert main(["export", "er3b-c30", "--format", "dh-table"]) == 0
    captured = capsys.readouterr()
    assert captured.out == to_dh_table(load_robot("er3b-c30"))
    assert "dh convention" in captured.err                 # the table alone does not say it


def test_cli_json_to_file(tmp_path, capsys):
    out = tmp_path / "sub" / "ur5e.json"
    assert main(["export", "ur5e", "--format", "json", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["name"] == "UR5e"
    assert str(out) in capsys.readouterr().out


def test_cli_refuses_to_overwrite_the_model(tmp_path, capsys):
    model_file = tmp_path / "m.toml"
    load_robot("er3b-c30").save(model_file)
    before = model_file.read_bytes()
    assert main(["export", str(model_file), "--format", "json", "--out", str(model_file)]) == 2
    assert model_file.read_bytes() == before
    err = capsys.readouterr().err
    assert "refusing to overwrite" in err and len(err.strip().splitlines()) == 1


def test_cli_bad_model_and_format(tmp_path, capsys):
    assert main(["export", str(tmp_path / "missing.toml"), "--format", "urdf"]) == 2
    assert "file not found" in capsys.readouterr().err
    assert main(["export", "er3b-c30", "--format", "sdf"]) == 2
    assert "Traceback" not in capsys.readouterr().err
    assert not any(Path(tmp_path).iterdir())


def test_fitted_tool_and_anchor_are_exported(tmp_path, capsys):
    """issue 13: export kept the kinematic table only; the fitted wire anchor and attachment (and a
    tracker's reflector) are frames of the URDF, entries of the JSON, and a note for the DH table."""
    import json as _json
    import xml.etree.ElementTree as ET

    from perigon.cli import main

    model = tmp_path / "wire.toml"
    assert main(["calibrate", "data/irb120-draw-wire/samples.csv", "--method", "distance", "--robot", "abb-irb120",
                 "--free-tool", "--out", str(model)]) == 0
    capsys.readouterr()
    from perigon.model import load_robot

    cal = load_robot(model).calibration
    assert main(["export", str(model), "--format", "urdf"]) == 0
    urdf = ET.fromstring(capsys.readouterr().out)
    joints = {j.get("name"): j for j in urdf.iter("joint")}
    anchor = [float(v) for v in joints["wire_anchor_fixed"].find("origin").get("xyz").split()]
    assert joints["wire_anchor_fixed"].find("parent").get("link") == "base_link"
    assert anchor == pytest.approx([v / 1000 for v in cal["anchor_mm"]], abs=1e-12)
    attach = [float(v) for v in joints["wire_attachment_fixed"].find("origin").get("xyz").split()]
    assert joints["wire_attachment_fixed"].find("parent").get("link") == "flange"
    assert attach == pytest.approx([v / 1000 for v in cal["tool_mm"]], abs=1e-12)
    assert main(["export", str(model), "--format", "json"]) == 0
    doc = _json.loads(capsys.readouterr().out)
    assert {p["name"] for p in doc["fitted_points"]} == {"wire_anchor", "wire_attachment"}
    assert main(["export", str(model), "--format", "dh-table"]) == 0
    assert "wire_anchor (" in capsys.readouterr().err


def test_reflector_of_a_tracker_calibration_is_exported(tmp_path, capsys):
    from perigon.cli import main

    sim = tmp_path / "sim"
    assert main(["simulate", "--robot", "er3b-c30", "--errors", "random", "--seed", "3", "--sets", "2", "--out",
                 str(sim), "--tracker-points", "30", "--tracker-tool", "20,-10,60"]) == 0
    model = tmp_path / "t.toml"
    assert main(["calibrate", str(sim), "--method", "tracker", "--out", str(model)]) == 0
    capsys.readouterr()
    assert main(["export", str(model), "--format", "urdf"]) == 0
    urdf = capsys.readouterr().out
    assert '<joint name="reflector_fixed" type="fixed">' in urdf and '<link name="reflector"/>' in urdf
