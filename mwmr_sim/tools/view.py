"""``mwmr view``: serve the running system, or a recorded log, to Foxglove over its WebSocket protocol.

Live (default): subscribes to the system's topics in the current ROS domain
(ROS_DOMAIN_ID) and serves them with the foxglove-sdk WebSocket server.
Log (--log FILE): plays an MCAP log at its own timing x --rate, without
ROS. Either way the recorded topics go out as they are (CDR, ros2msg
schemas) and the view adds its own channels, stamped with the message stamps:

  /mwmr_view/pose, /mwmr_view/reference_pose   foxglove.PoseInFrame in odom
  /mwmr_view/tf                                 foxglove.FrameTransform odom -> base_link, reference
  /mwmr_view/scene                              foxglove.SceneUpdate: paths driven so far
  /mwmr_view/tracking_error                     JSON: reference - pose (x, y [m], phi [rad])
  /mwmr_view/disturbance                        JSON: estimate f_hat vs truth f, body frame
  /mwmr_view/wheel_speeds/commanded (measured)  JSON: wheel speeds [rad/s] by joint name

In Foxglove: Open connection -> Foxglove WebSocket -> ws://HOST:PORT, then
import the layout config/foxglove/mwmr_layout.json.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

from foxglove.websocket import ServerListener

from mwmr_sim.live_view import (
    JSON_CHANNELS,
    ROLES,
    TYPED_CHANNELS,
    LiveView,
    Output,
    absolute_topic,
    feed,
    stamp_of,
    to_foxglove,
)
from mwmr_sim.log_decode import make_decoder
from mwmr_sim.mcap_io import LogError, import_message_type, open_log

PROG = "mwmr view"
#: Settle time after a client's first subscription before a log starts playing [s]:
#: a client subscribes to its panels' topics one after the other.
SUBSCRIBE_SETTLE_S = 0.3
SUBSCRIBE_SETTLE_MAX_S = 2.0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description=__doc__.split("\n\n", 1)[1], formatter_class=_Formatter,
        epilog="ROS arguments (live mode) follow --ros-args, e.g. "
               "`mwmr view --ros-args -r odom:=/base/odom`. Exit: Ctrl-C or SIGTERM (code 0).")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to serve on (loopback by default; 0.0.0.0 exposes it to the network)")
    parser.add_argument("--port", type=int, default=8765, help="TCP port (0: any free port, printed at start)")
    parser.add_argument("--namespace", default="", help="namespace of the system's topics, e.g. robot1")
    parser.add_argument("--log", type=Path, metavar="FILE.mcap", help="play this MCAP log instead of live ROS")
    parser.add_argument("--rate", type=float, default=1.0, help="log mode: playback speed, x the log's timing")
    parser.add_argument("--loop", action="store_true", help="log mode: play again from the start at the end")
    parser.add_argument("--no-wait", action="store_true",
                        help="log mode: start playing at once instead of when a client first subscribes")
    parser.add_argument("--joint-states", action="store_true",
                        help="live mode: also show measured wheel speeds from joint_states")
    parser.add_argument("--best-effort", action="store_true",
                        help="live mode: subscribe best-effort (for drivers publishing best-effort odometry)")
    parser.add_argument("--scene-every", type=int, default=10,
                        help="send the driven paths with every N-th odometry message")
    return parser


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    pass


# ------------------------------------------------------------------ server
class _Listener(ServerListener):
    """Notes when clients subscribe (log mode starts playing then); the SDK's defaults for the rest."""

    def __init__(self) -> None:
        self.subscribed = threading.Event()
        self.first_s: float | None = None
        self.last_s: float | None = None

    def on_subscribe(self, client: Any, channel: Any) -> None:
        now = time.monotonic()
        self.first_s = self.first_s or now
        self.last_s = now
        self.subscribed.set()


