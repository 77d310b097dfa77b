"""Signature analysis for part recognition and measurement (seed 001, section 6; Borangiu et al.).

The paper's method, as the seed describes it:

1. the blob of the part in a picture, its centroid and its Minimal Inertia
   Axis (MIA), and scalar internal descriptors: compactness, eccentricity,
   roundness, the invariant (Hu) moments, the number of bays;
2. the object's *class* from those descriptors;
3. a signature: the *polar signature* (ruler lengths from the centroid at a
   fixed increment of angle, starting on the MIA) or the *linear offset
   signature* (ruler lengths across the part at set offsets along the MIA);
4. training over several instances of a "perfect" object: per ruler the
   mean, min, max and dispersion (max - min) / mean;
5. recognition: every trained object of the blob's class is checked ruler by
   ruler against its trained value +/- the *tolerance*; the object is
   recognized when the *percentage of verification* of rulers is in range
   (default 95 %), else the answer is void;
6. marked edges can be verified: a straight edge's angle to the MIA, a
   circular edge's radius.

Rulers are measured in pixels; for recognition across scales they are taken
relative to the square root of the blob's area (``normalize``), and the
tolerance is relative to each ruler's trained mean.

Beside it, the improved recognizer (:class:`ImprovedRecognizer`): the
centroid-distance signature and the triangle-area signature at three scales
of the outline resampled to 128 points, compared under every circular shift
and the mirror image (FFT cross-correlation), so that it does not depend on
the start point, rotation, scale or mirroring; the nearest trained instances
compared again by dynamic time warping of the aligned signatures; an answer
is void unless the nearest instance is near enough and clearly nearer than
the nearest instance of any other object. Both thresholds are calibrated on
the training data (leave-one-out for the known objects, leave-one-object-out
for unknown ones), not set by hand. OpenCV's ``matchShapes`` (Hu moments),
under the same nearest-instance rule and the same calibration, is the
library baseline (:class:`MatchShapesRecognizer`).
"""

from __future__ import annotations

import base64
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from dtaidistance import dtw_ndim

from iiir.io import read_json, write_json

FORMAT = "iiir-signature-model"
#: The polar signature's rulers (one every 10 degrees) and the linear offset signature's
#: offsets along the MIA (shares of the part's extent).
N_RULERS = 36
OFFSETS = tuple(np.round(np.linspace(0.1, 0.9, 9), 3))
#: A bay is a convexity defect deeper than this share of the blob's size (sqrt of its area).
BAY_DEPTH = 0.08
#: The outline is simplified to this (px) before its perimeter is taken.
PERIMETER_EPS_PX = 1.0
#: The paper's default percentage of verification.
DEFAULT_VERIFICATION = 95.0
#: The improved signature: contour points, triangle-area scales (shares of the contour), and
#: the weight of the centroid-distance channel.
IMPROVED_POINTS, TAR_SCALES, RADIUS_WEIGHT = 128, (8, 16, 32), 1.5
#: The improved recognizer's stages: templates screened by the correlation bound, the nearest
#: by correlation and of other objects compared by DTW within a band of points.
SCREENED, CANDIDATES, OTHER_CANDIDATES, DTW_WINDOW = 96, 24, 8, 8
#: The Procrustes distance's weight beside the DTW distance (each over its typical value).
PROCRUSTES_WEIGHT = 0.5
#: The share of unknown objects the calibrations aim to return void.
TARGET_VOID = 0.9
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


@dataclass(frozen=True)
class TrainedObject:
    """One trained object: its name, its descriptors' range (its class), its polar signature."""

    name: str
    instances: int
    descriptor_mean: dict[str, float]
    descriptor_std: dict[str, float]
    polar_mean: np.ndarray
    polar_min: np.ndarray
    polar_max: np.ndarray
    offset_mean: np.ndarray

    @property
    def dispersion(self) -> np.ndarray:
        """(max - min) / mean per ruler, the seed's Table 1."""
        return (self.polar_max - self.polar_min) / self.polar_mean

    def table1(self) -> list[list]:
        """The seed's Table 1 for this object: per ruler min, max, mean, dispersion."""
        return [
            [k + 1, self.polar_min[k], self.polar_max[k], self.polar_mean[k], self.dispersion[k]]
            for k in range(len(self.polar_mean))
        ]

    def in_class(self, blob: Blob, k: float = 3.0) -> bool:
        """Whether a blob's descriptors fall in this object's class: each within k stds of
        the trained mean (the stds no smaller than 5 % of the mean, or one bay)."""
        for name in DESCRIPTORS:
            v, m = blob.descriptors[name], self.descriptor_mean[name]
            s = max(self.descriptor_std[name], 0.05 * abs(m), 1.0 if name == "bays" else 0.0)
            if abs(v - m) > k * s:
                return False
        return True


