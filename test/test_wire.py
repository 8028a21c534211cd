"""Hand-read and hand-written CDR (mwmr_control.nodes.wire) against rclpy's own serialisation.

Known answers: rclpy.serialization is the reference implementation of the
wire format; the encoder must produce its bytes exactly and the readers must
give what the message-object path gives, on random messages of every shape
(strings of any length and script, empty and repeated sequences, non-finite
numbers), and refuse every truncated buffer with MalformedMessage.
"""

from __future__ import annotations

import functools
import math
import random

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Transform, Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from mwmr_control.nodes.conversions import (
    ReferenceTrajectoryWriter,
    make_odometry,
    odometry_sample,
    reference_sample,
)
from mwmr_control.nodes.wire import (
    MalformedMessage,
    ReferenceTrajectoryEncoder,
    odometry_from_cdr,
    reference_from_cdr,
)

STRINGS = ["", "odom", "map", "a", "abc", "base_link_with_a_longer_name", "Zürich-φ", "x" * 37, "od\x00om"]


def _value(rng: random.Random) -> float:
    return rng.choice([rng.uniform(-1e3, 1e3), rng.uniform(-1, 1), 0.0, -0.0, 1e300, math.inf, -math.inf,
                       math.nan, 5e-324])


def _twist(rng: random.Random) -> Twist:
    t = Twist()
    t.linear.x, t.linear.y, t.linear.z = _value(rng), _value(rng), _value(rng)
    t.angular.x, t.angular.y, t.angular.z = _value(rng), _value(rng), _value(rng)
    return t


def random_trajectory(rng: random.Random) -> MultiDOFJointTrajectory:
    msg = MultiDOFJointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = rng.randint(-2**31, 2**31 - 1), rng.randint(0, 999_999_999)
    msg.header.frame_id = rng.choice(STRINGS)
    msg.joint_names = [rng.choice(STRINGS) for _ in range(rng.randint(0, 3))]
    for _ in range(rng.randint(0, 14)):
        point = MultiDOFJointTrajectoryPoint()
        for _ in range(rng.choice([0, 1, 1, 1, 2, 3])):
            tf = Transform()
            tf.translation.x, tf.translation.y, tf.translation.z = _value(rng), _value(rng), _value(rng)
            q = [rng.uniform(-1, 1) for _ in range(4)]
            tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = q
            point.transforms.append(tf)
        point.velocities = [_twist(rng) for _ in range(rng.choice([0, 1, 1, 2]))]
        point.accelerations = [_twist(rng) for _ in range(rng.choice([0, 0, 1, 2]))]
        point.time_from_start = Duration(sec=rng.randint(-5, 5), nanosec=rng.randint(0, 999_999_999))
        msg.points.append(point)
    return msg


def assert_same_reference(a, b) -> None:
    assert a.stamp_ns == b.stamp_ns and a.frame_id == b.frame_id and a.complete == b.complete
    np.testing.assert_array_equal(a.times_s, b.times_s)
    np.testing.assert_array_equal(a.states, b.states)  # NaN == NaN here, and bit-equal otherwise
    np.testing.assert_array_equal(a.quaternion_norms, b.quaternion_norms)


def reference_sample_by_hand(msg: MultiDOFJointTrajectory):
    """The rule written out independently: first transform and velocity per point, yaw unwrapped,
    velocities from the poses when no point has one, incomplete when a point has no transform."""
    from mwmr_control.input_gate import ReferenceSample

    n = len(msg.points)
    times, states, norms = np.empty(n), np.zeros((n, 6)), np.ones(n)
    complete, have_velocity = n > 0, True
    for j, point in enumerate(msg.points):
        times[j] = point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
        if not point.transforms:
            complete = False
            continue
        t, r = point.transforms[0].translation, point.transforms[0].rotation
        states[j, :3] = t.x, t.y, math.atan2(2 * (r.w * r.z + r.x * r.y), 1 - 2 * (r.y * r.y + r.z * r.z))
        norms[j] = math.sqrt(r.x * r.x + r.y * r.y + r.z * r.z + r.w * r.w)
        if point.velocities:
            v = point.velocities[0]
            states[j, 3:] = v.linear.x, v.linear.y, v.angular.z
        else:
            have_velocity = False
    if complete:
        states[:, 2] = np.unwrap(states[:, 2])
        if not have_velocity and n >= 2 and np.all(np.diff(times) > 0):
            states[:, 3:] = np.gradient(states[:, :3], times, axis=0)
    return ReferenceSample(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, msg.header.frame_id, times,
                           states, norms, complete)


