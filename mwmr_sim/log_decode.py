"""Turn a decoded MCAP log of the four-node system into a :class:`RunLog`.

Pure Python (decoding with ``mcap-ros2-support``, no rclpy), so logs from
another machine can be analysed anywhere. Control samples are the odometry
stamps; every other topic is matched to them by stamp (exactly in lockstep
logs, as-of the newest earlier message in real-time logs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from mwmr_control.frames import quaternion_to_yaw, stamp_ns
from mwmr_control.model import DEFAULT_WHEEL_JOINTS, body_to_world
from mwmr_control.reference import ReferenceTrajectory
from mwmr_sim.batch import RunLog
from mwmr_sim.mcap_io import LogContents



STEP_STATUS_TOPIC = "/mpc/status"
GROUND_TRUTH_TOPIC = "/sim/ground_truth"


def make_decoder(contents: LogContents) -> Callable[[str, bytes], Any]:
    """``decode(type_name, data)`` for the types the log defines."""
    factory = DecoderFactory()
    decoders: dict[str, Callable[[bytes], Any]] = {}

    def decode(type_name: str, data: bytes) -> Any:
        if type_name not in decoders:
            # The factory caches decoders by schema id: one id per type.
            schema = Schema(id=len(decoders) + 1, name=type_name, encoding="ros2msg",
                            data=contents.definitions[type_name].encode())
            decoders[type_name] = factory.decoder_for("cdr", schema)
        return decoders[type_name](data)

    return decode


def header_stamp_ns(msg: Any) -> int:
    """The header stamp of a decoded message [ns]."""
    return stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)


def yaw(q: Any) -> float:
    """Yaw [rad] of a decoded quaternion."""
    return quaternion_to_yaw(q.x, q.y, q.z, q.w)


@dataclass
class TopicSeries:
    """Stamped values of one topic: stamps (N,) [ns] and values (N, width)."""

    stamps: np.ndarray
    values: np.ndarray

    def at(self, stamps: np.ndarray, exact: bool) -> np.ndarray | None:
        """Values at ``stamps``: exact matches, or the newest earlier sample."""
        idx = self.index_at(stamps, exact)
        return None if idx is None else self.values[idx]

    def index_at(self, stamps: np.ndarray, exact: bool) -> np.ndarray | None:
        """Indices of the samples :meth:`at` picks (None: no samples, or not every stamp exact)."""
        if len(self.stamps) == 0:
            return None
        order = np.argsort(self.stamps, kind="stable")
        s = self.stamps[order]
        if exact:
            idx_exact = np.searchsorted(s, stamps, side="left")
            ok = (idx_exact < len(s)) & (s[np.minimum(idx_exact, len(s) - 1)] == stamps)
            if not ok.all():
                return None
            return order[idx_exact]
        idx = np.clip(np.searchsorted(s, stamps, side="right") - 1, 0, len(s) - 1)
        return order[idx]

    def index_before(self, stamp: int) -> int | None:
        """Index of the newest sample stamped before ``stamp`` [ns], or None."""
        earlier = np.flatnonzero(self.stamps < stamp)
        return int(earlier[np.argmax(self.stamps[earlier])]) if len(earlier) else None


def decode_series(contents: LogContents, decode: Callable, topic: str, extract: Callable[[Any], list[float]],
                  width: int) -> TopicSeries:
    """All messages of ``topic`` as a :class:`TopicSeries` (last message wins on equal stamps)."""
    by_stamp: dict[int, list[float]] = {}
    for m in contents.messages:
        if m.topic != topic:
            continue
        msg = decode(m.type_name, m.data)
        by_stamp[header_stamp_ns(msg)] = extract(msg)
    stamps = np.array(sorted(by_stamp), dtype=np.int64)
    values = np.array([by_stamp[s] for s in stamps], dtype=float).reshape(-1, width)
    return TopicSeries(stamps, values)


def _wheels(names: tuple[str, ...], field: str) -> Callable[[Any], list[float]]:
    def extract(msg: Any) -> list[float]:
        values = list(getattr(msg, field))
        index = {n: i for i, n in enumerate(msg.name)}
        return [values[index[n]] if n in index and index[n] < len(values) else float("nan") for n in names]

    return extract


def step_status(contents: LogContents, decode: Callable) -> dict[int, dict[str, str]]:
    """The MPC's per-step status (``/mpc/status``: reason, solver status and times) by odometry stamp."""
    out: dict[int, dict[str, str]] = {}
    for m in contents.messages:
        if m.topic != STEP_STATUS_TOPIC:
            continue
        for status in decode(m.type_name, m.data).status:
            values = {kv.key: kv.value for kv in status.values}
            if "stamp_ns" in values and "solve_time_ms" in values:
                out[int(values["stamp_ns"])] = values
    return out


