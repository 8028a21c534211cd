"""What ``mwmr view`` shows, computed from decoded message fields (no rclpy, no I/O).

:class:`LiveView` takes the fields of the system's messages (pose, reference,
disturbance estimate and truth, wheel speeds, each with its stamp) and returns
:class:`Output` records: a view channel's topic, a log time (the message stamp,
integer ns) and a payload. Payloads are plain dataclasses or JSON dicts, so they
can be checked without a server; :func:`to_foxglove` turns the dataclasses into
``foxglove.messages`` objects for the SDK's typed channels.

Frames (REP-103/105): poses of ``base_link`` and of the reference in ``odom``;
tracking error in ``odom`` axes; disturbances in ``base_link``.

The message accessors (:func:`odometry_fields` and friends) read attributes
only, so they work on rclpy messages and on ``mcap-ros2-support``'s decoded
objects alike.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from mwmr_control.frames import quaternion_to_yaw, split_stamp, stamp_ns, wrap_angle, yaw_to_quaternion
from mwmr_control.model import DEFAULT_WHEEL_JOINTS


# ------------------------------------------------------------- view channels
TOPIC_POSE = "/mwmr_view/pose"
TOPIC_REFERENCE_POSE = "/mwmr_view/reference_pose"
TOPIC_TF = "/mwmr_view/tf"
TOPIC_SCENE = "/mwmr_view/scene"
TOPIC_TRACKING_ERROR = "/mwmr_view/tracking_error"
TOPIC_DISTURBANCE = "/mwmr_view/disturbance"
TOPIC_WHEELS_COMMANDED = "/mwmr_view/wheel_speeds/commanded"
TOPIC_WHEELS_MEASURED = "/mwmr_view/wheel_speeds/measured"

#: Child frame of the reference robot's transform (the odometry's child frame is
#: usually ``base_link`` for the reference too, which would clash).
REFERENCE_FRAME = "reference"

_TIMESTAMP_SCHEMA = {
    "type": "object", "description": "message stamp",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0}},
    "required": ["sec", "nsec"],
}


def _axes(description: str, units: tuple[str, str, str]) -> dict[str, Any]:
    return {
        "type": "object", "description": description,
        "properties": {
            "x": {"type": "number", "description": f"x axis [{units[0]}]"},
            "y": {"type": "number", "description": f"y axis [{units[1]}]"},
            "omega": {"type": "number", "description": f"yaw axis [{units[2]}]"},
        },
        "required": ["x", "y", "omega"],
    }


TRACKING_ERROR_SCHEMA: dict[str, Any] = {
    "title": "mwmr.TrackingError",
    "type": "object",
    "description": "reference minus measured pose of base_link, odom axes, at the odometry stamp",
    "properties": {
        "timestamp": _TIMESTAMP_SCHEMA,
        "x": {"type": "number", "description": "r_x - x [m]"},
        "y": {"type": "number", "description": "r_y - y [m]"},
        "phi": {"type": "number", "description": "r_phi - phi wrapped to [-pi, pi) [rad]"},
        "distance": {"type": "number", "description": "hypot(x, y) [m]"},
        "reference_match": {"type": "string", "enum": ["exact", "interpolated", "held"],
                            "description": "how the reference was found at the odometry stamp"},
    },
    "required": ["timestamp", "x", "y", "phi", "distance", "reference_match"],
}

_BODY_UNITS = ("m/s", "m/s", "rad/s")
DISTURBANCE_SCHEMA: dict[str, Any] = {
    "title": "mwmr.DisturbanceComparison",
    "type": "object",
    "description": "lumped disturbance in base_link: estimate f_hat, truth f (simulation only) and f - f_hat",
    "properties": {
        "timestamp": _TIMESTAMP_SCHEMA,
        "estimate": _axes("f_hat from disturbance_estimate", _BODY_UNITS),
        "truth": _axes("f from sim/disturbance (absent on a real base)", _BODY_UNITS),
        "error": _axes("f - f_hat (absent without truth)", _BODY_UNITS),
        "truth_match": {"type": "string", "enum": ["exact", "interpolated", "held", "none"],
                        "description": "how the truth was found at the estimate's stamp"},
    },
    "required": ["timestamp", "estimate", "truth_match"],
}

WHEEL_SPEEDS_SCHEMA: dict[str, Any] = {
    "title": "mwmr.WheelSpeeds",
    "type": "object",
    "description": "wheel speeds by joint name",
    "properties": {
        "timestamp": _TIMESTAMP_SCHEMA,
        "velocity": {"type": "object", "description": "joint name -> speed [rad/s]",
                     "additionalProperties": {"type": "number"}},
        "coupling_residual": {"type": "number",
                              "description": "w_fl + w_fr - w_rl - w_rr [rad/s] (0 for consistent speeds)"},
    },
    "required": ["timestamp", "velocity"],
}

#: JSON channels of the view: topic -> JSON schema.
JSON_CHANNELS: dict[str, dict[str, Any]] = {
    TOPIC_TRACKING_ERROR: TRACKING_ERROR_SCHEMA,
    TOPIC_DISTURBANCE: DISTURBANCE_SCHEMA,
    TOPIC_WHEELS_COMMANDED: WHEEL_SPEEDS_SCHEMA,
    TOPIC_WHEELS_MEASURED: WHEEL_SPEEDS_SCHEMA,
}

#: Typed (Foxglove schema, protobuf) channels of the view: topic -> foxglove schema name.
TYPED_CHANNELS: dict[str, str] = {
    TOPIC_POSE: "foxglove.PoseInFrame",
    TOPIC_REFERENCE_POSE: "foxglove.PoseInFrame",
    TOPIC_TF: "foxglove.FrameTransform",
    TOPIC_SCENE: "foxglove.SceneUpdate",
}


# ------------------------------------------------------------------ payloads
@dataclass(frozen=True)
class PlanarPose:
    """A pose in the plane: ``x, y`` [m] and yaw [rad] of ``child`` in ``frame_id``."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class PoseMessage:
    """Payload of a ``foxglove.PoseInFrame`` channel."""

    pose: PlanarPose


