"""Streaming Allan deviation (``allan_of_pieces``, ``northfinder allan --decimate``) and the
machine-readable random-walk upper-bound flags."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph.analysis.allan import allan_of_log, allan_of_pieces
from northfinder.graph.cli.main import main
from northfinder.graph.io import iter_log, read_log


@pytest.fixture(scope="module")
def static_log_path(tmp_path_factory):
    """A simulated 10-min static navgrade log (seeded)."""
    path = tmp_path_factory.mktemp("allan_stream") / "static.mcap"
    assert main(["simulate", "-o", str(path), "--profile", "dwell", "--duration", "600",
                 "--imu", "navgrade", "--seed", "4", "--quiet"]) == 0
    return path


def test_streamed_equals_whole_log(static_log_path):
    """Pieces of 60 s without decimation give the whole log's curves and fits (allan_of_log, the
    log as one piece) to round-off."""
    whole = allan_of_log(read_log(static_log_path))
    streamed = allan_of_pieces(iter_log(static_log_path, chunk_s=60.0))
    np.testing.assert_allclose(streamed.tau, whole.tau, rtol=1e-9)
    np.testing.assert_allclose(streamed.gyro_adev, whole.gyro_adev, rtol=1e-9)
    np.testing.assert_allclose(streamed.accel_adev, whole.accel_adev, rtol=1e-9)
    for a, b in zip(streamed.gyro_fits + streamed.accel_fits, whole.gyro_fits + whole.accel_fits):
        assert a.white == pytest.approx(b.white, rel=1e-9) and a.rw_found == b.rw_found
    assert streamed.static == whole.static and streamed.duration_s == whole.duration_s
    assert streamed.kalibr() == pytest.approx(whole.kalibr(), rel=1e-9)


def test_decimated_densities_and_bounds(static_log_path):
    """--decimate 10 starts at tau = 10/rate, keeps the white densities within 10 % and flags
    the unresolved random walks as upper bounds."""
    res = allan_of_pieces(iter_log(static_log_path, chunk_s=60.0), decimate=10)
    assert res.tau[0] == pytest.approx(10 / res.rate_hz) and res.decimate == 10
    k = res.kalibr()
    assert k["gyroscope_noise_density"] == pytest.approx(NAVGRADE.gyroscope_noise_density,
                                                         rel=0.10)
    assert k["accelerometer_noise_density"] == pytest.approx(
        NAVGRADE.accelerometer_noise_density, rel=0.10)
    assert k["gyroscope_random_walk_is_upper_bound"] is True
    assert k["accelerometer_random_walk_is_upper_bound"] is True
    assert any("decimated by 10" in n for n in res.notes)


def _synthetic_pieces(n: int, rate: float, N: float, K: float, seed: int, piece: int):
    """ImuLog pieces of white noise N plus a bias random walk K on all six channels."""
    rng = np.random.default_rng(seed)
    y = rng.normal(0.0, N * math.sqrt(rate), (n, 6)) + np.cumsum(
        rng.normal(0.0, K / math.sqrt(rate), (n, 6)), axis=0)
    t = np.arange(n) / rate
    for a in range(0, n, piece):
        yield ImuLog(t[a:a + piece], y[a:a + piece, :3].copy(), y[a:a + piece, 3:].copy())


def test_resolved_random_walk_is_not_flagged():
    """When the +1/2 slope is in the data the random walks are measured (within 30 %), the
    flags are false, and the pieces' boundaries and decimation do not matter."""
    N, K = 1e-3, 1e-4
    res = allan_of_pieces(_synthetic_pieces(400_000, 100.0, N, K, 0, 33_333), decimate=4)
    k = res.kalibr()
    assert k["gyroscope_random_walk_is_upper_bound"] is False
    assert k["accelerometer_random_walk_is_upper_bound"] is False
    assert k["gyroscope_random_walk"] == pytest.approx(K, rel=0.3)
    assert k["accelerometer_noise_density"] == pytest.approx(N, rel=0.05)


def test_cli_streams_and_states_the_bounds(static_log_path, tmp_path, capsys, monkeypatch):
    """`allan --decimate 5` never reads the whole log, writes the bound flags into the YAML
    and says so in its summary."""
    import northfinder.graph.io as io_pkg
    from northfinder.graph.io import reader

    def refuse(*a, **k):
        raise AssertionError("allan must stream the log, not read_log it")

    monkeypatch.setattr(reader, "read_log", refuse)
    monkeypatch.setattr(io_pkg, "read_log", refuse)
    out = tmp_path / "imu.yaml"
    assert main(["allan", str(static_log_path), "--decimate", "5", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "gyroscope_random_walk is an UPPER BOUND" in text
    d = yaml.safe_load(out.read_text())
    assert d["gyroscope_random_walk_is_upper_bound"] is True
    assert d["accelerometer_random_walk_is_upper_bound"] is True
    assert d["update_rate"] == pytest.approx(200.0)


def test_cli_refuses_bad_decimate(static_log_path, capsys):
    """--decimate 0 and a decimation leaving too few samples are one-line errors."""
    assert main(["allan", str(static_log_path), "--decimate", "0", "--quiet"]) == 2
    assert "--decimate" in capsys.readouterr().err
    assert main(["allan", str(static_log_path), "--decimate", "10000", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "too few" in err[0]
