"""Reading a lab log: :func:`iter_log` streams an MCAP file piece by piece with bounded memory;
:func:`read_log` is the concatenation of its pieces (one code path).

Plan: (1) a cheap pass locates every chunk without decompressing it -- from the summary's chunk
indexes when the file has a valid summary, else by hopping from record header to record header
(:mod:`graph.io.container`); (2) chunks are decoded (:mod:`graph.io.cdr`) in order of their
start time; after chunk k every buffered message with log time < start time of chunk k+1 is
final (no later chunk can hold an earlier one), so messages out of order across overlapping
chunks are merged exactly, ties broken by file position.

Time: MCAP ``log_time = publish_time = header.stamp`` [int64 ns]; in memory float64 seconds from
the first IMU sample. See docs/conventions.md "Log files".
"""
from __future__ import annotations

import os
import struct
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from northfinder.factors.imu_log import ImuLog, concat_logs
from northfinder.graph.io.cdr import IMU_TYPES, JOINT_STATE_TYPES, NS_PER_S, ChannelDecoder
from northfinder.graph.io.container import (MAGIC, ChunkRef, LogScan, Piece, load_ref,
                                            plan_sequential, plan_summary)
from northfinder.graph.io.errors import LogReadError, LogWarning
from northfinder.graph.io.metadata import META_LOG, META_SITE, META_TRUTH
from northfinder.graph.io.topics import DEFAULT_ENCODER_TOPIC, DEFAULT_IMU_TOPIC

__all__ = ["iter_log", "read_log", "read_log_scan", "read_metadata", "scan_log"]

#: piece length [s] read_log streams with (memory of the merge stays one piece)
_READ_PIECE_S = 60.0
#: file-order key of pieces whose channel record came after them (released last)
_LATE_KEY = 2 * (1 << 62)
_CORRUPT_ERRORS = (ValueError, struct.error, IndexError, KeyError, UnicodeDecodeError)


def _corrupt(p: Path, e: Exception) -> LogReadError:
    return LogReadError(f"{p.name}: corrupt log ({type(e).__name__}: "
                        f"{str(e).splitlines()[0] if str(e) else ''})")


def resolve_log_path(path: str | os.PathLike[str]) -> Path:
    """The MCAP file behind ``path`` (a rosbag2 folder with one .mcap is accepted)."""
    p = Path(path)
    if p.is_dir():
        inside = sorted(p.glob("*.mcap"))
        if len(inside) != 1:
            raise LogReadError(f"{p} is a directory with {len(inside)} .mcap files; pass one "
                               "MCAP file")
        p = inside[0]
    return p


def _open_log(p: Path) -> tuple[IO[bytes], int]:
    """Open an MCAP file and check its magic; LogReadError for every file-level problem."""
    try:
        fh = open(p, "rb")
    except IsADirectoryError:
        raise LogReadError(f"{p} is a directory, not an MCAP file") from None
    except FileNotFoundError:
        raise LogReadError(f"{p}: no such file") from None
    except OSError as e:
        raise LogReadError(f"cannot read {p}: {e.strerror or e}") from None
    try:
        size = os.fstat(fh.fileno()).st_size
        if size == 0:
            raise LogReadError(f"{p} is empty (0 bytes), not an MCAP log")
        if fh.read(len(MAGIC)) != MAGIC:
            raise LogReadError(f"{p} is not an MCAP file (bad magic bytes)")
    except BaseException:
        fh.close()
        raise
    return fh, size


def _plan(fh: IO[bytes], p: Path,
          size: int) -> tuple[LogScan, list[ChunkRef], dict[int, int] | None]:
    """Schemas, channels, metadata and the chunk list; the summary's message counts per channel
    (None when the file has no valid summary and was planned by hopping over records)."""
    scan = LogScan(path=str(p))
    try:
        planned = plan_summary(fh, size, scan)
        if planned is None:
            scan = LogScan(path=str(p))
            refs, stats = plan_sequential(fh, size, scan), None
        else:
            refs, stats = planned
    except _CORRUPT_ERRORS as e:
        raise _corrupt(p, e) from None
    refs.sort(key=lambda r: (r.t_lo, r.key))
    return scan, refs, stats


