"""What a scan says about itself, before any model is fitted: spacing, noise, outliers, viewpoint.

Registration decides from these, not from constants of one scanner:

- the point spacing sets the voxel size of the coarse stages;
- the noise is the scatter of the points about their local tangent planes,
  the same quantity a right pose's residuals measure;
- the outlier share is the share of points far off their local surface or
  isolated (flying pixels, mixed returns), which no pose can explain;
- the viewpoint, when the user gives none, is the scan frame's origin when
  that origin can have seen the scan (a depth camera's or a scanner's own
  frame), else a point far along the direction the scan's surfaces face; a
  scan exported into another frame still shows its scanner's pixel grid,
  from which the scanner's centre can be found (:func:`grid_viewpoint`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import chdtri

from iiir.frames import perpendicular
from iiir.registration.model import cell_keys, scan_tree
from iiir.registration.search import fibonacci_sphere

#: Neighbours of the local plane fits.
K_LOCAL = 12
#: A point is off its local surface beyond this many noise stds.
OUTLIER_SIGMA = 4.0


@dataclass(frozen=True)
class ScanStats:
    """Scan-only statistics (the scan's units, mm for iiir's own files)."""

    n_points: int
    spacing_mm: float  # median distance to the nearest neighbour
    noise_mm: float  # robust std of the points about their local tangent planes
    outlier_fraction: float  # share of points off their local surface or isolated
    size_mm: float  # diagonal of the scan's bounding box (robust: 1st to 99th percentiles)

    def to_dict(self) -> dict[str, float]:
        return {
            "points": self.n_points,
            "spacing_mm": self.spacing_mm,
            "noise_mm": self.noise_mm,
            "outlier_fraction": self.outlier_fraction,
            "size_mm": self.size_mm,
        }


def _subsample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    if len(points) <= n:
        return np.arange(len(points))
    return np.sort(np.random.default_rng(seed).choice(len(points), n, replace=False))


def scan_spacing(points: np.ndarray, max_points: int = 1000, tree: cKDTree | None = None) -> float:
    """Median distance from a point to its nearest neighbour. ``tree``: a k-d tree over these
    very points, when one is built already (:func:`~iiir.registration.model.scan_tree`)."""
    pts = np.asarray(points, dtype=float)
    q = pts[_subsample(pts, max_points)]
    return float(np.median(scan_tree(pts, tree).query(q, k=2)[0][:, 1]))


def scan_stats(
    points: np.ndarray,
    max_points: int = 400,
    noise_mm: float | None = None,
    tree: cKDTree | None = None,
) -> ScanStats:
    """Spacing, noise and outlier share of a scan (see the module docstring).

    The noise is the scatter of each point's neighbours about a quadric
    surface fitted to them over their principal plane (so that curvature is
    not taken for noise). A surface fitted over a patch not much wider than
    the noise tilts to follow it, so the patch is widened to eight noise stds
    (at most a tenth of the scan; the cloud thinned so that about 40 points
    span it) and the fit repeated. Edges inflate the estimate, so a low
    quantile over the points is taken (``NOISE_QUANTILE``); the points
    whose own distance to the plane of their neighbours exceeds
    ``OUTLIER_SIGMA`` times it are counted as outliers, with those whose
    ``K_LOCAL``-th neighbour lies beyond six spacings (isolated). With the
    scanner's ``noise_mm`` known, it is not estimated. ``tree``: a k-d tree over these very
    points, when one is built already.
    """
    pts = np.asarray(points, dtype=float)
    tree = scan_tree(pts, tree)
    q = pts[_subsample(pts, max_points)]
    dist, _ = tree.query(q, k=min(K_LOCAL, len(pts) - 1) + 1)
    spacing = float(np.median(dist[:, 1]))
    isolated = dist[:, -1] > 6.0 * spacing
    fits: dict[int, tuple[float, np.ndarray]] = {}  # per thinning: the last loop's is reused

    def scatter(step: int) -> tuple[float, np.ndarray]:
        if step not in fits:
            fits[step] = _plane_scatter(pts, tree, q, step)
        return fits[step]

    if noise_mm is None:
        noise, radius = _plane_scatter(pts, tree, q, 1, 2 * K_LOCAL)[0], 0.0
        size = float(np.linalg.norm(np.ptp(q, axis=0)))
        for _ in range(5):
            # never wider than a tenth of the scan: a patch must stay on one surface
            wanted = min(max(4.0 * spacing, 8.0 * noise), max(0.1 * size, 4.0 * spacing))
            if wanted <= 1.05 * radius:
                break
            radius = wanted
            noise = scatter(_thinning(radius, spacing))[0]
    else:
        noise, radius = float(noise_mm), max(4.0 * spacing, 8.0 * float(noise_mm))
    off = scatter(_thinning(max(radius, 4.0 * spacing), spacing))[1]
    outlier = (off > OUTLIER_SIGMA * max(noise, 1e-9) + 0.5 * spacing) | isolated
    lo, hi = np.percentile(pts, [1, 99], axis=0)
    return ScanStats(
        n_points=len(pts),
        spacing_mm=spacing,
        noise_mm=noise,
        outlier_fraction=float(outlier.mean()),
        size_mm=float(np.linalg.norm(hi - lo)),
    )


def _thinning(radius: float, spacing: float) -> int:
    """Keep every n-th point so that about 40 of them span a patch of this radius."""
    return max(1, int(np.ceil(np.pi * (radius / spacing) ** 2 / 40)))


#: The noise is read at this quantile of the points' local scatter (edges and corners inflate
#: the upper part), corrected for where a quantile of a chi distribution with the fit's
#: degrees of freedom lies.
NOISE_QUANTILE = 0.3


@functools.cache
def _chi_quantile_share(dof: int) -> float:
    """Where the ``NOISE_QUANTILE`` quantile of a std estimated with ``dof`` degrees of
    freedom lies, as a share of the true std: the root of the chi-square quantile over dof
    (SciPy's special functions: importing scipy.stats took 0.6 s of each ``iiir register``
    run)."""
    return float(np.sqrt(chdtri(dof, 1.0 - NOISE_QUANTILE) / dof))


def _quadric_terms(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The quadric's terms (1, u, v, u^2, uv, v^2) of plane coordinates, along a last axis."""
    A = np.empty((*u.shape, 6))
    A[..., 0] = 1.0
    A[..., 1], A[..., 2] = u, v
    np.multiply(u, u, out=A[..., 3])
    np.multiply(u, v, out=A[..., 4])
    np.multiply(v, v, out=A[..., 5])
    return A


