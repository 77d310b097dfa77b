"""Image analysis of the inspection images and Table 2's statistics (Section 4).

Two measurements of the circular mark in each image:

``paper``
    Otsu threshold, the dark connected component that is the mark, its
    pixel count and centroid (moments), converted with the paper's fixed
    scale of 0.1865 mm/pixel.
``improved``
    sub-pixel: the mark's coverage of every pixel from the local plate and
    mark intensities (so the area does not depend on a threshold), the
    coverage-weighted centroid, and the area measured against the printed
    face around the mark, whose true size the part's CAD gives: the ratio of
    the two sub-pixel areas needs neither the image scale nor a face-on view.

Table 2's form: the relative movement of the mark's centre between
consecutive images and its rate (the absolute relative speed), the mark's
area and its error against the true 301.69 mm^2; each as average, standard
deviation and worst case.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from . import paper


@dataclass(frozen=True)
class MarkMeasurement:
    """What one image says about the mark (pixels; NaN when the mark is not found).

    ``face_area_px`` is the area of the whole printed face around the mark
    (improved method only; NaN when the face is not wholly in view).
    """

    found: bool
    center_px: np.ndarray
    area_px: float
    axes_px: tuple[float, float]  # fitted ellipse, major and minor (full lengths)
    reason: str = ""
    face_area_px: float = float("nan")


def _not_found(reason: str) -> MarkMeasurement:
    return MarkMeasurement(False, np.full(2, np.nan), float("nan"), (np.nan, np.nan), reason)


def _mark_roi(img: np.ndarray, step: int = 4) -> tuple[np.ndarray, int, int, float] | None:
    """The mark's binary mask in a region around it, the region's origin, and the threshold.

    The mark is found on a decimated copy (Otsu threshold, the dark connected
    component nearest the image centre that does not touch the border), then
    thresholded again at full resolution in a box around it.
    """
    small = np.ascontiguousarray(img[::step, ::step])
    thr, dark = cv2.threshold(small, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(dark, connectivity=8)
    h, w = small.shape
    best, best_d = None, np.inf
    for k in range(1, n):
        x, y, bw, bh, area = stats[k]
        if x == 0 or y == 0 or x + bw >= w or y + bh >= h or area < 3:
            continue  # touches the border: the background around the plate
        d = np.hypot(centroids[k][0] - (w - 1) / 2, centroids[k][1] - (h - 1) / 2)
        if d < best_d:
            best, best_d = k, d
    if best is None:
        return None
    x, y, bw, bh, _ = stats[best]
    pad = 3 * step
    x0, y0 = max(x * step - pad, 0), max(y * step - pad, 0)
    x1 = min((x + bw) * step + pad, img.shape[1])
    y1 = min((y + bh) * step + pad, img.shape[0])
    roi = img[y0:y1, x0:x1]
    dark_roi = (roi <= thr).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(dark_roi, connectivity=8)
    if n < 2:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return (labels == k).astype(np.uint8), x0, y0, float(thr)


def measure_mark(img: np.ndarray, method: str = "paper") -> MarkMeasurement:
    """Find the mark in an 8-bit image and measure its centre and area (pixels)."""
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError("the image must be 8-bit grayscale")
    if method not in ("paper", "improved"):
        raise ValueError(f"method must be 'paper' or 'improved', got {method!r}")
    found = _mark_roi(img)
    if found is None:
        return _not_found("no mark in the image")
    mask, x0, y0, _ = found
    if method == "paper":
        m = cv2.moments(mask, binaryImage=True)
        centre = np.array([m["m10"] / m["m00"] + x0, m["m01"] / m["m00"] + y0])
        return MarkMeasurement(True, centre, m["m00"], _ellipse_axes(mask))
    # improved: partial coverage of each pixel from the local plate and mark levels
    roi = img[y0 : y0 + mask.shape[0], x0 : x0 + mask.shape[1]].astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    inner = cv2.erode(mask, kernel, iterations=3).astype(bool)
    near = cv2.dilate(mask, kernel, iterations=3).astype(bool)  # the mark and its blurred edge
    ring = cv2.dilate(mask, kernel, iterations=5).astype(bool) & ~near
    if inner.sum() < 10 or ring.sum() < 10:
        return _not_found("the mark is too small to measure")
    plate_level, mark_level = np.median(roi[ring]), np.median(roi[inner])
    # linear in the intensity, not clipped: clipping the sensor noise at 0 and 1 would bias
    # the sum (by 0.4 sigma of the noise per pixel)
    cover = np.where(near, (plate_level - roi) / (plate_level - mark_level), 0.0)
    m = cv2.moments(cover.astype(np.float32))  # area and first moments of the coverage
    area = float(m["m00"])
    center = np.array([m["m10"] / area + x0, m["m01"] / area + y0])
    face = _face_area(img, area, plate_level, mark_level)
    # the ellipse is the fallback when the face is not wholly in view
    axes = _ellipse_axes(mask) if not np.isfinite(face) else (np.nan, np.nan)
    return MarkMeasurement(True, center, area, axes, face_area_px=face)


def _ellipse_axes(mask: np.ndarray) -> tuple[float, float]:
    """Major and minor axes (full lengths, pixels) of the ellipse fitted to the mask's outline."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    if len(contour) < 5:
        return (float("nan"), float("nan"))
    (_, _), (ax1, ax2), _ = cv2.fitEllipse(contour)
    return (max(ax1, ax2), min(ax1, ax2))


