"""A second scanner model: a depth camera of the RealSense class, looking at a part on a table.

The registration must work on scans that the stereo twin of ``iiir.twin.scanner``
did not make, so this twin differs from it in every way that matters:

- a pinhole depth camera (640 x 480, f = 615 px), not a stereo line scanner,
  placed at a random viewpoint above the part (any elevation from 35 to 85
  deg, any azimuth, 350 to 650 mm away, rolled at random);
- the scan is in the camera's own frame, OpenCV's convention (X right, Y
  down, Z the optical axis), not the stereo scanner's S;
- depth noise of about 1 mm at 500 mm growing with the square of the depth
  (active stereo: the disparity is quantised to 1/32 pixel over a 50 mm baseline);
- flying pixels at depth edges, a mix of the foreground and background depths;
- no return from steep surfaces (more likely the steeper), from dark patches
  on the part (a smooth random texture fixed to the part), and at random;
- the table removed as a user would: every point within 5 mm of its plane.

Every draw is seeded. The truth (``model2scanner``, the part's pose in the
camera frame) is saved beside the scan, as for the stereo twin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from iiir.frames import apply_transform, invert_transform, make_transform
from iiir.parts.library import Part, raycasting_scene
from iiir.twin.scanner import TwinScan


@dataclass(frozen=True)
class DepthCameraModel:
    """Parameters of the depth camera twin (mm, px, deg)."""

    width: int = 640
    height: int = 480
    focal_px: float = 615.0
    baseline_mm: float = 50.0
    #: depth noise std at ``reference_depth_mm``; it grows as depth^2 (disparity noise)
    noise_mm: float = 1.0
    reference_depth_mm: float = 500.0
    #: lateral noise (px)
    lateral_noise_px: float = 0.15
    disparity_step_px: float = 1.0 / 32.0
    #: depth edges (mm between neighbouring pixels) and the share of their pixels that fly
    edge_jump_mm: float = 8.0
    flying_fraction: float = 0.5
    #: incidence beyond which returns start to drop, and beyond which none come back (deg)
    incidence_soft_deg: float = 60.0
    incidence_hard_deg: float = 78.0
    #: share of the part's surface that is too dark to return depth
    dark_fraction: float = 0.08
    dropout: float = 0.01
    #: points within this height of the table plane are background (mm)
    table_margin_mm: float = 5.0
    distance_mm: tuple[float, float] = (400.0, 750.0)
    elevation_deg: tuple[float, float] = (35.0, 85.0)

    def K(self) -> np.ndarray:
        return np.array(
            [
                [self.focal_px, 0.0, (self.width - 1) / 2],
                [0.0, self.focal_px, (self.height - 1) / 2],
                [0.0, 0.0, 1.0],
            ]
        )

    def depth_noise(self, depth_mm: np.ndarray) -> np.ndarray:
        """Depth noise std (mm) at the given depths."""
        return self.noise_mm * (np.asarray(depth_mm, float) / self.reference_depth_mm) ** 2


def look_at(eye: np.ndarray, target: np.ndarray, roll_deg: float) -> np.ndarray:
    """``camera2world`` of a camera at ``eye`` looking at ``target`` (OpenCV axes), rolled."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1) @ Rotation.from_euler("z", roll_deg, degrees=True).as_matrix()
    return make_transform(R, eye)


def _dark(points_in_model: np.ndarray, rng_state: np.ndarray, fraction: float) -> np.ndarray:
    """A smooth random texture fixed to the part: True where it is too dark to return depth."""
    w, phase, level = rng_state[:, :3], rng_state[:, 3], rng_state[0, 4]
    field = np.sin(points_in_model @ w.T + phase).sum(axis=1) / np.sqrt(len(w) / 2)
    return field > level if fraction > 0 else np.zeros(len(points_in_model), bool)


