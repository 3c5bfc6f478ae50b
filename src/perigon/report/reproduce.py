"""The report of `perigon reproduce`: the paper's section IV in simulation, beside the paper's numbers."""
from __future__ import annotations

import html

import numpy as np

from ..experiments import PAPER_TABLE6, Reproduction
from . import _csv, figures, img_html, page, table_html
from .demo import settings_html

WHY_DIFFERENT = [
    "theta1 and d1 turn and lift the whole arm: angles and distances between measured points cannot see them, "
    "so no PEC calibration can identify them (the paper's Table 1 lists identified values close to the preset "
    "ones; perigon leaves them at nominal and says why). The registration of the validation points absorbs them.",
    "d6 moves the flange along the laser beam and theta6 turns it about the beam: a beam (a line) sees neither. "
    "The d6 error of 0.2 mm therefore stays in every flange position after any PSD calibration, until the TCP "
    "is taught (after the base and TCP fit it is gone).",
    "Angles do not change when every length of the robot is scaled by the same factor: PEC alone cannot fix the "
    "scale, which the prior on the link lengths then holds (the radius constraint, which knows R, does see it).",
    "Read with dot products, the printed eqs. (10)-(11) are the linearisation of |AB|^2 - 2 OA.OB = 0, which holds "
    "for a 60 deg angle, not 90 deg: solved literally (the pec-paper row) they drive the model away from the truth.",
    "With the beam vertical on one table placement, a set differs from another only by the roll about the beam "
    "(which turns joint 6 alone) and the stand-off: the PEC rows see about a dozen parameter directions, not the 17 "
    "of eq. (12). perigon's default plan alternates the wrist configuration between sets to see more; `perigon "
    "plan` and `--method combined` go much further.",
    "perigon validates on laser-tracker points with the AT960's noise and the robot's 0.02 mm repeatability, after "
    "a best-fit registration of the base frame (and, in the demo, also of the TCP); even a perfect model shows "
    "about 0.02 mm there.",
    "perigon puts a prior on every parameter (0.2 mm, 0.03 deg): what the plan cannot see stays at nominal "
    "instead of leaking into the parameters it sees, at the price of shrinking the corrections it is unsure of.",
    "On a session that can hardly correct the robot, as this one, perigon's guard applies of each combination of "
    "parameters only what the data confirm (its expected gain at least one standard deviation of its risk): on "
    "random robots it makes fewer calibrations on this plan worse than nominal, and by less, and here it gives up part "
    "of the gain a whole estimate would have had on this particular robot (`calibrate --guard 0` applies it all; "
    "the calibration's notes list what was withheld).",
]


def _fmt(v, unit: str = "") -> str:
    if v is None:
        return "-"
    return f"{v:.3f}" if unit != "deg" else f"{v:.4f}"


def table_a(rep: Reproduction) -> tuple[list[str], list[list]]:
    headers = ["parameter", "unit", "preset error", "paper identified", "paper deviation", "perigon identified",
               "perigon std", "perigon deviation", "note"]
    rows = []
    for r in rep.table1():
        u = r["unit"]
        note = "" if r["why_not"] is None else "not identifiable: " + r["why_not"]
        rows.append([r["name"], u, _fmt(r["preset"], u), _fmt(r["paper_identified"], u), _fmt(r["paper_deviation"], u),
                     _fmt(r["perigon_identified"], u), _fmt(r["perigon_std"], u), _fmt(r["perigon_deviation"], u), note])
    return headers, rows


def table_b(rep: Reproduction) -> tuple[list[str], list[list]]:
    c = rep.compensation()
    headers = ["", "perigon mean (mm)", "perigon max (mm)", "paper mean (mm)", "paper max (mm)"]
    rows = [["before calibration", c["perigon"]["before"]["mean_mm"], c["perigon"]["before"]["max_mm"],
             c["paper"]["before"]["mean_mm"], c["paper"]["before"]["max_mm"]],
            ["after calibration (pec)", c["perigon"]["after"]["mean_mm"], c["perigon"]["after"]["max_mm"],
             c["paper"]["after"]["mean_mm"], c["paper"]["after"]["max_mm"]]]
    for label, key in (("reduction of the mean (%)", "mean_mm"), ("reduction of the max (%)", "max_mm")):
        ours = 100 * (1 - c["perigon"]["after"][key] / c["perigon"]["before"][key])
        theirs = 100 * (1 - c["paper"]["after"][key] / c["paper"]["before"][key])
        rows.append([label, f"{ours:.1f}", "", f"{theirs:.1f}", ""])
    return headers, rows


def table_c(rep: Reproduction) -> tuple[list[str], list[list]]:
    headers = ["", "perigon mean (mm)", "perigon max (mm)", "paper mean (mm)", "paper max (mm)"]
    rows = []
    for r in rep.table6():
        label = r["row"] + ("" if r.get("converged", True) else " (did not converge)")
        rows.append([label, r["perigon_mean_mm"], r["perigon_max_mm"],
                     "-" if r["paper_mean_mm"] is None else r["paper_mean_mm"],
                     "-" if r["paper_max_mm"] is None else r["paper_max_mm"]])
    return headers, rows