def missing_topic(what: str, topic: str, name: str, present: str, same_type: list[str]
                  ) -> LogReadError:
    """The error for a missing ``what`` (imu, encoder) topic of log ``name``, with the topics
    ``present`` and a hint at the first of ``same_type`` (topics of the right type)."""
    hint = f"; try --{what}-topic {same_type[0]}" if same_type else ""
    return LogReadError(f"no {what.upper() if what == 'imu' else what} topic {topic!r} in "
                        f"{name}; topics present: {present or 'none'}{hint}")


def check_type(topic: str, typ: str, types: frozenset[str]) -> None:
    """LogReadError when ``topic``'s message type ``typ`` is none of ``types``."""
    if typ not in types:
        raise LogReadError(f"topic {topic!r} has type {typ!r}, expected {max(types)!r}")


def find_channel(scan: LogScan, topic: str, types: frozenset[str], what: str,
                 required: bool) -> int | None:
    """A channel of ``topic`` (the busiest if several; the reader merges them all), after
    checking that every channel of it has the right type and encoding; LogReadError for a wrong
    type or encoding, and for a missing topic when ``required``."""
    cids = [cid for cid, ch in scan.channels.items() if ch[0] == topic]
    if not cids:
        if not required:
            return None
        raise missing_topic(what, topic, Path(scan.path).name,
                            ", ".join(f"{t.topic} ({t.type}, {t.count} msgs)" for t in scan.topics),
                            [t.topic for t in scan.topics if t.type in types])
    for cid in cids:
        sid = scan.channels[cid][1]
        check_type(topic, scan.schemas.get(sid, ("(no schema)",))[0], types)
        if scan.channels[cid][2] != "cdr":
            raise LogReadError(f"topic {topic!r} has message encoding "
                               f"{scan.channels[cid][2]!r}, expected 'cdr' (ROS 2)")
    if len(cids) > 1:
        cids.sort(key=scan.count, reverse=True)
    return cids[0]


def damage_message(p: Path, scan: LogScan, late: int = 0) -> str:
    """The one warning a damaged file gets: what was wrong and about how much was lost."""
    what = []
    if scan.truncated:
        what.append("the file is truncated")
    if scan.lost_chunks:
        what.append(f"{scan.lost_chunks} chunk(s) could not be read")
    if scan.bad_records:
        what.append(f"{scan.bad_records} malformed record(s) were skipped")
    if late:
        what.append(f"{late} message(s) lay outside their chunk's indexed time span (kept, "
                    "later than their log time)")
    lost_s = scan.lost_ns / NS_PER_S
    if scan.truncated and lost_s == 0:
        # the cut took the summary with it: nothing says how long the log was
        amount = ("everything after the cut is lost (how much is unknown: the file's index "
                  "was cut off too); the log ends at the last complete chunk")
    else:
        amount = (f"about {lost_s:.3g} s of messages lost"
                  + (" (and whatever followed the cut)" if scan.truncated else ""))
    return f"{p.name}: {' and '.join(what)}; {amount}"


