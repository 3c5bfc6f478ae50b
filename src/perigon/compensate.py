"""Error compensation with a calibrated model: joint angles and target filtering.

A controller only knows the nominal kinematic model. To make the real (calibrated) robot reach a
wanted flange pose T there are two equivalent ways:

* command joint angles q with calibrated_fk(q) = T (inverse kinematics with the calibrated model);
* "target filtering": command the pose nominal_fk(q) instead of T. The controller's own nominal
  inverse kinematics then returns (a branch of) the same q, and the real robot lands on T.

`compensate` does both for a batch of targets; `read_targets` and `format_result_csv` are the file
edges (mm and degrees there; mm and radians in between). Poses are x, y, z, roll, pitch, yaw with
R = Rz(yaw) Ry(pitch) Rx(roll), fixed-axis XYZ (see `perigon.poses`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .model import RobotModel, builtin_names, load_robot
from .poses import xyzrpy_from_pose

TARGET_COLUMNS = ("x", "y", "z", "roll", "pitch", "yaw")
STATUSES = ("ok", "near_singular", "unreachable")


@dataclass(frozen=True)
class Compensation:
    """Result of `compensate` for N targets and n joints.

    q: (N, n) joint angles [rad] that reach each target with the calibrated model, NaN where the
    target is unreachable; command: (N, 4, 4) nominal-model flange pose of q [mm] (the pose to
    send to a controller that knows only the nominal model), NaN where unreachable;
    status: (N,) "ok", "near_singular" (reached, but the joints are ill-conditioned there) or
    "unreachable"; position_error_mm, rotation_error_rad: (N,) residual of the calibrated inverse
    kinematics (for unreachable targets, of the best attempt).
    """

    q: np.ndarray
    command: np.ndarray
    status: np.ndarray
    position_error_mm: np.ndarray
    rotation_error_rad: np.ndarray
    #: (N,) True where the (best) joint angles are at or near a singular configuration
    singular: np.ndarray | None = None


#: a target the inverse kinematics misses by less than this, at a singular configuration (where it
#: converges slowly), is reached: far below any robot's repeatability (mm, rad)
REACHED_AT_SINGULARITY_MM = 1e-4
REACHED_AT_SINGULARITY_RAD = 1e-6


def seed_configurations(model: RobotModel, count: int, seed: int = 0) -> np.ndarray:
    """(count, n) joint vectors [rad]: the zero posture clipped to the limits, then seeded random
    vectors inside the limits (+-180 deg where a joint has none)."""
    lo, hi = model.finite_limits().T
    seeds = np.random.default_rng(seed).uniform(lo, hi, size=(max(count, 1), model.n_joints))
    seeds[0] = np.clip(0.0, lo, hi)
    return seeds


def parse_configuration(spec: str | None, n_joints: int) -> list[tuple[int, int]]:
    """``--configuration``: joint sign conditions such as "q3>0,q5<0" (the elbow and wrist branch of
    many 6R arms), as (joint index from 0, +1 or -1)."""
    if not spec:
        return []
    out = []
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        for op, sign in ((">", 1), ("<", -1)):
            if op in part:
                name, zero = (v.strip() for v in part.split(op, 1))
                break
        else:
            raise InputError(f"--configuration: {part!r} is not a condition like q3>0 or q5<0")
        if zero not in ("0", "0.0") or not name.startswith("q") or not name[1:].isdigit() \
                or not 1 <= int(name[1:]) <= n_joints:
            raise InputError(f"--configuration: {part!r}: give conditions qJ>0 or qJ<0 with J from 1 to {n_joints}")
        out.append((int(name[1:]) - 1, sign))
    return out


def compensate(calibrated: RobotModel, nominal: RobotModel, targets: np.ndarray, *,
               n_seeds: int = 8, seed: int = 0, seed_q: np.ndarray | None = None,
               configuration: list[tuple[int, int]] | None = None) -> Compensation:
    """Joint angles reaching ``targets`` (N, 4, 4) [mm] with the calibrated model, and the poses to
    command to a controller that knows only the nominal model.

    Seeding (the inverse kinematics branch): the nominal inverse kinematics is solved from
    ``n_seeds`` starting postures (`seed_configurations`); of the solutions found, the one closest
    (joint-space Euclidean distance) to the zero posture is kept, so that the same target always
    gets the same branch. ``seed_q`` ((n,) or (N, n) [rad]): the user's own start, joints near the
    wanted branch: the solution closest to it is kept (it is also one of the starts).
    ``configuration``: sign conditions on joints (`parse_configuration`): only solutions meeting
    them are kept (more starts are tried); a target with none is unreachable in that
    configuration. The calibrated inverse kinematics starts from the kept solution (it differs from
    the nominal solution by the small calibration correction); targets the nominal model cannot
    reach start from the reference posture and random restarts. Joint limits are the calibrated
    model's.
    """
    if nominal.n_joints != calibrated.n_joints:
        raise InputError(f"the nominal robot {nominal.name!r} has {nominal.n_joints} joints, "
                         f"the calibrated model {calibrated.name!r} {calibrated.n_joints}")
    targets = np.asarray(targets, dtype=float)
    big_n, n = targets.shape[0], calibrated.n_joints
    configuration = configuration or []
    seeds = seed_configurations(calibrated, n_seeds * (3 if configuration else 1), seed)
    if seed_q is not None:
        ref = np.broadcast_to(np.asarray(seed_q, dtype=float).reshape(-1, n), (big_n, n)).copy()
    else:
        ref = np.broadcast_to(seeds[0], (big_n, n)).copy()
    k = seeds.shape[0] + 1
    # nominal IK from every start at once (the reference first): pose i, start s -> row s * N + i
    starts = np.concatenate((ref, np.repeat(seeds, big_n, axis=0)))
    nom = nominal.ik(np.tile(targets, (k, 1, 1)), starts, restarts=0, seed=seed)
    # nominal.ik uses the nominal limits; keep only solutions the calibrated limits allow too
    found = (nom.success & calibrated.within_limits(nom.q)).reshape(k, big_n)
    q_nom = nom.q.reshape(k, big_n, n)
    for j, sign in configuration:
        found &= np.sign(q_nom[:, :, j]) == sign
    dist = np.linalg.norm(q_nom - ref[None], axis=2)
    dist[~found] = np.inf
    best = np.argmin(dist, axis=0)
    start = np.where(found.any(axis=0)[:, None], q_nom[best, np.arange(big_n)], ref)

    cal = calibrated.ik(targets, start, seed=seed, restarts=0) if configuration else calibrated.ik(targets, start, seed=seed)
    # at a singularity the damped solver converges slowly and may stop just short of its (very tight)
    # tolerance: such a target is reached, at a singular configuration, not unreachable
    reached = cal.success | (cal.near_singular & (cal.position_error_mm < REACHED_AT_SINGULARITY_MM)
                             & (cal.rotation_error_rad < REACHED_AT_SINGULARITY_RAD)
                             & calibrated.within_limits(cal.q))
    for j, sign in configuration:          # the calibrated solution must stay in the asked configuration
        reached &= np.sign(cal.q[:, j]) == sign
    status = np.where(reached, np.where(cal.near_singular, "near_singular", "ok"), "unreachable")
    q_cmd = cal.q
    from .modelgroups import commanded_joints, stored_groups

    if stored_groups(calibrated).get("joint_terms"):
        # a model with joint corrections reaches the target at q + dq(q): command the q that gets there
        q_cmd = commanded_joints(calibrated, cal.q, nominal)
    q = np.where(reached[:, None], q_cmd, np.nan)
    command = np.full((big_n, 4, 4), np.nan)
    if reached.any():
        command[reached] = nominal.fk(q_cmd[reached])
    return Compensation(q=q, command=command, status=status.astype(object),
                        position_error_mm=cal.position_error_mm,
                        rotation_error_rad=cal.rotation_error_rad, singular=np.asarray(cal.near_singular))


def nominal_for(calibrated: RobotModel, model_path: str | Path | None,
                override: str | None = None) -> RobotModel:
    """The nominal robot: ``override`` (built-in name or path) if given, else the calibrated model's
    ``[calibration].nominal``, which may be a built-in id (``er3b-c30``), the exact ``name`` of a
    built-in (``ER3B-C30``) or a robot file path (relative to the model file's folder)."""
    if override is not None:
        return load_robot(override)
    where = None if model_path is None else str(model_path)
    name = calibrated.calibration.get("nominal")
    if name is None:
        raise InputError("the model has no [calibration].nominal robot; give the nominal robot "
                         "the controller knows with --nominal ROBOT", path=where)
    if not isinstance(name, str) or not name:
        raise InputError(f"[calibration].nominal must be a robot name, got {name!r}; "
                         "give the nominal robot with --nominal ROBOT", path=where)
    if calibrated.convention == "urdf":          # a URDF-born model embeds its nominal chain
        from .calibration import nominal_of

        return nominal_of(calibrated, model_path)
    builtins = builtin_names()
    if name in builtins:
        return load_robot(name)
    by_display_name = [b for b in builtins if load_robot(b).name == name]
    if len(by_display_name) == 1:
        return load_robot(by_display_name[0])
    path = Path(name)
    if not path.is_absolute() and model_path is not None:
        path = Path(model_path).parent / path
    if path.is_file():
        return load_robot(path)
    raise InputError(f"[calibration].nominal = {name!r} is neither a built-in robot "
                     f"({', '.join(builtins)}) nor a robot file; give it with --nominal ROBOT",
                     path=where)


# ---------------------------------------------------------------------- files


def read_targets(path: str | Path) -> np.ndarray:
    """Targets (N, 6) from a CSV with columns x, y, z [mm], roll, pitch, yaw [deg] (other columns
    are ignored); see `read_targets_with_rows`."""
    return read_targets_with_rows(path)[0]


#: targets whose every position is within this many "mm" of the base origin are in metres (a flange
#: cannot be inside the robot's base)
METRES_LIKE_MM = 5.0


def read_targets_with_rows(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(targets (N, 6), their row numbers (N,)): as every perigon reader, rows count the header as
    row 1 and blank lines are skipped but counted (`perigon.csvread`). Any problem is an InputError
    naming the file, row and column; positions that look like metres are refused."""
    from .csvread import CsvInput

    src = str(path)
    with CsvInput(path) as csv_in:
        header = csv_in.header
        for col in TARGET_COLUMNS:
            if col not in header:
                raise InputError(f"missing column (the header must have {','.join(TARGET_COLUMNS)}; "
                                 f"it has {','.join(header)})", path=src, column=col)
            if header.count(col) > 1:
                raise InputError("column appears more than once in the header", path=src, column=col)
        try:
            got = csv_in.read(list(TARGET_COLUMNS), blank_ok=TARGET_COLUMNS)
        except InputError as exc:
            if "no data rows" in str(exc):
                raise InputError("no targets: the file has a header but no rows", path=src) from None
            raise
    rows, out = got.rows, got.num
    blank = np.isnan(out)
    if blank.any():
        i, j = (int(v) for v in np.argwhere(blank)[0])
        raise InputError("empty cell", path=src, row=int(rows[i]), column=TARGET_COLUMNS[j])
    if np.all(np.linalg.norm(out[:, :3], axis=1) < METRES_LIKE_MM):
        i = int(np.argmax(np.linalg.norm(out[:, :3], axis=1)))
        raise InputError(f"every target position is within {METRES_LIKE_MM:g} mm of the robot base (the largest "
                         f"{np.linalg.norm(out[i, :3]):.4g} here): these look like metres; targets hold mm",
                         path=src, row=int(rows[i]), column="x")
    return out, rows


def result_columns(n_joints: int) -> list[str]:
    """Header of the output CSV: row, the target, q1..qn [deg], cmd_* (target filtering), status."""
    return (["row", *TARGET_COLUMNS] + [f"q{j + 1}" for j in range(n_joints)]
            + [f"cmd_{c}" for c in TARGET_COLUMNS] + ["status"])


def _cell(v: float, places: int | None = 12) -> str:
    """A number for the CSV, rounded to ``places`` decimals (1e-12 mm or deg, far below any
    tolerance: it removes last-bit noise) or exact (None); NaN -> empty cell."""
    if not math.isfinite(v):
        return ""
    r = float(v) if places is None else round(float(v), places)
    return repr(0.0 if r == 0.0 else r)


def format_result_csv(targets_mm_deg: np.ndarray, result: Compensation) -> str:
    """CSV text of `result_columns`: the target exactly as read (mm, deg), q [deg] and the cmd pose
    (mm, deg), both empty for unreachable rows, and the status."""
    n = result.q.shape[1]
    cmd = np.full((targets_mm_deg.shape[0], 6), np.nan)
    ok = result.status != "unreachable"
    if ok.any():
        cmd[ok] = xyzrpy_from_pose(result.command[ok])
    cmd[:, 3:] = np.degrees(cmd[:, 3:])
    q_deg = np.degrees(result.q)
    lines = [",".join(result_columns(n))]
    for i in range(targets_mm_deg.shape[0]):
        cells = [str(i + 1)] + [_cell(v, None) for v in targets_mm_deg[i]]
        cells += [_cell(v) for v in q_deg[i]] + [_cell(v) for v in cmd[i]] + [str(result.status[i])]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"
