"""Notebook 04's studies: the time window (Eqs. (9)-(11)), box and robot windows, and the
followed path."""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from iiir import paper
from iiir.inspect.calibration import calibrate as calibrate
from iiir.inspect.calibration import read_pairs as read_pairs
from iiir.inspect.plan import PlanSettings as PlanSettings
from iiir.inspect.plan import plan_inspection as plan_inspection
from iiir.kinematics.robot import Robot as Robot
from iiir.parallel import map_tasks
from iiir.parts.library import Part
from iiir.parts.library import load_part as load_part
from iiir.studies.summary import summary_row
from iiir.twin.cell import twin_cell as twin_cell
from iiir.twin.commission import truth_cell
from iiir.twin.scanner import scan_part as scan_part

#: The columns of :func:`window_trials`' rows.
WINDOW_COLUMNS = (
    "speed_mm_s",
    "box_t1_s",
    "box_t2_s",
    "box_duration_s",
    "robot_t1_s",
    "robot_t2_s",
    "robot_duration_s",
)


def window_trials(
    part: Part,
    cell,
    robot_name: str,
    settings,
    seeds: Iterable[int],
    speeds_mm_s: Sequence[float],
    working_range_x_mm: tuple[float, float],
) -> tuple[np.ndarray, int]:
    """Notebook 04's study: random placements of the part, each scanned and planned with the
    cell's calibration, then the box window (Eqs. (9)-(11) with the working range) and the
    robot's own window at each belt speed. Returns rows (``WINDOW_COLUMNS``; speed by speed,
    placements in seed order) and the number of placements that could be planned. One Dask
    task per placement."""
    speeds = tuple(float(v) for v in speeds_mm_s)
    tasks = [(part, cell, robot_name, settings, s, speeds, working_range_x_mm) for s in seeds]
    per_seed = [r for r in map_tasks(_window_task, tasks, desc="window trials") if r]
    rows = [r[k] for k in range(len(speeds)) for r in per_seed]
    return np.array(rows, dtype=float).reshape(-1, len(WINDOW_COLUMNS)), len(per_seed)


WINDOW_HEADER = [
    "V (mm/s)",
    "box t1 (s)",
    "box t2 (s)",
    "box duration (s)",
    "robot t1 (s)",
    "robot t2 (s)",
    "robot duration (s)",
]


def window_medians(rows: np.ndarray) -> list[list[float]]:
    """Per belt speed, the median of every column of :func:`window_trials`' rows (the
    table under ``WINDOW_HEADER``)."""
    return [
        [float(v), *np.nanmedian(rows[rows[:, 0] == v, 1:], axis=0).tolist()]
        for v in np.unique(rows[:, 0])
    ]


def follow_window(robot, plan, speed: float | None = None, rate_hz: float = paper.CAMERA_FPS):
    """The camera following the plan's target through the robot's window at ``rate_hz``, along
    the plan's belt direction at its speed (or ``speed``): (times, camera poses in R, the
    trajectory IK, joint speeds)."""
    from iiir.inspect.timing import carried_poses

    v = plan.speed_mm_s if speed is None else speed
    tt = np.arange(plan.robot.t1, plan.robot.t2, 1 / rate_hz)
    start = plan.target.camera2robot(plan.direction)
    return follow_path(robot, tt, carried_poses(start, tt, v, plan.direction), rate_hz)


def follow_path(robot, times_s, path, rate_hz: float):
    """(times, camera poses, trajectory IK, joint speeds) of a camera path."""
    ik = robot.ik_trajectory(path, "camera")
    vel, _ = robot.joint_rates(ik.joints, 1 / rate_hz)
    return times_s, path, ik, vel


def oracle_windows(
    part: Part,
    cell,
    robot_name: str,
    settings,
    seeds: Iterable[int],
    speed_mm_s: float,
    working_range_x_mm: tuple[float, float],
) -> np.ndarray:
    """:func:`window_trials` at one belt speed with the planner told the twin's truth (its
    belt, noise and camera) in place of the commissioned cell, the same calibration
    (``cell``'s scanner2robot) kept: the oracle beside the headline."""
    oracle = replace(truth_cell(), scanner2robot=cell.scanner2robot)
    rows, _ = window_trials(
        part, oracle, robot_name, settings, seeds, (speed_mm_s,), working_range_x_mm
    )
    return rows


def window_records(
    plan, rows: np.ndarray, speed: float, oracle_rows: np.ndarray | None = None
) -> list[dict[str, Any]]:
    """Notebook 04's rows of SUMMARY.md: the belt speed, the bundled placement's box and
    robot windows, the median durations over placements at ``speed`` (and the robot
    window's told the truth, :func:`oracle_windows`)."""
    at = rows[rows[:, 0] == speed]
    told = "box against robot window"
    if oracle_rows is not None:
        told += (
            "; improved told the commissioned cell; told the truth (oracle): "
            f"{float(np.nanmedian(oracle_rows[:, 6])):.4f}"
        )
    return [
        summary_row(
            "belt speed V",
            "input",
            "mm/s",
            paper.BELT_SPEED_MM_S,
            speed,
            None,
            "along +X of R; the paper's value, set in the twin",
        ),
        summary_row(
            "box window t1 / t2 (bundled placement, x in [-300, 300] mm)",
            "measured",
            "s",
            None,
            f"{plan.box.t1:.2f} / {plan.box.t2:.2f}",
            f"{plan.robot.t1:.2f} / {plan.robot.t2:.2f}",
            "improved = the robot's own window (reach, one branch, joint speeds)",
        ),
        summary_row(
            "median window duration over placements",
            "measured",
            "s",
            None,
            float(np.nanmedian(at[:, 3])),
            float(np.nanmedian(at[:, 6])),
            told,
        ),
    ]


@functools.cache
def _robot(name: str):
    from iiir.kinematics.robot import Robot

    return Robot(name)


def _window_task(part, cell, robot_name, settings, seed, speeds, working_range_x_mm):
    from iiir.inspect.plan import plan_inspection
    from iiir.inspect.timing import box_window, robot_window
    from iiir.twin.scanner import scan_part

    robot = _robot(robot_name)  # built once per worker process
    scan = scan_part(part, seed=seed)
    plan = plan_inspection(part, scan.points_in_scanner, cell, robot, settings)
    if plan.target is None:
        return []
    cam = plan.target.camera2robot()
    rows = []
    for v in speeds:
        box = box_window(cam[:3, 3], v, working_range_x_mm)
        rw = robot_window(robot, cam, v, horizon_s=min(120.0, 4000.0 / v), step_s=5.0 / v)
        rows.append([v, box.t1, box.t2, box.duration_s, rw.t1, rw.t2, rw.duration_s])
    return rows
