"""The compiled loops (baxter_ctc.kernels) against plain numpy formulas of the same quantities."""

import numpy as np
import pytest

from baxter_ctc.config import load_experiment
from baxter_ctc.controller import build_task
from baxter_ctc.kernels import (
    constrained_manipulability_gradient_3,
    manipulability_gradient_3,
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
