"""The report of `perigon demo`: what improved, what could not be identified, and why."""
from __future__ import annotations

import html
import math

from ..experiments import DemoResult, demo_rows_text, noise_floor, preset_errors
from ..identify import DEFAULT_THRESHOLD
from ..model import RobotModel
from . import _csv, figures, img_html, page, table_html


def settings_html(result: DemoResult) -> str:
    sim, rig = result.simulation, result.rig
    n = sim.world.noise
    p = rig.placements[0]
    items = [
        f"robot: {html.escape(sim.nominal.name)} (nominal: paper Table 3); true robot: paper Table 1 preset errors",
        f"seed: {result.seed}; {sim.measurements.set_ids().size} sets x 5 stations x 2 poses; "
        f"{len(sim.tracker)} validation points and {len(sim.tracker_calibration)} separate tracker calibration points",
        f"rig: table centre ({', '.join(f'{v:g}' for v in p.center)}) mm, axis ({', '.join(f'{v:g}' for v in p.axis)}), "
        f"plate radius R = {rig.radius_mm:g} mm (the paper does not give R; perigon's default)",
        f"plan: {html.escape(sim.plan.name)}",
        f"robot repeatability: joint noise sigma {math.degrees(n.joint_rad):.5f} deg ({n.joint_rad:.3g} rad), "
        "drawn once per approach (ISO 9283 RP about 0.02 mm, the ER3B-C30's specification)",
        f"PSD noise sigma {n.psd_mm * 1e3:.3g} um (PDP90A accuracy 0.75 um as 2 sigma); servo tolerance 1 um",
        "table indexing interval errors (true, deg): "
        + ", ".join(f"{k} {math.degrees(v):+.4f}" for k, v in zip(("AB", "BC", "CD", "DA"), sim.world.indexing_error)),
        f"laser tracker: MPE {n.tracker_mpe_mm[0] * 1e3:g} um + {n.tracker_mpe_mm[1] * 1e3:g} um/m as 2 sigma per axis",
    ]
    return "<h2>Settings</h2><ul>" + "".join(f"<li>{i}</li>" for i in items) + "</ul>"


def method_section(name: str, res) -> str:
    cal = res.calibration
    doc = cal.report()
    row = res.row()
    verdict = (f"registered mean error {row['before']['mean_mm']:.3f} -> {row['after']['mean_mm']:.3f} mm "
               f"({row['reduction_pct']:.1f} % reduction), max {row['before']['max_mm']:.3f} -> "
               f"{row['after']['max_mm']:.3f} mm; {row['parameters_identified']} parameters identified; "
               f"solver {'converged' if doc['converged'] else 'did NOT converge'} in {doc['iterations']} iterations, "
               f"residual RMS {doc['residual_rms']:.4g} {doc['residual_unit']}.")
    reasons = "".join(f"<li><code>{html.escape(k)}</code>: {html.escape(v)}</li>" for k, v in doc["reasons"].items())
    dirs = "".join(f"<li><b>{html.escape(d['name'])}</b>: {html.escape(d['reason'])}</li>"
                   for d in doc["unidentifiable_directions"])
    notes = "".join(f"<p class=\"note\">{html.escape(n)}</p>" for n in doc["notes"])
    return (f"<h3>{html.escape(name)}</h3><p>{html.escape(verdict)}</p>{notes}"
            f"<details open><summary>Left out, and why</summary><ul>{reasons}{dirs}</ul></details>")


def parameter_names(result: DemoResult) -> list[str]:
    """Every robot parameter any method reports, in the order the methods first name them."""
    return list(dict.fromkeys(r["name"] for res in result.results.values()
                              for r in res.calibration.robot_rows()))


