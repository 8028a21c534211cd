"""Compensation (eq. 45) and limits that keep direction and coupling."""

import numpy as np

from mwmr_control.compensation import WheelLimits, compensate, limit_wheel_command
from mwmr_control.model import MecanumParams, body_to_wheel_jacobian, coupling_residual, wheel_to_body_jacobian

P = MecanumParams()
JV = body_to_wheel_jacobian(P)


def test_compensation_cancels_a_known_disturbance_exactly():
    nominal = JV @ np.array([0.1, 0.0, 0.0])
    f = np.array([0.03, -0.02, 0.01])
    w = compensate(nominal, f, JV)
    # Plant: body twist = J_r w + f (eq. 16) -> the nominal twist.
    np.testing.assert_allclose(wheel_to_body_jacobian(P) @ w + f, [0.1, 0.0, 0.0], atol=1e-15)


def test_speed_limit_scales_all_wheels_and_keeps_direction_and_coupling():
    limits = WheelLimits(max_wheel_speed_rad_s=5.0, max_wheel_acceleration_rad_s2=1e6)
    wanted = JV @ np.array([0.4, 0.2, 0.3])
    out = limit_wheel_command(wanted, wanted, limits, 0.1)
    assert np.max(np.abs(out.wheel_speeds)) <= 5.0 + 1e-12
    assert out.speed_scale < 1.0
    jr = wheel_to_body_jacobian(P)
    twist_in, twist_out = jr @ wanted, jr @ out.wheel_speeds
    np.testing.assert_allclose(np.cross(twist_in, twist_out), 0.0, atol=1e-12)  # same direction
    assert abs(coupling_residual(out.wheel_speeds)) < 1e-12


def test_acceleration_limit_scales_the_change():
    limits = WheelLimits(max_wheel_speed_rad_s=100.0, max_wheel_acceleration_rad_s2=10.0)
    previous = JV @ np.array([0.1, 0.0, 0.0])
    wanted = JV @ np.array([0.1, 0.3, 0.2])
    out = limit_wheel_command(wanted, previous, limits, 0.1)
    assert np.max(np.abs(out.wheel_speeds - previous)) <= 1.0 + 1e-12
    assert abs(coupling_residual(out.wheel_speeds)) < 1e-12
    np.testing.assert_allclose(out.wheel_speeds - previous, out.acceleration_scale * (wanted - previous), atol=1e-12)
    assert 0.0 < out.acceleration_scale < 1.0


def test_within_limits_nothing_changes():
    limits = WheelLimits()
    w = JV @ np.array([0.05, 0.0, 0.0])
    out = limit_wheel_command(w, w * 0.99, limits, 0.1)
    np.testing.assert_array_equal(out.wheel_speeds, w)
    assert not out.limited
