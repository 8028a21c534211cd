"""Fit-quality figure of ``mwmr identify``: measured against predicted (Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mwmr_sim.calibrate import Calibration  # noqa: E402

WHEELS = ("w1 front-left", "w2 front-right", "w3 rear-left", "w4 rear-right")


def plot_calibration(cal: Calibration, path: Path, title: str) -> Path:
    """Kinematics (left: body-frame rates per sample) and drives (right), measured vs predicted.

    Left column: ``dx_b / T``, ``dy_b / T``, ``dphi / T`` measured (dots) and
    predicted by ``J_r(r, L + l)`` from the wheel travel (line). Right column:
    measured vs predicted wheel speed (all wheels, with the identity line),
    wheel 1 against time with its command, and a zoom on the largest command step.
    """
    k = cal.kinematics
    fig, axes = plt.subplots(3, 2, figsize=(14, 10))
    dt = np.median(np.diff(k.time_s)) if len(k.time_s) > 1 else 1.0
    names = ("v_x body [m/s]", "v_y body [m/s]", "omega [rad/s]")
    estimates = (f"r = {k.wheel_radius.text('m')}", f"r = {k.wheel_radius.text('m')}",
                 f"L + l = {k.lever.text('m')}")
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(k.time_s, k.measured[:, i] / dt, ".", ms=2.5, color="tab:gray", label="measured (pose increments)")
        ax.plot(k.time_s, k.predicted[:, i] / dt, "-", lw=1.0, color="tab:red", label=f"predicted, {estimates[i]}")
        ax.set_ylabel(names[i])
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    axes[0, 0].set_title("Kinematics: body velocity per sample")
    axes[-1, 0].set_xlabel("time [s]")
    d = cal.drive
    if d is None:
        for ax in axes[:, 1]:
            ax.text(0.5, 0.5, "drives not identified\n(needs joint_states and wheel_commands)", ha="center",
                    va="center", transform=ax.transAxes)
            ax.set_axis_off()
    else:
        ax = axes[0, 1]
        for j in range(4):
            ax.plot(d.predicted[:, j], d.measured[:, j], ".", ms=2, alpha=0.5, label=WHEELS[j])
        lim = float(np.max(np.abs(d.measured))) * 1.05 or 1.0
        ax.plot([-lim, lim], [-lim, lim], "k--", lw=1.0, label="measured = predicted")
        ax.set_xlabel("predicted wheel speed [rad/s]")
        ax.set_ylabel("measured wheel speed [rad/s]")
        limit = (f"a_max = {d.acceleration_limit.text('rad/s^2')}" if d.acceleration_limit is not None
                 else f"a_max >= {d.acceleration_shown_rad_s2:.1f} rad/s^2 (not reached)")
        ax.set_title(f"Drives: tau = {d.time_constant.text('s')}, d = {d.dead_time.text('s')}\n{limit}, "
                     f"RMS {d.rms_residual_rad_s:.3g} rad/s", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
        step = int(np.argmax(np.max(np.abs(np.diff(d.commanded, axis=0)), axis=1))) if len(d.commanded) > 1 else 0
        wheel = int(np.argmax(np.abs(np.diff(d.commanded, axis=0))[step])) if len(d.commanded) > 1 else 0
        for ax, window in ((axes[1, 1], None), (axes[2, 1], (d.time_s[step] - 0.5, d.time_s[step] + 1.5))):
            sel = slice(None) if window is None else (d.time_s >= window[0]) & (d.time_s <= window[1])
            j = 0 if window is None else wheel
            ax.step(d.time_s[sel], d.commanded[sel, j], where="post", color="k", lw=1.0, label="commanded")
            ax.plot(d.time_s[sel], d.measured[sel, j], "o" if window else ".", ms=3, color="tab:gray",
                    label=f"measured ({d.signal})")
            ax.plot(d.time_s[sel], d.predicted[sel, j], "-", color="tab:blue", lw=1.2, label="predicted (drive model)")
            ax.set_ylabel(f"{WHEELS[j]} [rad/s]")
            ax.set_xlabel("time [s]")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=7)
        axes[2, 1].set_title("largest command step", fontsize=9)
    fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
