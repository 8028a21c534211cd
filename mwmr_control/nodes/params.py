"""ROS parameters bound to the core's config dataclasses.

Each dataclass field becomes a parameter ``<section>.<field>`` with a
``ParameterDescriptor`` (description with units, range for scalars,
``read_only`` for structure). Values are validated by the dataclass itself,
so a bad file, ``-p`` or live change gets the same message the batch tools
give: the parameter, the value and the allowed range.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from typing import Any, Callable, Iterable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterValueException, ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from mwmr_control.validation import ConfigError


@dataclass(frozen=True)
class Info:
    """Descriptor data of one parameter: description (with units), range, read-only."""

    description: str
    lower: float | None = None
    upper: float | None = None
    read_only: bool = False


def _descriptor(name: str, value: Any, info: Info) -> ParameterDescriptor:
    desc = ParameterDescriptor(name=name, description=info.description, read_only=info.read_only)
    if info.lower is not None and info.upper is not None:
        if isinstance(value, bool):
            pass
        elif isinstance(value, int):
            desc.integer_range = [IntegerRange(from_value=int(info.lower), to_value=int(info.upper), step=1)]
        elif isinstance(value, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(info.lower), to_value=float(info.upper))]
    return desc


def _ros_value(value: Any) -> Any:
    if isinstance(value, tuple):
        return [float(v) for v in value]
    return value


def _python_value(value: Any) -> Any:
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return tuple(float(v) for v in value)
    return value


class ConfigSection:
    """One config dataclass exposed as parameters ``<prefix><field>``.

    Parameters
    ----------
    node : Node
    prefix : str
        ``"mpc."`` etc. (empty for top-level parameters).
    config_type : type
        A frozen dataclass validating itself in ``__post_init__``.
    defaults : instance of ``config_type``
    info : dict of field name to Info
        Fields without an entry get a generic description.
    skip : iterable of str
        Fields not exposed (set by the node itself).
    """

    def __init__(self, node: Node, prefix: str, config_type: type, defaults: Any, info: dict[str, Info],
                 skip: Iterable[str] = ()) -> None:
        self.node, self.prefix, self.config_type = node, prefix, config_type
        self.skip = set(skip)
        self.fields = [f for f in fields(config_type) if f.name not in self.skip]
        self.defaults = defaults
        for f in self.fields:
            value = getattr(defaults, f.name)
            if value is None:
                continue  # optional structure (e.g. state bounds) is only set from YAML
            meta = info.get(f.name, Info(f"{f.name} (see the config dataclass {config_type.__name__})"))
            name = prefix + f.name
            try:
                node.declare_parameter(name, _ros_value(value), _descriptor(name, value, meta))
            except (InvalidParameterValueException, ParameterException, TypeError) as exc:
                override = getattr(node, "_parameter_overrides", {}).get(name)
                shown = override.value if override is not None else "?"
                if meta.lower is not None:
                    allowed = f"[{meta.lower:g}, {meta.upper:g}]"
                else:
                    allowed = f"a value of the type of {_ros_value(value)!r}"
                raise ConfigError(f"{name} = {shown!r} is invalid: allowed {allowed}") from exc

    def names(self) -> list[str]:
        return [self.prefix + f.name for f in self.fields if self.node.has_parameter(self.prefix + f.name)]

    def build(self, overrides: dict[str, Any] | None = None, **fixed: Any) -> Any:
        """The config from the current parameters, with ``overrides`` (ROS names) applied."""
        overrides = overrides or {}
        values: dict[str, Any] = dict(fixed)
        for f in self.fields:
            name = self.prefix + f.name
            if name in overrides:
                values[f.name] = _python_value(overrides[name])
            elif self.node.has_parameter(name):
                values[f.name] = _python_value(self.node.get_parameter(name).value)
        try:
            return dataclasses.replace(self.defaults, **values)
        except ConfigError as exc:
            raise ConfigError(f"{self.prefix}{exc}") from None
        except TypeError as exc:
            raise ConfigError(f"{self.prefix.rstrip('.')}: {exc}") from None


def install_validator(node: Node, sections: list[ConfigSection], on_change: Callable[[], None]) -> None:
    """Validate live changes with the dataclasses; reject with the reason; apply after accepting."""

    def validate(params: list[Parameter]) -> SetParametersResult:
        changed = {p.name: p.value for p in params}
        for section in sections:
            mine = {k: v for k, v in changed.items() if k in section.names()}
            if not mine:
                continue
            for name, value in mine.items():
                if isinstance(value, float) and value != value:
                    return SetParametersResult(successful=False, reason=f"{name} = nan is invalid: allowed finite")
            try:
                section.build(mine)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(validate)
    node.add_post_set_parameters_callback(lambda params: on_change())

