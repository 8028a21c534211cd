"""Calibrating a Mecanum base's kinematics from a recorded run (eqs. 2, 4, 47).

Pure numpy on arrays, so the synthetic tests and ``mwmr identify`` on a log
run the same estimator. Over one sample ``[t_k, t_k+1]`` the measured pose
increment, turned into the body frame at the mid heading, is

    dx_b = r a_k,   dy_b = r b_k,   dphi = (r / (L + l)) g_k

with ``a = (th1 + th2 + th3 + th4) / 4``, ``b = (-th1 + th2 + th3 - th4) / 4``,
``g = (-th1 + th2 - th3 + th4) / 4`` and ``th_i`` the angle wheel ``i`` turned
in the sample [rad] (``J_r`` of eq. 4 applied to the wheel travel). ``r`` and
``c = r / (L + l)`` enter linearly: both are found by least squares, and
``L + l = r / c``. ``L`` and ``l`` are not separable from kinematics (only
their sum enters ``J_r``). Pose noise enters the increments as a difference of
white noise (an MA(1) error); the standard errors model that explicitly
(:func:`_slope`).

The wheel drives are :mod:`mwmr_sim.identify_drive`. m, J_z, J_w and D_theta
are not identified at all: the wheels are speed-controlled, so they only
shape the MPC's internal model (tuning, not identification).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mwmr_control.frames import wrap_angle

#: Two-sided 95 % normal quantile for the confidence intervals.
Z95 = 1.959963984540054
#: Shortest log worth fitting [s].
MIN_DURATION_S = 10.0
#: Body travel needed before ``r`` is observable [m] (the calibration scenario drives ~8 m).
MIN_TRANSLATION_M = 0.5
#: Turning needed before ``r / (L + l)`` is observable [rad] (the calibration scenario turns ~6 rad).
MIN_ROTATION_RAD = 1.0
#: Delay [samples] of the regressors used as instruments (closed-loop data: see :func:`fit_kinematics`).
INSTRUMENT_LAG = 2


class IdentificationError(ValueError):
    """The data cannot support the fit; the message says what is missing (one line)."""


@dataclass(frozen=True)
class Estimate:
    """A fitted value with its standard error (same unit)."""

    value: float
    std: float

    @property
    def ci95(self) -> tuple[float, float]:
        """Two-sided 95 % confidence interval (normal approximation)."""
        return self.value - Z95 * self.std, self.value + Z95 * self.std

    def text(self, unit: str, scale: float = 1.0, digits: int = 4) -> str:
        """``value ± half-width (95 %) unit``, values multiplied by ``scale`` (below 1e-9 of the unit: 0)."""
        value, half = self.value * scale, Z95 * self.std * scale
        value, half = (0.0 if abs(v) < 1e-9 else v for v in (value, half))
        return f"{value:.{digits}g} ± {half:.2g} {unit} (95 %)"


# ------------------------------------------------------------------ kinematics
@dataclass
class KinematicFit:
    """Result of :func:`fit_kinematics`.

    Attributes
    ----------
    wheel_radius : Estimate
        Effective wheel radius ``r`` [m].
    lever : Estimate
        ``L + l`` [m] (half-length plus half-width).
    yaw_ratio : Estimate
        ``r / (L + l)`` [1], the directly fitted yaw coefficient.
    radius_forward, radius_lateral : Estimate or None
        ``r`` from the x rows and the y rows alone (None without that motion):
        a Mecanum base with worn rollers often rolls differently sideways.
    rms_residual : numpy.ndarray, shape (3,)
        RMS of measured - predicted body increments [m, m, rad].
    pose_noise_std : numpy.ndarray, shape (3,)
        White noise on the measured pose the residuals show (``sqrt(-gamma1)``
        of the increments) [m, m, rad]: x and y in the body frame.
    translation_m, rotation_rad : float
        Excitation: body travel and turning the wheels commanded over the log.
    time_s : numpy.ndarray, shape (M,)
        Mid times of the increments [s].
    measured, predicted : numpy.ndarray, shape (M, 3)
        Body-frame increments ``(dx_b [m], dy_b [m], dphi [rad])``.
    """

    wheel_radius: Estimate
    lever: Estimate
    yaw_ratio: Estimate
    radius_forward: Estimate | None
    radius_lateral: Estimate | None
    rms_residual: np.ndarray
    pose_noise_std: np.ndarray
    translation_m: float
    rotation_rad: float
    time_s: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray


def body_increments(pose: np.ndarray) -> np.ndarray:
    """Pose increments in the body frame at the mid heading.

    Parameters
    ----------
    pose : numpy.ndarray, shape (N, 3)
        Measured ``(x [m], y [m], phi [rad])``.

    Returns
    -------
    numpy.ndarray, shape (N - 1, 3)
        ``(dx_b [m], dy_b [m], dphi [rad])``; ``dphi`` wrapped to ``[-pi, pi)``.
    """
    pose = np.asarray(pose, dtype=float)
    d = np.diff(pose, axis=0)
    dphi = wrap_angle(d[:, 2])
    mid = pose[:-1, 2] + 0.5 * dphi
    c, s = np.cos(mid), np.sin(mid)
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], dphi])


def wheel_regressors(wheel_travel: np.ndarray) -> np.ndarray:
    """``(a, b, g)`` of the module docstring from the wheel angles turned per sample.

    Parameters
    ----------
    wheel_travel : numpy.ndarray, shape (M, 4)
        Angle each wheel turned in each sample [rad], order FL, FR, RL, RR.

    Returns
    -------
    numpy.ndarray, shape (M, 3)
        ``(a, b, g)`` [rad]; ``J_r(r, L + l) travel = (r a, r b, r g / (L + l))``.
    """
    t = np.asarray(wheel_travel, dtype=float)
    return 0.25 * np.column_stack([t.sum(axis=1), -t[:, 0] + t[:, 1] + t[:, 2] - t[:, 3],
                                   -t[:, 0] + t[:, 1] - t[:, 2] + t[:, 3]])


def _least_squares(x: np.ndarray, y: np.ndarray, z: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray,
                                                                                    np.ndarray]:
    """Instrumental-variable least squares ``y ~ x beta`` over M samples of k rows, its covariance, the pose noise.

    Parameters
    ----------
    x : numpy.ndarray, shape (M, k, p)
        Regressors.
    y : numpy.ndarray, shape (M, k)
    z : numpy.ndarray, shape (M, k, p), optional
        Instruments (default ``x``: ordinary least squares).

    Returns
    -------
    beta : numpy.ndarray, shape (p,)
        ``(Z^T X)^-1 Z^T y``.
    cov : numpy.ndarray, shape (p, p)
    pose_noise_std : numpy.ndarray, shape (k,)

    Notes
    -----
    The error model is that of odometry: white noise ``n`` on each *pose*
    (so ``n_j+1 - n_j`` on each increment) plus white model error ``v`` on
    each increment. Their variances follow from the residual
    autocovariances of each row, ``gamma1 = -var(n)`` and
    ``gamma0 = 2 var(n) + var(v)``. The error of ``beta`` is
    ``A^-1 sum_j z_j e_j`` (``A = Z^T X``) which, the differenced noise
    telescoping, has covariance ``A^-1 [var(n) sum_j dz_j dz_j^T + var(v) Z^T Z] A^-T``
    with ``dz_j = z_j - z_j-1`` (z padded with zeros at both ends): a long
    steady run pins ``beta`` down far better than white-noise formulas say.
    """
    z = x if z is None else z
    m, k, p = x.shape
    a_inv = np.linalg.inv(np.einsum("mkp,mkq->pq", z, x))
    beta = a_inv @ np.einsum("mkp,mk->p", z, y)
    residual = y - np.einsum("mkp,p->mk", x, beta)
    middle = np.zeros((p, p))
    noise = np.zeros(k)
    for j in range(k):
        zj, ej = z[:, j, :], residual[:, j]
        gamma0 = float(ej @ ej) / m
        gamma1 = float(ej[1:] @ ej[:-1]) / max(m - 1, 1)
        pose_noise = min(max(-gamma1, 0.0), 0.5 * gamma0)
        white = gamma0 - 2.0 * pose_noise
        # gamma0 - 2 |gamma1| is a small difference of two noisy estimates; keep it only when it
        # clearly exceeds its own sampling error, or it (times the large Z^T Z) swamps the estimate.
        if white < 3.0 * gamma0 / math.sqrt(m):
            white = 0.0
        dz = np.diff(np.vstack([np.zeros((1, p)), zj, np.zeros((1, p))]), axis=0)
        middle += pose_noise * dz.T @ dz + white * zj.T @ zj
        noise[j] = math.sqrt(pose_noise)
    return beta, a_inv @ middle @ a_inv.T, noise


def _lagged(values: np.ndarray, lag: int) -> np.ndarray:
    """``values`` delayed by ``lag`` samples along axis 0 (zeros first): the instruments."""
    out = np.zeros_like(values)
    if lag < len(values):
        out[lag:] = values[:len(values) - lag]
    return out


def _estimate(beta: np.ndarray, cov: np.ndarray, i: int) -> Estimate:
    return Estimate(float(beta[i]), math.sqrt(max(float(cov[i, i]), 0.0)))


def _window_sums(values: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Sums of per-sample ``values`` (N - 1, ...) over the intervals between consecutive ``windows`` indices."""
    cumulative = np.concatenate([np.zeros((1,) + values.shape[1:]), np.cumsum(values, axis=0)])
    return np.diff(cumulative[windows], axis=0)