def train_object(name: str, blobs: list[Blob]) -> TrainedObject:
    """Train one object from blobs of several positions and orientations (the mean updated
    over them)."""
    if not blobs:
        raise ValueError(f"object {name!r} has no training images")
    polar, offset = [], []
    for b in blobs:
        p, o = polar_signature(b), linear_offset_signature(b)
        # the MIA's sense comes from the part's third moment, which a part symmetric across
        # the axis leaves open: each showing is taken in the sense nearer the first's
        if polar and np.sum((other_sense(p) - polar[0]) ** 2) < np.sum((p - polar[0]) ** 2):
            p, o = other_sense(p), o[::-1]
        polar.append(p)
        offset.append(o)
    polar, offset = np.stack(polar), np.stack(offset)
    d = {n: np.array([b.descriptors[n] for b in blobs]) for n in DESCRIPTORS}
    return TrainedObject(
        name=name,
        instances=len(blobs),
        descriptor_mean={n: float(v.mean()) for n, v in d.items()},
        descriptor_std={n: float(v.std()) for n, v in d.items()},
        polar_mean=polar.mean(axis=0),
        polar_min=polar.min(axis=0),
        polar_max=polar.max(axis=0),
        offset_mean=offset.mean(axis=0),
    )


def other_sense(polar: np.ndarray) -> np.ndarray:
    """A polar signature (an even number of rulers) started from the MIA's other end."""
    n = polar.shape[-1]
    if n % 2:
        raise ValueError("the polar signature needs an even number of rulers")
    return np.roll(polar, -(n // 2), axis=-1)


def verify_signature(
    obj: TrainedObject, signature: np.ndarray, tolerance: float, senses=None
) -> float:
    """The percentage of rulers within the trained mean +/- the tolerance (relative), the
    signature started from the MIA's better end (see :func:`train_object`; ``senses``, the
    signature from both ends, when the caller has them)."""
    best = 0.0
    for sig in senses if senses is not None else (signature, other_sense(signature)):
        ok = np.abs(sig - obj.polar_mean) <= tolerance * obj.polar_mean
        best = max(best, float(100.0 * ok.mean()))
    return best


@dataclass(frozen=True)
class Recognition:
    """One image's answer: the recognized name (None: void), the blob's class, a score."""

    name: str | None
    object_class: str | None
    score: float
    in_tolerance_percent: float | None = None
    blobs: int = 1
    method: str = "paper"

    def to_dict(self, image: str) -> dict[str, Any]:
        out = {
            "image": image,
            "name": self.name,
            "class": self.object_class,
            "score": self.score,
            "method": self.method,
        }
        if self.in_tolerance_percent is not None:
            out["in_tolerance_percent"] = self.in_tolerance_percent
        if self.blobs > 1:
            out["note"] = f"{self.blobs} blobs in the image: the largest was recognized"
        return out


def recognize_paper(
    objects: list[TrainedObject],
    blob: Blob,
    tolerance: float,
    verification: float = DEFAULT_VERIFICATION,
    signature: np.ndarray | None = None,
) -> Recognition:
    """The paper's run time: the blob's class (the trained objects whose descriptor range holds
    it), each one's polar signature checked; the name with the most rulers in range, if it
    reaches the percentage of verification, else void."""
    if not 0.0 <= verification <= 100.0:
        raise ValueError(f"the percentage of verification must be 0 to 100, got {verification}")
    if not tolerance >= 0:
        raise ValueError(f"the tolerance must be a positive share, got {tolerance}")
    sig = polar_signature(blob) if signature is None else signature
    candidates = [o for o in objects if o.in_class(blob)]
    cls = None
    if candidates:
        nearest = min(
            candidates,
            key=lambda o: sum(
                (
                    (blob.descriptors[n] - o.descriptor_mean[n])
                    / max(abs(o.descriptor_mean[n]), 1e-9)
                )
                ** 2
                for n in DESCRIPTORS
            ),
        )
        cls = nearest.name
    best, best_pct, best_err = None, -1.0, np.inf
    senses = (sig, other_sense(sig))
    for o in candidates:
        pct = verify_signature(o, sig, tolerance, senses)
        err = min(
            float(np.mean(np.abs(x - o.polar_mean) / np.maximum(o.polar_mean, 1e-9)))
            for x in senses
        )
        if pct > best_pct or (pct == best_pct and err < best_err):
            best, best_pct, best_err = o, pct, err
    if best is None or best_pct < verification:
        return Recognition(None, cls, max(best_pct, 0.0), max(best_pct, 0.0), blob.blobs, "paper")
    return Recognition(best.name, cls, best_pct, best_pct, blob.blobs, "paper")


# --------------------------------------------------------------------------- the improved one


def resample_outline(blob: Blob, n: int = IMPROVED_POINTS) -> np.ndarray:
    """(n, 2): the outline resampled to n points equally spaced along its length."""
    c = blob.contour
    closed = np.vstack([c, c[:1]])
    d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))]
    t = np.linspace(0.0, d[-1], n, endpoint=False)
    return np.column_stack([np.interp(t, d, closed[:, 0]), np.interp(t, d, closed[:, 1])])


