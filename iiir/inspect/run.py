"""The inspection of Section 4: a method's run on a cell, and the run it gives.

:class:`Inspector` is the method, paper's or improved (:class:`MethodChoice`):
it takes the cell's :class:`~iiir.inspect.messages.Knowledge`, plans, and
then answers each tick of the cell with its commands. :func:`drive` runs it on
a live cell through a :class:`~iiir.inspect.messages.CellLink`.
:class:`InspectionRun` is the result (Table 2's form), with ``save`` and ``load``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal, get_args

import cv2
import numpy as np
from tqdm import tqdm

from iiir import paper
from iiir.inspect.cell import Cell
from iiir.inspect.measure import MarkMeter, table2
from iiir.inspect.messages import (
    CellLink,
    Command,
    JointCommand,
    Knowledge,
    SetRoi,
    Start,
    Tick,
    send,
)
from iiir.inspect.plan import Plan, PlanSettings, PlanStatus, plan_inspection
from iiir.inspect.servo import IDENTIFICATION_S, LoopDelay, VisualServo
from iiir.inspect.timing import (
    carried_poses,
)
from iiir.io import atomic_path, read_json, write_json, write_numeric_csv
from iiir.kinematics.robot import Robot

# --------------------------------------------------------------------------- the inspection


#: The time before the first inspection image in which the improved method identifies its
#: loop and closes it (both methods take their images at the same times).
LEAD_S = IDENTIFICATION_S + 0.2


Method = Literal["paper", "improved"]
METHODS: tuple[str, ...] = get_args(Method)


@dataclass(frozen=True)
class MethodChoice:
    """Which method each stage uses: the paper's or the improved one."""

    calibration: Literal["lsa", "weighted"]
    normal: Literal["lsa", "model"]
    measurement: Literal["paper", "improved"]
    feedback: bool  # hold the mark still with the 60 Hz visual servo

    @classmethod
    def of(cls, method: Method) -> MethodChoice:
        choices = {
            "paper": cls("lsa", "lsa", "paper", False),
            "improved": cls("weighted", "model", "improved", True),
        }
        if method not in choices:
            raise ValueError(f"method must be 'paper' or 'improved', got {method!r}")
        return choices[method]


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
    """The improved method's 60 Hz visual servo on the planned joints
    (:mod:`iiir.inspect.servo`)."""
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
    from iiir.inspect.calibration import calibrate

    s2r = knowledge.oracle.get("scanner2robot")
    if s2r is None:
        p, q = knowledge.calibration_pairs
        s2r = calibrate(p, q, calibration, n_boot=0, folds=0).scanner2robot
    return replace(knowledge.cell, scanner2robot=s2r)


