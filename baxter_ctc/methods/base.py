"""The interface every tracking method implements, and the safety net around it.

A method turns the measured joint angles theta and a :class:`Reference` (what the end-effector and
the constraints should do over the next period T) into the joint velocity command u for that
period. :meth:`TrackingMethod.step` wraps the method's own :meth:`~TrackingMethod.solve`: a
non-finite or failed solve is replaced by the method's fallback, and every command leaves
bounded by the velocity limits and by the angle limits one period ahead
(theta^- <= theta + u T <= theta^+).

Adding a method is one file in ``methods/``: subclass, declare ``Params`` with
:func:`baxter_ctc.schema.setting`, state the per-method facts as class attributes (``thesis_T``,
``gain_keys``, ``realtime``, ``closed_form``, :meth:`TrackingMethod.rate_settings`) and
decorate with :func:`register`. :func:`registry` imports every module of the package, so the
method is then known to the experiment schema (``methods.<name>``), to every command line's
``--method`` (:func:`method_names`), to the reports, sweeps and the bench.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import pkgutil
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..model import JointLimits
from ..schema import TaggedUnion, setting
from ..task import TaskState, TrackingTask
from ._bounds import limit_bounds_into


@dataclass
class Reference:
    """What the next period asks for, sampled by the controller at t and t + T."""

    t: float
    T: float
    p_d: np.ndarray  # p_d(t)
    p_d_dot: np.ndarray  # dp_d/dt (t), the feed-forward term
    p_d_next: np.ndarray  # p_d(t + T), the SQP's one-period prediction target
    v_d: np.ndarray  # constraint right-hand side: mean of v_d over [t, t + T] + feedback
    v_d_next: np.ndarray  # v_d(t + T) + feedback, for the SQP's end-of-period form (3.84b)


@dataclass
class StepInfo:
    """What happened in one solve."""

    solve_time: float = 0.0  # s, wall time of solve() alone
    status: str = "ok"
    iterations: int = 0
    fallback: bool = False
    #: the exact task was out of reach and an elastic step (constraints hard, tracking least
    #: squares) stood in for it; ``cause`` names why (see :mod:`.degradation`)
    degraded: bool = False
    cause: str = ""


@dataclass
class MethodParams:
    """Settings common to all methods."""

    T: float = setting(0.05, doc="sampling period of the method", unit="s", lo=1e-4, hi=1.0)


class TrackingMethod(ABC):
    """Base of every tracking method (the thesis' KC, QP and SQP, and any other module here)."""

    name: ClassVar[str] = ""
    Params: ClassVar[type] = MethodParams
    #: The thesis' sampling period T for this method (Section 4.2, Table 4.7), at which the bench
    #: runs its "thesis" rows; None for a method the thesis does not have (its default T is used).
    thesis_T: ClassVar[float | None] = None
    #: The settings that name a run's variant: the thesis' result columns are keyed by them
    #: (report's matching and its gains column, sweeps' thesis runs).
    gain_keys: ClassVar[tuple[str, ...]] = ()
    #: Whether ``launch --mode realtime`` and the bench's realtime rows run this method.
    realtime: ClassVar[bool] = True
    #: A closed-form solve: it saturates at the limits instead of reporting an infeasible step, so
    #: an unreachable target costs accuracy, not fallbacks.
    closed_form: ClassVar[bool] = False

    @classmethod
    def rate_settings(cls, T: float, fraction: float) -> dict[str, Any]:
        """Feedback settings that close ``fraction`` c of the tracking error each period at T
        (``tuning.profile: rate``; :mod:`baxter_ctc.tuning`): by default a per-axis ``K_p`` =
        c / T among the settings (KC, DLS), given in 1/s; other methods override this.
        """
        names = {f.name for f in dataclasses.fields(cls.Params)}
        if "K_p" not in names:
            return {}
        k = fraction / T
        out: dict[str, Any] = {"K_p": [k, k, k]}
        if "gain_period" in names:
            out["gain_period"] = 0  # the gain as given in 1/s, not rescaled from its stated period
        return out

    @classmethod
    def reference_T(cls) -> float:
        """The thesis' T, or the method's own default T when the thesis has no such method."""
        return float(cls.thesis_T if cls.thesis_T is not None else cls.Params().T)

    def __init__(
        self, task: TrackingTask, params: MethodParams, limits: JointLimits, velocity_limits: np.ndarray
    ):
        self.task = task
        self.params = params
        self.limits = limits
        self.vmax = np.asarray(velocity_limits, dtype=float)
        self.n = task.n
        self.u_prev = np.zeros(self.n)
        self.fallbacks = 0
        self.steps = 0
        self.a_max: np.ndarray | None = None  # rad/s^2, see set_rate_limit
        self.v_d_peak = 0.0
        #: s in [0, 1], the soft start's weight on the secondary objective (manipulability and
        #: joint-limit terms), set each period by the controller (``manipulability.ramp_time``)
        self.secondary_weight = 1.0  # applied through soft_started
        self._memos: dict[str, tuple] = {}  # the last limit and velocity bounds, see _remembered
        self._bound_consts: tuple | None = None  # limit_bounds' per-joint constants, see there

    @property
    def T(self) -> float:
        return float(self.params.T)

    def reset(self, q0: np.ndarray) -> None:
        self.u_prev = np.zeros(self.n)
        self.fallbacks = 0
        self.steps = 0
        self.v_d_peak = 0.0  # largest |v_d| asked for so far (the constraint guard's floor)

    def update_params(self, params: MethodParams) -> None:
        """Swap in validated new settings (live tuning of gains and weights)."""
        self.params = params

    def needs_gradients(self) -> bool:
        """Whether solve() reads grad w_b and grad w_r at the measured theta."""
        return True

    def set_rate_limit(self, a_max: np.ndarray | float | None) -> None:
        """Plan within the controller's command-rate limit (``robot.max_acceleration``, rad/s^2).

        Why: the limiter after the method clips each joint on its own, which breaks the tracking
        and constraint equations the command was solved for (issue 8: 18 mm on the thesis' raw
        undamped SQP, which drove e0 into its angle limit at 1.6 rad/s and then asked for a
        2.4 rad/s step). Known to the method, the limit becomes two bounds: the change from the
        command in force, |u - u_prev| <= a_max T, and a braking bound (each joint can still stop
        before its angle limit at a_max). The limiter then never binds. None: neither bound.
        """
        self.a_max = (
            None if a_max is None else np.broadcast_to(np.asarray(a_max, dtype=float), (self.n,)).copy()
        )

    def soft_started(self, *terms: Any) -> tuple:
        """The method's secondary terms (its manipulability and joint-limit parts, in whatever form
        it states them) scaled by ``secondary_weight``; at full weight the same objects, unscaled."""
        w = self.secondary_weight
        return terms if w == 1.0 else tuple(w * x for x in terms)

    def velocity_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on u: :meth:`limit_bounds` within the rate window around the command in force.

        Where they conflict (the arm overshot its braking envelope) the rate window wins: the
        limiter would enforce it anyway, and the bound nearest the angle limit is kept.

        A period asks for them twice or more (the solve, the final clamp, a diagnosis) at the same
        q and u_prev: see :meth:`_remembered`.
        """
        key = (np.asarray(q, dtype=float).tobytes(), self.u_prev.tobytes())
        return self._remembered("velocity", key, self._velocity_bounds, q)

    def _remembered(
        self, name: str, key: tuple | bytes, compute, q: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The last bounds of this ``name``, read-only, while ``key`` (q, and u_prev for the rate
        window) and the settings they are made of are unchanged; else ``compute(q)``'s."""
        params, a_max, limits, vmax = self.params, self.a_max, self.limits, self.vmax
        memo = self._memos.get(name)
        if memo is not None and memo[0] == key:
            d = memo[1]  # spelt out: a generator over the pairs cost a third of a hit
            if d[0] is params and d[1] is a_max and d[2] is limits and d[3] is vmax:
                return memo[2]
        deps = (params, a_max, limits, vmax)
        bounds = compute(q)
        for b in bounds:
            b.flags.writeable = False
        self._memos[name] = (key, deps, bounds)
        return bounds

    def _velocity_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.limit_bounds(q)
        window = self.rate_window()
        if window is None:
            return lo, hi
        w_lo, w_hi = window
        return np.minimum(np.maximum(lo, w_lo), w_hi), np.minimum(np.maximum(hi, w_lo), w_hi)

    def rate_window(self) -> tuple[np.ndarray, np.ndarray] | None:
        """u_prev -/+ a_max T, a hair inside so that the limiter's own test never trips on rounding."""
        if self.a_max is None:
            return None
        step = self.a_max * (self.T * (1.0 - 1e-9))
        return self.u_prev - step, self.u_prev + step

    def limit_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on u from the speed limits and the angle limits theta^- <= theta + u T <= theta^+.

        With a rate limit a_max the angle bound also leaves room to brake: after a period at u the
        joint stops within u^2 / (2 a_max) (a continuous ramp, which over-estimates the limiter's
        discrete one by about u T / 2), so u T + u^2 / (2 a_max) <= d, d the distance to the limit:
        u <= a_max (sqrt(T^2 + 2 d / a_max) - T), which tends to d / T for a small d.
        """
        q = np.asarray(q, dtype=float)
        return self._remembered("limit", q.tobytes(), self._limit_bounds_at, q)

    def _limit_bounds_at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T = self.T
        limits, vmax, a_max = self.limits, self.vmax, self.a_max
        c = self._bound_consts
        if c is None or not (c[0] is limits and c[1] is vmax and c[2] is a_max):
            a = np.zeros(0) if a_max is None else a_max
            rows = (limits.upper, limits.lower, vmax, a)
            c = self._bound_consts = (limits, vmax, a_max, *(np.array(r, dtype=float) for r in rows))
        lo, hi = np.empty(self.n), np.empty(self.n)
        if q.shape == (self.n,) and limit_bounds_into(q, c[3], c[4], c[5], c[6], T, lo, hi):  # finite
            return lo, hi
        return self._limit_bounds_arrays(q, T)

    def _limit_bounds_arrays(self, q: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`limit_bounds` in array form (any input, NaN included)."""
        vmax = self.vmax
        d_hi, d_lo = self.limits.upper - q, q - self.limits.lower
        if self.a_max is None:
            r_hi, r_lo = d_hi / T, d_lo / T
        else:
            a = self.a_max
            r_hi = np.where(d_hi > 0.0, a * (np.sqrt(T * T + 2.0 * np.maximum(d_hi, 0.0) / a) - T), d_hi / T)
            r_lo = np.where(d_lo > 0.0, a * (np.sqrt(T * T + 2.0 * np.maximum(d_lo, 0.0) / a) - T), d_lo / T)
        # A joint already past a limit is sent back no faster than its speed limit allows.
        # (minimum/maximum rather than np.clip, whose dispatch costs more than the arithmetic here)
        hi = np.minimum(np.maximum(r_hi, -vmax), vmax)
        lo = np.minimum(np.maximum(-r_lo, -vmax), vmax)
        return np.minimum(lo, hi), hi

    @abstractmethod
    def solve(self, q: np.ndarray, ts: TaskState, ref: Reference) -> tuple[np.ndarray, StepInfo]:
        """The method proper: a command for [t, t + T) and how the solve went."""

    #: Gain (1/s) of the fallback's position feedback: bounded, so that a fallback at a short
    #: period does not ask to close a large error in one step.
    FALLBACK_GAIN = 5.0

    def fallback(self, q: np.ndarray, ts: TaskState, ref: Reference) -> np.ndarray:
        """Bounded command used when :meth:`solve` fails or is infeasible.

        Tracking becomes a least-squares goal while the constraints and the bounds stay hard:
        min ||J_e u - (p_d_dot + k e_p)||^2 + mu ||u||^2 s.t. A u = v_d, bounds (an "elastic"
        step). The arm then tracks as well as its limits allow without leaving the constraint
        surface. If even the constraints cannot be met within the bounds, damped least squares on
        tracking and constraints together, which always exists and is finite (then bounded).
        """
        u = self.elastic_step(q, ts, ref)
        if u is not None:
            return u
        target = self._elastic_target(ts, ref)
        lo, hi = self.velocity_bounds(q)
        J = np.vstack((ts.J_e[:3], ts.A))
        r = np.concatenate((target, ref.v_d))
        u = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(J.shape[0]), r)
        return np.clip(u, lo, hi) if np.all(np.isfinite(u)) else np.zeros(self.n)

    def _elastic_target(self, ts: TaskState, ref: Reference) -> np.ndarray:
        k = min(self.FALLBACK_GAIN, 0.5 / max(self.T, 1e-6))
        return ref.p_d_dot + k * (ref.p_d - ts.p_e)

    def elastic_step(self, q: np.ndarray, ts: TaskState, ref: Reference) -> np.ndarray | None:
        """min ||J_e u - (p_d_dot + k e_p)||^2 + mu ||u||^2 s.t. A u = v_d and the bounds, or None
        when the constraints themselves cannot be met within the bounds. Also the methods' own
        degraded step when the exact task is out of reach (:attr:`StepInfo.degraded`).

        A degraded step may move the arm fast, so the constraint is then met with the period's
        mean of A, A(theta + u T / 2) to first order, from a second solve (as SQP's midpoint form;
        with A(theta) alone the out-of-reach test's point drifted 1 mm/s); and while a rheonomic
        constraint nears a loss of rank, the guard of :mod:`.degradation` keeps it in reach."""
        from .degradation import guard_target

        s_min = guard_target(self, ts.A, band=False) if ts.A.shape[0] else None
        u = self._elastic_qp(q, ts, ref, ts.A, s_min)
        if u is None and s_min is not None:  # the guard in conflict (a joint limit): the constraint first
            s_min = None
            u = self._elastic_qp(q, ts, ref, ts.A, None)
        if u is not None and ts.A.shape[0]:
            dA = ts.dA if ts.dA is not None else self.task.evaluate(q).dA
            u_mid = self._elastic_qp(q, ts, ref, ts.A + 0.5 * self.T * np.tensordot(u, dA, axes=1), s_min)
            u = u if u_mid is None else u_mid
        if u is None and ts.A.shape[0]:
            # even A u = v_d is out of reach (a limit, or A losing rank): the constraint as
            # nearly as the bounds allow (weight CONSTRAINT_WEIGHT over tracking), still bounded
            u = self._weighted_step(q, ts, ref)
        return u if u is not None and np.all(np.isfinite(u)) else None

    def guard_rows(self, q: np.ndarray, ts: TaskState) -> tuple[np.ndarray, float] | None:
        """(g, b) of the constraint's conditioning guard g . u >= b while it is on, else None
        (:func:`.degradation.guard_target`): for a method's own step, as a QP row or a test."""
        from .degradation import guard_row, guard_target

        s_min = guard_target(self, ts.A) if ts.A.shape[0] else None
        return None if s_min is None else guard_row(self, ts.A, ts.dA, q, s_min)

    def _elastic_qp(
        self, q: np.ndarray, ts: TaskState, ref: Reference, A: np.ndarray, s_min: float | None
    ) -> np.ndarray | None:
        """The elastic QP with the constraint rows A, and the conditioning guard when s_min is set."""
        from .degradation import GUARD_OPEN, guard_row
        from .dense_qp import DenseQP

        Je = ts.J_e[:3]
        lo, hi = self.velocity_bounds(q)
        P = Je.T @ Je + 1e-6 * np.eye(self.n)
        M, b = (A, ref.v_d) if A.shape[0] else (np.zeros((0, self.n)), np.zeros(0))
        c = -Je.T @ self._elastic_target(ts, ref)
        name, l_c, u_c = "_fallback_qp", b, b
        if s_min is not None:  # keep A within reach: its conditioning as a one-sided row
            g_s, b_s = guard_row(self, ts.A, ts.dA, q, s_min)
            name, M = "_fallback_qp_guard", np.vstack((M, g_s))
            l_c, u_c = np.append(b, b_s), np.append(b, GUARD_OPEN)
        qp = getattr(self, name, None)
        if qp is None:
            qp = DenseQP(eps=1e-9)
            setattr(self, name, qp)
        u, _, _ = qp.solve(P, c, M, l_c, u_c, lo, hi)
        return u if u is not None and np.all(np.isfinite(u)) else None

    def _weighted_step(self, q: np.ndarray, ts: TaskState, ref: Reference) -> np.ndarray | None:
        """Tracking and the constraint both least squares, the constraint CONSTRAINT_WEIGHT heavier."""
        from .dense_qp import DenseQP

        Je = ts.J_e[:3]
        lo, hi = self.velocity_bounds(q)
        qp2 = getattr(self, "_fallback_qp2", None)
        if qp2 is None:
            qp2 = self._fallback_qp2 = DenseQP(eps=1e-9)
        W = self.CONSTRAINT_WEIGHT
        P2 = Je.T @ Je + 1e-6 * np.eye(self.n) + W * ts.A.T @ ts.A
        c = -Je.T @ self._elastic_target(ts, ref) - W * ts.A.T @ ref.v_d
        none = np.zeros((0, self.n))
        u, _, _ = qp2.solve(P2, c, none, np.zeros(0), np.zeros(0), lo, hi)
        return u

    #: Weight of the constraint residual over the tracking one when even the constraint alone
    #: cannot be met within the bounds.
    CONSTRAINT_WEIGHT = 1e4

    def step(self, q: np.ndarray, ts: TaskState, ref: Reference) -> tuple[np.ndarray, StepInfo]:
        """Solve, replace a failure by the fallback, and bound the result."""
        t0 = time.perf_counter()
        if ref.v_d.size:
            self.v_d_peak = max(self.v_d_peak, math.sqrt(float(ref.v_d @ ref.v_d)))  # np.linalg.norm's sum
        try:
            u, info = self.solve(q, ts, ref)
            if u is None or not np.isfinite(u).all():
                raise FloatingPointError("non-finite command")
        except (FloatingPointError, np.linalg.LinAlgError, ArithmeticError) as exc:
            info = StepInfo(status=f"failed: {exc}")
            u = None
        elapsed = time.perf_counter() - t0
        if u is None or info.fallback:
            info.fallback = True
            u = self.fallback(q, ts, ref)
            self.fallbacks += 1
        info.solve_time = elapsed
        lo, hi = self.velocity_bounds(q)
        u = np.minimum(np.maximum(u, lo), hi)
        self.steps += 1
        from .degradation import note_step

        note_step(self, q, ts, ref, u, info)  # its diagnosis needs the bounds around the old u_prev
        self.u_prev = u
        return u, info


