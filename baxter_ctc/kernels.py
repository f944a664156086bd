"""Compiled inner loops of the task evaluation (numba), where numpy's per-call cost dominated.

Why: the kinematic Jacobians and Hessians of a few points of a 7-joint chain are a few hundred
multiply-adds, but built from numpy calls they cost ~17 us, almost all of it call overhead (issue
12's profile). The same formulas as scalar loops, compiled once and cached on disk next to this
file (``cache=True``), take ~1 us and give the same numbers to the last bit or two (the Jacobian
bit for bit; the Hessian within 2e-16, numpy's matmul summing in another order).

Pinocchio's own ``computeJointKinematicHessians`` returns per-joint 6 x n x n tensors that still
need the point offsets applied in numpy, so it cannot remove the per-call cost; numba can.
Once each piece was compiled, the glue between them (a dozen numpy and kernel calls per
evaluation, each with its own dispatch) was half of the evaluation's time: :func:`task_into` runs the
whole position-only evaluation for holonomic constraints in one call, with the same operations in
the same order, so the same bits.

``NUMBA_DISABLE_JIT=1`` runs the same functions as plain Python (slow, for debugging).
"""

from __future__ import annotations

import numba
import numpy as np

#: Argument types of the kernels compiled at import with one explicit signature (the methods'
#: solves, the feed-forward, the sim's guard): arrays of any layout, inputs read-only-capable (a
#: writable array converts), so that no caller's array can start a compile in a control period.
IN1 = numba.types.Array(numba.types.float64, 1, "A", readonly=True)
IN2 = numba.types.Array(numba.types.float64, 2, "A", readonly=True)
OUT1 = numba.types.Array(numba.types.float64, 1, "A")
OUT2 = numba.types.Array(numba.types.float64, 2, "A")

__all__ = [
    "constrained_manipulability_gradient_3",
    "forward_kinematics_into",
    "manipulability_gradient_3",
    "manipulability_hessian_3",
    "point_derivatives_into",
    "rows_and_derivatives_into",
    "task_into",
]


@numba.njit(cache=True, nogil=True)
def forward_kinematics_into(
    q: np.ndarray, C: np.ndarray, R: np.ndarray, o: np.ndarray, z: np.ndarray
) -> None:
    """R (n, 3, 3), o (n, 3) and z (n, 3) of F_1 .. F_n in F0 for a serial chain of revolute joints
    about their own z axes: F_i = F_(i-1) X_i Rz(theta_i), X_i the fixed placement of joint i in
    F_(i-1) (F_0 = base), given as C[i] = (rotation row-major, translation), 12 numbers.

    Pinocchio's forwardKinematics composes the same products; called from Python it is cheap, but
    copying its n placements out costs three times as much again (issue 12's profile), so the
    chain is composed here straight into the state's own arrays (agreement: test_kinematics).
    """
    n = q.shape[0]
    for i in range(n):
        c, s = np.cos(q[i]), np.sin(q[i])
        for r in range(3):
            if i == 0:
                a0, a1, a2 = C[0, 3 * r], C[0, 3 * r + 1], C[0, 3 * r + 2]
                o[0, r] = C[0, 9 + r]
            else:  # row r of R_(i-1) X_i's rotation, and o_(i-1) + R_(i-1) t_i
                P0, P1, P2 = R[i - 1, r, 0], R[i - 1, r, 1], R[i - 1, r, 2]
                o[i, r] = o[i - 1, r] + P0 * C[i, 9] + P1 * C[i, 10] + P2 * C[i, 11]
                a0 = P0 * C[i, 0] + P1 * C[i, 3] + P2 * C[i, 6]
                a1 = P0 * C[i, 1] + P1 * C[i, 4] + P2 * C[i, 7]
                a2 = P0 * C[i, 2] + P1 * C[i, 5] + P2 * C[i, 8]
            R[i, r, 0] = a0 * c + a1 * s  # times Rz(theta_i): columns (c x + s y, c y - s x, z)
            R[i, r, 1] = a1 * c - a0 * s
            R[i, r, 2] = a2
            z[i, r] = a2


