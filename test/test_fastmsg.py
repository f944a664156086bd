"""Patched-bytes messages (nodes/fastmsg.py): they decode to exactly the message rclpy would send."""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from baxter_ctc.model import RIGHT_ARM_JOINTS
from baxter_ctc.nodes.common import CommandCodec
from baxter_ctc.nodes.fastmsg import (
    JointStatePositions,
    float64_multi_array_data,
    header_stamp_ns,
    joint_state_template,
    message_template,
    split_stamp,
)
from baxter_ctc.sim import CommandError


def _joint_state(d: list[float], u: list[int]) -> JointState:
    msg = JointState(name=list(RIGHT_ARM_JOINTS))
    msg.header.stamp.sec, msg.header.stamp.nanosec = u
    msg.position, msg.velocity, msg.effort = d[:7], d[7:14], d[14:]
    return msg


def test_joint_state_bytes_equal_rclpys_for_any_values() -> None:
    template = message_template(_joint_state, 21, 2)
    rng = np.random.default_rng(3)
    for _ in range(50):
        d = rng.normal(size=21) * 10.0 ** rng.integers(-12, 4)
        stamp = split_stamp(int(rng.integers(0, 2**62)) % (2**31 * 1_000_000_000))
        raw = template.fill(d, stamp)
        back = deserialize_message(raw, JointState)
        assert back == _joint_state(d.tolist(), list(stamp))
        assert list(back.name) == list(RIGHT_ARM_JOINTS)
        np.testing.assert_array_equal(np.r_[back.position, back.velocity, back.effort], d)
        assert (back.header.stamp.sec, back.header.stamp.nanosec) == stamp


def test_a_stamp_fills_the_clock_and_unused_sentinels_are_refused() -> None:
    """A (2, 2) stamp block whose second row the message never carries is refused."""

    def build(_d: list, u: list) -> Clock:
        return Clock(clock=Time(sec=u[0][0], nanosec=u[0][1]))

    with pytest.raises(ValueError, match="sentinel"):  # the 2nd row never reaches the bytes
        message_template(build, 0, (2, 2))
    template = message_template(lambda _d, u: Clock(clock=Time(sec=u[0], nanosec=u[1])), 0, 2)
    back = deserialize_message(template.fill(np.zeros(0), split_stamp(12_000_000_345)), Clock)
    assert (back.clock.sec, back.clock.nanosec) == (12, 345)


def test_a_build_that_ignores_its_values_is_refused() -> None:
    def build(d: list[float], u: list[int]) -> JointState:
        msg = _joint_state(d, u)
        msg.effort = [0.0] * 7  # the sentinels of the efforts never reach the bytes
        return msg

    with pytest.raises(ValueError, match="sentinel"):
        message_template(build, 21, 2)


@pytest.mark.parametrize("frame", ["", "base", "a_longer_frame"])
def test_joint_state_positions_match_rclpys_reading(frame: str) -> None:
    """Any order, extra joints, any frame id: the same angles and stamp as the deserialized message."""
    rng = np.random.default_rng(len(frame))
    reader = JointStatePositions(RIGHT_ARM_JOINTS)
    for extra in (0, 3, 14, 0):
        names = list(RIGHT_ARM_JOINTS) + [f"other_{k}" for k in range(extra)]
        order = rng.permutation(len(names))
        msg = JointState(name=[names[i] for i in order])
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1797312742, int(rng.integers(0, 10**9))
        for _ in range(3):
            msg.position = rng.normal(size=len(names)).tolist()
            msg.velocity = rng.normal(size=len(names)).tolist() if extra % 2 == 0 else []
            stamp, q = reader.read(serialize_message(msg))
            by_name = dict(zip(msg.name, msg.position))
            np.testing.assert_array_equal(q, [by_name[n] for n in RIGHT_ARM_JOINTS])
            assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_joint_state_positions_name_what_is_wrong() -> None:
    reader = JointStatePositions(RIGHT_ARM_JOINTS, "/joint_states")
    msg = JointState(name=list(RIGHT_ARM_JOINTS)[:6], position=[0.0] * 6)
    with pytest.raises(ValueError, match="lacks right_w2"):
        reader.read(serialize_message(msg))
    msg = JointState(name=list(RIGHT_ARM_JOINTS), position=[0.0] * 6)
    with pytest.raises(ValueError, match="7 names but 6 positions"):
        reader.read(serialize_message(msg))
    raw = serialize_message(JointState(name=list(RIGHT_ARM_JOINTS), position=[0.0] * 7))
    with pytest.raises(ValueError, match="truncated"):
        reader.read(raw[:150])  # into the positions (they start at byte 140 here)


