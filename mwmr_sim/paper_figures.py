"""What the paper plots and ``plots.py`` did not: Figs. 14/16 and the actual wheel speeds of eq. (53).

* Figs. 14 and 16: the integral absolute tracking and estimation errors of
  one run *as they accumulate over time*, all controllers on one figure.
* Figs. 7-10: the paper plots the actual wheel speeds ``w_bar = w + J_v f``
  (eq. 53): the command ``w = w_nom - J_v f_hat`` plus what the disturbance
  adds, i.e. ``w_nom + J_v (f - f_hat)``. They converge to the reference's
  wheel speeds when the estimate is right. Plotted beside the commands.
* :func:`reference_coupling` checks the coupling constraint of piecewise
  wheel-speed references: case 2's second segment (1.5, 1, 1, 1.2) has
  w1 + w2 = 2.5 against w3 + w4 = 2.2. The inconsistent part lies along
  ``(1, 1, -1, -1)``, the null space of ``J_r``, so ``J_r`` drops it and the
  reference path is that of the projected speeds.

Functions take :class:`mwmr_sim.batch.RunLog` and write PNGs (Agg backend).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mwmr_control.model import (COUPLING_DIRECTION, MecanumParams, body_to_wheel_jacobian,  # noqa: E402
                                coupling_residual, project_to_feasible_wheels, wheel_to_body_jacobian,
                                world_to_body)
from mwmr_sim.batch import RunLog  # noqa: E402
from mwmr_sim.metrics import tracking_error  # noqa: E402
from mwmr_sim.plots import COLORS, _label, _save  # noqa: E402

WHEEL_NAMES = ("w1 front-left", "w2 front-right", "w3 rear-left", "w4 rear-right")


def cumulative_iae(log: RunLog, sample_time_s: float) -> np.ndarray:
    """``sum_{j <= k} |r_j - z_j| T`` (N, 3) [m s, m s, rad s]: Fig. 14's curves; the last row is the IAE."""
    return np.cumsum(np.abs(tracking_error(log)), axis=0) * sample_time_s


def cumulative_iae_disturbance(log: RunLog, sample_time_s: float) -> np.ndarray:
    """``sum_{j <= k} |f_j - f_hat_j| T`` (N, 3) [m, m, rad]: Fig. 16's curves."""
    return np.cumsum(np.abs(log.disturbance - log.estimate), axis=0) * sample_time_s


def actual_wheel_speeds(log: RunLog, params: MecanumParams) -> np.ndarray:
    """``w_bar = w + J_v f`` of eq. (53), (N, 4) [rad/s]: the command plus the disturbance's share.

    ``f`` is the true lumped disturbance in the body frame (the log's
    ``disturbance``; zero for a real base, where w_bar = w).
    """
    return log.wheel_command + log.disturbance @ body_to_wheel_jacobian(params).T


def reference_wheel_speeds(log: RunLog, params: MecanumParams) -> np.ndarray:
    """The reference robot's wheel speeds ``J_v D(phi_r)^T r_dot`` (N, 4) [rad/s] (coupling-consistent)."""
    jv = body_to_wheel_jacobian(params)
    twists = np.array([world_to_body(float(r[2]), r[3:6]) for r in log.reference])
    return twists @ jv.T


def plot_cumulative_iae(logs: Sequence[RunLog], sample_time_s: float, path: Path, title: str,
                        estimation: bool = False) -> Path:
    """Cumulative IAE over time per axis, every controller (Fig. 14; Fig. 16 with ``estimation``).

    Plain MPC has no estimate, so it is left out of the estimation figure.
    """
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    if estimation:
        names = ("IAE f_x [m]", "IAE f_y [m]", "IAE f_w [rad]")
        logs = [log for log in logs if log.controller != "mpc"]
    else:
        names = ("IAE x [m s]", "IAE y [m s]", "IAE phi [rad s]")
    for log in logs:
        curve = cumulative_iae_disturbance(log, sample_time_s) if estimation else cumulative_iae(log, sample_time_s)
        for i, ax in enumerate(axes):
            ax.plot(log.time_s, curve[:, i], lw=1.3, color=COLORS.get(log.controller),
                    label=f"{_label(log.controller)} ({curve[-1, i]:.3g})")
    for i, ax in enumerate(axes):
        ax.set_ylabel(names[i])
        ax.set_yscale("symlog", linthresh=1e-2)
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(loc="upper left", fontsize=7, ncol=2)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, path)


