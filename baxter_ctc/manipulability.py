"""Manipulability indexes w, w_b, w_r (thesis (2.49), (2.68), (2.69)) and their exact gradients.

w(J) = sqrt(det(J J^T)). For a rotation of the rows (body vs world axes) det(J J^T) is unchanged,
so w_b may be computed from the world-aligned Jacobian of F_b's origin.

w_r uses the well-posed constrained Jacobian. The thesis' J_r = [J_e1 J_b^+ N(D Phi_cb), J_e2]
(2.48) needs J_b square and invertible; instead we take N_A, an orthonormal basis of ker A (A the
stacked constraint Jacobian over all n joints), and J_r = S J_e N_A (6 x (n - m) for one
constraint on joints 1..b, as in the thesis). Because N_A N_A^T = Q = I - A^+ A,

    J_r J_r^T = S J_e Q J_e^T S^T,

which does not depend on the basis chosen and is smooth wherever A has full row rank. Gradients
follow from d log det M = tr(M^-1 dM) and the derivative of the projector,
dQ = -(X + X^T) with X = A^+ dA Q.
"""

from __future__ import annotations

import numpy as np

#: Below this w the gradient of sqrt(det) is unbounded; we report 0 instead of inf.
SINGULAR_W = 1e-12


def manipulability(J: np.ndarray) -> float:
    """w(J) = sqrt(det(J J^T)); 0 when J has more rows than columns."""
    r, c = J.shape
    if r > c:
        return 0.0
    d = np.linalg.det(J @ J.T)
    return float(np.sqrt(d)) if d > 0.0 else 0.0


def manipulability_and_gradient(J: np.ndarray, dJ: np.ndarray) -> tuple[float, np.ndarray]:
    """w(J) and dw/dtheta given dJ/dtheta_i stacked as (n, rows, cols).

    dw/dtheta_i = w tr(J^T M^-1 dJ_i), M = J J^T.
    """
    w = manipulability(J)
    n = dJ.shape[0]
    if w < SINGULAR_W:
        return w, np.zeros(n)
    G = np.linalg.solve(J @ J.T, J)          # M^-1 J
    return w, w * (dJ.reshape(n, -1) @ G.ravel())


def projector(A: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Q = I - A^+ A and A^+ = A^T (A A^T)^-1 (A full row rank, as the constraint checks ensure
    away from singular configurations; the SVD-based pinv is the fallback there)."""
    if A.shape[0] == 0:
        return np.eye(n), np.zeros((n, 0))
    G = A @ A.T
    try:
        L = np.linalg.cholesky(G)          # fails when A loses row rank
        if np.min(np.diag(L)) ** 2 < 1e-12 * np.max(np.diag(G)):
            raise np.linalg.LinAlgError("ill-conditioned")
        Ap = np.linalg.solve(G, A).T
    except np.linalg.LinAlgError:
        Ap = np.linalg.pinv(A)
    return np.eye(n) - Ap @ A, Ap


def constrained_manipulability(Je: np.ndarray, A: np.ndarray) -> float:
    """w_r = sqrt(det(Je Q Je^T)) with Je the selected rows of the end-effector Jacobian."""
    Q, _ = projector(A, Je.shape[1])
    M = Je @ Q @ Je.T
    if Je.shape[0] > Je.shape[1] - A.shape[0]:
        return 0.0
    d = np.linalg.det(M)
    return float(np.sqrt(d)) if d > 0.0 else 0.0


def constrained_manipulability_and_gradient(Je: np.ndarray, dJe: np.ndarray,
                                            A: np.ndarray, dA: np.ndarray) -> tuple[float, np.ndarray]:
    """w_r and dw_r/dtheta.

    dw_r/dtheta_i = w_r [ <M^-1 Je Q, dJe_i> - <(A^+)^T B Q, dA_i> ], B = Je^T M^-1 Je,
    from tr(M^-1 dM) with dM = dJe Q Je^T + Je Q dJe^T + Je dQ Je^T.
    """
    n = Je.shape[1]
    Q, Ap = projector(A, n)
    M = Je @ Q @ Je.T
    w = 0.0
    if Je.shape[0] <= n - A.shape[0]:
        d = np.linalg.det(M)
        w = float(np.sqrt(d)) if d > 0.0 else 0.0
    if w < SINGULAR_W:
        return w, np.zeros(dJe.shape[0])
    MinvJ = np.linalg.solve(M, Je)             # M^-1 Je
    nq = dJe.shape[0]
    g = dJe.reshape(nq, -1) @ (MinvJ @ Q).ravel()
    if A.shape[0]:
        B = Je.T @ MinvJ
        g = g - dA.reshape(nq, -1) @ (Ap.T @ B @ Q).ravel()
    return w, w * g


def constrained_jacobian(Je: np.ndarray, A: np.ndarray) -> np.ndarray:
    """J_r = Je N_A: maps the free velocities u_f to the end-effector (well-posed (2.48))."""
    from .constraints import null_space_basis

    return Je @ null_space_basis(A, Je.shape[1])
