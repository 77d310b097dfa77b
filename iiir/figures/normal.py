"""Notebook 03's figures: the normal's error against the fit radius and the noise."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np


def normal_vs_radius(table: list[list], model_err: float, n_scans: int) -> plt.Figure:
    """Notebook 03: RMS normal error against the fitting radius (rows as
    :func:`iiir.studies.normal.normal_by_radius`'), the carried model normal as a line."""
    t = np.asarray(table, float)
    fig, ax = plt.subplots()
    ax.plot(t[:, 0], t[:, 1], "o-", label="lsa plane fit")
    ax.plot(t[:, 0], t[:, 2], "s-", label="weighted plane fit")
    ax.axhline(
        model_err, color="tab:green", ls="--", label="model normal carried by the registration"
    )
    ax.set_yscale("log")
    ax.set(xlabel="fitting radius around P'_t (mm)", ylabel="RMS normal angle error (deg)")
    ax.set_title(f"The plate's normal, {n_scans} scans (the plate face is 80 x 60 mm)")
    ax.legend()
    return fig


def normal_robustness(curves: dict[str, dict[str, list[float]]]) -> plt.Figure:
    """Notebook 03: RMS normal error against the scanner's noise and its outliers (curves as
    :func:`iiir.studies.normal.normal_robustness`')."""
    fig, axes = plt.subplots(1, len(curves), figsize=(5.5 * len(curves), 3.8), squeeze=False)
    for ax, (label, c) in zip(axes[0], curves.items(), strict=True):
        for m in ("lsa", "weighted", "model"):
            ax.plot(c["values"], c[m], "o-", label=m)
        ax.set(xlabel=label, ylabel="RMS normal angle error (deg)")
        ax.legend()
    return fig
