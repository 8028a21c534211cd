"""Exit, lifecycle and configuration safety of the nodes, and the acceleration limit at 50 Hz odometry."""

from __future__ import annotations

import signal
import sys
import time

import numpy as np
import pytest

from conftest import NodeProcess, next_domain_id
from safety_world import World, check_command_stream

pytest.importorskip("rclpy")

from mwmr_control.compensation import WheelLimits  # noqa: E402

MPC = [sys.executable, "-m", "mwmr_control.nodes.mpc_node", "--ros-args"]


def start_world(node_processes, probe_factory, *params: str, odom_rate_hz: float = 10.0, name: str = "mpc"):
    domain = next_domain_id()
    node = node_processes("mwmr_control.nodes.mpc_node", *params, domain_id=domain, name=name)
    probe = probe_factory(domain)
    world = World(probe, odom_rate_hz=odom_rate_hz)
    assert probe.spin_until(world.matched, 30.0), node.output()
    return node, probe, world


def moving(world: World) -> bool:
    return bool(world.commands) and float(np.max(np.abs(world.commands[-1].wheels))) > 0.5


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_puts_zero_on_every_command_output_and_exits_0(node_processes, probe_factory, sig):
    from std_msgs.msg import Float64MultiArray
    from geometry_msgs.msg import TwistStamped

    from mwmr_control.nodes.conversions import contract_qos

    node, probe, world = start_world(node_processes, probe_factory, "-p", "publish_controller_commands:=true",
                                     "-p", "twist_output:=twist_stamped")
    arrays, twists = [], []
    probe.node.create_subscription(Float64MultiArray, "controller_commands", lambda m: arrays.append(list(m.data)),
                                   contract_qos(False))
    probe.node.create_subscription(TwistStamped, "cmd_vel", lambda m: twists.append(m), contract_qos(False))
    world.reference_filter = None
    # Start away from the reference so the wheels really turn.
    world.pose = world.pose + np.array([-0.3, 0.2, 0.0])
    assert probe.spin_until(lambda: moving(world) and arrays and twists, 20.0), node.output()
    assert twists[-1].header.frame_id == "base_link"
    node.process.send_signal(sig)
    assert probe.spin_until(lambda: node.process.poll() is not None, 20.0)
    probe.spin_for(0.3)
    assert node.process.returncode == 0, node.output()
    assert np.all(world.commands[-1].wheels == 0.0)
    assert arrays[-1] == [0.0] * 4
    t = twists[-1].twist
    assert (t.linear.x, t.linear.y, t.angular.z) == (0.0, 0.0, 0.0)
    assert "Traceback" not in node.output()


def test_deactivation_zeroes_the_wheels_and_autostart_false_waits(node_processes, probe_factory):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    node, probe, world = start_world(node_processes, probe_factory, "-p", "autostart:=false")
    world.pose = world.pose + np.array([-0.3, 0.2, 0.0])
    change = probe.node.create_client(ChangeState, "/mpc_node/change_state")
    state = probe.node.create_client(GetState, "/mpc_node/get_state")
    assert probe.spin_until(lambda: change.service_is_ready() and state.service_is_ready(), 20.0)

    def call(client, request):
        future = client.call_async(request)
        assert probe.spin_until(future.done, 10.0)
        return future.result()

    assert call(state, GetState.Request()).current_state.label == "unconfigured"
    probe.spin_for(1.0)  # inactive: zeros every T/2, never a tracking command
    assert world.commands and all(np.all(c.wheels == 0.0) for c in world.commands)
    assert call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))).success
    assert call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE))).success
    assert probe.spin_until(lambda: moving(world), 10.0)
    assert call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_DEACTIVATE))).success
    deactivated = time.monotonic()
    probe.spin_for(0.5)
    after = [c for c in world.commands if c.received_s > deactivated]
    assert after and all(np.all(c.wheels == 0.0) for c in after)
    assert call(state, GetState.Request()).current_state.label == "inactive"


@pytest.mark.parametrize("rate_hz", [10.0, 50.0])
def test_acceleration_limit_is_per_second_whatever_the_odometry_rate(node_processes, probe_factory, rate_hz):
    node, probe, world = start_world(node_processes, probe_factory, odom_rate_hz=rate_hz, name=f"mpc{int(rate_hz)}")
    world.pose = world.pose + np.array([-1.0, 1.0, 0.5])  # far off: the controller accelerates hard
    probe.spin_for(3.0)
    world.send_odom = False  # and a stop at the end
    probe.spin_for(1.5)
    stream = check_command_stream(world.commands, WheelLimits())
    assert stream["above_acceleration_limit"] == 0 and stream["stamps_backwards"] == 0, stream
    assert stream["max_acceleration_rad_s2"] > 10.0  # the limit was really exercised
    stamps = np.array([int(s["stamp_ns"]) for s in world.statuses if s["reason"] in ("ok", "uncompensated")])
    periods = np.diff(stamps) / 1e9
    assert np.median(periods) == pytest.approx(0.1, rel=0.1)  # control at 1/T, not at the odometry rate
    assert node.process.poll() is None


