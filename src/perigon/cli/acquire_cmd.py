"""`perigon acquire`: run the acquisition procedure on a rig (simulated, replayed or real)."""
from __future__ import annotations

import click

from ._links import urdf_link_options


@click.command(help="Run the PEC acquisition procedure (paper section III) on the devices of DEVICES.toml "
                    "(real drivers, the simulated world or a replayed session log) and append each recorded "
                    "pose to DIR/measurements.csv as it is taken. With --resume, continue an interrupted "
                    "session after its last complete station (a station cut between its poses is acquired "
                    "again from pose 1). Exit 1 when a device fails (every earlier row stays on disk), 2 for bad "
                    "input (then nothing is written). A second acquire into the same folder is refused.")
@click.option("--rig", "rig_path", required=True, type=click.Path(dir_okay=False),
              help="Rig TOML (the rig as you know it; names the robot).")
@click.option("--plan", "plan_path", required=True, type=click.Path(dir_okay=False), help="Pose plan TOML.")
@click.option("--devices", "devices_path", required=True, type=click.Path(dir_okay=False),
              help="Devices TOML: backend and how to reach robot, table, psd1, psd2.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="Output folder (measurements.csv, rig.toml, plan.toml, session.jsonl).")
@click.option("--resume", is_flag=True, help="Continue the session in --out after its last complete station.")
@click.option("--quiet", is_flag=True, help="No progress lines on stderr.")
@urdf_link_options
def acquire(rig_path, plan_path, devices_path, out, resume, quiet) -> None:
    import sys

    from ..acquisition import acquire_folder
    from ..errors import AcquisitionError

    def progress(pose, done: int, total: int) -> None:
        if quiet:
            return
        s = pose.step
        r_um = float((pose.uv ** 2).sum() ** 0.5) * 1e3
        click.echo(f"[{done}/{total}] set {s.set_id}, station {s.station}, pose {s.pose}: centred to "
                   f"{r_um:.2f} um in {pose.moves} move{'s' if pose.moves != 1 else ''}", err=True)

    def change_placement(p: int) -> None:
        if not sys.stdin.isatty():
            raise AcquisitionError(f"the next set needs the rotary table at placement {p + 1}: run interactively "
                                   f"to be asked, or acquire one placement per plan")
        click.confirm(f"Put the rotary table at placement {p + 1} of the rig file, then continue?", abort=True,
                      err=True)

    result = acquire_folder(rig_path, plan_path, devices_path, out, resume=resume, progress=progress,
                            change_placement=change_placement)
    for note in result.notes:
        click.echo(f"perigon: note: {note}", err=True)
    what = f"resumed after {result.resumed_at} poses; " if result.resumed_at else ""
    click.echo(f"acquired {result.recorded} poses ({what}{result.on_disk} of {result.total} in "
               f"{result.out}/measurements.csv)")
