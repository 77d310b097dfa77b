"""Commissioning Kwon et al.'s pick cell: the values the pipelines use, measured.

- **The arm's move times**: timed moves at the pick's speed setting (the controller's
  start and motion-done signals); the arm joints' speed and acceleration factors against
  the catalogue fitted to the durations by least squares.
- **The belt's height**: the cup's tip touched down on the belt at several places (the
  robot's z reading at contact).
- **The top camera's clock**: a strobe the PC fires at known PC times, seen in frames the
  camera stamps; the stamps' mean offset from the strobes.
- **The belt's speed**: its encoder's counts over a timed interval.

Each value goes into the :class:`~iiir.pick.messages.PickCell` with its provenance.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache

import numpy as np
from scipy.optimize import least_squares

from iiir.kinematics.scara import Scara
from iiir.pick.messages import PickCell
from iiir.provenance import Provenance


@dataclass(frozen=True)
class TimedMove:
    """One commanded move and the controller's times of its start and of its motion-done."""

    q0: np.ndarray
    q1: np.ndarray
    speed_percent: int
    started_s: float
    done_s: float


@dataclass(frozen=True)
class PickCommissioningData:
    """What the pick cell's commissioning measured."""

    moves: tuple[TimedMove, ...]
    belt_touches_z_mm: np.ndarray  # the robot's z reading at each touch of the belt
    strobe_pc_s: np.ndarray  # the PC's times of the strobes
    strobe_stamps_s: np.ndarray  # the camera's stamps of the frames that saw them
    encoder_counts: int  # the belt encoder's counts over the interval
    encoder_interval_s: float
    encoder_mm_per_count: float  # the encoder's datasheet (its roller's circumference)


@cache
def _catalogue(name: str) -> Scara:
    return Scara(name)


def fit_move_factors(moves: tuple[TimedMove, ...], robot: str):
    """Each joint's speed and acceleration factor against the catalogue, from the moves'
    durations (moves of one joint at a time, short ones limited by the acceleration, long
    ones by the speed); (speed factors, acceleration factors, provenance)."""
    if len(moves) < 8:
        raise ValueError(f"{len(moves)} timed moves; the move model needs at least 8")
    base = _catalogue(robot)
    durations = np.array([m.done_s - m.started_s for m in moves])

    def res(x):
        arm = base.scaled(x[:4], x[4:])
        model = [arm.move(m.q0, m.q1, m.speed_percent).duration for m in moves]
        return np.asarray(model) - durations

    fit = least_squares(res, np.ones(8), bounds=(0.5, 1.5), x_scale=0.05, diff_step=1e-4)
    dof = max(len(moves) - 8, 1)
    s2 = float(np.sum(fit.fun**2) / dof)
    try:
        std = np.sqrt(np.diag(s2 * np.linalg.inv(fit.jac.T @ fit.jac)))
    except np.linalg.LinAlgError:
        raise ValueError("the timed moves do not pin every joint's limits down") from None
    rms_ms = 1000 * float(np.sqrt(np.mean(fit.fun**2)))
    prov = Provenance(
        "measured",
        f"{len(moves)} timed moves at the pick's speed setting; least squares on their "
        f"durations (RMS {rms_ms:.2f} ms); std: speed per joint, then acceleration",
        len(moves),
        [float(v) for v in std],
    )
    return tuple(float(v) for v in fit.x[:4]), tuple(float(v) for v in fit.x[4:]), prov


def belt_height(touches_z_mm) -> tuple[float, Provenance]:
    z = np.asarray(touches_z_mm, float)
    if len(z) < 2:
        raise ValueError("the belt's height needs at least 2 touches")
    return float(z.mean()), Provenance(
        "measured",
        "the cup's tip touched down on the belt; the robot's z at contact",
        len(z),
        float(z.std(ddof=1) / np.sqrt(len(z))),
    )


def clock_offset(pc_s, stamps_s) -> tuple[float, Provenance]:
    d = np.asarray(stamps_s, float) - np.asarray(pc_s, float)
    if len(d) < 3:
        raise ValueError("the camera's clock needs at least 3 strobes seen")
    return float(np.median(d)), Provenance(
        "measured",
        "a strobe fired at known PC times, seen in the top camera's stamped frames",
        len(d),
        float(1.2533 * d.std(ddof=1) / np.sqrt(len(d))),
    )


def commission_pick(data: PickCommissioningData, setup: PickCell) -> PickCell:
    """The pick cell as measured (from its setup description: the layout, the datasheets)."""
    sf, af, prov_move = fit_move_factors(data.moves, setup.robot)
    z, prov_z = belt_height(data.belt_touches_z_mm)
    off, prov_clock = clock_offset(data.strobe_pc_s, data.strobe_stamps_s)
    speed = data.encoder_counts * data.encoder_mm_per_count / data.encoder_interval_s
    prov = {
        "speed_factors": prov_move,
        "acceleration_factors": prov_move,
        "belt_z_mm": prov_z,
        "camera_clock_offset_s": prov_clock,
        "belt_speed_mm_s": Provenance(
            "measured",
            f"the belt encoder's counts over {data.encoder_interval_s:g} s; std: one count",
            data.encoder_counts,
            float(data.encoder_mm_per_count / data.encoder_interval_s),
        ),
        "robot": Provenance("input", "the installed arm"),
        "top_datasheet": Provenance("input", "the top camera's lens and sensor datasheet"),
        "side_datasheet": Provenance("input", "the side camera's lens and sensor datasheet"),
    }
    return replace(
        setup,
        speed_factors=sf,
        acceleration_factors=af,
        belt_z_mm=z,
        camera_clock_offset_s=off,
        belt_speed_mm_s=float(speed),
        provenance=prov,
    )
