"""Sliding-window (fixed-lag) smoothing of a log, streamed in chunks of keyframe intervals::

    at each update: add the factors of the new intervals, iterate the window to convergence,
    keep keyframe attitudes younger than the lag, marginalise older ones into a linear prior
    (graph.fixed_lag: QR partial elimination, never re-linearised),

while the constant parameters (base attitude, biases, scale factor, arms) stay in the window;
bias segments (``bias_segment_s``) enter tied to the last by the random walk and leave with
their keyframes, the first (the one reported) stays; without an encoder the first keyframe's
attitude (the one reported) stays. The window never holds more than the lag's keyframes (and
one update's); the answer at the end uses all the data, like the batch.

:class:`KeyframeStream` buffers the incoming slices and finds keyframes; :class:`WindowSmoother`
adds keyframe intervals to the fixed-lag window and reads the final :class:`Estimate`;
:func:`smooth_window` drives the two. The verdict is graph.verdict's rule, fed with the exact data
information ``inv(P_post) - info_prior`` (the joint posterior of the constants from a Schur
complement of the window's factors, its marginalised past included).
"""
from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import gtsam
import numpy as np

from northfinder.factors.attitude import Rz
from northfinder.factors.blas import one_blas_thread
from northfinder.factors.imu_log import ImuLog, concat_logs
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.mount import mount_rotation
from northfinder.factors.units import DEG
from northfinder.graph import keys as K
from northfinder.graph import parameters as P
from northfinder.graph.batch import (
    MAX_LM_ITERATIONS,
    check_duration,
    constant_blocks,
    constant_values,
    instrument_dict,
    propagate_attitudes,
)
from northfinder.graph.coarse import inertial_alignment
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.fixed_lag import FixedLagWindow
from northfinder.graph.information import covariance_of_information, schur_information
from northfinder.graph.misfit import (
    MAX_CHI2_PER_DOF,
    convergence_notes,
    data_dof,
    misfit,
    misfit_notes,
    white_band,
    whiteness,
)
from northfinder.graph.model import (
    Linearization,
    ModelOptions,
    base_motion_of,
    build_graph,
    encoder_at,
    encoder_covered,
    model_choices,
    prior_information,
    prior_vectors,
)
from northfinder.graph.results import Estimate, attitude_with_sigma, euler_jacobian
from northfinder.graph.threads import prefetched
from northfinder.graph.verdict import Motion, hold_at_prior, judge
from northfinder.graph.verdict import notes as verdict_notes

#: the stages of :attr:`WindowSmoother.timing` (the batch's names where they mean the same)
TIMING_STAGES = ("read", "coarse", "preintegrate", "build", "solve", "marginalise",
                 "covariances")

SERIES_KEYS = ("t_s", "heading_deg", "heading_sigma_deg", "r1_m", "r1_sigma_m", "r2_m",
               "r2_sigma_m", "accel_bias_mps2", "accel_bias_sigma_mps2", "gyro_bias_radps",
               "gyro_bias_sigma_radps")


@dataclass(frozen=True)
class WindowResult:
    """Final estimate (its ``series`` set) and the time series of estimates with sigmas (one row
    per update)."""

    estimate: Estimate
    series: dict[str, np.ndarray]


def _tail(log: ImuLog, i0: int) -> ImuLog:
    """Samples ``i0 ..`` of ``log`` and the encoder from 1 s before them on (at least its last
    two samples, so that a stopped encoder is still an encoder channel, with a gap)."""
    te = th = None
    if log.t_encoder is not None and log.theta_encoder is not None:
        m = log.t_encoder >= log.t[i0] - 1.0
        m[-2:] = True
        te, th = log.t_encoder[m], log.theta_encoder[m]
    return ImuLog(log.t[i0:], log.omega_ib_b[i0:], log.f_ib_b[i0:], te, th, log.interval_mean,
                  log.site, log.truth, log.t0_ns)


def iter_chunks(log: ImuLog, chunk_s: float) -> Iterator[ImuLog]:
    """Consecutive time slices of an in-memory log (the shape a streaming reader delivers):
    ``log.slice_time`` of each span, found by bisection on sorted stamps (a mask per slice
    made this quadratic in the log's length: 4 h in 10-s slices, ~4 s of masks)."""
    t0 = float(log.t[0])
    n = int(math.ceil((float(log.t[-1]) - t0) / chunk_s + 1e-9)) + 1
    te = log.t_encoder
    ordered = bool(np.all(np.diff(log.t) >= 0)) and (te is None or bool(np.all(np.diff(te) >= 0)))
    for i in range(n):
        a, b = t0 + i * chunk_s, t0 + (i + 1) * chunk_s
        if not ordered:
            piece = log.slice_time(a, b)
        else:
            i0, i1 = np.searchsorted(log.t, [a, b], side="left")
            enc: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
            if te is not None and log.theta_encoder is not None:
                e0, e1 = np.searchsorted(te, [a - 1.0, b + 1.0], side="left")
                enc = (te[e0:e1].copy(), log.theta_encoder[e0:e1].copy())
            piece = ImuLog(log.t[i0:i1].copy(), log.omega_ib_b[i0:i1].copy(),
                           log.f_ib_b[i0:i1].copy(), *enc, log.interval_mean, log.site,
                           log.truth, log.t0_ns)
        if piece.n:
            yield piece


