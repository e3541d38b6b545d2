"""convert --format psins-imu: PSINS's text ``.imu`` (header + integer counts) into a log."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from northfinder.factors.units import ARCSEC
from northfinder.graph.cli.main import main
from northfinder.graph.io.convert import ConvertError, ConvertOptions, read_foreign_table

HEADER = ("% PSINS-format SIMU log file.\n%   comments\n\n"
          "0.0 0.0 -90.6 0 0 0\n"
          "34.25 108.9 380.0 0.0 10.0 9.78\n"
          "0.1 0.1 0.1 125.0 125.0 125.0\n")


def _write(path: Path, counts: np.ndarray, header: str = HEADER) -> Path:
    rows = "\n".join(" ".join(str(int(c)) for c in r) for r in counts)
    path.write_text(header + rows + "\n")
    return path


def test_counts_become_interval_means_with_the_header_rate_and_site(tmp_path):
    """Each count row becomes dtheta/dt = count x 0.1" / 10 ms and dv/dt = count x 125 ug s x g
    / 10 ms, on a 100 Hz grid, with the header's latitude and height as the site."""
    rng = np.random.default_rng(3)
    counts = np.column_stack([rng.integers(-5, 6, (200, 3)), rng.integers(75, 85, (200, 3))])
    log = read_foreign_table(_write(tmp_path / "a.imu", counts), ConvertOptions("psins-imu"))
    assert log.n == 200 and log.interval_mean
    np.testing.assert_allclose(np.diff(log.t), 0.01, atol=1e-9)
    np.testing.assert_allclose(log.omega_ib_b, counts[:, :3] * 0.1 * ARCSEC / 0.01, rtol=1e-12)
    np.testing.assert_allclose(log.f_ib_b, counts[:, 3:] * 125e-6 * 9.78 / 0.01, rtol=1e-12)
    assert log.site["latitude_deg"] == 34.25 and log.site["height_m"] == 380.0


def test_flags_override_the_header(tmp_path):
    """--lat and --rate given on the command line win over the header's."""
    counts = np.tile([0, 0, 1, 0, 0, 80], (50, 1))
    log = read_foreign_table(_write(tmp_path / "a.imu", counts),
                             ConvertOptions("psins-imu", rate_hz=200.0, lat_deg=10.0))
    np.testing.assert_allclose(np.diff(log.t), 0.005, atol=1e-9)
    assert log.site["latitude_deg"] == 10.0


@pytest.mark.parametrize("text, words", [
    (HEADER + "1 2 3 4 5\n" * 3, "6 integers"),
    (HEADER + "1 2 3 4 5 6.5\n" * 3, "integers"),
    (HEADER.replace("34.25 108.9 380.0 0.0 10.0 9.78", "34.25 x"), "header row"),
    (HEADER, "data line"),
])
def test_files_it_cannot_read_are_refused_with_one_line(tmp_path, capsys, text, words):
    """A cut row, a non-integer count, a broken header or no counts: exit 2, one error line
    naming the file, no output written."""
    src = tmp_path / "bad.imu"
    src.write_text(text)
    out = tmp_path / "o.mcap"
    assert main(["convert", str(src), "-o", str(out), "--format", "psins-imu"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:") and "bad.imu" in err[0]
    assert words in err[0] and not out.exists()


def test_a_binary_file_is_refused(tmp_path):
    """A binary file given as a text .imu is named as not plain text."""
    src = tmp_path / "b.imu"
    src.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConvertError, match="not plain text"):
        read_foreign_table(src, ConvertOptions("psins-imu"))
