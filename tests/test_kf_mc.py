"""KF baseline covariance consistency: seeded Monte Carlo of normalised errors (slow)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.units import DEG
from northfinder.graph.kf import run_kf as _run_kf
from northfinder.sim.imu_model import ImuErrors
from northfinder.sim.profiles import reciprocate
from northfinder.sim.scenario import Scenario
from northfinder.sim.simulator import simulate
from tests.kf_view import run_kf_view

RUNS = 40
DURATION_S = 120.0


def run_kf(*a, **k):
    """The KF's Estimate seen through its JSON keys."""
    return run_kf_view(_run_kf, *a, **k)



def _normalised_errors(augment: bool, encoder: bool) -> np.ndarray:
    """(RUNS, 10) errors / sigma: heading, pitch, roll, accel bias xyz, gyro bias xyz, r1."""
    rng = np.random.default_rng(20261214)
    rows = []
    for i in range(RUNS):
        heading = float(rng.uniform(0.0, 360.0))
        sc = Scenario.with_arms(45.0 * DEG, 80.0, heading * DEG, 0.2 * DEG, -0.1 * DEG,
                                reciprocate(2 * math.pi / 13.0, 1.0, DURATION_S),
                                ImuErrors.preset("navgrade", 500 + i), r1_m=0.03, r2_m=0.02,
                                outer_arm_m=(0.01, -0.008), seed=500 + i,
                                **({} if encoder else {"encoder": None}))
        log = simulate(sc)
        tr = log.truth
        arms = "none" if augment else (0.03, 0.02, 0.01, -0.008)
        res = run_kf(log, NAVGRADE, arms, augment=augment)
        herr = (res.heading_deg - tr["heading_deg"] + 180.0) % 360.0 - 180.0
        # without an encoder: the IMU at t0, whose attitude is the base's (theta(0) = 0)
        z = [herr / res.heading_sigma_deg, (res.pitch_deg - tr["pitch_deg"]) / res.pitch_sigma_deg,
             (res.roll_deg - tr["roll_deg"]) / res.roll_sigma_deg]
        z += list((res.accel_bias_mps2 - tr["accel_bias_mps2"]) / res.accel_bias_sigma_mps2)
        z += list((res.gyro_bias_radps - tr["gyro_bias_radps"]) / res.gyro_bias_sigma_radps)
        z.append((res.r1_m - tr["r1_m"]) / res.r1_sigma_m if augment else 0.0)
        rows.append(z)
    return np.array(rows)


@pytest.mark.slow
@pytest.mark.parametrize("augment,encoder", [(False, True), (True, False)],
                         ids=["comp-encoder", "aug-t0"])
def test_normalised_errors_have_zero_mean_and_unit_spread(augment, encoder):
    """Over 40 seeded runs (random heading, 3 cm arms + outer arm) the normalised heading, tilt,
    bias and (augmented) r1 errors have |mean| < 3.3/sqrt(n) and an RMS inside the 99.9 %
    chi-square band: the covariance is consistent, for the base (encoder) and for the IMU
    attitude at t0."""
    Z = _normalised_errors(augment, encoder)
    names = ["heading", "pitch", "roll", "ba_x", "ba_y", "ba_z", "bg_x", "bg_y", "bg_z", "r1"]
    lo = math.sqrt(chi2.ppf(0.0005, RUNS) / RUNS)
    hi = math.sqrt(chi2.ppf(0.9995, RUNS) / RUNS)
    cols = range(10) if augment else range(9)
    for c in cols:
        z = Z[:, c]
        rms = float(np.sqrt(np.mean(z**2)))
        assert abs(z.mean()) < 3.3 / math.sqrt(RUNS), (names[c], z.mean())
        assert lo < rms < hi, (names[c], rms, lo, hi)
