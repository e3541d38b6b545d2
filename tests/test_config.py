"""`--config FILE.toml` for smooth, kf and calibrate: the option names as keys, the command line
overrides the file, unknown keys and wrong kinds refused in one line, the effective options
echoed into the JSON, the file protected as an input."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from northfinder.graph.cli.main import main


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 60 s simulated log (seeded) with encoder."""
    p = tmp_path_factory.mktemp("cfg") / "run.mcap"
    assert main(["simulate", "-o", str(p), "--duration", "60", "--quiet", "--seed", "6"]) == 0
    return p


def run(argv: list[str]) -> int:
    """main()'s exit code, also when argparse exits."""
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code)


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:"), err
    return err[0]


def test_file_values_are_used_and_echoed(log_path: Path, tmp_path: Path) -> None:
    """Dashed and underscored keys set the options (the same result as the flags) and the JSON
    echoes every effective option under "config"."""
    cfg = tmp_path / "smooth.toml"
    cfg.write_text('keyframe-s = 2.0\narm_prior_mm = 50\nrobust = 0\nimu = "navgrade"\n')
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["smooth", str(log_path), "--config", str(cfg), "--json", str(a), "--quiet"]) == 0
    assert main(["smooth", str(log_path), "--keyframe-s", "2", "--arm-prior-mm", "50",
                 "--robust", "0", "--imu", "navgrade", "--json", str(b), "--quiet"]) == 0
    da, db = json.loads(a.read_text()), json.loads(b.read_text())
    assert da["keyframe_s"] == 2.0
    assert da["heading_deg"] == db["heading_deg"] and da["covariance"] == db["covariance"]
    c = da["config"]
    assert c["keyframe-s"] == 2.0 and c["arm-prior-mm"] == 50.0 and c["robust"] == 0.0
    assert c["imu"] == "navgrade" and c["config"] == str(cfg) and c["no-encoder"] is False
    assert db["config"]["config"] is None and db["config"]["keyframe-s"] == 2.0
    assert set(c) == set(db["config"])


def test_command_line_overrides_file(log_path: Path, tmp_path: Path) -> None:
    """A flag given on the command line wins over the file's value; the rest comes from it."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("keyframe_s = 2.0\nno-encoder = true\n")
    out = tmp_path / "o.json"
    assert main(["smooth", str(log_path), "--keyframe-s", "1.5", "--config", str(cfg),
                 "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["keyframe_s"] == 1.5 and d["config"]["keyframe-s"] == 1.5
    assert d["config"]["no-encoder"] is True and d["heading_of"] == "imu_t0"


@pytest.mark.parametrize("text,fragments", [
    ("keyframe-s = 2.0\nwindoww = 30\n", ["unknown key 'windoww'", "valid:", "keyframe-s",
                                           "window"]),
    ("no-encoder = 1\n", ["no-encoder must be true or false"]),
    ("keyframe-s = [1, 2]\n", ["keyframe-s must be a number"]),
    ('keyframe-s = "fast"\n', ["bad.toml", "keyframe-s must be a number, got 'fast'"]),
    ('window = "abc"\n', ["bad.toml", "window must be a number, got 'abc'"]),
    ("x = " + "[" * 5000 + "]" * 5000 + "\n", ["bad.toml", "nested more than"]),
    ("a = {b = " * 3000 + "1" + "}" * 3000 + "\n", ["bad.toml", "nested more than"]),
    ("keyframe-s = 2.0\nkeyframe_s = 3.0\n", ["given twice"]),
    ("keyframe-s = \n", ["not TOML"]),
    ('config = "other.toml"\n', ["unknown key 'config'"]),
])
def test_bad_file_is_one_line(text: str, fragments: list[str], log_path: Path, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    """Unknown keys (named, with the valid ones), wrong kinds, duplicates and bad TOML: exit 2,
    one error line, nothing written."""
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out = tmp_path / "o.json"
    assert run(["smooth", str(log_path), "--config", str(cfg), "--json", str(out)]) == 2
    line = one_error_line(capsys)
    for f in fragments:
        assert f in line, line
    assert not out.exists()


def test_missing_config_is_one_line(log_path: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    """A --config that does not exist is one error line naming --config."""
    assert run(["smooth", str(log_path), "--config", str(tmp_path / "none.toml")]) == 2
    assert "--config" in one_error_line(capsys)


def test_config_is_protected_as_input(log_path: Path, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """--json naming the config file is refused and the file is left as it was."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("keyframe-s = 2.0\n")
    before = cfg.read_bytes()
    assert run(["smooth", str(log_path), "--config", str(cfg), "--json", str(cfg)]) == 2
    assert "--config" in one_error_line(capsys)
    assert cfg.read_bytes() == before


