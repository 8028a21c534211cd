"""Metrics of a run and the per-run CSV (shared by experiment, sim and report).

Definitions (also in the README):

* ``iae`` [x, y, phi]: ``sum_k |r_k - z_k| T`` [m s, m s, rad s].
* ``iae_disturbance`` [x, y, w]: ``sum_k |f_k - f_hat_k| T``.
* ``steady_max_abs_error``: ``max |r - z|`` per axis over ``t >= 20 s``.
* ``observer_convergence_s``: the first sample time after which the
  estimation error stays within 10 % of the disturbance's peak
  (``max_i,k |f_i,k|``) on every axis until the end; ``null`` for plain MPC.
* ``constraint_violations``: samples where ``|u| > u_max``, ``|du| > du_max``,
  ``|w| > w_max`` or ``|w_k - w_{k-1}| / dt_k > a_max`` (1e-9 tolerance),
  ``dt_k`` the time between the two commands' stamps (``T`` in lockstep and
  batch runs; before the first sample the command sent before it, zeros
  from rest).
* ``chattering_rad_s2``: total variation of the wheel commands per second,
  ``sum_k sum_i |w_i,k - w_i,k-1| / duration`` [rad/s^2] (what the drives
  and the gearboxes have to follow).
* ``non_finite_commands``: steps whose command was not finite (zeros sent).
* ``observer_resets``, ``estimate_rejections``, ``gain_limitations``: the
  observer's own fail-safe events (:mod:`mwmr_control.observers`).
* ``uncompensated_steps``: steps where a controller with an observer sent
  the plain MPC command (no estimate fed forward), for any reason;
  ``tracker_reasons`` counts every step the tracker did not report ``ok``.
* ``stale_odometry_steps``: control instants at which no new odometry sample
  had arrived (the controller reused the previous one).

Tracking errors use the true pose at ``t_k`` (the batch runner logs it; a
ROS log carries only the measured one, which equals it without noise or
delay).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mwmr_control.model import coupling_residual
from mwmr_control.frames import wrap_angle
from mwmr_sim.batch import RunLog
from mwmr_sim.scenario import Scenario

STEADY_STATE_START_S = 20.0
CONVERGENCE_FRACTION = 0.1
TOLERANCE = 1e-9
CSV_COLUMNS = ("t,x,y,phi,x_ref,y_ref,phi_ref,w1,w2,w3,w4,f_x,f_y,f_w,fhat_x,fhat_y,fhat_w").split(",")


def tracking_error(log: RunLog) -> np.ndarray:
    """``r - z`` (N, 3), heading wrapped to ``[-pi, pi)``."""
    err = log.reference[:, :3] - log.pose
    err[:, 2] = wrap_angle(err[:, 2])
    return err


def convergence_time(time_s: np.ndarray, error: np.ndarray, peak: float) -> float | None:
    """First time after which ``max_i |error_i| <= 0.1 peak`` holds to the end."""
    if peak <= 0.0:
        return 0.0
    outside = np.max(np.abs(error), axis=1) > CONVERGENCE_FRACTION * peak
    if not outside.any():
        return float(time_s[0])
    last = int(np.nonzero(outside)[0][-1])
    return float(time_s[last + 1]) if last + 1 < len(time_s) else None


def _command_intervals(log: RunLog, sample_time_s: float) -> np.ndarray:
    """Time between the commands in effect at consecutive samples [s] (N,), by their stamps.

    The controller limits the wheel acceleration over the time that really passed since its previous
    command. A real-time log's commands are ``T`` apart only on average (timer jitter: a rate over the
    nominal ``T`` would count a command 0.3 ms late as a violation), and its samples are the plant's
    ticks, which may be faster than the commands (50 Hz odometry, 10 Hz control). ``T`` for the first
    sample unless the log has the command before it, and ``T`` where the command did not change.
    """
    times = log.time_s if log.command_time_s is None else np.asarray(log.command_time_s, dtype=float)
    if not len(times):
        return np.zeros(0)
    first = times[0] - sample_time_s if log.previous_command_time_s is None else log.previous_command_time_s
    dt = np.diff(times, prepend=first)
    return np.where(dt > 0.0, dt, sample_time_s)


def run_metrics(log: RunLog, scenario: Scenario) -> dict[str, Any]:
    """All metrics of one run as plain JSON-able values."""
    t_s = scenario.sample_time_s
    err = tracking_error(log)
    steady = log.time_s >= STEADY_STATE_START_S
    est_err = log.disturbance - log.estimate
    peak = float(np.max(np.abs(log.disturbance))) if log.disturbance.size else 0.0
    mpc = scenario.mpc
    u_hi, u_lo = np.asarray(mpc.torque_max_n_m), np.asarray(mpc.torque_min_n_m)
    du_hi, du_lo = np.asarray(mpc.torque_rate_max_n_m), np.asarray(mpc.torque_rate_min_n_m)
    w = log.wheel_command
    before = np.zeros((1, 4)) if log.previous_wheel_command is None else np.reshape(log.previous_wheel_command, (1, 4))
    dw = np.diff(np.vstack([before, w]), axis=0) / _command_intervals(log, t_s)[:, None]
    violation = (
        np.any(log.torque > u_hi + TOLERANCE, axis=1)
        | np.any(log.torque < u_lo - TOLERANCE, axis=1)
        | np.any(log.torque_rate > du_hi + TOLERANCE, axis=1)
        | np.any(log.torque_rate < du_lo - TOLERANCE, axis=1)
        | np.any(np.abs(w) > scenario.limits.max_wheel_speed_rad_s + TOLERANCE, axis=1)
        | np.any(np.abs(dw) > scenario.limits.max_wheel_acceleration_rad_s2 + 1e-6, axis=1)
    )
    solve_ms = log.solve_time_s * 1e3
    step_ms = log.step_time_s * 1e3
    has_observer = log.controller != "mpc"
    duration = len(log.time_s) * t_s
    finite_w = np.where(np.isfinite(w), w, 0.0)
    chattering = float(np.sum(np.abs(np.diff(finite_w, axis=0)))) / duration if duration > 0 else 0.0
    if log.compensated is not None and has_observer:
        uncompensated = int(np.count_nonzero(~log.compensated))
    else:
        uncompensated = 0
    stale = int(np.count_nonzero(~log.fresh_odometry[1:])) if log.fresh_odometry is not None else 0
    return {
        "controller": log.controller,
        "run_index": log.run_index,
        "iae": (np.sum(np.abs(err), axis=0) * t_s).tolist(),
        "iae_disturbance": (np.sum(np.abs(est_err), axis=0) * t_s).tolist(),
        "steady_max_abs_error": (np.max(np.abs(err[steady]), axis=0) if steady.any() else np.zeros(3)).tolist(),
        "observer_convergence_s": convergence_time(log.time_s, est_err, peak) if has_observer else None,
        "max_abs_u": float(np.max(np.abs(log.torque))),
        "max_abs_du": float(np.max(np.abs(log.torque_rate))),
        "max_abs_wheel_speed": float(np.max(np.abs(w))),
        "constraint_violations": int(np.count_nonzero(violation)),
        "coupling_residual_max": float(np.max(np.abs(coupling_residual(w)))),
        "solve_time_ms": {"median": float(np.median(solve_ms)), "p99": float(np.percentile(solve_ms, 99))},
        "step_time_ms": {"median": float(np.median(step_ms)), "p99": float(np.percentile(step_ms, 99))},
        "solver_failures": int(np.count_nonzero(~log.solved)),
        "steps": int(len(log.time_s)),
        "chattering_rad_s2": chattering,
        "non_finite_commands": int(log.non_finite_commands) + int(np.count_nonzero(~np.all(np.isfinite(w), axis=1))),
        "observer_resets": int(log.observer_resets),
        "estimate_rejections": int(log.estimate_rejections),
        "gain_limitations": int(log.gain_limitations),
        "uncompensated_steps": uncompensated,
        "stale_odometry_steps": stale,
        "tracker_reasons": dict(log.tracker_reasons),
        "observer_events": _event_summary(log.observer_events),
    }


def _event_summary(events: list[tuple[float, str]]) -> dict[str, Any]:
    """``{code: {"count": n, "first_s": t}}`` of the observer's events."""
    out: dict[str, Any] = {}
    for time_s, code in events:
        entry = out.setdefault(code, {"count": 0, "first_s": float(time_s)})
        entry["count"] += 1
    return out


