"""Notebook 11's studies: commissioning the twin's cell against its truth over many seeds, and
the real eye-in-hand set beside OpenCV's five hand-eye methods."""

from __future__ import annotations

from typing import Any

import numpy as np

from iiir.frames import rotation_angle
from iiir.inspect.cell import Cell
from iiir.inspect.handeye import calibrate_hand_eye as calibrate_hand_eye
from iiir.inspect.handeye import read_set as read_set
from iiir.parallel import map_tasks
from iiir.studies.summary import summary_row
from iiir.twin.commission import commission_twin, truth_cell
from iiir.twin.commission import commissioning_data as commissioning_data

#: A procedure's uncertainty covers its error where the error is within this many of its
#: standard uncertainties (a 95 % interval).
COVERAGE_K = 2.0
#: The goals of the commissioning, per quantity (the error's bound, in the quantity's unit).
GOALS = {
    "belt direction (deg)": 0.2,
    "belt speed (%)": 0.2,
    "fx (%)": 0.5,
    "fy (%)": 0.5,
    "camera2flange translation (mm)": 1.0,
    "camera2flange rotation (deg)": 0.2,
    "loop delay (ms)": 2.0,
    "command delay (ms)": 2.0,
}


def errors_against_truth(cell: Cell, truth: Cell) -> dict[str, tuple[float, float]]:
    """Each commissioned quantity's error against the truth and the procedure's own
    uncertainty, in the units of :data:`GOALS`."""
    p = cell.provenance
    d = np.degrees(
        np.arccos(np.clip(cell.belt.direction_in_robot @ truth.belt.direction_in_robot, -1, 1))
    )
    ci, ti = cell.camera.intrinsics, truth.camera.intrinsics
    fstd = p["camera.intrinsics"].std
    C, T = cell.camera.camera2flange, truth.camera.camera2flange
    cstd = p["camera.camera2flange"].std
    return {
        "belt direction (deg)": (float(d), p["belt.direction_in_robot"].std),
        "belt speed (%)": (
            100 * (cell.belt.speed_mm_s / truth.belt.speed_mm_s - 1),
            100 * p["belt.speed_mm_s"].std / truth.belt.speed_mm_s,
        ),
        "fx (%)": (100 * (ci.fx / ti.fx - 1), 100 * fstd[0] / ti.fx),
        "fy (%)": (100 * (ci.fy / ti.fy - 1), 100 * fstd[1] / ti.fy),
        "camera2flange translation (mm)": (float(np.linalg.norm(C[:3, 3] - T[:3, 3])), cstd[0]),
        "camera2flange rotation (deg)": (
            float(np.degrees(rotation_angle(C[:3, :3], T[:3, :3]))),
            cstd[1],
        ),
        "loop delay (ms)": (
            1000 * (cell.delays.loop_s - truth.delays.loop_s),
            1000 * p["delays.loop_s"].std,
        ),
        "command delay (ms)": (
            1000 * (cell.delays.command_s - truth.delays.command_s),
            1000 * p["delays.command_s"].std,
        ),
    }


def _seed_task(seed: int) -> dict[str, tuple[float, float]]:
    return errors_against_truth(commission_twin(seed), truth_cell())


def commissioning_study(seeds) -> list[dict[str, tuple[float, float]]]:
    """Commission the twin once per seed (one Dask task each) and score it against the truth."""
    return map_tasks(_seed_task, [(int(s),) for s in seeds], desc="commissioning")


COMMISSION_HEADER = [
    "quantity",
    "goal",
    "mean |error|",
    "worst |error|",
    "median std",
    f"covered (|error| <= {COVERAGE_K:g} std)",
    "within goal",
]


def commissioning_table(study: list[dict[str, tuple[float, float]]]) -> list[list]:
    """Per quantity: its goal, the mean and worst error over the seeds, the procedure's median
    uncertainty, the share of seeds its uncertainty covers, the share within the goal."""
    rows = []
    for q, goal in GOALS.items():
        e = np.abs([s[q][0] for s in study])
        sd = np.array([s[q][1] for s in study], float)
        rows.append(
            [
                q,
                goal,
                float(e.mean()),
                float(e.max()),
                float(np.median(sd)),
                float(np.mean(e <= COVERAGE_K * sd)),
                float(np.mean(e <= goal)),
            ]
        )
    return rows


HANDEYE_HEADER = ["method", "spread mean (mm)", "spread worst (mm)"]


def handeye_rows(result: dict[str, Any]) -> list[list]:
    """The real set: iiir's procedure beside OpenCV's five methods (the same photos and dots)."""
    rows = [["iiir (joint + consistency refinement)", *result["spread_mm"].values()]]
    for m, r in result["opencv"]["hand_eye"].items():
        rows.append([f"OpenCV {m}", r["spread_mm"]["mean"], r["spread_mm"]["worst"]])
    return rows


def commission_records(table: list[list], seeds: int, handeye: dict[str, Any]) -> list:
    """Notebook 11's rows of SUMMARY.md."""
    rows = [
        summary_row(
            f"commissioning: {r[0]}, mean |error| / worst",
            "measured",
            r[0].split("(")[-1].rstrip(")"),
            None,
            None,
            f"{r[2]:.3f} / {r[3]:.3f}",
            f"goal {r[1]:g}; {seeds} seeds; the procedure's std covers the error in "
            f"{100 * r[5]:.0f} % ({COVERAGE_K:g} std); within the goal in {100 * r[6]:.0f} %",
        )
        for r in table
    ]
    best = min(r["spread_mm"]["mean"] for r in handeye["opencv"]["hand_eye"].values())
    rows.append(
        summary_row(
            "real eye-in-hand set: the grid's centre in the base, spread mean / worst",
            "measured",
            "mm",
            None,
            f"{best:.2f} (OpenCV's best of five)",
            f"{handeye['spread_mm']['mean']:.2f} / {handeye['spread_mm']['worst']:.2f}",
            f"{sum(p['used'] for p in handeye['photos'])} of {len(handeye['photos'])} photos at "
            f"{handeye['spacing_mm']:g} mm spacing (the photos support "
            f"{handeye['spacing_supported_mm']:.1f}); ROS-Industrial industrial_calibration data",
        )
    )
    return rows
