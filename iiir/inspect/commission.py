"""Commissioning the inspection cell: every value a method uses, measured by a procedure.

A real cell learns its own geometry and timing by the procedures an integrator runs;
this module runs them on the measurements (:class:`CommissioningData`), wherever they
came from (the twin's :mod:`iiir.twin.commission`, or a real cell's), and writes the
cell description with each value's provenance and standard uncertainty:

- **scanner2robot**: the probe touches of Section 2 (Eqs. (1)-(5)), the noise-weighted
  rigid fit and its analytic covariance;
- **the belt**: a sphere marker carried by the belt through the scanner's field in
  several passes and lateral positions, its centre fitted in every timestamped scan:
  the plane from the centres, the direction and speed from each pass's straight line;
- **the scanner's noise**: scans of a flat reference plate where parts lie;
- **the camera's intrinsics and distortion**: ``cv2.calibrateCamera`` on the camera's
  images of a checkerboard target in many poses;
- **camera2flange**: ``cv2.calibrateHandEye`` (all five methods) on the target's pose
  in each image and the flange's pose from the encoders, then one joint refinement of
  intrinsics, hand-eye and the target's pose in the base (``scipy.optimize.least_squares``
  on every corner's reprojection);
- **the delays**: commanded doublets of the camera over a still mark, the mark followed
  in the 60 Hz frames, and a first-order lag with dead time fitted to it (the controller's
  interpolation between setpoints and the frames' exposure in the model).

Every procedure refuses data it cannot use with one line naming the problem (too few
target views, a marker never seen, a response cut short).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation
from scipy.stats import median_abs_deviation

from iiir.frames import apply_transform, invert_transform, make_transform
from iiir.inspect.calibration import calibrate
from iiir.inspect.cell import (
    Belt,
    CameraCalibration,
    Cell,
    Delays,
    Intrinsics,
    Provenance,
    rigid_near,
)
from iiir.inspect.measure import measure_centre
from iiir.inspect.servo import identify_delay, step_response

#: The least views of the target a camera calibration takes (OpenCV needs several well
#: spread views to pin the distortion down).
MIN_TARGET_VIEWS = 6
#: The least timestamped scans of the marker in one pass.
MIN_MARKER_SCANS = 5
HAND_EYE_METHODS = {
    "Tsai": cv2.CALIB_HAND_EYE_TSAI,
    "Park": cv2.CALIB_HAND_EYE_PARK,
    "Horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "Andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "Daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


# --------------------------------------------------------------------------- the measurements


@dataclass(frozen=True)
class MarkerScan:
    """One timestamped scan of the belt's sphere marker (the scanner's clock, s; points in S)."""

    pass_index: int
    t: float
    points_in_scanner: np.ndarray


@dataclass(frozen=True)
class Checkerboard:
    """A printed checkerboard target: its inner corners (columns, rows) and square (mm)."""

    columns: int = 9
    rows: int = 6
    square_mm: float = 15.0

    def corners_mm(self) -> np.ndarray:
        """(rows * columns, 3) the inner corners in the target's own frame (z = 0), row by row
        as OpenCV finds them."""
        u, v = np.meshgrid(np.arange(self.columns), np.arange(self.rows))
        return np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)]) * self.square_mm


@dataclass(frozen=True)
class TargetView:
    """One image of the target and the flange's pose when it was taken (from the encoders),
    and the encoders' joint readings themselves."""

    image: np.ndarray
    flange2robot: np.ndarray
    joints: np.ndarray | None = None


@dataclass(frozen=True)
class StepResponse:
    """A commanded camera motion over a still mark, and the frames that saw it: the commanded
    offset along the camera's x (mm) on the controller's grid, each frame's time stamp and
    image (a region of interest from ``origin_px``)."""

    command_times_s: np.ndarray
    command_mm: np.ndarray
    frame_times_s: np.ndarray
    frames: tuple[np.ndarray, ...]
    origins_px: tuple[tuple[int, int], ...]
    standoff_mm: float
    tick_s: float = 1.0 / 60.0  # the controller's period
    exposure_s: float = 0.002  # the camera's exposure: a frame averages the motion over it


