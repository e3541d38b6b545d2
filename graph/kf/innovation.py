"""Innovation consistency of the zero-velocity updates::

    NIS_j = r_j^T S_j^-1 r_j ~ chi2(m),    r_j = z_j - H x_j^-,   S_j = H P_j^- H^T + R

for a filter whose model describes the data, so the mean over ``J`` updates (or any window of
them) is ``chi2(m J) / J``. A mean above its band says the filter believes itself more precise
than its innovations show (a moving base, a warming bias, noise too small, arms ignored).
Windowed means (windows of :data:`WINDOW_S` or more, at most :data:`MAX_WINDOWS`, band
Bonferroni-corrected) catch a drift the whole log's mean averages away. A pass keeps the NIS as
sums over at most :data:`MAX_BLOCKS` blocks of updates (:class:`NisSums`).

Only a mean above its band makes the estimate untrusted (:func:`nis_notes`): the sigmas are then
too small. The zero-velocity noise ``R`` is a design floor the data do not hold, so a right
model's mean sits 1-3 % below ``m``; a mean below the band is reported, not noted.

Quantiles of ``chi2(k)`` by the Wilson-Hilferty approximation
``k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3`` (relative error below 2e-4 for ``k >= 300``), so that
the KF needs no scipy import.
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
#: most blocks a pass keeps (then pairs of blocks merge: the block length doubles)
MAX_BLOCKS = 4096


class NisSums:
    """Sums of the NIS over blocks of :attr:`block` consecutive updates (the last block may be
    shorter), fed chunk by chunk (:meth:`add`); when the blocks exceed :data:`MAX_BLOCKS`
    adjacent pairs merge and :attr:`block` doubles."""

    def __init__(self) -> None:
        self.block = 1
        self.full = np.zeros(0)          #: sums of the complete blocks
        self.tail_sum, self.tail_n = 0.0, 0
        self.updates = 0

    def add(self, nis: np.ndarray) -> None:
        """Append the NIS of the next updates, shape (J,)."""
        x = np.asarray(nis, dtype=float)
        self.updates += len(x)
        need = self.block - self.tail_n
        head, x = x[:need], x[need:]
        self.tail_sum += float(head.sum())
        self.tail_n += len(head)
        if self.tail_n < self.block:
            return
        k = len(x) // self.block
        new = [np.array([self.tail_sum]), x[:k * self.block].reshape(k, self.block).sum(axis=1)]
        rest = x[k * self.block:]
        self.full = np.concatenate([self.full, *new])
        self.tail_sum, self.tail_n = float(rest.sum()), len(rest)
        while len(self.full) > MAX_BLOCKS:
            if len(self.full) % 2:           # the odd block joins the tail (< twice the block)
                self.tail_sum += float(self.full[-1])
                self.tail_n += self.block
                self.full = self.full[:-1]
            self.full = self.full[0::2] + self.full[1::2]
            self.block *= 2

    def blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """(sums, update counts) of every block, shape (K,) each, the tail included."""
        n = np.full(len(self.full), float(self.block))
        if self.tail_n:
            return np.append(self.full, self.tail_sum), np.append(n, float(self.tail_n))
        return self.full.copy(), n

    @classmethod
    def of(cls, nis: np.ndarray) -> NisSums:
        """The sums of the updates ``nis`` (J,)."""
        s = cls()
        s.add(nis)
        return s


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


def nis_check(nis: NisSums, duration_s: float, dof: int = 3) -> NisCheck:
    """Check the NIS of a pass.

    Parameters
    ----------
    nis : NisSums
        The pass's NIS, ``r^T S^-1 r`` of each update, in block sums.
    duration_s : float
        Time of the last update [s] from the first sample (the updates are taken as evenly
        spread over it: window times to a fraction of an interval on a regular log).
    dof : int
        Measurement dimension.
    """
    sums, counts = nis.blocks()
    J = nis.updates
    if J == 0:
        raise ValueError("no updates to check")
    n_win = int(max(1, min(MAX_WINDOWS, duration_s // WINDOW_S, J // MIN_WINDOW_UPDATES,
                           len(sums))))
    edges = np.linspace(0, len(sums), n_win + 1).round().astype(int)
    w_sum = np.add.reduceat(sums, edges[:-1])
    w_n = np.add.reduceat(counts, edges[:-1])
    w_t = duration_s * np.cumsum(w_n) / J
    return NisCheck(float(sums.sum() / J), dof, J, mean_band(dof, J), duration_s / n_win,
                    tuple(float(t) for t in w_t), tuple(float(m) for m in w_sum / w_n),
                    mean_band(dof, int(w_n.min()), (1.0 - LEVEL) / n_win))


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


__all__ = ["NisCheck", "NisSums", "chi2_quantile", "mean_band", "nis_check", "nis_notes"]
