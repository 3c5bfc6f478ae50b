"""Flags shared by the commands that read laser-tracker data in the user's own layout
(`perigon.trackerdata`): a joint log joined by point name, units, joint column names, exclusions."""
from __future__ import annotations

import click

UNIT_HELP_L = "Unit of the measured positions where the header does not say it: mm or m [default: mm]."
UNIT_HELP_A = "Unit of the joint angles where the header does not say it: deg or rad [default: deg]."


def tracker_data_options(f):
    """Add --joints, --length-unit, --angle-unit, --joint-columns and --exclude to a command."""
    opts = [
        click.option("--joints", "joints", default=None, type=click.Path(dir_okay=False),
                     help="Joint log joined by point name to the tracker file (which then needs only a point-name "
                          "column and X, Y, Z, any case): columns point (or name, id, ...) and q1..q6 (or "
                          "--joint-columns)."),
        click.option("--length-unit", "length_unit", type=click.Choice(["mm", "m"]), default=None, help=UNIT_HELP_L),
        click.option("--angle-unit", "angle_unit", type=click.Choice(["deg", "rad"]), default=None, help=UNIT_HELP_A),
        click.option("--joint-columns", "joint_columns", default=None,
                     help="Names of the joint columns in joint order, comma-separated (e.g. S,L,U,R,B,T) where they "
                          "are not q1..q6."),
        click.option("--exclude", "exclude", default=None,
                     help="Point names to leave out, comma-separated (e.g. an outlier the calibration names)."),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def reader_kwargs(length_unit, angle_unit, joint_columns, exclude) -> dict:
    return {"length_unit": length_unit, "angle_unit": angle_unit, "joint_columns": joint_columns, "exclude": exclude}


def any_given(joints, length_unit, angle_unit, joint_columns, exclude) -> bool:
    return any(v is not None for v in (joints, length_unit, angle_unit, joint_columns, exclude))
