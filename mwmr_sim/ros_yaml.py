"""Write ROS parameter files: block mappings, lists of scalars inline (``[1.0, 2.0]``)."""

from __future__ import annotations

from typing import Any

import yaml


class _Dumper(yaml.SafeDumper):
    pass


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flow = all(not isinstance(v, (dict, list)) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)
_Dumper.add_representer(tuple, _represent_list)


def dump_parameters(node: str, values: dict[str, Any], header: str = "") -> str:
    """``<node>: ros__parameters: values`` as YAML text (``header`` lines become comments)."""
    comments = "".join(f"# {line}\n" for line in header.splitlines())
    body = yaml.dump({node: {"ros__parameters": values}}, Dumper=_Dumper, sort_keys=False,
                     default_flow_style=False, width=120)
    return comments + body


def ros_string_list(values: list[str]) -> str:
    """A ``-p name:=[...]`` value for a string-array parameter (``['']`` when empty)."""
    return "[" + ",".join(f"'{v}'" for v in values) + "]" if values else "['']"