@dataclass(frozen=True)
class CommissioningData:
    """All that the procedures measured in one commissioning, and what the integrator set."""

    calibration_pairs: tuple[np.ndarray, np.ndarray]  # (p_in_robot, q_in_scanner)
    marker_scans: tuple[MarkerScan, ...]
    marker_radius_mm: float
    plate_scans: tuple[np.ndarray, ...]  # points in S of a flat plate where parts lie
    target: Checkerboard
    target_views: tuple[TargetView, ...]
    step: StepResponse
    image_size_px: tuple[int, int]
    # the integrator's inputs: the robot, the box working range, the scanner's datasheet
    robot: str
    working_range_x_mm: tuple[float, float]
    viewpoints_in_scanner: np.ndarray
    name: str = "commissioned cell"
    #: the arm's joint zero accuracy (deg, its datasheet's): how far the flange poses the
    #: encoders give may sit from the real ones, the same for every view
    joint_accuracy_deg: float = 0.01
    extra: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- the procedures


def fit_scanner2robot(p_in_robot: np.ndarray, q_in_scanner: np.ndarray):
    """Section 2's calibration (Eqs. (1)-(5)) by the noise-weighted rigid fit; its provenance
    gives the RMS position error its covariance implies over the calibrated volume."""
    cal = calibrate(p_in_robot, q_in_scanner, "weighted", n_boot=0, folds=0)
    std = cal.predicted_error_mm.get("rms") if cal.predicted_error_mm else None
    prov = Provenance(
        "measured",
        "probe touches, noise-weighted rigid fit (Eqs. (1)-(5)); std: RMS position error",
        cal.n,
        None if std is None else float(std),
    )
    return cal, prov


def fit_sphere(points: np.ndarray, radius_mm: float, viewpoint: np.ndarray) -> np.ndarray:
    """The centre of a sphere of known radius from points of its visible cap: least squares
    on the points' distances from the centre, robust (soft L1) first, then plain least
    squares on the points within 3 robust std of the sphere (an outlier along a grazing ray
    lies outside the sphere, all on one side, and would lean a robust fit's centre)."""
    pts = np.asarray(points, float)
    if len(pts) < 10:
        raise ValueError(f"too few points on the marker ({len(pts)}) to fit its centre")
    c0 = np.median(pts, axis=0)
    away = c0 - np.asarray(viewpoint, float)
    c0 = c0 + radius_mm * 0.5 * away / np.linalg.norm(away)

    def res(c, p):
        return np.linalg.norm(p - c, axis=1) - radius_mm

    def jac(c, p):
        d = c - p
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    c = least_squares(res, c0, jac, loss="soft_l1", f_scale=1.0, args=(pts,)).x
    r = res(c, pts)
    keep = np.abs(r - np.median(r)) <= 3 * robust_std(r)
    if keep.sum() >= 10:
        c = least_squares(res, c, jac, method="lm", args=(pts[keep],)).x
    return c


def robust_std(x: np.ndarray) -> float:
    """The standard deviation that the median absolute deviation implies (Gaussian)."""
    return float(median_abs_deviation(np.asarray(x, float), scale="normal"))


#: A scan of the marker counts for the belt only where it holds at least this share of its
#: pass's median point count: one fewer is the cap cut by the field's edge, whose centre
#: leans towards what is left of it.
MIN_CAP_SHARE = 0.9


