"""Quadratic programming, QP (thesis Section 3.2, (3.27)-(3.28), Algorithm 3), solved with OSQP.

min_u  1/2 u^T P u - (alpha_b grad F(w_b) + alpha_r grad F(w_r))^T u
s.t.   J_e u = p_d_dot + k_1 e_p                     (3.28a) tracking
       A u   = v_d                                   (3.28b) constraints, stacked
       max(-vmax, (theta^- - theta)/T) <= u <= min(vmax, (theta^+ - theta)/T)   (3.28c-d)

P = [-(alpha_b H_Fb + alpha_r H_Fr)]_+ + lambda I, F = w / max w (``normalisation: peak``,
default), log w (``log``) or w (``raw``, the thesis). Normalised, the weights are scale-free (see
:mod:`baxter_ctc.manipulability`): grad F is of order one per radian whatever the link, so the
damping lambda = 1 no longer swamps it as it swamped grad w_b (about 1e-4: +0.2 % W_b over a
minimum-norm run), and alpha / lambda is a rate like KC's k_b. k_1 follows the period like KC's K_p: stated for T_0 = ``gain_period`` (the thesis' 0.012 s),
applied as k_1 T_0 / T; k_1 T >= 2 is rejected at validation. The thesis' objective -1/2 u^T H u may be
non-convex (H is the Hessian of a function being maximised); we keep only its positive
semidefinite part (eigenvalues clipped at zero) and add the damping lambda ||u||^2 / 2, so the QP
is strictly convex and its solution unique. With both alphas zero (the preliminary experiment)
the objective is lambda ||u||^2 / 2: the minimum-norm command.

Gradients are exact, and so is w_b's Hessian with position-only tracking (closed-form second
derivatives of the Jacobian); w_r's Hessian is the central difference of its exact gradient (step
1e-5). With ``derivatives: thesis`` all come from finite differences of w with delta = 0.01
(3.25)-(3.26).
OSQP is set up once and warm-started (:class:`.dense_qp.DenseQP`), and runs only when a bound is
active: otherwise the equality-constrained minimiser, one KKT solve, is already the solution.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.linalg.lapack import dsyevd as _dsyevd

from ..manipulability import (
    NORMALISATIONS,
    check_loop_gain,
    gain_at,
    identity,
    normalised,
    normalised_hessian,
    peaks_for,
)
from ..schema import setting
from ..task import TaskState
from .base import MethodParams, Reference, StepInfo, TrackingMethod, register
from .dense_qp import DenseQP


@dataclass
class QPParams(MethodParams):
    T: float = setting(0.012, doc="sampling period", unit="s", lo=1e-4, hi=1.0)
    k_1: float = setting(
        6.0, doc="k_1, feedback gain of the tracking equality (3.28a)", unit="1/s", lo=0.0, live=True
    )
    alpha_b: float = setting(
        0.0,
        doc="alpha_b, weight of F(w_b), F = w_b / max w_b (peak), log w_b (log) or w_b (raw)",
        lo=0.0,
        hi=1e6,
        live=True,
    )
    alpha_r: float = setting(0.0, doc="alpha_r, weight of F(w_r)", lo=0.0, hi=1e6, live=True)
    gain_period: float = setting(
        0.012,
        doc="T_0, the period k_1 is stated for: the gain applied at T is "
        "k_1 T_0 / T (the thesis' k_1 at its T = 0.012 s); 0: k_1 in 1/s at any T",
        unit="s",
        lo=0.0,
        hi=1.0,
    )

    def __post_init__(self) -> None:
        check_loop_gain("methods.qp.k_1", gain_at(self.k_1, self.T, self.gain_period), self.T)

    normalisation: str = setting(
        "peak",
        doc="objective form: w / max w over the joint ranges (scale-free), "
        "log w (scale-free), or raw w (thesis)",
        choices=NORMALISATIONS,
    )
    damping: float = setting(
        1.0,
        doc="lambda, weight of ||u||^2/2 that makes the QP strictly convex",
        lo=0.0,
        lo_open=True,
        hi=1e6,
        live=True,
    )
    derivatives: str = setting(
        "exact",
        doc="exact gradients and w_b Hessian (w_r's: central differences "
        "of its gradient), thesis finite differences (delta 0.01), or exact "
        "gradient with no Hessian",
        choices=("exact", "thesis", "gradient_only"),
    )
    delta: float = setting(0.01, doc="delta of the thesis' finite differences", unit="rad", lo=1e-8, hi=0.5)
    eps: float = setting(1e-8, doc="OSQP absolute and relative tolerance", lo=1e-12, hi=1e-2)
    max_iter: int = setting(4000, doc="OSQP iteration limit", lo=10)
    kkt_first: bool = setting(
        True,
        doc="try the equality-constrained minimiser (one KKT solve) first; "
        "OSQP runs when a bound is active. false: OSQP every step",
    )


def psd_part(H: np.ndarray) -> np.ndarray:
    """Nearest positive semidefinite matrix (Frobenius): clip negative eigenvalues."""
    Hs = 0.5 * (H + H.T)
    vals, vecs, info = _dsyevd(Hs)  # LAPACK directly: half the time of np.linalg.eigh at 7 x 7
    if info != 0:
        vals, vecs = np.linalg.eigh(Hs)
    return (vecs * np.maximum(vals, 0.0)) @ vecs.T


@register("qp")
class QuadraticProgramming(TrackingMethod):
    Params = QPParams
    thesis_T = 0.012
    gain_keys = ("alpha_b", "alpha_r")
    #: settings that turn the manipulability objective off: the minimum-norm baseline
    MIN_NORM: ClassVar[dict] = {"alpha_b": 0.0, "alpha_r": 0.0}

    @classmethod
    def rate_settings(cls, T: float, fraction: float) -> dict:
        return {"k_1": fraction / T, "gain_period": 0}

    def needs_gradients(self) -> bool | str:
        if self.params.alpha_r:
            return True
        return "w_b" if self.params.alpha_b else False  # grad w_r's cost only when it is used

    def reset(self, q0: np.ndarray) -> None:
        super().reset(q0)
        self._solver = None

    def _objective_gradient(self, ts: TaskState) -> np.ndarray:
        p: QPParams = self.params  # type: ignore[assignment]
        f = p.normalisation
        pb, pr = peaks_for(self.task, f)
        g = p.alpha_b * normalised(ts.w_b, ts.grad_w_b, f, pb)[1]
        if p.alpha_r:  # grad w_r is only evaluated when it is used (evaluate(gradients="w_b"))
            g = g + p.alpha_r * normalised(ts.w_r, ts.grad_w_r, f, pr)[1]
        return g

    def _weighted_w(self, q: np.ndarray) -> float:
        p: QPParams = self.params  # type: ignore[assignment]
        ts = self.task.evaluate(q, gradients=False)
        f = p.normalisation
        pb, pr = peaks_for(self.task, f)
        return sum(
            a * normalised(w, np.zeros(1), f, ref)[0]
            for a, w, ref in ((p.alpha_b, ts.w_b, pb), (p.alpha_r, ts.w_r, pr))
            if a
        )

    def objective_model(self, q: np.ndarray, ts: TaskState) -> tuple[np.ndarray, np.ndarray]:
        """(grad, Hessian) of alpha_b w_b + alpha_r w_r at q."""
        p: QPParams = self.params  # type: ignore[assignment]
        n = self.n
        if p.alpha_b == 0.0 and p.alpha_r == 0.0:
            return np.zeros(n), np.zeros((n, n))
        E = identity(n)  # read-only: the difference quotients only read its rows
        if p.derivatives == "thesis":
            d = p.delta
            f0 = self._weighted_w(q)
            fp = np.array([self._weighted_w(q + d * E[i]) for i in range(n)])
            fm = np.array([self._weighted_w(q - d * E[i]) for i in range(n)])
            g = (fp - fm) / (2 * d)
            H = np.empty((n, n))
            for i in range(n):
                H[i, i] = (fp[i] - 2 * f0 + fm[i]) / d**2
                for j in range(i + 1, n):
                    fpp = self._weighted_w(q + d * (E[i] + E[j]))
                    fmm = self._weighted_w(q - d * (E[i] + E[j]))
                    H[i, j] = H[j, i] = (fpp - fp[i] - fp[j] + 2 * f0 - fm[i] - fm[j] + fmm) / (2 * d * d)
            return g, H
        g = self._objective_gradient(ts)
        if p.derivatives == "gradient_only":
            return g, np.zeros((n, n))
        # w_b's Hessian is closed form for position-only tracking; otherwise, and for w_r, central
        # differences of the exact gradients. w_b depends on theta_1..b only, so its differences
        # need the first b columns and only F_b's kinematics; w_r needs every column.
        h = 1e-5
        H = np.zeros((n, n))
        f = p.normalisation
        pb, pr = peaks_for(self.task, f)
        if p.alpha_b and self.task.selection == "position":
            w, gw, Hw = self.task.w_b_hessian(ts)
            H += p.alpha_b * normalised_hessian(w, gw, Hw, f, pb)
        elif p.alpha_b:
            for i in range(self.task.b):
                gp = normalised(*self.task.w_b_and_gradient(q + h * E[i]), f, pb)[1]
                gm = normalised(*self.task.w_b_and_gradient(q - h * E[i]), f, pb)[1]
                H[:, i] += p.alpha_b * (gp - gm) / (2 * h)
        if p.alpha_r:
            for i in range(n):
                sp, sm = self.task.evaluate(q + h * E[i]), self.task.evaluate(q - h * E[i])
                gp = normalised(sp.w_r, sp.grad_w_r, f, pr)[1]
                gm = normalised(sm.w_r, sm.grad_w_r, f, pr)[1]
                H[:, i] += p.alpha_r * (gp - gm) / (2 * h)
        return g, 0.5 * (H + H.T)

    def solve(self, q: np.ndarray, ts: TaskState, ref: Reference) -> tuple[np.ndarray, StepInfo]:
        p: QPParams = self.params  # type: ignore[assignment]
        n = self.n
        g, H = self.objective_model(q, ts)
        g, H = self.soft_started(g, H)  # manipulability.ramp_time
        P = psd_part(-H) + p.damping * identity(n)
        Je = ts.J_e[:3]
        M = np.concatenate((Je, ts.A))  # both 2-D: vstack's own checks cost more than the copy
        b = np.concatenate((ref.p_d_dot + gain_at(p.k_1, p.T, p.gain_period) * (ref.p_d - ts.p_e), ref.v_d))
        lo_u, hi_u = self.velocity_bounds(q)
        if self._solver is None:
            self._solver = DenseQP(p.eps, p.max_iter, kkt_first=p.kkt_first)
        guard = self.guard_rows(q, ts)
        if guard is None:
            u, status, iterations = self._solver.solve(P, -g, M, b, b, lo_u, hi_u)
        else:  # near a loss of the constraint's rank: its conditioning guard as one more row
            from .degradation import GUARD_OPEN

            if getattr(self, "_guarded", None) is None:
                self._guarded = DenseQP(p.eps, p.max_iter, kkt_first=p.kkt_first)
            u, status, iterations = self._guarded.solve(
                P, -g, np.vstack((M, guard[0])), np.append(b, guard[1]), np.append(b, GUARD_OPEN), lo_u, hi_u
            )
        if u is None:  # tracking and constraints out of reach together: elastic step
            u = self.elastic_step(q, ts, ref)
            return u, StepInfo(
                status=f"degraded (elastic) after {status}",
                iterations=iterations,
                fallback=u is None,
                degraded=u is not None,
            )
        return u, StepInfo(status=status, iterations=iterations)
