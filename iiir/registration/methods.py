"""The registration methods, by name, and :func:`register`, which runs one and grades its answer.

``general`` (the default without a belt)
    the view search of :mod:`iiir.registration.search`: the model seen from
    every side, scored on distance fields, the best hypotheses aligned and
    refined. Needs nothing but the scan and the model: any scanner, any frame.
``prior`` (the default when the cell's belt is given)
    the belt prior: a part resting on the belt has only x, y and yaw per
    stable face; the same search restricted to those.
``fast``
    FPFH features with Fast Global Registration (Open3D), then iiir's
    refinement; the view search's poses stand beside it as rivals.
``paper``
    the paper's pipeline as Open3D's tutorial runs it: FPFH, RANSAC on
    feature matches (100000 iterations, 0.999 confidence), point-to-plane
    ICP. Its pose is graded as it is, never replaced, against the view
    search's poses as rivals.

Every method gets the same cleaned scan, the same viewpoint and normals, the
same voxel and the same verification (:mod:`iiir.registration.verify`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from iiir.frames import (
    apply_transform,
    check_points,
    check_transform,
    invert_transform,
    make_transform,
)
from iiir.registration import prepared
from iiir.registration.model import Model, scan_tree
from iiir.registration.native import quiet_open3d
from iiir.registration.result import RegistrationResult
from iiir.registration.scanstats import (
    ESTIMATED,
    FROM_GRID,
    MIN_GRID_ORDER,
    ORIGIN,
    ScanStats,
    estimate_viewpoint,
    grid_elsewhere,
    grid_order,
    grid_viewpoint,
    scan_stats,
)
from iiir.registration.search import align_batch, belt_hypotheses, global_hypotheses
from iiir.registration.steps import fgr, measured, paper_pipeline, prepare_scan, refine_icp
from iiir.registration.surface import LOOSE_SHARE, refine_surface
from iiir.registration.symmetry import Symmetries, canonical, model_symmetries
from iiir.registration.verify import (
    FINISH_POINTS,
    MAX_SEEN_THROUGH,
    MIN_EVIDENCE,
    MIN_SUPPORT_SHARE,
    Candidate,
    Scorer,
    Support,
    decide,
    find_support,
    merge,
    pose_distance,
    pose_std,
    resting_cosine,
    slides,
    surface_information,
    symmetric_distance,
)

#: The belt prior's tolerances: a pose rests on the belt when its lowest point is within
#: this share of the model's size of the belt and its resting face within this tilt of level.
BELT_HEIGHT_SHARE, BELT_TILT_TOL_DEG = 0.03, 3.0
#: Poses whose model points differ by less than this share of the model's size (RMS) are
#: the same pose.
DISTINCT_POSE_SHARE = 0.04
#: Contenders are refined on this many scan points; the best is then finished on all of the
#: scan, up to ``FINISH_POINTS``.
CONTENDER_POINTS = 1500
#: A method's own pose counts as its refinement's only within this share of the model's
#: size; farther, a clearly better refinement grades it ``failed`` (right basin, imprecise).
SAME_POSE_SHARE = 0.007
#: A pose comes close to the best, and is refined beside it, within this evidence (three
#: times the ambiguity margin): contenders on the screen, turned twins, the viewpoint's
#: other side.
CLOSE_EVIDENCE = 3 * MIN_EVIDENCE
#: A scan more than this many times larger or smaller than the model is taken to be in
#: other units: a single view of a part spans a share of it, not a hundredth or a hundredfold.
MAX_SIZE_RATIO = 100.0
#: The pose is pinned down along the directions its surfaces leave free when moving it by
#: this share of the model's size (RMS) along them is clearly worse (twice the share at which
#: two poses are other answers: the outline of a scan with the stereo twin's noise tells a
#: move of half of it only weakly).
SLIDE_SHARE = 2 * DISTINCT_POSE_SHARE
#: At most this many turned twins of the best pose are refined (the half turns about the
#: three axes of a nearly box-symmetric part).
MAX_TURNS = 3
#: A pose's twins are its turns by these angles about the model's axes.
TWIN_ANGLES = (90.0, 180.0, 270.0)
#: A turn is a near-symmetry of the model when the turned model lies on itself within this
#: share of its size (RMS): the panel's half turns (0.001; its quarter turns 0.06 to 0.21,
#: the bunny's turns 0.055 and more; one-off, the test checks only which turns pass).
NEAR_TWIN_SHARE = 0.02
#: Twins are refined for the best pose, and again for a new best after finishing (at most
#: this many rounds).
TWIN_ROUNDS = 2
#: A turned twin (not a near-symmetry) stops after its first surface fit when the evidence
#: against it is then above this (ten times the close margin). In the 30-seed study (one-off,
#: 482 such twins) none that ended within an evidence of 1 of the best had more than 1.72
#: after its first fit; the bunny's have about 7.
HOPELESS_TWIN_EVIDENCE = 10 * CLOSE_EVIDENCE
#: A contender's first surface fit is cut short, and the hopeless test above asked at once,
#: where its residuals' std is still above this many times the scan's noise after
#: ``GIVE_UP_AFTER`` iterations. Of the contenders and twins of 50 scans (the real bunny and
#: its crops 8, depth-camera twin 24, stereo twin 18; one-off), those that ended within an
#: evidence of 1 of the best had at most 1.5 times the noise by then, within 3 at most 4.0
#: times; the hopeless ones of the real bunny 24 to 130 times it (their evidence 6.5 and
#: more).
GIVE_UP_NOISE = 15.0


@dataclass(frozen=True)
class Problem:
    """What every method receives: the same cleaned scan, viewpoint, voxel and statistics."""

    model: Model
    scan: np.ndarray  # cleaned, in the scan frame
    viewpoint: np.ndarray  # (K, 3) the scanner's camera centre(s) in the scan frame
    voxel: float
    seed: int
    stats: ScanStats
    belt2scanner: np.ndarray | None = None
    noise_mm: float | None = None
    view_known: bool = True  # given, or the scan frame's origin: not estimated from surfaces
    tree: cKDTree | None = None  # over the scan, when built already (a scorer checks it is)

    def scorer(self, max_points: int = 3000) -> Scorer:
        return Scorer(
            self.model,
            self.scan,
            self.viewpoint,
            self.stats,
            self.noise_mm,
            max_points=max_points,
            voxel=self.voxel,
            view_known=self.view_known,
            tree=self.tree,
        )


@dataclass(frozen=True)
class Proposal:
    """A method's hypotheses to be settled and graded, and its own answer if it has one."""

    hypotheses: list[np.ndarray]
    own: np.ndarray | None = None
    contenders: int = 3  # hypotheses refined finely however the screen ranks them
    extra: tuple[np.ndarray, ...] = ()  # the method's own poses: refined beside the contenders
    turns: bool = False  # also refine the answer's turned twin (a near-symmetric part's)
    viewpoint: np.ndarray | None = None  # the viewpoint the method settled on, if it chose one
    # with the viewpoint estimated: the other side's viewpoint and hypotheses, settled too when
    # they come close on the screen (see _solve)
    other_side: tuple[np.ndarray, list[np.ndarray]] | None = None


