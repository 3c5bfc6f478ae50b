"""`perigon calibrate`: identify the robot's kinematic parameters from measured data."""
from __future__ import annotations

import click

from ._links import urdf_link_options

from ..guard import DEFAULT_RISK as GUARD_RISK, DEFAULT_SIGMA as GUARD_SIGMA, RISKS as GUARD_RISKS
from ..registry import REGISTRY, all_options


def _method_help() -> str:
    return "; ".join(f"{m.name}: {m.help}" for m in REGISTRY.values())


def _data_help() -> str:
    return "; ".join(f"{m.name}: {m.data}" for m in REGISTRY.values())


def _method_option(option, methods):
    """A click option for a method's own Option (its default None: the method's default applies)."""
    which = f"[{', '.join(methods)}] "
    if option.kind == "flag":
        return click.option(option.flag, option.dest, is_flag=True, default=None, help=which + option.help)
    if option.kind == "choice":
        return click.option(option.flag, option.dest, type=click.Choice(list(option.choices)), default=None,
                            help=which + option.help + f" [default: {option.default}]")
    if option.kind == "float":
        return click.option(option.flag, option.dest, type=float, default=None, help=which + option.help)
    return click.option(option.flag, option.dest, default=None, help=which + option.help)


def _with_method_options(command):
    for option, methods in reversed(all_options()):
        command = _method_option(option, methods)(command)
    return command


def _method_values(raw: dict) -> dict:
    """The method options the user gave (None / False: not given), converted to the method's units."""
    from ._common import parse_floats

    kinds = {o.dest: o for o, _ in all_options()}
    out = {}
    for dest, value in raw.items():
        if value is None or value is False:
            continue
        option = kinds[dest]
        if option.kind == "xyz":
            value = tuple(parse_floats(value, option.flag, 3))
        out[dest] = value
    return out


@click.command(help="Calibrate from DATA with one method. DATA per method: " + _data_help() + ". Writes the "
                    "calibrated robot (robot-file schema plus [calibration]: the posterior std, the prior, what the "
                    "data determine, the predicted accuracy and the method's own entries).")
@click.argument("data", nargs=-1, required=True, type=click.Path())
@click.option("--method", required=True, type=click.Choice(list(REGISTRY)), help=_method_help())
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="Calibrated model TOML to write.")
@click.option("--params", default="auto", show_default=True,
              help="auto (every candidate: a, alpha, d, theta of every joint and beta where axes are parallel), "
                   "paper (eq. 12), or a list a1,alpha2,...")
@click.option("--robot", default=None, help="Nominal robot (built-in, robot TOML, or a URDF with --tip-link); default: the one named in rig.toml.")
@click.option("--loss", type=click.Choice(["linear", "soft_l1", "huber", "cauchy"]), default=None,
              help="Loss on whitened residuals (robust losses down-weight outliers beyond 3 sigma) [default: linear].")
@click.option("--threshold", type=click.FloatRange(min=0.0), default=None,
              help="Identifiability threshold in noise sigmas for the words of what cannot be determined (default 1).")
@click.option("--fix", "fix", default=None,
              help="Nuisance blocks to hold at their starting values, comma-separated: " + "; ".join(
                  f"{m.name}: {', '.join(m.fixable)}" for m in REGISTRY.values() if m.fixable) + ".")
@click.option("--prior", "prior", default="default", show_default=True,
              help="Prior on every kinematic parameter's deviation from nominal: default (the robot file's [prior], "
                   "else 0.2 mm for lengths and 0.03 deg for angles, one sigma), LENGTH_MM,ANGLE_DEG, or none "
                   "(hard selection: what the data cannot determine is held at nominal).")
@click.option("--guard", "guard", type=click.FloatRange(min=0.0), default=GUARD_SIGMA, show_default=True,
              metavar="SIGMA",
              help="On a session that can hardly correct the robot (predicted model error after base and TCP fit "
                   "above 0.3 of before), apply of every combination of the parameters the data determine only as "
                   "much as keeps its expected gain at least SIGMA standard deviations of its risk (weighed by the "
                   "registered error over the workspace; see perigon.guard); 0 applies the whole estimate. Needs a "
                   "prior (with --prior none nothing is estimated loosely).")
@click.option("--guard-risk", "guard_risk", type=click.Choice(GUARD_RISKS), default=GUARD_RISK, show_default=True,
              help="What the guard counts in a correction's risk: estimated (the doubt of the parameters the data "
                   "determine) or all (also that of those only the prior determines, which the registered error "
                   "couples to them: on the paper's plan fewer robots made worse, less of the mean gain).")
@click.option("--workspace", "workspace", default=None, type=click.Path(dir_okay=False),
              help="Tracker-format CSV whose joint columns span the workspace over which the accuracy is "
                   "predicted and the guard weighs its corrections (default: the tracker file of the calibration, "
                   "else a volume in front of the robot).")
