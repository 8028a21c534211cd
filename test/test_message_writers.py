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
