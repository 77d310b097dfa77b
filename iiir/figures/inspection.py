"""Notebooks 05 and 07's figures: Table 2's series, per-run spreads, the error budget."""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np


def table2_series(runs: dict[str, Any], number: int) -> plt.Figure:
    """Figs. 11-14: one run of each method over time and as a histogram (11: relative
    movement, 12: absolute relative speed, 13: the mark's area, 14: the area's error)."""
    from iiir import paper
    from iiir.figures.style import COLORS

    labels = {
        11: "relative movement between images (mm)",
        12: "absolute relative speed (mm/s)",
        13: "area of the mark (mm^2)",
        14: "error of the area (mm^2)",
    }
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.4), gridspec_kw={"width_ratios": [2, 1]})
    for method, r in runs.items():
        move = np.linalg.norm(np.diff(r.centers_mm, axis=0), axis=1)
        values = {
            11: (r.times_s[1:], move),
            12: (r.times_s[1:], move / np.diff(r.times_s)),
            13: (r.times_s, r.areas_mm2),
            14: (r.times_s, r.areas_mm2 - paper.MARK_AREA_MM2),
        }[number]
        color = COLORS.get(method, None)
        a.plot(*values, "o-", ms=3, color=color, label=f"{method} method")
        y = values[1][np.isfinite(values[1])]
        b.hist(y, bins=15, color=color, alpha=0.6, label=f"{method} method")
    if number == 13:
        a.axhline(paper.MARK_AREA_MM2, color="k", ls=":", label="true area")
    a.set_xlabel("time from the scan (s)")
    a.set_ylabel(labels[number])
    b.set_xlabel(labels[number])
    a.legend(fontsize=8)
    fig.suptitle(f"Fig. {number} (reproduced): (a) over time, (b) histogram")
    return fig


def per_run_histograms(per_run: dict[str, np.ndarray]) -> plt.Figure:
    """How Table 2 varies from one inspection to the next: each run's mean relative speed and
    mean area error, per method, against the paper's."""
    from iiir import paper

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for m, v in per_run.items():
        axes[0].hist(v[:, 0], bins=10, alpha=0.6, label=m)
        axes[1].hist(v[:, 1], bins=10, alpha=0.6, label=m)
    axes[0].axvline(
        paper.TABLE2["relative_speed_mm_s"]["average"], color="k", ls="--", label="paper"
    )
    axes[1].axvline(
        paper.TABLE2["area_error_percent"]["average"], color="k", ls="--", label="paper"
    )
    axes[0].set_xlabel("mean relative speed of a run (mm/s)")
    axes[1].set_xlabel("mean area error of a run (%)")
    axes[0].legend()
    return fig


def budget_bars(results: dict[str, dict[str, tuple[float, float]]]) -> plt.Figure:
    """Each error source alone, and all together: relative speed and area error per method."""
    from iiir import paper
    from iiir.figures.style import COLORS

    names = list(next(iter(results.values())))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    width = 0.4
    for k, (m, res) in enumerate(results.items()):
        x = np.arange(len(names)) + (k - 0.5) * width
        axes[0].bar(x, [res[n][0] for n in names], width, color=COLORS.get(m), label=m)
        axes[1].bar(x, [res[n][1] for n in names], width, color=COLORS.get(m), label=m)
    axes[0].axhline(
        paper.TABLE2["relative_speed_mm_s"]["average"], color="k", ls="--", label="paper, Table 2"
    )
    axes[1].axhline(
        paper.TABLE2["area_error_percent"]["average"], color="k", ls="--", label="paper, Table 2"
    )
    for ax, label in zip(axes, ("mean relative speed (mm/s)", "mean area error (%)"), strict=True):
        ax.set_xticks(range(len(names)), names, rotation=35, ha="right")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    fig.suptitle("Each error source alone, and all together")
    return fig


def calibration_for_blur(deltas_deg, simulated_mm_s, speed_mm_s: float) -> plt.Figure:
    """The calibration rotation accuracy a blur budget needs: asin(60 b / V), and the
    simulated blur of a misaligned belt."""
    from iiir.figures.style import COLORS

    budgets = np.linspace(0.2, 10.0, 100)  # um per frame
    fig, ax = plt.subplots()
    need = np.degrees(np.arcsin(np.minimum(60 * budgets / 1000 / speed_mm_s, 1.0)))
    ax.plot(budgets, need, "k-", label="required: asin(60 b / V)")
    ax.plot(
        np.array(simulated_mm_s) * 1000 / 60,
        deltas_deg,
        "o",
        color=COLORS["paper"],
        label="simulated: misalignment -> blur",
    )
    ax.set_xlabel("blur budget at 60 fps (um per frame)")
    ax.set_ylabel("calibration rotation accuracy needed (deg)")
    ax.set_title(f"Calibration accuracy for a blur budget (V = {speed_mm_s} mm/s)")
    ax.legend()
    return fig
