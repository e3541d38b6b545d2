"""The in-memory IMU log: plain numpy arrays, SI units, seconds from the first sample.

Sample ``k`` stamped ``t[k]`` holds the mean of each sensor's output over ``(t[k-1], t[k]]``
(``interval_mean=True``, the default) or the instantaneous value at ``t[k]``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: a step longer than this many sample periods is a dropout of ``round(dt / T) - 1`` samples
GAP_FACTOR = 1.5
#: dropouts of up to this many missing samples are bridged; longer ones are gaps
MAX_BRIDGE_SAMPLES = 5


def gap_steps(dt: np.ndarray, period_s: float, max_bridge: int = MAX_BRIDGE_SAMPLES) -> np.ndarray:
    """Which sample steps are gaps, the one rule of the validator, the factor graph and the KF.

    Parameters
    ----------
    dt : ndarray, shape (M,)
        Steps between consecutive stamps [s].
    period_s : float
        The sample period [s].
    max_bridge : int
        Dropouts of up to this many missing samples are not gaps.

    Returns
    -------
    ndarray of bool, shape (M,)
        True where the step is longer than ``GAP_FACTOR`` periods and misses more than
        ``max_bridge`` samples.
    """
    dt = np.asarray(dt, dtype=float)
    return (dt > GAP_FACTOR * period_s) & (np.rint(dt / period_s) - 1 > max_bridge)


@dataclass(frozen=True)
class ImuLog:
    """A turntable IMU log.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample stamps [s] from the first sample (``t[0] == 0``), strictly increasing.
    omega_ib_b : ndarray, shape (N, 3)
        Gyro output [rad/s].
    f_ib_b : ndarray, shape (N, 3)
        Accelerometer output, specific force [m/s^2].
    t_encoder, theta_encoder : ndarray, shape (M,), optional
        Encoder stamps [s] (same time origin as ``t``) and table angle ``theta`` [rad].
    interval_mean : bool
        True when samples are interval means (conventions), False for instantaneous samples.
    site : dict
        ``latitude_deg``, ``height_m`` and optionally ``imu`` (a dict of Kalibr noise keys and
        ``model``), as stored in the MCAP metadata ``northfinder.site``.
    truth : dict or None
        Simulator truth (metadata ``northfinder.truth``); estimators never read it.
    t0_ns : int
        Absolute time of the first sample [ns] (MCAP log time).
    """

    t: np.ndarray
    omega_ib_b: np.ndarray
    f_ib_b: np.ndarray
    t_encoder: np.ndarray | None = None
    theta_encoder: np.ndarray | None = None
    interval_mean: bool = True
    site: dict[str, Any] = field(default_factory=dict)
    truth: dict[str, Any] | None = None
    t0_ns: int = 0

    def __post_init__(self) -> None:
        n = len(self.t)
        if self.omega_ib_b.shape != (n, 3) or self.f_ib_b.shape != (n, 3):
            raise ValueError(
                f"IMU arrays must be (N, 3) with N = len(t) = {n}; got "
                f"{self.omega_ib_b.shape} and {self.f_ib_b.shape}")
        if (self.t_encoder is None) != (self.theta_encoder is None):
            raise ValueError("t_encoder and theta_encoder must be given together")
        if (self.t_encoder is not None and self.theta_encoder is not None
                and len(self.t_encoder) != len(self.theta_encoder)):
            raise ValueError("t_encoder and theta_encoder differ in length")

    @property
    def n(self) -> int:
        """Number of IMU samples."""
        return len(self.t)

    @property
    def has_encoder(self) -> bool:
        """True when an encoder channel with at least two samples is present."""
        return self.t_encoder is not None and len(self.t_encoder) >= 2

    @property
    def duration_s(self) -> float:
        """Time from first to last sample [s]."""
        return float(self.t[-1] - self.t[0]) if self.n else 0.0

    @property
    def rate_hz(self) -> float:
        """Nominal sample rate [Hz] from the median stamp spacing."""
        if self.n < 2:
            return 0.0
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def latitude_rad(self) -> float:
        """Site latitude [rad] from ``site['latitude_deg']``."""
        return float(np.deg2rad(float(self.site["latitude_deg"])))

    @property
    def height_m(self) -> float:
        """Site height [m] (0 when absent)."""
        return float(self.site.get("height_m", 0.0))

    def slice_time(self, t_start: float, t_end: float) -> ImuLog:
        """Samples with ``t_start <= t < t_end`` (and the encoder samples in that span)."""
        m = (self.t >= t_start) & (self.t < t_end)
        te = th = None
        if self.t_encoder is not None and self.theta_encoder is not None:
            me = (self.t_encoder >= t_start - 1.0) & (self.t_encoder < t_end + 1.0)
            te, th = self.t_encoder[me], self.theta_encoder[me]
        return ImuLog(self.t[m], self.omega_ib_b[m], self.f_ib_b[m], te, th,
                      self.interval_mean, self.site, self.truth, self.t0_ns)


def concat_logs(pieces: list[ImuLog]) -> ImuLog:
    """One ImuLog of consecutive pieces of one log (same time origin; the first piece's
    metadata; ``t_encoder`` None when no piece has one). Empty pieces are skipped."""
    full = [p for p in pieces if p.n] or pieces[-1:]
    first = full[0]
    enc = [p for p in full if p.t_encoder is not None]
    te = np.concatenate([p.t_encoder for p in enc]) if enc else None
    th = np.concatenate([p.theta_encoder for p in enc]) if enc else None
    return ImuLog(t=np.concatenate([p.t for p in full]),
                  omega_ib_b=np.concatenate([p.omega_ib_b for p in full]),
                  f_ib_b=np.concatenate([p.f_ib_b for p in full]), t_encoder=te,
                  theta_encoder=th, interval_mean=first.interval_mean, site=first.site,
                  truth=first.truth, t0_ns=first.t0_ns)
