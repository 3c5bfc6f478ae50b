"""Real laser-tracker data (examples/ctu-motoman): what the ~2.3 mm beyond geometry is, on held-out poses.

The documented split (every third pose held out, pose 13 left out as the outlier the calibration
names); figures after the base and TCP fit. These are measurements of real data: they can fail if
a change makes perigon fit real robots worse.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from perigon.calibrate import Session
from perigon.iso9283 import pose_repeatability
from perigon.model import load_robot
from perigon.modelgroups import calibrate_tracker, outlier_note
from perigon.report.calibration import held_out
from perigon.trackerdata import read_tracker_data

CTU = Path("examples/ctu-motoman")
TOOL = (41.78, -16.66, 245.0)


@pytest.fixture(scope="module")
def data():
    robot = load_robot(CTU / "motoman-ma1400-right.toml")
    cal = read_tracker_data(CTU / "calibration-points.csv", joints=CTU / "joints.csv", length_unit="m")
    held = read_tracker_data(CTU / "heldout-points.csv", joints=CTU / "joints.csv", length_unit="m")
    return robot, cal, held


def _held_out_rms(robot, train, test, groups):
    cal = calibrate_tracker(Session(nominal=robot, nominal_id="ctu", tracker=train.points), groups=groups,
                            data=train, tool_mm=TOOL, baseline=False)
    return held_out(cal.model, robot, test, tool_mm=TOOL).rms("registered_tool", "calibrated"), cal


def test_pose_13_is_named_as_the_outlier(data):
    robot, cal, _ = data
    _, c = _held_out_rms(robot, cal, cal.take(np.arange(5)), ())
    note = outlier_note(c, cal.names)
    assert note is not None and "point 13 (" in note and "--exclude 13" in note


def test_each_group_on_held_out_poses(data):
    robot, cal, held = data
    train = cal.take(np.array([n != "13" for n in cal.names]))
    geo, _ = _held_out_rms(robot, train, held, ())
    comp, _ = _held_out_rms(robot, train, held, ("compliance",))
    comp_drift, c = _held_out_rms(robot, train, held, ("compliance", "drift"))
    assert 2.1 < geo < 2.6                      # what geometry leaves: the issue's ~2.3 mm
    assert comp < 0.8 * geo                     # joint compliance under gravity earns its place
    assert comp_drift <= 1.0                    # and the tracker frame's drift during the session
    drift = c.extra["model_groups"]["drift"]
    assert drift["time_axis"] == "pose number"


def test_after_the_frame_settled_compliance_alone_is_below_one_millimetre(data):
    robot, cal, held = data
    stable_cal = cal.take(np.array([float(n) >= 114 for n in cal.names]))
    stable_held = held.take(np.array([float(n) >= 114 for n in held.names]))
    geo, _ = _held_out_rms(robot, stable_cal, stable_held, ())
    comp, _ = _held_out_rms(robot, stable_cal, stable_held, ("compliance",))
    assert geo > 1.3 and comp < 0.75, (geo, comp)


def test_the_repeatability_floor_is_far_below_what_is_left():
    for name in ("table1", "table2", "wall1", "wall2"):      # the right arm, as in the main set
        with open(CTU / "data" / f"leica_rep_{name}_dataset.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert {r["arm"] for r in rows} == {"1"}
        xyz = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in rows]) * 1000.0
        assert pose_repeatability(xyz) < 0.06
