"""Apply only the corrections the data confirm: the guard against a calibration that makes a robot worse.

The posterior mean is the best estimate *on average*, yet on a session that sees little it makes
many robots worse: its components along combinations the data barely determine are about as likely
to move the model away from the truth as towards it. Over the parameters the data determine (at
least in part; one the prior alone determines keeps its estimate: the guard never changes it),
write the error in the coordinates where the posterior error is white (unit standard deviation along every direction) and where the
registered position error over the workspace (base frame fitted, as `validate` measures it) is
diagonal: x - x_hat = sum_i t_i zeta_i with zeta_i ~ N(0, 1), and x_hat = sum_i t_i eta_i, eta_i
the estimate along t_i in posterior standard deviations. Applying gamma_i of component i changes the
squared error by d_i gamma_i^2 - 2 gamma_i t_i^T G (delta + eps), d_i = t_i^T G t_i its weight in the
error (G the registered error's Gram matrix, eps ~ N(0, C) the error of the posterior mean over
*every* parameter): a gain of d_i (2 eta_i gamma_i - gamma_i^2) on average, with a standard deviation
of 2 |gamma_i| r_i, r_i^2 = t_i^T G C G t_i. Were the data-determined parameters alone, r_i = d_i;
the errors of those only the prior determines add to it wherever the registered error couples them
to t_i, and that is how correcting what a plan sees can uncover what it does not (on the paper's
plan even perfect data make some robots worse so). The guard applies of each component the most
that keeps that gain at least ``sigma`` standard deviations of its risk (`guarded_components` with
sigma r_i / d_i) and withholds the rest; the withheld part is a known error of the model, and the
predicted accuracy includes it. By default (``risk="estimated"``) r_i is taken as d_i; ``"all"``
counts the prior-only parameters' doubt too: on the paper's plan it makes fewer random robots worse
and by less, and gives up more of the mean gain, and of the Table 1 robot's (bench_accuracy, README).

Only where the session can hardly correct the robot (`calibration.GUARD_FROM`: a predicted model
error after base and TCP fit above 0.3 of the error before, as on the paper's plan) does the guard
act; a planned session or a tracker determines every combination the error weighs and is applied
as estimated. Its effect on random robots is measured by `benchmarks/bench_accuracy.py` (the
README quotes it): it cuts the number of robots the paper's plan makes worse, and by how much, but
does not bring it to zero, and it gives up some of the mean gain.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import RobotModel
from .predict import _projected_jacobians

#: default threshold: the expected gain of every applied component is at least this many standard
#: deviations of its risk (0: the whole posterior mean)
DEFAULT_SIGMA = 1.0
#: what a component's risk counts (`calibrate --guard-risk`): "estimated", the doubt of the parameters
#: the data determine (the default); "all", also that of those only the prior determines
RISKS = ("estimated", "all")
DEFAULT_RISK = "estimated"


@dataclass(frozen=True)
class Guarded:
    """The correction applied and the part withheld (5n,) [mm, rad, vector order], and how many
    combinations of the weighed parameters the registered error weighs were applied whole, in part,
    or not at all."""

    applied: np.ndarray
    withheld: np.ndarray
    whole: int
    partly: int
    none: int


def guarded_components(eta: np.ndarray, sigma: float) -> np.ndarray:
    """How much of each component eta_i [posterior sd] to apply (module docstring): the gain-to-risk
    ratio of applying gamma (same sign as eta) is (2 |eta| - |gamma|) / 2, so the whole of it where
    |eta| >= 2 sigma, 2 |eta| - 2 sigma of it between sigma and 2 sigma, nothing at or below sigma."""
    size = np.minimum(np.abs(eta), 2.0 * np.abs(eta) - 2.0 * sigma)
    return np.sign(eta) * np.clip(size, 0.0, None)


def confident_correction(nominal: RobotModel, delta: np.ndarray, posterior: np.ndarray, weighed: np.ndarray,
                         q: np.ndarray, sigma: float = DEFAULT_SIGMA, risk: str = DEFAULT_RISK) -> Guarded:
    """Split the estimated deviation from nominal ``delta`` (5n,) [mm, rad] into the part to apply and
    the part to withhold. ``posterior``: (5n, 5n) covariance of the parameter error; ``weighed``:
    indices of the parameters the data determine (no other is touched); ``q``: joint vectors (N, n)
    [rad] of the workspace whose registered error weighs the combinations; ``sigma`` <= 0 applies
    everything; ``risk``: "estimated" counts in a component's risk the doubt of the weighed
    parameters (r_i = d_i, module docstring), "all" that of every parameter (r_i >= d_i: more is
    withheld)."""
    if risk not in RISKS:
        raise ValueError(f"unknown guard risk {risk!r}; choose one of {', '.join(RISKS)}")
    delta = np.asarray(delta, dtype=float)
    weighed = np.asarray(weighed, dtype=int)
    if sigma <= 0 or weighed.size == 0:
        return Guarded(delta.copy(), np.zeros_like(delta), int(weighed.size), 0, 0)
    w, v = np.linalg.eigh(posterior[np.ix_(weighed, weighed)])
    keep = w > max(float(w.max()), 0.0) * 1e-12
    root = v[:, keep] * np.sqrt(w[keep])                       # posterior = root root^T
    full = _projected_jacobians(nominal, q)["registered_gram"]
    gram = full[np.ix_(weighed, weighed)]
    weight, u = np.linalg.eigh(root.T @ gram @ root)
    dirs = root @ u                                            # (p, r): one posterior sd each
    d_est = delta[weighed]
    eta = u.T @ ((v[:, keep].T @ d_est) / np.sqrt(w[keep]))
    # combinations the registered error does not weigh at all (d2 - d3 beside parallel axes) carry no
    # gain and no risk, and their axes are any basis of that null space: applied as estimated, and
    # not counted, so that the result does not depend on the basis LAPACK picks
    weighs = weight > max(float(weight.max()), 0.0) * 1e-12
    stretch = np.ones_like(weight)
    if risk == "all":
        # each component's risk r_i with the doubt of every parameter (G C G over all of them),
        # against d_i, the risk the data-determined parameters alone give
        coupled = (full @ posterior @ full)[np.ix_(weighed, weighed)]
        r = np.sqrt(np.maximum(np.einsum("pi,pq,qi->i", dirs, coupled, dirs), 0.0))
        stretch = np.where(weighs, np.maximum(r / np.where(weighs, weight, 1.0), 1.0), 1.0)
    gamma = np.where(weighs, guarded_components(eta, sigma * stretch), eta)
    applied = delta.copy()
    # what lies outside the posterior's span has no uncertainty left: applied as estimated
    applied[weighed] = dirs @ gamma + (d_est - dirs @ eta)
    whole = weighs & (np.abs(gamma) >= np.abs(eta) * (1.0 - 1e-12))
    none = weighs & (gamma == 0.0) & ~whole
    return Guarded(applied, delta - applied, int(whole.sum()), int((weighs & ~whole & ~none).sum()), int(none.sum()))
