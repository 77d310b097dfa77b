"""The model's own symmetries, found by registering the model to itself.

A pose that differs from another only by a symmetry of the part is the same
answer: a scan cannot tell them apart, and nothing about the part tells them
apart either. :func:`model_symmetries` finds the rotations that map the
model's surface onto itself:

1. candidate axes through the surface's centroid (every symmetry keeps it
   fixed): the principal axes of the surface, the model's own frame axes (a
   CAD model is usually drawn along its symmetry axes) and, when two
   principal moments are equal, directions in their plane every 7.5 deg;
2. candidate turns of 360/n deg about each axis, n = 2 to 12;
3. each candidate is refined by ICP of the model onto itself (Open3D) and
   kept when the model's samples then lie on its surface: the 99.5th
   percentile of their distance below ``SYMMETRY_TOL`` of the model's size
   (exact distances on a mesh), which a boss or notch of a few tenths of a
   percent of the size already breaks;
4. an axis whose turns by two unrelated angles both pass is a continuous
   symmetry (a surface of revolution).

The group is closed under composition. :func:`canonical` chooses, among the
poses equivalent under it, the one whose inspection target faces the scanner
most (else the one whose rotation is nearest the identity).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from iiir.frames import make_transform
from iiir.registration.model import Model

reg = o3d.pipelines.registration

#: A turn is a symmetry when the turned model's samples lie within this share of its size of
#: its own surface (99.5th percentile).
SYMMETRY_TOL = 0.003
#: Two principal moments within this relative difference are equal (an axis of n-fold turns).
EQUAL_MOMENTS = 0.03
ORDERS = (2, 3, 4, 5, 6, 8, 10, 12)
#: Unrelated angles that test a continuous symmetry (deg).
CONTINUOUS_TEST_DEG = (37.0, 143.0)


@dataclass(frozen=True)
class Symmetries:
    """The model's symmetry group: its non-identity turns (model frame) and continuous axes."""

    turns: list[np.ndarray] = field(default_factory=list)  # 4x4 model2model, not the identity
    continuous_axes: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    tolerance_mm: float = 0.0

    @property
    def any(self) -> bool:
        return bool(self.turns or self.continuous_axes)

    def to_dict(self) -> dict:
        def describe(T):
            rv = Rotation.from_matrix(T[:3, :3]).as_rotvec()
            angle = float(np.degrees(np.linalg.norm(rv)))
            axis = rv / np.linalg.norm(rv) if angle > 0 else np.zeros(3)
            return {"axis": axis, "angle_deg": angle, "model2model": T}

        return {
            "turns": [describe(T) for T in self.turns],
            "continuous": [{"axis": a, "point_mm": p} for a, p in self.continuous_axes],
            "tolerance_mm": self.tolerance_mm,
        }

    def equivalents(self, model2scanner: np.ndarray, continuous_step_deg: float = 5.0):
        """The poses equivalent to this one: itself first, then composed with each turn (and,
        about a continuous axis, with turns every ``continuous_step_deg``)."""
        discrete = [np.eye(4)] + list(self.turns)
        spins = [np.eye(4)]
        for axis, point in self.continuous_axes:
            spins += [
                _turn_about(axis, point, a)
                for a in np.arange(continuous_step_deg, 360.0, continuous_step_deg)
            ]
        return [model2scanner @ S @ C for S in discrete for C in spins]


def _turn_about(axis: np.ndarray, point: np.ndarray, angle_deg: float) -> np.ndarray:
    R = Rotation.from_rotvec(np.radians(angle_deg) * np.asarray(axis, float)).as_matrix()
    return make_transform(R, point - R @ point)


