"""The factors of a north-finder graph as stacked arrays with key indices::

    sum_k |e_rot,k|^2 + rho(|e_acc,k|) + rho(|e_enc,k|) + |e_axis,k|^2 + |e_gauge,k|^2
        + |e_walk,j|^2 (+ priors),

one array per factor kind and per-factor data (preintegrated rotations, compressed accelerometer
blocks, encoder readings), each row naming its keyframe ``k`` (keys ``R(k)``, ``R(k+1)``) and
bias segment. graph.bulk evaluates and linearises them in one numpy pass per kind;
:func:`custom_graph` builds the equivalent per-factor ``gtsam.CustomFactor`` graph from the same
arrays (the same error functions, factors.*_factor) for tests, residuals and user graphs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np

from northfinder.factors.accel_factor import make_accel_factor
from northfinder.factors.axis_factor import make_axis_factor
from northfinder.factors.encoder_factor import make_encoder_factor
from northfinder.factors.rotation_factor import make_rotation_factor
from northfinder.graph import keys as K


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


def _huber(threshold: float | None, dim: int) -> gtsam.noiseModel.Base | None:
    if threshold is None:
        return None
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(threshold),
                                          gtsam.noiseModel.Unit.Create(dim))


def _add_interval_factors(graph: gtsam.NonlinearFactorGraph, st: FactorStack) -> None:
    """The rotation and accelerometer CustomFactors of ``st``, in interval order."""
    xkey = (K.X,) if st.x_lin is not None else ()
    r, a = st.rot, st.acc
    n_z = a.c.shape[-1] if len(a.k) else 0
    robust = _huber(st.robust_acc, n_z)
    for i in range(len(r.k)):
        k, j = int(r.k[i]), int(r.seg[i])
        kg, ka = K.gyro_bias_segment(j), K.accel_bias_segment(j)
        J_x = None if r.J_x is None else r.J_x[i]
        graph.add(make_rotation_factor((K.R(k), K.R(k + 1), kg, K.S, *xkey), r.dR[i],
                                       r.J_g[i], r.J_s[i], r.E_ie[i], r.sigma[i], st.b_g_lin,
                                       st.s_lin, J_x, st.x_lin))
        graph.add(make_accel_factor((K.R(int(a.k[i])), kg, K.S, ka, K.P, *xkey), a.R_u[i],
                                    a.c[i], st.b_g_lin, st.s_lin, robust, st.x_lin))


def _add_table_factors(graph: gtsam.NonlinearFactorGraph, st: FactorStack) -> None:
    """Encoder, axis and gauge CustomFactors of ``st``."""
    if st.enc is not None:
        e = st.enc
        mount = (K.M,) if e.mounted else ()
        model = (K.E,) if e.rate is not None else ()
        robust = None
        if st.robust_enc is not None:
            robust = gtsam.noiseModel.Robust.Create(
                gtsam.noiseModel.mEstimator.Huber.Create(st.robust_enc),
                gtsam.noiseModel.Diagonal.Sigmas(e.sigmas))
        for i in range(len(e.k)):
            rate = None if e.rate is None else float(e.rate[i])
            acc = 0.0 if e.accel is None else float(e.accel[i])
            graph.add(make_encoder_factor((K.T, K.R(int(e.k[i])), *mount, *model),
                                          float(e.theta[i]), e.sigmas, robust, rate, acc))
    if st.axis is not None:
        mount = (K.M,) if st.axis.mounted else ()
        for k in st.axis.k:
            graph.add(make_axis_factor((K.T, K.R(int(k)), *mount), st.axis.sigma))
    if st.gauge is not None:
        for k, sig in zip(st.gauge.k, st.gauge.sigmas, strict=True):
            graph.add(make_encoder_factor((K.T, K.R(int(k))), 0.0, sig))


def prior_factors(priors: PriorRows) -> list[gtsam.NonlinearFactor]:
    """GTSAM factors of ``priors``: ``PriorFactorVector`` on a single key, a Gaussian
    CustomFactor over several (the calibration prior on ``P, S``)."""
    out: list[gtsam.NonlinearFactor] = []
    for keys, mean, W in priors.blocks:
        d = len(mean)
        model: gtsam.noiseModel.Base
        if np.count_nonzero(W - np.diag(np.diag(W))) == 0:
            model = gtsam.noiseModel.Diagonal.Sigmas(1.0 / np.diag(W))
        else:
            model = gtsam.noiseModel.Gaussian.SqrtInformation(W)
        if len(keys) == 1:
            out.append(gtsam.PriorFactorVector(keys[0], mean, model))
            continue
        out.append(gtsam.CustomFactor(model, list(keys), _stacked_prior(keys, mean, d)))
    return out


def _stacked_prior(keys: tuple[int, ...], mean: np.ndarray, d: int):
    """Callback of a prior on the concatenation of several vector keys."""
    mean = np.array(mean, dtype=float)

    def f(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
        parts = [v.atVector(k) for k in keys]
        if H is not None:
            o = 0
            for i, p in enumerate(parts):
                H[i] = np.eye(d, len(p), -o)
                o += len(p)
        return np.concatenate(parts) - mean

    return f


def custom_graph(st: FactorStack, with_priors: bool = True) -> gtsam.NonlinearFactorGraph:
    """The per-factor ``gtsam.CustomFactor`` graph of ``st`` (the same factors, keys and noise
    models the bulk path evaluates), priors included when ``st`` has them and ``with_priors``."""
    graph = gtsam.NonlinearFactorGraph()
    _add_interval_factors(graph, st)
    if st.walk is not None:
        for j, sg, sa in zip(st.walk.j, st.walk.sigma_g, st.walk.sigma_a, strict=True):
            for key, sig in ((K.gyro_bias_segment, sg), (K.accel_bias_segment, sa)):
                graph.add(gtsam.BetweenFactorVector(key(int(j) - 1), key(int(j)), np.zeros(3),
                                                    gtsam.noiseModel.Isotropic.Sigma(3, sig)))
    _add_table_factors(graph, st)
    if with_priors and st.priors is not None:
        for f in prior_factors(st.priors):
            graph.add(f)
    return graph


def huber_threshold(robust_k: float | None, dim: int) -> float | None:
    """Huber threshold ``robust_k * sqrt(dim)`` on a whitened residual norm (None: Gaussian)."""
    return None if robust_k is None else robust_k * math.sqrt(dim)
