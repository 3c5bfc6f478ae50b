"""`perigon compensate`: joint angles and target-filtered poses for targets, from a calibrated model."""
from __future__ import annotations

import click

from ._links import urdf_link_options

HELP = """Compensate TARGETS with the calibrated MODEL (TOML).

TARGETS is a CSV with header x,y,z,roll,pitch,yaw: the wanted flange position x, y, z in mm and
orientation roll, pitch, yaw in degrees, fixed-axis XYZ: R = Rz(yaw) Ry(pitch) Rx(roll) (turn by
roll about the base x axis, then pitch about base y, then yaw about base z; the URDF convention).

For each target, OUT gets the joint angles q1..qN (degrees) that reach it with the calibrated
model, and cmd_x, cmd_y, cmd_z (mm), cmd_roll, cmd_pitch, cmd_yaw (degrees, same convention):
the pose to command to a controller that knows only the nominal model (target filtering: the
nominal model's flange pose at those joint angles). Columns:

\b
  row,x,y,z,roll,pitch,yaw,q1..qN,cmd_x,cmd_y,cmd_z,cmd_roll,cmd_pitch,cmd_yaw,status

status is ok, near_singular (reached, but close to a singularity) or unreachable (q and cmd
left empty). The row column numbers the targets from 1; messages on stderr name a target by its row
in TARGETS, counting the header as row 1 (as every perigon message does).

Exit status 0 when every target is reached (near_singular rows are warned about on stderr),
1 when some are unreachable (each named on stderr; the file is still written), 2 on bad input.
"""


@click.command(help=HELP)
@click.argument("model_path", metavar="MODEL")
@click.argument("targets_path", metavar="TARGETS")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False),
              help="Output CSV (written atomically; never one of the inputs).")
@click.option("--nominal", "nominal_spec", metavar="ROBOT",
              help="The nominal robot the controller knows (built-in name or robot TOML). "
                   "Default: the model's [calibration].nominal.")
@click.option("--seed-joints", "seed_joints", default=None,
              help="Joint angles Q1,...,QN (deg) near the inverse-kinematics branch you want: every target gets "
                   "the solution closest to them [default: the one closest to the zero posture].")
@click.option("--configuration", "configuration", default=None,
              help="Sign conditions on joints that every solution must meet, e.g. q3>0,q5<0 (the elbow and wrist "
                   "branch of many 6-axis arms); a target with no such solution is unreachable.")
@click.option("--force", is_flag=True, help="Replace --out even if it is not a table perigon compensate wrote "
                                            "(never one of the inputs).")
@urdf_link_options
def compensate(model_path: str, targets_path: str, out: str, nominal_spec: str | None, seed_joints: str | None,
               configuration: str | None, force: bool) -> None:
    import numpy as np

    from ..compensate import compensate as run, format_result_csv, nominal_for, read_targets_with_rows
    from ..errors import SolverError
    from ..fileio import atomic_write_text
    from ..model import load_robot
    from ..poses import pose_from_xyzrpy
    from ..preflight import claim_output_file

    model = load_robot(model_path)
    nominal = nominal_for(model, model_path, nominal_spec)
    rows, lines = read_targets_with_rows(targets_path)
    claim_output_file(out, "compensation", inputs=[model_path, targets_path, nominal_spec], force=force)
    from ..compensate import parse_configuration
    from ._common import parse_floats

    seed_q = np.radians(parse_floats(seed_joints, "--seed-joints", model.n_joints)) if seed_joints else None
    config = parse_configuration(configuration, model.n_joints)
    targets = pose_from_xyzrpy(np.column_stack((rows[:, :3], np.radians(rows[:, 3:]))))
    result = run(model, nominal, targets, seed_q=seed_q, configuration=config)
    atomic_write_text(out, format_result_csv(rows, result))

    for i, status in enumerate(result.status):
        if status == "unreachable":
            at_singularity = result.singular is not None and bool(result.singular[i])
            why = (" (the best attempt ends at a singular configuration: the target is on or beyond the edge of "
                   "the workspace, or a singularity stops the solver)" if at_singularity else "")
            click.echo(f"perigon: {targets_path}, row {lines[i]}: unreachable with the calibrated model "
                       f"within the joint limits{why} (best attempt misses by "
                       f"{result.position_error_mm[i]:.3g} mm, "
                       f"{np.degrees(result.rotation_error_rad[i]):.3g} deg)", err=True)
        elif status == "near_singular":
            click.echo(f"perigon: warning: {targets_path}, row {lines[i]}: reached, but near a "
                       "singularity (joint angles ill-conditioned)", err=True)
    counts = {s: int(np.sum(result.status == s)) for s in ("ok", "near_singular", "unreachable")}
    branch = ("the solution nearest --seed-joints" if seed_joints else "the solution nearest the zero posture")
    if configuration:
        branch += f" among those with {configuration}"
    branch += "" if seed_joints or configuration else " (--seed-joints or --configuration choose another)"
    click.echo(f"wrote {out}: {len(rows)} targets, {counts['ok']} ok, "
               f"{counts['near_singular']} near_singular, {counts['unreachable']} unreachable "
               f"(calibrated {model.name}, nominal {nominal.name}); inverse kinematics branch: {branch}")
    if counts["unreachable"]:
        rows_bad = [str(lines[i]) for i, s in enumerate(result.status) if s == "unreachable"]
        raise SolverError(f"{counts['unreachable']} of {len(rows)} targets unreachable (rows "
                          f"{', '.join(rows_bad)}); {out} lists them with status unreachable")
