"""The blob of a part in a picture, its internal descriptors, and its signatures.

The blob's centroid and Minimal Inertia Axis (MIA), compactness,
eccentricity, roundness, the invariant (Hu) moments and the number of bays;
the *polar signature* (ruler lengths from the centroid at a fixed increment of
angle, starting on the MIA) and the *linear offset signature* (ruler lengths
across the part at set offsets along the MIA); the marked edges (a straight
edge's angle to the MIA, a circular edge's radius); and the training images.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

#: The polar signature's rulers (one every 10 degrees) and the linear offset signature's
#: offsets along the MIA (shares of the part's extent).
N_RULERS = 36
OFFSETS = tuple(np.round(np.linspace(0.1, 0.9, 9), 3))
#: A bay is a convexity defect deeper than this share of the blob's size (sqrt of its area).
BAY_DEPTH = 0.08
#: The outline is simplified to this (px) before its perimeter is taken.
PERIMETER_EPS_PX = 1.0
DESCRIPTORS = ("compactness", "eccentricity", "roundness", "bays")


# --------------------------------------------------------------------------- the blob


@dataclass(frozen=True)
class Blob:
    """A part's silhouette in an image (pixels): its outline and what the paper computes of it."""

    contour: np.ndarray  # (N, 2) the outer boundary, image coordinates
    area: float
    perimeter: float
    centroid: np.ndarray  # (2,)
    mia: np.ndarray  # unit (2,): the minimal inertia axis, toward the side the part extends
    descriptors: dict[str, float]
    hu: np.ndarray  # (7,) the invariant moments, log-scaled
    blobs: int = 1  # how many blobs the image held (the largest is this one)
    #: signatures computed of this blob, by their settings (read-only arrays): a blob is
    #: matched against many objects and tolerances, its signatures once
    _signatures: dict = field(default_factory=dict, compare=False, repr=False)

    def _signature(self, key: tuple, compute) -> np.ndarray:
        if key not in self._signatures:
            sig = compute()
            sig.setflags(write=False)
            self._signatures[key] = sig
        return self._signatures[key]

    @property
    def size(self) -> float:
        return float(np.sqrt(self.area))


def _binary(img: np.ndarray) -> np.ndarray:
    """A binary image, the part white: a grey image thresholded by Otsu, the background the
    level that the image's border mostly has."""
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        raise ValueError("the image must be 8-bit")
    if img.size == 0 or img.min() == img.max():
        raise ValueError("the image is empty: it holds no blob")
    _, b = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    border = np.concatenate([b[0], b[-1], b[:, 0], b[:, -1]])
    if np.mean(border > 0) > 0.5:
        b = 255 - b
    return b


