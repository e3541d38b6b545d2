"""`northfinder convert` refuses what it cannot map (repeated or empty header names, bytes beyond
whole PSINS rows, non-real `.mat` arrays, gaps without a known interval, stamps and values no
IMU writes) in one line naming the file, and keeps every other command's output rules (never a
FIFO or device replaced, no folder created, the user's umask) — also for `LogWriter` used from
Python. A hypothesis strategy feeds random CSV and PSINS files through it: exit 0 or 2, one line,
never a traceback, the input unchanged."""
from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.sparse
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from northfinder.graph.cli.main import main
from northfinder.graph.io import LogWriter

HEADER = "timestamp,omega_x,omega_y,omega_z,alpha_x,alpha_y,alpha_z"
N_ROWS = 400


def _rows(n: int = N_ROWS) -> list[str]:
    """Kalibr rows: 100 Hz ns stamps, a resting IMU (earth rate and gravity) with seeded noise."""
    rng = np.random.default_rng(3)
    t0 = 1_767_225_600_000_000_000
    w = np.array([1e-5, -2e-5, 5e-5]) + 1e-6 * rng.standard_normal((n, 3))
    f = np.array([0.01, 0.02, 9.806]) + 1e-3 * rng.standard_normal((n, 3))
    return [f"{t0 + k * 10_000_000}," + ",".join(f"{v:.10g}" for v in (*w[k], *f[k]))
            for k in range(n)]


def _psins(n: int = 3000) -> np.ndarray:
    """A PSINS imu array [wm vm t] at 100 Hz: a resting IMU with seeded noise."""
    rng = np.random.default_rng(4)
    t = np.arange(1, n + 1) / 100.0
    w = np.array([1e-5, -2e-5, 5e-5]) + 1e-6 * rng.standard_normal((n, 3))
    f = np.array([0.01, 0.02, 9.806]) + 1e-3 * rng.standard_normal((n, 3))
    return np.column_stack([w / 100.0, f / 100.0, t])


def _csv(text: str) -> Callable[[Path], tuple[Path, str]]:
    def make(d: Path) -> tuple[Path, str]:
        p = d / "in.csv"
        p.write_text(text)
        return p, "kalibr-csv"
    return make


def _row_changed(col: int, value: str) -> Callable[[Path], tuple[Path, str]]:
    rows = _rows()
    cells = rows[5].split(",")
    cells[col] = value
    rows[5] = ",".join(cells)
    return _csv(HEADER + "\n" + "\n".join(rows) + "\n")


def _bin(arr: np.ndarray, tail: bytes = b"") -> Callable[[Path], tuple[Path, str]]:
    def make(d: Path) -> tuple[Path, str]:
        p = d / "in.bin"
        p.write_bytes(arr.astype("<f8").tobytes() + tail)
        return p, "psins-bin"
    return make


def _mat(value: object) -> Callable[[Path], tuple[Path, str]]:
    def make(d: Path) -> tuple[Path, str]:
        p = d / "in.mat"
        scipy.io.savemat(str(p), {"imu": value})
        return p, "psins-mat"
    return make


def _cell() -> np.ndarray:
    c = np.empty((2, 1), dtype=object)
    c[0, 0] = c[1, 0] = _psins(10)
    return c


def _text_mat(d: Path) -> tuple[Path, str]:
    p = d / "in.mat"
    p.write_text("this is a text file\n" * 50)
    return p, "psins-mat"


def _gap() -> np.ndarray:
    a = _psins()
    a[1500:, 6] += 0.5
    return a


CASES = {
    "repeated header": (_csv("timestamp,gyro,gyro,gyro,acc,acc,acc\n" + "\n".join(_rows()) + "\n"),
                        "header name 'gyro' is repeated"),
    "empty header": (_csv("timestamp,,,,a,b,c\n" + "\n".join(_rows()) + "\n"),
                     "header column 2 has no name"),
    "huge field": (_row_changed(1, "1" * 200_000), "not a CSV line of numbers"),
    "25-digit stamp": (_row_changed(0, "1" * 25), "does not fit 64-bit nanoseconds"),
    "1e300 value": (_row_changed(3, "1e300"), "impossible IMU value at data row 6"),
    "bin tail": (_bin(_psins(), b"abc"), "3 bytes left over"),
    "gap without rate": (_bin(_gap()), "a gap, and the interval of the increment"),
    "complex mat": (_mat(_psins() + 1j * _psins()), "is a complex array"),
    "struct mat": (_mat({"a": _psins(10)}), "is a struct"),
    "cell mat": (_mat(_cell()), "is a cell array"),
    "sparse mat": (_mat(scipy.sparse.csr_matrix(_psins(10))), "is a sparse matrix"),
    "string mat": (_mat("hello"), "is text"),
    "text as mat": (_text_mat, "is not a readable MATLAB .mat file"),
}


