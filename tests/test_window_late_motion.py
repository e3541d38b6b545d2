"""The sliding window and a base that starts to move after its first minutes: the head's batch
sees a still base, the whole log's residuals or misfit show the motion, and the window runs
again with the moving base where the likelihood ratio asks for it; a still log runs once."""
from __future__ import annotations

import json

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph.misfit import white_band, whiteness
from tests.test_moving_base_batch import SETTLING

#: 15 min of reciprocating nav-FOG, encoder, on a base that starts settling 0.29 deg (10 min
#: time constant) at 6 min: the window's first 300 s are still
LATE = SETTLING.replace("duration = 600", "duration = 900").replace(
    "base_settle_time_min = 20\n", "base_settle_time_min = 10\nbase_settle_start_min = 6\n")

#: 10 min of reciprocating nav-FOG on a still base; its biases' random walk and instability
#: (flicker) drift enough in 10 min for the residuals to show it (``NO_WALK`` turns both off)
STILL = """lat = 34.25
duration = 600
rate = 100
profile = "reciprocate"
seed = 4
heading = 40.0
[instrument]
preset = "nav-fog"
"""
NO_WALK = ("accel_bias_rw_ugpsh = 0.0\ngyro_bias_rw_dphpsh = 0.0\n"
           "accel_bias_instability_ug = 0.0\ngyro_bias_instability_dph = 0.0\n")


def _simulate(tmp_path, text: str, name: str):
    from northfinder.graph.cli.main import main

    toml, log = tmp_path / f"{name}.toml", tmp_path / f"{name}.mcap"
    toml.write_text(text)
    assert main(["simulate", "--scenario", str(toml), "-o", str(log), "--quiet"]) == 0
    return log


def _z(d: dict, truth_deg: float = 40.0) -> float:
    err = (d["heading_deg"] - truth_deg + 180.0) % 360.0 - 180.0
    return err / d["heading_sigma_deg"]


def test_a_base_that_starts_settling_after_the_head_turns_the_moving_base_on(tmp_path):
    """`smooth --window 60` on a base that starts settling at 6 min: the head keeps the base
    fixed, the whole log asks for the moving base, the window runs again with it (a note says
    so) and is within 3 sigma; with `--fixed-base` the same window is more than 5 sigma off."""
    from northfinder.graph.cli.main import main

    log = _simulate(tmp_path, LATE, "late")
    runs = {}
    for name, extra in (("default", []), ("fixed", ["--fixed-base"])):
        out = tmp_path / f"{name}.json"
        assert main(["smooth", str(log), "--window", "60", *extra, "--json", str(out),
                     "--quiet"]) == 0
        runs[name] = json.loads(out.read_text())
    d, f = runs["default"], runs["fixed"]
    assert any(n.startswith("moving base turned on over the whole log") for n in d["notes"]), \
        d["notes"]
    assert abs(_z(d)) < 3.0, _z(d)
    assert abs(_z(f)) > 5.0, _z(f)
    assert not any("moving base" in n for n in f["notes"])


def _counted_window_run(monkeypatch, log):
    """api.window_run on ``log`` and how many times smooth_window ran."""
    import northfinder.graph.window as window
    from northfinder import api

    calls = []
    real = window.smooth_window

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(window, "smooth_window", counting)
    return api.window_run(log, window_s=60.0), len(calls)


def test_a_still_turning_log_with_constant_biases_runs_the_window_once(tmp_path, monkeypatch):
    """A still base on a reciprocating table, biases without a walk or instability: the window's
    residuals are white over the log (no drift recorded), it fits, and smooth_window runs
    once, with no note about motion or drift."""
    run, calls = _counted_window_run(monkeypatch, _simulate(tmp_path, STILL + NO_WALK, "still"))
    assert run.estimate.extra["drift"] == {}
    assert run.estimate.extra["chi2_per_dof"] < 3.0
    assert calls == 1
    assert not any("moving base" in n or "drift" in n for n in run.estimate.notes)
    assert abs(_z(run.estimate.to_json_dict())) < 4.0


