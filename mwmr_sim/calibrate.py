"""Calibrating a base from a log's arrays: the drives, then the kinematics, then the parameter files.

The order matters: the kinematic fit needs the angle each wheel turned in
each sample. Encoder positions give it exactly; without them, the commands
through the identified drives give it (speeds sampled only at the odometry
instants would miss the transients); without ``joint_states`` at all, the
commands themselves (drives assumed to follow at once, said so in the notes).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mwmr_control.model import MecanumParams
from mwmr_sim.identify import IdentificationError, KinematicFit, fit_kinematics, held_integral, rest_boundaries
from mwmr_sim.identify_drive import DriveFit, fit_drive, held_values, wheel_travel_from_drive
from mwmr_sim.identify_log import CalibrationData
from mwmr_sim.ros_yaml import dump_parameters

#: What the kinematics cannot tell and the README explains.
NOT_IDENTIFIED = ("m, J_z, J_w and D_theta are not identified: the wheels are speed-controlled, so they only shape "
                  "the MPC's internal model (how fast it believes the wheels respond to torque). They are tuning, "
                  "not identification: keep the defaults, or tune them with `mwmr tune --tune-mpc`.")


@dataclass
class Calibration:
    """Everything :func:`calibrate` found.

    Attributes
    ----------
    kinematics : KinematicFit
    drive : DriveFit or None
        None when the log has no ``joint_states`` or no ``wheel_commands``.
    nominal : MecanumParams
        The robot the run was driven with.
    travel_source : str
        Where the wheel travel of the kinematic fit came from.
    notes : list of str
        What could not be identified, and why.
    """

    kinematics: KinematicFit
    drive: DriveFit | None
    nominal: MecanumParams
    travel_source: str
    notes: list[str] = field(default_factory=list)

    @property
    def robot(self) -> MecanumParams:
        """The nominal robot with the identified geometry (L and l split in the nominal ratio)."""
        share = self.nominal.half_length_m / self.nominal.lever_m
        lever = self.kinematics.lever.value
        return self.nominal.with_changes(wheel_radius_m=self.kinematics.wheel_radius.value,
                                         half_length_m=share * lever, half_width_m=(1.0 - share) * lever)


def _increasing(times: np.ndarray | None, *arrays: np.ndarray | None) -> tuple:
    """Samples with strictly increasing stamps (a repeated stamp, e.g. a re-sent sample, keeps the first)."""
    if times is None:
        return (times, *arrays)
    keep = np.concatenate([[True], np.diff(times) > 0]) if len(times) else np.zeros(0, dtype=bool)
    while not np.all(np.diff(times[keep]) > 0):  # an out-of-order stamp: drop what goes back in time
        kept = np.flatnonzero(keep)
        keep[kept[1:][np.diff(times[kept]) <= 0]] = False
    return (times[keep], *(None if a is None else a[keep] for a in arrays))


def calibrate(data: CalibrationData) -> Calibration:
    """Identify the drives and the kinematics from a calibration log's arrays.

    Raises
    ------
    IdentificationError
        The log cannot support the kinematic fit (too short, no excitation, no wheel data in the odometry's span).
    """
    notes: list[str] = []
    odom_t, odom_pose = _increasing(data.odom_time_s, data.pose)
    command_t, commands = _increasing(data.command_time_s, data.commands)
    joint_t, positions, velocities = _increasing(data.joint_time_s, data.joint_positions, data.joint_velocities)
    data = replace(data, odom_time_s=odom_t, pose=odom_pose, command_time_s=command_t, commands=commands,
                   joint_time_s=joint_t, joint_positions=positions, joint_velocities=velocities)
    t = data.odom_time_s
    drive = None
    if data.joint_time_s is None:
        notes.append("no joint_states: the drives (time constant, dead time, acceleration limit) are not identified, "
                     "and the kinematic fit takes the commanded wheel travel from rest to rest (right for a lagging "
                     "drive, about 1 % off for one that saturates); record /joint_states for both")
    elif data.commands is None:
        notes.append("no wheel_commands: the drives are not identified (they need command and response)")
    else:
        try:
            drive = fit_drive(data.command_time_s, data.commands, data.joint_time_s,
                              measured_speeds=data.joint_velocities, measured_positions=data.joint_positions)
        except IdentificationError as exc:
            notes.append(f"drives not identified: {exc}")
    # Odometry samples inside the span of the wheel data.
    if data.joint_positions is not None:
        span = (data.joint_time_s[0], data.joint_time_s[-1])
    elif data.commands is not None:
        span = (data.command_time_s[0], t[-1])
    else:
        span = (data.joint_time_s[0], data.joint_time_s[-1])
    keep = (t >= span[0] - 1e-9) & (t <= span[1] + 1e-9)
    windows = None
    t, pose = t[keep], data.pose[keep]
    if len(t) < 2:
        raise IdentificationError("no odometry sample falls inside the span of the wheel data")
    if data.joint_positions is not None:
        angles = np.column_stack([np.interp(t, data.joint_time_s, data.joint_positions[:, j]) for j in range(4)])
        travel, source = np.diff(angles, axis=0), "joint_states positions (encoders)"
    elif drive is not None:
        start = np.array([np.interp(t[0], drive.time_s, drive.measured[:, j]) for j in range(4)])
        travel = wheel_travel_from_drive(drive.model, data.command_time_s, data.commands, t, start)
        source = "wheel_commands through the identified drives (joint_states has no positions)"
    elif data.joint_velocities is not None:
        speeds = np.column_stack([np.interp(t, data.joint_time_s, data.joint_velocities[:, j]) for j in range(4)])
        travel = 0.5 * (speeds[1:] + speeds[:-1]) * np.diff(t)[:, None]
        source = "joint_states velocities (trapezoid between samples)"
    else:
        travel = np.diff(held_integral(data.command_time_s, data.commands, t), axis=0)
        # Rest to rest, a lagging linear drive turns its wheel exactly as far as commanded.
        windows = rest_boundaries(t, held_values(data.command_time_s, data.commands, t))
        source = f"wheel_commands, fitted rest to rest ({len(windows) - 1} episodes; no joint_states)"
    kinematics = fit_kinematics(t, pose, travel, data.nominal.wheel_radius_m, data.nominal.lever_m, windows)
    notes.append("L and l are not separable from kinematics (only L + l enters J_r): the block splits L + l in the "
                 f"nominal ratio L / (L + l) = {data.nominal.half_length_m / data.nominal.lever_m:.3f}")
    if drive is not None and drive.acceleration_limit is None:
        notes.append(f"the drives never saturated: their acceleration limit is at least "
                     f"{drive.acceleration_shown_rad_s2:.1f} rad/s^2 (the largest the log shows)")
    notes.append(NOT_IDENTIFIED)
    return Calibration(kinematics, drive, data.nominal, source, notes)


def robot_parameter_file(cal: Calibration, log_name: str) -> str:
    """A ``/**: ros__parameters: robot: ...`` block for mpc_node.yaml and observer_node.yaml."""
    k = cal.kinematics
    robot = cal.robot
    header = "\n".join([
        f"Robot geometry identified by `mwmr identify {log_name}`: paste into config/mpc_node.yaml and",
        "config/observer_node.yaml (both nodes need the same robot).",
        f"r = {k.wheel_radius.text('m')}; L + l = {k.lever.text('m')}",
        f"L and l split in the nominal ratio L / (L + l) = {cal.nominal.half_length_m / cal.nominal.lever_m:.3f}: "
        "kinematics see only their sum.",
        "m, J_z, J_w, D_theta: not identified (the wheels are speed-controlled: they only shape the MPC's",
        "internal model; tuning, not identification). Left out here, so your values stay.",
    ])
    values = {"robot": {"wheel_radius_m": round(robot.wheel_radius_m, 6), "half_length_m": round(robot.half_length_m, 6),
                        "half_width_m": round(robot.half_width_m, 6)}}
    return dump_parameters(values, header)


def plant_suggestions(cal: Calibration) -> dict[str, Any]:
    """A scenario ``plant:`` block that makes ``mwmr sim`` behave like the calibrated base.

    Scales relative to the nominal robot; the drive options only when identified.
    """
    n = cal.nominal
    k = cal.kinematics
    lever_scale = k.lever.value / n.lever_m
    out: dict[str, Any] = {
        "wheel_radius_scale": round(k.wheel_radius.value / n.wheel_radius_m, 5),
        "half_length_scale": round(lever_scale, 5),  # L and l: one scale (only L + l is identified)
        "half_width_scale": round(lever_scale, 5),
        "odom_position_noise_std_m": round(float(np.mean(k.pose_noise_std[:2])), 6),
        "odom_yaw_noise_std_rad": round(float(k.pose_noise_std[2]), 6),
    }
    if cal.drive is not None:
        d = cal.drive
        out["wheel_lag_time_constant_s"] = round(d.time_constant.value, 5)
        if d.acceleration_limit is not None:
            out["drive_acceleration_limit_rad_s2"] = round(d.acceleration_limit.value, 3)
        if d.deadband_rad_s > 0.0:
            out["drive_deadband_rad_s"] = round(d.deadband_rad_s, 3)
        out["odom_delay_s"] = round(d.dead_time.value, 4)  # the sim's dead time between command and response
    return out


def summary(cal: Calibration) -> dict[str, Any]:
    """The identified values with their 95 % intervals, JSON-able (``identified.json``)."""

    def est(e: Any, unit: str) -> dict[str, Any] | None:
        if e is None:
            return None
        lo, hi = e.ci95
        return {"value": e.value, "std": e.std, "ci95": [lo, hi], "unit": unit}

    k = cal.kinematics
    out: dict[str, Any] = {
        "wheel_radius": est(k.wheel_radius, "m"),
        "lever_L_plus_l": est(k.lever, "m"),
        "yaw_ratio_r_over_lever": est(k.yaw_ratio, "1"),
        "wheel_radius_forward": est(k.radius_forward, "m"),
        "wheel_radius_lateral": est(k.radius_lateral, "m"),
        "kinematic_rms_residual": {"value": k.rms_residual.tolist(), "unit": "m, m, rad per sample"},
        "pose_noise_std": {"value": k.pose_noise_std.tolist(), "unit": "m, m, rad"},
        "excitation": {"translation_m": k.translation_m, "rotation_rad": k.rotation_rad},
        "samples": int(len(k.time_s)),
        "travel_source": cal.travel_source,
        "nominal": {"wheel_radius_m": cal.nominal.wheel_radius_m, "half_length_m": cal.nominal.half_length_m,
                    "half_width_m": cal.nominal.half_width_m},
        "notes": cal.notes,
    }
    if cal.drive is not None:
        d = cal.drive
        out["drive"] = {
            "time_constant": est(d.time_constant, "s"),
            "dead_time": est(d.dead_time, "s"),
            "acceleration_limit": est(d.acceleration_limit, "rad/s^2"),
            "acceleration_shown_rad_s2": d.acceleration_shown_rad_s2,
            "deadband_rad_s": d.deadband_rad_s,
            "deadband_range_rad_s": list(d.deadband_range_rad_s) if d.deadband_range_rad_s else None,
            "rms_residual_rad_s": d.rms_residual_rad_s,
            "signal": d.signal,
        }
    out["plant_suggestion"] = plant_suggestions(cal)
    return out
