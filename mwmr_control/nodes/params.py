"""Node parameters generated from the config schemas (``mwmr_control.schema``).

Each described dataclass field becomes the parameter ``<prefix><field>``
with a ``ParameterDescriptor`` built from its :class:`~mwmr_control.schema.Spec`:
the description with its unit, a ``FloatingPointRange`` / ``IntegerRange``
(also on number lists, where rclpy does not enforce it but
``describe_parameters`` shows it), the choices or list length as
``additional_constraints`` and the read-only flag. Values are validated by
the dataclasses themselves, at start-up and on every live change, so a bad
file, ``-p`` or ``set_parameters`` call gets the same message as the batch
tools: the parameter, the value and the allowed range.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Callable, Iterable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from mwmr_control.schema import NodeSchema, Spec, schema
from mwmr_control.validation import ConfigError

_ROS_TYPES = {
    "bool": Parameter.Type.BOOL,
    "int": Parameter.Type.INTEGER,
    "float": Parameter.Type.DOUBLE,
    "str": Parameter.Type.STRING,
    "float_list": Parameter.Type.DOUBLE_ARRAY,
    "str_list": Parameter.Type.STRING_ARRAY,
}

#: Node attribute holding ``{parameter name: Spec}`` of every schema parameter it declared.
SPECS_ATTRIBUTE = "_mwmr_parameter_specs"

#: Parameters every rclpy node has, never reported as unknown.
BUILT_IN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


def descriptor(name: str, spec: Spec) -> ParameterDescriptor:
    """The ROS descriptor of one parameter, from its spec."""
    desc = ParameterDescriptor(name=name, description=spec.full_description(), read_only=spec.read_only,
                               type=_ROS_TYPES[spec.kind].value)
    constraints = [f"allowed {spec.range_text()}"]
    if spec.kind == "int":
        desc.integer_range = [IntegerRange(from_value=int(spec.lower), to_value=int(spec.upper), step=1)]
    elif spec.kind in ("float", "float_list"):
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.lower), to_value=float(spec.upper))]
    if spec.nullable:
        constraints.append("optional: leave unset for none")
    desc.additional_constraints = "; ".join(constraints)
    return desc


def to_ros(spec: Spec, value: Any) -> Any:
    """A config value as a ROS parameter value (tuples become lists, numbers of lists floats)."""
    if spec.kind == "float_list":
        return [float(v) for v in value]
    if spec.kind == "str_list":
        return [str(v) for v in value]
    if spec.kind == "float":
        return float(value)
    return value


def from_ros(spec: Spec, value: Any) -> Any:
    """A ROS parameter value as the config field wants it (lists become tuples)."""
    if value is None:
        return None
    if spec.kind in ("float_list", "str_list"):
        return tuple(value)
    return value


class ConfigSection:
    """One config dataclass declared as the parameters ``<prefix><field>`` of a node.

    Parameters
    ----------
    node : Node
    prefix : str
        ``"mpc."`` etc., ``""`` for top-level options.
    config_type : type
        A frozen dataclass whose fields carry specs.
    defaults : instance of ``config_type``, optional
        Declared defaults (e.g. a scenario's values); the dataclass defaults
        otherwise. Parameter files and ``-p`` override them.
    """

    def __init__(self, node: Node, prefix: str, config_type: type, defaults: Any = None) -> None:
        self.node, self.prefix, self.config_type = node, prefix, config_type
        self.defaults = defaults if defaults is not None else config_type()
        self.specs: dict[str, Spec] = {}
        known = node.__dict__.setdefault(SPECS_ATTRIBUTE, {})
        for field_name, spec, _ in schema(config_type):
            name = prefix + field_name
            self.specs[name] = known[name] = spec
            value = getattr(self.defaults, field_name)
            _coerce_override(node, name, spec)
            try:
                if value is None or (spec.kind == "str_list" and not value):
                    # Empty lists and unset options cannot carry their type in the value: declare the type.
                    node.declare_parameter(name, _ROS_TYPES[spec.kind], descriptor(name, spec))
                else:
                    node.declare_parameter(name, to_ros(spec, value), descriptor(name, spec))
            except (InvalidParameterValueException, InvalidParameterTypeException, ParameterException,
                    TypeError) as exc:
                override = node._parameter_overrides.get(name)  # what the file or -p gave
                shown = override.value if override is not None else value
                raise ConfigError(f"{name} = {shown!r} is invalid: allowed {spec.range_text()}") from exc
        self.build()  # open ends and cross-field rules, which the descriptors cannot express

    def names(self) -> set[str]:
        """ROS names of this section's parameters."""
        return set(self.specs)

    def value(self, name: str) -> Any:
        """Current value of one parameter, as the config field wants it."""
        try:
            raw = self.node.get_parameter(name).value
        except ParameterUninitializedException:
            raw = None
        spec = self.specs[name]
        if raw is None:
            return () if spec.kind == "str_list" else None
        return from_ros(spec, raw)

    def build(self, overrides: dict[str, Any] | None = None) -> Any:
        """The config from the current parameters, with ``overrides`` (ROS names) applied first."""
        overrides = overrides or {}
        values = {}
        for name, spec in self.specs.items():
            values[name[len(self.prefix):]] = from_ros(spec, overrides[name]) if name in overrides else self.value(name)
        try:
            return dataclasses.replace(self.defaults, **values)
        except ConfigError as exc:
            raise ConfigError(f"{self.prefix}{exc}") from None


class ExplainedParameters:
    """Node mixin: every refused parameter change says what is allowed.

    rclpy refuses read-only changes, wrong types and out-of-range numbers
    before any callback runs, with texts that do not say what would be
    accepted; this adds the parameter, the value and the allowed range (and
    that a read-only parameter is set in a parameter file at start-up).
    """

    def _apply_descriptor(self, parameter: Parameter, descriptor: ParameterDescriptor | None = None,
                          check_read_only: bool = True) -> SetParametersResult:
        result = super()._apply_descriptor(parameter, descriptor, check_read_only)  # type: ignore[misc]
        spec = getattr(self, SPECS_ATTRIBUTE, {}).get(parameter.name)
        if not result.successful and spec is not None:
            fixed = "; it is read-only: set it in a parameter file or with -p at start-up" if spec.read_only else ""
            result.reason = (f"{parameter.name} = {parameter.value!r} is invalid: allowed {spec.range_text()}{fixed} "
                             f"({result.reason})")
        return result


def _coerce_override(node: Node, name: str, spec: Spec) -> None:
    """Accept ``20`` for a float and ``[1, 2]`` for a float list in files and ``-p`` (rclpy would refuse the type)."""
    override = node._parameter_overrides.get(name)
    if override is None:
        return
    value = override.value
    if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        node._parameter_overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(value))
    elif spec.kind == "float_list" and override.type_ == Parameter.Type.INTEGER_ARRAY:
        node._parameter_overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in value])


