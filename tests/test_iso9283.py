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
    assert "ISO 9283" in out and "barycentre" in out and "l̄ + 3 S_l" in out and "D̄ - D_c" in out and "P2 -> P4" in out
    assert "7.2.1" not in out          # definitions, not clause numbers quoted from memory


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


# ---------------------------------------------------------------------- from measurements (issue 13)


def _measured_file(tmp_path, *, with_cmd=True):
    """Three cycles through P1..P5, attained positions written by hand (mm), commanded given."""
    cmd = {"P1": (500.0, 0.0, 300.0), "P2": (420.0, -80.0, 220.0), "P3": (580.0, -80.0, 220.0),
           "P4": (580.0, 80.0, 380.0), "P5": (420.0, 80.0, 380.0)}
    # attained = commanded + a fixed offset per pose + a small scatter per cycle
    offset = {"P1": (0.10, 0.00, 0.00), "P2": (0.00, 0.20, 0.00), "P3": (0.00, 0.00, -0.30),
              "P4": (0.05, 0.05, 0.05), "P5": (-0.10, 0.00, 0.10)}
    scatter = [(0.01, 0.0, 0.0), (-0.01, 0.0, 0.0), (0.0, 0.02, 0.0)]
    lines = ["Pose,Cycle,X,Y,Z" + (",x_cmd,y_cmd,z_cmd" if with_cmd else "")]
    for c in range(3):
        for p in ("P1", "P5", "P4", "P3", "P2"):
            a = np.add(np.add(cmd[p], offset[p]), scatter[c])
            row = [p, str(c + 1)] + [f"{v:.4f}" for v in a] + ([f"{v:.4f}" for v in cmd[p]] if with_cmd else [])
            lines.append(",".join(row))
    f = tmp_path / "measured.csv"
    f.write_text("\n".join(lines) + "\n")
    return f, cmd, offset, scatter


