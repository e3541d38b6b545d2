"""The output guard and atomic writes (graph/io/atomic.py): aliasing refused, special files,
symlinks, permission bits under the umask, folders swapped whole, signals clean up."""
from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from northfinder.graph.errors import NorthfinderError
from northfinder.graph.io.atomic import (
    atomic_dir,
    atomic_open,
    check_input_file,
    check_outputs,
    write_json,
)


@pytest.fixture
def umask():
    """Set the process umask for a test and restore it afterwards."""
    old = os.umask(0o022)
    os.umask(old)
    yield lambda m: os.umask(m)
    os.umask(old)


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_output_equal_to_input_refused_in_every_spelling(tmp_path, monkeypatch):
    """The same file as input and output is refused: plain, ../, ./, symlink and hard link."""
    log = tmp_path / "x.mcap"
    log.write_bytes(b"data")
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.mcap").symlink_to(log)
    os.link(log, tmp_path / "hard.mcap")
    monkeypatch.chdir(tmp_path)
    for out in ("x.mcap", "./x.mcap", "sub/../x.mcap", str(log), "link.mcap", "hard.mcap"):
        with pytest.raises(NorthfinderError, match="is the input LOG"):
            check_outputs({"LOG": "x.mcap"}, {"--json": out})


def test_two_outputs_on_one_path_refused(tmp_path):
    """Two outputs of one command on the same path (or one inside a folder output) are refused."""
    a = tmp_path / "a.json"
    with pytest.raises(NorthfinderError, match="same output"):
        check_outputs({}, {"-o": str(a), "--json": str(a)})
    (tmp_path / "rep").mkdir()
    with pytest.raises(NorthfinderError, match="same output"):
        check_outputs({}, {"-o": str(tmp_path / "rep"), "--json": str(tmp_path / "rep" / "e.json")},
                      dir_outputs=("-o",))


def test_folder_output_containing_an_input_refused(tmp_path):
    """report -o DIR where DIR holds the input log is refused (the swap would delete it)."""
    (tmp_path / "x.mcap").write_bytes(b"d")
    (tmp_path / "index.html").write_text("old report")
    with pytest.raises(NorthfinderError, match="contains the input"):
        check_outputs({"LOG": str(tmp_path / "x.mcap")}, {"-o": str(tmp_path)}, dir_outputs=("-o",))


def test_foreign_nonempty_folder_refused_as_report_output(tmp_path):
    """A non-empty folder that is not a previous report is never replaced by a report."""
    (tmp_path / "thesis.tex").write_text("precious")
    with pytest.raises(NorthfinderError, match="not a northfinder report"):
        check_outputs({}, {"-o": str(tmp_path)}, dir_outputs=("-o",))


def test_special_files_refused_and_char_device_written_through(tmp_path):
    """A FIFO output is refused; /dev/null is accepted, written through and stays a device."""
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    with pytest.raises(NorthfinderError, match="special file"):
        check_outputs({}, {"--json": str(fifo)})
    check_outputs({}, {"--json": "/dev/null", "-o": "/dev/null"})
    write_json("/dev/null", {"a": 1})
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert not list(Path("/dev").glob(".null.*.part"))


def test_missing_output_folder_is_an_error_not_created(tmp_path):
    """An output in a folder that does not exist is refused and the folder is not created."""
    with pytest.raises(NorthfinderError, match="does not exist"):
        check_outputs({}, {"--json": str(tmp_path / "nodir" / "x.json")})
    with pytest.raises(NorthfinderError, match="does not exist"):
        write_json(tmp_path / "nodir" / "x.json", {})
    assert not (tmp_path / "nodir").exists()


def test_directory_as_file_output_refused(tmp_path):
    """A folder given where a file is written is a clear error (not Errno 21 at the end)."""
    with pytest.raises(NorthfinderError, match="is a directory"):
        check_outputs({}, {"--json": str(tmp_path)})


def test_input_must_be_a_regular_file(tmp_path):
    """A FIFO, a device or a folder as input is refused at once (reading it would block)."""
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    for p, msg in ((fifo, "not a regular file"), (Path("/dev/zero"), "not a regular file"),
                   (tmp_path, "is a directory"), (tmp_path / "none", "no such file")):
        with pytest.raises(NorthfinderError, match=msg):
            check_input_file("LOG", p)


def test_symlink_output_writes_through_to_its_target(tmp_path):
    """A symlink output replaces its target's content; the link stays a link."""
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_json(link, {"new": True})
    assert link.is_symlink() and '"new": true' in target.read_text()


@pytest.mark.parametrize("mask,expected", [(0o022, 0o644), (0o077, 0o600)])
def test_new_file_mode_honours_the_umask(tmp_path, umask, mask, expected):
    """A new output gets 0666 & ~umask (not mkstemp's 0600)."""
    umask(mask)
    p = tmp_path / "o.json"
    write_json(p, {})
    assert _mode(p) == expected


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_replaced_file_keeps_its_mode(tmp_path, umask, mask):
    """Replacing an existing output keeps that file's permission bits, whatever the umask."""
    umask(mask)
    p = tmp_path / "o.json"
    p.write_text("old")
    os.chmod(p, 0o640)
    with atomic_open(p) as fh:
        fh.write("new")
    assert p.read_text() == "new" and _mode(p) == 0o640


