"""The methods' small dense solves, compiled (numba): KC's stacked solve and the equality-constrained
step of QP and SQP.

Why: both are a Cholesky factorisation of a matrix of at most 7 x 7 and a few products, a few
hundred multiply-adds. From numpy and LAPACK each took a dozen calls (concatenations, products,
``dposv``, the diagonal), and the calls' dispatch was nearly all of the time: KC's 13.9 us in a
tight loop (21 us median, 70 us p99 inside a 1 kHz run), the equality step's 12.6 us. Compiled,
they take 1.4-2.3 and 2.7 us. The numbers agree with the LAPACK forms to rounding (test_linalg,
test_dense_qp: within ten times eps times the system's condition number); the summation order of
the products differs, so not bit for bit.

Each kernel has one signature of any-layout arrays, inputs read-only-capable, compiled or loaded
from numba's cache when this module is imported: an array of another layout, or a read-only one,
must never start a compile inside a control period. The module's name starts with an underscore
so that the method registry's discovery skips it: it defines no method. ``NUMBA_DISABLE_JIT=1``
runs it as plain Python.
"""

from __future__ import annotations

import numba
import numpy as np

from ..kernels import IN1, IN2, OUT1, OUT2

#: The equality step refuses M P^-1 M^T when its Cholesky factor's smallest diagonal entry, squared,
#: is below this fraction of the largest's: M (nearly) loses row rank (KC passes its own bound)
RCOND = 1e-12


@numba.njit(numba.types.boolean(OUT2, numba.types.float64), cache=True, nogil=True)
def cholesky_in_place(G: np.ndarray, rcond: float) -> bool:
    """G = L L^T: L overwrites G's lower triangle (the upper is left as it was). False when G is
    not positive definite, or min diag(L)^2 < rcond max diag(L)^2."""
    r = G.shape[0]
    if r == 0:
        return True  # nothing to factor (no caller passes one; the diagonal below needs a row)
    for j in range(r):
        for i in range(j, r):
            s = G[i, j]
            for k in range(j):
                s -= G[i, k] * G[j, k]
            if i == j:
                if not s > 0.0:  # also NaN
                    return False
                G[j, j] = np.sqrt(s)
            else:
                G[i, j] = s / G[j, j]
    d_min, d_max = G[0, 0], G[0, 0]
    for j in range(1, r):
        d_min = min(d_min, G[j, j])
        d_max = max(d_max, G[j, j])
    return not d_min * d_min < rcond * d_max * d_max


@numba.njit(numba.types.none(IN2, OUT2, numba.types.intp), cache=True, nogil=True)
def cholesky_solve_in_place(L: np.ndarray, B: np.ndarray, col: int) -> None:
    """Column ``col`` of B becomes (L L^T)^-1 times itself; only L's lower triangle is read."""
    r = L.shape[0]
    for i in range(r):
        s = B[i, col]
        for k in range(i):
            s -= L[i, k] * B[k, col]
        B[i, col] = s / L[i, i]
    for i in range(r - 1, -1, -1):
        s = B[i, col]
        for k in range(i + 1, r):
            s -= L[k, i] * B[k, col]
        B[i, col] = s / L[i, i]


@numba.njit(
    numba.types.boolean(IN2, IN2, IN1, IN1, IN1, numba.types.float64, OUT1, OUT1), cache=True, nogil=True
)
def stacked_solution_into(
    A: np.ndarray,
    Je: np.ndarray,
    v_d: np.ndarray,
    u_p: np.ndarray,
    mu: np.ndarray,
    rcond: float,
    u_task: np.ndarray,
    u_null: np.ndarray,
) -> bool:
    """KC's (3.12)-(3.14): u_task = K^T (K K^T)^-1 [v_d; u_p] and, when mu has n entries,
    u_null = mu - K^T (K K^T)^-1 K mu, K = [A; J_e] (m + 3 rows; m may be 0).

    False, with the outputs untouched, when K K^T fails :func:`cholesky_in_place` at ``rcond``.
    """
    m, n = A.shape[0], Je.shape[1]
    r = m + 3
    K = np.empty((r, n))
    for i in range(r):
        for c in range(n):
            K[i, c] = A[i, c] if i < m else Je[i - m, c]
    with_mu = mu.shape[0] == n
    Y = np.empty((r, 2))  # columns: [v_d; u_p], K mu
    G = np.empty((r, r))
    for i in range(r):
        Y[i, 0] = v_d[i] if i < m else u_p[i - m]
        s = 0.0
        if with_mu:
            for c in range(n):
                s += K[i, c] * mu[c]
        Y[i, 1] = s
        for j in range(i + 1):
            s = 0.0
            for c in range(n):
                s += K[i, c] * K[j, c]
            G[i, j] = s
    if not cholesky_in_place(G, rcond):
        return False
    for col in range(2 if with_mu else 1):
        cholesky_solve_in_place(G, Y, col)
    for c in range(n):
        t, z = 0.0, 0.0
        for i in range(r):
            t += K[i, c] * Y[i, 0]
            z += K[i, c] * Y[i, 1]
        u_task[c] = t
        u_null[c] = mu[c] - z if with_mu else 0.0
    return True


@numba.njit(numba.types.boolean(IN2, IN1, IN2, IN1, OUT1, OUT1), cache=True, nogil=True)
def equality_qp_into(
    P: np.ndarray, c: np.ndarray, M: np.ndarray, b: np.ndarray, x: np.ndarray, y: np.ndarray
) -> bool:
    """argmin 1/2 x^T P x + c^T x s.t. M x = b into (x, y), y the multipliers (P x + c = M^T y):
    x = P^-1 (M^T y - c) with (M P^-1 M^T) y = b + M P^-1 c. False when P is not positive
    definite, M (nearly) loses row rank (:data:`RCOND`), or x is not finite."""
    n, r = c.shape[0], M.shape[0]
    L = np.empty((n, n))
    for i in range(n):
        for j in range(i + 1):
            L[i, j] = P[i, j]
    if not cholesky_in_place(L, 0.0):
        return False
    Z = np.empty((n, r + 1))  # [P^-1 c, P^-1 M^T]
    for i in range(n):
        Z[i, 0] = c[i]
        for j in range(r):
            Z[i, j + 1] = M[j, i]
    for col in range(r + 1):
        cholesky_solve_in_place(L, Z, col)
    if r > 0:
        S = np.empty((r, r))  # M P^-1 M^T
        rhs = np.empty((r, 1))  # b + M P^-1 c, then y
        for i in range(r):
            s = b[i]
            for k in range(n):
                s += M[i, k] * Z[k, 0]
            rhs[i, 0] = s
            for j in range(i + 1):
                s = 0.0
                for k in range(n):
                    s += M[i, k] * Z[k, j + 1]
                S[i, j] = s
        if not cholesky_in_place(S, RCOND):
            return False
        cholesky_solve_in_place(S, rhs, 0)
        for j in range(r):
            y[j] = rhs[j, 0]
    for i in range(n):
        s = -Z[i, 0]
        for j in range(r):
            s += Z[i, j + 1] * y[j]
        if not np.isfinite(s):
            return False
        x[i] = s
    return True