def _plane_scatter(pts, tree, q, step, k=40):
    """(noise, off): the median std of each query point's neighbours about a surface fitted to
    them, and each query point's own distance to that surface. The neighbours are the 60
    nearest in the cloud thinned to every ``step``-th point (12 in the whole cloud for
    ``step`` 1). The surface is a quadric over their principal plane, so that the surface's
    curvature is not taken for noise; its residuals keep k - 6 degrees of freedom."""
    if step > 1:
        sub = pts[::step]
        sub_tree = scan_tree(sub)
    else:
        sub, sub_tree = pts, tree
    k = min(k, len(sub) - 1)
    dist, nn = sub_tree.query(q, k=k + 1)
    # without the point itself (at distance 0 when it is in the cloud)
    keep = np.where(dist[:, :1] == 0.0, np.arange(k + 1) >= 1, np.arange(k + 1) < k)
    nn = nn[keep].reshape(len(q), k)
    nbr = sub[nn]
    mean = nbr.mean(axis=1)
    rel = nbr - mean[:, None]
    C = np.swapaxes(rel, 1, 2) @ rel / k
    frame = np.linalg.eigh(C)[1]  # columns: the normal (least scatter), then the plane's axes
    local = rel @ frame
    own = ((q - mean)[:, None] @ frame)[:, 0]
    if k >= 12:
        # the plane's coordinates in units of the patch's radius: the fit's ridge is then the
        # same share of it in any units
        radius = np.sqrt(np.mean(local[..., 1:] ** 2, axis=(1, 2)) * 2)[:, None] + 1e-300
        w, v, u = local[..., 0], local[..., 1] / radius, local[..., 2] / radius
        A = _quadric_terms(u, v)
        At = np.swapaxes(A, 1, 2)
        coef = np.linalg.solve(At @ A + 1e-9 * np.eye(6), At @ w[..., None])[..., 0]
        res = w - (A @ coef[..., None])[..., 0]
        dof = k - 6
        std = np.sqrt(np.sum(res**2, axis=1) / dof)
        uo, vo = own[:, 2] / radius[:, 0], own[:, 1] / radius[:, 0]
        Ao = _quadric_terms(uo, vo)
        off = np.abs(own[:, 0] - np.einsum("ni,ni->n", Ao, coef))
    else:
        dof = max(k - 3, 1)
        std = np.sqrt(np.maximum(np.linalg.eigvalsh(C)[:, 0], 0) * k / dof)
        off = np.abs(own[:, 0])
    scale = _chi_quantile_share(dof)
    return float(np.quantile(std, NOISE_QUANTILE) / scale), off


