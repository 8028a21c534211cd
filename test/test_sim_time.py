"""Real-time mode on sim time (Gazebo, or `mwmr replay --clock`): ROS-clock timers follow /clock.

rclpy's experimental EventsExecutor fires ROS-clock timers wrongly under sim time, so a node with
such a timer and ``use_sim_time`` spins the SingleThreadedExecutor (mwmr_control.nodes.runtime).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from conftest import next_domain_id

pytest.importorskip("rclpy")

from mwmr_control.nodes.conversions import contract_qos, stamp_to_ns  # noqa: E402


@pytest.mark.parametrize("wall_per_step_s", [0.01, 0.0005], ids=["real_time", "20x_faster"])
def test_reference_node_on_sim_time_publishes_every_period_of_clock_time(node_processes, probe_factory,
                                                                        wall_per_step_s):
    from rosgraph_msgs.msg import Clock
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    domain = next_domain_id()
    node_processes("mwmr_control.nodes.reference_node", "-p", "use_sim_time:=true", "-p", "start_subscribers:=0",
                   domain_id=domain)
    probe = probe_factory(domain)
    clock_pub = probe.node.create_publisher(Clock, "/clock", 10)
    stamps: list[int] = []
    probe.node.create_subscription(MultiDOFJointTrajectory, "reference/trajectory",
                                   lambda msg: stamps.append(stamp_to_ns(msg.header.stamp)), contract_qos(False))
    assert probe.spin_until(lambda: clock_pub.get_subscription_count() >= 1, 30.0)
    sim_ns = 1_000_000_000
    # /clock in 10 ms steps, at real time or 20x faster (a simulator or a replay running fast), until 40
    # horizons have come.
    deadline = time.monotonic() + 60.0
    while len(stamps) < 40 and time.monotonic() < deadline:
        sim_ns += 10_000_000
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(sim_ns, 1_000_000_000)
        clock_pub.publish(msg)
        probe.spin_for(wall_per_step_s)
    assert len(stamps) >= 40, len(stamps)
    spacing_ms = np.diff(np.array(stamps[5:])) / 1e6  # after start-up
    assert np.median(spacing_ms) == pytest.approx(100.0, abs=1.0), spacing_ms
    assert spacing_ms.min() >= 90.0, spacing_ms  # never faster than T of /clock time
    # Stamps are sim time, not wall time.
    assert stamps[-1] <= sim_ns
