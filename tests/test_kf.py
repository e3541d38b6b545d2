"""KF baseline (graph.kf, ``northfinder kf``): mechanisation, coarse alignment, filter, arms."""
from __future__ import annotations

import hashlib
import json
import math
from functools import cache

import numpy as np
import pytest

from northfinder.factors.attitude import euler_from_C
from northfinder.factors.earth import g_n, omega_ie_n
from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import NAVGRADE, TACTICAL
from northfinder.factors.so3 import quat_exp, quat_mul, quat_prefix_product, quat_to_matrix
from northfinder.factors.units import DEG
from northfinder.graph.coarse import increments_alignment, integrated_gravity_n0
from northfinder.graph.kf import KfConfig
from northfinder.graph.kf import run_kf as _run_kf
from northfinder.graph.kf.arms import ArmSpec, parse_arms, parse_arms_mm
from northfinder.graph.kf.mechanisation import body_increments
from northfinder.graph.parameters import NAMES as OBSERVABLE_NAMES
from northfinder.graph.schema import validate_estimate
from northfinder.sim.imu_model import ImuErrors
from northfinder.sim.profiles import constant_rate, dwell, indexed, oscillate, reciprocate
from northfinder.sim.scenario import Scenario
from northfinder.sim.simulator import simulate
from tests.kf_view import run_kf_view

LAT_DEG = 45.0


def run_kf(*a, **k):
    """The KF's Estimate seen through its JSON keys."""
    return run_kf_view(_run_kf, *a, **k)


#: one turn each way every 30 s (15 s legs with 2 s ramps)
FAST_RATE = 2.0 * math.pi / 13.0


def _scenario(imu: str = "navgrade", heading_deg: float = 40.0, duration_s: float = 120.0,
              arms: tuple[float, float] = (0.0, 0.0), outer: tuple[float, float] = (0.0, 0.0),
              seed: int = 1, profile=None, encoder: bool = True) -> Scenario:
    prof = profile or reciprocate(FAST_RATE, 1.0, duration_s)
    kw = {} if encoder else {"encoder": None}
    return Scenario.with_arms(LAT_DEG * DEG, 80.0, heading_deg * DEG, 0.3 * DEG, -0.2 * DEG,
                              prof, ImuErrors.preset(imu, seed), r1_m=arms[0], r2_m=arms[1],
                              outer_arm_m=outer, seed=seed, **kw)


@cache
def _log(imu: str = "navgrade", heading_deg: float = 40.0, duration_s: float = 120.0,
         arms: tuple[float, float] = (0.0, 0.0), outer: tuple[float, float] = (0.0, 0.0),
         seed: int = 1, encoder: bool = True) -> ImuLog:
    return simulate(_scenario(imu, heading_deg, duration_s, arms, outer, seed, encoder=encoder))


def _herr_deg(res, truth) -> float:
    return (res.heading_deg - truth["heading_deg"] + 180.0) % 360.0 - 180.0


# ------------------------------------------------------------------------- mechanisation
def test_quat_prefix_product_matches_sequential_products():
    """The Hillis-Steele scan (plain and renormalised) equals the sequential product of 1000
    random rotations."""
    rng = np.random.default_rng(3)
    q = quat_exp(rng.normal(0, 0.3, (1000, 3)))
    seq = np.empty_like(q)
    acc = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(len(q)):
        acc = quat_mul(acc, q[k])
        seq[k] = acc
    for renormalise in (False, True):
        got = quat_to_matrix(quat_prefix_product(q, renormalise=renormalise))
        assert np.max(np.abs(got - quat_to_matrix(seq))) < 1e-12


def test_body_increments_integrate_a_constant_rotation_exactly():
    """Constant-rate rotation about z: the body rotation is Rz(w t) and the rotated f integrates
    to the analytic sculling-free value (rotation compensation is exact to 1e-9)."""
    rate, w = 200.0, 0.5
    t = np.arange(0, 2001) / rate
    omega = np.tile([0.0, 0.0, w], (len(t), 1))
    # a horizontal specific force fixed in b0 appears rotating in b: f_b = Rz(-w t) e_x, as
    # interval means over (t_{k-1}, t_k]
    a0, a1 = w * (t - 1 / rate), w * t
    f = np.stack([(np.sin(a1) - np.sin(a0)), (np.cos(a1) - np.cos(a0)), 0 * t], 1) / (w / rate)
    inc = body_increments(t, omega, f)
    assert np.allclose(inc.R[-1], quat_to_matrix(quat_exp(np.array([0, 0, w * t[-1]]))),
                       atol=1e-12)
    v = np.cumsum(inc.u, axis=0)[-1]
    assert np.allclose(v, [t[-1], 0.0, 0.0], atol=1e-6)


