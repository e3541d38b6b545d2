"""Real-instrument Monte Carlo (benchmarks.real_instruments) and the extended model's CRB."""
from __future__ import annotations

import math

import numpy as np
import pytest

from northfinder.benchmarks import common as C
from northfinder.benchmarks import crb as CRB
from northfinder.benchmarks import real_instruments as RI
from northfinder.factors.units import ARCSEC, MS, PPM
from northfinder.graph.model import ModelOptions


@pytest.mark.parametrize("seed", range(6))
def test_instrument_draws_stay_within_the_issue_sizes(seed):
    """Every drawn term is within scale x the issue's size, and the 2x draw is the 1x doubled."""
    sc1, n1 = RI.make_scenario("reciprocating", seed, 5.0, 1.0, True)
    sc2, n2 = RI.make_scenario("reciprocating", seed, 5.0, 2.0, True)
    t1, t2 = RI.true_instrument(sc1), RI.true_instrument(sc2)
    for k in t1:
        assert t2[k] == pytest.approx(2.0 * t1[k], rel=1e-12, abs=1e-18)
    assert math.hypot(t1["mount_tilt_x"], t1["mount_tilt_y"]) <= 90.0 * ARCSEC
    assert max(abs(t1["gyro_xy_z_sensitivity_x"]), abs(t1["gyro_xy_z_sensitivity_y"])) \
        <= 25.0 * ARCSEC
    assert abs(t1["gyro_z_scale_asymmetry"]) <= 30.0 * PPM
    assert abs(sc1.imu.gyro_z_scale) == pytest.approx(40.0 * PPM)
    assert n1.gyro_z_scale_sigma == pytest.approx(40.0 * PPM)
    assert n2.gyro_z_scale_sigma == pytest.approx(80.0 * PPM)
    assert math.hypot(t1["encoder_harmonic_cos1"], t1["encoder_harmonic_sin1"]) <= 10.0 * ARCSEC
    assert 0.0 <= t1["encoder_latency"] <= 1.0 * MS
    assert sc1.heading_rad == sc2.heading_rad
    # the class's terms the model does not estimate are off; the x/y z-sensitivity is on
    G = np.asarray(sc1.sensor.gyro_matrix_error)
    assert np.count_nonzero(G) == 2 and np.count_nonzero(sc1.sensor.accel_matrix_error) == 0


def test_extended_crb_reduces_to_the_basic_one_when_the_terms_are_known():
    """With 1e-12 priors on the five extra terms the extended heading bound equals the basic one
    (the extra Jacobian columns are then pinned); with the estimator's priors it is not below."""
    sc, noise = RI.make_scenario("reciprocating", 0, 60.0, 1.0, True)
    basic = CRB.crb(sc, noise, block=4, n_times=2)
    tiny = ModelOptions(instrument_model="extended", mount_tilt_sigma_rad=1e-12,
                        gyro_z_sensitivity_sigma_rad=1e-12, gyro_z_asymmetry_sigma=1e-12)
    pinned = CRB.crb(sc, noise, block=4, n_times=2, model="extended", opts=tiny)
    ext = CRB.crb(sc, noise, block=4, n_times=2, model="extended")
    assert pinned.names == CRB.CRB_PARAMS_EXTENDED
    assert pinned.get("heading") == pytest.approx(basic.get("heading"), rel=1e-4)
    assert ext.get("heading") >= basic.get("heading") * (1.0 - 1e-6)


def test_extended_crb_leaves_the_horizontal_accel_bias_to_its_prior():
    """Under rotation about one axis the accelerometers see only bias + g x mount tilt: the
    extended bound of the x/y accelerometer bias is its prior (the split rests on priors), while
    the basic model (tilt known) pins it to the white-noise level."""
    sc, noise = RI.make_scenario("reciprocating", 0, 60.0, 1.0, True)
    basic = CRB.crb(sc, noise, block=4, n_times=2)
    ext = CRB.crb(sc, noise, block=4, n_times=2, model="extended")
    prior = noise.accelerometer_bias_sigma
    for a in "xy":
        assert ext.get(f"accel_bias_{a}") == pytest.approx(prior, rel=0.02)
        assert basic.get(f"accel_bias_{a}") < 0.2 * prior
    assert ext.get("accel_bias_z") < 0.2 * prior   # z is not touched by a tilt (first order)


def test_extended_crb_refuses_an_unknown_model():
    """An unknown bound name is a ValueError naming the choices."""
    sc, noise = RI.make_scenario("reciprocating", 0, 5.0, 1.0, True)
    with pytest.raises(ValueError, match="basic, extended"):
        CRB.crb(sc, noise, model="full")


def _row(**kw):
    base = {"config": "c", "method": "fg-ext", "ok": 8, "runs": 8, "chi2_min": 0.95,
            "chi2_max": 1.05, "untrusted": 0, "nees": 1.0, "nees_lo": 0.27, "nees_hi": 2.19,
            "nees_ok": True, "rmse_over_crb": 1.0, "rmse_arcsec": 50.0, "r1_nrms": 1.0,
            "r2_nrms": 1.0, "ba_nrms": [1.0, 1.0, 1.0],
            "err_by_seed": {str(i): 50.0 * (-1) ** i for i in range(8)}}
    base.update(kw)
    return base