@numba.njit(cache=True, nogil=True)
def point_derivatives_into(
    z: np.ndarray, o: np.ndarray, points: np.ndarray, links: np.ndarray, J: np.ndarray, H: np.ndarray
) -> None:
    """J (K, 6, n) and, when H has K rows, H (K, n, 6, n) of K points, point k on link links[k].

    z_j, o_j: joint axes and origins in F0 (n, 3). J[k, :3, j] = v_kj = z_j x (p_k - o_j) and
    J[k, 3:, j] = z_j for j < links[k], else 0. H[k, i, :3, j] = d v_kj / d theta_i =
    z_min(i,j) x v_k,max(i,j); H[k, i, 3:, j] = z_i x z_j for i < j < links[k], else 0.
    """
    K = points.shape[0]
    n = z.shape[0]
    for k in range(K):
        L = links[k]
        for j in range(n):
            if j < L:
                dx = points[k, 0] - o[j, 0]
                dy = points[k, 1] - o[j, 1]
                dz = points[k, 2] - o[j, 2]
                J[k, 0, j] = z[j, 1] * dz - z[j, 2] * dy
                J[k, 1, j] = z[j, 2] * dx - z[j, 0] * dz
                J[k, 2, j] = z[j, 0] * dy - z[j, 1] * dx
                J[k, 3, j] = z[j, 0]
                J[k, 4, j] = z[j, 1]
                J[k, 5, j] = z[j, 2]
            else:
                for r in range(6):
                    J[k, r, j] = 0.0
    if H.shape[0] != K:
        return
    for k in range(K):
        L = links[k]
        for i in range(n):
            for j in range(n):
                a, b = (i, j) if i <= j else (j, i)
                vx, vy, vz = J[k, 0, b], J[k, 1, b], J[k, 2, b]
                H[k, i, 0, j] = z[a, 1] * vz - z[a, 2] * vy
                H[k, i, 1, j] = z[a, 2] * vx - z[a, 0] * vz
                H[k, i, 2, j] = z[a, 0] * vy - z[a, 1] * vx
                if i < j < L:
                    H[k, i, 3, j] = z[i, 1] * z[j, 2] - z[i, 2] * z[j, 1]
                    H[k, i, 4, j] = z[i, 2] * z[j, 0] - z[i, 0] * z[j, 2]
                    H[k, i, 5, j] = z[i, 0] * z[j, 1] - z[i, 1] * z[j, 0]
                else:
                    H[k, i, 3, j] = 0.0
                    H[k, i, 4, j] = 0.0
                    H[k, i, 5, j] = 0.0


@numba.njit(cache=True, nogil=True)
def _inverse_times_3(M: np.ndarray, B: np.ndarray) -> tuple[float, np.ndarray]:
    """(det M, M^-1 B) for a symmetric 3 x 3 M from its cofactors (manipulability.det_and_solve's
    formulas); M^-1 B is left unscaled (all zero) when det <= 0."""
    C = np.empty((3, 3))
    for r in range(3):
        a, b = (r + 1) % 3, (r + 2) % 3
        C[r, 0] = M[a, 1] * M[b, 2] - M[a, 2] * M[b, 1]
        C[r, 1] = M[a, 2] * M[b, 0] - M[a, 0] * M[b, 2]
        C[r, 2] = M[a, 0] * M[b, 1] - M[a, 1] * M[b, 0]
    det = M[0, 0] * C[0, 0] + M[0, 1] * C[0, 1] + M[0, 2] * C[0, 2]
    out = np.zeros((3, B.shape[1]))
    if det > 0.0:
        for r in range(3):
            for c in range(B.shape[1]):
                out[r, c] = (C[0, r] * B[0, c] + C[1, r] * B[1, c] + C[2, r] * B[2, c]) / det
    return det, out