def test_integrated_gravity_matches_numeric_quadrature():
    """The analytic n0-frame gravity integral equals a fine trapezoid quadrature."""
    w_ie, g = omega_ie_n(0.7), g_n(0.7)
    s = np.linspace(0, 600, 600001)
    u = w_ie / np.linalg.norm(w_ie)
    th = np.linalg.norm(w_ie) * s
    x = -g
    vals = (np.cos(th)[:, None] * x + np.sin(th)[:, None] * np.cross(u, x)
            + (1 - np.cos(th))[:, None] * u * (u @ x))
    ref = np.trapezoid(vals, s, axis=0)
    assert np.allclose(integrated_gravity_n0(np.array([600.0]), w_ie, g)[0], ref, atol=1e-6)


# ------------------------------------------------------------------------- coarse alignment
@pytest.mark.parametrize("name", ["dwell", "constant", "reciprocate", "indexed", "oscillate"])
def test_coarse_alignment_within_few_degrees_for_any_heading(name):
    """Inertial-frame coarse alignment gets the heading within 3 deg for headings all round,
    under rotation and with uncompensated 3 cm arms and tactical-grade errors."""
    prof = {"dwell": dwell(120.0), "constant": constant_rate(30 * DEG, 120.0),
            "reciprocate": reciprocate(FAST_RATE, 1.0, 120.0),
            "indexed": indexed(90 * DEG, 3.0, 10.0, 120.0),
            "oscillate": oscillate(45 * DEG, 0.05, 120.0)}[name]
    lat = LAT_DEG * DEG
    for h in (0.0, 95.0, 180.0, 275.0):
        sc = Scenario.with_arms(lat, 80.0, h * DEG, 0.3 * DEG, -0.2 * DEG, prof,
                                ImuErrors.preset("tactical", int(h)), r1_m=0.03, r2_m=0.03,
                                seed=int(h))
        log = simulate(sc)
        inc = body_increments(log.t, log.omega_ib_b, log.f_ib_b)
        C = increments_alignment(inc.t, inc.u, omega_ie_n(lat), g_n(lat, 80.0), 120.0)
        head = math.degrees(euler_from_C(C)[0])
        assert abs((head - h + 180) % 360 - 180) < 3.0, (name, h, head)


# ------------------------------------------------------------------------- fine alignment
def test_exact_on_error_free_data_with_compensated_arms():
    """Error-free IMU with 3 cm arms and an outer arm, compensated with the true arms: heading,
    tilt and biases come out within 1 % of their sigma (the mechanisation is exact)."""
    sc = _scenario("ideal", 123.0, 120.0, (0.03, 0.02), (0.01, -0.008), encoder=False)
    log = simulate(sc)
    res = run_kf(log, NAVGRADE, (0.03, 0.02, 0.01, -0.008))
    assert res.method == "kf-comp" and res.heading_of == "imu_t0"
    assert abs(_herr_deg(res, log.truth)) < 0.01 * res.heading_sigma_deg
    assert abs(res.pitch_deg - 0.3) < 0.01 * res.pitch_sigma_deg
    assert np.all(np.abs(res.accel_bias_mps2) < 0.01 * res.accel_bias_sigma_mps2)


