"""The nodes' parameters: one schema each, unknown keys refused, `ros2 param dump` round trip.

Real node processes over real DDS, as `ros2 run` starts them. ros2cli is not installable here, so
the dump is done as `ros2 param dump` does it: the node's list_parameters and get_parameters
services from a probe, dotted names nested into mappings, written as a params file.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosnodes import Probe, start, stderr_text, stop_all
from std_msgs.msg import Float64MultiArray, String

from baxter_ctc.nodes.common import error_kind
from baxter_ctc.nodes.parameters import descriptor, from_ros, nest, schema_fields, to_ros
from baxter_ctc.nodes.settings import NODE_SCHEMAS

LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


# -- the declaration rules, without ROS ----------------------------------------------------------
def test_nest_follows_the_dump_rule_and_finds_collisions() -> None:
    assert nest({"a.b": 1, "a.c": 2, "d": 3}) == {"a": {"b": 1, "c": 2}, "d": 3}
    with pytest.raises(ValueError, match="experiment"):
        nest({"experiment": "x", "experiment.name": "y"})  # the old controller's crash
    with pytest.raises(ValueError, match="experiment"):
        nest({"experiment.name": "y", "experiment": "x"})


@pytest.mark.parametrize("node", sorted(NODE_SCHEMAS))
def test_descriptors_have_no_infinite_ranges_and_null_has_a_form(node: str) -> None:
    for key, f in schema_fields(NODE_SCHEMAS[node]).items():
        d = descriptor(key, f)
        for r in list(d.floating_point_range) + list(d.integer_range):
            assert math.isfinite(r.from_value) and math.isfinite(r.to_value), key
            assert r.from_value <= r.to_value, key
        assert d.read_only and d.description, key
        if f.type_name.endswith(" or null"):
            assert from_ros(f, to_ros(f, None)) is None, key
        if f.type_name.startswith(("float", "int")):  # every numeric node parameter is bounded
            assert f.lo is not None and f.hi is not None, key


def test_error_kinds_separate_errors_but_not_their_numbers() -> None:
    assert error_kind("velocity command has 6 values, expected 7") == error_kind(
        "velocity command has 8 values, expected 7"
    )
    assert error_kind("velocity command is not finite for right_s0") == error_kind(
        "velocity command is not finite for right_w1, right_w2"
    )
    assert error_kind("velocity command is not finite for right_s0") != error_kind(
        "velocity command has 6 values, expected 7"
    )


# -- unknown keys --------------------------------------------------------------------------------
TYPOS = {  # node: (misspelt key, value, the key it should suggest)
    "controller": ("autostart", False, "auto_start"),
    "sim": ("publish_rat", 100.0, "publish_rate"),
    "recorder": ("flush_period", 0.5, "flush_period_s"),
}


@pytest.mark.timeout(120)
def test_unknown_keys_exit_2_naming_them_and_the_nearest_key(ros_env: dict[str, str], tmp_path: Path) -> None:
    """All three nodes, from a params file and from -p: exit 2, one line, a suggestion."""
    procs = {}
    for node, (key, value, _) in TYPOS.items():
        base = {"bag_dir": str(tmp_path / f"{node}_bag")} if node == "recorder" else {}
        procs[(node, "file")] = start(node, {**base, key: value}, ros_env, tmp_path / f"{node}_file")
        arg = f"{key}:={str(value).lower()}"
        procs[(node, "-p")] = start(node, base, ros_env, tmp_path / f"{node}_p", extra_args=["-p", arg])
    for (node, how), proc in procs.items():
        rc = proc.popen.wait(90)
        lines = [ln for ln in stderr_text(proc).splitlines() if ln.strip()]
        key, _, suggestion = TYPOS[node]
        assert rc == 2, (node, how, rc, lines)
        assert len(lines) == 1, (node, how, lines)
        assert f"'{key}'" in lines[0] and f"did you mean '{suggestion}'" in lines[0], (node, how, lines)
    assert not (tmp_path / "recorder_bag").exists()


@pytest.mark.timeout(120)
def test_a_link_the_urdf_lacks_exits_2_naming_the_setting(ros_env: dict[str, str], tmp_path: Path) -> None:
    """An experiment whose end effector is misspelt passes the schema (it cannot know the URDF):
    the two nodes that build the arm from it still refuse it in one line, before any message."""
    cfg = yaml.safe_load((Path(__file__).parents[1] / "config/experiments/scleronomic.yaml").read_text())
    cfg.setdefault("robot", {})["end_effector"] = "right_hand_typo"
    experiment = tmp_path / "typo.yaml"
    experiment.write_text(yaml.safe_dump(cfg))
    problem = "no link named 'right_hand_typo' in the URDF"
    expected = {
        "controller": f"controller: invalid parameter 'robot.end_effector': {problem}",
        "robot_state": f"robot_state: invalid parameter 'experiment_file': robot.end_effector: {problem}",
    }
    procs = {n: start(n, {"experiment_file": str(experiment)}, ros_env, tmp_path / n) for n in expected}
    for node, proc in procs.items():
        rc = proc.popen.wait(90)
        lines = [ln for ln in stderr_text(proc).splitlines() if ln.strip()]
        assert (rc, lines) == (2, [expected[node]]), node


# -- ros2 param dump -> --params-file ------------------------------------------------------------
def _python(v: ParameterValue) -> Any:
    """A ParameterValue as ros2param's dump writes it."""
    return {
        ParameterType.PARAMETER_BOOL: lambda: v.bool_value,
        ParameterType.PARAMETER_INTEGER: lambda: v.integer_value,
        ParameterType.PARAMETER_DOUBLE: lambda: v.double_value,
        ParameterType.PARAMETER_STRING: lambda: v.string_value,
        ParameterType.PARAMETER_BYTE_ARRAY: lambda: list(v.byte_array_value),
        ParameterType.PARAMETER_BOOL_ARRAY: lambda: list(v.bool_array_value),
        ParameterType.PARAMETER_INTEGER_ARRAY: lambda: list(v.integer_array_value),
        ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: list(v.double_array_value),
        ParameterType.PARAMETER_STRING_ARRAY: lambda: list(v.string_array_value),
    }.get(v.type, lambda: None)()


