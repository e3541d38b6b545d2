"""Cramer-Rao bound of the north-finder parameters from the SIMULATOR's own model::

    I(x) = sum_k J_k^T W_k J_k + P0^-1,   J_k = d y_k / d x,   CRB = I^-1

with ``y_k`` the noise-free simulated gyro and accelerometer samples (interval means, or block
means of ``block`` samples), ``J`` by central finite differences of whole simulated logs
(:func:`sim.simulate` with the scenario perturbed), ``W_k = diag(1/sigma_g^2, 1/sigma_a^2)`` from
the white-noise densities only (``sigma = density / sqrt(block dt)``; bias random walks and
encoder noise ignored: the table angle is taken as known, which the 1-arcsec encoder nearly
gives). Parameters ``x`` = heading, pitch, roll, gyro bias (3), accelerometer bias (3),
r1, r2, d_x, d_y, z-gyro scale error. ``P0`` holds the same weak priors the estimators use
(``graph.model.prior_sigmas``: gyro and accelerometer bias and scale priors of the noise model,
arm prior 0.1 m; none on the angles). No estimator factor is used.

``model="extended"`` bounds the factor graph's extended instrument model: ``x`` also holds the
mount tilt (2), the x/y gyros' z-rate sensitivity (2) and the z-scale asymmetry (the simulator's
``Installation.mount_tilt_rad``, ``SensorErrors.gyro_matrix_error[0:2, 2]`` and
``gyro_z_asymmetry``, which are the estimator's parameters one to one, graph.parameters), with the
estimator's own priors on them (``graph.model.prior_vectors`` of
``ModelOptions(instrument_model="extended")``). The encoder's harmonics and latency do not enter:
the table angle is taken as known, so the bound is one of a perfect encoder.

``theta_modes=K`` (for logs without an encoder) drops that knowledge: the table angle becomes
``(1 + k_s) theta(t) + k_d t + sum_k a_k sin(2 pi f_k t)``, ``f_k = k / (4 T)``, k = 1..K, with
``k_s`` (``table_angle_scale``: the angle error a z-gyro scale error makes), ``k_d``
(``table_angle_drift``: a z-gyro bias's) and the amplitudes ``a_k`` as nuisance parameters
without a prior (all zero at t = 0, where the heading of a log without an encoder is defined), so
what is known of the angle comes from the gyros as in the estimator. A restricted nuisance space
with no fast angle errors: it assumes the estimator knows that the table follows its command but
for slow errors, which an estimator without an encoder cannot know, and so it is **optimistic**
wherever a parameter's signature in the z gyro has fast parts the angle could equally have. The
z-scale asymmetry is such a parameter: its angle error ``a * integral |w| dt`` bends at every
reversal, which the slow modes cannot draw, so they see the asymmetry to ~2 ppm from the z gyro
alone, while a free angle absorbs it and leaves it to gyrocompassing (~40 ppm on a 3-min
reciprocating log), and its angle drift ``a * mean |w|`` then costs heading: extended bound 132.5"
with 4-64 slow modes, 145.6" with a free angle, fg-ext's sigma 145.7" (3-min reciprocating,
nav-fog, seed-0 instrument of benchmarks.real_instruments).

``theta_knot_s=h`` (for logs without an encoder) leaves the angle free: a cubic B-spline with
knots every ``h`` seconds on top of the motion, its coefficients eliminated
(:mod:`benchmarks.crb_angle`), the angle kept at ``t = 0``. The bound grows as ``h`` shrinks and
settles once the knots resolve the motion's ramps (3-min reciprocating, extended: 130.5" at
2 s, 143.4" at 1 s, 144.7" at 0.5 s, 145.60" at 0.25 s, 145.61" at 0.125 and 0.0625 s); this
is the bound an estimator that does not know the table's motion can reach.

The closed-form gyrocompass bound for comparison: ``sigma_heading >= N / (OMEGA_IE cos(lat)
sqrt(T))`` with ``N`` the gyro white-noise density [rad/sqrt(s)].

Run: ``python -m northfinder.benchmarks.crb [--quick] [--minutes 10] [--out DIR]``.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from northfinder.factors.earth import OMEGA_IE
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.units import ARCSEC, DPH, MM, PPM, UG
from northfinder.graph import parameters as pt
from northfinder.sim.profiles import Profile

#: parameter names, in the order of the information matrix (graph.parameters)
CRB_PARAMS: tuple[str, ...] = pt.NAMES
#: finite-difference step per quantity (SI): angles [rad], gyro bias [rad/s],
#: accelerometer bias [m/s^2], arms [m], scale [ratio]
FD_STEP_OF_GROUP: dict[str, float] = {"attitude": 1e-5, "gyro_bias": 1e-8, "accel_bias": 1e-5,
                                      "arms": 1e-4, "gyro_z_scale": 1e-5}
FD_STEPS: tuple[float, ...] = tuple(FD_STEP_OF_GROUP[p.group] for p in pt.PARAMETERS)
#: the extended model's parameters that enter the IMU outputs (the encoder terms do not)
EXT_IMU_PARAMS: tuple[str, ...] = pt.INSTRUMENT_NAMES[:5]
#: parameter names of the extended bound, in order (graph.parameters' extended table, first 19)
CRB_PARAMS_EXTENDED: tuple[str, ...] = CRB_PARAMS + EXT_IMU_PARAMS
#: finite-difference steps of the five extra parameters [rad, rad, ratio]
FD_STEPS_EXTENDED: tuple[float, ...] = FD_STEPS + (1e-5,) * len(EXT_IMU_PARAMS)
#: finite-difference step of a table-angle mode amplitude [rad]
THETA_MODE_STEP: float = 1e-5
#: finite-difference steps of the table-angle drift [rad/s] and scale [ratio]
THETA_DRIFT_STEP: float = 1e-8
THETA_SCALE_STEP: float = 1e-5
#: the bounds :func:`crb` computes
CRB_MODELS: tuple[str, ...] = ("basic", "extended")


def gyrocompass_bound(gyro_noise_density: float, latitude_rad: float, duration_s: float) -> float:
    """Closed-form heading bound ``N / (OMEGA_IE cos(lat) sqrt(T))`` [rad].

    Parameters
    ----------
    gyro_noise_density : float
        Gyro white-noise density N [rad/s/sqrt(Hz)] = [rad/sqrt(s)].
    latitude_rad : float
        Latitude [rad] (|lat| < 90 deg).
    duration_s : float
        Averaging time T [s] (> 0).
    """
    if duration_s <= 0:
        raise ValueError(f"duration must be > 0 s, got {duration_s!r}")
    c = math.cos(latitude_rad)
    if c <= 1e-9:
        raise ValueError("the gyrocompass bound is infinite at the poles")
    return gyro_noise_density / (OMEGA_IE * c * math.sqrt(duration_s))


def param_vector(sc, model: str = "basic") -> np.ndarray:
    """True parameter vector of a scenario, shape (14,) (order :data:`CRB_PARAMS`) or (19,)
    with ``model="extended"`` (:data:`CRB_PARAMS_EXTENDED`)."""
    imu = sc.imu
    x = np.zeros(len(CRB_PARAMS_EXTENDED) if model == "extended" else pt.N_PARAMS)
    x[pt.ATTITUDE] = sc.heading_rad, sc.pitch_rad, sc.roll_rad
    x[pt.GYRO_BIAS] = imu.gyro_bias_radps
    x[pt.ACCEL_BIAS] = imu.accel_bias_mps2
    x[pt.ARMS] = sc.r1_m, sc.r2_m, *sc.outer_arm_m
    x[pt.GYRO_Z_SCALE] = imu.gyro_z_scale
    if model == "extended":
        G = np.asarray(sc.sensor.gyro_matrix_error, dtype=float)
        x[pt.MOUNT_TILT] = sc.installation.mount_tilt_rad
        x[pt.GYRO_XY_Z_SENSITIVITY] = G[0, 2], G[1, 2]
        x[pt.GYRO_Z_SCALE_ASYMMETRY] = sc.sensor.gyro_z_asymmetry
    return x


def _instrument_at(sc, x: np.ndarray) -> dict[str, Any]:
    """``sensor`` and ``installation`` of ``sc`` (noise-free: no bias instability) with the
    extended entries of ``x`` (19,) set; ``{}`` for a basic vector (14,)."""
    from dataclasses import replace

    if len(x) == pt.N_PARAMS:
        return {}
    G = np.array(sc.sensor.gyro_matrix_error, dtype=float)
    G[0, 2], G[1, 2] = x[pt.GYRO_XY_Z_SENSITIVITY]
    sensor = replace(sc.sensor, gyro_matrix_error=G,
                     gyro_z_asymmetry=float(x[pt.GYRO_Z_SCALE_ASYMMETRY][0]),
                     gyro_bias_instability=(0.0, 0.0, 0.0),
                     accel_bias_instability=(0.0, 0.0, 0.0))
    inst = replace(sc.installation, mount_tilt_rad=tuple(float(a) for a in x[pt.MOUNT_TILT]))
    return {"sensor": sensor, "installation": inst}


def scenario_at(sc, x: np.ndarray):
    """Noise-free, encoder-free copy of scenario ``sc`` at parameters ``x`` (14,) or, for the
    extended bound, (19,) (the other sensor and installation terms of ``sc`` kept)."""
    from northfinder.sim import ImuErrors, Scenario

    v = dict(zip(CRB_PARAMS, (float(a) for a in x[:pt.N_PARAMS]), strict=True))
    errs = ImuErrors(None, tuple(x[pt.GYRO_BIAS]), tuple(x[pt.ACCEL_BIAS]), v["gyro_z_scale"],
                     name=sc.imu.name)
    z = (sc.rho_x_b[2], sc.rho_y_b[2], sc.rho_z_b[2])
    return Scenario.with_arms(sc.latitude_rad, sc.height_m, v["heading"], v["pitch"],
                              v["roll"], sc.profile, errs, v["r1"], v["r2"],
                              (v["outer_arm_x"], v["outer_arm_y"]), z, rate_hz=sc.rate_hz,
                              wobble_rad=sc.wobble_rad, wobble_phase_rad=sc.wobble_phase_rad,
                              encoder=None, gravity_gradient=sc.gravity_gradient,
                              quad_nodes=sc.quad_nodes, **_instrument_at(sc, x))


def theta_mode_frequencies(duration_s: float, n_modes: int) -> np.ndarray:
    """Frequencies ``f_k = k / (4 T)`` [Hz], k = 1..n_modes, of the table-angle modes."""
    return np.arange(1, n_modes + 1) / (4.0 * duration_s)


def _with_theta_modes(sc, amplitudes: np.ndarray):
    """``sc`` with the table-angle errors ``[k_d, k_s, a_1..a_K]`` of the module docstring."""
    from dataclasses import fields, replace

    if len(amplitudes) == 0:
        return sc
    f = theta_mode_frequencies(sc.duration_s, len(amplitudes) - 2)
    vib = tuple((float(a), float(fk), 0.0) for a, fk in zip(amplitudes[2:], f, strict=True))
    p = sc.profile
    keys = {fl.name: getattr(p, fl.name) for fl in fields(p) if fl.init}
    keys.update(vibration=p.vibration + vib, drift_radps=float(amplitudes[0]),
                scale=float(amplitudes[1]))
    return replace(sc, profile=_AngleErrorProfile(**keys))


@dataclass(frozen=True)
class _AngleErrorProfile(Profile):
    """A profile whose angle is ``(1 + scale) theta(t) + drift_radps t`` [rad]."""

    drift_radps: float = 0.0
    scale: float = 0.0

    def evaluate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angle, rate, acceleration of the base profile with the errors (shape of ``t``)."""
        th, w, al = super().evaluate(t)
        k = 1.0 + self.scale
        return k * th + self.drift_radps * np.asarray(t, float), k * w + self.drift_radps, k * al


