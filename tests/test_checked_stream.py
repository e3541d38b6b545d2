"""Streamed log check graph.io.iter_checked_log: every piece gets check_log's repairs and refusals."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from northfinder.factors.earth import normal_gravity
from northfinder.factors.imu_log import ImuLog
from northfinder.factors.units import DEG
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.io import check_log, iter_checked_log, iter_log, read_log

LAT_DEG = 47.0
RATE_HZ = 200.0
PIECE_S = 20.0
TABLE_RATE = 30.0 * DEG          #: constant table rate [rad/s]
SITE = {"latitude_deg": LAT_DEG, "height_m": 300.0, "imu": {"model": "check-test"}}


def turning(n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    """A table turning at 30 deg/s: stamps [s], gyro [rad/s], accelerometer [m/s^2], theta [rad]."""
    rng = np.random.default_rng(seed)
    lat = np.deg2rad(LAT_DEG)
    t = np.arange(n) / RATE_HZ
    w = np.array([0.0, 7.29e-5 * np.cos(lat), 7.29e-5 * np.sin(lat) + TABLE_RATE]) \
        + 1e-5 * rng.standard_normal((n, 3))
    f = np.array([0.0, 0.0, normal_gravity(lat)]) + 1e-3 * rng.standard_normal((n, 3))
    return t, w, f, TABLE_RATE * t


def write(path: Path, t: np.ndarray, w: np.ndarray, f: np.ndarray, th: np.ndarray,
          t_enc: np.ndarray | None = None, site: dict | None = None) -> Path:
    """Write the samples in the given order with the mcap library: header stamps ``t`` (which
    may repeat or go backwards, as from a bad clock) and increasing log times (arrival)."""
    import json

    from mcap.writer import Writer

    from northfinder.graph.io import (
        IMU_MSGDEF,
        IMU_TYPE,
        JOINT_STATE_MSGDEF,
        JOINT_STATE_TYPE,
        encode_imu_cdr,
        encode_joint_state_cdr,
    )
    ns = 10**18 + np.round(t * 1e9).astype(np.int64)
    log_ns = np.maximum.accumulate(ns) + np.arange(len(t))       # arrival: never backwards
    ens = 10**18 + np.round((np.sort(t) if t_enc is None else t_enc) * 1e9).astype(np.int64)
    imu, js = encode_imu_cdr(ns, w, f), encode_joint_state_cdr(ens, th)
    with open(path, "wb") as fh:
        wr = Writer(fh, chunk_size=64 * 1024)
        wr.start(profile="ros2")
        s1 = wr.register_schema(IMU_TYPE, "ros2msg", IMU_MSGDEF.encode())
        s2 = wr.register_schema(JOINT_STATE_TYPE, "ros2msg", JOINT_STATE_MSGDEF.encode())
        c1 = wr.register_channel("/imu/data_raw", "cdr", s1)
        c2 = wr.register_channel("/turntable/joint_states", "cdr", s2)
        for k in range(len(t)):
            wr.add_message(c1, int(log_ns[k]), imu[k].tobytes(), int(log_ns[k]))
            wr.add_message(c2, int(ens[k]), js[k].tobytes(), int(ens[k]))
        wr.add_metadata("northfinder.site",
                        {k: json.dumps(v) for k, v in (SITE if site is None else site).items()})
        wr.finish()
    return path


def streamed(path: Path) -> tuple[ImuLog, list[str]]:
    """The checked pieces of a file, concatenated, and the stream's warnings."""
    stream = iter_checked_log(iter_log(path, chunk_s=PIECE_S))
    pieces = list(stream)
    assert all(p.n for p in pieces) and len({p.t0_ns for p in pieces}) == 1
    enc = [p for p in pieces if p.t_encoder is not None]
    log = ImuLog(t=np.concatenate([p.t for p in pieces]),
                 omega_ib_b=np.concatenate([p.omega_ib_b for p in pieces]),
                 f_ib_b=np.concatenate([p.f_ib_b for p in pieces]),
                 t_encoder=np.concatenate([p.t_encoder for p in enc]) if enc else None,
                 theta_encoder=np.concatenate([p.theta_encoder for p in enc]) if enc else None,
                 interval_mean=pieces[0].interval_mean, site=pieces[0].site, truth=None,
                 t0_ns=pieces[0].t0_ns)
    return log, stream.warnings