@dataclass(frozen=True)
class TransformMessage:
    """Payload of a ``foxglove.FrameTransform`` channel: ``frame_id`` -> ``child_frame_id``."""

    pose: PlanarPose


@dataclass(frozen=True)
class TrailMessage:
    """Payload of a ``foxglove.SceneUpdate`` channel: the paths driven so far.

    ``robot`` and ``reference`` are (N, 2) and (M, 2) arrays of x, y [m] in ``frame_id``.
    """

    stamp_ns: int
    frame_id: str
    robot: np.ndarray
    reference: np.ndarray


Payload = PoseMessage | TransformMessage | TrailMessage | dict


@dataclass(frozen=True)
class Output:
    """One message for a view channel; ``log_time_ns`` is the stamp it describes."""

    topic: str
    log_time_ns: int
    payload: Payload


def timestamp(stamp_ns: int) -> dict[str, int]:
    """``{"sec", "nsec"}`` of integer nanoseconds (nsec in [0, 1e9))."""
    sec, nsec = split_stamp(stamp_ns)
    return {"sec": sec, "nsec": nsec}


def _xyw(v: Sequence[float]) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "omega": float(v[2])}


# ------------------------------------------------------------ stamp joining
@dataclass(frozen=True)
class Joined:
    """A primary sample with the secondary stream's value at its stamp (``None``: unknown)."""

    stamp_ns: int
    primary: np.ndarray
    secondary: np.ndarray | None
    match: str  # exact | interpolated | held | none


