"""TODO."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from iiir.frames import check_transform
from iiir.inspect.cell import Cell
from iiir.inspect.targeting import Target, locate_target
from iiir.inspect.timing import (
    Window,
    approach_time,
    box_window,
    carried_poses,
    robot_window,
    unit_direction,
    window_times,
)
from iiir.kinematics.robot import Robot
from iiir.parts.library import Part
from iiir.registration import Model, RegistrationResult, register

#: Poses every dt (s) along the window.
PLAN_DT_S = 0.1


Normal = Literal["lsa", "weighted", "model"]
NORMALS: tuple[str, ...] = get_args(Normal)


@dataclass(frozen=True)
class PlanSettings:
    """The choices of a plan; the cell description says everything else.

    ``speed_mm_s`` and ``direction`` replace the cell's belt motion when given
    (a cell without a belt needs them); ``x_range_mm`` is the paper's box
    working range of the camera's X (Eqs. (10)-(11)), the cell's when None, and
    without either only the robot's own window is computed.
    """

    normal: Normal = "lsa"
    registration_method: str | None = None  # default: prior with a belt, else general
    x_range_mm: tuple[float, float] | None = None
    dt_s: float = PLAN_DT_S
    seed: int = 0
    q_home: np.ndarray | None = None  # the robot's joints when the scan is taken (zeros)
    speed_mm_s: float | None = None
    direction: np.ndarray | None = None


@dataclass(frozen=True)
class Approach:
    """Whether the robot gets from its home pose to the window's first pose in time."""

    seconds: float  # the move from home to the joints at t1
    feasible: bool  # it arrives by t1
    earliest_start_s: float  # max(t1, seconds)
    model: str = "slowest joint at its speed limit (no acceleration): a lower bound"


PlanStatus = Literal[
    "ok",
    "registration_failed",
    "registration_ambiguous",
    "target_not_seen",
    "unreachable",
    "too_late",
    "no_window",
]


@dataclass(frozen=True)
class Plan:
    """Everything the robot needs to follow one part, and why it can or cannot."""

    status: PlanStatus
    reason: str
    registration: RegistrationResult | None
    target: Target | None
    speed_mm_s: float
    direction: np.ndarray
    box: Window | None
    robot: Window | None
    times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    approach: Approach | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def window(self) -> Window | None:
        """The window the plan follows: the box window where given, else the robot's."""
        return self.box if self.box is not None else self.robot

    def to_dict(self) -> dict[str, Any]:
        """The JSON form written by ``iiir plan``."""
        out: dict[str, Any] = {
            "status": self.status,
            "reason": self.reason,
            "speed_mm_s": self.speed_mm_s,
            "direction": self.direction,
        }
        if self.target is not None:
            out.update(
                {
                    "target_in_robot": self.target.target_in_robot,
                    "normal_in_robot": self.target.normal_in_robot,
                    "camera_in_robot": self.target.camera_in_robot,
                    "camera2robot_t0": self.target.camera2robot(self.direction),
                    "standoff_mm": self.target.standoff_mm,
                    "normal": {
                        "method": self.target.normal_source,
                        "points": None if self.target.fit is None else self.target.fit.n_points,
                        "plane_rms_mm": None if self.target.fit is None else self.target.fit.rms_mm,
                        "angle_to_model_normal_deg": self.target.normal_disagreement_deg,
                    },
                }
            )
        w = self.window
        if w is not None:
            out["t1"] = w.t1 if w.ok else None
            out["t2"] = w.t2 if w.ok else None
            out["window"] = "box" if self.box is not None else "robot"
        if self.box is not None:
            out["box_window"] = self.box.to_dict()
        out["poses"] = [
            {"t": float(t), "camera2robot": P.tolist()}
            for t, P in zip(self.times_s, self.poses, strict=True)
        ]
        if self.robot is not None:
            out["robot_window"] = self.robot.to_dict()
        out["approach"] = asdict(self.approach) if self.approach is not None else {}
        if self.registration is not None:
            reg = self.registration
            out["registration"] = {
                "status": reg.status,
                "reason": reg.reason,
                "method": reg.method,
                "model2scanner": reg.model2scanner,
                "fitness": reg.fitness,
                "inlier_rmse_mm": reg.inlier_rmse_mm,
                "symmetries": reg.symmetries,
                "warnings": reg.warnings,
            }
        return out