def plot_actual_wheel_speeds(logs: Sequence[RunLog], params: MecanumParams, path: Path, title: str) -> Path:
    """Actual wheel speeds ``w_bar`` of eq. (53) (solid) beside the commands ``w`` (dotted), one panel a wheel.

    The reference robot's wheel speeds (black dashed) are what ``w_bar``
    converges to when the estimate is right (the paper's Figs. 7-10).
    """
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    reference = reference_wheel_speeds(logs[0], params)
    for i, ax in enumerate(axes):
        ax.plot(logs[0].time_s, reference[:, i], "k--", lw=1.6, label="reference robot")
    for log in logs:
        actual = actual_wheel_speeds(log, params)
        color = COLORS.get(log.controller)
        for i, ax in enumerate(axes):
            ax.plot(log.time_s, actual[:, i], lw=1.1, color=color, label=f"{_label(log.controller)} actual w_bar")
            ax.plot(log.time_s, log.wheel_command[:, i], lw=0.8, ls=":", color=color,
                    label=f"{_label(log.controller)} command w")
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"{WHEEL_NAMES[i]} [rad/s]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=6, ncol=3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, path)


def reference_coupling(segments: Sequence[Sequence[float]], params: MecanumParams) -> list[dict[str, float]]:
    """Coupling check of wheel-speed reference segments (4 speeds each) [rad/s].

    Returns, per segment: ``w1 + w2``, ``w3 + w4``, the residual, the size of
    the component along the null-space direction ``(1, 1, -1, -1)`` of
    ``J_r`` and ``max |J_r w - J_r P w|`` (the twist the projection ``P``
    changes: 0 to rounding, so the path is unaffected), and the projected speeds.
    """
    jr = wheel_to_body_jacobian(params)
    out = []
    for w in segments:
        w = np.asarray(w, dtype=float)
        projected = project_to_feasible_wheels(w)
        out.append({
            "w1_plus_w2": float(w[0] + w[1]),
            "w3_plus_w4": float(w[2] + w[3]),
            "residual": float(coupling_residual(w)),
            "null_space_component": float(COUPLING_DIRECTION @ w / 4.0),
            "twist_change": float(np.max(np.abs(jr @ w - jr @ projected))),
            "projected": projected.tolist(),
        })
    return out


def write_paper_figures(logs: Sequence[RunLog], params: MecanumParams, sample_time_s: float, out_dir: Path,
                        scenario_name: str) -> list[Path]:
    """Figs. 14 and 16 and the eq. (53) wheel speeds for one run of every controller."""
    out_dir = Path(out_dir)
    run = logs[0].run_index if logs else 1
    suffix = f"{scenario_name}, run {run}"
    paths = [plot_cumulative_iae(logs, sample_time_s, out_dir / "cumulative_iae.png",
                                 f"Integral absolute tracking error over time ({suffix}; Fig. 14)"),
             plot_actual_wheel_speeds(logs, params, out_dir / "actual_wheel_speeds.png",
                                      f"Actual wheel speeds w_bar = w + J_v f (eq. 53) and commands ({suffix})")]
    if any(log.controller != "mpc" for log in logs):
        paths.append(plot_cumulative_iae(logs, sample_time_s, out_dir / "cumulative_iae_disturbance.png",
                                         f"Integral absolute estimation error over time ({suffix}; Fig. 16)",
                                         estimation=True))
    return paths
