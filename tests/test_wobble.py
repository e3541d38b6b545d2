"""A co-rotating rotor wobble is a mount tilt (factors.mount.wobble_equivalent): the same data to
second order, so the extended model's mount tilt absorbs it and nothing else moves."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.mount import wobble_equivalent
from northfinder.factors.units import ARCSEC, DEG
from northfinder.graph.parameters import NAMES as P_NAMES

EPS, PHI = 90.0 * ARCSEC, 30.0 * DEG


def _pair(profile: str, duration_s: float):
    """Noise-free logs: wobble only, the equivalent mount tilt only, neither."""
    from northfinder.sim import simulate
    from northfinder.sim.installation import Installation
    from tests.sim_cases import scenario

    sc = scenario(profile, duration_s)
    tilt, _ = wobble_equivalent(EPS, PHI)
    return (sc, simulate(replace(sc, wobble_rad=EPS, wobble_phase_rad=PHI)),
            simulate(replace(sc, installation=Installation(mount_tilt_rad=tuple(tilt)))),
            simulate(sc))


@pytest.mark.parametrize("profile", ["reciprocate", "oscillate"])
def test_wobble_and_equivalent_tilt_give_the_same_data(profile):
    """x/y gyros and accelerometers of a 90" wobble and of its equivalent tilt agree to 1e-5 of
    what the wobble does; the z gyros differ by exactly the predicted 2nd-harmonic z rotation
    d/dt [eps^2 sin(2 (theta + phi)) / 4] (fitted ratio 1 +- 1e-3), the encoder not at all."""
    sc, wob, tilt, none = _pair(profile, 60.0)
    effect_g = np.abs(wob.omega_ib_b[:, :2] - none.omega_ib_b[:, :2]).max()
    effect_f = np.abs(wob.f_ib_b - none.f_ib_b).max()
    assert effect_g > 1e-4 and effect_f > 1e-3          # the wobble does something
    assert np.abs(wob.omega_ib_b[:, :2] - tilt.omega_ib_b[:, :2]).max() < 1e-5 * effect_g
    assert np.abs(wob.f_ib_b - tilt.f_ib_b).max() < 1e-5 * effect_f
    assert np.array_equal(wob.theta_encoder, tilt.theta_encoder)
    dt = 1.0 / sc.rate_hz
    theta = sc.profile.evaluate(np.concatenate([[wob.t[0] - dt], wob.t]))[0]
    pred = np.diff(EPS ** 2 / 4.0 * np.sin(2.0 * (theta + PHI))) / dt
    dz = wob.omega_ib_b[:, 2] - tilt.omega_ib_b[:, 2]
    k = float(dz @ pred / (pred @ pred))
    assert k == pytest.approx(1.0, abs=1e-3)
    assert np.std(dz - k * pred) < 1e-3 * np.std(dz)


def test_wobble_equivalent_harmonic_is_the_encoder_convention():
    """The 2nd harmonic [c2, s2] of wobble_equivalent reproduces delta(theta) = eps^2
    sin(2 (theta + phi)) / 4 as the encoder factor's -(c2 cos 2th + s2 sin 2th)."""
    tilt, (c2, s2) = wobble_equivalent(EPS, PHI)
    th = np.linspace(-4.0, 4.0, 101)
    assert np.allclose(-(c2 * np.cos(2 * th) + s2 * np.sin(2 * th)),
                       EPS ** 2 / 4.0 * np.sin(2.0 * (th + PHI)), atol=1e-20)
    assert np.allclose(tilt, [EPS * np.cos(PHI), EPS * np.sin(PHI)])


def test_extended_model_absorbs_a_wobble_in_the_mount_tilt():
    """300 s navgrade reciprocating log with a 90" rotor wobble and no mount tilt: heading within
    3 sigma, chi2/dof in [0.9, 1.1]; against the same noise with the equivalent mount tilt
    instead, every parameter within 0.01 sigma (the encoder 2nd harmonic moved by the predicted
    eps^2 / 4 terms); against no wobble, the 14 parameters within 0.2 sigma and the mount tilt
    moved by the equivalent tilt within 0.02 sigma (over 3 sigma from zero); the JSON and the
    notes say the tilt includes the wobble; the basic model misfits (chi2/dof > 1.3)."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.model import ModelOptions
    from northfinder.graph.parameters import INSTRUMENT_NAMES
    from northfinder.graph.results import heading_error
    from northfinder.graph.verdict import MOUNT_TILT_INCLUDES
    from northfinder.sim import ImuErrors, simulate
    from northfinder.sim.installation import Installation
    from tests.sim_cases import scenario

    sc0 = scenario("reciprocate", 300.0, ImuErrors.preset("navgrade", seed=1), seed=1)
    sc = replace(sc0, wobble_rad=EPS, wobble_phase_rad=PHI)
    tilt, (c2, s2) = wobble_equivalent(EPS, PHI)
    sc_t = replace(sc0, installation=Installation(mount_tilt_rad=tuple(tilt)))
    opts = ModelOptions(instrument_model="extended")
    log = simulate(sc)
    est, ref, eqv = (smooth_batch(x, NAVGRADE, opts, lat_rad=sc.latitude_rad)
                     for x in (log, simulate(sc0), simulate(sc_t)))
    assert abs(heading_error(est.heading, sc.heading_rad)) < 3.0 * est.heading_sigma
    assert 0.9 < est.extra["chi2_per_dof"] < 1.1
    inst, inst0, inst_t = (e.extra["instrument"] for e in (est, ref, eqv))
    assert np.abs((est.values - eqv.values) / est.sigmas).max() < 0.01
    expected = {"encoder_harmonic_cos2": c2, "encoder_harmonic_sin2": s2}
    for name in INSTRUMENT_NAMES:
        d = inst[name]["value"] - inst_t[name]["value"] - expected.get(name, 0.0)
        assert abs(d) < 0.01 * inst[name]["sigma"], (name, d / inst[name]["sigma"])
    moved = (est.values - ref.values) / est.sigmas
    assert np.abs(moved).max() < 0.2, dict(zip(P_NAMES, moved.round(3), strict=True))
    for i, name in enumerate(("mount_tilt_x", "mount_tilt_y")):
        item = inst[name]
        assert abs(item["value"] - inst0[name]["value"] - tilt[i]) < 0.02 * item["sigma"]
        assert abs(item["value"]) > 3.0 * item["sigma"]
        assert item["includes"] == MOUNT_TILT_INCLUDES
    assert any("rotor wobble" in n for n in est.notes)
    basic = smooth_batch(log, NAVGRADE, ModelOptions(instrument_model="basic"),
                         lat_rad=sc.latitude_rad)
    assert basic.extra["chi2_per_dof"] > 1.3