def principal_turns(model: Model, angles=(90.0, 180.0, 270.0, -20.0, -10.0, 10.0, 20.0)):
    """Turns about the model's axes (a CAD model's own, else its principal axes) through its
    centroid: composed with a pose, the quarter and half turns are the poses a (near-)symmetric
    part is most easily confused with; the small ones probe neighbouring basins."""
    c = model.centroid
    if model.mesh is not None:
        axes = np.eye(3)
    else:
        _, _, axes = np.linalg.svd(model.pose_samples() - c, full_matrices=False)
    turns = []
    for axis in axes:
        for angle in angles:
            R = Rotation.from_rotvec(np.radians(angle) * axis).as_matrix()
            turns.append(make_transform(R, c - R @ c))
    return turns


def _turned(pr: Problem, T: np.ndarray) -> list[np.ndarray]:
    """The quarter and half turns of a pose about the model's axes, aligned (in one batch)."""
    turns = np.stack([T @ R for R in principal_turns(pr.model, TWIN_ANGLES)])
    R, t = align_batch(pr.model, pr.scan, turns[:, :3, :3], turns[:, :3, 3], pr.voxel, seed=pr.seed)
    return [make_transform(R[i], t[i]) for i in range(len(R))]


def near_twins(model: Model) -> np.ndarray:
    """Which of the turns of :func:`_turned` are near-symmetries of the model: the turned
    model lies on itself within ``NEAR_TWIN_SHARE`` of its size (RMS), as a plate with a
    boss does under its half turns, and the turn is not one of the model's own symmetries
    (another pose, not the same one; cached)."""
    c = model.cache()
    if "near_twins" not in c:
        P, sym = model.pose_samples(), model_symmetries(model)
        other = DISTINCT_POSE_SHARE * model.scale_mm
        c["near_twins"] = np.array(
            [
                np.sqrt(np.mean(model.distance(apply_transform(R, P)) ** 2))
                < NEAR_TWIN_SHARE * model.scale_mm
                and symmetric_distance(model, R, np.eye(4), sym) > other
                for R in principal_turns(model, TWIN_ANGLES)
            ]
        )
    return c["near_twins"]


def _general(pr: Problem) -> Proposal:
    if pr.view_known:
        hyps, _ = global_hypotheses(
            pr.model, pr.scan, [pr.viewpoint.mean(axis=0)], pr.voxel, 8, pr.seed
        )
        return Proposal(hyps, turns=True)
    # the estimate's side of the scan is a guess: sweep from both sides of its axis; the
    # refinement casts rays from the viewpoint, so each side's hypotheses are settled from
    # their own side
    c = pr.scan.mean(axis=0)
    v = pr.viewpoint.mean(axis=0)
    views = [v, 2 * c - v]
    hyps, which = global_hypotheses(pr.model, pr.scan, views, pr.voxel, 8, pr.seed)
    side = [[T for T, k in zip(hyps, which, strict=True) if k == j] for j in (0, 1)]
    first = which[0]
    other = (views[1 - first][None], side[1 - first]) if side[1 - first] else None
    return Proposal(side[first], turns=True, viewpoint=views[first][None], other_side=other)


