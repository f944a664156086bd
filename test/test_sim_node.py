"""sim_node over real DDS: lockstep timing, bad commands, the command timeout, limits, parameters.

Each test starts the node as its own process (as `ros2 run` would) in a fresh DDS domain and
talks to it from a probe node in the test process.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from rosgraph_msgs.msg import Clock
from rosnodes import Probe, run_to_exit, stamp_ns, stamp_s, start, stderr_text, stop_all
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from baxter_ctc.model import RIGHT_ARM_JOINTS, read_limits

LIMITS = read_limits()
Q0 = [0.5235987756, -0.5235987756, 1.0471975512, 0.7853981634, -1.0471975512, 0.7853981634, 0.0]


@pytest.mark.timeout(90)
def test_lockstep_waits_then_advances_one_period_per_command(ros_env: dict[str, str], tmp_path: Path) -> None:
    """The first state is re-sent while the sim waits; each command then advances exactly one
    control period (stamps and /clock agree); a joint driven at full speed stops at its limit."""
    sim = start(
        "sim",
        {"mode": "lockstep", "control_period": 0.01, "lockstep_republish_period": 0.2},
        ros_env,
        tmp_path,
    )
    probe = Probe(ros_env)
    try:
        states = probe.subscribe(JointState, "/joint_states")
        clocks = probe.subscribe(Clock, "/clock")
        cmd = probe.publisher(Float64MultiArray, "/velocity_controller/commands")
        assert probe.spin_until(lambda: len(states) >= 3, 30, alive=[sim]), "no repeated first state"
        assert {stamp_ns(m) for _, m in states} == {0}, "the waiting state must keep its stamp"
        first = states[0][1]
        assert list(first.name) == list(RIGHT_ARM_JOINTS)
        assert len(first.position) == len(first.velocity) == len(first.effort) == 7
        np.testing.assert_allclose(first.position, Q0, atol=1e-9)
        assert probe.spin_until(lambda: cmd.get_subscription_count() > 0, 10)

        def step(u):
            n = len(states)
            last = stamp_ns(states[-1][1])
            cmd.publish(Float64MultiArray(data=[float(x) for x in u]))
            assert probe.spin_until(
                lambda: len(states) > n and stamp_ns(states[-1][1]) > last, 10, alive=[sim]
            ), "no state after a command"
            return states[-1][1]

        stamps = [stamp_ns(step([0.1, 0, 0, 0, 0, 0, 0])) for _ in range(5)]
        assert stamps == [10_000_000 * (k + 1) for k in range(5)]
        probe.spin(0.2)
        assert stamp_ns(states[-1][1]) == stamps[-1], "the sim must not advance without commands"
        clock_ns = {c.clock.sec * 1_000_000_000 + c.clock.nanosec for _, c in clocks}
        assert set(stamps) <= clock_ns
        # right_s1 at +2 rad/s toward its upper limit (1.047 rad, 1.57 rad away) for 1.5 s
        q_max = -math.inf
        for _ in range(150):
            q_max = max(q_max, step([0, 2.0, 0, 0, 0, 0, 0]).position[1])
        assert q_max <= LIMITS.upper[1] + 1e-9, f"right_s1 reached {q_max}, limit {LIMITS.upper[1]}"
        assert q_max > LIMITS.upper[1] - 0.05, "the joint should have come close to its limit"
        assert sim.returncode is None
    finally:
        probe.close()
        codes = stop_all(sim)
    assert codes["sim"] == 0, stderr_text(sim)


@pytest.mark.timeout(90)
def test_bad_commands_are_rejected_and_the_sim_holds(ros_env: dict[str, str], tmp_path: Path) -> None:
    """NaN, inf and wrong-length commands: one-line throttled errors, the last safe command until
    the timeout, then hold; the sim keeps publishing at its rate and accepts good commands again."""
    sim = start("sim", {"mode": "realtime", "command_timeout": 0.2}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        states = probe.subscribe(JointState, "/joint_states")
        applied = probe.subscribe(JointState, "/sim/applied_command")
        cmd = probe.publisher(Float64MultiArray, "/velocity_controller/commands")
        assert probe.spin_until(
            lambda: len(applied) > 10 and cmd.get_subscription_count() > 0, 30, alive=[sim]
        )
        good = [0.0, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0]

        def send_for(seconds, data):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                cmd.publish(Float64MultiArray(data=data))
                probe.spin(0.02)

        send_for(0.3, good)
        np.testing.assert_allclose(applied[-1][1].velocity, good)
        t_bad = time.time()
        bad = [[math.nan] + good[1:], good[:6], [math.inf] + good[1:], good + [0.0]]
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            for data in bad:
                cmd.publish(Float64MultiArray(data=data))
            probe.spin(0.02)
        # by stamp, the sim's clock: a state the probe receives late in a burst was applied early
        late = [(t, m) for t, m in applied if stamp_s(m) > t_bad + 0.35]
        moving = [
            f"stamp {stamp_s(m) - t_bad:+.3f} s, received {t - t_bad:+.3f} s"
            for t, m in late
            if any(m.velocity)
        ]
        assert late and not moving, f"the sim must hold after the timeout (t_bad +0.35 s): {moving[:3]}"
        send_for(0.3, good)  # (also receives the states stamped up to t_bad + 1.0 s)
        # counted by stamp (the sim's clock), not by receipt: a loaded probe receives in bursts
        during = [m for _, m in states if t_bad + 0.5 < stamp_s(m) < t_bad + 1.0]
        assert 0.6 * 500 * 0.5 <= len(during) <= 1.2 * 500 * 0.5, f"{len(during)} states in 0.5 s"
        assert max(abs(v) for m in during[-20:] for v in m.velocity) < 0.01, "the arm must stand still"
        np.testing.assert_allclose(applied[-1][1].velocity, good)
        assert sim.returncode is None
    finally:
        probe.close()
        codes = stop_all(sim)
    err = stderr_text(sim)
    rejected = [ln for ln in err.splitlines() if "rejected command" in ln]
    assert 1 <= len(rejected) <= 4, f"expected a few throttled lines, got {len(rejected)}:\n{err}"
    assert any("not finite for right_s0" in ln or "values, expected 7" in ln for ln in rejected)
    assert "holding the arm" in err
    assert codes["sim"] == 0, err


@pytest.mark.timeout(90)
def test_unheard_streams_are_not_written(ros_env: dict[str, str], tmp_path: Path) -> None:
    """A realtime sim writes /clock only once a reader matches (nodes.common.heard): the first
    /clock a late reader gets is one of the first few the sim wrote, while the joint states, read
    all along, have gone out at every state meanwhile. Both writers number what they write."""
    sim = start("sim", {"mode": "realtime"}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        states: list[int] = []
        clocks: list[int] = []

        def numbered(into: list[int]):
            return lambda _msg, info: into.append(int(info["publication_sequence_number"]))

        probe.node.create_subscription(JointState, "/joint_states", numbered(states), 100)
        assert probe.spin_until(lambda: len(states) > 500, 30, alive=[sim]), "no joint states"
        probe.node.create_subscription(Clock, "/clock", numbered(clocks), 100)
        assert probe.spin_until(lambda: len(clocks) > 50, 30, alive=[sim]), "no /clock once read"
        written_before = states[-1]  # the states written up to about the time /clock was read
        assert written_before > 500
        assert clocks[0] < 0.2 * written_before, (
            f"the first /clock read is sample number {clocks[0]}: the ones before it were written "
            f"while nobody read them ({written_before} joint states by then)"
        )
    finally:
        probe.close()
        codes = stop_all(sim)
    assert codes["sim"] == 0, stderr_text(sim)


@pytest.mark.timeout(90)
def test_joint_state_commands_by_name_and_unknown_names(ros_env: dict[str, str], tmp_path: Path) -> None:
    """JointState commands map by name in any order; an unknown or missing name is rejected and
    the lockstep sim still advances under the last safe command (it must never stall a run)."""
    sim = start(
        "sim",
        {"mode": "lockstep", "control_period": 0.01, "command_format": "joint_state"},
        ros_env,
        tmp_path,
    )
    probe = Probe(ros_env)
    try:
        probe.subscribe(JointState, "/joint_states")
        applied = probe.subscribe(JointState, "/sim/applied_command")
        cmd = probe.publisher(JointState, "/velocity_controller/commands")
        assert probe.spin_until(lambda: applied and cmd.get_subscription_count() > 0, 30, alive=[sim])

        def send(names, vel):
            last = stamp_ns(applied[-1][1]) if applied else -1
            cmd.publish(JointState(name=list(names), velocity=[float(v) for v in vel]))
            assert probe.spin_until(lambda: applied and stamp_ns(applied[-1][1]) > last, 10, alive=[sim])
            return list(applied[-1][1].velocity), stamp_ns(applied[-1][1])

        names = list(reversed(RIGHT_ARM_JOINTS))
        vel = [0.01 * (i + 1) for i in range(7)]  # right_w2 first
        got, t1 = send(names, vel)
        np.testing.assert_allclose(got, list(reversed(vel)))
        got, t2 = send(["left_s0"] + names[1:], vel)
        np.testing.assert_allclose(got, list(reversed(vel)))  # kept the last safe command
        got, t3 = send(names[:6], vel[:6])
        np.testing.assert_allclose(got, list(reversed(vel)))
        assert t1 < t2 < t3, "a rejected command must still advance the lockstep sim"
    finally:
        probe.close()
        stop_all(sim)
    err = stderr_text(sim)
    assert "unknown joint(s) left_s0" in err, err


@pytest.mark.timeout(60)
def test_bad_parameters_exit_with_one_line_naming_them(ros_env: dict[str, str], tmp_path: Path) -> None:
    cases = {
        "initial_joint_angles": {"initial_joint_angles": [0.0] * 6},
        "mode": {"mode": "fast"},
        "control_period": {"mode": "lockstep", "control_period": 0.0015},
        "kv": {"kv": [100.0, 100.0, 100.0, 100.0, 100.0, 100.0, -1.0]},
        "realtime_priority": {"realtime_priority": 120},
    }
    procs = {name: start("sim", params, ros_env, tmp_path / name) for name, params in cases.items()}
    for name, proc in procs.items():
        rc = proc.popen.wait(60)
        lines = [ln for ln in stderr_text(proc).splitlines() if ln.strip()]
        assert rc == 2, (name, rc, lines)
        assert len(lines) == 1 and f"'{name}'" in lines[0], (name, lines)
    # a joint outside its limits is refused too, naming the parameter
    q = list(Q0)
    q[3] = -1.0
    rc, err = run_to_exit("sim", {"initial_joint_angles": q}, ros_env, tmp_path / "limits")
    assert rc == 2 and "initial_joint_angles" in err and "right_e1" in err, err
