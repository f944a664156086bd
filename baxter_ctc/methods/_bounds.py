"""The methods' bounds arithmetic, compiled (numba): the velocity bounds from the angle and
speed limits, SQP's trust region, and SQP's step problem and iterate within their bounds.

Why: :meth:`~baxter_ctc.methods.base.TrackingMethod.limit_bounds` is asked for at every new
joint state, by every method, inside the solve: seven joints of a few comparisons and a square
root, which in plain Python floats took 5-10 us of a 1 kHz period (its loop, the lists, two
``np.array``), compiled under 1 us. SQP's trust region and each iteration's scaled step problem
and clamp were a dozen numpy calls on 7-vectors (3.0, 5.1 and 2.6 us). Each expression is the
numpy form's, operation for operation and in its order, and the ties follow numpy's minimum and
maximum (the second operand is kept), so the numbers are the same bits (test_fast_paths).

One signature of any-layout arrays, inputs read-only-capable, compiled or loaded from numba's
cache when the module is imported (see :mod:`._linalg`); the leading underscore keeps the method
registry's discovery out of it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..kernels import IN1, IN2, OUT1, OUT2


@numba.njit(cache=True, nogil=True, inline="always")
def _extreme(a: float, b: float, larger: bool) -> float:
    """np.maximum (``larger``) or np.minimum on two floats: a NaN wins, and a tie keeps the
    second operand (signed zeros)."""
    if a != a:
        return a
    if b != b:
        return b
    if larger:
        return a if a > b else b
    return a if a < b else b


@numba.njit(
    numba.types.boolean(IN1, IN1, IN1, IN1, IN1, numba.types.float64, OUT1, OUT1), cache=True, nogil=True
)
def limit_bounds_into(
    q: np.ndarray,
    upper: np.ndarray,
    lower: np.ndarray,
    vmax: np.ndarray,
    a_max: np.ndarray,
    T: float,
    lo: np.ndarray,
    hi: np.ndarray,
) -> bool:
    """lo, hi of the limit bounds at angles q (an empty ``a_max``: no braking room). False, with
    lo and hi unwritten, when an angle is not finite: the array form then says what NaN gives."""
    n = q.shape[0]
    for j in range(n):
        if not math.isfinite(q[j]):
            return False
    braking = a_max.shape[0] > 0
    TT = T * T
    for j in range(n):
        d_hi = upper[j] - q[j]
        d_lo = q[j] - lower[j]
        if braking:  # max(d, 0) = d where d > 0
            a = a_max[j]
            r_hi = a * (math.sqrt(TT + 2.0 * d_hi / a) - T) if d_hi > 0.0 else d_hi / T
            r_lo = a * (math.sqrt(TT + 2.0 * d_lo / a) - T) if d_lo > 0.0 else d_lo / T
        else:
            r_hi = d_hi / T
            r_lo = d_lo / T
        vm = vmax[j]
        nv = -vm
        h = r_hi if r_hi > nv else nv
        h = h if h < vm else vm
        low = -r_lo
        low = low if low > nv else nv
        low = low if low < vm else vm
        lo[j] = low if low < h else h
        hi[j] = h
    return True


@numba.njit(numba.types.boolean(IN1, IN1, IN1, numba.types.float64, OUT1, OUT1), cache=True, nogil=True)
def trust_region_into(lo: np.ndarray, hi: np.ndarray, u_prev: np.ndarray, eps: float, tlo, thi) -> bool:
    """tlo = max(lo, u_prev - eps), thi = min(hi, u_prev + eps); True when tlo <= thi throughout
    (the trust region leaves a feasible box)."""
    ok = True
    for j in range(lo.shape[0]):
        tlo[j] = _extreme(lo[j], u_prev[j] - eps, True)
        thi[j] = _extreme(hi[j], u_prev[j] + eps, False)
        ok = ok and tlo[j] <= thi[j]
    return ok


@numba.njit(
    numba.types.float64(IN2, numba.types.float64, IN1, IN1, IN1, IN1, OUT2, OUT1, OUT1, OUT1),
    cache=True,
    nogil=True,
)
def scaled_step_problem_into(B, rho, g, blo, bhi, u, P, g_s, lo_s, hi_s) -> float:
    """SQP's step QP at the iterate u: P = (B + rho I) / s, g / s, and the bounds shifted to the
    step, blo - u and bhi - u; returns s = max diag(B + rho I), the unit-diagonal scale."""
    n = B.shape[0]
    scale = -np.inf
    for i in range(n):
        for j in range(n):
            P[i, j] = B[i, j] + rho * (1.0 if i == j else 0.0)  # B + rho * eye, zeros included
        scale = _extreme(scale, P[i, i], True)  # numpy's max: a NaN wins
    for i in range(n):
        for j in range(n):
            P[i, j] = P[i, j] / scale
        g_s[i] = g[i] / scale
        lo_s[i] = blo[i] - u[i]
        hi_s[i] = bhi[i] - u[i]
    return scale


@numba.njit(numba.types.float64(IN1, IN1, IN1, IN1, OUT1), cache=True, nogil=True)
def step_within_into(u: np.ndarray, du: np.ndarray, blo: np.ndarray, bhi: np.ndarray, out) -> float:
    """out = min(max(u + du, blo), bhi); returns max |du| (SQP's stopping test)."""
    big = 0.0
    for j in range(u.shape[0]):
        out[j] = _extreme(_extreme(u[j] + du[j], blo[j], True), bhi[j], False)  # a NaN stays NaN, as in numpy
        big = _extreme(big, abs(du[j]), True)
    return big