def test_reference_reader_equals_the_message_path_on_random_messages():
    rng = random.Random(12)
    for _ in range(400):
        # What a subscriber gets (a string's inner NUL ends it on the wire): rclpy's own round trip.
        msg = deserialize_message(serialize_message(random_trajectory(rng)), MultiDOFJointTrajectory)
        with np.errstate(invalid="ignore"):  # non-finite velocities derived from non-finite poses
            expected = reference_sample_by_hand(msg)
            assert_same_reference(reference_from_cdr(serialize_message(msg)), expected)
            assert_same_reference(reference_sample(msg), expected)


def test_reference_reader_unwraps_the_heading_like_numpy():
    writer = ReferenceTrajectoryWriter(0.1)
    for yaw in (np.linspace(3.0, 3.4, 11), np.linspace(-0.2, 0.2, 11), np.array([-0.0] * 11),
                np.linspace(-3.1, -3.3, 11), np.array([3.1, -3.1, 3.1, -3.1])):
        horizon = np.zeros((len(yaw), 6))
        horizon[:, 2] = yaw
        msg = writer.fill(1, horizon)
        assert_same_reference(reference_from_cdr(serialize_message(msg)), reference_sample_by_hand(msg))


def same_cdr(ours: bytes, theirs: bytes, msg_type) -> None:
    """Equal as messages and in length. (Alignment padding is not compared: rclpy leaves it unset.)"""
    assert len(ours) == len(theirs) and ours[:4] == theirs[:4]
    assert deserialize_message(ours, msg_type) == deserialize_message(theirs, msg_type)


@pytest.mark.parametrize("points", [1, 2, 11, 31])
def test_reference_encoder_writes_what_rclpy_writes(points):
    rng = np.random.default_rng(points)
    encoder = ReferenceTrajectoryEncoder(0.1, "odom", "base_link")
    writer = ReferenceTrajectoryWriter(0.1, "odom", "base_link")
    for stamp_ns in [0, 1, 123_456_789_012, 159_900_000_000, 2**31 * 10**9 - 1]:
        horizon = rng.normal(size=(points, 6)) * [5, 5, 10, 1, 1, 2]
        expected = serialize_message(writer.fill(stamp_ns, horizon))
        same_cdr(ReferenceTrajectoryEncoder(0.1).encode(stamp_ns, horizon), expected, MultiDOFJointTrajectory)
        same_cdr(encoder.encode(stamp_ns, horizon), expected, MultiDOFJointTrajectory)
        # Bit for bit where it matters: every double of the payload, and the stamp.
        np.testing.assert_array_equal(np.frombuffer(encoder.encode(stamp_ns, horizon)[4:], "<u4")[:2],
                                      np.frombuffer(expected[4:12], "<u4"))
        got = reference_from_cdr(encoder.encode(stamp_ns, horizon))
        want = reference_sample(writer.fill(stamp_ns, horizon))
        assert_same_reference(got, want)


def test_reference_encoder_round_trip_and_other_frames():
    encoder = ReferenceTrajectoryEncoder(0.05, "map", "robot_base")
    horizon = np.column_stack([np.linspace(0, 1, 21), np.zeros(21), np.linspace(-3, 3, 21), np.ones((21, 3))])
    data = encoder.encode(7_000_000_001, horizon)
    same_cdr(data, serialize_message(ReferenceTrajectoryWriter(0.05, "map", "robot_base").fill(7_000_000_001, horizon)),
             MultiDOFJointTrajectory)
    sample = reference_from_cdr(data)
    assert sample.stamp_ns == 7_000_000_001 and sample.frame_id == "map" and sample.complete
    np.testing.assert_allclose(sample.times_s, 0.05 * np.arange(21), atol=1e-12)
    np.testing.assert_allclose(sample.states, horizon, atol=1e-12)


