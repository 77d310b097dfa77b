"""The 3D scanner twin: a stereo scanner above the conveyor entrance, looking down.

The posed part and the belt are ray cast with Open3D's ``RaycastingScene``
from the scanner's optical centre on a regular grid of viewing directions, so
a scan holds only the surfaces the scanner sees. A point is kept only if both
cameras of the stereo pair see it (no occlusion from either end of the
baseline), and its surface is not too steep to the ray. Each point then gets
the scanner's noise, larger along the viewing axis and growing with depth as
stereo triangulation does (lateral ~ z, depth ~ z^2), equal to the
calibration noise of Table 1 at the reference depth; a few points drop out,
a few become outliers along their ray, and the belt is removed as
background. Every draw is seeded.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d

from iiir.frames import apply_transform, check_transform, invert_transform
from iiir.io import read_json, write_json
from iiir.parts.library import Part, raycasting_scene
from iiir.registration.scan import Scan, read_scan, write_scan
from iiir.twin import scene
from iiir.twin.scene import TABLE1_NOISE_MM


@dataclass(frozen=True)
class ScannerModel:
    """Parameters of the scanner twin (mm, deg); the defaults are the bundled twin's.

    Attributes
    ----------
    resolution_mm : lateral spacing of the ray grid at ``reference_depth_mm``
    reference_depth_mm : depth at which ``noise_mm`` applies (mid calibration range)
    noise_mm : per-point noise std along X_S, Y_S, Z_S at the reference depth
    noise_depth_exponent : noise grows as (depth / reference)^k per axis
    baseline_mm : stereo baseline along X_S; both cameras must see a point
    max_incidence_deg : surfaces steeper than this to the ray return nothing
    dropout : fraction of visible points lost at random
    outlier_fraction : fraction of points displaced along their ray
    outlier_sigma_mm : std of that displacement
    belt_margin_sigma : points measured within this many depth-noise stds of the belt
        surface are background (the belt plane is known to the scanner)
    fov_tan : half field of view as tan(angle) along X_S and Y_S
    """

    scanner2robot: np.ndarray = field(default_factory=lambda: scene.TRUE_SCANNER2ROBOT.copy())
    #: the belt frame at t = 0 in R (its top surface is its z = 0 plane)
    belt2robot: np.ndarray = field(default_factory=lambda: scene.belt2robot(0.0))
    resolution_mm: float = 1.0
    reference_depth_mm: float = 880.0
    noise_mm: np.ndarray = field(default_factory=lambda: TABLE1_NOISE_MM.copy())
    noise_depth_exponent: tuple[float, float, float] = (1.0, 1.0, 2.0)
    baseline_mm: float = 200.0
    max_incidence_deg: float = 80.0
    dropout: float = 0.02
    outlier_fraction: float = 0.005
    outlier_sigma_mm: float = 30.0
    belt_margin_sigma: float = 3.0
    fov_tan: tuple[float, float] = (0.2, 0.16)

    def noiseless(self) -> ScannerModel:
        """The same scanner with no noise, dropout or outliers (for ground-truth tests)."""
        return replace(self, noise_mm=np.zeros(3), dropout=0.0, outlier_fraction=0.0)

    def noise_at(self, depth_mm: np.ndarray) -> np.ndarray:
        """Per-point noise std (N, 3) in S at the given depths."""
        ratio = np.asarray(depth_mm, dtype=float)[:, None] / self.reference_depth_mm
        return self.noise_mm[None, :] * ratio ** np.asarray(self.noise_depth_exponent)[None, :]

    def depth_noise(self, points_in_scanner: np.ndarray) -> float:
        """The per-point depth noise std (mm) at the median depth of these points."""
        depth = float(np.median(np.asarray(points_in_scanner)[:, 2]))
        return float(self.noise_at(np.array([depth]))[0, 2])

    def camera_centres(self) -> np.ndarray:
        """The two cameras' optical centres in S (mm): the baseline along X_S."""
        return np.array([[-self.baseline_mm / 2, 0.0, 0.0], [self.baseline_mm / 2, 0.0, 0.0]])

    def ray_directions(self) -> np.ndarray:
        """Unit viewing directions (M, 3) in S, on a grid of the given resolution."""
        step = self.resolution_mm / self.reference_depth_mm
        tx = np.arange(-self.fov_tan[0], self.fov_tan[0] + 1e-12, step)
        ty = np.arange(-self.fov_tan[1], self.fov_tan[1] + 1e-12, step)
        gx, gy = np.meshgrid(tx, ty, indexing="xy")
        d = np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size)], axis=1)
        return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass(frozen=True)