class StampJoiner:
    """Pair each sample of a primary stream with a secondary stream at the same stamp.

    The secondary value at a primary stamp ``t`` is the sample stamped ``t``
    (lockstep runs), else the linear interpolation of the samples around ``t``
    (real-time runs; angles along the shortest way), else the newest earlier
    sample. A primary sample waits until the secondary stream has reached its
    stamp, or until the primary stream has moved ``max_wait_ns`` past it (a
    secondary that is late or absent, e.g. no truth on a real base); outputs
    keep the primary order.

    Parameters
    ----------
    angle_index : sequence of int
        Components of the secondary values that are angles [rad].
    max_wait_ns : int
        Longest wait for the secondary stream, in primary stamp time [ns].
    history : int
        Secondary samples kept (newest).
    """

    def __init__(self, angle_index: Sequence[int] = (), max_wait_ns: int = 300_000_000, history: int = 256) -> None:
        self.angle_index = tuple(angle_index)
        self.max_wait_ns = int(max_wait_ns)
        self.history = int(history)
        self._stamps: list[int] = []
        self._values: list[np.ndarray] = []
        self._pending: deque[tuple[int, np.ndarray]] = deque()
        self._newest_primary: int | None = None

    def reset(self) -> None:
        """Forget everything (e.g. when a log starts again)."""
        self._stamps.clear()
        self._values.clear()
        self._pending.clear()
        self._newest_primary = None

    def add_secondary(self, stamp_ns: int, value: np.ndarray) -> list[Joined]:
        """Store a secondary sample (same stamp: replaced); returns the primaries it completes."""
        stamp_ns = int(stamp_ns)
        value = np.asarray(value, dtype=float)
        i = bisect.bisect_left(self._stamps, stamp_ns)
        if i < len(self._stamps) and self._stamps[i] == stamp_ns:
            self._values[i] = value
        else:
            self._stamps.insert(i, stamp_ns)
            self._values.insert(i, value)
            if len(self._stamps) > self.history:
                del self._stamps[0], self._values[0]
        return self._drain(final=False)

    def add_primary(self, stamp_ns: int, value: np.ndarray) -> list[Joined]:
        """Queue a primary sample; returns every primary that can now be paired."""
        stamp_ns = int(stamp_ns)
        self._pending.append((stamp_ns, np.asarray(value, dtype=float)))
        self._newest_primary = stamp_ns if self._newest_primary is None else max(self._newest_primary, stamp_ns)
        return self._drain(final=False)

    def flush(self) -> list[Joined]:
        """Pair every waiting primary with what is known now (end of a log)."""
        return self._drain(final=True)

    def _drain(self, final: bool) -> list[Joined]:
        out = []
        while self._pending:
            stamp, value = self._pending[0]
            reached = bool(self._stamps) and self._stamps[-1] >= stamp
            timed_out = self._newest_primary is not None and self._newest_primary - stamp >= self.max_wait_ns
            if not (reached or timed_out or final):
                break
            self._pending.popleft()
            secondary, match = self._at(stamp)
            out.append(Joined(stamp, value, secondary, match))
        return out

    def _at(self, stamp: int) -> tuple[np.ndarray | None, str]:
        i = bisect.bisect_left(self._stamps, stamp)
        if i < len(self._stamps) and self._stamps[i] == stamp:
            return self._values[i], "exact"
        if i == 0:
            return None, "none"
        if i == len(self._stamps):
            return self._values[i - 1], "held"
        s0, s1 = self._stamps[i - 1], self._stamps[i]
        v0, v1 = self._values[i - 1], self._values[i]
        step = v1 - v0
        for k in self.angle_index:
            step[k] = wrap_angle(float(step[k]))
        value = v0 + step * ((stamp - s0) / (s1 - s0))
        for k in self.angle_index:
            value[k] = wrap_angle(float(value[k]))
        return value, "interpolated"


# -------------------------------------------------------------------- trail
@dataclass
class Trail:
    """Recent positions [m], thinned to one every ``spacing_m``, at most ``max_points``."""

    max_points: int = 4000
    spacing_m: float = 0.02
    points: deque = field(default_factory=deque)

    def add(self, x: float, y: float) -> None:
        if self.points:
            px, py = self.points[-1]
            if math.hypot(x - px, y - py) < self.spacing_m:
                return
        self.points.append((float(x), float(y)))
        while len(self.points) > self.max_points:
            self.points.popleft()

    def array(self) -> np.ndarray:
        return np.array(self.points, dtype=float).reshape(-1, 2)