@dataclass
class KeyframeStream:
    """The buffered samples of a stream and the keyframes found in them.

    ``buf`` holds the samples from global index ``off`` on; ``kf`` the global sample indices of
    the keyframes so far (the first sample at or after each multiple of ``spacing_s``).
    """

    chunks: Iterator[ImuLog]
    spacing_s: float
    buf: ImuLog | None = None
    ended: bool = False
    off: int = 0
    kf: list[int] = field(default_factory=lambda: [0])
    scanned: int = 1
    next_target: float = math.nan

    @property
    def log(self) -> ImuLog:
        """The buffered samples (once :meth:`read_at_least` succeeded)."""
        if self.buf is None:
            raise NorthfinderError("log is too short for the sliding window")
        return self.buf

    def read(self) -> None:
        """Append the next slice (sets ``ended`` when there is none)."""
        try:
            piece = next(self.chunks)
            self.buf = piece if self.buf is None else concat_logs([self.buf, piece])
        except StopIteration:
            self.ended = True

    def read_at_least(self, seconds: float) -> ImuLog:
        """Buffer the start of the stream for the coarse alignment."""
        while not self.ended and (self.buf is None or self.buf.duration_s < seconds):
            self.read()
        if self.buf is None or self.buf.n < 3 or self.buf.duration_s < 2.0 * self.spacing_s:
            raise NorthfinderError("log is too short for the sliding window")
        self.next_target = float(self.buf.t[0]) + self.spacing_s
        return self.buf

    def scan(self, margin: int) -> int:
        """Find the keyframes among the new samples; the number of keyframe intervals ready
        (an interval is ready once ``margin`` samples follow its end, or the stream ended)."""
        buf = self.log
        tt = buf.t
        while self.scanned < buf.n:   # the next sample at or after the target (stamps ascend)
            i = self.scanned + int(np.searchsorted(tt[self.scanned:], self.next_target - 1e-9))
            if i >= buf.n:
                self.scanned = buf.n
                break
            self.kf.append(self.off + i)
            while self.next_target <= tt[i] + 1e-9:
                self.next_target += self.spacing_s
            self.scanned = i + 1
        last = self.off + buf.n - 1
        if self.ended and self.kf[-1] != last:
            self.kf.append(last)
        return len(self.kf) - 1

    def slice_for(self, k0: int, k1: int, margin: int) -> tuple[ImuLog, np.ndarray]:
        """Samples of keyframe intervals ``k0 .. k1`` with ``margin`` samples on both sides, and
        the keyframes' local indices (shape (k1 + 1,), zero before ``k0``)."""
        lo = max(self.kf[k0] - margin, self.off)
        hi = min(self.kf[k1] + margin + 1, self.off + self.log.n)
        sub = _tail(self.log, lo - self.off)
        sub = ImuLog(sub.t[:hi - lo], sub.omega_ib_b[:hi - lo], sub.f_ib_b[:hi - lo],
                     sub.t_encoder, sub.theta_encoder, sub.interval_mean, sub.site, sub.truth,
                     sub.t0_ns)
        kf_loc = np.zeros(k1 + 1, dtype=np.int64)
        kf_loc[k0:k1 + 1] = np.array(self.kf[k0:k1 + 1]) - lo
        return sub, kf_loc

    def drop_before(self, k: int, margin: int) -> None:
        """Forget the samples keyframe interval ``k`` onwards no longer needs."""
        keep_from = max(self.kf[k] - margin, self.off)
        if keep_from > self.off:
            self.buf = _tail(self.log, keep_from - self.off)
            self.scanned -= keep_from - self.off
            self.off = keep_from


#: the factor kinds whose residuals the window tests for a drift over the log
DRIFT_KINDS = ("rotation", "accelerometer", "encoder", "axis")
#: an update's information must exceed the final's by this share for :func:`heading_wander`
WANDER_MIN_GAIN = 0.05