def fit_kinematics(
    time_s: np.ndarray,
    pose: np.ndarray,
    wheel_travel: np.ndarray,
    nominal_radius_m: float = 0.05,
    nominal_lever_m: float = 0.6,
    windows: np.ndarray | None = None,
    instrument_lag: int = INSTRUMENT_LAG,
) -> KinematicFit:
    """Least-squares ``r`` and ``L + l`` from pose increments and wheel travel.

    Parameters
    ----------
    time_s : numpy.ndarray, shape (N,)
        Sample times [s].
    pose : numpy.ndarray, shape (N, 3)
        Measured poses ``(x [m], y [m], phi [rad])`` at ``time_s``.
    wheel_travel : numpy.ndarray, shape (N - 1, 4)
        Angle each wheel turned between consecutive samples [rad].
    nominal_radius_m, nominal_lever_m : float
        Nominal ``r`` and ``L + l`` [m], only to express the excitation in metres and radians.
    windows : numpy.ndarray of int, optional
        Sample indices bounding the increments that are fitted (default: every
        sample, one increment each). Longer windows (e.g. rest to rest,
        :func:`rest_boundaries`) suit a travel that is right only in total.
    instrument_lag : int
        The regressors delayed by this many samples are the instruments
        (0: ordinary least squares). See the notes.

    Notes
    -----
    The fit is in world axes: each window's measured displacement against the
    sum over its samples of ``D(phi_mid) J_r travel`` (measured mid
    headings, chord factor ``sin(h) / h`` with ``h = dphi / 2``), which is
    linear in ``r`` whatever the base did inside the window. With one sample
    per window it equals the body-frame fit of the module docstring.

    A calibration run is closed-loop: the controller answers the pose noise
    ``n_k`` with the command, hence the wheel travel, of sample k, while the
    increment's error is ``n_k+1 - n_k``. Ordinary least squares is then
    biased (+1.5 % on r with 1 cm of pose noise under the MPC). The
    regressors of ``instrument_lag`` samples earlier are correlated with the
    travel (the motion is smooth) but not with ``n_k`` or ``n_k+1``: as
    instruments they remove the bias.

    Raises
    ------
    IdentificationError
        Too short a log, or a rank-deficient regressor (no translation or no turning).
    """
    time_s = np.asarray(time_s, dtype=float)
    pose = np.asarray(pose, dtype=float)
    travel = np.asarray(wheel_travel, dtype=float)
    if pose.shape != (len(time_s), 3) or travel.shape != (len(time_s) - 1, 4):
        raise ValueError(f"shapes: time {time_s.shape}, pose {pose.shape}, travel {travel.shape}: "
                         "allowed (N,), (N, 3), (N - 1, 4)")
    duration = float(time_s[-1] - time_s[0]) if len(time_s) > 1 else 0.0
    if duration < MIN_DURATION_S or len(time_s) < 20:
        raise IdentificationError(f"too short: {duration:.1f} s ({len(time_s)} samples) of pose with wheel data; "
                                  f"need at least {MIN_DURATION_S:.0f} s (the calibration scenario takes 60 s)")
    if not (np.all(np.isfinite(travel)) and np.all(np.isfinite(pose))):
        raise ValueError("pose and wheel travel must be finite")
    inc = body_increments(pose)
    reg = wheel_regressors(travel)
    translation = float(np.sum(np.hypot(reg[:, 0], reg[:, 1]))) * nominal_radius_m
    rotation = float(np.sum(np.abs(reg[:, 2]))) * nominal_radius_m / nominal_lever_m
    missing = []
    if translation < MIN_TRANSLATION_M:
        missing.append(f"the wheels moved the base only {translation:.2f} m (need {MIN_TRANSLATION_M} m of "
                       "straight or diagonal runs), so r is not observable")
    if rotation < MIN_ROTATION_RAD:
        missing.append(f"the wheels turned the base only {rotation:.2f} rad (need {MIN_ROTATION_RAD} rad of turns), "
                       "so L + l cannot be separated from r")
    if missing:
        raise IdentificationError("no excitation (rank-deficient regressor): " + "; ".join(missing) +
                                  "; drive the calibration scenario (config/scenarios/calibration.yaml)")
    # Per-sample translation regressors in world axes: forward (a) and lateral (b) parts apart.
    half = 0.5 * inc[:, 2]
    safe = np.where(np.abs(half) > 1e-9, half, 1.0)
    chord = np.where(np.abs(half) > 1e-9, np.sin(safe) / safe, 1.0)
    mid = pose[:-1, 2] + half
    c, s = np.cos(mid), np.sin(mid)
    forward = np.stack([c * reg[:, 0], s * reg[:, 0]], axis=1) * chord[:, None]
    lateral = np.stack([-s * reg[:, 1], c * reg[:, 1]], axis=1) * chord[:, None]
    windows = np.arange(len(time_s)) if windows is None else np.asarray(windows, dtype=int)
    displacement = np.diff(pose[windows, :2], axis=0)
    turned = _window_sums(inc[:, 2], windows)
    forward_w, lateral_w = _window_sums(forward, windows), _window_sums(lateral, windows)
    forward_z = _window_sums(_lagged(forward, instrument_lag), windows)
    lateral_z = _window_sums(_lagged(lateral, instrument_lag), windows)
    beta_r, cov_r, xy_noise = _least_squares((forward_w + lateral_w)[:, :, None], displacement,
                                             (forward_z + lateral_z)[:, :, None])
    beta_c, cov_c, yaw_noise = _least_squares(_window_sums(reg[:, 2], windows)[:, None, None], turned[:, None],
                                              _window_sums(_lagged(reg[:, 2], instrument_lag), windows)[:, None, None])
    r, c_ratio = float(beta_r[0]), float(beta_c[0])
    r_est, c_est = _estimate(beta_r, cov_r, 0), _estimate(beta_c, cov_c, 0)
    lever = r / c_ratio
    # Delta method for L + l = r / c (the x-y rows and the yaw row have independent errors).
    lever_std = abs(lever) * math.hypot(r_est.std / r, c_est.std / c_ratio)
    radius_forward = radius_lateral = None
    reach = nominal_radius_m * np.sum(np.abs(reg[:, :2]), axis=0)
    if min(reach) > MIN_TRANSLATION_M / 2:  # both kinds of run present: a forward and a lateral radius
        beta2, cov2, _ = _least_squares(np.stack([forward_w, lateral_w], axis=2), displacement,
                                        np.stack([forward_z, lateral_z], axis=2))
        radius_forward, radius_lateral = _estimate(beta2, cov2, 0), _estimate(beta2, cov2, 1)
    predicted = np.column_stack([r * reg[:, :2] * chord[:, None], c_ratio * reg[:, 2]])
    rms = np.sqrt(np.mean((inc - predicted) ** 2, axis=0))
    return KinematicFit(r_est, Estimate(lever, lever_std), c_est, radius_forward, radius_lateral, rms,
                        np.concatenate([xy_noise, yaw_noise]), translation, rotation,
                        0.5 * (time_s[1:] + time_s[:-1]), inc, predicted)


