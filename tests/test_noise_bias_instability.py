"""Bias instability in the ``--imu`` noise file: read, validated, written by ``allan`` and
``calibrate``, echoed in the JSON, and used (bias prior and bias-segment step, factors.imu_noise)
so that the batch with bias segments keeps a heading NEES near 1 on a log with a flicker floor."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.imu_noise import FLICKER_FLOOR, NAVGRADE, ImuNoise
from northfinder.factors.units import DPH, UG
from northfinder.graph.cli.main import main


def test_datasheet_floor_becomes_b_and_sets_the_segment_step():
    """from_datasheet takes the Allan floor (deg/h, ug) and stores B = floor / 0.664; the step
    between segments is sqrt(K^2 T + 2 floor^2) and the bias prior sqrt(sigma^2 + B^2)."""
    n = ImuNoise.from_datasheet(0.002, 10.0, gyro_bias_rw_dphpsh=0.0005, accel_bias_rw_ugpsh=1.0,
                                gyro_bias_dph=0.01, accel_bias_ug=50.0,
                                gyro_bias_instability_dph=0.003, accel_bias_instability_ug=5.0)
    assert n.gyroscope_bias_instability == pytest.approx(0.003 * DPH / 0.66428, rel=1e-4)
    assert n.accelerometer_bias_instability * FLICKER_FLOOR == pytest.approx(5.0 * UG)
    g, a = n.bias_segment_sigmas(60.0)
    assert g == pytest.approx(math.sqrt(n.gyroscope_random_walk ** 2 * 60 + 2 * (0.003 * DPH) ** 2))
    assert a == pytest.approx(math.sqrt(n.accelerometer_random_walk ** 2 * 60
                                        + 2 * (5.0 * UG) ** 2))
    gp, ap = n.bias_prior_sigmas()
    assert gp == pytest.approx(math.hypot(0.01 * DPH, n.gyroscope_bias_instability))
    assert ap == pytest.approx(math.hypot(50 * UG, n.accelerometer_bias_instability))
    assert NAVGRADE.bias_segment_sigmas(60.0)[0] == pytest.approx(
        NAVGRADE.gyroscope_random_walk * math.sqrt(60.0))       # no figure: the random walk alone
    assert NAVGRADE.bias_prior_sigmas() == (NAVGRADE.gyroscope_bias_sigma,
                                            NAVGRADE.accelerometer_bias_sigma)


@pytest.mark.parametrize(("value", "msg"), [("'fast'", "gyroscope_bias_instability must be a "
                                                       "number"),
                                            ("-1.0e-7", "gyroscope_bias_instability = -1e-07 is "
                                                      "outside"),
                                            ("5.0", "outside 0-1"), ("true", "must be a number")])
def test_bad_instability_in_the_file_is_one_line(tmp_path, capsys, value, msg):
    """A non-number, negative or absurd (not SI) bias instability: one error line naming it."""
    imu = tmp_path / "imu.yaml"
    imu.write_text("gyroscope_noise_density: 1.0e-5\naccelerometer_noise_density: 1.0e-4\n"
                   f"gyroscope_bias_instability: {value}\n")
    log = tmp_path / "x.mcap"
    assert main(["simulate", "-o", str(log), "--duration", "20", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["smooth", str(log), "--imu", str(imu), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:") and msg in err[0], err


def test_file_is_read_echoed_and_carried_by_calibrate(tmp_path):
    """An imu.yaml with the figures: smooth's JSON echoes them under imu_noise, calibrate's file
    carries them at its top level, and that file read back as --imu gives the same noise."""
    imu = tmp_path / "imu.yaml"
    imu.write_text("gyroscope_noise_density: 5.8e-7\naccelerometer_noise_density: 1.0e-4\n"
                   "gyroscope_random_walk: 1.4e-9\naccelerometer_random_walk: 1.6e-7\n"
                   "gyroscope_bias_sigma: 4.8e-8\naccelerometer_bias_sigma: 4.9e-4\n"
                   "gyroscope_bias_instability: 2.0e-8\naccelerometer_bias_instability: 3.0e-5\n")
    noise = ImuNoise.from_yaml(imu)
    assert (noise.gyroscope_bias_instability, noise.accelerometer_bias_instability) == (2e-8, 3e-5)
    log, out, cal = tmp_path / "x.mcap", tmp_path / "e.json", tmp_path / "cal.yaml"
    assert main(["simulate", "-o", str(log), "--duration", "60", "--quiet"]) == 0
    assert main(["smooth", str(log), "--imu", str(imu), "--json", str(out), "--quiet"]) == 0
    echo = json.loads(out.read_text())["imu_noise"]
    assert echo["gyroscope_bias_instability"] == 2e-8
    assert echo["accelerometer_bias_instability"] == 3e-5
    assert main(["calibrate", str(log), "--imu", str(imu), "-o", str(cal), "--quiet"]) == 0
    back = ImuNoise.from_yaml(cal)
    assert back.gyroscope_bias_instability == pytest.approx(2e-8)
    assert back.accelerometer_bias_instability == pytest.approx(3e-5)


def test_allan_writes_the_figure_that_smooth_reads(tmp_path):
    """allan -o: the imu.yaml's bias instabilities are its JSON's (B = floor / 0.664), and
    ImuNoise.from_yaml reads them."""
    log, y, j = tmp_path / "s.mcap", tmp_path / "imu.yaml", tmp_path / "a.json"
    assert main(["simulate", "-o", str(log), "--profile", "dwell", "--duration", "300",
                 "--imu", "navgrade", "--seed", "4", "--quiet"]) == 0
    assert main(["allan", str(log), "-o", str(y), "--json", str(j), "--quiet"]) == 0
    k = json.loads(j.read_text())["kalibr"]
    noise = ImuNoise.from_yaml(y)
    assert noise.gyroscope_bias_instability == pytest.approx(k["gyroscope_bias_instability"],
                                                             rel=1e-5)
    assert noise.accelerometer_bias_instability == pytest.approx(
        k["accelerometer_bias_instability"], rel=1e-5)
    assert noise.gyroscope_bias_instability > 0


FLOOR_G, FLOOR_A = 0.15 * DPH, 30.0 * UG     # Allan floors of the simulated flicker


def _heading_z(seed: int, noise: ImuNoise, segment_s: float | None) -> float:
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.model import ModelOptions
    from northfinder.graph.results import heading_error
    from northfinder.sim import ImuErrors, simulate
    from northfinder.sim.sensor_errors import SensorErrors
    from tests.sim_cases import scenario

    sc = replace(scenario("indexed", 300.0, ImuErrors.preset("navgrade", seed=seed), seed=seed),
                 sensor=SensorErrors(gyro_bias_instability=(FLOOR_G,) * 3,
                                     accel_bias_instability=(FLOOR_A,) * 3))
    est = smooth_batch(simulate(sc), noise, ModelOptions(bias_segment_s=segment_s),
                       lat_rad=sc.latitude_rad)
    return heading_error(est.heading, sc.heading_rad) / est.heading_sigma


@pytest.mark.slow
def test_bias_segments_with_the_instability_keep_heading_nees_near_one():
    """300 s indexed navgrade logs with a 0.15 deg/h gyro flicker floor (sim.bias_instability),
    4 seeds: with the floor in the noise file and 10-s bias segments the heading NEES is within
    [0.2, 2.5] (chi2(4)/4: 95 % in [0.12, 2.8]); the constant-bias model with the file's noise
    minus the figure is far off (NEES > 5; measured 25)."""
    with_b = replace(NAVGRADE, gyroscope_bias_instability=FLOOR_G / FLICKER_FLOOR,
                     accelerometer_bias_instability=FLOOR_A / FLICKER_FLOOR)
    z_seg = np.array([_heading_z(s, with_b, 10.0) for s in range(4)])
    z_const = np.array([_heading_z(s, NAVGRADE, None) for s in range(4)])
    assert 0.2 < float(np.mean(z_seg ** 2)) < 2.5, z_seg
    assert float(np.mean(z_const ** 2)) > 5.0, z_const
