"""A run's plan: the options checked once, the nodes' parameters and the params files
(the same files for ``baxter-ctc launch`` and ``ros2 launch``)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .. import msgbuild
from ..config import ConfigError, ExperimentConfig, load_experiment
from ..schema import to_dict
from .processes import (
    DDS_PROFILE,
    DEFAULT_TOPICS,
    MODES,
    NODES,
    PROFILE_TOPICS,
    REALTIME_PRIORITY,
    RECORDER_REALTIME_PRIORITY,
    ROBOT_STATE_REALTIME_PRIORITY,
    SIM_REALTIME_PRIORITY,
    write_params,
)


@dataclass
class LaunchPlan:
    """Everything the three params files say, derived once from the experiment and the options."""

    cfg: ExperimentConfig
    method: str
    mode: str
    duration: float
    T: float
    rate: float  # 0: the method's own 1/T
    bag_dir: Path
    launch_dir: Path
    viewer: bool = False
    profile: str = "default"
    namespace: str = ""  # e.g. /robot1: every node runs with __ns:=/robot1
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    robot_model: bool = True  # robot_state_node (/robot_description, /tf, desired path)

    @property
    def nodes(self) -> tuple[str, ...]:
        """The nodes this run starts, in start order."""
        return tuple(n for n in NODES if self.robot_model or n != "robot_state")


def plan_run(
    cfg: ExperimentConfig,
    method: str | None,
    bag_dir: str | Path,
    *,
    mode: str = "lockstep",
    duration: float | None = None,
    rate: float | None = None,
    viewer: bool = False,
    namespace: str = "",
) -> LaunchPlan:
    """Check the options and write nothing yet; errors are one line (ConfigError)."""
    method = method or cfg.method
    namespace = check_namespace(namespace)
    if mode not in MODES:
        raise ConfigError(f"--mode: expected one of {', '.join(MODES)}, got {mode!r}")
    params = cfg.method_params(method)
    if mode == "realtime" and method not in realtime_methods():
        raise ConfigError(
            f"--method: {method} does not run in realtime (realtime methods: {', '.join(realtime_methods())})"
        )
    if rate is not None and not (rate > 0 and np.isfinite(rate)):
        raise ConfigError(f"--rate: expected a rate > 0 Hz, got {rate}")
    T = 1.0 / rate if rate else float(params.T)
    if not 1e-4 <= T <= 1.0:
        raise ConfigError(f"--rate: {rate:g} Hz gives T = {T:g} s, outside [0.0001, 1] s")
    dt = cfg.sim.timestep
    if mode == "lockstep" and abs(T / dt - round(T / dt)) > 1e-6:
        raise ConfigError(
            f"--rate: T = {T:g} s is not a whole number of physics steps of {dt:g} s (needed in lockstep)"
        )
    dur = cfg.experiment.duration if duration is None else float(duration)
    if not dur > 0:
        raise ConfigError(f"--duration: expected a duration > 0 s, got {duration}")
    bag = Path(bag_dir).expanduser().resolve()
    if bag.exists() and (not bag.is_dir() or any(bag.iterdir())):
        raise ConfigError(f"--bag: {bag} exists and is not an empty directory")
    launch_dir = bag.parent / f"{bag.name}.launch"
    return LaunchPlan(
        cfg,
        method,
        mode,
        dur,
        T,
        float(rate or 0.0),
        bag,
        launch_dir,
        viewer,
        namespace=namespace,
        profile=cfg.sim.ros_profile,
    )


def check_namespace(namespace: str) -> str:
    """'' (the root) or an absolute ROS namespace without a trailing '/'."""
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace

    ns = (namespace or "").rstrip("/")
    if not ns:
        return ""
    try:
        validate_namespace(ns)
    except InvalidNamespaceException as exc:
        raise ConfigError(
            f"--namespace: {namespace!r} is not a namespace ({' '.join(str(exc).split())})"
        ) from None
    if not ns.startswith("/"):
        raise ConfigError(f"--namespace: expected an absolute namespace like /robot1, got {namespace!r}")
    return ns


def node_parameters(plan: LaunchPlan, experiment_file: Path) -> dict[str, dict[str, Any]]:
    """Parameters of the nodes for one run (sim, controller, recorder, robot_state)."""
    cfg, lockstep = plan.cfg, plan.mode == "lockstep"
    sim: dict[str, Any] = {
        "mode": plan.mode,
        "initial_joint_angles": [float(x) for x in cfg.initial_joint_angles],
        "urdf": cfg.robot.urdf or "",
        **to_dict(cfg.sim),  # the experiment's sim section: the same names in sim_node
        "control_period": float(plan.T) if lockstep else 0.002,
        # realtime: a state for every control period up to the physics rate (1 kHz: Baxter's
        # own joint loop), and never fewer than 500 per second
        "publish_rate": max(500.0, min(float(plan.rate), 1.0 / float(cfg.sim.timestep))),
        "command_timeout": 0.2,
        "realtime_priority": 0 if lockstep else SIM_REALTIME_PRIORITY,
        "profile": plan.profile,
        "viewer": bool(plan.viewer),
    }
    if cfg.robot.velocity_limits is not None:
        sim["velocity_limits"] = [float(x) for x in cfg.robot.velocity_limits]
    sim.update(plant_parameters(cfg))
    controller = {
        "experiment_file": str(experiment_file),
        "method": plan.method,
        "rate": float(plan.rate),
        "duration": float(plan.duration),
        "trigger": "joint_state" if lockstep else "timer",
        "realtime_priority": 0 if lockstep else REALTIME_PRIORITY,
        "use_sim_time": lockstep,
        "auto_start": False,  # the launcher starts it once the recorder listens
        "exit_on_finish": True,
    }
    recorder = {
        "bag_dir": str(plan.bag_dir),
        # relative: the namespace's; the robot model's topics only when robot_state_node runs
        "topics": [t.lstrip("/") for t in DEFAULT_TOPICS if plan.robot_model or t in DEFAULT_TOPICS[:2]],
        "all_controller_diagnostics": True,
        "realtime_priority": 0 if lockstep else RECORDER_REALTIME_PRIORITY,
        "use_sim_time": lockstep,
    }
    robot_state = {
        "urdf": cfg.robot.urdf or "",
        "experiment_file": str(experiment_file),  # for the desired-path marker
        "realtime_priority": 0 if lockstep else ROBOT_STATE_REALTIME_PRIORITY,
    }
    if plan.profile == "baxter":  # the real robot's interface end to end (config/real_baxter.yaml)
        js, cmd = (t.lstrip("/") for t in PROFILE_TOPICS["baxter"])
        controller.update(joint_states_topic=js, command_topic=cmd, command_format="baxter")
        recorder["topics"] = [js, cmd, *recorder["topics"][2:]]
        robot_state["joint_states_topic"] = js
    return {"sim": sim, "controller": controller, "recorder": recorder, "robot_state": robot_state}


def write_run_files(plan: LaunchPlan) -> dict[str, Path]:
    """The resolved experiment and each node's params file in ``plan.launch_dir``; node -> file."""
    plan.launch_dir.mkdir(parents=True, exist_ok=True)
    exp_file = plan.launch_dir / "experiment.yaml"
    exp_data = plan.cfg.to_dict()
    exp_data["method"] = plan.method
    exp_file.write_text(yaml.safe_dump(exp_data, sort_keys=False))
    plan.params = node_parameters(plan, exp_file)
    ns = plan.namespace
    return {
        n: write_params(plan.launch_dir / f"{n}.yaml", f"{ns}/{n}" if ns else n, plan.params[n])
        for n in plan.nodes
    }


