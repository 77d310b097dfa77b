"""A pick run's rows (one per trial: the judgement and what the pipeline measured) and its
summary, as ``iiir pick`` writes them."""

from __future__ import annotations

from typing import Any

import numpy as np


def pick_row(trial: int, outcome: dict[str, Any], plan) -> dict[str, Any]:
    """One trial's row: the pick's judgement (its errors) and the pipeline's own measures."""
    return {
        "trial": trial + 1,
        "height_mm": outcome["height_mm"],
        "picked": outcome["picked"],
        "xy_error_mm": outcome["xy_error_mm"],
        "x_error_mm": outcome["x_error_mm"],
        "y_error_mm": outcome["y_error_mm"],
        "z_error_mm": outcome["z_error_mm"],
        "measured_height_mm": plan.height,
        "frames": plan.frames,
    }


def summarize(rows: list[dict], speed_mm_s: float, method: str, seed: int) -> dict[str, Any]:
    """The run's summary: how many were picked, the XY and Z errors' mean, std and worst."""

    def stats(key):
        v = np.array([r[key] for r in rows], float)
        return {
            "mean": float(v.mean()),
            "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
            "worst": float(v.max()),
        }

    return {
        "method": method,
        "speed_mm_s": float(speed_mm_s),
        "seed": int(seed),
        "trials": len(rows),
        "picked": int(sum(r["picked"] for r in rows)),
        "xy_error_mm": stats("xy_error_mm"),
        "z_error_mm": stats("z_error_mm"),
    }
