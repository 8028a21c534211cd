"""Plant realism options, each against a known answer (no ROS)."""

import math

import numpy as np
import pytest

from mwmr_control.encoders import EncoderHistory, mean_wheel_speeds, quantise_angles, tick_angle_rad
from mwmr_control.model import MecanumParams, body_to_wheel_jacobian, wheel_to_body_jacobian
from mwmr_control.validation import ConfigError
from mwmr_sim.batch import run_closed_loop
from mwmr_sim.disturbance import SlipPulses
from mwmr_sim.drives import DriveModel, HeldResponse
from mwmr_sim.plant import MecanumPlant, PlantConfig
from mwmr_sim.scenario import load_scenario
from mwmr_sim.simulated_base import SimulatedBase

P = MecanumParams()
T = 0.1
START = np.array([1.0, 2.0, 0.0])


def zero(t):
    return np.zeros(3)


def base(config: PlantConfig, disturbance=zero, pose=START) -> SimulatedBase:
    return SimulatedBase(P, config, disturbance, pose, T)


def drive_for(simulated: SimulatedBase, command, seconds: float) -> list:
    """Hold one command; return every observation (one per control period)."""
    seen = []
    for _ in range(int(round(seconds / T))):
        seen.append(simulated.observe())
        simulated.step(np.asarray(command, dtype=float))
    return seen


# ------------------------------------------------------------------- noise
def test_pose_and_twist_noise_have_the_configured_standard_deviation():
    config = PlantConfig(odom_position_noise_std_m=0.02, odom_yaw_noise_std_rad=0.01,
                         odom_linear_velocity_noise_std_m_s=0.05, odom_angular_velocity_noise_std_rad_s=0.03,
                         odom_rate_hz=50.0, seed=3)
    simulated = base(config)
    samples = [s for o in drive_for(simulated, np.zeros(4), 400.0) for s in o.joint_samples]
    assert len(samples) >= 19_990
    pose_error = np.array([s.pose - s.true_pose for s in samples])
    twist = np.array([s.twist_body for s in samples])  # the base stands still: the twist is pure noise
    # 20000 samples: the sample std's own spread is 0.5 %, so 3 % is six of them.
    np.testing.assert_allclose(pose_error.std(axis=0), [0.02, 0.02, 0.01], rtol=0.03)
    np.testing.assert_allclose(twist.std(axis=0), [0.05, 0.05, 0.03], rtol=0.03)
    np.testing.assert_allclose(pose_error.mean(axis=0), 0.0, atol=1e-3)


def test_noise_streams_are_seeded_and_independent():
    again = [drive_for(base(PlantConfig(odom_position_noise_std_m=0.01, seed=5)), np.zeros(4), 1.0)[-1].odometry.pose
             for _ in range(2)]
    np.testing.assert_array_equal(again[0], again[1])
    other = drive_for(base(PlantConfig(odom_position_noise_std_m=0.01, seed=6)), np.zeros(4), 1.0)[-1].odometry.pose
    assert np.any(other != again[0])
    # Switching jitter on does not change the noise draws (separate streams).
    jittered = drive_for(base(PlantConfig(odom_position_noise_std_m=0.01, odom_delay_jitter_s=0.0, seed=5)),
                         np.zeros(4), 1.0)[-1].odometry.pose
    np.testing.assert_array_equal(jittered, again[0])


def test_monte_carlo_runs_get_their_own_plant_seed():
    assert load_scenario("realistic", 1).plant.seed == 1
    assert load_scenario("realistic", 7).plant.seed == 7


# ------------------------------------------------------------- rate, delay
def test_odometry_rate_gives_that_many_samples_per_period_with_their_own_stamps():
    simulated = base(PlantConfig(odom_rate_hz=50.0))
    seen = drive_for(simulated, np.zeros(4), 1.0)
    for observation in seen[1:]:
        stamps = [s.stamp_ns for s in observation.joint_samples]
        assert len(stamps) == 5 and np.all(np.diff(stamps) == 20_000_000)
    with pytest.raises(ConfigError, match=r"plant.odom_rate_hz = 33.0 is invalid: allowed 0 or a whole multiple"):
        base(PlantConfig(odom_rate_hz=33.0))


@pytest.mark.parametrize("rate, delay, lag_ns", [(50.0, 0.05, 60_000_000), (10.0, 0.1, 100_000_000),
                                                 (50.0, 0.0, 0), (10.0, 0.05, 100_000_000)])
