"""``mwmr view``: the pure payload logic, and the server seen through a Foxglove WebSocket client.

The end-to-end tests start ``mwmr view`` as a process (``--port 0``, the port
read from its first line), connect with the ``websockets`` client using the
SDK's subprotocol, check the advertised channels and compare decoded values
with what was logged or published.
"""

from __future__ import annotations

import json
import math
import signal
import struct
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import NodeProcess, next_domain_id
from mwmr_sim.live_view import (
    TOPIC_DISTURBANCE,
    TOPIC_POSE,
    TOPIC_REFERENCE_POSE,
    TOPIC_SCENE,
    TOPIC_TF,
    TOPIC_TRACKING_ERROR,
    TOPIC_WHEELS_COMMANDED,
    LiveView,
    StampJoiner,
    to_foxglove,
    wrap_angle,
)

SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk 0.30 accepts (not the older foxglove.websocket.v1)
NS = 1_000_000_000
T_NS = 100_000_000  # sample time of the synthetic log [ns]
T0_NS = 5 * NS + 123  # first stamp: seconds and nanoseconds both non-zero
N = 30
WHEELS_ON_TOPIC = ["rear_right_wheel_joint", "front_left_wheel_joint", "rear_left_wheel_joint",
                   "front_right_wheel_joint"]  # not the core's order: the view must go by name


# ------------------------------------------------------------- pure logic
def test_joiner_pairs_exact_interpolated_and_held():
    j = StampJoiner(angle_index=(0,), max_wait_ns=10)
    assert j.add_primary(5, [0.0]) == []  # waits for the secondary stream to reach t = 5
    out = j.add_secondary(5, [3.1])
    assert [(o.stamp_ns, o.match) for o in out] == [(5, "exact")]
    j.add_secondary(15, [-3.1])  # heading crossing pi: interpolate the short way
    (mid,) = j.add_primary(10, [0.0])
    assert mid.match == "interpolated"
    assert mid.secondary[0] == pytest.approx(wrap_angle(3.1 + 0.5 * (2 * math.pi - 6.2)))
    assert j.add_primary(20, [0.0]) == []
    (held,) = j.add_primary(30, [0.0])  # the secondary stream stalled: after max_wait, hold its newest
    assert (held.stamp_ns, held.match, held.secondary[0]) == (20, "held", -3.1)
    (last,) = j.flush()
    assert last.stamp_ns == 30


def test_tracking_error_is_reference_minus_pose_with_wrapped_heading():
    view = LiveView()
    view.odometry(T0_NS, [1.0, 2.0, 3.1])
    (err,) = [o for o in view.reference(T0_NS, [1.5, 1.8, -3.1]) if o.topic == TOPIC_TRACKING_ERROR]
    p = err.payload
    assert (p["x"], p["y"]) == (pytest.approx(0.5), pytest.approx(-0.2))
    assert p["phi"] == pytest.approx(2 * math.pi - 6.2)
    assert p["distance"] == pytest.approx(math.hypot(0.5, 0.2))
    assert p["timestamp"] == {"sec": 5, "nsec": 123} and err.log_time_ns == T0_NS
    assert p["reference_match"] == "exact"


def test_disturbance_without_truth_still_shows_the_estimate():
    view = LiveView(max_wait_ns=2 * T_NS)
    out = []
    for k in range(4):
        out += view.estimate(k * T_NS, [0.1 * k, 0.0, 0.0])
    out += view.flush()
    assert [o.log_time_ns for o in out] == [k * T_NS for k in range(4)]
    assert all("truth" not in o.payload and o.payload["truth_match"] == "none" for o in out)
    assert out[3].payload["estimate"]["x"] == pytest.approx(0.3)


def test_wheel_speeds_by_name_and_coupling_residual():
    view = LiveView()
    (out,) = view.wheel_speeds(7, WHEELS_ON_TOPIC, [4.0, 1.0, 3.0, 2.0])
    assert out.topic == TOPIC_WHEELS_COMMANDED
    assert out.payload["velocity"]["front_left_wheel_joint"] == 1.0
    assert out.payload["coupling_residual"] == pytest.approx(1.0 + 2.0 - 3.0 - 4.0)
    assert view.wheel_speeds(7, WHEELS_ON_TOPIC, [1.0]) == []  # names and values disagree: ignored


