"""Serial-chain kinematics: batch forward kinematics, joint and parameter Jacobians, inverse kinematics.

Conventions (paper eq. 1 and Craig), for joint j with parameters a_j [mm], alpha_j [rad], d_j [mm],
theta_j [rad] (offset added to the joint angle q_j) and Hayati's beta_j [rad]:

* ``"dh"``  (standard DH, paper eq. 1):  T_j = Rz(theta_j + q_j) Tz(d_j) Tx(a_j) Rx(alpha_j) Ry(beta_j)
* ``"mdh"`` (modified DH, Craig):        T_j = Rx(alpha_j) Tx(a_j) Ry(beta_j) Rz(theta_j + q_j) Tz(d_j)
  where joint j's ``a`` and ``alpha`` are Craig's a_{j-1} and alpha_{j-1}.

The flange pose is T = T_1 T_2 ... T_n (paper eq. 2) in the robot base frame.

Parameters are held as an array ``params`` of shape (n, 5) with columns ``PARAM_KINDS`` =
(a, alpha, d, theta, beta), lengths in mm and angles in radians. The flat parameter vector used by
identification is kind-major: [a_1..a_n, alpha_1..alpha_n, d_1..d_n, theta_1..theta_n, beta_1..beta_n].

Everything is vectorised over a batch of N joint vectors, with the per-model constants computed
once per parameter table (`_chain`, cached by content). A joint costs two NumPy passes over a block
of frames (N, 3, 4): the right product with Rz is one complex multiplication of the column pair
C0 + i C1, the constant factor one matrix product with a 4x4. The Jacobians run structure-of-arrays
(N innermost) in blocks that stay in cache. One pose (N = 1) runs in plain Python floats.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from . import lru
from .transforms import norm

PARAM_KINDS = ("a", "alpha", "d", "theta", "beta")
LENGTH_KINDS = frozenset({"a", "d"})
CONVENTIONS = ("dh", "mdh")
A, ALPHA, D, THETA, BETA = range(5)


#: configurations per block in `forward`: the working frames, (block, 3, 4), stay in cache
FK_BLOCK = 2048

#: configurations per block in the Jacobians (their temporaries stay in cache)
JAC_BLOCK = 512

#: below this many angles per block, cos and sin come straight from libm (np.cos, np.sin): the
#: half-angle route (see `_joint_rotors`) costs more NumPy calls than it saves
EXACT_TRIG_MAX = 128

#: parameter tables whose constants `_chain` keeps (a calibration makes a new table per step)
CHAIN_CACHE_SIZE = 64


@dataclass(frozen=True, eq=False)
class _Chain:
    """Everything about one parameter table that does not depend on the joint angles.

    ``factors[j]`` is joint j's constant 4x4 factor K_j, applied on the right of the running frame:
    dh: T_j = Rz(theta_j + q_j) K_j with K_j = Tz(d) Tx(a) Rx(alpha) Ry(beta); mdh: T_j = K_j
    Rz(theta_j + q_j) with K_j = Rx(alpha) Tx(a) Ry(beta) Tz(d) (Tz and Rz commute). ``joints``
    holds the same constants as Python floats for the scalar (one-pose) path.
    """

    convention: str
    n: int                           # joints
    params: np.ndarray               # (n, 5) a [mm], alpha, d [mm], theta, beta [rad]
    neg_theta: np.ndarray            # (n, 1) -theta [rad]
    neg_half_theta: np.ndarray       # (n, 1) -theta / 2 [rad]
    factors: np.ndarray              # (n, 4, 4)
    joints: tuple                    # per joint (theta, a, d, plain, ca, sa, Rx(alpha)Ry(beta) entries)
    screw_links: np.ndarray          # (5, n) link whose frame holds each parameter's screw axis
    screw_columns: np.ndarray        # (5, n) and the column (x, y, z) of that frame; link n + 1: none
    lever_links: np.ndarray          # (5, n) link whose origin the screw axis passes through
    cos_beta: np.ndarray | None      # (n, 1) cos(beta), sin(beta) where some beta is not zero, else None
    sin_beta: np.ndarray | None
    plain_dh: tuple | None           # standard DH without beta: per joint (theta, a, d, ca, sa), else None


def _build_chain(convention: str, params: np.ndarray) -> _Chain:
    params = params.copy()
    params.setflags(write=False)
    factors, joints = [], []                           # factors: the 4x4 entries, row by row, flat
    for a, alpha, d, theta, beta in params.tolist():   # Python floats: NumPy scalars are far slower
        ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
        r00, r02 = cb, sb                              # Rx(alpha) Ry(beta), written out
        r10, r11, r12 = sa * sb, ca, -sa * cb
        r20, r21, r22 = -ca * sb, sa, ca * cb
        if convention == "dh":
            tx, ty, tz = a, 0.0, d
        else:                                          # (a, 0, 0) + d r[:, 2]
            tx, ty, tz = a + d * r02, 0.0 + d * r12, 0.0 + d * r22
        factors += (r00, 0.0, r02, tx, r10, r11, r12, ty, r20, r21, r22, tz, 0.0, 0.0, 0.0, 1.0)
        joints.append((theta, a, d, beta == 0.0, r11, r21, r00, r10, r20, r02, r12, r22))
    factors = np.array(factors, dtype=float).reshape(params.shape[0], 4, 4)
    factors.setflags(write=False)
    theta = params[:, THETA:THETA + 1]
    links, columns, levers = _screws(convention, params.shape[0])
    beta = params[:, BETA:BETA + 1]
    has_beta = not all(j[3] for j in joints)           # some beta is not zero (or is nan)
    return _Chain(convention, params.shape[0], params, -theta, -0.5 * theta, factors, tuple(joints),
                  links, columns, levers, np.cos(beta) if has_beta else None, np.sin(beta) if has_beta else None,
                  tuple((j[0], j[1], j[2], j[4], j[5]) for j in joints)
                  if convention == "dh" and not has_beta else None)


_SCREWS: dict[tuple[str, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _screws(convention: str, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(screw_links, screw_columns, lever_links) of `_Chain` (5, n) each: they depend on the
    convention and the number of joints only (cached, read-only)."""
    hit = _SCREWS.get((convention, n))
    if hit is not None:
        return hit
    j = np.arange(n)
    none = np.full(n, n + 1)                       # the all-zero frame after the last link
    if convention == "dh":   # alpha: x_j (through o_j), theta: z_{j-1} (o_{j-1}), beta: y_j (o_j)
        links = (none, j + 1, none, j, j + 1)
        columns = (0, 0, 0, 2, 1)
        levers = (j + 1, j + 1, j + 1, j, j + 1)
    else:                    # alpha: x_{j-1} (o_{j-1}), theta: z_j (o_j), beta: computed
        links = (none, j, none, j + 1, none)
        columns = (0, 0, 0, 2, 0)
        levers = (j + 1, j, j + 1, j + 1, j + 1)
    out = (np.array(links), np.array([np.full(n, c) for c in columns]), np.array(levers))
    for v in out:
        v.setflags(write=False)
    _SCREWS[(convention, n)] = out
    return out


_CHAINS: dict[tuple, _Chain] = {}