def depth_scan_part(
    part: Part,
    seed: int = 0,
    camera: DepthCameraModel | None = None,
    yaw_deg: float | None = None,
    stable_index: int | None = None,
) -> TwinScan:
    """Scan a part resting on a table with the depth camera twin, from a random viewpoint.

    Returns a :class:`iiir.twin.scanner.TwinScan` in the camera frame (OpenCV axes, mm)
    whose ``model2scanner`` is the truth and whose viewpoint is the camera's
    origin.
    """
    camera = camera or DepthCameraModel()
    rng = np.random.default_rng(seed)
    poses = part.stable_poses()
    k = int(rng.integers(len(poses))) if stable_index is None else int(stable_index)
    yaw = float(rng.uniform(-180, 180)) if yaw_deg is None else float(yaw_deg)
    model2world = make_transform(Rotation.from_euler("z", yaw, degrees=True), [0, 0, 0])
    model2world = model2world @ poses[k].model2rest
    V = apply_transform(model2world, part.vertices)
    centre = (V.min(axis=0) + V.max(axis=0)) / 2
    elev = np.radians(rng.uniform(*camera.elevation_deg))
    azim = rng.uniform(0, 2 * np.pi)
    dist = rng.uniform(*camera.distance_mm)
    eye = centre + dist * np.array(
        [np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)]
    )
    aim = centre + rng.normal(0, 10.0, 3)
    camera2world = look_at(eye, aim, rng.uniform(-180, 180))
    world2camera = invert_transform(camera2world)
    model2camera = world2camera @ model2world
    table = 2000.0
    table_v = np.array(
        [[-table, -table, 0], [table, -table, 0], [table, table, 0], [-table, table, 0]]
    )
    rc = raycasting_scene(
        (apply_transform(model2camera, part.vertices), part.triangles),
        (apply_transform(world2camera, table_v), np.array([[0, 1, 2], [0, 2, 3]])),
    )
    # the pixels around the part's projection (the rest is table and is removed anyway)
    Vc = apply_transform(model2camera, part.vertices)
    uv = Vc[:, :2] / Vc[:, 2:3] * camera.focal_px + camera.K()[:2, 2]
    u0, v0 = np.maximum(np.floor(uv.min(axis=0)) - 6, 0).astype(int)
    u1 = int(min(np.ceil(uv[:, 0].max()) + 6, camera.width - 1))
    v1 = int(min(np.ceil(uv[:, 1].max()) + 6, camera.height - 1))
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
    dirs = np.stack(
        [
            (uu - camera.K()[0, 2]) / camera.focal_px,
            (vv - camera.K()[1, 2]) / camera.focal_px,
            np.ones_like(uu, dtype=float),
        ],
        axis=-1,
    ).reshape(-1, 3)
    hit = rc.cast_rays(o3d.core.Tensor(np.hstack([np.zeros_like(dirs), dirs]).astype(np.float32)))
    t = hit["t_hit"].numpy().astype(float)
    geom = hit["geometry_ids"].numpy()
    normals = hit["primitive_normals"].numpy().astype(float)
    z = t * dirs[:, 2]  # depth along the optical axis (dirs have z = 1)
    valid = np.isfinite(z)
    on_part = valid & (geom == 0)
    # steep surfaces: returns drop from the soft to the hard incidence
    unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    inc = np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", normals, unit)), 0, 1)))
    p_keep = np.clip(
        (camera.incidence_hard_deg - inc) / (camera.incidence_hard_deg - camera.incidence_soft_deg),
        0,
        1,
    )
    valid &= rng.random(len(z)) < p_keep
    # dark patches fixed to the part
    hits_in_model = apply_transform(invert_transform(model2camera), dirs * z[:, None])
    waves = np.column_stack(
        [rng.normal(0, 1 / 12.0, (8, 3)), rng.uniform(0, 2 * np.pi, 8), np.zeros(8)]
    )
    waves[0, 4] = _gauss_quantile(1 - camera.dark_fraction)
    valid &= ~(on_part & _dark(hits_in_model, waves, camera.dark_fraction))
    valid &= rng.random(len(z)) >= camera.dropout
    # flying pixels: at a depth edge, a pixel may return a mix of the two depths
    h, w = vv.shape
    Z = np.where(np.isfinite(z), z, np.inf).reshape(h, w)
    pad = np.pad(Z, 1, mode="edge")
    neigh = np.stack(
        [pad[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    )
    far = np.where(np.isfinite(neigh), neigh, -np.inf).max(axis=0).ravel()
    near = neigh.min(axis=0).ravel()
    edge = np.isfinite(z) & np.isfinite(far) & (far - near > camera.edge_jump_mm)
    fly = edge & (rng.random(len(z)) < camera.flying_fraction)
    mix = rng.random(len(z))
    z = np.where(fly, near + mix * (far - near), z)
    valid &= np.isfinite(z)
    # noise through the disparity: d = f b / z, noise and quantisation in d
    sigma_d = camera.focal_px * camera.baseline_mm / camera.reference_depth_mm**2 * camera.noise_mm
    disp = camera.focal_px * camera.baseline_mm / np.where(valid, z, 1.0)
    disp = disp + rng.normal(0, sigma_d, len(z))
    disp = np.round(disp / camera.disparity_step_px) * camera.disparity_step_px
    z = camera.focal_px * camera.baseline_mm / disp
    px = np.stack([uu.ravel(), vv.ravel()], axis=1) + rng.normal(
        0, camera.lateral_noise_px, (len(z), 2)
    )
    xy = (px - camera.K()[:2, 2]) / camera.focal_px * z[:, None]
    pts = np.column_stack([xy, z])[valid]
    # the table removed as a user would: every point within the margin of its plane (or below)
    height = apply_transform(camera2world, pts)[:, 2]
    pts = pts[height > camera.table_margin_mm]
    return TwinScan(
        pts,
        np.zeros((1, 3)),
        part.name,
        model2camera,
        None,
        {
            "yaw_deg": yaw,
            "stable_index": k,
            "distance_mm": dist,
            "elevation_deg": np.degrees(elev),
            "scanner": "depth camera twin (iiir.twin.depthcam)",
        },
    )


def _gauss_quantile(p: float) -> float:
    from scipy.stats import norm

    return float(norm.ppf(p))
