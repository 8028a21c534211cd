"""Each node alone, as a real process, against scripted peers over real DDS."""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest

from conftest import next_domain_id

pytest.importorskip("rclpy")

from mwmr_control.model import coupling_residual  # noqa: E402
from mwmr_control.nodes.conversions import (  # noqa: E402
    DEFAULT_WHEEL_JOINTS,
    contract_qos,
    joint_state_to_wheels,
    make_joint_state,
    make_odometry,
    make_reference_trajectory,
    make_twist_stamped,
)
from mwmr_sim.scenario import load_scenario  # noqa: E402


class ScriptedPeers:
    """Plays plant, reference and observer for a lone mpc_node (real-time mode)."""

    def __init__(self, probe):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import TwistStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        qos = contract_qos(False)
        node = probe.node
        self.probe = probe
        self.odom_pub = node.create_publisher(Odometry, "odom", qos)
        self.ref_pub = node.create_publisher(MultiDOFJointTrajectory, "reference/trajectory", qos)
        self.est_pub = node.create_publisher(TwistStamped, "disturbance_estimate", qos)
        self.commands: list[tuple[float, np.ndarray]] = []
        self.diagnostics: list[dict] = []
        node.create_subscription(JointState, "wheel_commands", self._on_command, qos)
        node.create_subscription(DiagnosticArray, "mpc/status", self._on_diag, qos)
        self.reference = load_scenario("rectangle").reference
        self.send_odom = True
        self.send_estimate = True
        self.nan_odom = False
        self.t = 0.0
        node.create_timer(0.1, self._tick)

    def _on_command(self, msg):
        _, wheels = joint_state_to_wheels(msg, DEFAULT_WHEEL_JOINTS)
        self.commands.append((time.monotonic(), wheels))

    def _on_diag(self, msg):
        for status in msg.status:
            self.diagnostics.append({"name": status.name, "message": status.message,
                                     **{kv.key: kv.value for kv in status.values}})

    def matched(self) -> bool:
        return (self.odom_pub.get_subscription_count() >= 1 and self.ref_pub.get_subscription_count() >= 1
                and self.est_pub.get_subscription_count() >= 1)

    def _tick(self):
        now_ns = self.probe.node.get_clock().now().nanoseconds
        horizon = self.reference.horizon(self.t, 10, 0.1)
        self.ref_pub.publish(make_reference_trajectory(now_ns, horizon, 0.1))
        if self.send_estimate:
            self.est_pub.publish(make_twist_stamped(now_ns, np.array([0.05, -0.02, 0.01])))
        if self.send_odom:
            pose = horizon[0, :3] + np.array([0.05, -0.03, 0.01])
            if self.nan_odom:
                pose = np.array([math.nan, 0.0, 0.0])
            self.odom_pub.publish(make_odometry(now_ns, pose, np.zeros(3)))
            self.last_odom = time.monotonic()
        self.t += 0.1


def test_mpc_node_answers_with_bounded_commands_and_stops_when_odometry_stops(node_processes, probe_factory):
    domain = next_domain_id()
    mpc = node_processes("mwmr_control.nodes.mpc_node", "-p", "odom_timeout_s:=0.5", domain_id=domain)
    probe = probe_factory(domain)
    peers = ScriptedPeers(probe)
    assert probe.spin_until(peers.matched, 30.0), mpc.output()
    assert probe.spin_until(lambda: len(peers.commands) >= 15, 20.0), mpc.output()
    commands = np.array([c for _, c in peers.commands])
    assert np.all(np.isfinite(commands))
    assert np.max(np.abs(commands)) <= 20.0 + 1e-9
    assert np.max(np.abs(coupling_residual(commands))) <= 1e-9
    assert np.max(np.abs(commands[-5:])) > 0.1  # really tracking, not stopped
    assert any(d.get("compensation") == "on" for d in peers.diagnostics if d["name"] == "mpc_node: step")
    # Odometry stops: braking starts within the timeout (0.5 s) plus one watchdog period (0.05 s) and
    # ramps down at the acceleration limit (20 rad/s^2) to zero.
    peers.send_odom = False
    stopped_at = peers.last_odom
    moving = float(np.max(np.abs(commands[-1])))
    assert probe.spin_until(
        lambda: any(t > stopped_at and np.all(c == 0.0) for t, c in peers.commands), 5.0)
    first_brake = min(t for t, c in peers.commands if t > stopped_at + 0.4)
    first_zero = min(t for t, c in peers.commands if t > stopped_at and np.all(c == 0.0))
    assert first_brake - stopped_at <= 0.5 + 0.05 + 0.25  # 0.25 s allowance for DDS and scheduling
    assert first_zero - stopped_at <= 0.5 + moving / 20.0 + 0.05 + 0.25
    assert probe.spin_until(lambda: any(d.get("reason") == "odom_stale" for d in peers.diagnostics), 5.0)


