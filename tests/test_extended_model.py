"""The extended instrument model (mount tilt, x/y gyro z-sensitivity, z-scale asymmetry): factor
Jacobians, first-order preintegration terms, truth residuals and the end-to-end heading check."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from northfinder.factors import so3
from northfinder.factors.accel_factor import N_Z_EXTENDED, accel_callback
from northfinder.factors.axis_factor import axis_callback
from northfinder.factors.encoder_factor import encoder_callback
from northfinder.factors.preintegration import BlockIndex, keyframe_indices, preintegrate
from northfinder.factors.rotation_factor import rotation_callback
from northfinder.factors.units import ARCSEC, PPM
from tests.factor_check import check_callback

KR0, KR1, KG, KS, KA, KP, KT, KM, KX, KE = range(1, 11)


def _values(rng: np.random.Generator) -> gtsam.Values:
    v = gtsam.Values()
    for k in (KR0, KR1, KT):
        v.insert(k, gtsam.Rot3(so3.exp(rng.normal(size=3))))
    v.insert(KG, rng.normal(size=3) * 1e-3)
    v.insert(KS, rng.normal(size=1) * 1e-3)
    v.insert(KA, rng.normal(size=3) * 1e-2)
    v.insert(KP, rng.normal(size=4) * 0.05)
    v.insert(KM, rng.normal(size=2) * 0.05)
    v.insert(KX, rng.normal(size=3) * 1e-3)
    v.insert(KE, rng.normal(size=5) * 1e-3)
    return v


def _assert_close(H, num, tol=1e-6):
    for i, (a, n) in enumerate(zip(H, num, strict=True)):
        assert np.abs(a - n).max() < tol * (1.0 + np.abs(n).max()), f"key {i}"


@pytest.mark.parametrize("seed", range(4))
def test_mounted_encoder_factor_jacobians(seed):
    """Encoder factor with mount tilt: d/dC_nt, d/dC_nb, d/dm match central differences."""
    rng = np.random.default_rng(seed)
    f = encoder_callback((KT, KR0, KM), float(rng.uniform(-3, 3)))
    _, H, num = check_callback(f, [KT, KR0, KM], _values(rng), 3)
    _assert_close(H, num)


@pytest.mark.parametrize("seed", range(4))
def test_encoder_error_factor_jacobians(seed):
    """Encoder factor with mount tilt, harmonics and latency: all four keys match differences."""
    rng = np.random.default_rng(seed)
    f = encoder_callback((KT, KR0, KM, KE), float(rng.uniform(-3, 3)), float(rng.normal()),
                         float(rng.normal()))
    _, H, num = check_callback(f, [KT, KR0, KM, KE], _values(rng), 3)
    _assert_close(H, num)


@pytest.mark.parametrize("seed", range(4))
def test_mounted_axis_factor_jacobians(seed):
    """Axis factor with mount tilt: d/dC_nt, d/dC_nb, d/dm match central differences."""
    rng = np.random.default_rng(seed)
    _, H, num = check_callback(axis_callback((KT, KR0, KM)), [KT, KR0, KM], _values(rng), 2)
    _assert_close(H, num)


@pytest.mark.parametrize("seed", range(4))
def test_extended_rotation_factor_jacobians(seed):
    """Rotation factor with the extended gyro terms: all five keys match central differences."""
    rng = np.random.default_rng(seed)
    f = rotation_callback((KR0, KR1, KG, KS, KX), so3.exp(rng.normal(size=3)),
                          rng.normal(size=(3, 3)), rng.normal(size=3),
                          so3.exp(rng.normal(size=3) * 1e-3), rng.normal(size=3) * 1e-3, 1e-4,
                          rng.normal(size=(3, 3)), rng.normal(size=3) * 1e-3)
    _, H, num = check_callback(f, [KR0, KR1, KG, KS, KX], _values(rng), 3)
    _assert_close(H, num)


@pytest.mark.parametrize("seed", range(4))
def test_extended_accel_factor_jacobians(seed):
    """Accelerometer block with the extended gyro columns: all six keys match differences."""
    rng = np.random.default_rng(seed)
    n = N_Z_EXTENDED
    f = accel_callback((KR0, KG, KS, KA, KP, KX), np.triu(rng.normal(size=(n, n))),
                       rng.normal(size=n), rng.normal(size=3) * 1e-3, 2e-4,
                       rng.normal(size=3) * 1e-3)
    _, H, num = check_callback(f, [KR0, KG, KS, KA, KP, KX], _values(rng), n)
    _assert_close(H, num)


def _table_rates(seed: int = 0, n: int = 801, rate: float = 200.0):
    """Gyro-like samples of a reciprocating table (z rate through zero) with small x/y rates."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    w = np.column_stack([1e-5 + 1e-4 * np.sin(t), -2e-5 + 1e-4 * np.cos(2 * t),
                         0.6 * np.sin(2 * np.pi * t / 3.0) + 0.05])
    return t, w + rng.normal(size=w.shape) * 1e-6


