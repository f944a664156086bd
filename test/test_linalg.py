"""The compiled solves of baxter_ctc.methods._linalg: KC's stacked solve against LAPACK's Cholesky
solve of the same system, on the task's own Jacobians and on random ones (the equality step of QP
and SQP is checked through dense_qp.equality_qp in test_dense_qp)."""

import numpy as np
import pytest
from scipy.linalg.lapack import dposv

from baxter_ctc.config import load_experiment
from baxter_ctc.controller import build_task
from baxter_ctc.methods._linalg import stacked_solution_into

RCOND = 1e-12
EPS = np.finfo(float).eps


def _assert_close(got, want, A, Je):
    """Equal up to rounding: ten times what the conditioning of K K^T allows at double precision."""
    K = np.concatenate((A, Je))
    scale = max(1.0, float(np.abs(want).max()))
    tol = 10.0 * np.linalg.cond(K @ K.T) * EPS * scale
    assert float(np.abs(got - want).max()) <= tol, (np.abs(got - want).max(), tol)


def _lapack(A, Je, v_d, u_p, mu):
    """The same quantities from numpy and LAPACK's dposv: (u_task, u_null), or None."""
    K = np.concatenate((A, Je))
    B = np.column_stack((np.concatenate((v_d, u_p)), K @ mu))
    L, Y, info = dposv(K @ K.T, B)
    d = L.diagonal()
    if info != 0 or d.min() ** 2 < RCOND * d.max() ** 2:
        return None
    KtY = K.T @ Y
    return KtY[:, 0], mu - KtY[:, 1]


def _kernel(A, Je, v_d, u_p, mu):
    u_task, u_null = np.full(7, np.nan), np.full(7, np.nan)
    ok = stacked_solution_into(A, Je, v_d, u_p, mu, RCOND, u_task, u_null)
    return (u_task, u_null) if ok else None


@pytest.mark.parametrize("experiment", ["scleronomic", "rheonomic"])
def test_the_kernel_solves_the_tasks_own_systems_as_lapack_does(experiment):
    cfg = load_experiment(experiment)
    task = build_task(cfg)
    rng = np.random.default_rng(1)
    lo, hi = task.kinematics.limits.lower, task.kinematics.limits.upper
    for _ in range(50):
        q = lo + (hi - lo) * rng.uniform(0.1, 0.9, task.n)
        ts = task.evaluate(q, gradients="w_b")
        v_d, u_p, mu = rng.normal(size=task.m), rng.normal(size=3), ts.grad_w_b
        want = _lapack(ts.A, ts.J_e[:3], v_d, u_p, mu)
        got = _kernel(ts.A, ts.J_e[:3], v_d, u_p, mu)
        assert want is not None and got is not None
        for w, g in zip(want, got):
            _assert_close(g, w, ts.A, ts.J_e[:3])


@pytest.mark.parametrize("m", [0, 1, 2, 4])
def test_random_systems_of_any_constraint_count_and_no_secondary_term(m):
    rng = np.random.default_rng(m)
    for _ in range(20):
        A, Je = rng.normal(size=(m, 7)), rng.normal(size=(3, 7))
        v_d, u_p, mu = rng.normal(size=m), rng.normal(size=3), rng.normal(size=7)
        want = _lapack(A, Je, v_d, u_p, mu)
        got = _kernel(A, Je, v_d, u_p, mu)
        _assert_close(got[0], want[0], A, Je)
        _assert_close(got[1], want[1], A, Je)
        u_task, u_null = _kernel(A, Je, v_d, u_p, np.zeros(0))  # no mu: u_null is zero
        _assert_close(u_task, want[0], A, Je)
        assert not u_null.any()
        # K u_task = [v_d; u_p]: the task rows are met exactly, the null-space term moves neither
        K = np.concatenate((A, Je))
        np.testing.assert_allclose(K @ u_task, np.concatenate((v_d, u_p)), atol=1e-12)
        np.testing.assert_allclose(K @ got[1], 0.0, atol=1e-12)


def test_read_only_and_strided_inputs_take_the_one_compiled_version():
    """A node's arrays may be read-only or views: they must run, not fail or compile anew."""
    rng = np.random.default_rng(9)
    big = rng.normal(size=(8, 14))
    A, Je = big[:2, ::2], big[4:7, ::2]  # strided views
    v_d, u_p, mu = rng.normal(size=2), rng.normal(size=3), rng.normal(size=7)
    for arr in (v_d, u_p, mu):
        arr.flags.writeable = False
    want = _lapack(A, Je, v_d, u_p, mu)
    got = _kernel(A, Je, v_d, u_p, mu)
    _assert_close(got[0], want[0], A, Je)
    assert len(stacked_solution_into.signatures) == 1


def test_rank_deficient_and_non_finite_systems_hand_over_to_the_nested_solve():
    rng = np.random.default_rng(5)
    Je = rng.normal(size=(3, 7))
    A = Je[1:2] * (1.0 + 1e-9)  # a constraint row (almost) equal to a task row
    out = np.zeros(7), np.zeros(7)
    assert _lapack(A, Je, np.ones(1), np.ones(3), np.zeros(7)) is None
    assert not stacked_solution_into(A, Je, np.ones(1), np.ones(3), np.zeros(7), RCOND, *out)
    assert not out[0].any() and not out[1].any()  # outputs untouched
    collinear = np.vstack((Je[0], 2.0 * Je[0], Je[2]))  # K K^T singular
    assert not stacked_solution_into(
        np.zeros((0, 7)), collinear, np.zeros(0), np.ones(3), np.zeros(0), RCOND, *out
    )
    bad = Je.copy()
    bad[0, 0] = np.nan
    assert not stacked_solution_into(np.zeros((0, 7)), bad, np.zeros(0), np.ones(3), np.zeros(0), RCOND, *out)
