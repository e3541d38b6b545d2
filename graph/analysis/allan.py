"""Overlapping Allan deviation of IMU rate data and the IEEE Std 952 noise terms it reveals::

    x_k = dt sum_{j<k} y_j,   sigma^2(m dt) = sum_k (x_{k+2m} - 2 x_{k+m} + x_k)^2
                                              / (2 (m dt)^2 (N + 1 - 2m))

(IEEE Std 952 / 1554, same estimator as ``allantools.oadev`` with frequency data). The curve of
each axis is fitted with ``3 Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2``
by weighted least squares (:mod:`graph.analysis.ieee952`: quantisation, white noise, bias
instability, rate random walk, rate ramp, each with a 95 % interval; sinusoidal bumps dropped).
The noise file's white density is ``sqrt(tau_0 sigma^2(tau_0))`` at the shortest tau (the
sample interval): the estimators weigh every sample, so it must hold all sample-to-sample
scatter (white noise, quantisation, any fast residual); IEEE's ``N`` alone is reported beside it.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from northfinder.factors.imu_noise import FLICKER_FLOOR
from northfinder.graph.analysis.ieee952 import TERM_NAMES, Ieee952Fit, fit_ieee952

#: independent averaging intervals a tau needs before its term counts as seen
MIN_CYCLES = 8
#: shortest log [s] the command accepts (MIN_CYCLES clusters at tau = 1 s, where IEEE reads N)
MIN_DURATION_S = float(MIN_CYCLES)
#: a fit whose reduced chi-square exceeds this is reported as not explaining the curve
MISFIT_CHI2 = 5.0


def tau_multipliers(n: int, per_decade: int = 10, max_fraction: float = 1.0 / 3.0) -> np.ndarray:
    """Averaging factors ``m`` (sorted, unique), log-spaced, ``per_decade`` per decade.

    Parameters
    ----------
    n : int
        Number of samples.
    per_decade : int
        Points per decade of tau.
    max_fraction : float
        Longest tau as a fraction of the log length (``m <= max_fraction * n``).
    """
    if per_decade < 1:
        raise ValueError(f"per_decade must be >= 1, got {per_decade}")
    m_max = int(min((n - 1) // 2, max(1, math.floor(max_fraction * n))))
    if m_max < 1:
        raise ValueError(f"{n} samples are too few for an Allan deviation (need >= 3)")
    k = np.arange(0, int(math.floor(math.log10(m_max) * per_decade)) + 1)
    m = np.unique(np.round(10.0 ** (k / per_decade)).astype(np.int64))
    return m[(m >= 1) & (m <= m_max)]


def overlapping_adev(y: np.ndarray, rate_hz: float, m: np.ndarray | None = None,
                     progress: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of rate samples ``y``.

    Parameters
    ----------
    y : ndarray, shape (N,) or (N, C)
        Rate samples (any unit u), uniformly spaced at ``1 / rate_hz``.
    rate_hz : float
        Sample rate [Hz].
    m : ndarray of int, optional
        Averaging factors; default :func:`tau_multipliers`.
    progress : callable, optional
        Called with the number of taus done after each (for a progress bar).

    Returns
    -------
    tau : ndarray, shape (K,)
        Averaging times [s].
    adev : ndarray, shape (K,) or (K, C)
        Allan deviation [u].
    n_terms : ndarray, shape (K,)
        Number of overlapping second differences behind each value.
    """
    y = np.asarray(y, dtype=float)
    one = y.ndim == 1
    Y = y[:, None] if one else y
    if Y.ndim != 2 or Y.shape[0] < 3:
        raise ValueError(f"need rate samples of shape (N,) or (N, C) with N >= 3, got {y.shape}")
    if not np.all(np.isfinite(Y)):
        raise ValueError("rate samples contain NaN or inf")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
    n = Y.shape[0]
    dt = 1.0 / rate_hz
    if m is None:
        m = tau_multipliers(n)
    m = np.asarray(m, dtype=np.int64)
    if np.any(m < 1) or np.any(2 * m > n):
        raise ValueError(f"averaging factors must be in 1..{n // 2}")
    out = np.empty((len(m), Y.shape[1]))
    terms = n + 1 - 2 * m
    x = np.zeros(n + 1)
    d = np.empty(n)
    # one channel at a time: the working memory is two arrays of N, not of (N, C)
    for c in range(Y.shape[1]):
        # phase (integrated rate), offset removed for numerical hygiene (ADEV is blind to it)
        col = Y[:, c]
        np.cumsum(col - col.mean(), out=x[1:])
        x *= dt
        for i, mm in enumerate(m):
            k = int(terms[i])
            dk = d[:k]
            np.subtract(x[2 * mm:], x[mm:n + 1 - mm], out=dk)
            np.subtract(dk, x[mm:n + 1 - mm], out=dk)
            np.add(dk, x[:k], out=dk)
            out[i, c] = math.sqrt(float(np.dot(dk, dk)) / (2.0 * k)) / (mm * dt)
            if progress is not None and c == Y.shape[1] - 1:
                progress(i + 1)
    tau = m * dt
    return tau, (out[:, 0] if one else out), terms


