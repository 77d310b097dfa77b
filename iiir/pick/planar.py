"""Planar calibration: image pixels to a working plane (mm) (Kwon et al., section 4).

One API for four maps, each fitted on pixel/plane pairs and then applied to
new pixels: ``fit_planar(method, pixels, plane_mm)``.

* ``grid``: Kwon et al.'s per-block scale factors. The taught points form a
  lattice (the paper's 4 x 4 solid circles); between adjacent lattice lines
  each block has its own scales S_x, S_y, and a pixel maps from the lattice
  line at or below it, counted from the origin: x = x_p + S_x(p, q) (a - a_p),
  y = y_q + S_y(p, q) (b - b_q). The image and the plane are taken as
  parallel, so the plane's x follows one image axis and y the other.
* ``affine``: a global affine map (least squares).
* ``homography``: a plane-to-plane projective map (OpenCV, direct linear fit).
* ``camera``: a homography after OpenCV's lens model (intrinsics and
  distortion; given, for example from other views of a target, or estimated
  from the pairs themselves with the image size), and a smooth correction of
  what remains: Gaussian-process interpolation of the fit residuals, whose
  length is the fit points' spacing (a flexed target, a tilted sensor and an
  imperfect lens model all leave such smooth residuals).

Degenerate input raises ``ValueError`` naming the problem: too few points,
points that do not span the plane (collinear), NaN, pixels outside the image.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import cv2
import numpy as np

MapMethod = Literal["grid", "affine", "homography", "camera"]
METHODS: tuple[str, ...] = get_args(MapMethod)
#: Fewest pairs each method can be fitted from.
MIN_PAIRS = {"grid": 4, "affine": 3, "homography": 4, "camera": 4}
#: The camera method's residual correction: the Gaussian process's noise over signal variance.
GP_NOISE_RATIO = 0.3


def _as_points(a, name: str) -> np.ndarray:
    try:
        p = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, shape (N, 2)") from None
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} hold NaN or infinite values")
    return p


def check_pairs(pixels, plane_mm, method: str, image_size=None) -> tuple[np.ndarray, np.ndarray]:
    """Pixels and plane points as (N, 2) arrays, checked for the method (see the module)."""
    if method not in METHODS:
        raise ValueError(f"unknown planar method {method!r} (one of {', '.join(METHODS)})")
    px, pl = _as_points(pixels, "pixels"), _as_points(plane_mm, "plane points")
    if len(px) != len(pl):
        raise ValueError(f"{len(px)} pixels but {len(pl)} plane points")
    if len(px) < MIN_PAIRS[method]:
        raise ValueError(
            f"the {method} map needs at least {MIN_PAIRS[method]} pairs, got {len(px)}"
        )
    if image_size is not None:
        check_inside(px, image_size)
    for p, name in ((px, "pixels"), (pl, "plane points")):
        s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
        if s[0] == 0 or s[1] < 1e-6 * s[0] * np.sqrt(len(p)):
            raise ValueError(f"the {name} are collinear: they do not span the plane")
    return px, pl


def check_inside(pixels: np.ndarray, image_size) -> None:
    w, h = _image_size(image_size)
    out = (pixels[:, 0] < -0.5) | (pixels[:, 1] < -0.5) | (pixels[:, 0] > w - 0.5)
    out |= pixels[:, 1] > h - 0.5
    if np.any(out):
        k = int(np.flatnonzero(out)[0])
        raise ValueError(
            f"pixel {pixels[k].tolist()} lies outside the {w} x {h} image ({int(out.sum())} do)"
        )


def _image_size(image_size) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"the image size must be W,H, got {image_size!r}") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"the image size must be positive, got {w} x {h}")
    return w, h


# --------------------------------------------------------------------------- the maps


@dataclass
class PlanarMap:
    """A fitted map; ``apply`` takes (N, 2) pixels to (N, 2) plane mm."""

    method: str
    params: dict[str, Any] = field(default_factory=dict)

    def apply(self, pixels) -> np.ndarray:  # pragma: no cover - every method overrides
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        return {"method": self.method, **self.params}


@dataclass
class AffineMap(PlanarMap):
    A: np.ndarray = field(default_factory=lambda: np.eye(2, 3))

    def apply(self, pixels) -> np.ndarray:
        p = _as_points(pixels, "pixels")
        return p @ self.A[:, :2].T + self.A[:, 2]


@dataclass
class HomographyMap(PlanarMap):
    H: np.ndarray = field(default_factory=lambda: np.eye(3))

    def apply(self, pixels) -> np.ndarray:
        p = _as_points(pixels, "pixels")
        return cv2.perspectiveTransform(p.reshape(-1, 1, 2), self.H).reshape(-1, 2)


@dataclass
class BlockScaleMap(PlanarMap):
    """Kwon et al.'s per-block scale factors (see the module)."""

    axes: tuple[int, int] = (0, 1)  # the image axis that plane x follows, and y
    lines_px: tuple[np.ndarray, np.ndarray] = (np.zeros(2), np.zeros(2))  # per plane axis
    lines_mm: tuple[np.ndarray, np.ndarray] = (np.zeros(2), np.zeros(2))
    scales: tuple[np.ndarray, np.ndarray] = (np.ones((1, 1)), np.ones((1, 1)))  # (p, q) blocks

    def apply(self, pixels) -> np.ndarray:
        p = _as_points(pixels, "pixels")
        a, b = p[:, self.axes[0]], p[:, self.axes[1]]
        blocks = [_block_index(self.lines_px[0], a), _block_index(self.lines_px[1], b)]
        p_idx, q_idx = blocks
        sx = self.scales[0][p_idx, q_idx]
        sy = self.scales[1][p_idx, q_idx]
        x = self.lines_mm[0][p_idx] + sx * (a - self.lines_px[0][p_idx])
        y = self.lines_mm[1][q_idx] + sy * (b - self.lines_px[1][q_idx])
        return np.column_stack([x, y])


