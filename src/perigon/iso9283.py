"""ISO 9283 performance figures, position parts: from measured repeated poses, or simulated.

ISO 9283 (*Manipulating industrial robots -- Performance criteria and related test methods*)
measures a robot by moving it repeatedly to a few poses and measuring where it arrives. perigon
computes the position parts of these figures, by their definitions (each pose j of a pose is one
of n attained positions (x_j, y_j, z_j) measured for one commanded position (x_c, y_c, z_c)):

* **The test cube and its poses.** A cube in the part of the working space used most, edges
  parallel to the base frame; five poses lie on a diagonal plane of it: P1 at the centre, P2..P5 on
  the plane's two diagonals at 10 % of the diagonal length L from its ends (so |Pk - P1| = 0.4 L).
  Here the plane is the one through the corners (x-, y-, z-), (x+, y-, z-), (x+, y+, z+),
  (x-, y+, z+), whose diagonals are space diagonals of the cube (L = side * sqrt(3)); P2 and P4 are
  the two ends of one diagonal, P3 and P5 of the other. All five poses have one orientation.
* **Cycles.** Each pose is approached n times (the standard asks for 30), in the cycle P1, P5, P4,
  P3, P2, always from the same direction.
* **Pose accuracy AP** (position part): the distance from the commanded position to the
  barycentre of the attained positions,
  AP_P = sqrt((x̄ - x_c)^2 + (ȳ - y_c)^2 + (z̄ - z_c)^2), x̄ = (1/n) sum_j x_j (likewise ȳ, z̄).
* **Pose repeatability RP** (position part): the radius of the sphere about the barycentre that
  holds the attained positions, RP_l = l̄ + 3 S_l, with
  l_j = sqrt((x_j - x̄)^2 + (y_j - ȳ)^2 + (z_j - z̄)^2), l̄ = (1/n) sum_j l_j and
  S_l = sqrt(sum_j (l_j - l̄)^2 / (n - 1)).
* **Distance accuracy AD** (position part): the difference between the mean attained distance
  between two poses and the commanded distance, AD_P = D̄ - D_c, with D_j = |P1_j - P2_j| the
  distance attained in cycle j, D̄ = (1/n) sum_j D_j and D_c = |P_c1 - P_c2|; here between P2 and
  P4, the two ends of one diagonal.
* **Distance repeatability RD**: RD = 3 S_D, S_D = sqrt(sum_j (D_j - D̄)^2 / (n - 1)).

Orientation parts (AP_a, AP_b, AP_c, RP_a..c) are not computed: the measurements are positions.

**From measurements** (`evaluate`, `perigon iso9283 evaluate`): a file of measured positions, one
row per approach (columns ``pose``, optional ``cycle``, ``x, y, z``; see `read_measured`), and the
commanded positions, either as columns ``x_cmd, y_cmd, z_cmd`` (base frame) or from joint columns
through a model (the position that model puts the measured point at: the accuracy *of that model*,
which a calibration improves). The measured positions are in the tracker frame: they are mapped
into the base frame by the calibration's tracker frame (``frame="model"``), taken as base-frame
positions (``frame="base"``), or registered by the best-fit rigid transform of the barycentres onto
the commanded positions (``frame="fit"``, the default; AP then leaves out where the base is). RP
and RD do not depend on the frame.

**Simulated** (`simulate_test`, `perigon validate --iso9283`): the robot's controller knows one
model (nominal or calibrated) and turns each commanded pose into joint angles with it
(`perigon.compensate`: the same branch for every model); the true robot (the simulation truth)
goes to those joints plus its repeatability error (joint noise N(0, sigma_q^2) drawn per
approach, as in `perigon.sim.world`); the laser tracker reads the attained position with its
noise. Every model is run on the same random draws, so the figures differ only by the model. Two
frames, as in `perigon.validate`: **absolute** (the tracker frame is the robot base frame, true in
the simulation: AP then includes what a relative calibration cannot see, theta1, d1, the base
placement) and **registered** (the measured positions first mapped by the best-fit rigid
transform that takes each model's own validation points onto it, as a user does with a standard
base-frame registration).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .model import RobotModel
from .sim.world import NoiseSettings

CYCLES = 30
DEFAULT_SIDE_MM = 200.0
DIAGONAL_FRACTION = 0.1                      # P2..P5 at 10 % of the diagonal length from its ends
CYCLE_ORDER = (0, 4, 3, 2, 1)                # P1, P5, P4, P3, P2
DISTANCE_PAIR = (1, 3)                       # P2 -> P4
POINT_NAMES = ("P1", "P2", "P3", "P4", "P5")
_CORNERS = np.array([[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]])


def cube_points(center, side_mm: float) -> np.ndarray:
    """P1..P5 (5, 3) [mm] of the ISO 9283 test cube: P1 the centre, P2..P5 at 10 % of the diagonal
    length from the corners of the diagonal plane named in the module docstring."""
    c = np.asarray(center, dtype=float)
    half = 0.5 * float(side_mm)
    return np.vstack((c, c + (1.0 - 2.0 * DIAGONAL_FRACTION) * half * _CORNERS))


def pose_accuracy(attained: np.ndarray, commanded: np.ndarray) -> tuple[float, np.ndarray]:
    """AP_P [mm] (distance from the commanded position to the barycentre) and the components (x̄ - x_c, ȳ - y_c, z̄ - z_c) [mm] for the n
    attained positions (n, 3) of one commanded position (3,)."""
    d = np.asarray(attained, float).mean(axis=0) - np.asarray(commanded, float)
    return float(np.linalg.norm(d)), d


def pose_repeatability(attained: np.ndarray) -> float:
    """RP_l = l̄ + 3 S_l [mm] of n attained positions (n, 3), n >= 2: l_j their distances from the
    barycentre, l̄ the mean and S_l the sample standard deviation of the l_j."""
    p = np.asarray(attained, float)
    if p.shape[0] < 2:
        raise ValueError("pose repeatability needs at least two cycles")
    l = np.linalg.norm(p - p.mean(axis=0), axis=1)
    return float(l.mean() + 3.0 * l.std(ddof=1))


def distance_accuracy(attained_1: np.ndarray, attained_2: np.ndarray, commanded_1, commanded_2
                      ) -> tuple[float, float, float]:
    """AD_P = D̄ - D_c [mm] (mean attained distance less the commanded one), with D̄ and D_c, for the
    attained positions (n, 3) of two poses in the same n cycles and their commanded positions (3,)."""
    d_c = float(np.linalg.norm(np.asarray(commanded_1, float) - np.asarray(commanded_2, float)))
    d_mean = float(np.linalg.norm(np.asarray(attained_1, float) - np.asarray(attained_2, float), axis=1).mean())
    return d_mean - d_c, d_mean, d_c


@dataclass(frozen=True)
class ModelFigures:
    """ISO figures of one controller model; lengths in mm."""

    ap_mm: np.ndarray            # (5,) AP_P at P1..P5
    ap_xyz_mm: np.ndarray        # (5, 3) barycentre minus commanded position
    rp_mm: np.ndarray            # (5,) RP_l at P1..P5
    ad_mm: float                 # AD_P, P2 -> P4
    distance_mm: float           # D̄, P2 -> P4
    attained_mm: np.ndarray = field(repr=False, default=None)   # (cycles, 5, 3) measured positions
    ap_registered_mm: np.ndarray | None = None                  # (5,) AP_P in the registered frame

    def as_dict(self) -> dict:
        out = {"AP_mm": dict(zip(POINT_NAMES, map(float, self.ap_mm))),
               "AP_xyz_mm": {n: [float(v) for v in row] for n, row in zip(POINT_NAMES, self.ap_xyz_mm)},
               "RP_mm": dict(zip(POINT_NAMES, map(float, self.rp_mm))),
               "AD_mm": float(self.ad_mm), "D_mean_mm": float(self.distance_mm)}
        if self.ap_registered_mm is not None:
            out["AP_registered_mm"] = dict(zip(POINT_NAMES, map(float, self.ap_registered_mm)))
        return out


@dataclass(frozen=True)
class Iso9283:
    """A simulated ISO 9283 test: the cube, the commanded poses and the figures per model."""

    center_mm: np.ndarray
    side_mm: float
    rotation: np.ndarray           # (3, 3) flange orientation of every test pose (base frame)
    points_mm: np.ndarray          # (5, 3) commanded positions P1..P5
    cycles: int
    figures: dict[str, ModelFigures]
    joint_sigma_deg: float
    seed: int

    def summary(self) -> dict:
        d_c = float(np.linalg.norm(self.points_mm[DISTANCE_PAIR[0]] - self.points_mm[DISTANCE_PAIR[1]]))
        return {
            "standard": ("ISO 9283 pose accuracy AP = |barycentre - commanded|, pose repeatability RP = l̄ + 3 S_l, "
                         "distance accuracy AD = D̄ - D_c (position parts), test cube and poses P1..P5; simulated"),
            "cycles": self.cycles, "seed": self.seed,
            "cube_center_mm": [float(v) for v in self.center_mm], "cube_side_mm": float(self.side_mm),
            "orientation_rpy_deg": _rpy_deg(self.rotation),
            "points_mm": {n: [float(v) for v in p] for n, p in zip(POINT_NAMES, self.points_mm)},
            "distance_pair": [POINT_NAMES[DISTANCE_PAIR[0]], POINT_NAMES[DISTANCE_PAIR[1]]],
            "commanded_distance_mm": d_c,
            "joint_sigma_deg": self.joint_sigma_deg,
            "models": {name: f.as_dict() for name, f in self.figures.items()},
        }


def _rpy_deg(r: np.ndarray) -> list[float]:
    from .poses import matrix_to_rpy

    return [float(v) for v in np.degrees(matrix_to_rpy(r[None])[0])]


def _test_joints(models: dict[str, RobotModel], nominal: RobotModel, poses: np.ndarray) -> dict[str, np.ndarray] | None:
    """Joint angles (5, n) [rad] each controller model commands for the poses, or None if any model
    cannot reach one of them."""
    from .compensate import compensate

    out = {}
    for name, model in models.items():
        res = compensate(model, nominal, poses)
        if not np.all(res.status != "unreachable"):
            return None
        out[name] = res.q
    return out


def _poses(points: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    t = np.tile(np.eye(4), (points.shape[0], 1, 1))
    t[:, :3, :3] = rotation
    t[:, :3, 3] = points
    return t


def _middle(xyz: np.ndarray) -> np.ndarray:
    """A point in the middle of a cloud of flange positions: mean azimuth about the base axis,
    median distance from it, median height."""
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    mean_az = math.atan2(float(np.sin(az).mean()), float(np.cos(az).mean()))
    radius = float(np.median(np.hypot(xyz[:, 0], xyz[:, 1])))
    return np.array([radius * math.cos(mean_az), radius * math.sin(mean_az), float(np.median(xyz[:, 2]))])


def place_cube(models: dict[str, RobotModel], nominal: RobotModel, q_ref: np.ndarray, *, side_mm: float = DEFAULT_SIDE_MM,
               center=None) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Centre (3,), orientation (3, 3) and every model's test joints for the cube.

    Candidates are the flange poses of the reference joints ``q_ref`` (N, n) [rad] (e.g. the
    tracker points: poses the robot is known to reach), nearest first to ``center`` or, if None, to
    the middle of their positions; the first candidate whose five test poses (its position as P1,
    its orientation for all) every model reaches is used. With ``center`` given only its position
    is used, with the orientation of the nearest reference pose."""
    ref = nominal.fk(q_ref)
    xyz = ref[:, :3, 3]
    target = _middle(xyz) if center is None else np.asarray(center, float)
    order = np.argsort(np.linalg.norm(xyz - target, axis=1))
    if center is not None:
        order = order[:1]
    for i in order:
        c = target if center is not None else xyz[i]
        rot = ref[i, :3, :3]
        joints = _test_joints(models, nominal, _poses(cube_points(c, side_mm), rot))
        if joints is not None:
            return c, rot, joints
    where = (f"centred at ({target[0]:.1f}, {target[1]:.1f}, {target[2]:.1f}) mm" if center is not None
             else "at any of the reference poses")
    raise InputError(f"the ISO 9283 test cube of side {side_mm:g} mm {where} is not reachable by every model; "
                     "give a smaller --cube-side or another --cube-center")


