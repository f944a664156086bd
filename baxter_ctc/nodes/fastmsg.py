"""Fixed-layout messages published as patched bytes: the per-sample cost of a message at 1 kHz.

Building a sensor_msgs/JointState from Python objects and letting rclpy convert it costs tens of
microseconds; at 1 kHz the sim and the controller publish several such messages per period. Once
the strings of a message (joint names, frame ids) are fixed, its CDR layout is fixed too, so a
node serializes it once with sentinels in the numeric fields (:class:`PatchedMessage` of
:mod:`baxter_ctc.robot_state`) and publishes ``fill(...)`` bytes afterwards (rclpy's publisher
takes serialized bytes as they are).

:func:`message_template` makes the template from a function that builds the message from a list
of doubles and a list of uint32s, and checks once that the patched bytes decode to the message
built from other values; a layout it cannot patch is refused then,
never at publish time.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

from ..robot_state import PatchedMessage, find_fields

#: (doubles, uint32s) -> message, both as (nested) lists of the template's shapes
Build = Callable[[Any, Any], Any]
Shape = int | tuple[int, ...]
_DOUBLE_SENTINEL = 0x5A5A0000 + 0.25
_UINT_SENTINEL = 0x25A50000
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: sec, nanosec


def message_template(build: Build, doubles: Shape, uints: Shape) -> PatchedMessage:
    """The patched-bytes form of ``build``'s message, verified against rclpy's serialization.

    ``doubles`` and ``uints`` are the shapes of the fields patched; every element gets its own
    sentinel. A fill may pass a value that broadcasts to the shape (one stamp for every
    transform of a TFMessage); the check fills the uint32s that way, one row for all.
    """
    d_shape, u_shape = np.atleast_1d(doubles).tolist(), np.atleast_1d(uints).tolist()
    d_sentinel = _DOUBLE_SENTINEL + np.arange(int(np.prod(d_shape)), dtype=float).reshape(d_shape)
    u_sentinel = _UINT_SENTINEL + np.arange(int(np.prod(u_shape)), dtype=np.uint32).reshape(u_shape)
    template = _without_tail(build(d_sentinel.tolist(), u_sentinel.tolist()))
    patched = PatchedMessage(template, *find_fields(template, d_sentinel, u_sentinel))
    probe_d = np.linspace(-1.0, 1.0, d_sentinel.size).reshape(d_shape)
    row = np.arange(7, 7 + u_shape[-1], dtype=np.uint32)
    expected = build(probe_d.tolist(), np.broadcast_to(row, u_shape).tolist())
    # compared as messages: the serializer leaves alignment padding undefined
    if deserialize_message(patched.fill(probe_d, row), type(expected)) != expected:
        raise RuntimeError(f"patched {type(expected).__name__} bytes do not decode to the values written")
    return patched


def joint_state_template(names: list[str], fields: tuple[str, ...]) -> PatchedMessage:
    """sensor_msgs/JointState of fixed ``names`` carrying ``fields`` (of position, velocity,
    effort; each len(names) doubles, in that order) and a stamp."""
    from sensor_msgs.msg import JointState

    n = len(names)

    def build(d: list[float], u: list[int]) -> JointState:
        msg = JointState(name=list(names))
        msg.header.stamp.sec, msg.header.stamp.nanosec = u
        for k, field in enumerate(fields):
            setattr(msg, field, d[k * n : (k + 1) * n])
        return msg

    return message_template(build, len(fields) * n, 2)


def stamped_xyz_template(msg_class: type, field: str, frame: str = "") -> PatchedMessage:
    """A stamped triple with a fixed frame id: geometry_msgs/PointStamped (``field`` 'point')
    or Vector3Stamped ('vector'), used for the controller's diagnostics topics."""

    def build(d: list[float], u: list[int]) -> Any:
        msg = msg_class()
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = u
        xyz = getattr(msg, field)
        xyz.x, xyz.y, xyz.z = d
        return msg

    return message_template(build, 3, 2)


def _without_tail(msg: Any) -> bytes:
    """``msg`` serialized, cut to where its last field ends.

    rclpy's serialize_message can hand back a few bytes past the end of the CDR data (8 for a
    JointState with only velocities); its own reader ignores them, but bag readers that check the
    size (rosbags) refuse such a message. The shortest prefix that still decodes to ``msg`` is the
    message itself.
    """
    raw = serialize_message(msg)
    n = len(raw)
    while n > 4 and _decodes_to(raw[: n - 1], msg):
        n -= 1
    return raw[:n]


