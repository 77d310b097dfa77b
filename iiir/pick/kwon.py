"""Kwon et al.'s vision-guided pick from a moving conveyor, and an improved pipeline beside it
(Kwon et al., sections 3-4). Method side: a pipeline sees the cell's description, the
teaching data and the frames of :mod:`iiir.pick.messages` (images, receipt times and
exposure stamps, teaching readings, the robot's published limits), and answers with a
:class:`~iiir.pick.messages.PickCommand`; never the cell itself.

The paper's pipeline:

* the part's centre from the extreme pixels of its rows and columns (the paper's centre
  equations): the mean over rows of (X_s + X_e) / 2 and over columns of (Y_s + Y_e) / 2;
* image to robot by the 4 x 4 per-block scale factors taught over 16 printed circles
  (:mod:`iiir.pick.planar`, ``grid``);
* the part's speed from consecutive frames: the distance between centres over t_f, the
  time between the frames' arrivals at the PC (which includes detection, A/D conversion,
  processing, mapping and transfer);
* the height from the side camera by one scale factor (a gauge block of known height on
  the belt's centre line); the pick Z 1 mm below it;
* the intercept: the point where the robot's reach time t_r, the distance over its
  Cartesian speed (the setting's share of 4000 mm/s), equals the part's travel time.

The improved pipeline: the circles' centres from image moments, a homography after the
lens model estimated from the same 16 pairs (``camera``); the camera's centre from the same
pairs (PnP), so that a part's top face is mapped at its own height, not the belt's; the
height from a side-camera model taught with the cup, on the ray to the top face's far edge;
the motion by a least-squares line through the exposure stamps (the camera's own clock, so
the frames' latency and jitter drop out); and the reach time from the SCARA's joint limits,
with the move started so that it ends when the part arrives.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np

from iiir.kinematics.scara import Scara
from iiir.pick import planar
from iiir.pick.messages import PickCell, PickCommand, Teaching, TeachItem, TopFrame

PAPER_SPEED_PERCENT = 80  # the robot's speed setting for both pipelines (1-100 %)
IMPROVED_FRAMES = 10  # frames the improved tracking fits before it commits
#: The paper's camera reports a part once its centre is inside the object finder's search
#: region: the middle 30 % of the image's width (the DVT ObjectFind SoftSensor's window).
SEARCH_REGION = (0.35, 0.65)


# --------------------------------------------------------------------------- images


def part_mask(img: np.ndarray) -> np.ndarray:
    """The part's (or a circle's) pixels: Otsu's threshold, the blob's side the one the image's
    border mostly is not."""
    _, b = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    border = np.concatenate([b[0], b[-1], b[:, 0], b[:, -1]])
    return (255 - b) if np.mean(border > 0) > 0.5 else b


def paper_centre(mask: np.ndarray) -> np.ndarray:
    """The paper's centre of a blob: the mean over its rows of the middle between the row's left-
    and rightmost pixels, and over its columns of the middle between top and bottom pixels."""
    m = np.asarray(mask) > 0
    rows = np.flatnonzero(m.any(axis=1))
    cols = np.flatnonzero(m.any(axis=0))
    if len(rows) == 0:
        raise ValueError("no object in the image")
    xs = [(np.flatnonzero(m[r])[[0, -1]]).mean() for r in rows]
    ys = [(np.flatnonzero(m[:, c])[[0, -1]]).mean() for c in cols]
    return np.array([float(np.mean(xs)), float(np.mean(ys))])


def _largest(mask: np.ndarray) -> np.ndarray:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), 8)
    if n < 2:
        raise ValueError("no object in the image")
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return (labels == k).astype(np.uint8) * 255


def touches_border(mask: np.ndarray) -> bool:
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def circle_centres(img: np.ndarray, count: int, method: str = "paper") -> np.ndarray:
    """(count, 2) the dark circles' centres of the teaching image, by the paper's centre or by
    image moments (sub-pixel)."""
    _, b = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(b, 8)
    x, y, w, h = (stats[1:, k] for k in range(4))
    inside = (x > 0) & (y > 0) & (x + w < img.shape[1]) & (y + h < img.shape[0])
    areas = np.where(inside, stats[1:, cv2.CC_STAT_AREA], 0)  # not the ground round the sheet
    order = 1 + np.argsort(-areas, kind="stable")[:count]
    order = order[areas[order - 1] > 0]
    if len(order) < count:
        raise ValueError(f"the teaching image shows {len(order)} circles, not {count}")
    out = []
    for k in order:
        blob = labels == k
        if method == "paper":
            out.append(paper_centre(blob))
        else:  # intensity moments of the dark level inside the blob's neighbourhood
            ys, xs = np.nonzero(cv2.dilate(blob.astype(np.uint8), np.ones((5, 5))) > 0)
            w = np.clip(float(np.percentile(img[ys, xs], 95)) - img[ys, xs].astype(float), 0, None)
            out.append([np.sum(w * xs) / np.sum(w), np.sum(w * ys) / np.sum(w)])
    return np.array(out, float)


def match_lattice(pixels: np.ndarray, robot_xy: np.ndarray, axes) -> np.ndarray:
    """The pixels reordered to the robot readings' order. Both sets are sorted into a lattice;
    an affine map fits every one of the lattice's eight symmetries, so the one kept is the one
    whose map turns the image's u and v axes nearest the directions ``axes`` (the camera's
    mounting, as the cell was set up: image u and v as robot-frame directions)."""
    n = int(round(np.sqrt(len(pixels))))
    if n * n != len(pixels) or len(pixels) != len(robot_xy):
        raise ValueError("the teaching pairs must be a square lattice, one reading per circle")

    def lattice(p, first, second):
        rows = np.argsort(p[:, first], kind="stable").reshape(n, n)
        return np.array([r[np.argsort(p[r, second], kind="stable")] for r in rows])

    P = lattice(pixels, 1, 0)
    Q = lattice(robot_xy, 1, 0)
    nominal = np.asarray(axes, float).T  # columns: where u and v point in the robot's plane
    best = None
    for k in range(4):
        for flip in (False, True):
            A = np.rot90(P, k)
            A = A.T if flip else A
            idx = np.empty(len(pixels), int)
            idx[Q.ravel()] = A.ravel()
            X = np.column_stack([pixels[idx], np.ones(len(idx))])
            sol, *_ = np.linalg.lstsq(X, robot_xy, rcond=None)
            L = sol[:2].T  # d(robot) / d(pixel)
            L = L / np.linalg.norm(L, axis=0, keepdims=True)
            score = float(np.sum(L * nominal))
            if best is None or score > best[0]:
                best = (score, idx)
    return pixels[best[1]]


# --------------------------------------------------------------------------- calibration


@dataclass
class PickCalibration:
    """What a pipeline learned when the cell was taught."""

    top: planar.PlanarMap
    camera_centre: np.ndarray | None  # the top camera's centre in R (improved)
    side_scale: float | None = None  # paper: mm per px of height, and the belt's row
    side_belt_row: float | None = None
    side_R: np.ndarray | None = None  # improved: the side camera's pose (R <- camera)
    side_C: np.ndarray | None = None
    side_K: tuple[float, float, float] | None = None


#: What each pipeline asks the cell to teach (:class:`~iiir.pick.messages.Teaching`).
TEACHING: dict[str, tuple[TeachItem, ...]] = {
    "paper": ("sheet", "side_gauge"),
    "improved": ("sheet", "side_teach"),
}


def teach_paper(cell: PickCell, teaching: Teaching) -> PickCalibration:
    img, robot = teaching.sheet_image, teaching.sheet_readings_mm
    pixels = match_lattice(circle_centres(img, len(robot), "paper"), robot, cell.top_axes)
    top = planar.fit_planar("grid", pixels, robot, image_size=cell.image_size)
    gauge_h = cell.side_gauge_height_mm
    mask = _largest(part_mask(teaching.side_gauge_image))
    rows = np.flatnonzero(mask.any(axis=1))
    scale = gauge_h / float(rows[-1] - rows[0])
    return PickCalibration(top, None, scale, float(rows[-1]))


def sheet_in_robot(design: np.ndarray, robot: np.ndarray) -> np.ndarray:
    """The printed circles' centres in R: the sheet's design moved rigidly onto the taught
    readings (least squares, Kabsch), so that the readings' centring errors average out."""
    a, b = design - design.mean(axis=0), robot - robot.mean(axis=0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(U @ Vt))
    R = (U @ np.diag([1.0, d]) @ Vt).T
    return design @ R.T + (robot.mean(axis=0) - design.mean(axis=0) @ R.T)


