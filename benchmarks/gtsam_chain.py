"""Cross-check of speed and heading: gtsam's own C++ ImuFactor chain on a stationary-base log.

A zero-velocity chain of ``gtsam.ImuFactor`` (C++ ``PreintegratedImuMeasurements`` fed sample by
sample, ``setOmegaCoriolis(omega_ie_n)``, one constant bias, zero-velocity priors at every 1-s
keyframe, C++ Levenberg-Marquardt, ``gtsam.Marginals``). gtsam's factors integrate each sample
with a rectangle rule and have no arm terms: a cross-check of speed and of heading, not the
model. Feeding the samples one Python call each costs ~1 s per 100 000 samples, so
``benchmarks.speed`` runs it only with ``--gtsam``.
"""
from __future__ import annotations

import time

import numpy as np

#: keyframe spacing of the gtsam ImuFactor chain [s]
GTSAM_KEYFRAME_S: float = 1.0
#: zero-velocity prior of the gtsam chain [m/s]
ZUPT_SIGMA_MPS: float = 1e-4


def gtsam_imu_chain(log, noise, keyframe_s: float = GTSAM_KEYFRAME_S) -> dict[str, float]:
    """Heading of the base from gtsam's C++ ImuFactor chain on a stationary-base log.

    Returns
    -------
    dict
        ``heading`` [rad], ``heading_sigma`` [rad] (NaN when gtsam.Marginals finds the system
        indeterminate), ``integrate_s``, ``solve_s`` (wall times).
    """
    import gtsam
    from gtsam.symbol_shorthand import B, V, X

    from northfinder.factors.attitude import Rz
    from northfinder.factors.earth import g_n, omega_ie_n
    from northfinder.factors.preintegration import keyframe_indices
    from northfinder.graph.batch import propagate_attitudes
    from northfinder.graph.coarse import inertial_alignment
    from northfinder.graph.model import encoder_at
    from northfinder.graph.results import attitude_with_sigma

    lat = log.latitude_rad
    g = float(np.linalg.norm(g_n(lat, log.height_m)))
    p = gtsam.PreintegrationParams.MakeSharedU(g)
    p.setAccelerometerCovariance(np.eye(3) * noise.accelerometer_noise_density**2)
    p.setGyroscopeCovariance(np.eye(3) * noise.gyroscope_noise_density**2)
    p.setIntegrationCovariance(np.eye(3) * 1e-10)
    p.setOmegaCoriolis(omega_ie_n(lat))
    kf = keyframe_indices(log.t, keyframe_s)
    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    dts = np.diff(log.t)
    bias0 = gtsam.imuBias.ConstantBias()
    for k in range(len(kf) - 1):
        pim = gtsam.PreintegratedImuMeasurements(p, bias0)
        for i in range(kf[k] + 1, kf[k + 1] + 1):
            pim.integrateMeasurement(log.f_ib_b[i], log.omega_ib_b[i], dts[i - 1])
        graph.add(gtsam.ImuFactor(X(k), V(k), X(k + 1), V(k + 1), B(0), pim))
    t_int = time.perf_counter() - t0
    t0 = time.perf_counter()
    zupt = gtsam.noiseModel.Isotropic.Sigma(3, ZUPT_SIGMA_MPS)
    for k in range(len(kf)):
        graph.add(gtsam.PriorFactorVector(V(k), np.zeros(3), zupt))
    graph.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.Diagonal.Sigmas(
        np.array([10.0, 10.0, 10.0, 1e-3, 1e-3, 1e-3]))))
    graph.add(gtsam.PriorFactorConstantBias(B(0), bias0, gtsam.noiseModel.Diagonal.Sigmas(
        np.array([noise.accelerometer_bias_sigma] * 3 + [noise.gyroscope_bias_sigma] * 3))))
    C0 = inertial_alignment(log, lat_rad=lat)
    R_kf = propagate_attitudes(log, kf, C0, np.zeros(3), 0.0, lat)
    values = gtsam.Values()
    for k, R in enumerate(R_kf):
        values.insert(X(k), gtsam.Pose3(gtsam.Rot3(R), np.zeros(3)))
        values.insert(V(k), np.zeros(3))
    values.insert(B(0), bias0)
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(50)
    res = gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()
    try:
        P = gtsam.Marginals(graph, res).marginalCovariance(X(0))[:3, :3]
    except RuntimeError:  # gtsam: "indeterminate linear system" on short, weakly-pinned chains
        P = np.full((3, 3), np.nan)
    C_nb0 = res.atPose3(X(0)).rotation().matrix()
    th0 = float(encoder_at(log, log.t[:1])[0]) if log.has_encoder else 0.0
    Rz0 = Rz(th0)
    if np.all(np.isfinite(P)):
        eul, sig = attitude_with_sigma(C_nb0 @ Rz0.T, Rz0 @ P @ Rz0.T)
    else:
        eul, sig = attitude_with_sigma(C_nb0 @ Rz0.T, np.zeros((3, 3)))
        sig = np.full(3, np.nan)
    return {"heading": float(eul[0]), "heading_sigma": float(sig[0]), "integrate_s": t_int,
            "solve_s": time.perf_counter() - t0}


__all__ = ["gtsam_imu_chain"]
