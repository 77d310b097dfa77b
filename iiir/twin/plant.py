"""The plant's twin cells: what a station of the supervised line runs on one part."""

from __future__ import annotations


def cell_work(cell: str, part: int) -> dict:
    """The cell twin's work on one part: an improved inspection of the plate (two images), or
    one improved pick from the belt at 30 mm/s; seeded by the part. The twins are imported
    here, in the station's worker process, so that the station itself starts at once."""
    from iiir.parts.library import load_part
    from iiir.twin.inspection import run_inspection
    from iiir.twin.pickcell import run_pick

    if cell == "inspect":
        run = run_inspection(
            load_part("plate"), seed=part, method="improved", max_images=2, progress=False
        )
        return {
            "status": run.summary.get("status"),
            "area_error_percent": run.summary.get("area_error_percent", {}).get("average"),
        }
    _, s = run_pick(30.0, 1, "improved", seed=part)
    return {"picked": s["picked"], "xy_error_mm": s["xy_error_mm"]["mean"]}
