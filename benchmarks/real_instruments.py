"""Monte Carlo of the factor graph and the KF on logs of real instruments::

    e = wrap(heading_hat - heading_true),  RMSE = sqrt(mean e^2),  NEES = mean (e / sigma)^2,
    z_p = (p_hat - p_true) / sigma_p,      normalised RMS = sqrt(mean z_p^2)

per configuration ``profile x encoder (with / without) x size (1x, 2x)`` over seeds, for the
factor graph with the basic and the extended instrument model (``fg-basic``, ``fg-ext``) and the
paper's KF (``kf-none``, ``kf-comp`` with the true arms, ``kf-aug``), all on the SAME logs.

The instrument (:func:`instrument_keys`): navigation-grade FOG noise (``sim.instruments``'
``nav-fog``: ARW 0.0015 deg/sqrt(h), VRW 10 ug/sqrt(Hz), its bias random walks and bias
instability) with every term the extended model estimates, drawn per seed uniformly within
:data:`SIZES` times ``scale``: mount tilt of magnitude up to 1.5 arcmin in a random direction,
x / y gyro z-sensitivity up to 25 arcsec each, z-scale factor 40 ppm (random sign) with an
asymmetry up to 30 ppm, encoder 1st and 2nd harmonics up to 10 arcsec each (random phases) and a
latency up to 1 ms. The class's terms the model does not estimate (x/y scale, accelerometer
misalignment, K2) are off here: their effect is ``plan --budget``'s. The estimators get the
instrument's noise model with the z-scale prior sigma at the size of the draw's limit (40 ppm x
``scale``, a datasheet figure) and the extended model's default priors (graph.model).

The bound: ``benchmarks.crb.crb(model="extended")`` at each profile and size's seed-0 truth,
with the table angle known (logs with an encoder) or a free function of time (without:
``theta_knot_s`` = :data:`NO_ENCODER_KNOT_S`).

Every term (``--every-term``): each seed's instrument also gets what real sensors and benches
add (benchmarks.every_term: a settling and breathing base, output counts, bias warm-up) and the
class's bias instability, drawn per seed within ``scale`` x its sizes. No dither residual by
default: the class is a fibre-optic gyro, which has no mechanical dither; ``--dither-arcsec A``
adds a dithered ring-laser gyro's residual to test that case too.

The CRB stays that of the installation terms alone (the extended model has no base motion,
counts or warm-up): with every term it is a reference, not a bound the estimator can reach.

``fg-window`` is what ``northfinder smooth LOG --window 120`` runs on a log
(benchmarks.window_vs_batch): noise levels and the base model from the log's first
graph.noise_fit.HEAD_S seconds, then graph.window.smooth_window; its record holds
``sigma_ratio``, its heading sigma over ``fg-smooth``'s on the same log.

Run: ``python -m northfinder.benchmarks.real_instruments [--seeds 8] [--minutes 10]
[--workers 2] [--profiles ...] [--scales 1,2] [--encoder both|yes|no] [--every-term]
[--dither-arcsec A]``.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from typing import Any

import numpy as np

from northfinder.benchmarks import common as C
from northfinder.benchmarks.every_term import (
    EVERY_TERM_SIZES,
    add_every_term_options,
    every_term_keys,
    every_term_options,
    leave_out,
)
from northfinder.benchmarks.window_vs_batch import (
    WINDOW_S,
    add_sigma_ratio,
    window_criteria,
    window_method,
)
from northfinder.factors.units import ARCSEC, MM, UG
from northfinder.graph.misfit import UNTRUSTED

#: profiles of the acceptance list (names of benchmarks.common)
PROFILES: tuple[str, ...] = ("reciprocating", "indexed-4", "slow-oscillation", "constant")
#: methods, in table order (``fg-twin``: the basic model on the same seed's log with every
#: instrument term off, the same noise: ``fg-ext - fg-twin`` is what the terms move)
#: the method the tables and criteria judge (``--judge``)
JUDGED = "fg-ext"
METHODS: tuple[str, ...] = ("fg-basic", "fg-ext", "fg-smooth", "fg-window", "kf-none", "kf-comp",
                             "kf-aug", "fg-twin")
#: the installation errors' sizes at 1x, as measured on real hardware (datasheet units)
SIZES: dict[str, float] = {"mount_tilt_arcsec": 90.0, "gyro_z_sensitivity_arcsec": 25.0,
                           "gyro_z_scale_ppm": 40.0, "gyro_z_asymmetry_ppm": 30.0,
                           "encoder_harmonic_arcsec": 10.0, "encoder_latency_ms": 1.0}
#: the instrument class whose noise is used
BASE_CLASS: str = "nav-fog"
#: the class's terms the model does not estimate, switched off
UNESTIMATED_OFF: dict[str, Any] = {"gyro_scale_ppm": 0.0, "accel_scale_ppm": 0.0,
                                   "accel_misalignment_arcsec": [[0.0] * 3] * 3,
                                   "accel_k2_ug_per_g2": 0.0,
                                   "gyro_g_sensitivity_dph_per_g": 0.0}
#: the extended model's terms compared with the truth (graph.parameters names)
INSTRUMENT_TERMS: tuple[str, ...] = ("mount_tilt_x", "mount_tilt_y", "gyro_xy_z_sensitivity_x",
                                     "gyro_xy_z_sensitivity_y", "gyro_z_scale_asymmetry",
                                     "encoder_harmonic_cos1", "encoder_harmonic_sin1",
                                     "encoder_harmonic_cos2", "encoder_harmonic_sin2",
                                     "encoder_latency")
#: quantities of :func:`shift_vs_twin`
SHIFT_KEYS: tuple[str, ...] = ("heading", "r1", "r2", "accel_bias_x", "accel_bias_y",
                               "accel_bias_z")
#: the words of the note that says the data turned the moving base on (graph.noise_fit)
MOVING_BASE_ON = "moving base turned on"


def instrument_keys(seed: int, scale: float, bias_instability: bool = False) -> dict[str, Any]:
    """Datasheet keys (``sim.instruments.instrument_from_keys``) of seed ``seed``'s instrument:
    the estimable terms drawn uniformly within ``scale`` x :data:`SIZES` (the same uniform
    draws for every scale, so a 2x log is the 1x log's errors doubled); the class's bias
    instability (Gauss-Markov floor) only with ``bias_instability``."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(0x1212,)))
    u = rng.uniform(size=11)
    s = float(scale)
    tilt = SIZES["mount_tilt_arcsec"] * s * math.sqrt(u[0])   # uniform over the disc
    az = 2.0 * math.pi * u[1]
    zs = SIZES["gyro_z_sensitivity_arcsec"] * s * (2.0 * u[2:4] - 1.0)
    mis = [[0.0] * 3 for _ in range(3)]
    mis[0][2], mis[1][2] = float(zs[0]), float(zs[1])
    bi = {} if bias_instability else {"gyro_bias_instability_dph": 0.0,
                                      "accel_bias_instability_ug": 0.0}
    return {"preset": BASE_CLASS, "name": f"{BASE_CLASS}-real-{s:g}x", **UNESTIMATED_OFF, **bi,
            "gyro_misalignment_arcsec": mis,
            "gyro_z_scale_ppm": SIZES["gyro_z_scale_ppm"] * s * (1.0 if u[4] < 0.5 else -1.0),
            "gyro_z_scale_prior_ppm": SIZES["gyro_z_scale_ppm"] * s,
            "gyro_z_asymmetry_ppm": SIZES["gyro_z_asymmetry_ppm"] * s * (2.0 * u[5] - 1.0),
            "mount_tilt_arcsec": [tilt * math.cos(az), tilt * math.sin(az)],
            "encoder_harmonics_arcsec": list(SIZES["encoder_harmonic_arcsec"] * s * u[6:8]),
            "encoder_harmonic_phases_deg": list(360.0 * u[8:10] - 180.0),
            "encoder_latency_ms": SIZES["encoder_latency_ms"] * s * float(u[10])}


def make_scenario(profile: str, seed: int, duration_s: float, scale: float, encoder: bool,
                  bias_instability: bool = False, every_term: bool = False,
                  dither_arcsec: float = 0.0, without: Sequence[str] = ()):
    """The benchmark scenario (benchmarks.common: 45 deg N, 3 cm arms, outer arm (10, -8) mm,
    200 Hz, heading per seed) with seed ``seed``'s instrument (with ``every_term``: plus
    :func:`every_term_keys` and the class's bias instability); and the estimators' noise model.

    Returns
    -------
    (sim.Scenario, ImuNoise)
    """
    from northfinder.sim.instruments import instrument_from_keys, with_instrument

    keys = instrument_keys(seed, scale, bias_instability or every_term)
    if every_term:
        keys.update(leave_out(every_term_keys(seed, scale, dither_arcsec), without))
    sc = with_instrument(C.make_scenario(profile, seed, duration_s), keys)
    if not encoder:
        sc = replace(sc, encoder=None)
    return sc, instrument_from_keys(keys).noise


def run_method(method: str, log, noise, keyframe_s: float) -> dict[str, Any]:
    """One estimator's JSON dict on ``log`` (``fg-basic``/``fg-ext``: the batch with the basic
    or extended instrument model; ``kf-*``: benchmarks.common's KF variants)."""
    if method.startswith("kf-"):
        return C.run_method(method, log, noise)
    if method == "fg-window":
        return window_method(log)
    if method == "fg-smooth":   # what plain `northfinder smooth LOG` runs (graph.inputs' rules)
        from northfinder.graph.inputs import latitude_rad, model_options, resolve_noise
        from northfinder.graph.noise_fit import smooth_adaptive

        site_noise, _, _ = resolve_noise(None, log.site)
        opts = model_options(motion_log=log, tilt_log=log, rate_hz=log.rate_hz)
        return smooth_adaptive(log, site_noise, opts,
                               lat_rad=latitude_rad(None, log.site)).estimate.to_json_dict()
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.model import ModelOptions

    model = {"fg-basic": "basic", "fg-ext": "extended"}.get(method)
    if model is None:
        raise ValueError(f"unknown method {method!r}: use {', '.join(METHODS)}")
    opts = ModelOptions(keyframe_s=keyframe_s, instrument_model=model)
    return smooth_batch(log, noise, opts).to_json_dict()


def true_instrument(sc) -> dict[str, float]:
    """The extended model's parameters (:data:`INSTRUMENT_TERMS`) of scenario ``sc`` [SI]."""
    ins, G = sc.installation, np.asarray(sc.sensor.gyro_matrix_error, dtype=float)
    (a1, a2), (p1, p2) = ins.encoder_harmonics_rad, ins.encoder_harmonic_phases_rad
    vals = (*ins.mount_tilt_rad, G[0, 2], G[1, 2], sc.sensor.gyro_z_asymmetry,
            a1 * math.sin(p1), a1 * math.cos(p1), a2 * math.sin(p2), a2 * math.cos(p2),
            ins.encoder_latency_s)
    return dict(zip(INSTRUMENT_TERMS, (float(v) for v in vals), strict=True))


def _z(err: float, sigma: float) -> float:
    return err / sigma if sigma > 0 and math.isfinite(sigma) else math.nan


def record_of(d: dict[str, Any], sc, method: str) -> dict[str, Any]:
    """The errors of one estimate: heading, its sigma, chi2/dof, notes, arms and IMU-frame
    accelerometer biases (absolute and normalised), the extended terms normalised."""
    truth = sc.truth_dict()
    e = C.errors_of(d, truth, "fg-batch" if method.startswith("fg") else method)
    arms = method.startswith("fg") or method == "kf-aug"
    ba_s = np.asarray(d["accel_bias_sigma_mps2"], float)
    notes = [str(n) for n in d.get("notes", [])]
    rec: dict[str, Any] = {
        "heading_err_rad": e.heading_err, "heading_sigma_rad": e.heading_sigma,
        "chi2_per_dof": float(d.get("chi2_per_dof", math.nan)),
        "untrusted": any(UNTRUSTED in n for n in notes), "notes": notes,
        "r1_err_m": e.r1_err, "r2_err_m": e.r2_err,
        "r1_z": _z(e.r1_err, float(d["r1_sigma_m"])) if arms else math.nan,
        "r2_z": _z(e.r2_err, float(d["r2_sigma_m"])) if arms else math.nan,
        "accel_bias_err_mps2": e.accel_bias_err.tolist(),
        "accel_bias_z": [_z(a, s) for a, s in zip(e.accel_bias_err, ba_s, strict=True)],
        "r1_sigma_m": float(d["r1_sigma_m"]), "r2_sigma_m": float(d["r2_sigma_m"]),
        "accel_bias_sigma_mps2": ba_s.tolist(),
        "runtime_s": float(d.get("runtime_s", math.nan))}
    inst = d.get("instrument")
    if isinstance(inst, dict):
        tv = true_instrument(sc)
        rec["instrument_z"] = {n: _z(float(inst[n]["value"]) - tv[n], float(inst[n]["sigma"]))
                               for n in INSTRUMENT_TERMS if inst[n].get("observable")}
    return rec


def run_task(profile: str, seed: int, duration_s: float, scale: float, encoder: bool,
             methods: Sequence[str], keyframe_s: float = 1.0, bias_instability: bool = False,
             every_term: bool = False, dither_arcsec: float = 0.0,
             without: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Simulate one log and run every method on it; one record per method (failures kept);
    ``fg-window``'s record gets ``sigma_ratio`` (its heading sigma over ``fg-smooth``'s) when
    both ran."""
    from northfinder.sim import simulate

    sc, noise = make_scenario(profile, seed, duration_s, scale, encoder, bias_instability,
                              every_term, dither_arcsec, without)
    log = simulate(sc)
    out = []
    base = {"profile": profile, "encoder": bool(encoder), "scale": float(scale),
            "seed": int(seed), "bias_instability": bool(bias_instability or every_term),
            "every_term": bool(every_term), "dither_arcsec": float(dither_arcsec),
            "without": list(without)}
    for m in methods:
        if m == "fg-twin":
            continue
        rec: dict[str, Any] = {**base, "method": m}
        t0 = time.perf_counter()
        d, err = C.safe_call(lambda m=m: run_method(m, log, noise, keyframe_s))
        if d is not None:
            r, err = C.safe_call(lambda d=d, m=m: record_of(d, sc, m))
            if r is not None and not (math.isfinite(r["heading_err_rad"])
                                      and r["heading_sigma_rad"] > 0):
                r, err = None, "non-finite heading or sigma"
            d = r
        rec.update(ok=d is not None, error=err, wall_s=time.perf_counter() - t0, **(d or {}))
        out.append(rec)
    add_sigma_ratio(out)
    if "fg-twin" in methods:
        out.append(_twin_record(sc, noise, keyframe_s, base))
    return out


def ideal_twin(sc):
    """``sc`` with every instrument term off (z scale kept): the same seeded noise streams."""
    from northfinder.sim.installation import Installation
    from northfinder.sim.sensor_errors import SensorErrors

    return replace(sc, sensor=SensorErrors(), installation=Installation())


def _twin_record(sc, noise, keyframe_s: float, base: dict[str, Any]) -> dict[str, Any]:
    """The ``fg-twin`` record: the basic model on :func:`ideal_twin`'s log."""
    from northfinder.sim import simulate

    tw = ideal_twin(sc)
    rec: dict[str, Any] = {**base, "method": "fg-twin"}
    t0 = time.perf_counter()
    d, err = C.safe_call(lambda: record_of(run_method("fg-basic", simulate(tw), noise,
                                                      keyframe_s), tw, "fg-basic"))
    rec.update(ok=d is not None, error=err, wall_s=time.perf_counter() - t0, **(d or {}))
    return rec


#: knot spacing [s] of the free table angle of the bound for logs without an encoder
#: (benchmarks.crb's ``theta_knot_s``; converged there to 0.01 % from 0.25 s down)
NO_ENCODER_KNOT_S: float = 0.25


def crb_key(profile: str, scale: float, encoder: bool = True) -> str:
    """Key of a bound: ``profile/1x`` (table angle known), ``profile/free-angle/1x`` (angle a
    free function, for logs without an encoder)."""
    return f"{profile}/{scale:g}x" if encoder else f"{profile}/free-angle/{scale:g}x"


def crb_task(profile: str, duration_s: float, scale: float, block: int = 4,
             encoder: bool = True) -> dict[str, Any]:
    """Heading CRB of the extended model at the seed-0 truth of ``profile`` and ``scale``
    [rad], with the estimators' priors; the table angle known (``encoder``) or a free function
    of time (a spline with knots every :data:`NO_ENCODER_KNOT_S` seconds)."""
    from northfinder.benchmarks.crb import crb

    sc, noise = make_scenario(profile, 0, duration_s, scale, True)
    ext = crb(sc, noise, block=block, model="extended", n_times=2,
              theta_knot_s=None if encoder else NO_ENCODER_KNOT_S)
    return {"profile": profile, "scale": float(scale), "block": block, "encoder": encoder,
            "theta_knot_s": None if encoder else NO_ENCODER_KNOT_S,
            "heading_ext": ext.get("heading"), "r1_ext": ext.get("r1"), "r2_ext": ext.get("r2"),
            "sigma_ext": dict(zip(ext.names, ext.sigma.tolist(), strict=True)),
            "runtime_s": ext.runtime_s}


def config_key(profile: str, encoder: bool, scale: float) -> str:
    """``profile/enc|no-enc/1x``: the name of one configuration."""
    return f"{profile}/{'enc' if encoder else 'no-enc'}/{scale:g}x"


def _nrms(vals: Sequence[float]) -> float:
    a = np.asarray([v for v in vals if v is not None and math.isfinite(v)], float)
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def summarise(records: list[dict[str, Any]], crbs: dict[str, dict[str, Any]]
              ) -> list[dict[str, Any]]:
    """One row per configuration x method (table order) with the metrics of the module."""
    keys = sorted({(r["profile"], r["encoder"], r["scale"], r["method"]) for r in records},
                  key=lambda k: (PROFILES.index(k[0]) if k[0] in PROFILES else 99, not k[1],
                                 k[2], METHODS.index(k[3]) if k[3] in METHODS else 99))
    rows = []
    for prof, enc, scale, m in keys:
        rs = [r for r in records if (r["profile"], r["encoder"], r["scale"], r["method"])
              == (prof, enc, scale, m)]
        ok = [r for r in rs if r["ok"]]
        row: dict[str, Any] = {"config": config_key(prof, enc, scale), "profile": prof,
                               "encoder": enc, "scale": scale, "method": m, "runs": len(rs),
                               "ok": len(ok),
                               "fail_reasons": sorted({str(r["error"]) for r in rs
                                                       if not r["ok"]})}
        if ok:
            bound = crbs.get(crb_key(prof, scale, enc)) or crbs.get(crb_key(prof, scale), {})
            row.update(_metrics(ok, bound), crb_angle_known=bool(bound.get("encoder", True)))
            twins = {r["seed"]: r for r in records if r["method"] == "fg-twin" and r["ok"]
                     and (r["profile"], r["encoder"], r["scale"]) == (prof, enc, scale)}
            if m == "fg-ext" and twins:
                row["shift_vs_twin"] = shift_vs_twin(ok, twins)
            ratios = [r["sigma_ratio"] for r in ok if "sigma_ratio" in r]
            if ratios:
                dev = np.abs(np.asarray(ratios) - 1.0)
                row.update(sigma_ratio_n=len(ratios), sigma_ratio_median=float(
                    np.median(ratios)), sigma_dev_median=float(np.median(dev)),
                    sigma_dev_max=float(dev.max()))
        rows.append(row)
    return rows


def shift_vs_twin(ok: list[dict[str, Any]], twins: dict[int, dict[str, Any]]
                  ) -> dict[str, float]:
    """RMS over seeds of ``(fg-ext - fg-twin) / sigma_ext`` (same noise, instrument terms on
    vs off) of heading, r1, r2 and the accelerometer biases: what the terms move the estimate
    by, in the extended model's sigmas."""
    pairs = [(r, twins[r["seed"]]) for r in ok if r["seed"] in twins]
    out = {"n": float(len(pairs)),
           "heading": _nrms([(a["heading_err_rad"] - b["heading_err_rad"])
                             / a["heading_sigma_rad"] for a, b in pairs])}
    for k in ("r1", "r2"):
        out[k] = _nrms([(a[f"{k}_err_m"] - b[f"{k}_err_m"]) / a[f"{k}_sigma_m"]
                        for a, b in pairs])
    for i, ax in enumerate("xyz"):
        out[f"accel_bias_{ax}"] = _nrms([(a["accel_bias_err_mps2"][i]
                                          - b["accel_bias_err_mps2"][i])
                                         / a["accel_bias_sigma_mps2"][i] for a, b in pairs])
    return out


def _metrics(ok: list[dict[str, Any]], crb: dict[str, Any]) -> dict[str, Any]:
    """The metrics of one row from its successful records."""
    e = np.array([r["heading_err_rad"] for r in ok])
    s = np.array([r["heading_sigma_rad"] for r in ok])
    n = len(e)
    lo, hi = C.nees_band(n)
    nees = float(np.mean((e / s) ** 2))
    rmse = float(np.sqrt(np.mean(e**2)))
    chi = [r["chi2_per_dof"] for r in ok if math.isfinite(r.get("chi2_per_dof", math.nan))]
    crb_h = float(crb.get("heading_ext", math.nan) or math.nan)
    bz = np.array([r["accel_bias_z"] for r in ok], float)
    out: dict[str, Any] = {
        "mean_arcsec": float(e.mean() / ARCSEC), "rmse_arcsec": rmse / ARCSEC,
        "mean_sigma_arcsec": float(s.mean() / ARCSEC), "crb_arcsec": crb_h / ARCSEC,
        "rmse_over_crb": rmse / crb_h, "nees": nees, "nees_lo": lo, "nees_hi": hi,
        "nees_ok": bool(lo <= nees <= hi),
        "chi2_min": min(chi) if chi else math.nan, "chi2_max": max(chi) if chi else math.nan,
        "untrusted": sum(bool(r["untrusted"]) for r in ok),
        "moving_base_on": sum(any(MOVING_BASE_ON in n for n in r.get("notes", ())) for r in ok),
        "r1_nrms": _nrms([r["r1_z"] for r in ok]), "r2_nrms": _nrms([r["r2_z"] for r in ok]),
        "r1_rmse_mm": _nrms([r["r1_err_m"] for r in ok]) / MM,
        "r2_rmse_mm": _nrms([r["r2_err_m"] for r in ok]) / MM,
        "ba_nrms": [_nrms(bz[:, i]) for i in range(3)],
        "ba_rmse_ug": [_nrms([r["accel_bias_err_mps2"][i] for r in ok]) / UG for i in range(3)],
        "runtime_s": float(np.mean([r["runtime_s"] for r in ok])),
        "err_by_seed": {str(r["seed"]): r["heading_err_rad"] / ARCSEC for r in ok}}
    if any("instrument_z" in r for r in ok):
        out["instrument_nrms"] = {t: _nrms([r.get("instrument_z", {}).get(t, math.nan)
                                            for r in ok]) for t in INSTRUMENT_TERMS}
    return out


#: acceptance bounds: chi2/dof range and heading RMSE over the bound
CHI2_RANGE: tuple[float, float] = (0.8, 1.3)
MAX_RMSE_OVER_CRB: float = 1.1
MAX_NRMS: float = 1.5
KF_METHODS: tuple[str, ...] = ("kf-none", "kf-comp", "kf-aug")
#: two-sided level of the sampling bands and of the paired tests
LEVEL: float = 0.95


def rmse_excess(ratio: float, n: int, limit: float = MAX_RMSE_OVER_CRB,
                level: float = LEVEL) -> dict[str, Any]:
    """Whether RMSE/CRB = ``ratio`` over ``n`` runs is compatible with an estimator whose RMSE
    is ``limit`` x CRB: for zero-mean Gaussian errors ``n (ratio / limit)^2 ~ chi2(n)``, so the
    ratio falls in ``limit * sqrt(chi2_{(1 -/+ level)/2}(n) / n)`` (``band_lo``, ``band_hi``)
    with probability ``level``; ``p = P(chi2(n) >= n (ratio / limit)^2)`` (one-sided);
    ``significant``: above the band."""
    from scipy.stats import chi2

    from northfinder.benchmarks.mc import rmse_ratio_band

    lo, hi = rmse_ratio_band(n, level)
    return {"n": int(n), "band_lo": limit * lo, "band_hi": limit * hi,
            "p": float(chi2.sf(n * (ratio / limit) ** 2, n)),
            "significant": bool(ratio > limit * hi)}


def paired(a: dict[str, float], b: dict[str, float], level: float = LEVEL) -> dict[str, Any]:
    """Paired comparison of two methods' heading errors on the seeds both have (``{seed:
    error}``, any one unit): ``d_i = a_i^2 - b_i^2``, its mean ``mean_d`` [unit^2], the paired
    t of ``d`` (positive: ``a`` worse), Student's two-sided ``level`` quantile ``t_crit`` for
    ``n - 1`` degrees of freedom, ``a_better`` (seeds with ``|a| < |b|``) and ``significant``
    (``|t| > t_crit``)."""
    from scipy.stats import t as student

    from northfinder.benchmarks.mc import paired_t

    common = sorted(set(a) & set(b), key=str)
    d = np.array([a[k] ** 2 - b[k] ** 2 for k in common], float)
    t, n = paired_t(a, b)
    crit = float(student.ppf(0.5 + level / 2.0, n - 1)) if n >= 2 else math.nan
    return {"n": n, "mean_d": float(d.mean()) if n else math.nan, "t": t, "t_crit": crit,
            "a_better": int(np.sum(d < 0)), "significant": bool(abs(t) > crit)}


def paired_vs_kf(rows: list[dict[str, Any]], method: str | None = None) -> list[dict[str, Any]]:
    """:func:`paired` of ``method`` against each KF variant per configuration (errors in
    arcsec, so ``mean_d`` in arcsec^2): ``{config, kf, rmse, rmse_kf, **paired}``."""
    method = method or JUDGED
    by = {(r["config"], r["method"]): r for r in rows}
    out = []
    for cfg in dict.fromkeys(r["config"] for r in rows):
        f = by.get((cfg, method))
        for m in KF_METHODS:
            k = by.get((cfg, m))
            if f and k and f.get("ok") and k.get("ok"):
                out.append({"config": cfg, "kf": m, "rmse": f["rmse_arcsec"],
                            "rmse_kf": k["rmse_arcsec"],
                            **paired(f["err_by_seed"], k["err_by_seed"])})
    return out


def criteria(rows: list[dict[str, Any]], method: str | None = None) -> list[dict[str, Any]]:
    """The acceptance list per configuration for ``method``: each criterion as
    ``{config, criterion, met, value}`` (``value`` the numbers in words)."""
    method = method or JUDGED
    by = {(r["config"], r["method"]): r for r in rows}
    out = []
    for cfg in dict.fromkeys(r["config"] for r in rows):
        f = by.get((cfg, method))
        if f is None or not f.get("ok"):
            out.append({"config": cfg, "criterion": "runs", "met": False,
                        "value": f"{method}: no successful run"})
            continue

        def add(name: str, met: bool, value: str, cfg: str = cfg, **kw: Any) -> None:
            out.append({"config": cfg, "criterion": name, "met": bool(met), "value": value,
                        **kw})

        lo, hi = CHI2_RANGE
        add("chi2/dof", lo <= f["chi2_min"] and f["chi2_max"] <= hi,
            f"{f['chi2_min']:.3f}-{f['chi2_max']:.3f}")
        add("no untrusted note", f["untrusted"] == 0, f"{f['untrusted']} of {f['ok']}")
        add("NEES in 95 % band", f["nees_ok"],
            f"{f['nees']:.2f} in [{f['nees_lo']:.2f}, {f['nees_hi']:.2f}]")
        ratio = f["rmse_over_crb"]
        ex = rmse_excess(ratio, f["ok"])
        add("RMSE <= 1.1 CRB", ratio <= MAX_RMSE_OVER_CRB,
            f"{ratio:.2f}" + ("" if ratio <= MAX_RMSE_OVER_CRB else
                              f" (band of an estimator at 1.1 CRB, n = {ex['n']}: "
                              f"[{ex['band_lo']:.2f}, {ex['band_hi']:.2f}], p = {ex['p']:.3f})"),
            significant=ex["significant"])
        worse, sig = [], False
        for m in KF_METHODS:
            k = by.get((cfg, m))
            if k and k.get("ok") and k["rmse_arcsec"] <= f["rmse_arcsec"]:
                pr = paired(f["err_by_seed"], k["err_by_seed"])
                sig = sig or pr["significant"]
                worse.append(f"{m} {k['rmse_arcsec']:.1f}\" (paired t {pr['t']:+.1f}, "
                             f"n {pr['n']})")
        add("RMSE below every KF", not worse,
            f"{f['rmse_arcsec']:.1f}\"" + (f" vs {', '.join(worse)}" if worse else ""),
            significant=sig)
        add("arms nRMS <= 1.5", max(f["r1_nrms"], f["r2_nrms"]) <= MAX_NRMS,
            f"r1 {f['r1_nrms']:.2f}, r2 {f['r2_nrms']:.2f}")
        add("accel bias nRMS <= 1.5", max(f["ba_nrms"]) <= MAX_NRMS,
            "x {:.2f}, y {:.2f}, z {:.2f}".format(*f["ba_nrms"]))
        w = by.get((cfg, "fg-window"))
        if method != "fg-window" and w is not None:
            window_criteria(w, add)
    return out


def _fmt(v: Any, spec: str = ".3g") -> str:
    if isinstance(v, (float, np.floating)):
        return "-" if not math.isfinite(v) else format(v, spec)
    return str(v)


def markdown(rows: list[dict[str, Any]], checks: list[dict[str, Any]]) -> str:
    """The compact table per configuration, the KF and basic-model columns, the criteria."""
    by = {(r["config"], r["method"]): r for r in rows}
    cfgs = list(dict.fromkeys(r["config"] for r in rows))
    t1 = []
    for c in cfgs:
        f, b = by.get((c, JUDGED), {}), by.get((c, "fg-basic"), {})
        kf = [by.get((c, m), {}).get("rmse_arcsec", math.nan) for m in KF_METHODS]
        crb = _fmt(f.get("crb_arcsec", math.nan)) + ("" if f.get("crb_angle_known", True)
                                                      or not f else " (a)")
        t1.append([c, f"{f.get('ok', 0)}/{f.get('runs', 0)}", crb,
                   _fmt(f.get("mean_sigma_arcsec", math.nan)),
                   _fmt(f.get("rmse_arcsec", math.nan)), _fmt(f.get("rmse_over_crb", math.nan)),
                   _fmt(f.get("nees", math.nan)) + (" ok" if f.get("nees_ok") else " OUT"),
                   f"{_fmt(f.get('chi2_min', math.nan))}-{_fmt(f.get('chi2_max', math.nan))}",
                   str(f.get("untrusted", "-")), _fmt(f.get("r1_nrms", math.nan)),
                   _fmt(f.get("r2_nrms", math.nan)),
                   "/".join(_fmt(v, ".2f") for v in f.get("ba_nrms", [math.nan] * 3)),
                   *[_fmt(v) for v in kf], _fmt(b.get("rmse_arcsec", math.nan)),
                   _fmt(b.get("nees", math.nan)), _fmt(b.get("chi2_max", math.nan)),
                   str(b.get("untrusted", "-"))])
    md = C.md_table(["config", "ok", "CRB ext [\"]", "mean σ [\"]", "RMSE [\"]", "RMSE/CRB", "NEES",
                     "chi2/dof", "untrusted", "r1 nRMS", "r2 nRMS", "bias x/y/z nRMS",
                     "kf-none [\"]", "kf-comp [\"]", "kf-aug [\"]", "basic RMSE [\"]",
                     "basic NEES", "basic chi2 max", "basic untrusted"], t1)
    md += ("\n\nCRB ext: the extended model's bound with the table angle known (a perfect "
           "encoder); (a): with the angle a free function of time (a cubic spline with knots "
           f"every {NO_ENCODER_KNOT_S:g} s), for logs without an encoder.")
    inst = [[c] + [_fmt(by[(c, JUDGED)].get("instrument_nrms", {}).get(t, math.nan), ".2f")
                   for t in INSTRUMENT_TERMS] for c in cfgs if (c, JUDGED) in by]
    md += ("\n\n### Extended terms: normalised RMS of (estimate - truth) / sigma (fg-ext; '-': "
           "held at the prior)\n\n" + C.md_table(["config", *INSTRUMENT_TERMS], inst))
    sh = [[c] + [_fmt(by[(c, JUDGED)]["shift_vs_twin"].get(k, math.nan), ".2f")
                 for k in SHIFT_KEYS] for c in cfgs if "shift_vs_twin" in by.get((c, JUDGED), {})]
    if sh:
        md += ("\n\n### What the instrument terms move (fg-ext on the log minus fg-twin, the basic "
               "model on the same seed's log with every term off): RMS over seeds, in fg-ext's "
               "sigmas\n\n" + C.md_table(["config", *SHIFT_KEYS], sh))
    win = [[c, f"{w['ok']}/{w['runs']}",
            f"{w.get('moving_base_on', '-')} / "
            f"{by.get((c, 'fg-smooth'), {}).get('moving_base_on', '-')}",
            _fmt(w.get("rmse_arcsec", math.nan)),
            _fmt(w.get("mean_sigma_arcsec", math.nan)),
            _fmt(w.get("nees", math.nan)) + (" ok" if w.get("nees_ok") else " OUT"),
            f"{_fmt(w.get('chi2_min', math.nan))}-{_fmt(w.get('chi2_max', math.nan))}",
            str(w.get("untrusted", "-")), _fmt(w.get("sigma_ratio_median", math.nan), ".3f"),
            _fmt(w.get("sigma_dev_median", math.nan), ".3f"),
            _fmt(w.get("sigma_dev_max", math.nan), ".3f")]
           for c in cfgs if (w := by.get((c, "fg-window"))) is not None]
    if win:
        md += (f"\n\n### The window (fg-window: `smooth --window {WINDOW_S:g}`) against the batch "
               "(fg-smooth) on the same logs\n\n"
               + C.md_table(["config", "ok", "moving base on: window / batch", "RMSE [\"]",
                             "mean σ [\"]", "NEES", "chi2/dof",
                             "untrusted", "σ_win/σ_batch median", "abs(ratio-1) median",
                             "abs(ratio-1) max"], win))
    names = list(dict.fromkeys(c["criterion"] for c in checks))
    grid = {(c["config"], c["criterion"]): c for c in checks}
    t3 = [[c] + [_verdict(grid[(c, n)]) if (c, n) in grid else "-" for n in names]
          for c in cfgs]
    md += f"\n\n### Criteria ({JUDGED})\n\n" + C.md_table(["config", *names], t3)
    md += ("\n\nMISSED (n.s.): formally missed, but not significantly (the RMSE/CRB inside the "
           f"{LEVEL:.0%} sampling band of an estimator at exactly 1.1 CRB; a KF's lower RMSE "
           "with |paired t| below Student's quantile).")
    missed = [f"- {c['config']}: {c['criterion']} MISSED: {c['value']}" for c in checks
              if not c["met"]]
    md += "\n\n" + ("\n".join(missed) if missed else "Every criterion met on every configuration.")
    return md + "\n\n" + significance_md(rows) + "\n"


def _verdict(check: dict[str, Any]) -> str:
    """Grid cell of one criterion: met, MISSED or MISSED (n.s.) (not significant)."""
    if check["met"]:
        return "met"
    return "MISSED (n.s.)" if check.get("significant") is False else "MISSED"


def significance_md(rows: list[dict[str, Any]], method: str | None = None) -> str:
    """Table of the sampling tests per configuration: RMSE/CRB against the band of an
    estimator at 1.1 CRB (:func:`rmse_excess`) and ``method`` vs each KF (:func:`paired`)."""
    method = method or JUDGED
    by = {(r["config"], r["method"]): r for r in rows}
    pv = {(q["config"], q["kf"]): q for q in paired_vs_kf(rows, method)}
    table = []
    for c in dict.fromkeys(r["config"] for r in rows):
        f = by.get((c, method), {})
        if not f.get("ok"):
            continue
        ex = rmse_excess(f["rmse_over_crb"], f["ok"])
        cells = []
        for m in KF_METHODS:
            q = pv.get((c, m))
            cells.append("-" if q is None else
                         f"{q['mean_d']:+.3g} / {_fmt(q['t'], '+.1f')} / {q['a_better']}"
                         f" of {q['n']}")
        table.append([c, f["ok"], _fmt(f["rmse_over_crb"], ".3f"),
                      f"[{ex['band_lo']:.2f}, {ex['band_hi']:.2f}]", _fmt(ex["p"], ".3f"),
                      _fmt(f["nees"], ".2f"), *cells])
    return (f"### Sampling tests ({method})\n\nRMSE/CRB band: where the ratio of an estimator "
            "whose RMSE is exactly 1.1 CRB falls with probability "
            f"{LEVEL:.0%} (1.1 sqrt(chi2(n)/n)); p: the chance that it shows this ratio or "
            f"more. {method} vs KF: mean over the common seeds of e_{method}^2 - e_kf^2 "
            "[arcsec^2] / paired t of those differences (positive: "
            f"{method} worse) / seeds where {method}'s |error| is the smaller.\n\n"
            + C.md_table(["config", "n", "RMSE/CRB", "band at 1.1", "p", "NEES",
                          *[f"vs {m}" for m in KF_METHODS]], table))


def _call(kind: str, args: tuple) -> tuple[str, Any]:
    """Pool entry point: ``("crb", crb_task(*args))`` or ``("mc", run_task(*args))``."""
    return kind, (crb_task(*args) if kind == "crb" else run_task(*args))


def execute(jobs: list[tuple[str, tuple]], workers: int, on_done=None
            ) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]]]:
    """Run the CRB and Monte Carlo jobs serially or in ``workers`` processes; records and the
    CRB per ``profile/scale`` (``on_done(records, crbs)`` after each job)."""
    records: list[dict[str, Any]] = []
    crbs: dict[str, dict[str, Any]] = {}

    def done(kind: str, res: Any) -> None:
        if kind == "crb":
            crbs[crb_key(res["profile"], res["scale"], res.get("encoder", True))] = res
        else:
            records.extend(res)
        if on_done is not None:
            on_done(records, crbs)

    if workers <= 1:
        for kind, args in jobs:
            done(*_call(kind, args))
    else:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            futs = [ex.submit(_call, kind, args) for kind, args in jobs]
            for fut in as_completed(futs):
                done(*fut.result())
    return records, crbs