class Inspector:
    """One inline inspection by a method that knows only what a real cell knows (Section 4).

    The method fits its calibration to the measured pairs (the paper's LSA or
    the noise-weighted fit), plans from the scan (registration, normal, camera
    pose, windows) and solves the following trajectory's IK: :meth:`begin`
    returns the commands that start the cell. Every control tick then goes to
    :meth:`on_tick`: an image every 0.5 s is measured (the paper's threshold
    count at its fixed scale, or the improved sub-pixel analysis); the improved
    method identifies its loop and runs the 60 Hz visual servo of
    :mod:`iiir.inspect.servo` on the feedback frames, whose corrections come
    back as commands. :meth:`result` sums the run up; its status is ``ok`` or
    the plan's reason why no inspection was possible.

    The inspector holds the knowledge it was given and what it saw, never the
    cell: it can run on a live cell (:func:`drive`) or on a recorded log.
    """

    def __init__(self, knowledge: Knowledge, method: str = "paper", max_images: int | None = None):
        self.knowledge, self.method, self.max_images = knowledge, method, max_images
        self.choice = MethodChoice.of(method)
        if knowledge.cell.robot is None:  # no default arm: the twin's is not the user's
            raise ValueError("no robot: the cell description names none")
        cam = knowledge.cell.camera
        if cam is None or cam.camera2flange is None:
            raise ValueError("the cell description gives no camera2flange (a hand-eye result)")
        if self.choice.measurement == "improved" and knowledge.intrinsics is None:
            raise ValueError("the improved method needs the camera's calibrated intrinsics")
        self._extra = {"seed": knowledge.seed, "part": knowledge.part.name}
        self._run: InspectionRun | None = None
        self._servo: VisualServo | None = None
        self._meter: MarkMeter | None = None
        self._plan: Plan | None = None
        self._seen: dict[str, list] = {"t": [], "images": [], "centres": [], "areas": []}
        self.ticks = 0  # the control ticks of the started inspection (0: none)

    def begin(self) -> list[Command]:
        """Plan the inspection; the commands that start the cell (none: no inspection)."""
        knowledge, method, choice = self.knowledge, self.method, self.choice
        part, extra = knowledge.part, self._extra
        robot = Robot(knowledge.cell.robot, camera2flange=knowledge.cell.camera.camera2flange)
        cell = _calibrated_cell(knowledge, choice.calibration)
        known_pose = knowledge.oracle.get("model2scanner")  # a study that isolates later stages
        normal = "model" if known_pose is not None else choice.normal
        settings = PlanSettings(
            normal=normal, seed=knowledge.seed, x_range_mm=cell.working_range_x_mm
        )
        plan = plan_inspection(part, knowledge.scan_points, cell, robot, settings, None, known_pose)
        self._plan = plan
        if not plan.ok:
            self._run = _no_inspection(method, plan, plan.status, plan.reason, extra)
            return []
        sched = schedule(plan, knowledge, self.max_images)
        if sched is None:
            reason = "the window is too short to inspect"
            self._run = _no_inspection(method, plan, "too_late", reason, extra)
            return []
        cam0 = plan.target.camera2robot(plan.direction)
        path = carried_poses(cam0, sched.control_times_s, plan.speed_mm_s, plan.direction)
        ik = robot.ik_trajectory(path, "camera")
        if not np.all(ik.success):
            self._run = _no_inspection(
                method, plan, "unreachable", "IK fails along the window", extra
            )
            return []
        commands: list[Command] = [Start(sched.control_times_s, ik.joints, sched.image_times_s)]
        if choice.feedback:
            self._servo = _servo(robot, plan, knowledge, sched, ik.joints, cam0)
            commands.append(JointCommand(0, self._servo.joints(0)))
            commands.append(SetRoi(*self._servo.roi()))
        self._meter = MarkMeter.of(
            choice.measurement, knowledge.intrinsics, plan.target.standoff_mm, part
        )
        self.ticks = len(sched.control_times_s)
        return commands

    def on_tick(self, tick: Tick) -> list[Command]:
        """One control tick: inspection frames are measured, feedback frames go to the servo;
        its corrections are the commands returned."""
        commands: list[Command] = []
        seen, servo = self._seen, self._servo
        for frame in tick.frames:
            if frame.inspection:
                centre, area = self._meter(frame.image)
                seen["t"].append(frame.t)
                seen["images"].append(frame.image)
                seen["centres"].append(centre)
                seen["areas"].append(area)
            elif servo is not None:
                start = servo.on_frame(frame, tick.index)
                if start is not None:
                    commands.append(JointCommand(start, servo.joints(start)))
        return commands

    def result(self) -> InspectionRun:
        """The run: Table 2's statistics over the inspection images, or why there was none."""
        if self._run is not None:
            return self._run
        if self._meter is None:
            raise ValueError("the inspection has not begun")
        delay = self._servo.delay if self._servo is not None else None
        return _finished(self.method, self._extra, self._plan, self._seen, self._meter, delay)


def drive(inspector: Inspector, link: CellLink, progress: bool = False) -> InspectionRun:
    """Run an inspector on a cell: its commands go to the link, the link's ticks to it."""
    for command in inspector.begin():
        send(link, command)
    if inspector.ticks:
        desc = f"inspect ({inspector.method})"
        with tqdm(total=inspector.ticks, desc=desc, unit="tick", disable=not progress) as bar:
            while (tick := link.advance()) is not None:
                bar.update()
                for command in inspector.on_tick(tick):
                    send(link, command)
    return inspector.result()


def inspect_part(
    knowledge: Knowledge,
    link: CellLink,
    method: str = "paper",
    max_images: int | None = None,
    progress: bool = False,
) -> InspectionRun:
    """One inline inspection on a cell (:class:`Inspector` driven through ``link``)."""
    return drive(Inspector(knowledge, method, max_images), link, progress)
