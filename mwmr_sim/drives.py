"""Wheel drives of the simulated base: the motor drivers' velocity loops, in closed form.

A real base's drivers close each wheel's velocity loop; what the controller
sees of them is how the wheel speed follows a held command. Per wheel:

1. deadband: ``|command| < deadband`` gives 0 (static friction the loop cannot break);
2. saturation: the target is clipped to ``+-max_speed``;
3. the loop: ``w_dot = clip((target - w) / tau, -a_max, a_max)``, a first-order
   lag of time constant ``tau`` whose acceleration is limited to ``a_max``.
   ``tau = 0`` is a pure rate limiter (``w_dot = a_max sgn(target - w)``
   until the target is reached); ``a_max = 0`` means unlimited; both 0 is an
   ideal drive (``w = target`` at once).

With the target held, this ODE has a closed-form solution, so the speeds
and the wheel angles (their integral, what the encoders count) are exact.
The solution has at most one kink per wheel (end of the rate-limited ramp),
which the plant uses as a break point of its RK4 integration of the pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence


@dataclass(frozen=True)
class DriveModel:
    """Parameters of the four (identical) wheel drives.

    Attributes
    ----------
    time_constant_s : float
        ``tau`` of the velocity loop [s]; 0 = no lag.
    acceleration_limit_rad_s2 : float
        ``a_max`` [rad/s^2]; 0 = unlimited.
    deadband_rad_s : float
        Commands with a smaller magnitude give a stopped wheel [rad/s].
    max_speed_rad_s : float
        Speed saturation [rad/s]; 0 = none.
    """

    time_constant_s: float = 0.0
    acceleration_limit_rad_s2: float = 0.0
    deadband_rad_s: float = 0.0
    max_speed_rad_s: float = 0.0

    @property
    def ideal(self) -> bool:
        """True when the wheels take the target at once (no lag, no acceleration limit)."""
        return self.time_constant_s <= 0.0 and self.acceleration_limit_rad_s2 <= 0.0

    def target(self, command: Sequence[float]) -> tuple[float, ...]:
        """The speeds the loops steer to: deadband, then saturation [rad/s]."""
        out = []
        for c in command:
            c = float(c)
            if abs(c) < self.deadband_rad_s:
                c = 0.0
            if self.max_speed_rad_s > 0.0:
                c = min(max(c, -self.max_speed_rad_s), self.max_speed_rad_s)
            out.append(c)
        return tuple(out)


class HeldResponse:
    """Speeds and angle increments of the four wheels while a target is held from ``t = 0``.

    Parameters
    ----------
    model : DriveModel
    initial_speeds : sequence of 4 float
        ``w(0)`` [rad/s].
    target : sequence of 4 float
        Held target speeds [rad/s] (after :meth:`DriveModel.target`).
    """

    def __init__(self, model: DriveModel, initial_speeds: Sequence[float], target: Sequence[float]) -> None:
        self.tau = tau = float(model.time_constant_s)
        self.accel = accel = float(model.acceleration_limit_rad_s2)
        # Per wheel: w0, target c, end of the rate-limited ramp t1 [s], its direction, the error left after
        # it, and the angle turned during the ramp.
        wheels = []
        for w0, c in zip(initial_speeds, target):
            w0, c = float(w0), float(c)
            e0 = c - w0
            sign = 1.0 if e0 > 0.0 else -1.0 if e0 < 0.0 else 0.0
            if accel > 0.0:
                # Rate limited while |e| / tau > a_max, i.e. |e| > a_max tau (tau = 0: until the target).
                t1 = max(0.0, (abs(e0) - accel * tau) / accel)
                e1 = e0 - sign * accel * t1
            else:
                t1, e1 = 0.0, e0
            wheels.append((w0, c, t1, sign, e1, w0 * t1 + 0.5 * sign * accel * t1 * t1))
        self._wheels = tuple(wheels)

    @property
    def kinks(self) -> list[float]:
        """Times [s] > 0 where a wheel's ramp ends (the speed is not smooth there)."""
        return sorted({w[2] for w in self._wheels if w[2] > 0.0})

    def speeds(self, t: float) -> tuple[float, float, float, float]:
        """``w(t)`` (4 floats) [rad/s] for ``t >= 0`` [s]."""
        tau, accel = self.tau, self.accel
        out = []
        decay_t, decay = None, 0.0  # wheels past their ramp at the same time share one exp
        for w0, c, t1, sign, e1, _ in self._wheels:
            if t < t1:
                out.append(w0 + sign * accel * t)
            elif tau > 0.0:
                if t1 != decay_t:
                    decay_t, decay = t1, math.exp(-(t - t1) / tau)
                out.append(c - e1 * decay)
            else:
                out.append(c)
        return out[0], out[1], out[2], out[3]

    def angle_increments(self, t: float) -> tuple[float, float, float, float]:
        """``integral_0^t w`` (4 floats) [rad]: what each wheel turned since ``t = 0``."""
        tau, accel = self.tau, self.accel
        out = []
        decay_t, decay = None, 0.0
        for w0, c, t1, sign, e1, ramp in self._wheels:
            if t < t1:
                out.append(w0 * t + 0.5 * sign * accel * t * t)
                continue
            rest = t - t1
            if tau > 0.0:
                if t1 != decay_t:
                    decay_t, decay = t1, math.exp(-rest / tau)
                out.append(ramp + c * rest - e1 * tau * (1.0 - decay))
            else:
                out.append(ramp + c * rest)
        return out[0], out[1], out[2], out[3]
