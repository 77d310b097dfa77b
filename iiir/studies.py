"""The studies the notebooks run, one function each: what they vary, what they measure.

Each study is a list of independent runs (one per seed and setting), so the
same seeds give the same numbers however they are scheduled.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from iiir import paper
from iiir.camera import CameraModel, Lighting, PlateFace, model2camera, render
from iiir.inspection import area_mm2, measure_mark, pooled_table2
from iiir.motion import ERROR_SOURCES, ErrorModel
from iiir.parallel import map_tasks
from iiir.parts import Part
from iiir.pipeline import InspectionRun, run_inspection
from iiir.timing import reachable_interval


def rms(values: Iterable[float]) -> float:
    """Root mean square of the finite values (NaN when there are none)."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    return float(np.sqrt(np.mean(v**2))) if len(v) else float("nan")


# --------------------------------------------------------------------------- Section 2: calibration

TABLE1_AXES = [("x", "X"), ("y", "Y"), ("z", "Z"), ("euclidean", "Euclidean")]
TABLE1_HEADER = [
    "errors",
    "paper average (mm)",
    "reproduced average (mm)",
    "paper std (mm)",
    "reproduced std (mm)",
]


def table1_rows(residuals_mm: dict) -> list[list]:
    """Table 1 side by side: per axis, the paper's and the reproduced mean and std."""
    t = paper.TABLE1
    return [
        [label, t[k]["mean"], residuals_mm[k]["mean"], t[k]["std"], residuals_mm[k]["std"]]
        for k, label in TABLE1_AXES
    ]


def table1_spread_lines(spread: dict, bundled: dict | None = None) -> list[str]:
    """Where Table 1's std (and the Euclidean mean) falls among simulated experiments."""
    out = []
    for key, _ in TABLE1_AXES:
        for stat in ["std"] + (["mean"] if key == "euclidean" else []):
            v = spread[key][stat]
            ref = paper.TABLE1[key][stat]
            out.append(
                f"{key:9s} {stat}: twin {v.mean():.4f} +- {v.std():.4f} mm, paper {ref} at "
                f"percentile {100 * np.mean(v < ref):.0f}"
            )
    return out


CALIBRATION_HEADER = [
    "method",
    "residual mean (mm)",
    "held-out RMSE (mm)",
    "bootstrap predicted RMS (mm)",
    "true error mean (mm)",
    "true error RMS (mm)",
    "true error max (mm)",
    "rotation error (deg)",
]


def calibration_methods(fits: dict, twin) -> list[list]:
    """Per fit: its residual, cross-validation and bootstrap figures (what a real cell can
    compute) beside its true error over the inspection range (what only the twin knows)."""
    rows = []
    for m, c in fits.items():
        err = twin.error_of(c.scanner2robot)
        rows.append(
            [
                m,
                c.residuals_mm["euclidean"]["mean"],
                c.cross_validation["rmse_mm"],
                c.predicted_error_mm["rms"],
                err["mean"],
                err["rms"],
                err["max"],
                twin.rotation_error_deg(c.scanner2robot),
            ]
        )
    return rows


def calibration_error_curves(studies_by_x: dict) -> dict[str, list[float]]:
    """RMS over trials of each fit's (and the Cramer-Rao bound's) error, per study setting
    (``iiir.calibration.error_study`` outputs keyed by N or by anisotropy)."""
    keys = ("lsa", "rigid", "weighted", "crb")
    return {m: [rms(st[m]) for st in studies_by_x.values()] for m in keys}


def calibration_anisotropy(ratios, trials: int, n: int = 100) -> dict[float, dict]:
    """Notebook 01: :func:`iiir.calibration.error_study` with the scanner's depth noise
    ``ratio`` times its lateral noise (1.0, 0.85, ratio mm), per ratio."""
    from iiir.calibration import CalibrationTwin, error_study

    return {
        k: error_study(
            CalibrationTwin(noise_mm=np.array([1.0, 0.85, 1.0 * k])),
            n,
            trials,
            seed=20_000 + int(10 * k),
        )
        for k in ratios
    }