def rest_boundaries(time_s: np.ndarray, wheel_speeds: np.ndarray, max_speed_rad_s: float = 0.3,
                    min_rest_s: float = 0.5) -> np.ndarray:
    """Indices of samples in the middle of rests (every wheel slower than ``max_speed_rad_s`` for ``min_rest_s``).

    Between two such samples the wheels start and stop at rest, so the angle
    a *linear* drive turned equals the angle its command asked for, whatever
    the lag: fitting the kinematics on these episodes instead of single
    samples removes the drives' lag from a commands-only fit.

    Parameters
    ----------
    time_s : numpy.ndarray, shape (N,)
    wheel_speeds : numpy.ndarray, shape (N, 4)
        Commanded (or measured) speeds [rad/s].

    Returns
    -------
    numpy.ndarray of int
        Increasing sample indices, the first and last sample included.
    """
    still = np.max(np.abs(np.asarray(wheel_speeds, dtype=float)), axis=1) < max_speed_rad_s
    marks = [0]
    k, n = 0, len(time_s)
    while k < n:
        if still[k]:
            j = k
            while j + 1 < n and still[j + 1]:
                j += 1
            if time_s[j] - time_s[k] >= min_rest_s:
                marks.append((k + j) // 2)
            k = j + 1
        else:
            k += 1
    marks.append(n - 1)
    return np.unique(np.array(marks))


def held_integral(times_s: np.ndarray, values: np.ndarray, at_s: np.ndarray) -> np.ndarray:
    """Integral from ``at_s[0]`` of a signal held between its stamps, at each of ``at_s``.

    Parameters
    ----------
    times_s : numpy.ndarray, shape (M,)
        Increasing stamps [s]; ``values[j]`` holds on ``[times_s[j], times_s[j + 1])``, 0 before the first.
    values : numpy.ndarray, shape (M, W)
    at_s : numpy.ndarray, shape (N,)
        Increasing times [s].

    Returns
    -------
    numpy.ndarray, shape (N, W)
        E.g. wheel angles [rad] from commanded speeds [rad/s] (drives that follow at once).
    """
    times_s = np.asarray(times_s, dtype=float)
    values = np.asarray(values, dtype=float)
    at_s = np.asarray(at_s, dtype=float)
    # Cumulative area at every stamp, then the partial piece up to each query time.
    area = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values[:-1] * np.diff(times_s)[:, None], axis=0)])
    idx = np.searchsorted(times_s, at_s, side="right") - 1
    inside = idx >= 0
    out = np.zeros((len(at_s), values.shape[1]))
    j = idx[inside]
    out[inside] = area[j] + values[j] * (at_s[inside] - times_s[j])[:, None]
    return out - out[0]


