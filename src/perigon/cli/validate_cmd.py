"""`perigon validate`: position errors of a calibrated model at laser-tracker points (and ISO 9283)."""
from __future__ import annotations

import click

from ._links import urdf_link_options
from ._trackeropts import tracker_data_options


@click.command(help="Compare MODEL (a calibrated robot TOML) and its nominal robot with laser-tracker points "
                    "TRACKER.csv (q1..q6 deg, x, y, z mm). Absolute: tracker frame = base frame. Registered: after "
                    "a best-fit rigid registration (what relative constraints can be judged by). TRACKER.csv may "
                    "also be a tracker export in the user's layout (any header case; points joined by name to "
                    "--joints). With --iso9283, "
                    "also the ISO 9283 figures AP, RP (at P1..P5 of the test cube) and AD (P2->P4), position parts "
                    "in mm, from a simulated test on the true robot of a `perigon simulate` folder.")
@click.argument("model_path", metavar="MODEL.toml", type=click.Path(dir_okay=False))
@click.argument("tracker_path", metavar="TRACKER.csv", type=click.Path(dir_okay=False))
@click.option("--nominal", default=None, help="Nominal robot (default: the one recorded in MODEL's [calibration]).")
@click.option("--iso9283", "iso", is_flag=True,
              help="Also simulate the ISO 9283 test (30 cycles at P1..P5) for the nominal, the calibrated and the "
                   "true model as the controller's model.")
@click.option("--truth", "truth_path", default=None, type=click.Path(dir_okay=False),
              help="--iso9283: the simulation truth (true robot, joint and tracker noise) "
                   "[default: truth.toml beside TRACKER.csv].")
@click.option("--cube-side", type=click.FloatRange(min=1.0), default=200.0, show_default=True,
              help="--iso9283: side of the test cube, mm.")
@click.option("--cube-center", default=None,
              help="--iso9283: centre X,Y,Z of the test cube, mm, base frame [default: the tracker pose nearest "
                   "the middle of the tracker points whose cube is reachable].")
@click.option("--cycles", type=click.IntRange(min=2), default=30, show_default=True,
              help="--iso9283: cycles per pose (ISO 9283 prescribes 30).")
@click.option("--seed", type=int, default=0, show_default=True, help="--iso9283: seed of the simulated noise.")
@click.option("--tool", "tool", default=None,
              help="Offset X,Y,Z (mm, flange frame) of the point the tracker measures (its reflector) [default: "
                   "0,0,0 for the nominal model; for the calibrated model the reflector offset its tracker "
                   "calibration estimated, if any, else the same].")