def heading_wander(series: dict[str, np.ndarray]) -> float:
    """How far the window's heading wandered over the log, in its own sigmas: the largest
    ``|h_i - h_end| / sqrt(s_i^2 - s_end^2)`` over the updates ``i`` (heading ``h``, sigma
    ``s``; updates whose variance exceeds the final one by less than
    :data:`WANDER_MIN_GAIN` of it left out). For constants and nested data ``h_i - h_end`` is
    independent of ``h_end`` with that variance, so each ratio is N(0, 1); a base that starts
    to move drags the heading along (0 with fewer than two updates)."""
    h = np.asarray(series.get("heading_deg", ()), float)
    s = np.asarray(series.get("heading_sigma_deg", ()), float)
    if len(h) < 2:
        return 0.0
    d = (h - h[-1] + 180.0) % 360.0 - 180.0
    var = s ** 2 - s[-1] ** 2
    ok = var > WANDER_MIN_GAIN * s[-1] ** 2
    return float(np.max(np.abs(d[ok]) / np.sqrt(var[ok]), initial=0.0))


class WindowSmoother:
    """Fixed-lag smoother (graph.fixed_lag) over keyframe intervals with the constants kept in
    the window.

    Parameters
    ----------
    noise, opts : ImuNoise, ModelOptions
        As the batch.
    window_s : float
        Smoother lag [s].
    lat_rad : float
        Latitude [rad].
    C0 : ndarray, shape (3, 3)
        Coarse attitude of the IMU at the first sample.
    use_encoder : bool
        Use the log's encoder (False: the attitude reported is the IMU's at the first sample).
    """

    def __init__(self, noise: ImuNoise, opts: ModelOptions, window_s: float, lat_rad: float,
                 C0: np.ndarray, use_encoder: bool) -> None:
        #: the window's factors and state; without an encoder its first keyframe stays
        self.fw = FixedLagWindow(opts.extended, anchor=not use_encoder,
                                 motion=base_motion_of(noise, opts))
        self.lag = float(window_s)
        self.noise, self.opts, self.lat_rad = noise, opts, lat_rad
        self.use_enc = use_encoder
        self.has_T = not use_encoder   #: the base attitude is in the graph (with an encoder:
        # from the first keyframe the encoder covers on)
        self.att_key = K.T if self.use_enc else K.R(0)
        self.blocks = constant_blocks(opts)   #: constants' keys and parameter-vector slices
        self.b_g, self.s_z, self.R_last = np.zeros(3), 0.0, C0
        #: extended model: the x/y gyro z-sensitivity and z asymmetry's linearisation point
        #: (re-read after every update, like the bias and z scale)
        self.x_g: np.ndarray | None = np.zeros(3) if opts.extended else None
        self.first = True
        self.seg_last = 0   #: bias segment of the last keyframe interval added
        self.rows: dict[str, list] = {k: [] for k in SERIES_KEYS}
        self.fit = WindowMisfit(fw=self.fw)
        self.good: _Snapshot | None = None   #: the state after the last completed update
        self.converged, self.settle_steps = False, 0   #: set by :meth:`settle`
        #: wall time per stage [s] (Estimate.extra["timing_s"])
        self.timing: dict[str, float] = dict.fromkeys(TIMING_STAGES, 0.0)
        self.t_first = math.nan   #: time of the first keyframe [s]
        #: whitened residuals of the :data:`DRIFT_KINDS` rows that left, in time order
        self.left_rows: dict[str, list[np.ndarray]] = {}

    def _keyframe_attitudes(self, sub: ImuLog, kf_loc: np.ndarray, k0: int, k1: int
                            ) -> tuple[np.ndarray, np.ndarray | None]:
        """Start attitudes (k1 - k0 + 1, 3, 3) of the new keyframes: the base attitude and the
        encoder where the encoder covers them, else gyro propagation from the last estimate;
        and the start base attitude when it enters the graph now (else None)."""
        if not self.use_enc:
            return self._propagated(sub, kf_loc, k0, k1), None
        t_kf = sub.t[kf_loc[k0:k1 + 1]]
        th, covered = encoder_at(sub, t_kf), encoder_covered(sub, t_kf)
        if not covered.any() and self.has_T:
            return self._propagated(sub, kf_loc, k0, k1), None
        T_now = None if self.fw.x is None else self.fw.x.T
        C_rb = np.eye(3) if self.fw.x is None or not self.opts.extended else \
            mount_rotation(self.fw.x.get(self.fw.lay.m))    # C_nb = C_nt Rz(theta) C_rb
        if covered.all() and self.has_T:   # the encoder places every one: no propagation
            return np.array([T_now @ Rz(a) @ C_rb for a in th]), None
        R_gyro = self._propagated(sub, kf_loc, k0, k1)
        T_new = None
        if not self.has_T:
            if not covered.any():
                return R_gyro, None
            first = int(np.argmax(covered))   # the first keyframe the encoder covers fixes
            U, _, Vt = np.linalg.svd(R_gyro[first] @ Rz(th[first]).T)   # the base's start
            T_now = T_new = U @ Vt
        R_kf = np.array([T_now @ Rz(a) @ C_rb for a in th])
        R_kf[~covered] = R_gyro[~covered]
        return R_kf, T_new

    def _propagated(self, sub: ImuLog, kf_loc: np.ndarray, k0: int, k1: int) -> np.ndarray:
        """Keyframe attitudes (k1 - k0 + 1, 3, 3) by gyro propagation from the last one."""
        return propagate_attitudes(sub, kf_loc[k0:k1 + 1], self.R_last, self.b_g, self.s_z,
                                   self.lat_rad, self.x_g)

    def add(self, sub: ImuLog, kf_loc: np.ndarray, k0: int, k1: int) -> float:
        """Add keyframe intervals ``k0 .. k1`` (sample indices ``kf_loc`` in ``sub``), iterate
        the window to convergence, record the posterior of (attitude, constants) (one QR
        elimination) and marginalise what left the lag; returns the time [s] of the last
        keyframe added."""
        tic = time.perf_counter()
        if self.first:
            self.t_first = float(sub.t[kf_loc[k0]])
        R_kf, T_new = self._keyframe_attitudes(sub, kf_loc, k0, k1)
        R_all = np.zeros((k1 + 1, 3, 3))
        R_all[k0:k1 + 1] = R_kf
        lin = Linearization(self.b_g.copy(), self.s_z, R_all,
                            None if self.x_g is None else self.x_g.copy())
        segs = self._segments(sub, kf_loc, k0, k1)
        tm: dict[str, float] = {}
        built = build_graph(sub, self.noise, self.opts, kf_loc, lin, lat_rad=self.lat_rad,
                            with_priors=self.first, block_range=(k0, k1), segments=segs,
                            timing=tm)
        self.timing["preintegrate"] += tm.get("preintegrate", 0.0)
        tic += tm.get("preintegrate", 0.0)   # "build": the rest of this stage
        t_now = float(sub.t[kf_loc[k1]])
        fw, fit, first = self.fw, self.fit, self.first
        if first and not self.use_enc:   # the IMU's attitude at the first sample
            U, _, Vt = np.linalg.svd(self.R_last)
            T_new = U @ Vt
        n_seg, n_tilt = len(fw.segs), fw.tilt_first + fw.n_tilt
        fw.add(built.stack, k0, R_kf, sub.t[kf_loc[k0:k1 + 1]], T_new)
        fit.chi2 += built.rest_chi2
        fit.dof += data_dof(built, first)
        fit.n_par += 3 * (k1 - k0 + int(first)) + (
            fw.lay.dim if first else 6 * (len(fw.segs) - n_seg)
            + fw.lay.tilt_dim * (fw.tilt_first + fw.n_tilt - n_tilt))
        if segs is not None:
            self.seg_last = int(segs[k1 - 1])
        self.first, self.has_T = False, self.has_T or T_new is not None
        self.timing["build"] += time.perf_counter() - tic
        tic = time.perf_counter()
        self.settle_steps, self.converged = fw.optimise(MAX_LM_ITERATIONS)
        self.timing["solve"] += time.perf_counter() - tic
        tic = time.perf_counter()
        x, lay = fw.x, fw.lay
        assert x is not None
        self.b_g = x.get(lay.g(fw.slot(self.seg_last))).copy()
        self.s_z = float(x.get(lay.columns(K.S))[0])
        if self.x_g is not None:
            self.x_g = x.get(lay.columns(K.X)).copy()
        self.R_last = x.R[fw.local(k1)].copy()
        info = schur_information(fw.linear_system(), lay, self.use_enc, self.blocks)
        values = self._values()
        if self.has_T:
            try:
                self.row(values, covariance_of_information(info), t_now)
            except NorthfinderError:   # not yet determined (a few keyframes): no row
                pass
        self.timing["covariances"] += time.perf_counter() - tic
        tic = time.perf_counter()
        c = fw.leaving(t_now - self.lag)
        if c > 0:
            for kind, e in fw.residuals(c, DRIFT_KINDS).items():
                self.left_rows.setdefault(kind, []).append(e)
            fit.chi2 += fw.marginalise(c)
        self.timing["marginalise"] += time.perf_counter() - tic
        self.good = _Snapshot(values, t_now, fit.copy(), self.converged, self.settle_steps,
                              info)
        return t_now

    def _values(self) -> gtsam.Values:
        """The reported attitude, the base attitude and the constants of the window's state as
        ``gtsam.Values`` (graph.keys; bias segments by their number)."""
        fw = self.fw
        x, lay = fw.x, fw.lay
        assert x is not None
        out = gtsam.Values()
        out.insert(K.T, gtsam.Rot3(x.T))
        if not self.use_enc:   # the anchor: the first keyframe
            out.insert(K.R(0), gtsam.Rot3(x.R[0]))
        for key, sl in lay.vector_slots():
            sym = gtsam.Symbol(key)
            if chr(sym.chr()) in "ga":
                key = gtsam.symbol(chr(sym.chr()), fw.segs[sym.index()])
            out.insert(key, np.array(x.get(sl)))
        return out

    def _segments(self, sub: ImuLog, kf_loc: np.ndarray, k0: int, k1: int) -> np.ndarray | None:
        """Bias segment of keyframe intervals ``k0 - 1 .. k1 - 1`` (shape (k1,), counted from
        the first keyframe as the batch counts them), or None for constant biases."""
        S = self.opts.bias_segment_s
        if S is None:
            return None
        seg = np.zeros(k1, dtype=np.int64)
        seg[k0:k1] = np.floor((sub.t[kf_loc[k0:k1]] - self.t_first) / S + 1e-9)
        if k0 > 0:
            seg[k0 - 1] = self.seg_last
        return seg

    def segment_biases(self, fw: FixedLagWindow) -> dict[str, list] | None:
        """Each bias segment's (gyro, accel) biases, as the batch's ``extra["bias_segments"]``:
        those that left the window at their estimate then, the rest at the window's (``fw``);
        None with constant biases."""
        if self.seg_last == 0:
            return None
        out: dict[str, list] = {"gyro_bias_radps": [], "accel_bias_mps2": []}
        x, lay = fw.x, fw.lay
        assert x is not None
        for j in range(self.seg_last + 1):
            if j in fw.segs:
                g, a = x.get(lay.g(fw.slot(j))), x.get(lay.a(fw.slot(j)))
            else:
                g, a = fw.left[j]
            out["gyro_bias_radps"].append(np.asarray(g).tolist())
            out["accel_bias_mps2"].append(np.asarray(a).tolist())
        return out

    def settle(self) -> None:
        """Check that an update completed (each update iterates its window to convergence with
        the batch's Levenberg-Marquardt; ``converged`` is the last one's)."""
        if self.good is None:
            raise NorthfinderError("log is too short for the sliding window")
        self.converged, self.settle_steps = self.good.converged, self.good.iterations

    def drift(self) -> dict[str, float]:
        """The kinds of :data:`DRIFT_KINDS` whose residuals over the log drift:
        graph.misfit's whiteness ``W`` above the white band (the rows that left at their
        estimates then, the rest at the last update's); their ``W``."""
        assert self.good is not None and self.good.fit.fw is not None
        rows = {k: list(v) for k, v in self.left_rows.items()}
        for kind, e in self.good.fit.fw.residuals(None, DRIFT_KINDS).items():
            rows.setdefault(kind, []).append(e)
        out = {}
        for kind, es in rows.items():
            e = np.concatenate(es)
            W = whiteness(e)
            if W is not None and W > white_band(e):
                out[kind] = W
        return out

    def row(self, est: gtsam.Values, cov: np.ndarray, t_now: float) -> None:
        """Append the series row of ``est`` with the joint posterior covariance ``cov`` (of
        the parameter vector, attitude as a tangent) at ``t_now`` [s]."""
        rows = self.rows
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        C = est.atRot3(self.att_key).matrix()
        hpr, hs = attitude_with_sigma(C, cov[P.ATTITUDE, P.ATTITUDE])
        p, sp = est.atVector(K.P), sd[P.ARMS]
        r1, r2 = P.index("r1") - P.ARMS.start, P.index("r2") - P.ARMS.start
        rows["t_s"].append(t_now)
        rows["heading_deg"].append(hpr[0] / DEG % 360.0)
        rows["heading_sigma_deg"].append(hs[0] / DEG)
        rows["r1_m"].append(p[r1])
        rows["r1_sigma_m"].append(sp[r1])
        rows["r2_m"].append(p[r2])
        rows["r2_sigma_m"].append(sp[r2])
        rows["accel_bias_mps2"].append(est.atVector(K.A).copy())
        rows["accel_bias_sigma_mps2"].append(sd[P.ACCEL_BIAS])
        rows["gyro_bias_radps"].append(est.atVector(K.G).copy())
        rows["gyro_bias_sigma_radps"].append(sd[P.GYRO_BIAS])

    def series(self) -> dict[str, np.ndarray]:
        """The convergence series, one row per update."""
        n = min(len(v) for v in self.rows.values())
        return {k: np.array(v[:n]) for k, v in self.rows.items()}

    def _posterior(self) -> tuple[gtsam.Values, np.ndarray, np.ndarray, np.ndarray]:
        """(estimate, attitude (h, p, r), sigmas (14,), joint posterior information) of the
        last completed (and settled) update's snapshot: the smoother itself may be
        half-updated after an interrupt."""
        snap = self.good
        if snap is None:
            raise NorthfinderError("interrupted before the first window update")
        est, info_post = snap.values, snap.info
        C = est.atRot3(self.att_key).matrix()
        P_state = covariance_of_information(info_post)
        hpr, _ = attitude_with_sigma(C, P_state[P.ATTITUDE, P.ATTITUDE])
        sig = np.sqrt(np.clip(np.diag(P.reported_covariance(euler_jacobian(C), P_state)),
                              0.0, None))
        return est, hpr, sig, info_post

    def estimate(self, motion: Motion, t_start: float, method: str, *, duration_s: float,
                 samples: int) -> Estimate:
        """The final :class:`Estimate` (of the last completed update, :meth:`settle` d) with
        graph.verdict's rule on the exact data information ``inv(P_post) - info_prior``;
        sigmas and correlations from the joint posterior of the window's factors; the batch's
        misfit check (chi2/dof), convergence check and notes."""
        noise, opts = self.noise, self.opts
        if not self.has_T:
            raise NorthfinderError("the encoder covers none of the log: run with --no-encoder")
        tic = time.perf_counter()
        est, hpr, sig, info_post = self._posterior()
        assert self.good is not None and self.good.fit.fw is not None
        C = est.atRot3(self.att_key).matrix()
        J = euler_jacobian(C)
        info_prior = prior_information(noise, opts)
        cov = P.reported_covariance(J, covariance_of_information(info_post))
        prior_mean, prior_sigma = prior_vectors(noise, opts)
        verdict = judge(info_post - info_prior, info_prior, J, prior_sigma, sig, motion)
        values, cov = hold_at_prior(constant_values(est, hpr, self.blocks), cov, verdict,
                                    prior_mean, prior_sigma)
        notes = verdict_notes(verdict, motion, noise)
        fit = self.good.fit.value()
        self.timing["covariances"] += time.perf_counter() - tic
        notes += misfit_notes(fit) + convergence_notes(self.converged, self.settle_steps)
        fw = self.good.fit.fw
        extra: dict[str, Any] = {
            "window_s": self.lag, "keyframe_s": opts.keyframe_s,
            "latitude_deg": math.degrees(self.lat_rad), "chi2_per_dof": fit,
            "chi2": self.good.fit.total(), "drift": self.drift(),
            "tilt_coefficients": fw.lay.tilt_dim * (fw.tilt_first + fw.n_tilt),
            "stationary": bool(fit < MAX_CHI2_PER_DOF), "timing_s": dict(self.timing),
            "bias_segments": self.segment_biases(self.good.fit.fw)}
        chosen, said = model_choices(opts)
        extra.update(chosen)
        notes += said
        if opts.extended:   # as the batch: the instrument terms beside the 14 parameters
            extra["instrument"] = instrument_dict(values, cov, verdict)
        basic = slice(0, P.N_PARAMS)
        return Estimate(
            values[basic], np.sqrt(np.clip(np.diag(cov), 0.0, None))[basic], cov[basic, basic],
            {n: verdict.observable[n] for n in P.NAMES}, method, duration_s, samples,
            time.perf_counter() - t_start, heading_of="base" if self.use_enc else "imu_t0",
            notes=tuple(notes), at_prior={n: r for n, r in verdict.reasons.items()
                                          if n in P.BY_NAME}, extra=extra)


