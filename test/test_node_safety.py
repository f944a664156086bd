"""Runtime safety of controller_node and sim_node over real DDS (issue 10, services of issue 11).

Every test starts the real nodes as processes and measures from what crosses DDS: the commands,
/joint_states (the sim's measured velocities, stamped in wall time in realtime mode) and /rosout.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from armprobe import (
    CMD,
    FAST,
    KC,
    Q0,
    ROSOUT,
    T,
    around_worst,
    await_command_readers,
    await_motion,
    await_moving,
    call_trigger,
    command_steps,
    joint_state_msg,
    kc_fed_by_probe,
    log_time,
    quiet_after,
    realtime_pair,
    reference_jump,
    stream_states,
    trigger_client,
    warnings_of,
    worst_step_ratio,
)
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rcl_interfaces.msg import Log
from rclpy.qos import qos_profile_sensor_data
from rosnodes import Probe, start, stderr_text, stop_all
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from baxter_ctc.launch import write_params
from baxter_ctc.nodes.sim_node import MAX_CATCH_UP_S

SILENCE = "no joint state for"  # the controller's stale warning


def zero_warnings(ctrl: Any) -> list[str]:
    """The controller's warnings that its states went stale (the stamps' age or the receipt time,
    whichever shows it first, is their text), with any count of unreported ones."""
    return [ln for ln in stderr_text(ctrl).splitlines() if ln.endswith(("sending zero velocity", "report)"))]


def stream_past_warnings(probe: Probe, pub: Any, ctrl: Any, t_last: float, ahead_ns: int = 0) -> float:
    """Stream on, 1.2 s at a time and at most 3 times, while the controller's last stale warning
    is under 1.1 s old; the wall time of the last state.

    The controller warns at most once a second (its Throttle(1.0)): a probe paused by load within
    the last second (a silence of its own) would hide the warning of a silence timed next (CI,
    46c75cb)."""
    for _ in range(3):
        if not [ln for ln in zero_warnings(ctrl) if log_time(ln) > t_last - 1.1]:
            break
        t_last = stream_states(probe, pub, 1.2, ahead_ns=ahead_ns)
    return t_last


@pytest.mark.timeout(120)
def test_skewed_stamps_then_silence_stop_within_three_periods(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """Stamps 5 s ahead hide nothing: the receipt time on the controller's clock shows the silence.
    The skew is logged once; the silence gives one warning and zeros within 3 T + 20 ms."""
    with kc_fed_by_probe(ros_env, tmp_path) as (ctrl, probe, cmds, pub):
        t_last = stream_states(probe, pub, 2.0, ahead_ns=5_000_000_000)
        t_last = stream_past_warnings(probe, pub, ctrl, t_last, ahead_ns=5_000_000_000)
        probe.spin(0.5)
    running = [t for t, m in cmds if np.any(m.data) and t < t_last]
    assert len(running) > 50, "skewed (but live) stamps must still run the trajectory"
    after = [(t, np.asarray(m.data)) for t, m in cmds if t > t_last]
    zero = [t for t, u in after if not np.any(u)]
    assert zero, "no zero command after the silence"
    assert all(not np.any(u) for t, u in after if t >= zero[0])
    err = stderr_text(ctrl)
    assert err.count("ahead of this clock") == 1, err[-3000:]
    # one warning for this silence (a loaded machine may have made the probe pause before, too)
    silence = [ln for ln in err.splitlines() if SILENCE in ln and log_time(ln) > t_last]
    assert len(silence) == 1, err[-3000:]
    # the reaction is timed on the controller's own clock (its warning goes with the zero); the
    # probe's receipt of the zero adds its own DDS and scheduling delay, printed for reference
    delay = log_time(silence[0]) - t_last
    print(
        f"\nzero velocity {delay * 1e3:.1f} ms after the last state at the controller, received "
        f"{(zero[0] - t_last) * 1e3:.1f} ms after (limit {(3 * T + 0.02) * 1e3:.0f} ms)"
    )
    assert delay <= 3 * T + 0.02


@pytest.mark.timeout(120)
def test_silences_within_a_second_of_a_warning_are_counted_in_the_next(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """The stale warning is throttled to one a second, but a silence it does not report is not
    lost: the next warning says how many began since the last one."""
    with kc_fed_by_probe(ros_env, tmp_path) as (ctrl, probe, _cmds, pub):
        stream_states(probe, pub, 1.5)
        for _ in range(2):  # two silences of 10 T, the second within the first's second
            probe.spin(0.1)
            stream_states(probe, pub, 0.2)
        t_last = stream_past_warnings(probe, pub, ctrl, stream_states(probe, pub, 1.2))
        probe.spin(0.5)  # then a silence once a second without a warning has passed
    warned = zero_warnings(ctrl)
    assert warned and log_time(warned[-1]) > t_last, warned
    # a load pause of the probe's own may add a silence, never remove one: at least the second
    counted = [int(ln.split(" more episodes")[0].rsplit("(", 1)[1]) for ln in warned if "more episodes" in ln]
    assert counted and len(warned) + sum(counted) >= 3, warned


RESUME_WITHIN_S = 10.0  # after a stall, the time the tests give the run to make its 50 steps


def steps_after_zero(cmds: list[tuple[float, Any]], t0: float) -> list[tuple[float, np.ndarray]]:
    """The command steps from the first zero velocity received after t0 on ([] before it)."""
    zeros = [t for t, m in cmds if t > t0 and not np.any(m.data)]
    return command_steps([(t, m) for t, m in cmds if zeros and t >= zeros[0]])


@pytest.mark.timeout(120)
def test_a_stall_of_the_whole_machine_stops_the_arm_then_ramps_back(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """The controller and its state source pause together for 0.3 s (SIGSTOP of the controller,
    the probe silent), as a stalled host or a throttled container pauses both; the source resumes
    10 ms after the controller. The controller cannot tell that from a dead stream when it wakes:
    zero velocity at the probe within the stale limit (3 T) + 30 ms of its wake-up, then, on the
    new states, the trajectory again, ramped from rest (no step above max_acceleration x T).

    Chosen over a grace for the states queued behind the wake-up: that grace kept the arm moving
    through such stalls, but then chased the lost time at the rate profile's gains (2 of 3
    realtime KC runs at 500 Hz degraded, max error 44 and 60 mm, against 0 of 4 without it)."""
    with kc_fed_by_probe(ros_env, tmp_path) as (ctrl, probe, cmds, pub):
        stream_states(probe, pub, 1.5)
        ctrl.popen.send_signal(signal.SIGSTOP)
        time.sleep(0.3)
        ctrl.popen.send_signal(signal.SIGCONT)
        t_cont = time.time()
        time.sleep(0.01)
        stream_states(probe, pub, 1.0)
        # a loaded machine may stall the pair again (each stall: a zero, a ramp): stream on until
        # the trajectory has made its 50 steps, for up to RESUME_WITHIN_S
        deadline = time.monotonic() + RESUME_WITHIN_S
        while len(steps_after_zero(cmds, t_cont)) <= 50 and time.monotonic() < deadline:
            stream_states(probe, pub, 0.2)
    err = stderr_text(ctrl)
    zeros = [t for t, m in cmds if t > t_cont and not np.any(m.data)]
    assert zeros, ("no zero velocity after the stall", err[-3000:])
    print(f"\nzero velocity received {(zeros[0] - t_cont) * 1e3:.1f} ms after the wake-up")
    assert zeros[0] - t_cont <= 3 * T + 0.03
    after = [(t, m) for t, m in cmds if t >= zeros[0]]
    steps = steps_after_zero(cmds, t_cont)
    assert len(steps) > 50, ("the trajectory did not resume on the new states", err[-3000:])
    assert worst_step_ratio(steps) <= 1.0 + 1e-9, around_worst(after, steps)


#: bound on the tip speed of armprobe's FAST trajectory: 2 pi |amplitude| / period (m/s)
_FAST = yaml.safe_load(FAST)
FAST_TOP_SPEED = 2.0 * np.pi * float(np.linalg.norm(_FAST["amplitude"])) / float(_FAST["period"])
SETTLE_S = 0.3  # after the sim's wake-up, by which the catch-up transient has gone (40-60 ms seen)


@pytest.mark.timeout(150)
def test_sim_stall_resumes_without_a_lurch(ros_env: dict[str, str], tmp_path: Path) -> None:
    """1 s SIGSTOP of the realtime sim, KC at 100 Hz on a 4 s-period trajectory: no command step
    above max_acceleration x T at start-up or after the resume, and the reference does not jump."""
    sim, ctrl, probe = realtime_pair(ros_env, tmp_path)
    try:
        cmds = probe.subscribe(Float64MultiArray, CMD)
        desired = probe.subscribe(PointStamped, "/controller/desired_position")
        errors = probe.subscribe(Vector3Stamped, "/controller/tracking_error")
        await_motion(probe, cmds, [sim, ctrl])
        sim.popen.send_signal(signal.SIGSTOP)
        t_stop = time.time()
        probe.spin(1.0)
        sim.popen.send_signal(signal.SIGCONT)
        t_cont = time.time()
        probe.spin(2.0)
        # a loaded machine may stall the sim again (another zero and ramp): until 50 steps are in
        probe.spin_until(
            lambda: sum(1 for t, _ in command_steps(cmds) if t > t_cont) > 50,
            RESUME_WITHIN_S,
            alive=[sim, ctrl],
        )
        assert ctrl.returncode is None and sim.returncode is None
    finally:
        probe.close()
        stop_all(ctrl, sim)
    stalled = [t for t, m in cmds if t_stop < t < t_cont and not np.any(m.data)]
    assert stalled, "the controller must send zeros while the sim is silent"
    steps = command_steps(cmds)
    resumed = [d for t, d in steps if t > t_cont]
    assert len(resumed) > 50, ("too few steps after the resume", stderr_text(ctrl)[-3000:])
    worst, worst_resume = worst_step_ratio(steps), worst_step_ratio([(0.0, d) for d in resumed])
    jump = reference_jump(desired, t_stop, t_cont)  # by stamp: no state is stamped in the stall
    after = [(t, np.linalg.norm([m.vector.x, m.vector.y, m.vector.z])) for t, m in errors if t > t_cont]
    peak = max(e for _, e in after)
    settled = float(np.median([e for t, e in after if t > t_cont + SETTLE_S]))
    print(
        f"\nlargest command step / (max_acceleration T): {worst:.3f} overall, {worst_resume:.3f} "
        f"after the resume; reference moved {jump * 1e3:.3f} mm over the stall, largest tracking "
        f"error after it {peak * 1e3:.3f} mm, median {settled * 1e3:.3f} mm from {SETTLE_S:g} s on"
    )
    assert worst <= 1.0 + 1e-9, around_worst(cmds, steps)
    # the sim runs up to MAX_CATCH_UP_S of catch-up physics on waking, and the reference follows the arm
    assert jump < 10e-3, "the reference jumped: the trajectory clock ran on through the stall"
    # That catch-up runs under the command from before the stall, so for a moment the tip is off
    # by up to MAX_CATCH_UP_S at the trajectory's top speed (0.5-3.4 mm seen, 20-60 ms after the
    # wake, the larger on a loaded machine); then the arm must track again (the median: a loaded
    # machine's later stale period, a zero and a ramp, left up to 0.94 mm for a moment).
    assert peak < MAX_CATCH_UP_S * FAST_TOP_SPEED, "the arm was farther off than the sim's catch-up explains"
    assert settled < 0.3e-3, "the arm did not track again after the resume"


POSES = {
    "thesis": Q0,
    "neutral": [0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0],
    "stretched": [0.0, 0.0, 0.0, 0.02, 0.0, 0.02, 0.0],
}


@pytest.mark.timeout(120)
@pytest.mark.parametrize("pose", list(POSES))
def test_no_start_up_step_above_the_acceleration_limit(
    ros_env: dict[str, str], tmp_path: Path, pose: str
) -> None:
    """Realtime, 100 Hz (a probe keeps up with that; with lockstep's bursts it drops commands):
    from rest, each step <= max_acceleration x T."""
    sim = start("sim", {"mode": "realtime", "initial_joint_angles": POSES[pose]}, ros_env, tmp_path)
    ctrl = start("controller", {**KC, "duration": 0.5, "auto_start": False}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        cmds = probe.subscribe(Float64MultiArray, CMD)
        go = trigger_client(probe, "start")
        await_command_readers(probe, [sim, ctrl])
        assert call_trigger(probe, go).success
        assert ctrl.popen.wait(90) == 0, stderr_text(ctrl)[-2000:]
        probe.spin(0.3)
    finally:
        probe.close()
        stop_all(ctrl, sim)
    assert len(command_steps(cmds)) >= 25, len(cmds)  # 50 steps, less any stale periods
    worst = worst_step_ratio(command_steps(cmds))
    print(f"\n{pose}: largest start-up step / (max_acceleration T) = {worst:.3f}")
    assert worst <= 1.0 + 1e-9, around_worst(cmds, command_steps(cmds))


def _second(node: str, name: str, params: dict[str, Any], env: dict[str, str], tmp_path: Path):
    pfile = write_params(tmp_path / name / "params.yaml", name, params)
    return start(node, {}, env, tmp_path / name, extra_args=["-r", f"__node:={name}"], params_file=pfile)


@pytest.mark.timeout(150)
@pytest.mark.parametrize("role", ["controller", "sim"])
def test_a_second_controller_or_sim_is_warned_about_and_held(
    ros_env: dict[str, str], tmp_path: Path, role: str
) -> None:
    """A second publisher on the command topic (or on /joint_states): the controller warns within
    1 s of it appearing and sends zero velocity from then on."""
    sim, ctrl, probe = realtime_pair(ros_env, tmp_path)
    other = None
    topic = CMD if role == "controller" else "/joint_states"
    try:
        cmds = probe.subscribe(Float64MultiArray, CMD)
        log = probe.subscribe(Log, "/rosout", ROSOUT)
        await_motion(probe, cmds, [sim, ctrl], 0.5)
        other = (
            _second("controller", "controller_b", KC, ros_env, tmp_path)
            if role == "controller"
            else _second(
                "sim",
                "sim_b",
                {"mode": "realtime", "initial_joint_angles": POSES["neutral"]},
                ros_env,
                tmp_path,
            )
        )
        assert probe.spin_until(lambda: probe.node.count_publishers(topic) > 1, 60, alive=[sim, ctrl, other])
        t_seen = time.time()
        text = (
            ("other publisher(s) on",)
            if role == "controller"
            else ("publishers on /joint_states", "two sources")
        )  # by count, or by stamps going back
        names = ["controller", "controller_b"] if role == "controller" else ["controller"]
        assert probe.spin_until(lambda: all(warnings_of(log, n, *text) for n in names), 20.0), [
            (m.name, m.msg[:80]) for _, m in log
        ]
        t_warn = warnings_of(log, "controller", *text)[0]  # the one that was running
        t_all = max(warnings_of(log, n, *text)[0] for n in names)  # the new one warns as it starts
        probe.spin(1.0)
        assert ctrl.returncode is None
    finally:
        probe.close()
        stop_all(ctrl, sim, other)
    print(
        f"\n{role}: warning {t_warn - t_seen:+.3f} s after the probe saw the second publisher "
        f"({t_all - t_seen:+.3f} s for the last of {names})"
    )
    assert t_warn - t_seen <= 1.0
    mine = [np.asarray(m.data) for t, m in cmds if t > t_all + 0.05]
    assert mine and not any(np.any(u) for u in mine), "the controllers must hold"
    assert "holding (zero velocity) until ~/resume" in stderr_text(ctrl)


@pytest.mark.timeout(150)
def test_sim_warns_about_a_second_command_publisher(ros_env: dict[str, str], tmp_path: Path) -> None:
    sim = start("sim", {"mode": "realtime"}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        log = probe.subscribe(Log, "/rosout", ROSOUT)
        first = probe.publisher(Float64MultiArray, CMD)
        assert probe.spin_until(lambda: first.get_subscription_count() > 0, 60, alive=[sim])
        probe.spin(0.5)
        assert not warnings_of(log, "sim", "publishers on"), "one publisher is normal"
        second = probe.node.create_publisher(Float64MultiArray, CMD, 10)
        t0 = time.time()
        assert probe.spin_until(lambda: warnings_of(log, "sim", "2 publishers on"), 5.0), second
        print(
            f"\nsim warned {warnings_of(log, 'sim', '2 publishers on')[0] - t0:.3f} s after the second publisher"
        )
        assert warnings_of(log, "sim", "2 publishers on")[0] - t0 <= 1.0
    finally:
        probe.close()
        stop_all(sim)


@pytest.mark.timeout(150)
@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM", "stop"])
def test_interrupt_or_stop_sends_zero_velocity(ros_env: dict[str, str], tmp_path: Path, how: str) -> None:
    """SIGINT, SIGTERM or ~/stop while moving: |qd| < 0.01 rad/s within 50 ms (from
    /joint_states), long before the sim's own 0.2 s command timeout; the controller exits 0."""
    sim, ctrl, probe = realtime_pair(ros_env, tmp_path)  # the sim's command timeout: 0.2 s
    try:
        cmds = probe.subscribe(Float64MultiArray, CMD)
        states = probe.subscribe(JointState, "/joint_states")
        client = trigger_client(probe, "stop")  # early: the server must match its request writer too
        await_motion(probe, cmds, [sim, ctrl], states=states)
        await_moving(probe, states, [sim, ctrl])
        t0 = time.time()
        if how == "stop":  # (its answer can be lost: rclpy warns "failed to send response")
            client.call_async(Trigger.Request())
        else:
            ctrl.popen.send_signal(getattr(signal, how))
        probe.spin(0.5)
        rc = ctrl.popen.wait(10)
    finally:
        probe.close()
        stop_all(ctrl, sim)
    quiet = quiet_after(states, t0)
    print(f"\n{how}: |qd| < 0.01 rad/s {quiet * 1e3:.1f} ms after")
    assert quiet <= 0.05
    assert rc == 0, stderr_text(ctrl)[-2000:]


@pytest.mark.timeout(120)
def test_joint_states_qos_sensor_data_takes_best_effort_states(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """A best-effort driver: joint_states_qos sensor_data connects, the reliable default does not."""
    best = _second(
        "controller",
        "ctrl_best",
        {**KC, "joint_states_qos": "sensor_data", "command_topic": "/cmd_best"},
        ros_env,
        tmp_path,
    )
    rel = _second("controller", "ctrl_rel", {**KC, "command_topic": "/cmd_rel"}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        got_best = probe.subscribe(Float64MultiArray, "/cmd_best")
        got_rel = probe.subscribe(Float64MultiArray, "/cmd_rel")
        pub = probe.publisher(JointState, "/joint_states", qos_profile_sensor_data)
        assert probe.spin_until(lambda: pub.get_subscription_count() >= 1, 60, alive=[best, rel])
        assert probe.spin_until(lambda: probe.node.count_subscribers("/joint_states") >= 2, 30)
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            pub.publish(joint_state_msg(Q0, time.time_ns()))
            probe.spin(0.005)
    finally:
        probe.close()
        stop_all(best, rel)
    assert sum(np.any(m.data) for _, m in got_best) > 50
    assert not got_rel, "a reliable subscription must not match a best-effort publisher"
