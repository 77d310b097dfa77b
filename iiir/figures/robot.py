"""Notebook 06's figures: the followed path's joints, reach, sensitivity, encoders and lag."""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np


def joint_motion(
    times_s: np.ndarray,
    joints: np.ndarray,
    velocity: np.ndarray,
    velocity_limits: np.ndarray,
    title: str | None = None,
) -> plt.Figure:
    """The joints along a followed path and their speeds over their limits (notebooks 04
    and 06)."""
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    if title:
        fig.suptitle(title)
    axes[0].plot(times_s, np.degrees(joints))
    axes[0].set_ylabel("joint (deg)")
    # the legend above the joints' axes, clear of the curves
    axes[0].legend(
        [f"J{k + 1}" for k in range(joints.shape[1])],
        ncol=6,
        fontsize=8,
        frameon=False,
        loc="lower center",
        bbox_to_anchor=(0.5, 1.0),
    )
    axes[1].plot(times_s, np.abs(velocity) / velocity_limits)
    axes[1].axhline(1.0, color="k", ls=":", lw=0.8)
    axes[1].set_ylabel("|joint speed| / limit")
    axes[1].set_xlabel("time (s)")
    return fig


def reach_along_belt(x: np.ndarray, reach: dict, speed: float) -> plt.Figure:
    """Notebook 06: per arm, the largest joint speed over its limit while following the
    camera along the belt (:func:`iiir.inspect.timing.reachable_interval`'s output per arm)."""
    fig, ax = plt.subplots()
    for name, out in reach.items():
        ax.plot(x, np.where(out.reachable, out.speed_ratio, np.nan), label=name)
    ax.axhline(1.0, color="k", ls="--", label="joint speed limit")
    ax.set_yscale("log")
    ax.set(
        xlabel="camera x in R (mm)",
        ylabel=f"largest joint speed / its limit, following at {speed:.1f} mm/s",
    )
    ax.set_title("Where along the belt each arm can hold the camera on the plate")
    ax.legend()
    return fig


def sensitivity_along_window(xs, e_joint, e_link, manipulability) -> plt.Figure:
    """Notebook 06: the camera's RMS position error from joint offsets and link dimensions,
    and the manipulability, along the window."""
    fig, ax1 = plt.subplots()
    ax1.plot(xs, e_joint, label="joint offsets, 0.01 deg each")
    ax1.plot(xs, e_link, label="link dimensions, 0.05 mm each")
    ax1.set(xlabel="camera x in R (mm)", ylabel="RMS camera position error (mm)")
    ax2 = ax1.twinx()
    ax2.plot(xs, manipulability, "k:", label="manipulability")
    ax2.set_ylabel("manipulability (m, rad)")
    ax1.legend(loc="upper left")
    ax1.set_title("Sensitivity of the camera to the arm's errors along the window")
    return fig


def encoder_and_lag(study: dict[str, Any], speed: float) -> plt.Figure:
    """Notebook 06: encoder quantisation and servo lag
    (``iiir.studies.robot.encoder_lag_study``)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    c = study["counts"]
    axes[0].loglog(c, study["encoder_position_rms_mm"], "o-", label="position error RMS (mm)")
    axes[0].loglog(c, study["encoder_speed_rms_mm_s"], "s-", label="relative speed RMS (mm/s)")
    axes[0].set_xlabel("encoder counts per joint revolution")
    axes[0].set_title("Encoder quantisation")
    axes[0].legend()
    ms = np.asarray(study["taus_s"]) * 1e3
    axes[1].plot(ms, study["lag_position_mean_mm"], "o-", label="position error, mean (mm)")
    axes[1].plot(ms, study["lag_speed_mean_mm_s"], "s-", label="relative speed, mean (mm/s)")
    # the sampled first-order lag trails a ramp by V dt / (1 - exp(-dt / tau))
    dt, tau = 1 / study["rate_hz"], np.maximum(ms / 1e3, 1e-12)
    axes[1].plot(
        ms,
        np.where(ms > 0, speed * dt / (1 - np.exp(-dt / tau)), 0.0),
        "k--",
        label="V dt / (1 - exp(-dt/tau))",
    )
    axes[1].set_xlabel("servo time constant (ms)")
    axes[1].set_title("Servo lag: an offset, not a relative speed")
    axes[1].legend()
    return fig


def placement_manipulability(xs: np.ndarray, curves: dict[float, np.ndarray]) -> plt.Figure:
    """Notebook 06: the manipulability along the belt per lateral offset of the part."""
    fig, ax = plt.subplots()
    for dy, mm in curves.items():
        ax.plot(xs, mm, label=f"belt offset {dy:+.0f} mm")
    ax.set(xlabel="camera x in R (mm)", ylabel="manipulability (m, rad)")
    ax.set_title("Lateral placement of the part on the belt")
    ax.legend(fontsize=8)
    return fig
