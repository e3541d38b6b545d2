"""Estimates with sigmas in the JSON contract every estimator writes (``smooth``, ``kf``, ...).

Heading of the base ``C_nt`` when an encoder exists, else of the IMU at the first sample;
``heading_sigma = sqrt(J P J^T)`` with ``J = d heading / d delta`` for ``R Exp(delta)``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from northfinder.factors.attitude import euler_from_C, euler_jacobian, wrap_pi
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.units import ARCSEC, DEG
from northfinder.graph import parameters as P


def attitude_with_sigma(C: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(heading, pitch, roll) [rad] and their 1-sigma [rad] from ``C`` and its tangent
    covariance."""
    J = euler_jacobian(C)
    cov = J @ P @ J.T
    return np.array(euler_from_C(C)), np.sqrt(np.clip(np.diag(cov), 0, None))


#: version of the JSON contract (the unversioned one before it counts as 1)
SCHEMA_VERSION = "2.1"


_H, _PI, _RO = P.index("heading"), P.index("pitch"), P.index("roll")
_R1, _R2, _SZ = P.index("r1"), P.index("r2"), P.index("gyro_z_scale")
_OUTER = slice(P.index("outer_arm_x"), P.index("outer_arm_y") + 1)


def display_unit(p: P.Parameter) -> tuple[str, float]:
    """The unit a parameter is shown in and its SI value: degrees for the attitude, else the
    parameter table's display unit (:meth:`Estimate.summary` and :meth:`Estimate.to_dataframe`)."""
    return ("deg", DEG) if p.group == "attitude" else (p.display_unit, p.per_display)


def _floats(x: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(x).reshape(-1)]


