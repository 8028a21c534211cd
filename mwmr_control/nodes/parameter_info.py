"""Descriptions (with units), ranges and read-only flags of every node parameter.

The ranges mirror the config dataclasses' checks; the dataclasses remain the
final word (they validate every value, whatever its source).
"""

from __future__ import annotations

from mwmr_control.nodes.params import Info

ROBOT = {
    "wheel_radius_m": Info("wheel radius r [m] (paper: 0.05)", 1e-6, 1.0, read_only=True),
    "half_length_m": Info("half wheelbase L, centre to axle line along x [m] (paper: 0.35)", 1e-6, 10.0, True),
    "half_width_m": Info("half track l, centre to wheel along y [m] (paper: 0.25)", 1e-6, 10.0, True),
    "mass_kg": Info("total mass m [kg] (our choice: 20)", 1e-6, 1e5, True),
    "yaw_inertia_kg_m2": Info("yaw inertia J_z [kg m^2] (our choice: 1.23)", 1e-9, 1e5, True),
    "wheel_inertia_kg_m2": Info("wheel inertia J_w [kg m^2] (our choice: 6.25e-4)", 1e-12, 1e3, True),
    "viscous_friction_n_m_s": Info("wheel viscous friction D_theta [N m s/rad] (our choice: 0.01)", 0.0, 1e3, True),
    "static_friction_n_m": Info("wheel Coulomb friction f [N m] (default 0)", 0.0, 1e3, True),
}

MPC = {
    "sample_time_s": Info("control period T [s]; structure, fixed at start", 1e-4, 10.0, read_only=True),
    "prediction_horizon": Info("prediction horizon Np [samples]", 1, 200, read_only=True),
    "control_horizon": Info("control horizon Nc [samples], 1 <= Nc <= Np", 1, 200, read_only=True),
    "state_weights": Info("diagonal of Q for (x, y, phi [1/m^2, 1/rad^2], x_dot, y_dot, phi_dot [s^2/m^2, s^2/rad^2])"),
    "input_rate_weights": Info("diagonal of P per wheel torque increment [1/(N m)^2]"),
    "torque_min_n_m": Info("lower bounds on the wheel torques u [N m] (eq. 51: -6)"),
    "torque_max_n_m": Info("upper bounds on the wheel torques u [N m] (eq. 51: 6)"),
    "torque_rate_min_n_m": Info("lower bounds on du per sample [N m] (eq. 51: -0.5)"),
    "torque_rate_max_n_m": Info("upper bounds on du per sample [N m] (eq. 51: 0.5)"),
    "semi_implicit": Info("semi-implicit Euler prediction (matches eq. 45); false = eq. (19) forward Euler", read_only=True),
    "osqp_eps_abs": Info("OSQP absolute tolerance", 1e-12, 1.0),
    "osqp_eps_rel": Info("OSQP relative tolerance", 0.0, 1.0),
    "osqp_max_iter": Info("OSQP iteration cap", 1, 1_000_000),
    "osqp_time_limit_s": Info("OSQP time cap per solve [s]; 0 = none", 0.0, 10.0),
}

LIMITS = {
    "max_wheel_speed_rad_s": Info("largest commanded |wheel speed| [rad/s]; all wheels scaled together", 1e-6, 1e4),
    "max_wheel_acceleration_rad_s2": Info("largest |wheel speed change| / T [rad/s^2]; change scaled", 1e-6, 1e6),
}

OBSERVERS = {
    "avpsmo": {
        "xi": Info("adaptation rates of K1 per axis (x, y, phi) (eq. 37; paper 0.2)"),
        "varsigma": Info("adaptation rates of K2 per axis (eq. 37; paper 0.1 / 0.2)"),
        "kappa": Info("adaptation rates of K3 per axis (eq. 37; paper 0.2)"),
        "sigma": Info("adaptation rates of K4 per axis (eq. 37; paper 0.1)"),
        "eta1": Info("variable-power constant eta1 > 1 (eq. 36)", 1.0, 10.0),
        "eta2": Info("variable-power constant 0 < eta2 < 1 (eq. 36)", 0.0, 1.0),
        "eta3": Info("variable-power constant eta3 > 1 (eq. 36)", 1.0, 10.0),
        "delta": Info("exponent delta in tanh(|s|^delta) (paper: -> infinity)", 1.0, 1000.0),
        "boundary_layer": Info("boundary-layer thickness chi [m or rad]", 1e-9, 1e3),
        "k1_initial": Info("K1(0) per axis [1/s]"),
        "k2_initial": Info("K2(0) per axis [m/s or rad/s]"),
        "k3_initial": Info("K3(0) per axis"),
        "k4_initial": Info("K4(0) per axis"),
    },
    "dpsmo": {
        "k1": Info("K1 per axis [1/s]"), "k2": Info("K2 per axis"), "k3": Info("K3 per axis"),
        "k4": Info("K4 per axis"),
        "epsilon1": Info("power epsilon1", 1e-9, 10.0), "epsilon2": Info("power epsilon2", 1e-9, 10.0),
        "boundary_layer": Info("boundary-layer thickness chi", 1e-9, 1e3),
    },
    "smdo": {
        "k1": Info("K1 per axis [1/s]"), "k2": Info("K2 per axis"),
        "boundary_layer": Info("boundary-layer thickness chi", 1e-9, 1e3),
    },
    "atsmdo": {
        "k1": Info("K1 per axis"), "k2": Info("K2 per axis"), "k3": Info("K3 per axis"), "k4": Info("K4 per axis"),
        "m": Info("terminal power numerator m (n < m <= 2n)", 1, 200, read_only=True),
        "n": Info("terminal power denominator n", 1, 100, read_only=True),
        "rho": Info("adaptation rate rho", 0.0, 100.0),
        "boundary_layer": Info("boundary-layer thickness chi", 1e-9, 1e3),
    },
    "neso": {
        "epsilon": Info("NESO epsilon, 0 < epsilon < 1 (gain 1/epsilon)", 1e-9, 1.0),
        "g_function": Info("odd function g: linear or fal", read_only=True),
        "fal_alpha": Info("fal power alpha", 1e-9, 1.0),
        "fal_delta": Info("fal linear-zone width", 1e-9, 1e3),
    },
    "none": {},
}

PLANT = {
    "rk4_substeps": Info("RK4 sub-steps per sample", 1, 1000, read_only=True),
    "wheel_radius_scale": Info("true / nominal wheel radius (model mismatch)", 0.5, 2.0, read_only=True),
    "half_length_scale": Info("true / nominal L", 0.5, 2.0, read_only=True),
    "half_width_scale": Info("true / nominal l", 0.5, 2.0, read_only=True),
    "odom_position_noise_std_m": Info("odometry position noise std [m]", 0.0, 1.0, read_only=True),
    "odom_yaw_noise_std_rad": Info("odometry yaw noise std [rad]", 0.0, 1.0, read_only=True),
    "wheel_lag_time_constant_s": Info("first-order wheel lag [s]; 0 = none", 0.0, 10.0, read_only=True),
    "seed": Info("noise seed", 0, 2**31 - 1, read_only=True),
}