def scan_normals(points: np.ndarray, k: int = K_LOCAL) -> np.ndarray:
    """Unit normals of the points' local planes (PCA over k neighbours), unoriented."""
    pts = np.asarray(points, dtype=float)
    _, nn = cKDTree(pts).query(pts, k=min(k, len(pts) - 1) + 1)
    nbr = pts[nn]
    mean = nbr.mean(axis=1)
    C = np.einsum("nki,nkj->nij", nbr - mean[:, None], nbr - mean[:, None])
    return np.linalg.eigh(C)[1][:, :, 0]


def _normal_neighbours(noise_mm: float, spacing: float) -> int:
    """Neighbours of a normal's fit: a patch ``NORMAL_PATCH_SIGMA`` noise stds in radius on
    points this far apart, at least ``K_LOCAL`` and at most ``5 * K_LOCAL``."""
    k = np.pi * (NORMAL_PATCH_SIGMA * noise_mm / max(spacing, 1e-12)) ** 2
    return int(np.clip(np.ceil(k), K_LOCAL, 5 * K_LOCAL))


def _image_plane(points: np.ndarray, viewpoint: np.ndarray):
    """(uv, depth, front): the points on the image plane of a camera at the viewpoint that
    looks at their mean direction, their distances to it, and the cosines of their rays to
    its axis (uv is meaningless where a cosine is not positive)."""
    rel = np.asarray(points, dtype=float) - viewpoint
    depth = np.linalg.norm(rel, axis=1)
    u = rel / depth[:, None]
    axis = u.mean(axis=0)
    axis /= np.linalg.norm(axis)
    a = perpendicular(axis)
    front = u @ axis
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([(u @ a) / front, (u @ np.cross(axis, a)) / front], axis=1)
    return uv, depth, front


def depth_conflicts(points: np.ndarray, viewpoint: np.ndarray, spacing: float) -> float:
    """How far a viewpoint is from one that can have taken this scan: the share of occupied
    image cells, seen from it, that hold points at clearly different depths.

    A single-view scan has one surface along each ray from its viewpoint. Seen
    from elsewhere, the far parts of the surface fall behind the near ones. The
    points are binned on the viewpoint's image plane (cells of two spacings at
    the scan's depth); a cell conflicts when its depths spread by more than ten
    spacings (a steep surface seen at 80 deg spreads by about five).
    """
    uv, depth, front = _image_plane(points, viewpoint)
    if np.min(front) <= 0.05:
        return 1.0  # the scan surrounds the point: not a viewpoint
    cell = 2.0 * spacing / float(np.median(depth))
    key = np.floor(uv / cell).astype(np.int64)
    _, inverse = np.unique(cell_keys(key), return_inverse=True)
    lo = np.full(inverse.max() + 1, np.inf)
    hi = np.full(inverse.max() + 1, -np.inf)
    np.minimum.at(lo, inverse, depth)
    np.maximum.at(hi, inverse, depth)
    return float(np.mean(hi - lo > 10.0 * spacing))


#: A viewpoint is plausible when at most this share of image cells holds conflicting depths
#: (flying pixels and stray returns make a few even from the true one).
MAX_DEPTH_CONFLICTS = 0.1


def grid_order(points: np.ndarray, viewpoint: np.ndarray) -> float:
    """How strongly the scan lies on a pixel grid seen from a viewpoint: the four-fold order
    ``|mean(exp(4 i theta))|`` of the directions theta from each point to its nearest
    neighbour, on the viewpoint's image plane.

    A depth camera's scan, seen from the camera's centre, lies on its pixel rays: the
    neighbours of a point are the pixels beside it, along the image axes, and the order is
    high. Seen from anywhere else, or from a scanner that samples no grid, the directions
    spread and the order is low."""
    return _nn_order(_image_plane(points, viewpoint)[0])


