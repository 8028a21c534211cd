"""Reference trajectories: the paper's virtual robot, body-velocity segments, CSV poses.

Each trajectory gives the reference state ``(x, y, phi, x_dot, y_dot, phi_dot)``
[m, m, rad, m/s, m/s, rad/s] at any time [s] in the ``odom`` frame, and the
``Np + 1``-state horizon the MPC consumes.
"""

from __future__ import annotations

import bisect
import csv
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from mwmr_control.frames import unwrap
from mwmr_control.model import MecanumParams, body_to_world, wheel_to_body_jacobian
from mwmr_control.share import load_yaml_mapping, resolve_data_path, resolve_scenario_path
from mwmr_control.validation import ConfigError, config_from_mapping, require_positive, require_vector


#: Times this close to a segment end [s] count as at it. The velocity jumps at
#: segment ends, and sample times computed two ways (``k * T`` or
#: ``stamp_ns / 1e9``) differ by ~1e-14 s: without a tolerance the two would
#: pick different segments at a corner.
BOUNDARY_TOLERANCE_S = 1e-9

#: Horizons of at most this many states are computed row by row on Python floats (the
#: MPC's per-step call: a numpy call on a few numbers costs more than the arithmetic);
#: longer ones (a whole run's reference at once) in one vectorised pass.
ROW_BY_ROW_MAX_STATES = 64


class ReferenceTrajectory(ABC):
    """A reference state as a function of time."""

    @property
    @abstractmethod
    def duration_s(self) -> float:
        """Time after which the reference stands still [s]."""

    @abstractmethod
    def state(self, time_s: float) -> np.ndarray:
        """Reference state (6,) at ``time_s``."""

    def horizon(self, time_s: float, steps: int, sample_time_s: float) -> np.ndarray:
        """States at ``time_s + j T`` for ``j = 0 .. steps``, shape (steps + 1, 6)."""
        return np.stack([self.state(time_s + j * sample_time_s) for j in range(steps + 1)])


@dataclass(frozen=True)
class TwistSegment:
    """Constant body twist ``(v_x [m/s], v_y [m/s], omega [rad/s])`` until ``end_s``."""

    end_s: float
    twist_body: tuple[float, float, float]


def _twist_pose(x0: float, y0: float, phi0: float, vx: float, vy: float, omega: float,
                tau: float) -> tuple[float, float, float]:
    """Exact pose ``(x, y, phi)`` after holding the body twist ``(vx, vy, omega)`` for ``tau`` seconds.

    With ``phi(s) = phi0 + omega s``, the world displacement is
    ``int_0^tau D(phi(s)) ds @ v``; ``int_0^tau exp(i phi(s)) ds =
    tau sinc(omega tau / 2) exp(i (phi0 + omega tau / 2))``, which gives the
    closed form below (the ``sin(x)/x`` factor keeps it exact and smooth as
    ``omega -> 0``).
    """
    half = 0.5 * omega * tau
    mid = phi0 + half
    factor = tau * (math.sin(half) / half if abs(half) > 1e-12 else 1.0 - half * half / 6.0)
    ic, is_ = factor * math.cos(mid), factor * math.sin(mid)
    return x0 + vx * ic - vy * is_, y0 + vx * is_ + vy * ic, phi0 + omega * tau


def _integrate_constant_twist(pose: np.ndarray, twist: np.ndarray, tau: float) -> np.ndarray:
    """Exact pose (3,) after holding a body twist for ``tau`` seconds (:func:`_twist_pose`)."""
    vx, vy, omega = (float(v) for v in twist)
    return np.array(_twist_pose(float(pose[0]), float(pose[1]), float(pose[2]), vx, vy, omega, tau))


