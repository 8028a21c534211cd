"""Identifying the wheel drives from commanded vs measured wheel speeds.

Each wheel follows its command through a dead time ``d``, a deadband ``b``
(smaller commands leave the wheel stopped), and a velocity loop that is a
first-order lag ``tau`` with an acceleration limit ``a_max``:

    target(t) = u(t - d) if |u(t - d)| >= b else 0
    w_dot     = clip((target - w) / tau, -a_max, a_max)

with the command ``u`` held between its stamps. That is the structure of
the simulated drives (:mod:`mwmr_sim.drives`) and of most motor drivers'
velocity loops. The dead time is measured from the command's stamp, so it
includes the transport and processing delays of a real pipeline.

:func:`simulate_drive` solves this exactly, piece by piece between command
switches and samples; :func:`fit_drive` fits ``(tau, d[, a_max][, b])`` by
output-error least squares (simulate from the commands, compare with the
measurements), which noise on the measured speeds does not bias. Pure
numpy/scipy on arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from mwmr_sim.identify import MIN_DURATION_S, Estimate, IdentificationError

#: "No acceleration limit" [rad/s^2].
NO_LIMIT_RAD_S2 = 1e9
#: A wheel-command change smaller than this is not a step the fit can use [rad/s].
MIN_COMMAND_STEP_RAD_S = 0.2
#: An extra drive feature (acceleration limit, deadband) is kept when it cuts the squared error by this share.
FEATURE_GAIN = 0.05
#: Deadbands searched [rad/s].
DEADBAND_GRID_RAD_S = np.round(np.arange(0.0, 2.0001, 0.05), 3)


@dataclass(frozen=True)
class DriveDynamics:
    """One wheel drive (module docstring); all four are taken identical.

    Attributes
    ----------
    time_constant_s : float
        ``tau`` [s] (0: no lag).
    dead_time_s : float
        ``d`` [s].
    acceleration_limit_rad_s2 : float
        ``a_max`` [rad/s^2] (:data:`NO_LIMIT_RAD_S2`: none).
    deadband_rad_s : float
        ``b`` [rad/s].
    """

    time_constant_s: float
    dead_time_s: float = 0.0
    acceleration_limit_rad_s2: float = NO_LIMIT_RAD_S2
    deadband_rad_s: float = 0.0


def _advance(w: float, u: float, h: float, tau: float, a_max: float) -> tuple[float, float]:
    """Exact solution over ``h`` seconds at a constant target ``u`` (one wheel).

    While ``|u - w| > a_max tau`` the wheel ramps at ``a_max``; then it
    approaches ``u`` exponentially. Returns the speed after ``h`` [rad/s] and
    the angle turned [rad]. Plain floats: this is the fit's inner loop.
    """
    e = u - w
    sign = 1.0 if e > 0.0 else -1.0 if e < 0.0 else 0.0
    t_ramp = min(max((abs(e) - a_max * tau) / a_max, 0.0), h)
    w1 = w + sign * a_max * t_ramp
    area = w * t_ramp + 0.5 * sign * a_max * t_ramp * t_ramp
    rest = h - t_ramp
    e1 = u - w1
    if tau > 0.0:
        decay = math.exp(-rest / tau)
        return u - e1 * decay, area + u * rest - e1 * tau * (1.0 - decay)
    return (u if rest > 0.0 else w1), area + u * rest  # no lag: the ramp ends at the target


def simulate_drive(
    model: DriveDynamics,
    command_times_s: np.ndarray,
    commands: np.ndarray,
    sample_times_s: np.ndarray,
    initial_speeds: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Wheel speeds at the sample times and mean speeds between them.

    Parameters
    ----------
    model : DriveDynamics
    command_times_s : numpy.ndarray, shape (M,)
        Stamps of the commands, increasing [s]; each is held until the next.
    commands : numpy.ndarray, shape (M, W)
        Commanded speeds [rad/s] of W wheels (0 before the first stamp).
    sample_times_s : numpy.ndarray, shape (N,)
        Where the speeds are wanted, increasing [s].
    initial_speeds : numpy.ndarray, shape (W,), optional
        Speeds at ``sample_times_s[0]`` (default 0).

    Returns
    -------
    speeds : numpy.ndarray, shape (N, W)
        At the sample times [rad/s].
    mean_speeds : numpy.ndarray, shape (N - 1, W)
        Angle turned between consecutive samples over their spacing [rad/s].
    """
    ct = np.asarray(command_times_s, dtype=float) + model.dead_time_s
    u = np.asarray(commands, dtype=float)
    if model.deadband_rad_s > 0.0:
        u = np.where(np.abs(u) < model.deadband_rad_s, 0.0, u)
    st = np.asarray(sample_times_s, dtype=float)
    width = u.shape[1]
    tau, a_max = float(model.time_constant_s), float(model.acceleration_limit_rad_s2)
    # Pieces: the sample intervals, split where a (delayed) command switches.
    bounds = np.union1d(st, ct[(ct > st[0]) & (ct < st[-1])])
    active = (np.searchsorted(ct, bounds[:-1], side="right")).tolist()  # 0: before the first command
    interval = (np.searchsorted(st, bounds[:-1], side="right") - 1).tolist()
    ends_sample = np.isin(bounds[1:], st).tolist()
    targets = [[0.0] * width] + u.tolist()
    state = [0.0] * width if initial_speeds is None else [float(v) for v in initial_speeds]
    speeds = np.empty((len(st), width))
    speeds[0] = state
    areas = [[0.0] * width for _ in range(len(st) - 1)]
    row_index = 1
    for target_index, k, h, at_sample in zip(active, interval, np.diff(bounds).tolist(), ends_sample):
        target, row = targets[target_index], areas[k]
        for j in range(width):
            state[j], area = _advance(state[j], target[j], h, tau, a_max)
            row[j] += area
        if at_sample:
            speeds[row_index] = state
            row_index += 1
    return speeds, np.array(areas) / np.diff(st)[:, None]


