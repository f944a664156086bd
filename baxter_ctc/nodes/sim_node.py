"""sim_node (node ``sim``): the MuJoCo Baxter behind the ROS interface a real arm offers.

A thin adapter over :class:`baxter_ctc.sim.BaxterSim`, the same plant the batch runner steps. It
publishes sensor_msgs/JointState (stamped, positions, velocities, efforts) and rosgraph_msgs/Clock
on ``/clock``, and takes joint velocity commands in one of three formats (see
:mod:`baxter_ctc.nodes.common`). Each of its streams is written only while a reader is matched
(:func:`~baxter_ctc.nodes.common.heard`); in the launcher's realtime runs nothing reads ``/clock``.

Timing modes (parameter ``mode``):

* ``realtime``: a steady-clock timer at the physics rate steps the physics in wall time. When the
  timer lags, the missing steps are run in one batch (at most ``MAX_CATCH_UP_S`` of them; beyond
  that the sim skips ahead and warns). The state is published every ``1 / publish_rate`` s of sim
  time, at most once per timer tick (the newest state). Stamps and ``/clock`` are the wall time at
  start plus the sim time, so nodes on the wall clock (like the real robot's) can compare them
  with ``now()``.
* ``lockstep``: the sim publishes its state and waits; each command received advances it by
  ``control_period`` (whole physics steps) and publishes the new state. Runs are deterministic
  and as fast as the controller; stamps and ``/clock`` start at 0, so the other nodes use
  ``use_sim_time``. While it waits, it publishes the same state again when a new subscriber
  matches and every ``lockstep_republish_period`` s (wall), because the first state is lost if
  it goes out before discovery has finished. A repeated state has the same stamp: a controller
  ignores it unless its own command was evidently lost.

Safety, as on the real robot: a command older than ``command_timeout`` (sim time, the stamps'
clock: in realtime the time a lagging sim skips counts too, as it would on the robot) holds the arm
(zero velocity); commands are clamped to the velocity limits and guarded against the angle limits
by BaxterSim; a command with a NaN/inf, the wrong length, an unknown or missing joint name or a
non-velocity mode is rejected with a one-line error (throttled per kind of error) and the sim keeps its last safe
command (in lockstep it still advances, so the run does not stall). The command in force is
published on ``~/applied_command`` (JointState velocities) for tests and plots. A second
publisher on the command topic (two controllers fighting over the arm) is warned about once
each time one appears; the sim cannot tell which is right, so the controllers hold themselves.

Profiles: ``default`` publishes the seven right-arm joints on ``joint_states`` and takes
Float64MultiArray on ``velocity_controller/commands``; ``baxter`` speaks the real robot's
interface: ``robot/joint_states`` with the head, both arms, grippers and torso in a mixed order
(the others held still), and baxter_core_msgs/JointCommand on ``robot/limb/right/joint_command``.
Empty topic or format parameters take the profile's value. The names are relative, so a
namespace moves them; ``/clock`` stays global. Parameters:
:class:`~baxter_ctc.nodes.settings.SimNodeParams`; status on ``/diagnostics``
(:mod:`baxter_ctc.nodes.diagnostics`).

Run: ``ros2 run baxter_ctc sim_node --ros-args --params-file config/sim.yaml``
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from ..plant import Plant, PlantSettings, StateSample
from ..sim import BaxterSim, CommandError, SimSettings
from .common import (
    RELIABLE_QOS,
    STREAM_QOS,
    CommandCodec,
    ParameterError,
    Throttle,
    error_kind,
    guarded,
    heard,
    one_line,
    run_node,
)
from .diagnostics import ERROR, OK, WARN, Diagnostics
from .fastmsg import joint_state_template, message_template, split_stamp
from .parameters import declare_schema, reject_unknown
from .scheduling import apply_realtime_priority
from .settings import SimNodeParams

NODE_NAME = "sim"
MAX_CATCH_UP_S = 0.05  # realtime: longest lag made up in one timer tick
LOCKSTEP_POLL_S = 0.05  # lockstep: how often the republish conditions are checked
VIEWER_PERIOD_S = 1.0 / 30.0
PUBLISHER_CHECK_S = 0.2  # wall time between checks for a second command publisher


@dataclass(frozen=True)
class Profile:
    joint_states_topic: str
    command_topic: str
    command_format: str


PROFILES = {
    "default": Profile("joint_states", "velocity_controller/commands", "float64_multi_array"),
    "baxter": Profile("robot/joint_states", "robot/limb/right/joint_command", "baxter"),
}

#: The real /robot/joint_states carries the whole robot. The joints the sim does not move are
#: published at these fixed positions (the SDK's neutral pose for the left arm), in a mixed
#: order, so a controller that assumes the right arm comes first, or alone, fails here too.
BAXTER_HELD_JOINTS = {
    "head_nod": 0.0,
    "head_pan": 0.0,
    "torso_t0": 0.0,
    "left_s0": 0.0,
    "left_s1": -0.55,
    "left_e0": 0.0,
    "left_e1": 0.75,
    "left_w0": 0.0,
    "left_w1": 1.26,
    "left_w2": 0.0,
    "l_gripper_l_finger_joint": 0.0208,
    "l_gripper_r_finger_joint": -0.0208,
    "r_gripper_l_finger_joint": 0.0208,
    "r_gripper_r_finger_joint": -0.0208,
}
BAXTER_JOINT_ORDER = (
    "head_nod",
    "left_e1",
    "right_w1",
    "head_pan",
    "left_s0",
    "right_s0",
    "l_gripper_l_finger_joint",
    "right_e1",
    "left_w0",
    "left_s1",
    "right_w2",
    "left_e0",
    "right_s1",
    "left_w2",
    "r_gripper_l_finger_joint",
    "right_e0",
    "left_w1",
    "torso_t0",
    "right_w0",
    "l_gripper_r_finger_joint",
    "r_gripper_r_finger_joint",
)


class SimNode(Node):
    """Publishes the sim's state and applies the velocity commands it receives."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.done = False
        self.exit_code = 0
        self._read_parameters()
        self._make_plant()
        self._reset_counters()
        self._build_state_message()
        self._build_templates()
        self._create_entities()
        self._diagnostics = Diagnostics(self, "plant", self._diagnostic_report)
        apply_realtime_priority(self, self.realtime_priority)  # after the DDS threads exist
        self._publish_state()
        rate = (
            f"{1.0 / (self._publish_every * self.dt):g} Hz"
            if self.mode == "realtime"
            else f"one state per command, {self._lockstep_steps * self.dt:g} s each"
        )
        self.get_logger().info(
            f"{self.mode} sim ({self.profile} profile): state on {self._js_pub.topic_name} ({rate}), "
            f"{self.command_format} commands on {self._cmd_sub.topic_name}, timeout {self.command_timeout:g} s"
        )

    def _make_plant(self) -> None:
        """The MuJoCo arm and, around it, the batch runner's transport and sensors."""
        try:
            self.sim = BaxterSim(self._settings, self.initial_joint_angles, shapes=self.viewer)
        except ValueError as exc:  # initial angles outside the limits
            raise ParameterError("initial_joint_angles", one_line(exc)) from None
        except (OSError, RuntimeError) as exc:  # unreadable URDF
            raise ParameterError("urdf", one_line(exc)) from None
        self.names = list(self.sim.joint_names)
        try:  # the batch runner's transport and sensors (baxter_ctc.plant), on the sim clock
            self.plant = Plant(self.sim, self._plant_settings, float(self.sim.model.opt.timestep))
        except ValueError as exc:
            raise ParameterError(
                str(exc).split(":", 1)[0].removeprefix("sim.").split(" ")[0], one_line(exc)
            ) from None
        self._delivered: list[StateSample] = []
        self.codec = CommandCodec(self.command_format, self.names)
        self.dt = float(self.sim.model.opt.timestep)

    def _reset_counters(self) -> None:
        self._steps = 0  # physics steps since start: the sim clock
        self._cmd_step: int | None = None  # step at which the command in force arrived
        self._holding = True
        self.accepted = 0
        self.rejected = 0
        self.timeouts = 0
        self._throttle = Throttle(1.0)
        self.rejected_kinds: dict[str, int] = {}
        self.skipped_s = 0.0  # realtime: sim time skipped to catch up
        self._rejected_reported = 0
        self._timeout_steps = self.command_timeout / self.dt

    def _create_entities(self) -> None:
        """Publishers, the command subscription and the timers of the timing mode."""
        self._js_pub = self.create_publisher(JointState, self.joint_states_topic, STREAM_QOS)
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", RELIABLE_QOS)
        self._applied_pub = self.create_publisher(JointState, "~/applied_command", STREAM_QOS)
        hold = self.sim.hold
        self._cmd_sub = self.create_subscription(
            self.codec.msg_type,
            self.command_topic,
            guarded(self, self._on_command, hold),
            RELIABLE_QOS,
            raw=True,  # see CommandCodec.decode_bytes
        )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "realtime":
            self._epoch_ns = time.time_ns()
            self._wall0 = time.monotonic()
            self._publish_every = max(1, int(round(1.0 / (self.publish_rate * self.dt))))
            period = max(self.dt, 0.001)
            self._physics_timer = self.create_timer(
                period, guarded(self, self._on_physics_timer, hold), clock=steady
            )
        else:  # stamps from 0 on: the states measured before the start (plant history) included
            self._epoch_ns = int(round(self.plant.history * self.dt * 1e9))
            self._lockstep_steps = int(round(self.control_period / self.dt))
            self._last_publish_wall = 0.0
            self._subscribers_seen = -1
            self._poll_timer = self.create_timer(
                LOCKSTEP_POLL_S, guarded(self, self._on_lockstep_poll, hold), clock=steady
            )
        self._command_publishers = 1  # a second one means two controllers fight over the arm
        self._publisher_timer = self.create_timer(
            PUBLISHER_CHECK_S, guarded(self, self._check_command_publishers, hold), clock=steady
        )
        self._viewer = self._open_viewer() if self.viewer else None
        if self._viewer is not None:
            self._viewer_timer = self.create_timer(
                VIEWER_PERIOD_S, guarded(self, self._sync_viewer), clock=steady
            )

    # -- parameters ---------------------------------------------------------------------------
    def _read_parameters(self) -> None:
        """The node's schema (:class:`~baxter_ctc.nodes.settings.SimNodeParams`), validated once."""
        p = declare_schema(self, SimNodeParams)
        reject_unknown(self)
        self.params = p
        prof = PROFILES[p.profile]
        self.profile, self.mode = p.profile, p.mode
        self.command_format = p.command_format or prof.command_format
        self.joint_states_topic = p.joint_states_topic or prof.joint_states_topic
        self.command_topic = p.command_topic or prof.command_topic
        self.initial_joint_angles = list(p.initial_joint_angles)
        self.publish_rate, self.command_timeout = p.publish_rate, p.command_timeout
        self.viewer, self.republish_period = p.viewer, p.lockstep_republish_period
        self.realtime_priority, self.control_period = p.realtime_priority, p.control_period
        self._settings = SimSettings.of(p, urdf=p.urdf.strip() or None, velocity_limits=p.velocity_limits)
        plant_values = {k: getattr(p, k) for k in PlantSettings.__dataclass_fields__}
        if not PlantSettings(**plant_values).ideal and not plant_values["state_rate"]:
            plant_values["state_rate"] = (
                self.publish_rate if self.mode == "realtime" else 1.0 / self.control_period
            )
        self._plant_settings = PlantSettings(**plant_values)
        if self.get_parameter("use_sim_time").value:
            self.get_logger().warning("use_sim_time is ignored: the sim is the clock (it publishes /clock)")

    # -- messages -----------------------------------------------------------------------------
    def _build_state_message(self) -> None:
        """Fixed layout of the state message: which slot each sim joint fills."""
        if self.profile == "baxter":
            order = list(BAXTER_JOINT_ORDER)
            assert sorted(order) == sorted(list(BAXTER_HELD_JOINTS) + self.names)
        else:
            order = list(self.names)
        self._js_names = order
        self._slots = np.array([order.index(n) for n in self.names])
        self._held = np.array([BAXTER_HELD_JOINTS.get(n, 0.0) for n in order])

    def _build_templates(self) -> None:
        """The three messages of every state, serialized once; each state patches its numbers."""
        m = len(self._js_names)
        self._js_bytes = joint_state_template(self._js_names, ("position", "velocity", "effort"))
        self._applied_bytes = joint_state_template(self.names, ("velocity",))
        self._clock_bytes = message_template(_clock_message, 0, 2)
        self._js_values = np.concatenate([self._held, np.zeros(2 * m)])
        self._js_slots = np.concatenate([self._slots, self._slots + m, self._slots + 2 * m])
        self._no_doubles = np.zeros(0)

    def stamp_ns(self) -> int:
        return self._epoch_ns + int(round(self._steps * self.dt * 1e9))

    def _publish_state(self, sample: StateSample | None = None) -> None:
        """The present state, or (imperfect plant) the newest joint state delivered, stamped
        with the time it was measured; /clock always says the present."""
        if sample is None and not self.plant.ideal:
            sample = self.plant.latest()
            self._delivered.clear()
        now = split_stamp(self.stamp_ns())
        if sample is None:
            self._js_values[self._js_slots] = self.sim.measurement()
            measured = now
        else:
            self._js_values[self._js_slots] = np.concatenate([sample.q, sample.qd, sample.effort])
            measured = split_stamp(self._epoch_ns + int(round(sample.step * self.dt * 1e9)))
        if heard(self._js_pub):
            self._js_pub.publish(self._js_bytes.fill(self._js_values, measured))
        if heard(self._clock_pub):
            self._clock_pub.publish(self._clock_bytes.fill(self._no_doubles, now))
        if heard(self._applied_pub):
            self._applied_pub.publish(self._applied_bytes.fill(self.sim.command, now))

    # -- commands -----------------------------------------------------------------------------
    def _on_command(self, raw: bytes) -> None:
        try:
            u = self.codec.decode_bytes(raw)
            self.plant.send(u)  # validates again; clamps to the speed limits when it arrives
        except CommandError as exc:
            self.rejected += 1
            kind = error_kind(str(exc))
            self.rejected_kinds[kind] = self.rejected_kinds.get(kind, 0) + 1
            suppressed = self._throttle(f"reject: {kind}")  # per kind: another error still shows
            if suppressed is not None:
                more = f" ({suppressed} more since the last report)" if suppressed else ""
                self.get_logger().error(
                    f"rejected command on {self.command_topic}: {one_line(exc)}; keeping the last "
                    f"safe command{more}"
                )
        else:
            self.accepted += 1
            self._cmd_step = self._steps
            self._holding = False
        if self.mode == "lockstep":
            self._advance(self._lockstep_steps)
            self._publish_state()
            self._last_publish_wall = time.monotonic()

    def _advance(self, n: int) -> None:
        """n physics steps; a command that times out on the way is replaced by hold."""
        for _ in range(n):
            if (
                not self._holding
                and self._cmd_step is not None
                and self._steps - self._cmd_step > self._timeout_steps + 1e-9
            ):
                self.plant.hold()
                self._holding = True
                self.timeouts += 1
                if self._throttle("timeout") is not None:
                    self.get_logger().warning(f"no command for {self.command_timeout:g} s: holding the arm")
            self._delivered += self.plant.advance(1)
            self._steps += 1

    def _check_command_publishers(self) -> None:
        """Warn once each time the command topic gains a publisher beyond the first."""
        n = self.count_publishers(self.command_topic)
        if n > max(1, self._command_publishers):
            self.get_logger().warning(
                f"{n} publishers on {self._cmd_sub.topic_name}: commands from more "
                "than one controller interleave"
            )
        self._command_publishers = max(1, n)

    # -- timing -------------------------------------------------------------------------------
    def _on_physics_timer(self) -> None:
        target = int((time.monotonic() - self._wall0) / self.dt)
        n = target - self._steps
        if n <= 0:
            return
        max_n = max(1, int(MAX_CATCH_UP_S / self.dt))
        if n > max_n:
            skipped = n - max_n
            self._wall0 += skipped * self.dt
            self._epoch_ns += int(round(skipped * self.dt * 1e9))
            self.skipped_s += skipped * self.dt
            if self._cmd_step is not None:  # the skipped time ages the command (the timeout is
                self._cmd_step -= skipped  # the world's), else a starved sim held late
            if self._throttle("lag") is not None:
                self.get_logger().warning(
                    f"sim lags the wall clock by {skipped * self.dt * 1e3:.0f} ms; skipping ahead"
                )
            n = max_n
        before = self._steps // self._publish_every
        self._advance(n)
        if not self.plant.ideal:  # each joint state as it is delivered, late by its transport
            for sample in self._delivered:
                self._publish_state(sample)
            self._delivered.clear()
        elif self._steps // self._publish_every > before:
            self._publish_state()

    def _on_lockstep_poll(self) -> None:
        """Between commands the lockstep sim waits: re-send its state for late subscribers."""
        subs = self._js_pub.get_subscription_count()
        now = time.monotonic()
        if subs > self._subscribers_seen or now - self._last_publish_wall >= self.republish_period:
            self._subscribers_seen = max(subs, self._subscribers_seen)
            self._publish_state()
            self._last_publish_wall = now

    def _diagnostic_report(self) -> tuple[int, str, dict[str, Any]]:
        """/diagnostics: commands accepted and rejected (by kind), timeouts, lag behind the wall."""
        lag = time.monotonic() - self._wall0 - self._steps * self.dt if self.mode == "realtime" else 0.0
        rejected_now = self.rejected > self._rejected_reported
        self._rejected_reported = self.rejected
        if self._holding:
            level = WARN if self.timeouts else OK
            message = "holding: no command for command_timeout" if self.timeouts else "waiting for commands"
        else:
            level, message = OK, "following commands"
        if rejected_now:
            level, message = ERROR, "rejecting commands (last safe command kept)"
        values = {
            "mode": self.mode,
            "profile": self.profile,
            "sim_time": f"{self._steps * self.dt:.3f}",
            "accepted": self.accepted,
            "rejected": self.rejected,
            "timeouts": self.timeouts,
            "lag_ms": f"{max(lag, 0.0) * 1e3:.1f}",
            "skipped_ms": f"{self.skipped_s * 1e3:.1f}",
            "joint_states_topic": self._js_pub.topic_name,
            "command_topic": self._cmd_sub.topic_name,
        }
        values.update({f"rejected: {k}": n for k, n in sorted(self.rejected_kinds.items())})
        return level, message, values

    # -- viewer and shutdown ------------------------------------------------------------------
    def _open_viewer(self) -> Any:
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            self.get_logger().warning("viewer: no display (DISPLAY is not set); running headless")
            return None
        try:
            import mujoco.viewer

            return mujoco.viewer.launch_passive(self.sim.model, self.sim.data)
        except Exception as exc:  # noqa: BLE001 - a viewer problem must not stop the sim
            self.get_logger().warning(f"viewer: cannot open ({one_line(exc)}); running headless")
            return None

    def _sync_viewer(self) -> None:
        if self._viewer is not None:
            if self._viewer.is_running():
                self._viewer.sync()
            else:
                self._viewer = None

    def close(self, reason: str) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        self.get_logger().info(
            f"stopping ({reason}) at t = {self._steps * self.dt:.3f} s: {self.accepted} commands "
            f"applied, {self.rejected} rejected, {self.timeouts} command timeouts"
        )


def _clock_message(_d: list[float], u: list[int]) -> ClockMsg:
    msg = ClockMsg()
    msg.clock.sec, msg.clock.nanosec = u
    return msg


def main(args: list[str] | None = None) -> int:
    """Entry point (``sim_node``): 0 after a clean stop, 2 for bad parameters."""
    return run_node(NODE_NAME, SimNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