def test_mpc_node_never_publishes_non_finite_values(node_processes, probe_factory):
    domain = next_domain_id()
    node_processes("mwmr_control.nodes.mpc_node", domain_id=domain)
    probe = probe_factory(domain)
    peers = ScriptedPeers(probe)
    peers.nan_odom = True
    assert probe.spin_until(peers.matched, 30.0)
    assert probe.spin_until(lambda: len(peers.commands) >= 5, 20.0)
    commands = np.array([c for _, c in peers.commands])
    assert np.all(np.isfinite(commands)) and np.all(commands == 0.0)
    assert probe.spin_until(lambda: any(d.get("reason") == "odom_non_finite" for d in peers.diagnostics), 5.0)


def test_mpc_runs_uncompensated_without_estimate_and_says_so(node_processes, probe_factory):
    domain = next_domain_id()
    node_processes("mwmr_control.nodes.mpc_node", "-p", "estimate_timeout_s:=0.3", domain_id=domain)
    probe = probe_factory(domain)
    peers = ScriptedPeers(probe)
    peers.send_estimate = False
    assert probe.spin_until(peers.matched, 30.0)

    def steps() -> list[dict]:
        return [d for d in peers.diagnostics if d["name"] == "mpc_node: step" and "compensation" in d]

    # The first steps may still wait for the reference (discovery order); then it tracks, uncompensated.
    assert probe.spin_until(lambda: sum("WITHOUT compensation" in d["message"] for d in steps()) >= 5, 20.0)
    assert all(d["compensation"] == "off" for d in steps())


def test_invalid_parameter_file_refuses_to_start_naming_the_parameter(tmp_path, node_processes):
    bad = tmp_path / "bad.yaml"
    bad.write_text("mpc_node:\n  ros__parameters:\n    mpc:\n      control_horizon: 9\n")
    proc = node_processes("mwmr_control.nodes.mpc_node", "--params-file", str(bad), domain_id=next_domain_id())
    assert proc.process.wait(timeout=60) == 2
    out = proc.output()
    assert "control_horizon = 9 is invalid: allowed an integer in [1, 5]" in out
    assert "Traceback" not in out