def test_typed_payloads_encode():
    view = LiveView(scene_every=1)
    outs = view.odometry(0, [0.0, 0.0, 0.0]) + view.reference(0, [0.1, 0.0, 0.0]) + view.odometry(T_NS, [1.0, 0, 0])
    topics = {o.topic for o in outs}
    assert {TOPIC_POSE, TOPIC_REFERENCE_POSE, TOPIC_TF, TOPIC_SCENE} <= topics
    for o in outs:
        if not isinstance(o.payload, dict):
            assert len(to_foxglove(o.payload).encode()) > 0


def _layout_panels(node, configs: dict) -> list[str]:
    """Panel ids in a mosaic tree, tabs included."""
    if node is None:
        return []
    if isinstance(node, str):
        ids = [node]
        for tab in configs.get(node, {}).get("tabs", []) if node.startswith("Tab!") else []:
            ids += _layout_panels(tab["layout"], configs)
        return ids
    return _layout_panels(node["first"], configs) + _layout_panels(node["second"], configs)


def _has_field(schema: dict, fields: list[str]) -> bool:
    for name in fields:
        props = schema.get("properties", {})
        if name in props:
            schema = props[name]
        elif isinstance(schema.get("additionalProperties"), dict):
            schema = schema["additionalProperties"]
        else:
            return False
    return True


def test_layout_uses_only_topics_and_fields_that_exist():
    from mwmr_sim.live_view import JSON_CHANNELS, ROLES, TYPED_CHANNELS, absolute_topic

    layout = json.loads((Path(__file__).resolve().parent.parent / "config/foxglove/mwmr_layout.json").read_text())
    configs = layout["configById"]
    shown = _layout_panels(layout["layout"], configs)
    assert set(shown) == set(configs), "every panel is placed once and every placed panel is configured"
    recorded = {absolute_topic(rel) for rel in ROLES} | {"/diagnostics"}
    topics: set[str] = set()
    for panel_id, config in configs.items():
        for series in config.get("paths", []):
            for path in (series["value"], series.get("xValuePath")):
                if path is None:
                    continue
                topic, _, fields = path.partition(".")
                topics.add(topic)
                if topic in JSON_CHANNELS:
                    assert _has_field(JSON_CHANNELS[topic], fields.split(".")), (panel_id, path)
        topics |= set(config.get("topics", {}))
        if "topicToRender" in config:
            topics.add(config["topicToRender"])
    assert topics <= recorded | set(JSON_CHANNELS) | set(TYPED_CHANNELS), topics - recorded
    assert {"/odom", "/reference/odom", "/disturbance_estimate", "/sim/disturbance", "/wheel_commands",
            "/diagnostics", "/mwmr_view/tracking_error", "/mwmr_view/disturbance", "/mwmr_view/scene"} <= topics


# --------------------------------------------------------- synthetic log
def pose_at(k: int) -> np.ndarray:
    return np.array([0.1 * k, 0.05 * k, wrap_angle(3.0 + 0.02 * k)])  # heading crosses +-pi at k = 8


def error_at(k: int) -> np.ndarray:
    return np.array([0.2 + 0.01 * k, -0.1, 0.3 - 0.01 * k])


def estimate_at(k: int) -> np.ndarray:
    return np.array([0.1, 0.2 * math.sin(0.3 * k), -0.05 * k])


def truth_at(k: int) -> np.ndarray:
    return estimate_at(k) + np.array([0.01, -0.02, 0.03])


def wheels_at(k: int) -> list[float]:
    return [1.0 + k, 2.0 + k, 3.0 + k, 4.0 + k]  # in WHEELS_ON_TOPIC order


