"""The top-level Python API: every estimator gives the command line's numbers on the same log,
with the same defaults and the same input rules (noise precedence, latitude, log checks)."""
from __future__ import annotations

import inspect
import json
import math
import subprocess
import sys
from typing import Any

import pytest

import northfinder as nf
from northfinder.api import window_run
from northfinder.graph.cli.main import build_parser, main
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.results import estimate_document
from tests.sim_cases import simulated_nav_fog

#: keys that are not results: wall times, and the options the command echoes (``config``)
TIMES = {"runtime_s", "timing_s", "extra_passes_s", "config"}   #: wall times, not answers


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("api") / "run.mcap"
    assert main(["simulate", "-o", str(p), "--duration", "90", "--quiet", "--seed", "3"]) == 0
    return p


def _cli_json(tmp_path, argv: list[str]) -> dict[str, Any]:
    out = tmp_path / "cli.json"
    assert main([*argv, "--json", str(out), "--quiet"]) == 0
    return json.loads(out.read_text())


def _same(a: Any, b: Any, where: str = "") -> None:
    """Equal documents: numbers to 1e-12 (relative, or absolute near 0), the rest exactly."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) - TIMES == set(b) - TIMES, where
        for k in set(a) - TIMES:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert isinstance(b, (int, float)), where
        assert (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-12 * max(1.0, abs(a)), \
            f"{where}: {a!r} != {b!r}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _as_cli_writes(est: Any, log_path: Any, imu: Any = "navgrade") -> dict[str, Any]:
    """The API's estimate as the command's JSON (via json, so floats compare as written);
    ``imu`` a preset's name or the noise model."""
    noise = nf.PRESETS[imu] if isinstance(imu, str) else imu
    return json.loads(json.dumps(estimate_document(est, noise, str(log_path))))


def test_batch_smooth_is_the_cli(log_path, tmp_path):
    """nf.smooth(path) gives `smooth --json`'s heading to 1e-12 deg, and its whole document."""
    cli = _cli_json(tmp_path, ["smooth", str(log_path)])
    est = nf.smooth(log_path)
    assert abs(est.to_json_dict()["heading_deg"] - cli["heading_deg"]) <= 1e-12
    _same(cli, _as_cli_writes(est, log_path))
    assert cli["method"] == "fg-batch" and cli["imu_model"] == "navgrade"


def test_window_smooth_is_the_cli(log_path, tmp_path):
    """nf.smooth(path, window_s=30) gives `smooth --window 30 --json`'s heading to 1e-12 deg and
    its whole document (the time series included)."""
    cli = _cli_json(tmp_path, ["smooth", str(log_path), "--window", "30"])
    est = nf.smooth(str(log_path), window_s=30.0)
    assert abs(est.to_json_dict()["heading_deg"] - cli["heading_deg"]) <= 1e-12
    _same(cli, _as_cli_writes(est, log_path))
    assert cli["method"] == "fg-window" and len(cli["series"]["t_s"]) > 3


def test_window_smooth_is_the_cli_on_a_tilting_base(tmp_path):
    """On a base that tilts (20000 / -10000 arcsec/h), where the window's head turns the moving
    base on, nf.smooth(path, window_s=60) is `smooth --window 60 --json` to 1e-12 (the base
    model's default, None = tried, reaches the window; it had arrived as False: fixed)."""
    p = simulated_nav_fog(tmp_path, "tilt", duration_s=150, seed=4,
                          instrument="base_tilt_rate_arcsec_per_h = [20000, -10000]")
    cli = _cli_json(tmp_path, ["smooth", str(p), "--window", "60"])
    assert any(n.startswith("moving base turned on") for n in cli["notes"])
    est = nf.smooth(str(p), window_s=60.0)
    assert abs(est.to_json_dict()["heading_deg"] - cli["heading_deg"]) <= 1e-12
    run = window_run(str(p), window_s=60.0)   # what nf.smooth runs, with the levels solved at
    _same(est.to_json_dict(), run.estimate.to_json_dict())
    _same(cli, _as_cli_writes(est, p, imu=run.noise))


def test_calibrate_is_the_cli(log_path, tmp_path):
    """nf.calibrate(path) gives the arms, scale and covariance of `calibrate --json` to 1e-12
    (the calibration file has no heading: its batch estimate's heading is checked against the
    same log's `smooth` heading, which it must equal but for the method's name)."""
    out, cfile = tmp_path / "cal.json", tmp_path / "cal.yaml"
    assert main(["calibrate", str(log_path), "-o", str(cfile), "--json", str(out),
                 "--quiet"]) == 0
    cli = json.loads(out.read_text())["northfinder"]
    cal, est = nf.calibrate(log_path)
    got = json.loads(json.dumps(cal.to_dict()))["northfinder"]
    for key in ("r1_m", "r1_sigma_m", "r2_m", "r2_sigma_m", "outer_arm_m", "outer_arm_sigma_m",
                "gyro_z_scale", "gyro_z_scale_sigma", "covariance", "observable", "source"):
        _same(cli[key], got[key], key)
    smooth = _cli_json(tmp_path, ["smooth", str(log_path)])
    assert abs(est.to_json_dict()["heading_deg"] - smooth["heading_deg"]) <= 1e-12
    assert est.method == "fg-calibrate"


@pytest.mark.parametrize("extra", [[], ["--augment"]])
def test_kf_is_the_cli(log_path, tmp_path, extra):
    """nf.kf(path) gives `kf --json`'s heading to 1e-12 deg and its whole document (with and
    without the augmented arms)."""
    cli = _cli_json(tmp_path, ["kf", str(log_path), *extra])
    est = nf.kf(log_path, augment=bool(extra))
    assert abs(est.to_json_dict()["heading_deg"] - cli["heading_deg"]) <= 1e-12
    _same(cli, _as_cli_writes(est, log_path))


