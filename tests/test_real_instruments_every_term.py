"""Every-term real-instrument logs (benchmarks.real_instruments --every-term) and fg-window."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from northfinder.benchmarks import common as C
from northfinder.benchmarks import real_instruments as RI
from northfinder.factors.units import ARCSEC, DEG, DPH, G0, UG


@pytest.mark.parametrize("seed", range(4))
def test_every_term_draws_stay_within_the_stated_sizes(seed):
    """Each seed's every-term instrument has a base settling of 0.1-0.5 deg with 10-40 min,
    a thermal cycle within 20 arcsec, counts, warm-up and bias instability within the sizes,
    no dither unless asked, and the installation draws of the plain option unchanged."""
    sc, _ = RI.make_scenario("reciprocating", seed, 5.0, 1.0, True, every_term=True)
    plain, _ = RI.make_scenario("reciprocating", seed, 5.0, 1.0, True)
    ins, se = sc.installation, sc.sensor
    assert 0.1 * DEG <= math.hypot(*ins.base_settle_rad) <= 0.5 * DEG
    assert 600.0 <= ins.base_settle_time_s <= 2400.0
    assert 0 < max(map(abs, ins.base_tilt_amplitude_rad)) <= 20.0 * ARCSEC
    assert 1800.0 <= ins.base_tilt_period_s <= 7200.0
    assert 0.05 * ARCSEC <= se.angle_quantum_rad <= 0.1 * ARCSEC
    assert 0.5 * 125e-6 * G0 * 0.999 <= se.velocity_quantum_mps <= 125e-6 * G0 * 1.001
    assert 0 < max(map(abs, se.gyro_warmup)) <= 0.02 * DPH
    assert 0 < max(map(abs, se.accel_warmup)) <= 20.0 * UG
    assert 600.0 <= se.warmup_time_s <= 1200.0
    assert min(se.gyro_bias_instability) > 0 and min(se.accel_bias_instability) > 0
    assert max(se.gyro_dither_amplitude_rad) == 0.0
    assert ins.mount_tilt_rad == plain.installation.mount_tilt_rad
    assert plain.installation.base_settle_rad == (0.0, 0.0) and plain.sensor.angle_quantum_rad == 0
    two, _ = RI.make_scenario("reciprocating", seed, 5.0, 2.0, True, every_term=True,
                              dither_arcsec=0.5)
    assert math.hypot(*two.installation.base_settle_rad) == pytest.approx(
        2.0 * math.hypot(*ins.base_settle_rad))
    assert 0.5 * ARCSEC <= min(two.sensor.gyro_dither_amplitude_rad) <= 1.0 * ARCSEC


def test_every_term_log_has_counts_and_a_settling_base():
    """The simulated log's gyro and accelerometer readings are whole multiples of the drawn
    counts, and on a table at rest the accelerometers' level moves by g x the drawn settling
    (truth: sim.installation.base_tilt) between the first and the last 20 s of 240 s."""
    from northfinder.sim import simulate
    from northfinder.sim.profiles import dwell

    sc, _ = RI.make_scenario("reciprocating", 3, 240.0, 1.0, False, every_term=True)
    sc = replace(sc, profile=dwell(240.0))
    log = simulate(sc)
    dt = 1.0 / log.rate_hz
    for y, q in ((log.omega_ib_b, sc.sensor.angle_quantum_rad),
                 (log.f_ib_b, sc.sensor.velocity_quantum_mps)):
        n = y * dt / q
        assert np.max(np.abs(n - np.round(n))) < 1e-6
        assert len(np.unique(np.round(n[:, 0]))) >= 2     # not all one count
    # tilt about base x, y -> f_y, f_x of a level case (signs as conventions: f = -g tilt)
    (dx, _, _), (dy, _, _) = sc.installation.base_tilt(np.array([10.0, 230.0]))
    first, last = log.t < 20.0, log.t >= 220.0
    df = log.f_ib_b[last].mean(axis=0) - log.f_ib_b[first].mean(axis=0)
    change = G0 * math.hypot(dx[1] - dx[0], dy[1] - dy[0])
    assert change > 1e-3                                   # 0.1 deg x (1 - e^-0.1) at least
    assert math.hypot(df[0], df[1]) == pytest.approx(change, rel=0.1)
    # the same seed without the option: no counts, a fixed base
    plain, _ = RI.make_scenario("reciprocating", 3, 240.0, 1.0, False)
    log0 = simulate(replace(plain, profile=dwell(240.0)))
    n0 = log0.omega_ib_b * dt / sc.sensor.angle_quantum_rad
    assert np.max(np.abs(n0 - np.round(n0))) > 0.1
    d0 = log0.f_ib_b[last].mean(axis=0) - log0.f_ib_b[first].mean(axis=0)
    assert math.hypot(d0[0], d0[1]) < 0.1 * change


def test_window_criteria_flag_a_sigma_off_by_more_than_5_percent():
    """The window's two criteria are met at |ratio - 1| <= 5 % and NEES in band, and MISSED at
    6 % or a NEES out of its band; absent without a window row."""
    def rows(dev: float, nees_ok: bool = True):
        base = {"config": "c", "ok": 6, "runs": 6, "chi2_min": 1.0, "chi2_max": 1.0,
                "untrusted": 0, "nees": 1.0, "nees_lo": 0.2, "nees_hi": 2.4, "nees_ok": True,
                "rmse_over_crb": 1.0, "rmse_arcsec": 50.0, "r1_nrms": 1.0, "r2_nrms": 1.0,
                "ba_nrms": [1.0] * 3, "err_by_seed": {str(i): 50.0 for i in range(6)}}
        win = {**base, "method": "fg-window", "sigma_dev_max": dev, "sigma_dev_median": dev,
               "sigma_ratio_n": 6, "nees_ok": nees_ok, "nees": 1.0 if nees_ok else 4.0}
        return [{**base, "method": "fg-smooth"}, win]

    def got(rs):
        return {c["criterion"]: c["met"] for c in RI.criteria(rs, "fg-smooth")}

    assert got(rows(0.05))["window σ within 5 %"] and got(rows(0.05))["window NEES in band"]
    assert not got(rows(0.06))["window σ within 5 %"]
    assert not got(rows(0.01, nees_ok=False))["window NEES in band"]
    assert "window σ within 5 %" not in got(rows(0.01)[:1])


def test_window_record_has_its_sigma_ratio_to_the_batch(tmp_path, monkeypatch):
    """A 150-s every-term log run by the command line with fg-smooth and fg-window: the window's
    record holds sigma_ratio = its heading sigma / the batch's on the same log, and the markdown
    has the window table and its criteria."""
    monkeypatch.setattr(RI, "JUDGED", RI.JUDGED)   # main's --judge sets the module's judge
    rc = RI.main(["--seeds", "1", "--minutes", "2.5", "--profiles", "reciprocating",
                  "--scales", "1", "--encoder", "yes", "--methods", "fg-smooth,fg-window",
                  "--judge", "fg-smooth", "--every-term", "--out", str(tmp_path)])
    assert rc == 0
    d = json.loads((tmp_path / "real_instruments.json").read_text())
    by = {r["method"]: r for r in d["records"]}
    assert by["fg-window"]["ok"] and by["fg-smooth"]["ok"], by
    assert by["fg-window"]["every_term"] is True
    assert by["fg-window"]["sigma_ratio"] == pytest.approx(
        by["fg-window"]["heading_sigma_rad"] / by["fg-smooth"]["heading_sigma_rad"], rel=1e-12)
    assert "sigma_ratio" not in by["fg-smooth"]
    md = (tmp_path / "real_instruments.md").read_text()
    assert "The window (fg-window" in md and "window σ within 5 %" in md
    assert C.cli_main(RI.main, ["--dither-arcsec", "0.5"]) == 2          # needs --every-term
    assert C.cli_main(RI.main, ["--every-term", "--scales", "3"]) == 2   # settling over 1 deg


def test_summary_counts_the_runs_whose_moving_base_the_data_turned_on():
    """summarise counts per row the records with graph.noise_fit's moving-base note (0 of a
    run without it), so the window table can set the window's choice beside the batch's."""
    def rec(seed: int, notes: list[str]) -> dict:
        return {"profile": "reciprocating", "encoder": True, "scale": 1.0, "seed": seed,
                "method": "fg-smooth", "ok": True, "heading_err_rad": 1e-5,
                "heading_sigma_rad": 1e-5, "chi2_per_dof": 1.0, "untrusted": False,
                "notes": notes, "r1_z": 0.0, "r2_z": 0.0, "r1_err_m": 0.0, "r2_err_m": 0.0,
                "accel_bias_z": [0.0] * 3, "accel_bias_err_mps2": [0.0] * 3, "runtime_s": 1.0}

    rows = RI.summarise([rec(0, [f"{RI.MOVING_BASE_ON}: the residuals drift"]),
                         rec(1, ["noise levels estimated from the log"]), rec(2, [])], {})
    assert rows[0]["moving_base_on"] == 1 and rows[0]["ok"] == 3


def test_without_leaves_the_named_terms_out_and_keeps_the_rest():
    """`--without velocity_quantum_mps,base_settle_arcsec` zeroes those draws of a seed and
    leaves every other every-term draw as it was; an unknown key is refused in words."""
    sc, _ = RI.make_scenario("reciprocating", 2, 5.0, 1.0, True, every_term=True)
    wo, _ = RI.make_scenario("reciprocating", 2, 5.0, 1.0, True, every_term=True,
                             without=("velocity_quantum_mps", "base_settle_arcsec"))
    assert sc.sensor.velocity_quantum_mps > 0 and wo.sensor.velocity_quantum_mps == 0
    assert any(sc.installation.base_settle_rad) and wo.installation.base_settle_rad == (0.0, 0.0)
    assert wo.sensor.angle_quantum_rad == sc.sensor.angle_quantum_rad > 0
    with pytest.raises(ValueError, match="--without takes every-term keys"):
        RI._settings(RI._parser().parse_args(["--every-term", "--without", "no_such_term"]))


@pytest.mark.slow
def test_the_bias_walk_follows_a_drift_not_the_counts_misfit():
    """On an every-term constant-rate log (seed 4, encoder) the coarse counts make the model
    misfit ~2 000x; once the levels are fitted to the log that misfit no longer turns the bias
    walk on by itself, while the drift that shows only after the noise fit does: the walk's
    note names the drift, none blames the constant bias, and no 'not to be trusted'."""
    from northfinder.graph.inputs import latitude_rad, model_options, resolve_noise
    from northfinder.graph.noise_fit import smooth_adaptive
    from northfinder.sim import simulate

    sc, _ = RI.make_scenario("constant", 4, 600.0, 1.0, True, every_term=True)
    log = simulate(sc)
    site_noise, _, _ = resolve_noise(None, log.site)
    fit = smooth_adaptive(log, site_noise, model_options(motion_log=log, tilt_log=log,
                                                         rate_hz=log.rate_hz),
                          lat_rad=latitude_rad(None, log.site))
    notes = fit.estimate.notes
    assert fit.estimate.extra["noise"]["chi2_per_dof_before"] > 100.0
    walk = [n for n in notes if n.startswith("bias random walk turned on")]
    assert walk and "the residuals drift" in walk[0], notes
    assert not any("constant bias misfits" in n for n in notes)
    assert not any("not to be trusted" in n for n in notes), notes