def test_interrupted_folder_write_leaves_the_old_folder(tmp_path):
    """Ctrl-C while a folder is written: the previous folder is intact, no temporary is left."""
    out = tmp_path / "rep"
    out.mkdir()
    (out / "index.html").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_dir(out) as tmp:
            (tmp / "index.html").write_text("half")
            raise KeyboardInterrupt
    assert (out / "index.html").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_folder_write_swaps_in_whole(tmp_path, umask):
    """A finished folder replaces the old one entirely (stale files go), mode from the umask."""
    umask(0o022)
    out = tmp_path / "rep"
    out.mkdir()
    (out / "stale.png").write_text("old")
    with atomic_dir(out) as tmp:
        (tmp / "index.html").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["index.html"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
    new = tmp_path / "new"
    with atomic_dir(new) as tmp:
        (tmp / "index.html").write_text("x")
    assert _mode(new) == 0o755


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_signal_during_simulate_leaves_no_part_file(tmp_path, sig):
    """SIGTERM / SIGHUP to a running ten-hour simulate: exit 128+signal, no log written and no
    .part file (only Ctrl-C keeps the samples so far, docs/cli-behaviour.md). (Ten hours, not
    one: an hour is written in ~3.6 s, and once, in CI, it had ended before the signal came.)"""
    out = tmp_path / "x.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "northfinder.graph.cli.main", "simulate",
                             "-o", str(out), "--duration", "36000", "--quiet"],
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    deadline = time.time() + 60
    while not list(tmp_path.glob(".*.part")) and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert not list(tmp_path.glob(".*part*")), list(tmp_path.iterdir())
    assert not out.exists()
    assert "interrupted" in err and "Traceback" not in err


@pytest.mark.parametrize("mask,expected", [(0o022, 0o644), (0o077, 0o600)])
def test_simulated_log_mode_honours_the_umask(tmp_path, umask, mask, expected):
    """simulate -o (the MCAP writer's own temporary file) also gets 0666 & ~umask, and a log it
    replaces keeps its mode."""
    from northfinder.graph.cli.main import main

    umask(mask)
    out = tmp_path / "s.mcap"
    assert main(["simulate", "-o", str(out), "--duration", "1", "--quiet"]) == 0
    assert _mode(out) == expected
    os.chmod(out, 0o604)
    assert main(["simulate", "-o", str(out), "--duration", "1", "--quiet"]) == 0
    assert _mode(out) == 0o604
    assert main(["simulate", "-o", "/dev/null", "--duration", "1", "--quiet"]) == 0
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_folder_swap_without_renameat2(tmp_path, monkeypatch):
    """Where the one-step exchange is unavailable the two-rename fallback swaps the folder the
    same way: new content in place, the old folder gone, nothing left beside it."""
    import northfinder.graph.io.atomic as A

    monkeypatch.setattr(A, "_exchange", lambda a, b: False)
    out = tmp_path / "rep"
    out.mkdir()
    (out / "old.png").write_text("old")
    with atomic_dir(out) as tmp:
        (tmp / "index.html").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["index.html"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_output_under_a_file_is_one_clear_line(tmp_path):
    """An output whose folder is a file (was '[Errno 17] File exists' from mkdir) is refused."""
    (tmp_path / "f").write_text("x")
    with pytest.raises(NorthfinderError, match="is a file, not a folder"):
        check_outputs({}, {"-o": str(tmp_path / "f" / "rep")}, dir_outputs=("-o",))


def test_bench_refuses_an_input_inside_its_output_folder(tmp_path, capsys):
    """`bench mc --crb-from DIR/mc.json --out DIR` is refused before any work (mc would write
    DIR/mc.json over its own input); the input is untouched; an input elsewhere passes the guard."""
    from northfinder.graph.cli.bench import guard_bench_outputs
    from northfinder.graph.cli.main import main

    out = tmp_path / "mc"
    out.mkdir()
    crb = out / "mc.json"
    crb.write_text("{}")
    before = crb.read_bytes()
    rc = main(["bench", "mc", "--crb-from", str(crb), "--out", str(out), "--quick"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("northfinder: error: --crb-from")
    assert crb.read_bytes() == before
    with pytest.raises(Exception, match="inside the output folder"):
        guard_bench_outputs("mc", ["--summarise", "a.json", str(crb), "--out=" + str(out)])
    guard_bench_outputs("mc", ["--crb-from", str(crb), "--out", str(tmp_path / "other")])
    (tmp_path / "afile").write_text("x")
    with pytest.raises(Exception, match="not a folder"):
        guard_bench_outputs("mc", ["--out", str(tmp_path / "afile")])
