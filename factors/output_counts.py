"""Output counts: the resolution of an IMU that integrates its rates and outputs whole quanta::

    dx_i = x_i dt = q (n_i - n_{i-1}),   n_i = round(S_i / q),   S_i = sum_{j <= i} y_j dt,

(``x_i`` the interval-mean rate delivered, ``y`` the true one, ``q`` the quantum [rad] or
[m/s]). A sample's error from the counts is ``(eps_i - eps_{i-1}) / dt`` with ``eps`` the
rounding residual (uniform in ``[-q/2, q/2]``): ``sqrt(2 / 12) q / dt`` per sample, and over any
run of samples ``eps_end - eps_start`` only: it does not grow with the sum. A noise model that
takes it as white noise (the estimators do) fits its per-sample power and so overstates what a
sum of many samples can be off by: on such logs the sigmas come out larger than the errors.

The quantum is read from the data: the increments ``x_i dt`` (``dt`` the median sample step) of
a quantised channel are whole multiples of one ``q`` and take few distinct values.
"""
from __future__ import annotations

import math

import numpy as np

#: samples of a channel examined (its start)
MAX_SAMPLES = 50_000
#: a quantised channel has at most this share of distinct increments among its samples
MAX_DISTINCT_SHARE = 0.25
#: every examined increment must lie this close to a whole number of quanta (in quanta)
LATTICE_TOL = 1e-3
#: quanta finer than this share of the channel's largest increment are the number format's
#: resolution (float32 keeps 24 bits), not counts
MIN_QUANTUM_SHARE = 1e-6
#: sqrt(2 / 12): a sample's count error [quanta] (two independent rounding residuals)
COUNT_SIGMA_PER_SAMPLE = math.sqrt(2.0 / 12.0)


def output_quantum(x: np.ndarray, dt: float) -> float | None:
    """The quantum ``q`` of one channel's interval-mean rates ``x`` (N,) [u/s] sampled every
    ``dt`` [s]: the increment ``x_i dt`` [u] is a whole number of ``q`` for every examined
    sample (module docstring), else None (a continuous output, or too few samples to tell)."""
    if not (math.isfinite(dt) and dt > 0):
        return None
    v = np.asarray(x, float)[:MAX_SAMPLES] * dt
    v = v[np.isfinite(v)]
    if len(v) < 100:
        return None
    u = np.unique(v)
    if len(u) < 2 or len(u) > MAX_DISTINCT_SHARE * len(v):
        return None
    d = np.diff(u)
    tiny = 1e-9 * float(np.max(np.abs(u)))
    steps = d[d > tiny]
    if not len(steps):
        return None
    q = float(np.min(steps))
    if q < MIN_QUANTUM_SHARE * float(np.max(np.abs(u))):
        return None
    r = v / q
    if float(np.max(np.abs(r - np.round(r)))) > LATTICE_TOL:
        return None
    return q


def sample_step(t: np.ndarray) -> float:
    """The median sample step [s] of stamps ``t`` (N,) [s] (nan with fewer than two)."""
    return float(np.median(np.diff(t))) if len(t) > 1 else math.nan


def axis_quanta(x: np.ndarray, dt: float) -> list[float | None]:
    """:func:`output_quantum` of each axis of ``x`` (N, 3) sampled every ``dt`` [s]."""
    return [output_quantum(x[:, i], dt) for i in range(x.shape[1])]


def log_quanta(t: np.ndarray, omega_ib_b: np.ndarray, f_ib_b: np.ndarray
               ) -> tuple[list[float | None], list[float | None]]:
    """The gyro [rad] and accelerometer [m/s] quantum of each axis of a log (None where an axis
    is not quantised; :func:`axis_quanta` at the :func:`sample_step` of ``t`` (N,) [s];
    ``omega_ib_b``, ``f_ib_b`` (N, 3) [rad/s], [m/s^2])."""
    dt = sample_step(t)
    return axis_quanta(omega_ib_b, dt), axis_quanta(f_ib_b, dt)


def count_to_white(quantum: float, density: float, dt: float) -> float:
    """How many times a sample's count error exceeds its white noise: ``sqrt(2/12) q / dt``
    against ``density / sqrt(dt)`` (quantum [u], density [u/s/sqrt(Hz)], dt [s])."""
    return COUNT_SIGMA_PER_SAMPLE * quantum / dt / (density / math.sqrt(dt))


__all__ = ["output_quantum", "sample_step", "axis_quanta", "log_quanta", "count_to_white",
           "COUNT_SIGMA_PER_SAMPLE"]
