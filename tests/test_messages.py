"""Messages a user can act on: every command that writes a file says "wrote ..."; tolerance
limits of the wrong shape say what the key takes; a log with a value no IMU reads is cleaned
with one warning instead of raw numpy "overflow encountered"; numpy's floating-point warnings
are explained; info on all-zero stamps gives no "divide by zero"."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from northfinder.graph.cli.main import _show_warning, main
from northfinder.graph.io import LogWriter


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("msg") / "run.mcap"
    assert main(["simulate", "-o", str(p), "--duration", "30", "--seed", "2", "--quiet"]) == 0
    return p


def test_smooth_says_what_it_wrote(log_path: Path, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    """smooth --json F --report D prints 'wrote F' and 'wrote report D/index.html'."""
    j, d = tmp_path / "e.json", tmp_path / "rep"
    assert main(["smooth", str(log_path), "--json", str(j), "--report", str(d)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {j}\n" in out and f"wrote report {d / 'index.html'}\n" in out


@pytest.mark.parametrize("text,fragment", [
    ("gyro_scale_ppm = [1, 2]\n", "gyro_scale_ppm must be one number >= 0 (for every component) "
                                  "or a list of 3 of them"),
    ("gyro_z_asymmetry_ppm = [1]\n", "gyro_z_asymmetry_ppm must be one number >= 0,"),
    ('gyro_misalignment_arcsec = "x"\n', "or a 3 x 3 matrix as 3 lists of 3"),
])
def test_tolerance_shapes_in_words(text: str, fragment: str, log_path: Path, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A tolerance of the wrong shape names the file and says what the key takes (not
    "a scalar of finite limits" or "() numbers")."""
    t = tmp_path / "tol.toml"
    t.write_text(text)
    assert main(["smooth", str(log_path), "--tolerances", str(t), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "tol.toml" in err and fragment in err, err
    assert "scalar" not in err and "()" not in err


def test_impossible_value_is_dropped_with_one_warning(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """An MCAP log with one gyro sample of 1e300 rad/s: the sample is dropped like a NaN with
    one warning, smooth runs, and no raw numpy 'overflow encountered' reaches the user."""
    from northfinder.graph.io import read_log

    src = tmp_path / "src.mcap"
    assert main(["simulate", "-o", str(src), "--duration", "30", "--seed", "2", "--quiet"]) == 0
    log = read_log(src)
    w = log.omega_ib_b.copy()
    w[1000, 1] = 1e300
    bad = tmp_path / "bad.mcap"
    with LogWriter(bad, site=log.site, t0_ns=log.t0_ns) as wr:
        wr.write_imu(log.t, w, log.f_ib_b)
        wr.write_encoder(log.t_encoder, log.theta_encoder)
    assert main(["smooth", str(bad), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "overflow encountered" not in err, err
    assert "dropped 1 IMU sample(s) with NaN/Inf or values beyond any IMU's range" in err


def test_numpy_warnings_are_explained(capsys: pytest.CaptureFixture[str]) -> None:
    """A numpy floating-point RuntimeWarning becomes one line saying what it means."""
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning(False)
        warnings.simplefilter("always")
        np.float64(1e300) * np.float64(1e300)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "numbers out of range (overflow encountered" in err[0], err
    assert "northfinder info" in err[0]


def test_info_all_zero_stamps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """info on a log whose stamps are all zero: the problem in one line, no 'divide by zero'."""
    p = tmp_path / "zero.mcap"
    n = 500
    with LogWriter(p, site={"latitude_deg": 45.0}, t0_ns=0) as w:
        w.write_imu(np.zeros(n), np.zeros((n, 3)), np.tile([0.0, 0.0, 9.8], (n, 1)))
    assert main(["info", str(p)]) == 2
    err = capsys.readouterr().err
    assert "divide by zero" not in err and err.count("\n") == 1, err
    assert "zero.mcap" in err