@dataclass(frozen=True)
class Estimate:
    """A north-finder solution with 1-sigma uncertainties (SI, radians), for every estimator
    (factor-graph batch / window, calibration, plan, KF).

    Attributes
    ----------
    values : ndarray, shape (14,)
        The parameter vector in the order of :mod:`graph.parameters` [SI, rad].
    sigmas : ndarray, shape (14,)
        Their 1-sigma [SI, rad] (0 for a value given, not estimated).
    covariance : ndarray, shape (14, 14)
        Covariance of ``values`` [SI^2] (non-observable entries at their prior variance, their
        correlations dropped).
    observable : dict
        The verdict (:mod:`graph.verdict`), name -> bool.
    method : str
        ``fg-batch``, ``fg-window``, ``fg-calibrate``, ``plan``, ``kf-none|comp|aug``.
    duration_s : float
        Log duration [s].
    samples : int
        IMU samples used.
    runtime_s : float
        Wall time [s].
    heading_of : str
        ``base`` (encoder) or ``imu_t0``.
    notes : tuple of str
        Remarks for the reader.
    at_prior : dict
        Name -> reason in words, for every parameter that is not observable.
    series : dict or None
        Convergence time series (KF, window), key -> array with one row per epoch.
    extra : dict
        Method-specific diagnostics, written at the top level of the JSON.
    """

    values: np.ndarray
    sigmas: np.ndarray
    covariance: np.ndarray
    observable: dict[str, bool]
    method: str
    duration_s: float
    samples: int
    runtime_s: float
    heading_of: str = "base"
    notes: tuple[str, ...] = ()
    at_prior: dict[str, str] = field(default_factory=dict)
    series: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        x = np.asarray(self.values, dtype=float).reshape(-1)
        s = np.asarray(self.sigmas, dtype=float).reshape(-1)
        C = np.asarray(self.covariance, dtype=float)
        if x.shape != (P.N_PARAMS,) or s.shape != (P.N_PARAMS,):
            raise ValueError(f"values and sigmas need {P.N_PARAMS} entries "
                             f"({', '.join(P.NAMES)}), got {x.shape} and {s.shape}")
        if C.shape != (P.N_PARAMS, P.N_PARAMS):
            raise ValueError(f"covariance must be {P.N_PARAMS}x{P.N_PARAMS}, got {C.shape}")
        if set(self.observable) != set(P.NAMES):
            raise ValueError(f"observable must name exactly {', '.join(P.NAMES)}")
        object.__setattr__(self, "values", x)
        object.__setattr__(self, "sigmas", s)
        object.__setattr__(self, "covariance", C)
        object.__setattr__(self, "observable", {n: bool(self.observable[n]) for n in P.NAMES})

    def value(self, name: str) -> float:
        """Value of parameter ``name`` [SI, rad]."""
        return float(self.values[P.index(name)])

    def sigma(self, name: str) -> float:
        """1-sigma of parameter ``name`` [SI, rad]."""
        return float(self.sigmas[P.index(name)])

    heading = property(lambda self: float(self.values[_H]), doc="heading [rad]")
    pitch = property(lambda self: float(self.values[_PI]), doc="pitch [rad]")
    roll = property(lambda self: float(self.values[_RO]), doc="roll [rad]")
    heading_sigma = property(lambda self: float(self.sigmas[_H]), doc="[rad]")
    pitch_sigma = property(lambda self: float(self.sigmas[_PI]), doc="[rad]")
    roll_sigma = property(lambda self: float(self.sigmas[_RO]), doc="[rad]")
    gyro_bias = property(lambda self: self.values[P.GYRO_BIAS].copy(), doc="(3,) [rad/s]")
    gyro_bias_sigma = property(lambda self: self.sigmas[P.GYRO_BIAS].copy(), doc="(3,) [rad/s]")
    accel_bias = property(lambda self: self.values[P.ACCEL_BIAS].copy(), doc="(3,) [m/s^2]")
    accel_bias_sigma = property(lambda self: self.sigmas[P.ACCEL_BIAS].copy(),
                                doc="(3,) [m/s^2]")
    arms = property(lambda self: self.values[P.ARMS].copy(), doc="[r1, r2, d_x, d_y] [m]")
    arms_sigma = property(lambda self: self.sigmas[P.ARMS].copy(), doc="(4,) [m]")
    gyro_z_scale = property(lambda self: float(self.values[_SZ]), doc="[ratio]")
    gyro_z_scale_sigma = property(lambda self: float(self.sigmas[_SZ]), doc="[ratio]")

    @property
    def arms_cov(self) -> np.ndarray:
        """Covariance (5, 5) of ``[r1, r2, d_x, d_y, s_z]`` (a calibration file's block)."""
        return self.covariance[P.CALIBRATED, P.CALIBRATED].copy()

    def to_json_dict(self) -> dict[str, Any]:
        """The JSON contract (docs/schema/estimate.schema.json; key names fixed for scripts)."""
        x, s = self.values, self.sigmas
        d: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "heading_deg": x[_H] / DEG % 360.0,
            "heading_sigma_deg": s[_H] / DEG,
            "heading_of": self.heading_of,
            "pitch_deg": x[_PI] / DEG, "pitch_sigma_deg": s[_PI] / DEG,
            "roll_deg": x[_RO] / DEG, "roll_sigma_deg": s[_RO] / DEG,
            "r1_m": float(x[_R1]), "r1_sigma_m": float(s[_R1]),
            "r2_m": float(x[_R2]), "r2_sigma_m": float(s[_R2]),
            "outer_arm_m": _floats(x[_OUTER]),
            "outer_arm_sigma_m": _floats(s[_OUTER]),
            "accel_bias_mps2": _floats(x[P.ACCEL_BIAS]),
            "accel_bias_sigma_mps2": _floats(s[P.ACCEL_BIAS]),
            "gyro_bias_radps": _floats(x[P.GYRO_BIAS]),
            "gyro_bias_sigma_radps": _floats(s[P.GYRO_BIAS]),
            "gyro_z_scale": float(x[_SZ]),
            "gyro_z_scale_sigma": float(s[_SZ]),
            "covariance": {"names": list(P.NAMES), "units": [p.si_unit for p in P.PARAMETERS],
                           "matrix": [_floats(row) for row in self.covariance]},
            "observable": dict(self.observable),
            "at_prior": dict(self.at_prior),
            "method": self.method, "duration_s": float(self.duration_s),
            "samples": int(self.samples), "runtime_s": float(self.runtime_s),
            "notes": list(self.notes),
        }
        if self.series is not None:
            d["series"] = {k: np.asarray(v, dtype=float).tolist() for k, v in self.series.items()}
        d.update(self.extra)
        return d

    def to_dataframe(self) -> Any:
        """One row per parameter of :mod:`graph.parameters`, for pandas users.

        Columns: ``name``, ``value`` and ``sigma`` in the unit ``unit`` of :meth:`summary`
        (:func:`display_unit`: attitude in degrees, heading wrapped to [0, 360 deg)),
        ``observable`` (bool), ``at_prior`` (the reason when not observable, else None), and
        ``value_si``, ``sigma_si``, ``si_unit``.

        Raises
        ------
        ImportError
            pandas is not installed (``pip install 'northfinder[pandas]'``).
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Estimate.to_dataframe needs pandas: pip install "
                              "'northfinder[pandas]'") from None
        rows = []
        for p in P.PARAMETERS:
            v_si, s_si = float(self.values[p.index]), float(self.sigmas[p.index])
            if p.name == "heading":
                v_si %= 2.0 * np.pi
            unit, per = display_unit(p)
            rows.append({"name": p.name, "value": v_si / per, "sigma": s_si / per, "unit": unit,
                         "observable": self.observable[p.name],
                         "at_prior": None if self.observable[p.name]
                         else self.at_prior.get(p.name, "at prior"),
                         "value_si": v_si, "sigma_si": s_si, "si_unit": p.si_unit})
        return pd.DataFrame(rows)

    def summary(self, truth: dict[str, Any] | None = None) -> str:
        """Human-readable table, with the truth and the error in sigmas when given (attitude in
        degrees, the rest in the table's display units; the attitude's truth only for the base)."""
        tv = truth_vector(truth)
        if self.heading_of != "base":   # the truth is the base's attitude, not the IMU's at t0
            tv[P.ATTITUDE] = np.nan
        head = f"{'parameter':<15}{'estimate':>14}{'sigma':>12}  {'unit':<6}"
        if truth is not None:
            head += f"{'truth':>14}{'err/sigma':>11}"
        lines = [f"{self.method}: {self.samples} samples, {self.duration_s:.1f} s, "
                 f"solved in {self.runtime_s:.2f} s; heading of the "
                 + ("base (encoder)" if self.heading_of == "base" else "IMU at the first sample"),
                 head]
        if "instrument_model" in self.extra:
            why = self.extra.get("instrument_model_choice")
            lines.insert(1, f"instrument model: {self.extra['instrument_model']}"
                         + (f" ({why})" if why else ""))
        for p in P.PARAMETERS:
            unit, per = display_unit(p)
            v, s = self.values[p.index] / per, self.sigmas[p.index] / per
            if p.name == "heading":
                v %= 360.0
            line = f"{p.label:<15}{v:>14.6g}{s:>12.3g}  {unit:<6}"
            if truth is not None and np.isfinite(tv[p.index]):
                t = tv[p.index] / per
                err = v - t
                if p.name == "heading":
                    err = (err + 180) % 360 - 180
                line += f"{t:>14.6g}{(err / s if s > 0 else float('nan')):>11.2f}"
            if not self.observable[p.name]:
                line += f"   (not observable: {self.at_prior.get(p.name, 'at prior')})"
            lines.append(line)
        lines.append(f"heading sigma = {self.heading_sigma / ARCSEC:.2f} arcsec")
        lines.extend(f"note: {n}" for n in self.notes)
        return "\n".join(lines)


def truth_vector(truth: dict[str, Any] | None) -> np.ndarray:
    """The simulator truth (metadata keys) as a parameter vector (14,) [SI, rad]; NaN where it
    says nothing."""
    x = np.full(P.N_PARAMS, np.nan)
    if not truth:
        return x
    for name in ("heading", "pitch", "roll"):
        if truth.get(f"{name}_deg") is not None:
            x[P.index(name)] = float(truth[f"{name}_deg"]) * DEG
    for key, sl in (("gyro_bias_radps", P.GYRO_BIAS), ("accel_bias_mps2", P.ACCEL_BIAS)):
        if truth.get(key) is not None:
            x[sl] = np.asarray(truth[key], dtype=float)
    if truth.get("r1_m") is not None:
        x[P.index("r1")], x[P.index("r2")] = float(truth["r1_m"]), float(truth["r2_m"])
        if truth.get("outer_arm_m") is not None:
            x[P.index("outer_arm_x"):P.index("outer_arm_y") + 1] = truth["outer_arm_m"]
    if truth.get("gyro_z_scale") is not None:
        x[P.index("gyro_z_scale")] = float(truth["gyro_z_scale"])
    return x


def estimate_document(est: Estimate, noise: ImuNoise | None = None, log_path: Any = None,
                      series: dict[str, Any] | None = None, *,
                      config: dict[str, Any] | None = None) -> dict[str, Any]:
    """The JSON document of an estimate as every command writes it (``smooth``, ``kf``,
    ``report``; docs/schema/estimate.schema.json) and the Python API returns it.

    Parameters
    ----------
    est : Estimate
        The result.
    noise : ImuNoise, optional
        The IMU model it was made with: ``imu_model`` (its name) and ``imu_noise`` (its Kalibr
        keys and bias instabilities, SI).
    log_path : str or path, optional
        The log it was made from (``log``).
    series : dict, optional
        Time series replacing ``est.series`` (``series``, key -> array, one row per epoch).
    config : dict, optional
        The options it ran with, by option name (``config``; omitted when empty).

    Returns
    -------
    dict
        JSON-ready (floats, lists, strings).
    """
    out = est.to_json_dict()
    if noise is not None:
        out["imu_model"] = noise.name
        out["imu_noise"] = noise.to_dict()
    if log_path is not None:
        out["log"] = str(log_path)
    if series is not None:
        out["series"] = {k: np.asarray(v).tolist() for k, v in series.items()}
    if config:
        out["config"] = dict(config)
    return out


def heading_error(est_rad: float, true_rad: float) -> float:
    """Wrapped heading error [rad] in [-pi, pi)."""
    return float(wrap_pi(est_rad - true_rad))


__all__ = ["Estimate", "attitude_with_sigma", "display_unit", "estimate_document",
           "euler_jacobian", "heading_error", "SCHEMA_VERSION", "truth_vector"]
