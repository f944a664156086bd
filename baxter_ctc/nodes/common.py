"""What the three nodes share: parameter errors, the run loop and stop flag, throttled logs, and
(sim_node and controller_node) the command formats.

Parameters are declared from schema classes by :mod:`baxter_ctc.nodes.parameters`.

Both nodes speak the same three velocity-command formats, so encoding (controller) and decoding
(sim) live side by side here and cannot drift apart:

* ``float64_multi_array``: std_msgs/Float64MultiArray, one value per joint in chain order (the
  ros2_control velocity-controller convention);
* ``joint_state``: sensor_msgs/JointState with ``name`` and ``velocity`` (any order, stamped);
* ``baxter``: baxter_core_msgs/JointCommand (mode VELOCITY_MODE = 2, ``names``, ``command``),
  the real robot's interface. baxter_core_msgs is not on PyPI, so it is imported only when this
  format is chosen.
"""

from __future__ import annotations

import gc
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from ..robot_state import PatchedMessage
from ..sim import CommandError
from .fastmsg import float64_multi_array_data, message_template, split_stamp

COMMAND_FORMATS = ("float64_multi_array", "joint_state", "baxter")
EXIT_BAD_PARAMETER = 2
BAXTER_VELOCITY_MODE = 2
SPIN_TIMEOUT_S = 0.05  # bounds the reaction time to a signal

