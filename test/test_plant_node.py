"""The realistic plant over real DDS: sim_node's delays in lockstep, the guard, identical bags.

sim_node steps the same :class:`baxter_ctc.plant.Plant` as the batch runner; these tests check
from outside, through its topics and through `baxter-ctc launch`, that a command acts exactly
command_delay after it is received, that each joint state is stamped with its measurement time
and published state_delay later (/clock says the present), that bad commands are refused, and
that two lockstep launches with one seed record the same messages.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from clirun import run_cli
from rosgraph_msgs.msg import Clock
from rosnodes import Probe, stamp_ns, start, stderr_text, stop_all
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from baxter_ctc.bag import read_bag

Q0 = [0.5235987756, -0.5235987756, 1.0471975512, 0.7853981634, -1.0471975512, 0.7853981634, 0.0]
MS = 1_000_000


@pytest.mark.timeout(120)
def test_lockstep_sim_delays_commands_and_states_exactly(ros_env: dict[str, str], tmp_path: Path) -> None:
    """20 ms command delay, 10 ms state delay, 100 Hz states, 10 ms per command: the state
    measured at sim time 20 ms (the command's arrival) is still at rest, the one at 30 ms has
    moved; every state is 10 ms behind /clock; a 1e6 rad/s command is refused."""
    sim = start(
        "sim",
        {
            "mode": "lockstep",
            "control_period": 0.01,
            "command_delay": 0.02,
            "state_delay": 0.01,
            "state_rate": 100.0,
            "lockstep_republish_period": 0.2,
        },
        ros_env,
        tmp_path,
    )
    probe = Probe(ros_env)
    try:
        states = probe.subscribe(JointState, "/joint_states")
        clocks = probe.subscribe(Clock, "/clock")
        cmd = probe.publisher(Float64MultiArray, "/velocity_controller/commands")
        assert probe.spin_until(
            lambda: len(states) >= 1 and cmd.get_subscription_count() > 0, 30, alive=[sim]
        )
        assert stamp_ns(states[-1][1]) == 0

        def step(u: list[float]) -> JointState:
            n, last = len(states), stamp_ns(states[-1][1])
            cmd.publish(Float64MultiArray(data=[float(x) for x in u]))
            assert probe.spin_until(
                lambda: len(states) > n and stamp_ns(states[-1][1]) > last, 10, alive=[sim]
            ), "no state after a command"
            probe.spin(0.02)
            return states[-1][1]

        u = [0.1, 0, 0, 0, 0, 0, 0]
        got = [step(u) for _ in range(5)]
        # stamp = measurement time since the first state; the first command arrives at 20 ms
        assert [stamp_ns(m) for m in got] == [10 * MS * (k + 1) for k in range(5)]
        moved = [float(m.position[0] - Q0[0]) for m in got]
        assert all(abs(x) < 1e-7 for x in moved[:3]), moved  # measured at 10, 20, 30 ms: s0 at rest
        assert moved[3] > 1e-5 and moved[4] > moved[3], moved  # 40 ms: 10 ms after the arrival
        clock_ns = sorted(c.clock.sec * 1_000_000_000 + c.clock.nanosec for _, c in clocks)
        assert clock_ns[-1] - stamp_ns(got[-1]) == 10 * MS, "a state is published state_delay late"
        before = stamp_ns(got[-1])
        after = step([1e6, 0, 0, 0, 0, 0, 0])  # refused; the sim still advances
        assert stamp_ns(after) == before + 10 * MS
        assert probe.spin_until(lambda: "above its speed limit" in stderr_text(sim), 5)
        assert sim.returncode is None
    finally:
        probe.close()
        codes = stop_all(sim)
    assert codes["sim"] == 0, stderr_text(sim)


def _messages(bag: Path) -> dict[str, list]:
    """Joint states (the sim's wait re-sends of one state dropped) and commands, as plain tuples."""
    contents = read_bag(bag)
    states: list = []
    for _, m in contents.messages["/joint_states"]:
        row = (stamp_ns(m), tuple(m.position), tuple(m.velocity))
        if not states or states[-1] != row:
            states.append(row)
    commands = [tuple(m.data) for _, m in contents.messages["/velocity_controller/commands"]]
    return {"states": states, "commands": commands}


@pytest.mark.timeout(600)
def test_two_lockstep_launches_with_one_seed_record_the_same_messages(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """scleronomic_real through the launcher (default interface), 1 s of KC: seed 0 twice gives
    the same states and commands message for message; seed 1 gives other noise."""
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        bag = tmp_path / name
        res = run_cli(
            [
                "launch",
                "scleronomic_real",
                "--method",
                "kc",
                "--duration",
                "1",
                "--set",
                "sim.ros_profile=default",
                "--set",
                f"sim.seed={seed}",
                "--bag",
                str(bag),
            ],
            ros_env,
        )
        assert res.returncode == 0, f"{res.stdout}\n{res.stderr}"
        runs[name] = _messages(bag)
    a, b, c = runs["a"], runs["b"], runs["c"]
    assert len(a["states"]) >= 100 and len(a["commands"]) >= 99
    assert a == b
    pa = np.array([s[1] for s in a["states"]])
    pc = np.array([s[1] for s in c["states"][: len(pa)]])
    assert np.max(np.abs(pa - pc)) > 1e-6, "another seed must give other noise"


@pytest.mark.timeout(300)
def test_the_nodes_lead_the_trajectory_start_as_the_batch_does(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """scleronomic_real without noise, 20 ms each way, KC, 2 s, lockstep through the launcher: the
    controller node issues its first command 40 ms of state time before the trajectory's t = 0
    (the state's declared age plus the lead, Controller.lead_time), says where t = 0 falls on
    ~/trajectory_clock, and the bag's errors are the batch's (measured: max 0.1834 mm in both,
    RMS within 1 %; without the lead the node's max was 0.468 mm)."""
    import json

    from baxter_ctc.config import load_experiment
    from baxter_ctc.experiment import run_experiment

    sets = ["sim.position_noise=0", "sim.velocity_noise=0", "sim.quantisation=0"]
    sets += ["sim.command_delay=0.02", "sim.state_delay=0.02"]
    bag, report = tmp_path / "bag", tmp_path / "report"
    args = [
        "launch",
        "scleronomic_real",
        "--method",
        "kc",
        "--duration",
        "2",
        "--set",
        "sim.ros_profile=default",
    ]
    for item in sets:
        args += ["--set", item]
    res = run_cli([*args, "--bag", str(bag), "--report", str(report), "--no-plots"], ros_env)
    assert res.returncode == 0, f"{res.stdout}\n{res.stderr}"
    contents = read_bag(bag)
    (clock,) = [m for _, m in contents.messages["/controller/trajectory_clock"]]
    first_echo = contents.messages["/controller/command"][0][1]
    assert stamp_ns(clock) - stamp_ns(first_echo) == 40_000_000
    assert clock.time_ref.sec == 0 and clock.time_ref.nanosec == 0
    m = json.loads((report / "metrics.json").read_text())
    batch = run_experiment(load_experiment("scleronomic_real", sets), "kc", duration=2.0).metrics
    assert m["max_error"] == pytest.approx(batch["max_error"], rel=0.01)
    for axis in "xyz":
        assert m[axis]["rms"] == pytest.approx(batch[axis]["rms"], rel=0.03), axis


@pytest.mark.timeout(120)
def test_realtime_sim_guard_over_dds(ros_env: dict[str, str], tmp_path: Path) -> None:
    """Realtime sim, 100 Hz commands for 2 s each: 1e6 rad/s on every joint (refused: the arm
    stays), then every joint at its speed limit toward its upper, then its lower angle limit.
    Measured from /joint_states (500 Hz): within each angle limit (1 mrad tolerance) and at most
    1.02 x the speed limit."""
    from baxter_ctc.model import read_limits

    lim = read_limits()
    v = np.array([2.0] * 4 + [4.0] * 3)
    # command_timeout 1 s: a loaded probe that pauses 0.2 s between two of its commands made the
    # sim hold mid-motion (seen in CI), and stopping every joint at once from full speed drags the
    # torque-limited shoulder past its speed limit (1.12-1.18 x): a different test than the guard's
    sim = start("sim", {"mode": "realtime", "publish_rate": 500.0, "command_timeout": 1.0}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        states = probe.subscribe(JointState, "/joint_states")
        cmd = probe.publisher(Float64MultiArray, "/velocity_controller/commands")
        assert probe.spin_until(
            lambda: len(states) >= 1 and cmd.get_subscription_count() > 0, 30, alive=[sim]
        )
        worst_past, worst_speed = -np.inf, 0.0
        for u in (np.full(7, 1e6), v, -v):
            # 2 s per phase by the states' stamps, so that a loaded probe still gives each phase
            # its full length of sim states
            n0 = len(states)
            t_end = stamp_ns(states[-1][1]) + 2_000_000_000
            deadline = time.monotonic() + 20.0
            while stamp_ns(states[-1][1]) < t_end and time.monotonic() < deadline:
                cmd.publish(Float64MultiArray(data=[float(x) for x in u]))
                probe.spin(0.01)
            got = [m for _, m in states[n0:]]
            assert len(got) >= 50, len(got)  # 1000 at 500 Hz; far fewer when the machine is loaded
            q = np.array([m.position for m in got])
            qd = np.array([m.velocity for m in got])
            worst_past = max(worst_past, float(np.max(np.maximum(q - lim.upper, lim.lower - q))))
            worst_speed = max(worst_speed, float(np.max(np.abs(qd) / v)))
            if u[0] > 1e3:
                assert np.max(np.abs(q - np.array(Q0))) < 1e-5, "a refused command must not move the arm"
        print(
            f"\nover DDS: worst past a limit {worst_past * 1e3:.3f} mrad, worst speed {worst_speed:.4f} x limit"
        )
        assert worst_past <= 1e-3
        assert worst_speed <= 1.02
        assert "above its speed limit" in stderr_text(sim)
    finally:
        probe.close()
        codes = stop_all(sim)
    assert codes["sim"] == 0, stderr_text(sim)
