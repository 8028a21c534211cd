"""Launch the four mwmr nodes with the installed YAML files (for a full ROS 2 install).

    ros2 launch mwmr_control mwmr_sim.launch.py                 # lockstep simulation
    ros2 launch mwmr_control mwmr_sim.launch.py scenario:=s_shape

It starts the same executables with the same parameter files as
``mwmr sim`` (which also records and reports, and is what runs where the
``launch`` package is not installed). Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
and a private ROS_DOMAIN_ID first so the simulation cannot reach a real robot.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = "mwmr_control"
EXECUTABLES = ("plant_node", "reference_node", "observer_node", "mpc_node")
CONFIG_FILES = {name: f"{name}.yaml" for name in EXECUTABLES}


def generate_launch_description():
    config = os.path.join(get_package_share_directory(PACKAGE), "config")
    scenario = LaunchConfiguration("scenario")
    # No use_sim_time: in lockstep these nodes act on their samples' stamps (as mwmr sim starts them).
    lockstep = {"lockstep": True}
    overrides = {
        "plant_node": {"scenario": scenario, "lockstep": True},
        "reference_node": {**lockstep, "scenario": scenario},
        "observer_node": lockstep,
        "mpc_node": lockstep,
    }
    nodes = [
        Node(package=PACKAGE, executable=name, name=name, output="screen",
             parameters=[os.path.join(config, CONFIG_FILES[name]), overrides[name]])
        for name in EXECUTABLES
    ]
    return LaunchDescription([DeclareLaunchArgument("scenario", default_value="rectangle"), *nodes])
