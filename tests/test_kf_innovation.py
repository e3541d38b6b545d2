"""The KF's innovation (NIS) consistency check (graph/kf/innovation.py): its chi-square bands,
its behaviour on chi-square samples, on model-matched logs (numpy and compiled recursions), on a
noise model that is too small, on a tilting base and on biases that warm up."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.units import DPH, UG
from northfinder.graph.cli.simulate import DEFAULTS, build_scenario
from northfinder.graph.kf import filter as F
from northfinder.graph.kf import run_kf
from northfinder.graph.kf.innovation import (
    MAX_BLOCKS,
    MAX_WINDOWS,
    NisSums,
    chi2_quantile,
    mean_band,
    nis_check,
    nis_notes,
)
from northfinder.sim.simulator import simulate

#: the tilt of the moving-base scenario [arcsec/h] (x, y)
TILT_ARCSEC_PER_H = (480.0, 180.0)


def _log(profile: str, duration_s: float, *, seed: int, tilt=(0.0, 0.0), bias_instability=False,
         rate_hz: float = 100.0):
    """A nav-fog log at 34.25 deg latitude (the preset's bias instability off unless asked:
    the log's noise model then describes its sensors)."""
    inst = {"preset": "nav-fog", "base_tilt_rate_arcsec_per_h": list(tilt)}
    if not bias_instability:
        inst.update(gyro_bias_instability_dph=0.0, accel_bias_instability_ug=0.0)
    s = dict(DEFAULTS, profile=profile, duration=duration_s, rate=rate_hz, lat=34.25, seed=seed,
             instrument=inst)
    return simulate(build_scenario(s))


def _kf(log, augment: bool, noise: ImuNoise | None = None):
    return run_kf(log, noise or ImuNoise.from_dict(log.site["imu"]), augment=augment)


def _z(est, log) -> float:
    """Heading error / sigma."""
    err = math.remainder(est.heading - math.radians(log.truth["heading_deg"]), 2 * math.pi)
    return err / est.sigmas[0]


def _nis_noted(est) -> bool:
    return any("innovations do not fit" in n for n in est.notes)


# --------------------------------------------------------------------------------- the bands
@pytest.mark.parametrize("k", [300, 3000, 54000])
def test_chi2_quantile_matches_scipy(k):
    """The Wilson-Hilferty quantile equals scipy's chi2.ppf to 2e-4 relative at the dofs and
    levels the check uses (two-sided 95 %, Bonferroni over 30 windows; 1.4e-4 measured at 300
    dof)."""
    from scipy.stats import chi2

    for p in (0.025, 0.975, 0.025 / MAX_WINDOWS, 1 - 0.025 / MAX_WINDOWS):
        assert chi2_quantile(p, k) == pytest.approx(chi2.ppf(p, k), rel=2e-4)


def test_bands_hold_their_level_on_chi2_samples():
    """Over 400 seeded sets of 18 000 iid chi2(3) values (30 windows of 60 s), the whole-log mean
    leaves its 95 % band in 5 +- 3.3 % of the sets (3 binomial sigmas), some window leaves the
    Bonferroni band in at most 8.3 %, and the one-sided note fires in at most 6 %."""
    out = win = noted = 0
    for seed in range(400):
        c = nis_check(NisSums.of(np.random.default_rng(seed).chisquare(3, 18000)), 1800.0)
        assert len(c.window_mean) == MAX_WINDOWS and c.window_s == pytest.approx(60.0)
        out += not c.in_band
        win += c.windows_out > 0
        noted += bool(nis_notes(c))
    assert 0.017 < out / 400 < 0.083 and win / 400 < 0.083 and noted / 400 < 0.06


def test_check_on_a_drift_a_small_and_a_pessimistic_model():
    """chi2(3) samples scaled by 1.3 in their first tenth (a warm-up) are too large in their
    early windows and noted; scaled by 1.1 overall (noise too small) the mean is above its band
    and noted; scaled by 0.9 (a pessimistic model) out of band but not noted."""
    x = np.random.default_rng(1).chisquare(3, 18000)
    warm = x.copy()
    warm[:1800] *= 1.3
    w = nis_check(NisSums.of(warm), 1800.0)
    assert w.windows_above >= 2 and w.too_large
    above = np.array(w.window_mean) > w.window_band[1]
    assert not above[3:].any()
    assert "not to be trusted" in nis_notes(w)[0] and "windows of 60 s above" in nis_notes(w)[0]
    big = nis_check(NisSums.of(1.1 * x), 1800.0)
    assert big.mean > big.band[1] and big.too_large and len(nis_notes(big)) == 1
    small = nis_check(NisSums.of(0.9 * x), 1800.0)
    assert not small.in_band and not small.too_large and nis_notes(small) == []


def test_block_sums_keep_every_update_in_bounded_memory():
    """Fed in uneven chunks, the block sums hold every update exactly once (total and per-block
    counts), merge to at most MAX_BLOCKS blocks, and their windows' means equal those of the raw
    values over the same updates."""
    x = np.random.default_rng(3).chisquare(3, 3 * MAX_BLOCKS + 77)
    s = NisSums()
    for a, b in zip([0, 5, 600, 601, 9000], [5, 600, 601, 9000, len(x)], strict=True):
        s.add(x[a:b])
    sums, counts = s.blocks()
    assert s.updates == len(x) == counts.sum() and len(sums) <= MAX_BLOCKS + 1
    assert s.block == 4 and np.all(counts[:-1] == s.block) and 0 < counts[-1] < 2 * s.block
    assert sums.sum() == pytest.approx(x.sum(), rel=1e-12)
    edges = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    assert np.allclose(sums, [x[a:b].sum() for a, b in zip(edges[:-1], edges[1:], strict=True)],
                       rtol=1e-12)
    c = nis_check(s, 0.1 * len(x))
    w_edges = np.concatenate([[0], np.round(np.array(c.window_t_s) / 0.1).astype(int)])
    raw = [x[a:b].mean() for a, b in zip(w_edges[:-1], w_edges[1:], strict=True)]
    assert np.allclose(c.window_mean, raw, rtol=1e-12) and c.mean == pytest.approx(x.mean())


def test_band_of_a_short_log_has_one_window():
    """A log shorter than a window gets one window whose band is the whole log's."""
    x = np.full(150, 3.0)
    c = nis_check(NisSums.of(x), 15.0)
    assert len(c.window_mean) == 1 and c.window_band == pytest.approx(c.band)
    assert c.band == pytest.approx(mean_band(3, 150))


# ------------------------------------------------------------------------------ on the filter
@pytest.fixture(scope="module")
def matched():
    """A 5-min reciprocating nav-fog log whose noise model describes its sensors."""
    return _log("reciprocate", 300.0, seed=11)


def test_nis_is_consistent_on_a_model_matched_log(matched):
    """With the log's own noise model the augmented KF's mean NIS lies within 5 % below 3 (the
    zero-velocity floor R keeps it 1-3 % low) and no window lies above its band: no note; the
    JSON holds the check."""
    est = _kf(matched, augment=True)
    n = est.extra["nis"]
    assert n["dof"] == 3 and n["updates"] == 3000
    assert 0.95 * 3 < n["mean"] < n["band"][1], n
    assert n["windows_above"] == 0 and not n["too_large"] and not _nis_noted(est)
    d = est.to_json_dict()
    assert d["nis"]["mean"] == n["mean"] and d["nis"]["window_band"] == n["window_band"]


def test_a_noise_model_too_small_is_noted(matched):
    """The same log with the accelerometer noise density given 30 % too small: the innovations
    are ~1.7x their predicted variance, the mean NIS is above its band and the note says the
    estimate is not to be trusted."""
    noise = ImuNoise.from_dict(matched.site["imu"])
    small = dataclasses.replace(noise, accelerometer_noise_density=0.7
                                * noise.accelerometer_noise_density)
    est = _kf(matched, augment=True, noise=small)
    n = est.extra["nis"]
    assert n["mean"] > 1.5 * 3 and n["too_large"] and _nis_noted(est)


def test_arms_ignored_under_rotation_is_noted(matched):
    """Ignoring 3 cm arms on a reciprocating table leaves their w^2 r term in the velocity
    innovations: NIS far above its band, noted."""
    est = _kf(matched, augment=False)
    assert est.extra["nis"]["mean"] > 10 * 3 and _nis_noted(est)


def test_quantised_increments_beyond_the_noise_model_are_noted():
    """A dithered ring-laser gyro at rest whose 1" angle and 50 um/s velocity quanta are not in
    its noise model (the real recordings' case): the quantisation adds ~50 % to the velocity
    innovations' variance, the mean NIS lies above its band and the estimate is noted as not to
    be trusted."""
    log = simulate(build_scenario(dict(DEFAULTS, profile="dwell", duration=300.0, rate=100.0,
                                       lat=34.2, heading=90.6, instrument="rlg-dithered",
                                       seed=4)))
    est = _kf(log, augment=False)
    n = est.extra["nis"]
    assert n["mean"] > 1.3 * 3 and n["too_large"] and _nis_noted(est), n


def test_nis_is_the_same_compiled_or_not(matched, monkeypatch):
    """The compiled recursion (forced) gives the numpy recursion's NIS check to 1e-7."""
    ref = _kf(matched, augment=True)
    monkeypatch.setattr(F, "COMPILED_MIN_INTERVALS", 0)
    est = _kf(matched, augment=True)
    np.testing.assert_allclose(est.extra["nis"]["window_mean"], ref.extra["nis"]["window_mean"],
                               rtol=1e-7, atol=0.0)
    assert est.notes == ref.notes


# ------------------------------------------------------------------------------- moving base
@pytest.mark.slow
@pytest.mark.parametrize("profile,augment", [("dwell", False), ("reciprocate", True)],
                         ids=["rest", "reciprocate-augment"])
def test_a_tilting_base_is_attitude_to_the_kf(profile, augment):
    """1 800 s nav-fog logs at 100 Hz (18 000 KF intervals: the compiled recursion) on a base
    tilting 480"/h and 180"/h: the strapdown filter integrates the gyros, so the tilt moves the
    heading by < 0.1 sigma against the same log on a fixed base; the heading is within 3 sigma
    and, with the log's own noise model, no window's NIS is above its band. With the preset's
    bias instability (absent from the log's noise model) the heading is within 3 sigma or the
    NIS note fires."""
    for bi in (False, True):
        fixed = _kf(_log(profile, 1800.0, seed=1, bias_instability=bi), augment)
        log = _log(profile, 1800.0, seed=1, tilt=TILT_ARCSEC_PER_H, bias_instability=bi)
        est = _kf(log, augment)
        assert abs(est.heading - fixed.heading) < 0.1 * est.sigmas[0]
        assert abs(_z(est, log)) < 3.0 or _nis_noted(est)
        if not bi:
            assert abs(_z(est, log)) < 3.0
            assert not est.extra["nis"]["too_large"] and not _nis_noted(est), est.extra["nis"]


# ------------------------------------------------------------------------------ bias warm-up
def _warm(log, gyro_dph: float, accel_ug: float, tau_s: float):
    """The log with an exponential warm-up ``b_w exp(-t / tau)`` added to the x, y, z gyro and
    accelerometer readings (weights 1, -0.7, 0.5), a transient the filter's constant-plus-
    random-walk biases do not describe."""
    e = np.exp(-log.t / tau_s)[:, None] * np.array([1.0, -0.7, 0.5])
    return dataclasses.replace(log, omega_ib_b=log.omega_ib_b + e * gyro_dph * DPH,
                               f_ib_b=log.f_ib_b + e * accel_ug * UG)


@pytest.mark.slow
@pytest.mark.parametrize("profile,augment", [("dwell", False), ("reciprocate", True)],
                         ids=["rest", "reciprocate-augment"])
def test_a_bias_warm_up_gives_a_consistent_kf_or_the_note(profile, augment):
    """1 800 s nav-fog logs (own noise model) with an exponential bias warm-up: a small one
    (0.005 deg/h, 10 ug, tau 300 s: the size of the bias prior) leaves the heading within 3
    sigma and the NIS in band; a large one (0.05 deg/h, 200 ug, tau 600 s) is noted: the
    filter, confident in its bias once the first minutes have pinned it, sees the bias still
    moving in the windows after them (at rest it moves the heading by ~3 sigma); every case is
    within 3 sigma or noted."""
    log = _log(profile, 1800.0, seed=2)
    for g_dph, a_ug, tau_s, big in ((0.005, 10.0, 300.0, False), (0.05, 200.0, 600.0, True)):
        warm = _warm(log, g_dph, a_ug, tau_s)
        est = _kf(warm, augment)
        n = est.extra["nis"]
        assert abs(_z(est, warm)) < 3.0 or _nis_noted(est)
        if big:
            assert n["too_large"] and _nis_noted(est) and n["windows_above"] >= 3, n
        else:
            assert abs(_z(est, warm)) < 3.0 and not n["too_large"] and not _nis_noted(est)
