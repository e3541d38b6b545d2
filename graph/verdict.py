"""THE observability rule, shared by batch, window, KF, calibrate and plan::

    C_data = (info_data + info_prior / 100^2)^-1,   s_i = sqrt(C_data[i, i])

with ``info_data`` the information the DATA give on the (14, 14) parameters (graph.parameters,
attitude as its tangent; every other variable marginalised out, a calibration file's prior
counted as data) and ``info_prior`` that of the weak priors, inflated 100x so that an unseen
direction comes out ~100x its prior sigma. Parameter ``i`` is **observable** when

- bias: ``s_i < prior_sigma_i`` (the data pin it at least as well as its prior);
- arm or z-gyro scale: ``s_i < 0.25 prior_sigma_i`` (placeholder priors), and an arm only when
  the table moves (:attr:`Motion.moves`): at rest the lever regressor is gyro noise;
- attitude: ``s_i < 3 posterior_sigma_i`` (the priors on the others are not what pins it).

The extended model's 24-vector is judged by the same rule; the pairs single-axis rotation
cannot split, and what a constant rate or part of a turn merges, get reasons of their own
(:data:`CONSTANT_RATE_MERGES`, :data:`PART_TURN`, :data:`MOUNT_TILT_INCLUDES`). A parameter
not carried is "not estimated"; one not observable is reported at its prior (the attitude as
estimated, with a note), with a reason in words (:func:`reason`). How each estimator gets
``info_data`` (batch and window: Schur complements; KF: ``inv(P_post) - inv(P_prior)``):
docs/verdict.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.units import DEG
from northfinder.graph import parameters as P

#: a direction the data do not see comes out this many times its prior sigma
PRIOR_INFLATION: float = 100.0
#: per group: (reference, ratio): observable when data-only sigma < ratio x reference sigma
RULE: dict[str, tuple[str, float]] = {
    "attitude": ("posterior", 3.0),
    "gyro_bias": ("prior", 1.0),
    "accel_bias": ("prior", 1.0),
    "arms": ("prior", 0.25),
    "gyro_z_scale": ("prior", 0.25),
    "mount_tilt": ("prior", 1.0),
    "gyro_z_sensitivity": ("prior", 1.0),
    "gyro_z_asymmetry": ("prior", 1.0),
    "encoder_harmonics": ("prior", 1.0),
    "encoder_latency": ("prior", 1.0),
}
#: why the single-axis motion cannot split the extended model's x/y terms
SPLIT_BY_PRIORS: str = ("rotation about one axis shows the x/y gyros only mount tilt + "
                        "z-sensitivity and the x/y accelerometers only bias + g x mount tilt: "
                        "the split rests on the priors (and, on a tilted base, on the z "
                        "accelerometer seeing the turning gravity through the mount tilt)")
#: what the estimated mount tilt stands for
MOUNT_TILT_INCLUDES: str = ("the estimated mount tilt includes the co-rotating rotor wobble "
                            "(bearing runout, 1st harmonic): to first order it is the same "
                            "constant tilt of the case on the rotor, inseparable by any motion")
#: the table has turned when the integrated z rate spans more than this [rad]
TURN_RANGE_RAD: float = 10 * DEG
#: the rate varies when std(w^2) exceeds this fraction of mean(w^2)
RATE_VARIATION: float = 0.02
#: the table moves (an oscillation too small to count as a turn) when the standard deviation of
#: the z rate exceeds this [rad/s] (0.57 deg/s): ten times the per-sample noise of a consumer
#: MEMS gyro at 100 Hz, far above a navigation gyro's
TABLE_MOTION_RATE_RAD_S: float = 0.01


@dataclass(frozen=True)
class Motion:
    """What the table motion can separate (from the z gyro, no truth)."""

    turns: bool    #: the table turns at all
    varies: bool   #: w^2 varies (reciprocating, indexed, oscillating)
    #: span of the table angle over the log [rad] (inf: not known)
    angle_range_rad: float = math.inf
    #: standard deviation of the z rate over the log [rad/s] (inf: not known)
    rate_std_rad_s: float = math.inf

    @classmethod
    def of(cls, log: ImuLog) -> Motion:
        """Motion of ``log`` from its z gyro."""
        wz = log.omega_ib_b[:, 2]
        dt = np.diff(log.t, prepend=log.t[0])
        angle_range = float(np.ptp(np.cumsum(wz * dt))) if len(wz) else 0.0
        turns = angle_range > TURN_RANGE_RAD
        varies = turns and float(np.std(wz ** 2)) > RATE_VARIATION * max(
            float(np.mean(wz ** 2)), 1e-12)
        rate_std = float(np.std(wz)) if len(wz) else 0.0
        return cls(bool(turns), bool(varies), angle_range, rate_std)

    @property
    def moves(self) -> bool:
        """The table performs motion that moves the proof masses: it turns, or its rate varies
        by more than :data:`TABLE_MOTION_RATE_RAD_S` (a small fast oscillation)."""
        return self.turns or self.rate_std_rad_s > TABLE_MOTION_RATE_RAD_S

    @property
    def constant_rate(self) -> bool:
        """The table turns at a constant rate."""
        return self.turns and not self.varies

    @property
    def full_turn(self) -> bool:
        """The table angle spans at least one revolution."""
        return self.angle_range_rad >= 2.0 * math.pi * (1.0 - 1e-6)


@dataclass(frozen=True)
class Verdict:
    """Observability of every parameter of the table.

    Attributes
    ----------
    observable : dict
        Name -> observable, in table order.
    data_sigma : ndarray, shape (n,)
        Data-only 1-sigma [SI, rad]; NaN where the estimator does not carry the parameter.
    reasons : dict
        Name -> reason in words, for every parameter that is not observable.
    """

    observable: dict[str, bool]
    data_sigma: np.ndarray
    reasons: dict[str, str]

    @property
    def mask(self) -> np.ndarray:
        """Observable flags (n,) in table order."""
        return np.array(list(self.observable.values()))


def data_only_covariance(info_data: np.ndarray, info_prior: np.ndarray,
                         inflate: float = PRIOR_INFLATION) -> np.ndarray:
    """Covariance with the priors inflated ``inflate`` times: what the data alone determine
    (a direction the data do not see comes out ~ ``inflate`` x its prior sigma)."""
    A = info_data + info_prior / inflate**2
    A = 0.5 * (A + A.T)
    d = np.sqrt(np.clip(np.diag(A), 1e-300, None))
    return np.linalg.pinv(A / np.outer(d, d), rcond=1e-15, hermitian=True) / np.outer(d, d)


#: the reason of a parameter a calibration file holds (no weak prior: the file is its prior)
CALIBRATED_REASON = "held by the calibration file; this log adds little to it"


def reason(name: str, motion: Motion, estimated: bool = True, extended: bool = False,
           calibrated: bool = False) -> str:
    """Why ``name`` is not observable, in words (``extended``: the extended instrument model;
    ``calibrated``: a calibration file gives its prior)."""
    group = P.EXTENDED_BY_NAME[name].group
    if not estimated:
        return "not estimated by this method (held at its given value)"
    if calibrated:
        return CALIBRATED_REASON
    if extended:
        words = _extended_reason(name, group, motion)
        if words:
            return words
    if group == "arms":
        if not motion.moves:
            return ("the table does not turn: the arms are not seen (the lever terms come from "
                    "gyro noise, not from motion)")
        if not motion.varies:
            return "a constant table rate merges the arms with the accelerometer bias"
        return "this motion does not excite it beyond its prior"
    if group == "gyro_z_scale":
        return "no encoder, or the rate does not reverse: the z-gyro scale is not seen"
    if group == "gyro_bias" and name != "gyro_bias_z" and not motion.turns:
        return "the table does not turn: a horizontal gyro bias cannot be told from heading"
    if group == "attitude":
        return "determined mainly by the priors, not by the data"
    return "not separable from the other parameters with this motion"


#: extended model, constant rate: what merges with what (``w`` the table rate)
CONSTANT_RATE_MERGES: dict[str, str] = {
    "gyro_xy_z_sensitivity_x": "a constant rate merges the x-gyro z-sensitivity with the x-gyro "
                               "bias (m_x w is a constant x rate)",
    "gyro_xy_z_sensitivity_y": "a constant rate merges the y-gyro z-sensitivity with the y-gyro "
                               "bias (m_y w is a constant y rate)",
    "gyro_bias_x": "a constant rate merges the x-gyro bias with the x-gyro z-sensitivity and "
                   "the y mount tilt (a constant x rate)",
    "gyro_bias_y": "a constant rate merges the y-gyro bias with the y-gyro z-sensitivity and "
                   "the x mount tilt (a constant y rate)",
    "mount_tilt_x": "a constant rate merges the x mount tilt with the y-gyro bias and "
                    "z-sensitivity (a constant y rate) and the y accelerometer bias (g x tilt)",
    "mount_tilt_y": "a constant rate merges the y mount tilt with the x-gyro bias and "
                    "z-sensitivity (a constant x rate) and the x accelerometer bias (g x tilt)",
    "encoder_latency": "a constant rate merges the encoder latency with the base heading "
                       "(tau w is a constant angle between the encoder and the IMU)",
    "heading": "a constant rate merges the base heading with the encoder latency (tau w is a "
               "constant angle): the heading rests on the latency prior",
}
#: extended model: the part of a turn an oscillation sweeps leaves a harmonic of the angle
#: close to a low-order polynomial in it
PART_TURN: str = ("the table sweeps only part of a turn: over it a harmonic of the angle is close "
                  "to a polynomial in the angle, merged with the z-gyro scale (sin th ~ th) and "
                  "the base heading (cos th ~ 1)")


def _extended_reason(name: str, group: str, motion: Motion) -> str | None:
    """The extended model's words for ``name``, or None for the basic model's."""
    if motion.constant_rate and name in CONSTANT_RATE_MERGES:
        return CONSTANT_RATE_MERGES[name]
    if group in ("mount_tilt", "gyro_z_sensitivity") or name in ("accel_bias_x", "accel_bias_y"):
        return (SPLIT_BY_PRIORS + "; " + MOUNT_TILT_INCLUDES) if motion.turns else (
            "the table does not turn: the mount tilt and z-sensitivity are not seen")
    if group == "gyro_z_asymmetry":
        return "no encoder, or the rate does not reverse: the z-scale asymmetry is not seen"
    if group in ("encoder_harmonics", "encoder_latency"):
        if motion.turns and not motion.full_turn and group == "encoder_harmonics":
            return "no encoder, or " + PART_TURN
        return "no encoder, or the table does not turn far enough to see it beyond its prior"
    if group == "gyro_z_scale" and motion.turns and not motion.full_turn:
        return "no encoder, or the rate does not reverse, or " + PART_TURN
    return None


def judge(info_data: np.ndarray, info_prior: np.ndarray, euler_jacobian: np.ndarray,
          prior_sigma: np.ndarray, posterior_sigma: np.ndarray, motion: Motion,
          estimated: np.ndarray | None = None) -> Verdict:
    """Apply the rule (module docstring).

    Parameters
    ----------
    info_data, info_prior : ndarray, shape (n, n)
        Data and weak-prior information, attitude as the tangent [1/SI^2]; n = 14, or 24 for
        the extended instrument model (24, graph.parameters.table).
    euler_jacobian : ndarray, shape (3, 3)
        ``d(heading, pitch, roll) / d tangent`` of the reported attitude.
    prior_sigma : ndarray, shape (n,)
        Prior 1-sigma each non-attitude parameter is judged against (a calibration file's sigma
        for calibrated entries) [SI].
    posterior_sigma : ndarray, shape (n,)
        Reported 1-sigma [SI, rad] (heading, pitch, roll used).
    motion : Motion
        For the reasons.
    estimated : ndarray of bool, shape (n,), optional
        Parameters the estimator carries (default all).
    """
    n = len(info_data)
    table = P.table(n)
    est = np.ones(n, bool) if estimated is None else np.asarray(estimated, bool)
    idx = np.flatnonzero(est)
    cov = np.zeros((n, n))
    cov[np.ix_(idx, idx)] = data_only_covariance(info_data[np.ix_(idx, idx)],
                                                 info_prior[np.ix_(idx, idx)])
    sd = np.sqrt(np.clip(np.diag(P.reported_covariance(euler_jacobian, cov)), 0.0, None))
    sd[~est] = np.nan
    obs: dict[str, bool] = {}
    reasons: dict[str, str] = {}
    # a calibration file's entries have no weak prior (their prior counts with the data)
    no_weak_prior = np.diag(info_prior) == 0.0
    for p in table:
        ref, ratio = RULE[p.group]
        ref_sigma = posterior_sigma[p.index] if ref == "posterior" else prior_sigma[p.index]
        ok = bool(est[p.index] and sd[p.index] < ratio * max(float(ref_sigma), 1e-300)
                  and (p.group != "arms" or motion.moves))
        obs[p.name] = ok
        if not ok:
            reasons[p.name] = reason(p.name, motion, bool(est[p.index]), n > P.N_PARAMS,
                                     p.group != "attitude" and bool(no_weak_prior[p.index]))
    return Verdict(obs, sd, reasons)


def hold_at_prior(values: np.ndarray, cov: np.ndarray, verdict: Verdict, prior_mean: np.ndarray,
                  prior_sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values (n,) and covariance (n, n) with every non-observable, non-attitude parameter at
    its prior mean and variance, its correlations dropped."""
    x, C = values.copy(), cov.copy()
    for p in P.table(len(values)):
        if p.group == "attitude" or verdict.observable[p.name]:
            continue
        i = p.index
        x[i] = prior_mean[i]
        C[i, :] = 0.0
        C[:, i] = 0.0
        C[i, i] = prior_sigma[i] ** 2
    return x, C