def _nn_order(uv: np.ndarray) -> float:
    """The four-fold order of the directions from points on a plane to their nearest
    neighbours (1 on a square grid, near 0 on scattered points)."""
    nn = cKDTree(uv).query(uv, k=2)[1][:, 1]
    off = uv[nn] - uv
    return float(abs(np.mean(np.exp(4j * np.arctan2(off[:, 1], off[:, 0])))))


#: From a depth camera's own centre its scan's grid order is above this, from elsewhere
#: below: the depth-camera twin's scans of every library part, whose pixels carry a sixth of
#: a pixel of lateral noise, in its own frame and moved into others, and the stereo twin's
#: (tests/test_registration.py).
MIN_GRID_ORDER = 0.5


#: A patch of this many neighbouring points shows the pixel grid (about 17 x 17 pixels).
GRID_PATCH_POINTS = 300
#: The coarse search over directions looks at the middle of a patch only.
COARSE_PATCH_POINTS = 100
#: Patches whose rays are sought for the scanner's centre (the first at the scan's middle).
GRID_PATCHES = 6
#: A patch's ray is found when its grid order along it reaches this (the whole scan's must
#: reach ``MIN_GRID_ORDER`` from the centre found).
PATCH_GRID_ORDER = 0.4
#: Rays that miss the centre found by more than this angle (deg) are left out, one by one.
RAY_MISS_DEG = 2.0


def _along(patch: np.ndarray, d: np.ndarray) -> float:
    """A patch's grid order seen along the direction d: orthographic, as a patch spans a few
    pixels and its rays are nearly parallel. Along a depth camera's ray its noise, which
    lies along the rays, drops out, and its pixels' nearest neighbours lie along the image
    axes (:func:`grid_order`)."""
    a = perpendicular(d)
    return _nn_order(np.stack([patch @ a, patch @ np.cross(d, a)], axis=1))