def test_the_controller_gets_the_newest_delivered_sample(rate, delay, lag_ns):
    """At t_k the newest sample with measurement time + delay <= t_k: t_k - ceil(delay / T_o) T_o."""
    simulated = base(PlantConfig(odom_rate_hz=rate, odom_delay_s=delay))
    seen = drive_for(simulated, np.zeros(4), 2.0)
    for k, observation in enumerate(seen):
        if k * T >= delay + 0.1:
            assert k * 100_000_000 - observation.odometry.stamp_ns == lag_ns
            assert observation.fresh


def test_delay_delays_the_pose_by_that_many_samples():
    """A base driving at constant speed: the delivered pose is the true pose of the stamp, 3 samples back."""
    wheels = body_to_wheel_jacobian(P) @ np.array([0.2, 0.0, 0.0])
    simulated = base(PlantConfig(odom_rate_hz=50.0, odom_delay_s=0.05))
    seen = drive_for(simulated, wheels, 3.0)
    last = seen[-1].odometry
    t_k = (len(seen) - 1) * T
    assert last.time_s == pytest.approx(t_k - 0.06, abs=1e-12)
    assert last.pose[0] == pytest.approx(START[0] + 0.2 * last.time_s, abs=1e-12)


def test_jitter_stays_in_its_bounds_and_keeps_the_order():
    simulated = base(PlantConfig(odom_rate_hz=50.0, odom_delay_s=0.03, odom_delay_jitter_s=0.04, seed=2))
    samples = [s for o in drive_for(simulated, np.zeros(4), 20.0) for s in o.joint_samples]
    delays = np.array([s.delivery_ns - s.stamp_ns for s in samples[1:]])
    # In-order delivery can only wait for the previous sample, itself delivered within its bound.
    assert delays.min() >= 30_000_000 and delays.max() <= 70_000_000
    assert np.all(np.diff([s.delivery_ns for s in samples]) >= 0)
    assert np.all(np.diff([s.stamp_ns for s in samples]) > 0)
    # Order keeping can only lengthen a delay; most samples keep their own draw (spread over 40 ms).
    assert np.percentile(delays, 90) - np.percentile(delays, 10) > 20_000_000


# ---------------------------------------------------------------- mismatch
def test_kinematic_mismatch_shows_in_a_free_response():
    """Nominal wheel speeds for 1 m/s forward and 1 rad/s in place: the true base makes 0.97 m/s and 0.97/1.05 rad/s."""
    config = PlantConfig(wheel_radius_scale=0.97, half_length_scale=1.05, half_width_scale=1.05)
    jv = body_to_wheel_jacobian(P)
    plant = MecanumPlant(P, config, zero, np.zeros(3))
    plant.step(jv @ np.array([0.1, 0.0, 0.0]), 10.0)
    assert plant.pose[0] == pytest.approx(0.97, rel=1e-12) and abs(plant.pose[1]) < 1e-12
    plant = MecanumPlant(P, config, zero, np.zeros(3))
    plant.step(jv @ np.array([0.0, 0.0, 0.1]), 10.0)
    assert plant.pose[2] == pytest.approx(0.97 / 1.05, rel=1e-12)
    np.testing.assert_allclose(plant.pose[:2], 0.0, atol=1e-12)


# ------------------------------------------------------------------ drives
def test_drive_acceleration_limit_ramps_the_wheels():
    """tau = 0, a_max = 10 rad/s^2, step to 5 rad/s: w = 10 t until 0.5 s, angle = 5 t^2, then 5 rad/s."""
    plant = MecanumPlant(P, PlantConfig(drive_acceleration_limit_rad_s2=10.0), zero, np.zeros(3))
    plant.set_command(np.full(4, 5.0))
    for k in range(1, 11):
        plant.advance(0.1, 0.05)
        t = 0.1 * k
        np.testing.assert_allclose(plant.wheel_speeds, min(10.0 * t, 5.0), atol=1e-12)
        angle = 5.0 * t * t if t <= 0.5 else 1.25 + 5.0 * (t - 0.5)
        np.testing.assert_allclose(plant.wheel_angles, angle, atol=1e-12)
    # The forward distance is r times the wheel angle (ideal geometry, no disturbance): the ramp's kink at
    # 0.5 s is a break point of the RK4 integration, so the pose is exact too.
    assert plant.pose[0] == pytest.approx(P.wheel_radius_m * (1.25 + 5.0 * 0.5), abs=1e-12)


