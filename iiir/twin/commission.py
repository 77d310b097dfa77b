"""Commissioning on the twin: the procedures an integrator runs, measured by the twin's sensors.

Each function here makes the raw measurements a real cell would give (probe touches, scans
of a marker carried by the belt, scans of a flat plate, camera images of a target with the
encoders' flange poses, the frames of a commanded motion) from the twin's truth and its
sensors' noise; :func:`iiir.inspect.commission.commission` turns them into the cell
description, knowing nothing of the truth. :func:`truth_cell` is the twin's own truth in
the same layout, marked as truth, for studies that score errors.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from iiir.config import DATASETS_DIR
from iiir.frames import apply_transform, invert_transform, make_transform
from iiir.inspect.cell import Belt, CameraCalibration, Cell, Delays, Provenance
from iiir.inspect.commission import (
    Checkerboard,
    CommissioningData,
    MarkerScan,
    StepResponse,
    TargetView,
    commission,
)
from iiir.kinematics.robot import DEFAULT_CAMERA2FLANGE, Robot
from iiir.parts.library import load_part
from iiir.twin import scene
from iiir.twin.calibration import CalibrationTwin
from iiir.twin.camera import (
    CameraModel,
    Lighting,
    PlateFace,
    checkerboard_texture,
    model2camera,
    render_texture,
)
from iiir.twin.motion import ErrorModel, belt_displacement, quantise
from iiir.twin.scanner import ScannerModel

#: The belt's marker: a matt sphere resting on the belt (mm).
MARKER_RADIUS_MM = 20.0
#: Lateral positions of the marker's passes across the belt (mm from its centre line), the
#: passes at each, and the scanner's rate while the marker crosses its field (Hz).
MARKER_LATERAL_MM, MARKER_PASSES, MARKER_SCAN_HZ = (-90.0, 0.0, 90.0), 32, 2.0
#: The flat reference plate's top above the belt (mm, where parts lie) and its size.
PLATE_HEIGHT_MM, PLATE_SIZE_MM, PLATE_SCANS = 50.0, (280.0, 200.0), 3
TARGET = Checkerboard(columns=9, rows=6, square_mm=8.0)
#: The target's views: camera stand-offs (mm), tilts (deg) and turns about the optical axis.
TARGET_VIEWS = 24
#: The target lies on the stopped belt here (R, mm), within the arm's reach.
TARGET_AT_MM = np.array([0.0, scene.BELT_Y_MM, 0.0])


# --------------------------------------------------------------------------- the truth


def true_robot(name: str = "abb_irb2400") -> Robot:
    """The real arm: its camera where it really sits on the flange."""
    return Robot(name, camera2flange=scene.TRUE_CAMERA2FLANGE)


def true_belt(errors: ErrorModel | None = None) -> Belt:
    """The belt as it really runs: the twin's surface, its direction turned by the tracking
    error, its mean speed off the drive's setting by its bias."""
    e = errors or ErrorModel()
    normal = np.array([0.0, 0.0, 1.0])
    turn = Rotation.from_rotvec(np.radians(e.belt_direction_deg) * normal)
    d = turn.apply(scene.BELT_DIRECTION / np.linalg.norm(scene.BELT_DIRECTION))
    return Belt(
        scene.BELT_ORIGIN_IN_ROBOT.copy(),
        normal,
        d,
        scene.BELT_SPEED_MM_S * (1 + e.belt_speed_bias),
    )


def parts_depth_mm() -> float:
    """Where parts lie: 50 mm above the belt, straight below the scanner (depth in S)."""
    return float(scene.SCANNER_ORIGIN_IN_ROBOT[2] - scene.BELT_ORIGIN_IN_ROBOT[2] - 50.0)


def truth_cell(errors: ErrorModel | None = None, camera: CameraModel | None = None) -> Cell:
    """The twin's truth in the cell's layout, marked as truth (for scoring, never a method's
    input): the true mounting, belt, noise, lens, camera2flange and delays."""
    e = errors or ErrorModel()
    cam = camera or CameraModel()
    scanner = ScannerModel()
    noise = float(scanner.noise_at(np.array([parts_depth_mm()]))[0, 2])
    from iiir.twin.inspection import true_loop_delay

    loop = true_loop_delay(e.latency_s, e.servo_tau_s)
    truth = Provenance("truth", "the twin's own value")
    keys = (
        "scanner2robot",
        "belt.point_in_robot",
        "belt.normal_in_robot",
        "belt.direction_in_robot",
        "belt.speed_mm_s",
        "scanner.noise_mm",
        "camera.intrinsics",
        "camera.camera2flange",
        "delays.loop_s",
        "delays.command_s",
    )
    return Cell(
        scanner2robot=scene.TRUE_SCANNER2ROBOT.copy(),
        belt=true_belt(e),
        noise_mm=noise,
        viewpoints_in_scanner=scanner.camera_centres(),
        robot="abb_irb2400",
        working_range_x_mm=scene.WORKING_RANGE_X_MM,
        name="iiir twin: the truth (for scoring only)",
        camera=CameraCalibration(cam.intrinsics(), scene.TRUE_CAMERA2FLANGE.copy()),
        delays=Delays(loop["total"], loop["dead_time"]),
        provenance=dict.fromkeys(keys, truth),
        truth=True,
    )


