"""IEEE Std 952-1997 noise terms fitted to an Allan variance by weighted least squares::

    sigma^2(tau) = 3 Q^2 / tau^2 + N^2 / tau + (2 ln 2 / pi) B^2 + K^2 tau / 3 + R^2 tau^2 / 2

(quantisation ``Q`` [u s], angle / velocity random walk ``N`` [u/sqrt(Hz)], bias instability
``B`` [u], rate random walk ``K`` [u/s/sqrt(Hz)], rate ramp ``R`` [u/s]; u the rate unit). The
unknowns ``c = (Q^2, N^2, B^2, K^2, R^2) >= 0`` enter linearly, so the fit is a bounded linear
least squares in the variance domain. No term may lift the curve above the 99.9 % upper
confidence bound of its value at any used tau, so a curve that holds more than the five terms
(a moving base) is not fitted by trading terms. Each tau is weighted by the relative standard
deviation ``sqrt(2 / (M - 1))`` of a variance from ``M = floor(T / tau)`` clusters.

Sinusoids (dither residual, a pump, sway) add ``A^2 sin^4(pi f tau) / (pi f tau)^2``, a bump
that peaks at ``tau ~ 0.37 / f``; the five power laws never make a local maximum, so each one
is dropped from the start of its rise to a decade past its peak, with the adjoining taus
(within :data:`EXTEND`) that lie :data:`BUMP_SIGMA` standard deviations above the model (refit
until stable): the minimum next to a bump is never read as a bias-instability floor.

The covariance of ``c`` is that of the weighted fit scaled by its reduced chi-square (when
above 1) and by the correlation of overlapping estimates at neighbouring taus (about
:data:`INDEPENDENT_PER_DECADE` independent values per decade). A term whose 95 % interval
reaches zero is not resolved by the log: its upper bound is reported instead.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear
from scipy.stats import chi2

#: the model's basis functions at tau [s], columns for (Q^2, N^2, B^2, K^2, R^2)
TERM_NAMES = ("quantisation", "random_walk", "bias_instability", "rate_random_walk", "rate_ramp")
#: B^2 coefficient of the flat floor: (2 ln 2 / pi)
FLOOR = 2.0 * math.log(2.0) / math.pi
#: taus above the model by more than this many of their standard deviations next to a dropped
#: bump are dropped too
BUMP_SIGMA = 3.0
#: a rise of the ADEV by more than this ratio before its local maximum marks a bump
BUMP_RISE = 1.10
#: a dropped range grows by at most this factor of tau on either side
EXTEND = 3.0
#: about this many statistically independent Allan values per decade of tau
INDEPENDENT_PER_DECADE = 1.5
#: 95 % two-sided normal quantile
Z95 = 1.959963984540054
#: a term's cap is the 1 - CAP_P upper confidence bound of the Allan variance at each tau
CAP_P = 0.001
#: fewest independent clusters a tau needs to enter the fit
MIN_CLUSTERS = 3


def basis(tau: np.ndarray) -> np.ndarray:
    """Design matrix ``(K, 5)``: ``3/tau^2, 1/tau, 2 ln2/pi, tau/3, tau^2/2``."""
    t = np.asarray(tau, float)
    return np.column_stack([3.0 / t**2, 1.0 / t, np.full_like(t, FLOOR), t / 3.0, t**2 / 2.0])


@dataclass(frozen=True)
class Term:
    """One fitted IEEE term: value and 95 % interval (unit of the term).

    ``resolved`` is False when the interval reaches zero; ``value`` is then the fit (possibly 0)
    and ``hi`` the upper bound.
    """

    value: float
    lo: float
    hi: float
    resolved: bool


@dataclass(frozen=True)
class Ieee952Fit:
    """The five terms of one axis, the taus used and the dropped (bump) ranges.

    Attributes
    ----------
    terms : dict of str to Term
        Keyed by :data:`TERM_NAMES`.
    used : ndarray of bool, shape (K,)
        Taus that entered the fit.
    bumps : tuple of (float, float)
        Dropped tau ranges [s] (sinusoidal bumps).
    chi2_dof : float
        Reduced chi-square of the fit over the used taus (about 1 for a curve the model explains).
    """

    terms: dict[str, Term]
    used: np.ndarray
    bumps: tuple[tuple[float, float], ...]
    chi2_dof: float

    def model_adev(self, tau: np.ndarray) -> np.ndarray:
        """The fitted model's Allan deviation at ``tau``."""
        c = np.array([self.terms[n].value ** 2 for n in TERM_NAMES])
        return np.sqrt(basis(tau) @ c)


def clusters(tau: np.ndarray, duration_s: float) -> np.ndarray:
    """Independent clusters ``floor(T / tau)`` behind each tau."""
    return np.floor(duration_s / np.asarray(tau, float) + 1e-9)


def _bump_seeds(tau: np.ndarray, adev: np.ndarray, ok: np.ndarray, M: np.ndarray
                ) -> list[tuple[int, int]]:
    """Index ranges [i0, i1) from just after the start of a rise to one decade past its peak.

    A peak counts when the curve rises to it and falls after it by more than
    :data:`BUMP_RISE` and by more than 3 standard deviations of the peak's Allan deviation
    (``1 / sqrt(2 (M - 1))`` relative), so the scatter of the long taus is no bump.
    """
    out = []
    idx = np.nonzero(ok)[0]
    a = adev[idx]
    j = 1
    while j < len(a) - 1:
        if a[j] >= a[j - 1] and a[j] > a[j + 1]:            # a local maximum
            s = j
            while s > 0 and a[s - 1] <= a[s]:
                s -= 1
            e = j
            while e + 1 < len(a) and a[e + 1] < a[e]:
                e += 1
            need = max(BUMP_RISE, 1.0 + 3.0 / math.sqrt(2.0 * max(M[idx[j]] - 1.0, 1.0)))
            if a[j] > need * a[s] and a[j] > need * a[e]:
                i0 = int(idx[s]) + 1
                i1 = int(np.searchsorted(tau, tau[idx[j]] * 10.0, side="right"))
                out.append((i0, i1))
                j = max(j + 1, int(np.searchsorted(idx, i1)))
                continue
        j += 1
    return out


