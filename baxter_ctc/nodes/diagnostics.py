"""/diagnostics for the three nodes: one DiagnosticStatus per node, twice a second.

rqt_runtime_monitor and the diagnostic aggregator read ``/diagnostics`` (global, as
diagnostic_updater publishes it); names read like diagnostic_updater's ``<node>: <task>``, here
``baxter_ctc controller: tracking``, with the namespace when there is one
(``baxter_ctc robot1/controller: tracking``), and every status carries the hardware id
``baxter_right_arm``. Each node supplies a ``report()`` that returns (level, message, values);
the values are strings, as DiagnosticStatus wants them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .common import guarded

TOPIC = "/diagnostics"
HARDWARE_ID = "baxter_right_arm"
PERIOD_S = 0.5  # 2 Hz, the top of the 1-2 Hz the aggregator expects
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

Report = Callable[[], "tuple[int, str, Mapping[str, Any]]"]


def status_name(node: Any, task: str) -> str:
    """``baxter_ctc <node>: <task>``, the node with its namespace when it has one."""
    ns = node.get_namespace().strip("/")
    who = f"{ns}/{node.get_name()}" if ns else node.get_name()
    return f"baxter_ctc {who}: {task}"


def make_status(name: str, level: int, message: str, values: Mapping[str, Any]) -> DiagnosticStatus:
    st = DiagnosticStatus(level=level, name=name, message=message, hardware_id=HARDWARE_ID)
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    return st


def status_values(status: Any) -> dict[str, str]:
    """The key/values of one DiagnosticStatus (rclpy's or a bag decoder's), the inverse of
    :func:`make_status`: what the start gate, the bench and the tests read from ~/status."""
    return {kv.key: kv.value for kv in status.values}


class Diagnostics:
    """Publishes ``report()`` on /diagnostics every PERIOD_S of steady (wall) time."""

    def __init__(self, node: Any, task: str, report: Report | None = None) -> None:
        """With ``report``, a steady timer publishes it; without, the node calls :meth:`publish`."""
        self.node = node
        self.name = status_name(node, task)
        self._report = report
        self._pub = node.create_publisher(DiagnosticArray, TOPIC, QOS)
        if report is not None:
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._timer = node.create_timer(PERIOD_S, guarded(node, self.publish), clock=steady)

    def status(self) -> DiagnosticStatus:
        assert self._report is not None
        level, message, values = self._report()
        return make_status(self.name, level, message, values)

    def publish(self, status: DiagnosticStatus | None = None) -> DiagnosticArray:
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = [self.status() if status is None else status]
        self._pub.publish(arr)
        return arr