def test_lag_with_acceleration_limit_ramps_then_decays():
    """tau = 50 ms, a_max = 10: rate limited while |e| > a tau = 0.5, then e decays with tau."""
    response = HeldResponse(DriveModel(time_constant_s=0.05, acceleration_limit_rad_s2=10.0), [0.0] * 4, [5.0] * 4)
    assert response.kinks == [pytest.approx(0.45)]
    assert response.speeds(0.2)[0] == pytest.approx(2.0)
    assert response.speeds(0.55)[0] == pytest.approx(5.0 - 0.5 * math.exp(-0.1 / 0.05))
    # angle = integral of the speed, against a fine trapezoid rule
    ts = np.linspace(0.0, 1.0, 200_001)
    speeds = np.array([response.speeds(t)[0] for t in ts[::1000]])
    assert np.all(np.diff(speeds) >= 0.0)
    fine = np.array([response.speeds(t)[0] for t in ts])
    assert response.angle_increments(1.0)[0] == pytest.approx(np.trapezoid(fine, ts), abs=1e-9)
    # |w_dot| never exceeds the limit
    assert np.max(np.diff(fine) / np.diff(ts)) <= 10.0 + 1e-6


def test_pose_with_a_non_smooth_drive_matches_a_fine_integration():
    """Wheels jumping by up to 9 rad/s every period through a 50 ms lag and a 10 rad/s^2 limit.

    The ramps' ends are break points (without them the error is 25x larger); what is left is RK4's
    h^4 error on the 50 ms exponential with the default h = T / 2: below 2e-6 against 400 sub-steps
    (measured 8.9e-7), and 4 sub-steps per period bring it under 1e-7.
    """
    commands = np.array([[4.0, -3.0, 2.0, 1.0], [-2.0, 5.0, 0.5, 3.0], [1.0, 1.0, -4.0, 2.0]] * 10)

    def final(substeps):
        config = PlantConfig(wheel_lag_time_constant_s=0.05, drive_acceleration_limit_rad_s2=10.0,
                             rk4_substeps=substeps, odom_rate_hz=50.0)
        simulated = base(config, lambda t: np.array([0.05 * math.sin(t), 0.02, 0.1 * math.cos(0.5 * t)]))
        samples = []
        for command in commands:
            samples += [s.true_pose for s in simulated.observe().joint_samples]
            simulated.step(command)
        return np.array(samples)

    fine = final(400)
    np.testing.assert_allclose(final(2), fine, atol=2e-6, rtol=0.0)
    np.testing.assert_allclose(final(4), fine, atol=1e-7, rtol=0.0)


def test_samples_between_integration_steps_are_exact_for_uniform_motion():
    """50 Hz samples fall inside the 50 ms RK4 steps: the continuous extension is exact for a constant twist."""
    wheels = body_to_wheel_jacobian(P) @ np.array([0.2, -0.1, 0.0])
    simulated = base(PlantConfig(odom_rate_hz=50.0), pose=np.zeros(3))
    for observation in drive_for(simulated, wheels, 1.0)[1:]:
        for s in observation.joint_samples:
            np.testing.assert_allclose(s.true_pose, [0.2 * s.time_s, -0.1 * s.time_s, 0.0], atol=1e-14)


def test_deadband_and_saturation():
    config = PlantConfig(drive_deadband_rad_s=0.05, drive_max_speed_rad_s=25.0)
    plant = MecanumPlant(P, config, zero, np.zeros(3))
    plant.step(np.array([0.04, -0.049, 0.06, 30.0]), T)
    np.testing.assert_allclose(plant.wheel_speeds, [0.0, 0.0, 0.06, 25.0])
    plant.step(np.array([-40.0, 0.05, -0.05, 0.0]), T)
    np.testing.assert_allclose(plant.wheel_speeds, [-25.0, 0.05, -0.05, 0.0])


# -------------------------------------------------------------------- slip
def test_slip_pulses_have_the_configured_rate_duration_and_magnitude():
    pulses = SlipPulses(0.5, 0.3, (0.1, 0.2, 0.3), np.random.default_rng(0))
    pulses.value(20_000.0)
    starts = np.array([p[0] for p in pulses.pulses if p[0] < 20_000.0])
    # Poisson counted from each pulse's end: mean gap 1 / rate + duration.
    assert len(starts) == pytest.approx(20_000.0 / (1 / 0.5 + 0.3), rel=0.05)
    for start, end, value in pulses.pulses[:50]:
        assert end - start == pytest.approx(0.3)
        np.testing.assert_allclose(np.abs(value), [0.1, 0.2, 0.3])
    start, end, value = pulses.pulses[0]
    assert pulses.value(0.5 * (start + end)) == value
    assert pulses.value(start - 1e-6) == (0.0, 0.0, 0.0) and pulses.value(end) != value


