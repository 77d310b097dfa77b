"""Notebook 01's figures: the calibration positions, Table 1, the fits' errors."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np


def calibration_positions(p_in_robot: np.ndarray, q_in_robot: np.ndarray) -> plt.Figure:
    """Fig. 2: the end effector's positions and the transformed scanned ones, in R."""
    fig = plt.figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(
        *p_in_robot.T, facecolors="none", edgecolors="tab:red", s=30, label="end effector R_P_i"
    )
    ax.scatter(
        *q_in_robot.T, marker="x", color="tab:blue", s=20, label="transformed scan R_T_S S_Q_i"
    )
    ax.set(xlabel="X (mm)", ylabel="Y (mm)", zlabel="Z (mm)")
    ax.legend(loc="upper left")
    ax.set_title("Fig. 2 (reproduced): calibration positions in R")
    return fig


def residual_histogram(
    values: np.ndarray, label: str, number: int, paper_std=None, paper_mean=None
) -> plt.Figure:
    """Figs. 3-6: the residuals of one axis (or their Euclidean norm) with the paper's normal
    density (its std) or its mean."""
    fig, ax = plt.subplots(figsize=(5.0, 3.4))
    ax.hist(values, bins=15, density=True, color="tab:blue", alpha=0.7, label="reproduced (LSA)")
    if paper_std is not None:
        x = np.linspace(-4 * paper_std, 4 * paper_std, 200)
        density = np.exp(-0.5 * (x / paper_std) ** 2) / (paper_std * np.sqrt(2 * np.pi))
        ax.plot(x, density, "k--", label=f"paper std {paper_std} mm")
    if paper_mean is not None:
        ax.axvline(paper_mean, color="k", ls="--", label="paper mean")
    ax.set(xlabel=f"{label} error (mm)", ylabel="density")
    ax.set_title(
        f"Fig. {number} (reproduced): {label} errors, "
        f"mean {values.mean():.4f}, std {values.std(ddof=1):.4f} mm"
    )
    ax.legend()
    return fig


def table1_spread(spread: dict, paper_table: dict, bundled: dict) -> plt.Figure:
    """Notebook 01: how Table 1's statistics vary over simulated experiments, the paper's and
    the bundled run's marked (``iiir.twin.calibration.residual_statistics_spread``)."""
    fig, axes = plt.subplots(1, 4, figsize=(11, 2.8))
    for ax, key in zip(axes, ["x", "y", "z", "euclidean"], strict=True):
        stat = "std" if key != "euclidean" else "mean"
        ax.hist(spread[key][stat], bins=25, color="0.7")
        ax.axvline(paper_table[key][stat], color="k", ls="--", label="paper")
        ax.axvline(bundled[key][stat], color="tab:blue", label="bundled run")
        ax.set_title(f"{key} {stat} (mm)")
    axes[0].legend()
    return fig


def calibration_error_curves(
    xs, curves: dict[str, list[float]], xlabel: str, title: str, log: bool = True
) -> plt.Figure:
    """Notebook 01: RMS transformation error per fit and the Cramer-Rao bound against N or the
    noise's anisotropy (curves as ``iiir.studies.calibration.calibration_error_curves``)."""
    fig, ax = plt.subplots()
    plot = ax.loglog if log else ax.plot
    for m, style in [("lsa", "o-"), ("rigid", "s-"), ("weighted", "^-"), ("crb", "k--")]:
        plot(xs, curves[m], style, label=m if m != "crb" else "Cramer-Rao bound")
    ax.set(xlabel=xlabel, ylabel="RMS transformation error (mm)")
    ax.set_title(title)
    ax.legend()
    return fig


def residual_histograms(residuals: np.ndarray, paper_table: dict) -> dict[str, plt.Figure]:
    """Figs. 3-6 by their file names: the X, Y, Z residuals against the paper's std, the
    Euclidean ones against its mean."""
    out = {}
    axes = [("x", "X"), ("y", "Y"), ("z", "Z"), ("euclidean", "Euclidean")]
    for k, (key, label) in enumerate(axes):
        if key == "euclidean":
            fig = residual_histogram(
                np.linalg.norm(residuals, axis=1), label, 6, paper_mean=paper_table[key]["mean"]
            )
        else:
            fig = residual_histogram(
                residuals[:, k], label, 3 + k, paper_std=paper_table[key]["std"]
            )
        out[f"01_fig{3 + k}_error_{key}"] = fig
    return out


def calibration_error_vs_n(ns, curves, trials: int) -> plt.Figure:
    """Notebook 01: the fits' RMS error against the number of calibration points."""
    title = f"Transformation error over the inspection range ({trials} trials per N)"
    return calibration_error_curves(ns, curves, "calibration points N", title)


def calibration_error_vs_anisotropy(ratios, curves) -> plt.Figure:
    """Notebook 01: the fits' RMS error (N = 100) as the scanner's depth noise grows."""
    return calibration_error_curves(
        ratios,
        curves,
        "depth noise / lateral noise (sigma_z / sigma_x)",
        "N = 100: the weighted fit gains as the scanner grows anisotropic",
        log=False,
    )
