"""Constraint Jacobians and their null space, checked against MuJoCo's own site velocities."""

import mujoco
import numpy as np
import pytest

from baxter_ctc.constraints import (
    ConstraintSet,
    HolonomicConstraint,
    drift_increment,
    drift_increments,
    null_space_basis,
)
from baxter_ctc.kinematics import Kinematics, adjoint
from baxter_ctc.model import build_mujoco_model


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


def test_A_equals_D_Phi_cb_J_b(kin):
    """A = D Phi_cb J_b with J_b the body Jacobian of F_b (thesis' definition)."""
    rng = np.random.default_rng(21)
    c = HolonomicConstraint(4, [0.05, 0, 0], [[1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 1, 0]])
    for _ in range(5):
        st = kin.state(rng.uniform(kin.limits.lower, kin.limits.upper))
        Jb = st.body_jacobian(kin.attached_frame(4))
        A = c.jacobian(st)
        np.testing.assert_allclose(A, c.D @ adjoint(np.eye(3), c.offset) @ Jb, atol=1e-12)
        assert np.all(A[:, 4:] == 0)


def test_constraint_jacobian_derivative_matches_finite_differences(kin):
    rng = np.random.default_rng(22)
    cs = ConstraintSet(
        [
            HolonomicConstraint(4, [0.05, 0, 0], [[1, 0, 0, 0, 0, 0]], name="a"),
            HolonomicConstraint(6, [0, 0, 0.1], [[0, 0, 0, 1, 0, 0]], frame="world", name="b"),
        ]
    )
    q = rng.uniform(kin.limits.lower, kin.limits.upper)
    A, dA = cs.jacobian_and_derivative(kin.state(q))
    h = 1e-6
    for i in range(7):
        e = np.zeros(7)
        e[i] = h
        fd = (cs.jacobian(kin.state(q + e)) - cs.jacobian(kin.state(q - e))) / (2 * h)
        np.testing.assert_allclose(dA[i], fd, atol=1e-8)


def _site_velocity_local(m, d, site, qvel):
    """MuJoCo's [linear; angular] velocity of a site in its own axes for the given qvel."""
    d.qvel[:] = qvel
    mujoco.mj_forward(m, d)
    res = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, m.site(site).id, res, 1)
    return np.concatenate((res[3:], res[:3]))


@pytest.mark.parametrize(
    "b, offset, D",
    [
        (4, [0.05, 0.0, 0.0], [[1, 0, 0, 0, 0, 0]]),  # the thesis' constraint
        (4, [0.05, 0.0, 0.0], [[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0]]),
        (3, [0.02, 0.03, 0.1], [[0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0]]),
        (6, [0.1, 0.0, 0.0], [[0, 1, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1], [0, 0, 1, 0, 0, 0]]),
        (2, [0.1, 0.0, 0.0], [[0, 0, 0, 0, 0, 1]]),
    ],
)
def test_null_space_keeps_the_constraint_in_mujoco(kin, b, offset, D):
    link_name = kin.link_names[b - 1]
    m = build_mujoco_model(sites={"probe": (link_name, offset)})
    d = mujoco.MjData(m)
    c = HolonomicConstraint(b, offset, D)
    rng = np.random.default_rng(23 + b)
    for _ in range(10):
        q = rng.uniform(kin.limits.lower, kin.limits.upper)
        st = kin.state(q)
        A = c.jacobian(st)
        N = null_space_basis(A[:, :b], b)
        assert N.shape == (b, b - c.m)
        np.testing.assert_allclose(A[:, :b] @ N, 0, atol=1e-12)
        np.testing.assert_allclose(N.T @ N, np.eye(b - c.m), atol=1e-12)
        u_f = rng.normal(size=b - c.m)
        qd = np.zeros(7)
        qd[:b] = N @ u_f
        d.qpos[:] = q
        V_c = _site_velocity_local(m, d, "probe", qd)
        np.testing.assert_allclose(c.D @ V_c, 0, atol=1e-9)
        # and a generic velocity is seen the same by MuJoCo and by A
        qd = rng.normal(size=7)
        np.testing.assert_allclose(c.D @ _site_velocity_local(m, d, "probe", qd), A @ qd, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(link=4, offset=[0, 0, 0], D=[[1, 0, 0, 0, 0]]), "6 entries"),
        (dict(link=4, offset=[0, 0, 0], D=[[2, 0, 0, 0, 0, 0]]), "unit vectors"),
        (dict(link=4, offset=[0, 0, 0], D=[[1, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0]]), "linearly dependent"),
        (dict(link=1, offset=[0, 0, 0], D=[[1, 0, 0, 0, 0, 0]]), "m < b"),
        (dict(link=4, offset=[0, 0, 0], D=[[1, 0, 0, 0, 0, 0]], frame="tool"), "frame"),
    ],
)
def test_invalid_constraints_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        HolonomicConstraint(**kwargs)


def test_a_runs_drift_at_once_is_the_sample_by_sample_sum():
    """drift_increments over a whole series is drift_increment's arithmetic per pair of samples,
    bit for bit (the metrics' drift must not depend on which path summed it)."""
    rng = np.random.default_rng(31)
    for m in (1, 2, 5):
        N, n = 300, 7
        A = rng.normal(size=(N, m, n))
        q = np.cumsum(rng.normal(scale=1e-3, size=(N, n)), axis=0)
        v = rng.normal(scale=0.01, size=(N, m))
        t = np.cumsum(rng.uniform(1e-3, 5e-2, N))
        at_once = drift_increments(A, q, v, t)
        assert at_once.shape == (N - 1, m)
        for k in range(1, N):
            one = drift_increment(A[k - 1], A[k], q[k] - q[k - 1], v[k - 1], v[k], t[k] - t[k - 1])
            assert one.tobytes() == at_once[k - 1].tobytes(), (m, k)


@pytest.mark.parametrize("rheonomic", [False, True])
def test_v_d_over_a_series_is_v_d_at_each_time(rheonomic: bool):
    """v_d_series gives v_d(t) row by row, for a constant v_d (its shortcut) and a varying one."""
    from baxter_ctc.trajectories import make_signal

    wave = make_signal({"type": "sinusoid", "amplitude": 0.01, "omega": 1.0})
    first = HolonomicConstraint(
        4, [0.05, 0, 0], [[1, 0, 0, 0, 0, 0]], v_d=wave if rheonomic else make_signal(0.0)
    )
    second = HolonomicConstraint(6, [0, 0, 0.1], [[0, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0]], name="c1")
    cs = ConstraintSet([first, second])
    times = np.linspace(0.0, 40.0, 801)
    series = cs.v_d_series(times)
    assert series.shape == (801, 3)
    for k, t in enumerate(times):
        assert series[k].tobytes() == cs.v_d(t).tobytes()
    assert np.any(series[:, 0] != 0.0) == rheonomic
