"""Tracker data in the user's layout: any header case, point names joined to a joint log, units
given or refused; `perigon calibrate DATA.csv --method tracker --robot R` end to end."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from perigon.cli import main
from perigon.errors import InputError
from perigon.model import load_robot
from perigon.sim.tracker import sample_configurations
from perigon.sim.world import random_robot
from perigon.trackerdata import read_tracker_data, split_unit

TOOL = np.array([15.0, -5.0, 40.0])


def _points(seed: int, n: int):
    nominal = load_robot("er3b-c30")
    true = random_robot(nominal, seed)
    rng = np.random.default_rng(seed)
    q = sample_configurations(nominal, n, rng)
    f = true.fk(q)
    p = f[:, :3, 3] + f[:, :3, :3] @ TOOL
    c, s = math.cos(1.0), math.sin(1.0)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    xyz = (p - np.array([2500.0, 300.0, -400.0])) @ rot + 0.01 * rng.standard_normal(p.shape)
    return q, xyz


def write_export(tmp_path, q, xyz, *, names=None, header="Point,X,Y,Z", metres=True, log_header=None, rad=False,
                 shuffle_log=True):
    """A Leica-style export (point name, X, Y, Z in metres) and a controller's joint log (degrees)."""
    names = names or [f"P{i + 1:03d}" for i in range(len(q))]
    scale = 1e-3 if metres else 1.0
    pts = tmp_path / "points.csv"
    pts.write_text(header + "\n" + "".join(f"{n},{x * scale:.7f},{y * scale:.7f},{z * scale:.7f}\n"
                                            for n, (x, y, z) in zip(names, xyz)))
    log = tmp_path / "joints.csv"
    order = np.random.default_rng(0).permutation(len(q)) if shuffle_log else np.arange(len(q))
    qq = q if rad else np.degrees(q)
    log_header = log_header or "name,q1,q2,q3,q4,q5,q6"
    log.write_text(log_header + "\n" + "".join(f"{names[i]}," + ",".join(f"{v:.6f}" for v in qq[i]) + "\n"
                                               for i in order))
    return pts, log


def test_split_unit():
    assert split_unit("X [m]") == ("x", "m")
    assert split_unit(" q1 (Deg) ") == ("q1", "deg")
    assert split_unit("x_mm") == ("x", "mm")
    assert split_unit("Point") == ("point", None)


