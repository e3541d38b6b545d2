"""Arm self-calibration: the batch solution's ``[r1, r2, d_x, d_y, s_z]`` and their joint
marginal covariance ``P = Lambda^-1`` (graph.information), with the observability verdict, as an
:class:`ArmCalibration` (with the extended model, also its installation terms), and its file
layout as a dict (Kalibr noise keys on top, a ``northfinder:`` section; files:
graph.io.calibfile). A later run holds it as a Gaussian prior (``smooth --calib``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import INSTABILITY_KEYS, KALIBR_KEYS, ImuNoise
from northfinder.graph import parameters as P
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.parameters import INSTRUMENT_NAMES
from northfinder.graph.results import Estimate

if TYPE_CHECKING:
    from northfinder.graph.model import ModelOptions

#: order of the calibrated parameters in ``covariance``, as the file names them (SI suffix)
CALIB_NAMES: tuple[str, ...] = tuple(n + ("_m" if P.BY_NAME[n].si_unit == "m" else "")
                                     for n in P.CALIBRATED_NAMES)


@dataclass(frozen=True)
class ArmCalibration:
    """Calibrated inner/outer arms and z-gyro scale factor with covariance.

    Attributes
    ----------
    r1_m, r2_m : float
        Inner arms [m] (conventions).
    outer_arm_m : ndarray, shape (2,)
        Outer arm ``(d_x, d_y)`` [m].
    gyro_z_scale : float
        z-gyro scale factor error [ratio].
    covariance : ndarray, shape (5, 5)
        Covariance of ``CALIB_NAMES`` [m^2, ratio^2].
    observable : dict
        Observability verdict per name.
    noise : dict
        Kalibr noise keys (top level of the YAML).
    source : str
        What produced it (log name, method).
    instrument : dict
        Extended model: name (graph.parameters.INSTRUMENT_NAMES) -> (value, 1-sigma) [SI];
        empty for a basic-model calibration.
    """

    r1_m: float
    r2_m: float
    outer_arm_m: np.ndarray
    gyro_z_scale: float = 0.0
    covariance: np.ndarray = field(default_factory=lambda: np.diag([1e-4, 1e-4, 1e-4, 1e-4, 1e-6]))
    observable: dict[str, bool] = field(default_factory=dict)
    noise: dict[str, float] = field(default_factory=dict)
    source: str = ""
    instrument: dict[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        inst = {}
        for name, pair in dict(self.instrument).items():
            if name not in INSTRUMENT_NAMES:
                raise ValueError(f"unknown instrument entry {name!r}; known: "
                                 f"{', '.join(INSTRUMENT_NAMES)}")
            v, sig = (float(x) for x in pair)
            if not (math.isfinite(v) and math.isfinite(sig) and sig > 0):
                raise ValueError(f"instrument entry {name} needs a finite value and a sigma > 0, "
                                 f"got {pair!r}")
            inst[name] = (v, sig)
        object.__setattr__(self, "instrument", inst)
        d = np.asarray(self.outer_arm_m, dtype=float).reshape(-1)
        object.__setattr__(self, "outer_arm_m", d)
        P = np.asarray(self.covariance, dtype=float)
        object.__setattr__(self, "covariance", P)
        if d.shape != (2,):
            raise ValueError("outer_arm_m must have 2 entries (d_x, d_y)")
        vals = [self.r1_m, self.r2_m, *d, self.gyro_z_scale]
        if not all(math.isfinite(v) for v in vals):
            raise ValueError("calibration values must be finite")
        if max(abs(self.r1_m), abs(self.r2_m), *np.abs(d)) > 1.0:
            raise ValueError("calibrated arms over 1 m are not plausible")
        if P.shape != (5, 5) or not np.all(np.isfinite(P)):
            raise ValueError("covariance must be a finite 5x5 matrix")
        if np.any(np.linalg.eigvalsh(0.5 * (P + P.T)) < -1e-18):
            raise ValueError("covariance is not positive semi-definite")

    @property
    def vector(self) -> np.ndarray:
        """``[r1, r2, d_x, d_y, s_z]``, shape (5,)."""
        return np.array([self.r1_m, self.r2_m, *self.outer_arm_m, self.gyro_z_scale])

    @property
    def sigmas(self) -> np.ndarray:
        """1-sigma of :attr:`vector`, shape (5,)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def to_dict(self) -> dict[str, Any]:
        """The YAML/JSON layout: noise keys on top, estimates under ``northfinder``."""
        s = self.sigmas
        out: dict[str, Any] = {k: float(v) for k, v in self.noise.items()}
        out["northfinder"] = {
            "r1_m": float(self.r1_m), "r1_sigma_m": float(s[0]),
            "r2_m": float(self.r2_m), "r2_sigma_m": float(s[1]),
            "outer_arm_m": [float(x) for x in self.outer_arm_m],
            "outer_arm_sigma_m": [float(s[2]), float(s[3])],
            "gyro_z_scale": float(self.gyro_z_scale), "gyro_z_scale_sigma": float(s[4]),
            "covariance": {"names": list(CALIB_NAMES),
                           "matrix": [[float(x) for x in row] for row in self.covariance]},
            "observable": {k: bool(v) for k, v in self.observable.items()},
            "source": self.source,
        }
        if self.instrument:
            out["northfinder"]["instrument"] = {
                name: {"value": v, "sigma": sig, "unit": P.EXTENDED_BY_NAME[name].si_unit}
                for name, (v, sig) in self.instrument.items()}
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ArmCalibration:
        """Inverse of :meth:`to_dict`."""
        if not isinstance(d, dict) or not isinstance(d.get("northfinder"), dict):
            raise ValueError("calibration file has no 'northfinder:' section")
        nf = d["northfinder"]
        try:
            P = np.array(nf["covariance"]["matrix"], dtype=float)
            names = tuple(nf["covariance"].get("names", CALIB_NAMES))
            if names != CALIB_NAMES:
                raise ValueError(f"covariance names must be {list(CALIB_NAMES)}")
            inst = {name: (float(e["value"]), float(e["sigma"]))
                    for name, e in dict(nf.get("instrument") or {}).items()}
            return cls(float(nf["r1_m"]), float(nf["r2_m"]), np.array(nf["outer_arm_m"], float),
                       float(nf.get("gyro_z_scale", 0.0)), P, dict(nf.get("observable", {})),
                       {k: v for k, v in d.items() if k != "northfinder"},
                       str(nf.get("source", "")), inst)
        except (KeyError, TypeError) as e:
            raise ValueError(f"calibration file is missing or has a malformed entry: {e}") from None


