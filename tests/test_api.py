"""The documented Python API (docs/api.md): the exports, and examples/api_tour.py run end to end."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import perigon

TOUR = Path(__file__).resolve().parent.parent / "examples" / "api_tour.py"


def test_the_exports_a_notebook_needs():
    import perigon.calibrate  # noqa: F401  (the modules of the same words do not hide the functions)
    import perigon.report  # noqa: F401
    import perigon.validate  # noqa: F401

    for name in ("load_session", "simulate", "plan_session", "calibrate_session", "validate_model", "write_report",
                 "load_robot", "load_tracker"):
        assert name in perigon.__all__ and callable(getattr(perigon, name)), name
    assert perigon.load_robot("er3b-c30").n_joints == 6
    # imported on first use: `import perigon` (the command line's first import) loads no NumPy
    code = "import sys, perigon; print('numpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "False"


def test_api_tour_runs_simulate_plan_calibrate_validate_report(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("api_tour", TOUR)
    tour = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tour)
    result = tour.main(tmp_path)
    out = capsys.readouterr().out
    for step in ("plan:", "simulate:", "calibrate:", "validate:", "report:"):
        assert step in out
    assert result["after_mm"] < 0.5 * result["before_mm"]        # a planned session corrects a random robot
    html = Path(result["report"]).read_text()
    assert '<div class="summary" id="summary">' in html and "Held-out tracker points" in html
    assert (tmp_path / "report" / "model.toml").exists()
    model = perigon.load_robot(tmp_path / "report" / "model.toml")
    assert model.calibration["method"] == "combined" and model.calibration["inputs"]


def test_validate_and_load_tracker_on_real_data():
    data = perigon.load_tracker("examples/ctu-motoman/heldout-points.csv", joints="examples/ctu-motoman/joints.csv",
                                length_unit="m")
    assert len(data) == 195 and data.time_axis == "pose number"


def test_calibrate_session_takes_a_simulation_as_its_docstring_says():
    """`calibrate_session(sim, ...)` with a `Simulation` (not a loaded session): the PSD data on the rig
    as the plan placed it, and the tracker calibration points; the same answer as the session
    `Session.from_simulation` makes."""
    from perigon.calibrate import calibrate
    from perigon.session import Session

    sim = perigon.simulate("er3b-c30", errors="random", seed=4, sets=4, tracker_points=12)
    cal = perigon.calibrate_session(sim, "tracker")
    ref = calibrate(Session.from_simulation(sim), "tracker")
    assert cal.session.rig is sim.world.rig and cal.session.tracker is sim.tracker_calibration
    assert (cal.model.vector() == ref.model.vector()).all()
    psd = perigon.calibrate_session(sim, "pec")
    assert psd.session.measurements is sim.measurements


def test_validate_model_gives_what_perigon_validate_json_gives_and_makes_its_checks(tmp_path):
    """The API's validation is the command's: the same figures and reflector keys for the same files,
    and a nominal robot of another joint count is refused, not scored."""
    import json

    import pytest

    from perigon.cli import main
    from perigon.errors import InputError

    sim_dir = tmp_path / "sim"
    perigon.simulate("er3b-c30", errors="random", seed=5, sets=4, tracker_points=20, out=sim_dir)
    model = tmp_path / "m.toml"
    assert main(["calibrate", str(sim_dir), "--method", "tracker", "--out", str(model)]) == 0
    api = perigon.validate_model(model, sim_dir / "tracker.csv")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["validate", str(model), str(sim_dir / "tracker.csv"), "--json"]) == 0
    cli = json.loads(buf.getvalue())
    for key in ("absolute", "registered", "registered_tool", "calibrated_tool_mm"):
        assert api[key] == cli[key], key
    with pytest.raises(InputError, match="joints"):
        perigon.validate_model(model, sim_dir / "tracker.csv", nominal=_seven_joint_robot(tmp_path))


def _seven_joint_robot(tmp_path):
    """A 7-joint DH robot file: the ER3B-C30's table with its last joint repeated."""
    from importlib.resources import files

    text = (files("perigon") / "robots" / "er3b-c30.toml").read_text()
    last = text[text.rindex("[[joints]]"):]
    path = tmp_path / "seven.toml"
    path.write_text(text + "\n" + last)
    return path
