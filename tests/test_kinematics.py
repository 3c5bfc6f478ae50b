"""Tests of perigon.kinematics: forward kinematics, Jacobians, inverse kinematics, frames.

Every check compares against something computed independently of the code under test: poses
worked out by hand from the paper's Table 3, a naive product of elementary 4x4 matrices written
here, or central finite differences.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perigon import kinematics as kin
from perigon.model import load_robot

RNG_SEED = 20220101
CONVENTIONS = ("dh", "mdh")


# ----------------------------------------------------------------------------------------------
# an independent reference: products of elementary homogeneous matrices


def rot_x(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_y(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def rot_z(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def trans_x(v: float) -> np.ndarray:
    t = np.eye(4)
    t[0, 3] = v
    return t


def trans_z(v: float) -> np.ndarray:
    t = np.eye(4)
    t[2, 3] = v
    return t


def reference_fk(convention: str, params: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Flange pose for one joint vector as a plain loop of 4x4 products."""
    t = np.eye(4)
    for (a, alpha, d, theta, beta), qj in zip(params, q):
        if convention == "dh":
            t = t @ rot_z(theta + qj) @ trans_z(d) @ trans_x(a) @ rot_x(alpha) @ rot_y(beta)
        else:
            t = t @ rot_x(alpha) @ trans_x(a) @ rot_y(beta) @ rot_z(theta + qj) @ trans_z(d)
    return t


def random_params(rng: np.random.Generator, n: int = 6) -> np.ndarray:
    """A generic chain: lengths of a few hundred mm, arbitrary angles, small Hayati betas."""
    p = np.empty((n, 5))
    p[:, kin.A] = rng.uniform(-400, 400, n)
    p[:, kin.ALPHA] = rng.uniform(-np.pi, np.pi, n)
    p[:, kin.D] = rng.uniform(-400, 400, n)
    p[:, kin.THETA] = rng.uniform(-np.pi, np.pi, n)
    p[:, kin.BETA] = rng.uniform(-0.4, 0.4, n)
    return p