# --------------------------------------------------------------------------- the measurements


def _sense(scanner: ScannerModel, points, dirs, rng) -> np.ndarray:
    """The scanner's measurement of surface points along their rays (as ``scan_part`` does):
    dropout, the depth-dependent noise per axis, outliers along the ray."""
    keep = rng.random(len(points)) >= scanner.dropout
    points, dirs = points[keep], dirs[keep]
    points = points + rng.normal(size=points.shape) * scanner.noise_at(points[:, 2])
    out = rng.random(len(points)) < scanner.outlier_fraction
    points[out] += dirs[out] * rng.normal(0.0, scanner.outlier_sigma_mm, (out.sum(), 1))
    return points


def sphere_scan(
    scanner: ScannerModel, centre_in_scanner, radius, rng, dirs: np.ndarray | None = None
) -> np.ndarray:
    """The scanner's points of a sphere (S): its rays' first hits that both cameras see
    (``dirs`` the scanner's ray directions, when already at hand)."""
    dirs = scanner.ray_directions() if dirs is None else dirs
    c = np.asarray(centre_in_scanner, float)
    # only the rays that can meet the sphere
    cos_max = np.cos(np.arcsin(min(radius / np.linalg.norm(c), 1.0)) + 1e-3)
    near = dirs[dirs @ (c / np.linalg.norm(c)) >= cos_max]
    b = near @ c
    disc = b**2 - (c @ c - radius**2)
    hit = disc > 0
    t = b[hit] - np.sqrt(disc[hit])
    d = near[hit]
    p = d * t[:, None]
    n = (p - c) / radius
    keep = np.abs(np.einsum("ij,ij->i", n, d)) >= np.cos(np.radians(scanner.max_incidence_deg))
    for cam in scanner.camera_centres():  # both cameras of the pair must see the point
        keep &= np.einsum("ij,ij->i", n, cam - p) > 0
    return _sense(scanner, p[keep], d[keep], rng)


def marker_scans(seed: int, errors: ErrorModel | None = None) -> tuple[MarkerScan, ...]:
    """The sphere marker carried through the scanner's field: ``MARKER_PASSES`` passes at
    each lateral position, one scan every 1 / ``MARKER_SCAN_HZ`` s while it is in view,
    each stamped by the scanner's clock."""
    e = errors or ErrorModel()
    scanner = ScannerModel()
    dirs = scanner.ray_directions()
    belt = true_belt(e)
    s2r = scene.TRUE_SCANNER2ROBOT
    r2s = invert_transform(s2r)
    half = scanner.fov_tan[0] * (scene.SCANNER_ORIGIN_IN_ROBOT[2] - MARKER_RADIUS_MM) * 0.9
    out = []
    k = 0
    for lateral in MARKER_LATERAL_MM:
        for _ in range(MARKER_PASSES):
            rng = np.random.default_rng([seed, 101, k])
            start = scene.SCANNER_ORIGIN_IN_ROBOT[0] - half
            times = np.arange(0.0, 2 * half / belt.speed_mm_s, 1.0 / MARKER_SCAN_HZ)
            s = belt_displacement(times, scene.BELT_SPEED_MM_S, e, rng)
            side = np.cross(belt.normal_in_robot, belt.direction_in_robot)
            for t, si in zip(times, s, strict=True):
                c_r = (
                    np.array([start, belt.point_in_robot[1], belt.point_in_robot[2]])
                    + lateral * side
                    + MARKER_RADIUS_MM * belt.normal_in_robot
                    + si * belt.direction_in_robot
                )
                pts = sphere_scan(scanner, apply_transform(r2s, c_r), MARKER_RADIUS_MM, rng, dirs)
                stamp = float(t + rng.normal(0.0, 0.0005))
                out.append(MarkerScan(k, stamp, pts))
            k += 1
    return tuple(out)


