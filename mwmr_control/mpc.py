"""Model predictive controller on the nominal dynamics (paper eqs. 18-31).

The decision vector is the stacked input increment
``du = (du_0, ..., du_{Nc-1})`` of length ``4 Nc`` [N m per sample]
(eq. 21). Inputs beyond the control horizon are held: ``du_j = 0`` for
``j >= Nc``. The QP (eq. 29) is

    minimise   1/2 du^T (2 (Z^T Q Z + P)) du + (2 Z^T Q (x_free - r))^T du
    subject to u_min - U_{k-1} <= E du <= u_max - U_{k-1}      (eq. 27 row 2)
               du_min          <=   du <= du_max              (eq. 27 row 3)
               x_min - x_free  <= Z du <= x_max - x_free      (optional, row 1)

with ``x_free = M_k x_k + N_k u_{k-1}`` the free response of eq. (24) (plus
the affine Coulomb-friction drift when it is modelled). Reading eq. (31):
its third block of ``h`` is ``u_max - U_{k-1}`` (DESIGN.md §4).

OSQP is set up once; each step updates ``P`` values, ``q``, the bounds and,
with state bounds, the ``Z`` block of ``A``, and warm-starts from the shifted
previous solution. The solver status is checked every step. A failed solve
is reported (``solved`` False) and the problem is rebuilt from scratch at
the next step, never reused: a workspace that once held bad data cannot
poison later steps. The tracker then brakes the wheels (it never holds a
torque that would integrate into a runaway).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sparse

from mwmr_control.model import MecanumParams, NominalDynamics
from mwmr_control.frames import wrap_angle
from mwmr_control.schema import param, validate_fields
from mwmr_control.validation import ConfigError, require_int_range

STATE_SIZE = 6
INPUT_SIZE = 4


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


@dataclass
class MpcResult:
    """Outcome of one MPC step.

    Attributes
    ----------
    torque : numpy.ndarray, shape (4,)
        ``u_k`` [N m] to apply now.
    torque_rate : numpy.ndarray, shape (4,)
        ``du_k = u_k - u_{k-1}`` [N m].
    status : str
        OSQP's status text, or ``"fallback: <reason>"``.
    solved : bool
        True when OSQP returned a solution that was used.
    solve_time_s : float
        OSQP's own solve time (``info.solve_time``) [s].
    step_time_s : float
        Wall time of the whole MPC step including matrix construction [s].
    iterations : int
        OSQP iterations.
    predicted_states : numpy.ndarray, shape (Np, 6)
        Predicted ``x_{k+1..k+Np}`` under the applied plan.
    """

    torque: np.ndarray
    torque_rate: np.ndarray
    status: str
    solved: bool
    solve_time_s: float
    step_time_s: float
    iterations: int
    predicted_states: np.ndarray = field(repr=False)


class _DensePattern:
    """Fixed dense sparsity pattern for a CSC matrix, so OSQP values can be
    updated in place (OSQP requires the pattern to stay the same)."""

    def __init__(self, mask: np.ndarray) -> None:
        self.mask_t = mask.T.copy()
        rows, cols = np.nonzero(mask)
        order = np.lexsort((rows, cols))
        self.rows, self.cols = rows[order], cols[order]
        self.shape = mask.shape

    def csc(self, dense: np.ndarray) -> sparse.csc_matrix:
        data = self.values(dense)
        mat = sparse.csc_matrix((data, (self.rows, self.cols)), shape=self.shape)
        # csc_matrix drops nothing here, but sums duplicates; keep explicit zeros
        mat.sort_indices()
        return mat

    def values(self, dense: np.ndarray) -> np.ndarray:
        return dense.T[self.mask_t]


class ModelPredictiveController:
    """Condensed ``du`` MPC with OSQP (eqs. 18-31).

    Parameters
    ----------
    config : MpcConfig
    params : MecanumParams
        Nominal robot parameters used for prediction.
    """

    def __init__(self, config: MpcConfig, params: MecanumParams) -> None:
        self.config = config
        self.params = params
        self.dynamics = NominalDynamics(params)
        np_, nc = config.prediction_horizon, config.control_horizon
        self._np, self._nc = np_, nc
        self._n_var = INPUT_SIZE * nc
        self._q_bar = np.tile(np.asarray(config.state_weights), np_)
        self._p_bar = np.tile(np.asarray(config.input_rate_weights), nc)
        # Lower-block-triangular ones matrix E of eq. (28): u_{k+j} = u_{k-1} + sum_{i<=j} du_i.
        self._e_bar = np.kron(np.tril(np.ones((nc, nc))), np.eye(INPUT_SIZE))
        self._u_lo = np.tile(np.asarray(config.torque_min_n_m), nc)
        self._u_hi = np.tile(np.asarray(config.torque_max_n_m), nc)
        self._du_lo = np.tile(np.asarray(config.torque_rate_min_n_m), nc)
        self._du_hi = np.tile(np.asarray(config.torque_rate_max_n_m), nc)
        self._state_bounds = config.state_min is not None
        self._p_pattern = _DensePattern(np.triu(np.ones((self._n_var, self._n_var), dtype=bool)))
        n_con = 2 * self._n_var + (STATE_SIZE * np_ if self._state_bounds else 0)
        self._a_pattern = _DensePattern(np.ones((n_con, self._n_var), dtype=bool))
        self._a_dense = np.zeros((n_con, self._n_var))
        self._a_dense[: self._n_var] = self._e_bar
        self._a_dense[self._n_var : 2 * self._n_var] = np.eye(self._n_var)
        self._diag = np.diag_indices(self._n_var)
        self._solver: osqp.OSQP | None = None
        self.previous_torque = np.zeros(INPUT_SIZE)
        self._previous_plan: np.ndarray | None = None
        self.failures = 0

    # ------------------------------------------------------------------ setup
    def reset(self, torque: np.ndarray | None = None) -> None:
        """Forget the previous input and plan (``u_{k-1} = torque`` or 0)."""
        self.previous_torque = np.zeros(INPUT_SIZE) if torque is None else np.asarray(torque, float).copy()
        self._previous_plan = None

    def _setup_solver(self, p_dense: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        c = self.config
        settings = dict(
            verbose=False,
            polishing=False,  # OSQP prints polish notes even when not verbose; eps are tight instead
            warm_starting=True,
            eps_abs=c.osqp_eps_abs,
            eps_rel=c.osqp_eps_rel,
            max_iter=c.osqp_max_iter,
            check_termination=5,
        )
        if c.osqp_time_limit_s > 0.0:
            settings["time_limit"] = c.osqp_time_limit_s
        self._solver = osqp.OSQP()
        self._solver.setup(
            self._p_pattern.csc(np.triu(p_dense)), q, self._a_pattern.csc(self._a_dense), lower, upper, **settings
        )

    # ------------------------------------------------------------ prediction
    def prediction_matrices(
        self, state: np.ndarray, reference: np.ndarray, wheel_speeds: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Free response and input-increment sensitivity of eq. (24).

        ``G_j, H_j`` are evaluated at the measured heading for ``j = 0`` and at
        the reference heading and yaw rate for ``j >= 1`` (the linearisation
        points along the horizon).

        Parameters
        ----------
        state : numpy.ndarray, shape (6,)
            ``x_k`` (world frame).
        reference : numpy.ndarray, shape (Np + 1, 6)
            Reference states at ``t_k .. t_k + Np T``.
        wheel_speeds : numpy.ndarray, shape (4,), optional
            Current nominal wheel speeds [rad/s], for the Coulomb drift.

        Returns
        -------
        x_free : numpy.ndarray, shape (6 Np,)
            ``M_k x_k + N_k u_{k-1}`` (+ drift).
        z : numpy.ndarray, shape (6 Np, 4 Nc)
            ``Z_k``.
        """
        np_, t = self._np, self.config.sample_time_s
        dyn = self.dynamics
        semi = self.config.semi_implicit
        x_free = np.empty(STATE_SIZE * np_)
        z = np.zeros((STATE_SIZE * np_, self._n_var))
        state = np.asarray(state, float)
        pos, vel = state[:3].copy(), state[3:].copy()
        sens_p = np.zeros((3, self._n_var))
        sens_v = np.zeros((3, self._n_var))
        u_prev = self.previous_torque
        coulomb = self.params.static_friction_n_m > 0.0 and wheel_speeds is not None
        # G_j = [[I, T G22], [0, G22]] (semi-implicit) with G22 = I - T (phi_dot S + D_theta C)
        # and H_j = [[T H2], [H2]] with H2 = T D(phi) J_r M^-1 (see NominalDynamics.discrete).
        # Linearisation points: the measured state for j = 0, the reference for j >= 1.
        phis = np.concatenate([[state[2]], reference[1:np_, 2]])
        phi_dots = np.concatenate([[state[5]], reference[1:np_, 5]])
        g22s, h2s = dyn.velocity_blocks(phis, phi_dots, t)
        h2u = h2s @ u_prev
        for j in range(np_):
            g22, h2 = g22s[j], h2s[j]
            vel_next = g22 @ vel + h2u[j]
            if coulomb:
                vel_next = vel_next + dyn.static_friction_drift(phis[j], wheel_speeds, t)[3:]
            sens_v_next = g22 @ sens_v
            width = INPUT_SIZE * (min(j, self._nc - 1) + 1)
            sens_v_next[:, :width].reshape(3, -1, INPUT_SIZE)[...] += h2[:, None, :]
            if semi:
                pos = pos + t * vel_next
                sens_p = sens_p + t * sens_v_next
            else:
                pos = pos + t * vel
                sens_p = sens_p + t * sens_v
            vel, sens_v = vel_next, sens_v_next
            row = STATE_SIZE * j
            x_free[row : row + 3] = pos
            x_free[row + 3 : row + 6] = vel
            z[row : row + 3] = sens_p
            z[row + 3 : row + 6] = sens_v
        return x_free, z

    # ------------------------------------------------------------------ step
    def step(
        self, state: np.ndarray, reference: np.ndarray, wheel_speeds: np.ndarray | None = None
    ) -> MpcResult:
        """Solve the QP for ``x_k`` and a reference horizon; return ``u_k``.

        Parameters
        ----------
        state : numpy.ndarray, shape (6,)
            ``(x, y, phi, x_dot, y_dot, phi_dot)`` in the world frame.
        reference : numpy.ndarray, shape (Np + 1, 6)
            Reference states at ``t_k .. t_k + Np T``.
        wheel_speeds : numpy.ndarray, shape (4,), optional
            Nominal wheel speeds [rad/s] (only used by the Coulomb term).
        """
        started = time.perf_counter()
        np_ = self._np
        state = np.asarray(state, dtype=float)
        reference = np.asarray(reference, dtype=float)
        if state.shape != (STATE_SIZE,) or reference.shape != (np_ + 1, STATE_SIZE):
            raise ValueError(
                f"state must have shape (6,) and reference ({np_ + 1}, 6); got {state.shape} and {reference.shape}"
            )
        if not (np.all(np.isfinite(state)) and np.all(np.isfinite(reference))):
            return self._fallback("fallback: non-finite state or reference", started, state)
        # Heading of the reference unwrapped next to the measured heading, so
        # that a +pi/-pi crossing is a small error, not 2 pi.
        ref = reference[1:].copy()
        ref[:, 2] = state[2] + wrap_angle(ref[:, 2] - state[2])
        with np.errstate(all="ignore"):  # absurd finite inputs overflow here; caught just below
            x_free, z = self.prediction_matrices(state, reference, wheel_speeds)
            qz = z * self._q_bar[:, None]
            p_dense = 2.0 * (z.T @ qz)
            p_dense[self._diag] += 2.0 * self._p_bar
            q = 2.0 * qz.T @ (x_free - ref.reshape(-1))
        if not (np.all(np.isfinite(p_dense)) and np.all(np.isfinite(q))):
            # Never hand OSQP non-finite data: it would keep the broken factorisation.
            return self._fallback("fallback: non-finite QP data", started, state)
        u_stack = np.tile(self.previous_torque, self._nc)
        lower = [self._u_lo - u_stack, self._du_lo]
        upper = [self._u_hi - u_stack, self._du_hi]
        if self._state_bounds:
            lower.append(np.tile(self.config.state_min, np_) - x_free)
            upper.append(np.tile(self.config.state_max, np_) - x_free)
            self._a_dense[2 * self._n_var :] = z
        lower_v, upper_v = np.concatenate(lower), np.concatenate(upper)
        if self._solver is None:
            self._setup_solver(p_dense, q, lower_v, upper_v)
        else:
            # The pattern is the upper triangle, so values() reads only those entries.
            update = dict(Px=self._p_pattern.values(p_dense), q=q, l=lower_v, u=upper_v)
            if self._state_bounds:
                update["Ax"] = self._a_pattern.values(self._a_dense)
            self._solver.update(**update)
            if self._previous_plan is not None:
                shifted = np.concatenate([self._previous_plan[INPUT_SIZE:], np.zeros(INPUT_SIZE)])
                self._solver.warm_start(x=shifted)
        result = self._solver.solve(raise_error=False)
        info = result.info
        if info.status_val != osqp.SolverStatus.OSQP_SOLVED or result.x is None or not np.all(np.isfinite(result.x)):
            self.failures += 1
            return self._fallback(f"fallback: osqp {info.status}", started, state, info)
        plan = np.asarray(result.x, dtype=float)
        # OSQP satisfies bounds to eps; clip so the applied input never leaves them.
        du = np.clip(plan[:INPUT_SIZE], self._du_lo[:INPUT_SIZE], self._du_hi[:INPUT_SIZE])
        torque = np.clip(self.previous_torque + du, self._u_lo[:INPUT_SIZE], self._u_hi[:INPUT_SIZE])
        du = torque - self.previous_torque
        self._previous_plan = plan
        self.previous_torque = torque
        predicted = (x_free + z @ plan).reshape(np_, STATE_SIZE)
        return MpcResult(
            torque=torque,
            torque_rate=du,
            status=str(info.status),
            solved=True,
            solve_time_s=float(info.solve_time),
            step_time_s=time.perf_counter() - started,
            iterations=int(info.iter),
            predicted_states=predicted,
        )

    def _fallback(self, reason: str, started: float, state: np.ndarray, info: object | None = None) -> MpcResult:
        """No usable solution: forget the workspace (rebuilt next step), the plan and the torque."""
        self._solver = None
        self.reset()
        return MpcResult(
            torque=np.zeros(INPUT_SIZE),
            torque_rate=np.zeros(INPUT_SIZE),
            status=reason,
            solved=False,
            solve_time_s=float(getattr(info, "solve_time", 0.0)) if info is not None else 0.0,
            step_time_s=time.perf_counter() - started,
            iterations=int(getattr(info, "iter", 0)) if info is not None else 0,
            predicted_states=np.full((self._np, STATE_SIZE), np.nan),
        )

