"""Writing a lab log: :class:`LogWriter` streams IMU and encoder samples into a ROS 2 MCAP file.

The writer encodes with the fixed CDR layouts of :mod:`graph.io.cdr` and writes MCAP records
itself (chunks hold the IMU block then the encoder block of one time window, with message
indexes, summary and footer), atomically. Time: MCAP ``log_time = publish_time = header.stamp``
[int64 ns]; in memory float64 seconds from ``t0_ns``. See docs/conventions.md "Log files".
"""
from __future__ import annotations

import contextlib
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from northfinder.graph.io.cdr import (IMU_MSGDEF, JOINT_STATE_MSGDEF, NS_PER_S,
                                      encode_imu_cdr, encode_joint_state_cdr, imu_data_dtype)
from northfinder.graph.io.container import (CHUNK_BYTES, MAGIC, MSG_MIN_BODY, MSG_PREFIX,
                                            OP_CHANNEL, OP_CHUNK, OP_CHUNK_INDEX, OP_DATA_END,
                                            OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_MESSAGE_INDEX,
                                            OP_METADATA, OP_METADATA_INDEX, OP_SCHEMA,
                                            OP_STATISTICS, OP_SUMMARY_OFFSET, pack_bytes,
                                            pack_map, pack_record, pack_str)
from northfinder.graph.io.metadata import META_LOG, META_SITE, META_TRUTH, encode_meta
from northfinder.graph.io.topics import (DEFAULT_ENCODER_TOPIC, DEFAULT_IMU_TOPIC, IMU_TYPE,
                                         JOINT_STATE_TYPE, TABLE_JOINT)

__all__ = ["LogWriter", "QOS_PROFILE_YAML", "DEFAULT_T0_NS"]

#: rosbag2 (Humble-style, numeric) offered QoS: reliable, volatile, keep-last 1000, no deadlines
QOS_PROFILE_YAML = (
    "- history: 1\n"
    "  depth: 1000\n"
    "  reliability: 1\n"
    "  durability: 2\n"
    "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  avoid_ros_namespace_conventions: false\n"
)

DEFAULT_T0_NS = 1_700_000_000 * NS_PER_S
#: if only the IMU stream is being written, flush chunks once this many samples are pending
_MAX_PENDING_ONE_STREAM = 2_000_000


def _message_records(payload: np.ndarray, channel_id: int, seq0: int,
                     log_ns: np.ndarray) -> np.ndarray:
    """Wrap CDR payloads into MCAP Message records, shape (N,) of itemsize 31 + payload."""
    size = payload.dtype.itemsize
    dt = np.dtype({"names": ["op", "len", "chan", "seq", "log", "pub", "data"],
                   "formats": ["u1", "<u8", "<u2", "<u4", "<u8", "<u8", f"V{size}"],
                   "offsets": [0, 1, 9, 11, 15, 23, 31], "itemsize": MSG_PREFIX + size})
    rec = np.empty(len(payload), dt)
    rec["op"] = OP_MESSAGE
    rec["len"] = size + MSG_MIN_BODY
    rec["chan"] = channel_id
    rec["seq"] = (seq0 + np.arange(len(payload))) % (2**32)
    rec["log"] = log_ns
    rec["pub"] = log_ns
    rec["data"] = payload.view(f"V{size}")
    return rec


@dataclass
class _Stream:
    """Pending samples of one channel, kept as arrays until a chunk window is complete."""

    channel_id: int
    ns: list[np.ndarray] = field(default_factory=list)
    values: list[tuple[np.ndarray, ...]] = field(default_factory=list)
    count_pending: int = 0
    seq: int = 0
    last_ns: int | None = None
    total: int = 0

    def push(self, ns: np.ndarray, *vals: np.ndarray) -> None:
        if len(ns) == 0:
            return
        self.ns.append(ns)
        self.values.append(vals)
        self.count_pending += len(ns)
        self.last_ns = int(ns[-1])
        self.total += len(ns)

    def take_all(self, widths: tuple[int, ...]) -> tuple[np.ndarray, list[np.ndarray]]:
        if not self.ns:
            return np.zeros(0, np.int64), [np.zeros((0, w) if w else 0) for w in widths]
        ns = np.concatenate(self.ns)
        vals = [np.concatenate([v[i] for v in self.values]) for i in range(len(self.values[0]))]
        return ns, vals

    def keep(self, ns: np.ndarray, vals: list[np.ndarray], start: int) -> None:
        self.ns, self.values, self.count_pending = [], [], 0
        if start < len(ns):
            self.ns = [ns[start:]]
            self.values = [tuple(v[start:] for v in vals)]
            self.count_pending = len(ns) - start


