"""Nothing the user had is lost: an input is never overwritten, every output is written to a
temporary file and renamed into place, and an interrupted run leaves the previous files whole."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from perigon.cli import main


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("session")
    assert main(["simulate", "--out", str(d), "--seed", "2", "--sets", "3", "--tracker-points", "12"]) == 0
    return d


def copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


def one_error_line(capsys) -> str:
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ---------------------------------------------------------------------------------------------- inputs


@pytest.mark.parametrize("flag, name", [("--rig", "rig.toml"), ("--plan", "plan.toml"), ("--robot", "nominal.toml"),
                                        ("--errors", "nominal.toml")])
def test_simulate_never_overwrites_its_inputs(session, tmp_path, capsys, flag, name):
    d = copy(session, tmp_path / "s")
    before = snapshot(d)
    code = main(["simulate", flag, str(d / name), "--out", str(d), "--sets", "2", "--tracker-points", "3"])
    assert code == 2
    line = one_error_line(capsys)
    assert "refusing to overwrite the input file" in line and name in line
    assert snapshot(d) == before


def test_calibrate_never_overwrites_the_tracker_points_it_reads(session, tmp_path, capsys):
    d = copy(session, tmp_path / "s")
    before = snapshot(d)
    code = main(["calibrate", str(d), "--method", "tracker", "--out", str(d / "tracker-calibration.csv")])
    assert code == 2 and "refusing to overwrite" in one_error_line(capsys)
    assert snapshot(d) == before


def test_calibrate_never_overwrites_the_nominal_robot_file(session, tmp_path, capsys):
    d = copy(session, tmp_path / "s")
    before = snapshot(d)
    code = main(["calibrate", str(d), "--method", "tracker", "--robot", str(d / "nominal.toml"),
                 "--out", str(d / "nominal.toml")])
    assert code == 2 and "refusing to overwrite" in one_error_line(capsys)
    assert snapshot(d) == before
    # the robot named in rig.toml (a file beside it) is an input too
    rig = (d / "rig.toml").read_text().replace('robot = "er3b-c30"', 'robot = "nominal.toml"')
    (d / "rig.toml").write_text(rig)
    before = snapshot(d)
    code = main(["calibrate", str(d), "--method", "pec", "--out", str(d / "nominal.toml")])
    assert code == 2 and "refusing to overwrite" in one_error_line(capsys)
    assert snapshot(d) == before


def test_simulate_into_a_fresh_folder_beside_its_inputs_is_fine(session, tmp_path):
    d = copy(session, tmp_path / "s")
    assert main(["simulate", "--rig", str(d / "rig.toml"), "--plan", str(d / "plan.toml"),
                 "--out", str(d / "again"), "--tracker-points", "3"]) == 0
    assert (d / "again" / "measurements.csv").exists()


# ---------------------------------------------------------------------------------------------- outputs

import base64  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import perigon.fileio  # noqa: E402
import perigon.report  # noqa: E402
from perigon.report import write_report_folder  # noqa: E402

REPORT_FILES = {"report.html", "summary.csv", "parameters.csv", "point-errors.csv", "fig-point-errors.png",
                "fig-parameters.png", "fig-singular-values.png", "fig-rig.png"}


def leftovers(d: Path) -> list[str]:
    """Temporary files or folders an interrupted write could leave."""
    return [p.name for p in d.iterdir() if p.name.startswith(".") or p.name.endswith(".tmp")]


def assert_whole_report(d: Path) -> None:
    """Every report file is there and report.html embeds exactly the figures beside it."""
    assert {p.name for p in d.iterdir()} >= REPORT_FILES
    html = (d / "report.html").read_text()
    for name in REPORT_FILES:
        if name.endswith(".png"):
            assert base64.b64encode((d / name).read_bytes()).decode() in html, name


def test_interrupted_atomic_write_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "model.toml"
    target.write_text("old")

    def interrupted(_fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(perigon.fileio.os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        perigon.fileio.atomic_write_text(target, "new")
    assert target.read_text() == "old" and leftovers(tmp_path) == []


@pytest.mark.parametrize("argv", [
    ["calibrate", "{d}", "--method", "tracker", "--out", "{d}/old.txt", "--force"],
    ["export", "er3b-c30", "--format", "urdf", "--out", "{d}/old.txt", "--force"],
    ["simulate", "--out", "{d}", "--sets", "1", "--tracker-points", "3"],
])
def test_interrupted_commands_keep_the_old_output_and_exit_130(session, tmp_path, capsys, monkeypatch, argv):
    d = copy(session, tmp_path / "s")
    (d / "old.txt").write_text("the previous output")
    before = snapshot(d)
    monkeypatch.setattr(perigon.fileio.os, "fsync", lambda _fd: (_ for _ in ()).throw(KeyboardInterrupt))
    code = main([a.format(d=d) for a in argv])
    assert code == 130
    assert one_error_line(capsys) == "perigon: interrupted"
    assert snapshot(d) == before and leftovers(d) == []


def test_sigint_while_the_report_is_renamed_into_place_leaves_a_whole_report(tmp_path, monkeypatch):
    """Ctrl-C between two renames used to leave new figures beside the old report.html."""
    out = tmp_path / "report"
    out.mkdir()
    old = {name: f"old {name}".encode() for name in ("report.html", "fig-a.png", "fig-b.png")}
    for name, data in old.items():
        (out / name).write_bytes(data)
    real_replace, calls = os.replace, []

    def replace(src, dst):
        calls.append(dst)
        real_replace(src, dst)
        if len(calls) == 1:
            signal.raise_signal(signal.SIGINT)       # the user presses Ctrl-C after the first rename

    monkeypatch.setattr(perigon.fileio.os, "replace", replace)
    new = {name: f"new {name}".encode() for name in old}
    with pytest.raises(KeyboardInterrupt):
        write_report_folder(out, new)
    got = {p.name: p.read_bytes() for p in out.iterdir()}
    assert got in (old, new), got                      # never a mix of the two
    assert leftovers(out) == []


def perigon_script() -> str:
    candidate = Path(sys.executable).parent / "perigon"
    if not candidate.exists():
        pytest.skip("the perigon console script is not installed")
    return str(candidate)


def interrupt_demo(out: Path, after: str, delay_s: float, sig: int = signal.SIGINT) -> tuple[int, list[str]]:
    """Run `perigon demo --out OUT`, send ``sig`` ``delay_s`` after ``after`` appears on stderr."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([perigon_script(), "demo", "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env)
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line.rstrip("\n"))
            if after in line:
                time.sleep(delay_s)
                proc.send_signal(sig)
                break
        lines += [line.rstrip("\n") for line in proc.stderr]
        code = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return code, lines