class _MergeQueue:
    """Messages of one channel: decoded but not yet final (``pending``) and final (``ready``).

    A message is final once no unread chunk can hold an earlier one; final messages are in
    log-time order, ties by file position.
    """

    def __init__(self, width: int) -> None:
        self.width = width
        self.pending: list[tuple[np.ndarray, ...]] = []
        self.ready_stamp = np.zeros(0, np.int64)
        self.ready_log = np.zeros(0, np.int64)
        self.ready_vals = np.zeros((0, width))
        self.released = -np.inf    #: every message below this log time [ns] has been released
        self.late = 0              #: messages that arrived below it (chunk index times wrong)
        self.zero: bool | None = None  #: stamps all zero: use log times (decided on 1st batch)

    def add(self, log_ns: np.ndarray, stamp: np.ndarray, vals: np.ndarray, key: int) -> None:
        if len(log_ns):
            self.late += int(np.count_nonzero(log_ns < self.released))
            keys = np.full(len(log_ns), key, np.int64)
            self.pending.append((log_ns, keys, np.arange(len(log_ns)), stamp, vals))

    def release(self, horizon: float) -> None:
        """Move every pending message with log time < horizon [ns] to ``ready``, in order."""
        self.released = max(self.released, horizon)
        if not self.pending:
            return
        log_ns, keys, pos, stamp, vals = (np.concatenate([p[i] for p in self.pending])
                                          for i in range(5))
        fin = log_ns < horizon if np.isfinite(horizon) else np.ones(len(log_ns), bool)
        if not fin.any():
            self.pending = [(log_ns, keys, pos, stamp, vals)]
            return
        rest = ~fin
        self.pending = [(log_ns[rest], keys[rest], pos[rest], stamp[rest], vals[rest])] \
            if rest.any() else []
        order = np.lexsort((pos[fin], keys[fin], log_ns[fin]))
        lg, st, va = log_ns[fin][order], stamp[fin][order], vals[fin][order]
        if self.zero is None:
            self.zero = bool(np.all(st == 0))
        if self.zero:
            st = lg
        self.ready_stamp = np.concatenate([self.ready_stamp, st])
        self.ready_log = np.concatenate([self.ready_log, lg])
        self.ready_vals = np.concatenate([self.ready_vals, va])

    def take(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        st, va = self.ready_stamp[:n], self.ready_vals[:n]
        self.ready_stamp, self.ready_vals = self.ready_stamp[n:], self.ready_vals[n:]
        self.ready_log = self.ready_log[n:]
        return st, va


class PieceMaker:
    """Turns merged rows into :class:`ImuLog` pieces (the MCAP reader's and the foreign reader's
    stream state share it): times from ``t0`` [ns], the encoder only when one was seen."""

    t0: int | None
    enc_seen: bool
    interval_mean: bool
    site: dict[str, Any]
    truth: dict[str, Any] | None

    def _make(self, st: np.ndarray, va: np.ndarray, est: np.ndarray, eva: np.ndarray) -> ImuLog:
        """IMU stamps ``st`` (N,) [ns] with ``va`` (N, 6) (gyro [rad/s], accelerometer
        [m/s^2]) and encoder stamps ``est`` (M,) [ns] with ``eva`` (M, 1) [rad]."""
        assert self.t0 is not None
        te = th = None
        if self.enc_seen:
            te = (est - self.t0).astype(np.float64) / NS_PER_S
            th = eva[:, 0].copy()
        return ImuLog(t=(st - self.t0).astype(np.float64) / NS_PER_S,
                      omega_ib_b=np.ascontiguousarray(va[:, :3]),
                      f_ib_b=np.ascontiguousarray(va[:, 3:]), t_encoder=te, theta_encoder=th,
                      interval_mean=self.interval_mean, site=dict(self.site),
                      truth=None if self.truth is None else dict(self.truth), t0_ns=self.t0)


class _LogStream(PieceMaker):
    """The state behind :func:`iter_log`: decoders, merge queues and the piece cutter."""

    def __init__(self, fh: IO[bytes], p: Path, scan: LogScan, refs: list[ChunkRef],
                 stats: dict[int, int], chunk_s: float, imu_topic: str, enc_topic: str | None,
                 instantaneous: bool | None, joint_name: str | None) -> None:
        self.fh, self.p, self.scan, self.refs, self.stats = fh, p, scan, refs, stats
        self.chunk_s, self.imu_topic, self.enc_topic = chunk_s, imu_topic, enc_topic
        self.joint_name = joint_name
        self.imu_q, self.enc_q = _MergeQueue(6), _MergeQueue(1)
        #: every channel of the IMU / encoder topic: a topic split over several channels (e.g.
        #: two recorders, or a recorder restarted) is merged in log-time order
        self.imu_cids: set[int] = set()
        self.enc_cids: set[int] = set()
        self.decoders: dict[int, ChannelDecoder] = {}
        self.orphans: dict[int, list[Piece]] = {}     #: pieces whose channel is not known yet
        self.t0: int | None = None
        self.piece = 0
        self.n_out = 0
        self.enc_seen = False   # any encoder message at all (else t_encoder is None)
        # an encoder that has not passed a piece's end chunk_s of log time [ns] after the IMU
        # did is taken as stalled
        self.stall_ns = int(round(chunk_s * NS_PER_S))
        meta = scan.metadata
        if (p.parent / "metadata.yaml").is_file():     # the .mcap of a rosbag2 folder
            from northfinder.graph.io.foreign import custom_metadata

            meta = custom_metadata(p.parent) | dict(meta)
        log_meta = meta.get(META_LOG, {})
        self.interval_mean = (bool(log_meta.get("interval_mean", True)) if instantaneous is None
                              else not instantaneous)
        s_meta, tr_meta = meta.get(META_SITE, {}), meta.get(META_TRUTH)
        self.site = dict(s_meta) if isinstance(s_meta, dict) else {}
        self.truth = dict(tr_meta) if isinstance(tr_meta, dict) else None

    # -- channels and decoding -----------------------------------------------------------------
    def _pick_channels(self) -> None:
        """Add the channels of the IMU and encoder topics known so far (each checked for its
        type and encoding by :func:`find_channel`)."""
        for topic, types, what, cids in ((self.imu_topic, IMU_TYPES, "imu", self.imu_cids),
                                         (self.enc_topic, JOINT_STATE_TYPES, "encoder",
                                          self.enc_cids)):
            if topic is None:
                continue
            new = {c for c, ch in self.scan.channels.items() if ch[0] == topic} - cids
            if new:
                find_channel(self.scan, topic, types, what, required=False)
                cids.update(new)

    def _decoder(self, cid: int) -> ChannelDecoder:
        if cid not in self.decoders:
            topic, sid, enc, _ = self.scan.channels[cid]
            kind = "imu" if cid in self.imu_cids else "joint"
            self.decoders[cid] = ChannelDecoder(topic, enc, self.scan.schemas[sid], kind,
                                                self.joint_name if kind == "joint" else None)
        return self.decoders[cid]

    def _feed(self, cid: int, piece: Piece, key: int) -> None:
        if cid not in self.imu_cids and cid not in self.enc_cids:
            return
        lg, st, va = self._decoder(cid).decode(piece)
        if cid in self.imu_cids:
            self.imu_q.add(lg, st, va, key)
        else:
            self.enc_q.add(lg, st, va, key)
            self.enc_seen |= len(lg) > 0

    def _load(self, ref: ChunkRef) -> None:
        got = load_ref(self.fh, ref, self.scan)
        self._pick_channels()
        for cid, piece in got.items():
            if cid not in self.scan.channels:
                self.orphans.setdefault(cid, []).append(piece)
            else:
                self._feed(cid, piece, ref.key)

    # -- cutting pieces ------------------------------------------------------------------------
    def _cuts(self, horizon: float, final: bool) -> tuple[int, int] | None:
        """(IMU, encoder) sample counts of the next piece, or None to wait for more data."""
        imu_q, enc_q, chunk_s, t0 = self.imu_q, self.enc_q, self.chunk_s, self.t0
        assert t0 is not None
        while True:
            end = (self.piece + 1) * chunk_s
            t = (imu_q.ready_stamp - t0).astype(np.float64) / NS_PER_S
            over = np.nonzero(t >= end)[0]
            if not len(over):
                return (len(t), len(enc_q.ready_stamp)) if final else None
            cut = int(over[0])
            if cut > 0:
                break
            nxt = max(self.piece + 1, int(t[0] // chunk_s))     # a gap: skip empty pieces
            while nxt > self.piece + 1 and nxt * chunk_s > t[0]:
                nxt -= 1                 # floor division and products may differ
            self.piece = nxt
        te = (enc_q.ready_stamp - t0).astype(np.float64) / NS_PER_S
        eover = np.nonzero(te >= end)[0]
        if len(eover):
            return cut, int(eover[0])
        if final or not self.enc_cids or \
                horizon >= float(imu_q.ready_log[cut]) + self.stall_ns:
            return cut, len(te)
        return None                       # wait for the encoder to pass the piece end

    def _pieces(self, horizon: float, final: bool) -> Iterator[ImuLog]:
        while len(self.imu_q.ready_stamp):
            if self.t0 is None:
                self.t0 = int(self.imu_q.ready_stamp[0])
            cuts = self._cuts(horizon, final)
            if cuts is None:
                return
            st, va = self.imu_q.take(cuts[0])
            est, eva = self.enc_q.take(cuts[1])
            self.n_out += len(st)
            self.piece += 1
            yield self._make(st, va, est, eva)

    # -- the whole file --------------------------------------------------------------------------
    def _finish_late_channels(self) -> None:
        """Decode pieces whose channel record came after them; release everything."""
        self._pick_channels()
        for cid, pieces in self.orphans.items():
            if cid in self.scan.channels:
                for piece in pieces:
                    self._feed(cid, piece, _LATE_KEY)
        self.orphans = {}
        self.imu_q.release(float("inf"))
        self.enc_q.release(float("inf"))

    def _warn(self, message: str) -> None:
        warnings.warn(message, LogWarning, stacklevel=4)

    def run(self, progress: bool = False) -> Iterator[ImuLog]:
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=sum(r.length for r in self.refs), unit="B", unit_scale=True,
                       desc="reading log", leave=False)
        try:
            for k, ref in enumerate(self.refs):
                self._load(ref)
                horizon = float(self.refs[k + 1].t_lo) if k + 1 < len(self.refs) else np.inf
                self.imu_q.release(horizon)
                self.enc_q.release(horizon)
                if bar is not None:
                    bar.update(ref.length)
                yield from self._pieces(horizon, final=False)
            self._finish_late_channels()
            late = self.imu_q.late + self.enc_q.late
            if self.scan.damaged or late:
                self._warn(damage_message(self.p, self.scan, late))
            if self.n_out == 0 and not len(self.imu_q.ready_stamp):
                self._no_messages()
            yield from self._pieces(float("inf"), final=True)
            self._warn_skipped()
        except _CORRUPT_ERRORS as e:
            raise _corrupt(self.p, e) from None
        finally:
            if bar is not None:
                bar.close()
            self.fh.close()

    def _no_messages(self) -> None:
        find_channel(self.scan, self.imu_topic, IMU_TYPES, "imu", required=True)
        decs = [self.decoders[c] for c in sorted(self.imu_cids) if c in self.decoders]
        skipped = sum(d.skipped for d in decs)
        reason = "; ".join(d.reason for d in decs if d.reason)
        raise LogReadError(f"no readable messages on {self.imu_topic!r} in {self.p.name}"
                           + (f" ({skipped} undecodable)" if skipped else "")
                           + (f"; {reason}" if reason else ""))

    def _warn_skipped(self) -> None:
        decs = [self.decoders[c] for c in sorted(self.imu_cids | self.enc_cids)
                if c in self.decoders]
        skipped = sum(d.skipped for d in decs)
        if skipped:
            why = "; ".join(d.reason for d in decs if d.reason)
            self._warn(f"{self.p.name}: skipped {skipped} zero-length or undecodable "
                       "message(s)" + (f" ({why})" if why else ""))


def _open_stream(path: str | os.PathLike[str], chunk_s: float, imu_topic: str,
                 encoder_topic: str, instantaneous: bool | None, use_encoder: bool,
                 joint_name: str | None) -> _LogStream:
    chunk_s = float(chunk_s)
    if not np.isfinite(chunk_s) or chunk_s <= 0:
        raise ValueError(f"chunk_s must be a positive number of seconds, got {chunk_s}")
    p = resolve_log_path(path)
    fh, size = _open_log(p)
    try:
        scan, refs, stats = _plan(fh, p, size)
        enc_topic = encoder_topic if use_encoder and encoder_topic != imu_topic else None
        if stats is not None:                   # the summary lists every channel: check now
            scan.counts = dict(stats)           # message counts for the error text
            find_channel(scan, imu_topic, IMU_TYPES, "imu", required=True)
            if enc_topic is not None:
                find_channel(scan, enc_topic, JOINT_STATE_TYPES, "encoder", required=False)
            scan.counts = {}
    except BaseException:
        fh.close()
        raise
    return _LogStream(fh, p, scan, refs, stats or {}, chunk_s, imu_topic, enc_topic, instantaneous,
                      joint_name)


def iter_log(path: str | os.PathLike[str], chunk_s: float = 60.0,
             imu_topic: str = DEFAULT_IMU_TOPIC, encoder_topic: str = DEFAULT_ENCODER_TOPIC,
             instantaneous: bool | None = None, use_encoder: bool = True,
             joint_name: str | None = None, *, progress: bool = False) -> Iterator[ImuLog]:
    """Read an MCAP log piece by piece with bounded memory.

    Piece ``i`` holds the IMU samples with ``i*chunk_s <= t < (i+1)*chunk_s`` and the encoder
    samples of that span, ``t`` [s] from the first IMU sample of the whole file (the same
    ``t0_ns`` on every piece; :func:`read_log` is their concatenation). Memory: a few MCAP
    chunks plus one piece, whatever the file length (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file (never modified), or a rosbag2 folder holding one.
    chunk_s : float
        Piece length [s], > 0.
    imu_topic : str
        ``sensor_msgs/msg/Imu`` topic.
    encoder_topic : str
        ``sensor_msgs/msg/JointState`` topic; absent is fine (no encoder).
    instantaneous : bool, optional
        Override the sample convention; default: the ``northfinder.log`` metadata, or
        interval means (conventions) when the file has none.
    use_encoder : bool
        Set False to ignore the encoder.
    joint_name : str, optional
        Joint of a multi-joint JointState to use (default ``"table"``, else the first).
    progress : bool
        Show a progress bar.

    Yields
    ------
    ImuLog
        One piece; ``site``, ``truth`` from metadata. Spans without IMU samples yield nothing
        (their encoder samples, if any, go to the next piece).

    Raises
    ------
    LogReadError
        Not an MCAP file, empty, missing, no IMU topic, wrong schema, no messages. File-level
        errors (and, with a summary, topic errors) are raised by the call itself, the rest on
        first use.
    ValueError
        ``chunk_s`` not a positive finite number.

    Warns
    -----
    LogWarning
        Truncation / lost chunks / malformed records (once), skipped messages (once).

    Notes
    -----
    Pieces are cut at the first sample (in log-time order) whose stamp reaches the piece's end;
    the "all stamps are zero, use log times" fallback is decided on the first batch. An encoder
    that stops does not hold pieces back: after one more ``chunk_s`` of log time the piece is
    emitted and later encoder samples go to the next piece.
    """
    from northfinder.graph.io.foreign import is_foreign_log, iter_foreign_log
    if is_foreign_log(path):
        return iter_foreign_log(path, chunk_s, imu_topic, encoder_topic, instantaneous,
                                use_encoder, joint_name=joint_name)
    stream = _open_stream(path, chunk_s, imu_topic, encoder_topic, instantaneous, use_encoder,
                          joint_name)
    return stream.run(progress)


def read_log_scan(path: str | os.PathLike[str], imu_topic: str = DEFAULT_IMU_TOPIC,
                  encoder_topic: str = DEFAULT_ENCODER_TOPIC, instantaneous: bool | None = None,
                  use_encoder: bool = True, progress: bool = False, *,
                  joint_name: str | None = None) -> tuple[ImuLog, LogScan]:
    """:func:`read_log` and the :class:`LogScan` of the same pass (topics with their message
    counts, profile, damage): what ``northfinder info`` shows. Foreign logs (ROS 1 bags,
    rosbag2 folders, ``.mcap.zstd``) go to :func:`graph.io.foreign.read_foreign_log_scan`."""
    from northfinder.graph.io.foreign import is_foreign_log, read_foreign_log_scan
    if is_foreign_log(path):
        return read_foreign_log_scan(path, imu_topic, encoder_topic, instantaneous, use_encoder,
                                     joint_name=joint_name)
    stream = _open_stream(path, _READ_PIECE_S, imu_topic, encoder_topic, instantaneous,
                          use_encoder, joint_name)
    pieces = list(stream.run(progress))
    return concat_logs(pieces), stream.scan


def read_log(path: str | os.PathLike[str], imu_topic: str = DEFAULT_IMU_TOPIC,
             encoder_topic: str = DEFAULT_ENCODER_TOPIC, instantaneous: bool | None = None,
             use_encoder: bool = True, progress: bool = False, *,
             joint_name: str | None = None) -> ImuLog:
    """Read a whole IMU (+ encoder) log from a ROS 2 MCAP file: the concatenation of
    :func:`iter_log`'s pieces.

    Parameters, errors and warnings are those of :func:`iter_log`; ``t_encoder`` is None when
    there is no encoder message.
    """
    from northfinder.graph.io.foreign import is_foreign_log, read_foreign_log
    if is_foreign_log(path):
        return read_foreign_log(path, imu_topic, encoder_topic, instantaneous, use_encoder,
                                joint_name=joint_name)
    return read_log_scan(path, imu_topic, encoder_topic, instantaneous, use_encoder, progress,
                         joint_name=joint_name)[0]


def scan_log(path: str | os.PathLike[str], *, decode_chunks: bool = True,
             progress: bool = False) -> LogScan:
    """What an MCAP file holds, without decoding any message: schemas, channels, metadata,
    message counts per channel (``decode_chunks=False``: chunks are not read, counts stay 0
    unless the summary has them) and damage (one :class:`LogWarning`).

    Raises
    ------
    LogReadError
        Missing, empty or not an MCAP file; a corrupt summary.
    """
    p = resolve_log_path(path)
    fh, size = _open_log(p)
    try:
        scan, refs, stats = _plan(fh, p, size)
        if not decode_chunks:
            scan.counts = dict(stats or {})
            return scan
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=sum(r.length for r in refs), unit="B", unit_scale=True,
                       desc="scanning log", leave=False)
        for ref in refs:
            load_ref(fh, ref, scan)
            if bar is not None:
                bar.update(ref.length)
        if bar is not None:
            bar.close()
    except _CORRUPT_ERRORS as e:
        raise _corrupt(p, e) from None
    finally:
        fh.close()
    if scan.damaged:
        warnings.warn(damage_message(p, scan), LogWarning, stacklevel=2)
    return scan


def read_metadata(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """All MCAP metadata records of a file, ``{name: {key: decoded JSON value}}``.

    Chunks are not decompressed, so this is fast; ``result.get("northfinder.site", {})`` is the
    site description.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogWarning)
        return scan_log(path, decode_chunks=False).metadata
