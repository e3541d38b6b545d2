"""Damaged and wrong MCAP files: clear one-line LogReadError, or recovery with one LogWarning."""
from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from northfinder.factors.earth import normal_gravity, omega_ie_n
from northfinder.factors.imu_log import ImuLog
from northfinder.graph.io import (
    IMU_MSGDEF,
    IMU_TYPE,
    LogReadError,
    LogWarning,
    LogWriter,
    encode_imu_cdr,
    read_log,
)

N = 3000
SITE = {"latitude_deg": 52.0, "height_m": 42.0}


def stationary(n: int, rate_hz: float = 200.0, seed: int = 0):
    """A stationary IMU (earth rate, [0, 0, g], noise) and a turning encoder."""
    rng = np.random.default_rng(seed)
    lat = np.deg2rad(52.0)
    t = np.arange(n) / rate_hz
    w = omega_ie_n(lat) + 1e-6 * rng.standard_normal((n, 3))
    f = np.array([0.0, 0.0, normal_gravity(lat)]) + 1e-4 * rng.standard_normal((n, 3))
    return t, w, f, np.deg2rad(10.0) * t


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> tuple[Path, np.ndarray, np.ndarray]:
    p = tmp_path_factory.mktemp("robust") / "good.mcap"
    t, w, f, th = stationary(N)
    with LogWriter(p, SITE, chunk_bytes=32 * 1024) as wr:
        wr.write_imu(t, w, f)
        wr.write_encoder(t, th)
    return p, t, w


def chunk_offsets(p: Path) -> list[tuple[int, int]]:
    from mcap.reader import make_reader
    with open(p, "rb") as fh:
        s = make_reader(fh).get_summary()
    return [(c.chunk_start_offset, c.chunk_length) for c in s.chunk_indexes]


def one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert msg and "\n" not in msg
    return msg


def test_not_mcap(tmp_path):
    """A text file is refused as 'not an MCAP file'."""
    p = tmp_path / "a.mcap"
    p.write_text("hello, this is not a log\n")
    with pytest.raises(LogReadError) as e:
        read_log(p)
    assert "not an MCAP file" in one_line(e)


def test_empty_file(tmp_path):
    """An empty file is refused as empty."""
    p = tmp_path / "e.mcap"
    p.write_bytes(b"")
    with pytest.raises(LogReadError) as e:
        read_log(p)
    assert "empty" in one_line(e)


def test_missing_file_and_directory(tmp_path):
    """A missing path or a directory gives a LogReadError, not an OSError traceback."""
    with pytest.raises(LogReadError, match="no such file"):
        read_log(tmp_path / "nope.mcap")
    with pytest.raises(LogReadError, match="directory with 0 .mcap files"):
        read_log(tmp_path)


def test_no_imu_topic_lists_topics(good):
    """A wrong IMU topic name: the message lists the topics present and suggests one."""
    p, _, _ = good
    with pytest.raises(LogReadError) as e:
        read_log(p, imu_topic="/imu/other")
    msg = one_line(e)
    assert "/imu/data_raw" in msg and "/turntable/joint_states" in msg and "--imu-topic" in msg


def test_unexpected_schema_on_imu_topic(good):
    """Pointing the IMU topic at a JointState channel names the wrong type."""
    p, _, _ = good
    with pytest.raises(LogReadError) as e:
        read_log(p, imu_topic="/turntable/joint_states")
    assert "sensor_msgs/msg/JointState" in one_line(e) and "expected" in str(e.value)


