"""A corpus of broken inputs for every file perigon reads, run through the command line.

Each case breaks one file of a good session (robot TOML, rig TOML, measurements CSV, tracker CSV,
calibrated model, plan; the distance CSV through its reader) and checks the contract: exit status
2, nothing on stdout, exactly one line on stderr starting ``perigon: error:`` that names the file
(and the row and column where one applies), no traceback, and no output file left behind.
"""
from __future__ import annotations

import math
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest

from perigon.cli import main
from perigon.errors import InputError
from perigon.measurements import read_distance

SESSION_FILES = ("rig.toml", "measurements.csv", "tracker.csv", "tracker-calibration.csv", "nominal.toml",
                 "plan.toml", "calibrated.toml")


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("good")
    assert main(["simulate", "--out", str(d), "--seed", "3", "--sets", "3", "--tracker-points", "12"]) == 0
    assert main(["calibrate", str(d), "--method", "tracker", "--out", str(d / "calibrated.toml")]) == 0
    return d


# ---------------------------------------------------------------------------------------------- edits


def lines_of(text: str) -> list[str]:
    return text.splitlines()


def set_cell(text: str, row: int, column: str, value: str) -> str:
    """Replace one cell; ``row`` counts the header as row 1 (as the error messages do)."""
    rows = lines_of(text)
    header = rows[0].split(",")
    cells = rows[row - 1].split(",")
    cells[header.index(column)] = value
    rows[row - 1] = ",".join(cells)
    return "\n".join(rows) + "\n"


def map_column(text: str, columns: list[str], fn: Callable[[float], float]) -> str:
    rows = lines_of(text)
    header = rows[0].split(",")
    out = [rows[0]]
    for r in rows[1:]:
        cells = r.split(",")
        for c in columns:
            i = header.index(c)
            cells[i] = repr(fn(float(cells[i])))
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def keep_rows(text: str, keep: Callable[[int, str], bool]) -> str:
    """Keep the header and the data rows (row number counting the header as 1) where keep is true."""
    rows = lines_of(text)
    return "\n".join([rows[0]] + [r for i, r in enumerate(rows[1:], start=2) if keep(i, r)]) + "\n"


def _set_placement(text: str, value: int) -> str:
    for row in range(2, len(lines_of(text)) + 1):
        text = set_cell(text, row, "placement", str(value))
    return text


def _only_nominal_name(text: str, name: str | None) -> str:
    """A calibrated model that names its nominal robot (no embedded table)."""
    head = text.split("[[calibration.nominal_joints]]", 1)[0]
    head = re.sub(r"\nnominal_convention = .*", "", head)
    return re.sub(r'\nnominal = "[^"]*"', "\nnominal = " + (f'"{name}"' if name else "3"), head)


def _drop_nominal_joint(text: str) -> str:
    """A calibrated model whose embedded nominal table lost a joint."""
    marker = "[[calibration.nominal_joints]]"
    head, _first, rest = text.split(marker, 2)
    return head + marker + rest


def _on_a_line(text: str) -> str:
    """Tracker points whose positions all lie on one straight line (joints unchanged)."""
    rows = lines_of(text)
    out = [rows[0]]
    for k, r in enumerate(rows[1:]):
        cells = r.split(",")
        cells[-3:] = [f"{300 + 10 * k:.6f}", f"{-50 + 5 * k:.6f}", f"{400 + 2 * k:.6f}"]
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def _positions_of(text: str, robot_name: str) -> str:
    """Tracker points whose positions are another robot's flange at the same joints."""
    import numpy as np

    from perigon.model import load_robot

    other = load_robot(robot_name)
    rows = lines_of(text)
    out = [rows[0]]
    for r in rows[1:]:
        cells = r.split(",")
        p = other.fk(np.radians([[float(c) for c in cells[:6]]]))[0, :3, 3]
        cells[-3:] = [f"{v:.6f}" for v in p]
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def truncate(text: str, keep_fraction: float = 0.6) -> str:
    """Cut the file in the middle of a line, as an interrupted copy would."""
    cut = int(len(text) * keep_fraction)
    while text[cut - 1] in "\n,":
        cut += 1
    return text[:cut]


