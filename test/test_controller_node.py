"""controller_node over real DDS: parameter validation, live tuning, faults, the real-robot profile.

Node processes start as `ros2 run` would (``--ros-args --params-file``) in a fresh DDS domain per
test; a probe node in the test process plays the missing parts.
"""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from armprobe import log_time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosnodes import Probe, stamp_s, start, start_lockstep, stderr_text, stop_all
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from baxter_ctc.bag import read_bag
from baxter_ctc.launch import RosGraph, metrics_from_bag
from baxter_ctc.model import RIGHT_ARM_JOINTS, share_dir

Q0 = [0.5235987756, -0.5235987756, 1.0471975512, 0.7853981634, -1.0471975512, 0.7853981634, 0.0]
# A whole-robot joint state in the real robot's style: other joints first, the arm mixed in.
ROBOT_NAMES = [
    "head_pan",
    "left_s0",
    "right_e1",
    "left_s1",
    "right_s0",
    "l_gripper_l_finger_joint",
    "right_w2",
    "right_s1",
    "left_e0",
    "right_w0",
    "right_e0",
    "left_w1",
    "right_w1",
]


def _robot_state(q: list, stamp_ns: int) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    where = dict(zip(RIGHT_ARM_JOINTS, q))
    msg.name = ROBOT_NAMES
    msg.position = [float(where.get(n, 0.3)) for n in ROBOT_NAMES]
    msg.velocity = [0.0] * len(ROBOT_NAMES)
    msg.effort = [0.0] * len(ROBOT_NAMES)
    return msg


@pytest.mark.timeout(120)
def test_invalid_parameters_exit_non_zero_naming_them(ros_env: dict[str, str], tmp_path: Path) -> None:
    """Each bad value stops the node at start-up with one line naming the parameter."""
    cases = {
        "methods.kc.K_p": ({"method": "kc", "methods.kc.K_p": [1.0, 2.0]}, None),
        "constraints.elbow_point.link": ({"constraints.elbow_point.link": 9}, None),
        "method": ({"method": "pid"}, None),
        "methods.sqp.alpha": ({"methods.sqp.alpha": 1.5}, None),
        "methods.kc.Kp": ({"methods.kc.Kp": 1.0}, None),  # a typo
        "trajectory": ({"trajectory": "{type: spiral_of_doom}"}, None),
        "rate": ({"rate": 20000.0}, None),
        # at 500 Hz the rate profile replaces the soft start: a ramp given here would be ignored
        "manipulability.ramp_time": ({"method": "kc", "rate": 500.0, "manipulability.ramp_time": 0.3}, None),
        "realtime_priority": ({"realtime_priority": -3}, None),
        "joint_names": ({"joint_names": ["right_s0", "right_s1"]}, None),
        "command_format": (
            {"command_format": "baxter"},
            "command_format baxter needs baxter_core_msgs (not installed)",
        ),
    }
    procs = {
        name: start("controller", params, ros_env, tmp_path / name.replace(".", "_"))
        for name, (params, _) in cases.items()
    }
    for name, proc in procs.items():
        rc = proc.popen.wait(90)
        lines = [ln for ln in stderr_text(proc).splitlines() if ln.strip()]
        expected = cases[name][1] or f"invalid parameter '{name}'"
        assert rc == 2, (name, rc, lines)
        assert len(lines) == 1 and expected in lines[0], (name, lines)


def _set(probe: Probe, name: str, value: float):
    req = SetParameters.Request()
    req.parameters = [
        ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))
    ]
    return probe.call(SetParameters, "/controller/set_parameters", req).results[0]