def _with_rivals(pr: Problem, hypotheses: list[np.ndarray], own=None) -> Proposal:
    """A feature-based method's hypotheses, with the view search's as rivals: verification can
    only tell a wrong pose from the right one when the right one is among the candidates, and
    feature matching alone often does not find it (notebook 02).

    The method's poses are refined beside the view search's own contenders, which are chosen
    as the view search alone chooses them: a method's pose, already refined, would otherwise
    outrank the search's coarse poses on the screen and push the right one out."""
    return replace(_general(pr), own=own, extra=tuple(hypotheses))


def _fast(pr: Problem) -> Proposal:
    first = fgr(pr.model, pr.scan, pr.voxel, pr.seed, pr.viewpoint)
    return _with_rivals(pr, [refine_icp(pr.model, pr.scan, first, pr.voxel, (1.0,), 15)])


def _paper(pr: Problem) -> Proposal:
    own = paper_pipeline(pr.model, pr.scan, pr.voxel, pr.seed, pr.viewpoint)
    base = refine_icp(pr.model, pr.scan, own, pr.voxel, (1.0,), 15)
    return _with_rivals(pr, [base], own=own)


def _prior(pr: Problem) -> Proposal:
    # the sweep covers every yaw of every stable face, so a near-symmetric twin of the winner
    # is among the distinct hypotheses whenever it explains the scan nearly as well
    hyps = belt_hypotheses(pr.model, pr.scan, pr.belt2scanner, pr.voxel, keep=4, seed=pr.seed)
    return Proposal(hyps, contenders=2)


@dataclass(frozen=True)
class MethodSpec:
    propose: Callable[[Problem], Proposal]
    needs_belt: bool
    summary: str


METHODS: dict[str, MethodSpec] = {
    "general": MethodSpec(_general, False, "view search over every side of the model (default)"),
    "prior": MethodSpec(_prior, True, "belt prior: x, y and yaw per stable face (needs a belt)"),
    "fast": MethodSpec(_fast, False, "FPFH + Fast Global Registration, graded against rivals"),
    "paper": MethodSpec(_paper, False, "the paper's FPFH + RANSAC + point-to-plane ICP, graded"),
}


def default_method(belt2scanner: np.ndarray | None) -> str:
    """``prior`` when the belt is known, else ``general``."""
    return "prior" if belt2scanner is not None else "general"


def refine(pr: Problem, T: np.ndarray, go_on=None) -> np.ndarray:
    """A contender's refinement: the exact-surface refinement for mesh models, on
    ``CONTENDER_POINTS`` of the scan and to ``LOOSE_SHARE`` of the noise (enough to rank
    contenders; the best is finished in :func:`settle`), fine ICP otherwise. ``go_on`` (mesh
    models) may stop it after its first surface fit, and is asked early where that fit's
    residuals stay above ``GIVE_UP_NOISE`` times the scan's noise
    (:func:`~iiir.registration.surface.refine_surface`)."""
    if pr.model.mesh is None:
        return refine_icp(pr.model, pr.scan, T, pr.voxel, (0.5, 0.25), 30)
    noise = pr.stats.noise_mm if pr.noise_mm is None else pr.noise_mm
    return refine_surface(
        pr.model,
        pr.scan,
        T,
        pr.viewpoint,
        go_on=go_on,
        max_points=CONTENDER_POINTS,
        converged_share=LOOSE_SHARE,
        give_up_mm=GIVE_UP_NOISE * noise,
    )[0]


def refine_distinct(
    pr: Problem,
    poses: list[np.ndarray],
    sym: Symmetries,
    done: list[np.ndarray] = (),
    hopeless: tuple[Scorer, np.ndarray] | None = None,
) -> list[np.ndarray]:
    """The poses refined finely, in order, leaving out any that reaches a pose already refined
    (within ``DISTINCT_POSE_SHARE``, up to the model's symmetries), here or in ``done``:
    grading would merge it with that one. A mesh model's refinement stops such a pose after
    its first surface fit; with ``hopeless`` (a scorer and the best pose, or None for the best
    of those refined here so far), also one that the evidence then puts more than
    ``HOPELESS_TWIN_EVIDENCE`` behind the best (it is kept as it is)."""
    known, fine = list(done), []

    def new(T: np.ndarray) -> bool:
        return _distinct(pr, T, known, sym)

    def go_on(T: np.ndarray) -> bool:
        if not new(T):
            return False
        if hopeless is None:
            return True
        scorer, best = hopeless
        if best is None:
            if not fine:
                return True
            best = _best(scorer, fine)
        return _evidence(scorer, [best, T], T) <= HOPELESS_TWIN_EVIDENCE

    for T in poses:
        T = refine(pr, T, go_on=go_on)
        if new(T):
            known.append(T)
            fine.append(T)
    return fine


