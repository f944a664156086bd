"""Damped least squares, DLS: the classic singularity-robust baseline (not one of the thesis' methods).

The tracking and constraint rows are stacked into one task and solved together, with no priority:

K = [J_e; A],  r = [u_p; v_d],  u_p = K_p e_p + p_d_dot                      (2.33)
u = K^T (K K^T + lambda^2 I)^-1 r + (I - K^T (K K^T + lambda^2 I)^-1 K) mu,  mu = k_b grad w_b + k_r grad w_r

The damping grows as the smallest singular value sigma_min of K falls below a threshold epsilon
(the numerically filtered damping of Maciejewski and Klein, as used by Chiaverini, after Nakamura
and Hanafusa's singularity-robust inverse):

lambda^2 = lambda_max^2 (1 - (sigma_min / epsilon)^2)  if sigma_min < epsilon,  else 0.

Far from a singularity this is the exact minimum-norm solution of K u = r, the same command as
KC's stacked solve with the same gains; near one it trades accuracy, on the constraint as much as
on tracking, for bounded joint speeds. That is the contrast with the thesis' methods, which keep
the constraint first. One SVD of K gives sigma_min and the damped solution. A command beyond the
speed limits is scaled down as a whole, keeping its direction; the base class then bounds it by
the angle limits one period ahead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..schema import setting
from ..task import TaskState
from .base import MethodParams, Reference, StepInfo, TrackingMethod, register


@dataclass
class DLSParams(MethodParams):
    T: float = setting(0.05, doc="sampling period", unit="s", lo=1e-4, hi=1.0)
    K_p: list[float] = setting(
        [2.5, 3.0, 3.75],
        doc="K_p, proportional gains per axis (KC's defaults)",
        unit="1/s",
        lo=0.0,
        length=3,
        live=True,
    )
    lambda_max: float = setting(
        0.02,
        doc="lambda_max, the damping reached as sigma_min -> 0 (units of "
        "K's singular values, m/rad for displacement rows)",
        lo=0.0,
        live=True,
    )
    epsilon: float = setting(
        0.02, doc="epsilon, the sigma_min below which damping starts", lo=0.0, lo_open=True, live=True
    )
    k_b: float = setting(0.0, doc="k_b, gain on grad w_b in the (damped) null space of K", lo=0.0, live=True)
    k_r: float = setting(0.0, doc="k_r, gain on grad w_r in the (damped) null space of K", lo=0.0, live=True)


def damping(sigma_min: float, lambda_max: float, epsilon: float) -> float:
    """lambda^2 for the smallest singular value sigma_min: zero above epsilon, lambda_max^2 at 0."""
    if sigma_min >= epsilon:
        return 0.0
    return lambda_max**2 * (1.0 - (sigma_min / epsilon) ** 2)


@register("dls")
class DampedLeastSquares(TrackingMethod):
    Params = DLSParams
    gain_keys = ("k_b", "k_r")
    closed_form = True

    def needs_gradients(self) -> bool:
        return bool(self.params.k_b or self.params.k_r)

    def solve(self, q: np.ndarray, ts: TaskState, ref: Reference) -> tuple[np.ndarray, StepInfo]:
        p: DLSParams = self.params  # type: ignore[assignment]
        u_p = np.asarray(p.K_p) * (ref.p_d - ts.p_e) + ref.p_d_dot
        K = np.concatenate((ts.J_e[:3], ts.A)) if ts.A.shape[0] else ts.J_e[:3]
        r = np.concatenate((u_p, ref.v_d)) if ts.A.shape[0] else u_p
        U, s, Vt = np.linalg.svd(K, full_matrices=False)
        lam2 = damping(float(s[-1]), p.lambda_max, p.epsilon)
        d = s * s + lam2
        gain = np.divide(s, d, out=np.zeros_like(s), where=d > 1e-24)  # 1 / s undamped, 0 if rank is lost
        u = Vt.T @ (gain * (U.T @ r))
        if p.k_b or p.k_r:
            (mu,) = self.soft_started(p.k_b * ts.grad_w_b + p.k_r * ts.grad_w_r)
            u = u + mu - Vt.T @ (gain * s * (Vt @ mu))
        status = "ok" if lam2 == 0.0 else f"damped (sigma_min {s[-1]:.3g})"
        peak = float(np.max(np.abs(u) / self.vmax))
        if peak > 1.0:
            u, status = u / peak, status + ", velocity-limited"
        return u, StepInfo(status=status, iterations=1)
