"""The Baxter model: the URDF's check values, and MuJoCo and Pinocchio agreeing on the same file."""

import math

import mujoco
import numpy as np
import pytest

from baxter_ctc.kinematics import Kinematics
from baxter_ctc.model import (
    DEFAULT_KV,
    RIGHT_ARM_JOINTS,
    build_mujoco_model,
    default_urdf,
    export_mjcf,
    read_limits,
)

PI = math.pi
# Check values of Baxter's forward kinematics at known poses, mm in frame base.
CHECKS = [
    ([0, 0, 0, 0, 0, 0, 0], (797.5, -992.5, 321.0), (882.3, -1077.3, 321.0)),
    ([PI / 6, -PI / 6, PI / 3, PI / 4, -PI / 3, PI / 4, 0], (982.2, -125.6, 409.0), (1070.4, -106.6, 329.9)),
    ([0, -PI / 6, PI / 2, PI / 4, -PI / 3, PI / 4, 0], (943.9, -418.6, 612.2), (1051.9, -399.3, 563.6)),
]


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


@pytest.mark.parametrize("q, hand, gripper", CHECKS)
def test_forward_kinematics_matches_check_values(kin, q, hand, gripper):
    st = kin.state(np.array(q, dtype=float))
    p_hand, _ = st.pose(kin.attached_frame("right_hand"))
    p_grip, _ = st.pose(kin.end_effector)
    # The check values are given to 0.1 mm; allow that rounding.
    assert np.max(np.abs(p_hand * 1000 - hand)) <= 0.1
    assert np.max(np.abs(p_grip * 1000 - gripper)) <= 0.1


def test_limits_come_from_the_urdf():
    lim = read_limits()
    assert lim.names == RIGHT_ARM_JOINTS
    np.testing.assert_allclose(lim.velocity, [2, 2, 2, 2, 4, 4, 4])
    np.testing.assert_allclose(lim.effort, [50, 50, 50, 50, 15, 15, 15])
    np.testing.assert_allclose(lim.damping, 0.7)
    assert lim.lower[3] == pytest.approx(-0.05) and lim.upper[3] == pytest.approx(2.618)


def test_mujoco_model_has_velocity_servos_and_gravity_compensation():
    m = build_mujoco_model()
    assert m.opt.timestep == pytest.approx(0.001)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.nu == 7
    lim = read_limits()
    for i, name in enumerate(RIGHT_ARM_JOINTS):
        a = m.actuator(f"{name}_velocity")
        assert m.actuator_trnid[a.id, 0] == m.joint(name).id
        assert m.actuator_gainprm[a.id, 0] == pytest.approx(DEFAULT_KV[i])
        assert m.actuator_forcerange[a.id].tolist() == pytest.approx([-lim.effort[i], lim.effort[i]])
        assert m.jnt_range[m.joint(name).id].tolist() == pytest.approx([lim.lower[i], lim.upper[i]])
    assert m.body_gravcomp[m.body("right_upper_shoulder").id] == 1.0
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY  # see the next test
    off = build_mujoco_model(gravity_compensation=False)
    assert off.body_gravcomp.max() == 0.0
    assert not off.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY
    for site in ("right_gripper", "right_hand"):
        assert m.site(site).id >= 0
    # constrained points are marked from the experiment's constraints, not hard-coded
    assert "constraint_elbow_point" not in [m.site(i).name for i in range(m.nsite)]
    assert _thesis_constraint_sites() == {"constraint_elbow_point": ("right_lower_elbow", (0.05, 0.0, 0.0))}


def _after_commands(model) -> mujoco.MjData:
    """The arm from a fixed pose after 40 commands of 50 steps each, some saturating the servos."""
    d = mujoco.MjData(model)
    d.qpos[:] = [0.3, -0.5, 0.2, 1.0, -0.4, 0.5, 0.1]
    for k in range(40):
        d.ctrl[:] = 1.5 * np.sin(0.7 * k + np.arange(7))
        mujoco.mj_step(model, d, 50)
    return d


