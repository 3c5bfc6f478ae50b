"""Accuracy on robots that are not the paper's example (issue 12's targets), printed, not asserted.

Every figure is measured on seeded random robots: the ER3B-C30 with every DH length off by a uniform
+-0.3 mm and every angle by a uniform +-0.05 deg (`perigon simulate --errors random`,
perigon.sim.world.random_robot), each with its own laser mounting error (offset uniform +-0.2 mm,
tilt uniform +-0.1 deg per axis), 10 sets, 50 held-out tracker points; and on the paper's Table 1.
The laser mounting and d6 are unknown to every method. Seeds: ``SEEDS`` (not those of the tests).

Errors are mean position errors [mm] at the validation points, in the three frames of
perigon.validate: "registered" (base frame fitted) and "tool" (base frame and TCP fitted: the figure
a user lives with). The noise floor (the true robot) is about 0.023 mm.

Rows:
* combined on the default `perigon plan` session (10 sets), on every draw (target <= 0.040 mm);
* pec, radius, combined on the paper's plan: mean reduction and how many draws were made worse,
  with the guard (perigon.guard, the default) and without it (--guard 0); and without any noise
  (session and tracker: "perfect data"), --guard 0: what the plan itself lets the method reach; and
  with --guard-risk all (the guard counting the doubt of the parameters only the prior determines);
* the predicted after-calibration error (from the covariances alone) against the measured one: the
  expected RMS within +-30 %, and the predicted 90 % interval holding it;
* tracker with a reflector at (20, -10, 60) mm in the flange frame, unknown (target <= 0.03 mm);
* combined on the planned session with the plate radius 5 um off rig.toml and PSD1 0.05 mm off the
  table axis, and with the table placed 0.5 mm / 0.05 deg (sigma) away from where the plan says;
* the paper's Table 1 robot on the planned session;
* combined on the planned session with the plate radius 5, 10, 20, 50 um off (how well R must be known),
  and 5 um off with rig.toml saying R is known to 5 um (table.radius_sd_um: the prediction counts it);
* the worst planned draw's robot again with 50 other noise draws: is the worst draw its robot or its noise?

The guard's form was chosen looking at seeds 100-139 and its threshold looking at those and at seeds
200-239 (``--first-seed 200``; the README quotes both): neither is a blind test of it.

Run:  python benchmarks/bench_accuracy.py [--draws N] [--first-seed S] [--json]
"""
from __future__ import annotations

import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from perigon.calibrate import Session, calibrate
from perigon.model import load_robot
from perigon.planning import plan_poses
from perigon.predict import rms_draws
from perigon.rig import default_rig
from perigon.sim.run import simulate
from perigon.sim.world import NoiseSettings, random_robot
from perigon.validate import validate

SEEDS = tuple(range(100, 140))
ROBOT = "er3b-c30"
REFLECTOR_MM = (20.0, -10.0, 60.0)


def laser_error(seed: int) -> dict:
    """The draw's laser mounting error: offset U(+-0.2) mm, tilt U(+-0.1) deg per axis."""
    rng = np.random.default_rng([seed, 5])
    return {"laser_offset_mm": tuple(rng.uniform(-0.2, 0.2, 2)), "laser_tilt_deg": tuple(rng.uniform(-0.1, 0.1, 2))}


@dataclass
class Outcome:
    before_reg: float
    after_reg: float
    before_tool: float
    after_tool: float
    after_tool_rms: float
    predicted_tool_rms: float
    floor_tool: float
    predicted_tool_interval: tuple[float, float]   # 90 % interval of the RMS after base and TCP fit [mm]
    ideal_within_30pct: float    # probability that the expected RMS is within 30 % of one robot's (posterior)


def run_one(nominal, rig, method: str, seed: int, *, plan=None, errors: str = "random", world: dict | None = None,
            tracker: bool = False, noise_seed: int | None = None, guard: float | None = None,
            noise: NoiseSettings | None = None, guard_risk: str | None = None, robot_id: str = ROBOT) -> Outcome:
    """One draw: the robot and laser mounting of ``seed``, the noise (and validation points) of
    ``noise_seed`` (default: the same seed); ``robot_id``: the built-in robot ``nominal`` is."""
    options = dict(laser_error(seed))
    options.update(world or {})
    sim = simulate(nominal, rig, errors=errors, sets=10, seed=seed if noise_seed is None else noise_seed, plan=plan,
                   world_options=options, noise=noise or NoiseSettings())
    session = Session.from_simulation(sim, tracker=tracker, nominal_id=robot_id)
    kw = {} if guard is None else {"guard": guard}
    if guard_risk is not None:
        kw["guard_risk"] = guard_risk
    cal = calibrate(session, method, workspace=(sim.tracker.q, "the validation points"), **kw)
    # the user's nominal reflector offset is its drawing's (here the true one); the calibrated model
    # brings its own estimate, as `perigon validate` takes it from the model file
    pred = cal.extra["predicted"]
    _, post = cal.robot_covariances()
    draws = rms_draws(cal.model, post, sim.tracker.q, cal.withheld, math.hypot(pred["noise_floor_mm"], pred["unexplained_mm"]))
    v = validate(nominal, cal.model, sim.tracker, tool_mm=sim.world.tracker_tool_mm,
                 calibrated_tool_mm=cal.extra.get("tracker_tool_mm")).summary()
    floor = validate(nominal, sim.world.robot, sim.tracker, tool_mm=sim.world.tracker_tool_mm).summary()
    return Outcome(v["registered"]["nominal"]["mean_mm"], v["registered"]["calibrated"]["mean_mm"],
                   v["registered_tool"]["nominal"]["mean_mm"], v["registered_tool"]["calibrated"]["mean_mm"],
                   v["registered_tool"]["calibrated"]["rms_mm"], cal.extra["predicted"]["after_tool_mm"],
                   floor["registered_tool"]["calibrated"]["mean_mm"],
                   tuple(pred["after_tool_interval_mm"]),
                   float(np.mean(np.abs(pred["after_tool_mm"] / draws - 1.0) <= 0.30)))


