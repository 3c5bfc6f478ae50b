"""`perigon export`: a (calibrated) robot model as URDF, JSON or a DH table."""
from __future__ import annotations

import click

from ._links import urdf_link_options

FORMAT_HELP = {
    "urdf": "URDF chain base_link -> link1..linkN -> flange (metres and radians, as URDF requires)",
    "json": "JSON: name, convention, units, joints (mm, deg), calibration table",
    "dh-table": "CSV joint,a_mm,alpha_deg,d_mm,theta_deg,beta_deg,min_deg,max_deg",
}


@click.command(help="Export MODEL (robot or calibrated-model TOML, or a built-in name) for other "
                    "tools. Formats: "
                    + "; ".join(f"{k}: {v}" for k, v in FORMAT_HELP.items())
                    + ". Zero joint angles mean q = 0 in perigon in every format "
                    "(theta offsets are part of the table, or folded into the URDF joint origins).")
@click.argument("model_path", metavar="MODEL")
@click.option("--format", "fmt", required=True, type=click.Choice(list(FORMAT_HELP)),
              help="Output format.")
@click.option("--out", "out", type=click.Path(dir_okay=False),
              help="Write to this file (atomically) instead of standard output.")
@click.option("--force", is_flag=True, help="Replace --out even if it is not a file perigon export wrote in this "
                                            "format (never the model itself).")
@urdf_link_options
def export(model_path: str, fmt: str, out: str | None, force: bool) -> None:
    from ..export import CONVENTION_FORMULAS, export as export_text, not_exported
    from ..fileio import atomic_write_text
    from ..model import load_robot
    from ..preflight import claim_output_file

    model = load_robot(model_path, allow_prismatic=True)
    if out is not None:
        claim_output_file(out, fmt, inputs=[model_path], force=force)
    text = export_text(model, fmt)
    if fmt == "dh-table" and model.convention in CONVENTION_FORMULAS:
        # a bare table does not say which convention its rows follow; the reader must know
        click.echo(f"perigon: note: rows follow the {model.convention} convention: "
                   f"{CONVENTION_FORMULAS[model.convention]}", err=True)
    for note in not_exported(model, fmt):
        click.echo(f"perigon: note: {note}", err=True)
    if out is None:
        click.echo(text, nl=False)
    else:
        atomic_write_text(out, text)
        click.echo(f"wrote {out} ({fmt}, {model.name}, {model.n_joints} joints)")
