"""The inspection twin: the cell a method inspects in, with its truth kept to itself.

:class:`InspectionTwin` builds everything the twin knows (the part's true
pose on the belt, the belt's true motion, the scanner's true mounting, the
camera's true lens, the real arm's joint offsets, the error sources) and hands
a method only what a real cell would: :meth:`InspectionTwin.knowledge` (the
scan's points, the calibration experiment's measured pairs, the cell
description, the camera's calibrated intrinsics) and
:meth:`InspectionTwin.link`, a :class:`iiir.inspect.messages.CellLink`.

The link runs the controller at the camera's 60 Hz. The controller runs linearly
between its joint setpoints, which reach the arm after its latency; the joints
follow that continuous command through a first-order servo lag (exactly, between
ticks too, where an exposure sees them), the encoders quantise what they read, and the camera's
actual pose is the forward kinematics of the executed joints on the real arm
(with its joint zero offsets). Every 60 Hz frame is rendered from that pose
and the part's true pose (exposure with motion blur, the lighting, noise) and
delivered after the camera's readout and processing time, with its
timestamp's error; feedback frames in the region of interest the method asked
for, inspection frames whole.

The method is told the commissioned cell (never this truth) and talks to the link
only through messages; a run recorded with ``record`` replays from its log alone in a
process without the twin (:mod:`iiir.inspect.log`), which is the boundary's proof.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, replace

import numpy as np

from iiir import paper
from iiir.frames import make_transform
from iiir.inspect.cell import Cell
from iiir.inspect.measure import table2
from iiir.inspect.messages import Frame, Knowledge, Tick
from iiir.inspect.run import InspectionRun, Inspector, inspect_part
from iiir.parts.library import Part
from iiir.twin import scene
from iiir.twin.calibration import CalibrationTwin
from iiir.twin.camera import CameraModel, Lighting, PlateFace, model2camera, render
from iiir.twin.motion import ErrorModel, belt_displacement, quantise
from iiir.twin.scanner import ScannerModel, scan_part

#: The controller's and the camera's rate (Hz): the paper's 60 fps (one source: iiir.paper).
RATE_HZ = paper.CAMERA_FPS


@dataclass(frozen=True)
class _Truth:
    """What only the twin knows (private: copied at construction)."""

    scanner2robot: np.ndarray
    model2belt: np.ndarray
    belt0: np.ndarray  # the belt frame at t = 0 in R
    direction: np.ndarray  # the belt's true direction (its tracking error included)
    belt_grid: np.ndarray
    belt_s: np.ndarray
    joint_offsets: np.ndarray
    errors: ErrorModel
    camera: CameraModel
    lighting: Lighting


@functools.lru_cache(maxsize=8)
def true_loop_delay(latency_s: float, servo_tau_s: float) -> dict[str, float]:
    """The loop's delay as the link's own dynamics have it. The link is the model the methods
    identify (the setpoints run linearly, delayed by the latency, through the servo's
    first-order lag: :func:`iiir.inspect.servo.step_response`), so its dead time is the
    latency and its lag the servo's time constant, exactly."""
    return {
        "dead_time": float(latency_s),
        "lag": float(servo_tau_s),
        "total": float(latency_s + servo_tau_s),
    }


