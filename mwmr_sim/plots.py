"""Figures like the paper's (Figs. 3-16), from run logs and metrics.

Headless: uses matplotlib's Agg backend. Every axis carries a label with
units; every figure a legend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


from mwmr_control.model import MecanumParams, coupling_residual  # noqa: E402
from mwmr_sim.batch import RunLog  # noqa: E402
from mwmr_sim.metrics import tracking_error  # noqa: E402

LABELS = {"mpc": "MPC", "avpsmo": "AVPSMO-MPC", "dpsmo": "DPSMO-MPC", "smdo": "SMDO-MPC",
          "atsmdo": "ATSMDO-MPC", "neso": "NESO-MPC"}
COLORS = {"mpc": "tab:gray", "avpsmo": "tab:red", "dpsmo": "tab:blue", "smdo": "tab:green",
          "atsmdo": "tab:purple", "neso": "tab:orange"}


def _label(name: str) -> str:
    return LABELS.get(name, name)


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_trajectories(logs: Sequence[RunLog], path: Path, title: str) -> Path:
    """x-y path of each controller against the reference (Figs. 3, 13)."""
    fig, ax = plt.subplots(figsize=(7, 6))
    ref = logs[0].reference
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=2.0, label="reference")
    for log in logs:
        ax.plot(log.pose[:, 0], log.pose[:, 1], lw=1.2, color=COLORS.get(log.controller), label=_label(log.controller))
    ax.plot(*logs[0].pose[0, :2], "ko", ms=5, label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.axis("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def _finish_panels(fig: plt.Figure, axes: Sequence[plt.Axes], names: Sequence[str], title: str,
                   path: Path) -> Path:
    for ax, name in zip(axes, names):
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    return _save(fig, path)


def plot_tracking_errors(logs: Sequence[RunLog], path: Path, title: str) -> Path:
    """Tracking errors per axis against time (Figs. 4, 14)."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for log in logs:
        err = tracking_error(log)
        for i, ax in enumerate(axes):
            ax.plot(log.time_s, err[:, i], lw=1.0, color=COLORS.get(log.controller), label=_label(log.controller))
    return _finish_panels(fig, axes, ("x_r - x [m]", "y_r - y [m]", "phi_r - phi [rad]"), title, path)


def plot_disturbance_estimates(logs: Sequence[RunLog], path: Path, title: str) -> Path:
    """True lumped disturbance and each observer's estimate (Figs. 5, 15)."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    truth = logs[0]
    for i, ax in enumerate(axes):
        ax.plot(truth.time_s, truth.disturbance[:, i], "k-", lw=2.0, label="true f")
    for log in logs:
        if log.controller == "mpc":
            continue
        for i, ax in enumerate(axes):
            ax.plot(log.time_s, log.estimate[:, i], lw=1.0, color=COLORS.get(log.controller),
                    label=f"{_label(log.controller).replace('-MPC', '')} estimate")
    return _finish_panels(fig, axes, ("f_x [m/s]", "f_y [m/s]", "f_w [rad/s]"), title, path)


def plot_wheel_speeds(logs: Sequence[RunLog], path: Path, title: str) -> Path:
    """Commanded wheel speeds, one panel a wheel (Figs. 7-10)."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    names = ("w1 front-left", "w2 front-right", "w3 rear-left", "w4 rear-right")
    for log in logs:
        for i, ax in enumerate(axes):
            ax.plot(log.time_s, log.wheel_command[:, i], lw=1.0, color=COLORS.get(log.controller),
                    label=_label(log.controller))
    return _finish_panels(fig, axes, [f"{name} [rad/s]" for name in names], title, path)