def plate_scans(seed: int) -> tuple[np.ndarray, ...]:
    """Scans of a flat plate lying on the belt below the scanner, its top where parts lie."""
    scanner = ScannerModel()
    r2s = invert_transform(scene.TRUE_SCANNER2ROBOT)
    top = scene.BELT_ORIGIN_IN_ROBOT[2] + PLATE_HEIGHT_MM
    # the plate's plane in S: n . x = h
    n_s = r2s[:3, :3] @ np.array([0.0, 0.0, 1.0])
    p0 = apply_transform(r2s, np.array([*scene.SCANNER_ORIGIN_IN_ROBOT[:2], top]))
    h = n_s @ p0
    dirs = scanner.ray_directions()
    t = h / (dirs @ n_s)
    p = dirs * t[:, None]
    local = apply_transform(scene.TRUE_SCANNER2ROBOT, p)[:, :2] - scene.SCANNER_ORIGIN_IN_ROBOT[:2]
    on = (np.abs(local[:, 0]) <= PLATE_SIZE_MM[0] / 2) & (
        np.abs(local[:, 1]) <= PLATE_SIZE_MM[1] / 2
    )
    return tuple(
        _sense(scanner, p[on], dirs[on], np.random.default_rng([seed, 202, k]))
        for k in range(PLATE_SCANS)
    )


def _look_at(eye, target, roll_deg: float) -> np.ndarray:
    """camera2robot: at ``eye`` looking at ``target`` (Z the optical axis), turned about it."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    R = np.column_stack([x, y, z]) @ Rotation.from_euler("z", roll_deg, degrees=True).as_matrix()
    return make_transform(R, eye)


def target_views(seed: int, errors: ErrorModel | None = None) -> tuple[TargetView, ...]:
    """The camera's images of the checkerboard on the stopped belt from ``TARGET_VIEWS``
    poses, and the flange's pose at each as the encoders give it (the arm's nominal model):
    the arm is sent by the nominal model and camera tool, and really moves with its joint
    offsets and its camera where it really sits."""
    e = errors or ErrorModel()
    rng = np.random.default_rng([seed, 303])
    camera = CameraModel()
    nominal = Robot("abb_irb2400", camera2flange=DEFAULT_CAMERA2FLANGE)
    real = true_robot()
    texture, origin = checkerboard_texture(TARGET.columns, TARGET.rows, TARGET.square_mm)
    centre = np.array([TARGET.columns - 1, TARGET.rows - 1, 0.0]) * TARGET.square_mm / 2
    # the target: flat on the belt, its x along the belt, slightly turned as it was laid down
    lay = Rotation.from_euler("z", 3.0, degrees=True).as_matrix()
    target2robot = make_transform(
        lay, TARGET_AT_MM + np.array([0.0, 0.0, scene.BELT_ORIGIN_IN_ROBOT[2]])
    )
    target2robot[:3, 3] -= lay @ centre
    aim = apply_transform(target2robot, centre)
    offsets = np.radians(e.joint_offset_deg) * rng.normal(size=real.dof)
    out = []
    for k in range(TARGET_VIEWS):
        tilt = np.radians(rng.uniform(10.0, 35.0))
        azim = rng.uniform(0.0, 2 * np.pi)
        dist = rng.uniform(200.0, 270.0)
        eye = aim + dist * np.array(
            [np.sin(tilt) * np.cos(azim), np.sin(tilt) * np.sin(azim), np.cos(tilt)]
        )
        # the target anywhere in the image, so that the lens's edges are seen too
        looking = aim + rng.uniform(-22.0, 22.0, 3) * [1.0, 0.8, 0.0]
        cmd = _look_at(eye, looking, rng.uniform(-25.0, 25.0))
        # the flange's camera looks down: the image's y against the target's y
        cmd = cmd @ make_transform(Rotation.from_euler("z", 180.0, degrees=True), np.zeros(3))
        sol = nominal.ik(cmd[None], "camera", seed=k)
        if not sol.success[0]:
            continue
        q = sol.joints[0]
        camera2robot = real.fk(q + offsets, "camera")[0]
        t2c = model2camera(camera2robot, target2robot)
        img = render_texture(camera, texture, origin, t2c, rng)
        reading = quantise(q, e.encoder_counts)
        out.append(TargetView(img, nominal.fk(reading, "flange")[0], reading))
    return tuple(out)


@dataclass
class _StillCell:
    """The inspection twin's cell over a part that does not move: what its link needs."""

    part2robot_T: np.ndarray
    robot: Robot
    face: PlateFace
    seed: int
    _truth: object
    _image_rng: np.random.Generator

    def part2robot(self, t: float) -> np.ndarray:
        return self.part2robot_T


