"""The moving base (factors.base_motion) in the batch on simulated tilting bases: the heading
within 3 sigma and chi2/dof near 1 where the fixed base is many sigma off, a small Monte Carlo
for the heading NEES, the JSON report of the tilt, and the noise file's base tilt figure."""
from __future__ import annotations

import json

import numpy as np
import pytest

from northfinder.factors.base_motion import BaseMotion
from northfinder.factors.imu_noise import NAVGRADE, ImuNoise
from northfinder.factors.units import ARCSEC_PER_SQRT_H
from northfinder.graph.model import ModelOptions, base_motion_of

#: the issue's scenario: a nav-FOG whose base tilts 480 / 180 arcsec/h, 34.25 deg latitude
SCENARIO = """lat = 34.25
duration = {duration}
rate = 100
profile = "{profile}"
seed = {seed}
heading = {heading}
[instrument]
preset = "nav-fog"
base_tilt_rate_arcsec_per_h = [480, 180]
"""


def _run(tmp_path, profile: str, encoder: bool, *smooth_args: str, duration: float = 1800.0,
         seed: int = 1, heading: float = 30.0) -> tuple[dict, float]:
    """Simulate the scenario and smooth it through the CLI; (JSON, true heading [deg])."""
    from northfinder.graph.cli.main import main

    toml = tmp_path / f"{profile}{seed}.toml"
    toml.write_text(SCENARIO.format(duration=duration, profile=profile, seed=seed,
                                    heading=heading))
    log = tmp_path / f"{profile}{seed}{int(encoder)}.mcap"
    if not log.exists():
        args = ["simulate", "--scenario", str(toml), "-o", str(log), "--quiet"]
        assert main(args + ([] if encoder else ["--no-encoder"])) == 0
    # the log's own noise model, named: the run tests the moving base alone, not the noise fit
    # from the log (whose whiteness check flags the nav-FOG sensors' bias instability, which
    # the simulator's site metadata leaves out)
    imu = tmp_path / f"{log.stem}.imu.yaml"
    if not imu.exists():
        import yaml

        from northfinder.graph.io import read_log

        imu.write_text(yaml.safe_dump(dict(read_log(str(log)).site["imu"])))
    out = tmp_path / f"{log.stem}{len(smooth_args)}.json"
    assert main(["smooth", str(log), "--imu", str(imu), *smooth_args, "--json", str(out),
                 "--quiet"]) == 0
    return json.loads(out.read_text()), heading


def _heading_error_sigma(d: dict, truth_deg: float) -> float:
    err = (d["heading_deg"] - truth_deg + 180.0) % 360.0 - 180.0
    return err / d["heading_sigma_deg"]


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["dwell", "reciprocate"])
@pytest.mark.parametrize("encoder", [True, False], ids=["encoder", "no-encoder"])
def test_tilting_base_heading_within_3_sigma_where_the_fixed_base_fails(tmp_path, profile,
                                                                        encoder):
    """30 min of nav-FOG at 100 Hz on a base tilting 480 / 180 arcsec/h: smooth --moving-base
    (on the turning table with the extended model, which the nav-FOG's installation errors
    need) is within 3 sigma with chi2/dof in [0.8, 1.3] and reports the tilt change (0.071 deg
    true) within 30 %; the fixed base with a rigid axis (``--fixed-base --tilt-arcsec 0.01``) is
    more than 3 sigma off; the default is within 3 sigma: at rest with the tilt free at each
    keyframe, turning with the moving base the data turned on."""
    model = ("--model", "extended") if profile != "dwell" else ("--model", "basic")
    d, truth = _run(tmp_path, profile, encoder, "--moving-base", *model)
    z = _heading_error_sigma(d, truth)
    assert abs(z) < 3.0, z
    assert 0.8 <= d["chi2_per_dof"] <= 1.3
    bm = d["base_motion"]
    true_change = np.hypot(480.0, 180.0) * 0.5 / 3600.0
    assert bm["total_tilt_change_deg"] == pytest.approx(true_change, rel=0.3)
    # no misfit or convergence note; the noise fit's whiteness check still flags the nav-FOG
    # sensors' bias instability, which the simulator's site metadata leaves out (a known gap
    # between the simulator's metadata and its sensors, not the moving base's)
    assert not any("not to be trusted" in n and "drift after the noise fit" not in n
                   for n in d["notes"])
    f, _ = _run(tmp_path, profile, encoder, *model, "--fixed-base", "--tilt-arcsec", "0.01")
    assert abs(_heading_error_sigma(f, truth)) > 3.0
    g, _ = _run(tmp_path, profile, encoder, *model)   # the default
    assert abs(_heading_error_sigma(g, truth)) < 3.0
    if profile == "dwell":
        assert g["tilt_choice"]
    else:   # the data turn the moving base on
        assert any(n.startswith("moving base turned on") for n in g["notes"]), g["notes"]
        assert g["base_motion"]["significant"]