@numba.njit(cache=True, nogil=True)
def manipulability_gradient_3(J: np.ndarray, dJ: np.ndarray, singular: float) -> tuple[float, np.ndarray]:
    """w = sqrt(det(J J^T)) of a 3-row J and dw/dtheta_i = w <M^-1 J, dJ_i> (dJ: (n, 3, c))."""
    Jc = np.ascontiguousarray(J)
    c = Jc.shape[1]
    det, G = _inverse_times_3(Jc @ Jc.T, Jc)
    n = dJ.shape[0]
    g = np.zeros(n)
    w = np.sqrt(det) if det > 0.0 else 0.0
    if w < singular:
        return w, g
    for i in range(n):
        s = 0.0
        for r in range(3):
            for k in range(c):
                s += dJ[i, r, k] * G[r, k]
        g[i] = w * s
    return w, g


@numba.njit(cache=True, nogil=True)
def _second_derivative_dot(z: np.ndarray, v: np.ndarray, G: np.ndarray, i: int, j: int, b: int) -> float:
    """<G, d^2 J_v / dtheta_i dtheta_j> for the 3 x b linear Jacobian v (columns v_c) of a point
    on F_b: column c is z_a x (z_lo x v_hi) + [j < a] (z_j x z_a) x v_bb with a, bb = min, max(i, c)
    and lo, hi = min, max(j, bb) (kinematics' point_jacobian_second_derivative)."""
    s = 0.0
    for c in range(b):
        a, bb = (i, c) if i <= c else (c, i)
        lo, hi = (j, bb) if j <= bb else (bb, j)
        ix = z[lo, 1] * v[2, hi] - z[lo, 2] * v[1, hi]
        iy = z[lo, 2] * v[0, hi] - z[lo, 0] * v[2, hi]
        iz = z[lo, 0] * v[1, hi] - z[lo, 1] * v[0, hi]
        ox = z[a, 1] * iz - z[a, 2] * iy
        oy = z[a, 2] * ix - z[a, 0] * iz
        oz = z[a, 0] * iy - z[a, 1] * ix
        if j < a:
            wx = z[j, 1] * z[a, 2] - z[j, 2] * z[a, 1]
            wy = z[j, 2] * z[a, 0] - z[j, 0] * z[a, 2]
            wz = z[j, 0] * z[a, 1] - z[j, 1] * z[a, 0]
            ox += wy * v[2, bb] - wz * v[1, bb]
            oy += wz * v[0, bb] - wx * v[2, bb]
            oz += wx * v[1, bb] - wy * v[0, bb]
        s += G[0, c] * ox + G[1, c] * oy + G[2, c] * oz
    return s


