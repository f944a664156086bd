"""Kinematic control, KC (thesis Section 3.1, Algorithm 2), with the well-posed constrained Jacobian.

u_p = K_p e_p + p_d_dot                                    (2.33)
u   = A^+ v_d + N_A u_f                                    (3.13)-(3.14), N_A = basis of ker A
u_f = J_r^+ (u_p - J_e A^+ v_d) + (I - J_r^+ J_r) N_A^T mu  (3.12), J_r = J_e N_A
mu  = k_b grad F(w_b) + k_r grad F(w_r) + k_q grad beta     (3.15)-(3.16), Table 3.4

u_p is (2.33). K_p follows the period by default: it is stated for T_0 = ``gain_period`` (the
thesis' 0.05 s) and applied as K_p T_0 / T, so the fraction of the error closed each period stays
K_p T_0 at any rate and the thesis' values hold exactly at its T (``gain_period: 0``: K_p in 1/s).
K_p T >= 2 (the sampled loop diverges) is rejected when the settings are validated.
F = w / max w (``normalisation: peak``, default) or log w (``log``) makes k_b and k_r
scale-free: the same gain gives the same push at any link, point or robot (see
:mod:`baxter_ctc.manipulability`); F(w) = w (``raw``) is the thesis' (3.15)-(3.16), whose
k_b = 1000 was tuned for w_b of F_4 (about 1e-4) and drives KC into a 15 mm error on a link whose
w_b is about 1e-2. A normalised gain k is a rate (1/s): near a maximum, where F ~ F* - c x^2 / 2,
the null-space flow x_dot = -k c x settles with time constant 1 / (k c) (c = 4 for Baxter's w_b
of F_4 at its peak, in either form), and is stable at period T while k c T < 2.

The rheonomic feed-forward, which subtracts J_e A^+ v_d before J_r^+, is ours, not the thesis'
(3.12): without it the A^+ v_d part of u moves the end-effector and the tracking feedback has to
undo it. The thesis splits the null-space terms between (3.12) (mu_r on the free velocities)
and (3.13) (mu_b projected by I - J_b^+ J_b). With position-only S that second projector lets joints 1..b
move the end-effector, so both gradients are projected together into ker [J_e; A], which moves
neither the end-effector nor the constrained point. Several constraints stack into A. Velocity
limits are met by first shrinking the null-space term, then scaling the task term (its direction
kept): the tracking term is then the elastic step of the base class (constraints hard, tracking
least squares, marked degraded); ``velocity_limiting: clip`` clips joint by joint as the thesis
does. Angle limits are met by the beta term and by the one-period bound of the base class.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..constraints import null_space_basis
from ..manipulability import NORMALISATIONS, check_loop_gain, gain_at, normalised, peaks_for
from ..schema import setting
from ..task import TaskState
from ._linalg import stacked_solution_into
from .base import MethodParams, Reference, StepInfo, TrackingMethod, register

_NO_MU = np.zeros(0)  # mu of no secondary objective: the kernel then leaves u_null at 0


@dataclass
class KCParams(MethodParams):
    T: float = setting(0.05, doc="sampling period", unit="s", lo=1e-4, hi=1.0)
    K_p: list[float] = setting(
        [2.5, 3.0, 3.75], doc="K_p, proportional gains per axis", unit="1/s", lo=0.0, length=3, live=True
    )
    k_b: float = setting(
        0.0,
        doc="k_b, gain on grad F(w_b), F = w_b / max w_b (peak), log w_b (log) or w_b (raw) (3.15)",
        unit="1/s",
        lo=0.0,
        hi=1e6,
        live=True,
    )
    k_r: float = setting(0.0, doc="k_r, gain on grad F(w_r) (3.16)", unit="1/s", lo=0.0, hi=1e6, live=True)
    k_q: float = setting(
        0.0, doc="K_0, gain on the joint-limit index beta (Table 3.4)", lo=0.0, hi=1e6, live=True
    )
    velocity_limiting: str = setting(
        "scale",
        doc="keep within the speed limits by shrinking the "
        "null-space term, then the task term, or by clipping each joint "
        "(thesis)",
        choices=("scale", "clip"),
    )
    gain_period: float = setting(
        0.05,
        doc="T_0, the period K_p is stated for: the gain applied at T is "
        "K_p T_0 / T, keeping the per-period fraction K_p T_0 (the thesis' K_p at its "
        "T = 0.05 s); 0: K_p in 1/s at any T",
        unit="s",
        lo=0.0,
        hi=1.0,
    )

    def __post_init__(self) -> None:
        check_loop_gain("methods.kc.K_p", gain_at(list(self.K_p), self.T, self.gain_period), self.T)

    normalisation: str = setting(
        "peak",
        doc="index form of the gains: w / max w over the joint ranges "
        "(scale-free), log w (scale-free), or raw w (thesis)",
        choices=NORMALISATIONS,
    )


def joint_limit_gradient(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """grad beta for beta = -1/(2n) sum((q_i - mid_i) / (upper_i - lower_i))^2 (Table 3.4)."""
    span = upper - lower
    mid = 0.5 * (upper + lower)
    return -(q - mid) / (q.size * span**2)


@register("kc")
class KinematicControl(TrackingMethod):
    Params = KCParams
    thesis_T = 0.05
    gain_keys = ("k_b", "k_r")
    closed_form = True
    #: settings that turn the manipulability objective off: the minimum-norm baseline
    MIN_NORM: ClassVar[dict] = {"k_b": 0.0, "k_r": 0.0}

    def set_rate_limit(self, a_max: np.ndarray | float | None) -> None:
        """KC plans without the rate window and leaves the command-rate limit to the controller's
        limiter. Why: its closed form cannot trade inside a window of a_max T; every binding
        step went to the elastic step, whose answer sat on the window's opposite edge each
        period. At T = 2 ms that was a 2-cycle for the whole run (e0's command change flipped
        sign 1998 times in 2000 periods, 0.0099 rad/s RMS per period, every other step
        degraded), against 0.0011 rad/s with the limiter alone, which binds only in the first
        periods from rest. At the thesis' T the window never binds, so nothing else changes."""
        super().set_rate_limit(None)

    def needs_gradients(self) -> bool | str:
        if self.params.k_r:
            return True
        return "w_b" if self.params.k_b else False  # grad w_r's cost only when it is used

    def solve(self, q: np.ndarray, ts: TaskState, ref: Reference) -> tuple[np.ndarray, StepInfo]:
        p: KCParams = self.params  # type: ignore[assignment]
        Je = ts.J_e[:3]
        u_p = np.asarray(gain_at(list(p.K_p), p.T, p.gain_period)) * (ref.p_d - ts.p_e) + ref.p_d_dot
        mu = self.secondary_gradient(q, ts)
        u_task, u_null = self.stacked_solution(Je, ts.A, u_p, ref.v_d, mu)
        if u_task is None:
            u_task, u_null = self.nested_solution(Je, ts.A, u_p, ref.v_d, mu)
        lo, hi = self.velocity_bounds(q)
        u, info = self._limit(u_task, u_null, p.velocity_limiting, lo, hi)
        guard = self.guard_rows(q, ts)
        if guard is not None and float(guard[0] @ u) < guard[1]:
            info.status = "velocity-limited"  # would take A out of reach: the elastic step keeps it
        if info.status == "velocity-limited":
            # the task itself is beyond the speed or angle limits: elastic step, constraints kept
            u_el = self.elastic_step(q, ts, ref)
            if u_el is not None:
                return u_el, StepInfo(status="degraded (elastic)", iterations=1, degraded=True)
        return u, info

    def secondary_gradient(self, q: np.ndarray, ts: TaskState) -> np.ndarray | None:
        """mu = k_b grad w_b + k_r grad w_r + K_0 grad beta, or None when every gain is zero."""
        p: KCParams = self.params  # type: ignore[assignment]
        mu = None
        f = p.normalisation
        if p.k_b or p.k_r:
            pb, pr = peaks_for(self.task, f)
        if p.k_b:
            mu = p.k_b * normalised(ts.w_b, ts.grad_w_b, f, pb)[1]
        if p.k_r:
            mu = p.k_r * normalised(ts.w_r, ts.grad_w_r, f, pr)[1] + (0.0 if mu is None else mu)
        if p.k_q:
            mu = p.k_q * joint_limit_gradient(q, self.limits.lower, self.limits.upper) + (
                0.0 if mu is None else mu
            )
        return None if mu is None else self.soft_started(mu)[0]

    #: Below this reciprocal condition number squared of K K^T the stacked solve hands over to the
    #: SVD-based nested one, whose pseudo-inverses truncate the near-singular directions.
    STACKED_RCOND = 1e-12

    def stacked_solution(
        self, Je: np.ndarray, A: np.ndarray, u_p: np.ndarray, v_d: np.ndarray, mu: np.ndarray | None
    ) -> tuple[np.ndarray | None, np.ndarray]:
        """(u_task, u_null) of (3.12)-(3.14) from one (m + 3)-square solve, or (None, _) near a
        singularity.

        With K = [A; J_e] of full row rank, A^+ v_d + N_A J_r^+ (u_p - J_e A^+ v_d) is the
        minimum-norm solution of K u = [v_d; u_p], K^T (K K^T)^-1 [v_d; u_p], and N_A (I - J_r^+ J_r)
        N_A^T mu = (I - K^+ K) mu: the nested pseudo-inverses and the SVD of A collapse to a single
        small solve; the Cholesky factor's diagonal tells whether K is well conditioned. One
        compiled call (:func:`._linalg.stacked_solution_into`).
        """
        u_task, u_null = np.empty(self.n), np.empty(self.n)
        ok = stacked_solution_into(
            A, Je, v_d, u_p, _NO_MU if mu is None else mu, self.STACKED_RCOND, u_task, u_null
        )
        return (u_task, u_null) if ok else (None, np.zeros(self.n))

    def nested_solution(
        self, Je: np.ndarray, A: np.ndarray, u_p: np.ndarray, v_d: np.ndarray, mu: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(u_task, u_null) exactly as (3.12)-(3.14) compose them, with truncated pseudo-inverses:
        defined at singular configurations too."""
        if A.shape[0]:
            u0 = np.linalg.pinv(A) @ v_d
            N = null_space_basis(A, self.n)
        else:
            u0 = np.zeros(self.n)
            N = np.eye(self.n)
        Jr = Je @ N
        Jr_pinv = np.linalg.pinv(Jr, rcond=1e-8)
        u_task = u0 + N @ (Jr_pinv @ (u_p - Je @ u0))
        u_null = np.zeros(self.n)
        if mu is not None and np.any(mu):
            z = N.T @ mu
            u_null = N @ (z - Jr_pinv @ (Jr @ z))
        return u_task, u_null

    def _limit(
        self, u_task: np.ndarray, u_null: np.ndarray, mode: str, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, StepInfo]:
        """Meet the speed limits and the one-period angle bounds lo <= u <= hi, giving way in the
        secondary (null-space) term first."""
        vmax = self.vmax
        u = u_task + u_null
        if (u >= lo).all() and (u <= hi).all():
            return u, StepInfo(status="ok", iterations=1)
        if mode == "clip":  # the thesis: clip each joint, whatever that does to the task
            return np.clip(u, -vmax, vmax), StepInfo(status="velocity-clipped", iterations=1)
        if (u_task >= lo).all() and (u_task <= hi).all():
            # largest s in [0, 1] with lo <= u_task + s u_null <= hi, joint by joint
            with np.errstate(divide="ignore", invalid="ignore"):
                room = np.where(
                    u_null > 0, (hi - u_task) / u_null, np.where(u_null < 0, (lo - u_task) / u_null, np.inf)
                )
            s = float(np.clip(np.min(room), 0.0, 1.0))
            return u_task + s * u_null, StepInfo(status="null-space term scaled", iterations=1)
        peak = float(np.max(np.abs(u_task) / vmax))
        return u_task / max(peak, 1.0), StepInfo(status="velocity-limited", iterations=1)
