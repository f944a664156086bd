"""controller_node (node ``controller``): runs one tracking method against joint states over ROS.

A thin adapter over :class:`baxter_ctc.controller.Controller`, the same object the batch runner
steps, so a ROS run and a batch run compute the same commands from the same joint angles.

Parameters are the experiment schema mapped onto ROS parameters (:func:`baxter_ctc.config_flat.flatten`):
``experiment_file`` names the file (path or packaged name) that gives every default, and each
setting can be overridden by its dotted name (``method``, ``methods.kc.K_p``, ``trajectory`` as a
YAML string, ``constraint_names`` plus ``constraints.<name>.<key>``, ...). Everything is validated
once at start-up by the experiment schema; a bad value or an unknown key stops the node with one
line naming the parameter (exit code 2). Keys marked live in the schema (gains, weights) can be
changed while it runs; the change is validated the same way and rejected with the reason. The
node's own parameters (rate, duration, joint_names, topics, command_format, trigger, auto_start,
stale_timeout_periods, joint_states_qos (``reliable`` | ``sensor_data``),
hold_on_conflict, ...) are :class:`~baxter_ctc.nodes.settings.ControllerNodeParams`; the
declaration is :mod:`baxter_ctc.nodes.parameters`.

Triggers (when the method runs):

* ``timer`` (real time, the real robot): a timer at the fixed rate on the ROS clock (so
  ``use_sim_time`` works) steps the method with the newest joint state. The trajectory time is
  the state's stamp minus the first state's, i.e. the time the angles were measured, less the
  time spent held. Zero velocity and one warning per episode when the state was received more
  than ``stale_timeout_periods`` periods ago on this node's steady clock (checked every
  ``WATCHDOG_S`` as well as every period), when its stamp is that old, or when the stamps go back
  or leap ahead of the receipt times; stamps ahead of this clock (skew) are logged once.
* ``joint_state`` (lockstep sim): the sim advances only when it receives a command, so a timer
  on its clock would wait for a clock that waits for it. Instead every new joint state (a newer
  stamp) gets exactly one command: the method is stepped when the stamp has reached the next
  control instant, and the command in force is repeated for states in between (zero-order hold,
  exactly as in the batch). A repeated stamp is the sim re-sending the state it waits on; the
  controller answers it again only if its own command is evidently lost (no newer state within
  ``LOCKSTEP_RESEND_S`` of wall time). No stale check: the state is what drives the step.

Start: the trajectory is anchored at FK of the mean of the joint states received over the last
``anchor_rest_time`` before it starts, the arm resting (one noisy state would offset the whole run;
a lockstep sim waits on one state, so there it is that state).

Diagnostics (all stamped with the joint state the step used; plot-friendly standard types):

=========================================  ===================================  ==================
topic                                      type                                 content
=========================================  ===================================  ==================
``~/desired_position``                     geometry_msgs/PointStamped           p_d (m, frame base)
``~/actual_position``                      geometry_msgs/PointStamped           p_e (m)
``~/tracking_error``                       geometry_msgs/Vector3Stamped         p_d - p_e (m)
``~/constraint/<name>`` (row k>0:          geometry_msgs/Vector3Stamped         x: A u (commanded
``<name>_<k>``)                                                                 constraint velocity),
                                                                                y: v_d, z: drift
``~/manipulability``                       geometry_msgs/Vector3Stamped         x: w_b, y: w_r
``~/solve``                                geometry_msgs/Vector3Stamped         x: solve time (s),
                                                                                y: iterations,
                                                                                z: 1 if fallback,
                                                                                -1 if degraded
``~/command``                              sensor_msgs/JointState               the command (velocity)
``~/status``, ``/diagnostics``             diagnostic_msgs/DiagnosticArray      state, counters
``~/config``                               std_msgs/String (latched)            resolved settings (YAML)
=========================================  ===================================  ==================

Faults: a failed solve is replaced by the method's fallback and counted; a non-finite command
(which the methods never return) is replaced by zeros and logged; at the end of the trajectory
the controller sends zero velocity (``timer``: ``HOLD_COMMANDS`` times, one per period;
``joint_state``: the final command, after which the lockstep sim stands still) and, with
``exit_on_finish``, exits 0.

Holds and resume (:mod:`baxter_ctc.nodes.holds`): ``~/hold`` (std_srvs/Trigger) sends zero
velocity at once and stays; ``~/resume`` continues; ``~/stop`` sends zero and ends the run like
the end of the trajectory. A second publisher on ``command_topic``, a second one on the state
topic, or state stamps that go back 3 times within 1 s give one warning and, with
``hold_on_conflict`` (default), a hold until ``~/resume`` (refused while the conflict lasts).
SIGINT and SIGTERM send zero velocity before the node exits. Every hold and fault pauses the
trajectory clock of the core (the resume re-anchors it to the arm, and is published on
``~/trajectory_clock``, sensor_msgs/TimeReference), and every command passes its rate limiter
(``robot.max_acceleration``): a resume continues where the arm is, ramped up from rest.

The node is split along its jobs: this module is the run loop (inputs, triggers, stepping);
:mod:`~baxter_ctc.nodes.controller_params` declares, validates and live-updates the parameters;
:mod:`~baxter_ctc.nodes.controller_outputs` creates the publishers and fills the messages;
:mod:`~baxter_ctc.nodes.holds` answers the services and the conflict checks.

Run: ``ros2 run baxter_ctc controller_node --ros-args --params-file config/controller.yaml``
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.time import Time
from sensor_msgs.msg import JointState, TimeReference
from std_srvs.srv import Trigger

from ..controller import Controller, ControlOutput
from ..schema import ConfigError, FieldInfo
from .common import RELIABLE_QOS, CommandCodec, ParameterError, Throttle, guarded, one_line, run_node
from .controller_outputs import OutputsMixin
from .controller_params import ExperimentParamsMixin
from .fastmsg import JointStatePositions, split_stamp
from .holds import HOLD_COMMANDS, HoldsMixin
from .parameters import reject_unknown
from .safety import StateWatch
from .scheduling import apply_realtime_priority
from .settings import MAX_STALE_S

NODE_NAME = "controller"
# joint_state trigger: re-send a command the sim evidently missed. A resend that crosses the
# original in flight advances the lockstep sim twice, so this is long (5 s): on a loaded machine
# a 0.5 s wait was seen to happen (58 extra periods in one CI-like run), a lost command is not.
LOCKSTEP_RESEND_S = 5.0
STATUS_PERIOD_S = 0.5  # wall time between status messages
EXIT_LINGER_S = 0.2  # wall time the last messages get to leave before exit
SNAP_S = 1e-6  # lockstep stamps within this of a control instant are on it
GRAPH_CHECK_S = 0.1  # wall time between checks for a second publisher
# Timer trigger with T above this: a steady watchdog this often also checks for silence, so a
# dead stream stops the arm within the stale limit plus this, not plus a whole period.
WATCHDOG_S = 0.005
JOINT_STATES_QOS = {"reliable": RELIABLE_QOS, "sensor_data": qos_profile_sensor_data}


class ControllerNode(ExperimentParamsMixin, OutputsMixin, HoldsMixin, Node):
    """Steps the method at a fixed rate and publishes the command and the diagnostics."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.done = False
        self.exit_code = 0
        self._declared: dict[str, FieldInfo] = {}
        self._declare_node_parameters()
        self._declare_experiment()  # validated with the experiment schema: self.cfg
        reject_unknown(self, self._explain_unknown)
        try:
            self.ctrl = Controller(self.cfg, self.method)
        except (ConfigError, ValueError) as exc:
            raise self._config_error(exc) from None
        self.T = self.ctrl.T
        self.duration = self.ctrl.duration
        if self.trigger == "timer" and self.stale_periods * self.T > MAX_STALE_S:
            raise ParameterError(
                "stale_timeout_periods",
                f"{self.stale_periods:g} periods of T = "
                f"{self.T:g} s is {self.stale_periods * self.T:g} s, above {MAX_STALE_S:g} s",
            )
        # Steps between two sets of diagnostics: 1 up to diagnostics_rate, e.g. 5 at 500 Hz for
        # 100 Hz. At 500 Hz the five topics would double a step's messages, and on two cores the
        # controller and the recorder then miss periods.
        self._diagnostics_every = (
            1 if self.diagnostics_rate <= 0.0 else max(1, int(round(1.0 / (self.T * self.diagnostics_rate))))
        )
        self.codec = CommandCodec(self.command_format, self.joint_names)
        self._setup_ros()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        apply_realtime_priority(self, self.realtime_priority)  # after the DDS threads exist
        self.get_logger().info(
            f"{self.cfg.experiment.name}/{self.method}: T = {self.T:g} s ({1.0 / self.T:g} Hz, "
            f"{self.trigger} trigger), {self.duration:g} s; joint states on {self._js_sub.topic_name}, "
            f"{self.command_format} commands on {self._cmd_pub.topic_name}; "
            + ("starts on the first joint state" if self.auto_start else "waiting for ~/start")
        )

    # == ROS entities ============================================================================
    def _setup_ros(self) -> None:
        self._create_publishers()
        zero = self._send_zero
        self._js_sub = self.create_subscription(
            JointState,
            self.joint_states_topic,
            guarded(self, self._on_joint_state, zero),
            JOINT_STATES_QOS[self.joint_states_qos],
            raw=True,
        )
        self._start_srv = self.create_service(Trigger, "~/start", self._on_start)
        self._hold_srv = self.create_service(Trigger, "~/hold", guarded(self, self._on_hold, zero))
        self._resume_srv = self.create_service(Trigger, "~/resume", guarded(self, self._on_resume, zero))
        self._stop_srv = self.create_service(Trigger, "~/stop", guarded(self, self._on_stop, zero))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._status_timer = self.create_timer(
            STATUS_PERIOD_S, guarded(self, self._publish_status, zero), clock=steady
        )
        # ~/start in lockstep answers the waiting state from here, not from the service callback
        self._kick_timer = self.create_timer(
            0.001, guarded(self, self._on_kick, zero), clock=steady, autostart=False
        )
        if self.trigger == "timer":
            self._control_timer = self.create_timer(self.T, guarded(self, self._on_timer, zero))  # ROS clock
            if self.T > WATCHDOG_S:
                self._watchdog = self.create_timer(
                    WATCHDOG_S, guarded(self, self._on_watchdog, zero), clock=steady
                )
        self._throttle = Throttle(1.0)
        self._graph_timer = self.create_timer(
            GRAPH_CHECK_S, guarded(self, self._check_graph, zero), clock=steady
        )
        self._reset_run_state()
        self._publish_config()

    def _reset_run_state(self) -> None:
        """Input trust, holds, the run's phase and its counters, as at start-up."""
        # input trust and holds (runtime safety, see nodes/safety.py)
        self._watch = StateWatch(self.stale_periods * self.T, check_leaps=self.trigger == "timer")
        self._conflicts: dict[str, str] = {}  # second sources seen now
        self._holds: dict[str, str] = {}  # why the controller holds (until ~/resume)
        self._fault: str | None = None  # the input fault of this stale episode
        # run state
        self.phase = "waiting"  # waiting -> running -> holding -> finished
        self._start_requested = self.auto_start
        self._latest: tuple[int, np.ndarray] | None = None
        self._t0_ns = 0
        self._k_next = 0
        self._last_stamp: int | None = None
        self._last_msg: Any = None
        self._sent_wall = 0.0
        self._u = np.zeros(7)
        self._hold_left = 0
        self._reader = JointStatePositions(self.joint_names, self.joint_states_topic)
        self._clock_seen: tuple[int, float] | None = None
        self.steps = 0
        self.fallbacks = 0
        self.degraded = 0  # elastic steps (methods.degradation): tracking gave way, constraints kept
        self.stale = 0
        self._stale_reported = 0
        self._t_last = 0.0
        self.bad_states = 0
        self.nonfinite = 0
        self.resends = 0
        self.max_solve_time = 0.0
        self.solve_time_sum = 0.0
        self._window = (time.monotonic(), 0, 0.0)  # (wall, steps, solve_time_sum) at the last status
        self.last_solve_status = ""

    # == inputs ==================================================================================
    def _on_joint_state(self, raw: bytes) -> None:
        """The 7 joint angles by name (from the serialized state: :class:`.fastmsg.JointStatePositions`),
        whatever else the message carries and in whatever order."""
        try:
            stamp, q = self._reader.read(raw)
            if not np.all(np.isfinite(q)):
                raise ValueError("joint state has non-finite positions")
        except ValueError as exc:
            self.bad_states += 1
            if self._throttle("bad_state") is not None:
                self.get_logger().warning(f"ignoring joint state: {one_line(exc)}")
            return
        two_sources = self._watch.received(stamp, time.monotonic())
        if two_sources is not None:
            self._conflict("state_stamps", f"{two_sources} ({self.joint_states_topic})")
        self._latest = (stamp, q)
        if self.phase == "waiting":  # the arm rests before the start: the anchor is their mean
            self.ctrl.observe_at_rest(q, stamp * 1e-9)
        if self.trigger == "joint_state":
            self._on_lockstep_state(stamp, q)

    def _on_start(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.phase in ("running", "holding"):
            res.success, res.message = False, f"already running (t = {self._t_last:.3f} s)"
            return res
        if self.phase == "finished":
            self.phase = "waiting"  # a new run from wherever the arm is now
        self._start_requested = True
        res.success = True
        if self._latest is None:
            res.message = f"will start on the first joint state on {self.joint_states_topic}"
        else:
            res.message = "starting"
            if self.trigger == "joint_state":  # the lockstep sim is waiting on this very state
                self._kick_timer.reset()
        return res

    def _on_kick(self) -> None:
        self._kick_timer.cancel()
        if self._latest is not None:
            self._on_lockstep_state(*self._latest)

    def _send_zero(self) -> None:
        self._publish_command(np.zeros(7), self.get_clock().now().nanoseconds)

    # == stepping ================================================================================
    def _begin(self, stamp: int, q: np.ndarray, now_ns: int) -> None:
        """Start the run on the state (stamp, q); ``now_ns``: the timer tick's clock, which the
        first step plans for (lockstep: the stamp, unused)."""
        self.ctrl.start(q)
        # with a known command delay the first commands go out before t = 0 (Controller.lead_time),
        # counted from now: the clock on the timer, the state's time plus its declared age in lockstep.
        # On the timer a predicting controller plans for now, not for the state's stamp: t = 0 is
        # now (plus the lead), or the first reference would be the state's age ahead of the arm
        # at rest (measured: 11 ms at a realtime start, 0.17 mm, 68 rate-limited SQP steps).
        lead = self.ctrl.lead_time()
        age = 0.0 if self.trigger == "timer" else self.ctrl.declared_state_age()
        if self.trigger == "timer" and self.ctrl.command_delay() is not None:
            self._t0_ns = now_ns + int(round(lead * 1e9))
        elif not lead:
            self._t0_ns = stamp
        else:
            self._t0_ns = stamp + int(round((age + lead) * 1e9))
        self._k_next = -int(round((lead + age) / self.T)) if lead else 0  # in state time (lockstep)
        if self._t0_ns != stamp:  # where the trajectory's t = 0 falls, for the bag's time axis
            self._clock_pub.publish(
                TimeReference(
                    header=self._echo_header(self._t0_ns), source="trajectory", time_ref=Time().to_msg()
                )
            )
        self._t_last = 0.0
        self._last_stamp = None
        self._start_requested = False
        self.phase = "running"
        p0 = self.ctrl.p0 * 1e3
        self.get_logger().info(
            f"trajectory started from p(0) = ({p0[0]:.1f}, {p0[1]:.1f}, {p0[2]:.1f}) mm "
            + (
                f"(the mean of {self.ctrl.rest_readings} joint states at rest)"
                if self.ctrl.rest_readings > 1
                else "(one joint state)"
            )
        )
        self._publish_status()

    def _on_lockstep_state(self, stamp: int, q: np.ndarray) -> None:
        if self.phase == "waiting":
            if not self._start_requested:
                return
            self._begin(stamp, q, stamp)
        elif self.phase == "finished":
            return
        if self._last_stamp is not None and stamp <= self._last_stamp:
            if (
                stamp == self._last_stamp
                and self._last_msg is not None
                and time.monotonic() - self._sent_wall > LOCKSTEP_RESEND_S
            ):
                self.resends += 1
                self._send(self._last_msg)
            return
        self._last_stamp = stamp
        t = (stamp - self._t0_ns) * 1e-9
        k = round(t / self.T)
        if abs(t - k * self.T) < SNAP_S:
            t = k * self.T
        if self.phase == "holding":
            self._hold_step(stamp)
        elif self._holds:
            self._hold_output(stamp)  # one zero per state: sim time runs on, the arm stays
        elif t >= self._k_next * self.T - SNAP_S:
            self._step(stamp, q, t)
            self._k_next = int(math.floor(t / self.T + 1e-6)) + 1
        else:
            self._publish_command(self._u, stamp)  # between control instants: hold u

    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds  # the tick's time, which the step plans for
        if self.phase == "waiting":
            if not (self._start_requested and self._latest is not None):
                return
            self._begin(*self._latest, now)
        if self.phase == "holding":
            self._hold_step(now)
            return
        if self.phase != "running" or self._latest is None:
            return
        stamp, q = self._latest
        if self._holds:
            self._hold_output(now)
            return
        skew = self._watch.skew(now)
        if skew is not None:
            self.get_logger().warning(skew)
        fault = self._watch.fault(now, time.monotonic())
        self._report_fault(fault)
        if fault is not None:
            self.stale += 1
            self._hold_output(now)
            return
        self._step(stamp, q, (stamp - self._t0_ns) * 1e-9, now)

    def _step(self, stamp: int, q: np.ndarray, t: float, now_ns: int | None = None) -> None:
        # the state's age for delay compensation: measured on the timer (now_ns, the tick's clock);
        # in lockstep it is what the experiment's plant declares (the controller's clock may lag
        # the sim's /clock there)
        now = (now_ns - self._t0_ns) * 1e-9 if now_ns is not None else None
        offset = self.ctrl.clock.offset
        out = self.ctrl.step(q, t, now=now)
        self._t_last = out.t  # trajectory time: t less the time held
        if self.ctrl.clock.offset != offset:  # a resume: the trajectory time at this state's stamp
            self._clock_pub.publish(
                TimeReference(
                    header=self._echo_header(stamp), source="trajectory", time_ref=trajectory_time_msg(out)
                )
            )
        u = np.asarray(out.u, dtype=float)
        if u.shape != (7,) or not np.all(np.isfinite(u)):
            self.nonfinite += 1
            self.get_logger().error(f"method returned a non-finite command at t = {t:.3f} s: sending zeros")
            u = np.zeros(7)
        self._u = u
        self.steps += 1
        info = out.info
        self.last_solve_status = info.status
        self.max_solve_time = max(self.max_solve_time, info.solve_time)
        self.solve_time_sum += info.solve_time
        self.degraded += bool(info.degraded and not info.fallback)
        if info.fallback:
            self.fallbacks += 1
            if self._throttle("fallback") is not None:
                self.get_logger().warning(
                    f"solve failed at t = {t:.3f} s ({info.status}): used the "
                    f"fallback ({self.fallbacks} so far)"
                )
        self._publish_command(u, stamp)
        self._publish_diagnostics(out, u, stamp)
        if out.finished:
            self.phase = "holding"
            self._hold_left = HOLD_COMMANDS if self.trigger == "timer" else 0
            self._u = np.zeros(7)
            if self._hold_left == 0:
                self._finish()

    def _hold_step(self, stamp: int) -> None:
        self._publish_command(np.zeros(7), stamp)
        self._hold_left -= 1
        if self._hold_left <= 0:
            self._finish()

    def _finish(self) -> None:
        self.phase = "finished"
        self.get_logger().info(
            f"trajectory finished: {self.steps} steps, {self.fallbacks} fallbacks, {self.stale} stale "
            f"periods, {self.resends} re-sent commands, max solve time {self.max_solve_time * 1e3:.2f} ms"
        )
        self._publish_status()
        if self.exit_on_finish:
            self.done = True

    # == outputs =================================================================================
    def close(self, reason: str) -> None:
        """Stop the arm on a signal, then give reliable subscribers time to take the last messages.

        On SIGINT/SIGTERM the last command would otherwise stay in force until the sim's (or the
        robot's) command timeout.

        Publisher.wait_for_all_acked would be the exact tool, but with rmw_fastrtps_cpp (Jazzy)
        it returned False after its full timeout even for a subscriber that had everything.
        """
        if reason != "done":
            self._send_zero()
            self.get_logger().info(f"{reason}: sent zero velocity, exiting")
        time.sleep(EXIT_LINGER_S)


def trajectory_time_msg(out: ControlOutput) -> TimeMsg:
    """The trajectory time at the stamp of the state a step used: tau - ahead.

    Why: the step's own tau is where it planned for, the state's age (plus d_c) past the stamp
    under delay compensation; the bag analysis maps stamps to tau by this message, so the stamp's
    own tau keeps its reference in step with the controller's. It can fall before 0 (a first step
    after a hold at the start), which rclpy's Time refuses, hence the message built from its parts.
    """
    sec, nanosec = split_stamp(round((out.t - out.ahead) * 1e9))
    return TimeMsg(sec=sec, nanosec=nanosec)


def main(args: list[str] | None = None) -> int:
    """Entry point (``controller_node``): 0 at the end of the trajectory, 2 for bad parameters."""
    return run_node(NODE_NAME, ControllerNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
