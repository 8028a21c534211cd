"""MCAP files in rosbag2's layout, without rclpy (DESIGN.md §3).

Writing follows Jazzy's ``rosbag2_storage_mcap`` (rosbag2 0.26.x):

* profile ``ros2``, message encoding ``cdr``, schema encoding ``ros2msg``;
* schema text: the type's ``.msg`` file followed, for every dependency, by a
  line of 80 ``=``, a ``MSG: pkg/Type`` line and that type's ``.msg`` text;
* channel metadata ``offered_qos_profiles`` (the publishers' QoS as a YAML
  list) and ``topic_type_hash`` (``RIHS01_...``, from the installed type
  description; ``""`` if unknown);
* a ``rosbag2`` metadata record (key ``serialized_metadata``: the bag
  metadata YAML, :mod:`mwmr_sim.rosbag2_meta`) at the start and, with the
  final counts, at close;
* integer-nanosecond log and publish times.

Reading: :func:`open_log` checks a file and reports how much of it is
readable, so a truncated file (a killed recorder) still yields its messages;
a rosbag2 bag folder (``metadata.yaml`` and split files) is read by
:mod:`mwmr_sim.bag_folder`.
"""

from __future__ import annotations

import importlib
import io
import os
import re
import sys
from pathlib import Path
from typing import Any, Sequence

from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from mwmr_sim import bag_folder
from mwmr_sim.log_contents import LogContents, LogError, LoggedMessage
from mwmr_sim.rosbag2_meta import (BagMetadata, FileInformation, TopicInformation, default_ros_distro,
                                   full_qos_profile)
from mwmr_sim.rosbag2_meta import type_description_hash as _type_hash_in

__all__ = ["COMPRESSION", "LogContents", "LogError", "LoggedMessage", "Ros2McapWriter", "message_definition",
           "open_log", "open_mcap_file", "qos_yaml", "type_description_hash"]

SEPARATOR = "=" * 80
PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "string", "wstring", "time", "duration",
}
COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG2_RECORD = "rosbag2"  # name of the MCAP metadata record holding the bag metadata


def share_dirs() -> list[Path]:
    """Where ``<pkg>/msg/<Type>.msg`` files are looked up: AMENT_PREFIX_PATH, then this Python's prefix."""
    dirs = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    dirs.append(Path(sys.prefix) / "share")
    return dirs


def _normalise(type_name: str) -> tuple[str, str]:
    parts = type_name.split("/")
    if len(parts) == 3:
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f"not a ROS message type name: {type_name!r}")


def msg_text(package: str, name: str) -> str:
    """The ``.msg`` source of ``package/name``."""
    for directory in share_dirs():
        path = directory / package / "msg" / f"{name}.msg"
        if path.exists():
            return path.read_text()
    raise FileNotFoundError(f"no {package}/msg/{name}.msg under {', '.join(map(str, share_dirs()))}")


def _field_types(package: str, text: str) -> list[tuple[str, str]]:
    """Non-primitive field types of a ``.msg`` text, in order."""
    out = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) < 2 or "=" in tokens[1] or (len(tokens) > 2 and tokens[2].startswith("=")):
            continue  # constant
        base = re.sub(r"\[.*\]$", "", tokens[0])
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVES:
            continue
        if base == "Header":
            out.append(("std_msgs", "Header"))
        elif "/" in base:
            out.append(_normalise(base))
        else:
            out.append((package, base))
    return out


def import_message_type(type_name: str) -> Any:
    """The Python class of ``pkg/msg/Type`` (needs the message package installed, not rclpy)."""
    package, name = _normalise(type_name)
    return getattr(importlib.import_module(f"{package}.msg"), name)


