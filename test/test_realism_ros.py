"""plant_node with the realism options, against a scripted controller over real DDS.

Lockstep: the node hands out exactly what the batch runner's simulated base
does (one odometry per period, the newest delivered, stamped with its
measurement time; the period's joint states). Real time: every sample goes
out at its delivery time, at the odometry rate.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import next_domain_id

pytest.importorskip("rclpy")

from mwmr_control.nodes.conversions import (  # noqa: E402
    DEFAULT_WHEEL_JOINTS,
    contract_qos,
    joint_state_to_wheels,
    make_joint_state,
    odometry_to_arrays,
)
from mwmr_sim.scenario import load_scenario  # noqa: E402
from mwmr_sim.simulated_base import SimulatedBase  # noqa: E402

COMMAND = np.array([1.5, 1.0, 1.2, 1.3])


def command_at(k: int) -> np.ndarray:
    """A varying command (exercises the drives' lag and acceleration limit)."""
    return COMMAND + 0.5 * np.sin(0.7 * k + np.arange(4))


class ScriptedController:
    """Answers every odometry message with a wheel command stamped like it (the lockstep contract)."""

    def __init__(self, probe, lockstep: bool):
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import JointState

        qos = contract_qos(lockstep)
        self.lockstep = lockstep
        self.command_pub = probe.node.create_publisher(JointState, "wheel_commands", qos)
        self.odom: list[tuple[int, np.ndarray]] = []
        self.odom_received_ns: list[int] = []
        self.joints: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.clock = probe.node.get_clock()
        probe.node.create_subscription(Odometry, "odom", self._on_odom, qos)
        # Five samples per period arrive at once in lockstep: keep them all (the plant publishes with this depth).
        probe.node.create_subscription(JointState, "joint_states", self._on_joints, contract_qos(lockstep, 200))

    def _on_odom(self, msg):
        stamp, pose, _ = odometry_to_arrays(msg)
        self.odom.append((stamp, pose))
        self.odom_received_ns.append(self.clock.now().nanoseconds)
        if self.lockstep:
            command = command_at(len(self.odom) - 1)
            self.command_pub.publish(make_joint_state(stamp, DEFAULT_WHEEL_JOINTS, velocity=command))

    def _on_joints(self, msg):
        stamp, velocity = joint_state_to_wheels(msg, DEFAULT_WHEEL_JOINTS, "velocity")
        _, position = joint_state_to_wheels(msg, DEFAULT_WHEEL_JOINTS, "position")
        self.joints.append((stamp, position, velocity))


def test_lockstep_plant_hands_out_what_the_batch_base_does(node_processes, probe_factory):
    domain = next_domain_id()
    probe = probe_factory(domain)
    controller = ScriptedController(probe, lockstep=True)
    steps = 30
    plant = node_processes("mwmr_sim.nodes.plant_node", "-p", "scenario:=realistic", "-p", "run_index:=15",
                           "-p", f"duration_s:={steps * 0.1}", "-p", "expected_odom_subscribers:=1",
                           domain_id=domain)
    assert probe.spin_until(lambda: plant.process.poll() is not None, 60.0), plant.output()
    assert plant.process.returncode == 0, plant.output()
    probe.spin_for(0.3)
    # The same base, driven by the same commands, in this process.
    base = SimulatedBase.from_scenario(load_scenario("realistic", 15))
    expected_odom, expected_joints = [], []
    for k in range(steps):
        seen = base.observe()
        expected_odom.append((seen.odometry.stamp_ns, seen.odometry.pose))
        expected_joints += [(s.stamp_ns, s.wheel_positions, s.wheel_velocities) for s in seen.joint_samples]
        base.step(command_at(k))
    assert [s for s, _ in controller.odom] == [s for s, _ in expected_odom]
    # 50 ms delay + up to 10 ms jitter at 50 Hz: the newest delivered sample is 60 or 80 ms old.
    lags = [k * 100_000_000 - s for k, (s, _) in enumerate(controller.odom)][3:]
    assert set(lags) <= {60_000_000, 80_000_000}
    for (_, got), (_, want) in zip(controller.odom, expected_odom):
        np.testing.assert_allclose(got[:2], want[:2], atol=1e-12)
        assert abs((got[2] - want[2] + np.pi) % (2 * np.pi) - np.pi) < 1e-12
    assert [j[0] for j in controller.joints] == [j[0] for j in expected_joints]
    for got, want in zip(controller.joints, expected_joints):
        np.testing.assert_allclose(got[1], want[1], atol=1e-12)
        np.testing.assert_allclose(got[2], want[2], atol=1e-12)


def test_realtime_plant_streams_delayed_50hz_odometry_and_joint_states(node_processes, probe_factory):
    domain = next_domain_id()
    probe = probe_factory(domain)
    controller = ScriptedController(probe, lockstep=False)
    plant = node_processes("mwmr_sim.nodes.plant_node", "-p", "scenario:=realistic", "-p", "lockstep:=false",
                           domain_id=domain)
    assert probe.spin_until(lambda: len(controller.odom) >= 5, 60.0), plant.output()
    start = len(controller.odom)
    started = probe.node.get_clock().now().nanoseconds
    probe.spin_for(3.0)
    elapsed = (probe.node.get_clock().now().nanoseconds - started) / 1e9
    rate = (len(controller.odom) - start) / elapsed
    assert 40.0 <= rate <= 55.0, rate
    latency = np.array(controller.odom_received_ns[start:]) - np.array([s for s, _ in controller.odom[start:]])
    # Stamp = measurement wall time; delivered 50..60 ms later (plus DDS and timer slack).
    assert 0.045 <= np.median(latency) / 1e9 <= 0.09, np.median(latency)
    stamps = [j[0] for j in controller.joints]
    assert len(stamps) >= 0.8 * len(controller.odom) and np.all(np.diff(stamps) > 0)
    assert plant.process.poll() is None