def fit_belt(
    scans: tuple[MarkerScan, ...],
    scanner2robot: np.ndarray,
    radius_mm: float,
    viewpoint_in_scanner: np.ndarray,
    rotation_std_deg: float = 0.0,
) -> tuple[Belt, dict[str, Provenance]]:
    """The belt from its marker: the centre of the sphere in each scan carried into R; the
    plane through all centres (the belt's surface a radius below), each pass's straight line
    c(t) = c0 + v t, the direction the mean of the passes' velocities and the speed its
    length. Uncertainties from the passes' scatter (the belt's speed fluctuates from pass to
    pass), the direction's also from the calibration's rotation."""
    seen: dict[int, list[MarkerScan]] = {}
    for s in scans:
        if len(s.points_in_scanner) >= 10:
            seen.setdefault(s.pass_index, []).append(s)
    passes: dict[int, list[tuple[float, np.ndarray]]] = {}
    for k, v in seen.items():
        full = np.median([len(s.points_in_scanner) for s in v])
        for s in v:
            if len(s.points_in_scanner) >= MIN_CAP_SHARE * full:
                c = fit_sphere(s.points_in_scanner, radius_mm, viewpoint_in_scanner)
                passes.setdefault(k, []).append((s.t, c))
    if not passes:
        raise ValueError("the belt's marker was never seen by the scanner")
    short = [k for k, v in passes.items() if len(v) < MIN_MARKER_SCANS]
    if len(passes) - len(short) < 2:
        raise ValueError(
            f"the marker was seen in {len(passes) - len(short)} passes of at least "
            f"{MIN_MARKER_SCANS} scans; the belt needs at least 2"
        )
    centres_s = np.array([c for k, v in passes.items() if k not in short for _, c in v])
    s2r = rigid_near(scanner2robot, apply_transform(scanner2robot, centres_s.mean(axis=0)))
    velocities, all_centres = [], []
    for k, v in sorted(passes.items()):
        if k in short:
            continue
        t = np.array([x for x, _ in v])
        c = apply_transform(s2r, np.array([y for _, y in v]))
        A = np.column_stack([np.ones_like(t), t - t.mean()])
        coef, *_ = np.linalg.lstsq(A, c, rcond=None)
        velocities.append(coef[1])
        all_centres.append(c)
    V = np.array(velocities)
    C = np.vstack(all_centres)
    mean = C.mean(axis=0)
    _, sv, vt = np.linalg.svd(C - mean)
    normal = vt[2] if vt[2, 2] > 0 else -vt[2]
    v = V.mean(axis=0)
    v -= (v @ normal) * normal
    speed = float(np.linalg.norm(v))
    direction = v / speed
    along = V @ direction
    n = len(V)
    speed_std = float(along.std(ddof=1) / np.sqrt(n))
    across = np.degrees(np.arctan2(V @ np.cross(normal, direction), along))
    dir_std = float(np.hypot(across.std(ddof=1) / np.sqrt(n), rotation_std_deg))
    resid = (C - mean) @ normal
    tilt_std = float(np.degrees(resid.std(ddof=3) / np.sqrt(np.sum(sv[:2] ** 2) / len(C))))
    # the belt's point: below the scanner's optical centre, on the surface a radius under
    # the centres' plane
    surface = mean - radius_mm * normal
    above = s2r[:3, 3]
    point = above - ((above - surface) @ normal) * normal
    scans_used = len(C)
    proc = f"sphere marker (radius {radius_mm:g} mm) on the belt, {n} passes, {scans_used} scans"
    prov = {
        "belt.point_in_robot": Provenance(
            "measured",
            proc + "; below the scanner, a radius under the centres' plane; std: height",
            scans_used,
            float(resid.std(ddof=3) / np.sqrt(scans_used)),
        ),
        "belt.normal_in_robot": Provenance(
            "measured", proc + "; plane through the centres; std: tilt (deg)", scans_used, tilt_std
        ),
        "belt.direction_in_robot": Provenance(
            "measured", proc + "; mean of the passes' velocities; std: deg", n, dir_std
        ),
        "belt.speed_mm_s": Provenance(
            "measured", proc + "; each pass's straight line in time; std: mm/s", n, speed_std
        ),
    }
    return Belt(point, normal, direction, speed), prov


def fit_scanner_noise(plate_scans: tuple[np.ndarray, ...]) -> tuple[float, Provenance]:
    """The scanner's noise along its viewing axis where parts lie: a plane fitted to each
    scan of the flat plate, the robust std (MAD) of the residuals along the viewing axis."""
    if not plate_scans:
        raise ValueError("no scans of the flat reference plate")
    res = []
    for pts in plate_scans:
        pts = np.asarray(pts, float)
        if len(pts) < 100:
            raise ValueError(f"a plate scan holds {len(pts)} points; at least 100 are needed")
        A = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
        for _ in range(2):  # a robust plane z = a x + b y + c in S: refit without outliers
            coef, *_ = np.linalg.lstsq(A, pts[:, 2], rcond=None)
            r = pts[:, 2] - A @ coef
            keep = np.abs(r - np.median(r)) < 5 * robust_std(r)
            A, pts = A[keep], pts[keep]
        res.append(pts[:, 2] - A @ coef)
    r = np.concatenate(res)
    sigma = robust_std(r)
    n = len(r)
    prov = Provenance(
        "measured",
        f"{len(plate_scans)} scans of a flat plate where parts lie; robust residual std "
        "along the viewing axis",
        n,
        float(sigma * 1.17 / np.sqrt(2 * n)),  # the MAD's standard error
    )
    return sigma, prov


