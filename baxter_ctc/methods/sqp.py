"""Sequential quadratic programming, SQP (thesis Section 3.3.5, (3.80)-(3.85), Algorithm 13).

Predict one period ahead with the nonlinear kinematics, theta' = theta + u T:

min_u  -[(1 - alpha) F(w_b(theta')) + alpha F(w_r(theta'))] / T    (3.81)-(3.83)
       + lambda ||u||^2 / 2
s.t.   p_d(t + T) - FK(theta') = 0                                 (3.84a), (3.85)
       A(theta'') u = v_d(t + T)                                   (3.84b), every constraint
       theta^- <= theta' <= theta^+,  -vmax <= u <= vmax           (3.84c-d), as variable bounds
       |u - u_prev| <= epsilon                                     trust region, also as bounds

The thesis evaluates (3.84b) at the end of the period, theta'' = theta'. A constant u then keeps
A u = v_d only at the period's end, and the point drifts in between by about T^2/2 dA/dt u per
period. With ``constraint_at: midpoint`` (default) the constraint uses the period's mean of A by the
trapezoid rule, (A(theta) + A(theta + u T)) / 2, which makes the mean constraint velocity over the
period right to second order; ``end`` is the thesis' choice.

``solver: osqp`` (default; ``slsqp`` is SciPy's SLSQP, the thesis' Kraft solver) is our own SQP loop: at the current iterate u_k the constraints
are linearised with their exact Jacobians and the objective modelled by its exact gradient and a
Hessian (below), and OSQP (warm-started, fixed pattern) solves for the step. Started
from the previous command, the equalities converge quadratically, usually in one or two
iterations; the manipulability objective makes one damped gradient step per period (a real-time
iteration), so over a run it follows the same flow as SLSQP.

F = w / max w (``normalisation: peak``, default) or log w (``log``) makes alpha scale-free: the
optimum does not change when w_b or w_r is scaled (another link, point or robot; see
:mod:`baxter_ctc.manipulability`); F(w) = w (``raw``) is the thesis' (3.83).

Why the arm moves now. The objective's gradient in u is -grad F(theta') (the 1/T cancels the T
of theta' = theta + u T). In the raw form that is grad w_b, about 1e-4 here, and the damping
lambda = 1 swamped it (W_b +0.2 % over the minimum-norm run). Normalised it is of order one per
radian, and lambda is a time constant: away from the bounds the optimum of the linearised
objective plus damping is the null-space flow u_N = grad F / lambda, which near a peak of w
(F ~ F* - c x^2 / 2) settles with time constant lambda / c, and without overshoot at period T
while c T / lambda < 2 (c = 4 for w_b of F_4; the default lambda = 0.2 s gives 0.05 s and
c T / lambda = 1). The trust region epsilon then only bounds the change of u between periods
(an acceleration of epsilon / T).
``damping: 0`` is the thesis' undamped objective: the optimum sits on a corner of the trust
region, period after period.

Our SQP loop models the objective's curvature by BFGS on the Lagrangian's gradient (objective
and constraints together, with the step QP's multipliers; kept from one period to the next), adds
lambda I, and meets the undamped case with a proximal term: the Hessian is at least
|grad|_inf / (100 w) I, w the width of the box, so that a step can still cross the box and land
on its corner, raised fourfold whenever a step reverses the previous one and lowered fourfold
(to 1/100 of it at least) whenever it does not: near an interior optimum of the undamped objective
the unlowered weight was six times the curvature BFGS had found, and the loop crept to the optimum
(a contraction of 0.85 per iteration, stopped 1e-4 rad/s short). Both are centred at the current
iterate, so they vanish at the fixed point, which is the KKT point SLSQP finds (a test replays the
40 s damping-0 run through SLSQP: every command agrees within 1e-4 rad/s, 8e-5 at worst, on
joints 1-6; u_7 is undetermined, the gripper point being on w2's axis).

When even the command without trust region cannot track and keep the constraints, the step is
the base class' elastic step (constraints hard, tracking least squares), marked degraded
(:mod:`.degradation`), not a fallback: the error then grows as smoothly as the limits force.

If the trust region leaves no feasible command (after a fallback, or a sharp turn), the step is
solved again without it before falling back.

Two more departures, both off when set to 0: ``damping`` adds lambda ||u||^2 / 2 to the objective
(without it the nearly linear objective drives u to the trust region's corners, period after
period), and ``settle_time`` tau_e keeps a fraction max(0, 1 - T / tau_e) of the present tracking
error in the prediction target: at the thesis' T = 0.05 s the default 0.02 s is the dead-beat
(3.85) itself, while at 500 Hz over DDS, with a few milliseconds of delay, a dead-beat loop rings.

The objective is divided by T (a rate, not a change over one step) so that its size does not
shrink with T and SLSQP's stopping test stays meaningful; the minimiser is unchanged. w_r is
evaluated at the whole predicted configuration: it depends on every joint through J_e and A.
With ``objective: min_norm`` (the preliminary experiment) the objective is ||u||^2 / 2.
All Jacobians are exact (the kinematic Hessian gives dA/dtheta). Each u is evaluated once: the
objective, constraints and their Jacobians share one kinematics pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..manipulability import NORMALISATIONS, normalised, peaks_for
from ..schema import setting
from ..task import TaskState
from ._bounds import scaled_step_problem_into, step_within_into, trust_region_into
from .base import MethodParams, Reference, StepInfo, TrackingMethod, register
from .degradation import GUARD_OPEN, guard_row, guard_target


@dataclass
class SQPParams(MethodParams):
    T: float = setting(0.05, doc="sampling period", unit="s", lo=1e-4, hi=1.0)
    alpha: float = setting(
        0.5, doc="alpha, weight of F(w_r) against F(w_b) (3.83)", lo=0.0, hi=1.0, live=True
    )
    epsilon: float = setting(
        0.1,
        doc="epsilon, trust region |u - u_prev| per step (our choice: the thesis gives none)",
        unit="rad/s",
        lo=0.0,
        lo_open=True,
        hi=10.0,
        live=True,
    )
    damping: float = setting(
        0.2,
        doc="lambda, weight of ||u||^2/2 added to the objective (0 = thesis); "
        "with a normalised objective a time constant: the null-space motion is "
        "grad F / lambda, a smooth gradient flow instead of the bang-bang "
        "search inside the trust region",
        unit="s",
        lo=0.0,
        hi=1e3,
        live=True,
    )
    normalisation: str = setting(
        "peak",
        doc="objective form: w / max w over the joint ranges (scale-free), "
        "log w (scale-free), or raw w (thesis)",
        choices=NORMALISATIONS,
    )
    objective: str = setting(
        "manipulability",
        doc="maximise the manipulability (3.83), or minimise ||u||^2 (preliminary experiment)",
        choices=("manipulability", "min_norm"),
    )
    settle_time: float = setting(
        0.02,
        doc="tau_e: the prediction keeps the fraction max(0, 1 - T/tau_e) "
        "of today's tracking error instead of zero (0, or any tau_e <= T as at the "
        "thesis' T = 0.05 s: the dead-beat (3.85)); a few periods make the loop "
        "tolerate delay, as over DDS at 500 Hz",
        unit="s",
        lo=0.0,
        hi=10.0,
        live=True,
    )
    constraint_at: str = setting(
        "midpoint",
        doc="where A(theta + s u T) is evaluated in (3.84b): "
        "the period's midpoint (s = 1/2) or its end (s = 1, thesis)",
        choices=("midpoint", "end"),
    )
    solver: str = setting(
        "osqp",
        doc="our SQP loop over OSQP with the exact derivatives, or SciPy's "
        "SLSQP (the thesis' solver); both reach the same optimum (module notes)",
        choices=("slsqp", "osqp"),
    )
    step_tol: float = setting(
        1e-7,
        doc="osqp solver: stop when the largest joint displacement change "
        "|du| T of an iteration is below this",
        unit="rad",
        lo=1e-14,
        hi=1e-2,
    )
    kkt_first: bool = setting(
        True,
        doc="osqp solver: try each step's equality-constrained minimiser "
        "(one KKT solve) first; OSQP runs when a bound is active",
    )
    max_iter: int = setting(
        10,
        doc="SLSQP iteration limit per step; a feasible last iterate is still "
        "used, which bounds the worst-case solve time",
        lo=1,
    )
    ftol: float = setting(1e-10, doc="SLSQP stopping tolerance on the objective", lo=1e-16, hi=1e-2)
    feasibility_tol: float = setting(
        1e-7,
        doc="largest equality residual accepted without fallback (m, or m/s for constraints)",
        lo=1e-12,
        hi=1e-2,
    )


def _bfgs_update(B: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """BFGS update of the objective's Hessian estimate from a step s and its gradient change y,
    skipped when the curvature along s is not positive (B stays positive semidefinite)."""
    sy = float(s @ y)
    # |s| |y| as np.linalg.norm takes them (sqrt of the dot), without its dispatch
    if sy <= 1e-12 * (math.sqrt(float(s @ s)) * math.sqrt(float(y @ y))) or sy <= 0.0:
        return B
    if not B.any():
        B = (float(y @ y) / sy) * np.eye(s.size)
    Bs = B @ s
    sBs = float(s @ Bs)
    if sBs <= 0.0:
        return B
    return B - (Bs[:, None] * Bs) / sBs + (y[:, None] * y) / sy  # np.outer's own products


class _Prediction:
    """Caches the task evaluated at theta + u T for the last u SLSQP asked about."""

    def __init__(self, method: SequentialQuadraticProgramming, q: np.ndarray):
        self.method = method
        self.q = q
        self.step = method.T
        self.key: bytes | None = None
        self.ts: TaskState | None = None

    def at(self, u: np.ndarray, gradients: bool = True) -> TaskState:
        key = u.tobytes()
        if key != self.key or (gradients and self.ts is not None and self.ts.dA is None):
            self.ts = self.method.task.evaluate(self.q + u * self.step, gradients=gradients)
            self.key = key
        return self.ts  # type: ignore[return-value]


@register("sqp")
class SequentialQuadraticProgramming(TrackingMethod):
    Params = SQPParams
    thesis_T = 0.05
    gain_keys = ("alpha",)

    @classmethod
    def rate_settings(cls, T: float, fraction: float) -> dict:
        # the prediction keeps 1 - T / tau_e of the error: tau_e = T / c (c = 1: dead-beat)
        return {"settle_time": T / fraction}

    #: settings that turn the manipulability objective off: the minimum-norm baseline
    MIN_NORM: ClassVar[dict] = {"objective": "min_norm"}

    def needs_gradients(self) -> bool:
        return False  # it evaluates its own at theta + u T

    def solve(self, q: np.ndarray, ts: TaskState, ref: Reference) -> tuple[np.ndarray, StepInfo]:
        p: SQPParams = self.params  # type: ignore[assignment]
        lo, hi = self.velocity_bounds(q)
        tlo, thi = np.empty(self.n), np.empty(self.n)  # max(lo, u_prev - eps), min(hi, u_prev + eps)
        attempts = [(tlo, thi)] if trust_region_into(lo, hi, self.u_prev, float(p.epsilon), tlo, thi) else []
        attempts.append((lo, hi))
        iterations = 0
        solve = self._solve_osqp if p.solver == "osqp" else self._solve_within
        for k, (blo, bhi) in enumerate(attempts):
            u, ok, status, nit = solve(q, ts, ref, blo, bhi)
            iterations += nit
            if ok:
                if k == len(attempts) - 1 and len(attempts) > 1:
                    status = "ok (trust region relaxed)"
                return u, StepInfo(status=status, iterations=iterations)
        # Out of reach even without the trust region: the elastic step (constraints hard,
        # tracking least squares), marked degraded
        u_el = self.elastic_step(q, ts, ref)
        if u_el is not None:
            return u_el, StepInfo(
                status=f"degraded (elastic) after {status}", iterations=iterations, degraded=True
            )
        return u, StepInfo(status=status, iterations=iterations, fallback=True)

    def _solve_within(
        self, q: np.ndarray, ts: TaskState, ref: Reference, blo: np.ndarray, bhi: np.ndarray
    ) -> tuple[np.ndarray, bool, str, int]:
        p: SQPParams = self.params  # type: ignore[assignment]
        T = self.T
        pred = _Prediction(self, q)
        target = self._tracking_target(ts, ref)
        # midpoint: the period's mean of A(theta(t)) u by the trapezoid rule, (A(theta) + A(theta'))/2,
        # second-order like A(theta + u T / 2) but with no second kinematics pass per u.
        s_c = 0.5 if p.constraint_at == "midpoint" else 1.0
        A_now = s_c * ts.A if s_c < 1.0 else 0.0
        min_norm = p.objective == "min_norm"
        constrained = self.task.m > 0

        lam = p.damping

        def f(u):
            if min_norm:
                return 0.5 * float(u @ u)
            return -self._objective(pred.at(u))[0] / T + 0.5 * lam * float(u @ u)

        def df(u):
            if min_norm:
                return u.copy()
            return -self._objective(pred.at(u))[1] + lam * u

        def ceq(u):
            r = target - pred.at(u, gradients=not min_norm).p_e
            if constrained:
                A = A_now + s_c * pred.at(u).A
                r = np.concatenate((r, A @ u - (ref.v_d if s_c < 1.0 else ref.v_d_next)))
            return r

        def dceq(u):
            rows = [-T * pred.at(u, gradients=not min_norm).J_e[:3]]
            if constrained:
                c = pred.at(u)
                # d/du [(A_now + s A(theta + u T)) u] = A_now + s A' + s T [dA'/dtheta_i u]_i
                rows.append(A_now + s_c * c.A + s_c * T * (c.dA @ u).T)
            return np.vstack(rows)

        constraints = [{"type": "eq", "fun": ceq, "jac": dceq}]
        s_min = guard_target(self, ts.A)  # as in our loop: the constraint kept within reach
        if s_min is not None:

            def guard(u):
                return guard_row(self, pred.at(u).A, pred.at(u).dA, q + u * T, s_min)

            constraints.append({"type": "ineq", "fun": lambda u: -guard(u)[1], "jac": lambda u: guard(u)[0]})
        from scipy.optimize import minimize  # here: its import costs every process 0.2 s

        u0 = np.clip(self.u_prev, blo, bhi)
        res = minimize(
            f,
            u0,
            jac=df,
            method="SLSQP",
            bounds=list(zip(blo, bhi)),
            constraints=constraints,
            options={"maxiter": p.max_iter, "ftol": p.ftol},
        )
        u = np.asarray(res.x, dtype=float)
        residual = float(np.max(np.abs(ceq(u)))) if np.all(np.isfinite(u)) else np.inf
        # A feasible iterate is a valid command even when SLSQP stopped short of optimality.
        ok = residual <= p.feasibility_tol and np.all(u >= blo - 1e-12) and np.all(u <= bhi + 1e-12)
        status = "ok" if res.success and ok else f"{res.message} (residual {residual:.2e})"
        return u, bool(ok), status, int(res.nit)

    def _objective(self, s: TaskState) -> tuple[float, np.ndarray]:
        """s ((1 - alpha) F(w_b) + alpha F(w_r)) and its gradient at an evaluated prediction, s the
        soft start's weight (1 after ``manipulability.ramp_time``)."""
        p: SQPParams = self.params  # type: ignore[assignment]
        a, f = p.alpha, p.normalisation
        pb, pr = peaks_for(self.task, f)
        Fb, gb = normalised(s.w_b, s.grad_w_b, f, pb) if a < 1.0 else (0.0, 0.0)
        Fr, gr = normalised(s.w_r, s.grad_w_r, f, pr) if a > 0.0 else (0.0, 0.0)
        return self.soft_started((1 - a) * Fb + a * Fr, (1 - a) * gb + a * gr)

    def _tracking_target(self, ts: TaskState, ref: Reference) -> np.ndarray:
        """Where FK(theta + u T) must be: p_d(t + T), less the part of today's error kept (3.85)."""
        tau = self.params.settle_time
        if tau <= 0.0:
            return ref.p_d_next
        keep = max(0.0, 1.0 - self.T / tau)
        return ref.p_d_next - keep * (ref.p_d - ts.p_e)

    def _period_A(self, s: TaskState, A_now: np.ndarray | float, s_c: float) -> np.ndarray | None:
        """The constraint's A over the period at the prediction s (A_now + s_c A'), None without one."""
        return A_now + s_c * s.A if self.task.m else None

    def _residuals(
        self, s: TaskState, A: np.ndarray | None, s_c: float, u: np.ndarray, ref: Reference
    ) -> np.ndarray:
        r = self._target - s.p_e
        if A is not None:
            r = np.concatenate((r, A @ u - (ref.v_d if s_c < 1.0 else ref.v_d_next)))
        return r

    #: Lowest factor on the proximal weight |grad| / (100 w) after steps that did not reverse.
    PROXIMAL_FLOOR = 0.01

    def _solve_osqp(
        self, q: np.ndarray, ts: TaskState, ref: Reference, blo: np.ndarray, bhi: np.ndarray
    ) -> tuple[np.ndarray, bool, str, int]:
        from .dense_qp import DenseQP

        p: SQPParams = self.params  # type: ignore[assignment]
        T, n = self.T, self.n
        s_c = 0.5 if p.constraint_at == "midpoint" else 1.0
        A_now = s_c * ts.A if s_c < 1.0 else 0.0
        min_norm = p.objective == "min_norm"
        lam = 1.0 if min_norm else p.damping
        # near a loss of the constraint's rank, its conditioning is kept up by one more row
        s_min = guard_target(self, ts.A)
        name = "_dense_qp" if s_min is None else "_dense_qp_guard"
        qp = getattr(self, name, None)
        if qp is None:
            qp = DenseQP(eps=1e-10, max_iter=4000, kkt_first=p.kkt_first)
            setattr(self, name, qp)
        self._target = self._tracking_target(ts, ref)
        u = np.minimum(np.maximum(self.u_prev, blo), bhi)
        width = max(float((bhi - blo).max()), 1e-9)
        B = getattr(self, "_B", None) if self.steps else None
        B = np.zeros((n, n)) if B is None or min_norm else B
        status, it, converged, boost, du_last, gL_last, mult = "ok", 0, False, 1.0, None, None, None
        for it in range(1, p.max_iter + 1):
            s = self.task.evaluate(q + u * T, gradients=not min_norm or self.task.m > 0)
            g_obj = u if min_norm else -self._objective(s)[1]
            g = g_obj + lam * u if not min_norm else g_obj
            Jc, l_c, u_c = self._linearised_rows(s, A_now, s_c, u, ref, q, s_min)
            if du_last is not None and not min_norm and mult is not None:
                # BFGS on the Lagrangian's gradient (objective and constraint curvature together),
                # both ends with the last step's multipliers
                B = _bfgs_update(B, du_last, (g_obj - Jc.T @ mult) - gL_last)
            # Hessian: the objective's curvature (BFGS, kept from period to period) plus lambda I,
            # raised to a proximal weight when that alone would let no step reach a corner of the
            # box (module notes); scaled to a unit diagonal for OSQP's tolerances
            rho = lam if min_norm else max(lam, boost * float(np.abs(g_obj).max()) / (100.0 * width), 1e-12)
            P_s, g_s, lo_s, hi_s = np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n)
            # (B + rho I) / scale, g / scale, blo - u and bhi - u; scale = max diag(B + rho I)
            scale = scaled_step_problem_into(B, rho, g, blo, bhi, u, P_s, g_s, lo_s, hi_s)
            du, status, _ = qp.solve(P_s, g_s, Jc, l_c, u_c, lo_s, hi_s)
            if du is None and it == 1:
                return u, False, status, it
            if du is None:  # OSQP short of its tolerance on a refinement: keep the iterate
                break  # if it is feasible (checked below)
            mult = None if qp.last_y is None else qp.last_y * scale
            gL_last = None if mult is None else g_obj - Jc.T @ mult
            if du_last is not None and rho > lam:
                # too small a proximal weight shows as steps that reverse: raise it; steps that go
                # on in the same direction are held back by it (near an interior optimum of the
                # undamped objective it dwarfs the curvature that BFGS has found): lower it
                reverse = float(du @ du_last) < 0.0
                boost = boost * 4.0 if reverse else max(boost / 4.0, self.PROXIMAL_FLOOR)
            du_last = du
            u_next = np.empty(n)
            biggest = step_within_into(u, du, blo, bhi, u_next)  # u_next = min(max(u + du, blo), bhi)
            u = u_next
            if biggest * T < p.step_tol:
                converged = True
                break
        self._B = B
        if converged:
            return u, True, "ok", it
        return self._checked_iterate(q, u, A_now, s_c, ref, it)

    def _linearised_rows(
        self,
        s: TaskState,
        A_now: np.ndarray | float,
        s_c: float,
        u: np.ndarray,
        ref: Reference,
        q: np.ndarray,
        s_min: float | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The step's rows at the iterate u: tracking -T J_e, each constraint's A (at the period's
        end or midpoint, with its dA u term) and, near a rank loss, the guard row; their bounds."""
        T, m = self.T, self.task.m
        A = self._period_A(s, A_now, s_c)  # shared by the residuals and the rows
        c = self._residuals(s, A, s_c, u, ref)
        Jc = np.empty((3 + m + (s_min is not None), self.n))
        np.multiply(s.J_e[:3], -T, out=Jc[:3])  # -T J_e
        if A is not None:
            np.add(A, s_c * T * (s.dA @ u).T, out=Jc[3 : 3 + m])
        l_c = u_c = -c
        if s_min is not None:
            g_s, b_s = guard_row(self, s.A, s.dA, q + u * T, s_min)
            Jc[3 + m] = g_s
            l_c, u_c = np.append(-c, b_s), np.append(-c, GUARD_OPEN)
        return Jc, l_c, u_c

    def _checked_iterate(
        self, q: np.ndarray, u: np.ndarray, A_now: np.ndarray | float, s_c: float, ref: Reference, it: int
    ) -> tuple[np.ndarray, bool, str, int]:
        """The loop ended on the iteration limit, not on a negligible step: the last step's own
        linearisation error is second order in |du| T, so check the residual itself."""
        s = self.task.evaluate(q + u * self.T, gradients=False)
        residual = float(np.max(np.abs(self._residuals(s, self._period_A(s, A_now, s_c), s_c, u, ref))))
        ok = residual <= self.params.feasibility_tol
        return u, ok, "ok (iteration limit)" if ok else f"infeasible (residual {residual:.2e})", it
