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

Beyond the paper, every law shares :class:`ObserverCommonConfig`:

* fail-safe bounds, on by default with thresholds the paper's cases never
  reach: a pose innovation larger than ``reset_jump_m`` / ``reset_jump_rad``
  (a localisation jump, a kidnapped robot, a far-off ``z_hat(0)``)
  re-anchors ``z_hat`` on the measurement; the estimate is capped per axis
  at the twist the wheels can make (``estimate_limit_wheel_speed_rad_s``:
  a larger disturbance could not be compensated anyway); the correction's
  gain ``L(s)/s`` is kept below ``max_loop_gain / T`` (the discrete loop
  ``s_{k+1} = (1 - g T) s_k`` diverges at ``g T >= 2``) and adaptation
  stops while it is limited; a non-finite state restarts the observer.
  Each such event is counted (:attr:`DisturbanceObserver.resets`,
  :attr:`~DisturbanceObserver.estimate_rejections`,
  :attr:`~DisturbanceObserver.gain_limitations`) and named by
  :attr:`~DisturbanceObserver.last_event`; nothing falls back silently.
* noise options, off by default (the paper's behaviour): a pose pre-filter
  (a complementary filter predicting with the wheel input: the wheel-driven
  motion passes unfiltered, the rest is low-passed), a first-order low-pass
  of the published estimate, tighter per-axis estimate limits.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from mwmr_control.frames import wrap_angle
from mwmr_control.model import MecanumParams, rotation, wheel_to_body_jacobian
from mwmr_control.schema import param, validate_fields
from mwmr_control.validation import ConfigError, config_from_mapping, require_choice, require_int_range

_ABS_CAP = 1e3  # cap |s| inside powers so |s|^p cannot overflow [m or rad]

# Reason codes of observer events (``DisturbanceObserver.last_event``).
EVENT_RESET_JUMP = "observer_reset_jump"  # innovation beyond reset_jump_*: z_hat re-anchored on the measurement
EVENT_RESET_DIVERGENCE = "observer_reset_divergence"  # non-finite state: restarted from the measurement
EVENT_ESTIMATE_CAPPED = "estimate_capped"  # |f_hat_i| beyond its limit: clipped to it
EVENT_INPUT_REJECTED = "observer_input_rejected"  # non-finite pose or wheel speeds, or dt <= 0: sample skipped
EVENT_GAIN_LIMITED = "observer_gain_limited"  # L(s)/s beyond max_loop_gain / T: scaled down, adaptation frozen
OBSERVER_EVENTS = (EVENT_RESET_JUMP, EVENT_RESET_DIVERGENCE, EVENT_ESTIMATE_CAPPED, EVENT_INPUT_REJECTED,
                   EVENT_GAIN_LIMITED)


def saturation(s: np.ndarray, boundary_layer: float) -> np.ndarray:
    """``sat(s)`` of eq. (35): ``clip(s / chi, -1, 1)`` elementwise."""
    return np.clip(s / boundary_layer, -1.0, 1.0)


def _pow(base: float, exponent: float) -> float:
    """``base ** exponent`` for ``base >= 0``, ``exponent > 0``; inf on overflow (as numpy's power)."""
    try:
        return math.pow(base, exponent)
    except OverflowError:
        return math.inf


def _sign(x: float) -> float:
    """numpy's ``sign`` for a finite float: -1, 0 or 1."""
    return (x > 0.0) - (x < 0.0)


def signed_power(x: np.ndarray, exponent: float | np.ndarray) -> np.ndarray:
    """Sign-keeping power ``|x|^p sgn(x)`` (needed by ATSMDO with m/n = 2)."""
    return np.sign(x) * np.power(np.minimum(np.abs(x), _ABS_CAP), exponent)


# --------------------------------------------------------------------- configs
# Units are per axis: x and y in m, phi in rad (write rad for m on the third entry).


@dataclass(frozen=True)
class ObserverCommonConfig:
    """Options every law shares: fail-safe bounds (on) and noise handling (off, the paper's default).

    The law-specific configs below inherit these fields, so each law's block
    of ``observer_node`` carries them too (``avpsmo.reset_jump_m``...).
    """

    reset_jump_m: float = param(0.5, "re-anchor z_hat on the measured pose when the innovation |z - z_hat| on x or "
                                "y exceeds this (a pose jump, a far-off start); 0 = never", "m", lower=0.0,
                                upper=1e3)
    reset_jump_rad: float = param(0.5, "the same threshold on the heading innovation; 0 = never", "rad", lower=0.0,
                                  upper=10.0)
    estimate_limit_wheel_speed_rad_s: float = param(
        20.0, "|f_hat| per body axis is capped at the twist this wheel speed makes (r w, r w, r w / (L + l)): a "
        "larger disturbance cannot be compensated; set it to the base's wheel speed limit; 0 = no cap", "rad/s",
        lower=0.0, upper=1e4)
    estimate_limit: tuple[float, ...] | None = param(
        None, "optional tighter per-axis caps on |f_hat| (x, y, w) in base_link; unset: the wheel cap only",
        "m/s, m/s, rad/s", lower=0.0, upper=1e3, length=3, kind="float_list")
    max_loop_gain: float = param(1.9, "largest correction gain L(s)/s times the sample time T (the discrete observer "
                                 "diverges at 2); beyond it L is scaled down and adaptation stops; 0 = no limit",
                                 lower=0.0, upper=100.0)
    pose_filter_time_constant_s: float = param(
        0.0, "pose pre-filter: complementary filter that predicts with the wheel input and corrects with gain "
        "T / (tau + T), so what the wheels do not explain (disturbance, noise) is low-passed; 0 = off (paper)", "s",
        lower=0.0, upper=100.0)
    estimate_filter_time_constant_s: float = param(
        0.0, "first-order low-pass of the published estimate, gain T / (tau + T); 0 = off (paper)", "s",
        lower=0.0, upper=100.0)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class AvpsmoConfig(ObserverCommonConfig):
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
class DpsmoConfig(ObserverCommonConfig):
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
class SmdoConfig(ObserverCommonConfig):
    """SMDO of ref. [42] (§6.2: K1 = 3, K2 = 1; chi as eq. 36)."""

    k1: tuple[float, ...] = param((3.0, 3.0, 3.0), "K1 per axis (paper: 3)", "1/s", lower=0.0, upper=1e3, length=3)
    k2: tuple[float, ...] = param((1.0, 1.0, 1.0), "K2 per axis (paper: 1)", "m/s", lower=0.0, upper=1e3, length=3)
    boundary_layer: float = param(1.0, "boundary-layer thickness chi of sat(s / chi) (as AVPSMO)", "m",
                                  lower=0.0, upper=1e3, lower_open=True)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class AtsmdoConfig(ObserverCommonConfig):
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
class NesoConfig(ObserverCommonConfig):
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
    """Common propagation of every observer (see the module docstring), with its fail-safe bounds.

    Parameters
    ----------
    params : MecanumParams
        Nominal robot parameters (for ``B_bar`` and the estimate caps).
    config : instance of ``config_type``, optional
        The law's gains (the class's defaults when omitted).

    Attributes
    ----------
    resets : int
        Times the observer re-anchored or restarted itself (jump, divergence).
    estimate_rejections : int
        Updates whose estimate was capped or whose inputs were rejected.
    gain_limitations : int
        Updates whose correction gain was limited to ``max_loop_gain / T``.
    last_event : str or None
        Reason code of the latest update's event (``observer_reset_jump``,
        ``observer_reset_divergence``, ``estimate_capped``,
        ``observer_gain_limited``, ``observer_input_rejected``), None when
        it had none. A reset outranks a cap in the same update.
    estimate_body : numpy.ndarray, shape (3,)
        What :meth:`update` returned last (after the optional low-pass).
    raw_estimate_body : numpy.ndarray, shape (3,)
        The law's estimate before the low-pass (capped).
    """

    name = "base"
    config_type: type = NoObserverConfig
    #: True when the law's correction is a function L(s) that the gain limit may scale (not ATSMDO's).
    gain_limited_law = True

    def __init__(self, params: MecanumParams, config: Any = None) -> None:
        self.config = config if config is not None else self.config_type()
        self.params = params
        self._jr = wheel_to_body_jacobian(params)
        self._jr_rows = tuple(tuple(row) for row in self._jr.tolist())  # (3, 4) as floats for update()
        self.resets = 0
        self.estimate_rejections = 0
        self.gain_limitations = 0
        self.last_event: str | None = None
        self.estimate_cap = self._estimate_cap()
        self._estimate_cap_list = self.estimate_cap.tolist()
        self.reset()

    def _estimate_cap(self) -> np.ndarray:
        """Per-axis cap on ``|f_hat|`` (3,) [m/s, m/s, rad/s]; inf where there is none."""
        cap = np.full(3, np.inf)
        wheel = getattr(self.config, "estimate_limit_wheel_speed_rad_s", 0.0)
        if wheel > 0.0:
            speed = self.params.wheel_radius_m * wheel
            cap = np.array([speed, speed, speed / self.params.lever_m])
        tighter = getattr(self.config, "estimate_limit", None)
        if tighter is not None:
            cap = np.minimum(cap, np.asarray(tighter, dtype=float))
        return cap

    @property
    def initialised(self) -> bool:
        """True once a first pose has been seen."""
        return self._z_hat is not None

    def reset(self, pose: np.ndarray | None = None) -> None:
        """Start again; with a pose, take it as ``z_hat(0)`` (``s(0) = 0`` when it is the measured one).

        The event counters are kept: they count what the observer did by
        itself over its life (a caller's reset is the caller's to report).
        """
        self._z_hat = None if pose is None else np.asarray(pose, float).copy()
        self._filtered_pose = None if pose is None else self._z_hat.copy()
        self._correction = np.zeros(3)  # L(s) in world axes [m/s, m/s, rad/s]
        self._phi_prev = 0.0 if pose is None else float(pose[2])
        self.estimate_body = np.zeros(3)
        self.raw_estimate_body = np.zeros(3)
        self.sliding_variable = np.zeros(3)
        self._reset_law()

    def update(self, pose: np.ndarray, wheel_speeds: np.ndarray, sample_time_s: float) -> np.ndarray:
        """Advance one sample and return ``f_hat`` in the body frame (3,), always finite and capped.

        Parameters
        ----------
        pose : numpy.ndarray, shape (3,)
            ``z_k = (x [m], y [m], phi [rad])``.
        wheel_speeds : numpy.ndarray, shape (4,)
            ``v_{k-1}`` [rad/s], applied over the last sample.
        sample_time_s : float
            ``T`` [s] since the previous call.
        """
        self.last_event = None
        pose = np.asarray(pose, dtype=float)
        wheels = np.asarray(wheel_speeds, dtype=float)
        if self._z_hat is None:
            if not np.isfinite(pose).all():
                return self._reject_input()
            self.reset(pose)
            return self.estimate_body.copy()
        # Python floats on the way (three axes: numpy's per-call overhead was most of the step's cost).
        p, w = pose.tolist(), wheels.tolist()
        if not (all(map(math.isfinite, p)) and all(map(math.isfinite, w)) and sample_time_s > 0.0
                and math.isfinite(sample_time_s)):
            return self._reject_input()
        c = self.config
        dt = sample_time_s
        if getattr(c, "pose_filter_time_constant_s", 0.0) > 0.0:
            filtered, innovation = self._prefilter(pose, wheels, dt)
            m = filtered.tolist()
        else:
            m, innovation = p, None
        # z_hat propagates with the wheels' twist, rotated at the mid-sample heading, plus L(s).
        phi_mid = self._phi_prev + 0.5 * wrap_angle(m[2] - self._phi_prev)
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = self._jr_rows
        vx = a0 * w[0] + a1 * w[1] + a2 * w[2] + a3 * w[3]
        vy = b0 * w[0] + b1 * w[1] + b2 * w[2] + b3 * w[3]
        wz = c0 * w[0] + c1 * w[1] + c2 * w[2] + c3 * w[3]
        cos_mid, sin_mid = math.cos(phi_mid), math.sin(phi_mid)
        z, corr = self._z_hat.tolist(), self._correction.tolist()
        z0 = z[0] + dt * ((cos_mid * vx - sin_mid * vy) + corr[0])
        z1 = z[1] + dt * ((sin_mid * vx + cos_mid * vy) + corr[1])
        z2 = z[2] + dt * (wz + corr[2])
        s = np.array([m[0] - z0, m[1] - z1, wrap_angle(m[2] - z2)])
        if innovation is None:
            innovation = s
        if self._is_jump(innovation):
            return self._reanchor(pose)
        # Keep z_hat's heading next to the measurement (no 2 pi offsets).
        self._z_hat = np.array([z0, z1, m[2] - float(s[2])])
        self.sliding_variable = s
        saved = self._law_state()
        correction = self._law(s, dt)
        correction = self._limit_gain(s, correction, dt, saved)
        law = correction.tolist()
        if not (all(map(math.isfinite, law)) and self._law_finite()):
            return self._restart(pose, EVENT_RESET_DIVERGENCE)
        self._phi_prev = float(m[2])
        cos_m, sin_m = math.cos(m[2]), math.sin(m[2])
        body = (cos_m * law[0] + sin_m * law[1], -sin_m * law[0] + cos_m * law[1], law[2])  # D(phi)^T L
        estimate = np.array(body)
        if any(abs(v) > cap for v, cap in zip(body, self._estimate_cap_list)):
            estimate = np.clip(estimate, -self.estimate_cap, self.estimate_cap)
            # The propagation uses the capped value too, so z_hat cannot run away behind the cap.
            correction = rotation(m[2]) @ estimate
            self._on_capped()
            self.estimate_rejections += 1
            self.last_event = EVENT_ESTIMATE_CAPPED
        self._correction = correction
        self.raw_estimate_body = estimate
        self.estimate_body = self._low_pass(estimate, dt)
        return self.estimate_body.copy()

    # ------------------------------------------------------------ fail-safe
    def _is_jump(self, innovation: np.ndarray) -> bool:
        c = self.config
        limit_xy, limit_phi = getattr(c, "reset_jump_m", 0.0), getattr(c, "reset_jump_rad", 0.0)
        return bool((limit_xy > 0.0 and max(abs(innovation[0]), abs(innovation[1])) > limit_xy)
                    or (limit_phi > 0.0 and abs(innovation[2]) > limit_phi))

    def _reanchor(self, pose: np.ndarray) -> np.ndarray:
        """A pose jump: z_hat (and the pre-filter) restart at the measurement; the estimate is kept."""
        self._z_hat = pose.copy()
        self._filtered_pose = pose.copy()
        self._phi_prev = float(pose[2])
        self.sliding_variable = np.zeros(3)
        self._reanchor_law()
        self.resets += 1
        self.last_event = EVENT_RESET_JUMP
        return self.estimate_body.copy()

    def _restart(self, pose: np.ndarray, event: str) -> np.ndarray:
        """A broken state: start again from the measurement with a zero estimate and the initial gains."""
        self.reset(pose)
        self.resets += 1
        self.last_event = event
        return self.estimate_body.copy()

    def _reject_input(self) -> np.ndarray:
        self.estimate_rejections += 1
        self.last_event = EVENT_INPUT_REJECTED
        return self.estimate_body.copy()

    def _limit_gain(self, s: np.ndarray, correction: np.ndarray, dt: float, saved: Any) -> np.ndarray:
        """Scale axes whose gain ``L_i / s_i`` exceeds ``max_loop_gain / dt``; undo this update's adaptation."""
        limit = getattr(self.config, "max_loop_gain", 0.0)
        if limit <= 0.0 or not self.gain_limited_law:
            return correction
        scale = limit / dt
        if not any(abs(li) > scale * abs(si) for li, si in zip(correction.tolist(), s.tolist())):
            return correction
        bound = scale * np.abs(s)
        over = np.abs(correction) > bound
        self._restore_law_state(saved)
        self.gain_limitations += 1
        self.last_event = EVENT_GAIN_LIMITED
        return np.where(over, np.sign(correction) * bound, correction)

    # ------------------------------------------------------- noise options
    def _prefilter(self, pose: np.ndarray, wheels: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Complementary pose filter: predict with the wheels, correct with dt / (tau + dt).

        The wheel-driven motion passes without lag; what the wheels do not
        explain (the disturbance, and the noise) passes through a first-order
        low-pass of time constant tau. (Predicting with the estimate too would
        feed the observer its own correction back: it oscillates.)

        Returns the filtered pose and the raw innovation (measurement minus
        prediction), which the jump check uses, so a filtered jump is still seen.
        """
        previous = self._filtered_pose
        phi_mid = float(previous[2]) + 0.5 * wrap_angle(float(pose[2]) - float(previous[2]))
        predicted = previous + dt * (rotation(phi_mid) @ (self._jr @ wheels))
        innovation = pose - predicted
        innovation[2] = wrap_angle(innovation[2])
        gain = dt / (self.config.pose_filter_time_constant_s + dt)
        filtered = predicted + gain * innovation
        self._filtered_pose = filtered
        return filtered, innovation

    def _low_pass(self, estimate: np.ndarray, dt: float) -> np.ndarray:
        tau = getattr(self.config, "estimate_filter_time_constant_s", 0.0)
        if tau <= 0.0:
            return estimate
        return self.estimate_body + (dt / (tau + dt)) * (estimate - self.estimate_body)

    # ------------------------------------------------------------ law hooks
    def _reset_law(self) -> None:
        """Reset adaptive gains and internal states of the correction law."""

    def _reanchor_law(self) -> None:
        """Forget what depends on the old s history after a jump (adapted gains are kept)."""

    def _on_capped(self) -> None:
        """The estimate was capped (a law with an integrator stops it winding up)."""

    def _law_state(self) -> Any:
        """A copy of the adaptive state, restored when the gain limit acts (None: nothing adapts)."""
        return None

    def _restore_law_state(self, state: Any) -> None:
        """Undo this update's adaptation."""

    def _law_finite(self) -> bool:
        """True while the law's internal state is finite."""
        return True

    @abstractmethod
    def _law(self, s: np.ndarray, sample_time_s: float) -> np.ndarray:
        """Correction ``L(s)`` (3,) in world axes, after adapting gains."""

    def gains(self) -> dict[str, list[float]]:
        """Current (possibly adapted) gains, for diagnostics."""
        return {}

    def counters(self) -> dict[str, Any]:
        """The event counters and the last event, for diagnostics and metrics."""
        return {"observer_resets": self.resets, "estimate_rejections": self.estimate_rejections,
                "gain_limitations": self.gain_limitations, "last_event": self.last_event}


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
        """Eqs. (35)-(37) per axis on Python floats: the same arithmetic as :meth:`powers` and numpy, ~10x cheaper
        for three axes (numpy's per-call overhead dominated the observer step). Axis by axis:

        ``a = min(|s|, cap)``, ``sat = clip(s / chi, -1, 1)``, ``lambda1, lambda2`` of eq. (36), then the
        adaptive laws (37) over one sample (forward Euler) and ``L = K1 s + (K2 + K3 a^l1 + K4 a^l2) sat``.
        """
        c = self.config
        dt = sample_time_s
        k1, k2, k3, k4, law = [], [], [], [], []
        for i, si in enumerate(s.tolist()):
            a = min(abs(si), _ABS_CAP)
            sat = min(max(si / c.boundary_layer, -1.0), 1.0)
            lambda1 = c.eta1 * math.tanh(_pow(a, c.delta)) * a + c.eta2
            lambda2 = 0.5 * (c.eta3 + 1.0) + 0.5 * (c.eta3 - 1.0) * _sign(a - 1.0)
            pow1, pow2 = _pow(a, lambda1), _pow(a, lambda2)  # an overflow gives inf: the divergence check restarts
            g1 = float(self.k1[i]) + dt * c.xi[i] * si * si
            g2 = float(self.k2[i]) + dt * c.varsigma[i] * si * sat
            g3 = float(self.k3[i]) + dt * c.kappa[i] * pow1 * a
            g4 = float(self.k4[i]) + dt * c.sigma[i] * pow2 * a
            k1.append(g1), k2.append(g2), k3.append(g3), k4.append(g4)
            law.append(g1 * si + (g2 + g3 * pow1 + g4 * pow2) * sat)
        # New arrays every step (never in place): _law_state's saved ones stay intact.
        self.k1, self.k2, self.k3, self.k4 = np.array(k1), np.array(k2), np.array(k3), np.array(k4)
        return np.array(law)

    def _law_state(self) -> tuple[np.ndarray, ...]:
        return self.k1, self.k2, self.k3, self.k4

    def _restore_law_state(self, state: tuple[np.ndarray, ...]) -> None:
        # The adaptive laws replace the arrays (never update in place), so the saved ones are intact.
        self.k1, self.k2, self.k3, self.k4 = state

    def _law_finite(self) -> bool:
        # Gains only grow from positive values: their sum is finite exactly when each is.
        return math.isfinite(sum(self.k1.tolist()) + sum(self.k2.tolist()) + sum(self.k3.tolist())
                             + sum(self.k4.tolist()))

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
    gain_limited_law = False  # its estimate follows the measured rate, not a gain times s

    def _reset_law(self) -> None:
        self._e_prev = np.zeros(3)
        self.alpha_hat = np.zeros(3)

    def _reanchor_law(self) -> None:
        self._e_prev = np.zeros(3)  # s restarts at 0: no jump in e_dot

    def _on_capped(self) -> None:
        # The integral term must not wind up behind the cap.
        self.alpha_hat = np.clip(self.alpha_hat, -self.estimate_cap, self.estimate_cap)

    def _law_finite(self) -> bool:
        return bool(np.isfinite(self.alpha_hat).all() and np.isfinite(self._e_prev).all())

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
