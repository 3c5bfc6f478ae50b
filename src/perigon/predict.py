"""Predicted accuracy of a model from parameter covariances alone (no truth, no tracker needed).

A model's position error at joint vector q is, to first order, e(q) = J(q) delta with J the flange
position rows of the identification Jacobian (3, K) and delta the parameter error, whose covariance
is the prior one before calibration and the posterior one after. Over a set of workspace
configurations q_1..q_N, with the stacked J (3N, K):

* absolute: E|e|^2 = trace(J C J^T) / N;
* registered (a best-fit rigid registration of the measured points, as `validate` does): the
  registration removes the part of the error field that a rigid motion can produce, G xi with
  G_i = [I, -[p_i]x] (translation, small rotation); the error left is (I - P_G) J delta;
* registered_tool (base frame and the measured point's offset in the flange frame fitted, what a
  TCP teach-in absorbs): also removes R_i t for any tool offset t (the flange rotations R_i).

RMS = sqrt(trace(Pi J C J^T Pi) / N) in mm, with Pi the projector of each case. The workspace is the
configurations of a tracker file or, by default, the spread configurations the simulated tracker
uses (`sim.tracker.sample_configurations`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import lru
from .model import RobotModel

#: configurations of the default workspace volume (and their seed)
DEFAULT_WORKSPACE_POINTS = 200
DEFAULT_WORKSPACE_SEED = 9


def default_workspace(nominal: RobotModel, n_points: int = DEFAULT_WORKSPACE_POINTS,
                      seed: int = DEFAULT_WORKSPACE_SEED) -> np.ndarray:
    """Joint vectors (N, n) [rad] spread over the robot's working volume in front of its base
    (kept for the same model object, whose table and limits are compared: every calibration of a
    session without tracker points predicts over it)."""
    from .sim.tracker import sample_configurations

    table = (nominal.convention, _table(nominal), np.asarray(nominal.limits, dtype=float).tobytes())
    return _kept(_WORKSPACES, nominal, (id(nominal), n_points, seed), table,
                 lambda: sample_configurations(nominal, n_points, np.random.default_rng([seed, 9]))).copy()


def _kept(cache: dict, model: RobotModel, key: tuple, table, compute):
    """`lru.kept_for_model` with this module's cache size."""
    return lru.kept_for_model(cache, model, key, table, compute, PROJECTED_CACHE_SIZE)


_WORKSPACES: dict[tuple, tuple] = {}


def clear_caches() -> None:
    """Forget the kept workspaces and projected Jacobians (for benchmarks timing a cold start). The
    interval's standard draws stay: they are constants, the same for every model and data."""
    _WORKSPACES.clear()
    _PROJECTED.clear()
    _GAINS.clear()


def _table(model: RobotModel) -> bytes:
    """The bytes of a model's parameter vector (a DH table or a URDF chain's origins and offsets)."""
    return np.asarray(model.vector(), dtype=float).tobytes()


#: projected Jacobians `_projected_jacobians` keeps (every calibration of a session predicts its
#: nominal robot at the same configurations: a Monte Carlo trial does so once per method)
PROJECTED_CACHE_SIZE = 8
_PROJECTED: dict[tuple, tuple] = {}


def _projected_jacobians(model: RobotModel, q: np.ndarray) -> dict[str, np.ndarray]:
    """(3N, K) position Jacobian with what each validation frame absorbs projected out, and each
    frame's Gram matrix (``FRAME_gram``, (K, K)); read-only arrays. Cached for the same model object
    (held by the entry, with its table's bytes compared) at the same configurations."""
    q = np.asarray(q, dtype=float)
    return _kept(_PROJECTED, model, (id(model), q.shape, q.tobytes()), _table(model), lambda: _projected(model, q))


