"""The factors of a north-finder graph as stacked arrays with key indices::

    sum_k |e_rot,k|^2 + rho(|e_acc,k|) + rho(|e_enc,k|) + |e_axis,k|^2 + |e_gauge,k|^2
        + |e_walk,j|^2 (+ priors),

one array per factor kind and per-factor data (preintegrated rotations, compressed accelerometer
blocks, encoder readings), each row naming its keyframe ``k`` (keys ``R(k)``, ``R(k+1)``) and
bias segment. graph.linearize evaluates and linearises them in one numpy pass per kind;
graph.gtsam_graph builds the equivalent per-factor ``gtsam.CustomFactor`` graph from the same
arrays (the same error functions, factors.*_factor).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from northfinder.factors.base_motion import BaseMotion, KnotLayout


@dataclass(frozen=True)
class RotationRows:
    """Rotation factors of intervals ``k`` (keys ``R(k), R(k+1), G(seg), S[, X]``).

    Attributes
    ----------
    k, seg : ndarray, shape (n,)
        Keyframe interval and bias segment of each factor.
    dR, J_g, J_s, E_ie : ndarray, shapes (n, 3, 3), (n, 3, 3), (n, 3), (n, 3, 3)
        Preintegration (factors.rotation_factor).
    sigma : ndarray, shape (n,)
        Isotropic 1-sigma [rad].
    J_x : ndarray, shape (n, 3, 3), optional
        Extended gyro model's Jacobian.
    """

    k: np.ndarray
    seg: np.ndarray
    dR: np.ndarray
    J_g: np.ndarray
    J_s: np.ndarray
    E_ie: np.ndarray
    sigma: np.ndarray
    J_x: np.ndarray | None = None


@dataclass(frozen=True)
class AccelRows:
    """Compressed accelerometer blocks of intervals ``k`` (keys ``R(k), G(seg), S, A(seg), P
    [, X]``); ``R_u`` (n, nz, nz) and ``c`` (n, nz) as factors.accel_factor.AccelBlocks, and,
    when they were taken, the lever terms' moments ``B`` (n, nz, 5 J) of
    factors.lever_shift."""

    k: np.ndarray
    seg: np.ndarray
    R_u: np.ndarray
    c: np.ndarray
    B: np.ndarray | None = None


@dataclass(frozen=True)
class EncoderRows:
    """Encoder factors at keyframes ``k`` (keys ``T, R(k)[, M[, E]]``).

    Attributes
    ----------
    k : ndarray, shape (m,)
        Keyframe of each reading.
    theta : ndarray, shape (m,)
        Table angle [rad].
    rate, accel : ndarray, shape (m,), optional
        Extended model with an encoder: table rate [rad/s] and angular acceleration [rad/s^2]
        the latency term multiplies (then the fourth key ``E``).
    sigmas : ndarray, shape (3,)
        Per-axis 1-sigma [rad].
    mounted : bool
        Extended model: the mount tilt ``M`` is a key.
    """

    k: np.ndarray
    theta: np.ndarray
    sigmas: np.ndarray
    mounted: bool = False
    rate: np.ndarray | None = None
    accel: np.ndarray | None = None


@dataclass(frozen=True)
class AxisRows:
    """Rigid-axis factors at keyframes ``k`` (keys ``T, R(k)[, M]``), 1-sigma ``sigma`` [rad]."""

    k: np.ndarray
    sigma: float
    mounted: bool = False


@dataclass(frozen=True)
class GaugeRows:
    """Plain encoder factors at angle 0 (keys ``T, R(k)``) that fix a gauge: the first
    keyframe's yaw without an encoder, and the weak yaw after each IMU gap; ``sigmas`` (m, 3)."""

    k: np.ndarray
    sigmas: np.ndarray


@dataclass(frozen=True)
class BiasWalkRows:
    """Random-walk factors ``b(j) - b(j-1) ~ N(0, sigma^2)`` between bias segments ``j - 1`` and
    ``j`` (shape (w,)), gyro and accelerometer 1-sigmas (w,) [rad/s, m/s^2]."""

    j: np.ndarray
    sigma_g: np.ndarray
    sigma_a: np.ndarray


@dataclass(frozen=True)
class PriorRows:
    """Priors on the constants as Gaussian rows ``e = W (x[block] - mean)``.

    Attributes
    ----------
    blocks : tuple of (key, ndarray, ndarray)
        Per prior: the key list it covers (in order), its mean (d,) and the square root
        information ``W`` (d, d) (upper triangular; diagonal for independent sigmas).
    """

    blocks: tuple[tuple[tuple[int, ...], np.ndarray, np.ndarray], ...]


@dataclass(frozen=True)
class TiltRows:
    """The moving base (factors.base_motion): the encoder and axis rows see the base at
    ``C_nt(t_k) = T0 Exp(delta(t_k))``, the spline's coefficients ``first .. first + n_coef - 1``
    of ``knots`` are constants of the graph (keys ``K.tilt_coefficient(i)``), with the random-walk
    rows ``c_{i+1} - c_i`` of the ``steps`` ``i`` (global indices) and, with ``gauge``, the row
    ``tilt(t_start) = 0``.

    Attributes
    ----------
    motion : BaseMotion
        Prior and knot spacing.
    knots : KnotLayout
        The whole log's knot layout.
    t_kf : ndarray, shape (n_kf,)
        Time of each keyframe of the stack [s] (the spline's time axis).
    first, n_coef : int
        Global index of the stack's first coefficient and how many it holds.
    steps : ndarray of int, shape (w,)
        Random-walk rows between coefficients ``i`` and ``i + 1`` (both held).
    gauge : bool
        The gauge row on coefficients 0-2 (held).
    """

    motion: BaseMotion
    knots: KnotLayout
    t_kf: np.ndarray
    first: int
    n_coef: int
    steps: np.ndarray
    gauge: bool

    @property
    def dim(self) -> int:
        """Components per coefficient."""
        return self.motion.dim


@dataclass(frozen=True)
class FactorStack:
    """Every factor of one linearisation as stacked arrays (module docstring).

    Attributes
    ----------
    n_kf : int
        Keyframes (K+1) of the graph's key range (``R(0) .. R(n_kf - 1)``).
    n_seg : int
        Bias segments.
    extended : bool
        Extended instrument model (keys ``M, X, E``).
    b_g_lin, s_lin, x_lin
        Linearisation point of the preintegration (``x_lin`` (3,) extended, else None).
    robust_acc, robust_enc : float or None
        Huber thresholds on the whitened accelerometer-block and encoder residual norms.
    priors : PriorRows or None
        Priors on the constants, when the graph has them.
    tilt : TiltRows or None
        The moving base (None: the base attitude ``T`` is fixed).
    """

    n_kf: int
    n_seg: int
    extended: bool
    b_g_lin: np.ndarray
    s_lin: float
    x_lin: np.ndarray | None
    rot: RotationRows
    acc: AccelRows
    enc: EncoderRows | None
    axis: AxisRows | None
    gauge: GaugeRows | None
    walk: BiasWalkRows | None
    robust_acc: float | None = None
    robust_enc: float | None = None
    priors: PriorRows | None = None
    tilt: TiltRows | None = None


def huber_threshold(robust_k: float | None, dim: int) -> float | None:
    """Huber threshold ``robust_k * sqrt(dim)`` on a whitened residual norm (None: Gaussian)."""
    return None if robust_k is None else robust_k * math.sqrt(dim)