def test_a_log_object_gives_the_path_s_batch(log_path):
    """A log read with nf.read_log gives nf.smooth the same batch estimate as its path (both are
    checked as the command checks them)."""
    a, b = nf.smooth(log_path), nf.smooth(nf.read_log(log_path))
    _same(json.loads(json.dumps(a.to_json_dict())), json.loads(json.dumps(b.to_json_dict())))


def test_defaults_are_the_cli_s(log_path):
    """The model options of `smooth LOG` are graph.inputs.model_options()'s, which are
    ModelOptions()'s but for the Huber threshold (the CLI's 1.5; a bare ModelOptions() is
    Gaussian), and the API's keyword defaults are the parser's."""
    from dataclasses import replace

    from northfinder.graph.cli.options import model_options_from_args
    from northfinder.graph.inputs import DEFAULT_ROBUST_K, model_options

    args = build_parser().parse_args(["smooth", str(log_path)])
    log = nf.read_log(log_path)
    cli = model_options_from_args(args, log)
    assert cli == model_options(rate_hz=log.rate_hz) == model_options()
    assert cli == replace(nf.ModelOptions(), robust_k=DEFAULT_ROBUST_K)
    assert DEFAULT_ROBUST_K == args.robust == 1.5
    sig = inspect.signature(nf.smooth).parameters
    for kw, dest in (("keyframe_s", "keyframe_s"), ("arm_prior_mm", "arm_prior_mm"),
                     ("tilt_arcsec", "tilt_arcsec"), ("robust", "robust"),
                     ("bias_segment_s", "bias_segment_s"), ("window_s", "window"),
                     ("imu", "imu"), ("lat_deg", "lat")):
        assert sig[kw].default == getattr(args, dest), kw
    kf_args = build_parser().parse_args(["kf", str(log_path)])
    kf_sig = inspect.signature(nf.kf).parameters
    assert kf_sig["kf_rate_hz"].default == kf_args.kf_rate
    assert kf_sig["arms"].default == kf_args.arms and kf_sig["augment"].default is False


def test_noise_precedence():
    """imu= beats the site's IMU, which beats navgrade; a site model that cannot be used gives
    navgrade and a warning, a bad imu= is an error."""
    from northfinder.graph.inputs import resolve_noise

    site = {"imu": "tactical"}
    assert resolve_noise("ideal", site)[0] is nf.PRESETS["ideal"]
    assert resolve_noise(None, site)[0] is nf.PRESETS["tactical"]
    assert resolve_noise(None, {})[0] is nf.PRESETS["navgrade"]
    noise, _, problem = resolve_noise(None, {"imu": {"gyroscope_noise_density": -1.0}})
    assert noise is nf.PRESETS["navgrade"] and "outside" in problem
    given = nf.PRESETS["tactical"]
    assert resolve_noise(given, site)[0] is given
    with pytest.raises(NorthfinderError, match="unknown IMU"):
        resolve_noise("nosuch", site)


def test_site_imu_reaches_the_api(log_path, tmp_path):
    """With imu='tactical' the API uses the tactical model, as `smooth --imu tactical` does."""
    cli = _cli_json(tmp_path, ["smooth", str(log_path), "--imu", "tactical"])
    est = nf.smooth(log_path, imu="tactical")
    _same(cli, _as_cli_writes(est, log_path, "tactical"))


@pytest.mark.parametrize("kw,msg", [({"lat_deg": 95.0}, "outside"),
                                    ({"lat_deg": 89.5}, "pole"),
                                    ({"keyframe_s": 0.0}, "keyframe"),
                                    ({"window_s": -1.0}, "window"),
                                    ({"imu": "nosuch"}, "unknown IMU")])
def test_bad_input_is_the_cli_s_error(log_path, kw, msg):
    """A value the command refuses raises NorthfinderError with the command's message."""
    with pytest.raises(NorthfinderError, match=msg):
        nf.smooth(log_path, **kw)


def test_every_public_name_resolves_and_import_is_cheap():
    """Each name of northfinder.__all__ resolves, and `import northfinder` alone loads no
    estimator, GTSAM or numpy, only the signal set-up (checked in a fresh interpreter)."""
    for name in nf.__all__:
        assert getattr(nf, name) is not None, name
    assert dir(nf) == sorted(nf.__all__)
    code = ("import sys, northfinder\n"
            "print(sorted(m for m in sys.modules if m.startswith(('northfinder.', 'gtsam', "
            "'numpy'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout.strip()
    assert out == "['northfinder._startup']"


def test_simulate_writes_what_the_cli_writes(tmp_path):
    """nf.simulate(scenario, path) writes a log that reads back with the scenario's samples and
    truth heading."""
    from northfinder.factors.units import DEG
    from northfinder.sim import reciprocate

    sc = nf.Scenario(45 * DEG, 50.0, 30 * DEG, 0.5 * DEG, -0.3 * DEG,
                     reciprocate(60 * DEG, 1, 20.0, ramp_s=3.0))
    log = nf.simulate(sc, tmp_path / "s.mcap")
    assert log.n == sc.n_samples and log.truth["heading_deg"] == pytest.approx(30.0)
    assert nf.simulate(sc).n == sc.n_samples


def test_allan_is_the_cli(log_path, tmp_path):
    """nf.allan(path) gives `allan --json`'s document (the same streamed, checked pieces)."""
    cli = _cli_json(tmp_path, ["allan", str(log_path)])
    got = json.loads(json.dumps(nf.allan(log_path).to_json_dict()))
    cli.pop("log")
    _same(cli, got)
