"""``northfinder report``: the files a person looks at exist, are PNGs, the index ties them up."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from northfinder.graph.cli.main import main

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("rep") / "run.mcap"
    assert main(["simulate", "-o", str(path), "--duration", "60", "--seed", "2", "--quiet"]) == 0
    return path


@pytest.fixture(scope="module")
def log_without_truth(sim_log, tmp_path_factory):
    """The same data written again without the simulator's truth record (a 'real' log)."""
    from northfinder.graph.io import LogWriter, read_log

    log = read_log(sim_log)
    path = tmp_path_factory.mktemp("rep_nt") / "real.mcap"
    with LogWriter(path, site=log.site, truth=None, t0_ns=log.t0_ns) as w:
        w.write_imu(log.t, log.omega_ib_b, log.f_ib_b)
        w.write_encoder(log.t_encoder, log.theta_encoder)
    assert read_log(path).truth is None
    return path


def _pngs_in_index(text: str) -> set[str]:
    return set(re.findall(r"([\w]+\.png)", text))


def test_report_with_truth_writes_all_plots_and_index(sim_log, tmp_path, capsys):
    """A simulated log gives every plot (incl. errors vs truth) as PNG and both index pages."""
    out = tmp_path / "rep"
    before = sim_log.read_bytes()
    js = tmp_path / "est.json"
    assert main(["report", str(sim_log), "-o", str(out), "--keyframe-s", "2", "--quiet",
                 "--json", str(js)]) == 0
    assert capsys.readouterr().out == ""
    expected = {"heading.png", "arms.png", "biases.png", "residuals.png", "residual_hist.png",
                "table.png", "errors.png"}
    for name in expected:
        b = (out / name).read_bytes()
        assert b[:8] == PNG and len(b) > 5000, name
    md = (out / "index.md").read_text()
    page = (out / "index.html").read_text()
    assert _pngs_in_index(md) == expected and _pngs_in_index(page) == expected
    assert "| heading |" in md and "error/sigma" in md and "estimate.json" in md
    d = json.loads((out / "estimate.json").read_text())
    assert "heading_sigma_deg" in d and "truth" in d
    assert json.loads(js.read_text())["heading_deg"] == pytest.approx(d["heading_deg"])
    assert sim_log.read_bytes() == before
    assert not [p for p in out.iterdir() if p.name.endswith(".part")]


def test_report_without_truth_omits_error_plots(log_without_truth, tmp_path):
    """A log with no truth record gets no errors.png and no truth columns in the index."""
    out = tmp_path / "rep"
    assert main(["report", str(log_without_truth), "-o", str(out), "--keyframe-s", "2",
                 "--quiet"]) == 0
    assert not (out / "errors.png").exists()
    md = (out / "index.md").read_text()
    assert "errors.png" not in md and "truth" not in md.lower()
    assert (out / "heading.png").stat().st_size > 5000


def test_write_report_draws_the_time_series(sim_log, tmp_path):
    """With a sliding-window series the heading/arms/bias plots carry it and the JSON keeps it."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph.analysis.report import write_report
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.io import read_log
    from northfinder.graph.model import ModelOptions

    log = read_log(sim_log)
    est = smooth_batch(log, NAVGRADE, ModelOptions(keyframe_s=2.0))
    t = np.linspace(10.0, 60.0, 26)
    k = np.sqrt(60.0 / t)[:, None]
    series = {"t_s": t, "heading_deg": est.heading / np.pi * 180 + 0.01 * (k[:, 0] - 1),
              "heading_sigma_deg": est.heading_sigma / np.pi * 180 * k[:, 0],
              "r1_m": est.arms[0] + 0 * t, "r1_sigma_m": est.arms_sigma[0] * k[:, 0],
              "r2_m": est.arms[1] + 0 * t, "r2_sigma_m": est.arms_sigma[1] * k[:, 0],
              "accel_bias_mps2": np.tile(est.accel_bias, (len(t), 1)),
              "accel_bias_sigma_mps2": est.accel_bias_sigma * k}
    plain = tmp_path / "plain"
    rep0 = write_report(log, est, None, plain, log.truth)
    rep = write_report(log, est, series, tmp_path / "ts", log.truth)
    assert "residuals.png" not in rep.files  # no solution given: no residual plots
    assert "not available" in (tmp_path / "ts" / "index.md").read_text()
    for name in ("heading.png", "arms.png", "biases.png", "errors.png"):
        assert (tmp_path / "ts" / name).stat().st_size > 5000
    # the series adds panels: the arms and bias figures differ from the batch-only ones
    assert (tmp_path / "ts" / "arms.png").read_bytes() != (plain / "arms.png").read_bytes()
    d = json.loads((tmp_path / "ts" / "estimate.json").read_text())
    assert len(d["series"]["t_s"]) == 26
    assert set(rep0.files) == set(rep.files)


def test_whitened_residuals_are_unit_spread_on_a_correct_model(sim_log):
    """At the solution the accelerometer residuals of a simulated log have a spread near 1."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph.analysis.report import whitened_residuals
    from northfinder.graph.batch import solve
    from northfinder.graph.io import read_log
    from northfinder.graph.model import ModelOptions

    log = read_log(sim_log)
    sol = solve(log, NAVGRADE, ModelOptions(keyframe_s=2.0), lat_rad=log.latitude_rad)
    res = whitened_residuals(sol, log)
    assert {"rotation", "accelerometer", "encoder"} <= set(res)
    e = res["accelerometer"]["e"]
    assert e.shape[0] == len(sol.built.kf) - 1
    assert 0.7 < float(np.nanstd(e)) < 1.3
    assert np.all(np.diff(res["rotation"]["t_s"]) > 0)


