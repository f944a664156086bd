"""The experiment configuration: one schema for experiment YAML, ``--set`` overrides and ROS parameters.

An experiment file describes the initial joint angles, the desired trajectory, the constraints,
the manipulability settings, the settings of each method and the sim. :func:`load_experiment`
validates it once; every consumer (batch runner, controller node, sim node, tests) then works from
the resulting :class:`ExperimentConfig`.

The sections and the experiment are here, with reading files (``extends``, ``set``, ``--set``)
and the schema's Markdown tables; the flat ROS-parameter form of an experiment is
:mod:`baxter_ctc.config_flat` (``flatten`` and ``unflatten`` are re-exported here).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .config_flat import _parse_scalar, flatten, unflatten  # noqa: F401  (re-exported)
from .methods.base import METHOD_SETTINGS, method_names
from .model import RIGHT_ARM_JOINTS, share_dir
from .schema import REQUIRED, Annotated, ConfigError, Each, build, describe, setting, to_dict
from .sim import SimPhysics
from .trajectories import SIGNALS, TRAJECTORIES, Thesis49
from .tuning import TuningSection

__all__ = [
    "ConfigError",
    "ExperimentConfig",
    "load_experiment",
    "experiment_from_dict",
    "apply_overrides",
    "flatten",
    "unflatten",
    "experiments_dir",
    "schema_markdown",
]

THESIS_Q0 = [math.pi / 6, -math.pi / 6, math.pi / 3, math.pi / 4, -math.pi / 3, math.pi / 4, 0.0]


@dataclass
class ExperimentSection:
    name: str = setting("experiment", doc="name used in reports and output folders")
    duration: float = setting(40.0, doc="length of the desired trajectory", unit="s", lo=0.0, lo_open=True)


@dataclass
class RobotSection:
    urdf: str | None = setting(None, doc="URDF path; null for the packaged models/baxter.urdf")
    end_effector: str = setting("right_gripper", doc="link tracked as F_e")
    joint_names: list[str] = setting(list(RIGHT_ARM_JOINTS), doc="the arm's joints in chain order", length=7)
    velocity_limits: list[float] | None = setting(
        None,
        doc="joint speed limits; null for the URDF's (2.0 shoulder/elbow, 4.0 wrist)",
        unit="rad/s",
        lo=0.0,
        lo_open=True,
        length=7,
    )
    joint_limit_margin: float = setting(
        0.005,
        doc="the methods plan within [lower + margin, upper - margin]; the sim and the robot "
        "enforce the true range, so servo lag cannot carry a joint past it",
        unit="rad",
        lo=0.0,
        hi=0.2,
    )
    # Runtime safety (issue 10): the command-rate limiter of baxter_ctc.controller.
    max_acceleration: list[float] | None = setting(
        [10.0, 10.0, 10.0, 10.0, 20.0, 20.0, 20.0],
        doc="largest change of the velocity command per "
        "second, per joint (start-up, resume and always; stops are immediate): 0.2 s from rest to "
        "the speed limit; the shipped experiments need at most 2.5; null switches it off",
        unit="rad/s^2",
        lo=0.0,
        lo_open=True,
        length=7,
    )


@dataclass
class ConstraintCommon:
    """Settings every constraint type has; a type's section adds its own (``type`` selects it)."""

    name: str = setting("c0", doc="label in diagnostics and reports")
    type: str = setting(
        "holonomic",
        doc="constraint type: holonomic (D V_c = v_d on a point of the "
        "arm) or another registered one (baxter_ctc.constraint_types)",
    )
    v_d: Any = setting(
        0.0,
        doc="desired constraint velocity: a number, a list (one per row) or "
        "{type: sinusoid, amplitude, omega, phase, offset}",
        unit="m/s or rad/s",
    )
    feedback_gain: float = setting(
        0.0, doc="k_c: position-level feedback on the drift (0 = thesis)", unit="1/s", lo=0.0, live=True
    )


@dataclass
class ConstraintSection(ConstraintCommon):
    """One holonomic constraint D V_c = v_d(t) on F_c (Section 2.4), the default ``type``."""

    link: int = setting(4, doc="b: F_c rides on link F_b (1-based joint index)", lo=1, hi=7)
    offset: list[float] = setting(
        [0.05, 0.0, 0.0], doc="r_bc, offset of F_c from F_b in F_b", unit="m", length=3
    )
    D: list[list[float]] = setting(
        [[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]], doc="rows: unit directions [displacement | rotation] of F_c"
    )
    frame: str = setting(
        "body", doc="axes D is written in: F_c itself (body) or F0 (world)", choices=("body", "world")
    )


