"""CAD-to-scan registration (Section 3, Eq. 7): the part's pose in the scan, honestly graded.

Three ways to find ``model2scanner`` (the paper's T_ICP), sharing one
verification stage:

``paper``
    the paper's pipeline, as Open3D's tutorial runs it: voxel down-sampling,
    normals, FPFH features, RANSAC on feature matches (100000 iterations,
    0.999 confidence), then point-to-plane ICP.
``fast``
    FPFH with Fast Global Registration instead of RANSAC, then a multi-scale,
    robust (Tukey) point-to-plane ICP of the scan onto the model's exact
    surface normals.
``prior``
    the belt prior: a part resting on the belt has only x, y and yaw per
    stable face, so candidate poses are enumerated over yaw for each stable
    face (x, y from the scan's centroid) and refined by the same multi-scale ICP.

Verification: every candidate pose (plus, for the best one, its turns by 90
and 180 degrees about the model's principal axes, for ``prior`` those that
rest on the belt) is aligned coarsely and screened on a sparse scan; those
the screen cannot tell from the best are refined and scored on the whole
scan. The score is a truncated two-way residual: scan points to the model
surface, and the model surface the scanner should see at that pose to the
scan. The status is
``failed`` when the best pose leaves too much of either unexplained,
``ambiguous`` when a clearly different pose explains the scan as well (within
a likelihood-ratio margin) or the scan does not pin the pose down, and ``ok``
otherwise. Open3D types stay inside this module; results are numpy.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from .frames import (
    apply_transform,
    check_points,
    check_transform,
    invert_transform,
    make_transform,
)
from .parts import MESH_EXTENSIONS, Part, load_part, raycasting_scene, stable_poses

reg = o3d.pipelines.registration

#: Default voxel size (mm) of the coarse stages; radii are named multiples of it.
VOXEL_MM = 4.0
NORMAL_RADIUS_FACTOR = 2.0
FEATURE_RADIUS_FACTOR = 5.0
RANSAC_DISTANCE_FACTOR = 1.5
ICP_DISTANCE_FACTOR = 0.4  # Open3D tutorial's refinement distance
RANSAC_ITERATIONS, RANSAC_CONFIDENCE = 100_000, 0.999
#: Status thresholds: share of scan points within 3 noise stds of the model (fitness), share
#: of the model surface the scanner should see that the scan covers (coverage).
MIN_FITNESS, MIN_COVERAGE = 0.8, 0.9
#: The fitness threshold when the scanner's noise is known: its residuals must then follow
#: it, and a right pose leaves out only 0.3 % (Gaussian) plus the outliers that survive
#: cleaning, while a wrong pose that mostly fits leaves out its misfit (4 % for a turned
#: bracket). With the noise estimated from the scan, the heavier tails of a real scanner
#: against a reconstructed mesh (3-5 % on the bunny) leave only ``MIN_FITNESS``.
MIN_FITNESS_KNOWN_NOISE = 0.98
#: The belt prior's tolerances: a pose rests on the belt when its lowest point is within
#: this height of the belt (mm) and its resting face within this tilt of level (deg).
BELT_HEIGHT_TOL_MM, BELT_TILT_TOL_DEG = 5.0, 3.0
#: With the scanner's noise known, residuals above this multiple of it fail the fit.
MAX_NOISE_RATIO = 1.5
#: A second pose is as good as the best when its likelihood ratio is below this.
AMBIGUITY_LR = 200.0
#: Poses whose model points differ by less than this RMS (mm) are the same pose.
DISTINCT_POSE_MM = 3.0
#: A method's own pose counts as its refinement's only within this (mm); farther, a
#: clearly better refinement grades it ``failed`` (right basin, too imprecise).
SAME_POSE_MM = 1.0
#: The scan pins the pose down when the predicted std stays below these.
MAX_POSE_STD_MM, MAX_POSE_STD_DEG = 1.0, 1.0
MAX_INCIDENCE_DEG = 80.0
#: A pose direction is left to the outline when the surfaces' information along it is
#: below this share of the best-determined direction's.
WEAK_EIGEN = 0.02
#: Yaw step of the belt-prior sweep (deg).
YAW_STEP_DEG = 7.5
METHODS = ("paper", "fast", "prior")


# --------------------------------------------------------------------------- the model


@dataclass(frozen=True, eq=False)
class Model:
    """A registration model: surface samples with normals, and the mesh when there is one.

    Samples given without normals get them estimated (PCA, turned outward).
    """

    name: str
    points: np.ndarray  # (N, 3) mm, model frame
    normals: np.ndarray | None = None  # (N, 3) unit; estimated when not given
    mesh: tuple[np.ndarray, np.ndarray] | None = None
    part: Part | None = None

    def __post_init__(self):
        if self.normals is None:
            object.__setattr__(self, "normals", outward_normals(self.points))

    @classmethod
    def from_part(cls, part: Part, spacing_mm: float = 1.0) -> Model:
        pts, nrm = part.surface_samples(spacing_mm)
        return cls(part.name, pts, nrm, (part.vertices, part.triangles), part)

    @classmethod
    def from_mesh(cls, name: str, V: np.ndarray, F: np.ndarray, spacing_mm: float = 1.0) -> Model:
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F)
        )
        mesh.compute_triangle_normals()
        n = max(int(mesh.get_surface_area() / spacing_mm**2), 500)
        o3d.utility.random.seed(0)
        pcd = mesh.sample_points_uniformly(number_of_points=n, use_triangle_normal=True)
        return cls(name, np.asarray(pcd.points).copy(), np.asarray(pcd.normals).copy(), (V, F))

    @functools.cached_property
    def scale_mm(self) -> float:
        """Diagonal of the model's bounding box."""
        return float(np.linalg.norm(self.points.max(axis=0) - self.points.min(axis=0)))

    @functools.cached_property
    def centroid(self) -> np.ndarray:
        """Mean of the surface samples (the centre used for pose perturbations and errors)."""
        return self.points.mean(axis=0)

    def _cache(self) -> dict[str, Any]:
        if "_c" not in self.__dict__:
            object.__setattr__(self, "_c", {})
        return self.__dict__["_c"]

    def scene(self) -> o3d.t.geometry.RaycastingScene | None:
        c = self._cache()
        if "scene" not in c:
            c["scene"] = raycasting_scene(self.mesh) if self.mesh is not None else None
        return c["scene"]

    def tree(self) -> cKDTree:
        c = self._cache()
        if "tree" not in c:
            c["tree"] = cKDTree(self.points)
        return c["tree"]

    def coverage_samples(self, spacing_mm: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """A sparser subset of the samples, about one per spacing^2, for coverage."""
        c = self._cache()
        key = f"cov{spacing_mm}"
        if key not in c:
            idx = _voxel_indices(self.points, spacing_mm)
            c[key] = (self.points[idx], self.normals[idx])
        return c[key]

    def distance(self, points_in_model: np.ndarray) -> np.ndarray:
        """Unsigned distance (mm) of points to the model surface (exact for a mesh)."""
        sc = self.scene()
        if sc is not None:
            q = o3d.core.Tensor(points_in_model.astype(np.float32))
            return sc.compute_distance(q).numpy().astype(float)
        return self.tree().query(points_in_model)[0]

    def stable_poses(self):
        if self.part is not None:
            return self.part.stable_poses()
        return stable_poses(self.points, self.centroid)

    def o3d_cloud(self) -> o3d.geometry.PointCloud:
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        if self.normals is not None:
            pcd.normals = o3d.utility.Vector3dVector(self.normals)
        return pcd


def _voxel_indices(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices of one point per occupied voxel (the first in each)."""
    keys = np.floor(points / voxel).astype(np.int64)
    _, idx = np.unique(keys, axis=0, return_index=True)
    return np.sort(idx)


def load_model(path_or_name: str | Path, spacing_mm: float = 1.0) -> Model:
    """A model from a library part name, a mesh file, or a point cloud file (mm).

    Raises ``ValueError`` for an unknown name or extension, an unreadable or
    empty file, or NaN coordinates.
    """
    p = Path(path_or_name)
    if not p.exists() and p.suffix == "":
        return Model.from_part(load_part(str(path_or_name)), spacing_mm)
    if p.is_dir() or p.suffix == ".json":
        return Model.from_part(load_part(p), spacing_mm)
    ext = p.suffix.lower()
    if ext not in MESH_EXTENSIONS + (".pcd", ".xyz", ".xyzn", ".pts"):
        raise ValueError(f"model {p}: unknown extension {p.suffix!r}")
    if not p.is_file():
        raise ValueError(f"model not found: {p}")
    if ext in MESH_EXTENSIONS:
        mesh = o3d.io.read_triangle_mesh(str(p))
        if len(mesh.triangles) > 0:
            mesh.remove_duplicated_vertices()
            V, F = np.asarray(mesh.vertices).copy(), np.asarray(mesh.triangles).copy()
            check_points(V, f"model {p} vertices")
            return Model.from_mesh(p.stem, V, F, spacing_mm)
    pcd = o3d.io.read_point_cloud(str(p), remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pcd.points)
    if len(pts) == 0:
        raise ValueError(f"model {p} is unreadable or empty")
    check_points(pts, f"model {p}")
    if len(pts) < 3:
        raise ValueError(f"model {p} has {len(pts)} points; a model needs a surface")
    normals = np.asarray(pcd.normals).copy() if pcd.has_normals() else None
    return Model(p.stem, pts.copy(), normals)


def outward_normals(points: np.ndarray) -> np.ndarray:
    """Normals of model samples that came without: PCA over ~4 point spacings (Open3D), turned
    away from the centroid (a part seen from outside). A consistent-tangent-plane pass is more
    exact on deep concavities but minutes slower on a 40k-point model."""
    pts = np.asarray(points, dtype=float)
    spacing = float(np.median(cKDTree(pts).query(pts, k=2)[0][:, 1]))
    pcd = to_cloud(pts)
    radius = 4.0 * max(spacing, 1e-6)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=30))
    pcd.orient_normals_towards_camera_location(pts.mean(axis=0))
    return -np.asarray(pcd.normals)


# --------------------------------------------------------------------------- Eq. (7)


def carry_target(model2scanner: np.ndarray, target_in_model: np.ndarray) -> np.ndarray:
    """The target carried into the scan: P'_t = T_ICP P_t (Eq. 7), in S (mm)."""
    return apply_transform(model2scanner, np.asarray(target_in_model, dtype=float)[None])[0]


def carry_normal(model2scanner: np.ndarray, normal_in_model: np.ndarray) -> np.ndarray:
    """The model normal n_t rotated by T_ICP into S (unit vector)."""
    n = model2scanner[:3, :3] @ np.asarray(normal_in_model, dtype=float)
    return n / np.linalg.norm(n)


# --------------------------------------------------------------------------- building blocks


def to_cloud(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=float)))
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=float))
    return pcd


