"""`perigon acquire` on the simulated and replay backends: files, resume, validation, custom adapters."""
from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

from perigon.calibrate import load_session
from perigon.cli import main
from perigon.devices.config import load_devices_config
from perigon.errors import InputError
from perigon.measurements import read_measurements
from perigon.plan import paper_plan
from perigon.rig import default_rig

SIM = """backend = "simulated"
[simulated]
seed = 7
errors = "paper-table1"
"""


@pytest.fixture()
def inputs(tmp_path: Path) -> dict[str, str]:
    default_rig().save(tmp_path / "rig.toml")
    paper_plan(2).save(tmp_path / "plan.toml")
    (tmp_path / "sim.toml").write_text(SIM)
    return {"rig": str(tmp_path / "rig.toml"), "plan": str(tmp_path / "plan.toml"), "devices": str(tmp_path / "sim.toml")}


def _acquire(inputs, out, *extra, devices=None) -> int:
    return main(["acquire", "--rig", inputs["rig"], "--plan", inputs["plan"], "--devices", devices or inputs["devices"],
                 "--out", str(out), *extra])


def test_acquire_writes_a_folder_calibrate_reads_and_shows_progress(inputs, tmp_path, capsys):
    out = tmp_path / "run"
    assert _acquire(inputs, out) == 0
    captured = capsys.readouterr()
    assert "acquired 20 poses (20 of 20 in" in captured.out
    assert "[1/20] set 1, station O, pose 1: centred to" in captured.err
    assert "[20/20] set 2, station D, pose 2" in captured.err
    for name in ("measurements.csv", "rig.toml", "plan.toml", "session.jsonl"):
        assert (out / name).exists(), name
    m = read_measurements(out / "measurements.csv")
    assert len(m) == 20 and np.all(np.hypot(*m.uv.T) <= 1e-3)
    session = load_session(out)
    assert session.nominal.name.startswith("ER3B") and len(session.measurements) == 20
    log = [json.loads(line) for line in (out / "session.jsonl").read_text().splitlines()]
    assert log[0]["event"] == "open" and log[0]["backend"] == "simulated" and log[-1]["event"] == "close"
    assert sum(e.get("event") == "record" for e in log) == 20


def test_an_existing_session_is_never_overwritten_and_resume_of_a_complete_one_does_nothing(inputs, tmp_path, capsys):
    out = tmp_path / "run"
    assert _acquire(inputs, out, "--quiet") == 0
    before = (out / "measurements.csv").read_bytes()
    assert _acquire(inputs, out) == 2
    assert "already holds measurements; pass --resume" in capsys.readouterr().err
    assert _acquire(inputs, out, "--resume") == 0
    assert "acquired 0 poses (resumed after 20 poses; 20 of 20" in capsys.readouterr().out
    assert (out / "measurements.csv").read_bytes() == before


def test_resume_continues_a_cut_file_and_ends_with_the_uninterrupted_dataset(inputs, tmp_path):
    full, cut = tmp_path / "full", tmp_path / "cut"
    assert _acquire(inputs, full, "--quiet") == 0
    lines = (full / "measurements.csv").read_text().splitlines(keepends=True)
    cut.mkdir()
    for name in ("rig.toml", "plan.toml"):
        (cut / name).write_bytes((full / name).read_bytes())
    (cut / "measurements.csv").write_text("".join(lines[:9]) + lines[9][:25])      # 8 rows + a torn 9th
    assert _acquire(inputs, cut, "--resume", "--quiet") == 0
    assert (cut / "measurements.csv").read_text() == "".join(lines)