def simulate_test(true_robot: RobotModel, noise: NoiseSettings, models: dict[str, RobotModel], nominal: RobotModel,
                  q_ref: np.ndarray, *, cycles: int = CYCLES, side_mm: float = DEFAULT_SIDE_MM, center=None,
                  seed: int = 0, registration=None) -> Iso9283:
    """Run the simulated ISO 9283 test for each controller model (module docstring).

    ``true_robot`` and ``noise`` (joint repeatability, tracker noise) are the simulation truth;
    ``models`` maps a label to the model a controller would use (e.g. nominal, calibrated);
    ``q_ref`` (N, n) [rad] are reference joints used to place the cube (`place_cube`);
    ``registration`` (TrackerPoints, optional): measured points that define each model's
    registered frame (best-fit rigid transform of the measured positions onto the model's)."""
    from .constraints.tracker import kabsch
    from .sim.tracker import tracker_sigma_mm

    if cycles < 2:
        raise InputError("--cycles must be at least 2 (ISO 9283 uses 30)")
    center, rot, joints = place_cube(models, nominal, q_ref, side_mm=side_mm, center=center)
    points = cube_points(center, side_mm)
    n = nominal.n_joints
    rng = np.random.default_rng(np.random.SeedSequence([seed, 9283]))
    z_joint = rng.standard_normal((cycles, 5, n))        # per approach, in cycle order
    z_meas = rng.standard_normal((cycles, 5, 3))
    figures = {}
    order = np.array(CYCLE_ORDER)
    for name, q in joints.items():
        q_vis = q[order][None] + noise.joint_rad * z_joint               # (cycles, 5, n), cycle order
        p = true_robot.fk(q_vis.reshape(-1, n))[:, :3, 3]
        p = p + tracker_sigma_mm(noise, p)[:, None] * z_meas.reshape(-1, 3)
        attained = np.empty((cycles, 5, 3))
        attained[:, order] = p.reshape(cycles, 5, 3)                      # back to P1..P5
        ap, ap_xyz = zip(*(pose_accuracy(attained[:, k], points[k]) for k in range(5)))
        rp = [pose_repeatability(attained[:, k]) for k in range(5)]
        a, b = DISTANCE_PAIR
        ad, d_mean, _ = distance_accuracy(attained[:, a], attained[:, b], points[a], points[b])
        ap_reg = None
        if registration is not None:
            r, t = kabsch(registration.xyz, models[name].fk(registration.q)[:, :3, 3])
            reg = attained @ r.T + t
            ap_reg = np.array([pose_accuracy(reg[:, k], points[k])[0] for k in range(5)])
        figures[name] = ModelFigures(ap_mm=np.array(ap), ap_xyz_mm=np.array(ap_xyz), rp_mm=np.array(rp), ad_mm=ad,
                                     distance_mm=d_mean, attained_mm=attained, ap_registered_mm=ap_reg)
    return Iso9283(center_mm=center, side_mm=float(side_mm), rotation=rot, points_mm=points, cycles=cycles,
                   figures=figures, joint_sigma_deg=math.degrees(noise.joint_rad), seed=seed)