@pytest.mark.timeout(90)
def test_live_parameters_are_validated(ros_env: dict[str, str], tmp_path: Path) -> None:
    """Gains change while it runs; an invalid gain or a start-up-only key is refused with the reason."""
    ctrl = start("controller", {"method": "kc", "auto_start": False}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        bad = _set(probe, "methods.kc.k_b", -1.0)
        assert not bad.successful and "methods.kc.k_b" in bad.reason, bad.reason
        ro = _set(probe, "methods.kc.T", 0.02)
        assert not ro.successful and "methods.kc.T" in ro.reason, ro.reason
        sqp = _set(probe, "methods.sqp.alpha", 2.0)  # ROS's own range check
        assert not sqp.successful, sqp.reason
        ok = _set(probe, "methods.kc.k_b", 5.0)
        assert ok.successful, ok.reason
        got = probe.call(
            GetParameters,
            "/controller/get_parameters",
            GetParameters.Request(names=["methods.kc.k_b", "methods.kc.T"]),
        )
        assert got.values[0].double_value == 5.0 and got.values[1].double_value == 0.05
        assert ctrl.returncode is None
    finally:
        probe.close()
        stop_all(ctrl)
    assert "live update: methods.kc.k_b = 5.0" in stderr_text(ctrl)


@pytest.mark.timeout(90)
def test_live_gains_the_rate_profile_sets_are_refused(ros_env: dict[str, str], tmp_path: Path) -> None:
    """At 500 Hz (tuning auto = rate) K_p is the profile's: a live K_p would not act, so it is refused
    naming the key and the profile; the manipulability gain stays live."""
    ctrl = start("controller", {"method": "kc", "rate": 500.0, "auto_start": False}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        req = SetParameters.Request()
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[5.0, 5.0, 5.0])
        req.parameters = [ParameterMsg(name="methods.kc.K_p", value=value)]
        owned = probe.call(SetParameters, "/controller/set_parameters", req).results[0]
        assert not owned.successful and "methods.kc.K_p" in owned.reason, owned.reason
        assert "tuning.profile auto" in owned.reason, owned.reason
        assert _set(probe, "methods.kc.k_b", 5.0).successful
        assert ctrl.returncode is None
    finally:
        probe.close()
        stop_all(ctrl)


@pytest.mark.timeout(90)
def test_stale_joint_states_give_zero_velocity(ros_env: dict[str, str], tmp_path: Path) -> None:
    """It picks its joints out of a whole-robot JointState; old states mean zero velocity and a
    warning; fresh states resume the trajectory.

    The limit is 10 periods (0.2 s) against states 1 s old. With 3 periods (60 ms) the CI run of
    d4e4cc6 saw a zero in the fresh phase: a pause of this probe or of the controller longer than
    the limit, which rightly stops the arm (test_node_safety's whole-machine stall test), but
    is not what this test is about."""
    ctrl = start(
        "controller",
        {"method": "kc", "rate": 50.0, "stale_timeout_periods": 10.0, "duration": 30.0},
        ros_env,
        tmp_path,
    )
    probe = Probe(ros_env)
    try:
        cmds = probe.subscribe(Float64MultiArray, "/velocity_controller/commands")
        status = probe.subscribe(DiagnosticArray, "/controller/status")
        pub = probe.publisher(JointState, "/joint_states")

        def publish_for(seconds: float, age: float) -> float:
            t_start = time.time()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                pub.publish(_robot_state(Q0, time.time_ns() - int(age * 1e9)))
                probe.spin(0.01)
            return t_start

        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, 30, alive=[ctrl])
        t_fresh = publish_for(1.5, 0.0)
        t_stale = publish_for(1.0, 1.0)
        t_again = publish_for(1.0, 0.0)
        t_end = time.time()

        def window(a, b):
            return [np.asarray(m.data) for t, m in cmds if a < t < b]

        fresh = window(t_fresh + 0.5, t_stale)
        stale = window(t_stale + 0.1, t_again)
        again = window(t_again + 0.2, t_end)
        assert fresh and all(np.all(np.isfinite(u)) and np.any(u != 0.0) for u in fresh)
        assert len(stale) > 20 and all(not np.any(u) for u in stale), "stale state must give zeros"
        assert again and all(np.any(u != 0.0) for u in again), "fresh states must resume"
        assert any(
            s.status[0].level == DiagnosticStatus.WARN and "stale" in s.status[0].message for _, s in status
        )
    finally:
        probe.close()
        stop_all(ctrl)
    assert "sending zero velocity" in stderr_text(ctrl)