@dataclass(frozen=True)
class NoiseFit:
    """Noise terms of one axis fitted to its Allan deviation (unit u of the rate data).

    Attributes
    ----------
    white : float
        White density for a noise file [u/sqrt(Hz)]: ``sqrt(tau_0 sigma^2(tau_0))`` at the
        shortest tau (all sample-to-sample scatter; see the module docstring).
    bias_instability : float
        IEEE ``B`` [u] (floor ``0.664 B``); its 95 % upper bound when ``flat_found`` is False.
    tau_min_s : float
        Tau of the fitted model's minimum [s].
    random_walk : float
        Rate random walk ``K`` [u/s/sqrt(Hz)]; its 95 % upper bound when ``rw_found`` is False.
    flat_found, rw_found : bool
        Whether ``B`` / ``K`` are resolved (95 % interval above zero).
    white_tau_s : (float, float)
        Tau range the fit used [s].
    fit : Ieee952Fit
        All five terms with their intervals, the dropped bumps and the fit's chi-square.
    """

    white: float
    bias_instability: float
    tau_min_s: float
    random_walk: float
    flat_found: bool
    rw_found: bool
    white_tau_s: tuple[float, float]
    fit: Ieee952Fit

    @property
    def quantisation(self) -> float:
        """IEEE ``Q`` [u s]."""
        return self.fit.terms["quantisation"].value

    @property
    def density(self) -> float:
        """IEEE ``N`` [u/sqrt(Hz)] (white noise alone)."""
        return self.fit.terms["random_walk"].value


def fit_noise(tau: np.ndarray, adev: np.ndarray, n_terms: np.ndarray | None = None,
              duration_s: float | None = None) -> NoiseFit:
    """Fit the IEEE Std 952 terms to one Allan deviation curve (:func:`ieee952.fit_ieee952`).

    Parameters
    ----------
    tau : ndarray, shape (K,)
        Averaging times [s], increasing.
    adev : ndarray, shape (K,)
        Allan deviation [u].
    n_terms : ndarray, shape (K,), optional
        Terms behind each value; with ``tau[0]`` one sample they give the data's length.
    duration_s : float, optional
        Length of the data [s] (default from ``n_terms``, else ``1000 tau[-1]``).
    """
    tau = np.asarray(tau, float)
    a = np.asarray(adev, float)
    if tau.shape != a.shape or tau.ndim != 1 or len(tau) < 2:
        raise ValueError("tau and adev must be 1-D arrays of equal length >= 2")
    if duration_s is None:
        duration_s = (float(np.asarray(n_terms)[0]) + 1.0) * float(tau[0]) \
            if n_terms is not None else 1000.0 * float(tau[-1])
    f = fit_ieee952(tau, a, duration_s)
    T = f.terms
    white = math.sqrt(float(tau[0])) * float(a[0])
    b, k = T["bias_instability"], T["rate_random_walk"]
    used = np.nonzero(f.used)[0]
    model = f.model_adev(tau)
    return NoiseFit(white, b.value if b.resolved else b.hi, float(tau[int(np.argmin(model))]),
                    k.value if k.resolved else k.hi, b.resolved, k.resolved,
                    (float(tau[used[0]]), float(tau[used[-1]])), f)