def plot_coupling(logs: Sequence[RunLog], path: Path, title: str) -> Path:
    """Coupling check w1 + w2 = w3 + w4 (Fig. 6): both sums and the residual."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for log in logs:
        w = log.wheel_command
        color = COLORS.get(log.controller)
        axes[0].plot(log.time_s, w[:, 0] + w[:, 1], lw=1.5, color=color, label=f"{_label(log.controller)} w1 + w2")
        axes[0].plot(log.time_s, w[:, 2] + w[:, 3], lw=1.0, ls="--", color=color,
                     label=f"{_label(log.controller)} w3 + w4")
        axes[1].plot(log.time_s, coupling_residual(w), lw=1.0, color=color, label=_label(log.controller))
    axes[0].set_ylabel("wheel-speed sums [rad/s]")
    axes[1].set_ylabel("w1 + w2 - w3 - w4 [rad/s]")
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    return _save(fig, path)


def plot_iae_boxplots(per_run: Sequence[dict[str, Any]], path: Path, key: str, title: str, ylabel: str) -> Path:
    """Boxplots over Monte Carlo runs of an IAE metric, one panel an axis (Figs. 11, 12)."""
    controllers = list(dict.fromkeys(r["controller"] for r in per_run))
    if key == "iae_disturbance":
        controllers = [c for c in controllers if c != "mpc"] or controllers
        axis_names = ("x", "y", "w")
    else:
        axis_names = ("x", "y", "phi")
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.5))
    for i, ax in enumerate(axes):
        data = [[r[key][i] for r in per_run if r["controller"] == c] for c in controllers]
        box = ax.boxplot(data, patch_artist=True)
        for patch, name in zip(box["boxes"], controllers):
            patch.set_facecolor(COLORS.get(name, "white"))
            patch.set_alpha(0.6)
        ax.set_xticks(range(1, len(controllers) + 1), [_label(c).replace("-MPC", "") for c in controllers],
                      rotation=30)
        ax.set_title(f"{axis_names[i]}")
        ax.set_ylabel(ylabel)
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3, which="both")
    fig.suptitle(title)
    return _save(fig, path)


def write_all_figures(
    logs: Sequence[RunLog], per_run: Sequence[dict[str, Any]], out_dir: Path, scenario_name: str,
    robot: MecanumParams | None = None, sample_time_s: float | None = None,
) -> list[Path]:
    """Every figure for an experiment; returns the written paths.

    With ``robot`` and ``sample_time_s`` also the paper's Figs. 14 and 16
    (cumulative IAE) and the actual wheel speeds of eq. (53).
    """
    out_dir = Path(out_dir)
    run = logs[0].run_index if logs else 1
    suffix = f"{scenario_name}, run {run}"
    paths = [
        plot_trajectories(logs, out_dir / "trajectory.png", f"Trajectory tracking ({suffix})"),
        plot_tracking_errors(logs, out_dir / "tracking_errors.png", f"Tracking errors ({suffix})"),
        plot_wheel_speeds(logs, out_dir / "wheel_speeds.png", f"Wheel-speed commands ({suffix})"),
        plot_coupling(logs, out_dir / "coupling.png", f"Coupling constraint w1 + w2 = w3 + w4 ({suffix})"),
    ]
    if any(log.measured_pose is not None and np.any(log.measured_pose != log.pose) for log in logs):
        paths.append(plot_measurement_view(logs, out_dir / "measurement.png", f"What the controller saw ({suffix})"))
    if any(log.controller != "mpc" for log in logs):
        paths.append(plot_disturbance_estimates(logs, out_dir / "disturbance_estimates.png",
                                                f"Lumped disturbance and estimates ({suffix})"))
    runs = {r["run_index"] for r in per_run}
    if len(runs) > 1:
        paths.append(plot_iae_boxplots(per_run, out_dir / "iae_boxplot.png", "iae",
                                       f"Tracking IAE over {len(runs)} runs ({scenario_name})", "IAE [m s] / [rad s]"))
        paths.append(plot_iae_boxplots(per_run, out_dir / "iae_disturbance_boxplot.png", "iae_disturbance",
                                       f"Disturbance-estimation IAE over {len(runs)} runs ({scenario_name})",
                                       "IAE [m] / [rad]"))
    if robot is not None and sample_time_s is not None and logs:
        from mwmr_sim.paper_figures import write_paper_figures  # it imports this module

        paths += write_paper_figures(logs, robot, sample_time_s, out_dir, scenario_name)
    return paths


def plot_measurement_view(logs: Sequence[RunLog], path: Path, title: str) -> Path:
    """What the controller measured against the truth: pose error of the published pose, per axis."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for log in logs:
        if log.measured_pose is None:
            continue
        err = log.measured_pose - log.pose
        err[:, 2] = (err[:, 2] + np.pi) % (2 * np.pi) - np.pi
        for i, ax in enumerate(axes):
            ax.plot(log.time_s, err[:, i], lw=0.8, color=COLORS.get(log.controller), label=_label(log.controller))
    return _finish_panels(fig, axes, ("x_meas - x [m]", "y_meas - y [m]", "phi_meas - phi [rad]"),
                          f"{title}: measured minus true pose at t_k", path)