def test_a_slip_pulse_moves_a_standing_base_by_its_value_times_its_duration():
    config = PlantConfig(slip_rate_hz=0.2, slip_duration_s=0.35, slip_magnitude=(0.1, 0.05, 0.0), seed=4)
    plant = MecanumPlant(P, config, zero, np.zeros(3))
    for _ in range(300):
        plant.step(np.zeros(4), T)
    overlap = [(min(end, plant.time_s) - start, value) for start, end, value in plant.slip.pulses
               if start < plant.time_s]
    assert len(overlap) >= 3
    expected = sum(np.array(value[:2]) * length for length, value in overlap)
    np.testing.assert_allclose(plant.pose[:2], expected, atol=1e-12)


# ------------------------------------------------------------ pose jump
def test_pose_jump_moves_the_true_pose_once():
    plant = MecanumPlant(P, PlantConfig(pose_jump=(1.0, -0.5, 0.2), pose_jump_time_s=0.55), zero, np.zeros(3))
    for _ in range(5):
        plant.step(np.zeros(4), T)
    np.testing.assert_allclose(plant.pose, 0.0)
    plant.step(np.zeros(4), T)
    np.testing.assert_allclose(plant.pose, [1.0, -0.5, 0.2])
    plant.step(np.zeros(4), T)
    np.testing.assert_allclose(plant.pose, [1.0, -0.5, 0.2])


# ----------------------------------------------------------------- encoders
def test_encoder_quantisation_step():
    ticks = 1024
    tick = tick_angle_rad(ticks)
    angles = np.array([0.0, 1e-4, -1e-4, 123.456])
    q = quantise_angles(angles, ticks)
    np.testing.assert_allclose(q / tick, np.round(q / tick), atol=1e-9)
    assert np.all(q <= angles) and np.all(angles - q < tick)
    assert q[1] == 0.0 and q[2] == pytest.approx(-tick)
    np.testing.assert_array_equal(quantise_angles(angles, 0), angles)


def test_joint_states_carry_quantised_angles_of_the_actual_wheels():
    simulated = base(PlantConfig(encoder_ticks_per_rev=512, odom_rate_hz=20.0, wheel_lag_time_constant_s=0.1))
    drive_for(simulated, np.array([2.0, -1.0, 0.5, 3.0]), 2.0)
    tick = tick_angle_rad(512)
    samples = simulated.observe().joint_samples
    assert len(samples) == 2
    for sample in samples:
        np.testing.assert_allclose(sample.wheel_positions / tick, np.round(sample.wheel_positions / tick), atol=1e-9)
    gap = simulated.plant.wheel_angles - samples[-1].wheel_positions  # the last sample is taken now
    assert np.all(gap >= 0.0) and np.all(gap < tick)
    assert samples[-1].wheel_velocities[3] == pytest.approx(3.0 - 3.0 * math.exp(-2.0 / 0.1))


def test_mean_wheel_speeds_between_two_stamps():
    history = EncoderHistory()
    history.add(0, [0.0, 0.0, 0.0, 0.0])
    history.add(100_000_000, [0.2, -0.1, 0.0, 1.0])
    history.add(200_000_000, [0.4, -0.2, 0.0, 2.0])
    np.testing.assert_allclose(history.mean_speeds(0, 200_000_000), [2.0, -1.0, 0.0, 10.0])
    np.testing.assert_allclose(history.mean_speeds(50_000_000, 150_000_000), [2.0, -1.0, 0.0, 10.0])
    assert history.mean_speeds(0, 300_000_000) is None and history.mean_speeds(100, 100) is None
    np.testing.assert_allclose(mean_wheel_speeds([3.0, 0, 0, 0], [-3.0, 0, 0, 0], 0.1, wrapped=True)[0],
                               (2 * math.pi - 6.0) / 0.1)
    with pytest.raises(ValueError, match="interval_s"):
        mean_wheel_speeds(np.zeros(4), np.zeros(4), 0.0)


