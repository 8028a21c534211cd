"""The MPC QP against closed-form answers and its constraints at active bounds."""

import numpy as np
import pytest

from mwmr_control.model import MecanumParams
from mwmr_control.mpc import ModelPredictiveController, MpcConfig
from mwmr_control.validation import ConfigError

P = MecanumParams()
WIDE = dict(torque_min_n_m=(-1e5,) * 4, torque_max_n_m=(1e5,) * 4,
            torque_rate_min_n_m=(-1e5,) * 4, torque_rate_max_n_m=(1e5,) * 4)


def reference_line(np_, speed=0.1, t_s=0.1, y0=0.0):
    ref = np.zeros((np_ + 1, 6))
    ref[:, 0] = speed * t_s * np.arange(np_ + 1)
    ref[:, 1] = y0
    ref[:, 3] = speed
    return ref


def test_unconstrained_qp_equals_least_squares_solution():
    config = MpcConfig(**WIDE)
    mpc = ModelPredictiveController(config, P)
    state = np.array([0.05, -0.1, 0.02, 0.0, 0.01, 0.0])
    ref = reference_line(config.prediction_horizon)
    mpc.previous_torque = np.array([0.01, -0.02, 0.0, 0.005])
    x_free, z = mpc.prediction_matrices(state, ref)
    q_sqrt = np.sqrt(np.tile(config.state_weights, config.prediction_horizon))
    p_sqrt = np.sqrt(np.tile(config.input_rate_weights, config.control_horizon))
    # min ||Q^1/2 (x_free + Z du - r)||^2 + ||P^1/2 du||^2 as one least-squares problem.
    a = np.vstack([q_sqrt[:, None] * z, np.diag(p_sqrt)])
    b = np.concatenate([q_sqrt * (ref[1:].reshape(-1) - x_free), np.zeros(z.shape[1])])
    du_ls = np.linalg.lstsq(a, b, rcond=None)[0]
    result = mpc.step(state, ref)
    assert result.solved
    np.testing.assert_allclose(result.torque_rate, du_ls[:4], atol=1e-6, rtol=1e-5)


def test_prediction_matrices_match_explicit_rollout():
    config = MpcConfig()
    mpc = ModelPredictiveController(config, P)
    state = np.array([0.1, 0.2, 0.3, 0.05, -0.02, 0.1])
    ref = reference_line(config.prediction_horizon)
    ref[:, 2] = 0.3 + 0.01 * np.arange(config.prediction_horizon + 1)
    ref[:, 5] = 0.1
    mpc.previous_torque = np.array([0.02, 0.01, -0.01, 0.0])
    du = np.array([0.01, -0.02, 0.03, 0.0, -0.01, 0.0, 0.02, 0.01])
    x_free, z = mpc.prediction_matrices(state, ref)
    predicted = (x_free + z @ du).reshape(-1, 6)
    x, u = state.copy(), mpc.previous_torque.copy()
    for j in range(config.prediction_horizon):
        if j < config.control_horizon:
            u = u + du[4 * j: 4 * j + 4]
        phi, phi_dot = (state[2], state[5]) if j == 0 else (ref[j, 2], ref[j, 5])
        g, h = mpc.dynamics.discrete(phi, phi_dot, config.sample_time_s)
        x = g @ x + h @ u
        np.testing.assert_allclose(predicted[j], x, atol=1e-12)


def test_torque_rate_bound_is_active_and_respected():
    config = MpcConfig(torque_rate_min_n_m=(-0.01,) * 4, torque_rate_max_n_m=(0.01,) * 4)
    mpc = ModelPredictiveController(config, P)
    state = np.array([-1.0, 0.5, 0.0, 0.0, 0.0, 0.0])  # 1 m behind: wants a large torque step
    result = mpc.step(state, reference_line(config.prediction_horizon))
    assert result.solved
    assert np.max(np.abs(result.torque_rate)) == pytest.approx(0.01, abs=1e-6)  # active, to OSQP eps
    assert np.all(np.abs(result.torque_rate) <= 0.01 + 1e-12)