def teach_improved(cell: PickCell, teaching: Teaching, smooth: bool = True) -> PickCalibration:
    img, readings = teaching.sheet_image, teaching.sheet_readings_mm
    robot = sheet_in_robot(cell.sheet_design_mm, readings)
    pixels = match_lattice(circle_centres(img, len(robot), "moments"), robot, cell.top_axes)
    top = planar.fit_planar(
        "camera",
        pixels,
        robot,
        image_size=cell.image_size,
        focal_px=cell.top_datasheet[0],
        smooth=smooth,
    )
    obj = np.column_stack([robot, np.full(len(robot), cell.belt_z_mm)])
    ok, rvec, tvec = cv2.solvePnP(obj, pixels, top.K, top.dist)
    if not ok:
        raise ValueError("the top camera's pose cannot be found from the teaching pairs")
    R = cv2.Rodrigues(rvec)[0]
    centre = -R.T @ tvec.ravel()
    px, pts = teaching.side_teach_px, teaching.side_teach_mm
    f, cx, cy = cell.side_datasheet
    K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    ok, rvec, tvec = cv2.solvePnP(pts, px, K, np.zeros(5))
    if not ok:
        raise ValueError("the side camera's pose cannot be found from the taught cup positions")
    Rs = cv2.Rodrigues(rvec)[0]
    return PickCalibration(top, centre, side_R=Rs, side_C=-Rs.T @ tvec.ravel(), side_K=(f, cx, cy))


