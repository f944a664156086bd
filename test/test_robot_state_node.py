"""robot_state_node's own parts; the node itself runs in test_robot_state's realtime launch."""

from __future__ import annotations

from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from baxter_ctc.nodes.robot_state_node import state_stamp_ns


def test_the_stamp_is_read_from_a_serialized_joint_state_without_decoding_it() -> None:
    msg = JointState(name=["right_s0", "right_s1"], position=[0.1, -0.2], velocity=[0.0, 0.0])
    msg.header.frame_id = "base"  # a string before the stamp would move it: it comes after
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1797323334, 787014696
    raw = serialize_message(msg)
    assert state_stamp_ns(raw) == 1797323334 * 10**9 + 787014696
    msg.header.stamp.sec, msg.header.stamp.nanosec = 0, 999_999_999
    assert state_stamp_ns(serialize_message(msg)) == 999_999_999
    # what it cannot read safely it leaves to the decoder: big-endian CDR, a cut message
    assert state_stamp_ns(b"\x00\x00" + raw[2:]) is None
    assert state_stamp_ns(raw[:11]) is None
