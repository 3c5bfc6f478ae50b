"""A tour of perigon's Python API (docs/api.md): plan -> simulate -> calibrate -> validate -> report.

    python examples/api_tour.py [OUT_DIR]

Plans a session for the PSD rig, simulates it on a seeded random robot (every DH length off by
up to 0.3 mm, every angle by up to 0.05 deg), calibrates it with the full-rig estimator, validates
the model on held-out laser-tracker points and writes the HTML report. Prints one line per step.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import perigon


def main(out: str | Path) -> dict:
    out = Path(out)
    # 1. plan: tilted beams and two table placements, 4 sets (the command line's default is 10)
    planned = perigon.plan_session("er3b-c30", sets=4, placements=2)
    print(f"plan: {len(planned.plan.sets)} sets, predicted error after base and TCP fit "
          f"{planned.predicted_mm:.3f} mm")
    # 2. simulate that session on a random robot, and write it as `perigon simulate` does
    sim = perigon.simulate("er3b-c30", errors="random", seed=7, plan=planned.plan, tracker_points=40,
                           out=out / "session")
    print(f"simulate: {len(sim.measurements)} PSD readings, {len(sim.tracker)} held-out tracker points in "
          f"{out / 'session'}")
    # 3. calibrate: read the session folder as `perigon calibrate DIR --method combined` does
    session = perigon.load_session(out / "session", "combined")
    cal = perigon.calibrate_session(session, "combined")
    print(f"calibrate: {len(cal.identified_names())} parameters determined by the data, "
          f"{'converged' if cal.solution.converged else 'NOT converged'}")
    # 4. validate on the held-out tracker points (the file the session holds)
    doc = perigon.validate_model(cal.model, out / "session" / "tracker.csv")
    before, after = doc["registered_tool"]["nominal"]["rms_mm"], doc["registered_tool"]["calibrated"]["rms_mm"]
    print(f"validate: RMS after base and TCP fit {before:.3f} mm (nominal) -> {after:.3f} mm (calibrated)")
    # 5. the HTML report, with the model written beside it
    path = perigon.write_report(cal, out / "report", tracker=out / "session" / "tracker.csv")
    print(f"report: {path}")
    return {"before_mm": before, "after_mm": after, "report": path}


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="perigon-api-"))
