"""`perigon calibrate`: identify the robot's kinematic parameters from measured data."""
from __future__ import annotations

import click

METHOD_HELP = ("pec (paper's method, exact angles), pec-paper (printed eqs. 10-14), radius, tracker, "
               "combined (pec + radius + point coincidence + closure, full rig), distance (draw wire / ballbar)")


@click.command(help="Calibrate from DATA: a folder written by `perigon simulate` (or filled in by hand for a "
                    "real rig: measurements.csv + rig.toml, see docs/data-formats.md), or for --method distance a "
                    "CSV with columns q1..q6 (deg) and L (mm), other columns ignored, and --robot. Writes the "
                    "calibrated robot (robot-file schema plus [calibration]; for distance also anchor_mm, "
                    "length_offset_mm and [calibration.distance] residual statistics in mm).")
@click.argument("data", type=click.Path())
@click.option("--method", required=True, type=click.Choice(["pec", "pec-paper", "radius", "tracker", "combined",
                                                            "distance"]), help=METHOD_HELP)
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="Calibrated model TOML to write.")
@click.option("--params", default="auto", show_default=True,
              help="auto (identifiable set by QR with column pivoting), paper (eq. 12), or a list a1,alpha2,...")
@click.option("--robot", default=None, help="Nominal robot (built-in or TOML); default: the one named in rig.toml.")
@click.option("--tracker", "tracker_file", default=None, type=click.Path(dir_okay=False),
              help="Tracker points for --method tracker/combined (default DATA/tracker-calibration.csv for tracker).")
@click.option("--tracker-frame", type=click.Choice(["estimate", "known"]), default="estimate", show_default=True,
              help="Estimate the tracker-to-base transform (6 unknowns) or take tracker frame = base frame.")
@click.option("--loss", type=click.Choice(["linear", "soft_l1", "huber", "cauchy"]), default="linear",
              show_default=True, help="Loss on whitened residuals (robust losses down-weight outliers beyond 3 sigma).")
@click.option("--threshold", type=click.FloatRange(min=0.0), default=None,
              help="Identifiability threshold in noise sigmas for --params auto (default 1).")
@click.option("--fix", "fix", default=None,
              help="combined: nuisance blocks to hold fixed, comma-separated from indexing,laser,psd_plane,psd1,"
                   "tool; pec/radius: laser; tracker: tool (the reflector offset is then --tool); distance: "
                   "length_offset (held at 0 mm: L is the whole distance, e.g. a bar of known length).")
@click.option("--prior", "prior", default="default", show_default=True,
              help="Prior on every kinematic parameter's deviation from nominal: default (the robot file's [prior], "
                   "else 0.2 mm for lengths and 0.03 deg for angles, one sigma), LENGTH_MM,ANGLE_DEG, or none "
                   "(hard selection: what the data cannot determine is held at nominal).")
@click.option("--tool", "tool", default=None,
              help="tracker/combined: the reflector's offset in the flange frame X,Y,Z in mm (the start of its "
                   "estimate, or its value with --fix tool) [default 0,0,0].")
@click.option("--workspace", "workspace", default=None, type=click.Path(dir_okay=False),
              help="Tracker-format CSV whose joint columns span the workspace over which the accuracy is "
                   "predicted (default: the tracker file of the calibration, else a volume in front of the robot).")
@click.option("--free-radius", is_flag=True, help="combined/radius: estimate the plate radius too (loses the scale).")
@click.option("--drift", is_flag=True, help="combined: estimate a laser pointing drift linear in time_s.")
@click.option("--free-tool", is_flag=True, help="distance: estimate where the wire is attached in the flange frame "
                                                  "(tool_x, tool_y, tool_z in mm; default: at the flange centre).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--force", is_flag=True, help="Replace --out even if it is not a calibrated model perigon wrote "
                                            "(never one of the inputs).")
