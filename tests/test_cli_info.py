"""``northfinder info``: printed summary, --json output, topic options and one-line errors."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from northfinder.factors.earth import normal_gravity, omega_ie_n
from northfinder.graph.cli.main import main
from northfinder.graph.io import LogWriter

SITE = {"latitude_deg": 45.0, "height_m": 50.0, "imu": {"model": "unit-test"}}
TRUTH = {"heading_deg": 30.0, "r1_m": 0.03}


def write_log(path: Path, n: int = 4000, gap: bool = False, **kw) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(7)
    lat = np.deg2rad(45.0)
    t = np.arange(n) / 200.0
    w = omega_ie_n(lat) + 1e-5 * rng.standard_normal((n, 3))
    f = np.array([0.0, 0.0, normal_gravity(lat)]) + 1e-4 * rng.standard_normal((n, 3))
    if gap:
        keep = np.ones(n, bool)
        keep[1000:1400] = False
        t, w, f = t[keep], w[keep], f[keep]
    with LogWriter(path, SITE, kw.pop("truth", TRUTH), **kw) as wr:
        wr.write_imu(t, w, f)
        wr.write_encoder(t, np.zeros_like(t))
    return t, w, f


def test_info_prints_summary(tmp_path, capsys):
    """info prints topics with counts, samples, duration, rate, site, truth and means."""
    p = tmp_path / "a.mcap"
    t, w, f = write_log(p)
    assert main(["info", str(p)]) == 0
    out = capsys.readouterr().out
    assert "/imu/data_raw" in out and "sensor_msgs/msg/Imu" in out and "4000" in out
    assert "duration_s       19.995" in out and "rate_hz          200" in out
    assert "latitude_deg=45" in out and "heading_deg=30" in out
    assert "gaps             none" in out
    assert f"{w[:, 1].mean():+.6e}" in out


def test_info_json(tmp_path, capsys):
    """--json writes the same dictionary: counts, gaps, exact means, site and truth."""
    p = tmp_path / "a.mcap"
    t, w, f = write_log(p, gap=True)
    js = tmp_path / "out" / "info.json"
    js.parent.mkdir()            # output folders are never created silently (graph/io/atomic)
    assert main(["info", str(p), "--json", str(js)]) == 0
    d = json.loads(js.read_text())
    assert d["samples"] == len(t) and d["encoder_samples"] == len(t)
    assert d["rate_hz"] == pytest.approx(200.0)
    assert d["duration_s"] == pytest.approx(t[-1])
    assert d["gaps"] == [[pytest.approx(t[999]), pytest.approx(t[1000])]]
    assert np.allclose(d["mean_gyro_radps"], w.mean(axis=0), rtol=1e-12, atol=0)
    assert np.allclose(d["mean_accel_mps2"], f.mean(axis=0), rtol=1e-12, atol=0)
    assert d["site"] == SITE and d["truth"] == TRUTH
    assert {x["topic"]: x["count"] for x in d["topics"]} == {
        "/imu/data_raw": len(t), "/turntable/joint_states": len(t)}
    assert any("gap" in x for x in d["warnings"])
    assert list(js.parent.iterdir()) == [js]            # atomic: no temp file left


def test_info_topic_options(tmp_path, capsys):
    """--imu-topic / --encoder-topic select other topic names; no truth means no truth line."""
    p = tmp_path / "b.mcap"
    write_log(p, imu_topic="/x/imu", encoder_topic="/x/js", truth=None)
    assert main(["info", str(p), "--imu-topic", "/x/imu", "--encoder-topic", "/x/js"]) == 0
    out = capsys.readouterr().out
    assert "/x/imu" in out and "truth" not in out and "(encoder 4000)" in out


@pytest.mark.parametrize("content", [b"", b"not an mcap file at all"])
def test_info_bad_file_one_line_error(tmp_path, capsys, content):
    """An empty or non-MCAP file gives one 'northfinder: error:' line and exit code 2."""
    p = tmp_path / "bad.mcap"
    p.write_bytes(content)
    assert main(["info", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("northfinder: error: ") and err.count("\n") == 1


def test_info_missing_topic_one_line_error(tmp_path, capsys):
    """A wrong --imu-topic lists the topics present in a one-line error."""
    p = tmp_path / "a.mcap"
    write_log(p, n=500)
    assert main(["info", str(p), "--imu-topic", "/nope"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("northfinder: error: ") and "/imu/data_raw" in err
    assert err.count("\n") == 1


def test_info_reports_refused_log_as_problem(tmp_path, capsys):
    """A log the estimators would refuse (accelerometer in g) is still summarised, with a problem,
    and info exits 2 with the reason as its one error line."""
    p = tmp_path / "g.mcap"
    n = 1000
    t = np.arange(n) / 200.0
    with LogWriter(p, SITE) as wr:
        wr.write_imu(t, np.tile(omega_ie_n(0.7), (n, 1)), np.tile([0.0, 0.0, 1.0], (n, 1)))
    js = tmp_path / "g.json"
    assert main(["info", str(p), "--json", str(js)]) == 2
    d = json.loads(js.read_text())
    assert "in g" in d["problem"] and d["samples"] == n
    out, err = capsys.readouterr()
    assert "problem" in out
    assert err.count("\n") == 1 and err.startswith("northfinder: error: ") and "in g" in err


def test_info_json_refuses_to_overwrite_log(tmp_path, capsys):
    """--json pointing at the input log is refused and the log is untouched."""
    p = tmp_path / "a.mcap"
    write_log(p, n=300)
    before = p.read_bytes()
    assert main(["info", str(p), "--json", str(p)]) == 2
    assert p.read_bytes() == before
