"""Read the logs labs have besides plain MCAP: ROS 1 bags, rosbag2 folders, ``.mcap.zstd``.

Inputs (docs/formats.md): a ROS 1 ``.bag`` (uncompressed, bz2 or lz4 chunks) or a folder of them
(a split recording), a rosbag2 folder (sqlite3 or MCAP storage, split or not, zstd file or
message compression), and a ``.mcap.zstd`` (inflated and read by
:func:`northfinder.graph.io.read_log`). Bags are read with ``rosbags`` (``AnyReader``) into the
same :class:`~northfinder.factors.imu_log.ImuLog` as ``read_log``'s; site / log / truth
metadata come from rosbag2 ``custom_data`` or MCAP metadata records (a ROS 1 bag has none).
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from northfinder.factors.imu_log import ImuLog
from northfinder.graph.io.cdr import IMU_TYPES, JOINT_STATE_TYPES
from northfinder.graph.io.container import LogScan
from northfinder.graph.io.errors import LogReadError, LogWarning
from northfinder.graph.io.metadata import META_LOG, META_SITE, META_TRUTH, decode_meta
from northfinder.graph.io.reader import PieceMaker, check_type, missing_topic
from northfinder.graph.io.rosdecode import (
    NS_PER_S,
    Decoded,
    decode_imu,
    decode_joint_state,
)
from northfinder.graph.io.topics import DEFAULT_ENCODER_TOPIC, DEFAULT_IMU_TOPIC

__all__ = ["describe_format", "is_foreign_log", "iter_foreign_log", "read_foreign_log",
           "read_foreign_log_scan"]

_ZSTD_SUFFIXES = (".mcap.zstd", ".mcap.zst")
#: raw messages decoded together (one fast-path check per batch)
_BATCH = 8192


def is_foreign_log(path: str | os.PathLike[str]) -> bool:
    """True for inputs this module reads and ``read_log`` does not.

    That is a ``.bag`` file, a folder of ``.bag`` files, a ``.mcap.zstd`` / ``.mcap.zst`` file,
    a ``.db3`` file, or a rosbag2 folder (``metadata.yaml``) other than one holding exactly one
    uncompressed ``.mcap`` file (which ``read_log`` reads directly, faster).
    """
    p = Path(path)
    name = p.name.lower()
    if p.is_file():
        return name.endswith((".bag", ".db3", *_ZSTD_SUFFIXES))
    if not p.is_dir():
        return False
    if (p / "metadata.yaml").is_file():
        files = [f for f in p.iterdir() if f.name != "metadata.yaml" and not f.name.startswith(".")]
        plain = len(files) == 1 and files[0].suffix == ".mcap"
        return not plain or _compression_mode(p) not in ("", "none")
    return any(f.suffix == ".bag" for f in p.iterdir())


def _compression_mode(folder: Path) -> str:
    """rosbag2 ``compression_mode`` of a bag folder, lower case ("" when absent or unreadable)."""
    import yaml

    try:
        info = yaml.safe_load((folder / "metadata.yaml").read_text())
        return str(info["rosbag2_bagfile_information"].get("compression_mode") or "").lower()
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return ""


def read_foreign_log(path: str | os.PathLike[str], imu_topic: str = DEFAULT_IMU_TOPIC,
                     encoder_topic: str = DEFAULT_ENCODER_TOPIC,
                     instantaneous: bool | None = None, use_encoder: bool = True, *,
                     joint_name: str | None = None) -> ImuLog:
    """Read a ROS 1 bag, rosbag2 folder or ``.mcap.zstd`` (never modified) into an
    :class:`ImuLog`; parameters and result as :func:`northfinder.graph.io.read_log`.

    Raises
    ------
    LogReadError
        Unreadable or unsupported input, missing IMU topic, wrong type, no messages.
    """
    pieces = list(_pieces(path, float("inf"), imu_topic, encoder_topic, instantaneous,
                          use_encoder, joint_name))
    if len(pieces) != 1:  # pragma: no cover - one infinite piece by construction
        raise LogReadError(f"{Path(path).name}: internal error: {len(pieces)} pieces")
    return pieces[0]


def iter_foreign_log(path: str | os.PathLike[str], chunk_s: float = 60.0,
                     imu_topic: str = DEFAULT_IMU_TOPIC,
                     encoder_topic: str = DEFAULT_ENCODER_TOPIC,
                     instantaneous: bool | None = None, use_encoder: bool = True, *,
                     joint_name: str | None = None) -> Iterator[ImuLog]:
    """Stream a foreign log in pieces of ``chunk_s`` seconds, as ``iter_log`` does.

    Concatenating the pieces gives :func:`read_foreign_log` exactly. Memory: one piece plus one
    batch of messages (a file-compressed bag is first inflated to a temporary file).

    Raises
    ------
    ValueError
        ``chunk_s`` not a positive finite number.
    LogReadError
        As :func:`read_foreign_log` (on first use).
    """
    chunk_s = float(chunk_s)
    if not np.isfinite(chunk_s) or chunk_s <= 0:
        raise ValueError(f"chunk_s must be a positive number of seconds, got {chunk_s}")
    return _pieces(path, chunk_s, imu_topic, encoder_topic, instantaneous, use_encoder,
                   joint_name)


def read_foreign_log_scan(path: str | os.PathLike[str], imu_topic: str = DEFAULT_IMU_TOPIC,
                          encoder_topic: str = DEFAULT_ENCODER_TOPIC,
                          instantaneous: bool | None = None, use_encoder: bool = True, *,
                          joint_name: str | None = None) -> tuple[ImuLog, LogScan]:
    """:func:`read_foreign_log` and what the input holds, as ``read_log_scan`` gives for MCAP.

    A ``.mcap.zstd`` is inflated once and scanned as MCAP (profile, every channel with its
    readable message count, damage). For a bag the :class:`LogScan` lists every topic with its
    type and the message count of the bag's index (rosbags' ``msgcount``, summed over the
    files of a split recording); its ``profile`` is ``ros1`` or ``ros2``.

    Raises
    ------
    LogReadError
        As :func:`read_foreign_log`.
    """
    p = Path(path)
    if p.is_file() and p.name.lower().endswith(_ZSTD_SUFFIXES):
        from northfinder.graph.io.reader import read_log_scan

        with _inflated(p) as out:
            log, scan = read_log_scan(out, imu_topic, encoder_topic, instantaneous, use_encoder,
                                      joint_name=joint_name)
        scan.path = str(p)
        return log, scan
    log = read_foreign_log(p, imu_topic, encoder_topic, instantaneous, use_encoder,
                           joint_name=joint_name)
    return log, _bag_scan(p)


def _bag_scan(p: Path) -> LogScan:
    """Topics, types and index message counts of a bag (one channel per topic and type)."""
    from rosbags.highlevel import AnyReader

    paths = _bag_paths(p)
    counts: dict[tuple[str, str], int] = {}
    try:
        with AnyReader(paths) as reader:
            conns, ros2 = list(reader.connections), bool(reader.is2)
    except Exception as e:  # noqa: BLE001 - rosbags raises many types for unreadable bags
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LogWarning)     # said once, by the read itself
            salvaged = _salvaged(p, paths, e)
        conns, ros2 = salvaged.connections, False
    for c in conns:
        key = (c.topic, c.msgtype)
        counts[key] = counts.get(key, 0) + int(c.msgcount or 0)
    scan = LogScan(str(p), profile="ros2" if ros2 else "ros1")
    encoding = "cdr" if ros2 else "ros1"
    for cid, ((topic, typ), n) in enumerate(sorted(counts.items()), start=1):
        scan.schemas[cid] = (typ, "ros2msg" if ros2 else "ros1msg", b"")
        scan.channels[cid] = (topic, cid, encoding, {})
        scan.counts[cid] = n
    return scan


def describe_format(path: str | os.PathLike[str]) -> str:
    """The input's container in words: ``mcap``, ``mcap.zstd``, ``ros1 bag``, ``ros1 bags
    (N files)``, ``rosbag2 sqlite3`` or ``rosbag2 mcap`` (with ``, zstd file|message`` when
    compressed)."""
    p = Path(path)
    name = p.name.lower()
    if p.is_file():
        if name.endswith(_ZSTD_SUFFIXES):
            return "mcap.zstd"
        if name.endswith(".bag"):
            return "ros1 bag"
        if name.endswith(".db3"):
            return "rosbag2 sqlite3"
        return "mcap"
    if not (p / "metadata.yaml").is_file():
        n = sum(1 for f in p.iterdir() if f.suffix == ".bag") if p.is_dir() else 0
        return f"ros1 bags ({n} files)"
    import yaml

    try:
        info = yaml.safe_load((p / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        storage = str(info.get("storage_identifier") or "?")
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        storage = "?"
    mode = _compression_mode(p)
    return f"rosbag2 {storage}" + (f", zstd {mode}" if mode not in ("", "none") else "")


# ----------------------------------------------------------------------------------------------
# sources
# ----------------------------------------------------------------------------------------------

def _bag_paths(p: Path) -> list[Path]:
    """The paths AnyReader takes for ``p``: ROS 1 bag files, or one rosbag2 folder."""
    if not p.exists():
        raise LogReadError(f"{p}: no such file or directory")
    if p.is_file():
        low = p.name.lower()
        if low.endswith(".bag"):
            return [p]
        if low.endswith(".db3"):
            if (p.parent / "metadata.yaml").is_file():
                return [p.parent]
            raise LogReadError(f"{p.name}: a .db3 file needs the metadata.yaml of its rosbag2 "
                               "folder beside it; pass the folder")
        raise LogReadError(f"{p.name}: not a ROS 1 bag, rosbag2 folder or .mcap.zstd file")
    if (p / "metadata.yaml").is_file():
        return [p]
    bags = sorted(f for f in p.iterdir() if f.suffix == ".bag")
    if not bags:
        raise LogReadError(f"{p} is a folder with neither metadata.yaml (rosbag2) nor .bag files")
    others = sorted(f.name for f in p.iterdir() if f.suffix != ".bag" and not f.name.startswith("."))
    logs = [n for n in others if n.lower().endswith((".mcap", ".db3", *_ZSTD_SUFFIXES))]
    if logs:
        raise LogReadError(f"{p} holds ROS 1 bags ({bags[0].name}) and other logs ({logs[0]}): "
                           "which recording is meant is ambiguous; pass one file")
    if others:
        warnings.warn(f"{p.name}: reading the {len(bags)} .bag file(s) as one split recording "
                      f"(ignoring {', '.join(others[:3])}{' ...' if len(others) > 3 else ''})",
                      LogWarning, stacklevel=2)
    return bags


def _metadata(paths: list[Path]) -> dict[str, Any]:
    """northfinder.* metadata of a bag: rosbag2 ``custom_data``, else MCAP metadata records."""
    out: dict[str, Any] = {}
    if len(paths) != 1 or not paths[0].is_dir():
        return out                                  # ROS 1 bags have no metadata
    out.update(custom_metadata(paths[0]))
    if out:
        return out
    from mcap.reader import make_reader

    for f in sorted(paths[0].glob("*.mcap"))[:1]:
        with contextlib.suppress(Exception), open(f, "rb") as fh:
            for rec in make_reader(fh).iter_metadata():
                if rec.name in (META_SITE, META_LOG, META_TRUTH):
                    out[rec.name] = decode_meta(rec.metadata)
    return out


def custom_metadata(folder: Path) -> dict[str, Any]:
    """The ``northfinder.*`` entries of a rosbag2 folder's ``metadata.yaml`` ``custom_data``,
    each a JSON object; one that is not is a :class:`LogWarning` and ignored."""
    import yaml

    out: dict[str, Any] = {}
    custom: Any = {}
    with contextlib.suppress(OSError, yaml.YAMLError, AttributeError, TypeError, KeyError):
        info = yaml.safe_load((folder / "metadata.yaml").read_text())
        custom = info["rosbag2_bagfile_information"].get("custom_data") or {}
    for name in (META_SITE, META_LOG, META_TRUTH):
        if not isinstance(custom, dict) or name not in custom:
            continue
        try:
            val = json.loads(custom[name])
        except (ValueError, TypeError, RecursionError):
            val = None
        if isinstance(val, dict):
            out[name] = val
        else:
            warnings.warn(f"{folder.name}/metadata.yaml: custom_data {name} is not a JSON "
                          f"object ({str(custom[name])[:40]!r}): ignored"
                          + ("; pass --lat" if name == META_SITE else ""),
                          LogWarning, stacklevel=2)
    return out


def _connections(reader: Any, topic: str, types: frozenset[str], what: str,
                 required: bool, name: str) -> list[Any]:
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        if not required:
            return []
        present = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
        raise missing_topic(what, topic, name, ", ".join(present),
                            sorted({c.topic for c in reader.connections if c.msgtype in types}))
    for c in conns:
        check_type(topic, c.msgtype, types)
    return conns


@dataclass
class _Buffer:
    """Decoded samples waiting to be cut into pieces."""

    width: int
    stamp: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    log: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    vals: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.vals = np.zeros((0, self.width))

    def add(self, log_ns: np.ndarray, dec: Decoded) -> None:
        self.stamp = np.concatenate([self.stamp, dec.stamp_ns])
        self.log = np.concatenate([self.log, log_ns])
        self.vals = np.concatenate([self.vals, dec.values])

    def take(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        st, va = self.stamp[:n], self.vals[:n]
        self.stamp, self.log, self.vals = self.stamp[n:], self.log[n:], self.vals[n:]
        return st, va


def _pieces(path: str | os.PathLike[str], chunk_s: float, imu_topic: str, encoder_topic: str,
            instantaneous: bool | None, use_encoder: bool,
            joint_name: str | None) -> Iterator[ImuLog]:
    p = Path(path)
    if p.is_file() and p.name.lower().endswith(_ZSTD_SUFFIXES):
        yield from _zstd_pieces(p, chunk_s, imu_topic, encoder_topic, instantaneous,
                                use_encoder, joint_name)
        return
    from rosbags.highlevel import AnyReader

    paths = _bag_paths(p)
    reader: Any
    try:
        reader = AnyReader(paths)
        reader.open()
    except LogReadError:
        raise
    except Exception as e:  # noqa: BLE001 - rosbags raises many types for unreadable bags
        reader = _salvaged(p, paths, e)
    try:
        yield from _bag_pieces(reader, paths, p.name, chunk_s, imu_topic,
                               encoder_topic if use_encoder and encoder_topic != imu_topic
                               else None, instantaneous, joint_name)
    finally:
        with contextlib.suppress(Exception):
            reader.close()


def _salvaged(p: Path, paths: list[Path], error: BaseException) -> Any:
    """ROS 1 bags that ``rosbags`` cannot open (a cut or unfinished file: no index) read record
    by record (:mod:`graph.io.ros1_salvage`), with one :class:`LogWarning`; anything else, or
    nothing readable, is the one-line refusal of ``error``."""
    from northfinder.graph.io.ros1_salvage import salvage_ros1

    refusal = LogReadError(f"{p.name}: cannot read as a bag ({_one_line(error)})")
    if not all(f.is_file() and f.suffix == ".bag" for f in paths):
        raise refusal from None
    try:
        bag = salvage_ros1(paths)
    except (OSError, ValueError):
        raise refusal from None
    if not bag.records:
        raise refusal from None
    warnings.warn(f"{p.name}: the bag's index is damaged or missing (a cut or unfinished "
                  f"recording): read {len(bag.records)} message(s) in file order, up to byte "
                  f"{bag.read_bytes} of {bag.size_bytes}; the rest is lost", LogWarning,
                  stacklevel=3)
    return bag


def _one_line(e: BaseException) -> str:
    text = str(e).splitlines()[0] if str(e) else ""
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


@contextlib.contextmanager
def _inflated(p: Path) -> Iterator[Path]:
    """A file-compressed ``.mcap.zstd`` inflated to a temporary ``.mcap`` (removed on exit)."""
    try:
        from compression import zstd  # type: ignore[import-not-found]  # Python >= 3.14
    except ImportError:
        from backports import zstd  # rosbags' dependency on Python < 3.14

    with tempfile.TemporaryDirectory(prefix="northfinder-") as tmp:
        out = Path(tmp) / p.name[: p.name.lower().rfind(".mcap") + len(".mcap")]
        try:
            with open(p, "rb") as src, zstd.open(src, "rb") as inf, open(out, "wb") as dst:
                shutil.copyfileobj(inf, dst, 1 << 20)
        except (OSError, zstd.ZstdError, EOFError) as e:
            raise LogReadError(f"{p.name}: not a readable zstd file ({_one_line(e)})") from None
        yield out


def _zstd_pieces(p: Path, chunk_s: float, imu_topic: str, encoder_topic: str,
                 instantaneous: bool | None, use_encoder: bool,
                 joint_name: str | None) -> Iterator[ImuLog]:
    """A file-compressed MCAP: inflate to a temporary file, read with our MCAP reader."""
    from northfinder.graph.io.reader import iter_log, read_log

    with _inflated(p) as out:
        if np.isinf(chunk_s):
            yield read_log(out, imu_topic, encoder_topic, instantaneous, use_encoder,
                           joint_name=joint_name)
        else:
            yield from iter_log(out, chunk_s, imu_topic, encoder_topic, instantaneous,
                                use_encoder, joint_name=joint_name)


def _bag_pieces(reader: Any, paths: list[Path], name: str, chunk_s: float, imu_topic: str,
                enc_topic: str | None, instantaneous: bool | None,
                joint_name: str | None) -> Iterator[ImuLog]:
    """Decode the bag's IMU and encoder messages in batches and cut them into pieces."""
    imu_conns = _connections(reader, imu_topic, IMU_TYPES, "imu", True, name)
    enc_conns = (_connections(reader, enc_topic, JOINT_STATE_TYPES, "encoder", False, name)
                 if enc_topic is not None else [])
    meta = _metadata(paths)
    log_meta = meta.get(META_LOG, {})
    interval_mean = (bool(log_meta.get("interval_mean", True)) if instantaneous is None
                     else not instantaneous)
    site, truth = meta.get(META_SITE, {}), meta.get(META_TRUTH)
    cut = _Cutter(chunk_s, bool(enc_conns), interval_mean, site, truth)
    imu_ids = {id(c) for c in imu_conns}
    imu_type = imu_conns[0].msgtype
    enc_type = enc_conns[0].msgtype if enc_conns else ""
    ros1 = not reader.is2
    raw: dict[bool, list[bytes]] = {True: [], False: []}
    logs: dict[bool, list[int]] = {True: [], False: []}

    def flush() -> Iterator[ImuLog]:
        try:
            imu = decode_imu(raw[True], ros1, lambda m: reader.deserialize(m, imu_type))
            enc = decode_joint_state(raw[False], ros1,
                                     lambda m: reader.deserialize(m, enc_type), joint_name)
        except Exception as e:  # noqa: BLE001 - whatever the reference decoder refuses
            raise LogReadError(f"{name}: undecodable message ({_one_line(e)})") from None
        keep = np.isfinite(enc.values[:, 0])
        cut.add(np.asarray(logs[True], np.int64), imu,
                np.asarray(logs[False], np.int64)[keep], Decoded(enc.stamp_ns[keep],
                                                                 enc.values[keep]))
        for k in (True, False):
            raw[k].clear()
            logs[k].clear()
        yield from cut.pieces(final=False)

    try:
        for conn, log_ns, data in reader.messages(connections=imu_conns + enc_conns):
            is_imu = id(conn) in imu_ids
            raw[is_imu].append(bytes(data))
            logs[is_imu].append(log_ns)
            if len(raw[True]) + len(raw[False]) >= _BATCH:
                yield from flush()
    except LogReadError:
        raise
    except Exception as e:  # noqa: BLE001 - storage errors of three formats
        raise LogReadError(f"{name}: corrupt bag ({_one_line(e)})") from None
    yield from flush()
    if cut.n_out == 0 and not len(cut.imu.stamp):
        raise LogReadError(f"no readable messages on {imu_topic!r} in {name}")
    yield from cut.pieces(final=True)


