"""``observer_node``: a lumped-disturbance observer (AVPSMO by default) as a ROS 2 node.

Subscribes ``odom`` (the pose z) and the applied wheel speeds v: the MPC's
``wheel_commands`` by default, or a base driver's measured ``joint_states``
(``wheel_input: joint_states``); publishes ``disturbance_estimate``
(geometry_msgs/TwistStamped: f_hat in ``base_frame`` as linear.x, linear.y,
angular.z, stamped like the odometry it used) and the 1 Hz ``/diagnostics``
summary (reason counts, input rates, adaptive gains, resets).

Every input passes the core's input gate; the observer steps by the core's
one rule (first sample, dt from stamps, gaps and a clock that goes back
restart it); a non-finite or implausible estimate restarts it and nothing
is published for that sample, so the MPC runs uncompensated and says so
(lockstep: NaN is published for it, "none for t_k", since the MPC waits for
an estimate of every sample; refused odometry is answered the same way).

Lockstep mode: odometry stamped ``t_k`` is processed once the wheel command
stamped ``t_{k-1}`` (the one applied over the last sample) has arrived, so a
run does not depend on message arrival order. Real time: each sample is
processed on arrival with the newest wheel speeds; with ``joint_states``
once the joint state covering its stamp has arrived (a base may publish it
after the odometry), at the latest when the next odometry sample arrives,
then with the newest measured velocities.
"""

from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState

from mwmr_control import reasons as R
from mwmr_control.compensation import WheelLimits
from mwmr_control.encoders import EncoderHistory
from mwmr_control.input_gate import GateConfig, InputGate
from mwmr_control.model import MecanumParams
from mwmr_control.nodes.conversions import (
    JOINT_STATES_DEPTH,
    contract_qos,
    TwistStampedWriter,
)
from mwmr_control.nodes.diagnostics import DiagnosticsReporter
from mwmr_control.nodes.options import OBSERVER_NODE, ObserverNodeOptions
from mwmr_control.nodes.params import ExplainedParameters, declare_schema, install_validator, refuse_unknown_parameters
from mwmr_control.nodes.runtime import run_node
from mwmr_control.nodes.wire import header_stamp, odometry_from_cdr, wheel_sample_from_cdr
from mwmr_control.observers import OBSERVERS, make_observer
from mwmr_control.stepping import ObserverRunner, ObserverStepper, StepperConfig



#: Lockstep: the estimate published for a sample that has none (refused by every consumer's gate).
_NO_ESTIMATE = np.full(3, np.nan)


