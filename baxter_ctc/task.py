"""The tracking task: end-effector, constraints and manipulability evaluated together at theta.

Every method asks the same questions at a configuration (where is the end-effector, what are J_e,
A, w_b, w_r and their gradients); :meth:`TrackingTask.evaluate` answers them from one forward
kinematics pass so that none is computed twice; for position tracking under holonomic constraints
(every shipped experiment) that pass is one compiled call, :func:`baxter_ctc.kernels.task_into`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constraints import ConstraintSet, HolonomicConstraint
from .kernels import ALL_GRADIENTS, VALUES, W_B_GRADIENT, manipulability_hessian_3, task_into
from .kinematics import NO_HESSIANS, AttachedFrame, Kinematics, KinematicState
from .manipulability import (
    SINGULAR_W,
    constrained_manipulability,
    constrained_manipulability_and_gradient,
    manipulability,
    manipulability_and_gradient,
)

_GRADIENT_MODES = (True, False, "w_b")
_NO_DA = np.empty((0, 0, 0))  # task_into's "no dA" (values or grad w_b alone)

#: Rows of a 6-D twist kept by the selection S: position-only S = [I3 0], or the full pose.
SELECTIONS: dict[str, tuple[int, ...]] = {"position": (0, 1, 2), "pose": (0, 1, 2, 3, 4, 5)}


@dataclass
class TaskState:
    """Kinematic quantities at one theta; arrays are in F0 axes unless named otherwise."""

    q: np.ndarray
    kin: KinematicState
    p_e: np.ndarray  # end-effector position
    R_e: np.ndarray  # end-effector orientation
    J_e: np.ndarray  # S J_e, selected rows of the world-aligned end-effector Jacobian
    A: np.ndarray  # stacked constraint Jacobian (m x n)
    w_b: float
    w_r: float
    grad_w_b: np.ndarray | None = None
    grad_w_r: np.ndarray | None = None
    dJ_e: np.ndarray | None = None  # (n, rows, n)
    dA: np.ndarray | None = None  # (n, m, n)
    #: point Jacobians (K, 6, n) and Hessians (K, n, 6, n) of F_e, F_b's origin and each F_c, in
    #: that order (:meth:`KinematicState.point_derivatives`), for callers that need more of them
    points_J: np.ndarray | None = None
    points_H: np.ndarray | None = None


class TrackingTask:
    """End-effector F_e tracking under ``constraints`` with manipulability of link ``manipulability_link``."""

    def __init__(
        self,
        kinematics: Kinematics,
        constraints: ConstraintSet | None = None,
        selection: str = "position",
        manipulability_link: int | None = None,
    ):
        if selection not in SELECTIONS:
            raise ValueError(f"selection: expected one of {sorted(SELECTIONS)}, got {selection!r}")
        self.kinematics = kinematics
        self.constraints = constraints or ConstraintSet()
        self.selection = selection
        self.rows = np.array(SELECTIONS[selection])
        self._sel = slice(0, len(self.rows))  # the rows are leading: a view, not a copy
        if manipulability_link is None:
            links = self.constraints.links
            manipulability_link = links[0] if links else 4
        if not 1 <= manipulability_link <= kinematics.n:
            raise ValueError(f"manipulability.link: expected 1..{kinematics.n}, got {manipulability_link}")
        self.b = int(manipulability_link)
        self.frame_b = AttachedFrame(self.b, np.eye(3), np.zeros(3))
        self.n = kinematics.n
        self.m = self.constraints.m
        self._links = tuple([kinematics.end_effector.link, self.b] + self.constraints.links)
        self._offsets = self.constraints.offsets
        self._compiled = self._compiled_layout()
        self._chain = kinematics.chain
        #: task_into's output for a gradient a mode does not hand out: written, never read
        self._discard = np.empty(self.n)

    def _compiled_layout(self) -> tuple | None:
        """The constant arguments of :func:`baxter_ctc.kernels.task_into`, or None where the numpy
        path runs: a pose selection (the w_b kernel takes three rows) or any constraint type other
        than holonomic (pluggable types state their own A and dA)."""
        items = self.constraints.items
        if self.selection != "position" or not all(type(c) is HolonomicConstraint for c in items):
            return None
        ee = self.kinematics.end_effector
        rows, Dl, Da, r0 = [], [np.zeros((0, 3))], [np.zeros((0, 3))], 0
        for c in items:
            link, body, dl, da = c.compiled_rows()
            rows.append((link, int(body), r0, int(da is not None)))
            Dl.append(dl)
            Da.append(np.zeros_like(dl) if da is None else da)
            r0 += dl.shape[0]
        return (
            ee.link,
            np.ascontiguousarray(ee.translation, float),
            np.ascontiguousarray(ee.rotation, float),
            self.b,
            np.array(self._links, dtype=np.int64),
            np.array(self._offsets, dtype=float).reshape(-1, 3),
            np.array(rows, dtype=np.int64).reshape(-1, 4),
            np.ascontiguousarray(np.concatenate(Dl)),
            np.ascontiguousarray(np.concatenate(Da)),
        )

    def evaluate(self, q: np.ndarray, gradients: bool | str = True) -> TaskState:
        """The task at q. ``gradients``: True for grad w_b and grad w_r (with dJ_e and dA), "w_b"
        for grad w_b alone (grad_w_r and dA stay None: a method whose w_r weight is zero skips
        their cost), False for none."""
        if self._compiled is None or gradients not in _GRADIENT_MODES:
            return self.evaluate_state(self.kinematics.state(q), gradients)  # (which refuses a bad mode)
        return self._evaluate_compiled(self.kinematics.unplaced_state(q), gradients, place=True)

    def _points(self, st: KinematicState, p_e: np.ndarray) -> np.ndarray:
        """F_e, the origin of F_b and every constrained point, (K, 3)."""
        P = np.empty((len(self._links), 3))
        P[0] = p_e
        P[1] = st.origin(self.b)
        for k, off in enumerate(self._offsets):
            P[2 + k] = st.point(self._links[2 + k], off)
        return P

    def evaluate_state(self, st: KinematicState, gradients: bool | str = True) -> TaskState:
        if gradients not in _GRADIENT_MODES:
            raise ValueError(f"gradients: expected True, False or 'w_b', got {gradients!r}")
        if self._compiled is not None:
            return self._evaluate_compiled(st, gradients, place=False)
        sel = self._sel
        p_e, R_e = st.pose(self.kinematics.end_effector)
        # F_e, the origin of F_b and every constrained point in one pass.
        J, H = st.point_derivatives(self._links, self._points(st, p_e), hessians=bool(gradients))
        Je, Jb = J[0, sel], J[1, sel, : self.b]
        g_b = g_r = dA = None
        if gradients is True:
            A, dA = self.constraints.jacobian_and_derivative(st, J[2:], H[2:])
            w_b, g_b = manipulability_and_gradient(Jb, H[1, :, sel, : self.b])
            w_r, g_r = constrained_manipulability_and_gradient(Je, H[0, :, sel], A, dA)
        else:
            A = self.constraints.jacobian(st, J[2:])
            w_r = constrained_manipulability(Je, A)
            if gradients:
                w_b, g_b = manipulability_and_gradient(Jb, H[1, :, sel, : self.b])
            else:
                w_b = manipulability(Jb)
        return self._state(st, gradients, p_e, R_e, J, H, A, dA, w_b, g_b, w_r, g_r)

    def _evaluate_compiled(self, st: KinematicState, gradients: bool | str, place: bool) -> TaskState:
        """:meth:`evaluate_state` as one compiled call (the same operations, so the same numbers:
        ``test_task``), with the numpy pseudo-inverse path for w_r where the kernel leaves it;
        ``place``: the call also places st's frames (an unplaced state from :meth:`evaluate`)."""
        empty, n, m, K = np.empty, self.n, self.m, len(self._links)
        if gradients is True:
            mode, H, dA, g_b, g_r = ALL_GRADIENTS, empty((K, n, 6, n)), empty((n, m, n)), empty(n), empty(n)
        elif gradients:
            mode, H, dA, g_b, g_r = W_B_GRADIENT, empty((K, n, 6, n)), _NO_DA, empty(n), self._discard
        else:
            mode, H, dA, g_b, g_r = VALUES, NO_HESSIANS, _NO_DA, self._discard, self._discard
        J, A, p_e, R_e = empty((K, 6, n)), empty((m, n)), empty(3), empty((3, 3))
        layout = self._compiled  # F_e, b, the links, offsets and rows: constants of the task
        w_b, w_r, done = task_into(
            place,
            st.q,
            self._chain,
            st.R,
            st.o,
            st.z,
            *layout,
            mode,
            SINGULAR_W,
            J,
            H,
            A,
            dA,
            p_e,
            R_e,
            g_b,
            g_r,
        )
        if not done:
            Je = J[0, self._sel]
            if gradients is True:
                w_r, g_r = constrained_manipulability_and_gradient(Je, H[0, :, self._sel], A, dA)
            else:
                w_r = constrained_manipulability(Je, A)
        return self._state(st, gradients, p_e, R_e, J, H, A, dA, w_b, g_b, w_r, g_r)

    def _state(
        self,
        st: KinematicState,
        gradients: bool | str,
        p_e,
        R_e,
        J,
        H,
        A,
        dA,
        w_b: float,
        g_b,
        w_r: float,
        g_r,
    ) -> TaskState:
        """What each gradient mode hands out (:meth:`evaluate`), from either path's results: the
        selected rows of J_e and dJ_e as views, grad w_r and dA only with every gradient."""
        sel = self._sel
        if not gradients:
            return TaskState(st.q, st, p_e, R_e, J[0, sel], A, w_b, w_r, points_J=J)
        if gradients is True:
            return TaskState(st.q, st, p_e, R_e, J[0, sel], A, w_b, w_r, g_b, g_r, H[0, :, sel], dA, J, H)
        return TaskState(st.q, st, p_e, R_e, J[0, sel], A, w_b, w_r, g_b, None, H[0, :, sel], None, J, H)

    def w_b_and_gradient(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """w_b and its exact gradient alone: F_b's Jacobian and Hessian, nothing about F_e or A."""
        st = self.kinematics.state(q)
        b = self.b
        J, H = st.point_derivatives((b,), st.origin(b)[None])
        return manipulability_and_gradient(J[0, self._sel, :b], H[0, :, self._sel, :b])

    def w_b_hessian(self, ts: TaskState) -> tuple[float, np.ndarray, np.ndarray]:
        """w_b, its gradient and its exact Hessian at an evaluate with gradients, whose F_b
        Jacobian and Hessian are reused (position-only selection, where the kinematic second
        derivatives are closed form; see :meth:`KinematicState.point_jacobian_second_derivative`,
        compiled: :func:`baxter_ctc.kernels.manipulability_hessian_3`)."""
        if self.selection != "position":
            raise ValueError("the exact w_b Hessian needs selection: position")
        if ts.points_H is None:
            raise ValueError("w_b_hessian needs a TaskState evaluated with gradients")
        return manipulability_hessian_3(ts.points_J[1], ts.points_H[1], ts.kin.z, self.b, SINGULAR_W)

    def constraint_points(self, q_or_state) -> list[np.ndarray]:
        st = q_or_state if isinstance(q_or_state, KinematicState) else self.kinematics.state(q_or_state)
        return self.constraints.points(st)
