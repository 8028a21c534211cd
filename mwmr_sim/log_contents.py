"""What a log (one MCAP file or a rosbag2 bag folder) yields when read; re-exported by :mod:`mwmr_sim.mcap_io`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mwmr_sim.rosbag2_meta import BagMetadata


class LogError(Exception):
    """A log cannot be read (missing, not MCAP, an unsupported bag, or damaged), with what was readable."""


@dataclass
class LoggedMessage:
    """One message of a log: serialized CDR bytes with integer-nanosecond times."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass
class LogContents:
    """What could be read of a log.

    Attributes
    ----------
    messages : list of LoggedMessage
        In file order (split files one after the other).
    channels : dict
        topic -> type (``pkg/msg/Type``) of the topics that have messages.
    definitions : dict
        type -> schema text.
    metadata : dict
        MCAP metadata records, name -> {key: value} (a later record of the same name wins).
    complete, problem
        Whether everything was readable, else why not.
    channel_metadata : dict
        topic -> MCAP channel metadata (``offered_qos_profiles``, ``topic_type_hash``) of every channel.
    bag_metadata : BagMetadata or None
        A bag folder's ``metadata.yaml``, or a file's last ``rosbag2`` metadata record (in a file
        that was never closed, the one written at open: no counts yet).
    files : list of Path
        The MCAP files read, in order.
    kind : str
        ``file`` or ``bag folder``.
    """

    messages: list[LoggedMessage]
    channels: dict[str, str]
    definitions: dict[str, str]
    metadata: dict[str, dict[str, str]]
    complete: bool
    problem: str | None
    channel_metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    bag_metadata: BagMetadata | None = None
    files: list[Path] = field(default_factory=list)
    kind: str = "file"

    def describe(self) -> str:
        """A one-line account, e.g. for a damaged file."""
        if self.kind == "file":
            what, bad = "file", "damaged"
        else:
            what, bad = f"bag folder of {len(self.files)} file{'s' if len(self.files) != 1 else ''}", "incomplete"
        state = "complete" if self.complete else f"{bad} ({self.problem})"
        return f"{len(self.messages)} messages on {len(self.channels)} topics readable; {what} {state}"
