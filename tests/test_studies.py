"""The notebooks' studies give what their parts give when run by hand."""

import numpy as np

from iiir import studies
from iiir.cell import Cell
from iiir.parts import load_part
from iiir.pipeline import PlanSettings, plan_inspection
from iiir.robot import Robot
from iiir.scanner import scan_part
from iiir.timing import box_window


def test_window_trials_rows_are_the_box_and_robot_windows_of_each_placement():
    plate, cell = load_part("plate"), Cell.twin()
    settings = PlanSettings(dt_s=0.5)
    speeds = [33.8, 67.6]
    rows, placed = studies.window_trials(
        plate, cell, "abb_irb2400", settings, [500, 501], speeds, cell.working_range_x_mm
    )
    assert placed == 2 and rows.shape == (4, len(studies.WINDOW_COLUMNS))
    np.testing.assert_array_equal(rows[:, 0], [33.8, 33.8, 67.6, 67.6])  # speed by speed
    # the second placement at the first speed, by hand
    plan = plan_inspection(
        plate, scan_part(plate, seed=501).points_in_scanner, cell, Robot("abb_irb2400"), settings
    )
    box = box_window(plan.target.camera2robot()[:3, 3], 33.8, cell.working_range_x_mm)
    np.testing.assert_allclose(rows[1, 1:4], [box.t1, box.t2, box.duration_s])
    # twice the speed, half the box window; the robot's window is never longer than its reach
    np.testing.assert_allclose(rows[2:, 3], rows[:2, 3] / 2, rtol=1e-9)
    assert np.all(rows[:, 6] > 0)


def test_inspection_runs_keep_seeds_and_methods_apart():
    plate = load_part("plate")
    runs = studies.inspection_runs(plate, [3, 4], ("paper", "improved"), max_images=3)
    assert [len(runs[m]) for m in ("paper", "improved")] == [2, 2]
    assert all(r.method == m for m in runs for r in runs[m])
    again = studies.inspection_runs(plate, [4], ("improved",), max_images=3)["improved"][0]
    np.testing.assert_array_equal(again.areas_mm2, runs["improved"][1].areas_mm2)