def calibration_records(lsa, weighted, twin, n100: dict, trials: int) -> list[dict]:
    """Notebook 01's rows of SUMMARY.md."""
    rows = []
    for key, label in TABLE1_AXES:
        for stat in ("mean", "std"):
            measured = stat == "mean" and key != "euclidean"
            rows.append(
                summary_row(
                    f"Table 1: {label} error {stat}",
                    "measured" if measured else "fitted",
                    "mm",
                    paper.TABLE1[key][stat],
                    lsa.residuals_mm[key][stat],
                    weighted.residuals_mm[key][stat],
                    "improved = weighted rigid fit"
                    + (
                        ""
                        if measured
                        else (
                            "; the twin scanner's noise per axis was fitted to Table 1's std: "
                            "a consistency check, not a reproduction"
                        )
                    ),
                )
            )
    rows.append(
        summary_row(
            "transformation error RMS over the inspection range, N = 100 (bundled run)",
            "measured",
            "mm",
            None,
            twin.error_of(lsa.scanner2robot)["rms"],
            twin.error_of(weighted.scanner2robot)["rms"],
            "against the twin's truth",
        )
    )
    rows.append(
        summary_row(
            f"transformation error RMS, N = 100, {trials} trials",
            "measured",
            "mm",
            None,
            rms(n100["lsa"]),
            rms(n100["weighted"]),
            f"rigid {rms(n100['rigid']):.4f}, Cramer-Rao bound {rms(n100['crb']):.4f}",
        )
    )
    return rows


# --------------------------------------------------------------------------- Table 2


def inspection_runs(
    part: Part,
    seeds: Iterable[int],
    methods: Sequence[str] = ("paper", "improved"),
    errors: ErrorModel | None = None,
    lighting: Lighting | None = None,
    max_images: int | None = None,
    keep_images: bool = False,
) -> dict[str, list[InspectionRun]]:
    """Whole simulated inspections, one per seed and method, on the same runs. The images
    themselves come back only with ``keep_images`` (the studies need the measurements, and
    the images would be carried back from every worker)."""
    seeds = list(seeds)
    tasks = [
        (part, s, m, errors, lighting, max_images, keep_images) for m in methods for s in seeds
    ]
    runs = map_tasks(_inspection_task, tasks, desc="inspections")  # one Dask task each
    return {m: runs[k * len(seeds) : (k + 1) * len(seeds)] for k, m in enumerate(methods)}


def _inspection_task(
    part, seed, method, errors, lighting, max_images, keep_images=False
) -> InspectionRun:
    run = run_inspection(
        part, seed=seed, method=method, errors=errors, lighting=lighting, max_images=max_images
    )
    return run if keep_images else replace(run, images=[])


TABLE2_ROWS = {
    "relative_movement_mm": ("Relative movement", "mm"),
    "relative_speed_mm_s": ("Absolute relative speed", "mm/s"),
    "area_mm2": ("Area of circular mark", "mm^2"),
    "area_error_mm2": ("Error of area of circular mark", "mm^2"),
    "area_error_percent": ("Error of area (%)", "%"),
}


def table2_side_by_side(runs: dict[str, list[InspectionRun]]) -> tuple[list[str], list[list]]:
    """Table 2's rows, the paper's values beside each method's pooled over its runs."""
    tables = {m: pooled_table2([r for r in rs if r.ok]) for m, rs in runs.items()}
    rows = []
    for key, (label, unit) in TABLE2_ROWS.items():
        for stat in ("average", "std", "worst"):
            rows.append(
                [f"{label}: {stat}", unit, paper.TABLE2[key][stat]]
                + [tables[m][key][stat] for m in runs]
            )
    header = ["analysed data", "unit", "paper", *(f"{m} method" for m in runs)]
    return header, rows


