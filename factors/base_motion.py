"""A base that moves: the base attitude as a fixed attitude times a slowly varying tilt::

    C_nt(t) = T0 Exp(delta(t)),   delta(t) = [tilt_x(t), tilt_y(t), 0],
    tilt(t) = sum_i B_i(t) c_i    (uniform cubic B-spline, knot spacing h [s], c_i in R^2),

with the random-walk prior ``c_{i+1} - c_i ~ N(0, q^2 h I)`` (``q`` the base tilt random-walk
density [rad/sqrt(s)]) and the gauge ``tilt(t_start) = 0`` (so ``T0`` is the base attitude at the
log's start; a constant tilt offset is one with ``T0``), held by a tight prior row of sigma
``gauge_sigma``. Optionally ``delta`` has a third, yaw component ``c_i in R^3`` with its own
random-walk density (off by default: with an encoder a linear base yaw drift is one with the
z-gyro bias, without one the base yaw is a gauge).

Segment ``s = floor((t - t_start) / h)``, ``u = (t - t_start) / h - s`` in [0, 1]; the four
coefficients ``c_s .. c_{s+3}`` have support at ``t`` with the weights::

    B = [(1 - u)^3, 3 u^3 - 6 u^2 + 4, -3 u^3 + 3 u^2 + 3 u + 1, u^3] / 6,

which sum to 1 and make ``tilt`` twice continuously differentiable; coefficient ``i`` acts on
``(t_start + (i - 3) h, t_start + (i + 1) h)``, so a sliding window can marginalise every
coefficient below ``s(t)`` once its data have all passed ``t``. A log ``[t_start, t_end]`` has
``n_seg = max(1, ceil((t_end - t_start) / h))`` segments and ``n_seg + 3`` coefficients.

Jacobians (right perturbations, ``R_true = R Exp(d)``): a factor whose residual depends on the
base attitude ``T`` with ``D_err_T`` gets, from ``T0 Exp(eps) Exp(delta) = T0 Exp(delta)
Exp(Exp(delta)^T eps)`` and ``Exp(delta + d) = Exp(delta) Exp(J_r(delta) d) + O(d^2)``::

    D_err_T0 = D_err_T Exp(delta)^T,   D_err_c_i = D_err_T J_r(delta)[:, :dim] B_i(t).

The encoder and single-axis residuals (factors.encoder_factor, factors.axis_factor) depend on
``T`` and ``R = C_nb`` only through ``T^T R``, so they are evaluated at ``T = I`` with
``R' = C_nt(t)^T C_nb``: ``e(T, R) = e(I, R')``, and their ``D_err_T``, ``D_err_R`` (and the mount
tilt's and encoder errors') at ``(I, R')`` are those at ``(T, R)`` exactly (``T Exp(eps)`` gives
``Exp(-eps) R'``, ``R Exp(d)`` gives ``R' Exp(d)``): one definition of each residual, many bases.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from northfinder.factors import so3
from northfinder.factors.axis_factor import axis_error, mounted_axis_error
from northfinder.factors.encoder_factor import (
    encoder_error,
    encoder_model_error,
    mounted_encoder_error,
)
from northfinder.factors.units import ARCSEC, ARCSEC_PER_SQRT_H

#: default knot spacing [s]: resolves tilt motion on time scales of minutes (settling, thermal
#: and air-conditioning cycles of 10 min and longer) at ~60 coefficients per hour. Wider knots
#: are cheaper (each coefficient is a column of the batch's constant block) but do not follow a
#: real pier: on the 31-min RLG recording (lasergyro.imu) 60 s knots gave 90.63 deg (peer
#: 90.6) and a 0.21 deg tilt change, 300 s knots 90.91 deg and 1.8 deg
DEFAULT_KNOT_S: float = 60.0
#: default base tilt random-walk density [arcsec/sqrt(h)]: 0.29 deg over 30 min at 1 sigma
#: (lab piers settle 0.05-0.5 deg over tens of minutes)
DEFAULT_TILT_RANDOM_WALK_ARCSEC_PER_SQRT_H: float = 1500.0
#: default sigma of the gauge row ``tilt(t_start) = 0`` [rad] (0.2 arcsec: tight against a
#: random-walk step ``q sqrt(h)`` ~ 1e-3 rad, loose enough to keep the normal equations'
#: digits)
DEFAULT_GAUGE_SIGMA_RAD: float = 1e-6
#: slack [s] on the log's ends when a time is checked against the knot layout
_T_SLACK_S: float = 1e-9
#: weights at u = 0 of the four coefficients of a segment (the gauge row's)
_B_AT_0 = np.array([1.0, 4.0, 1.0, 0.0]) / 6.0


def _positive(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class BaseMotion:
    """Parameters of the moving-base model (SI units, radians).

    Parameters
    ----------
    knot_s : float
        Knot spacing ``h`` of the tilt spline [s].
    tilt_random_walk : float
        Base tilt random-walk density ``q`` [rad/sqrt(s)].
    yaw_random_walk : float or None
        Base yaw random-walk density [rad/sqrt(s)]; None: no yaw component (``dim = 2``).
    gauge_sigma : float
        1-sigma of the gauge row ``tilt(t_start) = 0`` [rad].
    """

    knot_s: float = DEFAULT_KNOT_S
    tilt_random_walk: float = DEFAULT_TILT_RANDOM_WALK_ARCSEC_PER_SQRT_H * ARCSEC_PER_SQRT_H
    yaw_random_walk: float | None = None
    gauge_sigma: float = DEFAULT_GAUGE_SIGMA_RAD

    def __post_init__(self) -> None:
        object.__setattr__(self, "knot_s", _positive("base motion knot_s [s]", self.knot_s))
        object.__setattr__(self, "tilt_random_walk", _positive(
            "base tilt_random_walk [rad/sqrt(s)]", self.tilt_random_walk))
        if self.yaw_random_walk is not None:
            object.__setattr__(self, "yaw_random_walk", _positive(
                "base yaw_random_walk [rad/sqrt(s)]", self.yaw_random_walk))
        object.__setattr__(self, "gauge_sigma", _positive("base motion gauge_sigma [rad]",
                                                          self.gauge_sigma))

    @classmethod
    def from_datasheet(cls, *, knot_s: float = DEFAULT_KNOT_S,
                       tilt_random_walk_arcsec_per_sqrt_h: float =
                       DEFAULT_TILT_RANDOM_WALK_ARCSEC_PER_SQRT_H,
                       yaw_random_walk_arcsec_per_sqrt_h: float | None = None,
                       gauge_sigma_arcsec: float = DEFAULT_GAUGE_SIGMA_RAD / ARCSEC
                       ) -> BaseMotion:
        """From installation-description units: knot spacing [s], random-walk densities
        [arcsec/sqrt(h)], gauge sigma [arcsec]."""
        yaw = yaw_random_walk_arcsec_per_sqrt_h
        return cls(knot_s=knot_s,
                   tilt_random_walk=_positive("tilt_random_walk_arcsec_per_sqrt_h",
                                              tilt_random_walk_arcsec_per_sqrt_h)
                   * ARCSEC_PER_SQRT_H,
                   yaw_random_walk=None if yaw is None else _positive(
                       "yaw_random_walk_arcsec_per_sqrt_h", yaw) * ARCSEC_PER_SQRT_H,
                   gauge_sigma=_positive("gauge_sigma_arcsec", gauge_sigma_arcsec) * ARCSEC)

    @property
    def dim(self) -> int:
        """Components of each coefficient: 2 (tilt x, y) or 3 (with yaw)."""
        return 2 if self.yaw_random_walk is None else 3

    @property
    def step_sigma(self) -> np.ndarray:
        """1-sigma of ``c_{i+1} - c_i`` per component [rad], shape (dim,): ``q sqrt(h)``."""
        q = [self.tilt_random_walk] * 2 + ([] if self.yaw_random_walk is None
                                           else [self.yaw_random_walk])
        return np.array(q) * math.sqrt(self.knot_s)

    def layout(self, t_start: float, t_end: float) -> KnotLayout:
        """The knot layout of a log spanning ``[t_start, t_end]`` [s]."""
        t_start, t_end = float(t_start), float(t_end)
        if not (math.isfinite(t_start) and math.isfinite(t_end)) or t_end < t_start:
            raise ValueError(f"base motion needs a log span t_start <= t_end, got "
                             f"[{t_start!r}, {t_end!r}] s")
        n_seg = max(1, math.ceil((t_end - t_start) / self.knot_s - 1e-9))
        return KnotLayout(t_start, self.knot_s, n_seg + 3)


@dataclass(frozen=True)
class KnotLayout:
    """Uniform cubic B-spline knots: start ``t0`` [s], spacing ``knot_s`` [s], ``n_coef``
    coefficients (``n_coef - 3`` segments, spline defined on ``[t0, t_end]``)."""

    t0: float
    knot_s: float
    n_coef: int

    def __post_init__(self) -> None:
        _positive("knot layout knot_s [s]", self.knot_s)
        if not isinstance(self.n_coef, int) or self.n_coef < 4:
            raise ValueError(f"a cubic B-spline needs n_coef >= 4 coefficients, got "
                             f"{self.n_coef!r}")

    @property
    def t_end(self) -> float:
        """End of the spline's span [s]."""
        return self.t0 + (self.n_coef - 3) * self.knot_s

    def basis(self, t: Any, derivative: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """:func:`basis` on this layout."""
        return basis(t, self.t0, self.knot_s, self.n_coef, derivative)

    def first_support(self, t: Any) -> np.ndarray:
        """Index of the first of the four coefficients acting at times ``t`` (...) [s], shape
        (...): coefficients below it have no support at or after ``t`` (a window whose data
        all lie at or after ``t`` can marginalise them)."""
        return self.basis(t)[0][..., 0]

    def active(self, t_lo: float, t_hi: float) -> range:
        """Indices of the coefficients acting anywhere in ``[t_lo, t_hi]`` [s] (a window's
        coefficient keys)."""
        lo, hi = self.first_support(np.array([float(t_lo), float(t_hi)]))
        return range(int(lo), int(hi) + 4)

    def support_interval(self, i: int) -> tuple[float, float]:
        """Times ``[lo, hi]`` [s] where coefficient ``i`` has a nonzero weight, within the
        span."""
        if not 0 <= i < self.n_coef:
            raise ValueError(f"coefficient {i} is outside 0..{self.n_coef - 1}")
        h = self.knot_s
        return max(self.t0, self.t0 + (i - 3) * h), min(self.t_end, self.t0 + (i + 1) * h)


def _weights(u: np.ndarray, derivative: int = 0) -> np.ndarray:
    """Uniform cubic B-spline weights (module docstring) of local times ``u`` (...) in [0, 1],
    or their ``derivative``-th derivative in ``u``, shape (..., 4)."""
    u = np.asarray(u, dtype=float)
    u2, u3, one = u * u, u * u * u, np.ones_like(u)
    if derivative == 0:
        w = [(1 - u) ** 3, 3 * u3 - 6 * u2 + 4, -3 * u3 + 3 * u2 + 3 * u + 1, u3]
    elif derivative == 1:
        w = [-3 * (1 - u) ** 2, 9 * u2 - 12 * u, -9 * u2 + 6 * u + 3, 3 * u2]
    elif derivative == 2:
        w = [6 * (1 - u), 18 * u - 12, -18 * u + 6, 6 * u]
    else:
        raise ValueError(f"basis derivative must be 0, 1 or 2, got {derivative!r}")
    return np.stack([np.asarray(x) * one for x in w], axis=-1) / 6.0


def basis(t: Any, t0: float, h: float, n_coef: int, derivative: int = 0
          ) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients acting at times ``t`` and their weights.

    Parameters
    ----------
    t : array_like, shape (N,) or ()
        Times [s], within ``[t0, t0 + (n_coef - 3) h]``.
    t0, h : float
        Spline start [s] and knot spacing [s].
    n_coef : int
        Number of coefficients (>= 4).
    derivative : int
        0: the weights ``B_i(t)``; 1 or 2: their time derivatives [1/s, 1/s^2].

    Returns
    -------
    idx : ndarray of int, shape (N, 4) (or (4,))
        Coefficient indices ``s .. s + 3``.
    w : ndarray, shape (N, 4) (or (4,))
        ``B_i(t)`` (or its derivative) of those coefficients.
    """
    t = np.asarray(t, dtype=float)
    n_seg = n_coef - 3
    x = (t - t0) / h
    if not np.all(np.isfinite(x)) or np.any(x < -_T_SLACK_S / h) \
            or np.any(x > n_seg + _T_SLACK_S / h):
        raise ValueError(f"times must lie within the spline's span [{t0:g}, {t0 + n_seg * h:g}] s"
                         f" (got {np.nanmin(t):g} .. {np.nanmax(t):g} s)")
    s = np.clip(np.floor(x), 0, n_seg - 1).astype(int)
    u = np.clip(x - s, 0.0, 1.0)
    w = _weights(u, derivative) / h ** derivative
    return s[..., None] + np.arange(4), w


def tilt_at(t: Any, coeffs: np.ndarray, layout: KnotLayout, derivative: int = 0) -> np.ndarray:
    """``delta(t)`` [rad] (or its rate [rad/s], acceleration [rad/s^2]), shape (N, 3), of
    coefficients ``coeffs`` (n_coef, dim) [rad] at times ``t`` (N,) [s]; a third, yaw component
    is zero when ``dim = 2``."""
    c = _coeffs(coeffs, layout)
    idx, w = layout.basis(np.atleast_1d(np.asarray(t, dtype=float)), derivative)
    return _delta(c[idx], w)


def fit_coefficients(t: Any, delta: np.ndarray, layout: KnotLayout) -> np.ndarray:
    """Least-squares coefficients (n_coef, dim) of the spline through samples ``delta``
    (N, dim) [rad] at times ``t`` (N,) [s] (e.g. a known tilt history; needs samples in every
    segment)."""
    t = np.asarray(t, dtype=float)
    delta = np.asarray(delta, dtype=float)
    idx, w = layout.basis(t)
    B = np.zeros((len(t), layout.n_coef))
    np.put_along_axis(B, idx, w, axis=1)
    return np.linalg.lstsq(B, delta, rcond=None)[0]


def _coeffs(coeffs: np.ndarray, layout: KnotLayout) -> np.ndarray:
    c = np.asarray(coeffs, dtype=float)
    if c.ndim != 2 or c.shape[0] != layout.n_coef or c.shape[1] not in (2, 3):
        raise ValueError(f"coefficients must have shape ({layout.n_coef}, 2 or 3), got {c.shape}")
    return c


def _delta(c4: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``delta`` (..., 3) of the four coefficients ``c4`` (..., 4, dim) with weights ``w``
    (..., 4)."""
    d = np.einsum("...j,...jk->...k", w, c4)
    if d.shape[-1] == 2:
        d = np.concatenate([d, np.zeros(d.shape[:-1] + (1,))], axis=-1)
    return d


def base_attitude(T0: np.ndarray, coeffs: np.ndarray, t: Any, layout: KnotLayout
                  ) -> np.ndarray:
    """``C_nt(t) = T0 Exp(delta(t))``, shape (N, 3, 3), of the base attitude at the start
    ``T0`` (3, 3), coefficients (n_coef, dim) [rad] and times ``t`` (N,) [s]."""
    return np.asarray(T0, dtype=float) @ so3.exp(tilt_at(t, coeffs, layout))


def base_chain(D_err_T: np.ndarray, delta: np.ndarray, w: np.ndarray, dim: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """The chain rule through ``C_nt = T0 Exp(delta)`` (module docstring).

    Parameters
    ----------
    D_err_T : ndarray, shape (N, m, 3) or (m, 3)
        Jacobian of a residual in the base attitude ``C_nt`` (right perturbation).
    delta : ndarray, shape (N, 3) or (3,)
        ``delta(t)`` [rad].
    w : ndarray, shape (N, 4) or (4,)
        Weights of the four coefficients acting at each time.
    dim : int
        Components per coefficient (2 or 3).

    Returns
    -------
    D_err_T0 : ndarray, shape (N, m, 3) or (m, 3)
    D_err_c : ndarray, shape (N, m, 4, dim) or (m, 4, dim)
        Jacobian in each of the four coefficients.
    """
    D_T0 = D_err_T @ so3.T(_exp(delta))
    D_d = (D_err_T @ so3.right_jacobian(delta))[..., :dim]             # (..., m, dim)
    return D_T0, D_d[..., :, None, :] * w[..., None, :, None]


def _exp(delta: np.ndarray) -> np.ndarray:
    """``Exp`` of rotation vectors (..., 3); one vector through GTSAM's (a factor callback)."""
    return so3.exp1(delta) if delta.ndim == 1 else so3.exp(delta)


def _moving(fn: Callable[..., Any], T0: np.ndarray, c4: np.ndarray, w: np.ndarray,
            R: np.ndarray, args: tuple, jacobians: bool) -> Any:
    """Residual ``fn(C_nt(t), R, *args)`` through ``fn(I, C_nt(t)^T R, *args)`` (module
    docstring) with its Jacobians ``D_err_T`` swapped for ``D_err_T0`` and ``D_err_c`` appended."""
    delta = _delta(c4, w)
    C_nt = np.asarray(T0, dtype=float) @ _exp(delta)
    Rrel = so3.T(C_nt) @ np.asarray(R, dtype=float)
    if not jacobians:
        return fn(np.eye(3), Rrel, *args)
    e, D_T, *rest = fn(np.eye(3), Rrel, *args, jacobians=True)
    D_T0, D_c = base_chain(D_T, delta, w, c4.shape[-1])
    return (e, D_T0, *rest, D_c)


def _vectorised(fn: Callable[..., Any], T0: np.ndarray, coeffs: np.ndarray, R: np.ndarray,
                t: Any, layout: KnotLayout, args: tuple, jacobians: bool) -> Any:
    c = _coeffs(coeffs, layout)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    R = np.asarray(R, dtype=float).reshape(len(t), 3, 3)
    idx, w = layout.basis(t)
    out = _moving(fn, T0, c[idx], w, R, args, jacobians)
    return (*out, idx) if jacobians else out


def moving_encoder_error(T0: np.ndarray, coeffs: np.ndarray, R: np.ndarray, theta: Any,
                         t: Any, layout: KnotLayout, jacobians: bool = False) -> Any:
    """Encoder residual [rad], shape (N, 3), on the moving base (factors.encoder_factor's
    ``encoder_error`` at ``C_nt(t)``) of ``T0`` (3, 3), coefficients (n_coef, dim) [rad],
    ``R = C_nb`` (N, 3, 3), encoder angles ``theta`` (N,) [rad] at times ``t`` (N,) [s];
    optional ``(D_err_T0 (N, 3, 3), D_err_R (N, 3, 3), D_err_c (N, 3, 4, dim), idx (N, 4))``."""
    return _vectorised(encoder_error, T0, coeffs, R, t, layout,
                       (np.asarray(theta, dtype=float),), jacobians)


def moving_mounted_encoder_error(T0: np.ndarray, coeffs: np.ndarray, R: np.ndarray, theta: Any,
                                 t: Any, layout: KnotLayout, mount_tilt: np.ndarray,
                                 jacobians: bool = False) -> Any:
    """``mounted_encoder_error`` on the moving base, mount tilt (2,) [rad]; optional
    ``(D_err_T0, D_err_R, D_err_m (N, 3, 2), D_err_c (N, 3, 4, dim), idx)``."""
    return _vectorised(mounted_encoder_error, T0, coeffs, R, t, layout,
                       (np.asarray(theta, dtype=float), mount_tilt), jacobians)


def moving_encoder_model_error(T0: np.ndarray, coeffs: np.ndarray, R: np.ndarray,
                               theta_enc: Any, rate: Any, accel: Any, t: Any,
                               layout: KnotLayout, mount_tilt: np.ndarray,
                               enc_errors: np.ndarray, jacobians: bool = False) -> Any:
    """``encoder_model_error`` (harmonics and latency, table rate [rad/s] and angular
    acceleration [rad/s^2] (N,)) on the moving base; optional ``(D_err_T0, D_err_R, D_err_m,
    D_err_enc (N, 3, 5), D_err_c (N, 3, 4, dim), idx)``."""
    return _vectorised(encoder_model_error, T0, coeffs, R, t, layout,
                       (np.asarray(theta_enc, dtype=float), np.asarray(rate, dtype=float),
                        np.asarray(accel, dtype=float), mount_tilt, enc_errors), jacobians)


def moving_axis_error(T0: np.ndarray, coeffs: np.ndarray, R: np.ndarray, t: Any,
                      layout: KnotLayout, jacobians: bool = False) -> Any:
    """Single-axis residual [rad], shape (N, 2), on the moving base (factors.axis_factor's
    ``axis_error`` at ``C_nt(t)``); optional ``(D_err_T0 (N, 2, 3), D_err_R (N, 2, 3),
    D_err_c (N, 2, 4, dim), idx (N, 4))``."""
    return _vectorised(axis_error, T0, coeffs, R, t, layout, (), jacobians)


def moving_mounted_axis_error(T0: np.ndarray, coeffs: np.ndarray, R: np.ndarray, t: Any,
                              layout: KnotLayout, mount_tilt: np.ndarray,
                              jacobians: bool = False) -> Any:
    """``mounted_axis_error`` on the moving base, mount tilt (2,) [rad]; optional
    ``(D_err_T0, D_err_R, D_err_m (N, 2, 2), D_err_c (N, 2, 4, dim), idx)``."""
    return _vectorised(mounted_axis_error, T0, coeffs, R, t, layout, (mount_tilt,), jacobians)


# --- the prior -------------------------------------------------------------------------------

def tilt_prior_rows(n_coef: int, motion: BaseMotion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The random-walk and gauge prior as whitened linear rows ``(A x - b) / sigma ~ N(0, 1)``.

    ``x`` stacks the coefficients ``[c_0, c_1, ...]`` (n_coef * dim,); rows ``dim * i + k``
    (``i < n_coef - 1``) are ``c_{i+1, k} - c_{i, k}`` with sigma ``q_k sqrt(h)``, the last
    ``dim`` rows the gauge ``tilt(t_start) = (c_0 + 4 c_1 + c_2) / 6 = 0`` with sigma
    ``gauge_sigma``. The gauge is on the tilt at the start rather than on ``c_0`` so that ``T0``
    is the base attitude at ``t_start`` itself (with ``c_0 = 0``, ``T0`` would be that attitude
    turned by ``-(4 c_1 + c_2) / 6``); a prior row rather than a reparametrisation keeps every
    segment's four coefficient keys alike.

    Returns
    -------
    A : ndarray, shape (n_coef * dim, n_coef * dim)
    b : ndarray, shape (n_coef * dim,)
    sigma : ndarray, shape (n_coef * dim,) [rad]
    """
    if not isinstance(n_coef, int) or n_coef < 4:
        raise ValueError(f"a cubic B-spline needs n_coef >= 4 coefficients, got {n_coef!r}")
    d = motion.dim
    eye = np.eye(d)
    A = np.zeros((n_coef * d, n_coef * d))
    for i in range(n_coef - 1):
        A[d * i:d * (i + 1), d * i:d * (i + 1)] = -eye
        A[d * i:d * (i + 1), d * (i + 1):d * (i + 2)] = eye
    g = (n_coef - 1) * d
    for j in range(3):
        A[g:, d * j:d * (j + 1)] = _B_AT_0[j] * eye
    sigma = np.concatenate([np.tile(motion.step_sigma, n_coef - 1), np.full(d, motion.gauge_sigma)])
    return A, np.zeros(n_coef * d), sigma


def gauge_weights() -> np.ndarray:
    """Weights (3,) of coefficients 0-2 in the gauge row ``tilt(t_start) = 0``."""
    return _B_AT_0[:3].copy()


def tilt_prior_information(n_coef: int, motion: BaseMotion) -> np.ndarray:
    """Information matrix ``A^T diag(sigma^-2) A`` [1/rad^2], shape (n_coef * dim,) * 2, of
    :func:`tilt_prior_rows`."""
    A, _, sigma = tilt_prior_rows(n_coef, motion)
    Aw = A / sigma[:, None]
    return Aw.T @ Aw


def tilt_prior_whitened(coeffs: np.ndarray, motion: BaseMotion) -> np.ndarray:
    """Whitened prior residuals (n_coef * dim,) of coefficients (n_coef, dim) [rad]."""
    c = np.asarray(coeffs, dtype=float)
    A, b, sigma = tilt_prior_rows(c.shape[0], motion)
    return (A @ c.reshape(-1) - b) / sigma


def make_tilt_prior_factors(coef_keys: list[int], motion: BaseMotion) -> list[gtsam.CustomFactor]:
    """GTSAM factors of :func:`tilt_prior_rows` on the coefficient keys (Vector dim each): one
    per random-walk step ``(c_i, c_{i+1})`` and the gauge on ``(c_0, c_1, c_2)``."""
    d = motion.dim
    eye = np.eye(d)
    n = len(coef_keys)
    if n < 4:
        raise ValueError(f"a cubic B-spline needs >= 4 coefficient keys, got {n}")

    def step(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
        k0, k1 = this.keys()
        if H is not None:
            H[0], H[1] = -eye, eye
        return v.atVector(k1) - v.atVector(k0)

    def gauge(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
        ks = this.keys()
        if H is not None:
            for j in range(3):
                H[j] = _B_AT_0[j] * eye
        return _B_AT_0[:3] @ np.stack([v.atVector(k) for k in ks])

    step_noise = gtsam.noiseModel.Diagonal.Sigmas(motion.step_sigma)
    out = [gtsam.CustomFactor(step_noise, [coef_keys[i], coef_keys[i + 1]], step)
           for i in range(n - 1)]
    out.append(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(d, motion.gauge_sigma),
                                  list(coef_keys[:3]), gauge))
    return out


# --- GTSAM wrappers ---------------------------------------------------------------------------

def _callback(fn: Callable[..., Any], keys: tuple[int, ...], n_extra: int, t: float,
              layout: KnotLayout, args: tuple) -> Callable[..., np.ndarray]:
    """``CustomFactor`` callback on (T0, R, c_s .. c_{s+3}, extra keys...) of one time ``t``:
    ``fn(C_nt(t), R, *args, *extra values)``."""
    if len(keys) != 6 + n_extra:
        raise ValueError(f"a moving-base factor needs {6 + n_extra} keys (T0, R, the 4 "
                         f"coefficients, {n_extra} more), got {len(keys)}")
    _, w = layout.basis(float(t))
    kT0, kR, kc, ke = keys[0], keys[1], keys[2:6], keys[6:]

    def f(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
        T0, R = v.atRot3(kT0).matrix(), v.atRot3(kR).matrix()
        c4 = np.stack([v.atVector(k) for k in kc])
        extra = tuple(v.atVector(k) for k in ke)
        out = _moving(fn, T0, c4, w, R, args + extra, H is not None)
        if H is None:
            return out
        e, D_T0, D_R, *D_extra, D_c = out
        H[0], H[1] = D_T0, D_R
        for j in range(4):
            H[2 + j] = D_c[:, j, :]
        for j, D in enumerate(D_extra):
            H[6 + j] = D
        return e

    return f


def moving_encoder_callback(keys: tuple[int, ...], theta: float, t: float, layout: KnotLayout,
                            rate: float | None = None, accel: float = 0.0
                            ) -> Callable[..., np.ndarray]:
    """``CustomFactor`` callback of one encoder reading ``theta`` [rad] at ``t`` [s] on keys
    (T0: Rot3, C_nb: Rot3, c_s .. c_{s+3}: Vector dim[, mount tilt: Vector2[, encoder errors:
    Vector5]]); the encoder errors need the table ``rate`` [rad/s] and ``accel`` [rad/s^2]."""
    n_extra = len(keys) - 6
    th = float(theta)
    if n_extra == 2:
        if rate is None:
            raise ValueError("the encoder errors need the table rate at the reading")
        return _callback(encoder_model_error, keys, 2, t, layout, (th, float(rate), float(accel)))
    if n_extra == 1:
        return _callback(mounted_encoder_error, keys, 1, t, layout, (th,))
    return _callback(encoder_error, keys, 0, t, layout, (th,))


def moving_axis_callback(keys: tuple[int, ...], t: float, layout: KnotLayout
                         ) -> Callable[..., np.ndarray]:
    """``CustomFactor`` callback of the single-axis factor at ``t`` [s] on keys (T0: Rot3,
    C_nb: Rot3, c_s .. c_{s+3}: Vector dim[, mount tilt: Vector2])."""
    n_extra = len(keys) - 6
    return _callback(mounted_axis_error if n_extra == 1 else axis_error, keys, max(n_extra, 0),
                     t, layout, ())


def make_moving_encoder_factor(keys: tuple[int, ...], theta: float, t: float,
                               layout: KnotLayout, sigmas: np.ndarray,
                               robust: gtsam.noiseModel.Base | None = None,
                               rate: float | None = None, accel: float = 0.0
                               ) -> gtsam.CustomFactor:
    """GTSAM encoder factor on the moving base (keys of :func:`moving_encoder_callback`; the
    coefficient keys are those of ``layout.basis(t)``), noise sigmas (3,) [rad]."""
    f = moving_encoder_callback(keys, theta, t, layout, rate, accel)
    noise = robust if robust is not None else gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas))
    return gtsam.CustomFactor(noise, list(keys), f)


def make_moving_axis_factor(keys: tuple[int, ...], t: float, layout: KnotLayout,
                            sigma_tilt: float) -> gtsam.CustomFactor:
    """GTSAM single-axis factor on the moving base (keys of :func:`moving_axis_callback`),
    noise ``sigma_tilt`` [rad]."""
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(2, float(sigma_tilt)),
                              list(keys), moving_axis_callback(keys, t, layout))
