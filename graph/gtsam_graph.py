"""Any north-finder problem as a GTSAM graph: the factors of a
:class:`~northfinder.graph.factor_rows.FactorStack` as ``gtsam.CustomFactor`` s (the error functions
and wrappers of factors.*_factor, the ones graph.linearize evaluates in bulk) and a solution
:class:`~northfinder.graph.linearize.GraphState` as ``gtsam.Values``::

    graph.error(values) = linearize.error(stack, state),
    graph.linearize(values) = linearize.linearize(stack, state)   (up to round-off and grouping),

with the keys of graph.keys (``R(k)`` keyframe attitudes, ``T`` base attitude, ``G``/``A``
bias segments, ``S``, ``P``, and ``M``, ``X``, ``E`` with the extended model). The library
solves in bulk; this is the GTSAM-style interface and the tests' oracle. A user may add factors
of their own on the same keys and solve with any GTSAM optimiser::

    import gtsam
    from northfinder.graph import keys as K
    from northfinder.graph.batch import solve
    from northfinder.graph.gtsam_graph import to_gtsam

    sol = solve(log, noise, opts, lat_rad=lat)
    graph, values = to_gtsam(sol.built.stack, sol.state)
    graph.add(gtsam.PriorFactorVector(K.G, b_g_known, gtsam.noiseModel.Isotropic.Sigma(3, s)))
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()

(``GraphState.from_values(result, Layout.of(stack))`` takes the result back to numpy.) The
CustomFactors call back into Python per factor: fine for minutes of log.
"""
from __future__ import annotations

import gtsam
import numpy as np

from northfinder.factors import base_motion as bm
from northfinder.factors.accel_factor import make_accel_factor
from northfinder.factors.axis_factor import make_axis_factor
from northfinder.factors.encoder_factor import make_encoder_factor
from northfinder.factors.rotation_factor import make_rotation_factor
from northfinder.graph import keys as K
from northfinder.graph.factor_rows import FactorStack, PriorRows
from northfinder.graph.linearize import GraphState, Layout


def to_gtsam(stack: FactorStack, state: GraphState, with_priors: bool = True
             ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The problem ``stack`` at ``state`` as a GTSAM graph and values.

    Parameters
    ----------
    stack : FactorStack
        Factors of one linearisation (e.g. ``graph.batch.solve(...).built.stack``).
    state : GraphState
        A point of its variables (e.g. the solution ``solve(...).state``).
    with_priors : bool
        Include the priors on the constants when the stack has them.

    Returns
    -------
    graph : gtsam.NonlinearFactorGraph
        One CustomFactor per data factor (rotation and accelerometer block per keyframe
        interval; encoder, or rigid-axis and gauge, per keyframe), ``BetweenFactorVector`` bias
        walks, and the priors (``PriorFactorVector``, or a Gaussian CustomFactor over ``P, S``
        for a calibration file).
    values : gtsam.Values
        ``state`` with the keys of graph.keys.
    """
    return custom_graph(stack, with_priors), state.to_values(Layout.of(stack))


def _huber(threshold: float | None, noise: gtsam.noiseModel.Base) -> gtsam.noiseModel.Base | None:
    """``noise`` under a Huber loss of ``threshold``, or None without one."""
    if threshold is None:
        return None
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(threshold),
                                          noise)


def _add_interval_factors(graph: gtsam.NonlinearFactorGraph, st: FactorStack) -> None:
    """The rotation and accelerometer CustomFactors of ``st``, in interval order."""
    xkey = (K.X,) if st.x_lin is not None else ()
    r, a = st.rot, st.acc
    n_z = a.c.shape[-1] if len(a.k) else 0
    robust = _huber(st.robust_acc, gtsam.noiseModel.Unit.Create(n_z))
    for i in range(len(r.k)):
        k, j = int(r.k[i]), int(r.seg[i])
        kg, ka = K.gyro_bias_segment(j), K.accel_bias_segment(j)
        J_x = None if r.J_x is None else r.J_x[i]
        graph.add(make_rotation_factor((K.R(k), K.R(k + 1), kg, K.S, *xkey), r.dR[i],
                                       r.J_g[i], r.J_s[i], r.E_ie[i], r.sigma[i], st.b_g_lin,
                                       st.s_lin, J_x, st.x_lin))
        graph.add(make_accel_factor((K.R(int(a.k[i])), kg, K.S, ka, K.P, *xkey), a.R_u[i],
                                    a.c[i], st.b_g_lin, st.s_lin, robust, st.x_lin))


def _coef_keys(st: FactorStack, t: float) -> tuple[int, ...]:
    """The four tilt-coefficient keys acting at time ``t`` [s] (moving base)."""
    assert st.tilt is not None
    idx, _ = st.tilt.knots.basis(float(t))
    return tuple(K.tilt_coefficient(int(i)) for i in idx)


def _add_tilt_factors(graph: gtsam.NonlinearFactorGraph, st: FactorStack) -> None:
    """The moving base's encoder or axis CustomFactors and its tilt prior (random-walk steps
    and gauge) of ``st`` (factors.base_motion)."""
    tl = st.tilt
    assert tl is not None
    if st.enc is not None:
        e = st.enc
        extra = ((K.M,) if e.mounted else ()) + ((K.E,) if e.rate is not None else ())
        robust = _huber(st.robust_enc, gtsam.noiseModel.Diagonal.Sigmas(e.sigmas))
        for i in range(len(e.k)):
            k = int(e.k[i])
            t = float(tl.t_kf[k])
            rate = None if e.rate is None else float(e.rate[i])
            acc = 0.0 if e.accel is None else float(e.accel[i])
            graph.add(bm.make_moving_encoder_factor(
                (K.T, K.R(k), *_coef_keys(st, t), *extra), float(e.theta[i]), t, tl.knots,
                e.sigmas, robust, rate, acc))
    if st.axis is not None:
        mount = (K.M,) if st.axis.mounted else ()
        for k in st.axis.k:
            t = float(tl.t_kf[int(k)])
            graph.add(bm.make_moving_axis_factor((K.T, K.R(int(k)), *_coef_keys(st, t), *mount),
                                                 t, tl.knots, st.axis.sigma))
    keys = [K.tilt_coefficient(tl.first + i) for i in range(tl.n_coef)]
    prior = bm.make_tilt_prior_factors(keys, tl.motion)
    for i in tl.steps:
        graph.add(prior[int(i) - tl.first])
    if tl.gauge:
        graph.add(prior[-1])


def _add_table_factors(graph: gtsam.NonlinearFactorGraph, st: FactorStack) -> None:
    """Encoder, axis and gauge CustomFactors of ``st`` (the moving base's: _add_tilt_factors)."""
    if st.tilt is not None:
        _add_tilt_factors(graph, st)
    elif st.enc is not None:
        e = st.enc
        mount = (K.M,) if e.mounted else ()
        model = (K.E,) if e.rate is not None else ()
        robust = _huber(st.robust_enc, gtsam.noiseModel.Diagonal.Sigmas(e.sigmas))
        for i in range(len(e.k)):
            rate = None if e.rate is None else float(e.rate[i])
            acc = 0.0 if e.accel is None else float(e.accel[i])
            graph.add(make_encoder_factor((K.T, K.R(int(e.k[i])), *mount, *model),
                                          float(e.theta[i]), e.sigmas, robust, rate, acc))
    if st.axis is not None and st.tilt is None:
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


__all__ = ["to_gtsam", "custom_graph", "prior_factors"]