def _block_index(lines: np.ndarray, coord: np.ndarray) -> np.ndarray:
    """The block (0 .. len - 2) between adjacent lattice lines that holds each coordinate; the
    first or last block beyond the lattice. The lines run up or down the image axis."""
    n = len(lines)
    if lines[-1] > lines[0]:
        k = np.searchsorted(lines, coord, side="right") - 1
    else:
        k = n - 1 - np.searchsorted(lines[::-1], coord, side="left")
    return np.clip(k, 0, n - 2)


@dataclass
class CameraMap(PlanarMap):
    K: np.ndarray = field(default_factory=lambda: np.eye(3))
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    H: np.ndarray = field(default_factory=lambda: np.eye(3))
    gp_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    gp_weights: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    gp_length: float = 1.0

    def base(self, pixels) -> np.ndarray:
        p = _as_points(pixels, "pixels")
        und = cv2.undistortPoints(p.reshape(-1, 1, 2), self.K, self.dist).reshape(-1, 2)
        return cv2.perspectiveTransform(und.reshape(-1, 1, 2), self.H).reshape(-1, 2)

    def apply(self, pixels) -> np.ndarray:
        q = self.base(pixels)
        if len(self.gp_points):
            q = q + _kernel(q, self.gp_points, self.gp_length) @ self.gp_weights
        return q


def _kernel(a: np.ndarray, b: np.ndarray, length: float) -> np.ndarray:
    d2 = np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=-1)
    return np.exp(-d2 / (2 * length**2))


# --------------------------------------------------------------------------- fitting


def fit_planar(
    method: str,
    pixels,
    plane_mm,
    image_size=None,
    camera: tuple[np.ndarray, np.ndarray] | None = None,
    smooth: bool = True,
    focal_px: float | None = None,
) -> PlanarMap:
    """Fit a planar map (see the module). ``camera`` = (K, distortion) for the camera method;
    without it the lens is estimated from the pairs, which needs ``image_size`` (and, to hold
    the focal length, ``focal_px``)."""
    px, pl = check_pairs(pixels, plane_mm, method, image_size)
    if method == "affine":
        X = np.column_stack([px, np.ones(len(px))])
        sol, *_ = np.linalg.lstsq(X, pl, rcond=None)
        A = sol.T
        return AffineMap("affine", {"A": A}, A)
    if method == "homography":
        H = _homography(px, pl)
        return HomographyMap("homography", {"H": H}, H)
    if method == "grid":
        return _fit_grid(px, pl)
    return _fit_camera(px, pl, image_size, camera, smooth, focal_px)


