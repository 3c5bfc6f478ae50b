"""Identification: stacking constraints, choosing identifiable parameters, solving, uncertainty.

* A `Problem` stacks constraint models (perigon.constraints) over named parameter blocks; rows are
  whitened by each model's noise sigma so mm and radians, PSD and tracker rows mix on one scale.
* `select_parameters` (``--params auto``): QR with column pivoting of the whitened Jacobian whose
  columns are scaled by a *typical error* of each parameter (0.1 mm for lengths, 0.01 deg for
  angles). A pivot |R_kk| is the size, in noise standard deviations, of the part of a typical error's
  effect that no parameter chosen before it can produce. A candidate is kept when its pivot is at
  least ``DEFAULT_THRESHOLD`` = 1, i.e. the data determine it to better than one typical error;
  below that its estimate would mostly be noise, so it stays at its nominal value and the report
  says why. Nuisance blocks that are free (tracker frame, table indexing, laser mounting, PSD planes)
  are chosen first, so that a robot parameter they can mimic (theta1 vs the tracker frame) is the
  one left out.
* `solve`: Levenberg-Marquardt (MINPACK's lmder through scipy.optimize.leastsq; least_squares' trust
  region reflective where the prior and data rows are fewer than the unknowns) with the analytic
  Jacobian and variables scaled by their typical errors (mm and radians mixed); a robust loss acts
  on the data rows (`robust_residuals`); standard deviations from sigma^2 (J^T J)^-1 with sigma^2
  estimated from the whitened residual.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from . import blas
from .constraints.base import ROBOT, Block, State
from .errors import InputError
from .model import RobotModel

DEFAULT_THRESHOLD = 1.0
#: below this whitened signal (noise sigmas for a typical error) a parameter "changes nothing measured"
NO_EFFECT_SIGMA = 0.01
TYPICAL_LENGTH_MM = 0.1
TYPICAL_ANGLE_RAD = math.radians(0.01)
#: solves at most, re-weighing the prior by the data's scatter (see `solve`)
NOISE_RESCALE_PASSES = 6
#: the solver's relative tolerances (cost, step, gradient): far below any change the noise lets one
#: see. The cost is a chi-square of a few hundred to a few thousand whitened rows; stopping when an
#: iteration lowers it by less than 1e-6 of itself leaves the estimate within about 0.03 posterior
#: standard deviations of the optimum (a cost 1e-3 above it). The calibrated models of 40 Monte
#: Carlo trials move by at most 7e-6 mm at the validation points against SciPy's default 1e-8,
#: which costs 5 % more evaluations (1e-10, 8 % more again)
SOLVER_TOL = 1e-6
#: problems whose Jacobian has at most this many elements keep their last evaluation (`Problem.evaluate`)
MEMO_ELEMENTS = 2_000_000
#: Gauss-Newton steps at most of `refit` (linear loss; with a robust loss, reweighted steps)
REFIT_STEPS = 3
REFIT_STEPS_ROBUST = 30
#: the parameter set of paper eq. (12)
PAPER_PARAMS = (["a1", "a2", "a3", "a4", "a5", "a6", "alpha1", "alpha2", "alpha3", "theta1", "theta2", "theta3",
                 "d1", "d3", "d4", "d5", "d6"])


#: perigon's default prior on every kinematic parameter's deviation from its nominal value (one
#: standard deviation): about what the DH parameters of a serial industrial arm are off by when it
#: leaves the factory (calibration studies of 6-axis arms identify length errors of a few tenths of a
#: millimetre and angle errors of a few hundredths of a degree). Checked on two kinds of truth: the
#: random robots of the benchmarks (uniform +-0.3 mm, +-0.05 deg: sd 0.17 mm, 0.029 deg) and the
#: paper's Table 1 (up to 0.6 mm, 0.07 deg); a robot file's [prior] or --prior sets other values
DEFAULT_PRIOR_LENGTH_MM = 0.2
DEFAULT_PRIOR_ANGLE_DEG = 0.03
#: posterior/prior standard deviation at or above which the prior, not the data, determines a parameter
PRIOR_DETERMINED = 0.9
#: ... and at or below which the data alone determine it (between: data and prior together)
DATA_DETERMINED = 0.5


@dataclass(frozen=True)
class Prior:
    """Zero-mean Gaussian prior on each robot parameter's deviation from nominal (file units).

    length_mm: sd of every a and d [mm]; angle_deg: sd of every alpha, theta, beta [deg];
    per_parameter: overrides by name (mm for a/d, deg for angles); source: where it came from."""

    length_mm: float = DEFAULT_PRIOR_LENGTH_MM
    angle_deg: float = DEFAULT_PRIOR_ANGLE_DEG
    per_parameter: tuple[tuple[str, float], ...] = ()
    source: str = "perigon's defaults"

    def sd(self, nominal: RobotModel) -> np.ndarray:
        """(5n,) standard deviations in vector order, natural units (mm, rad)."""
        over = dict(self.per_parameter)
        out = []
        for name in nominal.param_names():
            length = nominal.is_length(name)
            v = over.get(name, self.length_mm if length else self.angle_deg)
            out.append(v if length else math.radians(v))
        return np.array(out)

    def describe(self) -> str:
        text = f"{self.length_mm:g} mm for lengths, {self.angle_deg:g} deg for angles"
        if self.per_parameter:
            text += "; " + ", ".join(f"{n} {v:g}" for n, v in self.per_parameter)
        return f"{text} ({self.source})"

    def as_dict(self) -> dict:
        return {"length_mm": self.length_mm, "angle_deg": self.angle_deg, **dict(self.per_parameter),
                "source": self.source}


def resolve_prior(spec: str | None, nominal: RobotModel) -> Prior | None:
    """The prior for a calibration: ``None``/``"default"`` -> the robot file's [prior] over perigon's
    defaults; ``"none"`` -> no prior (hard parameter selection); ``"L,A"`` -> every length L mm and
    every angle A deg (per-parameter entries of the robot file kept)."""
    file_prior = dict(nominal.prior)
    per = tuple(sorted((k, v) for k, v in file_prior.items() if k not in ("length_mm", "angle_deg")))
    if spec is None or spec == "default":
        if file_prior:
            return Prior(file_prior.get("length_mm", DEFAULT_PRIOR_LENGTH_MM),
                         file_prior.get("angle_deg", DEFAULT_PRIOR_ANGLE_DEG), per,
                         "the robot file's [prior] over perigon's defaults")
        return Prior()
    if spec == "none":
        return None
    parts = [p.strip() for p in str(spec).split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 2 or not all(math.isfinite(v) and v > 0 for v in vals):
        raise InputError(f"--prior: give none, default, or LENGTH_MM,ANGLE_DEG (two positive numbers, e.g. "
                         f"0.2,0.03), got {spec!r}")
    return Prior(vals[0], vals[1], per, "--prior")


def prior_vector(problem: "Problem", prior: Prior | None) -> np.ndarray | None:
    """(n,) prior sd of every problem column (inf for nuisance columns), or None without a prior."""
    if prior is None:
        return None
    out = np.full(problem.n, np.inf)
    o = problem.offsets[ROBOT]
    out[o:o + problem.robot.size] = prior.sd(problem.nominal)
    return out


def determined_by(posterior_sd: float, prior_sd: float) -> str:
    """"data", "data and prior" or "prior", from the ratio of posterior to prior sd."""
    if not math.isfinite(prior_sd):
        return "data"
    ratio = posterior_sd / prior_sd if math.isfinite(posterior_sd) else 1.0
    if ratio >= PRIOR_DETERMINED:
        return "prior"
    return "data" if ratio <= DATA_DETERMINED else "data and prior"


def robot_block(nominal: RobotModel, free_names: Sequence[str]) -> Block:
    names = nominal.param_names()
    units = ["mm" if nominal.is_length(n) else "rad" for n in names]
    typical = np.array([TYPICAL_LENGTH_MM if u == "mm" else TYPICAL_ANGLE_RAD for u in units])
    listed = set(free_names)
    free = np.array([n in listed for n in names])
    return Block(ROBOT, names, nominal.vector(), units, free, typical, "robot kinematic parameters")


def default_candidates(nominal: RobotModel) -> list[str]:
    """a, alpha, d, theta of every joint, plus Hayati's beta_j where axis j+1 is (nearly) parallel to
    axis j (standard DH: alpha_j ~ 0; modified DH: alpha_{j+1} ~ 0), where DH is ill-conditioned.
    A URDF-born model says its own (`UrdfModel.default_candidates`)."""
    own = getattr(nominal, "default_candidates", None)
    if own is not None:
        return own()
    n = nominal.n_joints
    names = [f"{k}{j + 1}" for k in ("a", "alpha", "d", "theta") for j in range(n)]
    alpha = nominal.params[:, 1]
    for j in range(n - 1):
        parallel = abs(math.sin(alpha[j])) < 0.02 if nominal.convention == "dh" else abs(math.sin(alpha[j + 1])) < 0.02
        if parallel:
            names.append(f"beta{j + 1}" if nominal.convention == "dh" else f"beta{j + 2}")
    return names


@dataclass
class Problem:
    """Stacked constraints over the robot block and the nuisance blocks they own.

    Blocks are the constraints' own Block objects (one object, one unknown); each gets a display
    name, its own name unless two distinct blocks share it, then ``kind[i].name`` with i the
    owning constraint's index among the constraints of its kind (``wire[0].anchor``)."""

    nominal: RobotModel
    constraints: list
    candidates: list[str]

    def __post_init__(self) -> None:
        self.robot = robot_block(self.nominal, self.candidates)
        blocks, owner = [self.robot], {}
        kind_index: dict[int, int] = {}
        seen_kinds: dict[str, int] = {}
        for c in self.constraints:
            kind = getattr(c, "kind", type(c).__name__)
            kind_index[id(c)] = seen_kinds.get(kind, 0)
            seen_kinds[kind] = kind_index[id(c)] + 1
            for b in c.blocks():
                if not any(b is other for other in blocks):
                    blocks.append(b)
                    owner[id(b)] = (kind, kind_index[id(c)])
        counts: dict[str, int] = {}
        for b in blocks[1:]:
            counts[b.name] = counts.get(b.name, 0) + 1
        self.display = {id(self.robot): ROBOT}
        for b in blocks[1:]:
            kind, i = owner[id(b)]
            self.display[id(b)] = b.name if counts[b.name] == 1 else f"{kind}[{i}].{b.name}"
        if len(set(self.display.values())) != len(blocks):
            raise ValueError("two parameter blocks of one constraint kind share a name")
        self.blocks = blocks
        self.offsets: dict[str, int] = {}
        self._offset: dict[int, int] = {}
        start = 0
        for b in blocks:
            self.offsets[self.display[id(b)]] = start
            self._offset[id(b)] = start
            start += b.size
        self.n = start
        self.x0 = np.concatenate([b.x0 for b in blocks])
        self.typical = np.concatenate([b.typical for b in blocks])
        self.free0 = np.concatenate([b.free for b in blocks])
        self.names = [n for b in blocks for n in b.names]
        self.units = [u for b in blocks for u in b.units]
        self.block_of = [self.display[id(b)] for b in blocks for _ in b.names]
        self.sigma = np.concatenate([c.sigma() for c in self.constraints]) if self.constraints else np.zeros(0)
        self.row_slices = []
        r0 = 0
        for c in self.constraints:
            m = c.sigma().size
            self.row_slices.append(slice(r0, r0 + m))
            r0 += m
        self.m = r0
        #: every row's sigma is 1 (constraints that whiten themselves): nothing to divide
        self._unit_sigma = bool(np.all(self.sigma == 1.0))
        self._last: tuple | None = None
        self._robot_last: tuple | None = None
        #: (x bytes, the state cache) of the last evaluation, if it was of residuals only (its
        #: constraints' intermediate values: O(m) numbers, never a Jacobian)
        self._carried: tuple | None = None

    def name_of(self, block) -> str:
        """The display name of a Block (``ROBOT`` for the robot)."""
        return ROBOT if block is ROBOT or block is self.robot else self.display[id(block)]

    def values(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Every block's values by display name."""
        return {self.display[id(b)]: x[self._offset[id(b)]:self._offset[id(b)] + b.size] for b in self.blocks}

    def state_values(self, x: np.ndarray) -> dict:
        """Every block's values keyed as the constraints look them up: Block objects, and ``ROBOT``."""
        out = {b: x[self._offset[id(b)]:self._offset[id(b)] + b.size] for b in self.blocks[1:]}
        out[ROBOT] = x[:self.robot.size]
        return out

    def nulls(self) -> dict[str, tuple[str, str]]:
        """Robot parameters that every constraint is blind to: name -> (what it does, why it is not
        seen), in the words of the first constraint that names it."""
        if not self.constraints:
            return {}
        per = [{nl.parameter: nl for nl in c.nulls(self.nominal)} if hasattr(c, "nulls") else {}
               for c in self.constraints]
        common = set(per[0]).intersection(*per[1:])
        return {name: (per[0][name].what, per[0][name].why) for name in common}

    def scale_words(self) -> str | None:
        """Why a uniform scale of the robot would go unseen, if a constraint says (``scale_why``)."""
        for c in self.constraints:
            words = getattr(c, "scale_why", None)
            if words:
                return words
        return None

    def evaluate(self, x: np.ndarray, jacobian: bool = True, whiten: bool = True,
                 robot_jacobian: bool = True, columns: np.ndarray | None = None,
                 out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Whitened residuals (m,) and Jacobian (m, n) w.r.t. every element of every block
        (``robot_jacobian=False``: the robot's columns left zero, for a solve that holds the robot).

        A constraint whose rows are correlated in small groups (a pose's two in-plane components)
        whitens them itself through its ``whiten`` method; the others are divided by ``sigma()``.
        ``whiten=False``: each constraint's raw rows, in its own unit. ``columns`` (p,) ascending
        column indices: the Jacobian holds only those (m, p), written into ``out`` if given, so that
        a solve over a few columns of a long session never makes the whole (m, n) matrix.

        The last evaluation of a small problem is kept (copies are handed out): a calibration asks
        for the same point twice in a row (the selection at the solver's start, then the solver)."""
        key = (np.asarray(x, dtype=float).tobytes(), whiten)
        last = self._last
        if last is not None and last[0] == key and (not jacobian or (last[2] is not None and
                                                                     (last[3] or not robot_jacobian))):
            jac = None
            if jacobian:
                if columns is None:
                    jac = last[2].copy()
                    if not robot_jacobian:
                        jac[:, :self.robot.size] = 0.0
                else:                       # only the columns asked for are copied out
                    jac = np.take(last[2], columns, axis=1, out=out)
                    if not robot_jacobian:
                        jac[:, np.asarray(columns) < self.robot.size] = 0.0
            return last[1].copy(), jac
        r, jac = self._evaluate(x, jacobian, whiten, robot_jacobian, columns, out)
        if columns is None and self.m * self.n <= MEMO_ELEMENTS:
            self._last = (key, r.copy(), None if jac is None else jac.copy(), robot_jacobian)
        return r, jac

    def _evaluate(self, x: np.ndarray, jacobian: bool, whiten: bool, robot_jacobian: bool,
                  columns: np.ndarray | None = None,
                  out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        vals = self.state_values(x)
        # a Jacobian asked for where the residuals were just evaluated (the solver's accepted points)
        # starts from what that evaluation's constraints kept in its cache (spots, station points)
        x_key = np.asarray(x, dtype=float).tobytes()
        carried, self._carried = self._carried, None
        cache = carried[1] if carried is not None and carried[0] == x_key else {}
        del carried                     # an unused earlier one is not held through this evaluation
        if not jacobian:
            self._carried = (x_key, cache)
        state = State(robot=self._robot_model(vals[ROBOT]), values=vals, want_jacobian=jacobian,
                      robot_jacobian=robot_jacobian, cache=cache)
        r = np.empty(self.m)
        jac = place = None
        if jacobian:
            width = self.n if columns is None else len(columns)
            jac = np.empty((self.m, width)) if out is None else out
            jac[...] = 0.0
            place = np.arange(self.n)                   # each problem column's place in the Jacobian
            if columns is not None:
                place = np.full(self.n, -1)
                place[columns] = np.arange(width)
        for c, rows in zip(self.constraints, self.row_slices):
            rc, jc = c.evaluate(state)
            own = whiten and hasattr(c, "whiten")
            r[rows] = c.whiten(rc) if own else rc
            if jacobian:
                part = jac[rows]
                for key, block_jac in jc.items():
                    o = 0 if key is ROBOT or key == ROBOT else self._offset[id(key)]
                    to = place[o:o + block_jac.shape[1]]
                    kept = to >= 0
                    if to.size and kept.all():
                        part[:, to[0]:to[-1] + 1] = block_jac
                    elif kept.any():
                        part[:, to[kept]] = block_jac[:, kept]
                if own:             # whitening is linear and acts on each column alone: all blocks at once
                    part[...] = c.whiten(part)
        if whiten and not self._unit_sigma:
            r /= self.sigma
            if jacobian:
                jac /= self.sigma[:, None]
        return r, jac

    def _robot_model(self, vec: np.ndarray) -> RobotModel:
        """The nominal model with the robot block's values ``vec`` (mm, rad); the last one is kept: a
        solve over the nuisance blocks alone evaluates one robot many times."""
        key = vec.tobytes()
        if self._robot_last is None or self._robot_last[0] != key:
            self._robot_last = (key, self.nominal.with_vector(vec))
        return self._robot_last[1]

    def raw_residuals(self, x: np.ndarray) -> list[np.ndarray]:
        """Unwhitened residuals per constraint, in each constraint's unit."""
        r, _ = self.evaluate(x, jacobian=False, whiten=False)
        return [r[s] for s in self.row_slices]

    def whiten_raw(self, raw: np.ndarray) -> np.ndarray:
        """The whitened residuals (m,) of raw ones (m,) from ``evaluate(x, whiten=False)``: the rows
        ``evaluate(x)`` gives, without evaluating the constraints a second time."""
        r = raw.copy()
        for c, rows in zip(self.constraints, self.row_slices):
            if hasattr(c, "whiten"):
                r[rows] = c.whiten(r[rows])
        return r / self.sigma


# ---------------------------------------------------------------------- identifiability


@dataclass
class Selection:
    kept: np.ndarray                 # (n,) bool over all problem columns
    pivots: dict[str, float]         # name -> unique signal of a typical error, noise sigmas
    dropped: list[tuple[str, str]]   # (name, reason in words)
    directions: list[tuple[str, str]]  # unidentifiable combinations (e.g. uniform scale), reasons
    threshold: float
    singular_values: np.ndarray      # of the scaled Jacobian over the candidate columns
    #: robot parameter -> why the data cannot determine it (the cause alone, without what is done about it)
    causes: dict[str, str] = field(default_factory=dict)


def identifiable(design: np.ndarray, threshold: float = DEFAULT_THRESHOLD,
                 scale_ref: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """perigon's one meaning of *identifiable*, used by the parameter selection, the planner and the
    reports: QR with column pivoting of a whitened design matrix whose columns are scaled by a
    typical error (and from which whatever the other free unknowns can mimic has been projected
    out). The pivot |R_kk| is the signal, in noise sigmas, that a typical error of column k produces
    beyond what the columns chosen before it can; a column is identifiable when it is at least
    ``threshold`` (and not round-off: 1e-9 of ``scale_ref``, the largest column norm by default).

    Returns (pivot order, pivot of each position in that order, identifiable mask in column order)."""
    from scipy.linalg import qr

    n = design.shape[1]
    if n == 0:
        return np.zeros(0, dtype=int), np.zeros(0), np.zeros(0, dtype=bool)
    _, r, perm = qr(design, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r))
    if diag.size < n:
        diag = np.concatenate((diag, np.zeros(n - diag.size)))
    ref = float(np.linalg.norm(design, axis=0).max()) if scale_ref is None else scale_ref
    kept = np.zeros(n, dtype=bool)
    kept[perm] = (diag >= threshold) & (diag > 1e-9 * ref)
    return perm, diag, kept


def identifiable_from_information(information: np.ndarray, threshold: float = DEFAULT_THRESHOLD):
    """`identifiable` for a problem given by its information matrix J^T J (scaled, whitened): the
    pivots of the QR of J are those of its Cholesky factor's."""
    p = information.shape[0]
    ref = max(float(np.max(np.diag(information))), 1e-300)
    root = np.linalg.cholesky(information + 1e-12 * ref * np.eye(p)).T
    return identifiable(root, threshold, scale_ref=float(np.sqrt(ref)))


def directions_determined(information: np.ndarray, threshold: float = DEFAULT_THRESHOLD) -> int:
    """How many independent combinations the data determine: singular values of the scaled,
    whitened design matrix (square roots of the information's eigenvalues) of at least ``threshold``."""
    return int(np.sum(np.sqrt(np.clip(np.linalg.eigvalsh(information), 0.0, None)) >= threshold))


def select_parameters(problem: Problem, x: np.ndarray | None = None, *, threshold: float = DEFAULT_THRESHOLD,
                      forced: Sequence[str] | None = None) -> Selection:
    """Choose the identifiable free parameters at ``x`` (default: the nominal start).

    ``forced``: robot parameter names the user listed explicitly. They face the same test as any
    candidate: one the data cannot determine is held at its nominal value (never left free to
    wander along a null direction) and the reason says that it was listed. The physical reasons come
    from the constraints (`Problem.nulls`)."""
    js, free, is_robot, kept, pivots, dropped, scale_ref = _select_nuisance(problem, x, threshold)
    # 2. robot parameters, with the kept nuisance part projected out
    base = js[:, kept]
    if base.shape[1]:
        qb, _ = np.linalg.qr(base)
        resid = js - qb @ (qb.T @ js)
    else:
        resid = js
    rob = np.flatnonzero(free & is_robot)
    forced_set = set(forced or [])
    perm, diag, ok = identifiable(resid[:, rob], threshold, scale_ref)
    for p, d in zip(perm, diag):
        k = rob[p]
        name = problem.names[k]
        pivots[name] = float(d)
        if ok[p]:
            kept[k] = True
    kept_rob = [k for k in rob if kept[k]]
    absorbing = np.flatnonzero(kept & ~is_robot)
    causes: dict[str, str] = {}
    nulls = problem.nulls()
    for k in rob:
        if kept[k]:
            continue
        cause = _reason(problem, js, resid, k, kept_rob, pivots, threshold, nulls, absorbing)
        causes[problem.names[k]] = cause
        if problem.names[k] in forced_set:
            reason = ("you listed it, but it is NOT identifiable from these data, so it is held at "
                      f"nominal: {cause}")
        else:
            reason = f"{cause}; held at nominal"
        dropped.append((problem.names[k], reason))
    directions = _null_directions(problem, resid, threshold)
    sv = np.linalg.svd(js[:, free], compute_uv=False) if free.any() else np.zeros(0)
    return Selection(kept=kept, pivots=pivots, dropped=dropped,
                     directions=directions, threshold=threshold, singular_values=sv, causes=causes)


def select_nuisance(problem: Problem, x: np.ndarray | None = None, *, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """(n,) bool: the free nuisance columns the data determine at ``x`` (default: the nominal
    start): the nuisance part of `select_parameters` (the same test, the same answer), without
    the robot parameters and their words, for a step that fits the nuisance alone."""
    return _select_nuisance(problem, x, threshold)[3]


def _select_nuisance(problem: Problem, x: np.ndarray | None, threshold: float):
    """The first step of `select_parameters`: the scaled triangular factor of the Jacobian at x and
    the nuisance blocks chosen first. Returns (js, free, is_robot, kept, pivots, dropped, scale_ref)."""
    x = problem.x0 if x is None else x
    _, jac = problem.evaluate(x)
    jac *= problem.typical[None, :]
    # every quantity below (pivots, projections, signals) depends only on J^T J: work on the
    # triangular factor of J (n rows) instead of J itself (m rows, a session's many poses)
    js = np.linalg.qr(jac, mode="r") if jac.shape[0] > jac.shape[1] else jac
    del jac
    free = problem.free0.copy()
    is_robot = np.array([b == ROBOT for b in problem.block_of])
    kept = np.zeros(problem.n, dtype=bool)
    pivots: dict[str, float] = {}
    dropped: list[tuple[str, str]] = []
    col_norm = np.linalg.norm(js, axis=0)
    scale_ref = col_norm[free].max() if free.any() else 1.0
    # 1. nuisance blocks first
    nuis = np.flatnonzero(free & ~is_robot)
    perm, diag, ok = identifiable(js[:, nuis], threshold, scale_ref)
    for p, d in zip(perm, diag):
        k = nuis[p]
        pivots[problem.names[k]] = float(d)
        if ok[p]:
            kept[k] = True
        else:
            dropped.append((problem.names[k], _nuisance_reason(problem.names[k], d, threshold)))
    return js, free, is_robot, kept, pivots, dropped, scale_ref


def _nuisance_reason(name: str, pivot: float, threshold: float) -> str:
    if pivot < 1e-9:
        return "no measurement in this data set depends on it; held at its starting value"
    return (f"weakly determined: a typical error of it changes the residuals by only {pivot:.2g} noise "
            f"sigma (threshold {threshold:g}); held at its starting value")


def _reason(problem: Problem, js, resid, k, kept_rob, pivots, threshold, nulls, absorbing=()) -> str:
    """Words for why robot parameter column k was left out.

    ``js``: scaled whitened Jacobian; ``resid``: the same with the kept nuisance columns
    ``absorbing`` projected out; the pivot is what is left after the robot parameters chosen
    before it too. A parameter whose effect the nuisance unknowns reproduce (the free anchor of a
    distance sensor follows a rigid motion of the arm; the laser offset is the same thing as a6 for
    a beam) is said to be absorbed by the blocks that carry that reproduction."""
    name = problem.names[k]
    nominal = problem.nominal
    total = float(np.linalg.norm(js[:, k]))
    after_nuisance = float(np.linalg.norm(resid[:, k]))
    unique = pivots[name]
    known = nulls.get(name)
    if known:
        # the physics says these measurements cannot see it (any numerical signal left at the
        # starting point is a first-order effect of the starting residuals, gone at the solution)
        return f"{known[0]}; {known[1]}"
    if total < NO_EFFECT_SIGMA:
        return "changes no measured quantity in this data set; it cannot be identified from it"
    if after_nuisance < 1e-2 * total:
        blocks: list[str] = []
        if len(absorbing):
            coef, *_ = np.linalg.lstsq(js[:, absorbing], js[:, k], rcond=None)
            contrib = np.abs(coef) * np.linalg.norm(js[:, absorbing], axis=0)
            blocks = sorted({problem.block_of[absorbing[i]] for i in np.flatnonzero(contrib > 1e-3 * total)})
        what = ", ".join(blocks) if blocks else "nuisance unknowns"
        return (f"its effect is reproduced by the estimated {what}; it cannot be separated from "
                f"{'it' if len(blocks) == 1 else 'them'}")
    # dependent on kept parameters: which ones mimic it?
    if kept_rob:
        coef, *_ = np.linalg.lstsq(resid[:, kept_rob], resid[:, k], rcond=None)
        contrib = np.abs(coef) * np.linalg.norm(resid[:, kept_rob], axis=0)
        top = [problem.names[kept_rob[i]] for i in np.argsort(contrib)[::-1][:2] if contrib[i] > 1e-3 * after_nuisance]
    else:
        top = []
    like = ", ".join(top) if top else "the other parameters"
    if unique < 1e-3 * after_nuisance:
        parallel = _parallel_pair(nominal, name)
        if parallel and nominal.convention == "urdf":
            return f"{parallel}; it cannot be told apart from {like}"
        if parallel:
            return (f"{parallel}: a shift along their common axis is the same whichever joint carries it; "
                    f"it cannot be told apart from {like}")
        return f"its effect is (almost exactly) a combination of {like} in this data set; it cannot be separated"
    return (f"weakly determined: a typical error of it leaves only {unique:.2g} noise sigma of signal that "
            f"{like} cannot produce (threshold {threshold:g})")


def _parallel_pair(nominal: RobotModel, name: str) -> str | None:
    merged = getattr(nominal, "merged_words", None)
    if merged is not None:                    # a URDF-born model names its own redundancies
        return merged(name)
    if not name.startswith("d") or not name[1:].isdigit():
        return None
    j = int(name[1:]) - 1
    alpha = nominal.params[:, 1]
    for jj in range(nominal.n_joints - 1):
        par = abs(math.sin(alpha[jj])) < 0.02 if nominal.convention == "dh" else abs(math.sin(alpha[jj + 1])) < 0.02
        if par and j in (jj, jj + 1):
            return f"joints {jj + 1} and {jj + 2} are parallel (d{jj + 1} and d{jj + 2})"
    return None


def _null_directions(problem: Problem, js: np.ndarray, threshold: float = DEFAULT_THRESHOLD) -> list[tuple[str, str]]:
    """Unidentifiable combinations worth naming: the uniform scale of all lengths.

    ``js``: the scaled Jacobian with the kept nuisance columns projected out (what they can mimic
    is not signal).

    The scale direction is every robot length (a, d) grown in proportion, sized so that the longest
    grows by one typical length error; it is reported when its whitened signal is below the
    threshold, like a single parameter would be, in the words of the constraint that cannot see it."""
    out = []
    lengths = np.array([problem.nominal.is_length(n) and b == ROBOT for n, b in zip(problem.names, problem.block_of)])
    v = np.where(lengths, problem.x0, 0.0)
    if not np.any(v):
        return out
    v = v * (TYPICAL_LENGTH_MM / np.abs(v).max()) / problem.typical     # in scaled variables
    signal = float(np.linalg.norm(js @ v))
    if signal < threshold:
        why = problem.scale_words() or "no measurement here fixes the scale"
        out.append(("uniform scale", "scaling every length (a, d) of the robot by the same factor changes "
                    f"these measurements by only {signal:.2g} noise sigma: {why}"))
    return out


def parse_params(spec: str, nominal: RobotModel) -> tuple[str, list[str] | None]:
    """``auto`` -> ("auto", None); ``paper`` -> eq. (12); otherwise an explicit comma list."""
    if spec == "auto":
        return "auto", None
    if spec == "paper":
        if nominal.convention not in ("dh", "mdh"):
            raise InputError("--params paper (eq. 12) names DH parameters; this robot is URDF-born: use auto or "
                             f"a list of {nominal.names_hint()}")
        if nominal.n_joints != 6:
            raise InputError("--params paper (eq. 12) is defined for 6-joint robots")
        return "paper", list(PAPER_PARAMS)
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        raise InputError("--params: give auto, paper or a comma-separated list such as a1,alpha2,d3")
    valid = set(nominal.param_names())
    for n in names:
        if n not in valid:
            raise InputError(f"--params: unknown parameter {n!r}; names are {nominal.names_hint()}")
    if len(set(names)) != len(names):
        raise InputError("--params: a parameter is listed twice")
    return "list", names


# ---------------------------------------------------------------------- solving


@dataclass
class Solution:
    x: np.ndarray
    free: np.ndarray
    std: np.ndarray           # (n,) NaN where not free; the posterior one where a prior is used
    covariance: np.ndarray    # (p, p) over free columns, natural units (posterior where a prior is used)
    correlation: np.ndarray
    iterations: int
    n_evaluations: int
    converged: bool
    status: int
    message: str
    residual_rms_whitened: float
    sigma_hat: float          # estimated scale of the whitened residual (1 = as the noise model says)
    cost: float
    #: (n,) prior standard deviation of every column (natural units), inf where there is none
    prior_sd: np.ndarray | None = None


@blas.one_thread                      # small problems: a second BLAS thread only adds jitter
def solve(problem: Problem, free: np.ndarray, *, x0: np.ndarray | None = None, loss: str = "linear",
          f_scale: float = 1.0, max_nfev: int = 200, prior_sd: np.ndarray | None = None,
          consider: tuple[tuple[int, float], ...] = ()) -> Solution:
    """Least squares over the ``free`` columns, from ``x0`` (default: the problem's start).

    ``prior_sd`` (n,): standard deviation of a zero-mean Gaussian prior on each column's deviation
    from the problem's nominal start ``problem.x0`` (natural units; inf or None: no prior). Each
    free column with a finite prior adds the row (x_k - x0_k) / sd_k to the whitened residuals, so
    the solution is the posterior mode (maximum a posteriori), and the covariance is the posterior
    one, (J^T J / sigma_hat^2 + diag(1 / sd^2))^-1, with sigma_hat^2 the data residual's scale over
    its effective degrees of freedom.

    ``consider``: (column, sd) pairs of held columns known only to within sd (natural units), such as
    the plate radius: the estimate moves with their error by s = -C J^T j_c / sigma_hat^2 per unit (C
    the covariance above, j_c the column's whitened data derivative), and the covariance carries it,
    C + sd^2 s s^T (a "consider" covariance: the held value is not estimated, its doubt is counted)."""
    from scipy.optimize import least_squares

    x_start = problem.x0.copy() if x0 is None else x0.copy()
    idx = np.flatnonzero(free)
    psd = np.full(idx.size, np.inf) if prior_sd is None else np.asarray(prior_sd, dtype=float)[idx]
    has_prior = np.isfinite(psd)
    pri = np.flatnonzero(has_prior)
    s = np.where(has_prior, psd, problem.typical[idx])
    # prior rows in scaled variables z (x = x_start + z s): (x_start - x0 + z s) / sd
    prior_offset = (x_start[idx] - problem.x0[idx])[pri] / psd[pri]
    prior_gain = s[pri] / psd[pri]
    cache: dict = {}
    # a solve that holds the robot (the nuisance fitted alone) never needs the arm's parameter Jacobian
    robot_free = bool(free[:problem.robot.size].any())
    weight = [1.0]          # the prior rows' weight: sigma_hat where the data scatter more than declared

    def full(z: np.ndarray) -> np.ndarray:
        x = x_start.copy()
        x[idx] = x_start[idx] + z * s
        return x

    def with_prior(r: np.ndarray, z: np.ndarray) -> np.ndarray:
        r = robust_residuals(r, loss, f_scale)[0]
        if not pri.size:
            return r
        return np.concatenate((r, weight[0] * (prior_offset + prior_gain * z[pri])))

    def fun(z):
        # residuals only: the solver tries points it may reject; the Jacobian is asked for at
        # accepted points, where `jac` computes both at once
        key = z.tobytes()
        if cache.get("key") == key:
            return with_prior(cache["r"], z)
        r, _ = problem.evaluate(full(z), jacobian=False)
        return with_prior(r, z)

    def jac(z):
        # the Jacobian of the free columns, scaled, with the prior's rows below, built in one array
        # (a long session's m rows are the memory: no second copy of them is made here)
        key = z.tobytes()
        if cache.get("key") != key or cache.get("j") is None:
            cache.pop("j", None)                        # the previous Jacobian is not needed any more
            j = np.empty((problem.m + pri.size, idx.size))
            r, _ = problem.evaluate(full(z), jacobian=True, robot_jacobian=robot_free, columns=idx,
                                    out=j[:problem.m])
            j[:problem.m] *= s[None, :]
            if loss != "linear":
                j[:problem.m] *= robust_residuals(r, loss, f_scale)[1][:, None]
            cache.update(key=key, r=r, j=j)
        j = cache["j"]
        if pri.size:
            j[problem.m:] = 0.0
            j[problem.m + np.arange(pri.size), pri] = weight[0] * prior_gain
        return j

    def data_factor(z, robust: bool):
        """(R, r): the triangular factor (p, p) of the free columns' whitened data Jacobian in natural
        units (robust-weighted with ``robust``), and the data residuals, at z; from the Jacobian the
        solver last asked for when it was at z, so that no second m-row matrix is made."""
        if cache.get("key") != z.tobytes() or cache.get("j") is None or (loss != "linear" and not robust):
            r, jz = problem.evaluate(full(z), jacobian=True, robot_jacobian=robot_free, columns=idx)
            jz *= s[None, :]
            if robust and loss != "linear":
                jz *= robust_residuals(r, loss, f_scale)[1][:, None]
        else:
            r, jz = cache["r"], cache["j"][:problem.m]
        rz = np.linalg.qr(jz, mode="r") if jz.shape[0] > jz.shape[1] else jz
        rr = robust_residuals(r, loss, f_scale)[0] if robust else r
        return rz / s[None, :], rr

    n_iter = 0
    last_pass = None        # (z, data factor, residuals, sigma_hat^2) of the last rescale pass
    if idx.size == 0:
        r, _ = problem.evaluate(x_start, jacobian=False)
        z = np.zeros(0)
        status, message, nfev, cost = 1, "no free parameters", 1, 0.5 * float(r @ r)
    else:
        # a robust loss acts on the data rows only (never on the prior's): `robust_residuals`
        method = "lm" if problem.m + pri.size >= idx.size else "trf"
        kwargs = {}
        z = np.zeros(idx.size)
        nfev = 0
        for _ in range(NOISE_RESCALE_PASSES if pri.size else 1):
            if method == "lm":
                z, status, message, f_ev, j_ev, cost = _levenberg_marquardt(fun, jac, z, max_nfev)
            else:
                res = least_squares(fun, z, jac=jac, method=method, xtol=SOLVER_TOL, ftol=SOLVER_TOL,
                                    gtol=SOLVER_TOL, max_nfev=max_nfev, x_scale=1.0, **kwargs)
                z, status, message = res.x, int(res.status), str(res.message)
                f_ev, j_ev, cost = int(res.nfev), res.njev, float(res.cost)
            nfev += f_ev
            n_iter += int(j_ev) if j_ev is not None else f_ev
            if not pri.size:
                break
            # empirical Bayes: where the data scatter more than the noise model says (sigma_hat > 1),
            # weigh them by the scatter they show, i.e. the prior by sigma_hat, and solve again
            rf, rr = data_factor(z, robust=True)
            precision = np.zeros(idx.size)
            precision[pri] = 1.0 / psd[pri] ** 2
            sigma2 = _noise_scale(rf, precision, rr, problem.m)
            # without a robust loss the data factor and scale at the final z are these ones again
            last_pass = (z.tobytes(), rf, rr, sigma2) if loss == "linear" else None
            new = max(1.0, math.sqrt(sigma2))
            if abs(new - weight[0]) <= 0.01 * weight[0]:
                break
            weight[0] = new
    x = full(z)
    if last_pass is not None and last_pass[0] == z.tobytes():
        rf, r = last_pass[1], last_pass[2]
    elif idx.size:
        rf, r = data_factor(z, robust=False)
        last_pass = None
    else:
        r, _ = problem.evaluate(x, jacobian=False)
    precision = np.zeros(idx.size)
    precision[pri] = 1.0 / psd[pri] ** 2
    std = np.full(problem.n, np.nan)
    cov = np.zeros((idx.size, idx.size))
    corr = np.zeros((idx.size, idx.size))
    sigma2 = float(r @ r) / max(problem.m - idx.size, 1)
    if idx.size:
        if last_pass is not None:
            sigma2 = last_pass[3]
            cov = _posterior_covariance(rf, precision, sigma2)
        else:
            cov, sigma2 = _covariance(rf, precision, r, problem.m)
        cov = cov + _considered(problem, x, idx, cov, sigma2, consider, loss, f_scale)
        d = np.sqrt(np.maximum(np.diag(cov), 0.0))
        std[idx] = d
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(d, d)
    converged = status > 0 and bool(np.all(np.isfinite(x)))
    full_prior = np.full(problem.n, np.inf)
    full_prior[idx] = psd
    return Solution(x=x, free=free.copy(), std=std, covariance=cov, correlation=corr, iterations=n_iter,
                    n_evaluations=nfev, converged=converged, status=status, message=message,
                    residual_rms_whitened=float(np.sqrt(np.mean(r ** 2))), sigma_hat=math.sqrt(sigma2), cost=cost,
                    prior_sd=full_prior)


#: MINPACK's termination codes (info) -> (status, message) as scipy.optimize.least_squares words them
_MINPACK_STATUS = {
    1: (2, "`ftol` termination condition is satisfied."),
    2: (3, "`xtol` termination condition is satisfied."),
    3: (4, "Both `ftol` and `xtol` termination conditions are satisfied."),
    4: (1, "`gtol` termination condition is satisfied."),
    5: (0, "The maximum number of function evaluations is exceeded."),
}


def _levenberg_marquardt(fun, jac, z0: np.ndarray, max_nfev: int):
    """MINPACK's lmder (scipy.optimize.leastsq) with unit variable scaling, the iteration
    ``least_squares(method="lm", x_scale=1.0)`` runs, without its per-call wrapping of every
    evaluation. Returns (z, status, message, nfev, njev, cost) in least_squares' terms."""
    from scipy.optimize import leastsq

    z, _, info, message, ier = leastsq(fun, z0, Dfun=jac, full_output=True, ftol=SOLVER_TOL, xtol=SOLVER_TOL,
                                       gtol=SOLVER_TOL, maxfev=max_nfev, factor=100.0, diag=np.ones(z0.size))
    status, words = _MINPACK_STATUS.get(int(ier), (-1, f"MINPACK stopped: {message}"))
    f = info["fvec"]
    z = np.atleast_1d(np.asarray(z, dtype=float))
    return z, status, words, int(info["nfev"]), int(info["njev"]), 0.5 * float(f @ f)


def _considered(problem: Problem, x: np.ndarray, idx: np.ndarray, cov: np.ndarray, sigma2: float,
                consider, loss: str, f_scale: float) -> np.ndarray:
    """The covariance (p, p) the held ``consider`` columns add to the free ones' (see `solve`)."""
    out = np.zeros_like(cov)
    consider = [(int(c), float(sd)) for c, sd in consider if sd > 0 and not np.isin(c, idx)]
    if not consider:
        return out
    # the free columns and the considered ones only (ascending, as `Problem.evaluate` takes them)
    cols = np.union1d(idx, [c for c, _ in consider])
    r, jac = problem.evaluate(x, jacobian=True, columns=cols)
    if loss != "linear":
        jac *= robust_residuals(r, loss, f_scale)[1][:, None]
    jf = jac[:, np.searchsorted(cols, idx)]
    for col, sd in consider:
        s = -cov @ (jf.T @ jac[:, np.searchsorted(cols, col)]) / sigma2
        out += sd * sd * np.outer(s, s)
    return out


def refit(problem: Problem, x: np.ndarray, columns: np.ndarray, *, loss: str = "linear",
          f_scale: float = 1.0) -> np.ndarray:
    """x with the ``columns`` (bool (n,), nuisance unknowns only) fitted again to the data, everything
    else held: Gauss-Newton steps, evaluated without the arm's parameter Jacobian. For a nuisance
    fitted once already and moved only by a small change of the robot (the guard's), the problem is
    nearly linear in them and a step or two converge; a robust loss reweighs the rows at every step
    (iteratively reweighted least squares), which takes more."""
    x = x.copy()
    idx = np.flatnonzero(columns)
    if idx.size == 0:
        return x
    if np.any(idx < problem.robot.size):
        raise ValueError("refit fits nuisance unknowns only; the robot's columns are held")
    steps = REFIT_STEPS if loss == "linear" else REFIT_STEPS_ROBUST
    for _ in range(steps):
        # the refitted columns only: no (m, n) Jacobian made and whitened for a few of its columns
        r, jac = problem.evaluate(x, robot_jacobian=False, columns=idx)
        rr, weight = robust_residuals(r, loss, f_scale)
        step, *_ = np.linalg.lstsq(jac * weight[:, None], -rr, rcond=None)
        x[idx] += step
        if np.all(np.abs(step) <= 1e-10 * np.maximum(problem.typical[idx], np.abs(x[idx]))):
            break
    return x


LOSSES = ("linear", "soft_l1", "huber", "cauchy")
#: robust losses: rows beyond this many whitened sigmas are down-weighted
F_SCALE = 3.0


def robust_residuals(r: np.ndarray, loss: str, f_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Residuals whose squares are a robust cost, and their derivative with respect to r.

    For loss rho (SciPy's definitions, z = (r / f_scale)^2: soft_l1 2(sqrt(1 + z) - 1), huber z or
    2 sqrt(z) - 1 beyond 1, cauchy ln(1 + z)) the row r becomes sign(r) f_scale sqrt(rho(z)), whose
    square is the robust cost f_scale^2 rho(z). Applying this to the data rows only, instead of
    handing the loss to the solver, keeps the prior's rows Gaussian: a robust loss must down-weight
    outlying measurements, never the prior."""
    if loss == "linear":
        return r, np.ones_like(r)
    z = (r / f_scale) ** 2
    if loss == "soft_l1":
        rho, drho = 2.0 * (np.sqrt(1.0 + z) - 1.0), 1.0 / np.sqrt(1.0 + z)
    elif loss == "huber":
        big = z > 1.0
        rho = np.where(big, 2.0 * np.sqrt(np.maximum(z, 1.0)) - 1.0, z)
        drho = np.where(big, 1.0 / np.sqrt(np.maximum(z, 1.0)), 1.0)
    elif loss == "cauchy":
        rho, drho = np.log1p(z), 1.0 / (1.0 + z)
    else:
        raise ValueError(f"unknown loss {loss!r}; choose one of {', '.join(LOSSES)}")
    root = np.sqrt(rho)
    out = np.sign(r) * f_scale * root
    with np.errstate(invalid="ignore", divide="ignore"):
        deriv = np.where(root > 1e-8, drho * np.abs(r) / (f_scale * root), 1.0)
    return out, deriv


def _covariance(jf: np.ndarray, precision: np.ndarray, r: np.ndarray, m: int) -> tuple[np.ndarray, float]:
    """(Posterior) covariance of the free columns and the data residual's scale sigma_hat^2.

    jf: whitened data Jacobian (m, p) in natural units, or its triangular factor R (J = Q R: the
    same J^T J, the same result); ``m`` the number of data rows; precision: (p,) prior precision 1/sd^2 (0
    where there is no prior); r: whitened data residuals. sigma_hat^2 from `_noise_scale`;
    covariance from `_posterior_covariance`."""
    sigma2 = _noise_scale(jf, precision, r, m)
    return _posterior_covariance(jf, precision, sigma2), sigma2


def _noise_scale(jf: np.ndarray, precision: np.ndarray, r: np.ndarray, m: int) -> float:
    """sigma_hat^2 = |r|^2 / (m - p_eff), with p_eff = trace(J^T J (J^T J + P)^-1) the number of
    columns the data (not the prior) determine (arguments as `_covariance`)."""
    if np.any(precision > 0):
        # effective parameters, with the declared noise (sigma_hat = 1)
        u, sv, _ = np.linalg.svd(np.vstack((jf, np.diag(np.sqrt(precision)))), full_matrices=False)
        p_eff = float(np.sum(u[:jf.shape[0]] ** 2))
    else:
        p_eff = float(jf.shape[1])
    dof = max(m - p_eff, 1.0)
    return float(r @ r) / dof


def _posterior_covariance(jf: np.ndarray, precision: np.ndarray, sigma2: float) -> np.ndarray:
    """(J^T J / sigma_hat^2 + P)^-1, through an SVD of the stacked square-root system so that an
    exactly unseen direction without a prior gets no variance instead of an overflow."""
    a = np.vstack((jf / math.sqrt(max(sigma2, 1e-300)), np.diag(np.sqrt(precision))))
    _, sv, vt = np.linalg.svd(a, full_matrices=False)
    tiny = sv < sv.max() * 1e-12 if sv.size else np.zeros(0, bool)
    inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, sv) ** 2)
    return (vt.T * inv) @ vt
