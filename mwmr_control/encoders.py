"""Wheel encoders: from joint positions at two instants to the mean wheel speeds between them.

What a base driver publishes on ``joint_states`` is, per wheel, the encoder
position [rad] (continuous, not wrapped, as ros2_control reports it) and
often a velocity. The position difference over an interval divided by its
length is the *mean* wheel speed over that interval, which is exactly the
input the disturbance observers integrate between two pose samples (the
module docstring of :mod:`mwmr_control.observers`). The instantaneous
velocity field is not: it is the speed at one instant, and a quantised
encoder's velocity is noisy.

Pure numpy: no ROS. Stamps are integer nanoseconds (as on the topics).
"""

from __future__ import annotations

import math
from bisect import bisect_left, insort
from typing import Sequence

import numpy as np

from mwmr_control.frames import NS_PER_S

TWO_PI = 2.0 * math.pi


def tick_angle_rad(ticks_per_rev: int) -> float:
    """Angle of one encoder tick [rad] (``2 pi / ticks_per_rev``)."""
    if ticks_per_rev <= 0:
        raise ValueError(f"ticks_per_rev = {ticks_per_rev!r} is invalid: allowed a positive integer")
    return TWO_PI / ticks_per_rev


def quantise_angles(angles_rad: np.ndarray, ticks_per_rev: int) -> np.ndarray:
    """Encoder reading of true wheel angles: whole ticks, rounded down, as a counter gives them.

    Parameters
    ----------
    angles_rad : numpy.ndarray, shape (4,)
        True wheel angles [rad].
    ticks_per_rev : int
        Encoder resolution; 0 returns the angles unchanged (an ideal encoder).

    Returns
    -------
    numpy.ndarray, shape (4,)
        ``floor(angle / tick) * tick`` [rad].
    """
    angles = np.asarray(angles_rad, dtype=float)
    if ticks_per_rev == 0:
        return angles.copy()
    tick = tick_angle_rad(ticks_per_rev)
    return np.floor(angles / tick) * tick


def mean_wheel_speeds(position_start_rad: np.ndarray, position_end_rad: np.ndarray, interval_s: float,
                      wrapped: bool = False) -> np.ndarray:
    """Mean wheel speeds (4,) [rad/s] over an interval from the encoder positions at its ends.

    Parameters
    ----------
    position_start_rad, position_end_rad : numpy.ndarray, shape (4,)
        Joint positions [rad] at the start and the end of the interval.
    interval_s : float
        Length of the interval [s], > 0.
    wrapped : bool
        True for a driver that wraps positions to ``[-pi, pi)``: the difference
        is then wrapped too, which is right while no wheel turns more than
        half a revolution per interval.

    Raises
    ------
    ValueError
        For a non-positive interval or non-finite positions.
    """
    if not interval_s > 0.0 or not math.isfinite(interval_s):
        raise ValueError(f"interval_s = {interval_s!r} is invalid: allowed a finite number > 0")
    start = np.asarray(position_start_rad, dtype=float)
    end = np.asarray(position_end_rad, dtype=float)
    if start.shape != (4,) or end.shape != (4,):
        raise ValueError(f"positions must have shape (4,), got {start.shape} and {end.shape}")
    if not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
        raise ValueError("encoder positions must be finite")
    delta = end - start
    if wrapped:
        delta = (delta + math.pi) % TWO_PI - math.pi
    return delta / interval_s


class EncoderHistory:
    """A short, stamp-ordered buffer of encoder positions, queried between two stamps.

    The observer node feeds it every ``joint_states`` sample and asks for the
    mean wheel speeds between the stamps of two consecutive odometry samples.
    A stamp that is in the buffer is used as is (bit for bit, so a lockstep
    run equals the batch runner); one between two samples is linearly
    interpolated; one outside the buffer gives ``None`` (the caller then
    falls back, and says so).

    Parameters
    ----------
    capacity : int
        Samples kept (the oldest are dropped); 256 covers 2.5 s at 100 Hz.
    """

    def __init__(self, capacity: int = 256) -> None:
        if capacity < 2:
            raise ValueError(f"capacity = {capacity!r} is invalid: allowed an integer >= 2")
        self.capacity = capacity
        self._stamps: list[int] = []
        self._positions: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, positions_rad: Sequence[float]) -> None:
        """Store one sample (a repeated stamp replaces the old one)."""
        positions = np.asarray(positions_rad, dtype=float).copy()
        if positions.shape != (4,) or not np.all(np.isfinite(positions)):
            raise ValueError("encoder positions must be 4 finite numbers")
        stamp_ns = int(stamp_ns)
        if stamp_ns not in self._positions:
            insort(self._stamps, stamp_ns)
        self._positions[stamp_ns] = positions
        while len(self._stamps) > self.capacity:
            del self._positions[self._stamps.pop(0)]

    def position_at(self, stamp_ns: int) -> np.ndarray | None:
        """Positions (4,) [rad] at ``stamp_ns``: stored, interpolated, or None outside the buffer."""
        stamp_ns = int(stamp_ns)
        exact = self._positions.get(stamp_ns)
        if exact is not None:
            return exact.copy()
        i = bisect_left(self._stamps, stamp_ns)
        if i == 0 or i == len(self._stamps):
            return None
        t0, t1 = self._stamps[i - 1], self._stamps[i]
        frac = (stamp_ns - t0) / (t1 - t0)
        return (1.0 - frac) * self._positions[t0] + frac * self._positions[t1]

    def mean_speeds(self, start_ns: int, end_ns: int, wrapped: bool = False) -> np.ndarray | None:
        """Mean wheel speeds (4,) [rad/s] over ``[start_ns, end_ns]``, or None when not covered."""
        if end_ns <= start_ns:
            return None
        start, end = self.position_at(start_ns), self.position_at(end_ns)
        if start is None or end is None:
            return None
        return mean_wheel_speeds(start, end, (end_ns - start_ns) / NS_PER_S, wrapped)
