"""One control step of AVPSMO-MPC: MPC + nominal wheel speeds + compensation + limits.

This is the code path both the batch runner and ``mpc_node`` call, so the
two give the same commands for the same inputs.

The MPC state is ``(pose, nominal world velocity)``: the pose is measured,
the velocity is the one the nominal model assigns to the controller's own
nominal wheel speeds, ``D(phi) J_r w_nom``. That is the paper's split
(Remark 1): the MPC works on the nominal, disturbance-free dynamics and the
observer's estimate is fed forward outside it (eq. 45).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mwmr_control import reasons as R
from mwmr_control.compensation import WheelLimits, brake_toward_zero, compensate, limit_wheel_command
from mwmr_control.model import MecanumParams, body_to_world, project_to_feasible_wheels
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
        self._jv = self.mpc.dynamics.jv
        self._jr = self.mpc.dynamics.jr
        self.nominal_wheel_speeds = np.zeros(4)
        self.last_command = np.zeros(4)

    @property
    def horizon_length(self) -> int:
        """``Np + 1``: reference states needed per step."""
        return self.mpc.config.prediction_horizon + 1

    def reset(self) -> None:
        """Standing still: zero nominal speeds, zero last command, forget the MPC plan."""
        self.mpc.reset()
        self.nominal_wheel_speeds = np.zeros(4)
        self.last_command = np.zeros(4)

    def state(self, pose: np.ndarray) -> np.ndarray:
        """MPC state (6,): measured pose and the nominal world velocity."""
        velocity = body_to_world(float(pose[2]), self._jr @ self.nominal_wheel_speeds)
        return np.concatenate([np.asarray(pose, dtype=float), velocity])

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
        result = self.mpc.step(self.state(pose), reference, self.nominal_wheel_speeds)
        if not result.solved:
            return self.brake(elapsed, R.SOLVER_FAILED, result)
        nominal = self.mpc.dynamics.integrate_wheel_speeds(self.nominal_wheel_speeds, result.torque, t)
        compensated = estimate_body is not None and bool(np.all(np.isfinite(estimate_body)))
        feed_forward = compensate(np.zeros(4), estimate_body, self._jv) if compensated else np.zeros(4)
        limited = limit_wheel_command(nominal + feed_forward, self.last_command, self.limits, elapsed)
        command = project_to_feasible_wheels(limited.wheel_speeds)
        if not np.all(np.isfinite(command)):
            return self.brake(elapsed, R.COMMAND_NON_FINITE, result)
        if limited.limited:
            # Anti-windup: the nominal speeds become those that, compensated,
            # give the command actually sent, so w_nom cannot run away.
            nominal = command - feed_forward
        self.nominal_wheel_speeds = project_to_feasible_wheels(nominal)
        self.last_command = command
        return TrackerOutput(
            wheel_command=command,
            reason=R.OK if compensated else R.UNCOMPENSATED,
            nominal_wheel_speeds=self.nominal_wheel_speeds.copy(),
            compensation=feed_forward,
            compensated=compensated,
            mpc=result,
            speed_scale=limited.speed_scale,
            acceleration_scale=limited.acceleration_scale,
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
        return TrackerOutput(command, reason, command.copy(), np.zeros(4), False, mpc_result)

    def set_limits(self, limits: WheelLimits) -> None:
        """New wheel limits apply at the next command (a lowered speed limit at once)."""
        self.limits = limits
