"""Notebook 06's studies: the 6R robot's trajectory IK and its sensitivity to its own errors
(encoders, servo lag, placement)."""

from __future__ import annotations

from typing import Any

import numpy as np

from iiir import paper
from iiir.inspect.timing import reachable_interval
from iiir.kinematics.robot import Robot as Robot
from iiir.kinematics.sensitivity import joint_offset_position_error as joint_offset_position_error
from iiir.kinematics.sensitivity import link_offset_position_error as link_offset_position_error
from iiir.parts.library import Part
from iiir.parts.library import load_part as load_part
from iiir.studies.inspection import resting_on_the_belt
from iiir.studies.summary import rms, summary_row
from iiir.studies.window import follow_path


def plate_camera_start(part: Part) -> np.ndarray:
    """The camera pose (in R) that looks at the part's target along its normal at the
    stand-off, the part at the belt's origin at t = 0 (the twin's scene)."""
    from iiir.inspect.targeting import camera_pose

    _, target, normal = resting_on_the_belt(part)
    return camera_pose(target, normal, part.standoff_mm)


def follow_interval(
    robot,
    cam0: np.ndarray,
    x_min: float,
    x_max: float,
    speed: float,
    rate_hz: float = paper.CAMERA_FPS,
):
    """The camera carried from camera x = ``x_min`` to ``x_max`` at ``speed``, solved by
    trajectory IK: (times, camera poses, IK, joint speeds)."""
    from iiir.inspect.timing import carried_poses

    t = np.arange(0.0, (x_max - x_min) / speed, 1 / rate_hz)
    path = carried_poses(cam0, t, speed)
    path[:, 0, 3] += x_min - cam0[0, 3]
    return follow_path(robot, t, path, rate_hz)


def encoder_lag_study(robot, joints, path, rate_hz: float, counts, taus_s) -> dict[str, Any]:
    """Notebook 06: the camera's motion error from encoder quantisation (RMS position and
    relative speed per counts per revolution) and from servo lag (means after the first
    second, per time constant)."""
    from iiir.kinematics import sensitivity
    from iiir.twin import motion

    dt = 1 / rate_hz
    cut = slice(int(rate_hz), None)  # after the first second: the servo has settled
    enc = [
        sensitivity.camera_motion_error(robot, motion.quantise(joints, c), path, dt) for c in counts
    ]
    lag = [
        sensitivity.camera_motion_error(robot, motion.servo_response(joints, dt, tau), path, dt)
        for tau in taus_s
    ]
    return {
        "rate_hz": float(rate_hz),
        "counts": list(counts),
        "taus_s": list(taus_s),
        "encoder_position_rms_mm": [rms(e["position_error_norm_mm"]) for e in enc],
        "encoder_speed_rms_mm_s": [rms(e["relative_speed_mm_s"]) for e in enc],
        "lag_position_mean_mm": [float(e["position_error_norm_mm"][cut].mean()) for e in lag],
        "lag_speed_mean_mm_s": [float(e["relative_speed_mm_s"][cut].mean()) for e in lag],
    }


PLACEMENT_HEADER = [
    "lateral offset (mm)",
    "window x_min (mm)",
    "window x_max (mm)",
    "min manipulability",
]


def placement_study(robot, cam0: np.ndarray, offsets_mm, xs: np.ndarray, speed: float):
    """Notebook 06: the part placed sideways on the belt by each offset: the manipulability
    along the belt (curves) and, per offset, the following window and its least
    manipulability (rows under ``PLACEMENT_HEADER``)."""
    curves, rows = {}, []
    for dy in offsets_mm:
        cam = cam0.copy()
        cam[1, 3] += dy
        out = reachable_interval(robot, cam, xs, velocity_mm_s=[speed, 0, 0])
        ok = out.reachable
        mm = np.full(len(xs), np.nan)
        mm[ok] = robot.manipulability(out.joints[ok])
        curves[float(dy)] = mm
        inside = (xs >= out.x_min) & (xs <= out.x_max)
        least = float(np.nanmin(mm[inside])) if inside.any() else None
        rows.append([float(dy), out.x_min, out.x_max, least])
    return curves, rows


def robot_records(x_min: float, x_max: float, ik, e_joint: np.ndarray) -> list[dict]:
    """Notebook 06's rows of SUMMARY.md."""
    return [
        summary_row(
            "IRB 2400 reachable following window for the plate (camera x)",
            "measured",
            "mm",
            None,
            x_max - x_min,
            None,
            f"from {x_min:.0f} to {x_max:.0f} mm; the paper gives no working range",
        ),
        summary_row(
            "trajectory IK worst residual along the window",
            "measured",
            "mm",
            None,
            float(ik.position_error_mm.max()),
            None,
            f"{len(ik.joints)} poses",
        ),
        summary_row(
            "camera error from 0.01 deg joint offsets (RMS, worst along the window)",
            "measured",
            "mm",
            None,
            float(np.max(e_joint)),
            None,
            "",
        ),
    ]


ENCODER_HEADER = ["counts/rev", "position RMS (mm)", "relative speed RMS (mm/s)"]


def encoder_rows(study: dict[str, Any]) -> list[list]:
    """:func:`encoder_lag_study`'s encoder rows: per resolution, the camera's position and
    relative speed RMS."""
    keys = ("counts", "encoder_position_rms_mm", "encoder_speed_rms_mm_s")
    return [list(r) for r in zip(*(study[k] for k in keys), strict=True)]