def parameter_table(result: DemoResult) -> tuple[list[str], list[list]]:
    preset = preset_errors(result.simulation)
    names = parameter_names(result)
    headers = ["parameter", "unit", "preset error"]
    for m in result.results:
        headers += [f"{m} identified", f"{m} std"]
    rows = []
    for n in names:
        unit = "mm" if RobotModel.is_length(n) else "deg"
        row = [n, unit, preset.get(n, 0.0)]
        for res in result.results.values():
            r = {x["name"]: x for x in res.calibration.robot_rows()}.get(n)
            if r is None or r["status"] == "unidentifiable":
                row += ["not identifiable", ""]
            else:
                row += [r["delta"], "" if r["std"] is None else r["std"]]
        rows.append(row)
    return headers, rows


def parameter_csv(result: DemoResult) -> str:
    """parameters.csv: numbers in the numeric columns only (empty where a method could not identify
    a parameter), and each method's status of the parameter in a column of its own."""
    preset = preset_errors(result.simulation)
    names = parameter_names(result)
    headers = ["parameter", "unit", "preset_error"]
    for m in result.results:
        headers += [f"{m}_identified", f"{m}_std", f"{m}_status"]
    rows = []
    for n in names:
        row = [n, "mm" if RobotModel.is_length(n) else "deg", preset.get(n, 0.0)]
        for res in result.results.values():
            r = {x["name"]: x for x in res.calibration.robot_rows()}.get(n)
            if r is None:
                row += ["", "", "not a candidate"]
            elif r["status"] == "unidentifiable":
                row += ["", "", "not identifiable"]
            else:
                row += [r["delta"], "" if r["std"] is None else r["std"], r["status"]]
        rows.append(row)
    return _csv(headers, rows)