@dataclass(frozen=True)
class AllanResult:
    """Allan deviation of all six channels of a log and the noise model it implies (SI).

    Attributes
    ----------
    tau : ndarray, shape (K,)
        Averaging times [s].
    gyro_adev : ndarray, shape (K, 3)
        Gyro ADEV [rad/s].
    accel_adev : ndarray, shape (K, 3)
        Accelerometer ADEV [m/s^2].
    n_terms : ndarray, shape (K,)
        Terms per tau.
    gyro_fits, accel_fits : tuple of NoiseFit
        Per axis x, y, z.
    rate_hz, duration_s : float
        Log rate and length.
    static : bool
        False when the table turned (the ADEV then contains the motion).
    notes : tuple of str
        Warnings in words.
    """

    tau: np.ndarray
    gyro_adev: np.ndarray
    accel_adev: np.ndarray
    n_terms: np.ndarray
    gyro_fits: tuple[NoiseFit, NoiseFit, NoiseFit]
    accel_fits: tuple[NoiseFit, NoiseFit, NoiseFit]
    rate_hz: float
    duration_s: float
    static: bool
    notes: tuple[str, ...] = field(default_factory=tuple)
    decimate: int = 1

    def kalibr(self) -> dict[str, float | bool]:
        """Kalibr noise keys (axis means, SI) plus the other IEEE terms, and for each random walk
        and bias instability whether it is only an upper bound (some axis did not resolve it)."""
        def mean(fits: Iterable[NoiseFit], attr: str) -> float:
            return float(np.mean([getattr(f, attr) for f in fits]))

        out: dict[str, float | bool] = {}
        for s, fits in (("gyroscope", self.gyro_fits), ("accelerometer", self.accel_fits)):
            out[f"{s}_noise_density"] = mean(fits, "white")
        for s, fits in (("gyroscope", self.gyro_fits), ("accelerometer", self.accel_fits)):
            out[f"{s}_random_walk"] = mean(fits, "random_walk")
        for s, fits in (("gyroscope", self.gyro_fits), ("accelerometer", self.accel_fits)):
            out[f"{s}_bias_instability"] = mean(fits, "bias_instability")
            out[f"{s}_quantisation"] = mean(fits, "quantisation")
            out[f"{s}_rate_ramp"] = float(np.mean([f.fit.terms["rate_ramp"].value
                                                   for f in fits]))
        for s, fits in (("gyroscope", self.gyro_fits), ("accelerometer", self.accel_fits)):
            out[f"{s}_random_walk_is_upper_bound"] = not all(f.rw_found for f in fits)
            out[f"{s}_bias_instability_is_upper_bound"] = not all(f.flat_found for f in fits)
        return out

    def to_json_dict(self) -> dict[str, Any]:
        """Everything, SI, with per-axis fits (each IEEE term with its 95 % interval) and the
        curves."""
        def fits(fs: tuple[NoiseFit, ...], unit: str, rw_unit: str, q_unit: str,
                 r_unit: str) -> dict[str, Any]:
            units = dict(zip(TERM_NAMES, (q_unit, unit, unit.split("_")[0], rw_unit, r_unit),
                             strict=True))
            return {
                f"noise_density_{unit}": [f.white for f in fs],
                f"bias_instability_{unit.split('_')[0]}": [f.bias_instability for f in fs],
                f"random_walk_{rw_unit}": [f.random_walk for f in fs],
                "random_walk_is_upper_bound": [not f.rw_found for f in fs],
                "bias_instability_is_upper_bound": [not f.flat_found for f in fs],
                "tau_of_minimum_s": [f.tau_min_s for f in fs],
                "white_fit_tau_s": [list(f.white_tau_s) for f in fs],
                "ieee952": {f"{name}_{units[name]}": [
                    {"value": f.fit.terms[name].value, "ci95": [f.fit.terms[name].lo,
                                                                f.fit.terms[name].hi],
                     "resolved": f.fit.terms[name].resolved} for f in fs]
                    for name in TERM_NAMES},
                "bumps_tau_s": [[list(b) for b in f.fit.bumps] for f in fs],
                "fit_chi2_dof": [f.fit.chi2_dof for f in fs],
            }

        from northfinder.graph.schema import VERSIONS

        return {
            "schema_version": VERSIONS["allan"],
            "kalibr": self.kalibr(),
            "gyroscope": fits(self.gyro_fits, "radps_rthz", "radps2_rthz", "rad", "radps2"),
            "accelerometer": fits(self.accel_fits, "mps2_rthz", "mps3_rthz", "mps", "mps3"),
            "rate_hz": self.rate_hz, "duration_s": self.duration_s, "static": self.static,
            "decimate": self.decimate,
            "tau_s": self.tau.tolist(), "gyro_adev_radps": self.gyro_adev.tolist(),
            "accel_adev_mps2": self.accel_adev.tolist(), "n_terms": self.n_terms.tolist(),
            "notes": list(self.notes),
        }


