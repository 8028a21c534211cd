"""Observers fail safe: bounded, finite, every event counted and named; the noise options do what they say."""

import numpy as np
import pytest

from mwmr_control.model import MecanumParams, body_to_wheel_jacobian
from mwmr_control.observers import (
    EVENT_ESTIMATE_CAPPED,
    EVENT_GAIN_LIMITED,
    EVENT_INPUT_REJECTED,
    EVENT_RESET_DIVERGENCE,
    EVENT_RESET_JUMP,
    make_observer,
)
from mwmr_sim.batch import run_closed_loop
from mwmr_sim.metrics import run_metrics
from mwmr_sim.plant import MecanumPlant, PlantConfig
from mwmr_sim.scenario import load_scenario

P = MecanumParams()
T = 0.1
LAWS = ["avpsmo", "dpsmo", "smdo", "atsmdo", "neso"]
CAP = np.array([1.0, 1.0, 1.0 / 0.6])  # r w_max, r w_max, r w_max / (L + l) at w_max = 20 rad/s


def open_loop(observer, disturbance, seconds, pose=(1.0, 2.0, 0.3), twist=(0.1, 0.05, 0.0)):
    plant = MecanumPlant(P, PlantConfig(), lambda t: np.asarray(disturbance), np.array(pose))
    wheels = body_to_wheel_jacobian(P) @ np.array(twist)
    applied = np.zeros(4)
    out = []
    for _ in range(int(round(seconds / T))):
        out.append(observer.update(plant.measure().pose, applied, T))
        applied = wheels
        plant.step(applied, T)
    return np.array(out)


@pytest.mark.parametrize("name", LAWS)
def test_far_initial_estimate_is_re_anchored_and_reported(name):
    observer = make_observer(name, P)
    observer.reset(np.zeros(3))  # z_hat(0) = 0 against a pose 2.2 m away: |s| = 2.2
    estimates = open_loop(observer, [0.05, -0.03, 0.0], 20.0)
    assert observer.resets == 1 and np.all(np.isfinite(estimates))
    assert np.all(np.abs(estimates) <= CAP + 1e-12)
    np.testing.assert_allclose(estimates[-1], [0.05, -0.03, 0.0], atol=2e-3)


def test_the_paper_avpsmo_without_bounds_diverges_and_is_restarted_not_nan():
    """The issue's failure: z_hat(0) = 0, |s| ~ 2 gives |s|^(eta1 |s| + eta2) -> inf. Now a reported restart."""
    observer = make_observer("avpsmo", P, {"reset_jump_m": 0.0, "reset_jump_rad": 0.0,
                                           "estimate_limit_wheel_speed_rad_s": 0.0, "max_loop_gain": 0.0})
    observer.reset(np.array([-3.0, -3.0, 0.0]))
    events = []
    for pose in ([1.0, 2.0, 0.3],) * 30:
        estimate = observer.update(np.array(pose), np.zeros(4), T)
        events.append(observer.last_event)
        assert np.all(np.isfinite(estimate))
    assert EVENT_RESET_DIVERGENCE in events and observer.resets >= 1


@pytest.mark.parametrize("name", LAWS)
def test_a_pose_jump_re_anchors_and_keeps_the_estimate(name):
    observer = make_observer(name, P)
    f = np.array([0.05, -0.03, 0.0])
    open_loop(observer, f, 30.0 if name == "atsmdo" else 10.0)
    before = observer.estimate_body.copy()
    z = observer._z_hat.copy()
    estimate = observer.update(z + np.array([1.0, 0.0, 0.0]), np.zeros(4), T)
    assert observer.last_event == EVENT_RESET_JUMP and observer.resets == 1
    np.testing.assert_array_equal(estimate, before)  # the disturbance did not change because the pose jumped
    np.testing.assert_allclose(observer.sliding_variable, 0.0)


