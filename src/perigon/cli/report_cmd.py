"""`perigon report`: the self-contained HTML report of any calibrated model."""
from __future__ import annotations

import click

from ._links import urdf_link_options

from ._trackeropts import reader_kwargs, tracker_data_options

HELP = """Write DIR/report.html for a calibrated MODEL (any method): a summary a manager can read, the
parameter table (nominal, calibrated, delta, posterior std, what determines each), the
identification residuals, errors before and after (sorted), an error map over the workspace,
ISO 9283 figures where the data allow, and the provenance (perigon version, date, every input
file with its sha256). With --tracker, held-out laser-tracker points are evaluated in three
frames (absolute, after base fit, after base and TCP fit) and lead the summary. The figures
are also written as PNG files, the tables as CSV."""


@click.command(help=HELP)
@click.argument("model_path", metavar="MODEL.toml", type=click.Path(dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Report folder to write.")
@click.option("--tracker", "tracker_path", default=None, type=click.Path(dir_okay=False),
              help="Held-out tracker points: perigon's tracker.csv, or any tracker export with joint columns or "
                   "a point-name column joined to --joints (see docs/data-formats.md).")
@tracker_data_options
@click.option("--iso9283", "iso_path", default=None, type=click.Path(dir_okay=False),
              help="Measured ISO 9283 poses (see perigon iso9283 evaluate) to evaluate with the model.")
@click.option("--nominal", default=None, help="Nominal robot (default: the one recorded in MODEL's [calibration]).")
@click.option("--tool", "tool", default=None,
              help="Offset X,Y,Z (mm, flange frame) of the point the tracker measures, for the nominal model "
                   "[default 0,0,0]; the calibrated model uses its own estimate where it has one.")
@click.option("--force", is_flag=True, help="Write into --out even if it holds files and is not a report folder "
                                            "(files of the report's names are replaced, others kept).")
@urdf_link_options
def report(model_path, out, tracker_path, joints, length_unit, angle_unit, joint_columns, exclude, iso_path,
           nominal, tool, force) -> None:
    from ..errors import InputError
    from ._common import parse_floats

    if tracker_path is None and (joints or length_unit or angle_unit or joint_columns or exclude):
        raise InputError("--joints, --length-unit, --angle-unit, --joint-columns and --exclude describe --tracker: "
                         "give --tracker")
    tool_mm = tuple(parse_floats(tool, "--tool", 3)) if tool else None
    path = write_report(model_path, out, tracker_path=tracker_path, joints=joints, tool_mm=tool_mm,
                        iso_path=iso_path, nominal_spec=nominal, force=force,
                        reader=reader_kwargs(length_unit, angle_unit, joint_columns, exclude))
    click.echo(f"wrote {path}")


def write_report(model_path, out, **kw) -> str:
    """`perigon.report.calibration.write` (kept here for the calibrate command)."""
    from ..report.calibration import write

    return write(model_path, out, **kw)
