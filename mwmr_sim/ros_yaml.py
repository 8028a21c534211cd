"""ROS 2 parameter files: values from config dataclasses, written the way rcl reads them.

Files are keyed ``/**:`` so that they apply to a node under any namespace
and name (``/robot1/mpc_node`` as well as ``/mpc_node``); lists of scalars
are written inline (``[1.0, 2.0]``); floats always carry a decimal point,
since rcl types a parameter from its text.
"""

from __future__ import annotations

from typing import Any

import yaml

from mwmr_control.schema import schema

#: The key that makes a parameter file apply to every node that loads it.
ALL_NODES = "/**"


class _Dumper(yaml.SafeDumper):
    pass


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flow = all(not isinstance(v, (dict, list)) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)
_Dumper.add_representer(tuple, _represent_list)


def config_parameters(config: Any) -> dict[str, Any]:
    """The parameters of a config dataclass instance as ROS values (unset and empty fields left out)."""
    out: dict[str, Any] = {}
    for name, spec, _ in schema(type(config)):
        value = getattr(config, name)
        if value is None or (isinstance(value, tuple) and not value):
            continue  # rcl cannot read an empty list or a null
        if spec.kind == "float_list":
            value = [float(v) for v in value]
        elif spec.kind == "str_list":
            value = [str(v) for v in value]
        elif spec.kind == "float":
            value = float(value)
        out[name] = value
    return out


def dump_parameters(values: dict[str, Any], header: str = "", node_key: str = ALL_NODES) -> str:
    """``<node_key>: ros__parameters: values`` as YAML text (``header`` lines become comments)."""
    comments = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    body = yaml.dump({node_key: {"ros__parameters": values}}, Dumper=_Dumper, sort_keys=False,
                     default_flow_style=False, width=120)
    return comments + body


def scalar_text(value: Any) -> str:
    """One YAML scalar or inline list as rcl reads it (``1.0e-07``, ``true``, ``[1.0, 2.0]``)."""
    text = yaml.dump(value, Dumper=_Dumper, default_flow_style=True, width=10_000)
    return text.strip().removesuffix("...").strip()


def parameters_for_node(data: dict[str, Any], node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` a file gives node ``node_name`` (any namespace), merged as rcl does.

    Blocks keyed ``/**``, ``/**/<node>``, ``<node>`` or ``/<ns>/<node>`` apply;
    a later, more specific block wins. A plain mapping without any
    ``ros__parameters`` block is returned as it is.
    """
    blocks = [(key, value) for key, value in data.items()
              if isinstance(value, dict) and isinstance(value.get("ros__parameters"), dict)]
    if not blocks:
        return dict(data)
    merged: dict[str, Any] = {}
    for key, value in blocks:
        if key == ALL_NODES or key.rsplit("/", 1)[-1] == node_name:
            _merge(merged, value["ros__parameters"])
    return merged


def _merge(into: dict[str, Any], update: dict[str, Any]) -> None:
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value


def ros_string_list(values: list[str] | tuple[str, ...]) -> str:
    """A ``-p name:=[...]`` value for a string-array parameter (``['']`` when empty)."""
    return "[" + ",".join(f"'{v}'" for v in values) + "]" if values else "['']"
