"""The pure safety layer, every branch, without DDS: input gate, stepping rules, limits, braking, reasons."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mwmr_control import reasons as R
from mwmr_control.compensation import WheelLimits, brake_toward_zero, limit_wheel_command
from mwmr_control.frames import yaw_to_quaternion
from mwmr_control.input_gate import (
    EstimateSample,
    GateConfig,
    InputGate,
    OdometrySample,
    ReferenceSample,
    WheelSample,
    horizon_covers,
)
from mwmr_control.model import DEFAULT_WHEEL_JOINTS, MecanumParams
from mwmr_control.mpc import MpcConfig
from mwmr_control.stepping import ExactStampSync, ObserverStepper, StepperConfig
from mwmr_control.tracker import TrackingController

ROBOT, LIMITS = MecanumParams(), WheelLimits()
NOW = 1_700_000_000 * 10**9  # a wall-clock-like now [ns]
MS = 1_000_000


def gate(**changes) -> InputGate:
    return InputGate(GateConfig(**changes), ROBOT, LIMITS)


def odom(stamp=NOW, x=1.0, y=2.0, yaw=0.3, frame="odom", child="base_link", q=None) -> OdometrySample:
    qx, qy, qz, qw = q if q is not None else yaw_to_quaternion(yaw)
    return OdometrySample(stamp, frame, child, x, y, qx, qy, qz, qw)


def reference(stamp=NOW, n=11, spacing=0.1, speed=0.1, frame="odom") -> ReferenceSample:
    times = spacing * np.arange(n)
    states = np.zeros((n, 6))
    states[:, 0], states[:, 3] = speed * times, speed
    return ReferenceSample(stamp, frame, times, states, np.ones(n))


# ------------------------------------------------------------------ odometry
def test_clean_odometry_is_accepted_with_its_pose():
    v = gate().judge_odometry(odom(), NOW)
    assert v.reason == R.OK and v.accepted
    np.testing.assert_allclose(v.value, [1.0, 2.0, 0.3])


@pytest.mark.parametrize("sample, reason", [
    (odom(x=math.nan), "odom_non_finite"),
    (odom(q=(0.0, 0.0, math.inf, 1.0)), "odom_non_finite"),
    (odom(frame="map"), "odom_frame"),
    (odom(child="base_footprint"), "odom_frame"),
    (odom(q=(0.0, 0.0, 0.0, 0.0)), R.ODOM_QUATERNION),  # a zero quaternion read as yaw 0
    (odom(q=(0.0, 0.0, 0.5, 0.5)), R.ODOM_QUATERNION),  # non-unit
    (odom(x=1e6), "odom_implausible"),
    (odom(stamp=0), "odom_stamp_zero"),
    (odom(stamp=NOW + 5 * 10**9), "odom_stamp_future"),
    (odom(stamp=NOW - 3 * 365 * 86400 * 10**9), "odom_stamp_old"),  # years old
])
def test_odometry_rejections(sample, reason):
    v = gate().judge_odometry(sample, NOW)
    assert v.reason == reason and not v.accepted and v.value is None


def test_frozen_and_backwards_odometry_stamps():
    g = gate()
    assert g.judge_odometry(odom(NOW - 50 * MS), NOW).accepted
    assert g.judge_odometry(odom(NOW - 50 * MS), NOW).reason == "odom_frozen"  # a driver re-sending
    assert g.judge_odometry(odom(NOW - 80 * MS), NOW).reason == "odom_stamp_backwards"
    assert g.judge_odometry(odom(NOW - 30 * MS), NOW).accepted


def test_pose_jump_is_refused_then_a_consistent_new_track_is_accepted():
    g = gate(relocalise_after_samples=3)
    assert g.judge_odometry(odom(NOW, x=0.0), NOW).accepted
    # The base can do r w_max = 1 m/s; 0.1 s later 5 m away is a jump.
    assert g.judge_odometry(odom(NOW + 100 * MS, x=5.0), NOW + 100 * MS).reason == R.ODOM_JUMP
    assert g.judge_odometry(odom(NOW + 200 * MS, x=5.0), NOW + 200 * MS).reason == R.ODOM_JUMP
    third = g.judge_odometry(odom(NOW + 300 * MS, x=5.01), NOW + 300 * MS)
    assert third.reason == R.RELOCALISED and third.accepted  # a localisation correction, not noise
    assert g.judge_odometry(odom(NOW + 400 * MS, x=5.02), NOW + 400 * MS).reason == R.OK


def test_a_single_outlier_does_not_move_the_track():
    g = gate()
    assert g.judge_odometry(odom(NOW, x=0.0), NOW).accepted
    assert g.judge_odometry(odom(NOW + 100 * MS, x=50.0), NOW).reason == R.ODOM_JUMP
    assert g.judge_odometry(odom(NOW + 200 * MS, x=0.05), NOW).reason == R.OK


def test_allowed_motion_grows_with_the_elapsed_time():
    g = gate(pose_jump_margin_m=0.0, jump_speed_factor=2.0)
    assert g.judge_odometry(odom(NOW, x=0.0), NOW).accepted
    # 2 x 1 m/s x 1 s = 2 m allowed after one second
    assert g.judge_odometry(odom(NOW + 10**9, x=1.9), NOW + 10**9).accepted
    assert g.judge_odometry(odom(NOW + 2 * 10**9, x=4.1), NOW + 2 * 10**9).reason == R.ODOM_JUMP


def test_a_clock_that_goes_back_starts_a_new_time_base():
    g = gate()
    assert g.judge_odometry(odom(NOW), NOW).accepted
    restart = 5 * 10**9  # a new simulation's clock
    assert g.judge_odometry(odom(restart, x=9.0), restart).accepted


def test_lockstep_accepts_stamp_zero_and_ignores_wall_clocks():
    g = gate()
    assert g.judge_odometry(odom(stamp=0), None).accepted  # a simulation starts at 0
    assert g.judge_odometry(odom(stamp=100 * MS), None).accepted
    assert g.judge_odometry(odom(stamp=100 * MS), None).reason == "odom_frozen"
    assert g.judge_odometry(odom(stamp=0, x=7.0), None).accepted  # a new simulation: a new time base


# ----------------------------------------------------------------- reference
def test_clean_reference_is_accepted():
    assert gate().judge_reference(reference(), NOW).accepted


@pytest.mark.parametrize("mutate, reason", [
    (lambda r: setattr(r, "complete", False), R.REFERENCE_EMPTY),
    (lambda r: setattr(r, "states", np.zeros((0, 6))), R.REFERENCE_EMPTY),
    (lambda r: r.states.__setitem__((3, 5), math.nan), "reference_non_finite"),
    (lambda r: setattr(r, "frame_id", "map"), "reference_frame"),
    (lambda r: r.quaternion_norms.__setitem__(2, 0.0), R.REFERENCE_QUATERNION),
    (lambda r: r.times_s.__setitem__(4, r.times_s[2]), R.REFERENCE_TIME),  # not strictly increasing
    (lambda r: setattr(r, "times_s", r.times_s - 1.0), R.REFERENCE_TIME),  # negative time_from_start
    (lambda r: setattr(r, "times_s", 5.0 * r.times_s), R.REFERENCE_TIME),  # 0.5 s apart is fine...
    (lambda r: r.states.__setitem__((3, 5), 1e200), "reference_implausible"),  # the yaw rate that broke OSQP
    (lambda r: r.states.__setitem__((3, 3), 5.0), "reference_implausible"),  # 5 m/s for a 1 m/s base
    (lambda r: setattr(r, "stamp_ns", 0), "reference_stamp_zero"),
    (lambda r: setattr(r, "stamp_ns", NOW + 10 * 10**9), "reference_stamp_future"),
    (lambda r: setattr(r, "stamp_ns", NOW - 10 * 10**9), "reference_stamp_old"),
])
def test_reference_rejections(mutate, reason):
    ref = reference()
    mutate(ref)
    if reason == R.REFERENCE_TIME and ref.times_s[1] == 0.5:  # spacing 0.5 s is allowed; 1.5 s is not
        assert gate().judge_reference(ref, NOW).accepted
        ref.times_s = 3.0 * ref.times_s
    assert gate().judge_reference(ref, NOW).reason == reason


def test_frozen_reference_and_horizon_end():
    g = gate()
    ref = reference()
    assert g.judge_reference(ref, NOW).accepted
    assert g.judge_reference(reference(), NOW).reason == "reference_frozen"
    assert horizon_covers(ref, NOW + 1100 * MS, 0.1) and not horizon_covers(ref, NOW + 1101 * MS, 0.1)


# ------------------------------------------------------------------ estimate
@pytest.mark.parametrize("vector, frame, stamp, reason", [
    ((0.05, -0.02, 0.01), "base_link", NOW, R.OK),
    ((math.nan, 0.0, 0.0), "base_link", NOW, "estimate_non_finite"),
    ((2.0, 0.0, 0.0), "base_link", NOW, "estimate_implausible"),  # 2 m/s: 40 rad/s of compensation
    ((1e6, 0.0, 0.0), "base_link", NOW, "estimate_implausible"),
    ((0.0, 0.0, 0.0), "odom", NOW, "estimate_frame"),
    ((0.0, 0.0, 0.0), "base_link", NOW - 10**9, "estimate_stamp_old"),
])
def test_estimate_judgement(vector, frame, stamp, reason):
    assert gate().judge_estimate(EstimateSample(stamp, frame, np.array(vector)), NOW).reason == reason


def test_estimates_as_large_as_case_2_passes():
    # Case 2, run 30, at its worst: f = (0.3, 0.45, 0.45) needs ~20.4 rad/s of compensation.
    assert gate().judge_estimate_value(np.array([0.3, -0.45, -0.45])).accepted


# -------------------------------------------------------------------- wheels
@pytest.mark.parametrize("names, velocity, reason", [
    (list(DEFAULT_WHEEL_JOINTS), [1.0, 2.0, 3.0, 4.0], R.OK),
    (list(DEFAULT_WHEEL_JOINTS) + [DEFAULT_WHEEL_JOINTS[0]], [1.0, 2.0, 3.0, 4.0, 9.0], R.WHEELS_JOINTS),
    (list(DEFAULT_WHEEL_JOINTS[:3]), [1.0, 2.0, 3.0], R.WHEELS_JOINTS),
    (list(DEFAULT_WHEEL_JOINTS), [1.0, 2.0, 3.0], R.WHEELS_JOINTS),
    (list(DEFAULT_WHEEL_JOINTS), [1.0, math.inf, 3.0, 4.0], "wheels_non_finite"),
    (list(DEFAULT_WHEEL_JOINTS), [1.0, 2.0, 3.0, 400.0], "wheels_implausible"),
])
def test_wheel_judgement(names, velocity, reason):
    v = gate().judge_wheels(WheelSample(NOW, names, velocity), DEFAULT_WHEEL_JOINTS, NOW)
    assert v.reason == reason


def test_wheels_are_matched_by_name_not_position():
    names = list(reversed(DEFAULT_WHEEL_JOINTS))
    v = gate().judge_wheels(WheelSample(NOW, names, [4.0, 3.0, 2.0, 1.0]), DEFAULT_WHEEL_JOINTS, NOW)
    np.testing.assert_allclose(v.value, [1.0, 2.0, 3.0, 4.0])


# ------------------------------------------------------------------- stepping
def test_observer_stepper_rule():
    s = ObserverStepper(StepperConfig(max_gap_s=1.0))
    assert s.step(0).reason == R.OBSERVER_FIRST_SAMPLE and s.step(0 + 0).restart is True  # equal: restart
    d = s.step(100 * MS)
    assert d.reason == R.OK and d.dt_s == pytest.approx(0.1)
    assert s.step(50 * MS).reason == R.OBSERVER_CLOCK_BACK  # back in time: restart once...
    assert s.step(150 * MS).reason == R.OK  # ...not at every later sample
    assert s.step(150 * MS + 2 * 10**9).reason == R.OBSERVER_GAP


def test_exact_stamp_sync_releases_complete_stamps_and_forgets_old_ones():
    sync = ExactStampSync(("odom", "reference"))
    assert sync.put("odom", 1, "o1") is None
    assert sync.put("odom", 2, "o2") is None
    assert sync.put("reference", 2, "r2") == {"odom": "o2", "reference": "r2"}
    assert sync.pending() == 0  # stamp 1 can never be answered: dropped
    assert sync.put("reference", 1, "late") is None and sync.pending() == 0


# --------------------------------------------------------------------- limits
def test_acceleration_limit_is_per_second_of_elapsed_time():
    limits = WheelLimits(max_wheel_speed_rad_s=20.0, max_wheel_acceleration_rad_s2=20.0)
    previous = np.zeros(4)
    for elapsed in (0.1, 0.02, 0.005):
        out = limit_wheel_command(np.full(4, 10.0), previous, limits, elapsed)
        assert np.max(np.abs(out.wheel_speeds - previous)) == pytest.approx(20.0 * elapsed)


def test_a_lowered_speed_limit_applies_at_the_next_command():
    fast = np.full(4, 20.0)
    out = limit_wheel_command(fast, fast, WheelLimits(max_wheel_speed_rad_s=5.0), 0.1)
    assert np.max(np.abs(out.wheel_speeds)) == pytest.approx(5.0)


def test_braking_ramps_at_the_acceleration_limit_or_stops_at_once():
    w = np.array([4.0, 2.0, 2.0, 4.0])
    ramp = brake_toward_zero(w, WheelLimits(max_wheel_acceleration_rad_s2=20.0), 0.05)
    np.testing.assert_allclose(ramp, w * (3.0 / 4.0))  # the whole vector scaled: direction kept
    assert np.all(brake_toward_zero(w, WheelLimits(stop_mode="immediate"), 0.05) == 0.0)
    assert np.all(brake_toward_zero(w, WheelLimits(), 1.0) == 0.0)
    steps, command = 0, w.copy()
    while np.any(command != 0.0):
        command = brake_toward_zero(command, WheelLimits(), 0.05)
        steps += 1
    assert steps == math.ceil(4.0 / (20.0 * 0.05))


def test_tracker_brakes_after_a_failed_solve_and_resumes():
    tracker = TrackingController(MpcConfig(), ROBOT, LIMITS)
    horizon = np.zeros((6, 6))
    horizon[:, 0], horizon[:, 3] = 0.1 * np.arange(6), 1.0
    for _ in range(5):
        out = tracker.step(np.zeros(3), horizon, None)
    moving = out.wheel_command.copy()
    assert out.reason == R.UNCOMPENSATED and np.max(np.abs(moving)) > 0.5
    bad = horizon.copy()
    bad[2, 5] = 1e200
    braked = tracker.step(np.zeros(3), bad, None)
    assert braked.reason == R.SOLVER_FAILED and braked.braking
    assert np.max(np.abs(moving - braked.wheel_command)) <= 20.0 * 0.1 + 1e-12
    assert np.max(np.abs(braked.wheel_command)) < np.max(np.abs(moving))
    assert tracker.step(np.zeros(3), horizon, np.zeros(3)).reason == R.OK


def test_repeated_samples_hold_the_command_at_most_the_odometry_timeout_then_brake_to_zero():
    tracker = TrackingController(MpcConfig(), ROBOT, LIMITS)
    horizon = np.zeros((6, 6))
    horizon[:, 0], horizon[:, 3] = 0.1 * np.arange(6), 1.0
    for _ in range(5):
        moving = tracker.step(np.zeros(3), horizon, None).wheel_command.copy()
    held = [tracker.repeat(0.1, 0.5, False) for _ in range(5)]  # 0.5 s of repeats: the command held
    assert all(h.reason == R.REPEATED_SAMPLE and np.array_equal(h.wheel_command, moving) for h in held)
    outs = [tracker.repeat(0.1, 0.5, False) for _ in range(60)]  # the sensor never delivers again
    assert outs[0].reason == R.ODOM_STALE and outs[0].braking
    assert np.all(outs[-1].wheel_command == 0.0)
    # A brake in progress goes on braking through repeats.
    tracker.step(np.zeros(3), horizon, None)
    for _ in range(5):
        moving = tracker.step(np.zeros(3), horizon, None).wheel_command.copy()
    braked = tracker.brake(0.1, R.REFERENCE_STALE).wheel_command.copy()
    again = tracker.repeat(0.1, 0.5, False)
    assert np.max(np.abs(again.wheel_command)) < np.max(np.abs(braked)) < np.max(np.abs(moving))


def test_every_reason_has_meaning_action_and_level():
    assert len(R.REASONS) > 40
    for code, info in R.REASONS.items():
        assert code == code.lower() and " " not in code
        assert info.meaning and info.action and info.level in ("ok", "warn", "error")
    table = R.markdown_table()
    assert table.count("\n") == len(R.REASONS) + 1


def test_every_observer_event_is_a_reason_code():
    from mwmr_control.observers import OBSERVER_EVENTS

    assert set(OBSERVER_EVENTS) <= set(R.REASONS)
