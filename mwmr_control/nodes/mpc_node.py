"""``mpc_node``: the AVPSMO-MPC wheel-speed controller as a managed ROS 2 node.

Subscribes ``odom`` (nav_msgs/Odometry), ``reference/trajectory``
(trajectory_msgs/MultiDOFJointTrajectory), ``disturbance_estimate``
(geometry_msgs/TwistStamped) and ``emergency_stop`` (std_msgs/Bool, latched);
publishes ``wheel_commands`` (sensor_msgs/JointState, velocity [rad/s] by
joint name), optionally ``controller_commands`` (std_msgs/Float64MultiArray
for a ros2_control JointGroupVelocityController) and ``cmd_vel`` (the body
twist J_r w), plus ``mpc/torque``, ``mpc/status`` (one DiagnosticArray per
step: reason, solver status and times; in real time T/4 after the step's
command, off its path) and the 1 Hz ``/diagnostics`` summary. Service
``~/enable`` (std_srvs/SetBool) ends an emergency stop (true) or engages
one (false).

Safety (DESIGN.md §6): every input passes the core's input gate; the wheels
brake to zero at the acceleration limit whenever the controller cannot vouch
for its command (odometry rejected or stale, reference stale, solver failed,
emergency stop, not active); one bad message is rejected, counted and never
kills the node; leaving for any reason it can see puts zero on every command
output first. Lifecycle: unconfigured -> inactive -> active (``autostart``
true does both at start-up, as ``ros2 run`` and ``mwmr sim`` expect).

Lockstep mode: the command for the odometry stamped ``t_k`` is computed once
the reference and (if used) the estimate stamped ``t_k`` have arrived.
Real-time mode: a control step runs on the accepted odometry sample nearest
to T after the previous step (at least T minus half the measured odometry
period: 50 Hz odometry gives 10 Hz control), with the newest accepted
reference and estimate.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import SetBool
from trajectory_msgs.msg import MultiDOFJointTrajectory

from mwmr_control import reasons as R
from mwmr_control.compensation import WheelLimits
from mwmr_control.frames import NS_PER_S
from mwmr_control.input_gate import GateConfig, InputGate, ReferenceSample, horizon_covers
from mwmr_control.model import MecanumParams
from mwmr_control.mpc_config import MpcConfig
from mwmr_control.nodes.conversions import (
    contract_qos,
    DiagnosticsWriter,
    ns_to_stamp,
)
from mwmr_control.nodes.diagnostics import LEVELS, DiagnosticsReporter
from mwmr_control.nodes.options import MPC_NODE, MpcNodeOptions
from mwmr_control.nodes.params import ExplainedParameters, declare_schema, install_validator, refuse_unknown_parameters
from mwmr_control.nodes.runtime import run_node, steady_timer
from mwmr_control.nodes.wire import (
    JointStateEncoder,
    estimate_from_cdr,
    header_stamp,
    odometry_from_cdr,
    reference_from_cdr,
)
from mwmr_control.reference import resample_horizon
from mwmr_control.stepping import ExactStampSync
from mwmr_control.tracker import TrackerOutput, TrackingController

#: Weight of the newest interval in the odometry period estimate (exponential average).
ODOM_PERIOD_WEIGHT = 0.2
#: How long leaving waits for subscribers to acknowledge the final zero command [s].
GOODBYE_ACK_S = 0.5
_REJECTED = object()  # lockstep placeholder for an odometry the gate refused
_ZERO4 = np.zeros(4)
#: Real time: the per-step torque and status go out this fraction of T after the command (see ``_queue_status``).
STATUS_DELAY_FRACTION = 0.25
#: Keys of the per-step ``mpc/status`` (in this order; values as strings, times in ms).
STEP_STATUS_KEYS = ("stamp_ns", "reason", "solver_status", "solve_time_ms", "step_time_ms", "iterations",
                    "compensation", "speed_scale", "acceleration_scale")


class MpcNode(ExplainedParameters, LifecycleNode):
    """Thin adapter: parameters -> configs, messages -> gated samples, core -> messages."""

    def __init__(self) -> None:
        super().__init__("mpc_node")
        self.sections = declare_schema(self, MPC_NODE)
        self.options: MpcNodeOptions = self.sections[MpcNodeOptions].build()
        o = self.options
        self.lockstep = o.lockstep
        self.wheel_joints = list(o.wheel_joint_names)
        self._controller_order = [self.wheel_joints.index(n) for n in o.controller_joint_names]
        self.tracker: TrackingController | None = None
        self.gate: InputGate | None = None
        self._active = False
        self._estop = False
        self._reset_inputs()

        qos = contract_qos(self.lockstep)
        overridable = QoSOverridingOptions.with_default_policies()
        # Odometry and the reference arrive as CDR bytes (raw) and are read by mwmr_control.nodes.wire: rclpy's
        # message objects cost ~0.2 ms per reference on the loop's critical path.
        self.create_subscription(Odometry, "odom", self._guarded(self._on_odom), qos,
                                 qos_overriding_options=overridable, raw=True)
        self.create_subscription(MultiDOFJointTrajectory, "reference/trajectory", self._guarded(self._on_reference),
                                 qos, qos_overriding_options=overridable, raw=True)
        self.create_subscription(TwistStamped, "disturbance_estimate", self._guarded(self._on_estimate), qos,
                                 qos_overriding_options=overridable, raw=True)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(Bool, "emergency_stop", self._guarded(self._on_emergency_stop), latched)
        self.create_service(SetBool, "~/enable", self._on_enable)
        self.command_pub = (self.create_publisher(JointState, "wheel_commands", qos,
                                                  qos_overriding_options=overridable)
                            if o.publish_wheel_commands else None)
        self.controller_pub = (self.create_publisher(Float64MultiArray, "controller_commands", qos,
                                                     qos_overriding_options=overridable)
                               if o.publish_controller_commands else None)
        self.twist_pub = None
        if o.twist_output != "none":
            twist_type = TwistStamped if o.twist_output == "twist_stamped" else Twist
            self.twist_pub = self.create_publisher(twist_type, "cmd_vel", qos, qos_overriding_options=overridable)
        self.torque_pub = self.create_publisher(JointState, "mpc/torque", qos) if o.publish_step_status else None
        self.status_pub = self.create_publisher(DiagnosticArray, "mpc/status", qos) if o.publish_step_status else None
        # Written as CDR bytes (mwmr_control.nodes.wire): no rclpy message is built on the command's path.
        self._command_encoder = JointStateEncoder(self.wheel_joints, ("velocity",))
        self._torque_encoder = JointStateEncoder(self.wheel_joints, ("effort",))
        self._status_writer = DiagnosticsWriter(f"{self.get_name()}: step", STEP_STATUS_KEYS, o.hardware_id)
        # Lockstep runs without /clock (one subscriber fewer on the plant's critical path): stamps that are not
        # an answer to a sample (diagnostics, a goodbye zero) come from the newest accepted odometry stamp.
        self._sample_clock_ns = 0
        self.diagnostics = DiagnosticsReporter(self, o.hardware_id, o.diagnostics_period_s,
                                               (lambda: self._sample_clock_ns) if self.lockstep else None)
        steady_timer(self, o.diagnostics_period_s, self._check_other_publishers)
        install_validator(self, self.sections.values(), self._reconfigure)
        refuse_unknown_parameters(self)
        self._status_due: list[tuple[TrackerOutput, int]] = []
        self._status_timer = None
        if not self.lockstep:
            steady_timer(self, self.sample_time_s / 2.0, self._watchdog)
            if self.status_pub is not None:
                self._status_timer = steady_timer(self, STATUS_DELAY_FRACTION * self.sample_time_s,
                                                  self._publish_status_due)
                self._status_timer.cancel()  # armed by the first step
        if o.autostart:
            self.trigger_configure()
            self.trigger_activate()
        self.get_logger().info(
            f"mpc_node up: {'lockstep' if self.lockstep else 'real-time'}, "
            f"{'active' if self._active else 'waiting for a lifecycle manager'}, T={self.sample_time_s} s, "
            f"compensation {'on' if o.use_estimate else 'off'}")

    # ---------------------------------------------------------------- lifecycle
    @property
    def sample_time_s(self) -> float:
        return self.sections[MpcConfig].build().sample_time_s if self.tracker is None else self.tracker.sample_time_s

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Build the controller and the gate from the parameters."""
        robot, limits = self.sections[MecanumParams].build(), self.sections[WheelLimits].build()
        self.tracker = TrackingController(self.sections[MpcConfig].build(), robot, limits)
        self.gate = InputGate(self.sections[GateConfig].build(), robot, limits, self.options.odom_frame,
                              self.options.base_frame)
        self._reset_inputs()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._publish_zero(R.INACTIVE)
        if self.tracker is not None:
            self.tracker.reset()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.tracker, self.gate = None, None
        self._reset_inputs()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._publish_zero(R.SHUTDOWN)
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._publish_zero(R.EXCEPTION)
        return TransitionCallbackReturn.SUCCESS

    def leave(self, reason: str) -> None:
        """Called by run_node before the node is destroyed: zero on every command output, acknowledged."""
        self._active = False
        self._publish_zero(R.SHUTDOWN)
        self._publish_status_due()
        for pub in (self.command_pub, self.controller_pub, self.twist_pub):
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=GOODBYE_ACK_S))
        self.get_logger().info(f"leaving ({reason}): zero published on every command output")

    # ------------------------------------------------------------ configuration
    def _reconfigure(self, touched: set[type]) -> None:
        """Apply accepted live changes: limits at the next command, other blocks by rebuilding the QP."""
        use_estimate = self.options.use_estimate
        self.options = self.sections[MpcNodeOptions].build()
        if self.options.use_estimate != use_estimate:
            self._sync = ExactStampSync(("odom", "reference", "estimate") if self.options.use_estimate
                                        else ("odom", "reference"))
        if self.tracker is None:
            return
        robot, limits = self.sections[MecanumParams].build(), self.sections[WheelLimits].build()
        if GateConfig in touched:
            self.gate.config = self.sections[GateConfig].build()
        if WheelLimits in touched:
            self.tracker.set_limits(limits)
            self.gate.update_limits(robot, limits)
        if MpcConfig in touched:
            old = self.tracker
            self.tracker = TrackingController(self.sections[MpcConfig].build(), robot, limits)
            self.tracker.nominal_wheel_speeds = old.nominal_wheel_speeds
            self.tracker.last_command = old.last_command
            self.get_logger().info("parameters changed: QP rebuilt")

    def _reset_inputs(self) -> None:
        self._pose: np.ndarray | None = None
        self._odom_received: float | None = None
        self._reference: ReferenceSample | None = None
        self._reference_received: float | None = None
        self._estimate: np.ndarray | None = None
        self._estimate_received: float | None = None
        self._last_step_stamp: int | None = None
        self._last_odom_stamp: int | None = None
        self._odom_period_s = self.sample_time_s if self.tracker is not None else 0.1
        self._last_sent: tuple[float, int] | None = None  # steady time, stamp of the last command
        self._sync = ExactStampSync(("odom", "reference", "estimate") if self.options.use_estimate
                                    else ("odom", "reference"))

    # ------------------------------------------------------------------ inputs
    def _guarded(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """A callback that can never kill the node: an exception brakes, is counted and logged."""
        def run(msg: Any) -> None:
            try:
                callback(msg)
            except Exception as exc:  # noqa: BLE001 - one bad message must not stop the controller
                self.get_logger().error(f"{callback.__name__} failed ({type(exc).__name__}: {exc}); braking",
                                        throttle_duration_sec=2.0)
                self.diagnostics.count(R.EXCEPTION)
                if self.tracker is not None and self._active:
                    self._brake(R.EXCEPTION, self._now_ns() or 0)
        run.__name__ = callback.__name__
        return run

    def _now_ns(self) -> int | None:
        """The node clock for stamp checks; None in lockstep (sim time runs in steps)."""
        return None if self.lockstep else self.get_clock().now().nanoseconds

    def _clock_ns(self) -> int:
        """Now for a stamp that answers no sample [ns]: the node clock, in lockstep the newest odometry stamp."""
        return self._sample_clock_ns if self.lockstep else self.get_clock().now().nanoseconds

    def _on_reference(self, data: bytes) -> None:
        self.diagnostics.arrived("reference/trajectory")
        if self.gate is None:
            return
        sample = self.diagnostics.decode(reference_from_cdr, data, R.REFERENCE_MALFORMED, "reference")
        if sample is None:
            return
        verdict = self.gate.judge_reference(sample, self._now_ns())
        self.diagnostics.count(verdict.reason)
        if not verdict.accepted:
            self.diagnostics.set("inputs", verdict.reason, f"reference rejected: {verdict.reason}")
            return
        self._reference, self._reference_received = verdict.value, time.monotonic()
        if self.lockstep:
            self._lockstep_put("reference", verdict.value.stamp_ns, verdict.value)

    def _on_estimate(self, data: bytes) -> None:
        self.diagnostics.arrived("disturbance_estimate")
        if self.gate is None:
            return
        sample = self.diagnostics.decode(estimate_from_cdr, data, R.ESTIMATE_MALFORMED, "estimate")
        if sample is None:
            self._no_estimate(header_stamp(data))
            return
        verdict = self.gate.judge_estimate(sample, self._now_ns())
        self.diagnostics.count(verdict.reason)
        if not verdict.accepted:
            self.diagnostics.set("inputs", verdict.reason, f"estimate rejected: {verdict.reason}")
            self._no_estimate(sample.stamp_ns)
            return
        self._estimate, self._estimate_received = verdict.value, time.monotonic()
        if self.lockstep:
            self._lockstep_put("estimate", sample.stamp_ns, verdict.value)

    def _no_estimate(self, stamp_ns: int | None) -> None:
        """Lockstep: an estimate stamped ``stamp_ns`` that cannot be used still answers that stamp.

        The step waits for an estimate stamped like its odometry; a refused one (wrong frame, not
        finite: the observer's "none for t_k") lets it run uncompensated, as in real time, instead of
        waiting for ever (and the simulated base with it).
        """
        if self.lockstep and stamp_ns is not None:
            self._lockstep_put("estimate", stamp_ns, None)

    def _on_odom(self, data: bytes) -> None:
        self.diagnostics.arrived("odom")
        if self.gate is None:
            return
        sample = self.diagnostics.decode(odometry_from_cdr, data, R.ODOM_MALFORMED, "odometry")
        if sample is None:
            if self.lockstep:  # answered like a refused sample (a brake), when its stamp can be read at all
                stamp = header_stamp(data)
                if stamp is not None:
                    self._lockstep_put("odom", stamp, _REJECTED, R.ODOM_MALFORMED)
            elif self._active:
                self._brake(R.ODOM_MALFORMED, self._now_ns())
            return
        verdict = self.gate.judge_odometry(sample, self._now_ns())
        self.diagnostics.count(verdict.reason)
        if verdict.accepted:
            self._sample_clock_ns = max(self._sample_clock_ns, sample.stamp_ns)
        if self.lockstep:
            if verdict.reason == "odom_frozen" and self._last_sent is not None and \
                    sample.stamp_ns == self._last_sent[1] and self._active:
                # Nothing new was delivered this period: the plant waits for an answer to the same sample.
                self._answer_repeat(sample.stamp_ns)
                return
            self._lockstep_put("odom", sample.stamp_ns, verdict.value if verdict.accepted else _REJECTED,
                               verdict.reason)
            return
        if not self._active:
            return
        if not verdict.accepted:
            self.diagnostics.set("inputs", verdict.reason, f"odometry rejected: {verdict.reason}")
            self._brake(verdict.reason, self._now_ns())
            return
        self._pose, self._odom_received = verdict.value, time.monotonic()
        self._update_odom_period(sample.stamp_ns)
        if self._estop:
            self._brake(R.EMERGENCY_STOP, sample.stamp_ns)
            return
        if self._last_step_stamp is not None and sample.stamp_ns - self._last_step_stamp < \
                (self.sample_time_s - 0.5 * self._odom_period_s) * NS_PER_S:
            return  # odometry faster than the control period: step on the sample nearest to T
        self._control(sample.stamp_ns, verdict.value, self._fresh_estimate())

    def _answer_repeat(self, stamp_ns: int) -> None:
        """Lockstep, the same sample again: the last command (as the batch runner), or a brake.

        An emergency stop brakes; so does a run of repeats longer than the
        odometry timeout (the tracker's rule).
        """
        if self._estop:
            self._brake(R.EMERGENCY_STOP, stamp_ns)
            return
        out = self.tracker.repeat(self.sample_time_s, self.gate.config.odom_timeout_s,
                                  self._fresh_estimate() is not None)
        if out.reason == R.REPEATED_SAMPLE:  # the same sample answered again: the command only, as before
            self._publish_command(out.wheel_command, stamp_ns)
        else:
            self._send(out, stamp_ns)

    def _update_odom_period(self, stamp_ns: int) -> None:
        """Exponential average of the accepted odometry intervals [s], at most T."""
        if self._last_odom_stamp is not None and stamp_ns > self._last_odom_stamp:
            dt = min((stamp_ns - self._last_odom_stamp) / NS_PER_S, self.sample_time_s)
            self._odom_period_s += ODOM_PERIOD_WEIGHT * (dt - self._odom_period_s)
        self._last_odom_stamp = stamp_ns

    def _fresh_estimate(self) -> np.ndarray | None:
        if not self.options.use_estimate or self._estimate is None:
            return None
        if time.monotonic() - self._estimate_received > self.gate.config.estimate_timeout_s:
            return None
        return self._estimate

    def _on_emergency_stop(self, msg: Bool) -> None:
        if msg.data and not self._estop:
            self._estop = True
            self.get_logger().error("emergency stop: braking; call ~/enable (true) to resume")
            self.diagnostics.count(R.EMERGENCY_STOP)
            if self.tracker is not None and self._active:
                self._brake(R.EMERGENCY_STOP, self._now_ns() or 0)

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data:
            was = self._estop
            self._estop = False
            response.message = "emergency stop cleared" if was else "already enabled"
        else:
            self._on_emergency_stop(Bool(data=True))
            response.message = "emergency stop engaged"
        response.success = True
        self.get_logger().warn(f"~/enable({request.data}): {response.message}")
        return response

    # ----------------------------------------------------------------- lockstep
    def _lockstep_put(self, name: str, stamp_ns: int, value: Any, reason: str = R.OK) -> None:
        if name == "odom":
            value = (value, reason)
        inputs = self._sync.put(name, stamp_ns, value)
        if inputs is None or not self._active:
            return
        pose, odom_reason = inputs["odom"]
        if pose is _REJECTED:
            self._brake(odom_reason, stamp_ns)
        elif self._estop:
            self._brake(R.EMERGENCY_STOP, stamp_ns)
        else:
            self._control(stamp_ns, pose, inputs.get("estimate"), inputs["reference"])

    # ------------------------------------------------------------------ control
    def _command_stamp(self, stamp_ns: int) -> int:
        """The stamp of the next command: the odometry it answers, never before the previous command's.

        Brakes are stamped with the node's clock; a later odometry may carry an
        earlier stamp, and a consumer must never see command stamps go back.
        """
        if self.lockstep or self._last_sent is None:
            return stamp_ns
        return max(stamp_ns, self._last_sent[1] + 1)

    def _elapsed_s(self, stamp_ns: int) -> float:
        """Time since the last command, for the acceleration limit [s].

        Lockstep: T (the simulated base applies each command over one control
        period, whatever the odometry stamps' jitter), as the batch runner does.
        Real time: the steady time since it was sent, and not more than the
        stamp difference, so a checker reading either clock sees the limit kept.
        """
        if self._last_sent is None or self.lockstep:
            return self.sample_time_s
        sent_at, last_stamp = self._last_sent
        by_stamp = (stamp_ns - last_stamp) / NS_PER_S
        return max(0.0, min(time.monotonic() - sent_at, by_stamp))

    def _control(self, stamp_ns: int, pose: np.ndarray, estimate: np.ndarray | None,
                 reference: ReferenceSample | None = None) -> None:
        """One control step on a gated pose; brakes when the reference cannot be vouched for."""
        reference = reference if reference is not None else self._reference
        t = self.sample_time_s
        if reference is None:
            self._brake(R.WAITING_REFERENCE, stamp_ns)
            return
        if not self.lockstep and (time.monotonic() - self._reference_received > self.gate.config.reference_timeout_s
                                  or not horizon_covers(reference, stamp_ns, t)):
            self._brake(R.REFERENCE_STALE, stamp_ns)
            return
        horizon = resample_horizon(reference.times_s, reference.states, (stamp_ns - reference.stamp_ns) / NS_PER_S,
                                   self.tracker.horizon_length - 1, t)
        self._last_step_stamp = stamp_ns
        stamp_ns = self._command_stamp(stamp_ns)
        self._send(self.tracker.step(pose, horizon, estimate, self._elapsed_s(stamp_ns)), stamp_ns)

    def _brake(self, reason: str, stamp_ns: int | None) -> None:
        if self.tracker is None:
            return
        stamp_ns = self._command_stamp(stamp_ns if stamp_ns is not None else self._clock_ns())
        self._send(self.tracker.brake(self._elapsed_s(stamp_ns), reason), stamp_ns)

    def _watchdog(self) -> None:
        """Real time, every T/2: brake on lost odometry, an emergency stop, or zeros while inactive."""
        if not self._active:
            if self.options.inactive_output == "zeros":
                self._publish_zero(R.INACTIVE)
            return
        if self.tracker is None:
            return
        if self._estop:
            self._brake(R.EMERGENCY_STOP, None)
        elif self._odom_received is None:
            self._brake(R.WAITING_ODOMETRY, None)
        elif time.monotonic() - self._odom_received > self.gate.config.odom_timeout_s:
            self._brake(R.ODOM_STALE, None)

    # ----------------------------------------------------------------- outputs
    def _send(self, out: TrackerOutput, stamp_ns: int) -> None:
        """Publish one command on every output (finite and limited by construction), then its status."""
        command = out.wheel_command
        if not np.all(np.isfinite(command)):  # defence in depth: nothing non-finite ever leaves
            command, out.reason = np.zeros(4), R.COMMAND_NON_FINITE
            self.tracker.reset()
        self._publish_command(command, stamp_ns)
        self._last_sent = (time.monotonic(), stamp_ns)
        self.diagnostics.count(out.reason)
        if self.status_pub is not None:
            self._queue_status(out, stamp_ns)
        self.diagnostics.set("control", out.reason, _message(out), estop=self._estop,
                             compensation="on" if out.compensated else "off")

    def _publish_command(self, command: np.ndarray, stamp_ns: int) -> None:
        if self.command_pub is not None:
            self.command_pub.publish(self._command_encoder.encode(stamp_ns, command))
        if self.controller_pub is not None:
            self.controller_pub.publish(Float64MultiArray(data=[float(command[i]) for i in self._controller_order]))
        if self.twist_pub is not None:
            self.twist_pub.publish(self._twist(command, stamp_ns))

    def _twist(self, command: np.ndarray, stamp_ns: int) -> TwistStamped | Twist:
        jr = (self.tracker.mpc.dynamics.jr if self.tracker is not None else None)
        vx, vy, wz = (jr @ command) if jr is not None else (0.0, 0.0, 0.0)
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = float(vx), float(vy), float(wz)
        if self.options.twist_output == "twist":
            return twist
        msg = TwistStamped(twist=twist)
        msg.header.stamp = ns_to_stamp(stamp_ns)
        msg.header.frame_id = self.options.base_frame
        return msg

    def _publish_zero(self, reason: str) -> None:
        """Zero on every command output now (stamped now), whatever the state."""
        now = self._clock_ns()
        # After the last answered stamp even in lockstep: a goodbye is not the answer to any odometry.
        stamp_ns = now if self._last_sent is None else max(now, self._last_sent[1] + 1)
        self._publish_command(np.zeros(4), stamp_ns)
        self._last_sent = (time.monotonic(), stamp_ns)
        self.diagnostics.count(reason)
        self.diagnostics.set("control", reason, f"wheels at zero: {reason}")

    def _queue_status(self, out: TrackerOutput, stamp_ns: int) -> None:
        """The step's torque and status: at once in lockstep; in real time T/4 later, in order.

        Why later: published right after the command, they would take the
        CPU while the base driver (and the observer and recorder) receive
        that command: on 2 cores 0.3-0.6 ms of the command's latency
        (benchmarks/bench_latency.py). Every step still gets its status,
        stamped like its command.
        """
        if self._status_timer is None:
            self._publish_status(out, stamp_ns)
            return
        self._status_due.append((out, stamp_ns))
        if self._status_timer.is_canceled():
            self._status_timer.reset()

    def _publish_status_due(self) -> None:
        """Real time: publish the queued statuses (the one-shot timer's callback)."""
        if self._status_timer is not None:
            self._status_timer.cancel()
        due, self._status_due = self._status_due, []
        for out, stamp_ns in due:
            self._publish_status(out, stamp_ns)

    def _publish_status(self, out: TrackerOutput, stamp_ns: int) -> None:
        mpc = out.mpc
        if self.torque_pub is not None:
            self.torque_pub.publish(self._torque_encoder.encode(stamp_ns, mpc.torque if mpc is not None else _ZERO4))
        values = (stamp_ns, out.reason, mpc.status if mpc is not None else "not run",
                  (mpc.solve_time_s if mpc is not None else 0.0) * 1e3,
                  (mpc.step_time_s if mpc is not None else 0.0) * 1e3,
                  mpc.iterations if mpc is not None else 0, "on" if out.compensated else "off",
                  out.speed_scale, out.acceleration_scale)
        self.status_pub.publish(self._status_writer.fill(stamp_ns, LEVELS[R.level_of(out.reason)], _message(out),
                                                         values))

    def _check_other_publishers(self) -> None:
        """Warn when another node publishes on the wheel command topic (two controllers fighting)."""
        if self.command_pub is None:
            return
        me = (self.get_name(), self.get_namespace())
        others = [f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                  for i in self.get_publishers_info_by_topic(self.command_pub.topic_name)
                  if (i.node_name, i.node_namespace) != me]
        if others:
            self.diagnostics.count(R.ANOTHER_PUBLISHER)
            self.diagnostics.set("outputs", R.ANOTHER_PUBLISHER, f"another publisher on {self.command_pub.topic_name}: "
                                 + ", ".join(sorted(set(others))))
            self.get_logger().warn(f"another publisher on {self.command_pub.topic_name}: {', '.join(others)}",
                                   throttle_duration_sec=10.0)
        else:
            self.diagnostics.set("outputs", R.OK, "sole publisher of the wheel commands")


def _message(out: TrackerOutput) -> str:
    if out.reason == R.OK:
        return "tracking, compensated"
    if out.reason == R.UNCOMPENSATED:
        return "tracking WITHOUT compensation: disturbance estimate missing, stale or rejected"
    return f"braking: {R.REASONS.get(out.reason, R.REASONS[R.EXCEPTION]).meaning}" if out.braking else out.reason


def main(args: list[str] | None = None) -> int:
    return run_node("mpc_node", MpcNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