def _outputs(sc, x: np.ndarray, block: int, n_modes: int = 0
             ) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free outputs at ``x`` (the last ``n_modes`` entries: table-angle mode amplitudes)
    as block means, shape (B, 6), and block end times (B,)."""
    from northfinder.sim import simulate

    n = len(x) - n_modes
    log = simulate(scenario_at(_with_theta_modes(sc, x[n:]), x[:n]))
    y = np.concatenate([log.omega_ib_b, log.f_ib_b], axis=1)[1:]  # sample 0 has no interval
    t = log.t[1:]
    B = len(y) // block
    y = y[:B * block].reshape(B, block, 6).mean(axis=1)
    return y, t[block - 1:B * block:block]


@dataclass(frozen=True)
class CrbResult:
    """Cramer-Rao bound of one scenario.

    Attributes
    ----------
    names : tuple of str
        Parameter names (:data:`CRB_PARAMS`).
    sigma : ndarray, shape (14,)
        CRB 1-sigma per parameter (SI: rad, rad/s, m/s^2, m, ratio).
    covariance : ndarray, shape (14, 14)
        Inverse Fisher information (with priors).
    t_s : ndarray, shape (M,)
        Times of the cumulative bound [s].
    heading_sigma_t : ndarray, shape (M,)
        CRB of heading using data up to ``t_s`` [rad].
    gyrocompass : float
        Closed-form bound for the whole log [rad].
    runtime_s : float
    prior_information : ndarray, shape (14, 14) or None
        The priors' information (for :attr:`observable`).
    """

    names: tuple[str, ...]
    sigma: np.ndarray
    covariance: np.ndarray
    t_s: np.ndarray
    heading_sigma_t: np.ndarray
    gyrocompass: float
    runtime_s: float
    prior_information: np.ndarray | None = None   #: (14, 14) of the priors, when all are free

    @property
    def observable(self) -> dict[str, bool] | None:
        """graph.verdict's rule on this bound (data information = Fisher information minus the
        priors); None unless all 14 parameters are free and the priors were added."""
        if self.prior_information is None or self.names != CRB_PARAMS:
            return None
        from northfinder.graph.verdict import Motion, judge

        info = np.linalg.inv(self.covariance)
        prior_sigma = np.sqrt(1.0 / np.clip(np.diag(self.prior_information), 1e-300, None))
        return judge(info - self.prior_information, self.prior_information, np.eye(3),
                     prior_sigma, self.sigma, Motion(True, True)).observable

    def get(self, name: str) -> float:
        """CRB 1-sigma of parameter ``name``."""
        return float(self.sigma[self.names.index(name)])

    def to_json_dict(self) -> dict[str, Any]:
        """Sigmas in table units and SI."""
        return {"sigma_si": {n: float(s) for n, s in zip(self.names, self.sigma, strict=True)},
                "heading_sigma_arcsec": float(self.get("heading") / ARCSEC),
                "r1_sigma_mm": float(self.get("r1") / MM),
                "r2_sigma_mm": float(self.get("r2") / MM),
                "accel_bias_sigma_ug": [float(self.get(f"accel_bias_{a}") / UG) for a in "xyz"],
                "gyrocompass_arcsec": float(self.gyrocompass / ARCSEC),
                "t_s": self.t_s.tolist(),
                "heading_sigma_t_arcsec": (self.heading_sigma_t / ARCSEC).tolist(),
                "runtime_s": self.runtime_s}


def prior_sigmas(noise: ImuNoise, arm_prior_sigma_m: float = 0.1) -> np.ndarray:
    """The estimators' weak prior 1-sigmas, shape (14,), ``inf`` where there is none."""
    s = np.full(pt.N_PARAMS, math.inf)
    s[pt.GYRO_BIAS] = noise.gyroscope_bias_sigma
    s[pt.ACCEL_BIAS] = noise.accelerometer_bias_sigma
    s[pt.ARMS] = arm_prior_sigma_m
    s[pt.GYRO_Z_SCALE] = noise.gyro_z_scale_sigma
    return s


