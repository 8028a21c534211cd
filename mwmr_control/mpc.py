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

Per-step cost (the control loop runs this at 10 Hz, the case-2 Monte Carlo
288 000 times; OSQP's own solve is ~10 us of it). ``P`` and ``q`` are not
built from an explicit ``Z``: the prediction is a complex scalar recurrence
(:meth:`NominalDynamics.planar_step`, :meth:`ModelPredictiveController._roll`)
whose ``Np x Nc`` sensitivities and free response are reduced, by one small
weighted Gram matrix, to every entry of ``P`` and ``q`` through a linear map
fixed at construction (:class:`GramMap`, derivation there). ``Z`` and
``x_free`` are still built, by the same recurrence, when state bounds need
them, for horizons too long for the map, for :meth:`prediction_matrices`
and, on first access only, for :attr:`MpcResult.predicted_states`. ``A``
stores only the nonzeros of its constant rows. The per-step OSQP calls go to
the extension object behind ``osqp.OSQP`` when it is there (see
:class:`ExtensionCalls`; same data in the same order, so the same iterates);
the rest is Python floats and preallocated arrays.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import osqp

from mwmr_control.frames import wrap_angle
from mwmr_control.model import MecanumParams, NominalDynamics
from mwmr_control.mpc_config import MpcConfig
from mwmr_control.osqp_calls import OSQP_INFTY, OSQP_SOLVED, ExtensionCalls, FixedPattern, SolverCalls, solver_calls
from mwmr_control.qp_gram import GramMap

STATE_SIZE = 6
INPUT_SIZE = 4

#: Largest Gram-to-QP map (entries of :class:`GramMap`) built; beyond it (long control
#: horizons, where the map grows as Nc^4) P and q come from an explicit Z.
GRAM_MAP_MAX_ENTRIES = 250_000
#: Largest sum of |recurrence values| the Gram path takes: its squares times any weight
#: (<= 1e9) and horizon stay far from overflow (1e308). Larger ones use the explicit path.
_FAST_PATH_MAGNITUDE = 1e100
_TWO_PI = 2.0 * math.pi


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
    prediction : callable, optional
        Computes :attr:`predicted_states`; called on first access only (the
        control loop never reads them, so they cost nothing per step).
    """

    torque: np.ndarray
    torque_rate: np.ndarray
    status: str
    solved: bool
    solve_time_s: float
    step_time_s: float
    iterations: int
    prediction: Callable[[], np.ndarray] | None = field(default=None, repr=False, compare=False)

    @property
    def predicted_states(self) -> np.ndarray:
        """Predicted ``x_{k+1..k+Np}`` (Np, 6) under the applied plan (NaN after a fallback)."""
        cached = self.__dict__.get("_predicted_states")
        if cached is None:
            cached = self.__dict__["_predicted_states"] = self.prediction()
        return cached


def _all_finite(values: list[float], array: np.ndarray, rows: list[list[float]]) -> bool:
    """All of ``values`` and of ``array`` (whose ``tolist()`` is ``rows``) finite.

    inf and NaN propagate through a sum, so one sum screens them; only when
    it is not finite (a non-finite entry, or finite ones overflowing) are the
    entries checked one by one.
    """
    if math.isfinite(sum(values) + sum(map(sum, rows))):
        return True
    return all(map(math.isfinite, values)) and bool(np.isfinite(array).all())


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
        self._t = config.sample_time_s
        self._semi = config.semi_implicit
        self._coulomb = params.static_friction_n_m > 0.0
        self._q_bar = np.tile(np.asarray(config.state_weights), np_)
        self._p_bar = np.tile(np.asarray(config.input_rate_weights), nc)
        # Lower-block-triangular ones matrix E of eq. (28): u_{k+j} = u_{k-1} + sum_{i<=j} du_i.
        self._e_bar = np.kron(np.tril(np.ones((nc, nc))), np.eye(INPUT_SIZE))
        self._u_lo = np.tile(np.asarray(config.torque_min_n_m), nc)
        self._u_hi = np.tile(np.asarray(config.torque_max_n_m), nc)
        self._du_lo = np.tile(np.asarray(config.torque_rate_min_n_m), nc)
        self._du_hi = np.tile(np.asarray(config.torque_rate_max_n_m), nc)
        self._state_bounds = config.state_min is not None
        self._p_pattern = FixedPattern(np.triu(np.ones((self._n_var, self._n_var), dtype=bool)))
        n_con = 2 * self._n_var + (STATE_SIZE * np_ if self._state_bounds else 0)
        self._a_dense = np.zeros((n_con, self._n_var))
        self._a_dense[: self._n_var] = self._e_bar
        self._a_dense[self._n_var : 2 * self._n_var] = np.eye(self._n_var)
        # A's pattern: the nonzeros of E and I (fixed), every entry of the Z rows (their values
        # change). Explicit zeros in E would only make OSQP's scaling and factorisation work
        # on entries that are always 0.
        mask = self._a_dense != 0.0
        mask[2 * self._n_var :] = True
        self._a_pattern = FixedPattern(mask)
        self._diag = np.diag_indices(self._n_var)
        self._solver: osqp.OSQP | None = None
        self._calls: SolverCalls | None = None
        self.previous_torque = np.zeros(INPUT_SIZE)
        self.failures = 0
        self._init_prediction()
        self._init_buffers(n_con)

    # ------------------------------------------------------------------ setup
    def _init_prediction(self) -> None:
        """Constants of the complex recurrence (:meth:`_roll`) and, if small enough, the Gram map."""
        step = self.dynamics.planar_step(self._t)
        self._alpha, self._yaw_decay = step.planar_decay, step.yaw_decay
        self._planar_gain, self._yaw_gain = step.planar_gain, step.yaw_gain
        self._b = np.array(step.planar_gain)
        self._k_yaw = np.array(step.yaw_gain)
        self._yaw_rate_sens, self._yaw_sens = self._yaw_sensitivities()
        side = 2 * (self._nc + 1)
        n_values = self._n_var * (self._n_var + 1) // 2
        size = (n_values + self._n_var) * (2 * side * side + 2 * self._np + 1)
        self._gram: GramMap | None = None
        if not self._state_bounds and size <= GRAM_MAP_MAX_ENTRIES:
            k0 = self._t * self.dynamics.jr_minv
            self._gram = GramMap(k0, self._yaw_rate_sens, self._yaw_sens, self.config.state_weights, self._p_bar,
                                  self._p_pattern.rows, self._p_pattern.cols)
            # With sane parameters the screen in _qp_data already guarantees finite P and q.
            self._check_fast_values = not self._gram.bounds_output(_FAST_PATH_MAGNITUDE)

    def _yaw_sensitivities(self) -> tuple[np.ndarray, np.ndarray]:
        """``r``, ``rho`` (Np, Nc): yaw rate and heading of ``x_{k+1+j}`` per unit ``K0[2] du_i``.

        The yaw row of the prediction is linear time-invariant
        (``omega' = yaw_decay omega + K0[2] u``), so these are constants; the
        same recurrence as :meth:`_roll` with ``u = du_i`` from step ``i`` on.
        """
        rate = np.zeros((self._np, self._nc))
        heading = np.zeros((self._np, self._nc))
        r, h = np.zeros(self._nc), np.zeros(self._nc)
        for j in range(self._np):
            live = (np.arange(self._nc) <= j).astype(float)  # blocks whose increment is applied at step j
            if self._semi:
                r = self._yaw_decay * r + live
                h = h + self._t * r
            else:
                h = h + self._t * r
                r = self._yaw_decay * r + live
            rate[j], heading[j] = r, h
        return rate, heading

    def _init_buffers(self, n_con: int) -> None:
        """Arrays reused every step (OSQP copies what it is given)."""
        nv, nc = self._n_var, self._nc
        self._values = np.empty(self._p_pattern.rows.size + nv)  # P's values, then q
        self._px, self._q = self._values[: -nv], self._values[-nv:]
        self._limits = np.empty((2, n_con))  # rows l and u of eq. (27)
        self._lower, self._upper = self._limits
        self._lower[nv : 2 * nv], self._upper[nv : 2 * nv] = self._du_lo, self._du_hi
        self._limits_u = self._limits[:, :nv].reshape(2, nc, INPUT_SIZE)  # a view: the torque rows
        self._torque_limits = np.stack([self._u_lo, self._u_hi]).reshape(2, nc, INPUT_SIZE)
        self._du_lo_now, self._du_hi_now = self._du_lo[:INPUT_SIZE].tolist(), self._du_hi[:INPUT_SIZE].tolist()
        self._u_lo_now, self._u_hi_now = self._u_lo[:INPUT_SIZE].tolist(), self._u_hi[:INPUT_SIZE].tolist()
        self._bound_limit = float(max(np.max(np.abs(self._u_lo)), np.max(np.abs(self._u_hi))))
        self._warm = np.zeros(nv)  # the previous plan shifted by one block; its last block stays 0
        self._warm_ready = False
        if self._state_bounds:
            self._x_min = np.tile(np.asarray(self.config.state_min, dtype=float), self._np)
            self._x_max = np.tile(np.asarray(self.config.state_max, dtype=float), self._np)
        if self._gram is not None:
            g = self._gram
            rows = 2 * self._np
            self._x_flat = np.zeros(rows * (nc + 1), dtype=complex)
            self._xr = self._x_flat.view(float).reshape(rows, g.side)
            self._xr_t = self._xr.T
            self._weighted = np.empty_like(self._xr)
            self._features = np.zeros(g.n_features)
            self._features[-1] = 1.0
            gram = g.side * g.side
            self._gram_x = self._features[:gram].reshape(g.side, g.side)
            self._gram_y = None if g.isotropic else self._features[gram : 2 * gram].reshape(g.side, g.side)
            self._yaw_errors = self._features[g.yaw_offset : g.yaw_offset + rows]

    def reset(self, torque: np.ndarray | None = None) -> None:
        """Forget the previous input and plan (``u_{k-1} = torque`` or 0)."""
        self.previous_torque = np.zeros(INPUT_SIZE) if torque is None else np.asarray(torque, float).copy()
        self._warm_ready = False

    def _setup_solver(self, px: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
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
            self._p_pattern.csc_from_values(px), q, self._a_pattern.csc(self._a_dense), lower, upper, **settings
        )
        self._calls = solver_calls(self._solver)

    # ------------------------------------------------------------ prediction
    def _gains(self, u_prev: list[float], wheel_speeds: np.ndarray | None) -> tuple[complex, float]:
        """``(b . u_eff, k_yaw . u_eff)``: the held input's planar and yaw effect per step.

        ``u_eff = u_{k-1} - f tanh(w / w_s)``: the smoothed Coulomb torque at
        the current nominal wheel speeds acts through ``H_j`` like a torque
        (``drift = -H_j f tanh(w / w_s)``), so its drift is folded into the free
        response here.
        """
        if self._coulomb and wheel_speeds is not None:
            u_prev = (np.asarray(u_prev) - self.dynamics.coulomb_torque(wheel_speeds)).tolist()
        u0, u1, u2, u3 = u_prev
        b0, b1, b2, b3 = self._planar_gain
        k0, k1, k2, k3 = self._yaw_gain
        return b0 * u0 + b1 * u1 + b2 * u2 + b3 * u3, k0 * u0 + k1 * u1 + k2 * u2 + k3 * u3

    def _roll(self, state: list[float], beta: complex, kappa: float, reference: list[list[float]],
              errors: bool) -> tuple[list[complex], list[float]]:
        """The horizon's free response and sensitivities as scalar recurrences (Python floats).

        With ``z = x_dot + i y_dot``, step ``j`` (linearised at the measured
        state for ``j = 0``, at the reference for ``j >= 1``) is, by
        :meth:`NominalDynamics.planar_step`, ``z' = a_j z + e_j (b . u)`` with
        ``a_j = planar_decay + i T phi_dot_j`` and ``e_j = exp(i phi_j)``, and
        the position ``p' = p + T z'`` (semi-implicit; ``p + T z`` forward).
        ``u_{k+j} = u_{k-1} + sum_{i <= min(j, Nc-1)} du_i``, so the velocity
        sensitivity to ``b . du_i`` is ``S_{j,i} = a_j S_{j-1,i} + e_j`` once
        ``j >= i`` (0 before) and the position one is ``C_{j,i} = C_{j-1,i} +
        T S_{j,i}``: ``Z``'s planar rows are ``M(S_ji b)``, ``M(C_ji b)``
        (see :class:`GramMap`). The free response is the same recurrence
        driven by ``beta = b . u_eff``; the yaw rows by ``kappa``. Cost
        O(Np Nc) scalar operations.

        Returns
        -------
        planar : list of complex, length 2 Np (Nc + 1)
            Per step the position row ``(C_j0 .. C_j,Nc-1, p_j)`` then the
            velocity row ``(S_j0 .., z_j)``; with ``errors`` the reference is
            subtracted from ``p_j`` and ``z_j``.
        yaw : list of float, length 2 Np
            ``(phi_j, omega_j)`` per step (minus the reference with ``errors``,
            its heading unwrapped next to the measured one).
        """
        t, alpha, decay, nc, semi = self._t, self._alpha, self._yaw_decay, self._nc, self._semi
        cos, sin, pi = math.cos, math.sin, math.pi
        x0, y0, phi0, vx0, vy0, rate0 = state
        p, z = complex(x0, y0), complex(vx0, vy0)
        heading, omega = phi0, rate0
        s, c = [0j] * nc, [0j] * nc
        planar: list[complex] = []
        yaw: list[float] = []
        phi_j, rate_j = phi0, rate0  # linearisation point of step 0: the measured state
        for j in range(self._np):
            a = complex(alpha, t * rate_j)
            e = complex(cos(phi_j), sin(phi_j))
            live = j + 1 if j < nc else nc  # blocks whose increment is applied at this step
            if semi:
                z = a * z + e * beta
                p = p + t * z
                for i in range(live):
                    s[i] = si = a * s[i] + e
                    c[i] = c[i] + t * si
                omega = decay * omega + kappa
                heading = heading + t * omega
            else:
                p = p + t * z
                for i in range(live):
                    c[i] = c[i] + t * s[i]
                    s[i] = a * s[i] + e
                z = a * z + e * beta
                heading = heading + t * omega
                omega = decay * omega + kappa
            # Row j + 1 of the reference: the target of x_{k+1+j} and the linearisation point of step j + 1.
            xr, yr, phi_j, vxr, vyr, rate_j = reference[j + 1]
            planar += c
            if errors:
                planar.append(p - complex(xr, yr))
                planar += s
                planar.append(z - complex(vxr, vyr))
                yaw.append(heading - (phi0 + ((phi_j - phi0 + pi) % _TWO_PI - pi)))
                yaw.append(omega - rate_j)
            else:
                planar.append(p)
                planar += s
                planar.append(z)
                yaw.append(heading)
                yaw.append(omega)
        return planar, yaw

    def _matrices(self, planar: list[complex], yaw: list[float]) -> tuple[np.ndarray, np.ndarray]:
        """``x_free`` (6 Np,) and ``Z`` (6 Np, 4 Nc) from a rollout without errors (see :meth:`_roll`)."""
        np_, nc = self._np, self._nc
        grid = np.array(planar, dtype=complex).reshape(np_, 2, nc + 1)
        yaw_free = np.array(yaw, dtype=float).reshape(np_, 2)
        x_free = np.stack([grid[:, 0, nc].real, grid[:, 0, nc].imag, yaw_free[:, 0],
                           grid[:, 1, nc].real, grid[:, 1, nc].imag, yaw_free[:, 1]], axis=1)
        position = grid[:, 0, :nc, None] * self._b  # (Np, Nc, 4): C_ji b_p
        velocity = grid[:, 1, :nc, None] * self._b
        z = np.stack([position.real, position.imag, self._yaw_sens[:, :, None] * self._k_yaw,
                      velocity.real, velocity.imag, self._yaw_rate_sens[:, :, None] * self._k_yaw], axis=1)
        return x_free.reshape(-1), z.reshape(STATE_SIZE * np_, self._n_var)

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
        beta, kappa = self._gains(np.asarray(self.previous_torque, dtype=float).tolist(), wheel_speeds)
        values = np.asarray(state, dtype=float).tolist()
        return self._matrices(*self._roll(values, beta, kappa, np.asarray(reference, dtype=float).tolist(), False))

    # ------------------------------------------------------------ QP data
    def _assemble_fast(self, planar: list[complex], yaw: list[float]) -> bool:
        """``P``'s values and ``q`` into ``self._values`` via the Gram map; False if not finite."""
        g = self._gram
        self._x_flat[:] = planar
        np.multiply(g.weights_x, self._xr, out=self._weighted)
        np.dot(self._xr_t, self._weighted, out=self._gram_x)
        if not g.isotropic:
            np.multiply(g.weights_y, self._xr, out=self._weighted)
            np.dot(self._xr_t, self._weighted, out=self._gram_y)
        self._yaw_errors[:] = yaw
        np.dot(g.matrix, self._features, out=self._values)
        # inf and NaN propagate through a sum; an overflowing sum of finite values only sends
        # the step to the explicit path, which decides exactly.
        return not self._check_fast_values or math.isfinite(self._values.sum())

    def _assemble_explicit(self, state: list[float], beta: complex, kappa: float, reference_rows: list[list[float]],
                           reference: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """``P``'s values and ``q`` from an explicit ``Z`` (eq. 29 as written).

        Returns ``(x_free, Z)``, or None if the data are not finite.
        """
        with np.errstate(all="ignore"):  # absurd finite inputs overflow here; caught just below
            x_free, z = self._matrices(*self._roll(state, beta, kappa, reference_rows, False))
            # Heading of the reference unwrapped next to the measured heading, so
            # that a +pi/-pi crossing is a small error, not 2 pi.
            ref = reference[1:].copy()
            ref[:, 2] = state[2] + wrap_angle(ref[:, 2] - state[2])
            qz = z * self._q_bar[:, None]
            p_dense = 2.0 * (z.T @ qz)
            p_dense[self._diag] += 2.0 * self._p_bar
            q = 2.0 * qz.T @ (x_free - ref.reshape(-1))
        if not (np.all(np.isfinite(p_dense)) and np.all(np.isfinite(q))):
            return None
        # The pattern is the upper triangle, so values() reads only those entries.
        self._px[:] = self._p_pattern.values(p_dense)
        self._q[:] = q
        return x_free, z

    def _bounds(self, u_prev: list[float], x_free: np.ndarray | None) -> None:
        """``l``, ``u`` of eq. (27) into the reusable arrays, clamped to OSQP's infinity where they could pass it.

        The torque rows are ``u_min - U_{k-1}`` and ``u_max - U_{k-1}`` with
        ``U_{k-1}`` = ``u_{k-1}`` repeated per block (one broadcast
        subtraction); the increment rows are constant.
        """
        np.subtract(self._torque_limits, self.previous_torque, out=self._limits_u)
        if x_free is not None:
            rows = slice(2 * self._n_var, None)
            np.subtract(self._x_min, x_free, out=self._lower[rows])
            np.subtract(self._x_max, x_free, out=self._upper[rows])
        if x_free is not None or max(map(abs, u_prev)) + self._bound_limit >= OSQP_INFTY:
            np.maximum(self._lower, -OSQP_INFTY, out=self._lower)
            np.minimum(self._upper, OSQP_INFTY, out=self._upper)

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
        state = np.asarray(state, dtype=float)
        if state.shape != (STATE_SIZE,):
            self._shape_error(state.shape, np.shape(reference))
        return self._step(started, state.tolist(), reference, wheel_speeds)

    def step_values(
        self, state: list[float], reference: np.ndarray, wheel_speeds: np.ndarray | None = None
    ) -> MpcResult:
        """:meth:`step` with the state as a list of 6 Python floats (the tracker's path, no array round trip)."""
        started = time.perf_counter()
        if len(state) != STATE_SIZE:
            self._shape_error((len(state),), np.shape(reference))
        return self._step(started, state, reference, wheel_speeds)

    def _shape_error(self, state_shape: tuple[int, ...], reference_shape: tuple[int, ...]) -> None:
        np_ = self._np
        raise ValueError(
            f"state must have shape (6,) and reference ({np_ + 1}, 6); got {state_shape} and {reference_shape}"
        )

    def _step(self, started: float, values: list[float], reference: np.ndarray,
              wheel_speeds: np.ndarray | None) -> MpcResult:
        """:meth:`step` after the state's shape check: the reference's, finiteness, QP data, solve."""
        reference = np.asarray(reference, dtype=float)
        if reference.shape != (self._np + 1, STATE_SIZE):
            self._shape_error((len(values),), reference.shape)
        rows = reference.tolist()
        if not _all_finite(values, reference, rows):
            return self._fallback("fallback: non-finite state or reference", started)
        u_prev = np.asarray(self.previous_torque, dtype=float).tolist()
        beta, kappa = self._gains(u_prev, wheel_speeds)
        x_free = self._qp_data(values, beta, kappa, rows, reference)
        if x_free is False:
            # Never hand OSQP non-finite data: it would keep the broken factorisation.
            return self._fallback("fallback: non-finite QP data", started)
        self._bounds(u_prev, x_free)
        ax = None
        if x_free is not None:
            ax = self._a_pattern.values(self._a_dense)
        return self._solve(started, u_prev, values, beta, kappa, rows, ax)

    def _qp_data(self, values: list[float], beta: complex, kappa: float, rows: list[list[float]],
                 reference: np.ndarray) -> np.ndarray | None | bool:
        """Fill ``P``'s values and ``q``: the Gram map when it applies, else an explicit ``Z``.

        Returns ``x_free`` when state bounds need it (their ``Z`` block is put
        into ``A``), None otherwise, False when the data are not finite.
        """
        if self._gram is not None:
            planar, yaw = self._roll(values, beta, kappa, rows, True)
            # Recurrence values that are not finite, or so large that their squares could overflow
            # (an absurd reference), go to the explicit path: it decides under np.errstate exactly
            # as eq. (29) would, and no numpy warning is raised (NaN fails the comparison too).
            if sum(map(abs, planar)) + sum(map(abs, yaw)) <= _FAST_PATH_MAGNITUDE and self._assemble_fast(planar, yaw):
                return None
        explicit = self._assemble_explicit(values, beta, kappa, rows, reference)
        if explicit is None:
            return False
        if not self._state_bounds:
            return None
        x_free, z = explicit
        self._a_dense[2 * self._n_var :] = z
        return x_free

    def _solve(self, started: float, u_prev: list[float], values: list[float], beta: complex, kappa: float,
               rows: list[list[float]], ax: np.ndarray | None) -> MpcResult:
        """Update (or set up) OSQP, warm-start, solve, check, and apply ``du_0`` within its bounds."""
        if self._solver is None:
            self._setup_solver(self._px, self._q, self._lower, self._upper)
        else:
            self._update(ax)
        status_val, status, solve_time, iterations, x = self._calls.solve()
        plan = x.tolist() if x is not None else None
        if status_val != OSQP_SOLVED or plan is None or not all(map(math.isfinite, plan)):
            self.failures += 1
            return self._fallback(f"fallback: osqp {status}", started, solve_time, iterations)
        torque = self._clip(plan, u_prev)
        self._warm[: -INPUT_SIZE] = x[INPUT_SIZE:]
        self._warm_ready = True
        self.previous_torque = np.array(torque)
        u0, u1, u2, u3 = u_prev
        return MpcResult(
            torque=self.previous_torque,
            torque_rate=np.array([torque[0] - u0, torque[1] - u1, torque[2] - u2, torque[3] - u3]),
            status=str(status),
            solved=True,
            solve_time_s=float(solve_time),
            step_time_s=time.perf_counter() - started,
            iterations=int(iterations),
            prediction=lambda: self._predict(values, beta, kappa, rows, x),
        )

    def _clip(self, plan: list[float], u_prev: list[float]) -> list[float]:
        """``u_k = clip(u_{k-1} + clip(du_0))`` (4 floats) [N m], ``np.clip`` per wheel written out.

        OSQP satisfies bounds to eps; clipping keeps the applied input inside them.
        ``lo if x < lo else (hi if x > hi else x)`` is ``min(max(x, lo), hi)``
        for the finite ``x`` it gets (the plan is checked finite before).
        """
        du = [lo if d < lo else (hi if d > hi else d) for d, lo, hi in zip(plan, self._du_lo_now, self._du_hi_now)]
        wanted = [u + d for u, d in zip(u_prev, du)]
        return [lo if u < lo else (hi if u > hi else u) for u, lo, hi in zip(wanted, self._u_lo_now, self._u_hi_now)]

    def _update(self, ax: np.ndarray | None) -> None:
        """New ``P`` values, ``q``, bounds (and ``A``'s ``Z`` block); warm start from the shifted plan."""
        try:
            self._calls.update(self._px, self._q, self._lower, self._upper, ax)
            if self._warm_ready:
                self._calls.warm_start(self._warm)
        except TypeError:
            if not isinstance(self._calls, ExtensionCalls):
                raise
            # The extension's signature changed: the documented API from now on (re-sending
            # everything is harmless, OSQP rescales from the unscaled data either way).
            self._calls = SolverCalls(self._solver)
            self._update(ax)

    def _predict(self, values: list[float], beta: complex, kappa: float, rows: list[list[float]],
                 plan: np.ndarray) -> np.ndarray:
        """``x_free + Z plan`` as (Np, 6): the states the solved plan predicts."""
        x_free, z = self._matrices(*self._roll(values, beta, kappa, rows, False))
        return (x_free + z @ plan).reshape(self._np, STATE_SIZE)

    def _fallback(self, reason: str, started: float, solve_time_s: float = 0.0, iterations: int = 0) -> MpcResult:
        """No usable solution: forget the workspace (rebuilt next step), the plan and the torque."""
        self._solver = None
        self._calls = None
        self.reset()
        shape = (self._np, STATE_SIZE)
        return MpcResult(
            torque=np.zeros(INPUT_SIZE),
            torque_rate=np.zeros(INPUT_SIZE),
            status=reason,
            solved=False,
            solve_time_s=float(solve_time_s),
            step_time_s=time.perf_counter() - started,
            iterations=int(iterations),
            prediction=lambda: np.full(shape, np.nan),
        )
