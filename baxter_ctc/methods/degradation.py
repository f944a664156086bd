"""Degraded tracking: when the task and the constraints cannot all be met, say so once, and why.

The methods meet an incompatible task (a constraint point asked to go where the arm cannot take it
while tracking, w_r -> 0 as [J_e; A] loses rank, a joint limit in the way) with the elastic step of
:meth:`.base.TrackingMethod.elastic_step`: the constraints and the bounds stay hard, tracking
becomes a least-squares goal, so the error grows as smoothly as the limits force and shrinks again
when the task comes back into reach. Such steps are marked ``degraded`` (they are a designed mode,
not a failed solve, so they are not counted as fallbacks).

:func:`note_step` logs one warning line when a degraded episode starts (time, w_r and the cause:
the joint whose angle, speed or rate limit binds, or the rank loss of [J_e; A]) and one info line
when it ends, ``EPISODE_GAP_S`` after its last degraded step; metrics.json records the time spent
degraded.
"""

from __future__ import annotations

import logging

import numpy as np

LOG = logging.getLogger("baxter_ctc.methods")

#: sigma_min / sigma_max of [J_e; A] below which the cause is reported as a rank loss.
RANK_LOSS_RATIO = 1e-2


def diagnose(method, q: np.ndarray, ts, u: np.ndarray) -> str:
    """Why the exact task is out of reach at q with command u: the limiting joints, else rank loss."""
    lo, hi = method.velocity_bounds(q)
    names = getattr(method.task.kinematics, "joint_names", None) or [
        f"joint {i + 1}" for i in range(method.n)
    ]
    tol = 1e-9 * np.maximum(1.0, method.vmax)
    window = method.rate_window()
    causes = []
    for i in range(method.n):
        for side, bound, limit in (
            ("upper", hi[i], method.limits.upper[i]),
            ("lower", lo[i], method.limits.lower[i]),
        ):
            if (
                abs(u[i] - bound) <= tol[i]
                and window is not None
                and abs(bound - window[side == "upper"][i]) <= tol[i]
            ):
                causes.append(f"{names[i]} at its rate limit ({method.a_max[i]:g} rad/s^2)")
            elif abs(u[i] - bound) <= tol[i] and abs(bound) < method.vmax[i] - tol[i]:
                causes.append(f"{names[i]} at its {side} angle limit ({limit:+.3f} rad)")
            elif abs(u[i] - bound) <= tol[i]:
                causes.append(f"{names[i]} at its speed limit ({method.vmax[i]:g} rad/s)")
    s = np.linalg.svd(np.vstack((ts.J_e[:3], ts.A)), compute_uv=False)
    ratio = float(s[-1] / s[0]) if s[0] > 0 else 0.0
    if ratio < RANK_LOSS_RATIO:
        causes.append(f"[J_e; A] near rank loss (sigma_min/sigma_max {ratio:.1e})")
    return ", ".join(dict.fromkeys(causes)) or "tracking and constraints incompatible within the bounds"


#: An episode ends only after this long (s of trajectory time) without a degraded step: a run
#: that flickers in and out (KC at 500 Hz, its command at the rate limit every other period) is
#: one episode with one warning, not a warning per period.
EPISODE_GAP_S = 0.5


def note_step(method, q: np.ndarray, ts, ref, u: np.ndarray, info) -> None:
    """Track degraded episodes on ``method``; warn once when one starts, inform when it ends."""
    if method.steps == 1:  # first step after reset()
        method.degraded_since = None
        method.degraded_steps = 0
        method.degraded_last = None
    bad = info.degraded or info.fallback
    since = getattr(method, "degraded_since", None)
    if bad:
        method.degraded_steps = getattr(method, "degraded_steps", 0) + 1
        method.degraded_last = ref.t
        if since is None:
            method.degraded_since = ref.t
            method.episode_steps = 0
            info.cause = info.cause or diagnose(method, q, ts, u)
            LOG.warning(
                "t = %.3f s: %s: tracking degraded (w_r = %.4g): %s; constraints kept, "
                "tracking error allowed to grow",
                ref.t,
                method.name,
                ts.w_r,
                info.cause,
            )
        method.episode_steps = getattr(method, "episode_steps", 0) + 1
    elif since is not None and ref.t - method.degraded_last >= EPISODE_GAP_S - 1e-9:
        LOG.info(
            "t = %.3f s: %s: tracking back in reach after %.3f s (%d degraded steps)",
            ref.t,
            method.name,
            method.degraded_last - since,
            method.episode_steps,
        )
        method.degraded_since = None


