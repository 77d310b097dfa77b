"""Global pose search without features: the model seen from every side, scored on distance fields.

A scan is one view of the part. For a sphere of view directions the model's
visible surface is computed once (:func:`model_views`); a hypothesis turns a
view direction onto the scan's viewing axis, rolls it about that axis, and
puts the visible surface's centre on the scan's centre. Every hypothesis
(about 200 views x 36 rolls) is scored by a truncated two-way residual on
precomputed distance grids: sparse scan points against the model's distance
field, and the view's visible samples against the scan's. The best
hypotheses are then aligned together by a batched Gauss-Newton on the
model's distance field (:func:`align_batch`), rescored, and the distinct best
ones handed to the fine stages.

The belt prior uses the same machinery with the part resting on the belt:
hypotheses are a stable face and a yaw, and the alignment moves only x, y
and yaw in the belt's plane.

Unlike feature matching (FPFH), the search does not need the scan's local
geometry to be distinctive or clean, so noisy, partial and low-resolution
depth-camera views register as well as dense ones; and because it is
exhaustive, rival poses of a (near-)symmetric part are found, not missed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.ndimage import distance_transform_edt, map_coordinates
from scipy.spatial.transform import Rotation

from iiir.frames import (
    apply_transform,
    cross,
    invert_transform,
    make_transform,
    perpendicular,
    skew,
)
from iiir.registration.model import Model

#: View directions of the global search and rolls about the scan's viewing axis.
N_VIEWS, N_ROLLS = 150, 30
#: Surfaces steeper than this to the view do not count as visible (deg).
VIEW_INCIDENCE_DEG = 75.0
#: Scan points and visible model samples per hypothesis in the sweep.
SWEEP_SCAN_POINTS, SWEEP_MODEL_POINTS = 100, 50
#: The sweep first screens every hypothesis on this many of those scan and model points and
#: scores only this best share of them on all.
SCREEN_POINTS, SCREEN_KEEP = (30, 15), 0.1
#: Hypotheses aligned by the batched Gauss-Newton after the sweep.
ALIGN_BATCH = 48
#: How far the model's distance grid reaches beyond the model (voxels), and the gates of
#: the alignment's iterations (voxels): wide first, to pull in hypotheses whose centre
#: was put off by a partial view, then narrow.
GRID_MARGIN = 6.0
#: The model's distance grid is first sampled on every this many of its samples along each
#: axis, to find the samples beyond its margin (:meth:`DistanceGrid.of_model`).
BAND_STRIDE = 3
ALIGN_GATES = (5.0, 4.0, 3.0, 2.5, 2.0, 2.0, 2.0, 2.0)
#: The alignment's damping counts a translation of this share of the model's size as much
#: as a turn of one radian.
DAMPING_SHARE = 1.0 / 150.0
#: The belt prior aligns fewer hypotheses (three free directions, a good start from the
#: scan's footprint), in fewer iterations.
BELT_ALIGN_BATCH, BELT_ALIGN_GATES = 24, (3.0, 2.0, 2.0, 2.0, 2.0)


def fibonacci_sphere(n: int) -> np.ndarray:
    """n nearly uniform unit directions (the golden-angle spiral)."""
    i = np.arange(n) + 0.5
    polar = np.arccos(1 - 2 * i / n)
    azim = np.pi * (1 + 5**0.5) * i
    return np.stack(
        [np.cos(azim) * np.sin(polar), np.sin(azim) * np.sin(polar), np.cos(polar)], axis=1
    )


@dataclass(frozen=True)
class DistanceGrid:
    """An unsigned distance field sampled on a regular grid (trilinear between samples)."""

    lo: np.ndarray
    res: float
    D: np.ndarray
    cap: float  # distances are capped here (and outside the grid)

    @classmethod
    def of_model(cls, model: Model, res: float, margin: float) -> DistanceGrid:
        """The model's distances, capped at ``margin``: exact where they are below it.

         Only the samples near the surface are queried: the distance is first taken on every
         ``BAND_STRIDE``-th sample along each axis, and a sample whose nearest such one lies
         farther beyond the margin than the two lie apart (the distance changes no faster
         than the point) takes the cap without a query, as its own distance would give it.
         On the real bunny's 16,000 triangles about half the samples lie beyond the margin,
         where the queries cost the most, and the grid took 0.18 s instead of 0.37 s
        ; the grid is the same to the last bit."""
        lo = model.points.min(axis=0) - margin
        hi = model.points.max(axis=0) + margin
        axes = [np.arange(lo[i], hi[i] + res, res) for i in range(3)]
        shape = [len(a) for a in axes]
        coarse = [a[::BAND_STRIDE] for a in axes]
        C = np.stack(np.meshgrid(*coarse, indexing="ij"), axis=-1).reshape(-1, 3)
        Dc = model.distance(C).reshape([len(a) for a in coarse])
        # per axis, each sample's nearest coarse sample and the offset to it
        near = [
            np.minimum(np.rint(np.arange(len(a)) / BAND_STRIDE).astype(int), len(c) - 1)
            for a, c in zip(axes, coarse, strict=True)
        ]
        off = [a - c[k] for a, c, k in zip(axes, coarse, near, strict=True)]
        apart = np.sqrt(
            off[0][:, None, None] ** 2 + off[1][None, :, None] ** 2 + off[2][None, None, :] ** 2
        )
        # a hair above the margin: the queries' distances are single precision
        beyond = Dc[np.ix_(*near)] - apart > margin * (1.0 + 1e-5)
        d = np.full(shape, margin)
        ask = np.nonzero(~beyond)
        G = np.stack([axes[i][ask[i]] for i in range(3)], axis=1)
        d[ask] = np.minimum(model.distance(G), margin)
        return cls(lo, res, d.astype(np.float32), margin)

    @classmethod
    def of_points(cls, points: np.ndarray, res: float, margin: float) -> DistanceGrid:
        """The distance to the nearest point, to within half a cell (Euclidean distance
        transform of the occupied cells, SciPy)."""
        lo = points.min(axis=0) - margin
        shape = np.floor((points.max(axis=0) + margin - lo) / res).astype(int) + 1
        occupied = np.ones(shape, bool)
        idx = np.floor((points - lo) / res + 0.5).astype(int)
        occupied[tuple(np.clip(idx, 0, shape - 1).T)] = False
        D = distance_transform_edt(occupied) * res
        return cls(lo, res, np.minimum(D, margin).astype(np.float32), margin)

    def nearest(self, p: np.ndarray) -> np.ndarray:
        """Distances at the nearest grid sample (fast; within half a cell's diagonal). Points
        outside the grid take the border's value, which is the cap (the grid reaches that
        far beyond its points)."""
        return self.at((p - self.lo) / self.res)

    def at(self, q: np.ndarray) -> np.ndarray:
        """:meth:`nearest` at points given in grid units, (p - lo) / res (overwritten)."""
        np.rint(q, out=q)
        np.clip(q, 0, np.array(self.D.shape) - 1, out=q)
        # the flat index as a float product: exact for whole numbers this small, and it took
        # less than half the time of an integer product or NumPy's ravel_multi_index
        flat = (q @ self._strides()).astype(np.intp)
        return self.D.ravel()[flat]

    def _strides(self) -> np.ndarray:
        """The flat index's step along each axis, as floats."""
        n = self.D.shape
        return np.array([n[1] * n[2], n[2], 1.0])

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """Trilinear distances."""
        q = ((p - self.lo) / self.res).reshape(-1, 3).T
        d = map_coordinates(self.D, q, order=1, mode="nearest")
        return d.reshape(p.shape[:-1])

    def _packed(self) -> np.ndarray:
        """The distances and their gradient, one row of four per grid sample (cached)."""
        if not hasattr(self, "_pack"):
            grads = np.gradient(self.D, self.res)
            pack = np.stack([self.D, *grads], axis=-1).reshape(-1, 4).astype(np.float32)
            object.__setattr__(self, "_pack", pack)
        return self._pack  # type: ignore[attr-defined]

    def value_and_gradient(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trilinear distances and gradients (one gather of the eight corners for both, in
        the grid's single precision)."""
        shape = np.array(self.D.shape)
        q = ((p.reshape(-1, 3) - self.lo) / self.res).clip(0, shape - 1.000001)
        i0 = q.astype(np.int64)  # floor: q is not negative
        f = (q - i0).astype(np.float32)
        pack = self._packed()
        strides = self._strides()
        base = (i0 @ strides).astype(np.int64)  # exact (see nearest)
        strides = strides.astype(np.int64)
        out = np.zeros((len(q), 4), np.float32)
        for dx, wx in ((0, 1 - f[:, 0]), (1, f[:, 0])):
            for dy, wy in ((0, 1 - f[:, 1]), (1, f[:, 1])):
                wxy = wx * wy
                for dz, wz in ((0, 1 - f[:, 2]), (1, f[:, 2])):
                    corner = base + (dx * strides[0] + dy * strides[1] + dz)
                    out += (wxy * wz)[:, None] * pack[corner]
        out = out.astype(float)
        return out[:, 0].reshape(p.shape[:-1]), out[:, 1:].reshape(p.shape)


def model_grid(model: Model, voxel: float) -> DistanceGrid:
    """The model's distance grid for the searches (cached on the model per voxel size)."""
    cache = model.cache()
    key = ("grid", round(voxel, 9))
    if key not in cache:
        cache[key] = DistanceGrid.of_model(model, 0.75 * voxel, GRID_MARGIN * voxel)
    return cache[key]


@dataclass(frozen=True)
class View:
    """The model seen from one direction: the visible samples and their centre (model frame)."""

    direction: np.ndarray  # unit, from the model toward the viewer
    samples: np.ndarray  # (n, 3) visible model samples
    centre: np.ndarray


def visible_from(
    model: Model, pts: np.ndarray, nrm: np.ndarray, directions: np.ndarray
) -> list[np.ndarray]:
    """Which samples a far viewer along each direction sees: facing it, and not hidden by the
    model (a mesh's rays from every direction cast in one batch: the 150 views of a library
    part took 31 ms so, against 40 ms direction by direction)."""
    cos = np.cos(np.radians(VIEW_INCIDENCE_DEG))
    facing = [np.flatnonzero(nrm @ v > cos) for v in directions]
    sc = model.scene()
    if sc is None:
        return [_in_front(model, pts, idx, v) for idx, v in zip(facing, directions, strict=True)]
    offset = 0.002 * model.scale_mm
    rays = np.concatenate(
        [
            np.hstack([pts[idx] + offset * v, np.broadcast_to(v, (len(idx), 3))])
            for idx, v in zip(facing, directions, strict=True)
        ]
    )
    t = sc.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
    free = np.split(~np.isfinite(t), np.cumsum([len(idx) for idx in facing])[:-1])
    return [idx[f] for idx, f in zip(facing, free, strict=True)]


def _in_front(model: Model, pts: np.ndarray, idx: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Of a cloud model's samples facing a far viewer along v, those in front: an
    orthographic z-buffer on a grid of ~2 sample spacings."""
    cell = 2.0 * model.spacing_mm
    a = perpendicular(v)
    b = np.cross(v, a)
    P = pts[idx]
    key = np.floor(np.stack([P @ a, P @ b], axis=1) / cell).astype(np.int64)
    depth = P @ v
    order = np.lexsort((-depth, key[:, 1], key[:, 0]))
    k = key[order]
    first = np.ones(len(order), bool)
    first[1:] = np.any(k[1:] != k[:-1], axis=1)
    top = np.maximum.accumulate(np.where(first, np.arange(len(order)), 0))
    front = depth[order][top]
    keep = depth[order] >= front - 2.0 * cell
    return idx[order[keep]]


def model_views(model: Model, spacing: float) -> list[View]:
    """The model seen from ``N_VIEWS`` directions (cached on the model)."""
    cache = model.cache()
    key = ("views", round(spacing, 9))
    if key not in cache:
        pts, nrm = model.coverage_samples(spacing)
        directions = fibonacci_sphere(N_VIEWS)
        cache[key] = [
            View(v, pts[idx], pts[idx].mean(axis=0))
            for v, idx in zip(directions, visible_from(model, pts, nrm, directions), strict=True)
            if len(idx) >= 5
        ]
    return cache[key]


def view_samples(model: Model, spacing: float, seed: int) -> np.ndarray:
    """(V, ``SWEEP_MODEL_POINTS``, 3): each of :func:`model_views`' views' samples drawn at
    random, view k's with seed + k (cached on the model: every scan of a sweep draws the same)."""
    cache = model.cache()
    key = ("view samples", round(spacing, 9), seed)
    if key not in cache:
        views = model_views(model, spacing)
        M = np.stack(
            [_take(v.samples, SWEEP_MODEL_POINTS, seed + k, True) for k, v in enumerate(views)]
        )
        M.setflags(write=False)
        cache[key] = M
    return cache[key]


def _turns(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, 3, 3): the smallest rotations taking the unit vectors a (n, 3) onto the unit vector
    b (Rodrigues); a half turn about an axis normal to a where a is opposite b."""
    K, c = skew(np.cross(a, b)), a @ b
    opposite = c < -1 + 1e-9
    R = np.eye(3) + K + K @ K / np.where(opposite, 1.0, 1.0 + c)[:, None, None]
    if opposite.any():
        R[opposite] = Rotation.from_rotvec(np.pi * perpendicular(a[opposite])).as_matrix()
    return R


def _take(points: np.ndarray, n: int, seed: int, exactly: bool = False) -> np.ndarray:
    """n of the points at random (all of them when fewer, or n drawn again if ``exactly``)."""
    if len(points) <= n and not exactly:
        return points
    rng = np.random.default_rng(seed)
    return points[rng.choice(len(points), n, replace=len(points) < n)]


def _two_way_cost(R, t, S, M_of, mgrid, sgrid, gate):
    """Truncated two-way mean squared residual of hypotheses (R, t): (K,)."""
    P = (S[None] - t[:, None]) @ R  # the scan in the model frame: R^T (s - t), as rows
    d = mgrid.nearest(P)
    cost = np.mean(np.minimum(d, gate) ** 2, axis=1)
    if M_of is not None:
        M = M_of @ np.transpose(R, (0, 2, 1)) + t[:, None]
        e = sgrid.nearest(M)
        cost = cost + np.mean(np.minimum(e, gate) ** 2, axis=1)
    return cost


def _sweep_screen(S0, rolls, T_v, centres, M_v, c_s, mgrid, sgrid, gate) -> np.ndarray:
    """:func:`_two_way_cost` of every (view, roll) hypothesis of :func:`sweep_views`, (V * R,)
    in its order, as two matrix products: hypothesis (v, r) turns the model by rolls[r] T_v
    and puts view v's centre c_v on the scan's centre c_s, so a scan point s lands in the
    model frame at (s - c_s) rolls[r] T_v + c_v and a model sample m in the scan frame at
    (m - c_v) T_v^T rolls[r]^T + c_s (as rows). Each product gives the grid's own units at
    once (the offsets as a fourth, homogeneous row). ``S0`` holds the scan points less c_s."""
    V, n_rolls, n = len(T_v), len(rolls), len(S0)
    Q = np.ones((n_rolls * n, 4))
    Q[:, :3] = np.einsum("nj,rjk->rnk", S0, rolls).reshape(-1, 3)
    to_grid = np.vstack([np.concatenate(T_v, axis=1), (centres - mgrid.lo).reshape(1, -1)])
    d = mgrid.at((Q @ (to_grid / mgrid.res)).reshape(-1, V, 3)).reshape(n_rolls, n, V)
    cost = np.mean(np.minimum(d, gate) ** 2, axis=1).T  # (V, R)
    W = np.ones((V * len(M_v[0]), 4))
    W[:, :3] = np.einsum("vmj,vkj->vmk", M_v - centres[:, None], T_v).reshape(-1, 3)
    rolls_t = np.concatenate(np.swapaxes(rolls, 1, 2), axis=1)
    to_grid = np.vstack([rolls_t, np.tile(c_s - sgrid.lo, n_rolls)])
    e = sgrid.at((W @ (to_grid / sgrid.res)).reshape(-1, n_rolls, 3)).reshape(V, -1, n_rolls)
    return (cost + np.mean(np.minimum(e, gate) ** 2, axis=1)).ravel()


def sweep_views(
    model: Model,
    scan: np.ndarray,
    view_axis: np.ndarray,
    voxel: float,
    seed: int = 0,
    sgrid: DistanceGrid | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Score every (view, roll) hypothesis; returns their rotations, translations and costs
    (infinite for those the screen left out).

    ``view_axis`` is the unit direction from the scan's centre toward the
    scanner, in the scan frame.
    """
    views = model_views(model, voxel)
    mgrid = model_grid(model, voxel)
    sgrid = sgrid or DistanceGrid.of_points(scan, 0.75 * voxel, 4.0 * voxel)
    c_s = scan.mean(axis=0)
    S = _take(scan, SWEEP_SCAN_POINTS, seed)
    angles = np.linspace(0.0, 2 * np.pi, N_ROLLS, endpoint=False)
    rolls = Rotation.from_rotvec(np.outer(angles, view_axis)).as_matrix()
    # every (view, roll) at once: rotations (V, R, 3, 3), translations, the views' samples
    T_v = _turns(np.stack([v.direction for v in views]), view_axis)
    centres = np.stack([v.centre for v in views])
    R = np.einsum("rij,vjk->vrik", rolls, T_v)
    t = c_s - np.einsum("vrij,vj->vri", R, centres)
    R, t = R.reshape(-1, 3, 3), t.reshape(-1, 3)
    M = view_samples(model, voxel, seed)
    # a screen on a few of the points first; the best share is scored on all of them
    n_scan, n_model = SCREEN_POINTS
    screen = _sweep_screen(
        S[:n_scan] - c_s, rolls, T_v, centres, M[:, :n_model], c_s, mgrid, sgrid, 2.0 * voxel
    )
    keep = np.argsort(screen, kind="stable")[: max(ALIGN_BATCH, int(SCREEN_KEEP * len(R)))]
    cost = np.full(len(R), np.inf)
    M = M[keep // N_ROLLS]  # hypothesis v * N_ROLLS + r is scored on view v's samples
    cost[keep] = _two_way_cost(R[keep], t[keep], S, M, mgrid, sgrid, 2.0 * voxel)
    return R, t, cost


def align_batch(
    model: Model,
    scan: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    voxel: float,
    gates: tuple[float, ...] = ALIGN_GATES,
    planar: np.ndarray | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Align many hypotheses at once: Gauss-Newton on the model's distance field.

    Each hypothesis maps the scan into the model frame, p = R^T (s - t); the
    residual of a scan point is the model's distance d(p), its Jacobian with
    respect to a small motion (w, v) of p about the model's centroid c is
    [((p - c) x grad d)^T, grad d^T]. Points beyond the iteration's gate
    (``gates``, in voxels: wide first, then two voxels) get no weight, and the
    steps are damped. With ``planar`` (the
    belt's normal in the model frame of each hypothesis, (K, 3)), only the
    rotation about it and the translation across it are free.
    Returns the aligned (R, t).
    """
    grid = model_grid(model, voxel)
    S = _take(scan, 160, seed)
    c = model.centroid
    R, t = R.copy(), t.copy()
    unit, n_rot = DAMPING_SHARE * model.scale_mm, 3 if planar is None else 1
    for g in gates:
        gate = g * voxel
        P = (S[None] - t[:, None]) @ R  # scan2model applied
        d, g = grid.value_and_gradient(P)
        w = (d < gate).astype(float)
        J = np.concatenate([cross(P - c, g), g], axis=-1)  # (K, n, 6)
        if planar is not None:
            n = planar / np.linalg.norm(planar, axis=1, keepdims=True)
            # free directions: rotation about n, translations orthogonal to n
            a = perpendicular(n)
            b = np.cross(n, a)
            B = np.zeros((len(n), 6, 3))
            B[:, :3, 0] = n
            B[:, 3:, 1] = a
            B[:, 3:, 2] = b
            Jr = np.einsum("kni,kij->knj", J, B)
        else:
            B = None
            Jr = J
        # Levenberg-Marquardt with translations in units of ``DAMPING_SHARE`` of the model's
        # size, so that the damping weighs rotations and translations alike in any units
        Jr = Jr * np.where(np.arange(Jr.shape[-1]) < n_rot, 1.0, unit)
        Jw = Jr * w[..., None]
        H = np.swapaxes(Jw, 1, 2) @ Jr
        grad = (np.swapaxes(Jw, 1, 2) @ d[..., None])[..., 0]
        lam = 1e-3 * np.trace(H, axis1=1, axis2=2)[:, None, None] / H.shape[1] + 1e-9 * unit**2
        step = -np.linalg.solve(H + lam * np.eye(H.shape[1]), grad[:, :, None])[:, :, 0]
        step = step * np.where(np.arange(step.shape[-1]) < n_rot, 1.0, unit)
        xi = step if B is None else np.einsum("kij,kj->ki", B, step)
        dR = Rotation.from_rotvec(xi[:, :3]).as_matrix()
        # scan2model' = (p -> c + dR (p - c) + v) o scan2model; model2scan = its inverse
        A = np.transpose(R, (0, 2, 1))  # scan2model rotation
        b_ = -np.einsum("kij,kj->ki", A, t)
        A2 = dR @ A
        b2 = np.einsum("kij,kj->ki", dR, b_ - c) + c + xi[:, 3:]
        R = np.transpose(A2, (0, 2, 1))
        t = -np.einsum("kij,kj->ki", R, b2)
    return R, t


def distinct(model: Model, poses: list[np.ndarray], min_mm: float, limit: int) -> list[int]:
    """Indices of the first ``limit`` poses that are at least ``min_mm`` apart (RMS
    displacement of the model's points), in the given order."""
    pts = model.pose_samples()
    if len(pts) > 400:
        pts = pts[:: len(pts) // 400 + 1]
    placed = np.stack([apply_transform(T, pts) for T in poses]) if poses else np.zeros((0,))
    chosen: list[int] = []
    for i in range(len(poses)):
        if chosen:
            diff = placed[chosen] - placed[i][None]
            rms = np.sqrt(np.mean(np.sum(diff**2, axis=-1), axis=-1))
            if np.min(rms) <= min_mm:
                continue
        chosen.append(i)
        if len(chosen) == limit:
            break
    return chosen


def global_hypotheses(
    model: Model,
    scan: np.ndarray,
    viewpoints: list[np.ndarray],
    voxel: float,
    keep: int = 8,
    seed: int = 0,
) -> tuple[list[np.ndarray], list[int]]:
    """The ``keep`` best distinct poses of the view sweep after batched alignment, and for
    each the index of the viewpoint it was swept from.

    ``viewpoints`` are the candidate positions of the scanner: the known one,
    or, when none is known, both sides of the axis the scan's surfaces face
    (the model then says which side sees what the scan holds). The sweep's
    translations come from the centres of what is seen, which a partial or
    cluttered view puts off; the alignment pulls most of them in, and the fine
    stage's outline fit (:mod:`iiir.registration.surface`) the rest along
    faces the part slides on.
    """
    c_s = scan.mean(axis=0)
    axes = [(v - c_s) / np.linalg.norm(v - c_s) for v in viewpoints]
    sgrid = DistanceGrid.of_points(scan, 0.75 * voxel, 4.0 * voxel)
    Rs, ts, costs, which = [], [], [], []
    for k, axis in enumerate(axes):
        R, t, cost = sweep_views(model, scan, axis, voxel, seed, sgrid)
        Rs.append(R)
        ts.append(t)
        costs.append(cost)
        which.append(np.full(len(cost), k))
    R, t, cost, which = (np.concatenate(x) for x in (Rs, ts, costs, which))
    order = np.argsort(cost, kind="stable")[:ALIGN_BATCH]
    R, t, which = R[order], t[order], which[order]
    R, t = align_batch(model, scan, R, t, voxel, seed=seed)
    mgrid = model_grid(model, voxel)
    views = model_views(model, voxel)
    dirs = np.stack([v.direction for v in views])
    S = _take(scan, 2 * SWEEP_SCAN_POINTS, seed + 1)
    A = np.stack(axes)

    def rescore(R, t, which):
        # with the visible samples of the view nearest each hypothesis's
        view_in_model = np.einsum("kji,kj->ki", R, A[which])
        nearest_view = np.argmax(view_in_model @ dirs.T, axis=1)
        M = view_samples(model, voxel, seed)[nearest_view]
        return _two_way_cost(R, t, S, M, mgrid, sgrid, 2.0 * voxel)

    cost = rescore(R, t, which)
    order = np.argsort(cost, kind="stable")
    poses = [make_transform(R[i], t[i]) for i in order]
    chosen = distinct(model, poses, voxel, keep)
    return [poses[i] for i in chosen], [int(which[order[i]]) for i in chosen]


def _belt_sweep(model: Model, voxel: float, yaw_step_deg: float, seed: int):
    """What the belt prior's sweep takes from the model alone (cached on the model): for every
    stable face and yaw, the rotation in the belt frame (K, 3, 3), the middle of the surface
    seen from above (K, 2), the height of the model's origin (K,), and the samples it is scored
    on (K, ``SWEEP_MODEL_POINTS``, 3). Worked out afresh for each scan, they took 3.3 to 4.2 ms
    of each of the library parts' twin scans."""
    cache = model.cache()
    key = ("belt sweep", round(voxel, 9), float(yaw_step_deg), seed)
    if key in cache:
        return cache[key]
    samples, normals = model.coverage_samples(voxel)
    yaw = np.arange(0.0, 360.0, yaw_step_deg)[:, None]
    yaws = Rotation.from_euler("z", yaw, degrees=True).as_matrix()
    Rb, seen, z, M = [], [], [], []
    for pose in model.stable_poses():
        # what faces up does not change with the yaw: the model's samples seen from above
        rest = pose.model2rest[:3, :3]
        facing = (normals @ rest.T)[:, 2] > 0.17
        up = samples[facing] @ rest.T
        Rb.append(yaws @ rest)
        # the middle of what is seen from above at each yaw
        mid = np.median(up[None] @ np.swapaxes(yaws, 1, 2), axis=1)[:, :2] if len(up) else 0.0
        seen.append(np.broadcast_to(mid, (len(yaws), 2)))
        z.append(np.full(len(yaws), pose.model2rest[2, 3]))
        vis = samples[facing] if facing.sum() >= 5 else samples
        M += [_take(vis, SWEEP_MODEL_POINTS, seed + len(M) + k, True) for k in range(len(yaws))]
    out = (np.concatenate(Rb), np.concatenate(seen), np.concatenate(z), np.stack(M))
    for a in out:
        a.setflags(write=False)
    cache[key] = out
    return out


def belt_hypotheses(
    model: Model,
    scan: np.ndarray,
    belt2scanner: np.ndarray,
    voxel: float,
    yaw_step_deg: float = 7.5,
    keep: int = 3,
    seed: int = 0,
) -> list[np.ndarray]:
    """The belt prior's best distinct poses: a stable face and a yaw, aligned in the belt plane.

    For every stable face the yaw is swept in ``yaw_step_deg`` steps, the
    middle of the upward-facing surface (what a scanner above sees) put over
    the scan's middle; hypotheses are scored on the distance grids and the
    best aligned together in x, y and yaw only (:func:`align_batch`).
    """
    b2s = belt2scanner
    scan_in_belt = apply_transform(invert_transform(b2s), scan)
    centre = np.median(scan_in_belt[:, :2], axis=0)
    Rb, seen, z, M = _belt_sweep(model, voxel, yaw_step_deg, seed)
    model2belt = np.tile(np.eye(4), (len(Rb), 1, 1))
    model2belt[:, :3, :3] = Rb
    model2belt[:, :2, 3] = centre - seen  # the middle of what is seen over the scan's middle
    model2belt[:, 2, 3] = z
    T = b2s @ model2belt
    R, t = T[:, :3, :3], T[:, :3, 3]
    mgrid = model_grid(model, voxel)
    sgrid = DistanceGrid.of_points(scan, 0.75 * voxel, 4.0 * voxel)
    S = _take(scan, 2 * SWEEP_SCAN_POINTS, seed)
    up_in_model = np.einsum("kji,j->ki", R, b2s[:3, 2])  # the belt's normal in the model frame
    cost = _two_way_cost(R, t, S, M, mgrid, sgrid, 2.0 * voxel)
    order = np.argsort(cost, kind="stable")[:BELT_ALIGN_BATCH]
    R, t, M, up_in_model = R[order], t[order], M[order], up_in_model[order]
    R, t = align_batch(
        model, scan, R, t, voxel, gates=BELT_ALIGN_GATES, planar=up_in_model, seed=seed
    )
    cost = _two_way_cost(R, t, S, M, mgrid, sgrid, 2.0 * voxel)
    order = np.argsort(cost, kind="stable")
    poses = [make_transform(R[i], t[i]) for i in order]
    return [poses[i] for i in distinct(model, poses, voxel, keep)]
