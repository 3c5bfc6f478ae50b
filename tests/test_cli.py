"""Tests of the `perigon` command line: in-process through perigon.cli.main, and as the installed
console script in a subprocess."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from perigon.cli import COMMANDS, main
from perigon.model import load_robot


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def perigon_script() -> str:
    """The console script installed next to this interpreter (the venv under test)."""
    candidate = Path(sys.executable).parent / "perigon"
    if candidate.exists():
        return str(candidate)
    found = shutil.which("perigon")
    if found is None:
        pytest.skip("the perigon console script is not installed")
    return found


def assert_one_line_error(code: int, out: str, err: str) -> None:
    assert code == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("perigon: error: ")
    assert "Traceback" not in err


# ----------------------------------------------------------------------------------------------
# fk


def test_fk_json_home_pose(capsys):
    code, out, err = run(capsys, "fk", "er3b-c30", "--q", "0,0,0,0,0,0", "--json")
    assert (code, err) == (0, "")
    t = np.array(json.loads(out)["T"])
    assert t.shape == (4, 4)
    np.testing.assert_allclose(t[:3, 3], [295.5, 0.0, 621.0], atol=1e-9)
    np.testing.assert_allclose(t[:3, :3], [[1, 0, 0], [0, -1, 0], [0, 0, -1]], atol=1e-12)
    np.testing.assert_array_equal(t[3], [0, 0, 0, 1])


def test_fk_text_output(capsys):
    code, out, err = run(capsys, "fk", "er3b-c30", "--q", "0,0,0,0,90,0")
    assert (code, err) == (0, "")
    assert out.splitlines()[0] == "ER3B-C30 flange pose at q = 0, 0, 0, 0, 90, 0 deg"
    assert out.splitlines()[-1] == "position (mm): x = 217.000000, y = 0.000000, z = 699.500000"


@pytest.mark.parametrize("argv", [["--q", "-10,20,0,0,0,0"], ["--q=-10,20,0,0,0,0"],
                                  ["--q", " -10, 20, 0, 0, 0, 0 "]])
def test_fk_negative_angles_parse(capsys, argv):
    code, out, err = run(capsys, "fk", "er3b-c30", *argv, "--json")
    assert (code, err) == (0, "")
    expected = load_robot("er3b-c30").fk(np.radians([[-10, 20, 0, 0, 0, 0]]))[0]
    np.testing.assert_allclose(json.loads(out)["T"], expected, atol=1e-9)
    assert json.loads(out)["T"][1][3] < -1.0             # q1 = -10 deg puts the flange at y < 0


def test_fk_robot_file(capsys, tmp_path):
    path = tmp_path / "copy.toml"
    load_robot("er3b-c30").save(path)
    code, out, _ = run(capsys, "fk", str(path), "--q", "0,0,0,0,0,0", "--json")
    assert code == 0
    np.testing.assert_allclose(np.array(json.loads(out)["T"])[:3, 3], [295.5, 0, 621], atol=1e-9)


def _write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("case", ["unknown_robot", "too_few", "too_many", "not_number", "nan", "empty_q",
                                  "missing_q", "malformed_toml", "missing_file", "rig_file",
                                  "huge_int", "overflowing_pose", "unknown_command",
                                  "unknown_option"])
def test_bad_input_is_one_line_exit_2(capsys, tmp_path, case):
    argv = {
        "unknown_robot": ["fk", "no-such-robot", "--q", "0,0,0,0,0,0"],
        "too_few": ["fk", "er3b-c30", "--q", "0,0,0"],
        "too_many": ["fk", "er3b-c30", "--q", "0,0,0,0,0,0,0"],
        "not_number": ["fk", "er3b-c30", "--q", "0,0,x,0,0,0"],
        "nan": ["fk", "er3b-c30", "--q", "0,0,nan,0,0,0"],
        "empty_q": ["fk", "er3b-c30", "--q", ""],
        "missing_q": ["fk", "er3b-c30"],
        "malformed_toml": ["fk", _write(tmp_path, "bad.toml", "name = 'x\n[[joints]\n"), "--q", "0"],
        "missing_file": ["fk", str(tmp_path / "absent.toml"), "--q", "0"],
        "rig_file": ["fk", _write(tmp_path, "rig.toml", "[table]\nradius = 1.0\n"), "--q", "0"],
        "huge_int": ["fk", _write(tmp_path, "huge.toml", "[[joints]]\na = 1" + "0" * 400
                                  + "\nalpha = 0\nd = 0\ntheta = 0\n"), "--q", "0"],
        # valid numbers, but the pose overflows: was a ValueError traceback from json.dumps
        "overflowing_pose": ["fk", _write(tmp_path, "big.toml", "[[joints]]\na = 1e308\nalpha = 0\n"
                                          "d = 0\ntheta = 0\n[[joints]]\na = 1e308\nalpha = 0\n"
                                          "d = 0\ntheta = 0\n"), "--q", "0,0", "--json"],
        "unknown_command": ["frobnicate"],
        "unknown_option": ["fk", "er3b-c30", "--q", "0,0,0,0,0,0", "--colour"],
    }[case]
    code, out, err = run(capsys, *argv)
    assert_one_line_error(code, out, err)
    expected_fragment = {
        "unknown_robot": "unknown robot 'no-such-robot'", "too_few": "expected 6 values, got 3",
        "too_many": "expected 6 values, got 7", "not_number": "item 3 ('x') is not a number",
        "nan": "not finite", "malformed_toml": "malformed TOML", "missing_file": "file not found",
        "rig_file": "rig", "huge_int": "field 'a'", "missing_q": "--q", "overflowing_pose": "overflows",
    }.get(case)
    if expected_fragment:
        assert expected_fragment in err


# ----------------------------------------------------------------------------------------------
# robots, help, version


def test_robots_lists_builtins(capsys):
    code, out, _ = run(capsys, "robots", "--json")
    assert code == 0
    rows = {r["id"]: r for r in json.loads(out)}
    assert {"er3b-c30", "abb-irb120", "ur5e"} <= set(rows)
    assert rows["er3b-c30"] == {"id": "er3b-c30", "name": "ER3B-C30", "convention": "dh", "joints": 6}
    code, out, _ = run(capsys, "robots")
    assert code == 0 and "ER3B-C30" in out and out.splitlines()[0].split() == ["id", "name",
                                                                                "convention", "joints"]


def test_help_lists_every_command(capsys):
    code, out, err = run(capsys, "--help")
    assert (code, err) == (0, "")
    flat = " ".join(out.split())          # click wraps long help lines to the terminal width
    for name, (_, _, help_) in COMMANDS.items():
        assert name in out and " ".join(help_.split()) in flat


def test_bare_perigon_prints_its_help_on_stdout_and_exits_0(capsys):
    """Issue 13: bare `perigon` used to print its help as an error (exit 2, on stderr)."""
    code, out, err = run(capsys)
    assert (code, err) == (0, "")
    assert out.startswith("Usage: perigon") and "Commands:" in out
    assert out == run(capsys, "--help")[1]


def test_version(capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0 and "0.1.0" in out


# ----------------------------------------------------------------------------------------------
# the installed console script


def test_console_script_fk_and_error():
    script = perigon_script()
    ok = subprocess.run([script, "fk", "er3b-c30", "--q", "-10,20,0,0,0,0", "--json"],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    expected = load_robot("er3b-c30").fk(np.radians([[-10, 20, 0, 0, 0, 0]]))[0]
    np.testing.assert_allclose(json.loads(ok.stdout)["T"], expected, atol=1e-9)
    bad = subprocess.run([script, "fk", "er3b-c30", "--q", "1,2"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2                       # main()'s return value reaches sys.exit
    assert bad.stderr.splitlines() == ["perigon: error: --q: expected 6 values, got 2"]
    assert bad.stdout == ""


def test_console_script_help_is_fast():
    script = perigon_script()
    subprocess.run([script, "--help"], capture_output=True, timeout=60)     # warm the file cache
    start = time.perf_counter()
    res = subprocess.run([script, "--help"], capture_output=True, text=True, timeout=60)
    elapsed = time.perf_counter() - start
    assert res.returncode == 0 and "Commands:" in res.stdout
    assert elapsed < 1.0, f"perigon --help took {elapsed:.2f} s"


PROBE = """
import sys
from perigon.cli import main
code = main(sys.argv[1:])
heavy = sorted(m for m in ("numpy", "scipy", "matplotlib") if m in sys.modules)
print("HEAVY=" + ",".join(heavy), file=sys.stderr)
sys.exit(code)
"""


@pytest.mark.parametrize("argv", [["--help"], ["fk", "--help"], ["robots", "--help"], ["--version"], []])
def test_help_does_not_import_numpy(argv):
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    res = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True,
                         timeout=60, env=env)
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip().splitlines()[-1] == "HEAVY=", res.stderr


def test_probe_detects_numpy():
    """The probe above can fail: running fk does import numpy."""
    res = subprocess.run([sys.executable, "-c", PROBE, "fk", "er3b-c30", "--q", "0,0,0,0,0,0"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0
    assert "numpy" in res.stderr.strip().splitlines()[-1]


def test_demo_help_and_the_top_level_help_name_combined(capsys):
    """issue 13: `demo --help` and the top-level help mention the combined method."""
    from perigon.cli import main

    assert main(["--help"]) == 0
    top = capsys.readouterr().out
    flat = " ".join(top.split())                      # the help wraps its lines
    assert "demo The main job: simulate, calibrate (pec, radius, tracker, combined)" in flat
    assert "report" in top and "iso9283" in top
    assert main(["demo", "--help"]) == 0
    assert "combined" in capsys.readouterr().out
