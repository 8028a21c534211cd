"""Simulated Mecanum base (paper eq. 47) with optional realism beyond the paper.

``z_dot = D(phi) (J_r_true w(t) + f(t) + slip(t))``: the kinematics with the
lumped body-frame disturbance, integrated with fixed-step RK4 while the
wheel command is held over the sample (zero-order hold). The wheels follow
the command through the drives of :mod:`mwmr_sim.drives` (ideal by
default), in closed form, so the wheel speeds and angles are exact; the
pose integration breaks at every point where ``w(t)`` or the slip is not
smooth (end of a rate-limited ramp, a pulse edge), so RK4 keeps its order,
and odometry samples between RK4 nodes come from its continuous extension.

The plant is kinematic, as a base whose motor drivers close the velocity
loop: the robot's mass and inertia enter only the MPC's internal model, and
"a heavier robot" shows up as slower wheel loops and a lower acceleration
limit. Off by default, each: model mismatch (true wheel radius and
half-lengths differ from the controller's), drive lag, acceleration limit,
deadband and saturation, slip pulses, a pose jump. What the controller
*measures* of this plant (noise, rate, delay, encoders, dead reckoning) is
:mod:`mwmr_sim.sensors`; :mod:`mwmr_sim.simulated_base` puts both together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from mwmr_control.model import MecanumParams, wheel_to_body_jacobian
from mwmr_control.schema import param, validate_fields
from mwmr_sim.disturbance import SlipPulses
from mwmr_sim.drives import DriveModel, HeldResponse

#: Odometry sources a simulated base can publish (PlantConfig.odometry_source).
ODOMETRY_SOURCES = ("measured_pose", "wheel_odometry")

_TIME_TOLERANCE_S = 1e-9  # break points closer than this to a segment end are that end


@dataclass(frozen=True)
class PlantConfig:
    """Simulation options beyond the paper (all off by default, so the plant is exactly eq. 47).

    Random draws (pose and twist noise, delay jitter, slip pulses) come from
    separate streams seeded by ``seed``, so switching one option on does not
    change the draws of another. A Monte Carlo run ``n_e`` uses
    ``seed + n_e - 1`` (the scenario does that), so runs differ.
    """

    rk4_substeps: int = param(2, "RK4 sub-steps per control period, also broken at drive ramps' ends and slip "
                              "edges (2: 1e-11 m against 20 on case 1; 3e-6 m over 40 s of the realistic loop with "
                              "its 50 ms drive lag, 4: 2e-7 m)", "steps", lower=1, upper=1000, read_only=True)
    # --- kinematic mismatch
    wheel_radius_scale: float = param(1.0, "true / nominal wheel radius (kinematic mismatch)", lower=0.5, upper=2.0,
                                      read_only=True)
    half_length_scale: float = param(1.0, "true / nominal half wheelbase L", lower=0.5, upper=2.0, read_only=True)
    half_width_scale: float = param(1.0, "true / nominal half track l", lower=0.5, upper=2.0, read_only=True)
    # --- what odometry carries
    odometry_source: str = param("measured_pose", "what odom carries: measured_pose (external localisation: the "
                                 "true pose plus noise) or wheel_odometry (dead reckoning from the encoders with the "
                                 "nominal geometry, as a base driver computes it: blind to slip and disturbance)",
                                 choices=ODOMETRY_SOURCES, read_only=True)
    odom_position_noise_std_m: float = param(0.0, "std. dev. of white noise on the published x and y "
                                             "(measured_pose only)", "m", lower=0.0, upper=1.0, read_only=True)
    odom_yaw_noise_std_rad: float = param(0.0, "std. dev. of white noise on the published yaw (measured_pose only)",
                                          "rad", lower=0.0, upper=1.0, read_only=True)
    odom_linear_velocity_noise_std_m_s: float = param(0.0, "std. dev. of white noise on the published linear twist "
                                                      "(x and y)", "m/s", lower=0.0, upper=10.0, read_only=True)
    odom_angular_velocity_noise_std_rad_s: float = param(0.0, "std. dev. of white noise on the published yaw rate",
                                                         "rad/s", lower=0.0, upper=10.0, read_only=True)
    odom_rate_hz: float = param(0.0, "odometry and joint_states sample rate; 0 = one sample per control period "
                                "(1/T); else a whole multiple of 1/T", "Hz", lower=0.0, upper=1000.0, read_only=True)
    odom_delay_s: float = param(0.0, "transport delay from measurement to delivery, fixed part (odom and "
                                "joint_states)", "s", lower=0.0, upper=1.0, read_only=True)
    odom_delay_jitter_s: float = param(0.0, "extra delay per sample, uniform in [0, jitter], seeded; samples "
                                       "arrive in order (reliable transport)", "s", lower=0.0, upper=1.0,
                                       read_only=True)
    encoder_ticks_per_rev: int = param(0, "wheel encoder resolution (positions are whole ticks, rounded down); "
                                       "0 = ideal encoders", "ticks/rev", lower=0, upper=10_000_000, read_only=True)
    # --- wheel drives (velocity loops of the motor drivers)
    wheel_lag_time_constant_s: float = param(0.0, "first-order lag of the wheel speeds behind the command; 0 = none",
                                             "s", lower=0.0, upper=10.0, read_only=True)
    drive_acceleration_limit_rad_s2: float = param(0.0, "largest |wheel acceleration| the drives produce (a "
                                                   "heavier robot: lower); 0 = unlimited", "rad/s^2", lower=0.0,
                                                   upper=1e5, read_only=True)
    drive_deadband_rad_s: float = param(0.0, "commands with a smaller |speed| leave the wheel stopped; 0 = none",
                                        "rad/s", lower=0.0, upper=100.0, read_only=True)
    drive_max_speed_rad_s: float = param(0.0, "speed saturation of the drives; 0 = none", "rad/s", lower=0.0,
                                         upper=1e4, read_only=True)
    # --- slip and jumps
    slip_rate_hz: float = param(0.0, "mean rate of wheel-slip pulses (Poisson, seeded); 0 = none", "1/s", lower=0.0,
                                upper=100.0, read_only=True)
    slip_duration_s: float = param(0.2, "length of each slip pulse", "s", lower=0.0, upper=10.0, lower_open=True,
                                   read_only=True)
    slip_magnitude: tuple[float, ...] = param((0.05, 0.05, 0.1), "slip pulse amplitude per axis in base_link; each "
                                              "pulse pushes +- this (random sign per axis)", "m/s, m/s, rad/s",
                                              lower=0.0, upper=10.0, length=3, read_only=True)
    pose_jump: tuple[float, ...] = param((0.0, 0.0, 0.0), "displacement of the true pose at pose_jump_time_s (a "
                                         "kidnapped robot, a bump); zeros = none", "m, m, rad", lower=-100.0,
                                         upper=100.0, length=3, read_only=True)
    pose_jump_time_s: float = param(0.0, "when pose_jump happens", "s", lower=0.0, upper=1e6, read_only=True)
    seed: int = param(0, "seed of the plant's random streams (noise, jitter, slip); run n_e uses seed + n_e - 1",
                      lower=0, upper=2**32 - 1, read_only=True)

    def __post_init__(self) -> None:
        validate_fields(self)

    @property
    def drive(self) -> DriveModel:
        """The wheel drives these options describe."""
        return DriveModel(self.wheel_lag_time_constant_s, self.drive_acceleration_limit_rad_s2,
                          self.drive_deadband_rad_s, self.drive_max_speed_rad_s)

    def random_streams(self) -> dict[str, np.random.Generator]:
        """Independent generators per purpose, all from ``seed``."""
        names = ("pose_noise", "twist_noise", "jitter", "slip")
        children = np.random.SeedSequence(self.seed).spawn(len(names))
        return {name: np.random.default_rng(child) for name, child in zip(names, children)}


class PlantMeasurement:
    """The true state of the plant at one instant (what sensors are made from).

    The disturbance and the twist are computed on first access: most
    samples only ever need the pose and the wheels.

    Attributes
    ----------
    time_s : float
    pose : numpy.ndarray, shape (3,)
        True ``(x, y, phi)`` [m, m, rad].
    wheel_speeds : numpy.ndarray, shape (4,)
        Actual wheel speeds [rad/s].
    wheel_angles : numpy.ndarray, shape (4,)
        True wheel angles since the start [rad].
    disturbance_body : numpy.ndarray, shape (3,)
        True ``f(t)`` including slip pulses [m/s, m/s, rad/s].
    twist_body : numpy.ndarray, shape (3,)
        True body twist ``J_r w + f`` [m/s, m/s, rad/s].
    """

    __slots__ = ("time_s", "pose", "wheel_speeds", "wheel_angles", "_plant", "_disturbance", "_twist")

    def __init__(self, time_s: float, pose: np.ndarray, wheel_speeds: np.ndarray, wheel_angles: np.ndarray,
                 plant: "MecanumPlant", disturbance: np.ndarray | None = None) -> None:
        self.time_s = time_s
        self.pose = pose
        self.wheel_speeds = wheel_speeds
        self.wheel_angles = wheel_angles
        self._plant = plant
        self._disturbance = disturbance
        self._twist: np.ndarray | None = None

    @property
    def disturbance_body(self) -> np.ndarray:
        if self._disturbance is None:
            self._disturbance = self._plant.disturbance_at(self.time_s)  # f and the pulses are functions of t
        return self._disturbance

    @property
    def twist_body(self) -> np.ndarray:
        if self._twist is None:
            self._twist = self._plant._jr @ self.wheel_speeds + self.disturbance_body
        return self._twist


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
    slip_rng : numpy.random.Generator, optional
        Stream for the slip pulses (default: the config's own ``slip`` stream).
    """

    def __init__(
        self,
        nominal: MecanumParams,
        config: PlantConfig,
        disturbance: Callable[[float], np.ndarray],
        initial_pose: np.ndarray,
        slip_rng: np.random.Generator | None = None,
    ) -> None:
        self.config = config
        self.true_params = nominal.with_changes(
            wheel_radius_m=nominal.wheel_radius_m * config.wheel_radius_scale,
            half_length_m=nominal.half_length_m * config.half_length_scale,
            half_width_m=nominal.half_width_m * config.half_width_scale,
        )
        self._jr = wheel_to_body_jacobian(self.true_params)
        self._jr_rows = tuple(tuple(row) for row in self._jr.tolist())
        self.disturbance = disturbance
        self._components = getattr(disturbance, "components", None)  # the fast path of SinusoidalDisturbance
        self.drive = config.drive
        rng = slip_rng if slip_rng is not None else config.random_streams()["slip"]
        self.slip = SlipPulses(config.slip_rate_hz, config.slip_duration_s, config.slip_magnitude, rng)
        self._jump_pending = any(v != 0.0 for v in config.pose_jump)
        self.time_s = 0.0
        self.pose = np.asarray(initial_pose, dtype=float).copy()
        self.wheel_speeds = np.zeros(4)
        self.wheel_angles = np.zeros(4)
        self._command = np.zeros(4)
        self._target = (0.0, 0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ inputs
    def set_command(self, wheel_command: np.ndarray) -> None:
        """Hold ``wheel_command`` (4,) [rad/s] from now on (through the drives' deadband and saturation)."""
        self._command = np.asarray(wheel_command, dtype=float).copy()
        self._target = self.drive.target(self._command.tolist())

    def step(self, wheel_command: np.ndarray, sample_time_s: float) -> None:
        """Hold ``wheel_command`` (4,) [rad/s] for ``sample_time_s`` and integrate (RK4)."""
        self.set_command(wheel_command)
        self.advance(sample_time_s, sample_time_s / self.config.rk4_substeps)

    # ------------------------------------------------------------------ outputs
    def _disturbance(self, t: float) -> tuple[float, float, float]:
        if self._components is not None:
            return self._components(t)
        fx, fy, fw = np.asarray(self.disturbance(t), dtype=float)
        return float(fx), float(fy), float(fw)

    def disturbance_at(self, t: float) -> np.ndarray:
        """True body-frame disturbance ``f(t) + slip(t)`` (3,)."""
        f = np.asarray(self.disturbance(t), dtype=float)
        return f + np.asarray(self.slip.value(t)) if self.slip.active else f

    def measure(self) -> PlantMeasurement:
        """The true state at the current time (noise and delays are the sensors' business)."""
        return PlantMeasurement(self.time_s, self.pose.copy(), self.wheel_speeds.copy(), self.wheel_angles.copy(),
                                self, self.disturbance_at(self.time_s))

    # ------------------------------------------------------------- integration
    def advance(self, duration_s: float, max_substep_s: float,
                sample_offsets: Sequence[float] = ()) -> list[PlantMeasurement]:
        """Integrate over ``duration_s`` [s] with the held command, RK4 steps of at most ``max_substep_s``.

        The interval is first split at the drives' kinks, slip pulse edges
        and the pose jump, so each RK4 step sees a smooth right-hand side.
        The pose at a sample instant inside a step comes from RK4's
        continuous extension (third order, from the step's own stages: no
        extra evaluation); wheel speeds and angles there are exact.

        Parameters
        ----------
        duration_s, max_substep_s : float
        sample_offsets : sequence of float
            Times after the start [s], in ``(0, duration_s]``, increasing, at
            which the true state is wanted (for the sensors).

        Returns
        -------
        list of PlantMeasurement
            The true state at each sample offset, in order.
        """
        start = self.time_s
        response = HeldResponse(self.drive, self.wheel_speeds.tolist(), self._target)
        # Break points as offsets from the start (so one segment has exactly the length duration_s).
        inner = (_TIME_TOLERANCE_S, duration_s - _TIME_TOLERANCE_S)
        breaks = [k for k in response.kinks if k < inner[1]]
        breaks += [t - start for t in self.slip.edges(start + inner[0], start + inner[1])]
        jump_offset = self.config.pose_jump_time_s - start
        if self._jump_pending and inner[0] < jump_offset < inner[1]:
            breaks.append(jump_offset)
        breaks.sort()
        breaks.append(duration_s)
        pending = list(sample_offsets)
        pose = tuple(self.pose.tolist())
        samples = []
        offset = 0.0
        slip_active = self.slip.active
        # f (without slip) and w at the current offset, carried from one segment to the next:
        # (time, value) so a value is reused only at exactly the time it was computed for.
        raw = (start, self._disturbance(start))
        speeds = (0.0, response.speeds(0.0)) if not self.drive.ideal else None
        for segment_end in breaks:
            # Samples strictly inside the segment: from the continuous extension; at its end: from the node.
            inside = []
            while pending and pending[0] < segment_end - _TIME_TOLERANCE_S:
                inside.append(pending.pop(0))
            slip = self.slip.value(start + 0.5 * (offset + segment_end)) if slip_active else None
            pose, raw, speeds, dense = self._integrate(pose, start, offset, segment_end - offset, response,
                                                       max_substep_s, slip, raw, speeds, inside)
            for sample_offset, sample_pose in dense:
                t = start + sample_offset
                samples.append(self._state_at(t, sample_pose, response.speeds(sample_offset),
                                              response.angle_increments(sample_offset), None))
            offset = segment_end
            pose = self._maybe_jump(pose, start + offset)
            if pending and pending[0] <= segment_end + _TIME_TOLERANCE_S:
                pending.pop(0)
                t = start + offset
                f = raw[1] if raw[0] == t else self._disturbance(t)
                w = speeds[1] if speeds is not None and speeds[0] == offset else response.speeds(offset)
                samples.append(self._state_at(t, pose, w, response.angle_increments(offset), f))
        self.pose = np.array(pose)
        self.wheel_speeds = np.array(response.speeds(duration_s))
        self.wheel_angles = self.wheel_angles + np.array(response.angle_increments(duration_s))
        self.time_s = start + duration_s
        return samples

    def _state_at(self, t: float, pose: tuple, speeds: tuple, increments: tuple,
                  raw_f: tuple | None) -> PlantMeasurement:
        """A measurement during :meth:`advance` (wheel angles as increments since its start).

        ``raw_f`` is ``f(t)`` without slip when already known (None: computed
        only if someone asks for the disturbance or the twist).
        """
        disturbance = None
        if raw_f is not None:
            fx, fy, fw = raw_f
            if self.slip.active:
                sx, sy, sw = self.slip.value(t)
                fx, fy, fw = fx + sx, fy + sy, fw + sw
            disturbance = np.array((fx, fy, fw))
        return PlantMeasurement(t, np.array(pose), np.array(speeds), self.wheel_angles + np.array(increments), self,
                                disturbance)

    def _integrate(self, pose: tuple, origin: float, offset: float, length: float, response: HeldResponse,
                   max_substep_s: float, slip: tuple | None, raw: tuple, speeds: tuple | None,
                   dense_offsets: Sequence[float] = ()) -> tuple[tuple, tuple, tuple | None, list]:
        """RK4 of the pose over ``[origin + offset, origin + offset + length]``.

        Wheel speeds come from the closed-form ``response``, which started at
        ``origin``; ``slip`` is constant on the segment (its edges are break
        points). ``raw`` is ``(t, f(t))`` and ``speeds`` ``(offset, w)`` (None
        for ideal drives) from the previous segment, reused when their time is
        this segment's start. Returns the pose and both at the segment's end,
        and ``(offset, pose)`` at each of ``dense_offsets`` (inside the
        segment) from the continuous extension of RK4 (Hairer, Norsett and
        Wanner, *Solving ODEs I*, II.6: weights ``th - 3 th^2 / 2 + 2 th^3 / 3``,
        ``th^2 - 2 th^3 / 3`` (twice) and ``-th^2 / 2 + 2 th^3 / 3``).
        Written out in scalars: this is the simulation's hot loop.
        """
        t = origin + offset if offset > 0.0 else origin
        dense: list[tuple[float, tuple]] = []
        if length <= 0.0:
            return pose, raw, speeds, dense
        pending = list(dense_offsets)
        n = max(1, math.ceil(length / max_substep_s - 1e-9))
        h = length / n
        ideal = self.drive.ideal
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = self._jr_rows
        cos, sin = math.cos, math.sin
        x, y, p = pose
        tau = offset
        rx, ry, rw = raw[1] if raw[0] == t else self._disturbance(t)
        sx, sy, sw = slip if slip is not None else (0.0, 0.0, 0.0)
        with_slip = slip is not None
        fx1, fy1, fw1 = (rx + sx, ry + sy, rw + sw) if with_slip else (rx, ry, rw)
        w1 = w2 = w3 = self._target
        if not ideal:
            w3 = speeds[1] if speeds is not None and speeds[0] == tau else response.speeds(tau)
        for _ in range(n):
            if not ideal:
                # The speeds at the end of one step are those at the start of the next (same time, same floats).
                w1, w2, w3 = w3, response.speeds(tau + 0.5 * h), response.speeds(tau + h)
            # f at the stage times (the two middle stages share one), each evaluated once.
            fx2, fy2, fw2 = self._disturbance(t + 0.5 * h)
            rx, ry, rw = self._disturbance(t + h)
            if with_slip:
                fx2, fy2, fw2 = fx2 + sx, fy2 + sy, fw2 + sw
                fx4, fy4, fw4 = rx + sx, ry + sy, rw + sw
            else:
                fx4, fy4, fw4 = rx, ry, rw
            # Body twists J_r w + f at the three stage times (stages 2 and 3 share theirs).
            u1 = a0 * w1[0] + a1 * w1[1] + a2 * w1[2] + a3 * w1[3] + fx1
            v1 = b0 * w1[0] + b1 * w1[1] + b2 * w1[2] + b3 * w1[3] + fy1
            r1 = c0 * w1[0] + c1 * w1[1] + c2 * w1[2] + c3 * w1[3] + fw1
            u2 = a0 * w2[0] + a1 * w2[1] + a2 * w2[2] + a3 * w2[3] + fx2
            v2 = b0 * w2[0] + b1 * w2[1] + b2 * w2[2] + b3 * w2[3] + fy2
            r2 = c0 * w2[0] + c1 * w2[1] + c2 * w2[2] + c3 * w2[3] + fw2
            u4 = a0 * w3[0] + a1 * w3[1] + a2 * w3[2] + a3 * w3[3] + fx4
            v4 = b0 * w3[0] + b1 * w3[1] + b2 * w3[2] + b3 * w3[3] + fy4
            r4 = c0 * w3[0] + c1 * w3[1] + c2 * w3[2] + c3 * w3[3] + fw4
            co, si = cos(p), sin(p)
            k1x, k1y, k1p = co * u1 - si * v1, si * u1 + co * v1, r1
            p2 = p + 0.5 * h * k1p
            co, si = cos(p2), sin(p2)
            k2x, k2y, k2p = co * u2 - si * v2, si * u2 + co * v2, r2
            p3 = p + 0.5 * h * k2p
            co, si = cos(p3), sin(p3)
            k3x, k3y, k3p = co * u2 - si * v2, si * u2 + co * v2, r2
            p4 = p + h * k3p
            co, si = cos(p4), sin(p4)
            k4x, k4y, k4p = co * u4 - si * v4, si * u4 + co * v4, r4
            while pending and pending[0] < tau + h:
                th = (pending[0] - tau) / h
                d1 = th - 1.5 * th * th + 2.0 * th ** 3 / 3.0  # the weights b_i(th) (b1, b2 name J_r here)
                d2 = th * th - 2.0 * th ** 3 / 3.0
                d4 = -0.5 * th * th + 2.0 * th ** 3 / 3.0
                dense.append((pending.pop(0), (x + h * (d1 * k1x + d2 * (k2x + k3x) + d4 * k4x),
                                               y + h * (d1 * k1y + d2 * (k2y + k3y) + d4 * k4y),
                                               p + h * (d1 * k1p + d2 * (k2p + k3p) + d4 * k4p))))
            sixth = h / 6.0
            x = x + sixth * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            y = y + sixth * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
            p = p + sixth * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
            t += h
            tau += h
            fx1, fy1, fw1 = fx4, fy4, fw4
        # Samples within rounding of the segment end belong to the end node (the caller's).
        return (x, y, p), (t, (rx, ry, rw)), (None if ideal else (tau, w3)), dense

    def _maybe_jump(self, pose: tuple, t: float) -> tuple:
        if self._jump_pending and t >= self.config.pose_jump_time_s - _TIME_TOLERANCE_S:
            self._jump_pending = False
            return tuple(p + j for p, j in zip(pose, self.config.pose_jump))
        return pose