def find_corners(image: np.ndarray, target: Checkerboard) -> np.ndarray | None:
    """(rows * columns, 2) the target's inner corners to sub-pixel, or None where not found."""
    size = (target.columns, target.rows)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, corners = cv2.findChessboardCorners(image, size, flags=flags)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    corners = cv2.cornerSubPix(image, corners, (5, 5), (-1, -1), crit)
    return corners.reshape(-1, 2).astype(np.float64)


#: The distortion the camera calibration fits: the radial k1 alone. A long lens's higher terms
#: move a corner pixel by hundredths of a pixel, which no target fills the frame enough to
#: pin down; fitted, they trade against k1 and the principal point.
CALIBRATION_FLAGS = cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
DISTORTION_TERMS = 1
#: The next richer model (k1 and k2), whose change to the lens counts in its uncertainty.
RICHER_FLAGS = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST


def calibrate_intrinsics(views: tuple[TargetView, ...], target: Checkerboard, size_px):
    """``cv2.calibrateCameraExtended`` on every view the target was found in. Returns the
    intrinsics, each used view's index and pose (rvec, tvec), the corners, the RMS
    reprojection error and the intrinsics' std (fx, fy, cx, cy, k1, k2, p1, p2; the first
    four with the lens model's own uncertainty in quadrature)."""
    found = [(k, find_corners(v.image, target)) for k, v in enumerate(views)]
    used = [(k, c) for k, c in found if c is not None]
    if len(used) < MIN_TARGET_VIEWS:
        raise ValueError(
            f"the target was found in {len(used)} of {len(views)} views; a camera "
            f"calibration needs at least {MIN_TARGET_VIEWS}"
        )
    obj = target.corners_mm().astype(np.float32)
    img = [c.reshape(-1, 1, 2).astype(np.float32) for _, c in used]
    rms, K, dist, rv, tv, std_i, _, _ = cv2.calibrateCameraExtended(
        [obj] * len(img), img, tuple(size_px), None, None, flags=CALIBRATION_FLAGS
    )
    # the lens model's own uncertainty: how far the next richer model (k1 and k2) moves fx,
    # fy, cx and cy, in quadrature with the fit's formal std
    _, K2, *_ = cv2.calibrateCamera(
        [obj] * len(img), img, tuple(size_px), None, None, flags=RICHER_FLAGS
    )
    std_i = np.ravel(std_i).astype(float).copy()
    model = np.abs(
        np.array([K2[0, 0] - K[0, 0], K2[1, 1] - K[1, 1], K2[0, 2] - K[0, 2], K2[1, 2] - K[1, 2]])
    )
    std_i[:4] = np.hypot(std_i[:4], model)
    d = dist.ravel()
    intr = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], tuple(float(x) for x in d[:5]), *size_px)
    return intr, used, [(r.ravel(), t.ravel()) for r, t in zip(rv, tv, strict=True)], rms, std_i


def _pose(rvec, tvec) -> np.ndarray:
    return make_transform(cv2.Rodrigues(np.asarray(rvec, float))[0], np.asarray(tvec).ravel())


def hand_eye(flange2robot: list[np.ndarray], target2camera: list[np.ndarray]):
    """camera2flange by each of OpenCV's five ``calibrateHandEye`` methods."""
    Rg = [T[:3, :3] for T in flange2robot]
    tg = [T[:3, 3] for T in flange2robot]
    Rt = [T[:3, :3] for T in target2camera]
    tt = [T[:3, 3] for T in target2camera]
    out = {}
    for name, m in HAND_EYE_METHODS.items():
        R, t = cv2.calibrateHandEye(Rg, tg, Rt, tt, method=m)
        out[name] = make_transform(R, t.ravel())
    return out


