"""The devices file (``devices.toml``): which backend drives the procedure, and how to reach it.

Top level::

    backend = "drivers"            # "drivers" (default), "simulated" or "replay"

    [session]                      # optional procedure settings
    settle_timeout_s = 60          # table must be in position within this time
    table_tolerance_deg = 0.01     # reported table angle vs commanded
    min_sum_v = 0.05               # PSD sum signal below this: no spot on the detector
    servo_tol_um = 1.0             # centring tolerance |(u, v)|
    servo_max_moves = 30

``backend = "drivers"``: sections ``[robot]``, ``[table]``, ``[psd1]`` (the PSD at the table centre O)
and ``[psd2]`` (the PSD on the circle), each with ``driver`` = ``"opcua"`` (robot), ``"modbus"``
(table), ``"kpa101"`` (PSDs) or ``"module:Class"`` for an adapter of your own (its constructor gets
``(name, table)``), plus the driver's keys (see `perigon.devices.opcua_robot`, `.modbus_table`,
`.kpa101`; unknown keys are refused, so a typo never passes silently).

``backend = "simulated"``: ``[simulated]`` with ``seed``, ``errors`` ("paper-table1", "none", "random" or a
robot TOML of the true robot), and optional noise and mounting errors as in `perigon simulate`
(``joint_noise_deg``, ``psd_noise_um``, ``indexing_error_deg``, ``indexing_repeat_deg``,
``no_noise``, ``laser_offset_mm``, ``laser_tilt_deg``, ``laser_drift_deg_per_h``,
``placement_error_mm``).

``backend = "replay"``: ``[replay]`` with ``log`` (a ``session.jsonl`` written by `perigon acquire`)
and ``run`` (which run of that log, from 1).

Paths are relative to the devices file.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError

BACKENDS = ("drivers", "simulated", "replay")
ROLES = ("robot", "table", "psd1", "psd2")
BUILTIN_DRIVERS = {"robot": "opcua", "table": "modbus", "psd1": "kpa101", "psd2": "kpa101"}
DRIVER_KEYS = {
    "kpa101": {"port": str, "timeout_s": float, "sensor_length_mm": float, "axes": list, "diff_full_scale_v": float,
               "sum_full_scale_v": float, "check_model": bool, "monitor_mode": bool},
    "modbus": {"transport": str, "host": str, "port": int, "serial_port": str, "baudrate": int, "parity": str,
               "stopbits": int, "unit": int, "timeout_s": float, "poll_s": float, "word_order": str,
               "tolerance_deg": float, "registers": dict},
    "opcua": {"url": str, "nodes": dict, "joint_units": str, "timeout_s": float, "motion_timeout_s": float,
              "poll_s": float, "namespace": str, "fine_argument": bool, "username": str, "password": str},
}
REQUIRED = {"kpa101": ("port",), "modbus": ("registers",), "opcua": ("url", "nodes")}
CHOICES = {("kpa101", "axes"): None, ("modbus", "transport"): ("tcp", "rtu"), ("modbus", "word_order"): ("big", "little"),
           ("modbus", "parity"): ("N", "E", "O"), ("opcua", "joint_units"): ("deg", "rad")}
SIM_KEYS = {"seed": int, "errors": str, "joint_noise_deg": float, "psd_noise_um": float, "indexing_error_deg": float,
            "indexing_repeat_deg": float, "no_noise": bool, "laser_offset_mm": list, "laser_tilt_deg": list,
            "laser_drift_deg_per_h": list, "placement_error_mm": float}
SESSION_KEYS = {"settle_timeout_s": float, "table_tolerance_deg": float, "min_sum_v": float, "servo_tol_um": float,
                "servo_max_moves": int}


@dataclass(frozen=True)
class SessionSettings:
    settle_timeout_s: float = 60.0
    table_tolerance_deg: float = 0.01
    min_sum_v: float = 0.05
    servo_tol_um: float = 1.0
    servo_max_moves: int = 30


@dataclass(frozen=True)
class DevicesConfig:
    backend: str
    session: SessionSettings
    sections: dict[str, dict[str, Any]]
    source: str
    folder: Path = field(default_factory=Path)

    def resolve(self, path: str) -> Path:
        p = Path(path)
        return p if p.is_absolute() else self.folder / p


def _check_value(value: Any, kind: type, where: str, source: str) -> Any:
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"{where} must be a number, got {value!r}", path=source)
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where} must be an integer, got {value!r}", path=source)
        return value
    if not isinstance(value, kind):
        raise InputError(f"{where} must be a {kind.__name__}, got {value!r}", path=source)
    return value


def _check_table(doc: Any, keys: dict[str, type], where: str, source: str, extra: tuple[str, ...] = ()) -> dict:
    if not isinstance(doc, dict):
        raise InputError(f"[{where}] must be a table", path=source)
    unknown = sorted(set(doc) - set(keys) - set(extra))
    if unknown:
        raise InputError(f"[{where}]: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(keys))}",
                         path=source)
    out = dict(doc)
    for k, kind in keys.items():
        if k in doc:
            out[k] = _check_value(doc[k], kind, f"{where}.{k}", source)
    return out


def devices_config_from_dict(doc: dict[str, Any], source: str = "<devices>", folder: Path | None = None) -> DevicesConfig:
    if not isinstance(doc, dict):
        raise InputError("not a devices file", path=source)
    known = {"backend", "session", "simulated", "replay", *ROLES}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise InputError(f"unknown top-level key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}",
                         path=source)
    backend = doc.get("backend", "drivers")
    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}", path=source)
    session = SessionSettings(**_check_table(doc.get("session", {}), SESSION_KEYS, "session", source))
    if session.servo_tol_um <= 0 or session.servo_max_moves < 1 or session.settle_timeout_s <= 0:
        raise InputError("[session]: servo_tol_um and settle_timeout_s must be positive, servo_max_moves >= 1",
                         path=source)
    sections: dict[str, dict[str, Any]] = {}
    if backend == "simulated":
        sections["simulated"] = _check_table(doc.get("simulated", {}), SIM_KEYS, "simulated", source)
    elif backend == "replay":
        rep = _check_table(doc.get("replay"), {"log": str, "run": int}, "replay", source) if "replay" in doc else None
        if not rep or "log" not in rep:
            raise InputError("backend = \"replay\" needs [replay] with log = \"session.jsonl\"", path=source)
        if rep.get("run", 1) < 1:
            raise InputError("replay.run counts from 1", path=source)
        sections["replay"] = rep
    else:
        for role in ROLES:
            if role not in doc:
                raise InputError(f"missing [{role}] (backend = \"drivers\" needs [robot], [table], [psd1], [psd2])",
                                 path=source)
            sec = doc[role]
            if not isinstance(sec, dict):
                raise InputError(f"[{role}] must be a table", path=source)
            driver = sec.get("driver")
            if not isinstance(driver, str) or not driver:
                raise InputError(f"{role}.driver is missing (built-in: {BUILTIN_DRIVERS[role]}, or "
                                 f"\"module:Class\")", path=source)
            if ":" in driver:
                sections[role] = dict(sec)
                continue
            if driver != BUILTIN_DRIVERS[role]:
                raise InputError(f"{role}.driver must be {BUILTIN_DRIVERS[role]!r} or \"module:Class\" for an adapter "
                                 f"of your own, got {driver!r}", path=source)
            checked = _check_table(sec, DRIVER_KEYS[driver], role, source, extra=("driver",))
            for k in REQUIRED[driver]:
                if k not in checked:
                    raise InputError(f"{role}.{k} is missing", path=source)
            for (drv, key), allowed in CHOICES.items():
                if drv == driver and key in checked and allowed is not None and checked[key] not in allowed:
                    raise InputError(f"{role}.{key} must be one of {', '.join(allowed)}, got {checked[key]!r}",
                                     path=source)
            if driver == "kpa101" and "axes" in checked:
                axes = checked["axes"]
                if (len(axes) != 2 or not all(a in ("x", "-x", "y", "-y") for a in axes)
                        or {a.lstrip("-") for a in axes} != {"x", "y"}):
                    raise InputError(f"{role}.axes must map (u, v) to the detector's axes, e.g. [\"x\", \"y\"] or "
                                     f"[\"-y\", \"x\"], got {axes!r}", path=source)
            if driver == "modbus" and checked.get("transport", "tcp") == "tcp" and "host" not in checked:
                raise InputError(f"{role}.host is missing (Modbus TCP)", path=source)
            if driver == "modbus" and checked.get("transport") == "rtu" and "serial_port" not in checked:
                raise InputError(f"{role}.serial_port is missing (Modbus RTU)", path=source)
            if driver == "opcua":
                nodes = checked["nodes"]
                for k in ("joints", "object", "move_joints", "move_tool"):
                    if not isinstance(nodes.get(k), str):
                        raise InputError(f"{role}.nodes.{k} is missing (an OPC UA node id such as "
                                         f"\"ns=2;s=Robot.Joints\")", path=source)
                extra = sorted(set(nodes) - {"joints", "object", "move_joints", "move_tool", "busy", "fault"})
                if extra:
                    raise InputError(f"{role}.nodes: unknown key(s) {', '.join(extra)}", path=source)
            sections[role] = checked
    return DevicesConfig(backend=backend, session=session, sections=sections, source=source,
                         folder=folder or Path("."))


def load_devices_config(path: str | Path) -> DevicesConfig:
    from ..model import read_toml

    path = Path(path)
    return devices_config_from_dict(read_toml(path), source=str(path), folder=path.parent)
