"""Registration studies against known truth: the twin, a second scanner model, real scans.

A study is a list of labelled scans (:class:`LabelledScan`): points, what a
user would give with them (a viewpoint, a belt, or nothing), and the
reference pose. Three sources:

``twin``
    the stereo scanner twin above the belt (:func:`iiir.twin.scanner.scan_part`);
``depth camera``
    the depth-camera twin of :mod:`iiir.twin.depthcam`, a different scanner model:
    in its own camera frame, no viewpoint given; a share of them moved into an
    arbitrary world frame, as an exported scan would be;
``bunny (real)``
    the Stanford bunny's real range scans (Cyberware 3030MS), whole and as
    random partial crops, against the repository's reference alignment (an
    ICP result itself); no viewpoint given.

``wrong model`` rows register a scan against another part's model: every
``ok`` there is a wrong ok.

A pose is right when it is within ``RIGHT_DEG`` and ``RIGHT_MM`` (at the
model's centroid) of the reference or of a pose equivalent to it under the
model's symmetries; the twin's rows also keep the target error, for precision.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from iiir.frames import apply_transform, make_transform
from iiir.parallel import map_tasks
from iiir.parts.library import Part, load_part
from iiir.parts.library import list_parts as list_parts
from iiir.registration import (
    Model,
    model_symmetries,
    paper_pipeline,
    pose_errors,
    quiet_open3d,
    register,
)
from iiir.registration import carry_target as carry_target
from iiir.registration.scanstats import estimate_viewpoint, scan_stats
from iiir.registration.steps import measured, prepare_scan
from iiir.registration.verify import MIN_LOG_LR, MIN_TWIN_LOG_LR, TWIN_TURN_DEG, ransac_plane
from iiir.studies.summary import SummaryRow
from iiir.twin.cell import twin_cell
from iiir.twin.scanner import ScannerModel, scan_part

#: A pose is right within these of the reference (the issue's real-data criterion).
RIGHT_DEG, RIGHT_MM = 10.0, 10.0
#: The twin's precision criterion: within these at the inspection target.
SUCCESS_DEG, SUCCESS_MM = 2.0, 2.0


@dataclass(frozen=True)
class LabelledScan:
    """A scan, what a user would give with it, and the reference pose."""

    source: str
    name: str  # the scan's name (part and seed, or the real scan's)
    model: str  # the model it is registered against
    points: np.ndarray
    truth: np.ndarray | None  # None: the model is the wrong one, no pose is right
    viewpoint: np.ndarray | None = None
    belt2scanner: np.ndarray | None = None
    target: np.ndarray | None = None  # the part's inspection target (model frame)
    part_truth: np.ndarray | None = None  # wrong models: the scanned part's own pose


def twin_scans(parts: Sequence[str], seeds: Iterable[int], scanner: ScannerModel | None = None):
    """Stereo-twin scans of library parts on the belt; the viewpoints and the belt are what
    the twin's cell description says (:func:`iiir.twin.cell.twin_cell`: a calibrated mounting)."""
    scanner = scanner or ScannerModel()
    cell = twin_cell()
    b2s = cell.belt2scanner()
    for name in parts:
        part = load_part(name)
        for seed in seeds:
            scan = scan_part(part, seed=seed, scanner=scanner)
            yield LabelledScan(
                "twin",
                f"{name}/{seed}",
                name,
                scan.points_in_scanner,
                scan.model2scanner,
                cell.viewpoints_in_scanner,
                b2s,
                part.target_in_model,
            )


def depth_scans(parts: Sequence[str], seeds: Iterable[int], world_share: float = 0.3):
    """Depth-camera-twin scans (no viewpoint given); ``world_share`` of them moved into a
    random world frame, as an exported scan would be."""
    from iiir.twin.depthcam import depth_scan_part

    for name in parts:
        part = load_part(name)
        for seed in seeds:
            s = 7919 * seed + sum(map(ord, name))
            scan = depth_scan_part(part, seed=s)
            pts, truth = scan.points_in_scanner, scan.model2scanner
            rng = np.random.default_rng(s + 1)
            if rng.random() < world_share:
                world = make_transform(Rotation.random(random_state=rng), rng.uniform(-500, 500, 3))
                pts, truth = apply_transform(world, pts), world @ truth
            yield LabelledScan(
                "depth camera", f"{name}/{seed}", name, pts, truth, None, None, part.target_in_model
            )