def test_truncated_or_lying_buffers_are_refused():
    rng = random.Random(3)
    msg = random_trajectory(rng)
    while len(msg.points) < 3:
        msg = random_trajectory(rng)
    data = serialize_message(msg)
    for cut in range(4, len(data)):
        with pytest.raises(MalformedMessage):
            reference_from_cdr(data[:cut])
    # A sequence length no buffer could hold is refused before anything is allocated.
    huge = bytearray(serialize_message(ReferenceTrajectoryWriter(0.1).fill(0, np.zeros((2, 6)))))
    offset = 4 + 8 + 4 + len(b"odom\x00")  # stamp, frame_id: the joint_names count follows (4-aligned)
    offset += -(offset - 4) % 4
    huge[offset:offset + 4] = (2**32 - 1).to_bytes(4, "little")
    with pytest.raises(MalformedMessage, match="does not fit"):
        reference_from_cdr(bytes(huge))


def test_other_encapsulations_go_to_rclpy():
    data = serialize_message(ReferenceTrajectoryWriter(0.1).fill(5, np.zeros((3, 6))))
    with pytest.raises(MalformedMessage):  # rclpy cannot read garbage either: the same error type
        reference_from_cdr(b"\x00\x07\x00\x00" + b"\xff" * 12)
    assert reference_from_cdr(data).stamp_ns == 5


def test_odometry_reader_equals_the_message_path():
    rng = random.Random(5)
    for _ in range(300):
        msg = make_odometry(rng.randint(0, (2**31 - 1) * 10**9), np.array([_value(rng), _value(rng), rng.uniform(-4, 4)]),
                            np.array([_value(rng), _value(rng), _value(rng)]), rng.choice(STRINGS),
                            rng.choice(STRINGS))
        msg.pose.pose.position.z = _value(rng)
        msg.pose.covariance = [rng.random() for _ in range(36)]
        a, b = odometry_from_cdr(serialize_message(msg)), odometry_sample(deserialize_message(serialize_message(msg),
                                                                                              Odometry))
        assert (a.stamp_ns, a.frame_id, a.child_frame_id) == (b.stamp_ns, b.frame_id, b.child_frame_id)
        np.testing.assert_array_equal([a.x, a.y, a.qx, a.qy, a.qz, a.qw], [b.x, b.y, b.qx, b.qy, b.qz, b.qw])
    data = serialize_message(Odometry())
    for cut in range(4, len(data)):
        with pytest.raises(MalformedMessage):
            odometry_from_cdr(data[:cut])


def test_unwrap_is_numpys_bit_for_bit():
    from mwmr_control.frames import unwrap

    rng = np.random.default_rng(1)
    for _ in range(5000):
        n = int(rng.integers(1, 15))
        angles = rng.normal(size=n) * rng.choice([0.1, 1.0, 3.0, 10.0])
        if rng.random() < 0.1:
            angles[rng.integers(n)] = rng.choice([np.nan, np.inf, -0.0, math.pi])
        with np.errstate(invalid="ignore"):
            ours, numpys = unwrap(angles), np.unwrap(angles)
        assert np.array_equal(ours, numpys, equal_nan=True) and np.array_equal(np.signbit(ours), np.signbit(numpys))


