"""`perigon acquire`: run the procedure on a rig and keep everything it records.

The output folder DIR (what `perigon calibrate DIR` reads):

* ``measurements.csv``: one row per recorded pose (the contract of `perigon.measurements`), appended,
  flushed and fsync'ed as each pose is taken, so a crash or a failed device loses nothing;
* ``rig.toml``, ``plan.toml`` (and ``nominal.toml`` when the rig names a robot file): the rig and plan
  of the session, written when it starts; a resumed session must use the same ones;
* ``session.jsonl``: the device log of every run (`perigon.devices.log`), replayable.

Nothing is written before everything has been checked: the rig, the plan, the devices file (and the
devices opened: the simulated world built, the replayed log read, the drivers connected), the
folder's own rig.toml, plan.toml and nominal.toml against those given, and with ``resume=True``
the rows on disk against the plan. A refused run leaves the folder and every input byte for byte as
they were. While a run writes the folder it holds its lock (`perigon.fileio.claim_output`): a second
`perigon acquire` into the same folder is refused.

**Resuming** (``resume=True``) continues after the last complete station, and is exact: a resumed
session records what the uninterrupted one records (the simulated devices draw their noise from the
commands, not from the order of the calls). A torn last line (a write cut by a power failure) is cut
off; a station cut between its two poses is acquired again from pose 1, as a station is always
measured in one go (table turned, pose 1 approached and centred, moved along the beam, pose 2
centred), and its earlier pose-1 row is moved from measurements.csv to session.jsonl (an
``{"event": "superseded"}`` entry holding the row as it was): nothing recorded is lost. Both are
reported as notes. Without ``resume`` an existing, non-empty measurements.csv is never touched.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from .errors import AcquisitionError, InputError, OutputError
from .measurements import Measurements, read_measurements
from .procedure import RecordedPose, acquisition_order, csv_header, pose_row, run_procedure


@dataclass
class AcquireResult:
    out: Path
    recorded: int            # poses recorded by this run
    on_disk: int             # rows in measurements.csv now
    total: int               # poses in the plan
    resumed_at: int          # rows found when the run started
    notes: list[str] = field(default_factory=list)


class _Rows:
    """measurements.csv, appended one flushed and fsync'ed row at a time."""

    def __init__(self, path: Path, n_joints: int):
        new = not path.exists() or path.stat().st_size == 0
        self.path = path
        self._fh = open(path, "a", encoding="utf-8", newline="")
        if new:
            self._put(csv_header(n_joints))

    def _put(self, line: str) -> None:
        try:
            self._fh.write(line + "\n")
            self._fh.flush()
            os.fsync(self._fh.fileno())
        except OSError as exc:           # e.g. no space left: say which file
            raise OSError(exc.errno, exc.strerror, str(self.path)) from exc

    def append(self, pose: RecordedPose) -> None:
        self._put(pose_row(pose))

    def close(self) -> None:
        self._fh.close()


def _same_doc(a, b, rel: float = 1e-12) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_doc(a[k], b[k], rel) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_doc(x, y, rel) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        try:
            return math.isclose(float(a), float(b), rel_tol=rel, abs_tol=rel)
        except (TypeError, ValueError):
            return False
    return a == b


def _load_inputs(rig_path: str, plan_path: str):
    from .model import builtin_names, load_robot
    from .plan import load_plan
    from .preflight import check_plan_robot
    from .rig import load_rig

    rig = load_rig(rig_path)
    spec = rig.robot
    if spec not in builtin_names():
        p = Path(spec)
        spec = str(p if p.is_absolute() else Path(rig_path).parent / p)
    nominal = load_robot(spec)
    plan = load_plan(plan_path, n_placements=len(rig.placements))
    check_plan_robot(plan, plan_path, nominal)
    saved_rig = replace(rig, robot=rig.robot if rig.robot in builtin_names() else "nominal.toml")
    return rig, nominal, plan, saved_rig


def _newline_before(fh, pos: int) -> int:
    """Offset just after the last line end before byte ``pos`` of the open file ``fh`` (0 if none)."""
    while pos > 0:
        start = max(0, pos - 65536)
        fh.seek(start)
        k = fh.read(pos - start).rfind(b"\n")
        if k >= 0:
            return start + k + 1
        pos = start
    return 0


def _complete_length(path: Path) -> int:
    """Bytes of ``path`` up to and including its last line end (the rest is a torn last line)."""
    with open(path, "rb") as fh:
        return _newline_before(fh, path.stat().st_size)