def test_encoder_wheel_input_equals_the_command_on_an_ideal_base():
    """Ideal drives and encoders: the mean measured speed over a period is the command itself."""
    scenario = load_scenario("s_shape", 12, {"duration_s": 30.0})
    commanded = run_closed_loop(scenario, "avpsmo")
    measured = run_closed_loop(load_scenario("s_shape", 12, {"duration_s": 30.0,
                                                              "loop": {"observer_wheel_input": "encoders"}}), "avpsmo")
    np.testing.assert_allclose(measured.observer_wheel_input[1:], commanded.observer_wheel_input[1:], atol=1e-9)
    np.testing.assert_allclose(measured.pose, commanded.pose, atol=1e-9)


# ------------------------------------------------------------ dead reckoning
def test_dead_reckoning_drifts_by_the_integral_of_the_disturbance():
    """Driving straight under a constant body push: true - dead-reckoned = f t, the heading never drifts."""
    f = np.array([0.05, -0.02, 0.0])
    simulated = base(PlantConfig(odometry_source="wheel_odometry", odom_rate_hz=50.0), lambda t: f,
                     pose=np.zeros(3))
    wheels = body_to_wheel_jacobian(P) @ np.array([0.3, 0.1, 0.0])
    seen = drive_for(simulated, wheels, 10.0)
    last = seen[-1].odometry
    np.testing.assert_allclose(last.true_pose - last.pose, np.append(f[:2] * last.time_s, 0.0), atol=1e-12)
    np.testing.assert_allclose(last.pose, [0.3 * last.time_s, 0.1 * last.time_s, 0.0], atol=1e-12)
    np.testing.assert_allclose(last.twist_body, [0.3, 0.1, 0.0], atol=1e-12)


def test_dead_reckoning_uses_the_nominal_geometry_and_quantised_encoders():
    config = PlantConfig(odometry_source="wheel_odometry", wheel_radius_scale=0.97, encoder_ticks_per_rev=2048)
    simulated = base(config, pose=np.zeros(3))
    jv = body_to_wheel_jacobian(P)
    seen = drive_for(simulated, jv @ np.array([0.2, 0.0, 0.0]), 5.0)
    last = seen[-1].odometry
    assert last.true_pose[0] == pytest.approx(0.97 * 0.2 * last.time_s, rel=1e-9)
    # The driver believes the nominal radius: 3 % further than the truth, to within one tick.
    assert abs(last.pose[0] - 0.2 * last.time_s) <= P.wheel_radius_m * tick_angle_rad(2048)
    np.testing.assert_allclose(wheel_to_body_jacobian(P) @ last.wheel_positions, last.pose, atol=1e-12)


# ---------------------------------------------------------------- scenario
def test_realistic_scenario_is_case_2_with_the_issue_values():
    realistic, paper = load_scenario("realistic", 15), load_scenario("s_shape", 15)
    for key in ("reference", "initial_pose", "monte_carlo", "disturbance", "sample_time_s", "duration_s"):
        assert realistic.source[key] == paper.source[key], key
    np.testing.assert_array_equal(realistic.initial_pose, paper.initial_pose)
    p = realistic.plant
    assert (p.odom_position_noise_std_m, p.odom_yaw_noise_std_rad) == (0.01, 0.01)
    assert (p.odom_delay_s, p.odom_rate_hz, p.wheel_radius_scale, p.half_length_scale, p.half_width_scale) == \
        (0.05, 50.0, 0.97, 1.05, 1.05)
    assert (p.wheel_lag_time_constant_s, p.drive_acceleration_limit_rad_s2) == (0.05, 10.0)
    assert p.odom_delay_jitter_s > 0 and p.slip_rate_hz > 0
    assert load_scenario("s_shape").plant == PlantConfig()


def test_a_plant_whose_odometry_can_outlive_the_controllers_timeout_is_refused(tmp_path):
    import yaml

    from mwmr_control.validation import ConfigError
    from mwmr_sim.scenario import load_scenario
    from mwmr_control.share import resolve_scenario_path

    source = yaml.safe_load(resolve_scenario_path("realistic").read_text())
    # realistic: 50 Hz odometry, so the newest sample is up to delay + jitter + 0.02 s old.
    for delay, jitter, accepted in [(0.3, 0.05, True), (0.47, 0.02, False), (0.35, 0.2, False)]:
        source["plant"]["odom_delay_s"], source["plant"]["odom_delay_jitter_s"] = delay, jitter
        path = tmp_path / "scenario.yaml"
        path.write_text(yaml.safe_dump(source))
        if accepted:
            assert load_scenario(path, 1).plant.odom_delay_s == delay
        else:
            with pytest.raises(ConfigError, match="plant.odom_delay_s .* allowed < 0.5 s"):
                load_scenario(path, 1)
