"""Eye-in-hand calibration from real photos of a dot grid: the camera's lens, where it sits on
the flange, and where the grid lies in the robot's base.

The photos and the flange's pose at each come as ROS-Industrial's industrial_calibration
stores them (``cal_data.yaml`` naming each ``pose``/``image`` pair; a pose is x, y, z in m
and the quaternion qx, qy, qz, qw of the flange in the base). The procedure:

1. each photo's grid found and ordered by its one large dot (:mod:`iiir.dotgrid`);
2. ``cv2.calibrateCamera`` over every photo the grid was found in;
3. the grid's pose in each photo (``cv2.solvePnP``) and OpenCV's five ``calibrateHandEye``
   methods;
4. one joint least-squares refinement of the lens, camera2flange and the grid's pose in
   the base over every dot of every photo through the flange poses (a robust loss); a photo
   whose dots sit far off the others' fit (its RMS over ``OUTLIER_RATIO`` times the median)
   is left out and the fit run again;
5. a last refinement of the lens and camera2flange for the grid's consistency in the base:
   each photo's grid pose found again with the lens (as anyone checking the result would),
   the spread of the grid's centre over the photos and every dot's reprojection together.

The spread of the grid's centre in the base (the mean and worst distance from its mean over
the photos) is the result's own check: a fixed grid must land on one place from every view.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from iiir import dotgrid
from iiir.frames import make_transform
from iiir.inspect.cell import Intrinsics
from iiir.inspect.commission import (
    _mat,
    _pose,
    _vec,
    hand_eye,
    refine_jointly,
    spread_mm,
    target_in_robot,
)

#: A photo is left out when its dots' RMS in the joint fit exceeds this many times the median.
OUTLIER_RATIO = 2.5
ROWS = COLUMNS = 10


@dataclass(frozen=True)
class HandEyeSet:
    """Photos of a fixed dot grid from a camera on a robot's wrist, and the flange's poses."""

    names: list[str]
    images: list[np.ndarray]
    flange2base: list[np.ndarray]  # mm


def read_set(folder: str | Path) -> HandEyeSet:
    """Read an industrial_calibration set (``cal_data.yaml`` in ``folder``)."""
    folder = Path(folder)
    cfg_path = folder / "cal_data.yaml"
    if not cfg_path.is_file():
        raise ValueError(f"{folder}: no cal_data.yaml (an industrial_calibration set)")
    try:
        cfg = yaml.safe_load(cfg_path.read_text())
        items = cfg["data"]
    except (yaml.YAMLError, KeyError, TypeError):
        raise ValueError(f"{cfg_path} lists no pose/image pairs under 'data'") from None
    names, images, poses = [], [], []
    for item in items:
        img = cv2.imread(str(folder / item["image"]), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ValueError(f"{folder / item['image']} is missing or unreadable")
        try:
            p = yaml.safe_load((folder / item["pose"]).read_text())
            q = [p["qx"], p["qy"], p["qz"], p["qw"]]
            t = 1000.0 * np.array([p["x"], p["y"], p["z"]], float)
        except (OSError, yaml.YAMLError, KeyError, TypeError):
            raise ValueError(
                f"{folder / item['pose']} is not a pose (x, y, z, qx, qy, qz, qw)"
            ) from None
        names.append(str(item["image"]))
        images.append(img)
        poses.append(make_transform(Rotation.from_quat(q).as_matrix(), t))
    if len(names) < 3:
        raise ValueError(f"{folder}: {len(names)} photos; a hand-eye calibration needs 3 or more")
    return HandEyeSet(names, images, poses)


def grid_object(spacing_mm: float) -> np.ndarray:
    """(100, 3) the dots' centres in the grid's frame (mm), in the order they are found."""
    xy = dotgrid.grid_points(ROWS, COLUMNS, spacing_mm).reshape(-1, 2)
    return np.column_stack([xy, np.zeros(len(xy))])


def _pnp(obj, grid, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """The grid's pose in the camera, and its dots' reprojection residuals (px)."""
    ok, r, t = cv2.solvePnP(obj, grid.reshape(-1, 1, 2), intr.K(), intr.distortion())
    if not ok:
        raise ValueError("the grid's pose cannot be found in a photo")
    px, _ = cv2.projectPoints(obj, r, t, intr.K(), intr.distortion())
    return _pose(r, t), (px.reshape(-1, 2) - grid.reshape(-1, 2))


def consistent_refinement(obj, grids, flanges, intr: Intrinsics, camera2flange, centre):
    """The lens and camera2flange refined so that each photo's grid pose, found again with the
    lens, puts the grid's centre at one place in the base, together with every dot's
    reprojection (px and mm weighted one to one)."""
    size = (intr.width, intr.height)
    d = np.asarray(intr.dist if intr.dist else np.zeros(5), float)
    x0 = np.r_[intr.fx, intr.fy, intr.cx, intr.cy, d[:5], _vec(camera2flange)]

    def unpack(x):
        i = Intrinsics(*(float(v) for v in x[:4]), tuple(float(v) for v in x[4:9]), *size)
        return i, _mat(x[9:15])

    def res(x):
        i, c2f = unpack(x)
        pos, rep = [], []
        for g, F in zip(grids, flanges, strict=True):
            t2c, r = _pnp(obj, g, i)
            P = F @ c2f @ t2c
            pos.append(P[:3, :3] @ centre + P[:3, 3])
            rep.append(r.ravel())
        pos = np.array(pos)
        return np.r_[(pos - pos.mean(axis=0)).ravel(), np.concatenate(rep)]

    fit = least_squares(res, x0, x_scale="jac", method="lm")
    return unpack(fit.x)


def supported_spacing(spacing_mm: float, grids, flanges, size, span: float = 0.2) -> float:
    """The dot spacing the photos support (mm): the one within ``span`` of the given spacing
    at which OpenCV's calibration and Park's hand-eye place the grid most consistently in
    the base (a bounded scalar search)."""
    from scipy.optimize import minimize_scalar

    imgs = [g.reshape(-1, 1, 2).astype(np.float32) for g in grids]

    def spread_at(s: float) -> float:
        obj = grid_object(s)
        _, _, _, rv, tv = cv2.calibrateCamera(
            [obj.astype(np.float32)] * len(imgs), imgs, size, None, None
        )
        t2c = [_pose(r, t) for r, t in zip(rv, tv, strict=True)]
        X = hand_eye(flanges, t2c)["Park"]
        centre = np.r_[obj[:, :2].mean(axis=0), 0.0]
        return spread_mm(target_in_robot(flanges, X, t2c), centre)["mean"]

    bounds = (spacing_mm * (1 - span), spacing_mm * (1 + span))
    return float(minimize_scalar(spread_at, bounds=bounds, method="bounded").x)


def calibrate_hand_eye(data: HandEyeSet, spacing_mm: float) -> dict[str, Any]:
    """The whole procedure (see the module); the JSON form of ``iiir handeye``."""
    if not (np.isfinite(spacing_mm) and spacing_mm > 0):
        raise ValueError(f"the dot spacing must be a positive number of mm, got {spacing_mm}")
    h, w = data.images[0].shape[:2]
    found = []
    for img in data.images:
        try:
            found.append(dotgrid.measure_grid(img, ROWS, COLUMNS))
        except ValueError:
            found.append(None)
    idx = [k for k, g in enumerate(found) if g is not None]
    if len(idx) < 3:
        raise ValueError(f"the dot grid was found in {len(idx)} photos; at least 3 are needed")
    obj = grid_object(spacing_mm)
    centre = np.r_[obj[:, :2].mean(axis=0), 0.0]
    grids = [found[k].reshape(-1, 2) for k in idx]
    rms, K, dist, rv, tv = cv2.calibrateCamera(
        [obj.astype(np.float32)] * len(grids),
        [g.reshape(-1, 1, 2).astype(np.float32) for g in grids],
        (w, h),
        None,
        None,
    )
    d = dist.ravel()
    cal = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], tuple(float(x) for x in d[:5]), w, h)
    t2c = [_pose(r, t) for r, t in zip(rv, tv, strict=True)]
    flanges = [data.flange2base[k] for k in idx]
    methods = hand_eye(flanges, t2c)
    spreads = {m: spread_mm(target_in_robot(flanges, X, t2c), centre) for m, X in methods.items()}
    best = min(spreads, key=lambda m: spreads[m]["mean"])
    t2b = target_in_robot(flanges, methods[best], t2c)
    T0 = make_transform(
        Rotation.from_matrix(t2b[:, :3, :3]).mean().as_matrix(), t2b[:, :3, 3].mean(axis=0)
    )
    joint = refine_jointly(grids, flanges, obj, cal, methods[best], T0, ndist=5)
    per = joint["per_view_px"]
    keep = per <= OUTLIER_RATIO * np.median(per)
    if not keep.all() and keep.sum() >= 3:
        grids = [g for g, k in zip(grids, keep, strict=True) if k]
        flanges = [f for f, k in zip(flanges, keep, strict=True) if k]
        joint = refine_jointly(
            grids,
            flanges,
            obj,
            joint["intrinsics"],
            joint["camera2flange"],
            joint["target2robot"],
            5,
        )
    used = [k for k, kk in zip(idx, keep, strict=True) if kk] if not keep.all() else idx
    intr, c2f = consistent_refinement(
        obj, grids, flanges, joint["intrinsics"], joint["camera2flange"], centre
    )
    # the result checked as anyone would: each photo's grid pose found with the lens
    poses, residual = [], {}
    for k in idx:
        t, r = _pnp(obj, found[k], intr)
        poses.append(data.flange2base[k] @ c2f @ t)
        residual[k] = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    on = np.array([k in used for k in idx])
    placed = np.array(poses)[on]
    target2base = make_transform(
        Rotation.from_matrix(placed[:, :3, :3]).mean().as_matrix(), placed[:, :3, 3].mean(axis=0)
    )
    return {
        "spacing_mm": float(spacing_mm),
        "intrinsics": intr.to_dict(),
        "image_size_px": [w, h],
        "camera2flange": c2f,
        "target2base": target2base,
        "photos": [
            {
                "image": data.names[k],
                "used": k in used,
                "residual_px": residual.get(k),
                "found": found[k] is not None,
            }
            for k in range(len(data.names))
        ],
        "spread_mm": spread_mm(placed, centre),
        "opencv": {
            "calibrate_camera_rms_px": float(rms),
            "intrinsics": cal.to_dict(),
            "hand_eye": {
                m: {"camera2flange": X, "spread_mm": spreads[m]} for m, X in methods.items()
            },
            "best": best,
        },
        "joint_refinement": {"rms_px": joint["rms_px"], "photos_left_out": int((~keep).sum())},
        "spacing_supported_mm": supported_spacing(spacing_mm, grids, flanges, (w, h)),
    }