def per_run(runs: dict[str, list[InspectionRun]]) -> dict[str, np.ndarray]:
    """Per run: mean relative speed (mm/s), mean and worst area error (%), and the loop delay
    identified and true (s, improved runs)."""
    out = {}
    for m, rs in runs.items():
        rows = []
        for r in rs:
            s = r.summary
            ident = s.get("loop_delay_identified_s", {}).get("total", np.nan)
            true = s["twin"]["loop_delay_true_s"]["total"]
            rows.append(
                [
                    s["relative_speed_mm_s"]["average"],
                    s["area_error_percent"]["average"],
                    s["area_error_percent"]["worst"],
                    ident,
                    true,
                ]
            )
        out[m] = np.array(rows, dtype=float)
    return out


def goals(runs: dict[str, list[InspectionRun]]) -> list[list]:
    """Issue 11's goals, measured on these runs: the improved method's mean absolute relative
    speed, its mean and worst area error, and the paper method's ratio to Table 2."""
    t = {m: pooled_table2([r for r in rs if r.ok]) for m, rs in runs.items()}
    imp, pap = t["improved"], t["paper"]
    speed_ratio = (
        pap["relative_speed_mm_s"]["average"] / paper.TABLE2["relative_speed_mm_s"]["average"]
    )
    area_ratio = (
        pap["area_error_percent"]["average"] / paper.TABLE2["area_error_percent"]["average"]
    )
    return [
        [
            "improved: mean absolute relative speed (mm/s)",
            imp["relative_speed_mm_s"]["average"],
            "<= 0.05",
        ],
        ["improved: mean area error (%)", imp["area_error_percent"]["average"], "|x| <= 0.2"],
        ["improved: worst area error (%)", imp["area_error_percent"]["worst"], "<= 0.5"],
        ["paper: relative speed / Table 2's", speed_ratio, "within 1/2 and 2"],
        ["paper: area error / Table 2's", area_ratio, "within 1/2 and 2"],
    ]


# --------------------------------------------------------------------------- the paper's bias


def _resting_on_the_belt(part: Part) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The part at the twin belt's origin at t = 0: (model2robot, target, normal in R)."""
    from iiir import scene

    m2r = scene.belt2robot(0.0) @ part.model2belt(0.0, 0.0, 0.0)
    return m2r, m2r[:3, :3] @ part.target_in_model + m2r[:3, 3], m2r[:3, :3] @ part.normal_in_model


def face_on_view(part: Part):
    """The plate resting on the twin's belt and the camera at d along its normal (Eq. (6))."""
    from iiir.targeting import camera_pose

    m2r, target, normal = _resting_on_the_belt(part)
    u = m2r[:3, :3] @ part.image_x_in_model
    return model2camera(camera_pose(target, normal, part.standoff_mm, u), m2r)


def paper_area_bias(
    part: Part,
    belt_grays: Sequence[float] = (20.0, 90.0, 150.0),
    psfs_px: Sequence[float] = (0.0, 0.7, 1.5),
    thresholds: Sequence[float | None] = (None, 80.0, 122.5, 160.0),
) -> list[list]:
    """The paper method's area error (%) on a face-on image with no error source, against the
    belt's gray level, the lens's blur and the threshold (None: Otsu's, the paper's).

    The plate prints at gray 210, the mark at 35: a threshold halfway (122.5)
    counts a blurred edge's pixels by half; Otsu's threshold follows the image's
    histogram, which the belt's share and level move.
    """
    face = PlateFace.from_part(part)
    mc = face_on_view(part)
    true = float(part.mark["area_mm2"])
    rows = []
    for belt in belt_grays:
        for psf in psfs_px:
            cam = CameraModel(standoff_mm=part.standoff_mm, noise_gray=0.0, psf_sigma_px=psf)
            img = render(cam, face, lambda t: mc, 0.0, lighting=Lighting(belt_gray=belt))
            for thr in thresholds:
                m = measure_mark(img, "paper", threshold=thr)
                err = 100 * (area_mm2(m, paper.IMAGE_SCALE_MM_PER_PX) / true - 1)
                rows.append([belt, psf, "Otsu" if thr is None else thr, err])
    return rows