def target_in_robot(flange2robot, camera2flange, target2camera) -> np.ndarray:
    """(N, 4, 4) the target's pose in R from each view: base <- flange <- camera <- target."""
    return np.array(
        [F @ camera2flange @ T for F, T in zip(flange2robot, target2camera, strict=True)]
    )


def spread_mm(target2robot: np.ndarray, point_in_target=None) -> dict[str, float]:
    """How consistently the views place a point of the target (default its origin) in R:
    the mean and the worst distance from the mean of the views' positions (mm)."""
    p = np.zeros(3) if point_in_target is None else np.asarray(point_in_target, float)
    pos = np.array([T[:3, :3] @ p + T[:3, 3] for T in target2robot])
    d = np.linalg.norm(pos - pos.mean(axis=0), axis=1)
    return {"mean": float(d.mean()), "worst": float(d.max())}


def _vec(T: np.ndarray) -> np.ndarray:
    return np.r_[Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]]


def _mat(x: np.ndarray) -> np.ndarray:
    return make_transform(Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6])


def refine_jointly(
    corners: list[np.ndarray],
    flange2robot: list[np.ndarray],
    obj_mm: np.ndarray,
    intr: Intrinsics,
    camera2flange: np.ndarray,
    target2robot: np.ndarray,
    ndist: int = 1,
    intrinsics: bool = True,
):
    """One least-squares fit of camera2flange and the target's pose in R (and, with
    ``intrinsics``, fx, fy, cx, cy and ``ndist`` distortion coefficients) to every corner of
    every view, through the flange poses. Returns the refined intrinsics, camera2flange,
    target2robot, the RMS reprojection error (px), each view's RMS and the parameters'
    std (from the fit's Jacobian and residual)."""
    size = (intr.width, intr.height)
    d_all = np.asarray(intr.dist if intr.dist else np.zeros(5), float)
    d0 = d_all[:ndist]
    lens0 = np.r_[intr.fx, intr.fy, intr.cx, intr.cy, d0]
    pose0 = np.r_[_vec(camera2flange), _vec(target2robot)]
    x0 = np.r_[lens0, pose0] if intrinsics else pose0
    obs = np.vstack(corners)
    k = 4 + ndist

    def parts(x):
        lens = x[:k] if intrinsics else lens0
        pose = x[k:] if intrinsics else x
        return lens, pose

    def project(x):
        lens, pose = parts(x)
        K = np.array([[lens[0], 0, lens[2]], [0, lens[1], lens[3]], [0, 0, 1.0]])
        dist = np.r_[lens[4:k], d_all[ndist:]] if intrinsics else d_all
        c2f, t2r = _mat(pose[:6]), _mat(pose[6:12])
        out = []
        for F in flange2robot:
            t2c = invert_transform(F @ c2f) @ t2r
            rv = cv2.Rodrigues(t2c[:3, :3])[0]
            px, _ = cv2.projectPoints(obj_mm, rv, t2c[:3, 3], K, dist)
            out.append(px.reshape(-1, 2))
        return np.vstack(out)

    def res(x):
        return (project(x) - obs).ravel()

    fit = least_squares(res, x0, method="lm", x_scale="jac")
    r = fit.fun.reshape(-1, 2)
    dof = max(len(fit.fun) - len(x0), 1)
    s2 = float(np.sum(fit.fun**2) / dof)
    try:
        std = np.sqrt(np.clip(np.diag(s2 * np.linalg.inv(fit.jac.T @ fit.jac)), 0.0, None))
    except np.linalg.LinAlgError:
        std = np.full(len(x0), np.nan)
    lens, pose = parts(fit.x)
    lens_std = std[:k] if intrinsics else np.full(k, np.nan)
    pose_std = std[k:] if intrinsics else std
    dist = tuple(float(v) for v in np.r_[lens[4:k], d_all[ndist:]])
    refined = Intrinsics(*(float(v) for v in lens[:4]), dist, *size)
    per_view = np.sqrt(np.mean(np.sum(r**2, axis=1).reshape(len(corners), -1), axis=1))
    return {
        "intrinsics": refined,
        "camera2flange": _mat(pose[:6]),
        "target2robot": _mat(pose[6:12]),
        "rms_px": float(np.sqrt(np.mean(np.sum(r**2, axis=1)))),
        "per_view_px": per_view,
        "intrinsics_std": lens_std,
        # camera2flange's uncertainty: the translation's (mm) and the rotation's (deg)
        "camera2flange_std": {
            "rotation_deg": float(np.degrees(np.linalg.norm(pose_std[:3]))),
            "translation_mm": float(np.linalg.norm(pose_std[3:6])),
        },
    }