def fig_table1(rep: Reproduction) -> bytes:
    """Preset, paper-identified and perigon-identified errors per parameter (like the paper's Table 1)."""
    plt = figures.pyplot()
    rows = rep.table1()
    fig, axes = plt.subplots(2, 1, figsize=(9.0, 6.0))
    for ax, unit in zip(axes, ("mm", "deg")):
        sel = [r for r in rows if r["unit"] == unit]
        x = np.arange(len(sel))
        ax.bar(x - 0.27, [r["preset"] for r in sel], 0.27, color="#bbbbbb", label="preset (true) error")
        ax.bar(x, [np.nan if r["paper_identified"] is None else r["paper_identified"] for r in sel], 0.27,
               color="#9467bd", label="paper identified")
        ours = [np.nan if r["perigon_identified"] is None else r["perigon_identified"] for r in sel]
        err = [0.0 if r["perigon_std"] is None else r["perigon_std"] for r in sel]
        ax.bar(x + 0.27, ours, 0.27, yerr=err, capsize=2, color="#1f77b4", label="perigon pec identified (+-1 std)")
        for i, r in enumerate(sel):
            if r["perigon_identified"] is None:
                ax.text(x[i] + 0.27, 0, "x", ha="center", va="bottom", fontsize=8, color="#1f77b4")
        ax.set_xticks(x)
        ax.set_xticklabels([r["name"] for r in sel], fontsize=8)
        ax.set_ylabel(f"error ({unit})")
        ax.axhline(0, color="k", lw=0.5)
    axes[0].legend(fontsize=7)
    axes[0].set_title("Table 1: preset and identified parameter errors (x: not identifiable, at its prior: nominal)",
                      fontsize=10)
    fig.tight_layout()
    return figures.png(fig)


def text(rep: Reproduction) -> str:
    """The three experiments as printed tables (for the terminal)."""
    from ..textable import format_table

    out = ["A. Parameter identification (paper Table 1), perigon pec on the simulated ER3B-C30"]
    h, r = table_a(rep)
    # the notes are whole sentences: printed in full under the table (a column would cut them)
    out.append(format_table(h[:-1] + ["note"], [row[:-1] + [f"({i})" if row[-1] else ""]
                                                 for i, row in enumerate(r, start=1)]))
    out += [f"  ({i}) {row[0]}: {row[-1]}" for i, row in enumerate(r, start=1) if row[-1]]
    out.append("")
    out.append("B. Calibration compensation, 50 validation points (paper IV-B)")
    h, r = table_b(rep)
    out.append(format_table(h, r))
    out.append("")
    out.append("C. Comparison of calibration methods (paper Table 6), 50 validation points")
    h, r = table_c(rep)
    out.append(format_table(h, r))
    out.append("")
    out.append("Why perigon's numbers differ from the paper's:")
    out += [f"  - {w}" for w in WHY_DIFFERENT]
    return "\n".join(out)


def build(rep: Reproduction) -> dict[str, bytes | str]:
    demo = rep.demo
    figs = {
        "fig5-parameters.png": fig_table1(rep),
        "fig6-compensation.png": figures.point_errors({"pec": demo.results["pec"]}),
        "fig7-comparison.png": figures.comparison_bars(
            [demo.results[m].row() for m in ("radius", "pec")], paper=PAPER_TABLE6,
            title="Table 6 / Fig. 7: geometric radius constraint vs PEC (diamonds: the paper's values)"),
    }
    ha, ra = table_a(rep)
    hb, rb = table_b(rep)
    hc, rc = table_c(rep)
    pp = demo.results["pec-paper"].calibration
    sections = [
        "<p>The paper's section IV, reproduced in simulation by <code>perigon reproduce</code>: the ER3B-C30 with "
        "the preset errors of Table 1 plays the real robot; the validation points are simulated Leica AT960 "
        "measurements. The paper's numbers stand beside perigon's. Where they differ, the reasons are below.</p>",
        "<h2>A. Parameter identification (Table 1)</h2>", table_html(ha, ra, floatfmt="{:.4f}"),
        img_html(figs["fig5-parameters.png"], "Preset errors, the paper's identified errors and perigon's (pec), "
                 "per parameter"),
        "<h2>B. Calibration compensation (50 points)</h2>", table_html(hb, rb),
        img_html(figs["fig6-compensation.png"], "Per-point registered position error before and after the pec "
                 "calibration (like the paper's Fig. 6)"),
        "<h2>C. Comparison of methods (Table 6)</h2>", table_html(hc, rc),
        f"<p class=\"note\">The pec-paper row solves the printed eqs. (10)-(11) with eqs. (13)-(14): "
        f"{html.escape(pp.solution.message)}. {html.escape(' '.join(pp.report()['notes']))}</p>",
        img_html(figs["fig7-comparison.png"], "Mean and max registered error before and after each method, with "
                 "the paper's values (like the paper's Fig. 7)"),
        "<h2>Why the numbers differ</h2><ul>" + "".join(f"<li>{html.escape(w)}</li>" for w in WHY_DIFFERENT) + "</ul>",
        settings_html(demo),
    ]
    files: dict[str, bytes | str] = dict(figs)
    files["table1.csv"] = _csv([h.replace(" ", "_") for h in ha], ra)
    files["compensation.csv"] = _csv(["row"] + [h.replace(" ", "_") for h in hb[1:]], rb)
    files["table6.csv"] = _csv(["row"] + [h.replace(" ", "_") for h in hc[1:]], rc)
    files["reproduce.html"] = page("perigon reproduce: the paper's experiments in simulation", sections)
    return files