def write_run_csv(log: RunLog, path: Path) -> None:
    """One row per sample with :data:`CSV_COLUMNS`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data = np.column_stack(
        [log.time_s, log.pose, log.reference[:, :3], log.wheel_command, log.disturbance, log.estimate]
    )
    np.savetxt(path, data, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.10g")


def summarize(per_run: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per-controller medians over runs (and worst cases where they matter)."""
    out: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(r["controller"] for r in per_run):
        runs = [r for r in per_run if r["controller"] == name]
        conv = [r["observer_convergence_s"] for r in runs]
        out[name] = {
            "runs": len(runs),
            "median_iae_sum": float(np.median([sum(r["iae"]) for r in runs])),
            "median_iae_disturbance_sum": float(np.median([sum(r["iae_disturbance"]) for r in runs])),
            "max_steady_position_error_m": float(max(max(r["steady_max_abs_error"][:2]) for r in runs)),
            "max_steady_heading_error_rad": float(max(r["steady_max_abs_error"][2] for r in runs)),
            "max_observer_convergence_s": None if any(c is None for c in conv) else float(max(conv)),
            "constraint_violations": int(sum(r["constraint_violations"] for r in runs)),
            "coupling_residual_max": float(max(r["coupling_residual_max"] for r in runs)),
            "solver_failures": int(sum(r["solver_failures"] for r in runs)),
            "median_solve_time_ms": float(np.median([r["solve_time_ms"]["median"] for r in runs])),
            "median_steady_position_error_m": float(np.median([max(r["steady_max_abs_error"][:2]) for r in runs])),
            "median_steady_heading_error_rad": float(np.median([r["steady_max_abs_error"][2] for r in runs])),
            "median_chattering_rad_s2": float(np.median([r.get("chattering_rad_s2", 0.0) for r in runs])),
            "non_finite_commands": int(sum(r.get("non_finite_commands", 0) for r in runs)),
            "observer_resets": int(sum(r.get("observer_resets", 0) for r in runs)),
            "estimate_rejections": int(sum(r.get("estimate_rejections", 0) for r in runs)),
            "uncompensated_steps": int(sum(r.get("uncompensated_steps", 0) for r in runs)),
        }
    return out


