"""`perigon report` and `calibrate --report`: the summary, the parameter table and every figure, on
examples/real-rig and on the CTU laser-tracker data; rendered and screenshotted in headless Chromium."""
from __future__ import annotations

import base64
import hashlib
import io
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from perigon import __version__
from perigon.cli import main

CTU = Path("examples/ctu-motoman")
FIGURES_WITH_TRACKER = ("fig-held-out.png", "fig-residuals.png", "fig-errors-sorted.png", "fig-error-map.png")
FIGURES_WITHOUT = ("fig-residuals.png", "fig-errors-sorted.png", "fig-error-map.png")


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.stack, self.summary, self.tables, self.images = [], "", {}, []
        self._in_summary = 0
        self._table_id = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "div" and a.get("id") == "summary":
            self._in_summary = 1
        elif tag == "div" and self._in_summary:
            self._in_summary += 1
        if tag == "div" and a.get("id") in ("parameters", "inputs"):
            self._table_id = a["id"]
            self.tables[self._table_id] = []
        if tag == "tr" and self._table_id:
            self.tables[self._table_id].append([])
        if tag in ("td", "th") and self._table_id and self.tables[self._table_id]:
            self.tables[self._table_id][-1].append("")
        if tag == "img":
            self.images.append((a.get("alt", ""), a.get("src", "")))
        self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag == "div" and self._in_summary:
            self._in_summary -= 1
        if tag == "div":
            self._table_id = None            # the table divs hold a table only
        if self.stack:
            self.stack.pop()

    def handle_data(self, data):
        if self._in_summary and self.stack and self.stack[-1] == "p":
            self.summary += data
        if self._table_id and self.tables.get(self._table_id) and self.stack and self.stack[-1] in ("td", "th"):
            self.tables[self._table_id][-1][-1] += data


def _parse(html: str) -> _Page:
    p = _Page()
    p.feed(html)
    return p


def _check_report(out: Path, figures, *, held_out: bool, inputs):
    import matplotlib.image as mpimg

    html = (out / "report.html").read_text()
    assert "<script" not in html.lower() and "http://" not in html and "https://" not in html
    page = _parse(html)
    sentences = [s for s in re.split(r"(?<=[.!?])\s+", page.summary.strip()) if s]
    assert 3 <= len(sentences) <= 5, sentences
    assert "after fitting the base frame and the TCP" in page.summary
    head = page.tables["parameters"][0]
    assert head[:8] == ["parameter", "unit", "nominal", "calibrated", "delta", "std (posterior)", "prior std",
                        "determined by"]
    rows = page.tables["parameters"][1:]
    assert len(rows) >= 24
    assert {r[7] for r in rows} <= {"data", "data and prior", "prior", "not identifiable (held at 0)"}
    for r in rows:                                   # nominal + delta = calibrated, in the table itself
        assert float(r[2]) + float(r[4]) == pytest.approx(float(r[3]), abs=2e-3 * max(1.0, abs(float(r[3]))))
    images = dict(page.images)
    assert len(page.images) == len(figures)
    for alt, src in page.images:
        arr = mpimg.imread(io.BytesIO(base64.b64decode(src.split(",", 1)[1])), format="png")
        assert arr.shape[0] > 200 and arr.shape[1] > 300 and arr.std() > 0.01, alt
    for name in figures:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert ("Held-out tracker points" in html) == held_out
    if held_out:
        for words in ("absolute (nothing fitted to these points)", "after base fit", "after base and TCP fit",
                      "Which figure to read"):
            assert words in html
    prov = page.tables["inputs"][1:]
    for path in inputs:
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        assert any(r[-1] == digest for r in prov), path
    assert f"perigon {__version__}" in html
    assert images


@pytest.fixture(scope="module")
def real_rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rig")
    model = tmp / "pec.toml"
    assert main(["calibrate", "examples/real-rig", "--method", "pec", "--out", str(model), "--report",
                 str(tmp / "cal-report")]) == 0
    assert main(["report", str(model), "--tracker", "examples/real-rig/tracker.csv", "--out", str(tmp / "report")]) == 0
    return tmp, model


