"""Constraints on the arm's velocity, A(theta) theta_dot = v_d(t), as small pluggable objects.

Every constraint type is a :class:`Constraint`: it has m rows, a desired velocity v_d(t), and
returns its Jacobian A (m x n) and dA/dtheta; the task stacks them (:class:`ConstraintSet`).
A type that constrains points of the arm names them (:meth:`Constraint.points`): the task
computes the Jacobians and Hessians of every constraint's points in one batched pass and hands
each constraint its own. Types register with :func:`register_constraint`; modules in the
``baxter_ctc.constraint_types`` package are found by :func:`constraint_types`, so a new type is
one file there (its class, its config section) plus its test.

The ``holonomic`` type (thesis Section 2.4) fixes some directions of the velocity twist V_c of a
frame F_c carried by link F_b, at an offset r_bc from F_b and parallel to it: D V_c = v_d(t). Each
row of D is a unit direction: the first three columns select a displacement, the last three a
rotation. Rows are read in F_c's own axes (``frame: body``, the thesis' choice) or in F0's
(``frame: world``). Its Jacobian is A = D Phi_cb J_b over joints 1..b; we build it as
A = D blockdiag(R_c^T, R_c^T) J_c with J_c the world-aligned Jacobian of the point, which is the
same matrix and gives dA/dtheta in closed form from the kinematic Hessian.

Scleronomic: v_d constant (thesis: 0). Rheonomic: v_d(t) varies (thesis: 0.01 sin t m/s).
Several constraints stack their rows: adding one is adding equations.
"""

from __future__ import annotations

import copy
import importlib
import pkgutil
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from .kernels import rows_and_derivatives_into
from .kinematics import AttachedFrame, KinematicState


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


