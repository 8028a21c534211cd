"""``mpc_node``: the AVPSMO-MPC wheel-speed controller as a ROS 2 node.

Subscribes ``odom`` (nav_msgs/Odometry), ``reference/trajectory``
(trajectory_msgs/MultiDOFJointTrajectory) and ``disturbance_estimate``
(geometry_msgs/TwistStamped); publishes ``wheel_commands``
(sensor_msgs/JointState, velocity [rad/s] by joint name), ``mpc/torque``
(JointState effort [N m], the QP's u), optionally
``<controller>/commands`` (std_msgs/Float64MultiArray in a ros2_control
JointGroupVelocityController's joint order) and ``diagnostics``.

Lockstep mode: the command for odometry stamped ``t_k`` is computed once
the reference and (if used) the estimate stamped ``t_k`` have arrived.
Real-time mode: each odometry message is answered with the newest inputs;
the reference is resampled to the odometry time; a stale or missing
estimate runs the MPC uncompensated; stale odometry commands zero speeds.
No non-finite value is ever published.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from mwmr_control.nodes.conversions import (
    NS_PER_S,
    contract_qos,
    make_diagnostics,
    make_joint_state,
    odometry_to_arrays,
    reference_trajectory_to_array,
    sensor_qos,
    twist_stamped_to_array,
)
from mwmr_control.nodes.options import MPC_NODE, MpcNodeOptions
from mwmr_control.nodes.params import ExplainedParameters, declare_schema, install_validator, refuse_unknown_parameters
from mwmr_control.nodes.runtime import run_node, steady_timer
from mwmr_control.reference import resample_horizon
from mwmr_control.tracker import TrackingController


class MpcNode(ExplainedParameters, Node):
    """Thin adapter: parameters -> configs, messages -> arrays, core -> messages."""

    def __init__(self) -> None:
        super().__init__("mpc_node")
        self.sections = declare_schema(self, MPC_NODE)
        self.options: MpcNodeOptions = self.sections[""].build()
        self.wheel_joints = list(self.options.wheel_joint_names)
        self._controller_order = [self.wheel_joints.index(n) for n in self.options.controller_joint_names]
        self.lockstep = self.options.lockstep
        self.tracker = self._build_tracker()
        install_validator(self, self.sections.values(), self._reconfigure)

        qos = contract_qos(self.lockstep)
        self.create_subscription(Odometry, "odom", self._on_odom, sensor_qos(self.options.odom_best_effort,
                                                                             self.lockstep))
        self.create_subscription(MultiDOFJointTrajectory, "reference/trajectory", self._on_reference, qos)
        self.create_subscription(TwistStamped, "disturbance_estimate", self._on_estimate, qos)
        self.command_pub = self.create_publisher(JointState, "wheel_commands", qos)
        self.torque_pub = self.create_publisher(JointState, "mpc/torque", qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, "diagnostics", qos)
        self.controller_pub = None
        if self.options.publish_controller_commands:
            self.controller_pub = self.create_publisher(Float64MultiArray, "controller_commands", qos)
        refuse_unknown_parameters(self)

        self._odom: dict[int, np.ndarray] = {}
        self._references: dict[int, np.ndarray] = {}
        self._estimates: dict[int, np.ndarray] = {}
        self._latest_reference: tuple[int, np.ndarray, float] | None = None  # stamp, horizon, receive time
        self._latest_estimate: tuple[int, np.ndarray, float] | None = None
        self._last_odom_receive: float | None = None
        self._stopped = True
        self.fallbacks = 0
        if not self.lockstep:
            steady_timer(self, self.tracker.sample_time_s / 2.0, self._watchdog)
        self.get_logger().info(
            f"mpc_node up: {'lockstep' if self.lockstep else 'real-time'}, Np={self.tracker.mpc.config.prediction_horizon}"
            f", Nc={self.tracker.mpc.config.control_horizon}, T={self.tracker.sample_time_s} s, "
            f"compensation {'on' if self.options.use_estimate else 'off'}")

    # ------------------------------------------------------------ configuration
    def _build_tracker(self) -> TrackingController:
        return TrackingController(self.sections["mpc."].build(), self.sections["robot."].build(),
                                  self.sections["limits."].build())

    def _reconfigure(self, touched: set[str]) -> None:
        """Apply accepted live changes, keeping the controller's state."""
        self.options = self.sections[""].build()
        if touched == {""}:
            return
        old = self.tracker
        new = self._build_tracker()
        new.nominal_wheel_speeds = old.nominal_wheel_speeds
        new.last_command = old.last_command
        new.mpc.reset(old.mpc.previous_torque)
        self.tracker = new
        self.get_logger().info("parameters changed: controller rebuilt")

    # ------------------------------------------------------------------ inputs
    def _now_s(self) -> float:
        return time.monotonic()

    def _on_reference(self, msg: MultiDOFJointTrajectory) -> None:
        stamp, horizon = reference_trajectory_to_array(msg)
        if not np.all(np.isfinite(horizon)) or len(horizon) == 0:
            self.get_logger().warn("ignoring a reference with non-finite values", throttle_duration_sec=5.0)
            return
        self._latest_reference = (stamp, horizon, self._now_s())
        if self.lockstep:
            self._references[stamp] = horizon
            self._try_lockstep(stamp)

    def _on_estimate(self, msg: TwistStamped) -> None:
        stamp, estimate = twist_stamped_to_array(msg)
        if not np.all(np.isfinite(estimate)):
            self.get_logger().warn("ignoring a non-finite disturbance estimate", throttle_duration_sec=5.0)
            return
        self._latest_estimate = (stamp, estimate, self._now_s())
        if self.lockstep:
            self._estimates[stamp] = estimate
            self._try_lockstep(stamp)

    def _on_odom(self, msg: Odometry) -> None:
        stamp, pose, _ = odometry_to_arrays(msg)
        if not np.all(np.isfinite(pose)):
            self.get_logger().error("non-finite odometry: commanding zero speeds", throttle_duration_sec=2.0)
            self._publish_stop(stamp, "non-finite odometry")
            return
        self._last_odom_receive = self._now_s()
        if self.lockstep:
            self._odom[stamp] = pose
            self._try_lockstep(stamp)
        else:
            self._step_realtime(stamp, pose)

    # ------------------------------------------------------------------ control
    def _try_lockstep(self, stamp: int) -> None:
        use_estimate = self.options.use_estimate
        if stamp not in self._odom or stamp not in self._references:
            return
        if use_estimate and stamp not in self._estimates:
            return
        pose = self._odom.pop(stamp)
        horizon = self._references.pop(stamp)
        estimate = self._estimates.pop(stamp, None) if use_estimate else None
        # Drop anything older than this step (cannot be answered any more).
        for buffer in (self._odom, self._references, self._estimates):
            for old in [s for s in buffer if s < stamp]:
                del buffer[old]
        n = self.tracker.horizon_length
        if len(horizon) < n:
            horizon = resample_horizon(horizon, stamp / NS_PER_S, self.tracker.sample_time_s, stamp / NS_PER_S, n - 1)
        self._control(stamp, pose, horizon[:n], estimate, ages={})

    def _step_realtime(self, stamp: int, pose: np.ndarray) -> None:
        now = self._now_s()
        if self._latest_reference is None:
            self._publish_stop(stamp, "waiting for a reference")
            return
        ref_stamp, horizon, ref_received = self._latest_reference
        ages = {"reference_age_s": now - ref_received}
        if ages["reference_age_s"] > self.options.reference_timeout_s:
            self._publish_stop(stamp, "reference is stale")
            return
        estimate = None
        if self.options.use_estimate and self._latest_estimate is not None:
            _, est, est_received = self._latest_estimate
            ages["estimate_age_s"] = now - est_received
            if ages["estimate_age_s"] <= self.options.estimate_timeout_s:
                estimate = est
        t = self.tracker.sample_time_s
        resampled = resample_horizon(horizon, ref_stamp / NS_PER_S, t, stamp / NS_PER_S, self.tracker.horizon_length - 1)
        self._control(stamp, pose, resampled, estimate, ages)

    def _control(self, stamp: int, pose: np.ndarray, horizon: np.ndarray, estimate: np.ndarray | None,
                 ages: dict[str, float]) -> None:
        out = self.tracker.step(pose, horizon, estimate)
        command = out.wheel_command
        if not np.all(np.isfinite(command)):
            self._publish_stop(stamp, "controller produced a non-finite command")
            self.tracker.reset()
            return
        self._stopped = False
        if not out.mpc.solved:
            self.fallbacks += 1
        self.command_pub.publish(make_joint_state(stamp, self.wheel_joints, velocity=command))
        self.torque_pub.publish(make_joint_state(stamp, self.wheel_joints, effort=out.mpc.torque))
        if self.controller_pub is not None:
            self.controller_pub.publish(Float64MultiArray(data=[float(command[i]) for i in self._controller_order]))
        use_estimate = self.options.use_estimate
        level = DiagnosticStatus.OK
        message = "tracking, compensated" if out.compensated else "tracking, no compensation"
        if use_estimate and not out.compensated:
            level, message = DiagnosticStatus.WARN, "tracking WITHOUT compensation: disturbance estimate missing or stale"
        if not out.mpc.solved:
            level, message = DiagnosticStatus.WARN, f"QP not solved ({out.mpc.status}); holding previous torque"
        values = {
            "stamp_ns": stamp,
            "solver_status": out.mpc.status,
            "solve_time_ms": out.mpc.solve_time_s * 1e3,
            "step_time_ms": out.mpc.step_time_s * 1e3,
            "iterations": out.mpc.iterations,
            "fallback_count": self.fallbacks,
            "compensation": "on" if out.compensated else "off",
            "speed_scale": out.speed_scale,
            "acceleration_scale": out.acceleration_scale,
            "torque_rate_n_m": " ".join(f"{v:.9g}" for v in out.mpc.torque_rate),
        }
        values.update({k: round(v, 6) for k, v in ages.items()})
        self._publish_diagnostics(level, message, values)

    def _publish_stop(self, stamp: int, reason: str) -> None:
        """Zero wheel speeds (finite, safe) and an ERROR/WARN diagnostic."""
        self.tracker.reset()
        self.command_pub.publish(make_joint_state(stamp, self.wheel_joints, velocity=np.zeros(4)))
        if self.controller_pub is not None:
            self.controller_pub.publish(Float64MultiArray(data=[0.0] * 4))
        if not self._stopped:
            self.get_logger().warn(f"stopping the wheels: {reason}")
        self._stopped = True
        self._publish_diagnostics(DiagnosticStatus.ERROR, f"wheels stopped: {reason}", {"stamp_ns": stamp})

    def _watchdog(self) -> None:
        if self._last_odom_receive is None:
            return
        age = self._now_s() - self._last_odom_receive
        if age > self.options.odom_timeout_s:
            stamp = self.get_clock().now().nanoseconds
            self._publish_stop(stamp, f"odometry is stale ({age:.2f} s old)")

    def _publish_diagnostics(self, level: bytes, message: str, values: dict[str, Any]) -> None:
        self.diag_pub.publish(make_diagnostics(self.get_clock().now().to_msg(), "mwmr/mpc", level, message, values))


def main(args: list[str] | None = None) -> int:
    return run_node("mpc_node", MpcNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