def _patch_ray(patch: np.ndarray, start: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """(the direction along which a patch shows its pixel grid best, the order there): a
    coarse search on part of the patch over the directions within 80 deg of its normal (or
    from ``start``, another patch's ray), then steps of 8, 4, 2 and 1 deg while the order
    grows. The sign of the direction is not known: a grid looks the same from both sides."""
    if start is None:
        rel = patch - patch.mean(axis=0)
        normal = np.linalg.eigh(rel.T @ rel)[1][:, 0]
        dirs = fibonacci_sphere(160)
        dirs = dirs[np.abs(dirs @ normal) > np.cos(np.radians(80.0))]
        dirs = dirs * np.sign(dirs @ normal)[:, None]
        coarse = patch[np.argsort(np.linalg.norm(rel, axis=1))[:COARSE_PATCH_POINTS]]
        start = dirs[int(np.argmax([_along(coarse, d) for d in dirs]))]
    best, order = start, _along(patch, start)
    for step in np.tan(np.radians([8.0, 4.0, 2.0, 1.0])):
        moved = True
        while moved:
            moved = False
            a = perpendicular(best)
            for e in (a, -a, np.cross(best, a), -np.cross(best, a)):
                d = best + step * e
                d /= np.linalg.norm(d)
                o = _along(patch, d)
                if o > order:
                    best, order, moved = d, o, True
                    break
    return best, order


#: A patch's lattice ray (:func:`_lattice_ray`) counts (:func:`grid_elsewhere`) when it is
#: known to within this standard error (deg).
LATTICE_SD_DEG = 0.5
#: The share of a patch's points within a quarter pixel of their lattice for it to stand,
#: seen along the ray sought from, along the ray that gives, and finally along the ray
#: that gives in turn: a quarter of scattered points are, and (Gaussian) 0.82 of a grid's
#: with the depth-camera twin's 0.15 pixel of lateral noise.
LATTICE_SHARES = (0.4, 0.4, 0.7)


def _lattice_indices(patch: np.ndarray, near: np.ndarray, share: float) -> np.ndarray | None:
    """Each point's pixel (i, j) on the patch's lattice, seen along ``near``: the lattice's two
    steps are the mean offsets to the nearest neighbours along the axes of their four-fold
    order; None where the points do not lie on a lattice."""
    a = perpendicular(near)
    uv = np.stack([patch @ a, patch @ np.cross(near, a)], axis=1)
    nn = cKDTree(uv).query(uv, k=5)[1][:, 1:]
    flat = uv[nn] - uv[:, None]
    theta = np.arctan2(flat[..., 1], flat[..., 0])
    rel = theta - np.angle(np.mean(np.exp(4j * theta[:, 0]))) / 4  # from the lattice's axes
    length = np.hypot(flat[..., 0], flat[..., 1])
    steps = []
    for along in (np.cos(rel), np.sin(rel)):
        sel = np.abs(along) > np.cos(np.radians(20.0))  # a step along this axis
        if sel.sum() < 20:
            return None
        sel &= np.abs(length - np.median(length[sel])) < 0.3 * np.median(length[sel])
        if sel.sum() < 20:
            return None
        steps.append(np.mean(flat[sel] * np.sign(along[sel])[:, None], axis=0))
    M = np.column_stack(steps)
    if abs(np.linalg.det(M)) < 1e-12 * np.sum(M**2):
        return None
    middle = int(np.argmin(np.linalg.norm(uv - np.median(uv, axis=0), axis=1)))
    f = np.linalg.solve(M, (uv - uv[middle]).T).T
    ij = np.rint(f)
    if np.mean(np.all(np.abs(f - ij) < 0.25, axis=1)) < share:  # a quarter when scattered
        return None  # not a lattice: scattered points, or two surfaces
    return ij


def _lattice_ray(patch: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, float] | None:
    """(a patch's ray from the scatter of its points about their pixel lattice, its standard
    error in deg); None where no lattice shows.

    A scanner's points lie on its pixel rays, each at a noisy depth: about a smooth surface
    over the pixel indices (a quadric in i and j, fitted to each coordinate; the pixels from
    :func:`_lattice_indices`) the points scatter along the ray, and across it only by the
    pixels' lateral noise. The ray is the direction of the greatest scatter, known to the
    ratio of the two over the number of points: this reads the noise that
    :func:`_patch_ray` sees drop out, but from every point at once and whatever the
    lattice's shape (no square pixels or optical axis assumed)."""
    ray = np.asarray(near, dtype=float)
    for share in LATTICE_SHARES:  # the pixels again, seen along the ray found
        ij = _lattice_indices(patch, ray, share)
        if ij is None:
            return None
        i, j = ij.T
        D = np.column_stack([np.ones_like(i), i, j, i * i, i * j, j * j])
        keep = np.ones(len(patch), bool)
        for _ in range(2):  # once more without the points given a neighbour's pixel
            coef = np.linalg.lstsq(D[keep], patch[keep], rcond=None)[0]
            res = patch - D @ coef
            # across the ray, a point given the wrong pixel is a step off; the others lie
            # within their lateral noise
            across = res - np.outer(res @ ray, ray)
            steps = [c - (c @ ray) * ray for c in coef[1:3]]
            keep = np.linalg.norm(across, axis=1) < 0.4 * min(np.linalg.norm(steps, axis=1))
            if keep.sum() < 30:
                return None
        w, V = np.linalg.eigh(res[keep].T @ res[keep])
        ray = V[:, 2] * np.sign(V[:, 2] @ ray)
    n = keep.sum() - D.shape[1]
    if w[2] <= 0 or n <= 0:
        return None
    # the principal direction's error: sqrt(l_k l_1 / (n (l_1 - l_k)^2)) across, k = 2, 3
    var = sum(w[k] * w[2] / (n * max(w[2] - w[k], 1e-300) ** 2) for k in (0, 1))
    return ray, float(np.degrees(np.sqrt(var)))


def _patch_lattice(patch: np.ndarray, ray: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The patch's lattice ray (:func:`_lattice_ray`) of the least error, sought from its
    grid-order ray and from its normal: a low-noise scan shows its grid order from far off
    its ray, so that ray can be far off, while seen along its normal a surface's pixels lie
    on a lattice foreshortened by no more than the surface's slope to its scanner."""
    rel = patch - patch.mean(axis=0)
    normal = np.linalg.eigh(rel.T @ rel)[1][:, 0]
    found = [_lattice_ray(patch, d) for d in (ray, normal * np.sign(normal @ ray))]
    return min((f for f in found if f is not None), key=lambda f: f[1], default=None)


def _grid_patches(points: np.ndarray) -> list[np.ndarray]:
    """``GRID_PATCHES`` patches of ``GRID_PATCH_POINTS`` neighbouring points spread over the
    scan, the first at its middle (none when the scan is too small)."""
    pts = np.asarray(points, dtype=float)
    k = min(GRID_PATCH_POINTS, len(pts))
    if k < 30:
        return []
    middle = np.median(pts, axis=0)
    sub = pts[_subsample(pts, 2000, 2)]
    centres = [sub[int(np.argmin(np.linalg.norm(sub - middle, axis=1)))]]
    far = np.linalg.norm(sub - centres[0], axis=1)
    for _ in range(GRID_PATCHES - 1):  # spread out, halfway between the rim and the middle
        i = int(np.argmax(far))
        centres.append(0.5 * (sub[i] + centres[0]))
        far = np.minimum(far, np.linalg.norm(sub - sub[i], axis=1))
    return [pts[np.argpartition(np.linalg.norm(pts - c, axis=1), k - 1)[:k]] for c in centres]


def _grid_rays(
    points: np.ndarray, lattice: bool = False
) -> list[tuple[np.ndarray, np.ndarray, bool]] | None:
    """The rays of the scan's patches (:func:`_grid_patches`), as (patch centre, unit
    direction, whether it came from the patch's lattice): where the patch's grid order
    peaks (:func:`_patch_ray`) or, with ``lattice``, from the patch's lattice
    (:func:`_patch_lattice`) where that gives it to within ``LATTICE_SD_DEG``. None where
    the scan's middle shows no pixel grid, or, with ``lattice``, gives no lattice ray (a
    noisy scan's: the rest is not sought)."""
    rays: list[tuple[np.ndarray, np.ndarray, bool]] = []
    for patch in _grid_patches(points):
        # the rays of a scan's patches lie within its field of view of each other
        d, order = _patch_ray(patch, rays[0][1] if rays else None)
        if order >= PATCH_GRID_ORDER:
            found = _patch_lattice(patch, d) if lattice else None
            precise = found is not None and found[1] <= LATTICE_SD_DEG
            if lattice and not (precise or rays):
                return None
            rays.append((patch.mean(axis=0), found[0] if precise else d, precise))
        elif not rays:
            return None  # no grid at the scan's middle
    return rays or None


def _misses(x: np.ndarray, rays: list[tuple[np.ndarray, np.ndarray]]) -> list[float]:
    """The sine of the angle by which each ray misses the point x."""
    return [float(np.linalg.norm(np.cross(x - m, d)) / np.linalg.norm(x - m)) for m, d in rays]


def grid_viewpoint(points: np.ndarray) -> np.ndarray | None:
    """The scanner's centre from the scan's pixel grid, or None where the scan shows none.

    A depth camera's or a range scanner's points lie on its pixel rays, whatever frame the
    scan was exported into. Along its own ray a small patch of the scan shows the pixel
    grid (:func:`grid_order`); from other directions it does not. The rays of
    ``GRID_PATCHES`` patches spread over the scan are found (:func:`_grid_rays`, from the
    grid order: a centre found from the lattice's more precise rays gave a wrong model's
    pose ok where the camera's own centre gives it ambiguous), and the centre is
    the point nearest all of them (least squares; a ray that misses it by more than
    ``RAY_MISS_DEG`` is left out). It stands only when the whole scan, seen from it, lies
    on a pixel grid (``MIN_GRID_ORDER``)."""
    pts = np.asarray(points, dtype=float)
    found = _grid_rays(pts)
    if found is None:
        return None
    rays = [(m, d) for m, d, _ in found]
    while len(rays) >= 3:
        # the point nearest all rays: sum (I - d d^T)(x - m) = 0
        P = [np.eye(3) - np.outer(d, d) for _, d in rays]
        A = sum(P)
        if np.linalg.eigvalsh(A)[0] < len(rays) * np.sin(np.radians(RAY_MISS_DEG / 4)) ** 2:
            return None  # the rays are as good as parallel (a scanner sampling along
            # parallel rays): where they meet is not determined
        x = np.linalg.solve(A, sum(Pk @ m for Pk, (m, _) in zip(P, rays, strict=True)))
        miss = _misses(x, rays)
        worst = int(np.argmax(miss))
        if miss[worst] <= np.sin(np.radians(RAY_MISS_DEG)):
            return x if grid_order(pts, x) >= MIN_GRID_ORDER else None
        rays.pop(worst)
    return None


def grid_elsewhere(points: np.ndarray, viewpoint: np.ndarray) -> bool:
    """Whether the scan's pixel lattice puts its scanner clearly elsewhere than the
    viewpoint: at least three of its patches' rays (:func:`_grid_rays`) were found from
    their lattice to within ``LATTICE_SD_DEG``, and most of those miss the viewpoint by
    more than ``RAY_MISS_DEG``.

    A low-noise scan lies on a pixel grid seen from many points near its scanner
    (:func:`grid_order` is high from them); its lattice still tells its rays apart. A
    noisy scan's lattice does not, and nothing is said."""
    rays = [(m, d) for m, d, precise in _grid_rays(points, True) or () if precise]
    if len(rays) < 3:
        return False
    return float(np.median(_misses(viewpoint, rays))) > np.sin(np.radians(RAY_MISS_DEG))


ORIGIN = "the scan frame's origin"
ESTIMATED = "estimated from the scan's surfaces"
#: Said of a viewpoint found from the scan's pixel grid (:func:`grid_viewpoint`).
FROM_GRID = "found from the scan's pixel grid"


#: The viewpoint's normals are fitted over a patch at least this many noise stds across in
#: radius (and at least ``K_LOCAL`` points): a patch narrower than the noise tilts with it,
#: and the normals then count surfaces facing the scanner as grazing.
NORMAL_PATCH_SIGMA = 2.5


def estimate_viewpoint(
    points: np.ndarray, max_points: int = 2000, origin: bool = True, noise_mm: float | None = None
) -> tuple[np.ndarray, str]:
    """A viewpoint for a scan that came without one, and how it was found.

    A single-view scan is a surface that faces its viewpoint, one surface
    along each ray (:func:`depth_conflicts`). When the scan frame's origin
    lies outside the scan, most surfaces face it (median incidence below 60
    deg, at most a tenth beyond 80 deg) and it sees one surface per ray, it is
    the viewpoint: depth cameras and scanners write their scans in their own
    frame (``origin`` False skips that test). A scan exported into another
    frame should come with its viewpoint. Otherwise the viewpoint is put far (ten
    scan sizes) along the direction, within 40 deg of the axis the surfaces
    face most, from which the fewest surfaces are seen at grazing incidence;
    of the two sides of that axis, the one from which the scan bulges outward
    (a part is seen from outside: its middle is nearer the viewer than its rim).

    The normals are fitted over ``NORMAL_PATCH_SIGMA`` noise stds: ``noise_mm``
    (:func:`scan_stats`), estimated from the points when None.
    """
    pts = np.asarray(points, dtype=float)
    sub = pts[_subsample(pts, max_points, 1)]
    spacing = float(np.median(cKDTree(sub).query(sub, k=2)[0][:, 1]))
    c = np.median(sub, axis=0)
    size = float(np.linalg.norm(np.percentile(sub, 99, axis=0) - np.percentile(sub, 1, axis=0)))
    if noise_mm is None:
        noise_mm = scan_stats(pts).noise_mm
    n = scan_normals(sub, _normal_neighbours(noise_mm, spacing))
    if origin and np.linalg.norm(c) > size:
        u = -sub / np.linalg.norm(sub, axis=1, keepdims=True)
        facing = np.abs(np.einsum("ij,ij->i", n, u))
        if (
            np.median(facing) >= 0.5
            and np.mean(facing < np.cos(np.radians(80.0))) <= 0.1
            and depth_conflicts(sub, np.zeros(3), spacing) <= MAX_DEPTH_CONFLICTS
        ):
            return np.zeros(3), ORIGIN
    w, V = np.linalg.eigh(n.T @ n)
    axis = V[:, -1]
    rel = sub - c
    h = rel @ axis
    r2 = np.sum(rel**2, axis=1) - h**2
    # h = h0 - kappa r^2: the middle stands out toward the viewer when kappa > 0
    A = np.column_stack([np.ones_like(r2), r2])
    kappa = -np.linalg.lstsq(A, h, rcond=None)[0][1]
    if kappa < 0:
        axis = -axis
    e1 = perpendicular(axis)
    e2 = np.cross(axis, e1)
    best, best_grazing = axis, np.inf
    for tilt in np.radians([0.0, 10.0, 20.0, 30.0, 40.0]):
        for turn in np.radians(np.arange(0.0, 360.0, 45.0 if tilt else 360.0)):
            d = np.cos(tilt) * axis + np.sin(tilt) * (np.cos(turn) * e1 + np.sin(turn) * e2)
            grazing = float(np.mean(np.abs(n @ d) < np.cos(np.radians(75.0))))
            if grazing < best_grazing - 1e-9:
                best, best_grazing = d, grazing
    return c + 10.0 * max(size, 1e-9) * best, ESTIMATED