def _near(tau: np.ndarray, dropped: np.ndarray) -> np.ndarray:
    """Taus within a factor :data:`EXTEND` of a dropped one."""
    out = np.zeros(len(tau), bool)
    for t in tau[dropped]:
        out |= (tau >= t / EXTEND) & (tau <= t * EXTEND)
    return out


def _solve(A: np.ndarray, y: np.ndarray, w_sd: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """Weighted least squares with ``0 <= c <= ub``."""
    res = lsq_linear(A / w_sd[:, None], y / w_sd, bounds=(np.zeros(len(ub)), ub),
                     method="bvls")
    return np.maximum(np.asarray(res.x, float), 0.0)


def _upper_bounds(A: np.ndarray, y: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """Largest coefficient of each term that lifts no used tau above the one-sided
    ``1 - CAP_P`` upper confidence bound of its Allan variance (chi-square with ``M - 1``
    degrees of freedom): a term cannot exceed the curve anywhere."""
    dof = np.maximum(2.0 / rel**2, 1.0)
    cap = y * dof / chi2.ppf(CAP_P, dof)
    return np.min(cap[:, None] / A, axis=0)


def fit_ieee952(tau: np.ndarray, adev: np.ndarray, duration_s: float,
                per_decade: float | None = None) -> Ieee952Fit:
    """Fit the five IEEE Std 952 terms to one Allan deviation curve (see the module docstring).

    Parameters
    ----------
    tau : ndarray, shape (K,)
        Averaging times [s], increasing.
    adev : ndarray, shape (K,)
        Allan deviation [u].
    duration_s : float
        Length of the data [s] (sets the clusters behind each tau).
    per_decade : float, optional
        Taus per decade (default: from ``tau``), for the correlation of neighbours.
    """
    tau = np.asarray(tau, float)
    a = np.asarray(adev, float)
    M = clusters(tau, duration_s)
    ok = (M >= MIN_CLUSTERS) & np.isfinite(a) & (a > 0)
    if ok.sum() < 3:
        raise ValueError("fewer than 3 averaging times with enough independent clusters: "
                         "record a longer log")
    A = basis(tau)
    y = a**2
    rel = np.sqrt(2.0 / np.maximum(M - 1.0, 1.0))          # relative sd of each Allan variance
    used = ok.copy()
    seeds = _bump_seeds(tau, a, ok, M)
    for i0, i1 in seeds:
        used[i0:i1] = False
    if used.sum() < 3:                                      # everything looks like a bump
        used = ok.copy()
    ref = y.copy()
    for _ in range(20):
        ub = _upper_bounds(A[used], y[used], rel[used])
        c = _solve(A[used], y[used], (ref * rel)[used], ub)
        model = A @ c
        z = (y - model) / (ref * rel)
        grow = used.copy()
        reach = _near(tau, ok & ~used)
        for i in range(len(tau)):                   # extend dropped ranges while far above
            if ok[i] and used[i] and reach[i] and z[i] > BUMP_SIGMA and (
                    (i > 0 and ok[i - 1] and not used[i - 1])
                    or (i + 1 < len(tau) and ok[i + 1] and not used[i + 1])):
                grow[i] = False
        if grow.sum() < 3 or np.array_equal(grow, used):
            break
        used = grow
    ub = _upper_bounds(A[used], y[used], rel[used])
    for _ in range(3):      # weights from the model: a low scatter must not weigh more
        c = _solve(A[used], y[used], (ref * rel)[used], ub)
        ref = np.maximum(A @ c, 0.1 * y)
    Aw = A[used] / (ref * rel)[used][:, None]
    r = (y[used] - A[used] @ c) / (ref * rel)[used]
    dof = max(1, int(used.sum()) - int(np.count_nonzero(c)))
    chi2_dof = float(r @ r) / dof
    if per_decade is None:
        per_decade = (len(tau) - 1) / max(np.log10(tau[-1] / tau[0]), 1e-9)
    inflate = max(1.0, chi2_dof) * max(1.0, per_decade / INDEPENDENT_PER_DECADE)
    cov = np.linalg.pinv(Aw.T @ Aw) * inflate
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    terms = {}
    for k, name in enumerate(TERM_NAMES):
        lo2, hi2 = c[k] - Z95 * sd[k], c[k] + Z95 * sd[k]
        terms[name] = Term(math.sqrt(c[k]), math.sqrt(max(lo2, 0.0)), math.sqrt(max(hi2, 0.0)),
                           bool(lo2 > 0.0))
    return Ieee952Fit(terms, used, _ranges(tau, ok & ~used), chi2_dof)


def _ranges(tau: np.ndarray, mask: np.ndarray) -> tuple[tuple[float, float], ...]:
    out, start = [], None
    for i, v in enumerate(np.append(mask, False)):
        if v and start is None:
            start = i
        elif not v and start is not None:
            out.append((float(tau[start]), float(tau[i - 1])))
            start = None
    return tuple(out)


__all__ = ["TERM_NAMES", "FLOOR", "basis", "Term", "Ieee952Fit", "fit_ieee952", "clusters"]