# ---------------------------------------------------------------------------------------------- cases


@dataclass
class Case:
    file: str                 # the session file broken (or a new file name)
    edit: Callable[[str], str | bytes | None] | None   # old text -> new content; None deletes the file
    command: str              # which command reads it
    expect: tuple[str, ...]   # fragments (regular expressions) of the one-line message
    row: int | None = None    # row named in the message, when the fault is on a row
    column: str | None = None


def meas(edit, *expect, row=None, column=None) -> Case:
    return Case("measurements.csv", edit, "calibrate-pec", expect, row, column)


def rig(edit, *expect) -> Case:
    return Case("rig.toml", edit, "calibrate-pec", expect)


def robot(edit, *expect) -> Case:
    return Case("nominal.toml", edit, "fk", expect)


def tracker(edit, *expect, row=None, column=None) -> Case:
    return Case("tracker.csv", edit, "validate", expect, row, column)


def tracker_cal(edit, *expect, row=None, column=None) -> Case:
    return Case("tracker-calibration.csv", edit, "calibrate-tracker", expect, row, column)


def model(edit, *expect) -> Case:
    return Case("calibrated.toml", edit, "validate", expect)


def plan(edit, *expect) -> Case:
    return Case("plan.toml", edit, "simulate-plan", expect)


def swap(name: str) -> Callable[[str], str]:
    """Replace the file by another session file (a file of the wrong kind)."""
    return lambda _text, _name=name: ("@" + _name)


def resub(pattern: str, new: str) -> Callable[[str], str]:
    """Replace the first match of a regular expression (the value may carry digits beyond the nominal)."""
    def edit(text: str) -> str:
        assert re.search(pattern, text), pattern
        return re.sub(pattern, new, text, count=1)
    return edit


def sub(old: str, new: str, count: int = 1) -> Callable[[str], str]:
    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, count)
    return edit


