"""The compiled loops (baxter_ctc.kernels) against plain numpy formulas of the same quantities."""

import numpy as np
import pytest

from baxter_ctc.config import load_experiment
from baxter_ctc.controller import build_task
from baxter_ctc.kernels import (
    constrained_manipulability_gradient_3,
    manipulability_gradient_3,
    manipulability_hessian_3,
    point_derivatives_into,
)

SINGULAR = 1e-12


@pytest.fixture(scope="module")
def task():
    return build_task(load_experiment("scleronomic"))


def _configs(task, count=50, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = task.kinematics.limits.lower, task.kinematics.limits.upper
    return [lo + (hi - lo) * rng.uniform(0.1, 0.9, task.n) for _ in range(count)]


def test_point_derivatives_into_follows_the_cross_product_formulas(task):
    """J[:3] = z_j x (p - o_j) and J[3:] = z_j up to the point's link; H[i, :3, j] = z_min x
    v_max; H[i, 3:, j] = z_i x z_j for i < j < link; zero elsewhere; Jacobians alone when H is
    empty."""
    for q in _configs(task, 10):
        st = task.kinematics.state(q)
        links = np.array([7, 4, 2], dtype=np.int64)
        P = np.array(
            [st.point(7, np.array([0.0, 0.0, 0.1])), st.origin(4), st.point(2, np.array([0.05, 0, 0]))]
        )
        J, H = np.empty((3, 6, 7)), np.empty((3, 7, 6, 7))
        point_derivatives_into(st.z, st.o, P, links, J, H)
        for k, L in enumerate(links):
            v = np.cross(st.z, P[k] - st.o) * (np.arange(7) < L)[:, None]
            np.testing.assert_array_equal(J[k, :3], v.T)
            np.testing.assert_array_equal(J[k, 3:], (st.z * (np.arange(7) < L)[:, None]).T)
            for i in range(7):
                for j in range(7):
                    a, b = min(i, j), max(i, j)
                    np.testing.assert_allclose(H[k, i, :3, j], np.cross(st.z[a], v[b]), rtol=0, atol=1e-15)
                    ang = np.cross(st.z[i], st.z[j]) if i < j < L else np.zeros(3)
                    np.testing.assert_allclose(H[k, i, 3:, j], ang, rtol=0, atol=1e-15)
        J2 = np.empty((3, 6, 7))
        point_derivatives_into(st.z, st.o, P, links, J2, np.empty((0, 1, 1, 1)))
        np.testing.assert_array_equal(J2, J)


def _w_and_gradient(J, dJ):
    M = J @ J.T
    w = np.sqrt(np.linalg.det(M))
    return w, w * np.einsum("irc,rc->i", dJ, np.linalg.solve(M, J))


def test_manipulability_gradient_3_equals_the_numpy_formula(task):
    for q in _configs(task):
        ts = task.evaluate(q)
        J, H = ts.points_J[1, :3, :4], ts.points_H[1, :, :3, :4]
        w, g = manipulability_gradient_3(J, H, SINGULAR)
        w0, g0 = _w_and_gradient(J, H)
        assert w == pytest.approx(w0, rel=1e-12)
        np.testing.assert_allclose(g, g0, rtol=1e-9, atol=1e-9 * np.abs(g0).max())  # round-off of ~0 entries


def test_constrained_manipulability_gradient_3_equals_the_numpy_formula(task):
    """w_r = sqrt(det(Je Q Je^T)), Q = I - pinv(A) A, and its gradient by the projector's
    derivative dQ = -(X + X^T), X = A^+ dA Q."""
    for q in _configs(task):
        ts = task.evaluate(q)
        Je, dJe, A, dA = ts.J_e, ts.dJ_e, ts.A, ts.dA
        done, w, g = constrained_manipulability_gradient_3(Je, dJe, A, dA, SINGULAR)
        Ap = np.linalg.pinv(A)
        Q = np.eye(7) - Ap @ A
        M = Je @ Q @ Je.T
        w0 = np.sqrt(np.linalg.det(M))
        Minv = np.linalg.inv(M)
        g0 = np.empty(7)
        for i in range(7):
            X = Ap @ dA[i] @ Q
            dQ = -(X + X.T)
            dM = dJe[i] @ Q @ Je.T + Je @ Q @ dJe[i].T + Je @ dQ @ Je.T
            g0[i] = 0.5 * w0 * np.trace(Minv @ dM)
        assert done and w == pytest.approx(w0, rel=1e-10)
        np.testing.assert_allclose(g, g0, rtol=1e-8, atol=1e-10 * np.abs(g0).max())


def test_a_zero_constraint_row_is_left_to_the_pseudo_inverse_path(task):
    ts = task.evaluate(_configs(task, 1)[0])
    done, _, _ = constrained_manipulability_gradient_3(ts.J_e, ts.dJ_e, np.zeros((1, 7)), ts.dA, SINGULAR)
    assert not done


def _w_gradient_and_hessian(J, dJ, d2J):
    """The numpy form: with M = J J^T, G = M^-1 J, g_i = <G, dJ_i>: dw_i = w g_i and
    d2w_ij = w (<dJ_i, M^-1 dJ_j (I - J^T G)> - <dJ_i, G dJ_j^T G> + <G, d2J_ij> + g_i g_j)."""
    n, (r, c) = dJ.shape[0], J.shape
    Minv = np.linalg.inv(J @ J.T)
    w = np.sqrt(np.linalg.det(J @ J.T))
    G = Minv @ J
    flat = dJ.reshape(n, r * c)
    gi = flat @ G.ravel()
    X = (Minv @ dJ) @ (np.eye(c) - J.T @ G)
    Y = G @ dJ.swapaxes(-1, -2) @ G
    H = flat @ (X - Y).reshape(n, r * c).T + d2J.reshape(n, n, r * c) @ G.ravel() + np.outer(gi, gi)
    return w, w * gi, w * H


def test_manipulability_hessian_3_equals_the_numpy_formula(task):
    """w_b, its gradient and Hessian from F_b's J and dJ with the kinematic second derivatives of
    point_jacobian_second_derivative; zero past b; all zero (w = 0) at a singular J."""
    b = task.b
    checked = 0
    for q in _configs(task):
        ts = task.evaluate(q)
        J, H = ts.points_J[1], ts.points_H[1]
        # the M^-1-twice terms cancel to cond(M)^2 round-off in either form (test_manipulability)
        tol = np.finfo(float).eps * np.linalg.cond(J[:3, :b] @ J[:3, :b].T) ** 2
        if tol > 1e-3:  # 3 of these 50 configs, near F_b's singularity
            continue
        checked += 1
        T = ts.kin.point_jacobian_second_derivative(b, ts.kin.origin(b), J)
        w0, g0, H0 = _w_gradient_and_hessian(J[:3, :b], H[:, :3, :b], T[:, :, :, :b])
        w, g, Hw = manipulability_hessian_3(J, H, ts.kin.z, b, SINGULAR)
        assert w == pytest.approx(w0, rel=1e-12)
        np.testing.assert_allclose(g, g0, rtol=1e-9, atol=1e-9 * np.abs(g0).max())
        np.testing.assert_allclose(Hw, H0, rtol=0, atol=max(tol, 1e-12) * np.abs(H0).max())
        assert np.all(Hw[b:] == 0) and np.all(Hw[:, b:] == 0) and np.all(g[b:] == 0)
    assert checked >= 40
    ts = task.evaluate(_configs(task, 1)[0])
    w, g, Hw = manipulability_hessian_3(np.zeros((6, 7)), ts.points_H[1], ts.kin.z, b, SINGULAR)
    assert w == 0.0 and not g.any() and not Hw.any()