def preprocess(
    cloud: o3d.geometry.PointCloud, voxel_size: float, viewpoint: np.ndarray | None = None
) -> tuple[o3d.geometry.PointCloud, o3d.pipelines.registration.Feature]:
    """Down-sample, estimate normals and compute FPFH features (Open3D's tutorial recipe).

    Normal radius = ``NORMAL_RADIUS_FACTOR`` x voxel, feature radius =
    ``FEATURE_RADIUS_FACTOR`` x voxel. Normals are turned toward ``viewpoint``
    when one is given (a scan), so features see a consistent orientation.
    """
    down = cloud.voxel_down_sample(voxel_size)
    down.estimate_normals(
        o3d.geometry.KDTreeSearchParamHybrid(radius=NORMAL_RADIUS_FACTOR * voxel_size, max_nn=30)
    )
    if viewpoint is not None:
        down.orient_normals_towards_camera_location(np.asarray(viewpoint, dtype=float))
    fpfh = reg.compute_fpfh_feature(
        down,
        o3d.geometry.KDTreeSearchParamHybrid(radius=FEATURE_RADIUS_FACTOR * voxel_size, max_nn=100),
    )
    return down, fpfh


def clean_scan(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Drop isolated points (outliers, belt clutter): fewer than 6 neighbours within 2 voxels."""
    dist, _ = cKDTree(points).query(points, k=7)  # the point itself and six neighbours
    return points[dist[:, -1] <= 2.0 * voxel_size]


def paper_pipeline(
    model: Model, scan_points: np.ndarray, voxel_size: float = VOXEL_MM, seed: int = 0
) -> np.ndarray:
    """The paper's pose estimate with Open3D's tutorial settings: FPFH, RANSAC, point-to-plane ICP.

    RANSAC on FPFH matches (distance 1.5 voxel, 100000 iterations, 0.999
    confidence, edge-length and distance checkers), then point-to-plane ICP on
    the down-sampled clouds (distance 0.4 voxel). Returns ``model2scanner``.
    """
    o3d.utility.random.seed(seed)
    source, source_fpfh = preprocess(model.o3d_cloud(), voxel_size)
    target, target_fpfh = preprocess(to_cloud(scan_points), voxel_size, np.zeros(3))
    distance = RANSAC_DISTANCE_FACTOR * voxel_size
    coarse = reg.registration_ransac_based_on_feature_matching(
        source,
        target,
        source_fpfh,
        target_fpfh,
        True,
        distance,
        reg.TransformationEstimationPointToPoint(False),
        3,
        [
            reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
            reg.CorrespondenceCheckerBasedOnDistance(distance),
        ],
        reg.RANSACConvergenceCriteria(RANSAC_ITERATIONS, RANSAC_CONFIDENCE),
    )
    fine = reg.registration_icp(
        source,
        target,
        ICP_DISTANCE_FACTOR * voxel_size,
        coarse.transformation,
        reg.TransformationEstimationPointToPlane(),
    )
    return np.asarray(fine.transformation).copy()


def refine_icp(
    model: Model,
    scan_points: np.ndarray,
    model2scanner: np.ndarray,
    voxel_size: float = VOXEL_MM,
    scales: tuple[float, ...] = (2.0, 1.0),
    iterations: int = 20,
) -> np.ndarray:
    """Multi-scale robust point-to-plane ICP (Open3D) of the scan onto the model's samples.

    The scan is the source and the model, with its surface normals, the
    target; each scale down-samples the scan to ``s x voxel_size`` and gates
    correspondences at 3 voxels, with a Tukey loss. Used for the coarse stages
    and for models that have no mesh.
    """
    target = _model_cloud(model, voxel_size * min(scales) / 1.5)
    scan2model = invert_transform(model2scanner)
    source_full = to_cloud(scan_points)
    for s in scales:
        v = s * voxel_size
        result = reg.registration_icp(
            source_full.voxel_down_sample(v),
            target,
            3.0 * v,
            scan2model,
            reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=1.5 * v)),
            reg.ICPConvergenceCriteria(
                relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=iterations
            ),
        )
        scan2model = np.asarray(result.transformation)
    return invert_transform(scan2model)


def _model_cloud(model: Model, spacing_mm: float) -> o3d.geometry.PointCloud:
    c = model._cache()
    key = f"cloud{spacing_mm}"
    if key not in c:
        pts, nrm = model.coverage_samples(spacing_mm)
        c[key] = to_cloud(pts, nrm)
    return c[key]


class _SurfaceObjective:
    """The exact-surface objective of :func:`refine_surface` for one scan and model.

    The perturbation is a rotation vector w about the model's centroid c (in
    S) and a translation v: x -> c + exp([w]_x)(x - c) + v.
    """

    def __init__(self, model, scan_points, viewpoint):
        viewpoint = _views(viewpoint).mean(axis=0)  # rays from the scanner's centre
        self.model, self.points, self.viewpoint = model, scan_points, viewpoint
        ray = scan_points - viewpoint
        self.t_obs = np.linalg.norm(ray, axis=1)
        self.dirs = ray / self.t_obs[:, None]

    def linearise(self, T: np.ndarray):
        """(H, g, sigma) at pose T: the normal matrix and gradient over (w [rad], v [mm]),
        and the noise std estimated robustly from the ray residuals."""
        model, R = self.model, T[:3, :3]
        centre = apply_transform(T, model.centroid[None])[0]
        view_in_model = apply_transform(invert_transform(T), self.viewpoint[None])[0]
        rays = np.hstack([np.broadcast_to(view_in_model, self.dirs.shape), self.dirs @ R])
        hit = model.scene().cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
        t_mod = hit["t_hit"].numpy().astype(float)
        n = hit["primitive_normals"].numpy().astype(float) @ R.T
        cos_in = np.einsum("ij,ij->i", n, self.dirs)
        ok = np.isfinite(t_mod) & (cos_in < -np.cos(np.radians(MAX_INCIDENCE_DEG)))
        t_hit = np.where(ok, t_mod, 0.0)
        r = np.where(ok, self.t_obs - t_hit, 0.0)
        sigma = max(1.4826 * float(np.median(np.abs(r[ok]))), 0.02) if ok.any() else 1.0
        w = np.where(ok & (np.abs(r) < 3 * sigma), (1 - (r / (3 * sigma)) ** 2) ** 2, 0.0)
        w /= sigma**2
        x = self.viewpoint + self.dirs * t_hit[:, None]
        J = np.hstack([-np.cross(x - centre, n), -n]) / np.where(ok, cos_in, -1.0)[:, None]
        H = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ r
        return H, g, sigma

    def weak_directions(self, H: np.ndarray) -> int:
        """How many pose directions the visible surfaces leave (nearly) free: eigenvalues of
        the normal matrix below 1 % of the largest, rotations scaled by the model's size."""
        D = np.diag([self.model.scale_mm / 2] * 3 + [1.0] * 3)
        Di = np.linalg.inv(D)
        vals = np.linalg.eigvalsh(Di @ H @ Di)
        return int(np.sum(vals < WEAK_EIGEN * max(vals.max(), 1e-300)))


