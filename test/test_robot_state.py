"""The robot model for viewers: TF from the URDF tree, /robot_description, the desired path, in bags.

The core is checked against MuJoCo's own body poses and the controller's kinematics. The nodes
run for real: a realtime ``baxter-ctc launch`` with a probe process that joins late, then the bag
is read back with mcap and with rosbags' AnyReader (which takes the message definitions from the
bag's MCAP schemas, tf2_msgs included).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from clirun import run_cli

from baxter_ctc import msgbuild
from baxter_ctc.bag import read_bag
from baxter_ctc.kinematics import Kinematics
from baxter_ctc.launch import ros_environment
from baxter_ctc.model import RIGHT_ARM_JOINTS, RIGHT_ARM_LINKS, default_urdf
from baxter_ctc.robot_state import (
    PatchedMessage,
    RobotModelTransforms,
    StampThrottle,
    find_fields,
    quaternion_from_rpy,
    rotation_matrix,
)
from baxter_ctc.sim import BaxterSim


def test_link_poses_match_mujoco_and_the_kinematics() -> None:
    model = RobotModelTransforms.from_file()
    sim = BaxterSim()
    kin = Kinematics()
    rng = np.random.default_rng(7)
    assert model.root_links == ["base"]
    assert model.moving_joints == RIGHT_ARM_JOINTS
    for _ in range(5):
        q = rng.uniform(sim.limits.lower, sim.limits.upper)
        sim.reset(q)
        poses = model.link_poses(dict(zip(RIGHT_ARM_JOINTS, q)))
        for link in RIGHT_ARM_LINKS:
            body = sim.model.body(link).id
            np.testing.assert_allclose(poses[link][0], sim.data.xpos[body], atol=1e-12)
            np.testing.assert_allclose(poses[link][1], sim.data.xmat[body].reshape(3, 3), atol=1e-12)
        # the fixed links are fused into the wrist in MuJoCo; their sites keep the frames
        for link in ("right_hand", "right_gripper"):
            site = sim.model.site(link).id
            np.testing.assert_allclose(poses[link][0], sim.data.site_xpos[site], atol=1e-12)
            np.testing.assert_allclose(poses[link][1], sim.data.site_xmat[site].reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(poses["right_gripper"][0], kin.end_effector_position(q), atol=1e-12)
        # every quaternion is a unit one
        np.testing.assert_allclose(
            np.linalg.norm(model.poses(dict(zip(RIGHT_ARM_JOINTS, q)))[:, 3:], axis=1), 1.0, atol=1e-12
        )


def test_rpy_follows_the_urdf_convention() -> None:
    roll, pitch, yaw = 0.3, -0.7, 1.9
    Rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
    Ry = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    np.testing.assert_allclose(
        rotation_matrix(quaternion_from_rpy(roll, pitch, yaw)), Rz @ Ry @ Rx, atol=1e-14
    )


def test_bad_urdf_names_the_joint() -> None:
    text = default_urdf().read_text().replace('type="revolute"', 'type="floating"', 1)
    with pytest.raises(ValueError, match="joint 'right_s0' has type 'floating'"):
        RobotModelTransforms(text)


def test_patched_bytes_decode_like_rclpy_serialization() -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    doubles = 0x5A5A0000 + np.arange(7, dtype=float) + 0.25
    uints = 0x25A50000 + np.arange(2, dtype=np.uint32)
    msg = JointState(name=list(RIGHT_ARM_JOINTS), position=doubles.tolist())
    msg.header.stamp.sec, msg.header.stamp.nanosec = uints.tolist()
    template = serialize_message(msg)
    patched = PatchedMessage(template, *find_fields(template, doubles, uints))
    values = np.linspace(-3.0, 3.0, 7)
    back = deserialize_message(patched.fill(values, np.array([12, 345])), JointState)
    assert list(back.position) == values.tolist()
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (12, 345)
    assert list(back.name) == list(RIGHT_ARM_JOINTS)
    with pytest.raises(ValueError, match="not unique"):
        find_fields(template, np.array([1.5]), uints)


def test_stamp_throttle_thins_fast_states_and_keeps_a_jittery_source_at_its_rate() -> None:
    def admitted(stamps_s: np.ndarray, frequency: float = 100.0) -> list[int]:
        throttle = StampThrottle(frequency)
        return [k for k, t in enumerate(stamps_s) if throttle.admit(int(round(t * 1e9)))]

    for rate in (500.0, 1000.0):  # the first state of each 10 ms of stamps, whichever came first
        for start in (0, 3):
            kept = admitted(17.0 + np.arange(start, 2000) / rate)
            step = int(rate / 100)
            assert [k + start for k in kept] == [start] + list(range(step, 2000, step))
    t0 = 1797323334.787014696
    jitter = np.random.default_rng(3).uniform(-0.002, 0.002, 1000)
    assert len(admitted(t0 + np.cumsum(0.01 + jitter))) == 1000  # the real robot's 100 Hz, all kept
    assert len(admitted(np.arange(0, 1, 1 / 150))) == 100  # 150 Hz: two of three, never above 100 Hz
    assert len(admitted(t0 + np.arange(100) / 500, 0.0)) == 100  # 0: every state
    back = np.concatenate([np.arange(0, 0.1, 0.002), np.arange(0, 0.1, 0.002)])
    assert admitted(back)[:3] == [0, 5, 10] and 50 in admitted(back)  # a restarted clock


PROBE = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    rclpy.init()
    node = Node('robot_state_probe')
    tf_msgs, description = [], []
    node.create_subscription(TFMessage, '/tf', tf_msgs.append, 100)
    deadline = time.monotonic() + 90.0
    while len(tf_msgs) < 50 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    # joined late: the description went out long before this subscription exists
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(String, '/robot_description', description.append, latched)
    subscribed_after = len(tf_msgs)
    end = time.monotonic() + 10.0
    while not description and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    frames = sorted({(t.header.frame_id, t.child_frame_id) for m in tf_msgs for t in m.transforms})
    print(json.dumps({'tf': len(tf_msgs), 'subscribed_after': subscribed_after, 'frames': frames,
                      'description': description[0].data if description else None}))
""")


