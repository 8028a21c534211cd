"""The input gate: every odometry, reference, estimate and wheel-speed sample is judged before use.

One pure layer (no ROS, no clock of its own) used by the nodes, the batch
runner and the log re-run. Each ``judge_*`` method returns a
:class:`Verdict`: the reason code (``"ok"`` when accepted; see
:mod:`mwmr_control.reasons`) and the value as the core wants it. Checks, in
order: finiteness, frame, unit quaternion, physical plausibility derived
from this robot's limits (position, speed, pose jump in the elapsed time,
estimate magnitude the wheels could compensate), then stamp plausibility
(zero, ahead of now, older than the input's timeout, equal to the previous
one = a frozen source, before the previous one). Nothing a message carries
can change the structure of what reaches the solver.

Times are integer nanoseconds. ``now_ns`` is the node's clock; it is
``None`` in lockstep simulation, where the exact-stamp synchronizer rules:
there a run starts at stamp 0, a repeated stamp is refused and a stamp
before the previous one starts a new time base (a new simulation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from mwmr_control import reasons as R
from mwmr_control.compensation import WheelLimits
from mwmr_control.frames import NS_PER_S, quaternion_norm, quaternion_to_yaw, unwrap, wrap_angle
from mwmr_control.model import MecanumParams, body_to_wheel_jacobian
from mwmr_control.schema import param, validate_fields


@dataclass(frozen=True)
class GateConfig:
    """Timeouts and plausibility margins of the input gate (real-time mode unless noted)."""

    odom_timeout_s: float = param(0.5, "no accepted odometry for this long brakes the wheels to zero; older stamps "
                                  "are refused", "s", lower=0.01, upper=60.0)
    reference_timeout_s: float = param(1.0, "no accepted reference for this long brakes the wheels to zero; older "
                                       "stamps are refused", "s", lower=0.01, upper=60.0)
    estimate_timeout_s: float = param(0.5, "an estimate older than this is not fed forward", "s", lower=0.01,
                                      upper=60.0)
    wheel_timeout_s: float = param(0.5, "observer: wheel speeds older than this stop the estimate", "s", lower=0.01,
                                   upper=60.0)
    stamp_future_tolerance_s: float = param(0.2, "stamps ahead of now by more than this are refused (clock offset "
                                            "between machines)", "s", lower=0.0, upper=10.0)
    max_position_m: float = param(1e4, "largest plausible |x| or |y| of a pose in the odom frame", "m", lower=1.0,
                                  upper=1e7)
    jump_speed_factor: float = param(2.0, "a pose may move at most this times the base's top speed (r w_max) in "
                                     "the elapsed time, plus the margins", lower=1.0, upper=100.0)
    pose_jump_margin_m: float = param(0.3, "position margin of the pose-jump check", "m", lower=0.0, upper=100.0)
    yaw_jump_margin_rad: float = param(0.3, "heading margin of the pose-jump check", "rad", lower=0.0,
                                       upper=math.pi)
    relocalise_after_samples: int = param(3, "after a jump, this many consecutive mutually consistent odometry "
                                          "samples are accepted as a new pose track (localisation correction)",
                                          "samples", lower=1, upper=1000)
    quaternion_norm_tolerance: float = param(0.01, "largest | |q| - 1 | of an accepted orientation", lower=1e-6,
                                             upper=0.5)
    reference_speed_factor: float = param(1.5, "a reference faster than this times the base's top speed (or yaw "
                                          "rate) is refused", lower=1.0, upper=100.0)
    max_reference_spacing_s: float = param(1.0, "largest time_from_start spacing between reference points", "s",
                                           lower=1e-3, upper=60.0)
    estimate_limit_factor: float = param(1.5, "an estimate whose compensation J_v f_hat exceeds this times "
                                         "max_wheel_speed_rad_s is refused", lower=0.1, upper=100.0)
    wheel_speed_factor: float = param(1.5, "measured wheel speeds beyond this times max_wheel_speed_rad_s are "
                                      "refused", lower=1.0, upper=100.0)

    def __post_init__(self) -> None:
        validate_fields(self)


# ----------------------------------------------------------------- samples
@dataclass(slots=True)
class OdometrySample:
    """What an Odometry message says, as plain numbers (pose of ``child_frame_id`` in ``frame_id``)."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    x: float
    y: float
    qx: float
    qy: float
    qz: float
    qw: float


