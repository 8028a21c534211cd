"""A scripted world for the fault campaign and the fuzz test: a real mpc_node process against clean peers.

The probe node plays the base (a kinematic Mecanum plant driven by the
commands it receives), the reference node and the observer, in real time on
its own ROS domain, and records every command with its stamp and receive
time. Faults are injected by replacing or adding messages; the checks read
the recorded command stream. Only the physical robot is missing.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from mwmr_control.compensation import WheelLimits
from mwmr_control.model import DEFAULT_WHEEL_JOINTS, MecanumParams, rotation, wheel_to_body_jacobian
from mwmr_control.nodes.conversions import (
    contract_qos,
    joint_state_to_wheels,
    make_odometry,
    make_reference_trajectory,
    make_twist_stamped,
    stamp_to_ns,
)
from mwmr_control.reference import load_reference_file

NS = 1_000_000_000


@dataclass
class Command:
    received_s: float  # monotonic
    stamp_ns: int
    wheels: np.ndarray


@dataclass
class World:
    """Clean peers of one mpc_node; ``tick`` timers publish odometry, reference and estimate."""

    probe: object
    odom_rate_hz: float = 10.0
    estimate: np.ndarray = field(default_factory=lambda: np.zeros(3))
    commands: list[Command] = field(default_factory=list)
    statuses: list[dict] = field(default_factory=list)
    diagnostics: list[dict] = field(default_factory=list)

    def __post_init__(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import TwistStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        node = self.probe.node
        qos = contract_qos(False)
        self.odom_pub = node.create_publisher(Odometry, "odom", qos)
        self.ref_pub = node.create_publisher(MultiDOFJointTrajectory, "reference/trajectory", qos)
        self.est_pub = node.create_publisher(TwistStamped, "disturbance_estimate", qos)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.estop_pub = node.create_publisher(Bool, "emergency_stop", latched)
        node.create_subscription(JointState, "wheel_commands", self._on_command, qos)
        node.create_subscription(DiagnosticArray, "mpc/status", self._on_status, qos)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self.reference, _ = load_reference_file("rectangle")
        self.jr = wheel_to_body_jacobian(MecanumParams())
        self.pose = self.reference.state(0.0)[:3].copy()
        self.t0_ns = time.time_ns()
        self.send_odom = self.send_reference = self.send_estimate = True
        self.odom_filter: Callable | None = None  # replaces an odometry message (or returns None to drop it)
        self.reference_filter: Callable | None = None
        self._last_odom_msg = None
        self.frozen = False
        self._last_step = time.monotonic()
        node.create_timer(1.0 / self.odom_rate_hz, self._tick_odom)
        node.create_timer(0.1, self._tick_reference)

    # ------------------------------------------------------------- the world
    def reference_time_s(self, stamp_ns: int | None = None) -> float:
        return ((stamp_ns if stamp_ns is not None else time.time_ns()) - self.t0_ns) / NS

    def _tick_odom(self) -> None:
        now = time.monotonic()
        dt, self._last_step = now - self._last_step, now
        wheels = self.commands[-1].wheels if self.commands else np.zeros(4)
        self.pose = self.pose + dt * rotation(self.pose[2]) @ (self.jr @ wheels)
        if not self.send_odom:
            return
        if self.frozen and self._last_odom_msg is not None:
            self.odom_pub.publish(self._last_odom_msg)  # a frozen driver re-sending the same message
            return
        msg = make_odometry(time.time_ns(), self.pose, np.zeros(3))
        if self.odom_filter is not None:
            msg = self.odom_filter(msg)
            if msg is None:
                return
        self._last_odom_msg = msg
        self.odom_pub.publish(msg)

    def _tick_reference(self) -> None:
        stamp = time.time_ns()
        if self.send_reference:
            horizon = self.reference.horizon(self.reference_time_s(stamp), 10, 0.1)
            msg = make_reference_trajectory(stamp, horizon, 0.1)
            if self.reference_filter is not None:
                msg = self.reference_filter(msg)
            if msg is not None:
                self.ref_pub.publish(msg)
        if self.send_estimate:
            self.est_pub.publish(make_twist_stamped(stamp, self.estimate))

    def tracking_error_m(self) -> float:
        target = self.reference.state(self.reference_time_s())
        return float(math.hypot(*(target[:2] - self.pose[:2])))

    # -------------------------------------------------------------- records
    def _on_command(self, msg) -> None:
        _, wheels = joint_state_to_wheels(msg, DEFAULT_WHEEL_JOINTS)
        self.commands.append(Command(time.monotonic(), stamp_to_ns(msg.header.stamp), wheels))

    def _on_status(self, msg) -> None:
        for status in msg.status:
            self.statuses.append({"received_s": time.monotonic(), **{kv.key: kv.value for kv in status.values}})

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            self.diagnostics.append({"name": status.name, "message": status.message, "level": status.level,
                                     **{kv.key: kv.value for kv in status.values}})

    def matched(self) -> bool:
        return all(p.get_subscription_count() >= 1 for p in (self.odom_pub, self.ref_pub, self.est_pub))

    def reasons_since(self, t: float) -> list[str]:
        return [s["reason"] for s in self.statuses if s["received_s"] >= t]

    def run(self, seconds: float) -> None:
        self.probe.spin_for(seconds)


def check_command_stream(commands: list[Command], limits: WheelLimits,
                         speed_limit_cuts: tuple[tuple[float, float], ...] = ()) -> dict:
    """The invariants every command stream keeps: finite, within the speed limit, stamps forward,
    change per second of stamp time within the acceleration limit.

    ``speed_limit_cuts``: ``(time, new limit)`` of live lowerings of the speed
    limit; the first command after ``time`` that obeys the new limit is exempt
    from the acceleration check (a lowered speed limit wins over it).
    Returns counts of each kind of violation and the largest acceleration seen.
    """
    w = np.array([c.wheels for c in commands])
    stamps = np.array([c.stamp_ns for c in commands], dtype=np.int64)
    out = {"commands": len(commands), "non_finite": int(np.count_nonzero(~np.isfinite(w).all(axis=1))),
           "above_speed_limit": int(np.count_nonzero(np.abs(w).max(axis=1) > limits.max_wheel_speed_rad_s + 1e-9)),
           "stamps_backwards": int(np.count_nonzero(np.diff(stamps) < 0)), "above_acceleration_limit": 0,
           "max_acceleration_rad_s2": 0.0, "violations": []}
    exempt = set()
    for t, limit in speed_limit_cuts:
        after = [i for i, c in enumerate(commands) if c.received_s >= t and np.max(np.abs(c.wheels)) <= limit + 1e-9]
        if after:
            exempt.add(after[0])
    for i in range(1, len(commands)):
        dt = (stamps[i] - stamps[i - 1]) / NS
        change = float(np.max(np.abs(w[i] - w[i - 1])))
        if change == 0.0 or i in exempt:
            continue
        rate = change / dt if dt > 0 else math.inf
        out["max_acceleration_rad_s2"] = max(out["max_acceleration_rad_s2"], rate)
        if change > limits.max_wheel_acceleration_rad_s2 * max(dt, 0.0) + 1e-9:
            out["above_acceleration_limit"] += 1
            out["violations"].append((i, round(commands[i].received_s, 3), round(dt, 4), w[i - 1].round(3).tolist(),
                                      w[i].round(3).tolist()))
    return out
