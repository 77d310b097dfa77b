"""The planning stage: scan -> registration -> target -> camera pose -> time windows -> poses.

:func:`plan_inspection` chains the stages of Section 3 for one scanned part:
the registration (Eq. (7)), the normal near the carried target, the camera
position P'_c = P'_t + d n'_t (Eq. (8)) in the robot frame through the
calibration, the paper's time window of Eqs. (9)-(11) for a box working
range, and beside it the window the robot itself allows (reachable, on one
branch, within joint speed limits) and whether the robot can get there in
time from its home pose.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from tqdm import tqdm

from iiir import paper
from iiir.cell import Cell
from iiir.frames import check_transform
from iiir.inspection import MarkMeter, table2
from iiir.io import atomic_path, read_json, write_json, write_numeric_csv
from iiir.knowledge import CellLink, Knowledge
from iiir.parts import Part
from iiir.registration import Model, RegistrationResult, register
from iiir.robot import Robot
from iiir.servo import IDENTIFICATION_S, LoopDelay, VisualServo
from iiir.targeting import Target, locate_target
from iiir.timing import (
    Window,
    approach_time,
    box_window,
    carried_poses,
    robot_window,
    unit_direction,
    window_times,
)

#: Poses every dt (s) along the window.
PLAN_DT_S = 0.1
NORMALS = ("lsa", "weighted", "model")


@dataclass(frozen=True)
class PlanSettings:
    """The choices of a plan; the cell description says everything else.

    ``speed_mm_s`` and ``direction`` replace the cell's belt motion when given
    (a cell without a belt needs them); ``x_range_mm`` is the paper's box
    working range of the camera's X (Eqs. (10)-(11)), the cell's when None, and
    without either only the robot's own window is computed.
    """

    normal: str = "lsa"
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
        raise ValueError("plan_inspection needs a iiir.cell.Cell (the cell description)")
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
    if not rw.ok:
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


# --------------------------------------------------------------------------- the inspection


#: The time before the first inspection image in which the improved method identifies its
#: loop and closes it (both methods take their images at the same times).
LEAD_S = IDENTIFICATION_S + 0.2


@dataclass(frozen=True)
class MethodChoice:
    """Which method each stage uses: the paper's or the improved one."""

    calibration: str  # "lsa" | "weighted"
    normal: str  # "lsa" | "model"
    measurement: str  # "paper" | "improved"
    feedback: bool  # hold the mark still with the 60 Hz visual servo

    @classmethod
    def of(cls, method: str) -> MethodChoice:
        if method == "paper":
            return cls("lsa", "lsa", "paper", False)
        if method == "improved":
            return cls("weighted", "model", "improved", True)
        raise ValueError(f"method must be 'paper' or 'improved', got {method!r}")


#: An inspection's status: ``ok``, or the plan's reason why none was possible.
InspectionStatus = PlanStatus


