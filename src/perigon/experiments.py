"""The demo and the reproduction of the paper's experiments (section IV), as plain functions.

`run_demo` simulates the default session (ER3B-C30, paper Table 1 errors, the default rig, the
paper's plan of 10 sets, 50 tracker points), calibrates it with every method and validates each on
the held-out tracker points; then ``combined-planned``: the same robot and rig acquired with the plan
`perigon plan` makes for them (10 sets), calibrated with combined. Errors are reported after a
best-fit rigid registration ("registered": relative methods cannot see the base frame) and after the
base frame and the TCP are fitted ("tool": what a user with a taught tool gets, the figure to read);
absolute errors are kept beside them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .calibrate import Calibration, Session, calibrate
from .floor import Floors, floors
from .model import RobotModel, load_robot
from .rig import Rig, default_rig
from .sim.run import Simulation, simulate
from .validate import Validation, stats, validate

DEMO_METHODS = ("pec", "radius", "tracker", "combined")
#: the extra row of the demo: combined on the planned session of the same number of sets
PLANNED = "combined-planned"
#: methods that use only the PSD rig (the tracker is for validation only)
PSD_ONLY = {"pec", "radius", "combined", "pec-paper", PLANNED}


@dataclass
class MethodResult:
    method: str
    calibration: Calibration
    validation: Validation
    floor_mm: float | None = None       # mean noise floor after base and TCP fit (the true robot)

    def row(self) -> dict:
        reg = self.validation.errors["registered"]
        absolute = self.validation.errors["absolute"]
        tool = self.validation.errors["registered_tool"]
        before, after = stats(reg["nominal"]), stats(reg["calibrated"])
        before_t, after_t = stats(tool["nominal"]), stats(tool["calibrated"])
        return {
            "method": self.method,
            "before": {"mean_mm": before.mean_mm, "max_mm": before.max_mm},
            "after": {"mean_mm": after.mean_mm, "max_mm": after.max_mm},
            "reduction_pct": 100.0 * (1.0 - after.mean_mm / before.mean_mm),
            "max_reduction_pct": 100.0 * (1.0 - after.max_mm / before.max_mm),
            "parameters_identified": len(self.calibration.identified_names()),
            "unidentifiable": self.calibration.unidentifiable(),
            "converged": bool(self.calibration.solution.converged),
            "absolute": {"before": stats(absolute["nominal"]).as_dict(),
                         "after": stats(absolute["calibrated"]).as_dict()},
            "floor_ratio": (after_t.mean_mm / self.floor_mm if self.floor_mm else None),
            "before_tool_mm": before_t.mean_mm,
            "after_tool_mm": after_t.mean_mm,
            "tool_reduction_pct": 100.0 * (1.0 - after_t.mean_mm / before_t.mean_mm),
            "registered_tool": {"before": before_t.as_dict(), "after": after_t.as_dict()},
            "predicted": self.calibration.extra.get("predicted"),
        }


@dataclass
class DemoResult:
    simulation: Simulation
    rig: Rig
    results: dict[str, MethodResult]
    seed: int
    timings_s: dict[str, float] = field(default_factory=dict)
    floors: Floors | None = None         # noise, beam and mounting floors of the paper-plan session
    noise_floor_mm: float = 0.0          # mean registered error of the true robot
    planned: Simulation | None = None    # the planned session of combined-planned

    def table(self) -> list[dict]:
        return [r.row() for r in self.results.values()]

    def as_json(self) -> dict:
        doc = {"robot": self.simulation.nominal.name, "seed": self.seed, "errors": self.simulation.errors,
               "sets": int(self.simulation.measurements.set_ids().size),
               "tracker_points": len(self.simulation.tracker),
               "frame": "registered (best-fit rigid registration; absolute figures under 'absolute'; after base and "
                        "TCP fit under 'before_tool_mm', 'after_tool_mm' and 'registered_tool')",
               "methods": {r["method"]: {k: v for k, v in r.items() if k != "method"} for r in self.table()},
               "noise_floor_mm": self.noise_floor_mm}
        if self.floors is not None:
            noise = self.floors.values["noise"]["registered"]
            doc["floor"] = {"mean_mm": noise["mean_mm"], "max_mm": noise["max_mm"],
                            "what": "the noise floor: the true robot, registered (tracker noise and the robot's "
                                    "repeatability); every floor under 'floors'"}
            doc["floors"] = self.floors.as_dict()
        if self.planned is not None:
            doc["planned"] = {"plan": self.planned.plan.name, "sets": int(self.planned.measurements.set_ids().size),
                              "placements": len(self.planned.world.placements)}
        return doc


def run_demo(*, seed: int = 0, methods=DEMO_METHODS, robot: RobotModel | None = None, rig: Rig | None = None,
             sets: int = 10, tracker_points: int = 50, progress: Callable[[str], None] | None = None,
             planned: bool = True) -> DemoResult:
    """Simulate the default session and calibrate/validate it with each method; with ``planned``,
    also combined on the planned session (row ``combined-planned``)."""
    import time

    nominal = robot or load_robot("er3b-c30")
    rig = rig or default_rig()
    say = progress or (lambda _msg: None)
    timings = {}
    t0 = time.perf_counter()
    say("simulating the PEC rig and the laser tracker")
    sim = simulate(nominal, rig, errors="paper-table1", sets=sets, seed=seed, tracker_points=tracker_points)
    timings["simulate"] = time.perf_counter() - t0
    session = Session.from_simulation(sim, nominal_id="er3b-c30")
    psd_session = Session.from_simulation(sim, tracker=False, nominal_id="er3b-c30")
    the_floors = floors(sim)
    floor_mm = the_floors.mean("noise")
    work = (sim.tracker.q, "the validation points")
    results = {}
    for m in methods:
        say(f"calibrating with {m}")
        t0 = time.perf_counter()
        cal = calibrate(psd_session if m in PSD_ONLY else session, m, workspace=work)
        timings[m] = time.perf_counter() - t0
        results[m] = MethodResult(m, cal, validate(nominal, cal.model, sim.tracker,
                                                   calibrated_tool_mm=cal.extra.get("tracker_tool_mm")),
                                  floor_mm=floor_mm)
    planned_sim = None
    if planned:
        from .planning import shipped_plan

        say("simulating the planned session (the plan perigon plan makes for this robot and rig)")
        t0 = time.perf_counter()
        plan = shipped_plan(nominal, rig, sets)
        planned_sim = simulate(nominal, rig, errors="paper-table1", seed=seed, tracker_points=tracker_points,
                               plan=plan)
        ses = Session.from_simulation(planned_sim, tracker=False, nominal_id="er3b-c30")
        say("calibrating with combined on the planned session")
        cal = calibrate(ses, "combined", workspace=(planned_sim.tracker.q, "the validation points"))
        timings[PLANNED] = time.perf_counter() - t0
        results[PLANNED] = MethodResult(PLANNED, cal, validate(nominal, cal.model, planned_sim.tracker),
                                        floor_mm=floors(planned_sim).mean("noise"))
    return DemoResult(simulation=sim, rig=rig, results=results, seed=seed, timings_s=timings, floors=the_floors,
                      noise_floor_mm=noise_floor(sim), planned=planned_sim)


def preset_errors(sim: Simulation) -> dict[str, float]:
    """Truth minus nominal per parameter, in file units (mm / deg)."""
    names = sim.nominal.param_names()
    d = sim.world.robot.vector() - sim.nominal.vector()
    return {n: (float(v) if sim.nominal.is_length(n) else math.degrees(v)) for n, v in zip(names, d)}


def demo_rows_text(result: DemoResult) -> tuple[list[str], list[list]]:
    """The demo's table: mean errors [mm] before and after, after base and TCP fit (the figure to
    read) and after the base fit only."""
    headers = ["method", "before (mm)", "after (mm)", "reduction (%)", "before, base fit (mm)",
               "after, base fit (mm)", "parameters identified", "x noise floor"]
    rows = []
    for r in result.table():
        rows.append([r["method"], r["before_tool_mm"], r["after_tool_mm"], f"{r['tool_reduction_pct']:.1f}",
                     r["before"]["mean_mm"], r["after"]["mean_mm"], r["parameters_identified"],
                     "-" if r["floor_ratio"] is None else f"{r['floor_ratio']:.2f}"])
    if result.floors is not None:
        for name in ("noise", "beam", "mounting"):
            f = result.floors.values[name]
            rows.append([f"floor: {name}", "-", f["registered_tool"]["mean_mm"], "-", "-", f["registered"]["mean_mm"],
                         "-", f"{f['registered_tool']['mean_mm'] / result.floors.mean('noise'):.2f}"])
    return headers, rows


def noise_floor(sim: Simulation) -> float:
    """Mean registered error [mm] of the TRUE robot at the validation points: what the tracker's
    noise and the robot's repeatability leave even for a perfect model."""
    return float(np.mean(validate(sim.nominal, sim.world.robot, sim.tracker).errors["registered"]["calibrated"]))


