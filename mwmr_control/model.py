"""Mecanum-base kinematics and nominal dynamics (paper eqs. 1-19).

Pure numpy: no ROS, no time source. Wheel order everywhere is 1 front-left,
2 front-right, 3 rear-left, 4 rear-right (the paper's ``J_r``, eq. 4).

Frames (REP-103): ``x`` forward, ``y`` left, ``phi`` counter-clockwise yaw of
``base_link`` in ``odom``. "Body" quantities are in ``base_link`` axes,
"world" quantities in ``odom`` axes.

Two typos of the paper are corrected here (see DESIGN.md and README):

* eq. (11): ``B_j = J_z r^2 / (16 (L + l)^2)`` -- the printed ``(L + l)`` has
  the wrong units; the squared form is what the kinetic energy (eq. 6) gives.
  The printed ``M[3, 1]`` (row 4, column 2) is ``-B_j`` but the matrix is a
  Hessian of the kinetic energy and must be symmetric: it is ``+B_j``. We
  build ``M = J_r^T diag(m, m, J_z) J_r + J_w I`` which is exactly eq. (6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mwmr_control.schema import param, validate_fields

#: Default wheel joint names, in the core's order (FL, FR, RL, RR). Topics always
#: identify wheels by these names, never by position.
DEFAULT_WHEEL_JOINTS = (
    "front_left_wheel_joint",
    "front_right_wheel_joint",
    "rear_left_wheel_joint",
    "rear_right_wheel_joint",
)

#: Null-space direction of ``J_r``: ``w1 + w2 - w3 - w4 = 0`` is the coupling
#: constraint every physically consistent set of wheel speeds satisfies.
COUPLING_DIRECTION = np.array([1.0, 1.0, -1.0, -1.0])


@dataclass(frozen=True)
class MecanumParams:
    """Physical parameters of a four-wheel Mecanum base (the controller's model).

    Geometry from the paper (§6); the rest is not given there and is our
    choice for a small 0.7 m x 0.5 m base. The wheels are speed-controlled,
    so m, J_z, J_w and D_theta only shape the MPC's internal model: they are
    tuning, not identification (``mwmr identify`` estimates the geometry).
    """

    wheel_radius_m: float = param(0.05, "wheel radius r (paper: 0.05)", "m", lower=0.0, upper=1.0,
                                  lower_open=True, read_only=True)
    half_length_m: float = param(0.35, "half wheelbase L, centre to axle line along x (paper: 0.35)", "m",
                                 lower=0.0, upper=10.0, lower_open=True, read_only=True)
    half_width_m: float = param(0.25, "half track l, centre to wheel along y (paper: 0.25)", "m",
                                lower=0.0, upper=10.0, lower_open=True, read_only=True)
    mass_kg: float = param(20.0, "total mass m (ours: small 0.7 m x 0.5 m base)", "kg", lower=0.0, upper=1e5,
                           lower_open=True, read_only=True)
    yaw_inertia_kg_m2: float = param(1.23, "yaw inertia J_z (ours: uniform 20 kg plate, m (a^2 + b^2) / 12)",
                                     "kg m^2", lower=0.0, upper=1e5, lower_open=True, read_only=True)
    wheel_inertia_kg_m2: float = param(6.25e-4, "wheel inertia J_w about its axle (ours: 0.5 kg disc of r = 0.05 m)",
                                       "kg m^2", lower=0.0, upper=1e3, lower_open=True, read_only=True)
    viscous_friction_n_m_s: float = param(0.01, "wheel viscous friction D_theta (ours: small geared hub motor)",
                                          "N m s/rad", lower=0.0, upper=1e3, read_only=True)
    static_friction_n_m: float = param(0.0, "wheel Coulomb friction f, smoothed as f tanh(w / 0.05) (ours: 0, "
                                       "eq. 12 with f = 0)", "N m", lower=0.0, upper=1e3, read_only=True)

    def __post_init__(self) -> None:
        validate_fields(self)

    @property
    def lever_m(self) -> float:
        """``l + L`` [m]."""
        return self.half_length_m + self.half_width_m

    def with_changes(self, **changes: float) -> "MecanumParams":
        """Return a copy with some fields changed (validated again)."""
        return replace(self, **changes)


# Smoothing speed of the Coulomb friction sign [rad/s]: avoids chattering of
# the nominal wheel model around zero speed.
STATIC_FRICTION_SMOOTHING_RAD_S = 0.05


@dataclass(frozen=True)
class PlanarStep:
    """The velocity rows of one Euler step in complex form (see :meth:`NominalDynamics.planar_step`).

    With ``z = x_dot + i y_dot`` [m/s] the planar world velocity and
    ``omega`` [rad/s] the yaw rate, the velocity rows of ``G_k`` and ``H_k``
    at a linearisation point ``(phi, phi_dot)`` are

        z(k+1)     = (planar_decay + i T phi_dot) z(k) + exp(i phi) (planar_gain . u)
        omega(k+1) = yaw_decay omega(k) + yaw_gain . u

    Attributes
    ----------
    sample_time_s : float
        ``T`` [s].
    planar_decay : float
        ``1 - T D_theta c_xy`` (dimensionless), ``c_xy`` the x (= y) entry of
        ``J_r M^-1 J_v`` [1/(kg m^2)].
    yaw_decay : float
        ``1 - T D_theta c_omega`` (dimensionless).
    planar_gain : tuple of 4 complex
        ``T (J_r M^-1)[0, :] + i T (J_r M^-1)[1, :]`` [m/s per N m].
    yaw_gain : tuple of 4 float
        ``T (J_r M^-1)[2, :]`` [rad/s per N m].
    """

    sample_time_s: float
    planar_decay: float
    yaw_decay: float
    planar_gain: tuple[complex, ...]
    yaw_gain: tuple[float, ...]


def wheel_to_body_jacobian(params: MecanumParams) -> np.ndarray:
    """``J_r`` of eq. (4): body twist = ``J_r @ w``.

    Returns
    -------
    numpy.ndarray, shape (3, 4)
        Maps wheel speeds [rad/s] to (v_x [m/s], v_y [m/s], omega [rad/s]).
    """
    r, k = params.wheel_radius_m, 1.0 / params.lever_m
    return (r / 4.0) * np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [-1.0, 1.0, 1.0, -1.0],
            [-k, k, -k, k],
        ]
    )


def body_to_wheel_jacobian(params: MecanumParams) -> np.ndarray:
    """``J_v`` of eq. (46): wheel speeds = ``J_v @ body twist``.

    ``J_r @ J_v = I_3`` and ``J_v`` is the Moore-Penrose inverse of ``J_r``.

    Returns
    -------
    numpy.ndarray, shape (4, 3)
    """
    r, lev = params.wheel_radius_m, params.lever_m
    return (1.0 / r) * np.array(
        [
            [1.0, -1.0, -lev],
            [1.0, 1.0, lev],
            [1.0, 1.0, -lev],
            [1.0, -1.0, lev],
        ]
    )


def rotation(phi: float) -> np.ndarray:
    """Planar rotation ``D(phi)`` of eqs. (5), (33), (48), shape (3, 3).

    Maps a body twist (v_x, v_y, omega) to world velocity (x_dot, y_dot, phi_dot).
    """
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def body_to_world(phi: float, twist_body: np.ndarray) -> np.ndarray:
    """World velocity (3,) from a body twist (3,) at heading ``phi`` [rad]."""
    c, s = np.cos(phi), np.sin(phi)
    vx, vy, w = twist_body
    return np.array([c * vx - s * vy, s * vx + c * vy, w])


def world_to_body(phi: float, velocity_world: np.ndarray) -> np.ndarray:
    """Body twist (3,) from a world velocity (3,) at heading ``phi`` [rad]."""
    c, s = np.cos(phi), np.sin(phi)
    xd, yd, w = velocity_world
    return np.array([c * xd + s * yd, -s * xd + c * yd, w])


def world_jacobian(params: MecanumParams, phi: float) -> np.ndarray:
    """``J(phi)`` of eq. (13): ``r * wheel speeds = J(phi) @ world velocity``.

    Equals ``r * J_v @ D(phi)^T``.

    Returns
    -------
    numpy.ndarray, shape (4, 3)
    """
    pa = phi + np.pi / 4.0
    sq2 = np.sqrt(2.0)
    sa, ca = sq2 * np.sin(pa), sq2 * np.cos(pa)
    lev = params.lever_m
    return np.array([[sa, -ca, -lev], [ca, sa, lev], [ca, sa, -lev], [sa, -ca, lev]])


def world_jacobian_derivative(params: MecanumParams, phi: float, phi_dot: float) -> np.ndarray:
    """Time derivative ``dJ/dt = dJ/dphi * phi_dot`` of eq. (13), shape (4, 3)."""
    pa = phi + np.pi / 4.0
    sq2 = np.sqrt(2.0)
    dsa, dca = sq2 * np.cos(pa) * phi_dot, -sq2 * np.sin(pa) * phi_dot
    return np.array([[dsa, -dca, 0.0], [dca, dsa, 0.0], [dca, dsa, 0.0], [dsa, -dca, 0.0]])


def inertia_matrix(params: MecanumParams) -> np.ndarray:
    """Wheel-space inertia ``M`` of eq. (11) [kg m^2], shape (4, 4), symmetric.

    Built from the kinetic energy of eq. (6) as
    ``J_r^T diag(m, m, J_z) J_r + J_w I``; see the module docstring for the
    paper's typos this corrects.
    """
    jr = wheel_to_body_jacobian(params)
    body_inertia = np.diag([params.mass_kg, params.mass_kg, params.yaw_inertia_kg_m2])
    return jr.T @ body_inertia @ jr + params.wheel_inertia_kg_m2 * np.eye(4)


def coupling_residual(wheel_speeds: np.ndarray) -> np.ndarray:
    """``w1 + w2 - w3 - w4`` [rad/s] for wheel speeds of shape (..., 4)."""
    w = np.asarray(wheel_speeds)
    return w[..., 0] + w[..., 1] - w[..., 2] - w[..., 3]


def project_to_feasible_wheels(wheel_speeds: np.ndarray) -> np.ndarray:
    """Orthogonal projection of wheel speeds (4,) onto the range of ``J_v``.

    Removes the component along ``COUPLING_DIRECTION`` so that the coupling
    constraint holds to rounding error; the body twist ``J_r w`` is unchanged.
    """
    w = np.asarray(wheel_speeds, dtype=float)
    n = COUPLING_DIRECTION
    return w - (n @ w) / 4.0 * n


def project_wheel_values(wheel_speeds: list[float]) -> list[float]:
    """:func:`project_to_feasible_wheels` on a list of 4 floats (the tracker's per-step path).

    With ``n = (1, 1, -1, -1)``: ``k = n . w / 4``, ``w - k n``.
    """
    w0, w1, w2, w3 = wheel_speeds
    k = (w0 + w1 - w2 - w3) / 4.0
    return [w0 - k, w1 - k, w2 + k, w3 + k]


class NominalDynamics:
    """Nominal dynamics ``x_dot = A x + B u (+ c)`` of eqs. (12)-(15).

    State ``x = (x, y, phi, x_dot, y_dot, phi_dot)`` in world axes [m, rad,
    m/s, rad/s]; input ``u`` = four wheel torques [N m].

    Parameters
    ----------
    params : MecanumParams
    """

    def __init__(self, params: MecanumParams) -> None:
        self.params = params
        self.inertia = inertia_matrix(params)
        self.inertia_inv = np.linalg.inv(self.inertia)
        self.jr = wheel_to_body_jacobian(params)
        self.jv = body_to_wheel_jacobian(params)
        # Closed forms used by discrete() (derived in its docstring).
        self.jr_minv = self.jr @ self.inertia_inv  # (3, 4)
        self.damping = params.viscous_friction_n_m_s * np.diag(np.diag(self.jr @ self.inertia_inv @ self.jv))
        self.skew = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        self._g22_base: dict[float, np.ndarray] = {}
        self._planar_steps: dict[float, PlanarStep] = {}
        self._inertia_inv_rows = self.inertia_inv.tolist()

    def continuous(self, phi: float, phi_dot: float) -> tuple[np.ndarray, np.ndarray]:
        """``A(phi, phi_dot)`` (6, 6) and ``B(phi)`` (6, 4) of eq. (15)."""
        p = self.params
        jac = world_jacobian(p, phi)
        jac_pinv = rotation(phi) @ self.jr / p.wheel_radius_m  # J^+ = D J_r / r
        jac_dot = world_jacobian_derivative(p, phi, phi_dot)
        a = np.zeros((6, 6))
        a[0:3, 3:6] = np.eye(3)
        a[3:6, 3:6] = -(jac_pinv @ jac_dot + p.viscous_friction_n_m_s * jac_pinv @ self.inertia_inv @ jac)
        b = np.zeros((6, 4))
        b[3:6, :] = p.wheel_radius_m * jac_pinv @ self.inertia_inv
        return a, b

    def discrete(
        self, phi: float, phi_dot: float, sample_time_s: float, semi_implicit: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """``G_k`` (6, 6) and ``H_k`` (6, 4) of eq. (18).

        ``semi_implicit=False`` is eq. (19) as printed, forward Euler:
        ``G = I + T A``, ``H = T B``. ``semi_implicit=True`` (default) is the
        semi-implicit (symplectic) Euler step that matches how eq. (45)
        applies the command: ``w(k)``, which already contains ``u(k)``, drives
        the wheels over ``[t_k, t_{k+1}]``, so the position advances with the
        *new* velocity, ``p_{k+1} = p_k + T v_{k+1}``. With forward Euler the
        prediction lags the plant by one sample and the MPC cuts corners.

        Closed forms (equal to :meth:`continuous`, checked by a test):
        ``J^+ J_dot = phi_dot S`` with ``S = [[0, 1, 0], [-1, 0, 0], [0, 0, 0]]``,
        and ``J^+ M^-1 J = J_r M^-1 J_v``, which is diagonal and, its x and y
        entries being equal, rotation invariant; ``r J^+ M^-1 = D(phi) J_r M^-1``.
        """
        t = sample_time_s
        g = np.eye(6)
        h = np.zeros((6, 4))
        g22s, h2s = self.velocity_blocks(np.array([phi]), np.array([phi_dot]), t)
        g22, h2 = g22s[0], h2s[0]
        g[3:6, 3:6] = g22
        h[3:6, :] = h2
        if semi_implicit:
            g[0:3, 3:6] = t * g22
            h[0:3, :] = t * h2
        else:
            g[0:3, 3:6] = t * np.eye(3)
        return g, h

    def velocity_blocks(
        self, phis: np.ndarray, phi_dots: np.ndarray, sample_time_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Velocity rows of ``G_k`` and ``H_k`` for N linearisation points at once.

        Parameters
        ----------
        phis, phi_dots : numpy.ndarray, shape (N,)
            Headings [rad] and yaw rates [rad/s].
        sample_time_s : float
            ``T`` [s].

        Returns
        -------
        g22 : numpy.ndarray, shape (N, 3, 3)
            ``I - T (phi_dot S + D_theta J_r M^-1 J_v)``.
        h2 : numpy.ndarray, shape (N, 3, 4)
            ``T D(phi) J_r M^-1``.
        """
        t = sample_time_s
        base = self._g22_base.get(t)
        if base is None:  # I - T D_theta C depends only on T: computed once per sample time
            base = self._g22_base[t] = (np.eye(3) - t * self.damping)[None]
        g22 = base - (t * np.asarray(phi_dots))[:, None, None] * self.skew[None]
        c, s = np.cos(phis), np.sin(phis)
        jm = t * self.jr_minv
        h2 = np.empty((len(phis), 3, 4))
        h2[:, 0] = c[:, None] * jm[0] - s[:, None] * jm[1]
        h2[:, 1] = s[:, None] * jm[0] + c[:, None] * jm[1]
        h2[:, 2] = jm[2]
        return g22, h2

    def planar_step(self, sample_time_s: float) -> PlanarStep:
        """The velocity rows of ``G_k``, ``H_k`` as complex numbers (cached per ``T``).

        Derivation. ``G22 = I - T (phi_dot S + D_theta C)`` with
        ``S = [[0, 1, 0], [-1, 0, 0], [0, 0, 0]]`` and
        ``C = J_r M^-1 J_v = diag(c_xy, c_xy, c_omega)`` (diagonal, x and y
        entries equal: see :meth:`discrete`). Write the planar velocity as
        ``z = x_dot + i y_dot``. ``S`` maps ``(x_dot, y_dot)`` to
        ``(y_dot, -x_dot)``, that is ``z`` to ``-i z``, so

            G22 z = (1 - T D_theta c_xy) z + i T phi_dot z = (planar_decay + i T phi_dot) z,

        a rotation by ``atan2(T phi_dot, planar_decay)`` with a scaling, and on
        the yaw rate ``G22`` is the scalar ``1 - T D_theta c_omega`` whatever
        ``phi_dot``. ``H2 u = T D(phi) J_r M^-1 u``: ``D(phi)`` turns the planar
        part by ``phi``, a multiplication by ``exp(i phi)``, so the planar rows
        are ``exp(i phi) sum_p b_p u_p`` with ``b_p = T ((J_r M^-1)[0, p] +
        i (J_r M^-1)[1, p])`` and the yaw row ``T (J_r M^-1)[2, :] . u``.
        The coupling entries of ``C`` off its diagonal are rounding noise
        (~1e-13) and are dropped, as :meth:`velocity_blocks` does.

        Parameters
        ----------
        sample_time_s : float
            ``T`` [s].
        """
        step = self._planar_steps.get(sample_time_s)
        if step is None:
            t = sample_time_s
            jm = t * self.jr_minv
            step = self._planar_steps[t] = PlanarStep(
                sample_time_s=t,
                planar_decay=float(1.0 - t * self.damping[0, 0]),
                yaw_decay=float(1.0 - t * self.damping[2, 2]),
                planar_gain=tuple(complex(a, b) for a, b in zip(jm[0].tolist(), jm[1].tolist())),
                yaw_gain=tuple(jm[2].tolist()),
            )
        return step

    def coulomb_torque(self, wheel_speeds: np.ndarray) -> np.ndarray:
        """Smoothed Coulomb friction ``f tanh(w / w_s)`` (4,) [N m] (zeros when ``f = 0``)."""
        f = self.params.static_friction_n_m
        w = np.asarray(wheel_speeds, dtype=float)
        return f * np.tanh(w / STATIC_FRICTION_SMOOTHING_RAD_S) if f > 0.0 else np.zeros_like(w)

    def integrate_wheel_speeds(
        self, wheel_speeds: np.ndarray, torques: np.ndarray, sample_time_s: float
    ) -> np.ndarray:
        """One Euler step of the nominal wheel dynamics (eq. 10), projected.

        ``w(k) = P [w(k-1) + T M^-1 (u(k) - D_theta w(k-1) - f)]`` where ``P``
        projects onto the coupling-consistent wheel speeds (range of ``J_v``).
        This is the nominal part of eq. (45) as DESIGN.md §4 reads it, computed
        on Python floats (:meth:`integrate_wheel_values`).

        Parameters
        ----------
        wheel_speeds : numpy.ndarray, shape (4,)
            ``w_nom(k-1)`` [rad/s].
        torques : numpy.ndarray, shape (4,)
            ``u(k)`` [N m].
        sample_time_s : float
            ``T`` [s].
        """
        values = self.integrate_wheel_values(np.asarray(wheel_speeds, dtype=float).tolist(),
                                             np.asarray(torques, dtype=float).tolist(), sample_time_s)
        return np.array(values)

    def integrate_wheel_values(self, wheel_speeds: list[float], torques: list[float],
                               sample_time_s: float) -> list[float]:
        """:meth:`integrate_wheel_speeds` on lists of 4 floats [rad/s], [N m] (the tracker's per-step path).

        The same operations in the same order: ``M^-1 (u - D_theta w - f)``,
        then ``w + T (.)``, then the projection, which keeps the coupling
        residual of the result at rounding level.
        """
        p = self.params
        d, f = p.viscous_friction_n_m_s, p.static_friction_n_m
        w0, w1, w2, w3 = wheel_speeds
        u0, u1, u2, u3 = torques
        r0, r1, r2, r3 = u0 - d * w0, u1 - d * w1, u2 - d * w2, u3 - d * w3
        if f > 0.0:
            tanh, ws = math.tanh, STATIC_FRICTION_SMOOTHING_RAD_S
            r0, r1, r2, r3 = (u0 - (d * w0 + f * tanh(w0 / ws)), u1 - (d * w1 + f * tanh(w1 / ws)),
                              u2 - (d * w2 + f * tanh(w2 / ws)), u3 - (d * w3 + f * tanh(w3 / ws)))
        t = sample_time_s
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3), (e0, e1, e2, e3) = self._inertia_inv_rows
        return project_wheel_values([w0 + t * (a0 * r0 + a1 * r1 + a2 * r2 + a3 * r3),
                                     w1 + t * (b0 * r0 + b1 * r1 + b2 * r2 + b3 * r3),
                                     w2 + t * (c0 * r0 + c1 * r1 + c2 * r2 + c3 * r3),
                                     w3 + t * (e0 * r0 + e1 * r1 + e2 * r2 + e3 * r3)])
