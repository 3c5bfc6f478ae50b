"""Refuse before touching anything: an --out that is an input, a file of the session folder, a file
perigon did not write as that kind of output, a FIFO or a folder is refused with exit 2, one line
naming it, and every file byte-identical to before; a previous output of the same kind is replaced;
--force replaces anything but an input."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from perigon.cli import main


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("session")
    assert main(["simulate", "--out", str(d), "--seed", "4", "--sets", "2", "--tracker-points", "8"]) == 0
    return d


@pytest.fixture()
def sim(session, tmp_path) -> Path:
    return Path(shutil.copytree(session, tmp_path / "sim1"))


def tree(d: Path) -> dict[str, bytes]:
    """Every file under ``d`` (hidden ones included) with its bytes."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def refused(capsys, argv: list[str], root: Path, *needles: str) -> str:
    before = tree(root)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("perigon: error: ") and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    assert tree(root) == before                       # byte-identical, nothing added or removed
    return err


def test_calibrate_never_replaces_the_validation_set_of_the_session_folder(sim, capsys):
    err = refused(capsys, ["calibrate", str(sim), "--method", "tracker", "--out", str(sim / "tracker.csv")],
                  sim.parent, "tracker.csv: exists and is not a calibrated model written by perigon calibrate",
                  "--force")
    assert "q1,q2,q3" in err                          # says what the file is


@pytest.mark.parametrize("name", ["rig.toml", "plan.toml", "truth.toml", "nominal.toml", "measurements.csv"])
def test_calibrate_refuses_every_file_of_the_session_folder(sim, capsys, name):
    refused(capsys, ["calibrate", str(sim), "--method", "pec", "--out", str(sim / name)], sim.parent, name)


def test_a_previous_model_is_replaced_and_force_replaces_anything_but_an_input(sim, capsys):
    model = sim / "model.toml"
    assert main(["calibrate", str(sim), "--method", "pec", "--out", str(model)]) == 0
    first = model.read_bytes()
    assert main(["calibrate", str(sim), "--method", "radius", "--out", str(model)]) == 0   # same kind
    assert model.read_bytes() != first and b'method = "radius"' in model.read_bytes()
    assert main(["calibrate", str(sim), "--method", "pec", "--out", str(sim / "tracker.csv"), "--force"]) == 0
    assert b"[calibration]" in (sim / "tracker.csv").read_bytes()
    capsys.readouterr()
    # an input of this very run, --force or not
    refused(capsys, ["calibrate", str(sim), "--method", "pec", "--out", str(sim / "measurements.csv"), "--force"],
            sim.parent, "refusing to overwrite the input file")


def test_plan_never_overwrites_the_robot_file_it_was_given(sim, tmp_path, capsys):
    robot = tmp_path / "myrobot.toml"
    robot.write_bytes((sim / "nominal.toml").read_bytes())
    other = tmp_path / "other-robot.toml"
    other.write_bytes((sim / "nominal.toml").read_bytes())
    base = ["plan", "--robot", str(robot), "--rig", str(sim / "rig.toml"), "--sets", "1", "--candidates", "20"]
    refused(capsys, base + ["--out", str(robot)], tmp_path, "refusing to overwrite the input file")
    refused(capsys, base + ["--out", str(robot), "--force"], tmp_path, "refusing to overwrite the input file")
    refused(capsys, base + ["--out", str(other)], tmp_path, "is not a pose plan written by perigon plan")


def test_export_never_replaces_a_urdf_it_did_not_write(tmp_path, capsys):
    vendor = tmp_path / "robot.urdf"
    vendor.write_text('<?xml version="1.0"?>\n<robot name="vendor"><link name="base"/></robot>\n')
    refused(capsys, ["export", "er3b-c30", "--format", "urdf", "--out", str(vendor)], tmp_path,
            "is not a URDF written by perigon export")
    mine = tmp_path / "mine.urdf"
    for _ in range(2):                                # its own previous output: replaced
        assert main(["export", "er3b-c30", "--format", "urdf", "--out", str(mine)]) == 0
    assert main(["export", "er3b-c30", "--format", "dh-table", "--out", str(tmp_path / "t.csv")]) == 0
    capsys.readouterr()
    refused(capsys, ["export", "er3b-c30", "--format", "json", "--out", str(tmp_path / "t.csv")], tmp_path,
            "is not a JSON model written by perigon export")


def test_simulate_never_replaces_an_acquired_session(sim, tmp_path, capsys):
    acquired = tmp_path / "acquired"
    acquired.mkdir()
    for name in ("measurements.csv", "rig.toml", "plan.toml"):     # a real session: no truth.toml
        shutil.copy(sim / name, acquired / name)
    refused(capsys, ["simulate", "--out", str(acquired), "--sets", "1", "--tracker-points", "3"], tmp_path,
            "is not a session folder written by perigon simulate (no truth.toml of its own)")
    # a folder holding a previous simulation is replaced as a whole
    assert main(["simulate", "--out", str(sim), "--sets", "1", "--seed", "9", "--tracker-points", "3"]) == 0
    assert b"seed = 9" in (sim / "truth.toml").read_bytes()


def test_outputs_that_are_fifos_folders_or_under_a_file_are_refused(sim, tmp_path, capsys):
    fifo = tmp_path / "model.toml"
    os.mkfifo(fifo)
    refused(capsys, ["calibrate", str(sim), "--method", "pec", "--out", str(fifo), "--force"], tmp_path,
            "is a FIFO (named pipe), not a regular file")
    refused(capsys, ["simulate", "--out", str(sim / "rig.toml"), "--sets", "1"], tmp_path, "is a file")
    refused(capsys, ["export", "er3b-c30", "--format", "json", "--out", str(sim / "rig.toml" / "x.json")], tmp_path,
            "is not a folder")


def test_a_rig_naming_another_robot_than_robot_is_refused(sim, tmp_path, capsys):
    """Issue 17: simulate and plan silently used --robot (or its default) with a rig set up for another."""
    rig = tmp_path / "irb-rig.toml"
    rig.write_text((sim / "rig.toml").read_text().replace('robot = "er3b-c30"', 'robot = "abb-irb120"'))
    refused(capsys, ["simulate", "--rig", str(rig), "--out", str(tmp_path / "s"), "--sets", "1"], tmp_path,
            f"{rig}: names robot 'abb-irb120', but --robot is 'er3b-c30'")
    refused(capsys, ["plan", "--robot", "er3b-c30", "--rig", str(rig), "--out", str(tmp_path / "p.toml")], tmp_path,
            "names robot 'abb-irb120'")
    # a robot file that is the same robot passes; one that is another robot is named with the difference
    same = tmp_path / "mine.toml"
    same.write_bytes((sim / "nominal.toml").read_bytes())
    rig.write_text((sim / "rig.toml").read_text().replace('robot = "er3b-c30"', 'robot = "mine.toml"'))
    assert main(["simulate", "--rig", str(rig), "--out", str(tmp_path / "s"), "--sets", "1",
                 "--tracker-points", "3"]) == 0
    capsys.readouterr()
    refused(capsys, ["simulate", "--rig", str(rig), "--robot", "ur5e", "--out", str(tmp_path / "u"), "--sets", "1"],
            tmp_path, "names robot 'mine.toml' (ER3B-C30), which is not --robot 'ur5e' (UR5e)")
