"""What the controller measures of the simulated base: odometry and joint states.

Every odometry sample is taken at a measurement instant (the odometry
rate), carries that instant as its stamp, and is delivered after a
transport delay (fixed + uniform jitter, seeded); samples are delivered in
order, as over a reliable transport. A sample holds:

* the pose: ``measured_pose`` -- the true pose plus white noise (external
  localisation: motion capture, a laser localiser); or ``wheel_odometry`` --
  dead reckoning from the quantised encoder angles with the *nominal*
  geometry, as a base driver computes it (blind to slip, to the lumped
  disturbance and to a kidnapping; it drifts by their integral);
* the body twist: the true one plus white noise (``measured_pose``), or the
  encoders' over the last sample interval (``wheel_odometry``);
* the joint states: encoder positions (whole ticks, rounded down; exact
  with ``encoder_ticks_per_rev = 0``) and the drives' actual speeds.

The first sample (t = 0) counts as delivered at once: a base starts its
controller once it has a pose.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from mwmr_control.encoders import quantise_angles
from mwmr_control.frames import NS_PER_S
from mwmr_control.model import MecanumParams, wheel_to_body_jacobian
from mwmr_sim.plant import PlantConfig, PlantMeasurement

_BLOCK = 512  # random draws are made this many samples at a time (a numpy call per sample is slow)


class SensorSample:
    """One odometry + joint-state sample as the controller receives it.

    Attributes
    ----------
    stamp_ns : int
        Measurement time [ns] (the messages' stamp).
    delivery_ns : int
        When it reaches the controller [ns].
    pose : numpy.ndarray, shape (3,)
        Published ``(x, y, phi)`` [m, m, rad].
    twist_body : numpy.ndarray, shape (3,)
        Published body twist [m/s, m/s, rad/s] (computed on first access:
        the batch runner's controllers never read it).
    wheel_positions : numpy.ndarray, shape (4,)
        Encoder positions [rad] (joint_states position).
    wheel_velocities : numpy.ndarray, shape (4,)
        Drive speeds [rad/s] (joint_states velocity).
    true_pose : numpy.ndarray, shape (3,)
        The plant's pose at ``stamp_ns`` (for figures; never given to a controller).
    """

    __slots__ = ("stamp_ns", "delivery_ns", "pose", "wheel_positions", "wheel_velocities", "true_pose", "_twist",
                 "_truth", "_twist_noise")

    def __init__(self, stamp_ns: int, delivery_ns: int, pose: np.ndarray, wheel_positions: np.ndarray,
                 truth: PlantMeasurement, twist: np.ndarray | None = None,
                 twist_noise: np.ndarray | None = None) -> None:
        self.stamp_ns = stamp_ns
        self.delivery_ns = delivery_ns
        self.pose = pose
        self.wheel_positions = wheel_positions
        self.wheel_velocities = truth.wheel_speeds
        self.true_pose = truth.pose
        self._truth = truth
        self._twist = twist
        self._twist_noise = twist_noise

    @property
    def twist_body(self) -> np.ndarray:
        if self._twist is None:
            self._twist = self._truth.twist_body
        if self._twist_noise is not None:
            self._twist = self._twist + self._twist_noise
            self._twist_noise = None
        return self._twist

    @property
    def time_s(self) -> float:
        """Measurement time [s]."""
        return self.stamp_ns / NS_PER_S


def integrate_body_displacement(pose: np.ndarray, displacement_body: np.ndarray) -> np.ndarray:
    """Pose after a body displacement ``(dx, dy, dphi)`` taken at a constant twist (exact arc).

    Parameters
    ----------
    pose : numpy.ndarray, shape (3,)
        ``(x, y, phi)`` at the start [m, m, rad].
    displacement_body : numpy.ndarray, shape (3,)
        ``J_r`` times the wheel angle increments: body-frame distance [m, m]
        and heading change [rad] over the interval.
    """
    dx, dy, dphi = (float(v) for v in displacement_body)
    half = 0.5 * dphi
    factor = math.sin(half) / half if abs(half) > 1e-12 else 1.0 - half * half / 6.0
    mid = float(pose[2]) + half
    c, s = factor * math.cos(mid), factor * math.sin(mid)
    return np.array([pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, pose[2] + dphi])


class OdometrySensor:
    """Turns the plant's true state into delivered samples (see the module docstring).

    Parameters
    ----------
    nominal : MecanumParams
        The controller's geometry (dead reckoning uses it, as a base driver does).
    config : PlantConfig
    streams : dict of numpy.random.Generator
        ``pose_noise``, ``twist_noise`` and ``jitter`` streams.
    initial_pose : numpy.ndarray, shape (3,)
        Where dead reckoning starts (the odom frame is aligned with the true start).
    """

    def __init__(self, nominal: MecanumParams, config: PlantConfig, streams: dict[str, np.random.Generator],
                 initial_pose: np.ndarray) -> None:
        self.config = config
        self._jr_nominal = wheel_to_body_jacobian(nominal)
        self._streams = streams
        self._pose_sigma = np.array([config.odom_position_noise_std_m, config.odom_position_noise_std_m,
                                     config.odom_yaw_noise_std_rad])
        self._twist_sigma = np.array([config.odom_linear_velocity_noise_std_m_s,
                                      config.odom_linear_velocity_noise_std_m_s,
                                      config.odom_angular_velocity_noise_std_rad_s])
        self._noisy_pose = bool(self._pose_sigma.any())
        self._noisy_twist = bool(self._twist_sigma.any())
        self._delay_ns = int(round(config.odom_delay_s * NS_PER_S))
        self._jitter_ns = int(round(config.odom_delay_jitter_s * NS_PER_S))
        self.wheel_odometry = config.odometry_source == "wheel_odometry"
        self._dead_reckoning = np.asarray(initial_pose, dtype=float).copy()
        self._last_positions: np.ndarray | None = None
        self._last_stamp: int | None = None
        self._last_delivery = 0
        self._queue: deque[SensorSample] = deque()
        self._blocks: dict[str, np.ndarray] = {}
        self._block_index: dict[str, int] = {}

    def take(self, stamp_ns: int, truth: PlantMeasurement) -> SensorSample:
        """Sample the plant's true state measured at ``stamp_ns`` and queue it for delivery."""
        ticks = self.config.encoder_ticks_per_rev
        positions = truth.wheel_angles if ticks == 0 else quantise_angles(truth.wheel_angles, ticks)
        twist = None  # measured_pose: the true twist, computed when someone reads it
        if self.wheel_odometry:
            pose, twist = self._dead_reckon(stamp_ns, positions)
        else:
            pose = truth.pose
            if self._noisy_pose:
                pose = pose + self._draw("pose_noise")
        noise = self._draw("twist_noise") if self._noisy_twist else None  # drawn now: the stream's order
        if self._last_stamp is None:
            delivery = stamp_ns  # the first sample: the controller starts with a pose
        else:
            delay = self._delay_ns
            if self._jitter_ns > 0:
                delay += int(round(float(self._draw("jitter")[0]) * self._jitter_ns))
            delivery = max(stamp_ns + delay, self._last_delivery)  # in order, as a reliable transport delivers
        self._last_delivery = delivery
        self._last_stamp = stamp_ns
        self._last_positions = positions
        # The truth's arrays are fresh per measurement: shared, never modified.
        sample = SensorSample(stamp_ns, delivery, pose, positions, truth, twist, noise)
        self._queue.append(sample)
        return sample

    def _draw(self, stream: str) -> np.ndarray:
        """The next row of a stream: scaled noise (3,) or uniforms in [0, 1) (jitter), drawn in blocks."""
        block = self._blocks.get(stream)
        if block is None or self._block_index[stream] >= len(block):
            rng = self._streams[stream]
            if stream == "jitter":
                block = rng.uniform(0.0, 1.0, (_BLOCK, 3))
            else:
                sigma = self._pose_sigma if stream == "pose_noise" else self._twist_sigma
                block = rng.normal(0.0, 1.0, (_BLOCK, 3)) * sigma
            self._blocks[stream] = block
            self._block_index[stream] = 0
        row = block[self._block_index[stream]]
        self._block_index[stream] += 1
        return row

    def _dead_reckon(self, stamp_ns: int, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A base driver's odometry: encoder increments through the nominal J_r, integrated on arcs."""
        if self._last_positions is None:
            return self._dead_reckoning.copy(), np.zeros(3)
        displacement = self._jr_nominal @ (positions - self._last_positions)
        self._dead_reckoning = integrate_body_displacement(self._dead_reckoning, displacement)
        interval = (stamp_ns - self._last_stamp) / NS_PER_S
        return self._dead_reckoning.copy(), displacement / interval

    def deliver(self, now_ns: int) -> list[SensorSample]:
        """Every queued sample whose delivery time is ``<= now_ns``, oldest first."""
        out = []
        while self._queue and self._queue[0].delivery_ns <= now_ns:
            out.append(self._queue.popleft())
        return out

    def drain(self) -> list[SensorSample]:
        """Every queued sample, delivered or not (real-time mode schedules them by wall clock)."""
        out = list(self._queue)
        self._queue.clear()
        return out
