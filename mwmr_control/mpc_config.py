"""The MPC's tuning: one schema, importable without the solver (nodes and tools read it at start-up).

Kept apart from :mod:`mwmr_control.mpc` so that a node that only declares the
MPC's parameters (every node's schema lists them) does not import OSQP and
SciPy: ~0.15-0.3 s of start-up per process on the reference machine.
"""

from __future__ import annotations

from dataclasses import dataclass

from mwmr_control.schema import param, validate_fields
from mwmr_control.validation import ConfigError, require_int_range

STATE_WEIGHT_UNITS = "1/m^2, 1/m^2, 1/rad^2, s^2/m^2, s^2/m^2, s^2/rad^2"


@dataclass(frozen=True)
class MpcConfig:
    """MPC tuning (paper §6.1 and eq. 51 by default).

    Horizons, sample time and discretisation fix the QP's structure and are
    read-only on a node; weights and bounds may change live (the problem is
    rebuilt). ``P`` is printed as a 6-entry identity in the paper; it acts on
    four wheel-torque increments, so it is ``I_4`` here.
    """

    sample_time_s: float = param(0.1, "control period T (paper: 0.1)", "s", lower=0.0, upper=10.0,
                                 lower_open=True, read_only=True)
    prediction_horizon: int = param(5, "prediction horizon Np (paper: 5)", "samples", lower=1, upper=200,
                                    read_only=True)
    control_horizon: int = param(2, "control horizon Nc, 1 <= Nc <= Np; increments beyond it are 0 (paper: 2)",
                                 "samples", lower=1, upper=200, read_only=True)
    state_weights: tuple[float, ...] = param(
        (100.0, 100.0, 100.0, 50.0, 50.0, 50.0),
        "diagonal of Q for (x, y, phi, x_dot, y_dot, phi_dot) in odom axes (paper: 100, 100, 100, 50, 50, 50)",
        STATE_WEIGHT_UNITS, lower=0.0, upper=1e9, length=6)
    input_rate_weights: tuple[float, ...] = param(
        (1.0, 1.0, 1.0, 1.0), "diagonal of P per wheel-torque increment (paper: identity)", "1/(N m)^2",
        lower=0.0, upper=1e9, lower_open=True, length=4)
    torque_min_n_m: tuple[float, ...] = param((-6.0, -6.0, -6.0, -6.0), "lower bounds on the wheel torques u "
                                              "(eq. 51: -6)", "N m", lower=-1e6, upper=1e6, length=4)
    torque_max_n_m: tuple[float, ...] = param((6.0, 6.0, 6.0, 6.0), "upper bounds on the wheel torques u "
                                              "(eq. 51: 6)", "N m", lower=-1e6, upper=1e6, length=4)
    torque_rate_min_n_m: tuple[float, ...] = param(
        (-0.5, -0.5, -0.5, -0.5), "lower bounds on the torque increment du per sample (eq. 51: -0.5)",
        "N m/sample", lower=-1e6, upper=0.0, length=4)
    torque_rate_max_n_m: tuple[float, ...] = param(
        (0.5, 0.5, 0.5, 0.5), "upper bounds on the torque increment du per sample (eq. 51: 0.5)",
        "N m/sample", lower=0.0, upper=1e6, length=4)
    state_min: tuple[float, ...] | None = param(
        None, "optional lower bounds on the predicted states (x, y, phi, x_dot, y_dot, phi_dot) in odom axes; "
        "unset: no state constraints (the Z rows of eq. 30 drop out)", "m, m, rad, m/s, m/s, rad/s",
        lower=-1e9, upper=1e9, length=6, read_only=True, kind="float_list")
    state_max: tuple[float, ...] | None = param(
        None, "optional upper bounds on the predicted states; set both or neither", "m, m, rad, m/s, m/s, rad/s",
        lower=-1e9, upper=1e9, length=6, read_only=True, kind="float_list")
    semi_implicit: bool = param(True, "semi-implicit Euler prediction, consistent with eq. (45); false: eq. (19) "
                                "forward Euler as printed", read_only=True)
    osqp_eps_abs: float = param(1e-7, "OSQP absolute tolerance", lower=0.0, upper=1.0, lower_open=True)
    osqp_eps_rel: float = param(1e-7, "OSQP relative tolerance", lower=0.0, upper=1.0)
    osqp_max_iter: int = param(4000, "OSQP iteration cap per solve", "iterations", lower=1, upper=1_000_000)
    osqp_time_limit_s: float = param(0.0, "OSQP wall-time cap per solve; 0 = none", "s", lower=0.0, upper=10.0)

    def __post_init__(self) -> None:
        validate_fields(self)
        require_int_range("control_horizon", self.control_horizon, 1, self.prediction_horizon)
        for lo_name, hi_name in (("torque_min_n_m", "torque_max_n_m"), ("torque_rate_min_n_m", "torque_rate_max_n_m"),
                                 ("state_min", "state_max")):
            lo, hi = getattr(self, lo_name), getattr(self, hi_name)
            if (lo is None) != (hi is None):
                raise ConfigError(f"{lo_name} and {hi_name} are invalid: allowed both set or both unset")
            for i, (a, b) in enumerate(zip(lo or (), hi or ())):
                if a > b:
                    raise ConfigError(f"{lo_name}[{i}] = {a!r} is invalid: allowed at most {hi_name}[{i}] = {b!r}")
