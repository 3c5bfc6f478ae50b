"""Predicted accuracy from covariances (perigon.predict): the formulas, the frames, the caches."""
from __future__ import annotations

import numpy as np
import pytest

from perigon import predict
from perigon.model import load_robot
from perigon.sim.world import robot_errors

NOMINAL = load_robot("er3b-c30")


def _projector(basis: np.ndarray) -> np.ndarray:
    q, _ = np.linalg.qr(basis)
    return np.eye(basis.shape[0]) - q @ q.T


def test_mean_squares_are_the_traces_of_the_projected_error_fields():
    """E|e|^2 = trace(Pi J C J^T Pi) / N for each frame: absolute (Pi = I), registered (the rigid
    motions G_i = [I, -[p_i - p_mean]x] projected out) and registered_tool (also R_i t); checked
    against the explicit products with dense projectors, for a full (not diagonal) covariance."""
    rng = np.random.default_rng(3)
    q = predict.default_workspace(NOMINAL, 40, seed=4)
    a = rng.normal(size=(30, 30)) * 1e-2
    cov = a @ a.T
    frames = NOMINAL.fk(q)
    p = frames[:, :3, 3] - frames[:, :3, 3].mean(axis=0)
    jac = NOMINAL.param_jacobian(q)[:, :3].reshape(-1, 30)
    g = np.zeros((40, 3, 6))
    g[:, :, :3] = np.eye(3)
    for i, pi in enumerate(p):
        g[i, :, 3:] = -np.array([[0, -pi[2], pi[1]], [pi[2], 0, -pi[0]], [-pi[1], pi[0], 0]])
    base = g.reshape(-1, 6)
    tool = np.concatenate((base, frames[:, :3, :3].reshape(-1, 3)), axis=1)
    expected = [np.trace(pr @ jac @ cov @ jac.T @ pr) / 40 for pr in (np.eye(120), _projector(base), _projector(tool))]
    got = predict.mean_squares(NOMINAL, cov, q)
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert got[0] > got[1] > got[2] > 0
    pred = predict.predict(NOMINAL, cov, q, floor_mm=0.02)
    np.testing.assert_allclose([pred.absolute_mm, pred.registered_mm, pred.registered_tool_mm],
                               np.sqrt(np.array(expected) + 0.02 ** 2), rtol=1e-12)


def test_the_caches_answer_for_the_same_model_and_configurations_only():
    """Projected Jacobians and the default workspace are kept per model object: another model
    (even with equal numbers) or other configurations are computed anew; the arrays handed out
    are read-only or copies."""
    q = predict.default_workspace(NOMINAL)
    again = predict.default_workspace(NOMINAL)
    np.testing.assert_array_equal(q, again)
    again[:] = 0.0
    np.testing.assert_array_equal(predict.default_workspace(NOMINAL), q)
    jac = predict._projected_jacobians(NOMINAL, q)
    assert predict._projected_jacobians(NOMINAL, q.copy()) is jac
    with pytest.raises(ValueError):
        jac["absolute"][0, 0] = 1.0
    other = robot_errors(NOMINAL, "paper-table1")
    moved = predict._projected_jacobians(other, q)
    assert moved is not jac and not np.allclose(moved["registered"], jac["registered"])
    assert predict._projected_jacobians(NOMINAL, q[:50]) is not jac


def test_the_caches_take_a_urdf_born_model():
    """A URDF chain (no DH table) is predicted and cached by its own parameter vector."""
    pytest.importorskip("yourdfpy")
    from pathlib import Path

    model = load_robot(Path(__file__).resolve().parent.parent / "examples" / "urdf" / "ur5_robot.urdf",
                       tip_link="tool0")
    q = predict.default_workspace(model, 30)
    cov = np.eye(model.vector().size) * 1e-4
    first = predict.mean_squares(model, cov, q)
    assert predict.mean_squares(model, cov, q) == first and min(first) > 0
    moved = model.with_vector(model.vector() + 0.1)
    assert predict._projected_jacobians(moved, q) is not predict._projected_jacobians(model, q)


def test_the_spread_is_the_distribution_of_one_robots_rms_error():
    """`predict.spread`: the 5th and 95th percentiles of sqrt(e^T G e / N + f) for e ~ N(bias, C) and
    f ~ floor^2 chi^2(3N - k) / 3N (what N points show of the floor after fitting k unknowns),
    checked against 200 000 draws of e itself in parameter space (another seed, no eigenbasis), for a
    full covariance with a bias; a nearly one-direction covariance gives directions ~1, an isotropic
    one many."""
    rng = np.random.default_rng(11)
    q = predict.default_workspace(NOMINAL, 40, seed=4)
    a = rng.normal(size=(30, 30)) * 1e-2
    cov = a @ a.T
    bias = rng.normal(size=30) * 5e-3
    got = predict.spread(NOMINAL, cov, q, bias, floor_mm=0.02)
    jacs = predict._projected_jacobians(NOMINAL, q)
    e = bias + rng.standard_normal((200_000, 30)) @ np.linalg.cholesky(cov + 1e-18 * np.eye(30)).T
    for frame in ("registered", "registered_tool"):
        ms = np.einsum("ki,ij,kj->k", e, jacs[f"{frame}_gram"], e) / 40
        dof = 120 - (6 if frame == "registered" else 9)                # 40 points, 3 axes, less the fit
        floor_sq = 0.02 ** 2 * rng.chisquare(dof, ms.size) / 120
        lo, hi = np.quantile(np.sqrt(ms + floor_sq), (0.05, 0.95))
        assert got[frame].low_mm == pytest.approx(lo, rel=0.02)
        assert got[frame].high_mm == pytest.approx(hi, rel=0.02)
        mean_sq = dict(zip(("absolute", "registered", "registered_tool"), predict.mean_squares(NOMINAL, cov, q, bias)))
        assert got[frame].low_mm < np.sqrt(mean_sq[frame] + 0.02 ** 2) < got[frame].high_mm
    one = np.outer(a[:, 0], a[:, 0]) + 1e-12 * np.eye(30)
    assert predict.spread(NOMINAL, one, q)["registered_tool"].directions == pytest.approx(1.0, abs=0.01)
    assert predict.spread(NOMINAL, np.eye(30) * 1e-4, q)["registered_tool"].directions > 3
    again = predict.spread(NOMINAL, cov, q, bias, floor_mm=0.02)
    assert again == got                                   # seeded: the same covariance, the same interval