def assert_same_as_batch(path: Path) -> list[str]:
    """Streamed check == check_log(read_log): arrays bit for bit, t0_ns and warnings."""
    ref, ref_warn = check_log(read_log(path))
    got, got_warn = streamed(path)
    for k in ("t", "omega_ib_b", "f_ib_b", "t_encoder", "theta_encoder"):
        assert np.array_equal(getattr(got, k), getattr(ref, k)), k
    assert got.t0_ns == ref.t0_ns
    assert got_warn == ref_warn
    return got_warn


N = int(70 * RATE_HZ)            #: 70 s: pieces [0, 20), [20, 40), [40, 60), [60, 70)
LATE = int(61.3 * RATE_HZ)       #: a sample in the last piece
EDGE = int(60 * RATE_HZ)         #: the first sample of the last piece


def test_clean_log_passes_unchanged(tmp_path):
    """A clean log: the streamed check gives check_log's result and no warning."""
    p = write(tmp_path / "clean.mcap", *turning(N))
    assert assert_same_as_batch(p) == []


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_late_nonfinite_dropped_like_batch(tmp_path, bad):
    """A few NaN / Inf samples late in the log are dropped, with the batch's warning."""
    t, w, f, th = turning(N)
    w[LATE:LATE + 3, 1] = bad
    f[EDGE - 1, 2] = bad                    # the last sample of a piece too
    warn = assert_same_as_batch(write(tmp_path / "nan.mcap", t, w, f, th))
    assert warn[0] == "dropped 4 IMU sample(s) with NaN/Inf or values beyond any IMU's range (0.029 %)"
    assert len(warn) == 2 and warn[1].startswith("bridged 2 short dropout(s)")  # the holes left


def test_late_nonfinite_above_limit_refused_like_batch(tmp_path):
    """NaN in 2 % of the samples, all in the last piece: the batch's one-line refusal."""
    t, w, f, th = turning(N)
    w[LATE:LATE + int(0.02 * N)] = np.nan
    p = write(tmp_path / "nan2.mcap", t, w, f, th)
    with pytest.raises(NorthfinderError) as batch:
        check_log(read_log(p))
    with pytest.raises(NorthfinderError) as stream:
        streamed(p)
    assert str(stream.value) == str(batch.value) and "NaN/Inf" in str(batch.value)


def test_duplicate_stamp_across_pieces(tmp_path):
    """The first sample of a piece repeating the previous piece's last stamp is dropped."""
    t, w, f, th = turning(N)
    clean = t.copy()
    t[EDGE] = t[EDGE - 1]
    warn = assert_same_as_batch(write(tmp_path / "dup.mcap", t, w, f, th, t_enc=clean))
    assert warn[0] == "dropped 1 IMU sample(s) with a repeated stamp"
    assert len(warn) == 2 and warn[1].startswith("bridged 1 short dropout")  # the lost stamp


def test_swapped_stamps_across_pieces(tmp_path):
    """A stamp arriving after the next piece began is sorted back into place, as in the batch."""
    t, w, f, th = turning(N)
    clean = t.copy()
    t[EDGE - 2:EDGE + 1] = clean[[EDGE - 1, EDGE, EDGE - 2]]   # one sample arrives 2 late
    p = write(tmp_path / "swap.mcap", t, w, f, th, t_enc=clean)
    pieces = list(iter_log(p, chunk_s=PIECE_S))
    assert pieces[-2].t.max() > pieces[-1].t.min()    # the damage does straddle two pieces
    warn = assert_same_as_batch(p)
    assert len(warn) == 1 and warn[0].startswith("sorted 1 out-of-order IMU stamp(s)")


def test_dropouts_across_pieces(tmp_path):
    """A short dropout and a long gap at piece boundaries are bridged / reported as in batch."""
    t, w, f, th = turning(N)
    keep = np.ones(N, bool)
    keep[EDGE - 2:EDGE + 1] = False                  # 3 samples missing at the 60 s boundary
    keep[int(40 * RATE_HZ) - 10:int(40 * RATE_HZ) + 10] = False   # 20 missing at 40 s
    warn = assert_same_as_batch(write(tmp_path / "gap.mcap", t[keep], w[keep], f[keep], th[keep]))
    assert len(warn) == 2 and warn[0].startswith("bridged 1 short dropout")
    assert warn[1].startswith("1 gap(s) longer than 5 samples")


def test_large_backward_jump_refused_like_batch(tmp_path):
    """A stamp jumping 1 s back late in the log: the batch's refusal, not a crash."""
    t, w, f, th = turning(N)
    t[LATE:] -= 1.0
    p = write(tmp_path / "back.mcap", t, w, f, th)
    with pytest.raises(NorthfinderError) as batch:
        check_log(read_log(p))
    with pytest.raises(NorthfinderError) as stream:
        streamed(p)
    assert str(stream.value) == str(batch.value) and "backwards" in str(batch.value)


