"""Notebook 01's studies and tables: Section 2's calibration, Table 1 and the fits beside it."""

from __future__ import annotations

import numpy as np

from iiir import paper
from iiir.frames import apply_transform as apply_transform
from iiir.inspect.calibration import METHODS as METHODS
from iiir.inspect.calibration import calibrate as calibrate
from iiir.inspect.calibration import read_pairs as read_pairs
from iiir.inspect.calibration import residuals as residuals
from iiir.studies.summary import rms, summary_row
from iiir.twin.calibration import CalibrationTwin as CalibrationTwin
from iiir.twin.calibration import error_study as error_study
from iiir.twin.calibration import residual_statistics_spread as residual_statistics_spread


def table1_rows(residuals_mm: dict) -> list[list]:
    """Table 1 side by side: per axis, the paper's and the reproduced mean and std."""
    t = paper.TABLE1
    return [
        [label, t[k]["mean"], residuals_mm[k]["mean"], t[k]["std"], residuals_mm[k]["std"]]
        for k, label in TABLE1_AXES
    ]


def table1_spread_lines(spread: dict, bundled: dict | None = None) -> list[str]:
    """Where Table 1's std (and the Euclidean mean) falls among simulated experiments."""
    out = []
    for key, _ in TABLE1_AXES:
        for stat in ["std"] + (["mean"] if key == "euclidean" else []):
            v = spread[key][stat]
            ref = paper.TABLE1[key][stat]
            out.append(
                f"{key:9s} {stat}: twin {v.mean():.4f} +- {v.std():.4f} mm, paper {ref} at "
                f"percentile {100 * np.mean(v < ref):.0f}"
            )
    return out


CALIBRATION_HEADER = [
    "method",
    "residual mean (mm)",
    "held-out RMSE (mm)",
    "bootstrap predicted RMS (mm)",
    "true error mean (mm)",
    "true error RMS (mm)",
    "true error max (mm)",
    "rotation error (deg)",
]


def calibration_methods(fits: dict, twin) -> list[list]:
    """Per fit: its residual, cross-validation and bootstrap figures (what a real cell can
    compute) beside its true error over the inspection range (what only the twin knows)."""
    rows = []
    for m, c in fits.items():
        err = twin.error_of(c.scanner2robot)
        rows.append(
            [
                m,
                c.residuals_mm["euclidean"]["mean"],
                c.cross_validation["rmse_mm"],
                c.predicted_error_mm["rms"],
                err["mean"],
                err["rms"],
                err["max"],
                twin.rotation_error_deg(c.scanner2robot),
            ]
        )
    return rows


def calibration_error_curves(studies_by_x: dict) -> dict[str, list[float]]:
    """RMS over trials of each fit's (and the Cramer-Rao bound's) error, per study setting
    (``iiir.twin.calibration.error_study`` outputs keyed by N or by anisotropy)."""
    keys = ("lsa", "rigid", "weighted", "crb")
    return {m: [rms(st[m]) for st in studies_by_x.values()] for m in keys}


def calibration_anisotropy(ratios, trials: int, n: int = 100) -> dict[float, dict]:
    """Notebook 01: :func:`iiir.twin.calibration.error_study` with the scanner's depth noise
    ``ratio`` times its lateral noise (1.0, 0.85, ratio mm), per ratio."""
    from iiir.twin.calibration import CalibrationTwin, error_study

    return {
        k: error_study(
            CalibrationTwin(noise_mm=np.array([1.0, 0.85, 1.0 * k])),
            n,
            trials,
            seed=20_000 + int(10 * k),
        )
        for k in ratios
    }


def calibration_records(lsa, weighted, twin, n100: dict, trials: int) -> list[dict]:
    """Notebook 01's rows of SUMMARY.md."""
    rows = []
    for key, label in TABLE1_AXES:
        for stat in ("mean", "std"):
            measured = stat == "mean" and key != "euclidean"
            rows.append(
                summary_row(
                    f"Table 1: {label} error {stat}",
                    "measured" if measured else "fitted",
                    "mm",
                    paper.TABLE1[key][stat],
                    lsa.residuals_mm[key][stat],
                    weighted.residuals_mm[key][stat],
                    "improved = weighted rigid fit"
                    + (
                        ""
                        if measured
                        else (
                            "; the twin scanner's noise per axis was fitted to Table 1's std: "
                            "a consistency check, not a reproduction"
                        )
                    ),
                )
            )
    rows.append(
        summary_row(
            "transformation error RMS over the inspection range, N = 100 (bundled run)",
            "measured",
            "mm",
            None,
            twin.error_of(lsa.scanner2robot)["rms"],
            twin.error_of(weighted.scanner2robot)["rms"],
            "against the twin's truth",
        )
    )
    rows.append(
        summary_row(
            f"transformation error RMS, N = 100, {trials} trials",
            "measured",
            "mm",
            None,
            rms(n100["lsa"]),
            rms(n100["weighted"]),
            f"rigid {rms(n100['rigid']):.4f}, Cramer-Rao bound {rms(n100['crb']):.4f}",
        )
    )
    return rows


TABLE1_AXES = [("x", "X"), ("y", "Y"), ("z", "Z"), ("euclidean", "Euclidean")]


TABLE1_HEADER = [
    "errors",
    "paper average (mm)",
    "reproduced average (mm)",
    "paper std (mm)",
    "reproduced std (mm)",
]