def test_torque_bound_is_active_and_respected():
    config = MpcConfig(torque_min_n_m=(-0.02,) * 4, torque_max_n_m=(0.02,) * 4)
    mpc = ModelPredictiveController(config, P)
    state = np.array([-2.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    torques = []
    for _ in range(20):
        result = mpc.step(state, reference_line(config.prediction_horizon))
        torques.append(result.torque)
    torques = np.array(torques)
    assert np.max(np.abs(torques)) == pytest.approx(0.02, abs=1e-9)
    assert np.all(np.abs(torques) <= 0.02 + 1e-12)
    assert np.all(np.abs(np.diff(torques, axis=0)) <= 0.5 + 1e-12)


def test_state_bounds_hold_in_the_prediction():
    x_max = (10.0, 10.0, 10.0, 0.05, 10.0, 10.0)  # forward speed at most 0.05 m/s
    config = MpcConfig(state_min=(-10.0, -10.0, -10.0, -0.05, -10.0, -10.0), state_max=x_max)
    mpc = ModelPredictiveController(config, P)
    result = mpc.step(np.array([-1.0, 0, 0, 0, 0, 0]), reference_line(config.prediction_horizon, speed=0.1))
    assert result.solved
    assert np.all(result.predicted_states[:, 3] <= 0.05 + 1e-5)


def test_infeasible_problem_reports_failure_and_rebuilds():
    # Forward speed forced into [1, 2] m/s but the torque rate allows almost nothing: infeasible.
    config = MpcConfig(state_min=(-10, -10, -10, 1.0, -10, -10), state_max=(10, 10, 10, 2.0, 10, 10),
                       torque_rate_min_n_m=(-1e-3,) * 4, torque_rate_max_n_m=(1e-3,) * 4)
    mpc = ModelPredictiveController(config, P)
    mpc.previous_torque = np.array([0.001, 0.0, 0.0, 0.0])
    result = mpc.step(np.zeros(6), reference_line(config.prediction_horizon))
    assert not result.solved
    assert result.status.startswith("fallback")
    np.testing.assert_allclose(result.torque, np.zeros(4))  # nothing held: the tracker brakes
    assert mpc.failures == 1 and mpc._solver is None  # rebuilt from scratch at the next step


def test_a_poisoned_problem_does_not_outlive_its_step():
    """A finite but absurd reference (yaw rate 1e200) once broke the OSQP workspace for good."""
    mpc = ModelPredictiveController(MpcConfig(), P)
    clean = reference_line(5)
    assert mpc.step(np.zeros(6), clean).solved
    absurd = clean.copy()
    absurd[3, 5] = 1e200
    assert not mpc.step(np.zeros(6), absurd).solved
    for _ in range(3):
        assert mpc.step(np.zeros(6), clean).solved


def test_non_finite_state_never_reaches_the_output():
    mpc = ModelPredictiveController(MpcConfig(), P)
    result = mpc.step(np.array([np.nan, 0, 0, 0, 0, 0]), reference_line(5))
    assert not result.solved and np.all(np.isfinite(result.torque))


def test_heading_error_is_wrapped():
    mpc = ModelPredictiveController(MpcConfig(**WIDE), P)
    ref = reference_line(5, speed=0.0)
    ref[:, 2] = np.pi - 0.01
    state = np.array([0, 0, -np.pi + 0.01, 0, 0, 0])  # 0.02 rad away, not 2 pi - 0.02
    mpc.step(state, ref)
    result = mpc.step(state, ref)
    assert result.solved
    # The planned yaw rate is negative (towards -pi, the short way round) and small.
    assert result.predicted_states[-1, 2] < state[2]
    assert abs(result.predicted_states[-1, 2] - state[2]) < 0.05


def test_config_errors_name_the_parameter_value_and_range():
    with pytest.raises(ConfigError, match=r"control_horizon = 7 is invalid: allowed an integer in \[1, 5\]"):
        MpcConfig(control_horizon=7)
    with pytest.raises(ConfigError, match="torque_min_n_m"):
        MpcConfig(torque_min_n_m=(1.0,) * 4, torque_max_n_m=(0.0,) * 4)
    with pytest.raises(ConfigError, match=r"state_weights\[2\] = nan"):
        MpcConfig(state_weights=(1, 1, float("nan"), 1, 1, 1))
