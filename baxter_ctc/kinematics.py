"""Forward kinematics, geometric Jacobians and their derivatives for a serial revolute chain.

Pinocchio reads the URDF; the joint frames F_1 .. F_n are then placed by one compiled pass over
its fixed joint placements (:func:`baxter_ctc.kernels.forward_kinematics_into`), straight into the
state's arrays. Pinocchio's own pass costs about 1 us from Python, but copying its n placements
out cost 3 us more; the compiled pass needs no copy, and in the task's one compiled call
(:meth:`baxter_ctc.task.TrackingTask.evaluate`) no call of its own. Every Jacobian here is then
built from the joint origins o_j and axes z_j in F0,
v_j = z_j x (p - o_j), which also gives the kinematic Hessian in closed form, so the
manipulability gradients are exact rather than finite differences.

Conventions (thesis Chapter 2):
- F0 = ``base``; F_i is the child link of joint i; joint indices are 1-based in the public API
  (``link=4`` is F_4 = right_lower_elbow), 0-based in arrays.
- A "world-aligned" Jacobian J = [J_v; J_w] maps theta_dot to the linear velocity of a point and
  the angular velocity of its link, both in F0 axes. The body Jacobian of the thesis is
  blockdiag(R^T, R^T) J, and the adjoint Phi (2.40) moves body twists between frames of one link.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .kernels import forward_kinematics_into, point_derivatives_into
from .model import RIGHT_ARM_JOINTS, RIGHT_ARM_LINKS, JointLimits, build_pinocchio_model, read_limits

_empty = np.empty
_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis, with broadcasting: (a_(i+1) b_(i+2) - a_(i+2) b_(i+1))_i by cyclic
    index shifts. On the small arrays of a 7-joint chain numpy's cost is per call, not per
    element; four takes and three products are a sixth of np.cross's time."""
    return a.take(_NEXT, -1) * b.take(_PREV, -1) - a.take(_PREV, -1) * b.take(_NEXT, -1)


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x, the cross-product matrix."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def adjoint(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Phi of (2.40): maps a body twist [v; w] of frame a to frame b of the same link.

    R = R_ab and p = r_ab (origin of b in a's axes). V_b = Phi V_a with
    Phi = [[R^T, -R^T [p]x], [0, R^T]].
    """
    Rt = R.T
    out = np.zeros((6, 6))
    out[:3, :3] = Rt
    out[:3, 3:] = -Rt @ skew(p)
    out[3:, 3:] = Rt
    return out


#: point_derivatives_into's "Jacobians only" (also the task's compiled call)
NO_HESSIANS = np.empty((0, 1, 1, 1))
_LINK_ARRAYS: dict[tuple[int, ...], np.ndarray] = {}


def _link_array(links: tuple[int, ...]) -> np.ndarray:
    """The links as the int64 array the kernel takes, built once per tuple."""
    arr = _LINK_ARRAYS.get(links)
    if arr is None:
        arr = _LINK_ARRAYS[links] = np.array(links, dtype=np.int64)
    return arr


_SECOND: dict[int, tuple[np.ndarray, ...]] = {}


def _second_derivative_indices(k: int) -> tuple[np.ndarray, ...]:
    """Index arrays over (i, j, c) for point_jacobian_second_derivative, built once per k."""
    idx = _SECOND.get(k)
    if idx is None:
        i, j, c = np.ogrid[:k, :k, :k]
        a, b = np.minimum(i, c), np.maximum(i, c)
        j = np.broadcast_to(j, (k, k, k))
        idx = (
            np.broadcast_to(a, (k, k, k)),
            np.broadcast_to(b, (k, k, k)),
            np.minimum(j, b),
            np.maximum(j, b),
            j,
            (j < a)[..., None].astype(float),
        )
        _SECOND[k] = idx
    return idx


class RobotModelError(ValueError):
    """A robot setting the URDF cannot meet. ``setting`` names it (``urdf``, ``joint_names`` or
    ``end_effector``, as in the experiment's ``robot`` section), so that the caller's one-line
    error points at what to change rather than at a traceback."""

    def __init__(self, setting: str, problem: str) -> None:
        super().__init__(" ".join(problem.split()))
        self.setting = setting


@dataclass(frozen=True)
class AttachedFrame:
    """A frame rigidly attached to link F_k (k = 1..n), at offset (R_off, p_off) from F_k."""

    link: int
    rotation: np.ndarray
    translation: np.ndarray


class KinematicState:
    """Everything kinematic at one configuration theta, computed once and shared by all queries."""

    __slots__ = ("q", "n", "R", "o", "z")

    def __init__(self, q: np.ndarray, R: np.ndarray, o: np.ndarray, z: np.ndarray | None = None):
        self.q = q
        self.n = q.shape[0]
        self.R = R  # (n, 3, 3) orientation of F_i in F0
        self.o = o  # (n, 3) origin of F_i in F0
        self.z = R[:, :, 2] if z is None else z  # (n, 3) joint axes (URDF axis 0 0 1)

    # -- placements ---------------------------------------------------------------------------
    def rotation(self, link: int) -> np.ndarray:
        return self.R[link - 1]

    def origin(self, link: int) -> np.ndarray:
        return self.o[link - 1]

    def pose(self, frame: AttachedFrame) -> tuple[np.ndarray, np.ndarray]:
        """(position, rotation) of an attached frame in F0."""
        k = frame.link - 1
        Rk = self.R[k]
        return self.o[k] + Rk @ frame.translation, Rk @ frame.rotation

    def point(self, link: int, offset: np.ndarray) -> np.ndarray:
        k = link - 1
        return self.o[k] + self.R[k] @ offset

    # -- Jacobians ----------------------------------------------------------------------------
    def point_jacobian(self, link: int, p: np.ndarray) -> np.ndarray:
        """6 x n world-aligned Jacobian of point p (in F0) fixed to F_link; zero past ``link``."""
        return self.point_derivatives((link,), np.asarray(p, dtype=float)[None], hessians=False)[0][0]

    def point_hessian(self, link: int, p: np.ndarray, J: np.ndarray | None = None) -> np.ndarray:
        """dJ/dtheta_i for the Jacobian of :meth:`point_jacobian`, shape (n, 6, n): H[i] = dJ/dtheta_i.

        For revolute joints the column derivatives are closed-form: with v_j = z_j x (p - o_j),
        d v_j / d theta_i = z_min(i,j) x v_max(i,j) and d z_j / d theta_i = z_i x z_j for i < j.
        """
        return self.point_derivatives((link,), np.asarray(p, dtype=float)[None])[1][0]

    def point_jacobian_second_derivative(
        self, link: int, p: np.ndarray, J: np.ndarray | None = None
    ) -> np.ndarray:
        """d^2 J_v / dtheta_i dtheta_j of the linear rows of :meth:`point_jacobian`, (n, n, 3, n).

        Differentiating d v_c / d theta_i = z_a x v_b (a = min(i, c), b = max(i, c)) once more:
        d/d theta_j (z_a x v_b) = [j < a] (z_j x z_a) x v_b + z_a x (z_min(j,b) x v_max(j,b)),
        closed form again, which makes the Hessian of w_b exact (QP's objective model).
        """
        if J is None:
            J = self.point_jacobian(link, p)
        n, k = self.n, link
        z = self.z[:k]
        v = J[:3, :k].T  # (k, 3)
        C1 = cross(z[:, None, :], v[None, :, :])  # z_x x v_y
        ZZ = cross(z[:, None, :], z[None, :, :])  # z_x x z_y
        a, b, jb_lo, jb_hi, j, j_before_a = _second_derivative_indices(k)
        inner = C1[jb_lo, jb_hi]  # d v_b / d theta_j, (k, k, k, 3)
        out = cross(z[a], inner) + cross(ZZ[j, a], v[b]) * j_before_a
        T = np.zeros((n, n, 3, n))
        T[:k, :k, :, :k] = out.transpose(0, 1, 3, 2)
        return T

    def point_derivatives(
        self, links: Sequence[int], points: np.ndarray, hessians: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Jacobians (K, 6, n) and Hessians (K, n, 6, n) of K points at once, point k fixed to
        F_links[k]: one compiled loop (:func:`baxter_ctc.kernels.point_derivatives_into`).

        The linear Hessian rows are z_i x v_kj for i <= j and z_j x v_ki for i > j; the angular
        ones z_i x z_j for i < j, the same for every point up to its link.
        """
        n = self.n
        K = len(links)
        J = np.empty((K, 6, n))
        H = np.empty((K, n, 6, n)) if hessians else NO_HESSIANS
        point_derivatives_into(self.z, self.o, points, _link_array(tuple(links)), J, H)
        return J, (H if hessians else None)

    def frame_jacobian(self, frame: AttachedFrame) -> np.ndarray:
        p, _ = self.pose(frame)
        return self.point_jacobian(frame.link, p)

    def body_jacobian(self, frame: AttachedFrame) -> np.ndarray:
        """The thesis' body Jacobian: twist of the frame in its own axes."""
        p, R = self.pose(frame)
        J = self.point_jacobian(frame.link, p)
        return np.vstack((R.T @ J[:3], R.T @ J[3:]))


def _chain_model(urdf_path: str | os.PathLike | None, joints: tuple[str, ...]):
    """Pinocchio's model of the URDF, checked to be the serial chain of revolute joints ``joints``
    in order (the Jacobians take each joint's axis as its frame's z)."""
    if urdf_path and not os.path.isfile(urdf_path):
        raise RobotModelError("urdf", f"no such file: {os.fspath(urdf_path)}")
    try:
        model = build_pinocchio_model(urdf_path)
    except (RuntimeError, ValueError) as exc:
        raise RobotModelError("urdf", str(exc)) from None
    unknown = [j for j in joints if not model.existJointName(j)]
    if unknown:
        raise RobotModelError("joint_names", f"no joint named {', '.join(map(repr, unknown))} in the URDF")
    n = len(joints)
    if model.nq != n:
        raise RobotModelError("urdf", f"the URDF has {model.nq} joints, expected the {n} of {list(joints)}")
    if [model.getJointId(j) for j in joints] != list(range(1, n + 1)):
        raise RobotModelError("joint_names", "the chain joints must be the URDF's movable joints in order")
    for j in range(1, n + 1):
        if model.joints[j].shortname() != "JointModelRZ":
            raise RobotModelError(
                "urdf", f"joint {model.names[j]!r}: expected a revolute joint about its z axis"
            )
        if model.parents[j] != j - 1:
            raise RobotModelError(
                "urdf", f"joint {model.names[j]!r}: expected the chain's previous joint as parent"
            )
    return model


class Kinematics:
    """Kinematics of one arm chain of the URDF (default: Baxter's right arm to ``right_gripper``)."""

    def __init__(
        self,
        urdf_path: str | os.PathLike | None = None,
        joints: Sequence[str] = RIGHT_ARM_JOINTS,
        links: Sequence[str] = RIGHT_ARM_LINKS,
        end_effector: str = "right_gripper",
    ):
        import pinocchio as pin

        self._pin = pin
        self.joint_names = tuple(joints)
        self.link_names = tuple(links)
        self.n = len(joints)
        self.model = _chain_model(urdf_path, self.joint_names)
        try:
            self.limits: JointLimits = read_limits(urdf_path, joints)
        except ValueError as exc:
            raise RobotModelError("joint_names", str(exc)) from None
        try:
            self.end_effector = self.attached_frame(end_effector)
        except ValueError as exc:
            raise RobotModelError("end_effector", str(exc)) from None
        #: each joint's fixed placement in its parent's frame, (rotation row-major, translation)
        self._chain = np.array(
            [
                np.concatenate((X.rotation.ravel(), X.translation))
                for X in self.model.jointPlacements[1 : self.n + 1]  # _chain_model: joints 1..n
            ]
        )

    def attached_frame(self, name: str, offset: Sequence[float] = (0.0, 0.0, 0.0)) -> AttachedFrame:
        """Resolve a URDF link name (or F_k as an int) to (k, fixed offset), plus an extra offset."""
        pin = self._pin
        off = np.asarray(offset, dtype=float)
        if isinstance(name, (int, np.integer)):
            k = int(name)
            if not 1 <= k <= self.n:
                raise ValueError(f"link index {k} out of range 1..{self.n}")
            return AttachedFrame(k, np.eye(3), off)
        if not self.model.existFrame(name, pin.FrameType.BODY):
            raise ValueError(f"no link named {name!r} in the URDF")
        f = self.model.frames[self.model.getFrameId(name, pin.FrameType.BODY)]
        k = int(f.parentJoint)
        if k < 1:
            raise ValueError(f"link {name!r} does not move with the arm")
        R, p = f.placement.rotation.copy(), f.placement.translation.copy()
        return AttachedFrame(k, R, p + R @ off)

    def state(self, q: np.ndarray) -> KinematicState:
        """Place every joint frame at q (rad, chain order): one compiled pass
        (:func:`baxter_ctc.kernels.forward_kinematics_into`) into the state's own arrays."""
        st = self.unplaced_state(q)
        forward_kinematics_into(st.q, self._chain, st.R, st.o, st.z)
        return st

    def unplaced_state(self, q: np.ndarray) -> KinematicState:
        """The state of q with its arrays allocated but not filled, for a compiled caller that
        places the frames itself (TrackingTask.evaluate, with ``chain``); q is checked here.

        q is always copied into a fresh float array: a read-only or strided one (a node's angles
        are ``np.frombuffer`` views of the message) would make numba compile the kernels again for
        that layout, 16 s in the first control period, and the state then owns its q as well."""
        q = np.array(q, dtype=float)
        n = self.n
        if q.shape != (n,):
            raise ValueError(f"expected {n} joint angles, got shape {q.shape}")
        return KinematicState(q, _empty((n, 3, 3)), _empty((n, 3)), _empty((n, 3)))

    @property
    def chain(self) -> np.ndarray:
        """Each joint's fixed placement in its parent's frame, (n, 12): rotation row-major, then
        translation (forward_kinematics_into's C)."""
        return self._chain

    def end_effector_position(self, q: np.ndarray) -> np.ndarray:
        return self.state(q).pose(self.end_effector)[0]