def _surface_moments(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area centroid, principal moments and axes of the surface (exact for a mesh)."""
    if model.mesh is not None:
        V, F = model.mesh
        a, b, c = (V[F[:, i]] for i in range(3))
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        centroid = (area[:, None] * (a + b + c) / 3).sum(axis=0) / area.sum()
        # second moments of each triangle about the centroid (exact for a uniform triangle)
        A, B, C = a - centroid, b - centroid, c - centroid
        S = A + B + C
        M = (
            np.einsum("n,ni,nj->ij", area, S, S)
            + np.einsum("n,ni,nj->ij", area, A, A)
            + np.einsum("n,ni,nj->ij", area, B, B)
            + np.einsum("n,ni,nj->ij", area, C, C)
        ) / (12.0 * area.sum())
    else:
        centroid = model.points.mean(axis=0)
        X = model.points - centroid
        M = X.T @ X / len(X)
    vals, vecs = np.linalg.eigh(M)
    return centroid, vals, vecs.T


def _fit(model: Model, T: np.ndarray, pts: np.ndarray, target) -> tuple[np.ndarray, float]:
    """Refine a self-map by ICP of the model's samples onto themselves; its 99.5th-percentile
    distance to the surface."""
    res = reg.registration_icp(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)),
        target,
        0.02 * model.scale_mm,
        T,
        reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(1e-9, 1e-9, 30),
    )
    T = _settled(np.asarray(res.transformation), model.scale_mm)
    d = model.distance(pts @ T[:3, :3].T + T[:3, 3])
    return T, float(np.percentile(d, 99.5))


#: A refined self-map is rounded to this share of the model's size (its rotation matrix's
#: entries to as many units).
SETTLE_SHARE = 1e-9


def _settled(T: np.ndarray, scale: float) -> np.ndarray:
    """The self-map with its rotation's entries and its translation rounded to
    ``SETTLE_SHARE`` (of the model's size), the rotation then made orthonormal again (the
    nearest rotation, by SVD): Open3D's ICP adds up its sums over threads in an order that
    varies, so the same model's refined turns differed in their last digits from one process
    to the next, and with them the canonical pose. Rounded, they agree (far below anything
    a symmetry's tolerance or a pose's accuracy can see). The entries, not a rotation vector:
    a half turn's rotation vector flips its sign with the last digits."""
    U, _, Vt = np.linalg.svd(np.round(T[:3, :3] / SETTLE_SHARE) * SETTLE_SHARE)
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    t = np.round(T[:3, 3] / (SETTLE_SHARE * scale)) * (SETTLE_SHARE * scale)
    return make_transform(R, t)


def _error(model: Model, T: np.ndarray, pts: np.ndarray) -> float:
    return float(np.percentile(model.distance(pts @ T[:3, :3].T + T[:3, 3]), 99.5))


#: The symmetry search bounds the distances from below only for meshes whose edges are all
#: shorter than this share of the model's size (:func:`_error_unless_above`).
FLOOR_EDGE_SHARE = 0.05


def _error_unless_above(model: Model, T: np.ndarray, pts: np.ndarray, level: float) -> float:
    """:func:`_error`, or a lower bound of it where that bound already exceeds ``level`` (so
    it compares with the level as the error would): the 99.5th percentile of
    :meth:`~iiir.registration.model.Model.distance_floor` (a percentile cannot fall when
    every value rises). A turned model lies far off its surface, where the exact distances
    to a fine mesh cost the most: on the real bunny's 16,000 triangles the symmetry search
    took 0.25 s with exact distances only and 0.08 s with the bound. Only for
    meshes whose edges are all shorter than ``FLOOR_EDGE_SHARE`` of the model's size: a CAD
    mesh's long triangles leave the bound below zero, where it decides nothing."""
    if model.mesh is not None and model.longest_edge() <= FLOOR_EDGE_SHARE * model.scale_mm:
        moved = pts @ T[:3, :3].T + T[:3, 3]
        floor = float(np.percentile(model.distance_floor(moved), 99.5))
        if floor > level:
            return floor
    return _error(model, T, pts)


def model_symmetries(model: Model) -> Symmetries:
    """The model's symmetries (cached on the model); see the module docstring."""
    cache = model.cache()
    if "symmetries" in cache:
        return cache["symmetries"]
    tol = SYMMETRY_TOL * model.scale_mm
    if model.mesh is None:
        tol = max(tol, 1.5 * model.spacing_mm)  # distances to samples, not to a surface
    pts, nrm = model.coverage_samples(model.scale_mm / 60.0)
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model.points))
    target.normals = o3d.utility.Vector3dVector(model.normals)
    centroid, moments, axes = _surface_moments(model)
    candidates = [*axes, *np.eye(3)]
    n_main = len(candidates)
    scale = max(moments.max(), 1e-300)
    pairs = [(i, j) for i in range(3) for j in range(i + 1, 3)]
    for i, j in pairs:
        if abs(moments[i] - moments[j]) <= EQUAL_MOMENTS * scale:
            for a in np.radians(np.arange(0.0, 180.0, 7.5)):
                candidates.append(np.cos(a) * axes[i] + np.sin(a) * axes[j])
    unique_axes: list[tuple[np.ndarray, tuple[int, ...]]] = []
    for k, a in enumerate(candidates):
        a = a / np.linalg.norm(a)
        if all(abs(a @ b) < 0.9995 for b, _ in unique_axes):
            # an axis in the plane of equal moments can only be a two-fold one
            unique_axes.append((a, ORDERS if k < n_main else (2,)))
    quick = pts[:: max(1, len(pts) // 500)]
    found: list[np.ndarray] = []
    continuous: list[tuple[np.ndarray, np.ndarray]] = []
    for axis, orders in unique_axes:
        if any(abs(axis @ a) > 0.999 for a, _ in continuous):
            continue
        if continuous and any(abs(_axis_of(T) @ continuous[0][0]) < 0.99 for T in found):
            break  # about a continuous axis, one half turn across it stands for all
        if len(orders) > 1:
            tests = [_turn_about(axis, centroid, a) for a in CONTINUOUS_TEST_DEG]
            if all(_error_unless_above(model, T, quick, 2 * tol) < 2 * tol for T in tests) and all(
                _error(model, T, pts) < tol for T in tests
            ):
                continuous.append((axis, centroid))
                continue
        for n in orders:
            T0 = _turn_about(axis, centroid, 360.0 / n)
            if _error_unless_above(model, T0, quick, 4 * tol) > 4 * tol:
                continue  # clearly not a symmetry: no need to refine
            T, err = _fit(model, T0, pts, target)
            if err < tol:
                found.append(T)
    if continuous:
        # about a continuous axis every turn is a symmetry; of the half turns across it, one
        # stands for all (the others are it composed with a turn about the axis)
        axis = continuous[0][0]
        found = [T for T in found if abs(_axis_of(T) @ axis) < 0.99][:1]
    group = _close(found, pts, model, tol)
    sym = Symmetries(group, continuous, tol)
    cache["symmetries"] = sym
    return sym


def _axis_of(T: np.ndarray) -> np.ndarray:
    rv = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    return rv / max(np.linalg.norm(rv), 1e-12)


def _same(A: np.ndarray, B: np.ndarray, pts: np.ndarray, tol: float) -> bool:
    diff = (pts @ A[:3, :3].T + A[:3, 3]) - (pts @ B[:3, :3].T + B[:3, 3])
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1)))) < tol