def dump(probe: Probe, node: str) -> dict[str, Any]:
    """`ros2 param dump /<node>`: every parameter, flat, read over the node's own services."""
    names = probe.call(
        ListParameters, f"/{node}/list_parameters", ListParameters.Request(prefixes=[], depth=0)
    ).result.names
    values = probe.call(
        GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=list(names))
    ).values
    flat = {n: _python(v) for n, v in zip(names, values)}
    unset = [n for n, v in flat.items() if v is None]
    assert not unset, f"NOT_SET parameters dump as null and do not load again: {unset}"
    return flat


def write_dump(path: Path, node: str, flat: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump({f"/{node}": {"ros__parameters": nest(flat)}}))
    return path


def _latched(probe: Probe, topic: str, proc: Any) -> str:
    got = probe.subscribe(String, topic, LATCHED)
    assert probe.spin_until(lambda: got, 60, alive=[proc]), f"nothing on {topic}"
    return got[-1][1].data


def _round_trip(
    node: str,
    params: dict[str, Any],
    extra: list,
    env: dict[str, str],
    tmp: Path,
    before_dump: Any = None,
    after_stop: Any = None,
) -> dict[str, Any]:
    first = start(node, params, env, tmp / "first", extra_args=extra)
    probe = Probe(env)
    try:
        assert probe.spin_until(
            lambda: (
                (f"/{node}/get_parameters", ["rcl_interfaces/srv/GetParameters"])
                in probe.node.get_service_names_and_types()
            ),
            60,
            alive=[first],
        )
        config1 = before_dump(probe, first) if before_dump else None
        flat1 = dump(probe, node)
    finally:
        probe.close()
        assert stop_all(first)[node] == 0, stderr_text(first)
    if after_stop:
        after_stop()
    file = write_dump(tmp / "dump.yaml", node, flat1)
    second = start(node, {}, env, tmp / "second", params_file=file)
    probe = Probe(env)
    try:
        assert probe.spin_until(
            lambda: (
                (f"/{node}/get_parameters", ["rcl_interfaces/srv/GetParameters"])
                in probe.node.get_service_names_and_types()
            ),
            60,
            alive=[second],
        )
        flat2 = dump(probe, node)
        config2 = _latched(probe, "/controller/config", second) if config1 is not None else None
    finally:
        probe.close()
        assert stop_all(second)[node] == 0, stderr_text(second)
    assert flat2 == flat1
    if config1 is not None:  # the controller's resolved settings (key order aside)
        assert yaml.safe_load(config2) == yaml.safe_load(config1)
    return flat1


