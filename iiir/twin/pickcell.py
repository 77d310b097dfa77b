"""The twin of Kwon et al.'s vision-guided pick cell (Kwon et al., sections 3-4).

A Dorner belt carries box-shaped parts of several heights along the robot's x
axis past a colour camera above it (640 x 480, a 3.2 x 2.4 mm CCD) and a side
camera (640 x 480, 4.8 x 3.6 mm) that sees the part's height; a Yamaha YK250X
SCARA picks each part with a suction cup (radius 10.97 mm). The twin renders
both cameras' images of the part (lens distortion, the image plane turned and
tilted against the robot's axes, perspective: the top of a taller part is
nearer the camera), times each frame (exposure, processing, the network's
latency and jitter), moves the robot with its joint limits when a command
arrives, and measures the pick error against its own truth.

A method sees only the messages of :mod:`iiir.pick.messages`: the cell's
description, the teaching images and robot readings, the frames with their
receipt times (and the camera's own exposure stamps); it answers with a
command. :func:`run_pick` runs a pipeline on the twin. The truth
(:class:`_PickTruth`) stays here. Frames: R, the SCARA's base frame (mm, z up),
the belt surface at z = ``BELT_Z``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from functools import lru_cache

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from iiir.config import DATASETS_DIR
from iiir.kinematics.scara import Scara
from iiir.pick import kwon
from iiir.pick.commission import PickCommissioningData, TimedMove, commission_pick
from iiir.pick.log import PickRecorder
from iiir.pick.messages import PickCell, PickCommand, Teaching, TeachItem, TopFrame
from iiir.pick.summary import pick_row, summarize
from iiir.provenance import Provenance

#: The belt's surface height as the cell's drawing has it, and its centre line in R (mm);
#: the cameras hang from the frame at the drawing's heights.
DESIGN_BELT_Z, BELT_Y = -130.0, 190.0
#: The belt's real surface: 0.6 mm above the drawing's (what a touch of the cup measures).
BELT_Z = DESIGN_BELT_Z + 0.6
#: The real arm against its catalogue: each joint's share of its listed speed and of the
#: acceleration iiir assumes (payload on the quill, the drives' tuning).
TRUE_SPEED_FACTORS = (0.97, 0.98, 0.91, 0.99)
TRUE_ACCELERATION_FACTORS = (0.93, 0.95, 0.86, 0.97)
#: The top camera's clock runs this far ahead of the PC's (s).
CAMERA_CLOCK_OFFSET_S = 0.0027
X_CAMERAS = -40.0  # mm: both cameras look at this point of the belt
TOP_HEIGHT_MM, TOP_LENS_MM = 900.0, 14.4  # the top camera over the belt, and its lens
CUP_RADIUS_MM = 10.97  # Kwon et al.'s suction adaptor
IMAGE_SIZE = (640, 480)
FRAME_PERIOD_S = 0.1  # the top camera's fixed frame rate (10 Hz)
PART_HEIGHTS_MM = (8.0, 15.0, 25.0, 35.0, 45.0, 55.0)
PART_FOOTPRINT_MM = (40.0, 30.0)
HOME_MM = (-60.0, 160.0, -50.0)  # the starting position: over the belt, clear of the parts
TOP_GREY, SIDE_GREY, BELT_GREY, PAPER_GREY = 235, 150, 45, 225
#: A pick holds when the cup's centre is within half its radius of the part top's centre and
#: the cup stops between 5 mm into (its rubber's compliance) and 0.5 mm above the top.
PICK_XY_MM, PICK_BELOW_MM, PICK_ABOVE_MM = 0.5 * CUP_RADIUS_MM, 5.0, 0.5


@dataclass(frozen=True)
class PickErrors:
    """The twin's error sources; :meth:`without` one, or :meth:`none`, to see its share."""

    distortion: float = -0.10  # the top camera's radial k1 (k2 = -k1 / 3)
    misalignment_deg: float = 1.5  # the image axes turned against the robot's, about z
    tilt_deg: float = 0.8  # the image plane tilted against the belt
    processing_s: float = 0.045  # detection, A/D, processing in the camera
    network_s: float = 0.008  # the mean transfer time to the PC (the paper saw no network delay)
    jitter_s: float = 0.004  # its spread (std)
    teach_mm: float = 0.4  # centring the cup over a printed circle by eye (std per axis)
    belt_fluctuation: float = 0.01  # the belt's slow relative speed change (std)
    command_latency_s: float = 0.012  # a command's way to the controller and motion start
    lateral_mm: float = 12.0  # the parts' placement across the belt (std)
    pixel_noise: float = 2.0  # image noise (grey levels)
    repeatability_mm: float = 0.01  # the robot's (per axis)

    @classmethod
    def none(cls) -> PickErrors:
        return cls(*(0.0 for _ in range(12)))

    def without(self, name: str) -> PickErrors:
        if name not in self.__dataclass_fields__:
            raise ValueError(f"unknown error source {name!r}")
        return replace(self, **{name: 0.0})


