"""The outputs of controller_node: the command, the diagnostics topics, ~/status and ~/config.

A mixin of :class:`~baxter_ctc.nodes.controller_node.ControllerNode`, kept apart so that the node
module holds only the run loop. Every message is stamped with the joint state the step used; the
command passes a last non-finite check here, so no path publishes a NaN.
"""

from __future__ import annotations

import re
import time
from typing import Any

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.time import Time
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import String

from ..controller import ControlOutput
from .common import LATCHED_QOS, RELIABLE_QOS, STREAM_QOS, heard
from .diagnostics import Diagnostics, make_status
from .fastmsg import joint_state_template, split_stamp, stamped_xyz_template

#: Commands, their echo and ~/solve: the deep reliable writer history of the streams (1 s at
#: 100 Hz), so that a reliable reader that lags (the recorder, a monitor) does not lose the zero
#: commands of a stop, which a writer history of 10 overwrote under load. The sim's own reader
#: keeps its depth.
COMMAND_QOS = STREAM_QOS


def _topic_token(name: str) -> str:
    token = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return token if token and not token[0].isdigit() else f"c_{token}"


class OutputsMixin:
    """Publishers and what they publish; see the module docstring."""

    cfg: Any
    ctrl: Any
    method: str
    T: float
    phase: str
    steps: int

    def _create_publishers(self) -> None:
        """Every publisher of the node (the command first), and one per constraint row."""
        q = RELIABLE_QOS
        self._cmd_pub = self.create_publisher(self.codec.msg_type, self.command_topic, COMMAND_QOS)
        self._desired_pub = self.create_publisher(PointStamped, "~/desired_position", q)
        self._actual_pub = self.create_publisher(PointStamped, "~/actual_position", q)
        self._error_pub = self.create_publisher(Vector3Stamped, "~/tracking_error", q)
        self._manip_pub = self.create_publisher(Vector3Stamped, "~/manipulability", q)
        # every step, and the bag metrics count them against the commands: the commands' deep history
        self._solve_pub = self.create_publisher(Vector3Stamped, "~/solve", COMMAND_QOS)
        self._echo_pub = self.create_publisher(JointState, "~/command", COMMAND_QOS)
        self._status_pub = self.create_publisher(DiagnosticArray, "~/status", q)
        self._diagnostics = Diagnostics(self, "tracking")  # published with ~/status
        self._config_pub = self.create_publisher(String, "~/config", LATCHED_QOS)
        # one message per resume: from this step's stamp on, trajectory time = time_ref + (stamp -
        # header.stamp); the bag analysis needs it, since the held time is not trajectory time
        self._clock_pub = self.create_publisher(TimeReference, "~/trajectory_clock", q)
        self._constraint_pubs = []
        for c in self.ctrl.task.constraints.items:
            for k in range(c.m):
                token = _topic_token(c.name) + (f"_{k}" if k else "")
                self._constraint_pubs.append(
                    self.create_publisher(Vector3Stamped, f"~/constraint/{token}", q)
                )
        self._create_templates()

    def _publish_config(self) -> None:
        info = {
            "experiment": self.cfg.to_dict(),
            "method": self.method,
            "T": self.T,
            "rate": 1.0 / self.T,
            "duration": self.duration,
            "joint_names": self.joint_names,
            "joint_states_topic": self._js_sub.topic_name,
            "command_topic": self._cmd_pub.topic_name,
            "namespace": self.get_namespace(),
            "command_format": self.command_format,
            "trigger": self.trigger,
            "use_sim_time": self.use_sim_time,
            "experiment_source": self.experiment,
        }
        self._config_pub.publish(String(data=yaml.safe_dump(info, sort_keys=False)))

    def _create_templates(self) -> None:
        """The per-step messages as patched bytes (:mod:`.fastmsg`): at 1 kHz, building them
        from Python objects cost more than the solve."""
        self._echo_bytes = joint_state_template(self.joint_names, ("velocity",))
        self._point_bytes = stamped_xyz_template(PointStamped, "point", "base")
        self._error_bytes = stamped_xyz_template(Vector3Stamped, "vector", "base")
        self._vector_bytes = stamped_xyz_template(Vector3Stamped, "vector")
        self._xyz = np.zeros(3)

    def _echo_header(self, stamp_ns: int) -> Any:
        from std_msgs.msg import Header

        return Header(stamp=Time(nanoseconds=stamp_ns).to_msg())

    def _send(self, msg: Any) -> None:
        self._cmd_pub.publish(msg)
        self._last_msg = msg
        self._sent_wall = time.monotonic()

    def _publish_command(self, u: np.ndarray, stamp: int) -> None:
        if not np.all(np.isfinite(u)):  # last line of defence: never publish a NaN
            self.nonfinite += 1
            self.get_logger().error("refusing to publish a non-finite command: sending zeros")
            u = np.zeros(7)
        self._send(self.codec.encode(u, stamp))

    def _publish_diagnostics(self, out: ControlOutput, u: np.ndarray, stamp_ns: int) -> None:
        """The step's streams, each only while someone reads it (:func:`.common.heard`)."""
        stamp = split_stamp(stamp_ns)
        # first: its publish time is the command's (latency measurements)
        if heard(self._echo_pub):
            self._echo_pub.publish(self._echo_bytes.fill(u, stamp))
        info = out.info
        if heard(self._solve_pub):
            flag = 1.0 if info.fallback else (-1.0 if info.degraded else 0.0)  # ~/solve z
            self._solve_pub.publish(
                self._triple(self._vector_bytes, stamp, info.solve_time, info.iterations, flag)
            )
        if (self.steps - 1) % self._diagnostics_every and not out.finished:
            return
        for pub, template, xyz in (
            (self._desired_pub, self._point_bytes, out.p_d),
            (self._actual_pub, self._point_bytes, out.p_e),
            (self._error_pub, self._error_bytes, out.error),
        ):
            if heard(pub):
                pub.publish(template.fill(xyz, stamp))
        if heard(self._manip_pub):
            self._manip_pub.publish(self._triple(self._vector_bytes, stamp, out.w_b, out.w_r, 0.0))
        for k, pub in enumerate(self._constraint_pubs):
            if heard(pub):
                pub.publish(self._triple(self._vector_bytes, stamp, out.v_c[k], out.v_d[k], out.drift[k]))

    def _triple(self, template: Any, stamp: tuple[int, int], x: float, y: float, z: float) -> bytes:
        xyz = self._xyz
        xyz[0], xyz[1], xyz[2] = x, y, z
        return template.fill(xyz, stamp)

    def _publish_status(self) -> None:
        self._watch_clock()
        level = DiagnosticStatus.OK
        message = {
            "waiting": "waiting for joint states"
            if self._latest is None
            else ("waiting for ~/start" if not self._start_requested else "starting"),
            "running": "running",
            "holding": "holding",
            "finished": "finished",
        }[self.phase]
        if self.phase == "running" and self.stale > self._stale_reported:
            level, message = DiagnosticStatus.WARN, "stale joint state: sending zero velocity"
        if self.phase == "running" and self._holds:
            level = DiagnosticStatus.WARN if set(self._holds) - {"service"} else level
            message = "held: " + "; ".join(self._holds.values())
        self._stale_reported = self.stale
        now = time.monotonic()
        t_w, steps_w, solve_w = self._window  # since the last status: achieved rate, solve time
        n = self.steps - steps_w
        rate = n / (now - t_w) if now > t_w else 0.0
        self._window = (now, self.steps, self.solve_time_sum)
        values = {
            "method": self.method,
            "experiment": self.cfg.experiment.name,
            "phase": self.phase,
            "rate_achieved_hz": f"{rate:.2f}",
            "rate_hz": f"{1.0 / self.T:g}",
            "solve_time_mean": f"{(self.solve_time_sum - solve_w) / n if n else 0.0:.6f}",
            "errors": str(self.nonfinite),
            "joint_states_topic": self._js_sub.topic_name,
            # readers matched to the command publisher (the sim or the arm's driver, a recorder):
            # 0 while running means the commands reach nothing
            "command_subscribers": str(self._cmd_pub.get_subscription_count()),
            # the fewest readers matched to any ~/ topic: >= 1 once a recorder takes them all
            "outputs_min_subscribers": str(self._outputs_min_subscribers()),
            "T": f"{self.T:g}",
            "t": f"{self._t_last:.4f}",
            "steps": str(self.steps),
            "fallbacks": str(self.fallbacks),
            "degraded_steps": str(self.degraded),
            "degraded_time": f"{self.degraded * self.T:.3f}",
            "stale": str(self.stale),
            "bad_states": str(self.bad_states),
            "resends": str(self.resends),
            "last_solve_status": self.last_solve_status,
            "max_solve_time": f"{self.max_solve_time:.6f}",
            "start_stamp_ns": str(self._t0_ns),
            "holds": ",".join(self._holds),
            "rate_limited": str(self.ctrl.limiter.limited),
            "catch_up_capped": str(self.ctrl.caught_up),
        }
        # the same status on ~/status (bags, launch) and on /diagnostics (rqt, the aggregator)
        arr = self._diagnostics.publish(make_status(self._diagnostics.name, level, message, values))
        self._status_pub.publish(arr)

    def _outputs_min_subscribers(self) -> int:
        """min over this node's own (~/) publishers of the readers matched to each.

        Matched on the writer's side: that a recorder's reader shows in the ROS graph does not
        mean this writer sends to it yet (discovery runs each way on its own), and a volatile
        writer drops what it publishes before. The launch's start gate waits for this."""
        own = f"{self.get_fully_qualified_name()}/"
        counts = [p.get_subscription_count() for p in self.publishers if p.topic_name.startswith(own)]
        return min(counts, default=0)

    def _watch_clock(self) -> None:
        """Timer trigger on a clock that never advances = a lockstep sim: say what to change."""
        if self.trigger != "timer" or not self.use_sim_time or self._latest is None:
            return
        stamp = self._latest[0]
        now = time.monotonic()
        if self._clock_seen is None or self._clock_seen[0] != stamp:
            self._clock_seen = (stamp, now)
        elif now - self._clock_seen[1] > 2.0 and self._throttle("frozen") is not None:
            self.get_logger().warning(
                "the joint-state stamps have not advanced for 2 s: a lockstep "
                "sim waits for commands; set trigger: joint_state"
            )
