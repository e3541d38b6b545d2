"""The table angle as a free function for the Cramer-Rao bound of a log without encoder::

    theta(t) = theta_0(t) + sum_j c_j B((t - t_j) / h),   t_j = j h,
    sum_j c_j B(-t_j / h) = 0                              (theta(0) = theta_0(0)),

``B`` the cubic B-spline (support ``|u| < 2``, twice continuously differentiable), ``h`` the knot
spacing (the estimator's keyframe spacing: its keyframe attitudes leave the angle as free as
this), the coefficients ``c_j`` nuisance parameters without a prior. The constraint keeps the
angle at ``t = 0``, where the heading of a log without encoder is defined (the IMU at its first
sample), so the heading stays identifiable. Without an encoder nothing but the gyros and the
accelerometers says where the table is: any angle error the spline can draw is as possible as the
commanded motion, including fast ones such as the angle error a z-scale asymmetry makes at every
reversal (``a * integral |w| dt``), which slow angle modes (benchmarks.crb's ``theta_modes``)
leave out and with them the asymmetry's signature's ambiguity.

Jacobian columns of the ``c_j`` by central differences of whole simulated logs, :data:`STRIDE`
knots at a time: the knots ``j = c (mod STRIDE)`` are perturbed together (their supports are
disjoint and at least one knot spacing apart), and each one's column is cut out of the
difference where its support reaches (the outputs are local in time: instantaneous functions of
the angle, rate and acceleration, averaged over each sample's interval). ``2 STRIDE``
simulations for any number of knots. The Fisher information of the parameters and knots,
``[[I_pp, I_pc], [I_pc^T, I_cc]]`` (``I_cc`` banded), is assembled block by block and the
knots are eliminated (Schur complement) in the constrained basis.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import numpy as np

from northfinder.sim.profiles import Profile

#: knots perturbed per pair of simulations are this many knot spacings apart (supports 4 wide)
STRIDE: int = 5
#: finite-difference step of a knot coefficient [rad]
KNOT_STEP: float = 1e-5


def bspline3(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centred cubic B-spline ``B(u)`` and its first two derivatives in ``u`` (shape of ``u``;
    exactly 0 for ``|u| >= 2``; ``B(0) = 2/3``, ``B(+-1) = 1/6``, ``sum_j B(u - j) = 1``)."""
    u = np.asarray(u, dtype=float)
    a = np.abs(u)
    s = np.sign(u)
    inner, outer = a < 1.0, (a >= 1.0) & (a < 2.0)
    r = 2.0 - a
    B = np.where(inner, 2.0 / 3.0 - a * a + 0.5 * a**3, np.where(outer, r**3 / 6.0, 0.0))
    dB = np.where(inner, -2.0 * u + 1.5 * u * a, np.where(outer, -0.5 * s * r * r, 0.0))
    ddB = np.where(inner, -2.0 + 3.0 * a, np.where(outer, r, 0.0))
    return B, dB, ddB


def knot_indices(duration_s: float, knot_s: float) -> np.ndarray:
    """Knot numbers ``j`` (``t_j = j knot_s``) whose spline reaches into ``(0, duration_s]``:
    ``-1 .. ceil(duration / knot_s) + 1``."""
    if not (math.isfinite(knot_s) and knot_s > 0):
        raise ValueError(f"theta_knot_s must be finite and > 0, got {knot_s!r}")
    return np.arange(-1, math.ceil(duration_s / knot_s - 1e-9) + 2)