@numba.njit(cache=True, nogil=True)
def manipulability_hessian_3(
    J: np.ndarray, dJ: np.ndarray, z: np.ndarray, b: int, singular: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """w_b = sqrt(det(J_v J_v^T)) of the point on F_b with world-aligned Jacobian J (6, n) and
    Hessian dJ (n, 6, n), its gradient and its exact Hessian; zeros (w = 0) below ``singular``.

    On the 3 x b linear block, with M = J_v J_v^T, G = M^-1 J_v, g_i = <G, dJ_i> and
    P = I - J_v^T G: d2w_ij = w (<dJ_i, M^-1 dJ_j P - G dJ_j^T G> + <G, d2J_ij> + g_i g_j), from
    d(log det M) = 2 <G, dJ> and dG_j = M^-1 dJ_j P - G dJ_j^T G; the kinematic second derivatives
    d2J_ij are formed on the fly (test_kernels holds the numpy form it is checked against).
    Entries past b are zero, as w_b depends on theta_1..b only.
    """
    n = dJ.shape[0]
    g = np.zeros(n)
    Hw = np.zeros((n, n))
    v = np.ascontiguousarray(J[:3, :b])
    det, Minv = _inverse_times_3(v @ v.T, np.eye(3))
    w = np.sqrt(det) if det > 0.0 else 0.0
    if w < singular:
        return 0.0, g, Hw
    G = Minv @ v
    P = np.eye(b) - v.T @ G
    D = np.empty((b, 3, b))  # D_j = M^-1 dJ_j P - G dJ_j^T G
    for j in range(b):
        dj = np.ascontiguousarray(dJ[j, :3, :b])
        D[j] = (Minv @ dj) @ P - (G @ dj.T) @ G
        s = 0.0
        for r in range(3):
            for c in range(b):
                s += dj[r, c] * G[r, c]
        g[j] = s
    for i in range(b):
        for j in range(b):
            s = 0.0
            for r in range(3):
                for c in range(b):
                    s += dJ[i, r, c] * D[j, r, c]
            Hw[i, j] = w * (s + _second_derivative_dot(z, v, G, i, j, b) + g[i] * g[j])
    for i in range(b):
        g[i] *= w
    return w, g, Hw


@numba.njit(cache=True, nogil=True)
def constrained_manipulability_gradient_3(
    Je: np.ndarray, dJe: np.ndarray, A: np.ndarray, dA: np.ndarray, singular: float
) -> tuple[bool, float, np.ndarray]:
    """(done, w_r, dw_r/dtheta) for a 3-row Je and at most one constraint row; done is False when
    A's row is zero (the caller's pseudo-inverse path). Formulas: manipulability's
    constrained_manipulability_and_gradient, with Q = I - A^+ A, A^+ = A^T / (A A^T)."""
    n = Je.shape[1]
    m = A.shape[0]
    g = np.zeros(dJe.shape[0])
    Q = np.eye(n)
    Ap = np.zeros((n, m))
    if m == 1:
        s = 0.0
        for j in range(n):
            s += A[0, j] * A[0, j]
        if not s > 0.0:
            return False, 0.0, g
        for j in range(n):
            Ap[j, 0] = A[0, j] / s
        for i in range(n):
            for j in range(n):
                Q[i, j] -= Ap[i, 0] * A[0, j]
    if 3 > n - m:
        return True, 0.0, g
    Jec = np.ascontiguousarray(Je)
    det, MinvJ = _inverse_times_3((Jec @ Q) @ Jec.T, Jec)
    w = np.sqrt(det) if det > 0.0 else 0.0
    if w < singular:
        return True, w, g
    P = MinvJ @ Q
    nq = dJe.shape[0]
    for i in range(nq):
        s = 0.0
        for r in range(3):
            for k in range(n):
                s += dJe[i, r, k] * P[r, k]
        g[i] = s
    if m == 1:
        R = (Ap.T @ (Jec.T @ MinvJ)) @ Q  # (A^+)^T B Q, B = Je^T M^-1 Je
        for i in range(nq):
            s = 0.0
            for k in range(n):
                s += dA[i, 0, k] * R[0, k]
            g[i] -= s
    for i in range(nq):
        g[i] *= w
    return True, w, g


@numba.njit(cache=True, nogil=True)
def rows_and_derivatives_into(
    DRl: np.ndarray,
    DRa: np.ndarray,
    J: np.ndarray,
    H: np.ndarray,
    z: np.ndarray,
    turning: int,
    A: np.ndarray,
    dA: np.ndarray,
) -> None:
    """A = DRl J_v + DRa J_w (m, n) and dA_i (n, m, n) of a holonomic constraint's rows d_r (in F0
    axes; DRa with no rows: no rotation part) at its point's Jacobian J (6, n) and Hessian H.

    Rows fixed to F_c turn with it (``turning`` = b: d(d_r)/dtheta_i = z_i x d_r for i < b), which
    adds -d_r . (z_i x x) for every column x of J; ``turning`` = 0 for rows fixed in F0.
    """
    m = DRl.shape[0]
    n = J.shape[1]
    rot = DRa.shape[0] == m
    for r in range(m):
        for j in range(n):
            s = DRl[r, 0] * J[0, j] + DRl[r, 1] * J[1, j] + DRl[r, 2] * J[2, j]
            if rot:
                s += DRa[r, 0] * J[3, j] + DRa[r, 1] * J[4, j] + DRa[r, 2] * J[5, j]
            A[r, j] = s
    for i in range(n):
        zx, zy, zz = z[i, 0], z[i, 1], z[i, 2]
        turn = i < turning
        for j in range(n):
            hx, hy, hz = H[i, 0, j], H[i, 1, j], H[i, 2, j]
            ax, ay, az = H[i, 3, j], H[i, 4, j], H[i, 5, j]
            if turn:  # minus z_i x (column j of J_v, J_w)
                hx -= zy * J[2, j] - zz * J[1, j]
                hy -= zz * J[0, j] - zx * J[2, j]
                hz -= zx * J[1, j] - zy * J[0, j]
                ax -= zy * J[5, j] - zz * J[4, j]
                ay -= zz * J[3, j] - zx * J[5, j]
                az -= zx * J[4, j] - zy * J[3, j]
            for r in range(m):
                s = DRl[r, 0] * hx + DRl[r, 1] * hy + DRl[r, 2] * hz
                if rot:
                    s += DRa[r, 0] * ax + DRa[r, 1] * ay + DRa[r, 2] * az
                dA[i, r, j] = s


#: task_into's gradient modes: values only, grad w_b alone, every gradient (TrackingTask.evaluate)
VALUES, W_B_GRADIENT, ALL_GRADIENTS = 0, 1, 2


@numba.njit(cache=True, nogil=True)
def _item_rows(R, Dl, Da, link, body):
    """One holonomic constraint's rows d_r in F0 axes: D's parts turned by R_b when fixed to F_c
    (np.dot, as the numpy path's D @ R^T, for the same rounding)."""
    Dl, Da = np.ascontiguousarray(Dl), np.ascontiguousarray(Da)
    if not body:
        return Dl, Da
    Rt = R[link - 1].T
    return np.dot(Dl, Rt), (np.dot(Da, Rt) if Da.shape[0] > 0 else Da)


@numba.njit(cache=True, nogil=True)
def task_into(
    place,
    q,
    chain,
    R,
    o,
    z,
    ke,
    te,
    Re,
    b,
    links,
    offsets,
    items,
    Dl,
    Da,
    mode,
    singular,
    J,
    H,
    A,
    dA,
    p_e,
    R_e,
    g_b_out,
    g_r_out,
):
    """The whole position-only task evaluation (TrackingTask.evaluate) in one compiled call, for
    holonomic constraints: the joint frames at q when ``place`` (else R, o, z are already
    placed), p_e, R_e, J and H of the points, A (and dA), w_b (and its gradient) and w_r (and
    its gradient when ``mode`` is ALL_GRADIENTS).

    Each step is the numpy path's own operation (np.dot where it used @, the same kernels where it
    called them), so the numbers are the same; what goes is the per-call cost of a dozen numpy and
    kernel calls, and of handing new arrays back to Python (results go into the caller's arrays).
    ``ke, te, Re``: link, translation (3,) and rotation (3, 3) of F_e. ``items``: (I, 4) rows of
    (link, body frame, first row, rows with a rotation part) per constraint. Outputs p_e (3,),
    R_e (3, 3), grad w_b (n,) and grad w_r (n,), the gradients left alone where the mode computes
    none. Arguments are flat, not tuples: a tuple costs numba's dispatch more than its items
    passed one by one. Returns (w_b, w_r, w_r done); w_r is not done (the caller's pseudo-inverse
    path) for more than one constraint row or a zero row.
    """
    if place:
        forward_kinematics_into(q, chain, R, o, z)
    n = z.shape[0]
    p_e[:] = o[ke - 1] + np.dot(R[ke - 1], te)
    R_e[:] = np.dot(R[ke - 1], Re)
    P = np.empty((links.shape[0], 3))  # the points: F_e, F_b's origin, each constrained point
    P[0] = p_e
    P[1] = o[b - 1]
    for k in range(offsets.shape[0]):
        L = links[2 + k]
        P[2 + k] = o[L - 1] + np.dot(R[L - 1], offsets[k])
    point_derivatives_into(z, o, P, links, J, H)
    m = A.shape[0]
    for i in range(items.shape[0]):
        link, body, r0 = items[i, 0], items[i, 1], items[i, 2]
        r1 = items[i + 1, 2] if i + 1 < items.shape[0] else m
        DRl, DRa = _item_rows(R, Dl[r0:r1], Da[r0:r1] if items[i, 3] else Da[0:0], link, body == 1)
        Jc = J[2 + i]
        if mode == ALL_GRADIENTS:
            rows_and_derivatives_into(
                DRl, DRa, Jc, H[2 + i], z, link if body == 1 else 0, A[r0:r1], dA[:, r0:r1]
            )
        else:
            Ai = np.dot(DRl, np.ascontiguousarray(Jc[:3]))
            if DRa.shape[0] > 0:
                Ai = Ai + np.dot(DRa, np.ascontiguousarray(Jc[3:]))
            A[r0:r1] = Ai
    if b < 3:  # more rows than columns: w_b = 0, as manipulability() has it
        w_b, g_b = 0.0, np.zeros(n)
    elif mode == VALUES:
        w_b, g_b = manipulability_gradient_3(J[1, 0:3, 0:b], np.empty((0, 3, b)), singular)
    else:
        w_b, g_b = manipulability_gradient_3(J[1, 0:3, 0:b], H[1, :, 0:3, 0:b], singular)
    Je = J[0, 0:3]
    done, w_r, g_r = False, 0.0, np.zeros(n)
    if m <= 1:
        if mode == ALL_GRADIENTS:
            done, w_r, g_r = constrained_manipulability_gradient_3(Je, H[0, :, 0:3], A, dA, singular)
        else:
            done, w_r, g_r = constrained_manipulability_gradient_3(
                Je, np.empty((0, 3, n)), A, np.empty((0, m, n)), singular
            )
    for i in range(g_b.shape[0]):  # none where the mode computes no gradient
        g_b_out[i] = g_b[i]
    for i in range(g_r.shape[0]):
        g_r_out[i] = g_r[i]
    return w_b, w_r, done


def warm_task(task, q: np.ndarray) -> None:
    """Compile (first run) or load (later runs) the kernels for every array layout ``task``
    passes them: each gradient mode (a method may switch with a live setting) and grad w_b alone."""
    for gradients in (True, "w_b", False):
        ts = task.evaluate(q, gradients=gradients)
        if task.selection == "position" and ts.points_H is not None:
            task.w_b_hessian(ts)  # QP's objective model
    task.w_b_and_gradient(q)


def warm_up() -> None:
    """:func:`warm_task` for each shipped experiment's task (scripts/quickstart's bootstrap); the
    methods', the feed-forward's and the sim's kernels compile into their caches as their modules
    import."""
    from . import servo_feedforward, sim  # noqa: F401 - each compiles its kernels as it imports
    from .config import load_experiment
    from .controller import build_task
    from .methods import _bounds, _linalg  # noqa: F401

    for name in ("scleronomic", "rheonomic"):
        cfg = load_experiment(name)
        warm_task(build_task(cfg), np.asarray(cfg.initial_joint_angles, dtype=float) + 0.1)


if __name__ == "__main__":  # scripts/quickstart's bootstrap
    warm_up()
