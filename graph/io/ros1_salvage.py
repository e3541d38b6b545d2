"""Read a ROS 1 bag whose index is damaged or missing, record by record from the start.

A ROS 1 bag (format 2.0) is ``#ROSBAG V2.0\\n`` and then records ``<u32 header_len><header>
<u32 data_len><data>``, the header a list of ``<u32 len>name=value`` fields with ``op`` the
record type. Messages (op 2) and their connections (op 7) sit inside chunk records (op 5, data
``none`` / ``bz2`` / ``lz4``-compressed); the index (op 4 per chunk, then the connections and
chunk infos at ``index_pos``) follows them. A recording that was cut or never closed lacks the
tail, and ``rosbags`` refuses it whole ("Bag index looks damaged"); this reader walks the
records in file order instead and keeps every message of every complete chunk, the way our
MCAP reader keeps what a damaged file still holds. :class:`SalvagedBag` offers the part of the
``rosbags`` ``AnyReader`` interface that :mod:`graph.io.foreign` uses.
"""
from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["SalvagedBag", "salvage_ros1"]

MAGIC = b"#ROSBAG V2.0\n"
OP_MSGDATA, OP_CHUNK, OP_CONNECTION = 2, 5, 7
#: largest record header or data a bag can hold here [bytes] (a larger one is damage)
MAX_RECORD_BYTES = 1 << 30


class _Cut(Exception):
    """The file ends or is damaged at this point."""


@dataclass
class Connection:
    """A bag connection: what ``rosbags`` gives as ``reader.connections`` items."""

    id: int
    topic: str
    msgtype: str
    msgcount: int = 0


@dataclass
class SalvagedBag:
    """The readable part of one or more ROS 1 bags (see the module docstring).

    Attributes
    ----------
    connections : list of Connection
        Every connection seen, with the number of messages read on it.
    records : list of (Connection, int, bytes)
        ``(connection, log time [ns], serialised message)`` in file order.
    read_bytes, size_bytes : int
        How far the readable part reaches, and the files' total size [bytes].
    """

    connections: list[Connection] = field(default_factory=list)
    records: list[tuple[Connection, int, bytes]] = field(default_factory=list)
    read_bytes: int = 0
    size_bytes: int = 0
    is2: bool = False

    def messages(self, connections: list[Any] | None = None
                 ) -> Iterator[tuple[Connection, int, bytes]]:
        """``(connection, log time [ns], data)`` of the given connections, in file order."""
        ids = None if connections is None else {id(c) for c in connections}
        for rec in self.records:
            if ids is None or id(rec[0]) in ids:
                yield rec

    def deserialize(self, data: bytes, msgtype: str) -> Any:
        """The message object (``rosbags``' ROS 1 Noetic type store)."""
        from rosbags.typesys import Stores, get_typestore

        return get_typestore(Stores.ROS1_NOETIC).deserialize_ros1(data, msgtype)

    def close(self) -> None:
        """Nothing is held open."""


def _u32(buf: bytes, pos: int) -> int:
    if pos + 4 > len(buf):
        raise _Cut
    return int(struct.unpack_from("<I", buf, pos)[0])


def _record(buf: bytes, pos: int, partial: bool = False) -> tuple[dict[str, bytes], bytes, int]:
    """(header fields, data, next position) of the record at ``pos``; with ``partial`` a record
    whose data the file cuts short returns the data there is."""
    hlen = _u32(buf, pos)
    if hlen > MAX_RECORD_BYTES or pos + 4 + hlen > len(buf):
        raise _Cut
    head: dict[str, bytes] = {}
    p, end = pos + 4, pos + 4 + hlen
    while p < end:
        n = _u32(buf, p)
        if p + 4 + n > end:
            raise _Cut
        name, sep, value = buf[p + 4:p + 4 + n].partition(b"=")
        if not sep:
            raise _Cut
        head[name.decode("latin-1")] = value
        p += 4 + n
    dlen = _u32(buf, end)
    if dlen > MAX_RECORD_BYTES or (end + 4 + dlen > len(buf) and not partial):
        raise _Cut
    return head, buf[end + 4:end + 4 + dlen], end + 4 + dlen


