"""Open3D building blocks shared by every method: clouds, cleaning, FPFH, RANSAC, FGR and ICP.

Radii are named multiples of the voxel size (after Open3D's pipelines
examples). Every method receives the same cleaned scan, the same viewpoint
and the same voxel, so a comparison between them is a comparison of methods.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from iiir.frames import invert_transform
from iiir.registration.model import Model, cell_keys, scan_tree
from iiir.registration.scanstats import scan_spacing

reg = o3d.pipelines.registration

NORMAL_RADIUS_FACTOR = 2.0
FEATURE_RADIUS_FACTOR = 5.0
RANSAC_DISTANCE_FACTOR = 1.5
ICP_DISTANCE_FACTOR = 0.4  # Open3D tutorial's refinement distance
RANSAC_ITERATIONS, RANSAC_CONFIDENCE = 100_000, 0.999
#: The automatic voxel: this share of the model's size, at least this many scan spacings.
AUTO_VOXEL_SHARE, AUTO_VOXEL_SPACINGS = 1.0 / 40.0, 2.0


def to_cloud(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=float)))
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=float))
    return pcd


def subsample(points: np.ndarray, max_points: int, seed: int = 0) -> np.ndarray:
    """A random subset (no averaging across edges, unlike voxel down-sampling)."""
    if len(points) <= max_points:
        return points
    return points[np.random.default_rng(seed).choice(len(points), max_points, replace=False)]


def views_array(viewpoint) -> np.ndarray:
    """Viewpoints as a (K, 3) array: one optical centre, or the cameras of a stereo pair."""
    v = np.zeros((1, 3)) if viewpoint is None else np.asarray(viewpoint, dtype=float)
    return v.reshape(-1, 3)


def auto_voxel(model: Model, scan_spacing: float) -> float:
    """The coarse voxel when none is given: 1/40 of the model's size, and at least two scan
    spacings (a voxel must hold scan points)."""
    return float(max(AUTO_VOXEL_SHARE * model.scale_mm, AUTO_VOXEL_SPACINGS * scan_spacing))


def measured(points: np.ndarray) -> np.ndarray:
    """The points that are measurements: a depth camera writes a pixel without a return as
    its frame's origin, where the scanner itself is."""
    pts = np.asarray(points, dtype=float)
    return pts[np.any(pts != 0.0, axis=1)]


def clean_scan(points: np.ndarray, voxel_size: float, tree: cKDTree | None = None) -> np.ndarray:
    """Drop isolated points (outliers, clutter): fewer than 6 neighbours within 2 voxels.

    The sixth neighbour's distance from a k-d tree (SciPy): on dense scans a radius search
    (Open3D's ``remove_radius_outlier``) returns thousands of neighbours a point and is
    many times slower for the same answer. A point whose grid cell (2 voxels across its
    diagonal) holds six others has them within 2 voxels, so only the points of sparser
    cells are looked up: the same answer, without a tree query for most points of a
    dense scan. ``tree``: a k-d tree over these very points, when one is built already.
    Where every point is kept, the points themselves are returned (not a copy), so that
    their tree serves the cleaned scan too."""
    pts = np.asarray(points, dtype=float)
    radius = 2.0 * voxel_size
    if len(pts) <= 7:  # each point's farthest other within the radius
        dist, _ = cKDTree(pts).query(pts, k=len(pts))
        return pts[dist.reshape(len(pts), -1)[:, -1] <= radius]
    cells = np.floor(pts / (radius / np.sqrt(3.0) * (1.0 - 1e-9))).astype(np.int64)
    _, inverse, counts = np.unique(cell_keys(cells), return_inverse=True, return_counts=True)
    keep = counts[inverse.ravel()] >= 7  # the point itself and six more
    rest = np.flatnonzero(~keep)
    if len(rest):
        dist, _ = scan_tree(pts, tree).query(pts[rest], k=7)
        keep[rest] = dist[:, -1] <= radius
    return pts if keep.all() else pts[keep]


def prepare_scan(
    points: np.ndarray, model: Model, voxel_size: float | None = None
) -> tuple[np.ndarray, float, cKDTree]:
    """The scan as every method gets it, from its measured points (:func:`measured`): the
    voxel (``voxel_size``, else :func:`auto_voxel`) and the points :func:`clean_scan` keeps.
    Returns (cleaned points, voxel, the k-d tree over the given points, which
    :func:`~iiir.registration.model.scan_tree` hands on for the cleaned ones where cleaning
    kept all of them)."""
    tree = scan_tree(points)
    voxel = voxel_size or auto_voxel(model, scan_spacing(points, tree=tree))
    return clean_scan(points, voxel, tree=tree), voxel, tree


