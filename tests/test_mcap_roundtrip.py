"""MCAP lab logs: round trip, byte-identity with the standard CDR encoder, interop, atomicity."""
from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

import numpy as np
import pytest

from northfinder.factors.earth import normal_gravity, omega_ie_n
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.io import (
    IMU_MSGDEF,
    IMU_TYPE,
    JOINT_STATE_MSGDEF,
    JOINT_STATE_TYPE,
    LogReadError,
    LogWarning,
    LogWriter,
    encode_imu_cdr,
    encode_joint_state_cdr,
    read_log,
    read_metadata,
    scan_log,
)

LAT_DEG = 52.0
SITE = {"latitude_deg": LAT_DEG, "height_m": 42.0,
        "imu": {"model": "test", "gyroscope_noise_density": 1e-6}}
TRUTH = {"heading_deg": 123.4, "r1_m": 0.012, "arr": [1.0, 2.0]}


def stationary(n: int, rate_hz: float = 200.0, seed: int = 0):
    """A stationary IMU: gyro = earth rate, accel = [0, 0, g], plus noise; a turning encoder."""
    rng = np.random.default_rng(seed)
    lat = np.deg2rad(LAT_DEG)
    t = np.arange(n) / rate_hz
    w = omega_ie_n(lat) + 1e-6 * rng.standard_normal((n, 3))
    f = np.array([0.0, 0.0, normal_gravity(lat)]) + 1e-4 * rng.standard_normal((n, 3))
    theta = np.deg2rad(10.0) * t + 1e-3 * rng.standard_normal(n)
    return t, w, f, theta


def write_small(path: Path, n: int = 2000, **kw) -> tuple[np.ndarray, ...]:
    t, w, f, th = stationary(n)
    kw.setdefault("chunk_bytes", 16 * 1024)
    with LogWriter(path, SITE, TRUTH, **kw) as wr:
        for i in range(0, n, 300):
            wr.write_imu(t[i:i + 300], w[i:i + 300], f[i:i + 300])
            wr.write_encoder(t[i:i + 300], th[i:i + 300])
    return t, w, f, th


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> tuple[Path, tuple[np.ndarray, ...]]:
    p = tmp_path_factory.mktemp("logs") / "small.mcap"
    return p, write_small(p)


# ---- round trip ------------------------------------------------------------------------------

def test_round_trip_exact(small_log):
    """Values, stamps, encoder, site, truth and the sample convention come back bit-exact."""
    p, (t, w, f, th) = small_log
    log = read_log(p)
    assert np.array_equal(log.t, t)
    assert np.array_equal(log.omega_ib_b, w) and np.array_equal(log.f_ib_b, f)
    assert np.array_equal(log.t_encoder, t) and np.array_equal(log.theta_encoder, th)
    assert log.site == SITE and log.truth == TRUTH
    assert log.interval_mean is True
    assert log.t0_ns == 1_700_000_000 * 10**9


@pytest.mark.parametrize("compression", ["lz4", ""])
def test_round_trip_other_compression(tmp_path, compression):
    """lz4 and uncompressed chunks read back identically."""
    t, w, f, th = write_small(tmp_path / "c.mcap", compression=compression)
    log = read_log(tmp_path / "c.mcap")
    assert np.array_equal(log.omega_ib_b, w) and np.array_equal(log.theta_encoder, th)


def test_imu_then_encoder_write_order(tmp_path):
    """Writing all IMU samples first and the encoder afterwards gives the same log."""
    t, w, f, th = stationary(3000)
    with LogWriter(tmp_path / "o.mcap", SITE, chunk_bytes=8192) as wr:
        wr.write_imu(t, w, f)
        wr.write_encoder(t[::2], th[::2])
    log = read_log(tmp_path / "o.mcap")
    assert np.array_equal(log.t, t) and np.array_equal(log.f_ib_b, f)
    assert np.array_equal(log.t_encoder, t[::2]) and np.array_equal(log.theta_encoder, th[::2])


