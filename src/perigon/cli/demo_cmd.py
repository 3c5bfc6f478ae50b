"""`perigon demo`: the main job. Simulate, calibrate with several methods, validate, report."""
from __future__ import annotations

import click


@click.command(help="Simulate the default PEC calibration of the ER3B-C30 (paper Table 1 errors, default rig, "
                    "the paper's plan of 10 sets, 50 tracker points), calibrate it with pec, radius, tracker and "
                    "combined, and combined again on the 10-set session perigon plan makes (combined-planned); "
                    "validate each on held-out tracker points after a base-frame fit and after a base-frame and "
                    "TCP fit, print one table (mm) and write DIR/report.html.")
@click.option("--out", "out", default="perigon-demo", show_default=True, type=click.Path(file_okay=False),
              help="Output folder for report.html, figures (PNG) and tables (CSV).")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
@click.option("--json", "as_json", is_flag=True, help="Print the table as JSON instead.")
@click.option("--force", is_flag=True, help="Write into --out even if it holds files and is not a demo report "
                                            "folder (files of the report's names are replaced, others kept).")
def demo(out, seed, as_json, force) -> None:
    import sys
    import time

    from ..experiments import demo_rows_text, run_demo
    from ..report import write_report_folder
    from ..preflight import check_output_folder, claim_output_folder
    from ..report.demo import build
    from ._common import echo_json, format_table, stage_logger

    claim_output_folder(out, "demo", None, force=force)
    say = stage_logger()
    t0 = time.perf_counter()

    result = run_demo(seed=seed, progress=say)
    say("writing the report")
    files = build(result)
    check_output_folder(out, "demo", files, force=force)
    write_report_folder(out, files)
    if as_json:
        echo_json(result.as_json())
    else:
        headers, rows = demo_rows_text(result)
        click.echo(f"perigon demo: {result.simulation.nominal.name}, paper Table 1 errors, seed {seed}; mean position "
                   "error at 50 held-out tracker points. before/after: after fitting the base frame and the TCP, "
                   "the figure to read (what a robot with a taught tool achieves); base fit: the base frame only. "
                   "The paper reports 0.953 -> 0.211 mm.")
        click.echo(format_table(headers, rows))
        click.echo("floors (from the truth): noise = the true robot; beam = the truth with theta1, d1, d6, theta6 at "
                   "nominal (what no beam sees); mounting = also a6, alpha6 (what a beam cannot tell from the "
                   "laser's mounting). After the base and TCP fit all three are the noise floor.")
        click.echo(f"report: {out}/report.html")
    say(f"done in {time.perf_counter() - t0:.1f} s")
    sys.stderr.flush()
