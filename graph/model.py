"""The north-finder factor graph of a whole log (or a window of it)::

    min  sum_k |e_rot,k|^2 + |e_acc,k|^2 + |e_enc,k|^2 + priors

over keyframe attitudes ``C_nb(t_k)``, the base attitude ``C_nt`` (with an encoder), gyro bias,
z-gyro scale factor, accelerometer bias and the arms ``[r1, r2, d_x, d_y]``. Builds the factors
from preintegrated blocks (in chunks, so memory stays bounded) at a linearisation point of the
gyro bias, scale factor and attitudes.

``ModelOptions(instrument_model="extended")`` (the default) adds what single-axis rotation can
observe of a real installation; ``instrument_model="basic"`` leaves it out (the IMU z axis is the
table axis, the gyros perfect but for bias and z scale). The extended terms are the mount
tilt of the case on the rotor in the encoder / axis factors (factors.mount), and the x/y gyros'
z-rate sensitivity and the z-scale asymmetry as first-order preintegration terms, and, with an
encoder, its harmonics and latency in the encoder factors, each with a prior (graph.parameters'
extended table; without an encoder the encoder terms have their prior only).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from northfinder.factors import so3
from northfinder.factors.accel_factor import N_Z, ArmGeometry, compress_blocks
from northfinder.factors.base_motion import BaseMotion
from northfinder.factors.blas import one_blas_thread
from northfinder.factors.earth import g_n, omega_ie_n
from northfinder.factors.encoder_factor import encoder_sigmas
from northfinder.factors.imu_log import MAX_BRIDGE_SAMPLES, ImuLog, gap_steps
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.lever_shift import BASIC_PARAMS, COLS_PER_PARAM, EXTENDED_PARAMS
from northfinder.factors.preintegration import (
    BlockIndex,
    preintegrate,
    smoothed_angular_acceleration,
)
from northfinder.factors.units import ARCMIN, ARCSEC, MS, PPM
from northfinder.graph import keys as K
from northfinder.graph import parameters as P
from northfinder.graph.factor_rows import (
    AccelRows,
    AxisRows,
    BiasWalkRows,
    EncoderRows,
    FactorStack,
    GaugeRows,
    PriorRows,
    RotationRows,
    TiltRows,
    huber_threshold,
)
from northfinder.graph.threads import chunk_workers, map_ordered
from northfinder.graph.verdict import Motion

if TYPE_CHECKING:   # graph.calibration runs the batch, which builds this module's graph
    from northfinder.graph.calibration import ArmCalibration

CHUNK_BLOCKS = 128  #: keyframe intervals preintegrated / compressed per numpy batch
MIN_CHUNK_BLOCKS = 16  #: smallest chunk a short range is split into for the threads
EDGE_SAMPLES = 3    #: accelerometer samples left out at each end of the log
#: variance added to a calibration covariance on [r1, r2, d_x, d_y, s_z] [m^2, 1] so that an
#: entry calibrated to zero variance stays invertible
CALIB_REGULARISATION = np.array([1e-16] * 4 + [1e-18])
#: instrument models ModelOptions accepts
INSTRUMENT_MODELS: tuple[str, ...] = ("basic", "extended")


@dataclass(frozen=True)
class ModelOptions:
    """What the graph estimates and how.

    Parameters
    ----------
    keyframe_s : float
        Keyframe spacing [s] (0.2-10).
    use_encoder : bool
        Use the encoder channel when the log has one.
    encoder_noise_rad, encoder_resolution_rad : float
        Encoder model [rad].
    tilt_sigma_rad : float
        How far the IMU z axis may leave the table axis per keyframe (axis wobble, mounting
        flex) [rad]; small on a rigid table. It is what makes a stationary single-axis base
        separate heading from the horizontal gyro biases.
    arm_prior_sigma_m : float
        Prior 1-sigma of each arm parameter about 0 [m] (weak).
    geometry : ArmGeometry
        Proof-mass coordinates held fixed.
    calib : ArmCalibration or None
        Calibrated arms and scale factor used as a prior (``--calib``).
    robust_k : float or None
        Huber loss on the accelerometer blocks and encoder readings, with its threshold at
        ``robust_k * sqrt(dim)`` on the whitened residual norm (a block's norm is about
        ``sqrt(dim)`` when the data fit): shocks on the base lose their weight. None: Gaussian.
    alpha_cutoff_hz : float or None
        Low-pass cutoff of the gyro-derived angular acceleration [Hz]; above any real angular
        vibration of the table. None: unfiltered.
    bias_segment_s : float or None
        None: constant biases. Else one gyro and one accelerometer bias per segment of this
        length [s], tied by random-walk factors ``b_j+1 - b_j ~ N(0, K^2 T + 2 (0.664 B)^2)``
        with the IMU's bias random-walk densities ``K`` and bias instabilities ``B``
        (``ImuNoise.bias_segment_sigmas``; built-in ``BetweenFactorVector``).
    instrument_model : str
        ``extended`` (default: what a real installation needs, the basic model's terms and mount
        tilt, x/y gyro z-sensitivity, z-scale asymmetry, encoder
        harmonics and latency) or ``basic`` (the IMU z axis is the table axis; gyros perfect
        but for bias and z scale).
    mount_tilt_sigma_rad : float
        Extended model: prior 1-sigma of each mount tilt component about 0 [rad].
    gyro_z_sensitivity_sigma_rad : float
        Extended model: prior 1-sigma of each x/y gyro z-sensitivity about 0 [rad].
    gyro_z_asymmetry_sigma : float
        Extended model: prior 1-sigma of the z-scale asymmetry about 0 [ratio].
    encoder_harmonic_sigma_rad : float
        Extended model: prior 1-sigma of each encoder harmonic coefficient about 0 [rad].
    encoder_latency_sigma_s : float
        Extended model: prior 1-sigma of the encoder latency about 0 [s].
    model_choice : str or None
        Why ``instrument_model`` was chosen for this log when the caller let the data choose
        (:func:`instrument_model_for`), reported with the result; None: asked for by name.
    tilt_choice : str or None
        Why ``tilt_sigma_rad`` was chosen from the log's motion (graph.inputs.model_options),
        reported with the result; None: given by the user or the default.
    base_motion : BaseMotion or None
        The base's tilt as a slowly varying spline (factors.base_motion; its random-walk
        density from the IMU noise file's ``base_tilt_random_walk`` when it has one); None (the
        default): a fixed base.
    """

    keyframe_s: float = 1.0
    use_encoder: bool = True
    encoder_noise_rad: float = 1.0 * ARCSEC
    encoder_resolution_rad: float = 1.0 * ARCSEC
    tilt_sigma_rad: float = 0.01 * ARCSEC
    arm_prior_sigma_m: float = 0.1
    geometry: ArmGeometry = field(default_factory=ArmGeometry)
    calib: ArmCalibration | None = None
    robust_k: float | None = None
    alpha_cutoff_hz: float | None = 10.0
    bias_segment_s: float | None = None
    instrument_model: str = "extended"
    mount_tilt_sigma_rad: float = 5.0 * ARCMIN
    gyro_z_sensitivity_sigma_rad: float = 60.0 * ARCSEC
    gyro_z_asymmetry_sigma: float = 100.0 * PPM
    encoder_harmonic_sigma_rad: float = 30.0 * ARCSEC
    encoder_latency_sigma_s: float = 5.0 * MS
    model_choice: str | None = None
    base_motion: BaseMotion | None = None
    tilt_choice: str | None = None

    @property
    def extended(self) -> bool:
        """True with the extended instrument model."""
        return self.instrument_model == "extended"

    def __post_init__(self) -> None:
        if self.instrument_model not in INSTRUMENT_MODELS:
            raise ValueError(f"instrument_model must be one of {', '.join(INSTRUMENT_MODELS)}, "
                             f"got {self.instrument_model!r}")
        for name in ("mount_tilt_sigma_rad", "gyro_z_sensitivity_sigma_rad",
                     "gyro_z_asymmetry_sigma", "encoder_harmonic_sigma_rad",
                     "encoder_latency_sigma_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if self.bias_segment_s is not None and not (
                math.isfinite(self.bias_segment_s) and self.bias_segment_s >= self.keyframe_s):
            raise ValueError("bias segments must be at least one keyframe interval long")
        if not (0.05 <= self.keyframe_s <= 60.0):
            raise ValueError(f"keyframe spacing {self.keyframe_s} s is outside 0.05-60 s")
        for name in ("encoder_noise_rad", "encoder_resolution_rad", "tilt_sigma_rad",
                     "arm_prior_sigma_m"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be finite and >= 0")
        if self.arm_prior_sigma_m <= 0:
            raise ValueError("arm_prior_sigma_m must be > 0")


#: why the basic model serves a log whose table does not move
AT_REST_CHOICE: str = ("chosen: the table does not move, so none of the extended model's "
                       "installation terms is seen (mount tilt, z-sensitivity, asymmetry, "
                       "encoder harmonics and latency all rest on their priors)")


def model_choices(opts: ModelOptions) -> tuple[dict[str, Any], list[str]]:
    """The ``extra`` keys (``instrument_model``, with ``instrument_model_choice`` and
    ``tilt_choice`` where the log's motion chose them) and the notes of an estimate."""
    extra: dict[str, Any] = {"instrument_model": opts.instrument_model}
    if opts.model_choice:
        extra["instrument_model_choice"] = opts.model_choice
    if opts.tilt_choice:
        extra["tilt_choice"] = opts.tilt_choice
    return extra, [opts.tilt_choice] if opts.tilt_choice else []


def instrument_model_for(log: ImuLog) -> tuple[str, str | None]:
    """The instrument model a log needs when the caller does not name one, and why: the
    extended model, except on a table that does not move (graph.verdict's ``Motion.moves``),
    where its installation terms are unseen and merge with the base attitude (then the basic
    model, with :data:`AT_REST_CHOICE`)."""
    if Motion.of(log).moves:
        return "extended", None
    return "basic", AT_REST_CHOICE


@dataclass(frozen=True)
class Linearization:
    """Where the preintegration and block compression are evaluated."""

    b_g: np.ndarray
    s_z: float
    R_kf: np.ndarray  #: (K+1, 3, 3) keyframe attitude estimates
    gyro_extra: np.ndarray | None = None  #: extended model: ``[m_x, m_y, a]`` (3,)


def encoder_at(log: ImuLog, t_query: np.ndarray) -> np.ndarray:
    """Table angle [rad] at ``t_query`` by linear interpolation of the unwrapped encoder."""
    if log.t_encoder is None or log.theta_encoder is None:
        raise ValueError("the log has no encoder to interpolate")
    th = np.unwrap(log.theta_encoder)
    return np.interp(t_query, log.t_encoder, th)


def table_rate_at(log: ImuLog, idx: np.ndarray, alpha: np.ndarray | None) -> np.ndarray:
    """Table rate [rad/s] at the stamps of samples ``idx`` (K,) from the z gyro: an interval-mean
    sample is the rate half a sample earlier, so ``+ alpha dt / 2`` (``alpha`` (N, 3) the
    angular acceleration [rad/s^2]; None: 0). The encoder latency's regressor
    (factors.encoder_factor): the encoder's own differences would carry its reading noise into it,
    which at a constant table rate looks like information on the latency that the data do not
    have; the gyro's is ~40x smaller (navigation grade), and its bias, scale and the earth
    rate's vertical part move ``tau w`` by < 1e-7 rad."""
    idx = np.asarray(idx, dtype=np.int64)
    w = log.omega_ib_b[idx, 2].copy()
    if log.interval_mean and alpha is not None and log.n > 1:
        dt = np.diff(log.t, prepend=2.0 * log.t[0] - log.t[1])     # sample i covers dt[i]
        w += 0.5 * alpha[idx, 2] * dt[idx]
    return w


#: encoder dropouts of up to this many missing samples are interpolated across (the IMU's
#: bridge limit, factors.imu_log.MAX_BRIDGE_SAMPLES); longer ones are not
MAX_ENCODER_GAP_SAMPLES = MAX_BRIDGE_SAMPLES


def encoder_covered(log: ImuLog, t_query: np.ndarray) -> np.ndarray:
    """Where the encoder can be read: True (shape of ``t_query``) at an encoder stamp, or
    between two consecutive stamps at most ``MAX_ENCODER_GAP_SAMPLES + 1.5`` median encoder
    periods apart. Encoder factors go only there (never across an encoder gap, before the
    encoder starts or after it stops), in the batch and the window alike."""
    t_query = np.asarray(t_query, dtype=float)
    if log.t_encoder is None or len(log.t_encoder) < 2:
        return np.zeros(t_query.shape, dtype=bool)
    te = np.asarray(log.t_encoder, dtype=float)
    period = float(np.median(np.diff(te)))
    i = np.searchsorted(te, t_query, side="left")
    on_sample = (i < len(te)) & (te[np.minimum(i, len(te) - 1)] == t_query)
    j = np.clip(i, 1, len(te) - 1)
    short = (te[j] - te[j - 1]) <= (MAX_ENCODER_GAP_SAMPLES + 1.5) * period
    return on_sample | ((i > 0) & (i < len(te)) & short)


#: yaw 1-sigma [rad] of the gauge that keeps the IMU's unknown turn across a gap (no encoder)
#: solvable: so weak that it adds nothing to any estimate
GAP_YAW_GAUGE_RAD = 1e3


def gap_intervals(t: np.ndarray, kf: np.ndarray) -> np.ndarray:
    """Which keyframe intervals (shape (K,)) contain an IMU gap: no rotation or accelerometer
    factor spans one, so the keyframe chain restarts after it with the constants kept."""
    dt = np.diff(t)
    period = float(np.median(dt)) if len(dt) else 1.0
    gap = gap_steps(dt, period)            # the validator's rule (factors.imu_log)
    if not gap.any():
        return np.zeros(len(kf) - 1, dtype=bool)
    steps = np.cumsum(np.concatenate([[0], gap.astype(np.int64)]))   # gaps before sample i
    return steps[kf[1:]] - steps[kf[:-1]] > 0


#: floor of a random-walk sigma per segment when the IMU file gives no random walk
RW_FLOOR = 1e-12


def bias_segments(t: np.ndarray, kf: np.ndarray, opts: ModelOptions) -> np.ndarray:
    """Bias segment of each keyframe interval, shape (K,) (all 0 for constant biases)."""
    if opts.bias_segment_s is None:
        return np.zeros(len(kf) - 1, dtype=np.int64)
    return np.floor((t[kf[:-1]] - t[kf[0]]) / opts.bias_segment_s + 1e-9).astype(np.int64)


def bias_walk_rows(seg: np.ndarray, k0: int, k1: int, noise: ImuNoise,
                   opts: ModelOptions) -> BiasWalkRows | None:
    """Random-walk factors where the bias segment ``seg`` (K,) changes at an interval of
    ``k0 .. k1 - 1`` (``b_j - b_j-1 ~ N(0, K^2 T + 2 floor^2)``,
    ImuNoise.bias_segment_sigmas); None with constant biases."""
    if opts.bias_segment_s is None:
        return None
    T = float(opts.bias_segment_s)
    ks = np.arange(max(k0, 1), k1)
    js = seg[ks[seg[ks] != seg[ks - 1]]].astype(np.int64)
    n = len(js)
    step_g, step_a = noise.bias_segment_sigmas(T)   # random walk + bias instability
    sg, sa = max(step_g, RW_FLOOR), max(step_a, RW_FLOOR)
    return BiasWalkRows(js, np.full(n, sg), np.full(n, sa))


def prior_sigmas(noise: ImuNoise, opts: ModelOptions) -> dict[str, float]:
    """Prior 1-sigma of every parameter that has one (SI)."""
    g_sigma, a_sigma = noise.bias_prior_sigmas()     # turn-on spread (+) bias instability
    out = {"gyro_bias": g_sigma, "accel_bias": a_sigma,
           "gyro_z_scale": noise.gyro_z_scale_sigma, "arm": opts.arm_prior_sigma_m}
    if opts.extended:
        out.update(mount_tilt=opts.mount_tilt_sigma_rad,
                   gyro_z_sensitivity=opts.gyro_z_sensitivity_sigma_rad,
                   gyro_z_asymmetry=opts.gyro_z_asymmetry_sigma)
    return out


def n_params(opts: ModelOptions) -> int:
    """Length of the parameter vector the model estimates: 14, or 24 extended."""
    return P.N_EXTENDED if opts.extended else P.N_PARAMS


def instrument_prior_sigmas(opts: ModelOptions) -> np.ndarray:
    """Extended model: prior 1-sigma (10,) of the mount tilt, z-sensitivity, asymmetry, encoder
    harmonics and latency (graph.parameters.INSTRUMENT order) [SI]; a calibration file's sigma
    where it has the entry."""
    sig = np.array([opts.mount_tilt_sigma_rad] * 2 + [opts.gyro_z_sensitivity_sigma_rad] * 2
                   + [opts.gyro_z_asymmetry_sigma] + [opts.encoder_harmonic_sigma_rad] * 4
                   + [opts.encoder_latency_sigma_s])
    for i, name in enumerate(P.INSTRUMENT_NAMES):
        if opts.calib is not None and name in opts.calib.instrument:
            sig[i] = opts.calib.instrument[name][1]
    return sig


def instrument_prior_means(opts: ModelOptions) -> np.ndarray:
    """Extended model: prior means (10,) [SI]: zero, or a calibration file's values."""
    inst = opts.calib.instrument if opts.calib is not None else {}
    return np.array([inst[n][0] if n in inst else 0.0 for n in P.INSTRUMENT_NAMES])


def calibrated_instrument(opts: ModelOptions) -> np.ndarray:
    """Extended model: which of the 10 instrument entries a calibration file gives, (10,)."""
    inst = opts.calib.instrument if opts.calib is not None else {}
    return np.array([n in inst for n in P.INSTRUMENT_NAMES], dtype=bool)


def prior_vectors(noise: ImuNoise, opts: ModelOptions) -> tuple[np.ndarray, np.ndarray]:
    """Prior mean and 1-sigma (14, or 24 extended) of the parameter vector (graph.parameters)
    [SI]: zero-mean weak priors, or a calibration file's values and sigmas on
    ``[r1, r2, d_x, d_y, s_z]``; the attitude has no prior (NaN sigma)."""
    ps = prior_sigmas(noise, opts)
    n = n_params(opts)
    mean, sigma = np.zeros(n), np.full(n, np.nan)
    if opts.extended:
        mean[P.INSTRUMENT] = instrument_prior_means(opts)
        sigma[P.INSTRUMENT] = instrument_prior_sigmas(opts)
    sigma[P.GYRO_BIAS] = ps["gyro_bias"]
    sigma[P.ACCEL_BIAS] = ps["accel_bias"]
    if opts.calib is not None:
        mean[P.CALIBRATED] = opts.calib.vector
        sigma[P.CALIBRATED] = opts.calib.sigmas
    else:
        sigma[P.ARMS] = ps["arm"]
        sigma[P.GYRO_Z_SCALE] = ps["gyro_z_scale"]
    return mean, sigma


def prior_information(noise: ImuNoise, opts: ModelOptions) -> np.ndarray:
    """Information (n, n) the weak priors add to the parameter vector (a calibration file is
    not among them: see :func:`calibration_information`)."""
    ps = prior_sigmas(noise, opts)
    L = np.zeros((n_params(opts),) * 2)
    if opts.extended:   # calibrated entries count with the data (calibration_information)
        info = np.where(calibrated_instrument(opts), 0.0, 1.0 / instrument_prior_sigmas(opts) ** 2)
        L[P.INSTRUMENT, P.INSTRUMENT] = np.diag(info)
    L[P.GYRO_BIAS, P.GYRO_BIAS] = np.eye(3) / ps["gyro_bias"] ** 2
    L[P.ACCEL_BIAS, P.ACCEL_BIAS] = np.eye(3) / ps["accel_bias"] ** 2
    if opts.calib is None:
        L[P.GYRO_Z_SCALE, P.GYRO_Z_SCALE] = 1.0 / ps["gyro_z_scale"] ** 2
        L[P.ARMS, P.ARMS] = np.eye(4) / ps["arm"] ** 2
    return L


def calibration_information(opts: ModelOptions) -> np.ndarray:
    """Information (n, n) of a calibration file on ``[r1, r2, d_x, d_y, s_z]``: a measurement
    from an earlier run, so the verdict counts it with the data."""
    L = np.zeros((n_params(opts),) * 2)
    if opts.extended:
        info = np.where(calibrated_instrument(opts), 1.0 / instrument_prior_sigmas(opts) ** 2, 0.0)
        L[P.INSTRUMENT, P.INSTRUMENT] = np.diag(info)
    if opts.calib is not None:
        L[P.CALIBRATED, P.CALIBRATED] = np.linalg.inv(opts.calib.covariance
                                                      + np.diag(CALIB_REGULARISATION))
    return L


def prior_rows(noise: ImuNoise, opts: ModelOptions, inflate: float = 1.0) -> PriorRows:
    """Priors on the constant parameters (``inflate`` scales every sigma): zero-mean weak
    priors on ``G, A`` and (without a calibration file) ``S, P``; a calibration file's joint
    Gaussian on ``(P, S)``; the extended model's priors on ``M, X, E``."""
    ps = prior_sigmas(noise, opts)
    blocks: list[tuple[tuple[int, ...], np.ndarray, np.ndarray]] = []

    def iso(key: int, d: int, sig: float) -> None:
        blocks.append(((key,), np.zeros(d), np.eye(d) / (sig * inflate)))

    iso(K.G, 3, ps["gyro_bias"])
    iso(K.A, 3, ps["accel_bias"])
    if opts.calib is None:
        iso(K.S, 1, ps["gyro_z_scale"])
        iso(K.P, 4, ps["arm"])
    else:
        cov = opts.calib.covariance * inflate**2 + np.diag(CALIB_REGULARISATION)
        W = np.linalg.cholesky(np.linalg.inv(cov)).T      # W^T W = cov^-1, upper triangular
        blocks.append(((K.P, K.S), np.asarray(opts.calib.vector, float), W))
    if opts.extended:
        sig = instrument_prior_sigmas(opts) * inflate
        mean = instrument_prior_means(opts)
        for key, sl in ((K.M, slice(0, 2)), (K.X, slice(2, 5)), (K.E, slice(5, 10))):
            blocks.append(((key,), mean[sl], np.diag(1.0 / sig[sl])))
    return PriorRows(tuple(blocks))


def base_motion_of(noise: ImuNoise, opts: ModelOptions) -> BaseMotion | None:
    """The moving-base model of ``opts`` with the noise file's base tilt random walk where it
    gives one (None: a fixed base)."""
    bm = opts.base_motion
    if bm is None or noise.base_tilt_random_walk <= 0:
        return bm
    return dataclasses.replace(bm, tilt_random_walk=noise.base_tilt_random_walk)


def tilt_rows(t_kf: np.ndarray, motion: BaseMotion | None) -> TiltRows | None:
    """The moving base of a whole graph whose keyframes are at ``t_kf`` (K+1,) [s]: every
    coefficient of the spline over ``[t_kf[0], t_kf[-1]]``, all random-walk rows and the gauge."""
    if motion is None:
        return None
    t_kf = np.asarray(t_kf, dtype=float)
    knots = motion.layout(float(t_kf[0]), float(t_kf[-1]))
    return TiltRows(motion, knots, t_kf, 0, knots.n_coef,
                    np.arange(knots.n_coef - 1, dtype=np.int64), True)


@dataclass
class BuiltGraph:
    """Factors of one linearisation (as stacked arrays, graph.factor_rows), with bookkeeping for
    diagnostics (graph.gtsam_graph gives them as a GTSAM graph)."""

    stack: FactorStack
    kf: np.ndarray
    lin: Linearization
    has_encoder: bool
    #: what the accelerometer blocks' compression set aside: its chi2 (whitened with the
    #: density times ``ImuNoise.accelerometer_sample_excess``) and dof
    rest_chi2: float
    rest_dof: int
    n_rot: int
    n_acc: int
    n_enc: int
    n_z: int = N_Z    #: rows of each accelerometer block (23 with the extended model)
    n_gap_gauges: int = 0    #: weak yaw gauges after IMU gaps (no encoder)


def table_rows(log: ImuLog, opts: ModelOptions, kf: np.ndarray, k0: int, k1: int,
               gaps: np.ndarray | None = None, alpha: np.ndarray | None = None
               ) -> tuple[EncoderRows | None, AxisRows | None, GaugeRows | None]:
    """Encoder factors at the keyframes ``k0 .. k1`` the encoder covers (``k0`` itself only when
    it is the first keyframe: a window's previous block ended there), or, without an encoder,
    the rigid-axis factors, the gauge at the first keyframe and a weak yaw gauge after each IMU
    gap. ``alpha`` (N, 3): the log's angular acceleration [rad/s^2], for the extended model's
    latency term."""
    ks = np.arange(k0 if k0 == 0 else k0 + 1, k1 + 1)   # k0 > 0: the previous block's last
    use_enc = opts.use_encoder and log.has_encoder
    if use_enc:
        sig = encoder_sigmas(opts.encoder_noise_rad, opts.encoder_resolution_rad,
                             opts.tilt_sigma_rad)
        t_kf = log.t[kf[ks]]
        theta, covered = encoder_at(log, t_kf), encoder_covered(log, t_kf)
        rate = accel = None
        if opts.extended:
            rate = table_rate_at(log, kf[ks], alpha)[covered]
            accel = (np.zeros(len(t_kf)) if alpha is None else alpha[kf[ks], 2])[covered]
        return (EncoderRows(ks[covered], theta[covered], sig, opts.extended, rate, accel),
                None, None)
    # single-axis table without encoder: the IMU z axis is the base's; the base yaw is a gauge
    # fixed by "b == t at the first sample"
    axis = AxisRows(ks, float(opts.tilt_sigma_rad), opts.extended)
    g_k = [] if k0 != 0 else [0]
    if gaps is not None:    # the IMU turned unseen
        g_k += [int(k) for k in ks if k > 0 and gaps[k - 1]]
    g_sig = [[1.0, 1.0, 1e-3] if k == 0 and k0 == 0 else [1.0, 1.0, GAP_YAW_GAUGE_RAD]
             for k in g_k]
    return None, axis, GaugeRows(np.array(g_k, dtype=np.int64), np.array(g_sig).reshape(-1, 3))


def _interval_rows(log: ImuLog, noise: ImuNoise, opts: ModelOptions, kf: np.ndarray,
                   lin: Linearization, lat_rad: float, k0: int, k1: int, alpha: np.ndarray,
                   timing: dict[str, float] | None = None, segments: np.ndarray | None = None,
                   lever_moments: bool = False) -> tuple[RotationRows, AccelRows, float, int]:
    """Preintegrated rotation and compressed accelerometer rows of the intervals
    ``k0 .. k1 - 1`` that span no IMU gap (in chunks: memory stays bounded), with the
    compression's left-out chi2 and its degrees of freedom (``segments`` as
    :func:`build_graph`'s; ``lever_moments`` as its)."""
    seg = bias_segments(log.t, kf, opts) if segments is None else segments
    x_lin = (np.zeros(3) if lin.gyro_extra is None else lin.gyro_extra) if opts.extended else None
    parts: dict[str, list[np.ndarray]] = {n: [] for n in
                                          ("k", "dR", "J_g", "J_s", "E", "sig", "J_x", "R_u", "c",
                                           "B")}
    t_start = time.perf_counter()
    with one_blas_thread():   # many small QRs: BLAS threads only contend
        rest, dof, t_pre = _chunk_rows(log, noise, opts, kf, lin, lat_rad, k0, k1, alpha, x_lin,
                                       parts, lever_moments)
    n_z = N_Z if x_lin is None else N_Z + 3
    empty: dict[str, np.ndarray] = {"k": np.zeros(0, dtype=np.int64), "dR": np.zeros((0, 3, 3)),
             "J_g": np.zeros((0, 3, 3)), "J_s": np.zeros((0, 3)), "E": np.zeros((0, 3, 3)),
             "sig": np.zeros(0), "J_x": np.zeros((0, 3, 3)), "R_u": np.zeros((0, n_z, n_z)),
             "c": np.zeros((0, n_z)),
             "B": np.zeros((0, n_z, COLS_PER_PARAM * len(BASIC_PARAMS if x_lin is None
                                                           else EXTENDED_PARAMS)))}
    cat = {n: (np.concatenate(v) if v else empty[n]) for n, v in parts.items()}
    k = cat["k"].astype(np.int64)
    if timing is not None:
        timing["preintegrate"] = timing.get("preintegrate", 0.0) + t_pre
        timing["build"] = timing.get("build", 0.0) + time.perf_counter() - t_start - t_pre
    rot_rows = RotationRows(k, seg[k], cat["dR"], cat["J_g"], cat["J_s"], cat["E"], cat["sig"],
                            cat["J_x"] if opts.extended else None)
    return (rot_rows, AccelRows(k, seg[k], cat["R_u"], cat["c"],
                                cat["B"] if lever_moments else None), rest, dof)


def _chunk_rows(log: ImuLog, noise: ImuNoise, opts: ModelOptions, kf: np.ndarray,
                lin: Linearization, lat_rad: float, k0: int, k1: int, alpha: np.ndarray,
                x_lin: np.ndarray | None, parts: dict[str, list[np.ndarray]],
                lever_moments: bool = False) -> tuple[float, int, float]:
    """:func:`_interval_rows`' loop over chunks of :data:`CHUNK_BLOCKS` intervals: appends each
    chunk's rows to ``parts`` (in order); returns the left-out chi2, its dof and the seconds
    spent in preintegration (wall-clock share when the chunks run on :func:`chunk_workers`
    threads: numpy releases the GIL in its array loops and LAPACK)."""
    w_ie = omega_ie_n(lat_rad)
    gn = g_n(lat_rad, log.height_m)
    gaps = gap_intervals(log.t, kf)

    def one(c0: int) -> tuple[list[tuple[str, np.ndarray]], float, int, float, float]:
        c1 = min(c0 + size, k1)
        t0 = time.perf_counter()
        blocks = BlockIndex.from_keyframes(kf[c0:c1 + 1])
        rot, sa = preintegrate(log.t, log.omega_ib_b, blocks, lin.b_g, lin.s_z,
                               noise.gyroscope_noise_density, alpha=alpha,
                               interval_mean=log.interval_mean, gyro_extra=x_lin)
        assert sa is not None  # with_samples defaults to True
        t1 = time.perf_counter()
        f = log.f_ib_b[blocks.idx]
        # the two first / last samples only have one-sided angular-acceleration stencils
        amask = blocks.mask & (blocks.idx >= EDGE_SAMPLES) & (blocks.idx < log.n - EDGE_SAMPLES)
        acc = compress_blocks(sa, f, amask, lin.R_kf[c0:c1], w_ie, gn,
                              noise.accelerometer_noise_density, opts.geometry, lin.b_g, lin.s_z,
                              lever_moments, x_lin)
        keep = ~gaps[c0:c1]
        rows = [(name, arr[keep]) for name, arr in (
            ("k", np.arange(c0, c1)), ("dR", rot.dR), ("J_g", rot.J_g), ("J_s", rot.J_s),
            ("E", so3.exp(-rot.dt[:, None] * w_ie)), ("sig", rot.sigma), ("J_x", rot.J_x),
            ("R_u", acc.R_u), ("c", acc.c), ("B", acc.B)) if arr is not None]
        rest = float(acc.rest_chi2[keep].sum()) / noise.accelerometer_sample_excess ** 2
        return (rows, rest, int(acc.rest_dof[keep].sum()), t1 - t0, time.perf_counter() - t0)

    n_workers = chunk_workers()
    # a window's update (a few minutes of log) is split between the threads too
    size = max(MIN_CHUNK_BLOCKS, min(CHUNK_BLOCKS, -(-(k1 - k0) // n_workers)))
    starts = range(k0, k1, size)
    t_wall = time.perf_counter()
    results = map_ordered(one, starts)
    t_wall = time.perf_counter() - t_wall
    rest, dof, t_pre, t_all = 0.0, 0, 0.0, 0.0
    for rows, r, d, tp, ta in results:
        for name, arr in rows:
            parts[name].append(arr)
        rest, dof, t_pre, t_all = rest + r, dof + d, t_pre + tp, t_all + ta
    return rest, dof, t_pre * t_wall / max(t_all, 1e-12)


def build_graph(log: ImuLog, noise: ImuNoise, opts: ModelOptions, kf: np.ndarray,
                lin: Linearization, *, lat_rad: float, with_priors: bool = True,
                block_range: tuple[int, int] | None = None,
                alpha: np.ndarray | None = None,
                timing: dict[str, float] | None = None,
                segments: np.ndarray | None = None, lever_moments: bool = False) -> BuiltGraph:
    """All data factors (and priors) of the keyframe intervals in ``block_range``, as stacked
    arrays (graph.factor_rows).

    Parameters
    ----------
    log : ImuLog
        The log.
    noise : ImuNoise
        Sensor noise densities and prior sigmas.
    opts : ModelOptions
        Model options.
    kf : ndarray, shape (K+1,)
        Keyframe sample indices.
    lin : Linearization
        Linearisation point.
    lat_rad : float
        Site latitude [rad].
    block_range : (int, int), optional
        Half-open range of keyframe intervals; all when omitted.
    alpha : ndarray, shape (N, 3), optional
        The log's (smoothed) angular acceleration, when already computed.
    timing : dict, optional
        Adds the seconds spent preintegrating (``"preintegrate"``) and compressing / stacking
        (``"build"``).
    segments : ndarray of int, shape (K,), optional
        Bias segment of each keyframe interval (default :func:`bias_segments` of ``log``; a
        window of a longer log passes the segments counted from the whole log's start).
    lever_moments : bool
        Also keep the accelerometer blocks' lever moments (``AccelRows.B``,
        factors.lever_shift): the batch moves the lever terms with the z scale and the extended
        gyro terms without re-linearising.
    """
    if alpha is None:
        alpha = smoothed_angular_acceleration(log.t, log.omega_ib_b, log.interval_mean,
                                              opts.alpha_cutoff_hz,
                                              noise.gyroscope_noise_density)
    k0, k1 = block_range if block_range is not None else (0, len(kf) - 1)
    use_enc = opts.use_encoder and log.has_encoder
    seg = bias_segments(log.t, kf, opts) if segments is None else segments
    gaps = gap_intervals(log.t, kf)
    rot, acc, rest, dof = _interval_rows(log, noise, opts, kf, lin, lat_rad, k0, k1, alpha,
                                         timing, segments, lever_moments)
    n_z = N_Z + 3 if opts.extended else N_Z
    enc, axis, gauge = table_rows(log, opts, kf, k0, k1, gaps, alpha)
    n_enc = len(enc.k) if enc is not None else (len(axis.k) if axis is not None else 0)
    x_lin = (np.zeros(3) if lin.gyro_extra is None else lin.gyro_extra) if opts.extended else None
    stack = FactorStack(len(kf), int(seg[-1]) + 1 if len(seg) else 1, opts.extended,
                        np.asarray(lin.b_g, float).copy(), float(lin.s_z),
                        None if x_lin is None else np.asarray(x_lin, float).copy(), rot, acc,
                        enc, axis, gauge, bias_walk_rows(seg, k0, k1, noise, opts),
                        huber_threshold(opts.robust_k, n_z),
                        huber_threshold(opts.robust_k, 3) if use_enc else None,
                        prior_rows(noise, opts) if with_priors else None,
                        tilt_rows(log.t[kf], base_motion_of(noise, opts))
                        if block_range is None else None)
    n_blocks = k1 - k0 - int(gaps[k0:k1].sum())
    n_gauges = 0 if use_enc else int(gaps[k0:k1].sum())   # one after each gap interval
    return BuiltGraph(stack, kf, lin, use_enc, rest, dof, n_blocks, n_blocks, n_enc, n_z,
                      n_gauges)
