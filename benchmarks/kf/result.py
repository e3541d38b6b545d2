"""The KF baseline's result, with the same JSON keys as the factor-graph ``smooth`` command.

Angles are degrees and arms metres in the JSON (``*_deg``, ``*_m``); everything else SI.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: JSON keys of :meth:`KfResult.to_json_dict`, in order
JSON_KEYS: tuple[str, ...] = (
    "heading_deg", "heading_sigma_deg", "pitch_deg", "roll_deg",
    "r1_m", "r1_sigma_m", "r2_m", "r2_sigma_m", "outer_arm_m",
    "accel_bias_mps2", "accel_bias_sigma_mps2", "gyro_bias_radps", "gyro_bias_sigma_radps",
    "observable", "method", "duration_s", "samples", "runtime_s", "series",
)


@dataclass(frozen=True)
class KfResult:
    """Estimates of one KF run (see :func:`benchmarks.kf.run_kf`).

    Attributes
    ----------
    heading_deg, heading_sigma_deg : float
        Heading [deg] in [0, 360) and its 1-sigma: of the base when an encoder exists, else of
        the IMU at the first sample.
    pitch_deg, roll_deg : float
        Pitch and roll [deg] of the same frame.
    r1_m, r1_sigma_m, r2_m, r2_sigma_m : float
        Inner arms [m] and 1-sigma (0 when not estimated).
    outer_arm_m, outer_arm_sigma_m : ndarray, shape (2,)
        Outer arm ``(d_x, d_y)`` [m] and 1-sigma.
    accel_bias_mps2, accel_bias_sigma_mps2 : ndarray, shape (3,)
        Accelerometer bias (body) [m/s^2] and 1-sigma.
    gyro_bias_radps, gyro_bias_sigma_radps : ndarray, shape (3,)
        Gyro bias (body) [rad/s] and 1-sigma.
    observable : dict
        Per name, whether the data reduced the prior sigma at least ~3x.
    method : str
        ``kf-none``, ``kf-comp`` or ``kf-aug``.
    duration_s : float
        Log duration [s].
    samples : int
        IMU samples used.
    runtime_s : float
        Wall time of the run [s].
    series : dict
        Decimated time series (lists) of estimates and sigmas for convergence plots.
    heading_frame : str
        ``base`` or ``imu_t0``.
    pitch_sigma_deg, roll_sigma_deg : float
        1-sigma of pitch and roll [deg].
    """

    heading_deg: float
    heading_sigma_deg: float
    pitch_deg: float
    roll_deg: float
    r1_m: float
    r1_sigma_m: float
    r2_m: float
    r2_sigma_m: float
    outer_arm_m: np.ndarray
    outer_arm_sigma_m: np.ndarray
    accel_bias_mps2: np.ndarray
    accel_bias_sigma_mps2: np.ndarray
    gyro_bias_radps: np.ndarray
    gyro_bias_sigma_radps: np.ndarray
    observable: dict[str, bool]
    method: str
    duration_s: float
    samples: int
    runtime_s: float
    series: dict[str, list[Any]] = field(default_factory=dict)
    heading_frame: str = "imu_t0"
    pitch_sigma_deg: float = float("nan")
    roll_sigma_deg: float = float("nan")

    def to_json_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict with exactly :data:`JSON_KEYS`."""
        def vec(x: np.ndarray) -> list[float]:
            return [float(v) for v in np.asarray(x).reshape(-1)]

        return {
            "heading_deg": float(self.heading_deg),
            "heading_sigma_deg": float(self.heading_sigma_deg),
            "pitch_deg": float(self.pitch_deg),
            "roll_deg": float(self.roll_deg),
            "r1_m": float(self.r1_m),
            "r1_sigma_m": float(self.r1_sigma_m),
            "r2_m": float(self.r2_m),
            "r2_sigma_m": float(self.r2_sigma_m),
            "outer_arm_m": vec(self.outer_arm_m),
            "accel_bias_mps2": vec(self.accel_bias_mps2),
            "accel_bias_sigma_mps2": vec(self.accel_bias_sigma_mps2),
            "gyro_bias_radps": vec(self.gyro_bias_radps),
            "gyro_bias_sigma_radps": vec(self.gyro_bias_sigma_radps),
            "observable": {k: bool(v) for k, v in self.observable.items()},
            "method": self.method,
            "duration_s": float(self.duration_s),
            "samples": int(self.samples),
            "runtime_s": float(self.runtime_s),
            "series": {k: [(float(x) if np.isscalar(x) else vec(x)) for x in v]
                       for k, v in self.series.items()},
        }