def _projected(model: RobotModel, q: np.ndarray) -> dict[str, np.ndarray]:
    """What `_projected_jacobians` keeps, computed."""
    frames = model.fk(q)
    p, rot = frames[:, :3, 3], frames[:, :3, :3]
    jac = model.param_jacobian(q)[:, :3, :]
    jac = jac.reshape(-1, jac.shape[-1])
    n = q.shape[0]
    g = np.zeros((n, 3, 6))
    g[:, :, :3] = np.eye(3)
    centred = p - p.mean(axis=0)
    g[:, 0, 4], g[:, 0, 5] = centred[:, 2], -centred[:, 1]
    g[:, 1, 3], g[:, 1, 5] = -centred[:, 2], centred[:, 0]
    g[:, 2, 3], g[:, 2, 4] = centred[:, 1], -centred[:, 0]
    base = g.reshape(-1, 6)
    tool = np.concatenate((base, rot.reshape(-1, 3)), axis=1)
    out = {"absolute": jac}
    for name, basis in (("registered", base), ("registered_tool", tool)):
        qb, _ = np.linalg.qr(basis)
        out[name] = jac - qb @ (qb.T @ jac)
    # each frame's Gram matrix J^T J (K, K): a mean square for any covariance C is sum(J^T J * C) / N
    for name in ("absolute", "registered", "registered_tool"):
        out[f"{name}_gram"] = out[name].T @ out[name]
    for v in out.values():
        v.setflags(write=False)
    return out


@dataclass(frozen=True)
class Prediction:
    """Predicted RMS position error [mm] over a workspace, per validation frame."""

    absolute_mm: float
    registered_mm: float
    registered_tool_mm: float

    def as_dict(self) -> dict[str, float]:
        return {"absolute_mm": self.absolute_mm, "registered_mm": self.registered_mm,
                "registered_tool_mm": self.registered_tool_mm}


def mean_squares(model: RobotModel, covariance: np.ndarray, q: np.ndarray,
                 bias: np.ndarray | None = None) -> tuple[float, float, float]:
    """Mean squared position error [mm^2] at the configurations q (N, n) [rad] of a model whose
    parameter error has ``covariance`` (5n, 5n) and mean ``bias`` (5n,) (a known error, such as the
    part of an estimate the guard withheld; default none), per frame (absolute, registered,
    registered_tool): (trace(Pi J C J^T Pi) + |Pi J bias|^2) / N, from each frame's Gram matrix
    G = (Pi J)^T (Pi J) as sum(G * C) + bias^T G bias."""
    jacs = _projected_jacobians(model, q)
    n = q.shape[0]
    out = []
    for frame in ("absolute", "registered", "registered_tool"):
        gram = jacs[f"{frame}_gram"]
        known = 0.0 if bias is None else float(bias @ gram @ bias)
        out.append(max(float(np.sum(gram * covariance)) + known, 0.0) / n)
    return tuple(out)


#: probability that the predicted interval holds the RMS error a validation will show (5th to 95th percentile)
INTERVAL_PROBABILITY = 0.90
#: draws of the posterior behind an interval, and their seed (the same covariance gives the same interval)
INTERVAL_DRAWS = 8192
INTERVAL_SEED = 20221


@dataclass(frozen=True)
class Spread:
    """How one robot's RMS error [mm] after calibration can fall, for one validation frame.

    The mean square of one robot's error field is a weighted sum of squares of a few independent
    Gaussian directions (a generalised chi-square); ``directions`` counts them, (sum w)^2 / sum w^2 of
    the weights w: near 1 to 3 on a session whose error rests on what the prior says (the paper's
    plan), so that one robot's figure can lie at half or twice the expected RMS, and no prediction of
    a single number can promise better than about half of the robots within +-30 %."""

    low_mm: float             # 5th percentile of the RMS (with the floor in quadrature)
    high_mm: float            # 95th percentile
    directions: float         # effective number of independent error directions