@dataclass(frozen=True)
class InspectionRun:
    """One inline inspection: its status, the images, per-image results, Table 2."""

    method: str
    status: InspectionStatus  # "ok", or why no inspection was possible (the plan's status)
    reason: str
    times_s: np.ndarray
    images: list
    centers_px: np.ndarray
    centers_mm: np.ndarray
    areas_mm2: np.ndarray
    summary: dict[str, Any]
    plan: Plan | None
    delay: LoopDelay | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def save(self, folder) -> dict[str, str]:
        """Write the images (PNG), ``images.csv`` (one row per image) and ``summary.json``."""
        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        for k, img in enumerate(self.images):
            with atomic_path(out / f"image_{k:03d}.png") as tmp:
                if not cv2.imwrite(str(tmp), img):
                    raise OSError(f"could not write {out / f'image_{k:03d}.png'}")
        move = np.r_[np.nan, np.linalg.norm(np.diff(self.centers_mm, axis=0), axis=1)]
        speed = move / np.r_[np.nan, np.diff(self.times_s)]
        data = np.column_stack(
            [
                np.arange(len(self.times_s)),
                self.times_s,
                self.centers_px.reshape(-1, 2),
                self.areas_mm2,
                self.areas_mm2 - paper.MARK_AREA_MM2,
                move,
                speed,
            ]
        )
        write_numeric_csv(out / "images.csv", list(IMAGES_CSV_HEADER), data.reshape(-1, 8))
        write_json(out / "summary.json", self.summary)
        return {
            "images": str(out),
            "csv": str(out / "images.csv"),
            "summary": str(out / "summary.json"),
        }

    @classmethod
    def load(cls, folder) -> InspectionRun:
        """Read what :meth:`save` wrote (the plan is not saved: None). ValueError when the
        folder is not an inspection run."""
        folder = Path(folder)
        summary = read_json(folder / "summary.json")
        if not isinstance(summary, dict) or "status" not in summary or "method" not in summary:
            raise ValueError(f"{folder}: summary.json is not an inspection run's")
        data = np.zeros((0, len(IMAGES_CSV_HEADER)))
        if (folder / "images.csv").is_file():
            data = np.loadtxt(folder / "images.csv", delimiter=",", skiprows=1, ndmin=2)
            data = data.reshape(-1, len(IMAGES_CSV_HEADER))
        images = []
        for k in range(len(data)):
            img = cv2.imread(str(folder / f"image_{k:03d}.png"), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise ValueError(f"{folder}: image_{k:03d}.png is missing or unreadable")
            images.append(img)
        centres = data[:, 2:4]
        d = summary.get("loop_delay_identified_s")
        delay = LoopDelay.from_dict(d) if d is not None else None
        return cls(
            method=summary["method"],
            status=summary["status"],
            reason=summary.get("reason", ""),
            times_s=data[:, 1],
            images=images,
            centers_px=centres,
            centers_mm=centres * summary.get("scale_mm_per_px", float("nan")),
            areas_mm2=data[:, 4],
            summary=summary,
            plan=None,
            delay=delay,
        )


#: The columns of ``images.csv``.
IMAGES_CSV_HEADER = (
    "image",
    "t_s",
    "center_u_px",
    "center_v_px",
    "area_mm2",
    "area_error_mm2",
    "movement_mm",
    "speed_mm_s",
)


def _no_inspection(method, plan, status, reason, extra) -> InspectionRun:
    empty = np.zeros(0)
    summary = {"status": status, "reason": reason, "method": method, **extra}
    return InspectionRun(
        method=method,
        status=status,
        reason=reason,
        times_s=empty,
        images=[],
        centers_px=np.zeros((0, 2)),
        centers_mm=np.zeros((0, 2)),
        areas_mm2=empty,
        summary=summary,
        plan=plan,
    )


@dataclass(frozen=True)
class Schedule:
    """When the inspection happens: the images' times and the 60 Hz control grid."""

    first_s: float  # the first inspection image
    image_times_s: np.ndarray
    control_times_s: np.ndarray  # every 1 / rate from the lead before the first image


def schedule(plan: Plan, knowledge: Knowledge, max_images: int | None) -> Schedule | None:
    """The times of a plan's inspection: the paper's box window within the robot's (else the
    robot's), from the approach's earliest start; an image every ``image_interval_s`` from
    ``LEAD_S`` + 0.3 s in; None when the window is too short for two images."""
    t1, t2 = plan.robot.t1, plan.robot.t2
    if plan.box is not None and plan.box.ok and max(plan.box.t1, t1) < min(plan.box.t2, t2):
        t1, t2 = max(plan.box.t1, t1), min(plan.box.t2, t2)
    if plan.approach is not None:
        t1 = max(t1, plan.approach.earliest_start_s)
    first = t1 + LEAD_S + 0.3  # the control grid starts 0.3 s before the lead, at t1
    interval = knowledge.image_interval_s
    if first + interval > t2:
        return None
    times = first + interval * np.arange(int((t2 - first) / interval) + 1)
    if max_images:
        times = times[:max_images]
    dt = 1.0 / knowledge.rate_hz
    k_first = int(np.ceil((LEAD_S + 0.3) / dt))
    t_ctrl = first + dt * (np.arange(k_first + int(round((times[-1] - first) / dt)) + 7) - k_first)
    return Schedule(first, times, t_ctrl)


def _servo(robot, plan, knowledge, sched: Schedule, joints, cam0) -> VisualServo:
    """The improved method's 60 Hz visual servo on the planned joints (:mod:`iiir.servo`)."""
    t_ctrl = sched.control_times_s
    return VisualServo(
        times=t_ctrl,
        q_plan=joints,
        jacobian_inv=np.linalg.inv(robot.jacobian(joints, "camera")),
        camera_axes=cam0[:3, :3],
        intrinsics=knowledge.intrinsics,
        standoff_mm=plan.target.standoff_mm,
        excite_from=int(np.argmin(np.abs(t_ctrl - (sched.first_s - LEAD_S)))),
        belt_direction=plan.direction,
    )


def _follow(link: CellLink, servo: VisualServo | None, meter: MarkMeter, bar) -> dict:
    """Tick the cell until it stops: inspection frames are measured, feedback frames go to
    the servo, whose corrections are commanded. Returns the images and their results."""
    out: dict[str, list] = {"t": [], "images": [], "centres": [], "areas": []}
    while (tick := link.advance()) is not None:
        if bar is not None:
            bar.update()
        for frame in tick.frames:
            if frame.inspection:
                centre, area = meter(frame.image)
                out["t"].append(frame.t)
                out["images"].append(frame.image)
                out["centres"].append(centre)
                out["areas"].append(area)
            elif servo is not None:
                start = servo.on_frame(frame, tick.index)
                if start is not None:
                    link.command(start, servo.joints(start))
    return out


def _finished(method, extra, plan, seen: dict, meter: MarkMeter, delay) -> InspectionRun:
    """The run from what :func:`_follow` saw: Table 2's statistics, the run's facts and the
    identified loop in the summary."""
    stamps = np.asarray(seen["t"], dtype=float)
    centres = np.asarray(seen["centres"], dtype=float).reshape(-1, 2)
    areas = np.asarray(seen["areas"], dtype=float)
    summary = table2(stamps, centres * meter.scale, areas)
    summary.update(
        {
            "status": "ok",
            "method": method,
            **extra,
            "t1_s": float(stamps[0]),
            "t2_s": float(stamps[-1]),
            "scale_mm_per_px": meter.scale,
        }
    )
    if delay is not None:
        summary["loop_delay_identified_s"] = delay.to_dict()
    return InspectionRun(
        method=method,
        status="ok",
        reason="",
        times_s=stamps,
        images=seen["images"],
        centers_px=centres,
        centers_mm=centres * meter.scale,
        areas_mm2=areas,
        summary=summary,
        plan=plan,
        delay=delay,
    )


def _calibrated_cell(knowledge: Knowledge, calibration: str) -> Cell:
    """The cell with scanner2robot fitted by the method's calibration to the measured pairs
    (or the oracle's, in a study that isolates later stages)."""
    from iiir.calibration import calibrate

    s2r = knowledge.oracle.get("scanner2robot")
    if s2r is None:
        p, q = knowledge.calibration_pairs
        s2r = calibrate(p, q, calibration, n_boot=0, folds=0).scanner2robot
    return replace(knowledge.cell, scanner2robot=s2r)


def inspect_part(
    knowledge: Knowledge,
    link: CellLink,
    method: str = "paper",
    max_images: int | None = None,
    progress: bool = False,
) -> InspectionRun:
    """One inline inspection by a method that knows only what a real cell knows (Section 4).

    The method fits its calibration to the measured pairs (the paper's LSA or
    the noise-weighted fit), plans from the scan (registration, normal, camera
    pose, windows), solves the following trajectory's IK, and hands it to the
    cell through ``link``; an image every 0.5 s is measured (the paper's
    threshold count at its fixed scale, or the improved sub-pixel analysis);
    the improved method identifies its loop and runs the 60 Hz visual servo of
    :mod:`iiir.servo` on the feedback frames. Returns the run; its status is
    ``ok`` or the plan's reason why no inspection was possible.
    """
    choice = MethodChoice.of(method)
    part = knowledge.part
    if knowledge.cell.robot is None:  # no default arm: the twin's is not the user's
        raise ValueError("no robot: the cell description names none")
    robot = Robot(knowledge.cell.robot)
    extra = {"seed": knowledge.seed, "part": part.name}
    cell = _calibrated_cell(knowledge, choice.calibration)
    known_pose = knowledge.oracle.get("model2scanner")  # a study that isolates later stages
    normal = "model" if known_pose is not None else choice.normal
    settings = PlanSettings(normal=normal, seed=knowledge.seed, x_range_mm=cell.working_range_x_mm)
    plan = plan_inspection(part, knowledge.scan_points, cell, robot, settings, None, known_pose)
    if not plan.ok:
        return _no_inspection(method, plan, plan.status, plan.reason, extra)
    sched = schedule(plan, knowledge, max_images)
    if sched is None:
        return _no_inspection(method, plan, "too_late", "the window is too short to inspect", extra)
    cam0 = plan.target.camera2robot(plan.direction)
    path = carried_poses(cam0, sched.control_times_s, plan.speed_mm_s, plan.direction)
    ik = robot.ik_trajectory(path, "camera")
    if not np.all(ik.success):
        return _no_inspection(method, plan, "unreachable", "IK fails along the window", extra)
    link.start(sched.control_times_s, ik.joints, sched.image_times_s)
    servo = None
    if choice.feedback:
        servo = _servo(robot, plan, knowledge, sched, ik.joints, cam0)
        link.command(0, servo.joints(0))
        link.set_roi(*servo.roi())
    meter = MarkMeter.of(choice.measurement, knowledge.intrinsics, plan.target.standoff_mm, part)
    bar = tqdm(
        total=len(sched.control_times_s),
        desc=f"inspect ({method})",
        unit="tick",
        disable=not progress,
    )
    with bar:
        seen = _follow(link, servo, meter, bar)
    return _finished(method, extra, plan, seen, meter, servo.delay if servo else None)


def run_inspection(
    part: Part,
    seed: int = 0,
    method: str = "paper",
    errors=None,
    lighting=None,
    robot: Robot | None = None,
    camera=None,
    max_images: int | None = None,
    progress: bool = False,
    cell: Cell | None = None,
) -> InspectionRun:
    """One complete simulated inline inspection (Sections 2-4): the twin and a method.

    The twin (:class:`iiir.execution.InspectionTwin`) scans the part on its
    belt, runs the calibration experiment and lends a cell link; the method
    (:func:`inspect_part`) sees only its :class:`iiir.knowledge.Knowledge`.
    The same seed gives the same scan, calibration data, belt and noise for
    both methods, so they compare on the same run. The summary's ``twin``
    part (the error sources, the true loop delay) is the twin's, for the
    record; no method read it.
    """
    from iiir.execution import InspectionTwin

    twin = InspectionTwin(part, seed, errors, lighting, camera, robot, cell)
    run = inspect_part(twin.knowledge(), twin.link(), method, max_images, progress)
    run.summary["twin"] = twin.report()
    return run
