"""Jacobians, kinematic Hessians and the adjoint against finite differences and the thesis' form."""

import numpy as np
import pytest

from baxter_ctc.kinematics import Kinematics, adjoint


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


def _random_q(kin, rng):
    return rng.uniform(kin.limits.lower, kin.limits.upper)


def test_point_jacobian_matches_finite_differences(kin):
    rng = np.random.default_rng(1)
    for link, off in [(7, None), (4, np.array([0.05, 0, 0])), (2, np.array([0.1, -0.02, 0.03]))]:
        q = _random_q(kin, rng)
        frame = kin.end_effector if off is None else kin.attached_frame(link, off)
        st = kin.state(q)
        J = st.frame_jacobian(frame)
        h = 1e-6
        for i in range(7):
            e = np.zeros(7)
            e[i] = h
            pp, Rp = kin.state(q + e).pose(frame)
            pm, Rm = kin.state(q - e).pose(frame)
            np.testing.assert_allclose(J[:3, i], (pp - pm) / (2 * h), atol=1e-8)
            # angular velocity from dR R^T
            W = ((Rp - Rm) / (2 * h)) @ st.pose(frame)[1].T
            np.testing.assert_allclose(J[3:, i], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-7)
        assert np.all(J[:, frame.link:] == 0)


def test_point_hessian_matches_finite_differences(kin):
    rng = np.random.default_rng(2)
    for link, off in [(7, np.array([0.0, 0.0, 0.12])), (4, np.array([0.05, 0, 0])), (5, np.zeros(3))]:
        q = _random_q(kin, rng)
        st = kin.state(q)
        p = st.point(link, off)
        H = st.point_hessian(link, p)
        h = 1e-6
        for i in range(7):
            e = np.zeros(7)
            e[i] = h
            sp, sm = kin.state(q + e), kin.state(q - e)
            Jp = sp.point_jacobian(link, sp.point(link, off))
            Jm = sm.point_jacobian(link, sm.point(link, off))
            np.testing.assert_allclose(H[i], (Jp - Jm) / (2 * h), atol=1e-7)


def test_body_jacobian_equals_adjoint_of_link_body_jacobian(kin):
    """V_c = Phi_cb V_b (2.40) for F_c offset from F_b on the same link."""
    rng = np.random.default_rng(3)
    q = _random_q(kin, rng)
    st = kin.state(q)
    fb = kin.attached_frame(4)
    off = np.array([0.05, 0.0, 0.0])
    fc = kin.attached_frame(4, off)
    Jb = st.body_jacobian(fb)
    Jc = st.body_jacobian(fc)
    Phi = adjoint(np.eye(3), off)
    np.testing.assert_allclose(Phi @ Jb, Jc, atol=1e-12)


def test_state_rejects_wrong_shape(kin):
    with pytest.raises(ValueError, match="7 joint angles"):
        kin.state(np.zeros(6))