def test_imu_only_and_flags(tmp_path):
    """Without encoder messages the encoder is None; instantaneous / use_encoder override."""
    t, w, f, th = stationary(500)
    with LogWriter(tmp_path / "i.mcap", SITE, interval_mean=False) as wr:
        wr.write_imu(t, w, f)
    log = read_log(tmp_path / "i.mcap")
    assert log.t_encoder is None and log.theta_encoder is None and log.truth is None
    assert log.interval_mean is False
    assert read_log(tmp_path / "i.mcap", instantaneous=False).interval_mean is True
    p2 = tmp_path / "s.mcap"
    write_small(p2, 600)
    assert read_log(p2, use_encoder=False).t_encoder is None
    assert read_log(p2, instantaneous=True).interval_mean is False


def test_t0_and_custom_topics(tmp_path):
    """t0_ns and topic names are honoured; stamps are relative to the first IMU sample."""
    t, w, f, th = stationary(400)
    with LogWriter(tmp_path / "t.mcap", SITE, imu_topic="/a/imu", encoder_topic="/a/js",
                   t0_ns=5 * 10**9 + 123) as wr:
        wr.write_imu(t + 1.0, w, f)
        wr.write_encoder(t, th)
    log = read_log(tmp_path / "t.mcap", imu_topic="/a/imu", encoder_topic="/a/js")
    assert log.t0_ns == 6 * 10**9 + 123
    assert np.allclose(log.t, t, atol=1e-9) and np.allclose(log.t_encoder, t - 1.0, atol=1e-9)


def test_read_metadata(small_log):
    """read_metadata decodes every metadata record (JSON values) without reading chunks."""
    p, _ = small_log
    meta = read_metadata(p)
    assert meta["northfinder.site"] == SITE
    assert meta["northfinder.truth"] == TRUTH
    assert meta["northfinder.log"]["interval_mean"] is True


# ---- byte identity with the standard encoder ---------------------------------------------------

