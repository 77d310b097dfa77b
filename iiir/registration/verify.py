"""Verification: how well each pose explains the scan, and the status the data support.

Every candidate pose is scored the same way, whichever method proposed it:

- ``fitness``: the share of scan points within the gate of the model surface;
- ``coverage``: the share of the model surface the scanner should see at
  that pose (:func:`iiir.registration.visibility.visible_samples`) that has a
  scan point near it;
- ``seen_through``: the share of scan points, on the model's surface or inside
  its solid, that the posed model would hide from the scanner (free-space
  violations; only with a known viewpoint);
- ``cost``: the truncated mean squared scan-to-model residual, and the
  evidence against the pose: its excess over the best pose's, per point, in
  units of the noise variance; times the scan's effective number of
  independent points, the likelihood ratio against it (``2 log LR``).

The gate is three noise stds, the noise being the larger of what the scan
says of itself (:func:`iiir.registration.scanstats.scan_stats`) and what the
best pose's residuals say (model and part differ, too). When the scanner's
noise is known (``noise_mm``), it replaces the scan's own estimate. None of
the thresholds below is a property of one scanner: they were calibrated on a
labelled study that mixes the stereo twin, a depth-camera twin and real
range scans (``iiir.studies.registration.decision_study``; notebook 02).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from iiir.frames import apply_transform, invert_transform, rotation_angle
from iiir.registration.model import Model, cell_keys, scan_tree
from iiir.registration.scanstats import ScanStats
from iiir.registration.steps import subsample, views_array
from iiir.registration.surface import SurfaceObjective, apply_step, pose_directions
from iiir.registration.symmetry import Symmetries
from iiir.registration.visibility import inside, seen_through, visible_samples

#: A right pose leaves out the scan's own outliers and at most this share more.
FITNESS_MARGIN = 0.08
#: Below this fitness no pose explains the scan, whatever its outliers.
MIN_FITNESS = 0.75
#: At least this share of the surface the scanner should see must be in the scan (real
#: scans miss dark, shiny and steep areas: right poses of the depth-camera twin go down to
#: 0.49).
MIN_COVERAGE = 0.4
#: At most this share of scan points may lie where the posed model hides them (right poses
#: of the labelled study stay below 0.02: flying pixels at edges are not counted).
MAX_SEEN_THROUGH = 0.03
#: The residuals' noise over the scan's own: beyond this, model and scan do not match. Right
#: poses in the labelled study stay below 1.1 on the twins and 2.5 on the real bunny, whose
#: mesh is a decimated reconstruction of the part: a CAD model differs from the real part.
MAX_NOISE_RATIO = 3.0
#: A depth camera's pixels within this many point spacings (pixel footprints) of a depth edge
#: may mix the two depths (flying pixels): there a point behind the model is not a violation.
EDGE_SPACINGS = 2.0
#: With the scanner's noise known, residuals beyond this multiple of it fail the fit.
MAX_KNOWN_NOISE_RATIO = 2.0
#: A method's own pose is clearly worse than the best when the evidence against it, the
#: difference of their truncated mean squared residuals over sigma^2 per point, reaches this.
MIN_EVIDENCE = 0.1
#: A second pose is as good as the best unless the likelihood ratio against it reaches this
#: (2 log LR: "very strong" evidence on Kass and Raftery's scale, odds above 100 to 1). The
#: ratio sums the evidence over the scan's effective number of independent points, not over
#: all points: neighbouring residuals run together where the model differs from the part or
#: the noise has structure (:meth:`Scorer.design_effect`).
MIN_LOG_LR = 10.0
#: A rival turned from the pose by more than ``TWIN_TURN_DEG`` (a near-symmetric part's twin,
#: not a slide) is told apart only from this 2 log LR on. Between twins the ratio compares
#: two refinements that can each end in a slightly different optimum along what a partial
#: view leaves loose. On 384 registrations of 48 cut-short depth-camera scans (8 seeds; a
#:) the panel's twin came back ok and wrong 3 times, with
#: 2 log LR 12.0 to 15.1 against the right pose, where the right pose refined from the truth
#: beats it by 21.7. Fitted: about a third above the largest of those wrong oks.
MIN_TWIN_LOG_LR, TWIN_TURN_DEG = 20.0, 45.0
#: Residuals are taken as running together within cells of this share of the model's size
#: (the size of the smallest feature that tells a near-symmetric part from its twin).
DESIGN_CELL_SHARE = 0.05
#: A chosen pose is finished on this many scan points at most, and its std predicted from as
#: many (the std falls as one over the root of the points).
FINISH_POINTS = 20000
#: The scan pins the pose down when the predicted std stays below these shares of the
#: model's size (translation) and these degrees (rotation).
MAX_POSE_STD_SHARE, MAX_POSE_STD_DEG = 0.01, 1.0
#: A support plane (:func:`find_support`) is sought among the points off the model with this
#: many RANSAC iterations (:func:`ransac_plane`), and counts only when at most this
#: share of its points lie where the posed model would hide them.
SUPPORT_RANSAC_ITERATIONS, MAX_SUPPORT_HIDDEN = 500, 0.05
#: The planes among the points off the model are tried in turn, the largest first, up to
#: this many (a pose slid along the part's face leaves a strip of that face off the model,
#: larger than what is left of the table).
SUPPORT_PLANES = 3
#: A support plane is one the posed part rests on: one of the model's stable faces lies on it
#: within this tilt (deg; the belt prior's tolerance).
SUPPORT_TILT_DEG = 3.0
#: A support holding less than this share of the scan is left in it (too few points to
#: change a fitness or a likelihood ratio).
MIN_SUPPORT_SHARE = 0.01


@dataclass(frozen=True)
class Candidate:
    """One pose hypothesis and how well it explains the scan."""

    model2scanner: np.ndarray
    fitness: float
    inlier_rmse_mm: float
    coverage: float
    seen_through: float
    cost: float  # truncated mean squared scan-to-model residual (mm^2)
    sigma_mm: float  # robust std of its scan-to-model residuals
    inside: float = float("nan")  # share of scan points inside the model's solid, beyond the gate
    evidence: float = 0.0  # (cost - best cost) / sigma^2: the per-point evidence against it
    likelihood_ratio: float = 0.0  # 2 log LR against the best: evidence x effective points

    def to_dict(self) -> dict[str, Any]:
        return {
            "model2scanner": self.model2scanner,
            "fitness": self.fitness,
            "inlier_rmse_mm": self.inlier_rmse_mm,
            "coverage": self.coverage,
            "seen_through": self.seen_through,
            "inside": self.inside,
            "cost_mm2": self.cost,
            "residual_sigma_mm": self.sigma_mm,
            "evidence": self.evidence,
            "likelihood_ratio": self.likelihood_ratio,
        }


def pose_distance(model: Model, a: np.ndarray, b: np.ndarray) -> float:
    """RMS displacement of the model's points between two poses: how different they are."""
    pts = model.pose_samples()
    diff = apply_transform(a, pts) - apply_transform(b, pts)
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))


