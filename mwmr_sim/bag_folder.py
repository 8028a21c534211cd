"""Read a rosbag2 bag folder (``ros2 bag record -s mcap``): ``metadata.yaml`` plus split ``.mcap`` files.

What is read
    A folder with ``metadata.yaml`` (``storage_identifier: mcap``): its
    ``relative_file_paths`` in order, each file with the single-file reader,
    messages concatenated in file order. ``complete`` only if every file is
    complete and the files hold the messages ``metadata.yaml`` counts.

    A folder without ``metadata.yaml`` (rosbag2 writes it only when the
    recorder closes, so a killed ``ros2 bag record`` leaves none): the
    ``<name>_<N>.mcap`` split files in the order of N (not of the name:
    ``_10`` after ``_9``), reported *incomplete*, since nothing says whether
    files are missing (``ros2 bag reindex`` writes a ``metadata.yaml``). A
    folder with one ``.mcap`` file of any name is read as that file.

What is refused, with a one-line :class:`LogError` naming the reason
    sqlite3 storage (``.db3``); per-file compression (``compression_mode:
    FILE``, ``.mcap.zstd``) and per-message compression; any other storage
    plugin; split files listed but missing (named); an unparsable
    ``metadata.yaml``; several unrelated ``.mcap`` files without
    ``metadata.yaml``; a folder that is not a bag at all.
"""

from __future__ import annotations

import re
from pathlib import Path, PurePath
from typing import Callable

from mwmr_sim.log_contents import LogContents, LogError
from mwmr_sim.rosbag2_meta import BagMetadata

METADATA_FILE = "metadata.yaml"
_SPLIT_NAME = re.compile(r"^(?P<stem>.+)_(?P<index>\d+)\.mcap$")
_CONVERT_HINT = "convert it with 'ros2 bag convert' to an uncompressed mcap bag"


def what_file_is(head: bytes) -> str:
    """A short description of a non-MCAP file from its first bytes (for error messages)."""
    if head.startswith(b"SQLite format 3\x00"):
        return "an SQLite database: rosbag2's sqlite3 storage (.db3) is not supported, only mcap; " + _CONVERT_HINT
    if head.startswith(b"\x28\xb5\x2f\xfd"):
        return "a zstd-compressed file: rosbag2 per-file compression is not supported; decompress it (zstd -d) first"
    return "no MCAP magic at the start"


def _names(paths: list[Path], limit: int = 4) -> str:
    shown = ", ".join(p.name for p in paths[:limit])
    return shown + (f" and {len(paths) - limit} more" if len(paths) > limit else "")


def load_metadata(folder: Path) -> BagMetadata:
    """Parse ``folder/metadata.yaml``; raises :class:`LogError` saying what is wrong."""
    path = folder / METADATA_FILE
    try:
        return BagMetadata.from_yaml(path.read_text(errors="replace"))
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise LogError(f"{path}: not rosbag2 bag metadata: {exc}") from None


def check_supported(folder: Path, bag: BagMetadata) -> None:
    """Raise :class:`LogError` for a bag this reader cannot read (storage, compression)."""
    storage = bag.storage_identifier
    if storage == "sqlite3":
        raise LogError(f"{folder}: rosbag2 bag in sqlite3 storage (.db3 files): not supported, only mcap; "
                       "convert it with 'ros2 bag convert' to an mcap bag")
    if storage != "mcap":
        raise LogError(f"{folder}: rosbag2 bag in storage {storage!r}: not supported, only mcap")
    mode = bag.compression_mode.lower()
    if mode == "file":
        raise LogError(f"{folder}: rosbag2 bag compressed file by file (compression_mode FILE, "
                       f"{bag.compression_format or '?'}: {', '.join(bag.relative_file_paths[:2])}"
                       f"{', ...' if len(bag.relative_file_paths) > 2 else ''}): not supported; {_CONVERT_HINT}")
    if mode == "message":
        raise LogError(f"{folder}: rosbag2 bag compressed message by message (compression_mode MESSAGE): "
                       f"not supported; {_CONVERT_HINT}")
    if mode not in ("", "none"):
        raise LogError(f"{folder}: rosbag2 bag with compression_mode {bag.compression_mode!r}: not supported")


