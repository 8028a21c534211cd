"""Known answers of the Mecanum model (paper eqs. 3-19)."""

import numpy as np
import pytest

from mwmr_control.model import (
    COUPLING_DIRECTION,
    MecanumParams,
    NominalDynamics,
    body_to_wheel_jacobian,
    body_to_world,
    coupling_residual,
    inertia_matrix,
    project_to_feasible_wheels,
    rotation,
    wheel_to_body_jacobian,
    world_jacobian,
    world_jacobian_derivative,
    world_to_body,
)
from mwmr_control.validation import ConfigError

P = MecanumParams()


def test_jr_times_jv_is_identity():
    np.testing.assert_allclose(wheel_to_body_jacobian(P) @ body_to_wheel_jacobian(P), np.eye(3), atol=1e-14)


def test_jv_is_the_pseudo_inverse_of_jr():
    np.testing.assert_allclose(np.linalg.pinv(wheel_to_body_jacobian(P)), body_to_wheel_jacobian(P), atol=1e-12)


def test_coupling_direction_is_the_null_space_of_jr():
    np.testing.assert_allclose(wheel_to_body_jacobian(P) @ COUPLING_DIRECTION, 0.0, atol=1e-15)


@pytest.mark.parametrize("twist", [(0.1, 0.0, 0.0), (0.0, -0.2, 0.0), (0.0, 0.0, 0.5), (0.3, -0.1, 0.7)])
def test_wheel_speeds_from_jv_keep_the_coupling_constraint(twist):
    w = body_to_wheel_jacobian(P) @ np.array(twist)
    assert abs(coupling_residual(w)) < 1e-12


def test_closed_form_kinematics_pure_translation_and_rotation():
    r, lever = P.wheel_radius_m, P.lever_m
    # All wheels at 2 rad/s: v_x = r * 2, nothing else (paper case 1 first segment: 0.1 m/s).
    np.testing.assert_allclose(wheel_to_body_jacobian(P) @ np.full(4, 2.0), [2 * r, 0, 0], atol=1e-15)
    # (-w, w, w, -w): pure +y at r * w.
    np.testing.assert_allclose(wheel_to_body_jacobian(P) @ np.array([-2.0, 2, 2, -2]), [0, 2 * r, 0], atol=1e-15)
    # (-w, w, -w, w): pure rotation at r w / (l + L).
    np.testing.assert_allclose(wheel_to_body_jacobian(P) @ np.array([-1.0, 1, -1, 1]), [0, 0, r / lever], atol=1e-15)


@pytest.mark.parametrize("phi", [0.0, 0.3, -2.5, np.pi])
def test_world_jacobian_is_r_jv_rotation_transposed(phi):
    expected = P.wheel_radius_m * body_to_wheel_jacobian(P) @ rotation(phi).T
    np.testing.assert_allclose(world_jacobian(P, phi), expected, atol=1e-14)


def test_world_jacobian_derivative_matches_finite_difference():
    phi, phi_dot, h = 0.7, 0.4, 1e-6
    numeric = (world_jacobian(P, phi + h * phi_dot) - world_jacobian(P, phi - h * phi_dot)) / (2 * h)
    np.testing.assert_allclose(world_jacobian_derivative(P, phi, phi_dot), numeric, atol=1e-8)


def test_body_world_round_trip():
    twist = np.array([0.3, -0.2, 0.1])
    np.testing.assert_allclose(world_to_body(1.1, body_to_world(1.1, twist)), twist, atol=1e-15)
    np.testing.assert_allclose(body_to_world(np.pi / 2, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)


def test_inertia_matrix_is_the_hessian_of_the_kinetic_energy():
    m_mat = inertia_matrix(P)
    np.testing.assert_allclose(m_mat, m_mat.T, atol=1e-18)
    assert np.all(np.linalg.eigvalsh(m_mat) > 0)
    w = np.array([1.0, -0.5, 2.0, 0.3])
    vx, vy, om = wheel_to_body_jacobian(P) @ w
    energy = 0.5 * P.mass_kg * (vx**2 + vy**2) + 0.5 * P.yaw_inertia_kg_m2 * om**2 + 0.5 * P.wheel_inertia_kg_m2 * w @ w
    assert 0.5 * w @ m_mat @ w == pytest.approx(energy, rel=1e-12)
    # Entries of eq. (11) with B_j = J_z r^2 / (16 (L + l)^2).
    a_j = P.mass_kg * P.wheel_radius_m**2 / 8
    b_j = P.yaw_inertia_kg_m2 * P.wheel_radius_m**2 / (16 * P.lever_m**2)
    assert m_mat[0, 0] == pytest.approx(a_j + b_j + P.wheel_inertia_kg_m2, rel=1e-12)
    assert m_mat[0, 1] == pytest.approx(-b_j, rel=1e-12)
    assert m_mat[0, 3] == pytest.approx(a_j - b_j, rel=1e-12)
    assert m_mat[1, 3] == pytest.approx(b_j, rel=1e-12)


def test_discrete_model_equals_forward_euler_of_eq_15():
    dyn = NominalDynamics(P)
    for phi, phi_dot in ((0.0, 0.0), (0.4, 0.9), (-2.0, -0.3)):
        a, b = dyn.continuous(phi, phi_dot)
        g, h = dyn.discrete(phi, phi_dot, 0.1, semi_implicit=False)
        np.testing.assert_allclose(g, np.eye(6) + 0.1 * a, atol=1e-14)
        np.testing.assert_allclose(h, 0.1 * b, atol=1e-14)


def test_semi_implicit_position_uses_the_new_velocity():
    dyn = NominalDynamics(P)
    g, h = dyn.discrete(0.3, 0.2, 0.1, semi_implicit=True)
    np.testing.assert_allclose(g[0:3], np.hstack([np.eye(3), 0.1 * g[3:6, 3:6]]), atol=1e-15)
    np.testing.assert_allclose(h[0:3], 0.1 * h[3:6], atol=1e-15)


def test_nominal_dynamics_reproduce_the_kinematics_of_integrated_wheel_speeds():
    """With D_theta = 0, eq. (12) says x_ddot = D J_r M^-1 tau: the same as integrating w."""
    params = P.with_changes(viscous_friction_n_m_s=0.0)
    dyn = NominalDynamics(params)
    tau = np.array([0.1, -0.05, 0.02, 0.03])
    _, b = dyn.continuous(0.5, 0.0)
    expected = body_to_world(0.5, wheel_to_body_jacobian(params) @ np.linalg.solve(inertia_matrix(params), tau))
    np.testing.assert_allclose(b[3:] @ tau, expected, atol=1e-12)


def test_projection_removes_only_the_coupling_component():
    w = np.array([1.0, 2.0, 3.0, -4.0])
    p = project_to_feasible_wheels(w)
    assert abs(coupling_residual(p)) < 1e-14
    np.testing.assert_allclose(wheel_to_body_jacobian(P) @ p, wheel_to_body_jacobian(P) @ w, atol=1e-14)


def test_invalid_parameter_names_field_value_and_range():
    with pytest.raises(ConfigError, match=r"wheel_radius_m = -0.05 is invalid: allowed \(0, 1\]"):
        MecanumParams(wheel_radius_m=-0.05)
    with pytest.raises(ConfigError, match="mass_kg = nan"):
        MecanumParams(mass_kg=float("nan"))