def _close(turns: list[np.ndarray], pts: np.ndarray, model: Model, tol: float) -> list[np.ndarray]:
    """The group generated by the turns (without the identity), each element once."""
    sub = pts[:: max(1, len(pts) // 300)]
    same_tol = max(2 * tol, 0.01 * model.scale_mm)
    group: list[np.ndarray] = [np.eye(4)]
    frontier = list(turns)
    while frontier and len(group) < 120:
        T = frontier.pop()
        if any(_same(T, G, sub, same_tol) for G in group):
            continue
        group.append(T)
        frontier += [T @ G for G in group] + [G @ T for G in group]
    return group[1:]


def canonical(
    model: Model,
    model2scanner: np.ndarray,
    symmetries: Symmetries,
    viewpoint: np.ndarray | None = None,
) -> np.ndarray:
    """One pose for all the poses equivalent under the model's symmetries.

    For a part with an inspection target, the equivalent pose whose target
    faces the scanner (``viewpoint``) most: the part is the same either way,
    and that is the target the camera can be sent to. Otherwise, and among
    equally good ones, the pose whose rotation is nearest the identity.
    """
    if not symmetries.any:
        return model2scanner
    options = symmetries.equivalents(model2scanner, continuous_step_deg=1.0)
    angles = np.array([np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1, 1)) for T in options])
    key = np.round(angles, 6)
    part = model.part
    if part is not None and viewpoint is not None:
        v = np.asarray(viewpoint, dtype=float).reshape(-1, 3).mean(axis=0)
        facing = []
        for T in options:
            p = T[:3, :3] @ part.target_in_model + T[:3, 3]
            n = T[:3, :3] @ part.normal_in_model
            u = v - p
            facing.append(float(n @ u / max(np.linalg.norm(u), 1e-12)))
        # facing first (rounded, so that equal views tie), then the smallest rotation
        order = np.lexsort((key, -np.round(facing, 3)))
        return options[int(order[0])]
    return options[int(np.argmin(key))]
