"""Streaming reader graph.io.iter_log: pieces concatenate to read_log exactly, bounded memory."""
from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from northfinder.factors.earth import normal_gravity, omega_ie_n
from northfinder.factors.imu_log import ImuLog
from northfinder.graph.io import (
    IMU_MSGDEF,
    IMU_TYPE,
    JOINT_STATE_MSGDEF,
    JOINT_STATE_TYPE,
    LogReadError,
    LogWarning,
    LogWriter,
    encode_imu_cdr,
    iter_log,
    read_log,
)

LAT_DEG = 47.0
SITE = {"latitude_deg": LAT_DEG, "height_m": 300.0, "imu": {"model": "stream-test"}}
TRUTH = {"heading_deg": 12.5, "r1_m": 0.01}
REPO = Path(__file__).resolve().parents[1]


def stationary(n: int, rate_hz: float = 200.0, seed: int = 0):
    """Stationary IMU (earth rate, gravity, noise) and a turning encoder, n samples."""
    rng = np.random.default_rng(seed)
    lat = np.deg2rad(LAT_DEG)
    t = np.arange(n) / rate_hz
    w = omega_ie_n(lat) + 1e-6 * rng.standard_normal((n, 3))
    f = np.array([0.0, 0.0, normal_gravity(lat)]) + 1e-4 * rng.standard_normal((n, 3))
    theta = np.deg2rad(10.0) * t + 1e-3 * rng.standard_normal(n)
    return t, w, f, theta


def write_nf(path: Path, n: int = 6000, block: int = 700, enc_every: int = 1,
             chunk_bytes: int = 16 * 1024, t_imu=None, **kw) -> tuple[np.ndarray, ...]:
    """A log written by LogWriter in blocks (IMU and encoder interleaved per block)."""
    t, w, f, th = stationary(n)
    if t_imu is not None:
        t = t_imu
    with LogWriter(path, SITE, TRUTH, chunk_bytes=chunk_bytes, **kw) as wr:
        for i in range(0, n, block):
            wr.write_imu(t[i:i + block], w[i:i + block], f[i:i + block])
            sl = slice(i, i + block)
            wr.write_encoder(t[sl][::enc_every], th[sl][::enc_every])
    return t, w, f, th


def concat(pieces: list[ImuLog]) -> dict[str, np.ndarray]:
    """Concatenate the arrays of the pieces (a missing encoder counts as empty)."""
    enc = [p for p in pieces if p.t_encoder is not None]
    return {"t": np.concatenate([p.t for p in pieces]),
            "omega_ib_b": np.concatenate([p.omega_ib_b for p in pieces]),
            "f_ib_b": np.concatenate([p.f_ib_b for p in pieces]),
            "t_encoder": np.concatenate([p.t_encoder for p in enc]) if enc else None,
            "theta_encoder": np.concatenate([p.theta_encoder for p in enc]) if enc else None}


def assert_same(pieces: list[ImuLog], ref: ImuLog) -> None:
    """Pieces concatenate bit-exactly to ref, and carry ref's metadata and time origin."""
    assert pieces, "no pieces"
    c = concat(pieces)
    for k in ("t", "omega_ib_b", "f_ib_b"):
        assert np.array_equal(c[k], getattr(ref, k)), k
    if ref.t_encoder is None or len(ref.t_encoder) == 0:
        assert c["t_encoder"] is None or len(c["t_encoder"]) == 0
    else:
        assert np.array_equal(c["t_encoder"], ref.t_encoder)
        assert np.array_equal(c["theta_encoder"], ref.theta_encoder)
    for p in pieces:
        assert p.t0_ns == ref.t0_ns and p.site == ref.site and p.truth == ref.truth
        assert p.interval_mean == ref.interval_mean