def test_joint_state_reader_equals_the_message_path():
    from sensor_msgs.msg import JointState

    from mwmr_control.nodes.conversions import wheel_sample
    from mwmr_control.nodes.wire import wheel_sample_from_cdr

    rng = random.Random(9)
    for _ in range(300):
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = rng.randint(0, 2**31 - 1), rng.randint(0, 999_999_999)
        msg.header.frame_id = rng.choice(STRINGS)
        n = rng.randint(0, 6)
        msg.name = [rng.choice(STRINGS) for _ in range(n)]
        msg.position = [_value(rng) for _ in range(rng.choice([0, n, n, n + 1]))]
        msg.velocity = [_value(rng) for _ in range(rng.choice([0, n, n, max(0, n - 1)]))]
        msg.effort = [_value(rng) for _ in range(rng.choice([0, n]))]
        a, b = wheel_sample_from_cdr(serialize_message(msg)), wheel_sample(deserialize_message(serialize_message(msg),
                                                                                               JointState))
        assert a.stamp_ns == b.stamp_ns and list(a.names) == list(b.names)
        np.testing.assert_array_equal(a.velocity, b.velocity)
        np.testing.assert_array_equal(a.position, b.position)
    # rclpy pads the buffer's end (seen: 4 to 12 bytes): every cut before the last field's end is refused.
    data = serialize_message(msg)

    def parses(cut: int) -> bool:
        try:
            wheel_sample_from_cdr(data[:cut])
        except MalformedMessage:
            return False
        return True

    whole = [cut for cut in range(4, len(data) + 1) if parses(cut)]
    assert whole == list(range(whole[0], len(data) + 1)) and len(data) - whole[0] < 16


def test_estimate_reader_equals_the_message_path():
    from geometry_msgs.msg import TwistStamped

    from mwmr_control.nodes.conversions import estimate_sample, make_twist_stamped
    from mwmr_control.nodes.wire import estimate_from_cdr

    rng = random.Random(11)
    for _ in range(300):
        msg = make_twist_stamped(rng.randint(0, (2**31 - 1) * 10**9), np.array([_value(rng) for _ in range(3)]),
                                 rng.choice(STRINGS))
        msg.twist.linear.z, msg.twist.angular.x, msg.twist.angular.y = _value(rng), _value(rng), _value(rng)
        a, b = estimate_from_cdr(serialize_message(msg)), estimate_sample(deserialize_message(serialize_message(msg),
                                                                                              TwistStamped))
        assert (a.stamp_ns, a.frame_id) == (b.stamp_ns, b.frame_id)
        np.testing.assert_array_equal(a.vector, b.vector)
    data = serialize_message(msg)
    for cut in range(4, len(data)):
        with pytest.raises(MalformedMessage):
            estimate_from_cdr(data[:cut])


def test_strings_read_as_rclpy_reads_them():
    """Invalid UTF-8 (replaced), no terminating NUL (accepted), an inner NUL (cut there): as rclpy does."""
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import JointState

    from mwmr_control.nodes.conversions import estimate_sample, make_twist_stamped, wheel_sample
    from mwmr_control.nodes.wire import estimate_from_cdr, wheel_sample_from_cdr

    cases = [
        (make_odometry(5, np.ones(3), np.ones(3), "odom", "base"), Odometry, odometry_from_cdr, odometry_sample,
         lambda s: (s.stamp_ns, s.frame_id, s.child_frame_id)),
        (make_twist_stamped(5, np.ones(3), "base"), TwistStamped, estimate_from_cdr, estimate_sample,
         lambda s: (s.stamp_ns, s.frame_id)),
        (ReferenceTrajectoryWriter(0.1, "odom", "base").fill(5, np.zeros((2, 6))), MultiDOFJointTrajectory,
         reference_from_cdr, reference_sample, lambda s: (s.stamp_ns, s.frame_id, s.complete)),
    ]
    joints = JointState(name=["wheel_a", "wheel_b"], velocity=[1.0, 2.0])
    joints.header.frame_id = "base"
    cases.append((joints, JointState, wheel_sample_from_cdr, wheel_sample, lambda s: (s.stamp_ns, list(s.names))))
    for msg, msg_type, ours, theirs, key in cases:
        data = serialize_message(msg)
        first = data.index(b"\x00", 12 + 4) if msg_type is not JointState else data.index(b"wheel_a") + 7
        start = 16 if msg_type is not JointState else data.index(b"wheel_a")
        for patch in ({start: 0xFF}, {first: ord("x")}, {start + 1: 0}):  # bad UTF-8, no NUL, an inner NUL
            patched = bytearray(data)
            for at, value in patch.items():
                patched[at] = value
            expected = theirs(deserialize_message(bytes(patched), msg_type))
            assert key(ours(bytes(patched))) == key(expected), (msg_type.__name__, patch)