def symmetric_distance(model: Model, a: np.ndarray, b: np.ndarray, sym: Symmetries) -> float:
    """The pose distance up to the model's symmetries: the least over b's equivalents."""
    return min(pose_distance(model, a, B) for B in sym.equivalents(b))


class Scorer:
    """Scores poses against one scan (its residuals cached per pose)."""

    def __init__(
        self,
        model: Model,
        scan: np.ndarray,
        viewpoint: np.ndarray,
        stats: ScanStats,
        noise_mm: float | None = None,
        max_points: int = 3000,
        sample_mm: float | None = None,
        voxel: float = 0.0,
        view_known: bool = True,
        tree: cKDTree | None = None,
    ):
        self.model, self.viewpoint, self.stats, self.noise_mm = model, viewpoint, stats, noise_mm
        self.voxel, self.view_known = voxel, view_known
        self.scan = scan  # the whole scan, for coverage (its k-d tree built when first asked,
        # unless ``tree`` was built over this very scan)
        self.points = subsample(scan, max_points)
        self.sample_mm = sample_mm or max(2.0 * stats.spacing_mm, model.scale_mm / 50.0)
        self._res: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._effect: dict[tuple[int, float], tuple[np.ndarray, float]] = {}
        self._scan_tree = tree

    def residuals(self, T: np.ndarray) -> np.ndarray:
        """The scan points' distances to the model surface at pose T (cached per pose)."""
        key = id(T)
        if key not in self._res:
            d = self.model.distance(apply_transform(invert_transform(T), self.points))
            self._res[key] = (T, d)  # the pose is kept with them: its id stays its own
        return self._res[key][1]

    def coverage_distances(self, T: np.ndarray) -> np.ndarray:
        """The distances of the model samples the scanner should see at T to the scan."""
        vis = visible_samples(self.model, T, self.viewpoint, self.sample_mm)[0]
        return self._tree().query(vis)[0] if len(vis) else np.zeros(0)

    def _tree(self) -> cKDTree:
        self._scan_tree = scan_tree(self.scan, self._scan_tree)
        return self._scan_tree

    def design_effect(self, T: np.ndarray, gate: float) -> float:
        """How many scan points count as one independent measurement at pose T (at least 1):
        the sum of squares of the signed residuals' sums over cells of ``DESIGN_CELL_SHARE``
        of the model's size, over the sum of their squares. Independent noise gives 1;
        residuals that run together (a model that differs from the part, structured noise)
        give more. Residuals are clipped at the gate, so outliers do not count."""
        key = (id(T), gate)
        if key in self._effect:
            return self._effect[key][1]
        p = apply_transform(invert_transform(T), self.points)
        r = np.clip(self.model.signed_distance(p), -gate, gate)
        cells = np.floor(p / (DESIGN_CELL_SHARE * self.model.scale_mm)).astype(np.int64)
        sums = np.bincount(np.unique(cell_keys(cells), return_inverse=True)[1].ravel(), r)
        effect = max(1.0, float(np.sum(sums**2) / max(float(np.sum(r**2)), 1e-300)))
        self._effect[key] = (T, effect)  # the pose is kept with it: its id stays its own
        return effect

    def log_lr(
        self, T: np.ndarray, others: list[np.ndarray], sigma: float, max_points: int = 1000
    ) -> list[float]:
        """2 log LR of each of the other poses against T, as :meth:`candidates` has it: the
        truncated residuals' mean difference, here over ``max_points`` of the scorer's
        (random) points, times the scan's effective number of points at T."""
        gate = 3.0 * sigma
        n = len(self.points) / self.design_effect(T, gate)
        sub = self.points[:max_points]
        base = float(np.mean(np.minimum(self.residuals(T)[:max_points], gate) ** 2))
        out = []
        for P in others:
            d = self.model.distance(apply_transform(invert_transform(P), sub))
            out.append(n * (float(np.mean(np.minimum(d, gate) ** 2)) - base) / sigma**2)
        return out

    def noise(self, poses: list[np.ndarray]) -> tuple[float, float]:
        """(sigma, gate): the noise the gate is built on, from the best-fitting pose's
        residuals and the scan's own (or the scanner's given) noise."""
        fit = min(1.4826 * float(np.median(self.residuals(T))) for T in poses)
        own = self.stats.noise_mm if self.noise_mm is None else self.noise_mm
        sigma = max(fit, own, 1e-4 * self.model.scale_mm)
        return sigma, 3.0 * sigma

    def candidates(
        self, poses: list[np.ndarray], full: bool = True
    ) -> tuple[list[Candidate], float]:
        """Every pose scored, best (lowest cost) first, with the evidence against each; and
        sigma. ``full`` False (a screen) leaves coverage, free space and the likelihood
        ratio out (NaN)."""
        sigma, gate = self.noise(poses)
        cover = gate + 2.0 * max(self.stats.spacing_mm, 0.5 * self.sample_mm)
        out = []
        for T in poses:
            d = self.residuals(T)
            inl = d < gate
            coverage = through = deep = float("nan")
            if full:
                e = self.coverage_distances(T)
                coverage = float(np.mean(e < cover)) if len(e) else 0.0
                solid = inside(self.model, T, self.points)
                deep = float(np.mean(solid & ~inl))
            if full and self.view_known:
                # a violation is a scan point that the model itself would hide, clearly (two
                # voxels, and the gate measured along the rays) behind the surface in front,
                # and that lies on the model's surface or inside its solid: a wrong pose that
                # puts the scan on faces turned away, or a model that fills space the scanner
                # saw into. Points off the surface outside the solid, rays that graze an edge
                # and rays within two pixel footprints of one of the posed model's depth edges
                # (flying pixels) are not.
                hidden = seen_through(
                    self.model,
                    T,
                    self.points,
                    self.viewpoint,
                    gate,
                    edge_mm=EDGE_SPACINGS * self.stats.spacing_mm,
                    floor=2 * self.voxel,
                )
                through = float(np.mean(hidden & (inl | solid)))
            out.append(
                Candidate(
                    model2scanner=T,
                    fitness=float(inl.mean()),
                    inlier_rmse_mm=float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else np.inf,
                    coverage=coverage,
                    seen_through=through,
                    cost=float(np.mean(np.minimum(d, gate) ** 2)),
                    inside=deep,
                    sigma_mm=1.4826 * float(np.median(d)),
                )
            )
        out.sort(key=lambda c: c.cost)
        best = out[0].cost
        n = len(self.points) / self.design_effect(out[0].model2scanner, gate) if full else np.nan
        return [
            Candidate(
                **{
                    **c.__dict__,
                    "evidence": (c.cost - best) / sigma**2,
                    "likelihood_ratio": n * (c.cost - best) / sigma**2,
                }
            )
            for c in out
        ], sigma


