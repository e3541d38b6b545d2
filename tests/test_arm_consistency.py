"""The batch's lever-arm sigmas are true: on seeded navgrade reciprocating logs the arm errors
``e = p_hat - p_true`` (``p = [r1, r2, d_x, d_y]``, the truth's r1, r2 and outer arm from the log
metadata) whitened by the batch's 4x4 arm covariance, ``e^T P^-1 e``, are chi-square(4).

The whitened statistic, not the mean of the four per-parameter ``z^2``: r1 with d_x and r2 with
d_y are correlated (-0.78 on these logs), so the mean ``z^2`` over correlated values is not
chi-square(n) / n and its naive p-value overstates a surprise.
"""
from __future__ import annotations

import numpy as np
import pytest

from northfinder.graph import parameters as P

SEEDS = tuple(range(10))     # not chosen: the first ten
DURATION_S = 300.0


def _arm_error(seed: int, duration_s: float = DURATION_S, noise_on: bool = True,
               keyframe_s: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """(error (4,) [m], covariance (4, 4) [m^2]) of the batch's arms on one seeded log."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.model import ModelOptions
    from northfinder.graph.results import truth_vector
    from northfinder.sim import ImuErrors, simulate
    from tests.sim_cases import errors_all_on, scenario

    imu = ImuErrors.preset("navgrade", seed=seed) if noise_on else errors_all_on()
    sc = scenario("reciprocate", duration_s, imu, seed=seed)
    est = smooth_batch(simulate(sc), NAVGRADE, ModelOptions(keyframe_s=keyframe_s),
                       lat_rad=sc.latitude_rad)
    err = est.values[P.ARMS] - truth_vector(sc.truth_dict())[P.ARMS]
    return err, est.covariance[P.ARMS, P.ARMS]


def test_noise_free_log_gives_the_truths_arms():
    """Noise-free errors (biases, scale on), 60 s: the estimated r1, r2, d_x, d_y are the
    metadata truth's to 0.1 sigma, so the estimate and the truth use one arm parametrisation
    (and the model has no systematic arm error the noise-free data would show)."""
    err, cov = _arm_error(3, 60.0, noise_on=False, keyframe_s=1.0)
    z = err / np.sqrt(np.diag(cov))
    assert np.all(np.abs(z) < 0.1), z


@pytest.mark.slow
def test_arm_errors_whitened_by_the_covariance_are_chi_square():
    """10 seeded 300-s navgrade reciprocating logs, keyframe 5 s: the mean of the 40 whitened
    arm errors squared, sum(e^T P^-1 e) / 40, is inside chi-square(40)/40's 99 % band
    [0.52, 1.59]; sigmas too small (or large) by sqrt(2) put its expectation at 2 (0.5), outside."""
    from scipy.stats import chi2

    nees = []
    for seed in SEEDS:
        e, C = _arm_error(seed)
        nees.append(float(e @ np.linalg.solve(C, e)))
    n = 4 * len(SEEDS)
    lo, hi = chi2.ppf([0.005, 0.995], n) / n
    stat = sum(nees) / n
    assert lo < stat < hi, (stat, (lo, hi), np.round(nees, 2))
