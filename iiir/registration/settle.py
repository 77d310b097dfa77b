"""Settling a method's hypotheses: the screen, the contenders' refinement, the turned
twins and the finish on the whole scan, each candidate scored by the same rules."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from iiir.frames import (
    apply_transform,
    make_transform,
)
from iiir.registration.model import Model
from iiir.registration.problem import Problem, Proposal
from iiir.registration.search import align_batch
from iiir.registration.steps import refine_icp
from iiir.registration.surface import LOOSE_SHARE, refine_surface
from iiir.registration.symmetry import Symmetries, model_symmetries
from iiir.registration.verify import (
    FINISH_POINTS,
    MIN_EVIDENCE,
    Candidate,
    Scorer,
    merge,
    symmetric_distance,
)

#: Poses whose model points differ by less than this share of the model's size (RMS) are
#: the same pose.
DISTINCT_POSE_SHARE = 0.04


#: Contenders are refined on this many scan points; the best is then finished on all of the
#: scan, up to ``FINISH_POINTS``.
CONTENDER_POINTS = 1500


#: A pose comes close to the best, and is refined beside it, within this evidence (three
#: times the ambiguity margin): contenders on the screen, turned twins, the viewpoint's
#: other side.
CLOSE_EVIDENCE = 3 * MIN_EVIDENCE


#: At most this many turned twins of the best pose are refined (the half turns about the
#: three axes of a nearly box-symmetric part).
MAX_TURNS = 3


#: A pose's twins are its turns by these angles about the model's axes.
TWIN_ANGLES = (90.0, 180.0, 270.0)


#: A turn is a near-symmetry of the model when the turned model lies on itself within this
#: share of its size (RMS): the panel's half turns (0.001; its quarter turns 0.06 to 0.21,
#: the bunny's turns 0.055 and more; the test checks which turns pass).
NEAR_TWIN_SHARE = 0.02


#: Twins are refined for the best pose, and again for a new best after finishing (at most
#: this many rounds).
TWIN_ROUNDS = 2


#: A turned twin (not a near-symmetry) stops after its first surface fit when the evidence
#: against it is then above this (ten times the close margin). In the 30-seed study (482 such
#: twins) none that ended within an evidence of 1 of the best had more than 1.72
#: after its first fit; the bunny's have about 7.
HOPELESS_TWIN_EVIDENCE = 10 * CLOSE_EVIDENCE


#: A contender's first surface fit is cut short, and the hopeless test above asked at once,
#: where its residuals' std is still above this many times the scan's noise after
#: ``GIVE_UP_AFTER`` iterations. Of the contenders and twins of 50 scans (the real bunny and
#: its crops 8, depth-camera twin 24, stereo twin 18), those that ended within an
#: evidence of 1 of the best had at most 1.5 times the noise by then, within 3 at most 4.0
#: times; the hopeless ones of the real bunny 24 to 130 times it (their evidence 6.5 and
#: more).
GIVE_UP_NOISE = 15.0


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
        if mesh and not among(best, done):
            fine, new = _finish(pr, fine, [best])
            done, best = done + new, new[0]
        if proposal.turns and not among(best, turned):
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
            fine, new = _finish(pr, fine, [T for T in close if not among(T, done)])
            done += new
        best = _best(scorer, fine)
        if (not mesh or among(best, done)) and (not proposal.turns or among(best, turned)):
            break
    cands, sigma = scorer.candidates(fine + ([] if own is None else [own]))
    return cands, sigma, scorer


def _finish(pr: Problem, poses: list[np.ndarray], which: list[np.ndarray]):
    """(the poses with those of ``which`` refined on the whole scan, up to ``FINISH_POINTS``;
    those refined)."""
    out, new = [], []
    for T in poses:
        if among(T, which):
            T = refine_surface(pr.model, pr.scan, T, pr.viewpoint, max_points=FINISH_POINTS)[0]
            new.append(T)
        out.append(T)
    return out, new


def among(T: np.ndarray, poses: list[np.ndarray]) -> bool:
    """Whether T is one of the poses (the same object)."""
    return any(T is P for P in poses)
