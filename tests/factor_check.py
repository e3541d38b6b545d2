"""Test helpers: call a CustomFactor callback with shape-checked Jacobians, and central differences
of it through the manifold (``retract``) for every key."""
from __future__ import annotations

import gtsam
import numpy as np


class ShapeCheckedH(list):
    """A Jacobian list that refuses wrong shapes (a wrong-shaped H segfaults inside GTSAM)."""

    def __init__(self, dims: list[int], err_dim: int) -> None:
        super().__init__([None] * len(dims))
        self.dims, self.err_dim = dims, err_dim

    def __setitem__(self, i: int, value: np.ndarray) -> None:
        value = np.asarray(value)
        want = (self.err_dim, self.dims[i])
        if value.shape != want:
            raise AssertionError(f"H[{i}] has shape {value.shape}, expected {want}")
        if not np.all(np.isfinite(value)):
            raise AssertionError(f"H[{i}] is not finite")
        super().__setitem__(i, value)


def _dim(values: gtsam.Values, key: int) -> int:
    try:
        values.atRot3(key)
        return 3
    except RuntimeError:
        return len(values.atVector(key))


def _perturbed(values: gtsam.Values, key: int, d: np.ndarray) -> gtsam.Values:
    out = gtsam.Values(values)
    try:
        R = values.atRot3(key)
        out.update(key, R.retract(d))
    except RuntimeError:
        out.update(key, values.atVector(key) + d)
    return out


def check_callback(f, keys: list[int], values: gtsam.Values, err_dim: int, h: float = 1e-6,
                   ) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Return (error, analytic H list, numerical H list) of callback ``f`` at ``values``."""
    dims = [_dim(values, k) for k in keys]
    H = ShapeCheckedH(dims, err_dim)
    e = np.asarray(f(None, values, H))
    assert e.shape == (err_dim,), f"error has shape {e.shape}"
    assert all(x is not None for x in H), "a Jacobian was not assigned"
    e0 = np.asarray(f(None, values, None))
    assert np.allclose(e, e0, rtol=0, atol=1e-12 * (1 + np.abs(e0).max()))
    num = []
    for k, d in zip(keys, dims):
        J = np.zeros((err_dim, d))
        for i in range(d):
            step = np.zeros(d)
            step[i] = h
            ep = f(None, _perturbed(values, k, step), None)
            em = f(None, _perturbed(values, k, -step), None)
            J[:, i] = (ep - em) / (2 * h)
        num.append(J)
    return e, list(H), num
