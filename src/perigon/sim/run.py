"""One simulated calibration session: the true world, the PSD acquisition, the tracker files.

Files written by `write_simulation` (the contract of `perigon simulate`):

* ``measurements.csv``: the recorded poses (see perigon.measurements);
* ``tracker.csv``: validation points (q1..q6 deg, x, y, z mm), never used for calibration;
* ``tracker-calibration.csv``: a second, independent set of tracker points, used only by
  ``calibrate --method tracker`` (so that validation is always on held-out points);
* ``rig.toml``: the rig as the user knows it (nominal values) and the nominal robot's name;
* ``plan.toml``: the pose plan that was acquired;
* ``truth.toml``: the truth (simulation only; calibration never reads it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..fileio import toml_dumps
from ..measurements import Measurements, TrackerPoints
from ..model import RobotModel
from ..plan import Plan, paper_plan
from ..rig import STATIONS, Rig
from .acquire import ServoSettings, acquire
from .tracker import simulate_tracker
from .world import NoiseSettings, World, make_world


@dataclass(frozen=True, eq=False)
class Simulation:
    nominal: RobotModel
    world: World
    plan: Plan
    measurements: Measurements
    tracker: TrackerPoints               # validation points
    tracker_calibration: TrackerPoints   # points for the tracker method
    seed: int
    errors: str


def simulate(nominal: RobotModel, rig: Rig, *, errors: str = "paper-table1", sets: int = 10, seed: int = 0,
             tracker_points: int = 50, plan: Plan | None = None, noise: NoiseSettings = NoiseSettings(),
             world_options: dict | None = None, servo: ServoSettings = ServoSettings(),
             progress: Callable[[int, int], None] | None = None) -> Simulation:
    """Simulate a full session. ``plan`` defaults to the paper's procedure with ``sets`` sets."""
    if plan is None:
        plan = paper_plan(sets, alternate_wrist=nominal.n_joints == 6)   # the flip: 6-axis arms
    rig = plan.apply_to(rig)
    world = make_world(nominal, rig, errors, seed=seed, noise=noise, **(world_options or {}))
    meas = acquire(world, nominal, plan, seed=seed, servo=servo, progress=progress)
    val = simulate_tracker(world, nominal, tracker_points, seed, stream=1)
    cal = simulate_tracker(world, nominal, tracker_points, seed, stream=2)
    return Simulation(nominal=nominal, world=world, plan=plan, measurements=meas, tracker=val,
                      tracker_calibration=cal, seed=seed, errors=errors)


def truth_dict(sim: Simulation) -> dict:
    w = sim.world
    robot = w.robot.to_toml_dict()
    robot.pop("name", None)
    stations = {}
    zero = np.zeros(1)
    for k, name in enumerate(STATIONS):
        c, _, _, _ = w.psd_frame(np.zeros(1, dtype=int), np.array([k]), zero)
        stations[name] = [round(float(v), 9) for v in c[0]]
    placements = []
    for i, p in enumerate(w.placements):
        entry = {"center_mm": [float(v) for v in p.center], "axis": [float(v) for v in p.axis]}
        for k, name in enumerate(STATIONS):
            c, _, _, _ = w.psd_frame(np.array([i]), np.array([k]), zero)
            entry[name] = [round(float(v), 9) for v in c[0]]
        placements.append(entry)
    n = w.noise
    return {
        "note": "simulation truth; perigon calibrate never reads this file",
        "seed": sim.seed,
        "errors": sim.errors,
        "robot": {"name": w.robot.name, **robot},
        "stations": stations,
        "tracker": {"tool_mm": [float(v) for v in w.tracker_tool_mm],
                    "note": "the reflector's offset in the flange frame; tracker files give its centre"},
        "psd1_offset_mm": [float(v) for v in w.psd1_offset_mm],
        "laser": {"offset_mm": [float(v) for v in w.laser_offset_mm],
                  "tilt_deg": [round(math.degrees(v), 12) for v in w.laser_tilt],
                  "drift_deg_per_h": [round(math.degrees(v) * 3600.0, 12) for v in w.laser_tilt_rate]},
        "table": {"axis": [float(v) for v in w.placements[0].axis],
                  "radius_mm": float(w.radius_mm),
                  "indexing_error_deg": [round(math.degrees(v), 12) for v in w.indexing_error],
                  "indexing_intervals": ["AB", "BC", "CD", "DA"],
                  "indexing_repeat_sigma_deg": round(math.degrees(n.indexing_repeat_rad), 12),
                  "placements": placements},
        "noise": {"joint_sigma_deg": round(math.degrees(n.joint_rad), 12),
                  "psd_sigma_mm": n.psd_mm,
                  "tracker_mpe_mm": [n.tracker_mpe_mm[0], n.tracker_mpe_mm[1]],
                  "tracker_mpe_note": "a mm + b mm per metre of distance, read as 2 sigma per axis",
                  "tracker_position_mm": list(n.tracker_position_mm)},
    }


