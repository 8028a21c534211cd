"""Every node's parameters over ROS: descriptors from the schema, refusals that name the allowed range."""

from __future__ import annotations

import pytest

from conftest import next_domain_id

pytest.importorskip("rclpy")

from rclpy.parameter import Parameter  # noqa: E402

from mwmr_control.validation import interval_text  # noqa: E402
from mwmr_sim.tools.params import NODE_SCHEMAS  # noqa: E402

MODULES = {
    "mpc_node": "mwmr_control.nodes.mpc_node",
    "observer_node": "mwmr_control.nodes.observer_node",
    "reference_node": "mwmr_control.nodes.reference_node",
    "plant_node": "mwmr_sim.nodes.plant_node",
    "recorder_node": "mwmr_sim.nodes.recorder_node",
    "replay_node": "mwmr_sim.nodes.replay_node",
}


def _tiny_log(path):
    from rclpy.serialization import serialize_message

    from mwmr_control.nodes.conversions import make_odometry
    from mwmr_sim.mcap_io import Ros2McapWriter

    with Ros2McapWriter(path) as writer:
        channel = writer.add_channel("/nobody_listens/odom", "nav_msgs/msg/Odometry")  # keeps replay waiting
        writer.write(channel, serialize_message(make_odometry(0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])), 1, 1)
    return path


def _out_of_range(spec):
    """A value just outside the spec's range, of the parameter's ROS type."""
    above = spec.upper + max(1.0, abs(spec.upper))
    if spec.kind == "int":
        return Parameter.Type.INTEGER, int(above)
    if spec.kind == "float":
        return Parameter.Type.DOUBLE, float(above)
    return Parameter.Type.DOUBLE_ARRAY, [float(above)] * (spec.length or 1)


@pytest.fixture(scope="module")
def all_nodes(tmp_path_factory):
    """The six nodes, each its own process, on one private domain."""
    from conftest import NodeProcess
    import sys

    tmp = tmp_path_factory.mktemp("params")
    domain = next_domain_id()
    extra = {"recorder_node": ["-p", f"output:={tmp / 'rec.mcap'}", "-p", "topics:=['/odom']"],
             "replay_node": ["-p", f"input:={_tiny_log(tmp / 'tiny.mcap')}", "-p", "wait_for_subscribers_s:=600.0"]}
    procs = {name: NodeProcess([sys.executable, "-m", module, "--ros-args", *extra.get(name, [])], domain,
                               tmp / f"{name}.log") for name, module in MODULES.items()}
    yield domain, procs
    for proc in procs.values():
        proc.stop()


def test_every_parameter_is_described_from_the_schema_and_refused_outside_its_range(all_nodes, probe_factory):
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, ListParameters, SetParameters

    domain, procs = all_nodes
    probe = probe_factory(domain)
    assert probe.spin_until(lambda: set(MODULES) <= set(probe.node.get_node_names()), 60.0), \
        {n: p.output()[-500:] for n, p in procs.items()}

    def call(client, request):
        assert probe.spin_until(client.service_is_ready, 30.0)
        return probe.call(client, request)  # list/describe/get: safe to ask again

    for node, schema in NODE_SCHEMAS.items():
        specs = {name: spec for name, spec, _ in schema.parameters()}
        listed = call(probe.node.create_client(ListParameters, f"/{node}/list_parameters"),
                      ListParameters.Request()).result.names
        assert set(specs) <= set(listed), (node, set(specs) - set(listed))
        described = call(probe.node.create_client(DescribeParameters, f"/{node}/describe_parameters"),
                         DescribeParameters.Request(names=list(specs))).descriptors
        setter = probe.node.create_client(SetParameters, f"/{node}/set_parameters")
        for desc in described:
            spec = specs[desc.name]
            assert desc.description == spec.full_description() and desc.read_only == spec.read_only, desc.name
            if not spec.numeric:
                continue
            assert desc.description.endswith(f"[{spec.unit}]"), desc.name
            ranges = desc.integer_range if spec.kind == "int" else desc.floating_point_range
            assert len(ranges) == 1 and ranges[0].from_value == spec.lower and ranges[0].to_value == spec.upper, \
                desc.name
            kind, value = _out_of_range(spec)
            result = call(setter, SetParameters.Request(parameters=[Parameter(desc.name, kind, value).to_parameter_msg()]))
            outcome = result.results[0]
            assert not outcome.successful, (node, desc.name)
            interval = interval_text(spec.lower, spec.upper, spec.lower_open, spec.upper_open)
            assert "is invalid: allowed" in outcome.reason and interval in outcome.reason, \
                (node, desc.name, outcome.reason)
            assert desc.type != ParameterType.PARAMETER_NOT_SET
    for proc in procs.values():
        assert proc.process.poll() is None, proc.output()


def test_live_settable_parameters_accept_a_valid_value_and_refuse_nan(all_nodes, probe_factory):
    from rcl_interfaces.srv import SetParameters

    domain, _ = all_nodes
    probe = probe_factory(domain, "probe_live")
    setter = probe.node.create_client(SetParameters, "/mpc_node/set_parameters")
    assert probe.spin_until(setter.service_is_ready, 30.0)

    def set_one(name, value):
        kind = Parameter.Type.DOUBLE if isinstance(value, float) else Parameter.Type.DOUBLE_ARRAY
        return probe.call(setter, SetParameters.Request(parameters=[Parameter(name, kind, value).to_parameter_msg()])) \
            .results[0]

    for name in ("odom_timeout_s", "reference_timeout_s", "estimate_timeout_s", "limits.max_wheel_speed_rad_s"):
        for bad in (float("nan"), float("inf"), -1.0, 0.0):
            outcome = set_one(name, bad)
            assert not outcome.successful and "allowed" in outcome.reason, (name, bad, outcome.reason)
    assert set_one("odom_timeout_s", 0.3).successful
    bad_vector = set_one("mpc.state_weights", [1.0, 1.0, float("nan"), 1.0, 1.0, 1.0])
    assert not bad_vector.successful and "mpc.state_weights[2] = nan is invalid" in bad_vector.reason
