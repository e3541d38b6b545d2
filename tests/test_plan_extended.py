"""``plan --extended-model``: the Fisher table of the extended instrument model per profile, its
words from the one verdict rule, and agreement with the batch's verdict on a simulated log."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.units import DEG
from northfinder.graph.cli.main import main
from northfinder.graph.model import ModelOptions

EXT = ModelOptions(instrument_model="extended")


def _scenario(profile: str, duration_s: float, *, encoder: bool = True, seed: int = 0):
    """A nav-fog-installed scenario of the CLI's defaults; ``constant``: 30 deg/s, no ramp."""
    from northfinder.graph.cli.simulate import DEFAULTS, build_scenario
    from northfinder.sim.instruments import with_instrument
    from northfinder.sim.profiles import custom_table

    s = dict(DEFAULTS, profile="dwell" if profile == "constant" else profile,
             duration=duration_s, seed=seed)
    s["_duration_given"] = True
    sc = with_instrument(build_scenario(s), "nav-fog-installed")
    if profile == "constant":
        t = np.linspace(0.0, duration_s, int(duration_s) + 1)
        sc = replace(sc, profile=custom_table(t, 30 * DEG * t))
    return sc if encoder else replace(sc, encoder=None)


def _flags(plan_or_est) -> dict[str, bool]:
    est = getattr(plan_or_est, "estimate", plan_or_est)
    out = dict(est.observable)
    out.update({n: e["observable"] for n, e in est.extra["instrument"].items()})
    return out


@pytest.mark.parametrize(("profile", "encoder"), [("reciprocate", True), ("indexed", False),
                                                  ("oscillate", True)])
def test_plan_table_agrees_with_the_batch_verdict(profile, encoder):
    """Plan of a 300 s nav-fog-installed run and the batch on a noisy simulated log of it: the
    same 24 observable flags and the same reasons; the plan's sigmas within 10 % of the batch's
    for every observable term."""
    from northfinder.graph.analysis.plan import plan_experiment
    from northfinder.graph.batch import smooth_batch
    from northfinder.sim import simulate
    from northfinder.sim.instruments import instrument_from_spec

    sc = _scenario(profile, 300.0, encoder=encoder)
    plan = plan_experiment(sc, opts=EXT)
    est = smooth_batch(simulate(sc), instrument_from_spec("nav-fog-installed").noise, EXT,
                       lat_rad=sc.latitude_rad)
    assert _flags(plan) == _flags(est)
    assert plan.reasons == {**est.at_prior, **{n: e["at_prior"] for n, e in
                                                est.extra["instrument"].items()
                                                if "at_prior" in e}}
    inst = est.extra["instrument"]
    sig = {**dict(zip(est.observable, est.sigmas, strict=True)),
           **{n: e["sigma"] for n, e in inst.items()}}
    for name, ok in _flags(est).items():
        if ok:
            assert plan.sigmas[name] == pytest.approx(sig[name], rel=0.10), name


def test_plan_words_per_profile():
    """The table's reasons are the verdict's words: a constant rate merges the x-gyro
    z-sensitivity with the x-gyro bias and the encoder latency with the base heading (heading at
    the latency prior); reciprocating with an encoder separates every instrument term; without
    an encoder the encoder terms rest on their priors."""
    from northfinder.graph.analysis.plan import plan_experiment
    from northfinder.graph.verdict import CONSTANT_RATE_MERGES

    const = plan_experiment(_scenario("constant", 120.0), opts=EXT)
    assert const.reasons["gyro_xy_z_sensitivity_x"] == CONSTANT_RATE_MERGES[
        "gyro_xy_z_sensitivity_x"]
    assert "x-gyro z-sensitivity with the x-gyro bias" in const.reasons["gyro_xy_z_sensitivity_x"]
    assert "base heading" in const.reasons["encoder_latency"]
    assert not const.observable["heading"] and "latency" in const.reasons["heading"]
    recip = plan_experiment(_scenario("reciprocate", 120.0), opts=EXT)
    assert all(recip.observable[n] for n in recip.instrument)
    free = plan_experiment(_scenario("reciprocate", 120.0, encoder=False), opts=EXT)
    for n in ("encoder_harmonic_cos1", "encoder_latency"):
        assert not free.observable[n] and free.reasons[n].startswith("no encoder")


def test_cli_plan_extended_model(tmp_path, capsys):
    """``plan --extended-model --compare``: the ten terms are rows of the table, the reasons are
    printed, the JSON carries them (schema-valid) and the basic plan has none."""
    from northfinder.graph import parameters as P
    from northfinder.graph.schema import validate

    out = tmp_path / "p.json"
    assert main(["plan", "--extended-model", "--instrument", "nav-fog-installed", "--duration",
                 "60", "--compare", "reciprocate", "continuous", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for p in P.INSTRUMENT_PARAMETERS:
        assert any(line.startswith(p.label) for line in text.splitlines()), p.label
    assert "at prior [continuous" in text and "extended instrument model" in text
    d = json.loads(out.read_text())
    validate("plan", d)
    assert all(x["instrument_model"] == "extended" and set(x["instrument"]) ==
               set(P.INSTRUMENT_NAMES) for x in d)
    basic = tmp_path / "b.json"
    assert main(["plan", "--duration", "60", "--model", "basic", "--json", str(basic), "--quiet"]) == 0
    assert "instrument" not in json.loads(basic.read_text())


def test_latency_regressor_is_the_gyro_table_rate():
    """graph.model.table_rate_at on a noise-free reciprocating log: the true table rate at the
    keyframe stamps within 1e-4 rad/s (earth rate, bias, scale; the raw encoder differences
    carry ~3e-4 rad/s of reading noise on a 1" encoder at 100 Hz)."""
    from northfinder.factors.preintegration import keyframe_indices, smoothed_angular_acceleration
    from northfinder.graph.model import table_rate_at
    from northfinder.sim import simulate
    from tests.sim_cases import scenario

    sc = scenario("reciprocate", 60.0)
    log = simulate(sc)
    kf = keyframe_indices(log.t, 1.0)
    alpha = smoothed_angular_acceleration(log.t, log.omega_ib_b, log.interval_mean, 10.0, 1e-6)
    w_true = sc.profile.evaluate(log.t[kf])[1]
    assert np.abs(w_true).max() > 0.5
    assert np.abs(table_rate_at(log, kf, alpha) - w_true).max() < 1e-4


def test_constant_rate_batch_does_not_claim_the_latency():
    """Noisy 300 s constant-rate nav-fog-installed log with an encoder, extended model: the
    latency rests on its prior with the constant-rate reason and the heading sigma carries it
    (>= 0.8 x latency prior x rate = 430"; with the encoder's raw differences as the latency's
    regressor the batch claimed 0.43 ms and 111", 1.0 sigma off), as the plan says."""
    from northfinder.factors.units import ARCSEC
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.verdict import CONSTANT_RATE_MERGES
    from northfinder.sim import simulate
    from northfinder.sim.instruments import instrument_from_spec

    sc = _scenario("constant", 300.0)
    est = smooth_batch(simulate(sc), instrument_from_spec("nav-fog-installed").noise, EXT,
                       lat_rad=sc.latitude_rad)
    lat = est.extra["instrument"]["encoder_latency"]
    assert not lat["observable"] and lat["at_prior"] == CONSTANT_RATE_MERGES["encoder_latency"]
    floor = 0.8 * EXT.encoder_latency_sigma_s * 30 * DEG
    assert est.heading_sigma > floor, est.heading_sigma / ARCSEC
    assert not est.observable["heading"]