@pytest.mark.parametrize("frame_id", ["imu", "", "imu_link", "a_much_longer_frame_name"])
def test_imu_cdr_byte_identical(frame_id):
    """The numpy Imu encoding equals mcap_ros2's serializer byte for byte."""
    from mcap_ros2._dynamic import serialize_dynamic
    enc = serialize_dynamic(IMU_TYPE, IMU_MSGDEF)[IMU_TYPE]
    rng = np.random.default_rng(3)
    n = 20
    ns = 1_700_000_000 * 10**9 + rng.integers(0, 10**12, n)
    w, f = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    ours = encode_imu_cdr(ns, w, f, frame_id)
    for k in range(n):
        msg = {"header": {"stamp": {"sec": int(ns[k] // 10**9), "nanosec": int(ns[k] % 10**9)},
                          "frame_id": frame_id},
               "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
               "orientation_covariance": [-1.0] + [0.0] * 8,
               "angular_velocity": dict(zip("xyz", map(float, w[k]))),
               "linear_acceleration": dict(zip("xyz", map(float, f[k])))}
        assert ours[k].tobytes() == enc(msg)


@pytest.mark.parametrize("frame_id,name", [("", "table"), ("enc", "j"), ("turntable", "axis_1")])
def test_joint_state_cdr_byte_identical(frame_id, name):
    """The numpy JointState encoding equals mcap_ros2's serializer byte for byte."""
    from mcap_ros2._dynamic import serialize_dynamic
    enc = serialize_dynamic(JOINT_STATE_TYPE, JOINT_STATE_MSGDEF)[JOINT_STATE_TYPE]
    rng = np.random.default_rng(4)
    ns = 1_700_000_000 * 10**9 + rng.integers(0, 10**12, 10)
    th = rng.standard_normal(10)
    ours = encode_joint_state_cdr(ns, th, frame_id, name)
    for k in range(10):
        msg = {"header": {"stamp": {"sec": int(ns[k] // 10**9), "nanosec": int(ns[k] % 10**9)},
                          "frame_id": frame_id},
               "name": [name], "position": [float(th[k])], "velocity": [], "effort": []}
        assert ours[k].tobytes() == enc(msg)


# ---- independent readers -----------------------------------------------------------------------

def test_rosbags_reads_our_file(small_log):
    """rosbags' own MCAP reader and CDR deserializer see the same values, stamps and QoS."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    p, (t, w, f, th) = small_log
    ts = get_typestore(Stores.ROS2_HUMBLE)
    imu_w, imu_stamp, enc_th = [], [], []
    with Reader(p) as r:
        conns = {c.topic: c for c in r.connections}
        assert conns["/imu/data_raw"].msgtype == IMU_TYPE
        assert conns["/imu/data_raw"].ext.offered_qos_profiles, "QoS profile missing"
        for conn, stamp, raw in r.messages():
            m = ts.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == "/imu/data_raw":
                assert stamp == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                assert m.orientation_covariance[0] == -1.0
                imu_stamp.append(stamp)
                imu_w.append(m.angular_velocity.x)
            else:
                enc_th.append(m.position[0])
    assert np.array_equal(np.array(imu_w), w[:, 0])
    assert np.array_equal((np.array(imu_stamp) - imu_stamp[0]) / 1e9, t)
    assert np.array_equal(np.array(enc_th), th)


def test_mcap_reader_reads_our_file(small_log):
    """The official mcap reader finds summary, statistics, QoS metadata and decodes messages."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    p, (t, w, f, th) = small_log
    with open(p, "rb") as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        s = r.get_summary()
        assert sorted(s.statistics.channel_message_counts.values()) == [len(t), len(t)]
        assert all("offered_qos_profiles" in c.metadata for c in s.channels.values())
        assert len(s.chunk_indexes) > 3
        acc = [m.linear_acceleration.z for _, c, _, m in
               r.iter_decoded_messages(topics=["/imu/data_raw"], log_time_order=True)]
    assert np.array_equal(np.array(acc), f[:, 2])


def _write_standard(path: Path, n: int, imu_topic: str, js_topic: str, frame_id: str,
                    two_joints: bool = False, chunk_size: int = 4096):
    """A log written message by message with mcap_ros2's standard writer."""
    from mcap_ros2.writer import Writer
    t, w, f, th = stationary(n)
    with open(path, "wb") as fh:
        wr = Writer(fh, chunk_size=chunk_size)
        s_imu = wr.register_msgdef(IMU_TYPE, IMU_MSGDEF)
        s_js = wr.register_msgdef(JOINT_STATE_TYPE, JOINT_STATE_MSGDEF)
        for k in range(n):
            ns = 10**18 + int(round(t[k] * 1e9))
            hdr = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": frame_id}
            wr.write_message(imu_topic, s_imu, {
                "header": hdr, "orientation_covariance": [-1.0] + [0.0] * 8,
                "angular_velocity": dict(zip("xyz", map(float, w[k]))),
                "angular_velocity_covariance": [1e-6] * 9,
                "linear_acceleration": dict(zip("xyz", map(float, f[k])))},
                log_time=ns + 1000, publish_time=ns)
            if k % 2 == 0:
                js = ({"name": ["other", "table"], "position": [7.0, float(th[k])],
                       "velocity": [0.0, 1.0]} if two_joints else
                      {"name": ["table"], "position": [float(th[k])]})
                wr.write_message(js_topic, s_js, {"header": hdr, **js}, log_time=ns + 2000)
        wr.add_metadata("northfinder.site", {"latitude_deg": "48.5", "note": "plain text"})
        wr.finish()
    return t, w, f, th


@pytest.mark.parametrize("frame_id,two_joints", [("imu", False), ("imu_link_01", True)])
def test_standard_writer_file_reads(tmp_path, frame_id, two_joints):
    """A bag from mcap_ros2's writer (other topics, frame_id, covariances, joints) reads right."""
    p = tmp_path / "std.mcap"
    t, w, f, th = _write_standard(p, 300, "/xsens/imu", "/table/js", frame_id, two_joints)
    log = read_log(p, imu_topic="/xsens/imu", encoder_topic="/table/js")
    assert np.allclose(log.t, t, atol=1e-9)
    assert np.array_equal(log.omega_ib_b, w) and np.array_equal(log.f_ib_b, f)
    assert np.array_equal(log.theta_encoder, th[::2])
    assert log.site == {"latitude_deg": 48.5, "note": "plain text"}


def test_rosbags_writer_file_reads(tmp_path):
    """A rosbag2 MCAP bag written by rosbags' writer reads correctly."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    Imu, Header, Time = (ts.types[k] for k in ("sensor_msgs/msg/Imu", "std_msgs/msg/Header",
                                                 "builtin_interfaces/msg/Time"))
    Quat, Vec3 = ts.types["geometry_msgs/msg/Quaternion"], ts.types["geometry_msgs/msg/Vector3"]
    t, w, f, th = stationary(200)
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as wr:
        conn = wr.add_connection("/imu", IMU_TYPE, typestore=ts)
        for k in range(len(t)):
            ns = 2 * 10**18 + int(round(t[k] * 1e9))
            m = Imu(header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="x"),
                    orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=np.array([-1.0] + [0.0] * 8),
                    angular_velocity=Vec3(x=w[k, 0], y=w[k, 1], z=w[k, 2]),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=Vec3(x=f[k, 0], y=f[k, 1], z=f[k, 2]),
                    linear_acceleration_covariance=np.zeros(9))
            wr.write(conn, ns, ts.serialize_cdr(m, IMU_TYPE))
    mcaps = list(bag.glob("*.mcap"))
    assert len(mcaps) == 1
    log = read_log(mcaps[0], imu_topic="/imu")
    assert np.allclose(log.t, t, atol=1e-9) and np.array_equal(log.omega_ib_b, w)
    assert log.t_encoder is None and log.site == {}
    assert np.array_equal(read_log(bag, imu_topic="/imu").f_ib_b, f)   # the bag folder works too


def test_unchunked_file_reads(tmp_path):
    """An MCAP without chunks (messages in the data section) reads correctly."""
    from mcap.writer import Writer
    t, w, f, _ = stationary(100)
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
    log = read_log(p)
    assert np.array_equal(log.f_ib_b, f) and np.allclose(log.t, t, atol=1e-9)


# ---- atomic writing and input checks -----------------------------------------------------------

@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_writer_leaves_nothing_on_error(tmp_path, exc):
    """An exception or Ctrl-C inside the with-block leaves neither the log nor a temp file."""
    t, w, f, _ = stationary(100)
    with pytest.raises(exc):
        with LogWriter(tmp_path / "x.mcap", SITE) as wr:
            wr.write_imu(t, w, f)
            raise exc()
    assert list(tmp_path.iterdir()) == []


def test_writer_failure_keeps_old_file(tmp_path):
    """A failed rewrite leaves the previous file untouched."""
    p = tmp_path / "x.mcap"
    write_small(p, 200)
    before = sha(p)
    t, w, f, _ = stationary(100)
    with pytest.raises(ValueError):
        with LogWriter(p, SITE) as wr:
            wr.write_imu(t, w, f[:, :2])
    assert sha(p) == before and [q.name for q in tmp_path.iterdir()] == ["x.mcap"]


def test_writer_rejects_bad_input(tmp_path):
    """Bad shapes, backwards stamps, NaN stamps and bad metadata raise ValueError with a reason."""
    t, w, f, th = stationary(10)
    with LogWriter(tmp_path / "x.mcap", SITE) as wr:
        with pytest.raises(ValueError, match="shape"):
            wr.write_imu(t, w[:5], f)
        with pytest.raises(ValueError, match="backwards"):
            wr.write_imu(t[::-1], w, f)
        with pytest.raises(ValueError, match="NaN"):
            wr.write_imu(np.full(10, np.nan), w, f)
        with pytest.raises(ValueError, match="theta_encoder"):
            wr.write_encoder(t, th[:3])
        wr.write_imu(t[5:], w[5:], f[5:])
        with pytest.raises(ValueError, match="backwards"):
            wr.write_imu(t[:5], w[:5], f[:5])
    with pytest.raises(ValueError, match="JSON"):
        LogWriter(tmp_path / "y.mcap", {"x": object()})
    with pytest.raises(ValueError, match="site must be a dict"):
        LogWriter(tmp_path / "y.mcap", [1, 2])  # type: ignore[arg-type]


def test_reading_never_modifies_the_file(small_log):
    """read_log and read_metadata leave the input file byte-identical."""
    p, _ = small_log
    before = sha(p)
    read_log(p)
    read_metadata(p)
    assert sha(p) == before


def test_scan_topics(small_log):
    """scan_log lists topics with their types and message counts."""
    p, (t, *_rest) = small_log
    topics = {x.topic: (x.type, x.count) for x in scan_log(p).topics}
    assert topics == {"/imu/data_raw": (IMU_TYPE, len(t)),
                      "/turntable/joint_states": (JOINT_STATE_TYPE, len(t))}


def test_log_read_error_is_northfinder_error():
    """LogReadError is a NorthfinderError, so the CLI prints it as one line."""
    assert issubclass(LogReadError, NorthfinderError)
    assert issubclass(LogWarning, UserWarning)


def test_progress_bar(small_log, capsys):
    """progress=True reads the same log (the bar goes to stderr)."""
    p, (t, *_rest) = small_log
    assert read_log(p, progress=True).n == len(t)


def test_no_warning_on_clean_file(small_log):
    """A clean file reads without any warning."""
    p, _ = small_log
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_log(p)


def test_streaming_small_calls_and_stalled_encoder(tmp_path):
    """Sample-by-sample writes and an encoder that stops early still give the exact log."""
    t, w, f, th = stationary(1500)
    with LogWriter(tmp_path / "s.mcap", SITE, chunk_bytes=4096) as wr:
        for k in range(len(t)):
            wr.write_imu(t[k:k + 1], w[k:k + 1], f[k:k + 1])
            if k < 100:
                wr.write_encoder(t[k:k + 1], th[k:k + 1])
    log = read_log(tmp_path / "s.mcap")
    assert np.array_equal(log.t, t) and np.array_equal(log.omega_ib_b, w)
    assert np.array_equal(log.theta_encoder, th[:100])


@pytest.mark.parametrize("chunked", [True, False])
def test_topic_split_over_two_channels_is_merged(tmp_path, chunked):
    """One IMU topic on two channels (two recorders) is read whole, in time order: no sample of
    either channel is dropped, in iter_log as in read_log."""
    from mcap.writer import Writer

    from northfinder.graph.io import iter_log

    t, w, f, _ = stationary(400)
    ns = 10**18 + np.round(t * 1e9).astype(np.int64)
    payload = encode_imu_cdr(ns, w, f)
    p = tmp_path / "two_channels.mcap"
    with open(p, "wb") as fh:
        wr = Writer(fh, use_chunking=chunked, chunk_size=4096)
        wr.start(profile="ros2")
        sid = wr.register_schema(IMU_TYPE, "ros2msg", IMU_MSGDEF.encode())
        first = wr.register_channel("/imu/data_raw", "cdr", sid)
        second = wr.register_channel("/imu/data_raw", "cdr", sid)
        for k in range(len(t)):          # one recorder takes samples 0-99 and 300-399
            cid = first if (k < 100 or k >= 300) else second
            wr.add_message(cid, int(ns[k]), payload[k].tobytes(), int(ns[k]))
        wr.finish()
    log = read_log(p)
    assert np.array_equal(log.f_ib_b, f) and np.allclose(log.t, t, atol=1e-9)
    pieces = list(iter_log(p, chunk_s=0.5))
    assert np.array_equal(np.concatenate([q.f_ib_b for q in pieces]), f)
