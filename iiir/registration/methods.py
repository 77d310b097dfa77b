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

from iiir.frames import (
    check_points,
    check_transform,
)
from iiir.native import quiet_open3d
from iiir.registration import prepared
from iiir.registration.grade import grade, support_under
from iiir.registration.model import Model, scan_tree
from iiir.registration.problem import Problem, Proposal
from iiir.registration.result import RegistrationResult
from iiir.registration.scanstats import (
    ESTIMATED,
    FROM_GRID,
    MIN_GRID_ORDER,
    ORIGIN,
    estimate_viewpoint,
    grid_elsewhere,
    grid_order,
    grid_viewpoint,
    scan_stats,
)
from iiir.registration.search import belt_hypotheses, global_hypotheses
from iiir.registration.settle import CLOSE_EVIDENCE, among, settle
from iiir.registration.steps import fgr, measured, paper_pipeline, prepare_scan, refine_icp
from iiir.registration.symmetry import Symmetries, model_symmetries
from iiir.registration.verify import (
    MAX_SEEN_THROUGH,
)

#: A scan more than this many times larger or smaller than the model is taken to be in
#: other units: a single view of a part spans a share of it, not a hundredth or a hundredfold.
MAX_SIZE_RATIO = 100.0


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
            # depth scan as the plate), where the camera's own centre gives it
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
    part when one of the answer's candidates rests on them
    (:func:`~iiir.registration.grade.support_under`): they are no
    more part of the part than the scan's outliers, but they are not alike for every pose:
    they pull the refinements, and a twin whose surface passes near them wins on them. The
    result's ``support`` gives their share of the scan and their plane."""
    result, info, scorer = _solve_once(pr, method, sym, view_info)
    found = support_under(pr, result, scorer)
    if found is None:
        return {**result, "support": {}}, info
    support, on = found
    kept = pr.scan[~on]
    tree = scan_tree(kept)
    pr = replace(pr, scan=kept, stats=scan_stats(kept, noise_mm=pr.noise_mm, tree=tree), tree=tree)
    result, info, _ = _solve_once(pr, method, sym, view_info)
    return {**result, "support": support.to_dict()}, info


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
        return grade(pr, method, cands, sigma, sym, proposal.own, scorer), view_info, scorer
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
        rival = next((T for T in other if not among(T, poses)), None)
        if rival is not None:
            cands, sigma = scorer.candidates(poses + [rival])
    pr = replace(pr, viewpoint=chosen.viewpoint)
    view_info = {
        **view_info,
        "points": chosen.viewpoint,
        "source": view_info["source"] + ", on the side the model fits best",
    }
    return grade(pr, method, cands, sigma, sym, proposal.own, scorer), view_info, scorer


def _comes_close(pr: Problem, proposal: Proposal) -> bool:
    """Whether the best hypothesis of the other side comes within three times the ambiguity
    margin of the best on the screen (residuals only: they do not depend on the viewpoint)."""
    others = proposal.other_side[1]
    ranked, _ = pr.scorer(800).candidates(proposal.hypotheses + others, full=False)
    return any(c.evidence < CLOSE_EVIDENCE for c in ranked if among(c.model2scanner, others))
