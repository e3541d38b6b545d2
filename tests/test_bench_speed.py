"""benchmarks/speed.py: the quick run writes the stage table (ratios to the read),
the end-to-end table with peak RSS, and the linearity check; bad options are one-line errors."""
from __future__ import annotations

import json
import math

import pytest

from northfinder.benchmarks import speed
from northfinder.graph.cli.main import main as cli


def test_quick_run_writes_stages_commands_and_linearity(tmp_path):
    """``--quick`` on 0.3 / 0.6 min logs: a stage row per estimator and size, the KF's stages
    reported (finite, summing to at most its call), "-" only where a stage is not reported,
    info and kf timed end to end with a plausible peak RSS, the linearity per command."""
    out = tmp_path / "speed"
    assert cli(["bench", "speed", "--quick", "--commands", "kf", "--out", str(out)]) == 0
    d = json.loads((out / "speed.json").read_text())
    md = (out / "speed.md").read_text()
    assert md.startswith("# benchmark speed") and "load average" in md
    rows = d["stages"]
    assert {(r["minutes"], r["estimator"]) for r in rows} == {
        (m, e) for m in (0.3, 0.6) for e in ("read", "batch", "window (60 s)", "kf")}
    assert all(r["error"] is None and r["read_s"] > 0 for r in rows)
    for r in rows:
        if r["estimator"] == "kf":
            st = r["stages_s"]
            parts = [st[k] for k in ("integrate", "pass1", "pass2", "results")]
            assert all(math.isfinite(v) and v >= 0 for v in parts)
            assert sum(parts) <= st["total"] * 1.01
    cmds = d["commands"]
    assert {(r["minutes"], r["command"]) for r in cmds} == {
        (m, c) for m in (0.3, 0.6) for c in ("info", "kf")}
    assert all(r["wall_s"] > 0 and 20.0 < r["peak_rss_mb"] < 2000.0 for r in cmds)
    assert set(d["linearity"]) == {"info", "kf", "batch (in process)",
                                   "window (60 s) (in process)", "kf (in process)"}
    assert set(d["linearity_fit"]) == set(d["linearity"])   # two sizes: no fit (NaN)
    assert all(math.isnan(f["max_deviation"]) for f in d["linearity_fit"].values())
    assert (out / "speed.png").stat().st_size > 1000


@pytest.mark.parametrize("argv, msg", [
    (["--sizes", "0.1"], "0.2-1440"),
    (["--estimators", "lm"], "unknown estimator"),
    (["--commands", "smooth --fast"], "unknown estimator or command"),
    (["--repeat", "0"], "--repeat"),
])
def test_bad_options_are_refused(argv, msg, tmp_path):
    """Sizes out of range, unknown estimators or commands and a zero repeat are ValueErrors."""
    with pytest.raises(ValueError, match=msg):
        speed.main([*argv, "--out", str(tmp_path / "o")])


def test_run_command_reports_the_childs_own_peak_rss(tmp_path):
    """The end-to-end RSS is the command's own (``northfinder --version`` is far below this
    test process's), and a failing command is a one-line error naming it."""
    wall, rss = speed.run_command(["--version"], tmp_path)
    assert wall > 0 and 5.0 < rss < 150.0
    with pytest.raises(ValueError, match="northfinder info /nonexistent.mcap failed"):
        speed.run_command(["info", "/nonexistent.mcap"], tmp_path)


def test_affine_fit_recovers_a_fixed_start():
    """The fit of ``wall = a + b T`` recovers a 0.4 s start and 2 s per hour to 1e-9 with zero
    deviation, and reports the deviation of a size that is 10 % off; NaN on two sizes."""
    from northfinder.benchmarks.speed import affine_fit

    mins = [10.0, 60.0, 240.0]
    a, b, dev = affine_fit(mins, [0.4 + 2.0 * m / 60.0 for m in mins])
    assert a == pytest.approx(0.4, abs=1e-9) and b == pytest.approx(2.0, abs=1e-9)
    assert dev < 1e-9
    walls = [0.4 + 2.0 * m / 60.0 for m in mins]
    walls[1] *= 1.1
    assert 0.02 < affine_fit(mins, walls)[2] < 0.1
    assert math.isnan(affine_fit(mins[:2], walls[:2])[0])