def vee(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3): the axial vector of the skew-symmetric part of m."""
    return 0.5 * np.stack((m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                           m[..., 1, 0] - m[..., 0, 1]), axis=-1)


def relative_error(approx: np.ndarray, exact: np.ndarray) -> float:
    return float(np.max(np.abs(approx - exact)) / max(np.max(np.abs(exact)), 1e-300))


@pytest.fixture(scope="module")
def er3b():
    return load_robot("er3b-c30")


# ----------------------------------------------------------------------------------------------
# ER3B-C30 poses worked out by hand from the paper's Table 3
#
# Table 3 (standard DH, T_j = Rz(theta_j + q_j) Tz(d_j) Tx(a_j) Rx(alpha_j)):
#   a = [0, 295, 37, 0, 0, 0] mm, alpha = [90, 0, 90, 90, -90, 0] deg,
#   d = [367.5, 0, 0, 295.5, 0, 78.5] mm, theta = [0, 90, 0, 0, 90, 0] deg.
# Rx(alpha) keeps x and maps y -> cos(alpha) y + sin(alpha) z, z -> -sin(alpha) y + cos(alpha) z;
# Rz(t) keeps z and maps x -> cos(t) x + sin(t) y, y -> -sin(t) x + cos(t) y.
#
# q = 0, frame by frame (axes in base coordinates):
#   F1: origin (0, 0, 367.5) (d1 up); x1 = (1,0,0); alpha1 = 90: y1 = z0 = (0,0,1), z1 = -y0 = (0,-1,0).
#   F2: theta2 = 90 about z1: x = y1 = (0,0,1), y = -x1 = (-1,0,0); a2 = 295 along x:
#       origin (0, 0, 662.5) (upper arm vertical); z2 = z1 = (0,-1,0).
#   F3: a3 = 37 along x2: origin (0, 0, 699.5); x3 = (0,0,1); alpha3 = 90: y3 = z2 = (0,-1,0),
#       z3 = -y2 = (1,0,0).
#   F4: d4 = 295.5 along z3: origin (295.5, 0, 699.5) (wrist centre, forearm horizontal);
#       x4 = (0,0,1); alpha4 = 90: y4 = z3 = (1,0,0), z4 = -y3 = (0,1,0).
#   F5: theta5 = 90 about z4: x = y4 = (1,0,0), y = -x4 = (0,0,-1); alpha5 = -90:
#       y5 = -z4 = (0,-1,0), z5 = y = (0,0,-1).
#   F6: d6 = 78.5 along z5: origin (295.5, 0, 621); x6 = (1,0,0), y6 = (0,-1,0), z6 = (0,0,-1).
#
# Moving one joint j from q = 0 turns everything beyond it rigidly about the line through the
# origin of F_{j-1} along z_{j-1} (from the list above), so each further pose is one rotation:
#   q1 = +90: about +z through the origin, (x, y, z) -> (-y, x, z).
#       flange (0, 295.5, 621); x = (0,1,0), y = (1,0,0), z = (0,0,-1).
#   q2 = -90: about z1 = (0,-1,0) through (0,0,367.5) by -90, i.e. +90 about +y: (x,y,z) -> (z,y,-x).
#       flange - shoulder = (295.5, 0, 253.5) -> (253.5, 0, -295.5): flange (253.5, 0, 72) (upper arm
#       horizontal along +x, forearm pointing down); x = (0,0,-1), y = (0,-1,0), z = (-1,0,0).
#   q3 = +90: about z2 = (0,-1,0) through the elbow (0,0,662.5), i.e. -90 about +y: (x,y,z) -> (-z,y,x).
#       flange - elbow = (295.5, 0, -41.5) -> (41.5, 0, 295.5): flange (41.5, 0, 958);
#       x = (0,0,1), y = (0,-1,0), z = (1,0,0).
#   q4 = +90: about z3 = (1,0,0) through the wrist centre (295.5,0,699.5): (x,y,z) -> (x,-z,y).
#       flange - wrist = (0,0,-78.5) -> (0,78.5,0): flange (295.5, 78.5, 699.5);
#       x = (1,0,0), y = (0,0,-1), z = (0,1,0).
#   q5 = +90: about z4 = (0,1,0) through the wrist centre: (x,y,z) -> (z,y,-x).
#       flange - wrist = (0,0,-78.5) -> (-78.5,0,0): flange (217, 0, 699.5);
#       x = (0,0,-1), y = (0,-1,0), z = (-1,0,0).
#   q6 = +90: about z5 = (0,0,-1) through the flange, i.e. -90 about +z: (x,y,z) -> (y,-x,z).
#       flange unchanged (295.5, 0, 621); x = (0,-1,0), y = (-1,0,0), z = (0,0,-1).
#   q1 = 90, q2 = -90: the q2 pose turned by +90 about +z: flange (0, 253.5, 72);
#       x = (0,0,-1), y = (1,0,0), z = (0,-1,0).

HAND_POSES = [
    # q [deg], flange position [mm], x axis, y axis, z axis
    ((0, 0, 0, 0, 0, 0), (295.5, 0, 621), (1, 0, 0), (0, -1, 0), (0, 0, -1)),
    ((90, 0, 0, 0, 0, 0), (0, 295.5, 621), (0, 1, 0), (1, 0, 0), (0, 0, -1)),
    ((0, -90, 0, 0, 0, 0), (253.5, 0, 72), (0, 0, -1), (0, -1, 0), (-1, 0, 0)),
    ((0, 0, 90, 0, 0, 0), (41.5, 0, 958), (0, 0, 1), (0, -1, 0), (1, 0, 0)),
    ((0, 0, 0, 90, 0, 0), (295.5, 78.5, 699.5), (1, 0, 0), (0, 0, -1), (0, 1, 0)),
    ((0, 0, 0, 0, 90, 0), (217, 0, 699.5), (0, 0, -1), (0, -1, 0), (-1, 0, 0)),
    ((0, 0, 0, 0, 0, 90), (295.5, 0, 621), (0, -1, 0), (-1, 0, 0), (0, 0, -1)),
    ((90, -90, 0, 0, 0, 0), (0, 253.5, 72), (0, 0, -1), (1, 0, 0), (0, -1, 0)),
]


@pytest.mark.parametrize("q_deg, pos, x, y, z", HAND_POSES, ids=[str(p[0]) for p in HAND_POSES])
def test_er3b_hand_poses(er3b, q_deg, pos, x, y, z):
    t = er3b.fk(np.radians([q_deg]))[0]
    np.testing.assert_allclose(t[:3, 3], pos, atol=1e-9)
    np.testing.assert_allclose(t[:3, 0], x, atol=1e-12)
    np.testing.assert_allclose(t[:3, 1], y, atol=1e-12)
    np.testing.assert_allclose(t[:3, 2], z, atol=1e-12)
    np.testing.assert_array_equal(t[3], [0, 0, 0, 1])


def test_er3b_hand_poses_as_one_batch(er3b):
    q = np.radians([p[0] for p in HAND_POSES])
    t = er3b.fk(q)
    np.testing.assert_allclose(t[:, :3, 3], [p[1] for p in HAND_POSES], atol=1e-9)
    np.testing.assert_allclose(t[:, :3, 2], [p[4] for p in HAND_POSES], atol=1e-12)


def test_er3b_chain_frames_match_hand_derivation(er3b):
    """The intermediate origins listed above: shoulder, elbow, wrist centre, flange."""
    frames = kin.chain_frames("dh", er3b.params, np.zeros((1, 6)))
    origins = frames[:, :, 3, 0]
    np.testing.assert_allclose(origins, [[0, 0, 0], [0, 0, 367.5], [0, 0, 662.5], [0, 0, 699.5],
                                         [295.5, 0, 699.5], [295.5, 0, 699.5], [295.5, 0, 621]],
                               atol=1e-9)
    np.testing.assert_allclose(frames[1, :, 2, 0], [0, -1, 0], atol=1e-12)   # z1
    np.testing.assert_allclose(frames[4, :, 2, 0], [0, 1, 0], atol=1e-12)    # z4


# ----------------------------------------------------------------------------------------------
# FK against the independent reference


finite = dict(allow_nan=False, allow_infinity=False)
joint_row = st.tuples(st.floats(-500, 500, **finite), st.floats(-4, 4, **finite),
                      st.floats(-500, 500, **finite), st.floats(-4, 4, **finite),
                      st.floats(-1.2, 1.2, **finite))


@settings(max_examples=60, deadline=None)
@given(convention=st.sampled_from(CONVENTIONS),
       rows=st.lists(st.tuples(joint_row, st.floats(-7, 7, **finite)), min_size=1, max_size=7))
def test_forward_matches_elementary_products(convention, rows):
    params = np.array([r[0] for r in rows])
    q = np.array([r[1] for r in rows])
    expected = reference_fk(convention, params, q)
    got = kin.forward_single(convention, params, q)
    np.testing.assert_allclose(got[:3, :3], expected[:3, :3], atol=1e-12)
    np.testing.assert_allclose(got[:3, 3], expected[:3, 3], atol=1e-9)
    np.testing.assert_array_equal(got[3], [0, 0, 0, 1])


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_forward_random_batch_matches_reference(convention):
    rng = np.random.default_rng(RNG_SEED)
    params = random_params(rng)
    q = rng.uniform(-np.pi, np.pi, (50, 6))
    got = kin.forward(convention, params, q)
    expected = np.array([reference_fk(convention, params, qi) for qi in q])
    np.testing.assert_allclose(got, expected, atol=1e-9)


def test_conventions_really_differ():
    """Guards against both branches silently computing the same chain."""
    rng = np.random.default_rng(RNG_SEED + 1)
    params = random_params(rng)
    q = rng.uniform(-1, 1, 6)
    assert np.max(np.abs(kin.forward_single("dh", params, q) - kin.forward_single("mdh", params, q))) > 1.0


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_batch_equals_single(convention):
    rng = np.random.default_rng(RNG_SEED + 2)
    params = random_params(rng)
    q = rng.uniform(-np.pi, np.pi, (25, 6))
    batch = kin.forward(convention, params, q)
    assert batch.shape == (25, 4, 4)
    single = np.array([kin.forward_single(convention, params, qi) for qi in q])
    np.testing.assert_allclose(batch, single, rtol=0, atol=1e-10)
    # a (n,) vector is a batch of one
    np.testing.assert_allclose(kin.forward(convention, params, q[3]), batch[3:4], atol=1e-10)
    # chain_frames' last frame is the flange pose
    frames = kin.chain_frames(convention, params, q)
    assert frames.shape == (7, 3, 4, 25)
    np.testing.assert_allclose(frames[-1].transpose(2, 0, 1), batch[:, :3, :], atol=1e-10)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_forward_blocks_agree_with_unblocked_frames(convention, monkeypatch):
    """`forward` works in blocks of FK_BLOCK configurations; a batch that is not a multiple of the
    block must give the same poses as the unblocked `chain_frames` and the reference."""
    rng = np.random.default_rng(RNG_SEED + 9)
    params = random_params(rng)
    q = rng.uniform(-np.pi, np.pi, (53, 6))
    expected = kin.chain_frames(convention, params, q)[-1].transpose(2, 0, 1)
    monkeypatch.setattr(kin, "FK_BLOCK", 10)
    monkeypatch.setattr(kin, "MEMO_MAX_N", 0)           # the blocked batch path, not the memo's frames
    got = kin.forward(convention, params, q)
    np.testing.assert_allclose(got[:, :3, :], expected, atol=1e-10)
    np.testing.assert_array_equal(got[:, 3], np.tile([0, 0, 0, 1.0], (53, 1)))
    np.testing.assert_allclose(got[47], reference_fk(convention, params, q[47]), atol=1e-9)
    assert kin.forward(convention, params, np.zeros((0, 6))).shape == (0, 4, 4)


@pytest.mark.parametrize("exact_max", [0, 10**9], ids=["half-angle", "libm"])
def test_joint_rotors_are_exp_minus_i_phi(exact_max, monkeypatch):
    """Both ways to the joint factors exp(-i phi) (libm for small blocks, the half-angle tangent
    for large ones) agree with np.cos/np.sin to 1e-15; inf and nan give nan, as np.cos does."""
    monkeypatch.setattr(kin, "EXACT_TRIG_MAX", exact_max)
    x = np.concatenate([np.random.default_rng(RNG_SEED).uniform(-50, 50, 10_000),
                        np.arange(-8, 9) * np.pi / 2, [0.0, -0.0, 1e-300, 3e5]])
    chain = kin._chain("dh", np.zeros((1, 5)))
    w = np.empty((1, x.size), complex)
    kin._joint_rotors(chain, x[:, None], np.empty((1, x.size)), np.empty((1, x.size)), w)
    np.testing.assert_allclose(w.real[0], np.cos(x), rtol=0, atol=1e-15)
    np.testing.assert_allclose(-w.imag[0], np.sin(x), rtol=0, atol=1e-15)
    bad = np.array([[np.inf], [np.nan]])
    w = np.empty((1, 2), complex)
    with np.errstate(invalid="ignore"):
        kin._joint_rotors(chain, bad, np.empty((1, 2)), np.empty((1, 2)), w)
    assert np.isnan(w.real).all()


@pytest.mark.parametrize("convention", CONVENTIONS)
@pytest.mark.parametrize("betas", ["none", "some"])
def test_one_pose_path_agrees_with_the_batch(convention, betas):
    """N = 1 runs in Python floats (`_pose_scalar`), N > 1 in NumPy: the same poses to 1e-12 mm,
    with and without Hayati betas (the scalar path has a shortcut for beta = 0)."""
    rng = np.random.default_rng([RNG_SEED, 21, CONVENTIONS.index(convention)])
    params = random_params(rng)
    if betas == "none":
        params[:, kin.BETA] = 0.0
    else:
        params[::2, kin.BETA] = 0.0
    q = rng.uniform(-np.pi, np.pi, (40, 6))
    batch = kin.forward(convention, params, q)
    one = np.array([kin.forward(convention, params, qi)[0] for qi in q])
    single = np.array([kin.forward_single(convention, params, qi) for qi in q])
    np.testing.assert_allclose(one, batch, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(single, one)
    np.testing.assert_allclose(single[7], reference_fk(convention, params, q[7]), atol=1e-10)


def test_plain_dh_shortcut_with_axes_is_the_general_scalar_path():
    """The one-pose shortcut of a standard-DH chain without betas gives the pose and the joint axes
    (what the one-pose IK's Jacobian is made of) bit for bit as the general scalar loop does."""
    import dataclasses

    rng = np.random.default_rng(RNG_SEED + 27)
    params = random_params(rng)
    params[:, kin.BETA] = 0.0
    chain = kin._chain("dh", params)
    general = dataclasses.replace(chain, plain_dh=None)
    assert chain.plain_dh is not None
    for q in rng.uniform(-np.pi, np.pi, (20, 6)).tolist():
        axes, axes_general = [], []
        assert kin._pose_scalar(chain, q, axes) == kin._pose_scalar(general, q, axes_general)
        assert axes == axes_general and len(axes) == 6
        assert kin._pose_scalar(chain, q) == kin._pose_scalar(general, q)


def test_one_pose_with_an_infinite_angle_is_nan_not_an_error():
    params = random_params(np.random.default_rng(RNG_SEED + 22))
    q = np.array([0.1, np.inf, 0.2, 0.0, 0.0, 0.0])
    with np.errstate(invalid="ignore"):
        assert np.isnan(kin.forward_single("dh", params, q)[:3]).all()
        assert np.isnan(kin.forward("mdh", params, q)[0, :3]).all()


def test_constants_follow_the_parameter_values():
    """`_chain` caches the constants of a table by its contents: changing the numbers in place
    (as a caller may) gives the new pose, never the cached one."""
    rng = np.random.default_rng(RNG_SEED + 23)
    params = random_params(rng)
    q = rng.uniform(-1, 1, 6)
    before = kin.forward_single("dh", params, q)
    params[2, kin.A] += 1.0
    after = kin.forward_single("dh", params, q)
    np.testing.assert_allclose(after, reference_fk("dh", params, q), atol=1e-10)
    assert np.abs(after - before).max() > 0.1


def test_forward_rejects_bad_shapes():
    params = np.zeros((6, 5))
    with pytest.raises(ValueError, match="q must have shape"):
        kin.forward("dh", params, np.zeros((3, 5)))
    with pytest.raises(ValueError, match="params must have shape"):
        kin.forward("dh", np.zeros((6, 4)), np.zeros((3, 6)))
    with pytest.raises(ValueError, match="unknown convention"):
        kin.forward("xyz", params, np.zeros((3, 6)))


# ----------------------------------------------------------------------------------------------
# Jacobians against central finite differences


def fd_pose_derivative(f, x0: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of the pose function f(x) -> (N, 4, 4) in every coordinate of x.

    Returns (N, 3, K) position derivatives and (N, 3, K) world-frame angular derivatives, the
    latter from the skew part of dR R^T (dR = [d omega]x R).
    """
    r0 = f(x0)[:, :3, :3]
    dpos, domega = [], []
    for k in range(x0.size):
        e = np.zeros_like(x0)
        e.flat[k] = h
        tp, tm = f(x0 + e), f(x0 - e)
        dpos.append((tp[:, :3, 3] - tm[:, :3, 3]) / (2 * h))
        d_r = (tp[:, :3, :3] - tm[:, :3, :3]) / (2 * h)
        domega.append(vee(d_r @ np.swapaxes(r0, 1, 2)))
    return np.stack(dpos, axis=-1), np.stack(domega, axis=-1)


def assert_jacobian_close(jac: np.ndarray, dpos: np.ndarray, domega: np.ndarray, tol: float = 1e-6):
    for i in range(jac.shape[0]):
        assert relative_error(jac[i, :3], dpos[i]) < tol, f"position rows, configuration {i}"
        assert relative_error(jac[i, 3:], domega[i]) < tol, f"orientation rows, configuration {i}"


@pytest.mark.parametrize("convention", CONVENTIONS)
@pytest.mark.parametrize("trial", range(3))
def test_param_jacobian_matches_finite_differences(convention, trial):
    rng = np.random.default_rng([RNG_SEED, trial, CONVENTIONS.index(convention)])
    n = (6, 6, 4)[trial]
    params = random_params(rng, n)
    q = rng.uniform(-np.pi, np.pi, (5, n))
    jac = kin.param_jacobian(convention, params, q)
    assert jac.shape == (5, 6, 5 * n)

    def f(vec):                                       # kind-major flat vector -> poses
        return kin.forward(convention, vec.reshape(5, n).T, q)

    dpos, domega = fd_pose_derivative(f, params.T.reshape(-1).copy(), h=1e-5)
    assert_jacobian_close(jac, dpos, domega)


def test_param_jacobian_er3b_nominal(er3b):
    """The real robot (beta = 0, parallel joints 2 and 3) at random configurations."""
    rng = np.random.default_rng(RNG_SEED + 3)
    q = rng.uniform(er3b.limits[:, 0], er3b.limits[:, 1], (8, 6))
    jac = er3b.param_jacobian(q)

    def f(vec):
        return kin.forward("dh", vec.reshape(5, 6).T, q)

    dpos, domega = fd_pose_derivative(f, er3b.vector(), h=1e-5)
    assert_jacobian_close(jac, dpos, domega)
    # d flange position / d d1 is the base z axis, whatever the configuration
    np.testing.assert_allclose(jac[:, :3, er3b.param_index("d1")], np.tile([0, 0, 1.0], (8, 1)),
                               atol=1e-12)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_param_jacobian_accepts_precomputed_frames(convention):
    rng = np.random.default_rng(RNG_SEED + 4)
    params = random_params(rng)
    q = rng.uniform(-np.pi, np.pi, (4, 6))
    frames = kin.chain_frames(convention, params, q)
    np.testing.assert_allclose(kin.param_jacobian(convention, params, q, frames),
                               kin.param_jacobian(convention, params, q), atol=0)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_joint_jacobian_matches_finite_differences(convention):
    rng = np.random.default_rng(RNG_SEED + 5)
    params = random_params(rng)
    q = rng.uniform(-np.pi, np.pi, (6, 6))
    jac = kin.joint_jacobian(convention, params, q)
    assert jac.shape == (6, 6, 6)
    for i in range(q.shape[0]):
        dpos, domega = fd_pose_derivative(lambda x: kin.forward(convention, params, x[None]), q[i], 1e-5)
        assert relative_error(jac[i, :3], dpos[0]) < 1e-6
        assert relative_error(jac[i, 3:], domega[0]) < 1e-6


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_joint_jacobian_is_the_theta_block_of_param_jacobian(convention):
    """A joint angle and its theta offset enter the chain identically."""
    rng = np.random.default_rng(RNG_SEED + 6)
    params = random_params(rng)
    q = rng.uniform(-np.pi, np.pi, (3, 6))
    pj = kin.param_jacobian(convention, params, q)
    np.testing.assert_allclose(kin.joint_jacobian(convention, params, q), pj[:, :, 18:24], atol=1e-9)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_jacobian_blocks_agree_with_one_block(convention, monkeypatch):
    """The Jacobians work in blocks of JAC_BLOCK configurations (and `forward` in FK_BLOCK): a batch
    that is not a multiple of the block gives what one block gives, with or without given frames."""
    rng = np.random.default_rng(RNG_SEED + 24)
    params = random_params(rng)
    q = rng.uniform(-np.pi, np.pi, (23, 6))
    pj, jj = kin.param_jacobian(convention, params, q), kin.joint_jacobian(convention, params, q)
    frames = kin.chain_frames(convention, params, q)
    monkeypatch.setattr(kin, "JAC_BLOCK", 5)
    monkeypatch.setattr(kin, "MEMO_MAX_N", 0)           # computed again in small blocks, not remembered
    # small blocks take cos/sin from libm, the whole batch from the half-angle tangent: 1 ulp apart
    np.testing.assert_allclose(kin.param_jacobian(convention, params, q), pj, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kin.param_jacobian(convention, params, q, frames), pj, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kin.joint_jacobian(convention, params, q, frames), jj, rtol=0, atol=1e-12)
    assert kin.param_jacobian(convention, params, np.zeros((0, 6))).shape == (0, 6, 30)
    with pytest.raises(ValueError, match="frames must have shape"):
        kin.param_jacobian(convention, params, q, frames[..., :3])


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_memo_gives_what_the_kinematics_compute(convention, monkeypatch):
    """Small batches keep their poses, frames and parameter Jacobian (`kinematics._memo`): a repeat
    gives the same numbers, bit for bit, as computing afresh (memo off); callers get copies they
    may change; other joints or a table changed in place are computed anew."""
    rng = np.random.default_rng([RNG_SEED, 29, CONVENTIONS.index(convention)])
    params = random_params(rng)
    q = rng.uniform(-np.pi, np.pi, (37, 6))
    pj = kin.param_jacobian(convention, params, q)       # the Jacobian first, then the poses from its frames
    fk = kin.forward(convention, params, q)
    with monkeypatch.context() as m:
        m.setattr(kin, "MEMO_MAX_N", 0)
        fresh_fk, fresh_pj = kin.forward(convention, params, q), kin.param_jacobian(convention, params, q)
    np.testing.assert_array_equal(fk, fresh_fk)
    np.testing.assert_array_equal(pj, fresh_pj)
    fk[:] = 0.0
    pj[:] = 0.0
    np.testing.assert_array_equal(kin.forward(convention, params, q.copy()), fresh_fk)
    np.testing.assert_array_equal(kin.param_jacobian(convention, params, q.copy()), fresh_pj)
    q[3, 2] += 0.1
    assert not np.allclose(kin.forward(convention, params, q)[3], fresh_fk[3])
    params[1, kin.D] += 1.0
    assert not np.allclose(kin.param_jacobian(convention, params, q)[3], fresh_pj[3])


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_joint_jacobian_from_the_memos_frames_is_the_computed_one(convention, monkeypatch):
    """A small batch's joint Jacobian takes its link frames from the memo (filled by `forward` or
    by itself): bit for bit what the blocked path computes."""
    rng = np.random.default_rng([RNG_SEED, 30, CONVENTIONS.index(convention)])
    params = random_params(rng)
    q = rng.uniform(-np.pi, np.pi, (37, 6))
    with monkeypatch.context() as m:
        m.setattr(kin, "MEMO_MAX_N", 0)
        fresh = kin.joint_jacobian(convention, params, q)
    np.testing.assert_array_equal(kin.joint_jacobian(convention, params, q), fresh)     # fills the memo
    kin.forward(convention, params, q)
    np.testing.assert_array_equal(kin.joint_jacobian(convention, params, q.copy()), fresh)


# ----------------------------------------------------------------------------------------------
# inverse kinematics
# ----------------------------------------------------------------------------------------------
# inverse kinematics


def _well_conditioned_configs(model, rng, count, margin=0.3):
    lim = model.finite_limits()
    out = []
    while len(out) < count:
        q = rng.uniform(lim[:, 0] + margin, lim[:, 1] - margin)
        jac = model.joint_jacobian(q[None])[0]
        jac[3:] *= 200.0
        sv = np.linalg.svd(jac, compute_uv=False)
        if sv[-1] / sv[0] > 0.02:
            out.append(q)
    return np.array(out)


def test_ik_round_trip(er3b):
    rng = np.random.default_rng(RNG_SEED + 7)
    q_true = _well_conditioned_configs(er3b, rng, 12)
    target = er3b.fk(q_true)
    q0 = q_true + rng.normal(0, 0.05, q_true.shape)
    res = er3b.ik(target, q0)
    assert res.success.all()
    reached = er3b.fk(res.q)
    pos_err = np.linalg.norm(reached[:, :3, 3] - target[:, :3, 3], axis=1)
    assert pos_err.max() < 1e-6
    rot_err = np.abs(reached[:, :3, :3] - target[:, :3, :3]).max()
    assert rot_err < 1e-9
    np.testing.assert_allclose(res.position_error_mm, pos_err, atol=1e-9)
    assert er3b.within_limits(res.q).all()


def test_ik_mdh_round_trip():
    rng = np.random.default_rng(RNG_SEED + 8)
    params = random_params(rng)
    q_true = rng.uniform(-1, 1, (6, 6))
    target = kin.forward("mdh", params, q_true)
    res = kin.inverse("mdh", params, target, q_true + rng.normal(0, 0.03, q_true.shape))
    reached = kin.forward("mdh", params, res.q)
    ok = res.success
    assert ok.sum() >= 5
    assert np.linalg.norm(reached[ok, :3, 3] - target[ok, :3, 3], axis=1).max() < 1e-6


def test_ik_reports_unreachable_pose(er3b):
    reachable = er3b.fk(np.radians([[10, -20, 30, 0, 40, 0]]))[0]
    far = reachable.copy()
    far[:3, 3] = (2000.0, 0.0, 400.0)                        # the arm reaches about 0.7 m
    res = er3b.ik(np.stack([reachable, far]), np.zeros(6), restarts=1)
    assert res.success.tolist() == [True, False]
    assert res.position_error_mm[1] > 1000.0
    assert er3b.within_limits(res.q).all()


def test_ik_respects_joint_limits(er3b):
    """A pose reachable only with joint 1 outside its (narrowed) limits must fail inside them.

    The ER3B-C30 has no lateral offset, so the wrist centre lies in the vertical plane of joint 1:
    with q1 limited to +-0.2 rad a target generated at q1 = 0.8 rad (or its flip, 0.8 - pi) cannot
    be reached.
    """
    limits = er3b.limits.copy()
    limits[0] = (-0.2, 0.2)
    narrow = type(er3b)(name="narrow", convention="dh", params=er3b.params, limits=limits)
    target = er3b.fk(np.array([[0.8, -0.3, 0.4, 0.2, 0.6, 0.1]]))
    res = narrow.ik(target, np.zeros(6))
    assert not res.success[0]
    assert np.all(res.q[:, 0] >= -0.2) and np.all(res.q[:, 0] <= 0.2)
    assert narrow.within_limits(res.q).all()
    # without the narrowed limit the same start reaches it
    assert er3b.ik(target, np.zeros(6)).success[0]


@pytest.mark.parametrize("limits", [(-np.inf, np.inf), (-np.inf, 3.0), (-3.0, np.inf)],
                         ids=["none", "open-low", "open-high"])
def test_ik_restarts_with_infinite_limits(er3b, limits):
    """Robot files may omit limits (then +-inf); the random restarts must still draw finite
    starts. This raised OverflowError ("Range exceeds valid bounds") in rng.uniform."""
    model = type(er3b)(name="open", convention="dh", params=er3b.params,
                       limits=np.tile(limits, (6, 1)))
    q_true = np.array([0.4, -0.6, 0.5, 0.3, 0.7, -0.2])
    target = model.fk(q_true[None])[0]
    far = target.copy()
    far[:3, 3] = (2000.0, 0.0, 400.0)
    # the far pose always needs restarts; the reachable one starts far from its answer
    res = model.ik(np.stack([target, far]), np.array([q_true, q_true]) + [[2.5] * 6, [0.0] * 6],
                   restarts=8)
    assert res.success.tolist() == [True, False]
    assert np.isfinite(res.q).all() and model.within_limits(res.q).all()


def test_ik_more_restarts_never_give_a_worse_answer(er3b):
    """For a pose that stays unsolved, each restart may only improve the returned q (the cost
    |position error|^2 + (length_scale x rotation error)^2 is non-increasing in `restarts`)."""
    model = type(er3b)(name="open-low", convention="dh", params=er3b.params,
                       limits=np.tile([-np.inf, 3.0], (6, 1)))
    q_true = np.array([0.4, -0.6, 0.5, 0.3, 0.7, -0.2])
    target = model.fk(q_true[None])
    costs = []
    for restarts in range(5):
        res = model.ik(target, q_true + 2.5, restarts=restarts, length_scale_mm=200.0)
        costs.append(res.position_error_mm[0] ** 2 + (200.0 * res.rotation_error_rad[0]) ** 2)
    assert np.all(np.diff(costs) <= 1e-9 * max(costs)), costs


def test_rotation_vector_of_one_matrix_matches_scipy():
    """The one-pose IK's rotation error is scipy's Rotation.as_rotvec, written out: compare on
    random rotations, tiny ones and turns near pi (every quaternion branch)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(RNG_SEED + 25)
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 100), rng.uniform(0, 1e-4, 100),
                             np.pi - rng.uniform(0, 1e-6, 100)])
    mats = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    expected = Rotation.from_matrix(mats).as_rotvec()
    got = np.array([kin._rotvec_scalar(*m.ravel().tolist()) for m in mats])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13)


