"""One parameter table, one observability rule, one versioned JSON contract (graph.parameters,
graph.verdict, graph.schema) for batch, window, calibrate and KF."""
from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from northfinder.factors import units
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph import parameters as P
from northfinder.graph.schema import estimate_schema, validate_estimate
from northfinder.graph.verdict import Motion, hold_at_prior, judge
from northfinder.sim import ImuErrors
from tests.sim_cases import simulate_case

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------- parameter table
def test_table_indices_are_the_vector_and_slices_cover_it():
    """Names are unique, indices run 0..13, and the group slices tile the vector in order."""
    assert len(set(P.NAMES)) == P.N_PARAMS == 14
    assert [p.index for p in P.PARAMETERS] == list(range(14))
    covered = [i for sl in P.GROUPS.values() for i in range(14)[sl]]
    assert covered == list(range(14))
    for group, sl in P.GROUPS.items():
        assert all(P.PARAMETERS[i].group == group for i in range(14)[sl])
    assert P.CALIBRATED_NAMES == ("r1", "r2", "outer_arm_x", "outer_arm_y", "gyro_z_scale")


def test_display_conversion_uses_the_units_constants():
    """Each display unit converts with a factors.units constant (1 display unit in SI)."""
    consts = {"arcsec": units.ARCSEC, "deg/h": units.DPH, "ug": units.UG, "mm": units.MM,
              "ppm": units.PPM}
    for p in P.PARAMETERS:
        assert p.per_display == consts[p.display_unit]
        assert p.to_display(3 * p.per_display) == pytest.approx(3.0)


def test_unknown_name_says_which_are_known():
    """index() of an unknown name raises KeyError listing the table."""
    with pytest.raises(KeyError, match="gyro_z_scale"):
        P.index("r3")


# ------------------------------------------------------------------------- verdict rule
def _priors():
    sigma = np.full(14, np.nan)
    sigma[P.GYRO_BIAS], sigma[P.ACCEL_BIAS] = 1e-7, 1e-4
    sigma[P.ARMS], sigma[P.GYRO_Z_SCALE] = 0.05, 1e-3
    info = np.zeros((14, 14))
    ok = np.isfinite(sigma)
    info[ok, ok] = 1.0 / sigma[ok] ** 2
    return sigma, info


def test_rule_thresholds_bias_at_prior_and_arms_at_a_quarter():
    """Data sigma 0.9 prior: a bias is observable, an arm is not (needs < 0.25 prior); an arm at
    0.2 prior is; a parameter without data information is held with a reason."""
    sigma, info_prior = _priors()
    data_sigma = sigma.copy()
    data_sigma[P.ATTITUDE] = 1e-4
    data_sigma[P.GYRO_BIAS] = 0.9 * sigma[P.GYRO_BIAS]
    data_sigma[P.ACCEL_BIAS] = 0.9 * sigma[P.ACCEL_BIAS]
    data_sigma[P.index("r1")] = 0.9 * 0.05
    data_sigma[P.index("r2")] = 0.2 * 0.05
    info_data = np.diag(1.0 / data_sigma ** 2)
    info_data[P.index("outer_arm_x"), P.index("outer_arm_x")] = 0.0   # no data at all
    v = judge(info_data, info_prior, np.eye(3), sigma, np.full(14, 1e-4), Motion(True, False))
    assert v.observable["gyro_bias_x"] and v.observable["accel_bias_z"]
    assert not v.observable["r1"] and v.observable["r2"] and v.observable["heading"]
    assert not v.observable["outer_arm_x"]
    assert v.reasons["r1"] == "a constant table rate merges the arms with the accelerometer bias"
    assert v.data_sigma[P.index("outer_arm_x")] > 50 * 0.05    # ~ 100x its prior
    x, C = hold_at_prior(np.ones(14), np.ones((14, 14)), v, np.zeros(14), sigma)
    i = P.index("outer_arm_x")
    assert x[i] == 0.0 and C[i, i] == 0.05 ** 2 and C[i, 0] == 0.0 and x[0] == 1.0


def test_rule_marks_parameters_an_estimator_does_not_carry():
    """estimated=False gives not observable with the reason 'not estimated' and NaN sigma."""
    sigma, info_prior = _priors()
    info_data = np.eye(14) * 1e20
    est = np.ones(14, bool)
    est[P.ARMS] = False
    v = judge(info_data, info_prior, np.eye(3), sigma, np.full(14, 1e-6), Motion(True, True), est)
    assert not any(v.observable[n] for n in P.ARM_NAMES)
    assert v.reasons["r1"].startswith("not estimated") and np.isnan(v.data_sigma[P.index("r1")])
    assert v.observable["gyro_z_scale"] and v.observable["heading"]


# ------------------------------------------------------------------------- JSON contract
def test_schema_file_is_the_generated_schema():
    """docs/schema/estimate.schema.json is exactly what graph.schema.estimate_schema() gives."""
    on_disk = json.loads((ROOT / "docs" / "schema" / "estimate.schema.json").read_text())
    assert on_disk == estimate_schema()


