"""The Python API: the few functions a notebook needs, with the command line's defaults and units.

Everything a user passes or reads is in millimetres and degrees, as in the files (joint angles
inside the returned objects are radians, as everywhere in perigon's code: `np.degrees` them to
print). Each function is what one command does, without the printing (their names are not those
of perigon's modules -- ``perigon.calibrate`` is the pipeline's module -- so that importing one never
hides the other):

* `load_robot` -- a built-in robot or a robot TOML (`perigon robots`);
* `simulate` -- a simulated session (`perigon simulate`), optionally written to a folder;
* `plan_session` -- a planned session for the PSD rig (`perigon plan`);
* `load_session` -- the data a calibration method reads (`perigon calibrate DATA`);
* `calibrate_session` -- identify the parameters (`perigon calibrate`);
* `load_tracker` -- tracker points in any layout perigon reads (`perigon.trackerdata`);
* `validate_model` -- errors of a calibrated model at tracker points (`perigon validate`);
* `write_report` -- the HTML report of a calibrated model (`perigon report`).

docs/api.md has a worked example; examples/api_tour.py runs it.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["load_robot", "simulate", "plan_session", "load_session", "calibrate_session", "load_tracker",
           "validate_model", "write_report"]


def load_robot(robot: str | Path):
    """A `RobotModel`: a built-in name (``"er3b-c30"``, ``"abb-irb120"``, ``"ur5e"``) or a robot TOML
    file (a calibrated model file too)."""
    from .model import load_robot as _load

    return _load(robot)


def simulate(robot: str = "er3b-c30", *, errors: str = "paper-table1", sets: int = 10, seed: int = 0,
             tracker_points: int = 50, rig: str | Path | None = None, plan: Any = None, out: str | Path | None = None):
    """A simulated PEC session (`perigon.sim.run.Simulation`): ``errors`` "paper-table1", "random"
    (every DH length +-0.3 mm, every angle +-0.05 deg, uniform, from ``seed``), "none" or an errors
    file; ``plan`` a `perigon.plan.Plan` (e.g. from `plan_session`) or a plan TOML path (default: the
    paper's plan of ``sets`` sets); ``rig`` a rig TOML (default: perigon's default rig). With ``out``
    the session folder is written as `perigon simulate` writes it (measurements.csv, tracker.csv,
    tracker-calibration.csv, rig.toml, plan.toml, truth.toml)."""
    from .plan import Plan, load_plan
    from .rig import default_rig, load_rig
    from .sim.run import simulate as _simulate, write_simulation

    nominal = load_robot(robot)
    rig_obj = load_rig(rig) if rig else default_rig()
    if plan is not None and not isinstance(plan, Plan):
        plan = load_plan(plan, n_placements=len(rig_obj.placements))
    sim = _simulate(nominal, rig_obj, errors=errors, sets=sets, seed=seed, tracker_points=tracker_points, plan=plan)
    if out is not None:
        write_simulation(sim, out)
    return sim


def plan_session(robot: str = "er3b-c30", *, rig: str | Path | None = None, sets: int = 10, placements: int = 3,
         seed: int = 0, out: str | Path | None = None):
    """A planned session for the PSD rig (`perigon.planning.PlanResult`: ``.plan`` is the
    `perigon.plan.Plan`, ``.predicted_mm`` the predicted RMS error after the base and TCP fit), as
    `perigon plan` makes it; with ``out`` the plan TOML is written."""
    from .identify import resolve_prior
    from .planning import plan_poses
    from .rig import default_rig, load_rig

    nominal = load_robot(robot)
    rig_obj = load_rig(rig) if rig else default_rig()
    res = plan_poses(nominal, rig_obj, n_sets=sets, max_placements=placements, seed=seed,
                     prior=resolve_prior("default", nominal))
    if out is not None:
        res.plan.save(out, comment=f"made by perigon.api.plan(robot={robot!r}, sets={sets}, placements={placements}, "
                                   f"seed={seed})")
    return res


def load_session(data, method: str = "pec", *, robot: str | None = None, **options):
    """The data a calibration method reads, as `perigon calibrate DATA --method METHOD` reads it: a
    session folder (pec, radius, combined, tracker), a tracker CSV (tracker: with ``robot``, and
    ``joints``, ``length_unit``, ``angle_unit``, ``joint_columns``, ``exclude`` as the flags), or
    distance CSV files. ``data``: a path or a list of paths."""
    from .registry import method_named

    paths = [Path(p) for p in (data if isinstance(data, (list, tuple)) else [data])]
    spec = method_named(method)
    return spec.load(paths, robot, dict(options))


def calibrate_session(session, method: str, **options):
    """Identify the robot's parameters (`perigon.calibration.Calibration`: ``.model`` is the calibrated
    `RobotModel`, ``.report()`` the `calibrate --json` document). ``options`` as the flags:
    ``params``, ``prior``, ``guard`` (posterior sd, `perigon.guard`; 0: the whole estimate),
    ``guard_risk`` ("estimated" or "all"),
    ``loss`` and the method's own (e.g. ``tool=(x, y, z)`` mm,
    ``model="compliance"`` for the tracker). ``session``: from `load_session`, or a
    `perigon.sim.run.Simulation` (its PSD measurements and tracker calibration points)."""
    from .calibrate import calibrate as _calibrate
    from .session import Session

    if not isinstance(session, Session):
        session = Session.from_simulation(session)
    return _calibrate(session, method, **options)


def load_tracker(path: str | Path, n_joints: int = 6, **reader):
    """Tracker points (`perigon.trackerdata.TrackerData`; ``.points`` the `TrackerPoints`) from a
    tracker.csv or any export perigon reads (``joints``, ``length_unit``, ``angle_unit``,
    ``joint_columns``, ``exclude`` as the flags)."""
    from .trackerdata import read_tracker_data

    return read_tracker_data(path, n_joints, **reader)


def validate_model(model, tracker, *, nominal=None, tool_mm=None) -> dict:
    """Errors of the nominal and the calibrated model at tracker points, as `perigon validate --json`
    gives them: "absolute", "registered" (base fitted) and "registered_tool" (base and TCP fitted:
    the figure to read), each {"nominal", "calibrated"} -> {"mean_mm", "max_mm", "rms_mm"}. ``model``:
    a calibrated `RobotModel` or its file; ``tracker``: `TrackerData`, `TrackerPoints` or a path;
    ``tool_mm``: the measured point's offset in the flange frame for the nominal model (default
    0, 0, 0; the calibrated model uses its own reflector estimate where it has one)."""
    from .calibration import nominal_of, recorded_tool_mm
    from .errors import InputError
    from .measurements import TrackerPoints, check_limits
    from .modelgroups import validate_model
    from .preflight import check_tracker_fits

    source = str(model) if isinstance(model, (str, Path)) else None
    model = load_robot(model) if source else model
    base = load_robot(nominal) if nominal is not None else nominal_of(model, source)
    if base.n_joints != model.n_joints:          # the checks of `perigon validate`
        raise InputError(f"the nominal robot {base.name!r} has {base.n_joints} joints, the calibrated model "
                         f"{model.name!r} {model.n_joints}", path=nominal or source)
    data = None
    if isinstance(tracker, (str, Path)):
        data = load_tracker(tracker, model.n_joints)
        points = data.points
    elif isinstance(tracker, TrackerPoints):
        points = tracker
    else:
        data, points = tracker, tracker.points
    where = str(tracker) if isinstance(tracker, (str, Path)) else "the tracker points"
    if data is not None and data.joints_source:
        check_limits(points.q, base, data.joints_source, data.joint_rows)
    else:
        check_limits(points.q, base, where, points.rows)
    check_tracker_fits(base, points, where, f"{base.name}, the nominal robot of the model")
    tool = (0.0, 0.0, 0.0) if tool_mm is None else tuple(float(v) for v in tool_mm)
    recorded = recorded_tool_mm(model)
    cal_tool = recorded if tool_mm is None and recorded is not None else tool
    result, applied = validate_model(base, model, points, tool_mm=tool, calibrated_tool_mm=cal_tool, source=source,
                                     data=data)
    doc = result.summary()
    doc["calibrated_tool_mm"] = [float(v) for v in cal_tool]
    if applied:
        doc["model_groups_applied"] = applied
    return doc


def write_report(model, out: str | Path, *, tracker: str | Path | None = None, force: bool = False, **reader) -> str:
    """Write the HTML report of a calibrated model into the folder ``out`` (as `perigon report`):
    ``model`` a calibrated model file, a calibrated `RobotModel`, or a `Calibration` (whose model is
    then written into the report folder as model.toml, with its input files and residuals);
    ``tracker`` held-out tracker points (a file; ``reader``: ``joints``, ``length_unit``,
    ``angle_unit``, ``joint_columns``, ``exclude`` as the flags). Returns the path of report.html."""
    from .report.calibration import write

    if hasattr(model, "model") and hasattr(model, "solution"):          # a Calibration
        from .report.record import enrich

        enrich(model, list(getattr(model.session, "inputs", [])))
        model = model.model
    path = None
    if isinstance(model, (str, Path)):
        path, model = str(model), None
    joints = reader.pop("joints", None)
    return write(path, out, model=model, tracker_path=None if tracker is None else str(tracker), joints=joints,
                 force=force, reader=reader)