@pytest.mark.parametrize("interval_mean", [True, False])
def test_preintegration_extended_first_order(interval_mean):
    """J_x, J_g, J_s of the extended preintegration (keyframe and per-sample) predict a
    re-preintegration at a shifted point to second order."""
    t, w = _table_rates()
    blocks = BlockIndex.from_keyframes(keyframe_indices(t, 1.0))
    x0 = np.array([100.0 * ARCSEC, -80.0 * ARCSEC, 40 * PPM])
    b0, s0 = np.array([1e-6, -2e-6, 3e-6]), 2e-5
    rot, sa = preintegrate(t, w, blocks, b0, s0, 1e-6, gyro_extra=x0, interval_mean=interval_mean)
    for db, ds, dx in ((np.array([3e-6, -2e-6, 4e-6]), 0.0, np.zeros(3)),
                       (np.zeros(3), 4e-5, np.zeros(3)),
                       (np.zeros(3), 0.0, np.array([60.0 * ARCSEC, 50.0 * ARCSEC, 50 * PPM]))):
        rot1, sa1 = preintegrate(t, w, blocks, b0 + db, s0 + ds, 1e-6, gyro_extra=x0 + dx,
                                 interval_mean=interval_mean)
        pred = rot.J_g @ db + rot.J_s * ds + rot.J_x @ dx
        true = np.array([so3.log1(a.T @ b) for a, b in zip(rot.dR, rot1.dR, strict=True)])
        assert np.abs(true).max() > 1e-7
        assert np.abs(pred - true).max() < 1e-3 * np.abs(true).max()
        real = sa1.dt > 0
        pred_q = (sa.Jg @ db + sa.Js * ds + sa.Jx @ dx)[real]
        true_q = np.array([so3.log1(a.T @ b) for a, b in zip(sa.Q[real], sa1.Q[real], strict=True)])
        assert np.abs(pred_q - true_q).max() < 2e-3 * np.abs(true_q).max()