def rms_draws(model: RobotModel, covariance: np.ndarray, q: np.ndarray, bias: np.ndarray | None = None,
              floor_mm: float = 0.0, frame: str = "registered_tool") -> np.ndarray:
    """(`INTERVAL_DRAWS`,) seeded draws of one robot's RMS position error [mm] at q (N, n) [rad] in
    the validation ``frame``, where the parameter error is Gaussian with mean ``bias`` (5n,) and
    ``covariance`` (5n, 5n) (the posterior: the truth as the data and the prior leave it).

    With C = L L^T and the frame's Gram matrix G / N, the mean square is d + 2 c.y + sum lambda_k y_k^2
    for y standard normal (lambda, U the eigenpairs of L^T G L / N, c = U^T L^T G b / N, d = b^T G b / N),
    a generalised chi-square with no closed form: 8192 draws put its 5th and 95th percentiles within
    about 1 % of their value. ``floor_mm`` (RMS: the robot's repeatability and the tracker's noise) is
    added in quadrature as what N points show of it after the fit: floor^2 chi^2(3N - k) / 3N, k = 6
    (base) or 9 (base and TCP) unknowns fitted to the noise too. Over 50 points it still spreads by
    +-6 % and sits 3 % below floor (the mean figures, `from_mean_squares`, add floor itself): that
    matters where the floor is most of the error, as on a planned session. The standard draws are
    made once per size and kept (the same numbers for every call)."""
    ms, _ = _model_draws(model, covariance_root(covariance), q, bias, frame)
    return np.sqrt(ms + floor_mm ** 2 * _floor_draws(q.shape[0], _FITTED[frame]))


#: unknowns each validation frame fits (to the noise too)
_FITTED = {"absolute": 0, "registered": 6, "registered_tool": 9}


def covariance_root(covariance: np.ndarray) -> np.ndarray:
    """L with L L^T = covariance (symmetric; its eigenpairs, so rank-deficient covariances are allowed)."""
    w, v = np.linalg.eigh(covariance)
    return v * np.sqrt(np.clip(w, 0.0, None))


def _model_draws(model: RobotModel, root: np.ndarray, q: np.ndarray, bias: np.ndarray | None,
                 frame: str) -> tuple[np.ndarray, float]:
    """The model's mean-square error draws (`INTERVAL_DRAWS`,) [mm^2] (see `rms_draws`) and the
    number of independent directions, (sum lambda)^2 / sum lambda^2."""
    gram = _projected_jacobians(model, q)[f"{frame}_gram"] / q.shape[0]
    b = np.zeros(root.shape[0]) if bias is None else np.asarray(bias, dtype=float)
    lam, u = np.linalg.eigh(root.T @ gram @ root)
    lam = np.clip(lam, 0.0, None)
    c = u.T @ (root.T @ (gram @ b))
    y, y2 = _standard_draws(root.shape[0])
    ms = np.clip(y2 @ lam + 2.0 * (y @ c) + float(b @ gram @ b), 0.0, None)
    total = float(lam.sum())
    return ms, (total * total / float(np.sum(lam * lam)) if total > 0 else 0.0)


_DRAWS: dict[tuple, tuple] = {}


def _standard_draws(k: int) -> tuple[np.ndarray, np.ndarray]:
    """(y, y^2): `INTERVAL_DRAWS` standard normal vectors of size k, seeded, kept read-only."""
    key = ("normal", k)
    hit = _DRAWS.get(key)
    if hit is None:
        y = np.random.default_rng([INTERVAL_SEED, k]).standard_normal((INTERVAL_DRAWS, k))
        hit = (y, y * y)
        for a in hit:
            a.setflags(write=False)
        lru.put(_DRAWS, key, hit, 8)
    return hit


def _floor_draws(points: int, fitted: int) -> np.ndarray:
    """chi^2(3 points - fitted) / (3 points): `INTERVAL_DRAWS` seeded draws, kept read-only."""
    key = ("floor", points, fitted)
    hit = _DRAWS.get(key)
    if hit is None:
        hit = np.random.default_rng([INTERVAL_SEED, points, fitted]).chisquare(3 * points - fitted, INTERVAL_DRAWS)
        hit = hit / (3 * points)
        hit.setflags(write=False)
        lru.put(_DRAWS, key, hit, 8)
    return hit


def _percentiles(values: np.ndarray) -> tuple[float, float]:
    """The (1 - p)/2 and (1 + p)/2 quantiles of `INTERVAL_DRAWS` values, p = `INTERVAL_PROBABILITY`
    (np.quantile's default "linear" rule, found by a partition)."""
    tail = (1.0 - INTERVAL_PROBABILITY) / 2.0
    h = (values.size - 1) * np.array([tail, 1.0 - tail])
    below = np.floor(h).astype(int)
    above = np.minimum(below + 1, values.size - 1)
    part = np.partition(values, np.unique(np.concatenate((below, above))))
    lo, hi = part[below] + (h - below) * (part[above] - part[below])
    return float(lo), float(hi)