def constraint_sections(items: Sequence[Any]) -> list[Any]:
    """Each constraint's mapping validated against the section of its ``type``."""
    from .constraints import constraint_section

    return [constraint_section(c, f"constraints[{i}]") for i, c in enumerate(items)]


@dataclass
class ManipulabilitySection:
    link: int | None = setting(None, doc="b for w_b; null: the first constraint's link, else 4", lo=1, hi=7)
    selection: str = setting(
        "position", doc="S: position rows only, or the full pose", choices=("position", "pose")
    )
    ramp_time: float = setting(
        0.0,
        doc="soft start: the weight of the secondary objective (manipulability and joint-limit "
        "terms) rises linearly from T / ramp_time at the first period to 1 at ramp_time, so the "
        "null-space motion does not start as a velocity step from rest; 0: full weight at once",
        unit="s",
        lo=0.0,
        hi=60.0,
    )


@dataclass
class SimSection(SimPhysics):
    """The experiment's ``sim:``: the sim's physics (declared by :class:`~baxter_ctc.sim.SimPhysics`),
    the plant's imperfections and the ROS profile."""

    # The real arm's imperfections (baxter_ctc.plant); null takes the value of the `plant` preset.
    plant: str = setting(
        "ideal",
        doc="preset of the imperfections below: ideal (all off) or realistic "
        "(Baxter through the ROS 1 bridge; README, Realistic plant)",
        choices=("ideal", "realistic"),
    )
    command_delay: float | None = setting(
        None, doc="transport delay of each command; null: the preset's", unit="s", lo=0.0, hi=1.0
    )
    state_delay: float | None = setting(
        None,
        doc="transport delay of each joint state (its stamp is the measurement time); null: the preset's",
        unit="s",
        lo=0.0,
        hi=1.0,
    )
    state_rate: float | None = setting(
        None,
        doc="joint states per second (0: the present state at every control period); null: the preset's",
        unit="Hz",
        lo=0.0,
        hi=1e4,
    )
    position_noise: float | None = setting(
        None,
        doc="standard deviation of the Gaussian angle noise; null: the preset's",
        unit="rad",
        lo=0.0,
        hi=0.1,
    )
    velocity_noise: float | None = setting(
        None,
        doc="standard deviation of the Gaussian speed noise; null: the preset's",
        unit="rad/s",
        lo=0.0,
        hi=1.0,
    )
    quantisation: float | None = setting(
        None,
        doc="encoder step of the angle readings (0: none); null: the preset's",
        unit="rad",
        lo=0.0,
        hi=0.1,
    )
    servo_lag: float | None = setting(
        None,
        doc="time constant of a first-order lag of each servo's speed tracking (0: none); null: the preset's",
        unit="s",
        lo=0.0,
        hi=1.0,
    )
    seed: int = setting(
        0, doc="seed of the sensor noise: equal seeds give identical runs", lo=0, hi=2**31 - 1
    )
    ros_profile: str = setting(
        "default",
        doc="`baxter-ctc launch`: the ROS interface of the sim and controller "
        "(baxter: the real robot's topics and JointCommand)",
        choices=("default", "baxter"),
    )

    def __post_init__(self) -> None:
        from .plant import PRESETS, steps_of

        for key, value in PRESETS[self.plant].items():
            if getattr(self, key) is None:
                setattr(self, key, value)
        periods = {
            "command_delay": self.command_delay,
            "state_delay": self.state_delay,
            "state_rate (its period)": 1.0 / self.state_rate if self.state_rate else 0.0,
        }
        for key, seconds in periods.items():
            try:  # the plant counts whole physics steps
                steps_of(seconds, self.timestep, f"sim.{key}")
            except ValueError as exc:
                raise ConfigError(str(exc)) from None


def _delay_compensation(value: Any) -> str | float:
    """off | auto | a delay in seconds (0 .. 1); anything else is a one-line error."""
    if isinstance(value, bool):  # YAML 1.1 reads a bare off / on as a boolean
        return "auto" if value else "off"
    if isinstance(value, str) and value in ("off", "auto"):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= float(value) <= 1.0:
        raise ConfigError(f"delay_compensation: expected off, auto or seconds in [0, 1], got {value!r}")
    return float(value)


