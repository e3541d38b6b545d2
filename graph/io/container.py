"""The MCAP record layer: opcodes, record framing, chunk decompression, summary and chunk-index
parsing, and the sequential record walk for damaged or unindexed files.

Small records (header, schema, channel, metadata, chunk index, metadata index, statistics) are
parsed with the ``mcap`` library's own ``mcap.records`` classes over a bounds-checked stream.
Message records and message indexes -- one per message, millions per hour -- are located with
numpy over whole chunks instead (``mcap``'s per-message objects are too slow for that).
Nothing here decodes a message payload: :mod:`graph.io.cdr` does.

A file is read as a list of :class:`ChunkRef` (a *plan*, made from the summary or by hopping over
record headers), each loaded on its own by :func:`load_ref` into per-channel :class:`Piece` s.
"""
from __future__ import annotations

import contextlib
import io
import struct
import zlib
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, Header, Metadata, MetadataIndex, Schema,
                          Statistics)

from northfinder.graph.io.metadata import decode_meta

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER = int(Opcode.HEADER), int(Opcode.FOOTER)
OP_SCHEMA, OP_CHANNEL = int(Opcode.SCHEMA), int(Opcode.CHANNEL)
OP_MESSAGE, OP_CHUNK = int(Opcode.MESSAGE), int(Opcode.CHUNK)
OP_MESSAGE_INDEX, OP_CHUNK_INDEX = int(Opcode.MESSAGE_INDEX), int(Opcode.CHUNK_INDEX)
OP_STATISTICS, OP_METADATA = int(Opcode.STATISTICS), int(Opcode.METADATA)
OP_METADATA_INDEX, OP_SUMMARY_OFFSET = int(Opcode.METADATA_INDEX), int(Opcode.SUMMARY_OFFSET)
OP_DATA_END = int(Opcode.DATA_END)

#: chunk target, uncompressed [bytes]: ~15 s of 200 Hz IMU + encoder per chunk; also the size
#: of the blocks top-level (unchunked) messages are read in
CHUNK_BYTES = 1 << 20
#: the largest chunk the reader will inflate [bytes]; guards against corrupt size fields
MAX_CHUNK_BYTES = 1 << 30
#: a message record's fixed prefix: opcode u8, length u64, channel u16, sequence u32, 2 x time u64
MSG_PREFIX = 31
#: the smallest message record body: channel, sequence, log and publish time
MSG_MIN_BODY = 22
_FOOTER_LEN = 1 + 8 + 20


# ---- framing (writing) ---------------------------------------------------------------------

def pack_str(text: str) -> bytes:
    """MCAP string: u32 byte length + UTF-8."""
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def pack_bytes(data: bytes) -> bytes:
    """MCAP byte array: u32 length + bytes."""
    return struct.pack("<I", len(data)) + data


def pack_map(d: dict[str, str]) -> bytes:
    """MCAP ``Map<string, string>``, keys sorted."""
    body = b"".join(pack_str(k) + pack_str(v) for k, v in sorted(d.items()))
    return struct.pack("<I", len(body)) + body


def pack_record(op: int, body: bytes) -> bytes:
    """One record: opcode u8, body length u64, body."""
    return struct.pack("<BQ", op, len(body)) + body


# ---- bounds-checked parsing ----------------------------------------------------------------

class Corrupt(Exception):
    """A record body does not parse (internal to the reader: counted, never shown as is)."""


class _StrictStream(ReadDataStream):
    """``mcap``'s record stream, but a field cut short is an error, not a short read."""

    def read(self, length: int) -> bytes:
        data = super().read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


def parse_record(cls: Any, body: bytes | memoryview) -> Any:
    """Parse one record body with ``mcap.records.<cls>.read``; :class:`Corrupt` if it does not."""
    stream = _StrictStream(io.BytesIO(body))
    try:
        rec = cls.read(stream)
    except (EndOfFile, struct.error, UnicodeDecodeError, ValueError):
        raise Corrupt(f"malformed {cls.__name__} record") from None
    if stream.count > len(body):     # pragma: no cover - the strict stream cannot overrun
        raise Corrupt(f"{cls.__name__} record runs past its length")
    return rec


def unpack_at(fmt: str, buf: bytes | memoryview, pos: int, end: int) -> tuple[Any, ...]:
    """``struct.unpack_from`` that refuses to read past ``end``."""
    if pos + struct.calcsize(fmt) > end:
        raise Corrupt("field runs past the end of its record")
    return struct.unpack_from(fmt, buf, pos)


# ---- what a file holds ---------------------------------------------------------------------