CASES: dict[str, Case] = {
    # ---- measurements.csv
    "meas-missing": meas(None, "file not found"),
    "meas-empty": meas(lambda t: "", "empty"),
    "meas-blank": meas(lambda t: "\n \n\n", "empty"),
    "meas-binary": meas(lambda t: b"\xff\xfe\x00\x81garbage", "not a text"),
    "meas-header-only": meas(lambda t: lines_of(t)[0] + "\n", "no data rows"),
    "meas-no-header": meas(lambda t: "\n".join(lines_of(t)[1:]) + "\n", "header must start with", row=1),
    "meas-wrong-header": meas(sub("set,station,pose", "set,stn,pose"), "header must start with", row=1),
    "meas-missing-column": meas(lambda t: "\n".join(",".join(c for i, c in enumerate(r.split(",")) if i != 10)
                                                   for r in lines_of(t)) + "\n", "header must start with", row=1),
    "meas-duplicate-column": meas(sub("placement,time_s", "placement,placement"), "duplicated column", row=1),
    "meas-not-a-number": meas(lambda t: set_cell(t, 5, "q3", "12.3.4"), "not a number", row=5, column="q3"),
    "meas-nan": meas(lambda t: set_cell(t, 6, "q2", "nan"), "not a finite number", row=6, column="q2"),
    "meas-inf": meas(lambda t: set_cell(t, 7, "u", "inf"), "not a finite number", row=7, column="u"),
    "meas-minus-inf": meas(lambda t: set_cell(t, 7, "v", "-inf"), "not a finite number", row=7, column="v"),
    "meas-overflow": meas(lambda t: set_cell(t, 8, "q1", "1e400"), "not a finite number", row=8, column="q1"),
    "meas-empty-cell": meas(lambda t: set_cell(t, 4, "q4", ""), "not a number", row=4, column="q4"),
    "meas-duplicate-row": meas(lambda t: t + lines_of(t)[3] + "\n", "duplicate of row 4"),
    "meas-wrong-station": meas(lambda t: set_cell(t, 4, "station", "E"), "station must be", row=4,
                               column="station"),
    "meas-set-zero": meas(lambda t: set_cell(t, 2, "set", "0"), "set must be an integer from 1", row=2,
                          column="set"),
    "meas-set-fraction": meas(lambda t: set_cell(t, 2, "set", "1.5"), "whole number", row=2, column="set"),
    "meas-pose-3": meas(lambda t: set_cell(t, 3, "pose", "3"), "pose must be 1 or 2", row=3, column="pose"),
    "meas-placement-zero": meas(lambda t: set_cell(t, 2, "placement", "0"), "placement counts from 1", row=2,
                                column="placement"),
    "meas-mixed-placements": meas(lambda t: set_cell(t, 3, "placement", "2"), "set 1 mixes table placements",
                                  row=2, column="placement"),
    "meas-placement-beyond-rig": meas(lambda t: _set_placement(t, 2), "placement 2 but the rig has 1",
                                      row=2, column="placement"),
    "meas-time-nan": meas(lambda t: set_cell(t, 3, "time_s", "nan"), "not a finite number", row=3,
                          column="time_s"),
    "meas-set-missing-station": meas(lambda t: keep_rows(t, lambda i, r: not r.startswith("2,B,")),
                                     "set 2 is missing stations: missing B1, B2 "),
    "meas-one-pose-only": meas(lambda t: keep_rows(t, lambda i, r: not r.startswith("3,C,2")),
                               "set 3 has only one pose at some stations.*: missing C2"),
    "meas-single-row": meas(lambda t: keep_rows(t, lambda i, r: i == 2), "set 1 is missing stations"),
    "meas-beyond-limits": meas(lambda t: set_cell(t, 9, "q2", "-190.0"), "beyond the limits", row=9,
                               column="q2"),
    "meas-radians": meas(lambda t: map_column(t, [f"q{j}" for j in range(1, 7)], math.radians),
                         "look like radians"),
    "meas-uv-in-um": meas(lambda t: set_cell(t, 5, "u", "1200.0"), "outside the 9 mm aperture", row=5,
                          column="u"),
    "meas-truncated": meas(lambda t: truncate(t), "truncated row"),
    "meas-short-row": meas(lambda t: t + "1,O,1,0,0\n", "truncated row"),
    "meas-tracker-kind": meas(lambda t: "@tracker.csv", "header must start with", row=1),
    "meas-toml-kind": meas(lambda t: "@rig.toml", "header must start with|malformed CSV", row=1),
    "meas-decimal-comma": meas(lambda t: set_cell(t, 3, "q2", "-49,5"), "has 14 fields, the header has 13",
                               row=3),
    "meas-unbalanced-quote": meas(lambda t: set_cell(t, 4, "q1", '"0.5'), "unbalanced quote", row=4),
    # ---- rig.toml
    "rig-missing": rig(None, "missing rig.toml"),
    "rig-empty": rig(lambda t: "", "empty"),
    "rig-malformed": rig(lambda t: t.replace("[table]", "[table"), "malformed TOML"),
    "rig-truncated": rig(lambda t: t[:t.index("center_mm") + 16], "malformed TOML"),
    "rig-robot-kind": rig(swap("nominal.toml"), "not a rig file", "looks like a robot file"),
    "rig-no-center": rig(sub("center_mm = [330.0, 0.0, 0.0]\n", ""), "missing center_mm"),
    "rig-center-nan": rig(sub("[330.0, 0.0, 0.0]", "[nan, 0.0, 0.0]"), "center_mm must be finite"),
    "rig-center-text": rig(sub("[330.0, 0.0, 0.0]", '["330", 0.0, 0.0]'), "center_mm must be a list of 3"),
    "rig-axis-zero": rig(sub("axis = [0.0, 0.0, 1.0]", "axis = [0.0, 0.0, 0.0]"), "axis must not be the zero"),
    "rig-radius-negative": rig(sub("radius_mm = 100.0", "radius_mm = -100.0"), "radius_mm must be a positive"),
    "rig-radius-inf": rig(sub("radius_mm = 100.0", "radius_mm = inf"), "radius_mm must be a positive"),
    "rig-radius-sd-negative": rig(sub("radius_mm = 100.0", "radius_mm = 100.0\nradius_sd_um = -5.0"),
                                  "table.radius_sd_um", "at least 0"),
    "rig-radius-sd-text": rig(sub("radius_mm = 100.0", 'radius_mm = 100.0\nradius_sd_um = "5"'),
                              "table.radius_sd_um must be a number"),
    "rig-angles-three": rig(sub("[0.0, 90.0, 180.0, 270.0]", "[0.0, 90.0, 180.0]"), "angles_deg must be a list"),
    "rig-spot-too-big": rig(sub("spot_mm = 0.5", "spot_mm = 20.0"), "spot_mm must be smaller"),
    "rig-robot-int": rig(sub('robot = "er3b-c30"', "robot = 3"), "field 'robot' must be"),
    "rig-misspelt-key": rig(sub("aperture_mm = 9.0", "apperture_mm = 3.0"), r"unknown key\(s\) 'apperture_mm' in \[psd\]"),
    "rig-misspelt-placement-key": rig(sub("zero_direction = [1.0, 0.0, 0.0]", "zero_dir = [0.0, 1.0, 0.0]"),
                                      r"unknown key\(s\) 'zero_dir' in table.placements\[1\]"),
    "rig-misspelt-top-key": rig(sub('robot = "er3b-c30"', 'robot = "er3b-c30"\nrobto = "ur5e"'),
                                r"unknown key\(s\) 'robto' in the rig file"),
    "rig-radius-in-metres": rig(sub("radius_mm = 100.0", "radius_mm = 0.1"), "not larger than the PSD aperture"),
    "rig-centre-in-metres": rig(sub("[330.0, 0.0, 0.0]", "[0.33, 0.0, 0.0]"), "within 10 mm of the robot base"),
    "rig-angles-in-radians": rig(sub("[0.0, 90.0, 180.0, 270.0]", "[0.0, 1.5708, 3.1416, 4.7124]"),
                                 "look like radians"),
    "rig-stations-coincide": rig(sub("[0.0, 90.0, 180.0, 270.0]", "[0.0, 90.0, 90.0, 270.0]"),
                                 "less than 1 deg apart"),
    "rig-unknown-robot": rig(sub('robot = "er3b-c30"', 'robot = "er3b"'), "robot = 'er3b' is neither a built-in"),
    "rig-robot-is-a-folder": rig(sub('robot = "er3b-c30"', 'robot = "."'), "robot = '.' is neither a built-in"),
    "rig-huge-integer": rig(sub("radius_mm = 100.0", "radius_mm = 1" + "0" * 400), "radius_mm must be a positive"),
    "rig-huge-integer-in-vector": rig(sub("[330.0, 0.0, 0.0]", "[33" + "0" * 400 + ", 0.0, 0.0]"),
                                      "center_mm must be a list of 3 numbers"),
    # ---- robot TOML (fk reads it)
    "robot-missing": robot(None, "file not found"),
    "robot-empty": robot(lambda t: "", "empty"),
    "robot-malformed": robot(sub("[[joints]]", "[[joints]"), "malformed TOML"),
    "robot-truncated": robot(lambda t: t[:t.index("alpha = 90.0") + 9], "missing field .d."),
    "robot-rig-kind": robot(swap("rig.toml"), "not a robot file", "rig"),
    "robot-plan-kind": robot(swap("plan.toml"), "not a robot file", "plan"),
    "robot-missing-field": robot(sub("a = 295.0\n", ""), "joint 2: missing field 'a'"),
    "robot-nan": robot(sub("d = 367.5", "d = nan"), "joint 1: field 'd' must be a finite number"),
    "robot-text-value": robot(sub("d = 367.5", 'd = "367.5"'), "joint 1: field 'd' must be a finite number"),
    "robot-limits-reversed": robot(sub("[-170.0, 170.0]", "[170.0, -170.0]"), "joint 1: 'limits' must satisfy"),
    "robot-unknown-key": robot(sub("d = 367.5", "d = 367.5\nlenght = 3.0"), "joint 1: unknown key"),
    "robot-duplicate-key": robot(sub("d = 367.5", "d = 367.5\nd = 368.0"), "malformed TOML"),
    "robot-bad-convention": robot(sub('convention = "dh"', 'convention = "DH-modified"'), "convention"),
    "robot-lengths-in-metres": robot(lambda t: re.sub(r"(?m)^(a|d) = ([-0-9.]+)$",
                                                      lambda m: f"{m.group(1)} = {float(m.group(2)) / 1000!r}", t),
                                     "look like metres"),
    "robot-alpha-in-radians": robot(sub("alpha = 90.0", "alpha = 1.5707963"), "joint 1: alpha .* radians"),
    "robot-theta-in-radians": robot(sub("theta = 90.0", "theta = 1.570796"), "joint 2: theta .* radians"),
    # issue 17: radians with 3 (and 2) decimals slipped through to "first pose unreachable"
    "robot-alpha-in-radians-3-decimals": robot(sub("alpha = 90.0", "alpha = 1.571"), "joint 1: alpha .* radians"),
    "robot-alpha-in-radians-2-decimals": robot(sub("alpha = 90.0", "alpha = 1.57"), "joint 1: alpha .* radians"),
    "robot-theta-in-radians-3-decimals": robot(sub("theta = 90.0", "theta = 3.142"), "joint 2: theta .* radians"),
    # ---- tracker.csv (validate reads it)
    "tracker-missing": tracker(None, "file not found"),
    "tracker-empty": tracker(lambda t: "", "empty"),
    "tracker-header-only": tracker(lambda t: lines_of(t)[0] + "\n", "no data rows"),
    "tracker-no-header": tracker(lambda t: "\n".join(lines_of(t)[1:]) + "\n", "missing column", row=1),
    "tracker-missing-column": tracker(lambda t: "\n".join(r.rsplit(",", 1)[0] for r in lines_of(t)) + "\n",
                                      "missing column.* z", row=1),
    "tracker-not-a-number": tracker(lambda t: set_cell(t, 4, "y", "12,5x"), "not a number|fields", row=4),
    "tracker-nan": tracker(lambda t: set_cell(t, 5, "x", "NaN"), "not a finite number", row=5, column="x"),
    "tracker-inf": tracker(lambda t: set_cell(t, 6, "z", "inf"), "not a finite number", row=6, column="z"),
    "tracker-duplicate-row": tracker(lambda t: t + lines_of(t)[4] + "\n", "duplicate of row 5"),
    "tracker-radians": tracker(lambda t: map_column(t, [f"q{j}" for j in range(1, 7)], math.radians),
                               "look like radians"),
    "tracker-in-metres": tracker(lambda t: map_column(t, ["x", "y", "z"], lambda v: v / 1000), "look like metres",
                                 column="x"),
    "tracker-truncated": tracker(lambda t: truncate(t), "truncated row"),
    "tracker-measurements-kind": tracker(swap("measurements.csv"), "missing column.* x, y, z", row=1),
    "tracker-beyond-limits": tracker(lambda t: set_cell(t, 4, "q1", "200.0"), "joint 1 = 200.000 deg is beyond",
                                     row=4, column="q1"),
    "tracker-one-point": tracker(lambda t: keep_rows(t, lambda i, r: i == 2), "only 1 tracker point"),
    "tracker-two-points": tracker(lambda t: keep_rows(t, lambda i, r: i <= 3), "only 2 tracker point"),
    # issue 17: collinear points leave the registration undetermined; another robot's points
    "tracker-collinear": tracker(lambda t: _on_a_line(t), "lie on one line", column="x,y,z"),
    "tracker-of-another-robot": tracker(lambda t: _positions_of(t, "ur5e"), "(?i)do not fit er3b-c30.*mm RMS"),
    # ---- tracker-calibration.csv (calibrate --method tracker reads it)
    "tracker-cal-missing": tracker_cal(None, "missing tracker calibration points"),
    "tracker-cal-nan": tracker_cal(lambda t: set_cell(t, 3, "q5", "nan"), "not a finite number", row=3,
                                   column="q5"),
    "tracker-cal-beyond-limits": tracker_cal(lambda t: set_cell(t, 5, "q3", "-151.0"), "beyond the limits",
                                             row=5, column="q3"),
    "tracker-cal-one-point": tracker_cal(lambda t: keep_rows(t, lambda i, r: i == 2), "only 1 tracker point"),
    # ---- calibrated model (validate reads it, and the nominal it names)
    "model-missing": model(None, "file not found"),
    "model-malformed": model(sub("[calibration]", "[calibration"), "malformed TOML"),
    "model-rig-kind": model(swap("rig.toml"), "not a robot file"),
    "model-truncated": model(lambda t: t[:t.index("identified = [") + 20], "malformed TOML"),
    "model-nan": model(resub(r"\nd = 367\.5[0-9]*\n", "\nd = nan\n"), "joint 1: field 'd' must be a finite number"),
    "model-duplicate-key": model(sub("d = 367.5", "d = 367.5\nd = 367.6"), "malformed TOML"),
    "model-nominal-table-broken": model(sub("[[calibration.nominal_joints]]\na = 0.0",
                                            "[[calibration.nominal_joints]]\nb = 0.0"),
                                        r"\[calibration\].nominal_joints: joint 1: unknown key"),
    "model-no-calibration": model(swap("nominal.toml"), "no \\[calibration\\] table", "--nominal"),
    "model-nominal-unknown": model(lambda t: _only_nominal_name(t, "er3"), "nominal = 'er3' is neither a built-in"),
    "model-nominal-not-a-name": model(lambda t: _only_nominal_name(t, None), "nominal must be a robot name"),
    "model-nominal-joint-count": model(lambda t: _drop_nominal_joint(t), "the nominal robot .* has 5 joints, "
                                       "the calibrated model .* 6"),
    # ---- plan.toml (simulate --plan reads it)
    "plan-missing": plan(None, "file not found"),
    "plan-empty": plan(lambda t: "", "empty"),
    "plan-malformed": plan(sub("[[sets]]", "[[sets]"), "malformed TOML"),
    "plan-truncated": plan(lambda t: t[:t.index("standoff_mm") + 16], "malformed TOML"),
    "plan-rig-kind": plan(swap("rig.toml"), "not a plan file"),
    "plan-wrong-station": plan(sub('station = "A"', 'station = "E"'), "set 1, target 2: station must be"),
    "plan-missing-station": plan(sub('station = "A"', 'station = "B"'), "set 1: targets must cover O, A, B, C, D"),
    "plan-placement-beyond-rig": plan(sub("placement = 1", "placement = 2"), "set 1: placement 2 but the rig has 1"),
    "plan-standoff-equal": plan(sub("standoff_mm = [150.0, 200.0]", "standoff_mm = [150.0, 150.0]"),
                                "two different positive distances"),
    "plan-tilt-too-big": plan(sub("tilt_deg = 0.0", "tilt_deg = 75.0"), r"tilt_deg must be in \[0, 60\)"),
    "plan-wrist": plan(sub('wrist = "default"', 'wrist = "left"'), "wrist must be"),
    "plan-roll-nan": plan(sub("roll_deg = -90.0", "roll_deg = nan"), "roll_deg must be a finite number"),
    "plan-misspelt-target-key": plan(sub("standoff_mm = [150.0, 200.0]", "standof_mm = [120.0, 170.0]"),
                                     r"set 1, target 1: unknown key\(s\) 'standof_mm'"),
    "plan-misspelt-set-key": plan(sub("placement = 1", "placment = 1"), r"set 1: unknown key\(s\) 'placment'"),
    "plan-standoff-in-metres": plan(sub("standoff_mm = [150.0, 200.0]", "standoff_mm = [0.15, 0.2]"),
                                    "set 1, target 1: standoff_mm .*metres"),
    "plan-huge-integer": plan(sub("roll_deg = -90.0", "roll_deg = -9" + "0" * 400), "roll_deg must be a finite"),
    "plan-huge-placement": plan(sub("placement = 1", "placement = 1" + "0" * 5000), "placement must be|malformed"),
    # issue 17: joint hints for another number of joints (was exit 1, not naming plan.toml)
    "plan-q-hint-5-joints": plan(sub('wrist = "default"', 'wrist = "default"\nq_hint_deg = [0.0, 10.0, 20.0, 0.0, 30.0]'),
                                 "set 1, station O: q_hint_deg has 5 joint angles, ER3B-C30 has 6"),
    # issue 17: a rig naming another robot than --robot
    "rig-another-robot": Case("rig.toml", sub('robot = "er3b-c30"', 'robot = "abb-irb120"'), "calibrate-pec-robot",
                              ("names robot 'abb-irb120', but --robot is 'er3b-c30'",)),
    # issue 17: a model of another robot than --nominal
    "model-of-another-robot": Case("calibrated.toml", lambda t: t, "validate-nominal",
                                   ("is a model of another robot .* than --nominal ur5e",)),
    # end of corpus
}


