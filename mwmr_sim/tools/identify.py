"""``mwmr identify LOG``: calibrate a base from a recorded run.

Reads ``/odom``, ``/wheel_commands`` and ``/joint_states`` from an MCAP file
or a rosbag2 folder, identifies the effective wheel radius and L + l (least
squares on the kinematics, eqs. 2/4/47) and the wheel drives' time constant,
dead time, acceleration limit and deadband (commanded vs measured wheel
speeds), prints them with 95 % intervals, and writes into ``--out``:
``robot.yaml`` (a ``robot:`` block for mpc_node.yaml and observer_node.yaml),
``plant.yaml`` (a scenario ``plant:`` block that makes ``mwmr sim`` behave
like this base), ``identified.json`` and ``fit.png`` (measured vs predicted).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

from mwmr_control.model import DEFAULT_WHEEL_JOINTS
from mwmr_control.validation import ConfigError
from mwmr_sim.calibrate import Calibration, calibrate, plant_suggestions, robot_parameter_file, summary
from mwmr_sim.identify import IdentificationError
from mwmr_sim.identify_log import Topics, read_calibration_log
from mwmr_sim.mcap_io import LogError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mwmr identify",
        description=(
            "Calibrate a Mecanum base from a recorded run (drive config/scenarios/calibration.yaml and record "
            "/odom, /wheel_commands, /joint_states). Identifies the effective wheel radius r and L + l from the "
            "pose increments and the wheel travel, and the wheel drives' time constant, dead time, acceleration "
            "limit and deadband from commanded vs measured wheel speeds, with 95 % intervals. m, J_z, J_w and "
            "D_theta are not identified: the wheels are speed-controlled, so they only shape the MPC's internal "
            "model (tuning)."),
        epilog="example:  mwmr identify runs/calib/run.mcap --out runs/calib/identify",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("log", type=Path, help="MCAP file or rosbag2 bag folder")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: <log>_identify)")
    parser.add_argument("--params", type=Path, default=None, metavar="MPC_NODE.yaml",
                        help="the robot the run was driven with, as an mpc_node parameter file (default: the "
                             "log's scenario, else the package defaults)")
    parser.add_argument("--wheel-joints", default=",".join(DEFAULT_WHEEL_JOINTS),
                        help="joint names in the order front-left, front-right, rear-left, rear-right")
    parser.add_argument("--odom-topic", default=Topics.odom, help="odometry topic (nav_msgs/Odometry)")
    parser.add_argument("--commands-topic", default=Topics.commands, help="wheel command topic (sensor_msgs/JointState)")
    parser.add_argument("--joint-states-topic", default=Topics.joint_states,
                        help="measured wheel topic (sensor_msgs/JointState: position [rad], velocity [rad/s])")
    parser.add_argument("--no-plots", action="store_true", help="skip the figure")
    return parser


def report_text(cal: Calibration, robot_yaml: str) -> str:
    """What the command prints: the estimates, the suggestions and the notes."""
    k, n = cal.kinematics, cal.nominal
    lines = [f"kinematics ({len(k.time_s)} samples, wheel travel from {cal.travel_source};",
             f"  excitation: {k.translation_m:.1f} m driven, {k.rotation_rad:.1f} rad turned)",
             f"  wheel radius r      {k.wheel_radius.text('m')}   (nominal {n.wheel_radius_m} m, "
             f"x {k.wheel_radius.value / n.wheel_radius_m:.4f})",
             f"  L + l               {k.lever.text('m')}   (nominal {n.lever_m:.4g} m, "
             f"x {k.lever.value / n.lever_m:.4f})"]
    if k.radius_forward is not None and k.radius_lateral is not None:
        lines.append(f"  r from x runs only  {k.radius_forward.text('m')};  from y runs only "
                     f"{k.radius_lateral.text('m')}")
    lines.append(f"  residual RMS per sample {k.rms_residual[0] * 1e3:.2f} mm, {k.rms_residual[1] * 1e3:.2f} mm, "
                 f"{k.rms_residual[2] * 1e3:.2f} mrad; pose noise {k.pose_noise_std[0] * 1e3:.2f} mm, "
                 f"{k.pose_noise_std[2] * 1e3:.2f} mrad")
    d = cal.drive
    if d is not None:
        lines += [f"wheel drives (joint_states {d.signal}, RMS residual {d.rms_residual_rad_s:.3g} rad/s)",
                  f"  time constant tau   {d.time_constant.text('s')}",
                  f"  dead time d         {d.dead_time.text('s')}   (from the command stamp: includes transport "
                  "and processing delay)"]
        if d.acceleration_limit is not None:
            lines.append(f"  acceleration limit  {d.acceleration_limit.text('rad/s^2')}   (set limits."
                         "max_wheel_acceleration_rad_s2 of mpc_node at or below it)")
        else:
            lines.append(f"  acceleration limit  not reached: at least {d.acceleration_shown_rad_s2:.1f} rad/s^2")
        if d.deadband_range_rad_s is not None:
            lo, hi = d.deadband_range_rad_s
            lines.append(f"  deadband            {d.deadband_rad_s:.2f} rad/s (the log allows {lo:.2f} .. {hi:.2f})")
        else:
            lines.append("  deadband            none shown")
    lines += ["", "robot block (robot.yaml):", robot_yaml.rstrip(),
              "", "to simulate this base (a scenario's plant: block, plant.yaml):",
              yaml.safe_dump({"plant": plant_suggestions(cal)}, sort_keys=False).rstrip(), "", "notes:"]
    lines += [f"  - {note}" for note in cal.notes]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = args.out or args.log.with_name(args.log.name.rstrip("/").removesuffix(".mcap") + "_identify")
    joints = tuple(j.strip() for j in args.wheel_joints.split(",") if j.strip())
    if len(joints) != 4:
        print(f"mwmr identify: --wheel-joints = {args.wheel_joints!r} is invalid: allowed 4 comma-separated names",
              file=sys.stderr)
        return 2
    try:
        data = read_calibration_log(args.log, joints, Topics(args.odom_topic, args.commands_topic,
                                                             args.joint_states_topic), args.params)
        cal = calibrate(data)
    except (IdentificationError, LogError, ConfigError) as exc:
        print(f"mwmr identify: {args.log}: {exc}", file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    robot_yaml = robot_parameter_file(cal, args.log.name)
    (out / "robot.yaml").write_text(robot_yaml)
    (out / "plant.yaml").write_text(yaml.safe_dump({"plant": plant_suggestions(cal)}, sort_keys=False))
    result = summary(cal)
    result["log"] = str(args.log)
    result["nominal_source"] = data.nominal_source
    if not args.no_plots:
        from mwmr_sim.identify_plots import plot_calibration

        result["figure"] = str(plot_calibration(cal, out / "fit.png", f"mwmr identify {args.log.name}"))
    (out / "identified.json").write_text(json.dumps(result, indent=2))
    print(f"log: {args.log} (nominal robot: {data.nominal_source})")
    print(report_text(cal, robot_yaml))
    print(f"\nwritten: {out / 'robot.yaml'}, {out / 'plant.yaml'}, {out / 'identified.json'}"
          + (f", {result['figure']}" if "figure" in result else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
