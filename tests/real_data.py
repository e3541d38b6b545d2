"""Real IMU recordings for the tests: where they live, their checksums, a bridge to ``convert``,
and a peer's inertial-frame coarse alignment (PSINS ``aligni0``) to compare our answers with.

The recordings are NOT part of the repository (public data are fetched by the developer, never
committed): a test that needs one skips unless it is present at ``$NORTHFINDER_REAL_DATA/<name>``
(default ``/work/data``) with the SHA-256 below. Sources, licences and facts are in
benchmarks/RESULTS.md ("Real recordings").

The peer (``aligni0``) works in the inertial frame ``n0`` (the local ENU frame frozen at the first
sample) and the initial body frame ``b0``::

    C_b0b(t) = prod_k Exp(dtheta_k),   v_b0(t) = sum_k C_b0b(t_{k-1}) (dv_k + dtheta_k x dv_k/2),
    v_n0(t)  = int_0^t Exp(omega_ie_n s) f_n ds,    f_n = (0, 0, g),

and ``C_n0b0`` is the TRIAD (double-vector) solution of ``v_n0(t_i) = C_n0b0 v_b0(t_i)`` at
``t = T/2`` and ``t = T``; then ``C_nb(T) = Exp(omega_ie_n T)^T C_n0b0 C_b0b(T)``. A slowly tilting
base is attitude to it (the gyros integrate the tilt), so its heading does not wander with the
tilt rate; it estimates no gyro bias (a bias ``b_E`` east gives ``b_E / (omega_ie cos L)`` rad of
heading, 0.002 deg/h -> 0.01 deg here).

``python -m tests.real_data [FILE] [--workdir DIR]`` runs the measurements of benchmarks/RESULTS.md
("Real recordings") on a PSINS text ``.imu`` file: convert, info, allan, smooth, smooth --imu,
kf, on the whole log and on segments, with the peer on the same segments.
"""
from __future__ import annotations

import hashlib
import math
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from northfinder.factors.earth import omega_ie_n
from northfinder.factors.units import ARCSEC, DEG

#: the environment variable naming the folder with the recordings
REAL_DATA_ENV = "NORTHFINDER_REAL_DATA"
DEFAULT_REAL_DATA_DIR = "/work/data"

#: WangShanpeng/PSINS data/lasergyro.imu (PSINS toolbox, BSD 2-clause): 1847 s static, 100 Hz,
#: dithered RLG SINS, 34.246 N 108.910 E 380 m, header yaw -90.6 deg (heading 90.6 deg)
LASERGYRO = "lasergyro.imu"
SHA256 = {LASERGYRO: "5de921e75f690c91ce6b7d3e811e547e050c4f1d000f648f537a59521206ba4d"}
#: header heading of lasergyro.imu [deg] (PSINS yaw is counter-clockwise: heading = -yaw)
LASERGYRO_HEADER_HEADING_DEG = 90.6


def real_data_path(name: str) -> Path | None:
    """Path of recording ``name`` if present with its checksum, else None."""
    p = Path(os.environ.get(REAL_DATA_ENV, DEFAULT_REAL_DATA_DIR)) / name
    if not p.is_file():
        return None
    if hashlib.sha256(p.read_bytes()).hexdigest() != SHA256[name]:
        return None
    return p


@dataclass(frozen=True)
class PsinsImuText:
    """A PSINS text ``.imu`` file: header and the increments in SI.

    Attributes
    ----------
    att0_deg : ndarray, shape (3,)
        pitch, roll, yaw from the header [deg] (PSINS: yaw counter-clockwise from north).
    lat_deg, lon_deg, height_m : float
        Site.
    dt_s : float
        Sample interval [s].
    g_mps2 : float
        Gravity the accelerometer scale refers to [m/s^2].
    dtheta : ndarray, shape (N, 3)
        Angle increments [rad].
    dv : ndarray, shape (N, 3)
        Velocity increments [m/s].
    """

    att0_deg: np.ndarray
    lat_deg: float
    lon_deg: float
    height_m: float
    dt_s: float
    g_mps2: float
    dtheta: np.ndarray
    dv: np.ndarray

    @property
    def header_heading_deg(self) -> float:
        """Heading clockwise from north [deg] of the header's yaw."""
        return float((-self.att0_deg[2]) % 360.0)


