"""Messages <-> numpy arrays, and the QoS profiles of the topic contract.

Frames (REP-103/105): poses of ``base_link`` in ``odom``; odometry twists in
``base_link``; reference velocities in ``odom`` axes; disturbances in
``base_link``. Wheels are identified by joint name, never by position.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Transform, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from mwmr_control.frames import NS_PER_S  # noqa: F401 - re-exported for the nodes
from mwmr_control.frames import quaternion_to_yaw, split_stamp, stamp_ns, yaw_to_quaternion
from mwmr_control.input_gate import EstimateSample, OdometrySample, ReferenceSample, WheelSample, build_reference_sample
from mwmr_control.model import DEFAULT_WHEEL_JOINTS  # noqa: F401 - re-exported for the nodes




#: History depth of the control loop's topics: real time keeps the newest few; lockstep must lose nothing
#: even when a replayed log floods a node faster than it answers (a lost command stalls the loop).
REALTIME_DEPTH, LOCKSTEP_DEPTH = 20, 500
#: History depth of joint_states, publisher and subscriber (a driver publishes several per odometry sample).
JOINT_STATES_DEPTH = 500


def contract_qos(lockstep: bool, depth: int | None = None) -> QoSProfile:
    """QoS of every topic of the control loop.

    Reliable: a lost odometry, estimate or command would stall lockstep and
    is never wanted on a real base either. In lockstep mode also
    transient-local, so that messages published before a late peer matched
    are still delivered (no start-up race), and a deep history; in real-time
    mode volatile, which matches any publisher (a transient-local
    subscription would not match a volatile driver's publisher).
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth if depth is not None else (LOCKSTEP_DEPTH if lockstep else REALTIME_DEPTH),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if lockstep else DurabilityPolicy.VOLATILE,
    )