@dataclass(frozen=True)
class _Camera:
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray  # camera <- R rotation
    C: np.ndarray  # camera centre in R

    def project(self, P: np.ndarray) -> np.ndarray:
        rvec, _ = cv2.Rodrigues(self.R)
        t = -self.R @ self.C
        px, _ = cv2.projectPoints(
            np.asarray(P, float).reshape(-1, 1, 3), rvec, t, self.K, self.dist
        )
        return px.reshape(-1, 2)

    def depth(self, P: np.ndarray) -> np.ndarray:
        return (np.asarray(P, float) - self.C) @ self.R[2]


def _top_camera(err: PickErrors) -> _Camera:
    f_px = TOP_LENS_MM / 0.005  # on 5 um pixels: 200 x 150 mm of belt at the camera's height
    K = np.array([[f_px, 0, 320.0], [0, f_px, 240.0], [0, 0, 1]])
    k1 = err.distortion
    dist = np.array([k1, -k1 / 3, 0, 0, 0])
    # looking down: camera x along R's x, camera y along R's -y, optical axis along -z
    down = np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float)
    turn = Rotation.from_euler("zx", [err.misalignment_deg, err.tilt_deg], degrees=True)
    R = down @ turn.as_matrix().T
    return _Camera(K, dist, R, np.array([X_CAMERAS, BELT_Y + 4.0, DESIGN_BELT_Z + TOP_HEIGHT_MM]))


def _side_camera() -> _Camera:
    f_px = 8.0 / 0.0075  # an 8 mm lens on 7.5 um pixels, beside the belt
    K = np.array([[f_px, 0, 320.0], [0, f_px, 240.0], [0, 0, 1]])
    # looking across the belt along +y, camera x along R's x, camera y along R's -z
    R = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
    tilt = Rotation.from_euler("x", 6.0, degrees=True).as_matrix()  # slightly downward
    centre = np.array([X_CAMERAS, BELT_Y - 320.0, DESIGN_BELT_Z + 80.0])
    return _Camera(K, np.zeros(5), tilt @ R, centre)


@dataclass
class _PickTruth:
    """The twin's private side of one trial."""

    height: float
    lateral: float
    yaw: float
    x0: float  # the part's centre x at t = 0
    speed: float
    fluctuation: float
    top: _Camera
    side: _Camera
    errors: PickErrors
    rng: np.random.Generator
    command: dict | None = None

    def centre(self, t: float) -> np.ndarray:
        """The part top's centre in R at time t."""
        x = self.x0 + self.speed * (t + 0.5 * self.fluctuation * t * t)
        return np.array([x, BELT_Y + self.lateral, BELT_Z + self.height])

    def corners(self, t: float) -> np.ndarray:
        """(8, 3): the box's corners, top face first."""
        a, b = PART_FOOTPRINT_MM[0] / 2, PART_FOOTPRINT_MM[1] / 2
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        xy = np.array([[-a, -b], [a, -b], [a, b], [-a, b]]) @ np.array([[c, s], [-s, c]])
        centre = self.centre(t)
        top = np.column_stack([xy + centre[:2], np.full(4, centre[2])])
        bottom = np.column_stack([xy + centre[:2], np.full(4, BELT_Z)])
        return np.vstack([top, bottom])


