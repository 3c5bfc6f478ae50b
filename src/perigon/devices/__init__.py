"""Device interfaces and backends of the PEC rig: simulated world, replayed session, real drivers.

* `base`: the three interfaces (PositionSensor, RotaryTable, Robot) and the RigDevices bundle;
* `simulated`: the direct simulated backend (the true world of `perigon.sim.world`);
* `replay`: answers from a recorded session log; `log`: writes that log;
* `kpa101`, `modbus_table`, `opcua_robot`: drivers over real protocols (optional extra ``rig``:
  pylablib, pyserial, pymodbus, asyncua; imported only when a devices file names them);
* `emulators`: the three devices on pseudo-terminal / loopback, wrapping the simulated world (tests);
* `config`: the devices file.
"""
from __future__ import annotations

import importlib
import time
from typing import Callable

from ..errors import InputError
from .base import PositionSensor, RigDevices, Robot, RotaryTable, SpotReading
from .config import DevicesConfig, load_devices_config

__all__ = ["PositionSensor", "RigDevices", "Robot", "RotaryTable", "SpotReading", "DevicesConfig",
           "load_devices_config", "open_devices"]


def _custom(role: str, spec: str, cfg: dict, source: str):
    module, _, attr = spec.partition(":")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"{role}.driver = {spec!r}: cannot import it ({exc})", path=source) from None
    cfg = {k: v for k, v in cfg.items() if k != "driver"}
    return cls(role, cfg)


def open_devices(cfg: DevicesConfig, rig, nominal, *, start_epoch: float | None = None,
                 change_placement: Callable[[int], None] | None = None) -> RigDevices:
    """Open the devices a devices file names; each device that opened is closed again if a later
    one fails. ``start_epoch`` (unix time of the session start) makes the drivers' clock count from it;
    ``change_placement`` is the operator prompt used by the drivers backend."""
    if cfg.backend == "simulated":
        return _simulated(cfg, rig, nominal)
    if cfg.backend == "replay":
        from .replay import replay_devices

        rep = cfg.sections["replay"]
        return replay_devices(cfg.resolve(rep["log"]), rep.get("run", 1))
    opened: list = []
    try:
        devs = {}
        for role in ("psd1", "psd2", "table", "robot"):
            sec = cfg.sections[role]
            driver = sec["driver"]
            if ":" in driver:
                dev = _custom(role, driver, sec, cfg.source)
            elif driver == "kpa101":
                from .kpa101 import KPA101

                dev = KPA101.from_config(role, sec)
            elif driver == "modbus":
                from .modbus_table import ModbusTable

                dev = ModbusTable.from_config(role, sec, cfg.source)
            else:
                from .opcua_robot import OpcUaRobot

                dev = OpcUaRobot.from_config(role, sec, nominal.n_joints)
            opened.append(dev)
            devs[role] = dev
    except BaseException:
        for dev in opened:
            try:
                dev.close()
            except Exception:  # noqa: BLE001
                pass
        raise
    t0 = time.time() if start_epoch is None else float(start_epoch)
    return RigDevices(robot=devs["robot"], table=devs["table"], psd1=devs["psd1"], psd2=devs["psd2"],
                      clock=lambda: time.time() - t0, change_placement=change_placement,
                      description={"backend": "drivers"})


def _simulated(cfg: DevicesConfig, rig, nominal) -> RigDevices:
    import math
    from dataclasses import replace

    from ..sim.world import NoiseSettings, make_world
    from .simulated import SimulatedRig, simulated_devices

    s = cfg.sections["simulated"]
    noise = NoiseSettings.off() if s.get("no_noise", False) else NoiseSettings()
    for key, field, scale in (("joint_noise_deg", "joint_rad", math.pi / 180), ("psd_noise_um", "psd_mm", 1e-3),
                              ("indexing_error_deg", "indexing_sigma_rad", math.pi / 180),
                              ("indexing_repeat_deg", "indexing_repeat_rad", math.pi / 180)):
        if key in s:
            if s[key] < 0:
                raise InputError(f"simulated.{key} must not be negative", path=cfg.source)
            noise = replace(noise, **{field: s[key] * scale})
    options = {}
    for key in ("laser_offset_mm", "laser_tilt_deg", "laser_drift_deg_per_h"):
        if key in s:
            v = s[key]
            if len(v) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                raise InputError(f"simulated.{key} must be two numbers", path=cfg.source)
            options[key] = tuple(float(x) for x in v)
    if "placement_error_mm" in s:
        options["placement_error_mm"] = s["placement_error_mm"]
    errors = s.get("errors", "paper-table1")
    if errors not in ("paper-table1", "none", "random"):
        path = cfg.resolve(errors)
        if not path.is_file():
            raise InputError(f"simulated.errors = {errors!r} is neither paper-table1, random, none nor a robot file "
                             f"(looked for {path})", path=cfg.source)
        errors = str(path)
    seed = int(s.get("seed", 0))
    world = make_world(nominal, rig, errors, seed=seed, noise=noise, **options)
    devices = simulated_devices(SimulatedRig(world, nominal, seed=seed))
    devices.description.update({"errors": errors, "noise": "off" if s.get("no_noise", False) else "on"})
    return devices
