"""The project's one copy of the SO(3) maps: ``[v]x``, ``Exp``, ``Log``, ``J_r``, quaternions.

``Exp(phi) = I + sin|phi|/|phi| [phi]x + (1-cos|phi|)/|phi|^2 [phi]x^2`` vectorised over leading
batch dimensions ``(...)``, quaternion products and their prefix scan, and single-rotation ``Exp``,
``Log``, ``J_r``, ``J_r^-1`` and ``[v]x`` for factor callbacks and the Kalman filter's loop.
Euler angles, the nearest rotation and Wahba's problem live in :mod:`northfinder.factors.attitude`.

Right perturbations as GTSAM: ``R Exp(delta)`` (docs/conventions.md).
"""
from __future__ import annotations

import numpy as np

_SMALL = 1e-8


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices ``[v]x``, shape (..., 3, 3), of vectors ``v`` (..., 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors ``phi`` (..., 3) [rad]."""
    phi = np.asarray(phi, dtype=float)
    th2 = np.einsum("...i,...i->...", phi, phi)
    th = np.sqrt(th2)
    small = th < _SMALL
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    K = skew(phi)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


# --- quaternions [w, x, y, z], Hamilton convention, q(R1 R2) = q1 * q2 ---------------------------

def quat_exp(phi: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors (..., 3)."""
    phi = np.asarray(phi, dtype=float)
    th = np.sqrt(np.einsum("...i,...i->...", phi, phi))
    half = 0.5 * th
    small = th < _SMALL
    k = np.where(small, 0.5 - th * th / 48.0, np.sin(half) / np.where(small, 1.0, th))
    return np.concatenate([np.cos(half)[..., None], phi * k[..., None]], axis=-1)


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products ``p * q`` (..., 4)."""
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ], axis=-1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) (renormalised)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def quat_prefix_product(q: np.ndarray, renormalise: bool = False) -> np.ndarray:
    """Inclusive prefix products along axis -2: ``out[..., j, :] = q_0 * q_1 * ... * q_j``.

    Hillis-Steele scan: ``ceil(log2 M)`` vectorised passes, no loop over samples.

    Parameters
    ----------
    q : ndarray, shape (..., M, 4)
        Unit quaternions ``[w, x, y, z]``.
    renormalise : bool
        Scale every quaternion back to unit norm after each pass (the Kalman filter's
        mechanisation over a whole log does; the factors' short blocks do not need it).
    """
    out = np.array(q, dtype=float, copy=True)
    m = out.shape[-2]
    s = 1
    while s < m:
        out[..., s:, :] = quat_mul(out[..., :-s, :], out[..., s:, :])
        if renormalise:
            out /= np.linalg.norm(out, axis=-1, keepdims=True)
        s *= 2
    return out


# --- single rotations, for factor callbacks (GTSAM's C++ maps: ~20x less overhead) -------------

def exp1(phi: np.ndarray) -> np.ndarray:
    """``Exp`` of one rotation vector (3,) [rad] -> (3, 3)."""
    import gtsam

    return gtsam.Rot3.Expmap(np.asarray(phi, dtype=float)).matrix()


def log1(R: np.ndarray) -> np.ndarray:
    """``Log`` of one rotation matrix (3, 3) -> rotation vector (3,) [rad], angle in [0, pi]."""
    import gtsam

    return gtsam.Rot3.Logmap(gtsam.Rot3(np.asarray(R, dtype=float)))


def right_jacobian1(phi: np.ndarray) -> np.ndarray:
    """``J_r`` of one rotation vector, (3, 3)."""
    import gtsam

    return gtsam.Rot3.ExpmapDerivative(np.asarray(phi, dtype=float))


def right_jacobian_inv1(phi: np.ndarray) -> np.ndarray:
    """``J_r^-1`` of one rotation vector, (3, 3)."""
    import gtsam

    return gtsam.Rot3.LogmapDerivative(np.asarray(phi, dtype=float))


def skew1(v: np.ndarray) -> np.ndarray:
    """``[v]x`` of one vector (3,) -> (3, 3) (faster than :func:`skew` inside a loop)."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


# --- batched Log and Jacobians (the factors' bulk evaluation; GTSAM's formulas) ----------------

#: ``trace - 3`` above which ``Log`` uses GTSAM's Taylor series (angle below ~1e-3 rad)
_LOG_TAYLOR = -1e-6
#: ``trace + 1`` below which the angle is near pi (GTSAM's own branch, evaluated by GTSAM)
_LOG_NEAR_PI = 1e-3
#: angle [rad] below which the Jacobians use their Taylor series
_JAC_TAYLOR = 1e-4


def log(R: np.ndarray) -> np.ndarray:
    """``Log`` of rotation matrices (..., 3, 3) -> rotation vectors (..., 3) [rad], angle in
    [0, pi]: GTSAM's ``Rot3.Logmap`` formula (``theta / (2 sin theta)`` times the skew part, its
    Taylor series near 0); the rare angles near pi go to GTSAM itself."""
    R = np.asarray(R, dtype=float)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    tr_3 = tr - 3.0
    small = tr_3 >= _LOG_TAYLOR
    cos_t = np.clip(0.5 * (tr - 1.0), -1.0, 1.0)
    theta = np.arccos(np.where(small, 1.0 - 1e-3, cos_t))
    mag = np.where(small, 0.5 - tr_3 / 12.0 + tr_3 * tr_3 / 60.0, theta / (2.0 * np.sin(theta)))
    out = mag[..., None] * np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                                     R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    near_pi = tr + 1.0 < _LOG_NEAR_PI
    if np.any(near_pi):
        for idx in np.ndindex(near_pi.shape):
            if near_pi[idx]:
                out[idx] = log1(R[idx])
    return out


def T(M: np.ndarray) -> np.ndarray:
    """Transposes of matrices (..., n, m) -> (..., m, n)."""
    return np.swapaxes(M, -1, -2)


def _jacobian_coefficients(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``theta^2`` and the coefficients ``(1 - cos)/theta^2``, ``(theta - sin)/theta^3``
    (Taylor series below :data:`_JAC_TAYLOR`) of rotation vectors (..., 3)."""
    th2 = np.einsum("...i,...i->...", phi, phi)
    th = np.sqrt(th2)
    small = th < _JAC_TAYLOR
    ts = np.where(small, 1.0, th)
    b = np.where(small, 0.5 - th2 / 24.0, 2.0 * np.sin(0.5 * ts) ** 2 / (ts * ts))
    c = np.where(small, 1.0 / 6.0 - th2 / 120.0, (ts - np.sin(ts)) / (ts * ts * ts))
    return th2, b, c


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """``J_r`` (..., 3, 3) of rotation vectors (..., 3): ``I - b [phi]x + c [phi]x^2``
    (GTSAM's ``ExpmapDerivative``)."""
    phi = np.asarray(phi, dtype=float)
    _, b, c = _jacobian_coefficients(phi)
    W = skew(phi)
    return np.eye(3) - b[..., None, None] * W + c[..., None, None] * (W @ W)


def right_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """``J_r^-1`` (..., 3, 3) of rotation vectors (..., 3): ``I + [phi]x / 2 + d [phi]x^2``,
    ``d = 1/theta^2 - (1 + cos)/(2 theta sin)`` (GTSAM's ``LogmapDerivative``; Taylor series
    ``1/12 + theta^2/720`` near 0)."""
    phi = np.asarray(phi, dtype=float)
    th2 = np.einsum("...i,...i->...", phi, phi)
    th = np.sqrt(th2)
    small = th < _JAC_TAYLOR
    ts = np.where(small, 1.0, th)
    d = np.where(small, 1.0 / 12.0 + th2 / 720.0,
                 1.0 / (ts * ts) - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
    W = skew(phi)
    return np.eye(3) + 0.5 * W + d[..., None, None] * (W @ W)
