"""Real laser-tracker data (CTU Motoman + Leica, examples/ctu-motoman): held-out accuracy per model.

Prints, for each model (geometric, and each parameter group beyond geometry added, see
`perigon.modelgroups`), the RMS position error on held-out poses after the base and TCP fit
(the figure to read), on these splits of the main set (587 poses, pose 13 left out as the
outlier the calibration names):

* ``thirds``: the documented split of examples/ctu-motoman (every third pose in acquisition
  order held out: 195 held out, 391 calibration); also the absolute figure (the calibration's
  tracker frame and reflector) and the one after the base fit;
* ``3-fold``: each of the three interleaved thirds of the 586 poses held out in turn (RMS over all);
* ``stable``: only poses from 114 on (after the tracker frame settled, see the README), thirds;
* ``random``: 5 seeded random 400 / 186 splits (median and max of the held-out RMS).

Then the repeatability floor measured on the ``leica_rep_*`` sets (the same pose approached about
20 times): ISO 9283 RP and the RMS scatter about the barycentre, per set. Timings are wall-clock
on a shared machine (noisy).

    python benchmarks/bench_ctu.py [--quick]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from perigon.calibrate import Session
from perigon.iso9283 import pose_repeatability
from perigon.model import load_robot
from perigon.modelgroups import calibrate_tracker
from perigon.report.calibration import held_out
from perigon.trackerdata import read_tracker_data

HERE = Path(__file__).resolve().parent.parent / "examples" / "ctu-motoman"
TOOL = (41.78, -16.66, 245.0)
MODELS = [(), ("compliance",), ("harmonics",), ("compliance", "harmonics"), ("drift",), ("compliance", "drift"),
          ("compliance", "harmonics", "drift")]


def load():
    """The robot, the whole main set (pose 13 left out), and the documented split's two files."""
    robot = load_robot(HERE / "motoman-ma1400-right.toml")
    data = read_tracker_data(HERE / "data" / "updated_leica_dataset.csv", robot.n_joints,
                             joint_columns="S1,L1,U1,R1,B1,T1", angle_unit="rad", exclude="13")
    cal = read_tracker_data(HERE / "calibration-points.csv", joints=HERE / "joints.csv", length_unit="m",
                            exclude="13")
    held = read_tracker_data(HERE / "heldout-points.csv", joints=HERE / "joints.csv", length_unit="m")
    return robot, data, cal, held


def run(robot, data, train, test, groups, test_data=None):
    t0 = time.perf_counter()
    tr = data.take(train) if train is not None else data
    cal = calibrate_tracker(Session(nominal=robot, nominal_id="ctu", tracker=tr.points), groups=groups, data=tr,
                            tool_mm=TOOL, baseline=False)
    from dataclasses import replace

    model = replace(cal.model, calibration={**cal.model.calibration, "tracker_tool_start_mm": list(TOOL)})
    ho = held_out(model, robot, test_data if test_data is not None else data.take(test), tool_mm=TOOL)
    return ho, cal, time.perf_counter() - t0


def label(groups) -> str:
    return "+".join(("geometric",) + tuple(groups))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="the documented split only")
    args = ap.parse_args()
    robot, data, cal_file, held_file = load()
    n = len(data)
    order = np.argsort(data.time, kind="stable")
    rank = np.empty(n, dtype=int)
    rank[order] = np.arange(n)
    print(f"CTU main set: {n} poses (pose 13 left out), time axis {data.time_axis}; held-out RMS after base and TCP "
          "fit (mm) unless said otherwise")
    print()
    print(f"thirds (the documented split, examples/ctu-motoman: {len(cal_file)} calibration / {len(held_file)} held out)")
    print(f"{'model':40s} {'absolute':>9s} {'base fit':>9s} {'base+TCP':>9s} {'fit RMS/axis':>12s} {'time (s)':>8s}")
    for groups in MODELS:
        ho, cal, dt = run(robot, cal_file, None, None, groups, test_data=held_file)
        print(f"{label(groups):40s} {ho.rms('absolute', 'calibrated'):9.3f} {ho.rms('registered', 'calibrated'):9.3f} "
              f"{ho.rms('registered_tool', 'calibrated'):9.3f} {cal.residual_rms:12.3f} {dt:8.2f}")
    print(f"{'nominal (base and reflector fitted)':40s} {'-':>9s} {ho.rms('registered', 'nominal'):9.3f} "
          f"{ho.rms('registered_tool', 'nominal'):9.3f}")
    if args.quick:
        return
    print()
    print("3-fold (each interleaved third held out in turn; RMS over all poses)")
    for groups in MODELS:
        sq, cnt = 0.0, 0
        for k in range(3):
            t = rank % 3 == k
            ho, _, _ = run(robot, data, ~t, t, groups)
            e = ho.errors["registered_tool"]["calibrated"]
            sq += float(e @ e)
            cnt += e.size
        print(f"{label(groups):40s} {np.sqrt(sq / cnt):9.3f}")
    print()
    stable = data.time >= 114
    ts = stable & (rank % 3 == 2)
    print(f"stable period (poses from 114 on: {int((stable & ~ts).sum())} calibration / {int(ts.sum())} held out)")
    for groups in MODELS:
        if "drift" in groups:
            continue
        ho, _, _ = run(robot, data, stable & ~ts, ts, groups)
        print(f"{label(groups):40s} {ho.rms('registered_tool', 'calibrated'):9.3f}")
    print()
    print("random 400 / 186 splits, seeds 0-4 (median, max of held-out RMS)")
    for groups in MODELS:
        vals = []
        for seed in range(5):
            t = np.zeros(n, dtype=bool)
            t[np.random.default_rng(seed).choice(n, 186, replace=False)] = True
            ho, _, _ = run(robot, data, ~t, t, groups)
            vals.append(ho.rms("registered_tool", "calibrated"))
        print(f"{label(groups):40s} {np.median(vals):9.3f} {max(vals):9.3f}")
    print()
    print("repeatability floor (leica_rep_*: one pose approached repeatedly)")
    for f in sorted((HERE / "data").glob("leica_rep_*.csv")):
        import csv

        with open(f, newline="") as fh:
            rows = list(csv.DictReader(fh))
        xyz = np.array([[float(r["x_m"]), float(r["y_m"]), float(r["z_m"])] for r in rows]) * 1000.0
        arm = rows[0]["arm"]
        scatter = float(np.sqrt(np.mean(np.sum((xyz - xyz.mean(axis=0)) ** 2, axis=1))))
        print(f"  {f.name:32s} arm {'right' if arm == '1' else 'left '} {len(rows):3d} approaches: RP = "
              f"{pose_repeatability(xyz):.4f} mm, RMS about the barycentre {scatter:.4f} mm")


if __name__ == "__main__":
    main()
