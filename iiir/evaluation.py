"""Monte Carlo evaluation of registration against the twin's truth (notebook 02, benchmarks)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from .parts import Part
from .registration import Model, pose_errors, register
from .scanner import ScannerModel, scan_part

#: A registration is a success when its status is ok and its pose within these of the truth
#: (rotation, and position of the carried target).
SUCCESS_DEG, SUCCESS_MM = 2.0, 2.0
#: A pose this far from the truth is a different pose (a wrong one), not an imprecise one.
WRONG_DEG, WRONG_MM = 5.0, 5.0


def is_success(row: dict[str, Any]) -> bool:
    """Status ok and the pose within ``SUCCESS_DEG`` / ``SUCCESS_MM`` of the truth."""
    return (
        row["status"] == "ok"
        and row["rotation_deg"] < SUCCESS_DEG
        and row["target_mm"] < SUCCESS_MM
    )


def _scans(part: Part, seeds: Iterable[int], scanner: ScannerModel):
    """Yield (seed, scan, points in the scanner frame, per-point noise or None) per seed."""
    for seed in seeds:
        scan = scan_part(part, seed=seed, scanner=scanner)
        pts = scan.points_in_scanner
        yield seed, scan, pts, scanner.depth_noise(pts) if scanner.noise_mm.max() > 0 else None


def registration_trials(
    part: Part,
    methods: Sequence[str],
    seeds: Iterable[int],
    scanner: ScannerModel | None = None,
    voxel_size: float = 4.0,
    model: Model | None = None,
) -> list[dict[str, Any]]:
    """Scan the part at random placements and register each scan with every method.

    Returns one row per (seed, method): status, errors against the truth
    (rotation, centroid, carried target), time, fitness and the noise estimate.
    """
    scanner = scanner or ScannerModel()
    model = model or Model.from_part(part)
    rows = []
    for seed, scan, pts, noise in _scans(part, seeds, scanner):
        for method in methods:
            res = register(
                model,
                pts,
                method,
                voxel_size=voxel_size,
                seed=seed,
                viewpoint=scan.viewpoints_in_scanner,
                noise_mm=noise,
            )
            err = pose_errors(res.model2scanner, scan.model2scanner, model, part.target_in_model)
            rows.append(
                {
                    "part": part.name,
                    "seed": seed,
                    "method": method,
                    "status": res.status,
                    "seconds": res.seconds,
                    "fitness": res.fitness,
                    "noise_mm": res.noise_mm,
                    **err,
                }
            )
    for row in rows:
        row["success"] = is_success(row)
        row["wrong_ok"] = row["status"] == "ok" and is_wrong(row)
    return rows


def is_wrong(row: dict[str, Any]) -> bool:
    """The pose is a different one: beyond ``WRONG_DEG`` or ``WRONG_MM`` of the truth."""
    return row["rotation_deg"] > WRONG_DEG or row["target_mm"] > WRONG_MM


def summarise(rows: list[dict[str, Any]], by: Sequence[str] = ("part", "method")) -> list[dict]:
    """Per group: number of trials, success rate, wrong poses reported ok (beyond 5 deg or
    5 mm), ok poses less precise than the success bounds, share of each status, and median /
    90th-percentile errors and median time."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in by), []).append(r)
    out = []
    for key, rs in groups.items():
        rot = np.array([r["rotation_deg"] for r in rs])
        tgt = np.array([r["target_mm"] for r in rs])
        out.append(
            {
                **dict(zip(by, key, strict=True)),
                "n": len(rs),
                "success": float(np.mean([r["success"] for r in rs])),
                "wrong_ok": int(sum(r["wrong_ok"] for r in rs)),
                "imprecise_ok": int(
                    sum(r["status"] == "ok" and not r["success"] and not r["wrong_ok"] for r in rs)
                ),
                "ok": float(np.mean([r["status"] == "ok" for r in rs])),
                "ambiguous": float(np.mean([r["status"] == "ambiguous" for r in rs])),
                "failed": float(np.mean([r["status"] == "failed" for r in rs])),
                "rotation_deg_median": float(np.median(rot)),
                "rotation_deg_p90": float(np.percentile(rot, 90)),
                "target_mm_median": float(np.median(tgt)),
                "target_mm_p90": float(np.percentile(tgt, 90)),
                "seconds_median": float(np.median([r["seconds"] for r in rs])),
            }
        )
    return out


def scaled_scanner(noise_scale: float = 1.0, outlier_fraction: float | None = None) -> ScannerModel:
    """The twin's scanner with its noise scaled and, optionally, another outlier fraction."""
    base = ScannerModel()
    out = replace(base, noise_mm=base.noise_mm * noise_scale)
    if outlier_fraction is not None:
        out = replace(out, outlier_fraction=outlier_fraction)
    return out


def normal_trials(
    part: Part,
    radii_mm: Sequence[float],
    seeds: Iterable[int],
    scanner: ScannerModel | None = None,
    model: Model | None = None,
) -> list[dict[str, Any]]:
    """Normal error at the carried target against the twin's truth, per scan and radius.

    Each scan is registered (belt prior); the normal at P'_t is then found by
    the paper's LSA plane fit, by the noise-weighted fit, and taken from the
    model through the registration. Rows: seed, method, radius, angle error
    (deg) against the true normal, number of points; a fit that fails (too few
    points) is a row with ``angle_deg`` NaN and the reason.
    """
    from .registration import carry_normal, carry_target
    from .targeting import angle_deg, fit_normal_lsa

    scanner = scanner or ScannerModel()
    model = model or Model.from_part(part)
    rows = []
    for seed, scan, pts, sigma in _scans(part, seeds, scanner):
        res = register(model, pts, "prior", viewpoint=scan.viewpoints_in_scanner, noise_mm=sigma)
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
                "angle_deg": angle_deg(carried, truth),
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
