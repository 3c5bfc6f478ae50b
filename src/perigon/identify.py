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
* `solve`: scipy.optimize.least_squares with the analytic Jacobian and variables scaled by their
  typical errors (mm and radians mixed), Levenberg-Marquardt for the linear loss, trust-region
  reflective for robust losses; standard deviations from sigma^2 (J^T J)^-1 with sigma^2 estimated
  from the whitened residual.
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
#: the parameter set of paper eq. (12)
PAPER_PARAMS = (["a1", "a2", "a3", "a4", "a5", "a6", "alpha1", "alpha2", "alpha3", "theta1", "theta2", "theta3",
                 "d1", "d3", "d4", "d5", "d6"])


def robot_block(nominal: RobotModel, free_names: Sequence[str]) -> Block:
    names = nominal.param_names()
    units = ["mm" if RobotModel.is_length(n) else "rad" for n in names]
    typical = np.array([TYPICAL_LENGTH_MM if u == "mm" else TYPICAL_ANGLE_RAD for u in units])
    free = np.array([n in set(free_names) for n in names])
    return Block(ROBOT, names, nominal.vector(), units, free, typical, "robot kinematic parameters")


def default_candidates(nominal: RobotModel) -> list[str]:
    """a, alpha, d, theta of every joint, plus Hayati's beta_j where axis j+1 is (nearly) parallel to
    axis j (standard DH: alpha_j ~ 0; modified DH: alpha_{j+1} ~ 0), where DH is ill-conditioned."""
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
    """Stacked constraints over the robot block and the nuisance blocks they declare."""

    nominal: RobotModel
    constraints: list
    candidates: list[str]
    block_free: dict[str, bool | Sequence[bool]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        blocks = [robot_block(self.nominal, self.candidates)]
        seen = {ROBOT}
        for c in self.constraints:
            for b in c.blocks():
                if b.name not in seen:
                    seen.add(b.name)
                    blocks.append(b)
        for name, free in self.block_free.items():
            for b in blocks:
                if b.name == name and name != ROBOT:
                    b.free = np.broadcast_to(np.asarray(free, dtype=bool), (b.size,)).copy()
        self.blocks = blocks
        self.offsets = {}
        start = 0
        for b in blocks:
            self.offsets[b.name] = start
            start += b.size
        self.n = start
        self.x0 = np.concatenate([b.x0 for b in blocks])
        self.typical = np.concatenate([b.typical for b in blocks])
        self.free0 = np.concatenate([b.free for b in blocks])
        self.names = [n for b in blocks for n in b.names]
        self.units = [u for b in blocks for u in b.units]
        self.block_of = [b.name for b in blocks for _ in b.names]
        self.sigma = np.concatenate([c.sigma() for c in self.constraints])
        self.row_slices = []
        r0 = 0
        for c in self.constraints:
            m = c.sigma().size
            self.row_slices.append(slice(r0, r0 + m))
            r0 += m
        self.m = r0

    def values(self, x: np.ndarray) -> dict[str, np.ndarray]:
        return {b.name: x[self.offsets[b.name]:self.offsets[b.name] + b.size] for b in self.blocks}

    def evaluate(self, x: np.ndarray, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Whitened residuals (m,) and Jacobian (m, n) w.r.t. every element of every block."""
        vals = self.values(x)
        state = State(robot=self.nominal.with_vector(vals[ROBOT]), values=vals, want_jacobian=jacobian)
        r = np.empty(self.m)
        jac = np.zeros((self.m, self.n)) if jacobian else None
        for c, rows in zip(self.constraints, self.row_slices):
            rc, jc = c.evaluate(state)
            r[rows] = rc
            if jacobian:
                for bname, block_jac in jc.items():
                    o = self.offsets[bname]
                    jac[rows, o:o + block_jac.shape[1]] = block_jac
        r /= self.sigma
        if jacobian:
            jac /= self.sigma[:, None]
        return r, jac

    def raw_residuals(self, x: np.ndarray) -> list[np.ndarray]:
        """Unwhitened residuals per constraint, in each constraint's unit."""
        r, _ = self.evaluate(x, jacobian=False)
        return [r[s] * self.sigma[s] for s in self.row_slices]


# ---------------------------------------------------------------------- identifiability


@dataclass
class Selection:
    kept: np.ndarray                 # (n,) bool over all problem columns
    pivots: dict[str, float]         # name -> unique signal of a typical error, noise sigmas
    dropped: list[tuple[str, str]]   # (name, reason in words)
    directions: list[tuple[str, str]]  # unidentifiable combinations (e.g. uniform scale), reasons
    threshold: float
    singular_values: np.ndarray      # of the scaled Jacobian over the candidate columns


def _pivoted(j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pivot order and |R_kk| of a QR with column pivoting."""
    from scipy.linalg import qr

    if j.shape[1] == 0:
        return np.zeros(0, dtype=int), np.zeros(0)
    _, r, perm = qr(j, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r))
    if diag.size < j.shape[1]:
        diag = np.concatenate((diag, np.zeros(j.shape[1] - diag.size)))
    return perm, diag


def select_parameters(problem: Problem, x: np.ndarray | None = None, *, threshold: float = DEFAULT_THRESHOLD,
                      forced: Sequence[str] | None = None, kinds: set[str] | None = None) -> Selection:
    """Choose the identifiable free parameters at ``x`` (default: the nominal start).

    ``forced``: robot parameter names the user listed explicitly. They face the same test as any
    candidate: one the data cannot determine is held at its nominal value (never left free to
    wander along a null direction) and the reason says that it was listed. ``kinds`` describes the
    constraint families (e.g. {"relative", "beam"}) for the explanations."""
    x = problem.x0 if x is None else x
    _, jac = problem.evaluate(x)
    js = jac * problem.typical[None, :]
    free = problem.free0.copy()
    is_robot = np.array([b == ROBOT for b in problem.block_of])
    kept = np.zeros(problem.n, dtype=bool)
    pivots: dict[str, float] = {}
    dropped: list[tuple[str, str]] = []
    col_norm = np.linalg.norm(js, axis=0)
    scale_ref = col_norm[free].max() if free.any() else 1.0
    # 1. nuisance blocks first
    nuis = np.flatnonzero(free & ~is_robot)
    perm, diag = _pivoted(js[:, nuis])
    for p, d in zip(perm, diag):
        k = nuis[p]
        pivots[problem.names[k]] = float(d)
        if d >= threshold and d > 1e-9 * scale_ref:
            kept[k] = True
        else:
            dropped.append((problem.names[k], _nuisance_reason(problem.names[k], d, threshold)))
    # 2. robot parameters, with the kept nuisance part projected out
    base = js[:, kept]
    if base.shape[1]:
        qb, _ = np.linalg.qr(base)
        resid = js - qb @ (qb.T @ js)
    else:
        resid = js
    rob = np.flatnonzero(free & is_robot)
    forced_set = set(forced or [])
    perm, diag = _pivoted(resid[:, rob])
    for p, d in zip(perm, diag):
        k = rob[p]
        name = problem.names[k]
        pivots[name] = float(d)
        if d >= threshold and d > 1e-9 * scale_ref:
            kept[k] = True
    kept_rob = [k for k in rob if kept[k]]
    absorbing = np.flatnonzero(kept & ~is_robot)
    for k in rob:
        if kept[k]:
            continue
        reason = _reason(problem, js, resid, k, kept_rob, pivots, threshold, kinds, absorbing)
        if problem.names[k] in forced_set:
            reason = ("you listed it, but it is NOT identifiable from these data, so it is held at "
                      f"nominal: {reason}")
        dropped.append((problem.names[k], reason))
    directions = _null_directions(problem, resid, threshold, kinds)
    sv = np.linalg.svd(js[:, free], compute_uv=False) if free.any() else np.zeros(0)
    return Selection(kept=kept, pivots=pivots, dropped=dropped,
                     directions=directions, threshold=threshold, singular_values=sv)


def _nuisance_reason(name: str, pivot: float, threshold: float) -> str:
    if pivot < 1e-9:
        return "no measurement in this data set depends on it; held at its starting value"
    return (f"weakly determined: a typical error of it changes the residuals by only {pivot:.2g} noise "
            f"sigma (threshold {threshold:g}); held at its starting value")


_STRUCTURAL = {
    "theta1": "turns the whole arm about the base axis",
    "d1": "shifts the whole arm along the base axis",
}


def _structural(name: str, n: int, kinds: set[str]) -> tuple[str, str] | None:
    """The physical reason a parameter is invisible to a kind of measurement, where one is known."""
    if name == f"d{n}" and "beam" in kinds:
        return ("moves the flange along the laser beam",
                f"a beam (a line) cannot see it, so any d{n} error stays in every flange position")
    if name == f"theta{n}" and "beam" in kinds:
        return "turns the flange about the laser beam", "a beam (a line) cannot see it"
    if name in (f"theta{n}", f"alpha{n}", f"beta{n}") and "position" in kinds:
        return "turns the flange about its own origin", "a measured flange position cannot see it"
    base = _STRUCTURAL.get(name)
    if base is None:
        return None
    if "anchor" in kinds:
        return base, ("the free anchor (a fixed point at an unknown position) moves with it, so no distance "
                      "to it changes")
    if "frame" in kinds:
        return base, "the estimated tracker frame absorbs it"
    if "relative" in kinds:
        return base, "no constraint between measured points can see it"
    return None


def _reason(problem: Problem, js, resid, k, kept_rob, pivots, threshold, kinds, absorbing=()) -> str:
    """Words for why robot parameter column k was left out.

    ``js``: scaled whitened Jacobian; ``resid``: the same with the kept nuisance columns
    ``absorbing`` projected out; the pivot is what is left after the robot parameters chosen
    before it too. A parameter whose effect the nuisance unknowns reproduce (the free anchor of a
    distance sensor follows a rigid motion of the arm; the laser offset is the same thing as a6 for
    a beam) is said to be absorbed by the blocks that carry that reproduction."""
    name = problem.names[k]
    nominal = problem.nominal
    kinds = kinds or set()
    total = float(np.linalg.norm(js[:, k]))
    after_nuisance = float(np.linalg.norm(resid[:, k]))
    unique = pivots[name]
    known = _structural(name, nominal.n_joints, kinds)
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
                f"{'it' if len(blocks) == 1 else 'them'} and is held at nominal")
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
        if parallel:
            return (f"{parallel}: a shift along their common axis is the same whichever joint carries it; "
                    f"it cannot be told apart from {like}")
        return f"its effect is (almost exactly) a combination of {like} in this data set; it cannot be separated"
    return (f"weakly determined: a typical error of it leaves only {unique:.2g} noise sigma of signal that "
            f"{like} cannot produce (threshold {threshold:g}); held at nominal")


def _parallel_pair(nominal: RobotModel, name: str) -> str | None:
    if not name.startswith("d") or not name[1:].isdigit():
        return None
    j = int(name[1:]) - 1
    alpha = nominal.params[:, 1]
    for jj in range(nominal.n_joints - 1):
        par = abs(math.sin(alpha[jj])) < 0.02 if nominal.convention == "dh" else abs(math.sin(alpha[jj + 1])) < 0.02
        if par and j in (jj, jj + 1):
            return f"joints {jj + 1} and {jj + 2} are parallel (d{jj + 1} and d{jj + 2})"
    return None


def _null_directions(problem: Problem, js: np.ndarray, threshold: float = DEFAULT_THRESHOLD, kinds: set[str] | None = None) -> list[tuple[str, str]]:
    """Unidentifiable combinations worth naming: the uniform scale of all lengths.

    ``js``: the scaled Jacobian with the kept nuisance columns projected out (what they can mimic
    is not signal).

    The scale direction is every robot length (a, d) grown in proportion, sized so that the longest
    grows by one typical length error; it is reported when its whitened signal is below the
    threshold, like a single parameter would be."""
    out = []
    lengths = np.array([RobotModel.is_length(n) and b == ROBOT for n, b in zip(problem.names, problem.block_of)])
    v = np.where(lengths, problem.x0, 0.0)
    if not np.any(v):
        return out
    v = v * (TYPICAL_LENGTH_MM / np.abs(v).max()) / problem.typical     # in scaled variables
    signal = float(np.linalg.norm(js @ v))
    if signal < threshold and "anchor" in (kinds or set()):
        out.append(("uniform scale", "scaling every length (a, d) of the robot by the same factor changes "
                    f"these measurements by only {signal:.2g} noise sigma: with the length offset free and "
                    "(nearly) one length measured, the sphere's radius absorbs it; fix the offset if the "
                    "length is known (--fix length_offset)"))
    elif signal < threshold:
        out.append(("uniform scale", "scaling every length (a, d) of the robot by the same factor changes "
                    f"these measurements by only {signal:.2g} noise sigma: angle-only constraints cannot see "
                    "it; a known length (the plate radius R) fixes it"))
    return out


def parse_params(spec: str, nominal: RobotModel) -> tuple[str, list[str] | None]:
    """``auto`` -> ("auto", None); ``paper`` -> eq. (12); otherwise an explicit comma list."""
    if spec == "auto":
        return "auto", None
    if spec == "paper":
        if nominal.n_joints != 6:
            raise InputError("--params paper (eq. 12) is defined for 6-joint robots")
        return "paper", list(PAPER_PARAMS)
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        raise InputError("--params: give auto, paper or a comma-separated list such as a1,alpha2,d3")
    valid = set(nominal.param_names())
    for n in names:
        if n not in valid:
            raise InputError(f"--params: unknown parameter {n!r}; names are a1..a{nominal.n_joints}, "
                             f"alpha1.., d1.., theta1.., beta1..")
    if len(set(names)) != len(names):
        raise InputError("--params: a parameter is listed twice")
    return "list", names


# ---------------------------------------------------------------------- solving


@dataclass
class Solution:
    x: np.ndarray
    free: np.ndarray
    std: np.ndarray           # (n,) NaN where not free
    covariance: np.ndarray    # (p, p) over free columns, natural units
    correlation: np.ndarray
    iterations: int
    n_evaluations: int
    converged: bool
    status: int
    message: str
    residual_rms_whitened: float
    sigma_hat: float          # estimated scale of the whitened residual (1 = as the noise model says)
    cost: float


@blas.one_thread                      # small problems: a second BLAS thread only adds jitter
def solve(problem: Problem, free: np.ndarray, *, x0: np.ndarray | None = None, loss: str = "linear",
          f_scale: float = 1.0, max_nfev: int = 200) -> Solution:
    """Least squares over the ``free`` columns, from ``x0`` (default: the problem's start)."""
    from scipy.optimize import least_squares

    x_start = problem.x0.copy() if x0 is None else x0.copy()
    idx = np.flatnonzero(free)
    s = problem.typical[idx]
    cache: dict = {}

    def full(z: np.ndarray) -> np.ndarray:
        x = x_start.copy()
        x[idx] = x_start[idx] + z * s
        return x

    def fun(z):
        # residuals only: the solver tries points it may reject; the Jacobian is asked for at
        # accepted points, where `jac` computes both at once
        key = z.tobytes()
        if cache.get("key") == key:
            return cache["r"]
        r, _ = problem.evaluate(full(z), jacobian=False)
        return r

    def jac(z):
        key = z.tobytes()
        if cache.get("key") != key or cache.get("j") is None:
            r, j = problem.evaluate(full(z), jacobian=True)
            cache.update(key=key, r=r, j=j)
        return cache["j"][:, idx] * s[None, :]

    n_iter = 0
    if idx.size == 0:
        r, _ = problem.evaluate(x_start, jacobian=False)
        z = np.zeros(0)
        status, message, nfev, cost = 1, "no free parameters", 1, 0.5 * float(r @ r)
    else:
        method = "lm" if loss == "linear" and problem.m >= idx.size else "trf"
        kwargs = {} if method == "lm" else {"loss": loss, "f_scale": f_scale}
        res = least_squares(fun, np.zeros(idx.size), jac=jac, method=method, xtol=1e-12, ftol=1e-12, gtol=1e-12,
                            max_nfev=max_nfev, x_scale=1.0, **kwargs)
        z, status, message, nfev = res.x, int(res.status), str(res.message), int(res.nfev)
        n_iter = int(res.njev) if res.njev is not None else nfev
        r = res.fun
        cost = float(res.cost)
    x = full(z)
    r, jfull = problem.evaluate(x, jacobian=True)
    jf = jfull[:, idx]
    dof = max(problem.m - idx.size, 1)
    sigma2 = float(r @ r) / dof
    std = np.full(problem.n, np.nan)
    cov = np.zeros((idx.size, idx.size))
    corr = np.zeros((idx.size, idx.size))
    if idx.size:
        u, sv, vt = np.linalg.svd(jf, full_matrices=False)
        tiny = sv < sv.max() * 1e-12 if sv.size else np.zeros(0, bool)
        inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, sv) ** 2)
        cov = (vt.T * inv) @ vt * sigma2
        d = np.sqrt(np.maximum(np.diag(cov), 0.0))
        std[idx] = d
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(d, d)
    converged = status > 0 and bool(np.all(np.isfinite(x)))
    return Solution(x=x, free=free.copy(), std=std, covariance=cov, correlation=corr, iterations=n_iter,
                    n_evaluations=nfev, converged=converged, status=status, message=message,
                    residual_rms_whitened=float(np.sqrt(np.mean(r ** 2))), sigma_hat=math.sqrt(sigma2), cost=cost)
