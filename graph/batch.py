"""Batch smoothing of a whole log: coarse inertial-frame alignment, then Levenberg-Marquardt over
the full factor graph (graph.model), re-linearising the preintegration until it is stable, then
marginal covariances and an observability verdict::

    x* = argmin_x sum |e_i(x)|^2,   P = (J^T J)^-1 at x*  (QR Schur complement)

Between re-linearisations the accelerometer blocks' lever terms follow the z scale (and the
extended gyro terms) by graph.lever's shift; a long log's extended-model (or encoder-less) start
comes from a pre-pass on its first :data:`PREPASS_S`. The observability verdict is
graph.verdict's rule, fed with the Schur complement of the data factors (exact); a parameter it
rejects is reported at its prior, with the reason in words.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import gtsam
import numpy as np

from northfinder.factors import so3
from northfinder.factors.attitude import Rz
from northfinder.factors.blas import one_blas_thread
from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.mount import mount_rotation
from northfinder.factors.preintegration import (
    BlockIndex,
    delta_rotations,
    keyframe_indices,
    sample_dt,
    smoothed_angular_acceleration,
)
from northfinder.factors.units import DEG
from northfinder.graph import keys as K
from northfinder.graph import parameters as P
from northfinder.graph.coarse import inertial_alignment
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.factor_rows import FactorStack
from northfinder.graph.information import (
    covariance_of_information,
    solution_information,
    tilt_covariance,
)
from northfinder.graph.lever import MAX_SHIFTS, SHIFT_MISALIGN, SHIFT_SCALE, LeverShift
from northfinder.graph.linearize import GraphState, Layout
from northfinder.graph.lm import LM_GROUP, levenberg_marquardt_stack
from northfinder.graph.misfit import (
    MAX_CHI2_PER_DOF,
    convergence_notes,
    data_dof,
    misfit,
    misfit_notes,
)
from northfinder.graph.model import (
    BuiltGraph,
    Linearization,
    ModelOptions,
    base_motion_of,
    bias_segments,
    build_graph,
    encoder_at,
    encoder_covered,
    gap_intervals,
    model_choices,
    prior_information,
    prior_vectors,
    tilt_rows,
)
from northfinder.graph.results import Estimate, attitude_with_sigma, euler_jacobian
from northfinder.graph.threads import Background
from northfinder.graph.verdict import (
    MOUNT_TILT_INCLUDES,
    Motion,
    base_motion_notes,
    hold_at_prior,
    judge,
)
from northfinder.graph.verdict import notes as verdict_notes


def propagate_attitudes(log: ImuLog, kf: np.ndarray, C0: np.ndarray, b_g: np.ndarray,
                        s_z: float, lat_rad: float, gyro_extra: np.ndarray | None = None
                        ) -> np.ndarray:
    """Keyframe attitudes ``C_nb(t_k)``, shape (K+1, 3, 3), by gyro propagation from ``C0``
    (``gyro_extra``: the extended model's ``[m_x, m_y, a]``)."""
    from northfinder.factors.earth import omega_ie_n

    dR = delta_rotations(log.t, log.omega_ib_b, BlockIndex.from_keyframes(kf), b_g, s_z,
                         log.interval_mean, gyro_extra)
    E = so3.exp(-np.diff(log.t[kf])[:, None] * omega_ie_n(lat_rad))
    out = np.empty((len(kf), 3, 3))
    out[0] = C0
    for k in range(len(kf) - 1):
        out[k + 1] = E[k] @ out[k] @ dR[k]
    return out


def initial_values(log: ImuLog, kf: np.ndarray, C0: np.ndarray, use_encoder: bool,
                   lat_rad: float, n_segments: int = 1, extended: bool = False,
                   pre: gtsam.Values | None = None, n_tilt: int = 0, tilt_dim: int = 2
                   ) -> tuple[gtsam.Values, np.ndarray]:
    """Values at a coarse start: attitudes from ``C0`` (IMU at t0), zero biases and arms (and,
    ``extended``, zero mount tilt and extended gyro terms; ``n_tilt`` zero tilt-spline
    coefficients of ``tilt_dim`` components: the base at rest); or, from a pre-pass ``pre`` on
    the log's start (:func:`_prepass`), its constants (every bias segment from its first) and
    the keyframe attitudes from its base attitude and mount tilt (encoder) or by gyro
    propagation with its gyro terms from its first attitude."""
    v = gtsam.Values()
    for i in range(n_tilt):
        v.insert(K.tilt_coefficient(i), np.zeros(tilt_dim))
    start = {K.S: np.zeros(1), K.P: np.zeros(4)}
    if extended:
        start.update({K.M: np.zeros(2), K.X: np.zeros(3), K.E: np.zeros(5)})
    if pre is not None:
        start = {key: pre.atVector(key) for key in start}
    b0 = np.zeros(3) if pre is None else pre.atVector(K.G)
    a0 = np.zeros(3) if pre is None else pre.atVector(K.accel_bias_segment(0))
    if use_encoder:
        T, mount = (None, None) if pre is None else (
            pre.atRot3(K.T).matrix(), start[K.M] if extended else None)
        T0, R_kf = encoder_start(log, kf, C0, lat_rad, T, mount)
        v.insert(K.T, gtsam.Rot3(T0))
    else:
        R0 = C0 if pre is None else pre.atRot3(K.R(0)).matrix()
        R_kf = propagate_attitudes(log, kf, R0, b0, float(start[K.S][0]), lat_rad,
                                   start[K.X] if extended and pre is not None else None)
        v.insert(K.T, gtsam.Rot3(R0))
    for k, Rk in enumerate(R_kf):
        v.insert(K.R(k), gtsam.Rot3(Rk))
    for j in range(n_segments):
        v.insert(K.gyro_bias_segment(j), b0)
        v.insert(K.accel_bias_segment(j), a0)
    for key, val in start.items():
        v.insert(key, val)
    return v, R_kf


def encoder_start(log: ImuLog, kf: np.ndarray, C0: np.ndarray, lat_rad: float,
                  T: np.ndarray | None = None, mount_tilt: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Start base attitude ``C_nt`` (3, 3) and keyframe attitudes (K+1, 3, 3) with an encoder:
    ``C_nt Rz(theta) [C_rb(mount_tilt)]`` where the encoder covers a keyframe
    (graph.model.encoder_covered), gyro propagation from ``C0`` elsewhere; ``C_nt`` is ``T``
    when given, else from the first covered keyframe."""
    th = encoder_at(log, log.t[kf])
    covered = encoder_covered(log, log.t[kf])
    if not covered.any():
        raise NorthfinderError("the encoder covers none of the keyframes: run with --no-encoder")
    first = int(np.argmax(covered))
    R_gyro = propagate_attitudes(log, kf, C0, np.zeros(3), 0.0, lat_rad) if first or \
        not covered.all() else None
    T0 = (C0 if R_gyro is None else R_gyro[first]) @ Rz(th[first]).T if T is None else T
    U, _, Vt = np.linalg.svd(T0)   # project to the nearest rotation (numerical hygiene)
    T0 = U @ Vt
    C_rb = np.eye(3) if mount_tilt is None else mount_rotation(mount_tilt)
    R_kf = np.array([T0 @ Rz(a) @ C_rb for a in th])
    if R_gyro is not None:
        R_kf[~covered] = R_gyro[~covered]
    return T0, R_kf


def encoder_scale_start(log: ImuLog, kf: np.ndarray) -> float:
    """z-gyro scale factor ``s_z`` from the encoder alone, a linearisation start for the batch
    (0.0 without an encoder, or where the fit is not usable).

    Least squares over the keyframe intervals the encoder covers at both ends (IMU gaps left
    out) of ``dtheta_gyro = (1 + s_z) dtheta_enc + c dt``: the raw z-gyro angle against the
    encoder's, ``c`` the z bias plus the earth rate's vertical part. It ignores what the batch
    adds (the x / y coupling, the encoder's own errors, the weights), so it is a start, not an
    estimate: on navgrade logs it was within 3e-8 (1 h) and 2.3e-7 (10 min) of the batch's.
    """
    if not log.has_encoder or len(kf) < 4:
        return 0.0
    dt = sample_dt(log.t)
    cum = np.concatenate([[0.0], np.cumsum(log.omega_ib_b[:, 2] * dt)])
    dth_g = cum[kf[1:] + 1] - cum[kf[:-1] + 1]           # samples kf[k]+1 .. kf[k+1]
    t_kf = log.t[kf]
    covered = encoder_covered(log, t_kf)
    ok = covered[:-1] & covered[1:] & ~gap_intervals(log.t, kf)
    dth_e = np.diff(encoder_at(log, t_kf))
    if ok.sum() < 3 or not np.all(np.isfinite(dth_e[ok])):
        return 0.0
    A = np.stack([dth_e[ok], np.diff(t_kf)[ok]], axis=1)
    coef = np.linalg.lstsq(A, dth_g[ok] - dth_e[ok], rcond=None)[0]
    s0 = float(coef[0])
    return s0 if np.isfinite(s0) and abs(s0) < MAX_SCALE_START else 0.0


#: a z scale start further than this from 1 is not used (a wrong encoder unit or joint)
MAX_SCALE_START = 0.01


#: Levenberg-Marquardt iterations per linearisation: a long log converges in a few; a log of
#: seconds (heading and horizontal gyro biases barely separated, a stiff rigid-axis valley from a
#: coarse start tens of degrees off) needs up to a few hundred (measured: 230-240 at 5-8 s)
MAX_LM_ITERATIONS = 400


@dataclass
class Solution:
    """Solved graph with everything needed for covariances and diagnostics: its factors
    (``built.stack``, priors included) and the solution ``state`` (as ``values`` with the keys
    of graph.keys too)."""

    built: BuiltGraph
    state: GraphState
    values: gtsam.Values
    error: float
    iterations: int
    outer: int
    converged: bool = True   #: the last Levenberg-Marquardt run met its tolerance
    #: the last linear system (keyframes grouped by ``LM_GROUP``) when it was taken at ``state``
    linear: gtsam.GaussianFactorGraph | None = None
    timing_s: dict[str, float] = field(default_factory=dict)   #: seconds per stage

    @property
    def chi2(self) -> float:
        """Whitened residual sum of squares of every row at the solution: ``2 error`` plus what
        the block compression set aside (``built.rest_chi2``). Only this total compares
        solutions of graphs built at different linearisation points (another model, another
        start): the split between the compressed residual and the set-aside part moves with
        the blocks' column space, by far more than a likelihood-ratio test's threshold when
        the noise model is small for the log (a 300 s head: the compressed errors alone made a
        settling base look 3 100 worse with the spline; the totals, 206 000 better)."""
        return 2.0 * self.error + self.built.rest_chi2


def solve(log: ImuLog, noise: ImuNoise, opts: ModelOptions, *, lat_rad: float,
          C0: np.ndarray | None = None, max_outer: int = 4,
          max_iterations: int = MAX_LM_ITERATIONS, start: Solution | None = None) -> Solution:
    """Coarse-align (unless ``C0`` is given), then LM over the bulk linear system (graph.linearize)
    with re-linearisation. ``start``: a solution of the same log and layout (other noise
    levels, or a fixed base where ``opts`` asks for a moving one) to start from instead, with no
    coarse start or pre-pass. BLAS runs on one thread:
    the matrices are small, and its idle threads would spin against the compression's
    (:func:`graph.threads.chunk_workers`). NorthfinderError on a log shorter than two keyframe
    intervals (:func:`check_duration`)."""
    check_duration(log, opts)
    with one_blas_thread():
        return _solve(log, noise, opts, lat_rad, C0, max_outer, max_iterations, start=start)


def _solve(log: ImuLog, noise: ImuNoise, opts: ModelOptions, lat_rad: float,
           C0: np.ndarray | None, max_outer: int, max_iterations: int,
           lever: bool = True, start: Solution | None = None) -> Solution:
    """:func:`solve`'s body (``lever``: shift the lever terms, graph.lever)."""
    timing = {"coarse": 0.0, "preintegrate": 0.0, "build": 0.0, "solve": 0.0}
    # the smoothed angular acceleration beside the coarse start (both numpy over the log)
    alpha_job = Background(smoothed_angular_acceleration, log.t, log.omega_ib_b,
                           log.interval_mean, opts.alpha_cutoff_hz, noise.gyroscope_noise_density)
    t0 = time.perf_counter()
    kf = keyframe_indices(log.t, opts.keyframe_s)
    use_enc = opts.use_encoder and log.has_encoder
    n_seg = int(bias_segments(log.t, kf, opts)[-1]) + 1
    tilt = tilt_rows(log.t[kf], base_motion_of(noise, opts))
    n_tilt, tilt_dim = (0, 2) if tilt is None else (tilt.n_coef, tilt.dim)
    lay = Layout(len(kf), n_seg, opts.extended, 1, n_tilt, 0, tilt_dim)
    state = None if start is None else start_state(start, lay)
    if state is not None:
        lin = Linearization(state.get(lay.g(0)).copy(), float(state.get(slice(3, 4))[0]),
                            state.R, state.get(lay.x).copy() if opts.extended else None)
    else:
        if C0 is None:   # ten minutes fix the heading to a fraction of a degree; more is not needed
            C0 = inertial_alignment(log.slice_time(0.0, COARSE_S), lat_rad=lat_rad)
        pre = (_prepass(log, noise, opts, lat_rad, C0, max_iterations, use_enc)
               if _wants_prepass(log, opts, use_enc) else None)
        values, R_kf = initial_values(log, kf, C0, use_enc, lat_rad, n_seg, opts.extended, pre,
                                      n_tilt, tilt_dim)
        if pre is None:
            values.update(K.S, np.array([encoder_scale_start(log, kf) if use_enc else 0.0]))
        lin = Linearization(values.atVector(K.G).copy(), float(values.atVector(K.S)[0]), R_kf,
                            values.atVector(K.X).copy() if opts.extended else None)
        state = GraphState.from_values(values, lay)
    timing["coarse"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    alpha = alpha_job.result()
    timing["preintegrate"] += time.perf_counter() - t0   # what the coarse start did not hide
    its, linear = 0, None
    # the basic model with an encoder starts its z scale from it (encoder_scale_start): its
    # blocks' lever terms have nothing to follow, and the moments would cost ~6 % of the run
    lever = lever and (opts.extended or not use_enc)
    for outer in range(1, max_outer + 1):  # noqa: B007 (the pass count, read after the loop)
        built = build_graph(log, noise, opts, kf, lin, lat_rad=lat_rad,
                            alpha=alpha, timing=timing, lever_moments=lever)
        shift = LeverShift(built.stack) if lever else None
        t0 = time.perf_counter()
        run = _lm(built, state, opts, lay, max_iterations, shift)
        timing["solve"] += time.perf_counter() - t0
        built, state = run.built, run.state
        its, err, conv, linear = its + run.iterations, run.error, run.converged, run.linear
        b_g, s_z, R_new, x_g = run.b_g, run.s_z, run.R_kf, run.x_g
        moved = _moved(lin, b_g, s_z, R_new, x_g, opts, shifted=lever)
        lin = Linearization(b_g.copy(), s_z, R_new, x_g)
        if not moved:
            break
    return Solution(built, state, state.to_values(lay), err, its, outer, conv, linear, timing)


def start_state(start: Solution, lay: Layout) -> GraphState | None:
    """``start``'s state where it fits ``lay``: as it is on the same layout, with zero tilt
    coefficients appended where ``lay`` adds a moving base to ``start``'s fixed one (the fixed
    base is the moving one at zero tilt: the trial of graph.noise_fit starts from the fixed
    solution instead of a new coarse start); else None."""
    have = Layout.of(start.built.stack)
    if have == lay:
        return start.state
    if lay.n_tilt and have == dataclasses.replace(lay, n_tilt=0, tilt_first=0, tilt_dim=2):
        st = start.state
        return GraphState(st.R, st.T, np.concatenate([st.v, np.zeros(lay.n_tilt * lay.tilt_dim)]))
    return None


@dataclass
class _LMRun:
    """One Levenberg-Marquardt run of :func:`_solve` and what its outer loop reads (``built``:
    the graph as LM left it, its blocks' lever terms shifted)."""

    built: BuiltGraph
    state: GraphState
    iterations: int
    error: float
    converged: bool
    linear: gtsam.GaussianFactorGraph | None
    b_g: np.ndarray
    s_z: float
    R_kf: np.ndarray
    x_g: np.ndarray | None


def _lm(built: BuiltGraph, state: GraphState, opts: ModelOptions, lay: Layout,
        max_iterations: int, shift: LeverShift | None) -> _LMRun:
    """LM over ``built`` from ``state``, the blocks' lever terms shifted to the estimate after
    every accepted step where ``shift`` says they are due (at most :data:`MAX_SHIFTS` times)."""
    current = built

    def refresh(st: GraphState) -> FactorStack | None:
        nonlocal current
        if shift is None or shift.count >= MAX_SHIFTS:
            return None
        d = shift.delta(float(st.get(slice(3, 4))[0]), st.get(lay.x) if opts.extended else None)
        if not shift.due(d):
            return None
        current = dataclasses.replace(current, stack=shift.shifted(d, st.get(slice(4, 8))))
        return current.stack

    res = levenberg_marquardt_stack(built.stack, state, max_iterations=max_iterations,
                                   refresh=refresh)
    st = res.state
    return _LMRun(current, st, res.iterations, res.error, res.converged,
                  res.linear if res.linear_at_state else None, st.get(lay.g(0)),
                  float(st.get(slice(3, 4))[0]), st.R,
                  st.get(lay.x).copy() if opts.extended else None)


def _wants_prepass(log: ImuLog, opts: ModelOptions, use_enc: bool) -> bool:
    """A pre-pass is worth its cost: the gyro terms start far from their estimate (extended
    model, or no encoder for the z scale) and the log is long enough for
    :data:`PREPASS_S` to be a small part of it."""
    return (opts.extended or not use_enc) and log.duration_s >= PREPASS_MIN_RATIO * PREPASS_S


def _prepass(log: ImuLog, noise: ImuNoise, opts: ModelOptions, lat_rad: float, C0: np.ndarray,
             max_iterations: int, use_enc: bool) -> gtsam.Values | None:
    """The graph's values (gyro bias, z scale, extended ``[m_x, m_y, a]``, ...) on the first
    :data:`PREPASS_S` of the log (:data:`PREPASS_OUTER` linearisations), the whole log's
    linearisation point; None where the encoder does not reach into that span. On a 1 h
    installed nav-FOG log (mount tilt, 25" x / y z-sensitivity, 30 ppm asymmetry) the whole
    log's ``m`` was 1.2e-5 rad from the pre-pass's (2.5e-5 on the 1 h navgrade log), inside
    :data:`RELIN_MISALIGN`, so it took one linearisation instead of three (two)."""
    sub = log.slice_time(float(log.t[0]), float(log.t[0]) + PREPASS_S)
    if use_enc and not (sub.has_encoder and encoder_covered(
            sub, sub.t[keyframe_indices(sub.t, opts.keyframe_s)]).any()):
        return None     # the encoder starts later: the whole log's start is the coarse one
    return _solve(sub, noise, opts, lat_rad, C0, PREPASS_OUTER, max_iterations,
                  lever=False).values


#: seconds of the log's start that give the linearisation point of a long log's gyro terms
PREPASS_S = 300.0
#: the pre-pass runs on logs at least this many times :data:`PREPASS_S` long
PREPASS_MIN_RATIO = 2.5
#: linearisations of the pre-pass: one (its gyro terms then stood 1.2e-5 / 2.5e-5 rad from the
#: whole log's on the installed / navgrade 1 h logs, as with two; a second cost ~0.15 s)
PREPASS_OUTER = 1


def _moved(lin: Linearization, b_g: np.ndarray, s_z: float, R_new: np.ndarray,
           x_g: np.ndarray | None, opts: ModelOptions, shifted: bool = True) -> bool:
    """Re-linearise when the first-order bias / scale corrections are large enough for their
    second-order remainder (~ |J d|^2 / 2) to matter (|J d| > 1e-6 rad), or the tilt moved
    (heading does not enter the blocks' gyro columns), or the z scale or the extended gyro terms
    moved beyond what the lever shift (graph.lever) leaves exact: :data:`RELIN_SCALE`,
    :data:`RELIN_MISALIGN` (without the shift, ``shifted`` False, beyond what the lever terms
    at the linearisation point allow: graph.lever's ``SHIFT_SCALE``, ``SHIFT_MISALIGN``)."""
    relin_scale = RELIN_SCALE if shifted else SHIFT_SCALE
    relin_misalign = RELIN_MISALIGN if shifted else SHIFT_MISALIGN
    z_old = lin.R_kf[:, 2, :]            # the n-frame up axis seen in b, per keyframe
    z_new = R_new[:, 2, :]
    dtilt = float(np.max(np.linalg.norm(z_new - z_old, axis=-1)))
    moved = (np.max(np.abs(b_g - lin.b_g)) * opts.keyframe_s > RELIN_RAD
             or abs(s_z - lin.s_z) > relin_scale or dtilt > 1e-3)
    if x_g is not None:
        x_lin = np.zeros(3) if lin.gyro_extra is None else lin.gyro_extra
        dx = np.abs(x_g - x_lin)
        moved = moved or float(np.max(dx[:2])) > relin_misalign or float(dx[2]) > relin_scale
    return bool(moved)


def smooth_batch(log: ImuLog, noise: ImuNoise, opts: ModelOptions = ModelOptions(), *,
                 lat_rad: float | None = None, C0: np.ndarray | None = None,
                 method: str = "fg-batch") -> Estimate:
    """Estimate heading, biases, arms and scale factor of a whole log with sigmas.

    Parameters
    ----------
    log : ImuLog
        A stationary-base turntable log (never its truth).
    noise : ImuNoise
        Noise densities and bias priors.
    opts : ModelOptions
        Model options.
    lat_rad : float, optional
        Latitude [rad]; from the log's site metadata when omitted.
    C0 : ndarray, shape (3, 3), optional
        Start attitude of the IMU at the first sample (skips the coarse alignment).
    """
    t_start = time.perf_counter()
    if lat_rad is None:
        if "latitude_deg" not in log.site:
            raise NorthfinderError("the log has no site latitude: pass --lat DEG")
        lat_rad = log.latitude_rad
    sol = solve(log, noise, opts, lat_rad=lat_rad, C0=C0)
    return estimate_from_solution(log, noise, opts, sol, lat_rad, t_start, method)


class _Timed(Protocol):
    @property
    def duration_s(self) -> float: ...


def check_duration(log: _Timed, opts: ModelOptions, what: str = "log") -> None:
    """NorthfinderError unless ``log`` (an ImuLog, or a planned scenario) spans at least two
    keyframe intervals of ``opts``, the fewest a graph has a factor on: the one length rule of
    ``smooth``, ``report``, ``calibrate`` and ``plan`` (``what`` names the log in the message)."""
    if log.duration_s < 2.0 * opts.keyframe_s:
        raise NorthfinderError(f"{what} of {log.duration_s:.2f} s is shorter than two keyframe "
                               f"intervals ({opts.keyframe_s} s): nothing to estimate")


def estimate_from_solution(log: ImuLog, noise: ImuNoise, opts: ModelOptions, sol: Solution,
                           lat_rad: float, t_start: float, method: str) -> Estimate:
    """Marginal covariances, observability verdict and the :class:`Estimate`."""
    v = sol.values
    use_enc = sol.built.has_encoder
    att_key = K.T if use_enc else K.R(0)
    # joint marginal of the attitude and all constant parameters, from a QR partial elimination
    # of the keyframe attitudes (robust where Cholesky-based gtsam.Marginals gives up)
    blocks = constant_blocks(opts)
    t0 = time.perf_counter()
    with one_blas_thread():
        info_full, info_data = solution_information(
            sol.built.stack, sol.state, use_enc, blocks, prior_information(noise, opts),
            sol.linear, LM_GROUP)
    P_state = covariance_of_information(info_full)
    sol.timing_s["covariances"] = time.perf_counter() - t0
    C = v.atRot3(att_key).matrix()
    hpr, _ = attitude_with_sigma(C, P_state[P.ATTITUDE, P.ATTITUDE])
    J = euler_jacobian(C)
    cov = P.reported_covariance(J, P_state)
    values = constant_values(v, hpr, blocks)
    prior_mean, prior_sigma = prior_vectors(noise, opts)
    motion = Motion.of(log)
    verdict = judge(info_data, prior_information(noise, opts), J, prior_sigma,
                    np.sqrt(np.clip(np.diag(cov), 0.0, None)), motion)
    values, cov = hold_at_prior(values, cov, verdict, prior_mean, prior_sigma)
    notes = verdict_notes(verdict, motion, noise)
    fit = chi2_per_dof(sol)
    stationary = bool(fit < MAX_CHI2_PER_DOF)
    notes += misfit_notes(fit) + convergence_notes(sol.converged, sol.iterations)
    extra: dict[str, Any] = {"iterations": sol.iterations, "bias_segments": _segment_biases(v),
             "relinearisations": sol.outer, "chi2_per_dof": fit, "stationary": stationary,
             "converged": sol.converged,
             "keyframe_s": opts.keyframe_s, "latitude_deg": lat_rad / DEG,
             "timing_s": dict(sol.timing_s)}
    chosen, said = model_choices(opts)
    extra.update(chosen)
    notes += said
    if sol.built.stack.tilt is not None:
        extra["base_motion"] = base_motion_report(sol, use_enc)
        notes += base_motion_notes(extra["base_motion"])
    basic = slice(0, P.N_PARAMS)
    if opts.extended:
        extra["instrument"] = instrument_dict(values, cov, verdict)
    return Estimate(
        values[basic], np.sqrt(np.clip(np.diag(cov), 0.0, None))[basic], cov[basic, basic],
        {n: verdict.observable[n] for n in P.NAMES}, method,
        log.duration_s, log.n, time.perf_counter() - t_start,
        heading_of="base" if use_enc else "imu_t0", notes=tuple(notes),
        at_prior={n: r for n, r in verdict.reasons.items() if n in P.BY_NAME}, extra=extra)


def base_motion_report(sol: Solution, base_attitude: bool) -> dict[str, Any]:
    """The moving base for the JSON (``extra["base_motion"]``): knot spacing [s], tilt random
    walk [rad/sqrt(s)], the knot times ``t_s`` [s from the log's first keyframe], the spline's
    tilt at them (x, y) [rad] and its 1-sigma per knot (the larger axis), the tilt change from
    the start to the end [deg] and whether it is significant (chi2 of the change on 2 dof above
    :data:`TILT_SIGNIFICANT_CHI2`)."""
    tl = sol.built.stack.tilt
    assert tl is not None
    lay = Layout.of(sol.built.stack, LM_GROUP)
    cov_c = tilt_covariance(sol.built.stack, sol.state, base_attitude, sol.linear, LM_GROUP)
    d = tl.dim
    c = sol.state.get(slice(lay.tilt_start, lay.dim)).reshape(tl.n_coef, d)
    kn = tl.knots
    t_knots = kn.t0 + kn.knot_s * np.arange(kn.n_coef - 2)
    t_knots[-1] = min(t_knots[-1], kn.t_end)
    idx, w = kn.basis(t_knots)
    W = np.zeros((len(t_knots) * d, tl.n_coef * d))
    for n in range(len(t_knots)):
        for j in range(4):
            W[d * n:d * n + d, d * idx[n, j]:d * idx[n, j] + d] = w[n, j] * np.eye(d)
    tilt = (W @ c.reshape(-1)).reshape(-1, d)
    cov_t = W @ cov_c @ W.T
    sig = np.sqrt(np.clip(np.diag(cov_t), 0.0, None)).reshape(-1, d)
    change = tilt[-1, :2] - tilt[0, :2]
    cov_ch = cov_t[-d:, -d:][:2, :2] + cov_t[:2, :2] - cov_t[:2, -d:][:, :2] \
        - cov_t[-d:, :2][:2, :]
    try:
        chi2 = float(change @ np.linalg.solve(cov_ch, change))
    except np.linalg.LinAlgError:
        chi2 = float("inf")
    return {"knot_s": kn.knot_s, "tilt_random_walk": tl.motion.tilt_random_walk,
            "t_s": (t_knots - kn.t0).tolist(), "tilt_x_rad": tilt[:, 0].tolist(),
            "tilt_y_rad": tilt[:, 1].tolist(),
            "tilt_sigma_rad": np.max(sig[:, :2], axis=1).tolist(),
            "total_tilt_change_deg": float(np.linalg.norm(change)) / DEG,
            "significant": bool(chi2 > TILT_SIGNIFICANT_CHI2)}


#: chi2 (2 dof) of the start-to-end tilt change above which the summary says the base tilted
#: (99 %)
TILT_SIGNIFICANT_CHI2 = 9.21


def instrument_dict(values: np.ndarray, cov: np.ndarray, verdict: Any) -> dict[str, Any]:
    """The extended model's parameters for the JSON (``extra["instrument"]``), from the table:
    name -> value and sigma in SI (``*_rad`` or ratio, as the table's unit) and in the display
    unit, observable, and the reason when held at the prior."""
    out: dict[str, Any] = {}
    for p in P.INSTRUMENT_PARAMETERS:
        sig = float(np.sqrt(max(cov[p.index, p.index], 0.0)))
        item: dict[str, Any] = {"value": float(values[p.index]), "sigma": sig,
                                "unit": p.si_unit,
                                f"value_{p.display_unit}": p.to_display(values[p.index]),
                                f"sigma_{p.display_unit}": p.to_display(sig),
                                "observable": bool(verdict.observable[p.name])}
        if p.name in verdict.reasons:
            item["at_prior"] = verdict.reasons[p.name]
        if p.group == "mount_tilt":
            item["includes"] = MOUNT_TILT_INCLUDES
        out[p.name] = item
    return out


def constant_values(v: gtsam.Values, hpr: np.ndarray,
                    blocks: tuple[tuple[int, slice], ...] | None = None) -> np.ndarray:
    """The parameter vector (14,; 24 with the extended blocks) from the graph's constants and the
    attitude's (h, p, r)."""
    blocks = CONSTANT_BLOCKS if blocks is None else blocks
    x = np.zeros(max(sl.stop for _, sl in blocks))
    x[P.ATTITUDE] = hpr
    for key, sl in blocks:
        x[sl] = v.atVector(key)
    return x


#: first-order bias / scale correction [rad] above which the preintegration is re-linearised
RELIN_RAD = 1e-6
#: z scale (and z-scale asymmetry) change above which the blocks are re-linearised. Their lever
#: terms follow smaller moves without it (graph.lever, ``SHIFT_SCALE``); what is left is the
#: preintegration's second-order remainder ~ |J_x d|^2 / 2: on a 40-min installed nav-FOG log a
#: move of 1.4e-5 rad of ``m`` with the lever shift alone left every parameter within 9e-5
#: sigma of three forced re-linearisations (quadratic: ~4e-4 sigma at 3e-5)
RELIN_SCALE = 3e-5
#: x / y gyro z-sensitivity change [rad] above which the blocks are re-linearised (as
#: :data:`RELIN_SCALE`)
RELIN_MISALIGN = 3e-5

#: seconds of the log used by the coarse alignment
COARSE_S = 600.0

#: the graph's constant parameters and their slices in the parameter vector
CONSTANT_BLOCKS: tuple[tuple[int, slice], ...] = ((K.G, P.GYRO_BIAS), (K.A, P.ACCEL_BIAS),
                                                  (K.P, P.ARMS), (K.S, P.GYRO_Z_SCALE))
#: ... and the extended instrument model's
EXTENDED_BLOCKS: tuple[tuple[int, slice], ...] = CONSTANT_BLOCKS + (
    (K.M, P.MOUNT_TILT), (K.X, P.GYRO_EXTRA), (K.E, P.ENCODER_ERRORS))


def constant_blocks(opts: ModelOptions) -> tuple[tuple[int, slice], ...]:
    """The constant parameters' keys and slices of the model ``opts`` describes."""
    return EXTENDED_BLOCKS if opts.extended else CONSTANT_BLOCKS


def _segment_biases(v: gtsam.Values) -> dict[str, list] | None:
    """Per-segment bias estimates when biases are a random walk (segment 0 is reported)."""
    if not v.exists(K.gyro_bias_segment(1)):
        return None
    out: dict[str, list] = {"gyro_bias_radps": [], "accel_bias_mps2": []}
    j = 0
    while v.exists(K.gyro_bias_segment(j)):
        out["gyro_bias_radps"].append(v.atVector(K.gyro_bias_segment(j)).tolist())
        out["accel_bias_mps2"].append(v.atVector(K.accel_bias_segment(j)).tolist())
        j += 1
    return out


def chi2_per_dof(sol: Solution) -> float:
    """Whitened residual sum of squares per degree of freedom at the solution (about 1 if the
    noise model is right), including what the block compression set aside."""
    return misfit(sol.chi2, data_dof(sol.built), sol.values.dim())


__all__ = ["smooth_batch", "solve", "Solution", "initial_values", "propagate_attitudes",
           "encoder_start", "estimate_from_solution", "check_duration", "CONSTANT_BLOCKS",
           "EXTENDED_BLOCKS", "constant_blocks", "instrument_dict", "constant_values",
           "MAX_LM_ITERATIONS", "chi2_per_dof", "start_state"]