def wheel_travel_from_drive(model: DriveDynamics, command_times_s: np.ndarray, commands: np.ndarray,
                            sample_times_s: np.ndarray, initial_speeds: np.ndarray | None = None) -> np.ndarray:
    """Angle each wheel turned between samples (N - 1, 4) [rad], predicted through the drives.

    The kinematic regressor when the log has wheel speeds only at the
    samples (no encoder angles): the commands through the identified drives.
    """
    _, means = simulate_drive(model, command_times_s, commands, sample_times_s, initial_speeds)
    return means * np.diff(np.asarray(sample_times_s, dtype=float))[:, None]


@dataclass
class DriveFit:
    """Result of :func:`fit_drive`.

    Attributes
    ----------
    time_constant, dead_time : Estimate
        ``tau`` [s] and ``d`` [s].
    acceleration_limit : Estimate or None
        ``a_max`` [rad/s^2] when the log shows the drives saturating; None otherwise.
    acceleration_shown_rad_s2 : float
        The largest acceleration the measurements show [rad/s^2]: without a
        fitted limit, the drives' limit is at least this.
    deadband_rad_s : float
        ``b`` [rad/s]: the smallest deadband of the best fit (0: none shown).
    deadband_range_rad_s : tuple of float or None
        The deadbands the log cannot tell apart from the best one (a profile
        interval at 95 %): commands inside it would pin ``b`` down. None when
        no deadband was fitted.
    rms_residual_rad_s : float
        RMS of measured - predicted wheel speed [rad/s].
    signal : str
        ``velocity`` (speeds at the samples) or ``position`` (mean speeds from encoder angles).
    model : DriveDynamics
        The fitted drive.
    time_s : numpy.ndarray, shape (N,)
    measured, predicted, commanded : numpy.ndarray, shape (N, 4)
        Wheel speeds [rad/s] (``position``: mean speeds over the sample ending at ``time_s``).
    """

    time_constant: Estimate
    dead_time: Estimate
    acceleration_limit: Estimate | None
    acceleration_shown_rad_s2: float
    deadband_rad_s: float
    deadband_range_rad_s: tuple[float, float] | None
    rms_residual_rad_s: float
    signal: str
    model: DriveDynamics
    time_s: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    commanded: np.ndarray


def held_values(times_s: np.ndarray, values: np.ndarray, at_s: np.ndarray) -> np.ndarray:
    """The held (zero-order) value of a stamped signal at ``at_s`` (0 before the first stamp), (N, W)."""
    idx = np.searchsorted(np.asarray(times_s, dtype=float), np.asarray(at_s, dtype=float), side="right") - 1
    return np.where(idx[:, None] >= 0, np.asarray(values, dtype=float)[np.maximum(idx, 0)], 0.0)


