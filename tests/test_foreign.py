"""Foreign bags (ROS 1, rosbag2 sqlite3 / MCAP, split, compressed) written with rosbags' own
writers from a simulated log, read back by graph/io/foreign.py."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from northfinder.factors.imu_log import ImuLog
from northfinder.graph.io import LogReadError, LogWriter, read_log
from northfinder.graph.io.foreign import (
    is_foreign_log,
    iter_foreign_log,
    read_foreign_log,
)
from northfinder.graph.io.topics import DEFAULT_ENCODER_TOPIC, DEFAULT_IMU_TOPIC

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore

NS = 1_000_000_000


@pytest.fixture(scope="module")
def sim_log() -> ImuLog:
    """A 120 s navgrade reciprocating run at 200 Hz with encoder (seeded)."""
    from northfinder.sim import ImuErrors, simulate
    from tests.sim_cases import scenario

    return simulate(scenario("reciprocate", 120.0, ImuErrors.preset("navgrade", seed=5)))


def _stamps(log: ImuLog, t: np.ndarray) -> np.ndarray:
    return log.t0_ns + np.round(t * NS).astype(np.int64)


def _messages(log: ImuLog, ros1: bool, start: float = -np.inf, stop: float = np.inf):
    """(topic, log_ns, msg) of the log's samples with start <= t < stop, in time order."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vec, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    Imu, Joint = T["sensor_msgs/msg/Imu"], T["sensor_msgs/msg/JointState"]

    def header(ns: int, frame: str, seq: int) -> object:
        st = Time(sec=int(ns // NS), nanosec=int(ns % NS))
        return Header(seq=seq, stamp=st, frame_id=frame) if ros1 else Header(stamp=st,
                                                                           frame_id=frame)

    cov = np.zeros(9)
    out = []
    m = (log.t >= start) & (log.t < stop)
    for k in np.nonzero(m)[0]:
        ns = int(_stamps(log, log.t[k:k + 1])[0])
        w, f = log.omega_ib_b[k], log.f_ib_b[k]
        msg = Imu(header=header(ns, "imu", int(k)), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                  orientation_covariance=np.r_[-1.0, np.zeros(8)],
                  angular_velocity=Vec(x=w[0], y=w[1], z=w[2]), angular_velocity_covariance=cov,
                  linear_acceleration=Vec(x=f[0], y=f[1], z=f[2]),
                  linear_acceleration_covariance=cov)
        out.append((DEFAULT_IMU_TOPIC, ns, msg, "sensor_msgs/msg/Imu"))
    me = (log.t_encoder >= start) & (log.t_encoder < stop)
    for k in np.nonzero(me)[0]:
        ns = int(_stamps(log, log.t_encoder[k:k + 1])[0])
        msg = Joint(header=header(ns, "", int(k)), name=["table"],
                    position=np.array([log.theta_encoder[k]]), velocity=np.zeros(0),
                    effort=np.zeros(0))
        out.append((DEFAULT_ENCODER_TOPIC, ns, msg, "sensor_msgs/msg/JointState"))
    out.sort(key=lambda x: x[1])
    return ts, out


def write_ros1(log: ImuLog, path: Path, start: float = -np.inf, stop: float = np.inf,
               compression: str | None = None) -> None:
    """Write the samples of [start, stop) as a ROS 1 bag with rosbags' Writer."""
    ts, msgs = _messages(log, True, start, stop)
    w = Writer1(path)
    if compression:
        w.set_compression(Writer1.CompressionFormat[compression])
    with w:
        conns = {t: w.add_connection(t, typ, typestore=ts) for t, _, _, typ in
                 {(m[0], 0, 0, m[3]) for m in msgs}}
        for topic, ns, msg, typ in msgs:
            w.write(conns[topic], ns, ts.serialize_ros1(msg, typ))


def write_ros2(log: ImuLog, path: Path, storage: StoragePlugin, start: float = -np.inf,
               stop: float = np.inf, compression: CompressionMode | None = None,
               site: bool = True) -> None:
    """Write the samples of [start, stop) as a rosbag2 folder with rosbags' Writer."""
    ts, msgs = _messages(log, False, start, stop)
    w = Writer2(path, version=9, storage_plugin=storage)
    if compression is not None:
        w.set_compression(compression, CompressionFormat.ZSTD)
    if site:
        w.set_custom_data("northfinder.site", json.dumps(log.site))
    with w:
        conns = {t: w.add_connection(t, typ, typestore=ts) for t, _, _, typ in
                 sorted({(m[0], 0, 0, m[3]) for m in msgs})}
        for topic, ns, msg, typ in msgs:
            w.write(conns[topic], ns, ts.serialize_cdr(msg, typ))


def split_ros2(log: ImuLog, path: Path) -> None:
    """A rosbag2 sqlite3 recording split in two files (as `ros2 bag record --max-bag-duration`
    leaves it): two rosbags-written bags, their files in one folder, one metadata.yaml."""
    import yaml

    parts = []
    for i, (a, b) in enumerate(((-np.inf, 50.0), (50.0, np.inf))):
        sub = path.parent / f"{path.name}_part{i}"
        write_ros2(log, sub, StoragePlugin.SQLITE3, a, b)
        parts.append(sub)
    path.mkdir()
    metas = [yaml.safe_load((s / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
             for s in parts]
    files = []
    for i, s in enumerate(parts):
        db = next(s.glob("*.db3"))
        target = path / f"{path.name}_{i}.db3"
        db.rename(target)
        files.append(target.name)
    m = metas[0]
    m["relative_file_paths"] = files
    m["message_count"] = sum(x["message_count"] for x in metas)
    end = max(x["starting_time"]["nanoseconds_since_epoch"] + x["duration"]["nanoseconds"]
              for x in metas)
    m["duration"]["nanoseconds"] = end - m["starting_time"]["nanoseconds_since_epoch"]
    for tm in m["topics_with_message_count"]:
        tm["message_count"] = sum(t["message_count"] for x in metas
                                  for t in x["topics_with_message_count"]
                                  if t["topic_metadata"]["name"] == tm["topic_metadata"]["name"])
    m["files"] = [f for x in metas for f in x.get("files", [])]
    for f, name in zip(m["files"], files):
        f["path"] = name
    (path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": m}))


def assert_same(a: ImuLog, b: ImuLog) -> None:
    """IMU and encoder arrays equal (stamps to the ns rounding of the file)."""
    assert a.n == b.n
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.omega_ib_b, b.omega_ib_b)
    np.testing.assert_array_equal(a.f_ib_b, b.f_ib_b)
    assert (a.t_encoder is None) == (b.t_encoder is None)
    if a.t_encoder is not None:
        np.testing.assert_allclose(a.t_encoder, b.t_encoder, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(a.theta_encoder, b.theta_encoder)


@pytest.fixture(scope="module")
def bags(sim_log: ImuLog, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The simulated log in every foreign layout, plus our own MCAP copy."""
    d = tmp_path_factory.mktemp("bags")
    out = {}
    out["ros1"] = d / "run.bag"
    write_ros1(sim_log, out["ros1"])
    out["ros1_lz4"] = d / "run_lz4.bag"
    write_ros1(sim_log, out["ros1_lz4"], compression="LZ4")
    split1 = d / "ros1_split"
    split1.mkdir()
    write_ros1(sim_log, split1 / "run_0.bag", stop=40.0, compression="BZ2")
    write_ros1(sim_log, split1 / "run_1.bag", start=40.0)
    out["ros1_split"] = split1
    out["sqlite3"] = d / "sqlite3"
    write_ros2(sim_log, out["sqlite3"], StoragePlugin.SQLITE3)
    out["sqlite3_msgzstd"] = d / "sqlite3_msgzstd"
    write_ros2(sim_log, out["sqlite3_msgzstd"], StoragePlugin.SQLITE3,
               compression=CompressionMode.MESSAGE)
    out["mcap"] = d / "mcap"
    write_ros2(sim_log, out["mcap"], StoragePlugin.MCAP)
    out["mcap_msgzstd"] = d / "mcap_msgzstd"
    write_ros2(sim_log, out["mcap_msgzstd"], StoragePlugin.MCAP,
               compression=CompressionMode.MESSAGE)
    out["mcap_filezstd"] = d / "mcap_filezstd"
    write_ros2(sim_log, out["mcap_filezstd"], StoragePlugin.MCAP, compression=CompressionMode.FILE)
    out["split"] = d / "split"
    split_ros2(sim_log, out["split"])
    ours = d / "ours.mcap"
    with LogWriter(ours, site=sim_log.site, t0_ns=sim_log.t0_ns) as w:
        w.write_imu(sim_log.t, sim_log.omega_ib_b, sim_log.f_ib_b)
        w.write_encoder(sim_log.t_encoder, sim_log.theta_encoder)
    out["ours"] = ours
    try:
        from compression import zstd  # Python >= 3.14
    except ImportError:
        from backports import zstd

    out["mcap.zstd"] = d / "ours.mcap.zstd"
    out["mcap.zstd"].write_bytes(zstd.compress(ours.read_bytes()))
    return out


FOREIGN = ["ros1", "ros1_lz4", "ros1_split", "sqlite3", "sqlite3_msgzstd", "mcap",
           "mcap_msgzstd", "mcap_filezstd", "split", "mcap.zstd"]


@pytest.mark.parametrize("kind", FOREIGN)
def test_foreign_round_trip(kind: str, bags: dict[str, Path], sim_log: ImuLog) -> None:
    """Each layout reads back to the simulated arrays (ns stamps, bit-equal values, t0)."""
    p = bags[kind]
    assert is_foreign_log(p) == (kind != "mcap")       # one plain .mcap: read_log's job
    log = read_foreign_log(p)
    if kind == "mcap":
        assert_same(read_log(p), sim_log)
    assert_same(log, sim_log)
    assert log.t0_ns == sim_log.t0_ns
    assert log.interval_mean
    if kind not in ("ros1", "ros1_lz4", "ros1_split"):       # ROS 1 bags carry no metadata
        assert log.site["latitude_deg"] == sim_log.site["latitude_deg"]
    else:
        assert log.site == {}


@pytest.mark.parametrize("kind", ["ros1_split", "split", "mcap.zstd"])
def test_foreign_stream_concatenates(kind: str, bags: dict[str, Path]) -> None:
    """iter_foreign_log pieces are chunk_s long and concatenate to read_foreign_log exactly."""
    whole = read_foreign_log(bags[kind])
    pieces = list(iter_foreign_log(bags[kind], chunk_s=25.0))
    assert len(pieces) == 5
    for i, pc in enumerate(pieces):
        assert pc.t.min() >= 25.0 * i and pc.t.max() < 25.0 * (i + 1)
        assert pc.t0_ns == whole.t0_ns
    np.testing.assert_array_equal(np.concatenate([p.t for p in pieces]), whole.t)
    np.testing.assert_array_equal(np.concatenate([p.f_ib_b for p in pieces]), whole.f_ib_b)
    np.testing.assert_array_equal(np.concatenate([p.t_encoder for p in pieces]),
                                  whole.t_encoder)


def test_plain_mcap_is_not_foreign(bags: dict[str, Path]) -> None:
    """Our MCAP file is left to read_log; a missing path is not foreign either."""
    assert not is_foreign_log(bags["ours"])
    assert not is_foreign_log(bags["ours"].parent / "nothing.bag")


def test_missing_topic_names_the_topics(bags: dict[str, Path]) -> None:
    """A wrong IMU topic is a LogReadError listing the topics present and a hint."""
    with pytest.raises(LogReadError, match=r"topics present: .*/imu/data_raw.*try --imu-topic"):
        read_foreign_log(bags["ros1"], imu_topic="/imu")


def test_topic_with_wrong_type_is_refused(bags: dict[str, Path]) -> None:
    """An IMU topic that holds JointState messages is refused, naming both types."""
    with pytest.raises(LogReadError, match="has type 'sensor_msgs/msg/JointState', expected "
                                           "'sensor_msgs/msg/Imu'"):
        read_foreign_log(bags["sqlite3"], imu_topic=DEFAULT_ENCODER_TOPIC,
                         encoder_topic=DEFAULT_IMU_TOPIC)


def test_not_a_bag_is_one_line_error(tmp_path: Path) -> None:
    """Garbage named .bag / .mcap.zstd gives a one-line LogReadError, not a traceback."""
    for name in ("junk.bag", "junk.mcap.zstd"):
        p = tmp_path / name
        p.write_bytes(b"not a bag at all" * 10)
        with pytest.raises(LogReadError) as e:
            read_foreign_log(p)
        assert "\n" not in str(e.value)


def test_slow_path_equals_fast_path(sim_log: ImuLog) -> None:
    """Messages whose layouts differ (two frame ids) decode message by message to the same
    values as the fixed-layout fast path."""
    from rosbags.typesys import Stores, get_typestore

    from northfinder.graph.io.rosdecode import decode_imu

    ts, msgs = _messages(sim_log, False, 0.0, 0.1)
    imu = [m for m in msgs if m[0] == DEFAULT_IMU_TOPIC]
    raw = [bytes(ts.serialize_cdr(m[2], m[3])) for m in imu]
    fast = decode_imu(raw, False, lambda b: ts.deserialize_cdr(b, "sensor_msgs/msg/Imu"))
    imu[0][2].header.frame_id = "imu_link_0"
    raw[0] = bytes(ts.serialize_cdr(imu[0][2], imu[0][3]))
    slow = decode_imu(raw, False, lambda b: ts.deserialize_cdr(b, "sensor_msgs/msg/Imu"))
    np.testing.assert_array_equal(fast.values, slow.values)
    np.testing.assert_array_equal(fast.stamp_ns, slow.stamp_ns)
    np.testing.assert_array_equal(fast.values[:, :3], sim_log.omega_ib_b[:len(raw)])
    assert get_typestore(Stores.ROS2_HUMBLE) is not None


def test_ros1_heading_matches_mcap(bags: dict[str, Path]) -> None:
    """smooth_batch on the ROS 1 copy gives our MCAP copy's heading within 0.05 sigma."""
    from dataclasses import replace

    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph.batch import smooth_batch

    ours = read_log(bags["ours"])
    ros1 = replace(read_foreign_log(bags["ros1"]), site=ours.site)
    a, b = smooth_batch(ours, NAVGRADE), smooth_batch(ros1, NAVGRADE)
    d = (a.heading - b.heading + np.pi) % (2 * np.pi) - np.pi
    assert abs(d) < 0.05 * a.heading_sigma, f"{d / a.heading_sigma:.3f} sigma"


@pytest.mark.parametrize("kind", FOREIGN)
def test_read_log_dispatches_foreign(kind: str, bags: dict[str, Path], sim_log: ImuLog) -> None:
    """The generic read_log / iter_log entry points read every foreign layout (the hook that
    every command goes through) and agree with read_foreign_log."""
    from northfinder.graph.io import iter_log
    from northfinder.graph.io.foreign import read_foreign_log

    via_read = read_log(bags[kind])
    assert_same(via_read, read_foreign_log(bags[kind]))
    pieces = list(iter_log(bags[kind], chunk_s=50.0))
    assert len(pieces) >= 2
    assert np.array_equal(np.concatenate([p.t for p in pieces]), via_read.t)


@pytest.mark.parametrize("kind", FOREIGN)
def test_info_on_foreign_logs(kind: str, bags: dict[str, Path], sim_log: ImuLog,
                              tmp_path: Path) -> None:
    """`northfinder info --json` on every foreign layout: both topics with the written message
    counts, the samples, duration and format, the same as for our MCAP copy."""
    from northfinder.graph.cli.main import main

    out = tmp_path / "info.json"
    assert main(["info", str(bags[kind]), "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    counts = {t["topic"]: (t["type"], t["count"]) for t in d["topics"]}
    assert counts == {DEFAULT_IMU_TOPIC: ("sensor_msgs/msg/Imu", sim_log.n),
                      DEFAULT_ENCODER_TOPIC: ("sensor_msgs/msg/JointState",
                                              len(sim_log.t_encoder))}
    assert d["samples"] == sim_log.n and d["encoder_samples"] == len(sim_log.t_encoder)
    assert d["duration_s"] == pytest.approx(sim_log.t[-1], abs=1e-9)
    assert d["profile"] == ("ros1" if kind.startswith("ros1") else "ros2")
    expected = {"ros1": "ros1 bag", "ros1_lz4": "ros1 bag", "ros1_split": "ros1 bags (2 files)",
                "sqlite3": "rosbag2 sqlite3", "sqlite3_msgzstd": "rosbag2 sqlite3, zstd message",
                "mcap": "rosbag2 mcap", "mcap_msgzstd": "rosbag2 mcap, zstd message",
                "mcap_filezstd": "rosbag2 mcap, zstd file", "split": "rosbag2 sqlite3",
                "mcap.zstd": "mcap.zstd"}
    assert d["format"] == expected[kind]
    assert d["size_bytes"] > 0
    if kind.startswith("ros1"):
        assert d["site"] == {}
    elif kind != "mcap":    # a plain one-.mcap folder is read_log's: its custom_data is unread
        assert d["site"]["latitude_deg"] == sim_log.site["latitude_deg"]


def test_info_prints_bag_topics(bags: dict[str, Path], sim_log: ImuLog,
                                capsys: pytest.CaptureFixture[str]) -> None:
    """The printed info of a ROS 1 bag names the format and lists each topic with its count."""
    from northfinder.graph.cli.main import main

    assert main(["info", str(bags["ros1"])]) == 0
    text = capsys.readouterr().out
    assert "ros1 bag, profile ros1" in text
    import re

    assert re.search(rf"{DEFAULT_IMU_TOPIC}\s+sensor_msgs/msg/Imu\s+{sim_log.n}\n", text)


def test_sqlite3_heading_matches_mcap(bags: dict[str, Path]) -> None:
    """smooth_batch on the rosbag2 sqlite3 copy (rosbags' writer) gives our MCAP copy's
    heading within 0.05 sigma."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph.batch import smooth_batch

    ours = read_log(bags["ours"])
    db3 = read_log(bags["sqlite3"])
    assert db3.site["latitude_deg"] == ours.site["latitude_deg"]
    a, b = smooth_batch(ours, NAVGRADE), smooth_batch(db3, NAVGRADE)
    d = (a.heading - b.heading + np.pi) % (2 * np.pi) - np.pi
    assert abs(d) < 0.05 * a.heading_sigma, f"{d / a.heading_sigma:.3f} sigma"
