"""``reference_node``: the reference trajectory as a ROS 2 node.

Publishes ``reference/trajectory`` (trajectory_msgs/MultiDOFJointTrajectory:
``horizon_steps + 1`` states spaced T from now, poses in ``odom``, velocities
in ``odom`` axes, stamped now) and ``reference/odom`` (nav_msgs/Odometry of
the virtual reference robot now, twist in its own ``base_link``).

The trajectory comes from a scenario file (``scenario``: a name such as
``rectangle`` or a YAML path) or, with ``csv_path``, from timed poses
``t,x,y,phi``. Lockstep mode publishes the horizon from every new odometry
stamp (so the controller's three inputs share a stamp even when the
odometry is delayed); real-time mode on a timer, with ``t = 0`` at start-up
plus ``start_delay_s``.
"""

from __future__ import annotations

from nav_msgs.msg import Odometry
from rclpy.node import Node
from trajectory_msgs.msg import MultiDOFJointTrajectory

from mwmr_control.model import world_to_body
from mwmr_control.nodes.conversions import NS_PER_S, contract_qos, make_odometry
from mwmr_control.nodes.options import REFERENCE_NODE, ReferenceNodeOptions
from mwmr_control.nodes.params import ExplainedParameters, declare_schema, refuse_unknown_parameters
from mwmr_control.nodes.runtime import run_node
from mwmr_control.nodes.wire import MalformedMessage, ReferenceTrajectoryEncoder, odometry_from_cdr
from mwmr_control.reference import CsvPoseReference, ReferenceTrajectory, load_reference_file
from mwmr_control.share import resolve_data_path
from mwmr_control.validation import ConfigError


class ReferenceNode(ExplainedParameters, Node):
    """Publishes the reference horizon the MPC consumes."""

    def __init__(self) -> None:
        super().__init__("reference_node")
        self.options: ReferenceNodeOptions = declare_schema(self, REFERENCE_NODE)[ReferenceNodeOptions].build()
        self.sample_time_s = self.options.sample_time_s
        self.steps = self.options.horizon_steps
        self.frame_id = self.options.frame_id
        self.reference = self._load_reference()
        self.lockstep = self.options.lockstep
        qos = contract_qos(self.lockstep)
        self.trajectory_pub = self.create_publisher(MultiDOFJointTrajectory, "reference/trajectory", qos)
        self.odom_pub = self.create_publisher(Odometry, "reference/odom", qos)
        refuse_unknown_parameters(self)
        self._step_ns = int(round(self.sample_time_s * NS_PER_S))
        # Written straight as CDR bytes into a template (7 us; building and serialising the message: 70 us).
        self._trajectory = ReferenceTrajectoryEncoder(self.sample_time_s, self.frame_id)
        self._last_published: int | None = None
        if self.lockstep:
            self.create_subscription(Odometry, "odom", self._on_odom, contract_qos(True), raw=True)
        else:
            self._start_ns: int | None = None  # set once the controller listens (start_subscribers)
            self.create_timer(self.sample_time_s, self._on_timer)
        self.get_logger().info(f"reference_node up: {self.reference.duration_s:.1f} s of reference, "
                               f"{'lockstep' if self.lockstep else 'real-time'}")

    def _load_reference(self) -> ReferenceTrajectory:
        if self.options.csv_path:
            return CsvPoseReference(resolve_data_path(self.options.csv_path))
        reference, sample_time_s = load_reference_file(self.options.scenario)
        if abs(sample_time_s - self.sample_time_s) > 1e-12:
            raise ConfigError(f"sample_time_s = {self.sample_time_s!r} is invalid: allowed the scenario's "
                              f"{sample_time_s}")
        return reference

    def _on_odom(self, data: bytes) -> None:
        """Lockstep: the horizon from each new odometry stamp (the sample the controller answers).

        With a delayed or faster-than-T odometry the sample's stamp is its
        measurement time, not the clock tick; the batch runner evaluates the
        reference there too, so both give the same trajectory.
        """
        try:
            stamp_ns = odometry_from_cdr(data).stamp_ns
        except MalformedMessage as exc:
            self.get_logger().error(f"ignoring odometry that does not decode: {exc}", throttle_duration_sec=5.0)
            return
        if self._last_published is not None and stamp_ns <= self._last_published:
            return
        self.publish_at(stamp_ns, stamp_ns / NS_PER_S)

    def _on_timer(self) -> None:
        """Real time: the horizon from now; the first point (held) until the controller listens."""
        now_ns = self.get_clock().now().nanoseconds
        if self._start_ns is None and self.trajectory_pub.get_subscription_count() >= self.options.start_subscribers:
            self._start_ns = now_ns + int(self.options.start_delay_s * NS_PER_S)
            self.get_logger().info(f"reference time starts in {self.options.start_delay_s:.2f} s "
                                   f"({self.trajectory_pub.get_subscription_count()} subscribers)")
        elapsed_s = 0.0 if self._start_ns is None else (now_ns - self._start_ns) / NS_PER_S
        self.publish_at(now_ns, max(0.0, elapsed_s))

    def publish_at(self, stamp_ns: int, reference_time_s: float) -> None:
        """Publish the horizon from ``reference_time_s`` [s], stamped ``stamp_ns``."""
        horizon = self.reference.horizon(reference_time_s, self.steps, self.sample_time_s)
        self.trajectory_pub.publish(self._trajectory.encode(stamp_ns, horizon))
        now = horizon[0]
        self.odom_pub.publish(make_odometry(stamp_ns, now[:3], world_to_body(now[2], now[3:]), self.frame_id,
                                            "reference_link"))
        self._last_published = stamp_ns


def main(args: list[str] | None = None) -> int:
    return run_node("reference_node", ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
