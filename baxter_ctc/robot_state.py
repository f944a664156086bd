"""The robot model for viewers: URDF joint tree -> one transform per joint, and the desired path.

RViz and Foxglove draw the arm from ``/robot_description`` (the URDF text) and ``/tf`` (one
parent -> child transform per URDF joint, what robot_state_publisher sends). This module computes
those transforms from the joint angles theta_1 .. theta_7 the sim reports, with no ROS import, so
the node that publishes them stays a thin adapter and a test can check the chain against the
kinematics of the controller (F0 = ``base`` to F_7 = ``right_wrist``).

Per joint the transform is the URDF origin (xyz, rpy) followed by a rotation of theta about the
joint axis (revolute, continuous), a translation of theta along it (prismatic) or nothing
(fixed). Joints the state does not name keep 0, as robot_state_publisher does.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .model import default_urdf

MOVING_TYPES = ("revolute", "continuous", "prismatic")
SUPPORTED_TYPES = (*MOVING_TYPES, "fixed")


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll), the URDF's fixed-axis rpy convention."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a b of (x, y, z, w) quaternions, over the last axis (broadcasts)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def rotation_matrix(quaternion: Sequence[float]) -> np.ndarray:
    """3x3 rotation of a unit (x, y, z, w) quaternion."""
    x, y, z, w = quaternion
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: the fixed origin from parent to child link, and how it moves."""

    name: str
    type: str
    parent: str
    child: str
    xyz: np.ndarray  # origin translation in the parent link (m)
    quaternion: np.ndarray  # origin rotation, (x, y, z, w)
    axis: np.ndarray  # unit axis in the child frame


def _floats(text: str | None, default: Sequence[float], where: str) -> np.ndarray:
    if text is None:
        return np.asarray(default, dtype=float)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise ValueError(f"{where}: expected 3 numbers, got {text!r}") from None
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise ValueError(f"{where}: expected 3 finite numbers, got {text!r}")
    return values


def parse_joints(urdf_text: str, source: str = "URDF") -> list[UrdfJoint]:
    """Every joint of a URDF, parents before children (the order a TF tree is built in)."""
    root = ET.fromstring(urdf_text)
    joints = []
    for el in root.iter("joint"):
        name = el.get("name", "")
        kind = el.get("type", "")
        if kind not in SUPPORTED_TYPES:
            raise ValueError(
                f"{source}: joint {name!r} has type {kind!r}; supported: {', '.join(SUPPORTED_TYPES)}"
            )
        parent, child, origin = el.find("parent"), el.find("child"), el.find("origin")
        if parent is None or child is None:
            raise ValueError(f"{source}: joint {name!r} lacks a parent or child link")
        xyz = _floats(
            origin.get("xyz") if origin is not None else None,
            (0, 0, 0),
            f"{source}: joint {name!r} origin xyz",
        )
        rpy = _floats(
            origin.get("rpy") if origin is not None else None,
            (0, 0, 0),
            f"{source}: joint {name!r} origin rpy",
        )
        axis_el = el.find("axis")
        axis = _floats(
            axis_el.get("xyz") if axis_el is not None else None, (1, 0, 0), f"{source}: joint {name!r} axis"
        )
        norm = float(np.linalg.norm(axis))
        if kind in MOVING_TYPES and norm == 0.0:
            raise ValueError(f"{source}: joint {name!r} has a zero axis")
        joints.append(
            UrdfJoint(
                name,
                kind,
                parent.get("link", ""),
                child.get("link", ""),
                xyz,
                quaternion_from_rpy(*rpy),
                axis / (norm or 1.0),
            )
        )
    return _parents_first(joints, source)


def _parents_first(joints: list[UrdfJoint], source: str) -> list[UrdfJoint]:
    by_child = {j.child: j for j in joints}
    if len(by_child) != len(joints):
        raise ValueError(f"{source}: a link is the child of two joints")
    order: list[UrdfJoint] = []
    placed: set[str] = set()

    def place(joint: UrdfJoint, depth: int) -> None:
        if joint.name in placed:
            return
        if depth > len(joints):
            raise ValueError(f"{source}: the joints form a loop at {joint.name!r}")
        parent_joint = by_child.get(joint.parent)
        if parent_joint is not None:
            place(parent_joint, depth + 1)
        placed.add(joint.name)
        order.append(joint)

    for joint in joints:
        place(joint, 0)
    return order