def write_log(path: Path) -> None:
    """N lockstep samples of every topic the view reads, plus diagnostics."""
    from rclpy.serialization import serialize_message

    from mwmr_control.nodes.conversions import (
        make_diagnostics,
        make_joint_state,
        make_odometry,
        make_twist_stamped,
        ns_to_stamp,
    )
    from mwmr_sim.mcap_io import Ros2McapWriter

    qos = [{"reliability": "reliable", "durability": "transient_local", "depth": 20}]
    with Ros2McapWriter(path) as writer:
        ch = {t: writer.add_channel(t, ty, qos) for t, ty in [
            ("/odom", "nav_msgs/msg/Odometry"), ("/sim/disturbance", "geometry_msgs/msg/TwistStamped"),
            ("/reference/odom", "nav_msgs/msg/Odometry"), ("/disturbance_estimate", "geometry_msgs/msg/TwistStamped"),
            ("/wheel_commands", "sensor_msgs/msg/JointState"), ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")]}
        for k in range(N):
            t = T0_NS + k * T_NS
            reference = pose_at(k) + error_at(k)
            reference[2] = wrap_angle(reference[2])
            msgs = [("/odom", make_odometry(t, pose_at(k), np.zeros(3))),
                    ("/sim/disturbance", make_twist_stamped(t, truth_at(k))),
                    ("/reference/odom", make_odometry(t, reference, np.zeros(3))),
                    ("/disturbance_estimate", make_twist_stamped(t, estimate_at(k))),
                    ("/wheel_commands", make_joint_state(t, WHEELS_ON_TOPIC, np.array(wheels_at(k))))]
            if k % 10 == 0:
                msgs.append(("/diagnostics", make_diagnostics(ns_to_stamp(t), "mwmr/mpc", b"\x00", "ok", {"k": k})))
            for topic, msg in msgs:
                writer.write(ch[topic], serialize_message(msg), t, t)


# ---------------------------------------------------------------- client
#: Runs ``mwmr view`` with rclpy and the message packages unimportable (log mode needs no ROS).
WITHOUT_ROS = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('rclpy', 'nav_msgs', 'geometry_msgs', 'sensor_msgs', 'rosidl_runtime_py'):
            raise ImportError('blocked in this test: ' + name)
sys.meta_path.insert(0, Block())
from mwmr_sim.tools.cli import main
sys.exit(main(['view', *sys.argv[1:]]))
"""


def start_view(tmp_path: Path, *args: str, domain_id: int, name: str = "view",
               without_ros: bool = False) -> tuple[NodeProcess, int]:
    """``mwmr view ... --port 0`` as a process; returns it and the port it serves on."""
    command = ["-c", WITHOUT_ROS] if without_ros else ["-m", "mwmr_sim.tools.cli", "view"]
    proc = NodeProcess([sys.executable, *command, "--port", "0", *args], domain_id, tmp_path / f"{name}.log")
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        for line in proc.output().splitlines():
            if "serving" in line and "ws://127.0.0.1:" in line:
                return proc, int(line.split("ws://127.0.0.1:")[1].split()[0].rstrip(")"))
        if proc.process.poll() is not None:
            break
        time.sleep(0.05)  # polling the process's output for its first line
    proc.stop()
    raise AssertionError(f"mwmr view did not start:\n{proc.output()}")


class FoxgloveClient:
    """A minimal Foxglove WebSocket client: server info, channels, subscriptions, message data."""

    def __init__(self, port: int) -> None:
        from websockets.sync.client import connect

        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=5)
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.by_subscription: dict[int, str] = {}
        self.messages: dict[str, list[tuple[int, bytes]]] = {}  # topic -> [(log time ns, payload)]
        self.times: list[int] = []

    def __enter__(self) -> "FoxgloveClient":
        self.ws.__enter__()
        assert self.ws.subprotocol == SUBPROTOCOL
        return self

    def __exit__(self, *exc: object) -> None:
        self.ws.__exit__(*exc)

    def pump(self, until, timeout_s: float) -> bool:
        """Handle incoming frames until ``until(self)`` holds; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while not until(self):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            try:
                frame = self.ws.recv(timeout=min(remaining, 0.5))
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    self.server_info = msg
                elif msg["op"] == "advertise":
                    self.channels.update({c["topic"]: c for c in msg["channels"]})
            elif frame[0] == 0x01:  # message data: subscription id u32, log time u64, payload (little endian)
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                self.messages.setdefault(self.by_subscription[sub], []).append((log_time, bytes(frame[13:])))
            elif frame[0] == 0x02:  # time: u64
                self.times.append(struct.unpack_from("<Q", frame, 1)[0])
        return True

    def subscribe_all(self) -> None:
        subs = []
        for i, (topic, channel) in enumerate(sorted(self.channels.items()), start=1):
            self.by_subscription[i] = topic
            subs.append({"id": i, "channelId": channel["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def json(self, topic: str) -> list[dict]:
        return [json.loads(p) for _, p in self.messages.get(topic, [])]

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, []))


def stop_cleanly(proc: NodeProcess) -> None:
    code = proc.stop(signal.SIGINT)
    out = proc.output()
    assert code == 0, out
    assert "Traceback" not in out and "Callback failed" not in out, out


VIEW_JSON = {TOPIC_TRACKING_ERROR: "mwmr.TrackingError", TOPIC_DISTURBANCE: "mwmr.DisturbanceComparison",
             TOPIC_WHEELS_COMMANDED: "mwmr.WheelSpeeds"}
VIEW_TYPED = {TOPIC_POSE: "foxglove.PoseInFrame", TOPIC_REFERENCE_POSE: "foxglove.PoseInFrame",
              TOPIC_TF: "foxglove.FrameTransform", TOPIC_SCENE: "foxglove.SceneUpdate"}


# ------------------------------------------------------------ end to end
def test_log_mode_serves_recorded_topics_and_view_channels(tmp_path):
    log = tmp_path / "run.mcap"
    write_log(log)
    proc, port = start_view(tmp_path, "--log", str(log), "--rate", "10", domain_id=next_domain_id(), without_ros=True)
    try:
        with FoxgloveClient(port) as client:
            _check_log_session(client)
    finally:
        stop_cleanly(proc)
    _check_log_values(client)


def _check_log_session(client: FoxgloveClient) -> None:
    wanted = {"/odom", "/reference/odom", "/disturbance_estimate", "/sim/disturbance", "/wheel_commands",
              "/diagnostics", *VIEW_JSON, *VIEW_TYPED}
    assert client.pump(lambda c: wanted <= set(c.channels), 5.0), sorted(client.channels)
    assert client.server_info["name"].startswith("mwmr view")
    assert "time" in client.server_info["capabilities"]
    for topic, schema_name in VIEW_JSON.items():
        ch = client.channels[topic]
        assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == ("json", schema_name, "jsonschema")
        assert json.loads(ch["schema"])["type"] == "object"
    for topic, schema_name in VIEW_TYPED.items():
        ch = client.channels[topic]
        assert (ch["encoding"], ch["schemaName"]) == ("protobuf", schema_name)
    odom = client.channels["/odom"]
    assert (odom["encoding"], odom["schemaName"], odom["schemaEncoding"]) == ("cdr", "nav_msgs/msg/Odometry",
                                                                              "ros2msg")
    client.subscribe_all()  # playback starts once the subscriptions settle
    assert client.pump(lambda c: c.count(TOPIC_TRACKING_ERROR) >= N and c.count(TOPIC_DISTURBANCE) >= N
                       and c.count(TOPIC_WHEELS_COMMANDED) >= N and c.count("/odom") >= N, 10.0), \
        {t: len(m) for t, m in client.messages.items()}


def _check_log_values(client: FoxgloveClient) -> None:
    stamps = [T0_NS + k * T_NS for k in range(N)]
    errors = client.json(TOPIC_TRACKING_ERROR)
    assert [t for t, _ in client.messages[TOPIC_TRACKING_ERROR]] == stamps  # log time = message stamp
    for k, e in enumerate(errors):
        assert [e["x"], e["y"], e["phi"]] == pytest.approx(error_at(k).tolist(), abs=1e-9)
        assert e["reference_match"] == "exact"
        assert e["timestamp"] == {"sec": stamps[k] // NS, "nsec": stamps[k] % NS}
    for k, d in enumerate(client.json(TOPIC_DISTURBANCE)):
        assert [d["estimate"][a] for a in ("x", "y", "omega")] == pytest.approx(estimate_at(k).tolist())
        assert [d["truth"][a] for a in ("x", "y", "omega")] == pytest.approx(truth_at(k).tolist())
        assert [d["error"][a] for a in ("x", "y", "omega")] == pytest.approx([0.01, -0.02, 0.03])
    for k, w in enumerate(client.json(TOPIC_WHEELS_COMMANDED)):
        assert w["velocity"] == dict(zip(WHEELS_ON_TOPIC, wheels_at(k)))
        assert w["coupling_residual"] == pytest.approx((2 + k) + (4 + k) - (3 + k) - (1 + k))
    # The forwarded CDR decodes with the advertised ros2msg schema to what was logged.
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    odom = client.channels["/odom"]
    schema = Schema(id=1, name=odom["schemaName"], encoding="ros2msg", data=odom["schema"].encode())
    decode = DecoderFactory().decoder_for("cdr", schema)
    for k, (log_time, data) in enumerate(client.messages["/odom"]):
        msg = decode(data)
        assert log_time == stamps[k]
        assert [msg.pose.pose.position.x, msg.pose.pose.position.y] == pytest.approx(pose_at(k)[:2].tolist())
    assert client.count(TOPIC_SCENE) >= 1 and client.count(TOPIC_POSE) == N and client.times


def test_help_explains_both_modes():
    from conftest import mwmr

    result = mwmr("view", "--help", timeout=60)
    assert result.returncode == 0 and "usage: mwmr view" in result.stdout
    for word in ("--log", "--rate", "--loop", "--namespace", "--port", "/mwmr_view/tracking_error", "mwmr_layout.json"):
        assert word in result.stdout


def test_log_mode_errors_are_one_line(tmp_path):
    from conftest import mwmr

    missing = mwmr("view", "--log", str(tmp_path / "nope.mcap"), timeout=60)
    assert missing.returncode == 1 and "no such file" in missing.stderr
    not_mcap = tmp_path / "junk.mcap"
    not_mcap.write_bytes(b"not an mcap file")
    junk = mwmr("view", "--log", str(not_mcap), timeout=60)
    assert junk.returncode == 1 and "not an MCAP file" in junk.stderr
    for result in (missing, junk):
        assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_busy_port_is_one_line(tmp_path):
    import socket

    from conftest import mwmr

    log = tmp_path / "run.mcap"
    write_log(log)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        result = mwmr("view", "--log", str(log), "--port", str(busy.getsockname()[1]), timeout=60)
    assert result.returncode == 1, result.stderr
    assert "cannot serve on 127.0.0.1" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_live_mode_serves_odometry_from_ros(tmp_path, probe_factory):
    from nav_msgs.msg import Odometry

    from mwmr_control.nodes.conversions import contract_qos, make_odometry

    domain = next_domain_id()
    probe = probe_factory(domain)
    odom_pub = probe.node.create_publisher(Odometry, "/odom", contract_qos(lockstep=False))
    ref_pub = probe.node.create_publisher(Odometry, "/reference/odom", contract_qos(lockstep=False))
    proc, port = start_view(tmp_path, domain_id=domain, name="view_live")
    try:
        with FoxgloveClient(port) as client:
            assert client.pump(lambda c: {"/odom", TOPIC_TRACKING_ERROR} <= set(c.channels), 5.0), \
                sorted(client.channels)
            client.subscribe_all()
            assert probe.spin_until(lambda: odom_pub.get_subscription_count() >= 1
                                    and ref_pub.get_subscription_count() >= 1, 10.0), proc.output()
            # Publish a sample at a time until the client has seen three tracking errors (or a deadline):
            # matching on the ROS side and the client's subscriptions finish in their own time.
            k = 0
            deadline = time.monotonic() + 10.0
            while client.count(TOPIC_TRACKING_ERROR) < 3 and time.monotonic() < deadline:
                t = T0_NS + k * T_NS
                odom_pub.publish(make_odometry(t, pose_at(k), np.zeros(3)))
                ref_pub.publish(make_odometry(t, pose_at(k) + error_at(k), np.zeros(3)))
                k += 1
                probe.spin_for(0.02)
                client.pump(lambda c: False, 0.05)
    finally:
        stop_cleanly(proc)
    errors = client.json(TOPIC_TRACKING_ERROR)
    assert len(errors) >= 3, {t: len(m) for t, m in client.messages.items()}
    for e in errors:
        kk = (e["timestamp"]["sec"] * NS + e["timestamp"]["nsec"] - T0_NS) // T_NS
        assert [e["x"], e["y"], e["phi"]] == pytest.approx(error_at(kk).tolist(), abs=1e-9)
        assert e["reference_match"] == "exact"
    assert client.channels["/odom"]["schemaName"] == "nav_msgs/msg/Odometry"
    assert client.count("/odom") >= 3
