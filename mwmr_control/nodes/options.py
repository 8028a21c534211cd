"""Options of the mwmr_control nodes, and each node's whole parameter schema.

No rclpy here: ``mwmr params`` and the generated ``config/<node>.yaml`` read
these schemas without starting ROS. The algorithm configs (robot, MPC,
limits, observers) live with their algorithms in the core; this module adds
the node options (timeouts, modes, joint names) and puts them together.
"""

from __future__ import annotations

from dataclasses import dataclass

from mwmr_control.compensation import WheelLimits
from mwmr_control.input_gate import GateConfig
from mwmr_control.model import DEFAULT_WHEEL_JOINTS, MecanumParams
from mwmr_control.mpc_config import MpcConfig
from mwmr_control.observers import OBSERVERS
from mwmr_control.schema import NodeSchema, Section, param, validate_fields
from mwmr_control.stepping import StepperConfig
from mwmr_control.validation import ConfigError

WHEEL_NAMES_TEXT = "wheel joint names in the core's order front-left, front-right, rear-left, rear-right"


def require_distinct_joints(name: str, joints: tuple[str, ...]) -> None:
    """Four distinct, non-empty joint names."""
    if len(set(joints)) != len(joints) or not all(joints):
        raise ConfigError(f"{name} = {list(joints)!r} is invalid: allowed 4 distinct, non-empty names")


FRAME_TEXT = ("frame of the poses (odometry header, reference); inputs in another frame are refused",
              "body frame (odometry child frame, estimates, twist output); inputs in another frame are refused")


@dataclass(frozen=True)
class MpcNodeOptions:
    """Top-level options of ``mpc_node`` (the input gate's timeouts and margins are their own section)."""

    lockstep: bool = param(False, "lockstep simulation: answer each odometry once the reference and estimate "
                           "stamped like it have arrived (mwmr sim sets it)", read_only=True)
    use_estimate: bool = param(True, "feed the disturbance estimate forward (false: plain MPC)")
    autostart: bool = param(True, "configure and activate at start-up (false: wait for a lifecycle manager: "
                            "configure, then activate)", read_only=True)
    inactive_output: str = param("zeros", "what the command outputs carry while not active: zeros (every T/2) or "
                                 "nothing", choices=("zeros", "nothing"))
    publish_wheel_commands: bool = param(True, "publish sensor_msgs/JointState wheel speeds on wheel_commands",
                                         read_only=True)
    publish_controller_commands: bool = param(
        False, "also publish std_msgs/Float64MultiArray on controller_commands for a ros2_control "
        "JointGroupVelocityController, in controller_joint_names order", read_only=True)
    twist_output: str = param("none", "also publish the final command as a body twist J_r w on cmd_vel "
                              "(mecanum_drive_controller, Ridgeback-style bases): none, twist_stamped or twist",
                              choices=("none", "twist_stamped", "twist"), read_only=True)
    wheel_joint_names: tuple[str, ...] = param(DEFAULT_WHEEL_JOINTS, WHEEL_NAMES_TEXT, length=4, read_only=True)
    controller_joint_names: tuple[str, ...] = param(
        DEFAULT_WHEEL_JOINTS, "joint order of the controller_commands array (a permutation of wheel_joint_names)",
        length=4, read_only=True)
    odom_frame: str = param("odom", FRAME_TEXT[0], read_only=True)
    base_frame: str = param("base_link", FRAME_TEXT[1], read_only=True)
    hardware_id: str = param("mwmr", "hardware_id of the /diagnostics statuses (name your base)", read_only=True)
    diagnostics_period_s: float = param(1.0, "period of the /diagnostics summary", "s", lower=0.1, upper=60.0,
                                        read_only=True)
    publish_step_status: bool = param(True, "publish mpc/torque (the QP's u) and mpc/status (reason, solver "
                                      "status and times) at every control step, for logs and reports",
                                      read_only=True)

    def __post_init__(self) -> None:
        validate_fields(self)
        require_distinct_joints("wheel_joint_names", self.wheel_joint_names)
        if sorted(self.controller_joint_names) != sorted(self.wheel_joint_names):
            raise ConfigError(f"controller_joint_names = {list(self.controller_joint_names)!r} is invalid: allowed a "
                              f"permutation of wheel_joint_names {list(self.wheel_joint_names)!r}")