def test_resume_with_another_plan_or_rig_is_refused(inputs, tmp_path, capsys):
    out = tmp_path / "run"
    assert _acquire(inputs, out, "--quiet") == 0
    other = tmp_path / "other-plan.toml"
    paper_plan(3).save(other)
    assert main(["acquire", "--rig", inputs["rig"], "--plan", str(other), "--devices", inputs["devices"], "--out",
                 str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "plan.toml: differs from the plan given now" in err and err.count("\n") == 1


def test_replay_of_a_session_log_reproduces_the_measurements_and_reports_divergence(inputs, tmp_path, capsys):
    out = tmp_path / "run"
    assert _acquire(inputs, out, "--quiet") == 0
    replay = tmp_path / "replay.toml"
    replay.write_text(f'backend = "replay"\n[replay]\nlog = "{out / "session.jsonl"}"\n')
    assert _acquire(inputs, tmp_path / "again", "--quiet", devices=str(replay)) == 0
    assert (tmp_path / "again" / "measurements.csv").read_bytes() == (out / "measurements.csv").read_bytes()
    changed = tmp_path / "changed.toml"
    changed.write_text(replay.read_text() + "[session]\nservo_tol_um = 0.2\n")
    capsys.readouterr()
    assert _acquire(inputs, tmp_path / "diverged", "--quiet", devices=str(changed)) == 1
    err = capsys.readouterr().err
    assert "diverges at call" in err and "--resume" in err and err.count("\n") == 1


DRIVERS = """[robot]
driver = "opcua"
url = "opc.tcp://10.0.0.2:4840"
[robot.nodes]
joints = "ns=2;s=J"
object = "ns=2;s=R"
move_joints = "ns=2;s=MJ"
move_tool = "ns=2;s=MT"
[table]
driver = "modbus"
host = "10.0.0.3"
[table.registers]
target = { address = 0 }
position = { address = 10, kind = "input" }
[psd1]
driver = "kpa101"
port = "/dev/ttyUSB0"
[psd2]
driver = "kpa101"
port = "/dev/ttyUSB1"
"""


@pytest.mark.parametrize("change, message", [
    (('', 'backend = "simulated"\n[simulated]\nsed = 1\n'), r"\[simulated\]: unknown key\(s\) sed"),
    (('', 'backend = "hardware"\n'), "backend must be one of drivers, simulated, replay"),
    (('[table]\ndriver = "modbus"\nhost = "10.0.0.3"\n', '[tablet]\n'), r"unknown top-level key\(s\) tablet"),
    (('object = "ns=2;s=R"\n', ''), r"robot.nodes.object is missing"),
    (('driver = "opcua"', 'driver = "kuka"'), r"robot.driver must be 'opcua' or \"module:Class\""),
    (('port = "/dev/ttyUSB0"\n', 'port = "/dev/ttyUSB0"\ntimout_s = 2\n'), r"\[psd1\]: unknown key\(s\) timout_s"),
    (('port = "/dev/ttyUSB1"\n', 'port = "/dev/ttyUSB1"\naxes = ["x", "x"]\n'), r"psd2.axes must map"),
    (('host = "10.0.0.3"\n', 'host = "10.0.0.3"\ntransport = "udp"\n'), r"table.transport must be one of tcp, rtu"),
])
def test_a_bad_devices_file_is_an_input_error_naming_the_field(tmp_path, change, message):
    assert load_devices_config(_write(tmp_path, DRIVERS)).backend == "drivers"
    old, new = change
    text = (DRIVERS.replace(old, new, 1) if old else new)
    assert text != DRIVERS
    path = _write(tmp_path, text)
    with pytest.raises(InputError, match=message):
        load_devices_config(path)


def _write(folder: Path, text: str) -> Path:
    path = folder / "devices.toml"
    path.write_text(text)
    return path


ADAPTER = '''
import numpy as np
from perigon.errors import DeviceError

class FlakyRobot:
    """An adapter of the user's own: a robot that loses its link at the 5th joint move."""
    def __init__(self, name, config):
        from perigon.devices.simulated import SimulatedRig, SimulatedRobot
        self.name = f"{name} (my controller at {config['address']})"
        self.moves = 0
        self.inner = None

    def attach(self, robot):
        self.inner = robot

    def joints(self):
        return self.inner.joints()

    def move_joints(self, q, *, fine=False):
        self.moves += 1
        if self.moves == 5:
            raise DeviceError(self.name, "timed out: no answer to the joint move within 2 s")
        self.inner.move_joints(q, fine=fine)

    def move_along_tool(self, d):
        self.inner.move_along_tool(d)

    def close(self):
        pass
'''


def test_a_users_own_adapter_is_named_module_colon_class_and_its_failure_names_device_and_step(
        inputs, tmp_path, monkeypatch, capsys):
    (tmp_path / "my_adapter.py").write_text(textwrap.dedent(ADAPTER))
    monkeypatch.syspath_prepend(str(tmp_path))
    import perigon.devices as devices_mod

    original = devices_mod.open_devices

    def open_with_adapter(cfg, rig, nominal, **kw):
        # the user's robot adapter, driving the simulated world for the sake of the test
        import my_adapter

        sim = devices_mod._simulated(load_devices_config(inputs["devices"]), rig, nominal)
        robot = devices_mod._custom("robot", "my_adapter:FlakyRobot", cfg.sections["robot"], cfg.source)
        assert isinstance(robot, my_adapter.FlakyRobot)
        robot.attach(sim.robot)
        sim.robot = robot
        return sim

    monkeypatch.setattr(devices_mod, "open_devices", open_with_adapter)
    dev = tmp_path / "mine.toml"
    dev.write_text('[robot]\ndriver = "my_adapter:FlakyRobot"\naddress = "10.0.0.7"\n'
                   '[table]\ndriver = "my_adapter:X"\n[psd1]\ndriver = "my_adapter:X"\n[psd2]\ndriver = "my_adapter:X"\n')
    cfg = load_devices_config(dev)
    assert cfg.sections["robot"]["address"] == "10.0.0.7"
    out = tmp_path / "run"
    assert _acquire(inputs, out, "--quiet", devices=str(dev)) == 1
    err = capsys.readouterr().err
    assert err.startswith("perigon: set 1, station A, pose 1: robot (my controller at 10.0.0.7): timed out")
    assert "2 of 20 poses are in" in err
    assert len(read_measurements(out / "measurements.csv", partial=True)) == 2
    monkeypatch.setattr(devices_mod, "open_devices", original)


def test_the_readme_devices_file_is_valid(tmp_path):
    from perigon.devices.modbus_table import registers_from_config

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("## Running on a real rig"):]
    block = section[section.index("```toml\n") + 8:]
    block = block[:block.index("```")]
    cfg = load_devices_config(_write(tmp_path, block))
    assert cfg.backend == "drivers" and set(cfg.sections) == {"robot", "table", "psd1", "psd2"}
    regs = registers_from_config(cfg.sections["table"]["registers"], cfg.source)
    assert (regs.target.address, regs.start_address, regs.position.kind, regs.fault_bit) == (0, 2, "input", 1)
    assert cfg.sections["robot"]["nodes"]["move_tool"] == "s=Robot.MoveLinearTool"
    assert "| `perigon acquire --rig RIG.toml --plan PLAN.toml --devices DEVICES.toml --out DIR [--resume]" in readme


# ---------------------------------------------------------------------------------------------- issue 17


def tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()} if d.exists() else {}