def _best(scorer: Scorer, poses: list[np.ndarray]) -> np.ndarray:
    """The pose of the lowest residual cost (no coverage or free-space checks)."""
    return scorer.candidates(poses, full=False)[0][0].model2scanner


def _distinct(pr: Problem, T: np.ndarray, poses: list[np.ndarray], sym: Symmetries) -> bool:
    """Whether T is another answer than each of the poses (``DISTINCT_POSE_SHARE``, up to the
    model's symmetries)."""
    same = DISTINCT_POSE_SHARE * pr.model.scale_mm
    return all(symmetric_distance(pr.model, T, P, sym) > same for P in poses)


def _twins(
    pr: Problem,
    screen: Scorer,
    scorer: Scorer,
    fine: list[np.ndarray],
    best: np.ndarray,
    sym: Symmetries,
):
    """The poses and the quarter and half turns of ``best`` (aligned), refined in the order
    the screen ranks them, leaving out any that is the same answer as one of the poses: the
    first always, each next one while the last one refined comes within three times the
    ambiguity margin of the best (``MAX_TURNS`` at most). A twin that is not a near-symmetry
    stops after its first surface fit when the evidence then puts it more than
    ``HOPELESS_TWIN_EVIDENCE`` behind the best. A near-symmetric part's turns all explain
    the scan about equally well and the right pose may be any of them; a part without such
    twins stops after one. The turns that are near-symmetries of the model
    (:func:`near_twins`) come first and are all refined: the screen's coarse poses cannot
    rank them."""
    turned = _turned(pr, best)
    near = {id(T) for T, n in zip(turned, near_twins(pr.model), strict=True) if n}
    ranked, _ = screen.candidates(turned, full=False)
    # a near-symmetry's twin first: on a partial view the screen can rank a quarter turn
    # of a near-square plate above the half turn that is the right pose
    ranked.sort(key=lambda c: id(c.model2scanner) not in near)
    go_on = True  # the first always; the next while the last one refined came close
    for k, c in enumerate(c for c in ranked if _distinct(pr, c.model2scanner, fine, sym)):
        if not (go_on or id(c.model2scanner) in near):
            break
        hopeless = None if id(c.model2scanner) in near else (scorer, best)
        new = refine_distinct(pr, [c.model2scanner], sym, done=fine, hopeless=hopeless)
        fine = fine + new
        if k + 1 == MAX_TURNS:
            break
        go_on = bool(new) and _evidence(scorer, fine, new[0]) < CLOSE_EVIDENCE
    return fine


def _evidence(scorer: Scorer, poses: list[np.ndarray], T: np.ndarray) -> float:
    """The evidence against T, one of the poses, on the scorer's residuals."""
    return next(c.evidence for c in scorer.candidates(poses, False)[0] if c.model2scanner is T)


def settle(pr: Problem, proposal: Proposal) -> tuple[list[Candidate], float, Scorer]:
    """Screen the (coarsely aligned) hypotheses, refine the contenders finely, score all.

    Contenders are the ``contenders`` best on the screen and any within three
    times the ambiguity margin of the best (four at most), then the method's
    ``extra`` poses. The best is finished on the whole scan; with ``turns``,
    its quarter and half turns are then aligned and refined too
    (:func:`_twins`), unless a contender already reached them; any pose
    within ``MIN_EVIDENCE`` of the best is finished alike. When that leaves
    a new best, it is finished and turned in a second round
    (``TWIN_ROUNDS``). The method's own pose is scored as it is. Returns
    (candidates, sigma, scorer).
    """
    hypotheses, contenders, own = proposal.hypotheses, proposal.contenders, proposal.own
    screen = pr.scorer(800)
    ranked, _ = screen.candidates(hypotheses, full=False)
    # one contender per distinct answer (poses equal up to the model's symmetries are one)
    sym = model_symmetries(pr.model)
    ranked = merge(pr.model, ranked, sym, DISTINCT_POSE_SHARE * pr.model.scale_mm)
    close = [
        c.model2scanner
        for i, c in enumerate(ranked)
        if i < contenders or c.evidence < CLOSE_EVIDENCE
    ][: max(contenders, 4)]
    scorer = pr.scorer()
    # a contender that its first fit leaves hopelessly behind the best one so far stops there
    fine = refine_distinct(pr, close + list(proposal.extra), sym, hopeless=(scorer, None))
    mesh = pr.model.mesh is not None
    done, turned = [], []  # the poses finished, and those whose twins were refined
    for _ in range(TWIN_ROUNDS):
        # the contenders were refined on part of the scan, enough to rank them; the best is
        # finished on all of it (mesh models)
        best = _best(scorer, fine)
        if mesh and not _among(best, done):
            fine, new = _finish(pr, fine, [best])
            done, best = done + new, new[0]
        if proposal.turns and not _among(best, turned):
            # the finished answer's turned twins are refined too: the scan tells a
            # near-symmetric part from its twin only when both are scored. They are turned
            # from the finished pose: a loose pose can lie far enough off along the
            # directions a partial scan leaves weak that its twins miss the right basin.
            turned.append(best)
            fine = _twins(pr, screen, scorer, fine, best, sym)
        if mesh:
            # its close rivals are finished alike: the evidence between two poses is only
            # fair when both are refined alike
            ranked = scorer.candidates(fine, full=False)[0]
            close = [c.model2scanner for c in ranked if c.evidence < MIN_EVIDENCE]
            fine, new = _finish(pr, fine, [T for T in close if not _among(T, done)])
            done += new
        best = _best(scorer, fine)
        if (not mesh or _among(best, done)) and (not proposal.turns or _among(best, turned)):
            break
    cands, sigma = scorer.candidates(fine + ([] if own is None else [own]))
    return cands, sigma, scorer


