"""The fast paths of the MPC equal the textbook ones: closed-form prediction, the Gram map, the OSQP calls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mwmr_control import mpc as mpc_module
from mwmr_control.model import MecanumParams, NominalDynamics
from mwmr_control.mpc import ModelPredictiveController, MpcConfig
from mwmr_control.osqp_calls import SolverCalls

P = MecanumParams()


def test_planar_step_is_the_velocity_blocks_as_complex_numbers():
    dyn = NominalDynamics(MecanumParams(viscous_friction_n_m_s=0.3))
    rng = np.random.default_rng(1)
    for _ in range(20):
        phi, phi_dot, t = rng.uniform(-math.pi, math.pi), rng.normal(0, 2), rng.uniform(0.01, 0.3)
        g22, h2 = (m[0] for m in dyn.velocity_blocks(np.array([phi]), np.array([phi_dot]), t))
        step = dyn.planar_step(t)
        v = rng.normal(size=3)
        u = rng.normal(size=4)
        z = complex(v[0], v[1])
        planar = complex(step.planar_decay, t * phi_dot) * z + complex(math.cos(phi), math.sin(phi)) * sum(
            b * ui for b, ui in zip(step.planar_gain, u))
        expected = g22 @ v + h2 @ u
        assert planar.real == pytest.approx(expected[0], abs=1e-12)
        assert planar.imag == pytest.approx(expected[1], abs=1e-12)


def _reference(rng, np_, scale=1.0):
    ref = np.zeros((np_ + 1, 6))
    ref[:, 0] = scale * np.cumsum(rng.uniform(0.0, 0.05, np_ + 1))
    ref[:, 1] = scale * rng.normal(0.0, 0.05, np_ + 1)
    ref[:, 2] = rng.uniform(-math.pi, math.pi) + 0.1 * np.arange(np_ + 1)
    ref[:, 3:] = rng.normal(0.0, 0.3, (np_ + 1, 3))
    return ref


@pytest.mark.parametrize("seed", range(12))
def test_gram_map_cost_equals_the_explicit_eq_29(seed):
    """Random horizons, anisotropic weights, forward Euler, Coulomb friction: same P and q as 2 (Z'QZ + P)."""
    rng = np.random.default_rng(seed)
    np_ = int(rng.integers(1, 9))
    nc = int(rng.integers(1, np_ + 1))
    weights = tuple(float(w) for w in rng.uniform(0.5, 200.0, 6))
    config = MpcConfig(prediction_horizon=np_, control_horizon=nc, state_weights=weights,
                       input_rate_weights=tuple(float(w) for w in rng.uniform(0.5, 3.0, 4)),
                       semi_implicit=bool(seed % 2))
    robot = MecanumParams(static_friction_n_m=0.05 if seed % 3 == 0 else 0.0)
    fast = ModelPredictiveController(config, robot)
    explicit = ModelPredictiveController(config, robot)
    explicit._gram = None  # the textbook path: an explicit Z
    for _ in range(5):
        state = np.concatenate([rng.normal(0, 0.2, 3), rng.normal(0, 0.2, 3)])
        reference = _reference(rng, np_)
        wheels = rng.normal(0.0, 3.0, 4)
        torque = rng.uniform(-2.0, 2.0, 4)
        fast.previous_torque = explicit.previous_torque = torque.copy()
        a = fast.step(state, reference, wheels)
        b = explicit.step(state, reference, wheels)
        assert a.solved and b.solved
        np.testing.assert_allclose(fast._px, explicit._px, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(fast._q, explicit._q, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(a.torque, b.torque, atol=1e-7)


def test_closed_form_prediction_equals_the_g_h_recurrence():
    """prediction_matrices (free response, Z) against eq. (24) written out with G_k, H_k."""
    rng = np.random.default_rng(3)
    config = MpcConfig()
    mpc = ModelPredictiveController(config, P)
    dyn, t = mpc.dynamics, config.sample_time_s
    state = np.array([0.3, -0.2, 0.4, 0.1, 0.05, 0.2])
    reference = _reference(rng, config.prediction_horizon)
    mpc.previous_torque = np.array([0.5, -0.2, 0.1, 0.3])
    x_free, z = mpc.prediction_matrices(state, reference)
    x = state.copy()
    phis = np.concatenate([[state[2]], reference[1:-1, 2]])
    phi_dots = np.concatenate([[state[5]], reference[1:-1, 5]])
    for j in range(config.prediction_horizon):
        g, h = dyn.discrete(phis[j], phi_dots[j], t)
        x = g @ x + h @ mpc.previous_torque
        np.testing.assert_allclose(x_free[6 * j: 6 * j + 6], x, atol=1e-12)
    assert z.shape == (6 * config.prediction_horizon, 4 * config.control_horizon)
    # the first increment acts on the first prediction through H_0 only
    g0, h0 = dyn.discrete(phis[0], phi_dots[0], t)
    np.testing.assert_allclose(z[:6, :4], h0, atol=1e-12)
    assert np.all(z[:6, 4:] == 0.0)


def test_osqp_extension_calls_give_the_documented_api_s_solutions():
    rng = np.random.default_rng(5)
    fast = ModelPredictiveController(MpcConfig(), P)
    documented = ModelPredictiveController(MpcConfig(), P)
    state = np.zeros(6)
    for k in range(60):
        reference = _reference(rng, 5, scale=0.5)
        a = fast.step(state, reference)
        if k == 0:
            documented.step(state, reference)
            documented._calls = SolverCalls(documented._solver)  # the public osqp.OSQP methods from now on
            continue
        b = documented.step(state, reference)
        assert a.solved and b.solved and a.iterations == b.iterations
        np.testing.assert_allclose(a.torque, b.torque, atol=1e-12)
        state = state + 0.01 * rng.normal(size=6)
    assert type(fast._calls).__name__ == "ExtensionCalls"  # the fast path really ran
    assert mpc_module.OSQP_SOLVED == 1
