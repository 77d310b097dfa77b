"""Notebook 02's figures: the part library, a registered scan, the labelled study."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from iiir.figures.style import plot_mesh, set_equal_3d
from iiir.frames import apply_transform


def parts_gallery(parts: dict[str, Any]) -> plt.Figure:
    """Fig. 7a: each part's mesh, its target P_t and the direction to the camera (Eq. (6))."""
    n = len(parts)
    cols = 3
    fig = plt.figure(figsize=(4 * cols, 3.5 * ((n + cols - 1) // cols)))
    for k, (name, part) in enumerate(parts.items()):
        ax = fig.add_subplot((n + cols - 1) // cols, cols, k + 1, projection="3d")
        plot_mesh(ax, part.vertices, part.triangles)
        t, c = part.target_in_model, part.camera_in_model()
        ax.scatter(*t, color="tab:red", s=30)
        ax.plot(*np.stack([t, t + 0.25 * (c - t)]).T, color="tab:blue")
        ax.set_title(f"{name} (d = {part.standoff_mm:.0f} mm)")
        ax.set_axis_off()
    fig.suptitle("Fig. 7a (reproduced): part models, targets and the direction to the camera")
    return fig


def registration_scene(
    scan_points: np.ndarray,
    model,
    model2scanner: np.ndarray,
    target: np.ndarray,
    camera: np.ndarray,
    title: str,
) -> plt.Figure:
    """Fig. 7b: the scan, the registered model and the carried target with its camera ray."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    pts = scan_points[:: max(1, len(scan_points) // 4000)]
    ax.scatter(*pts.T, s=0.5, color="tab:blue", label="scan (S)")
    samples = apply_transform(model2scanner, model.coverage_samples(4.0)[0])
    ax.scatter(*samples.T, s=0.5, color="0.6", label="registered model")
    # a small marker in the plot; the legend's stays small too (markerscale is per artist)
    ax.scatter(
        *target,
        color="tab:red",
        s=25,
        depthshade=False,
        zorder=10,
        label="P'_t = T_ICP P_t (Eq. (7))",
    )
    ax.plot(
        *np.stack([target, target + 0.3 * (camera - target)]).T,
        color="tab:red",
        label="towards the camera",
    )
    set_equal_3d(ax, samples)
    ax.invert_zaxis()
    ax.set(xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)")
    # the legend below the axes, so it covers none of the scene
    legend = fig.legend(loc="lower center", ncol=2, frameon=False)
    for handle in legend.legend_handles:
        if hasattr(handle, "set_sizes"):
            handle.set_sizes([20])
    fig.subplots_adjust(bottom=0.12)
    ax.set_title(title)
    return fig


def study_bars(summary: list[dict], sources: Sequence[str], methods: Sequence[str]) -> plt.Figure:
    """Per data source and method: right poses (success), ok and right, and wrong ok."""
    fig, axes = plt.subplots(1, len(sources), figsize=(4.2 * len(sources), 3.8), squeeze=False)
    width = 0.8 / 3
    for ax, src in zip(axes[0], sources, strict=True):
        rows = {s["method"]: s for s in summary if s["source"] == src}
        ms = [m for m in methods if m in rows]
        x = np.arange(len(ms))
        ax.bar(x - width, [rows[m]["success"] for m in ms], width, label="right pose")
        ax.bar(x, [rows[m]["ok_and_right"] or 0.0 for m in ms], width, label="ok and right")
        wrong = [(rows[m]["wrong_ok"] or 0) / rows[m]["n"] for m in ms]
        ax.bar(x + width, wrong, width, color="tab:red", label="wrong pose reported ok")
        ax.set_xticks(x, ms, rotation=20)
        ax.set_ylim(0, 1.05)
        ax.set_title(f"{src} ({rows[ms[0]]['n']} scans)")
    axes[0, 0].set_ylabel("share of scans")
    # one legend for all panels, below them, so it covers no bar
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False)
    fig.suptitle("Registration by data source: reference = Open3D's tutorial pipeline (no status)")
    fig.subplots_adjust(top=0.82, bottom=0.25, wspace=0.25)
    return fig


def noise_curve(rows: list[dict]) -> plt.Figure:
    """Right-pose rate against the twin scanner's noise (times Table 1's): each method over
    all parts, and, for a single method, each part too."""
    fig, ax = plt.subplots(figsize=(6, 3.8))
    methods = sorted({r["method"] for r in rows})
    models = sorted({r["model"] for r in rows})

    def curve(sub, **style):
        scales = sorted({r["noise_scale"] for r in sub})
        rate = [np.mean([r["right"] for r in sub if r["noise_scale"] == s]) for s in scales]
        ax.plot(scales, rate, **style)

    for method in methods:
        sub = [r for r in rows if r["method"] == method]
        curve(sub, marker="o", lw=2, label=f"{method}, all parts")
        if len(methods) == 1 and len(models) > 1:
            for m in models:
                curve([r for r in sub if r["model"] == m], lw=0.8, alpha=0.6, label=m)
    ax.set_xscale("log")
    ax.set_xlabel("scanner noise (x the twin's, Table 1)")
    ax.set_ylabel("right pose (10 deg, 10 mm)")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("The twin: the paper's pipeline against the scanner's noise")
    return fig
