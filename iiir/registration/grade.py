"""Grading the settled candidates: the part's support, the belt's rest, the slide along
the directions the surfaces leave free, and the status (:func:`grade`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from iiir.frames import (
    apply_transform,
    invert_transform,
)
from iiir.registration.model import Model
from iiir.registration.problem import Problem
from iiir.registration.settle import DISTINCT_POSE_SHARE
from iiir.registration.symmetry import Symmetries, canonical
from iiir.registration.verify import (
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


#: A method's own pose counts as its refinement's only within this share of the model's
#: size; farther, a clearly better refinement grades it ``failed`` (right basin, imprecise).
SAME_POSE_SHARE = 0.007


#: The pose is pinned down along the directions its surfaces leave free when moving it by
#: this share of the model's size (RMS) along them is clearly worse (twice the share at which
#: two poses are other answers: the outline of a scan with the stereo twin's noise tells a
#: move of half of it only weakly).
SLIDE_SHARE = 2 * DISTINCT_POSE_SHARE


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


#: The scan's support is sought at this many of the result's candidate poses, best first.
SUPPORT_CANDIDATES = 4


def support_under(pr: Problem, result: dict, scorer: Scorer) -> tuple[Support, np.ndarray] | None:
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


def grade(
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
