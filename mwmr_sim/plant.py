"""Simulated Mecanum base (paper eq. 47) with optional realism beyond the paper.

``z_dot = D(phi) (J_r_true w_applied + f(t))``: the kinematics with the
lumped body-frame disturbance, integrated with fixed-step RK4 sub-steps while
the wheel command is held over the sample (zero-order hold).

Off by default, each: model mismatch (true wheel radius and half-lengths
differ from the controller's), odometry noise (seeded), and a first-order
lag between the command and the wheel speeds.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

import numpy as np

from mwmr_control.model import MecanumParams, wheel_to_body_jacobian
from mwmr_control.schema import param, validate_fields


@dataclass(frozen=True)
class PlantConfig:
    """Simulation options beyond the paper (all off by default, so the plant is exactly eq. 47)."""

    rk4_substeps: int = param(2, "RK4 sub-steps per sample (2 changes the case-1 trajectory by 1e-11 m against 20)",
                              "steps", lower=1, upper=1000, read_only=True)
    wheel_radius_scale: float = param(1.0, "true / nominal wheel radius (kinematic mismatch)", lower=0.5, upper=2.0,
                                      read_only=True)
    half_length_scale: float = param(1.0, "true / nominal half wheelbase L", lower=0.5, upper=2.0, read_only=True)
    half_width_scale: float = param(1.0, "true / nominal half track l", lower=0.5, upper=2.0, read_only=True)
    odom_position_noise_std_m: float = param(0.0, "std. dev. of white noise on the published x and y", "m",
                                             lower=0.0, upper=1.0, read_only=True)
    odom_yaw_noise_std_rad: float = param(0.0, "std. dev. of white noise on the published yaw", "rad", lower=0.0,
                                          upper=1.0, read_only=True)
    wheel_lag_time_constant_s: float = param(0.0, "first-order lag of the wheel speeds behind the command; 0 = none",
                                             "s", lower=0.0, upper=10.0, read_only=True)
    seed: int = param(0, "seed of the plant's random generator (noise)", lower=0, upper=2**32 - 1, read_only=True)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass
class PlantMeasurement:
    """What the plant publishes at one instant.

    Attributes
    ----------
    time_s : float
    pose : numpy.ndarray, shape (3,)
        Measured ``(x, y, phi)`` (with noise if enabled) [m, m, rad].
    twist_body : numpy.ndarray, shape (3,)
        True body twist ``J_r w + f`` [m/s, m/s, rad/s].
    wheel_speeds : numpy.ndarray, shape (4,)
        Actual wheel speeds [rad/s].
    disturbance_body : numpy.ndarray, shape (3,)
        True ``f(t)``.
    """

    time_s: float
    pose: np.ndarray
    twist_body: np.ndarray
    wheel_speeds: np.ndarray
    disturbance_body: np.ndarray


class MecanumPlant:
    """Simulated base.

    Parameters
    ----------
    nominal : MecanumParams
        The controller's parameters; the plant's true ones are these scaled
        by the :class:`PlantConfig` factors.
    config : PlantConfig
    disturbance : callable
        ``f(t)`` (3,) in the body frame.
    initial_pose : numpy.ndarray, shape (3,)
    """

    def __init__(
        self,
        nominal: MecanumParams,
        config: PlantConfig,
        disturbance: Callable[[float], np.ndarray],
        initial_pose: np.ndarray,
    ) -> None:
        self.config = config
        self.true_params = nominal.with_changes(
            wheel_radius_m=nominal.wheel_radius_m * config.wheel_radius_scale,
            half_length_m=nominal.half_length_m * config.half_length_scale,
            half_width_m=nominal.half_width_m * config.half_width_scale,
        )
        self._jr = wheel_to_body_jacobian(self.true_params)
        self._jr_rows = tuple(tuple(row) for row in self._jr.tolist())
        self._command_floats = (0.0, 0.0, 0.0, 0.0)
        self.disturbance = disturbance
        self._rng = np.random.default_rng(config.seed)
        self.time_s = 0.0
        self.pose = np.asarray(initial_pose, dtype=float).copy()
        self.wheel_speeds = np.zeros(4)
        self._command = np.zeros(4)

    def _disturbance(self, t: float) -> tuple[float, float, float]:
        components = getattr(self.disturbance, "components", None)
        if components is not None:
            return components(t)
        fx, fy, fw = np.asarray(self.disturbance(t), dtype=float)
        return float(fx), float(fy), float(fw)

    def _derivative(
        self, t: float, pose: tuple[float, float, float], wheels: tuple[float, ...]
    ) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        """Pose and wheel-speed rates, in plain floats (this is the hot loop)."""
        jr = self._jr_rows
        fx, fy, fw = self._disturbance(t)
        vx = jr[0][0] * wheels[0] + jr[0][1] * wheels[1] + jr[0][2] * wheels[2] + jr[0][3] * wheels[3] + fx
        vy = jr[1][0] * wheels[0] + jr[1][1] * wheels[1] + jr[1][2] * wheels[2] + jr[1][3] * wheels[3] + fy
        om = jr[2][0] * wheels[0] + jr[2][1] * wheels[1] + jr[2][2] * wheels[2] + jr[2][3] * wheels[3] + fw
        c, s = math.cos(pose[2]), math.sin(pose[2])
        tau = self.config.wheel_lag_time_constant_s
        if tau > 0.0:
            cmd = self._command_floats
            wheel_rate = tuple((cmd[i] - wheels[i]) / tau for i in range(4))
        else:
            wheel_rate = (0.0, 0.0, 0.0, 0.0)
        return (c * vx - s * vy, s * vx + c * vy, om), wheel_rate

    def measure(self) -> PlantMeasurement:
        """Sample the outputs at the current time."""
        c = self.config
        pose = self.pose.copy()
        if c.odom_position_noise_std_m > 0.0 or c.odom_yaw_noise_std_rad > 0.0:
            pose += self._rng.normal(0.0, 1.0, 3) * np.array(
                [c.odom_position_noise_std_m, c.odom_position_noise_std_m, c.odom_yaw_noise_std_rad]
            )
        wheels = self.wheel_speeds if c.wheel_lag_time_constant_s > 0.0 else self._command
        disturbance = np.asarray(self.disturbance(self.time_s), dtype=float)
        return PlantMeasurement(self.time_s, pose, self._jr @ wheels + disturbance, wheels.copy(), disturbance)

    def step(self, wheel_command: np.ndarray, sample_time_s: float) -> None:
        """Hold ``wheel_command`` (4,) [rad/s] for ``sample_time_s`` and integrate (RK4)."""
        self._command = np.asarray(wheel_command, dtype=float).copy()
        self._command_floats = tuple(self._command.tolist())
        if self.config.wheel_lag_time_constant_s <= 0.0:
            self.wheel_speeds = self._command.copy()
        n = self.config.rk4_substeps
        h = sample_time_s / n
        t = self.time_s
        pose = tuple(self.pose.tolist())
        wheels = tuple(self.wheel_speeds.tolist())

        def axpy(a: float, x: tuple, y: tuple) -> tuple:
            return tuple(yi + a * xi for xi, yi in zip(x, y))

        for _ in range(n):
            k1p, k1w = self._derivative(t, pose, wheels)
            k2p, k2w = self._derivative(t + 0.5 * h, axpy(0.5 * h, k1p, pose), axpy(0.5 * h, k1w, wheels))
            k3p, k3w = self._derivative(t + 0.5 * h, axpy(0.5 * h, k2p, pose), axpy(0.5 * h, k2w, wheels))
            k4p, k4w = self._derivative(t + h, axpy(h, k3p, pose), axpy(h, k3w, wheels))
            pose = tuple(p + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d) for p, a, b, c, d in zip(pose, k1p, k2p, k3p, k4p))
            wheels = tuple(
                w + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d) for w, a, b, c, d in zip(wheels, k1w, k2w, k3w, k4w)
            )
            t += h
        self.pose = np.array(pose)
        self.wheel_speeds = np.array(wheels)
        self.time_s = self.time_s + sample_time_s
