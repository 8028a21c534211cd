"""Lumped-disturbance observers behind one interface (paper §4 and §6.2).

Every observer estimates ``f`` of eq. (16)/(32): ``z_dot = B_bar(phi) v + D(phi) f``
with ``z = (x, y, phi)`` the measured pose [m, m, rad], ``v`` the four
applied wheel speeds [rad/s] and ``f = (f_x, f_y, f_w)`` in the body frame
[m/s, m/s, rad/s]. :meth:`DisturbanceObserver.update` returns ``f_hat`` in
the body frame.

Discrete time (sample ``T``): at step ``k`` the observer is given the pose
``z_k`` and the wheel speeds ``v_{k-1}`` that were applied over
``[t_{k-1}, t_k]``. It propagates its pose estimate with the correction term
computed at ``k-1`` (forward Euler, the kinematic term at the mid heading
``(phi_{k-1} + phi_k) / 2``), forms ``s_k = z_k - z_hat_k``, adapts its gains,
and computes the new correction ``L(s_k)``; then ``f_hat_k = D(phi_k)^T L(s_k)``
(eq. 41). All observers share this propagation so they differ only in their
correction laws.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from mwmr_control.frames import wrap_angle
from mwmr_control.model import MecanumParams, rotation, wheel_to_body_jacobian
from mwmr_control.schema import param, validate_fields
from mwmr_control.validation import ConfigError, config_from_mapping, require_choice, require_int_range

_ABS_CAP = 1e3  # cap |s| inside powers so |s|^p cannot overflow [m or rad]


def saturation(s: np.ndarray, boundary_layer: float) -> np.ndarray:
    """``sat(s)`` of eq. (35): ``clip(s / chi, -1, 1)`` elementwise."""
    return np.clip(s / boundary_layer, -1.0, 1.0)


def signed_power(x: np.ndarray, exponent: float | np.ndarray) -> np.ndarray:
    """Sign-keeping power ``|x|^p sgn(x)`` (needed by ATSMDO with m/n = 2)."""
    return np.sign(x) * np.power(np.minimum(np.abs(x), _ABS_CAP), exponent)


# --------------------------------------------------------------------- configs
# Units are per axis: x and y in m, phi in rad (write rad for m on the third entry).


@dataclass(frozen=True)
class AvpsmoConfig:
    """AVPSMO (eqs. 35-41); defaults are the paper's case-2 values (§6.2).

    The paper's list ``eps1 = eps2 = eps3 = 0.2`` are the adaptation rates
    ``xi`` of ``K1``; its "constant going to infinity" is ``delta`` (DESIGN.md
    §4). ``K_i(0)`` are not given: ours are the DPSMO gains (3, 1, 3, 1) of
    §6.2, the observer AVPSMO extends, so the two start alike.
    """

    xi: tuple[float, ...] = param((0.2, 0.2, 0.2), "adaptation rates of K1 per axis x, y, phi (eq. 37; paper "
                                  "eps1..3 = 0.2)", "1/(m^2 s^2)", lower=0.0, upper=1e3, length=3)
    varsigma: tuple[float, ...] = param((0.2, 0.2, 0.2), "adaptation rates of K2 per axis (eq. 37; paper: 0.2 in "
                                        "case 2, 0.1 in case 1)", "1/s^2", lower=0.0, upper=1e3, length=3)
    kappa: tuple[float, ...] = param((0.2, 0.2, 0.2), "adaptation rates of K3 per axis (eq. 37; paper: 0.2)",
                                     "m^(-2 lambda1)/s^2", lower=0.0, upper=1e3, length=3)
    sigma: tuple[float, ...] = param((0.1, 0.1, 0.1), "adaptation rates of K4 per axis (eq. 37; paper: 0.1)",
                                     "m^(-2 lambda2)/s^2", lower=0.0, upper=1e3, length=3)
    eta1: float = param(1.5, "variable-power constant eta1 > 1 of lambda1 (eq. 36; paper: 1.5 case 2, 1.3 case 1)",
                        lower=1.0, upper=10.0, lower_open=True)
    eta2: float = param(0.1, "variable-power constant 0 < eta2 < 1 of lambda1 (eq. 36; paper: 0.1 case 2, 0.3 "
                        "case 1)", lower=0.0, upper=1.0, lower_open=True, upper_open=True)
    eta3: float = param(1.5, "variable-power constant eta3 > 1 of lambda2 (eq. 36; paper: 1.5 case 2, 1.6 case 1)",
                        lower=1.0, upper=10.0, lower_open=True)
    delta: float = param(50.0, "exponent delta in tanh(|s|^delta), the paper's constant going to infinity (ours: "
                         "50 switches lambda1 at |s| = 1 within 5 %)", lower=1.0, upper=1000.0)
    boundary_layer: float = param(1.0, "boundary-layer thickness chi of sat(s / chi) (eq. 35; paper case 1: 1)",
                                  "m", lower=0.0, upper=1e3, lower_open=True)
    k1_initial: tuple[float, ...] = param((3.0, 3.0, 3.0), "K1(0) per axis (not given; ours: DPSMO's K1 = 3)", "1/s",
                                          lower=0.0, upper=1e3, lower_open=True, length=3)
    k2_initial: tuple[float, ...] = param((1.0, 1.0, 1.0), "K2(0) per axis (not given; ours: DPSMO's K2 = 1)", "m/s",
                                          lower=0.0, upper=1e3, lower_open=True, length=3)
    k3_initial: tuple[float, ...] = param((3.0, 3.0, 3.0), "K3(0) per axis (not given; ours: DPSMO's K3 = 3)",
                                          "m^(1 - lambda1)/s", lower=0.0, upper=1e3, lower_open=True, length=3)
    k4_initial: tuple[float, ...] = param((1.0, 1.0, 1.0), "K4(0) per axis (not given; ours: DPSMO's K4 = 1)",
                                          "m^(1 - lambda2)/s", lower=0.0, upper=1e3, lower_open=True, length=3)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class DpsmoConfig:
    """DPSMO of ref. [39] (§6.2: K1 = 3, K2 = 1, K3 = 3, K4 = 1, eps1 = 1.5, eps2 = 0.5).

    The paper's text asks ``0 < eps1 < 1 < eps2`` but lists the reverse; we
    use the listed values (the law is the same family either way).
    """

    k1: tuple[float, ...] = param((3.0, 3.0, 3.0), "K1 per axis (paper: 3)", "1/s", lower=0.0, upper=1e3, length=3)
    k2: tuple[float, ...] = param((1.0, 1.0, 1.0), "K2 per axis (paper: 1)", "m/s", lower=0.0, upper=1e3, length=3)
    k3: tuple[float, ...] = param((3.0, 3.0, 3.0), "K3 per axis (paper: 3)", "m^(1 - epsilon1)/s", lower=0.0,
                                  upper=1e3, length=3)
    k4: tuple[float, ...] = param((1.0, 1.0, 1.0), "K4 per axis (paper: 1)", "m^(1 - epsilon2)/s", lower=0.0,
                                  upper=1e3, length=3)
    epsilon1: float = param(1.5, "power epsilon1 of |s| (paper lists 1.5)", lower=0.0, upper=10.0, lower_open=True)
    epsilon2: float = param(0.5, "power epsilon2 of |s| (paper lists 0.5)", lower=0.0, upper=10.0, lower_open=True)
    boundary_layer: float = param(1.0, "boundary-layer thickness chi of sat(s / chi) (as AVPSMO)", "m",
                                  lower=0.0, upper=1e3, lower_open=True)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class SmdoConfig:
    """SMDO of ref. [42] (§6.2: K1 = 3, K2 = 1; chi as eq. 36)."""

    k1: tuple[float, ...] = param((3.0, 3.0, 3.0), "K1 per axis (paper: 3)", "1/s", lower=0.0, upper=1e3, length=3)
    k2: tuple[float, ...] = param((1.0, 1.0, 1.0), "K2 per axis (paper: 1)", "m/s", lower=0.0, upper=1e3, length=3)
    boundary_layer: float = param(1.0, "boundary-layer thickness chi of sat(s / chi) (as AVPSMO)", "m",
                                  lower=0.0, upper=1e3, lower_open=True)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class AtsmdoConfig:
    """ATSMDO of ref. [44] (§6.2: K1 = 1, K2 = 0.1, K3 = 3, K4 = 0.05, m = 2, n = 1, rho = 0.07).

    The paper asks ``2 n > m > n > 0`` yet uses m = 2, n = 1; we accept
    ``n < m <= 2 n``. With m = 2, n = 1 the power ``m/n`` is applied
    sign-keeping, ``|e_dot|^(m/n) sgn(e_dot)``. ``K4 sgn(s)`` uses
    ``sat(s / chi)`` with ``boundary_layer`` (chi), as every other observer
    here does, since a discrete ``sgn`` chatters at ``K4`` amplitude.
    """

    k1: tuple[float, ...] = param((1.0, 1.0, 1.0), "K1 per axis, weight of e_dot in the surface (paper: 1)", "s",
                                  lower=0.0, upper=1e3, length=3)
    k2: tuple[float, ...] = param((0.1, 0.1, 0.1), "K2 per axis, weight of |e_dot|^(m/n) in the surface (paper: "
                                  "0.1)", "m^(1 - m/n) s^(m/n)", lower=0.0, upper=1e3, length=3)
    k3: tuple[float, ...] = param((3.0, 3.0, 3.0), "K3 per axis (paper: 3)", "1/s", lower=0.0, upper=1e3, length=3)
    k4: tuple[float, ...] = param((0.05, 0.05, 0.05), "K4 per axis (paper: 0.05)", "m/s", lower=0.0, upper=1e3,
                                  length=3)
    m: int = param(2, "terminal power numerator m, n < m <= 2n (paper: 2)", lower=2, upper=200, read_only=True)
    n: int = param(1, "terminal power denominator n (paper: 1)", lower=1, upper=100, read_only=True)
    rho: float = param(0.07, "adaptation rate rho of alpha_hat (paper: 0.07)", "1/s^3", lower=0.0, upper=100.0)
    boundary_layer: float = param(1.0, "boundary-layer thickness chi of sat(sigma / chi) (ours, as AVPSMO)", "m",
                                  lower=0.0, upper=1e3, lower_open=True)

    def __post_init__(self) -> None:
        validate_fields(self)
        # The paper asks 2n > m > n but uses m = 2, n = 1; we allow n < m <= 2n.
        require_int_range("m", self.m, self.n + 1, 2 * self.n)


@dataclass(frozen=True)
class NesoConfig:
    """NESO of ref. [45] (§6.2: g(e) = e, epsilon = 0.1).

    ``g`` may be ``linear`` (``g(e) = e``) or ``fal`` (``|e|^alpha sgn(e)``
    with a linear zone of width ``fal_delta``), both odd and continuous.
    """

    epsilon: float = param(0.1, "NESO epsilon, 0 < epsilon < 1; the gain is 1/epsilon (paper: 0.1)", "s",
                           lower=0.0, upper=1.0, lower_open=True, upper_open=True)
    g_function: str = param("linear", "odd function g(e): linear (paper) or fal", choices=("linear", "fal"),
                            read_only=True)
    fal_alpha: float = param(0.5, "power alpha of fal", lower=0.0, upper=1.0, lower_open=True)
    fal_delta: float = param(0.01, "half-width of fal's linear zone", "m", lower=0.0, upper=1e3, lower_open=True)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class NoObserverConfig:
    """Plain MPC: the estimate is always zero (no parameters)."""


# ------------------------------------------------------------------- observers
class DisturbanceObserver(ABC):
    """Common propagation of every observer (see the module docstring).

    Parameters
    ----------
    params : MecanumParams
        Nominal robot parameters (for ``B_bar``).
    config : instance of ``config_type``, optional
        The law's gains (the class's defaults when omitted).
    """

    name = "base"
    config_type: type = NoObserverConfig

    def __init__(self, params: MecanumParams, config: Any = None) -> None:
        self.config = config if config is not None else self.config_type()
        self.params = params
        self._jr = wheel_to_body_jacobian(params)
        self._z_hat: np.ndarray | None = None
        self._correction = np.zeros(3)  # L(s) in world axes [m/s, m/s, rad/s]
        self._phi_prev = 0.0
        self.estimate_body = np.zeros(3)
        self.sliding_variable = np.zeros(3)
        self._reset_law()

    @property
    def initialised(self) -> bool:
        """True once a first pose has been seen."""
        return self._z_hat is not None

    def reset(self, pose: np.ndarray | None = None) -> None:
        """Start again; with a pose, take it as ``z_hat(0)`` (``s(0) = 0``)."""
        self._z_hat = None if pose is None else np.asarray(pose, float).copy()
        self._correction = np.zeros(3)
        self._phi_prev = 0.0 if pose is None else float(pose[2])
        self.estimate_body = np.zeros(3)
        self.sliding_variable = np.zeros(3)
        self._reset_law()

    def update(self, pose: np.ndarray, wheel_speeds: np.ndarray, sample_time_s: float) -> np.ndarray:
        """Advance one sample and return ``f_hat`` in the body frame (3,).

        Parameters
        ----------
        pose : numpy.ndarray, shape (3,)
            ``z_k = (x [m], y [m], phi [rad])``.
        wheel_speeds : numpy.ndarray, shape (4,)
            ``v_{k-1}`` [rad/s], applied over the last sample.
        sample_time_s : float
            ``T`` [s] since the previous call.
        """
        pose = np.asarray(pose, dtype=float)
        if self._z_hat is None:
            self.reset(pose)
            return self.estimate_body.copy()
        phi_mid = self._phi_prev + 0.5 * wrap_angle(pose[2] - self._phi_prev)
        kinematic = rotation(phi_mid) @ (self._jr @ np.asarray(wheel_speeds, dtype=float))
        self._z_hat = self._z_hat + sample_time_s * (kinematic + self._correction)
        s = pose - self._z_hat
        s[2] = wrap_angle(s[2])
        # Keep z_hat's heading next to the measurement (no 2 pi offsets).
        self._z_hat[2] = pose[2] - s[2]
        self.sliding_variable = s
        self._correction = self._law(s, sample_time_s)
        self._phi_prev = float(pose[2])
        self.estimate_body = rotation(pose[2]).T @ self._correction
        return self.estimate_body.copy()

    def _reset_law(self) -> None:
        """Reset adaptive gains and internal states of the correction law."""

    @abstractmethod
    def _law(self, s: np.ndarray, sample_time_s: float) -> np.ndarray:
        """Correction ``L(s)`` (3,) in world axes, after adapting gains."""

    def gains(self) -> dict[str, list[float]]:
        """Current (possibly adapted) gains, for diagnostics."""
        return {}


class NoObserver(DisturbanceObserver):
    """Plain MPC: ``f_hat = 0`` always."""

    name = "none"
    config_type = NoObserverConfig

    def update(self, pose: np.ndarray, wheel_speeds: np.ndarray, sample_time_s: float) -> np.ndarray:
        return np.zeros(3)

    def _law(self, s: np.ndarray, sample_time_s: float) -> np.ndarray:  # pragma: no cover - unused
        return np.zeros(3)


class AvpsmoObserver(DisturbanceObserver):
    """Adaptive variable-power sliding-mode observer, eqs. (35)-(41)."""

    name = "avpsmo"
    config_type = AvpsmoConfig

    def _reset_law(self) -> None:
        c = self.config
        self.k1 = np.array(c.k1_initial, dtype=float)
        self.k2 = np.array(c.k2_initial, dtype=float)
        self.k3 = np.array(c.k3_initial, dtype=float)
        self.k4 = np.array(c.k4_initial, dtype=float)

    def powers(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``lambda1, lambda2`` of eq. (36), per axis, shape (3,) each."""
        c = self.config
        a = np.minimum(np.abs(s), _ABS_CAP)
        with np.errstate(over="ignore"):
            switch = np.tanh(np.power(a, c.delta))
        lambda1 = c.eta1 * switch * a + c.eta2
        lambda2 = 0.5 * (c.eta3 + 1.0) + 0.5 * (c.eta3 - 1.0) * np.sign(a - 1.0)
        return lambda1, lambda2

    def _law(self, s: np.ndarray, sample_time_s: float) -> np.ndarray:
        c = self.config
        a = np.minimum(np.abs(s), _ABS_CAP)
        sat = saturation(s, c.boundary_layer)
        lambda1, lambda2 = self.powers(s)
        pow1, pow2 = np.power(a, lambda1), np.power(a, lambda2)
        # Adaptive laws (37), forward Euler over one sample.
        self.k1 = self.k1 + sample_time_s * np.asarray(c.xi) * s * s
        self.k2 = self.k2 + sample_time_s * np.asarray(c.varsigma) * s * sat
        self.k3 = self.k3 + sample_time_s * np.asarray(c.kappa) * pow1 * a
        self.k4 = self.k4 + sample_time_s * np.asarray(c.sigma) * pow2 * a
        return self.k1 * s + (self.k2 + self.k3 * pow1 + self.k4 * pow2) * sat

    def gains(self) -> dict[str, list[float]]:
        return {"k1": self.k1.tolist(), "k2": self.k2.tolist(), "k3": self.k3.tolist(), "k4": self.k4.tolist()}