@dataclass
class WindowMisfit:
    """The batch's chi2/dof over a stream: every row's chi2 is counted once, at the estimate
    just before its keyframes leave the window (or at the end); the chi2 of the rows that left
    (and of the blocks' compression), their residual dimensions and parameters, and ``fw`` the
    window at the snapshot (its rows counted at :meth:`value`)."""

    chi2: float = 0.0
    dof: int = 0
    n_par: int = 0
    fw: FixedLagWindow | None = None

    def copy(self) -> WindowMisfit:
        """An independent copy (the window's arrays are never changed in place)."""
        return replace(self, fw=None if self.fw is None else replace(self.fw))

    def total(self) -> float:
        """Every row's chi2, those still in the window evaluated at its estimate."""
        final = 0.0
        fw = self.fw
        if fw is not None and fw.x is not None:
            final = 2.0 * fw.rows_error(fw.x)
            if fw.prior is not None:   # the priors joined the linear prior
                final += fw.prior_chi2()
        return self.chi2 + final

    def value(self) -> float:
        """chi2/dof with the rows still in the window evaluated at its estimate."""
        return misfit(self.total(), self.dof, self.n_par)


@dataclass(frozen=True)
class _Snapshot:
    """The smoother's estimate, the time of the last keyframe [s], the misfit bookkeeping (with
    the window) and the posterior information of the constants after a completed update."""

    values: gtsam.Values
    t_s: float
    fit: WindowMisfit
    converged: bool   #: the update's Levenberg-Marquardt met its tolerance
    iterations: int   #: ... in this many iterations
    info: np.ndarray