class PiecewiseTwistReference(ReferenceTrajectory):
    """Virtual robot with piecewise-constant body twists, integrated exactly.

    Segment ``i`` holds on ``(end_{i-1}, end_i]`` (the paper's
    ``40 < T_c <= 80`` convention); after the last segment it stands still.

    Parameters
    ----------
    start_pose : sequence of 3 float
        ``(x, y, phi)`` at ``t = 0`` [m, m, rad].
    segments : sequence of TwistSegment
        Increasing ``end_s``.
    """

    def __init__(self, start_pose: Sequence[float], segments: Sequence[TwistSegment]) -> None:
        self.start_pose = np.array(require_vector("reference.start_pose", start_pose, 3), dtype=float)
        if not segments:
            raise ConfigError("reference.segments = [] is invalid: allowed at least one segment")
        ends = [float(s.end_s) for s in segments]
        if ends[0] <= 0.0 or any(b <= a for a, b in zip(ends, ends[1:])):
            raise ConfigError(f"reference.segments end times {ends} are invalid: allowed positive, increasing")
        self.segments = list(segments)
        self._starts = [0.0] + ends[:-1]
        self._start_poses = [self.start_pose]
        for seg, start in zip(self.segments[:-1], self._starts):
            self._start_poses.append(_integrate_constant_twist(self._start_poses[-1], np.array(seg.twist_body),
                                                               seg.end_s - start))
        self._ends = np.array(ends)
        self._starts_array = np.array(self._starts)
        self._start_array = np.array(self._start_poses)
        self._twists = np.array([seg.twist_body for seg in self.segments], dtype=float)
        last = self.segments[-1]
        self._end_pose = _integrate_constant_twist(self._start_poses[-1], np.array(last.twist_body),
                                                   last.end_s - self._starts[-1])
        # The same tables as Python floats for the row-by-row horizon.
        self._ends_list = self._ends.tolist()
        self._segment_rows = [(start, *pose, *twist) for start, pose, twist in
                              zip(self._starts, self._start_array.tolist(), self._twists.tolist())]
        self._end_row = [*self._end_pose.tolist(), 0.0, 0.0, 0.0]

    @property
    def duration_s(self) -> float:
        return self.segments[-1].end_s

    def _segment_index(self, time_s: float) -> int:
        for i, seg in enumerate(self.segments):
            if time_s - BOUNDARY_TOLERANCE_S <= seg.end_s:
                return i
        return len(self.segments)

    def horizon(self, time_s: float, steps: int, sample_time_s: float) -> np.ndarray:
        """:meth:`ReferenceTrajectory.horizon`, row by row for short horizons, else vectorised.

        Both evaluate the same expressions in the same order per row (the
        row-by-row path with ``math`` instead of numpy's sine and cosine).
        """
        if steps + 1 <= ROW_BY_ROW_MAX_STATES:
            return np.array([self._row(time_s + sample_time_s * j) for j in range(steps + 1)])
        return self._horizon_vectorised(time_s, steps, sample_time_s)

    def _row(self, time_s: float) -> list[float]:
        """Reference state (6 floats) at ``time_s`` (negative times clamp to 0, as ``np.maximum``)."""
        t = 0.0 if time_s < 0.0 else time_s
        # (end_{i-1}, end_i] -> i, with times within BOUNDARY_TOLERANCE_S of an end counted as at it.
        i = bisect.bisect_left(self._ends_list, t - BOUNDARY_TOLERANCE_S)
        if i >= len(self._ends_list):
            return list(self._end_row)
        start, x0, y0, phi0, vx, vy, omega = self._segment_rows[i]
        x, y, phi = _twist_pose(x0, y0, phi0, vx, vy, omega, t - start)
        c, s_ = math.cos(phi), math.sin(phi)
        return [x, y, phi, c * vx - s_ * vy, s_ * vx + c * vy, omega]

    def _horizon_vectorised(self, time_s: float, steps: int, sample_time_s: float) -> np.ndarray:
        """All ``steps + 1`` rows in one numpy pass (long horizons: a whole run's reference)."""
        times = np.maximum(0.0, time_s + sample_time_s * np.arange(steps + 1))
        # (end_{i-1}, end_i] -> i, with times within BOUNDARY_TOLERANCE_S of an end counted as at it.
        index = np.searchsorted(self._ends, times - BOUNDARY_TOLERANCE_S, side="left")
        out = np.zeros((steps + 1, 6))
        after = index >= len(self.segments)
        out[after, :3] = self._end_pose
        live = ~after
        if live.any():
            idx = index[live]
            tau = times[live] - self._starts_array[idx]
            pose0 = self._start_array[idx]
            twist = self._twists[idx]
            half = 0.5 * twist[:, 2] * tau
            mid = pose0[:, 2] + half
            safe = np.where(np.abs(half) > 1e-12, half, 1.0)
            factor = tau * np.where(np.abs(half) > 1e-12, np.sin(safe) / safe, 1.0 - half * half / 6.0)
            ic, is_ = factor * np.cos(mid), factor * np.sin(mid)
            vx, vy, om = twist[:, 0], twist[:, 1], twist[:, 2]
            phi = pose0[:, 2] + om * tau
            c, s_ = np.cos(phi), np.sin(phi)
            out[live] = np.column_stack([pose0[:, 0] + vx * ic - vy * is_, pose0[:, 1] + vx * is_ + vy * ic, phi,
                                         c * vx - s_ * vy, s_ * vx + c * vy, om])
        return out

    def state(self, time_s: float) -> np.ndarray:
        time_s = max(0.0, float(time_s))
        i = self._segment_index(time_s)
        if i == len(self.segments):
            return np.concatenate([self._end_pose, np.zeros(3)])
        twist = np.array(self.segments[i].twist_body)
        pose = _integrate_constant_twist(self._start_poses[i], twist, time_s - self._starts[i])
        return np.concatenate([pose, body_to_world(pose[2], twist)])