def declare_schema(node: Node, node_schema: NodeSchema, defaults: dict[type, Any] | None = None,
                   skip: Iterable[type] = ()) -> dict[type, ConfigSection]:
    """Declare every section of a node's schema; returns them by config type.

    Parameters
    ----------
    defaults : dict of config type to instance, optional
        Declared defaults per section (otherwise the dataclass defaults).
    skip : iterable of config types
        Sections not declared here (a node declares them itself later).
    """
    defaults = defaults or {}
    skipped = set(skip)
    return {s.config_type: ConfigSection(node, s.prefix, s.config_type, defaults.get(s.config_type))
            for s in node_schema.sections if s.config_type not in skipped}


def install_validator(node: Node, sections: Iterable[ConfigSection], on_change: Callable[[set[str]], None]) -> None:
    """Validate every live change with the dataclasses; refuse with the reason; then apply.

    ``on_change`` receives the set of config types whose parameters changed,
    after the new values are stored.
    """
    sections = list(sections)

    def validate(params: list[Parameter]) -> SetParametersResult:
        changed = {p.name: p.value for p in params}
        for section in sections:
            mine = {k: v for k, v in changed.items() if k in section.specs}
            if not mine:
                continue
            try:
                section.build(mine)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def applied(params: list[Parameter]) -> None:
        names = {p.name for p in params}
        touched = {s.config_type for s in sections if names & s.names()}
        if touched:
            on_change(touched)

    node.add_on_set_parameters_callback(validate)
    node.add_post_set_parameters_callback(applied)


def refuse_unknown_parameters(node: Node) -> None:
    """Refuse to start when a parameter file or ``-p`` names a parameter this node does not have.

    A misspelt key would otherwise be ignored silently and the default used
    (a limit of 10 instead of the file's 15). Call after every parameter,
    QoS overrides included, has been declared.
    """
    declared = set(node._parameters)
    unknown = sorted(n for n in node._parameter_overrides if n not in declared and n not in BUILT_IN_PARAMETERS)
    if not unknown:
        return
    name = unknown[0]
    close = difflib.get_close_matches(name, sorted(declared), n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]}?" if close else f"; see `mwmr params {node.get_name()}`"
    more = f" (and {len(unknown) - 1} more: {', '.join(unknown[1:4])})" if len(unknown) > 1 else ""
    raise ConfigError(f"{name} = {node._parameter_overrides[name].value!r} is invalid: {node.get_name()} has no "
                      f"such parameter{hint}{more}")