#: what the estimated z accelerometer bias stands for (the table axis, and so the z
#: accelerometer, stays vertical: its specific force is g throughout)
ACCEL_BIAS_Z_INCLUDES: str = ("accel_bias_z is what the log shows of the z accelerometer: its bias "
                              "+ its scale error x g + its quadratic term x g^2 (the z axis stays "
                              "vertical on a single-axis table, so the three cannot be told "
                              "apart; the sigma is that of the sum)")


def notes(verdict: Verdict, motion: Motion, noise: ImuNoise) -> list[str]:
    """Plain-word notes for the reader on what the motion leaves unobservable, and on what the
    z accelerometer bias stands for (:data:`ACCEL_BIAS_Z_INCLUDES`); ``noise`` is the model
    solved with, whose gyro-bias prior (ImuNoise.bias_prior_sigmas) the at-rest note names."""
    obs = verdict.observable
    out = []
    held = [n for n, r in verdict.reasons.items() if r == CALIBRATED_REASON]
    if held:
        out.append(f"{', '.join(held)} held by the calibration file (this log does not improve "
                   "on it)")
    if obs.get("accel_bias_z", False):
        out.append(ACCEL_BIAS_Z_INCLUDES)
    arms_bad = [n for n in P.ARM_NAMES if not obs[n] and n not in held]
    if not motion.turns:
        prior_dph = noise.bias_prior_sigmas()[0] / P.BY_NAME["gyro_bias_x"].per_display
        out.append("the table does not turn: horizontal gyro biases cannot be separated from "
                   f"heading, whose sigma then rests on the gyro-bias prior ({prior_dph:.3g} "
                   "deg/h: the noise model's turn-on spread and bias instability); the arms "
                   "are not seen")
    elif not motion.varies and arms_bad:
        out.append("the table turns at a constant rate: the arms (r w^2 terms) merge with the "
                   "accelerometer bias; calibrate the arms on a run with varying rate "
                   "(reciprocating, indexed, oscillating) and pass --calib")
    if arms_bad and motion.varies:
        out.append(f"{', '.join(arms_bad)} not observable from this motion: held at the prior")
    if not obs["gyro_z_scale"] and "gyro_z_scale" not in held:
        out.append("the z-gyro scale factor is not observable here (no encoder, or the rate "
                   "does not reverse): held at its prior")
    bad_b = [n for n in P.NAMES if P.BY_NAME[n].group in ("gyro_bias", "accel_bias")
             and not obs[n]]
    if bad_b:
        out.append(f"{', '.join(bad_b)} held at the prior (not separable with this motion)")
    if not obs["heading"]:
        out.append("heading is determined mainly by the priors, not by the data")
    split = [n for n in P.INSTRUMENT_NAMES[:4] if n in obs and not obs[n]]
    if split and motion.turns:
        out.append(f"extended model: {SPLIT_BY_PRIORS} ({', '.join(split)} held at the prior; "
                   "the x/y accelerometer-bias sigma carries the prior-limited tilt)")
    if "mount_tilt_x" in obs and motion.turns:
        out.append(f"extended model: {MOUNT_TILT_INCLUDES}")
    return out


__all__ = [
    "ACCEL_BIAS_Z_INCLUDES",
    "base_motion_notes",
    "PRIOR_INFLATION",
    "RULE",
    "TABLE_MOTION_RATE_RAD_S",
    "SPLIT_BY_PRIORS",
    "CONSTANT_RATE_MERGES",
    "MOUNT_TILT_INCLUDES",
    "PART_TURN",
    "Motion",
    "Verdict",
    "data_only_covariance",
    "hold_at_prior",
    "judge",
    "notes",
    "reason",
]


def base_motion_notes(report: dict[str, Any]) -> list[str]:
    """The summary's line on a moving base (graph.batch's ``extra["base_motion"]``) when its
    tilt change over the log is significant, else none."""
    if not report.get("significant"):
        return []
    return [f"base tilted by {report['total_tilt_change_deg']:.3g} deg over the log (moving-base "
            f"model, knots every {report['knot_s']:g} s); the heading is the base's at the "
            "log's start"]
