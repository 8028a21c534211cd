"""The control loop's hot-path messages straight from and to their CDR bytes.

Why: rclpy turns a serialized message into Python objects field by field.
For the reference horizon (an 11-point ``MultiDOFJointTrajectory``, ~1.5 kB)
that costs ~0.2 ms in the MPC and ~0.1 ms to build and serialise in the
reference node, every control period and on the lockstep loop's critical
path (benchmarks/bench_latency.py --lockstep, README "Speed"). Here the MPC
subscribes raw (``raw=True``) and reads the numbers it needs with
:mod:`struct`, and the messages of fixed layout on the loop's path (the
reference horizon, the plant's odometry and joint states, the MPC's wheel
command) are written into a template and published as bytes: in real time,
right after a 100 ms sleep, building and converting an rclpy message costs
0.2-0.5 ms of cold CPU per publish (benchmarks/bench_latency.py).

The format is OMG CDR version 1 ("XCDR1", plain types), what rmw_fastrtps and
rmw_cyclonedds put on the wire: a 4-byte encapsulation header (``00 01`` =
little endian, two option bytes), then every primitive aligned to its own
size counted from the end of that header, sequences and strings as a
``uint32`` count first (strings count their terminating NUL). Any other
encapsulation (big endian, XCDR2) is handed to rclpy's own deserialiser, so
every publisher is understood. Both directions are checked
against ``rclpy.serialization`` in ``test/test_wire.py``, byte for byte and
on random messages.

A message that does not parse raises :class:`MalformedMessage` (a
``ValueError``); the nodes count it under the input's ``*_malformed`` reason
and drop it, as an input the gate refuses (the MPC brakes on malformed
odometry, as on rejected odometry). Strings are read as rclpy reads them: up
to the first NUL, invalid UTF-8 replaced.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from mwmr_control.frames import NS_PER_S, split_stamp
from mwmr_control.input_gate import (
    EstimateSample,
    OdometrySample,
    ReferenceSample,
    WheelSample,
    build_reference_sample,
)

#: Encapsulation header bytes: CDR version 1, little endian.
CDR_LE = b"\x00\x01"
_HEADER = 4
# Smallest wire size of one MultiDOFJointTrajectoryPoint (three empty sequences and a Duration) [bytes]:
# a claimed point count is checked against it before anything is allocated.
_MIN_POINT_BYTES = 3 * 4 + 8


class MalformedMessage(ValueError):
    """The bytes are not a valid CDR encoding of the expected message type."""


class _Structs:
    """Precompiled little-endian :class:`struct.Struct` objects."""

    u32 = struct.Struct("<I")
    time = struct.Struct("<iI")
    seven_doubles = struct.Struct("<7d")  # Transform (translation, rotation) and Pose (position, orientation)
    twist = struct.Struct("<6d")


_LE = _Structs()
# One MultiDOFJointTrajectoryPoint with exactly one transform, one velocity and no acceleration, by where it
# starts modulo 8 (its doubles are 8-aligned): count, Transform, count, Twist, count, Duration.
_POINT_1_1_0 = {0: struct.Struct("<I4x7dI4x6dIiI"), 4: struct.Struct("<I7dI4x6dIiI")}


class _Reader:
    """A cursor over one CDR1 buffer (alignment counted after the encapsulation header)."""

    __slots__ = ("data", "pos", "s")

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = _HEADER
        self.s = _LE

    def align(self, size: int) -> None:
        self.pos += -(self.pos - _HEADER) % size

    def unpack(self, fmt: struct.Struct, align: int) -> tuple:
        self.align(align)
        try:
            values = fmt.unpack_from(self.data, self.pos)
        except struct.error as exc:
            raise MalformedMessage(f"message ends early at byte {self.pos} of {len(self.data)}") from exc
        self.pos += fmt.size
        return values

    def count(self, min_item_bytes: int) -> int:
        """A sequence length, refused when the rest of the buffer cannot hold that many items."""
        (n,) = self.unpack(self.s.u32, 4)
        if n * min_item_bytes > len(self.data) - self.pos:
            raise MalformedMessage(f"sequence of {n} items does not fit in the {len(self.data) - self.pos} "
                                   "bytes left")
        return n

    def string(self) -> str:
        """A ``string`` as rclpy reads it: up to its first NUL (the terminator, when present), bad UTF-8
        replaced by U+FFFD."""
        n = self.count(1)
        raw = self.data[self.pos:self.pos + n]
        self.pos += n
        return raw.split(b"\0", 1)[0].decode("utf-8", "replace")

    def skip_string(self) -> None:
        """A ``string`` nobody reads (bounds checked, not decoded)."""
        n = self.count(1)  # (not ``self.pos += self.count(1)``: count moves pos first)
        self.pos += n

    def doubles(self) -> list[float]:
        """A ``float64[]`` sequence."""
        n = self.count(8)
        if not n:
            return []
        self.align(8)
        try:
            values = struct.unpack_from(f"<{n}d", self.data, self.pos)
        except struct.error as exc:
            raise MalformedMessage(f"message ends early at byte {self.pos} of {len(self.data)}") from exc
        self.pos += 8 * n
        return list(values)

    def skip(self, nbytes: int, align: int) -> None:
        self.align(align)
        self.pos += nbytes
        if self.pos > len(self.data):
            raise MalformedMessage(f"message ends early: needs {self.pos} bytes, has {len(self.data)}")


def header_stamp(data: bytes) -> int | None:
    """``header.stamp`` [ns] of a message that starts with a ``std_msgs/Header``, or None when unreadable.

    Reads only the first 8 payload bytes: for answering a malformed sample by its stamp.
    """
    if not is_cdr1_le(data) or len(data) < _HEADER + 8:
        return None
    sec, nanosec = _LE.time.unpack_from(data, _HEADER)
    return sec * NS_PER_S + nanosec


def is_cdr1_le(data: bytes) -> bool:
    """True for a little-endian XCDR1 buffer, which this module reads itself (others go to rclpy)."""
    return len(data) >= _HEADER and data[:2] == CDR_LE


# ------------------------------------------------------------------ reference
def reference_from_cdr(data: bytes) -> ReferenceSample:
    """A serialized ``trajectory_msgs/MultiDOFJointTrajectory`` as the gate's reference sample.

    Reads the first transform and velocity of every point, as
    :func:`mwmr_control.nodes.conversions.reference_sample` does from the message.
    """
    if not is_cdr1_le(data):
        return _via_rclpy(data, MultiDOFJointTrajectory, "reference_sample")
    r = _Reader(data)
    s = r.s
    sec, nanosec = r.unpack(s.time, 4)
    frame_id = r.string()
    for _ in range(r.count(4)):  # joint_names: not used
        r.skip_string()
    n = r.count(_MIN_POINT_BYTES)
    times: list[float] = []
    transforms: list[tuple[float, ...] | None] = []
    velocities: list[tuple[float, float, float] | None] = []
    data = r.data
    for _ in range(n):
        # The usual point (one transform, one velocity, no acceleration) in one unpack; anything else below.
        fast = _POINT_1_1_0[(r.pos - _HEADER) % 8]
        if r.pos + fast.size <= len(data):
            v = fast.unpack_from(data, r.pos)
            if v[0] == 1 and v[8] == 1 and v[15] == 0:
                transforms.append((v[1], v[2], v[4], v[5], v[6], v[7]))
                velocities.append((v[9], v[10], v[14]))
                times.append(v[16] + v[17] * 1e-9)
                r.pos += fast.size
                continue
        k = r.count(56)
        first: tuple[float, ...] | None = None
        for i in range(k):
            tx, ty, _tz, qx, qy, qz, qw = r.unpack(s.seven_doubles, 8)
            if i == 0:
                first = (tx, ty, qx, qy, qz, qw)
        transforms.append(first)
        k = r.count(48)
        velocity = None
        for i in range(k):
            vx, vy, _vz, _wx, _wy, wz = r.unpack(s.twist, 8)
            if i == 0:
                velocity = (vx, vy, wz)
        velocities.append(velocity)
        k = r.count(48)
        if k:
            r.skip(48 * k, 8)  # accelerations: not used
        d_sec, d_nanosec = r.unpack(s.time, 4)
        times.append(d_sec + d_nanosec * 1e-9)
    return build_reference_sample(sec * NS_PER_S + nanosec, frame_id, times, transforms, velocities)


def _via_rclpy(data: bytes, msg_type: Any, converter: str) -> Any:
    """An encoding this module does not read: rclpy's deserialiser, then the message path's converter.

    ``converter`` names the function of :mod:`mwmr_control.nodes.conversions` (imported here:
    conversions imports this module).
    """
    from mwmr_control.nodes import conversions

    try:
        msg = deserialize_message(data, msg_type)
    except Exception as exc:  # noqa: BLE001 - rclpy raises plain RuntimeErrors here
        raise MalformedMessage(f"cannot deserialize a {msg_type.__name__}: {exc}") from exc
    return getattr(conversions, converter)(msg)


class ReferenceTrajectoryEncoder:
    """Writes the reference node's horizon as CDR bytes into a fixed template.

    The message has the layout of
    :class:`mwmr_control.nodes.conversions.ReferenceTrajectoryWriter` (one
    joint, one transform and one velocity per point, no accelerations,
    ``time_from_start = j T``), so for a given point count every float sits at
    a fixed offset. The template is serialised once by rclpy; each call copies
    it and writes the stamp and the 13 doubles of every point with one numpy
    assignment. The bytes equal rclpy's serialisation of the writer's message
    (``test/test_wire.py``).

    Parameters
    ----------
    sample_time_s : float
        T [s], the spacing of the points.
    frame_id, joint : str
        Header frame (REP-105 ``odom``) and the joint name.
    """

    def __init__(self, sample_time_s: float, frame_id: str = "odom", joint: str = "base_link") -> None:
        self.sample_time_s = sample_time_s
        self.frame_id = frame_id
        self.joint = joint
        self._layouts: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _layout(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The template (uint8) for ``n`` points and the float64 index of each point's 13 doubles."""
        if n not in self._layouts:
            from mwmr_control.nodes.conversions import ReferenceTrajectoryWriter  # (it imports this module)

            def set_markers(msg: MultiDOFJointTrajectory, markers: list[float]) -> None:
                for j, point in enumerate(msg.points):
                    row = markers[13 * j:13 * (j + 1)]
                    tf, vel = point.transforms[0], point.velocities[0]
                    (tf.translation.x, tf.translation.y, tf.translation.z, tf.rotation.x, tf.rotation.y,
                     tf.rotation.z, tf.rotation.w) = row[:7]
                    (vel.linear.x, vel.linear.y, vel.linear.z, vel.angular.x, vel.angular.y,
                     vel.angular.z) = row[7:]

            writer = ReferenceTrajectoryWriter(self.sample_time_s, self.frame_id, self.joint)
            raw, offsets = _marker_template(writer.fill(0, np.zeros((n, 6))), set_markers, 13 * n)
            index = (np.array(offsets, dtype=np.intp) - _HEADER) // 8
            self._layouts[n] = (np.frombuffer(raw, dtype=np.uint8).copy(), index)
        return self._layouts[n]

    def encode(self, stamp_ns: int, horizon: np.ndarray) -> bytes:
        """CDR bytes of the horizon (N, 6) = ``[x, y, phi, vx, vy, wz]`` per row, stamped ``stamp_ns``."""
        states = np.asarray(horizon, dtype=float)
        n = len(states)
        template, index = self._layout(n)
        buf = template.copy()
        sec, nanosec = split_stamp(stamp_ns)
        _LE.time.pack_into(buf, _HEADER, sec, nanosec)
        values = np.zeros((n, 13))
        values[:, 0:2] = states[:, 0:2]
        # math.sin/cos per point, exactly as yaw_to_quaternion: the bytes equal the message path's.
        half = (0.5 * states[:, 2]).tolist()
        values[:, 5] = [math.sin(h) for h in half]
        values[:, 6] = [math.cos(h) for h in half]
        values[:, 7:9] = states[:, 3:5]
        values[:, 12] = states[:, 5]
        doubles = buf[_HEADER:_HEADER + (len(buf) - _HEADER) // 8 * 8].view("<f8")
        doubles[index] = values.ravel()
        return buf.tobytes()



# --------------------------------------------------------------- templates
def _marker_template(msg: Any, set_markers: Any, count: int) -> tuple[bytes, list[int]]:
    """rclpy's serialisation of ``msg`` and the byte offset of each of ``count`` doubles in it.

    ``set_markers(msg, markers)`` writes ``count`` distinct marker values
    into the fields an encoder fills later; their positions in the bytes are
    those fields' offsets (every double is 8-aligned after the 4-byte
    encapsulation header). The returned bytes are the template with zeros in
    those fields' place.
    """
    zero = serialize_message(msg)
    length = _wire_length(zero, type(msg))
    markers = (np.arange(1, count + 1, dtype=float) * math.pi * 1e-300).tolist()
    set_markers(msg, markers)
    raw = serialize_message(msg)
    if raw[:2] != CDR_LE or _wire_length(raw, type(msg)) != length:
        raise RuntimeError(f"rclpy serialised with encapsulation {raw[:4]!r} (expected XCDR1 LE) or the markers "
                           "changed the layout")
    payload = np.frombuffer(raw[_HEADER:_HEADER + (length - _HEADER) // 8 * 8], dtype="<f8").tolist()
    where: dict[float, list[int]] = {}
    for i, value in enumerate(payload):
        where.setdefault(value, []).append(_HEADER + 8 * i)
    if any(len(where.get(v, ())) != 1 for v in markers):
        raise RuntimeError(f"{type(msg).__name__} template: a marker double is missing or repeated")
    return zero[:length], [where[v][0] for v in markers]


def _wire_length(raw: bytes, msg_type: Any) -> int:
    """The length of ``raw`` as a publisher puts it on the wire: up to the end of its last field.

    ``serialize_message`` returns a buffer sized by an upper bound (a
    JointState of 4 wheels: 132 bytes, on the wire 120); readers that check
    the size, such as rosbags, refuse the longer one. The end is the shortest
    prefix rclpy can deserialise (a payload that ends 4-aligned, as every
    message written here does: no end padding to declare in the options).
    """
    def parses(n: int) -> bool:
        try:
            deserialize_message(raw[:n], msg_type)
        except Exception:  # noqa: BLE001 - rclpy raises a bare RuntimeError/Exception on a short buffer
            return False
        return True

    lo, hi = _HEADER, len(raw)  # parses(hi) is True, and parses is monotonic in n
    while lo < hi:
        mid = (lo + hi) // 2
        if parses(mid):
            hi = mid
        else:
            lo = mid + 1
    if (hi - _HEADER) % 4:
        raise RuntimeError(f"{msg_type.__name__}: a payload of {hi - _HEADER} bytes needs end padding, not written here")
    return hi


class _FixedLayoutEncoder:
    """CDR bytes of one message type whose strings never change: a template, the stamp, some doubles.

    The template is rclpy's own serialisation; :meth:`_encode` copies it and
    writes the stamp (the first 8 payload bytes: every message here starts
    with a ``std_msgs/Header``) and the doubles, one ``struct`` call per run
    of adjacent doubles. No rclpy message is built: on the real-time path a
    publish of these bytes costs ~4 us against ~20-45 us for the message
    (``Publisher.publish`` takes serialized bytes as they are).
    """

    def __init__(self, msg: Any, set_markers: Any, count: int) -> None:
        raw, offsets = _marker_template(msg, set_markers, count)
        self._template = raw
        # Runs of adjacent doubles, in marker order: (struct for the run, its offset, first, last value index).
        self._runs: list[tuple[struct.Struct, int, int, int]] = []
        start = 0
        for i in range(1, count + 1):
            if i == count or offsets[i] != offsets[i - 1] + 8:
                self._runs.append((struct.Struct(f"<{i - start}d"), offsets[start], start, i))
                start = i

    def _encode(self, stamp_ns: int, values: Any) -> bytes:
        buf = bytearray(self._template)
        sec, nanosec = split_stamp(stamp_ns)
        _LE.time.pack_into(buf, _HEADER, sec, nanosec)
        for fmt, offset, first, last in self._runs:
            fmt.pack_into(buf, offset, *values[first:last])
        return bytes(buf)


class OdometryEncoder(_FixedLayoutEncoder):
    """A planar ``nav_msgs/Odometry`` as CDR bytes, equal to rclpy's serialisation of
    :class:`mwmr_control.nodes.conversions.OdometryWriter`'s message (``test/test_wire.py``).

    Parameters
    ----------
    frame_id, child_frame_id : str
        The pose's frame (REP-105 ``odom``) and the body frame of the twist (``base_link``).
    """

    def __init__(self, frame_id: str = "odom", child_frame_id: str = "base_link") -> None:
        from mwmr_control.nodes.conversions import OdometryWriter  # (it imports this module)

        def set_markers(msg: Odometry, v: list[float]) -> None:
            p, o, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
            p.x, p.y, o.z, o.w, t.linear.x, t.linear.y, t.angular.z = v

        super().__init__(OdometryWriter(frame_id, child_frame_id).fill(0, np.zeros(3), np.zeros(3)), set_markers, 7)

    def encode(self, stamp_ns: int, pose: Any, twist_body: Any) -> bytes:
        """Pose ``(x [m], y [m], phi [rad])`` in ``frame_id``, twist ``(vx, vy [m/s], wz [rad/s])`` in the body frame."""
        half = 0.5 * float(pose[2])  # as frames.yaw_to_quaternion: the bytes equal the message path's
        return self._encode(stamp_ns, (float(pose[0]), float(pose[1]), math.sin(half), math.cos(half),
                                       float(twist_body[0]), float(twist_body[1]), float(twist_body[2])))


class JointStateEncoder(_FixedLayoutEncoder):
    """A ``sensor_msgs/JointState`` with fixed joint names as CDR bytes, equal to rclpy's serialisation.

    Parameters
    ----------
    names : sequence of str
        Joint names, in the order of the values.
    fields : sequence of {"position", "velocity", "effort"}
        The arrays :meth:`encode` fills, in this order [rad, rad/s, N m]; the others stay empty.
    """

    def __init__(self, names: Any, fields: Any) -> None:
        self.names, self.fields = list(names), tuple(fields)
        n = len(self.names)
        msg = JointState(name=self.names)
        for field in self.fields:
            setattr(msg, field, [0.0] * n)

        def set_markers(m: JointState, v: list[float]) -> None:
            for i, field in enumerate(self.fields):
                setattr(m, field, v[i * n:(i + 1) * n])

        super().__init__(msg, set_markers, n * len(self.fields))
        self._n = n

    def encode(self, stamp_ns: int, *arrays: Any) -> bytes:
        """One array of ``len(names)`` values per field, stamped ``stamp_ns``."""
        if len(arrays) != len(self.fields) or any(len(a) != self._n for a in arrays):
            raise ValueError(f"expected {len(self.fields)} arrays of {self._n} values ({', '.join(self.fields)})")
        values: list[float] = []
        for a in arrays:
            values.extend(map(float, a))
        return self._encode(stamp_ns, values)

# ------------------------------------------------------------------- odometry
def odometry_from_cdr(data: bytes) -> OdometrySample:
    """A serialized ``nav_msgs/Odometry`` as the gate's odometry sample (pose only; length checked)."""
    if not is_cdr1_le(data):
        return _via_rclpy(data, Odometry, "odometry_sample")
    r = _Reader(data)
    sec, nanosec = r.unpack(r.s.time, 4)
    frame_id = r.string()
    child_frame_id = r.string()
    x, y, _z, qx, qy, qz, qw = r.unpack(r.s.seven_doubles, 8)
    r.skip(8 * (36 + 6 + 36), 8)  # pose covariance, twist, twist covariance: present, not used
    return OdometrySample(sec * NS_PER_S + nanosec, frame_id, child_frame_id, x, y, qx, qy, qz, qw)


# ---------------------------------------------------------------------- wheels
def wheel_sample_from_cdr(data: bytes) -> WheelSample:
    """A serialized ``sensor_msgs/JointState`` as the gate's wheel sample (names, velocities, positions).

    Efforts are skipped (their length is checked); ``header.frame_id`` is not used.
    """
    if not is_cdr1_le(data):
        return _via_rclpy(data, JointState, "wheel_sample")
    r = _Reader(data)
    sec, nanosec = r.unpack(r.s.time, 4)
    r.skip_string()  # frame_id: not used
    names = [r.string() for _ in range(r.count(4))]
    position = r.doubles()
    velocity = r.doubles()
    r.doubles()  # effort
    return WheelSample(sec * NS_PER_S + nanosec, names, velocity, position)


# ------------------------------------------------------------------- estimate
def estimate_from_cdr(data: bytes) -> EstimateSample:
    """A serialized ``geometry_msgs/TwistStamped`` (the disturbance estimate) as the gate's estimate sample."""
    if not is_cdr1_le(data):
        return _via_rclpy(data, TwistStamped, "estimate_sample")
    r = _Reader(data)
    sec, nanosec = r.unpack(r.s.time, 4)
    frame_id = r.string()
    fx, fy, _fz, _wx, _wy, fw = r.unpack(r.s.twist, 8)
    return EstimateSample(sec * NS_PER_S + nanosec, frame_id, np.array([fx, fy, fw]))
