"""The messages between a pick method and Kwon et al.'s cell: frozen data in, a command out.

A pick method gets the cell's description (:class:`PickCell`: what the cell was
set up with and its parts' datasheets), the teaching data it asked for
(:class:`Teaching`), then the frames one by one (:class:`TopFrame`), and answers
with one :class:`PickCommand`. It never holds the cell. Frames: R, the SCARA's
base frame (mm, z up).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

#: What a method may ask the cell to teach: the printed sheet of 16 circles with the robot's
#: readings over them, a gauge block under the side camera, the cup held at 12 positions
#: before the side camera.
TeachItem = Literal["sheet", "side_gauge", "side_teach"]


@dataclass(frozen=True)
class PickCell:
    """What the pick cell knows of itself, as it was set up."""

    robot: str  # the SCARA's name (its published kinematics and limits)
    frame_period_s: float
    image_size: tuple[int, int]
    home_mm: tuple[float, float, float]
    #: where the top camera's image u and v point in the robot's plane, as it was mounted
    top_axes: tuple[tuple[float, float], tuple[float, float]]
    #: the top and side cameras' nominal focal length and image centre (px)
    top_datasheet: tuple[float, float, float]
    side_datasheet: tuple[float, float, float]
    belt_z_mm: float  # the belt's surface height in R (taught with the cup)
    #: (16, 2) the printed circles' centres as designed (the sheet's own frame, mm), in the
    #: order the robot readings are taken: row by row from the first circle
    sheet_design_mm: np.ndarray
    side_gauge_height_mm: float = 30.0


@dataclass(frozen=True)
class Teaching:
    """The teaching data a method asked for (None where it did not)."""

    sheet_image: np.ndarray | None = None
    sheet_readings_mm: np.ndarray | None = None  # (16, 2) the robot's readings over the circles
    side_gauge_image: np.ndarray | None = None
    side_teach_px: np.ndarray | None = None  # (12, 2) the cup's tip in the side camera
    side_teach_mm: np.ndarray | None = None  # (12, 3) the robot's readings there


@dataclass(frozen=True)
class TopFrame:
    """One frame as the PC receives it: both cameras' images, the PC's receipt time and the
    camera's own exposure stamp (s)."""

    top: np.ndarray
    side: np.ndarray
    received_at: float
    exposed_at: float


@dataclass(frozen=True)
class PickCommand:
    """Pick at ``target`` (mm in R) at this speed setting; sent at ``sent_at``, the move to
    start no earlier than ``start_at`` (None: as soon as it arrives)."""

    target: np.ndarray
    speed_percent: int
    sent_at: float
    start_at: float | None = None