def test_point_xyz_metres_and_a_joint_log_calibrate_with_no_editing(tmp_path, capsys):
    q, xyz = _points(1, 60)
    pts, log = write_export(tmp_path, q[:40], xyz[:40])
    (tmp_path / "h").mkdir()
    held_pts, held_log = write_export(tmp_path / "h", q[40:], xyz[40:], names=[f"V{i}" for i in range(20)])
    out = tmp_path / "m.toml"
    code = main(["calibrate", str(pts), "--joints", str(log), "--length-unit", "m", "--method", "tracker",
                 "--robot", "er3b-c30", "--out", str(out)])
    text = capsys.readouterr()
    assert code == 0, text.err
    assert "joined by point name" in text.out and "positions in m (from --length-unit)" in text.out
    assert main(["validate", str(out), str(held_pts), "--joints", str(held_log), "--length-unit", "m", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    before = doc["registered_tool"]["nominal"]["rms_mm"]
    after = doc["registered_tool"]["calibrated"]["rms_mm"]
    assert before > 0.1 and after < 0.05, (before, after)      # the reflector and the robot's errors found
    got = load_robot(out).calibration["tracker_tool_mm"]
    assert np.allclose(got, TOOL, atol=0.3)


def test_header_units_and_any_case(tmp_path):
    q, xyz = _points(2, 20)
    pts, log = write_export(tmp_path, q, xyz, header="POINT,x [m],Y [M],z [m]", log_header="Name,Q1,q2,Q3,q4,Q5,q6")
    d = read_tracker_data(pts, joints=log)
    assert d.units.startswith("positions in m (from the header)")
    assert np.allclose(d.points.xyz, np.round(xyz * 1e-3, 7) * 1e3)
    assert np.allclose(d.points.q, np.radians(np.round(np.degrees(q), 6)))
    assert d.names[0] == "P001" and d.unmatched_joint_rows == 0


def test_joint_columns_radians_one_file(tmp_path):
    q, xyz = _points(3, 20)
    f = tmp_path / "ctu-like.csv"
    f.write_text("pose_id,arm,E,S1,L1,U1,R1,B1,T1,x_m,y_m,z_m\n" + "".join(
        f"{i + 1},1,0," + ",".join(f"{v:.9f}" for v in q[i]) + "," + ",".join(f"{v / 1000:.7f}" for v in xyz[i]) + "\n"
        for i in range(20)))
    with pytest.raises(InputError, match="look like radians.*--angle-unit rad"):
        read_tracker_data(f, joint_columns="S1,L1,U1,R1,B1,T1")
    d = read_tracker_data(f, joint_columns="S1,L1,U1,R1,B1,T1", angle_unit="rad", exclude="3")
    assert len(d) == 19 and d.excluded == ["3"] and d.time_axis == "pose number"
    assert np.allclose(d.points.q[2], q[3], atol=1e-9)


@pytest.mark.parametrize("case,match", [
    ("metres unflagged", r"span only .* mm .*these look like metres; give --length-unit m"),
    ("mm flagged as metres", r"look like millimetres; give --length-unit mm"),
    ("radians unflagged", r"look like radians.*give --angle-unit rad"),
    ("degrees flagged as radians", r"more than a full turn: these look like degrees; give --angle-unit deg"),
    ("flag against header", r"--length-unit mm contradicts the header, which gives the positions in m"),
    ("missing joints", r"1 measured point\(s\) have no joint angles in .*joints.csv: 'P005'"),
    ("duplicate name", r"point 'P002' again \(first at row 3\)"),
    ("no name column", r"no point-name column"),
    ("unknown exclusion", r"--exclude: no point named 'nope'"),
])
def test_bad_input_is_one_line_naming_the_file(tmp_path, capsys, case, match):
    q, xyz = _points(4, 12)
    argv = ["--length-unit", "m"]
    if case == "metres unflagged":
        pts, log = write_export(tmp_path, q, xyz)
        argv = []
    elif case == "mm flagged as metres":
        pts, log = write_export(tmp_path, q, xyz, metres=False)
    elif case == "radians unflagged":
        pts, log = write_export(tmp_path, q, xyz, rad=True)
    elif case == "degrees flagged as radians":
        pts, log = write_export(tmp_path, q, xyz)
        argv += ["--angle-unit", "rad"]
    elif case == "flag against header":
        pts, log = write_export(tmp_path, q, xyz, header="Point,X_m,Y_m,Z_m")
        argv = ["--length-unit", "mm"]
    elif case == "missing joints":
        pts, log = write_export(tmp_path, q, xyz)
        lines = log.read_text().splitlines()
        log.write_text("\n".join(line for line in lines if not line.startswith("P005,")) + "\n")
    elif case == "duplicate name":
        names = [f"P{i + 1:03d}" for i in range(12)]
        names[5] = "P002"
        pts, log = write_export(tmp_path, q, xyz, names=names)
    elif case == "no name column":
        pts, log = write_export(tmp_path, q, xyz, header="Label2,X,Y,Z")
    else:
        pts, log = write_export(tmp_path, q, xyz)
        argv += ["--exclude", "nope"]
    before = sorted(p.name for p in tmp_path.iterdir())
    code = main(["calibrate", str(pts), "--joints", str(log), *argv, "--method", "tracker", "--robot", "er3b-c30",
                 "--out", str(tmp_path / "m.toml")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    import re

    assert re.search(match, err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == before          # nothing written


def test_plain_tracker_csv_reads_the_same(tmp_path):
    from perigon.measurements import read_tracker

    d = read_tracker_data("examples/real-rig/tracker.csv")
    p = read_tracker("examples/real-rig/tracker.csv")
    assert np.array_equal(d.points.q, p.q) and np.array_equal(d.points.xyz, p.xyz)
    assert d.time_axis == "row"


def test_flags_without_a_tracker_csv_are_refused(tmp_path, capsys):
    assert main(["calibrate", "examples/real-rig", "--method", "pec", "--length-unit", "m", "--out",
                 str(tmp_path / "never.toml")]) == 2
    assert "--length-unit applies to --method tracker" in capsys.readouterr().err
    assert main(["calibrate", "examples/real-rig", "--method", "tracker", "--length-unit", "m", "--out",
                 str(tmp_path / "never.toml")]) == 2
    assert "describe a tracker CSV given as DATA" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
