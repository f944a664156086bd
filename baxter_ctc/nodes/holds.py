"""The holds of controller_node: ~/hold, ~/resume, ~/stop, second publishers, input faults.

A mixin of :class:`~baxter_ctc.nodes.controller_node.ControllerNode` (it uses the node's run
state: ``phase``, ``trigger``, ``ctrl``, ``_holds``, ``_conflicts``, ``_watch``...), kept apart
so the node module stays readable. Every hold sends zero velocity through
:meth:`baxter_ctc.controller.Controller.hold`, which pauses the trajectory clock and re-seeds the
command-rate limiter: a resume continues the trajectory where it stopped, ramped up from rest.
Holds from ~/hold and from second publishers last until ~/resume; input faults (a stale,
silent or jumping joint-state stream) last while the fault does.
"""

from __future__ import annotations

import time
from typing import Any

from std_srvs.srv import Trigger

HOLD_COMMANDS = 3  # timer trigger: zero commands sent when a run ends


class HoldsMixin:
    """Service callbacks, graph checks and fault reports; see the module docstring."""

    phase: str
    trigger: str
    _holds: dict
    _conflicts: dict
    _fault: str | None
    _fault_warned = False
    _watch: Any
    _t_last: float

    def _on_hold(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.phase != "running":
            res.success, res.message = False, f"not running ({self.phase})"
            return res
        self._holds["service"] = "held by ~/hold"
        if self.trigger == "timer":  # zero now, not at the next period (lockstep: on the next state)
            self._hold_output(self.get_clock().now().nanoseconds)
        self.get_logger().info(f"~/hold at t = {self._t_last:.3f} s: zero velocity until ~/resume")
        res.success, res.message = True, f"holding at t = {self._t_last:.3f} s; ~/resume continues"
        return res

    def _on_resume(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.phase != "running" or not self._holds:
            res.success, res.message = False, f"not held ({self.phase})"
            return res
        self._conflicts.pop("state_stamps", None)  # if the stamps still go back, it comes back at once
        self._check_graph()
        if self._conflicts and self.hold_on_conflict:
            res.success = False
            res.message = "cannot resume: " + "; ".join(self._conflicts.values())
            return res
        self._holds.clear()
        self._watch.forget_backwards()
        self.get_logger().info(f"~/resume: the trajectory continues from t = {self._t_last:.3f} s")
        res.success, res.message = True, f"resuming from t = {self._t_last:.3f} s"
        return res

    def _on_stop(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        """Zero velocity now, then the end of a run (exit 0 with exit_on_finish)."""
        res.success = True
        if self.phase == "finished":
            res.message = "already finished"
            return res
        self._holds.clear()
        self.get_logger().info(f"~/stop at t = {self._t_last:.3f} s: zero velocity, then finish")
        if self.trigger == "timer" or self.phase == "waiting":
            self._send_zero()
        if self.phase == "waiting":
            self._finish()
        else:  # the zeros of the end of a run: HOLD_COMMANDS periods (lockstep: the next state)
            self.phase = "holding"
            self._hold_left = HOLD_COMMANDS if self.trigger == "timer" else 1
            self._u = self.ctrl.hold()
        res.message = "stopping"
        return res

    def _check_graph(self) -> None:
        """Publisher counts: our command topic has only us, the state topic one source.

        Messages name the resolved topics (relative names are namespaced since the params merge).
        """
        found = {}
        n_cmd = self.count_publishers(self.command_topic)
        if n_cmd > 1:
            found["command"] = (
                f"{n_cmd - 1} other publisher(s) on {self._cmd_pub.topic_name}: another controller?"
            )
        n_js = self.count_publishers(self.joint_states_topic)
        if n_js > 1:
            found["state"] = f"{n_js} publishers on {self._js_sub.topic_name}: two sims or drivers?"
        for key, text in found.items():
            self._conflict(key, text)
        for key in [k for k in self._conflicts if k not in found and k != "state_stamps"]:
            self.get_logger().info(
                f"resolved: {self._conflicts.pop(key)}"
                + ("; ~/resume continues" if key in self._holds else "")
            )

    def _conflict(self, key: str, text: str) -> None:
        """A second source: one warning when it appears; by default hold until ~/resume."""
        if key in self._conflicts:
            return
        self._conflicts[key] = text
        if self.hold_on_conflict:
            self._holds[key] = text
            if self.phase == "running" and self.trigger == "timer":
                self._hold_output(self.get_clock().now().nanoseconds)
        self.get_logger().warning(
            text + (": holding (zero velocity) until ~/resume" if self.hold_on_conflict else "")
        )

    def _on_watchdog(self) -> None:
        """Between control ticks: silence past the stale limit gives zero velocity at once."""
        if self.phase != "running" or self._holds or self._fault is not None or self._latest is None:
            return
        fault = self._watch.silence(time.monotonic())
        if fault is not None:
            self._report_fault(fault)
            self.stale += 1
            self._hold_output(self.get_clock().now().nanoseconds)

    def _report_fault(self, fault: str | None) -> None:
        """One warning when the inputs go bad, one line when they are good again; episodes that
        begin within a second of a warned one are counted in the next warning, not lost."""
        if fault is None:
            if self._fault is not None and self._fault_warned:
                self.get_logger().info(
                    f"joint states usable again (was: {self._fault}): resuming "
                    "(trajectory clock paused meanwhile, command ramped)"
                )
            self._fault = None
            return
        if self._fault is None:  # a new episode: at most one warning a second, counting the rest
            self._fault = fault
            suppressed = self._throttle("stale")
            self._fault_warned = suppressed is not None
            if self._fault_warned:
                more = f" ({suppressed} more episodes since the last report)" if suppressed else ""
                self.get_logger().warning(f"{fault}: sending zero velocity{more}")

    def _hold_output(self, stamp: int) -> None:
        """Zero velocity for this period; the core pauses its trajectory clock and limiter."""
        self._u = self.ctrl.hold()
        self._publish_command(self._u, stamp)