class DpsmoObserver(DisturbanceObserver):
    """Double-power sliding-mode observer of ref. [39]."""

    name = "dpsmo"
    config_type = DpsmoConfig

    def _law(self, s: np.ndarray, sample_time_s: float) -> np.ndarray:
        c = self.config
        a = np.minimum(np.abs(s), _ABS_CAP)
        sat = saturation(s, c.boundary_layer)
        k1, k2, k3, k4 = (np.asarray(v) for v in (c.k1, c.k2, c.k3, c.k4))
        return k1 * s + (k2 + k3 * np.power(a, c.epsilon1) + k4 * np.power(a, c.epsilon2)) * sat


class SmdoObserver(DisturbanceObserver):
    """Sliding-mode disturbance observer of ref. [42]: ``L = K1 s + K2 sat(s)``."""

    name = "smdo"
    config_type = SmdoConfig

    def _law(self, s: np.ndarray, sample_time_s: float) -> np.ndarray:
        c = self.config
        return np.asarray(c.k1) * s + np.asarray(c.k2) * saturation(s, c.boundary_layer)


class AtsmdoObserver(DisturbanceObserver):
    """Adaptive terminal sliding-mode disturbance observer of ref. [44].

    Surface ``sigma = e + K1 e_dot + K2 |e_dot|^(m/n) sgn(e_dot)``, gain
    ``c = K1 + (m/n) K2 |e_dot|^((m-n)/n)``, estimate
    ``f_hat = c^-1 (e_dot + K3 sigma + K4 sat(sigma)) + alpha_hat`` with
    ``alpha_hat_dot = rho c sigma``.

    Discrete reading: ``e_dot`` appears on both sides, since the error obeys
    ``e_dot = D f - f_hat``. Evaluating it as a backward difference on the
    right-hand side closes a loop with a pole near -4.2 for the paper's gains
    at T = 0.1 s: the literal form diverges. We solve the algebraic loop
    instead, substituting ``e_dot = d - f_hat`` in the linear terms (the
    power and saturation terms use the measured ``e_dot``), where
    ``d = e_dot_meas + f_hat_prev`` is the disturbance averaged over the last
    sample, which the backward difference measures::

        f_hat = [(1 + K3 K1) d + K3 e + K3 K2 P + K4 sat(sigma) + c alpha_hat]
                / (c + 1 + K3 K1),      P = |e_dot|^(m/n) sgn(e_dot).
    """

    name = "atsmdo"
    config_type = AtsmdoConfig

    def _reset_law(self) -> None:
        self._e_prev = np.zeros(3)
        self.alpha_hat = np.zeros(3)

    def _law(self, s: np.ndarray, sample_time_s: float) -> np.ndarray:
        c = self.config
        k1, k2, k3, k4 = (np.asarray(v) for v in (c.k1, c.k2, c.k3, c.k4))
        ratio = c.m / c.n
        e = s
        e_dot = (e - self._e_prev) / sample_time_s
        self._e_prev = e.copy()
        measured = e_dot + self._correction  # D f averaged over the last sample
        power = signed_power(e_dot, ratio)
        surface = e + k1 * e_dot + k2 * power
        slope = k1 + ratio * k2 * np.power(np.minimum(np.abs(e_dot), _ABS_CAP), (c.m - c.n) / c.n)
        self.alpha_hat = self.alpha_hat + sample_time_s * c.rho * slope * surface
        numerator = (1.0 + k3 * k1) * measured + k3 * e + k3 * k2 * power
        numerator = numerator + k4 * saturation(surface, c.boundary_layer) + slope * self.alpha_hat
        return numerator / (slope + 1.0 + k3 * k1)


