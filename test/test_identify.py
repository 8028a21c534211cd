"""mwmr identify: the kinematic and drive estimators against known answers, and the command on logs.

The synthetic base here is independent of the estimators' own drive solver:
a 1 ms midpoint integration of the drive ODE and of the kinematics
(eq. 47), with a known wheel radius, L + l, lag, dead time, acceleration
limit, deadband and pose noise.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from mwmr_control.model import MecanumParams, body_to_wheel_jacobian, wheel_to_body_jacobian
from mwmr_sim.identify import IdentificationError, fit_kinematics, held_integral
from mwmr_sim.identify_drive import DriveDynamics, fit_drive, simulate_drive
from synthetic_logs import write_log

REPO_CONFIG = Path(__file__).resolve().parent.parent / "config"

TRUE_R = 0.05 * 0.97
TRUE_LEVER = 0.6 * 1.05
TRUE_TAU = 0.05
TRUE_DEAD = 0.03
TRUE_ACCEL = 12.0
T = 0.1
# (end [s], body twist): straight runs, turns in place, a diagonal and an arc, with stops (the calibration shape).
SEGMENTS = [(2, (0, 0, 0)), (7, (0.3, 0, 0)), (9, (0, 0, 0)), (14, (-0.15, 0, 0)), (16, (0, 0, 0)),
            (21, (0, 0.3, 0)), (23, (0, 0, 0)), (28, (0, -0.15, 0)), (30, (0, 0, 0)), (35, (0, 0, 0.6)),
            (37, (0, 0, 0)), (42, (0, 0, -0.3)), (44, (0, 0, 0)), (49, (0.2, 0.2, 0)), (54, (-0.2, 0.1, 0.3)),
            (60, (0, 0, 0))]


def synthetic_run(segments=SEGMENTS, duration=60.0, tau=TRUE_TAU, dead=TRUE_DEAD, accel=TRUE_ACCEL, band=0.0,
                  noise=0.002, yaw_noise=0.002, seed=1, h=1e-3):
    """Commands (nominal J_v of the twists, with jitter) through the true drives and kinematics."""
    rng = np.random.default_rng(seed)
    true = MecanumParams(wheel_radius_m=TRUE_R, half_length_m=TRUE_LEVER * 0.35 / 0.6,
                         half_width_m=TRUE_LEVER * 0.25 / 0.6)
    jr, jv = wheel_to_body_jacobian(true), body_to_wheel_jacobian(MecanumParams())
    n = int(round(duration / T))
    t = np.arange(n) * T
    cmd = np.array([jv @ np.array(next(tw for end, tw in segments if tk < end), float) for tk in t])
    cmd += rng.normal(0.0, 0.05, cmd.shape)
    w, pose, angle = np.zeros(4), np.zeros(3), np.zeros(4)
    poses, speeds, angles = [pose.copy()], [w.copy()], [angle.copy()]
    sub = int(round(T / h))
    for k in range(n - 1):
        for j in range(sub):
            idx = int(math.floor((k * T + (j + 0.5) * h - dead) / T))
            u = cmd[idx] if idx >= 0 else np.zeros(4)
            u = np.where(np.abs(u) < band, 0.0, u)
            half = w + 0.5 * h * np.clip((u - w) / tau, -accel, accel)
            new = w + h * np.clip((u - half) / tau, -accel, accel)
            mid = 0.5 * (w + new)
            tw = jr @ mid
            heading = pose[2] + 0.5 * h * tw[2]
            pose = pose + h * np.array([math.cos(heading) * tw[0] - math.sin(heading) * tw[1],
                                        math.sin(heading) * tw[0] + math.cos(heading) * tw[1], tw[2]])
            angle, w = angle + h * mid, new
        poses.append(pose.copy())
        speeds.append(w.copy())
        angles.append(angle.copy())
    measured = np.array(poses) + rng.normal(0.0, 1.0, (n, 3)) * np.array([noise, noise, yaw_noise])
    return t, cmd, measured, np.array(speeds), np.array(angles)


@pytest.fixture(scope="module")
def run():
    return synthetic_run()


# ------------------------------------------------------------------ kinematics
def test_kinematics_recover_radius_and_lever_within_their_intervals(run):
    t, cmd, pose, speeds, angles = run
    fit = fit_kinematics(t, pose, np.diff(angles, axis=0))
    assert fit.wheel_radius.value == pytest.approx(TRUE_R, rel=2e-3)
    assert fit.lever.value == pytest.approx(TRUE_LEVER, rel=5e-3)
    for estimate, truth in ((fit.wheel_radius, TRUE_R), (fit.lever, TRUE_LEVER)):
        lo, hi = estimate.ci95
        assert lo - 2 * estimate.std < truth < hi + 2 * estimate.std  # the interval is honest, not absurdly narrow
        assert estimate.std < 0.003 * truth
    assert fit.pose_noise_std[:2] == pytest.approx([0.002, 0.002], rel=0.15)  # the residuals show the pose noise


def test_kinematic_intervals_match_the_spread_over_noise_draws():
    """The standard error of r models differenced pose noise: it matches the Monte Carlo spread (within 40 %)."""
    t, cmd, pose, speeds, angles = synthetic_run(noise=0.0, yaw_noise=0.0)
    rng = np.random.default_rng(7)
    values, stds = [], []
    for _ in range(60):
        fit = fit_kinematics(t, pose + rng.normal(0.0, 0.005, pose.shape), np.diff(angles, axis=0))
        values.append(fit.wheel_radius.value)
        stds.append(fit.wheel_radius.std)
    assert np.mean(stds) == pytest.approx(np.std(values), rel=0.4)


def test_straight_x_motion_cannot_separate_the_lever():
    t, cmd, pose, speeds, angles = synthetic_run(segments=[(2, (0, 0, 0)), (20, (0.3, 0, 0)), (30, (0, 0, 0))],
                                                 duration=30.0)
    with pytest.raises(IdentificationError, match=r"no excitation .*L \+ l cannot be separated"):
        fit_kinematics(t, pose, np.diff(angles, axis=0))


def test_turning_in_place_only_cannot_give_the_radius():
    t, cmd, pose, speeds, angles = synthetic_run(segments=[(2, (0, 0, 0)), (20, (0, 0, 0.5)), (30, (0, 0, 0))],
                                                 duration=30.0)
    with pytest.raises(IdentificationError, match="r is not observable"):
        fit_kinematics(t, pose, np.diff(angles, axis=0))


def test_too_short_a_log_is_refused(run):
    t, cmd, pose, speeds, angles = run
    with pytest.raises(IdentificationError, match="too short: 4.9 s"):
        fit_kinematics(t[:50], pose[:50], np.diff(angles[:50], axis=0))


def test_held_integral_of_a_piecewise_constant_signal():
    out = held_integral(np.array([0.0, 1.0]), np.array([[2.0], [-1.0]]), np.array([0.0, 0.5, 1.0, 3.0]))
    assert out[:, 0] == pytest.approx([0.0, 1.0, 2.0, 0.0])


# ---------------------------------------------------------------------- drives
def test_exact_drive_solution_matches_a_fine_integration(run):
    t, cmd, pose, speeds, angles = run
    model = DriveDynamics(TRUE_TAU, TRUE_DEAD, TRUE_ACCEL)
    predicted, means = simulate_drive(model, t, cmd, t)
    assert np.max(np.abs(predicted - speeds)) < 2e-3  # the 1 ms midpoint reference
    assert np.max(np.abs(means - np.diff(angles, axis=0) / T)) < 2e-3


def test_drive_fit_recovers_lag_dead_time_and_acceleration_limit(run):
    t, cmd, pose, speeds, angles = run
    noisy = speeds + np.random.default_rng(3).normal(0.0, 0.02, speeds.shape)  # encoder-speed noise
    fit = fit_drive(t, cmd, t, measured_speeds=noisy)
    assert fit.signal == "velocity"
    assert fit.time_constant.value == pytest.approx(TRUE_TAU, rel=0.05)
    assert fit.dead_time.value == pytest.approx(TRUE_DEAD, abs=3e-3)
    assert fit.acceleration_limit is not None
    assert fit.acceleration_limit.value == pytest.approx(TRUE_ACCEL, rel=0.02)
    assert fit.rms_residual_rad_s == pytest.approx(0.02, rel=0.2)  # what is left is the added noise
    from_angles = fit_drive(t, cmd, t, measured_positions=angles)
    assert from_angles.signal == "position"
    assert from_angles.time_constant.value == pytest.approx(TRUE_TAU, rel=0.02)


def test_drive_without_saturation_reports_a_lower_bound_and_a_deadband():
    t, cmd, pose, speeds, angles = synthetic_run(accel=1e4, band=0.3, noise=0.0, yaw_noise=0.0)
    fit = fit_drive(t, cmd, t, measured_positions=angles)
    assert fit.acceleration_limit is None
    assert fit.acceleration_shown_rad_s2 > 20.0
    lo, hi = fit.deadband_range_rad_s
    assert lo <= 0.3 <= hi + 1e-9  # the jittered stops (|u| ~ 0.05 rad/s) lie inside the band
    assert fit.time_constant.value == pytest.approx(TRUE_TAU, rel=0.05)


def test_commands_that_never_step_are_no_excitation():
    t = np.arange(300) * T
    cmd = np.ones((300, 4))
    with pytest.raises(IdentificationError, match="no excitation: the wheel commands never change"):
        fit_drive(t, cmd, t, measured_speeds=np.ones((300, 4)))


# ------------------------------------------------------------ the command on logs
def test_identify_command_on_a_log_writes_the_robot_block(run, tmp_path, capsys):
    from mwmr_sim.tools.identify import main

    t, cmd, pose, speeds, angles = run
    log = write_log(tmp_path / "calib.mcap", t, pose, cmd, positions=angles, velocities=speeds)
    assert main([str(log), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert "wheel radius r" in printed and "not identified" in printed
    block = yaml.safe_load((tmp_path / "out" / "robot.yaml").read_text())
    robot = block["/**"]["ros__parameters"]["robot"]
    assert robot["wheel_radius_m"] == pytest.approx(TRUE_R, rel=2e-3)
    assert robot["half_length_m"] + robot["half_width_m"] == pytest.approx(TRUE_LEVER, rel=5e-3)
    assert robot["half_length_m"] / (robot["half_length_m"] + robot["half_width_m"]) == pytest.approx(0.35 / 0.6, abs=1e-5)
    result = json.loads((tmp_path / "out" / "identified.json").read_text())
    assert result["drive"]["time_constant"]["value"] == pytest.approx(TRUE_TAU, rel=0.05)
    assert result["plant_suggestion"]["wheel_radius_scale"] == pytest.approx(0.97, abs=2e-3)
    assert (tmp_path / "out" / "fit.png").stat().st_size > 10_000
    # The block is a valid mpc_node parameter file for the robot section.
    from mwmr_control.validation import config_from_mapping

    config_from_mapping(MecanumParams, robot, "robot")


def test_identify_without_joint_states_uses_the_commands_and_says_so(run, tmp_path, capsys):
    from mwmr_sim.tools.identify import main

    t, cmd, pose, speeds, angles = run
    log = write_log(tmp_path / "cmd_only.mcap", t, pose, cmd)
    assert main([str(log), "--out", str(tmp_path / "out"), "--no-plots"]) == 0
    printed = capsys.readouterr().out
    assert "no joint_states" in printed
    result = json.loads((tmp_path / "out" / "identified.json").read_text())
    assert "drive" not in result
    # Commands lead the lagging wheels, yet over whole start-stop segments the travel is nearly unbiased.
    assert result["wheel_radius"]["value"] == pytest.approx(TRUE_R, rel=0.01)


@pytest.mark.parametrize("case, message", [
    ("no_odom", "missing topic /odom"),
    ("no_wheels", "missing topics /wheel_commands and /joint_states"),
    ("wrong_joints", "/wheel_commands has no joint front_left_wheel_joint"),
    ("straight", "no excitation"),
    ("short", "too short"),
])
def test_bad_logs_get_one_line_naming_what_is_missing(run, tmp_path, capsys, case, message):
    from mwmr_sim.tools.identify import main

    t, cmd, pose, speeds, angles = run
    if case == "no_odom":
        log = write_log(tmp_path / "l.mcap", t[:0], pose[:0], cmd)
    elif case == "no_wheels":
        log = write_log(tmp_path / "l.mcap", t, pose)
    elif case == "wrong_joints":
        log = write_log(tmp_path / "l.mcap", t, pose, cmd, joints=("a", "b", "c", "d"))
    elif case == "straight":
        t2, cmd2, pose2, _, angles2 = synthetic_run(segments=[(2, (0, 0, 0)), (15, (0.3, 0, 0)), (20, (0, 0, 0))],
                                                    duration=20.0)
        log = write_log(tmp_path / "l.mcap", t2, pose2, cmd2, positions=angles2)
    else:
        log = write_log(tmp_path / "l.mcap", t[:40], pose[:40], cmd[:40], positions=angles[:40])
    assert main([str(log), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


# ------------------------------------------------- a simulated calibration run
def test_calibration_run_on_a_mismatched_plant_recovers_it():
    """The calibration scenario, closed loop (plain MPC), on a plant unlike the nominal robot, pose noise on.

    True: r x 0.97, L and l x 1.05, drives with a 50 ms lag and 10 rad/s^2, 1 cm / 10 mrad of pose noise.
    The batch runner's log holds what a robot's log would: the measured pose, the commands, the wheel speeds.
    """
    from mwmr_sim.batch import run_closed_loop
    from mwmr_sim.calibrate import calibrate
    from mwmr_sim.identify_log import CalibrationData
    from mwmr_sim.scenario import load_scenario

    plant = {"wheel_radius_scale": 0.97, "half_length_scale": 1.05, "half_width_scale": 1.05,
             "wheel_lag_time_constant_s": 0.05, "drive_acceleration_limit_rad_s2": 10.0,
             "odom_position_noise_std_m": 0.01, "odom_yaw_noise_std_rad": 0.01, "seed": 2}
    scenario = load_scenario("calibration", 1, {"plant": plant})
    log = run_closed_loop(scenario, "mpc")
    data = CalibrationData(log.measurement_time_s, log.measured_pose, log.time_s, log.wheel_command, log.time_s,
                           None, log.wheel_speeds, scenario.robot, "the scenario", {})
    cal = calibrate(data)
    assert cal.kinematics.wheel_radius.value == pytest.approx(0.05 * 0.97, rel=0.01)
    assert cal.kinematics.lever.value == pytest.approx(0.6 * 1.05, rel=0.01)
    assert cal.drive.time_constant.value == pytest.approx(0.05, rel=0.10)
    assert cal.drive.acceleration_limit.value == pytest.approx(10.0, rel=0.05)
    for estimate, truth in ((cal.kinematics.wheel_radius, 0.0485), (cal.kinematics.lever, 0.63)):
        lo, hi = estimate.ci95
        assert lo < truth < hi


def test_mwmr_sim_calibration_run_recorded_and_identified(tmp_path):
    """End to end over ROS: the four nodes on a mismatched plant, recorded to MCAP, then `mwmr identify`.

    The plant publishes joint_states (4096-tick encoders); r x 0.97, L and l x 1.05, 50 ms drive lag,
    10 rad/s^2, 1 cm / 10 mrad pose noise. Recovered: r and L + l within 1 %, tau within 10 %.
    """
    import os
    import subprocess
    import sys

    source = yaml.safe_load(open(REPO_CONFIG / "scenarios" / "calibration.yaml"))
    source["plant"] = {"wheel_radius_scale": 0.97, "half_length_scale": 1.05, "half_width_scale": 1.05,
                       "wheel_lag_time_constant_s": 0.05, "drive_acceleration_limit_rad_s2": 10.0,
                       "odom_position_noise_std_m": 0.01, "odom_yaw_noise_std_rad": 0.01,
                       "encoder_ticks_per_rev": 4096, "seed": 2}
    scenario = tmp_path / "calibration_mismatched.yaml"
    scenario.write_text(yaml.safe_dump(source))
    # `mwmr sim` records /joint_states once it is in its RECORDED list; until then this run adds it.
    code = ("import sys, mwmr_sim.tools.sim as s\n"
            "'/joint_states' in s.RECORDED or s.RECORDED.append('/joint_states')\n"
            f"sys.exit(s.main(['--scenario', {str(scenario)!r}, '--controller', 'mpc', '--out', "
            f"{str(tmp_path / 'sim')!r}, '--domain-id', '{70 + os.getpid() % 10}', '--quiet', '--no-plots']))")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    from mwmr_sim.tools.identify import main

    assert main([str(tmp_path / "sim" / "run.mcap"), "--out", str(tmp_path / "id"), "--no-plots"]) == 0
    result = json.loads((tmp_path / "id" / "identified.json").read_text())
    assert result["travel_source"].startswith("joint_states positions")
    assert result["wheel_radius"]["value"] == pytest.approx(0.05 * 0.97, rel=0.01)
    assert result["lever_L_plus_l"]["value"] == pytest.approx(0.6 * 1.05, rel=0.01)
    assert result["drive"]["time_constant"]["value"] == pytest.approx(0.05, rel=0.10)
