"""`perigon plan`: choose poses (and table placements) that make the PSD rig see the most."""
from __future__ import annotations

import click

from ._links import urdf_link_options


@click.command(help="Plan a PEC acquisition: beam tilts, rolls about the beam, stand-offs, wrist configurations "
                    "and up to --placements table placements in the reachable workspace, chosen greedily to "
                    "maximise an index of the information the full-rig estimator (calibrate --method combined) "
                    "draws from them. The default index I is the inverse of the predicted RMS position error "
                    "after calibration with the base frame and the TCP fitted (mm, at configurations spread over "
                    "the workspace, with the calibration's default prior). Prints the index for the plan and for "
                    "the paper's plan; progress on stderr.")
@click.option("--robot", required=True, help="Nominal robot (built-in name, robot TOML, or a URDF with --tip-link).")
@click.option("--rig", "rig_path", required=True, type=click.Path(dir_okay=False), help="Rig TOML (its first placement is a candidate).")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="Plan TOML to write.")
@click.option("--sets", type=click.IntRange(1, 500), default=10, show_default=True, help="Number of sets.")
@click.option("--placements", type=click.IntRange(1, 10), default=3, show_default=True,
              help="Most table placements to use.")
@click.option("--max-tilt-deg", type=click.FloatRange(0, 45), default=45.0, show_default=True,
              help="Largest beam tilt from vertical incidence, degrees.")
@click.option("--index", "index", type=click.Choice(["O1", "O5", "I"]), default="I", show_default=True,
              help="I: inverse predicted position error after base and TCP fit, 1/mm (I-optimal, with the prior); "
                   "O1: geometric mean of singular values (D-optimal); O5: noise amplification index.")
@click.option("--candidates", type=click.IntRange(20, 20000), default=400, show_default=True,
              help="Random candidate sets to choose from.")
@click.option("--fix-laser", is_flag=True, help="Plan for a known laser mounting (default: mounting estimated too).")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
@click.option("--force", is_flag=True, help="Replace --out even if it is not a plan perigon wrote (never one of "
                                            "the inputs).")
@urdf_link_options
def plan(robot, rig_path, out, sets, placements, max_tilt_deg, index, candidates, fix_laser, seed, force) -> None:
    import math

    from ..errors import InputError
    from ..identify import resolve_prior
    from ..model import load_robot
    from ..planning import plan_poses
    from ..preflight import check_rig_robot, claim_output_file
    from ..rig import load_rig
    from ._common import format_table, stage_logger

    nominal = load_robot(robot)
    rig = load_rig(rig_path)
    check_rig_robot(rig, rig_path, robot, nominal)
    claim_output_file(out, "plan", inputs=[rig_path, robot], force=force)
    say = stage_logger()
    try:
        res = plan_poses(nominal, rig, n_sets=sets, max_placements=placements, max_tilt_deg=max_tilt_deg,
                         index=index, candidates=candidates, seed=seed, laser_free=not fix_laser,
                         prior=resolve_prior("default", nominal), progress=say)
    except ValueError as exc:
        raise InputError(f"cannot plan: {exc}") from None
    res.plan.save(out, comment=f"made by perigon plan --robot {robot} --rig {rig_path} --sets {sets} "
                               f"--placements {placements} --max-tilt-deg {max_tilt_deg:g} --index {index} --seed {seed}")
    n = len(res.columns)
    pred = index == "I"
    rows = [["this plan", res.value, f"{res.seen}/{n}", len(res.plan.sets), res.placements_used,
             max(math.degrees(t.tilt) for s in res.plan.sets for t in s.targets)]
            + ([res.predicted_mm] if pred else [])]
    if res.paper_value is not None:
        rows.append(["paper's plan (vertical beams, one placement)", res.paper_value, f"{res.paper_seen}/{n}", sets, 1,
                     0.0] + ([res.paper_predicted_mm] if pred else []))
    headers = ["plan", index + (" (1/mm)" if pred else ""), "directions seen", "sets", "placements", "max tilt (deg)"]
    if pred:
        headers.append("predicted error after base+TCP fit (mm)")
        click.echo(f"index I over {n} robot parameters: the inverse of the predicted RMS position error after "
                   "calibration with the base frame and the TCP fitted (with the default prior); larger is better")
    else:
        click.echo(f"observability index {index} over {n} robot parameters ({', '.join(res.columns)}); nuisance "
                   "unknowns marginalised; larger is better")
    click.echo(format_table(headers, rows, floatfmt="{:.4g}"))
    if res.paper_value is None:
        click.echo(f"comparison unavailable: {res.paper_note}")
    if pred and res.predicted_interval_mm is not None:
        lo, hi = res.predicted_interval_mm
        line = f"one robot's model error after base+TCP fit, 90 % interval (mm): this plan {lo:.4f} to {hi:.4f}"
        if res.paper_predicted_interval_mm is not None:
            plo, phi = res.paper_predicted_interval_mm
            line += f"; paper's plan {plo:.4f} to {phi:.4f}"
        click.echo(line)
    click.echo("directions seen: robot-parameter directions whose signal exceeds the noise (singular value > 1)")
    for k, p in enumerate(res.plan.placements):
        click.echo(f"placement {k + 1}: table centre ({', '.join(f'{v:.1f}' for v in p.center)}) mm, axis "
                   f"({', '.join(f'{v:g}' for v in p.axis)})")
    click.echo(f"wrote {out}; acquire it with: perigon simulate --plan {out} --rig {rig_path} --out DIR")
