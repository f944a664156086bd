"""The parameters of controller_node: the experiment schema as ROS parameters, and live updates.

A mixin of :class:`~baxter_ctc.nodes.controller_node.ControllerNode`, kept apart so that the node
module holds only the run loop. Every experiment setting is declared under its dotted name
(:func:`baxter_ctc.config_flat.flatten`) with defaults from ``experiment_file``; the whole set is
validated once as one experiment, and a schema error is mapped back onto the parameter that
caused it (``constraints[0].link`` -> ``constraints.<name>.link``), so the one-line error names
what the user wrote. Live keys (gains, weights) are validated the same way before they are
applied through :meth:`baxter_ctc.controller.Controller.update_method_params`.
"""

from __future__ import annotations

import re
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from ..config import (
    ConstraintCommon,
    ExperimentConfig,
    experiment_from_dict,
    flatten,
    load_experiment,
    unflatten,
)
from ..schema import ConfigError, FieldInfo, describe, to_dict
from ..tuning import owned_keys
from .common import ParameterError, one_line
from .parameters import (
    declare_schema,
    declare_value,
    field_info,
    from_ros,
    requested,
    schema_fields,
    to_ros,
)
from .settings import ControllerNodeParams

#: constraint_names is not a schema field (the schema has a list of constraints).
CONSTRAINT_NAMES = field_info(
    "constraint_names", "list of str", "constraints, in order; each has constraints.<name>.<key>"
)


