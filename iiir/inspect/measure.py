"""Image analysis of the inspection images and Table 2's statistics (Section 4).

Two measurements of the circular mark in each image:

``paper``
    Otsu threshold, the dark connected component that is the mark, its
    pixel count and centroid (moments), converted with the paper's fixed
    scale of 0.1865 mm/pixel.
``improved``
    sub-pixel, against local references only. The centre: the mark's
    coverage of every pixel from the plate's and the mark's own levels next to
    that pixel (per angular sector of a ring just outside and a band just
    inside its edge), coverage-weighted. The area: the mark's edge located to
    a fraction of a pixel along rays from its centre (each profile's crossing
    of the level halfway between the mark and the plate right beside it), and
    the printed face's four edges likewise; the homography from the face's CAD
    rectangle to the image carries the mark's edge into the face's plane, where
    it fits a circle. No image scale, no global background level and no face-on
    view are needed; an illumination gradient, vignetting, a highlight on the
    plate, a gain change, a seam or a stain on the belt leave it alone.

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

from iiir import paper

#: The angular sectors in which the improved measurement reads the local levels.
LEVEL_SECTORS = 24
#: The ring outside (plate) and the band inside (mark) the edge, in pixels from it.
RING_PX, BAND_PX = (3.0, 11.0), (3.0, 11.0)


@dataclass(frozen=True)
class MarkMeasurement:
    """What one image says about the mark (pixels; NaN when the mark is not found).

    ``face2image`` is the homography from the printed face's plane (mm,
    centred on the face) to the image (improved method, when the face is
    wholly in view; None otherwise), and ``area_face_mm2`` the mark's area in
    that plane.
    """

    found: bool
    center_px: np.ndarray
    area_px: float
    axes_px: tuple[float, float]  # fitted ellipse, major and minor (full lengths)
    reason: str = ""
    area_face_mm2: float = float("nan")
    face2image: np.ndarray | None = None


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


def measure_mark(
    img: np.ndarray, method: str = "paper", face_size_mm=None, threshold: float | None = None
) -> MarkMeasurement:
    """Find the mark in an 8-bit image and measure its centre and area (pixels).

    ``face_size_mm`` (the printed face's width and height, from the part's
    CAD) lets the improved method measure the area in the face's plane.
    ``threshold`` replaces the paper method's Otsu threshold by a fixed gray
    level (for its sensitivity study).
    """
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError("the image must be 8-bit grayscale")
    if method not in ("paper", "improved"):
        raise ValueError(f"method must be 'paper' or 'improved', got {method!r}")
    found = _mark_roi(img)
    if found is None:
        return _not_found("no mark in the image")
    mask, x0, y0, _ = found
    if method == "paper" and threshold is not None:
        roi = img[y0 : y0 + mask.shape[0], x0 : x0 + mask.shape[1]]
        n, labels, stats, _ = cv2.connectedComponentsWithStats(
            (roi <= threshold).astype(np.uint8), connectivity=8
        )
        if n < 2:
            return _not_found("no mark below the threshold")
        mask = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    if method == "paper":
        m = cv2.moments(mask, binaryImage=True)
        centre = np.array([m["m10"] / m["m00"] + x0, m["m01"] / m["m00"] + y0])
        return MarkMeasurement(True, centre, m["m00"], _ellipse_axes(mask))
    cover = _coverage(img, mask, x0, y0)
    if cover is None:
        return _not_found("the mark is too small to measure")
    cov, cx0, cy0 = cover
    m = cv2.moments(cov.astype(np.float32))
    area = float(m["m00"])
    center = np.array([m["m10"] / area + cx0, m["m01"] / area + cy0])
    H = _face_homography(img, face_size_mm) if face_size_mm is not None else None
    edge = _edge_points(img, mask, x0, y0)
    area_face = float("nan")
    if H is not None and edge is not None:
        # the mark is a circle on the face: its edge, carried into the face's plane, fits one
        area_face = np.pi * _circle_radius(_apply_h(np.linalg.inv(H), edge)) ** 2
    axes = _ellipse_axes(mask) if edge is None else _sub_pixel_axes(edge)
    return MarkMeasurement(True, center, area, axes, area_face_mm2=area_face, face2image=H)


def measure_centre(img: np.ndarray) -> np.ndarray | None:
    """The mark's coverage-weighted centre (pixels of this image), or None when not found: the
    improved measurement's centre alone, for the 60 Hz feedback frames."""
    found = _mark_roi(img, step=2 if min(img.shape) < 320 else 4)
    if found is None:
        return None
    mask, x0, y0, _ = found
    cover = _coverage(img, mask, x0, y0)
    if cover is None:
        return None
    cov, cx0, cy0 = cover
    m = cv2.moments(cov.astype(np.float32))
    if m["m00"] <= 0:
        return None
    return np.array([m["m10"] / m["m00"] + cx0, m["m01"] / m["m00"] + cy0])


