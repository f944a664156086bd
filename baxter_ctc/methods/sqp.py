"""Sequential quadratic programming, SQP (thesis Section 3.3.5, (3.80)-(3.85), Algorithm 13).

Predict one period ahead with the nonlinear kinematics, theta' = theta + u T:

min_u  -[(1 - alpha) w_b(theta') + alpha w_r(theta')] / T          (3.81)-(3.83)
s.t.   p_d(t + T) - FK(theta') = 0                                 (3.84a), (3.85)
       A(theta') u = v_d(t + T)                                    (3.84b), every constraint
       theta^- <= theta' <= theta^+,  -vmax <= u <= vmax           (3.84c-d), as variable bounds
       |u - u_prev| <= epsilon                                     trust region, also as bounds

The objective is divided by T (a rate, not a change over one step) so that its size does not
shrink with T and SLSQP's stopping test stays meaningful; the minimiser is unchanged. w_r is
evaluated at the whole predicted configuration: it depends on every joint through J_e and A.
With ``objective: min_norm`` (the preliminary experiment) the objective is ||u||^2 / 2.
All Jacobians are exact (the kinematic Hessian gives dA/dtheta). Each u is evaluated once: the
objective, constraints and their Jacobians share one kinematics pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..schema import setting
from ..task import TaskState
from .base import MethodParams, Reference, StepInfo, TrackingMethod, register


@dataclass
class SQPParams(MethodParams):
    T: float = setting(0.05, doc="sampling period", unit="s", lo=1e-4, hi=1.0)
    alpha: float = setting(0.5, doc="alpha, weight of w_r against w_b (3.83)", lo=0.0, hi=1.0, live=True)
    epsilon: float = setting(0.1, doc="epsilon, trust region |u - u_prev| per step", unit="rad/s",
                             lo=0.0, lo_open=True, live=True)
    objective: str = setting("manipulability", doc="maximise the manipulability (3.83), or minimise "
                             "||u||^2 (preliminary experiment)", choices=("manipulability", "min_norm"))
    solver: str = setting("slsqp", doc="SciPy's SLSQP (the thesis' solver)", choices=("slsqp",))
    max_iter: int = setting(50, doc="iteration limit per step", lo=1)
    ftol: float = setting(1e-10, doc="SLSQP stopping tolerance on the objective", lo=1e-16, hi=1e-2)
    feasibility_tol: float = setting(1e-7, doc="largest equality residual accepted without fallback "
                                     "(m, or m/s for constraints)", lo=1e-12, hi=1e-2)


class _Prediction:
    """Caches the task evaluated at theta + u T for the last u SLSQP asked about."""

    def __init__(self, method: "SequentialQuadraticProgramming", q: np.ndarray):
        self.method = method
        self.q = q
        self.key: bytes | None = None
        self.ts: TaskState | None = None

    def at(self, u: np.ndarray) -> TaskState:
        key = u.tobytes()
        if key != self.key:
            self.ts = self.method.task.evaluate(self.q + u * self.method.T, gradients=True)
            self.key = key
        return self.ts  # type: ignore[return-value]


@register("sqp")
class SequentialQuadraticProgramming(TrackingMethod):
    Params = SQPParams

    def needs_gradients(self) -> bool:
        return False  # it evaluates its own at theta + u T

    def solve(self, q: np.ndarray, ts: TaskState, ref: Reference) -> tuple[np.ndarray, StepInfo]:
        from scipy.optimize import minimize

        p: SQPParams = self.params  # type: ignore[assignment]
        T = self.T
        a = p.alpha
        pred = _Prediction(self, q)
        min_norm = p.objective == "min_norm"

        def f(u):
            if min_norm:
                return 0.5 * float(u @ u)
            s = pred.at(u)
            return -((1 - a) * s.w_b + a * s.w_r) / T

        def df(u):
            if min_norm:
                return u.copy()
            s = pred.at(u)
            return -((1 - a) * s.grad_w_b + a * s.grad_w_r)

        def ceq(u):
            s = pred.at(u)
            r = ref.p_d_next - s.p_e
            if s.A.shape[0]:
                r = np.concatenate((r, s.A @ u - ref.v_d_next))
            return r

        def dceq(u):
            s = pred.at(u)
            rows = [-T * s.J_e[:3]]
            if s.A.shape[0]:
                # d/du [A(theta + uT) u] = A + T [dA/dtheta_i u]_i
                rows.append(s.A + T * np.einsum("imn,n->mi", s.dA, u))
            return np.vstack(rows)

        lo, hi = self.velocity_bounds(q)
        tlo, thi = np.maximum(lo, self.u_prev - p.epsilon), np.minimum(hi, self.u_prev + p.epsilon)
        if np.any(tlo > thi):   # the last command lies outside today's bounds: drop the trust region
            tlo, thi = lo, hi
        u0 = np.clip(self.u_prev, tlo, thi)
        res = minimize(f, u0, jac=df, method="SLSQP", bounds=list(zip(tlo, thi)),
                       constraints=[{"type": "eq", "fun": ceq, "jac": dceq}],
                       options={"maxiter": p.max_iter, "ftol": p.ftol})
        u = np.asarray(res.x, dtype=float)
        residual = float(np.max(np.abs(ceq(u)))) if np.all(np.isfinite(u)) else np.inf
        ok = bool(res.success) and residual <= p.feasibility_tol
        status = "ok" if ok else f"{res.message} (residual {residual:.2e})"
        return u, StepInfo(status=status, iterations=int(res.nit), fallback=not ok)