@pytest.mark.parametrize("bad, criterion", [
    ({"chi2_max": 1.31}, "chi2/dof"), ({"untrusted": 1}, "no untrusted note"),
    ({"nees_ok": False}, "NEES in 95 % band"), ({"rmse_over_crb": 1.11}, "RMSE <= 1.1 CRB"),
    ({"r2_nrms": 1.6}, "arms nRMS <= 1.5"), ({"ba_nrms": [1.0, 1.6, 1.0]},
                                             "accel bias nRMS <= 1.5")])
def test_criteria_flag_each_miss(bad, criterion):
    """Each acceptance criterion is met on a good row and MISSED when its number is out."""
    good = {c["criterion"]: c["met"] for c in RI.criteria([_row()])}
    assert all(good.values())
    got = {c["criterion"]: c["met"] for c in RI.criteria([_row(**bad)])}
    assert got[criterion] is False
    assert sum(not v for v in got.values()) == 1


def test_criteria_compare_with_every_kf_variant():
    """A KF variant with a lower RMSE on the same logs makes 'below every KF' MISSED."""
    kf = {"config": "c", "method": "kf-aug", "ok": 8, "rmse_arcsec": 40.0,
          "err_by_seed": {str(i): 40.0 for i in range(8)}}
    got = {c["criterion"]: c for c in RI.criteria([_row(), kf])}
    assert not got["RMSE below every KF"]["met"] and "kf-aug" in got["RMSE below every KF"]["value"]


@pytest.mark.slow
def test_small_real_instrument_monte_carlo():
    """2 configurations x 3 seeds of 5-min real-instrument logs: the extended model's chi2/dof
    is within [0.8, 1.3], no result is flagged not to be trusted, each heading error is within
    3.5 sigma and the NEES of the six is below chi2_0.999(6)/6 = 3.7."""
    recs = []
    for prof, enc, scale in (("reciprocating", True, 1.0), ("indexed-4", False, 2.0)):
        for seed in range(3):
            recs += RI.run_task(prof, seed, 300.0, scale, enc, ("fg-ext",))
    assert all(r["ok"] for r in recs), [r["error"] for r in recs]
    z = np.array([r["heading_err_rad"] / r["heading_sigma_rad"] for r in recs])
    chi = [r["chi2_per_dof"] for r in recs]
    assert all(0.8 <= c <= 1.3 for c in chi), chi
    assert not any(r["untrusted"] for r in recs), [r["notes"] for r in recs]
    assert np.all(np.abs(z) < 3.5), z
    assert float(np.mean(z**2)) < 3.7, z


def test_quick_run_writes_the_tables(tmp_path):
    """``--quick``-sized run of one log: markdown with the three tables and JSON records."""
    import json

    rc = RI.main(["--seeds", "1", "--minutes", "0.5", "--profiles", "reciprocating",
                  "--scales", "1", "--encoder", "yes", "--methods", "fg-ext,kf-aug",
                  "--out", str(tmp_path)])
    assert rc == 0
    md = (tmp_path / "real_instruments.md").read_text()
    for head in ("CRB ext", "Extended terms", "Criteria (fg-ext)"):
        assert head in md
    d = json.loads((tmp_path / "real_instruments.json").read_text())
    assert {r["method"] for r in d["records"]} == {"fg-ext", "kf-aug"}
    assert "reciprocating/1x" in d["crb"]
    assert C.cli_main(RI.main, ["--profiles", "spin"]) == 2


def test_crb_without_encoder_adds_table_angle_modes():
    """theta_modes adds the table-angle modes as nuisance parameters: the heading bound can only
    grow, and the modes' own bound is finite (the gyros pin the angle)."""
    sc, noise = RI.make_scenario("reciprocating", 0, 60.0, 1.0, False)
    known = CRB.crb(sc, noise, block=4, n_times=2)
    free = CRB.crb(sc, noise, block=4, n_times=2, theta_modes=3)
    assert free.names[-3:] == ("table_angle_mode_1", "table_angle_mode_2", "table_angle_mode_3")
    assert free.get("heading") >= known.get("heading") * (1.0 - 1e-9)
    assert 0.0 < free.get("table_angle_mode_1") < 1e-3
    f = CRB.theta_mode_frequencies(60.0, 3)
    assert f == pytest.approx([1 / 240, 2 / 240, 3 / 240])
    with pytest.raises(ValueError, match="theta_modes"):
        CRB.crb(sc, noise, theta_modes=-1)