_REGISTRY: dict[str, type[TrackingMethod]] = {}
_DISCOVERED = False


def _discover() -> None:
    """Import every module of this package once: each method registers itself where defined."""
    global _DISCOVERED
    if _DISCOVERED:
        return
    _DISCOVERED = True
    package = __name__.rpartition(".")[0]
    for info in pkgutil.iter_modules(importlib.import_module(package).__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"{package}.{info.name}")


def _order(name: str) -> tuple[bool, str]:
    """The thesis' methods first, each group by name."""
    return _REGISTRY[name].thesis_T is None, name


#: Every method's settings, ``methods.<name>`` in the experiment schema (filled by :func:`register`).
METHOD_SETTINGS = TaggedUnion("method", key=None, discover=_discover, order=_order)


def register(name: str) -> Callable[[type[TrackingMethod]], type[TrackingMethod]]:
    """Class decorator: the method ``name``, with its own ``Params`` as ``methods.<name>``."""

    def deco(cls: type[TrackingMethod]) -> type[TrackingMethod]:
        if name in _REGISTRY:
            raise ValueError(f"method {name!r} registered twice")
        if "Params" not in vars(cls):
            raise TypeError(f"method {name!r}: {cls.__name__} must declare its own Params dataclass")
        METHOD_SETTINGS.register(name)(cls.Params)
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def registry() -> dict[str, type[TrackingMethod]]:
    """name -> method class, the thesis' methods first, each group by name."""
    _discover()
    return {name: _REGISTRY[name] for name in sorted(_REGISTRY, key=_order)}


def method_names() -> tuple[str, ...]:
    """The registered method names: every command line's ``--method`` choices."""
    return tuple(registry())
