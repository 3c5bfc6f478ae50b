"""`perigon report`: the self-contained HTML report of any calibrated model."""
from __future__ import annotations

import click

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


def write_report(model_path, out, *, tracker_path=None, joints=None, tool_mm=None, iso_path=None, nominal_spec=None,
                 force=False, reader=None, model=None, say=None) -> str:
    """Read everything, check the output, build and write the report folder; returns report.html's path.
    ``model``: the calibrated model if already in memory (``model_path`` is then its file)."""
    from pathlib import Path

    from ..calibrate import nominal_of
    from ..errors import InputError
    from ..model import load_robot
    from ..preflight import check_output_folder, claim_output_folder, check_same_robot
    from ..report import write_report_folder
    from ..report.calibration import build

    inputs = [model_path, tracker_path, joints, iso_path]
    claim_output_folder(out, "report", None, inputs=inputs, force=force)
    model = model if model is not None else load_robot(model_path)
    if not (model.calibration or {}).get("method"):
        raise InputError("not a calibrated model (no [calibration] table): perigon report needs the output of "
                         "perigon calibrate", path=str(model_path))
    base = load_robot(nominal_spec) if nominal_spec else nominal_of(model, source=model_path)
    if nominal_spec:
        check_same_robot(model, model_path, base, nominal_spec)
    data = None
    if tracker_path is not None:
        from ..measurements import check_limits
        from ..trackerdata import read_tracker_data

        data = read_tracker_data(tracker_path, model.n_joints, joints=joints, **(reader or {}))
        check_limits(data.points.q, base, data.joints_source or str(tracker_path),
                     data.joint_rows if data.joints_source else data.points.rows)
    iso_doc = None
    if iso_path is not None:
        from ..iso9283 import evaluate, read_measured

        iso_doc = evaluate(read_measured(iso_path, model.n_joints, **{k: v for k, v in (reader or {}).items()
                                                                      if k in ("length_unit", "angle_unit",
                                                                               "joint_columns")}),
                           model=model, nominal=base, model_source=str(model_path))
    if say:
        say("writing the report")
    files = build(model, base, model_path=str(model_path), tracker=data, tool_mm=tool_mm,
                  inputs=[p for p in (tracker_path, joints, iso_path) if p], iso_doc=iso_doc)
    check_output_folder(out, "report", files, inputs=inputs, force=force)
    write_report_folder(out, files)
    return str(Path(out) / "report.html")