def _subsample(points: np.ndarray, max_points: int, seed: int = 0) -> np.ndarray:
    """A random subset (no averaging across edges, unlike voxel down-sampling)."""
    if len(points) <= max_points:
        return points
    return points[np.random.default_rng(seed).choice(len(points), max_points, replace=False)]


def _apply(xi: np.ndarray, T: np.ndarray, centre_in_model: np.ndarray) -> np.ndarray:
    """The pose after the perturbation (w, v) about the model centroid (see _SurfaceObjective)."""
    c = apply_transform(T, centre_in_model[None])[0]
    R = Rotation.from_rotvec(xi[:3]).as_matrix()
    return make_transform(R, c + xi[3:] - R @ c) @ T


def _solve(H: np.ndarray, g: np.ndarray, scale: float) -> np.ndarray:
    """Gauss-Newton step in the directions the data determine; the (nearly) free ones,
    eigenvalues below ``WEAK_EIGEN`` of the largest (rotations scaled to displacements
    at the model's size), stay put: noise would only push the pose along them."""
    Di = np.diag([2.0 / scale] * 3 + [1.0] * 3)
    vals, vecs = np.linalg.eigh(Di @ H @ Di)
    strong = vals >= WEAK_EIGEN * max(vals.max(), 1e-300)
    V = vecs[:, strong]
    return -Di @ V @ ((V.T @ (Di @ g)) / vals[strong])


