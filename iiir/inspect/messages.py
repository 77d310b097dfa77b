"""The messages between an inspection method and a cell: frozen data in, commands out.

A method (the paper's or the improved one, :class:`iiir.inspect.run.Inspector`)
receives a :class:`Knowledge`, plain data that a real cell has, and then one
:class:`Tick` per control period; it answers with commands (:class:`Start`,
:class:`JointCommand`, :class:`SetRoi`). What it knows:

- the scan's measured points and the part's CAD model with its target and mark;
- the calibration experiment's measured pairs (each method fits its own
  calibration) and the cell description (belt, scanner, robot);
- the camera's *calibrated* intrinsics and its frame rate;
- at every tick: the images with their timestamps and the encoders' joint readings.

Never the twin's error model, a true pose or the true intrinsics. A cell (a
real one, or the twin's) is driven through :class:`CellLink`; the method never
holds the link.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from iiir.inspect.cell import Cell, Intrinsics
from iiir.parts.library import Part


@dataclass(frozen=True)
class Frame:
    """One camera image: the middle of its exposure (s) and its pixels (a region of interest
    starting at ``origin_px`` = (column, row) of the full image)."""

    t: float
    image: np.ndarray
    origin_px: tuple[int, int] = (0, 0)
    inspection: bool = False  # one of the images the inspection analyses (every 0.5 s)


@dataclass(frozen=True)
class Tick:
    """What the cell reports at one control tick: the time, the encoders' joint readings (rad)
    at that time, and the frames that became available since the last tick."""

    index: int
    t: float
    joints: np.ndarray
    frames: list[Frame] = field(default_factory=list)


@dataclass(frozen=True)
class Start:
    """Command: follow these joints on the controller's grid of times; take the inspection
    images at ``inspection_times_s``."""

    times_s: np.ndarray
    joints: np.ndarray
    inspection_times_s: np.ndarray


@dataclass(frozen=True)
class JointCommand:
    """Command: replace the commanded joints from tick ``index`` on."""

    index: int
    joints: np.ndarray


@dataclass(frozen=True)
class SetRoi:
    """Command: the camera's region of interest for the feedback frames (px)."""

    origin_px: tuple[int, int]
    size_px: tuple[int, int]


Command = Start | JointCommand | SetRoi


class CellLink(Protocol):
    """The live interface to a cell: commands go in, readings and images come out.

    The controller runs at ``rate_hz``; ``start`` hands it the commanded
    joints on its grid of times, ``command`` replaces the commands from a tick
    on (a correction only reaches ticks not yet executed), and ``advance``
    runs one tick and reports it. ``set_roi`` asks the camera for a region of
    interest (feedback frames only; inspection images are whole).
    """

    rate_hz: float

    def start(
        self, times_s: np.ndarray, joints: np.ndarray, inspection_times_s: np.ndarray
    ) -> None: ...

    def command(self, index: int, joints: np.ndarray) -> None: ...

    def set_roi(self, origin_px: tuple[int, int], size_px: tuple[int, int]) -> None: ...

    def advance(self) -> Tick | None: ...


def send(link: CellLink, command: Command) -> None:
    """Hand one command to a cell's link."""
    if isinstance(command, Start):
        link.start(command.times_s, command.joints, command.inspection_times_s)
    elif isinstance(command, JointCommand):
        link.command(command.index, command.joints)
    elif isinstance(command, SetRoi):
        link.set_roi(command.origin_px, command.size_px)
    else:
        raise ValueError(f"not a cell command: {command!r}")


@dataclass(frozen=True)
class Knowledge:
    """What a real cell knows when it inspects one part (see the module docstring)."""

    part: Part
    scan_points: np.ndarray  # the scan, in the scanner frame (mm)
    calibration_pairs: tuple[np.ndarray, np.ndarray]  # (p_in_robot, q_in_scanner), measured
    cell: Cell  # belt, scanner, robot; its scanner2robot is the cell's standing calibration
    intrinsics: Intrinsics | None  # calibrated; None where the cell knows none
    rate_hz: float  # the camera's frame rate and the controller's
    image_interval_s: float  # how often an inspection image is taken
    seed: int = 0  # the method's own random choices (registration)
    #: what-if inputs of the error budget only (a perfect calibration, ``scanner2robot``, or
    #: registration, ``model2scanner``): empty in every real inspection
    oracle: dict = field(default_factory=dict)