def _arm_draws(views, used, robot: str, accuracy_deg: float, draws: int, seed: int = 1):
    """The flange poses again with the arm's joints off by its accuracy (one draw of zero
    offsets for every view at once), ``draws`` times: (draws, views, 4, 4)."""
    from iiir.kinematics.robot import Robot

    arm = Robot(robot)
    q = np.array([views[k].joints for k, _ in used])
    rng = np.random.default_rng(seed)
    offsets = np.radians(accuracy_deg) * rng.normal(size=(draws, 1, arm.dof))
    flat = (q[None] + offsets).reshape(-1, arm.dof)
    return arm.fk(flat, "flange").reshape(draws, len(q), 4, 4)


def calibrate_camera_and_hand(
    views: tuple[TargetView, ...],
    target: Checkerboard,
    size_px,
    bootstrap: int = 60,
    robot: str | None = None,
    joint_accuracy_deg: float = 0.0,
) -> dict[str, Any]:
    """The camera calibration, the five hand-eye methods, and the refinement (camera2flange
    and the target's pose on every corner through the flange poses, the lens held) started
    from the method whose target poses agree best. camera2flange is the method's whose views
    place the target most consistently in R (the least spread); its uncertainty the bootstrap
    over the views."""
    intr, used, poses, rms, std_i = calibrate_intrinsics(views, target, size_px)
    flanges = [views[k].flange2robot for k, _ in used]
    t2c = [_pose(r, t) for r, t in poses]
    methods = hand_eye(flanges, t2c)
    spreads = {m: spread_mm(target_in_robot(flanges, X, t2c)) for m, X in methods.items()}
    best = min(spreads, key=lambda m: spreads[m]["mean"])
    t2r0 = target_in_robot(flanges, methods[best], t2c)
    T0 = make_transform(
        Rotation.from_matrix(t2r0[:, :3, :3]).mean().as_matrix(), t2r0[:, :3, 3].mean(axis=0)
    )
    obj = target.corners_mm()
    # the lens from the views' own poses (calibrateCamera); the encoders' pose errors would
    # bend it to fit them if it were refined through the flange poses too
    ref = refine_jointly(
        [c for _, c in used], flanges, obj, intr, methods[best], T0, DISTORTION_TERMS, False
    )
    # the refinement is scored beside the methods, but not chosen: it fits the flange poses
    # as absolute poses, so a constant error of the arm's joints (its zero offsets) biases
    # it, where the five methods' relative motions cancel much of it
    spreads["refined"] = spread_mm(target_in_robot(flanges, ref["camera2flange"], t2c))
    candidates = dict(methods)
    chosen = best
    # the bootstrap over the views: how far another draw of them moves camera2flange
    rng = np.random.default_rng(0)
    X0 = methods[best]
    dt, dr = [], []
    for _ in range(bootstrap):
        pick = rng.integers(0, len(flanges), len(flanges))
        if len(set(pick.tolist())) < 3:
            continue
        X = hand_eye([flanges[i] for i in pick], [t2c[i] for i in pick])[best]
        dt.append(np.linalg.norm(X[:3, 3] - X0[:3, 3]))
        dr.append(np.degrees(Rotation.from_matrix(X[:3, :3] @ X0[:3, :3].T).magnitude()))
    # and how far the arm's own joint accuracy moves it (the flange poses drawn again)
    at, ar = [0.0], [0.0]
    if robot is not None and joint_accuracy_deg > 0 and all(v.joints is not None for v in views):
        at, ar = [], []
        for F in _arm_draws(views, used, robot, joint_accuracy_deg, 40):
            X = hand_eye(list(F), t2c)[best]
            at.append(np.linalg.norm(X[:3, 3] - X0[:3, 3]))
            ar.append(np.degrees(Rotation.from_matrix(X[:3, :3] @ X0[:3, :3].T).magnitude()))
    c2f_std = {
        "translation_mm": float(
            np.hypot(np.sqrt(np.mean(np.square(dt))), np.sqrt(np.mean(np.square(at))))
        ),
        "rotation_deg": float(
            np.hypot(np.sqrt(np.mean(np.square(dr))), np.sqrt(np.mean(np.square(ar))))
        ),
    }
    return {
        "opencv": {"intrinsics": intr, "rms_px": float(rms), "std": np.ravel(std_i)[:8]},
        "hand_eye": methods,
        "hand_eye_spread_mm": spreads,
        "start": best,
        "refined": ref,
        "chosen": chosen,
        "camera2flange": candidates[chosen],
        "camera2flange_std": c2f_std,
        "used": [k for k, _ in used],
        "target2camera": t2c,
        "flange2robot": flanges,
    }