class ViewServer:
    """The Foxglove WebSocket server with the view's channels and the forwarded ROS topics.

    Raises
    ------
    RuntimeError
        When the server cannot start (e.g. the port is busy).
    """

    def __init__(self, host: str, port: int, name: str) -> None:
        import foxglove
        from foxglove import channels as fc

        self._foxglove = foxglove
        self.listener = _Listener()
        self._channels: dict[str, Any] = {}
        typed = {"foxglove.PoseInFrame": fc.PoseInFrameChannel, "foxglove.FrameTransform": fc.FrameTransformChannel,
                 "foxglove.SceneUpdate": fc.SceneUpdateChannel}
        for topic, schema_name in TYPED_CHANNELS.items():
            self._channels[topic] = typed[schema_name](topic)
        for topic, schema in JSON_CHANNELS.items():
            self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="json")
        self.server = foxglove.start_server(name=name, host=host, port=port, server_listener=self.listener,
                                            capabilities=[foxglove.Capability.Time])
        self._last_time_s = 0.0

    @property
    def port(self) -> int:
        return int(self.server.port)

    def add_ros_topic(self, topic: str, type_name: str, definition: str) -> None:
        """Advertise a ROS topic forwarded as CDR with its ``ros2msg`` definition."""
        if topic in self._channels:
            return
        schema = self._foxglove.Schema(name=type_name, encoding="ros2msg", data=definition.encode())
        self._channels[topic] = self._foxglove.Channel(topic, schema=schema, message_encoding="cdr")

    def forward(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """One serialized (CDR) message of a forwarded ROS topic."""
        channel = self._channels.get(topic)
        if channel is not None:
            channel.log(bytes(data), log_time=int(log_time_ns))

    def publish(self, outputs: list[Output]) -> None:
        """The view's own messages."""
        for out in outputs:
            channel = self._channels[out.topic]
            if isinstance(out.payload, dict):
                channel.log(out.payload, log_time=out.log_time_ns)
            else:
                channel.log(to_foxglove(out.payload), log_time=out.log_time_ns)

    def time(self, stamp_ns: int) -> None:
        """Tell clients the current time (at most every 50 ms of wall time)."""
        now = time.monotonic()
        if now - self._last_time_s >= 0.05:
            self._last_time_s = now
            self.server.broadcast_time(int(stamp_ns))

    def new_session(self) -> None:
        """Make clients drop what they have (a log starting again goes back in time)."""
        self.server.clear_session()

    def stop(self) -> None:
        self.server.stop()


def start_server(args: argparse.Namespace, name: str) -> ViewServer | None:
    """The server, or None after a one-line error."""
    try:
        return ViewServer(args.host, args.port, name)
    except RuntimeError as exc:
        reason = str(exc).removeprefix("FoxgloveError: ")
        print(f"{PROG}: cannot serve on {args.host}:{args.port}: {reason}", file=sys.stderr)
        return None


def announce(server: ViewServer, args: argparse.Namespace, source: str) -> None:
    url = f"ws://{args.host}:{server.port}"
    app = server.server.app_url()
    print(f"{PROG}: serving {source} on {url}" + (f" (open in the browser: {app})" if app else ""), flush=True)


# --------------------------------------------------------------------- log
def _stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (instead of a KeyboardInterrupt anywhere)."""
    stop = threading.Event()

    def handler(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def _wait_for_client(listener: _Listener, stop: threading.Event) -> None:
    """Until a client has subscribed and its subscriptions have settled (or a stop)."""
    while not stop.is_set():
        if listener.subscribed.is_set():
            now = time.monotonic()
            if now - listener.last_s >= SUBSCRIBE_SETTLE_S or now - listener.first_s >= SUBSCRIBE_SETTLE_MAX_S:
                return
        stop.wait(0.05)


def run_log(args: argparse.Namespace) -> int:
    """Play ``args.log`` to Foxglove; no rclpy."""
    try:
        contents = open_log(args.log)
    except LogError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 1
    if not contents.messages:
        print(f"{PROG}: {args.log}: no messages to play", file=sys.stderr)
        return 1
    if not contents.complete:
        print(f"{PROG}: {args.log}: {contents.describe()}; playing what is readable", file=sys.stderr)
    roles = {absolute_topic(rel, args.namespace): role for rel, (role, _) in ROLES.items()}
    decode = make_decoder(contents)
    messages = sorted(contents.messages, key=lambda m: m.log_time_ns)
    stop = _stop_on_signals()
    server = start_server(args, name=f"mwmr view: {args.log.name}")
    if server is None:
        return 1
    try:
        for topic, type_name in contents.channels.items():
            if type_name in contents.definitions:
                server.add_ros_topic(topic, type_name, contents.definitions[type_name])
        view = LiveView(scene_every=args.scene_every)
        announce(server, args, f"{args.log} ({len(messages)} messages, {len(contents.channels)} topics)")
        if not args.no_wait:
            print(f"{PROG}: playback starts when a client subscribes", flush=True)
            _wait_for_client(server.listener, stop)
        bad = 0
        while not stop.is_set():
            bad += _play_once(messages, roles, decode, view, server, args.rate, stop)
            if stop.is_set() or not args.loop:
                break
            view.reset()
            server.new_session()
        if bad:
            print(f"{PROG}: {bad} messages could not be decoded and were only forwarded", file=sys.stderr)
        if not stop.is_set():
            print(f"{PROG}: end of the log; still serving (Ctrl-C to stop)", flush=True)
            stop.wait()
    finally:
        server.stop()
    return 0


def _play_once(messages: list, roles: dict[str, str], decode: Callable, view: LiveView, server: ViewServer,
               rate: float, stop: threading.Event) -> int:
    """One pass over the log at its timing / ``rate``; returns the count of undecodable messages."""
    start = time.monotonic()
    first = messages[0].log_time_ns
    bad = 0
    for m in messages:
        delay = start + (m.log_time_ns - first) / 1e9 / rate - time.monotonic()
        if delay > 0 and stop.wait(delay):
            return bad
        # The recorder writes the header stamp as publish time: the message's own time.
        server.forward(m.topic, m.data, m.publish_time_ns or m.log_time_ns)
        role = roles.get(m.topic)
        if role is None:
            continue
        try:
            msg = decode(m.type_name, m.data)
            outputs = feed(view, role, msg)
        except Exception:  # noqa: BLE001 - one bad message never stops the view
            bad += 1
            continue
        server.publish(outputs)
        if role == "odometry":
            server.time(stamp_of(msg))
    server.publish(view.flush())
    return bad


# -------------------------------------------------------------------- live
def run_live(args: argparse.Namespace, ros_args: list[str]) -> int:
    """Subscribe in the current ROS domain and serve until Ctrl-C / SIGTERM."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message

    from mwmr_control.nodes.runtime import run_node
    from mwmr_sim.mcap_io import message_definition

    server = start_server(args, name="mwmr view: live")
    if server is None:
        return 1
    view = LiveView(scene_every=args.scene_every)
    # Reliable + volatile matches the lockstep (transient-local) and the real-time
    # (volatile) publishers alike; best effort on request for best-effort drivers.
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, durability=DurabilityPolicy.VOLATILE,
                     reliability=ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE)
    inputs = {rel: spec for rel, spec in ROLES.items() if rel != "joint_states" or args.joint_states}
    inputs["diagnostics"] = (None, "diagnostic_msgs/msg/DiagnosticArray")

    reported: set[str] = set()

    def make_callback(topic: str, role: str | None, cls: type) -> Callable[[bytes], None]:
        def on_message(data: bytes) -> None:
            try:
                msg = deserialize_message(data, cls)
                stamp = stamp_of(msg)
                server.forward(topic, data, stamp)
                if role is not None:
                    server.publish(feed(view, role, msg))
                    if role == "odometry":
                        server.time(stamp)
            except Exception as exc:  # noqa: BLE001 - one bad message never stops the view
                if topic not in reported:  # once per topic: a bad stream must not flood the terminal
                    reported.add(topic)
                    print(f"{PROG}: ignoring messages on {topic} that cannot be shown: {exc}", file=sys.stderr)

        return on_message

    def make_node() -> Any:
        node = rclpy.create_node("mwmr_view", namespace=args.namespace.strip("/") or None)
        topics = []
        for rel, (role, type_name) in inputs.items():
            cls = import_message_type(type_name)
            topic = node.resolve_topic_name(rel)
            server.add_ros_topic(topic, type_name, message_definition(type_name))
            node.create_subscription(cls, rel, make_callback(topic, role, cls), qos, raw=True)
            topics.append(topic)
        announce(server, args, f"ROS topics {' '.join(topics)}")
        return node

    try:
        return run_node("mwmr_view", make_node, ["mwmr-view", *ros_args])
    finally:
        server.stop()


# -------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.rate > 0.0:
        parser.error(f"--rate {args.rate!r} is invalid: allowed > 0")
    if not 0 <= args.port <= 65535:
        parser.error(f"--port {args.port!r} is invalid: allowed 0..65535")
    if args.scene_every < 1:
        parser.error(f"--scene-every {args.scene_every!r} is invalid: allowed >= 1")
    if args.log is not None:
        if ros_args:
            parser.error("--ros-args apply to live mode only, not with --log")
        return run_log(args)
    return run_live(args, ros_args)


if __name__ == "__main__":
    sys.exit(main())
