"""``plant_node``: the simulated Mecanum base as a ROS 2 node.

Publishes, like a real base and its localisation:

* ``odom`` (nav_msgs/Odometry: pose of ``base_link`` in ``odom``, twist in
  ``base_link``), stamped with its *measurement* time: the measured pose or
  the wheel dead reckoning (``plant.odometry_source``), with the plant's
  noise, rate and transport delay;
* ``joint_states`` (sensor_msgs/JointState: the wheels by joint name,
  ``position`` = encoder angles [rad], ``velocity`` = drive speeds [rad/s]),
  with the same stamps and delivery as the odometry samples;

and for recorders and reports only (simulation truth, stamped with the
control instant ``t_k``): ``sim/disturbance`` (the true lumped disturbance
with slip pulses, TwistStamped in ``base_link``) and ``sim/ground_truth``
(nav_msgs/Odometry of the true pose and twist); in lockstep mode ``/clock``.
Subscribes ``wheel_commands`` (sensor_msgs/JointState, velocities by joint name).

Lockstep (:class:`~mwmr_sim.simulated_base.SimulatedBase`, as the batch
runner): at ``t_k`` publishes ``/clock``, ONE odometry message -- the
newest delivered sample, stamped with its measurement time ``t_m <= t_k``
(``t_m = t_k`` without delay) --, then the joint-state samples delivered
since ``t_{k-1}`` (each with its own stamp), and waits for the wheel command stamped
``t_m``, holds it over ``[t_k, t_{k+1}]``. When nothing new was delivered in
a period the same sample is published again (same stamp) and answered again.
It starts once its odometry has the expected number of matched subscribers
and a command publisher is matched, and exits after ``duration_s``. In
either mode ``wait_for_start_signal`` (set by ``mwmr sim``) also waits for a
message on ``/sim/start``, sent once every node is discovered.

Real-time: a wall timer at the odometry rate advances the plant one
odometry period with the newest command (zeros once it is older than
``command_timeout_s``) and publishes every sample at its delivery time
(measurement wall time + the sample's delay), a 50 Hz stream for 50 Hz
odometry; the controller decimates. Each sample's odometry goes out before
its joint states, and the truth of a tick is published at the start of the
next one: nothing but the odometry is on the path to the controller's
answer (an encoder-fed observer waits for the joint state that covers an
odometry sample). Odometry and joint states are written as CDR bytes
(:mod:`mwmr_control.nodes.wire`), not built as rclpy messages.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty

from mwmr_control.model import body_to_wheel_jacobian
from mwmr_control.nodes.conversions import (
    JOINT_STATES_DEPTH,
    NS_PER_S,
    contract_qos,
    make_odometry,
    make_twist_stamped,
    ns_to_stamp,
    stamp_to_ns,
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
from mwmr_control.nodes.wire import JointStateEncoder, MalformedMessage, OdometryEncoder, wheel_sample_from_cdr
from mwmr_sim.nodes.options import PLANT_NODE, PlantNodeOptions
from mwmr_sim.plant import PlantConfig, PlantMeasurement
from mwmr_sim.scenario import load_scenario
from mwmr_sim.sensors import SensorSample
from mwmr_sim.simulated_base import SimulatedBase


class PlantNode(ExplainedParameters, Node):
    """Wraps :class:`mwmr_sim.simulated_base.SimulatedBase`."""

    def __init__(self) -> None:
        super().__init__("plant_node")
        sections = declare_schema(self, PLANT_NODE, skip=(PlantConfig,))
        self.options: PlantNodeOptions = sections[PlantNodeOptions].build()
        scenario = load_scenario(self.options.scenario, self.options.run_index)
        # The scenario's plant options are the declared defaults; a parameter file overrides them.
        self.plant_section = ConfigSection(self, "plant.", PlantConfig, scenario.plant)
        self.scenario = scenario
        self.sample_time_s = scenario.sample_time_s
        duration = self.options.duration_s or scenario.duration_s
        self.total_steps = int(round(duration / self.sample_time_s))
        self.lockstep = self.options.lockstep
        self.base = SimulatedBase(scenario.robot, self.plant_section.build(), scenario.disturbance,
                                  scenario.initial_pose, self.sample_time_s)
        self.wheel_joints = list(self.options.wheel_joint_names)
        qos = contract_qos(self.lockstep)
        self.odom_pub = self.create_publisher(Odometry, "odom", qos)
        self._odometry = OdometryEncoder()
        # Several joint-state samples per period (lockstep: all at the tick): a deeper history, so a subscriber
        # that serves the odometry first cannot lose any under load.
        self.joint_pub = self.create_publisher(JointState, "joint_states", contract_qos(self.lockstep, JOINT_STATES_DEPTH))
        # As a base driver publishes them: encoder angle [rad] and drive speed [rad/s] by joint name.
        self._joint_states = JointStateEncoder(self.wheel_joints, ("position", "velocity"))
        self.disturbance_pub = self.create_publisher(TwistStamped, "sim/disturbance", qos)
        self.truth_pub = self.create_publisher(Odometry, "sim/ground_truth", qos)
        self.clock_pub = self.create_publisher(Clock, "/clock", qos) if self.lockstep else None
        if self.options.command_input == "wheels":
            # Raw CDR read by mwmr_control.nodes.wire: the command is on the lockstep loop's critical path.
            self.command_sub = self.create_subscription(JointState, "wheel_commands", self._on_command, qos, raw=True)
        else:  # a base that takes a body twist: its driver turns it into wheel speeds with its own geometry
            self._jv = body_to_wheel_jacobian(scenario.robot)
            self.command_sub = self.create_subscription(TwistStamped, "cmd_vel", self._on_twist, qos)
        self._start_signal = not self.options.wait_for_start_signal
        if not self._start_signal:
            self.create_subscription(Empty, "/sim/start", self._on_start, qos)
        self._options_section = sections[PlantNodeOptions]
        install_validator(self, [self._options_section, self.plant_section], self._reconfigure)
        refuse_unknown_parameters(self)
        self._command = np.zeros(4)
        self._command_received_ns: int | None = None
        self._started = False
        self._awaited_stamp: int | None = None  # lockstep: the odometry stamp the next command must carry
        # Real time: (delivery wall time [ns], sample, its wall stamp [ns]) waiting to be published.
        self._outbox: list[tuple[int, SensorSample, int]] = []
        self._delivery_timer = None
        self._samples_done = 0
        self._truth_due: tuple[int, PlantMeasurement] | None = None  # real time: the last tick's truth, published at the next
        if self.lockstep:
            self._start_timer = steady_timer(self, 0.02, self._wait_for_peers)
        else:
            period = self.sample_time_s / self.base.samples_per_period
            self._total_samples = self.total_steps * self.base.samples_per_period
            self.create_timer(period, self._on_realtime_tick)
        self.get_logger().info(
            f"plant_node up: scenario {scenario.name} run {scenario.run_index}, "
            f"{'lockstep' if self.lockstep else 'real-time'}, {self.total_steps} steps of {self.sample_time_s} s, "
            f"odometry {self.base.samples_per_period / self.sample_time_s:g} Hz "
            f"({self.base.config.odometry_source})")

    def _reconfigure(self, touched: set[type]) -> None:
        """Live changes (only the command timeout is not read-only)."""
        self.options = self._options_section.build()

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
        self._publish_tick()

    def _publish_tick(self) -> None:
        """Everything of the control instant t_k: clock, this period's joint states, one odometry, then the truth."""
        tick_ns = self.base.time_ns
        if self.clock_pub is not None:  # first: the recorder logs what follows at this tick's sim time
            self.clock_pub.publish(Clock(clock=ns_to_stamp(tick_ns)))
        seen = self.base.observe()
        odometry = seen.odometry
        self._awaited_stamp = odometry.stamp_ns
        # The odometry first: it starts the controller's three branches. An observer on encoders waits for
        # the joint states that cover the interval (its lockstep rule), so their order does not change a run.
        self.odom_pub.publish(self._odometry.encode(odometry.stamp_ns, odometry.pose, odometry.twist_body))
        for sample in seen.joint_samples:
            self.joint_pub.publish(self._joint_states.encode(sample.stamp_ns, sample.wheel_positions,
                                                             sample.wheel_velocities))
        self._publish_truth(tick_ns, self.base.truth())  # for the log only, off the loop's path

    def _publish_truth(self, stamp_ns: int, truth: PlantMeasurement) -> None:
        self.disturbance_pub.publish(make_twist_stamped(stamp_ns, truth.disturbance_body))
        self.truth_pub.publish(make_odometry(stamp_ns, truth.pose, truth.twist_body))

    def _publish_truth_due(self) -> None:
        """Real time: the truth of the previous tick (stamped with that tick's time), if not yet published."""
        if self._truth_due is not None:
            stamp_ns, truth = self._truth_due
            self._truth_due = None
            self._publish_truth(stamp_ns, truth)

    def leave(self, reason: str) -> None:  # noqa: ARG002 - run_node's hook, called before the node is destroyed
        self._publish_truth_due()

    def _on_twist(self, msg: TwistStamped) -> None:
        """A body twist command (geometry_msgs/TwistStamped in base_link): wheel speeds J_v twist."""
        stamp, twist = stamp_to_ns(msg.header.stamp), msg.twist
        body = np.array([twist.linear.x, twist.linear.y, twist.angular.z])
        if not np.all(np.isfinite(body)):
            self.get_logger().error("ignoring a non-finite twist command", throttle_duration_sec=5.0)
            return
        self._apply_command(stamp, self._jv @ body)

    def _on_command(self, data: bytes) -> None:
        try:
            sample = wheel_sample_from_cdr(data)
        except MalformedMessage as exc:
            self.get_logger().error(f"ignoring a wheel command that does not decode: {exc}", throttle_duration_sec=5.0)
            return
        parsed = valid_wheels(sample, self.wheel_joints, self.get_logger(), "wheel command")
        if parsed is None:
            return
        self._apply_command(*parsed)

    def _apply_command(self, stamp: int, wheels: np.ndarray) -> None:
        """Real time: hold the newest command. Lockstep: integrate one period on the awaited answer."""
        if not self.lockstep:
            self._command = wheels
            self._command_received_ns = self.get_clock().now().nanoseconds
            return
        if not self._started or self._awaited_stamp is None or stamp != self._awaited_stamp:
            return  # a stale or duplicate answer (transient-local history)
        self._awaited_stamp = None
        self.base.step(wheels)
        if self.base.k >= self.total_steps:
            self.get_logger().info(f"run complete: {self.base.k} steps, t = {self.base.k * self.sample_time_s:.1f} s")
            request_shutdown(self, 0)
            return
        self._publish_tick()

    # --------------------------------------------------------------- real time
    def _on_realtime_tick(self) -> None:
        """One odometry period: advance with the newest command, queue the sample for its delivery time."""
        if not self._start_signal:  # mwmr sim: the run (and its log) starts once every node is discovered
            return
        # The previous tick's truth first: published then, it would compete for the CPU with the controller's
        # answer to that tick's odometry (2 cores: median 0.3-0.7 ms later, benchmarks/bench_latency.py).
        self._publish_truth_due()
        now = self.get_clock().now().nanoseconds
        timeout_ns = self.options.command_timeout_s * NS_PER_S
        if self._command_received_ns is None or now - self._command_received_ns > timeout_ns:
            self._command = np.zeros(4)
        if self._samples_done == 0:
            # The first sample (t = 0, the start pose) goes out at once, stamped one period ago: the
            # sample measured after this tick's step carries `now`, and stamps must increase.
            period_ns = int(round(self.sample_time_s / self.base.samples_per_period * NS_PER_S))
            for sample in self.base.sensor.deliver(0):
                self._publish_sample(sample, now - period_ns)
        self.base.step_sample(self._command)
        self._samples_done += 1
        # The sample exists once the integration is computed: stamp it then (a real sensor publishes
        # right after measuring), so the integration's compute time is not counted as sensor delay.
        now = self.get_clock().now().nanoseconds
        for queued in self.base.sensor.drain():  # measured now; each waits for its own delay
            self._outbox.append((now + (queued.delivery_ns - queued.stamp_ns), queued, now))
        self._deliver_due()
        self._truth_due = (now, self.base.truth())
        if self.options.duration_s > 0.0 and self._samples_done >= self._total_samples:
            self._publish_truth_due()
            request_shutdown(self, 0)

    def _deliver_due(self) -> None:
        """Publish every queued sample whose delivery time has come; wake up for the next one."""
        if self._delivery_timer is not None:
            self.destroy_timer(self._delivery_timer)
            self._delivery_timer = None
        now = self.get_clock().now().nanoseconds
        while self._outbox and self._outbox[0][0] <= now:
            _, sample, stamp = self._outbox.pop(0)
            self._publish_sample(sample, stamp)
        if self._outbox:
            wait_s = max(1e-4, (self._outbox[0][0] - now) / NS_PER_S)
            self._delivery_timer = self.create_timer(wait_s, self._deliver_due)

    def _publish_sample(self, sample: SensorSample, stamp_ns: int) -> None:
        """One real-time sample: the odometry (which starts the control step), then its joint states."""
        self.odom_pub.publish(self._odometry.encode(stamp_ns, sample.pose, sample.twist_body))
        self.joint_pub.publish(self._joint_states.encode(stamp_ns, sample.wheel_positions, sample.wheel_velocities))


def main(args: list[str] | None = None) -> int:
    return run_node("plant_node", PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
