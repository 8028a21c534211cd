"""One schema per config: every field of a config dataclass describes itself.

A field is declared with :func:`param`, which stores a :class:`Spec` in the
field's metadata: description, unit, range or choices, list length and the
read-only flag. Everything else is derived from that one place:

* construction-time validation (:func:`validate_fields`, called from each
  dataclass's ``__post_init__``), whose errors name the parameter, the value
  and the allowed range;
* the ROS ``ParameterDescriptor`` of every node parameter and the live
  on-set validation (``mwmr_control.nodes.params``);
* the shipped ``config/<node>.yaml`` files and ``mwmr params NODE``
  (``mwmr_sim.tools.params``).

Pure Python: no ROS, no numpy.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

from mwmr_control.validation import (
    ConfigError,
    interval_text,
    require_choice,
    require_int_range,
    require_range,
    require_vector,
)

SPEC_KEY = "mwmr_spec"

#: Kinds of parameter a field can be (ROS parameter types follow from them).
KINDS = ("bool", "int", "float", "str", "float_list", "str_list")

#: The unit of a pure number (SI's "unit one").
DIMENSIONLESS = "1"


@dataclass(frozen=True)
class Spec:
    """What a config field is: the single source of its docs, checks and ROS descriptor.

    Attributes
    ----------
    description : str
        What the value means, with its origin ("paper: 0.05", "ours").
    unit : str
        SI unit (``m``, ``rad/s``, ``N m``...), ``1`` for a pure number, ``""``
        for booleans and text.
    kind : str
        One of :data:`KINDS`.
    lower, upper : float or None
        Range of a number or of every list entry (``None``: unbounded side).
    lower_open, upper_open : bool
        Open ends of the range.
    choices : tuple of str or None
        Allowed values of a ``str`` field.
    length : int or None
        Exact length of a list (``None``: any length).
    read_only : bool
        Structure fixed at start-up (a live change is refused).
    nullable : bool
        ``None`` is allowed and means "not set" (optional structure). A null
        field is not a ROS parameter unless a file sets it.
    """

    description: str
    unit: str
    kind: str
    lower: float | None = None
    upper: float | None = None
    lower_open: bool = False
    upper_open: bool = False
    choices: tuple[str, ...] | None = None
    length: int | None = None
    read_only: bool = False
    nullable: bool = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind {self.kind!r} is not one of {KINDS}")
        if self.kind in ("int", "float", "float_list") and (self.lower is None or self.upper is None):
            # Every number has a range: a watchdog or a limit must never be switchable off by inf.
            raise ValueError(f"numeric parameter '{self.description}' needs both ends of its range")

    # ------------------------------------------------------------------ text
    @property
    def numeric(self) -> bool:
        """True for numbers and lists of numbers."""
        return self.kind in ("int", "float", "float_list")

    def range_text(self) -> str:
        """The allowed values, as the error messages and the docs write them."""
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        if self.kind == "bool":
            return "true or false"
        if self.kind == "str":
            return "any text"
        if self.kind == "str_list":
            return f"a list of {self.length} names" if self.length else "a list of names"
        interval = interval_text(self.lower, self.upper, self.lower_open, self.upper_open)
        if self.kind == "int":
            return f"an integer in {interval}"
        if self.kind == "float_list":
            count = f"{self.length} numbers" if self.length else "numbers"
            return f"a list of {count} in {interval}"
        return interval

    def full_description(self) -> str:
        """Description with the unit in brackets (what ``describe_parameters`` shows)."""
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.description}{unit}"

    # ------------------------------------------------------------ validation
    def check(self, name: str, value: Any) -> Any:
        """Return ``value`` converted to the field's type, or raise :class:`ConfigError`."""
        if value is None:
            if self.nullable:
                return None
            raise ConfigError(f"{name} = None is invalid: allowed {self.range_text()}")
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"{name} = {value!r} is invalid: allowed true or false")
            return value
        if self.kind == "int":
            return require_int_range(name, value, int(self.lower), int(self.upper))
        if self.kind == "float":
            return require_range(name, value, self.lower, self.upper, self.lower_open, self.upper_open)
        if self.kind == "str":
            if not isinstance(value, str):
                raise ConfigError(f"{name} = {value!r} is invalid: allowed {self.range_text()}")
            return require_choice(name, value, self.choices) if self.choices is not None else value
        if self.kind == "float_list":
            if self.length is None:
                items = _as_list(name, value, "a list of numbers")
                return tuple(require_range(f"{name}[{i}]", v, self.lower, self.upper, self.lower_open,
                                           self.upper_open) for i, v in enumerate(items))
            return require_vector(name, value, self.length, self.lower, self.upper, self.lower_open,
                                  self.upper_open)
        # str_list
        items = _as_list(name, value, self.range_text())
        if self.length is not None and len(items) != self.length:
            raise ConfigError(f"{name} = {list(items)!r} is invalid: allowed {self.range_text()}")
        if not all(isinstance(v, str) for v in items):
            raise ConfigError(f"{name} = {list(items)!r} is invalid: allowed {self.range_text()}")
        return tuple(items)


