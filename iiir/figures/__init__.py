"""The paper's figures and the studies' plots, one function each (the notebooks call these).

Every function takes the data it draws, returns the matplotlib figure, and
leaves saving to :func:`iiir.figures.style.savefig`, so a notebook cell is a call and
a save.
"""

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


def signatures_drawn(shapes: Sequence[tuple[str, np.ndarray]]) -> plt.Figure:
    """Each silhouette with its centroid, MIA, polar rulers (from the MIA) and linear offset
    rulers; below it the improved recognizer's signature channels."""
    from iiir import signatures as S

    fig, axes = plt.subplots(2, len(shapes), figsize=(4.2 * len(shapes), 7.5))
    axes = np.atleast_2d(axes).reshape(2, -1)
    for k, (name, img) in enumerate(shapes):
        b = S.blob_from_image(img)
        ax = axes[0, k]
        ax.imshow(S._binary(img), cmap="gray_r", alpha=0.35)
        c = b.contour
        ax.plot(*np.vstack([c, c[:1]]).T, color="0.2", lw=1)
        ang = np.arctan2(b.mia[1], b.mia[0]) + 2 * np.pi * np.arange(S.N_RULERS) / S.N_RULERS
        r = S.polar_signature(b, normalize=False)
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
        for f in S.OFFSETS:
            o = b.centroid + (lo + f * (hi - lo)) * b.mia
            t = S._ray_hits(c, o, np.stack([normal, -normal]))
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
        sig = S.improved_signature(b)
        labels = ["centroid distance"] + [f"triangle area, 1/{s}" for s in S.TAR_SCALES]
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
    """Figs. 5 and 6 of the seed's pick experiment reproduced: XY and Z errors per trial at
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


def plant_timeline(
    events: list[dict], stations: Sequence[str], killed_at: float | None = None
) -> plt.Figure:
    """Each station's work (bars: a part's step, from its start to its end, labelled with the
    part) and its link (lost, stalled), over the batch's time; the kill marked."""
    t0 = min(e["time"] for e in events)
    fig, ax = plt.subplots(figsize=(12, 1.2 + 0.9 * len(stations)))
    row = {s: k for k, s in enumerate(stations)}
    open_work: dict[str, tuple[float, str]] = {}
    for e in sorted(events, key=lambda e: e["time"]):
        s, kind, t = e["station"], e["kind"], e["time"] - t0
        if s not in row:
            continue
        if kind == "station: started part":
            open_work[s] = (t, str(e["detail"]).strip('"'))
        elif kind in ("station: done part", "station: aborted") and s in open_work:
            start, token = open_work.pop(s)
            color = "tab:green" if kind == "station: done part" else "tab:red"
            ax.barh(row[s], t - start, left=start, height=0.5, color=color, alpha=0.8)
            ax.text(start + 0.02, row[s], token.split("#")[0], va="center", fontsize=7)
        elif kind in ("station lost", "station stalled"):
            ax.plot(t, row[s], "kx", ms=10, mew=2)
            ax.annotate(kind.split()[1], (t, row[s] + 0.3), fontsize=8)
        elif kind in ("connected", "reconnected"):
            ax.plot(t, row[s], "|", color="tab:blue", ms=14, mew=2)
    for s, (start, _) in open_work.items():  # work cut off by the station's loss
        ax.barh(row[s], 0.3, left=start, height=0.5, color="tab:red", alpha=0.5)
    if killed_at is not None:
        ax.axvline(killed_at - t0, color="tab:red", ls="--", label="SIGKILL")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_yticks(range(len(stations)), stations)
    ax.set_xlabel("time since the supervisor started (s)")
    ax.set_title("The batch: each bar a part's step (green done, red cut off); x a station lost")
    return fig


# --------------------------------------------------------------------------- the time window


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


# --------------------------------------------------------------------------- the normal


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


# --------------------------------------------------------------------------- the 6R robot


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
    """Notebook 06: encoder quantisation and servo lag (``iiir.studies.robot.encoder_lag_study``)."""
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


# --------------------------------------------------------------------------- Section 2: calibration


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
