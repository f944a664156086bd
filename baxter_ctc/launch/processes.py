"""The launcher's node processes (started like ``ros2 run``, stopped in order), and the names and
numbers the launcher's parts share: nodes, topics, timeouts, realtime priorities."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .. import msgbuild
from ..model import share_dir

NODES = ("recorder", "sim", "controller", "robot_state")  # start order
EXECUTABLES = {
    "sim": "sim_node",
    "controller": "controller_node",
    "recorder": "recorder_node",
    "robot_state": "robot_state_node",
}
MODES = ("lockstep", "realtime")
DEFAULT_TOPICS = (
    "/joint_states",
    "/velocity_controller/commands",  # in the root namespace
    # robot_state_node's robot model, so that Foxglove and RViz show the arm from the bag
    "/tf",
    "/robot_description",
    "/desired_path",
)
TF_TOPIC = "/tf"
COMMAND_ECHO_TOPIC = "/controller/command"
SOLVE_TOPIC = "/controller/solve"
CONFIG_TOPIC = "/controller/config"
TRAJECTORY_CLOCK_TOPIC = "/controller/trajectory_clock"  # the controller's resumes after holds
STATUS_TOPIC = "/controller/status"
READY_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 15.0
#: SCHED_FIFO priorities in realtime runs: the controller over the sim, so that its timer pre-empts
#: the physics ticks, and the recorder below both (it must never delay a control period, but at
#: normal priority the two FIFO nodes starve it). Refused without CAP_SYS_NICE, with a warning.
#: Measured here at 500 Hz: none = 2-5 % of periods lost, jitter p99 1.1-1.9 ms; controller and sim
#: both at 50 = 0-2.2 % lost; controller 50 over sim 40 = 0-0.3 % lost, jitter p99 0.31-0.56 ms,
#: but the recorder's receipt of a command came up to 47 ms late (p99); recorder at 30: 5 ms.
REALTIME_PRIORITY = 50
SIM_REALTIME_PRIORITY = 40
RECORDER_REALTIME_PRIORITY = 30
#: robot_state_node (TF for viewers) below the recorder: it must never delay control or recording,
#: but at normal priority the FIFO nodes starve it and /tf falls behind the state rate.
ROBOT_STATE_REALTIME_PRIORITY = 20
#: joint-state and command topics of the sim node's profiles
PROFILE_TOPICS = {
    "default": DEFAULT_TOPICS[:2],
    "baxter": ("/robot/joint_states", "/robot/limb/right/joint_command"),
}


class LaunchError(RuntimeError):
    """A run that could not be completed; the message is one line and names the node."""


# == processes ===================================================================================
def node_command(node: str) -> list[str]:
    """How ``ros2 run baxter_ctc <node>`` would start it: the installed executable if there is one."""
    exe = EXECUTABLES[node]
    dirs = []
    script = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if script is not None and script.name in ("baxter-ctc", *EXECUTABLES.values()):
        dirs.append(script.resolve().parent)  # colcon install: lib/baxter_ctc/
    dirs.append(Path(sys.executable).parent)  # pip install into a venv: bin/
    for d in dirs:
        candidate = d / exe
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return [str(candidate)]
    return [sys.executable, "-m", f"baxter_ctc.nodes.{exe}"]


#: Fast DDS participant defaults for the nodes: announcements every 0.25 s, not 3 s
DDS_PROFILE = share_dir() / "config" / "fastdds.xml"


def ros_environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The nodes' environment: a domain of their own, discovery on this machine only."""
    env = dict(os.environ if base is None else base)
    if not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 101))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST":
        env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated, conflicts with the range
    if DDS_PROFILE.is_file():  # discovery within a fraction of a second (see the file)
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(DDS_PROFILE))
    root = str(Path(__file__).resolve().parents[2])
    parts = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if root not in parts:  # lets `python -m baxter_ctc.nodes.X` import this very package
        env["PYTHONPATH"] = os.pathsep.join([root, *parts])
    env.update(msgbuild.interface_environment(env))  # tf2_msgs built at bootstrap, if it was
    return env


def write_params(path: Path, node_name: str, params: Mapping[str, Any]) -> Path:
    """A ROS 2 params file: ``<node_name>: ros__parameters: {...}``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({node_name: {"ros__parameters": dict(params)}}, sort_keys=False))
    return path


@dataclass
class NodeProcess:
    """One node's process and the files its output goes to."""

    name: str
    popen: subprocess.Popen
    stdout_path: Path
    stderr_path: Path
    command: list[str] = field(default_factory=list)

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def last_stderr_line(self) -> str:
        try:
            lines = [ln.strip() for ln in self.stderr_path.read_text(errors="replace").splitlines()]
        except OSError:
            return ""
        lines = [ln for ln in lines if ln]
        return lines[-1] if lines else ""

    def signal(self, signum: int) -> None:
        if self.popen.poll() is None:
            try:
                self.popen.send_signal(signum)
            except ProcessLookupError:
                pass

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> int:
        """SIGINT, then SIGTERM, then SIGKILL; the exit code (negative for a kill)."""
        for signum, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.popen.poll() is not None:
                break
            self.signal(signum)
            try:
                self.popen.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        return self.popen.wait()


def start_node(
    node: str, params_file: Path, env: Mapping[str, str], log_dir: Path, extra_args: Sequence[str] = ()
) -> NodeProcess:
    """Start one node like ``ros2 run baxter_ctc <node> --ros-args --params-file FILE``."""
    log_dir.mkdir(parents=True, exist_ok=True)
    out, err = log_dir / f"{node}.stdout.log", log_dir / f"{node}.stderr.log"
    cmd = [*node_command(node), "--ros-args", "--params-file", str(params_file), *extra_args]
    with open(out, "wb") as fo, open(err, "wb") as fe:
        popen = subprocess.Popen(
            cmd, env=dict(env), stdout=fo, stderr=fe, stdin=subprocess.DEVNULL, start_new_session=True
        )  # our Ctrl-C must not reach it first
    return NodeProcess(node, popen, out, err, cmd)