def weights_interval(weights: np.ndarray) -> tuple[float, float]:
    """The `INTERVAL_PROBABILITY` interval [mm] of sqrt(sum_k w_k y_k^2), y standard normal: one
    robot's RMS error whose mean square has the eigen-weights ``weights`` [mm^2] (no bias, no floor;
    the planner's prediction, `planning.Objective`)."""
    w = np.clip(np.asarray(weights, dtype=float), 0.0, None)
    _, y2 = _standard_draws(w.size)
    lo, hi = _percentiles(y2 @ w)
    return float(np.sqrt(lo)), float(np.sqrt(hi))


def spread(model: RobotModel, covariance: np.ndarray, q: np.ndarray, bias: np.ndarray | None = None,
           floor_mm: float = 0.0, frames=("registered", "registered_tool")) -> dict[str, Spread]:
    """Per validation frame, the interval that holds one robot's RMS position error [mm] with
    `INTERVAL_PROBABILITY` (the percentiles of `rms_draws`) and the number of independent
    directions the error rests on."""
    return spreads(model, covariance, q, bias, (floor_mm,), frames)[0]


def spreads(model: RobotModel, covariance: np.ndarray, q: np.ndarray, bias: np.ndarray | None,
            floors_mm, frames=("registered", "registered_tool")) -> list[dict[str, Spread]]:
    """`spread` for each of several floors [mm], from the same draws (one {frame: Spread} per floor)."""
    floors = list(floors_mm)
    root = covariance_root(covariance)
    out = [{} for _ in floors]
    for frame in frames:
        ms, directions = _model_draws(model, root, q, bias, frame)
        chi = _floor_draws(q.shape[0], _FITTED[frame])
        for k, f in enumerate(floors):
            lo, hi = _percentiles(ms + f * f * chi)
            out[k][frame] = Spread(float(np.sqrt(lo)), float(np.sqrt(hi)), directions)
    return out


def from_mean_squares(mean_sq: tuple[float, float, float], floor_mm: float = 0.0) -> Prediction:
    """The `Prediction` of `mean_squares` with ``floor_mm`` (RMS) added in quadrature."""
    return Prediction(*(float(np.sqrt(v + floor_mm ** 2)) for v in mean_sq))


def predict(model: RobotModel, covariance: np.ndarray, q: np.ndarray, floor_mm: float = 0.0) -> Prediction:
    """RMS position error [mm] at the configurations q (N, n) [rad] of a model whose parameter
    error (5n vector order, mm and rad) has ``covariance`` (5n, 5n); ``floor_mm`` (RMS, e.g. the
    robot's repeatability at the flange) is added in quadrature."""
    return from_mean_squares(mean_squares(model, covariance, q), floor_mm)


def noise_floor_mm(model: RobotModel, q: np.ndarray, noise) -> float:
    """RMS [mm] that a tracker validation shows even for a perfect model: the robot's repeatability
    (``noise.joint_sigma_rad`` on every joint, through the flange position's joint Jacobian) and the
    tracker's per-axis noise (``noise.tracker_sigma_mm``), at the configurations q."""
    rep2 = noise.joint_sigma_rad ** 2 * _joint_gain2(model, q)
    return float(np.sqrt(rep2 + 3.0 * noise.tracker_sigma_mm ** 2))


_GAINS: dict[tuple, tuple] = {}


def _joint_gain2(model: RobotModel, q: np.ndarray) -> float:
    """Mean over q of |d flange position / d joints|^2 [mm^2/rad^2] (Frobenius), kept for the same
    model object at the same configurations (every calibration of a session asks it)."""
    q = np.asarray(q, dtype=float)

    def gain2() -> float:
        jq = model.joint_jacobian(q)[:, :3, :]
        return float(np.mean(np.einsum("nik,nik->n", jq, jq)))

    return _kept(_GAINS, model, (id(model), q.shape, q.tobytes()), _table(model), gain2)
