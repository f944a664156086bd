"""Holonomic constraints on a point of the arm: D V_c = v_d(t) (thesis Section 2.4).

A constraint fixes some directions of the velocity twist V_c of a frame F_c carried by link F_b,
at an offset r_bc from F_b and parallel to it. Each row of D is a unit direction: the first three
columns select a displacement, the last three a rotation. Rows are read in F_c's own axes
(``frame: body``, the thesis' choice) or in F0's (``frame: world``).

The constraint Jacobian is A = D Phi_cb J_b over joints 1..b; we build it as
A = D blockdiag(R_c^T, R_c^T) J_c with J_c the world-aligned Jacobian of the point, which is the
same matrix and gives dA/dtheta in closed form from the kinematic Hessian.

Scleronomic: v_d constant (thesis: 0). Rheonomic: v_d(t) varies (thesis: 0.01 sin t m/s).
Several constraints stack their rows: adding one is adding equations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np

from .kinematics import AttachedFrame, KinematicState, cross


class Signal(Protocol):
    """A (vector) function of time with its derivative, e.g. v_d(t)."""

    def value(self, t: float) -> np.ndarray: ...


class ConstantSignal:
    def __init__(self, value: Sequence[float] | float):
        self._v = np.atleast_1d(np.asarray(value, dtype=float))

    def value(self, t: float) -> np.ndarray:
        return self._v.copy()

    def derivative(self, t: float) -> np.ndarray:
        return np.zeros_like(self._v)


@dataclass
class HolonomicConstraint:
    """D V_c = v_d(t) for F_c at ``offset`` (r_bc, metres, in F_b) on link ``link`` (b, 1-based)."""

    link: int
    offset: np.ndarray
    D: np.ndarray
    frame: str = "body"
    v_d: Signal = field(default_factory=lambda: ConstantSignal(0.0))
    #: k_c (1/s): position-level feedback. v_d is corrected by -k_c times the accumulated drift so
    #: that F_c returns to the surface it started on instead of only keeping its velocity right.
    feedback_gain: float = 0.0
    name: str = "c0"

    def __post_init__(self) -> None:
        self.offset = np.asarray(self.offset, dtype=float).reshape(3)
        D = np.atleast_2d(np.asarray(self.D, dtype=float))
        if D.shape[1] != 6:
            raise ValueError(f"constraints.{self.name}.D: each row needs 6 entries, got {D.shape[1]}")
        norms = np.linalg.norm(D, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-9):
            raise ValueError(f"constraints.{self.name}.D: rows must be unit vectors, norms {norms.tolist()}")
        if np.linalg.matrix_rank(D) < D.shape[0]:
            raise ValueError(f"constraints.{self.name}.D: rows are linearly dependent")
        m = D.shape[0]
        if not (m < 6 and m < self.link):
            raise ValueError(f"constraints.{self.name}.D: {m} rows need m < b = {self.link} and m < 6")
        if self.frame not in ("body", "world"):
            raise ValueError(f"constraints.{self.name}.frame: expected 'body' or 'world', got {self.frame!r}")
        self.D = D
        self.m = m
        self.attached = AttachedFrame(self.link, np.eye(3), self.offset)

    def point(self, st: KinematicState) -> np.ndarray:
        """Position of F_c in F0."""
        return st.point(self.link, self.offset)

    def _frame_rotation(self, st: KinematicState) -> np.ndarray:
        return st.R[self.link - 1] if self.frame == "body" else np.eye(3)

    def jacobian(self, st: KinematicState, J: np.ndarray | None = None) -> np.ndarray:
        """A (m x n); zero columns past b. J: F_c's point Jacobian, if the caller has it."""
        if J is None:
            J = st.point_jacobian(self.link, self.point(st))
        Rt = self._frame_rotation(st).T
        return self.D[:, :3] @ (Rt @ J[:3]) + self.D[:, 3:] @ (Rt @ J[3:])

    def jacobian_and_derivative(self, st: KinematicState, J: np.ndarray | None = None,
                                H: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A and dA/dtheta_i stacked as (n, m, n); J and H, F_c's point Jacobian and Hessian, when
        the caller has them already (:meth:`KinematicState.point_derivatives`)."""
        if J is None or H is None:
            p = self.point(st)
            J = st.point_jacobian(self.link, p)
            H = st.point_hessian(self.link, p, J)
        Rt = self._frame_rotation(st).T
        DRl = self.D[:, :3] @ Rt          # rows of D in F0 axes: d_r
        DRa = self.D[:, 3:] @ Rt
        A = DRl @ J[:3] + DRa @ J[3:]
        dA = DRl @ H[:, :3, :] + DRa @ H[:, 3:, :]        # (m,3) @ (n,3,n) -> (n,m,n)
        if self.frame == "body":
            # The rows turn with F_c: d(d_r)/dtheta_i = z_i x d_r for i <= b, which adds
            # (z_i x d_r) . x = z_i . (d_r x x) to dA_i for every column x of J.
            k = self.link
            m, n = A.shape
            W = cross(DRl[:, None, :], J[:3].T) + cross(DRa[:, None, :], J[3:].T)   # (m, n, 3)
            dA[:k] += (st.z[:k] @ W.reshape(m * n, 3).T).reshape(k, m, n)
        return A, dA


class ConstraintSet:
    """Several holonomic constraints stacked: A = [A_1; A_2; ...], v_d = [v_d1; v_d2; ...]."""

    def __init__(self, constraints: Sequence[HolonomicConstraint] = ()):
        self.items = list(constraints)
        self.m = sum(c.m for c in self.items)
        self.gains = np.concatenate([np.full(c.m, c.feedback_gain) for c in self.items]) if self.items else np.zeros(0)
        # A scleronomic set (every v_d constant) is evaluated once, not at every call.
        self._constant_v_d = (self._stack_v_d(0.0) if all(getattr(c.v_d, "is_constant", False)
                                                          for c in self.items) else None)

    def __len__(self) -> int:
        return len(self.items)

    def __bool__(self) -> bool:
        return bool(self.items)

    def _stack_v_d(self, t: float) -> np.ndarray:
        if not self.items:
            return np.zeros(0)
        return np.concatenate([np.broadcast_to(c.v_d.value(t), (c.m,)) for c in self.items])

    def v_d(self, t: float) -> np.ndarray:
        if self._constant_v_d is not None:
            return self._constant_v_d.copy()
        return self._stack_v_d(t)

    def jacobian(self, st: KinematicState, J: np.ndarray | None = None) -> np.ndarray:
        if not self.items:
            return np.zeros((0, st.n))
        if J is None:
            return np.vstack([c.jacobian(st) for c in self.items])
        return np.vstack([c.jacobian(st, J[i]) for i, c in enumerate(self.items)])

    def jacobian_and_derivative(self, st: KinematicState, J: np.ndarray | None = None,
                                H: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Stacked A and dA; J (k, 6, n) and H (k, n, 6, n) optionally hold each item's point
        Jacobian and Hessian, in order."""
        if not self.items:
            return np.zeros((0, st.n)), np.zeros((st.n, 0, st.n))
        if J is None or H is None:
            parts = [c.jacobian_and_derivative(st) for c in self.items]
        else:
            parts = [c.jacobian_and_derivative(st, J[i], H[i]) for i, c in enumerate(self.items)]
        if len(parts) == 1:
            return parts[0]
        return np.vstack([a for a, _ in parts]), np.concatenate([d for _, d in parts], axis=1)

    def points(self, st: KinematicState) -> list[np.ndarray]:
        return [c.point(st) for c in self.items]

    @property
    def links(self) -> list[int]:
        return [c.link for c in self.items]

    @property
    def has_feedback(self) -> bool:
        return bool(np.any(self.gains > 0))


def drift_increment(A_prev: np.ndarray, A_now: np.ndarray, dq: np.ndarray, vd_prev: np.ndarray,
                    vd_now: np.ndarray, dt: float) -> np.ndarray:
    """Growth of the drift, the integral of (A theta_dot - v_d) dt, between two samples.

    Trapezoid rule on both terms: (A_prev + A_now)/2 (theta_now - theta_prev) - dt (v_prev + v_now)/2,
    second-order accurate and built from the samples' own A, so no extra kinematics is needed.
    The controller (for feedback) and the metrics (for reports) use this same estimate.
    """
    return 0.5 * (A_prev + A_now) @ dq - 0.5 * dt * (vd_prev + vd_now)


def null_space_basis(A: np.ndarray, n: int | None = None, tol: float = 1e-10) -> np.ndarray:
    """N_A: orthonormal columns spanning ker A (n x (n - rank A)), from the SVD."""
    if A.shape[0] == 0:
        return np.eye(A.shape[1] if n is None else n)
    _, s, Vt = np.linalg.svd(A)
    rank = int(np.sum(s > tol * max(1.0, s[0])))
    return Vt[rank:].T.copy()
