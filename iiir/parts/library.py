"""The part library: the paper's "cyber model" database of CAD models and inspection targets.

A part is a folder under ``datasets/parts/`` holding a closed triangle mesh
(PLY, STL, OBJ or OFF; mm, model frame M) and ``part.json``::

    {
      "name": "plate",
      "description": "...",
      "mesh": "plate.ply",
      "target": {"point_mm": [x, y, z], "normal": [nx, ny, nz], "standoff_mm": d,
                 "image_x_axis": [ux, uy, uz]},                      (optional)
      "placement": {"rest": "model" | "auto", "yaw_deg": [lo, hi]},
      "mark": {"shape": "circle", "area_mm2": 301.69}            (optional)
    }

``target`` is the paper's P_t, n_t and d (Fig. 7a); the camera sits at
P_c = P_t + d n_t (Eq. (6)). ``image_x_axis`` (model frame) fixes the camera's
roll: its image X follows that direction; without it, the belt's.
``placement.rest`` says how the part lies on the belt: ``model`` on the face
that is the plane z = 0 of its model frame, ``auto`` on any face of its
convex hull that is statically stable. Drop a new folder there and :func:`load_part` validates it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import open3d as o3d
from pydantic import model_validator
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from iiir.config import DATASETS_DIR
from iiir.frames import check_points, check_unit_vector, make_transform
from iiir.io import FileModel, Positive, Vec3, read_json, validated

PARTS_DIR = DATASETS_DIR / "parts"
MESH_EXTENSIONS = (".ply", ".stl", ".obj", ".off")
#: How far (mm) the target may lie from the mesh surface.
TARGET_TOLERANCE_MM = 0.5
#: A resting face is stable when the centre of mass projects at least this far inside it (mm).
STABILITY_MARGIN_MM = 1.0


@dataclass(frozen=True)
class StablePose:
    """One way a part can rest on the belt: ``model2rest`` puts it on the plane z = 0.

    ``model2rest`` rotates the resting face's outward normal onto -Z and lifts
    the part so its lowest point is at z = 0; the centre of mass then lies on
    the Z axis. ``area_mm2`` is the area of the resting face.
    """

    model2rest: np.ndarray
    face_normal_in_model: np.ndarray
    area_mm2: float


@dataclass(frozen=True, eq=False)
class Part:
    """A part of the library: its mesh, its inspection target and how it rests on the belt."""

    name: str
    description: str
    mesh_path: Path
    vertices: np.ndarray  # (V, 3) mm, model frame
    triangles: np.ndarray  # (F, 3) int
    target_in_model: np.ndarray  # P_t
    normal_in_model: np.ndarray  # n_t
    standoff_mm: float  # d
    rest: str = "model"
    yaw_range_deg: tuple[float, float] = (-180.0, 180.0)
    mark: dict[str, Any] | None = None
    spec: dict[str, Any] = field(default_factory=dict, repr=False)
    image_x_in_model: np.ndarray | None = None  # the camera's image X, when the spec fixes it

    # ----------------------------------------------------------------- geometry

    def mesh(self) -> o3d.geometry.TriangleMesh:
        """A fresh legacy Open3D mesh of the part (mm, M), with triangle normals."""
        m = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(self.vertices), o3d.utility.Vector3iVector(self.triangles)
        )
        m.compute_triangle_normals()
        return m

    def camera_in_model(self) -> np.ndarray:
        """The camera position P_c = P_t + d n_t (Eq. (6)), in M (mm)."""
        return camera_position(self.target_in_model, self.normal_in_model, self.standoff_mm)

    @functools.cached_property
    def center_of_mass(self) -> np.ndarray:
        """Centre of mass of the solid (uniform density), in M (mm)."""
        a, b, c = (self.vertices[self.triangles[:, i]] for i in range(3))
        vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0  # signed tetrahedra with the origin
        return (vol[:, None] * (a + b + c) / 4.0).sum(axis=0) / vol.sum()

    @functools.cached_property
    def volume_mm3(self) -> float:
        a, b, c = (self.vertices[self.triangles[:, i]] for i in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)

    @functools.cached_property
    def _samples(self) -> dict[tuple[float, int], tuple[np.ndarray, np.ndarray]]:
        return {}

    def surface_samples(
        self, spacing_mm: float = 1.0, seed: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Points and outward normals sampled uniformly on the surface, ~1 per spacing^2."""
        key = (float(spacing_mm), int(seed))
        if key not in self._samples:
            mesh = self.mesh()
            n = max(int(np.ceil(mesh.get_surface_area() / spacing_mm**2)), 100)
            o3d.utility.random.seed(seed)
            pcd = mesh.sample_points_uniformly(number_of_points=n, use_triangle_normal=True)
            self._samples[key] = (np.asarray(pcd.points).copy(), np.asarray(pcd.normals).copy())
        points, normals = self._samples[key]
        return points.copy(), normals.copy()

    def stable_poses(self) -> list[StablePose]:
        """The ways the part can rest on the belt (see ``placement.rest``)."""
        return list(self._stable_poses)

    @functools.cached_property
    def _stable_poses(self) -> list[StablePose]:
        poses = stable_poses(self.vertices, self.center_of_mass, STABILITY_MARGIN_MM)
        if self.rest == "model":
            down = np.array([0.0, 0.0, -1.0])
            poses = [p for p in poses if np.dot(p.face_normal_in_model, down) > 1 - 1e-6]
            if not poses:
                raise ValueError(f"part {self.name}: the face z = 0 is not a stable resting face")
        return poses

    def model2belt(
        self, x_mm: float, y_mm: float, yaw_deg: float, stable_index: int = 0
    ) -> np.ndarray:
        """Pose of the part resting on the belt: centre of mass above (x, y), turned by yaw about Z.

        The belt frame B has its origin on the belt surface under the scanner at
        t = 0 and axes parallel to the robot frame (docs/conventions.md).
        """
        poses = self.stable_poses()
        if not 0 <= stable_index < len(poses):
            raise ValueError(
                f"part {self.name} has {len(poses)} stable poses, not {stable_index + 1}"
            )
        yaw = make_transform(Rotation.from_euler("z", yaw_deg, degrees=True), [x_mm, y_mm, 0.0])
        return yaw @ poses[stable_index].model2rest


