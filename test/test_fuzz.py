"""Fuzz: 10,000+ malformed messages on every input topic of a running mpc_node and observer_node.

NaN, inf, huge and subnormal floats, random stamps and frames, empty and
oversized arrays, duplicate joint names, random emergency stops — while the
clean world keeps publishing. Over the whole stream: no non-finite command,
none above the speed limit, no change above the acceleration limit per
second, both nodes alive; once the fuzz stops (and the emergency stop is
cleared by its service) the controller tracks again within 1 s.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from conftest import next_domain_id
from safety_world import World, check_command_stream

pytest.importorskip("rclpy")

PER_TOPIC = 10_000
POOL = 500  # distinct malformed messages per topic, each sent ~20 times with fresh random stamps
WEIRD = np.array([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -5e-324, 0.0, 1e6, -1e6, 1e200])
FRAMES = ["odom", "base_link", "map", "", "x" * 300, "odom ", "/odom"]


class Fuzzer:
    """Makes malformed messages of each input type from one seeded generator."""

    def __init__(self, seed: int = 7) -> None:
        self.rng = np.random.default_rng(seed)

    def number(self) -> float:
        r = self.rng.random()
        if r < 0.5:
            return float(self.rng.choice(WEIRD))
        if r < 0.8:
            return float(self.rng.normal(0.0, 10.0 ** self.rng.integers(-3, 6)))
        return float(self.rng.normal())

    def stamp(self, msg) -> None:
        r = self.rng.random()
        now = time.time_ns()
        if r < 0.3:
            ns = now + int(self.rng.normal(0.0, 1e9))
        elif r < 0.5:
            ns = 0
        elif r < 0.7:
            ns = int(self.rng.integers(0, 2**31 - 1)) * 10**9
        else:
            ns = now + int(self.rng.integers(-10**12, 10**12))
        ns = max(ns, 0)
        msg.header.stamp.sec = min(ns // 10**9, 2**31 - 1)
        msg.header.stamp.nanosec = int(self.rng.integers(0, 2**32 - 1)) if self.rng.random() < 0.05 else ns % 10**9

    def frame(self) -> str:
        return str(self.rng.choice(FRAMES))

    def odometry(self):
        from nav_msgs.msg import Odometry

        msg = Odometry()
        self.stamp(msg)
        msg.header.frame_id = "odom" if self.rng.random() < 0.7 else self.frame()
        msg.child_frame_id = "base_link" if self.rng.random() < 0.7 else self.frame()
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        p.x, p.y, p.z = self.number(), self.number(), self.number()
        o.x, o.y, o.z, o.w = (self.number() for _ in range(4))
        msg.twist.twist.linear.x, msg.twist.twist.angular.z = self.number(), self.number()
        return msg

    def reference(self):
        from geometry_msgs.msg import Transform, Twist
        from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

        msg = MultiDOFJointTrajectory()
        self.stamp(msg)
        msg.header.frame_id = "odom" if self.rng.random() < 0.7 else self.frame()
        msg.joint_names = ["base_link"] * int(self.rng.integers(0, 3))
        n = int(self.rng.choice([0, 1, 2, 11, 11, 11, 11, 40]))
        for j in range(n):
            point = MultiDOFJointTrajectoryPoint()
            if self.rng.random() < 0.97:
                tf = Transform()
                tf.translation.x, tf.translation.y = self.number(), self.number()
                tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = (self.number() for _ in range(4))
                point.transforms = [tf] * int(self.rng.integers(1, 3))
            if self.rng.random() < 0.9:
                v = Twist()
                v.linear.x, v.linear.y, v.angular.z = self.number(), self.number(), self.number()
                point.velocities = [v]
            t = j * 0.1 + (self.number() if self.rng.random() < 0.2 else 0.0)
            t = min(max(t, 0.0), 1e6) if math.isfinite(t) else 0.0
            point.time_from_start.sec = int(t)
            point.time_from_start.nanosec = int((t - int(t)) * 1e9) % 10**9
            msg.points.append(point)
        return msg

    def estimate(self):
        from geometry_msgs.msg import TwistStamped

        msg = TwistStamped()
        self.stamp(msg)
        msg.header.frame_id = "base_link" if self.rng.random() < 0.7 else self.frame()
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = self.number(), self.number(), self.number()
        return msg

    def wheels(self):
        from sensor_msgs.msg import JointState

        from mwmr_control.model import DEFAULT_WHEEL_JOINTS

        msg = JointState()
        self.stamp(msg)
        names = list(DEFAULT_WHEEL_JOINTS)
        r = self.rng.random()
        if r < 0.2:
            names.append(str(self.rng.choice(names)))  # a duplicate
        elif r < 0.3:
            names = names[: int(self.rng.integers(0, 4))]
        elif r < 0.33:
            names = [f"joint_{i}" for i in range(int(self.rng.integers(0, 200)))]
        msg.name = names
        count = len(names) if self.rng.random() < 0.8 else int(self.rng.integers(0, 200))
        msg.velocity = [self.number() for _ in range(count)]
        return msg


@pytest.mark.parametrize("odom_rate_hz", [10.0, 50.0])
def test_fuzzing_every_input_never_drives_the_wheels_wrong(node_processes, probe_factory, odom_rate_hz):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool
    from std_srvs.srv import SetBool
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry

    from mwmr_control.compensation import WheelLimits
    from mwmr_control.nodes.conversions import contract_qos

    domain = next_domain_id()
    mpc = node_processes("mwmr_control.nodes.mpc_node", "-p", "diagnostics_period_s:=0.5", domain_id=domain,
                         name="mpc")
    observer = node_processes("mwmr_control.nodes.observer_node", "-p", "observer:=neso", "-r",
                              "wheel_commands:=/observer/wheels", domain_id=domain, name="observer")
    probe = probe_factory(domain)
    world = World(probe, odom_rate_hz=odom_rate_hz)
    world.send_estimate = False  # the observer estimates
    qos = contract_qos(False)
    forward = probe.node.create_publisher(JointState, "/observer/wheels", qos)
    probe.node.create_subscription(JointState, "wheel_commands", forward.publish, qos)  # clean input of the observer
    publishers = {
        "odom": probe.node.create_publisher(Odometry, "odom", qos),
        "reference": probe.node.create_publisher(MultiDOFJointTrajectory, "reference/trajectory", qos),
        "estimate": probe.node.create_publisher(TwistStamped, "disturbance_estimate", qos),
        "wheels": forward,
    }
    estop = world.estop_pub
    assert probe.spin_until(lambda: world.matched() and forward.get_subscription_count() >= 1, 30.0)
    assert probe.spin_until(lambda: len(world.statuses) > 10 and world.statuses[-1]["reason"] == "ok", 30.0), \
        mpc.output() + observer.output()

    fuzzer = Fuzzer()
    pools = {"odom": [fuzzer.odometry() for _ in range(POOL)], "reference": [fuzzer.reference() for _ in range(POOL)],
             "estimate": [fuzzer.estimate() for _ in range(POOL)], "wheels": [fuzzer.wheels() for _ in range(POOL)]}
    sent = {name: 0 for name in [*pools, "emergency_stop"]}
    started = time.monotonic()
    while min(sent.values()) < PER_TOPIC:
        for name, pool in pools.items():
            for _ in range(25):
                msg = pool[int(fuzzer.rng.integers(0, POOL))]
                fuzzer.stamp(msg)
                publishers[name].publish(msg)
            sent[name] += 25
        for _ in range(25):
            estop.publish(Bool(data=bool(fuzzer.rng.random() < 0.01)))
        sent["emergency_stop"] += 25
        probe.spin_for(0.005)  # the clean world keeps running (timers, recording)
    fuzz_s = time.monotonic() - started
    assert mpc.process.poll() is None, mpc.output()[-3000:]
    assert observer.process.poll() is None, observer.output()[-3000:]

    # Clean inputs again: clear the emergency stop by its service, then tracking within 1 s.
    estop.publish(Bool(data=False))
    client = probe.node.create_client(SetBool, "/mpc_node/enable")
    assert probe.spin_until(client.service_is_ready, 10.0)
    probe.spin_for(0.5)  # let queued fuzz drain
    probe.call(client, SetBool.Request(data=True))
    clean = time.monotonic()
    assert probe.spin_until(lambda: any(s["reason"] == "ok" for s in world.statuses if s["received_s"] > clean), 1.5), \
        world.statuses[-10:]
    back = min(s["received_s"] for s in world.statuses if s["received_s"] > clean and s["reason"] == "ok") - clean
    probe.spin_for(3.0)

    stream = check_command_stream(world.commands, WheelLimits())
    rejected = {k: v for k, v in world.diagnostics[-1].items() if k.startswith("count ")}
    print(f"\nfuzz: sent {sent} in {fuzz_s:.1f} s; commands {stream}; tracking again {back:.2f} s after clean inputs; "
          f"mpc counts {rejected}")
    assert all(n >= PER_TOPIC for n in sent.values())
    assert stream["non_finite"] == 0 and stream["above_speed_limit"] == 0, stream
    assert stream["above_acceleration_limit"] == 0 and stream["stamps_backwards"] == 0, stream
    assert back <= 1.0
    assert mpc.process.poll() is None and observer.process.poll() is None
    assert "Traceback" not in mpc.output() and "Traceback" not in observer.output()