def _chain(convention: str, params: np.ndarray) -> _Chain:
    """The (cached) constants of a parameter table; checks the convention and the table's shape.

    The cache key holds the convention, the shape and the bytes of the table, so a hit is a table
    already checked (the checks run on a miss only)."""
    params = np.asarray(params, dtype=float)
    key = (convention, params.shape, params.tobytes())
    chain = _CHAINS.get(key)
    if chain is None:
        if convention not in CONVENTIONS:
            raise ValueError(f"unknown convention {convention!r}; expected one of {CONVENTIONS}")
        if params.ndim != 2 or params.shape[1] != 5:
            raise ValueError(f"params must have shape (n, 5), got {params.shape}")
        chain = _build_chain(convention, params)
        lru.put(_CHAINS, key, chain, CHAIN_CACHE_SIZE)
    return chain


def _joint_vectors(q: np.ndarray, n: int) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != n:
        raise ValueError(f"q must have shape (N, {n}), got {q.shape}")
    return q


# ---------------------------------------------------------------------------------------------- batch


def _joint_rotors(chain: _Chain, q: np.ndarray, t: np.ndarray, h: np.ndarray, w: np.ndarray) -> None:
    """w[j] = exp(-i (theta_j + q_j)) = cos - i sin for a block q (m, n), into w (n, m) complex.

    Multiplying the complex column pair C0 + i C1 of a frame by w[j] is the right product with
    Rz(theta_j + q_j): one complex multiplication instead of four real products and two sums.
    t and h are (n, m) scratch arrays. Small blocks take cos and sin from libm; large ones from
    the half-angle tangent t = tan(-phi/2): cos = h - 1, -sin = t h with h = 2 / (1 + t^2).
    NumPy (2.x, x86-64) evaluates float64 ``tan`` with SIMD but ``sin`` and ``cos`` with scalar
    libm calls, so this is several times faster; it agrees with them to about 1 ulp. |tan(x/2)|
    stays below ~1e19 for every finite double, so t^2 never overflows; inf/nan give nan.
    """
    if t.size <= EXACT_TRIG_MAX:
        np.multiply(q.T, -1.0, out=t)
        t += chain.neg_theta                       # -phi
        np.cos(t, out=w.real)
        np.sin(t, out=w.imag)
        return
    np.multiply(q.T, -0.5, out=t)
    t += chain.neg_half_theta
    np.tan(t, out=t)
    np.multiply(t, t, out=h)
    h += 1.0
    np.divide(2.0, h, out=h)
    np.subtract(h, 1.0, out=w.real)                # cos(phi)
    np.multiply(t, h, out=w.imag)                  # -sin(phi)


def _columns01(frames: np.ndarray) -> np.ndarray:
    """The complex view C0 + i C1 (...) of frames (..., 4) whose last axis is a row's four columns."""
    return frames.view(complex)[..., 0]


def _frames(chain: _Chain, q: np.ndarray) -> np.ndarray:
    """World frames of every link, G (n + 1, N, 3, 4): G[0] = [I | 0], G[j] = top rows of T_1...T_j.

    Computed row-major by frame row, (n + 1, 3, N, 4), and returned as a view in the order above:
    a frame row's column pair (C0 + i C1) of all N configurations is then one complex array of
    stride one row, whose product with the joint rotors runs along N, not three rows at a time
    (11 -> 7 us for N = 2048); the constant factor is still one (3N, 4) x (4, 4) product."""
    n, big_n = chain.n, q.shape[0]
    g = np.empty((n + 1, 3, big_n, 4))
    g[0] = _IDENTITY34[:, None, :]
    t, h = np.empty((n, big_n)), np.empty((n, big_n))
    w = np.empty((n, big_n), complex)
    _joint_rotors(chain, q, t, h, w)
    w = w[:, None, :]
    g_z, g_rows = _columns01(g), g.reshape(n + 1, 3 * big_n, 4)
    factors = chain.factors
    if chain.convention == "dh":                 # G[j+1] = (G[j] Rz) K_j
        # G[j] Rz is made in place and G[j] restored after the loop, all links in one pass
        # (Rz changes only columns 0 and 1: times w, then times conj(w) = 1/w)
        for j in range(n):
            np.multiply(g_z[j], w[j], out=g_z[j])
            np.dot(g_rows[j], factors[j], out=g_rows[j + 1])     # 2-D: dot is ~0.7 us faster than matmul
        np.multiply(g_z[:n], np.conj(w), out=g_z[:n])
    else:                                         # G[j+1] = (G[j] K_j) Rz
        for j in range(n):
            np.dot(g_rows[j], factors[j], out=g_rows[j + 1])
            np.multiply(g_z[j + 1], w[j], out=g_z[j + 1])
    return g.transpose(0, 2, 1, 3)


_IDENTITY34 = np.eye(3, 4)

#: batches up to this many configurations keep their link frames, flange poses and parameter
#: Jacobian in a small memo (`_memo`): a calibration evaluates the same robot at the same joints
#: many times (every step that moves only the nuisance unknowns, the identifiability checks), and
#: its constraints ask for the poses and then the Jacobian of the same joints
MEMO_MAX_N = 512
MEMO_SIZE = 8


class _MemoEntry:
    """What `forward` and `param_jacobian` computed for one (parameter table, joints) pair."""

    __slots__ = ("frames", "poses", "param_jacobian")

    def __init__(self):
        self.frames: np.ndarray | None = None           # (n + 1, N, 3, 4), from `_frames`
        self.poses: np.ndarray | None = None            # (N, 4, 4)
        self.param_jacobian: np.ndarray | None = None   # (N, 6, 5n)


_MEMO: dict[tuple, _MemoEntry] = {}


def _memo(chain: _Chain, q: np.ndarray) -> _MemoEntry:
    """The memo entry of a (small) batch: keyed by the convention and the bytes of the parameter
    table and of q, so that equal numbers hit whatever arrays hold them; callers get copies of
    what it holds. The least recently used entry goes when the memo is full."""
    key = (chain.convention, chain.params.tobytes(), q.shape, q.tobytes())
    entry = _MEMO.get(key)
    if entry is not None:
        lru.touch(_MEMO, key)
        return entry
    entry = _MemoEntry()
    lru.put(_MEMO, key, entry, MEMO_SIZE)
    return entry





def clear_caches() -> None:
    """Forget every kept constant and answer (the tables' constants, the batch memo, the IK's):
    for benchmarks that time a computation from a cold start, as on new data."""
    _CHAINS.clear()
    _MEMO.clear()
    _IK_MEMO.clear()