@pytest.mark.parametrize("name", LAWS)
def test_an_estimate_beyond_what_the_wheels_can_do_is_capped(name):
    observer = make_observer(name, P)
    estimates = open_loop(observer, [2.5, 0.0, 0.0], 5.0)  # 2.5 m/s: more than r w_max = 1 m/s
    assert np.max(np.abs(estimates[:, 0])) == pytest.approx(1.0)
    assert observer.estimate_rejections > 0
    assert np.all(np.abs(estimates) <= CAP + 1e-12)


def test_per_axis_estimate_limit():
    observer = make_observer("smdo", P, {"estimate_limit": [0.04, 1.0, 1.0]})
    estimates = open_loop(observer, [0.05, -0.03, 0.0], 10.0)
    assert np.max(estimates[:, 0]) == pytest.approx(0.04)
    assert observer.last_event == EVENT_ESTIMATE_CAPPED
    np.testing.assert_allclose(estimates[-1, 1], -0.03, atol=1e-5)


def test_gain_limit_keeps_a_too_fast_observer_stable():
    """NESO with epsilon = 0.04 s: gain 25 /s, g T = 2.5 > 2, the discrete loop diverges; limited to 1.9 / T."""
    fast = make_observer("neso", P, {"epsilon": 0.04})
    estimates = open_loop(fast, [0.05, -0.03, 0.0], 20.0)
    assert fast.gain_limitations > 0 and np.all(np.isfinite(estimates))
    np.testing.assert_allclose(estimates[-1], [0.05, -0.03, 0.0], atol=1e-4)
    unlimited = make_observer("neso", P, {"epsilon": 0.04, "max_loop_gain": 0.0})
    raw = open_loop(unlimited, [0.05, -0.03, 0.0], 20.0)
    assert np.max(np.abs(raw[-20:, :2])) >= 0.999  # it oscillates with a growing amplitude, to the cap


def test_the_gain_limit_stops_adaptation():
    observer = make_observer("avpsmo", P, {"max_loop_gain": 0.3})  # below K1(0) T = 0.3 + ...: always limited
    observer.reset(np.zeros(3))
    k1 = observer.k1.copy()
    observer.update(np.array([0.01, 0.0, 0.0]), np.zeros(4), T)
    assert observer.last_event == EVENT_GAIN_LIMITED
    np.testing.assert_array_equal(observer.k1, k1)


@pytest.mark.parametrize("name", LAWS)
def test_non_finite_inputs_are_rejected_and_counted(name):
    observer = make_observer(name, P)
    observer.update(np.array([1.0, 2.0, 0.0]), np.zeros(4), T)
    good = observer.update(np.array([1.0, 2.0, 0.0]), np.zeros(4), T)
    for pose, wheels, dt in (([np.nan, 2.0, 0.0], np.zeros(4), T), ([1.0, 2.0, 0.0], [np.inf, 0, 0, 0], T),
                             ([1.0, 2.0, 0.0], np.zeros(4), 0.0)):
        out = observer.update(np.array(pose), np.array(wheels), dt)
        np.testing.assert_array_equal(out, good)
        assert observer.last_event == EVENT_INPUT_REJECTED
    assert observer.estimate_rejections == 3


def test_noise_never_makes_an_observer_unbounded():
    rng = np.random.default_rng(0)
    for name in LAWS:
        observer = make_observer(name, P)
        for k in range(3000):
            pose = np.array([1.0, 2.0, 0.3]) + rng.normal(0.0, 1.0, 3) * np.array([0.05, 0.05, 0.05])
            estimate = observer.update(pose, np.zeros(4), T)
            assert np.all(np.isfinite(estimate)) and np.all(np.abs(estimate) <= CAP + 1e-12)