def camera_position(target: np.ndarray, normal: np.ndarray, standoff_mm: float) -> np.ndarray:
    """P_c = P_t + d n_t: the camera at distance d along the surface normal (Eqs. (6) and 8)."""
    return np.asarray(target, dtype=float) + float(standoff_mm) * np.asarray(normal, dtype=float)


def stable_poses(
    vertices: np.ndarray, center_of_mass: np.ndarray, margin: float
) -> list[StablePose]:
    """Statically stable resting faces: faces of the convex hull under the centre of mass.

    Coplanar hull facets are merged into one face; a face is stable when the
    centre of mass projects inside it by at least ``margin``, in the vertices'
    units (``STABILITY_MARGIN_MM`` for a part, whose units are millimetres).
    Sorted by face area, largest first.
    """
    hull = ConvexHull(vertices)
    faces: dict[tuple, list[int]] = {}
    for simplex, eq in zip(hull.simplices, hull.equations, strict=True):
        key = tuple(np.round(eq, 6))
        faces.setdefault(key, []).extend(simplex.tolist())
    poses = []
    for key, idx in _may_hold(vertices, center_of_mass, faces, margin):
        normal = np.array(key[:3]) / np.linalg.norm(key[:3])
        pts = vertices[np.unique(idx)]
        # the centre of mass can project inside the face by the margin only within the
        # face's bounding circle (a merged face's first test: _may_hold tests single facets)
        centre = pts.mean(axis=0)
        across = (center_of_mass - centre) - ((center_of_mass - centre) @ normal) * normal
        if np.linalg.norm(across) + margin > np.linalg.norm(pts - centre, axis=1).max():
            continue
        rot, _ = Rotation.align_vectors([[0.0, 0.0, -1.0]], [normal])
        R = rot.as_matrix()
        pts2 = (pts @ R.T)[:, :2]
        com2 = (R @ center_of_mass)[:2]
        if len(pts2) < 3:
            continue
        face_hull = ConvexHull(pts2)
        # inside-distance of the centre of mass: min over edges of -(a x + b y + c)
        inside = -(face_hull.equations[:, :2] @ com2 + face_hull.equations[:, 2])
        if inside.min() < margin:
            continue
        lift = -np.min(vertices @ R.T, axis=0)[2]
        T = make_transform(R, [-com2[0], -com2[1], lift])
        poses.append(StablePose(T, normal, float(face_hull.volume)))
    poses.sort(key=lambda p: -p.area_mm2)
    return poses