def test_a_drifting_bias_is_not_taken_for_a_moving_base_and_turns_the_walk_on(tmp_path,
                                                                             monkeypatch):
    """The same still log with nav-FOG's bias walk and instability: the residuals drift (as
    the batch's test also finds), the window tries the moving base, the likelihood ratio keeps
    the base fixed, and the window runs once more with the batch's bias segments (three runs;
    a note and ``bias_walk`` say so, as the batch's); the heading within 4 sigma."""
    run, calls = _counted_window_run(monkeypatch, _simulate(tmp_path, STILL, "walk"))
    notes = run.estimate.notes
    assert calls == 3
    assert not any("moving base turned on" in n for n in notes), notes
    assert any(n.startswith("bias random walk turned on over the whole log") for n in notes), \
        notes
    walk = run.estimate.extra["bias_walk"]
    assert walk["source"] == "log" and walk["bias_segment_s"] > 0, walk
    assert run.estimate.extra["bias_segments"] is not None
    assert abs(_z(run.estimate.to_json_dict())) < 4.0


def test_whiteness_flags_a_step_in_residuals_above_its_band():
    """graph.misfit's whiteness: seeded white rows (n, 20) sit inside the band; the same rows
    with a 0.3-sigma step in one column after half the log (a base that starts to tilt) are
    above it."""
    rng = np.random.default_rng(7)
    e = rng.standard_normal((900, 20))
    W = whiteness(e)
    assert W is not None and W < white_band(e)
    stepped = e.copy()
    stepped[450:, 0] += 0.3 * 20 ** 0.5
    W_step = whiteness(stepped)
    assert W_step is not None and W_step > white_band(stepped)


def test_heading_wander_is_unit_normal_for_nested_estimates_and_grows_with_a_drift():
    """graph.window.heading_wander on synthetic series: estimates of a constant from nested
    data (h_i = mean of the first n_i unit draws, sigma 1/sqrt(n_i)) wander by about 1-3 of
    their sigmas over 30 updates; the same series dragged by 5 final sigmas over its second
    half wander by more than 4 (the whole-log check's threshold)."""
    from northfinder.graph.noise_fit import WANDER_Z
    from northfinder.graph.window import heading_wander

    rng = np.random.default_rng(3)
    x = rng.standard_normal(30_000)
    n = np.linspace(1_000, 30_000, 30).astype(int)
    h = np.array([x[:k].mean() for k in n])
    s = 1.0 / np.sqrt(n)
    still = heading_wander({"heading_deg": 40.0 + h, "heading_sigma_deg": s})
    assert 0.5 < still < 3.5, still
    drag = np.clip((n - 15_000) / 15_000, 0.0, None) * 5.0 * s[-1]
    moved = heading_wander({"heading_deg": 40.0 + h + drag, "heading_sigma_deg": s})
    assert moved > WANDER_Z, moved
    assert heading_wander({"heading_deg": np.array([1.0]),
                           "heading_sigma_deg": np.array([1.0])}) == 0.0


def test_a_noise_file_keeps_its_levels_and_the_window_still_tries_the_moving_base(tmp_path):
    """`smooth --window 60 --imu FILE` on a base settling from the start: the head keeps the
    file's noise levels (the noise source is the file, no levels note) but tries the moving base
    as the batch does with a file, turns it on, and the window is within 3 sigma."""
    from northfinder.graph.cli.main import main

    log = _simulate(tmp_path, SETTLING, "settle")
    out = tmp_path / "w.json"
    assert main(["smooth", str(log), "--window", "60", "--imu", "navgrade", "--json", str(out),
                 "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert any(n.startswith("moving base turned on from the log's first") for n in d["notes"]), \
        d["notes"]
    assert not any(n.startswith("noise levels estimated") for n in d["notes"]), d["notes"]
    assert d["imu_noise"]["accelerometer_noise_density"] == pytest.approx(
        NAVGRADE.accelerometer_noise_density)
    assert abs(_z(d)) < 3.0, _z(d)
