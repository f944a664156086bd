"""What the node-safety tests share: a realtime sim + KC pair on a fast trajectory, a probe's
service calls, and the measures they take from what crosses DDS (commands, joint states, /rosout)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosnodes import Probe, stamp_s, start, stderr_text, stop_all
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from baxter_ctc.config import RobotSection
from baxter_ctc.model import RIGHT_ARM_JOINTS
from baxter_ctc.nodes.diagnostics import status_values

Q0 = [0.5235987756, -0.5235987756, 1.0471975512, 0.7853981634, -1.0471975512, 0.7853981634, 0.0]
FAST = "{type: thesis_4_9, amplitude: [0.015, 0.045, 0.030], period: 4.0}"  # 4 s period
RATE = 100.0
T = 1.0 / RATE
STEP_MAX = np.asarray(RobotSection().max_acceleration) * T  # the default limit per period
CMD = "/velocity_controller/commands"
KC = {"method": "kc", "rate": RATE, "duration": 60.0, "trajectory": FAST}
# /rosout keeps its last messages for late subscribers: a node that warns as it starts is heard
ROSOUT = QoSProfile(
    depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def joint_state_msg(q: list[float], stamp_ns: int) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.name = list(RIGHT_ARM_JOINTS)
    msg.position = [float(v) for v in q]
    return msg


@contextmanager
def kc_fed_by_probe(
    env: dict[str, str], tmp_path: Path, stale_periods: float = 3.0
) -> Iterator[tuple[Any, Probe, list, Any]]:
    """KC at 100 Hz with the given stale limit, its joint states from the probe's publisher:
    (controller, probe, the commands received, the state publisher); both stopped at the end."""
    ctrl = start("controller", {**KC, "stale_timeout_periods": stale_periods}, env, tmp_path)
    probe = Probe(env)
    try:
        cmds = probe.subscribe(Float64MultiArray, CMD)
        pub = probe.publisher(JointState, "/joint_states")
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, 60, alive=[ctrl])
        yield ctrl, probe, cmds, pub
    finally:
        probe.close()
        stop_all(ctrl)


def stream_states(probe: Probe, pub: Any, seconds: float, ahead_ns: int = 0) -> float:
    """Publish fresh states at Q0 every 4 ms for ``seconds`` (stamps ``ahead_ns`` ahead of now);
    the wall time of the last one."""
    t_last = time.time()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pub.publish(joint_state_msg(Q0, time.time_ns() + ahead_ns))
        t_last = time.time()
        probe.spin(0.004)
    return t_last


def command_steps(cmds: list[tuple[float, Any]]) -> list[tuple[float, np.ndarray]]:
    """(receipt time, u_k - u_{k-1}) for every command that is not a stop (all zeros)."""
    out, prev = [], np.zeros(7)
    for t, m in cmds:
        u = np.asarray(m.data)
        if np.any(u):
            out.append((t, u - prev))
        prev = u
    return out


def worst_step_ratio(steps: list[tuple[float, np.ndarray]]) -> float:
    return max((float(np.max(np.abs(d) / STEP_MAX)) for _, d in steps), default=0.0)


def around_worst(cmds: list[tuple[float, Any]], steps: list[tuple[float, np.ndarray]]) -> str:
    """The commands around the largest step, for the failure message (a lost message shows)."""
    k = int(np.argmax([float(np.max(np.abs(d) / STEP_MAX)) for _, d in steps]))
    t_k = steps[k][0]
    return "\n".join(
        f"{t - t_k:+.4f} s {np.round(np.asarray(m.data), 4)}" for t, m in cmds if abs(t - t_k) < 0.05
    )


def log_time(line: str) -> float:
    """The wall time of an rcutils log line: '[WARN] [1797305255.641379624] [node]: ...'."""
    return float(line.split("] [", 2)[1])


def reference_jump(desired: list[tuple[float, Any]], t_before: float, t_after: float) -> float:
    """|p_d| change from the last step before t_before to the first after t_after, by the steps'
    stamps (the wall time of the state each step used in realtime), not by their receipt: a
    loaded probe receives steps late, so the last one received before t_before may be one from
    well before (our reading of a 12.7 mm "jump" in one fresh-clone CI run, about 180 ms of this
    trajectory's motion at its top speed).

    A trajectory clock that ran on through a 1 s pause would move p_d by tens of mm here (4 s
    period, 45 mm amplitude); a paused one by about one period's worth (< 1 mm).
    """
    before = [(stamp_s(m), m.point) for _, m in desired if stamp_s(m) < t_before]
    after = [(stamp_s(m), m.point) for _, m in desired if stamp_s(m) > t_after]
    assert before and after, "no reference on one side of the pause"
    a = max(before, key=lambda sp: sp[0])[1]
    b = min(after, key=lambda sp: sp[0])[1]
    return float(np.linalg.norm([b.x - a.x, b.y - a.y, b.z - a.z]))


def realtime_pair(env: dict[str, str], tmp_path: Path) -> tuple[Any, Any, Probe]:
    """A realtime sim, KC at 100 Hz on the 4 s-period trajectory (started by await_motion once
    the probe listens, so that it sees the first command), and a probe."""
    return (
        start("sim", {"mode": "realtime"}, env, tmp_path),
        start("controller", {**KC, "auto_start": False}, env, tmp_path),
        Probe(env),
    )


def trigger_client(probe: Probe, service: str) -> Any:
    client = probe.node.create_client(Trigger, f"/controller/{service}")
    assert probe.spin_until(client.service_is_ready, 60), f"no /controller/{service}"
    return client


def call_trigger(probe: Probe, client: Any) -> Any:
    future = client.call_async(Trigger.Request())
    assert probe.spin_until(future.done, 10), "no answer"
    return future.result()


def newest_speed(states: list[tuple[float, Any]], window: float = 0.1) -> float:
    """max |qd| over the joint states stamped within ``window`` s of the newest one (stamps, not
    receipt times: a probe that was not scheduled for a while still judges the arm's motion)."""
    if not states:
        return 0.0
    newest = stamp_s(states[-1][1])
    return max(max(abs(v) for v in m.velocity) for _, m in states if stamp_s(m) > newest - window)


def await_moving(probe: Probe, states: list[tuple[float, Any]], procs: list, speed: float = 0.05) -> None:
    """Until the newest joint states, at most 0.1 s old, show |qd| > ``speed`` on some joint."""

    def now_moving() -> bool:
        return bool(states) and time.time() - stamp_s(states[-1][1]) < 0.1 and newest_speed(states) > speed

    if not probe.spin_until(now_moving, 10.0, alive=procs):
        age = time.time() - stamp_s(states[-1][1]) if states else float("nan")
        raise AssertionError(
            f"the arm should be moving: {len(states)} joint states, the newest {age:.3f} s old,"
            f" max |qd| {newest_speed(states):.4f} rad/s near it; "
            + "; ".join(f"{p.name}: {stderr_text(p)[-600:]}" for p in procs)
        )


def quiet_after(states: list[tuple[float, Any]], t0: float) -> float:
    """Stamp time from t0 until |qd| < 0.01 rad/s on every joint in every later state."""
    later = [(stamp_s(m), max(abs(v) for v in m.velocity)) for _, m in states if stamp_s(m) >= t0]
    assert later, "no joint state after the event"
    loud = [s for s, v in later if v >= 0.01]
    quiet = [s for s, _ in later if not loud or s > loud[-1]]
    assert quiet, f"still moving at the end: {later[-1]}"
    return quiet[0] - t0


def warnings_of(log: list[tuple[float, Any]], node: str, *texts: str) -> list[float]:
    """When (the node's own stamp, wall time) ``node`` warned with any of ``texts``."""
    return [
        m.stamp.sec + m.stamp.nanosec * 1e-9
        for _, m in log
        if m.name == node and m.level >= Log.WARN and any(x in m.msg for x in texts)
    ]


def await_command_readers(probe: Probe, procs: list, expected: int = 2, timeout: float = 60.0) -> None:
    """Until the controller's ~/status says its command publisher has matched ``expected`` readers
    (the probe's and the sim's), or more if the probe's graph shows more (a recorder's).

    The probe seeing the controller's publisher (``count_publishers``) says only that the probe's
    side of discovery is done; the controller's writer may not know the probe's reader yet, and
    a volatile writer sends that reader nothing until it does. Under load that took longer than
    the 0.5 s this used to wait: the first commands of a run were missing at the probe."""
    status = probe.subscribe(DiagnosticArray, "/controller/status")

    def matched() -> int:
        newest = (status_values(arr.status[0]) for _, arr in reversed(status))
        return next((int(v["command_subscribers"]) for v in newest if "command_subscribers" in v), 0)

    def readers() -> int:
        return max(expected, len(probe.node.get_subscriptions_info_by_topic(CMD)))

    assert probe.spin_until(lambda: matched() >= readers(), timeout, alive=procs), (
        f"the controller's command publisher matched {matched()} of {readers()} readers"
    )


def await_motion(
    probe: Probe,
    cmds: list,
    procs: list,
    seconds: float = 1.5,
    states: list | None = None,
    readers: int = 2,
) -> None:
    """~/start (refused, harmlessly, with auto_start) once the controller's command writer has
    matched ``readers`` readers (:func:`await_command_readers`: the probe, the sim, a recorder); with
    ``states``, also until the probe's own /joint_states subscription has matched the sim (its
    discovery is independent of the controller's, and slower on a loaded machine)."""
    go = trigger_client(probe, "start")
    await_command_readers(probe, procs, readers)
    call_trigger(probe, go)
    assert probe.spin_until(lambda: len(cmds) > 20 and np.any(cmds[-1][1].data), 90, alive=procs), (
        "the controller never moved the arm"
    )
    if states is not None:
        assert probe.spin_until(lambda: len(states) > 0, 30, alive=procs), "no /joint_states at the probe"
    probe.spin(seconds)