def test_full_compensation_moves_the_arm_as_gravity_with_its_compensation_does():
    """The compensated model turns gravity off: the arm must move as under gravity with MuJoCo
    cancelling it body by body, the same angles, speeds and servo torques."""
    fast = build_mujoco_model()
    slow = build_mujoco_model()
    slow.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    runs = []
    for model in (fast, slow):
        d = _after_commands(model)
        runs.append((d.qpos.copy(), d.qvel.copy(), d.actuator_force.copy()))
    for a, b in zip(*runs):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    sagging = build_mujoco_model()
    sagging.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    sagging.body_gravcomp[:] = 0.0  # the comparison can fail: uncompensated, the arm sags
    d = _after_commands(sagging)
    assert np.abs(d.qpos - runs[0][0]).max() > 1e-3


def _thesis_constraint_sites():
    from baxter_ctc.config import load_experiment
    from baxter_ctc.controller import build_task

    task = build_task(load_experiment("scleronomic"))
    return task.constraints.sites(task.kinematics.link_names)


def test_mujoco_and_pinocchio_agree_on_positions_and_jacobians(kin):
    m = build_mujoco_model(sites=_thesis_constraint_sites())
    d = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    lim = kin.limits
    sites = {
        "right_gripper": kin.end_effector,
        "constraint_elbow_point": kin.attached_frame(4, (0.05, 0.0, 0.0)),
    }
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    for _ in range(50):
        q = rng.uniform(lim.lower, lim.upper)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        st = kin.state(q)
        for site, frame in sites.items():
            sid = m.site(site).id
            p, _ = st.pose(frame)
            np.testing.assert_allclose(d.site_xpos[sid], p, atol=1e-9)
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)
            J = st.point_jacobian(frame.link, p)
            np.testing.assert_allclose(jacp, J[:3], atol=1e-9)
            np.testing.assert_allclose(jacr, J[3:], atol=1e-9)


def test_export_mjcf_round_trips(tmp_path):
    out = export_mjcf(tmp_path / "baxter.xml")
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nu == 7 and m.njnt == 7


def _states_after_commands(model) -> bytes:
    d = _after_commands(model)
    return b"".join(a.tobytes() for a in (d.qpos, d.qvel, d.actuator_force, d.site_xpos))


def test_the_model_without_its_shapes_moves_the_arm_bit_for_bit():
    """The geoms only show the arm: without them the states and the sites are the same bits."""
    full, bare = build_mujoco_model(), build_mujoco_model(shapes=False)
    assert full.ngeom > 0 and bare.ngeom == 0 and bare.nsite == full.nsite
    assert _states_after_commands(bare) == _states_after_commands(full)


@pytest.mark.parametrize("link", ["right_lower_forearm", "right_wrist", "right_hand"])
def test_leaving_out_the_shapes_never_changes_a_bodys_inertia(tmp_path, link):
    """A link without an <inertial> takes its inertia from its geoms. Without them the moving
    forearm would have no mass (MuJoCo refuses it), so it keeps its geoms; the wrist and the
    hand, whose inertias MuJoCo fixes when it fuses the hand into the wrist, lose theirs."""
    text = default_urdf().read_text()
    start = text.index("<inertial>", text.index(f'<link name="{link}">'))
    end = text.index("</inertial>", start) + len("</inertial>")
    path = tmp_path / "baxter.urdf"
    path.write_text(text[:start] + text[end:])
    full, lean = build_mujoco_model(path), build_mujoco_model(path, shapes=False)
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        assert np.array_equal(getattr(lean, field), getattr(full, field)), field
    assert lean.ngeom == (full.ngeom if link == "right_lower_forearm" else 0)
    assert _states_after_commands(lean) == _states_after_commands(full)


def test_each_caller_gets_its_own_model_and_limits_and_an_edited_urdf_is_read_again(tmp_path):
    """The compiled model and the limits are remembered per file version, handed out as copies."""
    a = build_mujoco_model()
    a.opt.timestep, a.body_mass[2] = 0.5, 99.0
    b = build_mujoco_model()
    assert b.opt.timestep == 0.001 and b.body_mass[2] != 99.0
    lim = read_limits()
    lim.lower[0] = 5.0
    assert read_limits().lower[0] < 0.0
    path = tmp_path / "baxter.urdf"
    path.write_text(default_urdf().read_text())
    assert read_limits(path).effort[0] == 50.0
    path.write_text(
        default_urdf().read_text().replace('effort="50.0" velocity="2.0"', 'effort="42.50" velocity="2.0"', 1)
    )
    assert read_limits(path).effort[0] == 42.5
    assert build_mujoco_model(path).actuator_forcerange[0, 1] == 42.5
