"""The CSV reader core: header first, rows in chunks (NumPy's parser where it can, the csv module
where it must), the same numbers and the same row numbers either way."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perigon import csvread
from perigon.cli import main
from perigon.errors import InputError
from perigon.measurements import read_measurements, read_tracker


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("session")
    assert main(["simulate", "--out", str(d), "--seed", "6", "--sets", "3", "--tracker-points", "20"]) == 0
    return d


def same_measurements(a, b) -> None:
    for name in ("set", "station", "pose", "q", "uv", "placement", "rows"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(np.isnan(a.time_s), np.isnan(b.time_s))


def test_the_header_is_checked_before_any_row_is_read(tmp_path):
    """A wrong header is refused at row 1 even when the rest of the file is not text at all (the rows
    were never read)."""
    p = tmp_path / "measurements.csv"
    p.write_bytes(b"set,stn,pose,q1,q2,q3,q4,q5,q6,u,v\n" + b"\xff\xfe\x00garbage\n" * 100_000)
    with pytest.raises(InputError, match=r"row 1: header must start with set,station,pose"):
        read_measurements(p)


def test_fast_and_careful_paths_read_the_same_numbers_and_rows(session, monkeypatch, tmp_path):
    text = (session / "measurements.csv").read_text().splitlines(keepends=True)
    # blank lines here and there, and a quoted cell in one chunk only (that chunk goes the careful way)
    text.insert(7, "\n")
    text.insert(20, "   \n")
    text[25] = text[25].replace(",O,", ',"O",', 1) if ",O," in text[25] else text[25]
    p = tmp_path / "measurements.csv"
    p.write_text("".join(text))
    monkeypatch.setattr(csvread, "CHUNK_LINES", 8)                    # many chunks, boundaries everywhere
    chunked = read_measurements(p)
    monkeypatch.setattr(csvread.CsvInput, "_fast", lambda self, *a: None)   # the csv module only
    careful = read_measurements(p)
    same_measurements(chunked, careful)
    assert chunked.rows[:8].tolist() == [2, 3, 4, 5, 6, 7, 9, 10]      # the blank row 8 counted


def test_an_error_in_a_late_chunk_names_its_row(session, monkeypatch, tmp_path):
    lines = (session / "measurements.csv").read_text().splitlines(keepends=True)
    cells = lines[27].split(",")
    cells[5] = "12.3.4"
    lines[27] = ",".join(cells)
    p = tmp_path / "m.csv"
    p.write_text("".join(lines))
    monkeypatch.setattr(csvread, "CHUNK_LINES", 10)
    with pytest.raises(InputError, match=r"row 28, column 'q3': not a number: '12.3.4'"):
        read_measurements(p)


def test_a_spreadsheet_export_with_trailing_empty_columns_is_read(session, tmp_path, capsys):
    """Issue 17: `q1,...,v,,` was refused as "duplicated column names"."""
    d = tmp_path / "excel"
    shutil.copytree(session, d)
    for name in ("measurements.csv", "tracker.csv", "tracker-calibration.csv"):
        lines = (session / name).read_text().splitlines()
        (d / name).write_text("\r\n".join(line + ",," for line in lines) + "\r\n")
    same_measurements(read_measurements(d / "measurements.csv"), read_measurements(session / "measurements.csv"))
    a, b = read_tracker(d / "tracker.csv"), read_tracker(session / "tracker.csv")
    np.testing.assert_array_equal(a.xyz, b.xyz)
    np.testing.assert_array_equal(a.rows, b.rows)
    for folder in (session, d):
        assert main(["calibrate", str(folder), "--method", "pec", "--out", str(tmp_path / f"{folder.name}.toml")]) == 0
    capsys.readouterr()
    assert main(["validate", str(tmp_path / "excel.toml"), str(d / "tracker.csv")]) == 0
    # but a cell beyond the header that is not empty is still refused, and an empty name mid-header is named
    lines = (d / "measurements.csv").read_text().splitlines()
    lines[3] = lines[3][:-1] + "7"
    (d / "measurements.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"row 4: has 14 fields, the header has 13 \(a decimal comma"):
        read_measurements(d / "measurements.csv")
    p = tmp_path / "t.csv"
    p.write_text("q1,q2,,q3,q4,q5,q6,x,y,z,,w\n")
    with pytest.raises(InputError, match=r"row 1: duplicated column name\(s\) \(empty\)"):
        read_tracker(p)


def test_a_fifo_given_on_the_command_line_is_refused_not_waited_for(session, tmp_path):
    fifo = tmp_path / "tracker.csv"
    os.mkfifo(fifo)
    model = tmp_path / "model.toml"
    assert main(["calibrate", str(session), "--method", "tracker", "--out", str(model)]) == 0
    res = subprocess.run([sys.executable, "-c", "import sys; from perigon.cli import main; sys.exit(main())",
                          "validate", str(model), str(fifo)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert res.stderr.splitlines() == [f"perigon: error: {fifo}: is a FIFO (named pipe), not a regular file; "
                                       "give a CSV file"]