def step_response(seed: int, errors: ErrorModel | None = None) -> StepResponse:
    """The camera held over the plate's mark on the stopped belt, commanded through three
    doublets of 0.5 mm along its x (0.15 s each half), the 60 Hz frames around the mark."""
    from iiir.twin.inspection import RATE_HZ, _Link, _Truth

    e = errors or ErrorModel()
    plate = load_part("plate")
    camera = CameraModel(standoff_mm=plate.standoff_mm)
    nominal = Robot("abb_irb2400", camera2flange=DEFAULT_CAMERA2FLANGE)
    real = true_robot()
    model2robot = make_transform(
        np.eye(3), TARGET_AT_MM + [0.0, 0.0, scene.BELT_ORIGIN_IN_ROBOT[2]]
    )
    model2robot = model2robot @ plate.stable_poses()[0].model2rest
    target = apply_transform(model2robot, plate.target_in_model)
    normal = model2robot[:3, :3] @ plate.normal_in_model
    x_axis = model2robot[:3, :3] @ plate.image_x_in_model
    z = -normal
    y = np.cross(z, x_axis)
    cam0 = make_transform(
        np.column_stack([np.cross(y, z), y, z]), target + plate.standoff_mm * normal
    )
    rng = np.random.default_rng([seed, 404])
    offsets = np.radians(e.joint_offset_deg) * rng.normal(size=real.dof)
    truth = _Truth(
        scanner2robot=scene.TRUE_SCANNER2ROBOT,
        model2belt=np.eye(4),
        belt0=np.eye(4),
        direction=np.array([1.0, 0.0, 0.0]),
        belt_grid=np.array([0.0, 1.0]),
        belt_s=np.zeros(2),
        joint_offsets=offsets,
        errors=e,
        camera=camera,
        lighting=Lighting(),
    )
    cell = _StillCell(model2robot, real, PlateFace.from_part(plate), seed, truth, rng)
    times = np.arange(0.0, 2.4, 1.0 / RATE_HZ)
    offset = np.zeros(len(times))
    n_half = int(round(0.15 * RATE_HZ))
    for k0 in (int(0.3 * RATE_HZ), int(1.0 * RATE_HZ), int(1.7 * RATE_HZ)):
        offset[k0 : k0 + n_half] = 0.5
        offset[k0 + n_half : k0 + 2 * n_half] = -0.5
    q0 = nominal.ik(cam0[None], "camera").joints[0]
    Jinv = np.linalg.inv(nominal.jacobian(q0[None], "camera")[0])
    twist = np.zeros((len(times), 6))
    twist[:, :3] = np.outer(offset, cam0[:3, 0])
    joints = q0 + twist @ Jinv.T
    link = _Link(cell)
    link.start(times, joints, [])
    roi = 176
    origin = (camera.width // 2 - roi // 2, camera.height // 2 - roi // 2)
    link.set_roi(origin, (roi, roi))
    t_f, frames, origins = [], [], []
    while (tick := link.advance()) is not None:
        for f in tick.frames:
            t_f.append(f.t)
            frames.append(f.image)
            origins.append(tuple(int(v) for v in f.origin_px))
    return StepResponse(
        times,
        offset,
        np.asarray(t_f),
        tuple(frames),
        tuple(origins),
        plate.standoff_mm,
        1.0 / RATE_HZ,
        camera.exposure_s,
    )


def commissioning_data(seed: int, errors: ErrorModel | None = None) -> CommissioningData:
    """Every procedure's measurements on the twin for one commissioning (seeded)."""
    e = errors or ErrorModel()
    cal = CalibrationTwin(scanner2robot=scene.TRUE_SCANNER2ROBOT)
    p, q, _ = cal.simulate(100, seed=seed * 7 + 1)
    return CommissioningData(
        calibration_pairs=(p, q),
        marker_scans=marker_scans(seed, e),
        marker_radius_mm=MARKER_RADIUS_MM,
        plate_scans=plate_scans(seed),
        target=TARGET,
        target_views=target_views(seed, e),
        step=step_response(seed, e),
        image_size_px=(CameraModel().width, CameraModel().height),
        robot="abb_irb2400",
        working_range_x_mm=scene.WORKING_RANGE_X_MM,
        viewpoints_in_scanner=ScannerModel().camera_centres(),
        name=f"iiir twin, commissioned (seed {seed})",
    )


def commission_twin(seed: int = 0, errors: ErrorModel | None = None) -> Cell:
    """The twin's cell as commissioning measures it (see the module)."""
    return commission(commissioning_data(seed, errors))


#: The commissioned description the twin's studies and commands use (``iiir commission
#: --twin inspection --seed 0``), bundled so that it is measured once, as a cell is.
COMMISSIONED_CELL = DATASETS_DIR / "cells" / "inspection_seed0.json"


@lru_cache(maxsize=1)
def commissioned_cell() -> Cell:
    """The bundled commissioned cell (:data:`COMMISSIONED_CELL`)."""
    return Cell.load(COMMISSIONED_CELL)