def bunny_scans(crops: int = 0, seed: int = 0):
    """The real bunny scans, whole and as ``crops`` random partial crops of each (no
    viewpoint given)."""
    from iiir.datasets import load_bunny

    rng = np.random.default_rng(seed)
    for name in ("bun000", "bun045"):
        b = load_bunny(name)
        yield LabelledScan("bunny (real)", name, "bunny", b.points_in_scanner, b.model2scanner)
        for k in range(crops):
            pts = b.points_in_scanner
            centre = pts[rng.integers(len(pts))]
            size = np.linalg.norm(np.ptp(pts, axis=0))
            keep = np.linalg.norm(pts - centre, axis=1) < rng.uniform(0.35, 0.6) * size
            yield LabelledScan(
                "bunny (real)", f"{name}/crop{k}", "bunny", pts[keep], b.model2scanner
            )


def wrong_model_scans(pairs: Sequence[tuple[str, str]], seeds: Iterable[int]):
    """Depth-camera scans of one part registered against another part's model."""
    for scanned, model in pairs:
        for ls in depth_scans([scanned], seeds, world_share=0.0):
            yield replace(
                ls, source="wrong model", model=model, truth=None, target=None, part_truth=ls.truth
            )


def study_models(names: Iterable[str]) -> dict[str, Model]:
    """The models a study registers against: library parts and the bunny."""
    out = {}
    for name in dict.fromkeys(names):  # the given order, each once
        if name == "bunny":
            from iiir.datasets import load_bunny

            b = load_bunny("bun000")
            out[name] = Model.from_mesh("bunny", b.mesh_vertices, b.mesh_triangles)
        else:
            out[name] = Model.from_part(load_part(name))
    return out


def reference_pose(model: Model, ls: LabelledScan, seed: int = 0) -> tuple[np.ndarray, float]:
    """Open3D's tutorial pipeline with what iiir's methods get: the same voxel, cleaning and
    viewpoint (the given one, else the one iiir estimates from the scan, from the same
    noise estimate) for the scan's normals, the model's own outward normals. Timed from the
    cleaning on, the viewpoint's estimate included."""
    t0 = time.perf_counter()
    with quiet_open3d():
        pts, voxel, _ = prepare_scan(measured(ls.points), model)  # as register() cleans
        view = ls.viewpoint if ls.viewpoint is not None else estimate_viewpoint(pts)[0]
        T = paper_pipeline(model, pts, voxel, seed, view)
    return T, time.perf_counter() - t0