def _initial_guess(command_times: np.ndarray, commands: np.ndarray, times: np.ndarray, measured: np.ndarray,
                   max_dead_time_s: float) -> tuple[float, float]:
    """``(tau, d)`` from the discrete first-order model ``w_k+1 - w_k = c1 (u_k-n-1 - w_k) + c2 (u_k-n - w_k)``.

    One cheap linear regression per whole-sample delay ``n``; the best fit
    gives ``tau = -T / ln(1 - c1 - c2)`` and the fractional delay from ``c2``.
    It starts the exact output-error fit.
    """
    spacing = float(np.median(np.diff(times)))
    u = held_values(command_times, commands, times)
    best = (math.inf, 0.05, 0.0)
    for n in range(0, int(max_dead_time_s / spacing) + 1):
        k = np.arange(n + 1, len(times) - 1)
        if len(k) < 10:
            break
        y = (measured[k + 1] - measured[k]).ravel()
        x = np.column_stack([(u[k - n - 1] - measured[k]).ravel(), (u[k - n] - measured[k]).ravel()])
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        sse = float(np.sum((y - x @ coef) ** 2))
        c1, c2 = (float(c) for c in coef)
        gain = c1 + c2
        if sse < best[0] and 0.0 < gain < 1.0 and 0.0 < c2 <= gain:
            tau = -spacing / math.log(1.0 - gain)
            late = -tau * math.log(max(1.0 - c2, 1e-12))  # time from the fractional switch to the next sample
            best = (sse, tau, n * spacing + float(np.clip(spacing - late, 0.0, spacing)))
    return best[1], best[2]


def _variance_inflation(residuals: np.ndarray) -> float:
    """``(1 + rho) / (1 - rho)`` for AR(1)-like output-error residuals (rho: lag-1 autocorrelation), (N, W)."""
    r = residuals - residuals.mean(axis=0)
    den = float(np.sum(r * r))
    rho = float(np.clip(np.sum(r[1:] * r[:-1]) / den, 0.0, 0.95)) if den > 0 else 0.0
    return (1.0 + rho) / (1.0 - rho)