def test_batch_rotation_vectors_match_scipy():
    """The batch IK's rotation error (`rotation_error`, `_rotvec_batch`) is scipy's
    Rotation.as_rotvec in NumPy passes: every quaternion branch, tiny turns, turns near pi and
    the half turns about the axes (where the branch choice ties)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(RNG_SEED + 27)
    axes = rng.normal(size=(600, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 200), rng.uniform(0, 1e-4, 200),
                             np.pi - rng.uniform(0, 1e-6, 200)])
    mats = np.concatenate((Rotation.from_rotvec(axes * angles[:, None]).as_matrix(),
                           [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]))
    expected = Rotation.from_matrix(mats).as_rotvec()
    np.testing.assert_allclose(kin._rotvec_batch(mats), expected, rtol=0, atol=1e-13)
    other = Rotation.random(50, random_state=3).as_matrix()
    np.testing.assert_allclose(kin.rotation_error(other @ mats[:50], mats[:50]),
                               Rotation.from_matrix(other).as_rotvec(), rtol=0, atol=1e-12)


def test_batch_ik_answers_do_not_depend_on_the_batch():
    """The batch IK iterates only the poses not yet converged: a pose gets the same answer,
    success and residual alone (with one twin, so that the batch code runs) as among many
    others, reachable or not, that take many more iterations. (Restarts draw their random
    starts for all the failed poses of a batch at once, so they are left out here.)"""
    rng = np.random.default_rng([RNG_SEED, 28])
    params = random_params(rng)
    limits = np.tile([-3.0, 3.0], (6, 1))
    q_true = rng.uniform(-1.5, 1.5, (40, 6))
    target = kin.forward("dh", params, q_true)
    target[::7, :3, 3] += 5000.0                              # unreachable: every restart runs
    q0 = q_true + rng.normal(0, 0.3, q_true.shape)
    many = kin.inverse("dh", params, target, q0, limits, restarts=0)
    assert not many.success[::7].any() and many.success.sum() >= 25
    for i in range(0, 40, 3):
        few = kin.inverse("dh", params, target[[i, i]], q0[[i, i]], limits, restarts=0)
        assert few.success[0] == many.success[i]
        if few.success[0]:
            np.testing.assert_allclose(few.q[0], many.q[i], rtol=0, atol=1e-9)
        else:
            assert few.position_error_mm[0] == pytest.approx(many.position_error_mm[i], rel=1e-6)


def test_skipped_poses_are_not_solved_and_the_others_answer_as_before():
    """``skip``: a skipped pose comes back at its start, unsuccessful, and takes no iteration or
    restart; every other pose gets the answer it gets without the skip (without restarts, whose
    random starts are drawn for all the failed poses of a batch at once), in both front ends."""
    rng = np.random.default_rng([RNG_SEED, 29])
    params = random_params(rng)
    limits = np.tile([-3.0, 3.0], (6, 1))
    q_true = rng.uniform(-1.5, 1.5, (30, 6))
    target = kin.forward("dh", params, q_true)
    target[::5, :3, 3] += 5000.0                              # unreachable: skipped below
    q0 = q_true + rng.normal(0, 0.2, q_true.shape)
    skip = np.zeros(30, dtype=bool)
    skip[::5] = True
    skip[1] = True                                            # a reachable pose skipped too
    plain = kin.inverse("dh", params, target[~skip], q0[~skip], limits, restarts=0)
    assert plain.success.sum() >= 20
    kin.clear_caches()
    got = kin.inverse("dh", params, target, q0, limits, restarts=0, skip=skip)
    assert not got.success[skip].any()
    np.testing.assert_array_equal(got.q[skip], q0[skip])
    np.testing.assert_allclose(got.q[~skip], plain.q, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.success[~skip], plain.success)
    assert got.iterations == plain.iterations                 # the unreachable ones ran no iteration
    urdf_like = kin.inverse_generic(lambda q: kin.forward("dh", params, q), lambda q: kin.joint_jacobian("dh", params, q),
                                    6, target, q0, limits, restarts=0, skip=skip)
    np.testing.assert_allclose(urdf_like.q, got.q, rtol=0, atol=1e-12)
    assert not urdf_like.success[skip].any()


def test_ik_memo_answers_only_what_the_seed_cannot_change(monkeypatch):
    """`inverse` keeps its last batch answers: a repeat (any seed) where no restart drew random
    starts is the same answer, bit for bit, as computing afresh; where restarts drew, another seed
    is computed anew (its draws differ) and the same seed is the same answer; callers get copies."""
    rng = np.random.default_rng([RNG_SEED, 30])
    params = random_params(rng)
    limits = np.tile([-3.0, 3.0], (6, 1))
    q_true = rng.uniform(-1.5, 1.5, (12, 6))
    target = kin.forward("dh", params, q_true)
    q0 = q_true + rng.normal(0, 0.05, q_true.shape)
    first = kin.inverse("dh", params, target, q0, limits, seed=1)
    assert first.success.all()
    with monkeypatch.context() as m:
        m.setattr(kin, "IK_MEMO_MAX_N", 0)
        fresh = kin.inverse("dh", params, target, q0, limits, seed=7)
    again = kin.inverse("dh", params, target, q0, limits, seed=7)
    np.testing.assert_array_equal(again.q, fresh.q)
    np.testing.assert_array_equal(again.q, first.q)
    again.q[:] = 0.0
    np.testing.assert_array_equal(kin.inverse("dh", params, target, q0, limits, seed=7).q, fresh.q)
    _check_memo_where_restarts_draw(monkeypatch, params, target, q0, limits, slice(None, None, 3))


def _check_memo_where_restarts_draw(monkeypatch, params, target, q0, limits, rows):
    """With the ``rows`` of the targets out of reach (the restarts draw random starts), another
    seed is computed anew and the same seed gives the kept answer."""
    far = target.copy()
    far[rows, :3, 3] += 5000.0
    a = kin.inverse("dh", params, far, q0, limits, seed=1, restarts=2)
    b = kin.inverse("dh", params, far, q0, limits, seed=2, restarts=2)
    with monkeypatch.context() as m:
        m.setattr(kin, "IK_MEMO_MAX_N", 0)
        b_fresh = kin.inverse("dh", params, far, q0, limits, seed=2, restarts=2)
    np.testing.assert_array_equal(b.q, b_fresh.q)
    assert not np.array_equal(a.q[rows], b.q[rows])
    np.testing.assert_array_equal(kin.inverse("dh", params, far, q0, limits, seed=1, restarts=2).q, a.q)


def test_ik_memo_keeps_one_pose_answers_by_the_same_rule(monkeypatch):
    """A single pose (the controller's first pose of a plan, the same in every session) is kept as
    a batch is: a repeat is the same answer as computing afresh, for any seed where no restart drew,
    and for the same seed only where one did."""
    rng = np.random.default_rng([RNG_SEED, 31])
    params = random_params(rng)
    limits = np.tile([-3.0, 3.0], (6, 1))
    q_true = rng.uniform(-1.5, 1.5, (1, 6))
    target = kin.forward("dh", params, q_true)
    q0 = q_true + 0.05
    first = kin.inverse("dh", params, target, q0, limits, seed=1)
    with monkeypatch.context() as m:
        m.setattr(kin, "IK_MEMO_MAX_N", 0)
        fresh = kin.inverse("dh", params, target, q0, limits, seed=7)
    assert first.success.all()
    np.testing.assert_array_equal(kin.inverse("dh", params, target, q0, limits, seed=7).q, fresh.q)
    _check_memo_where_restarts_draw(monkeypatch, params, target, q0, limits, slice(0, 1))


@pytest.mark.parametrize("convention", CONVENTIONS)
@pytest.mark.parametrize("betas", ["none", "some"])
def test_one_pose_ik_is_the_batch_iteration(convention, betas):
    """IK of one pose runs in Python floats (`_inverse_one`): the same iteration as the batch (here
    the pose twice, so that the batch code runs), so the same answers, successes and iteration
    counts; an unreachable pose fails both ways after every restart. Without betas a standard-DH
    chain takes the scalar path's shortcut (`_pose_plain_dh` with axes)."""
    rng = np.random.default_rng([RNG_SEED, 26, CONVENTIONS.index(convention)])
    params = random_params(rng)
    params[::2, kin.BETA] = 0.0
    if betas == "none":
        params[:, kin.BETA] = 0.0
        assert (kin._chain(convention, params).plain_dh is not None) == (convention == "dh")
    limits = np.tile([-3.0, 3.0], (6, 1))
    q_true = rng.uniform(-1.5, 1.5, (8, 6))
    target = kin.forward(convention, params, q_true)
    target[-1, :3, 3] += 5000.0                               # unreachable: every restart runs
    q0 = q_true + rng.normal(0, 0.1, q_true.shape)
    for i in range(q_true.shape[0]):
        one = kin.inverse(convention, params, target[i], q0[i], limits, restarts=2)
        batch = kin.inverse(convention, params, target[[i, i]], q0[[i, i]], limits, restarts=2)
        assert one.success[0] == batch.success[0]
        assert one.near_singular[0] == batch.near_singular[0]
        assert one.iterations == batch.iterations
        if one.success[0]:
            np.testing.assert_allclose(one.q[0], batch.q[0], rtol=0, atol=1e-9)
            assert one.position_error_mm[0] < 1e-7 and one.rotation_error_rad[0] < 1e-10
    assert not one.success[0] and one.position_error_mm[0] > 1000.0


# ----------------------------------------------------------------------------------------------
# frame_from_z


vector3 = st.tuples(*(st.floats(-10, 10, **finite),) * 3).filter(lambda v: np.linalg.norm(v) > 1e-3)


@settings(max_examples=100, deadline=None)
@given(z=vector3, roll=st.floats(-7, 7, **finite))
def test_frame_from_z_is_a_proper_rotation(z, roll):
    r = kin.frame_from_z(np.array([z]), roll)
    assert r.shape == (1, 3, 3)
    r = r[0]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(r[:, 2], np.array(z) / np.linalg.norm(z), atol=1e-12)
    # roll turns x about z: the angle between x(roll) and x(0) is the roll
    r0 = kin.frame_from_z(np.array([z]), 0.0)[0]
    assert r[:, 0] @ r0[:, 0] == pytest.approx(np.cos(roll), abs=1e-12)
    assert np.cross(r0[:, 0], r[:, 0]) @ r[:, 2] == pytest.approx(np.sin(roll), abs=1e-12)


def test_frame_from_z_reference_axis_and_batch():
    z = np.array([[0, 0, -1.0], [1, 0, 0], [0, 3, 4.0]])
    r = kin.frame_from_z(z, [0.0, 0.0, 0.5])
    # roll 0: x is x_ref = (1,0,0) projected normal to z
    np.testing.assert_allclose(r[0], [[1, 0, 0], [0, -1, 0], [0, 0, -1]], atol=1e-15)
    # z parallel to x_ref falls back to the y axis as reference
    np.testing.assert_allclose(r[1][:, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(r[1][:, 2], [1, 0, 0], atol=1e-15)
    assert np.linalg.det(r[1]) == pytest.approx(1.0)
    np.testing.assert_allclose(r[2][:, 2], [0, 0.6, 0.8], atol=1e-15)
