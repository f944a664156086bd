"""~/hold, ~/resume and the holds a conflict causes (nodes/holds.py) over real DDS (issues 10, 11).

Real nodes as processes, measured from what crosses DDS (see test/armprobe.py).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from armprobe import (
    CMD,
    KC,
    ROSOUT,
    T,
    around_worst,
    await_command_readers,
    await_motion,
    call_trigger,
    command_steps,
    quiet_after,
    realtime_pair,
    reference_jump,
    trigger_client,
    warnings_of,
    worst_step_ratio,
)
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rcl_interfaces.msg import Log
from rosnodes import Probe, stamp_s, start, start_lockstep, stderr_text, stop_all
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from baxter_ctc.bag import read_bag
from baxter_ctc.launch import bag_run, metrics_from_bag


@pytest.mark.timeout(150)
def test_hold_and_resume_services(ros_env: dict[str, str], tmp_path: Path) -> None:
    """~/hold while moving: |qd| < 0.01 rad/s within 0.1 s; ~/resume: no command step above
    max_acceleration x T and no jump of the reference; ~/resume when not held is refused. The bag
    analysis follows the paused trajectory clock (~/trajectory_clock): no error from the hold."""
    bag_dir = tmp_path / "bag"
    rec = start("recorder", {"bag_dir": str(bag_dir), "topics": ["/joint_states", CMD]}, ros_env, tmp_path)
    sim, ctrl, probe = realtime_pair(ros_env, tmp_path)
    try:
        cmds = probe.subscribe(Float64MultiArray, CMD)
        states = probe.subscribe(JointState, "/joint_states")
        desired = probe.subscribe(PointStamped, "/controller/desired_position")
        hold, resume = trigger_client(probe, "hold"), trigger_client(probe, "resume")
        await_motion(probe, cmds, [sim, ctrl], states=states, readers=3)  # + the recorder
        not_held = call_trigger(probe, resume)
        assert not not_held.success and "not held" in not_held.message
        t_hold = time.time()
        res = call_trigger(probe, hold)
        t_held = time.time()
        assert res.success, res.message
        probe.spin(1.0)
        # steps are stamped with the state they used (the sim's wall time): none after the hold
        # (by stamp, not receipt: a loaded probe may receive earlier steps late)
        held_p = [stamp_s(m) for _, m in desired if stamp_s(m) > t_held + 0.01]
        t_resume = time.time()
        res = call_trigger(probe, resume)
        assert res.success, res.message
        probe.spin(1.5)
        assert ctrl.returncode is None and sim.returncode is None
    finally:
        probe.close()
        stop_all(ctrl, sim, rec)
    m = metrics_from_bag(bag_dir)
    print(
        f"\nbag: RMS error {m['rms_error'] * 1e3:.3f} mm, max {m['max_error'] * 1e3:.3f} mm over "
        f"{m['duration']:.2f} s of trajectory"
    )
    # the trajectory time the bag analysis follows excludes the ~1 s hold: at most the commanded
    # span (first to last moving command) less the hold; counting the hold would add ~1 s here
    # and tens of mm of error (4 s period, 45 mm amplitude). (Less is fine: a stale state on a
    # loaded machine pauses the trajectory clock too.)
    moving_cmds = [t for t, msg in cmds if np.any(msg.data)]
    bound = (moving_cmds[-1] - moving_cmds[0]) - (t_resume - t_held)
    print(f"bag trajectory time {m['duration']:.2f} s, commanded span less the hold {bound:.2f} s")
    assert m["duration"] <= bound + 0.15, "the bag analysis must not count the held time"
    assert m["rms_error"] < 3e-3
    quiet = quiet_after([(t, m) for t, m in states if stamp_s(m) < t_resume], t_hold)
    print(f"\n~/hold: |qd| < 0.01 rad/s {quiet * 1e3:.1f} ms after the call")
    assert quiet <= 0.1
    assert not held_p, "no steps while held"
    # commands carry no stamp: from the first zero after the call on, every one is zero
    since = [np.asarray(m.data) for t, m in cmds if t_hold < t < t_resume]
    first_zero = next((i for i, u in enumerate(since) if not np.any(u)), len(since))
    held = since[first_zero:]
    assert len(held) > 50 and not any(np.any(u) for u in held)
    resumed = [(t, d) for t, d in command_steps(cmds) if t > t_resume]
    assert len(resumed) > 50
    jump = reference_jump(desired, t_held + 0.01, t_resume)
    print(
        f"resume: largest step / (max_acceleration T) {worst_step_ratio(resumed):.3f}, "
        f"reference moved {jump * 1e3:.3f} mm over the hold"
    )
    assert worst_step_ratio(resumed) <= 1.0 + 1e-9, around_worst(cmds, resumed)
    assert jump < 2e-3


@pytest.mark.timeout(150)
def test_hold_in_lockstep_pauses_the_trajectory(ros_env: dict[str, str], tmp_path: Path) -> None:
    """Lockstep: while held every state gets a zero command (sim time runs on); after ~/resume the
    run still makes every one of its steps, so no trajectory time was lost to the hold."""
    sim, ctrl = start_lockstep(ros_env, tmp_path, T, {**KC, "duration": 3.0, "auto_start": False})
    probe = Probe(ros_env)
    try:
        cmds = probe.subscribe(Float64MultiArray, CMD)
        solves = probe.subscribe(Vector3Stamped, "/controller/solve")  # one per step
        go, hold, resume = (trigger_client(probe, name) for name in ("start", "hold", "resume"))
        await_command_readers(probe, [sim, ctrl])
        assert call_trigger(probe, go).success
        assert probe.spin_until(lambda: len(solves) > 20, 30, alive=[sim, ctrl])
        res = call_trigger(probe, hold)
        assert res.success, res.message
        probe.spin(0.3)
        n_held = len(solves)
        t_res = time.time()
        probe.spin(0.2)
        assert len(solves) == n_held, "no steps while held"
        assert call_trigger(probe, resume).success
        assert ctrl.popen.wait(90) == 0, stderr_text(ctrl)[-2000:]
        probe.spin(0.3)
    finally:
        probe.close()
        stop_all(ctrl, sim)
    held = [m for t, m in cmds if t_res - 0.2 < t < t_res]
    assert held and not any(np.any(m.data) for m in held), "held: zero commands, one per state"
    assert "trajectory finished: 301 steps" in stderr_text(ctrl)  # t = 0, 0.01, ..., 3.0 all stepped
    # (no step check here: at thousands of lockstep commands per second the probe drops some)
    print(f"\nlockstep hold: {len(held)} zero commands in 0.2 s of holding")


@pytest.mark.timeout(150)
def test_a_resume_under_delay_compensation_keeps_the_bag_on_the_controllers_clock(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """Lockstep, 20 ms of state and of command transport in the sim, the controller predicting
    them (delay_compensation auto: each step plans 40 ms past its state's stamp), ~/hold for 0.3 s
    and ~/resume. The resume's ~/trajectory_clock names the trajectory time at the state's stamp,
    so the bag's reference after it stays the controller's: its tracking error after the resume
    is that of the run before the hold. Measured: max 0.020 mm before, 0.015 mm after the resume's
    ramp; when the node published the step's own time (40 ms later), 3.41 mm after."""
    from baxter_ctc.config import load_experiment
    from baxter_ctc.launch.plan import plant_parameters

    delays = {"sim.command_delay": 0.02, "sim.state_delay": 0.02}
    plant = plant_parameters(load_experiment("scleronomic", [f"{k}={v}" for k, v in delays.items()]))
    bag_dir = tmp_path / "bag"
    rec = start("recorder", {"bag_dir": str(bag_dir), "topics": ["/joint_states", CMD]}, ros_env, tmp_path)
    sim = start("sim", {"mode": "lockstep", "control_period": T, **plant}, ros_env, tmp_path)
    params = {**KC, "duration": 3.0, "auto_start": False, "delay_compensation": "auto", **delays}
    ctrl = start("controller", {"trigger": "joint_state", "use_sim_time": True, **params}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        solves = probe.subscribe(Vector3Stamped, "/controller/solve")
        go, hold, resume = (trigger_client(probe, name) for name in ("start", "hold", "resume"))
        await_command_readers(probe, [sim, ctrl])  # the sim's and the recorder's
        assert call_trigger(probe, go).success
        assert probe.spin_until(lambda: len(solves) > 150, 30, alive=[sim, ctrl])
        assert call_trigger(probe, hold).success
        probe.spin(0.3)
        assert call_trigger(probe, resume).success
        assert ctrl.popen.wait(90) == 0, stderr_text(ctrl)[-2000:]
        probe.spin(0.5)
    finally:
        probe.close()
        stop_all(ctrl, sim, rec)
    run = bag_run(bag_dir)
    t, e = run.series.t, np.linalg.norm(run.derived["e"], axis=1)
    resumes = [m for _, m in read_bag(bag_dir).messages["/controller/trajectory_clock"]]
    assert len(resumes) >= 2, "the lead-in's t = 0 and the resume"
    tau_r = resumes[-1].time_ref.sec + resumes[-1].time_ref.nanosec * 1e-9
    before, after = e[(t > 0.3) & (t < tau_r - 0.05)], e[t > tau_r + 0.3]
    print(
        f"\nresume at tau {tau_r:.3f} s: max error {before.max() * 1e3:.3f} mm before the hold, "
        f"{after.max() * 1e3:.3f} mm after the ramp"
    )
    assert before.size > 50 and after.size > 50
    assert after.max() < 1.5 * before.max() + 1e-5


@pytest.mark.timeout(150)
@pytest.mark.parametrize("hold_on_conflict", [True, False])
def test_resume_waits_for_the_conflict_to_end(
    ros_env: dict[str, str], tmp_path: Path, hold_on_conflict: bool
) -> None:
    """A second /joint_states publisher (here the probe's): held, ~/resume refused while it exists
    and accepted once it is gone; with hold_on_conflict false only a warning, the run goes on."""
    sim = start("sim", {"mode": "realtime"}, ros_env, tmp_path)
    ctrl = start("controller", {**KC, "hold_on_conflict": hold_on_conflict}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        cmds = probe.subscribe(Float64MultiArray, CMD)
        log = probe.subscribe(Log, "/rosout", ROSOUT)
        resume = trigger_client(probe, "resume")
        await_motion(probe, cmds, [sim, ctrl], 0.5)
        extra = probe.publisher(JointState, "/joint_states")
        assert probe.spin_until(lambda: warnings_of(log, "controller", "publishers on /joint_states"), 5.0)
        t_warn = time.time()
        if not hold_on_conflict:
            # counted until there are 20 (a hold sends none at all): a fixed 0.5 s window fell short
            # on a loaded CI machine (13 moving commands received), where stale periods send zeros too
            def moving() -> int:
                return sum(bool(np.any(m.data)) for t, m in cmds if t > t_warn + 0.05)

            assert probe.spin_until(lambda: moving() > 20, 10.0, alive=[sim, ctrl]), (
                f"warn only: the run goes on ({moving()} moving commands in 10 s)",
                stderr_text(ctrl)[-3000:],
            )
            assert "holding (zero velocity)" not in stderr_text(ctrl)
            return
        probe.spin(0.5)
        during = [np.asarray(m.data) for t, m in cmds if t > t_warn + 0.05]
        assert during and not any(np.any(u) for u in during)
        refused = call_trigger(probe, resume)
        assert not refused.success and "cannot resume" in refused.message, refused.message
        probe.node.destroy_publisher(extra)
        assert probe.spin_until(lambda: any("resolved" in m.msg for _, m in log), 5.0)
        ok = call_trigger(probe, resume)
        assert ok.success, ok.message
        t_ok = time.time()
        probe.spin(0.5)
        assert sum(np.any(m.data) for t, m in cmds if t > t_ok) > 20, "resumed"
    finally:
        probe.close()
        stop_all(ctrl, sim)