#: Reliable, keep-last: lockstep must never lose a state or a command, and a reliable publisher
#: also matches best-effort subscribers (plot tools, rclpy's /clock subscription).
RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Reliable with a deep writer history, for the streams others record or measure (joint states
#: at up to 1 kHz, TF): a reader whose process stalls for up to 100 samples (a loaded machine, a
#: garbage collection) gets every sample once it catches up, instead of a silent gap. A reader's
#: own depth still bounds what it keeps, so a controller that wants only the newest state does.
STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Latched: a late subscriber (the recorder) still gets the one message.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def heard(publisher: Any) -> bool:
    """Whether a subscription is matched to ``publisher`` now; the per-period streams publish only then.

    Why: on these volatile topics a message sent with no reader matched reaches nobody, not even a
    reader that matches later, yet rclpy and the middleware still copy it into the writer's
    history. Measured here, a publish with no reader in a 1 kHz loop that sleeps between periods
    took 9 us median and 15 us mean (p99 85 us); the check takes 1.2 us. In the bench's realtime
    runs nothing reads the sim's ``/clock`` and ``~/applied_command``. Latched topics and the
    command are always published.
    """
    return publisher.get_subscription_count() > 0


class ParameterError(ValueError):
    """A parameter the node cannot start with; printed as one line that names it."""

    def __init__(self, name: str, problem: str, *, message: str | None = None) -> None:
        super().__init__(message or f"invalid parameter '{name}': {problem}")
        self.name = name


def one_line(text: Any) -> str:
    """Messages from rcl and rclpy span lines; a log line must not."""
    return " ".join(str(text).split())


# -- command formats ----------------------------------------------------------------------------
def import_joint_command() -> type:
    """baxter_core_msgs/JointCommand, or a one-line reason why it is missing."""
    try:
        from baxter_core_msgs.msg import JointCommand  # noqa: PLC0415 - lazy on purpose
    except ImportError as exc:
        raise ParameterError(
            "command_format",
            "",
            message=(f"command_format baxter needs baxter_core_msgs (not installed): {one_line(exc)}"),
        ) from None
    return JointCommand


def command_message_type(fmt: str) -> type:
    if fmt == "float64_multi_array":
        from std_msgs.msg import Float64MultiArray

        return Float64MultiArray
    if fmt == "joint_state":
        from sensor_msgs.msg import JointState

        return JointState
    if fmt == "baxter":
        return import_joint_command()
    raise ParameterError("command_format", f"expected one of {', '.join(COMMAND_FORMATS)}, got {fmt!r}")


class CommandCodec:
    """Velocity commands for a fixed list of joints, in one of the three formats."""

    def __init__(self, fmt: str, joint_names: Sequence[str]) -> None:
        self.fmt = fmt
        self.msg_type = command_message_type(fmt)
        self.joint_names = list(joint_names)
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        self.n = len(self.joint_names)
        self._template: PatchedMessage | None = None  # made on the first encode (publishers only)

    def encode(self, u: np.ndarray, stamp_ns: int = 0) -> bytes:
        """Serialized message for command ``u`` (chain order), stamped ``stamp_ns`` in the
        formats that carry a stamp. Bytes, patched into a template made once (:mod:`.fastmsg`):
        rclpy publishes them as they are. Callers check finiteness first."""
        if self._template is None:
            self._template = message_template(self._build, self.n, 2 if self.fmt == "joint_state" else 0)
        stamp = split_stamp(stamp_ns) if self.fmt == "joint_state" else ()
        return self._template.fill(np.asarray(u, dtype=float), np.asarray(stamp, dtype=np.uint32))

    def _build(self, values: list[float], stamp: list[int]) -> Any:
        msg = self.msg_type()
        if self.fmt == "float64_multi_array":
            msg.data = values
        elif self.fmt == "joint_state":
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
            msg.name = list(self.joint_names)
            msg.velocity = values
        else:
            msg.mode = BAXTER_VELOCITY_MODE
            msg.names = list(self.joint_names)
            msg.command = values
        return msg

    def _by_name(self, names: Sequence[str], values: Sequence[float], what: str) -> np.ndarray:
        names = list(names)
        if len(values) != len(names):
            raise CommandError(f"{what} has {len(names)} names but {len(values)} values")
        unknown = [n for n in names if n not in self._index]
        if unknown:
            raise CommandError(f"{what} names unknown joint(s) {', '.join(unknown)}")
        if len(set(names)) != len(names):
            raise CommandError(f"{what} names a joint twice")
        missing = [n for n in self.joint_names if n not in names]
        if missing:
            raise CommandError(f"{what} lacks joint(s) {', '.join(missing)}")
        out = np.empty(self.n)
        for name, v in zip(names, values):
            out[self._index[name]] = v
        return out

    def decode_bytes(self, raw: bytes) -> np.ndarray:
        """:meth:`decode` of a serialized message: a dimensionless Float64MultiArray is read in place
        (:func:`~.fastmsg.float64_multi_array_data`), anything else is decoded by rclpy first."""
        if self.fmt == "float64_multi_array":
            data = float64_multi_array_data(raw)
            if data is not None:
                return self._checked(data)
        try:
            msg = deserialize_message(raw, self.msg_type)
        except Exception as exc:  # noqa: BLE001 - whatever rclpy raises, the command is refused
            raise CommandError(
                f"command message does not decode as {self.msg_type.__name__}: {exc}"
            ) from None
        return self.decode(msg)

    def decode(self, msg: Any) -> np.ndarray:
        """Command in chain order; CommandError for anything unsafe or ambiguous."""
        if self.fmt == "float64_multi_array":
            return self._checked(np.asarray(msg.data, dtype=float))
        if self.fmt == "joint_state":
            u = self._by_name(msg.name, msg.velocity, "JointState command")
        else:
            if msg.mode != BAXTER_VELOCITY_MODE:
                raise CommandError(f"JointCommand mode {msg.mode} is not VELOCITY_MODE (2)")
            u = self._by_name(msg.names, msg.command, "JointCommand")
        return self._checked(u)

    def _checked(self, u: np.ndarray) -> np.ndarray:
        """u itself when it has the n values and all are finite; CommandError naming the culprit."""
        if u.shape != (self.n,):
            raise CommandError(f"velocity command has {u.size} values, expected {self.n}")
        if np.isfinite(u).all():
            return u
        bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(u))]
        raise CommandError(f"velocity command is not finite for {', '.join(bad)}")


# -- run loop -----------------------------------------------------------------------------------
class StopFlag:
    """Set by SIGINT/SIGTERM; the spin loop checks it, so callbacks never die mid-message."""

    def __init__(self) -> None:
        self.reason: str | None = None

    def __bool__(self) -> bool:
        return self.reason is not None