def prior_sigmas_extended(noise: ImuNoise, arm_prior_sigma_m: float = 0.1,
                          opts: Any = None) -> np.ndarray:
    """The extended factor graph's prior 1-sigmas on :data:`CRB_PARAMS_EXTENDED`, shape (19,),
    ``inf`` where there is none: ``graph.model.prior_vectors`` of ``opts`` (default
    ``ModelOptions(instrument_model="extended", arm_prior_sigma_m=...)``), the same numbers the
    estimator's prior factors use."""
    from northfinder.graph.model import ModelOptions, prior_vectors

    if opts is None:
        opts = ModelOptions(instrument_model="extended", arm_prior_sigma_m=arm_prior_sigma_m)
    if not opts.extended:
        raise ValueError("prior_sigmas_extended needs ModelOptions(instrument_model='extended')")
    s = prior_vectors(noise, opts)[1][:len(CRB_PARAMS_EXTENDED)]
    return np.where(np.isfinite(s), s, math.inf)


def _jacobian(sc, x0: np.ndarray, steps: Sequence[float], idx: Sequence[int], block: int,
              n_modes: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Central differences ``d y / d x_i`` of the noise-free outputs, shape (B, 6, len(idx)),
    and the block end times (B,) [s]."""
    cols = []
    t_b = np.zeros(0)
    for i in idx:
        h = steps[i]
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        yp, t_b = _outputs(sc, xp, block, n_modes)
        ym, _ = _outputs(sc, xm, block, n_modes)
        cols.append((yp - ym) / (2.0 * h))
    return np.stack(cols, axis=-1), t_b


def crb(sc, noise: ImuNoise, *, block: int = 1, priors: bool = True, arm_prior_sigma_m: float = 0.1,
        n_times: int = 40, free: Sequence[str] | None = None, model: str = "basic",
        opts: Any = None, theta_modes: int = 0, theta_knot_s: float | None = None
        ) -> CrbResult:
    """Cramer-Rao bound of scenario ``sc`` with white-noise densities of ``noise``.

    Parameters
    ----------
    sc : sim.Scenario
        The truth (its noise settings are ignored; noise-free logs are differentiated).
    noise : ImuNoise
        Densities (weights) and prior sigmas.
    block : int
        Samples averaged per block before differencing (1: every sample).
    priors : bool
        Add the estimators' weak priors (:func:`prior_sigmas`, or
        :func:`prior_sigmas_extended` for the extended model).
    n_times : int
        Points of the cumulative heading bound.
    free : sequence of str, optional
        Estimate only these parameters (the others known exactly); default all.
    model : str
        ``basic`` (14 parameters) or ``extended`` (19: :data:`CRB_PARAMS_EXTENDED`).
    opts : graph.model.ModelOptions, optional
        Extended model: the estimator options whose priors are used.
    theta_modes : int
        Table-angle modes estimated with the parameters (0: the angle is known; see the module
        docstring); appended to ``names`` with the drift and scale: ``table_angle_drift``,
        ``table_angle_scale``, ``table_angle_mode_1..K``. Slow modes only: optimistic for a
        log without an encoder (module docstring); use ``theta_knot_s``.
    theta_knot_s : float, optional
        Logs without an encoder: the table angle is a free function, a cubic B-spline with knots
        every ``theta_knot_s`` seconds (the estimator's keyframe spacing) whose coefficients are
        eliminated (benchmarks.crb_angle); not with ``theta_modes``. Only the whole log's
        bound is computed (``t_s`` and ``heading_sigma_t`` have one point).
    """
    if not isinstance(block, int) or block < 1:
        raise ValueError(f"block must be a positive integer, got {block!r}")
    if model not in CRB_MODELS:
        raise ValueError(f"model must be one of {', '.join(CRB_MODELS)}, got {model!r}")
    t_wall = time.perf_counter()
    ext = model == "extended"
    if not isinstance(theta_modes, int) or theta_modes < 0:
        raise ValueError(f"theta_modes must be an integer >= 0, got {theta_modes!r}")
    if theta_knot_s is not None and theta_modes:
        raise ValueError("theta_knot_s and theta_modes are alternatives: give one")
    modes = (("table_angle_drift", "table_angle_scale")
             + tuple(f"table_angle_mode_{k}" for k in range(1, theta_modes + 1))
             if theta_modes else ())
    all_names = (CRB_PARAMS_EXTENDED if ext else CRB_PARAMS) + modes
    x0 = np.concatenate([param_vector(sc, model), np.zeros(len(modes))])
    steps = (FD_STEPS_EXTENDED if ext else FD_STEPS) + (THETA_DRIFT_STEP, THETA_SCALE_STEP,
                                                         THETA_MODE_STEP)[:len(modes)] \
        + (THETA_MODE_STEP,) * max(theta_modes - 1, 0)
    idx = list(range(len(all_names))) if free is None else [all_names.index(n) for n in free]
    J, t_b = _jacobian(sc, x0, steps, idx, block, len(modes))
    dt = block / sc.rate_hz
    w = np.array([1.0 / noise.gyroscope_noise_density**2] * 3
                 + [1.0 / noise.accelerometer_noise_density**2] * 3) * dt
    Jw = J * np.sqrt(w)[None, :, None]
    P = len(idx)
    prior_inf = np.zeros((P, P))
    if priors:
        ps = np.concatenate([prior_sigmas_extended(noise, arm_prior_sigma_m, opts) if ext
                             else prior_sigmas(noise, arm_prior_sigma_m),
                             np.full(len(modes), math.inf)])[idx]
        prior_inf = np.diag(np.where(np.isfinite(ps), 1.0 / ps**2, 0.0))
    h0 = pt.index("heading")
    if theta_knot_s is not None:
        cov, t_out, h_t = _free_angle(sc, x0, block, float(theta_knot_s), Jw, t_b, w, prior_inf,
                                      idx.index(h0) if h0 in idx else None)
    else:
        cov, t_out, h_t = _cumulative(Jw, t_b, prior_inf, idx.index(h0) if h0 in idx else None,
                                      n_times)
    names = tuple(all_names[i] for i in idx)
    return CrbResult(names, np.sqrt(np.clip(np.diag(cov), 0.0, None)), cov, t_out, h_t,
                     gyrocompass_bound(noise.gyroscope_noise_density, sc.latitude_rad,
                                       sc.duration_s),
                     time.perf_counter() - t_wall,
                     prior_inf if priors and free is None and not ext and not modes
                     else None)


def _free_angle(sc, x0: np.ndarray, block: int, knot_s: float, Jw: np.ndarray, t_b: np.ndarray,
                w: np.ndarray, prior_inf: np.ndarray, hi: int | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Covariance of the parameters with the table angle a free spline (benchmarks.crb_angle),
    and the whole log's heading bound (entry ``hi``) at the last block time ``t_b[-1]``."""
    from northfinder.benchmarks import crb_angle

    kc = crb_angle.knot_columns(sc, lambda s: _outputs(s, x0, block), knot_s,
                                block / sc.rate_hz, np.sqrt(w))
    cov = crb_angle.free_angle_covariance(Jw, kc, prior_inf)
    h = [math.sqrt(max(cov[hi, hi], 0.0))] if hi is not None else []
    return cov, np.array([float(t_b[-1])] if hi is not None else []), np.array(h)


def _cumulative(Jw: np.ndarray, t_b: np.ndarray, prior_inf: np.ndarray, hi: int | None,
                n_times: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse information of whitened Jacobians ``Jw`` (B, 6, P) plus ``prior_inf`` (P, P),
    and the heading bound (entry ``hi``) with data up to ``n_times`` points of ``t_b``."""
    B, P = Jw.shape[0], Jw.shape[2]
    edges = np.unique(np.linspace(0, B, n_times + 1).astype(int))
    info = prior_inf.copy()
    h_t, t_out = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        Jb = Jw[a:b].reshape(-1, P)
        info = info + Jb.T @ Jb
        if hi is not None:
            try:
                cov_t = np.linalg.inv(info)
                h_t.append(math.sqrt(max(cov_t[hi, hi], 0.0)))
            except np.linalg.LinAlgError:
                h_t.append(math.inf)
            t_out.append(float(t_b[b - 1]))
    return np.linalg.inv(info), np.array(t_out), np.array(h_t)


def main(argv: Sequence[str] | None = None) -> int:
    """Bound per profile: table, JSON and a PNG of the cumulative heading bound."""
    from northfinder.benchmarks import common as C

    p = C.base_parser("crb", "Cramer-Rao bound of the simulator's model per table profile.")
    p.add_argument("--minutes", type=float, default=None, help="log length [min] (10; quick 2)")
    p.add_argument("--imu", default="navgrade", choices=("navgrade", "tactical"))
    p.add_argument("--block", type=int, default=1, help="samples per block mean (1)")
    p.add_argument("--profiles", default=None, help="comma-separated profile names (all)")
    args = p.parse_args(argv)
    minutes = args.minutes if args.minutes is not None else (2.0 if args.quick else 10.0)
    if not minutes > 0:
        raise ValueError("--minutes must be > 0")
    profiles = (args.profiles.split(",") if args.profiles
                else (["reciprocating", "constant"] if args.quick else list(C.PROFILE_NAMES)))
    noise = C.noise_model(args.imu)
    out = C.Output("crb", args.out)
    settings = {"minutes": minutes, "imu": args.imu, "block": args.block,
                "profiles": ",".join(profiles), "seed": 0, "rate_hz": C.RATE_HZ,
                "arms_mm": f"r1={C.R1_M / MM:g}, r2={C.R2_M / MM:g}, "
                           f"outer=({C.OUTER_ARM_M[0] / MM:g}, {C.OUTER_ARM_M[1] / MM:g})"}
    print(C.header("crb", settings, out.machine), flush=True)
    rows, data = [], {}
    C.use_agg()
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for prof in profiles:
        sc = C.make_scenario(prof, 0, minutes * 60.0, args.imu)
        r = crb(sc, noise, block=args.block)
        data[prof] = r.to_json_dict()
        rows.append([prof, r.get("heading") / ARCSEC, r.gyrocompass / ARCSEC,
                     r.get("heading") / r.gyrocompass, r.get("r1") / MM, r.get("r2") / MM,
                     r.get("outer_arm_x") / MM, r.get("accel_bias_x") / UG,
                     r.get("gyro_bias_x") / DPH, r.get("gyro_z_scale") / PPM, r.runtime_s])
        ax.loglog(r.t_s / 60.0, r.heading_sigma_t / ARCSEC, label=prof)
        print(f"{prof}: heading CRB {r.get('heading') / ARCSEC:.2f} arcsec "
              f"(gyrocompass {r.gyrocompass / ARCSEC:.2f}), r1 {r.get('r1') / MM:.4f} mm, "
              f"{r.runtime_s:.1f} s", flush=True)
    T = np.geomspace(0.5, minutes, 50)
    ax.loglog(T, [gyrocompass_bound(noise.gyroscope_noise_density, C.LATITUDE_RAD, t * 60) / ARCSEC
                  for t in T], "k--", label="N / (Ω cos φ √T)")
    ax.set_xlabel("log length [min]")
    ax.set_ylabel("heading CRB 1σ [arcsec]")
    ax.set_title(f"Cramér-Rao bound of heading, {args.imu}, 45° N")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    out.png(fig, "crb_heading")
    md = C.md_table(["profile", "heading CRB [arcsec]", "gyrocompass [arcsec]", "ratio",
                     "r1 [mm]", "r2 [mm]", "d_x [mm]", "accel bias x [ug]", "gyro bias x [deg/h]",
                     "z scale [ppm]", "time [s]"], rows)
    md += ("\n\nCRB of the simulator's model (finite differences of noise-free logs, white noise "
           "only, the estimators' weak priors; table angle known).\n")
    out.write(settings, md, {"profiles": data})
    print(md)
    return 0


if __name__ == "__main__":
    import sys

    from northfinder.benchmarks.common import cli_main

    sys.exit(cli_main(main))