def error_lines(lines: list[str]) -> list[str]:
    """stderr without the demo's progress lines ("[  0.3 s] ...")."""
    return [line for line in lines if not line.startswith("[")]


@pytest.mark.parametrize("after, delay_s", [("calibrating with", 0.0), ("writing the report", 0.0),
                                            ("writing the report", 0.4)])
def test_sigint_during_demo_without_a_previous_report_leaves_nothing(tmp_path, after, delay_s):
    out = tmp_path / "demo"
    code, lines = interrupt_demo(out, after, delay_s)
    if code == 0 and delay_s > 0:     # a fast machine finished the report first: then it is whole
        assert_whole_report(out)
        return
    assert code == 130, lines
    assert error_lines(lines) == ["perigon: interrupted"], lines
    assert not any("Traceback" in line for line in lines)
    files = {p.name for p in out.iterdir()} if out.exists() else set()
    assert files == set(), files


@pytest.fixture(scope="module")
def previous_report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("previous")
    res = subprocess.run([perigon_script(), "demo", "--out", str(out), "--seed", "7"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert_whole_report(out)
    return out


@pytest.mark.parametrize("delay_s", [0.0, 0.3, 0.7])
def test_sigint_during_demo_keeps_the_previous_report_whole(previous_report, tmp_path, delay_s):
    out = tmp_path / "demo"
    shutil.copytree(previous_report, out)
    before = snapshot(out)
    code, lines = interrupt_demo(out, "writing the report", delay_s)
    assert not any("Traceback" in line for line in lines), lines
    assert leftovers(out) == []
    if code == 0:                     # the signal came after the run had finished: the new report
        assert_whole_report(out)
        return
    assert code == 130, lines
    assert error_lines(lines) == ["perigon: interrupted"], lines
    after = snapshot(out)
    assert after == before or (after.keys() == before.keys() and after != before), "unexpected files"
    assert_whole_report(out)          # old or new, never a mix


# ---------------------------------------------------------------------------------------------- SIGTERM, as Ctrl-C


def run_patched(prelude: str, argv: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    """Run `perigon ARGV` in a fresh interpreter after ``prelude`` (which sets the chosen moment)."""
    code = "import sys\n" + prelude + "\nfrom perigon.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    return subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=timeout)


#: a real signal to this process at a chosen moment: when the N-th staged or renamed file comes
AT_MOMENT = """
import os, signal
import perigon.fileio as fileio
SIG, HOOK, NTH = signal.{sig}, "{hook}", {nth}
calls = []
if HOOK == "replace":
    real = os.replace
    def hooked(src, dst, *a, **k):
        if ".perigon-stage-" in str(dst):             # staging, not yet putting in place
            return real(src, dst, *a, **k)
        calls.append(dst)
        if len(calls) == NTH:
            signal.raise_signal(SIG)
        return real(src, dst, *a, **k)
    os.replace = hooked
else:
    real_write = fileio.StagedFolder.write
    def hooked(self, name, data):
        calls.append(name)
        if len(calls) == NTH:
            signal.raise_signal(SIG)
        return real_write(self, name, data)
    fileio.StagedFolder.write = hooked
"""

EXIT = {"SIGINT": (130, "perigon: interrupted"), "SIGTERM": (143, "perigon: terminated (SIGTERM)")}


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_while_the_model_is_renamed_into_place_keeps_the_old_model(session, tmp_path, sig):
    d = copy(session, tmp_path / "s")
    assert main(["calibrate", str(d), "--method", "pec", "--out", str(d / "model.toml")]) == 0
    before = snapshot(d)
    res = run_patched(AT_MOMENT.format(sig=sig, hook="replace", nth=1),
                      ["calibrate", str(d), "--method", "radius", "--out", str(d / "model.toml")])
    assert (res.returncode, res.stderr.splitlines()) == (EXIT[sig][0], [EXIT[sig][1]]), res.stderr
    assert snapshot(d) == before and leftovers(d) == []


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_while_simulate_writes_leaves_no_partial_session_folder(session, tmp_path, sig):
    new = tmp_path / "new"
    res = run_patched(AT_MOMENT.format(sig=sig, hook="write", nth=3),
                      ["simulate", "--out", str(new), "--sets", "2", "--tracker-points", "5"])
    assert (res.returncode, res.stderr.splitlines()) == (EXIT[sig][0], [EXIT[sig][1]]), res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []          # no folder, no stage, no lock file
    old = copy(session, tmp_path / "old")
    before = snapshot(old)
    res = run_patched(AT_MOMENT.format(sig=sig, hook="write", nth=3),
                      ["simulate", "--out", str(old), "--sets", "2", "--seed", "5", "--tracker-points", "5"])
    assert res.returncode == EXIT[sig][0], res.stderr
    assert snapshot(old) == before and leftovers(old) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["old"]


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_between_the_renames_of_a_session_folder_is_held_until_it_is_whole(session, tmp_path, sig):
    old = copy(session, tmp_path / "old")
    res = run_patched(AT_MOMENT.format(sig=sig, hook="replace", nth=2),
                      ["simulate", "--out", str(old), "--sets", "2", "--seed", "5", "--tracker-points", "5"])
    assert res.returncode == EXIT[sig][0], res.stderr
    ref = tmp_path / "ref"
    assert main(["simulate", "--out", str(ref), "--sets", "2", "--seed", "5", "--tracker-points", "5"]) == 0
    assert snapshot(old) == snapshot(ref)             # every file of the new session, none of the old
    assert leftovers(old) == []


@pytest.mark.parametrize("delay_s", [0.0, 0.4])
def test_sigterm_during_demo_leaves_nothing_or_a_whole_report(tmp_path, delay_s):
    out = tmp_path / "demo"
    code, lines = interrupt_demo(out, "writing the report", delay_s, sig=signal.SIGTERM)
    assert not any("Traceback" in line for line in lines), lines
    assert sorted(p.name for p in tmp_path.iterdir()) in ([], ["demo"])
    if code == 0:
        assert_whole_report(out)
        return
    assert code == 143 and error_lines(lines) == ["perigon: terminated (SIGTERM)"], lines
    assert not out.exists()


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists(),
                    reason="needs /proc/PID/task/PID/children to see the worker processes")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_montecarlo_workers_end_with_their_parent(tmp_path, sig):
    out = tmp_path / "mc"
    proc = subprocess.Popen([perigon_script(), "montecarlo", "--trials", "200", "--workers", "2", "--sets", "2",
                             "--tracker-points", "10", "--methods", "pec", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while len(_children(proc.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        workers = _children(proc.pid)
        assert len(workers) >= 2, "the pool did not start"
        time.sleep(0.5)
        proc.send_signal(sig)
        code = proc.wait(timeout=30)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + 10
    while any(_running(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_running(w) for w in workers), "a worker outlived its parent"
    if sig == signal.SIGTERM:
        assert code == 143 and "perigon: terminated (SIGTERM)" in err and "Traceback" not in err, err
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] in ([], [".mc.perigon-lock"])


# ---------------------------------------------------------------------------------------------- a full disk

#: the file-size limit of `ulimit -f`, set once everything is imported (matplotlib's font cache included)
FSIZE_LIMIT = """
import resource
import matplotlib.font_manager  # noqa: F401
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
"""


def assert_write_failed(res: subprocess.CompletedProcess, what: str) -> None:
    lines = [line for line in res.stderr.splitlines() if not line.startswith("[")]
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
    assert len(lines) == 1 and lines[0].startswith(f"perigon: error: cannot write {what}"), res.stderr
    assert "File too large" in lines[0] or "No space left" in lines[0], res.stderr


def test_ulimit_f_during_simulate_is_one_line_and_no_partial_folder(tmp_path):
    out = tmp_path / "s"
    res = run_patched(FSIZE_LIMIT.format(limit=8192), ["simulate", "--out", str(out), "--sets", "20"])
    assert_write_failed(res, str(out))
    assert list(tmp_path.iterdir()) == []


def test_ulimit_f_during_calibrate_keeps_the_previous_model(session, tmp_path):
    d = copy(session, tmp_path / "s")
    assert main(["calibrate", str(d), "--method", "pec", "--out", str(d / "model.toml")]) == 0
    before = snapshot(d)
    res = run_patched(FSIZE_LIMIT.format(limit=1024), ["calibrate", str(d), "--method", "combined",
                                                        "--out", str(d / "model.toml")])
    assert_write_failed(res, str(d / "model.toml"))
    assert snapshot(d) == before and leftovers(d) == []


def test_ulimit_f_during_demo_leaves_no_report(tmp_path):
    out = tmp_path / "demo"
    res = run_patched(FSIZE_LIMIT.format(limit=100_000), ["demo", "--out", str(out)])
    assert_write_failed(res, str(out))
    assert list(tmp_path.iterdir()) == []


def _userns_tmpfs() -> bool:
    import shutil as sh

    if sh.which("unshare") is None or sh.which("mount") is None:
        return False
    res = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c",
                          "mount -t tmpfs -o size=64k tmpfs /mnt 2>/dev/null || mount -t tmpfs -o size=64k tmpfs /tmp"],
                         capture_output=True, timeout=30)
    return res.returncode == 0


IN_TMPFS = r"""
import json, os, subprocess, sys
from pathlib import Path
fs, session, script = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
def listing():
    return sorted((str(p.relative_to(fs)), p.read_bytes().hex()[:64]) for p in fs.rglob("*") if p.is_file())
def run(*argv):
    r = subprocess.run([script, *argv], capture_output=True, text=True, timeout=300)
    return {"code": r.returncode, "err": r.stderr}
out = {}
(fs / "model.toml").write_bytes((session / "model.toml").read_bytes())
def fill_to(free_left):                                           # whole pages, so that free_left is exact
    st = os.statvfs(fs)
    with open(fs / "filler", "ab") as fh:
        fh.write(b"x" * (max(0, st.f_bavail * st.f_frsize - free_left) // 4096 * 4096))
fill_to(24 * 1024)                                                # room for a small file, not a session
before = listing()
out["simulate"] = run("simulate", "--out", str(fs / "s"), "--sets", "20")
out["simulate_same"] = listing() == before
fill_to(8192)                                     # two pages: one for the lock, one: less than a model
before = listing()
out["calibrate"] = run("calibrate", str(session), "--method", "pec", "--out", str(fs / "model.toml"))
out["calibrate_same"] = listing() == before
fd = os.open(fs / "filler", os.O_WRONLY | os.O_APPEND)           # now full to the last block
try:
    while True:
        os.write(fd, b"x" * 4096)
except OSError:
    pass
os.close(fd)
before = listing()
out["full"] = run("calibrate", str(session), "--method", "pec", "--out", str(fs / "model.toml"))
out["full_same"] = listing() == before
subprocess.run(["mount", "-o", "remount,ro", str(fs)], check=True)
out["readonly"] = run("export", "er3b-c30", "--format", "urdf", "--out", str(fs / "robot.urdf"))
out["readonly_same"] = listing() == before
print(json.dumps(out))
"""


@pytest.mark.skipif(not _userns_tmpfs(), reason="cannot mount a tmpfs (needs user namespaces or root)")
def test_a_real_full_and_read_only_tmpfs(session, tmp_path):
    d = copy(session, tmp_path / "s")
    assert main(["calibrate", str(d), "--method", "pec", "--out", str(d / "model.toml")]) == 0
    fs = tmp_path / "fs"
    fs.mkdir()
    (tmp_path / "in_tmpfs.py").write_text(IN_TMPFS)
    res = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c",
                          'mount -t tmpfs -o size=512k tmpfs "$1" && exec "$2" "$3" "$1" "$4" "$5"', "sh",
                          str(fs), sys.executable, str(tmp_path / "in_tmpfs.py"), str(d), perigon_script()],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.splitlines()[-1])
    for case in ("simulate", "calibrate"):           # the write fails half-way: exit 1, one line
        r = got[case]
        assert r["code"] == 1 and r["err"].count("\n") == 1 and "No space left on device" in r["err"], (case, r)
        assert got[f"{case}_same"], case
    r = got["full"]                                   # a full file system is refused up front
    assert r["code"] == 2 and "no space left" in r["err"].lower() and r["err"].count("\n") == 1, r
    assert got["full_same"]
    r = got["readonly"]
    assert r["code"] == 2 and "Read-only file system" in r["err"] and r["err"].count("\n") == 1, r
    assert got["readonly_same"]


# ---------------------------------------------------------------------------------------------- two processes


def test_two_simulates_into_one_folder_give_one_whole_session(tmp_path):
    out = tmp_path / "s"
    argv = lambda seed: [perigon_script(), "simulate", "--out", str(out), "--sets", "40", "--seed", str(seed)]  # noqa: E731
    procs = [subprocess.Popen(argv(seed), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for seed in (1, 2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    for code, err in results:
        assert code == 0 or (code == 2 and "another perigon process" in err), err
    assert any(code == 0 for code, _ in results)
    seed = int(next(line for line in (out / "truth.toml").read_text().splitlines()
                    if line.startswith("seed")).split("=")[1])
    ref = tmp_path / "ref"
    assert main(["simulate", "--out", str(ref), "--sets", "40", "--seed", str(seed)]) == 0
    assert snapshot(out) == snapshot(ref)             # all of one run, nothing of the other
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ref", "s"]