@pytest.fixture(scope="module")
def ctu(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ctu")
    model = tmp / "ctu.toml"
    base = ["--joints", str(CTU / "joints.csv"), "--length-unit", "m"]
    assert main(["calibrate", str(CTU / "calibration-points.csv"), *base, "--method", "tracker", "--robot",
                 str(CTU / "motoman-ma1400-right.toml"), "--tool", "41.78,-16.66,245", "--exclude", "13",
                 "--model", "compliance+drift", "--out", str(model)]) == 0
    assert main(["report", str(model), "--tracker", str(CTU / "heldout-points.csv"), *base, "--out",
                 str(tmp / "report")]) == 0
    return tmp, model


def test_real_rig_report_from_the_calibration_and_from_the_model(real_rig):
    tmp, model = real_rig
    _check_report(tmp / "cal-report", FIGURES_WITHOUT, held_out=False,
                  inputs=["examples/real-rig/measurements.csv", "examples/real-rig/rig.toml", model])
    _check_report(tmp / "report", FIGURES_WITH_TRACKER, held_out=True,
                  inputs=["examples/real-rig/measurements.csv", "examples/real-rig/tracker.csv", model])
    summary = _parse((tmp / "cal-report" / "report.html").read_text()).summary
    assert "predicted" in summary and "No held-out points were given" in summary
    # the PSD rig cannot see the base or the last link: the summary says what to do
    assert "teach the TCP" in summary and "register the robot's base frame" in summary


def test_ctu_report_leads_with_the_held_out_figure_and_says_what_the_groups_earned(ctu):
    tmp, model = ctu
    out = tmp / "report"
    _check_report(out, FIGURES_WITH_TRACKER, held_out=True,
                  inputs=[CTU / "calibration-points.csv", CTU / "joints.csv", CTU / "heldout-points.csv", model])
    page = _parse((out / "report.html").read_text())
    first = page.summary.split(".")[0]
    m = re.search(r"(\d+\.\d+) mm RMS with the nominal model, (\d+\.\d+) mm with the calibrated one", page.summary)
    assert "195 held-out tracker points" in first and m
    assert float(m.group(2)) < 1.0 < 2.5 < float(m.group(1))
    g = re.search(r"geometric model fitted to the same data reaches (\d+\.\d+) mm", page.summary)
    assert "earned their place" in page.summary and g and float(g.group(1)) > 2.0
    csv = (out / "held-out-errors.csv").read_text().splitlines()
    assert len(csv) == 196
    params = (out / "parameters.csv").read_text().splitlines()
    assert params[0].startswith("parameter,unit,nominal,calibrated,delta,std_posterior")
    for line in params[1:]:                       # numeric columns hold numbers (or nothing)
        cells = line.split(",")
        for c in cells[2:7]:
            assert c == "" or np.isfinite(float(c))


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium not installed (the HTML checks above still run)")
@pytest.mark.parametrize("which", ["real_rig", "ctu"])
def test_report_screenshot_in_headless_chromium(which, request, tmp_path):
    import matplotlib.image as mpimg

    tmp, _ = request.getfixturevalue(which)
    html = (tmp / "report" / "report.html").read_text()
    probe = ("<script>window.addEventListener('load',()=>{const i=[...document.images];"
             "const s=document.getElementById('summary');const t=document.querySelectorAll('#parameters tr');"
             "document.body.setAttribute('data-probe',[i.length,i.filter(x=>x.complete&&x.naturalWidth>300).length,"
             "s?s.innerText.length:0,t.length,s?Math.round(s.getBoundingClientRect().height):0].join(':'))});</script>")
    page = tmp_path / "probe.html"
    page.write_text(html.replace("</body>", probe + "</body>"))
    args = ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
            "--virtual-time-budget=10000"]
    res = subprocess.run(args + ["--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120)
    m = re.search(r'data-probe="(\d+):(\d+):(\d+):(\d+):(\d+)"', res.stdout)
    assert m, res.stderr[-2000:]
    total, loaded, summary_chars, table_rows, summary_px = (int(v) for v in m.groups())
    assert total == 4 and loaded == total                 # every figure rendered
    assert summary_chars > 200 and summary_px > 40        # the summary is there and visible
    assert table_rows >= 25                               # the parameter table, header and rows
    shot = tmp_path / "shot.png"
    res = subprocess.run(args + [f"--screenshot={shot}", "--window-size=1100,3000", (tmp / "report" / "report.html").as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert shot.exists(), res.stderr[-2000:]
    img = mpimg.imread(shot)
    assert img.shape[0] >= 2900 and img.shape[1] >= 1000
    top = img[: img.shape[0] // 3]
    assert top.std() > 0.05                               # text, tables and figures, not a blank page