def make_executor() -> Any:
    """rclpy's EventsExecutor where available (BAXTER_CTC_EXECUTOR=single forces the classic one).

    Measured here (rclpy 7.1.6): a 1 kHz timer costs 7 % of a core with the EventsExecutor and
    24 % with SingleThreadedExecutor, which rebuilds its wait set in Python on every wake-up;
    the realtime sim (1 kHz physics ticks, 500 Hz states) went from 70 % to 20 %.
    """
    import os

    from rclpy.executors import SingleThreadedExecutor

    if os.environ.get("BAXTER_CTC_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


def run_node(
    name: str,
    factory: Callable[[], Any],
    args: list[str] | None = None,
    executor_factory: Callable[[], Any] = make_executor,
) -> int:
    """Init rclpy, build the node, spin until it is done or a signal arrives; return the exit code.

    The node may set ``done`` (bool), ``stop_reason`` (str), ``exit_code`` (int) and ``wake_pause_s``
    (a sleep after each executor wake-up, for a node that batches its work), and have a
    ``close(reason)`` that runs once at the end, also after an error (the recorder closes its
    bag there). Bad parameters give one line on stderr and exit code 2. rclpy's own signal
    handlers are replaced by a flag so that a node can finish what it is doing (the sim its
    physics step, the controller its hold commands, the recorder the messages in flight).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    argv = list(sys.argv if args is None else args)
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - e.g. an unparsable params file
        print(f"{name}: cannot start: {one_line(exc)}", file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETER
    stop = StopFlag()
    previous: dict[int, Any] = {}

    def on_signal(signum: int, _frame: Any) -> None:
        stop.reason = signal.Signals(signum).name

    for signum in (signal.SIGINT, signal.SIGTERM):
        previous[signum] = signal.signal(signum, on_signal)
    node = None
    closer = None
    try:
        try:
            node = factory()
        except ParameterError as exc:
            print(f"{name}: {one_line(exc)}", file=sys.stderr, flush=True)
            return EXIT_BAD_PARAMETER
        closer = getattr(node, "close", None)
        executor = executor_factory()
        executor.add_node(node)
        # Everything built so far (rclpy, MuJoCo, the model, the method) lives as long as the
        # node: out of the collector's sight, a full collection in a callback costs less.
        gc.collect()
        gc.freeze()
        pause = float(getattr(node, "wake_pause_s", 0.0))  # a node that prefers fewer wake-ups
        while not stop and not getattr(node, "done", False) and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
            if pause:
                time.sleep(pause)
        if closer is not None:
            closer, close = None, closer
            close(stop.reason or getattr(node, "stop_reason", None) or "done")
        return int(getattr(node, "exit_code", 0))
    finally:
        if closer is not None:  # an exception escaped the loop: still finish (e.g. the bag)
            closer("error")
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for signum, old in previous.items():
            signal.signal(signum, old)


def guarded(
    node: Any, callback: Callable[..., Any], on_error: Callable[[], None] | None = None
) -> Callable[..., Any]:
    """A callback whose unexpected exception stops the node with exit code 1.

    rclpy's EventsExecutor logs an exception raised in a callback and carries on, which would
    leave a controller running on after a bug; here the traceback is logged, ``on_error`` runs
    (the controller sends zero velocity), and the node ends with a one-line reason last on stderr.
    """
    import functools
    import traceback

    @functools.wraps(callback)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return callback(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - any bug must stop the node, loudly
            logger = node.get_logger()
            logger.error(traceback.format_exc())
            if on_error is not None:
                try:
                    on_error()
                except Exception:  # noqa: BLE001 - still stop
                    logger.error(traceback.format_exc())
            logger.fatal(
                f"stopping after an unexpected error in {callback.__name__}: "
                f"{type(exc).__name__}: {one_line(exc)}"
            )
            node.exit_code = 1
            node.done = True
            return None

    return wrapper


def error_kind(text: str) -> str:
    """A throttle key for an error message: its words without numbers and names.

    'velocity command has 6 values, expected 7' and '... has 8 values ...' are one kind, a NaN
    for right_s0 or for right_w1 another, so each kind is throttled on its own and a different
    error in the same second is still logged.
    """
    words: list[str] = []
    for w in text.split():
        w = "#" if any(c.isdigit() or c == "_" for c in w) else w
        if not (w == "#" and words and words[-1] == "#"):  # a list of names is one '#'
            words.append(w)
    return " ".join(words)


class Throttle:
    """At most one message per ``period`` seconds per key (wall clock), with a suppressed count."""

    def __init__(self, period: float = 1.0) -> None:
        self.period = period
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def __call__(self, key: str) -> int | None:
        """None to stay quiet, else how many were suppressed since the last message."""
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return None
        self._last[key] = now
        return self._suppressed.pop(key, 0)
