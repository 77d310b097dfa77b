"""Notebooks 05 and 07: Table 2's inspection runs on the twin, the paper's area bias, and the
error budget (each error source alone and together)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace

import numpy as np

from iiir import paper
from iiir.inspect.measure import area_mm2, measure_mark, pooled_table2
from iiir.inspect.run import InspectionRun
from iiir.parallel import map_tasks
from iiir.parts.library import Part
from iiir.parts.library import load_part as load_part
from iiir.studies.summary import summary_row
from iiir.twin.camera import CameraModel, Lighting, PlateFace, model2camera, render
from iiir.twin.commission import truth_cell
from iiir.twin.inspection import run_inspection
from iiir.twin.motion import ERROR_SOURCES, ErrorModel

#: The improved method told the twin's truth instead of its commissioned cell: the oracle
#: beside the headline, to show what the truth was worth.
ORACLE = "improved (oracle)"


def inspection_runs(
    part: Part,
    seeds: Iterable[int],
    methods: Sequence[str] = ("paper", "improved"),
    errors: ErrorModel | None = None,
    lighting: Lighting | None = None,
    max_images: int | None = None,
    keep_images: bool = False,
) -> dict[str, list[InspectionRun]]:
    """Whole simulated inspections, one per seed and method, on the same runs; every method is
    told the twin's commissioned cell, :data:`ORACLE` (the improved method) its truth. The
    images themselves come back only with ``keep_images`` (the studies need the
    measurements, and the images would be carried back from every worker)."""
    seeds = list(seeds)
    tasks = [
        (part, s, m, errors, lighting, max_images, keep_images) for m in methods for s in seeds
    ]
    runs = map_tasks(_inspection_task, tasks, desc="inspections")  # one Dask task each
    return {m: runs[k * len(seeds) : (k + 1) * len(seeds)] for k, m in enumerate(methods)}


def _inspection_task(
    part, seed, method, errors, lighting, max_images, keep_images=False
) -> InspectionRun:
    cell = None
    if method == ORACLE:
        method, cell = "improved", truth_cell(errors)
    run = run_inspection(
        part,
        seed=seed,
        method=method,
        errors=errors,
        lighting=lighting,
        max_images=max_images,
        cell=cell,
    )
    return run if keep_images else replace(run, images=[])


def table2_side_by_side(runs: dict[str, list[InspectionRun]]) -> tuple[list[str], list[list]]:
    """Table 2's rows, the paper's values beside each method's pooled over its runs."""
    tables = {m: pooled_table2([r for r in rs if r.ok]) for m, rs in runs.items()}
    rows = []
    for key, (label, unit) in TABLE2_ROWS.items():
        for stat in ("average", "std", "worst"):
            rows.append(
                [f"{label}: {stat}", unit, paper.TABLE2[key][stat]]
                + [tables[m][key][stat] for m in runs]
            )
    header = ["analysed data", "unit", "paper", *(f"{m} method" for m in runs)]
    return header, rows


def per_run(runs: dict[str, list[InspectionRun]]) -> dict[str, np.ndarray]:
    """Per run: mean relative speed (mm/s), mean and worst area error (%), and the loop delay
    identified and true (s, improved runs)."""
    out = {}
    for m, rs in runs.items():
        rows = []
        for r in rs:
            s = r.summary
            ident = s.get("loop_delay_identified_s", {}).get("total", np.nan)
            true = s["twin"]["loop_delay_true_s"]["total"]
            rows.append(
                [
                    s["relative_speed_mm_s"]["average"],
                    s["area_error_percent"]["average"],
                    s["area_error_percent"]["worst"],
                    ident,
                    true,
                ]
            )
        out[m] = np.array(rows, dtype=float)
    return out


