"""Signals as docs/cli-behaviour.md says: Ctrl-C exits 130, SIGTERM 143, SIGHUP 129, from the
first instruction of the command (a handler before the heavy imports) to its end; never a
traceback or an "internal error", never a `.part` file; SIGTERM / SIGHUP write nothing, and only
Ctrl-C makes `smooth --window` write the estimate of its last completed update. Subprocess tests,
few cases: the signal times are random (seeded) between 0 and 2 s into the command."""
from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from northfinder.graph.cli.main import main

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 60 s log (batch runs of ~2 s) and a 3600 s log (a window run of ~10 s on an idle
    2-core machine, so a signal 4 s in lands while it runs)."""
    d = tmp_path_factory.mktemp("sig")
    out = {"short": d / "short.mcap", "long": d / "long.mcap"}
    assert main(["simulate", "-o", str(out["short"]), "--duration", "60", "--quiet"]) == 0
    assert main(["simulate", "-o", str(out["long"]), "--duration", "3600", "--quiet"]) == 0
    return out


def _run_and_signal(argv: list[str], cwd: Path, sig: int, after_s: float
                    ) -> tuple[int, str]:
    p = subprocess.Popen([sys.executable, "-m", "northfinder", *argv], cwd=cwd,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    time.sleep(after_s)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    return p.returncode, err


@pytest.mark.parametrize("case", range(6))
def test_signal_at_a_random_time(case: int, logs: dict[str, Path], tmp_path: Path) -> None:
    """`smooth LOG --json OUT` signalled at a random time in 0-2 s: it finished (exit 0, the
    JSON written) or exits 128 + signal with one 'interrupted' line and no output; never a
    traceback, an internal error or a .part file."""
    rnd = random.Random(1000 + case)
    sig = SIGNALS[case % 3]
    after = rnd.uniform(case / 3, (case + 1) / 3)      # the six cases cover 0-2 s
    out = tmp_path / "o.json"
    rc, err = _run_and_signal(["smooth", str(logs["short"]), "--json", str(out)], tmp_path,
                              sig, after)
    assert "internal error" not in err, (after, err)
    assert not list(tmp_path.glob(".*part*")), list(tmp_path.iterdir())
    if "Traceback" in err:
        # only in Python's own start-up (site), before the first line of northfinder runs:
        # Python reports that itself (docs/cli-behaviour.md); nothing was written
        assert "init_import_site" in err and "northfinder/__init__" not in err, err
        assert not out.exists()
        return
    assert not list(tmp_path.glob(".*part*")), list(tmp_path.iterdir())
    if rc == 0:
        assert out.is_file()
        return
    # -sig: ended by the signal itself, during the interpreter's own start-up (nothing of
    # northfinder ran yet), or, for Ctrl-C, after the message (docs/cli-behaviour.md)
    assert rc in (128 + sig, -sig), (after, rc, err)
    if rc == -sig and out.exists():
        # the signal came during the interpreter's exit, after the command had committed its
        # output whole (atomic rename): the output is the finished one, not a partial one
        assert json.loads(out.read_text())["heading_deg"] is not None
        return
    assert not out.exists(), (after, rc)
    if rc == 128 + sig:
        assert err.strip().splitlines()[-1].startswith("northfinder: interrupted ("), err


def test_ctrl_c_keeps_the_window_estimate_sigterm_does_not(logs: dict[str, Path],
                                                          tmp_path: Path) -> None:
    """`smooth --window` into a long log: Ctrl-C after the first update exits 130 and writes
    the estimate of the last completed update (marked interrupted); SIGTERM exits 143 and
    writes nothing. The signal comes 4 s in, later (8, 16, 32 s) where a loaded machine had
    not finished the first update by then (that run must say it wrote nothing)."""
    import json

    argv = ["smooth", str(logs["long"]), "--window", "30", "--json"]
    a, b = tmp_path / "int.json", tmp_path / "term.json"
    for after in (4.0, 8.0, 16.0, 32.0):
        rc, err = _run_and_signal([*argv, str(a)], tmp_path, signal.SIGINT, after)
        if "no output written" not in err:
            break
        assert rc == 130 and not a.exists(), (after, rc, err)
    assert rc == 130 and "wrote the estimate from the data so far" in err, err
    assert json.loads(a.read_text())["interrupted"] is True
    rc, err = _run_and_signal([*argv, str(b)], tmp_path, signal.SIGTERM, 4.0)
    assert rc == 143 and "interrupted (SIGTERM)" in err and "Traceback" not in err, err
    assert not b.exists() and not list(tmp_path.glob(".*part*"))


def test_sigterm_leaves_an_existing_output_untouched(logs: dict[str, Path],
                                                     tmp_path: Path) -> None:
    """SIGTERM while `smooth` would replace an existing JSON: the old file stays as it was."""
    out = tmp_path / "o.json"
    out.write_text("{}\n")
    rc, err = _run_and_signal(["smooth", str(logs["long"]), "--json", str(out)], tmp_path,
                              signal.SIGTERM, 2.5)
    assert rc == 143, err
    assert out.read_text() == "{}\n" and not list(tmp_path.glob(".*part*"))