def _coverage(img, mask, x0, y0):
    """The mark's coverage of each pixel near it, from levels read next to each pixel.

    Every pixel is plate level - coverage (plate - mark). The plate level is
    read on a ring just outside the edge and the mark level on a band just
    inside, each per angular sector around the mark's centre, as a straight
    line in the distance from the edge (an additive highlight or a gradient
    varies across the edge too), and interpolated in angle between sectors.
    Linear in the intensity, not clipped: clipping the sensor noise at 0 and 1
    would bias the sum (by 0.4 sigma of the noise per pixel). Returns
    (coverage, column, row) of the region, or None.
    """
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] < 30:
        return None
    cu, cv_ = m["m10"] / m["m00"], m["m01"] / m["m00"]
    radius = np.sqrt(m["m00"] / np.pi)
    pad = int(np.ceil(RING_PX[1] + 2))
    h, w = img.shape
    r0 = max(int(y0 + cv_ - radius - pad), 0)
    r1 = min(int(y0 + cv_ + radius + pad) + 1, h)
    c0 = max(int(x0 + cu - radius - pad), 0)
    c1 = min(int(x0 + cu + radius + pad) + 1, w)
    roi = img[r0:r1, c0:c1].astype(np.float32)
    # the signed distance of each pixel from the binary mask's edge (+ outside)
    full = np.zeros((r1 - r0, c1 - c0), np.uint8)
    my0, mx0 = y0 - r0, x0 - c0
    mh, mw = mask.shape
    sr0, sc0 = max(-my0, 0), max(-mx0, 0)  # the part of the mask inside the region
    sr1, sc1 = min(mh, full.shape[0] - my0), min(mw, full.shape[1] - mx0)
    full[my0 + sr0 : my0 + sr1, mx0 + sc0 : mx0 + sc1] = mask[sr0:sr1, sc0:sc1] != 0
    signed = cv2.distanceTransform(1 - full, cv2.DIST_L2, 5) - cv2.distanceTransform(
        full, cv2.DIST_L2, 5
    )
    vv, uu = np.ogrid[0 : roi.shape[0], 0 : roi.shape[1]]
    ang = np.arctan2(vv - (cv_ + my0), uu - (cu + mx0))
    sector = ((ang + np.pi) / (2 * np.pi) * LEVEL_SECTORS).astype(int) % LEVEL_SECTORS
    ring = (signed >= RING_PX[0]) & (signed <= RING_PX[1])
    band = (signed <= -BAND_PX[0]) & (signed >= -BAND_PX[1])
    if ring.sum() < 10 or band.sum() < 10:
        return None
    plate = _sector_lines(roi, signed, ring, sector)
    mark = _sector_lines(roi, signed, band, sector)
    centres = (np.arange(LEVEL_SECTORS) + 0.5) / LEVEL_SECTORS * 2 * np.pi - np.pi
    # the levels only where the mark may cover (beyond its ring it covers nothing)
    near = signed < RING_PX[0]
    a = np.mod(ang[near] - centres[0], 2 * np.pi) + centres[0]
    s_near = signed[near]
    ext = np.r_[centres, centres[0] + 2 * np.pi]

    def level(lines):
        c0_ = np.interp(a, ext, np.r_[lines[:, 0], lines[0, 0]])
        c1_ = np.interp(a, ext, np.r_[lines[:, 1], lines[0, 1]])
        return c0_ + c1_ * s_near

    p_level, m_level = level(plate), level(mark)
    contrast = np.maximum(p_level - m_level, 1.0)
    cov = np.zeros(roi.shape)
    cov[near] = (p_level - roi[near]) / contrast
    return cov, c0, r0