def dds_stall_s(sim_log: str, t_kill: float) -> float:
    """The wall time the realtime sim says it skipped ("sim lags the wall clock by N ms") in
    warnings logged within 1.5 s after t_kill: what a publish blocked in DDS cost it."""
    lags = [ln for ln in sim_log.splitlines() if "sim lags the wall clock by" in ln]
    return sum(
        int(ln.split("clock by ")[1].split(" ms")[0]) * 1e-3
        for ln in lags
        if t_kill < log_time(ln) < t_kill + 1.5
    )


@pytest.mark.timeout(90)
def test_sim_holds_within_command_timeout_when_the_controller_dies(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """SIGKILL the controller mid-motion: the sim holds command_timeout later (sim time).

    With Fast DDS's shared-memory transport, a writer whose reader process was killed can block
    for its port health check, healthy_check_timeout_ms = 1 s (README, sim_node). That stall is
    DDS's, not the sim's timeout, which this test is about. It cannot be avoided here: under
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, rmw_fastrtps keeps shared memory whatever
    FASTDDS_BUILTIN_TRANSPORTS or an XML profile says (its segments stay mapped; measured
    2026-12-24; this test used to set UDPv4, and 2d72cc1's fresh clone saw the sim stall 0.952 s
    at the kill). So the time the sim reports it lost ("skipping ahead") right after the kill is
    allowed on top, and the hold must still come within the timeout after the stall.
    """
    sim = start("sim", {"mode": "realtime", "command_timeout": 0.2}, ros_env, tmp_path)
    ctrl = start("controller", {"method": "kc", "rate": 100.0, "duration": 60.0}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        # 60 s deep (two 500 Hz topics), and the waits below look at the newest message only: a
        # probe that fell behind by more than a depth-100 queue (0.2 s here) once lost the sim's
        # first zero commands and saw the hold 0.58 s after the kill, where the sim's log said 0.19
        deep = QoSProfile(depth=30000, reliability=ReliabilityPolicy.RELIABLE)
        applied = probe.subscribe(JointState, "/sim/applied_command", deep)
        states = probe.subscribe(JointState, "/joint_states", deep)
        assert probe.spin_until(
            lambda: len(applied) > 50 and any(applied[-1][1].velocity), 60, alive=[sim, ctrl]
        ), "the controller never moved the arm"
        probe.spin(1.0)
        assert any(applied[-1][1].velocity), "the arm should be moving before the kill"
        ctrl.popen.send_signal(signal.SIGKILL)
        t_kill = time.time()
        ctrl.popen.wait(10)
        # by stamps: a loaded probe may take a while to receive what the sim sent in time
        assert probe.spin_until(lambda: stamp_s(states[-1][1]) > t_kill + 0.8, 20, alive=[sim]), (
            f"no joint state 0.8 s past the kill: {stderr_text(sim)[-600:]}"
        )
        probe.spin(0.2)  # the applied commands published with those states
        zero = [stamp_s(m) for _, m in applied if stamp_s(m) > t_kill - 0.05 and not any(m.velocity)]
        last = [(round(stamp_s(m) - t_kill, 4), any(m.velocity)) for _, m in applied][-5:]
        assert zero, (
            f"the sim never held; last applied (stamp - kill, moving): {last}; {stderr_text(sim)[-600:]}"
        )
        stall = dds_stall_s(stderr_text(sim), t_kill)
        assert zero[0] - t_kill <= 0.2 + 0.03 + stall, (
            f"held {zero[0] - t_kill:.3f} s after the kill (the sim lost {stall:.3f} s in DDS)"
        )
        print(f"\nsim held {zero[0] - t_kill:.3f} s after the controller was killed (stalled {stall:.3f} s)")
        still = [m for _, m in states if stamp_s(m) > zero[0] + 0.1]
        assert still and max(abs(v) for m in still for v in m.velocity) < 1e-3
        assert sim.returncode is None
    finally:
        probe.close()
        codes = stop_all(sim, ctrl)
    assert codes["sim"] == 0, stderr_text(sim)


@pytest.mark.timeout(600)
def test_real_baxter_yaml_drives_the_sim_in_the_baxter_profile(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """config/real_baxter.yaml as shipped, against the sim speaking the real robot's interface
    (whole-robot /robot/joint_states, baxter_core_msgs/JointCommand): 10 s, RMS <= 1 mm."""
    from interfaces import build_baxter_core_msgs

    env = {**ros_env, **build_baxter_core_msgs(ros_env)}
    bag_dir = tmp_path / "bag"
    rec = start(
        "recorder",
        {"bag_dir": str(bag_dir), "topics": ["/robot/joint_states", "/robot/limb/right/joint_command"]},
        env,
        tmp_path,
    )
    sim = start("sim", {"mode": "realtime", "profile": "baxter"}, env, tmp_path)
    ctrl = start(
        "controller",
        {},
        env,
        tmp_path,
        extra_args=["-p", "duration:=10.0"],
        params_file=share_dir() / "config" / "real_baxter.yaml",
    )
    graph = RosGraph(env)
    try:
        deadline = time.monotonic() + 60
        while graph.missing("/robot/joint_states", "/robot/limb/right/joint_command"):
            for p in (rec, sim, ctrl):
                assert p.returncode is None, f"{p.name} exited: {stderr_text(p)[-2000:]}"
            assert time.monotonic() < deadline, graph.missing(
                "/robot/joint_states", "/robot/limb/right/joint_command"
            )
            graph.spin(0.1)
        # the sim and the recorder, as the controller's writer sees them (the graph is only ours)
        assert graph.await_controller_matched(2, deadline, lambda: None, outputs=False) is None
        ok, message = graph.call_start()
        assert ok, message
        assert ctrl.popen.wait(60) == 0, stderr_text(ctrl)[-3000:]
    finally:
        graph.close()
        codes = stop_all(rec, sim, ctrl)
    assert codes["recorder"] == 0 and codes["sim"] == 0, (codes, stderr_text(rec), stderr_text(sim))
    contents = read_bag(bag_dir)
    commands = contents.messages["/robot/limb/right/joint_command"]
    assert contents.topics["/robot/limb/right/joint_command"].type == "baxter_core_msgs/msg/JointCommand"
    assert all(m.mode == 2 and list(m.names) == list(RIGHT_ARM_JOINTS) for _, m in commands)
    assert all(np.all(np.isfinite(m.command)) for _, m in commands)
    names = list(contents.messages["/robot/joint_states"][0][1].name)
    assert len(names) > 7 and "head_pan" in names and names[:7] != list(RIGHT_ARM_JOINTS)
    m = metrics_from_bag(bag_dir)
    assert m["method"] == "kc" and abs(m["T"] - 0.01) < 1e-12
    assert m["duration"] >= 9.9
    assert m["rms_error"] <= 1e-3, m["rms_error"]
    for axis in "xyz":
        assert m[axis]["rms"] <= 1e-3
    assert m["joint_limit_violations"] == 0 and m["nan_free"]
    rate = m["bag"]["command_rate_hz"]
    assert 95.0 <= rate <= 105.0, rate
    assert math.isfinite(m["W_b"])
    lat = m["bag"]["state_publish_to_command_receipt_ms"]
    print(
        f"\nreal_baxter.yaml vs baxter-profile sim: commands {rate:.2f} Hz, RMS "
        f"{m['rms_error'] * 1e3:.4f} mm, latency median {lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms"
    )


@pytest.mark.timeout(90)
def test_start_service_and_restart_in_lockstep(ros_env: dict[str, str], tmp_path: Path) -> None:
    """auto_start off: nothing moves until ~/start; with exit_on_finish off a second ~/start runs
    the trajectory again from where the arm is. One command per sim state, none after the end."""
    from std_srvs.srv import Trigger

    sim, ctrl = start_lockstep(
        ros_env,
        tmp_path,
        0.05,
        {"method": "kc", "duration": 0.5, "auto_start": False, "exit_on_finish": False},
    )
    probe = Probe(ros_env)
    try:
        cmds = probe.subscribe(Float64MultiArray, "/velocity_controller/commands")
        states = probe.subscribe(JointState, "/joint_states")
        status = probe.subscribe(DiagnosticArray, "/controller/status")
        assert probe.spin_until(lambda: status and states, 60, alive=[sim, ctrl])
        probe.spin(1.0)
        assert not cmds, "no command before ~/start"
        for run in (1, 2):
            res = probe.call(Trigger, "/controller/start", Trigger.Request())
            assert res.success, res.message
            assert probe.spin_until(lambda: len(cmds) >= 11 * run, 30, alive=[sim, ctrl])
            assert probe.spin_until(lambda: status[-1][1].status[0].message == "finished", 10)
            probe.spin(0.3)
            assert len(cmds) == 11 * run, len(cmds)  # t = 0, 0.05, ..., 0.5
            assert not np.any(cmds[-1][1].data), "the last command of a run is zero"
        assert ctrl.returncode is None
        assert stamp_s(states[-1][1]) == pytest.approx(22 * 0.05, abs=1e-6)
    finally:
        probe.close()
        codes = stop_all(ctrl, sim)
    assert codes == {"controller": 0, "sim": 0}, (stderr_text(ctrl), stderr_text(sim))


@pytest.mark.timeout(90)
def test_diagnostics_rate_thins_the_diagnostics_but_not_the_step_records(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """At 500 Hz with diagnostics_rate 100 Hz the position/error/manipulability/constraint topics
    carry every 5th step and the last, while ~/command and ~/solve carry every step."""
    from geometry_msgs.msg import PointStamped, Vector3Stamped

    sim, ctrl = start_lockstep(
        ros_env,
        tmp_path,
        0.002,
        {
            "method": "kc",
            "duration": 0.2,
            "rate": 500.0,
            "diagnostics_rate": 100.0,
            "auto_start": False,
            "exit_on_finish": False,
        },
    )
    from std_srvs.srv import Trigger

    probe = Probe(ros_env)
    try:
        echo = probe.subscribe(JointState, "/controller/command")
        solve = probe.subscribe(Vector3Stamped, "/controller/solve")
        desired = probe.subscribe(PointStamped, "/controller/desired_position")
        constraint = probe.subscribe(Vector3Stamped, "/controller/constraint/elbow_point")
        status = probe.subscribe(DiagnosticArray, "/controller/status")
        assert probe.spin_until(lambda: status, 60, alive=[sim, ctrl])
        probe.spin(1.0)
        res = probe.call(Trigger, "/controller/start", Trigger.Request())
        assert res.success, res.message
        assert probe.spin_until(lambda: status[-1][1].status[0].message == "finished", 30, alive=[sim, ctrl])
        probe.spin(0.5)
    finally:
        probe.close()
        codes = stop_all(ctrl, sim)
    assert codes == {"controller": 0, "sim": 0}, (stderr_text(ctrl), stderr_text(sim))
    steps = [stamp_s(m) for _, m in echo]
    assert len(steps) == 101 and len(solve) == 101  # t = 0, 0.002, ..., 0.2
    kept = [stamp_s(m) for _, m in desired]
    assert kept == pytest.approx(steps[::5], abs=1e-9) and len(kept) == 21
    assert len(constraint) == len(kept)