# ---------------------------------------------------------------------- from measurements

#: the figures of `evaluate`, in words (for the CLI and the report)
DEFINITIONS = {
    "AP": "pose accuracy AP = distance from the commanded position to the barycentre of the attained positions",
    "RP": "pose repeatability RP = l̄ + 3 S_l, l_j = distance of each attained position from their barycentre",
    "AD": "distance accuracy AD = D̄ - D_c, mean attained distance between two poses less the commanded distance",
    "RD": "distance repeatability RD = 3 S_D, S_D = sample standard deviation of the attained distances",
}
FRAMES = ("fit", "base", "model")


@dataclass(frozen=True, eq=False)
class Measured:
    """Repeated measured poses: per row the pose name, cycle (or None), attained position (mm), and
    the recorded joints (rad) and/or commanded position (mm, base frame) where the file gives them."""

    pose: list[str]
    cycle: np.ndarray | None
    xyz: np.ndarray
    q: np.ndarray | None
    cmd: np.ndarray | None
    rows: np.ndarray
    source: str
    units: str


def read_measured(path, n_joints: int = 6, *, length_unit: str | None = None, angle_unit: str | None = None,
                  joint_columns=None) -> Measured:
    """Read a measured ISO 9283 file: columns (any case) ``pose`` (a name such as P1), optional
    ``cycle`` (integer), ``x, y, z`` (attained position), and ``x_cmd, y_cmd, z_cmd`` (commanded,
    base frame) and/or joint columns (``q1..qn`` or ``--joint-columns``). Units as every tracker
    file (`perigon.trackerdata`): mm and degrees unless the header or the flags say otherwise."""
    from .csvread import CsvInput, clip
    from .trackerdata import (ANGLE_UNITS, LENGTH_UNITS, _check_angles, _find, _unit, split_unit)

    path = str(path)
    if isinstance(joint_columns, str):
        joint_columns = [c.strip() for c in joint_columns.split(",") if c.strip()]
    with CsvInput(path) as src:
        header = src.header
        bases = {split_unit(h)[0]: h for h in header}
        pose_col = next((bases[c] for c in ("pose", "point", "name") if c in bases), None)
        if pose_col is None:
            raise InputError(f"no pose column (pose, point or name; any case); header is {clip(','.join(header))}",
                             path=path, row=1)
        cmd_cols = [bases.get(f"{c}_cmd") for c in "xyz"]
        cmd_cols = cmd_cols if all(cmd_cols) else None
        h = _find([c for c in header if c not in (cmd_cols or [])], path, n_joints, joint_columns, need_xyz=True,
                  need_joints=False)
        if cmd_cols is None and h.joints is None:
            raise InputError("no commanded positions: give columns x_cmd, y_cmd, z_cmd (mm, base frame) or the joint "
                             f"columns (q1..q{n_joints}) for the model to predict them", path=path, row=1)
        cycle_col = bases.get("cycle")
        numeric = h.xyz + (h.joints or []) + (cmd_cols or []) + ([cycle_col] if cycle_col else [])
        got = src.read(numeric, text=(pose_col,))
    l_unit, l_src = _unit(length_unit, h.length_unit, "mm", "positions", "--length-unit", path)
    scale = LENGTH_UNITS[l_unit]
    xyz = np.column_stack([got.col(c) for c in h.xyz]) * scale
    q = None
    units = f"positions in {l_unit} (from {l_src})"
    if h.joints is not None:
        a_unit, a_src = _unit(angle_unit, h.angle_unit, "deg", "joint angles", "--angle-unit", path)
        q_deg = np.column_stack([got.col(c) for c in h.joints]) * ANGLE_UNITS[a_unit]
        _check_angles(q_deg, a_unit, a_src, path, got.rows, h.joints)
        q = np.radians(q_deg)
        units += f", joint angles in {a_unit} (from {a_src})"
    cmd = np.column_stack([got.col(c) for c in cmd_cols]) * scale if cmd_cols else None
    cycle = None
    if cycle_col:
        cycle = got.col(cycle_col)
        bad = np.flatnonzero(cycle != np.floor(cycle))
        if bad.size:
            raise InputError("cycle must be a whole number", path=path, row=int(got.rows[bad[0]]), column=cycle_col)
        cycle = cycle.astype(np.int64)
    names = [str(p).strip() for p in got.text[pose_col]]
    for i, n in enumerate(names):
        if not n:
            raise InputError("empty pose name", path=path, row=int(got.rows[i]), column=pose_col)
    return Measured(pose=names, cycle=cycle, xyz=xyz, q=q, cmd=cmd, rows=got.rows, source=path, units=units)