# --------------------------------------------------------------------------- the normal

NORMAL_HEADER = ["radius (mm)", "LSA RMS (deg)", "weighted RMS (deg)"]


def normal_by_radius(rows: list[dict], radii: Sequence[float]) -> tuple[list[list], float]:
    """Notebook 03: the RMS angle error per fitting radius of the LSA and weighted plane fits
    (rows under ``NORMAL_HEADER``), and the model normal's RMS error, from
    :func:`iiir.evaluation.normal_trials`' rows."""

    def err(method, radius=None):
        return rms(
            r["angle_deg"]
            for r in rows
            if r["method"] == method and (radius is None or r["radius_mm"] == radius)
        )

    return [[rad, err("lsa", rad), err("weighted", rad)] for rad in radii], err("model")


def normal_robustness(
    part: Part, noise_scales: Sequence[float], outliers_percent: Sequence[float], seeds
) -> dict[str, dict[str, list[float]]]:
    """Notebook 03: the RMS normal error (20 mm fits, and the carried model normal) as the
    scanner's noise grows (x Table 1) and as outliers are added (percent)."""
    from iiir.evaluation import normal_trials, scaled_scanner

    seeds = list(seeds)
    out = {}
    for label, values, make in (
        ("noise (x Table 1)", noise_scales, lambda v: scaled_scanner(v)),
        ("outliers (%)", outliers_percent, lambda v: scaled_scanner(1.0, v / 100)),
    ):
        curves = {"values": list(values), "lsa": [], "weighted": [], "model": []}
        for v in values:
            rs = normal_trials(part, [20.0], seeds, scanner=make(v))
            for m in ("lsa", "weighted", "model"):
                curves[m].append(rms(r["angle_deg"] for r in rs if r["method"] == m))
        out[label] = curves
    return out


def normal_to_camera(standoff_mm: float, deltas_deg: Sequence[float]):
    """(header, rows): what a normal error does to the camera at the stand-off: sideways
    shift d sin, stand-off change d (1 - cos), and the imaged area's loss (1 - cos)."""
    header = [
        "normal error (deg)",
        "camera sideways (mm)",
        "stand-off change (mm)",
        "area loss (%)",
    ]
    rows = []
    for x in deltas_deg:
        a = np.radians(x)
        rows.append([x, standoff_mm * a, standoff_mm * (1 - np.cos(a)), 100 * (1 - np.cos(a))])
    return header, rows


def normal_records(lsa20: float, model_err: float, lsa_angles, model_angles) -> list[dict]:
    """Notebook 03's rows of SUMMARY.md."""
    return [
        summary_row(
            "plate normal angle error, RMS",
            "measured",
            "deg",
            None,
            lsa20,
            model_err,
            "reproduced = LSA plane fit, 20 mm; improved = model normal carried by the "
            "registration",
        ),
        summary_row(
            "plate normal direction theta / phi",
            "constructed",
            "deg",
            f"{paper.PLATE_THETA_DEG} / {paper.PLATE_PHI_DEG}",
            "{:.2f} / {:.2f}".format(*lsa_angles),
            "{:.2f} / {:.2f}".format(*model_angles),
            "one scan; the plate was built to the paper's angles: the fit finds them back, it "
            "does not reproduce them",
        ),
    ]


# --------------------------------------------------------------------------- the time window


#: The columns of :func:`window_trials`' rows.
WINDOW_COLUMNS = (
    "speed_mm_s",
    "box_t1_s",
    "box_t2_s",
    "box_duration_s",
    "robot_t1_s",
    "robot_t2_s",
    "robot_duration_s",
)


