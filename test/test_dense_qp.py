"""The equality-constrained step of QP and SQP (baxter_ctc.methods.dense_qp.equality_qp) against LAPACK's
Cholesky solves of the same system, and the KKT shortcut of DenseQP against OSQP."""

import numpy as np
import pytest
from scipy.linalg.lapack import dposv

from baxter_ctc.methods.dense_qp import KKT_STATUS, DenseQP, equality_qp

EPS = np.finfo(float).eps


def _lapack(P, c, M, b):
    """x = P^-1 (M^T y - c), (M P^-1 M^T) y = b + M P^-1 c, through dposv; None where the kernel
    must refuse too."""
    _, Z, info = dposv(P, np.concatenate((c[:, None], M.T), axis=1))
    if info != 0:
        return None
    Pc, PMt = Z[:, 0], Z[:, 1:]
    if M.shape[0] == 0:
        return -Pc, np.zeros(0)
    L, y, info = dposv(M @ PMt, b + M @ Pc)
    d = L.diagonal()
    if info != 0 or d.min() ** 2 < 1e-12 * d.max() ** 2:
        return None
    return PMt @ y - Pc, y


def _problem(rng, r, n=7):
    B = rng.normal(size=(n, n))
    return B @ B.T + 0.1 * np.eye(n), rng.normal(size=n), rng.normal(size=(r, n)), rng.normal(size=r)


def _tolerance(P, M, want):
    """Ten times what the KKT matrix's conditioning allows at double precision."""
    r, n = M.shape
    kkt = np.block([[P, M.T], [M, np.zeros((r, r))]])
    return 10.0 * np.linalg.cond(kkt) * EPS * max(1.0, float(np.abs(want).max(initial=0.0)))


@pytest.mark.parametrize("r", [0, 1, 3, 4])
def test_the_compiled_solves_agree_with_lapack(r):
    rng = np.random.default_rng(r)
    for _ in range(50):
        P, c, M, b = _problem(rng, r)
        want, got = _lapack(P, c, M, b), equality_qp(P, c, M, b)
        for w, g in zip(want, got):
            assert g.shape == w.shape
            assert np.abs(g - w).max(initial=0.0) <= _tolerance(P, M, w)
        x, y = got
        np.testing.assert_allclose(M @ x, b, atol=1e-9)  # feasible
        np.testing.assert_allclose(P @ x + c, M.T @ y, atol=1e-9)  # stationary, y the multipliers


def test_a_singular_hessian_a_rank_loss_or_a_nan_gives_none():
    rng = np.random.default_rng(11)
    P, c, M, b = _problem(rng, 2)
    flat = P.copy()
    flat[:, 0] = flat[0, :] = 0.0  # not positive definite
    assert _lapack(flat, c, M, b) is None and equality_qp(flat, c, M, b) is None
    twin = np.vstack((M[0], M[0] * (1.0 + 1e-9)))  # rows (almost) dependent
    assert _lapack(P, c, twin, b) is None and equality_qp(P, c, twin, b) is None
    c[2] = np.nan
    assert equality_qp(P, c, M, b) is None


def test_read_only_and_strided_inputs_run():
    rng = np.random.default_rng(12)
    P, c, M, b = _problem(rng, 3)
    wide = np.zeros((3, 14))
    wide[:, ::2] = M
    for arr in (P, c, b):
        arr.flags.writeable = False
    want, got = _lapack(P, c, M, b), equality_qp(P, c, wide[:, ::2], b)
    assert np.abs(got[0] - want[0]).max() <= _tolerance(P, M, want[0])


def test_the_kkt_shortcut_gives_osqps_answer_when_no_bound_is_active():
    rng = np.random.default_rng(13)
    P, c, M, b = _problem(rng, 2)
    wide = (np.full(7, -1e3), np.full(7, 1e3))
    kkt, osqp = DenseQP(eps=1e-10), DenseQP(eps=1e-10, kkt_first=False)
    x_kkt, status, _ = kkt.solve(P, c, M, b, b, *wide)
    x_osqp, _, _ = osqp.solve(P, c, M, b, b, *wide)
    assert status == KKT_STATUS
    np.testing.assert_allclose(x_kkt, x_osqp, atol=1e-6)