def run_log_from_contents(contents: LogContents, controller: str, scenario_name: str, run_index: int,
                          wheel_joints: tuple[str, ...] = DEFAULT_WHEEL_JOINTS,
                          reference: ReferenceTrajectory | None = None,
                          sample_time_s: float | None = None) -> RunLog:
    """Reassemble a :class:`RunLog` from a log of the four-node system.

    The samples are the simulation's control ticks when the log has
    ``/sim/ground_truth`` (the true pose at each tick, as the batch runner
    logs it; the controller's odometry may be delayed and noisy), else the
    odometry stamps (a real base). Commands, estimates and torques are
    matched to them exactly when their stamps are equal, otherwise as of the
    newest earlier message. With ``reference`` and ``sample_time_s`` (a
    lockstep simulation whose scenario is known) the reference is evaluated
    at the ticks exactly as the batch runner does; otherwise it is the logged
    ``/reference/odom``.

    Raises
    ------
    ValueError
        When the log has no odometry or no wheel commands.
    """
    decode = make_decoder(contents)
    pose_of = lambda m: [m.pose.pose.position.x, m.pose.pose.position.y, yaw(m.pose.pose.orientation)]  # noqa: E731
    odom = decode_series(contents, decode, "/odom", pose_of, 3)
    if len(odom.stamps) == 0:
        raise ValueError("the log has no /odom messages")
    truth = decode_series(contents, decode, GROUND_TRUTH_TOPIC, pose_of, 3)
    rows = truth if len(truth.stamps) else odom
    commands = decode_series(contents, decode, "/wheel_commands", _wheels(wheel_joints, "velocity"), 4)
    if len(commands.stamps) == 0:
        raise ValueError("the log has no /wheel_commands messages")
    stamps = rows.stamps
    exact = commands.at(stamps, exact=True) is not None
    keep = np.ones(len(stamps), dtype=bool) if exact else stamps >= commands.stamps.min()
    stamps = stamps[keep]
    n = len(stamps)

    def picked(s: TopicSeries) -> np.ndarray | None:
        """Indices of ``s``'s samples at the rows: exact when the rows are, else the newest earlier."""
        idx = s.index_at(stamps, exact)
        return s.index_at(stamps, exact=False) if idx is None and exact else idx

    def series(topic: str, extract: Callable, width: int) -> np.ndarray:
        s = decode_series(contents, decode, topic, extract, width)
        idx = picked(s)
        return np.zeros((n, width)) if idx is None else s.values[idx]

    def reference_state(m: Any) -> list[float]:
        p, phi = m.pose.pose.position, yaw(m.pose.pose.orientation)
        t = m.twist.twist
        v = body_to_world(phi, np.array([t.linear.x, t.linear.y, t.angular.z]))
        return [p.x, p.y, phi, *v.tolist()]

    t0 = stamps[0]
    times = (stamps - t0) / 1e9
    on_grid = sample_time_s is not None and t0 == 0 and np.allclose(times, sample_time_s * np.arange(n), atol=1e-9)
    if reference is not None and on_grid:
        reference_rows = reference.horizon(0.0, n - 1, sample_time_s)  # the batch runner's own call
    else:
        reference_rows = series("/reference/odom", reference_state, 6)
    twist = lambda m: [m.twist.linear.x, m.twist.linear.y, m.twist.angular.z]  # noqa: E731
    torque_log = decode_series(contents, decode, "/mpc/torque", _wheels(wheel_joints, "effort"), 4)
    torque_idx = picked(torque_log)
    torque = np.zeros((n, 4)) if torque_idx is None else torque_log.values[torque_idx]
    command_idx = picked(commands)  # the command in effect at each row
    wheel_command = commands.values[command_idx]
    # What the controller sent before the first row's command and torque (a real-time log starts while it
    # already runs: its first row is not its first step); zeros when nothing was (the base starts at rest).
    before = None if torque_idx is None else torque_log.index_before(int(torque_log.stamps[torque_idx[0]]))
    torque_before = np.zeros(4) if before is None else torque_log.values[before]
    command_before = commands.index_before(int(commands.stamps[command_idx[0]]))
    steps = step_status(contents, decode)
    solve, step, solved, compensated, reasons = _step_figures(steps, commands, stamps, exact)
    return RunLog(
        controller=controller,
        scenario=scenario_name,
        run_index=run_index,
        time_s=times,
        pose=rows.values[keep],
        reference=reference_rows,
        wheel_command=wheel_command,
        disturbance=series("/sim/disturbance", twist, 3),
        # A non-finite estimate is the lockstep observer's "none for t_k": not fed forward, as zeros in the batch.
        estimate=np.nan_to_num(series("/disturbance_estimate", twist, 3), nan=0.0, posinf=0.0, neginf=0.0),
        torque=torque,
        torque_rate=np.diff(np.vstack([torque_before, torque]), axis=0),
        solve_time_s=solve,
        step_time_s=step,
        solved=solved,
        measured_pose=odom.at(stamps, exact=False) if rows is truth else None,
        compensated=compensated,
        non_finite_commands=0,  # a logged non-finite command is counted by run_metrics from wheel_command itself
        tracker_reasons=reasons,
        previous_wheel_command=None if command_before is None else commands.values[command_before],
        command_time_s=(commands.stamps[command_idx] - t0) / 1e9,
        previous_command_time_s=None if command_before is None else (int(commands.stamps[command_before]) - t0) / 1e9,
    )


def _step_figures(steps: dict[int, dict[str, str]], commands: TopicSeries, stamps: np.ndarray,
                  exact: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
    """Solve and step times, solved and compensated flags, reason counts at each row, from ``/mpc/status``.

    A row's status is the one of the command that answers it (same stamp, or
    the newest earlier command).
    """
    n = len(stamps)
    solve, step = np.zeros(n), np.zeros(n)
    solved, compensated = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
    reasons: dict[str, int] = {}
    order = np.sort(commands.stamps)
    index = np.searchsorted(order, stamps, side="right") - 1
    for i, s in enumerate(stamps):
        key = int(s) if exact else (int(order[index[i]]) if index[i] >= 0 else None)
        values = steps.get(key) if key is not None else None
        if not values:
            continue
        solve[i] = float(values["solve_time_ms"]) * 1e-3
        step[i] = float(values.get("step_time_ms", 0.0)) * 1e-3
        reason = values.get("reason", "ok")
        solved[i] = reason != "solver_failed" and not values.get("solver_status", "").startswith("fallback")
        compensated[i] = values.get("compensation") == "on"
        if reason != "ok":
            reasons[reason] = reasons.get(reason, 0) + 1
    return solve, step, solved, compensated, reasons
