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
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from mwmr_control.frames import NS_PER_S
from mwmr_control.nodes.conversions import LOCKSTEP_DEPTH, ns_to_stamp
from mwmr_control.nodes.params import ExplainedParameters, declare_schema, refuse_unknown_parameters
from mwmr_control.nodes.runtime import request_shutdown, run_node, steady_timer
from mwmr_control.validation import ConfigError
from mwmr_sim.mcap_io import LogError, import_message_type, open_log
from mwmr_sim.nodes.options import REPLAY_NODE, ReplayOptions

WAIT_POLL_S = 0.01  # how often the timer looks for subscribers before playing [s]
MIN_TIMER_S = 1e-4  # shortest re-arm of the playback timer [s]


def qos_from_metadata(text: str) -> QoSProfile:
    """The first offered profile of a channel's ``offered_qos_profiles`` (reliable, volatile by default)."""
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOCKSTEP_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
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


class ReplayNode(ExplainedParameters, Node):
    """Plays one MCAP file (or rosbag2 folder), read once, from a timer that never blocks the executor."""

    def __init__(self) -> None:
        super().__init__("replay_node")
        self.options: ReplayOptions = declare_schema(self, REPLAY_NODE)[ReplayOptions].build()
        refuse_unknown_parameters(self)
        path = self.options.input
        if not path:
            raise ConfigError("input = '' is invalid: allowed a path to an MCAP file or rosbag2 folder")
        try:
            contents = open_log(path)
        except LogError as exc:
            raise ConfigError(str(exc)) from None
        if not contents.complete:
            self.get_logger().warn(f"{path}: {contents.describe()}; playing what is readable")
        self.messages = self._select(contents.messages)
        remap = self._remap_table()
        channel_metadata = contents.channel_metadata
        self._topic_publishers: dict[str, Any] = {}
        for topic in {m.topic for m in self.messages}:
            type_name = contents.channels[topic]
            try:
                msg_type = import_message_type(type_name)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warn(f"skipping {topic}: message type {type_name} is not installed")
                continue
            qos = qos_from_metadata(channel_metadata.get(topic, {}).get("offered_qos_profiles", ""))
            self._topic_publishers[topic] = self.create_publisher(msg_type, remap.get(topic, topic), qos)
        self.messages = [m for m in self.messages if m.topic in self._topic_publishers]
        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if self.options.clock else None
        self.published = 0
        self._created = time.monotonic()
        self._play_start: float | None = None  # monotonic time of the first message of this pass
        self._next = 0
        self._last_clock: int | None = None
        self._timer = steady_timer(self, WAIT_POLL_S, self._tick)
        self.get_logger().info(f"replaying {len(self.messages)} messages on {len(self._topic_publishers)} topics "
                               f"from {path} at {self.options.rate:g}x")

    def _select(self, messages: list) -> list:
        """The messages to play, by topic and time window, in log-time order."""
        o = self.options
        include, exclude = set(o.topics), set(o.exclude)
        first = min((m.log_time_ns for m in messages), default=0)
        start_ns = first + int(o.start_offset_s * NS_PER_S)
        end_ns = first + int(o.end_offset_s * NS_PER_S) if o.end_offset_s >= 0 else None
        return sorted((m for m in messages
                       if (not include or m.topic in include) and m.topic not in exclude
                       and m.log_time_ns >= start_ns and (end_ns is None or m.log_time_ns <= end_ns)),
                      key=lambda m: m.log_time_ns)

    def _remap_table(self) -> dict[str, str]:
        remap = {}
        for entry in self.options.remap:
            if ":=" not in entry:
                raise ConfigError(f"remap = {entry!r} is invalid: allowed 'from:=to'")
            src, dst = entry.split(":=", 1)
            remap[src] = dst
        return remap

    def _due(self, index: int) -> float:
        """Monotonic time at which message ``index`` of this pass is due."""
        first = self.messages[0].log_time_ns
        return self._play_start + (self.messages[index].log_time_ns - first) / NS_PER_S / self.options.rate

    def _tick(self) -> None:
        """Publish every message that is due, then sleep (in the timer) until the next one."""
        if self._play_start is None:
            waited = time.monotonic() - self._created
            if waited < self.options.wait_for_subscribers_s and any(
                    p.get_subscription_count() == 0 for p in self._topic_publishers.values()):
                return
            if not self.messages:
                self._finish()
                return
            self._play_start, self._next = time.monotonic(), 0
        now = time.monotonic()
        while self._next < len(self.messages) and self._due(self._next) <= now:
            self._publish(self.messages[self._next])
            self._next += 1
        if self._next == len(self.messages):
            if not self.options.loop:
                self._finish()
                return
            self._play_start, self._next = time.monotonic(), 0
        delay = max(self._due(self._next) - time.monotonic(), MIN_TIMER_S)
        self._timer.timer_period_ns = int(delay * NS_PER_S)
        self._timer.reset()

    def _publish(self, message: Any) -> None:
        if self.clock_pub is not None and message.log_time_ns != self._last_clock:
            self.clock_pub.publish(Clock(clock=ns_to_stamp(message.log_time_ns)))
            self._last_clock = message.log_time_ns
        self._topic_publishers[message.topic].publish(message.data)
        self.published += 1

    def _finish(self) -> None:
        self._timer.cancel()
        self.get_logger().info(f"replay finished: {self.published} messages published")
        request_shutdown(self, 0)


def main(args: list[str] | None = None) -> int:
    return run_node("replay_node", ReplayNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
