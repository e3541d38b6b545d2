"""The ROS 2 CDR codec of ``sensor_msgs/msg/Imu`` and ``sensor_msgs/msg/JointState``: fixed-size
numpy layouts, vectorised encode and decode, and the standard ``mcap_ros2`` decoder as fallback.
The layouts also describe the ROS 1 serialisation (no alignment, no NUL, ``seq`` first), which
:mod:`graph.io.rosdecode` decodes for bags with them.

A message whose variable-length fields (``frame_id``, joint names, sequence counts) are the same
in every message is a *fixed-size CDR record*: with ``L = len(frame_id) + 1`` the Imu layout
after the 4-byte encapsulation header is::

    sec:i4 @0, nanosec:u4 @4, strlen:u4 @8, frame_id @12, pad to 8, orientation:4f8 @p,
    orientation_covariance:9f8 @p+32, angular_velocity:3f8 @p+104, (9f8), linear_acceleration:3f8
    @p+200, (9f8)                 with  p = 8 * ceil((12 + L) / 8)   (CDR alignment from byte 4)

so a whole chunk of messages is one numpy structured array (encoding byte-identical to the
standard encoder's); :class:`ChannelDecoder` hands messages of another layout to the standard
decoder.
"""
from __future__ import annotations

import contextlib
import io
import struct
from typing import Any

import numpy as np

from northfinder.graph.errors import NorthfinderError
from northfinder.graph.io.container import MSG_MIN_BODY, MSG_PREFIX, Piece, log_times, rows
from northfinder.graph.io.joints import select_joint
from northfinder.graph.io.topics import IMU_TYPE, JOINT_STATE_TYPE, TABLE_JOINT

__all__ = ["IMU_MSGDEF", "JOINT_STATE_MSGDEF", "IMU_TYPES", "JOINT_STATE_TYPES", "NS_PER_S",
           "encode_imu_cdr", "encode_joint_state_cdr", "imu_data_dtype", "imu_layout",
           "joint_layout", "ChannelDecoder"]

NS_PER_S = 1_000_000_000
#: schema names accepted for each kind (ROS 2 and the ROS 1 spelling other tools write)
IMU_TYPES = frozenset({IMU_TYPE, "sensor_msgs/Imu"})
JOINT_STATE_TYPES = frozenset({JOINT_STATE_TYPE, "sensor_msgs/JointState"})
CDR_LE = b"\x00\x01\x00\x00"
#: the most names / sequence elements a JointState may have to be decoded by the fixed layout
_MAX_FIXED_COUNT = 64

