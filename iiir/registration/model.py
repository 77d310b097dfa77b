"""The registration model: a part's surface samples, normals and mesh, with what is cached on it.

A model is built once per CAD file and reused for every scan: its exact
distance field (Open3D's ``RaycastingScene``), a coarse distance grid for the
global searches, the surface seen from a sphere of view directions, and its
own symmetries are computed on first use and kept (and, between processes, on
disk: :mod:`iiir.registration.prepared`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from iiir.frames import check_points
from iiir.native import quiet_open3d
from iiir.parts.library import MESH_EXTENSIONS, Part, load_part, raycasting_scene, stable_poses

#: Point-cloud file types a model or a scan may come in.
CLOUD_EXTENSIONS = (".pcd", ".xyz", ".xyzn", ".pts")
#: A model that is not a library part comes in units nobody gave: a resting face is stable when
#: the centre of mass projects inside it by this share of the model's size (the bounding box's
#: diagonal), 1.0 mm of the 249 mm bunny, where a part's margin is its 1 mm
#: (``STABILITY_MARGIN_MM``). With 1 mm whatever the units, a model in metres had no stable
#: faces, and its scan's table was not found (the plate, box, notched block and
#: bracket on a table, all ok in millimetres, failed in metres).
STABILITY_MARGIN_SHARE = 0.004


@dataclass(frozen=True, eq=False)
class Model:
    """A registration model: surface samples with normals, and the mesh when there is one.

    Samples given without normals get them estimated (PCA, turned outward).
    """

    name: str
    points: np.ndarray  # (N, 3) model frame, the scan's units (mm)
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
    def from_mesh(
        cls, name: str, V: np.ndarray, F: np.ndarray, spacing_mm: float | None = None
    ) -> Model:
        """A model of a triangle mesh, sampled about once per ``spacing_mm``^2 (default: a
        spacing of 1/150 of the mesh's size, at least 60000 samples at most). The triangles
        are first wound alike and outward (:func:`outward_triangles`)."""
        F = outward_triangles(V, F)
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F)
        )
        mesh.compute_triangle_normals()
        area = mesh.get_surface_area()
        if spacing_mm is None:
            spacing_mm = max(np.linalg.norm(np.ptp(V, axis=0)) / 150.0, np.sqrt(area / 60000))
        n = int(np.clip(area / spacing_mm**2, 500, 200000))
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

    @functools.cached_property
    def spacing_mm(self) -> float:
        """Median distance between neighbouring surface samples."""
        sub = self.points[:: max(1, len(self.points) // 2000)]
        return float(np.median(self.tree().query(sub, k=2)[0][:, 1]))

    def cache(self) -> dict[str, Any]:
        """Scan-independent results kept on the model (grids, views, symmetries)."""
        if "_c" not in self.__dict__:
            object.__setattr__(self, "_c", {})
        return self.__dict__["_c"]

    def scene(self) -> o3d.t.geometry.RaycastingScene | None:
        c = self.cache()
        if "scene" not in c:
            c["scene"] = raycasting_scene(self.mesh) if self.mesh is not None else None
        return c["scene"]

    def tree(self) -> cKDTree:
        c = self.cache()
        if "tree" not in c:
            c["tree"] = cKDTree(self.points)
        return c["tree"]

    def coverage_samples(self, spacing_mm: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """A sparser subset of the samples, about one per spacing^2."""
        c = self.cache()
        key = ("cov", round(float(spacing_mm), 6))
        if key not in c:
            idx = voxel_indices(self.points, spacing_mm)
            c[key] = (self.points[idx], self.normals[idx])
        return c[key]

    def pose_samples(self) -> np.ndarray:
        """Sparse samples for comparing poses, one per (8/150 of the model's size)^2: the
        same share of the model in any units."""
        return self.coverage_samples(8.0 * self.scale_mm / 150.0)[0]

    def distance(self, points_in_model: np.ndarray) -> np.ndarray:
        """Unsigned distance of points to the model surface (exact for a mesh)."""
        sc = self.scene()
        if sc is not None:
            q = o3d.core.Tensor(np.ascontiguousarray(points_in_model, dtype=np.float32))
            return sc.compute_distance(q).numpy().astype(float)
        return self.tree().query(points_in_model)[0]

    def distance_floor(self, points_in_model: np.ndarray) -> np.ndarray:
        """A lower bound of :meth:`distance`, cheaper than it far off a fine mesh: the distance to
        the nearest mesh vertex less the mesh's longest edge (every point of a triangle lies
        within its longest edge of each of its corners) and a hair for the single-precision
        geometry of :meth:`distance`; for a cloud, the distance itself."""
        if self.mesh is None:
            return self.distance(points_in_model)
        c = self.cache()
        if "vertex_tree" not in c:
            c["vertex_tree"] = cKDTree(self.mesh[0])
        floor = c["vertex_tree"].query(points_in_model)[0]
        return floor - self.longest_edge() - 1e-5 * self.scale_mm

    def longest_edge(self) -> float:
        """The mesh's longest triangle edge (0 for a cloud; cached)."""
        c = self.cache()
        if "longest_edge" not in c:
            if self.mesh is None:
                c["longest_edge"] = 0.0
            else:
                V, F = self.mesh
                edges = V[F] - V[np.roll(F, 1, axis=1)]
                c["longest_edge"] = float(np.sqrt(np.max(np.sum(edges**2, axis=2))))
        return c["longest_edge"]

    def signed_distance(self, points_in_model: np.ndarray) -> np.ndarray:
        """Signed distance of points to the model surface, positive on the side its normals
        face (the closest mesh point and its face's normal; the nearest sample's, for clouds)."""
        sc = self.scene()
        if sc is not None:
            q = o3d.core.Tensor(np.ascontiguousarray(points_in_model, dtype=np.float32))
            near = sc.compute_closest_points(q)
            on, normal = near["points"].numpy(), near["primitive_normals"].numpy()
            return np.sum((points_in_model - on) * normal, axis=1)
        idx = self.tree().query(points_in_model)[1]
        return np.sum((points_in_model - self.points[idx]) * self.normals[idx], axis=1)

    def stable_poses(self):
        """The ways the model can rest on a plane: a library part's own, else those of its
        samples' hull with a margin of ``STABILITY_MARGIN_SHARE`` of its size (cached)."""
        if self.part is not None:
            return self.part.stable_poses()
        c = self.cache()
        if "stable_poses" not in c:
            margin = STABILITY_MARGIN_SHARE * self.scale_mm
            c["stable_poses"] = stable_poses(self.points, self.centroid, margin)
        return c["stable_poses"]

    def o3d_cloud(self) -> o3d.geometry.PointCloud:
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        if self.normals is not None:
            pcd.normals = o3d.utility.Vector3dVector(self.normals)
        return pcd


def outward_triangles(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """The triangles wound alike (Open3D's ``orient_triangles``, where the mesh is
    orientable) and outward (the enclosed volume positive): CAD exports often mix windings or
    turn a whole part inside out, and the face normals decide what a viewer sees. A mesh
    already wound alike (:func:`wound_alike`) is left as it is: Open3D's orientation would
    change nothing (and took 1.5 s on a CAD export of 140,000 triangles)."""
    if not wound_alike(F):
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F)
        )
        if mesh.is_orientable():
            mesh.orient_triangles()
            F = np.asarray(mesh.triangles).copy()
    a, b, c = (V[F[:, i]] for i in range(3))
    if np.einsum("ij,ij->", a, np.cross(b, c)) < 0:  # six times the enclosed volume
        F = F[:, ::-1].copy()
    return F