def test_late_deg_per_s_refused_like_batch(tmp_path):
    """Gyro in deg/s in the last part of the log: refused with the batch's one-line message."""
    t, w, f, th = turning(N)
    w[int(45 * RATE_HZ):] /= DEG
    p = write(tmp_path / "degps.mcap", t, w, f, th)
    with pytest.raises(NorthfinderError) as batch:
        check_log(read_log(p))
    with pytest.raises(NorthfinderError) as stream:
        streamed(p)
    head = "gyro looks like deg/s, expected rad/s"
    assert str(batch.value).startswith(head) and str(stream.value).startswith(head)


def test_reader_warnings_collected_once(tmp_path):
    """A truncated file's LogWarning is collected in the stream's warnings, once, not printed."""
    p = write(tmp_path / "full.mcap", *turning(N))
    q = tmp_path / "cut.mcap"
    q.write_bytes(p.read_bytes()[:int(0.6 * p.stat().st_size)])
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")               # nothing escapes as a Python warning
        _, warn = streamed(q)
    assert len(warn) == 1 and "truncated" in warn[0]


def test_smooth_window_repairs_late_nan(tmp_path, capsys):
    """smooth --window on a log with NaN late in it: repaired, the warning printed once."""
    from northfinder.graph.cli.main import main
    from northfinder.graph.io import LogWriter
    src = tmp_path / "sim.mcap"
    assert main(["simulate", "-o", str(src), "--duration", "90", "--quiet", "--seed", "3"]) == 0
    log = read_log(src)
    w = log.omega_ib_b.copy()
    k = int(0.9 * log.n)                              # in the second 60 s piece
    w[k:k + 5] = np.nan
    bad = tmp_path / "bad.mcap"
    with LogWriter(bad, log.site, log.truth, t0_ns=log.t0_ns) as wr:
        wr.write_imu(log.t, w, log.f_ib_b)
        wr.write_encoder(log.t_encoder, log.theta_encoder)
    capsys.readouterr()
    out = tmp_path / "r.json"
    assert main(["smooth", str(bad), "--window", "30", "--no-progress", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.count("northfinder: warning: dropped 5 IMU sample(s) with NaN/Inf") == 1
    assert out.exists()


def test_smooth_window_refuses_late_unit_problem(tmp_path, capsys):
    """smooth --window on a log whose gyro turns to deg/s late: one-line error, exit 2."""
    from northfinder.graph.cli.main import main
    t, w, f, th = turning(N)
    w[int(45 * RATE_HZ):] /= DEG
    p = write(tmp_path / "degps.mcap", t, w, f, th)
    capsys.readouterr()
    assert main(["smooth", str(p), "--window", "10", "--quiet", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error: gyro looks like deg/s")


def test_dead_axis_decided_over_the_whole_log(tmp_path):
    """An axis constant all through is refused as by the batch; constant for one piece only
    it is a stuck-channel warning, not a refusal (the batch's rule is about the whole log)."""
    t, w, f, th = turning(N)
    w[:, 0] = 0.0
    p = write(tmp_path / "dead.mcap", t, w, f, th)
    with pytest.raises(NorthfinderError) as batch:
        check_log(read_log(p))
    with pytest.raises(NorthfinderError) as stream:
        streamed(p)
    assert str(stream.value) == str(batch.value) and "dead or disconnected" in str(batch.value)
    t, w, f, th = turning(N)
    w[:int(PIECE_S * RATE_HZ), 0] = 0.0                  # stuck for the first piece only
    p = write(tmp_path / "stuck.mcap", t, w, f, th)
    _, ref_warn = check_log(read_log(p))
    _, warn = streamed(p)
    assert any("gyro x repeats the same value" in m for m in ref_warn)
    assert any("gyro x repeats the same value" in m for m in warn)


def test_wrong_claimed_rate_refused_like_batch(tmp_path):
    """A site claiming 100 Hz for a 200 Hz log: the batch's refusal, on the first piece."""
    p = write(tmp_path / "rate.mcap", *turning(N), site={**SITE, "rate_hz": 100.0})
    with pytest.raises(NorthfinderError) as batch:
        check_log(read_log(p))
    stream = iter(iter_checked_log(iter_log(p, chunk_s=PIECE_S)))
    with pytest.raises(NorthfinderError) as first:
        next(stream)
    assert str(first.value) == str(batch.value) == \
        "stamps say 200 Hz but 100 Hz is claimed in the metadata: fix the rate or the stamps"