_SEP = "=" * 80 + "\n"
#: ROS 2 message definition (``ros2msg`` schema, dependencies concatenated as rosbag2 does)
IMU_MSGDEF = (
    "std_msgs/Header header\n"
    "geometry_msgs/Quaternion orientation\n"
    "float64[9] orientation_covariance\n"
    "geometry_msgs/Vector3 angular_velocity\n"
    "float64[9] angular_velocity_covariance\n"
    "geometry_msgs/Vector3 linear_acceleration\n"
    "float64[9] linear_acceleration_covariance\n"
    + _SEP + "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    + _SEP + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    + _SEP + "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    + _SEP + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
)
JOINT_STATE_MSGDEF = (
    "std_msgs/Header header\n"
    "string[] name\n"
    "float64[] position\n"
    "float64[] velocity\n"
    "float64[] effort\n"
    + _SEP + "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    + _SEP + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
def _align(pos: int, n: int, ros1: bool = False) -> int:
    """Next aligned position: CDR alignment counts from the byte after the 4-byte
    encapsulation; ROS 1 serialisation has no alignment."""
    return pos if ros1 else 4 + ((pos - 4 + n - 1) // n) * n


def imu_data_dtype(frame_len: int, ros1: bool = False) -> np.dtype:
    """Structured dtype of one Imu payload with a ``frame_len``-byte frame_id.

    CDR: ``frame_len`` includes the NUL and ``encap`` is the encapsulation header; ROS 1: the
    string has no NUL, nothing is aligned and the first word is ``header.seq`` (still named
    ``encap``). The stamp, the length word and the frame id sit at the same offsets in both.
    """
    p = _align(16 + frame_len, 8, ros1)
    return np.dtype({
        "names": ["encap", "sec", "nanosec", "strlen", "frame_id", "orientation",
                  "orientation_covariance", "angular_velocity", "angular_velocity_covariance",
                  "linear_acceleration", "linear_acceleration_covariance"],
        "formats": ["V4", "<u4" if ros1 else "<i4", "<u4", "<u4", f"V{frame_len}", ("<f8", 4),
                    ("<f8", 9), ("<f8", 3), ("<f8", 9), ("<f8", 3), ("<f8", 9)],
        "offsets": [0, 4, 8, 12, 16, p, p + 32, p + 104, p + 128, p + 200, p + 224],
        "itemsize": p + 296,
    })


def _joint_data_dtype(frame_len: int, name_lens: tuple[int, ...], n_pos: int, n_vel: int,
                      n_eff: int, ros1: bool = False) -> np.dtype:
    """Structured dtype of one JointState payload with the given string / sequence sizes (CDR,
    or ROS 1 as in :func:`imu_data_dtype`)."""
    names: list[str] = ["encap", "sec", "nanosec", "strlen", "frame_id"]
    formats: list[Any] = ["V4", "<u4" if ros1 else "<i4", "<u4", "<u4", f"V{frame_len}"]
    offsets = [0, 4, 8, 12, 16]
    pos = _align(16 + frame_len, 4, ros1)
    names.append("n_name"); formats.append("<u4"); offsets.append(pos); pos += 4
    for i, ln in enumerate(name_lens):
        pos = _align(pos, 4, ros1)
        names += [f"name_len{i}", f"name{i}"]
        formats += ["<u4", f"V{ln}"]
        offsets += [pos, pos + 4]
        pos += 4 + ln
    for key, cnt in (("position", n_pos), ("velocity", n_vel), ("effort", n_eff)):
        pos = _align(pos, 4, ros1)
        names.append(f"n_{key}"); formats.append("<u4"); offsets.append(pos); pos += 4
        if cnt:
            pos = _align(pos, 8, ros1)
            names.append(key); formats.append(("<f8", cnt)); offsets.append(pos)
            pos += 8 * cnt
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": pos})


def _split_ns(ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """int64 ns -> (sec int32, nanosec uint32) as builtin_interfaces/Time."""
    sec, nsec = np.divmod(ns, NS_PER_S)
    if ns.size and (sec.min() < -(2**31) or sec.max() >= 2**31):
        raise ValueError("stamps outside the int32 seconds range of builtin_interfaces/Time")
    return sec.astype("<i4"), nsec.astype("<u4")


def _fill_string(arr: np.ndarray, length_field: str, bytes_field: str, s: bytes) -> None:
    arr[length_field] = len(s) + 1
    raw = arr.view(np.uint8).reshape(len(arr), arr.dtype.itemsize)
    off = arr.dtype.fields[bytes_field][1]
    raw[:, off:off + len(s)] = np.frombuffer(s, np.uint8)


def encode_imu_cdr(stamp_ns: np.ndarray, omega_ib_b: np.ndarray, f_ib_b: np.ndarray,
                   frame_id: str = "imu") -> np.ndarray:
    """Encode Imu messages as CDR, vectorised, byte-identical to the standard encoder.

    Parameters
    ----------
    stamp_ns : ndarray, shape (N,), int64
        ``header.stamp`` [ns].
    omega_ib_b, f_ib_b : ndarray, shape (N, 3)
        ``angular_velocity`` [rad/s] and ``linear_acceleration`` [m/s^2].
    frame_id : str
        ``header.frame_id``.

    Returns
    -------
    ndarray, shape (N,), structured
        One CDR payload per element (``.tobytes()`` of element k is message k); orientation is
        the identity quaternion with ``orientation_covariance[0] = -1`` (no orientation), the
        other covariances are zero (unknown).
    """
    fid = frame_id.encode()
    dt = imu_data_dtype(len(fid) + 1)
    n = len(stamp_ns)
    out = np.zeros(n, dt)
    out["encap"] = np.void(CDR_LE)
    out["sec"], out["nanosec"] = _split_ns(np.asarray(stamp_ns, np.int64))
    _fill_string(out, "strlen", "frame_id", fid)
    out["orientation"][:, 3] = 1.0
    out["orientation_covariance"][:, 0] = -1.0
    out["angular_velocity"] = omega_ib_b
    out["linear_acceleration"] = f_ib_b
    return out


def encode_joint_state_cdr(stamp_ns: np.ndarray, theta: np.ndarray, frame_id: str = "",
                           joint_name: str = TABLE_JOINT) -> np.ndarray:
    """Encode single-joint JointState messages (position only) as CDR, vectorised.

    Parameters
    ----------
    stamp_ns : ndarray, shape (M,), int64
        ``header.stamp`` [ns].
    theta : ndarray, shape (M,)
        ``position[0]``, the table angle [rad].

    Returns
    -------
    ndarray, shape (M,), structured
        CDR payloads; ``velocity`` and ``effort`` are empty.
    """
    fid, name = frame_id.encode(), joint_name.encode()
    dt = _joint_data_dtype(len(fid) + 1, (len(name) + 1,), 1, 0, 0)
    out = np.zeros(len(stamp_ns), dt)
    out["encap"] = np.void(CDR_LE)
    out["sec"], out["nanosec"] = _split_ns(np.asarray(stamp_ns, np.int64))
    _fill_string(out, "strlen", "frame_id", fid)
    out["n_name"] = 1
    _fill_string(out, "name_len0", "name0", name)
    out["n_position"] = 1
    out["position"][:, 0] = theta
    return out


# ---- decoding ------------------------------------------------------------------------------

class _Cursor:
    """Bounds-checked reading of a payload with CDR alignment (counted from byte 4), or none
    for ROS 1."""

    def __init__(self, payload: bytes, pos: int, ros1: bool = False) -> None:
        self.b, self.p, self.ros1 = payload, pos, ros1

    def u32(self) -> int:
        self.p = _align(self.p, 4, self.ros1)
        if self.p + 4 > len(self.b):
            raise ValueError("field runs past the payload")
        (v,) = struct.unpack_from("<I", self.b, self.p)
        self.p += 4
        return v

    def skip(self, n: int, align: int = 1) -> None:
        self.p = _align(self.p, align, self.ros1) + n
        if self.p > len(self.b):
            raise ValueError("field runs past the payload")


def joint_layout(payload: bytes, ros1: bool = False
                 ) -> tuple[np.dtype, list[str], list[str]] | None:
    """Fixed JointState layout of one payload: its dtype, the fields that must be equal in
    every message of that layout, and the joint names; None when it has none (too many
    names, cut short, not little-endian CDR ...)."""
    if len(payload) < 16 or (not ros1 and payload[:2] != b"\x00\x01"):
        return None
    (strlen,) = struct.unpack_from("<I", payload, 12)
    if 16 + strlen > len(payload) or (strlen < 1 and not ros1):
        return None
    try:
        c = _Cursor(payload, _align(16 + strlen, 4, ros1), ros1)
        nn = c.u32()
        if nn > _MAX_FIXED_COUNT:
            return None
        lens, names = [], []
        for _ in range(nn):
            ln = c.u32()
            lens.append(ln)
            names.append(payload[c.p:c.p + ln].rstrip(b"\0").decode("utf-8", "replace"))
            c.skip(ln)
        counts = []
        for _ in range(3):
            k = c.u32()
            if k > _MAX_FIXED_COUNT:
                return None
            counts.append(k)
            if k:
                c.skip(8 * k, 8)
    except ValueError:
        return None
    dt = _joint_data_dtype(strlen, tuple(lens), *counts, ros1=ros1)
    if dt.itemsize != len(payload):
        return None
    checks = ["strlen", "n_name", "n_position", "n_velocity", "n_effort"] + \
        [f"name_len{i}" for i in range(nn)]
    return dt, checks, names


def imu_layout(payload: bytes, ros1: bool = False) -> tuple[np.dtype, list[str]] | None:
    """Fixed Imu layout of one payload and the fields every message of it shares, or None."""
    if len(payload) < 16 or (not ros1 and payload[:2] != b"\x00\x01"):
        return None
    (strlen,) = struct.unpack_from("<I", payload, 12)
    if 16 + strlen > len(payload) or (strlen < 1 and not ros1):
        return None
    dt = imu_data_dtype(strlen, ros1)
    return (dt, ["strlen"]) if dt.itemsize == len(payload) else None


class ChannelDecoder:
    """Decode one channel's messages: the fixed-layout numpy path, the standard decoder for the
    rest.

    Parameters
    ----------
    topic : str
        The channel's topic (for messages).
    message_encoding : str
        The channel's message encoding (``"cdr"``).
    schema : (str, str, bytes)
        Schema name, schema encoding and data.
    kind : {"imu", "joint"}
        Imu gives 6 values per message ``(omega_ib_b, f_ib_b)``, JointState 1 (``theta``).
    joint_name : str, optional
        The JointState joint to take (see :func:`northfinder.graph.io.joints.select_joint`).
    """

    def __init__(self, topic: str, message_encoding: str, schema: tuple[str, str, bytes],
                 kind: str, joint_name: str | None = None) -> None:
        self.topic, self.message_encoding, self.schema = topic, message_encoding, schema
        self.kind, self.joint_name = kind, joint_name
        self.width = 6 if kind == "imu" else 1
        self.skipped = 0            #: messages that could not be decoded
        self.reason = ""            #: why the standard decoder is unavailable, if it is
        self._std: Any = None

    def _standard(self) -> Any:
        if self._std is None:
            from mcap.records import Schema
            from mcap_ros2.decoder import DecoderFactory
            name, senc, sdata = self.schema
            try:
                # the vendored rosidl parser prints its complaints; keep them off the console
                with contextlib.redirect_stdout(io.StringIO()), \
                        contextlib.redirect_stderr(io.StringIO()):
                    dec = DecoderFactory().decoder_for(self.message_encoding,
                                                       Schema(id=1, name=name, encoding=senc,
                                                              data=sdata))
            except Exception as e:  # noqa: BLE001 - a schema the ROS 2 parser refuses
                dec = None
                self.reason = (f"the schema of {self.topic} ({name}) does not parse: "
                               f"{str(e).splitlines()[0] if str(e) else type(e).__name__}")
            else:
                if dec is None:
                    self.reason = (f"{self.topic}: no decoder for message encoding "
                                   f"{self.message_encoding!r} with schema encoding {senc!r} "
                                   "(expected cdr / ros2msg)")
            self._std = dec if dec is not None else False
        return self._std or None

    def _layout(self, payload: bytes) -> tuple[np.dtype, list[str], list[str]] | None:
        """Fixed layout of a (little-endian CDR) payload, or None."""
        if self.kind == "imu":
            got = imu_layout(payload)
            return None if got is None else (*got, [])
        return joint_layout(payload)

    def _fast(self, buf: bytes, payload0: bytes, lay: tuple[np.dtype, list[str], list[str]],
              data_start: np.ndarray, data_len: np.ndarray, stamp: np.ndarray,
              vals: np.ndarray, done: np.ndarray) -> None:
        """Decode, in bulk, every message with the first message's fixed layout."""
        dt, checks, names = lay
        ref = np.frombuffer(payload0, dt, 1)[0]
        cand = np.nonzero(data_len == dt.itemsize)[0]
        if not len(cand):
            return
        fields = ["sec", "nanosec"] + checks
        ji = 0
        if self.kind == "imu":
            fields += ["angular_velocity", "linear_acceleration"]
        else:
            found = select_joint(names, int(ref["n_position"]), self.joint_name)
            if found is None:
                return
            ji = found
            fields.append("position")
        sub = np.dtype({"names": ["encap_id"] + fields,
                        "formats": [">u2"] + [dt.fields[f][0] for f in fields],
                        "offsets": [0] + [dt.fields[f][1] for f in fields],
                        "itemsize": dt.itemsize})
        rec = rows(buf, data_start[cand], sub)
        good = rec["encap_id"] == 1                  # CDR little-endian
        for f in checks:
            good &= rec[f] == ref[f]
        if not good.all():
            rows_ok, rec = cand[good], rec[good]
        else:
            rows_ok = cand
        stamp[rows_ok] = rec["sec"].astype(np.int64) * NS_PER_S + rec["nanosec"]
        if self.kind == "imu":
            vals[rows_ok, :3] = rec["angular_velocity"]
            vals[rows_ok, 3:] = rec["linear_acceleration"]
        else:
            vals[rows_ok, 0] = rec["position"][:, ji]
        done[rows_ok] = True

    def _slow(self, u8: np.ndarray, r: int, start: int, length: int, stamp: np.ndarray,
              vals: np.ndarray, done: np.ndarray, dec: Any) -> None:
        """Decode message ``r`` with the standard decoder; an undecodable one stays undone."""
        try:
            m = dec(bytes(u8[start:start + length]))
            stamp[r] = int(m.header.stamp.sec) * NS_PER_S + int(m.header.stamp.nanosec)
            if self.kind == "imu":
                av, la = m.angular_velocity, m.linear_acceleration
                vals[r] = (av.x, av.y, av.z, la.x, la.y, la.z)
            else:
                ji = select_joint(list(m.name), len(m.position), self.joint_name)
                if ji is None:
                    return
                vals[r, 0] = m.position[ji]
            done[r] = True
        except NorthfinderError:   # no table joint (graph.io.joints): refuse the log
            raise
        except Exception:  # noqa: BLE001 - undecodable message: skipped and counted
            return

    def decode(self, piece: Piece) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Decode one buffer's records of this channel.

        Returns
        -------
        log_ns, stamp_ns : ndarray, shape (K,), int64
            MCAP log time and ``header.stamp`` [ns] of the decodable messages, in file order.
        values : ndarray, shape (K, 6) or (K, 1)
            ``(omega_ib_b [rad/s], f_ib_b [m/s^2])`` or ``theta`` [rad].
        """
        buf, off, ln = piece.buf, piece.rec_off, piece.rec_len
        k = len(off)
        u8 = np.frombuffer(buf, np.uint8)
        log_ns = log_times(piece)
        data_start = off + MSG_PREFIX
        data_len = ln - MSG_MIN_BODY
        stamp = np.zeros(k, np.int64)
        vals = np.full((k, self.width), np.nan)
        done = np.zeros(k, bool)
        ok_rows = data_len > 0
        if k and ok_rows.any():
            first = int(np.argmax(ok_rows))
            s0 = int(data_start[first])
            payload0 = bytes(u8[s0:s0 + int(data_len[first])])
            lay = self._layout(payload0)
            if lay is not None:
                self._fast(buf, payload0, lay, data_start, data_len, stamp, vals, done)
        rest = np.nonzero(~done)[0]
        dec = self._standard() if len(rest) else None
        if dec is not None:
            for r in rest:
                if data_len[r] > 0:
                    self._slow(u8, int(r), int(data_start[r]), int(data_len[r]), stamp, vals,
                               done, dec)
        self.skipped += int(k - done.sum())
        return log_ns[done], stamp[done], vals[done]
