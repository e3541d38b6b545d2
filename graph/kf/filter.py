"""Fine alignment: error-state Kalman filter with zero-velocity updates (PSINS ``alignvn``).

State (closed loop; the estimates are fed back after every update)::

    x = [phi_E phi_N phi_U, dv_E dv_N dv_U, eps_x eps_y eps_z, nabla_x nabla_y nabla_z,
         xi_E xi_N xi_U (, dp)]

with ``C_nb(computed) = (I - [phi]x) C_nb(true)``, residual gyro/accelerometer biases in body axes,
the error ``xi`` of the initial attitude (``C_nb(t0) = Exp(xi) C_nb0(initial)``, a constant state,
never fed back) and, in the augmented filter, the arm residual ``dp = p_true - p_hat``,
``p = [r1, r2, d_x, d_y]``.
Continuous error model on a stationary base::

    phi'  = -omega_ie_n x phi - C_nb eps
    dv'   =  f_n x phi - 2 omega_ie_n x dv + C_nb nabla + C_nb A(t) dp

discretised per KF interval with the pre-integrated maps of :mod:`.mechanisation` (exact to first
order while the table turns)::

    Phi[phi, phi] = I - [omega_ie_n]x T      Phi[phi, eps] = -C_nb M
    Phi[dv, phi]  = [C_nb U]x                Phi[dv, dv]   = I - 2 [omega_ie_n]x T
    Phi[dv, eps]  = -C_nb Q                  Phi[dv, nabla] = C_nb M      Phi[dv, dp] = C_nb N

Process noise ``N_g^2 T`` (angle), ``N_a^2 T`` (velocity), ``K^2 T`` (bias random walks);
measurement ``z = v_computed = dv + n`` (the table-axis point does not move).

``xi = phi(0)`` starts fully correlated with ``phi``; as the carry-back error (constant under the
error dynamics) it is refined by every update through that correlation, giving
``C_nb(t0) = Exp(xi_hat) C_nb0`` with covariance ``P[xi, xi]``. With an encoder the base
attitude ``C_nt = C_nb(t) Rz(theta(t))^T`` at the last epoch is reported instead.
"""
from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from northfinder.factors.attitude import Rz, euler_from_C, euler_jacobian
from northfinder.factors.blas import one_blas_thread
from northfinder.factors.earth import g_n as gravity_n
from northfinder.factors.earth import omega_ie_n as earth_rate_n
from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.so3 import log as log_batch
from northfinder.factors.units import DEG
from northfinder.graph import parameters as P
from northfinder.graph.kf.arms import ArmSpec, parse_arms
from northfinder.graph.kf.innovation import NisCheck, nis_check, nis_notes
from northfinder.graph.kf.passes import (
    ARM,
    DV,
    EPS,
    NAB,
    PHI,
    REC_DP,
    REC_EPS,
    REC_NAB,
    REC_XI,
    XI,
    Noise,
    PassOut,
    closed_loop_pass,
    open_loop_pass,
    rot,
    warm_kernels,
)
from northfinder.graph.kf.pipeline import Producer
from northfinder.graph.kf.stream import Chunk, IntervalStream
from northfinder.graph.results import Estimate
from northfinder.graph.threads import Background, requested_threads
from northfinder.graph.verdict import Motion, Verdict, hold_at_prior, judge


def _rot(phi: np.ndarray) -> np.ndarray:
    """``Exp(phi)`` (3, 3) of one rotation vector (3,) [rad], in numpy: the KF never imports
    GTSAM (its import costs a sizeable part of a KF run)."""
    return rot(*np.asarray(phi, dtype=float).tolist())


def _log_rot(R: np.ndarray) -> np.ndarray:
    """``Log`` (3,) [rad] of one rotation matrix (3, 3), GTSAM's formula in numpy."""
    return log_batch(np.asarray(R, dtype=float)[None])[0]


#: KF states of the parameter vector's constant blocks (graph.parameters); the attitude's state
#: is XI (the IMU at t0) or PHI (the base, with an encoder)
STATE_OF: tuple[tuple[slice, slice], ...] = ((P.GYRO_BIAS, EPS), (P.ACCEL_BIAS, NAB),
                                             (P.ARMS, ARM))


