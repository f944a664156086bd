"""Jacobians, kinematic Hessians and the adjoint against finite differences and the thesis' form."""

import numpy as np
import pytest

from baxter_ctc.kinematics import Kinematics, RobotModelError, adjoint
from baxter_ctc.model import RIGHT_ARM_JOINTS


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


def _random_q(kin, rng):
    return rng.uniform(kin.limits.lower, kin.limits.upper)


def _central_differences(kin, q, quantity, h=1e-6):
    """[d quantity(state(q)) / d theta_i for i = 1..7] by central differences."""
    out = []
    for i in range(7):
        e = np.zeros(7)
        e[i] = h
        out.append((quantity(kin.state(q + e)) - quantity(kin.state(q - e))) / (2 * h))
    return out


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
        assert np.all(J[:, frame.link :] == 0)


def test_point_hessian_matches_finite_differences(kin):
    rng = np.random.default_rng(2)
    for link, off in [(7, np.array([0.0, 0.0, 0.12])), (4, np.array([0.05, 0, 0])), (5, np.zeros(3))]:
        q = _random_q(kin, rng)
        st = kin.state(q)
        p = st.point(link, off)
        H = st.point_hessian(link, p)
        fd = _central_differences(kin, q, lambda s: s.point_jacobian(link, s.point(link, off)))
        for i in range(7):
            np.testing.assert_allclose(H[i], fd[i], atol=1e-7)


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


def test_state_places_every_frame_where_pinocchio_does(kin):
    """The compiled chain against Pinocchio's own forwardKinematics, at random angles in range
    and at angles out of it (its placements are the reference the kernel replaced)."""
    import pinocchio as pin

    rng = np.random.default_rng(11)
    data = kin.model.createData()
    span = kin.limits.upper - kin.limits.lower
    for _ in range(200):
        q = rng.uniform(kin.limits.lower - span, kin.limits.upper + span)
        st = kin.state(q)
        pin.forwardKinematics(kin.model, data, q)
        R = np.array([data.oMi[i].rotation for i in range(1, kin.n + 1)])
        o = np.array([data.oMi[i].translation for i in range(1, kin.n + 1)])
        np.testing.assert_allclose(st.R, R, rtol=0, atol=1e-12)
        np.testing.assert_allclose(st.o, o, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(st.z, st.R[:, :, 2])


def test_states_own_their_arrays(kin):
    """A state stays what it was when later states are placed (a method holds several)."""
    a = kin.state(np.full(7, 0.2))
    R, o = a.R.copy(), a.o.copy()
    kin.state(np.full(7, -0.4))
    np.testing.assert_array_equal(a.R, R)
    np.testing.assert_array_equal(a.o, o)


def test_state_takes_any_float_array_of_the_angles(kin):
    """A strided view, a read-only array and a list give the state of the same angles, in one
    compiled form of the kernel (a node's angles are read-only views of its messages: another
    form would be compiled in its first control period)."""
    from baxter_ctc.kernels import forward_kinematics_into

    q = np.linspace(-0.6, 0.9, 7)
    ref = kin.state(q)
    wide = np.zeros(14)
    wide[::2] = q
    frozen = q.copy()
    frozen.flags.writeable = False
    for other in (wide[::2], frozen, q.tolist()):
        st = kin.state(other)
        np.testing.assert_array_equal(st.R, ref.R)
        np.testing.assert_array_equal(st.o, ref.o)
        assert st.q.flags.writeable and st.q.flags.c_contiguous and st.q is not other
    assert len(forward_kinematics_into.signatures) == 1, forward_kinematics_into.signatures


def test_state_rejects_wrong_shape(kin):
    with pytest.raises(ValueError, match="7 joint angles"):
        kin.state(np.zeros(6))


@pytest.mark.parametrize(
    "change, setting, message",
    [
        (
            {"joints": RIGHT_ARM_JOINTS[:5] + ("right_wX", "right_w2")},
            "joint_names",
            "no joint named 'right_wX'",
        ),
        (
            {"joints": RIGHT_ARM_JOINTS[1::-1] + RIGHT_ARM_JOINTS[2:]},
            "joint_names",
            "movable joints in order",
        ),
        ({"end_effector": "right_hand_typo"}, "end_effector", "no link named 'right_hand_typo'"),
        ({"end_effector": "torso"}, "end_effector", "does not move with the arm"),
        ({"urdf_path": "/no/such/baxter.urdf"}, "urdf", "no such file"),
    ],
)
def test_a_chain_the_urdf_cannot_give_names_the_setting(change, setting, message):
    with pytest.raises(RobotModelError, match=message) as err:
        Kinematics(**change)
    assert err.value.setting == setting


def test_point_derivatives_equal_the_point_by_point_ones(kin):
    rng = np.random.default_rng(5)
    st = kin.state(_random_q(kin, rng))
    links = [7, 4, 4, 1]
    points = np.stack([st.point(k, rng.normal(size=3) * 0.1) for k in links])
    J, H = st.point_derivatives(links, points)
    for k, link in enumerate(links):
        np.testing.assert_array_equal(J[k], st.point_jacobian(link, points[k]))
        np.testing.assert_allclose(H[k], st.point_hessian(link, points[k]), atol=1e-15)
    J2, H2 = st.point_derivatives(links, points, hessians=False)
    np.testing.assert_array_equal(J2, J)
    assert H2 is None


def test_jacobian_second_derivative_matches_finite_differences_of_the_hessian(kin):
    rng = np.random.default_rng(6)
    for link, off in [(4, np.zeros(3)), (7, np.array([0.0, 0.0, 0.12])), (3, np.array([0.02, -0.01, 0.05]))]:
        q = _random_q(kin, rng)
        st = kin.state(q)
        T = st.point_jacobian_second_derivative(link, st.point(link, off))
        np.testing.assert_allclose(T, T.transpose(1, 0, 2, 3), atol=1e-15)  # mixed partials commute
        fd = _central_differences(kin, q, lambda s: s.point_hessian(link, s.point(link, off)))
        for j in range(7):
            np.testing.assert_allclose(T[:, j], fd[j][:, :3, :], atol=1e-8)
        assert np.all(T[link:] == 0) and np.all(T[:, link:] == 0) and np.all(T[..., link:] == 0)
