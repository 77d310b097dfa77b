"""The planning stage: scan -> registration -> target -> camera pose -> time windows -> poses.

:func:`plan_inspection` chains the stages of Section 3 for one scanned part:
the registration (Eq. 7), the normal near the carried target, the camera
position P'_c = P'_t + d n'_t (Eq. 8) in the robot frame through the
calibration, the paper's time window of Eqs. (9)-(11) for a box working
range, and beside it the window the robot itself allows (reachable, on one
branch, within joint speed limits) and whether the robot can get there in
time from its home pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import paper, scene
from .parts import Part
from .registration import Model, RegistrationResult, register
from .robot import Robot
from .scanner import ScannerModel, belt2scanner
from .targeting import Target, locate_target
from .timing import Window, approach_time, box_window, carried_poses, robot_window, window_times

#: The twin's nominal working range of the camera's X in R (mm), the paper's
#: [P_x,min, P_x,max] when none is given: the middle of the IRB 2400's reach
#: along the belt for the plate (notebook 06).
WORKING_RANGE_X_MM = (-300.0, 300.0)
#: Poses every dt (s) along the window.
PLAN_DT_S = 0.1


@dataclass(frozen=True)
class Plan:
    """Everything the robot needs to follow one part, and why it can or cannot."""

    status: str
    reason: str
    registration: RegistrationResult | None
    target: Target | None
    speed_mm_s: float
    direction: np.ndarray
    box: Window | None
    robot: Window | None
    times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    approach: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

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
        if self.box is not None:
            out["t1"] = self.box.t1 if self.box.ok else None
            out["t2"] = self.box.t2 if self.box.ok else None
            out["box_window"] = self.box.to_dict()
        out["poses"] = [
            {"t": float(t), "camera2robot": P.tolist()}
            for t, P in zip(self.times_s, self.poses, strict=True)
        ]
        if self.robot is not None:
            rw = self.robot.to_dict()
            rw.pop("q_t1", None)
            out["robot_window"] = rw
        out["approach"] = self.approach
        if self.registration is not None:
            reg = self.registration
            out["registration"] = {
                "status": reg.status,
                "reason": reg.reason,
                "model2scanner": reg.model2scanner,
                "fitness": reg.fitness,
                "inlier_rmse_mm": reg.inlier_rmse_mm,
            }
        return out


def _direction(direction) -> np.ndarray:
    d = np.asarray(direction, dtype=float).reshape(-1)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
        raise ValueError(f"the belt direction must be a non-zero 3-vector, got {direction}")
    return d / np.linalg.norm(d)


def plan_inspection(
    part: Part,
    scan_points: np.ndarray,
    scanner2robot: np.ndarray,
    robot: Robot | None = None,
    speed_mm_s: float = paper.BELT_SPEED_MM_S,
    direction=scene.BELT_DIRECTION,
    x_range_mm: tuple[float, float] = WORKING_RANGE_X_MM,
    dt_s: float = PLAN_DT_S,
    normal: str = "lsa",
    registration_method: str = "prior",
    scanner: ScannerModel | None = None,
    q_home: np.ndarray | None = None,
    model: Model | None = None,
    seed: int = 0,
) -> Plan:
    """Plan the inspection of one scanned part (Section 3).

    Parameters
    ----------
    part : the part (its mesh and target P_t, n_t, d)
    scan_points : the scan in S (mm)
    scanner2robot : the calibration (R_T_S), rigid or the paper's affine fit
    robot : the arm (default: the IRB 2400 with the default camera tool)
    speed_mm_s, direction : the belt's speed V and unit direction in R
    x_range_mm : the box working range of the camera's X in R (Eqs. 10-11)
    dt_s : the step between the planned poses
    normal : ``lsa`` (the paper), ``weighted`` (noise-weighted) or ``model``
    registration_method : see :func:`iiir.registration.register`
    scanner : the scanner (its noise and cameras; default the twin's)
    q_home : the robot's joints when the scan is taken (default: all zero)

    Returns a :class:`Plan` whose status is ``ok`` or says why not:
    ``registration_failed``, ``registration_ambiguous``, ``target_not_seen``,
    ``unreachable`` or ``too_late``.
    """
    if not (np.isfinite(speed_mm_s) and speed_mm_s > 0):
        raise ValueError(f"the belt speed must be positive, got {speed_mm_s}")
    d = _direction(direction)
    robot = robot or Robot()
    scanner = scanner or ScannerModel()
    model = model or Model.from_part(part)
    reg = register(
        model,
        scan_points,
        registration_method,
        seed=seed,
        belt2scanner=belt2scanner(scanner2robot),
        viewpoint=scanner.camera_centres(),
        noise_mm=scanner.depth_noise(scan_points),
    )
    base = {"speed_mm_s": float(speed_mm_s), "direction": d, "registration": reg}
    if reg.status != "ok":
        return Plan(
            f"registration_{reg.status}", reg.reason, target=None, box=None, robot=None, **base
        )
    noise = scanner.noise_at(np.array([np.median(scan_points[:, 2])]))[0]
    try:
        target = locate_target(
            part,
            reg.model2scanner,
            scan_points,
            scanner2robot,
            normal,
            noise_mm=noise,
            viewpoint=scanner.camera_centres().mean(axis=0),
        )
    except ValueError as exc:
        return Plan("target_not_seen", str(exc), target=None, box=None, robot=None, **base)
    cam0 = target.camera2robot(d)
    box = box_window(target.camera_in_robot, speed_mm_s, x_range_mm, d)
    times = window_times(box, dt_s) if np.isfinite(box.t2) else np.zeros(0)
    poses = carried_poses(cam0, times, speed_mm_s, d) if len(times) else np.zeros((0, 4, 4))
    rw = robot_window(robot, cam0, speed_mm_s, d)
    approach: dict[str, Any] = {}
    status, reason = "ok", ""
    if not rw.ok:
        status, reason = "unreachable", rw.reason
    else:
        home = np.zeros(robot.dof) if q_home is None else np.asarray(q_home, dtype=float)
        t_move = approach_time(robot, home, rw.detail["q_t1"])
        start = max(rw.t1, t_move)
        approach = {
            "seconds": t_move,
            "feasible": t_move <= rw.t1,
            "earliest_start_s": start,
            "model": "slowest joint at its speed limit (no acceleration): a lower bound",
        }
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