@dataclass(slots=True)
class ReferenceSample:
    """A reference horizon: ``times_s`` (N,) after the stamp, ``states`` (N, 6) in odom axes.

    ``complete`` is False when a point had no transform; ``quaternion_norms``
    (N,) are the norms of the points' orientations.
    """

    stamp_ns: int
    frame_id: str
    times_s: np.ndarray
    states: np.ndarray
    quaternion_norms: np.ndarray
    complete: bool = True


@dataclass(slots=True)
class EstimateSample:
    """A disturbance estimate ``(f_x, f_y, f_w)`` [m/s, m/s, rad/s] in ``frame_id``."""

    stamp_ns: int
    frame_id: str
    vector: np.ndarray


@dataclass(slots=True)
class WheelSample:
    """A JointState: names and velocities [rad/s] (and positions [rad] when present)."""

    stamp_ns: int
    names: Sequence[str]
    velocity: Sequence[float]
    position: Sequence[float] = ()


def build_reference_sample(stamp_ns: int, frame_id: str, times_s: list[float],
                           transforms: list[tuple[float, ...] | None],
                           velocities: list[tuple[float, float, float] | None]) -> ReferenceSample:
    """The gate's reference sample from per-point values (one rule for message objects and raw CDR bytes,
    :mod:`mwmr_control.nodes.conversions` and :mod:`mwmr_control.nodes.wire`).

    Parameters
    ----------
    stamp_ns : int
        The trajectory's header stamp [ns].
    frame_id : str
    times_s : list of float, length N
        ``time_from_start`` of each point [s].
    transforms : list, length N
        The first transform of each point, ``(tx, ty, qx, qy, qz, qw)``, or None when it has none
        (the sample is then incomplete and the gate refuses it).
    velocities : list, length N
        The first velocity of each point, ``(vx, vy, wz)`` in odom axes, or None; velocities missing on
        every point are derived from the poses.
    """
    n = len(times_s)
    times = np.array(times_s, dtype=float) if n else np.empty(0)
    rows: list[list[float]] = []
    norms = []
    complete = n > 0
    have_velocity = True
    for tf, v in zip(transforms, velocities):
        if tf is None:
            complete = False
            rows.append([0.0] * 6)
            norms.append(1.0)
            continue
        tx, ty, qx, qy, qz, qw = tf
        norms.append(quaternion_norm(qx, qy, qz, qw))
        if v is None:
            have_velocity = False
            v = (0.0, 0.0, 0.0)
        rows.append([tx, ty, quaternion_to_yaw(qx, qy, qz, qw), v[0], v[1], v[2]])
    states = np.array(rows, dtype=float).reshape(n, 6)
    if complete:
        states[:, 2] = unwrap(states[:, 2])
        if not have_velocity and n >= 2 and np.all(np.diff(times) > 0):
            states[:, 3:] = np.gradient(states[:, :3], times, axis=0)
    norms = np.array(norms, dtype=float)
    return ReferenceSample(stamp_ns, frame_id, times, states, norms, complete)


@dataclass(slots=True)
class Verdict:
    """The gate's decision on one sample: ``reason`` (``"ok"`` or a rejection code) and the usable value."""

    reason: str
    value: Any = None

    @property
    def accepted(self) -> bool:
        return self.reason in (R.OK, R.RELOCALISED)


