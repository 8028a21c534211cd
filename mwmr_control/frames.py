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


def unwrap(angles: np.ndarray) -> np.ndarray:
    """``numpy.unwrap`` of a short 1-D array of angles [rad], bit for bit, without its cost when nothing jumps.

    A control step unwraps an 11-point heading twice; ``numpy.unwrap`` takes
    ~10 us for that. When no neighbours differ by pi or more it returns the
    first angle and ``angles[1:] + 0.0`` (the correction it adds is zero), and
    so does this function; otherwise it calls numpy.
    """
    values = np.asarray(angles, dtype=float)
    seq = values.tolist()
    if all(abs(b - a) < math.pi for a, b in zip(seq, seq[1:])):
        out = values.copy()
        out[1:] += 0.0  # as numpy.unwrap: -0.0 + 0.0 = 0.0
        return out
    return np.unwrap(values)