def merge(
    model: Model, candidates: list[Candidate], sym: Symmetries, min_mm: float, keep=None
) -> list[Candidate]:
    """Distinct candidates, best first: a candidate within ``min_mm`` of a better one, up to
    the model's symmetries, is the same answer and is dropped (``keep`` always stays)."""
    out: list[Candidate] = []
    for c in candidates:
        if c.model2scanner is keep or all(
            symmetric_distance(model, c.model2scanner, k.model2scanner, sym) > min_mm
            for k in out
            if k.model2scanner is not keep
        ):
            out.append(c)
    return out


@dataclass(frozen=True)
class PoseStd:
    """The predicted std of a pose from the surfaces the scan saw."""

    rotation_deg: float  # the largest over directions
    translation_mm: float  # of the model centroid, the largest over directions
    outline_held_directions: int  # directions the surfaces leave free (held by the outline)

    def __str__(self) -> str:
        return (
            f"rotation {self.rotation_deg:.3f} deg, translation {self.translation_mm:.3f} mm, "
            f"{self.outline_held_directions} directions held by the outline"
        )

    @classmethod
    def from_dict(cls, d: dict) -> PoseStd | None:
        if not d:
            return None
        return cls(
            float(d["rotation_deg"]), float(d["translation_mm"]), int(d["outline_held_directions"])
        )