def _forward_batch(chain: _Chain, q: np.ndarray) -> np.ndarray:
    n, big_n = chain.n, q.shape[0]
    out = np.empty((big_n, 4, 4))
    # blocks of equal size, at most FK_BLOCK (a block of more than a few configurations takes
    # its cos and sin from the half-angle tangent, whatever its size: see `_joint_rotors`)
    blocks = max(1, -(-big_n // FK_BLOCK))
    size = -(-big_n // blocks) if big_n else 0
    bufs = np.empty((2, size, 3, 4))
    t, h = np.empty((n, size)), np.empty((n, size))
    w = np.empty((n, size), complex)
    dh = chain.convention == "dh"
    full = [(_columns01(b), b.reshape(-1, 4)) for b in (bufs[0], bufs[1])]
    for start in range(0, big_n, size or 1):
        stop = min(start + size, big_n)
        m = stop - start
        wm = w[:, :m]
        _joint_rotors(chain, q[start:stop], t[:, :m], h[:, :m], wm)
        wv = wm[:, :, None]
        views = full if m == size else [(_columns01(b), b.reshape(-1, 4)) for b in (bufs[0, :m], bufs[1, :m])]
        bufs[0, :m] = _IDENTITY34
        k = 0                                     # bufs[k] holds the running frame
        for j in range(n):
            if dh:                                # frame <- frame Rz K_j
                np.multiply(views[k][0], wv[j], out=views[k][0])
            np.dot(views[k][1], chain.factors[j], out=views[1 - k][1])
            k = 1 - k
            if not dh:                            # frame <- frame K_j Rz
                np.multiply(views[k][0], wv[j], out=views[k][0])
        block = out[start:stop]
        block[:, :3] = bufs[k, :m]
        block[:, 3] = _BOTTOM_ROW                 # while the block is in cache
    return out


_BOTTOM_ROW = np.array([0.0, 0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------------------------- one pose
# A single pose costs ~100 small NumPy calls in the batch code; in plain Python floats it is a few
# hundred multiply-adds. The DH structure is used as in the batch code: the right product with
# Rz mixes only columns 0 and 1, and a joint without beta has K = Tz Tx Rx (Rx mixes columns 1, 2).


def _pose_plain_dh(joints: tuple, q, axes: list | None = None) -> tuple:
    """`_pose_scalar` of a standard-DH chain without betas (every joint Rz Tz Tx Rx): the same
    numbers, and with ``axes`` the same joint axes, without the branches (the one-pose FK and IK of
    a nominal robot, a few microseconds)."""
    cos, sin = math.cos, math.sin
    if axes is not None:
        axes.append((0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    theta, a, d, ca, sa = joints[0]
    f = q[0] + theta
    c = cos(f)
    s = sin(f)
    r00, r01, r02, px = c, -ca * s, sa * s, a * c
    r10, r11, r12, py = s, ca * c, -sa * c, a * s
    r20, r21, r22, pz = 0.0, sa, ca, d
    for (theta, a, d, ca, sa), qj in zip(joints[1:], q[1:]):
        if axes is not None:
            axes.append((r02, r12, r22, px, py, pz))
        f = qj + theta
        c = cos(f)
        s = sin(f)
        u0x = c * r00 + s * r01
        u1x = c * r01 - s * r00
        u0y = c * r10 + s * r11
        u1y = c * r11 - s * r10
        u0z = c * r20 + s * r21
        u1z = c * r21 - s * r20
        px += a * u0x + d * r02
        py += a * u0y + d * r12
        pz += a * u0z + d * r22
        r00, r01, r02 = u0x, ca * u1x + sa * r02, ca * r02 - sa * u1x
        r10, r11, r12 = u0y, ca * u1y + sa * r12, ca * r12 - sa * u1y
        r20, r21, r22 = u0z, ca * u1z + sa * r22, ca * r22 - sa * u1z
    return (r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz, 0.0, 0.0, 0.0, 1.0)


def _pose_scalar(chain: _Chain, q, axes: list | None = None) -> tuple:
    """Flange pose of one joint vector q (n floats, rad) as 16 floats, row-major 4x4 [mm].

    With ``axes`` (a list), appends each joint's axis and a point on it, (ux, uy, uz, ox, oy, oz),
    in world coordinates: what the joint Jacobian needs. Raises ValueError on an infinite angle.
    """
    if chain.plain_dh is not None:
        return _pose_plain_dh(chain.plain_dh, q, axes)
    cos, sin = math.cos, math.sin
    joints = chain.joints
    theta, a, d, plain, ca, sa = joints[0][:6]
    if not plain:                                  # start from the identity
        r00 = r11 = r22 = 1.0
        r01 = r02 = r10 = r12 = r20 = r21 = px = py = pz = 0.0
    elif chain.convention == "dh":                 # T_1 = Rz(phi) Tz(d) Tx(a) Rx(alpha), written out
        if axes is not None:
            axes.append((0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
        f = q[0] + theta
        c = cos(f)
        s = sin(f)
        r00, r01, r02, px = c, -ca * s, sa * s, a * c
        r10, r11, r12, py = s, ca * c, -sa * c, a * s
        r20, r21, r22, pz = 0.0, sa, ca, d
        joints, q = joints[1:], q[1:]
    else:                                          # T_1 = Rx(alpha) Tx(a) Rz(phi) Tz(d)
        f = q[0] + theta
        c = cos(f)
        s = sin(f)
        r00, r01, r02, px = c, -s, 0.0, a
        r10, r11, r12, py = ca * s, ca * c, -sa, -d * sa
        r20, r21, r22, pz = sa * s, sa * c, ca, d * ca
        if axes is not None:
            axes.append((r02, r12, r22, px, py, pz))
        joints, q = joints[1:], q[1:]
    if chain.convention == "dh":
        for (theta, a, d, plain, ca, sa, k00, k10, k20, k02, k12, k22), qj in zip(joints, q):
            if axes is not None:
                axes.append((r02, r12, r22, px, py, pz))
            f = qj + theta
            c = cos(f)
            s = sin(f)
            u0x = c * r00 + s * r01
            u1x = c * r01 - s * r00
            u0y = c * r10 + s * r11
            u1y = c * r11 - s * r10
            u0z = c * r20 + s * r21
            u1z = c * r21 - s * r20
            px += a * u0x + d * r02
            py += a * u0y + d * r12
            pz += a * u0z + d * r22
            if plain:
                r00, r01, r02 = u0x, ca * u1x + sa * r02, ca * r02 - sa * u1x
                r10, r11, r12 = u0y, ca * u1y + sa * r12, ca * r12 - sa * u1y
                r20, r21, r22 = u0z, ca * u1z + sa * r22, ca * r22 - sa * u1z
            else:
                r00, r01, r02 = (k00 * u0x + k10 * u1x + k20 * r02, ca * u1x + sa * r02,
                                 k02 * u0x + k12 * u1x + k22 * r02)
                r10, r11, r12 = (k00 * u0y + k10 * u1y + k20 * r12, ca * u1y + sa * r12,
                                 k02 * u0y + k12 * u1y + k22 * r12)
                r20, r21, r22 = (k00 * u0z + k10 * u1z + k20 * r22, ca * u1z + sa * r22,
                                 k02 * u0z + k12 * u1z + k22 * r22)
    else:
        for (theta, a, d, plain, ca, sa, k00, k10, k20, k02, k12, k22), qj in zip(joints, q):
            px += a * r00                          # Tx(a) after Rx(alpha), which keeps column 0
            py += a * r10
            pz += a * r20
            if plain:
                v0x, v1x, r02 = r00, ca * r01 + sa * r02, ca * r02 - sa * r01
                v0y, v1y, r12 = r10, ca * r11 + sa * r12, ca * r12 - sa * r11
                v0z, v1z, r22 = r20, ca * r21 + sa * r22, ca * r22 - sa * r21
            else:
                v0x, v1x, r02 = (k00 * r00 + k10 * r01 + k20 * r02, ca * r01 + sa * r02,
                                 k02 * r00 + k12 * r01 + k22 * r02)
                v0y, v1y, r12 = (k00 * r10 + k10 * r11 + k20 * r12, ca * r11 + sa * r12,
                                 k02 * r10 + k12 * r11 + k22 * r12)
                v0z, v1z, r22 = (k00 * r20 + k10 * r21 + k20 * r22, ca * r21 + sa * r22,
                                 k02 * r20 + k12 * r21 + k22 * r22)
            f = qj + theta
            c = cos(f)
            s = sin(f)
            r00, r01 = c * v0x + s * v1x, c * v1x - s * v0x
            r10, r11 = c * v0y + s * v1y, c * v1y - s * v0y
            r20, r21 = c * v0z + s * v1z, c * v1z - s * v0z
            px += d * r02
            py += d * r12
            pz += d * r22
            if axes is not None:
                axes.append((r02, r12, r22, px, py, pz))
    return (r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz, 0.0, 0.0, 0.0, 1.0)


# ---------------------------------------------------------------------------------------------- public


def chain_frames(convention: str, params: np.ndarray, q: np.ndarray) -> np.ndarray:
    """World frames of every link, structure-of-arrays.

    Returns F of shape (n + 1, 3, 4, N): F[0] is the base frame (identity), F[j] the top 3x4 block of
    T_1...T_j for each of the N joint vectors in ``q`` (shape (N, n), radians). Translations in mm.
    """
    chain = _chain(convention, params)
    q = _joint_vectors(q, chain.n)
    return np.ascontiguousarray(_frames(chain, q).transpose(0, 2, 3, 1))


def forward(convention: str, params: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Flange poses for a batch of joint vectors (paper eq. 2).

    q: (N, n) joint angles [rad] (a single (n,) vector is treated as N = 1).
    Returns (N, 4, 4) homogeneous transforms, translation in mm.

    N = 1 runs in plain Python floats (a few microseconds); larger batches in blocks of
    `FK_BLOCK` configurations whose working frames stay in cache, two NumPy passes per joint.
    """
    chain = _chain(convention, params)
    q = _joint_vectors(q, chain.n)
    if q.shape[0] == 1:
        try:
            return np.fromiter(_pose_scalar(chain, q[0].tolist()), float, 16).reshape(1, 4, 4)
        except ValueError:                          # math.cos(inf): let NumPy give nan
            pass
    if q.shape[0] > MEMO_MAX_N:
        return _forward_batch(chain, q)
    entry = _memo(chain, q)
    if entry.poses is None:
        if entry.frames is None:
            entry.frames = _frames(chain, q)
        poses = np.empty((q.shape[0], 4, 4))
        poses[:, :3] = entry.frames[-1]
        poses[:, 3, :3] = 0.0
        poses[:, 3, 3] = 1.0
        entry.poses = poses
    return entry.poses.copy()


def forward_single(convention: str, params: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Flange pose (4, 4) for one joint vector q (n,) in radians; translation in mm."""
    chain = _chain(convention, params)
    q = np.asarray(q, dtype=float)
    if q.ndim != 1 or q.shape[0] != chain.n:
        raise ValueError(f"q must have shape ({chain.n},), got {q.shape}")
    try:
        return np.fromiter(_pose_scalar(chain, q.tolist()), float, 16).reshape(4, 4)
    except ValueError:                              # math.cos(inf): let NumPy give nan
        return _forward_batch(chain, q[None])[0]


def _cross_into(u: np.ndarray, v: np.ndarray, out: np.ndarray, tmp: np.ndarray) -> None:
    """out = u x v for arrays (3, ...) whose vector components run along the first axis; tmp (...)."""
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        np.multiply(u[j], v[k], out=out[i])
        np.multiply(u[k], v[j], out=tmp)
        np.subtract(out[i], tmp, out=out[i])


def param_jacobian(convention: str, params: np.ndarray, q: np.ndarray,
                   frames: np.ndarray | None = None) -> np.ndarray:
    """Identification Jacobian J_k of paper eq. (4), analytic, for a batch of joint vectors.

    Returns (N, 6, 5n): rows are d(flange position)/d(param) [mm per mm or mm per rad] then the
    world-frame angular displacement d(omega)/d(param) [rad per mm or rad per rad], defined by
    dR = [d omega]x R. Columns in kind-major order (a, alpha, d, theta, beta per joint).

    Every parameter is a screw about or along a line fixed in the link frames: a rotational one
    (alpha, theta, beta) with unit axis u through point o gives the column [u x (tip - o); u], a
    translational one (a, d) [u; 0]. In standard DH every such axis is an axis of a link frame
    (one cross product of all of them, `_param_jacobian_block_dh`); in modified DH all five kinds
    go through one cross product (u = 0 for a and d, whose position rows are then their direction).
    Batches of up to `MEMO_MAX_N` configurations are remembered (`_memo`).
    """
    chain = _chain(convention, params)
    q = _joint_vectors(q, chain.n)
    entry = None
    if frames is None and 1 < q.shape[0] <= MEMO_MAX_N:
        entry = _memo(chain, q)
        if entry.param_jacobian is not None:
            return entry.param_jacobian.copy()
        if entry.frames is None:
            entry.frames = _frames(chain, q)
        frames = entry.frames.transpose(0, 2, 3, 1)
    out = np.empty((q.shape[0], 6, 5 * chain.n))
    if chain.convention == "dh" and 0 < q.shape[0] <= JAC_BLOCK:
        # one block: the DH columns need no all-zero frame, only the link frames, structure-of-arrays
        f = frames if frames is not None else _frames(chain, q).transpose(0, 2, 3, 1)
        if f.shape != (chain.n + 1, 3, 4, q.shape[0]):
            raise ValueError(f"frames must have shape {(chain.n + 1, 3, 4, q.shape[0])}, got {f.shape}")
        _param_jacobian_block_dh(chain, np.ascontiguousarray(f, dtype=float), out)
    else:
        for sl, f in _frame_blocks(chain, q, frames):
            _param_jacobian_block(chain, f, out[sl])
    if entry is not None:
        entry.param_jacobian = out.copy()
    return out


def _frame_blocks(chain: _Chain, q: np.ndarray, frames: np.ndarray | None):
    """(slice, SoA frames of that block, (n + 2, 3, 4, m), the last all zero) over blocks of
    `JAC_BLOCK` configurations: a block's temporaries stay in cache and only the result goes out
    to memory."""
    big_n = q.shape[0]
    if frames is not None:
        frames = np.asarray(frames, dtype=float)     # (a view of the memo's frames needs no copy)
        if frames.shape != (chain.n + 1, 3, 4, big_n):
            raise ValueError(f"frames must have shape {(chain.n + 1, 3, 4, big_n)}, got {frames.shape}")
    size = min(JAC_BLOCK, big_n)
    buf = np.empty((chain.n + 2, 3, 4, size))
    buf[-1] = 0.0
    for start in range(0, max(big_n, 1), JAC_BLOCK):
        sl = slice(start, min(start + JAC_BLOCK, big_n))
        f = buf[..., :sl.stop - sl.start]
        if frames is None:
            f[:-1] = _frames(chain, q[sl]).transpose(0, 2, 3, 1)
        else:
            f[:-1] = frames[..., sl]
        yield sl, f


def _param_jacobian_block(chain: _Chain, f: np.ndarray, out: np.ndarray) -> None:
    """`param_jacobian` of one block: SoA frames f (n + 2, 3, 4, m) from `_frame_blocks` -> out (m, 6, 5n)."""
    if chain.convention == "dh":
        _param_jacobian_block_dh(chain, f, out)
        return
    n, big_n = chain.n, f.shape[-1]
    by_row = f.transpose(1, 0, 2, 3)                           # (component, link, column, N)
    lever = (f[-2, :, 3] - f[:, :, 3]).transpose(1, 0, 2)      # tip - link origins (3, n + 2, N)
    axes = by_row[:, chain.screw_links, chain.screw_columns]   # (3, kind, joint, N); a, d: zero
    levers = lever[:, chain.lever_links]
    z, x_prev = by_row[:, 1:n + 1, 2], by_row[:, :n, 0]
    # Ry(beta) turns about y' = z_j x x_{j-1} / cos(beta), through o_j - d_j z_j
    _cross_into(z, x_prev, axes[:, BETA], np.empty((n, big_n)))
    axes[:, BETA] /= np.cos(chain.params[:, BETA])[:, None]
    levers[:, BETA] += chain.params[:, D][:, None] * z
    along_a, along_d = axes[:, ALPHA], z                       # a along x_{j-1}, d along z_j
    jac = np.empty((6, 5, n, big_n))                           # row, kind, joint, configuration
    jac[3:] = axes
    _cross_into(axes, levers, jac[:3], np.empty((5, n, big_n)))
    jac[:3, A] = along_a
    jac[:3, D] = along_d
    out[...] = jac.reshape(6 * 5 * n, big_n).T.reshape(big_n, 6, 5 * n)


def _param_jacobian_block_dh(chain: _Chain, f: np.ndarray, out: np.ndarray) -> None:
    """`_param_jacobian_block` for standard DH. Every rotational screw is an axis of a link frame
    (theta_j: z_{j-1} through o_{j-1}; alpha_j: x_j, beta_j: y_j, both through o_j), so one cross
    product of every frame's three axes with its lever (tip - origin) gives them all, with no
    gather of axes and levers; a joint's alpha with a beta turns about x_j cos(beta) + z_j sin(beta),
    whose screw is the same combination of the screws of x_j and z_j (the cross product is linear)."""
    n, big_n = chain.n, f.shape[-1]
    by_row = f.transpose(1, 0, 2, 3)                                   # (component, link, column, N)
    axes = by_row[:, :n + 1, :3]                                       # (3, n + 1, axis, N)
    lever = (f[n, :, 3] - f[:n + 1, :, 3]).transpose(1, 0, 2)[:, :, None]   # (3, n + 1, 1, N)
    screw = np.empty((3, n + 1, 3, big_n))                             # axis x lever
    _cross_into(axes, lever, screw, np.empty((n + 1, 3, big_n)))
    jac = np.empty((6, 5, n, big_n))                                   # row, kind, joint, configuration
    # kinds alpha and beta (1 and 4, the slice 1::3) turn about x_j and y_j through o_j; theta
    # about z_{j-1} through o_{j-1}; a and d (0 and 2, the slice 0:3:2) move along x_j, z_{j-1}
    jac[:3, 1::3] = screw[:, 1:, :2].transpose(0, 2, 1, 3)
    jac[3:, 1::3] = axes[:, 1:, :2].transpose(0, 2, 1, 3)
    jac[:3, THETA] = screw[:, :n, 2]
    jac[3:, THETA] = axes[:, :n, 2]
    jac[:3, D] = axes[:, :n, 2]
    jac[3:, 0:3:2] = 0.0
    if chain.cos_beta is not None:
        np.multiply(axes[:, 1:, 0], chain.cos_beta, out=jac[3:, ALPHA])
        jac[3:, ALPHA] += chain.sin_beta * axes[:, 1:, 2]
        np.multiply(screw[:, 1:, 0], chain.cos_beta, out=jac[:3, ALPHA])
        jac[:3, ALPHA] += chain.sin_beta * screw[:, 1:, 2]
    jac[:3, A] = jac[3:, ALPHA]
    out[...] = jac.reshape(6 * 5 * n, big_n).T.reshape(big_n, 6, 5 * n)


def joint_jacobian(convention: str, params: np.ndarray, q: np.ndarray,
                   frames: np.ndarray | None = None) -> np.ndarray:
    """Geometric joint Jacobian (N, 6, n): flange linear velocity [mm/rad] and angular velocity [rad/rad].
    A batch of up to `MEMO_MAX_N` configurations takes its link frames from the memo (`_memo`)."""
    chain = _chain(convention, params)
    q = _joint_vectors(q, chain.n)
    n = chain.n
    if frames is None and 1 < q.shape[0] <= MEMO_MAX_N:
        entry = _memo(chain, q)
        if entry.frames is None:
            entry.frames = _frames(chain, q)
        frames = entry.frames.transpose(0, 2, 3, 1)
    out = np.empty((q.shape[0], 6, n))
    for sl, f in _frame_blocks(chain, q, frames):
        joints = f[:n] if chain.convention == "dh" else f[1:n + 1]   # frame whose z is joint j's axis
        m = f.shape[-1]
        jac = np.empty((6, n, m))
        jac[3:] = joints[:, :, 2].transpose(1, 0, 2)
        lever = (f[-2, :, 3] - joints[:, :, 3]).transpose(1, 0, 2)
        _cross_into(jac[3:], lever, jac[:3], np.empty((n, m)))
        out[sl] = jac.reshape(6 * n, m).T.reshape(m, 6, n)
    return out


# ----------------------------------------------------------------------------------------------
# poses and inverse kinematics


def frame_from_z(z_axis: np.ndarray, roll: np.ndarray | float, x_ref=(1.0, 0.0, 0.0)) -> np.ndarray:
    """Rotation matrices (N, 3, 3) whose z axis is ``z_axis`` (N, 3) and whose x axis is ``x_ref``
    projected normal to z, then turned by ``roll`` [rad] about z."""
    z = np.atleast_2d(np.asarray(z_axis, dtype=float))
    z = z / np.linalg.norm(z, axis=1, keepdims=True)
    ref = np.broadcast_to(np.asarray(x_ref, dtype=float), z.shape).copy()
    # fall back to the y axis where the reference is (nearly) parallel to z
    parallel = np.abs(np.einsum("ij,ij->i", ref, z)) > 0.999
    ref[parallel] = (0.0, 1.0, 0.0)
    x0 = ref - np.einsum("ij,ij->i", ref, z)[:, None] * z
    x0 /= np.linalg.norm(x0, axis=1, keepdims=True)
    y0 = np.cross(z, x0)
    roll = np.broadcast_to(np.asarray(roll, dtype=float), (z.shape[0],))
    c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
    x = c * x0 + s * y0
    y = np.cross(z, x)
    return np.stack((x, y, z), axis=2)


def rotation_error(r_target: np.ndarray, r: np.ndarray) -> np.ndarray:
    """World-frame rotation vectors (N, 3) [rad] that turn r (N, 3, 3) into r_target (rotations)."""
    return _rotvec_batch(r_target @ np.swapaxes(r, 1, 2))


def _rotvec_batch(m: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) [rad] of rotation matrices m (N, 3, 3): scipy's
    Rotation.from_matrix(m).as_rotvec() for orthonormal m (the same quaternion branches, Markley
    2008, as `_rotvec_scalar`), in a few NumPy passes instead of scipy's checks and copies."""
    m = np.asarray(m, dtype=float)
    big_n = m.shape[0]
    flat = m.reshape(big_n, 9)
    diag = flat[:, ::4]
    trace = diag.sum(axis=1)
    choice = np.argmax(np.concatenate((diag, trace[:, None]), axis=1), axis=1)
    quat = np.empty((big_n, 4))
    np.subtract(flat[:, _ROTVEC_PLUS], flat[:, _ROTVEC_MINUS], out=quat[:, :3])
    quat[:, 3] = 1.0 + trace
    # the rows whose largest of (m00, m11, m22, trace) is a diagonal entry i: rare near identity
    for i in np.flatnonzero(np.bincount(choice, minlength=4)[:3]).tolist():
        rows = np.flatnonzero(choice == i)
        j, k = (i + 1) % 3, (i + 2) % 3
        mm = m[rows]
        quat[rows, i] = 1.0 - trace[rows] + 2.0 * mm[:, i, i]
        quat[rows, j] = mm[:, j, i] + mm[:, i, j]
        quat[rows, k] = mm[:, k, i] + mm[:, i, k]
        quat[rows, 3] = mm[:, k, j] - mm[:, j, k]
    norm = np.sqrt(np.einsum("ij,ij->i", quat, quat))
    norm = np.where(quat[:, 3] < 0.0, -norm, norm)
    quat /= norm[:, None]
    vec = quat[:, :3]
    angle = 2.0 * np.arctan2(np.sqrt(np.einsum("ij,ij->i", vec, vec)), quat[:, 3])
    small = angle <= 1e-3
    a2 = angle * angle
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(small, 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0, angle / np.sin(0.5 * angle))
    return scale[:, None] * vec


#: flat indices of (m21, m02, m10) and (m12, m20, m01): the trace branch's quaternion vector part
_ROTVEC_PLUS, _ROTVEC_MINUS = np.array([7, 2, 3]), np.array([5, 6, 1])


@dataclass(frozen=True)
class IKResult:
    """Outcome of `inverse`. Every pose reports its own success; nothing is returned silently wrong.

    q: (N, n) joint angles [rad]; success: (N,) bool; position_error_mm, rotation_error_rad: (N,)
    residual at the returned q; near_singular: (N,) bool, smallest scaled singular value below
    ``singular_tol`` at the returned q; iterations: iterations used.
    """

    q: np.ndarray
    success: np.ndarray
    position_error_mm: np.ndarray
    rotation_error_rad: np.ndarray
    near_singular: np.ndarray
    iterations: int


def inverse(convention: str, params: np.ndarray, target: np.ndarray, q0: np.ndarray,
            limits: np.ndarray | None = None, *, tol_mm: float = 1e-7, tol_rad: float = 1e-10,
            max_iter: int = 60, length_scale_mm: float = 200.0, restarts: int = 3,
            seed: int = 0, singular_tol: float = 1e-4, skip: np.ndarray | None = None) -> IKResult:
    """Numeric inverse kinematics for full flange poses, vectorised over poses.

    target: (N, 4, 4) wanted flange poses (mm); q0: (N, n) or (n,) starting joint angles [rad];
    limits: (n, 2) joint limits [rad] or None. Damped least squares (Levenberg-Marquardt on the
    6-vector of position error and ``length_scale_mm`` x rotation error) with steps clipped to the
    limits. Poses that have not converged after ``max_iter`` iterations are restarted from seeded
    random joint vectors inside the limits up to ``restarts`` times. A pose is successful only when
    its position error is below ``tol_mm`` and its rotation error below ``tol_rad``. ``skip`` (N,)
    bool: poses not to solve (returned at their start, unsuccessful), such as the other poses of a
    planner's candidate set that is already out of reach: an unreachable pose costs every iteration
    and every restart.

    A single pose (N = 1) runs the same iteration in plain Python floats (`_inverse_one`). The
    answers for up to `IK_MEMO_MAX_N` poses are remembered (`_IK_MEMO`), keyed by every input.
    """
    chain = _chain(convention, params)
    params = chain.params
    target = np.asarray(target, dtype=float)
    if target.ndim == 2:
        target = target[None]
    big_n, n = target.shape[0], params.shape[0]
    q = np.asarray(q0, dtype=float)
    # q is the caller's start, copied (the batch iteration writes into it); broadcast where it is one
    # joint vector for many poses (the copy by reshape is several microseconds cheaper for one pose)
    q = q.reshape(1, n).copy() if big_n == 1 and q.shape in ((n,), (1, n)) else np.array(np.broadcast_to(q, (big_n, n)))
    lo = hi = None
    if limits is not None:
        lo, hi = np.asarray(limits, dtype=float).T
        q = np.clip(q, lo, hi)
    if skip is not None:
        skip = np.asarray(skip, dtype=bool).reshape(big_n)
        if not skip.any():
            skip = None
    key = None
    if big_n <= IK_MEMO_MAX_N:
        key = (convention, params.tobytes(), target.shape, target.tobytes(), q.tobytes(),
               None if limits is None else np.asarray(limits, dtype=float).tobytes(),
               tol_mm, tol_rad, max_iter, length_scale_mm, restarts, singular_tol,
               None if skip is None else skip.tobytes())
        hit = _IK_MEMO.get(key)
        if hit is not None and hit[0] in (None, seed):
            lru.touch(_IK_MEMO, key)
            return _copied(hit[1])
    draws: list = []
    if big_n == 1 and skip is None and all(map(math.isfinite, target.ravel().tolist() + q[0].tolist())):
        result = _inverse_one(chain, target[0], q[0], lo, hi, tol_mm=tol_mm, tol_rad=tol_rad,
                              max_iter=max_iter, length_scale_mm=length_scale_mm, restarts=restarts,
                              seed=seed, singular_tol=singular_tol, draws=draws)
    else:
        result = _inverse_batch(lambda qq: forward(convention, params, qq),
                                lambda qq: joint_jacobian(convention, params, qq), target, q, lo, hi,
                                tol_mm=tol_mm, tol_rad=tol_rad, max_iter=max_iter,
                                length_scale_mm=length_scale_mm, restarts=restarts, seed=seed,
                                singular_tol=singular_tol, draws=draws, skip=skip)
    if key is not None:
        # an answer that needed no restart drew no random start: it holds for every seed
        lru.put(_IK_MEMO, key, (seed if draws else None, _copied(result)), IK_MEMO_SIZE)
    return result


#: IK answers `inverse` keeps (a simulated acquisition commands the same nominal joints for the
#: same plan in every session, from the same first pose: the controller's IK does not depend on
#: the session's noise)
IK_MEMO_MAX_N = 4096
IK_MEMO_SIZE = 8
_IK_MEMO: dict[tuple, tuple] = {}


def _copied(res: "IKResult") -> "IKResult":
    return IKResult(res.q.copy(), res.success.copy(), res.position_error_mm.copy(), res.rotation_error_rad.copy(),
                    res.near_singular.copy(), res.iterations)


def inverse_generic(forward_fn, jacobian_fn, n: int, target: np.ndarray, q0: np.ndarray,
                    limits: np.ndarray | None = None, *, tol_mm: float = 1e-7, tol_rad: float = 1e-10,
                    max_iter: int = 60, length_scale_mm: float = 200.0, restarts: int = 3,
                    seed: int = 0, singular_tol: float = 1e-4, skip: np.ndarray | None = None) -> IKResult:
    """`inverse` for any serial model given as functions: ``forward_fn(q)`` (N, 4, 4) [mm] and
    ``jacobian_fn(q)`` (N, 6, n), the geometric joint Jacobian (a URDF-born model); the same damped
    least squares, steps, restarts, random draws and ``skip`` as `inverse`'s batch iteration, for any N."""
    target = np.asarray(target, dtype=float)
    if target.ndim == 2:
        target = target[None]
    big_n = target.shape[0]
    q = np.array(np.broadcast_to(np.asarray(q0, dtype=float), (big_n, n)))
    lo = hi = None
    if limits is not None:
        lo, hi = np.asarray(limits, dtype=float).T
        q = np.clip(q, lo, hi)
    return _inverse_batch(forward_fn, jacobian_fn, target, q, lo, hi, tol_mm=tol_mm, tol_rad=tol_rad,
                          max_iter=max_iter, length_scale_mm=length_scale_mm, restarts=restarts, seed=seed,
                          singular_tol=singular_tol,
                          skip=None if skip is None else np.asarray(skip, dtype=bool).reshape(big_n))


def _inverse_batch(forward_fn, jacobian_fn, target: np.ndarray, q: np.ndarray, lo, hi, *, tol_mm: float,
                   tol_rad: float, max_iter: int, length_scale_mm: float, restarts: int, seed: int,
                   singular_tol: float, draws: list | None = None, skip: np.ndarray | None = None) -> IKResult:
    """The batch damped least squares of `inverse` (targets (N, 4, 4), starts q (N, n) inside lo, hi);
    ``draws`` (a list) gets an entry for every restart that drew random starts; ``skip`` (N,) bool
    marks poses never iterated nor restarted."""
    big_n, n = q.shape
    live = np.ones(big_n, dtype=bool) if skip is None else ~skip
    rng = np.random.default_rng(seed)
    sample_lo, sample_hi = _restart_range(lo, hi, n)
    total_iter = 0

    def solve(q: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, int]:
        # only the poses not yet converged are iterated: a converged pose takes no step, so its q,
        # error and cost stay as they are (the batch's answers do not depend on which poses share it)
        lam = np.full(idx.size, 1e-2)
        tgt = target[idx]
        err, e_p, e_r = _pose_error_fn(forward_fn, tgt, q, length_scale_mm)
        cost = np.einsum("ij,ij->i", err, err)
        active = np.flatnonzero(~((e_p < tol_mm) & (e_r < tol_rad)) & live[idx])
        it = 0
        for it in range(1, max_iter + 1):
            if active.size == 0:
                break
            q_a, err_a = q[active], err[active]
            jac = jacobian_fn(q_a)
            jac[:, 3:] *= length_scale_mm
            jjt = jac @ np.swapaxes(jac, 1, 2)
            # damping lam^2, and never below 1e-12 of the largest diagonal entry: at an exact
            # singularity lam^2 alone (down to 1e-12) vanishes in rounding against entries ~1e6
            # and the solve below fails with "Singular matrix"
            diag = jjt.reshape(-1, 36)[:, ::7]                 # a view of the diagonals
            floor = 1e-12 * diag.max(axis=1)
            diag += np.maximum(lam[active] ** 2, floor)[:, None]
            step = np.einsum("nji,nj->ni", jac, np.linalg.solve(jjt, err_a[:, :, None])[:, :, 0])
            big = np.abs(step).max(axis=1, keepdims=True)
            step *= np.minimum(1.0, 0.3 / np.maximum(big, 1e-300))
            q_new = q_a + step
            if lo is not None:
                q_new = np.clip(q_new, lo, hi)
            err_n, e_p_n, e_r_n = _pose_error_fn(forward_fn, tgt[active], q_new, length_scale_mm)
            cost_n = np.einsum("ij,ij->i", err_n, err_n)
            better = cost_n <= cost[active]
            took = active[better]
            q[took], err[took] = q_new[better], err_n[better]
            e_p[took], e_r[took], cost[took] = e_p_n[better], e_r_n[better], cost_n[better]
            lam[active] = np.where(better, np.maximum(lam[active] * 0.3, 1e-3), lam[active] * 10.0)
            active = active[~((e_p[active] < tol_mm) & (e_r[active] < tol_rad))]
        return q, it

    idx = np.arange(big_n)
    q, it = solve(q, idx)
    total_iter += it
    _, e_p, e_r = _pose_error_fn(forward_fn, target, q, length_scale_mm)
    for _ in range(restarts):
        bad = np.flatnonzero(~((e_p < tol_mm) & (e_r < tol_rad)) & live)
        if bad.size == 0:
            break
        start = rng.uniform(sample_lo, sample_hi, size=(bad.size, n))
        if draws is not None:
            draws.append(bad.size)
        q_bad, it = solve(start, bad)
        total_iter += it
        # keep a restart's answer only where it is better than what the pose already has
        err_old = _pose_error_fn(forward_fn, target[bad], q[bad], length_scale_mm)[0]
        err_new = _pose_error_fn(forward_fn, target[bad], q_bad, length_scale_mm)[0]
        better = np.einsum("ij,ij->i", err_new, err_new) < np.einsum("ij,ij->i", err_old, err_old)
        q[bad[better]] = q_bad[better]
        _, e_p, e_r = _pose_error_fn(forward_fn, target, q, length_scale_mm)
    jac = jacobian_fn(q)
    jac[:, 3:] *= length_scale_mm
    sv = np.linalg.svd(jac, compute_uv=False)
    near_singular = sv[:, -1] / sv[:, 0] < singular_tol
    success = (e_p < tol_mm) & (e_r < tol_rad) & live
    return IKResult(q, success, e_p, e_r, near_singular, total_iter)


def _restart_range(lo: np.ndarray | None, hi: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Finite (n,) bounds [rad] to draw restart joint vectors from: the limits where finite, a
    2 pi wide interval at an open end (robot files may omit limits: then they are +-inf)."""
    if lo is None:
        return np.full(n, -np.pi), np.full(n, np.pi)
    s_lo = np.where(np.isfinite(lo), lo, np.where(np.isfinite(hi), hi - 2 * np.pi, -np.pi))
    s_hi = np.where(np.isfinite(hi), hi, s_lo + 2 * np.pi)
    return s_lo, s_hi


def _pose_error_fn(forward_fn, target, q, length_scale_mm):
    t = forward_fn(q)
    e_pos = target[:, :3, 3] - t[:, :3, 3]
    e_rot = rotation_error(target[:, :3, :3], t[:, :3, :3])
    err = np.concatenate((e_pos, length_scale_mm * e_rot), axis=1)
    return err, norm(e_pos), norm(e_rot)


def _rotvec_scalar(m00, m01, m02, m10, m11, m12, m20, m21, m22) -> tuple[float, float, float]:
    """Rotation vector [rad] of one rotation matrix: scipy's Rotation.from_matrix(m).as_rotvec()
    for an orthonormal m, written out (the same quaternion branches) for the one-pose path."""
    m = ((m00, m01, m02), (m10, m11, m12), (m20, m21, m22))
    trace = m00 + m11 + m22
    decision = (m00, m11, m22, trace)
    choice = decision.index(max(decision))
    if choice == 3:
        qx, qy, qz, qw = m21 - m12, m02 - m20, m10 - m01, 1.0 + trace
    else:
        i = choice
        j = (i + 1) % 3
        k = (j + 1) % 3
        quat = [0.0, 0.0, 0.0]
        quat[i] = 1.0 - trace + 2.0 * m[i][i]
        quat[j] = m[j][i] + m[i][j]
        quat[k] = m[k][i] + m[i][k]
        qx, qy, qz = quat
        qw = m[k][j] - m[j][k]
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if qw < 0.0:
        norm = -norm
    qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
    angle = 2.0 * math.atan2(math.sqrt(qx * qx + qy * qy + qz * qz), qw)
    if angle <= 1e-3:
        a2 = angle * angle
        scale = 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0
    else:
        scale = angle / math.sin(0.5 * angle)
    return scale * qx, scale * qy, scale * qz


_LAPACK: list = []


def _lapack():
    """SciPy's LAPACK dposv (Cholesky solve) and dgesdd (SVD), imported on first use: called
    directly, a 6 x 6 system costs a few microseconds, not the ~10 of NumPy's checked wrappers."""
    if not _LAPACK:
        from scipy.linalg.lapack import dgesdd, dposv
        _LAPACK.extend((dposv, dgesdd))
    return _LAPACK


def _inverse_one(chain: _Chain, target: np.ndarray, q0: np.ndarray, lo, hi, *, tol_mm: float,
                 tol_rad: float, max_iter: int, length_scale_mm: float, restarts: int, seed: int,
                 singular_tol: float, draws: list | None = None) -> IKResult:
    """`inverse` for one pose: the same damped least squares, steps, restarts and random draws as
    the batch iteration, on Python floats (FK, joint Jacobian and pose error in one pass);
    ``draws`` (a list) gets an entry for every restart that drew a random start."""
    dposv, dgesdd = _lapack()
    n = chain.n
    scale_len = length_scale_mm
    (t00, t01, t02, tx), (t10, t11, t12, ty), (t20, t21, t22, tz), _ = target.tolist()
    lo_l = None if lo is None else lo.tolist()
    hi_l = None if hi is None else hi.tolist()
    sqrt = math.sqrt

    def evaluate(q: list) -> tuple:
        """(err 6-vector, position error [mm], rotation error [rad], J^T (n, 6) scaled) at q."""
        axes: list = []
        r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz = _pose_scalar(chain, q, axes)[:12]
        ex, ey, ez = tx - px, ty - py, tz - pz
        wx, wy, wz = _rotvec_scalar(                      # target R^T, row by row
            t00 * r00 + t01 * r01 + t02 * r02, t00 * r10 + t01 * r11 + t02 * r12, t00 * r20 + t01 * r21 + t02 * r22,
            t10 * r00 + t11 * r01 + t12 * r02, t10 * r10 + t11 * r11 + t12 * r12, t10 * r20 + t11 * r21 + t12 * r22,
            t20 * r00 + t21 * r01 + t22 * r02, t20 * r10 + t21 * r11 + t22 * r12, t20 * r20 + t21 * r21 + t22 * r22)
        rows = []
        for ux, uy, uz, ox, oy, oz in axes:
            lx, ly, lz = px - ox, py - oy, pz - oz
            rows.append((uy * lz - uz * ly, uz * lx - ux * lz, ux * ly - uy * lx,
                         scale_len * ux, scale_len * uy, scale_len * uz))
        err = (ex, ey, ez, scale_len * wx, scale_len * wy, scale_len * wz)
        return err, sqrt(ex * ex + ey * ey + ez * ez), sqrt(wx * wx + wy * wy + wz * wz), rows

    def cost(err: tuple) -> float:
        e0, e1, e2, e3, e4, e5 = err                 # summed in order, as sum() would
        return e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3 + e4 * e4 + e5 * e5

    def solve(q: list) -> tuple[list, int, tuple]:
        lam = 1e-2
        state = evaluate(q)
        c = cost(state[0])
        it = 0
        for it in range(1, max_iter + 1):
            err, e_p, e_r, rows = state
            if e_p < tol_mm and e_r < tol_rad:
                break
            jt = np.fromiter(itertools.chain.from_iterable(rows), float, 6 * n).reshape(n, 6)   # J^T
            jjt = np.dot(jt.T, jt)                           # = jt.T @ jt, bit for bit, a little cheaper
            diag = jjt.reshape(-1)[::7]
            floor = 1e-12 * max(diag.tolist())               # see the batch iteration in `inverse`
            diag += max(lam * lam, floor)
            _, y, info = dposv(jjt, err)
            if info != 0:                                   # not positive definite in rounding
                y = np.linalg.solve(jjt, err)
            step = np.dot(jt, y).tolist()                    # = jt @ y, bit for bit, a little cheaper
            big = max(map(abs, step))
            shrink = min(1.0, 0.3 / max(big, 1e-300))
            if lo_l is None:
                q_new = [qi + shrink * si for qi, si in zip(q, step)]
            else:                                            # the step, clipped to the limits
                q_new = [min(max(qi + shrink * si, lo_j), hi_j) for qi, si, lo_j, hi_j in zip(q, step, lo_l, hi_l)]
            state_new = evaluate(q_new)
            c_new = cost(state_new[0])
            if c_new <= c:
                q, state, c = q_new, state_new, c_new
                lam = max(lam * 0.3, 1e-3)
            else:
                lam *= 10.0
        return q, it, state

    q, total_iter, state = solve(q0.tolist())
    rng = None
    for _ in range(restarts):
        if state[1] < tol_mm and state[2] < tol_rad:
            break
        if rng is None:                                   # the same draws as the batch iteration
            rng = np.random.default_rng(seed)
            sample_lo, sample_hi = _restart_range(lo, hi, n)
        start = rng.uniform(sample_lo, sample_hi, size=(1, n))[0]
        if draws is not None:
            draws.append(1)
        q_b, it, state_b = solve(start.tolist())
        total_iter += it
        if cost(state_b[0]) < cost(state[0]):            # keep a restart's answer only if better
            q, state = q_b, state_b
    _, e_p, e_r, rows = state
    sv = dgesdd(np.array(rows), compute_uv=0)[1]        # singular values, largest first
    return IKResult(np.array([q]), np.array([e_p < tol_mm and e_r < tol_rad]), np.array([e_p]),
                    np.array([e_r]), np.array([sv[-1] / sv[0] < singular_tol]), total_iter)
