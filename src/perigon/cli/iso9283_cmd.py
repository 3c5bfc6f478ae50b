"""`perigon iso9283`: the ISO 9283 test poses for a robot, and the figures from measured poses."""
from __future__ import annotations

import click

from ._links import urdf_link_options

from ._trackeropts import UNIT_HELP_A, UNIT_HELP_L


@click.group(help="ISO 9283 from measurements: `poses` writes the five test poses of a test cube (Cartesian targets "
                  "and joint angles, for the controller); `evaluate` computes pose accuracy AP, pose repeatability "
                  "RP, distance accuracy AD and distance repeatability RD (position parts, mm) from the measured, "
                  "repeated poses.")
def iso9283() -> None:
    """ISO 9283 test poses and figures."""


@iso9283.command(help="Write the five ISO 9283 test poses P1..P5 of a test cube to POSES.csv: P1 at the cube's "
                      "centre, P2..P5 on a diagonal plane at 10 % of the diagonal length from its corners, all with "
                      "one orientation; columns pose, x_cmd, y_cmd, z_cmd (mm, base frame), roll, pitch, yaw (deg, "
                      "R = Rz(yaw) Ry(pitch) Rx(roll)), q1..qN (deg, the joint angles that reach each pose with "
                      "ROBOT: a calibrated model gives compensated joints), order (its place in the measuring cycle "
                      "P1, P5, P4, P3, P2; ISO 9283 asks for 30 cycles, each pose approached from the same side).")
@click.option("--robot", required=True, help="Robot (built-in name, robot TOML or calibrated model).")
@click.option("--cube-center", "cube_center", required=True, help="Centre X,Y,Z of the test cube, mm, base frame.")
@click.option("--cube-side", "cube_side", required=True, type=click.FloatRange(min=1.0), help="Side of the cube, mm.")
@click.option("--rpy", "rpy", default="180,0,0", show_default=True,
              help="Orientation of every pose: roll,pitch,yaw in deg (180,0,0: the tool pointing down).")
@click.option("--seed-joints", "seed_joints", default=None,
              help="Joint angles (deg, comma-separated) to start the inverse kinematics from: the configuration "
                   "(branch) the five poses are solved in [default: the one perigon compensate chooses].")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="POSES.csv to write.")
@click.option("--force", is_flag=True, help="Replace --out even if it is not a pose table perigon wrote.")
@urdf_link_options
def poses(robot, cube_center, cube_side, rpy, seed_joints, out, force) -> None:
    import numpy as np

    from ..errors import InputError
    from ..fileio import atomic_write_text
    from ..iso9283 import POINT_NAMES, cube_poses, poses_csv
    from ..model import load_robot
    from ..preflight import claim_output_file
    from ._common import parse_floats

    model = load_robot(robot)
    center = parse_floats(cube_center, "--cube-center", 3)
    angles = parse_floats(rpy, "--rpy", 3)
    seed = None
    if seed_joints:
        seed = np.radians(parse_floats(seed_joints, "--seed-joints", model.n_joints))
        if not model.within_limits(seed[None])[0]:
            raise InputError("--seed-joints: beyond the robot's joint limits")
    claim_output_file(out, "iso9283-poses", inputs=[robot], force=force)
    points, rpy_deg, q = cube_poses(model, center, cube_side, angles, seed)
    atomic_write_text(out, poses_csv(points, rpy_deg, q))
    click.echo(f"wrote {out}: {', '.join(POINT_NAMES)} of a {cube_side:g} mm cube centred at "
               f"({', '.join(f'{v:g}' for v in center)}) mm for {model.name}; measure them in the cycle P1, P5, P4, P3, "
               "P2 (30 cycles), then: perigon iso9283 evaluate MEASURED.csv")


@iso9283.command(help="Compute AP and RP per pose and AD, RD between two poses (default P2 and P4) from MEASURED.csv: "
                      "one row per approach, columns (any case) pose, optional cycle, x, y, z (the attained position, "
                      "tracker frame), and the commanded position as x_cmd, y_cmd, z_cmd (mm, base frame: the columns "
                      "of perigon iso9283 poses) or joint columns q1..qN with --model. AP = distance from the "
                      "commanded position to the barycentre of the attained ones; RP = l̄ + 3 S_l (l_j: distance of "
                      "each attained position from the barycentre); AD = D̄ - D_c (mean attained distance between the "
                      "two poses less the commanded one); RD = 3 S_D.")
@click.argument("measured", metavar="MEASURED.csv", type=click.Path(dir_okay=False))
@click.option("--model", "model_path", default=None, type=click.Path(dir_okay=False),
              help="The model whose position for each pose's recorded joints is the commanded one (when the file "
                   "has no x_cmd, y_cmd, z_cmd), and whose tracker frame --frame model uses.")
@click.option("--frame", type=click.Choice(["fit", "base", "model"]), default="fit", show_default=True,
              help="How the measured positions reach the base frame: fit (best-fit rigid transform of the "
                   "barycentres onto the commanded positions: AP without the base placement), base (they are "
                   "base-frame positions), model (the tracker frame the model's calibration estimated).")
@click.option("--tool", "tool", default=None, help="The measured point in the flange frame X,Y,Z (mm), for --model "
                                                   "[default: the model's reflector estimate, else 0,0,0].")
@click.option("--distance-pair", "pair", default=None, help="The two poses of AD and RD, e.g. P2,P4 [default P2,P4].")
@click.option("--length-unit", "length_unit", type=click.Choice(["mm", "m"]), default=None, help=UNIT_HELP_L)
@click.option("--angle-unit", "angle_unit", type=click.Choice(["deg", "rad"]), default=None, help=UNIT_HELP_A)
@click.option("--joint-columns", "joint_columns", default=None, help="Joint column names in joint order.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@urdf_link_options
def evaluate(measured, model_path, frame, tool, pair, length_unit, angle_unit, joint_columns, as_json) -> None:
    from ..errors import InputError
    from ..iso9283 import evaluate as run, read_measured, render_evaluation
    from ..model import load_robot
    from ._common import echo_json, parse_floats

    model = load_robot(model_path) if model_path else None
    n = model.n_joints if model is not None else 6
    data = read_measured(measured, n, length_unit=length_unit, angle_unit=angle_unit, joint_columns=joint_columns)
    pair_t = None
    if pair:
        parts = [p.strip() for p in pair.split(",") if p.strip()]
        if len(parts) != 2 or parts[0] == parts[1]:
            raise InputError("--distance-pair: give two different pose names, e.g. P2,P4")
        pair_t = (parts[0], parts[1])
    tool_mm = tuple(parse_floats(tool, "--tool", 3)) if tool else None
    nominal = None
    if model is not None and (model.calibration or {}).get("model_groups"):
        from ..calibrate import nominal_of

        nominal = nominal_of(model, source=model_path)
    doc = run(data, model=model, nominal=nominal, tool_mm=tool_mm, frame=frame, distance_pair=pair_t,
              model_source=model_path)
    if as_json:
        echo_json(doc)
    else:
        click.echo(render_evaluation(doc))