class ExperimentParamsMixin:
    """Declares, validates and live-updates the node's parameters; see the module docstring."""

    cfg: ExperimentConfig
    method: str
    ctrl: Any
    _declared: dict[str, FieldInfo]

    def _schema_fields(self) -> dict[str, FieldInfo]:
        """Every flat key of the experiment schema except the per-constraint ones."""
        from ..methods.base import registry

        fields = {f.key: f for f in describe(ExperimentConfig) if f.key not in ("constraints", "methods")}
        for name, cls in registry().items():
            fields.update(schema_fields(cls.Params, f"methods.{name}"))
        return fields

    def _declare_node_parameters(self) -> None:
        """The node's own schema (:class:`~baxter_ctc.nodes.settings.ControllerNodeParams`)."""
        p = declare_schema(self, ControllerNodeParams)
        self.experiment = p.experiment_file
        self.rate, self.run_duration = p.rate, p.duration
        self._joint_names = p.joint_names  # None: the experiment's robot.joint_names
        self.joint_states_topic, self.command_topic = p.joint_states_topic, p.command_topic
        self.command_format, self.trigger = p.command_format, p.trigger
        self.auto_start, self.exit_on_finish = p.auto_start, p.exit_on_finish
        self.stale_periods, self.diagnostics_rate = p.stale_timeout_periods, p.diagnostics_rate
        self.realtime_priority = p.realtime_priority
        self.joint_states_qos, self.hold_on_conflict = p.joint_states_qos, p.hold_on_conflict
        self.use_sim_time = bool(self.get_parameter("use_sim_time").value)

    def _constraint_section(self, name: str, flat0: dict[str, Any]) -> type:
        """The section class of ``constraints.<name>.type`` (its keys follow from the type)."""
        from ..constraints import constraint_type

        tfield = next(f for f in describe(ConstraintCommon) if f.key == "type")
        key = f"constraints.{name}.type"
        kind = requested(self, key, tfield, flat0.get(key, "holonomic"))
        try:
            return constraint_type(kind, f"constraints.{name}").section()
        except ValueError as exc:
            raise ParameterError(key, one_line(exc)) from None

    def _declare_experiment(self) -> None:
        """Experiment keys: defaults from ``experiment_file``, validated as one experiment, declared."""
        try:
            base = load_experiment(self.experiment)
        except ConfigError as exc:
            raise ParameterError("experiment_file", one_line(exc)) from None
        flat0 = flatten(base.to_dict())
        names = requested(self, "constraint_names", CONSTRAINT_NAMES, flat0.get("constraint_names", []))
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ParameterError("constraint_names", f"expected a list of names, got {names!r}")
        fields = self._schema_fields()
        flat: dict[str, Any] = {"constraint_names": names}
        for name in names:
            if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
                raise ParameterError(
                    "constraint_names",
                    f"{name!r} must be a letter followed by "
                    "letters, digits or _ (it names parameters and a topic)",
                )
            section = self._constraint_section(name, flat0)
            cfields = {f.key: f for f in describe(section) if f.key != "name"}
            defaults = flatten({"constraints": [to_dict(section(name=name))]})
            fields.update({f"constraints.{name}.{k}": f for k, f in cfields.items()})
            for k in cfields:
                full = f"constraints.{name}.{k}"
                flat0.setdefault(full, defaults.get(full))
        for key, f in fields.items():
            value = requested(self, key, f, flat0.get(key))
            if value is not None:
                flat[key] = value
        self._flat = flat
        self.cfg = self._effective_config()
        self.joint_names = list(self._joint_names or self.cfg.robot.joint_names)
        valid = flatten(self._base_cfg.to_dict())  # the validated values, before rate/duration
        declare_value(self, "constraint_names", names, CONSTRAINT_NAMES)
        for key, f in fields.items():
            declare_value(self, key, to_ros(f, valid.get(key)), f)
            self._declared[key] = f

    def _explain_unknown(self, name: str) -> str | None:
        """Sharper reasons than 'unknown' for the experiment's own shapes."""
        parts = name.split(".")
        names = self._flat["constraint_names"]
        if parts[0] == "constraints" and len(parts) >= 3 and parts[1] not in names:
            return f"constraint {parts[1]!r} is not in constraint_names {names}"
        if parts[0] == "trajectory":
            return (
                "unknown parameter: trajectory is one YAML string, "
                "e.g. trajectory: '{type: thesis_4_9, period: 20.0}'"
            )
        if name == "experiment":
            return "unknown parameter: the experiment file is now 'experiment_file'"
        return None

    def _config_error(self, exc: Exception) -> ParameterError:
        """ConfigError 'constraints[0].link: ...' -> ParameterError on 'constraints.<name>.link'."""
        text = one_line(exc)
        key, _, problem = text.partition(": ")
        if not problem:
            return ParameterError("experiment", text)
        names = self._flat.get("constraint_names", [])
        m = re.match(r"constraints\[(\d+)\]\.?(.*)$", key)
        if m:
            i = int(m.group(1))
            key = f"constraints.{names[i] if i < len(names) else i}" + (
                f".{m.group(2)}" if m.group(2) else ""
            )
        key = re.sub(r"\[\d+\]", "", key)
        if key == "constraints":
            key = "constraint_names"
        elif key.startswith("trajectory"):
            key = "trajectory"
        elif key == f"methods.{self._flat.get('method')}.T" and self.rate > 0:
            key = "rate"
            problem = f"{self.rate:g} Hz gives T = {1.0 / self.rate:g} s: {problem}"
        return ParameterError(key, problem)

    def _effective_config(self) -> ExperimentConfig:
        """The experiment as the parameters say, with rate and duration applied."""
        try:
            base = experiment_from_dict(unflatten(self._flat))
        except ConfigError as exc:
            raise self._config_error(exc) from None
        self._base_cfg = base
        self.method = base.method
        flat = dict(self._flat)
        if self.rate > 0.0:
            flat[f"methods.{self.method}.T"] = 1.0 / self.rate
        if self.run_duration > 0.0:
            flat["experiment.duration"] = self.run_duration
        try:
            cfg = experiment_from_dict(unflatten(flat))
        except ConfigError as exc:
            raise self._config_error(exc) from None
        self._flat_effective = flat
        return cfg

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate live changes with the experiment schema; the reason names the key."""
        changes = {}
        for p in params:
            f = self._declared.get(p.name)
            if f is None:
                continue  # node-level parameters are read-only; rclpy enforces that
            if not f.live:
                return SetParametersResult(
                    successful=False, reason=f"{p.name} is fixed at start-up (not a live setting)"
                )
            changes[p.name] = from_ros(f, p.value)
        if not changes:
            return SetParametersResult(successful=True)
        owned = sorted(owned_keys(self.cfg, self.method) & changes.keys())
        if owned:
            return SetParametersResult(
                successful=False,
                reason=f"{owned[0]} is set by tuning.profile {self.cfg.tuning.profile} at this rate "
                "(tuning.feedback_fraction, tuning.ramp_time, tuning.servo_feedforward; fixed at start-up)",
            )
        flat = dict(self._flat_effective)
        flat.update(changes)
        try:
            cfg = experiment_from_dict(unflatten(flat))
        except ConfigError as exc:
            err = self._config_error(exc)
            return SetParametersResult(successful=False, reason=one_line(err))
        self._pending = (flat, cfg, changes)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        pending = getattr(self, "_pending", None)
        if pending is None:
            return
        self._pending = None
        flat, cfg, changes = pending
        self._flat_effective, self.cfg = flat, cfg
        self._flat.update(changes)
        self.ctrl.update_method_params(cfg.method_params(self.method))
        self.ctrl.task.constraints.set_feedback_gains([c.feedback_gain for c in cfg.constraints])
        self._publish_config()  # the bag's last ~/config holds the settings in force at the end
        self.get_logger().info("live update: " + ", ".join(f"{k} = {v}" for k, v in changes.items()))