def _homography(px: np.ndarray, pl: np.ndarray) -> np.ndarray:
    H, _ = cv2.findHomography(px, pl, 0)
    if H is None or not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-300:
        raise ValueError("no homography fits these pairs (are four of them collinear?)")
    return H


def _lattice_shape(n: int) -> tuple[int, int]:
    """The most nearly square rows x columns that hold n taught points."""
    r = int(np.floor(np.sqrt(n)))
    while r > 1 and n % r:
        r -= 1
    if r < 2:
        raise ValueError(f"the grid method needs the taught points on a lattice; {n} cannot be")
    return r, n // r


def _plane_lattice(pl: np.ndarray) -> np.ndarray | None:
    """(rows, cols) point indices when the plane points lie on a complete lattice of lines of
    constant x and y (a printed grid taught in its own axes), else None."""
    span = float(np.ptp(pl, axis=0).max())

    def lines(v):
        u = np.sort(v)
        cut = np.flatnonzero(np.diff(u) > 1e-6 * max(span, 1e-12)) + 1
        return np.array([g.mean() for g in np.split(u, cut)])

    xs, ys = lines(pl[:, 0]), lines(pl[:, 1])
    if len(xs) < 2 or len(ys) < 2 or len(xs) * len(ys) != len(pl):
        return None
    i = np.argmin(np.abs(pl[:, 1, None] - ys[None]), axis=1)
    j = np.argmin(np.abs(pl[:, 0, None] - xs[None]), axis=1)
    node = -np.ones((len(ys), len(xs)), int)
    node[i, j] = np.arange(len(pl))
    return None if np.any(node < 0) else node


def _fit_grid(px: np.ndarray, pl: np.ndarray) -> BlockScaleMap:
    """Kwon's blocks: the taught points sorted into lattice rows along the image axis that the
    plane's y follows, each row's points along the other axis."""
    ax = int(np.argmax([abs(np.corrcoef(px[:, k], pl[:, 0])[0, 1]) for k in (0, 1)]))
    ay = 1 - ax
    node = _plane_lattice(pl)
    if node is None:  # the plane points are not on lattice lines: sort the pixels into rows
        rows, cols = _lattice_shape(len(px))
        order = np.argsort(px[:, ay], kind="stable")
        chunks = [order[i * cols : (i + 1) * cols] for i in range(rows)]
        node = np.array([c[np.argsort(px[c, ax], kind="stable")] for c in chunks])
    rows, cols = node.shape  # (rows, cols) indices, rows along b, columns along a
    # a plane axis may run against its image axis: order lines by the plane coordinate
    A, B = px[node, ax], px[node, ay]
    X, Y = pl[node, 0], pl[node, 1]
    a_lines, b_lines = A.mean(axis=0), B.mean(axis=1)
    x_lines, y_lines = X.mean(axis=0), Y.mean(axis=1)
    for lines, what in ((a_lines, "columns"), (b_lines, "rows")):
        if not (np.all(np.diff(lines) > 0) or np.all(np.diff(lines) < 0)):
            raise ValueError(
                f"the taught points' {what} are not in order across the image: the image is "
                "turned too far against the plane's axes for per-block scale factors"
            )
    sx, sy = np.empty((cols - 1, rows - 1)), np.empty((cols - 1, rows - 1))
    for p in range(cols - 1):
        for q in range(rows - 1):
            da = A[q : q + 2, p + 1] - A[q : q + 2, p]
            db = B[q + 1, p : p + 2] - B[q, p : p + 2]
            if np.any(np.abs(da) < 1e-9) or np.any(np.abs(db) < 1e-9):
                raise ValueError("two taught points share a pixel column or row")
            sx[p, q] = np.mean((X[q : q + 2, p + 1] - X[q : q + 2, p]) / da)
            sy[p, q] = np.mean((Y[q + 1, p : p + 2] - Y[q, p : p + 2]) / db)
    params = {
        "axes": [ax, ay],
        "lines_px": [a_lines, b_lines],
        "lines_mm": [x_lines, y_lines],
        "scale_x": sx,
        "scale_y": sy,
    }
    return BlockScaleMap("grid", params, (ax, ay), (a_lines, b_lines), (x_lines, y_lines), (sx, sy))


