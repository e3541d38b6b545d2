"""What a hostile tester found in the command line, each case as a `main([...])` call: no input
is ever destroyed, bad input is one `northfinder: error:` line and exit 2, warnings are single
lines that --quiet silences, options are checked the same way everywhere."""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from northfinder.graph.cli.main import main

SIM = ["--duration", "40", "--quiet", "--seed", "5"]


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    """A folder with a simulated log and files that serve as --imu / --calib / --scenario."""
    d = tmp_path_factory.mktemp("rel")
    assert main(["simulate", "-o", str(d / "x.mcap"), *SIM]) == 0
    (d / "imu.yaml").write_text("gyroscope_noise_density: 1.0e-6\n"
                                "accelerometer_noise_density: 1.0e-4\n")
    (d / "cal.yaml").write_text("r1_m: 0.03\n")
    (d / "sc.toml").write_text("duration = 1.0\n")
    (d / "table.csv").write_text("0,0\n1,10\n")
    (d / "sub").mkdir()
    return d


@contextlib.contextmanager
def _no_hang(seconds: int = 20):
    """Fail instead of hanging (a FIFO read blocks forever)."""
    def boom(*_):
        raise TimeoutError("the command hung")
    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _one_error(capsys, rc: int, fragment: str = "") -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1 and err[0].startswith("northfinder: error:"), err
    assert fragment in err[0], err[0]
    return err[0]


def _snapshot(d: Path) -> dict[str, tuple[bytes, int]]:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in d.iterdir() if p.is_file()}


ALIASES = [
    ["smooth", "x.mcap", "--json", "x.mcap"],
    ["smooth", "x.mcap", "--window", "30", "--json", "x.mcap"],
    ["smooth", "x.mcap", "--json", "sub/../x.mcap"],
    ["smooth", "sub/../x.mcap", "--json", "./x.mcap"],
    ["smooth", "x.mcap", "--report", "sub", "--json", "sub/x.json"],
    ["smooth", "x.mcap", "--calib", "cal.yaml", "--json", "cal.yaml"],
    ["smooth", "x.mcap", "--imu", "imu.yaml", "--json", "imu.yaml"],
    ["calibrate", "x.mcap", "-o", "c.yaml", "--json", "x.mcap"],
    ["calibrate", "x.mcap", "-o", "x.mcap"],
    ["calibrate", "x.mcap", "-o", "c.yaml", "--json", "c.yaml"],
    ["report", "x.mcap", "-o", "rep", "--json", "x.mcap"],
    ["report", "x.mcap", "-o", "."],
    ["kf", "x.mcap", "--json", "x.mcap"],
    ["kf", "x.mcap", "--arms", "cal.yaml", "--json", "cal.yaml"],
    ["info", "x.mcap", "--json", "x.mcap"],
    ["allan", "x.mcap", "-o", "x.mcap"],
    ["allan", "x.mcap", "-o", "n.yaml", "--plot", "n.yaml"],
    ["simulate", "-o", "sc.toml", "--scenario", "sc.toml"],
    ["simulate", "-o", "table.csv", "--profile", "custom", "--table", "table.csv"],
    ["simulate", "-o", "imu.yaml", "--imu", "imu.yaml"],
    ["simulate", "-o", "y.mcap", "--json", "y.mcap"],
    ["plan", "--scenario", "sc.toml", "--json", "sc.toml"],
    ["demo", "--keep", "d.mcap", "--json", "d.mcap"],
]


@pytest.mark.parametrize("argv", ALIASES, ids=lambda a: " ".join(a))
def test_output_aliasing_an_input_or_output_is_refused(sim_dir, capsys, monkeypatch, argv):
    """An output that is an input (any spelling) or another output: rc 2, one error line, and
    every file of the folder byte-identical with the same mtime."""
    monkeypatch.chdir(sim_dir)
    before = _snapshot(sim_dir)
    _one_error(capsys, main(argv))
    assert _snapshot(sim_dir) == before
    assert sorted(p.name for p in sim_dir.iterdir()) == sorted([*before, "sub"])