def allan_of_log(log: Any, per_decade: int = 10, progress: Any = None) -> AllanResult:
    """Allan deviation and noise fits of every channel of an :class:`~factors.imu_log.ImuLog`
    (:func:`allan_of_pieces` of the log as one piece).

    The stamps must be uniform (the ADEV assumes it); a turning table is reported in ``notes``.
    """
    return allan_of_pieces([log], per_decade, progress=progress)


def _fit_all(Y: np.ndarray, rate_hz: float, decimate: int, duration_s: float, static: bool,
             notes: list[str], per_decade: int, progress: Any) -> AllanResult:
    """ADEV of the (decimated) six channels ``Y`` (N, 6) at ``rate_hz / decimate`` and fits.

    Refuses (ValueError) a log shorter than :data:`MIN_DURATION_S` and a channel that never
    changes; notes bumps, misfits and unresolved terms.
    """
    if duration_s < MIN_DURATION_S:
        raise ValueError(f"the log lasts {duration_s:.3g} s: too short for the noise terms "
                         f"(at least {MIN_DURATION_S:g} s, better 30 min of a static log)")
    flat = [n for n, c in zip(_CHANNELS, Y.T, strict=True) if float(np.ptp(c)) == 0.0]
    if flat:
        raise ValueError(f"{', '.join(flat)} never change(s) over the log (a stuck or flat-lined "
                         "channel): no noise to measure")
    m = tau_multipliers(len(Y), per_decade)
    tau, adev, terms = overlapping_adev(Y, rate_hz / decimate, m, progress)
    fits = [fit_noise(tau, adev[:, i], terms, len(Y) * decimate / rate_hz) for i in range(6)]
    notes.extend(_fit_notes(fits))
    return AllanResult(tau, adev[:, :3].copy(), adev[:, 3:].copy(), terms,
                       (fits[0], fits[1], fits[2]), (fits[3], fits[4], fits[5]),
                       rate_hz, duration_s, static, tuple(notes), decimate)


_CHANNELS = ("gyro x", "gyro y", "gyro z", "accel x", "accel y", "accel z")
#: bumps covering this many decades of tau make a channel's curve more motion than noise
WIDE_BUMP_DECADES = 2.0


