"""`perigon simulate`: acquire a PEC data set from a simulated true world."""
from __future__ import annotations

import click

from ._links import urdf_link_options


OUTPUTS = ("measurements.csv", "tracker.csv", "tracker-calibration.csv", "rig.toml", "plan.toml", "nominal.toml",
           "truth.toml")


@click.command(help="Simulate a PEC calibration session (paper sections II-III) and write DIR/measurements.csv, "
                    "tracker.csv, tracker-calibration.csv, rig.toml, plan.toml, nominal.toml and truth.toml.")
@click.option("--robot", default="er3b-c30", show_default=True, help="Nominal robot: built-in name, robot TOML, or a URDF (ROBOT.urdf, with --tip-link when it has several leaves).")
@click.option("--errors", "errors", default="paper-table1", show_default=True,
              help="True robot: paper-table1 (paper Table 1 preset errors), random (every DH length +-0.3 mm, every "
                   "angle +-0.05 deg, uniform, drawn from --seed), none, or a robot TOML of true parameters.")
@click.option("--sets", type=click.IntRange(1, 10000), default=10, show_default=True,
              help="Number of sets (5 stations x 2 poses each).")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (same seed, same files).")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), help="Rig TOML (default: perigon's default rig, R = 100 mm).")
@click.option("--plan", "plan_path", type=click.Path(dir_okay=False), help="Pose plan TOML (default: the paper's procedure with --sets sets).")
@click.option("--tracker-points", type=click.IntRange(3, 100000), default=50, show_default=True,
              help="Laser-tracker validation points (and as many calibration points).")
@click.option("--joint-noise-deg", type=click.FloatRange(0, 1), default=None,
              help="Robot repeatability as joint noise sigma, degrees (default 0.000773 = 1.35e-5 rad, about 0.02 "
                   "mm at the ER3B-C30's flange); also written to rig.toml [noise].")
@click.option("--psd-noise-um", type=click.FloatRange(0, 1000), default=None,
              help="PSD reading noise sigma, um (default 0.375); also written to rig.toml [noise].")
@click.option("--indexing-error-deg", type=click.FloatRange(0, 10), default=None,
              help="Sigma of the table's systematic indexing interval errors, degrees (default 0.003).")
@click.option("--laser-offset-mm", default=None, help="True laser mounting offset OX,OY in mm (default 0,0).")
@click.option("--laser-tilt-deg", default=None, help="True laser mounting tilt TX,TY in degrees (default 0,0).")
@click.option("--laser-drift-deg-per-h", default=None, help="Laser pointing drift TX,TY in degrees per hour (default 0,0).")
@click.option("--tracker-tool", "tracker_tool", default=None,
              help="The tracker reflector's true offset X,Y,Z in the flange frame, mm (default 0,0,0); tracker files "
                   "give the reflector's centre.")
@click.option("--radius-error-um", type=float, default=0.0, show_default=True,
              help="True plate radius minus rig.toml's radius_mm, um (how well R is known).")
@click.option("--psd1-offset-mm", default=None, help="PSD1's true offset A,B from the table axis, mm, in the plate "
                                                     "frame (zero direction, axis x zero direction) (default 0,0).")
@click.option("--placement-error-mm", type=click.FloatRange(0, 100), default=0.0, show_default=True,
              help="Sigma of each table placement's true centre about rig.toml's, mm per axis.")
@click.option("--placement-tilt-deg", type=click.FloatRange(0, 5), default=0.0, show_default=True,
              help="Sigma of the tilt of each placement's true table axis, degrees.")
@click.option("--no-noise", is_flag=True, help="Switch every noise source off (errors stay).")
@click.option("--force", is_flag=True, help="Write into --out even if it holds files of the same names and is not a "
                                            "session folder perigon simulate wrote (never an input of this run).")
@urdf_link_options
def simulate(robot, errors, sets, seed, out, rig_path, plan_path, tracker_points, joint_noise_deg, psd_noise_um,
             indexing_error_deg, laser_offset_mm, laser_tilt_deg, laser_drift_deg_per_h, tracker_tool, radius_error_um,
             psd1_offset_mm, placement_error_mm, placement_tilt_deg, no_noise, force) -> None:
    import math
    from dataclasses import replace
    from pathlib import Path

    from ..model import builtin_names, load_robot
    from ..plan import load_plan
    from ..preflight import check_plan_robot, check_rig_robot, claim_output_folder
    from ..rig import default_rig, load_rig
    from ..sim.run import simulate as run, write_simulation
    from ..sim.world import NoiseSettings
    from ._common import Progress, parse_floats, parse_pair

    inputs = [p for p in (robot, errors, rig_path, plan_path) if p and Path(p).is_file()]
    nominal = load_robot(robot)
    rig = load_rig(rig_path) if rig_path else default_rig()
    if rig_path:
        check_rig_robot(rig, rig_path, robot, nominal)
    rig = replace(rig, robot=robot if robot in builtin_names() else "nominal.toml")
    plan = load_plan(plan_path, n_placements=len(rig.placements)) if plan_path else None
    if plan is not None:
        check_plan_robot(plan, plan_path, nominal)
    claim_output_folder(out, "simulation", OUTPUTS, inputs=inputs, force=force)
    noise = NoiseSettings.off() if no_noise else NoiseSettings()
    if joint_noise_deg is not None:
        noise = replace(noise, joint_rad=math.radians(joint_noise_deg))
        if joint_noise_deg > 0:
            rig = replace(rig, noise=replace(rig.noise, joint_sigma_rad=math.radians(joint_noise_deg)))
    if psd_noise_um is not None:
        noise = replace(noise, psd_mm=psd_noise_um * 1e-3)
        if psd_noise_um > 0:
            rig = replace(rig, noise=replace(rig.noise, psd_sigma_mm=psd_noise_um * 1e-3))
    if indexing_error_deg is not None:
        noise = replace(noise, indexing_sigma_rad=math.radians(indexing_error_deg))
    options = {"laser_offset_mm": parse_pair(laser_offset_mm, "--laser-offset-mm"),
               "laser_tilt_deg": parse_pair(laser_tilt_deg, "--laser-tilt-deg"),
               "laser_drift_deg_per_h": parse_pair(laser_drift_deg_per_h, "--laser-drift-deg-per-h"),
               "tracker_tool_mm": tuple(parse_floats(tracker_tool, "--tracker-tool", 3)) if tracker_tool else (0.0, 0.0, 0.0),
               "radius_error_mm": radius_error_um * 1e-3,
               "psd1_offset_mm": parse_pair(psd1_offset_mm, "--psd1-offset-mm"),
               "placement_error_mm": placement_error_mm, "placement_tilt_deg": placement_tilt_deg}
    n_sets = plan.n_sets if plan else sets
    sim = run(nominal, rig, errors=errors, sets=sets, seed=seed, tracker_points=tracker_points, plan=plan,
              noise=noise, world_options=options, progress=Progress("acquiring sets", always=n_sets >= 50))
    write_simulation(sim, out, extra={"nominal.toml": nominal})
    m = sim.measurements
    click.echo(f"simulated {m.set_ids().size} sets x 5 stations x 2 poses = {len(m)} poses of {nominal.name} "
               f"(errors: {errors}, seed {seed}); {len(sim.tracker)} tracker validation points")
    click.echo(f"wrote {out}/measurements.csv, tracker.csv, tracker-calibration.csv, rig.toml, plan.toml, "
               f"nominal.toml, truth.toml")
