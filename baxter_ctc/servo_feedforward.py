"""Servo feed-forward: the command under which the velocity servos reach the planned speed.

Every method plans a joint velocity v for the period [t, t + T) and, commanded as it is, hands it
to velocity servos. Each servo pushes tau = K_v (u - theta_dot); with gravity compensated,

    M(theta) theta_ddot = K_v (u - theta_dot)          (velocity-product loads left out),

so a change of plan from v_prev to v is followed only with the arm's inertia over the servo gains
(M_jj / kv_j: 0.4 to 3.7 ms on Baxter), and through M's off-diagonal terms each joint's change
disturbs the others. At T = 2 ms that lag is where most of the tip and constraint error of a run
comes from. Commanding

    u = v + g K_v^-1 M(theta) (v - v_prev) / T

adds the torque of the planned change of speed, spread over the period, so that theta_dot
reaches v instead of lagging it (g = 1: the model's full feed-forward). M is the rigid-body
inertia of the URDF (Pinocchio's CRBA, the same numbers as MuJoCo's to 1e-15) plus the gear
trains' reflected inertia (``sim.armature``); K_v is ``sim.kv``. On a plant whose servos are not
these (the real Baxter's firmware), set the gain from a measured step response or leave it 0.

The result stays within the speed and angle limits the method planned under
(:meth:`~baxter_ctc.methods.base.TrackingMethod.limit_bounds`), so the feed-forward can never drive
a joint past its limit. Stops, holds and lead-in periods send their zero command unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from .kernels import IN1, IN2, OUT1

__all__ = ["ServoFeedforward", "feedforward_into"]


#: one signature of any-layout arrays, compiled (or loaded from the cache) at import: an input of
#: another layout or a read-only one must never compile a new version in a control period
@numba.njit(numba.types.boolean(IN2, IN1, IN1, IN1, IN1, IN1, IN1, OUT1), cache=True, nogil=True)
def feedforward_into(
    M_upper: np.ndarray,
    armature: np.ndarray,
    row_gain: np.ndarray,
    v: np.ndarray,
    v_prev: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    u: np.ndarray,
) -> bool:
    """u = clip(v + row_gain (M + diag(armature)) (v - v_prev), lo, hi), M from CRBA's upper
    triangle; False (u unusable) when a value is not finite.

    Why compiled: from numpy the mirror, the product and the clip were a dozen calls, 10 us of a
    1 kHz period; this is one (test_servo_feedforward checks it against the numpy formula).
    """
    n = v.shape[0]
    finite = True
    for i in range(n):
        s = armature[i] * (v[i] - v_prev[i])
        for j in range(n):
            m = M_upper[i, j] if i <= j else M_upper[j, i]
            s += m * (v[j] - v_prev[j])
        x = v[i] + row_gain[i] * s
        x = hi[i] if x > hi[i] else x
        x = lo[i] if x < lo[i] else x
        finite = finite and np.isfinite(x)
        u[i] = x
    return finite


class ServoFeedforward:
    """u = v + g K_v^-1 M(theta) (v - v_prev) / T, clipped to the planned bounds (module notes)."""

    def __init__(self, model, kv: Sequence[float], armature: Sequence[float], T: float, gain: float) -> None:
        import pinocchio as pin

        self._crba = pin.crba
        self.model = model
        self.data = model.createData()
        n = model.nv
        self.kv = np.broadcast_to(np.asarray(kv, dtype=float), (n,)).copy()
        self.armature = np.broadcast_to(np.asarray(armature, dtype=float), (n,)).copy()
        if np.any(~np.isfinite(self.kv)) or np.any(self.kv <= 0.0):
            raise ValueError(f"servo_feedforward: sim.kv must be positive gains, got {self.kv.tolist()}")
        self.T = float(T)
        self.gain = float(gain)
        # g / (kv_j T): row j of the feed-forward gain, applied to M (v - v_prev)
        self._row_gain = self.gain / (self.kv * self.T)
        # flat indices of the strict lower triangle, of its mirror in the upper, and of the diagonal
        lower = np.tril_indices(n, -1)
        self._lower = np.ravel_multi_index(lower, (n, n))
        self._mirror = np.ravel_multi_index(lower[::-1], (n, n))
        self._diag = np.arange(n) * (n + 1)

    def inertia(self, q: np.ndarray) -> np.ndarray:
        """M(theta) with the reflected rotor inertia: CRBA fills the upper triangle only, which is
        mirrored by one indexed copy (np.triu twice cost 20 us a period)."""
        M = np.array(self._crba(self.model, self.data, np.asarray(q, dtype=float)))  # not Pinocchio's data
        flat = M.reshape(-1)
        flat[self._lower] = flat[self._mirror]
        flat[self._diag] += self.armature
        return M

    def command(
        self, q: np.ndarray, v: np.ndarray, v_prev: np.ndarray, bounds: tuple[np.ndarray, np.ndarray]
    ) -> np.ndarray:
        """The command for the planned velocity v, v_prev the plan in force (zero after a hold)."""
        if self.gain == 0.0:
            return v
        q = np.asarray(q, dtype=float)
        M_upper = self._crba(self.model, self.data, q)  # Pinocchio's data: read before the next call
        u = np.empty(v.shape[0])
        if not feedforward_into(M_upper, self.armature, self._row_gain, v, v_prev, bounds[0], bounds[1], u):
            return v  # a NaN angle: nothing better to send than the plan
        return u
