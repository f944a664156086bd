"""ROS 2 recorder: writes the experiment's topics into a rosbag2-compatible MCAP bag.

PyPI has no rosbag2, so this node does what ``ros2 bag record -s mcap`` would,
with :mod:`baxter_ctc.bag` doing the file format:

* Topic types come from the ROS graph (``get_topic_names_and_types``), polled
  every ``discovery_period_s``: topics that appear later are added then.
* Subscriptions are ``raw``: the CDR bytes go into the bag as received, with
  no decode/re-encode. A topic is subscribed once it has a publisher, with a
  QoS adapted to the publishers' offers (reliable / transient_local only if
  every publisher offers it, as rosbag2 does), so ``/clock``-like topics
  match; the offered profiles are stored in ``offered_qos_profiles``.
* Clock: a message's log time is its receipt time. Normally that is the DDS reception
  time (wall clock, from the message info), so it does not depend on when the executor gets
  to the message; with ``use_sim_time:=true`` it is the sim clock when the message is taken
  (what ``ros2 bag record --use-sim-time`` does), so log times line up with the stamps the
  simulator puts in messages. With sim time, messages received before the first ``/clock``
  get log time 0. The publish time is the DDS source timestamp (wall clock), like rosbag2's
  send timestamp. The clock used is noted in the bag's ``custom_data``.
* Wake-ups: the node sleeps ``WAKE_PAUSE_S`` after each executor wake-up, and a wake-up takes
  what waits on every subscription (``RecorderNode._take_waiting``). Messages wait in DDS
  meanwhile (``SUBSCRIPTION_DEPTH``); their log times are not affected (see Clock).
* Stopping: SIGINT, SIGTERM or the ``~/stop`` service (std_srvs/Trigger) all
  end the same way (the common run loop, :func:`baxter_ctc.nodes.common.run_node`,
  then :meth:`RecorderNode.close`): stop discovering, take every message already
  delivered to the node, close the bag (summary + metadata.yaml), exit 0. rclpy's
  own signal handlers are not installed (they would shut the context down
  mid-spin and lose queued messages); ours only set a flag.
* Parameters: :class:`baxter_ctc.nodes.settings.RecorderNodeParams`; relative
  topic names (the defaults) resolve in the recorder's namespace. Status on
  ``/diagnostics`` (messages, bytes, topics).
* A hard kill (SIGKILL, OOM) loses at most the last ``flush_period_s`` of
  messages; ``baxter_ctc.bag.recover_bag`` repairs such a bag.
* Writing happens off the receiving thread (:mod:`baxter_ctc.bag_queue`): the callback
  only stamps the message and queues it, so receipt times stay those of the arrival. The
  queue holds ``queue_size`` messages; beyond that messages are dropped, counted per topic,
  warned about and noted in the bag's ``custom_data`` (``baxter_ctc.recorder.dropped``).
  Messages DDS never delivered (the recorder fell further behind a publisher than its history,
  e.g. starved of CPU) are reported by the middleware's message-lost event: counted per topic,
  warned about and noted likewise (``baxter_ctc.recorder.lost``).
* A full disk ends the recording: one line on stderr names the file and the bytes written,
  metadata.yaml describes exactly the complete messages in the file, exit code 1;
  ``recover_bag(bag, out_dir=<other disk>)`` then writes a finished copy.

Run: ``python -m baxter_ctc.nodes.recorder_node --ros-args --params-file config/recorder.yaml``
"""

from __future__ import annotations

import datetime
import importlib
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from std_srvs.srv import Trigger

from baxter_ctc import bag
from baxter_ctc.bag_queue import QueuedBagWriter, WriteFailure
from baxter_ctc.nodes.common import ParameterError, run_node
from baxter_ctc.nodes.diagnostics import ERROR, OK, Diagnostics
from baxter_ctc.nodes.parameters import declare_schema, reject_unknown
from baxter_ctc.nodes.scheduling import apply_realtime_priority
from baxter_ctc.nodes.settings import RecorderNodeParams

NODE_NAME = "recorder"

# Topics recorded when the params give none (relative: they follow the recorder's namespace),
# and the controller's diagnostics prefix: see RecorderNodeParams (settings.py) for the defaults.
DEFAULT_BAG_ROOT = "bags"
# Deep queue: a slow disk or a GC pause must not make DDS drop reliable samples.
SUBSCRIPTION_DEPTH = 1000
DRAIN_GRACE_S = 0.1  # samples in flight at the signal arrive within this
DRAIN_MAX_S = 2.0  # never hang on shutdown behind a firehose publisher
TAKE_BATCH = 64  # messages taken at most per subscription per wake-up
WAKE_PAUSE_S = 0.004  # sleep after each wake-up: see the module docstring (Wake-ups)
EXIT_WRITE_FAILED = 1
HEALTH_PERIOD_S = 0.5  # how often drops and write failures are looked at