def _outline_icp(model, scan_points, T, viewpoint, gate_mm, iterations=50):
    """Align the scan to the model surface the scanner should see, point to point (Open3D).

    Where a part's visible faces are all flat and parallel (a top seen from
    above), only their outline fixes the pose in their plane; point-to-point
    ICP between the scan and the visible model samples matches outline to
    outline. Two rounds, recomputing what is visible.
    """
    for _ in range(2):
        visible, _ = _visible_samples(model, T, viewpoint, 1.0)
        if len(visible) < 10:
            break
        result = reg.registration_icp(
            to_cloud(_subsample(scan_points, 700)),
            to_cloud(visible),
            gate_mm,
            np.eye(4),
            reg.TransformationEstimationPointToPoint(),
            reg.ICPConvergenceCriteria(1e-8, 1e-8, iterations),
        )
        T = invert_transform(np.asarray(result.transformation)) @ T
    return T


def refine_surface(
    model: Model,
    scan_points: np.ndarray,
    model2scanner: np.ndarray,
    viewpoint: np.ndarray | None = None,
    iterations: int = 15,
    outline: bool = True,
    max_points: int = 4000,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Refine a pose against the model's exact surface (ray residuals) and, where that leaves
    the pose free, its outline.

    An improvement on sample-based ICP for CAD models seen by a range
    scanner. Each scan point's residual is its depth along its own viewing
    ray minus the depth at which that ray meets the posed mesh (Open3D's
    ``RaycastingScene``): the scanner's noise lies mostly along the ray, and a
    ray meets the face it really saw, so noisy points near an edge are not
    pulled onto faces the scanner cannot see. Residuals are weighted by a
    Tukey loss at 3 noise stds (noise re-estimated robustly each iteration);
    Gauss-Newton on a perturbation about the model's centroid, damped so that
    directions the surfaces leave free do not drift. When such directions
    exist (``outline``), a point-to-point ICP of the scan onto the visible
    model surface fixes them from the outline, and the surface fit is
    repeated. The scan is a random subset of ``max_points`` (no averaging
    across edges).

    Returns (model2scanner, H): the refined pose and the 6x6 information
    matrix of the surface fit there (inverse covariance of the rotation
    vector [rad] about the model's centroid and the centroid's translation
    [mm], in S).
    """
    scan_points = _subsample(scan_points, max_points, seed)
    objective = _SurfaceObjective(model, scan_points, viewpoint)

    def surface_fit(T):
        for _ in range(iterations):
            H, g, sigma = objective.linearise(T)
            xi = _solve(H, g, model.scale_mm)
            T = _apply(xi, T, model.centroid)
            if np.linalg.norm(xi[:3]) * model.scale_mm < 1e-3 and np.linalg.norm(xi[3:]) < 1e-3:
                break  # the model moved by less than a micrometre
        return T

    T = surface_fit(np.array(model2scanner, dtype=float))
    H, _, sigma = objective.linearise(T)
    if outline and objective.weak_directions(H):
        T = _outline_icp(model, scan_points, T, viewpoint, 3.0 * sigma + 2.0)
        T = surface_fit(T)
        H, _, _ = objective.linearise(T)
    return T, H


def refine(
    model: Model,
    scan_points: np.ndarray,
    model2scanner: np.ndarray,
    voxel_size: float = VOXEL_MM,
    viewpoint: np.ndarray | None = None,
) -> np.ndarray:
    """The fine stage: the exact-surface refinement for mesh models, fine ICP otherwise."""
    if model.mesh is None:
        return refine_icp(model, scan_points, model2scanner, voxel_size, (0.5, 0.25), 30)
    return refine_surface(model, scan_points, model2scanner, viewpoint)[0]


# --------------------------------------------------------------------------- verification


def _views(viewpoint) -> np.ndarray:
    """Viewpoints as a (K, 3) array: one optical centre, or the cameras of a stereo pair."""
    v = np.zeros((1, 3)) if viewpoint is None else np.asarray(viewpoint, dtype=float)
    return v.reshape(-1, 3)


def _visible_samples(
    model: Model, model2scanner: np.ndarray, viewpoint, spacing_mm: float = 2.0
) -> tuple[np.ndarray, np.ndarray | None]:
    """Model surface samples (in S) that the scanner should see at this pose, with their
    normals (in S; None for a cloud model without normals).

    A sample is visible when, from every viewpoint (both cameras of a stereo
    scanner), its surface faces the camera (incidence below
    ``MAX_INCIDENCE_DEG``) and nothing of the model lies in front of it (ray
    cast on the mesh; Open3D's hidden-point removal for a cloud model).
    """
    pts, nrm = model.coverage_samples(spacing_mm)
    keep = np.ones(len(pts), bool)
    for view in _views(viewpoint):
        view_in_model = apply_transform(invert_transform(model2scanner), view[None])[0]
        ray = pts - view_in_model
        dist = np.linalg.norm(ray, axis=1)
        ray /= dist[:, None]
        if nrm is not None:
            keep &= -np.einsum("ij,ij->i", nrm, ray) > np.cos(np.radians(MAX_INCIDENCE_DEG))
        if not keep.any():
            break
        sub = np.flatnonzero(keep)
        sc = model.scene()
        if sc is not None:
            rays = np.hstack([np.broadcast_to(view_in_model, (len(sub), 3)), ray[sub]])
            t = sc.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
            keep[sub[t < dist[sub] - 0.5]] = False
        else:
            _, idx = to_cloud(pts[sub]).hidden_point_removal(view_in_model, 100.0 * model.scale_mm)
            seen = np.zeros(len(sub), bool)
            seen[np.asarray(idx, dtype=int)] = True
            keep[sub[~seen]] = False
    R = model2scanner[:3, :3]
    return apply_transform(model2scanner, pts[keep]), (nrm[keep] @ R.T if nrm is not None else None)


@dataclass(frozen=True)
class Candidate:
    """One pose hypothesis and how well it explains the scan."""

    model2scanner: np.ndarray
    fitness: float  # share of scan points within the gate of the model surface
    inlier_rmse_mm: float
    coverage: float  # share of the model surface visible at this pose that the scan covers
    cost: float  # truncated two-way mean squared residual (mm^2)
    likelihood_ratio: float = 0.0  # against the best candidate (0 for the best)

    def to_dict(self) -> dict[str, Any]:
        return {
            "model2scanner": self.model2scanner.tolist(),
            "fitness": self.fitness,
            "inlier_rmse_mm": self.inlier_rmse_mm,
            "coverage": self.coverage,
            "cost_mm2": self.cost,
            "likelihood_ratio": self.likelihood_ratio,
        }


@dataclass(frozen=True)
class RegistrationResult:
    """The registration's answer: a status, the pose, its quality and the alternatives."""

    status: str  # "ok" | "failed" | "ambiguous"
    model2scanner: np.ndarray
    fitness: float
    inlier_rmse_mm: float
    coverage: float
    candidates: list[Candidate]
    method: str
    reason: str = ""
    noise_mm: float = float("nan")
    pose_std: dict[str, float] = field(default_factory=dict)
    seconds: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        """The JSON form written by ``iiir register``."""
        return {
            "status": self.status,
            "model2scanner": self.model2scanner.tolist(),
            "fitness": self.fitness,
            "inlier_rmse_mm": self.inlier_rmse_mm,
            "coverage": self.coverage,
            "candidates": [c.to_dict() for c in self.candidates],
            "method": self.method,
            "reason": self.reason,
            "noise_mm": self.noise_mm,
            "pose_std": self.pose_std,
            "seconds": self.seconds,
        }


def pose_distance(model: Model, a: np.ndarray, b: np.ndarray) -> float:
    """RMS displacement (mm) of the model's points between two poses: how different they are."""
    pts = model.coverage_samples(8.0)[0]
    diff = apply_transform(a, pts) - apply_transform(b, pts)
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))