def _decodes_to(raw: bytes, msg: Any) -> bool:
    try:
        return deserialize_message(raw, type(msg)) == msg
    except Exception:  # noqa: BLE001 - a cut into a field is what ends the search
        return False


def split_stamp(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a builtin_interfaces/Time, as the uint32 pair the templates take."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return sec, nanosec


def header_stamp_ns(raw: bytes) -> int | None:
    """header.stamp in ns of a serialized message that starts with a std_msgs/Header (JointState),
    None unless little-endian plain CDR (what rmw_fastrtps sends; the stamp is then the first
    field, right after the 4-byte encapsulation), so that the caller decodes the message instead."""
    if len(raw) < 12 or raw[:2] != b"\x00\x01":
        return None
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    return sec * 1_000_000_000 + nanosec


def float64_multi_array_data(raw: bytes) -> np.ndarray | None:
    """The data of a serialized std_msgs/Float64MultiArray whose layout has no dimensions (what
    :class:`~.common.CommandCodec` sends), read in place; None for anything else (another
    encoding, a layout with dimensions, a truncated message), which the caller decodes with rclpy.

    Why: rclpy's own decoding of the sim's command at 1 kHz cost more than the rest of taking it.
    """
    if len(raw) < 16 or raw[:2] != b"\x00\x01":
        return None
    dims, _data_offset, count = struct.unpack_from("<3I", raw, 4)
    at = _aligned(16, 8)
    if dims != 0 or len(raw) < at + 8 * count:
        return None
    return np.frombuffer(raw, "<f8", count=count, offset=at)


class JointStatePositions:
    """The stamp and the wanted joints' angles, read straight from a JointState's CDR bytes.

    The subscriber's half of the same idea: rclpy turning a JointState into Python lists costs
    more than reading seven doubles. The bytes up to the end of the names (frame id and names)
    are the same message after message, so they are parsed once per layout and compared as bytes
    afterwards; the angles are then one ``np.frombuffer`` at a known offset. Only little-endian
    plain CDR (what rmw_fastrtps sends) is read; anything else raises ValueError with the reason.
    """

    def __init__(self, wanted: tuple[str, ...] | list[str], topic: str = "the joint state topic") -> None:
        self.wanted = tuple(wanted)
        self.topic = topic
        self._block: bytes | None = None
        self._end = 0

    def read(self, raw: bytes) -> tuple[int, np.ndarray]:
        """(stamp in ns, the wanted angles in the wanted order)."""
        if self._block is None or raw[12 : self._end] != self._block:
            self._learn_layout(raw)
        sec, nanosec = _STAMP.unpack_from(raw, 4)  # _learn_layout checked the encoding
        (count,) = struct.unpack_from("<I", raw, self._count_at)
        if count != self._names:
            raise ValueError(f"joint state has {self._names} names but {count} positions")
        if len(raw) < self._values_at + 8 * count:
            raise ValueError("joint state message is truncated")
        values = np.frombuffer(raw, "<f8", count=count, offset=self._values_at)
        return sec * 1_000_000_000 + nanosec, values[self._index]

    def _learn_layout(self, raw: bytes) -> None:
        if len(raw) < 20 or raw[:2] != b"\x00\x01":
            raise ValueError("joint state is not little-endian CDR")
        at = _string_end(raw, 12)  # header.frame_id
        at = _aligned(at, 4)
        (n,) = struct.unpack_from("<I", raw, at)
        at += 4
        names = []
        for _ in range(n):
            at = _aligned(at, 4)
            end = _string_end(raw, at)
            names.append(raw[at + 4 : end - 1].decode("utf-8", "replace"))
            at = end
        where = {name: i for i, name in enumerate(names)}
        missing = [name for name in self.wanted if name not in where]
        if missing:
            raise ValueError(f"joint state on {self.topic} lacks {', '.join(missing)}")
        self._count_at = _aligned(at, 4)
        self._values_at = _aligned(self._count_at + 4, 8)
        self._index = np.array([where[name] for name in self.wanted])
        self._names = n
        self._end = at
        self._block = raw[12:at]


def _aligned(at: int, size: int) -> int:
    """CDR aligns a field to its size, counted from the end of the 4-byte encapsulation header."""
    return 4 + -(-(at - 4) // size) * size


def _string_end(raw: bytes, at: int) -> int:
    """The offset just past the CDR string whose length (uint32, with the NUL) starts at ``at``."""
    if at + 4 > len(raw):
        raise ValueError("joint state message is truncated")
    (length,) = struct.unpack_from("<I", raw, at)
    end = at + 4 + length
    if end > len(raw):
        raise ValueError("joint state message is truncated")
    return end