# -- keeping the constraint within reach ----------------------------------------------------------

#: The constraint's conditioning floor is the peak |v_d| over this fraction of the slowest joint's
#: speed limit: at the floor, meeting v_d asks for at most half the speed limit.
GUARD_SPEED_FRACTION = 0.5
#: The guard is a row of the step's QP only while the conditioning is below this many floors.
GUARD_BAND = 8.0
#: Time constant of the guard (s): s may approach the floor no faster than (s - floor) / tau, and
#: climbs back at that rate from below it (a control barrier; a one-period bound s' >= floor let
#: the arm, its command rate-limited, coast through the floor).
GUARD_TIME = 1.0
#: Upper end of the guard's one-sided row (OSQP treats 1e30 as infinity).
GUARD_OPEN = 1e30


def constraint_conditioning(A: np.ndarray, dA: np.ndarray | None = None) -> tuple[float, np.ndarray | None]:
    """s = det(A A^T)^(1 / 2m), the geometric mean of A's singular values, and (with dA) its gradient.

    Why: a rheonomic v_d needs |u| of about |v_d| / s, so where s -> 0 (for one row, |A| -> 0:
    the point's velocity along D can no longer be made, as on an outstretched arm) no command
    keeps the constraint. d log s / d theta_i = tr((A A^T)^-1 A (dA/dtheta_i)^T) / m.
    """
    m = A.shape[0]
    G = A @ A.T
    det = float(np.linalg.det(G))
    if det <= 0.0:
        return 0.0, None if dA is None else np.zeros(A.shape[1])
    s = det ** (0.5 / m)
    if dA is None:
        return s, None
    return s, (s / m) * np.einsum("mn,imn->i", np.linalg.solve(G, A), dA)


def guard_floor(method) -> float:
    """The conditioning floor: the largest |v_d| the run has asked for (``method.v_d_peak``, so
    that a v_d through zero does not let the arm straighten before it grows again) over
    GUARD_SPEED_FRACTION of the slowest speed limit; 0 (no guard) for a scleronomic constraint."""
    peak = getattr(method, "v_d_peak", 0.0)
    if not peak:  # no v_d yet (or a scleronomic one): no floor, whatever the speed limits
        return 0.0
    return peak / (GUARD_SPEED_FRACTION * float(np.min(method.vmax)))


def guard_target(method, A: np.ndarray, band: bool = True) -> float | None:
    """The least s that theta + u T may have: s + (T / GUARD_TIME) (floor - s), so that s nears
    the floor at most exponentially and, below it, climbs back; None when there is no floor or
    (with ``band``) while s is well above it. With it the constraints stay hard and the tracking
    gives way (the step becomes the elastic one)."""
    floor = guard_floor(method)
    if not A.shape[0] or floor <= 0.0:
        return None
    s = constraint_conditioning(A)[0]
    if band and s >= GUARD_BAND * floor:
        return None
    return s + min(1.0, method.T / GUARD_TIME) * (floor - s)


def guard_row(method, A: np.ndarray, dA: np.ndarray | None, q: np.ndarray, target: float):
    """(g, b): the guard s(theta + u T) >= target linearised at theta, g . u >= b."""
    if dA is None:
        dA = method.task.evaluate(q).dA
    s, grad = constraint_conditioning(A, dA)
    return method.T * grad, target - s
