"""Smoke test of benchmarks/bench_kinematics.py (slow: it times things). Run with -m slow."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_kinematics.py"


@pytest.mark.slow
def test_benchmark_runs_with_or_without_peers():
    res = subprocess.run([sys.executable, str(SCRIPT), "--quick"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "perigon forward" in out and "perigon param_jacobian" in out
    for peer in ("pinocchio", "roboticstoolbox"):
        # either timed (a row with a number and a ratio) or reported as missing, never a crash
        assert peer in out
    assert "DISAGREES" not in out
    assert "target identification Jacobian" in out and "target one-pose FK" in out


CALIBRATION_SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_calibration.py"


@pytest.mark.slow
def test_calibration_benchmark_runs_with_or_without_peers():
    res = subprocess.run([sys.executable, str(CALIBRATION_SCRIPT), "--repeats", "1"], capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "| perigon " in out and "perigon demo peak RSS" in out
    for peer in ("pybotics", "FIGAROH"):
        assert f"| {peer}" in out and f"target vs {peer}" in out     # timed, or why not
    assert "DISAGREES" not in out