def fit_drive(
    command_times_s: np.ndarray,
    commands: np.ndarray,
    sample_times_s: np.ndarray,
    measured_speeds: np.ndarray | None = None,
    measured_positions: np.ndarray | None = None,
    max_dead_time_s: float = 0.5,
) -> DriveFit:
    """Fit the drive model (module docstring) to commanded vs measured wheel speeds.

    Parameters
    ----------
    command_times_s : numpy.ndarray, shape (M,)
        Command stamps [s].
    commands : numpy.ndarray, shape (M, 4)
        Commanded wheel speeds [rad/s].
    sample_times_s : numpy.ndarray, shape (N,)
        Stamps of the wheel measurements [s].
    measured_speeds : numpy.ndarray, shape (N, 4), optional
        Wheel speeds at the samples [rad/s] (``joint_states`` velocity).
    measured_positions : numpy.ndarray, shape (N, 4), optional
        Wheel angles [rad] (``joint_states`` position), used when no speeds are given.
    max_dead_time_s : float
        Largest dead time searched [s].

    Raises
    ------
    IdentificationError
        No measurements, too short, or commands that never step.
    """
    ct = np.asarray(command_times_s, dtype=float)
    cmd = np.asarray(commands, dtype=float)
    st = np.asarray(sample_times_s, dtype=float)
    if measured_speeds is not None and np.all(np.isfinite(measured_speeds)):
        signal, target = "velocity", np.asarray(measured_speeds, dtype=float)
        times = st
    elif measured_positions is not None and np.all(np.isfinite(measured_positions)):
        signal, times = "position", st[1:]
        target = np.diff(np.asarray(measured_positions, dtype=float), axis=0) / np.diff(st)[:, None]
    else:
        raise IdentificationError("no wheel measurements: joint_states carries neither finite velocities nor "
                                  "positions for the four wheels")
    if len(st) < 20 or st[-1] - st[0] < MIN_DURATION_S:
        raise IdentificationError(f"too short: {st[-1] - st[0]:.1f} s of wheel measurements; need at least "
                                  f"{MIN_DURATION_S:.0f} s (the calibration scenario takes 60 s)")
    if len(cmd) < 2 or np.count_nonzero(np.max(np.abs(np.diff(cmd, axis=0)), axis=1) > MIN_COMMAND_STEP_RAD_S) < 3:
        raise IdentificationError("no excitation: the wheel commands never change by more than "
                                  f"{MIN_COMMAND_STEP_RAD_S} rad/s, so the drives' lag and dead time cannot be seen; "
                                  "drive the calibration scenario (starts and stops)")
    guess_speeds = target if signal == "velocity" else np.vstack([target[:1], target])
    tau0, d0 = _initial_guess(ct, cmd, st, guess_speeds, max_dead_time_s)
    initial = guess_speeds[0]
    spacing = float(np.median(np.diff(st)))
    # The largest acceleration the measurements show (robust: 99.5th percentile of |dw/dt|).
    shown = float(np.percentile(np.abs(np.diff(target, axis=0)) / np.diff(times)[:, None], 99.5))

    def predict(model: DriveDynamics) -> np.ndarray:
        speeds, means = simulate_drive(model, ct, cmd, st, initial)
        return speeds if signal == "velocity" else means

    def model_of(theta: np.ndarray, with_limit: bool, deadband: float) -> DriveDynamics:
        return DriveDynamics(math.exp(theta[0]), float(theta[1]),
                             math.exp(theta[2]) if with_limit else NO_LIMIT_RAD_S2, deadband)

    def fit(x0: list[float], with_limit: bool, deadband: float):
        lower, upper = [math.log(1e-3), 0.0], [math.log(5.0), max_dead_time_s]
        scale, step = [0.3, 0.02], [1e-3, 1e-3]
        if with_limit:
            lower, upper = lower + [math.log(1e-2)], upper + [math.log(NO_LIMIT_RAD_S2)]
            scale, step = scale + [0.3], step + [1e-3]
        x0 = np.clip(x0, np.array(lower) + 1e-9, np.array(upper) - 1e-9)
        return least_squares(lambda th: (predict(model_of(th, with_limit, deadband)) - target).ravel(), x0,
                             bounds=(lower, upper), x_scale=scale, diff_step=step)

    # 1. lag and dead time; the dead time's cost has kinks at sample multiples, so start from three places.
    starts = sorted({float(np.clip(d, 0.0, max_dead_time_s)) for d in (d0, d0 - 0.5 * spacing, d0 + 0.5 * spacing)})
    chosen = min((fit([math.log(max(tau0, 2e-3)), d], False, 0.0) for d in starts), key=lambda s: s.cost)
    with_limit, deadband = False, 0.0
    # 2. an acceleration limit, kept when it explains clearly more than the lag alone and clips the response.
    if shown > 0.0:
        limited = fit([*chosen.x, math.log(shown)], True, 0.0)
        if limited.cost < (1.0 - FEATURE_GAIN) * chosen.cost and math.exp(limited.x[2]) < 1.5 * shown:
            chosen, with_limit = limited, True
    # 3. a deadband: a grid (the cost is a step function of it), then the other parameters again.
    base = model_of(chosen.x, with_limit, 0.0)
    costs = np.array([float(np.sum((predict(DriveDynamics(base.time_constant_s, base.dead_time_s,
                                                          base.acceleration_limit_rad_s2, b)) - target) ** 2))
                      for b in DEADBAND_GRID_RAD_S])
    best_band = float(DEADBAND_GRID_RAD_S[int(np.argmin(costs))])
    band_range = None
    if best_band > 0.0 and costs.min() < (1.0 - FEATURE_GAIN) * costs[0]:
        refit = fit(list(chosen.x), with_limit, best_band)
        if refit.cost < chosen.cost:
            chosen, deadband = refit, best_band
            # Profile interval: deadbands whose cost is within chi2_1(95 %) of the best, at the fitted noise level.
            sigma2 = 2.0 * refit.cost / max(len(refit.fun) - len(refit.x), 1) * \
                _variance_inflation(refit.fun.reshape(-1, target.shape[1]))
            inside = DEADBAND_GRID_RAD_S[costs <= costs.min() + 3.84 * sigma2]
            band_range = (float(inside.min()), float(inside.max()))
    theta, res = chosen.x, chosen.fun
    sigma2 = float(res @ res) / max(len(res) - len(theta), 1) * _variance_inflation(res.reshape(-1, target.shape[1]))
    try:
        cov = sigma2 * np.linalg.inv(chosen.jac.T @ chosen.jac)
    except np.linalg.LinAlgError:
        cov = np.full((len(theta), len(theta)), np.inf)
    model = model_of(theta, with_limit, deadband)
    tau = model.time_constant_s
    acceleration = None
    if with_limit:
        a = model.acceleration_limit_rad_s2
        acceleration = Estimate(a, a * math.sqrt(max(cov[2, 2], 0.0)))  # fitted in log a
    return DriveFit(
        time_constant=Estimate(tau, tau * math.sqrt(max(cov[0, 0], 0.0))),  # fitted in log tau
        dead_time=Estimate(model.dead_time_s, math.sqrt(max(cov[1, 1], 0.0))),
        acceleration_limit=acceleration,
        acceleration_shown_rad_s2=shown,
        deadband_rad_s=deadband,
        deadband_range_rad_s=band_range,
        rms_residual_rad_s=float(np.sqrt(np.mean(res**2))),
        signal=signal,
        model=model,
        time_s=times,
        measured=target,
        predicted=predict(model),
        commanded=held_values(ct, cmd, times - (1e-9 if signal == "position" else 0.0)),
    )