@dataclass
class ExperimentConfig:
    """A validated experiment."""

    experiment: ExperimentSection = field(default_factory=ExperimentSection)
    robot: RobotSection = field(default_factory=RobotSection)
    initial_joint_angles: list[float] = setting(
        list(THESIS_Q0), doc="theta(0), chain order", unit="rad", length=7
    )
    trajectory: Annotated[Any, TRAJECTORIES] = setting(
        Thesis49.Params(),
        doc="desired trajectory: {type, params...}, relative to p(0) = FK(theta(0)); the types' tables below",
    )
    constraints: list[Any] = setting(
        [],
        doc="constraints (none, one or several), each a section of its "
        "type (default holonomic; see the constraint tables)",
    )
    manipulability: ManipulabilitySection = field(default_factory=ManipulabilitySection)
    method: str = setting(
        "kc", doc="method used unless the command line says otherwise", choices=method_names
    )
    methods: Annotated[dict, Each(METHOD_SETTINGS)] = setting(
        {}, doc="settings per method (see the method tables)"
    )
    tuning: TuningSection = field(default_factory=TuningSection)
    sim: SimSection = field(default_factory=SimSection)
    delay_compensation: Any = setting(
        "off",
        doc="predict the joint angles at the time the command acts "
        "(Smith predictor over the commands issued since the state's stamp): off, "
        "auto (the state's age plus sim.command_delay, through sim.servo_lag) or "
        "the command delay in seconds; with a command delay d_c the controller also "
        "starts ceil(d_c / T) periods before t = 0, so its first command acts at t = 0",
        unit="s",
    )
    catch_up_acceleration: float = setting(
        10.0,
        doc="a_c: after a stall or a hold the tracking feedback asks for no more than the arm "
        "can be given: a closed form (KC, DLS) for the braking speed sqrt(2 a_c |e_p|), from "
        "which a_c stops the arm within the error; an optimiser (QP, SQP) for the speed a_c "
        "gives in one period. Smaller errors are fed back as they are: below 2 a_c T^2 or "
        "a_c T^2 (50 or 25 mm at the thesis' T = 0.05 s, 20 or 10 um at 1 kHz); 0: no cap",
        unit="m/s^2",
        lo=0.0,
        hi=1000.0,
    )
    servo_feedforward: float = setting(
        0.0,
        doc="gain g of the servo feed-forward u = v + g K_v^-1 M(theta) (v - v_prev) / T, "
        "with K_v = sim.kv and M the arm's inertia plus sim.armature, so the velocity servos "
        "reach the planned speed instead of lagging it (1: the model's; 0: off, as for a "
        "plant whose servos are not modelled)",
        lo=0.0,
        hi=2.0,
    )
    state_filter_time: float = setting(
        0.0,
        doc="time constant of the low-pass on the correction between the "
        "measured angles and the predictor's model (0: none); shields the "
        "command from encoder noise",
        unit="s",
        lo=0.0,
        hi=1.0,
    )
    anchor_rest_time: float = setting(
        1.0,
        doc="the trajectory starts at FK of the mean of the joint states read over this "
        "window before the start, the arm standing still (0: the first state alone); "
        "averages out encoder noise (the batch rests only through a non-ideal plant)",
        unit="s",
        lo=0.0,
        hi=10.0,
    )

    def __post_init__(self) -> None:
        self.delay_compensation = _delay_compensation(self.delay_compensation)
        self.constraints = constraint_sections(self.constraints)
        names = [c.name for c in self.constraints]
        if len(set(names)) != len(names):
            raise ConfigError(f"constraints: names must be unique, got {names}")

    def method_params(self, name: str | None = None):
        name = name or self.method
        if name not in self.methods:
            raise ConfigError(f"method: expected one of {', '.join(sorted(self.methods))}, got {name!r}")
        return self.methods[name]

    def to_dict(self) -> dict:
        return to_dict(self)


def experiments_dir() -> Path:
    return share_dir() / "config" / "experiments"


def resolve_experiment(path_or_name: str | Path) -> Path:
    """A path, or the name of a packaged experiment (``scleronomic`` -> config/experiments/scleronomic.yaml)."""
    p = Path(path_or_name)
    if p.is_file():
        return p
    candidate = experiments_dir() / f"{p.stem if p.suffix else p.name}.yaml"
    if candidate.is_file():
        return candidate
    raise ConfigError(
        f"experiment: no file {str(path_or_name)!r} (packaged: "
        + ", ".join(sorted(x.stem for x in experiments_dir().glob("*.yaml")))
        + ")"
    )


def apply_overrides(data: dict, overrides: Sequence[str] | Mapping[str, Any]) -> dict:
    """Apply ``key.sub=value`` overrides (values parsed as YAML) to a raw experiment mapping.

    ``constraints.0.feedback_gain=5`` addresses list items by index; ``methods.sqp.alpha=0.5``
    creates the method's mapping if the file has none.
    """
    out = copy.deepcopy(data)
    items = overrides.items() if isinstance(overrides, Mapping) else []
    if not isinstance(overrides, Mapping):
        parsed = []
        for item in overrides:
            if "=" not in item:
                raise ConfigError(f"--set {item!r}: expected key=value")
            k, v = item.split("=", 1)
            parsed.append((k.strip(), _parse_scalar(v)))
        items = parsed
    for key, value in items:
        parts = key.split(".")
        node: Any = out
        for i, part in enumerate(parts[:-1]):
            nxt = parts[i + 1]
            if isinstance(node, list):
                try:
                    node = node[int(part)]
                except (ValueError, IndexError):
                    raise ConfigError(f"{key}: no list item {part!r}") from None
                continue
            if part not in node or node[part] is None:
                node[part] = [] if nxt.isdigit() else {}
            node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            try:
                if last.isdigit() and int(last) == len(node):
                    node.append(value)  # key.N = value with N the list's length appends
                    continue
                node[int(last)] = value
            except (ValueError, IndexError):
                raise ConfigError(f"{key}: no list item {last!r}") from None
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ConfigError(f"{key}: cannot set inside a {type(node).__name__}")
    return out


