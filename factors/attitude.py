"""Attitude parametrisations: base Euler angles, elementary rotations, nearest rotation, Wahba.

``C_nt = Rz(-heading) @ Rx(pitch) @ Ry(roll)``, ``C_tb = Rz(theta)``. Heading is the azimuth of the
y axis, clockwise from true north (docs/conventions.md). The project's one copy of these; the
SO(3) maps (``Exp``, ``Log``, ``[v]x``, quaternions) are in :mod:`northfinder.factors.so3`.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from northfinder.factors import so3


def Rx(a: float) -> np.ndarray:
    """Right-handed rotation about x by ``a`` [rad], shape (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def Ry(a: float) -> np.ndarray:
    """Right-handed rotation about y by ``a`` [rad], shape (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def Rz(a: float) -> np.ndarray:
    """Right-handed rotation about z by ``a`` [rad], shape (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def Rz_batch(a: np.ndarray) -> np.ndarray:
    """Rotations about z, shape (N, 3, 3), for angles ``a`` [rad] of shape (N,)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def C_nt_from_euler(heading: float, pitch: float, roll: float) -> np.ndarray:
    """``C_nt = Rz(-heading) Rx(pitch) Ry(roll)``, angles [rad], shape (3, 3)."""
    return Rz(-heading) @ Rx(pitch) @ Ry(roll)


def euler_from_C(C: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`C_nt_from_euler`: (heading in [0, 2 pi), pitch, roll) [rad]."""
    C = np.asarray(C, dtype=float)
    heading = math.atan2(C[0, 1], C[1, 1]) % (2.0 * math.pi)
    pitch = math.asin(max(-1.0, min(1.0, C[2, 1])))
    roll = math.atan2(-C[2, 0], C[2, 2])
    return heading, pitch, roll


@functools.lru_cache(maxsize=8)
def _steps(h: float) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """``(Exp(h e_i), Exp(-h e_i))`` for i = x, y, z: the steps of :func:`euler_jacobian`,
    computed once per step size (the KF's convergence series asks for 1000 Jacobians)."""
    out = []
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        Rp, Rm = so3.exp(d), so3.exp(-d)
        Rp.setflags(write=False)
        Rm.setflags(write=False)
        out.append((Rp, Rm))
    return tuple(out)


def euler_jacobian(C: np.ndarray, h: float = 1e-7, *, left: bool = False) -> np.ndarray:
    """``d(heading, pitch, roll) / d delta`` of :func:`euler_from_C`, shape (3, 3) [rad/rad].

    Central differences of step ``h`` [rad] for the right perturbation ``C Exp(delta)`` (GTSAM's,
    body-frame ``delta``) or, with ``left``, ``Exp(delta) C`` (the Kalman filter's
    navigation-frame attitude error). ``C`` is a rotation matrix (3, 3).
    """
    J = np.zeros((3, 3))
    for i, (Rp, Rm) in enumerate(_steps(h)):
        ep = np.array(euler_from_C(Rp @ C if left else C @ Rp))
        em = np.array(euler_from_C(Rm @ C if left else C @ Rm))
        J[:, i] = wrap_pi(ep - em) / (2 * h)
    return J


def wrap_pi(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles [rad] into [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """Proper rotation (3, 3) closest to ``M`` (3, 3) in the Frobenius norm.

    ``U diag(1, 1, det(U V^T)) V^T`` from the SVD ``M = U S V^T``; for an already nearly orthogonal
    ``M`` this is its orthonormalisation.
    """
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def wahba(v_ref: np.ndarray, v_body: np.ndarray) -> np.ndarray:
    """Rotation ``C`` (3, 3) minimising ``sum_k |v_ref[k] - C v_body[k]|^2`` (Wahba's problem).

    Parameters
    ----------
    v_ref, v_body : ndarray, shape (M, 3)
        The same M vectors resolved in the reference and in the body frame (any one unit).
    """
    return nearest_rotation(np.asarray(v_ref, dtype=float).T @ np.asarray(v_body, dtype=float))