@dataclass(frozen=True)
class ObserverNodeOptions:
    """Top-level options of ``observer_node`` (timeouts and margins: the input gate's section)."""

    observer: str = param("avpsmo", "which observer runs: avpsmo (the paper's), dpsmo, smdo, atsmdo, neso or none; "
                          "its gains are the block of the same name", choices=tuple(OBSERVERS), read_only=True)
    lockstep: bool = param(False, "lockstep simulation: process odometry t_k once the wheel command of t_(k-1) has "
                           "arrived (mwmr sim sets it)", read_only=True)
    wheel_input: str = param("commands", "where the applied wheel speeds v come from: commands (the MPC's "
                             "wheel_commands) or joint_states (a base driver's measured wheels, topic joint_states)",
                             choices=("commands", "joint_states"), read_only=True)
    wheel_joint_names: tuple[str, ...] = param(DEFAULT_WHEEL_JOINTS, WHEEL_NAMES_TEXT + ", picked by name from the "
                                               "JointState", length=4, read_only=True)
    odom_frame: str = param("odom", FRAME_TEXT[0], read_only=True)
    base_frame: str = param("base_link", FRAME_TEXT[1], read_only=True)
    hardware_id: str = param("mwmr", "hardware_id of the /diagnostics statuses (name your base)", read_only=True)
    diagnostics_period_s: float = param(1.0, "period of the /diagnostics summary", "s", lower=0.1, upper=60.0,
                                        read_only=True)

    def __post_init__(self) -> None:
        validate_fields(self)
        require_distinct_joints("wheel_joint_names", self.wheel_joint_names)


@dataclass(frozen=True)
class ReferenceNodeOptions:
    """Options of ``reference_node``."""

    scenario: str = param("rectangle", "scenario name (config/scenarios) or YAML path whose reference is published",
                          read_only=True)
    csv_path: str = param("", "timed poses t,x,y,phi [s, m, m, rad] to follow instead of the scenario's reference",
                          read_only=True)
    sample_time_s: float = param(0.1, "spacing T of the horizon points (must equal the scenario's)", "s",
                                 lower=1e-3, upper=10.0, read_only=True)
    horizon_steps: int = param(10, "points published after now (at least the MPC's Np)", "samples", lower=1,
                               upper=1000, read_only=True)
    lockstep: bool = param(False, "publish for every new odometry stamp (simulation) instead of on a timer",
                           read_only=True)
    start_delay_s: float = param(0.0, "real-time mode: the reference starts this long after it may start (see "
                                      "start_subscribers)", "s", lower=0.0, upper=1e6, read_only=True)
    start_subscribers: int = param(1, "real-time mode: the reference holds its first point until reference/trajectory "
                                      "has this many subscribers (the controller; mwmr sim counts its recorder too), "
                                      "so it never runs away from a controller that is still starting; 0: start at "
                                      "once", "subscribers", lower=0, upper=1000, read_only=True)
    frame_id: str = param("odom", "frame of the reference poses", read_only=True)

    def __post_init__(self) -> None:
        validate_fields(self)


MPC_NODE = NodeSchema(
    "mpc_node",
    "AVPSMO-MPC wheel-speed controller. Horizons, sample time and robot geometry are read-only; weights, "
    "bounds, limits and timeouts can change live (validated, refused with the reason).",
    (Section("", MpcNodeOptions), Section("", GateConfig), Section("robot.", MecanumParams),
     Section("mpc.", MpcConfig), Section("limits.", WheelLimits)),
)

OBSERVER_NODE = NodeSchema(
    "observer_node",
    "Lumped-disturbance observer. `observer` picks the law; each law's gains are the block of its name "
    "(defaults: the paper's §6.2 values).",
    (Section("", ObserverNodeOptions), Section("", GateConfig), Section("", StepperConfig),
     Section("robot.", MecanumParams), Section("limits.", WheelLimits),
     *(Section(f"{name}.", config) for name, (_, config) in OBSERVERS.items() if name != "none")),
)

REFERENCE_NODE = NodeSchema(
    "reference_node",
    "Reference trajectory publisher (reference/trajectory, reference/odom). Real-time mode by default "
    "(a timer at sample_time_s); mwmr sim switches lockstep on.",
    (Section("", ReferenceNodeOptions),),
)
