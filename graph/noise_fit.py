"""Noise levels and the bias random walk from the log itself, by variance components::

    s_k^2  <-  s_k^2 * (e_k^T e_k) / r_k,        r_k = n_k - tr(A_k N^-1 A_k^T),

for each factor kind ``k`` whose whitening comes from one noise figure: the rotation rows from
``gyroscope_noise_density``, the accelerometer blocks' compressed rows from
``accelerometer_noise_density``, what their compression set aside (the samples' residual no
state explains) from ``accelerometer_sample_excess``, the bias-walk ties from the random walk
and instability of each sensor. The compressed rows carry the estimate and see the noise at the
keyframe scale; the set-aside part sees the sample rate, where output counts put most of their
power (a velocity count of 1 mm/s at 200 Hz reads as 700 ug/sqrt(Hz) there, while its sum over
a keyframe telescopes to two counts): one figure for both let the set-aside part, which has most
of the rows, read the counts into the density and the sigmas. ``e_k`` are the kind's whitened
residuals at the solution, ``A_k`` its whitened
Jacobian rows, ``N = A^T A`` the information of all rows, and ``r_k`` the kind's redundancy: the
degrees of freedom of its residual (Foerstner's estimator; the ``r_k`` of all rows, the priors'
included, sum to ``n_rows - n_params``, as in graph.misfit's denominator). ``E[e_k^T e_k] =
s_k^2 r_k`` when the kind's noise is ``s_k`` times the model's, so the update is unbiased; solve
-> rescale is iterated to its fixed point (2-4 passes). The redundancy is the expectation of the
kind's residual sum of squares for unit white noise on every row, ``r_k = E|P_k (I - A N^-1 A^T)
w|^2`` with ``w ~ N(0, I)``, taken from a few seeded draws through one sparse factorisation of
``N`` (a relative error of about ``sqrt(2 / (draws r_k))``: 1-2 % on a 10-minute log, less on
longer ones). The table rows (encoder, axis, gauge) keep the sigmas of the model options: where
those are far from the truth the rotation rows' share is biased (a 0.3x-navgrade gyro, whose
axis rows are then loose, is read about 8 % low).

Why the residuals and not the Allan curve of the log's static stretches: the residuals are the
noise at the keyframe scale, which is what the model weighs; the Allan curve at the sample
rate is dominated by quantisation and dither on a real ring-laser gyro (a ``tau^-1`` slope below
0.1 s), and a table that turns has no static stretch to read.

The bias random walk is turned on where the data call for it: the whitened residuals of the
rotation and accelerometer rows, summed over ``M`` consecutive stretches of the log, are
``N(0, n_m)`` when white; their mean square per row over the kind's misfit

    W = mean_m( (sum_{i in m} e_i)^2 / n_m ) / mean_i(e_i^2),

is about 1 for white residuals and grows with the stretch length for a drifting bias (a
warm-up, a flicker floor). A fit makes its residuals ``(I - A N^-1 A^T) w`` of white noise ``w``
smooth where the kind's rows have little redundancy (a free tilt per keyframe takes most of the
rotation rows' scatter), so ``W`` is compared with ``W_0``, its mean over the same seeded unit
draws through the fit: ``W / W_0 > 1 + WHITE_Z sqrt(2 / (M d))`` (d the row width), or a bias
instability in the noise model together with a misfit (of the model's own levels: once they were
fitted to the log for the moving-base test, only a drift counts), turns on bias segments of
length ``T``,
where the segment step equals the white noise's bias resolution over ``T``::

    N^2 / T = K^2 T + 2 (0.664 B)^2,

bounded to ``[MIN_SEGMENT_S, duration / MIN_SEGMENTS]``; the walk's size then comes from the
variance components of its ties (with the densities: the iteration runs whenever the walk was
turned on here or the model misfits, ``chi2/dof`` outside ``[1/3, 3]``). A log the model fits
with white residuals is solved once, as graph.batch would. Residuals that still drift after
the last pass (``W`` above the band) are not noise: a note says the sigmas are not to be
trusted. A noise file (``--imu``) is never
rescaled and an explicit ``--bias-segment-s`` never changed; what was chosen is said in a note
and in ``extra["noise"]``, ``extra["bias_walk"]``.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import gtsam
import numpy as np

from northfinder.factors.base_motion import BaseMotion
from northfinder.factors.imu_log import ImuLog, concat_logs
from northfinder.factors.imu_noise import FLICKER_FLOOR, ImuNoise
from northfinder.graph import keys as K
from northfinder.graph.batch import (
    Solution,
    chi2_per_dof,
    estimate_from_solution,
    solve,
    start_state,
)
from northfinder.graph.inputs import is_error_free
from northfinder.graph.linearize import (
    Layout,
    constant_rows,
    linear_system,
    linearize,
    rows_by_kind,
)
from northfinder.graph.lm import LM_GROUP, chain_ordering, damping
from northfinder.graph.misfit import (
    MAX_CHI2_PER_DOF,
    WHITE_Z,
    count_note,
    white_band,
    whiteness,
)
from northfinder.graph.model import ModelOptions, base_motion_of, tilt_rows
from northfinder.graph.results import Estimate
from northfinder.graph.verdict import Motion

if TYPE_CHECKING:   # graph.window is imported where the window runs: the batch never needs it
    from northfinder.graph.window import WindowResult

#: chi2/dof below which the noise model is too pessimistic to keep (the mirror of the misfit
#: threshold graph.misfit.MAX_CHI2_PER_DOF)
MIN_CHI2_PER_DOF = 1.0 / MAX_CHI2_PER_DOF
#: most solve -> rescale passes after the first solve
MAX_PASSES = 4
#: a pass whose scales all change by less than this ends the iteration
SCALE_TOL = 0.03
#: unit-noise draws of the redundancy (module docstring)
REDUNDANCY_DRAWS = 4
#: the moving-base trial runs only where the score test (:func:`score_gain`) reaches this
#: z-score, below the likelihood ratio's :data:`WHITE_Z` that decides: the two agreed within
#: 1 in chi2 on still and settling logs (n = 16-126), and a still base passes the screen
#: about 2 % of the time (then the trial runs and keeps the base fixed); on a 1 h log the
#: screen took 0.8-1.0 s where the trial took 3.1 s
SCREEN_Z = 2.0
#: the score test's Gauss-Newton step is damped as LM's first (``lambda0``): a direction
#: neither model determines (the basic model's gauge, keyframes before a late encoder) would
#: make the undamped system indeterminate
SCORE_DAMPING = 1e-6
#: the window's heading wander (graph.window.heading_wander, N(0, 1) per update for a still
#: base; still logs gave 1.5-2.6 over 9-34 updates) above which the whole-log moving base is
#: tried
WANDER_Z = 4.0
#: shortest bias segment chosen [s] and fewest segments of a log
MIN_SEGMENT_S = 60.0
MIN_SEGMENTS = 8
#: an axis wobble tolerance up to this is rigid for the drift test's shortcut [rad] (1 arcsec)
RIGID_AXIS_RAD = 4.84813681109536e-06
#: the scale kinds: factor kind -> the ImuNoise figure it sets
KINDS = {"rotation": "gyro", "accelerometer": "accel", "accel_rest": "accel_rest",
         "walk_gyro": "gyro_walk", "walk_accel": "accel_walk"}


@dataclass(frozen=True)
class AdaptiveFit:
    """What :func:`smooth_adaptive` gives: the estimate, the last solution, and the noise
    model and options it was solved with."""

    estimate: Estimate
    solution: Solution
    noise: ImuNoise
    opts: ModelOptions


@dataclass(frozen=True)
class Components:
    """Whitened residual sum of squares ``chi2`` and redundancy ``dof`` of each kind."""

    chi2: dict[str, float]
    dof: dict[str, float]

    def ratio(self, kind: str) -> float:
        """``chi2 / dof`` of ``kind`` (1 when its noise figure is right)."""
        return self.chi2[kind] / max(self.dof[kind], 1e-9)


def _walk_split(sol: Solution, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the gyro and accelerometer bias-walk ties among the constant rows
    (graph.linearize.constant_rows: per tie, three gyro rows then three accelerometer rows)."""
    walk = sol.built.stack.walk
    n = 0 if walk is None else len(walk.j)
    base = 6 * np.arange(n)[:, None]
    return (base + np.arange(3)).ravel(), (base + 3 + np.arange(3)).ravel()


