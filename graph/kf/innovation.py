"""Innovation consistency of the zero-velocity updates::

    NIS_j = r_j^T S_j^-1 r_j ~ chi2(m),    r_j = z_j - H x_j^-,   S_j = H P_j^- H^T + R

for a filter whose model (dynamics, process and measurement noise) describes the data: the
innovations of that filter are white, so the mean over ``J`` updates is ``chi2(m J) / J`` (mean
``m``), and so is the mean over any window of them. A mean above its band says the filter
believes itself more precise than its innovations show (a moving base, a bias that warms up,
noise densities too small, arms ignored), below it that the noise model is too pessimistic;
either way the reported covariance is not that of the estimate. The windowed means (the log cut
into windows of :data:`WINDOW_S` or more, at most :data:`MAX_WINDOWS`) catch a drift that the
whole log's mean averages away; their band is Bonferroni-corrected for the number of windows.

Only a mean above its band makes the estimate untrusted (:func:`nis_notes`): the sigmas are then
too small. The zero-velocity measurement noise ``R`` is a floor of the filter's design (the
table-axis point does not move, so the data hold no such noise), and it alone holds the mean of
a filter whose noise model is right 1-3 % below ``m`` (2.91-2.95 for 3 measured on 600-1800 s
navigation-grade simulations), below the lower edge of a long log's band: a mean below the band
says the sigmas are conservative, and is reported, not noted.

Quantiles of ``chi2(k)`` by the Wilson-Hilferty cube-root normal approximation
``k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3`` (relative error below 2e-4 for ``k >= 300`` down to the
0.1 % tails; every band here has ``k >= 3 * MIN_WINDOW_UPDATES``), so that the KF needs no scipy
import.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist
from typing import Any

import numpy as np

#: two-sided level of the bands
LEVEL = 0.95
#: shortest window of the windowed check [s]
WINDOW_S = 60.0
#: at most this many windows (longer logs get longer windows)
MAX_WINDOWS = 30
#: fewest updates in a window (shorter logs have fewer windows, at least one)
MIN_WINDOW_UPDATES = 100


def chi2_quantile(p: float, k: float) -> float:
    """Quantile ``p`` of ``chi2(k)`` (Wilson-Hilferty; see the module docstring)."""
    z = NormalDist().inv_cdf(p)
    h = 2.0 / (9.0 * k)
    return float(k * max(1.0 - h + z * math.sqrt(h), 0.0) ** 3)


def mean_band(dof: int, n: int, alpha: float = 1.0 - LEVEL) -> tuple[float, float]:
    """Two-sided ``1 - alpha`` band of the mean of ``n`` independent ``chi2(dof)`` values."""
    k = dof * n
    return chi2_quantile(alpha / 2.0, k) / n, chi2_quantile(1.0 - alpha / 2.0, k) / n


@dataclass(frozen=True)
class NisCheck:
    """The NIS of a pass against its bands.

    Attributes
    ----------
    mean : float
        Time-averaged NIS over every update.
    dof : int
        Measurement dimension (the NIS's expected mean).
    updates : int
        Number of updates.
    band : (float, float)
        :data:`LEVEL` band of ``mean``.
    window_s : float
        Window length [s] of the windowed means.
    window_t_s : tuple of float
        End time of each window [s].
    window_mean : tuple of float
        Mean NIS of each window.
    window_band : (float, float)
        Band of one window's mean, Bonferroni-corrected over the windows (so that all of them
        lie inside at level :data:`LEVEL` when the model fits).
    """

    mean: float
    dof: int
    updates: int
    band: tuple[float, float]
    window_s: float
    window_t_s: tuple[float, ...]
    window_mean: tuple[float, ...]
    window_band: tuple[float, float]

    @property
    def in_band(self) -> bool:
        """The whole log's mean lies inside its band."""
        return self.band[0] <= self.mean <= self.band[1]

    @property
    def windows_out(self) -> int:
        """Windows whose mean lies outside the window band."""
        lo, hi = self.window_band
        return sum(not lo <= m <= hi for m in self.window_mean)

    @property
    def windows_above(self) -> int:
        """Windows whose mean lies above the window band."""
        return sum(m > self.window_band[1] for m in self.window_mean)

    @property
    def too_large(self) -> bool:
        """The whole log's mean or any window's lies above its band: the filter's covariance
        is smaller than its innovations show."""
        return self.mean > self.band[1] or self.windows_above > 0

    def to_json(self) -> dict[str, Any]:
        """The check as JSON values (``extra["nis"]``)."""
        return {"mean": self.mean, "dof": self.dof, "updates": self.updates,
                "band": list(self.band), "level": LEVEL, "window_s": self.window_s,
                "window_t_s": list(self.window_t_s), "window_mean": list(self.window_mean),
                "window_band": list(self.window_band), "windows_out": self.windows_out,
                "windows_above": self.windows_above, "too_large": self.too_large}


def nis_check(nis: np.ndarray, t_end: np.ndarray, dof: int = 3) -> NisCheck:
    """Check the per-update NIS of a pass.

    Parameters
    ----------
    nis : ndarray, shape (J,)
        Each update's ``r^T S^-1 r``.
    t_end : ndarray, shape (J,)
        Each update's time [s] (from the first sample).
    dof : int
        Measurement dimension.
    """
    nis, t_end = np.asarray(nis, float), np.asarray(t_end, float)
    J = len(nis)
    if J == 0:
        raise ValueError("no updates to check")
    duration = float(t_end[-1])
    n_win = int(max(1, min(MAX_WINDOWS, duration // WINDOW_S, J // MIN_WINDOW_UPDATES)))
    edges = np.linspace(0, J, n_win + 1).round().astype(int)
    w_mean = tuple(float(nis[a:b].mean()) for a, b in zip(edges[:-1], edges[1:], strict=True))
    w_t = tuple(float(t_end[b - 1]) for b in edges[1:])
    n_min = int(np.diff(edges).min())
    return NisCheck(float(nis.mean()), dof, J, mean_band(dof, J), duration / n_win, w_t,
                    w_mean, mean_band(dof, n_min, (1.0 - LEVEL) / n_win))


def nis_notes(check: NisCheck) -> list[str]:
    """The note of a NIS above its band (the whole log's or any window's), else none (see the
    module docstring for the lower side)."""
    if not check.too_large:
        return []
    lo, hi = check.band
    where = ("" if not check.windows_above else
             f"; {check.windows_above} of {len(check.window_mean)} windows of "
             f"{check.window_s:.0f} s above {check.window_band[1]:.3g}, up to "
             f"{max(check.window_mean):.3g}")
    return [f"the zero-velocity innovations do not fit the filter's model (mean NIS "
            f"{check.mean:.3g} for {check.dof}, {LEVEL:.0%} band [{lo:.3g}, {hi:.3g}]{where}): "
            "the base moved, a bias drifted, or the IMU noise model is wrong; the estimate "
            "and its sigma are not to be trusted"]


__all__ = ["NisCheck", "chi2_quantile", "mean_band", "nis_check", "nis_notes"]