class RobotModelTransforms:
    """Transforms of every URDF joint for given joint positions (robot_state_publisher's job).

    The fixed parts are computed once; a call costs one vectorised quaternion product for the
    moving joints, so it keeps up with a 1 kHz state stream.
    """

    def __init__(self, urdf_text: str, source: str = "URDF") -> None:
        self.urdf_text = urdf_text
        self.joints = parse_joints(urdf_text, source)
        self.parents = [j.parent for j in self.joints]
        self.children = [j.child for j in self.joints]
        self._translation = np.array([j.xyz for j in self.joints]).reshape(-1, 3)
        self._rotation = np.array([j.quaternion for j in self.joints]).reshape(-1, 4)
        self._revolute = [i for i, j in enumerate(self.joints) if j.type in ("revolute", "continuous")]
        self._prismatic = [i for i, j in enumerate(self.joints) if j.type == "prismatic"]
        self.moving_joints = tuple(self.joints[i].name for i in self._revolute + self._prismatic)
        self._axes = np.array([j.axis for j in self.joints]).reshape(-1, 3)
        self._revolute_names = [self.joints[i].name for i in self._revolute]
        # q_origin (x) [a sin(theta/2), cos(theta/2)] = sin(theta/2) U + cos(theta/2) V, with U and V
        # fixed per joint: the rotation of a revolute joint costs two products per state.
        idx = self._revolute
        n_rev = len(idx)
        self._U = quaternion_multiply(self._rotation[idx], np.c_[self._axes[idx], np.zeros(n_rev)])
        self._V = quaternion_multiply(self._rotation[idx], np.tile([0.0, 0.0, 0.0, 1.0], (n_rev, 1)))
        self._fixed_poses = np.concatenate([self._translation, self._rotation], axis=1)

    @classmethod
    def from_file(cls, path: str | Path | None = None) -> RobotModelTransforms:
        """The packaged models/baxter.urdf when ``path`` is None or ''."""
        p = Path(path) if path else default_urdf()
        return cls(p.read_text(encoding="utf-8"), str(p))

    @property
    def root_links(self) -> list[str]:
        """Links that are nobody's child: the TF roots (``base`` for Baxter)."""
        children = set(self.children)
        return sorted({p for p in self.parents if p not in children})

    def poses(self, positions: Mapping[str, float]) -> np.ndarray:
        """(J, 7) rows [x, y, z, qx, qy, qz, qw], parent -> child, in joint order."""
        out = self._fixed_poses.copy()
        if self._revolute:
            get = positions.get
            half = 0.5 * np.fromiter(
                (get(n, 0.0) for n in self._revolute_names), float, len(self._revolute_names)
            )
            out[self._revolute, 3:] = np.sin(half)[:, None] * self._U + np.cos(half)[:, None] * self._V
        for i in self._prismatic:
            d = float(positions.get(self.joints[i].name, 0.0))
            out[i, :3] += rotation_matrix(self._rotation[i]) @ (self._axes[i] * d)
        return out

    def transforms(self, positions: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """(translations (J, 3), quaternions (J, 4) x y z w), parent -> child, in joint order."""
        p = self.poses(positions)
        return p[:, :3], p[:, 3:]

    def link_poses(self, positions: Mapping[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Pose of every link in its root frame: (position, rotation matrix), composed along /tf."""
        t, r = self.transforms(positions)
        poses = {root: (np.zeros(3), np.eye(3)) for root in self.root_links}
        for i, joint in enumerate(self.joints):
            p_parent, R_parent = poses[joint.parent]
            poses[joint.child] = (p_parent + R_parent @ t[i], R_parent @ rotation_matrix(r[i]))
        return poses


class StampThrottle:
    """Which joint states become transforms: about one per ``1 / frequency`` of their stamps.

    robot_state_publisher's ``publish_frequency`` idea: viewers need no 500 Hz or 1 kHz /tf,
    and a robot-model node that composed every state fell behind on a loaded 2-core machine
    (20 % of the states lost in one CI run). A state is admitted when it is the first of a
    new cell k = floor(t / period) of the stamp grid, so fast sources are thinned to one per
    period, on the same states whoever watches (the node, or a test over the bag), and
    lockstep runs publish the same states every time. It is also admitted when it comes at
    least ``period - 0.45 gap`` after the last admitted one (gap: the stamp step from the
    state before), so a source at about the frequency (the real Baxter's 100 Hz, with jitter
    that puts two stamps in one cell) loses nothing. ``frequency`` 0 passes every state.
    """

    def __init__(self, frequency: float) -> None:
        self.period_ns = int(round(1e9 / frequency)) if frequency > 0 else 0
        self._admitted: int | None = None
        self._previous: int | None = None

    def admit(self, stamp_ns: int) -> bool:
        """True if this state's transforms go out (always after a stamp that went back)."""
        previous, self._previous = self._previous, stamp_ns
        last = self._admitted
        admit = (
            self.period_ns == 0
            or last is None  # the first state (then previous is None too)
            or stamp_ns < previous
            or stamp_ns // self.period_ns != last // self.period_ns
            or stamp_ns - last >= self.period_ns - 0.45 * (stamp_ns - previous)
        )
        if admit:
            self._admitted = stamp_ns
        return admit


class DesiredPath:
    """p_d(t) of one experiment, anchored like the controller: p_d(0) = FK(theta(0)).

    Built before the first joint state arrives: building the task loads the compiled kinematics
    and the trajectory modules, 1.0-1.4 s measured here. Done in robot_state_node's first state
    callback, that stalled the node, and with it its DDS threads at the same SCHED_FIFO priority,
    long enough for the sim's writer to drop ~0.5 s of states meant for it: a hole in /tf.
    """

    def __init__(self, cfg) -> None:
        from .controller import build_task
        from .trajectories import make_trajectory

        self.cfg = cfg
        self._task = build_task(cfg)
        self._make_trajectory = make_trajectory
        self.points(np.zeros(len(cfg.robot.joint_names)), 2)  # the first call compiles or loads

    def points(self, q0: Sequence[float], max_points: int = 2000) -> np.ndarray:
        """(N, 3) points of p_d in F0 for an arm at ``q0``, at most ``max_points``, evenly spaced
        in time; the node sends them as a line strip so a viewer shows where the hand should go."""
        p0 = self._task.kinematics.end_effector_position(np.asarray(q0, dtype=float))
        trajectory = self._make_trajectory(self.cfg.trajectory, p0)
        n = max(2, int(max_points))
        t = np.linspace(0.0, float(self.cfg.experiment.duration), n)
        return np.asarray(trajectory.position(t), dtype=float).reshape(n, 3)


class PatchedMessage:
    """Serialized bytes of one message whose numeric fields are rewritten in place per sample.

    Converting a TFMessage of 14 transforms from Python objects costs ~0.2 ms here, more than
    the state period at 1 kHz. Its CDR layout is fixed once the frame names are, so the node
    serializes a template once, with a distinct sentinel in every field it will change, and
    :func:`find_fields` locates each sentinel. Filling is then two numpy scatters.
    """

    def __init__(self, template: bytes, double_offsets: np.ndarray, uint32_offsets: np.ndarray) -> None:
        self.template = bytes(template)
        self._buffer = bytearray(self.template)
        self._doubles, self._d_index = self._view(double_offsets, "<f8")
        self._uints, self._u_index = self._view(uint32_offsets, "<u4")

    def _view(self, offsets: np.ndarray, dtype: str) -> tuple[np.ndarray, np.ndarray]:
        offsets = np.asarray(offsets, dtype=np.int64)
        size = np.dtype(dtype).itemsize
        shift = int(offsets.flat[0]) % size if offsets.size else 0
        if offsets.size and np.any(offsets % size != shift):
            raise ValueError(f"{dtype} fields are not equally aligned in the serialized message")
        count = (len(self._buffer) - shift) // size
        view = np.frombuffer(self._buffer, dtype=dtype, offset=shift, count=count)
        return view, (offsets - shift) // size

    def fill(self, doubles: np.ndarray, uint32s: np.ndarray) -> bytes:
        """The message with the fields set (same shapes as the offsets given), as new bytes."""
        self._doubles[self._d_index] = doubles
        self._uints[self._u_index] = uint32s
        return bytes(self._buffer)


def find_fields(
    template: bytes,
    doubles: np.ndarray,
    uint32s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Byte offsets of each sentinel value in a little-endian CDR template (each must occur once)."""
    if len(template) < 4 or template[1] != 1:
        raise ValueError("not a little-endian CDR message")
    out = []
    for values, fmt in ((doubles, "<f8"), (uint32s, "<u4")):
        flat = np.asarray(values, dtype=fmt).ravel()
        offsets = []
        for v in flat:
            pattern = v.tobytes()
            where = template.find(pattern)
            if where < 0 or template.find(pattern, where + 1) >= 0:
                raise ValueError(f"sentinel {v!r} is not unique in the serialized message")
            offsets.append(where)
        out.append(np.array(offsets, dtype=np.int64).reshape(np.shape(values)))
    return out[0], out[1]