def _fit_notes(fits: list[NoiseFit]) -> list[str]:
    """Bumps dropped, curves the five terms do not explain, unresolved random walks."""
    out = []
    bumps = [f"{n} {lo:.3g}-{hi:.3g} s" for n, f in zip(_CHANNELS, fits, strict=True)
             for lo, hi in f.fit.bumps]
    if bumps:
        out.append("bumps above the noise model (a sinusoid: dither residual, vibration, sway) "
                   "left out of the fit: " + ", ".join(bumps))
    bad = [f"{n} ({f.fit.chi2_dof:.3g})" for n, f in zip(_CHANNELS, fits, strict=True)
           if f.fit.chi2_dof > MISFIT_CHI2]
    if bad:
        out.append("the IEEE Std 952 terms do not explain the curve of " + ", ".join(bad)
                   + " (chi2/dof): the sensor sees more than its noise (a moving base?)")
    if not all(f.rw_found for f in fits):
        out.append("no rate random walk resolved for some axes: their random walk is the 95 % "
                   "upper bound (record longer for a measurement)")
    wide = [n for n, f in zip(_CHANNELS, fits, strict=True)
            if sum(math.log10(hi / lo) for lo, hi in f.fit.bumps) >= WIDE_BUMP_DECADES]
    if wide:
        out.append("the curve of " + ", ".join(wide) + " is left out over "
                   f"{WIDE_BUMP_DECADES:g}+ decades of tau: it is the base's motion or the "
                   "dither more than the sensor's noise, so its figures are upper bounds; "
                   "`smooth` without --imu takes the noise levels from its own residuals")
    return out


class _BlockMeans:
    """Streaming block means of N samples of the six channels, and what the checks need.

    Holds the block means (6 floats per N samples), a remainder of fewer than N samples and a
    few scalars; every piece is dropped once added.
    """

    def __init__(self, decimate: int) -> None:
        self.decimate = decimate
        self.blocks: list[np.ndarray] = []
        self.rest = np.zeros((0, 6))
        self.offset: np.ndarray | None = None     # first piece's mean (ADEV is blind to it)
        self.rate: float | None = None
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.max_step = 0.0
        self.min_step = math.inf
        self.n = 0
        self.n_enc = 0
        self.theta_last: float | None = None
        self.theta_lo, self.theta_hi = math.inf, -math.inf

    def add(self, piece: Any) -> None:
        if piece.n == 0:
            return
        t = np.asarray(piece.t, float)
        if self.t_first is None:
            self.t_first = float(t[0])
        steps = np.diff(t) if self.t_last is None else np.diff(np.r_[self.t_last, t])
        if len(steps):
            self.max_step = max(self.max_step, float(steps.max()))
            self.min_step = min(self.min_step, float(steps.min()))
            if self.rate is None and len(steps) >= 1:
                self.rate = 1.0 / float(np.median(steps))
        self.t_last = float(t[-1])
        self.n += piece.n
        Y = np.concatenate([piece.omega_ib_b, piece.f_ib_b], axis=1)
        if self.offset is None:
            self.offset = Y.mean(axis=0)
        Y = np.concatenate([self.rest, Y - self.offset])
        nb = len(Y) // self.decimate
        if nb:
            self.blocks.append(Y[:nb * self.decimate].reshape(nb, self.decimate, 6).mean(axis=1))
        self.rest = Y[nb * self.decimate:]
        if piece.t_encoder is not None and len(piece.theta_encoder):
            th = np.asarray(piece.theta_encoder, float)
            if self.theta_last is not None:
                th = np.unwrap(np.r_[self.theta_last, th])[1:]
            else:
                th = np.unwrap(th)
            self.theta_last = float(th[-1])
            self.theta_lo = min(self.theta_lo, float(th.min()))
            self.theta_hi = max(self.theta_hi, float(th.max()))
            self.n_enc += len(th)