def test_arm_free_log_converges_within_sigma_from_coarse():
    """Navgrade, no arms: from the coarse attitude the filter ends within 3 sigma on heading
    and accelerometer biases, with the heading sigma near the gyrocompass bound."""
    log = _log("navgrade", 200.0, 180.0, seed=2)
    res = run_kf(log, NAVGRADE)
    tr = log.truth
    assert abs(_herr_deg(res, tr)) < 3 * res.heading_sigma_deg
    z = (res.accel_bias_mps2 - tr["accel_bias_mps2"]) / res.accel_bias_sigma_mps2
    assert np.all(np.abs(z) < 3), z
    zg = (res.gyro_bias_radps - tr["gyro_bias_radps"]) / res.gyro_bias_sigma_radps
    assert np.all(np.abs(zg) < 3), zg
    bound = NAVGRADE.gyroscope_noise_density / (7.292115e-5 * math.cos(LAT_DEG * DEG)
                                                 * math.sqrt(180.0))
    assert math.radians(res.heading_sigma_deg) < 1.5 * bound
    assert res.observable["heading"] and res.observable["accel_bias_z"]
    assert not res.observable["r1"]


def test_heading_of_imu_at_t0_without_encoder_matches_truth():
    """Without an encoder the attitude is carried back to t0; with theta(0) = 0 it equals the
    base heading within 3 sigma (tactical grade, different heading)."""
    log = _log("tactical", 311.0, 120.0, seed=5, encoder=False)
    res = run_kf(log, TACTICAL)
    assert res.heading_of == "imu_t0"
    assert abs(_herr_deg(res, log.truth)) < 3 * res.heading_sigma_deg


@cache
def _arm_runs():
    log = _log("navgrade", 123.0, 180.0, (0.03, 0.03), (0.0, 0.0), seed=3)
    return log, {"none": run_kf(log, NAVGRADE), "comp": run_kf(log, NAVGRADE, (0.03, 0.03)),
                 "aug": run_kf(log, NAVGRADE, augment=True)}


def test_uncompensated_arms_are_taken_as_accelerometer_bias():
    """3 cm arms, one turn each way every 30 s: the arm-blind filter's horizontal accelerometer
    bias is off by far more than its sigma (the r w^2 term read as bias)."""
    log, runs = _arm_runs()
    res = runs["none"]
    z = (res.accel_bias_mps2 - log.truth["accel_bias_mps2"]) / res.accel_bias_sigma_mps2
    assert np.all(np.abs(z[:2]) > 50), z
    assert res.method == "kf-none" and res.r1_sigma_m == 0.0 and not res.observable["r1"]


@pytest.mark.parametrize("mode", ["comp", "aug"])
def test_compensation_or_augmentation_removes_the_arm_bias(mode):
    """Compensating with the true arms, or estimating them, brings bias and heading errors back
    within 3 sigma; the augmented filter recovers r1, r2 within 3 sigma."""
    log, runs = _arm_runs()
    res, tr = runs[mode], log.truth
    z = (res.accel_bias_mps2 - tr["accel_bias_mps2"]) / res.accel_bias_sigma_mps2
    assert np.all(np.abs(z) < 3), z
    assert abs(_herr_deg(res, tr)) < 3 * res.heading_sigma_deg
    if mode == "aug":
        assert res.method == "kf-aug"
        for est, sig, true in ((res.r1_m, res.r1_sigma_m, 0.03), (res.r2_m, res.r2_sigma_m, 0.03)):
            assert 0 < sig < 1e-3 and abs(est - true) < 3 * sig
        assert res.observable["r1"] and res.observable["r2"]


def test_augmented_filter_estimates_outer_arm_when_rate_varies():
    """With an outer arm (10, -8) mm and ramps (varying dw/dt) the augmented filter finds
    d_x, d_y within 3 sigma and its heading stays within 3 sigma."""
    log = _log("navgrade", 77.0, 180.0, (0.03, 0.02), (0.01, -0.008), seed=4)
    res = run_kf(log, NAVGRADE, augment=True)
    d = np.asarray(log.truth["outer_arm_m"])
    assert np.all(res.outer_arm_sigma_m < 1e-3)
    assert np.all(np.abs(res.outer_arm_m - d) < 3 * res.outer_arm_sigma_m)
    assert abs(_herr_deg(res, log.truth)) < 3 * res.heading_sigma_deg


def test_instantaneous_samples_are_accepted():
    """Instantaneous (not interval-mean) samples are converted and still converge within 3
    sigma."""
    sc = _scenario("navgrade", 33.0, 120.0, seed=6)
    log = simulate(sc, instantaneous=True)
    assert not log.interval_mean
    res = run_kf(log, NAVGRADE)
    assert abs(_herr_deg(res, log.truth)) < 3 * res.heading_sigma_deg