class ObserverNode(ExplainedParameters, Node):
    """Thin adapter around :mod:`mwmr_control.observers`."""

    def __init__(self) -> None:
        super().__init__("observer_node")
        # Every law's block is declared (so one file can hold them all); `observer` picks the one that runs.
        self.sections = declare_schema(self, OBSERVER_NODE)
        self.options: ObserverNodeOptions = self.sections[ObserverNodeOptions].build()
        o = self.options
        self.name_ = o.observer
        self.wheel_joints = list(o.wheel_joint_names)
        self.lockstep = o.lockstep
        self._build()
        qos = contract_qos(self.lockstep)
        overridable = QoSOverridingOptions.with_default_policies()
        # Raw CDR read by mwmr_control.nodes.wire (3 us instead of rclpy's 37 us per message, on the loop's path).
        self.create_subscription(Odometry, "odom", self._on_odom, qos, qos_overriding_options=overridable, raw=True)
        wheel_topic = "wheel_commands" if o.wheel_input == "commands" else "joint_states"
        # joint_states come several per odometry sample (50 Hz and more): a deep queue loses none under load.
        wheel_qos = qos if o.wheel_input == "commands" else contract_qos(self.lockstep, JOINT_STATES_DEPTH)
        self.create_subscription(JointState, wheel_topic, self._on_wheels, wheel_qos,
                                 qos_overriding_options=overridable, raw=True)
        self.estimate_pub = self.create_publisher(TwistStamped, "disturbance_estimate", qos,
                                                  qos_overriding_options=overridable)
        self._estimate_writer = TwistStampedWriter(o.base_frame)
        # Lockstep runs without /clock (one subscriber fewer on the plant's critical path): the diagnostics
        # are stamped with the newest accepted odometry stamp, the loop's sim time.
        self._sample_clock_ns = 0
        self.diagnostics = DiagnosticsReporter(self, o.hardware_id, o.diagnostics_period_s,
                                               (lambda: self._sample_clock_ns) if self.lockstep else None)
        install_validator(self, self.sections.values(), self._reconfigure)
        refuse_unknown_parameters(self)
        self.get_logger().info(f"observer_node up: {self.name_}, {'lockstep' if self.lockstep else 'real-time'}, "
                               f"wheel input from {wheel_topic}")

    # ------------------------------------------------------------ configuration
    def _build(self) -> None:
        robot, limits = self.sections[MecanumParams].build(), self.sections[WheelLimits].build()
        config_type = OBSERVERS[self.name_][1]
        config = self.sections[config_type].build() if config_type in self.sections else None
        self.observer = make_observer(self.name_, robot, config)
        self.gate = InputGate(self.sections[GateConfig].build(), robot, limits, self.options.odom_frame,
                              self.options.base_frame)
        self.runner = ObserverRunner(self.observer, ObserverStepper(self.sections[StepperConfig].build()), self.gate)
        self._wheels: np.ndarray | None = None
        self._wheels_received: float | None = None
        self._encoders = EncoderHistory()  # wheel_input joint_states: positions by stamp
        self._commands: dict[int, np.ndarray] = {}  # lockstep: command by stamp
        self._pending: dict[int, np.ndarray] = {}  # lockstep: odometry waiting for its input command
        # Real time, joint_states: (stamp, pose) of an odometry sample whose covering joint state has not come yet.
        self._waiting: tuple[int, np.ndarray] | None = None
        self._last_stamp: int | None = None
        self._answered: int | None = None  # stamp of the newest estimate published (lockstep: or NaN)

    def _reconfigure(self, touched: set[type]) -> None:
        """New gains restart the observer (its adaptive gains and states); new timeouts apply at once."""
        self.options = self.sections[ObserverNodeOptions].build()
        if touched <= {GateConfig}:
            self.gate.config = self.sections[GateConfig].build()
            return
        self._build()
        self.get_logger().info("parameters changed: observer restarted")

    def _restart(self, reason: str) -> None:
        self._waiting = None
        self.runner.restart()
        self.diagnostics.count(reason)

    # ------------------------------------------------------------------ inputs
    def _now_ns(self) -> int | None:
        return None if self.lockstep else self.get_clock().now().nanoseconds

    def _on_wheels(self, data: bytes) -> None:
        self.diagnostics.arrived("wheels")
        sample = self.diagnostics.decode(wheel_sample_from_cdr, data, R.WHEELS_MALFORMED, "wheel speeds")
        if sample is None:
            return
        # Commands are not sensor samples: the newest one is what is applied, whatever its stamp source
        # (the MPC stamps brakes with its clock and steps with odometry stamps).
        now = self._now_ns() if self.options.wheel_input == "joint_states" else None
        if self.options.wheel_input == "commands":
            self.gate.forget_stamps("wheels")
        verdict = self.gate.judge_wheels(sample, self.wheel_joints, now)
        if not verdict.accepted:
            self.diagnostics.count(verdict.reason)
            self.diagnostics.set("inputs", verdict.reason, f"wheel speeds rejected: {verdict.reason}")
            return
        self._wheels, self._wheels_received = verdict.value, time.monotonic()
        if self.options.wheel_input == "joint_states":
            if len(sample.position) == len(sample.names) and all(map(math.isfinite, sample.position)):
                index = {n: i for i, n in enumerate(sample.names)}
                self._encoders.add(sample.stamp_ns, [sample.position[index[n]] for n in self.wheel_joints])
            if self.lockstep:
                self._drain()
            elif self._waiting is not None and self._encoders.position_at(self._waiting[0]) is not None:
                self._process_waiting()
            return
        if self.lockstep:
            self._commands[sample.stamp_ns] = verdict.value
            self._drain()

    def _on_odom(self, data: bytes) -> None:
        self.diagnostics.arrived("odom")
        sample = self.diagnostics.decode(odometry_from_cdr, data, R.ODOM_MALFORMED, "odometry")
        if sample is None:
            self._no_estimate(header_stamp(data))
            return
        verdict = self.gate.judge_odometry(sample, self._now_ns())
        self.diagnostics.count(verdict.reason)
        if not verdict.accepted:
            self.diagnostics.set("inputs", verdict.reason, f"odometry rejected: {verdict.reason}")
            self._no_estimate(sample.stamp_ns)
            return
        self._sample_clock_ns = max(self._sample_clock_ns, sample.stamp_ns)
        if verdict.reason == R.RELOCALISED:
            self._restart(R.RELOCALISED)
        if self.lockstep:
            self._pending[sample.stamp_ns] = verdict.value
            self._drain()
            return
        if self._wheels is None or time.monotonic() - self._wheels_received > self.gate.config.wheel_timeout_s:
            self._restart(R.WHEELS_STALE)  # integrating with stale wheel speeds would invent a disturbance
            self.diagnostics.set("estimate", R.WHEELS_STALE, "no estimate: wheel speeds missing or stale")
            return
        if self._waiting is not None:  # its joint state never came: the newest measured velocities stand in
            self._process_waiting()
        if self.options.wheel_input == "joint_states" and self._last_stamp is not None and \
                self._encoders.position_at(sample.stamp_ns) is None:
            # A base (and the simulated plant) may publish the odometry before the joint state of the same
            # instant: wait for the joint state that covers it, at the latest until the next odometry sample.
            self._waiting = (sample.stamp_ns, verdict.value)
            return
        self._process(sample.stamp_ns, verdict.value, self._measured_wheels(sample.stamp_ns, self._wheels))

    def _process_waiting(self) -> None:
        """Real time: estimate on the odometry sample that waited for its joint state."""
        stamp, pose = self._waiting
        self._waiting = None
        self._process(stamp, pose, self._measured_wheels(stamp, self._wheels))

    def _measured_wheels(self, stamp: int, fallback: np.ndarray | None) -> np.ndarray | None:
        """The wheel speeds applied since the previous sample: the commands, or the encoders' mean speeds.

        With ``joint_states`` the mean speed between the two odometry stamps
        from the encoder positions (interpolated between joint states); the
        newest measured velocities when the positions do not cover the interval
        (real time) or give a speed no wheel can have (an encoder jump).
        """
        if self.options.wheel_input != "joint_states" or self._last_stamp is None:
            return fallback
        measured = self._encoders.mean_speeds(self._last_stamp, stamp)
        if measured is None:
            return fallback
        verdict = self.gate.judge_encoder_speeds(measured)
        if verdict.accepted:
            return verdict.value
        # An encoder jump: the newest measured velocities stand in (the batch runner does the same).
        self.diagnostics.count(verdict.reason)
        self.diagnostics.set("inputs", verdict.reason, f"encoder speeds rejected: {verdict.reason}")
        return self._wheels if self._wheels is not None else np.zeros(4)

    def _drain(self) -> None:
        """Lockstep: process buffered odometry in stamp order once its wheel input is known.

        Commands: the one stamped like the previous odometry (applied since
        then). joint_states: encoder positions covering the interval up to this
        odometry's stamp.
        """
        while self._pending:
            stamp = min(self._pending)
            if self._last_stamp is None:
                wheels = np.zeros(4)
            elif self.options.wheel_input == "joint_states":
                wheels = self._measured_wheels(stamp, None)
                if wheels is None:
                    return
            elif self._last_stamp in self._commands:
                wheels = self._commands[self._last_stamp]
            else:
                return
            pose = self._pending.pop(stamp)
            self._process(stamp, pose, wheels)
            # The next sample needs the command stamped like this one: older ones can go. (Counted from this
            # sample, not the previous one: after a clock that went back, the previous stamp is the old run's,
            # and "older than it" would delete the new run's commands and stall the observer.)
            for old in [s for s in self._commands if s < stamp]:
                del self._commands[old]

    # --------------------------------------------------------------- estimate
    def _no_estimate(self, stamp_ns: int | None) -> None:
        """Lockstep: answer an odometry sample that gets no estimate (refused, or the estimate was) with NaN.

        The lockstep MPC waits for an estimate stamped like its odometry; NaN is "none for t_k": its gate
        refuses it and the step runs uncompensated (as in the batch runner and in real time), instead of
        waiting for ever with the simulated base.
        """
        # (Not for a sample answered already: the plant republishes a sample when nothing new was delivered.)
        if self.lockstep and stamp_ns is not None and stamp_ns != self._answered:
            self._answered = stamp_ns
            self.estimate_pub.publish(self._estimate_writer.fill(stamp_ns, _NO_ESTIMATE))

    def _process(self, stamp: int, pose: np.ndarray, wheels: np.ndarray) -> None:
        reason, estimate = self.runner.update(stamp, pose, wheels)
        self._last_stamp = stamp
        if reason != R.OK:
            self.diagnostics.count(reason)
        event = self.observer.last_event
        if event is not None:  # what the law did by itself: a re-anchor, a capped estimate...
            self.diagnostics.count(event)
            self.diagnostics.set("events", event, f"observer event: {event}")
        if estimate is None:
            self.get_logger().error("observer estimate non-finite or implausible: restarting it",
                                    throttle_duration_sec=2.0)
            self.diagnostics.set("estimate", reason, "observer restarted: estimate was non-finite or implausible")
            self._no_estimate(stamp)
            return
        if reason in (R.OBSERVER_GAP, R.OBSERVER_CLOCK_BACK):
            self.get_logger().warn(f"{reason}: observer restarted")
        self._answered = stamp
        self.estimate_pub.publish(self._estimate_writer.fill(stamp, estimate))
        counters = self.observer.counters()
        self.diagnostics.set("estimate", R.OK, f"{self.name_} estimating", stamp_ns=stamp,
                             estimate=estimate.tolist(), sliding_variable=self.observer.sliding_variable.tolist(),
                             **{k: v for k, v in counters.items() if v is not None},
                             **{k: v for k, v in self.observer.gains().items()})


def main(args: list[str] | None = None) -> int:
    return run_node("observer_node", ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
