"""Closed-loop batch runs: the paper's qualitative claims on short horizons, and the tool's files."""

import json

import numpy as np
import pytest

from mwmr_sim.batch import run_closed_loop
from mwmr_sim.metrics import run_metrics
from mwmr_sim.scenario import load_scenario
from mwmr_sim.tools.experiment import main as experiment_main
from mwmr_control.validation import ConfigError


@pytest.fixture(scope="module")
def rectangle_runs():
    scenario = load_scenario("rectangle", overrides={"duration_s": 40.0})
    return scenario, {c: run_closed_loop(scenario, c) for c in ("mpc", "avpsmo")}


def test_avpsmo_mpc_tracks_tighter_than_plain_mpc(rectangle_runs):
    scenario, logs = rectangle_runs
    m_mpc, m_avp = (run_metrics(logs[c], scenario) for c in ("mpc", "avpsmo"))
    assert max(m_avp["steady_max_abs_error"][:2]) <= 0.010
    assert max(m_mpc["steady_max_abs_error"][:2]) >= 5 * max(m_avp["steady_max_abs_error"][:2])


def test_commands_obey_limits_and_coupling(rectangle_runs):
    scenario, logs = rectangle_runs
    for log in logs.values():
        m = run_metrics(log, scenario)
        assert m["constraint_violations"] == 0
        assert m["coupling_residual_max"] <= 1e-9
        assert m["max_abs_u"] <= 6.0 + 1e-9 and m["max_abs_du"] <= 0.5 + 1e-9
        assert m["solver_failures"] == 0