def _progress_bar(progress: bool):
    """A tqdm bar on stderr, or None."""
    if not progress:
        return None
    import sys

    from tqdm import tqdm

    return tqdm(unit="s", desc="window", file=sys.stderr, leave=False)


def _chunks_of(source: ImuLog | Iterable[ImuLog], opts: ModelOptions,
               update_s: float, prefetch: bool = False) -> Iterator[ImuLog]:
    """The source as consecutive slices (``prefetch``: the next ones produced on a thread)."""
    if isinstance(source, ImuLog):
        check_duration(source, opts)
        return iter_chunks(source, max(update_s, 10.0))
    return prefetched(source) if prefetch else iter(source)


def _drive(stream: KeyframeStream, smoother: WindowSmoother, steps: tuple[int, int],
           margin_s: float, bar) -> tuple[float, bool]:
    """Feed the stream's keyframe intervals to the smoother until the stream ends, as many per
    update as have been added so far, within ``steps`` (min, max); (time of the last keyframe
    added [s], interrupted by Ctrl-C)."""
    k_done, t_last = 0, None
    try:
        while True:
            margin = int(math.ceil(margin_s * max(stream.log.rate_hz, 1.0)))
            ready = stream.scan(margin)
            if not stream.ended:   # an interval is ready once margin samples follow its end
                while ready > k_done and stream.kf[ready] + margin > stream.off + stream.log.n - 1:
                    ready -= 1
            # the update sizes depend on k_done alone, not on how the stream is sliced
            while ready - k_done >= (_step(steps, k_done) if not stream.ended else 1):
                k1 = min(k_done + _step(steps, k_done), ready)
                sub, kf_loc = stream.slice_for(k_done, k1, margin)
                t_prev = float(sub.t[kf_loc[k_done]])
                t_last = smoother.add(sub, kf_loc, k_done, k1)
                if bar is not None:
                    bar.update(t_last - t_prev)
                k_done = k1
            if stream.ended:
                break
            stream.drop_before(k_done, margin)   # what the next updates no longer need
            tic = time.perf_counter()
            stream.read()
            smoother.timing["read"] += time.perf_counter() - tic
            _refuse_a_late_encoder(stream, smoother)
    except KeyboardInterrupt:   # Ctrl-C: keep the last completed update
        if smoother.good is None:
            raise
        return smoother.good.t_s, True
    if t_last is None:
        raise NorthfinderError("log is too short for the sliding window")
    return t_last, False


