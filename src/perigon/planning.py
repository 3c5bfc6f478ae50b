"""Pose planning: choose sets that make the PSD rig determine what matters to the user.

The planner draws candidate sets (a table placement from a grid in the reachable workspace, a roll
about the beam and a beam tilt per station, a stand-off, a wrist configuration), keeps those the
nominal robot reaches within its joint limits (5 deg margin) and away from singularities, and picks
sets greedily to maximise an index of the information that the full-rig estimator (``combined``:
the table geometry of perigon.constraints.table, every pose whitened by its own noise) draws from
them, evaluated at the nominal model, after the nuisance unknowns (PSD planes, table placements,
PSD1's offset, the indexing errors and, unless fixed, the laser mounting) are marginalised out
(Schur complement), so that a plan is judged by what it says about the robot, not about the rig:

* I (the default; I-optimality, perigon's): the predicted RMS position error after calibration at
  configurations spread over the workspace, *after the base frame and the TCP are fitted* (what a
  user lives with, see perigon.predict), with the prior of identify.Prior on every candidate
  parameter: sqrt(trace((M + P)^-1 W)) in mm, M the robot information, P the prior precision, W the
  average J^T J of the flange position with what the base and TCP fits absorb projected out. Reported
  as its inverse [1/mm] so that larger is better, like the others; the predicted error is printed;
* O1 (Borm and Menq 1991; D-optimality): the geometric mean of the singular values,
  (s_1 s_2 ... s_L)^(1/L), of the whitened Jacobian whose columns are scaled by a typical error
  (0.1 mm, 0.01 deg), over the robot parameters a beam can see at all: larger is better;
* O5 (Nahvi and Hollerbach 1996, noise amplification index): s_min^2 / s_max over the same.

Rows of different poses are independent, so a set's information is a sum over its poses: each set
keeps a compact matrix over the columns it touches (the shared unknowns and its own placement's
plane and table unknowns), and a plan's information is their sum.

The joints a plan is judged with are those the acquisition commands (perigon.sim.acquire, the
nominal controller): the same IK start, hints and wrist flips.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from . import blas
from .constraints.base import ROBOT, State, starting_values
from .constraints.spots import BeamSpots
from .constraints.table import TableGeometry
from .identify import Prior, default_candidates, directions_determined, identifiable_from_information, robot_block
from .measurements import Measurements
from .model import RobotModel
from .plan import Plan, PlanSet, Target, paper_plan
from .rig import STATIONS, Placement, Rig
from .controller import commanded_joints, joint_hints, move_along_beam, nominal_targets, pose_one_starts, wrist_flipped

INDICES = ("O1", "O5", "I")
DEFAULT_INDEX = "I"
LIMIT_MARGIN_RAD = math.radians(5.0)
#: IK start of the planner's own candidate sets (a plan it writes carries the joints it found as
#: hints, so that the acquisition takes the same configuration)
PLANNER_HOME_DEG = (0.0, -60.0, 0.0, 0.0, -70.0, 0.0)


def candidate_placements(rig: Rig, radii_mm=(280.0, 340.0, 400.0), azimuths_deg=(-40.0, -20.0, 0.0, 20.0, 40.0),
                         heights_mm=(0.0, 120.0, 240.0)) -> list[Placement]:
    """The rig's own placement(s) first, then a grid of table positions around the robot base (axis
    vertical, zero direction pointing away from the base)."""
    out = list(rig.placements)
    for h in heights_mm:
        for r in radii_mm:
            for az in azimuths_deg:
                a = math.radians(az)
                radial = np.array([math.cos(a), math.sin(a), 0.0])
                out.append(Placement(center=np.array([r * radial[0], r * radial[1], h]),
                                     axis=np.array([0.0, 0.0, 1.0]), zero_direction=radial))
    return out


#: the planner's candidate stand-offs: the first drawn from this range [mm], the second this much
#: further back along the beam (a long move along the beam tells the beam's direction well)
STANDOFF_RANGE_MM = (80.0, 160.0)
MOVE_MM = 120.0
#: candidate sets drawn per chosen placement in the planner's second round: at least this many, and
#: this many per set asked for. The greedy choice is only as good as its pool: with 60 per placement
#: the predicted error of a 10-set plan on the default rig ranged 0.018-0.030 mm over seeds 0-7
#: (mean 0.023), with 180 it ranges 0.018-0.021 mm (mean 0.020), for 0.1 s more
SECOND_ROUND_PER_PLACEMENT = 180
SECOND_ROUND_PER_SET = 12


def random_sets(n: int, n_placements: int, rng: np.random.Generator, *, max_tilt_deg: float,
                standoff_mm=STANDOFF_RANGE_MM, move_mm: float = MOVE_MM) -> list[PlanSet]:
    sets = []
    for _ in range(n):
        pl = int(rng.integers(n_placements))
        wrist = "flipped" if rng.random() < 0.5 else "default"
        s1 = float(rng.uniform(*standoff_mm))
        targets = []
        for k in STATIONS:
            targets.append(Target(station=k, roll=float(rng.uniform(-math.pi / 2, math.pi / 2)),
                                  tilt=math.radians(float(rng.uniform(0.0, max_tilt_deg))),
                                  tilt_azimuth=float(rng.uniform(0.0, 2 * math.pi)),
                                  standoffs=(s1, s1 + move_mm), wrist=wrist))
        sets.append(PlanSet(placement=pl, targets=tuple(targets)))
    return sets


#: largest joint change between pose 1 and pose 2 of a station (a move along the beam must not switch
#: the arm's configuration)
MAX_POSE_STEP_RAD = math.radians(30.0)
MIN_CONDITION = 0.005


def planner_home(nominal: RobotModel) -> np.ndarray:
    """(n,) IK start [rad] of the planner's candidate sets, clipped into the joint limits (a
    URDF-born model: its own home, the middle of its limits)."""
    own = getattr(nominal, "home", None)
    if own is not None:
        return own()
    n = nominal.n_joints
    lim = nominal.finite_limits()
    deg = list(PLANNER_HOME_DEG[:n]) + [0.0] * max(0, n - len(PLANNER_HOME_DEG))
    return np.clip(np.radians(deg), lim[:, 0], lim[:, 1])


def nominal_joints(nominal: RobotModel, rig: Rig, plan: Plan, seed: int = 0, strict: bool = True,
                   start: np.ndarray | None = None):
    """Joints the controller would command (nominal model, perfect robot) for every pose of ``plan``:
    (q (S, 5, 2, n), feasible (S,) bool). With ``start`` None exactly as the acquisition computes them
    (`sim.acquire.pose_one_starts`: joint hints, else the IK solution of the first pose from the
    controller's home; wrist flips; the move along the beam); ``start`` (n,) replaces the start of
    every pose without a hint (the planner's candidates). A set is feasible when all its poses are
    reachable with a 5 deg joint-limit margin, away from singularities (smallest/largest singular
    value of the scaled joint Jacobian >= 0.005), and pose 2 is a small joint move (< 30 deg per
    joint) from pose 1."""
    n = nominal.n_joints
    targets, moves, _, _, _ = nominal_targets(nominal, rig, plan)
    s = plan.n_sets
    hints, has_hint = joint_hints(plan, n)
    flip = wrist_flipped(plan) & ~has_hint
    if start is None:
        q_start, _ = pose_one_starts(nominal, targets, hints, has_hint, seed)
    else:
        q_start = np.where(has_hint[:, None], hints, start)
    q1, ok, _ = commanded_joints(nominal, targets, q_start, flip, seed=seed)
    # a set with a station out of reach is out whatever its second poses do: they are not solved
    set_out = np.repeat(~ok.reshape(s, 5).all(axis=1), 5)
    second = move_along_beam(nominal, rig, q1, moves, seed=seed, skip=set_out)
    q2 = second.q
    ok &= second.success
    if not strict:
        return np.stack((q1, q2), axis=1).reshape(s, 5, 2, n), ok.reshape(s, 5).all(axis=1)
    ok &= np.abs(q2 - q1).max(axis=1) < MAX_POSE_STEP_RAD
    for q in (q1, q2):
        ok &= nominal.within_limits(q, LIMIT_MARGIN_RAD)
        jac = nominal.joint_jacobian(q)
        jac[:, 3:] *= 200.0
        sv = np.linalg.svd(jac, compute_uv=False)
        ok &= sv[:, -1] / sv[:, 0] >= MIN_CONDITION
    return np.stack((q1, q2), axis=1).reshape(s, 5, 2, n), ok.reshape(s, 5).all(axis=1)


def _measurements(plan: Plan, q: np.ndarray) -> Measurements:
    """Noise-free 'recorded' data for a plan (rows ordered set, station O..D, pose)."""
    s, _, _, n = q.shape
    order = np.array([[STATIONS.index(t.station) for t in ps.targets] for ps in plan.sets])
    rows_q = np.zeros_like(q)
    for i in range(s):
        rows_q[i, order[i]] = q[i]
    m = s * 10
    return Measurements(set=np.repeat(np.arange(1, s + 1), 10), station=np.tile(np.repeat(np.arange(5), 2), s),
                        pose=np.tile([1, 2], 5 * s), q=rows_q.reshape(m, n), uv=np.zeros((m, 2)),
                        placement=np.repeat([ps.placement for ps in plan.sets], 10), time_s=np.zeros(m))


@dataclass
class SetInformation:
    """Each set's information over the columns it touches, in scaled variables (typical errors).

    fisher (S, k, k) over [shared | local] columns: shared = robot (5n) then the shared nuisance
    (laser, PSD1 offset, indexing), local = the set's own placement's plane and table unknowns."""

    fisher: np.ndarray
    placement: np.ndarray     # (S,)
    columns: list[str]        # shared column names (robot names first)
    n_robot: int
    n_shared: int
    n_local: int
    nuisance_free: np.ndarray  # (n_shared - n_robot,) which shared nuisance columns are unknowns


def set_information(nominal: RobotModel, rig: Rig, plan: Plan, q: np.ndarray, *, laser_free: bool) -> SetInformation:
    """Information contributions of every set of ``plan`` (joints ``q`` from `nominal_joints`)."""
    meas = _measurements(plan, q)
    spots = BeamSpots(meas, rig, nominal, plane_mode="placement", laser_free=laser_free, plane_free=True)
    con = TableGeometry(spots, rig, nominal)
    rob = robot_block(nominal, nominal.param_names())
    values = {ROBOT: rob.x0, **starting_values(con.blocks())}
    _, jac = con.evaluate(State(robot=nominal, values=values, want_jacobian=True))
    shared_blocks = (spots.laser, con.psd1, con.indexing)     # what every set touches besides the robot
    local_blocks = (spots.plane, con.table)                   # per placement
    s = plan.n_sets
    rows = 20                                           # 5 stations x 2 poses x 2 components per set
    place = np.array([ps.placement for ps in plan.sets])
    shared = [con.whiten(jac[ROBOT]) * rob.typical]
    names = list(rob.names)
    nuisance_free = []
    for b in shared_blocks:
        shared.append(con.whiten(jac[b]) * b.typical)
        names += b.names
        nuisance_free += [bool(f) for f in b.free]
    shared_j = np.concatenate(shared, axis=1).reshape(s, rows, -1)
    local = []
    for b in local_blocks:
        j = con.whiten(jac[b]) * b.typical              # (2M, 3 P): keep each row's own placement
        j = j.reshape(s, rows, -1, 3)
        local.append(j[np.arange(s), :, place])         # (S, rows, 3)
    local_j = np.concatenate(local, axis=2)
    full = np.concatenate((shared_j, local_j), axis=2)
    fisher = np.einsum("sri,srj->sij", full, full)
    return SetInformation(fisher=fisher, placement=place, columns=names, n_robot=rob.size,
                          n_shared=shared_j.shape[2], n_local=local_j.shape[2],
                          nuisance_free=np.array(nuisance_free))


class Information:
    """The summed information of a plan over shared columns and the local columns of each placement."""

    def __init__(self, info: SetInformation, n_placements: int):
        self.info = info
        k_sh, k_lo = info.n_shared, info.n_local
        self.size = k_sh + k_lo * n_placements
        self.total = np.zeros((self.size, self.size))

    def columns_of(self, placement: int) -> np.ndarray:
        k_sh, k_lo = self.info.n_shared, self.info.n_local
        return np.concatenate((np.arange(k_sh), k_sh + k_lo * placement + np.arange(k_lo)))

    def add(self, i: int, matrix: np.ndarray | None = None) -> np.ndarray:
        """Add set i (into ``matrix`` if given, else into the running total); returns the matrix."""
        target = self.total if matrix is None else matrix
        cols = self.columns_of(int(self.info.placement[i]))
        target[np.ix_(cols, cols)] += self.info.fisher[i]
        return target

    def with_set(self, i: int) -> np.ndarray:
        return self.add(i, self.total.copy())


def marginal_robot_information(total: np.ndarray, info: SetInformation, robot_cols: np.ndarray) -> np.ndarray:
    """Schur complement: the robot columns' information with every nuisance unknown marginalised
    (nuisance columns that nothing measures are left out)."""
    nuis = np.concatenate((info.n_robot + np.flatnonzero(info.nuisance_free),
                           np.arange(info.n_shared, total.shape[0])))
    nuis = nuis[np.diag(total)[nuis] > 1e-12 * max(float(np.max(np.diag(total))), 1e-300)]
    a = total[np.ix_(robot_cols, robot_cols)]
    if nuis.size == 0:
        return a
    b = total[np.ix_(robot_cols, nuis)]
    c = total[np.ix_(nuis, nuis)]
    return a - b @ np.linalg.pinv(c, rcond=1e-12, hermitian=True) @ b.T


@dataclass(frozen=True)
class Objective:
    """What an index is computed over: robot columns, and for I the prior precision and workspace
    weight (scaled variables)."""

    kind: str
    cols: np.ndarray
    prior_precision: np.ndarray | None = None
    workspace: np.ndarray | None = None

    def value(self, marginal: np.ndarray) -> float:
        """The index (larger is better)."""
        if self.kind == "I":
            return 1.0 / max(self.predicted_mm(marginal), 1e-300)
        ev = np.clip(np.linalg.eigvalsh(marginal), 0.0, None)
        if self.kind == "O1":
            return float(np.exp(np.mean(np.log(np.maximum(np.sqrt(ev), 1e-300)))))
        if self.kind == "O5":
            sv = np.sqrt(ev)
            return float(sv.min() ** 2 / sv.max()) if sv.max() > 0 else 0.0
        raise ValueError(self.kind)

    def greedy_score(self, marginal: np.ndarray) -> float:
        """A smooth stand-in for `value` while a plan grows (O1, O5 need every direction seen)."""
        if self.kind == "I":
            return -self.predicted_mm(marginal)
        eps = 1e-9
        ev = np.clip(np.linalg.eigvalsh(marginal), 0.0, None)
        return float(np.sum(np.log(ev + eps))) if self.kind == "O1" else float((ev.min() + eps) / math.sqrt(ev.max() + eps))

    def predicted_mm(self, marginal: np.ndarray) -> float:
        """I only: predicted RMS position error [mm] after base and TCP fit, prior included."""
        post = marginal + np.diag(self.prior_precision)
        return float(math.sqrt(max(np.trace(np.linalg.solve(post, self.workspace)), 0.0)))

    def predicted_interval_mm(self, marginal: np.ndarray) -> tuple[float, float]:
        """I only: the 90 % interval [mm] of one robot's model error after base and TCP fit (the
        expectation of which is `predicted_mm`; `predict.weights_interval`)."""
        from .predict import covariance_root, weights_interval

        cov = np.linalg.inv(marginal + np.diag(self.prior_precision))
        root = covariance_root(0.5 * (cov + cov.T))
        return weights_interval(np.linalg.eigvalsh(root.T @ self.workspace @ root))


def visible_robot_columns(nominal: RobotModel, info: SetInformation, total: np.ndarray) -> np.ndarray:
    """Candidate robot parameters that a rich pool of beam measurements identifies at all
    (`identify.identifiable_from_information`, nuisance unknowns marginalised)."""
    cand = set(default_candidates(nominal))
    names = nominal.param_names()
    cols = np.array([k for k, n in enumerate(names) if n in cand])
    _, _, kept = identifiable_from_information(marginal_robot_information(total, info, cols))
    return np.array(sorted(cols[kept]))


def workspace_weight(nominal: RobotModel, names: list[str], frame: str = "registered_tool") -> np.ndarray:
    """W: average J^T J of the flange position over the default workspace configurations
    (perigon.predict), for the named robot parameters, in scaled variables (typical errors), after
    projecting out what the validation ``frame`` absorbs ("absolute", "registered" or
    "registered_tool")."""
    from .predict import _projected_jacobians, default_workspace

    q = default_workspace(nominal)
    jac = _projected_jacobians(nominal, q)[frame].reshape(q.shape[0], 3, -1)
    rob = robot_block(nominal, nominal.param_names())
    cols = [nominal.param_names().index(n) for n in names]
    j = jac[:, :, cols] * rob.typical[cols][None, None, :]
    return np.einsum("nik,nil->kl", j, j) / q.shape[0]


def make_objective(kind: str, nominal: RobotModel, info: SetInformation, total: np.ndarray,
                   prior: Prior | None = None) -> Objective:
    """The columns and weights of an index: for I every candidate parameter with the prior (what the
    estimator uses), for O1 and O5 the candidates a rich pool of beams can see at all."""
    if kind not in INDICES:
        raise ValueError(f"unknown index {kind!r}; choose one of {', '.join(INDICES)}")
    if kind != "I":
        return Objective(kind, visible_robot_columns(nominal, info, total))
    names = nominal.param_names()
    cand = set(default_candidates(nominal))
    cols = np.array([k for k, n in enumerate(names) if n in cand])
    rob = robot_block(nominal, names)
    sd = (prior or Prior()).sd(nominal)
    precision = (rob.typical[cols] / sd[cols]) ** 2
    return Objective("I", cols, precision, workspace_weight(nominal, [names[c] for c in cols]))


def seen_directions(marginal: np.ndarray, threshold: float = 1.0) -> int:
    """Directions of the robot parameters that the data determine (`identify.directions_determined`)."""
    return directions_determined(marginal, threshold)


def _greedy(info: SetInformation, objective: Objective, n_sets: int, max_placements: int, n_placements: int,
            progress: Callable[[str], None] | None = None, label: str = "") -> tuple[list[int], list[int]]:
    """Pick ``n_sets`` candidate sets one at a time, each maximising the index of the plan so far."""
    chosen: list[int] = []
    used: list[int] = []
    acc = Information(info, n_placements)
    for step in range(n_sets):
        best, best_val = None, -np.inf
        for i in range(info.fisher.shape[0]):
            if i in chosen:
                continue
            pl = int(info.placement[i])
            if pl not in used and len(used) >= max_placements:
                continue
            marg = marginal_robot_information(acc.with_set(i), info, objective.cols)
            val = objective.greedy_score(marg)
            if val > best_val:
                best, best_val = i, val
        if best is None:
            break
        chosen.append(best)
        acc.add(best)
        if int(info.placement[best]) not in used:
            used.append(int(info.placement[best]))
        if progress is not None:
            progress(f"{label}set {step + 1} of {n_sets} chosen")
    return chosen, used


def _feasible_pool(nominal, rig, sets, seed):
    pool_plan = Plan("candidates", tuple(sets))
    q, feasible = nominal_joints(nominal, rig, pool_plan, seed=seed, start=planner_home(nominal))
    keep = np.flatnonzero(feasible)
    return [sets[i] for i in keep], q[keep]


@dataclass
class PlanResult:
    plan: Plan
    index: str
    value: float
    paper_value: float | None          # None: the paper's plan could not be judged (paper_note says why)
    columns: list[str]
    placements_used: int
    seen: int = 0          # robot directions above the identifiability threshold (of len(columns))
    paper_seen: int = 0
    predicted_mm: float | None = None          # I: predicted RMS error after base and TCP fit [mm]
    paper_predicted_mm: float | None = None
    predicted_interval_mm: tuple[float, float] | None = None        # I: one robot's, 90 % [mm]
    paper_predicted_interval_mm: tuple[float, float] | None = None
    paper_note: str = ""


DEFAULT_MAX_TILT_DEG = 45.0


@blas.one_thread          # thousands of small eigen-decompositions: BLAS threads only fight other work
def plan_poses(nominal: RobotModel, rig: Rig, *, n_sets: int = 10, max_placements: int = 3,
               max_tilt_deg: float = DEFAULT_MAX_TILT_DEG,
               index: str = DEFAULT_INDEX, candidates: int = 400, seed: int = 0, laser_free: bool = True,
               prior: Prior | None = None, progress: Callable[[str], None] | None = None) -> PlanResult:
    """Greedy plan (see module docstring), in two rounds: a first greedy pass over candidate sets at
    every candidate placement chooses up to ``max_placements`` placements; a second pass picks the
    sets from a fresh, larger pool of candidates at those placements. Returns exactly ``n_sets`` sets
    or raises ValueError saying why not."""
    if index not in INDICES:
        raise ValueError(f"unknown index {index!r}")
    say = progress or (lambda _msg: None)
    rng = np.random.default_rng(seed)
    places = candidate_placements(rig)
    big_rig = replace(rig, placements=tuple(places))
    say(f"solving the IK of {candidates + candidates // 4} candidate sets at {len(places)} table placements")
    pool, q = _feasible_pool(nominal, big_rig, random_sets(candidates, len(places), rng, max_tilt_deg=max_tilt_deg)
                             + random_sets(candidates // 4, 1, rng, max_tilt_deg=max_tilt_deg), seed)
    if len(pool) < n_sets:
        raise ValueError(f"only {len(pool)} candidate sets are reachable: give a rig nearer the robot")
    info = set_information(nominal, big_rig, Plan("candidates", tuple(pool)), q, laser_free=laser_free)
    everything = Information(info, len(places))
    for i in range(len(pool)):
        everything.add(i)
    objective = make_objective(index, nominal, info, everything.total, prior)
    names = [nominal.param_names()[c] for c in objective.cols]
    _, used = _greedy(info, objective, n_sets, max_placements, len(places), say, "placements: ")
    # second round: many candidates at the chosen placements only, until the pool holds enough
    chosen_places = [places[pl] for pl in used]
    rig2 = replace(rig, placements=tuple(chosen_places))
    pool2, q2 = [], np.zeros((0, 5, 2, nominal.n_joints))
    per = max(SECOND_ROUND_PER_PLACEMENT, SECOND_ROUND_PER_SET * n_sets)
    for _ in range(12):
        fresh = []
        for k in range(len(chosen_places)):
            fresh += [replace(ps, placement=k) for ps in random_sets(per, 1, rng, max_tilt_deg=max_tilt_deg)]
        say(f"solving the IK of {len(fresh)} candidate sets at the {len(chosen_places)} chosen placement(s)")
        more, q_more = _feasible_pool(nominal, rig2, fresh, seed)
        pool2 += more
        q2 = np.concatenate((q2, q_more))
        if len(pool2) >= 2 * n_sets:
            break
    if len(pool2) < n_sets:
        raise ValueError(f"only {len(pool2)} of the candidate sets at the {len(chosen_places)} chosen table "
                         f"placement(s) are reachable, fewer than the {n_sets} asked for: allow more placements "
                         "(--placements), a larger tilt or fewer sets")
    info2 = set_information(nominal, rig2, Plan("candidates", tuple(pool2)), q2, laser_free=laser_free)
    chosen, used2 = _greedy(info2, objective, n_sets, len(chosen_places), len(chosen_places), say, "sets: ")
    if len(chosen) < n_sets:
        raise ValueError(f"only {len(chosen)} sets could be chosen from the pool, fewer than the {n_sets} asked for")
    acc = Information(info2, len(chosen_places))
    for i in chosen:
        acc.add(i)
    marg_final = marginal_robot_information(acc.total, info2, objective.cols)
    value = objective.value(marg_final)
    remap = {pl: k for k, pl in enumerate(used2)}
    sets = tuple(replace(pool2[i], placement=remap[int(info2.placement[i])],
                         targets=tuple(replace(t, q_hint=tuple(float(v) for v in q2[i, k, 0]))
                                       for k, t in enumerate(pool2[i].targets)))
                 for i in chosen)
    predicted = objective.predicted_mm(marg_final) if index == "I" else None
    interval = objective.predicted_interval_mm(marg_final) if index == "I" else None
    what = (f"predicted RMS error after base and TCP fit {predicted:.4f} mm (prior {(prior or Prior()).describe()})"
            if predicted is not None else f"over {len(names)} robot parameters")
    plan = Plan(name=f"perigon plan: {len(sets)} sets, {len(used2)} table placements, beam tilt up to "
                     f"{max_tilt_deg:g} deg, {index}-optimal (greedy)",
                sets=sets, placements=tuple(chosen_places[pl] for pl in used2),
                notes=f"{index} = {value:.6g}, {what}; nuisance unknowns marginalised; laser mounting "
                      f"{'free' if laser_free else 'fixed'}; seed {seed}")
    say("judging the paper's plan with the same index")
    paper_value, paper_seen, paper_pred, paper_interval, note = None, 0, None, None, ""
    try:
        paper_value, paper_seen, paper_pred, paper_interval = plan_index(nominal, rig, paper_plan(n_sets, alternate_wrist=nominal.n_joints == 6), index, laser_free=laser_free,
                                                         prior=prior, objective_names=names, detail=True)
    except ValueError as exc:
        note = f"the paper's plan could not be judged on this rig: {exc}"
    seen = seen_directions(marg_final)
    return PlanResult(plan=plan, index=index, value=value, paper_value=paper_value, columns=names,
                      placements_used=len(used2), seen=seen, paper_seen=paper_seen, predicted_mm=predicted,
                      paper_predicted_mm=paper_pred, predicted_interval_mm=interval,
                      paper_predicted_interval_mm=paper_interval, paper_note=note)


@blas.one_thread
def plan_index(nominal: RobotModel, rig: Rig, plan: Plan, index: str = DEFAULT_INDEX, *, laser_free: bool = True,
               seed: int = 0, prior: Prior | None = None, objective_names: list[str] | None = None,
               detail: bool = False):
    """The index of a given plan, on the joints the acquisition commands. ``objective_names``: the
    robot columns (default: for I every candidate, for O1/O5 what this plan can see). With
    ``detail``: (value, directions seen, predicted mm, its 90 % interval (mm, mm)), the last two None
    but for index I."""
    rig = plan.apply_to(rig)
    q, ok = nominal_joints(nominal, rig, plan, seed=seed, strict=False)
    if not ok.all():
        bad = int(np.flatnonzero(~ok)[0]) + 1
        raise ValueError(f"set {bad} of the plan is not reachable")
    info = set_information(nominal, rig, plan, q, laser_free=laser_free)
    acc = Information(info, len(rig.placements))
    for i in range(plan.n_sets):
        acc.add(i)
    objective = make_objective(index, nominal, info, acc.total, prior)
    if objective_names is not None and index != "I":
        cols = np.array([nominal.param_names().index(n) for n in objective_names])
        objective = replace(objective, cols=cols)
    marg = marginal_robot_information(acc.total, info, objective.cols)
    value = objective.value(marg)
    if not detail:
        return value
    if index != "I":
        return value, seen_directions(marg), None, None
    return value, seen_directions(marg), objective.predicted_mm(marg), objective.predicted_interval_mm(marg)


#: plans shipped with perigon (package ``perigon.plans``): what `plan_poses` with its defaults and
#: seed 0 makes for a built-in robot on the default rig, so that the demo need not plan each time
#: (tests/test_planning.py checks that each still equals a fresh plan)
SHIPPED_PLANS = {("ER3B-C30", 10): "er3b-c30-default-rig-10-sets.toml"}


def shipped_plan(nominal: RobotModel, rig: Rig, n_sets: int) -> Plan:
    """The default plan (`plan_poses` defaults, seed 0) for this robot and rig: the shipped file when
    there is one for this robot on the default rig, else planned now."""
    from importlib import resources

    from .plan import load_plan
    from .rig import default_rig

    name = SHIPPED_PLANS.get((nominal.name, n_sets))
    same_rig = rig.to_toml_dict() == replace(default_rig(), robot=rig.robot).to_toml_dict()
    if name is not None and same_rig:
        with resources.as_file(resources.files("perigon.plans").joinpath(name)) as path:
            return load_plan(path, n_placements=len(rig.placements))
    return plan_poses(nominal, rig, n_sets=n_sets).plan