def test_acceleration_violations_are_counted_over_the_real_sample_interval(rectangle_runs):
    """A real-time log's samples are T apart only on average: a command that changes by a_max dt over an
    interval dt > T keeps the limit; one that changes by more than a_max dt does not."""
    import dataclasses

    scenario, logs = rectangle_runs
    log = logs["avpsmo"]
    a_max, t = scenario.limits.max_wheel_acceleration_rad_s2, scenario.sample_time_s
    jitter = np.where(np.arange(len(log.time_s)) % 2 == 1, 0.0003, 0.0)  # every other sample 0.3 ms late
    time_s = log.time_s + jitter
    dt = np.diff(time_s, prepend=time_s[0] - t)
    assert dt.max() > t
    # Wheels that speed up and slow down at a_max over each real interval (1e-9 inside it), 4 rad/s at most.
    sign = np.where((np.arange(len(dt)) // 2) % 2 == 0, 1.0, -1.0)
    command = np.cumsum(sign * (a_max * dt - 1e-9))[:, None] * np.ones(4)
    assert np.abs(command).max() < min(4.1, scenario.limits.max_wheel_speed_rad_s)
    kept = run_metrics(dataclasses.replace(log, time_s=time_s, wheel_command=command), scenario)
    assert kept["constraint_violations"] == 0, "a_max dt over a 0.3 ms longer interval is within the limit"
    command[51:] += sign[51] * 2e-6 * a_max * dt[51]  # one step (at a late sample) 2e-6 beyond the limit
    broken = run_metrics(dataclasses.replace(log, time_s=time_s, wheel_command=command), scenario)
    assert broken["constraint_violations"] == 1


def test_acceleration_is_checked_between_commands_when_the_samples_are_faster(rectangle_runs):
    """A real-time log's samples can be the plant's 50 Hz ticks while the commands come at 10 Hz: a command
    change is a rate over the time since the previous command, not over the 20 ms between two ticks."""
    import dataclasses

    scenario, logs = rectangle_runs
    log, t, m = logs["avpsmo"], scenario.sample_time_s, 5
    n = len(log.time_s)
    held = {f.name: np.repeat(getattr(log, f.name), m, axis=0) for f in dataclasses.fields(log)
            if isinstance(getattr(log, f.name), np.ndarray) and len(getattr(log, f.name)) == n}
    held["torque_rate"] = np.diff(np.vstack([np.zeros((1, 4)), held["torque"]]), axis=0)
    held["time_s"] = np.arange(n * m) * t / m
    ticks = dataclasses.replace(log, **held, command_time_s=np.repeat(log.time_s, m))
    assert run_metrics(ticks, scenario)["constraint_violations"] == 0
    as_if_commands = dataclasses.replace(ticks, command_time_s=None)  # every tick taken for a command
    assert run_metrics(as_if_commands, scenario)["constraint_violations"] > 0


def test_observer_estimate_converges(rectangle_runs):
    scenario, logs = rectangle_runs
    m = run_metrics(logs["avpsmo"], scenario)
    assert m["observer_convergence_s"] is not None and m["observer_convergence_s"] <= 2.0


def test_runs_are_deterministic():
    scenario = load_scenario("s_shape", 7, overrides={"duration_s": 5.0})
    a, b = run_closed_loop(scenario, "avpsmo"), run_closed_loop(scenario, "avpsmo")
    np.testing.assert_array_equal(a.pose, b.pose)


def test_case2_run_index_sets_start_and_disturbance_scale():
    s = load_scenario("s_shape", 12)
    np.testing.assert_allclose(s.initial_pose, [4 - 0.12, 2 - 0.12, 0.0])
    np.testing.assert_allclose(s.disturbance(0.0), 0.12 * np.array([0.5, 0.5, 0.5]), atol=1e-15)


def test_experiment_tool_writes_metrics_csv_and_figures(tmp_path, capsys):
    code = experiment_main(["s_shape", "--controllers", "mpc,avpsmo", "--runs", "2", "--duration", "8",
                            "--out", str(tmp_path), "--jobs", "1", "--quiet"])
    assert code == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert len(data["per_run"]) == 4
    for key in ("iae", "iae_disturbance", "steady_max_abs_error", "observer_convergence_s", "max_abs_u",
                "max_abs_du", "max_abs_wheel_speed", "constraint_violations", "coupling_residual_max",
                "solve_time_ms", "solver_failures", "observer_resets", "estimate_rejections", "uncompensated_steps",
                "non_finite_commands", "chattering_rad_s2", "stale_odometry_steps", "tracker_reasons"):
        assert key in data["per_run"][0]
    assert data["wall_time_s"] > 0
    for key in ("observer_resets", "estimate_rejections", "uncompensated_steps", "non_finite_commands",
                "median_steady_position_error_m", "median_chattering_rad_s2"):
        assert key in data["summary"]["avpsmo"], key
    assert data["summary"]["avpsmo"]["observer_resets"] == 0 and data["summary"]["avpsmo"]["uncompensated_steps"] == 0
    header = (tmp_path / "csv" / "avpsmo_run01.csv").read_text().splitlines()[0]
    assert header == "t,x,y,phi,x_ref,y_ref,phi_ref,w1,w2,w3,w4,f_x,f_y,f_w,fhat_x,fhat_y,fhat_w"
    for name in ("trajectory", "tracking_errors", "disturbance_estimates", "wheel_speeds", "coupling",
                 "iae_boxplot", "iae_disturbance_boxplot"):
        assert (tmp_path / "figures" / f"{name}.png").stat().st_size > 10_000
    assert "avpsmo" in capsys.readouterr().out


def test_bad_scenario_value_names_the_parameter(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("mpc:\n  prediction_horizon: 0\nreference:\n  type: wheel_speed_segments\n  segments:\n"
                   "    - {until_s: 1, wheel_speeds_rad_s: [1, 1, 1, 1]}\n")
    with pytest.raises(ConfigError, match=r"mpc.prediction_horizon = 0 is invalid: allowed an integer in \[1, 200\]"):
        load_scenario(bad)
    assert experiment_main([str(bad), "--out", str(tmp_path / "o"), "--quiet"]) == 2


def test_paper_cases_run_the_paper_loop():
    """Defaults: one sample per period at t_k, the true pose, no observer event, nothing uncompensated."""
    scenario = load_scenario("rectangle", overrides={"duration_s": 10.0})
    log = run_closed_loop(scenario, "avpsmo")
    np.testing.assert_array_equal(log.measured_pose, log.pose)
    np.testing.assert_allclose(log.measurement_time_s, log.time_s, atol=1e-12)
    assert log.fresh_odometry.all() and log.compensated.all()
    assert log.observer_resets == log.estimate_rejections == log.gain_limitations == 0 and not log.observer_events


def test_set_changes_one_scenario_value(tmp_path):
    code = experiment_main(["s_shape", "--controllers", "mpc", "--runs", "1", "--duration", "3", "--no-plots",
                            "--set", "plant.odom_delay_s=0.1", "--set", "plant.odom_rate_hz=50",
                            "--out", str(tmp_path), "--jobs", "1", "--quiet"])
    assert code == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["per_run"][0]["steps"] == 30
    assert experiment_main(["s_shape", "--set", "plant.odom_rate_hz=33", "--out", str(tmp_path / "b"),
                            "--quiet"]) == 2
    assert experiment_main(["s_shape", "--set", "nonsense", "--out", str(tmp_path / "c"), "--quiet"]) == 2


def test_realistic_case_runs_with_every_controller_safely(tmp_path):
    code = experiment_main(["realistic", "--runs", "1", "--duration", "25", "--out", str(tmp_path), "--jobs", "1",
                            "--quiet", "--compare-odometry-sources"])
    assert code == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    for name, s in data["summary"].items():
        assert s["constraint_violations"] == 0 and s["non_finite_commands"] == 0, name
        assert s["uncompensated_steps"] == 0, name
    assert (tmp_path / "figures" / "measurement.png").stat().st_size > 10_000
    assert (tmp_path / "figures" / "odometry_sources.png").stat().st_size > 10_000
    sources = data["odometry_sources"]
    # Dead reckoning does not see the disturbance: the published pose drifts away from the truth.
    assert abs(sources["wheel_odometry"]["final_published_minus_true_pose"][0]) > \
        3 * abs(sources["measured_pose"]["final_published_minus_true_pose"][0])
