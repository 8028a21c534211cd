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

from mwmr_control.compensation import WheelLimits, compensate, limit_wheel_command
from mwmr_control.model import MecanumParams, body_to_world, project_to_feasible_wheels
from mwmr_control.mpc import ModelPredictiveController, MpcConfig, MpcResult


@dataclass
class TrackerOutput:
    """Everything one control step produced.

    Attributes
    ----------
    wheel_command : numpy.ndarray, shape (4,)
        The limited, compensated wheel speeds to send [rad/s].
    nominal_wheel_speeds : numpy.ndarray, shape (4,)
        ``w_nom(k)`` [rad/s] after anti-windup.
    compensation : numpy.ndarray, shape (4,)
        ``-J_v f_hat`` that was added [rad/s] (zeros without an estimate).
    compensated : bool
        True when a finite estimate was fed forward.
    mpc : MpcResult
    speed_scale, acceleration_scale : float
        Limit factors (1 when inactive).
    """

    wheel_command: np.ndarray
    nominal_wheel_speeds: np.ndarray
    compensation: np.ndarray
    compensated: bool
    mpc: MpcResult
    speed_scale: float
    acceleration_scale: float


class TrackingController:
    """AVPSMO-MPC wheel-speed controller (paper §5, eq. 45 as DESIGN.md reads it).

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
        self._jr = self.mpc.dynamics.jr
        self._jv = self.mpc.dynamics.jv
        self.nominal_wheel_speeds = np.zeros(4)
        self.last_command = np.zeros(4)

    @property
    def horizon_length(self) -> int:
        """``Np + 1``: reference states needed per step."""
        return self.mpc.config.prediction_horizon + 1

    def reset(self) -> None:
        """Stop: zero nominal speeds, zero last command, forget the MPC plan."""
        self.mpc.reset()
        self.nominal_wheel_speeds = np.zeros(4)
        self.last_command = np.zeros(4)

    def state(self, pose: np.ndarray) -> np.ndarray:
        """MPC state (6,): measured pose and the nominal world velocity."""
        velocity = body_to_world(float(pose[2]), self._jr @ self.nominal_wheel_speeds)
        return np.concatenate([np.asarray(pose, dtype=float), velocity])

    def step(self, pose: np.ndarray, reference: np.ndarray, estimate_body: np.ndarray | None) -> TrackerOutput:
        """Compute the wheel command for one sample.

        Parameters
        ----------
        pose : numpy.ndarray, shape (3,)
            Measured ``(x [m], y [m], phi [rad])`` of ``base_link`` in ``odom``.
        reference : numpy.ndarray, shape (Np + 1, 6)
            Reference states at ``t_k .. t_k + Np T`` (world frame).
        estimate_body : numpy.ndarray, shape (3,) or None
            ``f_hat`` in the body frame; ``None`` (or non-finite) runs the
            plain MPC without compensation.
        """
        t = self.sample_time_s
        result = self.mpc.step(self.state(pose), reference, self.nominal_wheel_speeds)
        nominal = self.mpc.dynamics.integrate_wheel_speeds(self.nominal_wheel_speeds, result.torque, t)
        compensated = estimate_body is not None and bool(np.all(np.isfinite(estimate_body)))
        feed_forward = compensate(np.zeros(4), estimate_body, self._jv) if compensated else np.zeros(4)
        limited = limit_wheel_command(nominal + feed_forward, self.last_command, self.limits, t)
        command = project_to_feasible_wheels(limited.wheel_speeds)
        if limited.limited:
            # Anti-windup: the nominal speeds become those that, compensated,
            # give the command actually sent, so w_nom cannot run away.
            nominal = command - feed_forward
        self.nominal_wheel_speeds = project_to_feasible_wheels(nominal)
        self.last_command = command
        return TrackerOutput(
            wheel_command=command,
            nominal_wheel_speeds=self.nominal_wheel_speeds.copy(),
            compensation=feed_forward,
            compensated=compensated,
            mpc=result,
            speed_scale=limited.speed_scale,
            acceleration_scale=limited.acceleration_scale,
        )