def calibrate(data, method, out, params, robot, tracker_file, tracker_frame, loss, threshold, fix, prior, tool,
              workspace, free_radius, drift, free_tool, as_json, force) -> None:
    from pathlib import Path

    from ..calibrate import calibrate as run, load_session
    from ..errors import InputError, SolverError
    from ..identify import DEFAULT_THRESHOLD
    from ..model import builtin_names
    from ..preflight import check_rig_robot, claim_output_file
    from ._common import echo_json, parse_floats

    data_path = Path(data)
    if method == "distance":
        from ..constraints.distance import load_distance_session

        if robot is None:
            raise InputError("--method distance needs --robot")
        session = load_distance_session(data_path, robot)
        inputs = [data_path, robot]
    else:
        need_psd = method != "tracker"
        session = load_session(data_path, robot=robot, tracker=tracker_file, need_psd=need_psd,
                               need_tracker=method == "tracker")
        inputs = [data_path / "measurements.csv", data_path / "rig.toml",
                  Path(tracker_file) if tracker_file else data_path / "tracker-calibration.csv"]
        if session.nominal_id not in builtin_names():
            inputs.append(Path(session.nominal_id))
        if robot is not None and session.rig is not None:
            check_rig_robot(session.rig, data_path / "rig.toml", robot, session.nominal)
    if workspace:
        inputs.append(Path(workspace))
    claim_output_file(out, "model", inputs=inputs, force=force)
    options = {}
    fixed = {v.strip() for v in (fix or "").split(",") if v.strip()}
    tool_mm = tuple(parse_floats(tool, "--tool", 3)) if tool else (0.0, 0.0, 0.0)
    allowed = {"combined": {"indexing", "laser", "psd_plane", "psd1", "tool"}, "pec": {"laser"}, "radius": {"laser"},
               "tracker": {"tool"}}
    if method in allowed:
        unknown = fixed - allowed[method]
        if unknown:
            raise InputError(f"--fix: unknown block(s) {', '.join(sorted(unknown))} for --method {method}; choose "
                             f"from {', '.join(sorted(allowed[method]))}")
    if tool and method not in ("tracker", "combined"):
        raise InputError("--tool applies to --method tracker and combined (the tracker's reflector)")
    if method == "combined":
        options = {"indexing_free": "indexing" not in fixed, "laser_free": "laser" not in fixed,
                   "plane_free": "psd_plane" not in fixed, "psd1_free": "psd1" not in fixed,
                   "radius_free": free_radius, "drift": drift, "tracker_frame": tracker_frame,
                   "tool_mm": tool_mm, "tool_free": "tool" not in fixed}
    elif method == "radius":
        options = {"radius_free": free_radius, "laser_free": "laser" not in fixed}
    elif method == "pec":
        options = {"laser_free": "laser" not in fixed}
    elif method == "tracker":
        options = {"tracker_frame": tracker_frame, "tool_mm": tool_mm, "tool_free": "tool" not in fixed}
    elif method == "distance":
        if free_radius or drift:
            raise InputError("--free-radius and --drift apply to --method combined (and radius)")
        options = {"fix": fix, "free_tool": free_tool}
    elif free_tool:
        raise InputError("--free-tool applies to --method distance")
    elif fix or free_radius or drift:
        raise InputError("--fix, --free-radius and --drift apply to --method combined (and radius)")
    if free_tool and method != "distance":
        raise InputError("--free-tool applies to --method distance")
    if method in ("pec", "tracker") and (free_radius or drift):
        raise InputError("--free-radius and --drift apply to --method combined (and radius)")
    work = None
    if workspace:
        from ..measurements import read_tracker

        work = (read_tracker(workspace, session.nominal.n_joints).q, f"the configurations of {workspace}")
    cal = run(session, method, params=params, loss=loss,
              threshold=DEFAULT_THRESHOLD if threshold is None else threshold, prior=prior, workspace=work,
              **options)
    cal.model.save(out)
    doc = cal.report()
    if as_json:
        echo_json(doc)
    else:
        click.echo(render(cal))
        click.echo(f"wrote {out}")
    if not cal.solution.converged:
        raise SolverError(f"the solver did not converge ({cal.solution.message}); the model written to {out} "
                          "is the last iterate and is marked converged = false")


def render(cal) -> str:
    """Human-readable summary of a calibration."""
    from ._common import format_table

    doc = cal.report()
    lines = [f"method {doc['method']} on {doc['robot']}: {'converged' if doc['converged'] else 'NOT converged'} "
             f"after {doc['iterations']} iterations; residual RMS {doc['residual_rms']:.4g} {doc['residual_unit']}"]
    rows = []
    with_prior = doc.get("prior") is not None
    for p in doc["parameters"]:
        row = [p["name"], p["unit"], p["nominal"], p["identified"], p["delta"], "-" if p["std"] is None else p["std"]]
        if with_prior:
            row += [p["prior_std"], p["determined_by"]]
        rows.append(row + [p["status"]])
    headers = ["parameter", "unit", "nominal", "identified", "delta", "std"]
    if with_prior:
        headers += ["prior std", "determined by"]
    lines.append(format_table(headers + ["status"], rows, floatfmt="{:.4f}"))
    if with_prior:
        lines.append(f"prior: {cal.prior.describe()}; std is the posterior standard deviation (mm for a and d, deg "
                     "for angles); the data determine a parameter when they at least halve the prior's, the prior "
                     f"when they shrink it by less than 10 %; {doc['directions_determined']} combinations of the "
                     "parameters are determined better by the data than by the prior")
    if doc["reasons"]:
        lines.append("not determined by these data (they keep their prior, nominal, values) and why:" if with_prior
                     else "left out (held at nominal) and why:")
        for name, why in doc["reasons"].items():
            lines.append(f"  {name}: {why}")
    for d in doc["unidentifiable_directions"]:
        lines.append(f"  {d['name']}: {d['reason']}")
    strongest = doc.get("correlation", {}).get("strongest", [])
    if strongest:
        lines.append("strongest correlations of the estimates: " + ", ".join(
            f"{p['a']}/{p['b']} {p['r']:+.2f}" for p in strongest[:3]))
    for block, vals in doc["nuisance"].items():
        lines.append(f"{block}: " + ", ".join(f"{k} = {v:.6g}" for k, v in vals.items()))
    pred = doc.get("predicted")
    if pred:
        lines.append(f"predicted RMS position error over {pred['workspace']} ({pred['points']} configurations), "
                     f"from the covariances alone, before (a robot whose errors are what the prior says) and after: "
                     f"after base and TCP fit {pred['before_tool_mm']:.3f} -> "
                     f"{pred['after_tool_mm']:.3f} mm, after base fit {pred['before_mm']:.3f} -> {pred['after_mm']:.3f} mm "
                     f"(the robot's repeatability and the tracker's noise, {pred['noise_floor_mm']:.3f} mm, included)")
    for note in doc["notes"]:
        lines.append(f"note: {note}")
    return "\n".join(lines)