def plot_odometry_sources(runs: dict[str, RunLog], path: Path, title: str) -> Path:
    """One controller with each odometry source: path, what the observer estimates, true tracking error.

    Parameters
    ----------
    runs : dict of str to RunLog
        Odometry source name -> the run with it.
    """
    styles = {"measured_pose": ("tab:red", "-"), "wheel_odometry": ("tab:blue", "-")}
    fig = plt.figure(figsize=(12, 10))
    grid = fig.add_gridspec(4, 2)
    ax_path = fig.add_subplot(grid[:, 0])
    ref = next(iter(runs.values())).reference
    ax_path.plot(ref[:, 0], ref[:, 1], "k--", lw=2.0, label="reference")
    axes = [fig.add_subplot(grid[i, 1]) for i in range(4)]
    truth = next(iter(runs.values()))
    for i, name in enumerate(("f_x [m/s]", "f_y [m/s]", "f_w [rad/s]")):
        axes[i].plot(truth.time_s, truth.disturbance[:, i], "k-", lw=1.5, label="true f")
    for source, log in runs.items():
        color, _ = styles.get(source, ("tab:gray", "-"))
        ax_path.plot(log.pose[:, 0], log.pose[:, 1], color=color, lw=1.2, label=f"{source}: true path")
        if log.measured_pose is not None:
            ax_path.plot(log.measured_pose[:, 0], log.measured_pose[:, 1], color=color, lw=0.8, ls=":",
                         label=f"{source}: published pose")
        for i in range(3):
            axes[i].plot(log.time_s, log.estimate[:, i], color=color, lw=0.8, label=f"f_hat from {source}")
        err = tracking_error(log)
        axes[3].plot(log.time_s, np.hypot(err[:, 0], err[:, 1]), color=color, lw=1.0, label=source)
    for ax, name in zip(axes, ("f_x [m/s]", "f_y [m/s]", "f_w [rad/s]", "true |position error| [m]")):
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[3].legend(loc="upper left", fontsize=7)
    axes[3].set_xlabel("time [s]")
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("y [m]")
    ax_path.axis("equal")
    ax_path.grid(True, alpha=0.3)
    ax_path.legend(loc="best", fontsize=7)
    ax_path.set_title(title)
    return _save(fig, path)


def _sweep_axis(ax: plt.Axes, result: dict[str, Any], points: Sequence[Any], factor: str, key: str,
                scale: float = 1.0) -> None:
    from mwmr_sim.robustness import factor_curve

    for controller in result["controllers"]:
        levels, values = factor_curve(result["summary"], points, factor, controller, key)
        ax.plot(levels, [scale * v for v in values], "o-", color=COLORS.get(controller), label=_label(controller))
    base = result["base_levels"].get(factor)
    if base is not None:
        ax.axvline(base, color="k", lw=0.8, ls=":", label="base scenario")
    ax.grid(True, alpha=0.3, which="both")


def plot_sweep_factor(result: dict[str, Any], points: Sequence[Any], factor: str, path: Path) -> Path:
    """Median IAE and steady error against one factor's level, one line per controller."""
    from mwmr_sim.robustness import FACTORS

    info = FACTORS[factor]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    _sweep_axis(axes[0], result, points, factor, "median_iae")
    _sweep_axis(axes[1], result, points, factor, "median_steady_position_m", 1e3)
    axes[0].set_ylabel("median tracking IAE x + y + phi [m s + rad s]")
    axes[1].set_ylabel("median steady position error [mm]")
    for ax in axes:
        ax.set_xlabel(f"{info.label} [{info.unit}]")
        ax.set_yscale("log")
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(f"Robustness to {info.label} ({result['base_scenario']}, {len(result['seeds'])} seeds, "
                 "other factors at the base scenario's values)")
    return _save(fig, path)


def plot_sweep_overview(result: dict[str, Any], points: Sequence[Any], path: Path) -> Path:
    """Median IAE against every factor (one panel each), one line per controller."""
    from mwmr_sim.robustness import FACTORS

    factors = list(result["levels"])
    fig, axes = plt.subplots(1, len(factors), figsize=(4.2 * len(factors), 4.5), squeeze=False)
    for ax, factor in zip(axes[0], factors):
        _sweep_axis(ax, result, points, factor, "median_iae")
        info = FACTORS[factor]
        ax.set_xlabel(f"{info.label} [{info.unit}]", fontsize=8)
        ax.set_yscale("log")
    axes[0][0].set_ylabel("median tracking IAE [m s + rad s]")
    axes[0][0].legend(loc="best", fontsize=7)
    fig.suptitle(f"Robustness campaign on {result['base_scenario']}: one factor at a time")
    return _save(fig, path)