def wound_alike(F: np.ndarray) -> bool:
    """Whether every edge is run through in each direction by one triangle at most: two
    triangles that share an edge then run through it in opposite directions, which is what
    winding alike means (and an edge of three or more triangles fails)."""
    E = np.asarray(F, dtype=np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = np.sort(E[:, 0] * (int(E.max(initial=0)) + 1) + E[:, 1])
    return not bool(np.any(key[1:] == key[:-1]))


def voxel_indices(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices of one point per occupied voxel (the first in each)."""
    _, idx = np.unique(cell_keys(np.floor(points / voxel).astype(np.int64)), return_index=True)
    return np.sort(idx)


def scan_tree(points: np.ndarray, built: cKDTree | None = None) -> cKDTree:
    """A k-d tree over a scan's points, built for a few thousand queries: unbalanced and with
    its nodes left loose, which finds the same nearest neighbours and took half the time to
    build on the real bunny's 40,000 points (5.9 against 10.5 ms). ``built``, a tree
    already built over these very points (not over another array, or a copy), is returned
    as it is."""
    if built is not None and built.data is points:
        return built
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def cell_keys(cells: np.ndarray) -> np.ndarray:
    """One integer per row of integer cell coordinates (N, D), equal exactly where the rows
    are: a flat index that :func:`numpy.unique` sorts many times faster than rows."""
    rel = cells - cells.min(axis=0)
    dims = rel.max(axis=0) + 1
    if np.prod(dims.astype(float)) >= 2.0**62:  # too wide to flatten: rows as they are
        return np.unique(rel, axis=0, return_inverse=True)[1].ravel()
    return np.ravel_multi_index(tuple(rel.T), tuple(dims))


def load_model(path_or_name: str | Path, spacing_mm: float | None = None) -> Model:
    """A model from a library part name, a mesh file, or a point cloud file.

    Raises ``ValueError`` for an unknown name or extension, an unreadable or
    empty file, or NaN coordinates.
    """
    p = Path(path_or_name)
    if not p.exists() and p.suffix == "":
        return Model.from_part(load_part(str(path_or_name)), spacing_mm or 1.0)
    if p.is_dir() or p.suffix == ".json":
        return Model.from_part(load_part(p), spacing_mm or 1.0)
    ext = p.suffix.lower()
    if ext not in MESH_EXTENSIONS + CLOUD_EXTENSIONS:
        raise ValueError(f"model {p}: unknown extension {p.suffix!r}")
    if not p.is_file():
        raise ValueError(f"model not found: {p}")
    with quiet_open3d():
        if ext in MESH_EXTENSIONS:
            mesh = o3d.io.read_triangle_mesh(str(p))
            if len(mesh.triangles) > 0:
                mesh.remove_duplicated_vertices()
                mesh.remove_degenerate_triangles()
                mesh.remove_unreferenced_vertices()
                V, F = np.asarray(mesh.vertices).copy(), np.asarray(mesh.triangles).copy()
                check_points(V, f"model {p} vertices")
                return Model.from_mesh(p.stem, V, F, spacing_mm)
        pcd = o3d.io.read_point_cloud(str(p), remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pcd.points)
    if len(pts) == 0:
        raise ValueError(f"model {p} is unreadable or empty")
    check_points(pts, f"model {p}")
    if len(pts) < 10:
        raise ValueError(f"model {p} has {len(pts)} points; a model needs a surface")
    normals = np.asarray(pcd.normals).copy() if pcd.has_normals() else None
    return Model(p.stem, pts.copy(), normals)


def outward_normals(points: np.ndarray) -> np.ndarray:
    """Normals of model samples that came without: PCA over ~4 point spacings (Open3D), turned
    away from the centroid (a part seen from outside). A consistent-tangent-plane pass is more
    exact on deep concavities but minutes slower on a 40k-point model."""
    pts = np.asarray(points, dtype=float)
    spacing = float(np.median(cKDTree(pts).query(pts, k=2)[0][:, 1]))
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    radius = 4.0 * max(spacing, 1e-6)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=30))
    pcd.orient_normals_towards_camera_location(pts.mean(axis=0))
    return -np.asarray(pcd.normals)