def test_calibration_object_is_used_for_compensation():
    """An ArmCalibration (graph.calibration) is read as arms + z-gyro scale and gives kf-comp."""
    from northfinder.graph.calibration import ArmCalibration

    log, runs = _arm_runs()
    cal = ArmCalibration(0.03, 0.03, np.zeros(2), 0.0)
    res = run_kf(log, NAVGRADE, cal)
    assert res.method == "kf-comp"
    assert abs(res.heading_deg - runs["comp"].heading_deg) < 1e-9
    spec = parse_arms(ArmCalibration(0.01, 0.02, np.array([0.003, 0.004]), 5e-6))
    assert np.allclose(spec.p_m, [0.01, 0.02, 0.003, 0.004]) and spec.gyro_z_scale == 5e-6


# ------------------------------------------------------------------------- result / API
def test_json_dict_has_the_contract_keys_and_a_convergence_series():
    """to_json_dict has exactly the contract keys, is JSON-serialisable, and its series shows
    the heading sigma shrinking."""
    log, runs = _arm_runs()
    d = runs["aug"].to_json_dict()
    validate_estimate(d)
    assert "series" in d
    assert tuple(d["observable"]) == OBSERVABLE_NAMES
    json.dumps(d)
    s = d["series"]
    n = len(s["t_s"])
    assert n >= 100 and all(len(v) == n for v in s.values())
    assert s["heading_sigma_deg"][-1] < 0.2 * s["heading_sigma_deg"][0]
    assert np.all(np.diff(s["t_s"]) > 0)
    assert d["samples"] == log.n and abs(d["duration_s"] - 180.0) < 1e-9


