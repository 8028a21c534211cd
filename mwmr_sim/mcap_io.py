"""MCAP files in rosbag2's layout, without rclpy (DESIGN.md §3).

* profile ``ros2``, message encoding ``cdr``, schema encoding ``ros2msg``;
* schema text: the type's ``.msg`` file followed, for every dependency, by a
  line of 80 ``=``, a ``MSG: pkg/Type`` line and that type's ``.msg`` text;
* channel metadata ``offered_qos_profiles``: the publishers' QoS as rosbag2
  writes it (YAML list);
* integer-nanosecond log and publish times.

Reading: :func:`open_log` checks a file and reports how much of it is
readable, so a truncated file (a killed recorder) still yields its messages.
"""

from __future__ import annotations

import io
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

SEPARATOR = "=" * 80
PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "string", "wstring", "time", "duration",
}
COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_DURATION_INFINITE = {"sec": 9223372036, "nsec": 854775807}


class LogError(Exception):
    """A log file cannot be read (missing, not MCAP, or damaged), with what was readable."""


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


def qos_yaml(profiles: Sequence[dict[str, Any]]) -> str:
    """``offered_qos_profiles`` text: a YAML list as rosbag2 (Jazzy) writes it.

    Each profile: ``history`` (keep_last/keep_all), ``depth``, ``reliability``
    (reliable/best_effort), ``durability`` (volatile/transient_local),
    ``liveliness``; durations are written as infinite unless given.
    """
    lines = []
    for p in profiles:
        lines.append(f"- history: {p.get('history', 'keep_last')}")
        lines.append(f"  depth: {int(p.get('depth', 10))}")
        lines.append(f"  reliability: {p.get('reliability', 'reliable')}")
        lines.append(f"  durability: {p.get('durability', 'volatile')}")
        for key in ("deadline", "lifespan"):
            d = p.get(key, _DURATION_INFINITE)
            lines.append(f"  {key}:\n    sec: {d['sec']}\n    nsec: {d['nsec']}")
        lines.append(f"  liveliness: {p.get('liveliness', 'automatic')}")
        d = p.get("liveliness_lease_duration", _DURATION_INFINITE)
        lines.append(f"  liveliness_lease_duration:\n    sec: {d['sec']}\n    nsec: {d['nsec']}")
        lines.append("  avoid_ros_namespace_conventions: false")
    return "\n".join(lines) + ("\n" if lines else "")


class Ros2McapWriter:
    """Write serialized ROS 2 messages to MCAP in rosbag2's layout.

    Parameters
    ----------
    path : Path
        Output file; must not exist (nothing is ever overwritten).
    compression : str
        ``zstd``, ``lz4`` or ``none`` (per chunk).
    chunk_size_bytes : int
        A chunk is closed (and written out) when it reaches this size.

    Use as a context manager; :meth:`flush` closes the current chunk, which
    bounds what a crash can lose.
    """

    def __init__(self, path: Path, compression: str = "zstd", chunk_size_bytes: int = 256 * 1024) -> None:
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
        self.message_count = 0
        self._closed = False

    def __enter__(self) -> "Ros2McapWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add_channel(self, topic: str, type_name: str, offered_qos: Sequence[dict[str, Any]] = (),
                    definition: str | None = None) -> int:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``); returns the channel id."""
        if topic in self._channels:
            return self._channels[topic]
        if type_name not in self._schemas:
            text = definition if definition is not None else message_definition(type_name)
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=text.encode())
        channel = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": qos_yaml(offered_qos)})
        self._channels[topic] = channel
        self._sequence[channel] = 0
        return channel

    def write(self, channel: int, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message."""
        self._writer.add_message(channel_id=channel, log_time=int(log_time_ns), data=bytes(data),
                                 publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                                 sequence=self._sequence[channel])
        self._sequence[channel] += 1
        self.message_count += 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (e.g. the scenario and parameters of the run)."""
        self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def flush(self) -> None:
        """Close the open chunk and push it to the OS, so a later crash cannot lose it."""
        self._writer.flush()
        self._stream.flush()
        os.fsync(self._stream.fileno())

    def close(self) -> None:
        """Write the summary (statistics, indexes) and close the file."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._stream.close()


@dataclass
class LoggedMessage:
    """One message of a log."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass
class LogContents:
    """What could be read of a log."""

    messages: list[LoggedMessage]
    channels: dict[str, str]  # topic -> type
    definitions: dict[str, str]  # type -> schema text
    metadata: dict[str, dict[str, str]]
    complete: bool
    problem: str | None

    def describe(self) -> str:
        """A one-line account, e.g. for a damaged file."""
        state = "complete" if self.complete else f"damaged ({self.problem})"
        return f"{len(self.messages)} messages on {len(self.channels)} topics readable; file {state}"


def open_log(path: Path) -> LogContents:
    """Read every readable message of an MCAP file, in file order.

    A file with a valid summary is read through it; a file without one (a
    recorder killed before closing) is read record by record up to the first
    damaged byte. Raises :class:`LogError` for a missing file or one that is
    not MCAP at all.
    """
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.is_dir():
        raise LogError(f"{path}: is a folder, not an MCAP file")
    raw = path.read_bytes()
    if not raw.startswith(b"\x89MCAP0\r\n"):
        raise LogError(f"{path}: not an MCAP file (no MCAP magic at the start; {len(raw)} bytes)")
    messages: list[LoggedMessage] = []
    channels: dict[str, str] = {}
    definitions: dict[str, str] = {}
    metadata: dict[str, dict[str, str]] = {}
    complete, problem = True, None
    try:
        reader = make_reader(io.BytesIO(raw))
        summary = reader.get_summary()
        if summary is None:
            raise ValueError("no summary")
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            _collect(schema, channel, message, messages, channels, definitions)
        for record in reader.iter_metadata():
            metadata[record.name] = dict(record.metadata)
    except Exception:  # noqa: BLE001 - fall back to a record-by-record scan
        messages, channels, definitions, metadata = [], {}, {}, {}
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
                elif isinstance(record, Message) and record.channel_id in channel_records:
                    channel = channel_records[record.channel_id]
                    _collect(schemas.get(channel.schema_id), channel, record, messages, channels, definitions)
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
        except Exception as exc:  # noqa: BLE001 - keep what was read before the damage
            problem = f"truncated or damaged after {len(messages)} messages ({type(exc).__name__})"
    return LogContents(messages, channels, definitions, metadata, complete, problem)


def _collect(schema: Any, channel: Any, message: Any, messages: list, channels: dict, definitions: dict) -> None:
    type_name = schema.name if schema is not None else ""
    channels[channel.topic] = type_name
    if schema is not None:
        definitions[type_name] = schema.data.decode(errors="replace")
    messages.append(LoggedMessage(channel.topic, type_name, message.data, message.log_time, message.publish_time))