def principal_turns(model: Model, angles=(90.0, 180.0, 270.0, -20.0, -10.0, 10.0, 20.0)):
    """Turns about the model's axes (a CAD model's own, else its principal axes) through
    its centroid.

    Composed with a pose, the quarter and half turns are the poses a
    (near-)symmetric part is most easily confused with; the small ones probe
    the neighbouring basins a local refinement may have missed. Verification
    refines and scores each.
    """
    c = model.centroid
    if model.mesh is not None:
        axes = np.eye(3)  # a CAD model's own axes: its symmetries are (nearly) about them
    else:
        _, _, axes = np.linalg.svd(model.coverage_samples(4.0)[0] - c, full_matrices=False)
    turns = []
    for axis in axes:
        for angle in angles:
            R = Rotation.from_rotvec(np.radians(angle) * axis).as_matrix()
            turns.append(make_transform(R, c - R @ c))
    return turns


def _score(model, scan_points, tree, T, viewpoint, sample_mm=2.0):
    d = model.distance(apply_transform(invert_transform(T), scan_points))
    vis = _visible_samples(model, T, viewpoint, sample_mm)[0]
    e = tree.query(vis)[0] if len(vis) else np.zeros(0)
    return d, e


def verify(
    model: Model,
    scan_points: np.ndarray,
    poses: list[np.ndarray],
    viewpoint: np.ndarray | None = None,
    keep: np.ndarray | None = None,
    max_points: int = 10000,
    noise_mm: float | None = None,
    scores: dict | None = None,
    sample_mm: float = 2.0,
) -> tuple[list[Candidate], float]:
    """Score pose hypotheses against the scan: candidates (distinct, best first) and the noise.

    Every pose is scored by the truncated two-way mean squared residual: scan
    points to the model surface, and model samples the scanner should see at
    that pose to the scan, each truncated at a gate of 3 noise stds: the
    scanner's ``noise_mm`` when known, else the noise estimated (robustly) at
    the hypothesis that fits best. The estimate is returned either way. The
    likelihood ratio of a candidate against the best is N (cost - best) / sigma^2.
    Near-duplicate poses are merged (the better kept), except the pose ``keep``
    (identity), which always stays in the list as its own candidate. ``scores``
    (a dict, for calls on one scan and one ``max_points``) keeps each pose's
    residuals, by identity, so that a pose scored once is not scored again.
    ``sample_mm`` spaces the model samples checked for coverage (coarser for a
    quick screen).
    """
    tree = cKDTree(scan_points)  # the whole scan, for coverage
    spacing = float(np.median(tree.query(_subsample(scan_points, 500, 1), k=2)[0][:, 1]))
    scan_points = _subsample(scan_points, max_points)
    scores = {} if scores is None else scores
    res = []
    for T in poses:
        if id(T) not in scores:  # the pose itself is kept with its residuals: its id stays its own
            scores[id(T)] = (T, *_score(model, scan_points, tree, T, viewpoint, sample_mm))
        res.append(scores[id(T)])
    sigma = max(min(1.4826 * float(np.median(d)) for _, d, _ in res), 0.02)
    gate = 3.0 * (sigma if noise_mm is None else noise_mm)
    cover = gate + 2.0 * spacing  # a covered sample has a scan point within the noise and spacing
    scored = []
    for T, d, e in res:
        model_side = np.mean(np.minimum(e, cover) ** 2) if len(e) else cover**2
        inl = d < gate
        scored.append(
            Candidate(
                T,
                float(inl.mean()),
                float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else float("inf"),
                float(np.mean(e < cover)) if len(e) else 0.0,
                float(np.mean(np.minimum(d, gate) ** 2) + model_side),
            )
        )
    order = sorted(range(len(scored)), key=lambda i: scored[i].cost)
    distinct: list[Candidate] = []
    for i in order:
        c = scored[i]
        if c.model2scanner is keep or all(
            pose_distance(model, c.model2scanner, k.model2scanner) > DISTINCT_POSE_MM
            for k in distinct
            if k.model2scanner is not keep
        ):
            distinct.append(c)
    best, n = distinct[0], len(scan_points)
    return [
        Candidate(
            c.model2scanner,
            c.fitness,
            c.inlier_rmse_mm,
            c.coverage,
            c.cost,
            n * (c.cost - best.cost) / sigma**2,
        )
        for c in distinct
    ], sigma