def evaluate(measured: Measured, *, model: RobotModel | None = None, nominal: RobotModel | None = None,
             tool_mm=None, frame: str = "fit", distance_pair: tuple[str, str] | None = None,
             model_source: str | None = None) -> dict:
    """AP, RP per pose and AD, RD for a pair of poses, from repeated measurements (module docstring).

    ``model``: gives the commanded positions from the joint columns (its point at ``tool_mm`` in the
    flange frame; default its calibrated reflector offset, else the flange) when the file has no
    x_cmd..; and its tracker frame for ``frame="model"``. ``distance_pair``: the two poses of AD
    and RD (default P2 and P4 where both are measured)."""
    from .constraints.tracker import kabsch

    if frame not in FRAMES:
        raise InputError(f"--frame must be one of {', '.join(FRAMES)}, got {frame!r}")
    names = list(dict.fromkeys(measured.pose))
    index = {n: np.array([i for i, p in enumerate(measured.pose) if p == n]) for n in names}
    for n, idx in index.items():
        if idx.size < 2:
            raise InputError(f"pose {n!r} is measured only once: repeatability needs at least two approaches (ISO "
                             "9283 asks for 30)", path=measured.source, row=int(measured.rows[idx[0]]))
    src = measured.source
    how_cmd = ""
    if measured.cmd is not None:
        cmd = {}
        for n, idx in index.items():
            c = measured.cmd[idx]
            if np.ptp(c, axis=0).max() > 1e-6:
                raise InputError(f"pose {n!r}: its rows give different commanded positions", path=src,
                                 row=int(measured.rows[idx[1]]), column="x_cmd")
            cmd[n] = c[0]
        how_cmd = "the file's x_cmd, y_cmd, z_cmd"
    else:
        if model is None:
            raise InputError("the file gives joints but no x_cmd, y_cmd, z_cmd: give --model (the model whose "
                             "position for those joints is the commanded one)", path=src)
        from .modelgroups import corrected_joints

        if tool_mm is None:
            from .calibration import recorded_tool_mm

            tool_mm = recorded_tool_mm(model) or (0.0, 0.0, 0.0)
        tool = np.asarray(tool_mm, dtype=float)
        cmd = {}
        for n, idx in index.items():
            qm = measured.q[idx].mean(axis=0, keepdims=True)
            if nominal is not None or (model.calibration or {}).get("model_groups"):
                qm = corrected_joints(model, qm, nominal=nominal, source=model_source)
            f = model.fk(qm)[0]
            cmd[n] = f[:3, 3] + f[:3, :3] @ tool
        how_cmd = (f"the position {model.name} gives the measured point (tool ({', '.join(f'{v:g}' for v in tool)}) mm "
                   "in the flange frame) at each pose's mean recorded joints")
    attained = measured.xyz
    if frame == "fit":
        if len(names) < 3:
            raise InputError(f"--frame fit registers the barycentres of at least 3 poses onto the commanded positions; "
                             f"the file has {len(names)}: give --frame base or --frame model", path=src)
        bary = np.array([attained[index[n]].mean(axis=0) for n in names])
        r, t = kabsch(bary, np.array([cmd[n] for n in names]))
        attained = attained @ r.T + t
        how_frame = "the barycentres registered onto the commanded positions (best-fit rigid transform)"
    elif frame == "model":
        from .modelgroups import tracker_frame_from_table

        fr = tracker_frame_from_table(model) if model is not None else None
        if fr is None:
            raise InputError("--frame model needs a --model whose calibration estimated a tracker frame")
        attained = attained @ fr[0].T + fr[1]
        how_frame = "the tracker frame the model's calibration estimated"
    else:
        how_frame = "the positions as given (base frame)"
    poses = {}
    for n in names:
        a = attained[index[n]]
        ap, comp = pose_accuracy(a, cmd[n])
        poses[n] = {"approaches": int(a.shape[0]), "AP_mm": ap, "AP_xyz_mm": [float(v) for v in comp],
                    "RP_mm": pose_repeatability(a), "commanded_mm": [float(v) for v in cmd[n]],
                    "barycentre_mm": [float(v) for v in a.mean(axis=0)]}
    doc = {"file": src, "units": measured.units, "commanded": how_cmd, "frame": how_frame, "poses": poses,
           "definitions": dict(DEFINITIONS)}
    pair = distance_pair
    if pair is None and "P2" in index and "P4" in index:
        pair = ("P2", "P4")
    if pair is not None:
        a, b = pair
        for p in pair:
            if p not in index:
                raise InputError(f"--distance-pair: no pose {p!r} in the file (poses: {', '.join(names)})", path=src)
        ia, ib = _paired(measured, index[a], index[b], a, b)
        d = np.linalg.norm(attained[ia] - attained[ib], axis=1)
        d_c = float(np.linalg.norm(cmd[a] - cmd[b]))
        doc["distance"] = {"pair": [a, b], "cycles": int(d.size), "commanded_mm": d_c, "D_mean_mm": float(d.mean()),
                           "AD_mm": float(d.mean() - d_c),
                           "RD_mm": float(3.0 * d.std(ddof=1)) if d.size > 1 else float("nan")}
    return doc


