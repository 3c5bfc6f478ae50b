"""perigon compensate: joint angles from a calibrated model, target filtering for a nominal controller."""
from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from perigon.cli import main
from perigon.compensate import compensate, nominal_for, read_targets, result_columns
from perigon.errors import InputError
from perigon.kinematics import rotation_error
from perigon.model import RobotModel, load_robot
from perigon.poses import pose_from_xyzrpy, xyzrpy_from_pose

ERR_MM, ERR_DEG = 0.2, 0.03


def _true_robot() -> RobotModel:
    """ER3B-C30 with small errors on every length (+0.2 mm) and angle (+0.03 deg) parameter."""
    nominal = load_robot("er3b-c30")
    p = nominal.params.copy()
    p[:, [0, 2]] += ERR_MM
    p[:, [1, 3, 4]] += np.radians(ERR_DEG)
    return replace(nominal, name="ER3B-C30 (calibrated)", params=p,
                   calibration={"method": "test", "nominal": "er3b-c30"})


def _write_targets(path: Path, rows: np.ndarray, header: str = "x,y,z,roll,pitch,yaw") -> None:
    lines = [header] + [",".join(repr(float(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")


def _workspace_targets(count: int, seed: int) -> np.ndarray:
    """Rows x, y, z [mm], roll, pitch, yaw [deg] of reachable flange poses well inside the limits."""
    nominal = load_robot("er3b-c30")
    lo, hi = nominal.finite_limits().T
    q = np.random.default_rng(seed).uniform(0.6 * lo, 0.6 * hi, size=(count, nominal.n_joints))
    rows = xyzrpy_from_pose(nominal.fk(q))
    rows[:, 3:] = np.degrees(rows[:, 3:])
    return rows


def _read_out(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _poses(rows_mm_deg: np.ndarray) -> np.ndarray:
    return pose_from_xyzrpy(np.column_stack((rows_mm_deg[:, :3], np.radians(rows_mm_deg[:, 3:]))))


@pytest.fixture()
def setup(tmp_path):
    model_file = tmp_path / "calibrated.toml"
    _true_robot().save(model_file)
    rows = np.vstack([_workspace_targets(20, 7), [2000.0, 0.0, 2000.0, 0.0, 0.0, 0.0]])
    targets_file = tmp_path / "targets.csv"
    _write_targets(targets_file, rows)
    return model_file, targets_file, rows


def test_compensation_reaches_targets_that_the_nominal_controller_misses(setup, tmp_path, capsys):
    model_file, targets_file, rows = setup
    out = tmp_path / "out.csv"
    status = main(["compensate", str(model_file), str(targets_file), "--out", str(out)])
    captured = capsys.readouterr()
    assert status == 1                                     # the 2 m target is unreachable

    table = _read_out(out)
    assert list(table[0]) == result_columns(6)
    assert [int(r["row"]) for r in table] == list(range(1, 22))     # nothing dropped
    assert [r["status"] for r in table[:20]] == ["ok"] * 20
    np.testing.assert_array_equal([[float(r[c]) for c in ("x", "y", "z", "roll", "pitch", "yaw")]
                                   for r in table], rows)

    true = load_robot(model_file)                          # the robot as the file describes it
    nominal = load_robot("er3b-c30")
    targets = _poses(rows[:20])
    q = np.radians([[float(r[f"q{j}"]) for j in range(1, 7)] for r in table[:20]])
    assert true.within_limits(q).all()

    # the true robot at the compensated joints reaches every target
    reached = true.fk(q)
    pos_err = np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1)
    rot_err = np.linalg.norm(rotation_error(targets[:, :3, :3], reached[:, :3, :3]), axis=1)
    assert pos_err.max() < 1e-6
    assert rot_err.max() < 1e-9

    # a nominal controller given the raw targets (same IK branch) misses by the error magnitude
    raw = nominal.ik(targets, q)
    assert raw.success.all()
    missed = true.fk(raw.q)
    miss = np.linalg.norm(missed[:, :3, 3] - targets[:, :3, 3], axis=1)
    assert miss.min() > 0.1 and miss.max() < 5.0, (miss.min(), miss.max())

    # target filtering: the command pose is the nominal FK of the compensated joints ...
    cmd = np.array([[float(r[f"cmd_{c}"]) for c in ("x", "y", "z", "roll", "pitch", "yaw")]
                    for r in table[:20]])
    cmd_pose = _poses(cmd)
    nominal_at_q = nominal.fk(q)
    np.testing.assert_allclose(cmd_pose[:, :3, 3], nominal_at_q[:, :3, 3], atol=1e-9)
    cmd_rot = np.linalg.norm(rotation_error(nominal_at_q[:, :3, :3], cmd_pose[:, :3, :3]), axis=1)
    assert cmd_rot.max() < 1e-12
    # ... so a nominal controller fed the command pose drives the true robot onto the target
    filtered = nominal.ik(cmd_pose, q)
    assert filtered.success.all()
    on_target = true.fk(filtered.q)
    assert np.linalg.norm(on_target[:, :3, 3] - targets[:, :3, 3], axis=1).max() < 1e-6
    # and the command differs from the raw target by about the error magnitude
    shift = np.linalg.norm(cmd[:, :3] - rows[:20, :3], axis=1)
    assert shift.min() > 0.1 and shift.max() < 5.0

    # the far target: in the file, empty joints, reported on stderr
    far = table[20]
    assert far["status"] == "unreachable"
    assert all(far[c] == "" for c in result_columns(6)[7:-1])
    assert "row 22: unreachable" in captured.err          # its row in the file, the header being row 1
    assert "1 unreachable" in captured.out


def test_all_reachable_exits_zero_and_nominal_flag(setup, tmp_path, capsys):
    model_file, targets_file, rows = setup
    _write_targets(targets_file, rows[:5])
    out = tmp_path / "out.csv"
    assert main(["compensate", str(model_file), str(targets_file), "--out", str(out),
                 "--nominal", "er3b-c30"]) == 0
    assert [r["status"] for r in _read_out(out)] == ["ok"] * 5
    assert capsys.readouterr().err == ""


def test_wrong_nominal_changes_the_commands(setup, tmp_path):
    """--nominal really is used: the nominal model is the calibrated one -> cmd equals target."""
    model_file, targets_file, rows = setup
    _write_targets(targets_file, rows[:3])
    out = tmp_path / "out.csv"
    assert main(["compensate", str(model_file), str(targets_file), "--out", str(out),
                 "--nominal", str(model_file)]) == 0
    table = _read_out(out)
    cmd = np.array([[float(r[f"cmd_{c}"]) for c in ("x", "y", "z")] for r in table])
    np.testing.assert_allclose(cmd, rows[:3, :3], atol=1e-6)


def test_near_singular_target_is_flagged():
    # theta errors only: twist errors or a wrist offset would keep axes 4 and 6 from aligning
    nominal = load_robot("er3b-c30")
    params = nominal.params.copy()
    params[:, 3] += np.radians(ERR_DEG)
    true = replace(nominal, params=params)
    q = np.radians([[10.0, 20.0, -30.0, 40.0, 90.0 - ERR_DEG, 50.0]])   # wrist axes 4 and 6 aligned
    jac = true.joint_jacobian(q)
    jac[:, 3:] *= 200.0
    sv = np.linalg.svd(jac, compute_uv=False)
    assert sv[0, -1] / sv[0, 0] < 1e-6                     # precondition: really singular
    result = compensate(true, nominal, true.fk(q))
    assert result.status.tolist() == ["near_singular"]
    assert result.position_error_mm[0] < 1e-6


def test_default_nominal_needs_calibration_table(tmp_path, capsys):
    model_file = tmp_path / "m.toml"
    replace(_true_robot(), calibration={}).save(model_file)
    targets_file = tmp_path / "t.csv"
    _write_targets(targets_file, _workspace_targets(2, 1))
    assert main(["compensate", str(model_file), str(targets_file), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "--nominal" in err and str(model_file) in err
    assert not (tmp_path / "o.csv").exists()


def test_nominal_resolution():
    true = _true_robot()
    assert nominal_for(true, None).name == "ER3B-C30"
    assert nominal_for(replace(true, calibration={"nominal": "ER3B-C30"}), None).name == "ER3B-C30"
    assert nominal_for(true, None, "ur5e").name == "UR5e"
    with pytest.raises(InputError, match="neither a built-in"):
        nominal_for(replace(true, calibration={"nominal": "er3b"}), None)


def test_refuses_to_overwrite_an_input(setup, capsys):
    model_file, targets_file, _ = setup
    before = targets_file.read_bytes()
    assert main(["compensate", str(model_file), str(targets_file), "--out", str(targets_file)]) == 2
    assert targets_file.read_bytes() == before
    assert "refusing to overwrite" in capsys.readouterr().err


@pytest.mark.parametrize("text, expect", [
    ("", ["empty"]),
    ("x,y,z,roll,pitch,yaw\n", ["no targets"]),
    ("x,y,z,roll,pitch\n1,2,3,4,5\n", ["column 'yaw'", "missing column"]),
    # rows count the header as row 1, blank lines counted (issue 17: as every other reader)
    ("x,y,z,roll,pitch,yaw\n400,0,500,0,0,0\n400,abc,500,0,0,0\n", ["row 3", "column 'y'", "not a number"]),
    ("x,y,z,roll,pitch,yaw\n\n400,0,500,0,0,0\n\n400,abc,500,0,0,0\n", ["row 5", "column 'y'", "not a number"]),
    ("x,y,z,roll,pitch,yaw\n400,0,nan,0,0,0\n", ["row 2", "column 'z'", "finite"]),
    ("x,y,z,roll,pitch,yaw\n400,0,500,inf,0,0\n", ["row 2", "column 'roll'", "finite"]),
    ("x,y,z,roll,pitch,yaw\n400,0,500,0,,0\n", ["row 2", "column 'pitch'", "empty cell"]),
    ("x,y,z,roll,pitch,yaw\n400,0,500,0,0\n", ["row 2", "has 5 fields, the header has 6"]),
    # targets in metres (issue 17)
    ("x,y,z,roll,pitch,yaw\n0.4,0,0.5,0,0,0\n0.35,0.1,0.45,0,0,0\n", ["row 2", "column 'x'", "look like metres"]),
])
def test_bad_targets_csv(tmp_path, capsys, text, expect):
    model_file = tmp_path / "m.toml"
    _true_robot().save(model_file)
    targets_file = tmp_path / "targets.csv"
    targets_file.write_text(text)
    out = tmp_path / "out.csv"
    assert main(["compensate", str(model_file), str(targets_file), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert str(targets_file) in err
    for piece in expect:
        assert piece in err, (piece, err)
    assert not out.exists()


def test_read_targets_ignores_extra_columns_and_blank_lines(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("name, yaw,pitch,roll,z,y,x\nA,3,2,1,30,20,10\n\nB,6,5,4,60,50,40\n")
    np.testing.assert_array_equal(read_targets(path), [[10, 20, 30, 1, 2, 3], [40, 50, 60, 4, 5, 6]])


def test_a_target_at_a_shoulder_singularity_is_named_near_singular_not_unreachable(tmp_path, capsys):
    """Issue 17: the wrist centre on axis 1 (a shoulder singularity) was reported 'unreachable, best
    attempt misses by 0.000 mm': the solver converges slowly there and stopped just short of its 1e-7 mm
    tolerance."""
    from scipy.optimize import minimize_scalar

    from perigon.poses import xyzrpy_from_pose

    robot = load_robot("er3b-c30")

    def conditioning(q2_deg: float) -> float:
        jac = robot.joint_jacobian(np.radians([[10.0, q2_deg, 0.0, 40.0, 30.0, 10.0]]))[0]
        jac[3:] *= 1000.0
        sv = np.linalg.svd(jac, compute_uv=False)
        return sv[-1] / sv[0]

    q2 = minimize_scalar(conditioning, bounds=(35.0, 48.0), method="bounded", options={"xatol": 1e-10}).x
    assert conditioning(q2) < 1e-6                          # really singular
    q = np.radians([[10.0, q2, 0.0, 40.0, 30.0, 10.0]])
    pose = xyzrpy_from_pose(robot.fk(q))[0]
    pose[3:] = np.degrees(pose[3:])
    targets = tmp_path / "targets.csv"
    targets.write_text("x,y,z,roll,pitch,yaw\n" + ",".join(repr(float(v)) for v in pose) + "\n")
    out = tmp_path / "out.csv"
    assert main(["compensate", "er3b-c30", str(targets), "--out", str(out), "--nominal", "er3b-c30"]) == 0
    err = capsys.readouterr().err
    assert f"{targets}, row 2: reached, but near a singularity" in err and "unreachable" not in err
    row = next(csv.DictReader(out.open()))
    assert row["status"] == "near_singular"
    got = np.radians([[float(row[f"q{j}"]) for j in range(1, 7)]])
    assert np.linalg.norm(robot.fk(got)[0, :3, 3] - pose[:3]) < 1e-3


def test_the_user_chooses_the_branch_by_seed_joints_or_a_configuration(tmp_path, capsys):
    """issue 13: compensate picked an inverse-kinematics branch silently; the user can ask for one."""
    from perigon.compensate import compensate, parse_configuration
    from perigon.model import load_robot

    robot = load_robot("er3b-c30")
    q_a = np.array([[0.3, -0.5, 0.8, 0.2, -0.6, 0.1]])
    target = robot.fk(q_a)
    default = compensate(robot, robot, target)
    assert np.allclose(default.q, q_a, atol=1e-6)                    # nearest the zero posture: this branch
    flipped = compensate(robot, robot, target, configuration=parse_configuration("q5>0", 6))
    assert flipped.status[0] == "ok" and flipped.q[0, 4] > 0
    assert np.allclose(robot.fk(flipped.q)[0], target[0], atol=1e-6)
    assert not np.allclose(flipped.q, q_a, atol=1e-3)                # another branch, same pose
    seeded = compensate(robot, robot, target, seed_q=flipped.q[0] + 0.05)
    assert np.allclose(seeded.q, flipped.q, atol=1e-6)               # the branch nearest the seed
    none = compensate(robot, robot, target, configuration=parse_configuration("q3<0", 6))
    assert none.status[0] == "unreachable"                            # no solution in that configuration
    with pytest.raises(ValueError, match="configuration"):
        parse_configuration("q9>0", 6)
    # the command line
    model = tmp_path / "m.toml"
    doc = robot.to_toml_dict()
    doc["calibration"] = {"method": "tracker", "nominal": "er3b-c30"}
    import tomli_w

    model.write_text(tomli_w.dumps(doc))
    from perigon.poses import xyzrpy_from_pose

    row = xyzrpy_from_pose(target)[0]
    targets = tmp_path / "t.csv"
    targets.write_text("x,y,z,roll,pitch,yaw\n" + ",".join(
        f"{v:.9f}" for v in (*row[:3], *np.degrees(row[3:]))) + "\n")
    out = tmp_path / "out.csv"
    assert main(["compensate", str(model), str(targets), "--out", str(out), "--configuration", "q5>0"]) == 0
    text = capsys.readouterr().out
    assert "inverse kinematics branch: the solution nearest the zero posture among those with q5>0" in text
    q5 = float(out.read_text().splitlines()[1].split(",")[11])
    assert q5 > 0
    assert main(["compensate", str(model), str(targets), "--out", str(out), "--force"]) == 0
    assert "--seed-joints or --configuration choose another" in capsys.readouterr().out
    assert main(["compensate", str(model), str(targets), "--out", str(out), "--force", "--seed-joints",
                 ",".join(f"{v:.6f}" for v in np.degrees(flipped.q[0]))]) == 0
    assert float(out.read_text().splitlines()[1].split(",")[11]) == pytest.approx(np.degrees(flipped.q[0, 4]), abs=1e-4)


def test_joint_corrections_of_a_model_are_commanded(tmp_path):
    """A model with joint groups (compliance) is at q + dq(q): compensate commands the q that gets there."""
    from perigon.calibrate import Session
    from perigon.model import load_robot
    from perigon.modelgroups import calibrate_tracker, corrected_joints, joint_terms
    from perigon.compensate import compensate
    from perigon.sim.tracker import sample_configurations

    nominal = load_robot("er3b-c30")
    rng = np.random.default_rng(5)
    q = sample_configurations(nominal, 80, rng)
    terms = joint_terms(nominal, ("compliance",), gravity=(0, 0, -1.0))
    coef = np.radians([0.3 if n == "c2_wrist" else 0.0 for n in terms.names])
    p = nominal.fk(q + terms.features(nominal, q) @ coef)[:, :3, 3]
    from perigon.measurements import TrackerPoints

    cal = calibrate_tracker(Session(nominal=nominal, nominal_id="er3b-c30", tracker=TrackerPoints(q=q, xyz=p)),
                            groups=("compliance",), gravity=(0, 0, -1.0), tracker_frame="known", baseline=False)
    target = cal.model.fk(corrected_joints(cal.model, q[:3], nominal=nominal))
    res = compensate(cal.model, nominal, target, seed_q=q[:3] + 0.01)      # one seed per target: its branch
    assert list(res.status) == ["ok"] * 3
    reached = cal.model.fk(corrected_joints(cal.model, res.q, nominal=nominal))
    assert np.abs(reached[:, :3, 3] - target[:, :3, 3]).max() < 1e-6
    assert np.abs(res.q - q[:3]).max() < 1e-6                        # the joints that were measured there