def pose_std(
    model: Model, scan_points: np.ndarray, T: np.ndarray, viewpoint=None
) -> dict[str, float]:
    """Predicted std of the pose from the surfaces the scan saw: rotation (deg) and the model
    centroid's position (mm), the largest over directions.

    From the information matrix of the exact-surface fit at T (mesh models)
    or the point-to-plane information of the model's samples (cloud models).
    Directions the visible surfaces leave free (``outline_held_directions``,
    held by the outline alignment instead) are left out of the two stds.
    """
    pts = _subsample(scan_points, 4000)
    if model.mesh is not None:
        H = _SurfaceObjective(model, pts, viewpoint).linearise(T)[0]
    else:
        p = apply_transform(invert_transform(T), pts)
        dist, idx = model.tree().query(p)
        nrm = model.normals[idx]
        sigma = max(1.4826 * float(np.median(dist)), 0.02)
        inl = dist < 3 * sigma
        J = np.hstack([np.cross(p[inl] - model.centroid, nrm[inl]), nrm[inl]])
        H = J.T @ J / sigma**2
    Di = np.diag([2.0 / model.scale_mm] * 3 + [1.0] * 3)
    vals, vecs = np.linalg.eigh(Di @ H @ Di)
    strong = vals >= WEAK_EIGEN * max(vals.max(), 1e-300)
    cov = Di @ (vecs[:, strong] / vals[strong]) @ vecs[:, strong].T @ Di
    return {
        "rotation_deg": float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(cov[:3, :3]).max(), 0)))),
        "translation_mm": float(np.sqrt(max(np.linalg.eigvalsh(cov[3:, 3:]).max(), 0))),
        "outline_held_directions": int((~strong).sum()),
    }


def decide(
    candidates: list[Candidate],
    std: dict[str, float],
    own: Candidate | None = None,
    sigma: float | None = None,
    noise_mm: float | None = None,
) -> tuple[str, str]:
    """The status rules: failed, ambiguous or ok (see the module docstring).

    ``own`` is the method's own pose when it differs from the best candidate
    (the paper's pipeline is graded, never replaced, by verification). With
    the scanner's ``noise_mm`` known, residuals more than ``MAX_NOISE_RATIO``
    times larger (``sigma``) mean the model does not match the scan.
    """
    best = candidates[0]
    own = own or best
    if noise_mm is not None and sigma is not None and sigma > MAX_NOISE_RATIO * noise_mm:
        return "failed", (
            f"residuals of {sigma:.2f} mm are {sigma / noise_mm:.1f} times the scanner's "
            f"noise ({noise_mm:.2f} mm): the model does not match the scan"
        )
    min_fitness = MIN_FITNESS if noise_mm is None else MIN_FITNESS_KNOWN_NOISE
    if own.fitness < min_fitness:
        return "failed", f"only {own.fitness:.1%} of the scan lies on the model"
    if own.coverage < MIN_COVERAGE:
        return "failed", f"the scan covers only {own.coverage:.0%} of the visible model"
    if own is not best and own.likelihood_ratio >= AMBIGUITY_LR:
        return (
            "failed",
            f"a clearly better pose exists (likelihood ratio {own.likelihood_ratio:.0f})",
        )
    rivals = [
        c
        for c in candidates
        if c is not own and c.likelihood_ratio - own.likelihood_ratio < AMBIGUITY_LR
    ]
    if rivals:
        return (
            "ambiguous",
            f"{len(rivals) + 1} clearly different poses explain the scan equally well",
        )
    if not (
        std.get("translation_mm", 0.0) <= MAX_POSE_STD_MM
        and std.get("rotation_deg", 0.0) <= MAX_POSE_STD_DEG
    ):
        return "ambiguous", "the scan's geometry does not pin the pose down"
    return "ok", ""


# --------------------------------------------------------------------------- the methods


def _fgr(model, scan_points, voxel_size, seed):
    o3d.utility.random.seed(seed)
    source, source_fpfh = preprocess(_model_cloud(model, voxel_size / 2), voxel_size)
    target, target_fpfh = preprocess(to_cloud(scan_points), voxel_size, np.zeros(3))
    option = reg.FastGlobalRegistrationOption(
        maximum_correspondence_distance=RANSAC_DISTANCE_FACTOR * voxel_size
    )
    result = reg.registration_fgr_based_on_feature_matching(
        source, target, source_fpfh, target_fpfh, option
    )
    return np.asarray(result.transformation).copy()


