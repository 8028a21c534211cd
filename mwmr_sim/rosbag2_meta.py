"""rosbag2's bag metadata (Jazzy, version 9) and REP-2011 type hashes, without rclpy.

What Jazzy's ``rosbag2_storage_mcap`` puts in an MCAP file besides messages
(rosbag2 0.26.x, ``rosbag2_storage_mcap/src/mcap_storage.cpp``):

* channel metadata ``offered_qos_profiles`` (a YAML list as text) and
  ``topic_type_hash`` (``RIHS01_<sha256 hex>``, ``""`` when unknown);
* a metadata record named ``rosbag2`` with one key ``serialized_metadata``:
  the ``BagMetadata`` YAML of ``rosbag2_storage/yaml.hpp``, written when the
  file is opened (no messages yet) and again when it is closed.

A bag folder's ``metadata.yaml`` holds the same mapping under the key
``rosbag2_bagfile_information``. Times are integer nanoseconds; a bag without
messages has ``starting_time`` = int64 max, as rosbag2 writes it.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

JAZZY_METADATA_VERSION = 9
NO_MESSAGE_TIME_NS = 2**63 - 1  # std::chrono::nanoseconds::max(): rosbag2's start time before any message
DURATION_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE as sec / nsec


def full_qos_profile(profile: Mapping[str, Any]) -> dict[str, Any]:
    """One offered QoS profile with every key rosbag2 writes, in its order (version 9 strings).

    Parameters
    ----------
    profile : mapping
        Any of ``history`` (keep_last / keep_all), ``depth``, ``reliability``
        (reliable / best_effort), ``durability`` (volatile / transient_local),
        ``deadline`` / ``lifespan`` / ``liveliness_lease_duration`` (``{sec, nsec}``),
        ``liveliness`` (automatic / manual_by_topic), ``avoid_ros_namespace_conventions``.
        Missing durations are infinite.
    """
    return {
        "history": profile.get("history", "keep_last"),
        "depth": int(profile.get("depth", 10)),
        "reliability": profile.get("reliability", "reliable"),
        "durability": profile.get("durability", "volatile"),
        "deadline": dict(profile.get("deadline", DURATION_INFINITE)),
        "lifespan": dict(profile.get("lifespan", DURATION_INFINITE)),
        "liveliness": profile.get("liveliness", "automatic"),
        "liveliness_lease_duration": dict(profile.get("liveliness_lease_duration", DURATION_INFINITE)),
        "avoid_ros_namespace_conventions": bool(profile.get("avoid_ros_namespace_conventions", False)),
    }


@lru_cache(maxsize=None)
def _hash_from_json(json_path: Path, type_name: str) -> str:
    data = json.loads(json_path.read_text())
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == type_name:
            return str(entry["hash_string"])
    return ""


def type_description_hash(type_name: str, share_dirs: Sequence[Path]) -> str:
    """The REP-2011 type hash ``RIHS01_<sha256>`` of ``pkg/msg/Type``, or ``""`` if not installed.

    Read from the type-description file ``share/<pkg>/msg/<Type>.json`` that
    rosidl generates next to the ``.msg`` (its ``type_hashes`` list); it is the
    value rclpy reports as ``TopicEndpointInfo.topic_type_hash``.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (``pkg/Type`` is accepted).
    share_dirs : sequence of Path
        ``share`` folders to search, in order.
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        return ""
    full = "/".join(parts)
    for directory in share_dirs:
        path = Path(directory) / parts[0] / parts[1] / f"{parts[2]}.json"
        if path.exists():
            try:
                return _hash_from_json(path, full)
            except (OSError, ValueError, KeyError):
                return ""
    return ""


@dataclass
class TopicInformation:
    """One entry of ``topics_with_message_count``."""

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ""
    serialization_format: str = "cdr"
    message_count: int = 0


@dataclass
class FileInformation:
    """One entry of ``files``: a storage file of the bag."""

    path: str
    starting_time_ns: int = NO_MESSAGE_TIME_NS
    duration_ns: int = 0
    message_count: int = 0