def goals(runs: dict[str, list[InspectionRun]]) -> list[list]:
    """Issue 11's goals, measured on these runs: the improved method's mean absolute relative
    speed, its mean and worst area error, and the paper method's ratio to Table 2."""
    t = {m: pooled_table2([r for r in rs if r.ok]) for m, rs in runs.items()}
    imp, pap = t["improved"], t["paper"]
    speed_ratio = (
        pap["relative_speed_mm_s"]["average"] / paper.TABLE2["relative_speed_mm_s"]["average"]
    )
    area_ratio = (
        pap["area_error_percent"]["average"] / paper.TABLE2["area_error_percent"]["average"]
    )
    return [
        [
            "improved: mean absolute relative speed (mm/s)",
            imp["relative_speed_mm_s"]["average"],
            "<= 0.05",
        ],
        ["improved: mean area error (%)", imp["area_error_percent"]["average"], "|x| <= 0.2"],
        ["improved: worst area error (%)", imp["area_error_percent"]["worst"], "<= 0.5"],
        ["paper: relative speed / Table 2's", speed_ratio, "within 1/2 and 2"],
        ["paper: area error / Table 2's", area_ratio, "within 1/2 and 2"],
    ]


def resting_on_the_belt(part: Part) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The part at the twin belt's origin at t = 0: (model2robot, target, normal in R)."""
    from iiir.twin import scene

    m2r = scene.belt2robot(0.0) @ part.model2belt(0.0, 0.0, 0.0)
    return m2r, m2r[:3, :3] @ part.target_in_model + m2r[:3, 3], m2r[:3, :3] @ part.normal_in_model


def face_on_view(part: Part):
    """The plate resting on the twin's belt and the camera at d along its normal (Eq. (6))."""
    from iiir.inspect.targeting import camera_pose

    m2r, target, normal = resting_on_the_belt(part)
    u = m2r[:3, :3] @ part.image_x_in_model
    return model2camera(camera_pose(target, normal, part.standoff_mm, u), m2r)


def paper_area_bias(
    part: Part,
    belt_grays: Sequence[float] = (20.0, 90.0, 150.0),
    psfs_px: Sequence[float] = (0.0, 0.7, 1.5),
    thresholds: Sequence[float | None] = (None, 80.0, 122.5, 160.0),
) -> list[list]:
    """The paper method's area error (%) on a face-on image with no error source, against the
    belt's gray level, the lens's blur and the threshold (None: Otsu's, the paper's).

    The plate prints at gray 210, the mark at 35: a threshold halfway (122.5)
    counts a blurred edge's pixels by half; Otsu's threshold follows the image's
    histogram, which the belt's share and level move.
    """
    face = PlateFace.from_part(part)
    mc = face_on_view(part)
    true = float(part.mark["area_mm2"])
    rows = []
    for belt in belt_grays:
        for psf in psfs_px:
            cam = CameraModel(standoff_mm=part.standoff_mm, noise_gray=0.0, psf_sigma_px=psf)
            img = render(cam, face, lambda t: mc, 0.0, lighting=Lighting(belt_gray=belt))
            for thr in thresholds:
                m = measure_mark(img, "paper", threshold=thr)
                err = 100 * (area_mm2(m, paper.IMAGE_SCALE_MM_PER_PX) / true - 1)
                rows.append([belt, psf, "Otsu" if thr is None else thr, err])
    return rows


def error_budget(
    part: Part,
    seeds: Iterable[int],
    methods: Sequence[str] = ("paper", "improved"),
    lighting: Lighting | None = None,
    max_images: int | None = None,
) -> dict[str, dict[str, tuple[float, float]]]:
    """Each error source alone (every other off), none, and all: per method, the pooled mean
    relative speed (mm/s) and mean area error (%)."""
    full = ErrorModel()
    cases = {"none": ErrorModel.none()} | {n: full.only(n) for n in ERROR_SOURCES} | {"all": full}
    seeds = list(seeds)
    keys = [(name, m, s) for name in cases for m in methods for s in seeds]
    tasks = [(part, s, m, cases[name], lighting, max_images) for name, m, s in keys]
    runs = dict(zip(keys, map_tasks(_inspection_task, tasks, desc="error budget"), strict=True))
    out: dict[str, dict[str, tuple[float, float]]] = {m: {} for m in methods}
    for name in cases:
        for m in methods:
            t = pooled_table2([runs[name, m, s] for s in seeds if runs[name, m, s].ok])
            out[m][name] = (t["relative_speed_mm_s"]["average"], t["area_error_percent"]["average"])
    return out


