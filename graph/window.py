"""Sliding-window (fixed-lag) smoothing of a log, streamed in chunks of keyframe intervals::

    at each update: add the factors of the new intervals, keep keyframe attitudes younger than the
    lag, marginalise older ones into a prior (gtsam.IncrementalFixedLagSmoother / ISAM2),

while the constant parameters (base attitude, biases, scale factor, arms) are re-stamped with the
current time at every update so that they stay in the window (NOTES.md). The graph never holds
more than the lag's keyframes; the answer at the end uses all the data, like the batch.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import gtsam
import numpy as np

from factors.attitude import Rz
from factors.earth import omega_ie_n
from factors import so3
from factors.imu_log import ImuLog
from factors.imu_noise import ImuNoise
from factors.preintegration import BlockIndex, keyframe_indices, preintegrate
from factors.units import DEG

from . import keys as K
from .batch import WEAK_PRIOR_RATIO, explain
from .coarse import inertial_alignment
from .errors import NorthfinderError
from .model import Linearization, ModelOptions, add_priors, build_graph, encoder_at, prior_sigmas
from .results import Estimate, attitude_with_sigma

SERIES_KEYS = ("t_s", "heading_deg", "heading_sigma_deg", "r1_m", "r1_sigma_m", "r2_m",
               "r2_sigma_m", "accel_bias_mps2", "accel_bias_sigma_mps2", "gyro_bias_radps",
               "gyro_bias_sigma_radps")


@dataclass(frozen=True)
class WindowResult:
    """Final estimate and the time series of estimates with sigmas (one row per update)."""

    estimate: Estimate
    series: dict[str, np.ndarray]


def _sigmas(sm: gtsam.IncrementalFixedLagSmoother, key: int) -> np.ndarray:
    return np.sqrt(np.clip(np.diag(sm.marginalCovariance(key)), 0.0, None))


def smooth_window(log: ImuLog, noise: ImuNoise, opts: ModelOptions = ModelOptions(), *,
                  window_s: float = 60.0, update_s: float = 10.0, align_s: float = 60.0,
                  lat_rad: float | None = None, progress: bool = False,
                  method: str = "fg-window") -> WindowResult:
    """Fixed-lag smoothing with lag ``window_s`` [s], an update every ``update_s`` [s].

    Parameters
    ----------
    log : ImuLog
        The log.
    noise : ImuNoise
        Noise densities and priors.
    opts : ModelOptions
        Model options (as the batch).
    window_s : float
        Smoother lag [s] (>= 2 keyframe intervals).
    update_s : float
        Data added per update [s].
    align_s : float
        Data used for the coarse start [s] (streaming: only the beginning is known).
    lat_rad : float, optional
        Latitude [rad] (default: site metadata).
    """
    t_start = time.perf_counter()
    if lat_rad is None:
        if "latitude_deg" not in log.site:
            raise NorthfinderError("the log has no site latitude: pass --lat DEG")
        lat_rad = log.latitude_rad
    if not (math.isfinite(window_s) and window_s >= 2 * opts.keyframe_s):
        raise NorthfinderError(f"--window {window_s} s must be at least two keyframe intervals")
    if log.duration_s < 2.0 * opts.keyframe_s:
        raise NorthfinderError(f"log of {log.duration_s:.2f} s is too short")
    if opts.bias_segment_s is not None:
        raise NorthfinderError("random-walk biases (--bias-segment-s) are batch-only for now")
    kf = keyframe_indices(log.t, opts.keyframe_s)
    n_kf = len(kf)
    use_enc = opts.use_encoder and log.has_encoder
    w_ie = omega_ie_n(lat_rad)
    C0 = inertial_alignment(log.slice_time(0.0, max(align_s, 4 * opts.keyframe_s)),
                            lat_rad=lat_rad)
    th = encoder_at(log, log.t[kf]) if use_enc else None
    T0 = C0 @ Rz(th[0]).T if use_enc else C0
    U, _, Vt = np.linalg.svd(T0)
    T0 = U @ Vt

    params = gtsam.ISAM2Params()
    params.findUnusedFactorSlots = True
    params.setRelinearizeThreshold(1e-9)
    params.setFactorization("QR")  # the rigid-axis constraints make Cholesky ill-conditioned
    sm = gtsam.IncrementalFixedLagSmoother(float(window_s), params)

    b_g, s_z = np.zeros(3), 0.0
    R_last = C0
    step = max(1, int(round(update_s / opts.keyframe_s)))
    rows: dict[str, list] = {k: [] for k in SERIES_KEYS}
    bar = None
    if progress:
        from tqdm import tqdm
        import sys

        bar = tqdm(total=n_kf - 1, unit="kf", desc="window", file=sys.stderr, leave=False)
    # without an encoder the heading reported is the IMU's at the first sample: keep R(0)
    att_key = K.T if use_enc else K.R(0)
    const_keys = (K.T, K.G, K.S, K.A, K.P) + (() if use_enc else (K.R(0),))
    first = True
    try:
        for k0 in range(0, n_kf - 1, step):
            k1 = min(k0 + step, n_kf - 1)
            # initial guesses of the new keyframes by gyro propagation from the latest estimate
            blocks = BlockIndex.from_keyframes(kf[k0:k1 + 1])
            rot, _ = preintegrate(log.t, log.omega_ib_b, blocks, b_g, s_z, 1.0,
                                  with_samples=False, interval_mean=log.interval_mean)
            E = so3.exp(-rot.dt[:, None] * w_ie)
            R_kf = np.empty((k1 - k0 + 1, 3, 3))
            R_kf[0] = R_last
            for i in range(k1 - k0):
                R_kf[i + 1] = E[i] @ R_kf[i] @ rot.dR[i]
            if use_enc:
                T_now = T0 if first else sm.calculateEstimateRot3(K.T).matrix()
                R_kf = np.array([T_now @ Rz(a) for a in th[k0:k1 + 1]])
            R_all = np.zeros((n_kf, 3, 3))
            R_all[k0:k1 + 1] = R_kf
            lin = Linearization(b_g.copy(), s_z, R_all)
            built = build_graph(log, noise, opts, kf, lin, lat_rad=lat_rad, with_priors=first,
                                block_range=(k0, k1))
            new_v = gtsam.Values()
            stamps = gtsam.FixedLagSmootherKeyTimestampMap()
            t_now = float(log.t[kf[k1]])
            for i, k in enumerate(range(k0, k1 + 1)):
                if first or k > k0:
                    new_v.insert(K.R(k), gtsam.Rot3(R_kf[i]))
                stamps.insert((K.R(k), float(log.t[kf[k]])))
            if first:
                new_v.insert(K.T, gtsam.Rot3(T0))
                new_v.insert(K.G, np.zeros(3))
                new_v.insert(K.S, np.zeros(1))
                new_v.insert(K.A, np.zeros(3))
                new_v.insert(K.P, np.zeros(4))
            for key in const_keys:   # constants stay in the window
                stamps.insert((key, t_now))
            sm.update(built.graph, new_v, stamps)
            sm.update()  # one more ISAM2 step: relinearise what moved
            first = False
            est = sm.calculateEstimate()
            b_g = est.atVector(K.G).copy()
            s_z = float(est.atVector(K.S)[0])
            R_last = est.atRot3(K.R(k1)).matrix()
            _record(rows, sm, est, t_now, att_key)
            if bar is not None:
                bar.update(k1 - k0)
    finally:
        if bar is not None:
            bar.close()
    series = {k: np.array(v) for k, v in rows.items()}
    estimate = _final_estimate(log, noise, opts, sm, use_enc, t_start, method)
    return WindowResult(estimate, series)


def _record(rows: dict[str, list], sm: gtsam.IncrementalFixedLagSmoother, est: gtsam.Values,
            t_now: float, att_key: int) -> None:
    C = est.atRot3(att_key).matrix()
    hpr, hs = attitude_with_sigma(C, sm.marginalCovariance(att_key))
    p, sp = est.atVector(K.P), _sigmas(sm, K.P)
    rows["t_s"].append(t_now)
    rows["heading_deg"].append(hpr[0] / DEG % 360.0)
    rows["heading_sigma_deg"].append(hs[0] / DEG)
    rows["r1_m"].append(p[0])
    rows["r1_sigma_m"].append(sp[0])
    rows["r2_m"].append(p[1])
    rows["r2_sigma_m"].append(sp[1])
    rows["accel_bias_mps2"].append(est.atVector(K.A).copy())
    rows["accel_bias_sigma_mps2"].append(_sigmas(sm, K.A))
    rows["gyro_bias_radps"].append(est.atVector(K.G).copy())
    rows["gyro_bias_sigma_radps"].append(_sigmas(sm, K.G))


def _final_estimate(log: ImuLog, noise: ImuNoise, opts: ModelOptions,
                    sm: gtsam.IncrementalFixedLagSmoother, use_enc: bool, t_start: float,
                    method: str) -> Estimate:
    """Estimate with the verdict from the diagonal data information ``1/P_ii - 1/prior_i^2``
    (the window no longer holds the whole graph)."""
    est = sm.calculateEstimate()
    att_key = K.T if use_enc else K.R(0)
    C = est.atRot3(att_key).matrix()
    hpr, hs = attitude_with_sigma(C, sm.marginalCovariance(att_key))
    ps = prior_sigmas(noise, opts)
    g, sg = est.atVector(K.G).copy(), _sigmas(sm, K.G)
    a, sa = est.atVector(K.A).copy(), _sigmas(sm, K.A)
    p, sp = est.atVector(K.P).copy(), _sigmas(sm, K.P)
    s_z, ss = float(est.atVector(K.S)[0]), float(_sigmas(sm, K.S)[0])
    if opts.calib is not None:
        prior_mean, prior_sig = opts.calib.vector, opts.calib.sigmas
    else:
        prior_mean = np.zeros(5)
        prior_sig = np.array([ps["arm"]] * 4 + [ps["gyro_z_scale"]])

    def data_sigma(post: float, prior: float) -> float:
        info = 1.0 / max(post, 1e-300) ** 2 - 1.0 / prior**2
        return 1.0 / math.sqrt(info) if info > 0 else math.inf

    obs: dict[str, bool] = {}
    for i, ax in enumerate("xyz"):
        obs[f"gyro_bias_{ax}"] = data_sigma(sg[i], ps["gyro_bias"]) < ps["gyro_bias"]
        obs[f"accel_bias_{ax}"] = data_sigma(sa[i], ps["accel_bias"]) < ps["accel_bias"]
        if not obs[f"gyro_bias_{ax}"]:
            g[i], sg[i] = 0.0, ps["gyro_bias"]
        if not obs[f"accel_bias_{ax}"]:
            a[i], sa[i] = 0.0, ps["accel_bias"]
    vals = np.concatenate([p, [s_z]])
    sig = np.concatenate([sp, [ss]])
    for i, nm in enumerate(("r1", "r2", "outer_arm_x", "outer_arm_y", "gyro_z_scale")):
        obs[nm] = data_sigma(sig[i], prior_sig[i]) < WEAK_PRIOR_RATIO * prior_sig[i]
        if not obs[nm]:
            vals[i], sig[i] = prior_mean[i], prior_sig[i]
    for nm in ("heading", "pitch", "roll"):
        obs[nm] = True
    notes = explain(log, obs, noise)
    notes.append("window: observability judged from marginal sigmas (diagonal information)")
    return Estimate(
        heading=float(hpr[0]), heading_sigma=float(hs[0]), pitch=float(hpr[1]),
        pitch_sigma=float(hs[1]), roll=float(hpr[2]), roll_sigma=float(hs[2]),
        gyro_bias=g, gyro_bias_sigma=sg, accel_bias=a, accel_bias_sigma=sa, arms=vals[:4],
        arms_sigma=sig[:4], gyro_z_scale=float(vals[4]), gyro_z_scale_sigma=float(sig[4]),
        observable={k: bool(v) for k, v in obs.items()}, method=method,
        duration_s=log.duration_s, samples=log.n, runtime_s=time.perf_counter() - t_start,
        heading_of="base" if use_enc else "imu_t0", notes=tuple(notes),
        extra={"window_s": float(sm.smootherLag()), "keyframe_s": opts.keyframe_s,
               "latitude_deg": math.degrees(log.latitude_rad) if "latitude_deg" in log.site
               else None})