class TwinScan:
    """A scan the twin made, with the truth it was made from (never a method's input: a
    method gets :meth:`scan`, the points alone)."""

    points_in_scanner: np.ndarray
    #: the scanner's camera centres in S, (K, 3)
    viewpoints_in_scanner: np.ndarray = field(default_factory=lambda: np.zeros((1, 3)))
    part: str | None = None
    model2scanner: np.ndarray | None = None
    model2belt: np.ndarray | None = None
    placement: dict[str, Any] | None = None

    def __len__(self) -> int:
        return len(self.points_in_scanner)

    def scan(self) -> Scan:
        """What a method receives: the points."""
        return Scan(self.points_in_scanner.copy())

    def truth_dict(self) -> dict[str, Any]:
        return {
            "part": self.part,
            "model2scanner": self.model2scanner,
            "model2belt": self.model2belt,
            "placement": self.placement,
            "viewpoints_in_scanner": self.viewpoints_in_scanner,
            "frame": "scanner (S), mm",
        }

    def save(self, path: str | Path) -> tuple[Path, Path | None]:
        """Write the points (PLY/PCD/XYZ by extension) and ``<stem>.truth.json``."""
        path = write_scan(path, self.points_in_scanner)
        truth_path = None
        if self.model2scanner is not None:
            truth_path = write_json(truth_path_for(path), self.truth_dict())
        return path, truth_path

    @classmethod
    def load(cls, path: str | Path) -> TwinScan:
        """Read what :meth:`save` wrote: the points and the truth beside them."""
        truth = truth_path_for(path)
        extra = _read_truth(truth) if truth.is_file() else {}
        return cls(read_scan(path).points_in_scanner, **extra)


def truth_path_for(scan_path: str | Path) -> Path:
    """Where the truth of a twin scan is written: ``scan.ply`` -> ``scan.truth.json``."""
    p = Path(scan_path)
    return p.with_name(p.stem + ".truth.json")


def _read_truth(path: Path) -> dict[str, Any]:
    """The twin's truth beside a scan, validated (a malformed file is bad input)."""
    t = read_json(path, "scan truth file")
    what = f"scan truth file {path}"
    if not isinstance(t, dict):
        raise ValueError(f"{what} must be a JSON object, got {type(t).__name__}")
    out: dict[str, Any] = {"part": t.get("part"), "placement": t.get("placement")}
    if t.get("part") is not None and not isinstance(t["part"], str):
        raise ValueError(f"{what}: 'part' must be a name")
    if t.get("placement") is not None and not isinstance(t["placement"], dict):
        raise ValueError(f"{what}: 'placement' must be an object")
    for key in ("model2scanner", "model2belt"):
        out[key] = check_transform(t[key], f"{what} {key}") if t.get(key) is not None else None
    views = t.get("viewpoints_in_scanner", [[0.0, 0.0, 0.0]])
    try:
        v = np.asarray(views, dtype=float).reshape(-1, 3)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: 'viewpoints_in_scanner' must be a list of [x, y, z]") from None
    if not len(v) or not np.all(np.isfinite(v)):
        raise ValueError(f"{what}: 'viewpoints_in_scanner' must be finite [x, y, z] points")
    out["viewpoints_in_scanner"] = v
    return out


def twin_belt2scanner(scanner: ScannerModel | None = None) -> np.ndarray:
    """The twin's true belt frame B at t = 0 in its scanner's frame S (the twin's truth:
    methods learn the belt from a cell description, :class:`iiir.inspect.cell.Cell`)."""
    scanner = scanner or ScannerModel()
    return invert_transform(scanner.scanner2robot) @ scanner.belt2robot


def _belt_mesh(half_length: float = 1500.0, half_width: float = 400.0):
    """The belt's top surface as two triangles in B (z = 0)."""
    V = np.array(
        [
            [-half_length, -half_width, 0.0],
            [half_length, -half_width, 0.0],
            [half_length, half_width, 0.0],
            [-half_length, half_width, 0.0],
        ]
    )
    return V, np.array([[0, 1, 2], [0, 2, 3]])