def window_trials(
    part: Part,
    cell,
    robot_name: str,
    settings,
    seeds: Iterable[int],
    speeds_mm_s: Sequence[float],
    working_range_x_mm: tuple[float, float],
) -> tuple[np.ndarray, int]:
    """Notebook 04's study: random placements of the part, each scanned and planned with the
    cell's calibration, then the box window (Eqs. (9)-(11) with the working range) and the
    robot's own window at each belt speed. Returns rows (``WINDOW_COLUMNS``; speed by speed,
    placements in seed order) and the number of placements that could be planned. One Dask
    task per placement."""
    speeds = tuple(float(v) for v in speeds_mm_s)
    tasks = [(part, cell, robot_name, settings, s, speeds, working_range_x_mm) for s in seeds]
    per_seed = [r for r in map_tasks(_window_task, tasks, desc="window trials") if r]
    rows = [r[k] for k in range(len(speeds)) for r in per_seed]
    return np.array(rows, dtype=float).reshape(-1, len(WINDOW_COLUMNS)), len(per_seed)


WINDOW_HEADER = [
    "V (mm/s)",
    "box t1 (s)",
    "box t2 (s)",
    "box duration (s)",
    "robot t1 (s)",
    "robot t2 (s)",
    "robot duration (s)",
]


def window_medians(rows: np.ndarray) -> list[list[float]]:
    """Per belt speed, the median of every column of :func:`window_trials`' rows (the
    table under ``WINDOW_HEADER``)."""
    return [
        [float(v), *np.nanmedian(rows[rows[:, 0] == v, 1:], axis=0).tolist()]
        for v in np.unique(rows[:, 0])
    ]


def follow_window(robot, plan, speed: float, rate_hz: float = paper.CAMERA_FPS):
    """The camera following the plan's target through the robot's window at ``rate_hz``:
    (times, camera poses in R, the trajectory IK, joint speeds)."""
    from iiir.timing import carried_poses

    tt = np.arange(plan.robot.t1, plan.robot.t2, 1 / rate_hz)
    return _follow(robot, tt, carried_poses(plan.target.camera2robot(), tt, speed), rate_hz)


def _follow(robot, times_s, path, rate_hz: float):
    """(times, camera poses, trajectory IK, joint speeds) of a camera path."""
    ik = robot.ik_trajectory(path, "camera")
    vel, _ = robot.joint_rates(ik.joints, 1 / rate_hz)
    return times_s, path, ik, vel


def window_records(plan, rows: np.ndarray, speed: float) -> list[dict[str, Any]]:
    """Notebook 04's rows of SUMMARY.md: the belt speed, the bundled placement's box and
    robot windows, the median durations over placements at ``speed``."""
    at = rows[rows[:, 0] == speed]
    return [
        summary_row(
            "belt speed V",
            "input",
            "mm/s",
            paper.BELT_SPEED_MM_S,
            speed,
            None,
            "along +X of R; the paper's value, set in the twin",
        ),
        summary_row(
            "box window t1 / t2 (bundled placement, x in [-300, 300] mm)",
            "measured",
            "s",
            None,
            f"{plan.box.t1:.2f} / {plan.box.t2:.2f}",
            f"{plan.robot.t1:.2f} / {plan.robot.t2:.2f}",
            "improved = the robot's own window (reach, one branch, joint speeds)",
        ),
        summary_row(
            "median window duration over placements",
            "measured",
            "s",
            None,
            float(np.nanmedian(at[:, 3])),
            float(np.nanmedian(at[:, 6])),
            "box against robot window",
        ),
    ]


@functools.cache
def _robot(name: str):
    from iiir.robot import Robot

    return Robot(name)


def _window_task(part, cell, robot_name, settings, seed, speeds, working_range_x_mm):
    from iiir.pipeline import plan_inspection
    from iiir.scanner import scan_part
    from iiir.timing import box_window, robot_window

    robot = _robot(robot_name)  # built once per worker process
    scan = scan_part(part, seed=seed)
    plan = plan_inspection(part, scan.points_in_scanner, cell, robot, settings)
    if plan.target is None:
        return []
    cam = plan.target.camera2robot()
    rows = []
    for v in speeds:
        box = box_window(cam[:3, 3], v, working_range_x_mm)
        rw = robot_window(robot, cam, v, horizon_s=min(120.0, 4000.0 / v), step_s=5.0 / v)
        rows.append([v, box.t1, box.t2, box.duration_s, rw.t1, rw.t2, rw.duration_s])
    return rows


