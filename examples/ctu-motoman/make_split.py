"""Write the split of the CTU main set used by the README, the tests and benchmarks/bench_ctu.py.

From data/updated_leica_dataset.csv (the CTU export, unchanged) this writes, in the layout a
Leica tracker export and a robot controller's log have:

* ``calibration-points.csv`` and ``heldout-points.csv``: ``Point,X,Y,Z``, the reflector position
  in the tracker frame in metres, exactly as in the source (x_m, y_m, z_m); the point name is
  the source's pose_id;
* ``joints.csv``: ``point,q1_rad,...,q6_rad``, the right arm's joints S1, L1, U1, R1, B1, T1 of
  every pose, in radians, exactly as in the source (the unit is in the header).

The split: in acquisition order (pose_id), every third pose (the 3rd, 6th, 9th, ...) is held
out: 195 held-out poses, 392 for the calibration (pose 13 among them: see README.md).
"""
import csv
from pathlib import Path

HERE = Path(__file__).resolve().parent
JOINTS = ("S1", "L1", "U1", "R1", "B1", "T1")


def main() -> None:
    with open(HERE / "data" / "updated_leica_dataset.csv", newline="") as fh:
        rows = sorted(csv.DictReader(fh), key=lambda r: int(r["pose_id"]))
    cal = [r for i, r in enumerate(rows) if i % 3 != 2]
    held = [r for i, r in enumerate(rows) if i % 3 == 2]
    for name, part in (("calibration-points.csv", cal), ("heldout-points.csv", held)):
        with open(HERE / name, "w", newline="") as fh:
            fh.write("Point,X,Y,Z\n")
            for r in part:
                fh.write(f"{r['pose_id']},{r['x_m']},{r['y_m']},{r['z_m']}\n")
    with open(HERE / "joints.csv", "w", newline="") as fh:
        fh.write("point," + ",".join(f"q{j + 1}_rad" for j in range(6)) + "\n")
        for r in rows:
            fh.write(",".join([r["pose_id"]] + [r[c] for c in JOINTS]) + "\n")
    print(f"{len(cal)} calibration poses, {len(held)} held out, {len(rows)} in joints.csv")


if __name__ == "__main__":
    main()