@pytest.mark.parametrize("what", ["file_as_dir", "missing_log"])
def test_report_bad_input_is_one_line(sim_log, tmp_path, capsys, what):
    """-o naming an existing file, or a missing log, exit 2 with one error line."""
    if what == "file_as_dir":
        f = tmp_path / "x"
        f.write_text("keep")
        argv = ["report", str(sim_log), "-o", str(f), "--quiet"]
    else:
        argv = ["report", str(tmp_path / "nope.mcap"), "-o", str(tmp_path / "r"), "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:")
    if what == "file_as_dir":
        assert (tmp_path / "x").read_text() == "keep"


def test_report_window_mode_runs(sim_log, tmp_path):
    """--window S uses the sliding-window smoother and its series (no residual plots)."""
    out = tmp_path / "w"
    assert main(["report", str(sim_log), "-o", str(out), "--window", "30", "--keyframe-s", "2",
                 "--quiet"]) == 0
    d = json.loads((out / "estimate.json").read_text())
    assert len(d["series"]["t_s"]) >= 2
    assert (out / "errors.png").exists() and not (out / "residuals.png").exists()


@pytest.mark.parametrize("extended", [False, True])
@pytest.mark.parametrize("encoder", [True, False])
def test_whitened_residuals_by_factor_kind(encoder, extended):
    """The residuals are grouped by the factor kind the bulk rows name, for either model: one
    3-vector per rotation factor, one 20-row (23 extended) block per accelerometer factor, one
    3-vector per encoder reading or 2-vector per rigid-axis factor, no yaw gauge; each equals
    the GTSAM factor's whitened error at the solution (graph.gtsam_graph) to 1e-9."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph.analysis.report import whitened_residuals
    from northfinder.graph.batch import solve
    from northfinder.graph.gtsam_graph import to_gtsam
    from northfinder.graph.model import ModelOptions
    from tests.test_gtsam_graph import _log

    sc, log = _log(encoder, False, False)
    opts = ModelOptions(instrument_model="extended" if extended else "basic")
    sol = solve(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    res = whitened_residuals(sol, log)
    table = "encoder" if encoder else "axis"
    assert set(res) == {"rotation", "accelerometer", table}
    n = sol.built.n_rot
    assert res["rotation"]["e"].shape == (n, 3)
    assert res["accelerometer"]["e"].shape == (n, 23 if extended else 20)
    assert res[table]["e"].shape == (sol.built.n_enc, 3 if encoder else 2)
    graph, values = to_gtsam(sol.built.stack, sol.state, with_priors=False)
    # to_gtsam's order: rotation and accelerometer factor per interval, then the table factors
    rot = np.array([graph.at(i).whitenedError(values) for i in range(0, 2 * n, 2)])
    acc = np.array([graph.at(i).whitenedError(values) for i in range(1, 2 * n, 2)])
    tab = np.array([graph.at(i).whitenedError(values)
                    for i in range(2 * n, 2 * n + sol.built.n_enc)])
    for kind, ref in (("rotation", rot), ("accelerometer", acc), (table, tab)):
        np.testing.assert_allclose(res[kind]["e"], ref, rtol=0, atol=1e-9)
