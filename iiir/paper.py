"""The numbers the paper reports, for side-by-side comparison (units as in the paper)."""

from __future__ import annotations

#: Section 2, Table 1: residuals of the LSA calibration, N = 100 (mm).
CALIBRATION_N = 100
TABLE1 = {
    "x": {"mean": -0.0012, "std": 0.9844},
    "y": {"mean": 0.0002, "std": 0.8312},
    "z": {"mean": -0.0002, "std": 1.9227},
    "euclidean": {"mean": 2.0041, "std": 1.1577},
}

#: Sections 2 and 4: the experiment.
BELT_SPEED_MM_S = 33.8
PLATE_THETA_DEG = -45.0
PLATE_PHI_DEG = 28.7
MARK_AREA_MM2 = 301.69
IMAGE_SCALE_MM_PER_PX = 0.1865
IMAGE_INTERVAL_S = 0.5
CAMERA_FPS = 60.0

#: Section 4, Table 2: average, standard deviation, worst case.
TABLE2 = {
    "relative_movement_mm": {"average": 0.2460, "std": 0.1532, "worst": 0.6521},
    "relative_speed_mm_s": {"average": 0.3358, "std": 0.2261, "worst": 0.9420},
    "area_mm2": {"average": 305.3595, "std": 0.7186, "worst": 306.9022},
    "area_error_mm2": {"average": 3.6695, "std": 0.7186, "worst": 5.2122},
    "area_error_percent": {"average": 1.21, "std": None, "worst": 1.73},
}
