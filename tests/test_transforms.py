"""The elementary vector helpers: the same numbers as NumPy's general routines."""
from __future__ import annotations

import numpy as np

from perigon.transforms import cross, norm, skew


def test_cross_is_numpys_along_the_last_axis_with_broadcasting():
    rng = np.random.default_rng(0)
    u, v = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    assert np.array_equal(cross(u, v), np.cross(u, v))
    many = rng.normal(size=(7, 2, 3))
    assert np.array_equal(cross(many, u[:, None, :]), np.cross(many, u[:, None, :]))
    assert np.array_equal(cross(u[0], v[0]), np.cross(u[0], v[0]))
    assert np.allclose(cross(u, v), (skew(u) @ v[:, :, None])[..., 0], rtol=0, atol=1e-15)


def test_norm_is_linalg_norm_bit_for_bit():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(11, 4, 3)) * 10.0 ** rng.integers(-3, 4, (11, 4, 1))
    assert np.array_equal(norm(v), np.linalg.norm(v, axis=-1))
    assert np.array_equal(norm(v, keepdims=True), np.linalg.norm(v, axis=-1, keepdims=True))
