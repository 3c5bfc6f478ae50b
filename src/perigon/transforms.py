"""Elementary rotations and vector products, one convention for all of perigon.

* ``rx``, ``ry``, ``rz``: 3x3 rotation matrices about the base axes by an angle [rad], with
  ``*_derivative`` their derivative with respect to the angle; ``homogeneous`` puts a 3x3 rotation
  (or a translation) into a 4x4 transform.
* ``skew``: the cross-product matrix, ``skew(v) @ w == cross(v, w)``.
* ``cross``: the cross product along the **last** axis of broadcastable arrays (N, 3) (NumPy's
  ``np.cross`` pays a large per-call overhead on small batches).
* ``norm``: the Euclidean norm along the last axis (np.linalg.norm's arithmetic, less overhead).
* ``perpendicular_basis``: two unit vectors spanning the plane normal to a unit vector.

(The batch forward kinematics keep their own fused, in-place kernels in perigon.kinematics.)
"""
from __future__ import annotations

import math

import numpy as np


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx_derivative(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, -c], [0.0, c, -s]])


def ry_derivative(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, 0.0, c], [0.0, 0.0, 0.0], [-c, 0.0, -s]])


def rz_derivative(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


def homogeneous(rotation: np.ndarray | None = None, translation=None) -> np.ndarray:
    """A 4x4 transform from a 3x3 rotation (default identity) and a translation [mm] (default 0)."""
    t = np.eye(4)
    if rotation is not None:
        t[:3, :3] = rotation
    if translation is not None:
        t[:3, 3] = translation
    return t


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) vectors -> (..., 3, 3) cross-product matrices [v]x, so that [v]x w = v x w."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


#: the components (y, z, x) and (z, x, y) of a vector: (u x v)_i = u_j v_k - u_k v_j for (i, j, k) cyclic
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])


def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """u x v along the last axis (shapes broadcast): all three components at once (four gathers, two
    products and a difference), with no pass per component."""
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    return u[..., _NEXT] * v[..., _AFTER] - u[..., _AFTER] * v[..., _NEXT]


def norm(v: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """Euclidean norm along the last axis: np.linalg.norm(v, axis=-1)'s arithmetic (the same
    numbers) without its per-call overhead."""
    return np.sqrt(np.add.reduce(v * v, axis=-1, keepdims=keepdims))


def perpendicular_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (N, 3) spanning the plane normal to unit vectors n (N, 3)."""
    n = np.atleast_2d(n)
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    ea = cross(n, helper)
    ea /= np.linalg.norm(ea, axis=1, keepdims=True)
    return ea, cross(n, ea)