def _may_hold(
    vertices: np.ndarray,
    center_of_mass: np.ndarray,
    faces: dict[tuple, list[int]],
    margin: float,
):
    """The hull's faces, in order, less the single facets that clearly fail
    :func:`stable_poses`' test: the centre of mass, projected along the face's normal, lies
    inside the triangle by less than the margin (each edge's distance, all facets at once:
    a curved hull, the real bunny's, has thousands of facets, and one by one they took
    0.17 s). A facet that comes within a hair of passing is kept for the test
    itself, so the faces that pass are the same ones."""
    items = list(faces.items())
    single = [k for k, (_, idx) in enumerate(items) if len(idx) == 3]
    if single:
        keys = np.array([items[k][0][:3] for k in single])
        normal = keys / np.linalg.norm(keys, axis=1, keepdims=True)

        def flat(x):  # along the normals onto their planes, as the face-by-face test projects
            return x - np.sum(x * normal[:, None], axis=-1, keepdims=True) * normal[:, None]

        P = flat(vertices[np.sort([items[k][1] for k in single], axis=1)])
        q = flat(np.broadcast_to(center_of_mass, (len(single), 1, 3)))
        inside = np.full(len(single), np.inf)
        with np.errstate(invalid="ignore", divide="ignore"):  # a sliver's NaN is kept
            for i in range(3):
                a, b, c = P[:, i], P[:, (i + 1) % 3], P[:, (i + 2) % 3]
                e = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
                m = (c - a) - np.sum((c - a) * e, axis=1, keepdims=True) * e  # toward c
                m /= np.linalg.norm(m, axis=1, keepdims=True)
                inside = np.minimum(inside, np.sum((q[:, 0] - a) * m, axis=1))
            size = np.linalg.norm(P - P.mean(axis=1, keepdims=True), axis=2).max(axis=1)
            # a hair of slack for the rounding of these sums, which the test's own may not share
            fails = inside < margin - 1e-9 * (size + abs(margin))
        drop = {k for k, f in zip(single, fails, strict=True) if f}
        items = [item for k, item in enumerate(items) if k not in drop]
    return items


def raycasting_scene(*meshes: tuple[np.ndarray, np.ndarray]) -> o3d.t.geometry.RaycastingScene:
    """An Open3D ray-casting scene of (vertices, triangles) meshes; geometry ids in order."""
    scene = o3d.t.geometry.RaycastingScene()
    for V, F in meshes:
        scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(V, dtype=np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(F, dtype=np.uint32)),
        )
    return scene


# --------------------------------------------------------------------------- loading


def list_parts(folder: Path | None = None) -> list[str]:
    """Names of the parts in the library folder (default ``datasets/parts``)."""
    folder = Path(folder) if folder else PARTS_DIR
    return sorted(p.parent.name for p in folder.glob("*/part.json"))


def read_mesh(path: str | Path, what: str = "mesh") -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh file (mm) into (vertices, triangles), validating it is closed."""
    p = Path(path)
    if p.suffix.lower() not in MESH_EXTENSIONS:
        raise ValueError(
            f"{what} {p}: unknown extension {p.suffix!r}; use {', '.join(MESH_EXTENSIONS)}"
        )
    if not p.is_file():
        raise ValueError(f"{what} not found: {p}")
    mesh = o3d.io.read_triangle_mesh(str(p))
    mesh.remove_duplicated_vertices()  # STL stores each triangle's corners separately
    mesh.remove_degenerate_triangles()
    mesh.remove_unreferenced_vertices()
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    if len(F) == 0:
        raise ValueError(f"{what} {p} has no triangles")
    check_points(V, f"{what} {p} vertices")
    if not mesh.is_edge_manifold(allow_boundary_edges=False):
        raise ValueError(f"{what} {p} is not a closed surface (open or non-manifold edges)")
    return V.copy(), F.copy()


class TargetSpec(FileModel):
    """The inspection target: P_t and n_t in the model frame (mm), the stand-off d (mm), and
    optionally the direction the camera's image X should take."""

    point_mm: Vec3
    normal: Vec3
    standoff_mm: Positive
    image_x_axis: Vec3 | None = None


