"""The report of `perigon montecarlo`: the same self-contained HTML as the demo's, over many trials.

It opens with a few sentences (how far each method takes the robot after the base and TCP fit, as
the median and 95th percentile over the trials, and how often a method made a robot worse), then
the summary table, the distribution per method (box plot, and the cumulative distribution), the
settings (the true robot's distribution, the seeds) and the provenance.
"""
from __future__ import annotations

import html

import numpy as np

from . import calfigures, img_html, page, table_html
from .calibration import _now, _version

TITLE = "perigon montecarlo"


def sentences(rows: list[dict], summ: list[dict], errors: str, trials: int) -> list[str]:
    robot = {"paper-table1": "the ER3B-C30 with the paper's Table 1 errors (the same true robot in every trial)",
             "random": ("a new true robot per trial, every DH length off by a uniform +-0.3 mm and every angle by "
                        "+-0.05 deg, drawn from the trial's seed"),
             "none": "the nominal robot itself (no errors)"}.get(errors, errors)
    out = [f"{trials} simulated sessions of {robot}, each calibrated with {', '.join(e['method'] for e in summ)} and "
           "validated on held-out tracker points after fitting the base frame and the TCP, as a cell does."]
    if summ:
        before = float(np.median([r["before_tool_mean_mm"] for r in rows if r["method"] == summ[0]["method"]]))
        best = min(summ, key=lambda e: e["after_tool_mean_mm_median"])
        out.append(f"The nominal model's mean error is {before:.3f} mm (median over trials); {best['method']} does best, "
                   f"{best['after_tool_mean_mm_median']:.3f} mm median and {best['after_tool_mean_mm_p95']:.3f} mm in "
                   "the worst 5 % of trials.")
        worse = []
        for e in summ:
            sel = [r for r in rows if r["method"] == e["method"]]
            n_worse = sum(r["after_tool_mean_mm"] > r["before_tool_mean_mm"] for r in sel)
            if n_worse:
                worse.append(f"{e['method']} in {n_worse} of {len(sel)}")
        out.append("A calibration made the robot worse " + ("in no trial." if not worse else
                                                            "in some trials: " + ", ".join(worse) + "."))
        unconverged = [f"{e['method']} ({e['trials'] - e['converged']})" for e in summ if e["converged"] < e["trials"]]
        if unconverged:
            out.append("The solver did not converge in some trials: " + ", ".join(unconverged) + ".")
    return out


def build(rows: list[dict], summ: list[dict], methods: tuple[str, ...], *, errors: str, trials: int, seed: int,
          sets: int, tracker_points: int, box_png: bytes, elapsed_s: float, where: str) -> str:
    """report.html of a Monte Carlo run (the figures embedded; ``box_png``: montecarlo.png)."""
    cum = calfigures.montecarlo_cumulative(rows, methods)
    head = ["method", "trials", "converged", "before mean (median)", "after mean (median)", "after mean (p95)",
            "after max (median)", "after max (p95)", "reduction % (median)", "after mean, base fit only (median)"]
    table = [[e["method"], e["trials"], e["converged"], e["before_tool_mean_mm_median"], e["after_tool_mean_mm_median"],
              e["after_tool_mean_mm_p95"], e["after_tool_max_mm_median"], e["after_tool_max_mm_p95"],
              e["reduction_tool_pct_median"], e["after_mean_mm_median"]] for e in summ]
    settings = [f"trials: {trials} (seeds {seed} .. {seed + trials - 1}); {sets} sets per session; "
                f"{tracker_points} held-out tracker points per trial (as many again for the tracker method)",
                f"true robot: --errors {errors}", f"ran on {where} in {elapsed_s:.1f} s"]
    sections = [f'<div class="summary" id="summary"><h2>Summary</h2><p>{html.escape(" ".join(sentences(rows, summ, errors, trials)))}</p></div>',
                "<h2>Per method</h2>",
                "<p>Errors in mm at the held-out tracker points after fitting the base frame and the TCP (the figure "
                "to read: what a robot with a registered base and a taught tool achieves); the last column fits the "
                "base frame only.</p>",
                table_html(head, table, floatfmt="{:.4f}"),
                img_html(box_png, "Mean validation error per trial, base and TCP fitted: box 25-75 %, whiskers 5-95 % "
                         "(log axis)"),
                img_html(cum, "Share of trials at or below each mean validation error (base and TCP fitted)"),
                "<h2>Settings</h2><ul>" + "".join(f"<li>{html.escape(s)}</li>" for s in settings) + "</ul>",
                "<h2>Provenance</h2>",
                f"<p>perigon {html.escape(_version())}; written {_now()}; every trial's rows are in montecarlo.csv, the "
                "medians and 95th percentiles in montecarlo-summary.csv.</p>"]
    return page(f"{TITLE}: {trials} trials", sections)
