"""The session log (``session.jsonl``): every device call of a run, its answer or its failure.

One JSON object per line, appended and flushed as the run goes:

* ``{"event": "open", "time": <unix s>, "resume": false, "backend": "drivers", "devices": {...}}``
  starts a run (a resumed session appends a second run to the same log);
* ``{"event": "step", "index": 4, "label": "set 1, station B, pose 1"}`` before each step;
* ``{"dev": "robot", "op": "move_joints", "args": [[...], true], "ret": null}`` for each call (q in
  rad, lengths in mm, table angles in deg), or ``"error": {"device": ..., "message": ...}`` when it
  failed; ``{"dev": "clock", "op": "now", "ret": 12.5}`` for the time recorded with a pose;
* ``{"event": "record", "index": 4}`` when a pose went to measurements.csv; ``{"event": "close"}``.

`perigon.devices.replay` answers the same calls from such a log.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DeviceError
from .base import RigDevices, SpotReading

OPS = {"robot": ("joints", "move_joints", "move_along_tool"), "table": ("move_to", "angle", "wait_settled"),
       "psd1": ("read",), "psd2": ("read",)}


def to_json(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return [float(v) for v in value.reshape(-1)]
    if isinstance(value, SpotReading):
        return [value.u_mm, value.v_mm, value.sum_v]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    return value


class SessionLog:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fh = open(self.path, "a", encoding="utf-8")

    def write(self, entry: dict[str, Any]) -> None:
        try:
            self._fh.write(json.dumps(entry, separators=(",", ":")) + "\n")
            self._fh.flush()
        except OSError as exc:           # e.g. no space left: say which file
            raise OSError(exc.errno, exc.strerror, str(self.path)) from exc

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


class _Logged:
    """A device whose calls go to the log."""

    def __init__(self, role: str, device: Any, log: SessionLog):
        self._role, self._dev, self._log = role, device, log
        self.name = device.name

    def _do(self, op: str, *args: Any, **kwargs: Any) -> Any:
        entry: dict[str, Any] = {"dev": self._role, "op": op, "args": to_json(list(args) + list(kwargs.values()))}
        try:
            ret = getattr(self._dev, op)(*args, **kwargs)
        except DeviceError as exc:
            entry["error"] = {"device": exc.device, "message": exc.message}
            self._log.write(entry)
            raise
        except Exception as exc:  # noqa: BLE001 - logged, then re-raised unchanged
            entry["error"] = {"device": self.name, "message": f"{type(exc).__name__}: {exc}"}
            self._log.write(entry)
            raise
        entry["ret"] = to_json(ret)
        self._log.write(entry)
        return ret

    def close(self) -> None:
        self._dev.close()


class LoggedRobot(_Logged):
    def joints(self):
        return self._do("joints")

    def move_joints(self, q, *, fine: bool = False):
        return self._do("move_joints", np.asarray(q, dtype=float), fine=fine)

    def move_along_tool(self, distance_mm: float):
        return self._do("move_along_tool", float(distance_mm))


class LoggedTable(_Logged):
    def move_to(self, angle_deg: float):
        return self._do("move_to", float(angle_deg))

    def angle(self) -> float:
        return self._do("angle")

    def wait_settled(self, timeout_s: float):
        return self._do("wait_settled", float(timeout_s))


class LoggedPSD(_Logged):
    def read(self) -> SpotReading:
        return self._do("read")


def logged_devices(devices: RigDevices, log: SessionLog, *, resume: bool) -> RigDevices:
    """``devices`` with every call written to ``log`` (which gets an "open" event now)."""
    names = {r: getattr(devices, r).name for r in ("robot", "table", "psd1", "psd2")}
    log.write({"event": "open", "time": time.time(), "resume": resume, "devices": names,
               **{k: v for k, v in devices.description.items() if k != "devices"}})

    def clock() -> float:
        t = float(devices.clock())
        log.write({"dev": "clock", "op": "now", "args": [], "ret": t})
        return t

    def begin_step(step) -> None:
        log.write({"event": "step", "index": step.index, "label": step.label()})
        devices.begin_step(step)

    change = None
    if devices.change_placement is not None:
        def change(p: int) -> None:
            log.write({"dev": "operator", "op": "change_placement", "args": [p], "ret": None})
            devices.change_placement(p)

    out = RigDevices(robot=LoggedRobot("robot", devices.robot, log), table=LoggedTable("table", devices.table, log),
                     psd1=LoggedPSD("psd1", devices.psd1, log), psd2=LoggedPSD("psd2", devices.psd2, log),
                     clock=clock, begin_step=begin_step, change_placement=change, description=devices.description,
                     _closers=list(devices._closers))
    return out
