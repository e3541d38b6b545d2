"""The real static RLG recording (PSINS ``lasergyro.imu``, 31 min at 100 Hz, header heading
90.6 deg, which a peer's inertial-frame alignment confirms on every segment): with the moving
base, plain ``smooth`` on the whole log and its halves is near 90.6 deg and the halves agree.
The recording is not in the repository (workplace rule): the test skips unless
``$NORTHFINDER_REAL_DATA/lasergyro.imu`` (default /work/data) exists."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from northfinder.factors.units import ARCSEC

PATH = Path(os.environ.get("NORTHFINDER_REAL_DATA", "/work/data")) / "lasergyro.imu"
pytestmark = [pytest.mark.skipif(not PATH.is_file(), reason=f"{PATH} not present (set "
                                 "NORTHFINDER_REAL_DATA to its folder)"), pytest.mark.slow]
#: the header's (and the peer alignment's) heading [deg]
PEER_HEADING_DEG = 90.6
HALF_S = 923.5


def _convert(tmp: Path, t0: float, t1: float | None) -> Path:
    """Rows [t0, t1) s of the PSINS text file (``%`` comments, three header rows: attitude;
    lat, lon, height, t0, interval [ms], g; scales [arcsec], [ug s] per count; then counts)
    through a PSINS ``.bin`` and ``northfinder convert --format psins-bin``."""
    from northfinder.graph.cli.main import main

    rows = [ln for ln in PATH.read_text().splitlines()
            if ln.strip() and not ln.lstrip().startswith("%")]
    head = [np.array(r.split(), float) for r in rows[:3]]
    counts = np.loadtxt(rows[3:], dtype=np.float64)
    dt, g = float(head[1][4]) / 1000.0, float(head[1][5])
    th, dv = counts[:, :3] * head[2][:3] * ARCSEC, counts[:, 3:6] * head[2][3:6] * 1e-6 * g
    k0, k1 = int(round(t0 / dt)), (len(th) if t1 is None else int(round(t1 / dt)))
    t = np.arange(1, k1 - k0 + 1) * dt
    b = tmp / f"seg{k0}.bin"
    np.ascontiguousarray(np.column_stack([th[k0:k1], dv[k0:k1], t]), dtype="<f8").tofile(b)
    out = tmp / f"seg{k0}.mcap"
    assert main(["convert", str(b), "-o", str(out), "--format", "psins-bin", "--rate",
                 f"{1.0 / dt:g}", "--lat", f"{head[1][0]}", "--height", f"{head[1][2]}",
                 "--quiet"]) == 0
    return out


def _smooth(log: Path, *extra: str) -> dict:
    from northfinder.graph.cli.main import main

    out = log.with_suffix(f".{len(extra)}.json")
    assert main(["smooth", str(log), *extra, "--json", str(out), "--quiet"]) == 0
    return json.loads(out.read_text())


def test_moving_base_heading_matches_the_peer_and_the_halves_agree(tmp_path):
    """smooth --moving-base with the navigation-grade noise model: the whole log within
    0.1 deg of 90.6 deg (fixed base: 88.3 deg) with a significant base tilt reported, and the
    first and last halves within 0.1 deg of each other. That noise does not fit this dithered,
    quantised RLG (chi2/dof ~2e4), so the sigmas are not checked here (the model is named
    with --imu so that the run is not re-solved with noise levels from the log, and the axis
    held rigid so that the spline, not a free tilt per keyframe, carries the tilt)."""
    d = {k: _smooth(_convert(tmp_path, t0, t1), "--moving-base", "--imu", "navgrade",
                    "--tilt-arcsec", "0.01")
         for k, (t0, t1) in {"whole": (0.0, None), "first": (0.0, HALF_S),
                             "last": (HALF_S, None)}.items()}
    assert abs(d["whole"]["heading_deg"] - PEER_HEADING_DEG) < 0.1
    assert abs(d["first"]["heading_deg"] - d["last"]["heading_deg"]) < 0.1
    assert d["whole"]["base_motion"]["significant"]
    assert d["whole"]["base_motion"]["total_tilt_change_deg"] > 0.1