def _parser():
    p = C.base_parser("real_instruments",
                      "Monte Carlo on real-instrument logs: basic and extended factor graph, "
                      "the KF variants and the extended model's CRB.")
    p.add_argument("--seeds", type=int, default=None, help="seeds per configuration (8; quick 2)")
    p.add_argument("--first-seed", type=int, default=0, help="first seed (0)")
    p.add_argument("--minutes", type=float, default=None, help="log length [min] (10; quick 3)")
    p.add_argument("--profiles", default=None, help=f"subset of {','.join(PROFILES)}")
    p.add_argument("--scales", default="1,2", help="sizes relative to SIZES (1,2)")
    p.add_argument("--encoder", default="both", choices=("both", "yes", "no"))
    p.add_argument("--methods", default=None, help=f"subset of {','.join(METHODS)}")
    p.add_argument("--judge", default=JUDGED,
                   choices=("fg-basic", "fg-ext", "fg-smooth", "fg-window"),
                   help=f"the method the tables and criteria judge ({JUDGED}; fg-smooth: plain "
                        "`northfinder smooth` on the log)")
    p.add_argument("--workers", type=int, default=1, help="local processes (1)")
    p.add_argument("--keyframe-s", type=float, default=1.0, help="factor-graph keyframe [s] (1)")
    p.add_argument("--bias-instability", action="store_true",
                   help="add the class's bias instability (Gauss-Markov floor; the model has "
                        "constant biases)")
    add_every_term_options(p)
    p.add_argument("--crb-block", type=int, default=4, help="samples per CRB block mean (4)")
    p.add_argument("--crb-from", metavar="JSON", default=None,
                   help="reuse the CRBs of an earlier real_instruments (partial) JSON")
    p.add_argument("--summarise", nargs="+", metavar="JSON", default=None,
                   help="do not run: merge earlier real_instruments.json / partial files")
    return p


