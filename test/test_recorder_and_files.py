"""Recorder robustness (SIGKILL, SIGINT) and clear errors for bad files."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from conftest import mwmr, next_domain_id

pytest.importorskip("rclpy")

from mwmr_control.nodes.conversions import make_odometry  # noqa: E402
from mwmr_sim.mcap_io import open_log  # noqa: E402


def publish_odometry(probe, seconds: float, rate_hz: float = 50.0) -> list[int]:
    """Publish Odometry stamped with wall time; returns the stamps sent."""
    from nav_msgs.msg import Odometry

    from mwmr_control.nodes.conversions import contract_qos

    pub = probe.node.create_publisher(Odometry, "odom", contract_qos(False))
    assert probe.spin_until(lambda: pub.get_subscription_count() >= 1, 30.0)
    sent = []
    period = 1.0 / rate_hz
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        stamp = time.time_ns()
        pub.publish(make_odometry(stamp, np.array([len(sent) * 1e-3, 0.0, 0.0]), np.zeros(3)))
        sent.append(stamp)
        probe.spin_for(period)
    return sent


def test_sigkill_loses_at_most_the_last_second(tmp_path, node_processes, probe_factory):
    domain = next_domain_id()
    path = tmp_path / "killed.mcap"
    recorder = node_processes("mwmr_sim.nodes.recorder_node", "-p", f"output:={path}", "-p", "flush_period_s:=0.5",
                              domain_id=domain)
    probe = probe_factory(domain)
    sent = publish_odometry(probe, 10.0)
    killed_at = time.time_ns()
    recorder.stop(signal.SIGKILL)
    contents = open_log(path)  # opens: no exception
    assert not contents.complete  # no summary after SIGKILL
    recorded = {m.publish_time_ns for m in contents.messages if m.topic == "/odom"}
    must_have = [s for s in sent if s < killed_at - 1_000_000_000]
    assert len(must_have) > 300
    assert set(must_have) <= recorded


def test_sigint_writes_a_complete_file_with_summary(tmp_path, node_processes, probe_factory):
    from mcap.reader import make_reader

    domain = next_domain_id()
    path = tmp_path / "clean.mcap"
    recorder = node_processes("mwmr_sim.nodes.recorder_node", "-p", f"output:={path}", domain_id=domain)
    probe = probe_factory(domain)
    sent = publish_odometry(probe, 2.0)
    probe.spin_for(0.5)
    assert recorder.stop(signal.SIGINT) == 0
    with open(path, "rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None and summary.statistics.message_count == len(sent)
    assert open_log(path).complete


def test_recorder_refuses_to_overwrite(tmp_path, node_processes):
    path = tmp_path / "exists.mcap"
    path.write_bytes(b"precious")
    proc = node_processes("mwmr_sim.nodes.recorder_node", "-p", f"output:={path}", domain_id=next_domain_id())
    assert proc.process.wait(timeout=60) == 2
    assert "never overwritten" in proc.output()
    assert path.read_bytes() == b"precious"


@pytest.fixture(scope="module")
def damaged_files(tmp_path_factory):
    """A truncated log (half of a real one), a file that is not MCAP, and a missing path."""
    folder = tmp_path_factory.mktemp("bad")
    from mwmr_sim.mcap_io import Ros2McapWriter

    good = folder / "good.mcap"
    with Ros2McapWriter(good, chunk_size_bytes=2048) as writer:
        from rclpy.serialization import serialize_message

        channel = writer.add_channel("/odom", "nav_msgs/msg/Odometry", [{}])
        for k in range(500):
            writer.write(channel, serialize_message(make_odometry(k * 10**8, np.zeros(3), np.zeros(3))), k * 10**8)
    data = good.read_bytes()
    truncated = folder / "truncated.mcap"
    truncated.write_bytes(data[: len(data) // 2])
    not_mcap = folder / "notes.mcap"
    not_mcap.write_text("this is not an MCAP file\n")
    return {"truncated": truncated, "not_mcap": not_mcap, "missing": folder / "missing.mcap"}


@pytest.mark.parametrize("kind", ["truncated", "not_mcap", "missing"])
@pytest.mark.parametrize("command", ["replay", "report"])
def test_bad_files_give_a_one_line_error_and_non_zero_exit(damaged_files, kind, command, tmp_path):
    args = [command, str(damaged_files[kind])]
    if command == "report":
        args += ["--out", str(tmp_path / "rep"), "--no-plots", "--scenario", "rectangle"]
    else:
        args += ["--rate", "50"]
    result = mwmr(*args, timeout=120, env={"ROS_DOMAIN_ID": str(next_domain_id())})
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith(f"mwmr {command}:")]
    assert len(errors) == 1, result.stderr
    if kind == "truncated":
        assert "messages on" in errors[0] and "readable" in errors[0]
    if kind == "not_mcap":
        assert "not an MCAP file" in errors[0]
    if kind == "missing":
        assert "no such file" in errors[0]


def test_truncated_file_is_still_readable_in_part(damaged_files):
    contents = open_log(damaged_files["truncated"])
    assert not contents.complete
    assert 100 < len(contents.messages) < 500