def blob_from_image(img: np.ndarray, min_area_px: float = 30.0, descriptors: bool = True) -> Blob:
    """The largest blob of an image, with the paper's descriptors (see :class:`Blob`; without
    ``descriptors`` only its outline, area and centroid, for the improved recognizer)."""
    b = _binary(np.asarray(img))
    contours, _ = cv2.findContours(b, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contours = [c for c in contours if cv2.contourArea(c) >= min_area_px]
    if not contours:
        raise ValueError("no blob in the image")
    c = max(contours, key=cv2.contourArea)
    return blob_from_contour(c[:, 0, :].astype(float), blobs=len(contours), full=descriptors)


def blob_from_contour(contour: np.ndarray, blobs: int = 1, full: bool = True) -> Blob:
    c = np.asarray(contour, dtype=float)
    m = cv2.moments(c.astype(np.float32))
    area = float(m["m00"])
    if area <= 0:
        raise ValueError("the blob has no area")
    centroid = np.array([m["m10"] / area, m["m01"] / area])
    if not full:
        return Blob(c, area, float("nan"), centroid, np.array([1.0, 0.0]), {}, np.zeros(7), blobs)
    mu20, mu02, mu11 = m["mu20"] / area, m["mu02"] / area, m["mu11"] / area
    cov = np.array([[mu20, mu11], [mu11, mu02]])
    vals, vecs = np.linalg.eigh(cov)
    axis = vecs[:, 1]  # the minimal inertia axis: the direction of largest spread
    # of its two senses, the one toward which the part reaches farther (third moment)
    proj = (c - centroid) @ axis
    if np.sum(proj**3) < 0:
        axis = -axis
    # the perimeter of the outline simplified to 1 px: the pixel chain's own length overstates
    # a smooth outline's by about 6 %
    simple = cv2.approxPolyDP(c.astype(np.float32).reshape(-1, 1, 2), PERIMETER_EPS_PX, True)
    perimeter = float(cv2.arcLength(simple, True))
    hull = cv2.convexHull(c.astype(np.float32), returnPoints=True)[:, 0, :]
    diam = float(np.max(np.linalg.norm(hull[:, None] - hull[None], axis=2)))
    hu = cv2.HuMoments(m).ravel()
    hu = -np.sign(hu) * np.log10(np.abs(hu) + 1e-30)
    descriptors = {
        "compactness": 4 * np.pi * area / perimeter**2,
        "eccentricity": float(np.sqrt(max(1.0 - vals[0] / max(vals[1], 1e-30), 0.0))),
        "roundness": 4 * area / (np.pi * diam**2),
        "bays": float(_bays(c, np.sqrt(area))),
    }
    return Blob(c, area, perimeter, centroid, axis, descriptors, hu, blobs)


def _bays(contour: np.ndarray, size: float) -> int:
    """Convexity defects deeper than ``BAY_DEPTH`` of the blob's size (OpenCV)."""
    pts = np.round(contour).astype(np.int32).reshape(-1, 1, 2)
    try:
        hull = cv2.convexHull(pts, returnPoints=False)
        defects = cv2.convexityDefects(pts, hull)
    except cv2.error:  # a self-touching outline OpenCV cannot take: count none
        return 0
    if defects is None:
        return 0
    depth = np.asarray(defects).reshape(-1, 4)[:, 3] / 256.0
    return int(np.sum(depth > BAY_DEPTH * size))


# --------------------------------------------------------------------------- the signatures


def _ray_hits(contour: np.ndarray, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """For each ray from ``origin``, the distances at which it crosses the closed outline
    (NaN where it does not): (rays, edges)."""
    a = contour - origin
    b = np.roll(contour, -1, axis=0) - origin
    e = b - a  # the edges
    d = directions
    # origin + t d = a + s e  ->  t d - s e = a
    det = d[:, None, 0] * (-e[None, :, 1]) - d[:, None, 1] * (-e[None, :, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a[None, :, 0] * (-e[None, :, 1]) - a[None, :, 1] * (-e[None, :, 0])) / det
        s = (d[:, None, 0] * a[None, :, 1] - d[:, None, 1] * a[None, :, 0]) / det
    ok = (np.abs(det) > 1e-12) & (s >= 0) & (s < 1)
    return np.where(ok, t, np.nan)


def polar_signature(blob: Blob, n_rulers: int = N_RULERS, normalize: bool = True) -> np.ndarray:
    """The polar signature: ruler lengths from the centroid to the outline's farthest crossing,
    every 360 / n degrees, starting on the MIA (so that it does not depend on the part's
    rotation); relative to sqrt(area) when ``normalize``. Computed once per blob and
    settings (a read-only array)."""
    return blob._signature(
        ("polar", n_rulers, normalize), lambda: _polar_signature(blob, n_rulers, normalize)
    )


def _polar_signature(blob: Blob, n_rulers: int, normalize: bool) -> np.ndarray:
    ang = np.arctan2(blob.mia[1], blob.mia[0]) + 2 * np.pi * np.arange(n_rulers) / n_rulers
    dirs = np.column_stack([np.cos(ang), np.sin(ang)])
    t = _ray_hits(blob.contour, blob.centroid, dirs)
    t = np.where(t > 0, t, np.nan)
    rulers = np.nan_to_num(np.nanmax(np.where(np.isfinite(t), t, -np.inf), axis=1), neginf=0.0)
    return rulers / blob.size if normalize else rulers


def linear_offset_signature(blob: Blob, offsets=OFFSETS, normalize: bool = True) -> np.ndarray:
    """The linear offset signature: ruler lengths across the part, perpendicular to the MIA, at
    set offsets along it (shares of the part's extent along the MIA), each from the outline's
    first crossing to its last; relative to sqrt(area) when ``normalize``. Computed once per
    blob and settings (a read-only array)."""
    key = ("linear", tuple(float(f) for f in offsets), normalize)
    return blob._signature(key, lambda: _linear_offset_signature(blob, offsets, normalize))


def _linear_offset_signature(blob: Blob, offsets, normalize: bool) -> np.ndarray:
    rel = blob.contour - blob.centroid
    along = rel @ blob.mia
    lo, hi = along.min(), along.max()
    normal = np.array([-blob.mia[1], blob.mia[0]])
    out = []
    for f in offsets:
        origin = blob.centroid + (lo + f * (hi - lo)) * blob.mia
        t = _ray_hits(blob.contour, origin, np.stack([normal, -normal]))
        reach = [x[np.isfinite(x) & (x > 0)] for x in t]
        out.append(sum(float(r.max()) for r in reach if len(r)))
    rulers = np.array(out)
    return rulers / blob.size if normalize else rulers


def edge_angle_to_mia(blob: Blob, start: np.ndarray, end: np.ndarray) -> float:
    """The angle (deg, 0-90) of a straight edge of the outline, marked by its start and end
    points, to the MIA: a line fitted (OpenCV) to the outline between the two marks."""
    seg = _between(blob.contour, start, end)
    vx, vy, _, _ = cv2.fitLine(seg.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    cos = abs(vx * blob.mia[0] + vy * blob.mia[1])
    return float(np.degrees(np.arccos(np.clip(cos, 0.0, 1.0))))


def arc_radius(blob: Blob, start: np.ndarray, middle: np.ndarray, end: np.ndarray) -> float:
    """The radius (px) of a circular edge marked by its start, a middle and its end point: a
    least-squares circle through the outline between the marks, on the middle's side."""
    seg = _between(blob.contour, start, end, through=middle)
    A = np.column_stack([2 * seg, np.ones(len(seg))])
    cx, cy, k = np.linalg.lstsq(A, np.sum(seg**2, axis=1), rcond=None)[0]
    return float(np.sqrt(k + cx**2 + cy**2))


def _between(contour, start, end, through=None) -> np.ndarray:
    """The outline's points between the two nearest to ``start`` and ``end`` (the way through
    ``through`` when given, else the shorter)."""
    i = int(np.argmin(np.linalg.norm(contour - np.asarray(start, float), axis=1)))
    j = int(np.argmin(np.linalg.norm(contour - np.asarray(end, float), axis=1)))
    n = len(contour)
    fwd = contour[np.arange(i, i + (j - i) % n + 1) % n]
    back = contour[np.arange(j, j + (i - j) % n + 1) % n]
    if through is not None:
        m = np.asarray(through, float)
        return (
            fwd
            if np.min(np.linalg.norm(fwd - m, axis=1)) <= np.min(np.linalg.norm(back - m, axis=1))
            else back
        )
    return fwd if len(fwd) <= len(back) else back


# --------------------------------------------------------------------------- the paper's method


# --------------------------------------------------------------------------- the improved one


# --------------------------------------------------------------------------- the model


def class_of(path: Path) -> str:
    """The object's name of a training image ``CLASS-N.png`` (or its sub-folder's name)."""
    m = re.match(r"^(.*)-\d+$", path.stem)
    return m.group(1) if m else path.stem


def read_training_images(folder: str | Path) -> dict[str, list[Path]]:
    """Training images of a folder: one sub-folder per object, or images named ``CLASS-N.png``."""
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"training folder not found: {root}")
    exts = {".png", ".bmp", ".jpg", ".jpeg", ".tif", ".tiff", ".gif"}
    out: dict[str, list[Path]] = {}
    subdirs = sorted(p for p in root.iterdir() if p.is_dir())
    if subdirs:
        for d in subdirs:
            files = sorted(p for p in d.iterdir() if p.suffix.lower() in exts)
            if files:
                out[d.name] = files
    else:
        for p in sorted(root.iterdir()):
            if p.suffix.lower() in exts:
                out.setdefault(class_of(p), []).append(p)
    if not out:
        raise ValueError(f"no training images in {root} (sub-folders per object, or CLASS-N.png)")
    return out


def read_image(path: str | Path) -> np.ndarray:
    """An image file as 8-bit grey (OpenCV; GIF, as MPEG-7 is often shipped, by Pillow)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"image not found: {p}")
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if img is None:
        try:
            from PIL import Image

            with Image.open(p) as im:
                img = np.asarray(im.convert("L"))
        except Exception:  # noqa: BLE001 - any failure to decode is an unreadable image
            img = None
    if img is None or img.size == 0:
        raise ValueError(f"image {p} is unreadable")
    return img


def pose_variant(
    img: np.ndarray, angle_deg: float, scale: float, shift=(0.0, 0.0), mirror: bool = False
) -> np.ndarray:
    """The silhouette of a binary image turned, scaled, moved (px) and optionally mirrored, on
    a canvas that holds it whole: the same part shown again in another position."""
    b = _binary(np.asarray(img))
    if mirror:
        b = b[:, ::-1]
    h, w = b.shape
    side = int(np.ceil(np.hypot(h, w) * scale)) + 8 + 2 * int(np.ceil(np.max(np.abs(shift))))
    M = cv2.getRotationMatrix2D((w / 2, h / 2), angle_deg, scale)
    M[:, 2] += np.array([side / 2 - w / 2, side / 2 - h / 2]) + np.asarray(shift, float)
    warped = cv2.warpAffine(b, M, (side, side), flags=cv2.INTER_LINEAR, borderValue=0)
    return np.where(warped >= 128, 255, 0).astype(np.uint8)