def _settings(args) -> dict[str, Any]:
    """The run's settings from parsed ``args`` (checked)."""
    seeds = args.seeds if args.seeds is not None else (2 if args.quick else 8)
    minutes = args.minutes if args.minutes is not None else (3.0 if args.quick else 10.0)
    profiles = args.profiles.split(",") if args.profiles else (
        ["reciprocating"] if args.quick else list(PROFILES))
    methods = args.methods.split(",") if args.methods else list(METHODS)
    try:
        scales = [float(s) for s in args.scales.split(",")]
    except ValueError:
        raise ValueError(f"--scales must be numbers, got {args.scales!r}") from None
    for name, vals, known in (("profile", profiles, PROFILES), ("method", methods, METHODS)):
        bad = [v for v in vals if v not in known]
        if bad:
            raise ValueError(f"unknown {name} {bad[0]!r}: use {', '.join(known)}")
    if seeds < 1 or args.workers < 1 or not 0.5 <= minutes <= 120 or not all(
            0 < s <= 4 for s in scales):
        raise ValueError("need --seeds >= 1, --workers >= 1, --minutes in 0.5-120, "
                         "--scales in (0, 4]")
    without = every_term_options(args, scales)
    enc = {"both": [True, False], "yes": [True], "no": [False]}[args.encoder]
    return {"seeds": seeds, "first_seed": args.first_seed, "minutes": minutes,
            "profiles": profiles, "scales": scales, "encoder": enc, "methods": methods,
            "workers": args.workers, "keyframe_s": args.keyframe_s, "crb_block": args.crb_block,
            "bias_instability": bool(args.bias_instability or args.every_term),
            "every_term": bool(args.every_term), "dither_arcsec": float(args.dither_arcsec),
            "without": without,
            "instrument": f"{BASE_CLASS} noise + estimable terms within scale x {SIZES}"
                          + (f" + every term within scale x {EVERY_TERM_SIZES}"
                             if args.every_term else ""),
            "rate_hz": C.RATE_HZ, "latitude_deg": 45.0}


