"""Notebook 04's figures: the box and robot windows along the belt."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np


def window_timeline(camera_x0: float, speed: float, working_range_x, box, robot) -> plt.Figure:
    """Notebook 04: P'_c,x(t) (Eq. (9)) against the box working range, the box window
    (Eqs. (10)-(11)) and the robot's own window."""
    t = np.linspace(0.0, 80.0, 400)
    x = camera_x0 + speed * t  # Eq. (9)
    fig, ax = plt.subplots()
    ax.plot(t, x, "k-", label="P'_c,x(t) (Eq. (9))")
    ax.axhspan(*working_range_x, color="tab:blue", alpha=0.15, label="box working range")
    ax.axvspan(box.t1, box.t2, color="tab:blue", alpha=0.15)
    ax.axvspan(robot.t1, robot.t2, color="tab:orange", alpha=0.2, label="robot window")
    for tt, name in ((box.t1, "t1"), (box.t2, "t2")):
        ax.axvline(tt, color="tab:blue", ls="--")
        ax.text(tt, x.min(), f" {name} = {tt:.1f} s", color="tab:blue", va="bottom")
    ax.set_xlabel("time from the scan (s)")
    ax.set_ylabel("camera X in R (mm)")
    ax.set_title(f"The time window of the paper's plate (V = {speed:.1f} mm/s)")
    ax.legend(loc="upper left")
    return fig


def box_vs_robot_windows(rows: np.ndarray, placed: int) -> plt.Figure:
    """Notebook 04: the box window against the robot's, per placement and belt speed (rows
    as :func:`iiir.studies.window.window_trials`')."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for speed in np.unique(rows[:, 0]):
        sel = rows[:, 0] == speed
        axes[0].scatter(rows[sel, 3], rows[sel, 6], label=f"V = {speed:.1f} mm/s", s=15)
        axes[1].scatter(rows[sel, 1], rows[sel, 4], s=15)
    lim = np.nanmax(rows[:, [3, 6]])
    axes[0].plot([0, lim], [0, lim], "k:")
    axes[0].set(xlabel="box window duration (s)", ylabel="robot window duration (s)")
    axes[0].legend(fontsize=8)
    axes[1].set(xlabel="box t1 (s)", ylabel="robot t1 (s)")
    fig.suptitle(f"{placed} random placements of the plate")
    return fig