def random_placement(part: Part, rng: np.random.Generator) -> dict[str, float]:
    """A random resting placement under the scanner: x, y (mm, belt frame), yaw (deg), face."""
    poses = part.stable_poses()
    area = np.array([p.area_mm2 for p in poses])
    return {
        "x_mm": float(rng.uniform(-60.0, 60.0)),
        "y_mm": float(rng.uniform(-50.0, 50.0)),
        "yaw_deg": float(rng.uniform(*part.yaw_range_deg)),
        "stable_index": int(rng.choice(len(poses), p=area / area.sum())),
    }


def scan_part(
    part: Part,
    seed: int = 0,
    placement: dict[str, float] | None = None,
    scanner: ScannerModel | None = None,
) -> TwinScan:
    """Scan a part resting on the belt under the scanner.

    Parameters
    ----------
    part : the part to scan
    seed : seeds the placement (when not given) and every noise draw
    placement : ``x_mm``, ``y_mm``, ``yaw_deg`` and ``stable_index``; random when None
        (missing keys are drawn at random)
    scanner : the scanner twin's parameters (default: the bundled twin)

    Returns
    -------
    Scan with the measured points in S and the true ``model2scanner``.
    """
    scanner = scanner or ScannerModel()
    rng = np.random.default_rng(seed)
    drawn = random_placement(part, rng)
    placement = {**drawn, **(placement or {})}
    model2belt = part.model2belt(
        placement["x_mm"], placement["y_mm"], placement["yaw_deg"], int(placement["stable_index"])
    )
    b2s = twin_belt2scanner(scanner)
    model2scanner = b2s @ model2belt
    corners = apply_transform(model2scanner, part.vertices)
    z = np.maximum(corners[:, 2], 1e-9)
    seen = (
        (corners[:, 2] > 0)
        & (np.abs(corners[:, 0] / z) <= scanner.fov_tan[0])
        & (np.abs(corners[:, 1] / z) <= scanner.fov_tan[1])
    )
    if not seen.any():
        where = ", ".join(f"{k} = {v:g}" for k, v in placement.items() if k != "stable_index")
        raise ValueError(f"the part ({where}) lies outside the scanner's field of view")
    part_in_s = (apply_transform(model2scanner, part.vertices), part.triangles)
    belt_v, belt_f = _belt_mesh()
    rc = raycasting_scene(part_in_s, (apply_transform(b2s, belt_v), belt_f))

    dirs = scanner.ray_directions()
    rays = np.hstack([np.zeros_like(dirs), dirs]).astype(np.float32)
    hit = rc.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    ok = np.isfinite(t)
    dirs, t = dirs[ok], t[ok].astype(float)
    normals = hit["primitive_normals"].numpy()[ok].astype(float)
    points = dirs * t[:, None]

    # too steep to the ray: a stereo pair finds no texture correspondence there
    cos_inc = np.abs(np.einsum("ij,ij->i", normals, dirs))
    keep = cos_inc >= np.cos(np.radians(scanner.max_incidence_deg))
    # both cameras of the pair must see the point
    for centre in scanner.camera_centres():
        to_point = points - centre
        dist = np.linalg.norm(to_point, axis=1)
        r = np.hstack([np.broadcast_to(centre, points.shape), to_point / dist[:, None]])
        t2 = rc.cast_rays(o3d.core.Tensor(r.astype(np.float32)))["t_hit"].numpy()
        keep &= t2 >= dist - 0.05 * np.maximum(1.0, dist / 1000.0)
    keep &= rng.random(len(points)) >= scanner.dropout
    points, dirs = points[keep], dirs[keep]

    points = points + rng.normal(size=points.shape) * scanner.noise_at(points[:, 2])
    outliers = rng.random(len(points)) < scanner.outlier_fraction
    points[outliers] += dirs[outliers] * rng.normal(
        0.0, scanner.outlier_sigma_mm, (outliers.sum(), 1)
    )

    # background subtraction: the belt plane is known to the scanner
    height = apply_transform(invert_transform(b2s), points)[:, 2]
    sigma_belt = scanner.noise_at(np.array([b2s[2, 3]]))[0, 2]
    points = points[height > scanner.belt_margin_sigma * sigma_belt]
    if len(points) < 10:
        where = ", ".join(f"{k} = {v:g}" for k, v in placement.items() if k != "stable_index")
        raise ValueError(
            f"the part ({where}) lies outside the scanner's field of view: "
            f"{len(points)} points of it are seen"
        )
    return TwinScan(
        points,
        scanner.camera_centres(),
        part.name,
        model2scanner,
        model2belt,
        placement,
    )
