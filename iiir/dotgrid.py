"""A printed dot-grid target in real photos: its dots found, ordered and measured to sub-pixel.

The target is a rows x cols grid of dark dots on white with one large dot at a
corner that fixes its orientation (the ROS-Industrial modified circle grid).
OpenCV's ``findCirclesGrid`` finds and orders the dots; the order is then made
the same in every photo (the large dot first, the grid's handedness kept), and
each dot's centre is measured by fitting a blurred ellipse to its pixels
(scipy least squares), which is several times less noisy than the blob
detector's centroid.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.special import erf


def _detector(image_px: int, min_area: float = 10.0) -> cv2.SimpleBlobDetector:
    """Dark blobs of at least ``min_area`` px and at most 1/60 of the image."""
    p = cv2.SimpleBlobDetector_Params()
    p.filterByArea, p.minArea, p.maxArea = True, min_area, image_px / 60
    p.filterByCircularity = p.filterByInertia = p.filterByConvexity = False
    return cv2.SimpleBlobDetector_create(p)


def find_grid(gray: np.ndarray, rows: int = 10, cols: int = 10) -> np.ndarray:
    """(rows, cols, 2) the dots' blob centres in a consistent order: the large dot at [0, 0],
    rows and columns turning the same way in every photo. Raises ``ValueError`` when the grid
    is not found."""
    img = np.asarray(gray)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError("the dot-grid image must be 8-bit grey")
    ok, c = cv2.findCirclesGrid(
        img, (cols, rows), flags=cv2.CALIB_CB_SYMMETRIC_GRID, blobDetector=_detector(img.size)
    )
    if not ok or c is None or len(c) != rows * cols:
        raise ValueError(f"no {rows} x {cols} dot grid found in the image")
    g = c.reshape(rows, cols, 2).astype(float)
    if rows != cols:  # only a half-turn keeps a non-square grid's shape
        candidates = [g, g[::-1, ::-1]]
    else:
        candidates = [np.rot90(g, k, axes=(0, 1)) for k in range(4)]
    # the same handedness as the photo's axes: columns to the right of rows
    fixed = []
    for h in candidates:
        col, row = h[0, -1] - h[0, 0], h[-1, 0] - h[0, 0]
        fixed.append(h if col[0] * row[1] - col[1] * row[0] > 0 else np.transpose(h, (1, 0, 2)))
    spacing = float(np.median(np.linalg.norm(np.diff(g, axis=1), axis=-1)))
    darkness = [_dark_share(img, h[0, 0], 0.45 * spacing) for h in fixed]
    return fixed[int(np.argmax(darkness))]


def _dark_share(img: np.ndarray, c: np.ndarray, r: float) -> float:
    x, y, r = int(round(c[0])), int(round(c[1])), int(round(r))
    win = img[max(y - r, 0) : y + r + 1, max(x - r, 0) : x + r + 1].astype(float)
    return float(np.mean(win < 0.5 * (win.max() + win.min()))) if win.size else 0.0


def refine_centres(gray: np.ndarray, grid: np.ndarray, big_ratio: float = 2.0) -> np.ndarray:
    """Each dot's centre from a blurred-ellipse model fitted to its pixels (the large dot at
    [0, 0] is ``big_ratio`` times the others' diameter)."""
    f = np.asarray(gray, dtype=float)
    spacing = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=-1)))
    out = grid.copy()
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            radius = 0.25 * spacing * (big_ratio if (i, j) == (0, 0) else 1.0)
            out[i, j] = _fit_dot(f, grid[i, j], radius)
    return out


def _fit_dot(f: np.ndarray, c: np.ndarray, r0: float) -> np.ndarray:
    r = int(np.ceil(1.8 * r0)) + 2
    x0, y0 = int(round(c[0])), int(round(c[1]))
    ys = slice(max(y0 - r, 0), min(y0 + r + 1, f.shape[0]))
    xs = slice(max(x0 - r, 0), min(x0 + r + 1, f.shape[1]))
    win = f[ys, xs]
    yy, xx = np.mgrid[ys, xs]

    def residual(p):
        cx, cy, a, b, th, fg, bg, s = p
        dx, dy = xx - cx, yy - cy
        u = (np.cos(th) * dx + np.sin(th) * dy) / a
        v = (-np.sin(th) * dx + np.cos(th) * dy) / b
        edge = (np.sqrt(u * u + v * v) - 1.0) * np.sqrt(abs(a * b))
        return (bg + (fg - bg) * 0.5 * (1 - erf(edge / (np.sqrt(2) * s))) - win).ravel()

    p0 = [c[0], c[1], r0, r0, 0.0, np.percentile(win, 3), np.percentile(win, 90), 0.8]
    fit = least_squares(residual, p0, method="lm", max_nfev=300)
    centre = fit.x[:2]
    if not np.all(np.isfinite(centre)) or np.linalg.norm(centre - c) > r0:
        return np.asarray(c, float)  # the fit ran away: keep the blob centre
    return centre


def measure_grid(gray: np.ndarray, rows: int = 10, cols: int = 10) -> np.ndarray:
    """(rows, cols, 2) sub-pixel dot centres in the consistent order (see :func:`find_grid`)."""
    return refine_centres(gray, find_grid(gray, rows, cols))


def grid_points(rows: int, cols: int, spacing_mm: float) -> np.ndarray:
    """(rows, cols, 2) the dots' positions on the target (mm): x along columns, y along rows."""
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.stack([j * spacing_mm, i * spacing_mm], axis=-1).astype(float)