def write_simulation(sim: Simulation, out: str | Path, extra: dict | None = None) -> list[Path]:
    """Write the session's files into ``out`` as one unit (`perigon.fileio.staged_folder`): a new
    folder appears whole or not at all (interrupted, out of space, ...); in an existing folder the
    files are replaced together, truth.toml last. ``extra``: more files, name -> text, bytes or an
    object with ``save(path)`` (a robot model)."""
    from ..fileio import staged_folder

    with staged_folder(out, last=["truth.toml"]) as staged:
        staged.write("measurements.csv", sim.measurements.to_csv())
        staged.write("tracker.csv", sim.tracker.to_csv())
        staged.write("tracker-calibration.csv", sim.tracker_calibration.to_csv())
        sim.world.rig.save(staged.path("rig.toml"))
        sim.plan.save(staged.path("plan.toml"))
        for name, item in (extra or {}).items():
            if isinstance(item, (str, bytes)):
                staged.write(name, item)
            else:
                item.save(staged.path(name))
        staged.write("truth.toml", "# perigon simulation truth (mm, degrees). Never read by calibration.\n"
                     + toml_dumps(truth_dict(sim)))
        names = list(staged.names)
    return [Path(out) / n for n in names]


def read_truth(path: str | Path) -> tuple[RobotModel, NoiseSettings]:
    """The true robot and the noise levels of a ``truth.toml`` written by `write_simulation`
    (used only to simulate tests of a model, e.g. ISO 9283 cycles; calibration never reads it)."""
    from ..errors import InputError
    from ..model import model_from_dict, read_toml

    doc = read_toml(path)
    robot = doc.get("robot")
    if not isinstance(robot, dict) or "joints" not in robot:
        raise InputError("not a perigon truth file: no [robot] table with [[robot.joints]] (it is written by "
                         "`perigon simulate` as DIR/truth.toml)", path=str(path))
    true_robot = model_from_dict({k: v for k, v in robot.items() if k != "calibration"}, source=f"{path} [robot]")
    raw = doc.get("noise", {})
    if not isinstance(raw, dict):
        raise InputError("[noise] must be a table", path=str(path))
    base = NoiseSettings()

    def number(key, default):
        v = raw.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(f"noise.{key} must be a non-negative number, got {v!r}", path=str(path))
        return float(v)

    def numbers(key, default, n):
        v = raw.get(key, list(default))
        if (not isinstance(v, list) or len(v) != n
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
            raise InputError(f"noise.{key} must be a list of {n} numbers, got {v!r}", path=str(path))
        return tuple(float(x) for x in v)

    noise = NoiseSettings(joint_rad=math.radians(number("joint_sigma_deg", math.degrees(base.joint_rad))),
                          psd_mm=number("psd_sigma_mm", base.psd_mm),
                          tracker_mpe_mm=numbers("tracker_mpe_mm", base.tracker_mpe_mm, 2),
                          tracker_position_mm=numbers("tracker_position_mm", base.tracker_position_mm, 3))
    return true_robot, noise
