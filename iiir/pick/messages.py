"""The messages between a pick method and Kwon et al.'s cell: frozen data in, a command out.

A pick method gets the cell's description (:class:`PickCell`: what the cell was
set up with and its parts' datasheets), the teaching data it asked for
(:class:`Teaching`), then the frames one by one (:class:`TopFrame`), and answers
with one :class:`PickCommand`. It never holds the cell. Frames: R, the SCARA's
base frame (mm, z up).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from iiir.io import FileModel, Positive, Vec3, read_json, validated, write_json
from iiir.provenance import Provenance

#: What a method may ask the cell to teach: the printed sheet of 16 circles with the robot's
#: readings over them, a gauge block under the side camera, the cup held at 12 positions
#: before the side camera.
TeachItem = Literal["sheet", "side_gauge", "side_teach"]


@dataclass(frozen=True)
class PickCell:
    """What the pick cell knows of itself: as it was set up (the datasheets' values, the
    layout) and, once commissioned (:mod:`iiir.pick.commission`), as it was measured, each
    measured value with its provenance."""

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
    #: the arm's measured joint speed and acceleration limits over its catalogue's (per joint)
    speed_factors: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    acceleration_factors: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    #: the top camera's clock against the PC's: exposure stamps less this are PC times (s)
    camera_clock_offset_s: float = 0.0
    belt_speed_mm_s: float | None = None  # from the belt's encoder, when commissioned
    provenance: dict[str, Provenance] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "provenance"}
        out["sheet_design_mm"] = np.asarray(self.sheet_design_mm).tolist()
        out["provenance"] = {k: v.to_dict() for k, v in self.provenance.items()}
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any], what: str = "pick cell") -> PickCell:
        f = validated(PickCellFile, d, what)
        kw = f.model_dump()
        kw["sheet_design_mm"] = np.asarray(kw["sheet_design_mm"], float)
        kw["provenance"] = {k: Provenance.from_dict(v) for k, v in kw["provenance"].items()}
        for k in ("image_size", "home_mm", "top_datasheet", "side_datasheet"):
            kw[k] = tuple(kw[k])
        kw["top_axes"] = tuple(tuple(a) for a in kw["top_axes"])
        kw["speed_factors"] = tuple(kw["speed_factors"])
        kw["acceleration_factors"] = tuple(kw["acceleration_factors"])
        return cls(**kw)

    def save(self, path) -> Path:
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path) -> PickCell:
        p = Path(path)
        return cls.from_dict(read_json(p, "pick cell file"), f"pick cell file {p}")


class PickCellFile(FileModel):
    """A pick cell description as written (:meth:`PickCell.to_dict`)."""

    robot: str
    frame_period_s: Positive
    image_size: tuple[int, int]
    home_mm: Vec3
    top_axes: tuple[tuple[float, float], tuple[float, float]]
    top_datasheet: Vec3
    side_datasheet: Vec3
    belt_z_mm: float = Field(allow_inf_nan=False)
    sheet_design_mm: list[tuple[float, float]] = Field(min_length=4)
    side_gauge_height_mm: Positive = 30.0
    speed_factors: tuple[Positive, Positive, Positive, Positive] = (1.0, 1.0, 1.0, 1.0)
    acceleration_factors: tuple[Positive, Positive, Positive, Positive] = (1.0, 1.0, 1.0, 1.0)
    camera_clock_offset_s: float = Field(default=0.0, allow_inf_nan=False)
    belt_speed_mm_s: Positive | None = None
    provenance: dict[str, dict[str, Any]] = {}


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