def allan_of_pieces(pieces: Iterable[Any], per_decade: int = 10, decimate: int = 1,
                    progress: Any = None) -> AllanResult:
    """Allan deviation and noise fits of a log streamed piece by piece (e.g. from ``iter_log``).

    Parameters
    ----------
    pieces : iterable of ImuLog
        Consecutive pieces of one log (same time origin).
    per_decade : int
        Averaging times per decade.
    decimate : int
        Average ``decimate`` consecutive samples first (>= 1). For interval-mean samples the
        mean of N interval means is the interval mean over N samples, so the ADEV at
        ``tau = m N dt`` uses a subset of the full-rate overlapping terms (same expectation,
        slightly more scatter); the shortest tau becomes ``N dt``.

    Memory: one piece plus the block means (48 bytes per ``decimate`` samples), not the log.
    """
    from northfinder.factors.units import DEG

    if int(decimate) != decimate or decimate < 1:
        raise ValueError(f"decimate must be a whole number >= 1, got {decimate}")
    acc = _BlockMeans(int(decimate))
    for piece in pieces:
        acc.add(piece)
    if acc.n < 100 or acc.rate is None:
        raise ValueError(f"the log has {acc.n} samples: too few for an Allan deviation")
    Y = np.concatenate(acc.blocks) if acc.blocks else np.zeros((0, 6))
    acc.blocks.clear()              # Y holds them now: do not keep the log twice
    if len(Y) < 100:
        raise ValueError(f"{len(Y)} samples after --decimate {decimate}: too few for an Allan "
                         "deviation")
    rate = acc.rate
    notes = []
    jitter = max(abs(acc.max_step * rate - 1.0), abs(acc.min_step * rate - 1.0))
    if jitter > 0.05:
        notes.append(f"sample spacing varies by up to {100 * jitter:.0f} %: the Allan deviation "
                     "assumes uniform sampling (gaps bias it)")
    if acc.n_enc >= 2:
        swing = acc.theta_hi - acc.theta_lo
    else:  # z-gyro angle with its mean rate removed, at the block ends
        wz = Y[:, 2] - Y[:, 2].mean()
        swing = float(np.ptp(np.cumsum(wz) * (decimate / rate)))
    static = swing < 1.0 * DEG
    if not static:
        notes.append("the table turns during this log: the Allan deviation contains the motion; "
                     "record a static log for the noise densities")
    if decimate > 1:
        notes.append(f"decimated by {decimate}: the shortest averaging time is "
                     f"{decimate / rate:.3g} s")
    duration = float(acc.t_last - acc.t_first) if acc.t_first is not None else 0.0
    return _fit_all(Y, rate, int(decimate), duration, static, notes, per_decade, progress)


def kalibr_yaml_text(res: AllanResult, *, name: str, imu_topic: str, source: str) -> str:
    """A Kalibr-style imu.yaml (top-level SI keys) that :meth:`ImuNoise.from_yaml` reads."""
    k = res.kalibr()

    def ub(key: str) -> str:
        return "  # 95 % upper bound (not resolved by the log)" if k[key] else ""

    return (
        f"# IMU noise model: IEEE Std 952 terms fitted to the overlapping Allan deviation of\n"
        f"# {source} ({res.duration_s:.0f} s at {res.rate_hz:g} Hz; axis means; SI units). "
        "Written by\n"
        "# 'northfinder allan'; usable as 'northfinder smooth --imu FILE'. The noise densities\n"
        "# are the per-sample scatter sqrt(tau0 AVAR(tau0)) at the shortest tau: white noise,\n"
        "# quantisation and any fast residual (IEEE's N alone is in 'allan --json').\n"
        f"name: {name!r}\n"
        f"rostopic: {imu_topic}\n"
        f"update_rate: {res.rate_hz:.6g}  # [Hz]\n"
        f"gyroscope_noise_density: {k['gyroscope_noise_density']:.6e}  # [rad/s/sqrt(Hz)]\n"
        f"accelerometer_noise_density: {k['accelerometer_noise_density']:.6e}  "
        "# [m/s^2/sqrt(Hz)]\n"
        f"gyroscope_random_walk: {k['gyroscope_random_walk']:.6e}  # [rad/s^2/sqrt(Hz)]"
        f"{ub('gyroscope_random_walk_is_upper_bound')}\n"
        f"accelerometer_random_walk: {k['accelerometer_random_walk']:.6e}  "
        f"# [m/s^3/sqrt(Hz)]{ub('accelerometer_random_walk_is_upper_bound')}\n"
        "gyroscope_random_walk_is_upper_bound: "
        f"{str(k['gyroscope_random_walk_is_upper_bound']).lower()}\n"
        "accelerometer_random_walk_is_upper_bound: "
        f"{str(k['accelerometer_random_walk_is_upper_bound']).lower()}\n"
        "# bias instability: IEEE Std 952's B (the Allan floor is 0.664 B); sets the step of\n"
        "# 'smooth --bias-segment-s' (factors.imu_noise)\n"
        f"gyroscope_bias_instability: {k['gyroscope_bias_instability']:.6e}  # [rad/s]"
        f"{ub('gyroscope_bias_instability_is_upper_bound')}\n"
        f"accelerometer_bias_instability: {k['accelerometer_bias_instability']:.6e}  "
        f"# [m/s^2]{ub('accelerometer_bias_instability_is_upper_bound')}\n"
        "# IEEE Std 952 quantisation Q and rate ramp R (for the record; not read by smooth)\n"
        f"gyroscope_quantisation: {k['gyroscope_quantisation']:.6e}  # [rad]\n"
        f"accelerometer_quantisation: {k['accelerometer_quantisation']:.6e}  # [m/s]\n"
        f"gyroscope_rate_ramp: {k['gyroscope_rate_ramp']:.6e}  # [rad/s^2]\n"
        f"accelerometer_rate_ramp: {k['accelerometer_rate_ramp']:.6e}  # [m/s^3]\n"
        "# The turn-on bias 1-sigma is not in an Allan curve: without these keys smooth assumes\n"
        "# 1 deg/h and 1000 ug, and on a table at rest the heading's sigma rests on the gyro's\n"
        "# (with the bias instability above: where that is only a bound, the datasheet's serves\n"
        "# better). Give your datasheet's figures, e.g. for 0.01 deg/h and 50 ug:\n"
        "# gyroscope_bias_sigma: 4.848137e-08  # [rad/s]\n"
        "# accelerometer_bias_sigma: 4.903325e-04  # [m/s^2]\n")


