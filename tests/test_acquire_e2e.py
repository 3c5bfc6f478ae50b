"""End to end: `perigon acquire` through the three emulators over their real protocols.

The KPA101s answer APT frames on pseudo-terminals, the table's controller Modbus TCP and the robot
controller OPC UA, both on 127.0.0.1; all wrap one simulated world. The emulators run for the whole
module (started and stopped here); each test gives them a fresh world.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pylablib")
pytest.importorskip("pymodbus")
pytest.importorskip("asyncua")

from perigon.calibrate import load_session  # noqa: E402
from perigon.cli import main  # noqa: E402
from perigon.devices.emulators import EmulatedRig  # noqa: E402
from perigon.measurements import read_measurements  # noqa: E402
from perigon.model import load_robot  # noqa: E402
from perigon.plan import paper_plan  # noqa: E402
from perigon.procedure import acquisition_order  # noqa: E402
from perigon.rig import default_rig  # noqa: E402
from perigon.sim.world import make_world  # noqa: E402

SEED = 11
NOMINAL = load_robot("er3b-c30")
RIG = default_rig()
PLAN = paper_plan(2)
ORDER = [s.label() for s in acquisition_order(PLAN)]


def _world():
    return make_world(NOMINAL, RIG, "paper-table1", seed=SEED)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    RIG.save(d / "rig.toml")
    PLAN.save(d / "plan.toml")
    (d / "sim.toml").write_text(f'backend = "simulated"\n[simulated]\nseed = {SEED}\nerrors = "paper-table1"\n')
    return {"rig": d / "rig.toml", "plan": d / "plan.toml", "sim": d / "sim.toml", "dir": d}


@pytest.fixture(scope="module")
def emulated(files):
    with EmulatedRig(_world(), NOMINAL, seed=SEED) as emu:
        emu.write_devices_toml(files["dir"] / "emulated.toml")
        yield emu


@pytest.fixture()
def emu(emulated):
    emulated.reset(_world(), seed=SEED)
    return emulated


def _acquire(files, devices, out, *extra) -> int:
    return main(["acquire", "--rig", str(files["rig"]), "--plan", str(files["plan"]), "--devices", str(devices),
                 "--out", str(out), "--quiet", *extra])


def _rows(path: Path) -> list[list[str]]:
    """Rows without time_s (wall-clock seconds through the drivers)."""
    return [line.split(",")[:-1] for line in path.read_text().splitlines()[1:]]


@pytest.fixture(scope="module")
def uninterrupted(files, emulated, tmp_path_factory) -> Path:
    emulated.reset(_world(), seed=SEED)
    out = tmp_path_factory.mktemp("uninterrupted")
    assert _acquire(files, files["dir"] / "emulated.toml", out) == 0
    return out / "measurements.csv"


def test_two_sets_through_the_emulators_agree_with_the_direct_simulated_backend(files, uninterrupted, tmp_path):
    direct = tmp_path / "direct"
    assert _acquire(files, files["sim"], direct) == 0
    a = read_measurements(uninterrupted)
    b = read_measurements(direct / "measurements.csv")
    assert len(a) == len(b) == 20
    assert [(s, k, p) for s, k, p in zip(a.set, a.station, a.pose)] == [(s, k, p) for s, k, p in zip(b.set, b.station, b.pose)]
    assert np.all(np.hypot(*a.uv.T) <= 1e-3)
    # the same world and seed; the draws differ with the joints the controller was sent (degrees on the
    # wire, a 16-bit PSD readout), so the recorded poses agree to the robot's repeatability (~0.02 mm)
    d = np.linalg.norm(NOMINAL.fk(a.q)[:, :3, 3] - NOMINAL.fk(b.q)[:, :3, 3], axis=1)
    assert d.max() < 0.1 and np.sqrt(np.mean(d ** 2)) < 0.05
    assert np.abs(np.degrees(a.q - b.q)).max() < 0.02
    session = load_session(uninterrupted.parent)           # what perigon calibrate reads
    assert len(session.measurements) == 20


def test_a_connection_dropped_mid_set_then_resume_gives_the_uninterrupted_dataset(files, emu, uninterrupted,
                                                                                    tmp_path, capsys):
    out = tmp_path / "cut"
    emu.robot.faults.drop_on_approach = 13             # set 2, station A, pose 1 (2 approaches per station)
    assert _acquire(files, files["dir"] / "emulated.toml", out) == 1
    err = capsys.readouterr().err
    assert re.match(r"perigon: set 2, station A, pose 1: robot \(OPC UA opc.tcp://127.0.0.1:\d+/perigon/\): "
                    r"disconnected while the joint move", err), err
    assert "12 of 20 poses are in" in err and "--resume" in err and err.count("\n") == 1
    assert _rows(out / "measurements.csv") == _rows(uninterrupted)[:12]
    emu.reset_faults()                                 # the cable is back
    assert _acquire(files, files["dir"] / "emulated.toml", out, "--resume") == 0
    assert _rows(out / "measurements.csv") == _rows(uninterrupted)
    t = read_measurements(out / "measurements.csv").time_s      # complete and valid
    assert np.all(np.diff(t) >= 0) and t[0] >= 0                 # seconds since the session started, across runs


def test_a_drop_between_pose_1_and_pose_2_is_resumed_exactly(files, emu, uninterrupted, tmp_path, capsys):
    """The station cut between its poses is acquired again from pose 1: the resumed file is the
    uninterrupted one (issue 17), and the earlier pose-1 row is kept in session.jsonl."""
    out = tmp_path / "cut"
    emu.robot.faults.drop_on_approach = 14             # the tool move to set 2, station A, pose 2
    assert _acquire(files, files["dir"] / "emulated.toml", out) == 1
    assert "set 2, station A, pose 2: robot (OPC UA" in capsys.readouterr().err
    cut_row = (out / "measurements.csv").read_text().splitlines()[-1]
    emu.reset_faults()
    assert _acquire(files, files["dir"] / "emulated.toml", out, "--resume") == 0
    err = capsys.readouterr().err
    assert "set 2, station A, pose 1 was the last row on disk, without its pose 2" in err
    assert _rows(out / "measurements.csv") == _rows(uninterrupted)
    log = [json.loads(line) for line in (out / "session.jsonl").read_text().splitlines()]
    kept = [e for e in log if e.get("event") == "superseded"]
    assert len(kept) == 1 and kept[0]["row"] == cut_row and kept[0]["label"] == "set 2, station A, pose 1"


def _failed_step(err: str) -> int:
    m = re.match(r"perigon: (set \d, station [OABCD], pose [12]): ", err)
    assert m, err
    return ORDER.index(m.group(1))


def test_a_garbled_apt_frame_stops_the_run_naming_device_and_step_with_earlier_rows_on_disk(files, emu, uninterrupted,
                                                                                           tmp_path, capsys):
    out = tmp_path / "garbled"
    emu.psd2.faults.garble_after = 9
    assert _acquire(files, files["dir"] / "emulated.toml", out) == 1
    err = capsys.readouterr().err
    assert re.search(r": psd2 \(KPA101 on /dev/pts/\d+\): garbled APT frame while reading the spot position", err), err
    k = _failed_step(err)
    assert 2 < k < 20 and f"{k} of 20 poses are in" in err
    assert _rows(out / "measurements.csv") == _rows(uninterrupted)[:k]


def test_a_modbus_exception_stops_the_run_naming_device_and_step_with_earlier_rows_on_disk(files, emu, uninterrupted,
                                                                                          tmp_path, capsys):
    out = tmp_path / "exception"
    emu.table.faults.exception_after = 40
    assert _acquire(files, files["dir"] / "emulated.toml", out) == 1
    err = capsys.readouterr().err
    assert re.search(r": table \(Modbus TCP 127.0.0.1:\d+, unit 1\): Modbus exception 4 \(server device failure\) "
                     r"while [a-z ]+ \(register \d+\)", err), err
    k = _failed_step(err)
    assert 0 < k < 20 and f"{k} of 20 poses are in" in err
    assert _rows(out / "measurements.csv") == _rows(uninterrupted)[:k]
