"""Time and peak memory of perigon's file readers on large inputs (issue 17: header first, streaming).

Run:  python benchmarks/bench_readers.py [--mb 200] [--points 100000] [--keep DIR]

Builds, in a temporary folder:

* a valid measurements.csv of about ``--mb`` MB (a simulated 10-set session whose sets are repeated
  with new set numbers, so every row is a real recorded pose), a copy with a wrong header, and a
  copy whose last data row duplicates an earlier one;
* a tracker.csv of ``--points`` validation points (simulated) and the calibrated model to validate.

Each case runs in a fresh process (`perigon.cli.main`, as a user runs it) and is reported with its
exit status, wall time and peak resident memory (ru_maxrss of that process). The targets of
issue 17: a bad header is refused at once (row 1) whatever the size; a 200 MB input is read in
bounded memory; `validate` on 100 000 tracker points stays under 500 MB. Times are noisy when other
jobs share the machine.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASE = """
import sys
from perigon.cli import main
sys.exit(main(sys.argv[1:]))
"""

READ = """
import sys
from perigon.errors import InputError
from perigon.measurements import read_measurements
try:
    m = read_measurements(sys.argv[1])
except InputError as exc:
    print("perigon: error:", exc, file=sys.stderr)
    sys.exit(2)
print(len(m), "rows", file=sys.stderr)
"""


#: the peak resident memory of the process's own address space (VmHWM: reset by exec, unlike
#: ru_maxrss, which a child inherits from the parent it was forked from)
PEAK = """
import atexit, sys
def _peak():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            print("VMHWM_KB", line.split()[1], file=sys.stderr)
atexit.register(_peak)
"""


def run_case(label: str, code: str, argv: list[str]) -> tuple[int, float, float, str]:
    """(exit status, seconds, peak MB, last stderr line) of one fresh process."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", PEAK + code, *argv], capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    err = proc.stderr.strip().splitlines()
    peak = [line for line in err if line.startswith("VMHWM_KB")]
    err = [line for line in err if not line.startswith("VMHWM_KB")]
    peak_mb = int(peak[-1].split()[1]) / 1024.0 if peak else float("nan")
    line = err[-1] if err else ""
    print(f"{label:<46} exit {proc.returncode:>3}  {elapsed:7.2f} s  {peak_mb:8.1f} MB  {line[:90]}", flush=True)
    return proc.returncode, elapsed, peak_mb, line


def build_measurements(folder: Path, target_mb: float) -> Path:
    from perigon.cli import main

    sim = folder / "sim"
    assert main(["simulate", "--out", str(sim), "--sets", "10", "--seed", "1", "--tracker-points", "3"]) == 0
    lines = (sim / "measurements.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    per_set = [r.split(",", 1)[1] for r in rows]          # rows without their set number
    block = len(per_set) // 10
    out = folder / "measurements.csv"
    size, set_id = len(header) + 1, 0
    with open(out, "w") as fh:
        fh.write(header + "\n")
        while size < target_mb * 1e6:
            for s in range(10):
                set_id += 1
                text = "".join(f"{set_id},{r}\n" for r in per_set[s * block:(s + 1) * block])
                fh.write(text)
                size += len(text)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=200.0, help="size of the large measurements file, MB")
    ap.add_argument("--points", type=int, default=100_000, help="tracker points for validate")
    ap.add_argument("--keep", default=None, help="build the files in this folder and keep them")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        print(f"building the inputs in {folder} ...", flush=True)
        good = build_measurements(folder, args.mb)
        n_rows = sum(1 for _ in open(good)) - 1
        bad_header = folder / "bad-header.csv"
        dup = folder / "duplicated.csv"
        with open(good) as src, open(bad_header, "w") as b, open(dup, "w") as d:
            head = src.readline()
            b.write(head.replace("station", "stat"))
            d.write(head)
            first = src.readline()
            b.write(first)
            d.write(first)
            for line in src:
                b.write(line)
                d.write(line)
            d.write(first)                                 # the last row repeats the first
        print(f"measurements.csv: {good.stat().st_size / 1e6:.0f} MB, {n_rows} rows", flush=True)

        from perigon.cli import main as cli

        trk = folder / "trk"
        t0 = time.perf_counter()
        assert cli(["simulate", "--out", str(trk), "--sets", "2", "--seed", "2",
                    "--tracker-points", str(args.points)]) == 0
        assert cli(["calibrate", str(trk), "--method", "tracker", "--out", str(trk / "model.toml")]) == 0
        print(f"tracker.csv: {args.points} points ({(trk / 'tracker.csv').stat().st_size / 1e6:.0f} MB), built in "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
        print()
        print(f"{'case':<46} {'':>8} {'time':>9}  {'peak RSS':>11}  last stderr line")
        run_case("read_measurements, valid", READ, [str(good)])
        run_case("read_measurements, wrong header (row 1)", READ, [str(bad_header)])
        run_case("read_measurements, last row duplicated", READ, [str(dup)])
        run_case(f"validate, {args.points} tracker points", CASE,
                 ["validate", str(trk / "model.toml"), str(trk / "tracker.csv")])


if __name__ == "__main__":
    main()
