"""`perigon montecarlo`: results independent of the worker count, honest summaries, clean interrupts."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np

from perigon.cli import main
from perigon.montecarlo import TrialSpec, run, summary


def test_same_rows_whatever_the_number_of_workers():
    specs = [TrialSpec(seed=s, methods=("pec", "tracker"), sets=2, tracker_points=10) for s in range(4)]
    one = run(specs, workers=1)
    two = run(specs, workers=2)
    assert one == two
    assert [r["seed"] for r in one] == [0, 0, 1, 1, 2, 2, 3, 3]


def test_work_meanwhile_runs_beside_the_pool_and_is_done_when_the_rows_are():
    """`run(..., meanwhile=f)`: f runs in this process while the workers run the trials and has
    finished when `run` returns (the command imports Matplotlib so); with the trials run here it is
    not run; a failure in it changes nothing of the rows."""
    import threading

    specs = [TrialSpec(seed=s, methods=("pec",), sets=2, tracker_points=10) for s in range(4)]
    seen = []

    def work():
        time.sleep(1.5)                                   # longer than the trials: run waits for it
        seen.append(threading.current_thread() is not threading.main_thread())

    rows = run(specs, workers=2, meanwhile=work)
    assert seen == [True]
    assert run(specs, workers=1, meanwhile=work) == rows and seen == [True]

    def broken():
        raise RuntimeError("not this")

    assert run(specs, workers=2, meanwhile=broken) == rows


def test_tracker_is_scored_with_its_own_reflector_estimate():
    """A tracker calibration estimates the reflector's offset on the flange; the trial scores the
    calibrated model with it (as perigon demo does), so that its error is the tracker class's
    (tens of micrometres), not the offset the simulated reflector sits at."""
    rows = run([TrialSpec(seed=0, methods=("tracker", "pec"), sets=10, tracker_points=50)], workers=1)
    tracker, pec = rows
    assert tracker["after_tool_mean_mm"] < 0.05 and tracker["after_mean_mm"] < 0.05, tracker
    assert pec["after_tool_mean_mm"] < pec["before_tool_mean_mm"]


def test_summary_is_the_median_and_95th_percentile():
    rows = [{"seed": i, "method": "pec", "before_mean_mm": 1.0, "after_mean_mm": float(i), "after_max_mm": 2.0 * i,
             "reduction_pct": 0.0, "converged": True} for i in range(101)]
    s = summary(rows, ("pec",))[0]
    assert s["after_mean_mm_median"] == 50.0 and s["after_mean_mm_p95"] == 95.0
    assert s["after_max_mm_p95"] == 190.0 and s["trials"] == 101


def test_cli_writes_the_same_files_for_one_and_two_workers(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for out, w in ((a, "1"), (b, "2")):
        code = main(["montecarlo", "--trials", "3", "--workers", w, "--out", str(out), "--methods", "pec,radius",
                     "--sets", "3", "--tracker-points", "10"])
        assert code == 0
    assert (a / "montecarlo.csv").read_bytes() == (b / "montecarlo.csv").read_bytes()
    assert (a / "montecarlo-summary.csv").read_bytes() == (b / "montecarlo-summary.csv").read_bytes()
    lines = (a / "montecarlo.csv").read_text().splitlines()
    assert lines[0].startswith("trial_seed,method,before_mean_mm,after_mean_mm")
    assert len(lines) == 1 + 3 * 2
    after = np.array([float(line.split(",")[3]) for line in lines[1:]])
    before = np.array([float(line.split(",")[2]) for line in lines[1:]])
    assert np.all(after < before)
    # the figure to read (base and TCP fitted) comes last in each row, and improves too
    assert lines[0].endswith("before_tool_mean_mm,after_tool_mean_mm,after_tool_max_mm,reduction_tool_pct")
    before_t = np.array([float(line.split(",")[7]) for line in lines[1:]])
    after_t = np.array([float(line.split(",")[8]) for line in lines[1:]])
    assert np.all(after_t < before_t)
    assert (a / "montecarlo.png").read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr().out
    assert "median" in out and "p95" in out


def test_bad_method_list(tmp_path, capsys):
    assert main(["montecarlo", "--trials", "2", "--methods", "pec,nope", "--out", str(tmp_path / "x")]) == 2
    assert "nope" in capsys.readouterr().err


def test_sigint_stops_the_pool_exits_130_and_writes_nothing(tmp_path):
    out = tmp_path / "mc"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from perigon.cli import main; sys.exit(main())",
                             "montecarlo", "--trials", "400", "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    time.sleep(4.0)                      # the pool is running trials by now
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_random_errors_draw_a_new_robot_per_trial():
    """--errors random: each trial's true robot comes from its own seed (perigon.sim.world.random_robot),
    so the nominal error differs between trials and is that of the random robot."""
    from perigon.model import load_robot
    from perigon.rig import default_rig
    from perigon.sim.run import simulate
    from perigon.validate import stats, validate

    specs = [TrialSpec(seed=s, methods=("tracker",), sets=2, tracker_points=12, errors="random") for s in (5, 6)]
    rows = run(specs, workers=1)
    assert rows[0]["before_mean_mm"] != rows[1]["before_mean_mm"]
    nominal = load_robot("er3b-c30")
    sim = simulate(nominal, default_rig(), errors="random", sets=2, seed=5, tracker_points=12)
    expected = stats(validate(nominal, nominal, sim.tracker).errors["registered"]["nominal"]).mean_mm
    assert rows[0]["before_mean_mm"] == expected
    # and the same seeds with the paper's errors give another (fixed) robot
    paper = run([TrialSpec(seed=5, methods=("tracker",), sets=2, tracker_points=12)], workers=1)
    assert paper[0]["before_mean_mm"] != rows[0]["before_mean_mm"]
    assert all(r["after_mean_mm"] < r["before_mean_mm"] for r in rows)


def test_cli_errors_random_and_its_help(tmp_path, capsys):
    assert main(["montecarlo", "--trials", "2", "--workers", "1", "--out", str(tmp_path / "r"), "--methods",
                 "tracker", "--sets", "2", "--tracker-points", "10", "--errors", "random"]) == 0
    assert "true robot: random" in capsys.readouterr().out
    assert main(["montecarlo", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "random (a new robot per trial" in text and "+-0.3 mm" in text and "--dask ADDRESS" in text
    assert main(["montecarlo", "--trials", "2", "--errors", "wild", "--out", str(tmp_path / "x")]) == 2


def test_dask_cluster_gives_the_local_pool_rows(tmp_path):
    """--dask ADDRESS on a LocalCluster started here (two worker processes): the same rows as the
    local pool for the same seeds, and the CLI writes the same files."""
    distributed = __import__("pytest").importorskip("distributed")
    from perigon.plan import paper_plan

    specs = [TrialSpec(seed=s, methods=("pec", "tracker"), sets=3, tracker_points=10, errors="random",
                       plan=paper_plan(3)) for s in range(5)]
    local = run(specs, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=50) as cluster:
        seen = []
        remote = run(specs, dask=cluster.scheduler_address, progress=lambda d, t: seen.append((d, t)))
        assert remote == local
        assert seen[-1] == (5, 5)
        # the command in its own process, as a user runs it (an in-process main() stops every
        # multiprocessing child on leaving: the cluster's workers too)
        a, b = tmp_path / "local", tmp_path / "dask"
        common = ["--trials", "3", "--methods", "pec,radius", "--sets", "2", "--tracker-points", "10"]
        res = subprocess.run([sys.executable, "-c", "import sys; from perigon.cli import main; sys.exit(main())",
                              "montecarlo", "--dask", cluster.scheduler_address, "--out", str(b)] + common,
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr
        assert f"on Dask cluster {cluster.scheduler_address}" in res.stdout
    assert main(["montecarlo", "--workers", "2", "--out", str(a)] + common) == 0
    assert (a / "montecarlo.csv").read_bytes() == (b / "montecarlo.csv").read_bytes()
    assert (a / "montecarlo-summary.csv").read_bytes() == (b / "montecarlo-summary.csv").read_bytes()


def test_dask_address_nobody_listens_on_is_a_clear_error(tmp_path, capsys, monkeypatch):
    __import__("pytest").importorskip("distributed")
    import socket

    import perigon.montecarlo

    monkeypatch.setattr(perigon.montecarlo, "DASK_CONNECT_TIMEOUT_S", 2)

    with socket.socket() as s:                      # a free local port: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["montecarlo", "--trials", "2", "--dask", f"tcp://127.0.0.1:{port}", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and "--dask: cannot reach the Dask scheduler" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_cli_writes_the_html_report_as_the_demo_does(tmp_path, capsys):
    """issue 13: `perigon montecarlo` writes a self-contained HTML report, not only a PNG."""
    import base64
    import re

    out = tmp_path / "mc"
    assert main(["montecarlo", "--trials", "3", "--workers", "1", "--out", str(out), "--methods", "pec,tracker",
                 "--sets", "3", "--tracker-points", "10", "--errors", "random"]) == 0
    html = (out / "report.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and "<script" not in html and "http" not in html
    summary = re.search(r'<div class="summary" id="summary"><h2>Summary</h2><p>(.*?)</p>', html).group(1)
    assert "3 simulated sessions" in summary and "+-0.3 mm" in summary and "made the robot worse" in summary
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', html)
    assert len(images) == 2 and all(base64.b64decode(i)[:4] == b"\x89PNG" for i in images)
    # the table holds the summary CSV's numbers
    summ = (out / "montecarlo-summary.csv").read_text().splitlines()
    head = summ[0].split(",")
    tracker = dict(zip(head, next(line for line in summ if line.startswith("tracker,")).split(",")))
    assert f"{float(tracker['after_tool_mean_mm_median']):.4f}" in html
    assert "report.html" in capsys.readouterr().out


def test_a_trial_scores_what_calibrate_and_validate_give(tmp_path):
    """A trial calibrates without the report (no predicted accuracy, no words, no [calibration]
    table) and validates the nominal model once: its figures are those of the full pipeline a
    user runs, `calibrate` with its summary then `validate`, on a random robot as on Table 1."""
    from perigon.calibrate import Session, calibrate
    from perigon.experiments import PSD_ONLY
    from perigon.model import load_robot
    from perigon.rig import default_rig
    from perigon.sim.run import simulate
    from perigon.validate import stats, validate

    nominal = load_robot("er3b-c30")
    methods = ("pec", "radius", "tracker", "combined")
    for errors, seed in (("random", 7), ("paper-table1", 3)):
        rows = run([TrialSpec(seed=seed, methods=methods, sets=4, tracker_points=20, errors=errors)], workers=1)
        sim = simulate(nominal, default_rig(), errors=errors, sets=4, seed=seed, tracker_points=20)
        for row, m in zip(rows, methods):
            session = Session.from_simulation(sim, tracker=m not in PSD_ONLY, nominal_id="er3b-c30")
            cal = calibrate(session, m)
            assert "predicted" in cal.extra and cal.selection is not None
            v = validate(nominal, cal.model, sim.tracker, calibrated_tool_mm=cal.extra.get("tracker_tool_mm"))
            for key, frame, which in (("before_mean_mm", "registered", "nominal"),
                                      ("after_mean_mm", "registered", "calibrated"),
                                      ("before_tool_mean_mm", "registered_tool", "nominal"),
                                      ("after_tool_mean_mm", "registered_tool", "calibrated")):
                assert abs(row[key] - stats(v.errors[frame][which]).mean_mm) < 1e-12, (errors, m, key)
