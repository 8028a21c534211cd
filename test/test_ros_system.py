"""The whole four-node system: lockstep equality with the batch runner, the MCAP log, replay and report."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import mwmr, next_domain_id

pytest.importorskip("rclpy")

from mwmr_sim.batch import run_closed_loop  # noqa: E402
from mwmr_sim.scenario import load_scenario  # noqa: E402

DURATION = 42.0  # past the first corner of the rectangle (t = 40 s)
STEPS = int(DURATION / 0.1)
TOPICS = {
    "/odom": "nav_msgs/msg/Odometry",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/sim/ground_truth": "nav_msgs/msg/Odometry",
    "/wheel_commands": "sensor_msgs/msg/JointState",
    "/reference/trajectory": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/reference/odom": "nav_msgs/msg/Odometry",
    "/disturbance_estimate": "geometry_msgs/msg/TwistStamped",
    "/sim/disturbance": "geometry_msgs/msg/TwistStamped",
    "/mpc/torque": "sensor_msgs/msg/JointState",
    "/mpc/status": "diagnostic_msgs/msg/DiagnosticArray",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    result = mwmr("sim", "--scenario", "rectangle", "--duration", str(DURATION), "--out", str(out),
                  "--domain-id", str(next_domain_id()), "--quiet", "--no-plots", timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return out, result


def read_csv(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True)


def test_lockstep_sim_equals_the_batch_runner(sim_run):
    out, result = sim_run
    nodes = read_csv(out / "report" / "csv" / "avpsmo_run01.csv")
    scenario = load_scenario("rectangle", overrides={"duration_s": DURATION})
    batch = run_closed_loop(scenario, "avpsmo")
    assert len(nodes) == len(batch.time_s) == STEPS
    for name, column in (("x", batch.pose[:, 0]), ("y", batch.pose[:, 1]), ("phi", batch.pose[:, 2])):
        assert np.max(np.abs(nodes[name] - column)) <= 1e-6, name
    np.testing.assert_allclose(np.column_stack([nodes[f"w{i}"] for i in range(1, 5)]), batch.wheel_command,
                               atol=1e-6)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["per_run"][0]["constraint_violations"] == 0
    assert metrics["real_time_factor"] > 1.0
    assert "avpsmo" in result.stdout and "real-time factor" in result.stdout
    for node in ("plant_node", "reference_node", "observer_node", "mpc_node", "recorder_node"):
        assert (out / "logs" / f"{node}.log").exists()


def test_log_reads_with_mcap_ros2_support(sim_run):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out, _ = sim_run
    with open(out / "run.mcap", "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2"
        assert summary.statistics.message_count == sum(summary.statistics.channel_message_counts.values())
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(TOPICS)
        for topic, channel in channels.items():
            schema = summary.schemas[channel.schema_id]
            assert schema.name == TOPICS[topic] and schema.encoding == "ros2msg"
            assert channel.message_encoding == "cdr"
            assert "reliability: reliable" in channel.metadata["offered_qos_profiles"]
        assert "MSG: std_msgs/Header" in summary.schemas[channels["/odom"].schema_id].data.decode()
        counts: dict[str, int] = {}
        odom_stamps = []
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/odom":
                stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
                assert message.publish_time == stamp
                odom_stamps.append(stamp)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    for topic in ("/odom", "/reference/odom", "/disturbance_estimate", "/sim/disturbance", "/sim/ground_truth",
                  "/mpc/torque", "/mpc/status", "/clock", "/reference/trajectory", "/joint_states"):
        assert counts[topic] == STEPS, topic
    # One answer per step, plus the zero the controller puts on the wire when it leaves (if recorded in time).
    assert counts["/wheel_commands"] in (STEPS, STEPS + 1)
    assert counts["/diagnostics"] >= 2  # the 1 Hz summaries of mpc and observer (wall-clock rate)
    assert odom_stamps == [k * 100_000_000 for k in range(STEPS)]
    assert metadata["mwmr_run"]["controller"] == "avpsmo"
    assert "reference:" in metadata["mwmr_run"]["scenario_yaml"]


def test_log_reads_with_rosbags(sim_run):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out, _ = sim_run
    counts: dict[str, int] = {}
    with AnyReader([out / "run.mcap"], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == "/wheel_commands":
                assert list(msg.name) == ["front_left_wheel_joint", "front_right_wheel_joint",
                                          "rear_left_wheel_joint", "rear_right_wheel_joint"]
                assert np.all(np.isfinite(msg.velocity))
    assert counts["/odom"] == STEPS and counts["/mpc/status"] == STEPS


def test_report_reproduces_the_sim_metrics_and_reruns_the_observer_offline(sim_run, tmp_path):
    out, _ = sim_run
    result = mwmr("report", str(out / "run.mcap"), "--out", str(tmp_path / "rep"), "--no-plots",
                  "--rerun-observer", str(out / "params" / "observer_node.yaml"))
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    sim_metrics = json.loads((out / "metrics.json").read_text())
    assert report["per_run"][0]["iae"] == sim_metrics["per_run"][0]["iae"]
    assert max(report["rerun_observer"]["max_abs_difference_to_logged_estimate"]) <= 1e-9


def test_replaying_odometry_and_commands_into_a_fresh_observer_reproduces_the_estimates(
        sim_run, node_processes, probe_factory):
    from geometry_msgs.msg import TwistStamped

    from mwmr_control.nodes.conversions import contract_qos
    from mwmr_sim.log_decode import make_decoder
    from mwmr_sim.mcap_io import open_log

    out, _ = sim_run
    domain = next_domain_id()
    node_processes("mwmr_control.nodes.observer_node", "--params-file", str(out / "params" / "observer_node.yaml"),
                   "-p", "use_sim_time:=false", domain_id=domain)
    probe = probe_factory(domain)
    estimates: dict[int, list[float]] = {}

    def on_estimate(msg):
        estimates[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = [
            msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z]

    sub = probe.node.create_subscription(TwistStamped, "disturbance_estimate", on_estimate, contract_qos(True))
    assert probe.spin_until(lambda: "observer_node" in probe.node.get_node_names(), 30.0)
    replay = node_processes("mwmr_sim.nodes.replay_node", "-p", f"input:={out / 'run.mcap'}", "-p", "rate:=4.0",
                            "-p", "topics:=['/odom','/wheel_commands']", "-p", "wait_for_subscribers_s:=20.0",
                            domain_id=domain, name="replay")
    assert probe.spin_until(lambda: sub.get_publisher_count() >= 1, 30.0)
    assert probe.spin_until(lambda: len(estimates) >= STEPS, 60.0), replay.output()
    contents = open_log(out / "run.mcap")
    decode = make_decoder(contents)
    logged = {}
    for m in contents.messages:
        if m.topic == "/disturbance_estimate":
            msg = decode(m.type_name, m.data)
            logged[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = [
                msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z]
    assert set(logged) == set(estimates)
    difference = max(np.max(np.abs(np.array(estimates[s]) - np.array(logged[s]))) for s in logged)
    assert difference <= 1e-9


def test_record_replay_round_trip_keeps_payloads_and_order(sim_run, tmp_path, node_processes, probe_factory):
    from mwmr_sim.mcap_io import open_log

    out, _ = sim_run
    domain = next_domain_id()
    second = tmp_path / "second.mcap"
    topics = ["/odom", "/wheel_commands", "/disturbance_estimate", "/reference/trajectory"]
    recorder = node_processes("mwmr_sim.nodes.recorder_node", "-p", f"output:={second}",
                              "-p", "topics:=[" + ",".join(f"'{t}'" for t in topics) + "]", domain_id=domain,
                              name="recorder")
    probe = probe_factory(domain)
    assert probe.spin_until(lambda: "recorder_node" in probe.node.get_node_names(), 30.0)
    replay = node_processes("mwmr_sim.nodes.replay_node", "-p", f"input:={out / 'run.mcap'}", "-p", "rate:=4.0",
                            "-p", "topics:=[" + ",".join(f"'{t}'" for t in topics) + "]",
                            "-p", "wait_for_subscribers_s:=30.0", domain_id=domain, name="replay")
    assert replay.process.wait(timeout=120) == 0, replay.output()
    # The recorder has every message once its per-topic counts match the log's; then stop it (SIGINT).
    first = open_log(out / "run.mcap")
    expected = {t: [m.data for m in first.messages if m.topic == t] for t in topics}

    def recorded_everything() -> bool:
        # The recorder closes a chunk every 0.5 s: read the growing file until every message is in.
        try:
            partial = open_log(second)
        except Exception:  # noqa: BLE001 - not created yet
            return False
        return all(sum(1 for m in partial.messages if m.topic == t) >= len(expected[t]) for t in topics)

    assert probe.spin_until(recorded_everything, 60.0), recorder.output()
    assert recorder.stop() == 0
    again = open_log(second)
    assert again.complete
    for topic in topics:
        assert [m.data for m in again.messages if m.topic == topic] == expected[topic], topic


def test_replay_command_remaps_filters_and_cuts(sim_run, probe_factory, tmp_path):
    """mwmr replay --topics --remap --end --rate: the right messages arrive on the renamed topic."""
    import subprocess

    from nav_msgs.msg import Odometry

    from mwmr_control.nodes.conversions import contract_qos

    out, _ = sim_run
    domain = next_domain_id()
    probe = probe_factory(domain)
    stamps = []
    probe.node.create_subscription(Odometry, "/replayed/odom",
                                   lambda m: stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                                   contract_qos(True))
    replay = subprocess.Popen(
        [sys.executable, "-m", "mwmr_sim.tools.cli", "replay", str(out / "run.mcap"), "--rate", "20",
         "--topics", "/odom", "--remap", "/odom:=/replayed/odom", "--end", "10.0", "--wait-for-subscribers", "30"],
        env=dict(__import__("os").environ, ROS_DOMAIN_ID=str(domain)), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    finished = probe.spin_until(lambda: replay.poll() is not None, 120.0)
    assert finished and replay.returncode == 0, replay.stderr
    probe.spin_for(1.0)  # deliver what is still in flight (reliable, transient-local)
    # Log times (sim time at receipt) start at the first message; --end 10 s keeps about the first
    # 100 samples (a message can be logged one clock tick late, so allow a few either way).
    assert stamps == sorted(stamps) and len(stamps) == len(set(stamps))
    assert 90 <= len(stamps) <= 102 and max(stamps) - min(stamps) <= int(10.2 * 10**9)


@pytest.mark.parametrize("wheel_input", ["command", "encoders"])
def test_realistic_lockstep_sim_equals_the_batch_runner(tmp_path, wheel_input):
    """50 Hz odometry with 50 ms delay and jitter, noise, drives, slip: the four nodes answer the same
    delayed samples the batch runner hands its controller, and command the same wheel speeds; the observer
    integrates the commands or the encoders of joint_states; the report's metrics are the batch's."""
    import yaml

    from mwmr_control.share import resolve_scenario_path
    from mwmr_sim.log_decode import decode_series, make_decoder
    from mwmr_sim.mcap_io import open_log
    from mwmr_sim.metrics import run_metrics

    source = yaml.safe_load(resolve_scenario_path("realistic").read_text())
    source.setdefault("loop", {})["observer_wheel_input"] = wheel_input
    scenario_file = tmp_path / "realistic_variant.yaml"
    scenario_file.write_text(yaml.safe_dump(source))
    duration = 6.0
    result = mwmr("sim", "--scenario", str(scenario_file), "--run-index", "15", "--duration", str(duration), "--out",
                  str(tmp_path / "out"), "--domain-id", str(next_domain_id()), "--quiet", "--no-plots", timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    contents = open_log(tmp_path / "out" / "run.mcap")
    decode = make_decoder(contents)
    commands = decode_series(contents, decode, "/wheel_commands", lambda m: list(m.velocity), 4)
    scenario = load_scenario(scenario_file, 15, {"duration_s": duration})
    batch = run_closed_loop(scenario, "avpsmo")
    report = json.loads((tmp_path / "out" / "metrics.json").read_text())["per_run"][0]
    expected = run_metrics(batch, scenario)
    np.testing.assert_allclose(report["iae"], expected["iae"], rtol=1e-9)
    np.testing.assert_allclose(report["iae_disturbance"], expected["iae_disturbance"], rtol=1e-9)
    stamps = np.round(batch.measurement_time_s * 1e9).astype(np.int64)
    steps = len(stamps)
    assert np.array_equal(commands.stamps[:steps], stamps)  # the same delayed samples, answered in order
    np.testing.assert_allclose(commands.values[:steps], batch.wheel_command, atol=1e-6)


def test_twist_command_path_tracks_like_the_wheel_speed_path(sim_run, tmp_path):
    """mpc_node publishes J_r w on cmd_vel, the plant turns it back with J_v: J_v J_r w = w for
    coupling-consistent w, so the rectangle is tracked as on the wheel-speed path, to rounding."""
    out, _ = sim_run
    result = mwmr("sim", "--scenario", "rectangle", "--duration", str(DURATION), "--command-interface", "twist",
                  "--out", str(tmp_path), "--domain-id", str(next_domain_id()), "--quiet", "--no-plots", timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    wheels = read_csv(out / "report" / "csv" / "avpsmo_run01.csv")
    twist = read_csv(tmp_path / "report" / "csv" / "avpsmo_run01.csv")
    for name in ("x", "y", "phi"):
        assert np.max(np.abs(twist[name] - wheels[name])) <= 1e-9, name
    metrics = json.loads((tmp_path / "metrics.json").read_text())["per_run"][0]
    assert metrics["constraint_violations"] == 0
