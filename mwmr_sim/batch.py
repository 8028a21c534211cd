"""Closed-loop batch simulation without ROS.

One control period, in the order the ROS pipeline runs it in lockstep mode
(DESIGN.md §2), so both give the same trajectory:

1. the simulated base hands over the newest delivered odometry sample
   (stamp = its measurement time ``t_m <= t_k``; ``t_m = t_k`` without
   delay) and the joint states delivered in the period
   (:class:`~mwmr_sim.simulated_base.SimulatedBase`);
2. the observer takes that pose and the wheel speeds of the interval since
   the previous sample -- the command applied over the last period (the
   paper's ``v``) or, with ``loop.observer_wheel_input: encoders``, the mean
   measured speeds between the two stamps (:class:`~mwmr_control.encoders.EncoderHistory`)
   -- with ``dt`` the stamps' difference, and returns ``f_hat``. A sample
   seen before (nothing new delivered) is not fed again: the estimate is held;
3. the reference gives its ``Np + 1`` states from ``t_m`` (the pose's time,
   as ``mpc_node`` resamples the reference to the odometry stamp);
4. the tracker (MPC + compensation + limits) returns the wheel command
   (a non-finite one is replaced by zeros and counted, as the nodes do);
5. the base holds it over ``[t_k, t_{k+1}]``.

Metrics use the true pose at ``t_k`` against the reference at ``t_k``;
the measured pose is logged beside it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mwmr_control import reasons as R
from mwmr_control.encoders import EncoderHistory
from mwmr_control.frames import yaw_to_quaternion
from mwmr_control.input_gate import GateConfig, InputGate, OdometrySample
from mwmr_control.observers import make_observer
from mwmr_control.stepping import ObserverStepper
from mwmr_control.tracker import TrackingController
from mwmr_control.validation import require_choice
from mwmr_sim.scenario import Scenario
from mwmr_sim.simulated_base import SimulatedBase

#: The paper's comparison: controller name -> observer it feeds forward (plain MPC has none).
CONTROLLER_TO_OBSERVER = {"mpc": "none", "avpsmo": "avpsmo", "dpsmo": "dpsmo", "smdo": "smdo",
                          "atsmdo": "atsmdo", "neso": "neso"}
CONTROLLERS = tuple(CONTROLLER_TO_OBSERVER)


@dataclass
class RunLog:
    """Per-sample record of one run, every array with ``steps`` rows.

    Attributes
    ----------
    time_s : (N,) control instants t_k [s]
    pose : (N, 3) true (x, y, phi) at t_k [m, m, rad] (what the metrics judge)
    reference : (N, 6) reference state at t_k
    wheel_command : (N, 4) sent command [rad/s]
    disturbance : (N, 3) true f(t_k) (with slip pulses), body frame
    estimate : (N, 3) f_hat_k fed forward, body frame (zeros for plain MPC)
    torque, torque_rate : (N, 4) u_k, du_k [N m]
    solve_time_s : (N,) OSQP solve time [s]
    step_time_s : (N,) wall time of observer + MPC + compensation [s]
    solved : (N,) bool, OSQP solution used

    The rest is known only to the batch runner (None or 0 in a log from ROS):

    measured_pose : (N, 3) the pose the controller got at t_k
    measurement_time_s : (N,) its stamp t_m [s]
    fresh_odometry : (N,) bool, a new sample was delivered in the period
    wheel_speeds : (N, 4) actual wheel speeds at t_k [rad/s]
    observer_wheel_input : (N, 4) the wheel speeds the observer integrated [rad/s]
    compensated : (N,) bool, the estimate was fed forward
    non_finite_commands : steps whose command was not finite (zeros were sent)
    observer_resets, estimate_rejections, gain_limitations : the observer's counters at the end
    observer_events : (time [s], reason code) of every observer event
    tracker_reasons : {reason code: steps} of every step the tracker did not report ``ok``
    previous_wheel_command : (4,) the command sent before the first sample's [rad/s]; None: the base
        started at rest (zeros). A real-time log can start while the controller already runs.
    command_time_s : (N,) the stamp of the command in effect at each sample, on ``time_s``'s clock [s]; None:
        the samples are the commands. A real-time log's samples (the plant's ticks, e.g. 50 Hz) need not be.
    previous_command_time_s : the stamp of ``previous_wheel_command`` [s]; None: T before the first.
    """

    controller: str
    scenario: str
    run_index: int
    time_s: np.ndarray
    pose: np.ndarray
    reference: np.ndarray
    wheel_command: np.ndarray
    disturbance: np.ndarray
    estimate: np.ndarray
    torque: np.ndarray
    torque_rate: np.ndarray
    solve_time_s: np.ndarray
    step_time_s: np.ndarray
    solved: np.ndarray
    wall_time_s: float = 0.0
    measured_pose: np.ndarray | None = None
    measurement_time_s: np.ndarray | None = None
    fresh_odometry: np.ndarray | None = None
    wheel_speeds: np.ndarray | None = None
    observer_wheel_input: np.ndarray | None = None
    compensated: np.ndarray | None = None
    non_finite_commands: int = 0
    observer_resets: int = 0
    estimate_rejections: int = 0
    gain_limitations: int = 0
    observer_events: list[tuple[float, str]] = field(default_factory=list)
    tracker_reasons: dict[str, int] = field(default_factory=dict)
    previous_wheel_command: np.ndarray | None = None
    command_time_s: np.ndarray | None = None
    previous_command_time_s: float | None = None



def odometry_sample_of(sample) -> OdometrySample:
    """A simulated measurement as the input gate sees an Odometry message (frames odom / base_link)."""
    qx, qy, qz, qw = yaw_to_quaternion(float(sample.pose[2]))
    return OdometrySample(sample.stamp_ns, "odom", "base_link", float(sample.pose[0]), float(sample.pose[1]),
                          qx, qy, qz, qw)


def build_tracker(scenario: Scenario) -> TrackingController:
    """The tracking controller a scenario describes."""
    return TrackingController(scenario.mpc, scenario.robot, scenario.limits)


def run_closed_loop(scenario: Scenario, controller: str, steps: int | None = None) -> RunLog:
    """Simulate ``controller`` (``mpc`` or an observer name) on ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    controller : str
        One of ``mpc, avpsmo, dpsmo, smdo, atsmdo, neso``.
    steps : int, optional
        Number of samples (default: the scenario's duration / T).
    """
    require_choice("controller", controller, CONTROLLERS)
    started = time.perf_counter()
    t_s = scenario.sample_time_s
    n = scenario.steps if steps is None else int(steps)
    observer_name = CONTROLLER_TO_OBSERVER[controller]
    observer = make_observer(observer_name, scenario.robot, scenario.observers[observer_name])
    if scenario.loop.observer_initial_pose is not None:
        observer.reset(np.asarray(scenario.loop.observer_initial_pose, dtype=float))
    use_encoders = scenario.loop.observer_wheel_input == "encoders"
    encoders = EncoderHistory()
    newest_velocities: np.ndarray | None = None  # of the newest joint sample (encoders)
    tracker = build_tracker(scenario)
    gate = InputGate(GateConfig(), scenario.robot, scenario.limits)
    stepper = ObserverStepper()
    base = SimulatedBase.from_scenario(scenario)
    np_ = scenario.mpc.prediction_horizon
    log = {key: np.zeros((n, width)) for key, width in
           (("pose", 3), ("reference", 6), ("wheel_command", 4), ("disturbance", 3), ("estimate", 3),
            ("torque", 4), ("torque_rate", 4), ("measured_pose", 3), ("wheel_speeds", 4),
            ("observer_wheel_input", 4))}
    times, solve_times, step_times, stamps = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    solved, fresh, compensated = (np.zeros(n, dtype=bool) for _ in range(3))
    applied = np.zeros(4)
    estimate = np.zeros(3)
    previous_stamp: int | None = None
    non_finite = 0
    events: list[tuple[float, str]] = []
    reasons: dict[str, int] = {}
    for k in range(n):
        seen = base.observe()
        sample = seen.odometry
        truth = base.truth()
        tick = time.perf_counter()
        wheel_input = applied
        reason = None  # set when this period brakes or repeats instead of tracking
        if sample.stamp_ns == previous_stamp:
            reason = R.REPEATED_SAMPLE  # nothing new delivered: the last command again, as mpc_node does
        else:
            # The same gate as the nodes: a refused pose brakes (a jump that stays is a new track).
            verdict = gate.judge_odometry(odometry_sample_of(sample), None)
            if not verdict.accepted:
                reason = verdict.reason
            else:
                if verdict.reason == R.RELOCALISED:
                    observer.reset()
                    stepper.reset()
                    events.append((k * t_s, R.RELOCALISED))
                if use_encoders:
                    for joint in seen.joint_samples:
                        encoders.add(joint.stamp_ns, joint.wheel_positions)
                        newest_velocities = np.asarray(joint.wheel_velocities, dtype=float)
                    if previous_stamp is not None:
                        measured = encoders.mean_speeds(previous_stamp, sample.stamp_ns)
                        if measured is not None and not gate.judge_encoder_speeds(measured).accepted:
                            # An encoder jump: the newest measured velocities, as observer_node does.
                            measured = newest_velocities if newest_velocities is not None else np.zeros(4)
                        wheel_input = applied if measured is None else measured
                decision = stepper.step(sample.stamp_ns)
                # A (re)start takes the sample as z_hat(0) (or keeps a preset one): dt is then T.
                estimate = observer.update(sample.pose, wheel_input, t_s if decision.restart else decision.dt_s)
                if observer.last_event is not None:
                    events.append((k * t_s, observer.last_event))
                previous_stamp = sample.stamp_ns
        on_tick = sample.stamp_ns == base.time_ns
        # k T and stamp / 1e9 differ by ~1e-14 s; the paper's loop keeps k T.
        horizon = scenario.reference.horizon(k * t_s if on_tick else sample.time_s, np_, t_s)
        usable = observer_name != "none" and gate.judge_estimate_value(estimate).accepted
        if reason == R.REPEATED_SAMPLE:
            out = tracker.repeat(t_s, gate.config.odom_timeout_s, usable)
        elif reason is not None:
            out = tracker.brake(t_s, reason)
        else:
            out = tracker.step(sample.pose, horizon, estimate if usable else None)
        step_times[k] = time.perf_counter() - tick
        command = out.wheel_command
        if not np.all(np.isfinite(command)):
            non_finite += 1
            command = np.zeros(4)
            tracker.reset()
        applied = command
        times[k] = k * t_s
        log["pose"][k] = truth.pose
        log["wheel_command"][k] = applied
        log["disturbance"][k] = truth.disturbance_body
        log["estimate"][k] = estimate
        log["measured_pose"][k] = sample.pose
        log["wheel_speeds"][k] = truth.wheel_speeds
        log["observer_wheel_input"][k] = wheel_input
        stamps[k] = sample.time_s
        fresh[k] = seen.fresh
        compensated[k] = out.compensated
        if out.reason != R.OK:
            reasons[out.reason] = reasons.get(out.reason, 0) + 1
        if out.mpc is not None:
            log["torque"][k] = out.mpc.torque
            log["torque_rate"][k] = out.mpc.torque_rate
            solve_times[k] = out.mpc.solve_time_s
            solved[k] = out.mpc.solved
        base.step(applied)
    # The reference at every t_k in one vectorised call (t_s * k: the same floats as the loop's k * t_s).
    log["reference"] = scenario.reference.horizon(0.0, n - 1, t_s) if n else np.zeros((0, 6))
    return RunLog(
        controller=controller,
        scenario=scenario.name,
        run_index=scenario.run_index,
        time_s=times,
        solve_time_s=solve_times,
        step_time_s=step_times,
        solved=solved,
        wall_time_s=time.perf_counter() - started,
        measurement_time_s=stamps,
        fresh_odometry=fresh,
        compensated=compensated,
        non_finite_commands=non_finite,
        # The observer's own re-anchors and restarts, and the restarts a relocalised pose caused.
        observer_resets=observer.resets + sum(1 for _, e in events if e == R.RELOCALISED),
        estimate_rejections=observer.estimate_rejections,
        gain_limitations=observer.gain_limitations,
        observer_events=events,
        tracker_reasons=reasons,
        **log,
    )
