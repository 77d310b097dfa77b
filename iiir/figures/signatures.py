"""Notebook 09's figures: signatures drawn on silhouettes, the paper's ROC, the rates."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np


def signatures_drawn(shapes: Sequence[tuple[str, np.ndarray]]) -> plt.Figure:
    """Each silhouette with its centroid, MIA, polar rulers (from the MIA) and linear offset
    rulers; below it the improved recognizer's signature channels."""
    from iiir.signatures import blobs as sig_blobs
    from iiir.signatures import improved as sig_improved

    fig, axes = plt.subplots(2, len(shapes), figsize=(4.2 * len(shapes), 7.5))
    axes = np.atleast_2d(axes).reshape(2, -1)
    for k, (name, img) in enumerate(shapes):
        b = sig_blobs.blob_from_image(img)
        ax = axes[0, k]
        ax.imshow(sig_blobs._binary(img), cmap="gray_r", alpha=0.35)
        c = b.contour
        ax.plot(*np.vstack([c, c[:1]]).T, color="0.2", lw=1)
        ang = (
            np.arctan2(b.mia[1], b.mia[0])
            + 2 * np.pi * np.arange(sig_blobs.N_RULERS) / sig_blobs.N_RULERS
        )
        r = sig_blobs.polar_signature(b, normalize=False)
        for a, length in zip(ang, r, strict=True):
            ax.plot(
                [b.centroid[0], b.centroid[0] + length * np.cos(a)],
                [b.centroid[1], b.centroid[1] + length * np.sin(a)],
                color="tab:blue",
                lw=0.7,
            )
        along = (c - b.centroid) @ b.mia
        lo, hi = along.min(), along.max()
        normal = np.array([-b.mia[1], b.mia[0]])
        for f in sig_blobs.OFFSETS:
            o = b.centroid + (lo + f * (hi - lo)) * b.mia
            t = sig_blobs._ray_hits(c, o, np.stack([normal, -normal]))
            reach = [np.nanmax(np.where(np.isfinite(x) & (x > 0), x, np.nan)) for x in t]
            ends = [o + reach[0] * normal, o - reach[1] * normal]
            ax.plot(*np.array(ends).T, color="tab:orange", lw=1.2)
        ax.annotate(
            "",
            b.centroid + 0.9 * r[0] * b.mia,
            b.centroid,
            arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 2},
        )
        ax.set_title(f"{name}: polar (blue), linear offset (orange), MIA (red)", fontsize=9)
        ax.set_aspect("equal")
        ax.axis("off")
        sig = sig_improved.improved_signature(b)
        labels = ["centroid distance"] + [f"triangle area, 1/{s}" for s in sig_improved.TAR_SCALES]
        for row, label in zip(sig, labels, strict=True):
            axes[1, k].plot(row, lw=1, label=label)
        axes[1, k].set_xlabel("outline point (of 128, by arc length)")
        axes[1, k].legend(fontsize=7)
    axes[1, 0].set_ylabel("improved signature")
    return fig


def paper_roc(roc: dict[float, dict], default: float = 95.0) -> plt.Figure:
    """The paper's rule over its tolerance at each percentage of verification: known shapes
    recognized against unknown ones wrongly accepted (leave-one-out), the default marked."""
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for v, r in roc.items():
        curve = np.array(r["curve"])
        style = {"lw": 2.5, "color": "k"} if v == default else {"lw": 1}
        ax.plot(1 - curve[:, 2], curve[:, 1], "-o", ms=3, label=f"verification {v:g} %", **style)
        if v == default:
            ax.plot(
                1 - r["leave_one_object_out_void"],
                r["leave_one_out_top1"],
                "r*",
                ms=16,
                label=f"calibrated: tolerance {r['tolerance']:.2f}",
            )
    ax.set_xlabel("unknown parts accepted (1 - void)")
    ax.set_ylabel("known parts recognized (top-1)")
    ax.set_title("The paper's tolerance and verification rule (MPEG-7, leave-one-out)")
    ax.legend(fontsize=8)
    return fig


def recognition_rates(loo: dict[str, dict], held_out: dict[str, tuple[float, float]]) -> plt.Figure:
    """Per method: leave-one-out top-1 and leave-one-object-out void, and the held-out splits'
    known right and unknown void."""
    methods = list(loo)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
    x = np.arange(len(methods))
    for ax, (title, a, b) in zip(
        axes,
        (
            (
                "leave-one-out (600 shapes)",
                [loo[m]["leave_one_out_top1"] for m in methods],
                [loo[m]["leave_one_object_out_void"] for m in methods],
            ),
            (
                "held-out instances 8-10 and 10 unseen classes",
                [held_out.get(m, (np.nan, np.nan))[0] for m in methods],
                [held_out.get(m, (np.nan, np.nan))[1] for m in methods],
            ),
        ),
        strict=True,
    ):
        ax.bar(x - 0.2, a, 0.4, label="known: recognized (top-1)")
        ax.bar(x + 0.2, b, 0.4, label="unknown: void")
        ax.axhline(0.9, color="k", ls="--", lw=1, label="goal 90 %")
        ax.set_xticks(x, methods, rotation=15)
        ax.set_title(title, fontsize=10)
    axes[0].set_ylabel("share")
    axes[0].legend(fontsize=8)
    return fig
