"""`perigon reproduce`: the paper's section IV in simulation, with the paper's numbers beside ours."""
from __future__ import annotations

import click


@click.command(help="Reproduce the paper's section IV in simulation: A. parameter identification (Table 1), "
                    "B. compensation at 50 points, C. radius constraint vs PEC (Table 6) plus the printed "
                    "equations; paper and perigon side by side. Writes DIR/reproduce.html, figures and CSV tables.")
@click.option("--out", "out", default="perigon-reproduce", show_default=True, type=click.Path(file_okay=False),
              help="Output folder.")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
@click.option("--force", is_flag=True, help="Write into --out even if it holds files and is not a reproduce "
                                            "report folder (files of the report's names are replaced, others kept).")
def reproduce(out, seed, force) -> None:
    from ..experiments import run_reproduce
    from ..preflight import check_output_folder, claim_output_folder
    from ..report import write_report_folder
    from ._common import stage_logger
    from ..report.reproduce import build, text

    claim_output_folder(out, "reproduce", None, force=force)
    say = stage_logger()

    rep = run_reproduce(seed=seed, progress=say)
    say("writing the report")
    files = build(rep)
    check_output_folder(out, "reproduce", files, force=force)
    write_report_folder(out, files)
    sim = rep.demo.simulation
    n = sim.world.noise
    click.echo(f"perigon reproduce: {sim.nominal.name} with the paper's Table 1 errors, seed {seed}, "
               f"{sim.measurements.set_ids().size} sets, {len(sim.tracker)} validation points; rig R = "
               f"{rep.demo.rig.radius_mm:g} mm (not given in the paper); joint noise "
               f"{n.joint_rad:.3g} rad, PSD noise {n.psd_mm * 1e3:.3g} um, AT960 tracker noise; errors registered")
    click.echo("")
    click.echo(text(rep))
    click.echo(f"\nreport: {out}/reproduce.html")