# --------------------------------------------------------------------------- measuring


def measure_paper(cal: PickCalibration, frame, belt_z: float) -> tuple[np.ndarray, float]:
    """(x, y) mm and the height (mm) of the part in one frame, the paper's way."""
    mask = _largest(part_mask(frame.top))
    xy = cal.top.apply(paper_centre(mask)[None])[0]
    side = _largest(part_mask(frame.side))
    top_row = float(np.flatnonzero(side.any(axis=1))[0])
    return xy, (cal.side_belt_row - top_row) * cal.side_scale


def _top_face(img: np.ndarray) -> np.ndarray:
    """The top face's pixels: the brightest level within the part (Otsu inside the blob)."""
    blob = _largest(part_mask(img)) > 0
    vals = img[blob]
    t, _ = cv2.threshold(vals.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return _largest(((img > t) & blob).astype(np.uint8) * 255)


def measure_improved(cal: PickCalibration, frame, belt_z: float, height_guess: float = 30.0):
    """(x, y) mm of the top face's centre at its own height, and that height (mm)."""
    face = _top_face(frame.top)
    m = cv2.moments(face, binaryImage=True)
    centre_px = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
    contour, _ = cv2.findContours(face, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    outline = max(contour, key=cv2.contourArea)[:, 0, :].astype(float)
    side = _largest(part_mask(frame.side))
    top_row = int(np.flatnonzero(side.any(axis=1))[0])
    cols = np.flatnonzero(side[top_row])
    # the top edge to sub-pixel: where the column's profile crosses half-way, above top_row
    col = frame.side[:, int(np.median(cols))].astype(float)
    lo, hi = np.percentile(col, 5), float(col[top_row + 2])
    level = 0.5 * (lo + hi)
    r = top_row
    while r > 0 and col[r - 1] > level:
        r -= 1
    frac = (col[r] - level) / max(col[r] - col[r - 1], 1e-9) if r > 0 else 0.0
    v = r - frac + 0.5
    u = float(np.median(cols))
    f, cx, cy = cal.side_K
    ray = cal.side_R.T @ np.array([(u - cx) / f, (v - cy) / f, 1.0])
    h = height_guess
    for _ in range(3):  # the far edge's y depends on the height the face is mapped at
        at_h = _at_height(cal, cal.top.apply(outline), belt_z + h, belt_z)
        y_far = float(np.max(at_h[:, 1]))
        s = (y_far - cal.side_C[1]) / ray[1]
        h = float(cal.side_C[2] + s * ray[2] - belt_z)
    xy = _at_height(cal, cal.top.apply(centre_px[None]), belt_z + h, belt_z)[0]
    return xy, h


def _at_height(cal: PickCalibration, belt_xy: np.ndarray, z: float, belt_z: float) -> np.ndarray:
    """Points mapped on the belt's plane, moved along the top camera's rays to the height z."""
    C = cal.camera_centre
    return C[:2] + (np.asarray(belt_xy) - C[:2]) * (C[2] - z) / (C[2] - belt_z)


# --------------------------------------------------------------------------- intercept


@cache
def _scara(name: str, speed_factors=(1.0,) * 4, acceleration_factors=(1.0,) * 4) -> Scara:
    """The arm's catalogue model, its arm joints' limits scaled as the cell measured them."""
    return Scara(name).scaled(speed_factors, acceleration_factors)


def _reach_paper(cell: PickCell, target: np.ndarray, percent: int) -> float:
    d = float(np.linalg.norm(np.asarray(target) - np.asarray(cell.home_mm)))
    return d / (percent / 100.0 * _scara(cell.robot).max_speed_mm_s)


def _move_time(cell: PickCell, target: np.ndarray, percent: int) -> float:
    """The move's time by the arm's model with the cell's measured limits."""
    robot = _scara(cell.robot, cell.speed_factors, cell.acceleration_factors)
    return robot.move(robot.ik(cell.home_mm), robot.ik(target), percent).duration


@dataclass
class PickPlan:
    """What a pipeline decided, and how it got there."""

    command: PickCommand
    frames: int
    height: float
    compute_s: float

    @property
    def target(self) -> np.ndarray:
        return self.command.target


class PaperPick:
    """The paper's pipeline for one part (see the module): frames in, one command out."""

    def __init__(self, cell: PickCell, cal: PickCalibration):
        self.cell, self.cal = cell, cal
        self._t0 = time.perf_counter()
        self._last: tuple[float, np.ndarray] | None = None
        self.frames = 0
        self.plan: PickPlan | None = None

    def on_frame(self, frame: TopFrame) -> PickCommand | None:
        cell, cal = self.cell, self.cal
        self.frames += 1
        mask = part_mask(frame.top)
        u = paper_centre(_largest(mask))[0] / mask.shape[1]
        if touches_border(mask) or not SEARCH_REGION[0] <= u <= SEARCH_REGION[1]:
            self._last = None
            return None
        xy, h = measure_paper(cal, frame, cell.belt_z_mm)
        last, self._last = self._last, (frame.received_at, xy)
        if last is None:
            return None
        t_f = frame.received_at - last[0]
        vx = (xy[0] - last[1][0]) / t_f
        z = cell.belt_z_mm + h - 1.0
        target = np.array([xy[0], xy[1], z])
        for _ in range(20):  # t_r = travel time, by fixed-point iteration
            t_r = _reach_paper(cell, target, PAPER_SPEED_PERCENT)
            target = np.array([xy[0] + vx * t_r, xy[1], z])
        command = PickCommand(target, PAPER_SPEED_PERCENT, frame.received_at, None)
        self.plan = PickPlan(command, self.frames, h, time.perf_counter() - self._t0)
        return command

    def not_seen(self) -> str:
        return "the part was not seen whole in two consecutive frames"


class ImprovedPick:
    """The improved pipeline for one part (see the module): frames in, one command out."""

    def __init__(self, cell: PickCell, cal: PickCalibration):
        self.cell, self.cal = cell, cal
        self._t0 = time.perf_counter()
        self._stamps: list[float] = []
        self._points: list[np.ndarray] = []
        self._heights: list[float] = []
        self._h = 30.0
        self.frames = 0
        self.plan: PickPlan | None = None

    def on_frame(self, frame: TopFrame) -> PickCommand | None:
        cell, cal = self.cell, self.cal
        self.frames += 1
        if touches_border(part_mask(frame.top)):
            return None
        xy, self._h = measure_improved(cal, frame, cell.belt_z_mm, self._h)
        # the camera's stamp on the PC's clock, by the offset the cell measured
        self._stamps.append(frame.exposed_at - cell.camera_clock_offset_s)
        self._points.append(xy)
        self._heights.append(self._h)
        if len(self._stamps) < IMPROVED_FRAMES:
            return None
        t = np.asarray(self._stamps)
        A = np.column_stack([np.ones(len(t)), t - t[-1]])
        sol, *_ = np.linalg.lstsq(A, np.asarray(self._points), rcond=None)
        p_last, v = sol[0], sol[1]
        height = float(np.median(self._heights))
        z = cell.belt_z_mm + height - 1.0
        now = frame.received_at
        earliest = now + 0.05  # the command's way to the controller, with room to spare
        arrive = earliest
        for _ in range(30):  # the earliest arrival: start as soon as allowed, move, meet
            target = np.r_[p_last + v * (arrive - t[-1]), z]
            nxt = earliest + _move_time(cell, target, PAPER_SPEED_PERCENT)
            if abs(nxt - arrive) < 1e-5:
                break
            arrive = nxt
        target = np.r_[p_last + v * (arrive - t[-1]), z]
        start = arrive - _move_time(cell, target, PAPER_SPEED_PERCENT)
        command = PickCommand(target, PAPER_SPEED_PERCENT, now, start)
        self.plan = PickPlan(command, self.frames, height, time.perf_counter() - self._t0)
        return command

    def not_seen(self) -> str:
        return f"the part was not seen whole in {IMPROVED_FRAMES} frames"


#: The pipelines: how each is taught, and how it picks.
PIPELINES = {
    "paper": (teach_paper, PaperPick),
    "improved": (teach_improved, ImprovedPick),
}
