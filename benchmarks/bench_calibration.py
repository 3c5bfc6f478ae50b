"""Benchmark: the same 50-point laser-tracker calibration solved by perigon and by its peers.

Same robot (ER3B-C30, paper Table 3), same true errors (paper Table 1), same 50 calibration points
and the same 50 held-out validation points with the same noise (`perigon.sim.run.simulate(...,
tracker_points=50)`: `sim.tracker_calibration`, `sim.tracker`). Each tool estimates the tracker
frame and the kinematic parameters from the calibration points; each calibrated model is judged on
the held-out points after a best-fit rigid registration (the figure `perigon validate` prints as
"registered"). Timings are the best of N runs of the whole solve (for perigon:
`perigon.calibrate.calibrate(..., "tracker")`, i.e. constraints, identifiability selection,
Levenberg-Marquardt and covariance).

Each peer runs in its own venv (their requirements conflict: pybotics needs numpy < 2, FIGAROH
pin 4 and numpy >= 2), as a driver in benchmarks/peers/ that needs no perigon: this script writes
the data to a file, the driver solves and prints its predictions, this script scores them.

* pybotics (peers/pybotics_tracker.py): modified DH only, so the ER3B-C30's standard DH table is
  rewritten as the equivalent MDH chain (link i carries alpha_{i-1}, a_{i-1}, theta_i, d_i; the
  last a, alpha go into the tool transform) and its FK is checked against perigon's nominal FK to
  1e-6 mm before its time counts. Solved as pybotics documents it, 26 unknowns.
* FIGAROH (peers/figaroh_tracker.py): its BaseCalibration with a position cost and its unified
  YAML configuration (full_params; unknown base frame and reflector offset), on a Pinocchio model
  of the same DH chain.

  python3 -m venv /work/venvs/pybotics && /work/venvs/pybotics/bin/pip install pybotics
  python3 -m venv /work/venvs/figaroh && /work/venvs/figaroh/bin/pip install figaroh==1.0.2
  python benchmarks/bench_calibration.py --pybotics-python /work/venvs/pybotics/bin/python \
      --figaroh-python /work/venvs/figaroh/bin/python

Without those options each peer is tried with this interpreter (and reported "not installed" when
it is missing). Also prints the peak resident memory of `perigon demo` (run as a subprocess).
Targets: perigon at least 20x faster than each peer with a held-out error no worse; `perigon demo`
peak RSS <= 500 MB. Run: python benchmarks/bench_calibration.py [--repeats N] [peer options]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perigon import kinematics, predict
from perigon.calibrate import Session, calibrate
from perigon.constraints.tracker import kabsch
from perigon.model import RobotModel, load_robot
from perigon.rig import default_rig
from perigon.sim.run import Simulation, simulate
from perigon.validate import validate

SPEED_TARGET = 20.0
MEMORY_TARGET_MB = 500.0


@dataclass
class Row:
    tool: str
    time_ms: float | None
    mean_mm: float | None
    max_mm: float | None
    note: str = ""


def best_of(fn, repeats: int) -> tuple[float, object]:
    out = fn()
    best = math.inf
    for _ in range(repeats):
        kinematics.clear_caches()           # each repeat computes as on new data, not from kept answers
        predict.clear_caches()
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def registered_errors(predicted: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """Distances [mm] after the best-fit rigid registration of measured onto predicted points."""
    r, t = kabsch(measured, predicted)
    return np.linalg.norm(measured @ r.T + t - predicted, axis=1)


# ---------------------------------------------------------------------------------------------- perigon


def run_perigon(sim: Simulation, repeats: int) -> Row:
    session = Session(nominal=sim.nominal, nominal_id="er3b-c30", tracker=sim.tracker_calibration)
    seconds, cal = best_of(lambda: calibrate(session, "tracker"), repeats)
    # scored like the peers: the calibrated model with its own estimate of the reflector offset
    tool = cal.nuisance().get("tracker_tool", {})
    tool_mm = tuple(tool.get(f"tool_{c}_mm", 0.0) for c in "xyz")
    err = validate(sim.nominal, cal.model, sim.tracker, calibrated_tool_mm=tool_mm).errors["registered"]["calibrated"]
    return Row("perigon", seconds * 1e3, float(err.mean()), float(err.max()),
               f"best of {repeats}; {len(cal.free_names())} robot parameters + tracker frame and reflector")


# ---------------------------------------------------------------------------------------------- pybotics


def mdh_from_dh(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """Equivalent modified-DH table (n, 4) [alpha, a, theta, d] (pybotics' column order, rad, mm)
    and tool transform of a standard-DH model without beta: prod_i Rz Tz Tx Rx equals
    prod_i (Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)) . Tx(a_n) Rx(alpha_n)."""
    assert model.convention == "dh" and not np.any(model.params[:, 4]), "DH without beta only"
    a, alpha, d, theta = (model.params[:, k] for k in range(4))
    n = model.n_joints
    mdh = np.zeros((n, 4))
    mdh[1:, 0], mdh[1:, 1] = alpha[:-1], a[:-1]
    mdh[:, 2], mdh[:, 3] = theta, d
    ca, sa = math.cos(alpha[-1]), math.sin(alpha[-1])
    tool = np.array([[1, 0, 0, a[-1]], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1.0]])
    return mdh, tool


PEERS = Path(__file__).resolve().parent / "peers"


def run_peer(tool: str, module: str, python: str, sim: Simulation, repeats: int, extra: dict) -> Row:
    """Run peers/<module>.py with the peer's interpreter on the benchmark's data; score its predictions."""
    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "data.npz")
        np.savez(data, q_cal=sim.tracker_calibration.q, xyz_cal=sim.tracker_calibration.xyz, q_val=sim.tracker.q,
                 **extra)
        res = subprocess.run([python, str(PEERS / f"{module}.py"), data, str(repeats)], capture_output=True,
                             text=True, timeout=1800)
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["no output"])[-1]
        if "ModuleNotFoundError" in last or "ImportError" in last:
            return Row(tool, None, None, None, f"not installed for {python}: {last}")
        return Row(tool, None, None, None, f"failed: {last}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if out.get("fk_gap_mm", 0.0) > 1e-6:
        return Row(tool, None, None, None, f"FK DISAGREES with perigon's by {out['fk_gap_mm']:.3g} mm; not timed")
    err = registered_errors(np.asarray(out["predicted_mm"]), sim.tracker.xyz)
    note = f"{out['version']}; best of {out['runs']}; {out['n_params']} unknowns" + (
        "" if out["converged"] else "; NOT converged")
    return Row(tool, out["time_ms"], float(err.mean()), float(err.max()), note)


def run_pybotics(sim: Simulation, repeats: int, python: str) -> Row:
    mdh, tool = mdh_from_dh(sim.nominal)
    q_check = np.random.default_rng(1).uniform(-np.pi, np.pi, (200, sim.nominal.n_joints))
    return run_peer("pybotics", "pybotics_tracker", python, sim, max(1, repeats // 3),
                    {"mdh": mdh, "tool": tool, "q_check": q_check, "p_check": sim.nominal.fk(q_check)[:, :3, 3]})


def run_figaroh(sim: Simulation, repeats: int, python: str) -> Row:
    return run_peer("FIGAROH", "figaroh_tracker", python, sim, max(1, repeats // 3), {"params": sim.nominal.params})


# ---------------------------------------------------------------------------------------------- memory


def demo_peak_rss_mb() -> float:
    """Peak RSS [MB] of `perigon demo` in a child process (ru_maxrss of the children, kB on Linux)."""
    with tempfile.TemporaryDirectory() as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        res = subprocess.run([sys.executable, "-c", "import sys; from perigon.cli import main; "
                              "sys.exit(main(sys.argv[1:]))", "demo", "--out", os.path.join(tmp, "demo")],
                             capture_output=True, text=True, timeout=600)
        if res.returncode != 0:
            raise RuntimeError(f"perigon demo failed: {res.stderr}")
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    if peak <= before:
        print(f"note: an earlier child process used more memory ({before / 1024:.0f} MB); figure is an upper bound")
    scale = 1.0 / 1024 / 1024 if sys.platform == "darwin" else 1.0 / 1024
    return peak * scale


# ---------------------------------------------------------------------------------------------- main


def fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per tool (peers: a third)")
    parser.add_argument("--pybotics-python", default=sys.executable, help="interpreter of pybotics' venv")
    parser.add_argument("--figaroh-python", default=sys.executable, help="interpreter of FIGAROH's venv")
    args = parser.parse_args(argv)

    rss = demo_peak_rss_mb()                        # first: before any other child process
    nominal = load_robot("er3b-c30")
    sim = simulate(nominal, default_rig(), errors="paper-table1", sets=10, seed=0, tracker_points=50)
    before = validate(nominal, nominal, sim.tracker).errors["registered"]["calibrated"]
    rows = [run_perigon(sim, args.repeats), run_pybotics(sim, args.repeats, args.pybotics_python),
            run_figaroh(sim, args.repeats, args.figaroh_python)]
    ref = rows[0]

    print("laser-tracker calibration: ER3B-C30, paper Table 1 errors, 50 calibration + 50 held-out points, seed 0")
    print(f"held-out registered error of the nominal model: mean {before.mean():.4f} mm, max {before.max():.4f} mm")
    print()
    print(f"| {'tool':9} | {'solve (ms, best of N)':>21} | {'held-out mean (mm)':>18} | {'held-out max (mm)':>17} "
          f"| {'time / perigon':>14} | {'mean / perigon':>14} |")
    print(f"|{'-' * 11}|{'-' * 23}|{'-' * 20}|{'-' * 19}|{'-' * 16}|{'-' * 16}|")
    for r in rows:
        ratio = None if r.time_ms is None else r.time_ms / ref.time_ms
        err_ratio = None if r.mean_mm is None else r.mean_mm / ref.mean_mm
        ratio_text = "-" if ratio is None else f"{ratio:.1f}x"
        print(f"| {r.tool:9} | {fmt(r.time_ms, '.1f'):>21} | {fmt(r.mean_mm, '.4f'):>18} | {fmt(r.max_mm, '.4f'):>17} "
              f"| {ratio_text:>14} | {fmt(err_ratio, '.2f'):>14} |")
    print()
    for r in rows:
        if r.note:
            print(f"{r.tool}: {r.note}")
    print()
    for r in rows[1:]:
        if r.time_ms is None:
            print(f"target vs {r.tool}: not measured ({r.note.split(':')[0]})")
            continue
        speed = r.time_ms / ref.time_ms
        no_worse = ref.mean_mm <= r.mean_mm and ref.max_mm <= r.max_mm
        verdict = "met" if speed >= SPEED_TARGET and no_worse else "MISSED"
        print(f"target vs {r.tool}: perigon {speed:.1f}x faster (target >= {SPEED_TARGET:g}x), held-out error "
              f"{'no worse' if no_worse else 'WORSE'} (mean and max): {verdict}")
    print(f"perigon demo peak RSS: {rss:.0f} MB (target <= {MEMORY_TARGET_MB:g} MB): "
          f"{'met' if rss <= MEMORY_TARGET_MB else 'MISSED'}")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    np.seterr(all="ignore")
    main()
