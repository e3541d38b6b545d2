"""Experiment planning: the Cramer-Rao sigmas of a planned turntable run before anyone runs it::

    P = (J^T W J)^-1  at the truth x0,   J = d e(x) / dx  of the north-finder graph,

evaluated on a NOISE-FREE simulation of the planned motion (constant errors kept) with the
factors weighted by the IMU's noise densities: the Fisher-information bound of ``smooth`` on a
log of that motion. Sigmas and verdict come from ``smooth``'s own code
(:func:`graph.batch.estimate_from_solution`), so a plan and a run never disagree on the rule.

Reference: the gyrocompass bound ``sigma_heading >= N / (OMEGA_IE cos(lat) sqrt(T))`` with a
modulation loss ``1 / sqrt(1 - |mean(exp(i theta(t)))|^2)`` when the horizontal gyro biases are
estimated alongside (see :func:`gyrocompass_bound`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import gtsam
import numpy as np

from northfinder.factors.accel_factor import rho_to_arms
from northfinder.factors.attitude import Rx, Ry, Rz
from northfinder.factors.earth import OMEGA_IE
from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.mount import mount_rotation
from northfinder.factors.preintegration import keyframe_indices
from northfinder.factors.units import ARCSEC, DEG
from northfinder.graph import keys as K
from northfinder.graph import parameters as P
from northfinder.graph.analysis.instrument_table import instrument_values
from northfinder.graph.batch import Solution, check_duration, estimate_from_solution
from northfinder.graph.linearize import GraphState, Layout, error
from northfinder.graph.model import Linearization, ModelOptions, build_graph
from northfinder.graph.parameters import NAMES, PARAMETERS
from northfinder.graph.results import Estimate
from northfinder.graph.schema import PLAN_ESTIMATE_KEYS, VERSIONS

#: parameters of a plan in print order: (observability key, label, unit label, scale to unit)
ROWS: tuple[tuple[str, str, str, float], ...] = tuple(
    (p.name, p.label, p.display_unit, p.per_display) for p in PARAMETERS)
#: ... and the extended instrument model's ten rows after them
EXTENDED_ROWS: tuple[tuple[str, str, str, float], ...] = ROWS + tuple(
    (p.name, p.label, p.display_unit, p.per_display) for p in P.INSTRUMENT_PARAMETERS)


def sigmas_of(est: Estimate) -> dict[str, float]:
    """1-sigma [SI, rad] of every parameter of ``est`` keyed as in :data:`ROWS`."""
    return {n: float(s) for n, s in zip(NAMES, est.sigmas, strict=True)}


def gyrocompass_bound(noise_density: float, lat_rad: float, duration_s: float,
                      theta_rad: np.ndarray | None = None) -> float:
    """Heading sigma bound [rad] from white gyro noise alone.

    ``N / (OMEGA_IE cos(lat) sqrt(T))``, times ``1 / sqrt(1 - |mean exp(i theta)|^2)`` when the
    table angles ``theta_rad`` (shape (n,), uniformly sampled in time) are given and the two
    horizontal gyro biases are estimated too (infinite for a table at rest).

    Parameters
    ----------
    noise_density : float
        Gyro white noise [rad/s/sqrt(Hz)].
    lat_rad : float
        Latitude [rad].
    duration_s : float
        Observation time [s].
    theta_rad : ndarray, shape (n,), optional
        Table angle over the run [rad].
    """
    cos_lat = math.cos(lat_rad)
    if cos_lat <= 1e-12 or duration_s <= 0:
        return math.inf
    base = noise_density / (OMEGA_IE * cos_lat * math.sqrt(duration_s))
    if theta_rad is None:
        return base
    m = abs(complex(np.mean(np.cos(theta_rad)), np.mean(np.sin(theta_rad))))
    loss = 1.0 - m * m
    return base / math.sqrt(loss) if loss > 1e-12 else math.inf


def truth_values(sc: Any, t_kf: np.ndarray, extended: bool = False
                 ) -> tuple[gtsam.Values, Linearization]:
    """Graph values and linearisation point at the truth of scenario ``sc``.

    Parameters
    ----------
    sc : sim.scenario.Scenario
        The planned scenario.
    t_kf : ndarray, shape (K+1,)
        Keyframe times [s].
    extended : bool
        Also the extended model's keys (mount tilt, gyro extras, encoder errors) at the
        scenario's instrument truth (:func:`instrument_truth`); the keyframe attitudes then
        carry the mount tilt.
    """
    theta = np.asarray(sc.profile.evaluate(t_kf)[0], float)
    C_nt = sc.C_nt
    eps, phi = sc.wobble_rad, sc.wobble_phase_rad
    inst = instrument_truth(sc) if extended else None
    C_rb = mount_rotation(np.array(sc.installation.mount_tilt_rad)) if extended else np.eye(3)
    R_kf = np.array([C_nt @ Rx(eps * math.cos(a + phi)) @ Ry(eps * math.sin(a + phi)) @ Rz(a)
                     @ C_rb for a in theta])
    v = gtsam.Values()
    for k, R in enumerate(R_kf):
        v.insert(K.R(k), gtsam.Rot3(R))
    v.insert(K.T, gtsam.Rot3(C_nt))
    b_g = np.asarray(sc.imu.gyro_bias_radps, float)
    s = float(sc.imu.gyro_z_scale)
    v.insert(K.G, b_g)
    v.insert(K.S, np.array([s]))
    v.insert(K.A, np.asarray(sc.imu.accel_bias_mps2, float))
    v.insert(K.P, rho_to_arms(np.array(sc.rho_x_b), np.array(sc.rho_y_b)))
    x_g = None
    if inst is not None:
        x_g = inst[P.GYRO_EXTRA].copy()
        v.insert(K.M, inst[P.MOUNT_TILT].copy())
        v.insert(K.X, x_g)
        v.insert(K.E, inst[P.ENCODER_ERRORS].copy())
    return v, Linearization(b_g.copy(), s, R_kf, x_g)


def instrument_truth(sc: Any) -> np.ndarray:
    """The extended model's ten terms at the truth of ``sc``, as a (24,) parameter vector
    whose :data:`graph.parameters.INSTRUMENT` slice holds them (the first 14 entries zero) [SI];
    the mapping of graph.analysis.instrument_table.instrument_values (the mount tilt includes
    the co-rotating rotor wobble)."""
    ins, sen = sc.installation, sc.sensor
    v = instrument_values(ins.mount_tilt_rad, sc.wobble_rad, sc.wobble_phase_rad,
                          sen.gyro_matrix_error, sen.gyro_z_asymmetry, ins.encoder_harmonics_rad,
                          ins.encoder_harmonic_phases_rad, ins.encoder_latency_s)
    x = np.zeros(P.N_EXTENDED)
    x[P.INSTRUMENT] = [v[n] for n in P.INSTRUMENT_NAMES]
    return x


@dataclass(frozen=True)
class Plan:
    """Predicted 1-sigma uncertainties of a planned experiment.

    Attributes
    ----------
    profile : str
        Table motion (the profile's description).
    estimate : Estimate
        Sigmas and observability (values are the planned truth).
    bound_rad : float
        Gyrocompass bound with modulation loss [rad] (:func:`gyrocompass_bound`).
    imu : str
        IMU noise model name (the estimator's weighting).
    latitude_deg, duration_s, rate_hz : float
        The planned site and run.
    runtime_s : float
        Planning time [s].
    """

    profile: str
    estimate: Estimate
    bound_rad: float
    imu: str
    latitude_deg: float
    duration_s: float
    rate_hz: float
    runtime_s: float

    @property
    def extended(self) -> bool:
        """True when planned with the extended instrument model."""
        return "instrument" in self.estimate.extra

    @property
    def rows(self) -> tuple[tuple[str, str, str, float], ...]:
        """The table's rows: :data:`ROWS`, or :data:`EXTENDED_ROWS` for the extended model."""
        return EXTENDED_ROWS if self.extended else ROWS

    @property
    def sigmas(self) -> dict[str, float]:
        """Sigma of every parameter (SI, rad), keys as in :attr:`rows`."""
        out = sigmas_of(self.estimate)
        out.update({n: float(e["sigma"]) for n, e in self.instrument.items()})
        return out

    @property
    def instrument(self) -> dict[str, Any]:
        """The extended model's terms (``Estimate.extra["instrument"]``; empty for basic)."""
        return dict(self.estimate.extra.get("instrument", {}))

    @property
    def observable(self) -> dict[str, bool]:
        """Observable flag of every row."""
        out = dict(self.estimate.observable)
        out.update({n: bool(e["observable"]) for n, e in self.instrument.items()})
        return out

    @property
    def reasons(self) -> dict[str, str]:
        """Why each row that is not observable rests on its prior (graph.verdict's words)."""
        out = dict(self.estimate.at_prior)
        out.update({n: e["at_prior"] for n, e in self.instrument.items() if "at_prior" in e})
        return out

    def to_json_dict(self) -> dict[str, Any]:
        """``smooth``'s key names for the sigmas, plus the plan's description."""
        e = self.estimate.to_json_dict()
        d: dict[str, Any] = {"schema_version": VERSIONS["plan"], "profile": self.profile,
                             "imu": self.imu, "latitude_deg": self.latitude_deg,
                             "duration_s": self.duration_s, "rate_hz": self.rate_hz}
        d.update({k: e[k] for k in PLAN_ESTIMATE_KEYS})
        d["heading_sigma_arcsec"] = self.estimate.heading_sigma / ARCSEC
        d["gyrocompass_bound_deg"] = (self.bound_rad / DEG if math.isfinite(self.bound_rad)
                                      else None)
        d["method"] = "plan (Fisher information of a noise-free simulation)"
        d["runtime_s"] = self.runtime_s
        if self.extended:
            d["instrument_model"] = "extended"
            d["instrument"] = {n: {k: v for k, v in item.items() if not k.startswith("value")}
                               for n, item in self.instrument.items()}
        return d


def plan_experiment(sc: Any, noise: ImuNoise | None = None,
                    opts: ModelOptions = ModelOptions(), *, progress: Any = None) -> Plan:
    """Predict the estimator's sigmas for scenario ``sc``.

    Parameters
    ----------
    sc : sim.scenario.Scenario
        The planned experiment (its IMU noise is switched off for the simulation).
    noise : ImuNoise, optional
        Estimator weighting; default the scenario IMU's noise model.
    opts : ModelOptions
        Estimator model options (keyframe spacing, encoder use, arm prior).
    progress : callable, optional
        Called with a short stage name before each step (for a progress bar).
    """
    from northfinder.sim.simulator import simulate

    t_start = time.perf_counter()
    step = progress or (lambda _name: None)
    if noise is None:
        noise = sc.imu.site_noise
    free_imu = replace(sc.imu, noise=None)
    enc = sc.encoder
    if enc is not None:
        enc = replace(enc, noise_rad=0.0, resolution_rad=0.0)
    sc0 = replace(sc, imu=free_imu, encoder=enc)
    step("simulate")
    log: ImuLog = simulate(sc0)
    check_duration(log, opts, "a planned run")
    kf = keyframe_indices(log.t, opts.keyframe_s)
    values, lin = truth_values(sc0, log.t[kf], opts.extended)
    if not (opts.use_encoder and log.has_encoder):
        # without an encoder the graph's base frame is the IMU at the first sample
        values.update(K.T, gtsam.Rot3(lin.R_kf[0]))
    step("build graph")
    built = build_graph(log, noise, opts, kf, lin, lat_rad=sc.latitude_rad)
    tl = built.stack.tilt      # the moving base at rest: zero tilt coefficients
    for i in range(0 if tl is None else tl.n_coef):
        values.insert(K.tilt_coefficient(i), np.zeros(tl.dim if tl is not None else 2))
    state = GraphState.from_values(values, Layout.of(built.stack))
    sol = Solution(built, state, values, error(built.stack, state), 0, 0)
    step("marginals")
    est = estimate_from_solution(log, noise, opts, sol, sc.latitude_rad, t_start, "plan")
    theta = sc.profile.evaluate(log.t)[0]
    bound = gyrocompass_bound(noise.gyroscope_noise_density, sc.latitude_rad, log.duration_s,
                              theta)
    return Plan(sc.profile.description, est, bound, noise.name, sc.latitude_rad / DEG,
                log.duration_s, sc.rate_hz, time.perf_counter() - t_start)


def _cell(p: Plan, key: str, scale: float) -> str:
    s = p.sigmas[key] / scale
    txt = f"{s:.3g}"
    return txt if p.observable.get(key, True) else f"({txt})*"


def _label_width(plans: list[Plan]) -> int:
    """Width of the label column: the basic table's 15, wider for the extended rows."""
    return 26 if any(p.extended for p in plans) else 15


def reason_lines(p: Plan, prefix: str = "at prior") -> list[str]:
    """The extended model's reasons, one line per distinct reason with the parameters it names
    (empty for the basic model, whose notes say it)."""
    if not p.extended:
        return []
    by_reason: dict[str, list[str]] = {}
    for name, why in p.reasons.items():
        by_reason.setdefault(why, []).append(name)
    return [f"{prefix}: {', '.join(names)}: {why}" for why, names in by_reason.items()]


def format_plan(p: Plan) -> str:
    """One plan as a table: parameter, predicted sigma, unit, observable."""
    lw = _label_width([p])
    lines = [f"plan: {p.profile}; {p.duration_s:g} s at {p.rate_hz:g} Hz, latitude "
             f"{p.latitude_deg:g} deg, IMU {p.imu}; heading of the "
             + ("base (encoder)" if p.estimate.heading_of == "base"
                else "IMU at the first sample")
             + ("; extended instrument model" if p.extended else ""),
             f"{'parameter':<{lw}}{'sigma':>12}  {'unit':<7}observable"]
    obs, sig = p.observable, p.sigmas
    for key, label, unit, scale in p.rows:
        lines.append(f"{label:<{lw}}{sig[key] / scale:>12.3g}  {unit:<7}"
                     + ("yes" if obs.get(key, True) else "NO: at prior"))
    if math.isfinite(p.bound_rad):
        lines.append(f"gyrocompass bound (white gyro noise, biases free): "
                     f"{p.bound_rad / ARCSEC:.3g} arcsec")
    lines.extend(reason_lines(p))
    lines.extend(f"note: {n}" for n in p.estimate.notes)
    return "\n".join(lines)


def format_comparison(plans: list[Plan]) -> str:
    """Several plans side by side: one row per parameter, one column per plan.

    ``(x)*`` marks a parameter the motion leaves unobservable (sigma at its prior).
    """
    w = max(14, *(min(len(p.profile), 26) + 2 for p in plans))
    lw = _label_width(plans)
    head = f"{'parameter':<{lw}}{'unit':<8}" + "".join(f"{p.profile[:w - 2]:>{w}}" for p in plans)
    lines = [f"plan comparison: latitude {plans[0].latitude_deg:g} deg, IMU {plans[0].imu}"
             + ("; extended instrument model" if plans[0].extended else ""), head]
    lines.append(f"{'duration':<{lw}}{'s':<8}" + "".join(f"{p.duration_s:>{w}.4g}" for p in plans))
    for key, label, unit, scale in plans[0].rows:
        lines.append(f"{label:<{lw}}{unit:<8}" + "".join(f"{_cell(p, key, scale):>{w}}"
                                                       for p in plans))
    lines.append("(x)* = not observable with this motion: the value stays at its prior sigma")
    for p in plans:
        lines.extend(reason_lines(p, f"at prior [{p.profile}]"))
        for n in p.estimate.notes:
            lines.append(f"note [{p.profile}]: {n}")
    return "\n".join(lines)


__all__ = ["Plan", "plan_experiment", "gyrocompass_bound", "truth_values", "format_plan",
           "format_comparison", "sigmas_of", "ROWS", "EXTENDED_ROWS", "instrument_truth",
           "reason_lines"]
