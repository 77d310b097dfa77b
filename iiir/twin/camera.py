"""The inspection camera twin: a pinhole camera on the flange imaging the plate's mark.

Each image is a projective warp (OpenCV) of a high-resolution texture of the
plate's face, the printed circular mark on it, seen from the camera's actual
pose: rendered at ``supersample`` times the sensor's resolution and averaged
down (anti-aliasing), averaged over the exposure from the poses at several
instants within it (motion blur), lit as :class:`Lighting` says (an
illumination gradient, vignetting, a seam and a stain on the belt around the
part, a specular highlight on the plate, a gain that drifts from image to
image), blurred by the lens (a Gaussian point spread), with optional radial
lens distortion and sensor noise, quantised to 8 bits. A region of interest
renders only that part of the sensor (the camera's ROI readout, for the 60 Hz
feedback frames). The focal length is chosen so that at the part's stand-off
the image scale is the paper's 0.1865 mm/pixel; ``focal_error`` makes the
real lens differ from that, which only a camera calibration measures.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np

from iiir import paper
from iiir.frames import invert_transform

PLATE_GRAY, MARK_GRAY, BACKGROUND_GRAY = 210.0, 35.0, 90.0


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics and sensor of the inspection camera (OpenCV camera axes): the twin's truth.

    The datasheet's focal length is stand-off / scale, so that a fronto-parallel
    plane at ``standoff_mm`` images at ``scale_mm_per_px``, and its principal point
    is the image's centre, with no distortion. The real lens differs from that, as a
    real one does, by what only a camera calibration measures: ``focal_error``
    (relative, along x), ``fy_ratio`` (fy / fx), ``principal_offset_px`` and the
    radial distortion ``distortion_k1``, ``distortion_k2`` (OpenCV's model).
    """

    width: int = 640
    height: int = 480
    standoff_mm: float = 250.0
    scale_mm_per_px: float = paper.IMAGE_SCALE_MM_PER_PX
    focal_error: float = -0.0011
    fy_ratio: float = 1.0021
    principal_offset_px: tuple[float, float] = (2.6, -1.8)
    fps: float = paper.CAMERA_FPS
    exposure_s: float = 0.002
    #: from the middle of the exposure until the image is read out and analysed
    readout_s: float = 0.010
    psf_sigma_px: float = 0.7
    noise_gray: float = 2.0
    distortion_k1: float = -0.042
    distortion_k2: float = 0.011
    supersample: int = 3
    blur_substeps: int = 5

    @property
    def nominal_focal_px(self) -> float:
        return self.standoff_mm / self.scale_mm_per_px

    @property
    def focal_px(self) -> float:
        """The real focal length along x in pixels."""
        return self.nominal_focal_px * (1.0 + self.focal_error)

    @property
    def distortion(self) -> np.ndarray:
        return np.array([self.distortion_k1, self.distortion_k2, 0.0, 0.0, 0.0])

    def K(self, supersample: int = 1) -> np.ndarray:
        """The real intrinsic matrix (pixel centres at integers), optionally supersampled."""
        s = supersample
        fx, fy = self.focal_px * s, self.focal_px * self.fy_ratio * s
        cx = (self.width * s - 1) / 2.0 + self.principal_offset_px[0] * s
        cy = (self.height * s - 1) / 2.0 + self.principal_offset_px[1] * s
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def intrinsics(self):
        """The true intrinsics (:class:`iiir.inspect.cell.Intrinsics`), for a truth cell."""
        from iiir.inspect.cell import Intrinsics

        K = self.K()
        return Intrinsics(
            float(K[0, 0]),
            float(K[1, 1]),
            float(K[0, 2]),
            float(K[1, 2]),
            tuple(float(x) for x in self.distortion),
            self.width,
            self.height,
        )

    def ideal(self) -> CameraModel:
        """A camera as its datasheet says, without blur, noise or distortion (for tests)."""
        return replace(
            self,
            focal_error=0.0,
            fy_ratio=1.0,
            principal_offset_px=(0.0, 0.0),
            psf_sigma_px=0.0,
            noise_gray=0.0,
            distortion_k1=0.0,
            distortion_k2=0.0,
        )