def calibrate(log: ImuLog, noise: ImuNoise, opts: ModelOptions | None = None, *,
              lat_rad: float | None = None, source: str = "", require_arms: bool = True,
              noise_fixed: bool = False, base_fixed: bool = False
              ) -> tuple[ArmCalibration, Estimate]:
    """Estimate the arms and scale factor of ``log`` with ``smooth``'s choices
    (graph.noise_fit.smooth_adaptive: the noise levels from the log unless ``noise_fixed``,
    the user's file; the moving base tried on a turning table unless ``base_fixed``; the bias
    walk where the residuals drift): a calibration at a noise model the log does not fit would
    carry sigmas too small by the square root of its chi2/dof into every later run. The file's
    noise keys are the levels solved with.

    Unobservable entries are kept at their prior (value and variance, correlations dropped: the
    batch's Estimate already holds them so). Raises NorthfinderError when ``require_arms`` and
    neither inner arm is observable (such a file would only repeat the prior), and when a note
    says the estimate is not to be trusted (a misfit of the user's noise model, residuals that
    still drift, no convergence): a later run would take its sigmas as a prior, unseen.
    """
    # the batch (and GTSAM) load when a calibration runs: the file reader, ``kf`` and ``info``
    # use ArmCalibration without them (graph.model also holds it as a prior)
    from northfinder.graph.misfit import UNTRUSTED
    from northfinder.graph.model import ModelOptions
    from northfinder.graph.noise_fit import smooth_adaptive

    o = ModelOptions() if opts is None else opts
    fit = smooth_adaptive(log, noise, o, lat_rad=log.latitude_rad if lat_rad is None else lat_rad,
                          noise_fixed=noise_fixed, segment_fixed=o.bias_segment_s is not None,
                          base_fixed=base_fixed, method="fg-calibrate")
    est, noise = fit.estimate, fit.noise
    obs = {k: est.observable[k] for k in P.CALIBRATED_NAMES}
    if require_arms and not (obs["r1"] or obs["r2"]):
        reason = "; ".join(est.notes) or "the motion does not excite the arms"
        raise NorthfinderError(f"the arms are not observable from this log ({reason})")
    untrusted = [n for n in est.notes if UNTRUSTED in n]
    if untrusted:   # a later --calib run would take these sigmas as a prior, unseen
        raise NorthfinderError(f"no calibration written: {'; '.join(untrusted)}")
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


__all__ = ["CALIB_NAMES", "ArmCalibration", "calibrate"]
