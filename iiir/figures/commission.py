"""Notebook 11's figures: the commissioning's errors against its goals and its own uncertainty,
and the real eye-in-hand set's spread beside OpenCV's methods."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from iiir.figures.style import COLORS


def commissioning_errors(study, goals: dict[str, float], k: float = 2.0) -> plt.Figure:
    """Each quantity's |error| over the seeds (dots) and the procedure's k-std interval (bars),
    both in units of its goal (the line at 1)."""
    fig, ax = plt.subplots(figsize=(10, 4))
    names = list(goals)
    for i, q in enumerate(names):
        e = np.abs([s[q][0] for s in study]) / goals[q]
        sd = k * np.array([s[q][1] for s in study], float) / goals[q]
        x = i + np.linspace(-0.25, 0.25, len(e))
        ax.vlines(x, 0, sd, color="0.75", lw=3, label=f"{k:g} std" if i == 0 else None)
        ax.plot(x, e, "o", color=COLORS["improved"], ms=4, label="|error|" if i == 0 else None)
    ax.axhline(1.0, color=COLORS["bound"], ls="--", lw=1, label="goal")
    ax.set_xticks(range(len(names)), [n.replace(" (", "\n(") for n in names], fontsize=8)
    ax.set_ylabel("in units of the goal")
    ax.set_title("Commissioning on the twin: error against the truth, and the procedure's std")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


def handeye_spreads(rows: list[list]) -> plt.Figure:
    """The grid's centre in the base over the photos: mean and worst distance from its mean."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    y = np.arange(len(rows))
    ax.barh(y - 0.2, [r[1] for r in rows], 0.4, color=COLORS["improved"], label="mean")
    ax.barh(y + 0.2, [r[2] for r in rows], 0.4, color=COLORS["paper"], label="worst")
    ax.set_yticks(y, [r[0] for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("spread of the grid's centre in the base (mm)")
    ax.set_title("Real eye-in-hand set (industrial_calibration, 15 photos)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
