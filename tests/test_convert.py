"""`northfinder convert`: Kalibr CSV, PSINS .mat / .bin and generic CSV files, each written with
an independent writer (csv, scipy.io.savemat, numpy.tofile / savetxt) from a simulated log,
converted, read back and smoothed."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.units import DEG, G0
from northfinder.graph.batch import smooth_batch
from northfinder.graph.cli.main import main
from northfinder.graph.io import LogWriter, read_log, read_metadata
from northfinder.graph.io.convert import ConvertError, ConvertOptions, convert_file

RATE = 200.0
DT = 1.0 / RATE


@pytest.fixture(scope="module")
def sim_log() -> ImuLog:
    """A 120 s navgrade reciprocating run at 200 Hz with encoder (seeded)."""
    from northfinder.sim import ImuErrors, simulate
    from tests.sim_cases import scenario

    return simulate(scenario("reciprocate", 120.0, ImuErrors.preset("navgrade", seed=7)))


_HEADINGS: dict[bool, tuple[float, float]] = {}


def original_heading(log: ImuLog, tmp: Path, interval_mean: bool) -> tuple[float, float]:
    """(heading, sigma) [rad] of the simulated log written as our MCAP and read back."""
    if interval_mean not in _HEADINGS:
        p = tmp / f"original_{interval_mean}.mcap"
        with LogWriter(p, site=log.site, t0_ns=log.t0_ns, interval_mean=interval_mean) as w:
            w.write_imu(log.t, log.omega_ib_b, log.f_ib_b)
        est = smooth_batch(read_log(p, use_encoder=False), NAVGRADE)
        _HEADINGS[interval_mean] = (est.heading, est.heading_sigma)
    return _HEADINGS[interval_mean]


def check_heading(out: Path, log: ImuLog, tmp: Path) -> None:
    """The converted log's smooth_batch heading is the original's within 0.05 sigma."""
    conv = read_log(out, use_encoder=False)
    h0, s0 = original_heading(log, tmp, conv.interval_mean)
    h = smooth_batch(conv, NAVGRADE).heading
    d = (h - h0 + np.pi) % (2 * np.pi) - np.pi
    assert abs(d) < 0.05 * s0, f"{d / s0:.3f} sigma"


def test_kalibr_csv(sim_log: ImuLog, tmp_path: Path) -> None:
    """Kalibr imu0.csv (ns stamps, rad/s, m/s^2, + an encoder column in deg) via the CLI:
    exact stamps and t0, instantaneous flag, site, encoder, heading."""
    src = tmp_path / "imu0.csv"
    ns = sim_log.t0_ns + np.round(sim_log.t * 1e9).astype(np.int64)
    with open(src, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["timestamp", "omega_x", "omega_y", "omega_z", "alpha_x", "alpha_y",
                    "alpha_z", "table_deg"])
        for k in range(sim_log.n):
            w.writerow([int(ns[k]), *map(repr, sim_log.omega_ib_b[k].tolist()),
                        *map(repr, sim_log.f_ib_b[k].tolist()),
                        repr(float(sim_log.theta_encoder[k] / DEG))])
    out = tmp_path / "kalibr.mcap"
    rc = main(["convert", str(src), "-o", str(out), "--format", "kalibr-csv", "--lat", "45",
               "--height", "50", "--encoder-column", "table_deg", "--encoder-unit", "deg",
               "--quiet"])
    assert rc == 0
    got = read_log(out)
    assert not got.interval_mean and got.t0_ns == sim_log.t0_ns
    np.testing.assert_allclose(got.t, sim_log.t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.omega_ib_b, sim_log.omega_ib_b)
    np.testing.assert_array_equal(got.f_ib_b, sim_log.f_ib_b)
    np.testing.assert_allclose(got.theta_encoder, sim_log.theta_encoder, rtol=1e-15, atol=1e-15)
    assert read_metadata(out)["northfinder.site"] == {"latitude_deg": 45.0, "height_m": 50.0}
    check_heading(out, sim_log, tmp_path)


def _psins_imu(log: ImuLog) -> np.ndarray:
    """PSINS imu = [wm vm t]: increments over each 1/RATE interval ending at t."""
    return np.column_stack([log.omega_ib_b * DT, log.f_ib_b * DT, log.t + DT])


def test_psins_mat(sim_log: ImuLog, tmp_path: Path) -> None:
    """PSINS .mat with --rate: interval means wm/dt, vm/dt back to round-off, and heading."""
    src = tmp_path / "psins.mat"
    scipy.io.savemat(src, {"imu": _psins_imu(sim_log), "ts": DT})
    out = tmp_path / "psins.mcap"
    got = convert_file(src, out, ConvertOptions("psins-mat", rate_hz=RATE, lat_deg=45.0))
    back = read_log(out)
    assert back.interval_mean and back.n == sim_log.n
    np.testing.assert_allclose(back.t, sim_log.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.omega_ib_b, sim_log.omega_ib_b, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(back.f_ib_b, sim_log.f_ib_b, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(got.f_ib_b, back.f_ib_b)
    check_heading(out, sim_log, tmp_path)


def test_psins_mat_without_rate_drops_first_row(sim_log: ImuLog, tmp_path: Path) -> None:
    """Without --rate the intervals are the t differences and row 0 (unknown interval) goes;
    an unnamed only 7-column array is found."""
    src = tmp_path / "psins_noname.mat"
    scipy.io.savemat(src, {"data": _psins_imu(sim_log)})
    got = convert_file(src, tmp_path / "o.mcap", ConvertOptions("psins-mat"))
    assert got.n == sim_log.n - 1
    np.testing.assert_allclose(got.omega_ib_b, sim_log.omega_ib_b[1:], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(got.t, sim_log.t[1:] - sim_log.t[1], rtol=0, atol=1e-9)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_psins_bin(dtype: str, sim_log: ImuLog, tmp_path: Path) -> None:
    """PSINS binfile rows (row-major 7 columns, float64 or float32) convert at the file's
    precision and give the original heading."""
    src = tmp_path / f"imu_{dtype}.bin"
    _psins_imu(sim_log).astype(dtype).tofile(src)
    out = tmp_path / f"bin_{dtype}.mcap"
    convert_file(src, out, ConvertOptions("psins-bin", rate_hz=RATE, lat_deg=45.0,
                                          bin_dtype=dtype))
    back = read_log(out)
    rtol = 1e-12 if dtype == "float64" else 2e-7
    np.testing.assert_allclose(back.t, sim_log.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.f_ib_b, sim_log.f_ib_b, rtol=rtol)
    np.testing.assert_allclose(back.omega_ib_b, sim_log.omega_ib_b, rtol=rtol, atol=1e-12)
    check_heading(out, sim_log, tmp_path)


def test_psins_bin_wrong_dtype_is_refused(sim_log: ImuLog, tmp_path: Path) -> None:
    """A float32 file read as float64 is refused with a hint, not converted to garbage."""
    src = tmp_path / "imu32.bin"
    _psins_imu(sim_log)[:1001].astype("float32").tofile(src)
    with pytest.raises(ConvertError, match="bin-dtype"):
        convert_file(src, tmp_path / "x.mcap", ConvertOptions("psins-bin", rate_hz=RATE))


def test_generic_csv(sim_log: ImuLog, tmp_path: Path) -> None:
    """A semicolon CSV in ms, deg/s and g with a column map converts to SI and the heading."""
    src = tmp_path / "lab.csv"
    data = np.column_stack([1000.0 * sim_log.t + 5000.0, sim_log.f_ib_b / G0,
                            sim_log.omega_ib_b / DEG])
    np.savetxt(src, data, delimiter=";", fmt="%.17g", comments="",
               header="time_ms;ax_g;ay_g;az_g;wx_dps;wy_dps;wz_dps")
    out = tmp_path / "lab.mcap"
    rc = main(["convert", str(src), "-o", str(out), "--format", "csv", "--lat", "45",
               "--columns", "t=time_ms,gx=wx_dps,gy=wy_dps,gz=wz_dps,ax=ax_g,ay=ay_g,az=az_g",
               "--time-unit", "ms", "--gyro-unit", "deg/s", "--accel-unit", "g",
               "--samples", "mean", "--quiet"])
    assert rc == 0
    back = read_log(out)
    assert back.interval_mean and back.t_encoder is None
    np.testing.assert_allclose(back.t, sim_log.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.omega_ib_b, sim_log.omega_ib_b, rtol=1e-14, atol=1e-20)
    np.testing.assert_allclose(back.f_ib_b, sim_log.f_ib_b, rtol=1e-14)
    check_heading(out, sim_log, tmp_path)


def test_generic_csv_increments(sim_log: ImuLog, tmp_path: Path) -> None:
    """CSV increments (rad, m/s) with --rate become interval means dtheta/dt, dv/dt."""
    src = tmp_path / "inc.csv"
    log = sim_log.slice_time(0.0, 5.0)
    np.savetxt(src, np.column_stack([log.t, log.omega_ib_b * DT, log.f_ib_b * DT]),
               delimiter=",", fmt="%.17g", comments="", header="t,a,b,c,d,e,f")
    cols = {"t": "t", "gx": "a", "gy": "b", "gz": "c", "ax": "d", "ay": "e", "az": "f"}
    got = convert_file(src, tmp_path / "inc.mcap", ConvertOptions(
        "csv", rate_hz=RATE, columns=cols, time_unit="s", gyro_unit="rad", accel_unit="m/s"))
    assert got.interval_mean and got.n == log.n
    np.testing.assert_allclose(got.f_ib_b, log.f_ib_b, rtol=1e-12)


COLS = "t=t,gx=a,gy=b,gz=c,ax=d,ay=e,az=f"


@pytest.mark.parametrize(("extra", "message"), [
    (["--format", "csv", "--columns", COLS, "--gyro-unit", "rad/s", "--accel-unit", "m/s^2",
      "--samples", "mean"], "needs --time-unit"),
    (["--format", "csv", "--columns", COLS, "--time-unit", "s", "--gyro-unit", "rad/s",
      "--accel-unit", "m/s^2"], "needs --samples"),
    (["--format", "csv", "--columns", "t=t,gx=a", "--time-unit", "s"], "lacks gy"),
    (["--format", "kalibr-csv", "--encoder-column", "x"], "needs --encoder-unit"),
    (["--format", "kalibr-csv", "--time-unit", "s"], "for --format csv"),
    (["--format", "kalibr-csv", "--rate", "100"], "--rate is for increment data"),
    (["--format", "kalibr-csv", "--lat", "95"], "outside"),
])
def test_cli_refuses_unstated_or_wrong_options(extra: list[str], message: str, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """Missing units / contradicting options: exit 2 and one line naming the option."""
    src = tmp_path / "in.csv"
    src.write_text("t,a,b,c,d,e,f\n0,0,0,0,0,0,9.8\n10000000,0,0,0,0,0,9.8\n")
    rc = main(["convert", str(src), "-o", str(tmp_path / "o.mcap"), *extra])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("northfinder: error: ") and err.count("\n") == 1
    assert message in err
    assert not (tmp_path / "o.mcap").exists()


def test_cli_refuses_to_overwrite_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    """-o naming the input file is refused and the input is left as it was."""
    src = tmp_path / "imu0.csv"
    text = "timestamp,wx,wy,wz,ax,ay,az\n1,0,0,0,0,0,9.8\n2,0,0,0,0,0,9.8\n"
    src.write_text(text)
    rc = main(["convert", str(src), "-o", str(tmp_path / "." / "imu0.csv"),
               "--format", "kalibr-csv"])
    assert rc == 2 and "it would overwrite the input file" in capsys.readouterr().err
    assert src.read_text() == text


def test_bad_rows_name_the_row(tmp_path: Path) -> None:
    """A non-numeric cell and a time step backwards are refused with their row number."""
    src = tmp_path / "imu0.csv"
    src.write_text("timestamp,wx,wy,wz,ax,ay,az\n1,0,0,0,0,0,9.8\n2,0,x,0,0,0,9.8\n")
    with pytest.raises(ConvertError, match="data row 2 column 'wy'"):
        convert_file(src, tmp_path / "o.mcap", ConvertOptions("kalibr-csv"))
    src.write_text("timestamp,wx,wy,wz,ax,ay,az\n2,0,0,0,0,0,9.8\n1,0,0,0,0,0,9.8\n")
    with pytest.raises(ConvertError, match="does not increase at data row 2"):
        convert_file(src, tmp_path / "o.mcap", ConvertOptions("kalibr-csv"))


def test_psins_rate_disagreeing_with_time_is_refused(sim_log: ImuLog, tmp_path: Path) -> None:
    """--rate that contradicts the time column (here a 100 Hz claim) is refused."""
    src = tmp_path / "p.mat"
    scipy.io.savemat(src, {"imu": _psins_imu(sim_log.slice_time(0, 1.0))})
    with pytest.raises(ConvertError, match="not 1/--rate"):
        convert_file(src, tmp_path / "o.mcap", ConvertOptions("psins-mat", rate_hz=100.0))


ROOT = Path(__file__).resolve().parents[1]


def _documented_commands() -> list[str]:
    text = (ROOT / "docs" / "formats.md").read_text()
    return [ln.strip() for ln in text.splitlines()
            if ln.strip().startswith("northfinder convert examples/data/")]


def test_docs_list_one_command_per_example_format() -> None:
    """docs/formats.md shows a convert command for each of the four example files."""
    cmds = _documented_commands()
    assert {c.split()[2] for c in cmds} == {
        "examples/data/imu0.csv", "examples/data/psins_imu.mat", "examples/data/psins_imu.bin",
        "examples/data/lab_imu.csv"}


@pytest.mark.parametrize("cmd", _documented_commands())
def test_documented_example_converts(cmd: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                     ) -> None:
    """Each command of docs/formats.md converts its example file to a 3000-row log at 45 deg
    whose heading is observable (the example shows the tool working, not the priors)."""
    monkeypatch.chdir(ROOT)
    argv = cmd.split()[1:]
    argv[argv.index("-o") + 1] = str(tmp_path / "out.mcap")
    assert main([*argv, "--quiet"]) == 0
    log = read_log(tmp_path / "out.mcap")
    assert log.n in (2999, 3000) and abs(log.rate_hz - 100.0) < 1e-6
    assert log.site["latitude_deg"] == 45.0
    # the table is level: the z accelerometer reads about +g in every format
    assert abs(np.mean(log.f_ib_b[:, 2]) - 9.806) < 0.01
    est = smooth_batch(log, NAVGRADE, lat_rad=np.deg2rad(45.0))
    assert est.observable["heading"], est.notes
    assert abs((np.rad2deg(est.heading) - 30.0 + 180) % 360 - 180) < 4 * np.rad2deg(
        est.heading_sigma)