def read_psins_imu_text(path: str | os.PathLike[str]) -> PsinsImuText:
    """Read PSINS's text ``.imu`` (``imufile``): ``%`` comments, three header rows (attitude deg +
    velocity; lat, lon deg, height, t0, interval ms, g; scales arcsec and ug*s per count), then
    integer counts ``gx gy gz ax ay az`` per row."""
    rows = [ln for ln in Path(path).read_text().splitlines()
            if ln.strip() and not ln.lstrip().startswith("%")]
    head = [np.array(r.split(), float) for r in rows[:3]]
    counts = np.loadtxt(rows[3:], dtype=np.float64)
    if counts.ndim != 2 or counts.shape[1] < 6:
        raise ValueError(f"{path}: expected rows of 6 counts, got shape {counts.shape}")
    g = float(head[1][5])
    gs = head[2][:3] * ARCSEC
    as_ = head[2][3:6] * 1e-6 * g
    return PsinsImuText(att0_deg=head[0][:3], lat_deg=float(head[1][0]),
                        lon_deg=float(head[1][1]), height_m=float(head[1][2]),
                        dt_s=float(head[1][4]) / 1000.0, g_mps2=g,
                        dtheta=counts[:, :3] * gs, dv=counts[:, 3:6] * as_)


def write_psins_bin(rec: PsinsImuText, path: str | os.PathLike[str],
                    rows: slice = slice(None)) -> Path:
    """Write rows of ``rec`` as PSINS ``binfile`` float64 ``[wm vm t]`` (``convert --format
    psins-bin`` reads it); ``t`` is the interval's end from the first row kept."""
    th, dv = rec.dtheta[rows], rec.dv[rows]
    t = np.arange(1, len(th) + 1) * rec.dt_s
    arr = np.ascontiguousarray(np.column_stack([th, dv, t]), dtype="<f8")
    arr.tofile(path)
    return Path(path)


def aligni0_heading(dtheta: np.ndarray, dv: np.ndarray, dt: float, lat_rad: float,
                    g: float = 9.80, block: int = 100) -> tuple[float, float, float]:
    """Heading, pitch, roll [deg] at the end of a static stretch by inertial-frame alignment.

    Parameters
    ----------
    dtheta, dv : ndarray, shape (N, 3)
        Angle [rad] and velocity [m/s] increments (ENU site, body right-forward-up).
    dt : float
        Sample interval [s].
    lat_rad : float
        Latitude [rad].
    g : float
        Gravity [m/s^2] (only its direction matters to TRIAD).
    block : int
        Samples composed at once (vectorised over blocks); the last ``N mod block`` are dropped.
    """
    nb = len(dtheta) // block
    th = dtheta[:nb * block].reshape(nb, block, 3)
    dvc = (dv[:nb * block] + 0.5 * np.cross(dtheta[:nb * block], dv[:nb * block])).reshape(
        nb, block, 3)
    Cin = Rotation.identity(nb)                    # C_{block start, sample start}, all blocks
    v_blk = np.zeros((nb, 3))
    for j in range(block):
        v_blk += Cin.apply(dvc[:, j])
        Cin = Cin * Rotation.from_rotvec(th[:, j])
    C = [Rotation.identity()]                      # C_b0b at the block starts, then the end
    for i in range(nb):
        C.append(C[-1] * Cin[i])
    v_b0 = np.cumsum(Rotation.concatenate(C[:-1]).apply(v_blk), axis=0)   # at block ends
    w = omega_ie_n(lat_rad)
    t = np.arange(1, nb * block + 1) * dt
    f_n0 = Rotation.from_rotvec(np.outer(t - 0.5 * dt, w)).apply([0.0, 0.0, g])
    v_n0 = np.cumsum(f_n0 * dt, axis=0)[block - 1::block]
    i1, i2 = nb // 2 - 1, nb - 1
    C_n0b0 = _triad(v_n0[i1], v_n0[i2]) @ _triad(v_b0[i1], v_b0[i2]).T
    C_nb = Rotation.from_rotvec(w * t[-1]).as_matrix().T @ C_n0b0 @ C[-1].as_matrix()
    heading = math.degrees(math.atan2(C_nb[0, 1], C_nb[1, 1])) % 360.0
    pitch = math.degrees(math.asin(C_nb[2, 1]))
    roll = math.degrees(math.atan2(-C_nb[2, 0], C_nb[2, 2]))
    return heading, pitch, roll


def _triad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orthonormal frame (columns) of ``a`` and ``b``: the double-vector attitude's basis."""
    e1 = a / np.linalg.norm(a)
    e2 = np.cross(a, b)
    e2 /= np.linalg.norm(e2)
    return np.column_stack([e1, e2, np.cross(e1, e2)])


