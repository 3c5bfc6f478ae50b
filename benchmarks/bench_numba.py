"""Benchmark: would a numba kernel pay for perigon's batch FK? (issue 16: "a compiled kernel only
from a well-kept dependency, only if it pays, and its compile/cache cost counted").

Times a plain-loop numba kernel of the standard-DH flange pose (the per-joint constants hoisted,
cos and sin of each joint angle from libm, as a C loop would) against `perigon.kinematics.forward`
at N = 100 000 in the same process, turn about, best of ``--repeats``; checks that they agree; and
measures in fresh processes what a command would pay before the first pose: importing numba, and
the first call (a compilation without cache, a compilation that writes numba's cache, a load from
that cache). perigon does not depend on numba: run this in a venv that has both, e.g.

    python3 -m venv /tmp/nb && /tmp/nb/bin/pip install numba -e .
    /tmp/nb/bin/python benchmarks/bench_numba.py
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROBOT = "er3b-c30"
N = 100_000
SEED = 12345

KERNEL = '''
import numpy as np
import numba


@numba.njit(cache=CACHE)
def fk_dh(params, q, out):
    """Flange poses (N, 4, 4) of a standard-DH table without betas: a [mm], alpha, d [mm], theta."""
    n = params.shape[0]
    cal = np.cos(params[:, 1])
    sal = np.sin(params[:, 1])
    for k in range(q.shape[0]):
        r00 = 1.0; r01 = 0.0; r02 = 0.0; px = 0.0
        r10 = 0.0; r11 = 1.0; r12 = 0.0; py = 0.0
        r20 = 0.0; r21 = 0.0; r22 = 1.0; pz = 0.0
        for j in range(n):
            a = params[j, 0]; d = params[j, 2]
            ct = np.cos(params[j, 3] + q[k, j]); st = np.sin(params[j, 3] + q[k, j])
            ca = cal[j]; sa = sal[j]
            x0 = r00 * ct + r01 * st; y0 = r01 * ct - r00 * st       # frame Rz: columns 0 and 1
            x1 = r10 * ct + r11 * st; y1 = r11 * ct - r10 * st
            x2 = r20 * ct + r21 * st; y2 = r21 * ct - r20 * st
            px += a * x0 + d * r02; py += a * x1 + d * r12; pz += a * x2 + d * r22   # Tz(d) Tx(a)
            z0 = r02; z1 = r12; z2 = r22
            r00 = x0; r10 = x1; r20 = x2                               # Rx(alpha): columns 1 and 2
            r01 = ca * y0 + sa * z0; r11 = ca * y1 + sa * z1; r21 = ca * y2 + sa * z2
            r02 = ca * z0 - sa * y0; r12 = ca * z1 - sa * y1; r22 = ca * z2 - sa * y2
        out[k, 0, 0] = r00; out[k, 0, 1] = r01; out[k, 0, 2] = r02; out[k, 0, 3] = px
        out[k, 1, 0] = r10; out[k, 1, 1] = r11; out[k, 1, 2] = r12; out[k, 1, 3] = py
        out[k, 2, 0] = r20; out[k, 2, 1] = r21; out[k, 2, 2] = r22; out[k, 2, 3] = pz
        out[k, 3, 0] = 0.0; out[k, 3, 1] = 0.0; out[k, 3, 2] = 0.0; out[k, 3, 3] = 1.0
'''

COLD = '''
import sys, time, json
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
sys.path.insert(0, sys.argv[1])
import nbkernel
import numpy as np
p = np.array(json.loads(sys.argv[2]))
q = np.zeros((1, p.shape[0])); out = np.empty((1, 4, 4))
t2 = time.perf_counter()
nbkernel.fk_dh(p, q, out)
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_call_s": t3 - t2}))
'''


def cold(folder: Path, params: np.ndarray, cache: bool) -> dict:
    """Import and first-call seconds of the kernel in a fresh process (``cache``: numba's on-disk cache)."""
    (folder / "nbkernel.py").write_text(KERNEL.replace("CACHE", str(cache)))
    res = subprocess.run([sys.executable, "-c", COLD, str(folder), json.dumps(params.tolist())],
                         capture_output=True, text=True, check=True,
                         env={**os.environ, "NUMBA_CACHE_DIR": str(folder / "cache")})
    return json.loads(res.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs of each implementation (best judged)")
    args = parser.parse_args(argv)
    try:
        import numba
    except ImportError:
        print("numba is not installed in this Python: nothing to measure (see the module docstring)")
        return 0
    from perigon import blas
    from perigon import kinematics as kin
    from perigon.model import load_robot

    params = load_robot(ROBOT).params
    if np.any(params[:, 4]):
        print(f"{ROBOT} has betas; this kernel has none")
        return 2
    q = np.random.default_rng(SEED).uniform(-np.pi, np.pi, (N, params.shape[0]))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        fresh = cold(folder, params, cache=False)
        writes = cold(folder, params, cache=True)
        loads = cold(folder, params, cache=True)
        sys.path.insert(0, str(folder))
        import nbkernel
        out = np.empty((N, 4, 4))
        nbkernel.fk_dh(params, q[:1], out[:1])
        times = {"numba": [], "perigon": []}
        with blas.limit(1):
            for _ in range(max(1, args.repeats)):
                t0 = time.perf_counter()
                nbkernel.fk_dh(params, q, out)
                times["numba"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                ref = kin.forward("dh", params, q)
                times["perigon"].append(time.perf_counter() - t0)
    gap = float(np.abs(ref - out).max())
    load = os.getloadavg()[0]
    print(f"batch FK of {ROBOT} at N = {N}, one thread, best of {args.repeats}; numba {numba.__version__}, "
          f"numpy {np.__version__}, load average {load:.2f}")
    for name in ("perigon", "numba"):
        print(f"  {name:8s} {min(times[name]) / N * 1e6:.3f} us/config")
    print(f"  largest difference between the two: {gap:.2e} mm")
    print(f"  a fresh process pays before its first pose: import numba {fresh['import_s']:.2f} s; first call "
          f"{fresh['first_call_s']:.2f} s compiling without a cache, {writes['first_call_s']:.2f} s compiling "
          f"and writing the cache, {loads['first_call_s']:.2f} s loading it")
    saved = (min(times["perigon"]) - min(times["numba"])) / N
    pay = fresh["import_s"] + loads["first_call_s"]
    if saved > 0:
        print(f"  pays after {pay / saved:.3g} configurations per process (cached), "
              f"{(fresh['import_s'] + fresh['first_call_s']) / saved:.3g} without a cache")
    else:
        print("  never pays: the kernel is not faster")
    return 0


if __name__ == "__main__":
    sys.exit(main())
