"""Real measurements in: the hand-filled example folder calibrates; bad files exit 2 naming file, row, column."""
from __future__ import annotations

import csv
import math
import shutil
import tomllib
from pathlib import Path

import pytest

from perigon.cli import main
from perigon.errors import InputError
from perigon.measurements import read_measurements
from perigon.plan import load_plan
from perigon.rig import load_rig

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "real-rig"


def _copy(tmp_path: Path) -> Path:
    dst = tmp_path / "rig-session"
    shutil.copytree(EXAMPLE, dst)
    return dst


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def _write(path: Path, header: list[str], body: list[list[str]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(body)


def _calibrate(folder: Path, tmp_path: Path, capsys) -> tuple[int, str]:
    rc = main(["calibrate", str(folder), "--method", "pec", "--out", str(tmp_path / "m.toml")])
    return rc, capsys.readouterr().err


def test_example_folder_is_complete_and_calibrates(tmp_path, capsys):
    header, body = _rows(EXAMPLE / "measurements.csv")
    assert header[:11] == ["set", "station", "pose", "q1", "q2", "q3", "q4", "q5", "q6", "u", "v"]
    assert {"placement", "time_s", "sum_v", "dx_v", "dy_v"} <= set(header)
    assert len(body) == 100
    # joints as a controller shows them: 0.001 deg
    assert all(len(r[3].split(".")[1]) == 3 for r in body)
    rig = load_rig(EXAMPLE / "rig.toml")
    assert rig.robot == "er3b-c30" and rig.placements[0].center.tolist() == [400.0, -20.0, 5.0]
    assert load_plan(EXAMPLE / "plan.toml").n_sets == 10
    out = tmp_path / "m.toml"
    assert main(["calibrate", str(EXAMPLE), "--method", "pec", "--out", str(out)]) == 0
    table = tomllib.loads(out.read_text())["calibration"]
    assert table["converged"] and table["method"] == "pec"
    assert len(table["identified"]) + len(table["partly_identified"]) >= 3
    capsys.readouterr()
    assert main(["validate", str(out), str(EXAMPLE / "tracker.csv"), "--json"]) == 0
    import json

    summary = json.loads(capsys.readouterr().out)
    reg = summary["registered"]
    assert reg["calibrated"]["mean_mm"] < 0.8 * reg["nominal"]["mean_mm"]


def test_radians_are_refused_with_file_row_column(tmp_path, capsys):
    folder = _copy(tmp_path)
    header, body = _rows(folder / "measurements.csv")
    for r in body:
        for j in range(3, 9):
            r[j] = f"{math.radians(float(r[j])):.6f}"
    _write(folder / "measurements.csv", header, body)
    rc, err = _calibrate(folder, tmp_path, capsys)
    assert rc == 2
    assert "measurements.csv" in err and "radians" in err and "row " in err and "column 'q" in err
    # the row and column point at the largest joint value
    with pytest.raises(InputError) as exc:
        read_measurements(folder / "measurements.csv")
    vals = [(abs(float(r[j])), i + 2, f"q{j - 2}") for i, r in enumerate(body) for j in range(3, 9)]
    _, row, column = max(vals)
    assert (exc.value.row, exc.value.column) == (row, column)


def test_missing_station_is_refused_with_file_row_column(tmp_path, capsys):
    folder = _copy(tmp_path)
    header, body = _rows(folder / "measurements.csv")
    first_of_set3 = next(i for i, r in enumerate(body) if r[0] == "3") + 2
    body = [r for r in body if not (r[0] == "3" and r[1] == "B")]
    _write(folder / "measurements.csv", header, body)
    rc, err = _calibrate(folder, tmp_path, capsys)
    assert rc == 2
    assert "measurements.csv" in err and f"row {first_of_set3}" in err and "column 'station'" in err
    assert "set 3" in err and "B1" in err and "B2" in err


def test_one_pose_missing_names_the_pose_column(tmp_path):
    folder = _copy(tmp_path)
    header, body = _rows(folder / "measurements.csv")
    body = [r for r in body if not (r[0] == "2" and r[1] == "C" and r[2] == "2")]
    _write(folder / "measurements.csv", header, body)
    with pytest.raises(InputError, match="C2") as exc:
        read_measurements(folder / "measurements.csv")
    assert exc.value.column == "pose"


@pytest.mark.parametrize("column, index", [("u", 9), ("v", 10)])
def test_reading_outside_the_aperture_is_refused(tmp_path, capsys, column, index):
    folder = _copy(tmp_path)
    header, body = _rows(folder / "measurements.csv")
    body[16][index] = "-4.7200"
    _write(folder / "measurements.csv", header, body)
    rc, err = _calibrate(folder, tmp_path, capsys)
    assert rc == 2
    assert "measurements.csv" in err and "row 18" in err and f"column '{column}'" in err and "aperture" in err


def test_raw_psd_outputs_stand_in_for_blank_readings(tmp_path):
    folder = _copy(tmp_path)
    header, body = _rows(folder / "measurements.csv")
    i_sum, i_dx, i_dy = header.index("sum_v"), header.index("dx_v"), header.index("dy_v")
    body[4][9] = body[4][10] = ""
    body[4][i_sum], body[4][i_dx], body[4][i_dy] = "2.5000", "0.0010", "-0.0020"
    _write(folder / "measurements.csv", header, body)
    m = read_measurements(folder / "measurements.csv", raw_scale_mm=5.0)
    assert m.uv[4].tolist() == pytest.approx([5.0 * 0.001 / 2.5, -5.0 * 0.002 / 2.5])
    assert m.uv[5].tolist() == [float(body[5][9]), float(body[5][10])]      # u, v given: used as written
    body[4][i_sum] = "0"
    _write(folder / "measurements.csv", header, body)
    with pytest.raises(InputError, match="no light") as exc:
        read_measurements(folder / "measurements.csv")
    assert (exc.value.row, exc.value.column) == (6, "sum_v")
    body[4][9] = "0.0001"                                                    # u given, v blank
    _write(folder / "measurements.csv", header, body)
    with pytest.raises(InputError, match="both u and v") as exc:
        read_measurements(folder / "measurements.csv")
    assert (exc.value.row, exc.value.column) == (6, "v")


def test_raw_columns_come_as_a_set(tmp_path):
    folder = _copy(tmp_path)
    header, body = _rows(folder / "measurements.csv")
    k = header.index("dy_v")
    _write(folder / "measurements.csv", header[:k] + header[k + 1:], [r[:k] + r[k + 1:] for r in body])
    with pytest.raises(InputError, match="dy_v") as exc:
        read_measurements(folder / "measurements.csv")
    assert exc.value.row == 1