def _face_area(img: np.ndarray, mark_px: float, plate_level: float, mark_level: float) -> float:
    """Sub-pixel area (pixels) of the bright printed face that holds the mark.

    Every pixel is background + f_face (plate - background) - f_mark (plate -
    mark), so summed over the image the face's coverage is
    [sum(I - background) + (plate - mark) A_mark] / (plate - background), the
    background level read on the image's border. NaN when the face reaches
    the border (not wholly in view).
    """
    border = np.concatenate([img[0], img[-1], img[1:-1, 0], img[1:-1, -1]]).astype(np.float64)
    background = float(np.median(border))
    if border.max() > (background + plate_level) / 2:
        return float("nan")
    total = float(cv2.sumElems(img)[0]) - background * img.size
    return (total + (plate_level - mark_level) * mark_px) / (plate_level - background)


def area_mm2(
    m: MarkMeasurement,
    scale_mm_per_px: float,
    method: str = "paper",
    face_area_mm2: float | None = None,
) -> float:
    """The mark's area in mm^2.

    The paper's: pixel count times the scale squared. The improved: with the
    face's true area known (the part's CAD), the ratio of the mark's to the
    face's sub-pixel areas times that, which neither the scale nor a tilt of
    the view changes; else the scaled area with the circle's foreshortening
    undone (an ellipse of axes a >= b is a circle of diameter a seen tilted).
    """
    if method == "improved" and face_area_mm2 and np.isfinite(m.face_area_px):
        return float(m.area_px / m.face_area_px * face_area_mm2)
    area = m.area_px * scale_mm_per_px**2
    if method == "improved" and np.all(np.isfinite(m.axes_px)) and m.axes_px[1] > 0:
        area *= m.axes_px[0] / m.axes_px[1]
    return float(area)


def statistics(values: np.ndarray, worst: str = "max") -> dict[str, float]:
    """Average, standard deviation (ddof = 1) and worst case, as in Table 2."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return {"average": float("nan"), "std": float("nan"), "worst": float("nan")}
    w = float(v.max()) if worst == "max" else float(v[np.argmax(np.abs(v - worst))])
    return {
        "average": float(v.mean()),
        "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
        "worst": w,
    }


def table2(
    times_s: np.ndarray,
    centers_mm: np.ndarray,
    areas_mm2: np.ndarray,
    true_area_mm2: float = paper.MARK_AREA_MM2,
) -> dict[str, Any]:
    """Table 2 from per-image times (s), mark centres (mm, in the image plane) and areas (mm^2).

    Relative movement: |c_k - c_(k-1)| between consecutive images; absolute
    relative speed: that movement over the time between the images; area
    error: area - true area (the paper's worst case is the largest
    deviation, its area listed as the area's worst case).
    """
    t = np.asarray(times_s, float)
    c = np.asarray(centers_mm, float)
    a = np.asarray(areas_mm2, float)
    move = np.linalg.norm(np.diff(c, axis=0), axis=1)
    speed = move / np.diff(t)
    err = a - true_area_mm2
    worst_area = float(a[np.nanargmax(np.abs(err))]) if np.isfinite(err).any() else float("nan")
    area_stats = statistics(a)
    area_stats["worst"] = worst_area
    err_stats = statistics(err)
    err_stats["worst"] = float(np.nanmax(np.abs(err))) if np.isfinite(err).any() else float("nan")
    pct = statistics(100 * err / true_area_mm2)
    pct["worst"] = 100 * err_stats["worst"] / true_area_mm2
    return {
        "images": int(len(t)),
        "relative_movement_mm": statistics(move),
        "relative_speed_mm_s": statistics(speed),
        "area_mm2": area_stats,
        "area_error_mm2": err_stats,
        "area_error_percent": pct,
    }


def pooled_table2(runs, true_area_mm2: float = paper.MARK_AREA_MM2) -> dict[str, Any]:
    """Table 2 over the images of several runs (movements between consecutive images of the
    same run). ``runs``: objects with ``times_s``, ``centers_mm`` and ``areas_mm2``."""
    move, speed, area = [], [], []
    for r in runs:
        m = np.linalg.norm(np.diff(np.asarray(r.centers_mm, float), axis=0), axis=1)
        move.append(m)
        speed.append(m / np.diff(np.asarray(r.times_s, float)))
        area.append(np.asarray(r.areas_mm2, float))
    area_all = np.concatenate(area)
    err = area_all - true_area_mm2
    out = {
        "images": int(len(area_all)),
        "relative_movement_mm": statistics(np.concatenate(move)),
        "relative_speed_mm_s": statistics(np.concatenate(speed)),
        "area_mm2": statistics(area_all),
        "area_error_mm2": statistics(err),
        "area_error_percent": statistics(100 * err / true_area_mm2),
    }
    worst = int(np.nanargmax(np.abs(err)))
    out["area_mm2"]["worst"] = float(area_all[worst])
    out["area_error_mm2"]["worst"] = float(abs(err[worst]))
    out["area_error_percent"]["worst"] = float(100 * abs(err[worst]) / true_area_mm2)
    return out