class InspectionTwin:
    """One part on the twin's belt, scanned, with a cell that can follow and image it.

    The twin lays itself out by its own truth (:mod:`iiir.twin.scene`, the error model, the
    camera's true lens, the camera's true place on the flange); the method is told what
    ``cell`` says, by default the twin's commissioned description
    (:func:`iiir.twin.commission.commissioned_cell`), never the truth.

    Parameters
    ----------
    part : a part with a printed mark
    seed : seeds the placement, the scan, the calibration experiment, the belt's
        motion, the arm's offsets and every image's noise
    errors : the error sources (:class:`iiir.twin.motion.ErrorModel`)
    lighting : the light and the belt around the part (:class:`iiir.twin.camera.Lighting`)
    camera : the camera's true model (its lens off its datasheet)
    robot : the arm's name (its real one adds the joint offsets and the true camera tool)
    cell : what the method is told of the cell (default: the commissioned description)
    """

    def __init__(
        self,
        part: Part,
        seed: int = 0,
        errors: ErrorModel | None = None,
        lighting: Lighting | None = None,
        camera: CameraModel | None = None,
        robot: str | None = None,
        cell: Cell | None = None,
    ):
        from iiir.twin.commission import commissioned_cell, true_belt, true_robot

        self.part, self.seed = part, seed
        self.errors = errors or ErrorModel()
        self.lighting = lighting or Lighting()
        self.camera = camera or CameraModel(standoff_mm=part.standoff_mm)
        self.robot = true_robot(robot or "abb_irb2400")
        self.face = PlateFace.from_part(part)
        self.scanner = ScannerModel()
        self.scan = scan_part(part, seed=seed, scanner=self.scanner)
        rng = np.random.default_rng(seed)
        cal_twin = CalibrationTwin(scanner2robot=self.scanner.scanner2robot)
        p, q, _ = cal_twin.simulate(100, seed=seed + 1)
        self.pairs = (p, q)
        belt = true_belt(self.errors)
        grid = np.arange(0.0, 400.0, 0.005)
        belt_s = belt_displacement(
            grid, scene.BELT_SPEED_MM_S, self.errors, np.random.default_rng(seed + 7)
        )
        known = cell if cell is not None else commissioned_cell()
        self.cell = replace(known, robot=self.robot.name)
        self._truth = _Truth(
            scanner2robot=self.scanner.scanner2robot.copy(),
            model2belt=self.scan.model2belt.copy(),
            belt0=self.scanner.belt2robot.copy(),
            direction=belt.direction_in_robot.copy(),
            belt_grid=grid,
            belt_s=belt_s,
            joint_offsets=np.radians(self.errors.joint_offset_deg)
            * rng.normal(size=self.robot.dof),
            errors=copy.deepcopy(self.errors),
            camera=copy.deepcopy(self.camera),
            lighting=copy.deepcopy(self.lighting),
        )
        self._image_rng = np.random.default_rng(seed + 11)

    # ----------------------------------------------------------------- what a method gets

    def knowledge(self) -> Knowledge:
        """What a real cell knows (no truth): see :class:`iiir.inspect.messages.Knowledge`."""
        oracle = {}
        if not self.errors.calibration:  # the error budget's what-if: a perfect calibration
            oracle["scanner2robot"] = self._truth.scanner2robot.copy()
        if not self.errors.registration:  # ... and a perfect registration
            oracle["model2scanner"] = self.scan.model2scanner.copy()
        return Knowledge(
            part=self.part,
            scan_points=self.scan.points_in_scanner.copy(),
            calibration_pairs=(self.pairs[0].copy(), self.pairs[1].copy()),
            cell=self.cell,
            intrinsics=None if self.cell.camera is None else self.cell.camera.intrinsics,
            rate_hz=RATE_HZ,
            image_interval_s=0.5,
            seed=self.seed,
            oracle=oracle,
        )

    def link(self) -> _Link:
        self._link = _Link(self)
        return self._link

    def report(self) -> dict:
        """The twin's side of a run, for the record (no method reads it): the error sources,
        the true loop delay, and how far the mark really moved between inspection images."""

        tr = self._truth
        out = {
            "errors": dict(tr.errors.__dict__),
            "lighting": dict(tr.lighting.__dict__),
            # the link's own response, fitted noise-free by the model the methods identify
            "loop_delay_true_s": true_loop_delay(tr.errors.latency_s, tr.errors.servo_tau_s),
        }
        link = getattr(self, "_link", None)
        if link is not None and len(link._true_mark) >= 2:
            t, c = zip(*link._true_mark, strict=True)
            stats = table2(np.array(t), np.array(c), np.full(len(t), np.nan))
            out["true_relative_movement_mm"] = stats["relative_movement_mm"]
            out["true_relative_speed_mm_s"] = stats["relative_speed_mm_s"]
        return out

    # ----------------------------------------------------------------- the physics

    def part2robot(self, t: float) -> np.ndarray:
        tr = self._truth
        s = np.interp(t, tr.belt_grid, tr.belt_s)
        return make_transform(np.eye(3), s * tr.direction) @ tr.belt0 @ tr.model2belt