def surface_information(model: Model, scan: np.ndarray, T: np.ndarray, viewpoint) -> np.ndarray:
    """The 6x6 information matrix of the pose at T over (w [rad], v [mm]) from up to
    ``FINISH_POINTS`` of the scan: the exact-surface fit's (mesh models) or the point-to-plane
    information of the model's samples (cloud models)."""
    pts = subsample(scan, FINISH_POINTS)
    if model.mesh is not None:
        return SurfaceObjective(model, pts, viewpoint).linearise(T)[0]
    p = apply_transform(invert_transform(T), pts)
    dist, idx = model.tree().query(p)
    nrm = model.normals[idx]
    sigma = max(1.4826 * float(np.median(dist)), 1e-4 * model.scale_mm)
    inl = dist < 3 * sigma
    J = np.hstack([np.cross(p[inl] - model.centroid, nrm[inl]), nrm[inl]])
    return J.T @ J / sigma**2


def pose_std(model: Model, scan: np.ndarray, T: np.ndarray, viewpoint, H=None) -> PoseStd:
    """Predicted std of the pose from the surfaces the scan saw: rotation (deg) and the model
    centroid's position (mm), the largest over directions.

    From the information matrix ``H`` at T (:func:`surface_information`, computed when not
    given). Directions the visible surfaces leave free (``outline_held_directions``, held by
    the outline alignment instead) are left out of the two stds.
    """
    H = surface_information(model, scan, T, viewpoint) if H is None else H
    Di, vals, vecs, strong = pose_directions(H, model.scale_mm)
    cov = Di @ (vecs[:, strong] / vals[strong]) @ vecs[:, strong].T @ Di
    return PoseStd(
        rotation_deg=float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(cov[:3, :3]).max(), 0)))),
        translation_mm=float(np.sqrt(max(np.linalg.eigvalsh(cov[3:, 3:]).max(), 0))),
        outline_held_directions=int((~strong).sum()),
    )