@dataclass
class RosLaunchSetup:
    """What launch/baxter_ctc.launch.py starts: the files ``baxter-ctc launch`` would write."""

    plan: LaunchPlan
    experiment_path: Path  # the experiment file the name resolved to
    params_files: dict[str, Path]  # node -> params file, for the nodes to start
    environment: dict[str, str]  # extra variables for the nodes (tf2_msgs paths)


def ros_launch_setup(
    experiment: str,
    method: str = "",
    mode: str = "lockstep",
    record: bool = True,
    rate: float = 0.0,
    bag: str = "",
    duration: float = 0.0,
) -> RosLaunchSetup:
    """Plan a run for ``ros2 launch`` and write its files, exactly as :func:`run_launch` does.

    Differences, because ros2 launch has no start gate of ours in-process: without a recorder
    the controller starts on its own (``auto_start``); with one, :func:`start_gate_main` calls
    ``/controller/start`` once the recorder listens (the launch file runs it as a process).
    """
    from ..config import resolve_experiment

    path = resolve_experiment(experiment)
    cfg = load_experiment(path)
    if not bag:
        bag = f"bags/{cfg.experiment.name}_{time.strftime('%Y%m%d_%H%M%S')}"
    plan = plan_run(cfg, method or None, bag, mode=mode, rate=rate or None, duration=duration or None)
    files = write_run_files(plan)
    if not record:
        files.pop("recorder")
        plan.params["controller"]["auto_start"] = True
        files["controller"] = write_params(files["controller"], "controller", plan.params["controller"])
    # from this process's environment: additional_env replaces a variable, so keep its entries
    extra = msgbuild.interface_environment()
    if DDS_PROFILE.is_file() and "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ:
        extra["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(DDS_PROFILE)  # as `baxter-ctc launch` sets it
    return RosLaunchSetup(plan, path, files, extra)


def plant_parameters(cfg: ExperimentConfig) -> dict[str, Any]:
    """The sim node's plant parameters from the experiment's resolved `sim` section."""
    s = cfg.sim
    out: dict[str, Any] = {
        k: float(getattr(s, k))
        for k in (
            "command_delay",
            "state_delay",
            "state_rate",
            "position_noise",
            "velocity_noise",
            "quantisation",
            "servo_lag",
            "velocity_tolerance",
        )
    }
    out.update(plant=s.plant, seed=int(s.seed))
    return out


def realtime_methods() -> tuple[str, ...]:
    """The methods whose class says they run in realtime (``TrackingMethod.realtime``)."""
    from ..methods import registry

    return tuple(name for name, cls in registry().items() if cls.realtime)