def _line_start(path: Path, end: int) -> int:
    """Offset where the last non-blank line before byte ``end`` starts."""
    with open(path, "rb") as fh:
        pos = end
        while pos > 0:
            start = max(0, pos - 65536)
            fh.seek(start)
            stripped = fh.read(pos - start).rstrip(b"\r\n \t")
            if stripped:
                return _newline_before(fh, start + len(stripped))
            pos = start
    return 0


def _head(m: Measurements, k: int) -> Measurements:
    """The first ``k`` rows of ``m``."""
    return Measurements(set=m.set[:k], station=m.station[:k], pose=m.pose[:k], q=m.q[:k], uv=m.uv[:k],
                        placement=m.placement[:k], time_s=m.time_s[:k],
                        rows=None if m.rows is None else m.rows[:k])


def _truncate(path: Path, size: int) -> None:
    with open(path, "r+b") as fh:
        fh.truncate(size)
        fh.flush()
        os.fsync(fh.fileno())


@dataclass
class _OnDisk:
    """What a session folder holds, as checked before anything is written."""

    done: Measurements | None = None     # complete stations on disk (rows to keep)
    keep_bytes: int | None = None        # measurements.csv is cut to this length before the run
    torn: str | None = None              # a torn last line to cut off
    superseded: str | None = None        # the pose-1 row of a station cut between its poses
    superseded_label: str = ""


def _check_folder(folder: Path, *, resume: bool, rig_path: str, plan_path: str, saved_rig, plan, nominal,
                  notes: list[str]) -> _OnDisk:
    """Refuse (InputError) a folder that must not be written; what to keep of it (nothing written)."""
    from .model import load_robot
    from .plan import load_plan
    from .procedure import resume_point
    from .rig import load_rig

    state = _OnDisk()
    if not folder.exists():
        if resume:
            notes.append(f"nothing to resume in {folder}: starting the session")
        return state
    if not folder.is_dir():
        raise InputError("--out must be a folder", path=str(folder))
    given = {"rig.toml": (saved_rig, load_rig, rig_path), "plan.toml": (plan, load_plan, plan_path)}
    for name, (obj, load, src) in given.items():
        p = folder / name
        if p.exists() and not _same_doc(load(p).to_toml_dict(), obj.to_toml_dict()):
            raise InputError(f"differs from the {name[:-5]} given now ({src}); a session folder holds one session: "
                             f"a session is resumed with the rig and plan it was started with, a new one goes into "
                             f"another --out", path=str(p))
    nom = folder / "nominal.toml"
    if saved_rig.robot == "nominal.toml" and nom.exists():
        if not _same_doc(load_robot(nom).to_toml_dict(), nominal.to_toml_dict()):
            raise InputError(f"differs from the robot the rig names ({saved_rig.robot} beside {rig_path}); a "
                             "session folder holds one session", path=str(nom))
    mpath = folder / "measurements.csv"
    if not mpath.exists() or mpath.stat().st_size == 0:
        if resume:
            notes.append(f"nothing to resume in {folder}: starting the session")
        return state
    if not resume:
        raise InputError("already holds measurements; pass --resume to continue this session, or choose "
                         "another --out", path=str(mpath))
    keep = _complete_length(mpath)
    if keep < mpath.stat().st_size:
        with open(mpath, "rb") as fh:
            fh.seek(keep)
            state.torn = fh.read().decode("utf-8", "replace")
    done = read_measurements(mpath, nominal.n_joints, partial=True, upto=keep) if keep else None
    if keep == 0:                        # only a torn header: nothing recorded yet
        done = None
    if done is not None and len(done):
        order = acquisition_order(plan)
        resume_point(order, done, str(mpath))           # the rows follow this plan (else refused)
        if len(done) % 2 == 1:                          # cut between pose 1 and pose 2 of a station
            start = _line_start(mpath, keep)
            with open(mpath, "rb") as fh:
                fh.seek(start)
                state.superseded = fh.read(keep - start).decode("utf-8").rstrip("\r\n")
            state.superseded_label = order[len(done) - 1].label()
            done = _head(done, len(done) - 1)
            keep = start
    else:
        done = None
    state.done, state.keep_bytes = done, keep
    return state