def test_live_parameter_changes_are_validated(node_processes, probe_factory):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    domain = next_domain_id()
    node_processes("mwmr_control.nodes.mpc_node", domain_id=domain)
    probe = probe_factory(domain)
    client = probe.node.create_client(SetParameters, "/mpc_node/set_parameters")
    assert probe.spin_until(client.service_is_ready, 30.0)

    def set_double(name, value):
        request = SetParameters.Request(parameters=[ParameterMsg(
            name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
        return probe.call(client, request).results[0]

    nan = set_double("limits.max_wheel_speed_rad_s", float("nan"))
    assert not nan.successful and "max_wheel_speed_rad_s" in nan.reason
    negative = set_double("limits.max_wheel_acceleration_rad_s2", -1.0)
    assert not negative.successful
    read_only = set_double("mpc.sample_time_s", 0.2)
    assert not read_only.successful
    ok = set_double("limits.max_wheel_speed_rad_s", 12.5)
    assert ok.successful, ok.reason


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_nodes_exit_cleanly_on_signals(node_processes, probe_factory, sig):
    domain = next_domain_id()
    procs = [node_processes(m, domain_id=domain) for m in
             ("mwmr_control.nodes.mpc_node", "mwmr_control.nodes.observer_node", "mwmr_control.nodes.reference_node")]
    probe = probe_factory(domain)
    names = {"mpc_node", "observer_node", "reference_node"}
    assert probe.spin_until(lambda: names <= set(probe.node.get_node_names()), 30.0)
    assert probe.spin_until(lambda: all(" up: " in p.output() for p in procs), 30.0)  # fully constructed
    for proc in procs:
        code = proc.stop(sig, timeout=30.0)
        assert code == 0, proc.output()
        assert "Traceback" not in proc.output()


def test_observer_node_estimates_a_constant_disturbance(node_processes, probe_factory):
    """Scripted plant (lockstep stamps from 0.1 s): the pose drifts by a known body-frame disturbance while the
    wheels stand still."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    domain = next_domain_id()
    node_processes("mwmr_control.nodes.observer_node", "-p", "observer:=neso", "-p", "lockstep:=true",
                   domain_id=domain)
    probe = probe_factory(domain)
    qos = contract_qos(True)
    odom_pub = probe.node.create_publisher(Odometry, "odom", qos)
    wheel_pub = probe.node.create_publisher(JointState, "wheel_commands", qos)
    estimates = []
    probe.node.create_subscription(TwistStamped, "disturbance_estimate",
                                   lambda m: estimates.append([m.twist.linear.x, m.twist.linear.y,
                                                               m.twist.angular.z]), qos)
    assert probe.spin_until(lambda: odom_pub.get_subscription_count() and wheel_pub.get_subscription_count(), 30.0)
    f = np.array([0.04, -0.02, 0.0])
    for k in range(40):
        stamp = (k + 1) * 100_000_000
        wheel_pub.publish(make_joint_state(stamp, DEFAULT_WHEEL_JOINTS, velocity=np.zeros(4)))
        odom_pub.publish(make_odometry(stamp, k * 0.1 * f, np.zeros(3)))
        probe.spin_for(0.01)
    assert probe.spin_until(lambda: len(estimates) >= 40, 10.0)
    np.testing.assert_allclose(estimates[-1], f, atol=1e-9)


def test_qos_is_overridable_with_the_standard_parameters(node_processes, probe_factory):
    """A driver publishing best-effort odometry: `qos_overrides./odom.subscription.reliability`."""
    from rclpy.qos import ReliabilityPolicy

    domain = next_domain_id()
    node_processes("mwmr_control.nodes.mpc_node", "-p", "qos_overrides./odom.subscription.reliability:=best_effort",
                   domain_id=domain)
    probe = probe_factory(domain)
    assert probe.spin_until(lambda: any(i.node_name == "mpc_node" for i in
                                        probe.node.get_subscriptions_info_by_topic("/odom")), 30.0)
    info = next(i for i in probe.node.get_subscriptions_info_by_topic("/odom") if i.node_name == "mpc_node")
    assert info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT


def test_an_encoder_jump_does_not_reach_the_observer(node_processes, probe_factory):
    """wheel_input joint_states: encoder positions that jump (a wrap, a driver restart) would be a mean speed of
    10^4 rad/s over one period; the observer uses the measured velocities instead and says so. Two observers
    (namespaces /clean and /jump) get the same samples but for the jump: their estimates are the same."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    domain = next_domain_id()
    for ns in ("clean", "jump"):
        node_processes("mwmr_control.nodes.observer_node", "-p", "lockstep:=true", "-p", "wheel_input:=joint_states",
                       "-p", "diagnostics_period_s:=0.2", "-r", f"__ns:=/{ns}", domain_id=domain)
    probe = probe_factory(domain)
    qos = contract_qos(True)
    pubs, estimates = {}, {"clean": [], "jump": []}
    for ns in estimates:
        pubs[ns] = (probe.node.create_publisher(Odometry, f"/{ns}/odom", qos),
                    probe.node.create_publisher(JointState, f"/{ns}/joint_states", qos))
        probe.node.create_subscription(TwistStamped, f"/{ns}/disturbance_estimate",
                                       lambda m, ns=ns: estimates[ns].append(
                                           (m.twist.linear.x, m.twist.linear.y, m.twist.angular.z)), qos)
    counts = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: counts.extend(
        kv.value for s in m.status for kv in s.values if kv.key == "count wheels_implausible"), 10)
    assert probe.spin_until(lambda: all(o.get_subscription_count() and j.get_subscription_count()
                                        for o, j in pubs.values()), 30.0)
    speeds = np.array([1.0, 1.2, 0.8, 1.0])
    for k in range(30):
        stamp = (k + 1) * 100_000_000
        for ns, (odom_pub, joint_pub) in pubs.items():
            positions = speeds * 0.1 * k + (1000.0 if ns == "jump" and k >= 15 else 0.0)
            msg = make_joint_state(stamp, DEFAULT_WHEEL_JOINTS, velocity=speeds)
            msg.position = [float(p) for p in positions]
            joint_pub.publish(msg)
            odom_pub.publish(make_odometry(stamp, np.array([0.01 * k, 0.0, 0.0]), np.zeros(3)))
        probe.spin_for(0.01)
    assert probe.spin_until(lambda: len(estimates["clean"]) >= 29 and len(estimates["jump"]) >= 29, 15.0)
    assert probe.spin_until(lambda: any(int(c) >= 1 for c in counts), 10.0), counts
    np.testing.assert_allclose(estimates["jump"], estimates["clean"], atol=1e-9)


def test_realtime_encoder_observer_waits_for_the_joint_state_that_covers_the_odometry(node_processes, probe_factory):
    """Real time, wheel_input joint_states: a base (and the simulated plant) may publish the odometry before the
    joint state of the same instant. The observer waits for it and estimates from the encoder positions, as
    when the joint state comes first: two observers given the two orders publish the same estimates. (The
    velocities in the joint states are 1.5 x the encoders' mean speeds: an observer that did not wait would
    fall back to them and estimate something else.)"""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    domain = next_domain_id()
    orders = ("joint_first", "odom_first")
    for ns in orders:
        node_processes("mwmr_control.nodes.observer_node", "-p", "lockstep:=false", "-p", "wheel_input:=joint_states",
                       "-r", f"__ns:=/{ns}", domain_id=domain)
    probe = probe_factory(domain)
    qos = contract_qos(False)
    pubs, subs, estimates = {}, [], {ns: {} for ns in orders}
    for ns in orders:
        pubs[ns] = (probe.node.create_publisher(Odometry, f"/{ns}/odom", qos),
                    probe.node.create_publisher(JointState, f"/{ns}/joint_states", contract_qos(False, 50)))
        subs.append(probe.node.create_subscription(TwistStamped, f"/{ns}/disturbance_estimate",
                                                   lambda m, ns=ns: estimates[ns].__setitem__(
                                                       m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                                       (m.twist.linear.x, m.twist.linear.y, m.twist.angular.z)), qos))
    assert probe.spin_until(lambda: all(o.get_subscription_count() and j.get_subscription_count()
                                        for o, j in pubs.values()) and all(s.get_publisher_count() for s in subs), 30.0)
    speeds = np.array([1.0, 1.2, 0.8, 1.0])

    def joint_state(k: int, stamp: int) -> JointState:
        msg = make_joint_state(stamp, DEFAULT_WHEEL_JOINTS, velocity=1.5 * speeds)
        msg.position = [float(p) for p in speeds * 0.1 * k]
        return msg

    def run(first_k: int, samples: int) -> list[int]:
        """A joint state, then ``samples`` odometry samples 0.1 s apart in the two orders; their stamps."""
        start = probe.node.get_clock().now().nanoseconds + 100_000_000
        for ns in orders:  # both observers have fresh wheel speeds before the first odometry sample
            pubs[ns][1].publish(joint_state(first_k - 1, start - 100_000_000))
        probe.spin_for(0.1)
        stamps = []
        for i in range(samples):
            k, stamp = first_k + i, start + i * 100_000_000
            stamps.append(stamp)
            joint = joint_state(k, stamp)
            odom = make_odometry(stamp, np.array([0.01 * k, 0.002 * k, 0.001 * k]), np.zeros(3))
            pubs["joint_first"][1].publish(joint)
            pubs["joint_first"][0].publish(odom)
            pubs["odom_first"][0].publish(odom)
            probe.spin_for(0.03)  # the odometry is taken before its joint state exists
            pubs["odom_first"][1].publish(joint)
            probe.spin_until(lambda: probe.node.get_clock().now().nanoseconds >= stamp + 100_000_000, 1.0)
        return stamps

    # A first run while discovery settles (a sample may meet an observer that has no wheel speeds yet), then a
    # pause longer than the observer's max_gap_s (1 s): both restart on the second run's first sample.
    run(0, 5)
    probe.spin_for(1.3)
    stamps = run(6, 20)
    wanted = set(stamps)
    assert probe.spin_until(lambda: all(wanted <= set(e) for e in estimates.values()), 15.0), \
        str({ns: len(wanted & set(e)) for ns, e in estimates.items()})
    for stamp in stamps:
        np.testing.assert_allclose(estimates["odom_first"][stamp], estimates["joint_first"][stamp], atol=1e-12)
    moving = [estimates["joint_first"][stamp] for stamp in stamps[1:]]
    assert np.abs(np.diff(moving, axis=0)).max() > 1e-6  # the estimates change: the comparison means something


def test_lockstep_observer_answers_a_sample_it_has_no_estimate_for(node_processes, probe_factory):
    """Lockstep: an estimate the observer refuses itself (here every non-zero one: a tiny plausibility limit)
    restarts it, and the sample is still answered, with NaN -- "none for t_k", which the MPC's gate refuses --
    so the MPC, which waits for an estimate stamped like the odometry, does not wait for ever."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    domain = next_domain_id()
    observer = node_processes("mwmr_control.nodes.observer_node", "-p", "lockstep:=true", "-p",
                              "estimate_limit_factor:=0.1", domain_id=domain)
    probe = probe_factory(domain)
    qos = contract_qos(True)
    odom_pub = probe.node.create_publisher(Odometry, "odom", qos)
    command_pub = probe.node.create_publisher(JointState, "wheel_commands", qos)
    estimates = {}
    sub = probe.node.create_subscription(TwistStamped, "disturbance_estimate", lambda m: estimates.setdefault(
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, (m.twist.linear.x, m.twist.linear.y, m.twist.angular.z)),
        qos)
    assert probe.spin_until(lambda: odom_pub.get_subscription_count() and command_pub.get_subscription_count()
                            and sub.get_publisher_count(), 30.0)
    samples = [(k, np.array([0.05 * k, 0.0, 0.0])) for k in range(12)]  # 0.5 m/s while the wheels stand still
    samples.append((12, np.array([50.0, 0.0, 0.0])))  # and a jump the gate refuses
    for k, pose in samples:
        stamp = (k + 1) * 100_000_000
        odom_pub.publish(make_odometry(stamp, pose, np.zeros(3)))
        command_pub.publish(make_joint_state(stamp, DEFAULT_WHEEL_JOINTS, velocity=np.zeros(4)))
        assert probe.spin_until(lambda: stamp in estimates, 10.0), (k, estimates, observer.output())
    answers = [estimates[(k + 1) * 100_000_000] for k, _ in samples]
    assert np.all(np.isfinite(answers[0]))  # the first sample starts the observer: estimate 0
    assert any(np.all(np.isnan(a)) for a in answers[1:-1]), answers  # a refused estimate: "none for t_k"
    assert np.all(np.isnan(answers[-1]))  # refused odometry: "none for t_k"


def watch_mpc_answers(probe, qos) -> tuple[dict, dict]:
    """The MPC's wheel commands {stamp: velocities} and its step reasons {stamp: reason}, filled as they arrive."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    commands, reasons = {}, {}
    probe.node.create_subscription(JointState, "wheel_commands", lambda m: commands.setdefault(
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, list(m.velocity)), qos)
    probe.node.create_subscription(DiagnosticArray, "mpc/status", lambda m: reasons.update(
        {int(kv.value): r for s in m.status for kv in s.values if kv.key == "stamp_ns"
         for r in [next(v.value for v in s.values if v.key == "reason")]}), qos)
    return commands, reasons


def test_lockstep_mpc_steps_uncompensated_on_an_estimate_it_refuses(node_processes, probe_factory):
    """Lockstep: the MPC waits for the estimate stamped like the odometry. One it refuses -- NaN (the lockstep
    observer's "none for t_k"), the wrong frame, bytes that do not decode but carry a stamp -- still answers
    that stamp: the step runs uncompensated instead of waiting for ever (with the simulated base)."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from mwmr_control.nodes.conversions import make_twist_stamped

    domain = next_domain_id()
    node_processes("mwmr_control.nodes.mpc_node", "-p", "lockstep:=true", domain_id=domain)
    probe = probe_factory(domain)
    qos = contract_qos(True)
    odom_pub = probe.node.create_publisher(Odometry, "odom", qos)
    ref_pub = probe.node.create_publisher(MultiDOFJointTrajectory, "reference/trajectory", qos)
    est_pub = probe.node.create_publisher(TwistStamped, "disturbance_estimate", qos)
    commands, reasons = watch_mpc_answers(probe, qos)
    assert probe.spin_until(lambda: all(p.get_subscription_count() for p in (odom_pub, ref_pub, est_pub)), 30.0)
    reference = load_scenario("rectangle").reference
    estimates = {
        1: serialize_message(make_twist_stamped(100_000_000, np.array([0.1, 0.0, 0.0]))),
        2: serialize_message(make_twist_stamped(200_000_000, np.full(3, np.nan))),
        3: serialize_message(make_twist_stamped(300_000_000, np.array([0.1, 0.0, 0.0]), "some_other_frame")),
        4: serialize_message(make_twist_stamped(400_000_000, np.array([0.1, 0.0, 0.0])))[:20],
        5: serialize_message(make_twist_stamped(500_000_000, np.array([0.1, 0.0, 0.0]))),
    }
    for k, estimate in estimates.items():
        stamp = k * 100_000_000
        ref_pub.publish(make_reference_trajectory(stamp, reference.horizon(k * 0.1, 10, 0.1), 0.1))
        odom_pub.publish(make_odometry(stamp, reference.horizon(k * 0.1, 0, 0.1)[0, :3], np.zeros(3)))
        est_pub.publish(estimate)
        assert probe.spin_until(lambda: stamp in commands and stamp in reasons, 10.0), (k, commands, reasons)
    assert [reasons[k * 100_000_000] for k in estimates] == ["ok", "uncompensated", "uncompensated",
                                                            "uncompensated", "ok"]
    assert all(np.all(np.isfinite(c)) for c in commands.values())


def test_lockstep_mpc_answers_malformed_odometry_with_a_brake(node_processes, probe_factory):
    """Bytes that do not decode as Odometry but carry a readable stamp: the lockstep MPC answers that stamp
    (the plant waits for it) with a brake, reason odom_malformed; a clean sample after it is tracked."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    domain = next_domain_id()
    node_processes("mwmr_control.nodes.mpc_node", "-p", "lockstep:=true", "-p", "use_estimate:=false",
                   domain_id=domain)
    probe = probe_factory(domain)
    qos = contract_qos(True)
    odom_pub = probe.node.create_publisher(Odometry, "odom", qos)
    ref_pub = probe.node.create_publisher(MultiDOFJointTrajectory, "reference/trajectory", qos)
    commands, reasons = watch_mpc_answers(probe, qos)
    assert probe.spin_until(lambda: odom_pub.get_subscription_count() and ref_pub.get_subscription_count(), 30.0)
    reference = load_scenario("rectangle").reference
    for k, malformed in [(1, False), (2, True), (3, False)]:
        stamp = k * 100_000_000
        ref_pub.publish(make_reference_trajectory(stamp, reference.horizon(k * 0.1, 10, 0.1), 0.1))
        odom = serialize_message(make_odometry(stamp, reference.horizon(k * 0.1, 0, 0.1)[0, :3], np.zeros(3)))
        odom_pub.publish(odom[:40] if malformed else odom)  # the header and a cut-off frame name
        assert probe.spin_until(lambda: stamp in commands and stamp in reasons, 10.0), (k, commands, reasons)
    assert reasons[200_000_000] == "odom_malformed" and reasons[100_000_000] in ("ok", "uncompensated")
    assert reasons[300_000_000] in ("ok", "uncompensated")
