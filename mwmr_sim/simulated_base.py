"""The simulated base as a controller meets it: the plant plus its sensors, one control period at a time.

Timeline (integer nanoseconds for every stamp): control instants
``t_k = k T``; odometry samples every ``T / n`` (``n`` samples per period,
``odom_rate_hz = n / T``), each delivered after its delay
(:mod:`mwmr_sim.sensors`). At ``t_k`` the controller has the *newest
delivered* sample, stamped with its measurement time, and the joint-state
samples delivered since ``t_{k-1}``. Then it sends a command, which the
plant holds over ``[t_k, t_{k+1}]``.

Both the batch runner and ``plant_node`` (lockstep) run this object, so
they hand the controller the same samples. With the defaults (no delay, one
sample per period) the sample at ``t_k`` is the true pose at ``t_k``: the
paper's loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mwmr_control.frames import NS_PER_S
from mwmr_control.model import MecanumParams
from mwmr_control.validation import ConfigError
from mwmr_sim.plant import MecanumPlant, PlantConfig, PlantMeasurement
from mwmr_sim.sensors import OdometrySensor, SensorSample


def samples_per_period(config: PlantConfig, sample_time_s: float) -> int:
    """Odometry samples per control period (1 for ``odom_rate_hz = 0``).

    Raises
    ------
    ConfigError
        When the rate is not a whole multiple of ``1 / sample_time_s``.
    """
    if config.odom_rate_hz == 0.0:
        return 1
    ratio = config.odom_rate_hz * sample_time_s
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-9:
        raise ConfigError(f"plant.odom_rate_hz = {config.odom_rate_hz!r} is invalid: allowed 0 or a whole multiple "
                          f"of 1 / sample_time_s = {1.0 / sample_time_s:g} Hz")
    return n


@dataclass
class Observation:
    """What the controller has at one control instant.

    Attributes
    ----------
    odometry : SensorSample
        The newest delivered sample (stamp = its measurement time).
    fresh : bool
        True when it was delivered since the previous control instant
        (False: the controller sees the same sample again).
    joint_samples : list of SensorSample
        Every sample delivered since the previous control instant, oldest
        first (what ``joint_states`` brought in the period).
    """

    odometry: SensorSample
    fresh: bool
    joint_samples: list[SensorSample] = field(default_factory=list)


class SimulatedBase:
    """Plant + sensors, stepped per control period (see the module docstring).

    Parameters
    ----------
    robot : MecanumParams
        Nominal parameters (the plant's true ones follow from the config's scales).
    config : PlantConfig
    disturbance : callable
        ``f(t)`` (3,) in ``base_link``.
    initial_pose : numpy.ndarray, shape (3,)
    sample_time_s : float
        Control period ``T`` [s].
    """

    def __init__(self, robot: MecanumParams, config: PlantConfig, disturbance, initial_pose: np.ndarray,
                 sample_time_s: float) -> None:
        self.config = config
        self.sample_time_s = float(sample_time_s)
        self.step_ns = int(round(self.sample_time_s * NS_PER_S))
        self.samples_per_period = samples_per_period(config, self.sample_time_s)
        streams = config.random_streams()
        self.plant = MecanumPlant(robot, config, disturbance, initial_pose, slip_rng=streams["slip"])
        self.sensor = OdometrySensor(robot, config, streams, initial_pose)
        self.k = 0
        self._sample_index = 0
        self._latest: SensorSample | None = None
        self._take_sample()

    @classmethod
    def from_scenario(cls, scenario) -> "SimulatedBase":
        """The base a :class:`~mwmr_sim.scenario.Scenario` describes."""
        return cls(scenario.robot, scenario.plant, scenario.disturbance, scenario.initial_pose,
                   scenario.sample_time_s)

    @property
    def time_ns(self) -> int:
        """The current control instant ``t_k`` [ns]."""
        return self.k * self.step_ns

    def _take_sample(self, truth: PlantMeasurement | None = None) -> SensorSample:
        stamp = int(round(self._sample_index * self.step_ns / self.samples_per_period))
        self._sample_index += 1
        self._truth = truth if truth is not None else self.plant.measure()  # the plant's state now
        return self.sensor.take(stamp, self._truth)

    def observe(self) -> Observation:
        """What the controller has at ``t_k``: the newest delivered sample and this period's deliveries."""
        delivered = self.sensor.deliver(self.time_ns)
        if delivered:
            self._latest = delivered[-1]
        if self._latest is None:  # cannot happen: the first sample is delivered at once
            raise RuntimeError("no odometry sample delivered yet")
        return Observation(self._latest, bool(delivered), delivered)

    def truth(self) -> PlantMeasurement:
        """The plant's true state at ``t_k`` (ground truth; never a controller input)."""
        return self._truth  # the last sample of a period is taken at its end, t_k

    def step(self, wheel_command: np.ndarray) -> None:
        """Hold ``wheel_command`` (4,) [rad/s] over ``[t_k, t_{k+1}]``, sampling the sensors on the way."""
        self.plant.set_command(wheel_command)
        n = self.samples_per_period
        offsets = [self.sample_time_s * i / n for i in range(1, n)] + [self.sample_time_s]
        truths = self.plant.advance(self.sample_time_s, self.sample_time_s / self.config.rk4_substeps, offsets)
        for truth in truths:
            self._take_sample(truth)
        self.k += 1

    def step_sample(self, wheel_command: np.ndarray) -> SensorSample:
        """Real-time stepping: hold the command for one odometry period and return the new sample.

        ``k`` counts control periods, so it advances every ``samples_per_period`` calls.
        """
        self.plant.set_command(wheel_command)
        period = self.sample_time_s / self.samples_per_period
        (truth,) = self.plant.advance(period, self.sample_time_s / self.config.rk4_substeps, [period])
        sample = self._take_sample(truth)
        if (self._sample_index - 1) % self.samples_per_period == 0:
            self.k += 1
        return sample