def test_rmse_excess_holds_its_level_and_finds_a_real_excess():
    """An estimator whose RMSE is exactly 1.1 CRB is called significantly above 1.1 in ~2.5 %
    of 20-seed sets (seeded, 4000 sets); one at 1.8 CRB in more than 80 % of them."""
    rng = np.random.default_rng(12)
    n = 20
    for true_ratio, lo, hi in ((1.1, 0.012, 0.040), (1.8, 0.80, 1.0)):
        e = true_ratio * rng.standard_normal((4000, n))
        ratios = np.sqrt(np.mean(e**2, axis=1))
        frac = np.mean([RI.rmse_excess(float(r), n)["significant"] for r in ratios])
        assert lo < frac <= hi, (true_ratio, frac)
    ex = RI.rmse_excess(1.1, n)
    assert ex["band_lo"] < 1.1 < ex["band_hi"] and 0.4 < ex["p"] < 0.6


def test_paired_uses_the_common_seeds_and_signs_the_worse_method():
    """paired() compares only the seeds both methods have; t > 0 when the first is worse."""
    a = {str(i): 1.0 + 0.1 * i for i in range(10)}
    b = {str(i): 2.0 + 0.1 * (i % 3) for i in range(5, 15)}
    ab, ba = RI.paired(a, b), RI.paired(b, a)
    assert ab["n"] == ba["n"] == 5 and ab["a_better"] == 5 and ba["a_better"] == 0
    assert ab["t"] < -ab["t_crit"] and ab["significant"] and ba["t"] == pytest.approx(-ab["t"])
    d = [a[k] ** 2 - b[k] ** 2 for k in map(str, range(5, 10))]
    assert ab["mean_d"] == pytest.approx(np.mean(d))


def test_criteria_tell_a_significant_miss_from_sampling():
    """RMSE/CRB 1.15 over 8 seeds is MISSED (n.s.); 1.8 over 20 is MISSED; a KF lower on
    every seed by a margin makes 'below every KF' a significant miss, one lower on half not."""
    def verdicts(rows):
        return {c["criterion"]: RI._verdict(c) for c in RI.criteria(rows)}

    assert verdicts([_row(rmse_over_crb=1.15)])["RMSE <= 1.1 CRB"] == "MISSED (n.s.)"
    assert verdicts([_row(rmse_over_crb=1.8, ok=20)])["RMSE <= 1.1 CRB"] == "MISSED"
    low = {"config": "c", "method": "kf-comp", "ok": 8, "rmse_arcsec": 40.0,
           "err_by_seed": {str(i): 40.0 + i for i in range(8)}}
    assert verdicts([_row(), low])["RMSE below every KF"] == "MISSED"
    mixed = {**low, "rmse_arcsec": 49.0,
             "err_by_seed": {str(i): (30.0, 61.0)[i % 2] for i in range(8)}}
    assert verdicts([_row(), mixed])["RMSE below every KF"] == "MISSED (n.s.)"


def _record(seed: int, method: str, err_arcsec: float) -> dict:
    """A minimal successful record of real_instruments.run_task (reciprocating/enc/1x)."""
    return {"profile": "reciprocating", "encoder": True, "scale": 1.0, "seed": seed,
            "method": method, "ok": True, "error": None, "bias_instability": False,
            "heading_err_rad": err_arcsec * ARCSEC, "heading_sigma_rad": 70.0 * ARCSEC,
            "chi2_per_dof": 1.0, "untrusted": False, "notes": [], "r1_err_m": 0.0,
            "r2_err_m": 0.0, "r1_z": 0.0, "r2_z": 0.0, "accel_bias_err_mps2": [0.0] * 3,
            "accel_bias_z": [0.0] * 3, "r1_sigma_m": 1e-4, "r2_sigma_m": 1e-4,
            "accel_bias_sigma_mps2": [1e-5] * 3, "runtime_s": 1.0}


def test_summarise_merges_more_than_two_files(tmp_path):
    """--summarise of three runs' JSON: every seed counted once, a later file's record of a
    seed replaces an earlier one, the paired comparison uses all seeds."""
    import json

    files = []
    for i, seeds in enumerate(((0, 1), (2, 3), (3, 4))):
        recs = [_record(s, m, (10.0 * (s + 1) + 100.0 * i) * (1 if m == "fg-ext" else 2))
                for s in seeds for m in ("fg-ext", "kf-aug")]
        files.append(tmp_path / f"run{i}.json")
        files[-1].write_text(json.dumps({"settings": {}, "crb": {"reciprocating/1x": {
            "heading_ext": 70.0 * ARCSEC}}, "records": recs}))
    assert RI.main(["--summarise", *map(str, files), "--out", str(tmp_path / "sum")]) == 0
    d = json.loads((tmp_path / "sum" / "real_instruments.json").read_text())
    assert d["settings"]["seeds_present"] == 5 and len(d["records"]) == 10
    fg = next(r for r in d["summary"] if r["method"] == "fg-ext")
    assert fg["ok"] == 5 and fg["err_by_seed"]["3"] == pytest.approx(240.0)
    pv = [q for q in d["paired_vs_kf"] if q["kf"] == "kf-aug"]
    assert len(pv) == 1 and pv[0]["n"] == 5 and pv[0]["a_better"] == 5
    assert "Sampling tests" in (tmp_path / "sum" / "real_instruments.md").read_text()
