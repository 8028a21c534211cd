"""``observer_node``: a lumped-disturbance observer (AVPSMO by default) as a ROS 2 node.

Subscribes ``odom`` (the pose z) and ``wheel_commands`` (sensor_msgs/JointState,
the wheel speeds v applied; remap it to a real base's ``/joint_states`` to
use measured speeds); publishes ``disturbance_estimate``
(geometry_msgs/TwistStamped: f_hat in ``base_link`` as linear.x, linear.y,
angular.z, stamped like the odometry it used) and ``diagnostics``.

Lockstep mode: odometry stamped ``t_k`` is processed once the wheel command
stamped ``t_{k-1}`` (the one applied over the last sample) has arrived, so a
run does not depend on message arrival order.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mwmr_control.nodes.conversions import (
    NS_PER_S,
    contract_qos,
    make_diagnostics,
    make_twist_stamped,
    odometry_to_arrays,
    sensor_qos,
    valid_wheels,
)
from mwmr_control.nodes.options import OBSERVER_NODE, ObserverNodeOptions
from mwmr_control.nodes.params import ExplainedParameters, declare_schema, install_validator, refuse_unknown_parameters
from mwmr_control.nodes.runtime import run_node
from mwmr_control.observers import make_observer

MAX_GAP_S = 1.0  # a longer gap between odometry samples restarts the observer


class ObserverNode(ExplainedParameters, Node):
    """Thin adapter around :mod:`mwmr_control.observers`."""

    def __init__(self) -> None:
        super().__init__("observer_node")
        # Every law's block is declared (so one file can hold them all); `observer` picks the one that runs.
        self.sections = declare_schema(self, OBSERVER_NODE)
        self.options: ObserverNodeOptions = self.sections[""].build()
        self.name_ = self.options.observer
        self.wheel_joints = list(self.options.wheel_joint_names)
        self.lockstep = self.options.lockstep
        self.observer = self._build_observer()
        install_validator(self, self.sections.values(), self._reconfigure)
        qos = contract_qos(self.lockstep)
        self.create_subscription(Odometry, "odom", self._on_odom, sensor_qos(self.options.odom_best_effort,
                                                                             self.lockstep))
        self.create_subscription(JointState, "wheel_commands", self._on_wheels, qos)
        self.estimate_pub = self.create_publisher(TwistStamped, "disturbance_estimate", qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, "diagnostics", qos)
        refuse_unknown_parameters(self)
        self._wheels = np.zeros(4)
        self._wheel_received = None
        self._commands: dict[int, np.ndarray] = {}
        self._pending: dict[int, np.ndarray] = {}
        self._last_stamp: int | None = None
        self.get_logger().info(f"observer_node up: {self.name_}, {'lockstep' if self.lockstep else 'real-time'}")

    def _build_observer(self):
        section = self.sections.get(f"{self.name_}.")
        config = section.build() if section is not None else None
        return make_observer(self.name_, self.sections["robot."].build(), config)

    def _reconfigure(self, touched: set[str]) -> None:
        """Apply new gains of the running law; its adaptive gains and internal states restart."""
        self.options = self.sections[""].build()
        if f"{self.name_}." not in touched:
            return
        self.observer = self._build_observer()
        self._last_stamp = None
        self.get_logger().info("parameters changed: observer restarted")

    def _on_wheels(self, msg: JointState) -> None:
        parsed = valid_wheels(msg, self.wheel_joints, self.get_logger(), "wheel speeds")
        if parsed is None:
            return
        stamp, wheels = parsed
        self._wheels = wheels
        self._wheel_received = self.get_clock().now()
        if self.lockstep:
            self._commands[stamp] = wheels
            self._drain()

    def _on_odom(self, msg: Odometry) -> None:
        stamp, pose, _ = odometry_to_arrays(msg)
        if not np.all(np.isfinite(pose)):
            self.get_logger().error("ignoring non-finite odometry", throttle_duration_sec=5.0)
            return
        if self.lockstep:
            self._pending[stamp] = pose
            self._drain()
        else:
            self._process(stamp, pose, self._wheels)

    def _drain(self) -> None:
        """Lockstep: process buffered odometry in stamp order once its input command is known."""
        while self._pending:
            stamp = min(self._pending)
            if self._last_stamp is None:
                wheels = np.zeros(4)
            elif self._last_stamp in self._commands:
                wheels = self._commands[self._last_stamp]
            else:
                return
            pose = self._pending.pop(stamp)
            for old in [s for s in self._commands if self._last_stamp is not None and s < self._last_stamp]:
                del self._commands[old]
            self._process(stamp, pose, wheels)

    def _process(self, stamp: int, pose: np.ndarray, wheels: np.ndarray) -> None:
        if self._last_stamp is None:
            dt = None
        else:
            dt = (stamp - self._last_stamp) / NS_PER_S
        if dt is not None and (dt <= 0.0 or dt > MAX_GAP_S):
            self.get_logger().warn(f"odometry gap of {dt:.3f} s: restarting the observer")
            self.observer.reset()
            dt = None
        if dt is None:
            estimate = self.observer.update(pose, wheels, 0.0) if not self.observer.initialised else np.zeros(3)
        else:
            estimate = self.observer.update(pose, wheels, dt)
        self._last_stamp = stamp
        if not np.all(np.isfinite(estimate)):
            self.get_logger().error("observer diverged (non-finite estimate): restarting it")
            self.observer.reset()
            return
        self.estimate_pub.publish(make_twist_stamped(stamp, estimate))
        self._publish_diagnostics(stamp, estimate)

    def _publish_diagnostics(self, stamp: int, estimate: np.ndarray) -> None:
        level, message = DiagnosticStatus.OK, f"{self.name_} estimating"
        values = {"stamp_ns": stamp, "estimate_norm": f"{math.sqrt(float(estimate @ estimate)):.6g}",
                  "sliding_variable": " ".join(f"{v:.6g}" for v in self.observer.sliding_variable)}
        if self._wheel_received is not None and not self.lockstep:
            age = (self.get_clock().now() - self._wheel_received).nanoseconds / NS_PER_S
            values["wheel_input_age_s"] = f"{age:.4f}"
            if age > self.options.wheel_timeout_s:
                level, message = DiagnosticStatus.WARN, "wheel-speed input is stale"
        for key, gains in self.observer.gains().items():
            values[key] = " ".join(f"{g:.6g}" for g in gains)
        self.diag_pub.publish(make_diagnostics(self.get_clock().now().to_msg(), "mwmr/observer", level, message,
                                               values))


def main(args: list[str] | None = None) -> int:
    return run_node("observer_node", ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
