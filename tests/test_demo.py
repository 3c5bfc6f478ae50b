"""`perigon demo`: the table, the JSON contract, and a report that renders with every figure."""
from __future__ import annotations

import base64
import io
import json
import re
import shutil
import subprocess

import pytest

from perigon.cli import main

FIGURES = ("fig-point-errors.png", "fig-parameters.png", "fig-singular-values.png", "fig-rig.png")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    import contextlib

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["demo", "--out", str(out), "--json"])
    assert code == 0
    return out, json.loads(buf.getvalue())


def test_json_contract_and_the_numbers_it_claims(demo):
    out, doc = demo
    assert set(doc["methods"]) >= {"pec", "radius", "tracker"}
    for m, row in doc["methods"].items():
        for key in ("before", "after"):
            assert set(row[key]) >= {"mean_mm", "max_mm"}
        assert row["reduction_pct"] == pytest.approx(100 * (1 - row["after"]["mean_mm"] / row["before"]["mean_mm"]))
    assert doc["methods"]["tracker"]["after"]["mean_mm"] <= 0.03
    for m in ("pec", "radius"):
        # after the base and TCP fit (the figure to read) and after the base fit alone; the guard
        # (perigon.guard) gives up some of the paper-plan gain on Table 1 for never gambling
        row = doc["methods"][m]
        assert 100 * (1 - row["after_tool_mm"] / row["before_tool_mm"]) >= 30.0
        assert row["reduction_pct"] >= 25.0
    # the CSV beside the report holds the same numbers
    summary = (out / "summary.csv").read_text().splitlines()
    assert summary[0].startswith("method,registered_before_mean_mm")
    pec = next(line for line in summary if line.startswith("pec,")).split(",")
    assert float(pec[3]) == pytest.approx(doc["methods"]["pec"]["after"]["mean_mm"], abs=1e-6)


def test_report_is_self_contained_and_every_image_decodes(demo):
    import matplotlib.image as mpimg

    out, _ = demo
    html = (out / "report.html").read_text()
    assert "<script" not in html.lower() and "http://" not in html and "https://" not in html
    images = re.findall(r'<img alt="([^"]+)" src="data:image/png;base64,([^"]+)"', html)
    assert len(images) >= 4
    for alt, data in images:
        arr = mpimg.imread(io.BytesIO(base64.b64decode(data)), format="png")
        assert arr.shape[0] > 200 and arr.shape[1] > 300, alt
        assert arr.std() > 0.01, alt                  # not a blank image
    for name in FIGURES:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for name in ("summary.csv", "parameters.csv", "point-errors.csv"):
        assert (out / name).stat().st_size > 100
    assert "theta1" in html and "not identifiable" in html.lower()


def test_parameters_csv_has_numbers_in_its_numeric_columns(demo):
    import csv

    out, _ = demo
    with open(out / "parameters.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    numeric = [i for i, h in enumerate(head) if h == "preset_error" or h.endswith(("_identified", "_std"))]
    status = [i for i, h in enumerate(head) if h.endswith("_status")]
    assert numeric and status
    for r in rows[1:]:
        for i in numeric:
            assert r[i] == "" or float(r[i]) == float(r[i]), (head[i], r[i])      # a number, or nothing
    assert any(r[i] == "not identifiable" for r in rows[1:] for i in status)   # the words are in their own column


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium not installed (the HTML test above still runs)")
def test_report_renders_in_headless_chromium(demo, tmp_path):
    out, _ = demo
    html = (out / "report.html").read_text()
    probe = ("<script>window.addEventListener('load',()=>{const i=[...document.images];"
             "document.body.setAttribute('data-images',i.length+':'+i.filter(x=>x.complete&&x.naturalWidth>100).length)});"
             "</script>")
    page = tmp_path / "probe.html"
    page.write_text(html.replace("</body>", probe + "</body>"))
    res = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                          "--disable-component-update", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
                          "--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
                         capture_output=True, text=True, timeout=120)
    m = re.search(r'data-images="(\d+):(\d+)"', res.stdout)
    assert m, res.stderr[-2000:]
    total, loaded = int(m.group(1)), int(m.group(2))
    assert total >= 4 and loaded == total


def test_existing_report_is_replaced_as_a_whole(tmp_path, capsys):
    (tmp_path / "report.html").write_text("old")
    (tmp_path / "notes.txt").write_text("mine")
    # a report.html perigon did not write is never replaced without --force (issue 13)
    assert main(["demo", "--out", str(tmp_path), "--seed", "1"]) == 2
    err = capsys.readouterr().err
    assert "is not a report folder written by perigon demo" in err and "--force" in err
    assert (tmp_path / "report.html").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "report.html"]
    assert main(["demo", "--out", str(tmp_path), "--seed", "1", "--force"]) == 0
    out, _ = capsys.readouterr()
    assert "pec" in out and "reduction" in out
    assert (tmp_path / "report.html").read_text().startswith("<!DOCTYPE html>")
    assert (tmp_path / "notes.txt").read_text() == "mine"            # the user's own files stay
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".perigon-report-")]