def _fit_delay(step: StepResponse, t: np.ndarray, x: np.ndarray, L0: float, T0: float):
    """The dead time and lag by least squares on every frame, from the grid's best (L0, T0):
    the model of :func:`iiir.inspect.servo.identify_delay` (the gain and a quadratic drift
    beside L and T). Returns L, T and their covariance (the fit's Jacobian and residual)."""
    du = np.diff(np.r_[0.0, step.command_mm])
    k = np.flatnonzero(du)
    tc = step.command_times_s[k]
    tm = t - t.mean()
    drift = np.column_stack([np.ones_like(t), tm, tm**2])

    def model(p):
        resp = step_response(t[:, None] - tc[None, :] - p[0], p[1], step.tick_s, step.exposure_s)
        return drift @ p[2:5] - p[5] * (resp @ du[k])

    resp0 = step_response(t[:, None] - tc[None, :] - L0, T0, step.tick_s, step.exposure_s) @ du[k]
    lin, *_ = np.linalg.lstsq(np.column_stack([drift, -resp0]), x, rcond=None)
    fit = least_squares(
        lambda p: model(p) - x,
        np.r_[L0, max(T0, 1e-4), lin],
        bounds=([0.0, 1e-5, *[-np.inf] * 4], [np.inf] * 6),
        x_scale=np.r_[1e-3, 1e-3, np.abs(lin) + 1e-3],
    )
    dof = max(len(x) - len(fit.x), 1)
    s2 = float(np.sum(fit.fun**2) / dof)
    cov = s2 * np.linalg.pinv(fit.jac.T @ fit.jac)
    return float(fit.x[0]), float(fit.x[1]), cov[:2, :2]


def identify_delays(step: StepResponse, intrinsics: Intrinsics) -> tuple[Delays, dict]:
    """The loop's dead time and lag from the commanded doublets and the mark's motion in the
    frames: the model of :func:`iiir.inspect.servo.identify_delay` (the controller running
    linearly between its setpoints, each frame averaging the motion over its exposure) on a
    1 ms grid, then least squares on every frame. ``command_s`` is the dead time (from a
    setpoint to the arm's reference reaching it), ``loop_s`` the dead time and the first-order
    lag together; their uncertainties from the fit's covariance."""
    t, x = [], []
    for tf, img, origin in zip(step.frame_times_s, step.frames, step.origins_px, strict=True):
        c = measure_centre(img)
        if c is None:
            continue
        px = intrinsics.undistort_points((c + np.asarray(origin, float))[None])[0]
        t.append(tf)
        x.append((px[0] - intrinsics.cx) * intrinsics.scale_mm_per_px(step.standoff_mm))
    t, x = np.asarray(t), np.asarray(x)
    changes = np.flatnonzero(np.diff(np.r_[0.0, step.command_mm]))
    if len(changes) == 0 or len(t) < 8 or t.max() < step.command_times_s[changes[-1]] + 0.2:
        raise ValueError("the step response is cut short: no settled frames after the last step")
    coarse = identify_delay(
        step.command_times_s,
        step.command_mm,
        t,
        x,
        interval_s=step.tick_s,
        exposure_s=step.exposure_s,
    )
    L, T, cov = _fit_delay(step, t, x, coarse.dead_time_s, coarse.lag_s)
    std_L = float(np.sqrt(cov[0, 0]))
    std_total = float(np.sqrt(cov[0, 0] + cov[1, 1] + 2 * cov[0, 1]))
    prov = {
        "delays.command_s": Provenance(
            "measured",
            "commanded doublets of the camera over a still mark, followed in the 60 Hz frames; "
            "the dead time from a setpoint to the arm's reference reaching it",
            len(t),
            std_L,
        ),
        "delays.loop_s": Provenance(
            "measured",
            "the same response: dead time + first-order lag",
            len(t),
            std_total,
        ),
    }
    return Delays(L + T, L), prov


