"""MCAP files that rosbag2 (Jazzy) reads as its own, and bag folders as ``ros2 bag record -s mcap`` writes them.

The expected layout follows ros2/rosbag2 at tag 0.26.5 (= the jazzy branch for
these files): ``rosbag2_storage_mcap/src/mcap_storage.cpp`` (channel metadata,
the ``rosbag2`` metadata record) and ``rosbag2_storage/include/rosbag2_storage/
yaml.hpp`` (the BagMetadata YAML, version 9).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import mwmr, next_domain_id

pytest.importorskip("rclpy")

from rclpy.serialization import serialize_message  # noqa: E402

from mwmr_control.nodes.conversions import make_joint_state, make_odometry, make_twist_stamped  # noqa: E402
from mwmr_sim.log_contents import LogError  # noqa: E402
from mwmr_sim.mcap_io import Ros2McapWriter, open_log  # noqa: E402
from mwmr_sim.rosbag2_meta import BagMetadata, merge_file_metadata  # noqa: E402

INT64_MAX = 2**63 - 1
WHEELS = ["front_left_wheel_joint", "front_right_wheel_joint", "rear_left_wheel_joint", "rear_right_wheel_joint"]
TYPES = {"/odom": "nav_msgs/msg/Odometry", "/wheel_commands": "sensor_msgs/msg/JointState",
         "/disturbance_estimate": "geometry_msgs/msg/TwistStamped"}
QOS = [{"history": "keep_last", "depth": 20, "reliability": "reliable", "durability": "transient_local"}]
T0 = 1_700_000_000 * 10**9  # log times [ns]
N_ODOM = 20


def sample_messages() -> list[tuple[str, bytes, int]]:
    """(topic, CDR bytes, log time [ns]) of 20 odometry, 20 wheel commands and 10 estimates, in time order."""
    out = []
    for k in range(N_ODOM):
        t = T0 + k * 10**8
        out.append(("/odom", serialize_message(make_odometry(t, np.array([0.01 * k, 0.0, 0.0]), np.zeros(3))), t))
        out.append(("/wheel_commands", serialize_message(make_joint_state(t, WHEELS, np.full(4, 0.1 * k))),
                    t + 5 * 10**7))
        if k % 2 == 0:
            out.append(("/disturbance_estimate",
                        serialize_message(make_twist_stamped(t, np.array([0.1, 0.0, 0.0]))), t + 6 * 10**7))
    return out


def write_file(path: Path, messages: list[tuple[str, bytes, int]]) -> Path:
    """One MCAP file with every channel of TYPES registered (as rosbag2 does in each split file)."""
    with Ros2McapWriter(path, chunk_size_bytes=4096, ros_distro="jazzy") as writer:
        channels = {topic: writer.add_channel(topic, type_name, QOS) for topic, type_name in TYPES.items()}
        writer.add_metadata("mwmr_run", {"controller": "avpsmo"})
        for topic, data, t in messages:
            writer.write(channels[topic], data, t)
    return path


@pytest.fixture(scope="module")
def single_file(tmp_path_factory) -> tuple[Path, list[tuple[str, bytes, int]]]:
    messages = sample_messages()
    return write_file(tmp_path_factory.mktemp("single") / "log.mcap", messages), messages


def raw_records(path: Path):
    """Header, channels and metadata records read with the plain mcap library (not our reader)."""
    from mcap.reader import make_reader

    with open(path, "rb") as handle:
        reader = make_reader(handle)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = list(reader.iter_metadata())
    return header, summary, metadata


def check_as_jazzy_decodes(node: dict) -> None:
    """What ``convert<BagMetadata>::decode`` (yaml.hpp, version 9) reads, key by key, with its types."""
    assert node["version"] == 9
    assert isinstance(node["storage_identifier"], str)
    assert isinstance(node["duration"]["nanoseconds"], int)
    assert isinstance(node["starting_time"]["nanoseconds_since_epoch"], int)
    assert isinstance(node["message_count"], int)
    for topic in node["topics_with_message_count"]:
        meta = topic["topic_metadata"]
        assert {"name", "type", "serialization_format", "offered_qos_profiles", "type_description_hash"} <= set(meta)
        for qos in meta["offered_qos_profiles"]:  # version 9: a YAML list, enums as strings
            assert isinstance(qos["history"], str) and isinstance(qos["reliability"], str)
            assert isinstance(qos["durability"], str) and isinstance(qos["liveliness"], str)
            for key in ("deadline", "lifespan", "liveliness_lease_duration"):
                assert set(qos[key]) == {"sec", "nsec"}
            assert isinstance(qos["avoid_ros_namespace_conventions"], bool)
        assert isinstance(topic["message_count"], int)
    assert all(isinstance(p, str) for p in node["relative_file_paths"])
    assert isinstance(node["compression_format"], str) and isinstance(node["compression_mode"], str)
    for f in node["files"]:
        assert set(f) == {"path", "starting_time", "duration", "message_count"}
    assert node["custom_data"] is None or isinstance(node["custom_data"], dict)
    assert isinstance(node["ros_distro"], str)


def test_rosbag2_record_and_channel_metadata_are_jazzys(single_file):
    path, messages = single_file
    header, summary, metadata = raw_records(path)
    assert header.profile == "ros2"
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        assert len(channel.metadata["topic_type_hash"]) == len("RIHS01_") + 64
        assert summary.schemas[channel.schema_id].encoding == "ros2msg"
    records = [m for m in metadata if m.name == "rosbag2"]
    # as rosbag2's writer: once when the file is opened (empty), once at close
    assert len(records) == 2 and all(set(r.metadata) == {"serialized_metadata"} for r in records)
    opened, closed = (yaml.safe_load(r.metadata["serialized_metadata"]) for r in records)
    check_as_jazzy_decodes(opened)
    assert opened["message_count"] == 0 and opened["starting_time"]["nanoseconds_since_epoch"] == INT64_MAX
    check_as_jazzy_decodes(closed)
    times = [t for _, _, t in messages]
    assert closed["storage_identifier"] == "mcap"
    assert closed["message_count"] == len(messages) == summary.statistics.message_count
    assert closed["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert closed["duration"]["nanoseconds"] == max(times) - min(times)
    assert closed["relative_file_paths"] == [path.name]
    assert closed["files"] == [{"path": path.name, "starting_time": {"nanoseconds_since_epoch": min(times)},
                                "duration": {"nanoseconds": max(times) - min(times)},
                                "message_count": len(messages)}]
    assert closed["compression_format"] == "" and closed["compression_mode"] == ""  # chunk compression is inside
    hashes = {c.topic: c.metadata["topic_type_hash"] for c in summary.channels.values()}
    topics = {t["topic_metadata"]["name"]: t for t in closed["topics_with_message_count"]}
    assert set(topics) == set(TYPES)
    for name, topic in topics.items():
        meta = topic["topic_metadata"]
        assert meta["type"] == TYPES[name] and meta["serialization_format"] == "cdr"
        assert meta["type_description_hash"] == hashes[name]
        assert meta["offered_qos_profiles"][0]["durability"] == "transient_local"
        assert topic["message_count"] == sum(1 for m in messages if m[0] == name)
    # the channel's QoS text parses to the same profiles as the bag metadata's list
    qos_text = {c.topic: c.metadata["offered_qos_profiles"] for c in summary.channels.values()}
    assert yaml.safe_load(qos_text["/odom"]) == topics["/odom"]["topic_metadata"]["offered_qos_profiles"]


def test_topic_type_hash_equals_what_rclpy_reports(single_file, probe_factory):
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    path, _ = single_file
    _, summary, _ = raw_records(path)
    written = {c.topic: c.metadata["topic_type_hash"] for c in summary.channels.values()}
    probe = probe_factory(next_domain_id())
    for topic, kind in (("/odom", Odometry), ("/wheel_commands", JointState), ("/disturbance_estimate", TwistStamped)):
        probe.node.create_publisher(kind, topic, 10)
    # own endpoints enter the graph cache without remote discovery; wait for them explicitly anyway
    assert probe.spin_until(lambda: all(probe.node.get_publishers_info_by_topic(t) for t in TYPES), 10.0)
    for topic in TYPES:
        live = str(probe.node.get_publishers_info_by_topic(topic)[0].topic_type_hash)
        assert written[topic] == live, topic


# A bag folder as `ros2 bag record -s mcap` (Jazzy) leaves it after a split: written by hand from
# yaml.hpp's encode (yaml-cpp style: "" for empty strings, ~ for an empty custom_data).
METADATA_YAML = """\
rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: {duration}
  starting_time:
    nanoseconds_since_epoch: {start}
  message_count: {total}
  topics_with_message_count:
{topics}
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - {name}_0.mcap
    - {name}_1.mcap
  files:
{files}
  custom_data: ~
  ros_distro: jazzy