def run_study(
    scans: Iterable[LabelledScan],
    methods: Sequence[str],
    models: dict[str, Model] | None = None,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Register every scan with every method; one row per (scan, method).

    ``reference`` is Open3D's tutorial FPFH + RANSAC + ICP, which gives a pose
    and no status. ``prior`` runs only where the scan comes with a belt.
    Each row: source, scan, model, method, status, seconds, the errors
    against the reference pose (up to the model's symmetries), right, ok,
    wrong ok, and the chosen candidate's verification figures.
    """
    scans = list(scans)
    if models is not None:  # the caller's own models: registered here, in this process
        return [r for ls in scans for r in _scan_rows(ls, methods, models[ls.model], seed)]
    # one Dask task per scan (iiir.parallel); library models are built once per worker
    per_scan = map_tasks(
        _study_task, [(ls, tuple(methods), seed) for ls in scans], desc="registration study"
    )
    return [r for rows in per_scan for r in rows]


@functools.cache
def _library_model(name: str) -> Model:
    return study_models([name])[name]


def _study_task(ls: LabelledScan, methods: Sequence[str], seed: int) -> list[dict[str, Any]]:
    return _scan_rows(ls, methods, _library_model(ls.model), seed)


def _scan_rows(
    ls: LabelledScan, methods: Sequence[str], model: Model, seed: int
) -> list[dict[str, Any]]:
    """The rows of one scan, one per method (see :func:`run_study`)."""
    rows = []
    sym = model_symmetries(model)
    for method in methods:
        if method == "prior" and ls.belt2scanner is None:
            continue
        row: dict[str, Any] = {
            "source": ls.source,
            "scan": ls.name,
            "model": ls.model,
            "method": method,
            "points": len(ls.points),
        }
        if method == "reference":
            T, seconds = reference_pose(model, ls, seed)
            row.update(status=None, seconds=seconds)
        else:
            res = register(
                model,
                ls.points,
                method,
                seed=seed,
                belt2scanner=ls.belt2scanner if method == "prior" else None,
                viewpoint=ls.viewpoint,
            )
            T = res.model2scanner
            c = res.candidates[0]
            row.update(
                status=res.status,
                reason=res.reason,
                seconds=res.seconds,
                fitness=res.fitness,
                coverage=res.coverage,
                seen_through=c.seen_through,
                inside=c.inside,
                noise_ratio=c.sigma_mm / max(res.scan["noise_mm"], 1e-12),
                outliers=res.scan["outlier_fraction"],
                runner_up_evidence=(
                    res.candidates[1].evidence if len(res.candidates) > 1 else None
                ),
                runner_up_log_lr=(
                    res.candidates[1].likelihood_ratio if len(res.candidates) > 1 else None
                ),
                chosen_right=None,
                warnings=len(res.warnings),
            )
        if ls.truth is None:
            row.update(rotation_deg=np.nan, translation_mm=np.nan, target_mm=np.nan, right=False)
            if ls.part_truth is not None:  # does the wrong model sit where the part is?
                e = pose_errors(T, ls.part_truth, model, None, sym)
                row["at_part_pose"] = bool(
                    e.rotation_deg < RIGHT_DEG and e.translation_mm < RIGHT_MM
                )
        else:
            e = pose_errors(T, ls.truth, model, ls.target, sym)
            row.update(
                rotation_deg=e.rotation_deg,
                translation_mm=e.translation_mm,
                target_mm=np.nan if e.target_mm is None else e.target_mm,
                right=bool(e.rotation_deg < RIGHT_DEG and e.translation_mm < RIGHT_MM),
            )
        row["ok"] = row["status"] == "ok"
        row["wrong_ok"] = row["ok"] and not row["right"]
        row["precise"] = bool(
            row["right"]
            and row["rotation_deg"] < SUCCESS_DEG
            and (np.isnan(row["target_mm"]) or row["target_mm"] < SUCCESS_MM)
        )
        rows.append(row)
    return rows


#: The columns of notebook 02's table of :func:`summarise`'s rows.
SUMMARY_COLUMNS = (
    "source",
    "method",
    "n",
    "success",
    "ok",
    "ok_and_right",
    "wrong_ok",
    "ambiguous",
    "failed",
    "rotation_deg_median",
    "target_mm_median",
    "seconds_median",
)


def summary_table(summary: list[dict]) -> tuple[list[str], list[list]]:
    """(header, rows) of :func:`summarise`'s output, one row per source and method."""
    return list(SUMMARY_COLUMNS), [[s[k] for k in SUMMARY_COLUMNS] for s in summary]


def symmetry_table(models: dict[str, Model]) -> tuple[list[str], list[list]]:
    """(header, rows): each model's own symmetries, as :func:`model_symmetries` finds them."""
    rows = []
    for name, m in models.items():
        s = model_symmetries(m)
        rows.append([name, len(s.turns), len(s.continuous_axes), s.tolerance_mm])
    return ["model", "symmetry turns", "continuous axes", "tolerance (mm)"], rows


def right_up_to(noise_rows: list[dict]) -> float | None:
    """The largest noise scale of :func:`noise_study` at which every scan came back right."""
    scales = sorted({r["noise_scale"] for r in noise_rows})
    ok = [s for s in scales if all(r["right"] for r in noise_rows if r["noise_scale"] == s)]
    return max(ok, default=None)


def summarise(rows: list[dict[str, Any]], by: Sequence[str] = ("source", "method")) -> list[dict]:
    """Per group: scans, success (right pose, whatever the status), ok, ok and right, wrong
    ok, ambiguous, failed, median errors and median time."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in by), []).append(r)
    out = []
    for key, rs in groups.items():
        graded = rs[0]["status"] is not None
        rot = np.array([r["rotation_deg"] for r in rs], float)
        tgt = np.array([r["target_mm"] for r in rs], float)
        out.append(
            {
                **dict(zip(by, key, strict=True)),
                "n": len(rs),
                "success": float(np.mean([r["right"] for r in rs])),
                "precise": float(np.mean([r["precise"] for r in rs])),
                "ok": float(np.mean([r["ok"] for r in rs])) if graded else None,
                "ok_and_right": float(np.mean([r["ok"] and r["right"] for r in rs]))
                if graded
                else None,
                "wrong_ok": int(sum(r["wrong_ok"] for r in rs)) if graded else None,
                "wrong_ok_at_part_pose": int(
                    sum(r["wrong_ok"] and r.get("at_part_pose", False) for r in rs)
                )
                if graded
                else None,
                "ambiguous": float(np.mean([r["status"] == "ambiguous" for r in rs]))
                if graded
                else None,
                "failed": float(np.mean([r["status"] == "failed" for r in rs])) if graded else None,
                "rotation_deg_median": float(np.nanmedian(rot)) if np.isfinite(rot).any() else None,
                "target_mm_median": float(np.nanmedian(tgt)) if np.isfinite(tgt).any() else None,
                "seconds_median": float(np.median([r["seconds"] for r in rs])),
            }
        )
    return out


#: The wrong-model pairs of the labelled study: (scanned part, model registered against).
WRONG_PAIRS = (
    ("bracket", "housing"),
    ("plate", "panel"),
    ("box", "notched_block"),
    ("housing", "bracket"),
    ("notched_block", "box"),
    ("panel", "plate"),
    ("housing", "plate"),
    ("bracket", "plate"),
)


def labelled_study(parts: Sequence[str], seeds: int, crops: int) -> list[LabelledScan]:
    """The labelled study that mixes the three sources (and the wrong models): ``seeds``
    scans per part from each twin, the real bunny scans with ``crops`` crops each, and
    one depth scan per seed of each wrong-model pair."""
    return [
        *twin_scans(parts, range(100, 100 + seeds)),
        *depth_scans(parts, range(seeds)),
        *bunny_scans(crops),
        *wrong_model_scans(WRONG_PAIRS, range(max(1, seeds // 2))),
    ]


def noise_study(
    parts: Sequence[str],
    scales: Sequence[float],
    seeds: Iterable[int],
    methods: Sequence[str],
) -> list[dict[str, Any]]:
    """Twin scans of the parts with the scanner's noise scaled, registered by each method:
    rows as :func:`run_study`'s with ``noise_scale`` and ``plane_share`` (of the scan's
    points, those on its largest plane: :func:`largest_plane_share`)."""
    seeds = list(seeds)
    scans, scale_of, share_of = [], {}, {}
    for scale in scales:
        for ls in twin_scans(parts, seeds, scaled_scanner(scale)):
            ls = replace(ls, name=f"{ls.name}@x{scale:g}")
            scans.append(ls)
            scale_of[ls.name] = scale
            share_of[ls.name] = largest_plane_share(ls.points, _library_model(ls.model))
    return [
        {**row, "noise_scale": scale_of[row["scan"]], "plane_share": share_of[row["scan"]]}
        for row in run_study(scans, methods)
    ]


def largest_plane_share(points: np.ndarray, model: Model, seed: int = 0) -> float:
    """The share of a scan's points on its largest plane, within 3 of the scan's own noise
    stds (after the cleaning every method gets): how much of the view is a single face,
    where the FPFH features of the paper's pipeline are all alike."""
    pts = prepare_scan(measured(points), model)[0]
    thickness = 3.0 * scan_stats(pts).noise_mm
    _, on = ransac_plane(pts, thickness, 500, np.random.default_rng(seed))
    return len(on) / len(pts)


def noise_table(noise_rows: list[dict]) -> tuple[list[str], list[list]]:
    """(header, rows) of :func:`noise_study`: per method and noise scale, the scans, the share
    right and the median share of a scan's points on its largest plane."""
    header = ["method", "noise scale", "n", "right", "plane share, median"]
    out = []
    for method in dict.fromkeys(r["method"] for r in noise_rows):
        for s in sorted({r["noise_scale"] for r in noise_rows if r["method"] == method}):
            sub = [r for r in noise_rows if r["method"] == method and r["noise_scale"] == s]
            right = float(np.mean([r["right"] for r in sub]))
            out.append(
                [method, s, len(sub), right, float(np.median([r["plane_share"] for r in sub]))]
            )
    return header, out


def decision_margins(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """What the status rules see, per source, for the chosen poses that are right and those
    that are wrong: the extremes of each figure the rules threshold (a rule separates when the
    right poses' extreme lies on its side of the threshold and the wrong poses' do not)."""
    out = []
    for source in sorted({r["source"] for r in rows}):
        for right in (True, False):
            sub = [r for r in rows if r["source"] == source and r["right"] == right and r["status"]]
            if not sub:
                continue

            def values(key, sub=sub):
                v = np.array([r[key] for r in sub], dtype=float)
                return v[np.isfinite(v)]

            deficit = np.array([1 - r["outliers"] - r["fitness"] for r in sub])
            cov, st, nr = values("coverage"), values("seen_through"), values("noise_ratio")
            ev2, lr2 = values("runner_up_evidence"), values("runner_up_log_lr")
            out.append(
                {
                    "source": source,
                    "chosen pose": "right" if right else "wrong",
                    "n": len(sub),
                    "fitness deficit, max": float(deficit.max()),
                    "coverage, min": float(cov.min()) if len(cov) else None,
                    "seen through, max": float(st.max()) if len(st) else None,
                    "noise ratio, max": float(nr.max()) if len(nr) else None,
                    "runner-up evidence, min": float(ev2.min()) if len(ev2) else None,
                    "runner-up 2 log LR, min": float(lr2.min()) if len(lr2) else None,
                    "reported ok": int(sum(r["status"] == "ok" for r in sub)),
                }
            )
    return out


def registration_records(
    summary: list[dict], rows: list[dict], noise_rows: list[dict] | None = None
) -> list[SummaryRow]:
    """Notebook 02's rows for SUMMARY.md, from :func:`summarise` of the labelled study (and,
    beside the twin's row, the reference's rows of :func:`noise_study`)."""

    def pick(source, method, key):
        return next(s[key] for s in summary if s["source"] == source and s["method"] == method)

    def improved(src):
        return "prior" if src == "twin" else "general"

    rec = [
        {
            "quantity": f"{src}: right pose (10 deg, 10 mm)",
            "kind": "measured",
            "unit": "share",
            "paper": None,
            "reproduced": pick(src, "reference", "success"),
            "improved": pick(src, improved(src), "success"),
            "note": f"reproduced = Open3D's tutorial pipeline (the paper's); improved = "
            f"{improved(src)}; {pick(src, 'general', 'n')} scans",
        }
        for src in ("twin", "depth camera", "bunny (real)")
    ]
    ref_noise = [r for r in noise_rows or [] if r["method"] == "reference"]
    if ref_noise:
        _, table = noise_table(ref_noise)
        upto = right_up_to(ref_noise)
        shares = ", ".join(f"x{scale:g}: {right:.2f}" for _, scale, _, right, _ in table)
        rec.insert(
            1,
            {
                "quantity": "twin: right pose, the scanner's noise scaled down",
                "kind": "measured",
                "unit": "share",
                "paper": None,
                "reproduced": table[0][3],
                "improved": None,
                "note": f"Open3D's tutorial pipeline at x{table[0][1]:g} the twin's noise, "
                f"{len({r['model'] for r in ref_noise})} parts, {table[0][2]} scans; right "
                f"by noise scale: {shares}; "
                + (
                    "right on every scan at no scale tried"
                    if upto is None
                    else f"right on every scan up to x{upto:g}"
                )
                + "; the largest plane of a scan holds a median "
                f"{np.median([r['plane_share'] for r in ref_noise]):.2f} of its points: most "
                "of the stereo twin's view is one face, where FPFH features are all alike",
            },
        )
    for src in ("twin", "depth camera", "bunny (real)", "wrong model"):
        paper = f"{pick(src, 'paper', 'ok_and_right'):.3f} / {pick(src, 'paper', 'wrong_ok')}"
        ours = f"{pick(src, 'general', 'ok_and_right'):.3f} / {pick(src, 'general', 'wrong_ok')}"
        rec.append(
            {
                "quantity": f"{src}: ok and right / wrong poses reported ok",
                "kind": "measured",
                "unit": "share / count",
                "paper": None,
                "reproduced": paper,
                "improved": ours,
                "note": "reproduced = the paper's pipeline, graded; improved = general"
                + (
                    f"; {pick(src, 'general', 'wrong_ok_at_part_pose')} of the improved's "
                    "wrong oks put the wrong model at the scanned part's own pose (10 deg, "
                    "10 mm): the two models differ by less than the scan resolves (the "
                    "notched block against the plain box)"
                    if src == "wrong model" and pick(src, "general", "wrong_ok")
                    else ""
                ),
            }
        )

    def plate(method):
        errs = [
            r["target_mm"]
            for r in rows
            if r["method"] == method and r["model"] == "plate" and r["source"] == "twin"
        ]
        return float(np.median(errs))

    rec.append(
        {
            "quantity": "plate target error, median (twin)",
            "kind": "measured",
            "unit": "mm",
            "paper": None,
            "reproduced": plate("reference"),
            "improved": plate("prior"),
            "note": "Eq. (7) target against the twin's truth; improved = belt prior",
        }
    )
    rec.append(
        {
            "quantity": "status thresholds (fitness, coverage, free space, noise ratio)",
            "kind": "fitted",
            "unit": "",
            "paper": None,
            "reproduced": None,
            "improved": None,
            "note": "fitted to the labelled study of notebook 02 (twin, depth camera, bunny, "
            "wrong models) so that no wrong pose of the right model is ok and right poses are; "
            "the rows above count what is left",
        }
    )
    rec.append(
        {
            "quantity": "a rival pose told apart: 2 log LR at least",
            "kind": "input",
            "unit": "",
            "paper": None,
            "reproduced": None,
            "improved": MIN_LOG_LR,
            "note": "'very strong' evidence on Kass and Raftery's scale, over the scan's "
            "effective number of independent points (not fitted to the study)",
        }
    )
    rec.append(
        {
            "quantity": "a near-symmetric twin told apart: 2 log LR at least",
            "kind": "fitted",
            "unit": "",
            "paper": None,
            "reproduced": None,
            "improved": MIN_TWIN_LOG_LR,
            "note": f"for a rival turned by more than {TWIN_TURN_DEG:g} deg: fitted to 384 "
            "registrations of 48 cut-short depth-camera scans, where twins "
            "came back ok and wrong at 12.0 to 15.1",
        }
    )
    return [SummaryRow.from_dict(r) for r in rec]


def scaled_scanner(noise_scale: float = 1.0, outlier_fraction: float | None = None) -> ScannerModel:
    """The twin's scanner with its noise scaled and, optionally, another outlier fraction."""
    base = ScannerModel()
    out = replace(base, noise_mm=base.noise_mm * noise_scale)
    if outlier_fraction is not None:
        out = replace(out, outlier_fraction=outlier_fraction)
    return out


def registration_trials(
    part: Part,
    methods: Sequence[str],
    seeds: Iterable[int],
    scanner: ScannerModel | None = None,
    voxel_size: float | None = None,
    model: Model | None = None,
) -> list[dict[str, Any]]:
    """Twin scans of one part at random placements, registered with every method, the belt
    given (notebook 02's sensitivity study). Rows as :func:`run_study`'s."""
    scans = list(twin_scans([part.name], seeds, scanner or ScannerModel()))
    if voxel_size is None:  # a library part: its model built per worker
        return run_study(scans, methods, None if model is None else {part.name: model})
    models = {part.name: model or Model.from_part(part)}
    rows = []
    for ls in scans:
        for method in methods:
            res = register(
                models[part.name],
                ls.points,
                method,
                voxel_size=voxel_size,
                belt2scanner=ls.belt2scanner if method == "prior" else None,
                viewpoint=ls.viewpoint,
            )
            e = pose_errors(res.model2scanner, ls.truth, models[part.name], ls.target)
            right = e.rotation_deg < RIGHT_DEG and e.translation_mm < RIGHT_MM
            rows.append(
                {
                    "source": "twin",
                    "scan": ls.name,
                    "method": method,
                    "status": res.status,
                    "seconds": res.seconds,
                    **e.to_dict(),
                    "right": right,
                    "ok": res.status == "ok",
                    "wrong_ok": res.status == "ok" and not right,
                    "precise": right and e.rotation_deg < SUCCESS_DEG and e.target_mm < SUCCESS_MM,
                }
            )
    return rows