# ---------------------------------------------------------------------- the paper's section IV

#: paper Table 1, "identified errors" column (mm, deg); starred parameters are absent
PAPER_TABLE1_IDENTIFIED = {
    "a1": 0.247, "alpha1": 0.039, "d1": 0.563, "theta1": 0.042,
    "a2": 0.199, "alpha2": -0.051, "theta2": 0.019,
    "a3": 0.142, "alpha3": 0.048, "d3": 0.565, "theta3": 0.076,
    "a4": -0.203, "d4": 0.338,
    "a5": -0.651, "d5": -0.561,
    "a6": 0.202, "d6": 0.262,
}
#: paper section IV-B and Table 6 (mm)
PAPER_COMPENSATION = {"before": (0.953, 1.164), "pec": (0.211, 0.326)}
PAPER_TABLE6 = {"before": (0.953, 1.164), "radius": (0.299, 0.439), "pec": (0.218, 0.337)}


@dataclass
class Reproduction:
    demo: DemoResult          # the simulation and the pec, radius, pec-paper calibrations

    def table1(self) -> list[dict]:
        """Preset vs identified error per Table 1 parameter, ours beside the paper's."""
        preset = preset_errors(self.demo.simulation)
        pec = self.demo.results["pec"].calibration
        rows = {r["name"]: r for r in pec.robot_rows()}
        reasons = dict(pec.dropped())
        out = []
        for name in ("a1", "alpha1", "d1", "theta1", "a2", "alpha2", "d2", "theta2", "a3", "alpha3", "d3", "theta3",
                     "a4", "alpha4", "d4", "theta4", "a5", "alpha5", "d5", "theta5", "a6", "alpha6", "d6", "theta6"):
            r = rows.get(name)
            paper = PAPER_TABLE1_IDENTIFIED.get(name)
            ours = r["delta"] if r and r["status"] != "unidentifiable" else None
            out.append({"name": name, "unit": "mm" if RobotModel.is_length(name) else "deg",
                        "preset": preset[name], "paper_identified": paper,
                        "paper_deviation": None if paper is None else paper - preset[name],
                        "perigon_identified": ours, "perigon_std": r["std"] if r else None,
                        "perigon_deviation": None if ours is None else ours - preset[name],
                        "why_not": None if ours is not None else reasons.get(name, "not a candidate")})
        return out

    def compensation(self) -> dict:
        row = self.demo.results["pec"].row()
        return {"perigon": {"before": row["before"], "after": row["after"]},
                "paper": {"before": {"mean_mm": PAPER_COMPENSATION["before"][0], "max_mm": PAPER_COMPENSATION["before"][1]},
                          "after": {"mean_mm": PAPER_COMPENSATION["pec"][0], "max_mm": PAPER_COMPENSATION["pec"][1]}}}

    def table6(self) -> list[dict]:
        rows = []
        before = self.demo.results["pec"].row()["before"]
        rows.append({"row": "before calibration", "perigon_mean_mm": before["mean_mm"], "perigon_max_mm": before["max_mm"],
                     "paper_mean_mm": PAPER_TABLE6["before"][0], "paper_max_mm": PAPER_TABLE6["before"][1]})
        for m, label in (("radius", "geometric radius constraint"), ("pec", "principle of Perigon Error Close"),
                         ("pec-paper", "printed eqs. (10)-(14)"),
                         ("combined", "perigon combined (full rig, beyond the paper)")):
            r = self.demo.results[m].row()
            paper = PAPER_TABLE6.get(m)
            rows.append({"row": label, "method": m, "perigon_mean_mm": r["after"]["mean_mm"],
                         "perigon_max_mm": r["after"]["max_mm"],
                         "paper_mean_mm": paper[0] if paper else None, "paper_max_mm": paper[1] if paper else None,
                         "converged": r["converged"]})
        return rows


def run_reproduce(*, seed: int = 0, progress: Callable[[str], None] | None = None) -> Reproduction:
    """The paper's section IV in simulation: pec, radius and the printed equations (pec-paper)."""
    return Reproduction(run_demo(seed=seed, methods=("pec", "radius", "pec-paper", "combined"), progress=progress))