def plot_allan(res: AllanResult, path: Any, title: str = "") -> None:
    """Log-log plot of the six ADEV curves with the fitted slopes, written atomically as PNG."""
    from northfinder.factors.units import DPH, DPSH, UG, UGPSHZ
    from northfinder.graph.analysis.figures import save_png, subplots

    fig, axes = subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    colors = ("tab:red", "tab:green", "tab:blue")
    for ax, adev, fits, scale, unit, dens_unit, dens_scale, what in (
            (axes[0], res.gyro_adev, res.gyro_fits, DPH, "deg/h", "deg/sqrt(h)", DPSH,
             "gyroscope"),
            (axes[1], res.accel_adev, res.accel_fits, UG, "ug", "ug/sqrt(Hz)", UGPSHZ,
             "accelerometer")):
        for i, c in enumerate(colors):
            f = fits[i]
            ax.loglog(res.tau, adev[:, i] / scale, color=c, lw=1.6,
                      label=f"{'xyz'[i]}: N = {f.density / dens_scale:.3g} {dens_unit}, "
                            f"B {'<=' if not f.flat_found else '='} "
                            f"{f.bias_instability / scale:.3g} {unit}, "
                            f"chi2/dof {f.fit.chi2_dof:.2g}")
            ax.loglog(res.tau, f.fit.model_adev(res.tau) / scale, color=c, ls=":", lw=1)
            for lo, hi in f.fit.bumps:
                ax.axvspan(lo, hi, color=c, alpha=0.08)
        ax.axvline(1.0, color="0.6", lw=0.8)
        ax.set_xlabel("averaging time tau [s]")
        ax.set_ylabel(f"Allan deviation [{unit}]")
        ax.set_title(f"{what}: dotted = IEEE Std 952 fit, shaded = bumps left out", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    fig.suptitle(title or f"overlapping Allan deviation ({res.duration_s:.0f} s at "
                          f"{res.rate_hz:g} Hz)" + ("" if res.static else " - TABLE TURNS"))
    save_png(fig, path, dpi=110)


__all__ = ["overlapping_adev", "tau_multipliers", "fit_noise", "NoiseFit", "AllanResult",
           "allan_of_log", "allan_of_pieces", "kalibr_yaml_text", "plot_allan", "FLICKER_FLOOR"]
