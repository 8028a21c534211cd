"""A reused in-place message writer produces exactly the messages of a fresh one, over calls and lengths."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from mwmr_control.nodes.conversions import (  # noqa: E402
    ReferenceTrajectoryWriter,
    make_reference_trajectory,
    reference_sample,
)


def test_reference_writer_equals_constructor_bytes_over_calls_and_lengths():
    rng = np.random.default_rng(7)
    writer = ReferenceTrajectoryWriter(0.1, "odom")
    for length in (11, 11, 3, 16, 11, 1):  # reuse, shrink and grow the one message
        horizon = rng.normal(size=(length, 6)) * [3.0, 3.0, 4.0, 1.0, 1.0, 2.0]
        stamp_ns = int(rng.integers(0, 2**40))
        written = writer.fill(stamp_ns, horizon)
        expected = make_reference_trajectory(stamp_ns, horizon, 0.1, "odom")
        # Field by field, after a round trip through CDR (padding bytes are not deterministic).
        assert deserialize_message(serialize_message(written), MultiDOFJointTrajectory) == expected
        sample = reference_sample(written)
        assert sample.complete and sample.stamp_ns == stamp_ns
        np.testing.assert_allclose(sample.times_s, 0.1 * np.arange(length), atol=1e-12)
        np.testing.assert_array_equal(sample.states[:, [0, 1, 3, 4, 5]], horizon[:, [0, 1, 3, 4, 5]])


def test_joint_state_writer_equals_make_joint_state_over_calls():
    from sensor_msgs.msg import JointState

    from mwmr_control.nodes.conversions import JointStateWriter, make_joint_state

    names = ["fl", "fr", "rl", "rr"]
    rng = np.random.default_rng(3)
    for field in ("velocity", "effort"):
        writer = JointStateWriter(names, field)
        for _ in range(5):
            stamp_ns, values = int(rng.integers(0, 2**40)), rng.normal(size=4)
            written = writer.fill(stamp_ns, values)
            expected = make_joint_state(stamp_ns, names, **{field: values})
            assert deserialize_message(serialize_message(written), JointState) == expected


def test_diagnostics_writer_equals_make_diagnostics_over_calls():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from mwmr_control.nodes.conversions import DiagnosticsWriter, make_diagnostics, ns_to_stamp
    from mwmr_control.nodes.mpc_node import STEP_STATUS_KEYS

    writer = DiagnosticsWriter("mpc_node: step", STEP_STATUS_KEYS, "base_7")
    for k, (reason, level) in enumerate([("ok", DiagnosticStatus.OK), ("odom_stale", DiagnosticStatus.ERROR),
                                         ("uncompensated", DiagnosticStatus.WARN)]):
        values = (k * 10**8, reason, "solved", 0.0123 * k, 0.08, 12 + k, "on", 1.0, 0.5 / (k + 1))
        written = writer.fill(k * 10**8, level, f"message {k}", values)
        expected = make_diagnostics(ns_to_stamp(k * 10**8), "mpc_node: step", level, f"message {k}",
                                    dict(zip(STEP_STATUS_KEYS, values)), "base_7")
        assert deserialize_message(serialize_message(written), DiagnosticArray) == expected
    with pytest.raises(ValueError):
        writer.fill(0, DiagnosticStatus.OK, "too few values", (1, 2))


def test_twist_stamped_writer_equals_make_twist_stamped_over_calls():
    from geometry_msgs.msg import TwistStamped

    from mwmr_control.nodes.conversions import TwistStampedWriter, make_twist_stamped

    writer = TwistStampedWriter("base_footprint")
    rng = np.random.default_rng(4)
    for _ in range(5):
        stamp_ns, vector = int(rng.integers(0, 2**40)), rng.normal(size=3)
        written = writer.fill(stamp_ns, vector)
        assert deserialize_message(serialize_message(written), TwistStamped) == make_twist_stamped(
            stamp_ns, vector, "base_footprint")


def test_odometry_writer_equals_make_odometry_over_calls():
    from nav_msgs.msg import Odometry

    from mwmr_control.nodes.conversions import OdometryWriter, make_odometry

    writer = OdometryWriter()
    rng = np.random.default_rng(5)
    for _ in range(5):
        stamp_ns, pose, twist = int(rng.integers(0, 2**40)), rng.normal(size=3) * 3, rng.normal(size=3)
        written = writer.fill(stamp_ns, pose, twist)
        assert deserialize_message(serialize_message(written), Odometry) == make_odometry(stamp_ns, pose, twist)