@dataclass(frozen=True)
class Lighting:
    """The light on the scene and the belt around the part (the twin's; pixels, gray levels).

    ``belt_gray``: the belt's gray level around the part; ``gradient``: the
    relative change of the illumination across the image's
    width, along ``gradient_angle_deg``; ``vignetting``: its relative fall-off
    at the image's corners (quadratic in the radius); ``seam``: a band on the
    belt (centre column, width, gray levels added), running along the image's
    rows; ``stain``: a disc on the belt (column, row, radius, gray levels
    added); ``highlight``: a specular spot on the plate (column, row, std,
    gray levels added); ``gain_drift``: the std of the camera's gain from one
    image to the next.
    """

    belt_gray: float = BACKGROUND_GRAY
    gradient: float = 0.0
    gradient_angle_deg: float = 30.0
    vignetting: float = 0.0
    seam: tuple[float, float, float] | None = None
    stain: tuple[float, float, float, float] | None = None
    highlight: tuple[float, float, float, float] | None = None
    gain_drift: float = 0.0

    @classmethod
    def disturbed(cls) -> Lighting:
        """A real belt: every disturbance at once (a 30 px seam 40 gray levels brighter beside
        the plate, a dark stain at its edge, a highlight near the mark, 15 % gradient, 20 %
        vignetting, 3 % gain drift)."""
        return cls(
            gradient=0.15,
            vignetting=0.2,
            seam=(570.0, 30.0, 40.0),
            stain=(95.0, 250.0, 22.0, -35.0),
            highlight=(265.0, 190.0, 18.0, 30.0),
            gain_drift=0.03,
        )

    def illumination(self, u: np.ndarray, v: np.ndarray, width: int, height: int) -> np.ndarray:
        a = np.radians(self.gradient_angle_deg)
        cu, cv = (width - 1) / 2, (height - 1) / 2
        along = ((u - cu) * np.cos(a) + (v - cv) * np.sin(a)) / width
        r2 = ((u - cu) ** 2 + (v - cv) ** 2) / (cu**2 + cv**2)
        return (1.0 + self.gradient * along) * (1.0 - self.vignetting * r2)


@dataclass(frozen=True)
class PlateFace:
    """The printed face of a plate: a rectangle with a circular mark at its centre.

    ``u_axis``, ``v_axis`` span the face and ``center_mm`` is the mark's centre,
    all in the part's model frame (from the part spec's ``mark``).
    """

    center_mm: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    size_mm: tuple[float, float]
    mark_radius_mm: float

    @classmethod
    def from_part(cls, part) -> PlateFace:
        m = part.mark
        if not m or m.get("shape") != "circle":
            raise ValueError(f"part {part.name} has no circular mark to image")
        return cls(
            np.asarray(m["center_mm"], float),
            np.asarray(m["u_axis"], float),
            np.asarray(m["v_axis"], float),
            tuple(m["face_size_mm"]),
            float(m["radius_mm"]),
        )


@functools.lru_cache(maxsize=4)
def _texture(size_mm: tuple[float, float], radius_mm: float, px_per_mm: float) -> np.ndarray:
    """The face as a float32 image: plate gray, the mark anti-aliased (4x drawn, then areas)."""
    w, h = int(round(size_mm[0] * px_per_mm)), int(round(size_mm[1] * px_per_mm))
    k = 4
    big = np.full((h * k, w * k), PLATE_GRAY, np.float32)
    shift = 4  # sub-pixel drawing: coordinates in 1/16 pixel
    c = (int(round((w * k - 1) / 2 * 2**shift)), int(round((h * k - 1) / 2 * 2**shift)))
    cv2.circle(
        big, c, int(round(radius_mm * px_per_mm * k * 2**shift)), MARK_GRAY, -1, cv2.LINE_8, shift
    )
    return cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)


TEXTURE_PX_PER_MM = 20.0


@functools.lru_cache(maxsize=4)
def _ones(shape: tuple[int, int]) -> np.ndarray:
    """The face's coverage texture (all ones), read-only."""
    out = np.ones(shape, np.float32)
    out.setflags(write=False)
    return out


def face_homography(
    camera: CameraModel, face: PlateFace, model2camera: np.ndarray, supersample: int
) -> np.ndarray:
    """Homography from texture pixels to (supersampled) image pixels for a face pose."""
    R, t = model2camera[:3, :3], model2camera[:3, 3]
    c = R @ face.center_mm + t
    U, V = R @ face.u_axis, R @ face.v_axis
    w, h = face.size_mm
    s = 1.0 / TEXTURE_PX_PER_MM
    # texture pixel (i, j) -> face point c + (i*s - w/2 + s/2) U + (j*s - h/2 + s/2) V
    A = np.column_stack([U * s, V * s, c + (-w / 2 + s / 2) * U + (-h / 2 + s / 2) * V])
    return camera.K(supersample) @ A


