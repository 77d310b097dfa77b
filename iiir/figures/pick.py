"""Notebook 08's figures: the real dot grid, planar maps' errors, the pick errors (Fig. 5)."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np


def dot_grid_photo(gray: np.ndarray, grid: np.ndarray, subset: Sequence[int]) -> plt.Figure:
    """A real photo of the dot grid with the measured centres; the 16 fitted dots ringed."""
    fig, ax = plt.subplots(figsize=(7, 5.4))
    ax.imshow(gray, cmap="gray")
    pts = grid.reshape(-1, 2)
    ax.plot(pts[:, 0], pts[:, 1], "+", color="tab:orange", ms=6, label="84 predicted dots")
    sub = grid[np.ix_(subset, subset)].reshape(-1, 2)
    ax.plot(
        sub[:, 0],
        sub[:, 1],
        "o",
        mfc="none",
        mec="tab:red",
        ms=9,
        mew=1.5,
        label="16 fitted dots (Kwon's 4 x 4)",
    )
    ax.plot(*grid[0, 0], "s", mfc="none", mec="tab:blue", ms=12, label="large dot: [0, 0]")
    ax.legend(fontsize=8, loc="lower right")
    ax.axis("off")
    return fig


def spacing_consistency(spacings, spreads, best: float) -> plt.Figure:
    """The target's position in the robot's base over all photos against the assumed spacing."""
    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.plot(spacings, spreads, "o-", color="k")
    ax.axvline(20.0, color="tab:red", ls="--", label="printed label: 20 mm")
    ax.axvline(25.4, color="tab:blue", ls="--", label="configured: 25.4 mm")
    ax.axvline(best, color="tab:green", ls=":", label=f"least spread: {best:.1f} mm")
    ax.set_xlabel("assumed dot spacing (mm)")
    ax.set_ylabel("target position spread (mm rms)")
    ax.legend(fontsize=8)
    return fig


def planar_errors(names: Sequence[str], table: list[dict], methods: Sequence[str]) -> plt.Figure:
    """Per photo, each planar method's mean error on the 84 dots it did not fit (log scale)."""
    fig, ax = plt.subplots(figsize=(11, 4))
    x = np.arange(len(names))
    w = 0.8 / len(methods)
    for k, m in enumerate(methods):
        ax.bar(x + (k - (len(methods) - 1) / 2) * w, [r[m][0] for r in table], w, label=m)
    ax.set_yscale("log")
    ax.set_xticks(x, names)
    ax.set_xlabel("photo")
    ax.set_ylabel("held-out mean error (mm)")
    ax.axhline(0.15, color="k", ls="--", lw=1, label="0.15 mm")
    ax.legend(fontsize=8, ncol=3)
    return fig


def pick_errors(runs: dict) -> plt.Figure:
    """Figs. 5 and 6 of Kwon et al.'s pick experiment reproduced: XY and Z errors per trial at
    each belt speed, the paper's pipeline and the improved one."""
    speeds = sorted({v for _, v in runs})
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for col, method in enumerate(("paper", "improved")):
        for v in speeds:
            rows, _ = runs[(method, v)]
            t = [r["trial"] for r in rows]
            axes[0, col].plot(
                t, [r["xy_error_mm"] for r in rows], "o-", ms=3, label=f"belt {v:g} mm/s"
            )
            axes[1, col].plot(
                t, [r["z_error_mm"] for r in rows], "o-", ms=3, label=f"belt {v:g} mm/s"
            )
        axes[0, col].set_title(f"{method}: X & Y positioning error (cf. Fig. 5)")
        axes[1, col].set_title(f"{method}: Z positioning error (cf. Fig. 6)")
        axes[1, col].set_xlabel("trial")
    for ax in axes[:, 0]:
        ax.axhspan(
            0, 4, color="0.9", zorder=0, label="Fig. 5's range" if ax is axes[0, 0] else None
        )
    axes[1, 0].axhspan(0, 16, color="0.95", zorder=0, label="Fig. 6's range")
    axes[0, 0].set_ylabel("error (mm)")
    axes[1, 0].set_ylabel("error (mm)")
    for ax in axes.ravel():
        ax.legend(fontsize=8)
    return fig


def pick_sources(sources: dict[str, tuple[float, float]]) -> plt.Figure:
    """The paper pipeline's mean XY and Z error with each error source alone, all, and none."""
    names = list(sources)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for ax, k, label in zip(axes, (0, 1), ("XY", "Z"), strict=True):
        ax.bar(range(len(names)), [sources[n][k] for n in names], color="tab:red")
        ax.set_xticks(range(len(names)), names, rotation=40, ha="right")
        ax.set_ylabel(f"mean {label} error (mm)")
        ax.set_title(f"{label}: each source alone")
    return fig