def improved_signature(blob: Blob, n: int = IMPROVED_POINTS) -> np.ndarray:
    """(1 + scales, n): the centroid-distance signature (over its mean, weighted) and the
    triangle-area signatures (over their largest) of the outline resampled to n points by arc
    length."""
    P = resample_outline(blob, n)
    r = np.linalg.norm(P - blob.centroid, axis=1)
    rows = [RADIUS_WEIGHT * r / r.mean()]
    for frac in TAR_SCALES:
        s = max(1, n // frac)
        a, b = np.roll(P, s, axis=0), np.roll(P, -s, axis=0)
        area = 0.5 * (
            (a[:, 0] - P[:, 0]) * (b[:, 1] - P[:, 1]) - (b[:, 0] - P[:, 0]) * (a[:, 1] - P[:, 1])
        )
        rows.append(area / (np.abs(area).max() + 1e-12))
    return np.stack(rows)


def outline_shape(blob: Blob, n: int = IMPROVED_POINTS) -> np.ndarray:
    """(n,) complex: the resampled outline as x + iy about its mean, of unit norm (position
    and scale removed), for the Procrustes distance."""
    P = resample_outline(blob, n)
    z = P[:, 0] + 1j * P[:, 1]
    z = z - z.mean()
    return z / np.linalg.norm(z)


def procrustes_distances(z: np.ndarray, spectra: np.ndarray, mirrored: np.ndarray) -> np.ndarray:
    """The full Procrustes distance 1 - |<z, w>|^2 of a unit outline to unit outlines given by
    their conjugate spectra, at the best start point (FFT correlation), rotation (the
    correlation's phase) and, with the mirrored outlines' spectra, mirror image."""
    F = np.fft.fft(z)
    best = np.maximum(
        np.abs(np.fft.ifft(F[None] * spectra, axis=-1)).max(axis=-1),
        np.abs(np.fft.ifft(F[None] * mirrored, axis=-1)).max(axis=-1),
    )
    return 1.0 - best**2


def _mirror(sig: np.ndarray) -> np.ndarray:
    """The signature of the mirrored outline: the order reversed (an outline is always traced
    the same way round, so a mirrored part's convex corners keep their triangle areas' sign)."""
    return np.ascontiguousarray(sig[..., ::-1])


def template_spectra(templates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The templates' conjugate spectra, as they are and mirrored, and their squared norms
    (computed once per model)."""
    t = np.asarray(templates, dtype=np.float32)
    return (
        np.ascontiguousarray(np.conj(np.fft.rfft(t, axis=-1))),
        np.ascontiguousarray(np.conj(np.fft.rfft(_mirror(t), axis=-1))),
        np.sum(t.astype(float) ** 2, axis=(1, 2)),
    )


def correlate(queries: np.ndarray, spectra) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, t) each: the least squared distance between query and template signatures under
    every circular shift and the mirror image (FFT cross-correlation), the shift ``s`` that
    gives it (``np.roll(query, -s)`` lies on the template) and whether it is the mirror."""
    q = np.asarray(queries, dtype=np.float32)
    n = q.shape[-1]
    FT, FM, nt = spectra
    FQ = np.fft.rfft(q, axis=-1)
    corr = [np.fft.irfft((FQ[:, None] * F[None]).sum(axis=2), n=n, axis=-1) for F in (FT, FM)]
    best = [c.max(axis=-1) for c in corr]
    mirrored = best[1] > best[0]
    shift = np.where(mirrored, corr[1].argmax(axis=-1), corr[0].argmax(axis=-1))
    nq = np.sum(q.astype(float) ** 2, axis=(1, 2))[:, None]
    return nq + nt[None, :] - 2 * np.maximum(best[0], best[1]), shift, mirrored


def signature_distances(queries: np.ndarray, templates: np.ndarray) -> np.ndarray:
    """(q, t): the correlation distance of :func:`correlate` between signatures."""
    return correlate(queries, template_spectra(templates))[0]


@dataclass
class ImprovedRecognizer:
    """The improved recognizer. The trained instances nearest under the correlation distance
    (every start point, rotation and the mirror; scale removed by the signature) are compared
    again by two distances: dynamic time warping (dtaidistance, a band of ``DTW_WINDOW``
    points) of the signatures aligned by the best shift, which allows for stretches of the
    outline being longer or shorter, and the full Procrustes distance of the outlines
    themselves, which sees their overall form; each over its typical value on the training
    data, the second weighted by ``PROCRUSTES_WEIGHT``. The nearest instance names the object;
    the answer is void unless its distance is at most ``max_distance`` and the nearest instance
    of another object is ``min_ratio`` times farther. The scales and both thresholds are
    calibrated on the training data (:meth:`calibrate`)."""

    names: list[str]
    templates: np.ndarray  # (instances, channels, points): the signatures
    shapes: np.ndarray  # (instances, points) complex: the unit outlines
    max_distance: float = np.inf
    min_ratio: float = 1.0
    calibration: dict[str, float] = field(default_factory=dict)
    scales: tuple[float, float] = (1.0, 1.0)  # typical DTW and Procrustes distances

    def __post_init__(self) -> None:
        self.templates = np.asarray(self.templates, dtype=float)
        self.shapes = np.asarray(self.shapes, dtype=complex)
        if len(self.names) != len(self.templates) or len(self.shapes) != len(self.templates):
            raise ValueError("the model's names, signatures and outlines differ in number")
        self._names = np.asarray(self.names)
        self._spectra = template_spectra(self.templates)
        FT = self._spectra[0]
        w = np.full(FT.shape[-1], 2.0)
        w[0] = 1.0
        if self.templates.shape[-1] % 2 == 0:
            w[-1] = 1.0
        # per template, weighted spectrum magnitudes: the correlation is at most their
        # product with the query's (Cauchy-Schwarz per frequency), a bound on the distance
        self._bound = (np.abs(FT) * w).reshape(len(FT), -1) / self.templates.shape[-1]
        # the templates as DTW takes them: (points, channels), and mirrored
        self._series = np.ascontiguousarray(self.templates.transpose(0, 2, 1))
        self._mirrored = np.ascontiguousarray(_mirror(self.templates).transpose(0, 2, 1))
        self._shape_spectra = np.conj(np.fft.fft(self.shapes, axis=-1))
        self._mirror_spectra = np.conj(np.fft.fft(np.conj(self.shapes)[:, ::-1], axis=-1))

    @classmethod
    def from_blobs(cls, names: list[str], blobs: list[Blob]) -> ImprovedRecognizer:
        return cls(
            list(names),
            np.stack([improved_signature(b) for b in blobs]),
            np.stack([outline_shape(b) for b in blobs]),
        )

    def candidates(
        self, signature: np.ndarray, allowed: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The templates to compare again: the ``CANDIDATES`` nearest by correlation and the
        ``OTHER_CANDIDATES`` nearest of objects other than the nearest's, among the
        ``SCREENED`` with the smallest bound; their indices, shifts and mirror flags."""
        FT, FM, nt = self._spectra
        q = np.asarray(signature, dtype=np.float32)[None]
        mag = np.abs(np.fft.rfft(q, axis=-1)).reshape(-1)
        bound = float(np.sum(q.astype(float) ** 2)) + nt - 2 * (self._bound @ mag)
        if allowed is not None:
            bound = np.where(allowed, bound, np.inf)
        m = min(SCREENED, int(np.sum(np.isfinite(bound))))
        if m == 0:
            raise ValueError("the model has no trained instances to compare with")
        idx = np.argpartition(bound, m - 1)[:m] if m < len(bound) else np.arange(len(bound))
        d, shift, mirrored = correlate(q, (FT[idx], FM[idx], nt[idx]))
        order = np.lexsort((idx, d[0]))  # by distance, ties by index: deterministic
        idx, shift, mirrored = idx[order], shift[0, order], mirrored[0, order]
        names = self._names[idx]
        other = np.flatnonzero(names != names[0])[:OTHER_CANDIDATES]
        keep = np.union1d(np.arange(min(CANDIDATES, len(idx))), other)
        return idx[keep], shift[keep], mirrored[keep]

    def raw_distances(
        self, signature: np.ndarray, shape: np.ndarray, allowed: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The candidates' indices, DTW and Procrustes distances to a query."""
        idx, shift, mirrored = self.candidates(signature, allowed)
        q = np.asarray(signature, dtype=float)
        n = q.shape[-1]
        twice = np.ascontiguousarray(np.concatenate([q, q], axis=-1).T)  # rows: points
        dtw = np.empty(len(idx))
        for k, (i, s, m) in enumerate(zip(idx, shift, mirrored, strict=True)):
            a = twice[int(s) : int(s) + n]  # the query rolled by -s, (points, channels)
            t = self._mirrored[i] if m else self._series[i]
            dtw[k] = dtw_ndim.distance_fast(a, t, window=DTW_WINDOW)
        proc = procrustes_distances(shape, self._shape_spectra[idx], self._mirror_spectra[idx])
        return idx, dtw, proc

    def combine(self, dtw: np.ndarray, proc: np.ndarray) -> np.ndarray:
        return dtw / self.scales[0] + PROCRUSTES_WEIGHT * proc / self.scales[1]

    def distances(
        self, signature: np.ndarray, shape: np.ndarray, allowed: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The candidates' indices and their distances to the query."""
        idx, dtw, proc = self.raw_distances(signature, shape, allowed)
        return idx, self.combine(dtw, proc)

    def decide(self, idx: np.ndarray, d: np.ndarray) -> tuple[str, float, float]:
        """(nearest object, its distance, the ratio of the nearest other object's to it)."""
        k = int(np.argmin(d))
        names = self._names[idx]
        other = d[names != names[k]]
        ratio = float(other.min() / max(d[k], 1e-12)) if len(other) else np.inf
        return str(names[k]), float(d[k]), ratio

    def accepts(self, distance: float, ratio: float) -> bool:
        return distance <= self.max_distance and ratio >= self.min_ratio

    def recognize(self, blob: Blob) -> Recognition:
        d = self.distances(improved_signature(blob), outline_shape(blob))
        nearest, dist, ratio = self.decide(*d)
        name = nearest if self.accepts(dist, ratio) else None
        return Recognition(name, nearest, dist, None, blob.blobs, "improved")

    def loo(self) -> dict[str, np.ndarray]:
        """Every training instance recognized by the others (known: its own object's other
        instances among them) and by the other objects alone (unknown); the distances' scales
        set first, as the median DTW and Procrustes distances to the known cases' candidates."""
        n = len(self.templates)
        raw = []
        for i in range(n):
            known = np.ones(n, bool)
            known[i] = False
            unknown = self._names != self._names[i]
            raw.append(
                [self.raw_distances(self.templates[i], self.shapes[i], a) for a in (known, unknown)]
            )
        self.scales = (
            float(np.median(np.concatenate([r[0][1] for r in raw]))),
            float(np.median(np.concatenate([r[0][2] for r in raw]))),
        )
        out = {k: np.empty(n) for k in ("kd", "kr", "ud", "ur")}
        out["right"] = np.zeros(n, bool)
        for i, (k, u) in enumerate(raw):
            name, out["kd"][i], out["kr"][i] = self.decide(k[0], self.combine(k[1], k[2]))
            out["right"][i] = name == self._names[i]
            _, out["ud"][i], out["ur"][i] = self.decide(u[0], self.combine(u[1], u[2]))
        return out

    def calibrate(self, target_void: float = TARGET_VOID, loo=None) -> dict[str, np.ndarray]:
        """Set the scales and choose (max_distance, min_ratio) on the training instances by
        :func:`calibrate_reject` over :meth:`loo`; returns the leave-one-out results."""
        r = self.loo() if loo is None else loo
        self.max_distance, self.min_ratio, self.calibration = calibrate_reject(r, target_void)
        return r


def calibrate_reject(loo: dict[str, np.ndarray], target_void: float = TARGET_VOID):
    """A reject rule (max distance, min ratio) from leave-one-out results: ``kd``, ``kr`` the
    nearest distance and ratio of each instance among the others, ``right`` whether the
    nearest is its own object, ``ud``, ``ur`` the same with its object left out whole. Among
    the rules that return at least ``target_void`` of the left-out objects void, the one with
    the most instances right; returns (max_distance, min_ratio, its rates)."""
    kd, kr, right, ud, ur = (np.asarray(loo[k]) for k in ("kd", "kr", "right", "ud", "ur"))
    best = (-1.0, np.inf, 1.0, 0.0)
    for rho in np.round(np.arange(1.0, 2.001, 0.025), 3):
        for tau in np.unique(np.quantile(np.r_[ud, kd], np.linspace(0.0, 1.0, 201))):
            void = float(np.mean(~((ud <= tau) & (ur >= rho))))
            acc = float(np.mean(right & (kd <= tau) & (kr >= rho)))
            if void >= target_void and acc > best[0]:
                best = (acc, float(tau), float(rho), void)
    acc, tau, rho, void = best
    return (
        tau,
        rho,
        {
            "leave_one_out_top1": acc,
            "leave_one_object_out_void": void,
            "nearest_neighbour_top1": float(np.mean(right)),
            "target_void": target_void,
        },
    )


def loo_from_matrix(D: np.ndarray, names) -> dict[str, np.ndarray]:
    """:func:`calibrate_reject`'s leave-one-out results from a full distance matrix (for the
    baseline, whose distance is cheap)."""
    names = np.asarray(names)
    D = np.array(D, dtype=float)
    np.fill_diagonal(D, np.inf)
    same = names[:, None] == names[None]

    def nearest(M):
        k = np.argmin(M, axis=1)
        d = M[np.arange(len(M)), k]
        other = np.where(names[None] == names[k][:, None], np.inf, M).min(axis=1)
        return names[k], d, other / np.maximum(d, 1e-12)

    cls, kd, kr = nearest(D)
    _, ud, ur = nearest(np.where(same, np.inf, D))
    return {"kd": kd, "kr": kr, "right": cls == names, "ud": ud, "ur": ur}


# --------------------------------------------------------------------------- the model


def _encode(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


def _decode(text: str, shape) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype="<f4").astype(float).reshape(shape)


@dataclass
class SignatureModel:
    """Trained objects for both recognizers, their calibrations, and how they were trained."""

    objects: list[TrainedObject]
    improved: ImprovedRecognizer
    tolerance: float  # the paper method's tolerance (relative), calibrated
    paper_calibration: dict[str, float] = field(default_factory=dict)

    def recognize(
        self,
        img: np.ndarray,
        method: str = "improved",
        tolerance: float | None = None,
        verification: float = DEFAULT_VERIFICATION,
    ) -> Recognition:
        if method not in ("paper", "improved"):
            raise ValueError(f"method must be 'paper' or 'improved', got {method!r}")
        blob = blob_from_image(img, descriptors=method == "paper")
        if method == "paper":
            return recognize_paper(
                self.objects, blob, self.tolerance if tolerance is None else tolerance, verification
            )
        return self.improved.recognize(blob)

    def summary(self) -> dict[str, Any]:
        """What was trained and how the decisions were calibrated (the model's calibration
        rates are leave-one-out estimates on the training images)."""
        return {
            "objects": len(self.objects),
            "instances": int(sum(o.instances for o in self.objects)),
            "improved": {
                "max_distance": self.improved.max_distance,
                "min_ratio": self.improved.min_ratio,
                **self.improved.calibration,
            },
            "paper": {
                "tolerance": self.tolerance,
                "verification": DEFAULT_VERIFICATION,
                **{k: v for k, v in self.paper_calibration.items() if k != "curve"},
            },
        }

    def to_dict(self) -> dict[str, Any]:
        rec = self.improved
        return {
            "format": FORMAT,
            "version": 1,
            "paper": {
                "tolerance": self.tolerance,
                "verification_default": DEFAULT_VERIFICATION,
                "calibration": self.paper_calibration,
                "rulers": N_RULERS,
                "objects": [
                    {
                        "name": o.name,
                        "instances": o.instances,
                        "descriptor_mean": o.descriptor_mean,
                        "descriptor_std": o.descriptor_std,
                        "polar_mean": o.polar_mean,
                        "polar_min": o.polar_min,
                        "polar_max": o.polar_max,
                        "offset_mean": o.offset_mean,
                    }
                    for o in self.objects
                ],
            },
            "improved": {
                "names": rec.names,
                "shape": list(rec.templates.shape),
                "templates_f4_base64": _encode(rec.templates),
                "outlines_f4_base64": _encode(np.stack([rec.shapes.real, rec.shapes.imag], 1)),
                "scales": list(rec.scales),
                "max_distance": rec.max_distance,
                "min_ratio": rec.min_ratio,
                "calibration": rec.calibration,
            },
        }

    def save(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> SignatureModel:
        d = read_json(path, "signature model")
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise ValueError(
                f"{path} is not an iiir signature model (made by iiir signature train)"
            )
        try:
            objects = [
                TrainedObject(
                    name=o["name"],
                    instances=int(o["instances"]),
                    descriptor_mean=dict(o["descriptor_mean"]),
                    descriptor_std=dict(o["descriptor_std"]),
                    polar_mean=np.asarray(o["polar_mean"], float),
                    polar_min=np.asarray(o["polar_min"], float),
                    polar_max=np.asarray(o["polar_max"], float),
                    offset_mean=np.asarray(o["offset_mean"], float),
                )
                for o in d["paper"]["objects"]
            ]
            imp = d["improved"]
            n, points = int(imp["shape"][0]), int(imp["shape"][-1])
            outlines = _decode(imp["outlines_f4_base64"], (n, 2, points))
            rec = ImprovedRecognizer(
                list(imp["names"]),
                _decode(imp["templates_f4_base64"], imp["shape"]),
                outlines[:, 0] + 1j * outlines[:, 1],
                float(imp["max_distance"]),
                float(imp["min_ratio"]),
                dict(imp.get("calibration") or {}),
                (float(imp["scales"][0]), float(imp["scales"][1])),
            )
            return cls(
                objects,
                rec,
                float(d["paper"]["tolerance"]),
                dict(d["paper"].get("calibration") or {}),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"signature model {path} is damaged ({exc})") from None


def paper_cases(objects: list[TrainedObject], blobs_by_name: dict[str, list[Blob]]) -> list:
    """The leave-one-out cases of :func:`calibrate_paper_tolerance`: per training instance,
    its name, blob and signature, the objects with its own trained without it, and the
    other objects only; of each, just those whose class holds the blob (no other object
    can answer in :func:`recognize_paper`, at any tolerance)."""
    cases = []
    for name, blobs in blobs_by_name.items():
        others = [o for o in objects if o.name != name]
        for i, b in enumerate(blobs):
            rest = [x for j, x in enumerate(blobs) if j != i]
            own = [train_object(name, rest)] if rest else []
            known = [o for o in own + others if o.in_class(b)]
            unknown = [o for o in others if o.in_class(b)]
            cases.append((name, b, polar_signature(b), known, unknown))
    return cases


def calibrate_paper_tolerance(
    objects: list[TrainedObject],
    blobs_by_name: dict[str, list[Blob]],
    verification: float = DEFAULT_VERIFICATION,
    tolerances: tuple[float, ...] = tuple(k / 50 for k in range(1, 31)),
    target_void: float = TARGET_VOID,
    cases: list | None = None,
) -> tuple[float, dict[str, float]]:
    """The paper method's tolerance at the default percentage of verification: on the training
    instances, each against its own object trained without it (known) and against the other
    objects only (unknown); the tolerance with the most known right among those returning at
    least ``target_void`` of the unknown void (else the one with the most void). ``cases``,
    from :func:`paper_cases`, saves building them again for another verification."""
    if cases is None:
        cases = paper_cases(objects, blobs_by_name)
    results = []
    for tol in tolerances:
        right = sum(
            recognize_paper(known, b, tol, verification, sig).name == name
            for name, b, sig, known, _ in cases
        )
        void = sum(
            recognize_paper(unknown, b, tol, verification, sig).name is None
            for _, b, sig, _, unknown in cases
        )
        results.append((float(tol), right / len(cases), void / len(cases)))
    ok = [r for r in results if r[2] >= target_void]
    tol, acc, v = max(ok, key=lambda r: r[1]) if ok else max(results, key=lambda r: r[2])
    return tol, {
        "leave_one_out_top1": acc,
        "leave_one_object_out_void": v,
        "verification": verification,
        "curve": [list(r) for r in results],
    }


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


def polar_table(blobs: list[Blob], n_rulers: int = 10, scale: float = 1.0) -> list[list]:
    """The seed's Table 1 for an object shown several times: per parameter P_i (the polar
    signature's ruler i, from the MIA, in px times ``scale``) min, max, mean, the dispersion
    (max - min) / mean, and the number of ruler tools that measure it."""
    P = [polar_signature(b, n_rulers, normalize=False) * scale for b in blobs]
    if n_rulers % 2 == 0:  # each showing in the MIA's sense nearer the first's (train_object)
        P = [
            p if np.sum((p - P[0]) ** 2) <= np.sum((other_sense(p) - P[0]) ** 2) else other_sense(p)
            for p in P
        ]
    P = np.stack(P)
    lo, hi, mean = P.min(axis=0), P.max(axis=0), P.mean(axis=0)
    return [[i + 1, lo[i], hi[i], mean[i], (hi[i] - lo[i]) / mean[i], 1] for i in range(n_rulers)]


def train(
    images: dict[str, list[np.ndarray]],
    calibrate_paper: bool = True,
    target_void: float | None = None,
) -> SignatureModel:
    """Train both recognizers on images per object name, and calibrate their decisions so
    that ``target_void`` (default ``TARGET_VOID``) of unknown objects come back void."""
    target = TARGET_VOID if target_void is None else float(target_void)
    if not 0.0 < target < 1.0:
        raise ValueError(f"the target void share must be between 0 and 1, got {target}")
    if not images or any(len(v) == 0 for v in images.values()):
        raise ValueError("every object needs at least one training image")
    blobs = {name: [blob_from_image(img) for img in imgs] for name, imgs in images.items()}
    objects = [train_object(name, bs) for name, bs in blobs.items()]
    names = [name for name, bs in blobs.items() for _ in bs]
    improved = ImprovedRecognizer.from_blobs(names, [b for bs in blobs.values() for b in bs])
    if len(blobs) > 1:
        improved.calibrate(target)
    tolerance, cal = 0.1, {}
    if calibrate_paper and len(blobs) > 1:
        tolerance, cal = calibrate_paper_tolerance(objects, blobs, target_void=target)
    return SignatureModel(objects, improved, tolerance, cal)


def match_shapes_matrix(blobs_a: list[Blob], blobs_b: list[Blob]) -> np.ndarray:
    """OpenCV's ``matchShapes`` (Hu moments, method I1) between every pair of blobs: the
    library baseline's distance."""
    ca = [b.contour.astype(np.float32).reshape(-1, 1, 2) for b in blobs_a]
    cb = [b.contour.astype(np.float32).reshape(-1, 1, 2) for b in blobs_b]
    return np.array([[cv2.matchShapes(x, y, cv2.CONTOURS_MATCH_I1, 0.0) for y in cb] for x in ca])


@dataclass
class MatchShapesRecognizer:
    """The library baseline under the same rules as the improved recognizer: the nearest
    trained instance by ``matchShapes``, void unless near enough and clearly nearer than
    another object, both calibrated the same way on the same training data."""

    names: list[str]
    blobs: list[Blob]
    max_distance: float = np.inf
    min_ratio: float = 1.0
    calibration: dict[str, float] = field(default_factory=dict)

    def calibrate(self, target_void: float = TARGET_VOID) -> dict[str, np.ndarray]:
        loo = loo_from_matrix(match_shapes_matrix(self.blobs, self.blobs), self.names)
        self.max_distance, self.min_ratio, self.calibration = calibrate_reject(loo, target_void)
        return loo

    def recognize(self, blob: Blob) -> Recognition:
        d = match_shapes_matrix([blob], self.blobs)[0]
        names = np.asarray(self.names)
        k = int(np.argmin(d))
        other = d[names != names[k]]
        ratio = float(other.min() / max(d[k], 1e-12)) if len(other) else np.inf
        ok = d[k] <= self.max_distance and ratio >= self.min_ratio
        return Recognition(
            str(names[k]) if ok else None, str(names[k]), float(d[k]), None, blob.blobs, "hu"
        )