# ----------------------------------------------------------------- the view
class LiveView:
    """Turn the system's messages into the view's channel payloads.

    Parameters
    ----------
    frame_id : str
        Fixed frame of the poses (``odom``).
    wheel_joints : sequence of str
        Wheel joints in the core's order (FL, FR, RL, RR), for the coupling
        residual; other joints are shown by name as well.
    trail_points : int
        Longest path kept per robot [points] (80 m at the default spacing).
    trail_spacing_m : float
        Smallest distance between kept path points [m]; keeps the scene small.
    scene_every : int
        Send the paths with every ``scene_every``-th odometry message (the
        poses go out with every one): the scene carries the whole path.
    max_wait_ns : int
        Longest wait for a reference or truth sample at a stamp [ns of stamp time].
    """

    def __init__(self, frame_id: str = "odom", wheel_joints: Sequence[str] = DEFAULT_WHEEL_JOINTS,
                 trail_points: int = 4000, trail_spacing_m: float = 0.02, scene_every: int = 10,
                 max_wait_ns: int = 300_000_000) -> None:
        if scene_every < 1:
            raise ValueError(f"scene_every = {scene_every!r} is invalid: allowed >= 1")
        self.frame_id = frame_id
        self.wheel_joints = tuple(wheel_joints)
        self.scene_every = int(scene_every)
        self._trail_args = (int(trail_points), float(trail_spacing_m))
        self._tracking = StampJoiner(angle_index=(2,), max_wait_ns=max_wait_ns)
        self._disturbance = StampJoiner(max_wait_ns=max_wait_ns)
        self.reset()

    def reset(self) -> None:
        """Start afresh (a log played again from its start)."""
        self._tracking.reset()
        self._disturbance.reset()
        self.robot_trail = Trail(*self._trail_args)
        self.reference_trail = Trail(*self._trail_args)
        self._odometry_count = 0

    # -- inputs -------------------------------------------------------------
    def odometry(self, stamp_ns: int, pose: Sequence[float], child_frame_id: str = "base_link") -> list[Output]:
        """Measured pose ``(x, y, phi)`` [m, m, rad] of ``child_frame_id`` in ``odom``."""
        p = PlanarPose(int(stamp_ns), self.frame_id, child_frame_id or "base_link", *map(float, pose[:3]))
        out = [Output(TOPIC_POSE, p.stamp_ns, PoseMessage(p)), Output(TOPIC_TF, p.stamp_ns, TransformMessage(p))]
        self.robot_trail.add(p.x, p.y)
        self._odometry_count += 1
        if (self._odometry_count - 1) % self.scene_every == 0 and len(self.robot_trail.points) >= 2:
            out.append(self.scene(p.stamp_ns))
        return out + self._tracking_errors(self._tracking.add_primary(p.stamp_ns, [p.x, p.y, p.yaw]))

    def reference(self, stamp_ns: int, pose: Sequence[float]) -> list[Output]:
        """Reference pose ``(x, y, phi)`` [m, m, rad] in ``odom``."""
        p = PlanarPose(int(stamp_ns), self.frame_id, REFERENCE_FRAME, *map(float, pose[:3]))
        out = [Output(TOPIC_REFERENCE_POSE, p.stamp_ns, PoseMessage(p)),
               Output(TOPIC_TF, p.stamp_ns, TransformMessage(p))]
        self.reference_trail.add(p.x, p.y)
        return out + self._tracking_errors(self._tracking.add_secondary(p.stamp_ns, [p.x, p.y, p.yaw]))

    def estimate(self, stamp_ns: int, f_hat: Sequence[float]) -> list[Output]:
        """Disturbance estimate ``(f_x, f_y, f_omega)`` [m/s, m/s, rad/s] in ``base_link``."""
        return [self._disturbance_output(j) for j in self._disturbance.add_primary(stamp_ns, f_hat)]

    def truth(self, stamp_ns: int, f: Sequence[float]) -> list[Output]:
        """True disturbance ``(f_x, f_y, f_omega)`` [m/s, m/s, rad/s] in ``base_link`` (simulation)."""
        return [self._disturbance_output(j) for j in self._disturbance.add_secondary(stamp_ns, f)]

    def wheel_speeds(self, stamp_ns: int, names: Sequence[str], velocity: Sequence[float],
                     measured: bool = False) -> list[Output]:
        """Wheel speeds [rad/s] by joint name: commanded (``wheel_commands``) or measured (``joint_states``).

        A message whose names and velocities differ in length is ignored.
        """
        if len(names) != len(velocity) or not len(names):
            return []
        by_name = {str(n): float(v) for n, v in zip(names, velocity)}
        payload: dict[str, Any] = {"timestamp": timestamp(stamp_ns), "velocity": by_name}
        if all(n in by_name for n in self.wheel_joints) and len(self.wheel_joints) == 4:
            w = [by_name[n] for n in self.wheel_joints]
            payload["coupling_residual"] = w[0] + w[1] - w[2] - w[3]
        topic = TOPIC_WHEELS_MEASURED if measured else TOPIC_WHEELS_COMMANDED
        return [Output(topic, int(stamp_ns), payload)]

    def flush(self) -> list[Output]:
        """Everything still waiting for a partner (end of a log)."""
        return (self._tracking_errors(self._tracking.flush())
                + [self._disturbance_output(j) for j in self._disturbance.flush()])

    def scene(self, stamp_ns: int) -> Output:
        """The paths so far as one scene message."""
        return Output(TOPIC_SCENE, int(stamp_ns), TrailMessage(int(stamp_ns), self.frame_id,
                                                                self.robot_trail.array(),
                                                                self.reference_trail.array()))

    # -- outputs ------------------------------------------------------------
    def _tracking_errors(self, joined: list[Joined]) -> list[Output]:
        out = []
        for j in joined:
            if j.secondary is None:
                continue  # no reference before this pose: nothing to compare with
            e = j.secondary - j.primary
            e[2] = wrap_angle(float(e[2]))
            payload = {"timestamp": timestamp(j.stamp_ns), "x": float(e[0]), "y": float(e[1]), "phi": float(e[2]),
                       "distance": float(math.hypot(e[0], e[1])), "reference_match": j.match}
            out.append(Output(TOPIC_TRACKING_ERROR, j.stamp_ns, payload))
        return out

    def _disturbance_output(self, joined: Joined) -> Output:
        payload: dict[str, Any] = {"timestamp": timestamp(joined.stamp_ns), "estimate": _xyw(joined.primary),
                                   "truth_match": joined.match}
        if joined.secondary is not None:
            payload["truth"] = _xyw(joined.secondary)
            payload["error"] = _xyw(joined.secondary - joined.primary)
        return Output(TOPIC_DISTURBANCE, joined.stamp_ns, payload)


