"""What a calibration reads: the nominal robot and the measured data, from the user's files.

A `Session` holds the nominal robot and whichever data a method needs: the PSD rig's
measurements and rig file, laser-tracker points, draw-wire lengths, or any other kind a method
declares (``datasets``: kind -> list, one entry per file, e.g. two wire sensors). `load_session`
reads a folder as `perigon simulate` writes it (or as filled in by hand for a real rig).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import InputError
from .measurements import (DistanceSamples, Measurements, TrackerPoints, check_against, check_tracker_against,
                           read_measurements, read_tracker)
from .model import RobotModel, builtin_names, load_robot
from .rig import Rig, load_rig


@dataclass
class Session:
    """What a calibration reads: the nominal robot and the measured data (any of them may be None).

    ``datasets``: further data by kind, one entry per file (a method's own data type); ``inputs``:
    every file read, which an output must never replace."""

    nominal: RobotModel
    nominal_id: str
    rig: Rig | None = None
    measurements: Measurements | None = None
    tracker: TrackerPoints | None = None
    distance: DistanceSamples | None = None
    source: str = ""
    datasets: dict[str, list[Any]] = field(default_factory=dict)
    inputs: list[Path] = field(default_factory=list)

    @classmethod
    def from_simulation(cls, sim, *, tracker: bool = True, nominal_id: str | None = None) -> "Session":
        """The session a `perigon.sim.run.Simulation` gives a calibration: its PSD measurements on the
        rig as the plan placed it (the rig file's numbers, never the simulated truth's) and, unless
        ``tracker`` is False, its tracker calibration points."""
        return cls(nominal=sim.nominal, nominal_id=nominal_id or sim.nominal.name, rig=sim.world.rig,
                   measurements=sim.measurements, tracker=sim.tracker_calibration if tracker else None)

    @property
    def noise(self):
        """The noise the estimator assumes: the rig file's [noise], or its documented defaults."""
        from .rig import RigNoise

        return self.rig.noise if self.rig is not None else RigNoise()

    def data(self, kind: str) -> list[Any]:
        """Every dataset of one kind (the legacy single fields count as one entry)."""
        if kind in self.datasets:
            return list(self.datasets[kind])
        legacy = getattr(self, kind, None) if kind in ("measurements", "tracker", "distance") else None
        return [] if legacy is None else [legacy]


def load_session(folder: str | Path, *, robot: str | None = None, tracker: str | None = None,
                 need_psd: bool = True, need_tracker: bool = False) -> Session:
    """Read a folder as written by `perigon simulate` (or filled in by hand for a real rig)."""
    folder = Path(folder)
    if not folder.exists():
        raise InputError("no such folder", path=str(folder))
    if not folder.is_dir():
        raise InputError("expected a folder holding measurements.csv and rig.toml", path=str(folder))
    rig = None
    rig_path = folder / "rig.toml"
    inputs: list[Path] = []
    if rig_path.exists():
        rig = load_rig(rig_path)
        inputs.append(rig_path)
    elif need_psd:
        raise InputError("missing rig.toml (the rig as you know it; see examples/)", path=str(folder))
    nominal_id = robot or (rig.robot if rig else None)
    if nominal_id is None:
        raise InputError("no robot given: pass --robot or name it in rig.toml", path=str(folder))
    if robot is None and rig is not None and nominal_id not in builtin_names():
        spec = Path(nominal_id)
        spec = spec if spec.is_absolute() else folder / spec
        if not spec.is_file():
            raise InputError(f"robot = {nominal_id!r} is neither a built-in robot ({', '.join(builtin_names())}) "
                             "nor a robot file beside rig.toml", path=str(rig_path))
        nominal_id = str(spec)
    nominal = load_robot(nominal_id)
    if nominal_id not in builtin_names():
        inputs.append(Path(nominal_id))
    meas = None
    if need_psd:
        mpath = folder / "measurements.csv"
        meas = read_measurements(mpath, nominal.n_joints, raw_scale_mm=rig.psd_raw_scale_mm)
        check_against(meas, nominal, rig, str(mpath))
        inputs.append(mpath)
    trk = None
    tpath = Path(tracker) if tracker else folder / "tracker-calibration.csv"
    if need_tracker:
        if not tpath.exists():
            raise InputError("missing tracker calibration points (give --tracker FILE)", path=str(tpath))
        trk = read_tracker(tpath, nominal.n_joints)
    elif tracker:
        trk = read_tracker(tpath, nominal.n_joints)
    if trk is not None:
        check_tracker_against(trk, nominal, str(tpath))
        inputs.append(tpath)
    return Session(nominal=nominal, nominal_id=nominal_id, rig=rig, measurements=meas, tracker=trk,
                   source=str(folder), inputs=inputs)


def one_path(paths, method: str, what: str) -> Path:
    """The single DATA path a method reads; an InputError when there are more or none."""
    paths = [Path(p) for p in paths]
    if len(paths) != 1:
        raise InputError(f"--method {method} reads one {what}; got {len(paths)} paths")
    return paths[0]


def load_psd_folder(paths, robot: str | None, options: dict, *, method: str) -> Session:
    """A session folder with PSD measurements and rig.toml (and tracker points if ``options["tracker"]``)."""
    folder = one_path(paths, method, "session folder (measurements.csv and rig.toml)")
    return load_session(folder, robot=robot, tracker=options.get("tracker"), need_psd=True)


def load_tracker_folder(paths, robot: str | None, options: dict, *, method: str) -> Session:
    """A folder with tracker points (DATA/tracker-calibration.csv, or ``options["tracker"]``)."""
    folder = one_path(paths, method, "folder holding tracker-calibration.csv (or --tracker FILE)")
    return load_session(folder, robot=robot, tracker=options.get("tracker"), need_psd=False, need_tracker=True)
