"""Disturbance feed-forward and wheel-command limits (paper eq. 45, DESIGN.md §4).

The compensated command is ``w = w_nom - J_v f_hat``. The paper compensates
after the QP, so ``w`` can leave the limits the QP enforced; the limits here
scale all four wheels together, which keeps the direction of motion and the
coupling constraint ``w1 + w2 = w3 + w4`` (clipping each wheel keeps neither).
"""

from __future__ import annotations

import math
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
        20.0, "largest |wheel speed change| per second of elapsed time, the change scaled as a vector (ours: "
        "1 m/s^2 at the rim); stops ramp down at this rate", "rad/s^2", lower=0.0, upper=1e6, lower_open=True)
    stop_mode: str = param("ramp", "how the wheels stop when the controller cannot vouch for its command: ramp "
                           "(down at the acceleration limit) or immediate (zero at once)",
                           choices=("ramp", "immediate"))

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


def _scale_into(vector: np.ndarray, bound: float) -> tuple[np.ndarray, float]:
    """``vector`` scaled as a whole so that ``max |entry| <= bound``; returns it and the factor."""
    peak = float(np.max(np.abs(vector)))
    scale = 1.0 if peak <= bound else bound / peak
    return vector * scale, scale


def _peak4(a: float, b: float, c: float, d: float) -> float:
    """``max |v|`` of four floats, NaN if any is NaN, as ``np.max(np.abs(.))`` (``max`` may skip a NaN)."""
    total = a + b + c + d
    if total != total and (a != a or b != b or c != c or d != d):  # a NaN sum: a NaN, or only inf - inf
        return math.nan
    return max(abs(a), abs(b), abs(c), abs(d))


def limit_wheel_values(
    wheel_speeds: list[float], previous: list[float], limits: WheelLimits, elapsed_s: float
) -> tuple[list[float], float, float]:
    """:func:`limit_wheel_command` on 4 floats: ``(command, speed_scale, acceleration_scale)``.

    The same operations in the same order as the array version of
    :func:`_scale_into`, written out per wheel on Python floats (the
    tracker's per-step path: a numpy call on four numbers costs more than
    the arithmetic).
    """
    bound = limits.max_wheel_speed_rad_s
    w0, w1, w2, w3 = wheel_speeds
    peak = _peak4(w0, w1, w2, w3)
    speed_scale = 1.0 if peak <= bound else bound / peak
    p0, p1, p2, p3 = previous
    d0, d1, d2, d3 = w0 * speed_scale - p0, w1 * speed_scale - p1, w2 * speed_scale - p2, w3 * speed_scale - p3
    max_change = limits.max_wheel_acceleration_rad_s2 * max(0.0, float(elapsed_s))
    change_peak = _peak4(d0, d1, d2, d3)
    accel_scale = 1.0 if change_peak <= max_change else max_change / change_peak
    c0, c1, c2, c3 = p0 + accel_scale * d0, p1 + accel_scale * d1, p2 + accel_scale * d2, p3 + accel_scale * d3
    peak = _peak4(c0, c1, c2, c3)
    final_scale = 1.0 if peak <= bound else bound / peak
    command = [c0 * final_scale, c1 * final_scale, c2 * final_scale, c3 * final_scale]
    return command, speed_scale * final_scale, accel_scale


def limit_wheel_command(
    wheel_speeds: np.ndarray, previous: np.ndarray, limits: WheelLimits, elapsed_s: float
) -> LimitedCommand:
    """Scale a command into the speed limit, then its change into the acceleration limit.

    Both steps scale vectors (never single wheels), so the direction of
    motion and the coupling constraint survive. The acceleration limit is
    per second of elapsed time: the change may be at most
    ``max_wheel_acceleration_rad_s2 * elapsed_s``, whatever the rate at which
    commands are made. A speed limit lowered since ``previous`` applies at
    once (the result is scaled into it again): the speed limit wins.

    Parameters
    ----------
    wheel_speeds, previous : numpy.ndarray, shape (4,)
        Wanted command and last sent command [rad/s].
    limits : WheelLimits
    elapsed_s : float
        Time since ``previous`` was sent [s] (the sample time in simulation).
    """
    command, speed_scale, accel_scale = limit_wheel_values(
        np.asarray(wheel_speeds, dtype=float).tolist(), np.asarray(previous, dtype=float).tolist(), limits, elapsed_s)
    return LimitedCommand(np.array(command), speed_scale, accel_scale)


def brake_toward_zero(previous: np.ndarray, limits: WheelLimits, elapsed_s: float) -> np.ndarray:
    """The next command of a stop (4,) [rad/s]: toward zero at the acceleration limit, or zero at once.

    ``limits.stop_mode`` ``ramp`` scales the whole vector down by at most
    ``max_wheel_acceleration_rad_s2 * elapsed_s`` (so the wheels keep their
    proportions and the base its direction while it slows); ``immediate``
    returns zeros. Either way the result is within the speed limit.
    """
    previous = np.asarray(previous, dtype=float)
    if limits.stop_mode == "immediate":
        return np.zeros(4)
    peak = float(np.max(np.abs(previous)))
    step = limits.max_wheel_acceleration_rad_s2 * max(0.0, float(elapsed_s))
    if peak <= step or peak == 0.0:
        return np.zeros(4)
    braked, _ = _scale_into(previous * ((peak - step) / peak), limits.max_wheel_speed_rad_s)
    return braked