def preprocess(
    cloud: o3d.geometry.PointCloud, voxel_size: float, viewpoint: np.ndarray | None = None
) -> tuple[o3d.geometry.PointCloud, o3d.pipelines.registration.Feature]:
    """Down-sample, estimate normals and compute FPFH features (Open3D's tutorial recipe).

    Normal radius = ``NORMAL_RADIUS_FACTOR`` x voxel, feature radius =
    ``FEATURE_RADIUS_FACTOR`` x voxel. Normals are turned toward ``viewpoint``
    when one is given (a scan), so features see a consistent orientation; a
    cloud that has normals (a model's samples) keeps them.
    """
    down = cloud.voxel_down_sample(voxel_size)
    if not cloud.has_normals():
        down.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(
                radius=NORMAL_RADIUS_FACTOR * voxel_size, max_nn=30
            )
        )
        if viewpoint is not None:
            down.orient_normals_towards_camera_location(np.asarray(viewpoint, dtype=float))
    else:
        down.normalize_normals()
    fpfh = reg.compute_fpfh_feature(
        down,
        o3d.geometry.KDTreeSearchParamHybrid(radius=FEATURE_RADIUS_FACTOR * voxel_size, max_nn=100),
    )
    return down, fpfh


def model_cloud(model: Model, spacing_mm: float) -> o3d.geometry.PointCloud:
    """The model's samples at about this spacing, with normals (cached)."""
    c = model.cache()
    key = ("cloud", round(float(spacing_mm), 9))
    if key not in c:
        pts, nrm = model.coverage_samples(spacing_mm)
        c[key] = to_cloud(pts, nrm)
    return c[key]


def model_features(model: Model, voxel_size: float):
    """The model's down-sampled samples and FPFH features (cached: scan-independent)."""
    c = model.cache()
    key = ("fpfh", round(float(voxel_size), 9))
    if key not in c:
        c[key] = preprocess(model_cloud(model, voxel_size / 2), voxel_size)
    return c[key]


def paper_pipeline(
    model: Model,
    scan_points: np.ndarray,
    voxel_size: float,
    seed: int = 0,
    viewpoint: np.ndarray | None = None,
) -> np.ndarray:
    """The paper's pose estimate with Open3D's tutorial settings: FPFH, RANSAC, point-to-plane ICP.

    RANSAC on FPFH matches (distance 1.5 voxel, 100000 iterations, 0.999
    confidence, edge-length and distance checkers), then point-to-plane ICP on
    the down-sampled clouds (distance 0.4 voxel). The scan's normals face
    ``viewpoint`` (the scanner's centre; the scan frame's origin when None),
    the model's are its own outward normals. Returns ``model2scanner``.
    """
    o3d.utility.random.seed(seed)
    view = views_array(viewpoint).mean(axis=0)
    source, source_fpfh = model_features(model, voxel_size)
    target, target_fpfh = preprocess(to_cloud(scan_points), voxel_size, view)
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


def fgr(
    model: Model,
    scan_points: np.ndarray,
    voxel_size: float,
    seed: int = 0,
    viewpoint: np.ndarray | None = None,
) -> np.ndarray:
    """Fast Global Registration (Open3D) on FPFH matches: ``model2scanner``."""
    o3d.utility.random.seed(seed)
    view = views_array(viewpoint).mean(axis=0)
    source, source_fpfh = model_features(model, voxel_size)
    target, target_fpfh = preprocess(to_cloud(scan_points), voxel_size, view)
    option = reg.FastGlobalRegistrationOption(
        maximum_correspondence_distance=RANSAC_DISTANCE_FACTOR * voxel_size
    )
    result = reg.registration_fgr_based_on_feature_matching(
        source, target, source_fpfh, target_fpfh, option
    )
    return np.asarray(result.transformation).copy()


def refine_icp(
    model: Model,
    scan_points: np.ndarray,
    model2scanner: np.ndarray,
    voxel_size: float,
    scales: tuple[float, ...] = (2.0, 1.0),
    iterations: int = 20,
) -> np.ndarray:
    """Multi-scale robust point-to-plane ICP (Open3D) of the scan onto the model's samples.

    The scan is the source and the model, with its surface normals, the
    target; each scale down-samples the scan to ``s x voxel_size`` and gates
    correspondences at 3 of those, with a Tukey loss.
    """
    target = model_cloud(model, voxel_size * min(scales) / 1.5)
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