def test_symlink_and_hard_link_to_the_log_refused(sim_dir, capsys, tmp_path):
    """--json through a symlink or a hard link to the log is refused; the log is unchanged."""
    log = sim_dir / "x.mcap"
    before = log.read_bytes()
    (tmp_path / "s.json").symlink_to(log)
    os.link(log, tmp_path / "h.json")
    for out in ("s.json", "h.json"):
        _one_error(capsys, main(["smooth", str(log), "--json", str(tmp_path / out)]),
                   "is the input LOG")
    assert log.read_bytes() == before


def test_dev_null_output_is_written_through(sim_dir, capsys):
    """--json /dev/null works (rc 0) and /dev/null stays a character device."""
    import stat

    assert main(["info", str(sim_dir / "x.mcap"), "--json", "/dev/null"]) == 0
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


@pytest.mark.parametrize("cmd", ["info", "smooth", "calibrate", "allan", "report", "kf"])
def test_fifo_as_log_is_refused_at_once(tmp_path, capsys, cmd):
    """A FIFO given as LOG is a one-line refusal, not a hang."""
    fifo = tmp_path / "f.mcap"
    os.mkfifo(fifo)
    extra = ["-o", str(tmp_path / "o")] if cmd in ("calibrate", "report") else []
    with _no_hang():
        _one_error(capsys, main([cmd, str(fifo), *extra]), "not a regular file")


def test_missing_output_folder_and_directory_outputs(sim_dir, capsys):
    """Unclear OS errors become one line said before any work: a missing folder (not created),
    a folder given as a file (was Errno 21) and a file given as the report folder (Errno 17)."""
    log = str(sim_dir / "x.mcap")
    _one_error(capsys, main(["smooth", log, "--json", str(sim_dir / "no" / "x.json")]),
               "does not exist")
    assert not (sim_dir / "no").exists()
    _one_error(capsys, main(["smooth", log, "--json", str(sim_dir / "sub")]), "is a directory")
    _one_error(capsys, main(["report", log, "-o", str(sim_dir / "imu.yaml")]),
               "is not a directory")


def _rewrite(src: Path, dst: Path, *, site=None, truth=None, t=None) -> None:
    """Copy a log with other metadata or stamps (LogWriter, as any lab tool would write it)."""
    from northfinder.graph.io import LogWriter, read_log

    log = read_log(src)
    with LogWriter(dst, site=log.site if site is None else site, truth=truth) as w:
        w.write_imu(log.t if t is None else t, log.omega_ib_b, log.f_ib_b)
        w.write_encoder(log.t_encoder, log.theta_encoder)