def test_a_refused_resume_leaves_the_session_byte_identical(inputs, tmp_path, capsys):
    """The torn last line used to be cut before the refusal (another plan) was raised."""
    out = tmp_path / "run"
    assert _acquire(inputs, out, "--quiet") == 0
    text = (out / "measurements.csv").read_text()
    (out / "measurements.csv").write_text(text[:len(text) * 2 // 3 - 7])         # a torn last line
    before = tree(tmp_path)
    other = tmp_path / "other-plan.toml"
    paper_plan(3).save(other)
    before = tree(tmp_path)
    assert main(["acquire", "--rig", inputs["rig"], "--plan", str(other), "--devices", inputs["devices"], "--out",
                 str(out), "--resume", "--quiet"]) == 2
    assert "plan.toml: differs from the plan given now" in capsys.readouterr().err
    assert tree(tmp_path) == before


@pytest.mark.parametrize("devices, message", [
    ('backend = "simulated"\n[simulated]\nerrors = "paper-tabel1"\n', "simulated.errors = 'paper-tabel1' is neither"),
    ('backend = "replay"\n[replay]\nlog = "absent.jsonl"\n', "session log not found"),
    ('backend = "replay"\n[replay]\nlog = "garbage.jsonl"\n', "not a JSON line"),
])
def test_a_refused_acquire_writes_nothing_and_a_corrected_run_is_consistent(inputs, tmp_path, capsys, devices,
                                                                           message):
    (tmp_path / "garbage.jsonl").write_text('{"event": "open"}\nnot json\n{"event": "close"}\n')
    bad = tmp_path / "bad.toml"
    bad.write_text(devices)
    out = tmp_path / "run"
    two = tmp_path / "two-sets.toml"
    paper_plan(2).save(two)
    assert main(["acquire", "--rig", inputs["rig"], "--plan", str(two), "--devices", str(bad), "--out", str(out),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not out.exists() and not (tmp_path / ".run.perigon-lock").exists()
    three = tmp_path / "three-sets.toml"                                      # the corrected run
    paper_plan(3).save(three)
    assert main(["acquire", "--rig", inputs["rig"], "--plan", str(three), "--devices", inputs["devices"], "--out",
                 str(out), "--quiet"]) == 0
    from perigon.plan import load_plan

    assert len(load_session(out).measurements) == 30 and load_plan(out / "plan.toml").n_sets == 3


def test_a_folder_started_with_another_plan_is_refused(inputs, tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    paper_plan(3).save(out / "plan.toml")              # a session that never recorded a pose
    before = tree(tmp_path)
    assert _acquire(inputs, out, "--quiet") == 2
    assert "plan.toml: differs from the plan given now" in capsys.readouterr().err
    assert tree(tmp_path) == before


def test_q_hint_of_another_length_names_the_plan(inputs, tmp_path, capsys):
    plan = tmp_path / "hinted.toml"
    text = Path(inputs["plan"]).read_text().replace('wrist = "default"', 'wrist = "default"\nq_hint_deg = [1.0, 2.0, 3.0, 4.0, 5.0]', 1)
    plan.write_text(text)
    assert main(["acquire", "--rig", inputs["rig"], "--plan", str(plan), "--devices", inputs["devices"], "--out",
                 str(tmp_path / "run"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"perigon: error: {plan}") and "q_hint_deg has 5 joint angles" in err
    assert not (tmp_path / "run").exists()


HELD_ACQUIRE = """
import os, sys, time
import perigon.procedure as procedure
real, calls = procedure._centre, [0]
ready, go = sys.argv.pop(1), sys.argv.pop(1)
def held(*a, **k):
    calls[0] += 1
    if calls[0] == 3:                      # mid-session: say so, then wait for the test's go-ahead
        open(ready, "w").close()
        deadline = time.monotonic() + 120
        while not os.path.exists(go) and time.monotonic() < deadline:
            time.sleep(0.02)
    return real(*a, **k)
procedure._centre = held
from perigon.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_two_acquires_into_one_folder_one_is_refused(inputs, tmp_path):
    """Two real processes: both used to exit 0 with 20 duplicated rows."""
    import subprocess
    import sys

    import time

    out = tmp_path / "run"
    ready, go = tmp_path / "ready", tmp_path / "go"
    argv = ["acquire", "--rig", inputs["rig"], "--plan", inputs["plan"], "--devices", inputs["devices"], "--out",
            str(out), "--quiet"]
    first = subprocess.Popen([sys.executable, "-c", HELD_ACQUIRE, str(ready), str(go), *argv],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not ready.exists() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ready.exists(), first.stderr.read()
        second = subprocess.run([sys.executable, "-c", "import sys; from perigon.cli import main; sys.exit(main())",
                                 *argv, "--resume"], capture_output=True, text=True, timeout=120)
    finally:
        go.touch()
    first_err = first.communicate(timeout=120)[1]
    assert first.returncode == 0, first_err
    assert second.returncode == 2 and "another perigon process" in second.stderr and str(out) in second.stderr, \
        second.stderr
    m = read_measurements(out / "measurements.csv")                         # complete, no duplicated row
    assert len(m) == 20


AT_RECORD = """
import os, signal, sys
import perigon.acquisition as acquisition
SIG, NTH = signal.{sig}, {nth}
real = acquisition._Rows.append
count = [0]
def append(self, pose):
    real(self, pose)
    count[0] += 1
    if count[0] == NTH:
        signal.raise_signal(SIG)
acquisition._Rows.append = append
{extra}
from perigon.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("sig, code", [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_signal_mid_session_keeps_every_row_and_resume_gives_the_uninterrupted_file(inputs, tmp_path, sig, code):
    import subprocess
    import sys

    full, cut = tmp_path / "full", tmp_path / "cut"
    assert _acquire(inputs, full, "--quiet") == 0
    argv = ["acquire", "--rig", inputs["rig"], "--plan", inputs["plan"], "--devices", inputs["devices"], "--out",
            str(cut), "--quiet"]
    res = subprocess.run([sys.executable, "-c", AT_RECORD.format(sig=sig, nth=7, extra=""), *argv],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == code and "Traceback" not in res.stderr, res.stderr
    lines = (cut / "measurements.csv").read_text().splitlines()
    assert len(lines) == 1 + 7
    assert _acquire(inputs, cut, "--resume", "--quiet") == 0           # pose 1 of a station: again from it
    assert (cut / "measurements.csv").read_bytes() == (full / "measurements.csv").read_bytes()


def test_a_full_disk_mid_session_is_one_line_exit_1_and_resume_completes_it(inputs, tmp_path):
    import subprocess
    import sys

    full, cut = tmp_path / "full", tmp_path / "cut"
    assert _acquire(inputs, full, "--quiet") == 0
    size = 20_000                     # bytes per file: the session log reaches it first, mid-session
    limit = f"import resource\nresource.setrlimit(resource.RLIMIT_FSIZE, ({size}, {size}))"
    argv = ["acquire", "--rig", inputs["rig"], "--plan", inputs["plan"], "--devices", inputs["devices"], "--out",
            str(cut), "--quiet"]
    res = subprocess.run([sys.executable, "-c", AT_RECORD.format(sig="SIGTERM", nth=10 ** 6, extra=limit), *argv],
                         capture_output=True, text=True, timeout=120)
    lines = res.stderr.splitlines()
    assert res.returncode == 1 and len(lines) == 1, res.stderr
    m = re.match(rf"perigon: cannot write {re.escape(str(cut))}/(session.jsonl|measurements.csv): File too large -- "
                 r"(\d+) of 20 poses are in .*; make room and rerun with --resume", lines[0])
    assert m, lines[0]
    kept = int(m.group(2))
    assert 0 < kept < 20 and len(read_measurements(cut / "measurements.csv", partial=True)) == kept
    assert _acquire(inputs, cut, "--resume", "--quiet") == 0           # the torn row is cut, the rest acquired
    assert (cut / "measurements.csv").read_bytes() == (full / "measurements.csv").read_bytes()
