"""Angles, planar quaternions and time stamps, without ROS.

Shared by the nodes' message conversions and by the log decoder, which
reads MCAP files without rclpy. Time stamps are integer nanoseconds.
"""

from __future__ import annotations

import math

import numpy as np

NS_PER_S = 1_000_000_000


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle [rad] (scalar or array) to ``[-pi, pi)``."""
    if isinstance(angle, float):
        return (angle + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Planar yaw [rad] to the unit quaternion ``(x, y, z, w)``."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw [rad] of a quaternion (ZYX convention), in ``(-pi, pi]``."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_norm(x: float, y: float, z: float, w: float) -> float:
    """Euclidean norm of a quaternion (1 for a rotation)."""
    return math.sqrt(x * x + y * y + z * z + w * w)


def stamp_ns(sec: int, nanosec: int) -> int:
    """``builtin_interfaces/Time`` fields to integer nanoseconds."""
    return int(sec) * NS_PER_S + int(nanosec)


def split_stamp(ns: int) -> tuple[int, int]:
    """Integer nanoseconds to ``(sec, nanosec)`` with ``0 <= nanosec < 1e9``."""
    ns = int(ns)
    return ns // NS_PER_S, ns % NS_PER_S
