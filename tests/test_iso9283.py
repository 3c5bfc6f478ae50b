"""ISO 9283 figures: cube geometry, the AP / RP / AD formulas, the simulated test, `validate --iso9283`."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from perigon.cli import main
from perigon.iso9283 import (CYCLE_ORDER, cube_points, distance_accuracy, pose_accuracy, pose_repeatability,
                             simulate_test)
from perigon.model import load_robot
from perigon.sim.tracker import sample_configurations
from perigon.sim.world import NoiseSettings, robot_errors


def test_cube_points_follow_the_standard():
    c = np.array([400.0, -50.0, 300.0])
    p = cube_points(c, 200.0)
    assert p.shape == (5, 3) and np.allclose(p[0], c)
    diag = 200.0 * math.sqrt(3.0)
    corners = c + 100.0 * np.array([[-1, -1, -1], [1, -1, -1], [1, 1, 1], [-1, 1, 1]])
    # P2..P5 at 10 % of the diagonal length from the corners, on the diagonals through P1
    assert np.allclose(np.linalg.norm(p[1:] - corners, axis=1), 0.1 * diag)
    assert np.allclose(np.linalg.norm(p[1:] - c, axis=1), 0.4 * diag)
    assert np.allclose(p[1] + p[3], 2 * c) and np.allclose(p[2] + p[4], 2 * c)   # P2-P4, P3-P5 opposite
    normal = np.cross(p[1] - c, p[2] - c)
    assert np.allclose((p[1:] - c) @ normal, 0.0)                                 # one diagonal plane
    assert CYCLE_ORDER == (0, 4, 3, 2, 1)                                          # P1, P5, P4, P3, P2


def test_pose_accuracy_and_repeatability_formulas():
    cmd = np.array([10.0, 20.0, 30.0])
    # eight points on a circle of radius 0.05 mm about a barycentre 0.3, -0.4, 0 mm from the command
    ang = np.linspace(0, 2 * math.pi, 8, endpoint=False)
    ring = np.column_stack((0.05 * np.cos(ang), 0.05 * np.sin(ang), np.zeros(8)))
    att = cmd + np.array([0.3, -0.4, 0.0]) + ring
    ap, comp = pose_accuracy(att, cmd)
    assert ap == pytest.approx(0.5) and comp == pytest.approx([0.3, -0.4, 0.0])
    assert pose_repeatability(att) == pytest.approx(0.05)            # every l_j = 0.05: S_l = 0
    # l_j = 1, 3 (mean 2, S_l = sqrt(2)): RP = 2 + 3 sqrt(2)
    two = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 3.0, 0], [0, -3.0, 0]])
    assert pose_repeatability(two) == pytest.approx(2.0 + 3.0 * math.sqrt(4.0 / 3.0))
    with pytest.raises(ValueError):
        pose_repeatability(att[:1])


def test_distance_accuracy_formula():
    a = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    b = np.array([[100.2, 0, 0], [100.1, 0, 0]])
    ad, d_mean, d_c = distance_accuracy(a, b, [0, 0, 0], [100, 0, 0])
    assert (d_c, d_mean) == pytest.approx((100.0, 100.1)) and ad == pytest.approx(0.1)


def _setup(noise: NoiseSettings, errors: str = "paper-table1"):
    nominal = load_robot("er3b-c30")
    true = robot_errors(nominal, errors)
    q_ref = sample_configurations(nominal, 40, np.random.default_rng(1))
    return nominal, true, q_ref


def test_without_noise_the_true_model_is_exact_and_rp_is_zero():
    nominal, true, q_ref = _setup(NoiseSettings.off())
    test = simulate_test(true, NoiseSettings.off(), {"nominal": nominal, "truth": true}, nominal, q_ref, cycles=5)
    f_true, f_nom = test.figures["truth"], test.figures["nominal"]
    assert np.max(f_true.ap_mm) < 1e-6 and np.max(f_true.rp_mm) < 1e-9 and abs(f_true.ad_mm) < 1e-6
    assert np.min(f_nom.ap_mm) > 0.3 and np.max(f_nom.rp_mm) < 1e-9
    # the attained position really is the truth's forward kinematics of the nominal controller's joints
    assert np.allclose(f_nom.attained_mm[0], f_nom.attained_mm[-1])


def test_repeatability_comes_from_the_noise_model_and_is_common_to_models():
    noise = replace(NoiseSettings(), tracker_mpe_mm=(0.0, 0.0))
    nominal, true, q_ref = _setup(noise)
    one = simulate_test(true, noise, {"nominal": nominal, "truth": true}, nominal, q_ref, cycles=30, seed=4)
    two = simulate_test(true, replace(noise, joint_rad=2 * noise.joint_rad), {"nominal": nominal, "truth": true},
                        nominal, q_ref, cycles=30, seed=4)
    rp_n, rp_t = one.figures["nominal"].rp_mm, one.figures["truth"].rp_mm
    assert np.allclose(rp_n, rp_t, rtol=0.05)                # same draws: the model hardly matters
    assert np.allclose(two.figures["truth"].rp_mm, 2 * rp_t, rtol=1e-3)   # linear in the joint noise
    assert 0.005 < rp_t.mean() < 0.2                         # ~0.02 mm repeatability robot: tens of um
    assert one.cycles == 30 and one.figures["truth"].attained_mm.shape == (30, 5, 3)


def test_cli_validate_iso9283(tmp_path, capsys):
    sim = tmp_path / "sim"
    assert main(["simulate", "--out", str(sim), "--sets", "3", "--seed", "2", "--tracker-points", "30"]) == 0
    model = tmp_path / "m.toml"
    # the simulated tracker measures the flange itself here: the reflector offset is known (0, 0, 0)
    assert main(["calibrate", str(sim), "--method", "tracker", "--fix", "tool", "--out", str(model)]) == 0
    capsys.readouterr()
    assert main(["validate", str(model), str(sim / "tracker.csv"), "--iso9283", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["iso9283"]
    assert doc["cycles"] == 30 and doc["cube_side_mm"] == 200.0 and set(doc["points_mm"]) == {"P1", "P2", "P3",
                                                                                              "P4", "P5"}
    nom, cal, tru = (doc["models"][k] for k in ("nominal", "calibrated", "truth"))
    for p in doc["points_mm"]:
        assert cal["AP_registered_mm"][p] < 0.2 * nom["AP_registered_mm"][p]
        assert tru["AP_mm"][p] < 0.02
    assert abs(cal["AD_mm"]) < abs(nom["AD_mm"])
    # text output names the figures and the clauses
    assert main(["validate", str(model), str(sim / "tracker.csv"), "--iso9283", "--cycles", "5"]) == 0
    out = capsys.readouterr().out
    assert "ISO 9283" in out and "7.2.1" in out and "7.2.2" in out and "7.4.2" in out and "P2 -> P4" in out


def test_cli_iso9283_input_errors(tmp_path, capsys):
    sim = tmp_path / "sim"
    assert main(["simulate", "--out", str(sim), "--sets", "1", "--seed", "2", "--tracker-points", "10"]) == 0
    (sim / "truth.toml").rename(tmp_path / "elsewhere.toml")
    model = str(sim / "nominal.toml")
    assert main(["validate", model, str(sim / "tracker.csv"), "--nominal", "er3b-c30", "--iso9283"]) == 2
    assert "truth.toml" in capsys.readouterr().err
    assert main(["validate", model, str(sim / "tracker.csv"), "--nominal", "er3b-c30", "--iso9283",
                 "--truth", str(tmp_path / "elsewhere.toml"), "--cube-center", "5000,0,0"]) == 2
    assert "not reachable" in capsys.readouterr().err
    assert main(["validate", model, str(sim / "tracker.csv"), "--nominal", "er3b-c30", "--iso9283",
                 "--truth", str(sim / "rig.toml")]) == 2
    assert "truth" in capsys.readouterr().err