def _paired(measured: Measured, ia: np.ndarray, ib: np.ndarray, a: str, b: str) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the two poses in the same cycles: by the cycle column, else by order of appearance."""
    if measured.cycle is not None:
        ca, cb = measured.cycle[ia], measured.cycle[ib]
        common = np.intersect1d(ca, cb)
        if common.size < 2:
            raise InputError(f"poses {a} and {b} share fewer than 2 cycles", path=measured.source)
        pa = {c: i for c, i in zip(ca, ia)}
        pb = {c: i for c, i in zip(cb, ib)}
        return np.array([pa[c] for c in common]), np.array([pb[c] for c in common])
    k = min(ia.size, ib.size)
    return ia[:k], ib[:k]


def render_evaluation(doc: dict) -> str:
    """Plain-text tables of `evaluate`."""
    from .textable import format_table

    lines = [f"ISO 9283 from {doc['file']} ({doc['units']}); commanded positions: {doc['commanded']}; frame: "
             f"{doc['frame']}"]
    rows = [[n, p["approaches"], p["AP_mm"], *p["AP_xyz_mm"], p["RP_mm"]] for n, p in doc["poses"].items()]
    lines.append(format_table(["pose", "approaches", "AP (mm)", "x̄-x_c (mm)", "ȳ-y_c (mm)", "z̄-z_c (mm)", "RP (mm)"],
                              rows, floatfmt="{:.4f}"))
    if "distance" in doc:
        d = doc["distance"]
        lines.append(f"distance {d['pair'][0]} -> {d['pair'][1]} over {d['cycles']} cycles: commanded "
                     f"{d['commanded_mm']:.4f} mm, attained mean {d['D_mean_mm']:.4f} mm, AD = {d['AD_mm']:+.4f} mm, "
                     f"RD = {d['RD_mm']:.4f} mm")
    lines += [f"  {v}" for v in doc["definitions"].values()]
    return "\n".join(lines)


def evaluation_html(doc: dict) -> str:
    import html as _h

    from .report import table_html

    rows = [[n, p["approaches"], p["AP_mm"], p["RP_mm"]] for n, p in doc["poses"].items()]
    out = [f"<p>From {_h.escape(doc['file'])}: commanded positions from {_h.escape(doc['commanded'])}; frame: "
           f"{_h.escape(doc['frame'])}.</p>", table_html(["pose", "approaches", "AP (mm)", "RP (mm)"], rows,
                                                        floatfmt="{:.4f}")]
    if "distance" in doc:
        d = doc["distance"]
        out.append(f"<p>Distance {d['pair'][0]} -> {d['pair'][1]} ({d['cycles']} cycles): AD = {d['AD_mm']:+.4f} mm, "
                   f"RD = {d['RD_mm']:.4f} mm (commanded {d['commanded_mm']:.3f} mm).</p>")
    out.append("<ul>" + "".join(f"<li>{_h.escape(v)}</li>" for v in doc["definitions"].values()) + "</ul>")
    return "".join(out)


def repeatability_from_groups(data, groups: list[np.ndarray]) -> dict:
    """RP (and the spread) of tracker points that repeat one pose (index groups of ``data``)."""
    out = []
    for g in groups:
        xyz = data.points.xyz[g]
        out.append({"points": [data.names[i] for i in g], "approaches": int(g.size), "RP_mm": pose_repeatability(xyz),
                    "rms_about_barycentre_mm": float(np.sqrt(np.mean(np.sum((xyz - xyz.mean(axis=0)) ** 2, axis=1))))})
    return {"source": data.source, "groups": out}


def repeatability_html(doc: dict) -> str:
    import html as _h

    from .report import table_html

    rows = [[f"{g['points'][0]} .. {g['points'][-1]}", g["approaches"], g["RP_mm"], g["rms_about_barycentre_mm"]]
            for g in doc["groups"]]
    return (f"<p>Repeated poses in {_h.escape(doc['source'])} (points whose recorded joints agree within 0.01 deg): "
            "pose repeatability RP = l̄ + 3 S_l, l_j the distance of each measured position from their barycentre. "
            "Pose accuracy needs commanded positions: <code>perigon iso9283 evaluate</code>.</p>"
            + table_html(["points", "approaches", "RP (mm)", "RMS about barycentre (mm)"], rows, floatfmt="{:.4f}"))


def cube_poses(model: RobotModel, center, side_mm: float, rpy_deg=(180.0, 0.0, 0.0), seed_q=None):
    """The five test poses P1..P5 for a robot: positions (5, 3) [mm], one orientation (rpy deg,
    fixed-axis XYZ), and joint angles (5, n) [rad] reaching them with ``model`` (its IK from
    ``seed_q``, else from the configuration `perigon.compensate` chooses for P1, then each pose from
    the previous one so that all five share a branch). Raises InputError where a pose is unreachable."""
    from .compensate import compensate
    from .poses import pose_from_xyzrpy

    points = cube_points(center, side_mm)
    rpy = np.radians(np.asarray(rpy_deg, dtype=float))
    targets = pose_from_xyzrpy(np.column_stack((points, np.tile(rpy, (5, 1)))))
    if seed_q is None:
        first = compensate(model, model, targets[:1])
        if first.status[0] == "unreachable":
            raise InputError(f"the cube centre P1 ({', '.join(f'{v:g}' for v in points[0])}) mm with roll/pitch/yaw "
                             f"({', '.join(f'{v:g}' for v in rpy_deg)}) deg is not reachable by {model.name}: give "
                             "another --cube-center or --rpy")
        seed_q = first.q[0]
    q = np.zeros((5, model.n_joints))
    start = np.asarray(seed_q, dtype=float)
    for k in range(5):
        res = model.ik(targets[k:k + 1], start[None])
        if not bool(res.success[0]):
            raise InputError(f"test pose {POINT_NAMES[k]} at ({', '.join(f'{v:.1f}' for v in points[k])}) mm is not "
                             f"reachable by {model.name} from the branch of P1: give a smaller --cube-side or another "
                             "--cube-center")
        q[k] = res.q[0]
        start = q[0]
    return points, rpy_deg, q


POSES_HEADER_START = "pose,x_cmd,y_cmd,z_cmd,roll,pitch,yaw"


def poses_csv(points: np.ndarray, rpy_deg, q: np.ndarray, cycles: int = CYCLES) -> str:
    """The test poses as CSV: ``pose,x_cmd,y_cmd,z_cmd,roll,pitch,yaw,q1..qn,order`` (mm, deg);
    ``order`` is each pose's place in the measuring cycle P1, P5, P4, P3, P2."""
    n = q.shape[1]
    lines = [POSES_HEADER_START + "," + ",".join(f"q{j + 1}" for j in range(n)) + ",order"]
    order = {k: i + 1 for i, k in enumerate(CYCLE_ORDER)}
    for k in range(5):
        cells = [POINT_NAMES[k], *(_fixed(v, 6) for v in points[k]), *(_fixed(v, 6) for v in rpy_deg),
                 *(_fixed(v, 9) for v in np.degrees(q[k])), str(order[k])]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def _fixed(v: float, places: int) -> str:
    """A number with ``places`` decimals, never "-0.000"."""
    r = round(float(v), places) + 0.0
    return f"{r:.{places}f}"