def spline_angle(t: np.ndarray, knot_s: float, j0: int, coeffs: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sum_j c_j B((t - t_j) / h)`` and its first two time derivatives, shape of ``t``
    [rad, rad/s, rad/s^2]; ``coeffs[i]`` (n,) [rad] belongs to knot ``j0 + i``."""
    t = np.asarray(t, dtype=float)
    c = np.asarray(coeffs, dtype=float)
    jf = np.floor(t / knot_s).astype(np.int64)
    th, w, al = np.zeros(t.shape), np.zeros(t.shape), np.zeros(t.shape)
    for d in (-1, 0, 1, 2):          # the four knots whose support holds t
        i = jf + d - j0
        ok = (i >= 0) & (i < len(c))
        cj = np.where(ok, c[np.clip(i, 0, len(c) - 1)], 0.0)
        B, dB, ddB = bspline3(t / knot_s - (jf + d))
        th += cj * B
        w += cj * dB / knot_s
        al += cj * ddB / knot_s**2
    return th, w, al


@dataclass(frozen=True, eq=False)
class _AngleSplineProfile(Profile):
    """A profile whose angle is the base one plus :func:`spline_angle` of ``coeffs``."""

    knot_s: float = 1.0
    knot0: int = -1
    coeffs: tuple = ()

    def evaluate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angle, rate, acceleration of the base profile plus the spline (shape of ``t``)."""
        th, w, al = super().evaluate(t)
        s_th, s_w, s_al = spline_angle(np.asarray(t, float), self.knot_s, self.knot0,
                                       np.asarray(self.coeffs))
        return th + s_th, w + s_w, al + s_al

    def breakpoints(self) -> np.ndarray:
        """The base profile's breakpoints and the knots (where the spline's jerk jumps)."""
        knots = self.knot_s * np.arange(self.knot0, self.knot0 + len(self.coeffs) + 3)
        b = np.unique(np.concatenate([super().breakpoints(), knots]))
        return b[(b >= 0.0) & (b <= self.duration_s)]


def with_angle_spline(sc, knot_s: float, j0: int, coeffs: np.ndarray):
    """Scenario ``sc`` whose table angle carries the spline of ``coeffs`` (knots from ``j0``)."""
    p = sc.profile
    keys = {fl.name: getattr(p, fl.name) for fl in fields(Profile) if fl.init}
    return replace(sc, profile=_AngleSplineProfile(**keys, knot_s=float(knot_s), knot0=int(j0),
                                                   coeffs=tuple(float(c) for c in coeffs)))


@dataclass(frozen=True)
class KnotColumns:
    """Whitened Jacobian columns of the knot coefficients.

    Attributes
    ----------
    j : ndarray of int, shape (n,)
        Knot numbers.
    lo, hi : ndarray of int, shape (n,)
        Block range ``lo <= b < hi`` each knot's support reaches.
    cols : tuple of ndarray, each shape (hi - lo, 6)
        Whitened output derivatives in that range [1/rad].
    """

    j: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    cols: tuple


def knot_columns(sc, outputs: Callable, knot_s: float, block_s: float, sqrt_w: np.ndarray
                 ) -> KnotColumns:
    """Central differences of ``outputs(scenario) -> (y (B, 6), block end times (B,))`` in the
    knot coefficients, whitened by ``sqrt_w`` (6,); ``block_s`` is a block's length [s]."""
    if knot_s <= block_s:
        raise ValueError(f"theta_knot_s ({knot_s} s) must exceed one block ({block_s} s)")
    j = knot_indices(sc.duration_s, knot_s)
    n = len(j)
    t_knot = j * knot_s
    cols: list[np.ndarray | None] = [None] * n
    lo = hi = np.zeros(n, dtype=np.int64)
    for c in range(min(STRIDE, n)):
        sel = np.arange(c, n, STRIDE)
        cp = np.zeros(n)
        cp[sel] = KNOT_STEP
        yp, t_b = outputs(with_angle_spline(sc, knot_s, int(j[0]), cp))
        ym, _ = outputs(with_angle_spline(sc, knot_s, int(j[0]), -cp))
        D = (yp - ym) / (2.0 * KNOT_STEP) * sqrt_w[None, :]
        # block b covers (t_b - block_s, t_b]; the support is (t_j - 2h, t_j + 2h)
        lo = np.searchsorted(t_b, t_knot - 2.0 * knot_s, side="right")
        hi = np.searchsorted(t_b - block_s, t_knot + 2.0 * knot_s, side="left")
        for i in sel:
            cols[i] = D[lo[i]:hi[i]]
    return KnotColumns(j, lo, hi, tuple(cols))


def _information(Jw: np.ndarray, kc: KnotColumns, prior_inf: np.ndarray) -> np.ndarray:
    """Fisher information (P + n, P + n) of the parameters (whitened Jacobian ``Jw`` (B, 6, P)
    with ``prior_inf`` (P, P)) and the knots (:class:`KnotColumns`)."""
    B, P = Jw.shape[0], Jw.shape[2]
    n = len(kc.j)
    Jf = Jw.reshape(B * 6, P)
    info = np.zeros((P + n, P + n))
    info[:P, :P] = Jf.T @ Jf + prior_inf
    for a in range(n):
        la, ha, ca = kc.lo[a], kc.hi[a], kc.cols[a]
        info[:P, P + a] = info[P + a, :P] = np.einsum("bkp,bk->p", Jw[la:ha], ca)
        for b in range(a, min(n, a + 5)):     # supports of knots 5 apart are disjoint
            l0, h0 = max(la, kc.lo[b]), min(ha, kc.hi[b])
            if h0 > l0:
                v = float(np.sum(ca[l0 - la:h0 - la] * kc.cols[b][l0 - kc.lo[b]:h0 - kc.lo[b]]))
                info[P + a, P + b] = info[P + b, P + a] = v
    return info


def constraint_basis(j: np.ndarray) -> np.ndarray:
    """Basis (n, n - 1) of the knot coefficients with ``theta(0)`` unchanged:
    ``sum_j c_j B(-j) = 0``, solved for the knot ``j = 0``."""
    a = bspline3(-j.astype(float))[0]
    i0 = int(np.flatnonzero(j == 0)[0])
    keep = np.flatnonzero(np.arange(len(j)) != i0)
    N = np.zeros((len(j), len(j) - 1))
    N[keep, np.arange(len(keep))] = 1.0
    N[i0] = -a[keep] / a[i0]
    return N


def free_angle_covariance(Jw: np.ndarray, kc: KnotColumns, prior_inf: np.ndarray) -> np.ndarray:
    """Covariance (P, P) of the parameters with the knots eliminated (module docstring)."""
    P = Jw.shape[2]
    info = _information(Jw, kc, prior_inf)
    T = np.zeros((P + len(kc.j), P + len(kc.j) - 1))
    T[:P, :P] = np.eye(P)
    T[P:, P:] = constraint_basis(kc.j)
    L = T.T @ info @ T
    d = np.sqrt(np.clip(np.diag(L), 1e-300, None))        # Jacobi scaling before the inverse
    cov = np.linalg.inv(L / np.outer(d, d)) / np.outer(d, d)
    return cov[:P, :P]
