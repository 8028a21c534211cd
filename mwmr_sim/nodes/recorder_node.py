"""``recorder_node``: record ROS 2 topics to MCAP in rosbag2's layout.

Takes serialized messages (``raw=True``: no decode, no re-encode) from a list
of topics or from every topic, including ones that appear later (the graph is
polled). Log time is the receive time on the node's clock (sim time with
``use_sim_time``); publish time is the header stamp where the type starts with
one (read straight from the CDR bytes). The subscription QoS adapts to the
publishers (reliable / transient-local only when all publishers offer it) and
their QoS goes into the channel metadata. Chunks are closed by size and every
``flush_period_s``, which bounds what a SIGKILL or power cut can lose; SIGINT
and SIGTERM close the file with its summary. An existing file is never
overwritten.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mwmr_control.nodes.params import ExplainedParameters, declare_schema, refuse_unknown_parameters
from mwmr_control.nodes.runtime import run_node, steady_timer
from mwmr_control.validation import ConfigError
from mwmr_sim.mcap_io import Ros2McapWriter, import_message_type, message_definition
from mwmr_sim.nodes.options import RECORDER_NODE, RecorderOptions

RECORDER_DEPTH = 2000


def stamp_reader(definition: str):
    """A function extracting the leading stamp [ns] from CDR bytes, or None if the type has none."""
    first = None
    for raw in definition.splitlines():
        line = raw.split("#", 1)[0].strip()
        if line.startswith("=" * 10):
            break
        if line:
            first = line.split()[0]
            break
    if first not in ("std_msgs/Header", "Header", "builtin_interfaces/Time"):
        return None

    def read(data: bytes) -> int | None:
        if len(data) < 12:
            return None
        little = data[1] == 1  # CDR encapsulation: 0x0001 little-endian
        sec, nanosec = struct.unpack("<iI" if little else ">iI", data[4:12])
        return sec * 1_000_000_000 + nanosec

    return read


def _qos_dict(qos: QoSProfile) -> dict[str, Any]:
    def name(policy: Any) -> str:
        return {"KEEP_LAST": "keep_last", "KEEP_ALL": "keep_all", "RELIABLE": "reliable",
                "BEST_EFFORT": "best_effort", "VOLATILE": "volatile", "TRANSIENT_LOCAL": "transient_local",
                "AUTOMATIC": "automatic", "MANUAL_BY_TOPIC": "manual_by_topic"}.get(policy.name, policy.name.lower())

    return {"history": name(qos.history), "depth": qos.depth, "reliability": name(qos.reliability),
            "durability": name(qos.durability), "liveliness": name(qos.liveliness)}


class RecorderNode(ExplainedParameters, Node):
    """Writes every message of the selected topics to one MCAP file."""

    def __init__(self) -> None:
        super().__init__("recorder_node")
        options: RecorderOptions = declare_schema(self, RECORDER_NODE)[RecorderOptions].build()
        refuse_unknown_parameters(self)
        if options.niceness:
            os.nice(options.niceness)
        path = Path(options.output)
        if path.exists():
            raise ConfigError(f"output = {options.output!r} is invalid: the file exists and is never overwritten")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = Ros2McapWriter(path, options.compression, options.chunk_size_bytes)
        if options.metadata_json:
            try:
                metadata = json.loads(options.metadata_json)
            except json.JSONDecodeError as exc:
                raise ConfigError(f"metadata_json is invalid: allowed a JSON object ({exc.msg})") from None
            for name, values in metadata.items():
                self.writer.add_metadata(name, values)
        self.wanted = {self._absolute(t) for t in options.topics if t}
        self.exclude = {self._absolute(t) for t in options.exclude if t}
        self._recorded: dict[str, Any] = {}
        steady_timer(self, options.discovery_period_s, self._discover)
        steady_timer(self, options.flush_period_s, self._flush)
        self._discover()
        self.get_logger().info(f"recording to {path} ({'all topics' if not self.wanted else sorted(self.wanted)})")

    def _absolute(self, topic: str) -> str:
        return topic if topic.startswith("/") else "/" + topic

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or topic in self.exclude:
                continue
            if self.wanted and topic not in self.wanted:
                continue
            infos = [i for i in self.get_publishers_info_by_topic(topic) if i.node_name != self.get_name()]
            if not infos:
                continue
            self._subscribe(topic, types[0], infos)

    def _subscribe(self, topic: str, type_name: str, infos: list) -> None:
        try:
            msg_type = import_message_type(type_name)
            definition = message_definition(type_name)
        except (ImportError, AttributeError, FileNotFoundError, ValueError) as exc:
            self.get_logger().warn(f"cannot record {topic} ({type_name}): {exc}")
            self._recorded[topic] = None
            return
        offered = [i.qos_profile for i in infos]
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECORDER_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        # The publisher's own type hash (rosbag2 records it); the installed type description otherwise.
        live_hash = str(getattr(infos[0], "topic_type_hash", "") or "")
        channel = self.writer.add_channel(topic, type_name, [_qos_dict(q) for q in offered], definition,
                                          type_hash=live_hash if live_hash.startswith("RIHS") else None)
        read_stamp = stamp_reader(definition)

        def on_message(data: bytes, channel: int = channel) -> None:
            log_time = self.get_clock().now().nanoseconds
            publish_time = read_stamp(data) if read_stamp is not None else None
            self.writer.write(channel, data, log_time, publish_time if publish_time is not None else log_time)

        self._recorded[topic] = self.create_subscription(msg_type, topic, on_message, qos, raw=True)
        self.get_logger().info(f"recording {topic} [{type_name}]")

    def _flush(self) -> None:
        self.writer.flush()

    def destroy_node(self) -> None:
        """Close the file with its summary (also on SIGINT / SIGTERM)."""
        try:
            self.writer.close()
            print(f"recorder_node: closed {self.writer.path}: {self.writer.message_count} messages", flush=True)
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node("recorder_node", RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