class PlacementSpec(FileModel):
    """How the part lies on the belt: as modelled, or on any stable face; its yaw range."""

    rest: Literal["model", "auto"] = "model"
    yaw_deg: tuple[float, float] = (-180.0, 180.0)

    @model_validator(mode="after")
    def _ordered(self):
        if self.yaw_deg[0] > self.yaw_deg[1]:
            raise ValueError("yaw_deg must be [lo, hi] with lo <= hi")
        return self


class MarkSpec(FileModel):
    """A printed circular mark on a flat face, the inspection's measurand (mm, model frame)."""

    shape: Literal["circle"]
    area_mm2: Positive
    radius_mm: Positive
    center_mm: Vec3
    normal: Vec3
    u_axis: Vec3
    v_axis: Vec3
    face_size_mm: tuple[Positive, Positive]


class PartSpec(FileModel):
    """``part.json``: the mesh (relative to the file) and the inspection spec."""

    name: str | None = None
    description: str = ""
    mesh: str
    target: TargetSpec
    placement: PlacementSpec = PlacementSpec()
    mark: MarkSpec | None = None


def load_part(name_or_path: str | Path, folder: Path | None = None) -> Part:
    """Load and validate a part by library name or by the path of its folder or ``part.json``.

    Raises ``ValueError`` naming the problem: no such part, a mesh that is
    missing, empty or not closed, a target farther than 0.5 mm from the
    surface, a normal that is not unit length or points into the solid.
    """
    p = Path(name_or_path)
    if p.suffix == ".json":
        spec_path = p
    elif p.is_dir():
        spec_path = p / "part.json"
    else:
        spec_path = (Path(folder) if folder else PARTS_DIR) / str(name_or_path) / "part.json"
        if not spec_path.is_file():
            known = ", ".join(list_parts(folder)) or "none"
            raise ValueError(f"unknown part {name_or_path!r}; the library has: {known}")
    raw = read_json(spec_path, "part spec")
    spec: PartSpec = validated(PartSpec, raw, f"part spec {spec_path}")
    name = spec.name or spec_path.parent.name
    mesh_path = spec_path.parent / spec.mesh
    V, F = read_mesh(mesh_path, f"part {name} mesh")
    point = np.array(spec.target.point_mm)
    normal = np.array(spec.target.normal)
    check_unit_vector(normal, f"part {name} target normal", tol=1e-3)
    normal = normal / np.linalg.norm(normal)
    scene = raycasting_scene((V, F))
    query = o3d.core.Tensor(np.array([point, point + 1.0 * normal], dtype=np.float32))
    dist = scene.compute_distance(query).numpy()
    if dist[0] > TARGET_TOLERANCE_MM:
        raise ValueError(
            f"part {name}: the target lies {dist[0]:.2f} mm from the surface "
            f"(at most {TARGET_TOLERANCE_MM} mm)"
        )
    if scene.compute_occupancy(query[1:]).numpy()[0] > 0.5:
        raise ValueError(f"part {name}: the target normal points into the part, not outward")
    image_x = None
    if spec.target.image_x_axis is not None:
        image_x = np.array(spec.target.image_x_axis)
        if np.linalg.norm(np.cross(image_x, normal)) < 1e-6:
            raise ValueError(f"part {name}: target.image_x_axis is parallel to the normal")
    part = Part(
        name=name,
        description=spec.description,
        mesh_path=mesh_path,
        vertices=V,
        triangles=F,
        target_in_model=point,
        normal_in_model=normal,
        standoff_mm=float(spec.target.standoff_mm),
        rest=spec.placement.rest,
        yaw_range_deg=spec.placement.yaw_deg,
        mark=None if spec.mark is None else spec.mark.model_dump(),
        spec=raw,
        image_x_in_model=image_x,
    )
    part.stable_poses()  # a part that cannot rest as specified is a bad spec
    return part
