"""The recorder as a real process over real DDS, its bags read back from disk.

Each test runs ``python -m baxter_ctc.nodes.recorder_node --ros-args
--params-file ...`` in its own ROS domain (localhost discovery only) and
talks to it with an rclpy node inside the test process. Topic names carry the
test's pid so a stray process on the same domain cannot feed these bags.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml
from builtin_interfaces.msg import Time as TimeMsg
from mcap.reader import make_reader
from rclpy.context import Context
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from baxter_ctc import bag  # noqa: E402

TAG = f"t{os.getpid()}"
RATE_HZ = 200.0
PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def _domain_id(offset: int) -> int:
    """A domain per test (150..199), shifted by pid so parallel runs rarely collide."""
    return 150 + (os.getpid() + offset) % 50


def _child_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; conflicts with the range above
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    )
    return env


class Recorder:
    """The recorder subprocess, its params file and its log files."""

    def __init__(
        self, tmp_path: Path, domain_id: int, params: dict[str, Any], layout: str = "recorder"
    ) -> None:
        self.params_file = tmp_path / "recorder_params.yaml"
        self.params_file.write_text(yaml.safe_dump({layout: {"ros__parameters": params}}))
        self.stdout_path = tmp_path / "recorder.stdout"
        self.stderr_path = tmp_path / "recorder.stderr"
        self.bag_dir = Path(params["bag_dir"]) if "bag_dir" in params else None
        with open(self.stdout_path, "w") as out, open(self.stderr_path, "w") as err:
            self.proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "baxter_ctc.nodes.recorder_node",
                    "--ros-args",
                    "--params-file",
                    str(self.params_file),
                ],
                cwd=tmp_path,
                env=_child_env(domain_id),
                stdout=out,
                stderr=err,
            )

    def logs(self) -> str:
        return self.stdout_path.read_text() + self.stderr_path.read_text()

    def wait(self, timeout: float = 30.0) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"recorder did not exit in {timeout} s:\n{self.logs()}") from None

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


class Peer:
    """An rclpy node in the test process, on the recorder's domain."""

    def __init__(self, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(f"recorder_test_peer_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._matched: dict[str, int] = {}

    def publisher(self, msg_type: Any, topic: str, qos: QoSProfile = PUB_QOS) -> Any:
        def on_matched(info: Any, topic: str = topic) -> None:
            self._matched[topic] = info.current_count

        return self.node.create_publisher(
            msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(matched=on_matched)
        )

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.02)

    def wait_matched(self, topic: str, timeout: float = 20.0) -> None:
        """Until the recorder's subscription is matched at the DDS level (not just in the graph)."""
        self.spin_until(
            lambda: self._matched.get(topic, 0) >= 1, timeout, f"the recorder to subscribe to {topic}"
        )

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def peer_factory(monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[[int], Peer]]:
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # read by rcl at init
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    peers: list[Peer] = []

    def make(domain_id: int) -> Peer:
        peer = Peer(domain_id)
        peers.append(peer)
        return peer

    yield make
    for peer in peers:
        peer.close()


@pytest.fixture
def recorders() -> Iterator[list[Recorder]]:
    started: list[Recorder] = []
    yield started
    for recorder in started:
        recorder.kill()


def _joint_state(i: int) -> JointState:
    msg = JointState(name=[f"{TAG}:{i}"], position=[float(i)], velocity=[0.0])
    msg.header.frame_id = "base"
    return msg


def _seq(msg: Any) -> int:
    tag, number = msg.name[0].split(":")
    assert tag == TAG, f"message from another test run: {msg.name}"
    return int(number)


def _publish_paced(
    publisher: Any,
    first: int,
    count: int,
    on_each: Callable[[int], None] | None = None,
    make: Callable[[int], Any] = _joint_state,
) -> list[float]:
    """Publish ``count`` messages at RATE_HZ; returns each one's wall time."""
    period = 1.0 / RATE_HZ
    start = time.monotonic()
    stamps = []
    for k in range(count):
        target = start + k * period
        delay = target - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        publisher.publish(make(first + k))
        stamps.append(time.monotonic())
        if on_each is not None:
            on_each(first + k)
    return stamps


def _wait_for_file_count(mcap_path: Path, topic: str, count: int, timeout: float) -> None:
    """Poll the bag on disk while the recorder runs: proves the periodic flush."""
    deadline = time.monotonic() + timeout
    seen = 0
    while time.monotonic() < deadline:
        if mcap_path.exists():
            seen = bag.count_messages(mcap_path).get(topic, 0)
            if seen >= count:
                return
        time.sleep(0.05)
    raise AssertionError(f"only {seen}/{count} messages of {topic} reached {mcap_path}")


def _recording(
    tmp_path: Path,
    peer_factory: Callable[[int], Peer],
    recorders: list[Recorder],
    offset: int,
    name: str,
    **params: Any,
) -> tuple[str, Path, Peer, Any, Recorder]:
    """A peer publishing JointState on the test topic and a recorder of that topic, matched."""
    domain = _domain_id(offset)
    topic = f"/{TAG}/joint_states"
    bag_dir = tmp_path / name
    peer = peer_factory(domain)
    pub = peer.publisher(JointState, topic)
    recorder = Recorder(
        tmp_path,
        domain,
        {"bag_dir": str(bag_dir), "topics": [topic], "all_controller_diagnostics": False, **params},
    )
    recorders.append(recorder)
    peer.wait_matched(topic)
    return topic, bag_dir, peer, pub, recorder


def _assert_bag_consistent(contents: bag.BagContents) -> None:
    """metadata.yaml, the MCAP statistics and the messages really in the file agree."""
    assert contents.complete
    assert contents.profile == "ros2"
    actual = contents.message_counts()
    assert contents.metadata is not None and contents.metadata["version"] == 9
    assert contents.metadata_counts() == actual
    assert bag.mcap_message_counts(contents.mcap_path) == actual
    assert contents.metadata["message_count"] == sum(actual.values())
    assert contents.statistics is not None
    assert contents.statistics.message_count == sum(actual.values())


@pytest.mark.timeout(120)
def test_sigint_mid_stream_keeps_every_message_before_the_signal(
    tmp_path: Path, peer_factory: Callable[[int], Peer], recorders: list[Recorder]
) -> None:
    domain = _domain_id(0)
    js_topic = f"/{TAG}/joint_states"
    diag_prefix = f"/{TAG}_controller/"
    diag_topic = diag_prefix + "tracking_error"
    bag_dir = tmp_path / "bags" / "mid_stream"
    peer = peer_factory(domain)
    js_pub = peer.publisher(JointState, js_topic)
    wall_start = time.time_ns()
    recorder = Recorder(
        tmp_path,
        domain,
        {
            "bag_dir": str(bag_dir),
            "topics": [js_topic],
            "compression": "zstd",
            "all_controller_diagnostics": True,
            "controller_diagnostics_prefix": diag_prefix,
            "flush_period_s": 0.1,
        },
        layout="/**",
    )
    recorders.append(recorder)
    peer.wait_matched(js_topic)

    # A diagnostics topic that appears only after the recorder started.
    diag_pub = peer.publisher(Float64MultiArray, diag_topic)
    peer.wait_matched(diag_topic)

    diag_sent: list[tuple[int, float]] = []

    def also_diag(i: int) -> None:
        if i % 4 == 0:
            diag_pub.publish(Float64MultiArray(data=[float(len(diag_sent))]))
            diag_sent.append((len(diag_sent), time.monotonic()))

    n_first = 200
    _publish_paced(js_pub, 0, n_first, also_diag)
    mcap_path = bag_dir / "mid_stream_0.mcap"
    _wait_for_file_count(mcap_path, js_topic, n_first, timeout=10.0)  # acknowledged on disk

    # Keep publishing at 200 Hz and interrupt the recorder in the middle of it.
    sent_at: list[float] = []
    signal_time: list[float] = []

    def interrupt(i: int) -> None:
        sent_at.append(time.monotonic())
        also_diag(i)
        if i == n_first + 100:
            recorder.proc.send_signal(signal.SIGINT)
            signal_time.append(time.monotonic())

    next_seq = n_first
    while recorder.proc.poll() is None and next_seq < n_first + 1000:
        _publish_paced(js_pub, next_seq, 20, interrupt)
        next_seq += 20
    assert recorder.wait() == 0, recorder.logs()
    wall_end = time.time_ns()

    contents = bag.read_bag(bag_dir)
    _assert_bag_consistent(contents)
    seqs = [_seq(m) for _, m in contents.messages[js_topic]]
    assert seqs == list(range(len(seqs))), "gap or reordering in the recorded stream"
    # Everything published well before the signal (200 ms on localhost) is in the bag.
    t_signal = signal_time[0]
    before_signal = n_first + sum(1 for t in sent_at if t < t_signal - 0.2)
    assert len(seqs) >= before_signal, (len(seqs), before_signal, recorder.logs())
    assert len(seqs) <= next_seq

    diag = [int(m.data[0]) for _, m in contents.messages[diag_topic]]
    assert diag == list(range(len(diag)))
    assert len(diag) >= sum(1 for _, t in diag_sent if t < t_signal - 0.2)

    # Log times are wall-clock receive times (use_sim_time is false).
    log_times = [t for t, _ in contents.messages[js_topic]]
    assert wall_start <= log_times[0] <= log_times[-1] <= wall_end
    assert contents.metadata["custom_data"]["baxter_ctc.recorder.log_time_clock"] == "system_time"
    topic_meta = {
        t["topic_metadata"]["name"]: t["topic_metadata"]
        for t in contents.metadata["topics_with_message_count"]
    }
    assert topic_meta[js_topic]["type"] == "sensor_msgs/msg/JointState"
    assert topic_meta[diag_topic]["type"] == "std_msgs/msg/Float64MultiArray"
    offered = topic_meta[js_topic]["offered_qos_profiles"]
    assert len(offered) == 1
    assert offered[0]["reliability"] == "reliable" and offered[0]["durability"] == "volatile"
    assert topic_meta[js_topic]["type_description_hash"].startswith("RIHS01_")
    assert bag.qos_profiles_from_yaml(contents.topics[js_topic].offered_qos_profiles) == offered
    with open(mcap_path, "rb") as stream:
        chunk_compressions = {c.compression for c in make_reader(stream).get_summary().chunk_indexes}
    assert chunk_compressions == {"zstd"}


@pytest.mark.timeout(120)
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_after_a_burst_records_all_of_it(
    tmp_path: Path, peer_factory: Callable[[int], Peer], recorders: list[Recorder], signum: int
) -> None:
    # A flush period longer than the test: the bag's content must come from close().
    topic, bag_dir, peer, pub, recorder = _recording(
        tmp_path, peer_factory, recorders, 1 if signum == signal.SIGINT else 2, "burst", flush_period_s=60.0
    )
    n = 300
    _publish_paced(pub, 0, n)
    time.sleep(0.3)  # the recorder has had time to take them off the wire
    recorder.proc.send_signal(signum)
    assert recorder.wait() == 0, recorder.logs()

    contents = bag.read_bag(bag_dir)
    _assert_bag_consistent(contents)
    assert [_seq(m) for _, m in contents.messages[topic]] == list(range(n))
    assert contents.metadata_counts() == {topic: n}
    assert signal.Signals(signum).name in recorder.logs()


@pytest.mark.timeout(120)
def test_messages_dds_gave_up_on_are_counted_not_silent(
    tmp_path: Path, peer_factory: Callable[[int], Peer], recorders: list[Recorder]
) -> None:
    """A recorder that stops (SIGSTOP) while more is published than the transport buffers and a
    shallow publisher history hold loses messages inside DDS, before any callback; the middleware's message-lost event counts them,
    the log warns and metadata.yaml says how many, so that bag + lost = what was published."""
    domain = _domain_id(5)
    topic = f"/{TAG}/shallow"
    bag_dir = tmp_path / "shallow"
    peer = peer_factory(domain)
    shallow = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=5,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    pub = peer.publisher(JointState, topic, shallow)
    recorder = Recorder(
        tmp_path, domain, {"bag_dir": str(bag_dir), "topics": [topic], "all_controller_diagnostics": False}
    )
    recorders.append(recorder)
    peer.wait_matched(topic)
    _publish_paced(pub, 0, 50)
    recorder.proc.send_signal(signal.SIGSTOP)
    try:  # 3000 messages of 1 kB at once: more than the transport's buffers and the history of 5
        for i in range(50, 3050):
            msg = _joint_state(i)
            msg.velocity = [0.0] * 128
            pub.publish(msg)
        time.sleep(0.5)
    finally:
        recorder.proc.send_signal(signal.SIGCONT)
    _publish_paced(pub, 3050, 50)
    time.sleep(1.0)
    recorder.proc.send_signal(signal.SIGINT)
    assert recorder.wait() == 0, recorder.logs()

    contents = bag.read_bag(bag_dir)
    recorded = len(contents.messages.get(topic, []))
    custom = contents.metadata.get("custom_data") or {}
    lost_text = custom.get("baxter_ctc.recorder.lost", "")
    assert lost_text.startswith(f"{topic}="), (custom, recorder.logs()[-3000:])
    lost = int(lost_text.rpartition("=")[2])
    assert lost > 0 and recorded + lost == 3100, (recorded, lost)
    assert "lost" in recorder.logs() and "counted in the bag's metadata" in recorder.logs()
    seqs = [_seq(m) for _, m in contents.messages[topic]]
    # which ones were lost is the transport's business (some before the stop, too); the order is
    # kept, and everything published after the recorder resumed is in the bag
    assert seqs == sorted(seqs)
    assert seqs[-50:] == list(range(3050, 3100)), (seqs[-60:], recorded, lost)


@pytest.mark.timeout(120)
def test_stop_service_closes_the_bag_and_exits_zero(
    tmp_path: Path, peer_factory: Callable[[int], Peer], recorders: list[Recorder]
) -> None:
    topic, bag_dir, peer, pub, recorder = _recording(tmp_path, peer_factory, recorders, 3, "stopped")
    n = 120
    _publish_paced(pub, 0, n)
    time.sleep(0.3)

    client = peer.node.create_client(Trigger, "/recorder/stop")
    peer.spin_until(client.service_is_ready, 20.0, "the ~/stop service")
    future = client.call_async(Trigger.Request())
    peer.spin_until(future.done, 20.0, "the ~/stop response")
    response = future.result()
    assert response is not None and response.success, response
    assert recorder.wait() == 0, recorder.logs()

    contents = bag.read_bag(bag_dir)
    _assert_bag_consistent(contents)
    assert [_seq(m) for _, m in contents.messages[topic]] == list(range(n))


@pytest.mark.timeout(120)
def test_use_sim_time_logs_sim_time_and_matches_best_effort_clock(
    tmp_path: Path, peer_factory: Callable[[int], Peer], recorders: list[Recorder]
) -> None:
    domain = _domain_id(6)
    topic = f"/{TAG}/joint_states"
    bag_dir = tmp_path / "sim"
    peer = peer_factory(domain)
    pub = peer.publisher(JointState, topic)
    matched: list[int] = []
    clock_pub = peer.node.create_publisher(
        Clock,
        "/clock",
        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
        event_callbacks=PublisherEventCallbacks(matched=lambda info: matched.append(info.current_count)),
    )
    sim_start_ns = 1_000 * 10**9
    ticks = [0]

    def tick(_: int = 0) -> None:
        ticks[0] += 1
        now = sim_start_ns + ticks[0] * 5_000_000  # 5 ms of sim time per tick
        clock_pub.publish(Clock(clock=TimeMsg(sec=now // 10**9, nanosec=now % 10**9)))

    recorder = Recorder(
        tmp_path,
        domain,
        {
            "bag_dir": str(bag_dir),
            "topics": [topic, "/clock"],
            "all_controller_diagnostics": False,
            "use_sim_time": True,
        },
    )
    recorders.append(recorder)
    peer.wait_matched(topic)
    # the recorder's time source and its /clock recording both subscribe
    peer.spin_until(lambda: bool(matched) and matched[-1] >= 2, 20.0, "/clock subscribers")
    for _ in range(40):  # let the recorder's clock start before the data
        tick()
        time.sleep(0.005)
    n = 100
    _publish_paced(pub, 0, n, tick)
    time.sleep(0.3)
    recorder.proc.send_signal(signal.SIGINT)
    assert recorder.wait() == 0, recorder.logs()

    contents = bag.read_bag(bag_dir)
    _assert_bag_consistent(contents)
    assert [_seq(m) for _, m in contents.messages[topic]] == list(range(n))
    sim_end_ns = sim_start_ns + ticks[0] * 5_000_000
    log_times = [t for t, _ in contents.messages[topic]]
    assert all(sim_start_ns <= t <= sim_end_ns for t in log_times), (log_times[:3], sim_end_ns)
    assert contents.metadata["custom_data"]["baxter_ctc.recorder.log_time_clock"] == "ros_sim_time"
    clock_meta = next(
        t["topic_metadata"]
        for t in contents.metadata["topics_with_message_count"]
        if t["topic_metadata"]["name"] == "/clock"
    )
    assert clock_meta["type"] == "rosgraph_msgs/msg/Clock"
    assert [p["reliability"] for p in clock_meta["offered_qos_profiles"]] == ["best_effort"]
    assert len(contents.messages["/clock"]) > 0  # a best-effort publisher was matched


@pytest.mark.timeout(120)
def test_sigkill_loses_at_most_the_unflushed_tail(
    tmp_path: Path, peer_factory: Callable[[int], Peer], recorders: list[Recorder]
) -> None:
    topic, bag_dir, peer, pub, recorder = _recording(
        tmp_path, peer_factory, recorders, 4, "killed", flush_period_s=0.1
    )
    _publish_paced(pub, 0, 200)
    mcap_path = bag_dir / "killed_0.mcap"
    _wait_for_file_count(mcap_path, topic, 200, timeout=10.0)
    _publish_paced(pub, 200, 37)  # an unflushed tail, probably
    recorder.proc.send_signal(signal.SIGKILL)
    assert recorder.wait() == -signal.SIGKILL
    assert not (bag_dir / "metadata.yaml").exists()

    meta = bag.recover_bag(bag_dir)
    contents = bag.read_bag(bag_dir)
    _assert_bag_consistent(contents)
    seqs = [_seq(m) for _, m in contents.messages[topic]]
    assert seqs == list(range(len(seqs)))
    assert 200 <= len(seqs) <= 237
    assert meta["message_count"] == len(seqs)


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    "name, value",
    [
        ("compression", "lz4"),
        ("topics", 5),
        ("flush_period_s", -1.0),
        ("topics", ["joint states"]),  # relative names are fine; a space is not
        ("flush_period_s", 1e9),
        ("realtime_priority", 150),
    ],
)
def test_bad_parameter_exits_nonzero_naming_it(tmp_path: Path, name: str, value: Any) -> None:
    bag_dir = tmp_path / "never"
    recorder = Recorder(tmp_path, _domain_id(5), {"bag_dir": str(bag_dir), name: value})
    code = recorder.wait()
    stderr = recorder.stderr_path.read_text().strip()
    assert code != 0
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert f"'{name}'" in lines[0]
    assert not bag_dir.exists()