def build(result: DemoResult) -> dict[str, bytes | str]:
    """Every file of the demo report folder: report.html, figures (PNG) and tables (CSV)."""
    headers, rows = demo_rows_text(result)
    p_headers, p_rows = parameter_table(result)
    preset = preset_errors(result.simulation)
    names = [r[0] for r in p_rows]
    figs = {
        "fig-point-errors.png": figures.cumulative_point_errors(result.results),
        "fig-parameters.png": figures.parameter_errors(preset, result.results, names),
        "fig-singular-values.png": figures.singular_values(result.results, DEFAULT_THRESHOLD),
        "fig-rig.png": figures.rig_sketch(result.simulation, result.rig),
    }
    floor = noise_floor(result.simulation)
    rows_by = {r["method"]: r for r in result.table()}
    lead = ""
    if "combined-planned" in rows_by and "pec" in rows_by:
        cp, pec = rows_by["combined-planned"], rows_by["pec"]
        lead = ("<p class=\"lead\"><b>In one line:</b> after fitting the base frame and the TCP, as every robot "
                f"cell does, the PSD rig alone takes this robot from {cp['before_tool_mm']:.3f} mm to "
                f"<b>{cp['after_tool_mm']:.3f} mm</b> mean error with a planned session of "
                f"{result.planned.measurements.set_ids().size} sets (perigon combined), against "
                f"{pec['after_tool_mm']:.3f} mm for the paper's method on the paper's plan; the paper reports "
                "0.953 -> 0.211 mm. The noise floor (a perfect model) is "
                f"{result.floors.mean('noise'):.3f} mm.</p>")
    intro = (
        "<p>This report was produced by <code>perigon demo</code>: a simulated calibration of the ER3B-C30 by the "
        "Perigon Error Close method (Li et al., IEEE Access 2022), the geometric radius constraint, perigon's "
        "full-rig estimator and a laser tracker, each validated on held-out laser-tracker points.</p>" + lead +
        "<p class=\"note\">Three figures: <b>after base and TCP fit</b> (the measured points fitted onto the "
        "model's by a rigid transform and the measured point's offset in the flange frame, as a TCP teach-in "
        "does: the figure to read, what a robot with a taught tool achieves); <b>after base fit</b> (the rigid "
        "transform only: relative constraints cannot see where the robot base is, theta1 and d1); absolute "
        "figures are in <code>summary.csv</code>. Even a perfect model shows "
        f"{floor:.3f} mm mean error here: the tracker's noise and the robot's repeatability at the validation "
        "points.</p>"
        "<p>The tracker method calibrates on 50 tracker points of its own (its reflector offset estimated) and is "
        "validated on the other 50; pec, radius and combined use the PSD rig only. <b>combined</b> is perigon's "
        "full-rig estimator: every recorded spot must lie on the PSD centre it was centred on, the centres placed "
        "by the rotary table, with the table's indexing errors (tied by the perigon closure), its placement, the "
        "PSD planes, PSD1's offset and the laser mounting as unknowns, each pose weighed by its own noise. "
        "<b>combined-planned</b> is the same estimator on the session <code>perigon plan</code> makes for this "
        "robot and rig (tilted beams, two table placements). Every method carries a prior on each parameter "
        "(0.2 mm, 0.03 deg), so that what the data cannot see stays at nominal instead of leaking into what "
        "they see. The <b>floor</b> rows are models made from the truth: the noise floor (the true robot), the "
        "beam floor (theta1, d1, d6, theta6 at nominal: what no beam sees) and the mounting floor (also a6, "
        "alpha6); after the base and TCP fit all three are the noise floor, so nothing a beam cannot see stands "
        "between a PSD calibration and tracker-class accuracy.</p>")
    sections = [intro, "<h2>Results</h2>", table_html(headers, rows),
                img_html(figs["fig-point-errors.png"], "Share of the 50 held-out points at or below each position "
                         "error, after base and TCP fit, before and after each calibration (mm, log scale)"),
                "<h2>What each method identified, and what it could not</h2>"]
    sections += [method_section(m, res) for m, res in result.results.items()]
    sections += [img_html(figs["fig-parameters.png"], "Identified parameter errors with +-1 standard deviation, "
                          "against the preset (true) errors; crosses at zero: not identifiable, at its prior (nominal)"),
                 table_html(p_headers, p_rows, floatfmt="{:.4f}"),
                 img_html(figs["fig-singular-values.png"], "Singular values of the identification Jacobian, columns "
                          "scaled by a typical error (0.1 mm, 0.01 deg) and rows by the noise: values below the "
                          "threshold are directions the data cannot determine"),
                 img_html(figs["fig-rig.png"], "The simulated rig: robot, rotary table, PSD stations and the beams of "
                          "the recorded poses"),
                 settings_html(result)]
    summary_rows = []
    for r in result.table():
        summary_rows.append([r["method"], r["before"]["mean_mm"], r["before"]["max_mm"], r["after"]["mean_mm"],
                             r["after"]["max_mm"], r["reduction_pct"], r["parameters_identified"],
                             r["absolute"]["before"]["mean_mm"], r["absolute"]["after"]["mean_mm"],
                             r["before_tool_mm"], r["after_tool_mm"]])
    files: dict[str, bytes | str] = dict(figs)
    files["summary.csv"] = _csv(["method", "registered_before_mean_mm", "registered_before_max_mm",
                                 "registered_after_mean_mm", "registered_after_max_mm", "reduction_pct",
                                 "parameters_identified", "absolute_before_mean_mm", "absolute_after_mean_mm",
                                 "registered_tool_before_mean_mm", "registered_tool_after_mean_mm"],
                                summary_rows)
    files["parameters.csv"] = parameter_csv(result)
    point_rows = []
    for m, res in result.results.items():
        e = res.validation.errors
        for i in range(e["registered"]["nominal"].size):
            point_rows.append([m, i + 1, e["registered"]["nominal"][i], e["registered"]["calibrated"][i],
                               e["absolute"]["nominal"][i], e["absolute"]["calibrated"][i]])
    files["point-errors.csv"] = _csv(["method", "point", "registered_before_mm", "registered_after_mm",
                                      "absolute_before_mm", "absolute_after_mm"], point_rows)
    files["report.html"] = page("perigon demo: PEC calibration of the ER3B-C30 (simulated)", sections)
    return files