class _Cutter(PieceMaker):
    """Cut decoded samples into time pieces (the rule of ``iter_log``)."""

    def __init__(self, chunk_s: float, has_encoder: bool, interval_mean: bool,
                 site: Any, truth: Any) -> None:
        self.chunk_s = chunk_s
        self.has_encoder = has_encoder
        self.interval_mean = interval_mean
        self.site = dict(site) if isinstance(site, dict) else {}
        self.truth = dict(truth) if isinstance(truth, dict) else None
        self.imu, self.enc = _Buffer(6), _Buffer(1)
        self.t0: int | None = None
        self.zero: bool | None = None       # all stamps zero: use log times (first batch decides)
        self.enc_seen = False
        self.horizon = -np.inf              # latest log time seen [ns]
        self.piece = 0
        self.n_out = 0

    def add(self, imu_log: np.ndarray, imu: Decoded, enc_log: np.ndarray, enc: Decoded) -> None:
        if len(imu_log) and self.zero is None:
            self.zero = bool(np.all(imu.stamp_ns == 0))
        if self.zero:
            imu = Decoded(imu_log, imu.values)
            enc = Decoded(enc_log, enc.values)
        self.imu.add(imu_log, imu)
        self.enc.add(enc_log, enc)
        self.enc_seen |= len(enc_log) > 0
        for a in (imu_log, enc_log):
            if len(a):
                self.horizon = max(self.horizon, float(a.max()))

    def pieces(self, final: bool) -> Iterator[ImuLog]:
        while len(self.imu.stamp):
            if self.t0 is None:
                self.t0 = int(self.imu.stamp[0])
            end = (self.piece + 1) * self.chunk_s
            t = (self.imu.stamp - self.t0).astype(np.float64) / NS_PER_S
            over = np.nonzero(t >= end)[0]
            if not len(over):
                if not final:
                    return
                cut, ecut = len(t), len(self.enc.stamp)
            else:
                cut = int(over[0])
                if cut == 0:                      # a gap in the IMU: skip empty pieces
                    nxt = max(self.piece + 1, int(t[0] // self.chunk_s))
                    while nxt > self.piece + 1 and nxt * self.chunk_s > t[0]:
                        nxt -= 1
                    self.piece = nxt
                    continue
                te = (self.enc.stamp - self.t0).astype(np.float64) / NS_PER_S
                eover = np.nonzero(te >= end)[0]
                stalled = self.horizon >= float(self.imu.log[cut]) + self.chunk_s * NS_PER_S
                if len(eover):
                    ecut = int(eover[0])
                elif final or not self.has_encoder or stalled:
                    ecut = len(te)
                else:
                    return                        # wait for the encoder to pass the piece end
            st, va = self.imu.take(cut)
            est, eva = self.enc.take(ecut)
            self.n_out += len(st)
            self.piece += 1
            yield self._make(st, va, est, eva)
