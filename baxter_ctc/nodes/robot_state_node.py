"""robot_state_node (node ``robot_state``): the robot model for RViz and Foxglove, live and in bags.

What robot_state_publisher does for a ROS arm, from the joint states the sim (or the real robot)
sends, with :mod:`baxter_ctc.robot_state` doing the kinematics:

* ``robot_description`` (std_msgs/String): the URDF text, once, transient local, so a viewer or
  the recorder that starts later still gets it;
* ``tf`` (tf2_msgs/TFMessage; ``/tf`` in the root namespace): one transform per URDF joint, parent -> child, for the joint
  states received, thinned by stamp to ``publish_frequency`` (:class:`~baxter_ctc.robot_state.StampThrottle`),
  each stamped with its state's stamp, while a reader is matched (:func:`.common.heard`: with
  none the transforms are not even computed). Fixed joints go out with the moving ones so that one
  topic is enough to draw the arm from a bag. The states arrive as serialized bytes: of those
  the throttle drops only the stamp is read (:func:`~.fastmsg.header_stamp_ns`);
* ``desired_path`` (visualization_msgs/Marker, LINE_STRIP in the URDF's root frame): the
  experiment's p_d(t), anchored at FK of the first joint state (the arm is held still until the
  start; the controller anchors on the mean of its readings at rest, which through a noisy plant
  differs from one reading by the encoder noise, ~0.1 mm at the hand). Transient local; only with
  ``experiment_file``.

tf2_msgs is not among the PyPI wheels: ``scripts/quickstart`` builds it (see
:mod:`baxter_ctc.msgbuild`) and the launcher puts it on the nodes' paths; a ROS installation has
it. Without it the node says so once and publishes the other two topics.

Run: ``ros2 run baxter_ctc robot_state_node --ros-args -p experiment_file:=scleronomic``
"""

from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import Point, TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from visualization_msgs.msg import Marker

from ..robot_state import DesiredPath, PatchedMessage, RobotModelTransforms, StampThrottle
from .common import LATCHED_QOS, STREAM_QOS, ParameterError, guarded, heard, one_line, run_node
from .fastmsg import header_stamp_ns, message_template
from .parameters import declare_schema, reject_unknown
from .scheduling import apply_realtime_priority
from .settings import RobotStateNodeParams

