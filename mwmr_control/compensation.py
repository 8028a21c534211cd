"""Disturbance feed-forward and wheel-command limits (paper eq. 45, DESIGN.md §4).

The compensated command is ``w = w_nom - J_v f_hat``. The paper compensates
after the QP, so ``w`` can leave the limits the QP enforced; the limits here
scale all four wheels together, which keeps the direction of motion and the
coupling constraint ``w1 + w2 = w3 + w4`` (clipping each wheel keeps neither).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mwmr_control.schema import param, validate_fields


@dataclass(frozen=True)
class WheelLimits:
    """Limits on the final wheel command (ours: the paper bounds only the torques).

    The speed limit scales all four wheels together; the acceleration limit
    scales the change of the whole vector.
    """

    max_wheel_speed_rad_s: float = param(
        20.0, "largest commanded |wheel speed|, all wheels scaled together (ours: 1 m/s at r = 0.05 m, five times "
        "the paper's reference speeds)", "rad/s", lower=0.0, upper=1e4, lower_open=True)
    max_wheel_acceleration_rad_s2: float = param(
        20.0, "largest |wheel speed change| per second, the change scaled as a vector (ours: 1 m/s^2 at the rim)",
        "rad/s^2", lower=0.0, upper=1e6, lower_open=True)

    def __post_init__(self) -> None:
        validate_fields(self)


def compensate(nominal_wheel_speeds: np.ndarray, estimate_body: np.ndarray, jv: np.ndarray) -> np.ndarray:
    """``w = w_nom - J_v f_hat`` (eq. 45), shape (4,) [rad/s].

    Parameters
    ----------
    nominal_wheel_speeds : numpy.ndarray, shape (4,)
    estimate_body : numpy.ndarray, shape (3,)
        ``f_hat`` in the body frame [m/s, m/s, rad/s].
    jv : numpy.ndarray, shape (4, 3)
        ``J_v`` of eq. (46).
    """
    return np.asarray(nominal_wheel_speeds, float) - jv @ np.asarray(estimate_body, float)


@dataclass
class LimitedCommand:
    """A wheel command after limiting.

    Attributes
    ----------
    wheel_speeds : numpy.ndarray, shape (4,)
        The command to send [rad/s].
    speed_scale : float
        Factor in (0, 1] applied to the whole vector for the speed limit.
    acceleration_scale : float
        Factor in [0, 1] applied to the change for the acceleration limit.
    """

    wheel_speeds: np.ndarray
    speed_scale: float
    acceleration_scale: float

    @property
    def limited(self) -> bool:
        """True when either limit changed the command."""
        return self.speed_scale < 1.0 or self.acceleration_scale < 1.0


def limit_wheel_command(
    wheel_speeds: np.ndarray, previous: np.ndarray, limits: WheelLimits, sample_time_s: float
) -> LimitedCommand:
    """Scale a command into the speed limit, then its change into the acceleration limit.

    Both steps scale vectors (never single wheels). The result is a convex
    combination of ``previous`` (assumed within the speed limit) and the
    speed-limited target, so it obeys both limits and, when both inputs
    satisfy the coupling constraint, so does it.

    Parameters
    ----------
    wheel_speeds, previous : numpy.ndarray, shape (4,)
        Wanted command and last sent command [rad/s].
    limits : WheelLimits
    sample_time_s : float
        ``T`` [s].
    """
    w = np.asarray(wheel_speeds, dtype=float)
    peak = float(np.max(np.abs(w)))
    speed_scale = 1.0 if peak <= limits.max_wheel_speed_rad_s else limits.max_wheel_speed_rad_s / peak
    target = w * speed_scale
    change = target - previous
    max_change = limits.max_wheel_acceleration_rad_s2 * sample_time_s
    change_peak = float(np.max(np.abs(change)))
    accel_scale = 1.0 if change_peak <= max_change else max_change / change_peak
    return LimitedCommand(previous + accel_scale * change, speed_scale, accel_scale)
