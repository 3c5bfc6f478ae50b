"""The paper's calibration equations exactly as printed, kept for comparison (eqs. 10-14).

For every set, with nominal spot points P_O, P_A..P_D and their Jacobians J_O..J_D (eq. 4), the
printed G (eq. 10) and H (eq. 11), read with dot products, are

    G_AB = 2 [ (P_B - P_O) . (J_A - J_O) + (P_A - P_O) . (J_B - J_O) - (P_B - P_A) . (J_B - J_A) ]
    H_AB = |P_B - P_A|^2 - 2 (P_B - P_O) . (P_A - P_O)

(and likewise BC, CD, DA), and the identification iterates eq. (13)-(14):

    delta_{n+1} = delta_n + (G_n^T G_n + lambda I)^-1 G_n^T H_n      (fixed lambda, unscaled)

on the parameter set of eq. (12). What it does: H = f(P) with f = |AB|^2 - 2 OA.OB, and G = -df,
so each step is a damped Newton step driving f to zero. But with |OA| = |OB| = R,
|AB|^2 = 2 R^2 (1 - cos(angle)) and OA.OB = R^2 cos(angle), so f = 2 R^2 (1 - 2 cos(angle)): zero
at 60 deg, not at the right angles of the rig, where f = 2 R^2. The printed equations drive the
model away from the truth. Nothing in the parameters can make four right angles look like 60 deg, so the iteration
wanders (or diverges) and the report shows what it produced. The only departure from the text:
the spot points are the well-posed plane intersections of spots.py, not eq. (3)'s intersection
of two nearly parallel lines.
"""
from __future__ import annotations

import math

import numpy as np

from ..model import RobotModel
from .base import Method, State
from .spots import BeamSpots

DEFAULT_LAMBDA = 1e-3
PAIRS = ((1, 2), (2, 3), (3, 4), (4, 1))


def g_and_h(spots: BeamSpots, robot: RobotModel, values: dict, columns: np.ndarray):
    """Printed G (4S, p) and H (4S,) at the current parameters, over robot ``columns``."""
    state = State(robot=robot, values=values, want_jacobian=True)
    x, dxr, _, _, _ = spots.station_points(state)
    j = dxr[..., columns]                       # (S, 5, 3, p)
    rows_g, rows_h = [], []
    for a, b in PAIRS:
        pa, pb, po = x[:, a], x[:, b], x[:, 0]
        ja, jb, jo = j[:, a], j[:, b], j[:, 0]
        g = 2.0 * (np.einsum("si,sip->sp", pb - po, ja - jo) + np.einsum("si,sip->sp", pa - po, jb - jo)
                   - np.einsum("si,sip->sp", pb - pa, jb - ja))
        h = np.einsum("si,si->s", pb - pa, pb - pa) - 2.0 * np.einsum("si,si->s", pb - po, pa - po)
        rows_g.append(g)
        rows_h.append(h)
    g = np.stack(rows_g, axis=1).reshape(-1, columns.size)
    h = np.stack(rows_h, axis=1).reshape(-1)
    return g, h


def iterate(spots: BeamSpots, nominal: RobotModel, values: dict, columns: np.ndarray, *,
            lam: float = DEFAULT_LAMBDA, max_iter: int = 50, tol: float = 1e-8):
    """Run eqs. (13)-(14) from the nominal parameters. Returns (vector, iterations, converged, |H| rms, note)."""
    vec = nominal.vector()
    note = ""
    for it in range(1, max_iter + 1):
        g, h = g_and_h(spots, nominal.with_vector(vec), values, columns)
        step = np.linalg.solve(g.T @ g + lam * np.eye(columns.size), g.T @ h)
        if not np.all(np.isfinite(step)):
            note = "the step became non-finite"
            return vec, it, False, math.nan, note
        vec = vec.copy()
        vec[columns] += step
        if np.max(np.abs(step)) < tol:
            _, h = g_and_h(spots, nominal.with_vector(vec), values, columns)
            return vec, it, True, float(np.sqrt(np.mean(h ** 2))), note
        if np.max(np.abs(vec - nominal.vector())) > 1e4:
            note = "the parameters ran away (changes above 10 m or 10^4 rad)"
            return vec, it, False, math.nan, note
    _, h = g_and_h(spots, nominal.with_vector(vec), values, columns)
    return vec, max_iter, False, float(np.sqrt(np.mean(h ** 2))), f"no convergence in {max_iter} iterations"


# ---------------------------------------------------------------------- the method


def _load(paths, robot, options):
    from ..session import load_psd_folder

    return load_psd_folder(paths, robot, options, method="pec-paper")


def solve_printed(session, options):
    """pec-paper: the printed eqs. (10)-(11) solved by eqs. (13)-(14) with a fixed lambda, unscaled,
    on the eq. (12) parameters, spots on per-set planes; an alternative to perigon's solver."""
    from ..calibration import Calibration
    from ..errors import InputError
    from ..identify import PAPER_PARAMS, Solution

    nominal = session.nominal
    if nominal.convention not in ("dh", "mdh"):
        raise InputError("--method pec-paper uses eq. (12), written in DH parameters; this robot is URDF-born: "
                         "use --method pec or combined")
    if nominal.n_joints != 6:
        raise InputError("--method pec-paper uses eq. (12), defined for 6-joint robots")
    if session.measurements is None or session.rig is None:
        raise InputError("--method pec-paper needs PSD measurements and a rig")
    spots = BeamSpots(session.measurements, session.rig, nominal, plane_mode="set")
    values = {b: b.x0 for b in spots.blocks()}
    names = nominal.param_names()
    columns = np.array([names.index(n) for n in PAPER_PARAMS])
    vec, iters, converged, h_rms, note = iterate(spots, nominal, values, columns)
    free = np.zeros(len(names), dtype=bool)
    free[columns] = True
    sol = Solution(x=vec, free=free, std=np.full(len(names), np.nan), covariance=np.zeros((0, 0)),
                   correlation=np.zeros((0, 0)), iterations=iters, n_evaluations=iters, converged=converged,
                   status=1 if converged else 0,
                   message=("converged (the step fell below 1e-8)" if converged else note),
                   residual_rms_whitened=math.nan, sigma_hat=math.nan, cost=math.nan)
    model = nominal.with_vector(vec, name=f"{nominal.name} calibrated (pec-paper)")
    return Calibration(method="pec-paper", session=session, model=model, problem=None, selection=None,
                       solution=sol, params_mode="paper", candidates=list(PAPER_PARAMS), residual_rms=h_rms,
                       residual_unit="mm^2",
                       notes=[f"printed eqs. (10)-(11) solved by eq. (13)-(14) with fixed lambda = {DEFAULT_LAMBDA:g}, "
                              "unscaled, on the eq. (12) parameters; H vanishes at 60 deg angles, not 90 deg, so this "
                              "is expected to drive the model wrong (see perigon.constraints.pec_paper)"])


METHOD = Method("pec-paper", "the printed eqs. (10)-(14) with fixed-lambda LM, for comparison (it drives the model away)",
                "a session folder (measurements.csv, rig.toml)", _load, solve=solve_printed)