def _message_class(type_name: str) -> Any:
    """Python class of ``pkg/msg/Type``: rclpy needs it for the type support even when raw."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise ImportError(f"unexpected type name {type_name!r}")
    module = importlib.import_module(f"{parts[0]}.{parts[1]}")
    return getattr(module, parts[2])


def _offered_profile(endpoint: TopicEndpointInfo) -> dict[str, Any]:
    qos = endpoint.qos_profile
    return bag.qos_profile(
        history=qos.history.name.lower(),
        depth=qos.depth,
        reliability=qos.reliability.name.lower(),
        durability=qos.durability.name.lower(),
        deadline_ns=qos.deadline.nanoseconds,
        lifespan_ns=qos.lifespan.nanoseconds,
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration_ns=qos.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions,
    )


def adapted_qos(publishers: Sequence[TopicEndpointInfo]) -> QoSProfile:
    """Request QoS compatible with every publisher (rosbag2's adapt_request_to_offers)."""
    reliable = bool(publishers) and all(
        p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers
    )
    transient = bool(publishers) and all(
        p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=SUBSCRIPTION_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


class RecorderNode(Node):
    """Subscribes to the configured topics and writes every received message to one bag."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.done = False  # set by ~/stop; run_node then calls close()
        self.wake_pause_s = WAKE_PAUSE_S  # run_node sleeps this after each wake-up
        self.stop_reason: str | None = None
        self._read_parameters()
        self._received = 0
        #: topic -> (its raw subscription, the function that records one message of it)
        self._subscribed: dict[str, tuple[Any, Callable[[bytes, dict[str, Any]], None]]] = {}
        self._skipped: set[str] = set()  # topics we cannot record (logged once)
        self._finished = False
        self.metadata: dict[str, Any] | None = None
        self.failure: WriteFailure | None = None
        self.exit_code = 0
        self._dropped_reported = 0
        self._lost_reported = 0
        try:
            self.writer = bag.BagWriter(
                self.bag_dir,
                compression=self.compression,
                flush_interval_s=self.flush_period_s,
                custom_data=self._custom_data(),
            )
        except FileExistsError as exc:
            raise ParameterError("bag_dir", str(exc)) from None
        except OSError as exc:
            raise ParameterError(
                "bag_dir", f"cannot create {str(self.bag_dir)!r}: {exc.strerror or exc}"
            ) from None
        self.queue = QueuedBagWriter(self.writer, capacity=self.queue_size)
        # Steady-clock timers: with use_sim_time a ROS-time timer would not fire before the
        # first /clock (no discovery) or while the sim is paused (no flushes).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(self.discovery_period_s, self._discover, clock=steady)
        # flushes happen in the writer thread; this timer only reports drops and failures
        self._health_timer = self.create_timer(HEALTH_PERIOD_S, self._check_writer, clock=steady)
        self._stop_service = self.create_service(Trigger, "~/stop", self._on_stop_service)
        wanted = ", ".join(self.topics) or "(none)"
        if self.all_controller_diagnostics:
            wanted += f", and every topic under {self.diagnostics_prefix}"
        self.get_logger().info(
            f"recording into {self.writer.mcap_path} (compression {self.compression}); topics: {wanted}"
        )
        self._diagnostics = Diagnostics(self, "bag", self._diagnostic_report)
        apply_realtime_priority(self, self.realtime_priority)  # after the DDS threads exist

    # -- parameters ------------------------------------------------------------------
    def _read_parameters(self) -> None:
        """The node's schema (:class:`~baxter_ctc.nodes.settings.RecorderNodeParams`), validated once."""
        p = declare_schema(self, RecorderNodeParams)
        reject_unknown(self)
        bag_dir = p.bag_dir
        if not bag_dir.strip():
            stamp = datetime.datetime.now().strftime("%Y%m%d_%H%M%S")
            bag_dir = f"{DEFAULT_BAG_ROOT}/run_{stamp}"
        self.bag_dir = Path(bag_dir).expanduser()
        # relative names resolve in this node's namespace, as the controller's own do in its
        self.topics: list[str] = list(dict.fromkeys(self.resolve_topic_name(t) for t in p.topics))
        self.all_controller_diagnostics = p.all_controller_diagnostics
        self.diagnostics_prefix = self.resolve_topic_name(p.controller_diagnostics_prefix.rstrip("/")) + "/"
        self.compression = p.compression
        self.flush_period_s = p.flush_period_s
        self.discovery_period_s = p.discovery_period_s
        self.realtime_priority = p.realtime_priority
        self.queue_size = p.queue_size

    def _custom_data(self) -> dict[str, str]:
        sim = bool(self.get_parameter("use_sim_time").value)
        return {
            "baxter_ctc.recorder.log_time_clock": "ros_sim_time" if sim else "system_time",
            "baxter_ctc.recorder.topics": ",".join(self.topics),
            "baxter_ctc.recorder.all_controller_diagnostics": str(self.all_controller_diagnostics).lower(),
        }

    # -- discovery and recording -----------------------------------------------------
    def _wanted(self, topic: str) -> bool:
        if topic in self.topics:
            return True
        return (
            self.all_controller_diagnostics
            and topic.startswith(self.diagnostics_prefix)
            and not topic_or_service_is_hidden(topic)
        )

    def _discover(self) -> None:
        if self.done:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subscribed or topic in self._skipped or not self._wanted(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # subscribe once a publisher tells us which QoS to request
            if len(types) != 1:
                self.get_logger().warning(f"{topic} has several types {types}; using {types[0]}")
            self._subscribe(topic, types[0], publishers)

    def _subscribe(self, topic: str, type_name: str, publishers: Sequence[TopicEndpointInfo]) -> None:
        try:
            msg_class = _message_class(type_name)
        except (ImportError, AttributeError) as exc:
            self._skipped.add(topic)
            self.get_logger().error(f"not recording {topic}: type {type_name} is not installed ({exc})")
            return
        hashes = {str(p.topic_type_hash) for p in publishers} - {"INVALID"}
        type_hash = hashes.pop() if len(hashes) == 1 else bag.type_description_hash(type_name)
        try:
            self.queue.add_topic(topic, type_name, [_offered_profile(p) for p in publishers], type_hash)
        except (bag.MessageDefinitionNotFound, OSError) as exc:
            self._skipped.add(topic)
            self.get_logger().error(f"not recording {topic}: no message definition for {type_name} ({exc})")
            return
        qos = adapted_qos(publishers)
        record = self._recorder_for(topic)

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            if not self._finished:
                record(data, info)
                self._take_waiting()

        sub = self.create_subscription(
            msg_class,
            topic,
            on_message,
            qos,
            raw=True,
            event_callbacks=SubscriptionEventCallbacks(
                message_lost=lambda info, t=topic: self.queue.note_lost(t, info.total_count_change)
            ),
        )
        self._subscribed[topic] = (sub, record)
        self.get_logger().info(
            f"recording {topic} [{type_name}] ({qos.reliability.name.lower()}, "
            f"{qos.durability.name.lower()}, {len(publishers)} publisher(s))"
        )

    def _recorder_for(self, topic: str) -> Callable[[bytes, dict[str, Any]], None]:
        """Stamp one raw message of ``topic`` with its receipt time and queue it for the writer."""
        clock = self.get_clock()
        from_dds = not self.get_parameter("use_sim_time").value  # wall clock: DDS's reception time

        def record(data: bytes, info: dict[str, Any]) -> None:
            log_time = (from_dds and info.get("received_timestamp")) or clock.now().nanoseconds
            publish_time = info.get("source_timestamp") or log_time
            sequence = info.get("publication_sequence_number") or 0
            self.queue.write(topic, data, log_time, publish_time, sequence)
            self._received += 1

        return record

    def _take_waiting(self) -> None:
        """After any message: record what is waiting on every subscription (TAKE_BATCH at most each).

        rclpy's classic executor rebuilds its wait set in Python on every wake-up, over each
        subscription, its message-lost event, timer and service: measured here, that was 58 % of
        the recorder's CPU (75-95 % of a core for 1200 messages/s, sim and KC at 100 Hz), as one
        wake-up took one message. The controller publishes its ~10 topics together each period,
        so one wake-up now takes them all; the executor then finds the others empty.
        """
        for sub, record in self._subscribed.values():
            with sub.handle:
                for _ in range(TAKE_BATCH):
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    record(*taken)

    def _on_stop_service(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        already = self.done
        self.done = True
        self.stop_reason = self.stop_reason or "~/stop service"
        response.success = True
        response.message = (
            "already stopping"
            if already
            else f"stopping; {self._received} messages so far, bag {self.writer.path}"
        )
        return response

    def _check_writer(self) -> None:
        """Drops and losses are warned about (throttled by the period); a write failure stops the node."""
        if self.queue.failure is None:
            self._dropped_reported = self._warn_growth(
                self.queue.dropped_total,
                self._dropped_reported,
                f"(queue of {self.queue_size} full: the disk does not keep up)",
                "dropped",
            )
        self._lost_reported = self._warn_growth(
            self.queue.lost_total,
            self._lost_reported,
            "before they reached the recorder (DDS gave up on them: the recorder fell behind its publishers)",
            "lost",
            ", counted in the bag's metadata",
        )
        if self.queue.failure is not None and self.failure is None:
            self.failure = self.queue.failure
            self.done = True
            self.stop_reason = self.stop_reason or "write failure"

    def _warn_growth(self, total: int, reported: int, why: str, verb: str, tail: str = "") -> int:
        """One warning for the messages ``verb`` since the last one; the new reported total."""
        if total > reported:
            self.get_logger().warning(f"{verb} {total - reported} messages {why}; {total} in all{tail}")
        return max(total, reported)

    def _diagnostic_report(self) -> tuple[int, str, dict[str, Any]]:
        """/diagnostics: messages received, bytes on disk, topics recorded."""
        try:
            size = self.writer.mcap_path.stat().st_size
        except OSError:
            size = 0
        level, message = (OK, "recording") if self._subscribed else (OK, "waiting for publishers")
        if self._skipped:
            level, message = ERROR, f"cannot record {len(self._skipped)} topic(s)"
        if self.queue.lost_total:
            level, message = ERROR, f"lost {self.queue.lost_total} message(s) in DDS"
        if self.queue.dropped_total:
            level, message = ERROR, f"dropped {self.queue.dropped_total} message(s)"
        if self.failure is not None:
            level, message = ERROR, "write failed"
        return (
            level,
            message,
            {
                "messages": self._received,
                "bytes": size,
                "topics": len(self._subscribed),
                "bag": str(self.writer.path),
                "recorded": ", ".join(sorted(self._subscribed)),
                "skipped": ", ".join(sorted(self._skipped)),
                "dropped": self.queue.dropped_total,
                "lost": self.queue.lost_total,
            },
        )

    # -- shutdown --------------------------------------------------------------------
    @property
    def received(self) -> int:
        return self._received

    def drain(self, executor: Executor) -> None:
        """Take what DDS already delivered (and what was in flight) before closing."""
        self._discovery_timer.cancel()
        start = time.monotonic()
        quiet = 0
        while time.monotonic() - start < DRAIN_MAX_S:
            before = self._received
            if time.monotonic() - start < DRAIN_GRACE_S:
                executor.spin_once(timeout_sec=0.02)
                continue
            executor.spin_once(timeout_sec=0.0)
            quiet = quiet + 1 if self._received == before else 0
            if quiet >= 5:
                break

    def close(self, reason: str) -> None:
        """run_node's last call: take what is in flight (not after an error), close the bag.

        A write failure (a full disk) ends with one line naming the file and the bytes written,
        and exit code 1; metadata.yaml then describes exactly the complete messages on disk."""
        if reason not in ("error", "write failure") and self.executor is not None:
            self.drain(self.executor)
        self.finish(reason)
        if self.failure is not None:
            print(f"{NODE_NAME}: {self.failure.one_line()}", file=sys.stderr, flush=True)
            self.exit_code = EXIT_WRITE_FAILED

    def finish(self, reason: str = "shutdown") -> dict[str, Any]:
        """Close the bag once (idempotent) and log what it holds."""
        if self._finished:
            assert self.metadata is not None
            return self.metadata
        self._finished = True
        self._health_timer.cancel()
        self.metadata = self.queue.close()
        self.failure = self.queue.failure
        if self.failure is not None:
            return self.metadata
        counts = ", ".join(f"{t}: {n}" for t, n in self.writer.topic_counts.items()) or "none"
        dropped = f"; DROPPED {self.queue.dropped_total} ({self.queue.dropped})" if self.queue.dropped else ""
        if self.queue.lost:
            dropped += f"; LOST in DDS {self.queue.lost_total} ({self.queue.lost})"
        self.get_logger().info(
            f"bag closed ({reason}): {self.writer.path}, "
            f"{self.metadata['message_count']} messages ({counts}){dropped}"
        )
        missing = [t for t in self.topics if t not in self._subscribed]
        if missing:
            self.get_logger().warning(f"never recorded (no publisher seen): {', '.join(missing)}")
        return self.metadata


def main(args: list[str] | None = None) -> int:
    """Entry point; returns the exit code (0 after a clean stop, 2 for bad parameters).

    The common run loop, with the classic executor: the drain at the end spins it with a zero
    timeout to take every sample already delivered.
    """
    return run_node(NODE_NAME, RecorderNode, args, executor_factory=SingleThreadedExecutor)


if __name__ == "__main__":
    sys.exit(main())