# ------------------------------------------------------------------------------------------------
# the measurements of benchmarks/RESULTS.md ("Real recordings")
# ------------------------------------------------------------------------------------------------
#: segments [s] of the issue (None: to the end)
SEGMENTS: tuple[tuple[float, float | None], ...] = (
    (0.0, None), (0.0, 300.0), (0.0, 600.0), (600.0, 1200.0), (1200.0, None), (0.0, 923.5),
    (923.5, None))


def convert_segment(rec: PsinsImuText, t0: float, t1: float | None, workdir: Path,
                    env: dict[str, str] | None = None) -> Path:
    """``northfinder convert`` of rows [t0, t1) s into ``workdir`` (through a PSINS .bin)."""
    k0 = int(round(t0 / rec.dt_s))
    k1 = len(rec.dtheta) if t1 is None else int(round(t1 / rec.dt_s))
    tag = f"{int(t0)}-{'end' if t1 is None else int(t1)}"
    b = write_psins_bin(rec, workdir / f"seg{tag}.bin", slice(k0, k1))
    out = workdir / f"seg{tag}.mcap"
    subprocess.run([sys.executable, "-m", "northfinder", "convert", str(b), "-o", str(out),
                    "--format", "psins-bin", "--rate", f"{1.0 / rec.dt_s:g}",
                    "--lat", f"{rec.lat_deg}", "--height", f"{rec.height_m}", "--quiet"],
                   check=True, env=env)
    return out


def _run(args: list[str], env: dict[str, str] | None = None) -> tuple[str, float]:
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "northfinder", *args], capture_output=True,
                       text=True, env=env)
    return p.stdout + p.stderr, time.perf_counter() - t


def _heading_of(text: str) -> str:
    m = re.search(r"heading[^\n]*", text)
    return m.group(0) if m else text.strip().splitlines()[-1] if text.strip() else "(no output)"


def main(argv: list[str] | None = None) -> int:
    """Print the real-recording measurements (see the module docstring)."""
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", nargs="?", default=None)
    ap.add_argument("--workdir", default="/tmp/northfinder-real")
    ap.add_argument("--segments", default="all", help="comma list of indices into SEGMENTS")
    ap.add_argument("--commands", default="info,allan,smooth,smooth-imu,kf")
    a = ap.parse_args(argv)
    path = Path(a.file) if a.file else real_data_path(LASERGYRO)
    if path is None:
        print(f"no {LASERGYRO}: set {REAL_DATA_ENV}", file=sys.stderr)
        return 2
    work = Path(a.workdir)
    work.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, NORTHFINDER_THREADS=os.environ.get("NORTHFINDER_THREADS", "1"))
    rec = read_psins_imu_text(path)
    print(f"{path.name}: {len(rec.dtheta)} rows at {1 / rec.dt_s:g} Hz "
          f"({len(rec.dtheta) * rec.dt_s:.1f} s), lat {rec.lat_deg} deg, header heading "
          f"{rec.header_heading_deg:.2f} deg")
    segs = SEGMENTS if a.segments == "all" else tuple(SEGMENTS[int(i)]
                                                      for i in a.segments.split(","))
    cmds = a.commands.split(",")
    for t0, t1 in segs:
        k0 = int(round(t0 / rec.dt_s))
        k1 = len(rec.dtheta) if t1 is None else int(round(t1 / rec.dt_s))
        hp = aligni0_heading(rec.dtheta[k0:k1], rec.dv[k0:k1], rec.dt_s, rec.lat_deg * DEG,
                             rec.g_mps2)
        print(f"\n=== segment {t0:g}-{'end' if t1 is None else f'{t1:g}'} s: aligni0 heading "
              f"{hp[0]:.3f} deg, pitch {hp[1]:.3f}, roll {hp[2]:.3f}")
        log = convert_segment(rec, t0, t1, work, env)
        noise = log.with_suffix(".yaml")
        runs = {"info": ["info", str(log)],
                "allan": ["allan", str(log), "-o", str(noise), "--json",
                          str(log.with_suffix(".allan.json")), "--quiet"],
                "smooth": ["smooth", str(log)],
                "smooth-imu": ["smooth", str(log), "--imu", str(noise)],
                "kf": ["kf", str(log)]}
        for c in cmds:
            if c == "smooth-imu" and not noise.exists():
                _run(runs["allan"], env)
            out, sec = _run(runs[c], env)
            print(f"--- {c} ({sec:.1f} s)")
            print(out.rstrip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