# ------------------------------------------------------- message accessors
def stamp_of(msg: Any) -> int:
    """Header stamp [ns] of a stamped message."""
    return stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)


def yaw_of(q: Any) -> float:
    """Yaw [rad] of a quaternion with ``x, y, z, w`` attributes (ZYX convention)."""
    return quaternion_to_yaw(q.x, q.y, q.z, q.w)


def odometry_fields(msg: Any) -> tuple[int, np.ndarray, str]:
    """``(stamp_ns, (x, y, phi), child_frame_id)`` of a nav_msgs/Odometry."""
    p = msg.pose.pose.position
    return stamp_of(msg), np.array([p.x, p.y, yaw_of(msg.pose.pose.orientation)]), str(msg.child_frame_id)


def twist_fields(msg: Any) -> tuple[int, np.ndarray]:
    """``(stamp_ns, (linear.x, linear.y, angular.z))`` of a geometry_msgs/TwistStamped."""
    t = msg.twist
    return stamp_of(msg), np.array([t.linear.x, t.linear.y, t.angular.z])


def joint_velocity_fields(msg: Any) -> tuple[int, list[str], list[float]]:
    """``(stamp_ns, names, velocities)`` of a sensor_msgs/JointState."""
    return stamp_of(msg), [str(n) for n in msg.name], [float(v) for v in msg.velocity]