def experiment_from_dict(
    data: Mapping[str, Any] | None, overrides: Sequence[str] | Mapping[str, Any] = ()
) -> ExperimentConfig:
    raw = apply_overrides(dict(data or {}), overrides)
    return build(ExperimentConfig, raw)


def read_yaml(path: str | Path) -> dict:
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        where = f" line {line + 1}" if line is not None else ""
        raise ConfigError(f"{p}{where}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping at the top level")
    return data


def _deep_merge(base: dict, top: Mapping[str, Any]) -> dict:
    out = copy.deepcopy(base)
    for k, v in top.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def read_experiment_data(path: str | Path, _seen: tuple = ()) -> dict:
    """Raw experiment mapping, with ``extends: other.yaml`` (merged under this file's keys) and
    ``set: {dotted.key: value}`` (applied last) resolved, so variants stay a few lines long."""
    p = Path(path).resolve()
    if p in _seen:
        raise ConfigError(f"{p}: extends itself through {' -> '.join(str(s) for s in _seen)}")
    data = read_yaml(p)
    parent = data.pop("extends", None)
    sets = data.pop("set", None) or {}
    if not isinstance(sets, Mapping):
        raise ConfigError(f"{p}: set: expected a mapping of dotted keys to values")
    if parent is not None:
        if not isinstance(parent, str):
            raise ConfigError(f"{p}: extends: expected a file name, got {parent!r}")
        base_path = (p.parent / parent) if not Path(parent).is_absolute() else Path(parent)
        if not base_path.is_file():
            base_path = resolve_experiment(parent)
        data = _deep_merge(read_experiment_data(base_path, _seen + (p,)), data)
    return apply_overrides(data, dict(sets))


def load_experiment(
    path_or_name: str | Path, overrides: Sequence[str] | Mapping[str, Any] = ()
) -> ExperimentConfig:
    """Read, override and validate an experiment file; errors are one line and name the key."""
    p = resolve_experiment(path_or_name)
    data = read_experiment_data(p)
    data.setdefault("experiment", {})
    if isinstance(data["experiment"], dict):
        data["experiment"].setdefault("name", p.stem)
    return experiment_from_dict(data, overrides)


def schema_table(cls: type, where: str = "") -> str:
    """One schema class as a Markdown table (key, type, default, unit, meaning with its range)."""
    rows = ["| key | type | default | unit | meaning |", "|---|---|---|---|---|"]
    for f in describe(cls, where):
        d = "required" if f.default is REQUIRED else f.default
        rng = []
        if f.lo is not None:
            rng.append(f"{'>' if f.lo_open else '>='} {f.lo}")
        if f.hi is not None:
            rng.append(f"<= {f.hi}")
        if f.choices:
            rng.append("one of " + ", ".join(map(str, f.choices)))
        extra = f" ({'; '.join(rng)})" if rng else ""
        live = " Live." if f.live else ""
        rows.append(f"| `{f.key}` | {f.type_name} | `{d}` | {f.unit} | {f.doc}{extra}.{live} |")
    return "\n".join(rows)


def schema_markdown() -> str:
    """The schema as Markdown tables: the README's configuration reference."""
    from .constraints import constraint_types
    from .methods.base import registry

    table = schema_table
    parts = ["### Experiment", table(ExperimentConfig)]
    for name, ctype in constraint_types().items():
        parts += ["", f"### Each constraint of type `{name}` (`constraints[i]`)", table(ctype.section())]
    for union, where in ((TRAJECTORIES, "trajectory"), (SIGNALS, "v_d")):
        for tag, cls in union.members().items():
            parts += [
                "",
                f"### {union.name.capitalize()} `{tag}` (`{where}: {{type: {tag}, ...}}`)",
                table(cls, where) if dataclasses.fields(cls) else "No settings.",
            ]
    for name, cls in registry().items():
        parts += ["", f"### Method `{name}` (`methods.{name}`)", table(cls.Params, f"methods.{name}")]
    return "\n".join(parts) + "\n"
