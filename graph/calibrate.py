"""Arm self-calibration: the batch solution's ``[r1, r2, d_x, d_y, s_z]`` and their joint marginal
covariance, with the observability verdict, as a :class:`~graph.calibration.ArmCalibration`.

A later run holds them as a Gaussian prior (``smooth --calib``), e.g. a constant-rate run in which
the arms merge with the accelerometer bias.
"""
from __future__ import annotations

import numpy as np

from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import INSTABILITY_KEYS, KALIBR_KEYS, ImuNoise
from northfinder.graph import parameters as P
from northfinder.graph.batch import smooth_batch
from northfinder.graph.calibration import ArmCalibration
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.model import ModelOptions
from northfinder.graph.results import Estimate


def calibrate(log: ImuLog, noise: ImuNoise, opts: ModelOptions = ModelOptions(), *,
              lat_rad: float | None = None, source: str = "",
              require_arms: bool = True) -> tuple[ArmCalibration, Estimate]:
    """Estimate the arms and scale factor of ``log``.

    Unobservable entries are kept at their prior (value and variance, correlations dropped: the
    batch's Estimate already holds them so). Raises NorthfinderError when ``require_arms`` and
    neither inner arm is observable: such a file would only repeat the prior.
    """
    est = smooth_batch(log, noise, opts, lat_rad=lat_rad, method="fg-calibrate")
    obs = {k: est.observable[k] for k in P.CALIBRATED_NAMES}
    if require_arms and not (obs["r1"] or obs["r2"]):
        reason = "; ".join(est.notes) or "the motion does not excite the arms"
        raise NorthfinderError(f"the arms are not observable from this log ({reason})")
    v = dict(zip(P.CALIBRATED_NAMES, est.values[P.CALIBRATED], strict=True))
    cov = est.arms_cov
    noise_keys = {k: getattr(noise, k) for k in KALIBR_KEYS}
    noise_keys.update({k: getattr(noise, k) for k in INSTABILITY_KEYS if getattr(noise, k) > 0})
    inst = {n: (e["value"], e["sigma"]) for n, e in est.extra.get("instrument", {}).items()}
    outer_arm_m = np.array([v["outer_arm_x"], v["outer_arm_y"]])
    cal = ArmCalibration(float(v["r1"]), float(v["r2"]), outer_arm_m,
                         float(v["gyro_z_scale"]), 0.5 * (cov + cov.T), obs, noise_keys, source,
                         inst)
    return cal, est