def report(out: C.Output, settings: dict[str, Any], records: list[dict[str, Any]],
           crbs: dict[str, dict[str, Any]], wall_s: float | None = None) -> str:
    """Summarise, check the criteria, write markdown + JSON; return the markdown."""
    rows = summarise(records, crbs)
    checks = criteria(rows)
    md = markdown(rows, checks)
    out.write(settings, md, {"crb": crbs, "summary": rows, "criteria": checks,
                             "paired_vs_kf": paired_vs_kf(rows), "records": records,
                             "wall_s": wall_s})
    return md


def main(argv: Sequence[str] | None = None) -> int:
    """Parse options, run (or merge) the Monte Carlo, write the tables and the JSON."""
    global JUDGED
    args = _parser().parse_args(argv)
    JUDGED = args.judge
    out = C.Output("real_instruments", args.out)
    if args.summarise:
        return _summarise_files(args.summarise, out)
    st = _settings(args)
    print(C.header("real_instruments", st, out.machine), flush=True)
    dur = st["minutes"] * 60.0
    known = _load_crbs(args.crb_from) if args.crb_from else {}
    jobs: list[tuple[str, tuple]] = [("crb", (p, dur, s, st["crb_block"], e))
                                     for e in st["encoder"] for p in st["profiles"]
                                     for s in st["scales"] if crb_key(p, s, e) not in known]
    jobs += [("mc", (p, seed, dur, s, e, tuple(st["methods"]), st["keyframe_s"],
                     st["bias_instability"], st["every_term"], st["dither_arcsec"],
                     tuple(st["without"])))
             for seed in range(st["first_seed"], st["first_seed"] + st["seeds"])
             for p in st["profiles"] for s in st["scales"] for e in st["encoder"]]
    t0 = time.perf_counter()
    partial = out.out_dir / "real_instruments.partial.json"

    def progress(records: list[dict[str, Any]], crbs: dict[str, dict[str, Any]]) -> None:
        from northfinder.graph.io.atomic import write_json

        print(f"  {len(crbs)} CRB, {len(records) // len(st['methods'])} logs of "
              f"{sum(k == 'mc' for k, _ in jobs)}, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
        write_json(partial, {"settings": st, "records": records, "crb": crbs})

    records, crbs = execute(jobs, st["workers"], progress)
    crbs = {**known, **crbs}
    print(report(out, st, records, crbs, time.perf_counter() - t0))
    partial.unlink(missing_ok=True)
    return 0


def _load_crbs(path: str) -> dict[str, dict[str, Any]]:
    """The ``crb`` section of an earlier run's JSON."""
    import json
    from pathlib import Path

    try:
        return dict(json.loads(Path(path).read_text())["crb"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"cannot read the CRBs of {path}: {e}".splitlines()[0]) from None


def _summarise_files(paths: Sequence[str], out: C.Output) -> int:
    """Merge records and CRBs of earlier runs (later files win) and report."""
    import json
    from pathlib import Path

    merged: dict[tuple, dict[str, Any]] = {}
    crbs: dict[str, dict[str, Any]] = {}
    settings: dict[str, Any] = {}
    for pth in paths:
        try:
            d = json.loads(Path(pth).read_text())
            settings.update(d.get("settings", {}))
            crbs.update(d.get("crb", {}))
            for r in d["records"]:
                merged[(r["profile"], r["encoder"], r["scale"], r["seed"], r["method"])] = r
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"cannot read records from {pth}: {e}".splitlines()[0]) from None
    if not merged:
        raise ValueError("no records to summarise")
    settings["summarised_from"] = ",".join(str(p) for p in paths)
    settings["seeds_present"] = len({r["seed"] for r in merged.values()})
    print(report(out, settings, list(merged.values()), crbs))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(C.cli_main(main))