def _belt_starts(model, scan_points, voxel_size, belt2scanner, keep=3, screen=5):
    """Pose hypotheses from the belt prior: x, y and yaw per stable face.

    The yaw is swept in ``YAW_STEP_DEG`` steps for every stable face, the part
    placed so that the middle of its upward faces (what the scanner would see)
    lies over the scan's middle; each pose is scored
    by the truncated distance of a sparse scan to the model. The ``screen``
    best distinct poses (at least 15 degrees apart) are aligned by a coarse
    ICP and scored again; the ``keep`` best distinct ones are returned.
    """
    scan_in_belt = apply_transform(invert_transform(belt2scanner), scan_points)
    centre = np.median(scan_in_belt[:, :2], axis=0)
    sparse = _subsample(np.asarray(to_cloud(scan_points).voxel_down_sample(voxel_size).points), 250)
    screen_pts = sparse[:100]
    screen_in_belt = apply_transform(invert_transform(belt2scanner), screen_pts)
    gate = 2.0 * voxel_size
    samples, normals = model.coverage_samples(4.0)
    starts = []
    for face, pose in enumerate(model.stable_poses()):
        for yaw in np.arange(0.0, 360.0, YAW_STEP_DEG):
            R = Rotation.from_euler("z", yaw, degrees=True).as_matrix() @ pose.model2rest[:3, :3]
            # put the middle of what the scanner would see of the part over the scan's middle
            up = samples[(normals @ R.T)[:, 2] > 0.17]
            seen = np.median(up @ R.T, axis=0)[:2] if len(up) else np.zeros(2)
            T = make_transform(R, [*(centre - seen), 0.0])
            starts.append((face, yaw, T @ make_transform(np.eye(3), [0, 0, pose.model2rest[2, 3]])))
    # one distance query for the whole sweep
    d = model.distance(
        np.concatenate([apply_transform(invert_transform(T), screen_in_belt) for *_, T in starts])
    ).reshape(len(starts), -1)
    costs = np.mean(np.minimum(d, gate) ** 2, axis=1)
    scored = [starts[i] for i in np.argsort(costs, kind="stable")]
    picked: list[tuple[int, float, np.ndarray]] = []
    for face, yaw, model2belt in scored:
        if all(f != face or abs((yaw - y + 180.0) % 360.0 - 180.0) >= 15.0 for f, y, _ in picked):
            picked.append((face, yaw, model2belt))
        if len(picked) == screen:
            break
    aligned = []
    for _, _, model2belt in picked:
        T = refine_icp(model, sparse, belt2scanner @ model2belt, voxel_size, (1.0,), 20)
        d = model.distance(apply_transform(invert_transform(T), sparse))
        aligned.append((float(np.mean(np.minimum(d, gate) ** 2)), T))
    aligned.sort(key=lambda c: c[0])
    chosen: list[np.ndarray] = []
    for _, T in aligned:
        if all(pose_distance(model, T, K) > DISTINCT_POSE_MM for K in chosen):
            chosen.append(T)
        if len(chosen) == keep:
            break
    return chosen


def register(
    model: Model,
    scan_points: np.ndarray,
    method: str = "prior",
    voxel_size: float = VOXEL_MM,
    seed: int = 0,
    belt2scanner: np.ndarray | None = None,
    viewpoint: np.ndarray | None = None,
    noise_mm: float | None = None,
) -> RegistrationResult:
    """Find ``model2scanner`` (T_ICP) for a scan (in S, mm) and grade it.

    Parameters
    ----------
    model : the part's model (``load_model`` or ``Model.from_part``)
    scan_points : (N, 3) scan in the scanner frame, mm
    method : ``paper``, ``fast`` or ``prior`` (see the module docstring)
    voxel_size : coarse voxel (mm); radii are the named multiples of it
    seed : seeds RANSAC and FGR; the same seed gives the same pose
    belt2scanner : the belt frame in S, for ``prior`` (default: the twin's)
    viewpoint : the scanner's optical centre in the scan's frame (default origin), or the
        (K, 3) centres of its cameras: a surface counts as visible when all of them see it
    noise_mm : the scanner's per-point depth noise (std, mm) where the part lies, when
        known: it sets the verification's gate and fails fits whose residuals exceed
        it by ``MAX_NOISE_RATIO``. Unknown (None), it is estimated from the scan
    """
    if method not in METHODS:
        raise ValueError(
            f"unknown registration method {method!r}; choose one of {', '.join(METHODS)}"
        )
    if not np.isfinite(voxel_size) or voxel_size <= 0:
        raise ValueError(f"voxel size must be positive, got {voxel_size}")
    pts = check_points(scan_points, "scan", min_count=10)
    viewpoint = _views(viewpoint)
    start = time.perf_counter()
    pts = clean_scan(pts, voxel_size)
    if len(pts) < 10:
        raise ValueError("the scan holds fewer than 10 points after removing isolated outliers")
    if method == "prior":
        if belt2scanner is None:
            from .scanner import belt2scanner as twin_belt2scanner

            belt2scanner = twin_belt2scanner()
        check_transform(belt2scanner, "belt2scanner", rigid=True)
        own_pose = None
        hypotheses = _belt_starts(model, pts, voxel_size, belt2scanner)
    else:
        if method == "paper":
            own_pose = paper_pipeline(model, pts, voxel_size, seed)
            first = own_pose
        else:
            own_pose, first = None, _fgr(model, pts, voxel_size, seed)
        # the probes turn the refined pose: a refinement may settle on a (near-)symmetric
        # twin of the truth that the method's raw answer was not
        base = refine(
            model, pts, refine_icp(model, pts, first, voxel_size, (1.0,), 15), voxel_size, viewpoint
        )
        hypotheses = [base, *_turned(model, pts, base, voxel_size)]
    if noise_mm is not None and not (np.isfinite(noise_mm) and noise_mm > 0):
        raise ValueError(f"noise_mm must be a positive number, got {noise_mm}")
    scores: dict = {}
    # the belt prior's starts are aligned and scored already, and its winner's turns are
    # checked below: only the starts that the screen cannot tell from the best are refined
    candidates, sigma = _settle(
        model,
        pts,
        hypotheses,
        voxel_size,
        viewpoint,
        own_pose,
        noise_mm,
        scores,
        keep_best=1 if method == "prior" else 3,
    )
    if method == "prior":
        # the belt-resting turns of the winner: a near-symmetric twin of it is the pose it is
        # most easily confused with, and a refinement from the sweep's start may have
        # stalled short of that twin's optimum
        best = candidates[0].model2scanner
        turns = [
            best @ R
            for R in principal_turns(model, (90.0, 180.0, 270.0))
            if rests_on_belt(model, best @ R, belt2scanner)
        ]
        if turns:
            candidates, sigma = _settle(
                model,
                pts,
                turns,
                voxel_size,
                viewpoint,
                noise_mm=noise_mm,
                scores=scores,
                keep_best=0,
                settled=(candidates, sigma),
            )
    elif candidates[0].model2scanner is not base:
        # a probe won: probe around the winner too, once
        best = candidates[0].model2scanner
        again = [c.model2scanner for c in candidates[:4]] + _turned(model, pts, best, voxel_size)
        candidates, sigma = _settle(
            model, pts, again, voxel_size, viewpoint, own_pose, noise_mm, scores
        )
    if method == "prior":
        resting = [c for c in candidates if rests_on_belt(model, c.model2scanner, belt2scanner)]
        if not resting:
            c = candidates[0]
            return RegistrationResult(
                "failed",
                c.model2scanner,
                c.fitness,
                c.inlier_rmse_mm,
                c.coverage,
                candidates,
                method,
                "no pose that explains the scan rests on the belt",
                sigma,
                {},
                time.perf_counter() - start,
            )
        candidates = resting
    own = None
    if own_pose is not None:
        # the paper's pose is graded, never replaced: its own refinements are not rivals
        own = next(c for c in candidates if c.model2scanner is own_pose)
        candidates = [
            c
            for c in candidates
            if c is own or pose_distance(model, c.model2scanner, own_pose) > SAME_POSE_MM
        ]
    chosen = own or candidates[0]
    std = pose_std(model, pts, chosen.model2scanner, viewpoint)
    status, reason = decide(candidates, std, own, sigma, noise_mm)
    shown = [chosen] + [c for c in candidates if c is not chosen]
    if status == "ok":
        shown = shown[:1]
    return RegistrationResult(
        status,
        chosen.model2scanner,
        chosen.fitness,
        chosen.inlier_rmse_mm,
        chosen.coverage,
        shown,
        method,
        reason,
        sigma,
        std,
        time.perf_counter() - start,
    )


