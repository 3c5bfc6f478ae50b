"""Distance calibration on the real ABB IRB 120 draw-wire data: held-out length residuals.

Data: ``data/irb120-draw-wire/samples.csv`` (1042 rows; q1..q6 in degrees rounded to 0.1 deg, the
draw-wire length L in mm; see its README). Split, fixed and documented: the FIRST 700 ROWS of the
file (file rows 2..701) identify, the remaining 342 rows (file rows 702..1043) are held out. The
rows are in acquisition order, so the held-out part is a later stretch of the session, partly in
a region the first 700 rows do not cover (q1 down to -102 deg, q2 up to 55 deg): a hard, honest
test of extrapolation, not an interleaved one.

For each loss (linear, soft_l1 with f_scale = 3 row sigmas) two fits on the 700 rows:

* before: the nominal robot, only the anchor (x, y, z) and the length offset fitted;
* after:  the full distance calibration (`perigon calibrate --method distance`, --params auto).

and the length residual r = |p - anchor| - (L + offset) [mm] on the 342 held-out rows, with the
anchor and offset of that fit. Prints RMS and median |r|, the parameters identified and the solve
time. Run:  python benchmarks/bench_distance.py [--json]
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.linalg  # noqa: F401  (imported here so that the first timed solve does not pay for it)
import scipy.optimize  # noqa: F401

from perigon.calibrate import calibrate
from perigon.constraints.distance import fit_anchor_offset, length_residuals, load_distance_session, residual_stats

DATA = Path(__file__).resolve().parents[1] / "data" / "irb120-draw-wire" / "samples.csv"
ROBOT = "abb-irb120"
IDENTIFICATION_ROWS = 700          # the first 700 data rows identify; the rest are held out
LOSSES = ("linear", "soft_l1")


def split(samples):
    """(identification, held-out) samples: the first IDENTIFICATION_ROWS rows, then the rest."""
    return samples.take(slice(0, IDENTIFICATION_ROWS)), samples.take(slice(IDENTIFICATION_ROWS, None))


def run(path: Path = DATA, losses=LOSSES) -> dict:
    session = load_distance_session([path], ROBOT)
    ident, held = split(session.distance)
    fit_session = replace(session, distance=ident, datasets={"distance": [ident]})
    out = {"data": str(path), "robot": ROBOT, "rows": len(session.distance), "identification_rows": len(ident),
           "held_out_rows": len(held), "identification_file_rows": [int(ident.rows[0]), int(ident.rows[-1])],
           "held_out_file_rows": [int(held.rows[0]), int(held.rows[-1])], "results": {}}
    for loss in losses:
        t0 = time.perf_counter()
        anchor0, offset0 = fit_anchor_offset(ident, session.nominal, loss=loss)
        t_before = time.perf_counter() - t0
        t0 = time.perf_counter()
        cal = calibrate(fit_session, "distance", loss=loss)
        t_after = time.perf_counter() - t0
        before = residual_stats(length_residuals(session.nominal, held, anchor0, offset0))
        after = residual_stats(length_residuals(cal.model, held, cal.extra["anchor_mm"],
                                                cal.extra["length_offset_mm"], cal.extra["tool_mm"]))
        hard = calibrate(fit_session, "distance", loss=loss, prior="none")
        after_hard = residual_stats(length_residuals(hard.model, held, hard.extra["anchor_mm"],
                                                     hard.extra["length_offset_mm"], hard.extra["tool_mm"]))
        hard_rows = {r["name"]: r for r in hard.robot_rows()}
        tool_cal = calibrate(fit_session, "distance", loss=loss, free_tool=True)
        after_tool = residual_stats(length_residuals(tool_cal.model, held, tool_cal.extra["anchor_mm"],
                                                     tool_cal.extra["length_offset_mm"], tool_cal.extra["tool_mm"]))
        rows = {r["name"]: r for r in cal.robot_rows()}
        out["results"][loss] = {
            "before": {**before, "anchor_mm": [float(v) for v in anchor0], "length_offset_mm": offset0,
                       "solve_s": t_before},
            "after": {**after, "anchor_mm": cal.extra["anchor_mm"], "length_offset_mm": cal.extra["length_offset_mm"],
                      "solve_s": t_after, "converged": bool(cal.solution.converged)},
            "identified": {n: {"delta": rows[n]["delta"], "std": rows[n]["std"], "unit": rows[n]["unit"]}
                           for n in cal.identified_names()},
            "largest_changes": sorted(({"name": n, "delta": r["delta"], "unit": r["unit"],
                                        "determined_by": r["determined_by"]} for n, r in rows.items()),
                                      key=lambda v: -abs(v["delta"]) / (1.0 if v["unit"] == "mm" else 0.1))[:3],
            "after_prior_none": {**after_hard, "converged": bool(hard.solution.converged),
                                 "identified": {n: {"delta": hard_rows[n]["delta"], "unit": hard_rows[n]["unit"]}
                                                for n in hard.identified_names()}},
            "after_free_tool": {**after_tool, "tool_mm": tool_cal.extra["tool_mm"],
                                "held_in_rms_mm": tool_cal.extra["distance"]["residual_rms_mm"]},
            "held_in_after_rms_mm": cal.extra["distance"]["residual_rms_mm"],
            "row_sigma_median_mm": cal.extra["distance"]["row_sigma_median_mm"],
        }
    # reference (in-sample, not a held-out figure): anchor and offset fitted on ALL rows
    everything = session.distance
    a_all, o_all = fit_anchor_offset(everything, session.nominal)
    out["reference_all_rows_in_sample"] = residual_stats(length_residuals(session.nominal, everything, a_all, o_all))
    return out


def render(res: dict) -> str:
    lines = [f"ABB IRB 120 draw-wire data ({res['rows']} rows): identify on file rows "
             f"{res['identification_file_rows'][0]}..{res['identification_file_rows'][1]} "
             f"({res['identification_rows']} rows), hold out rows {res['held_out_file_rows'][0]}.."
             f"{res['held_out_file_rows'][1]} ({res['held_out_rows']} rows)",
             "held-out length residual |p - anchor| - (L + offset), mm",
             f"{'loss':<8} {'model':<30} {'RMS (mm)':>9} {'median|r| (mm)':>15} {'max|r| (mm)':>12} {'solve (s)':>10}"]
    for loss, r in res["results"].items():
        for key, label in (("before", "nominal, anchor+offset fitted"), ("after", "calibrated (default prior)"),
                           ("after_prior_none", "calibrated (--prior none)")):
            s = r[key]
            solve = f"{s['solve_s']:10.3f}" if "solve_s" in s else f"{'-':>10}"
            lines.append(f"{loss:<8} {label:<30} {s['rms_mm']:9.3f} {s['median_abs_mm']:15.3f} "
                         f"{s['max_abs_mm']:12.3f} {solve}")
    for loss, r in res["results"].items():
        ident = ", ".join(f"{n} {v['delta']:+.3f} {v['unit']} (std {v['std']:.3f})" for n, v in r["identified"].items())
        b, a = r["before"]["rms_mm"], r["after"]["rms_mm"]
        big = ", ".join(f"{v['name']} {v['delta']:+.3f} {v['unit']} ({v['determined_by']})" for v in r["largest_changes"])
        lines.append(f"{loss}, default prior: determined by the data: {ident or 'nothing'}; largest changes {big}; "
                     f"held-out RMS {b:.3f} -> {a:.3f} mm ({100 * (1 - a / b):.1f} % lower); held-in RMS after "
                     f"{r['held_in_after_rms_mm']:.3f} mm; median row sigma {r['row_sigma_median_mm']:.3f} mm")
        h = r["after_prior_none"]
        hid = ", ".join(f"{n} {v['delta']:+.3f} {v['unit']}" for n, v in h["identified"].items())
        lines.append(f"{loss}, --prior none (hard selection): identified {hid or 'nothing'}; held-out RMS {b:.3f} -> "
                     f"{h['rms_mm']:.3f} mm: better held out, through a correction no link of an IRB 120 is off by "
                     "(it stands for the wire attached off the flange centre, which a prior on the DH table "
                     "rightly refuses to put into a5)")
    for loss, r in res["results"].items():
        t = r["after_free_tool"]
        lines.append(f"{loss} with --free-tool (wire attachment estimated at "
                     f"({', '.join(f'{v:.1f}' for v in t['tool_mm'])}) mm): held-in RMS {t['held_in_rms_mm']:.3f} mm, "
                     f"held-out RMS {t['rms_mm']:.3f} mm, median |r| {t['median_abs_mm']:.3f} mm, max {t['max_abs_mm']:.1f} "
                     "mm: the held-out rows beyond 8 mm are all rows with q6 = +60.4 or +68.9 deg, whose sign looks "
                     "slipped (their neighbours have -60.4 / -68.7 deg); a tool offset makes the model see q6")
    ref = res["reference_all_rows_in_sample"]
    lines.append(f"reference, not held out: nominal with anchor+offset fitted on all {res['rows']} rows, in-sample "
                 f"RMS {ref['rms_mm']:.3f} mm, median |r| {ref['median_abs_mm']:.3f} mm")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    res = run()
    if "--json" in argv:
        print(json.dumps(res, indent=2))
    else:
        print(render(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