@dataclass
class BagMetadata:
    """rosbag2's ``BagMetadata`` (``bag_metadata.hpp``); ``bag_size`` is never serialized, so absent."""

    version: int = JAZZY_METADATA_VERSION
    storage_identifier: str = "mcap"
    duration_ns: int = 0
    starting_time_ns: int = NO_MESSAGE_TIME_NS
    message_count: int = 0
    topics: list[TopicInformation] = field(default_factory=list)
    compression_format: str = ""
    compression_mode: str = ""
    relative_file_paths: list[str] = field(default_factory=list)
    files: list[FileInformation] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ""

    def to_mapping(self) -> dict[str, Any]:
        """The mapping rosbag2 encodes (``convert<BagMetadata>::encode``), keys in its order."""
        return {
            "version": self.version,
            "storage_identifier": self.storage_identifier,
            "duration": {"nanoseconds": self.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": self.starting_time_ns},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                                    "offered_qos_profiles": [full_qos_profile(q) for q in t.offered_qos_profiles],
                                    "type_description_hash": t.type_description_hash},
                 "message_count": t.message_count}
                for t in self.topics],
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": list(self.relative_file_paths),
            "files": [{"path": f.path, "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                       "duration": {"nanoseconds": f.duration_ns}, "message_count": f.message_count}
                      for f in self.files],
            # yaml-cpp encodes an empty map as null (~); rosbag2 and rosbags read both
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": self.ros_distro,
        }

    def serialized(self) -> str:
        """The text of the ``rosbag2`` MCAP metadata record's ``serialized_metadata`` key."""
        return dump_yaml(self.to_mapping())

    def metadata_yaml(self) -> str:
        """A bag folder's ``metadata.yaml`` text."""
        return dump_yaml({"rosbag2_bagfile_information": self.to_mapping()})

    @classmethod
    def from_mapping(cls, node: Mapping[str, Any]) -> "BagMetadata":
        """Decode as rosbag2 does (``convert<BagMetadata>::decode``): fields by version.

        Raises
        ------
        ValueError
            A required key is missing or has the wrong type (the message names it).
        """
        try:
            version = int(node["version"])
            out = cls(version=version, storage_identifier=str(node["storage_identifier"]),
                      duration_ns=int(node["duration"]["nanoseconds"]),
                      starting_time_ns=int(node["starting_time"]["nanoseconds_since_epoch"]),
                      message_count=int(node["message_count"]),
                      relative_file_paths=[str(p) for p in node["relative_file_paths"] or []])
            out.topics = [_topic_from_mapping(t, version) for t in node["topics_with_message_count"] or []]
            if version >= 3:  # fields introduced by rosbag2_compression
                out.compression_format = str(node.get("compression_format") or "")
                out.compression_mode = str(node.get("compression_mode") or "")
            if version >= 5:
                out.files = [FileInformation(str(f["path"]), int(f["starting_time"]["nanoseconds_since_epoch"]),
                                             int(f["duration"]["nanoseconds"]), int(f["message_count"]))
                             for f in node.get("files") or []]
            if version >= 6:
                out.custom_data = {str(k): str(v) for k, v in (node.get("custom_data") or {}).items()}
            if version >= 8:
                out.ros_distro = str(node.get("ros_distro") or "")
        except KeyError as exc:
            raise ValueError(f"bag metadata has no key {exc}") from None
        except (TypeError, AttributeError, ValueError) as exc:
            raise ValueError(f"bag metadata is malformed ({exc})") from None
        return out

    @classmethod
    def from_yaml(cls, text: str) -> "BagMetadata":
        """Parse ``serialized_metadata`` or a whole ``metadata.yaml`` (``rosbag2_bagfile_information``)."""
        try:
            node = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"not YAML ({str(exc).splitlines()[0]})") from None
        if isinstance(node, dict) and "rosbag2_bagfile_information" in node:
            node = node["rosbag2_bagfile_information"]
        if not isinstance(node, dict):
            raise ValueError("not a rosbag2 bag metadata mapping")
        return cls.from_mapping(node)


def _topic_from_mapping(node: Mapping[str, Any], version: int) -> TopicInformation:
    meta = node["topic_metadata"]
    qos: Any = []
    if version >= 9:
        qos = meta.get("offered_qos_profiles") or []
    elif version >= 4:  # before Jazzy: a YAML document inside a string, enums as integers
        qos = yaml.safe_load(meta.get("offered_qos_profiles") or "") or []
    return TopicInformation(
        name=str(meta["name"]), type=str(meta["type"]),
        offered_qos_profiles=[dict(q) for q in qos],
        type_description_hash=str(meta.get("type_description_hash") or "") if version >= 7 else "",
        serialization_format=str(meta["serialization_format"]), message_count=int(node["message_count"]))


def default_ros_distro() -> str:
    """``ROS_DISTRO`` as rosbag2 records it; ``jazzy`` (what this package runs on) when the variable is unset."""
    return os.environ.get("ROS_DISTRO") or "jazzy"


class _BlockDumper(yaml.SafeDumper):
    """Indents sequences under their key, as yaml-cpp (rosbag2) does; the YAML meaning is the same."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:  # noqa: ARG002
        super().increase_indent(flow, False)


def dump_yaml(node: Any) -> str:
    """Block-style YAML, keys in insertion order."""
    return yaml.dump(node, Dumper=_BlockDumper, sort_keys=False, default_flow_style=False, allow_unicode=True,
                     width=10_000)


def merge_file_metadata(parts: Sequence[BagMetadata]) -> BagMetadata:
    """The bag metadata of several split files, each described by its own (single-file) metadata.

    What rosbag2's writer holds at close for a split bag: files and paths in
    order, message counts summed per topic, the earliest start and the
    latest end. Topic QoS and hash come from the first file that has the topic.
    """
    if not parts:
        raise ValueError("no files to merge")
    topics: dict[str, TopicInformation] = {}
    for part in parts:
        for t in part.topics:
            if t.name in topics:
                topics[t.name].message_count += t.message_count
            else:
                topics[t.name] = TopicInformation(t.name, t.type, list(t.offered_qos_profiles),
                                                  t.type_description_hash, t.serialization_format, t.message_count)
    counted = [p for p in parts if p.message_count]
    start = min((p.starting_time_ns for p in counted), default=NO_MESSAGE_TIME_NS)
    end = max((p.starting_time_ns + p.duration_ns for p in counted), default=start)
    first = parts[0]
    return BagMetadata(
        version=first.version, storage_identifier=first.storage_identifier, duration_ns=end - start if counted else 0,
        starting_time_ns=start, message_count=sum(p.message_count for p in parts), topics=list(topics.values()),
        compression_format=first.compression_format, compression_mode=first.compression_mode,
        relative_file_paths=[r for p in parts for r in p.relative_file_paths],
        files=[f for p in parts for f in p.files], custom_data=dict(first.custom_data), ros_distro=first.ros_distro)