def _step(steps: tuple[int, int], k_done: int) -> int:
    """Keyframe intervals of the next update after ``k_done``: as many as added so far,
    within ``steps`` (min, max)."""
    return max(steps[0], min(steps[1], k_done))


#: largest default update [s] (or the lag, if longer): each update iterates the lag plus the new
#: keyframes to convergence, so its fixed cost is paid per update; measured on a 1 h log with a
#: 60 s lag (in memory): updates growing to 60 s took 7.7 s, to 120 s 4.2 s, to 300 s 4.3 s, all
#: within 2e-4 sigma of one another
MAX_DEFAULT_UPDATE_S = 120.0


def _update_steps(update_s: float | None, window_s: float, spacing_s: float) -> tuple[int, int]:
    """Keyframe intervals per update (min, max): ``update_s`` when given, else from 10 s
    growing with the data added (10, 10, 20, 40, ... s) up to the lag or
    :data:`MAX_DEFAULT_UPDATE_S`, whichever is longer."""
    lo = max(1, int(round((10.0 if update_s is None else update_s) / spacing_s)))
    longest = max(window_s, MAX_DEFAULT_UPDATE_S)
    hi = lo if update_s is not None else max(lo, int(round(longest / spacing_s)))
    return lo, hi


def _refuse_a_late_encoder(stream: KeyframeStream, smoother: WindowSmoother) -> None:
    """A stream whose start (``align_s``) had no encoder runs without one (its reported
    attitude is the IMU's at the first sample, the marginalised past holds the no-encoder
    gauge): an encoder appearing later, which the batch uses (base heading), is a clear error
    instead of a silently different answer."""
    log = stream.log
    if smoother.use_enc or not smoother.opts.use_encoder or not log.has_encoder:
        return
    assert log.t_encoder is not None
    raise NorthfinderError(
        f"the encoder starts at {float(log.t_encoder[0]):.1f} s, later than the start the "
        "sliding window decides encoder or not from: drop --window (the batch uses the "
        "encoder), trim the log to start with the encoder, or pass --no-encoder")