@dataclass(frozen=True)
class KfConfig:
    """Tuning of the KF baseline (SI units).

    Parameters
    ----------
    kf_rate_hz : float
        Rate of the zero-velocity updates [Hz] (> 0, at most the IMU rate).
    coarse_s : float
        Window of the inertial-frame coarse alignment [s] (> 0; clipped to the log).
    passes : int
        1: one filter pass from the coarse attitude; 2: a second pass linearised about the
        first pass's t0 attitude (same priors), which removes large-angle transients.
    tilt_sigma_rad, heading_sigma_rad : float
        Prior 1-sigma of the initial tilt and heading error [rad].
    zupt_sigma_mps : float or None
        1-sigma of the zero-velocity measurement [m/s]; None: ``0.1 N_a sqrt(T_kf)``.
    arm_prior_sigma_m : float
        Prior 1-sigma of each arm parameter in the augmented filter when none is given [m].
    domega_window_s : float
        Window of the zero-phase gyro derivative [s].
    series_dt_s : float or None
        Spacing of the convergence series [s]; None: ``max(1 s, duration / 1000)``.
    """

    kf_rate_hz: float = 10.0
    coarse_s: float = 120.0
    passes: int = 2
    tilt_sigma_rad: float = 1.0 * DEG
    heading_sigma_rad: float = 10.0 * DEG
    zupt_sigma_mps: float | None = None
    arm_prior_sigma_m: float = 0.05
    domega_window_s: float = 0.05
    series_dt_s: float | None = None

    def __post_init__(self) -> None:
        pos = {"kf_rate_hz": self.kf_rate_hz, "coarse_s": self.coarse_s,
               "tilt_sigma_rad": self.tilt_sigma_rad, "heading_sigma_rad": self.heading_sigma_rad,
               "arm_prior_sigma_m": self.arm_prior_sigma_m,
               "domega_window_s": self.domega_window_s}
        if self.zupt_sigma_mps is not None:
            pos["zupt_sigma_mps"] = self.zupt_sigma_mps
        if self.series_dt_s is not None:
            pos["series_dt_s"] = self.series_dt_s
        for k, v in pos.items():
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{k} must be a finite number > 0, got {v!r}")
        if self.passes not in (1, 2):
            raise ValueError(f"passes must be 1 or 2, got {self.passes!r}")