@dataclass
class TopicInfo:
    """One channel of a log: topic, message type and number of readable messages."""

    topic: str
    type: str
    count: int
    channel_id: int
    encoding: str = "cdr"


@dataclass
class LogScan:
    """What an MCAP file holds -- schemas, channels, metadata, message counts -- and the damage
    met while reading it."""

    path: str
    profile: str = ""
    #: schema id -> (name, encoding, data)
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    #: channel id -> (topic, schema id, message encoding, metadata)
    channels: dict[int, tuple[str, int, str, dict[str, str]]] = field(default_factory=dict)
    metadata: dict[str, dict[str, Any]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    lost_chunks: int = 0
    lost_ns: int = 0
    truncated: bool = False
    bad_records: int = 0

    def count(self, channel_id: int) -> int:
        """Readable message records on a channel."""
        return int(self.counts.get(channel_id, 0))

    @property
    def damaged(self) -> bool:
        """Whether anything was lost or skipped at the record level."""
        return bool(self.lost_chunks or self.truncated or self.bad_records)

    @property
    def topics(self) -> list[TopicInfo]:
        """Channels in id order with their types and message counts."""
        out = []
        for cid, (topic, sid, enc, _meta) in sorted(self.channels.items()):
            typ = self.schemas.get(sid, ("", "", b""))[0] or "(no schema)"
            out.append(TopicInfo(topic, typ, self.count(cid), cid, enc))
        return out

    def parse_small(self, op: int, body: bytes | memoryview) -> None:
        """Take a header, schema, channel or metadata record into the scan; other opcodes
        (attachments, indexes, statistics) are ignored. A malformed record is counted."""
        try:
            if op == OP_HEADER:
                self.profile = parse_record(Header, body).profile
            elif op == OP_SCHEMA:
                s = parse_record(Schema, body)
                if s.id != 0:
                    self.schemas[s.id] = (s.name, s.encoding, s.data)
            elif op == OP_CHANNEL:
                c = parse_record(Channel, body)
                self.channels[c.id] = (c.topic, c.schema_id, c.message_encoding, c.metadata)
            elif op == OP_METADATA:
                m = parse_record(Metadata, body)
                self.metadata[m.name] = decode_meta(m.metadata)
        except Corrupt:
            self.bad_records += 1


@dataclass
class Piece:
    """Message records of one channel inside one buffer (a chunk or a block of the file)."""

    buf: bytes
    rec_off: np.ndarray   #: int64 offsets of message records in buf
    rec_len: np.ndarray   #: int64 record body lengths (opcode and length field excluded)


def rows(buf: bytes, starts: np.ndarray, dt: np.dtype) -> np.ndarray:
    """Elements of dtype ``dt`` at byte offsets ``starts`` of ``buf``, shape (K,).

    A zero-copy strided view when the offsets are evenly spaced (as the records of one
    channel in a northfinder chunk are), else a gathered copy. The caller guarantees that
    every ``starts[k] + dt.itemsize <= len(buf)``.
    """
    k = len(starts)
    size = dt.itemsize
    if k == 0:
        return np.zeros(0, dt)
    if k == 1:
        return np.ndarray((1,), dt, buffer=buf, offset=int(starts[0]))
    d = np.diff(starts)
    step = int(d[0])
    if step >= size and np.all(d == step):
        return np.ndarray((k,), dt, buffer=buf, offset=int(starts[0]), strides=(step,))
    u8 = np.frombuffer(buf, np.uint8)
    return u8[starts[:, None] + np.arange(size)].view(dt).reshape(k)


def log_times(piece: Piece) -> np.ndarray:
    """MCAP ``log_time`` [ns] of a piece's message records, int64, shape (K,)."""
    return rows(piece.buf, piece.rec_off + 15, np.dtype("<u8")).astype(np.int64)


# ---- chunks --------------------------------------------------------------------------------

def decompress(comp: bytes | memoryview, compression: str, size: int, partial: bool) -> bytes:
    """Inflate a chunk's records; ``partial``: a chunk cut short, keep what inflates."""
    if compression == "":
        return bytes(comp)
    if compression == "zstd":
        import zstandard
        if partial:
            return zstandard.ZstdDecompressor().decompressobj().decompress(bytes(comp))
        return zstandard.ZstdDecompressor().decompress(bytes(comp), max_output_size=size)
    if compression == "lz4":
        import lz4.frame
        if partial:
            return lz4.frame.LZ4FrameDecompressor().decompress(bytes(comp))
        return lz4.frame.decompress(bytes(comp))
    raise Corrupt(f"unsupported chunk compression {compression!r}")


@dataclass
class ChunkData:
    """One decompressed, checked chunk."""

    buf: bytes
    partial: bool
    t_lo: int | None           #: message_start_time [ns]; None when the span is inconsistent
    t_hi: int | None
    index: dict[int, np.ndarray] = field(default_factory=dict)  #: channel -> (K, 2) u8 entries


def read_chunk(data: bytes, body: int, end: int, scan: LogScan,
               partial: bool) -> ChunkData | None:
    """Decompress and check the chunk whose body is ``data[body:end]``; None when nothing of it
    can be used (the loss is added to ``scan.lost_ns``)."""
    try:
        t_lo, t_hi, size, crc = unpack_at("<QQQI", data, body, end)
        (clen_s,) = unpack_at("<I", data, body + 28, end)
        if body + 32 + clen_s > end:
            raise Corrupt("compression name runs past the chunk")
        compression = bytes(data[body + 32:body + 32 + clen_s]).decode()
        p = body + 32 + clen_s
        (clen,) = unpack_at("<Q", data, p, end)
        p += 8
    except (Corrupt, UnicodeDecodeError):
        return None
    span = (t_lo, t_hi) if t_hi >= t_lo else None
    lost = span[1] - span[0] if span else 0
    avail = min(clen, end - p)
    if size > MAX_CHUNK_BYTES or (not partial and avail != clen):
        scan.lost_ns += lost
        return None
    try:
        raw = decompress(memoryview(data)[p:p + avail], compression, size, partial)
    except Exception:  # noqa: BLE001 - any decompressor failure means a lost chunk
        scan.lost_ns += lost
        return None
    if not partial and (len(raw) != size or (crc and zlib.crc32(raw) != crc)):
        scan.lost_ns += lost
        return None
    return ChunkData(raw if not partial else raw[:size], partial,
                     span[0] if span else None, span[1] if span else None)


def walk(buf: bytes, scan: LogScan, parse_others: bool = True) -> dict[int, Piece]:
    """Walk the records of a buffer one by one: message records per channel; other records
    (schemas, channels inside chunks) go to ``scan.parse_small``."""
    msgs: dict[int, list[tuple[int, int]]] = {}
    p, n = 0, len(buf)
    unpack = struct.unpack_from
    while p + 9 <= n:
        op, ln = unpack("<BQ", buf, p)
        if p + 9 + ln > n:
            break
        if op == OP_MESSAGE:
            if ln >= MSG_MIN_BODY:
                (cid,) = unpack("<H", buf, p + 9)
                msgs.setdefault(cid, []).append((p, ln))
            else:
                scan.bad_records += 1
        elif parse_others:
            scan.parse_small(op, memoryview(buf)[p + 9:p + 9 + ln])
        p += 9 + ln
    return {cid: Piece(buf, np.array([o for o, _ in v], np.int64),
                       np.array([ln for _, ln in v], np.int64)) for cid, v in msgs.items()}


def index_pieces(buf: bytes, index: dict[int, np.ndarray]) -> dict[int, Piece] | None:
    """Message records per channel from a chunk's message indexes (vectorised); None unless the
    indexed records tile the whole chunk exactly (else the chunk must be walked)."""
    u8 = np.frombuffer(buf, np.uint8)
    n = len(buf)
    out: dict[int, Piece] = {}
    for cid, ent in index.items():
        if len(ent) == 0:
            continue
        off = ent[:, 1]
        if off.max() > n - MSG_PREFIX:
            return None
        off = off.astype(np.int64)
        if np.any(u8[off] != OP_MESSAGE):
            return None
        ln = rows(buf, off + 1, np.dtype("<u8"))
        if np.any(ln < MSG_MIN_BODY) or np.any(ln > n):
            return None
        if np.any(rows(buf, off + 9, np.dtype("<u2")) != cid):
            return None
        out[cid] = Piece(buf, off, ln.astype(np.int64))
    if not out:
        return None
    # the message records must follow each other exactly from byte 0 to the end of the chunk
    allo = np.concatenate([pc.rec_off for pc in out.values()])
    alle = np.concatenate([pc.rec_off + 9 + pc.rec_len for pc in out.values()])
    order = np.argsort(allo, kind="stable")
    allo, alle = allo[order], alle[order]
    if allo[0] != 0 or alle[-1] != n or np.any(allo[1:] != alle[:-1]):
        return None   # other records (schemas, channels) or a bad index: walk the chunk
    return out


def parse_message_indexes(ib: bytes) -> dict[int, np.ndarray]:
    """The message index records following a chunk: channel -> (K, 2) ``(log_time, offset)``."""
    out: dict[int, np.ndarray] = {}
    p = 0
    while p + 9 <= len(ib):
        op, ln = struct.unpack_from("<BQ", ib, p)
        if op != OP_MESSAGE_INDEX or p + 9 + ln > len(ib):
            raise Corrupt("bad message index")
        end = p + 9 + ln
        cid, nb = unpack_at("<HI", ib, p + 9, end)
        if nb % 16 or p + 15 + nb > end:
            raise Corrupt("bad message index")
        out[cid] = np.frombuffer(ib, "<u8", nb // 8, p + 15).reshape(-1, 2)
        p = end
    return out


# ---- plans ---------------------------------------------------------------------------------

@dataclass
class ChunkRef:
    """Where one chunk (or a block of top-level message records) lies in the file."""

    t_lo: int             #: message_start_time [ns] (sort key of the merge)
    t_hi: int             #: message_end_time [ns]
    offset: int           #: file offset of the record's opcode (or of the block's first record)
    length: int           #: bytes from ``offset`` (whole record, or up to EOF when cut short)
    idx_offset: int = 0   #: message index records after the chunk: file offset ...
    idx_length: int = 0   #: ... and total length (0: none)
    partial: bool = False  #: the chunk record is cut short by the end of the file
    top: bool = False     #: a block of top-level message records, not a chunk
    key: int = 0          #: file-order key for ties (top-level records after every chunk)


def _read_summary(fh: IO[bytes], size: int) -> tuple[bytes, int] | None:
    """The summary section and its start offset, if the footer and its CRC are valid."""
    if size < 2 * len(MAGIC) + _FOOTER_LEN:
        return None
    foot_pos = size - len(MAGIC) - _FOOTER_LEN
    fh.seek(foot_pos)
    tail = fh.read(_FOOTER_LEN + len(MAGIC))
    if tail[-len(MAGIC):] != MAGIC or tail[0] != OP_FOOTER:
        return None
    _op, ln, s_start, _so_start, crc = struct.unpack_from("<BQQQI", tail, 0)
    if ln != 20 or s_start < len(MAGIC) or s_start >= foot_pos:
        return None
    fh.seek(s_start)
    summ = fh.read(foot_pos - s_start)
    if crc and zlib.crc32(tail[:25], zlib.crc32(summ)) != crc:
        return None
    return summ, s_start


def plan_summary(fh: IO[bytes], size: int,
                 scan: LogScan) -> tuple[list[ChunkRef], dict[int, int]] | None:
    """Chunk list, schemas, channels, metadata and channel message counts from the summary;
    None when the file has no (valid) summary or the summary lists no chunk."""
    got = _read_summary(fh, size)
    if got is None:
        return None
    summ, s_start = got
    refs: list[ChunkRef] = []
    meta_idx: list[MetadataIndex] = []
    counts: dict[int, int] = {}
    p, n = 0, len(summ)
    try:
        while p < n:
            op, rl = unpack_at("<BQ", summ, p, n)
            if rl > n - p - 9:
                return None
            body = memoryview(summ)[p + 9:p + 9 + rl]
            if op == OP_CHUNK_INDEX:
                ci = parse_record(ChunkIndex, body)
                c_off, c_len, i_len = ci.chunk_start_offset, ci.chunk_length, \
                    ci.message_index_length
                if c_off < len(MAGIC) or c_off + c_len + i_len > s_start or c_len < 9:
                    return None
                refs.append(ChunkRef(ci.message_start_time, ci.message_end_time, c_off, c_len,
                                     c_off + c_len, i_len, key=c_off))
            elif op == OP_METADATA_INDEX:
                meta_idx.append(parse_record(MetadataIndex, body))
            elif op == OP_STATISTICS:
                counts.update(parse_record(Statistics, body).channel_message_counts)
            elif op in (OP_SCHEMA, OP_CHANNEL):
                bad = scan.bad_records
                scan.parse_small(op, body)
                if scan.bad_records != bad:
                    return None
            p += 9 + rl
    except Corrupt:
        return None
    if not refs:
        return None
    _read_indexed_metadata(fh, size, meta_idx, scan)
    fh.seek(0)
    head = fh.read(min(size, 1 << 16))
    q = len(MAGIC)
    if q + 9 <= len(head):                               # the header record's profile
        op, hl = struct.unpack_from("<BQ", head, q)
        if op == OP_HEADER and q + 9 + hl <= len(head):
            with contextlib.suppress(Corrupt):
                scan.profile = parse_record(Header, memoryview(head)[q + 9:q + 9 + hl]).profile
    return refs, counts


def _read_indexed_metadata(fh: IO[bytes], size: int, meta_idx: list[MetadataIndex],
                           scan: LogScan) -> None:
    for mi in meta_idx:
        if mi.offset + mi.length > size or mi.length < 9:
            scan.bad_records += 1
            continue
        fh.seek(mi.offset)
        rec = fh.read(mi.length)
        if rec[0] != OP_METADATA:
            scan.bad_records += 1
            continue
        scan.parse_small(OP_METADATA, memoryview(rec)[9:])


def plan_sequential(fh: IO[bytes], size: int, scan: LogScan) -> list[ChunkRef]:
    """Chunk list by hopping over record headers (chunks are not decompressed); schemas,
    channels and metadata outside chunks are parsed; top-level messages are grouped into
    blocks of at most ``CHUNK_BYTES``."""
    refs: list[ChunkRef] = []
    block: ChunkRef | None = None
    last_chunk: ChunkRef | None = None
    p = len(MAGIC)
    while p < size:
        if p + 9 > size:
            scan.truncated = True
            break
        fh.seek(p)
        op, ln = struct.unpack("<BQ", fh.read(9))
        body = p + 9
        cut = ln > size - body
        if op != OP_MESSAGE and block is not None:
            refs.append(block)
            block = None
        if op == OP_MESSAGE_INDEX and not cut and last_chunk is not None \
                and last_chunk.idx_offset + last_chunk.idx_length == p:
            last_chunk.idx_length += 9 + ln
        elif op != OP_MESSAGE_INDEX:
            last_chunk = None
        if op == OP_CHUNK:
            hb = fh.read(min(ln, 16, size - body))
            t_lo, t_hi = struct.unpack("<QQ", hb) if len(hb) == 16 else \
                (refs[-1].t_hi,) * 2 if refs else (0, 0)
            last_chunk = ChunkRef(t_lo, t_hi, p, (size - p) if cut else 9 + ln, body + ln, 0,
                                  partial=cut, key=p)
            refs.append(last_chunk)
        elif cut:
            pass
        elif op == OP_MESSAGE:
            block = _add_to_block(fh, p, ln, size, block, refs, scan)
        elif op == OP_FOOTER:
            break
        elif op in (OP_HEADER, OP_SCHEMA, OP_CHANNEL, OP_METADATA):
            scan.parse_small(op, fh.read(ln))
        if cut:
            scan.truncated = True
            break
        p = body + ln
    if block is not None:
        refs.append(block)
    return refs


def _add_to_block(fh: IO[bytes], p: int, ln: int, size: int, block: ChunkRef | None,
                  refs: list[ChunkRef], scan: LogScan) -> ChunkRef | None:
    """Add the top-level message record at ``p`` to the current block (or start a new one)."""
    if ln < MSG_MIN_BODY:
        scan.bad_records += 1
        return block
    (lt,) = struct.unpack_from("<Q", fh.read(MSG_MIN_BODY), 14)
    if block is None or p + 9 + ln - block.offset > CHUNK_BYTES:
        if block is not None:
            refs.append(block)
        block = ChunkRef(lt, lt, p, 0, top=True, key=size + p)
    block.t_lo, block.t_hi = min(block.t_lo, lt), max(block.t_hi, lt)
    block.length = p + 9 + ln - block.offset
    return block


def load_ref(fh: IO[bytes], ref: ChunkRef, scan: LogScan) -> dict[int, Piece]:
    """Read one planned chunk (or block): its message records per channel, counted into
    ``scan.counts``; damage is counted into ``scan``."""
    fh.seek(ref.offset)
    rec = fh.read(ref.length)
    if ref.top:
        got = walk(rec, scan)
    else:
        got = _load_chunk(fh, ref, rec, scan)
    for cid, piece in got.items():
        scan.counts[cid] = scan.counts.get(cid, 0) + len(piece.rec_off)
    return got


def _load_chunk(fh: IO[bytes], ref: ChunkRef, rec: bytes, scan: LogScan) -> dict[int, Piece]:
    ch = read_chunk(rec, 9, len(rec), scan, partial=ref.partial)
    if ch is None:
        scan.lost_chunks += 1
        return {}
    if ref.idx_length and not ref.partial:
        fh.seek(ref.idx_offset)
        try:
            ch.index = parse_message_indexes(fh.read(ref.idx_length))
        except Corrupt:
            ch.index = {}
            scan.bad_records += 1
    got = index_pieces(ch.buf, ch.index) if ch.index and not ch.partial else None
    if got is None:
        got = walk(ch.buf, scan)
    if ch.partial and ch.t_hi is not None:
        last = max((int(log_times(pc).max()) for pc in got.values() if len(pc.rec_off)),
                   default=0)
        scan.lost_ns += max(0, ch.t_hi - (last if last else ch.t_lo or 0))
    return got