@click.option("--report", "report_dir", default=None, type=click.Path(file_okay=False),
              help="Also write the HTML report of the calibration into this folder (see perigon report).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--force", is_flag=True, help="Replace --out even if it is not a calibrated model perigon wrote "
                                            "(never one of the inputs).")
@_with_method_options
@urdf_link_options
def calibrate(data, method, out, params, robot, loss, threshold, fix, prior, guard, guard_risk, workspace, report_dir,
              as_json, force, **method_raw) -> None:
    from pathlib import Path

    from ..calibrate import calibrate as run, method_options
    from ..errors import SolverError
    from ..identify import DEFAULT_THRESHOLD
    from ..preflight import check_rig_robot, claim_output_file
    from ..registry import method_named
    from ._common import echo_json

    spec = method_named(method)
    options = _method_values(method_raw)
    if fix:
        options["fixed"] = {v.strip() for v in fix.split(",") if v.strip()}
    method_options(spec, options)          # refuse what this method does not take, before reading anything
    session = spec.load([Path(p) for p in data], robot, options)
    if robot is not None and session.rig is not None and len(data) == 1:
        check_rig_robot(session.rig, Path(data[0]) / "rig.toml", robot, session.nominal)
    inputs = list(session.inputs) + ([Path(workspace)] if workspace else [])
    claim_output_file(out, "model", inputs=inputs, force=force)
    if report_dir is not None:
        from ..preflight import check_output_folder

        check_output_folder(report_dir, "report", None, inputs=inputs + [Path(out)], force=force)
    work = None
    if workspace:
        from ..measurements import read_tracker

        work = (read_tracker(workspace, session.nominal.n_joints).q, f"the configurations of {workspace}")
    cal = run(session, method, params=params, loss=loss,
              threshold=DEFAULT_THRESHOLD if threshold is None else threshold, prior=prior, workspace=work,
              guard=guard, guard_risk=guard_risk, **options)
    if method == "tracker" and cal.extra.get("model_groups"):
        from ..modelgroups import add_baseline

        add_baseline(cal, options, params=params, loss=loss,
                     threshold=DEFAULT_THRESHOLD if threshold is None else threshold, prior=prior, workspace=work,
                     guard=guard, guard_risk=guard_risk)
    verdict = record_for_report(cal, inputs)
    cal.model.save(out)
    doc = cal.report()
    if as_json:
        echo_json(doc)
    else:
        click.echo(render(cal))
        click.echo(f"wrote {out}")
    if verdict:
        click.echo(f"perigon: warning: {verdict}", err=True)
    if report_dir is not None:
        from .report_cmd import write_report

        click.echo(f"wrote {write_report(out, report_dir, model=cal.model, force=force)}", err=as_json)
    if not cal.solution.converged:
        raise SolverError(f"the solver did not converge ({cal.solution.message}); the model written to {out} "
                          "is the last iterate and is marked converged = false")


def record_for_report(cal, inputs) -> str | None:
    """What `perigon report` needs from the calibration, written into the model: the input files
    (sha256) and the identification residuals; and, where the data determined no kinematic parameter
    at all, a sentence saying so (returned, and first among the notes)."""
    from ..report.record import enrich

    verdict = identification_verdict(cal)
    if verdict:
        cal.notes.insert(0, verdict)
        cal.extra["verdict"] = verdict
    enrich(cal, inputs)
    return verdict


def identification_verdict(cal) -> str | None:
    """Words for a calibration whose data determined no kinematic parameter on their own (each is
    determined by the prior, or by the data and the prior together)."""
    rows = cal.robot_rows()
    if not rows or any(r.get("determined_by") == "data" for r in rows):
        return None
    partly = [r["name"] for r in rows if r.get("determined_by") == "data and prior"]
    also = (f" ({', '.join(partly)} only partly, together with the prior)" if partly else "")
    return (f"0 of {len(rows)} kinematic parameters identified{also}: the data determine none of them on their own, "
            "so this model is the nominal robot moved only within the prior; it is no calibration and should not "
            "replace the nominal model; measure more poses spread over the workspace (and check the data)")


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
        low, high = pred["after_tool_interval_mm"]
        lines.append(f"one robot's figure after base and TCP fit lies between {low:.3f} and {high:.3f} mm RMS with "
                     f"{100 * pred['interval_probability']:.0f} % probability: {_directions_words(pred['after_tool_directions'])}")
    for note in doc["notes"]:
        lines.append(f"note: {note}")
    return "\n".join(lines)


def _directions_words(directions: float) -> str:
    """Why the interval is as wide as it is, in words (``directions``: `predict.Spread.directions`)."""
    if directions < 4:
        return (f"the error rests on about {directions:.1f} independent directions, so the expected figure above "
                "is an average over robots and one robot's can be far from it")
    return f"the error spreads over about {directions:.0f} independent directions"