def _sector_lines(roi, signed, where, sector):
    """Per sector, the level as a straight line in the distance from the edge (intercept at
    the edge, slope; closed-form least squares); a sector with few pixels, or too narrow a
    spread of distances, takes the fit of all of them."""
    s, v, k = signed[where].astype(float), roi[where].astype(float), sector[where]
    sums = [np.bincount(k, w, minlength=LEVEL_SECTORS) for w in (None, s, v, s * s, s * v)]
    n, ss, sv, sss, ssv = (np.asarray(x, float) for x in sums)

    def line(n, ss, sv, sss, ssv):
        det = n * sss - ss**2
        slope = np.where(det > 0, (n * ssv - ss * sv) / np.where(det > 0, det, 1.0), 0.0)
        return np.stack([(sv - slope * ss) / np.maximum(n, 1.0), slope], axis=-1)

    overall = line(n.sum(), ss.sum(), sv.sum(), sss.sum(), ssv.sum())
    out = line(n, ss, sv, sss, ssv)
    spread = sss / np.maximum(n, 1.0) - (ss / np.maximum(n, 1.0)) ** 2
    weak = (n < 8) | (spread < 0.25)
    out[weak] = overall
    return out


def _face_homography(img: np.ndarray, face_size_mm) -> np.ndarray | None:
    """The homography from the printed face's plane (mm, centred) to the image, from the face's
    four edges located to a fraction of a pixel; None when the face is not wholly in view."""
    _, bright = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    # the face: the bright region of the largest outline (its outer contour alone, a tenth
    # of the cost of labelling every component)
    contours, _ = cv2.findContours(bright, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    contour = max(contours, key=cv2.contourArea)
    x, y, bw, bh = cv2.boundingRect(contour)
    h, w = img.shape
    if x <= 1 or y <= 1 or x + bw >= w - 1 or y + bh >= h - 1:
        return None  # the face reaches the border: not wholly in view
    quad = cv2.approxPolyDP(contour, 0.02 * cv2.arcLength(contour, True), True).reshape(-1, 2)
    if len(quad) != 4:
        return None
    lines = _edge_lines(img.astype(np.float32), quad.astype(float), contour)
    if lines is None:
        return None
    corners = np.array([_intersect(lines[i - 1], lines[i]) for i in range(4)])
    # the longer sides of the quadrilateral are the face's width
    side = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
    if side[0] + side[2] < side[1] + side[3]:
        corners = np.roll(corners, -1, axis=0)
    fw, fh = (float(v) for v in face_size_mm)
    cad = np.array([[-fw / 2, -fh / 2], [fw / 2, -fh / 2], [fw / 2, fh / 2], [-fw / 2, fh / 2]])
    return cv2.getPerspectiveTransform(cad.astype(np.float32), corners.astype(np.float32))


def _edge_lines(img, quad, outline, samples: int = 48, reach: float = 9.0):
    """The face's four straight edges between the corners ``quad``, each to a fraction of a
    pixel: along its normal, each profile's crossing of the level halfway between the plate
    (inside) and the belt (outside) next to it; a robust line fit through the crossings
    (OpenCV). All four edges' profiles in one remap; ``outline`` is the face's contour.
    Returns [(point, direction)] * 4, or None where an edge shows too few crossings."""
    a, b = quad, np.roll(quad, -1, axis=0)
    d = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    n = np.column_stack([d[:, 1], -d[:, 0]])
    for k in range(4):
        probe = np.rint((a[k] + b[k]) / 2 + 3 * n[k])
        if cv2.pointPolygonTest(outline, (float(probe[0]), float(probe[1])), False) > 0:
            n[k] = -n[k]  # the normal points out of the face
    t = np.linspace(0.12, 0.88, samples)
    offs = np.arange(-reach, reach + 0.25, 0.25)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]  # (4, samples, 2)
    grid = pts[:, :, None, :] + offs[None, None, :, None] * n[:, None, None, :]
    grid = grid.reshape(4 * samples, len(offs), 2)
    prof = cv2.remap(
        img, grid[..., 0].astype(np.float32), grid[..., 1].astype(np.float32), cv2.INTER_LINEAR
    )
    inner = np.median(prof[:, offs <= -5.0], axis=1)  # the plate, inside
    outer = np.median(prof[:, offs >= 5.0], axis=1)  # the belt, outside
    half = (inner + outer) / 2
    above = prof >= half[:, None]
    falling = above[:, :-1] & ~above[:, 1:]  # the last inside sample before the drop
    good = (falling.sum(axis=1) == 1) & (inner - outer >= 20)
    j = np.argmax(falling, axis=1)
    rows = np.arange(len(prof))
    p0, p1 = prof[rows, j], prof[rows, j + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = (p0 - half) / (p0 - p1)
    along = (offs[j] + frac * 0.25).reshape(4, samples)
    good = good.reshape(4, samples)
    lines = []
    for k in range(4):
        if good[k].sum() < samples // 3:
            return None
        crossings = pts[k, good[k]] + along[k, good[k], None] * n[k][None, :]
        vx, vy, x0, y0 = cv2.fitLine(
            np.array(crossings, np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01
        ).ravel()
        lines.append((np.array([x0, y0]), np.array([vx, vy])))
    return lines


def _intersect(l1, l2) -> np.ndarray:
    (p, u), (q, v) = l1, l2
    A = np.column_stack([u, -v])
    s = np.linalg.solve(A, q - p)
    return p + s[0] * u


def _edge_points(img, mask, x0, y0, n: int = 180, reach: float = 8.0) -> np.ndarray | None:
    """The mark's edge to a fraction of a pixel: along rays from its centre, each profile's
    crossing of the level halfway between the mark's and the plate's next to it (their medians
    4 to 8 px inside and outside). An additive highlight or a gradient changes both levels
    alike there, and a symmetric blur leaves the crossing where the edge is."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    if len(contour) < 5:
        return None
    (cu, cv_), (ax1, ax2), angle = cv2.fitEllipse(contour)
    cu, cv_ = cu + x0, cv_ + y0
    a, b, phi = ax1 / 2, ax2 / 2, np.radians(angle)
    theta = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    # the coarse ellipse's radius along each ray (the ray's angle, in the ellipse's axes)
    rel = theta - phi
    radius = a * b / np.sqrt((b * np.cos(rel)) ** 2 + (a * np.sin(rel)) ** 2)
    offs = np.arange(-reach, reach + 0.125, 0.125)
    r = radius[:, None] + offs[None, :]
    u = (cu + r * np.cos(theta)[:, None]).astype(np.float32)
    v = (cv_ + r * np.sin(theta)[:, None]).astype(np.float32)
    prof = cv2.remap(img.astype(np.float32), u, v, cv2.INTER_LINEAR, borderValue=np.nan)
    inner = np.median(prof[:, offs <= -4.0], axis=1)
    outer = np.median(prof[:, offs >= 4.0], axis=1)
    half = (inner + outer) / 2
    below = prof < half[:, None]
    rising = below[:, :-1] & ~below[:, 1:]  # from the mark (below half) to the plate (above)
    good = (outer - inner > 20) & np.all(np.isfinite(prof), axis=1) & (rising.sum(axis=1) == 1)
    if good.sum() < n // 2:
        return None
    j = np.argmax(rising[good], axis=1)
    rows = np.flatnonzero(good)
    p0, p1 = prof[rows, j], prof[rows, j + 1]
    rr = r[rows, j] + (half[rows] - p0) / (p1 - p0) * 0.125
    return np.column_stack([cu + rr * np.cos(theta[rows]), cv_ + rr * np.sin(theta[rows])])


def _apply_h(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = np.column_stack([p, np.ones(len(p))]) @ H.T
    return q[:, :2] / q[:, 2:3]


def _circle_radius(p: np.ndarray) -> float:
    """The radius of the least-squares circle through points (algebraic fit, then the points
    more than three robust stds off it dropped once)."""
    keep = np.ones(len(p), bool)
    for _ in range(2):
        q = p[keep]
        A = np.column_stack([2 * q, np.ones(len(q))])
        c = np.linalg.lstsq(A, np.sum(q**2, axis=1), rcond=None)[0]
        r = np.sqrt(c[2] + c[0] ** 2 + c[1] ** 2)
        res = np.linalg.norm(p - c[:2], axis=1) - r
        mad = 1.4826 * np.median(np.abs(res[keep])) + 1e-12
        keep = np.abs(res) < 3 * mad
    return float(r)


def _sub_pixel_axes(edge: np.ndarray) -> tuple[float, float]:
    (_, _), (ax1, ax2), _ = cv2.fitEllipse(edge.astype(np.float32))
    return (max(ax1, ax2), min(ax1, ax2))


def _ellipse_axes(mask: np.ndarray) -> tuple[float, float]:
    """Major and minor axes (full lengths, pixels) of the ellipse fitted to the mask's outline."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    if len(contour) < 5:
        return (float("nan"), float("nan"))
    (_, _), (ax1, ax2), _ = cv2.fitEllipse(contour)
    return (max(ax1, ax2), min(ax1, ax2))


def area_mm2(m: MarkMeasurement, scale_mm_per_px: float, method: str = "paper") -> float:
    """The mark's area in mm^2.

    The paper's: pixel count times the scale squared. The improved: the area
    of the circle fitted to the mark's sub-pixel edge in the face's own plane
    when the face was wholly in view; else the scaled sub-pixel area with the
    circle's foreshortening undone (an ellipse of axes a >= b is a circle of
    diameter a seen tilted).
    """
    if method == "improved" and np.isfinite(m.area_face_mm2):
        return float(m.area_face_mm2)
    area = m.area_px * scale_mm_per_px**2
    if method == "improved" and np.all(np.isfinite(m.axes_px)) and m.axes_px[1] > 0:
        area *= m.axes_px[0] / m.axes_px[1]
    return float(area)


@dataclass(frozen=True)
class MarkMeter:
    """How a method measures the mark in an inspection image: the paper's threshold count at
    its fixed scale (``paper.IMAGE_SCALE_MM_PER_PX``), or the improved sub-pixel analysis at
    the scale the intrinsics give at the stand-off, on the image with the lens's distortion
    taken out by the calibrated model."""

    method: str  # "paper" | "improved"
    scale: float  # mm per pixel
    face_mm: tuple[float, float] | None  # the plate face's size, for the improved analysis
    intrinsics: object | None = None  # the calibrated lens (improved)

    @classmethod
    def of(cls, method: str, intrinsics, standoff_mm: float, part) -> MarkMeter:
        if method == "paper":
            return cls(method, paper.IMAGE_SCALE_MM_PER_PX, _face(part))
        return cls(method, intrinsics.scale_mm_per_px(standoff_mm), _face(part), intrinsics)

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, float]:
        """The mark's centre (px) and area (mm^2, NaN when it is not found)."""
        i = self.intrinsics
        if i is not None and i.dist and np.any(i.dist):
            image = cv2.undistort(image, i.K(), i.distortion())
        m = measure_mark(image, self.method, self.face_mm)
        return m.center_px, (area_mm2(m, self.scale, self.method) if m.found else float("nan"))


def _face(part) -> tuple[float, float] | None:
    return tuple(part.mark["face_size_mm"]) if part.mark else None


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