def commission(data: CommissioningData) -> Cell:
    """Run every procedure on the measurements and describe the cell, each value with its
    provenance (the integrator's inputs marked ``input``)."""
    cal, prov_s2r = fit_scanner2robot(*data.calibration_pairs)
    rot_std = 0.0
    if cal.covariance is not None:
        # the calibration's rotation turns the belt's direction about the two axes across it
        # (the belt runs near R's x: about y it tilts, about z it yaws)
        cov = np.asarray(cal.covariance)
        rot_std = float(np.degrees(np.sqrt(cov[1, 1] + cov[2, 2])))
    view = np.asarray(data.viewpoints_in_scanner, float).reshape(-1, 3).mean(axis=0)
    belt, prov_belt = fit_belt(
        data.marker_scans, cal.scanner2robot, data.marker_radius_mm, view, rot_std
    )
    noise, prov_noise = fit_scanner_noise(data.plate_scans)
    cam = calibrate_camera_and_hand(
        data.target_views,
        data.target,
        data.image_size_px,
        robot=data.robot,
        joint_accuracy_deg=data.joint_accuracy_deg,
    )
    intr = cam["opencv"]["intrinsics"]
    std = cam["opencv"]["std"]
    delays, prov_delay = identify_delays(data.step, intr)
    n_views = len(cam["used"])
    n_corners = n_views * data.target.rows * data.target.columns
    proc_cam = (
        f"cv2.calibrateCamera on {n_views} views of a {data.target.columns} x "
        f"{data.target.rows} checkerboard (reprojection RMS {cam['opencv']['rms_px']:.3f} px)"
    )
    prov = {
        "scanner2robot": prov_s2r,
        **prov_belt,
        "scanner.noise_mm": prov_noise,
        "scanner.viewpoints_in_scanner": Provenance("input", "the scanner's datasheet"),
        "robot": Provenance("input", "the installed arm"),
        "joint_accuracy_deg": Provenance("input", "the arm's datasheet: its joint zeros' accuracy"),
        "working_range_x_mm": Provenance("input", "the paper's box working range, set"),
        "camera.intrinsics": Provenance(
            "measured",
            proc_cam + "; std: fx, fy, cx, cy (px)",
            n_corners,
            [float(v) for v in std[:4]],
        ),
        "camera.camera2flange": Provenance(
            "measured",
            f"cv2.calibrateHandEye (five methods; a least-squares refinement through the flange "
            f"poses scored beside them); the least spread of the target in R: {cam['chosen']} "
            f"({cam['hand_eye_spread_mm'][cam['chosen']]['mean']:.3f} mm); std: bootstrap over "
            f"the views and the arm's joint accuracy ({data.joint_accuracy_deg:g} deg, its "
            "datasheet's), translation (mm), rotation (deg)",
            n_views,
            [cam["camera2flange_std"]["translation_mm"], cam["camera2flange_std"]["rotation_deg"]],
        ),
        **prov_delay,
    }
    return Cell(
        scanner2robot=cal.scanner2robot,
        belt=belt,
        noise_mm=noise,
        viewpoints_in_scanner=np.asarray(data.viewpoints_in_scanner, float),
        robot=data.robot,
        working_range_x_mm=tuple(data.working_range_x_mm),
        name=data.name,
        camera=CameraCalibration(intr, cam["camera2flange"]),
        delays=delays,
        provenance=prov,
    )
