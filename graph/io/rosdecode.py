"""Decode batches of raw ``sensor_msgs/Imu`` and ``sensor_msgs/JointState`` messages to numpy.

Two wire formats: ROS 1 (no alignment, strings without NUL, ``uint32`` seconds) and ROS 2 CDR
(4-byte encapsulation header, strings with NUL, fields aligned from the byte after the header);
the byte layouts of both are those of :mod:`graph.io.cdr` (one definition).

Fast path: when every message of a batch has the first one's length and *structure bytes*
(every byte but stamps, ROS 1 sequence numbers and float payloads), the batch is one ``(N, L)``
byte matrix read at fixed offsets; any other batch is decoded message by message with the
rosbags typestore, so the result never depends on the path taken.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from northfinder.graph.io.cdr import NS_PER_S, imu_layout, joint_layout
from northfinder.graph.io.joints import select_joint

#: the fields of a fixed layout that differ between messages: the stamp, ROS 1's header.seq
#: (``encap``) and the float payloads; every other byte must equal the first message's
_FREE_FIELDS = ("sec", "nanosec", "orientation", "orientation_covariance", "angular_velocity",
                "angular_velocity_covariance", "linear_acceleration",
                "linear_acceleration_covariance", "position", "velocity", "effort")


@dataclass(frozen=True)
class Decoded:
    """Decoded batch: ``stamp_ns`` (N,) int64 header stamps and ``values`` (N, k) float64.

    ``values`` is ``[omega_ib_b (3), f_ib_b (3)]`` for Imu and ``[theta]`` for JointState
    (``theta`` NaN where the message lacks the joint).
    """

    stamp_ns: np.ndarray
    values: np.ndarray


def _free_mask(dt: np.dtype, ros1: bool) -> np.ndarray:
    """Bytes of a ``dt`` message allowed to differ between messages (see :data:`_FREE_FIELDS`)."""
    free = np.zeros(dt.itemsize, bool)
    for name in _FREE_FIELDS + (("encap",) if ros1 else ()):
        if name in dt.fields:
            fdt, off = dt.fields[name][:2]
            free[off:off + fdt.itemsize] = True
    return free


def _matrix(raw: Sequence[bytes], dt: np.dtype, ros1: bool) -> np.ndarray | None:
    """``(N, L)`` uint8 matrix of the batch when every message matches the layout, else None."""
    if any(len(m) != dt.itemsize for m in raw):
        return None
    mat = np.frombuffer(b"".join(raw), np.uint8).reshape(len(raw), dt.itemsize)
    fixed = ~_free_mask(dt, ros1)
    same = mat[:, fixed] == mat[0, fixed]
    if not same.all():
        return None
    return mat


def _f8(mat: np.ndarray, off: int, n: int) -> np.ndarray:
    """``n`` little-endian float64 per row starting at byte ``off``, shape (N, n)."""
    return np.ascontiguousarray(mat[:, off:off + 8 * n]).view("<f8").reshape(len(mat), n)


def _stamps(mat: np.ndarray, ros1: bool) -> np.ndarray:
    words = np.ascontiguousarray(mat[:, 4:12]).view("<u4").reshape(len(mat), 2)
    sec = words[:, 0].astype(np.int64)
    if not ros1:                                  # builtin_interfaces/Time.sec is int32
        sec = words[:, 0].view("<i4").astype(np.int64)
    return sec * NS_PER_S + words[:, 1].astype(np.int64)


def decode_imu(raw: Sequence[bytes], ros1: bool,
               deserialize: Callable[[bytes], Any]) -> Decoded:
    """Decode Imu messages; ``deserialize`` (rosbags typestore) is the message-by-message path."""
    if not raw:
        return Decoded(np.zeros(0, np.int64), np.zeros((0, 6)))
    got = imu_layout(raw[0], ros1)
    mat = _matrix(raw, got[0], ros1) if got is not None else None
    if got is not None and mat is not None:
        fields = got[0].fields
        vals = np.hstack([_f8(mat, fields["angular_velocity"][1], 3),
                          _f8(mat, fields["linear_acceleration"][1], 3)])
        return Decoded(_stamps(mat, ros1), vals)
    stamp = np.empty(len(raw), np.int64)
    vals = np.empty((len(raw), 6))
    for k, m in enumerate(raw):
        msg = deserialize(m)
        st = msg.header.stamp
        stamp[k] = int(st.sec) * NS_PER_S + int(getattr(st, "nanosec", getattr(st, "nsec", 0)))
        w, a = msg.angular_velocity, msg.linear_acceleration
        vals[k] = (w.x, w.y, w.z, a.x, a.y, a.z)
    return Decoded(stamp, vals)


def decode_joint_state(raw: Sequence[bytes], ros1: bool, deserialize: Callable[[bytes], Any],
                       joint_name: str | None = None) -> Decoded:
    """Decode JointState messages to the table angle ``theta`` [rad] of the chosen joint."""
    if not raw:
        return Decoded(np.zeros(0, np.int64), np.zeros((0, 1)))
    got = joint_layout(raw[0], ros1)
    mat = _matrix(raw, got[0], ros1) if got is not None else None
    if got is not None and mat is not None:
        dt, _, names = got
        i = select_joint(names, int(np.frombuffer(raw[0], dt, 1)[0]["n_position"]), joint_name)
        theta = (_f8(mat, dt.fields["position"][1] + 8 * i, 1) if i is not None
                 else np.full((len(raw), 1), np.nan))
        return Decoded(_stamps(mat, ros1), theta)
    stamp = np.empty(len(raw), np.int64)
    theta = np.full((len(raw), 1), np.nan)
    for k, m in enumerate(raw):
        msg = deserialize(m)
        st = msg.header.stamp
        stamp[k] = int(st.sec) * NS_PER_S + int(getattr(st, "nanosec", getattr(st, "nsec", 0)))
        i = select_joint(list(msg.name), len(msg.position), joint_name)
        if i is not None:
            theta[k, 0] = float(msg.position[i])
    return Decoded(stamp, theta)
