"""Drive a real Mecanum base: only the observer and the MPC, wired to the base's own topics.

    ros2 launch mwmr_control mwmr_real_base.launch.py \\
        namespace:=robot1 odom:=/robot1/odometry/filtered joint_states:=/robot1/joint_states \\
        wheel_commands:=/robot1/wheel_cmd mpc_params:=/path/my_mpc.yaml observer_params:=/path/my_observer.yaml

    # the MPC under SCHED_FIFO 50 (the observer at 40), as a control loop usually runs:
    ros2 launch mwmr_control mwmr_real_base.launch.py rt_priority:=50

    # the normal scheduler, the observer yielding the CPU to the MPC (as mwmr sim --realtime runs it):
    ros2 launch mwmr_control mwmr_real_base.launch.py observer_nice:=19

    # a base that takes a body twist (mecanum_drive_controller ~/reference, Ridgeback-style cmd_vel):
    ros2 launch mwmr_control mwmr_real_base.launch.py twist_output:=twist_stamped \\
        cmd_vel:=/mecanum_drive_controller/reference

The reference comes from ``reference_node`` or your planner on
``<namespace>/reference/trajectory``. Parameter files are keyed ``/**`` so
they apply under any namespace; generate complete ones with
``mwmr params mpc_node --yaml`` and set ``robot.*`` to your base
(``mwmr identify`` calibrates the geometry from a log).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from mwmr_control.scheduling import MAX_FIFO_PRIORITY, MAX_NICENESS, OFF_PATH_NICENESS, checked_niceness, fifo_priority

PACKAGE = "mwmr_control"
EXECUTABLES = ("observer_node", "mpc_node")

#: Launch arguments: (name, default, description). Topic defaults are the package's own names.
ARGUMENTS = (
    ("namespace", "", "namespace of both nodes (and of their relative topics)"),
    ("mpc_params", "", "mpc_node parameter file (default: the installed config/mpc_node.yaml)"),
    ("observer_params", "", "observer_node parameter file (default: the installed config/observer_node.yaml)"),
    ("odom", "odom", "the base's odometry (nav_msgs/Odometry): localisation or fused odometry"),
    ("joint_states", "joint_states", "the base driver's measured wheels (sensor_msgs/JointState)"),
    ("wheel_commands", "wheel_commands", "where the MPC's wheel speeds go (sensor_msgs/JointState)"),
    ("controller_commands", "controller_commands", "ros2_control JointGroupVelocityController commands"),
    ("cmd_vel", "cmd_vel", "body-twist output (with twist_output twist_stamped or twist)"),
    ("twist_output", "none", "none, twist_stamped or twist"),
    ("wheel_input", "joint_states", "the observer's wheel input: joint_states (measured) or commands"),
    ("use_sim_time", "false", "use /clock"),
    ("rt_priority", "0", "SCHED_FIFO priority of mpc_node (1-98; the observer 10 lower, as mwmr sim --rt-priority); "
                         "0: the normal scheduler. Needs root, CAP_SYS_NICE or an rtprio limit"),
    ("observer_nice", "0", "nice value of observer_node under the normal scheduler (mwmr sim --realtime uses "
                           f"{OFF_PATH_NICENESS['observer_node']}: it is off the odometry -> command path); "
                           "ignored with rt_priority"),
)


def _prefix(priority: int, nice: int = 0) -> dict:
    """``Node`` keyword for a process under SCHED_FIFO at ``priority``, else at nice ``nice`` (none for 0, 0)."""
    if priority > 0:
        return {"prefix": f"chrt -f {priority}"}
    return {"prefix": f"nice -n {nice}"} if nice > 0 else {}


def _int_argument(value: dict, name: str, allowed: str) -> int:
    """The integer launch argument ``name``; a ValueError naming it, its value and ``allowed`` otherwise."""
    try:
        return int(value[name])
    except ValueError:
        raise ValueError(f"{name}:={value[name]} is invalid: allowed {allowed}") from None


def _nodes(context, *args, **kwargs):
    """The two nodes, built once the launch arguments are known (an empty file argument means the default)."""
    share = get_package_share_directory(PACKAGE)
    value = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    common = {"use_sim_time": value["use_sim_time"].lower() == "true"}
    allowed = f"0 (off) or 1 to {MAX_FIFO_PRIORITY}"
    priority = _int_argument(value, "rt_priority", allowed)
    if not 0 <= priority <= MAX_FIFO_PRIORITY:
        raise ValueError(f"rt_priority:={priority} is invalid: allowed {allowed}")
    observer_nice = checked_niceness(_int_argument(value, "observer_nice", f"0 to {MAX_NICENESS}"), "observer_nice:=")

    def params(node: str, given: str, extra: dict) -> list:
        return [given or os.path.join(share, "config", f"{node}.yaml"), {**common, **extra}]

    observer = Node(
        package=PACKAGE, executable="observer_node", name="observer_node", namespace=value["namespace"],
        output="screen", parameters=params("observer_node", value["observer_params"],
                                           {"wheel_input": value["wheel_input"]}),
        remappings=[("odom", value["odom"]), ("joint_states", value["joint_states"]),
                    ("wheel_commands", value["wheel_commands"])],
        **_prefix(fifo_priority("observer_node", priority, "rt_priority:=") if priority else 0, observer_nice),
    )
    mpc = Node(
        package=PACKAGE, executable="mpc_node", name="mpc_node", namespace=value["namespace"], output="screen",
        parameters=params("mpc_node", value["mpc_params"], {"twist_output": value["twist_output"]}),
        remappings=[("odom", value["odom"]), ("wheel_commands", value["wheel_commands"]),
                    ("controller_commands", value["controller_commands"]), ("cmd_vel", value["cmd_vel"])],
        **_prefix(fifo_priority("mpc_node", priority, "rt_priority:=") if priority else 0),
    )
    return [observer, mpc]


def generate_launch_description():
    declared = [DeclareLaunchArgument(name, default_value=default, description=text)
                for name, default, text in ARGUMENTS]
    return LaunchDescription([*declared, OpaqueFunction(function=_nodes)])
