"""Validation helpers for config dataclasses.

Every error names the field, the value and the allowed range, so that a bad
YAML value is found without reading code.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any, Iterable, Mapping, Sequence


class ConfigError(ValueError):
    """A configuration value is outside its allowed range."""


def format_number(value: float) -> str:
    """A bound as people write it: exact integers up to 1e5, short floats otherwise (``1e6``, ``0.01``)."""
    if isinstance(value, int):
        return str(value)
    if math.isfinite(value) and float(value).is_integer() and abs(value) < 1e5:
        return str(int(value))
    return f"{value:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def interval_text(lower: float | None, upper: float | None, lower_open: bool = False, upper_open: bool = False) -> str:
    """``[a, b]``, ``(a, b]``...; a missing end is infinite and open."""
    lo = "-inf" if lower is None else format_number(lower)
    hi = "inf" if upper is None else format_number(upper)
    left = "(" if lower_open or lower is None else "["
    right = ")" if upper_open or upper is None else "]"
    return f"{left}{lo}, {hi}{right}"


def _fail(name: str, value: Any, allowed: str) -> None:
    raise ConfigError(f"{name} = {value!r} is invalid: allowed {allowed}")


def require_finite(name: str, value: Any) -> float:
    """Return ``value`` as float, or raise if it is not a finite number."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        _fail(name, value, "a finite number")
    if isinstance(value, bool) or not math.isfinite(number):
        _fail(name, value, "a finite number")
    return number


def require_range(
    name: str,
    value: Any,
    lower: float | None = None,
    upper: float | None = None,
    lower_open: bool = False,
    upper_open: bool = False,
) -> float:
    """Check ``lower <= value <= upper`` (open ends when asked)."""
    number = require_finite(name, value)
    text = interval_text(lower, upper, lower_open, upper_open)
    if lower is not None and (number < lower or (lower_open and number == lower)):
        _fail(name, value, text)
    if upper is not None and (number > upper or (upper_open and number == upper)):
        _fail(name, value, text)
    return number


def require_positive(name: str, value: Any, upper: float | None = None) -> float:
    """Check ``0 < value <= upper``."""
    return require_range(name, value, 0.0, upper, lower_open=True)


def require_int_range(name: str, value: Any, lower: int, upper: int) -> int:
    """Check that ``value`` is an integer with ``lower <= value <= upper``."""
    if isinstance(value, bool) or not isinstance(value, (int,)) and not (
        isinstance(value, float) and value.is_integer()
    ):
        _fail(name, value, f"an integer in [{lower}, {upper}]")
    number = int(value)
    if not lower <= number <= upper:
        _fail(name, value, f"an integer in [{lower}, {upper}]")
    return number


def require_vector(
    name: str,
    value: Any,
    length: int,
    lower: float | None = None,
    upper: float | None = None,
    lower_open: bool = False,
    upper_open: bool = False,
) -> tuple[float, ...]:
    """Check a sequence of ``length`` finite numbers within a range."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, Iterable)):
        _fail(name, value, f"a list of {length} numbers")
    items = list(value)
    if len(items) != length:
        _fail(name, value, f"a list of exactly {length} numbers")
    return tuple(
        require_range(f"{name}[{i}]", item, lower, upper, lower_open=lower_open, upper_open=upper_open)
        for i, item in enumerate(items)
    )


def require_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    """Check that ``value`` is one of ``choices``."""
    options = list(choices)
    if value not in options:
        _fail(name, value, "one of " + ", ".join(options))
    return str(value)


def config_from_mapping(config_type: type, values: Mapping[str, Any] | None, section: str) -> Any:
    """Build a validated config dataclass from a mapping (YAML section).

    Unknown keys are an error naming the key and the allowed ones; lists
    become tuples; a field's own error is prefixed with ``section``.
    """
    values = dict(values or {})
    allowed = {f.name for f in fields(config_type)}
    for key in values:
        if key not in allowed:
            raise ConfigError(
                f"{section}.{key} = {values[key]!r} is invalid: unknown parameter; allowed "
                + (", ".join(sorted(allowed)) or "none")
            )
    converted = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    try:
        return config_type(**converted)
    except ConfigError as exc:
        raise ConfigError(f"{section}.{exc}") from None
