"""The methods' velocity bounds from the angle and speed limits, compiled (numba).

Why: :meth:`~baxter_ctc.methods.base.TrackingMethod.limit_bounds` is asked for at every new
joint state, by every method, inside the solve: seven joints of a few comparisons and a square
root, which in plain Python floats took 5-10 us of a 1 kHz period (its loop, the lists, two
``np.array``), compiled under 1 us. Each expression is the array form's, operation for operation
and in its order, and the ties follow numpy's minimum and maximum (the second operand is kept),
so the bounds are the same bits (test_fast_paths compares them with the array form).

One signature of any-layout arrays, inputs read-only-capable, compiled or loaded from numba's
cache when the module is imported (see :mod:`._linalg`); the leading underscore keeps the method
registry's discovery out of it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..kernels import IN1, OUT1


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