def resolve_files(folder: Path, bag: BagMetadata) -> list[Path]:
    """The storage files of a bag, as rosbag2 resolves ``relative_file_paths``.

    Relative to the bag folder (to its parent before metadata version 4);
    absolute paths as they are. A path that does not exist there but whose
    file name is in the folder (a renamed or moved bag) is taken from the folder.
    """
    base = folder.parent if bag.version < 4 else folder
    out = []
    for entry in bag.relative_file_paths:
        path = Path(entry) if PurePath(entry).is_absolute() else base / entry
        if not path.exists() and (folder / PurePath(entry).name).exists():
            path = folder / PurePath(entry).name
        out.append(path)
    return out


def files_without_metadata(folder: Path) -> tuple[list[Path], bool]:
    """The ``.mcap`` files of a folder without ``metadata.yaml``, in split order.

    Returns
    -------
    files : list of Path
    split : bool
        True if they are rosbag2 split files ``<name>_<N>.mcap`` (an unclosed bag).
    """
    mcaps = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix == ".mcap")
    if not mcaps:
        if any(folder.glob("*.db3")):
            raise LogError(f"{folder}: rosbag2 bag in sqlite3 storage (.db3 files, no metadata.yaml): "
                           "not supported, only mcap")
        if any(folder.glob("*.mcap.zstd")):
            raise LogError(f"{folder}: rosbag2 bag compressed file by file (.mcap.zstd): not supported; "
                           + _CONVERT_HINT)
        raise LogError(f"{folder}: not a rosbag2 bag (no {METADATA_FILE} and no .mcap files)")
    matches = [_SPLIT_NAME.match(p.name) for p in mcaps]
    stems = {m.group("stem") for m in matches if m}
    if all(matches) and len(stems) == 1:
        order = sorted(zip(mcaps, matches), key=lambda pm: int(pm[1].group("index")))
        return [p for p, _ in order], True
    if len(mcaps) == 1:
        return mcaps, False
    raise LogError(f"{folder}: no {METADATA_FILE} and {len(mcaps)} .mcap files that are not the split files "
                   f"of one bag ({_names(mcaps)}); give one file")


def read_bag_folder(folder: Path, read_file: Callable[[Path], LogContents]) -> LogContents:
    """Read a bag folder (see the module notes).

    Parameters
    ----------
    folder : Path
        The bag folder.
    read_file : callable
        The single-file reader (:func:`mwmr_sim.mcap_io.open_mcap_file`), passed
        in so that this module does not import the MCAP one back.
    """
    folder = Path(folder)
    bag: BagMetadata | None = None
    notes: list[str] = []
    split = True
    if (folder / METADATA_FILE).exists():
        bag = load_metadata(folder)
        check_supported(folder, bag)
        paths = resolve_files(folder, bag)
        if not paths:
            raise LogError(f"{folder / METADATA_FILE}: lists no storage files (relative_file_paths is empty)")
        missing = [p for p in paths if not p.is_file()]
        if missing:
            raise LogError(f"{folder}: {len(missing)} of the {len(paths)} files listed in {METADATA_FILE} "
                           f"{'is' if len(missing) == 1 else 'are'} missing: {_names(missing)}")
    else:
        paths, split = files_without_metadata(folder)
        if split:
            notes.append(f"no {METADATA_FILE}: a recording that was not closed? "
                         f"read {len(paths)} split files in index order")
            indices = [int(_SPLIT_NAME.match(p.name).group("index")) for p in paths]
            gaps = sorted(set(range(indices[0], indices[-1] + 1)) - set(indices))
            if indices[0] != 0 or gaps:
                lost = [*range(indices[0]), *gaps]
                shown = ", ".join(map(str, lost[:5])) + (", ..." if len(lost) > 5 else "")
                notes.append(f"split index{'es' if len(lost) > 1 else ''} {shown} missing")
    # a folder that merely holds one MCAP file is described as that file
    kind = "bag folder" if split else "file"
    out = LogContents([], {}, {}, {}, True, None, bag_metadata=bag, files=list(paths), kind=kind)
    for path in paths:
        part = read_file(path)  # a file that is not MCAP raises LogError naming it
        out.messages.extend(part.messages)
        out.channels.update(part.channels)
        out.definitions.update(part.definitions)
        out.metadata.update(part.metadata)  # later files carry the later rosbag2 record
        for topic, meta in part.channel_metadata.items():
            out.channel_metadata.setdefault(topic, meta)
        if not part.complete:
            notes.append(f"{path.name}: {part.problem}")
    if not split:
        out.bag_metadata = part.bag_metadata
    if bag is not None and len(out.messages) < bag.message_count:
        notes.append(f"{METADATA_FILE} counts {bag.message_count} messages")
    if notes:
        out.complete, out.problem = False, "; ".join(notes)
    return out
