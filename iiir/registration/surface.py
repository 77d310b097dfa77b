"""Refinement against the model's exact surface: ray residuals, and the outline where the
surfaces leave the pose free.

A range scanner's noise lies mostly along its viewing rays, and a ray meets
the face it really saw: each scan point's residual is its depth along its own
ray minus the depth at which that ray meets the posed mesh (Open3D's
``RaycastingScene``). See :func:`refine_surface`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from iiir.frames import apply_transform, cross, invert_transform, make_transform
from iiir.registration.model import Model
from iiir.registration.steps import subsample, views_array
from iiir.registration.visibility import MAX_INCIDENCE_DEG

_MAX_INCIDENCE_COS = float(np.cos(np.radians(MAX_INCIDENCE_DEG)))

#: A pose direction is left to the outline when the surfaces' information along it is
#: below this share of the best-determined direction's.
WEAK_EIGEN = 0.02
#: The surface fit has converged when a step moves the model by less than this share of the
#: noise std (its own estimate): far below what the noise lets the pose be known to.
CONVERGED_SHARE = 0.005
#: The first fit, which the outline or the final fit takes over, stops at this share.
LOOSE_SHARE = 0.05
#: A first fit that may give up (see :func:`refine_surface`) is judged after this many
#: iterations.
GIVE_UP_AFTER = 3


class SurfaceObjective:
    """The exact-surface objective of :func:`refine_surface` for one scan and model.

    The perturbation is a rotation vector w about the model's centroid c (in
    S) and a translation v: x -> c + exp([w]_x)(x - c) + v.
    """

    def __init__(self, model, scan_points, viewpoint):
        viewpoint = views_array(viewpoint).mean(axis=0)  # rays from the scanner's centre
        self.model, self.points, self.viewpoint = model, scan_points, viewpoint
        ray = scan_points - viewpoint
        self.t_obs = np.linalg.norm(ray, axis=1)
        self.dirs = ray / self.t_obs[:, None]
        self._last: tuple[bytes, tuple] | None = None

    def linearise(self, T: np.ndarray):
        """(H, g, sigma) at pose T: the normal matrix and gradient over (w [rad], v [mm]),
        and the noise std estimated robustly from the ray residuals (the last pose's kept)."""
        key = np.asarray(T, dtype=float).tobytes()
        if self._last is None or self._last[0] != key:
            self._last = (key, self._linearise(T))
        return self._last[1]

    def _linearise(self, T: np.ndarray):
        model, R, t = self.model, T[:3, :3], T[:3, 3]
        centre = R @ model.centroid + t
        rays = np.empty((len(self.dirs), 6), np.float32)  # from the viewpoint, in the model frame
        rays[:, :3] = R.T @ (self.viewpoint - t)
        rays[:, 3:] = self.dirs @ R
        hit = model.scene().cast_rays(o3d.core.Tensor.from_numpy(rays))
        t_mod = hit["t_hit"].numpy()
        n = hit["primitive_normals"].numpy() @ R.T
        cos_in = np.einsum("ij,ij->i", n, self.dirs)
        seen = np.flatnonzero(np.isfinite(t_mod) & (cos_in < -_MAX_INCIDENCE_COS))
        if not len(seen):
            return np.zeros((6, 6)), np.zeros(6), 1.0
        r = self.t_obs[seen] - t_mod[seen]
        sigma = max(1.4826 * float(np.median(np.abs(r))), 1e-4 * model.scale_mm)
        inl = np.abs(r) < 3 * sigma
        idx, r = seen[inl], r[inl]
        w = (1 - (r / (3 * sigma)) ** 2) ** 2 / sigma**2
        n = n[idx]
        a = self.viewpoint - centre + self.dirs[idx] * t_mod[idx, None]  # hit point - centre
        J = np.empty((len(idx), 6))
        J[:, :3] = cross(n, a)  # -(a x n)
        J[:, 3:] = -n
        J /= cos_in[idx, None]
        Jw = J * w[:, None]
        return Jw.T @ J, Jw.T @ r, sigma

    def weak_directions(self, H: np.ndarray) -> int:
        """How many pose directions the visible surfaces leave (nearly) free
        (:func:`pose_directions`)."""
        return int(np.sum(~pose_directions(H, self.model.scale_mm)[3]))


def apply_step(xi: np.ndarray, T: np.ndarray, centre_in_model: np.ndarray) -> np.ndarray:
    """The pose after the perturbation (w, v) about the model centroid (see SurfaceObjective)."""
    c = apply_transform(T, centre_in_model[None])[0]
    R = Rotation.from_rotvec(xi[:3]).as_matrix()
    return make_transform(R, c + xi[3:] - R @ c) @ T


def pose_directions(H: np.ndarray, scale: float):
    """The pose directions of an information matrix over (w [rad], v [mm]), rotations scaled
    to displacements at half the model's size: (Di, vals, vecs, strong), where Di is the
    scaling, vals and vecs the eigenpairs of Di H Di, and ``strong`` marks those the data
    determine (at least ``WEAK_EIGEN`` of the largest); the others are (nearly) free."""
    Di = np.diag([2.0 / scale] * 3 + [1.0] * 3)
    vals, vecs = np.linalg.eigh(Di @ H @ Di)
    return Di, vals, vecs, vals >= WEAK_EIGEN * max(vals.max(), 1e-300)


def _solve(H: np.ndarray, g: np.ndarray, scale: float) -> np.ndarray:
    """Gauss-Newton step in the directions the data determine; the (nearly) free ones
    (:func:`pose_directions`) stay put: noise would only push the pose along them."""
    Di, vals, vecs, strong = pose_directions(H, scale)
    V = vecs[:, strong]
    return -Di @ V @ ((V.T @ (Di @ g)) / vals[strong])


def _moved(xi: np.ndarray, scale: float) -> float:
    """How far a step (w, v) moves the model: the rotation at half the model's size."""
    return float(np.linalg.norm(xi[:3]) * scale / 2 + np.linalg.norm(xi[3:]))


def _outline_fit(model, scan_points, T, H, gate_mm, moved_mm, iterations=15, max_points=1500):
    """Fix the directions the surfaces leave free from the outline: Gauss-Newton on the scan
    points' distances to the whole mesh, in those directions only.

    Where a part's visible faces are all flat and parallel (a top seen from
    above), only their outline fixes the pose in their plane, and the ray
    residuals say nothing of it. A scan point's distance to the mesh (Open3D's
    ``compute_closest_points``) does: over a face it is the distance along
    the face's normal, which holds nothing in the free directions, and where
    the scan reaches past the face's edge it is the distance to the side face
    or the edge, which pulls the model under the scan. The points past the
    outline are few and lie beyond the noise, so they are weighted by a Tukey
    loss at the gate, not at the noise. Damped Gauss-Newton steps in the free
    directions (``H``'s weak eigenvectors), until a step moves the model by
    less than ``moved_mm``.
    """
    pts = subsample(scan_points, max_points)
    Di, _, vecs, strong = pose_directions(H, model.scale_mm)
    V = Di @ vecs[:, ~strong]  # the free directions, in (w, v)
    damping = _Damping()
    scene = model.scene()
    for _ in range(iterations):
        q = apply_transform(invert_transform(T), pts)
        near = scene.compute_closest_points(o3d.core.Tensor(q.astype(np.float32)))["points"]
        on_model = apply_transform(T, near.numpy().astype(float))
        r = pts - on_model
        d = np.linalg.norm(r, axis=1)
        ok = (d < gate_mm) & (d > 1e-9 * model.scale_mm)
        if ok.sum() < 10:
            break
        d, u, x = d[ok], r[ok] / d[ok, None], on_model[ok]
        centre = apply_transform(T, model.centroid[None])[0]
        J = np.hstack([cross(x - centre, u), u]) @ V  # d(u . motion of x) / d(step)
        w = (1 - (d / gate_mm) ** 2) ** 2  # Tukey at the gate: the outline's points are few
        Hk = (J * w[:, None]).T @ J
        step = np.linalg.solve(Hk + 1e-9 * np.trace(Hk) * np.eye(len(Hk)), (J * w[:, None]).T @ d)
        xi = damping(V @ step)
        T = apply_step(xi, T, model.centroid)
        if _moved(xi, model.scale_mm) < moved_mm:
            break
    return T


class _Damping:
    """Halves the steps of an iteration each time a step turns back on the last one.

    Reweighted Gauss-Newton (Tukey weights, points entering and leaving the
    gate or the mesh's shadow) can fall into a cycle that steps back and forth
    between two poses without converging; halving a reversing step lands
    between them and lets the steps shrink."""

    def __init__(self):
        self.factor, self.last = 1.0, None

    def __call__(self, xi: np.ndarray) -> np.ndarray:
        if self.last is not None and xi @ self.last < -0.5 * np.linalg.norm(xi) * np.linalg.norm(
            self.last
        ):
            self.factor *= 0.5
        self.last = xi = self.factor * xi
        return xi


def refine_surface(
    model: Model,
    scan_points: np.ndarray,
    model2scanner: np.ndarray,
    viewpoint: np.ndarray | None = None,
    iterations: int = 15,
    outline: bool = True,
    max_points: int = 3000,
    seed: int = 0,
    go_on: Callable[[np.ndarray], bool] | None = None,
    converged_share: float = CONVERGED_SHARE,
    give_up_mm: float | None = None,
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
    exist (``outline``), the scan's distances to the whole mesh fix them from
    the outline (:func:`_outline_fit`), and the surface fit is repeated. The
    scan is a random subset of ``max_points`` (no averaging across edges).

    The fits stop when a step moves the model by less than ``converged_share``
    of the noise; the first surface fit at ``LOOSE_SHARE`` (the outline or the
    final fit goes on from there). ``go_on``, when given, is asked with
    that first fit's pose whether to go on: a caller refining several
    hypotheses stops one that has reached a pose it already has. With
    ``give_up_mm`` too, ``go_on`` is asked as soon as the first fit's noise
    estimate is still above it after ``GIVE_UP_AFTER`` iterations: a hypothesis
    whose residuals are then still many times the scan's noise lies far from
    any pose that explains the scan, and the rest of its first fit would
    rarely bring it there.

    Returns (model2scanner, H): the refined pose and the 6x6 information
    matrix of the surface fit there (inverse covariance of the rotation
    vector [rad] about the model's centroid and the centroid's translation
    [mm], in S).
    """
    scan_points = subsample(scan_points, max_points, seed)
    objective = SurfaceObjective(model, scan_points, viewpoint)

    def surface_fit(T, share, give_up=None):
        damping = _Damping()
        for k in range(iterations):
            H, g, sigma = objective.linearise(T)
            if give_up is not None and k >= GIVE_UP_AFTER and sigma > give_up:
                break
            xi = damping(_solve(H, g, model.scale_mm))
            T = apply_step(xi, T, model.centroid)
            if _moved(xi, model.scale_mm) < share * sigma:
                break  # the model moved by a negligible share of the noise
        return T

    give_up = give_up_mm if go_on is not None else None
    T = surface_fit(np.array(model2scanner, dtype=float), LOOSE_SHARE, give_up)
    H, _, sigma = objective.linearise(T)
    if go_on is not None and not go_on(T):
        return T, H
    if outline and objective.weak_directions(H):
        gate = 3.0 * sigma + 2.0 * model.spacing_mm
        T = _outline_fit(model, scan_points, T, H, gate, converged_share * sigma)
    T = surface_fit(T, converged_share)
    H, _, _ = objective.linearise(T)
    return T, H