class NesoObserver(DisturbanceObserver):
    """New extended-state observer of ref. [45]: ``L = g(e) / epsilon``."""

    name = "neso"
    config_type = NesoConfig

    def _law(self, s: np.ndarray, sample_time_s: float) -> np.ndarray:
        c = self.config
        if c.g_function == "linear":
            g = s
        else:
            a = np.abs(s)
            g = np.where(a > c.fal_delta, signed_power(s, c.fal_alpha), s / c.fal_delta ** (1.0 - c.fal_alpha))
        return g / c.epsilon


OBSERVERS: dict[str, tuple[type[DisturbanceObserver], type]] = {
    cls.name: (cls, cls.config_type)
    for cls in (NoObserver, AvpsmoObserver, DpsmoObserver, SmdoObserver, AtsmdoObserver, NesoObserver)
}

def observer_config(name: str, values: Mapping[str, Any] | None = None) -> Any:
    """Build the config dataclass of observer ``name`` from a mapping.

    Unknown keys are an error naming the key and the allowed ones.
    """
    require_choice("observer", name, OBSERVERS)
    config_type = OBSERVERS[name][1]
    return config_from_mapping(config_type, values, name)


def make_observer(name: str, params: MecanumParams, config: Any = None) -> DisturbanceObserver:
    """Create observer ``name`` (``none``, ``avpsmo``, ``dpsmo``, ``smdo``, ``atsmdo``, ``neso``)."""
    require_choice("observer", name, OBSERVERS)
    observer_type, config_type = OBSERVERS[name]
    if config is None or isinstance(config, Mapping):
        config = observer_config(name, config)
    if not isinstance(config, config_type):
        raise ConfigError(f"observer config for {name} must be {config_type.__name__}, got {type(config).__name__}")
    return observer_type(params, config)
