"""The MuJoCo Baxter as a velocity-servoed plant: step response, limits, gravity, bad commands."""

import math

import numpy as np
import pytest

from baxter_ctc.sim import BaxterSim, CommandError, SimSettings

Q0 = np.array([math.pi / 6, -math.pi / 6, math.pi / 3, math.pi / 4, -math.pi / 3, math.pi / 4, 0.0])


@pytest.fixture(scope="module")
def sim():
    return BaxterSim(SimSettings(), Q0)


@pytest.mark.parametrize("joint", range(7))
def test_velocity_step_is_reached_within_20_ms(sim, joint):
    sim.reset(Q0)
    u = np.zeros(7)
    u[joint] = 0.2
    sim.set_command(u)
    sim.step(20)
    assert sim.qd[joint] == pytest.approx(0.2, rel=0.05)


@pytest.mark.parametrize("joint", range(7))
@pytest.mark.parametrize("direction", (+1, -1))
def test_joint_never_passes_its_limit(sim, joint, direction):
    sim.reset(Q0)
    u = np.zeros(7)
    u[joint] = direction * sim.velocity_limits[joint]  # full speed, aimed at the limit
    sim.set_command(u)
    worst = 0.0
    for _ in range(400):  # 4 s: long enough to reach every limit at full speed
        sim.step(10)
        q = sim.q[joint]
        worst = max(worst, q - sim.limits.upper[joint], sim.limits.lower[joint] - q)
    assert worst <= 0.01
    limit = sim.limits.upper[joint] if direction > 0 else sim.limits.lower[joint]
    assert abs(sim.q[joint] - limit) < 0.02  # it did get there


def test_full_speed_reversal_stays_within_the_speed_limit(sim):
    """Every joint at full speed to its upper limit, then at full speed back: the servo at peak
    torque must not overshoot the speed limit in the step that reaches it (it did by 6 % on the
    elbow, unclamped forces being the only ones MuJoCo damps implicitly). Checked every physics
    step (the 500 Hz joint states of sim_node showed it or not, by the phase of the command)."""
    sim.reset(Q0)
    worst = 0.0
    for sign in (+1, -1):
        sim.set_command(sign * sim.velocity_limits)
        for _ in range(2000):
            sim.step(1)
            worst = max(worst, float(np.max(np.abs(sim.qd) / sim.velocity_limits)))
    assert worst <= 1.02


def _stop_poses(sim, n=20, seed=0):
    """Seeded start poses in the middle half of each range, each joint aimed at its farther limit."""
    rng = np.random.default_rng(seed)
    lo, up = sim.limits.lower, sim.limits.upper
    for _ in range(n):
        q = lo + (up - lo) * rng.uniform(0.25, 0.75, sim.n)
        yield q, np.where(up - q > q - lo, 1.0, -1.0)


@pytest.mark.parametrize("stop", ("hold", "zero command"))
def test_stop_from_full_speed_stays_within_the_speed_limits(sim, stop):
    """Every joint at full speed, then stopped at once: the other joints' braking reacted on the
    torque-limited shoulder, which ran 35 % past its speed limit (1.10-1.18x in sim_node). Each
    joint's peak speed must stay within its limit x (1 + velocity_tolerance), checked every
    physics step, and the arm must still be at rest within 0.3 s (0.23 s measured)."""
    allowed = sim.velocity_limits * (1.0 + sim.settings.velocity_tolerance)
    for q0, sign in _stop_poses(sim):
        sim.reset(q0)
        sim.set_command(sign * sim.velocity_limits)
        sim.step(300)  # 0.3 s: every joint at full speed
        sim.hold() if stop == "hold" else sim.set_command(np.zeros(7))
        peak = np.zeros(7)
        for _ in range(300):
            sim.step(1)
            peak = np.maximum(peak, np.abs(sim.qd))
        assert np.all(peak <= allowed), f"peak / limit {np.round(peak / sim.velocity_limits, 4)} from {q0}"
        assert np.all(np.abs(sim.qd) < 0.01 * sim.velocity_limits)