def _finish(pr: Problem, poses: list[np.ndarray], which: list[np.ndarray]):
    """(the poses with those of ``which`` refined on the whole scan, up to ``FINISH_POINTS``;
    those refined)."""
    out, new = [], []
    for T in poses:
        if _among(T, which):
            T = refine_surface(pr.model, pr.scan, T, pr.viewpoint, max_points=FINISH_POINTS)[0]
            new.append(T)
        out.append(T)
    return out, new


def _among(T: np.ndarray, poses: list[np.ndarray]) -> bool:
    """Whether T is one of the poses (the same object)."""
    return any(T is P for P in poses)


def rests_on_belt(model: Model, model2scanner: np.ndarray, belt2scanner: np.ndarray) -> bool:
    """Whether a pose puts the part on the belt: one of its stable faces level and down
    (within ``BELT_TILT_TOL_DEG``) and its lowest point on the belt (``BELT_HEIGHT_SHARE``)."""
    model2belt = invert_transform(belt2scanner) @ model2scanner
    pts = model.mesh[0] if model.mesh is not None else model.points
    low = float(np.min(apply_transform(model2belt, pts)[:, 2]))
    if abs(low) > BELT_HEIGHT_SHARE * model.scale_mm:
        return False
    return resting_cosine(model, model2belt, np.array([0.0, 0.0, 1.0])) > np.cos(
        np.radians(BELT_TILT_TOL_DEG)
    )


def _check_inputs(model, scan_points, method, voxel_size, belt2scanner, noise_mm):
    if not isinstance(model, Model):
        raise ValueError("model must be an iiir.registration.Model (see load_model)")
    if method not in METHODS:
        raise ValueError(
            f"unknown registration method {method!r}; choose one of {', '.join(METHODS)}"
        )
    if voxel_size is not None and not (np.isfinite(voxel_size) and voxel_size > 0):
        raise ValueError(f"voxel size must be positive, got {voxel_size}")
    if METHODS[method].needs_belt and belt2scanner is None:
        raise ValueError(
            f"method {method!r} needs the belt (a cell description with a belt); "
            "without one use 'general'"
        )
    if belt2scanner is not None:
        check_transform(belt2scanner, "belt2scanner", rigid=True)
    if noise_mm is not None and not (np.isfinite(noise_mm) and noise_mm > 0):
        raise ValueError(f"noise_mm must be a positive number, got {noise_mm}")
    given = check_points(scan_points, "scan", min_count=10)
    pts = measured(given)
    if len(pts) < 10:
        raise ValueError(
            f"the scan holds {len(pts)} points away from its frame's origin (of {len(given)}): "
            "at least 10 are needed"
        )
    lo, hi = np.percentile(pts, [1, 99], axis=0)
    ratio = float(np.linalg.norm(hi - lo)) / model.scale_mm
    if not 1.0 / MAX_SIZE_RATIO <= ratio <= MAX_SIZE_RATIO:
        raise ValueError(
            f"the scan is {np.linalg.norm(hi - lo):.3g} across and the model {model.scale_mm:.3g}"
            f" ({ratio:.3g} times): give both in the same units (metres against millimetres is "
            "a factor of 1000) and the scan cropped to the part"
        )
    return pts, len(given)


