"""Observers: convergence on a constant disturbance, the variable powers, config errors."""

import numpy as np
import pytest

from mwmr_control.model import MecanumParams, body_to_wheel_jacobian
from mwmr_control.observers import OBSERVERS, AvpsmoConfig, AvpsmoObserver, make_observer, observer_config
from mwmr_control.validation import ConfigError
from mwmr_sim.plant import MecanumPlant, PlantConfig

P = MecanumParams()
T = 0.1


def run_open_loop(name, disturbance, twist=(0.1, 0.05, 0.0), seconds=20.0):
    """Drive the plant with fixed wheel speeds under a constant body-frame disturbance.

    The commanded twist has no yaw rate and the disturbance's yaw component
    turns the robot slowly, so the world-frame disturbance changes slowly.
    """
    observer = make_observer(name, P)
    plant = MecanumPlant(P, PlantConfig(), lambda t: np.asarray(disturbance), np.array([1.0, 2.0, 0.3]))
    wheels = body_to_wheel_jacobian(P) @ np.array(twist)
    applied = np.zeros(4)
    estimates = []
    for _ in range(int(seconds / T)):
        estimates.append(observer.update(plant.measure().pose, applied, T))
        applied = wheels
        plant.step(applied, T)
    return np.array(estimates)


@pytest.mark.parametrize("name", ["avpsmo", "dpsmo", "smdo", "atsmdo", "neso"])
def test_observer_converges_to_a_constant_disturbance(name):
    f = np.array([0.05, -0.03, 0.0])
    # ATSMDO's integral term (rho = 0.07) removes the last of its error slowly.
    atol = 1e-3 if name == "atsmdo" else 1e-5
    estimates = run_open_loop(name, f, seconds=60.0 if name == "atsmdo" else 20.0)
    np.testing.assert_allclose(estimates[-1], f, atol=atol)


def test_avpsmo_converges_within_two_seconds_on_a_constant_disturbance():
    f = np.array([0.05, -0.03, 0.02])
    estimates = run_open_loop("avpsmo", f)
    error = np.max(np.abs(estimates - f), axis=1)
    assert np.all(error[int(2.0 / T):] <= 0.1 * np.max(np.abs(f)))


def test_plain_mpc_observer_returns_zero():
    np.testing.assert_array_equal(run_open_loop("none", [0.1, 0.1, 0.1], seconds=1.0), 0.0)


def test_avpsmo_powers_switch_at_unit_sliding_variable():
    """Remark 2: |s| < 1 gives lambda1 = eta2, lambda2 = 1; |s| >= 1 gives eta1 |s| + eta2 and eta3."""
    obs = AvpsmoObserver(P, AvpsmoConfig(eta1=1.5, eta2=0.1, eta3=1.5))
    lam1, lam2 = obs.powers(np.array([0.5, 2.0, -3.0]))
    np.testing.assert_allclose(lam1, [0.1, 1.5 * 2.0 + 0.1, 1.5 * 3.0 + 0.1], atol=1e-9)
    np.testing.assert_allclose(lam2, [1.0, 1.5, 1.5])


def test_avpsmo_adaptive_gains_grow_only_while_s_is_nonzero():
    obs = AvpsmoObserver(P)
    obs.reset(np.zeros(3))
    k1_before = obs.k1.copy()
    obs.update(np.array([0.01, 0.0, 0.0]), np.zeros(4), T)
    assert obs.k1[0] > k1_before[0] and obs.k1[1] == k1_before[1]
    # xi * s^2 * T with s = 0.01:
    assert obs.k1[0] - k1_before[0] == pytest.approx(0.2 * 0.01**2 * T, rel=1e-9)


def test_estimate_is_in_the_body_frame():
    # Robot heading 90 deg; a world-frame push along +y is a body-frame push along +x.
    f_body = np.array([0.05, 0.0, 0.0])
    observer = make_observer("neso", P)
    plant = MecanumPlant(P, PlantConfig(), lambda t: f_body, np.array([0.0, 0.0, np.pi / 2]))
    for _ in range(50):
        est = observer.update(plant.measure().pose, np.zeros(4), T)
        plant.step(np.zeros(4), T)
    np.testing.assert_allclose(est, f_body, atol=1e-6)


def test_every_observer_has_a_config_and_rejects_unknown_keys():
    assert set(OBSERVERS) == {"none", "avpsmo", "dpsmo", "smdo", "atsmdo", "neso"}
    with pytest.raises(ConfigError, match="avpsmo.gain = 1 is invalid: unknown parameter"):
        observer_config("avpsmo", {"gain": 1})
    with pytest.raises(ConfigError, match=r"eta2 = 1.5 is invalid: allowed \(0, 1\)"):
        observer_config("avpsmo", {"eta2": 1.5})
    with pytest.raises(ConfigError, match="observer = 'kalman' is invalid"):
        make_observer("kalman", P)