NODE_NAME = "robot_state"
TF_TOPIC = "tf"  # relative: /tf in the root namespace, as tf2 expects; moves with __ns
MARKER_WIDTH_M = 0.004
MARKER_RGBA = (0.95, 0.45, 0.05, 1.0)
#: Deep: when the FIFO sim and controller hold both cores for a while, the states wait here
#: and still become transforms (with their own stamps) rather than being dropped.
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=500,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def _tf_message_class() -> Any:
    """tf2_msgs/TFMessage, or None when the package is not installed (built at bootstrap)."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None
    return TFMessage


class RobotStateNode(Node):
    """Publishes the URDF, the TF tree of each joint state, and the desired path."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.done = False
        self.exit_code = 0
        self._read_parameters()
        try:
            self.model = RobotModelTransforms.from_file(self.urdf or None)
        except (OSError, ValueError) as exc:
            raise ParameterError("urdf", one_line(exc)) from None
        self.frame = self.model.root_links[0]
        self.states = 0
        self.transforms_sent = 0
        self._marker_sent = False
        self._description_pub = self.create_publisher(String, "robot_description", LATCHED_QOS)
        self._description_pub.publish(String(data=self.model.urdf_text))
        self._marker_pub = self.create_publisher(Marker, "desired_path", LATCHED_QOS)
        tf_class = _tf_message_class()
        self._tf_pub = None
        if tf_class is None:
            self.get_logger().error(
                "no /tf: tf2_msgs is not installed (scripts/quickstart builds "
                "it; a ROS installation has it); publishing the rest"
            )
        else:
            self._tf_pub = self.create_publisher(tf_class, TF_TOPIC, STREAM_QOS)
            self._tf_bytes = _tf_template(tf_class, self.model.parents, self.model.children)
        self._js_sub = self.create_subscription(
            JointState, self.joint_states_topic, guarded(self, self._on_joint_state), STATE_QOS, raw=True
        )
        apply_realtime_priority(self, self.realtime_priority)
        self.get_logger().info(
            f"robot model of {self.urdf or 'the packaged URDF'}: {len(self.model.joints)} joints "
            f"({len(self.model.moving_joints)} moving) on {TF_TOPIC} from "
            f"{self.joint_states_topic} (at most {self.publish_frequency:g} Hz of stamps; 0 = every "
            f"state), root frame {self.frame}"
            + (f"; desired path of {self.experiment_file}" if self.experiment_file else "")
        )

    # -- parameters ---------------------------------------------------------------------------
    def _read_parameters(self) -> None:
        """The node's schema (:class:`~baxter_ctc.nodes.settings.RobotStateNodeParams`), validated once."""
        p = declare_schema(self, RobotStateNodeParams)
        reject_unknown(self)
        self.urdf = p.urdf.strip()
        self.joint_states_topic = p.joint_states_topic
        self.experiment_file = p.experiment_file.strip()
        self.path_points = p.path_points
        self.publish_frequency = p.publish_frequency
        self._throttle = StampThrottle(p.publish_frequency)
        self.realtime_priority = p.realtime_priority
        self._cfg = None
        self._path: DesiredPath | None = None
        if self.experiment_file:
            from ..config import ConfigError, load_experiment

            try:
                self._cfg = load_experiment(self.experiment_file)
                self._path = DesiredPath(self._cfg)  # before any state: see DesiredPath
            except (ConfigError, OSError) as exc:
                raise ParameterError("experiment_file", one_line(exc)) from None

    # -- joint states -------------------------------------------------------------------------
    def _on_joint_state(self, raw: bytes) -> None:
        """One serialized state: its stamp read from the bytes, the whole message decoded only
        for a state that becomes a transform or the path (1 in 5 of the sim's 500 Hz).

        Measured against a lone realtime sim at 500 Hz: the node took 24-26 % of a core when rclpy
        decoded every state, 17-24 % this way."""
        self.states += 1
        stamp_ns = header_stamp_ns(raw)
        admitted = stamp_ns is not None and self._throttle.admit(stamp_ns)
        if stamp_ns is not None and not admitted and (self._marker_sent or self._cfg is None):
            return
        msg = deserialize_message(raw, JointState)
        if len(msg.position) < len(msg.name):
            return  # a state without positions cannot place the links
        if stamp_ns is None:  # not little-endian CDR: the stamp from the decoded message
            stamp = msg.header.stamp
            admitted = self._throttle.admit(stamp.sec * 1_000_000_000 + stamp.nanosec)
        positions = dict(zip(msg.name, msg.position))
        if admitted and self._tf_pub is not None and heard(self._tf_pub):  # FK only for a reader
            self._publish_tf(positions, msg.header.stamp)
            self.transforms_sent += 1
        if not self._marker_sent and self._cfg is not None:
            self._publish_path(positions, msg.header.stamp)

    def _publish_tf(self, positions: dict, stamp: TimeMsg) -> None:
        self._tf_pub.publish(self._tf_bytes.fill(self.model.poses(positions), (stamp.sec, stamp.nanosec)))

    def _publish_path(self, positions: dict, stamp: TimeMsg) -> None:
        names = self._cfg.robot.joint_names
        if any(n not in positions for n in names):
            return
        path = self._path.points([positions[n] for n in names], self.path_points)
        marker = Marker(
            ns="baxter_ctc/desired_path", id=0, type=Marker.LINE_STRIP, action=Marker.ADD, frame_locked=False
        )
        marker.header.frame_id = self.frame
        marker.header.stamp = stamp
        marker.pose.orientation.w = 1.0
        marker.scale.x = MARKER_WIDTH_M
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = MARKER_RGBA
        marker.points = [Point(x=x, y=y, z=z) for x, y, z in path.tolist()]
        self._marker_pub.publish(marker)
        self._marker_sent = True

    def close(self, reason: str) -> None:
        self.get_logger().info(
            f"stopping ({reason}) after {self.states} joint states, {self.transforms_sent} on {TF_TOPIC}"
        )


def _tf_template(tf_class: Any, parents: list[str], children: list[str]) -> PatchedMessage:
    """The serialized TFMessage of this tree, ready to take stamps and poses (checked once)."""
    n = len(children)

    def build(d: list[float], u: list[int]) -> Any:
        msg = tf_class(transforms=[TransformStamped(child_frame_id=c) for c in children])
        for t, parent, pose, stamp in zip(msg.transforms, parents, d, u):
            t.header.frame_id = parent
            t.header.stamp.sec, t.header.stamp.nanosec = stamp
            tr, ro = t.transform.translation, t.transform.rotation
            tr.x, tr.y, tr.z, ro.x, ro.y, ro.z, ro.w = pose
        return msg

    return message_template(build, (n, 7), (n, 2))


def main(args: list[str] | None = None) -> int:
    """Entry point (``robot_state_node``): 0 after a clean stop, 2 for bad parameters."""
    return run_node(NODE_NAME, RobotStateNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
