"""Overlapping Allan deviation of IMU rate data and the noise densities it reveals::

    x_k = dt sum_{j<k} y_j,   sigma^2(m dt) = sum_k (x_{k+2m} - 2 x_{k+m} + x_k)^2
                                              / (2 (m dt)^2 (N + 1 - 2m))

(IEEE Std 952 / 1554, same estimator as ``allantools.oadev`` with frequency data). On a
log-log plot white rate noise of density ``N`` falls as ``N / sqrt(tau)`` (read ``N`` at
``tau = 1 s`` on the -1/2 slope fit), bias instability ``B`` is the flat minimum
``sigma_min = B sqrt(2 ln 2 / pi)``, and a bias random walk of density ``K`` rises as
``K sqrt(tau / 3)`` (+1/2 slope). Interval-mean samples
(conventions) give the continuous-time ADEV exactly at ``tau = m dt``.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from northfinder.factors.imu_noise import FLICKER_FLOOR

#: local slope windows of the fits
WHITE_SLOPE = (-0.75, -0.3)
RW_SLOPE = (0.25, 0.75)
#: independent averaging intervals a point needs to count in a slope region or the minimum
MIN_CYCLES = 8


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
    """Noise terms of one axis read off its Allan deviation (unit u of the rate data).

    Attributes
    ----------
    white : float
        White noise density [u/sqrt(Hz)] = ADEV at 1 s on the -1/2 fit.
    bias_instability : float
        ``sigma_min / 0.664`` [u]; an upper bound when ``flat_found`` is False.
    tau_min_s : float
        Tau of the minimum [s].
    random_walk : float
        Bias random walk density [u/s/sqrt(Hz)] from the +1/2 fit; an upper bound when
        ``rw_found`` is False.
    flat_found, rw_found : bool
        Whether a minimum inside the tau range / a +1/2 slope region was seen.
    white_tau_s : (float, float)
        Tau range used by the white-noise fit [s].
    """

    white: float
    bias_instability: float
    tau_min_s: float
    random_walk: float
    flat_found: bool
    rw_found: bool
    white_tau_s: tuple[float, float]
    rw_tau_s: tuple[float, float] | None = None


def _local_slope(tau: np.ndarray, a: np.ndarray) -> np.ndarray:
    lt, la = np.log(tau), np.log(np.maximum(a, 1e-300))
    s = np.gradient(la, lt) if len(tau) > 1 else np.zeros_like(lt)
    if len(s) >= 3:  # 3-point moving average against estimator scatter
        s = np.convolve(np.pad(s, 1, mode="edge"), np.ones(3) / 3.0, mode="valid")
    return s


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """Half-open index range of the longest run of True (0, 0 if none)."""
    best, start, b0 = (0, 0), None, 0
    for i, v in enumerate(np.append(mask, False)):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    del b0
    return best


def fit_noise(tau: np.ndarray, adev: np.ndarray, n_terms: np.ndarray | None = None) -> NoiseFit:
    """Read white noise, bias instability and random walk off one Allan deviation curve.

    Parameters
    ----------
    tau : ndarray, shape (K,)
        Averaging times [s], increasing.
    adev : ndarray, shape (K,)
        Allan deviation [u].
    n_terms : ndarray, shape (K,), optional
        Terms behind each value; points with fewer than ``MIN_CYCLES`` independent averaging
        intervals are not used for slope regions or the minimum.
    """
    tau = np.asarray(tau, float)
    a = np.asarray(adev, float)
    if tau.shape != a.shape or tau.ndim != 1 or len(tau) < 2:
        raise ValueError("tau and adev must be 1-D arrays of equal length >= 2")
    if n_terms is None:
        reliable = np.ones(len(tau), bool)
    else:  # at least MIN_CYCLES independent averaging intervals behind the value
        reliable = np.asarray(n_terms) >= MIN_CYCLES * tau / tau[0]
        reliable[0] = True
    slope = _local_slope(tau, a)
    # the flat minimum: where the slope first turns non-negative (reliable points), else the
    # smallest reliable value
    up = np.nonzero((slope >= 0.0) & reliable)[0]
    ar = np.where(reliable, a, np.inf)
    if up.size:
        lo, hi = max(0, up[0] - 2), min(len(a), up[0] + 3)
        i_min = lo + int(np.argmin(ar[lo:hi]))
    else:
        i_min = int(np.argmin(ar))
    flat = bool(up.size > 0)
    # white noise: the -1/2 region before the minimum (at least the first point)
    wmask = (slope >= WHITE_SLOPE[0]) & (slope <= WHITE_SLOPE[1]) & reliable
    wmask[i_min + 1:] = False
    w0, w1 = _longest_run(wmask)
    if w1 - w0 < 1:
        w0, w1 = 0, 1
    sel = slice(w0, w1)
    white = float(np.exp(np.mean(np.log(a[sel]) + 0.5 * np.log(tau[sel]))))
    bias_inst = float(a[i_min] / FLICKER_FLOOR)
    # random walk: a +1/2 region after the minimum, at least 3 points; the white part removed
    rmask = (slope >= RW_SLOPE[0]) & (slope <= RW_SLOPE[1]) & reliable
    rmask[:i_min] = False
    r0, r1 = _longest_run(rmask)
    if r1 - r0 >= 3:
        sel = slice(r0, r1)
        k2 = 3.0 * (a[sel] ** 2 - white ** 2 / tau[sel]) / tau[sel]
        wts = tau[0] / tau[sel]
        if n_terms is not None:
            wts = wts * np.asarray(n_terms)[sel]
        if np.sum(wts * k2) > 0:  # variance-domain mean weighted by independent intervals
            rw = float(math.sqrt(np.sum(wts * k2) / np.sum(wts)))
            return NoiseFit(white, bias_inst, float(tau[i_min]), rw, flat, True,
                            (float(tau[w0]), float(tau[w1 - 1])),
                            (float(tau[r0]), float(tau[r1 - 1])))
    # upper bound: a random walk larger than this would lift the longest reliable tau
    j = int(np.nonzero(reliable)[0][-1]) if reliable.any() else len(tau) - 1
    rw_bound = float(a[j] * math.sqrt(3.0 / tau[j]))
    return NoiseFit(white, bias_inst, float(tau[i_min]), rw_bound, flat, False,
                    (float(tau[w0]), float(tau[w1 - 1])))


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
        """Kalibr noise keys (axis means, SI) plus bias instabilities, and for each random walk
        whether it is only an upper bound (some axis showed no +1/2 slope)."""
        def mean(fits: Iterable[NoiseFit], attr: str) -> float:
            return float(np.mean([getattr(f, attr) for f in fits]))

        return {
            "gyroscope_noise_density": mean(self.gyro_fits, "white"),
            "accelerometer_noise_density": mean(self.accel_fits, "white"),
            "gyroscope_random_walk": mean(self.gyro_fits, "random_walk"),
            "accelerometer_random_walk": mean(self.accel_fits, "random_walk"),
            "gyroscope_bias_instability": mean(self.gyro_fits, "bias_instability"),
            "accelerometer_bias_instability": mean(self.accel_fits, "bias_instability"),
            "gyroscope_random_walk_is_upper_bound": not all(f.rw_found for f in self.gyro_fits),
            "accelerometer_random_walk_is_upper_bound":
                not all(f.rw_found for f in self.accel_fits),
        }

    def to_json_dict(self) -> dict[str, Any]:
        """Everything, SI, with per-axis fits and the curves."""
        def fits(fs: tuple[NoiseFit, ...], unit: str, rw_unit: str) -> dict[str, Any]:
            return {
                f"noise_density_{unit}": [f.white for f in fs],
                f"bias_instability_{unit.split('_')[0]}": [f.bias_instability for f in fs],
                f"random_walk_{rw_unit}": [f.random_walk for f in fs],
                "random_walk_is_upper_bound": [not f.rw_found for f in fs],
                "bias_instability_is_upper_bound": [not f.flat_found for f in fs],
                "tau_of_minimum_s": [f.tau_min_s for f in fs],
                "white_fit_tau_s": [list(f.white_tau_s) for f in fs],
            }

        from northfinder.graph.schema import VERSIONS

        return {
            "schema_version": VERSIONS["allan"],
            "kalibr": self.kalibr(),
            "gyroscope": fits(self.gyro_fits, "radps_rthz", "radps2_rthz"),
            "accelerometer": fits(self.accel_fits, "mps2_rthz", "mps3_rthz"),
            "rate_hz": self.rate_hz, "duration_s": self.duration_s, "static": self.static,
            "decimate": self.decimate,
            "tau_s": self.tau.tolist(), "gyro_adev_radps": self.gyro_adev.tolist(),
            "accel_adev_mps2": self.accel_adev.tolist(), "n_terms": self.n_terms.tolist(),
            "notes": list(self.notes),
        }


def allan_of_log(log: Any, per_decade: int = 10, progress: Any = None) -> AllanResult:
    """Allan deviation and noise fits of every channel of an :class:`~factors.imu_log.ImuLog`.

    The stamps must be uniform (the ADEV assumes it); a turning table is reported in ``notes``.
    """
    from northfinder.factors.units import DEG

    if log.n < 100:
        raise ValueError(f"the log has {log.n} samples: too few for an Allan deviation")
    dt = np.diff(log.t)
    rate = 1.0 / float(np.median(dt))
    notes = []
    jitter = float(np.max(np.abs(dt * rate - 1.0)))
    if jitter > 0.05:
        notes.append(f"sample spacing varies by up to {100 * jitter:.0f} %: the Allan deviation "
                     "assumes uniform sampling (gaps bias it)")
    if log.has_encoder:
        swing = float(np.ptp(np.unwrap(log.theta_encoder)))
    else:  # z-gyro angle with its mean rate (earth rate, bias) removed
        wz = log.omega_ib_b[:, 2]
        swing = float(np.ptp(np.cumsum((wz - wz.mean()) * float(dt.mean()))))
    static = swing < 1.0 * DEG
    if not static:
        notes.append("the table turns during this log: the Allan deviation contains the motion; "
                     "record a static log for the noise densities")
    Y = np.concatenate([log.omega_ib_b, log.f_ib_b], axis=1)
    return _fit_all(Y, rate, 1, log.duration_s, static, notes, per_decade, progress)


def _fit_all(Y: np.ndarray, rate_hz: float, decimate: int, duration_s: float, static: bool,
             notes: list[str], per_decade: int, progress: Any) -> AllanResult:
    """ADEV of the (decimated) six channels ``Y`` (N, 6) at ``rate_hz / decimate`` and fits."""
    m = tau_multipliers(len(Y), per_decade)
    tau, adev, terms = overlapping_adev(Y, rate_hz / decimate, m, progress)
    g = tuple(fit_noise(tau, adev[:, i], terms) for i in range(3))
    a = tuple(fit_noise(tau, adev[:, 3 + i], terms) for i in range(3))
    if not all(f.rw_found for f in g + a):
        notes.append("no +1/2 slope within the log for some axes: their random walk is an upper "
                     "bound from the longest tau (record longer for a measurement)")
    return AllanResult(tau, adev[:, :3].copy(), adev[:, 3:].copy(), terms, g, a, rate_hz,
                       duration_s, static, tuple(notes), decimate)


class _BlockMeans:
    """Streaming block means of N samples of the six channels, and the checks of allan_of_log.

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
    """:func:`allan_of_log` of a log streamed piece by piece (e.g. from ``iter_log``).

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
    With ``decimate = 1`` the numbers equal :func:`allan_of_log` of the whole log to
    round-off.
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
    ub_g = "  # upper bound (no +1/2 slope seen)" if k["gyroscope_random_walk_is_upper_bound"] \
        else ""
    ub_a = "  # upper bound (no +1/2 slope seen)" \
        if k["accelerometer_random_walk_is_upper_bound"] else ""
    return (
        f"# IMU noise model from the overlapping Allan deviation of {source}\n"
        f"# ({res.duration_s:.0f} s at {res.rate_hz:g} Hz; axis means; SI units). Written by\n"
        "# 'northfinder allan'; usable as 'northfinder smooth --imu FILE'.\n"
        f"name: {name!r}\n"
        f"rostopic: {imu_topic}\n"
        f"update_rate: {res.rate_hz:.6g}  # [Hz]\n"
        f"gyroscope_noise_density: {k['gyroscope_noise_density']:.6e}  # [rad/s/sqrt(Hz)]\n"
        f"accelerometer_noise_density: {k['accelerometer_noise_density']:.6e}  "
        "# [m/s^2/sqrt(Hz)]\n"
        f"gyroscope_random_walk: {k['gyroscope_random_walk']:.6e}  # [rad/s^2/sqrt(Hz)]{ub_g}\n"
        f"accelerometer_random_walk: {k['accelerometer_random_walk']:.6e}  "
        f"# [m/s^3/sqrt(Hz)]{ub_a}\n"
        "gyroscope_random_walk_is_upper_bound: "
        f"{str(k['gyroscope_random_walk_is_upper_bound']).lower()}\n"
        "accelerometer_random_walk_is_upper_bound: "
        f"{str(k['accelerometer_random_walk_is_upper_bound']).lower()}\n"
        "# bias instability: IEEE Std 952's B (the Allan floor is 0.664 B); sets the step of\n"
        "# 'smooth --bias-segment-s' (factors.imu_noise)\n"
        f"gyroscope_bias_instability: {k['gyroscope_bias_instability']:.6e}  # [rad/s]\n"
        f"accelerometer_bias_instability: {k['accelerometer_bias_instability']:.6e}  "
        "# [m/s^2]\n")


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
                      label=f"{'xyz'[i]}: N = {f.white / dens_scale:.3g} {dens_unit}, "
                            f"B {'<=' if not f.flat_found else '='} "
                            f"{f.bias_instability / scale:.3g} {unit}")
            tt = res.tau[res.tau <= max(f.white_tau_s[1] * 10, 1.0)]
            ax.loglog(tt, f.white / np.sqrt(tt) / scale, color=c, ls=":", lw=1)
            if f.rw_found:
                tr = res.tau[res.tau >= f.tau_min_s]
                ax.loglog(tr, f.random_walk * np.sqrt(tr / 3.0) / scale, color=c, ls="--", lw=1)
            ax.plot([f.tau_min_s], [f.bias_instability * FLICKER_FLOOR / scale], "o", color=c,
                    ms=5)
        ax.axvline(1.0, color="0.6", lw=0.8)
        ax.set_xlabel("averaging time tau [s]")
        ax.set_ylabel(f"Allan deviation [{unit}]")
        ax.set_title(f"{what}: dotted -1/2 fit (N at tau = 1 s), o = minimum"
                     + (", dashed +1/2 fit" if any(f.rw_found for f in fits) else ""), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    fig.suptitle(title or f"overlapping Allan deviation ({res.duration_s:.0f} s at "
                          f"{res.rate_hz:g} Hz)" + ("" if res.static else " - TABLE TURNS"))
    save_png(fig, path, dpi=110)


__all__ = ["overlapping_adev", "tau_multipliers", "fit_noise", "NoiseFit", "AllanResult",
           "allan_of_log", "allan_of_pieces", "kalibr_yaml_text", "plot_allan", "FLICKER_FLOOR"]