def _argv(case: Case, d: Path) -> list[str]:
    f = str(d / case.file)
    if case.command == "calibrate-pec":
        return ["calibrate", str(d), "--method", "pec", "--out", str(d / "out.toml")]
    if case.command == "calibrate-pec-robot":
        return ["calibrate", str(d), "--method", "pec", "--robot", "er3b-c30", "--out", str(d / "out.toml")]
    if case.command == "validate-nominal":
        return ["validate", str(d / "calibrated.toml"), str(d / "tracker.csv"), "--nominal", "ur5e"]
    if case.command == "calibrate-tracker":
        return ["calibrate", str(d), "--method", "tracker", "--out", str(d / "out.toml")]
    if case.command == "fk":
        return ["fk", f, "--q", "0,0,0,0,0,0"]
    if case.command == "validate":
        return ["validate", str(d / "calibrated.toml"), str(d / "tracker.csv")]
    if case.command == "simulate-plan":
        return ["simulate", "--plan", f, "--out", str(d / "out"), "--tracker-points", "3"]
    raise AssertionError(case.command)


@pytest.mark.parametrize("name", list(CASES))
def test_broken_input_is_one_line_naming_the_file_exit_2(good, tmp_path, capsys, name):
    case = CASES[name]
    d = tmp_path / "session"
    d.mkdir()
    for f in SESSION_FILES:
        shutil.copy(good / f, d / f)
    target = d / case.file
    if case.edit is None:
        target.unlink()
    else:
        new = case.edit(target.read_text())
        if isinstance(new, str) and new.startswith("@"):
            new = (good / new[1:]).read_text()
        if isinstance(new, bytes):
            target.write_bytes(new)
        else:
            target.write_text(new)
    before = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
    code = main(_argv(case, d))
    out, err = capsys.readouterr()
    assert code == 2, (code, out, err)
    assert out == ""
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("perigon: error: ")
    assert str(target) in line or (case.file == "rig.toml" and str(d) in line), line
    if case.file == "rig.toml" and case.edit is not None:
        assert str(target) in line, line
    for fragment in case.expect:
        assert re.search(fragment, line), (fragment, line)
    if case.row is not None:
        assert f"row {case.row}" in line, line
    if case.column is not None:
        assert f"column '{case.column}'" in line, line
    # byte-identical: no output file, no temporary or lock left, no input touched
    assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["session"]