def test_default_keeps_a_still_base_fixed(tmp_path):
    """Plain smooth on 10 min of reciprocating nav-FOG whose base does not tilt: the moving
    base is not turned on (no note, no base_motion in the JSON)."""
    from northfinder.graph.cli.main import main

    log, out = tmp_path / "still.mcap", tmp_path / "still.json"
    assert main(["simulate", "-o", str(log), "--instrument", "nav-fog", "--duration", "600",
                 "--rate", "100", "--lat", "34.25", "--quiet"]) == 0
    assert main(["smooth", str(log), "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert not any(n.startswith("moving base turned on") for n in d["notes"])
    assert "base_motion" not in d


@pytest.mark.slow
def test_tilting_base_heading_nees_in_its_band(tmp_path):
    """10 seeds of 10 min reciprocating with an encoder on the tilting base (extended model):
    the heading NEES (mean of z^2) inside its 95 % chi2 band for 10 draws (0.33-2.05)."""
    z = [_heading_error_sigma(_run(tmp_path, "reciprocate", True, "--moving-base",
                                   "--extended-model",
                                   duration=600.0, seed=s, heading=30.0 + 17.0 * s)[0],
                              30.0 + 17.0 * s)
         for s in range(10)]
    nees = float(np.mean(np.square(z)))
    assert 0.33 < nees < 2.05, (nees, z)


def test_noise_file_base_tilt_figure_sets_the_prior(tmp_path):
    """``base_tilt_random_walk_arcsec_per_sqrt_h`` in the IMU file sets the moving base's
    random walk (SI key too); absent, the lab-pier default stays; both keys is an error."""
    p = tmp_path / "imu.yaml"
    p.write_text("gyroscope_noise_density: 1.0e-6\naccelerometer_noise_density: 1.0e-4\n"
                 "base_tilt_random_walk_arcsec_per_sqrt_h: 300\n")
    noise = ImuNoise.from_yaml(p)
    assert noise.base_tilt_random_walk == pytest.approx(300 * ARCSEC_PER_SQRT_H)
    moving = ModelOptions(base_motion=BaseMotion())
    bm = base_motion_of(noise, moving)
    assert bm is not None and bm.tilt_random_walk == pytest.approx(300 * ARCSEC_PER_SQRT_H)
    assert base_motion_of(NAVGRADE, moving) == BaseMotion()
    assert base_motion_of(noise, ModelOptions(base_motion=None)) is None
    p.write_text("gyroscope_noise_density: 1.0e-6\naccelerometer_noise_density: 1.0e-4\n"
                 "base_tilt_random_walk: 1.0e-5\nbase_tilt_random_walk_arcsec_per_sqrt_h: 300\n")
    with pytest.raises(ValueError, match="not both"):
        ImuNoise.from_yaml(p)


def test_fixed_base_flag_reaches_the_model(tmp_path):
    """``--moving-base`` gives ModelOptions(base_motion=BaseMotion()); the default (and
    ``--fixed-base``) keeps the base fixed; the JSON of a short log holds the tilt report with
    per-knot times and sigmas."""
    import argparse

    from northfinder.graph.cli.options import add_model_arguments, model_options_from_args

    p = argparse.ArgumentParser()
    add_model_arguments(p)
    p.add_argument("--no-encoder", action="store_true")

    class _Log:
        rate_hz = 100.0

    def opts(*a: str):   # the model and wobble named: no log motion to choose them from
        return model_options_from_args(p.parse_args(["--model", "basic", "--tilt-arcsec", "0.01",
                                                     *a]), _Log())

    assert opts("--fixed-base").base_motion is None and opts().base_motion is None
    assert opts("--moving-base").base_motion == BaseMotion()
    d, _ = _run(tmp_path, "reciprocate", True, "--moving-base", duration=180.0)
    bm = d["base_motion"]
    n = len(bm["t_s"])
    assert n == len(bm["tilt_x_rad"]) == len(bm["tilt_y_rad"]) == len(bm["tilt_sigma_rad"]) >= 4
    assert bm["t_s"][0] == 0.0 and bm["knot_s"] == 60.0
    assert bm["tilt_x_rad"][0] == pytest.approx(0.0, abs=1e-5)   # the gauge
    assert all(s > 0 for s in bm["tilt_sigma_rad"][1:])
    assert 0.0 <= bm["total_tilt_change_deg"] < 0.05   # 0.025 deg true over 3 min


SETTLING = """lat = 34.25
duration = 600
rate = 100
profile = "reciprocate"
seed = 3
heading = 40.0
[instrument]
preset = "nav-fog"
base_settle_arcsec = [900, -500]
base_settle_time_min = 20
"""


def test_a_settling_base_on_a_turning_table_turns_the_moving_base_on(tmp_path):
    """10 min of reciprocating nav-FOG on a base settling 0.29 deg (20 min time constant):
    the fixed base absorbs it with no note and is more than 3 sigma off (`--fixed-base`), so
    plain smooth tries the moving base on a turning table whatever the residuals say: it is
    turned on, and the heading is within 3 sigma."""
    from northfinder.graph.cli.main import main

    toml, log = tmp_path / "settle.toml", tmp_path / "settle.mcap"
    toml.write_text(SETTLING)
    assert main(["simulate", "--scenario", str(toml), "-o", str(log), "--quiet"]) == 0
    runs = {}
    for name, extra in (("default", []), ("fixed", ["--fixed-base"])):
        out = tmp_path / f"{name}.json"
        assert main(["smooth", str(log), *extra, "--json", str(out), "--quiet"]) == 0
        runs[name] = json.loads(out.read_text())
    d, f = runs["default"], runs["fixed"]
    assert any(n.startswith("moving base turned on") for n in d["notes"]), d["notes"]
    assert abs(_heading_error_sigma(d, 40.0)) < 3.0
    assert abs(_heading_error_sigma(f, 40.0)) > 3.0
    assert not any("not to be trusted" in n for n in f["notes"])   # the fixed base says nothing


def test_the_moving_base_started_from_the_fixed_solution_reaches_the_same_minimum(tmp_path):
    """The moving-base trial starts from the fixed solution (zero tilt appended) instead of a
    new coarse start: on the settling log it reaches the from-scratch minimum (heading within
    0.01 sigma, its sigma within 1e-3; the error within 0.5 %: the blocks' lever terms are
    linearised where each run left them) and skips the coarse start."""
    import dataclasses
    import math

    from northfinder.factors.base_motion import BaseMotion
    from northfinder.graph import batch
    from northfinder.graph.cli.main import main
    from northfinder.graph.inputs import model_options
    from northfinder.graph.io import read_log

    toml, path = tmp_path / "settle.toml", tmp_path / "settle.mcap"
    toml.write_text(SETTLING)
    assert main(["simulate", "--scenario", str(toml), "-o", str(path), "--quiet"]) == 0
    log = read_log(str(path))
    noise = ImuNoise.from_dict(dict(log.site["imu"]))
    opts = model_options(motion_log=log, tilt_log=log)
    lat = math.radians(34.25)
    fixed = batch.solve(log, noise, opts, lat_rad=lat)
    moving = dataclasses.replace(opts, base_motion=BaseMotion())
    scratch = batch.solve(log, noise, moving, lat_rad=lat)
    warm = batch.solve(log, noise, moving, lat_rad=lat, start=fixed)
    assert warm.timing_s["coarse"] < 0.5 * scratch.timing_s["coarse"]
    assert warm.error == pytest.approx(scratch.error, rel=5e-3)
    est = batch.estimate_from_solution(log, noise, moving, scratch, lat, 0.0, "fg-batch")
    hw = batch.estimate_from_solution(log, noise, moving, warm, lat, 0.0, "fg-batch")
    assert abs(hw.heading - est.heading) < 0.01 * est.heading_sigma, (hw.heading, est.heading)
    assert hw.heading_sigma == pytest.approx(est.heading_sigma, rel=1e-3)


def _still_log(tmp_path):
    """15 min reciprocating on a still base with the default instrument (white noise, constant
    biases: a nav-FOG's bias instability is a drift the spline takes a part of, and the models
    are then not nested); (log, its noise model)."""
    from northfinder.graph.cli.main import main
    from northfinder.graph.io import read_log

    toml, path = tmp_path / "still.toml", tmp_path / "still.mcap"
    toml.write_text(SCENARIO.format(duration=900, profile="reciprocate", seed=3, heading=30.0)
                    .split("[instrument]")[0])
    assert main(["simulate", "--scenario", str(toml), "-o", str(path), "--quiet"]) == 0
    log = read_log(str(path))
    return log, ImuNoise.from_dict(dict(log.site["imu"]))


def test_the_likelihood_ratio_compares_every_rows_total(tmp_path):
    """The moving-base trial's gain compares ``Solution.chi2`` (compressed residual plus what
    the block compression set aside): on a still base, where the models are nested, it is
    about the spline's n coefficients (inside n -+ 5 sqrt(2 n)); and the two parts of one
    solution add up to the whitened sum over every sample that ``chi2_per_dof`` reports."""
    import dataclasses
    import math

    from northfinder.graph import batch
    from northfinder.graph.inputs import model_options

    log, noise = _still_log(tmp_path)
    opts = model_options(motion_log=log, tilt_log=log)
    lat = math.radians(34.25)
    fixed = batch.solve(log, noise, opts, lat_rad=lat)
    trial = batch.solve(log, noise, dataclasses.replace(opts, base_motion=BaseMotion()),
                        lat_rad=lat, start=fixed)
    n = trial.built.stack.tilt.n_coef * trial.built.stack.tilt.dim
    gain = fixed.chi2 - trial.chi2
    assert abs(gain - n) < 5.0 * math.sqrt(2.0 * n), (gain, n)
    assert fixed.chi2 == pytest.approx(2.0 * fixed.error + fixed.built.rest_chi2)
    # the score test predicts that gain from the fixed solution with one linearisation
    from northfinder.graph.noise_fit import score_gain

    score, n_score = score_gain(log, noise, dataclasses.replace(opts, base_motion=BaseMotion()),
                                fixed)
    assert n_score == n
    assert abs(score - gain) < max(2.0, 0.05 * gain), (score, gain)


def test_a_still_base_is_screened_without_the_trial(tmp_path, monkeypatch):
    """Plain smooth on a still base runs no moving-base solve: the score test keeps it below
    the screen (the trial would cost more than the fixed solve), and the base stays fixed."""
    import math

    from northfinder.graph import noise_fit
    from northfinder.graph.inputs import model_options

    log, noise = _still_log(tmp_path)
    solved = []
    real_solve = noise_fit.solve

    def counting(lg, nz, opts, **kw):
        solved.append(opts.base_motion is not None)
        return real_solve(lg, nz, opts, **kw)

    monkeypatch.setattr(noise_fit, "solve", counting)
    fit = noise_fit.smooth_adaptive(log, noise, model_options(motion_log=log, tilt_log=log),
                                    lat_rad=math.radians(34.25))
    assert solved and not any(solved), solved
    assert fit.opts.base_motion is None


@pytest.mark.slow
def test_the_window_head_sees_a_settling_base_under_coarse_counts():
    """The window decides its base model on the log's first 300 s (graph.noise_fit.
    noise_from_head). Under coarse accelerometer counts (the noise model ~2 500x too small in
    chi2) the every-term Monte Carlo's indexed-4 seed-5 head made the spline look worse
    (compressed errors, unscaled); tested at the log's noise levels with every row's total,
    the settling base is found and the moving base is turned on."""
    from northfinder.benchmarks.real_instruments import make_scenario
    from northfinder.graph.inputs import latitude_rad, model_options, resolve_noise
    from northfinder.graph.noise_fit import noise_from_head
    from northfinder.sim import simulate

    sc, _ = make_scenario("indexed-4", 5, 600.0, 1.0, True, every_term=True)
    log = simulate(sc)
    head = log.slice_time(float(log.t[0]), float(log.t[0]) + 300.0)
    site_noise, _, _ = resolve_noise(None, log.site)
    opts = model_options(motion_log=head, tilt_log=head, rate_hz=head.rate_hz)
    _, chosen, said = noise_from_head(head, site_noise, opts,
                                      lat_rad=latitude_rad(None, log.site))
    assert chosen.base_motion is not None, said
    assert any(n.startswith("moving base turned on from the log's first 300 s") for n in said)