def test_bad_inputs_raise_one_clear_error():
    """Wrong arms, rates, latitude, NaN samples and too-short logs raise a precise ValueError."""
    log = _log("navgrade", 40.0, 120.0)
    with pytest.raises(ValueError, match="arms tuple"):
        run_kf(log, NAVGRADE, (0.01, 0.02, 0.03))
    with pytest.raises(ValueError, match="not plausible"):
        run_kf(log, NAVGRADE, (30.0, 30.0))
    with pytest.raises(ValueError, match="exceeds the IMU rate"):
        run_kf(log, NAVGRADE, kf_rate_hz=500.0)
    with pytest.raises(ValueError, match="kf_rate_hz"):
        run_kf(log, NAVGRADE, kf_rate_hz=-1.0)
    with pytest.raises(ValueError, match="latitude"):
        run_kf(log, NAVGRADE, latitude_deg=120.0)
    with pytest.raises(ValueError, match="passes"):
        KfConfig(passes=3)
    with pytest.raises(ValueError, match="R1_MM,R2_MM"):
        parse_arms_mm("30")
    assert np.allclose(parse_arms_mm("30, -12.5").p_m, [0.03, -0.0125, 0, 0])
    bad = log.omega_ib_b.copy()
    bad[10, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        run_kf(ImuLog(log.t, bad, log.f_ib_b, site=log.site), NAVGRADE)
    with pytest.raises(ValueError, match="latitude"):
        run_kf(ImuLog(log.t, log.omega_ib_b, log.f_ib_b, site={}), NAVGRADE)
    with pytest.raises(ValueError, match="too short|many more"):
        run_kf(ImuLog(log.t[:5], log.omega_ib_b[:5], log.f_ib_b[:5], site=log.site), NAVGRADE)
    with pytest.raises(ValueError):
        ArmSpec(np.zeros(3), np.zeros(3))


def test_augmented_kf_on_a_ten_minute_200hz_log_is_within_3_sigma():
    """kf-aug on a 10-minute 200 Hz reciprocating log: the heading within 3 sigma (its speed is
    benchmarks.speed's, not a unit test's)."""
    log = simulate(_scenario("navgrade", 10.0, 600.0, (0.03, 0.02), (0.01, -0.008), seed=9))
    res = run_kf(log, NAVGRADE, augment=True)
    assert abs(_herr_deg(res, log.truth)) < 3 * res.heading_sigma_deg


# ------------------------------------------------------------------------- CLI
def _write_mcap(path, log: ImuLog) -> None:
    from northfinder.graph.io import LogWriter

    with LogWriter(path, site=log.site, truth=log.truth) as w:
        w.write_imu(log.t, log.omega_ib_b, log.f_ib_b)
        if log.has_encoder:
            w.write_encoder(log.t_encoder, log.theta_encoder)


def test_cli_writes_json_atomically_and_leaves_the_log_untouched(tmp_path, capsys):
    """``northfinder kf LOG --arms R1,R2 --json OUT`` exits 0, prints a summary, writes the
    contract JSON and does not modify the log."""
    from northfinder.graph.cli.main import main

    log, _ = _arm_runs()
    p = tmp_path / "run.mcap"
    _write_mcap(p, log)
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    out = tmp_path / "kf.json"
    assert main(["kf", str(p), "--arms", "30,30", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "kf-comp" in text and "heading" in text
    d = json.loads(out.read_text())
    validate_estimate(d)
    assert d["method"] == "kf-comp" and d["heading_of"] == "base"
    assert abs((d["heading_deg"] - 123.0 + 180) % 360 - 180) < 3 * d["heading_sigma_deg"]
    assert hashlib.sha256(p.read_bytes()).hexdigest() == digest
    assert [f.name for f in tmp_path.iterdir() if f.name.startswith(".")] == []
    assert main(["kf", str(p), "--augment", "--no-encoder", "--quiet", "--kf-rate", "5",
                 "--json", str(out)]) == 0
    assert capsys.readouterr().out == ""
    d = json.loads(out.read_text())
    assert d["method"] == "kf-aug" and d["heading_of"] == "imu_t0"


def test_cli_reads_a_calibration_file(tmp_path):
    """``--arms FILE`` loads a calibration written by graph.calibfile and compensates with it."""
    from northfinder.graph.calibration import ArmCalibration
    from northfinder.graph.cli.main import main
    from northfinder.graph.io.calibfile import save_calibration

    log, runs = _arm_runs()
    p = tmp_path / "run.mcap"
    _write_mcap(p, log)
    cal = tmp_path / "cal.yaml"
    save_calibration(ArmCalibration(0.03, 0.03, np.zeros(2)), cal)
    out = tmp_path / "kf.json"
    assert main(["kf", str(p), "--arms", str(cal), "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["method"] == "kf-comp"
    assert abs(d["heading_deg"] - runs["comp"].heading_deg) < 1e-3


@pytest.mark.parametrize("argv,msg", [
    (["--arms", "30"], "no such calibration file"),
    (["--arms", "a,b"], "must be numbers"),
    (["--kf-rate", "0"], "--kf-rate"),
    (["--lat", "91"], "--lat"),
    (["--imu", "nosuch"], "unknown IMU"),
    (["--kf-rate", "1000"], "exceeds the IMU rate"),
])
def test_cli_errors_are_one_line_exit_2(tmp_path, capsys, argv, msg):
    """Bad flags give exit code 2 and one ``northfinder: error:`` line, no traceback."""
    from northfinder.graph.cli.main import main

    log = _log("navgrade", 40.0, 120.0)
    p = tmp_path / "run.mcap"
    _write_mcap(p, log)
    assert main(["kf", str(p), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:") and msg in err[0]


def test_cli_missing_log_and_overwrite_guard(tmp_path, capsys):
    """A missing log and ``--json`` pointing at the log itself are refused with exit 2."""
    from northfinder.graph.cli.main import main

    assert main(["kf", str(tmp_path / "none.mcap")]) == 2
    p = tmp_path / "run.mcap"
    _write_mcap(p, _log("navgrade", 40.0, 120.0))
    size = p.stat().st_size
    assert main(["kf", str(p), "--json", str(p)]) == 2
    assert p.stat().st_size == size
    err = capsys.readouterr().err
    assert "no such file" in err and "overwrite the input log" in err


def test_arms_in_mm_with_outer_arm():
    """--arms takes R1,R2 or R1,R2,DX,DY in mm; anything else is a clear error."""
    from northfinder.graph.kf import parse_arms_mm

    assert np.allclose(parse_arms_mm("30,31,10,-8").p_m, [0.030, 0.031, 0.010, -0.008])
    assert np.allclose(parse_arms_mm("30,31").p_m, [0.030, 0.031, 0.0, 0.0])
    with pytest.raises(ValueError):
        parse_arms_mm("30,31,10")