@dataclass(frozen=True)
class _Draws:
    """Each kind's rows (indices into the stacked rows, in time order, ``d`` wide) and the
    residuals ``(I - A N^-1 A^T) u`` of unit white draws ``u`` (module docstring)."""

    slices: dict[str, np.ndarray]
    width: dict[str, int]
    residuals: list[np.ndarray]


def _draws(sol: Solution, kinds: dict[str, Any], draws: int, seed: int) -> _Draws:
    """The fit's projection applied to ``draws`` seeded unit white-noise vectors (``kinds``:
    graph.linearize.rows_by_kind at ``sol``)."""
    import scipy.sparse as sp  # here: a log the model fits never needs it (0.4 s to import)
    import scipy.sparse.linalg as spla

    st, x = sol.built.stack, sol.state
    lay = Layout.of(st)
    A, _, has_j, A_c, _ = linear_system(st, x, lay)
    n, m, w = A.shape
    dim = lay.dim
    # the per-keyframe rows of [R(k) | R(k+1) | C] as one sparse matrix over [R(0..n-1) | C]
    kk, ii, cc = np.nonzero(A)
    col = np.where(cc < 3, 3 * kk + cc, np.where(cc < 6, 3 * (kk + 1) + cc - 3, 3 * n + cc - 6))
    keep = (cc >= 6) | (cc < 3) | has_j[kk]
    rows = kk * m + ii
    p = A_c.shape[0]
    rc, cc_c = np.nonzero(A_c)
    J = sp.csr_matrix((np.concatenate([A[kk, ii, cc][keep], A_c[rc, cc_c]]),
                       (np.concatenate([rows[keep], n * m + rc]),
                        np.concatenate([col[keep], 3 * n + cc_c]))),
                      shape=(n * m + p, 3 * n + dim))
    present = np.zeros((n, m), dtype=bool)
    slices: dict[str, np.ndarray] = {}
    width: dict[str, int] = {}
    o = 0
    for name, r in kinds.items():
        d = r.e.shape[-1]
        present[r.k, o:o + d] = True
        idx = np.zeros((n, m), dtype=bool)
        idx[r.k, o:o + d] = True
        slices[name], width[name] = np.flatnonzero(idx.ravel()), d
        o += d
    assert o == m, "rows_by_kind and linear_system disagree on the rows"
    wg, wa = _walk_split(sol, lay)
    slices["walk_gyro"], slices["walk_accel"] = n * m + wg, n * m + wa
    width["walk_gyro"] = width["walk_accel"] = 3
    mask = np.concatenate([present.ravel(), np.ones(p, dtype=bool)])
    N = (J.T @ J).tocsc()
    N = N + sp.identity(N.shape[0], format="csc") * (1e-12 * float(N.diagonal().max()))
    # [R(0..n-1) | C]: a block-banded matrix with a dense border last; the natural order keeps
    # its fill inside the band and the border (N is positive definite: no pivoting)
    lu = spla.splu(N, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(draws):
        u = rng.standard_normal(J.shape[0]) * mask
        out.append(u - J @ lu.solve(J.T @ u))
    return _Draws(slices, width, out)


def variance_components(sol: Solution, draws: int = REDUNDANCY_DRAWS,
                        seed: int = 0) -> Components:
    """Each kind's residual sum of squares and redundancy at ``sol`` (module docstring).

    Returns
    -------
    Components
        ``rotation``, ``accelerometer`` (the compressed rows), ``accel_rest`` (what the
        compression set aside), ``axis``, ``walk_gyro``, ``walk_accel`` (zero rows without bias
        segments), and the other table rows and priors.
    """
    st, x = sol.built.stack, sol.state
    lay = Layout.of(st)
    kinds = rows_by_kind(st, x, lay)
    dr = _draws(sol, kinds, draws, seed)
    dof = {k: sum(float(np.sum(e[dr.slices[k]] ** 2)) for e in dr.residuals) / draws
           for k in (*kinds, "walk_gyro", "walk_accel")}
    chi2 = {k: float(np.sum(r.e ** 2)) for k, r in kinds.items()}
    wg, wa = _walk_split(sol, lay)
    e_c, _ = constant_rows(st, x, lay)
    chi2["walk_gyro"], chi2["walk_accel"] = float(np.sum(e_c[wg] ** 2)), float(
        np.sum(e_c[wa] ** 2))
    chi2["accel_rest"], dof["accel_rest"] = sol.built.rest_chi2, float(sol.built.rest_dof)
    return Components(chi2, dof)


def drifting(sol: Solution, draws: int = REDUNDANCY_DRAWS, seed: int = 1) -> dict[str, float]:
    """The kinds (``rotation``, ``accelerometer``) whose residuals drift: their ``W`` over
    ``W_0``, the mean ``W`` of white noise through the same fit, above the band ``1 + WHITE_Z
    sqrt(2 / (M d))`` (module docstring). Returned: that ratio of each drifting kind."""
    st = sol.built.stack
    kinds = rows_by_kind(st, sol.state, Layout.of(st))
    tested = {k: kinds[k] for k in ("rotation", "accelerometer")
              if k in kinds and whiteness(kinds[k].e) is not None}
    rigid = st.axis is None or st.axis.sigma <= RIGID_AXIS_RAD
    if st.walk is None and st.tilt is None and rigid:
        # constant biases on a fixed, rigid base take out little of a drift (W_0 is about 1 or
        # more): residuals inside the white band need no draws (a free tilt, a spline or bias
        # segments take out the low frequencies, and W_0 falls below 1)
        tested = {k: r for k, r in tested.items()
                  if cast(float, whiteness(r.e)) > white_band(r.e)}
    if not tested:
        return {}
    dr = _draws(sol, kinds, draws, seed)
    out: dict[str, float] = {}
    for kind, rows in tested.items():
        W = cast(float, whiteness(rows.e))
        d = dr.width[kind]
        W0 = [whiteness(e[dr.slices[kind]].reshape(-1, d)) for e in dr.residuals]
        W_white = float(np.mean([v for v in W0 if v is not None] or [1.0]))
        if W / W_white > white_band(rows.e):
            out[kind] = W / W_white
    return out


def segment_length(noise: ImuNoise, duration_s: float, keyframe_s: float) -> float:
    """Bias segment length [s]: where the gyro's segment step equals its white-noise bias
    resolution (module docstring), within ``[MIN_SEGMENT_S, duration / MIN_SEGMENTS]``."""
    N = noise.gyroscope_noise_density
    K2 = noise.gyroscope_random_walk ** 2
    c = 2.0 * (FLICKER_FLOOR * noise.gyroscope_bias_instability) ** 2
    if K2 > 0.0:
        T = (-c + math.sqrt(c * c + 4.0 * K2 * N * N)) / (2.0 * K2)
    elif c > 0.0:
        T = N * N / c
    else:
        T = math.inf
    lo = max(MIN_SEGMENT_S, 10.0 * keyframe_s)
    hi = max(lo, duration_s / MIN_SEGMENTS)
    return float(min(max(T, lo), hi))


def _scaled(noise: ImuNoise, scale: dict[str, float]) -> ImuNoise:
    out = noise.scaled(gyro=scale["gyro"], accel=scale["accel"],
                       gyro_walk=scale["gyro_walk"], accel_walk=scale["accel_walk"])
    return dataclasses.replace(out, accelerometer_sample_excess=(
        noise.accelerometer_sample_excess * scale["accel_rest"] / scale["accel"]))


def score_gain(log: Any, noise: ImuNoise, moving: ModelOptions, sol: Solution
               ) -> tuple[float, int]:
    """The moving base's score test at the fixed solution ``sol``: the chi2 decrease that one
    Gauss-Newton step of the moving-base model (``moving``) predicts from ``sol`` with zero
    tilt, less the fixed model's own (about 0 at a converged ``sol``), and the spline's
    coefficient count ``n``. It is the likelihood ratio to second order (about ``n`` on a still
    base), from one linearisation of the solved factors with the spline's rows added (its
    columns enter only through the base attitude of the table rows, factors.base_motion): no
    rebuild and no iterations."""
    st = sol.built.stack
    tilt = tilt_rows(log.t[sol.built.kf], base_motion_of(noise, moving))
    if tilt is None:
        return 0.0, 0
    stm = dataclasses.replace(st, tilt=tilt)
    x = start_state(sol, Layout.of(stm))
    assert x is not None, "the fixed solution's layout is the moving one's without the spline"

    def predicted(stack: Any, state: Any) -> float:
        lay = Layout.of(stack, LM_GROUP)
        lin = linearize(stack, state, lay)
        lam = SCORE_DAMPING   # as LM: a direction neither model determines (a gauge) has no
        while lam <= 1e6:     # gradient, and the damping keeps its step finite
            damped = gtsam.GaussianFactorGraph()
            damped.push_back(lin)
            damped.push_back(damping(lay, lam))
            try:
                delta = damped.optimize(chain_ordering(lay))
            except RuntimeError:   # numerically indeterminate at this damping: damp more
                lam *= 100.0
                continue
            return 2.0 * (lin.error(gtsam.VectorValues.Zero(delta)) - lin.error(delta))
        return math.inf   # no prediction: the trial decides

    own = 0.0 if sol.converged else predicted(st, sol.state)
    return predicted(stm, x) - own, tilt.n_coef * tilt.dim


def _moving_base_trial(log: Any, noise: ImuNoise, opts: ModelOptions, sol: Solution,
                       lat_rad: float, C0: np.ndarray, drift: dict[str, float]
                       ) -> tuple[Solution, ModelOptions, str | None]:
    """The same log with the moving base (factors.base_motion's default prior), solved where
    the score test (:func:`score_gain`) passes its screen :data:`SCREEN_Z`, and kept when its
    likelihood-ratio gain ``chi2_fixed - chi2_moving`` (:attr:`Solution.chi2`, every row's
    total) exceeds the spline's ``n`` coefficients by ``WHITE_Z sqrt(2 n)`` (for a fixed base
    the gain is about ``n``: the prior's random walk makes it less); else ``sol`` and ``opts``
    as they were, and no note. Tried on every turning table: a base that settles is absorbed
    into the fixed base's attitude and biases with white residuals and chi2/dof near 1
    (benchmarks.real_instruments --every-term: 2.4-105 sigma off with no note), so the
    residuals cannot be what asks for it. ``noise`` must be the log's levels (chi2/dof near 1;
    :func:`smooth_adaptive` scales a model that misfits first): the ratio is a chi2 only
    there. ``drift``: what drifted, for the note."""
    trial_opts = dataclasses.replace(opts, base_motion=BaseMotion())
    score, n = score_gain(log, noise, trial_opts, sol)
    if n == 0 or score < n + SCREEN_Z * math.sqrt(2.0 * n):
        return sol, opts, None
    trial = solve(log, noise, trial_opts, lat_rad=lat_rad, C0=C0, start=sol)
    gain = sol.chi2 - trial.chi2   # the totals: Solution.chi2
    if gain <= n + WHITE_Z * math.sqrt(2.0 * n):   # n: the spline's, as score_gain counted
        return sol, opts, None
    why = ("the accelerometer residuals drift on a turning table and a slowly tilting base "
           "explains them" if "accelerometer" in drift else
           "on a turning table a slowly tilting base explains the data")
    return trial, trial_opts, (f"moving base turned on: {why} (the fit gains {gain:.3g} in "
                               f"chi2 for {n} spline coefficients)")


def _walk_on(noise: ImuNoise, opts: ModelOptions, duration_s: float, drift: dict[str, float],
             fit0: float) -> tuple[ModelOptions, dict[str, Any], str]:
    """Bias segments of :func:`segment_length` turned on: the options, the
    ``extra["bias_walk"]`` record with why (what drifts, or else the model's misfit ``fit0``
    with a bias instability), and the note."""
    T = segment_length(noise, duration_s, opts.keyframe_s)
    ws = ", ".join(f"{k} W = {v:.3g}" for k, v in drift.items())
    why = (f"the residuals drift over the log ({ws})" if drift
           else "the noise model has a bias instability and the constant bias misfits "
                f"(chi2/dof = {fit0:.3g})")
    return dataclasses.replace(opts, bias_segment_s=T), {
        "bias_segment_s": T, "source": "log", "reason": why,
        "whiteness": {k: float(v) for k, v in drift.items()}}, _walk_note(T, why)


def _walk_note(T: float, why: str) -> str:
    return f"bias random walk turned on ({T:.0f}-s bias segments): {why}"


def _levels_note(base: ImuNoise, scale: dict[str, float], fit0: float) -> str:
    return (f"noise levels estimated from the log (gyro {scale['gyro']:.3g}x of the {base.name} "
            f"model, accel {scale['accel']:.3g}x at the keyframes and "
            f"{scale['accel_rest']:.3g}x at the sample rate, bias walks "
            f"{scale['gyro_walk']:.3g}x and {scale['accel_walk']:.3g}x): the {base.name} model "
            f"gave chi2/dof = {fit0:.3g}")


def _fit_levels(log: Any, base: ImuNoise, scale: dict[str, float], opts: ModelOptions,
                sol: Solution, lat_rad: float, C0: np.ndarray, max_passes: int = MAX_PASSES
                ) -> tuple[Solution, ImuNoise, int]:
    """Variance components -> rescale ``scale`` (in place) -> re-solve, to the fixed point
    (at most ``max_passes``); the last solution, its noise model and the passes taken."""
    noise, passes = _scaled(base, scale), 0
    for _ in range(max_passes):
        comp = variance_components(sol)
        step = {fig: math.sqrt(comp.ratio(kind)) for kind, fig in KINDS.items()
                if comp.dof.get(kind, 0.0) >= 1.0}
        for fig, f in step.items():
            scale[fig] *= f
        noise = _scaled(base, scale)
        sol = solve(log, noise, opts, lat_rad=lat_rad, C0=C0, start=sol)
        passes += 1
        if all(abs(f - 1.0) < SCALE_TOL for f in step.values()):
            break
    return sol, noise, passes


def _halved_segments(log: Any, noise: ImuNoise, opts: ModelOptions, sol: Solution,
                     lat_rad: float, C0: np.ndarray, after: dict[str, float]
                     ) -> tuple[Solution, ModelOptions, dict[str, float], int]:
    """The biases drift faster than the segments follow: halve them (down to
    :data:`MIN_SEGMENT_S`) while the residuals still drift; the solution, options, what still
    drifts and the passes taken (``after``: what drifts at ``sol``)."""
    passes = 0
    while after and (opts.bias_segment_s or 0.0) > MIN_SEGMENT_S:
        T = max(float(opts.bias_segment_s or 0.0) / 2.0, MIN_SEGMENT_S)
        opts = dataclasses.replace(opts, bias_segment_s=T)
        sol = solve(log, noise, opts, lat_rad=lat_rad, C0=C0)
        passes += 1
        after = drifting(sol)
    return sol, opts, after, passes


def _levels(noise: ImuNoise, scale: dict[str, float], after: dict[str, float]
            ) -> dict[str, Any]:
    """The ``extra["noise"]`` figures of the model solved with and what still drifts."""
    return {"whiteness_after": {k: float(v) for k, v in after.items()},
            "gyroscope_noise_density": noise.gyroscope_noise_density,
            "accelerometer_noise_density": noise.accelerometer_noise_density,
            "gyroscope_random_walk": noise.gyroscope_random_walk,
            "accelerometer_random_walk": noise.accelerometer_random_walk,
            "accelerometer_sample_excess": noise.accelerometer_sample_excess,
            "gyro_scale": scale["gyro"], "accel_scale": scale["accel"],
            "accel_sample_scale": scale["accel_rest"],
            "gyro_walk_scale": scale["gyro_walk"], "accel_walk_scale": scale["accel_walk"]}


def smooth_adaptive(log: Any, noise: ImuNoise, opts: ModelOptions = ModelOptions(), *,
                    lat_rad: float, noise_fixed: bool = False, segment_fixed: bool = False,
                    base_fixed: bool = False, method: str = "fg-batch") -> AdaptiveFit:
    """The batch estimate with the noise levels and the bias random walk taken from the log
    where the given model does not fit it (module docstring).

    Parameters
    ----------
    log : ImuLog
        The recording.
    noise : ImuNoise
        The noise model (a file's, the log's metadata, or the default).
    opts : ModelOptions
        Model options; ``opts.bias_segment_s`` set or ``segment_fixed``: the bias model is kept.
    lat_rad : float
        Latitude [rad].
    noise_fixed : bool
        The noise model is the user's (``--imu``): never rescaled (its misfit note stays).
    segment_fixed : bool
        The bias segment length is the user's (``--bias-segment-s``): never changed.
    base_fixed : bool
        The base model is the user's (``--fixed-base``, or ``opts.base_motion`` set): never
        changed; else, on a turning table, the moving base is tried and kept where it explains
        the data (:func:`_moving_base_trial`).
    method : str
        The estimate's method name.

    Returns
    -------
    AdaptiveFit
        With ``estimate.extra["noise"]`` and ``estimate.extra["bias_walk"]``.
    """
    t_start = time.perf_counter()
    given = noise_fixed           # the user's file (extra["noise"]["source"])
    if is_error_free(log.site):   # no noise: no levels to fit and no drift to read in it
        noise_fixed = segment_fixed = True
    sol = solve(log, noise, opts, lat_rad=lat_rad)
    fit0 = chi2_per_dof(sol)
    # the re-solves start from the solved first attitude instead of a new coarse alignment
    C0 = sol.values.atRot3(K.R(0)).matrix()
    t_first = time.perf_counter()
    fits = MIN_CHI2_PER_DOF < fit0 < MAX_CHI2_PER_DOF
    notes: list[str] = []
    walk: dict[str, Any] = {"bias_segment_s": opts.bias_segment_s,
                            "source": "options" if opts.bias_segment_s is not None else "off"}
    walk_fixed = segment_fixed or opts.bias_segment_s is not None
    walk_note = -1   # the index of the walk's note, once turned on
    base_free = not base_fixed and opts.base_motion is None
    # what drifts decides the bias walk; with the walk fixed it would only word the moving
    # base's note (the window's head: the draws and scipy.sparse cost 0.3-0.7 s)
    drift = {} if walk_fixed else drifting(sol)
    base = noise
    scale = {"gyro": 1.0, "accel": 1.0, "accel_rest": 1.0, "gyro_walk": 1.0, "accel_walk": 1.0}
    estimated, passes = False, 0
    if base_free and Motion.of(log).moves:
        if not noise_fixed and not fits:
            # the likelihood ratio is a chi2 only at the noise levels the log shows: with a
            # model far too small for the log (coarse output counts: chi2/dof ~ 2 000), a
            # relinearisation moves the totals by more than the test's threshold either way
            # (benchmarks.real_instruments --every-term, 300 s: -23 600 unscaled, +178 scaled)
            sol, noise, n = _fit_levels(log, base, scale, opts, sol, lat_rad, C0, max_passes=1)
            estimated, passes = True, passes + n
        sol, opts, said = _moving_base_trial(log, noise, opts, sol, lat_rad, C0, drift)
        if said:
            notes.append(said)
        if (said or estimated) and not walk_fixed:   # what drifts at the new levels or base
            drift = drifting(sol)
        if said and not estimated:
            fits = MIN_CHI2_PER_DOF < chi2_per_dof(sol) < MAX_CHI2_PER_DOF
    instability = noise.gyroscope_bias_instability > 0 or noise.accelerometer_bias_instability > 0
    # a misfit calls for the walk only where the levels are the model's: once they were fitted
    # to the log for the moving-base test, a misfit of the model's levels (coarse output
    # counts) says nothing of the biases, and only a drift does
    if not walk_fixed and (drift or (instability and not fits and not estimated)):
        opts, walk, walk_said = _walk_on(noise, opts, log.duration_s, drift, fit0)
        walk_note = len(notes)
        notes.append(walk_said)
        sol = solve(log, noise, opts, lat_rad=lat_rad, C0=C0)
        passes += 1
    fit = chi2_per_dof(sol)
    level_note = -1
    if not noise_fixed and (estimated or walk["source"] == "log"
                            or not MIN_CHI2_PER_DOF < fit < MAX_CHI2_PER_DOF):
        estimated = True
        sol, noise, n = _fit_levels(log, base, scale, opts, sol, lat_rad, C0)
        passes += n
        level_note = len(notes)
        notes.append("")
    after = drifting(sol) if passes else {}
    if after and not walk_fixed and walk["source"] == "off":
        # a drift that shows only at the log's own levels: the walk is tried now
        opts, walk, walk_said = _walk_on(noise, opts, log.duration_s, after, fit0)
        walk_note = level_note if level_note >= 0 else len(notes)
        notes.insert(walk_note, walk_said)
        level_note += int(level_note >= 0)
        sol = solve(log, noise, opts, lat_rad=lat_rad, C0=C0)
        passes += 1
        if estimated:
            sol, noise, n = _fit_levels(log, base, scale, opts, sol, lat_rad, C0)
            passes += n
        after = drifting(sol)
    if level_note >= 0:
        notes[level_note] = _levels_note(base, scale, fit0)
        noise = dataclasses.replace(noise, name=f"{base.name} scaled to the log")
    if after and walk["source"] == "log":
        sol, opts, after, n = _halved_segments(log, noise, opts, sol, lat_rad, C0,
                                                 after)
        passes += n
        walk["bias_segment_s"] = opts.bias_segment_s
        notes[walk_note] = _walk_note(float(opts.bias_segment_s or 0.0), walk["reason"])
    notes += [n for n in (_drift_note(after), count_note(log, base)) if n is not None]
    extra_s = time.perf_counter() - t_first
    est = estimate_from_solution(log, noise, opts, sol, lat_rad, t_start, method)
    info = {"source": "log" if estimated else ("file" if given else "model"),
            "model": base.name, "passes": passes, "chi2_per_dof_before": fit0,
            "extra_passes_s": extra_s, **_levels(noise, scale, after)}
    est = dataclasses.replace(est, notes=tuple(notes) + est.notes,
                              extra={**est.extra, "noise": info, "bias_walk": walk})
    return AdaptiveFit(est, sol, noise, opts)


def _drift_note(after: dict[str, float]) -> str | None:
    """The note of residuals that still drift after the noise fit (``after``: kind -> ``W``),
    else None."""
    if not after:
        return None
    return ("the residuals still drift after the noise fit ("
            + ", ".join(f"{k} W = {v:.3g}" for k, v in after.items())
            + "): unmodelled motion (a moving base) or a bias drift faster than the "
              "segments; the sigmas are not to be trusted")


#: the window's noise levels come from a batch fit of this much of the log's start [s]
HEAD_S = 300.0


def head_of(pieces: Iterable[ImuLog], seconds: float = HEAD_S
            ) -> tuple[ImuLog | None, Iterator[ImuLog]]:
    """The first ``seconds`` of a stream of consecutive pieces as one log (None for an empty
    stream), and the whole stream again (the pieces read are replayed first)."""
    it = iter(pieces)
    taken: list[ImuLog] = []
    t0: float | None = None
    for piece in it:
        taken.append(piece)
        if piece.n:
            t0 = float(piece.t[0]) if t0 is None else t0
            if float(piece.t[-1]) - t0 >= seconds:
                break
    return (concat_logs(taken) if taken else None), itertools.chain(taken, it)


def noise_from_head(head: ImuLog, noise: ImuNoise, opts: ModelOptions, *, lat_rad: float,
                    base_fixed: bool = False, noise_fixed: bool = False
                    ) -> tuple[ImuNoise, ModelOptions, list[str]]:
    """The window's noise model and base model (graph.window streams the log once): the
    batch's choices (:func:`smooth_adaptive`, bias model kept; ``noise_fixed``: the user's
    noise file, never rescaled, the base still tried) on ``head``, the log's first
    :data:`HEAD_S`; ``noise`` and ``opts`` unchanged where the model fits there. Returns them
    and the notes that say what was chosen."""
    fit = smooth_adaptive(head, noise, opts, lat_rad=lat_rad, noise_fixed=noise_fixed,
                          segment_fixed=True, base_fixed=base_fixed)
    where = f"from the log's first {head.duration_s:.0f} s"
    said = [n.replace("from the log", where, 1) for n in fit.estimate.notes
            if n.startswith(("noise levels estimated", "moving base turned on",
                             "the accelerometers output whole counts"))]
    if fit.opts.base_motion is not None and opts.base_motion is None:
        opts = dataclasses.replace(opts, base_motion=fit.opts.base_motion)
        said = [n.replace("moving base turned on", f"moving base turned on {where}", 1)
                for n in said]
    return (fit.noise if fit.estimate.extra["noise"]["source"] == "log" else noise), opts, said


def window_adaptive(source: Any, head: ImuLog | None, noise: ImuNoise, opts: ModelOptions, *,
                    window_s: float, lat_rad: float, base_fixed: bool = False,
                    noise_fixed: bool = False, update_s: float | None = None,
                    progress: bool = False, prefetch: bool = False,
                    replay: Callable[[], Any] | None = None) -> tuple[WindowResult, ImuNoise]:
    """The sliding window with the batch's choices of noise levels and base model taken on
    ``head`` (:func:`noise_from_head`, ``noise`` kept where ``noise_fixed``; None: ``noise``
    and ``opts`` as given), what
    ``smooth --window`` runs: graph.window.smooth_window over ``source`` (a log or its
    consecutive pieces), the head's notes first. Where the head kept the base fixed on a
    turning table but the whole log's residuals drift (:func:`_late_motion`), the window runs
    again over ``replay()`` (the source anew) with the moving base, kept when the likelihood
    ratio says so (a log in memory is its own replay). Returns the result and the noise model
    solved with."""
    from northfinder.graph.window import smooth_window

    if replay is None and isinstance(source, ImuLog):
        replay = lambda: source  # noqa: E731 - the log is the source again

    said: list[str] = []
    if head is not None:
        noise, opts, said = noise_from_head(head, noise, opts, lat_rad=lat_rad,
                                            base_fixed=base_fixed, noise_fixed=noise_fixed)

    def run(src: Any, o: ModelOptions) -> WindowResult:
        return smooth_window(src, noise, o, window_s=window_s, update_s=update_s,
                             lat_rad=lat_rad, progress=progress, prefetch=prefetch)

    res = run(source, opts)
    seen = head if head is not None else source if isinstance(source, ImuLog) else None
    # an error-free simulation has no drift or misfit to read (as smooth_adaptive)
    if replay is not None and not is_error_free(getattr(seen, "site", None)):
        again = replay

        def rerun(o: ModelOptions) -> WindowResult:
            return run(again(), o)

        if (not base_fixed and opts.base_motion is None and seen is not None
                and Motion.of(seen).moves):
            res, opts, late = _late_motion(res, rerun, opts)
            said += late
        if opts.bias_segment_s is None and res.estimate.extra.get("drift"):
            res, late = _late_walk(res, rerun, noise, opts)
            said += late
    if said:
        est = res.estimate
        res = dataclasses.replace(res, estimate=dataclasses.replace(
            est, notes=(*said, *est.notes)))
    return res, noise


def window_of_log(log: ImuLog, noise: ImuNoise, opts: ModelOptions, *, window_s: float,
                  lat_rad: float, base_fixed: bool = False, noise_fixed: bool = False,
                  update_s: float | None = None, progress: bool = False
                  ) -> tuple[WindowResult, ImuNoise]:
    """:func:`window_adaptive` on a log in memory (its first :data:`HEAD_S` the head, the log
    its own replay): ``smooth --window`` on a log that is not streamed (the Python API's log,
    ``--report``, ``report``, the benchmarks)."""
    t0 = float(log.t[0])
    return window_adaptive(log, log.slice_time(t0, t0 + HEAD_S), noise, opts, window_s=window_s,
                           lat_rad=lat_rad, base_fixed=base_fixed, noise_fixed=noise_fixed,
                           update_s=update_s, progress=progress)


def _late_motion(res: WindowResult, rerun: Callable[[ModelOptions], WindowResult],
                 opts: ModelOptions) -> tuple[WindowResult, ModelOptions, list[str]]:
    """A base that starts to move after the window's head (on a turning table): where the
    residuals drift over the log (``extra["drift"]``: graph.misfit's ``W`` above the white
    band), the heading wandered (``extra["heading_wander"]`` above :data:`WANDER_Z`: a drifting
    base is absorbed by the sliding estimate with white residuals on a constant-rate table) or
    the log misfits (chi2/dof at or above graph.misfit.MAX_CHI2_PER_DOF), the window
    with the moving base (``rerun``), kept where its chi2 gain exceeds the spline's ``n``
    coefficients by ``WHITE_Z sqrt(2 n)`` (:func:`_moving_base_trial`'s test on the window's
    totals); else ``res``. The result, its options and the notes to add."""
    extra = res.estimate.extra
    drift = extra.get("drift", {})
    wander = float(extra.get("heading_wander", 0.0))
    if not drift and wander <= WANDER_Z and extra["chi2_per_dof"] < MAX_CHI2_PER_DOF:
        return res, opts, []
    moving = dataclasses.replace(opts, base_motion=BaseMotion())
    trial = rerun(moving)
    n = int(trial.estimate.extra.get("tilt_coefficients", 0))
    gain = float(extra["chi2"]) - float(trial.estimate.extra["chi2"])
    ws = ", ".join(f"{k} W = {v:.3g}" for k, v in drift.items())
    why = (f"the residuals drift ({ws})" if drift else
           f"the heading wandered by {wander:.3g} of its sigmas" if wander > WANDER_Z
           else f"the model misfits (chi2/dof = {extra['chi2_per_dof']:.3g})")
    if n and gain > n + WHITE_Z * math.sqrt(2.0 * n):
        return trial, moving, [
            f"moving base turned on over the whole log: {why} though the log's first minutes "
            "showed a still base, and a slowly tilting base explains it (the window gains "
            f"{gain:.3g} in chi2 for {n} spline coefficients; it ran again)"]
    return res, opts, []


def _late_walk(res: WindowResult, rerun: Callable[[ModelOptions], WindowResult],
               noise: ImuNoise, opts: ModelOptions) -> tuple[WindowResult, list[str]]:
    """Residuals that drift over the whole log (``extra["drift"]``) with constant biases: the
    window again with the batch's bias segments (:func:`_walk_on`, the same length rule), and
    ``extra["bias_walk"]`` as the batch's; a note where they still drift. The result and the
    notes to add."""
    drift = res.estimate.extra["drift"]
    walk_opts, walk, note = _walk_on(noise, opts, res.estimate.duration_s, drift, 0.0)
    trial = rerun(walk_opts)
    est = trial.estimate
    notes = [note.replace("turned on", "turned on over the whole log", 1)
             + " (the window's first minutes did not show it; it ran again)"]
    after = est.extra.get("drift", {})
    if after:
        notes.append("the residuals still drift with the bias segments ("
                     + ", ".join(f"{k} W = {v:.3g}" for k, v in after.items())
                     + "): a bias drift faster than the segments or unmodelled motion; the "
                       "sigmas may be too small")
    trial = dataclasses.replace(trial, estimate=dataclasses.replace(
        est, extra={**est.extra, "bias_walk": walk}))
    return trial, notes


__all__ = ["AdaptiveFit", "head_of", "noise_from_head", "window_adaptive", "window_of_log",
           "HEAD_S", "Components",
           "smooth_adaptive", "score_gain", "variance_components", "drifting",
           "segment_length", "MIN_CHI2_PER_DOF", "MAX_PASSES", "SCREEN_Z"]
