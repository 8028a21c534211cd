"""The arrays ``mwmr identify`` needs, read from a log (MCAP file or rosbag2 folder).

Odometry gives the measured pose, ``wheel_commands`` what was asked of the
wheels, ``joint_states`` what they did (encoder positions and velocities by
joint name). Wheels are matched by joint name, never by position in the
message. Stamps are the messages' header stamps; a missing topic or joint
is a one-line :class:`~mwmr_sim.identify.IdentificationError`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from mwmr_control.model import DEFAULT_WHEEL_JOINTS, MecanumParams
from mwmr_control.validation import ConfigError, config_from_mapping
from mwmr_sim.identify import IdentificationError
from mwmr_sim.log_decode import decode_series, make_decoder, yaw
from mwmr_sim.mcap_io import LogContents, open_log


@dataclass(frozen=True)
class Topics:
    """Topic names of the calibration log (defaults: the package's)."""

    odom: str = "/odom"
    commands: str = "/wheel_commands"
    joint_states: str = "/joint_states"


@dataclass
class CalibrationData:
    """What a calibration log holds, as arrays; times in seconds from the first odometry stamp.

    Attributes
    ----------
    odom_time_s : numpy.ndarray, shape (N,)
    pose : numpy.ndarray, shape (N, 3)
        ``(x [m], y [m], phi [rad])`` of ``base_link`` in ``odom``.
    command_time_s : numpy.ndarray, shape (M,) or None
    commands : numpy.ndarray, shape (M, 4) or None
        Commanded wheel speeds [rad/s], core order FL, FR, RL, RR.
    joint_time_s : numpy.ndarray, shape (K,) or None
    joint_positions, joint_velocities : numpy.ndarray, shape (K, 4) or None
        Encoder angles [rad] and speeds [rad/s] (None when the messages leave them empty).
    nominal : MecanumParams
        The robot the run was driven with (the log's scenario) or the defaults.
    nominal_source : str
        Where ``nominal`` came from.
    topics : dict of str to int
        Message count per topic in the log.
    """

    odom_time_s: np.ndarray
    pose: np.ndarray
    command_time_s: np.ndarray | None
    commands: np.ndarray | None
    joint_time_s: np.ndarray | None
    joint_positions: np.ndarray | None
    joint_velocities: np.ndarray | None
    nominal: MecanumParams
    nominal_source: str
    topics: dict[str, int]


def _by_name(names: tuple[str, ...], field: str) -> Callable[[Any], list[float]]:
    """Extract ``field`` of a JointState for ``names`` (NaN where a joint or the field is missing)."""

    def extract(msg: Any) -> list[float]:
        values = list(getattr(msg, field))
        index = {n: i for i, n in enumerate(msg.name)}
        return [float(values[index[n]]) if n in index and index[n] < len(values) else float("nan") for n in names]

    return extract


def _joint_names(contents: LogContents, decode: Callable, topic: str) -> set[str]:
    for m in contents.messages:
        if m.topic == topic:
            return set(decode(m.type_name, m.data).name)
    return set()


def _nominal_robot(contents: LogContents, params_file: Path | None) -> tuple[MecanumParams, str]:
    """The robot parameters the run used: a parameter file, the log's scenario, or the defaults."""
    if params_file is not None:
        from mwmr_control.share import load_yaml_mapping
        from mwmr_sim.ros_yaml import parameters_for_node

        data = parameters_for_node(load_yaml_mapping(Path(params_file), "parameter"), "mpc_node")
        return config_from_mapping(MecanumParams, data.get("robot"), "robot"), str(params_file)
    meta = contents.metadata.get("mwmr_run", {})
    if "scenario_yaml" in meta:
        source = yaml.safe_load(meta["scenario_yaml"]) or {}
        return config_from_mapping(MecanumParams, source.get("robot"), "robot"), "the log's scenario"
    return MecanumParams(), "the package defaults (no robot in the log; give --params)"


def read_calibration_log(path: Path, wheel_joints: tuple[str, ...] = DEFAULT_WHEEL_JOINTS,
                         topics: Topics = Topics(), params_file: Path | None = None) -> CalibrationData:
    """Decode the topics of a calibration run.

    Raises
    ------
    IdentificationError
        No odometry, no wheel data at all, or wheel joints missing from the messages.
    mwmr_sim.mcap_io.LogError
        The path is not a readable log.
    """
    contents = open_log(Path(path))
    counts = {t: sum(1 for m in contents.messages if m.topic == t) for t in sorted(contents.channels)}
    have = ", ".join(f"{t} ({n})" for t, n in counts.items()) or "no messages"
    if counts.get(topics.odom, 0) == 0:
        raise IdentificationError(f"missing topic {topics.odom} (the measured pose); the log has: {have}")
    if counts.get(topics.commands, 0) == 0 and counts.get(topics.joint_states, 0) == 0:
        raise IdentificationError(f"missing topics {topics.commands} and {topics.joint_states} (wheel speeds); "
                                  f"the log has: {have}")
    decode = make_decoder(contents)
    odom = decode_series(contents, decode, topics.odom, lambda m: [m.pose.pose.position.x, m.pose.pose.position.y,
                                                                   yaw(m.pose.pose.orientation)], 3)
    t0 = int(odom.stamps[0])

    def seconds(stamps: np.ndarray) -> np.ndarray:
        return (stamps - t0) / 1e9

    command_time = commands = joint_time = positions = velocities = None
    for topic in (topics.commands, topics.joint_states):
        if counts.get(topic, 0) == 0:
            continue
        missing = [n for n in wheel_joints if n not in _joint_names(contents, decode, topic)]
        if missing:
            raise IdentificationError(f"{topic} has no joint {', '.join(missing)} (found: "
                                      f"{', '.join(sorted(_joint_names(contents, decode, topic)))}); "
                                      "give --wheel-joints in the order FL, FR, RL, RR")
    if counts.get(topics.commands, 0):
        series = decode_series(contents, decode, topics.commands, _by_name(wheel_joints, "velocity"), 4)
        command_time, commands = seconds(series.stamps), series.values
    if counts.get(topics.joint_states, 0):
        pos = decode_series(contents, decode, topics.joint_states, _by_name(wheel_joints, "position"), 4)
        vel = decode_series(contents, decode, topics.joint_states, _by_name(wheel_joints, "velocity"), 4)
        joint_time = seconds(pos.stamps)
        positions = pos.values if np.all(np.isfinite(pos.values)) else None
        velocities = vel.values if np.all(np.isfinite(vel.values)) else None
    try:
        nominal, source = _nominal_robot(contents, params_file)
    except ConfigError as exc:
        raise IdentificationError(f"robot parameters: {exc}") from None
    return CalibrationData(seconds(odom.stamps), odom.values, command_time, commands, joint_time, positions,
                           velocities, nominal, source, counts)
