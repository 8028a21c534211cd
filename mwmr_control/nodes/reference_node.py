"""``reference_node``: the reference trajectory as a ROS 2 node.

Publishes ``reference/trajectory`` (trajectory_msgs/MultiDOFJointTrajectory:
``horizon_steps + 1`` states spaced T from now, poses in ``odom``, velocities
in ``odom`` axes, stamped now) and ``reference/odom`` (nav_msgs/Odometry of
the virtual reference robot now, twist in its own ``base_link``).

The trajectory comes from a scenario file (``scenario``: a name such as
``rectangle`` or a YAML path) or, with ``csv_path``, from timed poses
``t,x,y,phi``. Lockstep mode publishes for every new ``/clock`` time that is
a multiple of T; real-time mode on a timer, with ``t = 0`` at start-up plus
``start_delay_s``.
"""

from __future__ import annotations

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

from mwmr_control.model import world_to_body
from mwmr_control.nodes.conversions import (
    NS_PER_S,
    contract_qos,
    make_odometry,
    make_reference_trajectory,
    stamp_to_ns,
)
from mwmr_control.nodes.runtime import run_node
from mwmr_control.reference import CsvPoseReference
from mwmr_control.validation import ConfigError


class ReferenceNode(Node):
    """Publishes the reference horizon the MPC consumes."""

    def __init__(self) -> None:
        super().__init__("reference_node")
        self.declare_parameter("scenario", "rectangle", ParameterDescriptor(
            description="scenario name (config/scenarios) or YAML path holding the reference", read_only=True))
        self.declare_parameter("run_index", 1, ParameterDescriptor(
            description="Monte Carlo run n_e of the scenario", read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=10000, step=1)]))
        self.declare_parameter("csv_path", "", ParameterDescriptor(
            description="timed poses t,x,y,phi [s, m, m, rad] (overrides the scenario's reference)", read_only=True))
        self.declare_parameter("sample_time_s", 0.1, ParameterDescriptor(
            description="spacing T of the horizon points [s]", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=1e-3, to_value=10.0)]))
        self.declare_parameter("horizon_steps", 10, ParameterDescriptor(
            description="points after now (>= the MPC's Np)", read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=1000, step=1)]))
        self.declare_parameter("lockstep", False, ParameterDescriptor(
            description="publish on /clock ticks (simulation) instead of a timer", read_only=True))
        self.declare_parameter("start_delay_s", 0.0, ParameterDescriptor(
            description="real-time mode: reference time t = now - start - start_delay_s [s]", read_only=True))
        self.declare_parameter("frame_id", "odom", ParameterDescriptor(description="frame of the poses", read_only=True))
        self.sample_time_s = float(self.get_parameter("sample_time_s").value)
        self.steps = int(self.get_parameter("horizon_steps").value)
        self.frame_id = str(self.get_parameter("frame_id").value)
        self.reference = self._load_reference()
        self.lockstep = bool(self.get_parameter("lockstep").value)
        qos = contract_qos(self.lockstep)
        self.trajectory_pub = self.create_publisher(MultiDOFJointTrajectory, "reference/trajectory", qos)
        self.odom_pub = self.create_publisher(Odometry, "reference/odom", qos)
        self._step_ns = int(round(self.sample_time_s * NS_PER_S))
        self._last_published: int | None = None
        if self.lockstep:
            self.create_subscription(Clock, "/clock", self._on_clock, contract_qos(True))
        else:
            self._start_ns = self.get_clock().now().nanoseconds + int(
                float(self.get_parameter("start_delay_s").value) * NS_PER_S)
            self.create_timer(self.sample_time_s, self._on_timer)
        self.get_logger().info(f"reference_node up: {self.reference.duration_s:.1f} s of reference, "
                               f"{'lockstep' if self.lockstep else 'real-time'}")

    def _load_reference(self):
        csv_path = str(self.get_parameter("csv_path").value)
        if csv_path:
            return CsvPoseReference(csv_path)
        from mwmr_sim.scenario import load_scenario  # pure-Python scenario loader

        scenario = load_scenario(str(self.get_parameter("scenario").value), int(self.get_parameter("run_index").value))
        if abs(scenario.sample_time_s - self.sample_time_s) > 1e-12:
            raise ConfigError(f"sample_time_s = {self.sample_time_s!r} is invalid: allowed the scenario's "
                              f"{scenario.sample_time_s}")
        return scenario.reference

    def _on_clock(self, msg: Clock) -> None:
        now_ns = stamp_to_ns(msg.clock)
        if now_ns % self._step_ns != 0 or (self._last_published is not None and now_ns <= self._last_published):
            return
        self.publish_at(now_ns, now_ns / NS_PER_S)

    def _on_timer(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        self.publish_at(now_ns, max(0.0, (now_ns - self._start_ns) / NS_PER_S))

    def publish_at(self, stamp_ns: int, reference_time_s: float) -> None:
        """Publish the horizon from ``reference_time_s`` [s], stamped ``stamp_ns``."""
        horizon = self.reference.horizon(reference_time_s, self.steps, self.sample_time_s)
        self.trajectory_pub.publish(make_reference_trajectory(stamp_ns, horizon, self.sample_time_s, self.frame_id))
        now = horizon[0]
        self.odom_pub.publish(make_odometry(stamp_ns, now[:3], world_to_body(now[2], now[3:]), self.frame_id,
                                            "reference_link"))
        self._last_published = stamp_ns


def main(args: list[str] | None = None) -> int:
    return run_node("reference_node", ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
