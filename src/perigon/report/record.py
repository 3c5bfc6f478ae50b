"""What a calibrated model records for its report: input files (sha256), identification residuals.

`perigon report MODEL.toml` works from the model file alone (and a tracker file, if given), so
`perigon calibrate` writes into ``[calibration]``:

* ``inputs``: every file the calibration read, with its size and sha256;
* ``residuals``: per measurement model (pec, radius, tracker, distance, table), the residuals
  before (the nominal robot at the solver's start, its nuisance unknowns at their initial
  estimates) and after calibration, as 101 percentiles (0, 1, ..., 100 %) and a 30-bin histogram
  on common bin edges, in the model's unit (deg for angles, mm for lengths; a tracker point's
  residual is the length of its 3-D error).
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

HISTOGRAM_BINS = 30


def sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_entries(paths, names_only: bool = False) -> list[dict]:
    """[{path, bytes, sha256}] of the existing regular files among ``paths`` (duplicates once);
    ``names_only``: the file name without its folder (a model stays byte-identical wherever its data
    were; the sha256 identifies them)."""
    out, seen = [], set()
    for p in paths:
        if p is None:
            continue
        path = Path(p)
        if not path.is_file():
            continue
        key = str(path.resolve())
        if key in seen:
            continue
        seen.add(key)
        out.append({"path": path.name if names_only else str(path), "bytes": path.stat().st_size,
                    "sha256": sha256(path)})
    return out


def _values(constraint, raw: np.ndarray) -> tuple[np.ndarray, str]:
    unit = getattr(constraint, "unit", "")
    name = getattr(constraint, "kind", "")
    if name == "tracker":
        return np.linalg.norm(raw.reshape(-1, 3), axis=1), "mm"
    if unit == "rad":
        return np.degrees(raw), "deg"
    return raw, unit


def residual_summaries(cal) -> list[dict]:
    """Before/after residual summaries per constraint of a Calibration (module docstring)."""
    problem = cal.problem
    if problem is None:
        return []
    after = problem.raw_residuals(cal.solution.x)
    before = problem.raw_residuals(problem.x0)
    out = []
    for c, rb, ra in zip(problem.constraints, before, after):
        vb, unit = _values(c, rb)
        va, _ = _values(c, ra)
        both = np.concatenate((vb, va))
        if both.size == 0 or not np.all(np.isfinite(both)):
            continue
        lo, hi = float(both.min()), float(both.max())
        kind = getattr(c, "kind", "?")
        if kind == "tracker":
            lo = 0.0
        if not hi > lo:
            hi = lo + 1.0
        edges = np.linspace(lo, hi, HISTOGRAM_BINS + 1)
        pct = np.linspace(0.0, 100.0, 101)
        out.append({
            "constraint": kind, "unit": unit, "rows": int(va.size),
            "what": ("length of each point's 3-D error (measured minus model)" if kind == "tracker"
                     else "residual of each row (measured minus model)"),
            "before_rms": _r(math.sqrt(float(np.mean(vb ** 2)))), "after_rms": _r(math.sqrt(float(np.mean(va ** 2)))),
            "edges": [_r(v) for v in edges],
            "before_counts": [int(v) for v in np.histogram(vb, edges)[0]],
            "after_counts": [int(v) for v in np.histogram(va, edges)[0]],
            "before_percentiles": [_r(v) for v in np.percentile(np.abs(vb), pct)],
            "after_percentiles": [_r(v) for v in np.percentile(np.abs(va), pct)],
        })
    return out


def enrich(cal, inputs) -> None:
    """Add ``inputs`` and ``residuals`` to a Calibration's [calibration] table (in place)."""
    cal.extra["inputs"] = file_entries(inputs, names_only=True)
    cal.extra["notes"] = [str(n) for n in cal.notes]
    cal.extra["residuals"] = residual_summaries(cal)
    cal.model = replace(cal.model, calibration=cal.calibration_table())


def _r(v: float) -> float:
    v = float(v)
    if not math.isfinite(v):
        return v
    r = round(v, 9)
    return 0.0 if r == 0.0 else r
