"""Writing small MCAP logs in rosbag2's layout without ROS (for the identify and tune tests)."""

from __future__ import annotations

import math
from pathlib import Path

from mwmr_control.model import DEFAULT_WHEEL_JOINTS


def _encoders():
    from mcap_ros2._dynamic import serialize_dynamic

    from mwmr_sim.mcap_io import message_definition

    out = {}
    for name in ("nav_msgs/msg/Odometry", "sensor_msgs/msg/JointState"):
        out[name] = serialize_dynamic(name, message_definition(name))[name]
    return out


def _stamp(t_s: float) -> dict:
    ns = int(round(t_s * 1e9))
    return {"sec": ns // 10**9, "nanosec": ns % 10**9}


def write_log(path: Path, t, pose, cmd=None, positions=None, velocities=None, joints=DEFAULT_WHEEL_JOINTS) -> Path:
    """An MCAP in rosbag2's layout with /odom, /wheel_commands, /joint_states (no ROS needed)."""
    from mwmr_sim.mcap_io import Ros2McapWriter

    enc = _encoders()
    zeros36 = [0.0] * 36
    with Ros2McapWriter(path) as writer:
        odom = writer.add_channel("/odom", "nav_msgs/msg/Odometry")
        command = writer.add_channel("/wheel_commands", "sensor_msgs/msg/JointState") if cmd is not None else None
        joint = writer.add_channel("/joint_states", "sensor_msgs/msg/JointState") \
            if positions is not None or velocities is not None else None
        for k, tk in enumerate(t):
            ns = int(round(tk * 1e9))
            header = {"stamp": _stamp(tk), "frame_id": "odom"}
            x, y, phi = pose[k]
            msg = {"header": header, "child_frame_id": "base_link",
                   "pose": {"pose": {"position": {"x": x, "y": y, "z": 0.0},
                                     "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(phi / 2), "w": math.cos(phi / 2)}},
                            "covariance": zeros36},
                   "twist": {"twist": {"linear": {"x": 0.0, "y": 0.0, "z": 0.0},
                                       "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}, "covariance": zeros36}}
            writer.write(odom, enc["nav_msgs/msg/Odometry"](msg), ns)
            if joint is not None:
                js = {"header": {"stamp": _stamp(tk), "frame_id": ""}, "name": list(joints),
                      "position": [] if positions is None else positions[k].tolist(),
                      "velocity": [] if velocities is None else velocities[k].tolist(), "effort": []}
                writer.write(joint, enc["sensor_msgs/msg/JointState"](js), ns)
            if command is not None:
                js = {"header": {"stamp": _stamp(tk), "frame_id": ""}, "name": list(joints),
                      "position": [], "velocity": cmd[k].tolist(), "effort": []}
                writer.write(command, enc["sensor_msgs/msg/JointState"](js), ns + 1000)
    return path