@dataclass(frozen=True)
class Support:
    """The scan points off the posed model that lie on a plane the part rests on."""

    share: float  # of the scan points
    plane: np.ndarray  # (a, b, c, d): a x + b y + c z + d = 0 in S, the normal toward the scanner
    thickness: float  # its points lie within this of the plane
    gate: float  # and beyond this from the model

    def to_dict(self) -> dict[str, Any]:
        return {"share": self.share, "plane": self.plane}

    def on(self, model: Model, T: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Which of the points lie on the support: within its thickness of its plane and
        beyond the gate from the model posed at T."""
        near = np.abs(points @ self.plane[:3] + self.plane[3]) < self.thickness
        idx = np.flatnonzero(near)
        off = model.distance(apply_transform(invert_transform(T), points[idx])) >= self.gate
        near[idx[~off]] = False
        return near


def find_support(
    model: Model,
    T: np.ndarray,
    points: np.ndarray,
    residuals: np.ndarray,
    gate: float,
    viewpoint,
    seed: int = 0,
    thickness: float | None = None,
) -> Support | None:
    """The points of a scan off the posed model that are the table or belt the part rests on
    (what is left of it after a user's crop), or None.

    Among the points beyond the gate from the model, the plane that holds the most (RANSAC,
    within ``thickness``: three of the scan's own noise stds; the gate when not given), or
    failing that the next (``SUPPORT_PLANES`` in all), is the part's support when

    - the posed part rests on it: the model lies on the scanner's side of it and touches it,
      within the gate, with one of its stable faces on it (within ``SUPPORT_TILT_DEG``);
    - its points lie in the open: at most ``MAX_SUPPORT_HIDDEN`` of them where the posed
      model would hide them (:func:`~iiir.registration.visibility.seen_through`).

    A face of the part itself is no support: the part lies behind its own faces, seen from
    the scanner, so a wrong pose that leaves one of them off the model is not excused; nor
    is a model smaller than the part (its faces lie behind the plane of the scan's extra
    surface, or it hides that surface's points)."""
    off = np.flatnonzero(residuals >= gate)
    thickness = gate if thickness is None else min(thickness, gate)
    view = views_array(viewpoint).mean(axis=0)
    pts = apply_transform(T, model.mesh[0] if model.mesh is not None else model.points)
    # a plane the posed part rests on touches it at a stable face: unless enough of the points
    # off the model lie near one of those faces' planes, there is none (no RANSAC)
    faces = _stable_faces(model) @ T[:3, :3].T
    if not len(off) or not len(faces):
        return None
    near = np.abs(points[off] @ faces.T - (pts @ faces.T).max(axis=0)) < gate + thickness
    if near.sum(axis=0).max() < MIN_SUPPORT_SHARE * len(points):
        return None
    rng = np.random.default_rng(seed)
    for _ in range(SUPPORT_PLANES):
        if len(off) < 3:
            return None
        plane, idx = ransac_plane(points[off], thickness, SUPPORT_RANSAC_ITERATIONS, rng)
        if plane[:3] @ view + plane[3] < 0:
            plane = -plane
        on = points[off[idx]]
        height = pts @ plane[:3] + plane[3]
        if (
            -gate <= height.min() <= gate
            and resting_cosine(model, T, plane[:3]) >= np.cos(np.radians(SUPPORT_TILT_DEG))
            and np.mean(seen_through(model, T, on, viewpoint, gate)) <= MAX_SUPPORT_HIDDEN
        ):
            return Support(len(on) / len(points), plane, thickness, gate)
        off = np.delete(off, idx)  # not the support: the next plane
    return None


def ransac_plane(
    points: np.ndarray, thickness: float, iterations: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The plane that holds the most points within ``thickness`` among ``iterations`` planes
    through three points drawn by ``rng`` (the first of equals), refitted by least squares to
    those points: ((a, b, c, d) with a unit normal, the indices of the points within
    ``thickness`` of it). The same generator gives the same plane in every process; Open3D's
    ``segment_plane`` draws over threads, and on the same points and seed its plane differed
    between processes."""
    tri = points[rng.integers(len(points), size=(iterations, 3))]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1)
    good = length > 0
    if not good.any():
        return np.array([0.0, 0.0, 1.0, -float(points[0, 2])]), np.arange(len(points))
    normal = normal[good] / length[good, None]
    d = -np.einsum("ij,ij->i", normal, tri[good, 0])
    held = np.count_nonzero(np.abs(points @ normal.T + d) < thickness, axis=0)
    k = int(np.argmax(held))
    inl = points[np.abs(points @ normal[k] + d[k]) < thickness]
    centre = inl.mean(axis=0)
    n = np.linalg.svd(inl - centre, full_matrices=False)[2][-1] if len(inl) >= 3 else normal[k]
    plane = np.append(n, -n @ centre)
    return plane, np.flatnonzero(np.abs(points @ plane[:3] + plane[3]) < thickness)


def _stable_faces(model: Model) -> np.ndarray:
    """(K, 3) the outward normals of the model's stable faces, in the model frame."""
    return np.array([p.face_normal_in_model for p in model.stable_poses()]).reshape(-1, 3)


def resting_cosine(model: Model, T: np.ndarray, up: np.ndarray) -> float:
    """How nearly the model posed at T rests on a stable face on a plane whose unit normal
    ``up`` points away from it: the largest cosine between a face's outward normal and
    ``-up`` (1 lying flat; -1 where it has no stable face)."""
    faces = _stable_faces(model)
    return float(np.max(-(faces @ T[:3, :3].T) @ up)) if len(faces) else -1.0


def slides(model: Model, T: np.ndarray, H: np.ndarray, distance_mm: float) -> list[np.ndarray]:
    """T moved both ways along each direction that the visible surfaces leave free (the
    outline-held directions of the information ``H`` at T, :func:`pose_std`), each by
    ``distance_mm`` of RMS displacement over the model (:func:`pose_distance`): poses that
    only the scan's outline tells from T; none where the surfaces leave no direction free
    (and for cloud models)."""
    if model.mesh is None:
        return []
    Di, _, vecs, strong = pose_directions(H, model.scale_mm)
    out = []
    for e in vecs[:, ~strong].T:
        xi = Di @ e
        unit = pose_distance(model, apply_step(xi, T, model.centroid), T)
        xi = xi * distance_mm / max(unit, 1e-300)
        out += [apply_step(xi, T, model.centroid), apply_step(-xi, T, model.centroid)]
    return out


def _turn_deg(a: np.ndarray, b: np.ndarray, sym: Symmetries | None = None) -> float:
    """The angle (deg) of the rotation between two poses, the least over b's equivalents
    under the model's symmetries."""
    options = [b] if sym is None else sym.equivalents(b)
    return float(np.degrees(min(rotation_angle(a[:3, :3], B[:3, :3]) for B in options)))


def decide(
    model: Model,
    candidates: list[Candidate],
    std: PoseStd,
    stats: ScanStats,
    sigma: float,
    own: Candidate | None = None,
    noise_mm: float | None = None,
    refined_sigma_mm: float | None = None,
    slide_log_lr: Callable[[], float] = lambda: np.inf,
    sym: Symmetries | None = None,
) -> tuple[str, str]:
    """The status rules: ``failed``, ``ambiguous`` or ``ok``.

    ``candidates`` are distinct up to the model's symmetries, best first;
    ``own`` is the method's own pose when it differs from the best (the
    paper's pipeline is graded, never replaced). Failed: the pose leaves more
    of the scan unexplained than the scan's own outliers and a margin, covers
    too little of what the scanner should see, is seen through, or its
    residuals are far above the noise; or a clearly better pose exists.
    Ambiguous: a clearly different pose (not a symmetry of the model) explains
    the scan as well (the likelihood ratio against it is below ``MIN_LOG_LR``, or
    ``MIN_TWIN_LOG_LR`` for a rival turned by more than ``TWIN_TURN_DEG``, up to the
    model's symmetries ``sym``),
    or the scan does not pin the pose down: the predicted std is too large, or the pose
    moved along the directions the surfaces leave free (``slide_log_lr``, asked only once
    the rules before it pass: the least 2 log LR of such moves, :func:`slides`) explains the
    scan as well. ``refined_sigma_mm`` is the
    residual noise of the best refinement of ``own`` (not a rival of it): where it fits and
    ``own`` does not, the reason says that the pose is near the fit, not that the model
    does not match.
    """
    best = candidates[0]
    own = own or best
    own_noise = stats.noise_mm if noise_mm is None else noise_mm
    ratio_limit = MAX_NOISE_RATIO if noise_mm is None else MAX_KNOWN_NOISE_RATIO
    limit = ratio_limit * max(own_noise, 1e-9)
    if own.sigma_mm > limit and refined_sigma_mm is not None and refined_sigma_mm <= limit:
        return "failed", (
            f"residuals of {own.sigma_mm:.3g} mm are {own.sigma_mm / own_noise:.1f} times the "
            f"scan's noise ({own_noise:.3g} mm): the pose is near a fit, not on it (a "
            f"refinement of it leaves {refined_sigma_mm:.3g} mm)"
        )
    if own.sigma_mm > limit:
        return "failed", (
            f"residuals of {own.sigma_mm:.3g} mm are {own.sigma_mm / own_noise:.1f} times the "
            f"scan's noise ({own_noise:.3g} mm): the model does not match the scan"
        )
    need = max(MIN_FITNESS, 1.0 - stats.outlier_fraction - FITNESS_MARGIN)
    if own.fitness < need:
        return "failed", (
            f"only {own.fitness:.1%} of the scan lies on the model (at least {need:.1%} needed: "
            f"the scan's own outliers are {stats.outlier_fraction:.1%})"
        )
    if own.coverage < MIN_COVERAGE:
        return "failed", f"the scan covers only {own.coverage:.0%} of the visible model"
    if np.isfinite(own.seen_through) and own.seen_through > MAX_SEEN_THROUGH:
        return "failed", (
            f"{own.seen_through:.0%} of the scan lies where the posed model would hide it"
        )
    if own is not best and own.evidence >= MIN_EVIDENCE:
        return "failed", f"a clearly better pose exists (evidence {own.evidence:.2f})"
    rivals = [
        c
        for c in candidates
        if c is not own
        and c.likelihood_ratio - own.likelihood_ratio
        < (
            MIN_TWIN_LOG_LR
            if _turn_deg(own.model2scanner, c.model2scanner, sym) > TWIN_TURN_DEG
            else MIN_LOG_LR
        )
    ]
    if rivals:
        return "ambiguous", (
            f"{len(rivals) + 1} clearly different poses explain the scan equally well"
        )
    slide = slide_log_lr()
    if slide < MIN_LOG_LR:
        return "ambiguous", (
            "the scan's geometry does not pin the pose down: moved along the directions its "
            f"surfaces leave free, the model explains it as well (2 log LR {slide:.1f})"
        )
    if not (
        std.translation_mm <= MAX_POSE_STD_SHARE * model.scale_mm
        and std.rotation_deg <= MAX_POSE_STD_DEG
    ):
        return "ambiguous", "the scan's geometry does not pin the pose down"
    return "ok", ""