def _viewpoints(viewpoint, pts, noise_mm: float, origin: bool = True) -> tuple[np.ndarray, dict]:
    if viewpoint is None:
        v, how = estimate_viewpoint(pts, origin=origin, noise_mm=noise_mm)
        return v[None], {"points": v[None], "source": how}
    try:
        v = np.asarray(viewpoint, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("the viewpoint must be one or more (x, y, z) points") from None
    if v.size == 0 or v.size % 3 or not np.all(np.isfinite(v)):
        raise ValueError("the viewpoint must be one or more finite (x, y, z) points")
    v = v.reshape(-1, 3)
    centre = pts.mean(axis=0)
    size = float(np.linalg.norm(np.ptp(pts, axis=0)))
    with np.errstate(over="ignore", invalid="ignore"):
        far = np.linalg.norm(v - centre, axis=1)
    if np.any(far < 0.05 * size) or np.any(far > 1e4 * max(size, 1e-9)):
        raise ValueError(
            "the viewpoint must lie outside the scan and within 10^4 scan sizes of it (it lies "
            f"{far.min():.3g} to {far.max():.3g} from the scan's centre; the scan is "
            f"{size:.3g} across)"
        )
    return v, {"points": v, "source": "given"}


def register(
    model: Model,
    scan_points: np.ndarray,
    method: str | None = None,
    voxel_size: float | None = None,
    seed: int = 0,
    belt2scanner: np.ndarray | None = None,
    viewpoint: np.ndarray | None = None,
    noise_mm: float | None = None,
) -> RegistrationResult:
    """Find ``model2scanner`` (the paper's T_ICP) for a scan and grade it.

    Parameters
    ----------
    model : the part's model (``load_model`` or ``Model.from_part``), in the scan's units
    scan_points : (N, 3) the scan in its own frame; points exactly at its origin (a depth
        camera's pixels without a return) are left out, and so is what a crop left of the
        table or belt under the part (found and reported as ``support``)
    method : a name of ``METHODS``; default ``prior`` with a belt, else ``general``
    voxel_size : coarse voxel; default 1/40 of the model's size (at least 2 scan spacings)
    seed : seeds every random choice; the same seed gives the same pose
    belt2scanner : the belt frame in the scan frame (from the cell description); only
        the ``prior`` method uses it. There is no default belt.
    viewpoint : the scanner's optical centre in the scan's frame, or the (K, 3) centres of
        its cameras (a surface counts as visible when all of them see it); estimated from
        the scan when None (:func:`iiir.registration.scanstats.estimate_viewpoint`): the
        scan frame's origin when it can have seen the scan, given up for the surfaces'
        estimate when it would see through the best pose and the scan's pixel grid does not
        confirm it; where a result from such a viewpoint is not ok, the scanner's centre is
        sought on the scan's pixel grid (:func:`~iiir.registration.scanstats.grid_viewpoint`)
        and, when found, the scan registered again from there
    noise_mm : the scanner's per-point noise std where the part lies, when known (a cell's
        scanner model); unknown (None), it is estimated from the scan itself
    """
    method = method or default_method(belt2scanner)
    pts, given = _check_inputs(model, scan_points, method, voxel_size, belt2scanner, noise_mm)
    start = time.perf_counter()
    prepared.attach(model)  # what an earlier process worked out from the model alone
    with quiet_open3d() as messages:
        clean, voxel, given_tree = prepare_scan(pts, model, voxel_size)
        if len(clean) < 10:
            raise ValueError("the scan holds fewer than 10 points after removing isolated outliers")
        # the statistics' and the scorers' (the given scan's where cleaning kept all of it)
        tree = scan_tree(clean, given_tree)
        stats = scan_stats(clean, noise_mm=noise_mm, tree=tree)
        sym = model_symmetries(model)
        views, view_info = _viewpoints(viewpoint, clean, stats.noise_mm)
        pr = Problem(model, clean, views, voxel, seed, stats, belt2scanner, noise_mm, tree=tree)
        result, view_info = _solve(pr, method, sym, view_info)
        if _origin_sees_through(result, view_info, clean):
            # the origin was only assumed to be the scanner, and nothing in the scan confirms
            # it: the scan was exported into another frame. Its surfaces give the viewpoint.
            views, other = _viewpoints(None, clean, stats.noise_mm, origin=False)
            again, other = _solve(replace(pr, viewpoint=views), method, sym, other)
            if again["status"] != "failed":
                result, view_info = again, {**other, "source": other["source"] + _NOT_ORIGIN}
        if result["status"] != "ok" and _unconfirmed(view_info, clean):
            # the viewpoint was assumed or guessed; a scan exported into another frame still
            # lies on its scanner's pixel grid, seen from the scanner's centre. Not where only
            # the lattice's rays miss the origin (a low-noise scan): a wrong model registered
            # again from a grid centre 0.1 deg off the camera's came back ok (the panel's
            # depth scan as the plate; one-off), where the camera's own centre gives it
            # ambiguous
            found = grid_viewpoint(clean)
            if found is not None:
                info = {"points": found[None], "source": FROM_GRID}
                result, view_info = _solve(replace(pr, viewpoint=found[None]), method, sym, info)
    prepared.store(model)
    seconds = time.perf_counter() - start
    extra = {
        "symmetries": sym.to_dict(),
        "scan": {**stats.to_dict(), "points_given": given, "points_at_origin": given - len(pts)},
        "viewpoint": view_info,
        "voxel_mm": voxel,
        "seconds": seconds,
        "warnings": messages,
    }
    return RegistrationResult(**{**result, **extra})


#: Said of a viewpoint taken from the surfaces after the scan frame's origin was given up.
_NOT_ORIGIN = (
    f" ({ORIGIN} would see through the posed model, and the scan's pixel grid does not confirm it)"
)


def _origin_sees_through(result: dict, view_info: dict, scan: np.ndarray) -> bool:
    """Whether a result failed with its pose seen through from the scan frame's origin, which
    was taken for the viewpoint without confirmation: :func:`_unconfirmed`, or the rays of
    the scan's pixel lattice miss it (:func:`~iiir.registration.scanstats.grid_elsewhere`;
    a low-noise scan shows a grid from many points near its scanner). A confirmed origin
    stands: then the pose or the model is wrong."""
    return (
        view_info["source"] == ORIGIN
        and result["status"] == "failed"
        and result["candidates"][0].seen_through > MAX_SEEN_THROUGH
        and (_unconfirmed(view_info, scan) or grid_elsewhere(scan, np.zeros(3)))
    )


def _unconfirmed(view_info: dict, scan: np.ndarray) -> bool:
    """Whether the viewpoint was estimated from the scan's surfaces, or is the scan frame's
    origin without the scan's pixel grid to confirm it: the scan shows no grid from there
    (:func:`~iiir.registration.scanstats.grid_order`), as a depth camera's scan in its own
    frame does."""
    source = view_info["source"]
    if source == ORIGIN:
        return grid_order(scan, np.zeros(3)) < MIN_GRID_ORDER
    return source.startswith(ESTIMATED)


def _solve(pr: Problem, method: str, sym: Symmetries, view_info: dict):
    """:func:`_solve_once`, and again without the scan's points on the table or belt under the
    part when one of the answer's candidates rests on them (:func:`_support`): they are no
    more part of the part than the scan's outliers, but they are not alike for every pose:
    they pull the refinements, and a twin whose surface passes near them wins on them. The
    result's ``support`` gives their share of the scan and their plane."""
    result, info, scorer = _solve_once(pr, method, sym, view_info)
    found = _support(pr, result, scorer)
    if found is None:
        return {**result, "support": {}}, info
    support, on = found
    kept = pr.scan[~on]
    tree = scan_tree(kept)
    pr = replace(pr, scan=kept, stats=scan_stats(kept, noise_mm=pr.noise_mm, tree=tree), tree=tree)
    result, info, _ = _solve_once(pr, method, sym, view_info)
    return {**result, "support": support.to_dict()}, info


#: The scan's support is sought at this many of the result's candidate poses, best first.
SUPPORT_CANDIDATES = 4


def _support(pr: Problem, result: dict, scorer: Scorer) -> tuple[Support, np.ndarray] | None:
    """The scan's points on the part's support (:func:`~iiir.registration.verify.find_support`)
    at the first of the result's candidates on which the part rests (``SUPPORT_CANDIDATES``
    at most, each with at least half the best one's fitness), when they are at least
    ``MIN_SUPPORT_SHARE`` of the scan and leave at least 10 points: (the support, which of the
    scan's points lie on it); else None. Not only at the answer's: a twin that lies upside
    down, its distinguishing feature against the table, can win on the table's points, and
    it rests on no face there. The points off the model are sought among the scorer's, at
    the residuals it has for the candidates."""
    gate = 3.0 * result["noise_mm"]
    noise = pr.stats.noise_mm if pr.noise_mm is None else pr.noise_mm
    best = max(c.fitness for c in result["candidates"])
    for c in result["candidates"][:SUPPORT_CANDIDATES]:
        if 1.0 - c.fitness < MIN_SUPPORT_SHARE or c.fitness < 0.5 * best:
            continue  # too little of the scan off the model, or too little on it
        T, pts = c.model2scanner, scorer.points
        support = find_support(
            pr.model, T, pts, scorer.residuals(T), gate, pr.viewpoint, pr.seed, 3.0 * noise
        )
        if support is None:
            continue
        on = support.on(pr.model, T, pr.scan)
        share = float(np.mean(on))
        if share >= MIN_SUPPORT_SHARE and (1.0 - share) * len(pr.scan) >= 10:
            return replace(support, share=share), on
    return None


def _solve_once(pr: Problem, method: str, sym: Symmetries, view_info: dict):
    """Propose, settle and grade with one viewpoint: (the result's fields, the viewpoint, the
    scorer that graded them).

    With the viewpoint estimated, the side of the scan it lies on is a guess: the other
    side's hypotheses are settled too (from their side) when the best of them comes within
    three times the ambiguity margin of the best on the screen. The side whose settled best
    fits the scan more closely is taken, and the other side's best stays among the
    candidates as a rival: a scan that both sides explain equally well is ambiguous."""
    pr = replace(pr, view_known=not view_info["source"].startswith(ESTIMATED))
    proposal = METHODS[method].propose(pr)
    if proposal.viewpoint is None:
        cands, sigma, scorer = settle(pr, proposal)
        return _grade(pr, method, cands, sigma, sym, proposal.own, scorer), view_info, scorer
    sides = [replace(proposal, other_side=None)]
    if proposal.other_side is not None and _comes_close(pr, proposal):
        view, hyps = proposal.other_side
        sides.append(replace(proposal, hypotheses=hyps, viewpoint=view, other_side=None))
    settled = [(p, settle(replace(pr, viewpoint=p.viewpoint), p)) for p in sides]
    settled.sort(key=lambda s: s[1][0][0].cost)
    chosen, (cands, sigma, scorer) = settled[0]
    if len(settled) > 1:
        # the other side's best that is not one of these (the method's own pose is in both)
        poses = [c.model2scanner for c in cands]
        other = [c.model2scanner for c in settled[1][1][0]]
        rival = next((T for T in other if not _among(T, poses)), None)
        if rival is not None:
            cands, sigma = scorer.candidates(poses + [rival])
    pr = replace(pr, viewpoint=chosen.viewpoint)
    view_info = {
        **view_info,
        "points": chosen.viewpoint,
        "source": view_info["source"] + ", on the side the model fits best",
    }
    return _grade(pr, method, cands, sigma, sym, proposal.own, scorer), view_info, scorer


def _comes_close(pr: Problem, proposal: Proposal) -> bool:
    """Whether the best hypothesis of the other side comes within three times the ambiguity
    margin of the best on the screen (residuals only: they do not depend on the viewpoint)."""
    others = proposal.other_side[1]
    ranked, _ = pr.scorer(800).candidates(proposal.hypotheses + others, full=False)
    return any(c.evidence < CLOSE_EVIDENCE for c in ranked if _among(c.model2scanner, others))


def _slide_log_lr(pr: Problem, T: np.ndarray, H, sigma: float, sym: Symmetries, scorer: Scorer):
    """The least 2 log LR against T of T moved by ``SLIDE_SHARE`` of the model's size along
    the directions its visible surfaces leave free (:func:`~iiir.registration.verify.slides`),
    leaving out moves that are symmetries of the model; infinite when there are none. Where
    the outline is in the scan, such a move leaves part of it off the model; where the scan
    was cut short of it (an occlusion, the edge of the image), it does not."""
    step = SLIDE_SHARE * pr.model.scale_mm
    moved = [
        P
        for P in slides(pr.model, T, H, step)
        if symmetric_distance(pr.model, P, T, sym) > step / 2
    ]
    return min(scorer.log_lr(T, moved, sigma), default=np.inf)


def _grade(
    pr: Problem,
    method: str,
    cands: list[Candidate],
    sigma: float,
    sym: Symmetries,
    own_pose,
    scorer: Scorer,
):
    model = pr.model
    if method == "prior":
        resting = [c for c in cands if rests_on_belt(model, c.model2scanner, pr.belt2scanner)]
        if not resting:
            c = cands[0]
            return dict(
                status="failed",
                model2scanner=c.model2scanner,
                fitness=c.fitness,
                inlier_rmse_mm=c.inlier_rmse_mm,
                coverage=c.coverage,
                candidates=cands[:3],
                method=method,
                reason="no pose that explains the scan rests on the belt",
                noise_mm=sigma,
            )
        cands = resting
    own, refined = None, None
    if own_pose is not None:
        # the paper's pose is graded, never replaced: its own refinements are not rivals
        own = next(c for c in cands if c.model2scanner is own_pose)
        same = SAME_POSE_SHARE * model.scale_mm
        near = [
            c
            for c in cands
            if c is not own and pose_distance(model, c.model2scanner, own_pose) <= same
        ]
        refined = min((c.sigma_mm for c in near), default=None)
        cands = [c for c in cands if c is own or all(c is not n for n in near)]
    cands = merge(model, cands, sym, DISTINCT_POSE_SHARE * model.scale_mm, keep=own_pose)
    chosen = own or cands[0]
    H = surface_information(model, pr.scan, chosen.model2scanner, pr.viewpoint)
    std = pose_std(model, pr.scan, chosen.model2scanner, pr.viewpoint, H)
    status, reason = decide(
        model,
        cands,
        std,
        pr.stats,
        sigma,
        own,
        pr.noise_mm,
        refined,
        lambda: _slide_log_lr(pr, chosen.model2scanner, H, sigma, sym, scorer),
        sym,
    )
    pose = (
        chosen.model2scanner
        if own is not None
        else canonical(model, chosen.model2scanner, sym, pr.viewpoint)
    )
    shown = [chosen] + [c for c in cands if c is not chosen]
    if pose is not chosen.model2scanner:
        shown[0] = Candidate(**{**shown[0].__dict__, "model2scanner": pose})
    return dict(
        status=status,
        model2scanner=pose,
        fitness=chosen.fitness,
        inlier_rmse_mm=chosen.inlier_rmse_mm,
        coverage=chosen.coverage,
        candidates=shown,
        method=method,
        reason=reason,
        noise_mm=sigma,
        pose_std=std,
    )