def summarise(outs: list[Outcome]) -> dict:
    b_reg = np.array([o.before_reg for o in outs])
    a_reg = np.array([o.after_reg for o in outs])
    b_tool = np.array([o.before_tool for o in outs])
    a_tool = np.array([o.after_tool for o in outs])
    red_reg = 100 * (1 - a_reg / b_reg)
    red_tool = 100 * (1 - a_tool / b_tool)
    ratio = np.array([o.predicted_tool_rms / o.after_tool_rms for o in outs])
    return {"draws": len(outs),
            "after_tool_mm": [float(v) for v in a_tool], "after_reg_mm": [float(v) for v in a_reg],
            "after_tool_max_mm": float(a_tool.max()), "after_tool_mean_mm": float(a_tool.mean()),
            "reduction_reg_pct_mean": float(red_reg.mean()), "reduction_tool_pct_mean": float(red_tool.mean()),
            "worse_reg": int(np.sum(red_reg < 0)), "worse_tool": int(np.sum(red_tool < 0)),
            "worst_reg_pct": float(red_reg.min()), "worst_tool_pct": float(red_tool.min()),
            "predicted_over_measured": [float(v) for v in ratio],
            "predicted_within_30pct": int(np.sum(np.abs(ratio - 1) <= 0.30)),
            "ideal_within_30pct": float(sum(o.ideal_within_30pct for o in outs)),
            "interval_holds": int(sum(o.predicted_tool_interval[0] <= o.after_tool_rms <= o.predicted_tool_interval[1]
                                      for o in outs)),
            "noise_floor_tool_mm": float(np.mean([o.floor_tool for o in outs]))}


def run(draws: int = len(SEEDS), progress=None, first_seed: int | None = None) -> dict:
    say = progress or (lambda _m: None)
    nominal = load_robot(ROBOT)
    rig = default_rig()
    seeds = SEEDS[:draws] if first_seed is None else tuple(range(first_seed, first_seed + draws))
    t0 = time.perf_counter()
    say("planning the default session (perigon plan, 10 sets)")
    planned = plan_poses(nominal, rig, n_sets=10).plan
    t_plan = time.perf_counter() - t0
    out = {"robot": ROBOT, "seeds": list(seeds), "plan_s": t_plan, "rows": {}}

    def row(name, method, rig_file=None, **kw):
        t = time.perf_counter()
        outs = [run_one(nominal, rig_file or rig, method, s, **kw) for s in seeds]
        out["rows"][name] = {**summarise(outs), "method": method, "seconds": time.perf_counter() - t}
        say(f"{name}: done")

    row("combined, planned", "combined", plan=planned)
    for m in ("pec", "radius", "combined"):
        row(f"{m}, paper plan", m)
    for m in ("pec", "radius", "combined"):
        row(f"{m}, paper plan, no guard (--guard 0)", m, guard=0.0)
    for m in ("pec", "radius", "combined"):
        row(f"{m}, paper plan, perfect data (--guard 0)", m, guard=0.0, noise=NoiseSettings.off())
    for m in ("pec", "radius", "combined"):
        row(f"{m}, paper plan, --guard-risk all", m, guard_risk="all")
    row("tracker, reflector (20, -10, 60) mm unknown", "tracker", world={"tracker_tool_mm": REFLECTOR_MM},
        tracker=True)
    row("combined, planned, R 5 um off, PSD1 0.05 mm off axis", "combined", plan=planned,
        world={"radius_error_mm": 0.005, "psd1_offset_mm": (0.05, 0.0)})
    row("combined, planned, table 0.5 mm / 0.05 deg off the plan", "combined", plan=planned,
        world={"placement_error_mm": 0.5, "placement_tilt_deg": 0.05})
    t1 = [run_one(nominal, rig, "combined", 0, plan=planned, errors="paper-table1")]
    out["rows"]["combined, planned, paper Table 1 (seed 0)"] = {**summarise(t1), "method": "combined"}
    for um in RADIUS_ERRORS_UM:
        row(f"combined, planned, R {um:g} um off", "combined", plan=planned, world={"radius_error_mm": um / 1000})
    row("combined, planned, R 5 um off, rig.toml says +-5 um", "combined", plan=planned,
        rig_file=replace(rig, radius_sd_mm=0.005), world={"radius_error_mm": 0.005})
    out["noise_study"] = noise_study(nominal, rig, planned, out["rows"]["combined, planned"], seeds)
    say("noise study: done")
    return out


