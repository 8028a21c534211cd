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
from mwmr_sim.batch import RunLog
from mwmr_sim.mcap_io import LogContents



STEP_STATUS_TOPIC = "/mpc/status"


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
        if len(self.stamps) == 0:
            return None
        order = np.argsort(self.stamps, kind="stable")
        s, v = self.stamps[order], self.values[order]
        idx = np.searchsorted(s, stamps, side="right") - 1
        if exact:
            idx_exact = np.searchsorted(s, stamps, side="left")
            ok = (idx_exact < len(s)) & (s[np.minimum(idx_exact, len(s) - 1)] == stamps)
            if not ok.all():
                return None
            return v[idx_exact]
        idx = np.clip(idx, 0, len(s) - 1)
        return v[idx]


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
                          wheel_joints: tuple[str, ...] = DEFAULT_WHEEL_JOINTS) -> RunLog:
    """Reassemble a :class:`RunLog` from a log of the four-node system.

    Raises
    ------
    ValueError
        When the log has no odometry or no wheel commands.
    """
    decode = make_decoder(contents)
    odom = decode_series(contents, decode, "/odom", lambda m: [m.pose.pose.position.x, m.pose.pose.position.y,
                                                               yaw(m.pose.pose.orientation)], 3)
    if len(odom.stamps) == 0:
        raise ValueError("the log has no /odom messages")
    stamps = odom.stamps
    commands = decode_series(contents, decode, "/wheel_commands", _wheels(wheel_joints, "velocity"), 4)
    if len(commands.stamps) == 0:
        raise ValueError("the log has no /wheel_commands messages")
    exact = commands.at(stamps, exact=True) is not None
    if exact:
        keep = np.ones(len(stamps), dtype=bool)
    else:
        keep = stamps >= commands.stamps.min()
        stamps = stamps[keep]
    n = len(stamps)

    def series(topic: str, extract: Callable, width: int) -> np.ndarray:
        s = decode_series(contents, decode, topic, extract, width)
        values = s.at(stamps, exact) if len(s.stamps) else None
        if values is None and exact and len(s.stamps):
            values = s.at(stamps, exact=False)
        return np.zeros((n, width)) if values is None else values

    def reference_state(m: Any) -> list[float]:
        p, phi = m.pose.pose.position, yaw(m.pose.pose.orientation)
        t = m.twist.twist
        v = body_to_world(phi, np.array([t.linear.x, t.linear.y, t.angular.z]))
        return [p.x, p.y, phi, *v.tolist()]

    reference = series("/reference/odom", reference_state, 6)
    disturbance = series("/sim/disturbance", lambda m: [m.twist.linear.x, m.twist.linear.y, m.twist.angular.z], 3)
    estimate = series("/disturbance_estimate", lambda m: [m.twist.linear.x, m.twist.linear.y, m.twist.angular.z], 3)
    torque = series("/mpc/torque", _wheels(wheel_joints, "effort"), 4)
    torque_rate = np.diff(np.vstack([np.zeros((1, 4)), torque]), axis=0)
    solve = np.zeros(n)
    step = np.zeros(n)
    solved = np.ones(n, dtype=bool)
    steps = step_status(contents, decode)
    for i, s in enumerate(stamps):
        values = steps.get(int(s))
        if values:
            solve[i] = float(values["solve_time_ms"]) * 1e-3
            step[i] = float(values.get("step_time_ms", 0.0)) * 1e-3
            solved[i] = values.get("reason") != "solver_failed" and \
                not values.get("solver_status", "").startswith("fallback")
    t0 = stamps[0]
    return RunLog(
        controller=controller,
        scenario=scenario_name,
        run_index=run_index,
        time_s=(stamps - t0) / 1e9,
        pose=odom.values[keep],
        reference=reference,
        wheel_command=commands.at(stamps, exact),
        disturbance=disturbance,
        estimate=estimate,
        torque=torque,
        torque_rate=torque_rate,
        solve_time_s=solve,
        step_time_s=step,
        solved=solved,
    )
