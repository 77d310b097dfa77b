"""Notebook 08's studies: planar calibration on the real dot grid, and the pick cell's twin.

Real data: the 15 photos of a printed 10 x 10 dot grid in ``datasets/dotgrid``
(ROS-Industrial industrial_calibration, Apache-2.0). Per photo, every planar
method is fitted on a 4 x 4 subset of the dots (rows and columns 0, 3, 6, 9,
as Kwon taught 16 circles) and predicts the other 84; the camera method's lens
comes from the other 14 photos (the photo itself left out).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from iiir import dotgrid
from iiir.datasets import DOTGRID_DIR
from iiir.parallel import map_tasks
from iiir.pick import planar
from iiir.twin.pickcell import PickErrors, PickTwin, run_pick, truth_pick_cell

SUBSET = (0, 3, 6, 9)
PLANAR_METHODS = ("grid", "affine", "homography", "camera", "camera, no smoothing")


def load_dotgrid(folder=DOTGRID_DIR):
    """(names, grey images, flange poses as (R, t mm)) in the order of ``cal_data.yaml``."""
    cfg = yaml.safe_load((folder / "cal_data.yaml").read_text())
    names, grays, poses = [], [], []
    for item in cfg["data"]:
        img = cv2.imread(str(folder / item["image"]), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ValueError(f"{item['image']} is unreadable")
        p = yaml.safe_load((folder / item["pose"]).read_text())
        R = Rotation.from_quat([p["qx"], p["qy"], p["qz"], p["qw"]]).as_matrix()
        names.append(item["image"].split("/")[-1].split(".")[0])
        grays.append(img)
        poses.append((R, 1000.0 * np.array([p["x"], p["y"], p["z"]])))
    return names, grays, poses


def measure_all(grays) -> np.ndarray:
    """(images, 10, 10, 2) the dots' sub-pixel centres, in the same order in every photo."""
    return np.stack([dotgrid.measure_grid(g) for g in grays])


def _calibrate(grids: np.ndarray, spacing: float, size=(640, 480)):
    obj = np.column_stack([dotgrid.grid_points(10, 10, spacing).reshape(-1, 2), np.zeros(100)])
    obj = obj.astype(np.float32)
    img = [g.reshape(-1, 1, 2).astype(np.float32) for g in grids]
    rms, K, dist, rv, tv = cv2.calibrateCamera(
        [obj] * len(img), img, size, None, None, flags=cv2.CALIB_RATIONAL_MODEL
    )
    return rms, K, dist.ravel(), rv, tv


def hand_eye_spread(grids: np.ndarray, poses, spacing: float) -> float:
    """How consistent the target's position in the robot's base is over all photos (rms about
    the mean, mm) for an assumed dot spacing: camera calibration, each photo's target pose,
    hand-eye calibration (OpenCV, Park), then base <- flange <- camera <- target."""
    _, _, _, rv, tv = _calibrate(grids, spacing)
    Rt = [cv2.Rodrigues(r)[0] for r in rv]
    tt = [t.ravel() for t in tv]
    Rg = [p[0] for p in poses]
    tg = [p[1] for p in poses]
    Rc, tc = cv2.calibrateHandEye(Rg, tg, Rt, tt, method=cv2.CALIB_HAND_EYE_PARK)
    pos = np.array([Rg[k] @ (Rc @ tt[k] + tc.ravel()) + tg[k] for k in range(len(grids))])
    return float(np.sqrt(np.mean(np.sum((pos - pos.mean(axis=0)) ** 2, axis=1))))


def spacing_curve(grids, poses, spacings=None):
    """(spacings, spreads) and the spacing with the least spread (a 0.1 mm grid near it)."""
    coarse = np.arange(18.0, 30.01, 1.0) if spacings is None else np.asarray(spacings)
    spread = np.array([hand_eye_spread(grids, poses, s) for s in coarse])
    k = int(np.argmin(spread))
    fine = np.arange(coarse[max(k - 1, 0)], coarse[min(k + 1, len(coarse) - 1)] + 1e-9, 0.1)
    fine_spread = np.array([hand_eye_spread(grids, poses, s) for s in fine])
    return coarse, spread, float(fine[int(np.argmin(fine_spread))])