@functools.lru_cache(maxsize=1)
def _rosbags_types():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def same_fields(encoder, ours: bytes, theirs: bytes, msg_type) -> None:
    """Every field equal (compared as text, so NaN equals NaN), and every double the encoder writes bit for bit.

    (Alignment padding is not compared: rclpy leaves it unset. The length is the wire's, checked by rosbags'
    size-checking reader: rclpy's serialize_message returns a longer buffer, sized by an upper bound.)
    """
    assert len(ours) <= len(theirs) and ours[:4] == theirs[:4]
    _rosbags_types().deserialize_cdr(ours, msg_type.__module__.split(".")[0] + "/msg/" + msg_type.__name__)
    assert repr(deserialize_message(ours, msg_type)) == repr(deserialize_message(theirs, msg_type))
    assert ours[4:12] == theirs[4:12]  # the stamp
    for fmt, offset, _first, _last in encoder._runs:
        assert ours[offset:offset + fmt.size] == theirs[offset:offset + fmt.size]


def test_odometry_encoder_writes_what_rclpy_writes():
    from mwmr_control.nodes.conversions import OdometryWriter
    from mwmr_control.nodes.wire import OdometryEncoder

    rng = random.Random(11)
    for frame, child in [("odom", "base_link"), ("map", "robot_base"), ("", "x" * 37), ("Zürich-φ", "")]:
        encoder, writer = OdometryEncoder(frame, child), OdometryWriter(frame, child)
        for stamp_ns in [0, 1, 123_456_789_012, 2**31 * 10**9 - 1, *(rng.randint(0, 2**31 * 10**9 - 1)
                                                                    for _ in range(50))]:
            pose = np.array([_value(rng), _value(rng), rng.choice([rng.uniform(-10, 10), math.nan])])
            twist = np.array([_value(rng), _value(rng), _value(rng)])
            ours, theirs = encoder.encode(stamp_ns, pose, twist), serialize_message(writer.fill(stamp_ns, pose, twist))
            same_fields(encoder, ours, theirs, Odometry)
            sample = odometry_from_cdr(ours)
            assert (sample.stamp_ns, sample.frame_id, sample.child_frame_id) == (stamp_ns, frame, child)


def test_joint_state_encoder_writes_what_rclpy_writes():
    from sensor_msgs.msg import JointState

    from mwmr_control.nodes.conversions import JointStateWriter
    from mwmr_control.nodes.wire import JointStateEncoder, wheel_sample_from_cdr

    rng = random.Random(13)
    names = ["front_left_wheel_joint", "front_right_wheel_joint", "rear_left_wheel_joint", "rl"]
    for fields in [("velocity",), ("effort",), ("position", "velocity"), ("position", "velocity", "effort")]:
        encoder = JointStateEncoder(names, fields)
        for _ in range(50):
            stamp_ns = rng.randint(0, 2**31 * 10**9 - 1)
            arrays = [np.array([_value(rng) for _ in names]) for _ in fields]
            msg = JointState(name=names, **{f: a.tolist() for f, a in zip(fields, arrays)})
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
            ours, theirs = encoder.encode(stamp_ns, *arrays), serialize_message(msg)
            same_fields(encoder, ours, theirs, JointState)
            if len(fields) == 1:  # the MPC's command and torque: the writer's message
                same_fields(encoder, ours, serialize_message(JointStateWriter(names, fields[0]).fill(stamp_ns, arrays[0])),
                            JointState)
            sample = wheel_sample_from_cdr(ours)
            assert sample.stamp_ns == stamp_ns and list(sample.names) == names
    with pytest.raises(ValueError, match="expected 2 arrays of 4 values"):
        JointStateEncoder(names, ("position", "velocity")).encode(0, np.zeros(4))
    with pytest.raises(ValueError, match="expected 1 arrays of 4 values"):
        JointStateEncoder(names, ("velocity",)).encode(0, np.zeros(3))