@pytest.mark.timeout(180)
def test_controller_dump_loads_again_with_the_same_configuration(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """Non-default and live-changed settings survive; robot.urdf and robot.velocity_limits (null)
    dump as '' and [] and load as null; the resolved ~/config of both runs is the same."""

    def change_live(probe: Probe, proc: Any) -> str:
        req = SetParameters.Request(
            parameters=[
                ParameterMsg(
                    name="methods.qp.k_1",
                    value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=4.5),
                )
            ]
        )
        assert probe.call(SetParameters, "/controller/set_parameters", req).results[0].successful
        assert probe.spin_until(lambda: "k_1: 4.5" in _latched(probe, "/controller/config", proc), 10)
        return _latched(probe, "/controller/config", proc)

    flat = _round_trip(
        "controller",
        {
            "experiment_file": "rheonomic",
            "method": "qp",
            "auto_start": False,
            "rate": 100,
            "tuning.profile": "thesis",  # k_1 stays live (auto at 100 Hz would set it)
            "methods.kc.K_p": [2, 3, 4],
        },
        ["-p", "trajectory:='{type: circle, radius: 0.02, period: 8.0}'"],
        ros_env,
        tmp_path,
        before_dump=change_live,
    )
    assert flat["robot.urdf"] == "" and flat["robot.velocity_limits"] == []
    assert flat["joint_names"] == []
    assert flat["experiment_file"] == "rheonomic" and flat["rate"] == 100.0
    assert flat["tuning.profile"] == "thesis"


@pytest.mark.timeout(180)
def test_sim_and_recorder_dumps_load_again(ros_env: dict[str, str], tmp_path: Path) -> None:
    flat = _round_trip(
        "sim",
        {
            "mode": "lockstep",
            "control_period": 0.01,
            "kv": [900, 900, 400, 400, 90, 90, 40],
            "publish_rate": 250,
        },
        [],
        ros_env,
        tmp_path / "sim",
    )
    assert flat["velocity_limits"] == [] and flat["urdf"] == "" and flat["publish_rate"] == 250.0
    bag = tmp_path / "bag"

    def remove_bag() -> None:  # the same bag_dir again: it must not exist
        import shutil

        shutil.rmtree(bag)

    _round_trip(
        "recorder",
        {"bag_dir": str(bag), "topics": ["joint_states", "/tf"], "compression": "zstd"},
        ["-p", "flush_period_s:=1"],
        ros_env,
        tmp_path / "rec",
        after_stop=remove_bag,
    )


# -- per-kind throttling -------------------------------------------------------------------------
@pytest.mark.timeout(90)
def test_a_different_rejection_in_the_same_second_is_still_logged(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    sim = start("sim", {"mode": "lockstep", "control_period": 0.01}, ros_env, tmp_path)
    probe = Probe(ros_env)
    try:
        from sensor_msgs.msg import JointState

        states = probe.subscribe(JointState, "/joint_states")
        cmd = probe.publisher(Float64MultiArray, "/velocity_controller/commands")
        assert probe.spin_until(lambda: states and cmd.get_subscription_count() > 0, 30, alive=[sim])
        n = len(states)
        t0 = time.monotonic()
        for data in ([math.nan] + [0.0] * 6, [0.0] * 6, [math.inf] + [0.0] * 6, [0.0] * 8):
            cmd.publish(Float64MultiArray(data=data))
        assert probe.spin_until(lambda: len(states) >= n + 4, 20, alive=[sim])
        elapsed = time.monotonic() - t0
    finally:
        probe.close()
        stop_all(sim)
    lines = [ln for ln in stderr_text(sim).splitlines() if "rejected command" in ln]
    assert any("not finite for right_s0" in ln for ln in lines), lines
    assert any("6 values, expected 7" in ln for ln in lines), lines
    if elapsed < 0.9:  # the second of each kind falls in its kind's second: suppressed
        assert len(lines) == 2, lines