def test_two_controllers_on_one_domain_are_reported(node_processes, probe_factory):
    node, probe, world = start_world(node_processes, probe_factory)
    second = node_processes("mwmr_control.nodes.mpc_node", "-r", "__node:=mpc_node_b",
                            domain_id=probe.context.get_domain_id(), name="mpc_b")
    assert probe.spin_until(lambda: any(d.get("reason") == "another_publisher" for d in world.diagnostics),
                            20.0), second.output()


@pytest.mark.parametrize("text, expected", [
    ("/**:\n  ros__parameters:\n    limits:\n      max_wheel_sped_rad_s: 15.0\n",
     "limits.max_wheel_sped_rad_s = 15.0 is invalid: mpc_node has no such parameter; did you mean "
     "limits.max_wheel_speed_rad_s?"),
    ("/**:\n  ros__parameters:\n    odom_timeout_s: .nan\n", "odom_timeout_s = nan is invalid: allowed [0.01, 60]"),
    ("/**:\n  ros__parameters:\n    odom_timeout_s: .inf\n", "odom_timeout_s = inf is invalid: allowed [0.01, 60]"),
    ("/**:\n  ros__parameters:\n    odom_timeout_s: -1.0\n", "odom_timeout_s = -1.0 is invalid: allowed [0.01, 60]"),
    ("/**:\n  ros__parameters:\n    limits: [\n", "line 4, column 1: invalid YAML"),
])
def test_configuration_cannot_slip(tmp_path, text, expected):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    node = NodeProcess([*MPC, "--params-file", str(path)], next_domain_id(), tmp_path / "bad.log")
    try:
        assert node.process.wait(timeout=60) == 2
    finally:
        node.stop()
    out = node.output()
    assert expected in out and "Traceback" not in out and len(out.strip().splitlines()) == 1, out


def test_observer_refuses_duplicate_joints_and_restarts_once_when_the_clock_goes_back(node_processes,
                                                                                      probe_factory):
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    from mwmr_control.model import DEFAULT_WHEEL_JOINTS
    from mwmr_control.nodes.conversions import contract_qos, make_joint_state, make_odometry

    domain = next_domain_id()
    node = node_processes("mwmr_control.nodes.observer_node", "-p", "lockstep:=true", "-p",
                          "diagnostics_period_s:=0.2", domain_id=domain, name="observer")
    probe = probe_factory(domain)
    qos = contract_qos(True)
    odom_pub = probe.node.create_publisher(Odometry, "odom", qos)
    wheel_pub = probe.node.create_publisher(JointState, "wheel_commands", qos)
    estimates, diagnostics = [], []
    probe.node.create_subscription(TwistStamped, "disturbance_estimate", lambda m: estimates.append(m), qos)
    from diagnostic_msgs.msg import DiagnosticArray
    probe.node.create_subscription(DiagnosticArray, "/diagnostics",
                                   lambda m: diagnostics.extend({kv.key: kv.value for kv in s.values}
                                                                for s in m.status), 10)
    assert probe.spin_until(lambda: odom_pub.get_subscription_count() and wheel_pub.get_subscription_count(), 30.0)

    def send(stamp, duplicate=False):
        wheel_pub.publish(make_joint_state(stamp, DEFAULT_WHEEL_JOINTS, velocity=np.zeros(4)))
        if duplicate:  # the last one would win: refused instead
            names = list(DEFAULT_WHEEL_JOINTS) + [DEFAULT_WHEEL_JOINTS[0]]
            wheel_pub.publish(make_joint_state(stamp + 50_000_000, names, velocity=np.ones(5)))
        odom_pub.publish(make_odometry(stamp, np.zeros(3), np.zeros(3)))
        probe.spin_for(0.02)

    def stamps() -> set[int]:
        return {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in estimates}

    for k in range(10):
        send(k * 100_000_000, duplicate=(k == 5))
    # The first run processed before the second starts: lockstep handles samples in stamp order, so two runs
    # still queued together (odometry ahead of its commands on a loaded machine) would interleave, no reset.
    first_run = {k * 100_000_000 for k in range(10)}
    assert probe.spin_until(lambda: first_run <= stamps(), 10.0), sorted(stamps())
    for k in range(10):  # a new simulation: the clock starts again at 0
        send(k * 100_000_000 + 1)
    # The observer goes on estimating in the new run (it once stalled there, waiting for a deleted command).
    new_run = {k * 100_000_000 + 1 for k in range(10)}
    assert probe.spin_until(lambda: new_run <= stamps(), 10.0), sorted(stamps())
    probe.spin_until(lambda: diagnostics and int(diagnostics[-1].get("count observer_clock_back", 0)) >= 1, 5.0)
    probe.spin_for(0.5)  # two more diagnostics periods: a second restart would show
    counts = diagnostics[-1]
    assert int(counts.get("count wheels_joint_names", 0)) == 1
    assert int(counts.get("count observer_clock_back", 0)) == 1  # once, not at every later sample
    assert node.process.poll() is None