def feed(view: LiveView, role: str, msg: Any) -> list[Output]:
    """Route one decoded message to the view by its role (see :data:`ROLES`)."""
    if role == "odometry":
        stamp, pose, child = odometry_fields(msg)
        return view.odometry(stamp, pose, child)
    if role == "reference":
        stamp, pose, _ = odometry_fields(msg)
        return view.reference(stamp, pose)
    if role == "estimate":
        return view.estimate(*twist_fields(msg))
    if role == "truth":
        return view.truth(*twist_fields(msg))
    if role in ("wheel_commands", "joint_states"):
        stamp, names, velocity = joint_velocity_fields(msg)
        return view.wheel_speeds(stamp, names, velocity, measured=role == "joint_states")
    raise ValueError(f"unknown role {role!r}")


#: Relative topic name -> (role, ROS type) of the inputs of the view.
ROLES: dict[str, tuple[str, str]] = {
    "odom": ("odometry", "nav_msgs/msg/Odometry"),
    "reference/odom": ("reference", "nav_msgs/msg/Odometry"),
    "disturbance_estimate": ("estimate", "geometry_msgs/msg/TwistStamped"),
    "sim/disturbance": ("truth", "geometry_msgs/msg/TwistStamped"),
    "wheel_commands": ("wheel_commands", "sensor_msgs/msg/JointState"),
    "joint_states": ("joint_states", "sensor_msgs/msg/JointState"),
}


def absolute_topic(relative: str, namespace: str = "") -> str:
    """``/<namespace>/<relative>`` (``/<relative>`` without a namespace)."""
    ns = namespace.strip("/")
    return f"/{ns}/{relative}" if ns else f"/{relative}"


# ------------------------------------------------------ foxglove messages
def to_foxglove(payload: PoseMessage | TransformMessage | TrailMessage) -> Any:
    """The ``foxglove.messages`` object of a typed payload."""
    from foxglove import messages as fm  # the SDK, not rclpy; imported here to keep the module light

    def ts(ns: int) -> Any:
        t = timestamp(ns)
        return fm.Timestamp(t["sec"], t["nsec"])

    def quat(yaw: float) -> Any:
        x, y, z, w = yaw_to_quaternion(yaw)
        return fm.Quaternion(x=x, y=y, z=z, w=w)

    if isinstance(payload, PoseMessage):
        p = payload.pose
        return fm.PoseInFrame(timestamp=ts(p.stamp_ns), frame_id=p.frame_id,
                              pose=fm.Pose(position=fm.Vector3(x=p.x, y=p.y, z=0.0), orientation=quat(p.yaw)))
    if isinstance(payload, TransformMessage):
        p = payload.pose
        return fm.FrameTransform(timestamp=ts(p.stamp_ns), parent_frame_id=p.frame_id,
                                 child_frame_id=p.child_frame_id, translation=fm.Vector3(x=p.x, y=p.y, z=0.0),
                                 rotation=quat(p.yaw))
    if isinstance(payload, TrailMessage):
        def line(points: np.ndarray, rgba: tuple[float, float, float, float]) -> Any:
            return fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, thickness=0.02,
                                    points=[fm.Point3(x=float(x), y=float(y), z=0.0) for x, y in points],
                                    color=fm.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]))

        entities = []
        for entity_id, points, rgba in (("robot_path", payload.robot, (0.12, 0.47, 0.71, 1.0)),
                                        ("reference_path", payload.reference, (1.0, 0.5, 0.05, 1.0))):
            if len(points) >= 2:
                entities.append(fm.SceneEntity(timestamp=ts(payload.stamp_ns), frame_id=payload.frame_id,
                                               id=entity_id, frame_locked=True, lines=[line(points, rgba)]))
        return fm.SceneUpdate(entities=entities)
    raise TypeError(f"not a typed view payload: {type(payload).__name__}")