def test_extended_preintegration_at_zero_is_basic():
    """With the extra terms at zero the extended preintegration equals the basic one."""
    t, w = _table_rates(1)
    blocks = BlockIndex.from_keyframes(keyframe_indices(t, 1.0))
    b0, s0 = np.array([1e-6, -2e-6, 3e-6]), 2e-5
    r0, s_0 = preintegrate(t, w, blocks, b0, s0, 1e-6)
    r1, s_1 = preintegrate(t, w, blocks, b0, s0, 1e-6, gyro_extra=np.zeros(3))
    for a, b in ((r0.dR, r1.dR), (r0.J_g, r1.J_g), (r0.J_s, r1.J_s), (s_0.Q, s_1.Q),
                 (s_0.Jg, s_1.Jg), (s_0.Js, s_1.Js)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# against the simulator: truth residuals
# --------------------------------------------------------------------------------------------
#: the installed terms of the tests (sizes of the nav-fog-installed preset)
TILT = (72.0 * ARCSEC, -54.0 * ARCSEC)
Z_SENS = (25.0 * ARCSEC, -18.0 * ARCSEC)
ASYM = 30 * PPM
HARMONICS, PHASES, LATENCY = (10.0 * ARCSEC, 6.0 * ARCSEC), (0.5, -1.0), 1e-3


def _installed(sc, *, noise_free: bool):
    """``sc`` with the mount tilt, z-sensitivity, asymmetry, encoder harmonics and latency on."""
    from dataclasses import replace

    from northfinder.sim.installation import Installation
    from northfinder.sim.scenario import EncoderModel
    from northfinder.sim.sensor_errors import SensorErrors

    G = np.zeros((3, 3))
    G[0, 2], G[1, 2] = Z_SENS
    kw = {"encoder": EncoderModel(resolution_rad=0.0, noise_rad=0.0)} if noise_free else {}
    return replace(sc, sensor=SensorErrors(gyro_matrix_error=G, gyro_z_asymmetry=ASYM),
                   installation=Installation(mount_tilt_rad=TILT, encoder_harmonics_rad=HARMONICS,
                                             encoder_harmonic_phases_rad=PHASES,
                                             encoder_latency_s=LATENCY), **kw)


def _true_extended(sc, kf, t):
    """Graph values and linearisation at the truth of the installed scenario ``sc``."""
    from northfinder.factors.mount import mount_rotation
    from northfinder.graph import keys as K
    from northfinder.graph.model import Linearization
    from tests.truth_tools import truth_values

    v, lin = truth_values(sc, kf, t)
    C_rb = mount_rotation(np.array(TILT))
    R_kf = lin.R_kf @ C_rb
    for k, R in enumerate(R_kf):
        v.update(K.R(k), gtsam.Rot3(R))
    x = np.array([*Z_SENS, ASYM])
    (A1, A2), (p1, p2) = HARMONICS, PHASES
    v.insert(K.M, np.array(TILT))
    v.insert(K.X, x)
    v.insert(K.E, np.array([A1 * np.sin(p1), A1 * np.cos(p1), A2 * np.sin(p2), A2 * np.cos(p2),
                            LATENCY]))
    return v, Linearization(lin.b_g, lin.s_z, R_kf, x)


def _extended_factors(sc, log, noise, alpha_cutoff_hz=None):
    from northfinder.graph.gtsam_graph import custom_graph
    from northfinder.graph.model import ModelOptions, build_graph

    kf = keyframe_indices(log.t, 1.0)
    v, lin = _true_extended(sc, kf, log.t)
    # the truth holds the base fixed (the moving base's truth test: tests/test_base_motion.py)
    opts = ModelOptions(instrument_model="extended", alpha_cutoff_hz=alpha_cutoff_hz,
                        base_motion=None)
    b = build_graph(log, noise, opts, kf, lin, lat_rad=sc.latitude_rad, with_priors=False)
    n, g = b.n_rot, custom_graph(b.stack)
    return (v, [g.at(i) for i in range(0, 2 * n, 2)], [g.at(i) for i in range(1, 2 * n, 2)],
            [g.at(i) for i in range(2 * n, g.size())])


def _whitened(factors, v):
    return np.concatenate([f.whitenedError(v) for f in factors])


@pytest.mark.parametrize("profile", ["reciprocate", "oscillate"])
def test_extended_zero_residual_at_truth(profile):
    """Noise-free log with every extended term on (simulator truth): rotation and accelerometer
    residuals below 1e-3 sigma, encoder below 0.05 sigma (what the model leaves out there: the
    harmonics' slope on the encoder-differenced rate, tau w h' ~ 5e-8 rad = 0.01 sigma, and the
    rate's difference error where a simulated ramp's acceleration steps)."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.sim import simulate
    from tests.sim_cases import scenario

    sc = _installed(scenario(profile, 120.0), noise_free=True)
    v, rot, acc, enc = _extended_factors(sc, simulate(sc), NAVGRADE)
    for name, fs, tol in (("rotation", rot, 1e-3), ("accelerometer", acc, 1e-3),
                          ("encoder", enc, 0.05)):
        e = np.abs(_whitened(fs, v)).max()
        assert e < tol, f"{name} factor residual {e:.3g} sigma at the truth"


def test_extended_truth_residual_test_can_fail():
    """The same check sees a wrong term: at the truth with the mount tilt or the z-sensitivity
    zeroed, or the latency dropped, the residuals are far above the tolerance."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph import keys as K
    from northfinder.sim import simulate
    from tests.sim_cases import scenario

    sc = _installed(scenario("reciprocate", 60.0), noise_free=True)
    v, rot, acc, enc = _extended_factors(sc, simulate(sc), NAVGRADE)
    for key, n, fs, i in ((K.M, 2, enc, None), (K.X, 3, rot, 0), (K.E, 5, enc, 4)):
        bad = gtsam.Values(v)
        bad.update(key, np.zeros(n) if i is None else np.where(np.arange(n) == i, 0.0,
                                                                 v.atVector(key)))
        assert np.abs(_whitened(fs, bad)).max() > 1.0


def test_extended_whitened_residuals_standard_normal():
    """Noisy navgrade log with every extended term on: at the truth the whitened rotation,
    accelerometer and encoder-angle residuals pass a two-sided chi-square test."""
    from scipy import stats

    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.sim import ImuErrors, simulate
    from tests.sim_cases import scenario

    imu = ImuErrors.preset("navgrade", seed=11)
    sc = _installed(scenario("reciprocate", 300.0, imu, seed=11), noise_free=False)
    v, rot, acc, enc = _extended_factors(sc, simulate(sc), NAVGRADE, alpha_cutoff_hz=10.0)
    sig = enc[0].noiseModel().sigmas()[2]
    checks = {"rotation": _whitened(rot, v), "accelerometer": _whitened(acc, v),
              "encoder angle": np.array([f.unwhitenedError(v)[2] for f in enc]) / sig}
    for name, e in checks.items():
        chi2 = float(e @ e)
        p = min(stats.chi2.cdf(chi2, e.size), stats.chi2.sf(chi2, e.size))
        assert p > 1e-3, f"{name}: chi2/dof = {chi2 / e.size:.4f} over {e.size} dof"


# --------------------------------------------------------------------------------------------
# end to end: nav-fog-installed logs
# --------------------------------------------------------------------------------------------
def _installed_log(seed: int, duration_s: float, encoder: bool = True):
    """A seeded reciprocating nav-fog-installed log (sim API) and its noise model."""
    from northfinder.factors.units import DEG
    from northfinder.sim import Scenario, simulate
    from northfinder.sim.instruments import instrument_from_spec, with_instrument
    from northfinder.sim.profiles import reciprocate
    from tests.sim_cases import RHO

    sc = Scenario(45 * DEG, 50.0, 30 * DEG, 0.5 * DEG, -0.3 * DEG,
                  reciprocate(30 * DEG, 1, duration_s, ramp_s=2.0), seed=seed, **RHO)
    sc = with_instrument(sc, "nav-fog-installed")
    if not encoder:
        from dataclasses import replace

        sc = replace(sc, encoder=None)
    return sc, simulate(sc), instrument_from_spec("nav-fog-installed").noise


def _heading_z_and_fit(sc, log, noise, model: str):
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.model import ModelOptions
    from northfinder.graph.results import heading_error

    est = smooth_batch(log, noise, ModelOptions(instrument_model=model), lat_rad=sc.latitude_rad)
    return (heading_error(est.heading, sc.heading_rad) / est.heading_sigma,
            float(est.extra["chi2_per_dof"]), est)


def _check_installed(seed: int, duration_s: float, encoder: bool = True):
    sc, log, noise = _installed_log(seed, duration_s, encoder)
    z_basic, _, _ = _heading_z_and_fit(sc, log, noise, "basic")
    z_ext, fit, est = _heading_z_and_fit(sc, log, noise, "extended")
    assert abs(z_basic) > 10.0, f"basic model: heading error {z_basic:.2f} sigma"
    assert abs(z_ext) < 3.0, f"extended model: heading error {z_ext:.2f} sigma"
    assert 0.8 < fit < 1.3, f"extended model: chi2/dof {fit:.3f}"
    return est


def test_extended_model_fits_an_installed_instrument():
    """300 s nav-fog-installed log (mount tilt, z-sensitivity, asymmetry, encoder errors): the
    basic model's heading is off by more than 10 sigma, the extended model's within 3 sigma with
    chi2/dof in [0.8, 1.3]."""
    _check_installed(5, 300.0)


def test_extended_model_without_encoder():
    """The same without an encoder (axis factor with the mount tilt; the encoder terms keep
    their prior, reported not observable with the reason)."""
    est = _check_installed(6, 300.0, encoder=False)
    for name in ("encoder_harmonic_cos1", "encoder_latency"):
        e = est.extra["instrument"][name]
        assert not e["observable"] and e["value"] == 0.0 and "no encoder" in e["at_prior"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_extended_model_installed_seeds(seed):
    """As above on 600 s logs, three more seeds."""
    _check_installed(seed, 600.0)


#: heading, its sigma [rad], arms and their sigmas [m] of two seeded 120 s logs, computed with the
#: code before the extended model existed (commit e5dd4de). The encoder log's were recomputed
#: when the batch began its z scale at the encoder fit and re-linearised down to 3e-7 (before:
#: 3e-5): its one pass had been linearised 8e-6 from the fitted scale, which the lever terms
#: carry into the arms; they moved by <= 0.008 sigma to the fixed point that
#: tests/test_relinearisation.py checks (heading 1.3e-10 rad, sigmas 7e-6 relative)
BASIC_BEFORE = {
    "reciprocate": [0.5228617325462234, 0.0010586173166827518, 0.030034956516297992,
                    0.030016216907528936, 0.009947861024950213, -0.008032355153147645,
                    3.96564434198585e-05, 3.965654801819329e-05, 2.6541577249784013e-05,
                    2.654167669969851e-05],
    "oscillate": [0.5241103177265204, 0.001195729449908095, 0.029877386712086385,
                  0.03007722150931248, 0.0100825441469861, -0.008041719706882418,
                  0.00035924718109070925, 0.0003592007243554478, 0.0002352332934295471,
                  0.00023520369638947602],
}


@pytest.mark.parametrize("profile", sorted(BASIC_BEFORE))
def test_basic_model_unchanged(profile):
    """The basic model gives the numbers it gave before the extended model (encoder
    log and no-encoder log, seeded): heading, arms and their sigmas to 1e-7 relative (1e-12
    until the factors' SO(3) maps became numpy's batched ones (#13): the no-encoder log's
    stiff rigid-axis rows then moved the numbers by 1.3e-8 relative, 1e-7 sigma)."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.model import ModelOptions
    from northfinder.sim import ImuErrors
    from tests.sim_cases import simulate_case

    sc, log = simulate_case(profile, 120.0, ImuErrors.preset("navgrade", seed=2),
                            encoder=profile == "reciprocate", seed=2)
    est = smooth_batch(log, NAVGRADE, ModelOptions(instrument_model="basic"), lat_rad=sc.latitude_rad)
    got = [est.heading, est.heading_sigma, *est.arms, *est.arms_sigma]
    np.testing.assert_allclose(got, BASIC_BEFORE[profile], rtol=1e-7, atol=0)
    assert "instrument" not in est.extra


def test_calibration_carries_the_instrument_terms(tmp_path):
    """An extended-model calibration writes the ten installation terms with sigmas to the file,
    reads them back unchanged, and a later extended run holds them as its priors (means and
    sigmas), counted with the data by the verdict; the basic model ignores them."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph import parameters as P
    from northfinder.graph.calibration import calibrate
    from northfinder.graph.io.calibfile import load_calibration, save_calibration
    from northfinder.graph.model import (
        ModelOptions,
        calibration_information,
        prior_information,
        prior_vectors,
    )
    from northfinder.sim import simulate
    from tests.sim_cases import scenario

    from northfinder.sim import ImuErrors

    # navgrade noise in the log: calibrate makes smooth's choices, and a noise-free log's
    # residuals are the model's own approximation, which its drift test reads as a drift
    sc = _installed(scenario("reciprocate", 120.0, ImuErrors.preset("navgrade")),
                    noise_free=False)
    cal, est = calibrate(simulate(sc), NAVGRADE, ModelOptions(instrument_model="extended"),
                         lat_rad=sc.latitude_rad)
    assert set(cal.instrument) == set(P.INSTRUMENT_NAMES)
    assert cal.instrument["encoder_latency"][0] == pytest.approx(LATENCY, abs=5 * cal.instrument[
        "encoder_latency"][1])
    save_calibration(cal, tmp_path / "c.yaml")
    back = load_calibration(tmp_path / "c.yaml")
    assert back.instrument == cal.instrument
    opts = ModelOptions(instrument_model="extended", calib=back)
    mean, sigma = prior_vectors(NAVGRADE, opts)
    want = np.array([back.instrument[n] for n in P.INSTRUMENT_NAMES])
    np.testing.assert_allclose(mean[P.INSTRUMENT], want[:, 0])
    np.testing.assert_allclose(sigma[P.INSTRUMENT], want[:, 1])
    i = P.EXTENDED_BY_NAME["mount_tilt_x"].index
    assert prior_information(NAVGRADE, opts)[i, i] == 0.0
    assert calibration_information(opts)[i, i] == pytest.approx(1.0 / want[0, 1] ** 2)
    assert prior_vectors(NAVGRADE, ModelOptions(calib=back, instrument_model="basic"))[0].shape == (P.N_PARAMS,)


def test_cli_extended_model(tmp_path):
    """``smooth --extended-model`` writes the installation terms with sigmas and their verdict
    to the JSON (the sliding window's run: tests/test_window_extended.py)."""
    import json

    from northfinder.graph import parameters as P
    from northfinder.graph.cli.main import main

    log = tmp_path / "i.mcap"
    assert main(["simulate", "-o", str(log), "--duration", "60", "--quiet", "--seed", "2",
                 "--instrument", "nav-fog-installed"]) == 0
    out = tmp_path / "e.json"
    assert main(["smooth", str(log), "--extended-model", "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["instrument_model"] == "extended"
    assert list(d["instrument"]) == list(P.INSTRUMENT_NAMES)
    for e in d["instrument"].values():
        assert e["sigma"] > 0 and isinstance(e["observable"], bool)