def format_table(summary: dict[str, dict[str, Any]]) -> str:
    """A fixed-width table of :func:`summarize`'s output, units in the header."""
    header = (
        f"{'controller':<10} {'runs':>4} {'IAE [m s+rad s]':>15} {'IAE f [..]':>11} {'steady pos [mm]':>15} "
        f"{'steady yaw [mrad]':>17} {'conv. [s]':>9} {'viol.':>5} {'coupling':>9} {'fails':>5} {'solve [ms]':>10} "
        f"{'med. pos [mm]':>13} {'chatter [rad/s2]':>16} {'non-fin.':>8} {'resets':>6} {'rej.':>5} {'uncomp.':>7}"
    )
    lines = [header, "-" * len(header)]
    for name, s in summary.items():
        conv = "-" if s["max_observer_convergence_s"] is None else f"{s['max_observer_convergence_s']:.1f}"
        if name == "mpc":
            conv = "n/a"
        lines.append(
            f"{name:<10} {s['runs']:>4} {s['median_iae_sum']:>15.4f} {s['median_iae_disturbance_sum']:>11.4f} "
            f"{1e3 * s['max_steady_position_error_m']:>15.3f} {1e3 * s['max_steady_heading_error_rad']:>17.3f} "
            f"{conv:>9} {s['constraint_violations']:>5} {s['coupling_residual_max']:>9.1e} "
            f"{s['solver_failures']:>5} {s['median_solve_time_ms']:>10.4f} "
            f"{1e3 * s.get('median_steady_position_error_m', float('nan')):>13.3f} "
            f"{s.get('median_chattering_rad_s2', float('nan')):>16.3f} {s.get('non_finite_commands', 0):>8} "
            f"{s.get('observer_resets', 0):>6} {s.get('estimate_rejections', 0):>5} "
            f"{s.get('uncompensated_steps', 0):>7}"
        )
    return "\n".join(lines)