def smooth_window(source: ImuLog | Iterable[ImuLog], noise: ImuNoise,
                  opts: ModelOptions = ModelOptions(), *, window_s: float = 60.0,
                  update_s: float | None = None, align_s: float = 60.0,
                  lat_rad: float | None = None,
                  progress: bool = False, method: str = "fg-window",
                  margin_s: float = 1.0, prefetch: bool = False) -> WindowResult:
    """Fixed-lag smoothing with lag ``window_s`` [s], an update every ``update_s`` [s].

    Parameters
    ----------
    source : ImuLog or iterable of ImuLog
        The log, or its consecutive time slices (e.g. :func:`northfinder.graph.io.iter_log`):
        memory is then bounded by a slice plus the window, not by the log.
    noise : ImuNoise
        Noise densities and priors.
    opts : ModelOptions
        Model options (as the batch).
    window_s : float
        Smoother lag [s] (>= 2 keyframe intervals).
    update_s : float, optional
        Data added per update [s]; default 10 s at the start, then as much as has been added so
        far (10, 10, 20, 40, ... s), up to the lag: each update iterates the window (lag +
        update) to convergence, so a factor is linearised in ``(lag + update) / update`` updates
        (on a 900 s log, lag 60 s, measured: updates of 10 / 30 / 60 / 120 s took 3.2 / 1.9 /
        1.4 / 1.1 x the batch's time, all within 5e-4 sigma of its heading).
    align_s : float
        Data used for the coarse start [s] (only the beginning is known when streaming).
    lat_rad : float, optional
        Latitude [rad] (default: site metadata).
    margin_s : float
        Samples kept on both sides of the intervals being added [s], so that the angular
        acceleration there is computed as on the whole log.
    prefetch : bool
        Produce the source's next slices on a thread (:func:`graph.threads.prefetched`, two
        ahead) while the window works: for a log being read from a file (the CLI), whose
        reading and checking then run beside the estimation; peak memory grows by the
        producer's working set (a generator that simulates is better left off).
    """
    t_start = time.perf_counter()
    if not (math.isfinite(window_s) and window_s >= 2 * opts.keyframe_s):
        raise NorthfinderError(f"--window {window_s} s must be at least two keyframe intervals")
    sp = opts.keyframe_s
    stream = KeyframeStream(_chunks_of(source, opts, 10.0 if update_s is None else update_s,
                                       prefetch),
                            sp)
    first_log = stream.read_at_least(max(align_s, 4 * sp))
    t_read = time.perf_counter() - t_start
    if lat_rad is None:
        if "latitude_deg" not in first_log.site:
            raise NorthfinderError("the log has no site latitude: pass --lat DEG")
        lat_rad = first_log.latitude_rad
    tic = time.perf_counter()
    C0 = inertial_alignment(first_log.slice_time(0.0, max(align_s, 4 * sp)), lat_rad=lat_rad)
    t_coarse = time.perf_counter() - tic
    # encoder or not from the start (an encoder starting later is refused by
    # _refuse_a_late_encoder: the model's graph of a piece without encoder samples is the
    # no-encoder one, gauge included, so the window cannot switch to it)
    smoother = WindowSmoother(noise, opts, window_s, lat_rad, C0,
                              opts.use_encoder and first_log.has_encoder)
    smoother.timing["read"] += t_read
    smoother.timing["coarse"] += t_coarse
    t_origin = float(first_log.t[0])
    bar = _progress_bar(progress)
    try:
        with one_blas_thread():   # small matrices only: BLAS threads would spin, not help
            t_end, interrupted = _drive(stream, smoother, _update_steps(update_s, window_s, sp),
                                        margin_s, bar)
        smoother.settle()
    finally:
        if bar is not None:
            bar.close()
    series = smoother.series()
    if interrupted:   # the rows of the last completed update at most
        series = {k: v[:int(np.searchsorted(series["t_s"], t_end, "right"))]
                  for k, v in series.items()}
    duration = float(t_end - t_origin) if interrupted else float(stream.log.t[-1] - t_origin)
    estimate = smoother.estimate(Motion.of(first_log), t_start, method, duration_s=duration,
                                 samples=stream.off + stream.log.n)
    estimate = replace(estimate, series=series,
                       extra={**estimate.extra, "heading_wander": heading_wander(series)})
    if interrupted:
        estimate = replace(estimate, notes=estimate.notes + (
            f"interrupted: estimate from the first {duration:.1f} s of the log",),
            extra={**estimate.extra, "interrupted": True})
    return WindowResult(estimate, series)


__all__ = ["smooth_window", "WindowSmoother", "KeyframeStream", "WindowResult", "iter_chunks",
           "heading_wander", "DRIFT_KINDS"]