@dataclass(frozen=True)
class BaseEnvelope:
    """What this base can physically do, from its geometry and wheel limits.

    Attributes
    ----------
    top_speed_m_s : float
        ``r w_max``: the fastest translation (all four wheels at ``w_max``).
    top_yaw_rate_rad_s : float
        ``r w_max / (L + l)``.
    max_wheel_speed_rad_s : float
    jv : numpy.ndarray, shape (4, 3)
        ``J_v`` (body twist to wheel speeds), for the compensation bound.
    """

    top_speed_m_s: float
    top_yaw_rate_rad_s: float
    max_wheel_speed_rad_s: float
    jv: np.ndarray

    @classmethod
    def of(cls, robot: MecanumParams, limits: WheelLimits) -> "BaseEnvelope":
        w = limits.max_wheel_speed_rad_s
        return cls(robot.wheel_radius_m * w, robot.wheel_radius_m * w / robot.lever_m, w,
                   body_to_wheel_jacobian(robot))


class _Track:
    """The last accepted stamp of one input (for frozen / backwards stamps)."""

    __slots__ = ("last_stamp_ns",)

    def __init__(self) -> None:
        self.last_stamp_ns: int | None = None


class InputGate:
    """Judges inputs against this robot's limits and the configured frames.

    Parameters
    ----------
    config : GateConfig
    robot : MecanumParams
    limits : WheelLimits
    odom_frame, base_frame : str
        Expected ``frame_id`` of poses/references and of the body (odometry
        child frame, estimates).
    """

    def __init__(self, config: GateConfig, robot: MecanumParams, limits: WheelLimits, odom_frame: str = "odom",
                 base_frame: str = "base_link") -> None:
        self.config = config
        self.envelope = BaseEnvelope.of(robot, limits)
        self.odom_frame, self.base_frame = odom_frame, base_frame
        self._tracks = {kind: _Track() for kind in ("odom", "reference", "estimate", "wheels")}
        self._last_pose: tuple[int, float, float, float] | None = None  # stamp, x, y, yaw of the accepted track
        self._candidate: list[tuple[int, float, float, float]] = []  # a possible new track after a jump

    def update_limits(self, robot: MecanumParams, limits: WheelLimits) -> None:
        """A changed speed limit changes what is plausible at the next sample."""
        self.envelope = BaseEnvelope.of(robot, limits)

    # ------------------------------------------------------------ stamps
    def _stamp_reason(self, kind: str, stamp_ns: int, now_ns: int | None, timeout_s: float) -> str | None:
        c = self.config
        track = self._tracks[kind]
        if now_ns is not None:  # real time: stamps against the clock (a simulation starts at stamp 0)
            if stamp_ns <= 0:
                return f"{kind}_stamp_zero"
            if track.last_stamp_ns is not None and now_ns < track.last_stamp_ns - NS_PER_S * c.stamp_future_tolerance_s:
                track.last_stamp_ns = None  # the clock itself went back (a new simulation): a new time base
                if kind == "odom":
                    self._last_pose, self._candidate = None, []
            if stamp_ns - now_ns > c.stamp_future_tolerance_s * NS_PER_S:
                return f"{kind}_stamp_future"
            if now_ns - stamp_ns > timeout_s * NS_PER_S:
                return f"{kind}_stamp_old"
        if track.last_stamp_ns is not None:
            if stamp_ns == track.last_stamp_ns:
                return f"{kind}_frozen"
            if stamp_ns < track.last_stamp_ns:
                if now_ns is not None:
                    return f"{kind}_stamp_backwards"
                # Lockstep has no wall clock to compare with: a stamp before the previous one is a new
                # simulation (a restart, a replay looping), a new time base, not a fault.
                if kind == "odom":
                    self._last_pose, self._candidate = None, []
        return None

    def _accept_stamp(self, kind: str, stamp_ns: int) -> None:
        self._tracks[kind].last_stamp_ns = stamp_ns

    def forget_stamps(self, kind: str) -> None:
        """Judge the next sample of ``kind`` without comparing its stamp to earlier ones."""
        self._tracks[kind].last_stamp_ns = None

    def forget(self) -> None:
        """Forget every previous stamp and pose (e.g. after a lifecycle cleanup)."""
        for track in self._tracks.values():
            track.last_stamp_ns = None
        self._last_pose, self._candidate = None, []

    # ----------------------------------------------------------- odometry
    def judge_odometry(self, s: OdometrySample, now_ns: int | None = None) -> Verdict:
        """Judge one odometry sample; an accepted one yields the pose ``(x, y, phi)`` (3,)."""
        c = self.config
        if not all(math.isfinite(v) for v in (s.x, s.y, s.qx, s.qy, s.qz, s.qw)):
            return Verdict("odom_non_finite")
        if s.frame_id != self.odom_frame or s.child_frame_id != self.base_frame:
            return Verdict("odom_frame")
        if abs(math.sqrt(s.qx * s.qx + s.qy * s.qy + s.qz * s.qz + s.qw * s.qw) - 1.0) > c.quaternion_norm_tolerance:
            return Verdict(R.ODOM_QUATERNION)
        if abs(s.x) > c.max_position_m or abs(s.y) > c.max_position_m:
            return Verdict("odom_implausible")
        stamp = self._stamp_reason("odom", s.stamp_ns, now_ns, c.odom_timeout_s)
        if stamp is not None:
            return Verdict(stamp)
        yaw = quaternion_to_yaw(s.qx, s.qy, s.qz, s.qw)
        sample = (s.stamp_ns, s.x, s.y, yaw)
        reason = R.OK
        if self._last_pose is not None and not self._consistent(self._last_pose, sample):
            if self._candidate and self._consistent(self._candidate[-1], sample):
                self._candidate.append(sample)
            else:
                self._candidate = [sample]
            if len(self._candidate) < c.relocalise_after_samples:
                return Verdict(R.ODOM_JUMP)
            reason = R.RELOCALISED
        self._candidate = []
        self._last_pose = sample
        self._accept_stamp("odom", s.stamp_ns)
        return Verdict(reason, np.array([s.x, s.y, yaw]))

    def _consistent(self, before: tuple[int, float, float, float], after: tuple[int, float, float, float]) -> bool:
        """Could the base have moved from ``before`` to ``after`` (stamp, x, y, yaw) in the elapsed time?"""
        c = self.config
        dt = max(0.0, (after[0] - before[0]) / NS_PER_S)
        reach = c.jump_speed_factor * self.envelope.top_speed_m_s * dt + c.pose_jump_margin_m
        turn = c.jump_speed_factor * self.envelope.top_yaw_rate_rad_s * dt + c.yaw_jump_margin_rad
        return (math.hypot(after[1] - before[1], after[2] - before[2]) <= reach
                and abs(wrap_angle(after[3] - before[3])) <= turn)

    # ---------------------------------------------------------- reference
    def judge_reference(self, s: ReferenceSample, now_ns: int | None = None) -> Verdict:
        """Judge a reference horizon; an accepted one yields itself (times and states)."""
        c = self.config
        if len(s.states) == 0 or not s.complete or s.states.shape[1:] != (6,) or len(s.times_s) != len(s.states):
            return Verdict(R.REFERENCE_EMPTY)
        # Array methods (.all/.any), not np.all/np.any: the same reductions without numpy's Python-level
        # dispatch, ~20 us less per reference on the control loop's path.
        states, times = s.states, s.times_s
        if not (np.isfinite(states).all() and np.isfinite(times).all() and np.isfinite(s.quaternion_norms).all()):
            return Verdict("reference_non_finite")
        if s.frame_id != self.odom_frame:
            return Verdict("reference_frame")
        if (np.abs(s.quaternion_norms - 1.0) > c.quaternion_norm_tolerance).any():
            return Verdict(R.REFERENCE_QUATERNION)
        spacing = np.diff(times)
        if times[0] < 0.0 or (spacing <= 0.0).any() or (spacing > c.max_reference_spacing_s).any():
            return Verdict(R.REFERENCE_TIME)
        env = self.envelope
        speed = np.hypot(states[:, 3], states[:, 4])
        if ((np.abs(states[:, :2]) > c.max_position_m).any()
                or (speed > c.reference_speed_factor * env.top_speed_m_s).any()
                or (np.abs(states[:, 5]) > c.reference_speed_factor * env.top_yaw_rate_rad_s).any()):
            return Verdict("reference_implausible")
        stamp = self._stamp_reason("reference", s.stamp_ns, now_ns, c.reference_timeout_s)
        if stamp is not None:
            return Verdict(stamp)
        self._accept_stamp("reference", s.stamp_ns)
        return Verdict(R.OK, s)

    # ----------------------------------------------------------- estimate
    def judge_estimate(self, s: EstimateSample, now_ns: int | None = None) -> Verdict:
        """Judge a disturbance estimate; an accepted one yields ``f_hat`` (3,) in the body frame."""
        c = self.config
        value = self.judge_estimate_value(s.vector)
        if not value.accepted:
            return value
        if s.frame_id != self.base_frame:
            return Verdict("estimate_frame")
        f = value.value
        stamp = self._stamp_reason("estimate", s.stamp_ns, now_ns, c.estimate_timeout_s)
        if stamp is not None:
            return Verdict(stamp)
        self._accept_stamp("estimate", s.stamp_ns)
        return Verdict(R.OK, f)

    def judge_estimate_value(self, vector: np.ndarray) -> Verdict:
        """Finiteness and magnitude of an estimate (what an observer may publish), without frame or stamp."""
        f = np.asarray(vector, dtype=float)
        if f.shape != (3,) or not np.isfinite(f).all():
            return Verdict("estimate_non_finite")
        if np.abs(self.envelope.jv @ f).max() > self.config.estimate_limit_factor * self.envelope.max_wheel_speed_rad_s:
            return Verdict("estimate_implausible")
        return Verdict(R.OK, f)

    # -------------------------------------------------------------- wheels
    def judge_wheels(self, s: WheelSample, expected: Sequence[str], now_ns: int | None = None) -> Verdict:
        """Judge a JointState of wheel speeds; an accepted one yields the speeds (4,) in ``expected`` order."""
        c = self.config
        names = list(s.names)
        if len(s.velocity) != len(names) or len(set(names)) != len(names) or any(n not in names for n in expected):
            return Verdict(R.WHEELS_JOINTS)
        index = {n: i for i, n in enumerate(names)}
        wheels = np.array([s.velocity[index[n]] for n in expected], dtype=float)
        if not np.all(np.isfinite(wheels)):
            return Verdict("wheels_non_finite")
        if np.max(np.abs(wheels)) > c.wheel_speed_factor * self.envelope.max_wheel_speed_rad_s:
            return Verdict("wheels_implausible")
        stamp = self._stamp_reason("wheels", s.stamp_ns, now_ns, c.wheel_timeout_s)
        if stamp is not None:
            return Verdict(stamp)
        self._accept_stamp("wheels", s.stamp_ns)
        return Verdict(R.OK, wheels)

    def judge_encoder_speeds(self, speeds: np.ndarray) -> Verdict:
        """Mean wheel speeds [rad/s] (4,) from encoder positions: the limits a measured velocity has.

        An encoder that wraps, resets or glitches shows as a position jump, i.e. an absurd mean speed
        between two odometry stamps; the caller then uses the measured velocities instead.
        """
        w = np.asarray(speeds, dtype=float)
        if w.shape != (4,) or not np.isfinite(w).all():
            return Verdict("wheels_non_finite")
        if np.abs(w).max() > self.config.wheel_speed_factor * self.envelope.max_wheel_speed_rad_s:
            return Verdict("wheels_implausible")
        return Verdict(R.OK, w)


def horizon_covers(reference: ReferenceSample, time_ns: int, sample_time_s: float) -> bool:
    """True while ``time_ns`` lies within the horizon (its last point plus one period)."""
    end_ns = reference.stamp_ns + int(round((reference.times_s[-1] + sample_time_s) * NS_PER_S))
    return time_ns <= end_ns