def test_no_messages(tmp_path):
    """A log with channels but no messages is refused with 'no readable messages'."""
    p = tmp_path / "n.mcap"
    with LogWriter(p, SITE):
        pass
    with pytest.raises(LogReadError) as e:
        read_log(p)
    assert "no readable messages" in one_line(e)


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_truncated_mid_chunk_recovers(tmp_path, compression):
    """A file cut in the middle of a chunk keeps every complete message, with ONE LogWarning."""
    t, w, f, th = stationary(N)
    p = tmp_path / "full.mcap"
    with LogWriter(p, SITE, chunk_bytes=32 * 1024, compression=compression) as wr:
        wr.write_imu(t, w, f)
        wr.write_encoder(t, th)
    start, length = chunk_offsets(p)[3]
    q = tmp_path / "cut.mcap"
    q.write_bytes(p.read_bytes()[:start + length // 2])
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        log = read_log(q)
    lw = [r for r in rec if issubclass(r.category, LogWarning)]
    assert len(lw) == 1 and "truncated" in str(lw[0].message) and " s " in str(lw[0].message)
    n_full = 3 * ((32 * 1024) // 347)     # IMU messages in chunks 0-2
    assert n_full <= log.n < N
    if compression == "":
        assert log.n > n_full             # complete messages of the cut chunk are kept too
    assert np.array_equal(log.omega_ib_b, w[:log.n])
    assert np.array_equal(log.t, t[:log.n])


def test_truncated_in_header_region(good, tmp_path):
    """A file cut right after the metadata (no chunk) still has the IMU channel but no messages."""
    p, _, _ = good
    start, _ = chunk_offsets(p)[0]
    q = tmp_path / "head.mcap"
    q.write_bytes(p.read_bytes()[:start + 5])
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        with pytest.raises(LogReadError, match="no readable messages"):
            read_log(q)


@pytest.mark.parametrize("how", ["crc_field", "payload"])
def test_bad_chunk_crc_loses_one_chunk(tmp_path, how):
    """A chunk whose CRC does not match is dropped: one LogWarning, every other message kept."""
    t, w, f, th = stationary(N)
    p = tmp_path / "raw.mcap"
    with LogWriter(p, SITE, chunk_bytes=32 * 1024, compression="") as wr:
        wr.write_imu(t, w, f)
        wr.write_encoder(t, th)
    start, length = chunk_offsets(p)[2]
    data = bytearray(p.read_bytes())
    if how == "crc_field":
        pos = start + 9 + 24                       # uncompressed_crc of chunk 2
    else:
        pos = start + length - 100                 # a byte inside the last message of chunk 2
    data[pos] ^= 0xFF
    q = tmp_path / "bad.mcap"
    q.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        log = read_log(q)
    lw = [r for r in rec if issubclass(r.category, LogWarning)]
    assert len(lw) == 1
    msg = str(lw[0].message)
    assert "1 chunk" in msg and "lost" in msg
    per_chunk = (32 * 1024) // 347
    assert log.n == N - per_chunk
    keep = np.ones(N, bool)
    keep[2 * per_chunk:3 * per_chunk] = False
    assert np.array_equal(log.omega_ib_b, w[keep])
    lost_s = float(msg.split("about ")[1].split(" s")[0])
    assert lost_s == pytest.approx(per_chunk / 200.0, rel=0.05)


def _write_raw_messages(p: Path, payloads: list[bytes], ns: list[int]) -> None:
    from mcap.writer import Writer
    with open(p, "wb") as fh:
        wr = Writer(fh, chunk_size=2048)
        wr.start(profile="ros2")
        sid = wr.register_schema(IMU_TYPE, "ros2msg", IMU_MSGDEF.encode())
        cid = wr.register_channel("/imu/data_raw", "cdr", sid)
        for d, n in zip(payloads, ns):
            wr.add_message(cid, n, d, n)
        wr.finish()


def test_zero_length_and_undecodable_messages_skipped(tmp_path):
    """Zero-length and garbage messages are skipped with one warning that counts them."""
    t, w, f, _ = stationary(50)
    ns = (10**18 + np.round(t * 1e9)).astype(np.int64)
    good = [x.tobytes() for x in encode_imu_cdr(ns, w, f)]
    payloads = list(good)
    payloads[10] = b""
    payloads[20] = b"\x00\x01\x00\x00garbage"
    payloads[30] = good[30][:40]
    p = tmp_path / "z.mcap"
    _write_raw_messages(p, payloads, list(map(int, ns)))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        log = read_log(p)
    lw = [r for r in rec if issubclass(r.category, LogWarning)]
    assert len(lw) == 1 and "skipped 3" in str(lw[0].message)
    keep = np.ones(50, bool)
    keep[[10, 20, 30]] = False
    assert np.array_equal(log.f_ib_b, f[keep])


def test_big_endian_and_variant_messages_use_fallback(tmp_path):
    """Messages that are not the fixed layout (other frame_id lengths mixed) still decode."""
    from mcap_ros2._dynamic import serialize_dynamic
    enc = serialize_dynamic(IMU_TYPE, IMU_MSGDEF)[IMU_TYPE]
    t, w, f, _ = stationary(40)
    ns = (10**18 + np.round(t * 1e9)).astype(np.int64)
    payloads = []
    for k in range(40):
        fid = "imu" if k % 3 else "frame_%d" % k
        payloads.append(enc({"header": {"stamp": {"sec": int(ns[k] // 10**9),
                                                  "nanosec": int(ns[k] % 10**9)},
                                        "frame_id": fid},
                             "angular_velocity": dict(zip("xyz", map(float, w[k]))),
                             "linear_acceleration": dict(zip("xyz", map(float, f[k])))}))
    p = tmp_path / "v.mcap"
    _write_raw_messages(p, payloads, list(map(int, ns)))
    log = read_log(p)
    assert np.array_equal(log.omega_ib_b, w) and np.array_equal(log.f_ib_b, f)


def test_bad_schema_text_is_clear(tmp_path):
    """An IMU channel whose schema text cannot be parsed gives a LogReadError, not a traceback."""
    from mcap.writer import Writer
    p = tmp_path / "s.mcap"
    with open(p, "wb") as fh:
        wr = Writer(fh)
        wr.start(profile="ros2")
        sid = wr.register_schema(IMU_TYPE, "ros2msg", b"this is ### not a msg definition")
        cid = wr.register_channel("/imu/data_raw", "cdr", sid)
        wr.add_message(cid, 1, b"\x00\x01\x00\x00abc", 1)
        wr.finish()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(LogReadError, match="does not parse") as e:
            read_log(p)
    assert "\n" not in str(e.value)


def test_non_cdr_message_encoding_refused(tmp_path):
    """An Imu topic with a non-CDR message encoding (e.g. JSON) is refused by name."""
    from mcap.writer import Writer
    p = tmp_path / "j.mcap"
    with open(p, "wb") as fh:
        wr = Writer(fh)
        wr.start(profile="")
        sid = wr.register_schema(IMU_TYPE, "jsonschema", b"{}")
        cid = wr.register_channel("/imu/data_raw", "json", sid)
        wr.add_message(cid, 1, b'{"angular_velocity": {}}', 1)
        wr.finish()
    with pytest.raises(LogReadError, match="message encoding 'json'"):
        read_log(p)


def test_input_never_modified_even_when_damaged(good, tmp_path):
    """Reading a damaged file leaves it byte-identical."""
    p, _, _ = good
    q = tmp_path / "d.mcap"
    q.write_bytes(p.read_bytes()[:-1000])
    before = hashlib.sha256(q.read_bytes()).hexdigest()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        read_log(q)
    assert hashlib.sha256(q.read_bytes()).hexdigest() == before


# ---- fuzzing ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> bytes:
    p = tmp_path_factory.mktemp("fuzz") / "tiny.mcap"
    t, w, f, th = stationary(60)
    with LogWriter(p, SITE, {"h": 1.0}, chunk_bytes=4096) as wr:
        wr.write_imu(t, w, f)
        wr.write_encoder(t, th)
    return p.read_bytes()


def _check_read(tmp_path: Path, data: bytes) -> None:
    p = tmp_path / "fuzz.mcap"
    p.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            log = read_log(p)
        except LogReadError as e:
            assert str(e) and "\n" not in str(e)
            return
    assert isinstance(log, ImuLog)
    assert log.omega_ib_b.shape == (log.n, 3) and log.n > 0


mutation = st.lists(st.tuples(st.integers(0, 10**9), st.integers(0, 255)), min_size=1,
                    max_size=8)


@settings(max_examples=1500, deadline=500, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(muts=mutation, cut=st.one_of(st.none(), st.integers(0, 10**9)))
def test_fuzz_mutated_bytes(tiny, tmp_path, muts, cut):
    """Mutated / truncated copies of a valid log give a valid ImuLog or a LogReadError only."""
    data = bytearray(tiny)
    for pos, val in muts:
        data[pos % len(data)] = val
    if cut is not None:
        data = data[:cut % (len(data) + 1)]
    _check_read(tmp_path, bytes(data))


@settings(max_examples=500, deadline=500, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(start=st.integers(0, 10**9), length=st.integers(1, 64), fill=st.binary(min_size=1, max_size=64))
def test_fuzz_spliced_ranges(tiny, tmp_path, start, length, fill):
    """Overwriting a byte range with random bytes never escapes as an unexpected exception."""
    data = bytearray(tiny)
    s = start % len(data)
    data[s:s + length] = fill
    _check_read(tmp_path, bytes(data))


@settings(max_examples=300, deadline=500, database=None)
@given(blob=st.binary(max_size=300))
def test_fuzz_random_bytes_after_magic(blob):
    """Arbitrary bytes after the MCAP magic are refused cleanly or read."""
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        _check_read(Path(d), b"\x89MCAP0\r\n" + blob)


def test_truncated_file_does_not_claim_zero_seconds_lost(tmp_path):
    """A log cut at 45 % warns that everything after the cut is lost, never 'about 0 s'
    (the cut removes the index that would say how much)."""
    from northfinder.graph.io import LogWarning, LogWriter, read_log

    t = np.arange(24000) / 200.0
    w = np.tile([0.0, 5e-5, 5e-5], (len(t), 1))
    f = np.tile([0.0, 0.0, 9.8], (len(t), 1))
    src = tmp_path / "full.mcap"
    with LogWriter(src, {"latitude_deg": 45.0}) as wr:
        wr.write_imu(t, w, f)
    data = src.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(0.45 * len(data))])
    with pytest.warns(LogWarning) as rec:
        log = read_log(cut)
    msg = " ".join(str(r.message) for r in rec)
    assert log.duration_s < 0.6 * t[-1]
    assert "truncated" in msg and "about 0 s" not in msg and "after the cut is lost" in msg