# ---------------------------------------------------------------------------------------------- distance


DISTANCE_GOOD = "q1,q2,q3,q4,q5,q6,L\n" + "".join(
    f"{10 * i},{-20 + 3 * i},{15 - 2 * i},{5 * i},{30 + i},{-40 + 7 * i},{500 + 11 * i}\n" for i in range(8))

DISTANCE_CASES = {
    "empty": ("", ("empty",), None, None),
    "header-only": ("q1,q2,q3,q4,q5,q6,L\n", ("no data rows",), None, None),
    "no-header": (DISTANCE_GOOD.split("\n", 1)[1], ("missing column",), 1, None),
    "missing-column": (DISTANCE_GOOD.replace(",L\n", ",length\n", 1), ("missing column.* L",), 1, None),
    "not-a-number": (set_cell(DISTANCE_GOOD, 3, "L", "5o3"), ("not a number",), 3, "L"),
    "nan": (set_cell(DISTANCE_GOOD, 4, "q2", "nan"), ("not a finite number",), 4, "q2"),
    "inf": (set_cell(DISTANCE_GOOD, 4, "L", "inf"), ("not a finite number",), 4, "L"),
    "negative-length": (set_cell(DISTANCE_GOOD, 5, "L", "-3.0"), ("length must be positive",), 5, "L"),
    "radians": (map_column(DISTANCE_GOOD, [f"q{j}" for j in range(1, 7)], lambda v: math.radians(v) / 20),
                ("look like radians",), None, None),
    "metres": (map_column(DISTANCE_GOOD, ["L"], lambda v: v / 1000), ("look like metres",), None, "L"),
    "truncated": (truncate(DISTANCE_GOOD), ("truncated row",), None, None),
    "decimal-comma": (set_cell(DISTANCE_GOOD, 2, "L", "500,5"), ("has 8 fields",), 2, None),
}