@pytest.mark.parametrize("fmt", ["float64_multi_array", "joint_state"])
def test_command_codec_bytes_decode_to_the_command(fmt: str) -> None:
    """The controller publishes the codec's bytes; the sim decodes the message they carry."""
    codec = CommandCodec(fmt, RIGHT_ARM_JOINTS)
    rng = np.random.default_rng(5)
    for _ in range(20):
        u = rng.uniform(-1.0, 1.0, 7)
        msg = deserialize_message(codec.encode(u, 17_000_000_099), codec.msg_type)
        np.testing.assert_array_equal(codec.decode(msg), u)
        if fmt == "joint_state":
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (17, 99)
            assert list(msg.name) == list(RIGHT_ARM_JOINTS)


@pytest.mark.parametrize("fmt", ["float64_multi_array", "joint_state"])
def test_command_bytes_decode_as_the_message_does(fmt: str) -> None:
    """The sim takes the command as bytes: a dimensionless Float64MultiArray is read in place,
    anything else through rclpy, with the same values and the same refusals."""
    codec = CommandCodec(fmt, RIGHT_ARM_JOINTS)
    u = np.random.default_rng(6).uniform(-1.0, 1.0, 7)
    np.testing.assert_array_equal(codec.decode_bytes(codec.encode(u, 5)), u)
    if fmt == "joint_state":
        return
    plain = serialize_message(Float64MultiArray(data=list(u)))  # rclpy's own bytes
    np.testing.assert_array_equal(float64_multi_array_data(plain), u)
    dim = MultiArrayDimension(label="joints", size=7, stride=7)
    laid_out = serialize_message(Float64MultiArray(layout=MultiArrayLayout(dim=[dim]), data=list(u)))
    assert float64_multi_array_data(laid_out) is None  # a layout with dimensions: through rclpy
    np.testing.assert_array_equal(codec.decode_bytes(laid_out), u)
    bad = u.copy()
    bad[3] = np.nan
    with pytest.raises(CommandError, match="not finite for right_e1"):
        codec.decode_bytes(codec.encode(bad))
    with pytest.raises(CommandError, match="has 6 values, expected 7"):
        codec.decode_bytes(serialize_message(Float64MultiArray(data=list(u[:6]))))
    with pytest.raises(CommandError, match="has 6 values, expected 7"):
        codec.decode_bytes(
            serialize_message(Float64MultiArray(layout=MultiArrayLayout(dim=[dim]), data=list(u[:6])))
        )
    with pytest.raises(CommandError, match="does not decode"):
        codec.decode_bytes(b"\x00\x01\x00\x00\x05")


@pytest.mark.parametrize("fields", [("position", "velocity", "effort"), ("velocity",)])
def test_templates_are_exact_cdr_for_an_independent_reader(fields: tuple[str, ...]) -> None:
    """rosbags (its own CDR code, strict about the size) reads the bytes as rclpy's message: a
    JointState with velocities only came 8 bytes long from serialize_message."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.LATEST)
    template = joint_state_template(list(RIGHT_ARM_JOINTS), fields)
    values = np.arange(7 * len(fields)) * 0.25 - 1.0
    msg = store.deserialize_cdr(
        template.fill(values, split_stamp(5_000_000_007)), "sensor_msgs/msg/JointState"
    )
    assert list(msg.name) == list(RIGHT_ARM_JOINTS)
    for k, field in enumerate(fields):
        np.testing.assert_array_equal(getattr(msg, field), values[7 * k : 7 * (k + 1)])
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 7)


def test_the_stamp_is_read_from_a_serialized_joint_state_without_decoding_it() -> None:
    msg = JointState(name=["right_s0", "right_s1"], position=[0.1, -0.2], velocity=[0.0, 0.0])
    msg.header.frame_id = "base"  # a string before the stamp would move it: it comes after
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1797323334, 787014696
    raw = serialize_message(msg)
    assert header_stamp_ns(raw) == 1797323334 * 10**9 + 787014696
    msg.header.stamp.sec, msg.header.stamp.nanosec = 0, 999_999_999
    assert header_stamp_ns(serialize_message(msg)) == 999_999_999
    # what it cannot read safely it leaves to the decoder: big-endian CDR, a cut message
    assert header_stamp_ns(b"\x00\x00" + raw[2:]) is None
    assert header_stamp_ns(raw[:11]) is None