def test_kf_config(log_path: Path, tmp_path: Path) -> None:
    """kf reads its own options (kf-rate, arms, augment) from the file and echoes them."""
    cfg = tmp_path / "kf.toml"
    cfg.write_text('kf_rate = 5\narms = "none"\naugment = false\n')
    out = tmp_path / "kf.json"
    assert main(["kf", str(log_path), "--config", str(cfg), "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["config"]["kf-rate"] == 5.0 and d["config"]["arms"] == "none"
    assert d["config"]["augment"] is False


def test_kf_refuses_smooth_only_key(log_path: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    """A key of another command (smooth's keyframe-s) is unknown to kf."""
    cfg = tmp_path / "kf.toml"
    cfg.write_text("keyframe-s = 2.0\n")
    assert run(["kf", str(log_path), "--config", str(cfg)]) == 2
    line = one_error_line(capsys)
    assert "unknown key 'keyframe-s'" in line and "kf-rate" in line


def test_calibrate_output_from_config(log_path: Path, tmp_path: Path) -> None:
    """calibrate's required -o may come from the file; the options are echoed into the
    calibration's northfinder.config, which loading ignores."""
    from northfinder.graph.io.calibfile import load_calibration

    out = tmp_path / "arms.yaml"
    cfg = tmp_path / "cal.toml"
    cfg.write_text(f'output = "{out}"\nkeyframe-s = 1.0\n')
    assert main(["calibrate", str(log_path), "--config", str(cfg), "--quiet"]) == 0
    d = yaml.safe_load(out.read_text())
    assert d["northfinder"]["config"]["output"] == str(out)
    assert d["northfinder"]["config"]["keyframe-s"] == 1.0
    assert "config" not in load_calibration(out).noise


def test_calibrate_without_output_still_refused(log_path: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """Without -o on the command line or in the file, calibrate still says -o is required."""
    cfg = tmp_path / "cal.toml"
    cfg.write_text("keyframe-s = 1.0\n")
    assert run(["calibrate", str(log_path), "--config", str(cfg)]) == 2
    assert "-o/--output" in one_error_line(capsys)


def test_documented_example_runs(log_path: Path, tmp_path: Path) -> None:
    """The smooth.toml of docs/formats.md is accepted and does what it says (window, keyframe)."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    block = text.split("    # smooth.toml\n", 1)[1].split("\n\n", 1)[0]
    cfg = tmp_path / "smooth.toml"
    cfg.write_text("\n".join(ln.strip() for ln in block.splitlines()) + "\n")
    out = tmp_path / "est.json"
    assert main(["smooth", str(log_path), "--config", str(cfg), "--json", str(out),
                 "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["method"] == "fg-window" and d["config"]["window"] == 60.0
    assert d["config"]["keyframe-s"] == 2.0 and d["imu_model"] == "navgrade"


@pytest.mark.parametrize("command", ["smooth", "kf", "calibrate"])
def test_binary_config_is_one_line(command: str, log_path: Path, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A --config of random bytes (not UTF-8) is one error line naming the file, for each
    command with --config (it was a UnicodeDecodeError traceback)."""
    import random

    cfg = tmp_path / "binary.toml"
    rnd = random.Random(5)
    cfg.write_bytes(b"\xa9" + bytes(rnd.randrange(256) for _ in range(4999)))
    out = tmp_path / "o.yaml"
    assert run([command, str(log_path), "--config", str(cfg), "-o" if command == "calibrate"
                else "--json", str(out)]) == 2
    line = one_error_line(capsys)
    assert "binary.toml" in line and "not a UTF-8 text file" in line, line
    assert not out.exists()


def test_config_with_byte_order_mark(log_path: Path, tmp_path: Path) -> None:
    """A valid config saved with a UTF-8 byte-order mark (Windows editors) is read as TOML."""
    cfg = tmp_path / "bom.toml"
    cfg.write_bytes("\ufeffkeyframe-s = 2.0\n".encode())
    out = tmp_path / "o.json"
    assert main(["smooth", str(log_path), "--config", str(cfg), "--json", str(out),
                 "--quiet"]) == 0
    assert json.loads(out.read_text())["keyframe_s"] == 2.0


# -- fuzz: random TOML configs through the config layer ----------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_KEYS = ["keyframe-s", "keyframe_s", "window", "imu", "lat", "robust", "no-encoder", "calib",
         "arm-prior-mm", "json", "config", "x", "", "a.b", "tilt-arcsec", "extended-model"]
_VALUES = st.one_of(st.integers(-10**30, 10**30), st.floats(allow_nan=True), st.booleans(),
                    st.text(max_size=12), st.lists(st.integers(), max_size=3),
                    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


def _toml_value(v: object) -> str:
    import json as _json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and v != v:
        return "nan"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return _json.dumps(v) if isinstance(v, str) else repr(v)


@st.composite
def config_files(draw: st.DrawFn) -> bytes:
    """A config: key = value lines (valid, wrong-kind, unknown, duplicated), sometimes with a
    BOM, random bytes, deep nesting or a broken line."""
    lines = [f"{draw(st.sampled_from(_KEYS))} = {_toml_value(draw(_VALUES))}"
             for _ in range(draw(st.integers(0, 4)))]
    kind = draw(st.sampled_from(["plain", "bom", "bytes", "deep", "broken"]))
    text = "\n".join(lines) + "\n"
    if kind == "deep":
        n = draw(st.integers(1, 3000))
        text += "deep = " + "[" * n + "]" * n + "\n"
    if kind == "broken":
        text += draw(st.text(max_size=20)) + "\n"
    raw = text.encode("utf-8", "surrogatepass") if kind != "bom" else b"\xef\xbb\xbf" + \
        text.encode("utf-8", "surrogatepass")
    if kind == "bytes":
        raw = draw(st.binary(max_size=64)) + raw
    return raw


@settings(max_examples=400, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(raw=config_files())
def test_fuzz_config_is_read_or_one_line(raw: bytes, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """Random configs through parse_args_with_config (what every command with --config runs
    before its work): parsed, or exit 2 with one error line naming the file; never a
    traceback."""
    from northfinder.graph.cli.main import build_parser
    from northfinder.graph.cli.options import parse_args_with_config

    cfg = tmp_path / "fz.toml"
    cfg.write_bytes(raw)
    try:
        parse_args_with_config(build_parser(), ["smooth", "x.mcap", "--config", str(cfg)])
    except SystemExit as e:
        assert e.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("northfinder: error: "), err
        assert "fz.toml" in err[0], err[0]
    assert cfg.read_bytes() == raw
