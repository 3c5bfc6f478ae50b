"""The direct simulated backend: robot, rotary table and PSDs wrapping a simulated true `World`.

One :class:`SimulatedRig` holds the true state (realised joints, table station, time); the three
devices are views of it, and the protocol emulators (:mod:`perigon.devices.emulators`) serve the
very same object over APT, Modbus and OPC UA.

The controller inside the simulation knows only the nominal robot and rig, as a real one does:
``move_along_tool`` is a nominal-IK move along the nominal beam axis. The noise models are those of
:mod:`perigon.sim.world`:

* robot repeatability: the realised joints are the commanded ones plus eps ~ N(0, sigma_q^2), eps
  drawn at each approach (a joint move with ``fine=False`` or a tool move) and held during the
  servo's fine moves;
* table: the world's systematic interval errors, plus a random repeat error drawn at each indexing
  (a move to a different station angle);
* PSD: Gaussian reading noise.

Draws are keyed, not sequential: eps is a function of (seed, commanded joints of the approach), a
reading's noise of (seed, approach, PSD, reading number since the approach), and an indexing's
repeat error of (seed, set, table angle) when the procedure announces its steps (the direct
backend), else of (seed, the approach of the first reading after the indexing) (the emulators,
whose world outlives a client's reconnection). The same commands therefore give the same data
whatever happened before: a run that was interrupted and resumed (`perigon acquire --resume`, which
acquires a station cut short again from its pose 1: `perigon.acquisition`) records exactly what an
uninterrupted run records. Distinct commands still get independent draws.
"""
from __future__ import annotations

import hashlib
import math
import threading

import numpy as np

from ..errors import DeviceError
from ..model import RobotModel
from ..controller import move_along_beam
from ..sim.acquire import POSE_DURATION_S
from ..sim.world import World
from .base import RigDevices, SpotReading

TAG_JOINT, TAG_PSD, TAG_TABLE = 11, 12, 13
SUM_SIGNAL_V = 4.0          # sum signal of the PDP90A with the whole spot on the detector
ANGLE_MATCH_DEG = 1e-6


def _normal(seed: int, tag: int, key: bytes, size: int) -> np.ndarray:
    words = np.frombuffer(hashlib.blake2b(key, digest_size=16).digest(), dtype=np.uint32)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), tag, *(int(w) for w in words)]))
    return rng.standard_normal(size)