#: plate radius errors of the R rows [um]: how well R must be known
RADIUS_ERRORS_UM = (5.0, 10.0, 20.0, 50.0)
#: other noise draws of the worst planned robot (seeds NOISE_SEED0, NOISE_SEED0 + 1, ...)
NOISE_DRAWS = 50
NOISE_SEED0 = 10_000


def noise_study(nominal, rig, planned, planned_row: dict, seeds=SEEDS, robot_id: str = ROBOT) -> dict:
    """Is the worst planned draw its robot or its noise? The same true robot and laser mounting
    again, with `NOISE_DRAWS` other draws of the noise (and of the validation points)."""
    worst = int(np.argmax(planned_row["after_tool_mm"]))
    seed = seeds[worst]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "robot.toml"
        random_robot(nominal, seed).save(path)
        a = np.array([run_one(nominal, rig, "combined", seed, plan=planned, errors=str(path),
                              noise_seed=NOISE_SEED0 + k, robot_id=robot_id).after_tool for k in range(NOISE_DRAWS)])
    return {"seed": seed, "after_tool_mm": planned_row["after_tool_mm"][worst], "draws": NOISE_DRAWS,
            "mean_mm": float(a.mean()), "p90_mm": float(np.quantile(a, 0.9)), "max_mm": float(a.max()),
            "above_0.040": int(np.sum(a > 0.040))}


def render(res: dict) -> str:
    lines = [f"random robots ({len(res['seeds'])} draws, seeds {res['seeds'][0]}..{res['seeds'][-1]}): every DH "
             "length +-0.3 mm, every angle +-0.05 deg, laser mounting +-0.2 mm / +-0.1 deg, d6 and the mounting "
             "unknown; 10 sets, 50 held-out tracker points; mean errors in mm; 'tool' = after base and TCP fit "
             f"(the figure to read), 'reg' = after base fit; planning took {res['plan_s']:.1f} s",
             f"{'row':<56} {'tool after, each draw (mm)':<28} {'mean':>6} {'max':>6} {'red. reg':>9} {'red. tool':>9} "
             f"{'worse reg/tool':>14} {'worst':>7} {'pred. +-30%':>11} {'ideal':>5} {'90% int.':>8}"]
    for name, r in res["rows"].items():
        each = " ".join(f"{v:.3f}" for v in r["after_tool_mm"])
        if len(each) > 27:
            each = f"{min(r['after_tool_mm']):.3f} .. {max(r['after_tool_mm']):.3f}"
        lines.append(f"{name:<56} {each:<28} {r['after_tool_mean_mm']:6.3f} {r['after_tool_max_mm']:6.3f} {r['reduction_reg_pct_mean']:8.1f}% "
                     f"{r['reduction_tool_pct_mean']:8.1f}% {r['worse_reg']:>6}/{r['worse_tool']:<7} "
                     f"{min(r['worst_reg_pct'], r['worst_tool_pct']):6.1f}% "
                     f"{r['predicted_within_30pct']:>5}/{r['draws']:<5} {r['ideal_within_30pct']:5.1f} "
                     f"{r['interval_holds']:>5}/{r['draws']}")
    floor = np.mean([r["noise_floor_tool_mm"] for name, r in res["rows"].items() if "perfect data" not in name])
    lines.append(f"noise floor (the true robot, after base and TCP fit): {floor:.3f} mm; 'worst' = the smallest "
                 "reduction over the draws (negative: made worse); 'pred.' = draws where the predicted RMS error "
                 "after base and TCP fit (from the covariances alone) is within 30 % of the measured RMS; 'ideal' = how many "
                 "draws a prediction that knows the posterior exactly would get so, expected (the sum over the draws of "
                 "the probability that the expected RMS lies within 30 % of one robot's); '90% int.' = draws where the "
                 "predicted 90 % interval of that RMS holds the measured one")
    ns = res.get("noise_study")
    if ns:
        lines.append(f"the worst planned draw (seed {ns['seed']}, {ns['after_tool_mm']:.3f} mm) again with {ns['draws']} "
                     f"other noise draws (same robot and laser mounting): mean {ns['mean_mm']:.3f} mm, 90th percentile "
                     f"{ns['p90_mm']:.3f} mm, max {ns['max_mm']:.3f} mm, above 0.040 mm on {ns['above_0.040']} of "
                     f"{ns['draws']}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    draws = len(SEEDS)
    if "--draws" in argv:
        draws = int(argv[argv.index("--draws") + 1])
    first = int(argv[argv.index("--first-seed") + 1]) if "--first-seed" in argv else None
    res = run(draws, progress=lambda m: print(m, file=sys.stderr, flush=True), first_seed=first)
    print(json.dumps(res, indent=2) if "--json" in argv else render(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
