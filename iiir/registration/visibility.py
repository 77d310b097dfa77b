"""What of the model a scanner should see at a pose, and what it should not see through."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from iiir.frames import apply_transform, invert_transform, perpendicular
from iiir.registration.model import Model
from iiir.registration.steps import to_cloud, views_array

#: Surfaces steeper than this to the viewing ray return nothing (deg).
MAX_INCIDENCE_DEG = 80.0


def visible_samples(
    model: Model, model2scanner: np.ndarray, viewpoint, spacing_mm: float = 2.0
) -> tuple[np.ndarray, np.ndarray | None]:
    """Model surface samples (in S) that the scanner should see at this pose, with their
    normals (in S).

    A sample is visible when, from every viewpoint (both cameras of a stereo
    scanner), its surface faces the camera (incidence below
    ``MAX_INCIDENCE_DEG``) and nothing of the model lies in front of it (ray
    cast on the mesh; Open3D's hidden-point removal for a cloud model).
    """
    pts, nrm = model.coverage_samples(spacing_mm)
    keep = np.ones(len(pts), bool)
    tol = 0.5 * spacing_mm
    for view in views_array(viewpoint):
        view_in_model = apply_transform(invert_transform(model2scanner), view[None])[0]
        ray = pts - view_in_model
        dist = np.linalg.norm(ray, axis=1)
        ray /= dist[:, None]
        keep &= -np.einsum("ij,ij->i", nrm, ray) > np.cos(np.radians(MAX_INCIDENCE_DEG))
        if not keep.any():
            break
        sub = np.flatnonzero(keep)
        sc = model.scene()
        if sc is not None:
            rays = np.hstack([np.broadcast_to(view_in_model, (len(sub), 3)), ray[sub]])
            t = sc.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
            keep[sub[t < dist[sub] - tol]] = False
        else:
            _, idx = to_cloud(pts[sub]).hidden_point_removal(view_in_model, 100.0 * model.scale_mm)
            seen = np.zeros(len(sub), bool)
            seen[np.asarray(idx, dtype=int)] = True
            keep[sub[~seen]] = False
    R = model2scanner[:3, :3]
    return apply_transform(model2scanner, pts[keep]), nrm[keep] @ R.T


def seen_through(
    model: Model,
    model2scanner: np.ndarray,
    scan_points: np.ndarray,
    viewpoint,
    gate: float,
    edge_mm: float = 0.0,
    floor: float = 0.0,
) -> np.ndarray:
    """Scan points that the posed model would hide: the ray from the scanner to the point meets
    the model well before it (a free-space violation). Mesh models only (all False for a
    cloud model).

    ``gate`` is a bound on the points' residuals across the surface; a range scanner's
    noise lies along its rays, and across a surface seen at incidence theta it shrinks by
    cos(theta). So "well before" is ``gate`` over the RMS cosine of the rays' incidences at
    the model (at most ``1 / MIN_RAY_COSINE`` times ``gate``), and at least ``floor``: a
    noisy scan's points on an oblique face lie behind it along their rays by more than the
    gate across it.

    With ``edge_mm``, a point whose ray meets the model within ``edge_mm`` of one of the
    posed model's depth edges (a ray that far to the side misses the model or meets it more
    than that margin along the rays nearer or farther) is not counted: a depth camera's
    pixels there mix the two depths (flying pixels), which puts them behind the front
    surface."""
    hidden, t, rays, gate = _hidden(model, model2scanner, scan_points, viewpoint, gate, floor)
    if edge_mm > 0 and hidden.any():
        idx = np.flatnonzero(hidden)
        origin, d = rays[idx, :3], rays[idx, 3:]
        front = origin + d * t[idx, None]
        u = perpendicular(d)
        v = np.cross(d, u)
        edge = np.zeros(len(idx), bool)
        sc = model.scene()
        for side in (u, -u, v, -v):
            aim = front + edge_mm * side - origin
            near = np.linalg.norm(aim, axis=1)
            cast = np.hstack([origin, aim / near[:, None]]).astype(np.float32)
            t2 = sc.cast_rays(o3d.core.Tensor(cast))["t_hit"].numpy()
            edge |= ~np.isfinite(t2) | (np.abs(t2 - near) > gate)
        hidden[idx[edge]] = False
    return hidden


def inside(model: Model, model2scanner: np.ndarray, scan_points: np.ndarray) -> np.ndarray:
    """Scan points inside the posed model's solid (a scanner cannot see there). Closed mesh
    models only (all False for a cloud model)."""
    sc = model.scene()
    if sc is None:
        return np.zeros(len(scan_points), bool)
    p = apply_transform(invert_transform(model2scanner), scan_points)
    occ = sc.compute_occupancy(o3d.core.Tensor(p.astype(np.float32))).numpy()
    return occ > 0.5


#: The least RMS cosine of the rays' incidences that :func:`seen_through` divides its gate by.
MIN_RAY_COSINE = 0.3


def _hidden(model, model2scanner, scan_points, viewpoint, gate, floor):
    """(hidden, the distance to the model's first hit, the rays, the margin along the rays)
    along the rays from the viewpoint to the scan points, in the model frame."""
    sc = model.scene()
    if sc is None:
        return np.zeros(len(scan_points), bool), None, None, gate
    view = views_array(viewpoint).mean(axis=0)
    to_model = invert_transform(model2scanner)
    origin = apply_transform(to_model, view[None])[0]
    p = apply_transform(to_model, scan_points)
    ray = p - origin
    dist = np.linalg.norm(ray, axis=1)
    rays = np.hstack([np.broadcast_to(origin, p.shape), ray / dist[:, None]])
    hit = sc.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
    t = hit["t_hit"].numpy()
    met = np.isfinite(t)
    if met.any():
        cos = np.einsum("ij,ij->i", hit["primitive_normals"].numpy()[met], rays[met, 3:])
        gate = gate / max(float(np.sqrt(np.mean(cos**2))), MIN_RAY_COSINE)
    gate = max(gate, floor)
    return met & (t < dist - gate), t, rays, gate