class SimulatedRig:
    """The true state behind the simulated devices (thread-safe: emulators call it from threads).

    ``auto_clock=True`` advances the world's time by POSE_DURATION_S per approach (for emulators,
    which are not told the steps); otherwise ``set_time`` sets it (the direct backend does so at each
    step, giving the batch simulation's times)."""

    def __init__(self, world: World, nominal: RobotModel, *, seed: int = 0, placement: int = 0,
                 auto_clock: bool = False):
        self.world, self.nominal, self.seed = world, nominal, int(seed)
        self.rig = world.rig
        self._lock = threading.RLock()
        lim = nominal.finite_limits()
        self.q = np.clip(np.zeros(nominal.n_joints), lim[:, 0], lim[:, 1])
        self.eps = np.zeros(nominal.n_joints)
        self.approach_key = b"home"
        self._reads = 0
        self.placement = int(placement)
        self.table_deg = 0.0
        self._repeat = 0.0
        self._repeat_pending = True       # the table's state before the first indexing is unknown
        self.visit_key: bytes | None = None
        self.time_s = 0.0
        self.auto_clock = auto_clock
        self._approaches = 0
        self.station_deg = [math.degrees(a) for a in self.rig.angles]

    # ------------------------------------------------------------------ robot
    def joints(self) -> np.ndarray:
        with self._lock:
            return self.q.copy()

    def move_joints(self, q, fine: bool = False, device: str = "robot (simulated)") -> None:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.nominal.n_joints,) or not np.all(np.isfinite(q)):
            raise DeviceError(device, f"refused the joint move: target must be {self.nominal.n_joints} finite angles")
        if not self.nominal.within_limits(q)[0]:
            j = int(np.flatnonzero((q < self.nominal.limits[:, 0]) | (q > self.nominal.limits[:, 1]))[0])
            raise DeviceError(device, f"refused the joint move: joint {j + 1} = {math.degrees(q[j]):.4f} deg "
                                      f"is beyond its limits")
        with self._lock:
            if fine:
                self.q = q.copy()
            else:
                self._approach(q)

    def move_along_tool(self, distance_mm: float, device: str = "robot (simulated)") -> None:
        with self._lock:
            q0 = self.q.copy()
        # the controller's move along the nominal beam (perigon.controller), as the batch simulation
        res = move_along_beam(self.nominal, self.rig, q0[None], np.array([-float(distance_mm)]), seed=self.seed)
        if not res.success[0]:
            raise DeviceError(device, f"refused the linear move of {distance_mm:g} mm along the tool axis: "
                                      f"unreachable (IK residual {res.position_error_mm[0]:.3g} mm)")
        self.move_joints(res.q[0], fine=False, device=device)

    def _approach(self, q: np.ndarray) -> None:
        self.q = q.copy()
        self.approach_key = q.tobytes()
        self.eps = self.world.noise.joint_rad * _normal(self.seed, TAG_JOINT, self.approach_key, q.size)
        self._reads = 0
        if self.auto_clock:
            self.time_s = self._approaches * POSE_DURATION_S
        self._approaches += 1

    # ------------------------------------------------------------------ table
    def move_table(self, angle_deg: float, device: str = "table (simulated)") -> None:
        a = float(angle_deg) % 360.0
        match = [k for k, s in enumerate(self.station_deg)
                 if abs((a - s + 180.0) % 360.0 - 180.0) <= ANGLE_MATCH_DEG]
        if not match:
            raise DeviceError(device, f"refused the move to {angle_deg:g} deg: the simulated table indexes only "
                                      f"to the rig's station angles {', '.join(f'{s:g}' for s in self.station_deg)}")
        with self._lock:
            new = self.station_deg[match[0]]
            if abs((new - self.table_deg + 180.0) % 360.0 - 180.0) > ANGLE_MATCH_DEG:
                self._repeat_pending = True     # a real indexing: a new repeat error
            self.table_deg = new

    def table_angle(self) -> float:
        with self._lock:
            return self.table_deg

    def table_station(self) -> int:
        """Station index 1..4 (A..D) of the current table angle."""
        return 1 + [abs((self.table_deg - s + 180.0) % 360.0 - 180.0) <= ANGLE_MATCH_DEG
                    for s in self.station_deg].index(True)

    # ------------------------------------------------------------------ PSDs
    def read_psd(self, which: int, device: str = "psd (simulated)") -> SpotReading:
        """Reading of PSD1 (``which=1``, at O) or PSD2 (``which=2``, on the circle)."""
        with self._lock:
            if which == 1:
                if abs((self.table_deg + 180.0) % 360.0 - 180.0) > ANGLE_MATCH_DEG:
                    raise DeviceError(device, "the simulated world reads PSD1 with the table at 0 deg only "
                                              f"(table at {self.table_deg:g} deg)")
                station = 0
            else:
                station = self.table_station()
            if self._repeat_pending:
                key = (self.approach_key if self.visit_key is None
                       else self.visit_key + f"@{self.table_deg:.6f}".encode())
                self._repeat = self.world.noise.indexing_repeat_rad * _normal(self.seed, TAG_TABLE, key, 1)[0]
                self._repeat_pending = False
            key = self.approach_key + bytes([which]) + self._reads.to_bytes(4, "little")
            self._reads += 1
            noise = self.world.noise.psd_mm * _normal(self.seed, TAG_PSD, key, 2)
            uv = self.world.read_psd((self.q + self.eps)[None], np.array([self.placement]), np.array([station]),
                                     np.array([self._repeat]), np.array([self.time_s]), noise[None])[0]
        half = 0.5 * self.rig.psd_aperture_mm
        r = 0.5 * self.rig.spot_mm
        edge = float(np.abs(uv).max())
        if not np.all(np.isfinite(uv)) or edge >= half + r:
            return SpotReading(math.nan, math.nan, 0.0)
        frac = 1.0 if edge <= half - r else (half + r - edge) / (2 * r)
        return SpotReading(float(uv[0]), float(uv[1]), SUM_SIGNAL_V * frac)

    def set_time(self, time_s: float) -> None:
        with self._lock:
            self.time_s = float(time_s)

    def set_placement(self, placement: int) -> None:
        if not 0 <= placement < len(self.world.placements):
            raise DeviceError("table (simulated)", f"placement {placement + 1} does not exist in the world")
        with self._lock:
            self.placement = int(placement)
            self.table_deg = 0.0
            self._repeat_pending = True


class SimulatedRobot:
    def __init__(self, state: SimulatedRig, name: str = "robot (simulated)"):
        self.state, self.name = state, name

    def joints(self) -> np.ndarray:
        return self.state.joints()

    def move_joints(self, q, *, fine: bool = False) -> None:
        self.state.move_joints(q, fine, device=self.name)

    def move_along_tool(self, distance_mm: float) -> None:
        self.state.move_along_tool(distance_mm, device=self.name)

    def close(self) -> None:
        pass


class SimulatedTable:
    def __init__(self, state: SimulatedRig, name: str = "table (simulated)"):
        self.state, self.name = state, name

    def move_to(self, angle_deg: float) -> None:
        self.state.move_table(angle_deg, device=self.name)

    def angle(self) -> float:
        return self.state.table_angle()

    def wait_settled(self, timeout_s: float) -> None:
        pass

    def close(self) -> None:
        pass


class SimulatedPSD:
    def __init__(self, state: SimulatedRig, which: int, name: str | None = None):
        self.state, self.which = state, which
        self.name = name or f"psd{which} (simulated)"

    def read(self) -> SpotReading:
        return self.state.read_psd(self.which, device=self.name)

    def close(self) -> None:
        pass


def simulated_devices(state: SimulatedRig) -> RigDevices:
    """The direct simulated backend: devices calling the world, clock = the simulated step time
    (step index x POSE_DURATION_S, as the batch simulation `perigon.sim.acquire` counts it)."""

    def begin_step(step) -> None:
        state.set_time(step.index * POSE_DURATION_S)
        state.visit_key = f"set {step.set_id}".encode()

    return RigDevices(robot=SimulatedRobot(state), table=SimulatedTable(state), psd1=SimulatedPSD(state, 1),
                      psd2=SimulatedPSD(state, 2), clock=lambda: state.time_s, begin_step=begin_step,
                      change_placement=state.set_placement,
                      description={"backend": "simulated", "seed": state.seed, "robot": state.world.robot.name})