def _one_error(capsys: pytest.CaptureFixture[str], name: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error: "), err
    assert name in err[0], err[0]
    return err[0]


@pytest.mark.parametrize("case", list(CASES))
def test_unmappable_input_is_one_line(case: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """Each input convert cannot map is exit 2 with one line naming the file and the fault;
    nothing is written and the input is unchanged."""
    make, fragment = CASES[case]
    src, fmt = make(tmp_path)
    before = src.read_bytes()
    out = tmp_path / "o.mcap"
    assert main(["convert", str(src), "-o", str(out), "--format", fmt, "--lat", "45"]) == 2
    assert fragment in _one_error(capsys, src.name)
    assert not out.exists() and src.read_bytes() == before
    assert not list(tmp_path.glob(".*part"))


def test_whole_rows_and_stated_rate_convert(tmp_path: Path) -> None:
    """The same PSINS rows without the tail convert, so the refusals above are about the fault."""
    src, _ = _bin(_psins())(tmp_path)
    assert main(["convert", str(src), "-o", str(tmp_path / "o.mcap"), "--format", "psins-bin",
                 "--lat", "45", "--quiet"]) == 0


# -- output rules -----------------------------------------------------------------------------
@pytest.fixture
def kalibr(tmp_path: Path) -> Path:
    p = tmp_path / "imu0.csv"
    p.write_text(HEADER + "\n" + "\n".join(_rows()) + "\n")
    return p


def _convert(src: Path, out: str) -> int:
    return main(["convert", str(src), "-o", out, "--format", "kalibr-csv", "--quiet"])


def test_fifo_output_is_refused(kalibr: Path, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    """-o FIFO is refused, and the FIFO stays a FIFO."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    assert _convert(kalibr, str(fifo)) == 2
    assert "special file" in _one_error(capsys, "fifo")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_missing_folder_and_dot_are_refused(kalibr: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """-o into a missing folder creates nothing; -o . is a clear 'is a directory' error."""
    assert _convert(kalibr, str(tmp_path / "nodir" / "x.mcap")) == 2
    assert "does not exist" in _one_error(capsys, "nodir")
    assert not (tmp_path / "nodir").exists()
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert _convert(kalibr, ".") == 2
    finally:
        os.chdir(cwd)
    assert "is a directory" in _one_error(capsys, "-o .")
    assert not list(tmp_path.glob(".*part"))


@pytest.mark.skipif(os.geteuid() != 0, reason="mknod of a character device needs root")
def test_character_device_is_written_through(kalibr: Path, tmp_path: Path) -> None:
    """-o a character device (a null device node made in tmp, never the real /dev/null) writes
    through it: the node stays a character device."""
    node = tmp_path / "null"
    os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    assert _convert(kalibr, str(node)) == 0
    assert stat.S_ISCHR(os.stat(node).st_mode)


@pytest.mark.parametrize("mask,expected", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_umask_for_convert_and_logwriter(kalibr: Path, tmp_path: Path, mask: int,
                                         expected: int) -> None:
    """convert's output and a LogWriter file from Python get 0666 & ~umask (not mkstemp's
    0600)."""
    old = os.umask(mask)
    try:
        out = tmp_path / "c.mcap"
        assert _convert(kalibr, str(out)) == 0
        assert stat.S_IMODE(os.stat(out).st_mode) == expected
        lw = tmp_path / "w.mcap"
        with LogWriter(lw, site={}) as w:
            w.write_imu(np.arange(10) * 0.01, np.zeros((10, 3)), np.tile([0, 0, 9.8], (10, 1)))
        assert stat.S_IMODE(os.stat(lw).st_mode) == expected
    finally:
        os.umask(old)


def test_logwriter_refuses_fifo_and_missing_folder(tmp_path: Path) -> None:
    """LogWriter from Python: a FIFO is not replaced and a missing folder is not created."""
    from northfinder.graph.errors import NorthfinderError

    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    with pytest.raises(NorthfinderError, match="special file"):
        LogWriter(fifo, site={}).open()
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    with pytest.raises(NorthfinderError, match="does not exist"):
        LogWriter(tmp_path / "nodir" / "x.mcap", site={}).open()
    assert not (tmp_path / "nodir").exists()


# -- fuzz -------------------------------------------------------------------------------------
_CELL = st.one_of(
    st.integers(-2**70, 2**70).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", " ", "x", "1e300", "-0", "nan", "1,2", '"', "\t"]),
)


@st.composite
def csv_files(draw: st.DrawFn) -> str:
    """A CSV: a header (maybe repeated / empty names) and rows mixing good and odd cells."""
    names = draw(st.lists(st.sampled_from(["timestamp", "omega_x", "omega_y", "omega_z", "alpha_x",
                                           "alpha_y", "alpha_z", "", "g", "t"]),
                          min_size=0, max_size=9))
    good = _rows(draw(st.integers(0, 30)))
    odd = draw(st.lists(st.lists(_CELL, min_size=0, max_size=9).map(",".join), max_size=5))
    rows = good + odd
    if draw(st.booleans()):
        rows = draw(st.permutations(rows))
    sep = draw(st.sampled_from([",", ";", "\t"]))
    return "\n".join([sep.join(names)] + [r.replace(",", sep) for r in rows]) + "\n"


@st.composite
def psins_files(draw: st.DrawFn) -> bytes:
    """A PSINS .bin: whole or cut rows, odd values and time columns."""
    n = draw(st.integers(0, 60))
    a = _psins(max(n, 1))[:n]
    for _ in range(draw(st.integers(0, 4))):
        if n:
            a[draw(st.integers(0, n - 1)), draw(st.integers(0, 6))] = draw(
                st.floats(allow_nan=True, allow_infinity=True, width=64))
    return a.astype("<f8").tobytes() + draw(st.binary(max_size=13))


def _fuzz_one(tmp: Path, name: str, data: bytes | str, fmt: str,
              capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp / name
    (src.write_text if isinstance(data, str) else src.write_bytes)(data)  # type: ignore[operator]
    before = src.read_bytes()
    out = tmp / "o.mcap"
    if out.exists():
        out.unlink()
    rc = main(["convert", str(src), "-o", str(out), "--format", fmt, "--quiet"])
    err = capsys.readouterr().err
    assert rc in (0, 2), err
    assert "Traceback" not in err and "internal error" not in err, err
    if rc == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("northfinder: error: ") and name in lines[0]
        assert not out.exists()
    assert src.read_bytes() == before


_FUZZ = settings(max_examples=280, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.function_scoped_fixture,
                                        HealthCheck.too_slow])


@_FUZZ
@given(text=csv_files())
def test_fuzz_kalibr_csv(text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Random Kalibr CSV files: exit 0, or 2 with one line naming the file; never a traceback."""
    _fuzz_one(tmp_path, "fz.csv", text, "kalibr-csv", capsys)


@_FUZZ
@given(data=psins_files())
def test_fuzz_psins_bin(data: bytes, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Random PSINS .bin files: exit 0, or 2 with one line naming the file; never a traceback."""
    _fuzz_one(tmp_path, "fz.bin", data, "psins-bin", capsys)


def test_estimators_checks_run_at_convert(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """A lab CSV in g declared as m/s^2 is refused by convert with the estimators' own units
    message (naming the file), instead of being written for smooth to refuse later."""
    src = Path(__file__).resolve().parents[1] / "examples" / "data" / "lab_imu.csv"
    out = tmp_path / "o.mcap"
    argv = ["convert", str(src), "-o", str(out), "--format", "csv", "--lat", "45", "--columns",
            "t=time_ms,gx=gyro_x_dps,gy=gyro_y_dps,gz=gyro_z_dps,ax=acc_x_g,ay=acc_y_g,az=acc_z_g",
            "--time-unit", "ms", "--gyro-unit", "deg/s", "--samples", "mean", "--accel-unit"]
    assert main([*argv, "m/s^2"]) == 2
    assert "looks like it is in g" in _one_error(capsys, "lab_imu.csv")
    assert not out.exists()
    assert main([*argv, "g", "--quiet"]) == 0