class _Link:
    """The twin's :class:`iiir.inspect.messages.CellLink` (see the module docstring)."""

    def __init__(self, twin: InspectionTwin):
        self._twin = twin
        self.rate_hz = RATE_HZ
        self._roi: tuple[int, int, int, int] | None = None
        self._true_mark: list[tuple[float, np.ndarray]] = []

    def start(self, times_s: np.ndarray, joints: np.ndarray, inspection_times_s) -> None:
        self._t = np.asarray(times_s, dtype=float)
        self._q_cmd = np.array(joints, dtype=float)
        self._inspect = {int(round((t - self._t[0]) * self.rate_hz)) for t in inspection_times_s}
        n = len(self._t)
        self._q_act = np.zeros_like(self._q_cmd)
        self._k = -1
        self._stamp_rng = np.random.default_rng(self._twin.seed + 13)
        self._n = n
        self._true_mark: list[tuple[float, np.ndarray]] = []

    def command(self, index: int, joints: np.ndarray) -> None:
        if index <= self._k:
            raise ValueError(f"tick {index} has been executed already (now at {self._k})")
        self._q_cmd[index : index + len(joints)] = joints

    def set_roi(self, origin_px, size_px) -> None:
        self._roi = None if size_px is None else (*map(int, origin_px), *map(int, size_px))

    def _delayed(self, t: float) -> np.ndarray:
        """The command the arm is executing at time t: issued the latency earlier."""
        tr = self._twin._truth
        tq = t - tr.errors.latency_s
        idx = (tq - self._t[0]) * self.rate_hz
        i = int(np.clip(np.floor(idx), 0, self._n - 1))
        f = float(np.clip(idx - i, 0.0, 1.0)) if i < self._n - 1 else 0.0
        return self._q_cmd[i] * (1 - f) + self._q_cmd[min(i + 1, self._n - 1)] * f

    def _follow(self, q0: np.ndarray, s0: float, s1: float) -> np.ndarray:
        """The joints at s1 from q0 at s0: the servo's first-order lag, exact for the command,
        which runs linearly between the delayed setpoints (one piece between two of them)."""
        tr = self._twin._truth
        T, lat = tr.errors.servo_tau_s, tr.errors.latency_s
        t0 = self._t[0]
        # where the delayed command bends: each setpoint's time plus the latency
        j0 = int(np.floor((s0 - lat - t0) * self.rate_hz)) + 1
        j1 = int(np.ceil((s1 - lat - t0) * self.rate_hz)) - 1
        bends = [t0 + j / self.rate_hz + lat for j in range(max(j0, 0), min(j1, self._n - 1) + 1)]
        edges = [s0, *(b for b in bends if s0 < b < s1), s1]
        q, xa = np.array(q0, dtype=float), self._delayed(s0)
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            xb = self._delayed(b)
            if T <= 0:
                q = xb
            else:
                m = (xb - xa) / (b - a)
                q = xb - m * T + (q - xa + m * T) * np.exp(-(b - a) / T)
            xa = xb
        return q

    def _joints_at(self, t: float) -> np.ndarray:
        """The executed joints at time t, from the last executed tick before it."""
        idx = (t - self._t[0]) * self.rate_hz
        i = int(np.clip(np.floor(idx), 0, max(self._k, 0)))
        if t <= self._t[i]:
            return self._q_act[i].copy()
        return self._follow(self._q_act[i], self._t[i], t)

    def _model2camera(self, t: float) -> np.ndarray:
        twin = self._twin
        tr = twin._truth
        camera2robot = twin.robot.fk(self._joints_at(t) + tr.joint_offsets, "camera")[0]
        return model2camera(camera2robot, twin.part2robot(t))

    def advance(self) -> Tick | None:
        if self._k + 1 >= self._n:
            return None
        self._k += 1
        k, twin = self._k, self._twin
        tr = twin._truth
        t = self._t[k]
        if k == 0:
            self._q_act[0] = self._delayed(t)
        else:
            self._q_act[k] = self._follow(self._q_act[k - 1], self._t[k - 1], t)
        frames = []
        j = k - 1  # the frame exposed at the previous tick is read out by now
        dt = 1.0 / self.rate_hz
        if j >= 1 and tr.camera.readout_s <= dt:
            inspection = j in self._inspect
            if inspection or self._roi is not None:
                tj = self._t[j]
                image = render(
                    tr.camera,
                    twin.face,
                    self._model2camera,
                    tj,
                    twin._image_rng,
                    tr.lighting,
                    roi=None if inspection else self._roi,
                    supersample=None if inspection else 2,
                )
                stamp = tj
                if inspection:
                    mc = self._model2camera(tj)
                    centre = mc[:3, :3] @ twin.face.center_mm + mc[:3, 3]
                    self._true_mark.append((tj, centre[:2]))
                if inspection and tr.errors.timing_jitter_s:
                    stamp = tj + float(self._stamp_rng.normal(0.0, tr.errors.timing_jitter_s))
                origin = (0, 0) if inspection or self._roi is None else self._roi[:2]
                frames.append(Frame(stamp, image, origin, inspection))
        reading = quantise(self._q_act[k], tr.errors.encoder_counts)
        return Tick(k, float(t), reading, frames)


def run_inspection(
    part: Part,
    seed: int = 0,
    method: str = "paper",
    errors=None,
    lighting=None,
    robot: str | None = None,
    camera=None,
    max_images: int | None = None,
    progress: bool = False,
    cell: Cell | None = None,
    record=None,
) -> InspectionRun:
    """One complete simulated inline inspection (Sections 2-4): the twin and a method.

    The twin (:class:`iiir.twin.inspection.InspectionTwin`) scans the part on its
    belt, runs the calibration experiment and lends a cell link; the method
    (:func:`inspect_part`) sees only its :class:`iiir.inspect.messages.Knowledge`.
    The same seed gives the same scan, calibration data, belt and noise for
    both methods, so they compare on the same run. The summary's ``twin``
    part (the error sources, the true loop delay) is the twin's, for the
    record; no method read it. With ``record`` (an ``.mcap`` path) every message the
    method received and every command it sent is logged (:mod:`iiir.inspect.log`), the
    twin's side on a truth channel of its own.
    """
    twin = InspectionTwin(part, seed, errors, lighting, camera, robot, cell)
    if record is None:
        run = inspect_part(twin.knowledge(), twin.link(), method, max_images, progress)
        run.summary["twin"] = twin.report()
        return run
    from iiir.inspect.log import Recorder, drive_recorded

    recorder = Recorder(record)
    try:
        inspector = Inspector(twin.knowledge(), method, max_images)
        run = drive_recorded(inspector, twin.link(), recorder, progress)
        run.summary["twin"] = twin.report()
        recorder.truth(run.summary["twin"])
    except BaseException:
        recorder.close(keep=False)
        raise
    recorder.close()
    return run