def _turned(model, pts, T, voxel_size):
    """The principal turns of pose T, each aligned by a coarse ICP on a sparse scan."""
    sparse = _subsample(np.asarray(to_cloud(pts).voxel_down_sample(voxel_size).points), 300)
    return [
        refine_icp(model, sparse, T @ R, voxel_size, (1.0,), 15) for R in principal_turns(model)
    ]


def rests_on_belt(model: Model, model2scanner: np.ndarray, belt2scanner: np.ndarray) -> bool:
    """Whether a pose puts the part on the belt: one of its stable faces level and down
    (within ``BELT_TILT_TOL_DEG``) and its lowest point on the belt (``BELT_HEIGHT_TOL_MM``)."""
    model2belt = invert_transform(belt2scanner) @ model2scanner
    pts = model.mesh[0] if model.mesh is not None else model.points
    if abs(float(np.min(apply_transform(model2belt, pts)[:, 2]))) > BELT_HEIGHT_TOL_MM:
        return False
    down = model2belt[:3, :3] @ np.array([p.face_normal_in_model for p in model.stable_poses()]).T
    return bool(np.max(-down[2]) > np.cos(np.radians(BELT_TILT_TOL_DEG)))


def _coarse(model, pts, T, voxel_size, viewpoint):
    """The coarse stage: a few surface iterations on a sparse scan (mesh), else coarse ICP."""
    if model.mesh is not None:
        return refine_surface(model, pts, T, viewpoint, 5, outline=False, max_points=800)[0]
    return refine_icp(model, pts, T, voxel_size, (1.0,), 15)


def _settle(
    model,
    pts,
    hypotheses,
    voxel_size,
    viewpoint,
    own_pose=None,
    noise_mm=None,
    scores=None,
    keep_best=3,
    settled=None,
):
    """Align every hypothesis coarsely, screen them, refine the contenders finely, score again.

    Contenders are the ``keep_best`` best hypotheses and any within three
    times the ambiguity margin of the best (four at most, unless ``settled``);
    the others, clearly worse on the screen already, are dropped. ``own_pose`` (a method's own
    answer) is kept as it is, to be graded. ``settled`` (candidates refined and
    scored before) join as they are: their best is screened beside the
    hypotheses, and when none of these contends they come back unchanged, with
    ``sigma``. ``scores`` caches the final scores (see :func:`verify`).
    Returns (candidates, sigma).
    """
    settled, sigma = settled if settled is not None else ([], None)
    anchor = [settled[0].model2scanner] if settled else []
    coarse = [_coarse(model, pts, T, voxel_size, viewpoint) for T in hypotheses]
    cands, _ = verify(
        model, pts, anchor + coarse, viewpoint, max_points=1000, noise_mm=noise_mm, sample_mm=4.0
    )
    close = [
        c.model2scanner
        for i, c in enumerate(cands)
        if (i < keep_best or c.likelihood_ratio < 3 * AMBIGUITY_LR)
        and not (anchor and c.model2scanner is anchor[0])
    ]
    if settled and not close:
        return settled, sigma
    fine = [refine(model, pts, T, voxel_size, viewpoint) for T in (close if settled else close[:4])]
    poses = [c.model2scanner for c in settled] + fine + ([] if own_pose is None else [own_pose])
    return verify(model, pts, poses, viewpoint, keep=own_pose, noise_mm=noise_mm, scores=scores)


def pose_errors(
    estimated: np.ndarray, truth: np.ndarray, model: Model, target: np.ndarray | None = None
) -> dict[str, float]:
    """Rotation (deg), centroid translation (mm) and carried-target (mm) errors vs the truth."""
    R = estimated[:3, :3] @ truth[:3, :3].T
    c = model.centroid
    out = {
        "rotation_deg": float(np.degrees(Rotation.from_matrix(R).magnitude())),
        "translation_mm": float(
            np.linalg.norm(carry_target(estimated, c) - carry_target(truth, c))
        ),
    }
    if target is not None:
        err = carry_target(estimated, target) - carry_target(truth, target)
        out["target_mm"] = float(np.linalg.norm(err))
    return out
