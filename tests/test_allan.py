"""``northfinder allan``: ADEV vs allantools, densities from a simulated static log, CLI."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE, ImuNoise
from northfinder.graph.analysis.allan import (
    FLICKER_FLOOR,
    allan_of_log,
    fit_noise,
    overlapping_adev,
    tau_multipliers,
)
from northfinder.graph.cli.main import main


@pytest.fixture(scope="module")
def static_log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("allan") / "static.mcap"
    assert main(["simulate", "-o", str(path), "--profile", "dwell", "--duration", "600",
                 "--imu", "navgrade", "--seed", "4", "--quiet"]) == 0
    return path


def test_adev_matches_allantools_oadev():
    """Our vectorised overlapping ADEV equals allantools.oadev (frequency data) to 1e-9."""
    allantools = pytest.importorskip("allantools")
    rng = np.random.default_rng(7)
    rate = 100.0
    y = rng.normal(0.0, 1.0, (20000, 2)) + np.cumsum(rng.normal(0.0, 0.01, (20000, 2)), axis=0)
    m = tau_multipliers(len(y), per_decade=8)
    tau, ad, n_terms = overlapping_adev(y, rate, m)
    for c in range(2):
        t_ref, ad_ref, _, n_ref = allantools.oadev(y[:, c], rate=rate, data_type="freq",
                                                   taus=m / rate)
        assert np.allclose(t_ref, tau)
        assert np.allclose(ad[:, c], ad_ref, rtol=1e-9, atol=0)
        assert np.array_equal(n_terms, np.asarray(n_ref))


def test_white_noise_adev_follows_n_over_sqrt_tau():
    """Pure white rate noise of density N gives ADEV = N/sqrt(tau) and the fit returns N."""
    rng = np.random.default_rng(1)
    rate, N = 200.0, 3e-4
    y = rng.normal(0.0, N * math.sqrt(rate), 200000)
    tau, ad, n = overlapping_adev(y, rate)
    short = tau < 10
    assert np.allclose(ad[short], N / np.sqrt(tau[short]), rtol=0.05)
    f = fit_noise(tau, ad, n)
    assert f.white == pytest.approx(N, rel=0.03)
    assert not f.rw_found and f.random_walk > 0  # an upper bound only


def test_random_walk_is_found_and_no_floor_is_invented():
    """White noise plus a bias random walk: N within 5 %, K within 25 % (one 4000-s realisation
    scatters K by ~10 %, 1 sigma), and the minimum where the two lines cross is NOT read as a
    bias-instability floor (B unresolved, its bound below the curve's minimum / 0.664)."""
    rng = np.random.default_rng(0)
    rate, N, K = 100.0, 1e-3, 1e-4
    n = 400000
    y = (rng.normal(0.0, N * math.sqrt(rate), n)
         + np.cumsum(rng.normal(0.0, K / math.sqrt(rate), n)))
    tau, ad, terms = overlapping_adev(y, rate, tau_multipliers(n, 12))
    f = fit_noise(tau, ad, terms)
    assert f.white == pytest.approx(N, rel=0.05)
    assert f.rw_found and f.random_walk == pytest.approx(K, rel=0.25)
    assert not f.flat_found
    assert 0.0 <= f.bias_instability < float(ad.min()) / FLICKER_FLOOR
    assert f.fit.terms["random_walk"].lo <= N <= f.fit.terms["random_walk"].hi


def test_static_navgrade_log_densities_within_10_percent(static_log_path):
    """Densities from a simulated 10-min static navgrade log are within 10 % of the simulator's."""
    from northfinder.graph.io import read_log

    res = allan_of_log(read_log(static_log_path))
    k = res.kalibr()
    assert res.static
    assert k["gyroscope_noise_density"] == pytest.approx(NAVGRADE.gyroscope_noise_density,
                                                         rel=0.10)
    assert k["accelerometer_noise_density"] == pytest.approx(
        NAVGRADE.accelerometer_noise_density, rel=0.10)
    for f in res.gyro_fits + res.accel_fits:
        assert not f.rw_found  # 10 min is far too short to see the navgrade random walks
        assert f.random_walk >= 0.0


def test_cli_writes_yaml_smooth_accepts_json_and_plot(static_log_path, tmp_path, capsys):
    """allan -o/--json/--plot: YAML that ImuNoise.from_yaml reads, JSON curves, PNG; log intact."""
    before = static_log_path.read_bytes()
    y, j, png = tmp_path / "imu.yaml", tmp_path / "a.json", tmp_path / "a.png"
    assert main(["allan", str(static_log_path), "-o", str(y), "--json", str(j), "--plot",
                 str(png), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    noise = ImuNoise.from_yaml(y)
    assert noise.gyroscope_noise_density == pytest.approx(NAVGRADE.gyroscope_noise_density,
                                                          rel=0.10)
    import yaml

    d = yaml.safe_load(y.read_text())
    for key in ("gyroscope_noise_density", "accelerometer_noise_density",
                "gyroscope_random_walk", "accelerometer_random_walk"):
        assert isinstance(d[key], float) and d[key] > 0
    js = json.loads(j.read_text())
    assert len(js["tau_s"]) == len(js["gyro_adev_radps"]) and len(js["gyro_adev_radps"][0]) == 3
    assert js["kalibr"]["gyroscope_noise_density"] == pytest.approx(d["gyroscope_noise_density"],
                                                                    rel=1e-5)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10000
    assert static_log_path.read_bytes() == before


def test_turning_table_warns_and_refuses_a_noise_file(tmp_path, capsys):
    """A log in which the table turns: one 'northfinder: warning:' line naming the file, and
    '-o' is refused (exit 2, one error line, no file): its ADEV holds the motion."""
    path = tmp_path / "turn.mcap"
    assert main(["simulate", "-o", str(path), "--duration", "30", "--quiet"]) == 0
    assert main(["allan", str(path)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: warning:")
    assert "the table turns" in err[0] and str(path) in err[0]
    out = tmp_path / "imu.yaml"
    assert main(["allan", str(path), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:") and "static" in err[0]
    assert not out.exists()


def test_short_and_constant_logs_are_refused(tmp_path, capsys):
    """A 1 s log and a log whose channels never change: exit 2 with one error line each, no
    'divide by zero' or other numpy warning on the way."""
    import warnings

    from northfinder.graph.io import LogWriter

    short = tmp_path / "short.mcap"
    assert main(["simulate", "-o", str(short), "--profile", "dwell", "--duration", "1",
                 "--quiet"]) == 0
    n = 3000
    flat = tmp_path / "flat.mcap"
    with LogWriter(flat, {"latitude_deg": 45.0}) as wr:
        wr.write_imu(np.arange(n) / 100.0, np.zeros((n, 3)), np.tile([0.0, 0.0, 9.8], (n, 1)))
    capsys.readouterr()
    for path, msg in ((short, "too short"), (flat, "never change")):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert main(["allan", str(path), "-o", str(tmp_path / "n.yaml")]) == 2
        cap = capsys.readouterr()
        err = cap.err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("northfinder: error:") and msg in err[0], err
        assert not (tmp_path / "n.yaml").exists()


@pytest.mark.parametrize("argv,msg", [
    (["missing.mcap"], "no such file"),
    (["{log}", "--per-decade", "0"], "--per-decade"),
    (["{log}", "-o", "{log}"], "overwrite the input log"),
])
def test_cli_bad_input_is_one_line(static_log_path, capsys, argv, msg):
    """Bad arguments exit 2 with one 'northfinder: error:' line."""
    argv = [a.replace("{log}", str(static_log_path)) for a in argv]
    assert main(["allan", "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:") and msg in err[0]


def test_adev_rejects_bad_data():
    """NaN samples and too-short inputs are refused with a precise message."""
    with pytest.raises(ValueError, match="NaN"):
        overlapping_adev(np.array([1.0, np.nan, 2.0, 3.0]), 10.0)
    with pytest.raises(ValueError, match="N >= 3"):
        overlapping_adev(np.ones(2), 10.0)


def test_ieee_intervals_cover_the_truth_over_seeds():
    """20 seeds of white noise plus a rate random walk (2000 s at 100 Hz): the 95 % interval of
    N holds the truth in at least 18 and that of K in at least 16 of them (K's interval is the
    weaker: few long taus carry it; measured 20 / 17)."""
    rate, N, K, n = 100.0, 1e-3, 1e-4, 200000
    hit_n = hit_k = 0
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        y = rng.normal(0.0, N * math.sqrt(rate), n) + np.cumsum(
            rng.normal(0.0, K / math.sqrt(rate), n))
        tau, ad, terms = overlapping_adev(y, rate, tau_multipliers(n, 10))
        t = fit_noise(tau, ad, terms).fit.terms
        hit_n += t["random_walk"].lo <= N <= t["random_walk"].hi
        hit_k += t["rate_random_walk"].lo <= K <= t["rate_random_walk"].hi
    assert hit_n >= 18 and hit_k >= 16, (hit_n, hit_k)
