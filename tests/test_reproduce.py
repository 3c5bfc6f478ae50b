"""`perigon reproduce`: the paper's three experiments, paper and perigon side by side."""
from __future__ import annotations

import re

import pytest

from perigon.cli import main


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    import contextlib
    import io

    out = tmp_path_factory.mktemp("rep")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["reproduce", "--out", str(out)]) == 0
    return out, buf.getvalue()


def test_three_experiments_with_paper_columns(reproduced):
    _, text = reproduced
    for head in ("A. Parameter identification", "B. Calibration compensation", "C. Comparison of calibration methods"):
        assert head in text
    assert "paper identified" in text and "perigon identified" in text
    assert "0.953" in text and "0.211" in text and "0.326" in text      # the paper's IV-B figures
    assert "0.299" in text and "0.218" in text and "0.337" in text      # the paper's Table 6
    assert "printed eqs. (10)-(14)" in text
    assert "R = 100 mm" in text and "seed 0" in text
    assert "Why perigon's numbers differ" in text


def test_the_notes_are_printed_whole(reproduced):
    out, text = reproduced
    import csv

    with open(out / "table1.csv", newline="") as fh:
        notes = [(r[0], r[-1]) for r in list(csv.reader(fh))[1:] if r[-1]]
    assert notes and max(len(n) for _, n in notes) > 60        # sentences longer than any column would hold
    for name, note in notes:
        assert f"{name}: {note}" in text, name


def test_table1_marks_what_is_not_identifiable(reproduced):
    out, _ = reproduced
    table = (out / "table1.csv").read_text().splitlines()
    rows = {line.split(",")[0]: line for line in table[1:]}
    for name in ("theta1", "d1", "d6", "theta6"):
        assert "not identifiable" in rows[name]
    assert "not identifiable" not in rows["d5"]


def test_comparison_shows_the_printed_equations_fail(reproduced):
    out, _ = reproduced
    rows = (out / "table6.csv").read_text().splitlines()
    printed = next(r for r in rows if r.startswith("printed eqs."))
    pec = next(r for r in rows if r.startswith("principle of Perigon"))
    assert float(printed.split(",")[1]) > 10 * float(pec.split(",")[1])
    html = (out / "reproduce.html").read_text()
    assert len(re.findall(r"data:image/png;base64,", html)) >= 3