def test_non_numeric_truth_is_one_warning_and_quiet_silences_it(sim_dir, tmp_path, capsys):
    """Truth metadata with a string heading: the estimate is printed without the comparison and
    one warning line (no Python warning text); --quiet prints nothing on stderr."""
    from northfinder.graph.io import read_log

    truth = dict(read_log(sim_dir / "x.mcap").truth, heading_deg="high")
    p = tmp_path / "t.mcap"
    _rewrite(sim_dir / "x.mcap", p, truth=truth)
    assert main(["kf", str(p)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["northfinder: warning: the log's truth metadata heading_deg='high' is not a "
                   "number: the truth is ignored"]
    assert main(["kf", str(p), "--no-encoder", "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_bad_site_latitude_and_equal_stamps(sim_dir, tmp_path, capsys):
    """A site latitude given as a list and a log whose stamps are all equal: one-line errors."""
    from northfinder.graph.io import read_log

    log = read_log(sim_dir / "x.mcap")
    p = tmp_path / "lat.mcap"
    _rewrite(sim_dir / "x.mcap", p, site=dict(log.site, latitude_deg=[45.0]))
    _one_error(capsys, main(["smooth", str(p)]), "latitude")
    _one_error(capsys, main(["kf", str(p)]), "latitude")
    q = tmp_path / "eq.mcap"
    _rewrite(sim_dir / "x.mcap", q, t=np.zeros_like(log.t))
    _one_error(capsys, main(["allan", str(q)]))


@pytest.mark.parametrize("text,fragment", [
    ("gyroscope_noise_density: [1, 2]\naccelerometer_noise_density: 1.0e-4\n", "must be a number"),
    ("gyroscope_noise_density: {a: 1}\naccelerometer_noise_density: 1.0e-4\n", "must be a number"),
    ("gyroscope_noise_density: high\naccelerometer_noise_density: 1.0e-4\n",
     "gyroscope_noise_density must be a number"),
    ("gyroscope_noise_density: 1.0e+300\naccelerometer_noise_density: 1.0e+300\n", "outside"),
    ("a: " + "[" * 3000 + "]" * 3000 + "\n", "nested"),
])
@pytest.mark.parametrize("cmd", ["smooth", "kf"])
def test_bad_imu_files_are_one_line(sim_dir, tmp_path, capsys, text, fragment, cmd):
    """--imu YAML with lists, dicts, words, 1e300 or deep nesting: one line naming the problem."""
    f = tmp_path / "imu.yaml"
    f.write_text(text)
    _one_error(capsys, main([cmd, str(sim_dir / "x.mcap"), "--imu", str(f)]), fragment)


@pytest.mark.parametrize("name", ["deep.yaml", "deep.json"])
def test_deeply_nested_calibration_is_one_line(sim_dir, tmp_path, capsys, name):
    """A --calib (or kf --arms) file nested thousands deep is refused in one line."""
    f = tmp_path / name
    f.write_text('{"a": ' + "[" * 100000 + "]" * 100000 + "}")
    _one_error(capsys, main(["smooth", str(sim_dir / "x.mcap"), "--calib", str(f)]), "nested")
    _one_error(capsys, main(["kf", str(sim_dir / "x.mcap"), "--arms", str(f)]), "nested")


@pytest.mark.parametrize("extra,fragment", [
    (["--arm-prior-mm", "1e300"], "--arm-prior-mm"),
    (["--window", "30", "--tilt-arcsec", "1e-300"], "--tilt-arcsec"),
    (["--robust", "-1"], "--robust"),
    (["--robust", "nan"], "--robust"),
    (["--keyframe-s", "0.04"], "--keyframe-s"),
    (["--keyframe-s", "61"], "--keyframe-s"),
    (["--lat", "89.5"], "pole"),
    (["--window", "0"], "--window"),
])
def test_estimator_option_checks(sim_dir, capsys, extra, fragment):
    """Out-of-range model options are refused before any work, with the flag named."""
    _one_error(capsys, main(["smooth", str(sim_dir / "x.mcap"), *extra]), fragment)


def test_latitude_check_is_the_same_everywhere(sim_dir, capsys):
    """kf, smooth and simulate refuse |lat| > 89 deg with the same message."""
    msgs = {_one_error(capsys, main([c, str(sim_dir / "x.mcap"), "--lat", "90"]))
            for c in ("kf", "smooth")}
    msgs.add(_one_error(capsys, main(["simulate", "-o", str(sim_dir / "n.mcap"), "--lat", "90"])))
    assert len(msgs) == 1 and "pole" in msgs.pop()


def test_keyframe_help_states_the_accepted_range():
    """The help of --keyframe-s names the range the check accepts (both ends accepted)."""
    import argparse

    from northfinder.graph.cli.options import (
        KEYFRAME_S_RANGE,
        add_model_arguments,
        check_model_arguments,
    )

    p = argparse.ArgumentParser()
    add_model_arguments(p)
    lo, hi = KEYFRAME_S_RANGE
    assert f"{lo:g}-{hi:g}" in p.format_help()
    for v in (lo, hi):
        check_model_arguments(p.parse_args(["--keyframe-s", str(v)]))


@pytest.mark.parametrize("argv,fragment", [
    (["simulate", "-o", "s.mcap", "--encoder-hz", "1e9"], "--encoder-hz"),
    (["simulate", "-o", "s.mcap", "--vibration-hz", "1e4"], "Nyquist"),
    (["demo", "--window", "0"], "--window"),
])
def test_simulate_and_demo_refusals(tmp_path, capsys, monkeypatch, argv, fragment):
    """An encoder at 1 GHz (149 GiB), vibration above Nyquist, a zero window: refused."""
    monkeypatch.chdir(tmp_path)
    _one_error(capsys, main(argv), fragment)
    assert list(tmp_path.iterdir()) == []


def test_unclear_library_errors_get_a_hint(sim_dir, capsys, monkeypatch):
    """An SVD failure inside the solver is one line saying what to check, not just numpy's."""
    import northfinder.graph.noise_fit as NF

    def fail(*a, **k):
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(NF, "solve", fail)   # the batch's solve, as smooth's batch calls it
    line = _one_error(capsys, main(["smooth", str(sim_dir / "x.mcap"), "--quiet"]))
    assert "check the log" in line and "SVD did not converge" in line


def test_no_progress_bar_when_stderr_is_not_a_terminal(tmp_path):
    """simulate without --quiet, stderr a pipe: no progress bar on stderr, the summary on stdout."""
    r = subprocess.run([sys.executable, "-m", "northfinder.graph.cli.main", "simulate", "-o",
                        str(tmp_path / "p.mcap"), "--duration", "5"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "wrote" in r.stdout
    assert "\r" not in r.stderr and "simulate:" not in r.stderr


def _two_joint_log(path: Path, names: list[str]) -> None:
    """A 30 s static log with a JointState holding ``names`` (mcap_ros2's standard writer)."""
    from mcap_ros2.writer import Writer

    from northfinder.graph.io import IMU_MSGDEF, JOINT_STATE_MSGDEF
    from northfinder.graph.io.topics import IMU_TYPE, JOINT_STATE_TYPE

    with open(path, "wb") as fh:
        wr = Writer(fh)
        s_imu = wr.register_msgdef(IMU_TYPE, IMU_MSGDEF)
        s_js = wr.register_msgdef(JOINT_STATE_TYPE, JOINT_STATE_MSGDEF)
        for k in range(200):
            ns = 10**18 + k * 10**7
            hdr = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": "imu"}
            wr.write_message("/imu/data_raw", s_imu, {
                "header": hdr, "orientation_covariance": [-1.0] + [0.0] * 8,
                "angular_velocity": {"x": 0.0, "y": 5e-5, "z": 5e-5},
                "linear_acceleration": {"x": 0.0, "y": 0.0, "z": 9.8}}, log_time=ns)
            wr.write_message("/turntable/joint_states", s_js, {
                "header": hdr, "name": names, "position": [0.1 * i for i in range(len(names))]},
                log_time=ns)
        wr.add_metadata("northfinder.site", {"latitude_deg": "45"})
        wr.finish()


def test_joint_selection(tmp_path, capsys):
    """Two joints, none named table: refused naming them; --joint picks one; a single joint is
    used whatever its name."""
    from northfinder.graph.io import read_log

    p = tmp_path / "j.mcap"
    _two_joint_log(p, ["arm", "wrist"])
    line = _one_error(capsys, main(["info", str(p)]), "no joint named 'table'")
    assert "'arm', 'wrist'" in line and "--joint" in line
    assert main(["info", str(p), "--joint", "wrist"]) == 0
    assert np.allclose(read_log(p, joint_name="wrist").theta_encoder, 0.1)
    q = tmp_path / "one.mcap"
    _two_joint_log(q, ["spindle"])
    assert np.allclose(read_log(q).theta_encoder, 0.0)
    _one_error(capsys, main(["info", str(q), "--joint", "wrist"]), "no joint named 'wrist'")


def _bad_log(src: Path, dst: Path, kind: str) -> None:
    """The log of ``src`` with accelerometers in g, gyros in deg/s, a dead axis or all zeros."""
    from northfinder.graph.io import LogWriter, read_log

    log = read_log(src)
    w, f = log.omega_ib_b.copy(), log.f_ib_b.copy()
    if kind == "g":
        f /= 9.80665
    elif kind == "degps":
        w = np.degrees(w)
    elif kind == "dead":
        w[:, 0] = 0.0
    else:
        w[:], f[:] = 0.0, 0.0
    with LogWriter(dst, site=log.site, truth=log.truth) as wr:
        wr.write_imu(log.t, w, f)
        wr.write_encoder(log.t_encoder, log.theta_encoder)


@pytest.fixture(scope="module")
def bad_logs(sim_dir):
    """One log per kind of unit / sensor mistake."""
    out = {}
    for kind in ("g", "degps", "dead", "zeros"):
        out[kind] = sim_dir / f"bad_{kind}.mcap"
        _bad_log(sim_dir / "x.mcap", out[kind], kind)
    return out


@pytest.mark.parametrize("kind", ["g", "degps", "dead", "zeros"])
@pytest.mark.parametrize("cmd", ["kf", "allan", "report", "calibrate", "smooth"])
def test_every_log_reading_command_validates(bad_logs, tmp_path, capsys, cmd, kind):
    """A log in g, in deg/s, with a dead axis or all zeros is refused by every estimator (kf gave
    rc 0 and a confident wrong heading before), and nothing is written."""
    extra = ["-o", str(tmp_path / "o")] if cmd in ("calibrate", "report") else []
    why = {"g": "in g", "degps": "deg/s", "dead": "dead", "zeros": "not near gravity"}[kind]
    _one_error(capsys, main([cmd, str(bad_logs[kind]), *extra, "--json",
                             str(tmp_path / "o.json")]), why)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("flag", ["--scenario", "--table"])
def test_fifo_as_scenario_or_table_is_refused(tmp_path, capsys, flag):
    """A FIFO given as --scenario or --table is refused at once (reading it would block)."""
    fifo = tmp_path / "f.csv"
    os.mkfifo(fifo)
    with _no_hang():
        _one_error(capsys, main(["simulate", "-o", str(tmp_path / "s.mcap"), "--profile", "custom",
                                 flag, str(fifo)]), "not a regular file")


def test_rosbag_folder_log_accepted_and_its_file_protected(sim_dir, tmp_path, capsys):
    """LOG may be a rosbag2 folder with one .mcap; an output onto that file is refused."""
    import shutil

    bag = tmp_path / "bag"
    bag.mkdir()
    shutil.copy(sim_dir / "x.mcap", bag / "bag_0.mcap")
    assert main(["info", str(bag), "--quiet", "--json", str(tmp_path / "i.json")]) == 0
    _one_error(capsys, main(["kf", str(bag), "--json", str(bag / "bag_0.mcap")]),
               "overwrite the input log")


def test_read_warnings_are_single_lines_and_quiet_silences_them(sim_dir, tmp_path, capsys):
    """A log cut short warns (LogWarning) as one 'northfinder: warning:' line without Python's
    file/line/source text; with --quiet stderr is empty."""
    data = (sim_dir / "x.mcap").read_bytes()
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[: int(len(data) * 0.9)])
    assert main(["kf", str(p), "--no-encoder"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err and all(line.startswith("northfinder: warning:") for line in err), err
    assert any("lost" in line or "trunc" in line for line in err), err
    assert not any("LogWarning" in line or ".py:" in line for line in err), err
    assert main(["kf", str(p), "--no-encoder", "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_interrupted_report_keeps_the_previous_report(sim_dir, tmp_path, capsys, monkeypatch):
    """Ctrl-C while report writes its plots: exit 130, the previous report folder untouched,
    no temporary folder left beside it."""
    import northfinder.graph.analysis.report as R

    old = tmp_path / "rep"
    old.mkdir()
    (old / "index.html").write_text("previous report")

    def half_written(log, est, series, out, *a, **k):
        (Path(out) / "heading.png").write_bytes(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(R, "write_report", half_written)
    assert main(["report", str(sim_dir / "x.mcap"), "-o", str(old), "--quiet"]) == 130
    assert [p.name for p in old.iterdir()] == ["index.html"]
    assert (old / "index.html").read_text() == "previous report"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_a_bug_is_one_line_and_the_traceback_on_request(sim_dir, capsys, monkeypatch):
    """An unexpected exception (a bug) is one 'internal error' line and exit 1, not a traceback;
    NORTHFINDER_DEBUG=1 lets it propagate."""
    import northfinder.graph.cli.info as I

    def broken(*a, **k):
        raise TypeError("unsupported operand")

    monkeypatch.setattr(I, "summarize", broken)
    assert main(["info", str(sim_dir / "x.mcap")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error: internal error (TypeError")
    monkeypatch.setenv("NORTHFINDER_DEBUG", "1")
    with pytest.raises(TypeError):
        main(["info", str(sim_dir / "x.mcap")])


def test_too_few_samples_per_keyframe_is_refused(tmp_path, capsys):
    """--keyframe-s 0.05 at 100 Hz (5 samples a keyframe; was 'NoiseModel has dimension 20
    instead of 18') is refused naming the shortest spacing that works."""
    p = tmp_path / "r100.mcap"
    assert main(["simulate", "-o", str(p), "--rate", "100", "--duration", "10", "--quiet"]) == 0
    _one_error(capsys, main(["smooth", str(p), "--keyframe-s", "0.05"]), "--keyframe-s >= 0.1")