def standard_reading(path: Path, imu_topic: str = "/imu/data_raw",
                     encoder_topic: str = "/turntable/joint_states") -> dict[str, np.ndarray]:
    """The log decoded independently with the mcap library and mcap_ros2 (log-time order)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    imu, enc = [], []
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, ch, msg, m in reader.iter_decoded_messages(log_time_order=True):
            ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            if ch.topic == imu_topic:
                av, la = m.angular_velocity, m.linear_acceleration
                imu.append((msg.log_time, ns, av.x, av.y, av.z, la.x, la.y, la.z))
            elif ch.topic == encoder_topic:
                names = list(m.name)
                enc.append((msg.log_time, ns, m.position[names.index("table") if "table" in names
                                                         else 0]))
    a = np.array(imu, dtype=object)
    order = np.argsort(a[:, 0].astype(np.int64), kind="stable")
    stamp = a[order, 1].astype(np.int64)
    out = {"t": (stamp - stamp[0]) / 1e9, "omega_ib_b": a[order, 2:5].astype(float),
           "f_ib_b": a[order, 5:8].astype(float)}
    if enc:
        e = np.array(enc, dtype=object)
        eo = np.argsort(e[:, 0].astype(np.int64), kind="stable")
        out["t_encoder"] = (e[eo, 1].astype(np.int64) - stamp[0]) / 1e9
        out["theta_encoder"] = e[eo, 2].astype(float)
    return out


def assert_standard(path: Path, ref: ImuLog, **topics: str) -> None:
    """read_log equals the independent mcap + mcap_ros2 decoding bit for bit."""
    std = standard_reading(path, **topics)
    for k, v in std.items():
        assert np.array_equal(getattr(ref, k), v), k
    if "t_encoder" not in std:
        assert ref.t_encoder is None


def check_spans(pieces: list[ImuLog], chunk_s: float) -> None:
    """Every piece's IMU stamps lie in one [i*chunk_s, (i+1)*chunk_s) span, spans increasing."""
    last = -1
    for p in pieces:
        i = int(p.t[0] // chunk_s)          # the span [i*chunk_s, (i+1)*chunk_s) holding t[0]
        i += int(p.t[0] >= (i + 1) * chunk_s) - int(p.t[0] < i * chunk_s)
        assert i > last
        assert np.all(p.t >= i * chunk_s) and np.all(p.t < (i + 1) * chunk_s)
        last = i


@pytest.fixture(scope="module")
def nf_log(tmp_path_factory):
    p = tmp_path_factory.mktemp("stream") / "nf.mcap"
    return p, write_nf(p)


# ---- exactness -------------------------------------------------------------------------------

@pytest.mark.parametrize("chunk_s", [0.7, 5.0, 7.3, 1000.0])
def test_pieces_concatenate_to_read_log(nf_log, chunk_s):
    """LogWriter log: pieces equal read_log bit for bit and stay inside their time spans."""
    p, _ = nf_log
    ref = read_log(p)
    assert_standard(p, ref)
    pieces = list(iter_log(p, chunk_s=chunk_s))
    assert_same(pieces, ref)
    check_spans(pieces, chunk_s)
    assert len(pieces) == int(ref.t[-1] // chunk_s) + 1


def test_encoder_in_the_span_of_its_piece(nf_log):
    """Each piece's encoder samples lie in the piece's span (encoder written with the IMU)."""
    p, _ = nf_log
    for i, piece in enumerate(iter_log(p, chunk_s=2.0)):
        assert np.all(piece.t_encoder >= 2.0 * i) and np.all(piece.t_encoder < 2.0 * (i + 1))
        assert piece.has_encoder


@pytest.mark.parametrize("two_joints", [False, True])
def test_standard_writer_log(tmp_path, two_joints):
    """mcap_ros2 writer (channels inside chunks, log time != stamp, other joints) is exact."""
    from mcap_ros2.writer import Writer
    t, w, f, th = stationary(1500)
    path = tmp_path / "std.mcap"
    with open(path, "wb") as fh:
        wr = Writer(fh, chunk_size=4096)
        s_imu = wr.register_msgdef(IMU_TYPE, IMU_MSGDEF)
        s_js = wr.register_msgdef(JOINT_STATE_TYPE, JOINT_STATE_MSGDEF)
        for k in range(len(t)):
            ns = 10**18 + int(round(t[k] * 1e9))
            hdr = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": "imu_link"}
            wr.write_message("/imu/data_raw", s_imu, {
                "header": hdr, "orientation_covariance": [-1.0] + [0.0] * 8,
                "angular_velocity": dict(zip("xyz", map(float, w[k]))),
                "linear_acceleration": dict(zip("xyz", map(float, f[k])))},
                log_time=ns + 1000, publish_time=ns)
            if k % 3 == 0:
                js = ({"name": ["other", "table"], "position": [7.0, float(th[k])]} if two_joints
                      else {"name": ["table"], "position": [float(th[k])]})
                wr.write_message("/turntable/joint_states", s_js, {"header": hdr, **js},
                                 log_time=ns + 2000)
        wr.add_metadata("northfinder.site", {"latitude_deg": "48.5"})
        wr.finish()
    ref = read_log(path)
    assert_standard(path, ref)
    assert np.array_equal(ref.theta_encoder, th[::3])
    pieces = list(iter_log(path, chunk_s=0.9))
    assert_same(pieces, ref)
    check_spans(pieces, 0.9)


def test_out_of_order_across_chunks(tmp_path):
    """Messages shuffled across small overlapping chunks come back in read_log's order."""
    from mcap.writer import Writer
    t, w, f, _ = stationary(3000)
    ns = 10**18 + np.round(t * 1e9).astype(np.int64)
    rng = np.random.default_rng(3)
    order = np.argsort(np.arange(len(t)) + rng.uniform(0, 60, len(t)))   # local shuffling
    payload = encode_imu_cdr(ns, w, f)
    p = tmp_path / "ooo.mcap"
    with open(p, "wb") as fh:
        wr = Writer(fh, chunk_size=8 * 1024)
        wr.start(profile="ros2")
        sid = wr.register_schema(IMU_TYPE, "ros2msg", IMU_MSGDEF.encode())
        cid = wr.register_channel("/imu/data_raw", "cdr", sid)
        for k in order:
            wr.add_message(cid, int(ns[k]), payload[k].tobytes(), int(ns[k]))
        wr.finish()
    ref = read_log(p)
    assert_standard(p, ref)
    assert np.array_equal(ref.t, t - t[0])               # read_log sorts by log time
    pieces = list(iter_log(p, chunk_s=1.3))
    assert_same(pieces, ref)
    check_spans(pieces, 1.3)


def test_no_summary_falls_back_to_sequential_scan(nf_log, tmp_path):
    """A file without summary (cut at DataEnd) is planned by header hops and reads exactly."""
    p, _ = nf_log
    data = p.read_bytes()
    # the summary starts right after the DataEnd record (op 0x0F, length 4, crc 0)
    cut = data.rfind(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00")
    assert cut > 0
    q = tmp_path / "nosummary.mcap"
    q.write_bytes(data[:cut])
    with open(q, "rb") as fh:
        from northfinder.graph.io.container import LogScan, plan_summary
        assert plan_summary(fh, len(data[:cut]), LogScan(path=str(q))) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error", LogWarning)     # a clean cut at a record boundary
        ref = read_log(q)
        pieces = list(iter_log(q, chunk_s=3.0))
    assert_same(pieces, ref)
    assert ref.truth == TRUTH


def test_unchunked_file(tmp_path):
    """Top-level messages (no chunks) are read in blocks and equal read_log."""
    from mcap.writer import Writer
    t, w, f, _ = stationary(2500)
    ns = 10**18 + np.round(t * 1e9).astype(np.int64)
    payload = encode_imu_cdr(ns, w, f)
    p = tmp_path / "u.mcap"
    with open(p, "wb") as fh:
        wr = Writer(fh, use_chunking=False)
        wr.start(profile="ros2")
        sid = wr.register_schema(IMU_TYPE, "ros2msg", IMU_MSGDEF.encode())
        cid = wr.register_channel("/imu/data_raw", "cdr", sid)
        for k in range(len(t)):
            wr.add_message(cid, int(ns[k]), payload[k].tobytes(), int(ns[k]))
        wr.finish()
    ref = read_log(p)
    assert_standard(p, ref)
    pieces = list(iter_log(p, chunk_s=2.0))
    assert_same(pieces, ref)
    assert len(pieces) == 7 and pieces[0].t_encoder is None


def test_imu_gap_skips_empty_pieces(tmp_path):
    """A 10 s hole in the IMU yields no empty piece; the encoder in the hole goes to the next."""
    n = 4000
    t = np.arange(n) / 200.0
    t[2000:] += 10.0
    p = tmp_path / "gap.mcap"
    write_nf(p, n=n, t_imu=t)
    ref = read_log(p)
    assert_standard(p, ref)
    pieces = list(iter_log(p, chunk_s=2.0))
    assert_same(pieces, ref)
    assert all(x.n > 0 for x in pieces)
    assert len(pieces) == 10


def test_stalled_encoder_and_flags(tmp_path):
    """Encoder stopping early, sparse encoder, use_encoder=False and instantaneous all match."""
    t, w, f, th = stationary(5000)
    p = tmp_path / "stall.mcap"
    with LogWriter(p, SITE, None, chunk_bytes=8 * 1024) as wr:
        wr.write_encoder(t[:600:5], th[:600:5])
        for i in range(0, 5000, 500):
            wr.write_imu(t[i:i + 500], w[i:i + 500], f[i:i + 500])
    ref = read_log(p)
    assert_standard(p, ref)
    assert len(ref.t_encoder) == 120
    assert_same(list(iter_log(p, chunk_s=1.0)), ref)
    ref2 = read_log(p, use_encoder=False, instantaneous=True)
    pieces = list(iter_log(p, chunk_s=4.0, use_encoder=False, instantaneous=True))
    assert_same(pieces, ref2)
    assert all(x.t_encoder is None and not x.interval_mean for x in pieces)


def test_stalled_encoder_does_not_hold_pieces_back(tmp_path, monkeypatch):
    """With the encoder stopped early, the first piece comes out before the file is read."""
    import northfinder.graph.io.reader as reader
    t, w, f, th = stationary(8000)
    p = tmp_path / "stall2.mcap"
    with LogWriter(p, SITE, chunk_bytes=8 * 1024) as wr:
        wr.write_encoder(t[:100], th[:100])          # stops at 0.5 s
        for i in range(0, 8000, 400):
            wr.write_imu(t[i:i + 400], w[i:i + 400], f[i:i + 400])
    calls = []
    real = reader.load_ref
    monkeypatch.setattr(reader, "load_ref", lambda fh, ref, scan: (calls.append(1),
                                                                    real(fh, ref, scan))[1])
    gen = iter_log(p, chunk_s=1.0)
    first = next(gen)
    n_first = len(calls)
    rest = list(gen)
    assert n_first < len(calls) / 4
    assert_same([first] + rest, read_log(p))


def test_stamps_far_from_log_time(tmp_path):
    """Header stamps in another epoch than log time (sim time): t from stamps, exact."""
    from mcap.writer import Writer

    from northfinder.graph.io import encode_joint_state_cdr
    t, w, f, th = stationary(2400)
    log_ns = 10**18 + np.round(t * 1e9).astype(np.int64)
    stamp = 5 * 10**9 + np.round(t * 1e9).astype(np.int64)
    imu, js = encode_imu_cdr(stamp, w, f), encode_joint_state_cdr(stamp, th)
    p = tmp_path / "sim.mcap"
    with open(p, "wb") as fh:
        wr = Writer(fh, chunk_size=16 * 1024)
        wr.start(profile="ros2")
        s1 = wr.register_schema(IMU_TYPE, "ros2msg", IMU_MSGDEF.encode())
        s2 = wr.register_schema(JOINT_STATE_TYPE, "ros2msg", JOINT_STATE_MSGDEF.encode())
        c1 = wr.register_channel("/imu/data_raw", "cdr", s1)
        c2 = wr.register_channel("/turntable/joint_states", "cdr", s2)
        for k in range(len(t)):
            wr.add_message(c1, int(log_ns[k]), imu[k].tobytes(), int(log_ns[k]))
            wr.add_message(c2, int(log_ns[k]) + 5, js[k].tobytes(), int(log_ns[k]) + 5)
        wr.finish()
    ref = read_log(p)
    assert_standard(p, ref)
    assert ref.t0_ns == 5 * 10**9
    pieces = list(iter_log(p, chunk_s=1.5))
    assert_same(pieces, ref)
    check_spans(pieces, 1.5)
    for i, x in enumerate(pieces):
        assert np.all((x.t_encoder >= 1.5 * i) & (x.t_encoder < 1.5 * (i + 1)))


def test_imu_only_log(tmp_path):
    """A log with no encoder messages gives pieces with t_encoder None, like read_log."""
    t, w, f, _ = stationary(1000)
    p = tmp_path / "imu.mcap"
    with LogWriter(p, SITE, interval_mean=False) as wr:
        wr.write_imu(t, w, f)
    ref = read_log(p)
    pieces = list(iter_log(p, chunk_s=1.0))
    assert ref.t_encoder is None and all(x.t_encoder is None for x in pieces)
    assert_same(pieces, ref)
    assert not pieces[0].interval_mean


def test_input_never_modified(nf_log):
    """Streaming a file leaves its bytes and mtime unchanged."""
    p, _ = nf_log
    before, mtime = p.read_bytes(), p.stat().st_mtime_ns
    for _ in iter_log(p, chunk_s=1.0):
        pass
    assert p.read_bytes() == before and p.stat().st_mtime_ns == mtime


# ---- damage and bad input --------------------------------------------------------------------

def _chunk_starts(p: Path) -> list[int]:
    from mcap.reader import make_reader
    with open(p, "rb") as fh:
        return [ci.chunk_start_offset for ci in make_reader(fh).get_summary().chunk_indexes]


@pytest.mark.parametrize("compression", ["zstd", ""])
def test_truncated_file_one_warning(tmp_path, compression):
    """A file cut inside a chunk yields what read_log reads, with exactly one LogWarning."""
    p = tmp_path / "full.mcap"
    t, w, f, _ = write_nf(p, n=6000, chunk_bytes=32 * 1024, compression=compression)
    starts = _chunk_starts(p)
    q = tmp_path / "cut.mcap"
    q.write_bytes(p.read_bytes()[:(starts[3] + starts[4]) // 2])
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        ref = read_log(q)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        pieces = list(iter_log(q, chunk_s=1.0))
    lw = [r for r in rec if issubclass(r.category, LogWarning)]
    assert len(lw) == 1 and "truncated" in str(lw[0].message)
    assert_same(pieces, ref)
    assert 3 * 6000 // len(starts) < ref.n < 6000            # what precedes the cut, no more
    assert_subset_of_written(ref, t, w, f, contiguous=True)


def test_bad_chunk_crc_one_warning(tmp_path):
    """A chunk with a wrong CRC is dropped once, with one LogWarning, rest as read_log."""
    p = tmp_path / "raw.mcap"
    t, w, f, _ = write_nf(p, n=6000, chunk_bytes=32 * 1024, compression="")
    start = _chunk_starts(p)[2]
    data = bytearray(p.read_bytes())
    data[start + 9 + 24] ^= 0xFF                 # uncompressed_crc of chunk 2
    q = tmp_path / "bad.mcap"
    q.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        ref = read_log(q)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        pieces = list(iter_log(q, chunk_s=2.0))
    lw = [r for r in rec if issubclass(r.category, LogWarning)]
    assert len(lw) == 1 and "1 chunk" in str(lw[0].message)
    assert_same(pieces, ref)
    assert ref.n < 6000
    assert_subset_of_written(ref, t, w, f, contiguous=False)


def test_wrong_chunk_index_time_warns(tmp_path):
    """A summary whose chunk start time is too late: all messages kept, one LogWarning."""
    import struct
    p = tmp_path / "idx.mcap"
    write_nf(p, n=4000, chunk_bytes=16 * 1024)
    b = bytearray(p.read_bytes())
    foot = len(b) - 8 - 29
    s_start = struct.unpack_from("<Q", b, foot + 9)[0]
    pos, seen = s_start, 0
    while seen < 3:                            # the 3rd chunk index record
        op, ln = struct.unpack_from("<BQ", b, pos)
        if op == 0x08:
            seen += 1
            if seen == 3:
                t_lo = struct.unpack_from("<Q", b, pos + 9)[0]
                struct.pack_into("<Q", b, pos + 9, t_lo + 3 * 10**9)
                break
        pos += 9 + ln
    struct.pack_into("<I", b, foot + 25, 0)     # summary CRC 0: "not checked"
    q = tmp_path / "idx_bad.mcap"
    q.write_bytes(bytes(b))
    ref = read_log(p)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        c = concat(list(iter_log(q, chunk_s=1.0)))
    lw = [r for r in rec if issubclass(r.category, LogWarning)]
    assert len(lw) == 1 and "outside their chunk's indexed time span" in str(lw[0].message)
    assert np.array_equal(np.sort(c["t"]), ref.t)
    assert np.array_equal(np.sort(c["t_encoder"]), ref.t_encoder)


def assert_subset_of_written(log: ImuLog, t: np.ndarray, w: np.ndarray, f: np.ndarray,
                             contiguous: bool) -> None:
    """Every sample read is the written sample with that stamp (``contiguous``: a prefix)."""
    idx = np.searchsorted(t, log.t)
    assert np.array_equal(t[idx], log.t)
    assert np.array_equal(w[idx], log.omega_ib_b) and np.array_equal(f[idx], log.f_ib_b)
    if contiguous:
        assert np.array_equal(idx, np.arange(log.n))


def _first_line(fn) -> str:
    with pytest.raises(LogReadError) as e:
        fn()
    return str(e.value).splitlines()[0]


def test_file_errors_match_read_log(tmp_path):
    """Missing, empty, non-MCAP files and directories raise read_log's LogReadError at call."""
    empty = tmp_path / "e.mcap"
    empty.write_bytes(b"")
    junk = tmp_path / "j.mcap"
    junk.write_bytes(b"not an mcap file at all")
    d = tmp_path / "dir"
    d.mkdir()
    for path, what in ((tmp_path / "missing.mcap", "no such file"), (empty, "is empty"),
                       (junk, "not an MCAP file"), (d, "is a directory")):
        msg = _first_line(lambda: iter_log(path))      # noqa: B023 - called at once
        assert what in msg and msg == _first_line(lambda: read_log(path))  # noqa: B023


def test_topic_and_message_errors_match_read_log(nf_log, tmp_path):
    """No IMU topic, a wrong type on it and a log without messages raise read_log's errors."""
    p, _ = nf_log
    assert _first_line(lambda: list(iter_log(p, imu_topic="/nope"))) == \
        _first_line(lambda: read_log(p, imu_topic="/nope"))
    assert _first_line(lambda: list(iter_log(p, imu_topic="/turntable/joint_states",
                                             encoder_topic="/x"))) == \
        _first_line(lambda: read_log(p, imu_topic="/turntable/joint_states", encoder_topic="/x"))
    q = tmp_path / "none.mcap"
    with LogWriter(q, SITE):
        pass
    msg = _first_line(lambda: list(iter_log(q)))
    assert "no readable messages" in msg and msg == _first_line(lambda: read_log(q))


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_chunk_s(nf_log, bad):
    """A non-positive or non-finite chunk_s is refused with a one-line ValueError."""
    with pytest.raises(ValueError, match="chunk_s must be a positive"):
        iter_log(nf_log[0], chunk_s=bad)


# ---- memory ----------------------------------------------------------------------------------

_RSS_CHILD = r"""
import json, resource, sys, time, tracemalloc
import numpy as np
from northfinder.graph.io import iter_log, read_log
def status(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return float(line.split()[1]) / 1024.0
    raise KeyError(key)
path, how = sys.argv[1], sys.argv[2]
try:                                       # reset the peak-RSS mark (Linux >= 4.0)
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    base = status("VmRSS")
    peak = lambda: status("VmHWM")
except OSError:
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    peak = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
tracemalloc.start()
t0 = time.perf_counter()
n = 0
if how == "iter":
    for piece in iter_log(path, chunk_s=60.0):
        n += piece.n
else:
    n = read_log(path).n
dt = time.perf_counter() - t0
print(json.dumps({"growth_mb": peak() - base, "traced_mb": tracemalloc.get_traced_memory()[1]
                  / 2**20, "n": n, "s": dt}))
"""


def write_long(path: Path, minutes: float, rate_hz: float = 200.0) -> int:
    """A stationary log of `minutes` at `rate_hz`, written in 60 s blocks; returns N."""
    n = int(minutes * 60 * rate_hz)
    block = int(60 * rate_hz)
    rng = np.random.default_rng(7)
    lat = np.deg2rad(LAT_DEG)
    with LogWriter(path, SITE) as wr:
        for i in range(0, n, block):
            m = min(block, n - i)
            t = (i + np.arange(m)) / rate_hz
            w = omega_ie_n(lat) + 1e-6 * rng.standard_normal((m, 3))
            f = np.array([0.0, 0.0, normal_gravity(lat)]) + 1e-4 * rng.standard_normal((m, 3))
            wr.write_imu(t, w, f)
            wr.write_encoder(t, np.deg2rad(10.0) * t)
    return n


def measure_rss(path: Path, how: str) -> dict[str, float]:
    """Peak-RSS growth [MB] of reading `path` in a fresh interpreter (how: 'iter' or 'read')."""
    out = subprocess.run([sys.executable, "-c", _RSS_CHILD, str(path), how], cwd=REPO,
                         env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"},
                         capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _check_memory(tmp_path: Path, minutes: float, limit_mb: float) -> None:
    p = tmp_path / "long.mcap"
    n = write_long(p, minutes)
    it, rd = measure_rss(p, "iter"), measure_rss(p, "read")
    size_mb = p.stat().st_size / 2**20
    array_mb = n * (8 + 48 + 16) / 2**20
    print(f"\n{minutes:g} min: file {size_mb:.0f} MB, arrays {array_mb:.0f} MB; iter_log "
          f"+{it['growth_mb']:.0f} MB RSS ({it['traced_mb']:.0f} MB traced) in {it['s']:.2f} s, "
          f"read_log +{rd['growth_mb']:.0f} MB ({rd['traced_mb']:.0f} MB) in {rd['s']:.2f} s")
    assert it["n"] == rd["n"] == n
    assert it["growth_mb"] < limit_mb
    assert it["growth_mb"] < 0.5 * rd["growth_mb"]
    assert it["traced_mb"] < limit_mb and rd["traced_mb"] > array_mb


def test_memory_bounded_30_min(tmp_path):
    """Streaming 30 min at 200 Hz grows peak RSS by < 40 MB, under half of read_log's growth."""
    _check_memory(tmp_path, 30.0, 40.0)


@pytest.mark.slow
def test_memory_bounded_2_h(tmp_path):
    """Streaming 2 h at 200 Hz (~160 MB file) grows peak RSS by < 60 MB; read_log needs more."""
    _check_memory(tmp_path, 120.0, 60.0)
