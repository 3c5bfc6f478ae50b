"""Benchmark: accuracy on every built-in robot, not only the paper's ER3B-C30 (printed, not asserted).

For each robot of `perigon robots` (er3b-c30, abb-irb120, ur5e): the default rig, a default
`perigon plan` session of 10 sets planned for that robot, and 40 seeded random robots drawn as in
`bench_accuracy.py` (every DH length off by a uniform +-0.3 mm, every angle by +-0.05 deg, a laser
mounting error of +-0.2 mm / +-0.1 deg; d6 and the mounting unknown; seeds 100-139, 50 held-out
tracker points). Rows: `combined` on the planned session; the same with rig.toml's tracker noise set to
what the simulated tracker really has at that robot's validation points (the AT960's MPE, a + b x
distance read as 2 sigma, is noisier at the farther points of a larger robot than the rig's default
0.012 mm, and a predicted interval can only hold where the noise it assumes is right); and
`combined` on the paper's plan where that plan is reachable for the robot on this rig (it was drawn
for the ER3B-C30; where a pose of it is out of reach the row says so instead of a figure).

Columns as in `bench_accuracy.py`: mean errors [mm] after base and TCP fit (the figure a user lives
with), the mean reduction, draws made worse, the expected RMS predicted within +-30 %, and the
predicted 90 % interval holding the measured RMS. Last, for each robot, its worst planned draw
again with other draws of the noise: is the worst draw its robot or its noise?

Run: python benchmarks/bench_robots.py [--draws N]
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np

from bench_accuracy import noise_study, run_one, summarise
from perigon.errors import AcquisitionError
from perigon.model import builtin_names, load_robot
from perigon.planning import plan_poses
from perigon.rig import default_rig
from perigon.sim.run import simulate
from perigon.sim.tracker import tracker_sigma_mm

SEED0 = 100


def simulated_tracker_sigma_mm(nominal, rig, plan, seeds) -> float:
    """RMS per-axis noise [mm] of the simulated tracker (perigon.sim.tracker.tracker_sigma_mm) at the
    validation points of the first draw."""
    sim = simulate(nominal, rig, errors="random", sets=10, seed=seeds[0], plan=plan)
    p = nominal.fk(sim.tracker.q)[:, :3, 3]
    return float(np.sqrt(np.mean(tracker_sigma_mm(sim.world.noise, p) ** 2)))


def rows_for(robot: str, draws: int) -> tuple[list[tuple[str, dict | str]], dict]:
    """[(row name, summary or the reason it has none)] of one robot, and the noise study of its worst
    planned draw (`bench_accuracy.noise_study`: the same robot with other noise draws)."""
    nominal, rig = load_robot(robot), default_rig()
    planned = plan_poses(nominal, rig, n_sets=10).plan
    seeds = range(SEED0, SEED0 + draws)
    sigma = simulated_tracker_sigma_mm(nominal, rig, planned, seeds)
    told = replace(rig, noise=replace(rig.noise, tracker_sigma_mm=sigma))
    out: list[tuple[str, dict | str]] = []
    for name, plan, rig_file in (("combined, planned", planned, rig),
                                 (f"  same, rig.toml tracker {sigma:.4f} mm", planned, told),
                                 ("combined, paper plan", None, rig)):
        try:
            outs = [run_one(nominal, rig_file, "combined", s, plan=plan, robot_id=robot) for s in seeds]
        except AcquisitionError as exc:
            out.append((name, f"not reachable on this rig: {exc}"))
            continue
        out.append((name, summarise(outs)))
    study = noise_study(nominal, rig, planned, out[0][1], tuple(seeds), robot_id=robot)
    return out, study


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=40, help="random robots per row (default 40)")
    args = parser.parse_args(argv)
    print(f"every built-in robot, default rig, {args.draws} random robots each (seeds {SEED0}..{SEED0 + args.draws - 1}): "
          "every DH length +-0.3 mm, every angle +-0.05 deg, laser mounting +-0.2 mm / +-0.1 deg, d6 and the "
          "mounting unknown; 10 sets, 50 held-out tracker points; mean errors [mm] after base and TCP fit")
    print(f"{'robot':<11} {'row':<35} {'after, each draw (mm)':<21} {'mean':>6} {'max':>6} {'> 0.040':>7} "
          f"{'reduction':>9} {'worse':>5} {'worst':>7} {'pred. +-30%':>11} {'90% int.':>8} {'floor':>6} {'s':>5}")
    studies = []
    for robot in builtin_names():
        t0 = time.perf_counter()
        rows, study = rows_for(robot, args.draws)
        studies.append((robot, study))
        for name, r in rows:
            if isinstance(r, str):
                print(f"{robot:<11} {name:<35} {r}")
                continue
            a = np.array(r["after_tool_mm"])
            print(f"{robot:<11} {name:<35} {f'{a.min():.3f} .. {a.max():.3f}':<21} {a.mean():6.3f} {a.max():6.3f} "
                  f"{int(np.sum(a > 0.040)):>7} {r['reduction_tool_pct_mean']:8.1f}% {r['worse_tool']:>5} "
                  f"{r['worst_tool_pct']:6.1f}% "
                  f"{r['predicted_within_30pct']:>5}/{r['draws']:<5} {r['interval_holds']:>4}/{r['draws']:<3} "
                  f"{r['noise_floor_tool_mm']:6.3f} {time.perf_counter() - t0:5.0f}")
    for robot, ns in studies:
        print(f"{robot}: the worst planned draw (seed {ns['seed']}, {ns['after_tool_mm']:.3f} mm) again with "
              f"{ns['draws']} other noise draws (same robot and laser mounting): mean {ns['mean_mm']:.3f} mm, "
              f"90th percentile {ns['p90_mm']:.3f} mm, max {ns['max_mm']:.3f} mm, above 0.040 mm on "
              f"{ns['above_0.040']} of {ns['draws']}")
    print("'> 0.040' = draws above 0.040 mm (issue 12's target for the planned session); 'worst' = the smallest "
          "reduction (negative: made worse); 'pred.' = draws whose expected RMS after base and TCP fit, predicted "
          "from the covariances alone, is within 30 % of the measured; '90% int.' = draws where the predicted 90 % "
          "interval holds the measured RMS; 'floor' = the true robot's mean error (noise floor); s = seconds so far")
    return 0


if __name__ == "__main__":
    sys.exit(main())