def _as_list(name: str, value: Any, allowed: str) -> list:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ConfigError(f"{name} = {value!r} is invalid: allowed {allowed}")
    return list(value)


def param(
    default: Any,
    description: str,
    unit: str = DIMENSIONLESS,
    *,
    lower: float | None = None,
    upper: float | None = None,
    lower_open: bool = False,
    upper_open: bool = False,
    choices: Sequence[str] | None = None,
    length: int | None = None,
    read_only: bool = False,
    kind: str | None = None,
) -> Any:
    """A dataclass field carrying its :class:`Spec` (use as ``x: float = param(...)``).

    The kind follows from the default (bool, int, float, str, tuple of
    floats, tuple of str) unless given; a ``None`` default makes the field
    nullable and needs ``kind``.
    """
    nullable = default is None
    if kind is None:
        kind = _kind_of(default, description)
    if kind in ("bool", "str", "str_list") and unit == DIMENSIONLESS:
        unit = ""
    if isinstance(default, list):
        default = tuple(default)
    spec = Spec(description, unit, kind, lower, upper, lower_open, upper_open,
                tuple(choices) if choices is not None else None, length, read_only, nullable)
    return dataclasses.field(default=default, metadata={SPEC_KEY: spec})


def _kind_of(default: Any, description: str) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "float"
    if isinstance(default, str):
        return "str"
    if isinstance(default, (tuple, list)) and default:
        if all(isinstance(v, str) for v in default):
            return "str_list"
        return "float_list"
    raise ValueError(f"cannot infer the kind of parameter '{description}' from default {default!r}: give kind=")


def spec_of(field: dataclasses.Field) -> Spec | None:
    """The :class:`Spec` of a dataclass field (None for a field without one)."""
    return field.metadata.get(SPEC_KEY)


def schema(config_type: type) -> Iterator[tuple[str, Spec, Any]]:
    """``(field name, spec, default)`` of every described field of a config dataclass, in order."""
    for f in dataclasses.fields(config_type):
        spec = spec_of(f)
        if spec is not None:
            yield f.name, spec, f.default


def validate_fields(instance: Any) -> None:
    """Check every described field of a frozen dataclass and store the converted values.

    Called first in ``__post_init__``; cross-field rules follow it there.
    """
    for name, spec, _ in schema(type(instance)):
        object.__setattr__(instance, name, spec.check(name, getattr(instance, name)))


@dataclass(frozen=True)
class Section:
    """One config dataclass exposed as the node parameters ``<prefix><field>``.

    Attributes
    ----------
    prefix : str
        ``""`` for top-level options, ``"mpc."`` for a nested block.
    config_type : type
        A frozen dataclass whose fields are declared with :func:`param`.
    """

    prefix: str
    config_type: type


@dataclass(frozen=True)
class NodeSchema:
    """Every parameter of one node: its sections in order, and a summary for the generated files."""

    name: str
    summary: str
    sections: tuple[Section, ...]

    def parameters(self) -> Iterator[tuple[str, Spec, Any]]:
        """``(ROS name, spec, default)`` of every parameter, in declaration order."""
        for section in self.sections:
            for name, spec, default in schema(section.config_type):
                yield section.prefix + name, spec, default