def render(
    camera: CameraModel,
    face: PlateFace,
    model2camera_at: Callable[[float], np.ndarray],
    t: float,
    rng: np.random.Generator | None = None,
    lighting: Lighting | None = None,
    roi: tuple[int, int, int, int] | None = None,
    supersample: int | None = None,
) -> np.ndarray:
    """An 8-bit image of the plate face taken at time t (the middle of the exposure).

    ``model2camera_at(t)`` gives the part's pose in the camera frame at any
    time; the exposure averages up to ``blur_substeps`` instants over
    ``exposure_s`` (one per tenth of a pixel the mark moves meanwhile).
    ``roi`` = (column, row, width, height) renders that region of the sensor
    only; ``supersample`` overrides the camera's anti-aliasing factor.
    """
    lighting = lighting or Lighting()
    tex = _texture(tuple(face.size_mm), face.mark_radius_mm, TEXTURE_PX_PER_MM)
    s = camera.supersample if supersample is None else supersample
    u0, v0, w, h = roi if roi is not None else (0, 0, camera.width, camera.height)
    shift = np.array([[1.0, 0.0, -u0 * s], [0.0, 1.0, -v0 * s], [0.0, 0.0, 1.0]])
    n_sub = 1
    if camera.exposure_s > 0 and camera.blur_substeps > 1:
        # as many instants as the mark moves in tenths of a pixel during the exposure
        half = camera.exposure_s / 2
        a = project_point(camera, _centre(face, model2camera_at(t - half)))
        b = project_point(camera, _centre(face, model2camera_at(t + half)))
        n_sub = int(np.clip(np.ceil(np.linalg.norm(b - a) / 0.1), 1, camera.blur_substeps))
    offsets = (np.arange(n_sub) + 0.5) / n_sub - 0.5 if n_sub > 1 else np.zeros(1)
    acc = np.zeros((h, w), np.float32)
    on_face = np.zeros((h, w), np.float32)
    ones = _ones(tex.shape)
    for dt in offsets * camera.exposure_s:
        H = shift @ face_homography(camera, face, model2camera_at(t + dt), s)
        big = cv2.warpPerspective(
            tex,
            H,
            (w * s, h * s),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=lighting.belt_gray,
        )
        acc += cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
        if lighting.seam or lighting.stain or lighting.highlight:
            mask = cv2.warpPerspective(ones, H, (w * s, h * s), flags=cv2.INTER_LINEAR)
            on_face += cv2.resize(mask, (w, h), interpolation=cv2.INTER_AREA)
    img = acc / len(offsets)
    on_face /= len(offsets)
    img = _lit(img, on_face, lighting, camera, u0, v0, rng)
    if camera.psf_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), camera.psf_sigma_px)
    if camera.distortion_k1 or camera.distortion_k2:
        img = _distort(img, camera, lighting.belt_gray, roi)
    if camera.noise_gray > 0:
        rng = rng or np.random.default_rng(0)
        img = img + rng.normal(0.0, camera.noise_gray, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _lit(img, on_face, lighting: Lighting, camera: CameraModel, u0, v0, rng) -> np.ndarray:
    """The scene's radiance under the lighting: belt features where the belt shows, the
    highlight on the plate, then the illumination field and the image's gain."""
    h, w = img.shape
    if not (
        lighting.seam
        or lighting.stain
        or lighting.highlight
        or lighting.gradient
        or lighting.vignetting
        or lighting.gain_drift
    ):
        return img
    vv, uu = np.mgrid[v0 : v0 + h, u0 : u0 + w].astype(np.float32)
    belt = 1.0 - np.clip(on_face, 0.0, 1.0)
    if lighting.seam:
        c, width, gray = lighting.seam
        img = img + gray * belt * np.clip(width / 2 + 0.5 - np.abs(uu - c), 0.0, 1.0)
    if lighting.stain:
        cu, cv, r, gray = lighting.stain
        inside = np.clip(r + 0.5 - np.hypot(uu - cu, vv - cv), 0.0, 1.0)
        img = img + gray * belt * inside
    if lighting.highlight:
        cu, cv, sd, gray = lighting.highlight
        spot = np.exp(-((uu - cu) ** 2 + (vv - cv) ** 2) / (2 * sd**2))
        img = img + gray * (1.0 - belt) * spot
    gain = 1.0
    if lighting.gain_drift:
        rng = rng or np.random.default_rng(0)
        gain = 1.0 + lighting.gain_drift * float(rng.standard_normal())
    light = lighting.illumination(uu, vv, camera.width, camera.height)
    return (img * light * gain).astype(np.float32)


def _centre(face: PlateFace, model2cam: np.ndarray) -> np.ndarray:
    return model2cam[:3, :3] @ face.center_mm + model2cam[:3, 3]


def _distort(
    img: np.ndarray, camera: CameraModel, border: float = BACKGROUND_GRAY, roi=None
) -> np.ndarray:
    """Apply the lens's radial distortion (OpenCV's model) by remapping the undistorted image:
    each sensor pixel shows the point of the ideal image that the lens bends onto it. A
    region of interest's pixels are sensor pixels from its origin on (the distortion centred
    on the principal point, not on the region)."""
    maps = _distortion_maps(camera, roi)
    return cv2.remap(img, *maps, cv2.INTER_LINEAR, borderValue=border)


@functools.lru_cache(maxsize=8)
def _distortion_maps(camera: CameraModel, roi) -> tuple[np.ndarray, np.ndarray]:
    K = camera.K()
    u0, v0, w, h = roi if roi is not None else (0, 0, camera.width, camera.height)
    u, v = np.meshgrid(np.arange(w, dtype=np.float32) + u0, np.arange(h, dtype=np.float32) + v0)
    pts = np.stack([u.ravel(), v.ravel()], axis=1)[:, None, :]
    und = cv2.undistortPoints(pts, K, camera.distortion, P=K)  # the ideal point each shows
    mx = (und[:, 0, 0].reshape(h, w) - u0).astype(np.float32)
    my = (und[:, 0, 1].reshape(h, w) - v0).astype(np.float32)
    return mx, my


def project_point(camera: CameraModel, point_in_camera: np.ndarray) -> np.ndarray:
    """Pixel (u, v) of a point in the camera frame (the real intrinsics, no distortion)."""
    p = camera.K() @ np.asarray(point_in_camera, float)
    return p[:2] / p[2]


def model2camera(camera2robot: np.ndarray, model2robot: np.ndarray) -> np.ndarray:
    """The part's pose in the camera frame."""
    return invert_transform(camera2robot) @ model2robot


def checkerboard_texture(
    columns: int, rows: int, square_mm: float, px_per_mm: float = TEXTURE_PX_PER_MM
) -> tuple[np.ndarray, np.ndarray]:
    """A printed checkerboard of ``columns`` x ``rows`` inner corners, with one square of
    white margin: (the float32 texture, the target frame's point (mm) that the texture's
    pixel (0, 0) shows). The target frame's origin is the first inner corner."""
    sq = int(round(square_mm * px_per_mm))
    nx, ny = columns + 1, rows + 1  # squares
    tex = np.full(((ny + 2) * sq, (nx + 2) * sq), PLATE_GRAY, np.float32)
    for j in range(ny):
        for i in range(nx):
            if (i + j) % 2 == 0:
                tex[(j + 1) * sq : (j + 2) * sq, (i + 1) * sq : (i + 2) * sq] = MARK_GRAY
    s = 1.0 / px_per_mm
    return tex, np.array([-2 * square_mm + s / 2, -2 * square_mm + s / 2, 0.0])


def render_texture(
    camera: CameraModel,
    texture: np.ndarray,
    origin_mm: np.ndarray,
    target2camera: np.ndarray,
    rng: np.random.Generator | None = None,
    px_per_mm: float = TEXTURE_PX_PER_MM,
    background: float = BACKGROUND_GRAY,
) -> np.ndarray:
    """An 8-bit image of a flat printed target (its texture, the target frame's point its
    pixel (0, 0) shows) at a pose in the camera frame, still: supersampled, blurred by the
    lens, distorted, with the sensor's noise."""
    s = camera.supersample
    R, t = target2camera[:3, :3], target2camera[:3, 3]
    step = 1.0 / px_per_mm
    A = np.column_stack([R[:, 0] * step, R[:, 1] * step, R @ origin_mm + t])
    H = camera.K(s) @ A
    big = cv2.warpPerspective(
        texture,
        H,
        (camera.width * s, camera.height * s),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=background,
    )
    img = cv2.resize(big, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    if camera.psf_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), camera.psf_sigma_px)
    if camera.distortion_k1 or camera.distortion_k2:
        img = _distort(img, camera, background)
    if camera.noise_gray > 0:
        rng = rng or np.random.default_rng(0)
        img = img + rng.normal(0.0, camera.noise_gray, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