def wheel_speed_segments(params: MecanumParams, segments: Sequence[tuple[float, Sequence[float]]]) -> list[TwistSegment]:
    """Convert ``(end_s, wheel speeds [rad/s] (4,))`` segments to body twists via ``J_r``."""
    jr = wheel_to_body_jacobian(params)
    out = []
    for end_s, wheels in segments:
        w = np.asarray(wheels, dtype=float)
        out.append(TwistSegment(float(end_s), tuple(float(v) for v in jr @ w)))
    return out


class CsvPoseReference(ReferenceTrajectory):
    """Timed poses from a planner: CSV with header ``t,x,y,phi`` [s, m, m, rad].

    Poses are interpolated linearly (heading unwrapped first); the velocity
    is the slope of the current interval. Before the first row the robot
    holds the first pose; after the last, the last pose.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            with self.path.open(newline="") as handle:
                rows = list(csv.DictReader(handle))
        except OSError as exc:
            raise ConfigError(f"reference.csv_path = {str(path)!r} is invalid: cannot read ({exc.strerror})") from exc
        try:
            data = np.array([[float(r["t"]), float(r["x"]), float(r["y"]), float(r["phi"])] for r in rows])
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                f"reference.csv_path = {str(path)!r} is invalid: allowed a CSV with numeric columns t,x,y,phi"
            ) from exc
        if len(data) < 2 or not np.all(np.isfinite(data)) or np.any(np.diff(data[:, 0]) <= 0):
            raise ConfigError(
                f"reference.csv_path = {str(path)!r} is invalid: allowed at least 2 finite rows, strictly increasing t"
            )
        data[:, 3] = np.unwrap(data[:, 3])
        self._t, self._poses = data[:, 0], data[:, 1:]
        self._slopes = np.diff(self._poses, axis=0) / np.diff(self._t)[:, None]

    @property
    def duration_s(self) -> float:
        return float(self._t[-1])

    def horizon(self, time_s: float, steps: int, sample_time_s: float) -> np.ndarray:
        """:meth:`ReferenceTrajectory.horizon` in one vectorised pass (the same arithmetic as :meth:`state`)."""
        times = float(time_s) + sample_time_s * np.arange(steps + 1)
        last = len(self._t) - 1
        i = np.clip(np.searchsorted(self._t, times, side="right") - 1, 0, last - 1)
        out = np.empty((steps + 1, 6))
        out[:, :3] = self._poses[i] + (times - self._t[i])[:, None] * self._slopes[i]
        out[:, 3:] = self._slopes[i]
        before, after = times <= self._t[0], times >= self._t[last]
        out[before, :3], out[before, 3:] = self._poses[0], 0.0
        out[after, :3], out[after, 3:] = self._poses[last], 0.0
        return out

    def state(self, time_s: float) -> np.ndarray:
        t = float(time_s)
        if t <= self._t[0]:
            return np.concatenate([self._poses[0], np.zeros(3)])
        if t >= self._t[-1]:
            return np.concatenate([self._poses[-1], np.zeros(3)])
        i = int(np.searchsorted(self._t, t, side="right")) - 1
        pose = self._poses[i] + (t - self._t[i]) * self._slopes[i]
        return np.concatenate([pose, self._slopes[i]])


def _segment_list(spec: Mapping[str, Any], value_key: str, length: int) -> list[tuple[float, tuple[float, ...]]]:
    """``(until_s, vector)`` of every segment of a ``reference:`` mapping, validated."""
    pairs = []
    for i, seg in enumerate(spec.get("segments") or []):
        if not isinstance(seg, Mapping) or "until_s" not in seg or value_key not in seg:
            raise ConfigError(f"reference.segments[{i}] = {seg!r} is invalid: allowed until_s and {value_key}")
        until = require_positive(f"reference.segments[{i}].until_s", seg["until_s"], upper=1e6)
        pairs.append((until, require_vector(f"reference.segments[{i}].{value_key}", seg[value_key], length)))
    return pairs


def reference_from_config(spec: Mapping[str, Any], params: MecanumParams, base_dir: Path | None = None) -> ReferenceTrajectory:
    """Build a reference from a scenario's ``reference:`` mapping.

    Types: ``wheel_speed_segments`` (segments with ``until_s`` [s] and
    ``wheel_speeds_rad_s`` (4,) [rad/s], converted with ``J_r``),
    ``body_velocity_segments`` (``until_s`` and ``twist_body`` = (v_x [m/s],
    v_y [m/s], omega [rad/s])), ``csv`` (``csv_path``: relative to the
    scenario file, or found in the package's config folders).
    """
    kind = spec.get("type")
    if kind == "csv":
        return CsvPoseReference(resolve_data_path(str(spec.get("csv_path", "")), base_dir))
    if kind == "wheel_speed_segments":
        twists = wheel_speed_segments(params, _segment_list(spec, "wheel_speeds_rad_s", 4))
    elif kind == "body_velocity_segments":
        twists = [TwistSegment(until, twist) for until, twist in _segment_list(spec, "twist_body", 3)]
    else:
        raise ConfigError(
            f"reference.type = {kind!r} is invalid: allowed wheel_speed_segments, body_velocity_segments, csv"
        )
    return PiecewiseTwistReference(spec.get("start_pose", (0.0, 0.0, 0.0)), twists)


def reference_from_scenario(source: Mapping[str, Any], base_dir: Path | None = None) -> ReferenceTrajectory:
    """The reference of a scenario mapping (its ``reference:`` with the ``robot:`` geometry for ``J_r``)."""
    robot = config_from_mapping(MecanumParams, source.get("robot"), "robot")
    return reference_from_config(source.get("reference") or {}, robot, base_dir)


def load_reference_file(name_or_path: str | Path) -> tuple[ReferenceTrajectory, float]:
    """Reference and sample time [s] of a scenario file (a YAML path or a name such as ``rectangle``).

    What a real base needs to follow a planned path without the simulator:
    only the file's ``reference``, ``robot`` and ``sample_time_s`` are read.
    """
    path = resolve_scenario_path(name_or_path)
    source = load_yaml_mapping(path, "scenario")
    sample_time = require_positive("sample_time_s", source.get("sample_time_s", 0.1), upper=10.0)
    return reference_from_scenario(source, path.parent), sample_time


def resample_horizon(times_s: np.ndarray, states: np.ndarray, offset_s: float, steps: int,
                     sample_time_s: float) -> np.ndarray:
    """Reference states at ``offset_s + j T``, ``j = 0..steps``, from a received horizon.

    The received points are at ``times_s`` after the horizon's stamp (its
    ``time_from_start``, any strictly increasing spacing); ``offset_s`` is the
    query time after that stamp (the odometry time in real-time mode). Poses
    and velocities are interpolated linearly between points (headings
    unwrapped first); before the first point and beyond the last, the pose
    moves on with that point's velocity. Points on the grid (within 1 ns)
    are returned unchanged, so lockstep runs use the published states bit
    for bit.

    Parameters
    ----------
    times_s : numpy.ndarray, shape (M,)
    states : numpy.ndarray, shape (M, 6)
        ``(x, y, phi, x_dot, y_dot, phi_dot)`` in odom axes.
    offset_s : float
        [s] after the stamp.
    steps : int
        The result has ``steps + 1`` rows.
    sample_time_s : float
        ``T`` [s].
    """
    times = np.asarray(times_s, dtype=float)
    h = np.asarray(states, dtype=float).copy()
    h[:, 2] = unwrap(h[:, 2])
    if len(times) >= steps + 1 and all(abs(t - (offset_s + sample_time_s * j)) <= BOUNDARY_TOLERANCE_S
                                       for j, t in enumerate(times[: steps + 1].tolist())):
        return h[: steps + 1].copy()  # on the grid (lockstep): the published states as they are
    query = offset_s + sample_time_s * np.arange(steps + 1)
    out = np.empty((steps + 1, 6))
    for col in range(6):
        out[:, col] = np.interp(query, times, h[:, col])
    before, after = query < times[0], query > times[-1]
    if before.any():
        out[before, :3] = h[0, :3] + (query[before] - times[0])[:, None] * h[0, 3:]
        out[before, 3:] = h[0, 3:]
    if after.any():
        out[after, :3] = h[-1, :3] + (query[after] - times[-1])[:, None] * h[-1, 3:]
        out[after, 3:] = h[-1, 3:]
    return out