def _render(cam: _Camera, faces: list[tuple[np.ndarray, int]], background: int, rng, noise):
    """An 8-bit image of convex faces (3D polygons, grey levels) drawn in order on a
    background, sub-pixel (OpenCV fixed point), lightly blurred, with noise."""
    img = np.full(IMAGE_SIZE[::-1], background, np.float32)
    canvas = img.astype(np.uint8)
    for poly, grey in faces:
        px = cam.project(poly)
        cv2.fillConvexPoly(canvas, np.round(px * 16).astype(np.int32), int(grey), cv2.LINE_AA, 4)
    out = cv2.GaussianBlur(canvas.astype(np.float32), (0, 0), 0.7)
    if noise > 0:
        out += rng.normal(0.0, noise, out.shape).astype(np.float32)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def _box_faces(corners: np.ndarray, cam: _Camera) -> list[tuple[np.ndarray, int]]:
    """The box's side faces that face the camera (grey), then its top (bright)."""
    top, bottom = corners[:4], corners[4:]
    faces = []
    for k in range(4):
        quad = np.array([top[k], top[(k + 1) % 4], bottom[(k + 1) % 4], bottom[k]])
        normal = np.cross(quad[1] - quad[0], quad[3] - quad[0])
        centre = quad.mean(axis=0)
        outward = np.sign(np.dot(normal, centre - corners.mean(axis=0)))
        if np.dot(normal * outward, cam.C - centre) > 0:
            faces.append((quad, SIDE_GREY))
    faces.append((top, TOP_GREY))
    return faces


