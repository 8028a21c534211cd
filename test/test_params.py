"""One schema per config: validation, `mwmr params`, and the shipped YAML files generated from it."""

from __future__ import annotations

import dataclasses
import re

import pytest
import yaml

from conftest import REPO, mwmr
from mwmr_control.compensation import WheelLimits
from mwmr_control.model import MecanumParams
from mwmr_control.mpc import MpcConfig
from mwmr_control.observers import OBSERVERS
from mwmr_control.schema import schema
from mwmr_control.validation import ConfigError
from mwmr_sim.plant import PlantConfig
from mwmr_sim.ros_yaml import ALL_NODES, parameters_for_node
from mwmr_sim.tools.params import NODE_SCHEMAS, yaml_text

CONFIGS = [MecanumParams, MpcConfig, WheelLimits, PlantConfig, *(c for _, c in OBSERVERS.values())]


@pytest.mark.parametrize("name", sorted(NODE_SCHEMAS))
def test_committed_parameter_files_equal_the_generated_ones(name):
    committed = (REPO / "config" / f"{name}.yaml").read_text()
    assert committed == yaml_text(NODE_SCHEMAS[name]), f"config/{name}.yaml is stale: run `mwmr params --write-config`"


@pytest.mark.parametrize("name", sorted(NODE_SCHEMAS))
def test_generated_file_holds_every_default_under_the_wildcard_key(name):
    node = NODE_SCHEMAS[name]
    data = yaml.safe_load(yaml_text(node))
    assert list(data) == [ALL_NODES]
    values = parameters_for_node(data, name)
    for param, spec, default in node.parameters():
        node_value = values
        for part in param.split("."):
            node_value = node_value.get(part) if isinstance(node_value, dict) else None
        if default is None or default == ():
            assert node_value is None, param  # rcl cannot read null or empty lists: written as a comment
        elif isinstance(default, tuple):
            assert tuple(node_value) == default, param
        else:
            assert node_value == default and type(node_value) is type(default), param


@pytest.mark.parametrize("name", sorted(NODE_SCHEMAS))
def test_every_numeric_parameter_has_a_unit_and_a_closed_description(name):
    for param, spec, _ in NODE_SCHEMAS[name].parameters():
        assert spec.description and not spec.description.endswith("."), param
        if spec.numeric:
            assert spec.unit, param
            assert spec.lower is not None and spec.upper is not None, param
            assert re.search(r"\[[^\]]+\]$", spec.full_description()), param


@pytest.mark.parametrize("config_type", CONFIGS, ids=lambda c: c.__name__)
def test_defaults_are_valid_and_every_out_of_range_value_is_named(config_type):
    config_type()  # the defaults pass their own checks
    for name, spec, default in schema(config_type):
        if not spec.numeric:
            continue
        above = spec.upper + max(1.0, abs(spec.upper))
        bad = above if spec.kind != "float_list" else tuple([above] * (spec.length or 1))
        if spec.kind == "int":
            bad = int(above)
        with pytest.raises(ConfigError) as info:
            config_type(**{name: bad})
        text = str(info.value)
        assert text.startswith(f"{name}") and "is invalid: allowed" in text, text
        for value in (float("nan"), float("inf")):
            wrong = value if spec.kind != "float_list" else tuple([value] * (spec.length or 1))
            with pytest.raises(ConfigError):
                config_type(**{name: wrong})


def test_error_text_names_parameter_value_and_range():
    with pytest.raises(ConfigError, match=r"^max_wheel_speed_rad_s = -1\.0 is invalid: allowed \(0, 10000\]$"):
        WheelLimits(max_wheel_speed_rad_s=-1.0)
    with pytest.raises(ConfigError, match=r"control_horizon = 9 is invalid: allowed an integer in \[1, 5\]"):
        MpcConfig(control_horizon=9)
    with pytest.raises(ConfigError, match=r"state_weights\[2\] = -1 is invalid: allowed \[0, 1e9\]"):
        MpcConfig(state_weights=(1, 1, -1, 1, 1, 1))


def test_params_command_prints_the_table_and_a_loadable_yaml(tmp_path):
    result = mwmr("params", "mpc_node", timeout=120)
    assert result.returncode == 0, result.stderr
    header = result.stdout.splitlines()[0].split()
    assert header == ["name", "type", "default", "unit", "range", "live", "description"]
    line = next(r for r in result.stdout.splitlines() if r.startswith("limits.max_wheel_speed_rad_s"))
    assert "double" in line and "20.0" in line and "rad/s" in line and "(0, 10000]" in line and " yes " in line
    out = tmp_path / "observer.yaml"
    assert mwmr("params", "observer_node", "--yaml", str(out), timeout=120).returncode == 0
    assert out.read_text() == yaml_text(NODE_SCHEMAS["observer_node"])
    unknown = mwmr("params", "no_such_node", timeout=120)
    assert unknown.returncode == 2 and "invalid choice" in unknown.stderr


def test_defaults_are_stated_once_scenarios_only_state_differences():
    """Scenario files restate no default (the one place is the dataclass)."""
    for path in (REPO / "config" / "scenarios").glob("*.yaml"):
        data = yaml.safe_load(path.read_text())
        for section, config_type in (("robot", MecanumParams), ("mpc", MpcConfig), ("limits", WheelLimits),
                                     ("plant", PlantConfig)):
            for key, value in (data.get(section) or {}).items():
                default = {f.name: f.default for f in dataclasses.fields(config_type)}[key]
                assert value != default and tuple(value) if isinstance(value, list) else value != default, \
                    f"{path.name}: {section}.{key} restates the default {default!r}"