@pytest.mark.timeout(300)
def test_realtime_launch_publishes_and_records_the_robot_model(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    msgbuild.build_interface(msgbuild.INTERFACE_SOURCES / "tf2_msgs")  # cached: what the bootstrap did
    env = ros_environment(ros_env)
    probe = subprocess.Popen(
        [sys.executable, "-c", PROBE],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    bag_dir = tmp_path / "bag"
    try:
        run = run_cli(
            ["launch", "scleronomic", "--method", "kc", "--mode", "realtime", "--rate", "100"]
            + ["--duration", "4", "--bag", str(bag_dir)],
            ros_env,
            timeout=200,
        )
        out, err = probe.communicate(timeout=120)
    finally:
        if probe.poll() is None:
            probe.kill()
    assert run.returncode == 0, f"{run.stdout}\n{run.stderr}"
    assert probe.returncode == 0, err
    seen = json.loads(out.strip().splitlines()[-1])
    urdf = default_urdf().read_text()
    assert seen["subscribed_after"] >= 50 and seen["description"] == urdf
    model = RobotModelTransforms(urdf)
    assert [tuple(f) for f in seen["frames"]] == sorted(zip(model.parents, model.children))
    assert set(RIGHT_ARM_LINKS) <= {child for _parent, child in seen["frames"]}

    contents = read_bag(bag_dir)
    counts = contents.message_counts()
    assert counts["/robot_description"] == 1 and counts["/desired_path"] == 1
    assert contents.messages["/robot_description"][0][1].data == urdf
    _check_tf_against_joint_states(contents, model)
    _check_desired_path(contents)
    _check_rosbags_decodes_everything(bag_dir, counts)


def _check_tf_against_joint_states(contents, model: RobotModelTransforms) -> None:
    """/tf for the states the 100 Hz throttle admits (of the sim's 500 Hz), each the joint
    state of the same stamp, composed."""
    states = {(m.header.stamp.sec, m.header.stamp.nanosec): m for _t, m in contents.messages["/joint_states"]}
    tfs = contents.messages["/tf"]
    stamps = [(m.transforms[0].header.stamp.sec, m.transforms[0].header.stamp.nanosec) for _t, m in tfs]
    first, last = min(stamps), max(stamps)
    throttle = StampThrottle(100.0)
    admitted = [s for s in sorted(states) if throttle.admit(s[0] * 10**9 + s[1]) and first <= s <= last]
    assert len(stamps) == len(set(stamps)) and len(states) >= 4.5 * len(admitted) > 1000
    assert len(stamps) >= 0.95 * len(admitted), (len(stamps), len(admitted))
    assert len(set(stamps) & set(admitted)) >= 0.95 * len(admitted)  # the same states chosen
    # no hole: building the desired path in the first state callback once stalled /tf for 0.55 s
    # (55 admitted states in a row without a transform) while the bag had the states
    sent, hole, longest = set(stamps), 0, 0
    for s in admitted:
        hole = hole + 1 if s not in sent else 0
        longest = max(longest, hole)
    assert longest <= 25, f"{longest} admitted states in a row without a transform"
    # /tf and /joint_states are subscribed one after the other: transforms of states published
    # before the recorder's joint-state reader matched have no state in the bag, and only those
    unmatched = [s for s in stamps if s not in states]
    assert all(s < min(states) for s in unmatched), unmatched[:3]
    kin = Kinematics()
    for _t, msg in [(t, m) for (t, m), s in zip(tfs, stamps) if s in states][::50]:
        js = states[(msg.transforms[0].header.stamp.sec, msg.transforms[0].header.stamp.nanosec)]
        q = np.array([dict(zip(js.name, js.position))[n] for n in RIGHT_ARM_JOINTS])
        poses = {"base": (np.zeros(3), np.eye(3))}
        for t in msg.transforms:
            p, R = poses[t.header.frame_id]
            tr, ro = t.transform.translation, t.transform.rotation
            poses[t.child_frame_id] = (
                p + R @ [tr.x, tr.y, tr.z],
                R @ rotation_matrix([ro.x, ro.y, ro.z, ro.w]),
            )
        np.testing.assert_allclose(poses["right_gripper"][0], kin.end_effector_position(q), atol=1e-9)


def _check_desired_path(contents) -> None:
    marker = contents.messages["/desired_path"][0][1]
    assert marker.type == 4 and marker.header.frame_id == "base" and len(marker.points) >= 100
    first_state = contents.messages["/joint_states"][0][1]
    q0 = np.array([dict(zip(first_state.name, first_state.position))[n] for n in RIGHT_ARM_JOINTS])
    p0 = Kinematics().end_effector_position(q0)
    start = marker.points[0]
    np.testing.assert_allclose([start.x, start.y, start.z], p0, atol=1e-5)  # the arm was held still


def _check_rosbags_decodes_everything(bag_dir: Path, counts: dict[str, int]) -> None:
    from rosbags.highlevel import AnyReader

    decoded: dict[str, int] = {}
    with AnyReader([bag_dir]) as reader:
        for connection, _t, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            decoded[connection.topic] = decoded.get(connection.topic, 0) + 1
    assert decoded == {t: n for t, n in counts.items() if n}
