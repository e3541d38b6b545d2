"""Error budget of the instrument terms the factor graph does not estimate.

For each term (x/y gyro scale, misalignments, g-sensitivity, accelerometer scale, misalignment
and K2, quantisation, mount tilt and azimuth, encoder harmonics and latency, base tilt drift; the
extended model's own terms are skipped with ``--extended-model``), the simulator writes a
NOISE-FREE log of the planned motion with that one term at a small known size ``d`` and the
batch smoother estimates it; the sensitivity of a quantity ``q`` (heading, r1, r2, x/y
accelerometer bias) is::

    S_q = (q(term at d) - q(no term)) / d

against the same log without the term, so the common zero-noise residue cancels. A term run at
``d`` and ``2 d`` is linear when the two agree within :data:`LINEAR_REL_TOL` (plus
:data:`RESOLUTION`).

``model_uncertainty`` turns sensitivities and datasheet limits into a "model" sigma per quantity:
``sqrt(sum_t (S_q,t * limit_t)^2)``, never folded into the statistical sigma.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from northfinder.factors.attitude import Rz
from northfinder.factors.units import ARCSEC, MM, UG
from northfinder.graph.model import ModelOptions

#: reported quantities: name -> (unit label, SI per unit)
QUANTITIES: dict[str, tuple[str, float]] = {
    "heading": ("arcsec", ARCSEC), "r1": ("mm", MM), "r2": ("mm", MM),
    "accel_bias_x": ("ug", UG), "accel_bias_y": ("ug", UG)}
#: below these changes [quantity's unit] a difference is the solver's tolerance, not a signal
#: (the re-linearisation thresholds of graph.batch leave micrometre-level arm differences)
RESOLUTION: dict[str, float] = {"heading": 1e-2, "r1": 5e-3, "r2": 5e-3, "accel_bias_x": 1e-2,
                                "accel_bias_y": 1e-2}
#: relative disagreement of the sensitivities at d and 2 d above which a term is not linear
LINEAR_REL_TOL = 0.05
#: budget defaults: short noise-free logs and coarse keyframes are enough for sensitivities
BUDGET_DURATION_S, BUDGET_RATE_HZ, BUDGET_KEYFRAME_S = 180.0, 100.0, 5.0
_AXES = "xyz"
#: the table's unit line
UNIT_HEADERS = ('["/unit]', "[mm/unit]", "[mm/unit]", "[ug/unit]", "[ug/unit]")


@dataclass(frozen=True)
class Term:
    """One instrument term of the budget.

    Attributes
    ----------
    name : str
        Row name, e.g. ``gyro_scale_x``.
    key : str
        Datasheet key of ``SensorErrors.from_datasheet`` / ``Installation.from_datasheet`` (the
        tolerances file's key).
    component : tuple of int
        Index into the key's value (``()`` scalar, ``(i,)`` vector, ``(i, j)`` matrix).
    unit : str
        Datasheet unit of the key.
    size : float
        Nominal size ``d`` of the simulation [unit].
    extended : bool
        The extended model estimates this term (skipped with it).
    extra : dict
        Further datasheet keys the term needs (e.g. an encoder harmonic's phase).
    """

    name: str
    key: str
    component: tuple[int, ...]
    unit: str
    size: float
    extended: bool = False
    extra: tuple[tuple[str, Any], ...] = ()

    def datasheet(self, value: float) -> dict[str, Any]:
        """The datasheet keys that put this term at ``value`` [unit], all others off."""
        shape = {0: (), 1: (3,) if self.key not in _PAIRS else (2,), 2: (3, 3)}[
            len(self.component)]
        v = np.zeros(shape)
        v[self.component] = value
        return {self.key: v.tolist() if shape else float(value), **dict(self.extra)}


_SENSOR_KEYS = ("gyro_scale_ppm", "gyro_misalignment_arcsec", "gyro_z_asymmetry_ppm",
                "accel_scale_ppm", "accel_misalignment_arcsec", "accel_k2_ug_per_g2",
                "gyro_g_sensitivity_dph_per_g", "angle_quantum_arcsec", "velocity_quantum_mps")
_INSTALL_KEYS = ("mount_tilt_arcsec", "mount_azimuth_deg", "encoder_harmonics_arcsec",
                 "encoder_latency_ms", "base_tilt_rate_arcsec_per_h")
_PAIRS = ("mount_tilt_arcsec", "encoder_harmonics_arcsec", "base_tilt_rate_arcsec_per_h",
          "gyro_z_sensitivity_arcsec")


def _terms() -> tuple[Term, ...]:
    out = [Term(f"gyro_scale_{a}", "gyro_scale_ppm", (i,), "ppm", 100.0) for i, a in
           enumerate("xy")]
    for i in range(3):
        for j in range(3):
            if i != j:
                out.append(Term(f"gyro_misalignment_{_AXES[i]}{_AXES[j]}",
                                "gyro_misalignment_arcsec", (i, j), "arcsec", 20.0,
                                extended=(j == 2)))
    out.append(Term("gyro_z_asymmetry", "gyro_z_asymmetry_ppm", (), "ppm", 100.0, True))
    out += [Term(f"gyro_g_sensitivity_{_AXES[i]}{_AXES[j]}", "gyro_g_sensitivity_dph_per_g",
                 (i, j), "deg/h/g", 0.1) for i in range(3) for j in range(3)]
    out += [Term(f"accel_scale_{a}", "accel_scale_ppm", (i,), "ppm", 100.0)
            for i, a in enumerate(_AXES)]
    out += [Term(f"accel_misalignment_{_AXES[i]}{_AXES[j]}", "accel_misalignment_arcsec",
                 (i, j), "arcsec", 20.0) for i in range(3) for j in range(3) if i != j]
    out += [Term(f"accel_k2_{a}", "accel_k2_ug_per_g2", (i,), "ug/g^2", 100.0)
            for i, a in enumerate(_AXES)]
    out += [Term("angle_quantum", "angle_quantum_arcsec", (), "arcsec", 1.0),
            Term("velocity_quantum", "velocity_quantum_mps", (), "m/s", 50e-6)]
    out += [Term(f"mount_tilt_{a}", "mount_tilt_arcsec", (i,), "arcsec", 60.0, True)
            for i, a in enumerate("xy")]
    out.append(Term("mount_azimuth", "mount_azimuth_deg", (), "deg", 0.01))
    for k in (0, 1):   # an encoder harmonic of unknown phase: its sine and cosine parts
        for part, ph in (("sin", 0.0), ("cos", 90.0)):
            phases = [0.0, 0.0]
            phases[k] = ph
            out.append(Term(f"encoder_harmonic_{k + 1}_{part}", "encoder_harmonics_arcsec",
                            (k,), "arcsec", 10.0, True,
                            (("encoder_harmonic_phases_deg", phases),)))
    out.append(Term("encoder_latency", "encoder_latency_ms", (), "ms", 1.0, True))
    out += [Term(f"base_tilt_rate_{a}", "base_tilt_rate_arcsec_per_h", (i,), "arcsec/h", 10.0)
            for i, a in enumerate("xy")]
    return tuple(out)


#: every budgeted term, in print order
TERMS: tuple[Term, ...] = _terms()
TERMS_BY_NAME: dict[str, Term] = {t.name: t for t in TERMS}


def terms_for(opts: ModelOptions) -> tuple[Term, ...]:
    """The terms ``opts``' model does not estimate."""
    return tuple(t for t in TERMS if not (opts.extended and t.extended))


def with_term(sc: Any, term: Term | None, value: float) -> Any:
    """Scenario ``sc`` with every sensor / installation term off but ``term`` at ``value``."""
    from northfinder.sim.installation import Installation
    from northfinder.sim.sensor_errors import SensorErrors

    keys = {} if term is None else term.datasheet(value)
    sensor = SensorErrors.from_datasheet(**{k: v for k, v in keys.items() if k in _SENSOR_KEYS})
    inst = Installation.from_datasheet(**{k: v for k, v in keys.items()
                                          if k not in _SENSOR_KEYS})
    return replace(sc, sensor=sensor, installation=inst)


def noise_free(sc: Any) -> Any:
    """``sc`` without white noise, bias random walks and encoder noise / quantisation."""
    enc = sc.encoder
    if enc is not None:
        enc = replace(enc, noise_rad=0.0, resolution_rad=0.0)
    return replace(sc, imu=replace(sc.imu, noise=None), encoder=enc)


def quantities_of(est: Any) -> dict[str, float]:
    """The budget's quantities of an Estimate [SI, rad]."""
    return {"heading": est.heading, "r1": est.value("r1"), "r2": est.value("r2"),
            "accel_bias_x": float(est.accel_bias[0]), "accel_bias_y": float(est.accel_bias[1])}


@dataclass(frozen=True)
class Sensitivity:
    """One term's sensitivities [quantity unit per term unit] at sizes ``d`` and ``2 d``."""

    term: Term
    at_size: dict[str, float]
    at_double: dict[str, float]

    def linear(self, name: str) -> bool:
        """The two sizes agree (relative :data:`LINEAR_REL_TOL`, floor :data:`RESOLUTION`)."""
        a, b = self.at_size[name], self.at_double[name]
        floor = RESOLUTION[name] / self.term.size
        return abs(a - b) <= LINEAR_REL_TOL * max(abs(a), abs(b)) + floor

    @property
    def is_linear(self) -> bool:
        """Linear in every quantity."""
        return all(self.linear(n) for n in QUANTITIES)

    def used(self, name: str) -> float:
        """The sensitivity a budget uses: at ``d`` when linear, else the larger in magnitude of
        the two sizes (conservative)."""
        a, b = self.at_size[name], self.at_double[name]
        return a if self.linear(name) else max(a, b, key=abs)


@dataclass(frozen=True)
class Budget:
    """Sensitivities of one planned motion (settings echo what was simulated)."""

    profile: str
    settings: dict[str, Any]
    observable: dict[str, bool]
    rows: tuple[Sensitivity, ...]
    skipped: tuple[str, ...]
    runtime_s: float

    def sensitivity(self, term: str, quantity: str) -> float:
        """Sensitivity at the nominal size [quantity unit per term unit]."""
        return next(r.at_size[quantity] for r in self.rows if r.term.name == term)


def _estimate(sc: Any, noise: Any, opts: ModelOptions, C0: np.ndarray) -> Any:
    from northfinder.graph.batch import estimate_from_solution, solve
    from northfinder.sim.simulator import simulate

    log = simulate(sc)
    sol = solve(log, noise, opts, lat_rad=sc.latitude_rad, C0=C0)
    return estimate_from_solution(log, noise, opts, sol, sc.latitude_rad, time.perf_counter(),
                                  "budget")


def sensitivities(sc: Any, noise: Any = None, opts: ModelOptions | None = None, *,
                  terms: tuple[Term, ...] | None = None, progress: Callable[[str], None] | None
                  = None) -> Budget:
    """The budget of scenario ``sc`` (its motion, site, arms and biases; its own noise and
    instrument terms are switched off).

    Parameters
    ----------
    sc : sim.scenario.Scenario
    noise : ImuNoise, optional
        Estimator weighting (default the scenario IMU's model).
    opts : ModelOptions, optional
        Estimator model (default: basic, :data:`BUDGET_KEYFRAME_S` keyframes).
    terms : tuple of Term, optional
        Terms to run (default every term ``opts`` does not estimate).
    progress : callable, optional
        Called with the term name before each.
    """
    t0 = time.perf_counter()
    opts = opts or ModelOptions(keyframe_s=BUDGET_KEYFRAME_S)
    noise = noise if noise is not None else sc.imu.site_noise
    base = noise_free(with_term(sc, None, 0.0))
    C0 = base.C_nt @ Rz(float(base.profile.evaluate(np.array([0.0]))[0][0]))
    ref_est = _estimate(base, noise, opts, C0)
    ref = quantities_of(ref_est)
    todo = terms_for(opts) if terms is None else terms
    rows = []
    for term in todo:
        if progress is not None:
            progress(term.name)
        per = []
        for d in (term.size, 2.0 * term.size):
            q = quantities_of(_estimate(with_term(base, term, d), noise, opts, C0))
            dq = {n: q[n] - ref[n] for n in QUANTITIES}
            dq["heading"] = math.remainder(dq["heading"], 2.0 * math.pi)
            per.append({n: dq[n] / QUANTITIES[n][1] / d for n in QUANTITIES})
        rows.append(Sensitivity(term, per[0], per[1]))
    skipped = tuple(t.name for t in TERMS if t not in todo)
    obs = {"heading": True, "r1": ref_est.observable["r1"], "r2": ref_est.observable["r2"],
           "accel_bias_x": ref_est.observable["accel_bias_x"],
           "accel_bias_y": ref_est.observable["accel_bias_y"]}
    settings = {"duration_s": base.duration_s, "rate_hz": base.rate_hz,
                "keyframe_s": opts.keyframe_s, "instrument_model": opts.instrument_model,
                "encoder": bool(base.encoder is not None and opts.use_encoder),
                "latitude_deg": math.degrees(base.latitude_rad),
                "heading_deg": math.degrees(base.heading_rad) % 360.0,
                "imu": noise.name, "sizes": "d and 2 d (the term's size column)"}
    return Budget(base.profile.description, settings, obs, tuple(rows), skipped,
                  time.perf_counter() - t0)


# --------------------------------------------------------------------------------------------
# output
# --------------------------------------------------------------------------------------------
def budget_json(b: Budget) -> dict[str, Any]:
    """One budget as the ``budget`` JSON kind (graph.schema)."""
    from northfinder.graph.schema import VERSIONS

    rows = []
    for r in b.rows:
        rows.append({"term": r.term.name, "key": r.term.key, "component": list(r.term.component),
                     "unit": r.term.unit, "size": r.term.size, "linear": r.is_linear,
                     "per_unit": {f"{n}_{QUANTITIES[n][0]}": r.at_size[n] for n in QUANTITIES},
                     "per_unit_at_double_size": {f"{n}_{QUANTITIES[n][0]}": r.at_double[n]
                                                 for n in QUANTITIES}})
    return {"schema_version": VERSIONS["budget"], "profile": b.profile, "settings": b.settings,
            "observable": dict(b.observable), "terms": rows,
            "estimated_not_budgeted": list(b.skipped),
            "method": "budget (noise-free simulation per term, estimate minus the estimate "
                      "without the term, divided by the size)", "runtime_s": b.runtime_s}


def format_budget(b: Budget) -> str:
    """The budget as a table: term, unit, heading ["/unit], r1, r2 [mm/unit], accel bias x/y
    [ug/unit]; ``~`` marks a term that is not linear at sizes d and 2 d."""
    s = b.settings
    lines = [f"budget: {b.profile}; noise-free {s['duration_s']:g} s at {s['rate_hz']:g} Hz, "
             f"keyframe {s['keyframe_s']:g} s, {s['instrument_model']} model, "
             + ("encoder" if s["encoder"] else "no encoder")
             + f", latitude {s['latitude_deg']:g} deg; sizes d and 2 d",
             f"{'term':<27}{'unit':<9}{'size d':>8}{'heading':>11}{'r1':>11}{'r2':>11}"
             f"{'accel x':>11}{'accel y':>11}",
             " " * 44 + "".join(u.rjust(11) for u in UNIT_HEADERS)]
    for r in b.rows:
        cells = "".join(f"{r.at_size[n]:>10.3g}{' ' if r.linear(n) else '~'}" for n in QUANTITIES)
        lines.append(f"{r.term.name:<27}{r.term.unit:<9}{r.term.size:>8.3g}{cells}")
    lines.append("~ = not linear: the sensitivity at 2 d differs from the one at d by more than "
                 f"{LINEAR_REL_TOL:.0%} (the tolerance budget then uses the larger)")
    held = [n for n, ok in b.observable.items() if not ok]
    if held:
        lines.append(f"note: {', '.join(held)} not observable with this motion (held at the "
                     "prior): their columns are 0 by construction")
    if b.skipped:
        lines.append(f"estimated by the model, not budgeted: {', '.join(b.skipped)}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# tolerances: datasheet limits -> model sigma
# --------------------------------------------------------------------------------------------
#: the tolerance keys and the shape each accepts besides one number (for every component)
TOLERANCE_KEYS: dict[str, tuple[int, ...]] = {
    "gyro_scale_ppm": (3,), "gyro_misalignment_arcsec": (3, 3), "gyro_z_sensitivity_arcsec": (2,),
    "gyro_z_asymmetry_ppm": (), "gyro_g_sensitivity_dph_per_g": (3, 3),
    "accel_scale_ppm": (3,), "accel_misalignment_arcsec": (3, 3), "accel_k2_ug_per_g2": (3,),
    "angle_quantum_arcsec": (), "velocity_quantum_mps": (), "mount_tilt_arcsec": (2,),
    "mount_azimuth_deg": (), "encoder_harmonics_arcsec": (2,), "encoder_latency_ms": (),
    "base_tilt_rate_arcsec_per_h": (2,)}


def _limit_kind(shape: tuple[int, ...]) -> str:
    """What a tolerance key takes, in words: "one number >= 0", "one number or a list of 3" ..."""
    if not shape:
        return "one number >= 0"
    if len(shape) == 1:
        return f"one number >= 0 (for every component) or a list of {shape[0]} of them"
    return (f"one number >= 0 (for every element) or a {shape[0]} x {shape[1]} matrix as "
            f"{shape[0]} lists of {shape[1]}")


def _limit_array(key: str, value: Any) -> np.ndarray:
    shape = TOLERANCE_KEYS[key]
    wrong = ValueError(f"{key} must be {_limit_kind(shape)}, in datasheet units; got {value!r}")
    if isinstance(value, bool):
        raise wrong
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise wrong from None
    if a.ndim == 0 and shape:
        a = np.full(shape, float(a))
    if a.shape != shape or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise wrong
    return a


def term_limits(tolerances: Mapping[str, Any]) -> dict[str, float]:
    """Term name -> limit [term unit] from datasheet tolerance keys (:data:`TOLERANCE_KEYS`).

    One number sets every component of a key; ``gyro_z_sensitivity_arcsec`` sets the gyro
    misalignment's ``[0][2]``, ``[1][2]`` (as the simulator's instrument keys do); an encoder
    harmonic's limit applies to its sine and cosine part (the worst phase); the z components of
    ``gyro_scale_ppm`` (the estimated z scale) and a matrix diagonal are ignored.

    Raises
    ------
    ValueError
        Naming the bad key and the valid ones.
    """
    unknown = sorted(str(k) for k in tolerances if k not in TOLERANCE_KEYS)
    if unknown:
        raise ValueError(f"unknown tolerance key {unknown[0]!r}: use "
                         f"{', '.join(TOLERANCE_KEYS)}")
    arrays = {k: _limit_array(k, v) for k, v in tolerances.items()}
    zs = arrays.pop("gyro_z_sensitivity_arcsec", None)
    if zs is not None:
        mis = arrays.setdefault("gyro_misalignment_arcsec", np.zeros((3, 3)))
        mis[0, 2], mis[1, 2] = zs
    out = {}
    for t in TERMS:
        if t.key in arrays:
            a = arrays[t.key]
            out[t.name] = float(a[t.component] if t.component else a)
    return out


def model_uncertainty(b: Budget, limits: Mapping[str, float]) -> dict[str, Any]:
    """Per quantity the model sigma ``sqrt(sum_t (S_t limit_t)^2)`` [SI, rad] and each term's
    part ``S_t limit_t`` (same unit), over the terms of ``limits`` the budget ran (a term the
    model estimates is in the statistical sigma instead: :func:`budget_notes`)."""
    rows = {r.term.name: r for r in b.rows}
    out: dict[str, Any] = {}
    for name, (unit, per) in QUANTITIES.items():
        parts = {t: rows[t].used(name) * lim * per for t, lim in limits.items()
                 if t in rows and lim > 0}
        out[name] = {"sigma_model": math.sqrt(sum(v * v for v in parts.values())),
                     "unit": "rad" if name == "heading" else ("m" if unit == "mm" else "m/s^2"),
                     "terms": parts}
    return out


def budget_notes(b: Budget, limits: Mapping[str, float]) -> dict[str, Any]:
    """What a model uncertainty rests on: the budget's settings, the terms given a limit that
    the model estimates (not in the model part), and those that were not linear."""
    rows = {r.term.name: r for r in b.rows}
    return {"profile": b.profile, "settings": dict(b.settings),
            "estimated_by_the_model": sorted(t for t in limits if t not in rows and limits[t] > 0),
            "nonlinear_terms": sorted(t for t in limits if t in rows and limits[t] > 0
                                      and not rows[t].is_linear),
            "runtime_s": b.runtime_s}


# --------------------------------------------------------------------------------------------
# the budget of a recorded log (smooth --tolerances)
# --------------------------------------------------------------------------------------------
#: knot spacing of the table motion read from a log [s] (a C2 spline through the angle)
PROFILE_KNOT_S = 0.2


def read_tolerances(path: str) -> dict[str, Any]:
    """A tolerances file (TOML by suffix ``.toml``, else YAML/JSON): a flat table of
    :data:`TOLERANCE_KEYS` in datasheet units. ValueError in one line on a bad file."""
    from pathlib import Path

    p = Path(path)
    try:
        if p.suffix.lower() == ".toml":
            import tomllib

            d = tomllib.loads(p.read_text())
        else:
            import yaml

            d = yaml.safe_load(p.read_text())
    except OSError as e:
        raise ValueError(f"cannot read it ({e.strerror or e})") from None
    except Exception as e:  # noqa: BLE001 - any parser's error becomes one line
        raise ValueError(f"not valid TOML/YAML ({(str(e).splitlines() or [type(e).__name__])[0]})"
                         ) from None
    if not isinstance(d, dict) or not d:
        raise ValueError(f"not a table of datasheet limits (keys: {', '.join(TOLERANCE_KEYS)})")
    return {str(k).replace("-", "_"): v for k, v in d.items()}


def table_angle_of_log(log: Any, est: Any, lat_rad: float, use_encoder: bool
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Knot times [s] and table angle [rad] of a log: the encoder's angle when it is used, else
    the gyro z rate integrated after removing the estimated z bias, z scale and the earth
    rate's vertical part (``OMEGA_IE sin(lat)``)."""
    from northfinder.factors.earth import OMEGA_IE
    from northfinder.graph.model import encoder_at

    t = np.arange(log.t[0], log.t[-1] + 1e-9, PROFILE_KNOT_S)
    if use_encoder and log.has_encoder:
        return t - t[0], encoder_at(log, t)
    w = (log.omega_ib_b[:, 2] * (1.0 - est.gyro_z_scale) - est.gyro_bias[2]
         - OMEGA_IE * math.sin(lat_rad))
    dt = np.diff(log.t, prepend=log.t[0])
    theta = np.cumsum(w * dt)
    return t - t[0], np.interp(t, log.t, theta)


def log_scenario(log: Any, est: Any, lat_rad: float, use_encoder: bool) -> Any:
    """A noise-free scenario of the log's own motion and the estimate's attitude, arms and
    biases (rate at most :data:`BUDGET_RATE_HZ`)."""
    from northfinder.sim.imu_model import ImuErrors
    from northfinder.sim.profiles import custom_table
    from northfinder.sim.scenario import EncoderModel, Scenario

    t, theta = table_angle_of_log(log, est, lat_rad, use_encoder)
    imu = ImuErrors(None, tuple(est.gyro_bias), tuple(est.accel_bias), est.gyro_z_scale)
    r1, r2, dx, dy = est.arms
    enc = EncoderModel(0.0, 0.0) if use_encoder and log.has_encoder else None
    return Scenario.with_arms(lat_rad, log.height_m, est.heading, est.pitch, est.roll,
                              custom_table(t, theta), imu, r1_m=r1, r2_m=r2,
                              outer_arm_m=(dx, dy), rate_hz=min(log.rate_hz, BUDGET_RATE_HZ),
                              encoder=enc)


def log_model_uncertainty(log: Any, est: Any, noise: Any, opts: ModelOptions, lat_rad: float,
                          tolerances: Mapping[str, Any]) -> dict[str, Any]:
    """``extra`` entries of ``smooth --tolerances``: ``model_uncertainty`` (per quantity the
    model sigma, the statistical sigma beside it, the unit and each term's part) and
    ``model_uncertainty_budget`` (what it rests on). The sensitivities are those of the log's
    own motion, re-simulated (:func:`log_scenario`) and estimated with ``opts`` at keyframes of
    at least :data:`BUDGET_KEYFRAME_S`."""
    limits = term_limits(tolerances)
    b_opts = replace(opts, keyframe_s=max(opts.keyframe_s, BUDGET_KEYFRAME_S))
    run = tuple(t for t in terms_for(b_opts) if limits.get(t.name, 0.0) > 0)
    sc = log_scenario(log, est, lat_rad, opts.use_encoder)
    b = sensitivities(sc, noise, b_opts, terms=run) if run else Budget(
        sc.profile.description, {}, {}, (), (), 0.0)
    mu = model_uncertainty(b, limits)
    stat = quantities_sigma(est)
    for name, item in mu.items():
        item["sigma_statistical"] = stat[name]
    notes = budget_notes(b, limits)
    notes["motion"] = ("encoder angle" if opts.use_encoder and log.has_encoder
                       else "integrated gyro z") + f" at {PROFILE_KNOT_S:g}-s knots"
    return {"model_uncertainty": mu, "model_uncertainty_budget": notes}


def quantities_sigma(est: Any) -> dict[str, float]:
    """The statistical 1-sigma of the budget's quantities [SI, rad]."""
    return {"heading": est.heading_sigma, "r1": est.sigma("r1"), "r2": est.sigma("r2"),
            "accel_bias_x": float(est.accel_bias_sigma[0]),
            "accel_bias_y": float(est.accel_bias_sigma[1])}


def format_model_uncertainty(mu: Mapping[str, Any], notes: Mapping[str, Any] | None = None
                             ) -> str:
    """Statistical and model sigma side by side, with the largest term of each; ``notes``
    (:func:`budget_notes`) adds the estimated and the nonlinear terms."""
    lines = [f"{'quantity':<15}{'statistical':>12}{'model':>12}  {'unit':<7}largest model term"]
    for name, (unit, per) in QUANTITIES.items():
        item = mu[name]
        top = max(item["terms"].items(), key=lambda kv: abs(kv[1]), default=None)
        lines.append(f"{name:<15}{item['sigma_statistical'] / per:>12.3g}"
                     f"{item['sigma_model'] / per:>12.3g}  {unit:<7}"
                     + ("-" if top is None else f"{top[0]} ({abs(top[1]) / per:.3g})"))
    lines.append("model = root-sum-square of sensitivity x limit over the tolerances "
                 "(not in the statistical sigma)")
    if notes and notes.get("estimated_by_the_model"):
        lines.append("estimated by the model (in the statistical sigma, not the model part): "
                     + ", ".join(notes["estimated_by_the_model"]))
    if notes and notes.get("nonlinear_terms"):
        lines.append("not linear (the larger sensitivity used): "
                     + ", ".join(notes["nonlinear_terms"]))
    return "\n".join(lines)