@tracker_data_options
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@urdf_link_options
def validate(model_path, tracker_path, nominal, iso, truth_path, cube_side, cube_center, cycles, seed, tool,
             joints, length_unit, angle_unit, joint_columns, exclude, as_json) -> None:
    from pathlib import Path

    from ..calibrate import nominal_of
    from ..errors import InputError
    from ..measurements import check_tracker_against, read_tracker
    from ..model import load_robot
    from ..preflight import check_same_robot, check_tracker_fits
    from ._common import echo_json, format_table, parse_floats

    model = load_robot(model_path)
    base = load_robot(nominal) if nominal else nominal_of(model, source=model_path)
    if base.n_joints != model.n_joints:
        raise InputError(f"the nominal robot {base.name!r} has {base.n_joints} joints, the calibrated model "
                         f"{model.name!r} {model.n_joints}", path=nominal or model_path)
    if nominal:
        check_same_robot(model, model_path, base, nominal)
    from ..trackerdata import is_plain_tracker_csv, read_tracker_data
    from ._trackeropts import any_given, reader_kwargs

    data = None
    if any_given(joints, length_unit, angle_unit, joint_columns, exclude) or not is_plain_tracker_csv(
            tracker_path, model.n_joints):
        data = read_tracker_data(tracker_path, model.n_joints, joints=joints,
                                 **reader_kwargs(length_unit, angle_unit, joint_columns, exclude))
        points = data.points
        from ..measurements import check_limits

        check_limits(points.q, base, data.joints_source or tracker_path,
                     data.joint_rows if data.joints_source else points.rows)
    else:
        points = read_tracker(tracker_path, model.n_joints)
        check_tracker_against(points, base, tracker_path)
    check_tracker_fits(base, points, tracker_path, f"{base.name}, the nominal robot of {model_path}")
    nominal_tool = tuple(parse_floats(tool, "--tool", 3)) if tool else (0.0, 0.0, 0.0)
    from ..calibration import recorded_tool_mm

    recorded = recorded_tool_mm(model)
    cal_tool = recorded if tool is None and recorded is not None else nominal_tool
    from ..modelgroups import validate_model

    result, applied = validate_model(base, model, points, tool_mm=nominal_tool, calibrated_tool_mm=cal_tool,
                                     source=model_path, data=data)
    summary = result.summary()
    summary["calibrated_tool_mm"] = [float(v) for v in cal_tool]
    if applied:
        summary["model_groups_applied"] = applied
    test = None
    if iso:
        from ..iso9283 import simulate_test
        from ..sim.run import read_truth

        tpath = Path(truth_path) if truth_path else Path(tracker_path).parent / "truth.toml"
        if not tpath.exists():
            raise InputError("--iso9283 simulates the test on the true robot: give --truth FILE (the truth.toml "
                             "that `perigon simulate` writes)", path=str(tpath))
        true_robot, noise = read_truth(tpath)
        if true_robot.n_joints != model.n_joints:
            raise InputError(f"the true robot has {true_robot.n_joints} joints, the model {model.n_joints}",
                             path=str(tpath))
        center = parse_floats(cube_center, "--cube-center", 3) if cube_center else None
        models = {"nominal": base, "calibrated": model, "truth": true_robot}
        test = simulate_test(true_robot, noise, models, base, points.q, cycles=cycles, side_mm=cube_side,
                             center=center, seed=seed, registration=points)
        summary["iso9283"] = {**test.summary(), "truth": str(tpath)}
    if as_json:
        echo_json(summary)
        return
    rows = []
    words = {"absolute": "absolute (tracker frame = base frame)", "registered": "after base fit",
             "registered_tool": "after base and TCP fit"}
    for frame in ("absolute", "registered", "registered_tool"):
        for which in ("nominal", "calibrated"):
            s = summary[frame][which]
            rows.append([words[frame], which, s["mean_mm"], s["max_mm"], s["rms_mm"]])
    t_nom, t_cal = summary["registered_tool"]["tool_mm"]["nominal"], summary["registered_tool"]["tool_mm"]["calibrated"]
    click.echo(f"{summary['points']} tracker points, position error of the measured point (reflector at "
               f"({', '.join(f'{v:g}' for v in summary['nominal_tool_mm'])}) mm in the flange frame for the nominal "
               f"model, ({', '.join(f'{v:g}' for v in summary['calibrated_tool_mm'])}) mm for the calibrated)")
    click.echo(format_table(["frame", "model", "mean (mm)", "max (mm)", "rms (mm)"], rows, floatfmt="{:.4f}"))
    if applied:
        click.echo(f"calibrated model evaluated with {applied}")
    click.echo("read 'after base and TCP fit': what the robot achieves once its base frame is registered and its "
               "tool taught, as every robot cell does; the TCP fit found the measured point at "
               f"({', '.join(f'{v:.3f}' for v in t_nom)}) mm (nominal model) and "
               f"({', '.join(f'{v:.3f}' for v in t_cal)}) mm (calibrated) in the flange frame")
    if test is not None:
        click.echo(render_iso(summary["iso9283"]))


def render_iso(doc: dict) -> str:
    from ._common import format_table

    c = doc["cube_center_mm"]
    rpy = doc["orientation_rpy_deg"]
    models = doc["models"]
    names = list(doc["points_mm"])
    lines = ["", f"ISO 9283 (simulated on the true robot of {doc['truth']}, {doc['cycles']} cycles per pose): test "
             f"cube of side {doc['cube_side_mm']:g} mm centred at ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm, "
             f"flange roll/pitch/yaw ({rpy[0]:.1f}, {rpy[1]:.1f}, {rpy[2]:.1f}) deg; 'model' is the controller's model",
             "  " + ", ".join(f"{n} = ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f})" for n, p in doc["points_mm"].items())
             + " mm",
             "AP = distance from the commanded position to the barycentre of the attained ones; RP = l̄ + 3 S_l, l_j = "
             "distance of each attained position from the barycentre: position parts, mm"]
    rows = []
    for frame, key in (("absolute", "AP_mm"), ("registered", "AP_registered_mm")):
        for m, f in models.items():
            if key in f:
                rows.append(["AP", frame, m] + [f[key][n] for n in names])
    for m, f in models.items():
        rows.append(["RP", "-", m] + [f["RP_mm"][n] for n in names])
    lines.append(format_table(["figure", "frame", "model"] + [f"{n} (mm)" for n in names], rows, floatfmt="{:.4f}"))
    a, b = doc["distance_pair"]
    lines.append(f"distance accuracy AD = D̄ - D_c (mean attained distance less the commanded one), {a} -> {b}, commanded {doc['commanded_distance_mm']:.3f} mm: "
                 + ", ".join(f"{m} {f['AD_mm']:+.4f} mm" for m, f in models.items()))
    return "\n".join(lines)
