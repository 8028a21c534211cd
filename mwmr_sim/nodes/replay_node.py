"""``replay_node``: publish an MCAP log's serialized messages on their topics with the original timing.

Options (parameters): ``rate`` (x real time), ``start_offset_s`` / ``end_offset_s``
(relative to the first message), ``topics`` / ``exclude``, ``remap``
(``from:=to`` entries), ``loop``, ``clock`` (publish ``/clock`` from the log
times, for nodes with ``use_sim_time``). Each topic is published with the QoS
the log says its publishers offered. A truncated or corrupt file is
reported with how much of it was readable, and what is readable is played.
"""

from __future__ import annotations

import time
from typing import Any

import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from mwmr_control.nodes.conversions import ns_to_stamp
from mwmr_control.nodes.runtime import request_shutdown, run_node, steady_timer
from mwmr_control.validation import ConfigError
from mwmr_sim.mcap_io import LogError, open_log
from mwmr_sim.nodes.recorder_node import import_message_type


def qos_from_metadata(text: str) -> QoSProfile:
    """The first offered profile of a channel's ``offered_qos_profiles`` (reliable, volatile by default)."""
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
    try:
        offered = yaml.safe_load(text) or []
    except yaml.YAMLError:
        offered = []
    if offered:
        first = offered[0]
        rel = str(first.get("reliability", "reliable")).lower()
        dur = str(first.get("durability", "volatile")).lower()
        profile.reliability = ReliabilityPolicy.BEST_EFFORT if rel in ("best_effort", "2") else \
            ReliabilityPolicy.RELIABLE
        profile.durability = DurabilityPolicy.TRANSIENT_LOCAL if dur in ("transient_local", "1") else \
            DurabilityPolicy.VOLATILE
    return profile


class ReplayNode(Node):
    """Plays one MCAP file."""

    def __init__(self) -> None:
        super().__init__("replay_node")
        d = ParameterDescriptor
        self.declare_parameter("input", "", d(description="MCAP file to play", read_only=True))
        self.declare_parameter("rate", 1.0, d(description="playback speed, x real time (> 0)", read_only=True))
        self.declare_parameter("start_offset_s", 0.0, d(description="skip messages before this [s] after the first",
                                                        read_only=True))
        self.declare_parameter("end_offset_s", -1.0, d(description="stop after this [s] after the first; < 0: end",
                                                       read_only=True))
        self.declare_parameter("topics", [""], d(description="only these topics; empty: all", read_only=True))
        self.declare_parameter("exclude", [""], d(description="never these topics", read_only=True))
        self.declare_parameter("remap", [""], d(description="'from:=to' topic renames", read_only=True))
        self.declare_parameter("loop", False, d(description="play again from the start at the end", read_only=True))
        self.declare_parameter("clock", False, d(description="publish /clock from the log times", read_only=True))
        self.declare_parameter("wait_for_subscribers_s", 0.0, d(
            description="wait up to this long [s] for every played topic to have a subscriber", read_only=True))
        path = str(self.get_parameter("input").value)
        rate = float(self.get_parameter("rate").value)
        if not path:
            raise ConfigError("input = '' is invalid: allowed a path to an MCAP file")
        if not rate > 0.0:
            raise ConfigError(f"rate = {rate!r} is invalid: allowed > 0")
        try:
            contents = open_log(path)
        except LogError as exc:
            raise ConfigError(str(exc)) from None
        if not contents.complete:
            self.get_logger().warn(f"{path}: {contents.describe()}; playing what is readable")
        include = {t for t in self.get_parameter("topics").value if t}
        exclude = {t for t in self.get_parameter("exclude").value if t}
        remap = {}
        for entry in self.get_parameter("remap").value:
            if not entry:
                continue
            if ":=" not in entry:
                raise ConfigError(f"remap = {entry!r} is invalid: allowed 'from:=to'")
            src, dst = entry.split(":=", 1)
            remap[src] = dst
        first = min((m.log_time_ns for m in contents.messages), default=0)
        start_ns = first + int(float(self.get_parameter("start_offset_s").value) * 1e9)
        end_offset = float(self.get_parameter("end_offset_s").value)
        end_ns = first + int(end_offset * 1e9) if end_offset >= 0 else None
        self.messages = sorted(
            (m for m in contents.messages
             if (not include or m.topic in include) and m.topic not in exclude
             and m.log_time_ns >= start_ns and (end_ns is None or m.log_time_ns <= end_ns)),
            key=lambda m: m.log_time_ns)
        self._topic_publishers: dict[str, Any] = {}
        qos_text = self._channel_qos(path)
        for topic in {m.topic for m in self.messages}:
            type_name = contents.channels[topic]
            try:
                msg_type = import_message_type(type_name)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warn(f"skipping {topic}: message type {type_name} is not installed")
                continue
            self._topic_publishers[topic] = self.create_publisher(msg_type, remap.get(topic, topic),
                                                           qos_from_metadata(qos_text.get(topic, "")))
        self.messages = [m for m in self.messages if m.topic in self._topic_publishers]
        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if self.get_parameter("clock").value else None
        self.rate = rate
        self.loop = bool(self.get_parameter("loop").value)
        self.published = 0
        self._wait_s = float(self.get_parameter("wait_for_subscribers_s").value)
        self._created = time.monotonic()
        self._timer = steady_timer(self, 0.01, self._play)
        self.get_logger().info(f"replaying {len(self.messages)} messages on {len(self._topic_publishers)} topics "
                               f"from {path} at {rate:g}x")

    @staticmethod
    def _channel_qos(path: str) -> dict[str, str]:
        from mcap.reader import make_reader

        try:
            with open(path, "rb") as handle:
                summary = make_reader(handle).get_summary()
            return {c.topic: c.metadata.get("offered_qos_profiles", "") for c in summary.channels.values()}
        except Exception:  # noqa: BLE001 - damaged file: defaults
            return {}

    def _play(self) -> None:
        """Runs once: plays the whole log (looping if asked), then ends the process."""
        if self._wait_s > 0 and time.monotonic() - self._created < self._wait_s:
            if any(p.get_subscription_count() == 0 for p in self._topic_publishers.values()):
                return
        self._timer.cancel()
        while True:
            self._play_once()
            if not self.loop:
                break
        self.get_logger().info(f"replay finished: {self.published} messages published")
        request_shutdown(self, 0)

    def _play_once(self) -> None:
        if not self.messages:
            return
        first = self.messages[0].log_time_ns
        wall_start = time.monotonic()
        last_clock = None
        for m in self.messages:
            due = wall_start + (m.log_time_ns - first) / 1e9 / self.rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if self.clock_pub is not None and m.log_time_ns != last_clock:
                self.clock_pub.publish(Clock(clock=ns_to_stamp(m.log_time_ns)))
                last_clock = m.log_time_ns
            self._topic_publishers[m.topic].publish(m.data)
            self.published += 1


def main(args: list[str] | None = None) -> int:
    return run_node("replay_node", ReplayNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