class LogWriter:
    """Write an IMU (+ encoder) lab log as a ROS 2 MCAP file, atomically.

    Parameters
    ----------
    path : str or Path
        Output file, replaced atomically on success (:mod:`graph.io.atomic`); on an exception
        inside the ``with`` block it is left untouched.
    site : dict
        Site description (``latitude_deg``, ``height_m``, ``imu`` ...), metadata
        ``northfinder.site``.
    truth : dict, optional
        Simulator truth, metadata ``northfinder.truth``.
    imu_topic, encoder_topic : str
        Topic names.
    t0_ns : int
        Absolute time [ns] of ``t = 0``.
    interval_mean : bool
        Whether samples are interval means (stored in metadata ``northfinder.log``).
    frame_id : str
        ``header.frame_id`` of the Imu messages.
    compression : {"zstd", "lz4", ""}
        Chunk compression.
    chunk_bytes : int
        Target uncompressed chunk size [bytes].

    Examples
    --------
    >>> with LogWriter("run.mcap", site={"latitude_deg": 52.0}) as w:   # doctest: +SKIP
    ...     w.write_imu(t, omega_ib_b, f_ib_b)
    ...     w.write_encoder(t_enc, theta_enc)
    """

    def __init__(self, path: str | os.PathLike[str], site: dict[str, Any],
                 truth: dict[str, Any] | None = None, imu_topic: str = DEFAULT_IMU_TOPIC,
                 encoder_topic: str = DEFAULT_ENCODER_TOPIC,
                 t0_ns: int = DEFAULT_T0_NS, interval_mean: bool = True, *,
                 frame_id: str = "imu", joint_name: str = TABLE_JOINT, compression: str = "zstd",
                 chunk_bytes: int = CHUNK_BYTES) -> None:
        if not isinstance(site, dict):
            raise ValueError(f"site must be a dict, got {type(site).__name__}")
        if truth is not None and not isinstance(truth, dict):
            raise ValueError(f"truth must be a dict or None, got {type(truth).__name__}")
        if compression not in ("zstd", "lz4", ""):
            raise ValueError(f"compression must be 'zstd', 'lz4' or '', got {compression!r}")
        if not imu_topic or not encoder_topic or imu_topic == encoder_topic:
            raise ValueError("imu_topic and encoder_topic must be distinct, non-empty names")
        if chunk_bytes < 1024:
            raise ValueError(f"chunk_bytes must be >= 1024, got {chunk_bytes}")
        if int(t0_ns) < 0:
            raise ValueError(f"t0_ns must be >= 0 (ns since the UNIX epoch), got {t0_ns}")
        self.path = Path(path)
        self._t0_ns = int(t0_ns)
        self._frame_id = frame_id
        self._joint_name = joint_name
        self._compression = compression
        self._chunk_bytes = int(chunk_bytes)
        self._imu_rec_size = MSG_PREFIX + imu_data_dtype(len(frame_id.encode()) + 1).itemsize
        self._meta = {META_SITE: encode_meta(site)}
        if truth is not None:
            self._meta[META_TRUTH] = encode_meta(truth)
        self._meta[META_LOG] = encode_meta({
            "interval_mean": bool(interval_mean), "format_version": 1,
            "writer": "northfinder.graph.io.writer", "imu_topic": imu_topic,
            "encoder_topic": encoder_topic})
        self._topics = (imu_topic, encoder_topic)
        self._imu = _Stream(channel_id=1)
        self._enc = _Stream(channel_id=2)
        self._chunk_index: list[bytes] = []
        self._meta_index: list[bytes] = []
        self._chunk_count = 0
        self._last_safe: int | None = None
        self._t_start: int | None = None
        self._t_end: int | None = None
        self._fh: Any = None
        self._tmp: str | None = None
        self._closed = False

    # -- context management ------------------------------------------------------------------
    def __enter__(self) -> "LogWriter":
        self.open()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        """Create the temporary file and write header, schemas, channels and metadata."""
        if self._fh is not None:
            return
        from northfinder.graph.io.atomic import check_output_file, temp_beside

        check_output_file(self.path)          # never a FIFO / device / folder, no mkdir
        self._tmp = temp_beside(self.path)
        self._fh = open(self._tmp, "wb")
        from mcap_ros2 import __version__ as ros2_version

        library = f"northfinder-graph-io mcap-ros2-support/{ros2_version}"
        head = pack_record(OP_HEADER, pack_str("ros2") + pack_str(library))
        self._fh.write(MAGIC + head)
        self._schemas = [pack_record(OP_SCHEMA, struct.pack("<H", 1) + pack_str(IMU_TYPE) + pack_str("ros2msg")
                                 + pack_bytes(IMU_MSGDEF.encode())),
                         pack_record(OP_SCHEMA, struct.pack("<H", 2) + pack_str(JOINT_STATE_TYPE)
                                 + pack_str("ros2msg") + pack_bytes(JOINT_STATE_MSGDEF.encode()))]
        chmeta = {"offered_qos_profiles": QOS_PROFILE_YAML}
        self._channels = [
            pack_record(OP_CHANNEL, struct.pack("<HH", cid, cid) + pack_str(topic) + pack_str("cdr") + pack_map(chmeta))
            for cid, topic in ((1, self._topics[0]), (2, self._topics[1]))]
        for r in self._schemas + self._channels:
            self._fh.write(r)
        for name, d in self._meta.items():
            off = self._fh.tell()
            rec = pack_record(OP_METADATA, pack_str(name) + pack_map(d))
            self._fh.write(rec)
            self._meta_index.append(pack_record(OP_METADATA_INDEX, struct.pack("<QQ", off, len(rec))
                                            + pack_str(name)))

    def _to_ns(self, t: np.ndarray) -> np.ndarray:
        return self._t0_ns + np.round(t * NS_PER_S).astype(np.int64)

    def _check_time(self, t: Any, stream: _Stream, what: str) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        if t.ndim != 1:
            raise ValueError(f"{what} stamps must be 1-D, got shape {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError(f"{what} stamps contain NaN or Inf")
        if np.any(np.abs(t) > 1e8):
            raise ValueError(f"{what} stamps must be seconds from the first sample (|t| <= 1e8 s)")
        ns = self._to_ns(t)
        if len(ns) and ns.min() < 0:
            raise ValueError(f"{what} stamps fall before the UNIX epoch (t0_ns + t < 0)")
        if len(ns) and (np.any(np.diff(ns) < 0) or (stream.last_ns is not None
                                                     and ns[0] < stream.last_ns)):
            raise ValueError(f"{what} stamps go backwards; chunks must arrive in time order")
        return ns

    def write_imu(self, t: np.ndarray, omega_ib_b: np.ndarray, f_ib_b: np.ndarray) -> None:
        """Append IMU samples.

        Parameters
        ----------
        t : ndarray, shape (N,)
            Stamps [s] from the first sample, non-decreasing across calls.
        omega_ib_b : ndarray, shape (N, 3)
            Gyro output [rad/s].
        f_ib_b : ndarray, shape (N, 3)
            Specific force [m/s^2].
        """
        self._require_open()
        ns = self._check_time(t, self._imu, "IMU")
        w = np.asarray(omega_ib_b, np.float64)
        f = np.asarray(f_ib_b, np.float64)
        if w.shape != (len(ns), 3) or f.shape != (len(ns), 3):
            raise ValueError(f"omega_ib_b and f_ib_b must be shape ({len(ns)}, 3), got "
                             f"{w.shape} and {f.shape}")
        self._imu.push(ns, w.copy(), f.copy())
        self._flush(final=False)

    def write_encoder(self, t_encoder: np.ndarray, theta_encoder: np.ndarray) -> None:
        """Append encoder samples.

        Parameters
        ----------
        t_encoder : ndarray, shape (M,)
            Stamps [s], same origin as the IMU, non-decreasing across calls.
        theta_encoder : ndarray, shape (M,)
            Table angle ``theta`` [rad].
        """
        self._require_open()
        ns = self._check_time(t_encoder, self._enc, "encoder")
        th = np.asarray(theta_encoder, np.float64)
        if th.shape != ns.shape:
            raise ValueError(f"theta_encoder must be shape {ns.shape}, got {th.shape}")
        self._enc.push(ns, th.copy())
        self._flush(final=False)

    def _require_open(self) -> None:
        if self._closed:
            raise ValueError("LogWriter is closed")
        if self._fh is None:
            self.open()

    # -- chunking ----------------------------------------------------------------------------
    def _flush(self, final: bool) -> None:
        imu, enc = self._imu, self._enc
        per_chunk = max(1, self._chunk_bytes // self._imu_rec_size)
        safe: int | None = None     # every sample up to this stamp has arrived on both streams
        if not final:
            if imu.count_pending < per_chunk + 1:
                return
            alone = imu.count_pending >= _MAX_PENDING_ONE_STREAM
            if enc.total == 0 and not alone:
                return
            if enc.total > 0 and not alone:
                safe = min(int(imu.last_ns), int(enc.last_ns))
                if safe == self._last_safe:
                    return              # the encoder has not moved on: nothing new to cut
                self._last_safe = safe
        ins, ivals = imu.take_all((3, 3))
        ens, evals = enc.take_all((0,))
        n_ready = len(ins) if safe is None else int(np.searchsorted(ins, safe, side="right"))
        # chunk j holds IMU rows [j*C, (j+1)*C) and the encoder rows up to the next chunk's start
        n_chunks = n_ready // per_chunk if not final else -(-len(ins) // per_chunk)
        if not final and n_ready % per_chunk == 0 and n_chunks:
            n_chunks -= 1                       # the window end (next chunk's first stamp) is unknown
        i_used = min(n_chunks * per_chunk, len(ins))
        if n_chunks:
            bounds_i = np.arange(n_chunks + 1) * per_chunk
            bounds_i[-1] = i_used
            t_end = ins[bounds_i[1:]] if not final else None
            if final:
                e_cut = np.searchsorted(ens, ins[np.minimum(bounds_i[1:], len(ins) - 1)], "left")
                e_cut[-1] = len(ens)
            else:
                e_cut = np.searchsorted(ens, t_end, "left")
            e_start = np.concatenate([[0], e_cut[:-1]])
            e_used = int(e_cut[-1])
            for j in range(n_chunks):       # encode chunk by chunk: cache-sized arrays
                a, b = int(bounds_i[j]), int(bounds_i[j + 1])
                c, d = int(e_start[j]), int(e_cut[j])
                irec = _message_records(encode_imu_cdr(ins[a:b], ivals[0][a:b], ivals[1][a:b],
                                                       self._frame_id),
                                        imu.channel_id, imu.seq + a, ins[a:b])
                erec = _message_records(encode_joint_state_cdr(ens[c:d], evals[0][c:d],
                                                               joint_name=self._joint_name),
                                        enc.channel_id, enc.seq + c, ens[c:d])
                self._write_chunk(irec, erec)
            imu.seq += i_used
            enc.seq += e_used
        else:
            e_used = 0
        if final and e_used < len(ens):         # encoder only (no IMU at all): plain chunks
            erec = _message_records(encode_joint_state_cdr(ens[e_used:], evals[0][e_used:],
                                                           joint_name=self._joint_name),
                                    enc.channel_id, enc.seq, ens[e_used:])
            per_e = max(1, self._chunk_bytes // erec.dtype.itemsize)
            for j in range(0, len(erec), per_e):
                self._write_chunk(erec[:0], erec[j:j + per_e])
            enc.seq += len(erec)
            e_used = len(ens)
        imu.keep(ins, ivals, i_used)
        enc.keep(ens, evals, e_used)

    def _write_chunk(self, irec: np.ndarray, erec: np.ndarray) -> None:
        if len(irec) + len(erec) == 0:
            return
        data = irec.tobytes() + erec.tobytes()
        times = [int(a["log"][k]) for a in (irec, erec) if len(a) for k in (0, -1)]
        t_lo, t_hi = min(times), max(times)
        if self._compression == "zstd":
            import zstandard
            comp = zstandard.ZstdCompressor(level=1).compress(data)
        elif self._compression == "lz4":
            import lz4.frame
            comp = lz4.frame.compress(data)
        else:
            comp = data
        fh = self._fh
        chunk_off = fh.tell()
        body = (struct.pack("<QQQI", t_lo, t_hi, len(data), zlib.crc32(data))
                + pack_str(self._compression) + struct.pack("<Q", len(comp)))
        fh.write(struct.pack("<BQ", OP_CHUNK, len(body) + len(comp)) + body)
        fh.write(comp)
        chunk_len = fh.tell() - chunk_off
        idx_start = fh.tell()
        offsets: dict[int, int] = {}
        pos = 0
        for a, cid in ((irec, self._imu.channel_id), (erec, self._enc.channel_id)):
            if not len(a):
                continue
            entries = np.empty((len(a), 2), "<u8")
            entries[:, 0] = a["log"]
            entries[:, 1] = pos + np.arange(len(a), dtype=np.uint64) * a.dtype.itemsize
            pos += len(a) * a.dtype.itemsize
            offsets[cid] = fh.tell()
            eb = entries.tobytes()
            fh.write(pack_record(OP_MESSAGE_INDEX, struct.pack("<H", cid) + pack_bytes(eb)))
        idx_len = fh.tell() - idx_start
        offs_b = b"".join(struct.pack("<HQ", k, v) for k, v in offsets.items())
        self._chunk_index.append(pack_record(OP_CHUNK_INDEX, struct.pack("<QQQQ", t_lo, t_hi, chunk_off,
                                                                     chunk_len)
                                         + struct.pack("<I", len(offs_b)) + offs_b
                                         + struct.pack("<Q", idx_len) + pack_str(self._compression)
                                         + struct.pack("<QQ", len(comp), len(data))))
        self._chunk_count += 1
        self._t_start = t_lo if self._t_start is None else min(self._t_start, t_lo)
        self._t_end = t_hi if self._t_end is None else max(self._t_end, t_hi)

    # -- finishing ---------------------------------------------------------------------------
    def close(self) -> None:
        """Write the remaining chunks, the summary and the footer; move the file into place."""
        if self._closed:
            return
        if self._fh is None:
            self.open()
        try:
            self._flush(final=True)
            self._finish()
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            from northfinder.graph.io.atomic import commit_temp

            commit_temp(self._tmp, self.path)   # the user's umask; /dev/null written through
            self._closed = True
        except BaseException:
            self.abort()
            raise

    def abort(self) -> None:
        """Discard the temporary file; ``path`` is not created or changed."""
        self._closed = True
        if self._fh is not None:
            with contextlib.suppress(OSError):
                self._fh.close()
        if self._tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(self._tmp)

    def _finish(self) -> None:
        fh = self._fh
        fh.write(pack_record(OP_DATA_END, struct.pack("<I", 0)))
        summary_start = fh.tell()
        groups: list[tuple[int, bytes]] = [(OP_SCHEMA, b"".join(self._schemas)),
                                           (OP_CHANNEL, b"".join(self._channels))]
        counts = {1: self._imu.total, 2: self._enc.total}
        cnt_b = b"".join(struct.pack("<HQ", k, v) for k, v in counts.items())
        stats = pack_record(OP_STATISTICS, struct.pack(
            "<QHIIII", sum(counts.values()), 2, 2, 0, len(self._meta), self._chunk_count)
            + struct.pack("<QQ", self._t_start or 0, self._t_end or 0)
            + struct.pack("<I", len(cnt_b)) + cnt_b)
        groups.append((OP_STATISTICS, stats))
        if self._chunk_index:
            groups.append((OP_CHUNK_INDEX, b"".join(self._chunk_index)))
        groups.append((OP_METADATA_INDEX, b"".join(self._meta_index)))
        summary = bytearray()
        offsets = bytearray()
        for op, blob in groups:
            offsets += pack_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, summary_start + len(summary),
                                                              len(blob)))
            summary += blob
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(bytes(summary)))
        fh.write(bytes(summary) + footer_head + struct.pack("<I", crc) + MAGIC)