def test_estimate_low_pass_is_a_first_order_filter():
    """A constant disturbance seen by NESO (deadbeat at T = 0.1 s) through a 0.5 s low-pass: 1 - (5/6)^k."""
    f = np.array([0.06, 0.0, 0.0])
    raw = open_loop(make_observer("neso", P), f, 3.0, twist=(0.0, 0.0, 0.0), pose=(0.0, 0.0, 0.0))
    filtered = open_loop(make_observer("neso", P, {"estimate_filter_time_constant_s": 0.5}), f, 3.0,
                         twist=(0.0, 0.0, 0.0), pose=(0.0, 0.0, 0.0))
    expected = np.zeros_like(raw)
    for k in range(1, len(raw)):
        expected[k] = expected[k - 1] + (T / 0.6) * (raw[k] - expected[k - 1])
    np.testing.assert_allclose(filtered, expected, atol=1e-12)


def test_noise_options_reduce_the_estimate_noise():
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 0.01, (2000, 3))
    spread = {}
    for label, options in (("paper", {}), ("low-pass", {"estimate_filter_time_constant_s": 0.3}),
                           ("pre-filter", {"pose_filter_time_constant_s": 0.3})):
        observer = make_observer("avpsmo", P, options)
        out = np.array([observer.update(np.array([1.0, 2.0, 0.0]) + n, np.zeros(4), T) for n in noise])
        spread[label] = out[100:].std(axis=0)
    assert np.all(spread["low-pass"] < 0.5 * spread["paper"])
    assert np.all(spread["pre-filter"] < 0.5 * spread["paper"])


# ------------------------------------------------------------------ closed loop
@pytest.fixture(scope="module")
def nominal_runs():
    scenario = load_scenario("s_shape", 15, {"duration_s": 80.0})
    return {c: run_closed_loop(scenario, c) for c in ("avpsmo", "atsmdo")}


def _position_error(log):
    return np.hypot(*(log.reference[:, :2] - log.pose[:, :2]).T)


@pytest.mark.parametrize("controller", ["avpsmo", "atsmdo"])
def test_large_initial_error_closed_loop_recovers_and_reports(controller, nominal_runs):
    scenario = load_scenario("s_shape", 15, {"duration_s": 80.0, "loop": {"observer_initial_pose": [0.0, 0.0, 0.0]}})
    log = run_closed_loop(scenario, controller)
    m = run_metrics(log, scenario)
    assert m["observer_resets"] == 1 and m["observer_events"][EVENT_RESET_JUMP]["first_s"] == 0.0
    assert m["non_finite_commands"] == 0 and m["uncompensated_steps"] == 0 and m["constraint_violations"] == 0
    assert np.all(np.abs(log.estimate) <= CAP + 1e-12)
    nominal = _position_error(nominal_runs[controller])
    assert _position_error(log)[-400:].max() <= nominal[-400:].max() + 1e-6


@pytest.mark.parametrize("controller", ["avpsmo", "atsmdo"])
def test_one_metre_pose_jump_closed_loop_recovers_and_reports(controller, nominal_runs):
    """The base is kicked 1 m sideways at 40 s: the input gate refuses the jumped pose for two samples (the
    wheels brake), accepts it as a new track at the third and the observer restarts there: one reported reset,
    bounded estimate, tracking back within 20 s."""
    scenario = load_scenario("s_shape", 15, {"duration_s": 80.0,
                                             "plant": {"pose_jump": [0.0, 1.0, 0.0], "pose_jump_time_s": 40.0}})
    log = run_closed_loop(scenario, controller)
    m = run_metrics(log, scenario)
    assert m["observer_resets"] == 1 and m["observer_events"]["relocalised"]["first_s"] == pytest.approx(40.2)
    assert m["tracker_reasons"]["odom_jump"] == 2
    assert m["non_finite_commands"] == 0 and m["constraint_violations"] == 0
    assert np.all(np.abs(log.estimate) <= CAP + 1e-12)
    error = _position_error(log)
    assert error[int(40.1 / 0.1)] >= 0.9
    nominal = _position_error(nominal_runs[controller])
    assert error[int(60.0 / 0.1):].max() <= 1.5 * nominal[int(60.0 / 0.1):].max() + 2e-3