"""
TOPIC_YAML = """\
    - topic_metadata:
        name: {topic}
        type: {type}
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 20
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: {hash}
      message_count: {count}"""
FILE_YAML = """\
    - path: {path}
      starting_time:
        nanoseconds_since_epoch: {start}
      duration:
        nanoseconds: {duration}
      message_count: {count}"""


def make_split_bag(folder: Path, messages: list[tuple[str, bytes, int]], hashes: dict[str, str]) -> Path:
    """``folder`` = ``<name>/`` with ``<name>_0.mcap``, ``<name>_1.mcap`` and a hand-written metadata.yaml."""
    folder.mkdir()
    name = folder.name
    half = len(messages) // 2
    parts = [messages[:half], messages[half:]]
    for i, part in enumerate(parts):
        write_file(folder / f"{name}_{i}.mcap", part)
    times = [t for _, _, t in messages]
    topics = "\n".join(TOPIC_YAML.format(topic=t, type=TYPES[t], hash=hashes[t],
                                         count=sum(1 for m in messages if m[0] == t)) for t in TYPES)
    files = "\n".join(FILE_YAML.format(path=f"{name}_{i}.mcap", start=part[0][2], duration=part[-1][2] - part[0][2],
                                       count=len(part)) for i, part in enumerate(parts))
    (folder / "metadata.yaml").write_text(METADATA_YAML.format(
        duration=max(times) - min(times), start=min(times), total=len(messages), topics=topics, name=name,
        files=files))
    return folder


def rosbags_messages(folder: Path) -> list[tuple[str, int, bytes]]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([folder], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        out = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
        for message in reader.messages():  # decodes with the schema texts we wrote
            reader.deserialize(message[2], message[0].msgtype)
            break
    return out


def test_split_bag_folder_reads_in_rosbags_and_open_log(single_file, tmp_path):
    path, messages = single_file
    hashes = {t: open_log(path).channel_metadata[t]["topic_type_hash"] for t in TYPES}
    folder = make_split_bag(tmp_path / "rosbag2_2026_01_02-03_04_05", messages, hashes)
    expected = sorted((topic, t, data) for topic, data, t in messages)
    assert sorted(rosbags_messages(folder)) == expected

    contents = open_log(folder)
    assert contents.complete, contents.problem
    assert contents.kind == "bag folder" and [p.name for p in contents.files] == [
        f"{folder.name}_0.mcap", f"{folder.name}_1.mcap"]
    # file order: the first file's messages, then the second's
    assert [(m.topic, m.log_time_ns, m.data) for m in contents.messages] == [(tp, t, d) for tp, d, t in messages]
    assert contents.channels == TYPES
    assert contents.channel_metadata["/odom"]["topic_type_hash"] == hashes["/odom"]
    assert contents.bag_metadata.message_count == len(messages)
    assert "bag folder of 2 files complete" in contents.describe()
    assert open_log(folder / "metadata.yaml").messages == contents.messages

    # our own metadata.yaml (the split files' rosbag2 records merged) equals the hand-written one
    merged = merge_file_metadata([open_log(p).bag_metadata for p in contents.files])
    assert yaml.safe_load(merged.metadata_yaml()) == yaml.safe_load((folder / "metadata.yaml").read_text())
    assert BagMetadata.from_yaml((folder / "metadata.yaml").read_text()) == merged


def test_a_single_file_with_its_own_record_as_metadata_yaml_reads_in_rosbags(single_file, tmp_path):
    path, messages = single_file
    folder = tmp_path / "bag"
    folder.mkdir()
    (folder / path.name).write_bytes(path.read_bytes())
    (folder / "metadata.yaml").write_text(open_log(path).bag_metadata.metadata_yaml())
    assert sorted(rosbags_messages(folder)) == sorted((topic, t, data) for topic, data, t in messages)


def test_a_folder_without_metadata_yaml_is_read_in_split_order_and_flagged(single_file, tmp_path):
    _, messages = single_file
    folder = tmp_path / "unclosed"
    folder.mkdir()
    # indices 9 and 10: name order would put _10 first
    write_file(folder / "unclosed_9.mcap", messages[:10])
    write_file(folder / "unclosed_10.mcap", messages[10:])
    contents = open_log(folder)
    assert [m.log_time_ns for m in contents.messages] == [t for _, _, t in messages]
    assert not contents.complete
    assert "no metadata.yaml" in contents.problem and "split indexes 0, 1, 2, 3, 4, ... missing" in contents.problem

    lone = tmp_path / "lone"
    lone.mkdir()
    write_file(lone / "run.mcap", messages)
    assert open_log(lone).complete and open_log(lone).kind == "file"


def bag_with(folder: Path, storage: str = "mcap", mode: str = "", files: tuple[str, ...] = ("b_0.mcap",)) -> Path:
    folder.mkdir()
    bag = BagMetadata(storage_identifier=storage, compression_mode=mode, compression_format="zstd" if mode else "",
                      relative_file_paths=list(files), message_count=0)
    (folder / "metadata.yaml").write_text(bag.metadata_yaml())
    return folder


@pytest.mark.parametrize("case, words", [
    ("sqlite3", ["sqlite3", ".db3", "not supported"]),
    ("db3_only", ["sqlite3", "not supported"]),
    ("file_compressed", ["compression_mode FILE", "not supported"]),
    ("zstd_only", [".mcap.zstd", "not supported"]),
    ("missing_split", ["1 of the 2 files", "missing", "b_1.mcap"]),
    ("not_a_bag", ["not a rosbag2 bag"]),
    ("bad_yaml", ["metadata.yaml", "not rosbag2 bag metadata"]),
    ("db3_file", ["not an MCAP file", "SQLite", "sqlite3"]),
    ("unrelated_files", ["no metadata.yaml", "2 .mcap files"]),
])
def test_what_cannot_be_read_is_a_one_line_error(case, words, single_file, tmp_path):
    path, messages = single_file
    folder = tmp_path / case
    if case == "sqlite3":
        bag_with(folder, storage="sqlite3", files=("b_0.db3",))
        (folder / "b_0.db3").write_bytes(b"SQLite format 3\x00" + bytes(100))
    elif case == "db3_only":
        folder.mkdir()
        (folder / "b_0.db3").write_bytes(b"SQLite format 3\x00" + bytes(100))
    elif case == "file_compressed":
        bag_with(folder, mode="FILE", files=("b_0.mcap.zstd",))
        (folder / "b_0.mcap.zstd").write_bytes(b"\x28\xb5\x2f\xfd" + bytes(10))
    elif case == "zstd_only":
        folder.mkdir()
        (folder / "b_0.mcap.zstd").write_bytes(b"\x28\xb5\x2f\xfd" + bytes(10))
    elif case == "missing_split":
        bag_with(folder, files=("b_0.mcap", "b_1.mcap"))
        write_file(folder / "b_0.mcap", messages)
    elif case == "not_a_bag":
        folder.mkdir()
        (folder / "notes.txt").write_text("hello\n")
    elif case == "bad_yaml":
        folder.mkdir()
        (folder / "metadata.yaml").write_text("just: [a, list\n")
    elif case == "db3_file":
        folder.mkdir()
        folder = folder / "b_0.db3"
        folder.write_bytes(b"SQLite format 3\x00" + bytes(100))
    elif case == "unrelated_files":
        folder.mkdir()
        write_file(folder / "first.mcap", messages)
        write_file(folder / "second.mcap", messages)
    with pytest.raises(LogError) as info:
        open_log(folder)
    text = str(info.value)
    assert "\n" not in text and text.startswith(str(folder))
    for word in words:
        assert word in text, text


def split_log_into_bag(log: Path, folder: Path) -> Path:
    """A real log as a two-file bag folder, as `ros2 bag record -s mcap --max-bag-duration` would leave it."""
    contents = open_log(log)
    folder.mkdir()
    half = len(contents.messages) // 2
    parts = []
    for i, chunk in enumerate((contents.messages[:half], contents.messages[half:])):
        with Ros2McapWriter(folder / f"{folder.name}_{i}.mcap") as writer:
            channels = {}
            for topic, meta in contents.channel_metadata.items():
                type_name = contents.channels.get(topic)
                if type_name is None:
                    continue
                qos = yaml.safe_load(meta.get("offered_qos_profiles", "")) or []
                channels[topic] = writer.add_channel(topic, type_name, qos, contents.definitions[type_name],
                                                     meta.get("topic_type_hash"))
            if i == 0:
                for name, values in contents.metadata.items():
                    if name != "rosbag2":
                        writer.add_metadata(name, values)
            for m in chunk:
                writer.write(channels[m.topic], m.data, m.log_time_ns, m.publish_time_ns)
            parts.append(writer)
    merged = merge_file_metadata([w.bag_metadata() for w in parts])
    (folder / "metadata.yaml").write_text(merged.metadata_yaml())
    return folder


def test_report_reads_a_bag_folder_of_the_four_node_system(tmp_path):
    out = tmp_path / "sim"
    result = mwmr("sim", "--duration", "5", "--out", str(out), "--domain-id", str(next_domain_id()), "--quiet",
                  "--no-plots", timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    folder = split_log_into_bag(out / "run.mcap", tmp_path / "rosbag2_sim")
    assert len(open_log(folder).messages) == len(open_log(out / "run.mcap").messages)

    report = mwmr("report", str(folder), "--out", str(tmp_path / "rep"), "--no-plots", timeout=300)
    assert report.returncode == 0, report.stdout + report.stderr
    assert "bag folder of 2 files complete" in report.stdout
    from_folder = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    from_file = json.loads((out / "metrics.json").read_text())
    assert from_folder["per_run"][0]["iae"] == from_file["per_run"][0]["iae"]

    db3 = bag_with(tmp_path / "db3_bag", storage="sqlite3", files=("db3_bag_0.db3",))
    (db3 / "db3_bag_0.db3").write_bytes(b"SQLite format 3\x00" + bytes(100))
    failed = mwmr("report", str(db3), "--out", str(tmp_path / "rep2"), "--no-plots")
    assert failed.returncode == 1 and "Traceback" not in failed.stderr
    errors = [line for line in failed.stderr.splitlines() if line.startswith("mwmr report:")]
    assert len(errors) == 1 and "sqlite3" in errors[0], failed.stderr