@pytest.mark.parametrize("name", list(DISTANCE_CASES))
def test_broken_distance_csv_is_an_input_error_naming_file_row_column(tmp_path, name):
    text, expect, row, column = DISTANCE_CASES[name]
    path = tmp_path / "distance.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_distance(path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(path))
    for fragment in expect:
        assert re.search(fragment, msg), (fragment, msg)
    if row is not None:
        assert f"row {row}" in msg
    if column is not None:
        assert f"column '{column}'" in msg


def test_the_good_distance_csv_reads(tmp_path):
    path = tmp_path / "distance.csv"
    path.write_text(DISTANCE_GOOD)
    assert len(read_distance(path)) == 8


def test_missing_distance_csv(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_distance(tmp_path / "absent.csv")


def test_the_good_session_passes_every_command(good, tmp_path, capsys):
    """The corpus can fail: unbroken, each command it uses succeeds."""
    d = tmp_path / "session"
    d.mkdir()
    for f in SESSION_FILES:
        shutil.copy(good / f, d / f)
    for command in ("calibrate-pec", "calibrate-tracker", "fk", "validate"):
        assert main(_argv(Case("nominal.toml", None, command, ()), d)) == 0, capsys.readouterr().err
    assert main(["simulate", "--plan", str(d / "plan.toml"), "--out", str(d / "out"), "--tracker-points", "3"]) == 0