# --------------------------------------------------------------------------- the 6R robot


def plate_camera_start(part: Part) -> np.ndarray:
    """The camera pose (in R) that looks at the part's target along its normal at the
    stand-off, the part at the belt's origin at t = 0 (the twin's scene)."""
    from iiir.targeting import camera_pose

    _, target, normal = _resting_on_the_belt(part)
    return camera_pose(target, normal, part.standoff_mm)


def follow_interval(
    robot,
    cam0: np.ndarray,
    x_min: float,
    x_max: float,
    speed: float,
    rate_hz: float = paper.CAMERA_FPS,
):
    """The camera carried from camera x = ``x_min`` to ``x_max`` at ``speed``, solved by
    trajectory IK: (times, camera poses, IK, joint speeds)."""
    from iiir.timing import carried_poses

    t = np.arange(0.0, (x_max - x_min) / speed, 1 / rate_hz)
    path = carried_poses(cam0, t, speed)
    path[:, 0, 3] += x_min - cam0[0, 3]
    return _follow(robot, t, path, rate_hz)


def encoder_lag_study(robot, joints, path, rate_hz: float, counts, taus_s) -> dict[str, Any]:
    """Notebook 06: the camera's motion error from encoder quantisation (RMS position and
    relative speed per counts per revolution) and from servo lag (means after the first
    second, per time constant)."""
    from iiir import motion

    dt = 1 / rate_hz
    cut = slice(int(rate_hz), None)  # after the first second: the servo has settled
    enc = [motion.camera_motion_error(robot, motion.quantise(joints, c), path, dt) for c in counts]
    lag = [
        motion.camera_motion_error(robot, motion.servo_response(joints, dt, tau), path, dt)
        for tau in taus_s
    ]
    return {
        "rate_hz": float(rate_hz),
        "counts": list(counts),
        "taus_s": list(taus_s),
        "encoder_position_rms_mm": [rms(e["position_error_norm_mm"]) for e in enc],
        "encoder_speed_rms_mm_s": [rms(e["relative_speed_mm_s"]) for e in enc],
        "lag_position_mean_mm": [float(e["position_error_norm_mm"][cut].mean()) for e in lag],
        "lag_speed_mean_mm_s": [float(e["relative_speed_mm_s"][cut].mean()) for e in lag],
    }


PLACEMENT_HEADER = [
    "lateral offset (mm)",
    "window x_min (mm)",
    "window x_max (mm)",
    "min manipulability",
]


def placement_study(robot, cam0: np.ndarray, offsets_mm, xs: np.ndarray, speed: float):
    """Notebook 06: the part placed sideways on the belt by each offset: the manipulability
    along the belt (curves) and, per offset, the following window and its least
    manipulability (rows under ``PLACEMENT_HEADER``)."""
    curves, rows = {}, []
    for dy in offsets_mm:
        cam = cam0.copy()
        cam[1, 3] += dy
        out = reachable_interval(robot, cam, xs, velocity_mm_s=[speed, 0, 0])
        ok = out.reachable
        mm = np.full(len(xs), np.nan)
        mm[ok] = robot.manipulability(out.joints[ok])
        curves[float(dy)] = mm
        inside = (xs >= out.x_min) & (xs <= out.x_max)
        least = float(np.nanmin(mm[inside])) if inside.any() else None
        rows.append([float(dy), out.x_min, out.x_max, least])
    return curves, rows


def robot_records(x_min: float, x_max: float, ik, e_joint: np.ndarray) -> list[dict]:
    """Notebook 06's rows of SUMMARY.md."""
    return [
        summary_row(
            "IRB 2400 reachable following window for the plate (camera x)",
            "measured",
            "mm",
            None,
            x_max - x_min,
            None,
            f"from {x_min:.0f} to {x_max:.0f} mm; the paper gives no working range",
        ),
        summary_row(
            "trajectory IK worst residual along the window",
            "measured",
            "mm",
            None,
            float(ik.position_error_mm.max()),
            None,
            f"{len(ik.joints)} poses",
        ),
        summary_row(
            "camera error from 0.01 deg joint offsets (RMS, worst along the window)",
            "measured",
            "mm",
            None,
            float(np.max(e_joint)),
            None,
            "",
        ),
    ]


