"""Options of the mwmr_sim nodes (plant, recorder, replay) and their parameter schemas.

No rclpy here, so ``mwmr params`` and the generated ``config/<node>.yaml``
read them without starting ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

from mwmr_control.model import DEFAULT_WHEEL_JOINTS
from mwmr_control.nodes.options import WHEEL_NAMES_TEXT, require_distinct_joints
from mwmr_control.scheduling import MAX_NICENESS, OFF_PATH_NICENESS
from mwmr_control.schema import NodeSchema, Section, param, validate_fields
from mwmr_sim.mcap_io import COMPRESSION
from mwmr_sim.plant import PlantConfig


def _drop_empty_names(options: object, *names: str) -> None:
    """Remove empty entries of topic lists (``['']`` is how a ROS command line writes an empty list)."""
    for name in names:
        object.__setattr__(options, name, tuple(t for t in getattr(options, name) if t))


@dataclass(frozen=True)
class PlantNodeOptions:
    """Top-level options of ``plant_node``."""

    scenario: str = param("rectangle", "scenario name or YAML path: robot, start pose, disturbance, plant options",
                          read_only=True)
    run_index: int = param(1, "Monte Carlo run n_e of the scenario", lower=1, upper=10000, read_only=True)
    lockstep: bool = param(True, "wait for each command before integrating (deterministic); false: wall-clock timer",
                           read_only=True)
    duration_s: float = param(0.0, "simulated time before exiting; 0 = the scenario's (real-time mode: forever)", "s",
                              lower=0.0, upper=1e6, read_only=True)
    expected_odom_subscribers: int = param(3, "lockstep start condition: matched odom subscribers (observer, mpc "
                                           "and reference [+ recorder])", "subscribers", lower=0, upper=100,
                                           read_only=True)
    wait_for_start_signal: bool = param(False, "do not step before a message on /sim/start (mwmr sim sends it "
                                        "after discovery, so the log holds the whole run); lockstep also waits for "
                                        "its peers", read_only=True)
    command_input: str = param("wheels", "what the simulated base takes: wheels (sensor_msgs/JointState on "
                               "wheel_commands) or twist (geometry_msgs/TwistStamped on cmd_vel, turned into wheel "
                               "speeds with J_v of the nominal robot, as a base driver does)",
                               choices=("wheels", "twist"), read_only=True)
    command_timeout_s: float = param(0.5, "real-time mode: a command older than this is replaced by zero speeds", "s",
                                     lower=0.01, upper=60.0)
    wheel_joint_names: tuple[str, ...] = param(DEFAULT_WHEEL_JOINTS, WHEEL_NAMES_TEXT, length=4, read_only=True)

    def __post_init__(self) -> None:
        validate_fields(self)
        require_distinct_joints("wheel_joint_names", self.wheel_joint_names)


@dataclass(frozen=True)
class RecorderOptions:
    """Options of ``recorder_node`` (``mwmr record`` sets them from its flags)."""

    output: str = param("mwmr.mcap", "MCAP file to write; it must not exist (never overwritten)", read_only=True)
    topics: tuple[str, ...] = param((), "topics to record; empty: every topic, including ones that appear later",
                                    kind="str_list", read_only=True)
    exclude: tuple[str, ...] = param(("/rosout", "/parameter_events"), "topics never recorded", read_only=True)
    compression: str = param("zstd", "chunk compression", choices=tuple(COMPRESSION), read_only=True)
    chunk_size_bytes: int = param(256 * 1024, "close a chunk at this size", "bytes", lower=1024, upper=2**30,
                                  read_only=True)
    flush_period_s: float = param(0.5, "close the open chunk at least this often (bounds what a SIGKILL loses)", "s",
                                  lower=0.01, upper=60.0, read_only=True)
    discovery_period_s: float = param(0.2, "how often new topics are looked for", "s", lower=0.01, upper=60.0,
                                      read_only=True)
    metadata_json: str = param("", "JSON object {name: {key: value}} stored as MCAP metadata (scenario, parameters)",
                               read_only=True)
    niceness: int = param(0, "raise the process's nice value by this at start, so the recorder yields the CPU to "
                             "the control loop (real time; mwmr sim --realtime starts it at nice "
                             f"{OFF_PATH_NICENESS['recorder_node']} instead). Keep 0 when the machine is saturated "
                             "(lockstep): a starved recorder can fall behind its queue", "1",
                          lower=0, upper=MAX_NICENESS, read_only=True)

    def __post_init__(self) -> None:
        validate_fields(self)
        _drop_empty_names(self, "topics", "exclude")


@dataclass(frozen=True)
class ReplayOptions:
    """Options of ``replay_node`` (``mwmr replay`` sets them from its flags)."""

    input: str = param("", "MCAP file (or rosbag2 folder) to play", read_only=True)
    rate: float = param(1.0, "playback speed relative to real time", "1", lower=1e-3, upper=1e3, read_only=True)
    start_offset_s: float = param(0.0, "skip messages logged before this time after the first one", "s",
                                  lower=0.0, upper=1e7, read_only=True)
    end_offset_s: float = param(-1.0, "stop after this time after the first message; -1: play to the end", "s",
                                lower=-1.0, upper=1e7, read_only=True)
    topics: tuple[str, ...] = param((), "play only these topics; empty: all", kind="str_list", read_only=True)
    exclude: tuple[str, ...] = param((), "never play these topics", kind="str_list", read_only=True)
    remap: tuple[str, ...] = param((), "topic renames, each 'from:=to'", kind="str_list", read_only=True)
    loop: bool = param(False, "play again from the start at the end", read_only=True)
    clock: bool = param(False, "publish /clock from the log times (for nodes with use_sim_time)", read_only=True)
    wait_for_subscribers_s: float = param(0.0, "wait up to this long for every played topic to have a subscriber",
                                          "s", lower=0.0, upper=3600.0, read_only=True)

    def __post_init__(self) -> None:
        validate_fields(self)
        _drop_empty_names(self, "topics", "exclude", "remap")


PLANT_NODE = NodeSchema(
    "plant_node",
    "Simulated Mecanum base: publishes odom and joint_states as a base does (rate, delay, noise per the plant "
    "block) and sim/disturbance, sim/ground_truth (truth, for reports). Lockstep by default (deterministic); set "
    "lockstep: false for a wall-clock plant. The plant block defaults to the scenario's values; a parameter file "
    "overrides them.",
    (Section("", PlantNodeOptions), Section("plant.", PlantConfig)),
)

RECORDER_NODE = NodeSchema(
    "recorder_node",
    "MCAP recorder in rosbag2's layout. output must be a new file; an empty topics list records every topic.",
    (Section("", RecorderOptions),),
)

REPLAY_NODE = NodeSchema(
    "replay_node",
    "Plays an MCAP log (or a rosbag2 folder) back onto its topics with the original timing and QoS.",
    (Section("", ReplayOptions),),
)