def test_evaluate_matches_a_hand_computation(tmp_path, capsys):
    f, cmd, offset, scatter = _measured_file(tmp_path)
    assert main(["iso9283", "evaluate", str(f), "--frame", "base", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    # by hand: the scatter of the three cycles is (+0.01, 0, 0), (-0.01, 0, 0), (0, 0.02, 0): its mean is
    # (0, 0.02/3, 0), so the barycentre of P1 is cmd + (0.10, 0.00667, 0): AP = sqrt(0.1^2 + 0.00667^2)
    s_mean = np.mean(scatter, axis=0)
    for p in cmd:
        ap = float(np.linalg.norm(np.add(offset[p], s_mean)))
        assert doc["poses"][p]["AP_mm"] == pytest.approx(ap, abs=1e-9)
    # RP: distances of the three scatter points from their mean, l = |s_j - s_mean|
    lj = [float(np.linalg.norm(np.subtract(s, s_mean))) for s in scatter]
    l_mean = sum(lj) / 3
    s_l = math.sqrt(sum((v - l_mean) ** 2 for v in lj) / 2)
    for p in cmd:
        assert doc["poses"][p]["RP_mm"] == pytest.approx(l_mean + 3 * s_l, abs=1e-9)
    # AD between P2 and P4 over the three cycles: the scatter is the same for both poses in a cycle, so
    # every attained distance is |(P4 + o4) - (P2 + o2)|
    d = float(np.linalg.norm(np.add(cmd["P4"], offset["P4"]) - np.add(cmd["P2"], offset["P2"])))
    d_c = float(np.linalg.norm(np.subtract(cmd["P4"], cmd["P2"])))
    dist = doc["distance"]
    assert dist["pair"] == ["P2", "P4"] and dist["cycles"] == 3
    assert dist["AD_mm"] == pytest.approx(d - d_c, abs=1e-9)
    assert dist["RD_mm"] == pytest.approx(0.0, abs=1e-9)
    assert main(["iso9283", "evaluate", str(f), "--frame", "base"]) == 0
    text = capsys.readouterr().out
    assert "barycentre" in text and "l̄ + 3 S_l" in text and "D̄ - D_c" in text


def test_evaluate_in_the_fitted_frame_and_with_joints_through_a_model(tmp_path, capsys):
    f, cmd, offset, scatter = _measured_file(tmp_path)
    # a rigid motion of every measured position changes nothing in the fitted frame's RP and AD
    text = f.read_text().splitlines()
    c, s = math.cos(0.4), math.sin(0.4)
    out = [text[0]]
    for line in text[1:]:
        cells = line.split(",")
        x, y, z = (float(v) for v in cells[2:5])
        cells[2:5] = [f"{c * x - s * y + 1000:.6f}", f"{s * x + c * y - 250:.6f}", f"{z + 40:.6f}"]
        out.append(",".join(cells))
    g = tmp_path / "moved.csv"
    g.write_text("\n".join(out) + "\n")
    assert main(["iso9283", "evaluate", str(f), "--frame", "base", "--json"]) == 0
    base = json.loads(capsys.readouterr().out)
    assert main(["iso9283", "evaluate", str(g), "--json"]) == 0
    fit = json.loads(capsys.readouterr().out)
    for p in cmd:
        assert fit["poses"][p]["RP_mm"] == pytest.approx(base["poses"][p]["RP_mm"], abs=1e-5)
    # the fit makes the barycentres as close to the commanded positions as a rigid motion can
    assert sum(v["AP_mm"] ** 2 for v in fit["poses"].values()) <= sum(v["AP_mm"] ** 2 for v in base["poses"].values())
    assert fit["distance"]["AD_mm"] == pytest.approx(base["distance"]["AD_mm"], abs=1e-5)
    # commanded positions from joints: poses written by `iso9283 poses`, measured where the model says
    poses = tmp_path / "poses.csv"
    assert main(["iso9283", "poses", "--robot", "er3b-c30", "--cube-center", "450,0,300", "--cube-side", "200",
                 "--out", str(poses)]) == 0
    capsys.readouterr()
    rows = [line.split(",") for line in poses.read_text().splitlines()]
    assert rows[0][:7] == ["pose", "x_cmd", "y_cmd", "z_cmd", "roll", "pitch", "yaw"]
    from perigon.model import load_robot

    robot = load_robot("er3b-c30")
    meas = ["pose,cycle,x,y,z,q1,q2,q3,q4,q5,q6"]
    for cyc in range(2):
        for r in rows[1:]:
            q = [float(v) for v in r[7:13]]
            p = robot.fk(np.radians(q))[0, :3, 3]
            assert np.allclose(p, [float(v) for v in r[1:4]], atol=1e-6)   # the joints reach the pose
            meas.append(",".join([r[0], str(cyc + 1), *(f"{v + 0.001 * cyc:.6f}" for v in p), *r[7:13]]))
    m = tmp_path / "joints-measured.csv"
    m.write_text("\n".join(meas) + "\n")
    assert main(["iso9283", "evaluate", str(m), "--model", "er3b-c30", "--frame", "base", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for p in ("P1", "P2", "P3", "P4", "P5"):
        assert doc["poses"][p]["AP_mm"] == pytest.approx(0.0005 * math.sqrt(3), abs=1e-6)


def test_evaluate_refuses_what_it_cannot_compute(tmp_path, capsys):
    f, *_ = _measured_file(tmp_path, with_cmd=False)
    assert main(["iso9283", "evaluate", str(f)]) == 2
    assert "no commanded positions" in capsys.readouterr().err
    once = tmp_path / "once.csv"
    once.write_text("pose,x,y,z,x_cmd,y_cmd,z_cmd\nP1,1,2,3,1,2,3\nP2,4,5,6,4,5,6\n")
    assert main(["iso9283", "evaluate", str(once), "--frame", "base"]) == 2
    assert "measured only once" in capsys.readouterr().err