@cache
def _log():
    return simulate_case("reciprocate", 120.0, ImuErrors.preset("navgrade", seed=4), seed=4)[1]


def _check(d):
    validate_estimate(json.loads(json.dumps(d)))
    assert d["schema_version"] == "2.1" and d["covariance"]["names"] == list(P.NAMES)
    C = np.array(d["covariance"]["matrix"])
    assert np.allclose(np.sqrt(np.diag(C))[P.ARMS][:2], [d["r1_sigma_m"], d["r2_sigma_m"]])
    assert set(d["at_prior"]) == {k for k, v in d["observable"].items() if not v}


def test_batch_json_validates():
    """fg-batch's JSON validates, its covariance diagonal holds its sigmas."""
    from northfinder.graph.batch import smooth_batch

    _check(smooth_batch(_log(), NAVGRADE).to_json_dict())


def test_window_json_validates():
    """fg-window's JSON validates (with its series)."""
    from northfinder.graph.window import smooth_window

    r = smooth_window(_log(), NAVGRADE, window_s=30.0)
    d = r.estimate.to_json_dict()
    _check(d)
    assert d["series"]["t_s"] == r.series["t_s"].tolist() and len(d["series"]["t_s"]) > 3


def test_calibrate_json_validates():
    """The calibration run's Estimate validates and its arm block is the file's covariance."""
    from northfinder.graph.calibration import calibrate

    cal, est = calibrate(_log(), NAVGRADE)
    _check(est.to_json_dict())
    assert np.allclose(cal.covariance, est.arms_cov)


@pytest.mark.parametrize("augment", [False, True])
def test_kf_json_validates(augment):
    """The KF's JSON validates, carries a series, and reports arms as observable only when
    carried as states."""
    from northfinder.graph.kf import run_kf

    d = run_kf(_log(), NAVGRADE, augment=augment).to_json_dict()
    _check(d)
    assert len(d["series"]["t_s"]) > 10
    assert d["observable"]["gyro_z_scale"] is False
    if not augment:
        assert d["at_prior"]["r1"].startswith("not estimated") and d["r1_sigma_m"] == 0.0


def test_broken_json_is_rejected_in_one_line():
    """A missing key or a wrong covariance name fails with one line naming the place."""
    from northfinder.graph.batch import smooth_batch

    d = smooth_batch(_log(), NAVGRADE).to_json_dict()
    bad = dict(d)
    del bad["heading_sigma_deg"]
    with pytest.raises(ValueError, match="heading_sigma_deg") as e:
        validate_estimate(bad)
    assert "\n" not in str(e.value)
    bad = json.loads(json.dumps(d))
    bad["covariance"]["names"][0] = "yaw"
    with pytest.raises(ValueError, match="covariance/names"):
        validate_estimate(bad)


# ------------------------------------------------------------------------- one rule, one answer
@cache
def _constant_rate_log():
    """120 s at a constant 30 deg/s, the spin-up cut off (it alone would reveal the arms)."""
    from northfinder.factors.units import DEG
    from northfinder.graph.io.validate import check_log
    from northfinder.sim import Scenario, simulate
    from northfinder.sim.profiles import constant_rate

    sc = Scenario.with_arms(40 * DEG, 100.0, 123 * DEG, 0.2 * DEG, 0.4 * DEG,
                            constant_rate(30 * DEG, 125.0, ramp_s=2.0),
                            ImuErrors.preset("navgrade", seed=5),
                            r1_m=0.025, r2_m=0.035, outer_arm_m=(0.012, -0.006), seed=5)
    return check_log(simulate(sc).slice_time(5.0, 125.0))[0]


@pytest.mark.parametrize("which", ["reciprocate", "constant"])
def test_window_and_batch_reach_the_same_verdict(which):
    """On the same log the window's verdict (exact data information from its posterior) equals
    the batch's (Schur complement of the data), reasons included."""
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.window import smooth_window

    log = _log() if which == "reciprocate" else _constant_rate_log()
    b = smooth_batch(log, NAVGRADE)
    w = smooth_window(log, NAVGRADE, window_s=30.0).estimate
    assert w.observable == b.observable
    assert w.at_prior == b.at_prior
    if which == "constant":
        assert not b.observable["r1"]
        assert b.at_prior["r1"] == "a constant table rate merges the arms with the accelerometer bias"


def test_kf_verdict_gives_the_constant_rate_reason_for_its_arm_states():
    """The augmented KF on a constant-rate log holds its arm states at the prior, for the same
    reason in words as the factor graph."""
    from northfinder.graph.kf import run_kf

    e = run_kf(_constant_rate_log(), NAVGRADE, augment=True)
    for n in P.ARM_NAMES:
        assert not e.observable[n]
        assert e.at_prior[n] == "a constant table rate merges the arms with the accelerometer bias"
    assert np.allclose(e.arms, 0.0) and np.allclose(e.arms_sigma, 0.05)   # prior mean, sigma