def stamp_to_ns(stamp: Time) -> int:
    """``builtin_interfaces/Time`` to integer nanoseconds."""
    return stamp_ns(stamp.sec, stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds to ``builtin_interfaces/Time``."""
    sec, nanosec = split_stamp(ns)
    return Time(sec=sec, nanosec=nanosec)


# ------------------------------------------------------------ gate samples
def odometry_sample(msg: Odometry) -> OdometrySample:
    """An Odometry message as the input gate's plain sample (no checks here: the gate judges)."""
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    return OdometrySample(stamp_to_ns(msg.header.stamp), msg.header.frame_id, msg.child_frame_id,
                          p.x, p.y, o.x, o.y, o.z, o.w)


def reference_sample(msg: MultiDOFJointTrajectory) -> ReferenceSample:
    """A MultiDOFJointTrajectory as the gate's sample: times from ``time_from_start``, states (N, 6).

    A point without a transform makes the sample incomplete (the gate refuses
    it); velocities missing on every point are derived from the poses. The
    same rule as :func:`mwmr_control.nodes.wire.reference_from_cdr` (raw bytes).
    """
    times, transforms, velocities = [], [], []
    for point in msg.points:
        d = point.time_from_start
        times.append(d.sec + d.nanosec * 1e-9)
        if point.transforms:
            tf = point.transforms[0]
            t, r = tf.translation, tf.rotation
            transforms.append((t.x, t.y, r.x, r.y, r.z, r.w))
        else:
            transforms.append(None)
        if point.velocities:
            v = point.velocities[0]
            velocities.append((v.linear.x, v.linear.y, v.angular.z))
        else:
            velocities.append(None)
    return build_reference_sample(stamp_to_ns(msg.header.stamp), msg.header.frame_id, times, transforms, velocities)


def estimate_sample(msg: TwistStamped) -> EstimateSample:
    """A disturbance estimate as the gate's sample."""
    t = msg.twist
    return EstimateSample(stamp_to_ns(msg.header.stamp), msg.header.frame_id,
                          np.array([t.linear.x, t.linear.y, t.angular.z]))


def wheel_sample(msg: JointState) -> WheelSample:
    """A JointState as the gate's sample (names, velocities, positions)."""
    return WheelSample(stamp_to_ns(msg.header.stamp), list(msg.name), list(msg.velocity), list(msg.position))


# ----------------------------------------------------------------- odometry
def make_odometry(
    stamp_ns: int, pose: np.ndarray, twist_body: np.ndarray, frame_id: str = "odom", child_frame_id: str = "base_link"
) -> Odometry:
    """Odometry of ``child_frame_id`` in ``frame_id``; twist in ``child_frame_id`` (a fresh message)."""
    return OdometryWriter(frame_id, child_frame_id).fill(stamp_ns, pose, twist_body)


class OdometryWriter:
    """Fills one reused Odometry in place; :func:`make_odometry` is a fresh one (the plant's hot path).

    ``publish`` serialises at the call, so the object may be refilled right after.
    """

    def __init__(self, frame_id: str = "odom", child_frame_id: str = "base_link") -> None:
        self._msg = Odometry()
        self._msg.header.frame_id = frame_id
        self._msg.child_frame_id = child_frame_id

    def fill(self, stamp_ns: int, pose: np.ndarray, twist_body: np.ndarray) -> Odometry:
        """Pose ``(x, y, phi)`` in ``frame_id`` and twist ``(vx, vy, wz)`` in ``child_frame_id``, stamped ``stamp_ns``."""
        msg = self._msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_stamp(stamp_ns)
        p, o, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
        p.x, p.y = float(pose[0]), float(pose[1])
        o.x, o.y, o.z, o.w = yaw_to_quaternion(float(pose[2]))
        t.linear.x, t.linear.y, t.angular.z = float(twist_body[0]), float(twist_body[1]), float(twist_body[2])
        return msg


def odometry_to_arrays(msg: Odometry) -> tuple[int, np.ndarray, np.ndarray]:
    """``(stamp_ns, pose (3,), body twist (3,))`` from an Odometry message."""
    p, o, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    pose = np.array([p.x, p.y, quaternion_to_yaw(o.x, o.y, o.z, o.w)])
    twist = np.array([t.linear.x, t.linear.y, t.angular.z])
    return stamp_to_ns(msg.header.stamp), pose, twist


# ---------------------------------------------------------------- reference
def make_reference_trajectory(
    stamp_ns: int, horizon: np.ndarray, sample_time_s: float, frame_id: str = "odom", joint: str = "base_link"
) -> MultiDOFJointTrajectory:
    """Reference horizon (N, 6) as a MultiDOFJointTrajectory, one point per sample.

    Point ``j`` has ``time_from_start = j T``, the pose in ``frame_id`` and the
    velocity in ``frame_id`` axes.
    """
    return ReferenceTrajectoryWriter(sample_time_s, frame_id, joint).fill(stamp_ns, horizon)


class ReferenceTrajectoryWriter:
    """Fills one reused MultiDOFJointTrajectory in place (:func:`make_reference_trajectory` is a fresh one).

    Building ~13 message objects per point for 11 points costs ~110 us per
    step; the reference node publishes one horizon per control period. Here
    the points and their constant ``time_from_start = j T`` are made once and
    each call only writes the floats. ``publish`` serialises the message at
    the call, so reusing the object between calls is safe.

    Parameters
    ----------
    sample_time_s : float
        T [s], the spacing of the points.
    frame_id, joint : str
        Header frame of the poses and velocities (REP-105 ``odom``) and the joint name.
    """

    def __init__(self, sample_time_s: float, frame_id: str = "odom", joint: str = "base_link") -> None:
        self._step_ns = int(round(sample_time_s * NS_PER_S))
        self._msg = MultiDOFJointTrajectory()
        self._msg.header.frame_id = frame_id
        self._msg.joint_names = [joint]
        self._points: list[tuple[MultiDOFJointTrajectoryPoint, Transform, Twist]] = []

    def _resize(self, n: int) -> None:
        while len(self._points) < n:
            point = MultiDOFJointTrajectoryPoint()
            tf, vel = Transform(), Twist()
            point.transforms = [tf]
            point.velocities = [vel]
            point.time_from_start = Duration(nanoseconds=len(self._points) * self._step_ns).to_msg()
            self._points.append((point, tf, vel))
        if len(self._msg.points) != n:
            self._msg.points = [p for p, _, _ in self._points[:n]]

    def fill(self, stamp_ns: int, horizon: np.ndarray) -> MultiDOFJointTrajectory:
        """The message for ``horizon`` (N, 6) = ``[x, y, phi, vx, vy, wz]`` per row, stamped ``stamp_ns``.

        The returned object is overwritten by the next call.
        """
        states = np.asarray(horizon, dtype=float)
        self._resize(len(states))
        sec, nanosec = split_stamp(stamp_ns)
        self._msg.header.stamp.sec, self._msg.header.stamp.nanosec = sec, nanosec
        for (_, tf, vel), row in zip(self._points, states.tolist()):
            tf.translation.x, tf.translation.y = row[0], row[1]
            _, _, tf.rotation.z, tf.rotation.w = yaw_to_quaternion(row[2])
            vel.linear.x, vel.linear.y, vel.angular.z = row[3], row[4], row[5]
        return self._msg


# ------------------------------------------------------------- disturbance
def make_twist_stamped(stamp_ns: int, vector: np.ndarray, frame_id: str = "base_link") -> TwistStamped:
    """``(f_x, f_y, f_w)`` as TwistStamped ``linear.x, linear.y, angular.z`` (a fresh message)."""
    return TwistStampedWriter(frame_id).fill(stamp_ns, vector)


class TwistStampedWriter:
    """Fills one reused TwistStamped ``(linear.x, linear.y, angular.z)`` in place (the observer's estimate).

    Same message as :func:`make_twist_stamped`, without building three message objects per sample.
    """

    def __init__(self, frame_id: str = "base_link") -> None:
        self._msg = TwistStamped()
        self._msg.header.frame_id = frame_id

    def fill(self, stamp_ns: int, vector: np.ndarray) -> TwistStamped:
        """The message for ``vector`` (3,), stamped ``stamp_ns``; overwritten by the next call."""
        msg = self._msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_stamp(stamp_ns)
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = (float(v) for v in vector)
        return msg


# ------------------------------------------------------------------ wheels
def make_joint_state(
    stamp_ns: int, names: Sequence[str], velocity: np.ndarray | None = None, effort: np.ndarray | None = None
) -> JointState:
    """JointState with the given joint names and velocities [rad/s] or efforts [N m]."""
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(names)
    if velocity is not None:
        msg.velocity = [float(v) for v in velocity]
    if effort is not None:
        msg.effort = [float(v) for v in effort]
    return msg


class JointStateWriter:
    """Fills one reused JointState (fixed joint names) in place; :func:`make_joint_state` is a fresh one.

    The MPC publishes two per control period (command and torque): reusing
    the message saves building it each time. ``publish`` serialises at the
    call, so the object may be refilled right after.

    Parameters
    ----------
    names : sequence of str
        Joint names, in the order of the values.
    field : {"velocity", "effort", "position"}
        The field the values go to [rad/s, N m, rad].
    """

    def __init__(self, names: Sequence[str], field: str) -> None:
        self._msg = JointState()
        self._msg.name = list(names)
        self._field = field

    def fill(self, stamp_ns: int, values: np.ndarray) -> JointState:
        """The message with ``values`` (len(names),), stamped ``stamp_ns``; overwritten by the next call."""
        self._msg.header.stamp.sec, self._msg.header.stamp.nanosec = split_stamp(stamp_ns)
        setattr(self._msg, self._field, [float(v) for v in values])
        return self._msg


class JointOrderError(ValueError):
    """A JointState does not name the wheels this node expects."""


def joint_state_to_wheels(msg: JointState, names: Sequence[str], field: str = "velocity") -> tuple[int, np.ndarray]:
    """Wheel values in ``names`` order, matched by joint name (not position).

    Raises
    ------
    JointOrderError
        When a wheel is missing or the field has the wrong length.
    """
    return stamp_to_ns(msg.header.stamp), wheels_by_name(list(msg.name), list(getattr(msg, field)), names, field)


def wheels_by_name(joint_names: Sequence[str], values: Sequence[float], names: Sequence[str],
                   field: str = "velocity") -> np.ndarray:
    """``values`` (one per ``joint_names``) picked in ``names`` order, shape (len(names),).

    Raises
    ------
    JointOrderError
        When a wheel is missing or there are not as many values as joint names.
    """
    if len(values) != len(joint_names):
        raise JointOrderError(f"JointState has {len(joint_names)} names but {len(values)} {field} values")
    index = {name: i for i, name in enumerate(joint_names)}
    missing = [n for n in names if n not in index]
    if missing:
        raise JointOrderError(f"JointState lacks joints {missing}; it has {list(joint_names)}")
    return np.array([values[index[n]] for n in names], dtype=float)


# ------------------------------------------------------------- diagnostics
def make_diagnostics(stamp: Time, name: str, level: bytes, message: str, values: dict,
                     hardware_id: str = "mwmr") -> DiagnosticArray:
    """A DiagnosticArray with one status ``name``; values become strings."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id)
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status]
    return array


class DiagnosticsWriter:
    """One reused DiagnosticArray with one status and a fixed list of keys (the MPC's per-step status).

    Building the KeyValue objects of :func:`make_diagnostics` each control
    period costs more than writing their strings.
    """

    def __init__(self, name: str, keys: Sequence[str], hardware_id: str = "mwmr") -> None:
        self._status = DiagnosticStatus(name=name, hardware_id=hardware_id)
        self._values = [KeyValue(key=str(k)) for k in keys]
        self._status.values = self._values
        self._msg = DiagnosticArray()
        self._msg.status = [self._status]

    def fill(self, stamp_ns: int, level: bytes, message: str, values: Sequence[Any]) -> DiagnosticArray:
        """The message with ``values`` (one per key, made strings), stamped ``stamp_ns``; reused by the next call."""
        self._msg.header.stamp.sec, self._msg.header.stamp.nanosec = split_stamp(stamp_ns)
        self._status.level, self._status.message = level, message
        for kv, value in zip(self._values, values, strict=True):
            kv.value = str(value)
        return self._msg


def valid_wheels(sample: WheelSample, names: Sequence[str], logger, what: str) -> tuple[int, np.ndarray] | None:
    """``(stamp_ns, wheel speeds)`` of a JointState sample, or None after logging why it is ignored.

    Ignored: wheels missing by name, a length mismatch, or non-finite values.
    """
    try:
        wheels = wheels_by_name(sample.names, sample.velocity, names)
    except JointOrderError as exc:
        logger.error(f"ignoring {what}: {exc}", throttle_duration_sec=5.0)
        return None
    if not np.isfinite(wheels).all():
        logger.error(f"ignoring non-finite {what}", throttle_duration_sec=5.0)
        return None
    return sample.stamp_ns, wheels
