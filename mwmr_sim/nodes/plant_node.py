"""``plant_node``: the simulated Mecanum base as a ROS 2 node.

Publishes ``odom`` (nav_msgs/Odometry: pose of ``base_link`` in ``odom``,
twist in ``base_link``), ``sim/disturbance`` (the true lumped disturbance,
TwistStamped in ``base_link``) and, in lockstep mode, ``/clock``. Subscribes
``wheel_commands`` (sensor_msgs/JointState, velocities by joint name).

Lockstep: publishes ``t_k``, waits for the wheel command stamped ``t_k``,
integrates to ``t_{k+1}``; it starts once its odometry has the expected
number of matched subscribers and a command publisher is matched, and exits
after ``duration_s``. Real-time: integrates on a wall timer holding the last
command; a command older than ``command_timeout_s`` is replaced by zeros.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty

from mwmr_control.nodes.conversions import (
    NS_PER_S,
    contract_qos,
    make_odometry,
    make_twist_stamped,
    ns_to_stamp,
    valid_wheels,
)
from mwmr_control.nodes.params import (
    ConfigSection,
    ExplainedParameters,
    declare_schema,
    install_validator,
    refuse_unknown_parameters,
)
from mwmr_control.nodes.runtime import request_shutdown, run_node, steady_timer
from mwmr_sim.nodes.options import PLANT_NODE, PlantNodeOptions
from mwmr_sim.plant import MecanumPlant, PlantConfig
from mwmr_sim.scenario import load_scenario


class PlantNode(ExplainedParameters, Node):
    """Wraps :class:`mwmr_sim.plant.MecanumPlant`."""

    def __init__(self) -> None:
        super().__init__("plant_node")
        sections = declare_schema(self, PLANT_NODE, skip=("plant.",))
        self.options: PlantNodeOptions = sections[""].build()
        scenario = load_scenario(self.options.scenario, self.options.run_index)
        # The scenario's plant options are the declared defaults; a parameter file overrides them.
        self.plant_section = ConfigSection(self, "plant.", PlantConfig, scenario.plant)
        self.scenario = scenario
        self.sample_time_s = scenario.sample_time_s
        self._step_ns = int(round(self.sample_time_s * NS_PER_S))
        duration = self.options.duration_s or scenario.duration_s
        self.total_steps = int(round(duration / self.sample_time_s))
        self.lockstep = self.options.lockstep
        self.plant = MecanumPlant(scenario.robot, self.plant_section.build(), scenario.disturbance,
                                  scenario.initial_pose)
        self.wheel_joints = list(self.options.wheel_joint_names)
        qos = contract_qos(self.lockstep)
        self.odom_pub = self.create_publisher(Odometry, "odom", qos)
        self.disturbance_pub = self.create_publisher(TwistStamped, "sim/disturbance", qos)
        self.clock_pub = self.create_publisher(Clock, "/clock", qos) if self.lockstep else None
        self.command_sub = self.create_subscription(JointState, "wheel_commands", self._on_command, qos)
        self._start_signal = not self.options.wait_for_start_signal
        if not self._start_signal:
            self.create_subscription(Empty, "/sim/start", self._on_start, qos)
        self._options_section = sections[""]
        install_validator(self, [self._options_section, self.plant_section], self._reconfigure)
        refuse_unknown_parameters(self)
        self.k = 0
        self._command = np.zeros(4)
        self._command_received_ns: int | None = None
        self._started = False
        if self.lockstep:
            self._start_timer = steady_timer(self, 0.02, self._wait_for_peers)
        else:
            self.create_timer(self.sample_time_s, self._on_realtime_tick)
        self.get_logger().info(
            f"plant_node up: scenario {scenario.name} run {scenario.run_index}, "
            f"{'lockstep' if self.lockstep else 'real-time'}, {self.total_steps} steps of {self.sample_time_s} s")

    def _reconfigure(self, touched: set[str]) -> None:
        """Live changes (only the command timeout is not read-only)."""
        self.options = self._options_section.build()

    @property
    def stamp_ns(self) -> int:
        return self.k * self._step_ns

    # ---------------------------------------------------------------- lockstep
    def _on_start(self, msg: Empty) -> None:
        self._start_signal = True

    def _wait_for_peers(self) -> None:
        """Explicit discovery wait: start only when the loop's peers are matched."""
        expected = self.options.expected_odom_subscribers
        if self.odom_pub.get_subscription_count() < expected or self.command_sub.get_publisher_count() < 1:
            return
        if not self._start_signal:
            return
        self._start_timer.cancel()
        self._started = True
        self.get_logger().info("peers matched: starting the lockstep run")
        self._publish_sample()

    def _publish_sample(self) -> None:
        stamp = self.stamp_ns
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=ns_to_stamp(stamp)))
        meas = self.plant.measure()
        self.odom_pub.publish(make_odometry(stamp, meas.pose, meas.twist_body))
        self.disturbance_pub.publish(make_twist_stamped(stamp, meas.disturbance_body))

    def _on_command(self, msg: JointState) -> None:
        parsed = valid_wheels(msg, self.wheel_joints, self.get_logger(), "wheel command")
        if parsed is None:
            return
        stamp, wheels = parsed
        if not self.lockstep:
            self._command = wheels
            self._command_received_ns = self.get_clock().now().nanoseconds
            return
        if not self._started or stamp != self.stamp_ns:
            return  # a stale or duplicate answer (transient-local history)
        self.plant.step(wheels, self.sample_time_s)
        self.k += 1
        if self.k >= self.total_steps:
            self.get_logger().info(f"run complete: {self.k} steps, t = {self.k * self.sample_time_s:.1f} s")
            request_shutdown(self, 0)
            return
        self._publish_sample()

    # --------------------------------------------------------------- real time
    def _on_realtime_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        timeout_ns = self.options.command_timeout_s * NS_PER_S
        if self._command_received_ns is None or now - self._command_received_ns > timeout_ns:
            self._command = np.zeros(4)
        meas = self.plant.measure()
        self.odom_pub.publish(make_odometry(now, meas.pose, meas.twist_body))
        self.disturbance_pub.publish(make_twist_stamped(now, meas.disturbance_body))
        self.plant.step(self._command, self.sample_time_s)
        self.k += 1
        if self.options.duration_s > 0.0 and self.k >= self.total_steps:
            request_shutdown(self, 0)


def main(args: list[str] | None = None) -> int:
    return run_node("plant_node", PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