def _start_epoch(log_path: Path, done: Measurements | None) -> float | None:
    if log_path.exists():
        with open(log_path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if entry.get("event") == "open" and "time" in entry:
                    return float(entry["time"])
    if done is not None and len(done) and math.isfinite(done.time_s[-1]):
        import time

        return time.time() - float(done.time_s[-1])
    return None


def acquire_folder(rig_path: str, plan_path: str, devices_path: str, out: str, *, resume: bool = False,
                   progress: Callable[[RecordedPose, int, int], None] | None = None,
                   change_placement: Callable[[int], None] | None = None) -> AcquireResult:
    """Run `perigon acquire` (see module doc); raises AcquisitionError (exit 1) or InputError (exit 2)."""
    import contextlib

    from .devices import load_devices_config, open_devices
    from .devices.log import SessionLog, logged_devices
    from .fileio import claim_output
    from .controller import ServoSettings

    # ---- 1. everything checked, nothing written
    rig, nominal, plan, saved_rig = _load_inputs(rig_path, plan_path)
    cfg = load_devices_config(devices_path)
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise InputError("--out must be a folder", path=str(folder))
    claim_output(folder)                 # a second acquire into this folder is refused from here on
    notes: list[str] = []
    on_disk = _check_folder(folder, resume=resume, rig_path=rig_path, plan_path=plan_path, saved_rig=saved_rig,
                            plan=plan, nominal=nominal, notes=notes)
    done = on_disk.done
    mpath, log_path = folder / "measurements.csv", folder / "session.jsonl"
    order = acquisition_order(plan)
    n_done = 0 if done is None else len(done)
    s = cfg.session
    servo = ServoSettings(tol_mm=s.servo_tol_um * 1e-3, max_iter=s.servo_max_moves)
    start_epoch = _start_epoch(log_path, done) if done is not None else None
    # the devices next: a bad simulated world, a missing or garbled replay log, a device that does not
    # answer are found before the folder is touched
    raw = open_devices(cfg, rig, nominal, start_epoch=start_epoch, change_placement=change_placement)

    # ---- 2. the first write
    log = rows = devices = None
    recorded = 0
    try:
        folder.mkdir(parents=True, exist_ok=True)
        log = SessionLog(log_path)
        devices = logged_devices(raw, log, resume=done is not None or on_disk.superseded is not None)
        if on_disk.superseded is not None:
            log.write({"event": "superseded", "label": on_disk.superseded_label, "row": on_disk.superseded,
                       "reason": "the station was cut between its two poses; it is acquired again from pose 1"})
        if on_disk.keep_bytes is not None and on_disk.keep_bytes < mpath.stat().st_size:
            _truncate(mpath, on_disk.keep_bytes)
        if on_disk.torn is not None:
            notes.append(f"cut off an incomplete last line of {mpath} (a write interrupted mid-row): {on_disk.torn!r}")
        if on_disk.superseded is not None:
            notes.append(f"{on_disk.superseded_label} was the last row on disk, without its pose 2: the station is "
                         f"acquired again from pose 1 (the earlier row is kept in {log_path})")
        if not (folder / "rig.toml").exists():
            saved_rig.save(folder / "rig.toml")
        if not (folder / "plan.toml").exists():
            plan.save(folder / "plan.toml", comment="the plan of this perigon acquire session")
        if saved_rig.robot == "nominal.toml" and not (folder / "nominal.toml").exists():
            nominal.save(folder / "nominal.toml")
        rows = _Rows(mpath, nominal.n_joints)

        def record(pose: RecordedPose) -> None:
            nonlocal recorded
            rows.append(pose)
            recorded += 1
            log.write({"event": "record", "index": pose.step.index, "label": pose.step.label()})
            if progress is not None:
                progress(pose, n_done + recorded, len(order))

        run_procedure(devices, nominal, rig, plan, on_record=record, done=done, servo=servo,
                      settle_timeout_s=s.settle_timeout_s, table_tolerance_deg=s.table_tolerance_deg,
                      min_sum_v=s.min_sum_v, path=str(mpath))
    except AcquisitionError as exc:
        kept = n_done + recorded
        raise AcquisitionError(f"{exc} -- {kept} of {len(order)} poses are in {mpath}; fix the cause and "
                               f"rerun with --resume to continue") from exc
    except (OSError, OutputError) as exc:    # disk full, file too large, the folder gone: the run stops here
        kept = n_done + recorded
        what = (f"{exc}" if isinstance(exc, OutputError)
                else f"cannot write {exc.filename or mpath}: {exc.strerror or exc}")
        raise AcquisitionError(f"{what} -- {kept} of {len(order)} poses are in {mpath}; make room and rerun with "
                               f"--resume to continue") from exc
    finally:
        for closing in (lambda: devices.close() if devices is not None else raw.close(),
                        lambda: rows.close() if rows is not None else None,
                        lambda: log.write({"event": "close", "recorded": recorded}) if log is not None else None,
                        lambda: log.close() if log is not None else None):
            with contextlib.suppress(OSError):
                closing()
    return AcquireResult(out=folder, recorded=recorded, on_disk=n_done + recorded, total=len(order),
                         resumed_at=n_done, notes=notes)