# --------------------------------------------------------------------------- the error budget


def error_budget(
    part: Part,
    seeds: Iterable[int],
    methods: Sequence[str] = ("paper", "improved"),
    lighting: Lighting | None = None,
    max_images: int | None = None,
) -> dict[str, dict[str, tuple[float, float]]]:
    """Each error source alone (every other off), none, and all: per method, the pooled mean
    relative speed (mm/s) and mean area error (%)."""
    full = ErrorModel()
    cases = {"none": ErrorModel.none()} | {n: full.only(n) for n in ERROR_SOURCES} | {"all": full}
    seeds = list(seeds)
    keys = [(name, m, s) for name in cases for m in methods for s in seeds]
    tasks = [(part, s, m, cases[name], lighting, max_images) for name, m, s in keys]
    runs = dict(zip(keys, map_tasks(_inspection_task, tasks, desc="error budget"), strict=True))
    out: dict[str, dict[str, tuple[float, float]]] = {m: {} for m in methods}
    for name in cases:
        for m in methods:
            t = pooled_table2([runs[name, m, s] for s in seeds if runs[name, m, s].ok])
            out[m][name] = (t["relative_speed_mm_s"]["average"], t["area_error_percent"]["average"])
    return out


def misalignment_blur(
    part: Part, deltas_deg: Sequence[float], seeds: Iterable[int], max_images: int | None = None
) -> list[float]:
    """The paper method's open-loop relative speed (mm/s) with the belt misaligned by each
    delta and every other source off: what a calibration's rotation error does."""
    seeds = list(seeds)
    tasks = [
        (part, s, "paper", replace(ErrorModel.none(), belt_direction_deg=d), None, max_images)
        for d in deltas_deg
        for s in seeds
    ]
    runs = map_tasks(_inspection_task, tasks, desc="misalignment")
    n = len(seeds)
    return [
        pooled_table2(runs[k * n : (k + 1) * n])["relative_speed_mm_s"]["average"]
        for k in range(len(deltas_deg))
    ]


def budget_rows(results: dict[str, dict[str, tuple[float, float]]]) -> tuple[list, list]:
    header = ["source"] + [f"{m}: {q}" for m in results for q in ("speed (mm/s)", "area (%)")]
    names = list(next(iter(results.values())))
    return header, [[n, *(v for m in results for v in results[m][n])] for n in names]


def budget_shares(results) -> list[str]:
    """Which source dominates each method's relative speed and area error, and by how much
    (speeds of independent sources add roughly in quadrature, the area error linearly)."""
    lines = []
    for m, res in results.items():
        sq = {n: res[n][0] ** 2 for n in ERROR_SOURCES}
        lin = {n: res[n][1] - res["none"][1] for n in ERROR_SOURCES}
        top_speed = max(sq, key=sq.get)
        top_area = max(lin, key=lambda n: abs(lin[n]))
        lines.append(
            f"{m}: relative speed dominated by {top_speed} "
            f"({100 * sq[top_speed] / sum(sq.values()):.0f} %), area error by {top_area} "
            f"({100 * abs(lin[top_area]) / max(sum(abs(v) for v in lin.values()), 1e-12):.0f} %);"
            f" with no error the area reads {res['none'][1]:+.3f} % (the measurement's own bias)"
        )
    return lines


def summary_row(
    quantity: str, kind: str, unit: str, paper_value, reproduced, improved, note: str = ""
) -> dict[str, Any]:
    """One row of a notebook's record for SUMMARY.md."""
    return {
        "quantity": quantity,
        "kind": kind,
        "unit": unit,
        "paper": paper_value,
        "reproduced": reproduced,
        "improved": improved,
        "note": note,
    }