def test_a_stop_comes_to_rest(sim):
    """Stops from part speeds: the wrist's peak-torque step (0.5 rad/s) is over twice effort / kv,
    so it could land more than effort / kv past zero, clamped the other way in the next step, and
    chattered at +-0.26 rad/s for good (in 22 of 200 such stops)."""
    rng = np.random.default_rng(1)
    for q0, sign in _stop_poses(sim, n=40, seed=1):
        sim.reset(q0)
        sim.set_command(sign * rng.uniform(0.2, 1.0, sim.n) * sim.velocity_limits)
        sim.step(300)
        sim.hold()
        sim.step(500)
        for _ in range(4):
            sim.step(1)
            assert np.all(np.abs(sim.qd) < 0.01 * sim.velocity_limits), f"still moving from {q0}"


def test_rest_under_gravity_with_compensation(sim):
    sim.reset(Q0)
    sim.hold()
    sim.step(2000)
    assert np.max(np.abs(sim.q - Q0)) < 1e-6


def test_without_compensation_the_arm_sags():
    s = BaxterSim(SimSettings(gravity_compensation=False), Q0)
    s.step(1000)
    assert np.max(np.abs(s.q - Q0)) > 1e-3


def test_commands_are_clamped_to_speed_limits(sim):
    """Within the tolerance (1 %) above a limit a command is clamped to it (solvers' rounding)."""
    sim.reset(Q0)
    applied = sim.set_command([2.01, -2.01, 2.0, -2.0, 4.03, -4.03, 4.0])
    np.testing.assert_allclose(applied, [2, -2, 2, -2, 4, -4, 4])


@pytest.mark.parametrize(
    "bad, message",
    [
        ([float("nan")] + [0] * 6, "not finite"),
        ([float("inf")] + [0] * 6, "not finite"),
        ([0] * 6, "6 values"),
        ([1e6] + [0] * 6, "right_s0 is above its speed limit"),
        ([0] * 4 + [-4.05, 0, 0], "right_w0 is above its speed limit"),
    ],
)
def test_bad_commands_are_rejected_and_the_last_safe_one_kept(sim, bad, message):
    sim.reset(Q0)
    sim.set_command([0.1, 0, 0, 0, 0, 0, 0])
    with pytest.raises(CommandError, match=message):
        sim.set_command(bad)
    np.testing.assert_allclose(sim.command, [0.1, 0, 0, 0, 0, 0, 0])
    sim.step(10)
    assert np.all(np.isfinite(sim.q))


def test_reset_rejects_angles_outside_limits(sim):
    with pytest.raises(ValueError, match="right_e1"):
        sim.reset([0, 0, 0, -1.0, 0, 0, 0])


def test_many_steps_at_once_give_the_single_steps_states(monkeypatch):
    """step(n) takes MuJoCo's n steps in one call only where the guard would change nothing
    (_guard_idle): the states are then those of n single steps, bit for bit, near the limits
    and far from them; both paths are taken."""
    rng = np.random.default_rng(11)
    bulk, single = BaxterSim(SimSettings(), Q0), BaxterSim(SimSettings(), Q0)
    idle = []
    guard_idle = BaxterSim._guard_idle
    monkeypatch.setattr(
        BaxterSim, "_guard_idle", lambda self, n: idle.append(guard_idle(self, n)) or idle[-1]
    )
    lim = bulk.limits
    for k in range(120):
        if k % 20 == 0:
            q0 = rng.uniform(lim.lower + 0.05, lim.upper - 0.05)
            bulk.reset(q0)
            single.reset(q0)
        u = rng.uniform(-1.0, 1.0, 7) * bulk.velocity_limits * (0.05 if k % 2 else 0.5)
        bulk.set_command(u)
        single.set_command(u)
        for n in rng.integers(2, 60, size=3):  # the servos settle under the held command
            bulk.step(int(n))
            for _ in range(n):
                single.step(1)
            assert bulk.q.tobytes() == single.q.tobytes() and bulk.qd.tobytes() == single.qd.tobytes(), k
    assert any(idle) and not all(idle)
