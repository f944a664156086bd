"""A small dense QP on OSQP, set up once and updated in place: what QP and SQP's ``osqp`` solver share.

Most periods no bound is active, and the equality-constrained minimiser, one KKT solve, is the
answer; OSQP runs when it is not (see :meth:`DenseQP.solve`).

min 1/2 x^T P x + c^T x  s.t.  l_eq <= M x <= u_eq,  lo <= x <= hi

OSQP wants sparse matrices; here every matrix is dense (7 joints), so the patterns are built
dense with explicit zeros once, and each solve only swaps numbers in, keeping OSQP's
factorisation structure and its warm start.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from ._linalg import equality_qp_into

_OK = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


KKT_STATUS = "solved (KKT)"


def equality_qp(
    P: np.ndarray, c: np.ndarray, M: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """argmin 1/2 x^T P x + c^T x s.t. M x = b, for P positive definite and M of full, well
    conditioned row rank (None otherwise): x = P^-1 (M^T y - c) with (M P^-1 M^T) y = b + M P^-1 c.
    Returns (x, y), y the multipliers (P x + c = M^T y). One compiled call (:func:`._linalg.equality_qp_into`)."""
    x, y = np.empty(c.shape[0]), np.empty(M.shape[0])
    return (x, y) if equality_qp_into(P, c, M, b, x, y) else None


class DenseQP:
    def __init__(self, eps: float = 1e-8, max_iter: int = 4000, kkt_first: bool = True):
        self.eps = eps
        self.max_iter = max_iter
        self.kkt_first = kkt_first
        self.kkt_solves = 0
        self.osqp_solves = 0
        self._solver: osqp.OSQP | None = None
        #: multipliers of the equality rows of the last solve, P x + c = M^T y (+ bound terms)
        self.last_y: np.ndarray | None = None
        self._shape: tuple[int, int] | None = None

    def _setup(self, P, c, M, lo, hi) -> None:
        r, n = M.shape
        # P: upper triangle in CSC order (column by column, rows 0..col).
        self._P_rows, self._P_cols = (
            np.array(x) for x in zip(*[(i, j) for j in range(n) for i in range(j + 1)])
        )
        P_indptr = np.concatenate(([0], np.cumsum(np.arange(1, n + 1))))
        Pm = sp.csc_matrix((P[self._P_rows, self._P_cols], self._P_rows, P_indptr), shape=(n, n))
        # A = [M; I]: column j holds M[:, j] then the bound row r + j.
        indices = np.concatenate([np.concatenate((np.arange(r), [r + j])) for j in range(n)])
        indptr = np.arange(0, (r + 1) * n + 1, r + 1)
        Am = sp.csc_matrix((self._A_values(M), indices, indptr), shape=(r + n, n))
        self._solver = osqp.OSQP()
        self._solver.setup(
            Pm,
            c,
            Am,
            lo,
            hi,
            verbose=False,
            warm_starting=True,
            polishing=True,
            eps_abs=self.eps,
            eps_rel=self.eps,
            max_iter=self.max_iter,
            polish_refine_iter=5,
        )
        self._shape = (r, n)
        self._Px = P[self._P_rows, self._P_cols]

    @staticmethod
    def _A_values(M: np.ndarray) -> np.ndarray:
        r, n = M.shape
        out = np.ones((n, r + 1))
        out[:, :r] = M.T
        return out.ravel()

    def solve(
        self,
        P: np.ndarray,
        c: np.ndarray,
        M: np.ndarray,
        l_eq: np.ndarray,
        u_eq: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
    ) -> tuple[np.ndarray | None, str, int]:
        """(x or None if OSQP did not solve it, status, iterations).

        Equalities first: when the minimiser of the equality-constrained problem already lies
        within the bounds it is the QP's solution (the problem is convex), found by one KKT solve
        ("solved (KKT)", 0 iterations); only when a bound is active does OSQP run."""
        if self.kkt_first and (l_eq is u_eq or np.array_equal(l_eq, u_eq)):
            sol = equality_qp(P, c, M, l_eq)
            if sol is not None and (sol[0] >= lo).all() and (sol[0] <= hi).all():
                self.kkt_solves += 1
                self.last_y = sol[1]
                return sol[0], KKT_STATUS, 0
        self.osqp_solves += 1
        lower = np.concatenate((l_eq, lo))
        u = np.concatenate((u_eq, hi))
        if self._solver is None or self._shape != M.shape:
            self._setup(P, c, M, lower, u)
        else:
            Px = P[self._P_rows, self._P_cols]
            if np.array_equal(Px, self._Px):  # SQP's Hessian stays lambda I: no refactoring of P
                self._solver.update(q=c, l=lower, u=u, Ax=self._A_values(M))
            else:
                self._solver.update(q=c, l=lower, u=u, Px=Px, Ax=self._A_values(M))
            self._Px = Px
        res = self._solver.solve(raise_error=False)
        ok = res.info.status_val in _OK
        # OSQP's Lagrangian is f + y^T A x: its y is minus ours
        self.last_y = -np.asarray(res.y[: M.shape[0]], dtype=float) if ok else None
        return (np.asarray(res.x, dtype=float) if ok else None), str(res.info.status), int(res.info.iter)