def message_definition(type_name: str) -> str:
    """rosbag2-style ``ros2msg`` schema text with every dependency appended."""
    package, name = _normalise(type_name)
    main = msg_text(package, name)
    seen: set[tuple[str, str]] = {(package, name)}
    order: list[tuple[str, str, str]] = []

    def visit(pkg: str, text: str) -> None:
        for dep in _field_types(pkg, text):
            if dep in seen:
                continue
            seen.add(dep)
            dep_text = msg_text(*dep)
            order.append((dep[0], dep[1], dep_text))
            visit(dep[0], dep_text)

    visit(package, main)
    parts = [main.rstrip("\n")]
    for pkg, dep_name, text in order:
        parts.append(f"{SEPARATOR}\nMSG: {pkg}/{dep_name}\n{text.rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


def type_description_hash(type_name: str) -> str:
    """The REP-2011 hash ``RIHS01_<sha256>`` of an installed message type (``""`` if not found).

    Equals what rclpy reports as ``TopicEndpointInfo.topic_type_hash`` for a
    publisher of that type; read from ``share/<pkg>/msg/<Type>.json``.
    """
    return _type_hash_in(type_name, share_dirs())


def qos_yaml(profiles: Sequence[dict[str, Any]]) -> str:
    """``offered_qos_profiles`` text: a YAML list as rosbag2 (Jazzy, version 9) writes it.

    Each profile: ``history`` (keep_last/keep_all), ``depth``, ``reliability``
    (reliable/best_effort), ``durability`` (volatile/transient_local),
    ``liveliness``; durations are written as infinite unless given
    (see :func:`mwmr_sim.rosbag2_meta.full_qos_profile`).
    """
    lines = []
    for given in profiles:
        p = full_qos_profile(given)
        lines.append(f"- history: {p['history']}")
        lines.append(f"  depth: {p['depth']}")
        lines.append(f"  reliability: {p['reliability']}")
        lines.append(f"  durability: {p['durability']}")
        for key in ("deadline", "lifespan"):
            lines.append(f"  {key}:\n    sec: {p[key]['sec']}\n    nsec: {p[key]['nsec']}")
        lines.append(f"  liveliness: {p['liveliness']}")
        d = p["liveliness_lease_duration"]
        lines.append(f"  liveliness_lease_duration:\n    sec: {d['sec']}\n    nsec: {d['nsec']}")
        avoid = "true" if p["avoid_ros_namespace_conventions"] else "false"
        lines.append(f"  avoid_ros_namespace_conventions: {avoid}")
    return "\n".join(lines) + ("\n" if lines else "")


class Ros2McapWriter:
    """Write serialized ROS 2 messages to one MCAP file in rosbag2's (Jazzy) layout.

    Parameters
    ----------
    path : Path
        Output file; must not exist (nothing is ever overwritten).
    compression : str
        ``zstd``, ``lz4`` or ``none`` (per chunk, inside the file; the bag
        metadata's ``compression_mode`` stays empty, as for rosbag2's MCAP
        chunk compression).
    chunk_size_bytes : int
        A chunk is closed (and written out) when it reaches this size.
    custom_data : dict, optional
        The bag metadata's ``custom_data`` (str -> str), as ``ros2 bag record --custom-data``.
    ros_distro : str, optional
        The bag metadata's ``ros_distro``; default ``$ROS_DISTRO`` or ``jazzy``.

    Use as a context manager; :meth:`flush` closes the current chunk, which
    bounds what a crash can lose.
    """

    def __init__(self, path: Path, compression: str = "zstd", chunk_size_bytes: int = 256 * 1024,
                 custom_data: dict[str, str] | None = None, ros_distro: str | None = None) -> None:
        self.path = Path(path)
        if compression not in COMPRESSION:
            raise ValueError(f"compression = {compression!r} is invalid: allowed {', '.join(COMPRESSION)}")
        self._stream = open(self.path, "xb")  # "x": refuse to overwrite
        self._writer = Writer(self._stream, chunk_size=chunk_size_bytes, compression=COMPRESSION[compression])
        from mwmr_control import __version__

        self._writer.start(profile="ros2", library=f"mwmr_control {__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._topics: dict[int, TopicInformation] = {}
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._ros_distro = default_ros_distro() if ros_distro is None else ros_distro
        self.message_count = 0
        self._closed = False
        # rosbag2's writer stores the (still empty) bag metadata right after opening a file, too
        self._write_bag_record()

    def __enter__(self) -> "Ros2McapWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add_channel(self, topic: str, type_name: str, offered_qos: Sequence[dict[str, Any]] = (),
                    definition: str | None = None, type_hash: str | None = None) -> int:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``); returns the channel id.

        Parameters
        ----------
        offered_qos : sequence of dict
            The publishers' QoS (keys of :func:`mwmr_sim.rosbag2_meta.full_qos_profile`).
        definition : str, optional
            Schema text; default :func:`message_definition`.
        type_hash : str, optional
            ``RIHS01_...``; default the installed type description's (:func:`type_description_hash`).
        """
        if topic in self._channels:
            return self._channels[topic]
        if type_name not in self._schemas:
            text = definition if definition is not None else message_definition(type_name)
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=text.encode())
        digest = type_description_hash(type_name) if type_hash is None else str(type_hash)
        channel = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": qos_yaml(offered_qos), "topic_type_hash": digest})
        self._channels[topic] = channel
        self._sequence[channel] = 0
        self._topics[channel] = TopicInformation(topic, type_name, [full_qos_profile(q) for q in offered_qos], digest)
        return channel

    def write(self, channel: int, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message; times in integer nanoseconds."""
        log_time_ns = int(log_time_ns)
        self._writer.add_message(channel_id=channel, log_time=log_time_ns, data=bytes(data),
                                 publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                                 sequence=self._sequence[channel])
        self._sequence[channel] += 1
        self._topics[channel].message_count += 1
        self.message_count += 1
        # rosbag2's starting_time and duration are over the log (receive) times
        self._first_ns = log_time_ns if self._first_ns is None else min(self._first_ns, log_time_ns)
        self._last_ns = log_time_ns if self._last_ns is None else max(self._last_ns, log_time_ns)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (e.g. the scenario and parameters of the run).

        The name ``rosbag2`` is the writer's own (the bag metadata); it is refused.
        """
        if name == ROSBAG2_RECORD:
            raise ValueError(f"metadata name {name!r} is reserved for the bag metadata")
        self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def bag_metadata(self) -> BagMetadata:
        """The bag metadata of this file so far (what the ``rosbag2`` record holds at close)."""
        start = self._first_ns if self._first_ns is not None else BagMetadata().starting_time_ns
        duration = (self._last_ns - self._first_ns) if self._first_ns is not None else 0
        topics = [TopicInformation(t.name, t.type, list(t.offered_qos_profiles), t.type_description_hash,
                                   t.serialization_format, t.message_count) for t in self._topics.values()]
        return BagMetadata(
            duration_ns=duration, starting_time_ns=start, message_count=self.message_count, topics=topics,
            relative_file_paths=[self.path.name],
            files=[FileInformation(self.path.name, start, duration, self.message_count)],
            custom_data=dict(self._custom_data), ros_distro=self._ros_distro)

    def _write_bag_record(self) -> None:
        self._writer.add_metadata(ROSBAG2_RECORD, {"serialized_metadata": self.bag_metadata().serialized()})

    def flush(self) -> None:
        """Close the open chunk and push it to the OS, so a later crash cannot lose it."""
        self._writer.flush()
        self._stream.flush()
        os.fsync(self._stream.fileno())

    def close(self) -> None:
        """Write the final bag metadata and the summary (statistics, indexes), and close the file."""
        if self._closed:
            return
        self._closed = True
        self._write_bag_record()
        self._writer.finish()
        self._stream.close()


def open_log(path: Path) -> LogContents:
    """Read every readable message of an MCAP file or a rosbag2 bag folder, in file order.

    A file with a valid summary is read through it; a file without one (a
    recorder killed before closing) is read record by record up to the first
    damaged byte. A folder (or its ``metadata.yaml``) is read as a rosbag2 bag
    (:func:`mwmr_sim.bag_folder.read_bag_folder`). Raises :class:`LogError`
    (one line, naming the path) for a missing path, a file that is not MCAP,
    or a bag this reader does not support.
    """
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file or folder")
    if path.is_dir():
        return bag_folder.read_bag_folder(path, open_mcap_file)
    if path.name == bag_folder.METADATA_FILE:
        return bag_folder.read_bag_folder(path.parent, open_mcap_file)
    return open_mcap_file(path)


def open_mcap_file(path: Path) -> LogContents:
    """Read one MCAP file (see :func:`open_log`); raises :class:`LogError` if it is not MCAP."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    raw = path.read_bytes()
    if not raw.startswith(MCAP_MAGIC):
        raise LogError(f"{path}: not an MCAP file ({bag_folder.what_file_is(raw)}; {len(raw)} bytes)")
    messages: list[LoggedMessage] = []
    channels: dict[str, str] = {}
    definitions: dict[str, str] = {}
    metadata: dict[str, dict[str, str]] = {}
    channel_metadata: dict[str, dict[str, str]] = {}
    complete, problem = True, None
    try:
        reader = make_reader(io.BytesIO(raw))
        summary = reader.get_summary()
        if summary is None:
            raise ValueError("no summary")
        for channel in summary.channels.values():
            channel_metadata.setdefault(channel.topic, dict(channel.metadata))
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            _collect(schema, channel, message, messages, channels, definitions)
        for record in reader.iter_metadata():
            metadata[record.name] = dict(record.metadata)
    except Exception:  # noqa: BLE001 - fall back to a record-by-record scan
        messages, channels, definitions, metadata, channel_metadata = [], {}, {}, {}, {}
        complete = False
        problem = "no summary or index; truncated?"
        schemas: dict[int, Any] = {}
        channel_records: dict[int, Any] = {}
        try:
            # Record by record: every complete chunk before the damage is read.
            for record in StreamReader(io.BytesIO(raw), skip_magic=False, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channel_records[record.id] = record
                    channel_metadata.setdefault(record.topic, dict(record.metadata))
                elif isinstance(record, Message) and record.channel_id in channel_records:
                    channel = channel_records[record.channel_id]
                    _collect(schemas.get(channel.schema_id), channel, record, messages, channels, definitions)
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
        except Exception as exc:  # noqa: BLE001 - keep what was read before the damage
            problem = f"truncated or damaged after {len(messages)} messages ({type(exc).__name__})"
    return LogContents(messages, channels, definitions, metadata, complete, problem,
                       channel_metadata=channel_metadata, bag_metadata=_bag_record(metadata), files=[path])


def _bag_record(metadata: dict[str, dict[str, str]]) -> BagMetadata | None:
    """The file's ``rosbag2`` record parsed, or None (absent or not parseable: not an error for reading)."""
    text = metadata.get(ROSBAG2_RECORD, {}).get("serialized_metadata")
    if not text:
        return None
    try:
        return BagMetadata.from_yaml(text)
    except ValueError:
        return None


def _collect(schema: Any, channel: Any, message: Any, messages: list, channels: dict, definitions: dict) -> None:
    type_name = schema.name if schema is not None else ""
    channels[channel.topic] = type_name
    if schema is not None:
        definitions[type_name] = schema.data.decode(errors="replace")
    messages.append(LoggedMessage(channel.topic, type_name, message.data, message.log_time, message.publish_time))