class PickTwin:
    """The cell for one trial: it shows a method its messages, takes its command and judges
    the pick."""

    def __init__(
        self,
        speed_mm_s: float,
        seed: int,
        errors: PickErrors | None = None,
        height: float | None = None,
    ):
        if not 0 < speed_mm_s <= 200:
            raise ValueError(f"the belt speed must be 0 to 200 mm/s, got {speed_mm_s}")
        err = PickErrors() if errors is None else errors
        rng = np.random.default_rng(seed)
        h = float(rng.choice(PART_HEIGHTS_MM)) if height is None else float(height)
        self.robot = Scara().scaled(TRUE_SPEED_FACTORS, TRUE_ACCELERATION_FACTORS)
        self._truth = _PickTruth(
            height=h,
            lateral=float(rng.normal(0, err.lateral_mm)),
            yaw=float(rng.uniform(-0.3, 0.3)),
            x0=X_CAMERAS - 115.0,
            speed=float(speed_mm_s),
            fluctuation=float(rng.normal(0, err.belt_fluctuation)) * 0.2,
            top=_top_camera(err),
            side=_side_camera(),
            errors=err,
            rng=rng,
        )

    # ----------------------------------------------------------------- what the cell shows

    def cell(self) -> PickCell:
        """The cell's description, as it was set up (nominal values and datasheets)."""
        return PickCell(
            robot=self.robot.name,
            frame_period_s=FRAME_PERIOD_S,
            image_size=IMAGE_SIZE,
            home_mm=HOME_MM,
            # roughly: along the robot's x and against its y
            top_axes=((1.0, 0.0), (0.0, -1.0)),
            # the top camera's lens over its 5 um pixels (a 3.2 x 2.4 mm CCD at 640 x 480)
            top_datasheet=(TOP_LENS_MM / 0.005, 320.0, 240.0),
            # the side camera's: an 8 mm lens on 7.5 um pixels (4.8 x 3.6 mm at 640 x 480)
            side_datasheet=(8.0 / 0.0075, 320.0, 240.0),
            belt_z_mm=DESIGN_BELT_Z,
            sheet_design_mm=np.array(
                [[x, y] for y in np.linspace(0.0, 72.0, 4) for x in np.linspace(0.0, 132.0, 4)]
            ),
        )

    def teaching(self, items: tuple[TeachItem, ...], gauge_height: float = 30.0) -> Teaching:
        """The teaching data asked for, taught in the order asked."""
        out: dict[str, np.ndarray] = {}
        for item in items:
            if item == "sheet":
                out["sheet_image"], out["sheet_readings_mm"] = self.teach_image()
            elif item == "side_gauge":
                out["side_gauge_image"] = self.side_gauge(gauge_height)
            elif item == "side_teach":
                out["side_teach_px"], out["side_teach_mm"] = self.side_teach()
            else:
                raise ValueError(f"unknown teaching item {item!r}")
        return Teaching(**out)

    def teach_image(self) -> tuple[np.ndarray, np.ndarray]:
        """The printed sheet of 16 solid circles on the belt, as the top camera sees it, and the
        robot's readings with the cup centred over each circle by eye (row by row)."""
        tr = self._truth
        xs = np.linspace(X_CAMERAS - 66, X_CAMERAS + 66, 4)
        ys = np.linspace(BELT_Y - 36, BELT_Y + 36, 4)
        centres = np.array([[x, y, BELT_Z] for y in ys for x in xs])
        ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        circle = CUP_RADIUS_MM * np.column_stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)])
        sheet = np.array(
            [
                [-175, BELT_Y - 110, BELT_Z],
                [55, BELT_Y - 110, BELT_Z],
                [55, BELT_Y + 110, BELT_Z],
                [-175, BELT_Y + 110, BELT_Z],
            ],
            float,
        )
        faces = [(sheet, PAPER_GREY)] + [(c + circle, 20) for c in centres]
        img = _render(tr.top, faces, BELT_GREY, tr.rng, tr.errors.pixel_noise)
        noise = tr.rng.normal(0, tr.errors.teach_mm, (16, 2))
        noise += tr.rng.normal(0, tr.errors.repeatability_mm, (16, 2))
        return img, centres[:, :2] + noise

    def side_gauge(self, height: float = 30.0) -> np.ndarray:
        """A gauge block of known height on the belt's centre line under both cameras: the side
        camera's image (for the paper's single height scale)."""
        tr = self._truth
        t = replace(tr, height=height, lateral=0.0, yaw=0.0, x0=X_CAMERAS, speed=0.0)
        return _render(
            tr.side, _box_faces(t.corners(0.0), tr.side), 10, tr.rng, tr.errors.pixel_noise
        )

    def side_teach(self) -> tuple[np.ndarray, np.ndarray]:
        """The side camera's pixel of the cup's tip, with the robot holding it at 12 known
        positions across the belt, and the robot's readings (mm)."""
        tr = self._truth
        pts = np.array(
            [
                [x, y, z]
                for x in (X_CAMERAS - 50, X_CAMERAS, X_CAMERAS + 50)
                for y in (BELT_Y - 20, BELT_Y + 20)
                for z in (BELT_Z + 10, BELT_Z + 60)
            ],
            float,
        )
        px = tr.side.project(pts) + tr.rng.normal(0, 0.3, (len(pts), 2))
        return px, pts + tr.rng.normal(0, tr.errors.repeatability_mm, pts.shape)

    def frames(self) -> Iterator[TopFrame]:
        """The frames while the part is in the top camera's view, at the fixed rate."""
        tr = self._truth
        err = tr.errors
        k = 0
        while True:
            t = k * FRAME_PERIOD_S
            k += 1
            centre = tr.centre(t)
            if centre[0] > X_CAMERAS + 95:
                return
            if centre[0] < X_CAMERAS - 95:
                continue
            corners = tr.corners(t)
            top = _render(tr.top, _box_faces(corners, tr.top), BELT_GREY, tr.rng, err.pixel_noise)
            side = _render(tr.side, _box_faces(corners, tr.side), 10, tr.rng, err.pixel_noise)
            delay = err.processing_s + max(0.002, err.network_s + tr.rng.normal(0, err.jitter_s))
            stamp = t + CAMERA_CLOCK_OFFSET_S
            if err.jitter_s > 0:
                stamp += tr.rng.normal(0, 0.0005)
            yield TopFrame(top, side, t + delay, stamp)

    # ----------------------------------------------------------------- the robot

    def command(self, command: PickCommand) -> dict:
        """The controller's answer to a pick command: it starts moving once the command has
        arrived (and not before ``start_at``), from its home position."""
        xyz, speed_percent = command.target, command.speed_percent
        sent_at, start_at = command.sent_at, command.start_at
        tr = self._truth
        if tr.command is not None:
            raise ValueError("this trial's pick was already commanded")
        target = np.asarray(xyz, float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ValueError("a pick command needs a finite x, y, z (mm)")
        q1 = self.robot.ik(target)
        q0 = self.robot.ik(HOME_MM)
        move = self.robot.move(q0, q1, speed_percent)
        latency = tr.errors.command_latency_s
        arrive = max(sent_at + latency * (1 + 0.2 * tr.rng.normal()), start_at or 0.0)
        tr.command = {
            "target": target,
            "start": arrive,
            "arrive": arrive + move.duration,
            "sent": sent_at,
        }
        return {"accepted": True, "speed_percent": speed_percent}

    def outcome(self) -> dict:
        """The twin's judgement of the pick (its truth; never a method's input)."""
        tr = self._truth
        if tr.command is None:
            return {"picked": False, "reason": "no pick was commanded", "height_mm": tr.height}
        t = tr.command["arrive"]
        cup = tr.command["target"] + tr.rng.normal(0, tr.errors.repeatability_mm, 3)
        part = tr.centre(t)
        xy = float(np.linalg.norm(cup[:2] - part[:2]))
        dz = float(cup[2] - part[2])
        z_err = float(abs(dz + 1.0))  # against the intended stop, 1 mm into the part
        ok = xy <= PICK_XY_MM and -PICK_BELOW_MM <= dz <= PICK_ABOVE_MM
        return {
            "picked": bool(ok),
            "xy_error_mm": xy,
            "x_error_mm": float(cup[0] - part[0]),
            "y_error_mm": float(cup[1] - part[1]),
            "z_error_mm": z_err,
            "cup_above_top_mm": dz,
            "height_mm": tr.height,
            "arrive_s": t,
            "reason": "" if ok else ("missed the part" if xy > PICK_XY_MM else "no seal"),
        }


#: The pick cell as commissioning measured it on the twin (``iiir commission --twin pick
#: --seed 0``), bundled: the pipelines are told this, never the twin's truth.
COMMISSIONED_PICK_CELL = DATASETS_DIR / "cells" / "pick_seed0.json"


def pick_commissioning_data(seed: int) -> PickCommissioningData:
    """The pick cell's commissioning measured on the twin: 24 timed moves, each joint alone at
    two speed settings (the controller's signals to 1 ms), 5 touches of the belt (the cup's
    contact to 0.05 mm), 20 strobes seen by the top camera, the encoder over 20 s."""
    rng = np.random.default_rng([seed, 505])
    twin = PickTwin(30.0, seed, PickErrors())
    real = twin.robot
    start = real.ik([X_CAMERAS + 40, BELT_Y, BELT_Z + 60])
    moves = []
    # each joint alone, short moves (its acceleration binds) and long (its speed does)
    amplitudes = ((0.05, 0.3, 0.8), (0.05, 0.3, 0.8), (4.0, 20.0, 60.0), (0.1, 0.6, 1.6))
    for j, amps in enumerate(amplitudes):
        for a in amps:
            for pct in (kwon.PAPER_SPEED_PERCENT, 40):
                q1 = start.copy()
                q1[j] += a if j != 2 else -a
                d = real.move(start, q1, pct).duration
                t0 = float(rng.uniform(0, 1))
                begin, done = t0 + rng.normal(0, 0.001), t0 + d + rng.normal(0, 0.001)
                moves.append(TimedMove(start, q1, pct, begin, done))
    touches = BELT_Z + rng.normal(0, 0.05, 5) + rng.normal(0, real.repeatability_mm, 5)
    strobes = np.sort(rng.uniform(0, 5, 20))
    stamps = strobes + CAMERA_CLOCK_OFFSET_S + rng.normal(0, 0.0005, len(strobes))
    interval, mm_per_count = 20.0, 0.05  # the belt at its 30 mm/s setting
    counts = int(round(30.0 * interval / mm_per_count + rng.normal(0, 1)))
    return PickCommissioningData(
        tuple(moves), touches, strobes, stamps, counts, interval, mm_per_count
    )


def commission_pick_twin(seed: int = 0) -> PickCell:
    """The twin's pick cell as commissioning measures it (:mod:`iiir.pick.commission`)."""
    return commission_pick(pick_commissioning_data(seed), PickTwin(30.0, seed).cell())


@lru_cache(maxsize=1)
def commissioned_pick_cell() -> PickCell:
    """The bundled commissioned pick cell (:data:`COMMISSIONED_PICK_CELL`)."""
    return PickCell.load(COMMISSIONED_PICK_CELL)


def truth_pick_cell() -> PickCell:
    """The twin's pick cell as it truly is (for scoring, and the oracle)."""
    truth = Provenance("truth", "the twin's own value")
    return replace(
        PickTwin(30.0, 0).cell(),
        speed_factors=TRUE_SPEED_FACTORS,
        acceleration_factors=TRUE_ACCELERATION_FACTORS,
        belt_z_mm=BELT_Z,
        camera_clock_offset_s=CAMERA_CLOCK_OFFSET_S,
        provenance=dict.fromkeys(
            ("speed_factors", "acceleration_factors", "belt_z_mm", "camera_clock_offset_s"), truth
        ),
    )


def pick_once(
    twin: PickTwin, method: str, cal=None, cell: PickCell | None = None, rec=None, trial=0
):
    """One part: the pipeline, told the cell (default: the commissioned one), sees the frames
    one by one until it commands the pick (logged to ``rec`` if given). Returns (the
    calibration, the pipeline's plan)."""
    teach, pipeline = kwon.PIPELINES[method]
    cell = cell if cell is not None else commissioned_pick_cell()
    if cal is None:
        teaching = twin.teaching(kwon.TEACHING[method])
        if rec is not None:
            rec.teaching(trial, teaching)
        cal = teach(cell, teaching)
    picker = pipeline(cell, cal)
    for k, frame in enumerate(twin.frames()):
        if rec is not None:
            rec.frame(trial, k, frame)
        command = picker.on_frame(frame)
        if command is not None:
            if rec is not None:
                rec.command(trial, k, command)
            twin.command(command)
            return cal, picker.plan
    raise ValueError(picker.not_seen())


def run_pick(
    speed_mm_s: float,
    trials: int,
    method: str = "paper",
    seed: int = 0,
    errors=None,
    cell: PickCell | None = None,
    record=None,
) -> tuple[list[dict], dict]:
    """Trials of one pipeline on the twin, told ``cell`` (default: the commissioned one): the
    cell taught once, then one part per trial (the heights in turn). Returns the per-trial
    rows (the twin's judgement) and the summary. With ``record`` (an ``.mcap`` path) the
    pipeline's messages and commands are logged (:mod:`iiir.pick.log`), the twin's judgement
    on a truth channel of its own."""
    if method not in kwon.PIPELINES:
        raise ValueError(f"method must be 'paper' or 'improved', got {method!r}")
    if trials < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    told = cell if cell is not None else commissioned_pick_cell()
    rec = None
    if record is not None:
        settings = {"method": method, "speed_mm_s": float(speed_mm_s), "trials": trials}
        rec = PickRecorder(record, told, {**settings, "seed": int(seed)})
    try:
        cal = None
        rows = []
        for k in range(trials):
            height = PART_HEIGHTS_MM[k % len(PART_HEIGHTS_MM)]
            twin = PickTwin(speed_mm_s, seed * 100003 + k, errors, height=height)
            cal, plan = pick_once(twin, method, cal, told, rec, k)
            out = twin.outcome()
            if rec is not None:
                rec.truth(k, out)
            rows.append(pick_row(k, out, plan))
    except BaseException:
        if rec is not None:
            rec.close(keep=False)
        raise
    if rec is not None:
        rec.close()
    return rows, summarize(rows, speed_mm_s, method, seed)