def planar_table(grids: np.ndarray, spacing: float):
    """Per photo and method: the mean and worst error (mm) on the 84 dots not fitted."""
    plane = dotgrid.grid_points(10, 10, spacing).reshape(-1, 2)
    fit = np.zeros((10, 10), bool)
    fit[np.ix_(SUBSET, SUBSET)] = True
    fit = fit.ravel()
    out = []
    for k, g in enumerate(grids):
        px = g.reshape(-1, 2)
        others = np.delete(grids, k, axis=0)
        _, K, dist, _, _ = _calibrate(others, spacing)
        row = {}
        for m in PLANAR_METHODS:
            if m.startswith("camera"):
                mp = planar.fit_planar(
                    "camera", px[fit], plane[fit], camera=(K, dist), smooth=m == "camera"
                )
            else:
                mp = planar.fit_planar(m, px[fit], plane[fit], image_size=(640, 480))
            e = planar.errors_mm(mp, px[~fit], plane[~fit])
            row[m] = (float(e.mean()), float(e.max()))
        out.append(row)
    return out


# --------------------------------------------------------------------------- runs


# --------------------------------------------------------------------------- the twin


#: The improved pipeline told the pick twin's truth instead of its commissioned cell.
ORACLE = "improved (oracle)"


def _pick_task(speed, trials, method, seed, errors):
    if method == ORACLE:
        return run_pick(speed, trials, "improved", seed, errors, cell=truth_pick_cell())
    return run_pick(speed, trials, method, seed, errors)


def pick_runs(
    speeds=(20.0, 30.0), trials: int = 35, seed: int = 0, errors=None, oracle: bool = False
):
    """{(method, speed): (rows, summary)} for both pipelines at each belt speed, told the
    commissioned pick cell (and, with ``oracle``, the improved one told the truth at the last
    speed); each run (its trials, the cell taught once) is one Dask task (iiir.parallel)."""
    keys = [(m, float(v)) for m in ("paper", "improved") for v in speeds]
    if oracle:
        keys.append((ORACLE, float(speeds[-1])))
    tasks = [(v, trials, m, seed, errors) for m, v in keys]
    return dict(zip(keys, map_tasks(_pick_task, tasks, desc="pick runs"), strict=True))


SOURCES = tuple(f.name for f in dataclasses.fields(PickErrors))


def error_sources(speed: float, trials: int, method: str = "paper", seed: int = 0):
    """The pipeline's mean XY and Z error with every source, with each source alone (the
    others off), and with none: which source explains the errors. One Dask task a case."""
    full = PickErrors()
    cases = {"all": full, "none": PickErrors.none()}
    for name in SOURCES:
        cases[name] = dataclasses.replace(PickErrors.none(), **{name: getattr(full, name)})
    tasks = [(speed, trials, method, seed, e) for e in cases.values()]
    runs = map_tasks(run_pick, tasks, desc="error sources")
    return {
        name: (s["xy_error_mm"]["mean"], s["z_error_mm"]["mean"])
        for name, (_, s) in zip(cases, runs, strict=True)
    }


# --------------------------------------------------------------------------- notebook 08's tables


def planar_rows(names, table) -> tuple[list[str], list[list], dict[str, float]]:
    """(header, rows, means): per photo and method the held-out mean / worst error, a last
    row with the means and the worst over photos; ``means`` per method (mm)."""
    header = ["photo"] + [f"{m} mean / worst (mm)" for m in PLANAR_METHODS]
    rows = [
        [n] + [f"{r[m][0]:.3f} / {r[m][1]:.3f}" for m in PLANAR_METHODS]
        for n, r in zip(names, table, strict=True)
    ]
    means = {m: float(np.mean([r[m][0] for r in table])) for m in PLANAR_METHODS}
    worst = {m: max(r[m][1] for r in table) for m in PLANAR_METHODS}
    rows.append(["mean"] + [f"{means[m]:.3f} / {worst[m]:.3f}" for m in PLANAR_METHODS])
    return header, rows, means


