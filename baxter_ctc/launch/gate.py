"""The start gate: the launcher's own small ROS node, which starts the controller once the
recorder listens to everything the run publishes (a run is recorded from its first period)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any

from .. import msgbuild
from .processes import PROFILE_TOPICS, READY_TIMEOUT_S, TF_TOPIC, LaunchError


def wait_until_wired(
    graph: RosGraph, problem: Any, robot_model: bool = True, profile: str = "default"
) -> None:
    """Until the recorder listens to everything the run publishes (and /tf, the arm moves from
    t = 0); ``problem()`` names a dead node. Raises LaunchError (one line) on either or a timeout."""
    ns = graph.namespace
    recorded = (f"{ns}{TF_TOPIC}",) if robot_model and msgbuild.available("tf2_msgs") else ()
    deadline = time.monotonic() + READY_TIMEOUT_S
    while True:
        dead = problem()
        if dead:
            raise LaunchError(dead)
        js, cmd = PROFILE_TOPICS[profile]
        missing = graph.missing(f"{ns}{js}", f"{ns}{cmd}", recorded)
        if not missing:
            break
        if time.monotonic() > deadline:
            raise LaunchError(f"nodes not ready after {READY_TIMEOUT_S:g} s: " + "; ".join(missing))
        graph.spin(0.1)
    # The graph above is this node's view; the controller's writers match the sim's and the
    # recorder's readers on their own time (a loaded machine took over 0.3 s: a bag then lacked
    # the first commands). Its ~/status counts the readers its writers have matched.
    matched = graph.await_controller_matched(command_readers=2, deadline=deadline, problem=problem)
    if matched is not None:
        raise LaunchError(f"nodes not ready after {READY_TIMEOUT_S:g} s: {matched}")


def start_gate_main(argv: Sequence[str] | None = None) -> int:
    """``python -m baxter_ctc.launch start-gate``: start the controller once everything is wired.

    The same wait as :func:`run_launch` (the recorder subscribed to every controller topic, the
    joint states and /tf), then ``/controller/start``; exit 0, or 1 with one line.
    """
    del argv
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", "0")  # ros2 launch leaves it unset: rcl's default domain
    graph = RosGraph(env)
    try:
        try:
            wait_until_wired(graph, lambda: None)
        except LaunchError as exc:
            print(f"start gate: {exc}", file=sys.stderr)
            return 1
        ok, message = graph.call_start()
        print(f"start gate: /controller/start: {message}", file=sys.stderr)
        return 0 if ok else 1
    finally:
        graph.close()


# == the start gate: a small ROS node in the launcher ============================================
class RosGraph:
    """The launcher's own view of the ROS graph, to start the controller once all is wired."""

    def __init__(self, env: Mapping[str, str], namespace: str = "") -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node

        self._rclpy = rclpy
        self.namespace = namespace  # the nodes' namespace ('' = the root)
        self.context = Context()
        saved = {
            k: os.environ.get(k)
            for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY")
        }
        try:  # rcl reads the discovery settings from the environment at init
            for k in saved:
                if env.get(k) is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = env[k]
            rclpy.init(context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        self.node = Node("baxter_ctc_launch", context=self.context)
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def subscribers(self, topic: str) -> set:
        return {i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)}

    def publishers(self, topic: str) -> set:
        return {i.node_name for i in self.node.get_publishers_info_by_topic(topic)}

    def missing(self, js_topic: str, cmd_topic: str, recorded: Sequence[str] = ()) -> list[str]:
        """What is not wired yet, in words (empty when the run can start)."""
        node, ns = self.node, self.namespace
        if ("controller", ns or "/") not in node.get_node_names_and_namespaces():
            return ["the controller node is not up"]
        try:
            topics = [t for t, _ in node.get_publisher_names_and_types_by_node("controller", ns or "/")]
        except Exception:  # noqa: BLE001 - the node just vanished or is not discovered yet
            return ["the controller publishers are not known yet"]
        wanted = sorted({t for t in topics if t.startswith(f"{ns}/controller/")} | {cmd_topic})
        problems = []
        if len(wanted) < 3:
            problems.append("the controller diagnostics are not known yet")
        if "sim" not in self.publishers(js_topic):
            problems.append(f"the sim does not publish {js_topic} yet")
        subs = self.subscribers(js_topic)
        for who in ("controller", "recorder"):
            if who not in subs:
                problems.append(f"the {who} has not subscribed to {js_topic}")
        if "sim" not in self.subscribers(cmd_topic):
            problems.append(f"the sim has not subscribed to {cmd_topic}")
        for t in [*wanted, *recorded]:
            if "recorder" not in self.subscribers(t):
                problems.append(f"the recorder has not subscribed to {t}")
        return problems

    def await_controller_matched(
        self, command_readers: int, deadline: float, problem: Any, outputs: bool = True
    ) -> str | None:
        """Until the controller's ~/status shows its command writer matched ``command_readers``
        readers and (``outputs``) each of its ~/ writers one, the recorder; None, else what is
        still missing."""
        from diagnostic_msgs.msg import DiagnosticArray

        from ..nodes.diagnostics import status_values

        latest: dict[str, str] = {}

        def on_status(arr: Any) -> None:
            latest.update(status_values(arr.status[0]))

        sub = self.node.create_subscription(
            DiagnosticArray, f"{self.namespace}/controller/status", on_status, 10
        )
        try:
            while True:
                cmd = int(latest.get("command_subscribers", "0"))
                least = int(latest.get("outputs_min_subscribers", "0"))
                if cmd >= command_readers and (least >= 1 or not outputs):
                    return None
                dead = problem()
                if dead:
                    return dead
                if time.monotonic() > deadline:
                    return (
                        f"the controller's command publisher matched {cmd} of {command_readers} "
                        f"readers, its least-read topic {least} (status seen: {bool(latest)})"
                    )
                self.spin(0.05)
        finally:
            self.node.destroy_subscription(sub)

    def call_start(self, timeout: float = 10.0) -> tuple[bool, str]:
        from std_srvs.srv import Trigger

        service = f"{self.namespace}/controller/start"
        client = self.node.create_client(Trigger, service)
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                return False, f"{service} is not available"
            self.executor.spin_once(timeout_sec=0.05)
        future = client.call_async(Trigger.Request())
        while not future.done():
            if time.monotonic() > deadline:
                return False, f"{service} did not answer"
            self.executor.spin_once(timeout_sec=0.05)
        res = future.result()
        return bool(res.success), res.message

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)
