"""Notebook 03's studies: the normal at the target (Eqs. (6), (8)) from scans of the twin."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from iiir import paper
from iiir.frames import angles_from_normal as angles_from_normal
from iiir.inspect.targeting import fit_normal_lsa as fit_normal_lsa
from iiir.parallel import map_tasks
from iiir.parts.library import Part
from iiir.parts.library import load_part as load_part
from iiir.registration import (
    Model,
    register,
)
from iiir.registration import carry_normal as carry_normal
from iiir.registration import carry_target as carry_target
from iiir.studies.summary import rms, summary_row
from iiir.twin.cell import twin_cell
from iiir.twin.scanner import ScannerModel, scan_part

NORMAL_HEADER = ["radius (mm)", "LSA RMS (deg)", "weighted RMS (deg)"]


def normal_by_radius(rows: list[dict], radii: Sequence[float]) -> tuple[list[list], float]:
    """Notebook 03: the RMS angle error per fitting radius of the LSA and weighted plane fits
    (rows under ``NORMAL_HEADER``), and the model normal's RMS error, from
    :func:`normal_trials`' rows."""

    def err(method, radius=None):
        return rms(
            r["angle_deg"]
            for r in rows
            if r["method"] == method and (radius is None or r["radius_mm"] == radius)
        )

    return [[rad, err("lsa", rad), err("weighted", rad)] for rad in radii], err("model")


def normal_robustness(
    part: Part, noise_scales: Sequence[float], outliers_percent: Sequence[float], seeds
) -> dict[str, dict[str, list[float]]]:
    """Notebook 03: the RMS normal error (20 mm fits, and the carried model normal) as the
    scanner's noise grows (x Table 1) and as outliers are added (percent)."""
    from iiir.studies.registration import scaled_scanner

    seeds = list(seeds)
    out = {}
    for label, values, make in (
        ("noise (x Table 1)", noise_scales, lambda v: scaled_scanner(v)),
        ("outliers (%)", outliers_percent, lambda v: scaled_scanner(1.0, v / 100)),
    ):
        curves = {"values": list(values), "lsa": [], "weighted": [], "model": []}
        for v in values:
            rs = normal_trials(part, [20.0], seeds, scanner=make(v))
            for m in ("lsa", "weighted", "model"):
                curves[m].append(rms(r["angle_deg"] for r in rs if r["method"] == m))
        out[label] = curves
    return out


def normal_to_camera(standoff_mm: float, deltas_deg: Sequence[float]):
    """(header, rows): what a normal error does to the camera at the stand-off: sideways
    shift d sin, stand-off change d (1 - cos), and the imaged area's loss (1 - cos)."""
    header = [
        "normal error (deg)",
        "camera sideways (mm)",
        "stand-off change (mm)",
        "area loss (%)",
    ]
    rows = []
    for x in deltas_deg:
        a = np.radians(x)
        rows.append([x, standoff_mm * a, standoff_mm * (1 - np.cos(a)), 100 * (1 - np.cos(a))])
    return header, rows


def normal_records(lsa20: float, model_err: float, lsa_angles, model_angles) -> list[dict]:
    """Notebook 03's rows of SUMMARY.md."""
    return [
        summary_row(
            "plate normal angle error, RMS",
            "measured",
            "deg",
            None,
            lsa20,
            model_err,
            "reproduced = LSA plane fit, 20 mm; improved = model normal carried by the "
            "registration",
        ),
        summary_row(
            "plate normal direction theta / phi",
            "constructed",
            "deg",
            f"{paper.PLATE_THETA_DEG} / {paper.PLATE_PHI_DEG}",
            "{:.2f} / {:.2f}".format(*lsa_angles),
            "{:.2f} / {:.2f}".format(*model_angles),
            "one scan; the plate was built to the paper's angles: the fit finds them back, it "
            "does not reproduce them",
        ),
    ]


def normal_trials(
    part: Part,
    radii_mm: Sequence[float],
    seeds: Iterable[int],
    scanner: ScannerModel | None = None,
    model: Model | None = None,
) -> list[dict[str, Any]]:
    """Normal error at the carried target against the twin's truth, per scan and radius.

    Each scan is registered (belt prior, the twin's belt given); the normal at
    P'_t is then found by the paper's LSA plane fit, by the noise-weighted
    fit, and taken from the model through the registration. Rows: seed,
    method, radius, angle error (deg) against the true normal, number of
    points; a fit that fails (too few points) is a row with ``angle_deg`` NaN
    and the reason.
    """
    scanner = scanner or ScannerModel()
    seeds = list(seeds)
    if model is not None:  # the caller's own model: here, in this process
        per_seed = [_normal_seed(part, radii_mm, s, scanner, model) for s in seeds]
    else:  # one Dask task per seed (iiir.parallel)
        tasks = [(part, tuple(radii_mm), s, scanner) for s in seeds]
        per_seed = map_tasks(_normal_seed, tasks, desc="normal trials")
    return [r for rows in per_seed for r in rows]


def _normal_seed(part, radii_mm, seed, scanner, model=None) -> list[dict[str, Any]]:
    """The rows of one seed of :func:`normal_trials`."""
    from iiir.inspect.targeting import angle_deg, fit_normal_lsa
    from iiir.registration import carry_normal, carry_target

    model = model or Model.from_part(part)
    cell = twin_cell()
    b2s = cell.belt2scanner()
    rows = []
    scan = scan_part(part, seed=seed, scanner=scanner)
    pts = scan.points_in_scanner
    res = register(model, pts, "prior", belt2scanner=b2s, viewpoint=cell.viewpoints_in_scanner)
    truth = carry_normal(scan.model2scanner, part.normal_in_model)
    p_t = carry_target(res.model2scanner, part.target_in_model)
    carried = carry_normal(res.model2scanner, part.normal_in_model)
    noise = scanner.noise_at(np.array([p_t[2]]))[0]
    rows.append(
        {
            "seed": seed,
            "method": "model",
            "radius_mm": np.nan,
            "n_points": 0,
            "angle_deg": float(np.degrees(np.arccos(np.clip(carried @ truth, -1, 1)))),
            "registration": res.status,
        }
    )
    for r in radii_mm:
        for method, kw in (("lsa", {}), ("weighted", {"noise_mm": noise})):
            try:
                fit = fit_normal_lsa(pts, p_t, carried, r, **kw)
                rows.append(
                    {
                        "seed": seed,
                        "method": method,
                        "radius_mm": r,
                        "n_points": fit.n_points,
                        "angle_deg": angle_deg(fit.normal, truth),
                        "registration": res.status,
                    }
                )
            except ValueError as exc:
                rows.append(
                    {
                        "seed": seed,
                        "method": method,
                        "radius_mm": r,
                        "n_points": 0,
                        "angle_deg": np.nan,
                        "reason": str(exc),
                        "registration": res.status,
                    }
                )
    return rows