def _fields(data: bytes) -> dict[str, bytes]:
    """A connection record's data: ``name=value`` fields like a header."""
    out: dict[str, bytes] = {}
    p = 0
    while p < len(data):
        n = _u32(data, p)
        name, _, value = data[p + 4:p + 4 + n].partition(b"=")
        out[name.decode("latin-1")] = value
        p += 4 + n
    return out


def _inflate(head: dict[str, bytes], data: bytes) -> bytes:
    kind = head.get("compression", b"none").decode("latin-1")
    try:
        if kind == "none":
            return data
        if kind == "bz2":
            return bz2.decompress(data)
        if kind == "lz4":
            import lz4.frame  # type: ignore[import-untyped]  # a dependency of rosbags

            return bytes(lz4.frame.decompress(data))
    except (OSError, ValueError, RuntimeError, EOFError):
        raise _Cut from None
    raise _Cut


def _normalise(msgtype: str) -> str:
    """``sensor_msgs/Imu`` -> ``sensor_msgs/msg/Imu`` (as rosbags names ROS 1 types)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def _walk(buf: bytes, conns: dict[int, Connection], bag: SalvagedBag, base: int) -> None:
    """Add the records of ``buf`` (a chunk's content or the file after its magic)."""
    pos = 0
    while pos < len(buf):
        head, data, nxt = _record(buf, pos, partial=bool(base))
        op = head.get("op", b"\0")[0]
        if nxt > len(buf) and op != OP_CHUNK:
            raise _Cut                              # only a chunk is read when cut short
        if op == OP_CHUNK:
            cut_short = nxt > len(buf)
            if cut_short and head.get("compression", b"none") != b"none":
                raise _Cut                          # a compressed stream cut short is lost
            inner = _inflate(head, data)
            found = SalvagedBag()
            try:
                _walk(inner, conns, found, 0)
            except _Cut:
                if not cut_short:
                    raise
            bag.records.extend(found.records)       # an uncompressed chunk: its whole records
            if cut_short:
                bag.read_bytes = len(buf) + base
                raise _Cut
        elif op == OP_CONNECTION:
            cid = _u32(head.get("conn", b""), 0)
            if cid not in conns:
                f = _fields(data)
                topic = head.get("topic", f.get("topic", b"")).decode("utf-8", "replace")
                conns[cid] = Connection(cid, "/" + topic.lstrip("/"),
                                        _normalise(f.get("type", b"").decode("latin-1")))
        elif op == OP_MSGDATA:
            cid = _u32(head.get("conn", b""), 0)
            t = head.get("time", b"")
            if cid in conns and len(t) == 8:
                sec, nsec = struct.unpack("<II", t)
                bag.records.append((conns[cid], sec * 1_000_000_000 + nsec, data))
        pos = nxt
        if base:
            bag.read_bytes = base + pos


def salvage_ros1(paths: list[Path]) -> SalvagedBag:
    """Every message of every complete chunk of the ROS 1 bags ``paths`` (file order).

    Raises
    ------
    ValueError
        A file that is not a ROS 1 bag (no ``#ROSBAG V2.0`` magic).
    """
    bag = SalvagedBag()
    conns: dict[int, Connection] = {}
    done = 0
    for path in paths:
        buf = Path(path).read_bytes()
        bag.size_bytes += len(buf)
        if not buf.startswith(MAGIC):
            raise ValueError(f"{Path(path).name} is not a ROS 1 bag (no '#ROSBAG V2.0' header)")
        conns.clear()          # connection ids are per file
        bag.read_bytes = done + len(MAGIC)
        try:
            _walk(buf[len(MAGIC):], conns, bag, done + len(MAGIC))
        except _Cut:
            pass
        bag.connections.extend(c for c in conns.values() if c not in bag.connections)
        done += len(buf)
    for c in bag.connections:
        c.msgcount = 0
    for c, _, _ in bag.records:
        c.msgcount += 1
    return bag