class Constraint(ABC):
    """One constraint: m rows of A(theta) theta_dot = v_d(t), with k_c position feedback.

    Subclasses set ``m``, ``name``, ``v_d`` and ``feedback_gain`` (k_c, 1/s: v_d is corrected by
    -k_c times the accumulated drift so that the constrained quantity returns to where it
    started instead of only keeping its velocity right).
    """

    type: ClassVar[str] = ""
    name: str
    m: int
    v_d: Signal
    feedback_gain: float

    def points(self) -> tuple[tuple[int, np.ndarray], ...]:
        """(link, offset in F_link) of each point whose Jacobian (and Hessian) the constraint
        reads; they reach :meth:`jacobian` and :meth:`jacobian_and_derivative` in this order."""
        return ()

    @abstractmethod
    def jacobian(self, st: KinematicState, J: np.ndarray | None = None) -> np.ndarray:
        """A (m x n). J: (len(points), 6, n) Jacobians of :meth:`points`, if the caller has them."""

    @abstractmethod
    def jacobian_and_derivative(
        self, st: KinematicState, J: np.ndarray | None = None, H: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """A and dA/dtheta_i stacked as (n, m, n); J and H (len(points), n, 6, n) as above."""

    def row_labels(self) -> list[tuple[str, bool]]:
        """(label, is_rotation) of each row, for plots and topic names (rad units when True)."""
        return [(f"{self.name}[{k}]", False) for k in range(self.m)]

    @classmethod
    def section(cls) -> type:
        """The config dataclass of this type (its settings in an experiment file)."""
        raise NotImplementedError(f"constraint type {cls.type!r} declares no config section")

    @classmethod
    def from_section(cls, section: Any, v_d: Signal) -> Constraint:
        """Build from a validated config section of :meth:`section`'s class."""
        raise NotImplementedError(f"constraint type {cls.type!r} cannot be built from a config")

    @classmethod
    def section_row_labels(cls, section: dict) -> list[tuple[str, bool]]:
        """:meth:`row_labels` from a plain config mapping (a run's config.yaml), no kinematics."""
        return cls.from_section(_build_section(cls, section, "constraint"), ConstantSignal(0.0)).row_labels()


_TYPES: dict[str, type[Constraint]] = {}


def register_constraint(name: str) -> Callable[[type[Constraint]], type[Constraint]]:
    """Class decorator: make a :class:`Constraint` subclass the config type ``name``."""

    def deco(cls: type[Constraint]) -> type[Constraint]:
        if _TYPES.get(name, cls) is not cls:
            raise ValueError(f"constraint type {name!r} registered twice")
        cls.type = name
        _TYPES[name] = cls
        return cls

    return deco


def constraint_types() -> dict[str, type[Constraint]]:
    """Every registered type; the modules of ``baxter_ctc.constraint_types`` are imported first."""
    from . import constraint_types as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        importlib.import_module(f"{pkg.__name__}.{info.name}")
    return dict(_TYPES)


def constraint_type(name: Any, where: str = "constraints[0]") -> type[Constraint]:
    types = constraint_types()
    if name not in types:
        raise ValueError(f"{where}.type: expected one of {', '.join(sorted(types))}, got {name!r}")
    return types[name]


def _build_section(cls: type[Constraint], data: Any, where: str) -> Any:
    from .schema import build

    return data if isinstance(data, cls.section()) else build(cls.section(), data, where)


def constraint_section(data: Any, where: str) -> Any:
    """Validate one constraint's config (a mapping, or a section already built) against the
    section of its ``type`` (default ``holonomic``); the errors name ``where``.

    The type's own checks run in its constructor, so validating builds the constraint; the
    section keeps that object for :func:`build_constraint`, which then does not build it again.
    """
    if hasattr(data, "type") and not isinstance(data, dict):
        kind = data.type
    elif isinstance(data, dict):
        kind = data.get("type", "holonomic")
    else:
        raise ValueError(f"{where}: expected a mapping, got {data!r}")
    section = _build_section(constraint_type(kind, where), data, where)
    if _built(section) is None:
        section._built = (_values(section), _construct(section, where))
    return section


def _values(section: Any) -> Any:
    from .schema import to_dict

    return to_dict(section)


def _built(section: Any) -> Constraint | None:
    """The object validation built, while the section still holds the values it was built from."""
    built = getattr(section, "_built", None)
    return built[1] if built is not None and built[0] == _values(section) else None


def _construct(section: Any, where: str | None) -> Constraint:
    from .trajectories import make_signal

    where = where or f"constraints.{section.name}"
    signal = make_signal(section.v_d, where=f"constraints.{section.name}.v_d")
    c = constraint_type(section.type, where).from_section(section, signal)
    shape = getattr(signal, "shape", ())
    if shape not in ((), (c.m,)):
        raise ValueError(
            f"constraints.{section.name}.v_d: expected 1 or {c.m} values (one per row), got {shape[0]}"
        )
    return c


def build_constraint(section: Any, where: str | None = None) -> Constraint:
    """The constraint object of one validated config section: the one builder of the batch
    runner, the controller node and the tests.

    The object built when the section was validated, copied (each task owns its live gain k_c);
    a section that was not validated, or was changed since, is built here.
    """
    built = _built(section)
    return copy.copy(built) if built is not None else _construct(section, where)


def build_constraints(sections: Sequence[Any]) -> ConstraintSet:
    return ConstraintSet([build_constraint(s) for s in sections])


def row_labels(sections: Sequence[dict] | None, m: int) -> list[tuple[str, bool]]:
    """(label, is_rotation) of every stacked row of a run's config.yaml constraints; rows that
    cannot be labelled (an unknown type, a malformed entry) become ``row k``."""
    rows: list[tuple[str, bool]] = []
    for c in sections or []:
        try:
            cls = constraint_type((c or {}).get("type", "holonomic"))
            rows += cls.section_row_labels(dict(c))
        except Exception:  # a plot must not fail on an old or foreign config
            break
    while len(rows) < m:
        rows.append((f"row {len(rows)}", False))
    return rows[:m]


@register_constraint("holonomic")
@dataclass
class HolonomicConstraint(Constraint):
    """D V_c = v_d(t) for F_c at ``offset`` (r_bc, metres, in F_b) on link ``link`` (b, 1-based)."""

    link: int
    offset: np.ndarray
    D: np.ndarray
    frame: str = "body"
    v_d: Signal = field(default_factory=lambda: ConstantSignal(0.0))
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
        # the rotation rows only when D has any: the thesis' D = [1 0 0 0 0 0] needs none
        self._Dl, self._Da = D[:, :3].copy(), (D[:, 3:].copy() if np.any(D[:, 3:]) else None)

    @classmethod
    def section(cls) -> type:
        from .config import ConstraintSection

        return ConstraintSection

    @classmethod
    def from_section(cls, section: Any, v_d: Signal) -> HolonomicConstraint:
        return cls(
            link=section.link,
            offset=np.asarray(section.offset, dtype=float),
            D=np.asarray(section.D, dtype=float),
            frame=section.frame,
            v_d=v_d,
            feedback_gain=section.feedback_gain,
            name=section.name,
        )

    def points(self) -> tuple[tuple[int, np.ndarray], ...]:
        return ((self.link, self.offset),)

    def row_labels(self) -> list[tuple[str, bool]]:
        return [(f"{self.name}[{k}]", bool(not np.any(d[:3]))) for k, d in enumerate(self.D)]

    def point(self, st: KinematicState) -> np.ndarray:
        """Position of F_c in F0."""
        return st.point(self.link, self.offset)

    def _rows(self, st: KinematicState) -> tuple[np.ndarray, np.ndarray | None]:
        """The rows of D in F0 axes, d_r (displacement part, rotation part or None)."""
        if self.frame == "world":
            return self._Dl, self._Da
        R = st.rotation(self.link)
        return self._Dl @ R.T, (None if self._Da is None else self._Da @ R.T)

    def jacobian(self, st: KinematicState, J: np.ndarray | None = None) -> np.ndarray:
        """A (m x n); zero columns past b. J: F_c's point Jacobian (1, 6, n), if the caller has it."""
        J = st.point_jacobian(self.link, self.point(st)) if J is None else J[0]
        DRl, DRa = self._rows(st)
        A = DRl @ J[:3]
        return A if DRa is None else A + DRa @ J[3:]

    def jacobian_and_derivative(
        self, st: KinematicState, J: np.ndarray | None = None, H: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """A and dA/dtheta_i stacked as (n, m, n); J (1, 6, n) and H (1, n, 6, n), F_c's point
        Jacobian and Hessian, when the caller has them already (the task's batched pass)."""
        if J is None or H is None:
            J, H = st.point_derivatives((self.link,), self.point(st)[None])
        DRl, DRa = self._rows(st)
        A, dA = np.empty((self.m, st.n)), np.empty((st.n, self.m, st.n))
        # The rows turn with F_c in the body frame: d(d_r)/dtheta_i = z_i x d_r for i <= b, which
        # adds (z_i x d_r) . x = -d_r . (z_i x x) to dA_i for every column x of J (the kernel).
        turning = self.link if self.frame == "body" else 0
        rows_and_derivatives_into(DRl, _NO_ROWS if DRa is None else DRa, J[0], H[0], st.z, turning, A, dA)
        return A, dA

    def compiled_rows(self) -> tuple[int, bool, np.ndarray, np.ndarray | None]:
        """(b, rows fixed to F_c, D's displacement part, its rotation part or None): what
        :func:`baxter_ctc.kernels.task_into` needs to form A and dA in the task's one compiled call."""
        return self.link, self.frame == "body", self._Dl, self._Da


_NO_ROWS = np.empty((0, 3))  # rows_and_derivatives_into's "no rotation part"


class ConstraintSet:
    """Several constraints stacked: A = [A_1; A_2; ...], v_d = [v_d1; v_d2; ...].

    The points of all constraints are one list (:attr:`links`, :meth:`points`); the task's
    Jacobians and Hessians of them are handed back to each constraint as its own slice.
    """

    def __init__(self, constraints: Sequence[Constraint] = ()):
        self.items = list(constraints)
        self.m = sum(c.m for c in self.items)
        self._spans: list[slice] = []
        self._points: list[tuple[int, np.ndarray]] = []
        for c in self.items:
            pts = c.points()
            self._spans.append(slice(len(self._points), len(self._points) + len(pts)))
            self._points.extend(pts)
        self.set_feedback_gains([c.feedback_gain for c in self.items])
        # A scleronomic set (every v_d constant) is evaluated once, not at every call.
        self._constant_v_d = (
            self._stack_v_d(0.0) if all(getattr(c.v_d, "is_constant", False) for c in self.items) else None
        )

    def __len__(self) -> int:
        return len(self.items)

    def __bool__(self) -> bool:
        return bool(self.items)

    def set_feedback_gains(self, gains: Sequence[float]) -> None:
        """k_c of each constraint (live tuning); the per-row vector follows."""
        for c, k in zip(self.items, gains):
            c.feedback_gain = float(k)
        self.gains = (
            np.concatenate([np.full(c.m, c.feedback_gain) for c in self.items]) if self.items else np.zeros(0)
        )

    def _stack_v_d(self, t: float) -> np.ndarray:
        out = np.empty(self.m)  # each constraint's value broadcast into its rows (no concatenation)
        start = 0
        for c in self.items:
            out[start : start + c.m] = c.v_d.value(t)
            start += c.m
        return out

    def v_d(self, t: float) -> np.ndarray:
        if self._constant_v_d is not None:
            return self._constant_v_d.copy()
        return self._stack_v_d(t)

    def v_d_series(self, times: np.ndarray) -> np.ndarray:
        """v_d at each of ``times``, one row each (N, m): a recorded run's, without N copies of a
        constant v_d."""
        if self._constant_v_d is not None:
            return np.tile(self._constant_v_d, (len(times), 1))
        return np.array([self._stack_v_d(t) for t in times]).reshape(len(times), self.m)

    def v_d_mean_and_end(self, t: float, T: float) -> tuple[np.ndarray, np.ndarray]:
        """v_d's mean over [t, t + T] (Simpson's rule) and v_d(t + T); a constant v_d is both."""
        c = self._constant_v_d
        if c is not None:  # the same arithmetic as below, so the numbers do not depend on the path
            return (c + 4.0 * c + c) / 6.0, c.copy()
        end = self._stack_v_d(t + T)
        return (self._stack_v_d(t) + 4.0 * self._stack_v_d(t + 0.5 * T) + end) / 6.0, end

    def jacobian(self, st: KinematicState, J: np.ndarray | None = None) -> np.ndarray:
        """Stacked A; J (len(links), 6, n), the Jacobians of :meth:`points`, if the caller has them."""
        if not self.items:
            return np.zeros((0, st.n))
        parts = [c.jacobian(st, None if J is None else J[s]) for c, s in zip(self.items, self._spans)]
        return parts[0] if len(parts) == 1 else np.vstack(parts)

    def jacobian_and_derivative(
        self, st: KinematicState, J: np.ndarray | None = None, H: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Stacked A and dA; J (k, 6, n) and H (k, n, 6, n) optionally hold the Jacobians and
        Hessians of :meth:`points`, in order."""
        if not self.items:
            return np.zeros((0, st.n)), np.zeros((st.n, 0, st.n))
        if J is None or H is None:
            parts = [c.jacobian_and_derivative(st) for c in self.items]
        else:
            parts = [c.jacobian_and_derivative(st, J[s], H[s]) for c, s in zip(self.items, self._spans)]
        if len(parts) == 1:
            return parts[0]
        return np.vstack([a for a, _ in parts]), np.concatenate([d for _, d in parts], axis=1)

    def points(self, st: KinematicState) -> list[np.ndarray]:
        """Positions in F0 of every constraint's points, in order."""
        return [st.point(link, off) for link, off in self._points]

    @property
    def links(self) -> list[int]:
        """The link of each point of :meth:`points`."""
        return [link for link, _ in self._points]

    @property
    def offsets(self) -> list[np.ndarray]:
        return [off for _, off in self._points]

    def row_labels(self) -> list[tuple[str, bool]]:
        return [row for c in self.items for row in c.row_labels()]

    def sites(self, link_names: Sequence[str]) -> dict[str, tuple[str, tuple[float, ...]]]:
        """MuJoCo sites marking every constrained point: ``constraint_<name>`` (``_<k>`` from the
        second point of a constraint on), on the body of its link (``build_mujoco_spec(sites=)``)."""
        out: dict[str, tuple[str, tuple[float, ...]]] = {}
        for c, span in zip(self.items, self._spans):
            for k, (link, off) in enumerate(self._points[span]):
                out[f"constraint_{c.name}" + (f"_{k}" if k else "")] = (
                    link_names[link - 1],
                    tuple(float(x) for x in off),
                )
        return out

    @property
    def has_feedback(self) -> bool:
        return bool(np.any(self.gains > 0))


def drift_increment(
    A_prev: np.ndarray, A_now: np.ndarray, dq: np.ndarray, vd_prev: np.ndarray, vd_now: np.ndarray, dt: float
) -> np.ndarray:
    """Growth of the drift, the integral of (A theta_dot - v_d) dt, between two samples.

    Trapezoid rule on both terms: (A_prev + A_now)/2 (theta_now - theta_prev) - dt (v_prev + v_now)/2,
    second-order accurate and built from the samples' own A, so no extra kinematics is needed.
    The controller (for feedback) and the metrics (for reports) use this same estimate.
    """
    return 0.5 * (A_prev + A_now) @ dq - 0.5 * dt * (vd_prev + vd_now)


def drift_increments(A: np.ndarray, q: np.ndarray, v_d: np.ndarray, t: np.ndarray) -> np.ndarray:
    """:func:`drift_increment` between each pair of consecutive samples, (N - 1, m) at once.

    A is (N, m, n), q (N, n), v_d (N, m), t (N,). Each row is that function's arithmetic in its
    order, and the stacked product takes each slice's own matrix-vector product, so a recorded
    run's drift is the same numbers as summed sample by sample (test_constraints checks the bits).
    """
    A_mid = 0.5 * (A[:-1] + A[1:])
    moved = np.matmul(A_mid, np.diff(q, axis=0)[:, :, None])[:, :, 0]
    return moved - (0.5 * np.diff(t))[:, None] * (v_d[:-1] + v_d[1:])


def null_space_basis(A: np.ndarray, n: int | None = None, tol: float = 1e-10) -> np.ndarray:
    """N_A: orthonormal columns spanning ker A (n x (n - rank A)), from the SVD."""
    if A.shape[0] == 0:
        return np.eye(A.shape[1] if n is None else n)
    _, s, Vt = np.linalg.svd(A)
    rank = int(np.sum(s > tol * max(1.0, s[0])))
    return Vt[rank:].T.copy()