def oracle_budget(
    part: Part,
    seeds: Iterable[int],
    lighting: Lighting | None = None,
    max_images: int | None = None,
) -> tuple[float, float]:
    """:func:`error_budget`'s "all" case for the improved method told the twin's truth
    (:data:`ORACLE`): the pooled mean relative speed (mm/s) and mean area error (%)."""
    seeds = list(seeds)
    tasks = [(part, s, ORACLE, ErrorModel(), lighting, max_images) for s in seeds]
    runs = map_tasks(_inspection_task, tasks, desc="error budget, oracle")
    t = pooled_table2([r for r in runs if r.ok])
    return t["relative_speed_mm_s"]["average"], t["area_error_percent"]["average"]


def misalignment_blur(
    part: Part, deltas_deg: Sequence[float], seeds: Iterable[int], max_images: int | None = None
) -> list[float]:
    """The paper method's open-loop relative speed (mm/s) with the belt misaligned by each
    delta and every other source off: what a calibration's rotation error does."""
    seeds = list(seeds)
    tasks = [
        (part, s, "paper", replace(ErrorModel.none(), belt_direction_deg=d), None, max_images)
        for d in deltas_deg
        for s in seeds
    ]
    runs = map_tasks(_inspection_task, tasks, desc="misalignment")
    n = len(seeds)
    return [
        pooled_table2(runs[k * n : (k + 1) * n])["relative_speed_mm_s"]["average"]
        for k in range(len(deltas_deg))
    ]


def budget_rows(results: dict[str, dict[str, tuple[float, float]]]) -> tuple[list, list]:
    header = ["source"] + [f"{m}: {q}" for m in results for q in ("speed (mm/s)", "area (%)")]
    names = list(next(iter(results.values())))
    return header, [[n, *(v for m in results for v in results[m][n])] for n in names]


def budget_shares(results) -> list[str]:
    """Which source dominates each method's relative speed and area error, and by how much
    (speeds of independent sources add roughly in quadrature, the area error linearly)."""
    lines = []
    for m, res in results.items():
        sq = {n: res[n][0] ** 2 for n in ERROR_SOURCES}
        lin = {n: res[n][1] - res["none"][1] for n in ERROR_SOURCES}
        top_speed = max(sq, key=sq.get)
        top_area = max(lin, key=lambda n: abs(lin[n]))
        lines.append(
            f"{m}: relative speed dominated by {top_speed} "
            f"({100 * sq[top_speed] / sum(sq.values()):.0f} %), area error by {top_area} "
            f"({100 * abs(lin[top_area]) / max(sum(abs(v) for v in lin.values()), 1e-12):.0f} %);"
            f" with no error the area reads {res['none'][1]:+.3f} % (the measurement's own bias)"
        )
    return lines


TABLE2_ROWS = {
    "relative_movement_mm": ("Relative movement", "mm"),
    "relative_speed_mm_s": ("Absolute relative speed", "mm/s"),
    "area_mm2": ("Area of circular mark", "mm^2"),
    "area_error_mm2": ("Error of area of circular mark", "mm^2"),
    "area_error_percent": ("Error of area (%)", "%"),
}


def inspection_records(rows: list[list], per: dict[str, np.ndarray], runs: int) -> list:
    """Notebook 05's rows of SUMMARY.md: Table 2 side by side (:func:`table2_side_by_side`'s
    rows) and the improved servo's identified loop delay (:func:`per_run`)."""
    fitted = "the belt's speed fluctuation was fitted to the paper method's average"
    pooled = (
        f"pooled over {runs} runs; belt disturbances on; both methods register with the belt "
        "prior; "
    )

    def note(r) -> str:
        parts = [pooled.rstrip("; ")] if r[0].endswith("average") else []
        if r[0].startswith("Absolute relative speed"):
            parts.append(fitted)
        if len(r) > 5:
            truth = f"{r[5]:.4f}"
            parts.append(f"improved told the commissioned cell; told the truth (oracle): {truth}")
        return "; ".join(parts)

    rec = [
        summary_row(
            f"Table 2: {r[0]}",
            "fitted" if r[0].startswith("Absolute relative speed") else "measured",
            r[1],
            r[2],
            r[3],
            r[4],
            note(r),
        )
        for r in rows
    ]
    imp = per["improved"]
    rec.append(
        summary_row(
            "loop delay identified / true (improved servo, mean over runs)",
            "measured",
            "s",
            None,
            None,
            f"{imp[:, 3].mean():.4f} / {imp[:, 4].mean():.4f}",
            "identified from a known excitation in each run's own frames",
        )
    )
    return rec
