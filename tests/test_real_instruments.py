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
    for head in ("CRB ext", "Extended terms", "Criteria of issue #12"):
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