PICK_HEADER = [
    "method",
    "belt (mm/s)",
    "picked",
    "XY mean",
    "XY std",
    "XY worst",
    "Z mean",
    "Z worst",
]


def pick_table(runs) -> list[list]:
    """Rows under ``PICK_HEADER``, one per pipeline and belt speed of :func:`pick_runs`."""
    return [
        [
            m,
            v,
            f"{s['picked']}/{s['trials']}",
            s["xy_error_mm"]["mean"],
            s["xy_error_mm"]["std"],
            s["xy_error_mm"]["worst"],
            s["z_error_mm"]["mean"],
            s["z_error_mm"]["worst"],
        ]
        for (m, v), (_, s) in runs.items()
    ]


def pick_cell_scene(speed: float = 30.0, heights=(8, 30, 55)):
    """The twin's pick cell as an interactive view: belt, cameras, the SCARA's reach and
    parts of three heights (the twin's own geometry: a picture, not a method's input)."""
    from iiir.figures import views
    from iiir.twin import pickcell

    top_z = pickcell.BELT_Z + pickcell.TOP_HEIGHT_MM
    shown = [PickTwin(speed, k, height=h)._truth.corners(2.0 + k) for k, h in enumerate(heights)]
    cameras = {
        "top camera": [pickcell.X_CAMERAS, pickcell.BELT_Y, top_z],
        "side camera": [pickcell.X_CAMERAS, pickcell.BELT_Y - 320, pickcell.BELT_Z + 80],
    }
    return views.pick_cell_view(
        pickcell.BELT_Y,
        pickcell.BELT_Z,
        cameras,
        250.0,
        shown,
        title="The twin of the pick cell (R): belt, cameras, reach, parts of three heights",
    )


def pick_records(means, means20, best, runs) -> list[dict]:
    """Notebook 08's rows of SUMMARY.md."""
    from iiir.studies.summary import summary_row

    p30, i30 = runs[("paper", 30.0)][1], runs[("improved", 30.0)][1]
    twin_note = "twin's geometry and latencies chosen for the paper's cell"
    return [
        summary_row(
            "dot grid, held-out mean error (25.4 mm spacing)",
            "measured",
            "mm",
            None,
            means["grid"],
            means["camera"],
            f"homography {means['homography']:.3f}, affine {means['affine']:.3f}; at 20 mm: "
            f"camera {means20['camera']:.3f}, homography {means20['homography']:.3f}",
        ),
        summary_row(
            "dot spacing the photos support",
            "measured",
            "mm",
            None,
            best,
            None,
            "print label 20, YAML 25.4",
        ),
        *(
            summary_row(
                f"XY pick error at {v:.0f} mm/s, mean",
                "constructed",
                "mm",
                "0-4 (Fig. 5)",
                runs[("paper", v)][1]["xy_error_mm"]["mean"],
                runs[("improved", v)][1]["xy_error_mm"]["mean"],
                twin_note
                + (
                    "; improved told the commissioned cell; told the twin's truth (an oracle): "
                    f"{runs[(ORACLE, v)][1]['xy_error_mm']['mean']:.4f}"
                    if (ORACLE, v) in runs
                    else ""
                ),
            )
            for v in (20.0, 30.0)
        ),
        summary_row(
            "Z pick error at 30 mm/s, mean",
            "constructed",
            "mm",
            "0-16 (Fig. 6)",
            p30["z_error_mm"]["mean"],
            i30["z_error_mm"]["mean"],
            "side camera's placement chosen",
        ),
        summary_row(
            "parts picked at 30 mm/s",
            "measured",
            "of trials",
            None,
            p30["picked"],
            i30["picked"],
            f"{p30['trials']} trials; a pick holds within 5.5 mm and a seal in Z",
        ),
    ]