def estimate_camera(
    px: np.ndarray, pl: np.ndarray, image_size, focal_px: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Intrinsics and distortion from one view of planar pairs (OpenCV): the principal point at
    the image centre, square pixels, no tangential terms; k1 and k2 from 8 pairs on, k1 alone
    below. A nearly fronto-parallel view cannot tell the focal length from the distance: give
    ``focal_px`` (the lens's and the sensor's datasheet) to hold it."""
    if image_size is None:
        raise ValueError("the camera method needs the image size (--image-size W,H) or a lens")
    w, h = _image_size(image_size)
    if len(px) < 6:
        raise ValueError("estimating the lens needs at least 6 pairs")
    obj = np.column_stack([pl, np.zeros(len(pl))]).astype(np.float32)
    f0 = float(focal_px) if focal_px is not None else float(max(w, h))
    if not f0 > 0:
        raise ValueError(f"the focal length must be positive, got {focal_px}")
    K0 = np.array([[f0, 0, w / 2], [0, f0, h / 2], [0, 0, 1]], float)
    flags = (
        cv2.CALIB_USE_INTRINSIC_GUESS
        | cv2.CALIB_FIX_PRINCIPAL_POINT
        | cv2.CALIB_FIX_ASPECT_RATIO
        | cv2.CALIB_ZERO_TANGENT_DIST
        | cv2.CALIB_FIX_K3
    )
    if len(px) < 8:
        flags |= cv2.CALIB_FIX_K2
    if focal_px is not None:
        flags |= cv2.CALIB_FIX_FOCAL_LENGTH
    try:
        _, K, dist, _, _ = cv2.calibrateCamera(
            [obj], [px.astype(np.float32).reshape(-1, 1, 2)], (w, h), K0, np.zeros(5), flags=flags
        )
    except cv2.error as exc:
        raise ValueError(f"the lens cannot be estimated from these pairs ({exc.err})") from None
    return K, dist.ravel()


def _fit_camera(px, pl, image_size, camera, smooth: bool, focal_px=None) -> CameraMap:
    if camera is None:
        K, dist = estimate_camera(px, pl, image_size, focal_px)
    else:
        K, dist = (np.asarray(camera[0], float), np.asarray(camera[1], float).ravel())
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or not np.all(np.isfinite(dist)):
            raise ValueError("the lens must be a 3 x 3 camera matrix and finite distortion")
    und = cv2.undistortPoints(px.reshape(-1, 1, 2), K, dist).reshape(-1, 2)
    H = _homography(und, pl)
    m = CameraMap("camera", {}, K, dist, H)
    if smooth and len(px) >= 6:
        base = m.base(px)
        d = np.sqrt(np.sum((base[:, None] - base[None]) ** 2, axis=-1))
        np.fill_diagonal(d, np.inf)
        length = float(np.median(d.min(axis=1)))
        G = _kernel(base, base, length) + GP_NOISE_RATIO * np.eye(len(base))
        m.gp_points, m.gp_length = base, length
        m.gp_weights = np.linalg.solve(G, pl - base)
    m.params = {
        "K": K,
        "dist": dist,
        "H": H,
        "gp_length_mm": m.gp_length if smooth else None,
        "gp_points": m.gp_points,
        "gp_weights": m.gp_weights,
    }
    return m


def errors_mm(m: PlanarMap, pixels, plane_mm) -> np.ndarray:
    """The distance (mm) between each pair's plane point and the map's image of its pixel."""
    return np.linalg.norm(m.apply(pixels) - _as_points(plane_mm, "plane points"), axis=1)