def plan_inspection(
    part: Part,
    scan_points: np.ndarray,
    cell: Cell,
    robot: Robot | None = None,
    settings: PlanSettings | None = None,
    model: Model | None = None,
    model2scanner: np.ndarray | None = None,
) -> Plan:
    """Plan the inspection of one scanned part (Section 3).

    Parameters
    ----------
    part : the part (its mesh and target P_t, n_t, d)
    scan_points : the scan in S (mm)
    cell : what the cell knows: scanner2robot (the calibration, rigid or the paper's affine
        fit), the belt (its plane for the registration's belt prior, its speed V and
        direction), the scanner's noise and cameras, the robot's name
    robot : the arm (default: the cell's robot, with the default camera tool)
    settings : the normal, the registration method, the box range, the pose step
    model2scanner : a known pose of the part in S instead of registering the scan (a study
        that isolates the later stages gives the truth here; the plan's registration is None)

    Returns a :class:`Plan` whose status is ``ok`` or says why not:
    ``registration_failed``, ``registration_ambiguous``, ``target_not_seen``,
    ``unreachable`` or ``too_late``.
    """
    settings = settings or PlanSettings()
    if settings.normal not in NORMALS:
        raise ValueError(f"normal must be one of {', '.join(NORMALS)}, got {settings.normal!r}")
    if not isinstance(cell, Cell):
        raise ValueError("plan_inspection needs a iiir.inspect.cell.Cell (the cell description)")
    speed = (
        settings.speed_mm_s
        if settings.speed_mm_s is not None
        else (cell.belt.speed_mm_s if cell.belt is not None else None)
    )
    direction = (
        settings.direction
        if settings.direction is not None
        else (cell.belt.direction_in_robot if cell.belt is not None else None)
    )
    if speed is None or direction is None:
        raise ValueError("the cell has no belt: give the belt's speed and direction")
    if not (np.isfinite(speed) and speed > 0):
        raise ValueError(f"the belt speed must be positive, got {speed}")
    d = unit_direction(direction)
    if robot is None:
        if cell.robot is None:
            raise ValueError("no robot: the cell names none and none was given")
        robot = Robot(cell.robot)
    base = {"speed_mm_s": float(speed), "direction": d, "registration": None}
    views = cell.viewpoints_in_scanner
    noise = None
    if cell.noise_mm is not None:
        noise = np.broadcast_to(np.asarray(cell.noise_mm, float), (3,)).copy()
    if model2scanner is None:
        reg = register(
            model or Model.from_part(part),
            scan_points,
            settings.registration_method,
            seed=settings.seed,
            **cell.registration_inputs(),
        )
        base["registration"] = reg
        if reg.status != "ok":
            return Plan(
                f"registration_{reg.status}", reg.reason, target=None, box=None, robot=None, **base
            )
        pose = reg.model2scanner
        views = reg.viewpoint.get("points") if reg.viewpoint else views
        if noise is None and settings.normal == "weighted":
            noise = np.full(3, reg.noise_mm)  # the registration's own estimate from the scan
    else:
        pose = check_transform(model2scanner, "model2scanner", rigid=True)
    viewpoint = None if views is None else np.asarray(views, float).reshape(-1, 3).mean(axis=0)
    try:
        target = locate_target(
            part,
            pose,
            scan_points,
            cell.scanner2robot,
            settings.normal,
            noise_mm=noise,
            viewpoint=viewpoint,
        )
    except ValueError as exc:
        return Plan("target_not_seen", str(exc), target=None, box=None, robot=None, **base)
    cam0 = target.camera2robot(d)
    x_range = settings.x_range_mm if settings.x_range_mm is not None else cell.working_range_x_mm
    box = box_window(target.camera_in_robot, speed, x_range, d) if x_range is not None else None
    rw = robot_window(robot, cam0, speed, d)
    window = box if box is not None else rw
    times = window_times(window, settings.dt_s) if np.isfinite(window.t2) else np.zeros(0)
    poses = carried_poses(cam0, times, speed, d) if len(times) else np.zeros((0, 4, 4))
    approach = None
    status, reason = "ok", ""
    if box is not None and not box.ok:
        # a plan with no window is not an inspection: no pose to follow
        status, reason = "no_window", f"no time window in the working range: {box.reason}"
    elif not rw.ok:
        status, reason = "unreachable", rw.reason
    else:
        home = (
            np.zeros(robot.dof) if settings.q_home is None else np.asarray(settings.q_home, float)
        )
        t_move = approach_time(robot, home, rw.detail.q_t1)
        start = max(rw.t1, t_move)
        approach = Approach(t_move, t_move <= rw.t1, start)
        if start >= rw.t2:
            status, reason = (
                "too_late",
                "the robot cannot reach the part before it leaves its reach",
            )
    return Plan(
        status,
        reason,
        target=target,
        box=box,
        robot=rw,
        times_s=times,
        poses=poses,
        approach=approach,
        **base,
    )