def _euler_cov(C: np.ndarray, P_phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Euler angles (heading, pitch, roll) [rad] of ``C`` and their covariance (3, 3) under a
    left perturbation ``Exp(phi) C`` with ``Cov(phi) = P_phi``."""
    J = euler_jacobian(C, left=True)
    return np.array(euler_from_C(C)), J @ P_phi @ J.T


def _check_piece(log: ImuLog) -> None:
    """ValueError (one line) for a log piece the KF cannot use."""
    if not (np.all(np.isfinite(log.omega_ib_b)) and np.all(np.isfinite(log.f_ib_b))
            and np.all(np.isfinite(log.t))):
        raise ValueError("log contains non-finite IMU samples")
    if np.any(np.diff(log.t) <= 0):
        raise ValueError("IMU stamps are not strictly increasing")
    if log.t_encoder is not None and log.theta_encoder is not None and not (
            np.all(np.isfinite(log.t_encoder)) and np.all(np.isfinite(log.theta_encoder))):
        raise ValueError("encoder channel contains non-finite samples")


def _samples_per_interval(first: ImuLog, cfg: KfConfig) -> int:
    """ValueError (one line) for a log the KF cannot use; the IMU samples per KF interval
    (the rate from the first piece)."""
    if first.n < 3:
        raise ValueError(f"log has {first.n} IMU samples; the KF needs many more")
    rate = first.rate_hz
    if cfg.kf_rate_hz > rate * 1.0001:
        raise ValueError(f"KF rate {cfg.kf_rate_hz:g} Hz exceeds the IMU rate {rate:.6g} Hz")
    return max(1, int(round(rate / cfg.kf_rate_hz)))


def _checked(pieces: Iterable[ImuLog]) -> Iterator[ImuLog]:
    """The non-empty pieces, each checked (:func:`_check_piece`), and stamps increasing across
    them."""
    t_last = -math.inf
    for piece in pieces:
        if not piece.n:
            continue
        _check_piece(piece)
        if piece.t[0] <= t_last:
            raise ValueError("IMU stamps are not strictly increasing")
        t_last = float(piece.t[-1])
        yield piece


def _latitude_rad(log: ImuLog, latitude_deg: float | None) -> float:
    """Latitude [rad] from the argument or the log's site metadata."""
    if latitude_deg is None:
        if "latitude_deg" not in log.site:
            raise ValueError("log has no site latitude; give it (--lat DEG)")
        latitude_deg = float(log.site["latitude_deg"])
    return float(latitude_deg) * DEG


@dataclass(frozen=True)
class _Model:
    """Prior, process and measurement noise of the filter."""

    P0: np.ndarray        #: prior covariance (n, n)
    Qc: np.ndarray        #: continuous process noise (n, n)
    R: np.ndarray         #: zero-velocity measurement covariance (3, 3)
    arm_prior: np.ndarray  #: prior 1-sigma of the arms [m], shape (4,)


def _model(noise: ImuNoise, spec: ArmSpec, cfg: KfConfig, augment: bool, T_kf: float) -> _Model:
    """The filter's noise model (PSINS alignvn tuning, see the module docstring)."""
    n = 19 if augment else 15
    p0 = np.zeros(n)
    p0[PHI] = [cfg.tilt_sigma_rad, cfg.tilt_sigma_rad, cfg.heading_sigma_rad]
    zupt = cfg.zupt_sigma_mps or 0.1 * noise.accelerometer_noise_density * math.sqrt(T_kf)
    p0[DV] = zupt
    g_sigma, a_sigma = noise.bias_prior_sigmas()    # turn-on spread (+) bias instability
    p0[EPS] = max(g_sigma, 1e-12)
    p0[NAB] = max(a_sigma, 1e-12)
    arm_prior = np.where(spec.sigma_m > 0, spec.sigma_m, cfg.arm_prior_sigma_m)
    if augment:
        p0[ARM] = arm_prior
    P0 = np.diag(p0**2)
    P0[XI, XI] = P0[PHI, PHI]
    P0[XI, PHI] = P0[PHI, PHI]
    P0[PHI, XI] = P0[PHI, PHI]
    Qc = np.zeros((n, n))
    Qc[PHI, PHI] = np.eye(3) * noise.gyroscope_noise_density**2
    Qc[DV, DV] = np.eye(3) * noise.accelerometer_noise_density**2
    Qc[EPS, EPS] = np.eye(3) * noise.gyroscope_random_walk**2
    Qc[NAB, NAB] = np.eye(3) * noise.accelerometer_random_walk**2
    return _Model(P0, Qc, np.eye(3) * zupt**2, arm_prior)


#: record interval: never (a pass records its last interval only)
NEVER = 2**62


def _final_pass(first: PassOut, chunks: Iterable[Chunk], C_coarse: np.ndarray,
                w_ie: np.ndarray, g: np.ndarray, m: _Model, cfg: KfConfig,
                rec_every: int, compiled: bool) -> tuple[PassOut, np.ndarray]:
    """The reported pass over ``chunks`` (the log again) after the closed-loop ``first`` from the
    coarse attitude; (that pass, its t0 attitude ``C0``). ``compiled``: :mod:`.kernels`."""
    nz = Noise(m.Qc, m.R)
    if cfg.passes == 1:
        return closed_loop_pass(chunks, C_coarse, m.P0, nz, w_ie, g, rec_every,
                                compiled), C_coarse
    # pass 2 is the KF linearised about pass 1's trajectory (open loop, same priors): its
    # early wander is never fed back, so second-order terms stay at the nominal's errors
    C0 = _rot(first.xi) @ C_coarse
    n = m.P0.shape[0]
    x0 = np.zeros(n)
    x0[PHI] = x0[XI] = _log_rot(C_coarse @ C0.T)
    x0[EPS] = -first.eps
    x0[NAB] = -first.nab
    if n > 15:
        x0[ARM] = -first.dp
    out = open_loop_pass(chunks, C0, m.P0, nz, w_ie, g, rec_every,
                         nominal=(first.eps, first.nab, first.dp), x0=x0, compiled=compiled)
    return out, C0


class _Attitude:
    """The reported attitude at a recorded epoch: the base (encoder) or the IMU at t0."""

    def __init__(self, theta: np.ndarray | None, C0: np.ndarray):
        """``theta``: the table angle [rad] at each recorded epoch (None: no encoder)."""
        self.use_enc = theta is not None
        self.theta, self.C0 = theta, C0

    def state(self) -> slice:
        """The KF state of the reported attitude's error."""
        return PHI if self.use_enc else XI

    def at(self, i: int, C_t: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """``C`` (3, 3) reported at recorded epoch ``i`` (left perturbation ``Exp(phi) C``)."""
        if self.theta is not None:
            return C_t @ Rz(float(self.theta[i])).T
        return _rot(xi) @ self.C0


def _series(out: PassOut, att: _Attitude, spec: ArmSpec, augment: bool) -> dict[str, list]:
    """Convergence series (one row per recorded epoch) with the JSON's key names."""
    keys = ["t_s", "heading_deg", "heading_sigma_deg", "pitch_deg", "pitch_sigma_deg",
            "roll_deg", "roll_sigma_deg", "accel_bias_mps2", "accel_bias_sigma_mps2",
            "gyro_bias_radps", "gyro_bias_sigma_radps"]
    if augment:
        keys += ["r1_m", "r1_sigma_m", "r2_m", "r2_sigma_m", "outer_arm_m", "outer_arm_sigma_m"]
    series: dict[str, list[Any]] = {k: [] for k in keys}
    r1, r2 = P.index("r1") - P.ARMS.start, P.index("r2") - P.ARMS.start
    outer = slice(P.index("outer_arm_x") - P.ARMS.start, P.index("outer_arm_y") - P.ARMS.start + 1)
    for i, (t_s, C_t, P_t, xr) in enumerate(zip(out.rec_t, out.rec_C, out.rec_P, out.rec_x,
                                                strict=True)):
        if att.theta is not None and not np.isfinite(att.theta[i]):
            continue    # no encoder reading there (it started late, or a gap)
        e, Pe = _euler_cov(att.at(i, C_t, xr[REC_XI]), P_t[att.state(), att.state()])
        se = np.degrees(np.sqrt(np.clip(np.diag(Pe), 0.0, None)))
        sd = np.sqrt(np.diag(P_t))
        row: dict[str, Any] = {
            "t_s": t_s, "heading_deg": math.degrees(e[0]),
            "heading_sigma_deg": se[0], "pitch_deg": math.degrees(e[1]),
            "pitch_sigma_deg": se[1], "roll_deg": math.degrees(e[2]), "roll_sigma_deg": se[2],
            "accel_bias_mps2": xr[REC_NAB].tolist(), "accel_bias_sigma_mps2": sd[NAB].tolist(),
            "gyro_bias_radps": xr[REC_EPS].tolist(), "gyro_bias_sigma_radps": sd[EPS].tolist()}
        if augment:
            pa, sa = spec.p_m + xr[REC_DP], sd[ARM]
            row.update({"r1_m": float(pa[r1]), "r1_sigma_m": float(sa[r1]),
                        "r2_m": float(pa[r2]), "r2_sigma_m": float(sa[r2]),
                        "outer_arm_m": pa[outer].tolist(), "outer_arm_sigma_m": sa[outer].tolist()})
        for k in keys:
            series[k].append(float(row[k]) if np.isscalar(row[k]) else row[k])
    return series


def _psd(A: np.ndarray) -> np.ndarray:
    """Nearest positive semi-definite matrix of a symmetric ``A`` (negative eigenvalues to 0)."""
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    return (V * np.clip(w, 0.0, None)) @ V.T


def _embed(A: np.ndarray, blocks: list[tuple[slice, slice]]) -> np.ndarray:
    """The KF-state matrix ``A`` on ``blocks`` ((parameter slice, state slice) pairs) as a
    (14, 14) matrix in the parameter vector's order, zero elsewhere."""
    mine = np.concatenate([np.arange(P.N_PARAMS)[a] for a, _ in blocks])
    kf = np.concatenate([np.arange(A.shape[0])[s] for _, s in blocks])
    out = np.zeros((P.N_PARAMS, P.N_PARAMS))
    out[np.ix_(mine, mine)] = A[np.ix_(kf, kf)]
    return out


def _verdict(out: PassOut, m: _Model, J: np.ndarray, augment: bool, prior_sigma: np.ndarray,
             motion: Motion) -> Verdict:
    """graph.verdict's rule on the information the updates added, ``inv(P_post) - inv(P0)``, on
    the CONSTANT states: the t0 attitude error ``xi`` (the same left perturbation as the base's
    attitude, whose ``phi`` also carries the process noise), the biases and the arms."""
    blocks = [(P.ATTITUDE, XI), *(b for b in STATE_OF if augment or b[1] != ARM)]
    mine = np.concatenate([np.arange(P.N_PARAMS)[a] for a, _ in blocks])
    kf = np.concatenate([np.arange(out.P_end.shape[0])[s] for _, s in blocks])
    estimated = np.zeros(P.N_PARAMS, bool)
    estimated[mine] = True
    info_post = np.zeros((P.N_PARAMS, P.N_PARAMS))
    info_prior = np.zeros((P.N_PARAMS, P.N_PARAMS))
    info_post[np.ix_(mine, mine)] = np.linalg.inv(out.P_end[np.ix_(kf, kf)])
    info_prior[np.ix_(mine, mine)] = np.linalg.inv(m.P0[np.ix_(kf, kf)])
    post_cov = P.reported_covariance(J, _embed(out.P_end, blocks))
    return judge(_psd(info_post - info_prior), info_prior, J, prior_sigma,
                 np.sqrt(np.clip(np.diag(post_cov), 0.0, None)), motion, estimated)


def _parameters(out: PassOut, m: _Model, att: _Attitude, spec: ArmSpec, augment: bool,
                motion: Motion) -> tuple[np.ndarray, np.ndarray, Verdict]:
    """Parameter vector (14,), its covariance (14, 14) (the reported attitude's state: ``phi``
    with an encoder, else ``xi``) and the verdict (:func:`_verdict`), from the last pass."""
    C = att.at(-1, out.C_end, out.xi)
    J = euler_jacobian(C, left=True)
    x = np.zeros(P.N_PARAMS)
    x[P.ATTITUDE] = euler_from_C(C)
    x[P.GYRO_BIAS], x[P.ACCEL_BIAS] = out.eps, out.nab
    x[P.ARMS] = spec.p_m + (out.dp if augment else 0.0)
    x[P.GYRO_Z_SCALE] = spec.gyro_z_scale
    blocks = [(P.ATTITUDE, att.state()), *(b for b in STATE_OF if augment or b[1] != ARM)]
    cov = P.reported_covariance(J, _embed(out.P_end, blocks))
    prior_sigma = np.zeros(P.N_PARAMS)
    prior_sigma[P.GYRO_BIAS] = np.sqrt(np.diag(m.P0[EPS, EPS]))
    prior_sigma[P.ACCEL_BIAS] = np.sqrt(np.diag(m.P0[NAB, NAB]))
    if augment:
        prior_sigma[P.ARMS] = m.arm_prior
    verdict = _verdict(out, m, J, augment, prior_sigma, motion)
    prior_mean = x.copy()
    prior_mean[P.GYRO_BIAS] = prior_mean[P.ACCEL_BIAS] = 0.0
    prior_mean[P.ARMS] = spec.p_m
    x, cov = hold_at_prior(x, cov, verdict, prior_mean, prior_sigma)
    return x, cov, verdict


#: heading 1-sigma above which the error-state model (first order in the attitude error, about
#: a coarse alignment that short logs leave far off) no longer describes the estimate
MAX_HEADING_SIGMA_RAD = 1.0 * DEG


def _notes(method: str, spec: ArmSpec, held: list[str], heading_sigma_rad: float,
           gaps: int, nis: NisCheck) -> tuple[str, ...]:
    """Remarks on the arms, the scale factor, what is held at the prior, a heading too
    uncertain for the linearised filter, IMU gaps and innovations that do not fit the model
    (:mod:`.innovation`)."""
    notes: list[str] = nis_notes(nis)
    if gaps:
        notes.append(f"the log has {gaps} IMU gap(s) the filter crossed without data: the "
                     "estimate and its sigma are not to be trusted")
    if not heading_sigma_rad <= MAX_HEADING_SIGMA_RAD:
        notes.append(f"heading sigma {math.degrees(heading_sigma_rad):.2g} deg is beyond the "
                     "filter's small-angle error model (the log is too short for a fine "
                     "alignment): the estimate and its sigma are not to be trusted")
    if method == "kf-none":
        notes.append("accelerometer arms ignored: under varying table rate their r w^2 term "
                     "biases the accelerometer-bias and heading estimates by an amount the "
                     "sigmas do not include (tens of degrees on short logs), so they are not to "
                     "be trusted there; use --augment or --arms")
    elif method == "kf-comp":
        notes.append(f"accelerometers compensated with given arms ({spec.source}), "
                     "not estimated")
    if spec.gyro_z_scale != 0.0:
        notes.append("z-gyro divided by (1 + gyro_z_scale) from the calibration")
    if held:
        notes.append(f"{', '.join(held)} held at the prior (the data did not pin them)")
    return tuple(notes)


def run_kf(source: ImuLog | Iterable[ImuLog], noise: ImuNoise, arms: Any = "none",
           augment: bool = False,
           kf_rate_hz: float = 10.0, *, latitude_deg: float | None = None,
           config: KfConfig | None = None,
           reread: Callable[[], Iterable[ImuLog]] | None = None) -> Estimate:
    """Coarse + fine alignment of a turntable log with the KF baseline.

    Parameters
    ----------
    source : ImuLog or iterable of ImuLog
        The log (interval-mean or instantaneous samples, optional encoder), or its consecutive
        time slices (e.g. ``graph.io.iter_checked_log``), read once: memory then grows with the
        number of KF intervals only (:mod:`.stream`: their integrals are kept for the second
        pass), not with the IMU samples.
    noise : ImuNoise
        IMU noise model: densities for the process noise, ``bias_prior_sigmas()`` (turn-on
        spread and bias instability) for the bias priors.
    arms : 'none', ArmCalibration, tuple or ArmSpec
        Arms to compensate (paper eq. 20 + tangential term): a calibration, ``(r1, r2)`` or
        ``(r1, r2, d_x, d_y)`` [m]. With ``augment`` they are the prior mean.
    augment : bool
        Carry ``r1, r2, d_x, d_y`` as filter states.
    kf_rate_hz : float
        Zero-velocity update rate [Hz].
    latitude_deg : float, optional
        Site latitude [deg]; default ``log.site['latitude_deg']``.
    config : KfConfig, optional
        Further tuning; its ``kf_rate_hz`` is overridden by the argument.
    reread : callable, optional
        Returns the same log's pieces again. The interval integrals (~300 B per KF interval)
        are kept for both passes while they fit :data:`KEEP_BUDGET_MB`; beyond it a log with
        ``reread`` is read again for each pass, so memory does not grow with the log (same
        answer to 1e-12). With ``NORTHFINDER_THREADS`` >= 2 the first read overlaps pass 1
        (:mod:`.pipeline`). Logs of :data:`COMPILED_MIN_INTERVALS` intervals or more run
        compiled (:mod:`.kernels`), equal to the numpy passes to round-off.

    Returns
    -------
    Estimate
        The estimators' common result; the convergence ``series`` is set. Arms (without
        ``augment``) and the z-gyro scale are the given values, sigma 0, not observable.
        ``extra["timing_s"]``: wall time [s] of ``read``, ``integrate``, ``pass1``, ``pass2``,
        ``results`` and ``total``; ``extra["kf_reads"]``: how often the log was read (1 or 3).
    """
    with one_blas_thread():
        return _run(source, noise, parse_arms(arms), augment, kf_rate_hz, latitude_deg,
                    config or KfConfig(), reread)


#: the interval integrals of a log are kept (one read) while they take at most this [MB]
KEEP_BUDGET_MB = 128.0


class _Clock:
    """Wall time per stage [s]; ``read`` and ``chunks`` accumulate inside the generators."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.read = self.chunks = 0.0

    def timed(self, it: Iterable[Any], attr: str) -> Iterator[Any]:
        """``it`` with the time spent producing its items added to ``self.<attr>``."""
        src = iter(it)
        while True:
            t = time.perf_counter()
            item = next(src, _END)
            setattr(self, attr, getattr(self, attr) + time.perf_counter() - t)
            if item is _END:
                return
            yield item


_END = object()


def _kept_bytes(c: Chunk) -> int:
    """Memory [B] one kept chunk takes."""
    ii = c.ii
    arrays = (ii.k_start, ii.k_end, ii.T, ii.U, ii.W, ii.M, ii.Q, ii.C_end, c.t_end)
    return sum(a.nbytes for a in arrays) + (ii.N.nbytes if ii.N is not None else 0)


#: KF intervals from which the passes run compiled (:mod:`.kernels`): below, numba's import
#: and first load cost more than the numpy recursion
COMPILED_MIN_INTERVALS = 9000


class _Keeper:
    """The first read's chunks (of stream ``s``) while they fit :data:`KEEP_BUDGET_MB` (beyond
    it, when the log can be read again, none); past :data:`COMPILED_MIN_INTERVALS` the
    kernels load on a daemon thread (``warm``)."""

    def __init__(self, can_reread: bool, s: IntervalStream, n_states: int) -> None:
        self.can_reread, self.s, self.n_states = can_reread, s, n_states
        self.kept: list[Chunk] | None = []
        self.size = 0
        self.warm: Background | None = None

    def take(self, chunks: Iterable[Chunk]) -> Iterator[Chunk | None]:
        """Consume ``chunks``: each kept one, then one ``None`` when they stop being kept."""
        for c in chunks:
            if self.warm is None and self.s.intervals >= COMPILED_MIN_INTERVALS:
                self.warm = Background(warm_kernels, self.n_states)
            if self.kept is None:
                continue
            self.kept.append(c)
            self.size += _kept_bytes(c)
            if self.can_reread and self.size > KEEP_BUDGET_MB * 1e6:
                self.kept = None        # too long to keep: read the log again for each pass
                self.s.theta_every = None
                yield None
            else:
                yield c


def _first_read(chunks: Iterable[Chunk], keeper: _Keeper) -> None:
    """Consume the first read on this thread (``keeper.kept``: its chunks, or None once they
    exceed the budget)."""
    for _ in keeper.take(chunks):
        pass


def _overlapped_pass(chunks: Iterable[Chunk], keeper: _Keeper, s1: IntervalStream,
                     model: Callable[[float], _Model], w_ie: np.ndarray, g: np.ndarray
                     ) -> tuple[PassOut | None, _Model | None]:
    """The first read on a producer thread (:mod:`.pipeline`) and :func:`_pass_on` on its
    chunks; returns once the read has ended, raising its exception as the sequential read
    would."""
    prod = Producer(keeper.take(chunks))
    try:
        out = _pass_on(prod.chunks(), s1, model, w_ie, g)
        prod.finish()                   # the read's exception, if any, before anything else
    finally:
        prod.close()
    return out


def _pass_on(chunks: Iterator[Chunk], s1: IntervalStream, model: Callable[[float], _Model],
             w_ie: np.ndarray, g: np.ndarray) -> tuple[PassOut | None, _Model | None]:
    """The closed-loop pass on ``chunks`` as they come and its model (from the first chunk's
    median interval), or (None, None) when it cannot stand for the sequential one (no chunk,
    :class:`.pipeline.Abandoned`, any failure: the sequential run raises it again)."""
    try:
        head = next(chunks, None)
        if head is None or s1.C_coarse is None:
            return None, None
        m1 = model(float(np.median(head.ii.T)))
        return closed_loop_pass(itertools.chain([head], chunks), s1.C_coarse, m1.P0,
                                Noise(m1.Qc, m1.R), w_ie, g, NEVER, compiled=False), m1
    except Exception:               # see the docstring
        return None, None


def _overlap() -> bool:
    """Run the first read on a producer thread (:mod:`.pipeline`) only when
    ``NORTHFINDER_THREADS`` asks for 2 or more: the read and the pass share the GIL, so the
    overlap pays only with a CPU to spare."""
    return (requested_threads() or 1) > 1


#: relative difference up to which the overlapped pass's model (from the first chunk's median
#: interval) stands for the whole log's; beyond it the pass is run again
MODEL_RTOL = 1e-9


def _same_model(a: _Model | None, b: _Model) -> bool:
    """The two models are the same numbers to :data:`MODEL_RTOL`."""
    return a is not None and all(np.allclose(x, y, rtol=MODEL_RTOL, atol=0.0) for x, y in
                                 ((a.P0, b.P0), (a.Qc, b.Qc), (a.R, b.R)))


def _run(source: ImuLog | Iterable[ImuLog], noise: ImuNoise, spec: ArmSpec, augment: bool,
         kf_rate_hz: float, latitude_deg: float | None, cfg: KfConfig,
         reread: Callable[[], Iterable[ImuLog]] | None) -> Estimate:
    """:func:`run_kf` with the arms parsed."""
    clock = _Clock()
    if kf_rate_hz != cfg.kf_rate_hz:
        cfg = KfConfig(**{**cfg.__dict__, "kf_rate_hz": float(kf_rate_hz)})
    pieces = clock.timed([source] if isinstance(source, ImuLog) else source, "read")
    first = next((p for p in pieces if p.n), None)
    if first is None:
        raise ValueError("log has no IMU samples")
    step = _samples_per_interval(first, cfg)
    lat = _latitude_rad(first, latitude_deg)
    w_ie, g = earth_rate_n(lat), gravity_n(lat, first.height_m)

    def stream(theta_every: int | None) -> IntervalStream:
        return IntervalStream(spec, augment, step, cfg.coarse_s, cfg.domega_window_s,
                              first.rate_hz, w_ie, g, first.has_encoder, theta_every)

    def read_again(s: IntervalStream) -> Iterator[Chunk]:
        assert reread is not None
        return clock.timed(s.chunks(_checked(clock.timed(reread(), "read"))), "chunks")

    def model(T_kf: float) -> _Model:
        return _model(noise, spec, cfg, augment, T_kf)

    timing: dict[str, float] = {}
    lap = [time.perf_counter(), clock.chunks]

    def stage(name: str) -> None:      # wall since the last stage, less the reading in it
        now = time.perf_counter()
        timing[name] = now - lap[0] - (clock.chunks - lap[1])
        lap[:] = [now, clock.chunks]

    s1 = s2 = stream(1)
    keeper = _Keeper(reread is not None, s1, 19 if augment else 15)
    chunks1 = clock.timed(s1.chunks(_checked(itertools.chain([first], pieces))), "chunks")
    if _overlap():
        first_pass, m1 = _overlapped_pass(chunks1, keeper, s1, model, w_ie, g)
    else:
        first_pass, m1 = None, None
        _first_read(chunks1, keeper)
    kept = keeper.kept
    assert s1.C_coarse is not None
    if s1.enc is not None and not np.isfinite(s1.theta_at(np.array([s1.last_j]))[0]):
        raise ValueError(f"the encoder stopped before the log's end ({s1.last_t:.1f} s): "
                         "the base heading needs it there; run with --no-encoder")
    T_kf = s1.kf_interval_s()
    m = model(T_kf)
    series_dt = cfg.series_dt_s or max(1.0, s1.last_t / 1000.0)
    rec_every = max(1, int(round(series_dt / T_kf)))
    compiled = s1.intervals >= COMPILED_MIN_INTERVALS
    if compiled:
        if keeper.warm is not None:
            keeper.warm.result()
        first_pass = None           # the overlapped pass (numpy) stands only for a numpy run
    if first_pass is None or kept is None or not _same_model(m1, m):
        first_pass = closed_loop_pass(kept if kept is not None else read_again(stream(None)),
                                      s1.C_coarse, m.P0, Noise(m.Qc, m.R), w_ie, g, NEVER,
                                      compiled)
    stage("pass1")
    if kept is None:
        s2 = stream(rec_every)
    out, C0 = _final_pass(first_pass, kept if kept is not None else read_again(s2),
                          s1.C_coarse, w_ie, g, m, cfg, rec_every, compiled)
    stage("pass2")
    if not (first_pass.intervals == out.intervals == s1.intervals
            and first_pass.samples == out.samples):
        raise ValueError("the log changed between its reads")
    est = _estimate(out, C0, s1, s2, m, spec, augment, clock.t0)
    stage("results")
    timing.update(read=clock.read, integrate=clock.chunks - clock.read,
                  total=time.perf_counter() - clock.t0)
    est.extra["timing_s"] = {k: float(timing[k]) for k in
                             ("read", "integrate", "pass1", "pass2", "results", "total")}
    est.extra["kf_reads"] = 1 if kept is not None else 3
    return est


def _estimate(out: PassOut, C0: np.ndarray, s1: IntervalStream, s2: IntervalStream, m: _Model,
              spec: ArmSpec, augment: bool, t0: float) -> Estimate:
    """The Estimate of the reported pass ``out`` (t0 attitude ``C0``)."""
    att = _Attitude(s2.theta_at(np.array(out.rec_j)) if s2.enc is not None else None, C0)
    x, cov, verdict = _parameters(out, m, att, spec, augment, s1.motion.motion())
    method = "kf-aug" if augment else ("kf-none" if spec.is_zero else "kf-comp")
    held = [n for n in verdict.reasons if P.BY_NAME[n].group != "attitude"
            and np.isfinite(verdict.data_sigma[P.index(n)])]   # estimated, not observable
    nis = nis_check(out.nis, s1.last_t)
    est = Estimate(
        x, np.sqrt(np.clip(np.diag(cov), 0.0, None)), cov, verdict.observable, method, s1.last_t,
        out.samples, time.perf_counter() - t0,
        heading_of="base" if att.use_enc else "imu_t0",
        notes=_notes(method, spec, held, float(np.sqrt(max(cov[0, 0], 0.0))), s1.gaps, nis),
        at_prior=verdict.reasons, series=_series(out, att, spec, augment))
    est.extra["nis"] = nis.to_json()
    return est


__all__ = ["KfConfig", "run_kf"]
