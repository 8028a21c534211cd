"""One control step of AVPSMO-MPC: MPC + nominal wheel speeds + compensation + limits.

This is the code path both the batch runner and ``mpc_node`` call, so the
two give the same commands for the same inputs.

The MPC state is ``(pose, nominal world velocity)``: the pose is measured,
the velocity is the one the nominal model assigns to the controller's own
nominal wheel speeds, ``D(phi) J_r w_nom``. That is the paper's split
(Remark 1): the MPC works on the nominal, disturbance-free dynamics and the
observer's estimate is fed forward outside it (eq. 45).

The per-step arithmetic on 3- and 4-vectors (state, nominal wheel speeds,
feed-forward, limits, projection) runs on Python floats, with the same
operations in the same order as the array functions it stands for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mwmr_control import reasons as R
from mwmr_control.compensation import WheelLimits, brake_toward_zero, limit_wheel_values
from mwmr_control.model import MecanumParams, project_to_feasible_wheels, project_wheel_values
from mwmr_control.mpc import ModelPredictiveController, MpcConfig, MpcResult


@dataclass
class TrackerOutput:
    """Everything one control step produced.

    Attributes
    ----------
    wheel_command : numpy.ndarray, shape (4,)
        The limited wheel speeds to send [rad/s].
    reason : str
        The decision's reason code (:mod:`mwmr_control.reasons`): ``ok``,
        ``uncompensated``, ``solver_failed``, a braking reason...
    nominal_wheel_speeds : numpy.ndarray, shape (4,)
        ``w_nom(k)`` [rad/s] after anti-windup.
    compensation : numpy.ndarray, shape (4,)
        ``-J_v f_hat`` that was added [rad/s] (zeros without an estimate).
    compensated : bool
        True when an estimate was fed forward.
    mpc : MpcResult or None
        The QP's outcome (None when the step braked without solving).
    speed_scale, acceleration_scale : float
        Limit factors (1 when inactive).
    """

    wheel_command: np.ndarray
    reason: str
    nominal_wheel_speeds: np.ndarray
    compensation: np.ndarray
    compensated: bool
    mpc: MpcResult | None
    speed_scale: float = 1.0
    acceleration_scale: float = 1.0

    @property
    def braking(self) -> bool:
        """True when this command is a stop (toward zero), not tracking."""
        return self.reason not in (R.OK, R.UNCOMPENSATED)


class TrackingController:
    """AVPSMO-MPC wheel-speed controller (paper §5, eq. 45 as DESIGN.md reads it).

    One step: the MPC's torque ``u(k)`` integrates the nominal wheel speeds,
    the estimate is fed forward, and the sum is limited in speed and in
    acceleration per second of elapsed time. When the QP fails the command
    brakes toward zero at the acceleration limit (never a held torque
    integrating into a runaway) until a solve succeeds again; the nodes call
    :meth:`brake` whenever they cannot vouch for their inputs.

    Parameters
    ----------
    mpc_config : MpcConfig
    params : MecanumParams
        Nominal parameters (the controller's model of the robot).
    limits : WheelLimits
    """

    def __init__(self, mpc_config: MpcConfig, params: MecanumParams, limits: WheelLimits) -> None:
        self.mpc = ModelPredictiveController(mpc_config, params)
        self.params = params
        self.limits = limits
        self.sample_time_s = mpc_config.sample_time_s
        # Row lists for the per-step arithmetic on 3- and 4-vectors, done on Python floats
        # (a numpy call on so few numbers costs more than the arithmetic).
        self._jv_rows = self.mpc.dynamics.jv.tolist()
        self._jr_rows = self.mpc.dynamics.jr.tolist()
        self.nominal_wheel_speeds = np.zeros(4)
        self.last_command = np.zeros(4)
        self._repeated_s = 0.0  # time answered by repeat() since the last step() [s]
        self._braking = False  # the last command was a brake (repeat() goes on braking)

    @property
    def horizon_length(self) -> int:
        """``Np + 1``: reference states needed per step."""
        return self.mpc.config.prediction_horizon + 1

    def reset(self) -> None:
        """Standing still: zero nominal speeds, zero last command, forget the MPC plan."""
        self.mpc.reset()
        self.nominal_wheel_speeds = np.zeros(4)
        self.last_command = np.zeros(4)
        self._repeated_s = 0.0
        self._braking = False

    def state(self, pose: np.ndarray) -> np.ndarray:
        """MPC state (6,): measured pose and the nominal world velocity ``D(phi) J_r w_nom``."""
        return np.array(self._state_values(pose, np.asarray(self.nominal_wheel_speeds, dtype=float).tolist()))

    def _state_values(self, pose: np.ndarray, nominal: list[float]) -> list[float]:
        """:meth:`state` as 6 Python floats, ``nominal`` = ``w_nom`` (4 floats) [rad/s]."""
        x, y, phi = np.asarray(pose, dtype=float).tolist()
        w0, w1, w2, w3 = nominal
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = self._jr_rows
        vx, vy = a0 * w0 + a1 * w1 + a2 * w2 + a3 * w3, b0 * w0 + b1 * w1 + b2 * w2 + b3 * w3
        cos, sin = math.cos(phi), math.sin(phi)
        return [x, y, phi, cos * vx - sin * vy, sin * vx + cos * vy, c0 * w0 + c1 * w1 + c2 * w2 + c3 * w3]

    def _feed_forward(self, estimate_body: np.ndarray | None) -> list[float] | None:
        """``-J_v f_hat`` (4 floats) [rad/s], or None without a (finite) estimate (eq. 45)."""
        if estimate_body is None:
            return None
        f0, f1, f2 = np.asarray(estimate_body, dtype=float).tolist()
        # A finite sum means finite entries (inf and NaN propagate); only an overflowing or
        # non-finite sum needs the entries checked one by one.
        if not math.isfinite(f0 + f1 + f2) and not (math.isfinite(f0) and math.isfinite(f1) and math.isfinite(f2)):
            return None
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2), (d0, d1, d2) = self._jv_rows
        return [-(a0 * f0 + a1 * f1 + a2 * f2), -(b0 * f0 + b1 * f1 + b2 * f2),
                -(c0 * f0 + c1 * f1 + c2 * f2), -(d0 * f0 + d1 * f1 + d2 * f2)]

    def step(self, pose: np.ndarray, reference: np.ndarray, estimate_body: np.ndarray | None,
             elapsed_s: float | None = None) -> TrackerOutput:
        """Compute the wheel command for one sample.

        Parameters
        ----------
        pose : numpy.ndarray, shape (3,)
            Measured ``(x [m], y [m], phi [rad])`` of ``base_link`` in ``odom`` (gated).
        reference : numpy.ndarray, shape (Np + 1, 6)
            Reference states at ``t_k .. t_k + Np T`` (world frame, gated).
        estimate_body : numpy.ndarray, shape (3,) or None
            ``f_hat`` in the body frame (gated); ``None`` runs the plain MPC.
        elapsed_s : float, optional
            Time since the previous command was sent [s], for the
            acceleration limit; the sample time ``T`` by default.
        """
        t = self.sample_time_s
        elapsed = t if elapsed_s is None else float(elapsed_s)
        self._repeated_s = 0.0
        previous = np.asarray(self.nominal_wheel_speeds, dtype=float).tolist()
        result = self.mpc.step_values(self._state_values(pose, previous), reference, self.nominal_wheel_speeds)
        if not result.solved:
            return self.brake(elapsed, R.SOLVER_FAILED, result)
        nominal = self.mpc.dynamics.integrate_wheel_values(previous, result.torque.tolist(), t)
        feed_forward = self._feed_forward(estimate_body)
        compensated = feed_forward is not None
        if not compensated:
            feed_forward = [0.0, 0.0, 0.0, 0.0]
        wanted = [n + f for n, f in zip(nominal, feed_forward)]
        last = np.asarray(self.last_command, dtype=float).tolist()
        limited, speed_scale, accel_scale = limit_wheel_values(wanted, last, self.limits, elapsed)
        command = project_wheel_values(limited)
        if not all(map(math.isfinite, command)):
            return self.brake(elapsed, R.COMMAND_NON_FINITE, result)
        if speed_scale < 1.0 or accel_scale < 1.0:
            # Anti-windup: the nominal speeds become those that, compensated,
            # give the command actually sent, so w_nom cannot run away.
            nominal = [c - f for c, f in zip(command, feed_forward)]
        nominal = project_wheel_values(nominal)
        self.nominal_wheel_speeds = np.array(nominal)
        self.last_command = np.array(command)
        self._braking = False
        return TrackerOutput(
            wheel_command=self.last_command,
            reason=R.OK if compensated else R.UNCOMPENSATED,
            nominal_wheel_speeds=self.nominal_wheel_speeds.copy(),
            compensation=np.array(feed_forward),
            compensated=compensated,
            mpc=result,
            speed_scale=speed_scale,
            acceleration_scale=accel_scale,
        )

    def brake(self, elapsed_s: float, reason: str, mpc_result: MpcResult | None = None) -> TrackerOutput:
        """One step of a stop: toward zero at the acceleration limit (or at once, per ``stop_mode``).

        The MPC forgets its plan and torque; the nominal speeds follow the
        command, so tracking resumes from what the wheels really do.
        """
        previous = self.last_command if np.all(np.isfinite(self.last_command)) else np.zeros(4)
        command = project_to_feasible_wheels(brake_toward_zero(previous, self.limits, elapsed_s))
        self.mpc.reset()
        self.nominal_wheel_speeds = command.copy()
        self.last_command = command
        self._braking = True
        return TrackerOutput(command, reason, command.copy(), np.zeros(4), False, mpc_result)

    def repeat(self, elapsed_s: float, limit_s: float, compensated: bool) -> TrackerOutput:
        """A period without a new odometry sample (delay of T or more): the last command again, for at most ``limit_s``.

        Beyond ``limit_s`` of repeats since the last :meth:`step` the base brakes
        as on stale odometry (``odom_stale``), so a sensor that stops delivering
        cannot keep the wheels turning; a brake in progress goes on braking.

        Parameters
        ----------
        elapsed_s : float
            The period answered [s].
        limit_s : float
            The odometry timeout [s].
        compensated : bool
            Whether the repeated command carried an estimate (reported only).
        """
        self._repeated_s += elapsed_s
        if self._repeated_s > limit_s:
            return self.brake(elapsed_s, R.ODOM_STALE)
        if self._braking:
            return self.brake(elapsed_s, R.REPEATED_SAMPLE)
        return TrackerOutput(self.last_command.copy(), R.REPEATED_SAMPLE, self.nominal_wheel_speeds.copy(),
                             np.zeros(4), compensated, None)

    def set_limits(self, limits: WheelLimits) -> None:
        """New wheel limits apply at the next command (a lowered speed limit at once)."""
        self.limits = limits
