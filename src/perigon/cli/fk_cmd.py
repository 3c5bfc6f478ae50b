"""`perigon fk`: forward kinematics for one joint vector."""
from __future__ import annotations

import click

from ._links import urdf_link_options


@click.command(help="Flange pose of ROBOT (built-in name, robot TOML path or a URDF: the --tip-link frame) at joint angles --q "
                    "(degrees). Prints the 4x4 transform, translation in mm.")
@click.argument("robot")
@click.option("--q", "q_text", required=True,
              help="Joint angles in degrees (a URDF's prismatic joints: mm), comma-separated: Q1,Q2,...")
@click.option("--json", "as_json", is_flag=True, help='Print {"T": [[4x4]]} (translation in mm).')
@urdf_link_options
def fk(robot: str, q_text: str, as_json: bool) -> None:
    import numpy as np

    from ..errors import InputError
    from ..model import load_robot
    from ._common import echo_json, parse_floats

    model = load_robot(robot, allow_prismatic=True)
    q_deg = parse_floats(q_text, "--q", model.n_joints)
    # degrees for revolute joints; a prismatic joint (URDF) takes mm
    units = model.joint_units()
    q = np.array([v if u == "mm" else np.radians(v) for v, u in zip(q_deg, units)])
    with np.errstate(over="ignore", invalid="ignore"):
        t = model.fk(q[None, :])[0]
    if not np.isfinite(t).all():
        raise InputError("the flange pose overflows (link lengths too large for floating point)",
                         path=robot)
    t[np.abs(t) < 1e-12] = 0.0
    if as_json:
        echo_json({"T": t.tolist()})
        return
    unit = "deg" if "mm" not in units else "deg, mm for prismatic joints"
    click.echo(f"{model.name} flange pose at q = {', '.join(f'{v:g}' for v in q_deg)} {unit}")
    for row in t:
        click.echo("  " + "  ".join(f"{v:12.6f}" for v in row))
    x, y, z = t[:3, 3]
    click.echo(f"position (mm): x = {x:.6f}, y = {y:.6f}, z = {z:.6f}")
