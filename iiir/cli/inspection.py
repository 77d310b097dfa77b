"""The IIIR chain's commands: calibrate, cell, parts, scan, robots, ik, plan, inspect."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from iiir import paper
from iiir.cli.common import (
    DEFAULT_ROBOT,
    EXIT_NOT_OK,
    EXIT_OK,
    InputError,
    emit,
    load_cell,
    parse_vector,
)
from iiir.io import dumps_json, write_json


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from iiir.inspect.calibration import calibrate, parse_noise, read_pairs

    noise = parse_noise(args.noise) if args.noise else None
    if noise is not None and args.method != "weighted":
        raise InputError("--noise applies to --method weighted only")
    p, q = read_pairs(args.pairs)
    cal = calibrate(p, q, args.method, noise_mm=noise, n_boot=args.bootstrap, seed=args.seed)
    emit(cal.to_dict(), args.out)
    return EXIT_OK


def _cmd_simulate_calibration(args: argparse.Namespace) -> int:
    from iiir.inspect.calibration import parse_noise, write_pairs
    from iiir.twin.calibration import CalibrationTwin

    if args.n < 1:
        raise InputError(f"--n must be positive, got {args.n}")
    twin = CalibrationTwin(noise_mm=parse_noise(args.noise)) if args.noise else CalibrationTwin()
    p, q, _ = twin.simulate(args.n, seed=args.seed, layout=args.layout)
    write_pairs(args.out, p, q)
    truth = {"scanner2robot": twin.scanner2robot, "noise_mm": twin.noise_mm, "n": args.n}
    if args.truth:
        write_json(args.truth, truth)
    sys.stdout.write(dumps_json({"pairs": args.out, **truth}))
    return EXIT_OK


def _cmd_parts(args: argparse.Namespace) -> int:
    from iiir.parts.library import list_parts, load_part

    parts = [load_part(name) for name in list_parts()]
    if args.json:
        rows = [
            {
                "name": p.name,
                "description": p.description,
                "mesh": str(p.mesh_path),
                "target_mm": p.target_in_model,
                "normal": p.normal_in_model,
                "standoff_mm": p.standoff_mm,
                "rest": p.rest,
                "yaw_deg": list(p.yaw_range_deg),
            }
            for p in parts
        ]
        sys.stdout.write(dumps_json(rows))
    else:
        width = max(len(p.name) for p in parts)
        for p in parts:
            sys.stdout.write(f"{p.name:{width}s}  {p.description}\n")
    return EXIT_OK


def _cmd_scan(args: argparse.Namespace) -> int:
    from iiir.parts.library import load_part
    from iiir.registration.scan import SCAN_EXTENSIONS
    from iiir.twin.scanner import scan_part

    if not args.out.lower().endswith(SCAN_EXTENSIONS):
        raise InputError(f"--out must end in one of {', '.join(SCAN_EXTENSIONS)}, got {args.out}")
    part = load_part(args.part)
    placement = {}
    for key, value in (("x_mm", args.x), ("y_mm", args.y), ("yaw_deg", args.yaw)):
        if value is not None:
            if not np.isfinite(value):
                raise InputError(f"--{key.split('_')[0]} must be finite")
            placement[key] = value
    cell = load_cell(args.cell)
    if args.scanner == "depth":
        from iiir.twin.depthcam import depth_scan_part

        if cell is not None or args.x is not None or args.y is not None:
            raise InputError(
                "--scanner depth takes a part on a table from a random view: no --cell, --x, --y"
            )
        scan = depth_scan_part(part, seed=args.seed, yaw_deg=args.yaw)
    else:
        from iiir.twin.cell import scanner_for

        scanner = scanner_for(cell) if cell is not None else None
        scan = scan_part(part, seed=args.seed, placement=placement, scanner=scanner)
    path, truth = scan.save(args.out)
    emit(
        {
            "scan": str(path),
            "truth": str(truth),
            "points": len(scan),
            "part": part.name,
            "scanner": args.scanner,
            "placement": scan.placement,
            "model2scanner": scan.model2scanner,
        },
        None,
    )
    return EXIT_OK


def _cmd_cell(args: argparse.Namespace) -> int:
    from iiir.inspect.cell import Cell

    if bool(args.twin) == bool(args.cell):
        raise InputError("give exactly one of --twin or CELL.json")
    if args.truth and not args.twin:
        raise InputError("--truth goes with --twin: the truth is the twin's alone")
    if args.twin:
        from iiir.twin.cell import twin_cell
        from iiir.twin.commission import truth_cell

        cell = truth_cell() if args.truth else twin_cell()
    else:
        cell = Cell.load(args.cell)
    emit(cell.to_dict(), args.out)
    return EXIT_OK


def _cmd_commission(args: argparse.Namespace) -> int:
    if args.twin == "pick":
        from iiir.twin.pickcell import commission_pick_twin

        emit(commission_pick_twin(args.seed).to_dict(), args.out)
        return EXIT_OK
    from iiir.twin.commission import commission_twin

    emit(commission_twin(args.seed).to_dict(), args.out)
    return EXIT_OK


def _cmd_robots(args: argparse.Namespace) -> int:
    from iiir.kinematics.robot import Robot, list_robots

    rows = []
    for name in list_robots():
        r = Robot(name)
        rows.append(
            {
                "name": name,
                "joints": r.joint_names,
                "lower_rad": r.lower,
                "upper_rad": r.upper,
                "max_velocity_rad_s": r.velocity_limits,
            }
        )
    if args.json:
        sys.stdout.write(dumps_json(rows))
    else:
        for row in rows:
            sys.stdout.write(f"{row['name']}  ({len(row['joints'])} joints)\n")
    return EXIT_OK


def _cmd_ik(args: argparse.Namespace) -> int:
    from iiir.io import read_json
    from iiir.kinematics.robot import Robot

    robot = Robot(args.robot)
    data = read_json(args.poses, "poses file")
    if not isinstance(data, dict) or "poses" not in data:
        raise InputError(f"poses file {args.poses} needs a 'poses' list of 4x4 transforms")
    frame = data.get("frame", "flange")
    if frame not in ("flange", "camera"):
        raise InputError(f"'frame' must be 'flange' or 'camera', got {frame!r}")
    try:
        poses = np.asarray(data["poses"], dtype=float)
    except (TypeError, ValueError):
        raise InputError("'poses' must be a list of 4x4 numeric matrices") from None
    result = robot.ik_trajectory(poses, frame)
    out = {"robot": robot.name, "frame": frame, **result.to_dict()}
    emit(out, args.out)
    return EXIT_OK if bool(np.all(result.success)) else EXIT_NOT_OK


def _cmd_plan(args: argparse.Namespace) -> int:
    from iiir.inspect.calibration import Calibration
    from iiir.inspect.cell import Cell
    from iiir.inspect.plan import PLAN_DT_S, PlanSettings, plan_inspection
    from iiir.kinematics.robot import Robot
    from iiir.parts.library import load_part
    from iiir.registration.scan import read_scan

    if bool(args.part) == bool(args.model):
        raise InputError("give exactly one of --part NAME or --model MESH")
    if bool(args.cell) == bool(args.calibration):
        raise InputError("give exactly one of --cell CELL.json or --calibration CAL.json")
    if args.model:
        from pathlib import Path

        path = Path(args.model)
        spec = path if path.suffix == ".json" or path.is_dir() else path.with_name("part.json")
        if not spec.exists():
            raise InputError(
                f"--model {args.model}: no part.json beside it; a plan needs the part's target"
            )
        part = load_part(spec)
    else:
        part = load_part(args.part)
    if args.cell:
        cell = Cell.load(args.cell)
    else:
        # no cell: the calibration alone; the belt's motion from the options (no belt plane,
        # so the registration is the general one)
        cell = Cell(Calibration.load(args.calibration).scanner2robot)
    speed = direction = None
    if cell.belt is None or args.speed is not None:
        speed = paper.BELT_SPEED_MM_S if args.speed is None else args.speed
        if not (np.isfinite(speed) and speed > 0):
            raise InputError(f"--speed must be a positive number of mm/s, got {speed}")
    if cell.belt is None or args.direction is not None:
        direction = parse_vector(args.direction, "--direction") if args.direction else (1, 0, 0)
        if np.linalg.norm(direction) == 0:
            raise InputError("--direction must not be zero")
    x_range = None
    if args.x_range:
        x_range = tuple(parse_vector(args.x_range, "--x-range", 2))
        if not x_range[0] < x_range[1]:
            raise InputError(f"--x-range must be XMIN,XMAX with XMIN < XMAX, got {args.x_range}")
    dt = PLAN_DT_S if args.dt is None else args.dt
    if not (np.isfinite(dt) and dt > 0):
        raise InputError(f"--dt must be a positive number of seconds, got {dt}")
    robot = Robot(args.robot or cell.robot or DEFAULT_ROBOT)
    scan = read_scan(args.scan)
    if args.method == "prior" and cell.belt is None:
        raise InputError("--method prior needs the belt: give --cell with a belt")
    settings = PlanSettings(
        normal=args.normal,
        registration_method=args.method,
        x_range_mm=x_range,
        dt_s=dt,
        seed=args.seed,
        speed_mm_s=speed,
        direction=None if direction is None else np.asarray(direction, float),
    )
    plan = plan_inspection(part, scan.points_in_scanner, cell, robot, settings)
    emit(plan.to_dict(), args.out, warn=True)
    return EXIT_OK if plan.ok else EXIT_NOT_OK


def _cmd_inspect(args: argparse.Namespace) -> int:
    from iiir.parts.library import load_part
    from iiir.twin.camera import Lighting
    from iiir.twin.inspection import run_inspection

    part = load_part(args.part)
    if not part.mark:
        raise InputError(f"part {part.name} has no printed mark to inspect")
    if args.images is not None and args.images < 2:
        raise InputError("--images must be at least 2")
    lighting = Lighting.disturbed() if args.lighting == "disturbed" else Lighting()
    run = run_inspection(
        part,
        seed=args.seed,
        method=args.method,
        lighting=lighting,
        max_images=args.images,
        progress=not args.quiet,
        cell=load_cell(args.cell),
        record=_record_path(args.record),
    )
    return _report_run(run, args.out)


def _record_path(text: str | None):
    if text is None:
        return None
    if not text.lower().endswith(".mcap"):
        raise InputError(f"--record must name an .mcap file, got {text}")
    return text


def _report_run(run, out: str | None, extra: dict | None = None) -> int:
    """An inspection's JSON on stdout and, with ``out``, its files (summary.json, and for a
    run that inspected, the images and images.csv)."""
    from pathlib import Path

    if not run.ok:
        if out:
            write_json(Path(out) / "summary.json", run.summary)
        emit({**run.summary, **(extra or {})}, None)
        return EXIT_NOT_OK
    files = run.save(out) if out else {}
    emit({**run.summary, **(extra or {}), **({"files": files} if files else {})}, None)
    return EXIT_OK


def _cmd_handeye(args: argparse.Namespace) -> int:
    from iiir.inspect.handeye import calibrate_hand_eye, read_set

    emit(calibrate_hand_eye(read_set(args.folder), args.spacing), args.out)
    return EXIT_OK


def _cmd_replay(args: argparse.Namespace) -> int:
    """The logged method run again from the log alone (no twin in this process)."""
    from iiir.inspect.log import replay
    from iiir.mcaplog import log_format
    from iiir.pick import log as pick_log

    if log_format(args.log) == pick_log.FORMAT:
        from iiir.pick.messages import PickCell

        cell = PickCell.load(args.cell) if args.cell else None
        again = pick_log.replay_pick(args.log, cell, args.method)
        emit({**again.summary, "replay": {"commands_match": again.commands_match}}, args.out)
        return EXIT_OK if again.commands_match or args.method or args.cell else EXIT_NOT_OK
    result = replay(args.log, load_cell(args.cell), args.method)
    extra = {
        "replay": {
            "commands_match": result.commands_match,
            "first_mismatch_after_tick": result.first_mismatch,
            "ticks": result.ticks,
        }
    }
    code = _report_run(result.run, args.out, extra)
    return code if result.commands_match or args.method or args.cell else max(code, EXIT_NOT_OK)


#: The commands this module adds (the parser builds only these for one of them).
COMMANDS = (
    "calibrate",
    "simulate-calibration",
    "parts",
    "scan",
    "cell",
    "commission",
    "robots",
    "ik",
    "plan",
    "inspect",
    "handeye",
    "replay",
)


def add_commands(sub) -> None:
    from iiir.inspect.calibration import METHODS as FIT_METHODS
    from iiir.inspect.plan import NORMALS
    from iiir.inspect.run import METHODS as INSPECTION_METHODS
    from iiir.registration import METHODS as REGISTRATION_METHODS

    p = sub.add_parser(
        "calibrate",
        help="fit scanner2robot from calibration pairs (Section 2, Eqs. (1)-(5))",
        description="Fit the scanner-to-robot transform from a CSV of calibration pairs with "
        "header robot_x,robot_y,robot_z,scanner_x,scanner_y,scanner_z (mm) and print it as "
        "JSON with Table 1's residual statistics, a bootstrap covariance and a cross-validation.",
    )
    p.add_argument("pairs", metavar="PAIRS.csv", help="calibration pairs (mm)")
    p.add_argument(
        "--method",
        choices=FIT_METHODS,
        default="lsa",
        help="lsa: the paper's affine least squares (default); rigid: Kabsch; "
        "weighted: rigid, weighted by the scanner's per-axis noise",
    )
    p.add_argument(
        "--noise",
        metavar="SX,SY,SZ",
        help="scanner noise std per scanner axis (mm) for --method weighted; "
        "estimated from the data when not given",
    )
    p.add_argument("--bootstrap", type=int, default=200, help="bootstrap resamples (0: none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap and folds")
    p.add_argument("--out", metavar="FILE.json", help="also write the JSON here")
    p.set_defaults(func=_cmd_calibrate)
    p = sub.add_parser(
        "simulate-calibration",
        help="simulate the paper's calibration experiment and write PAIRS.csv",
        description="Simulate N calibration pairs with the twin's scanner noise (Table 1).",
    )
    p.add_argument("--n", type=int, default=100, help="number of positions (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--layout", choices=("auto", "grid", "random"), default="auto")
    p.add_argument("--noise", metavar="SX,SY,SZ", help="scanner noise per axis (mm)")
    p.add_argument("--out", metavar="PAIRS.csv", required=True)
    p.add_argument("--truth", metavar="FILE.json", help="write the true transform here")
    p.set_defaults(func=_cmd_simulate_calibration)
    p = sub.add_parser("parts", help="list the part library", description="List the parts.")
    p.add_argument("--json", action="store_true", help="print the parts' specs as JSON")
    p.set_defaults(func=_cmd_parts)
    p = sub.add_parser(
        "scan",
        help="scan a part of the library with the scanner twin",
        description="Place a part on the belt under the scanner twin (at random, or as given) "
        "and write its scan (PLY, PCD or XYZ; scanner frame, mm) and, beside it, "
        "<stem>.truth.json with the true model2scanner.",
    )
    p.add_argument("part", metavar="PART", help="a part name (see `iiir parts`)")
    p.add_argument("--seed", type=int, default=0, help="seeds the placement and the noise")
    p.add_argument("--x", type=float, help="x of the centre of mass on the belt (mm)")
    p.add_argument("--y", type=float, help="y of the centre of mass on the belt (mm)")
    p.add_argument("--yaw", type=float, help="turn about the vertical (deg)")
    p.add_argument(
        "--scanner",
        choices=("stereo", "depth"),
        default="stereo",
        help="stereo: the twin's scanner above the belt (default); depth: a depth camera of "
        "the RealSense class viewing the part on a table from a random side, in its own "
        "camera frame (OpenCV axes)",
    )
    p.add_argument(
        "--cell",
        metavar="CELL.json",
        help="mount the stereo scanner twin as this cell describes (its scanner2robot and belt)",
    )
    p.add_argument("--out", required=True, metavar="SCAN.ply")
    p.set_defaults(func=_cmd_scan)
    p = sub.add_parser(
        "cell",
        help="write or check a cell description (cell.json)",
        description="Print the cell description as JSON: with --twin, the twin's commissioned "
        "description (every value measured by iiir commission, with its provenance); with "
        "--twin --truth, the twin's own truth in the same layout, marked as truth, for scoring; "
        "with CELL.json, that file validated.",
    )
    p.add_argument("cell", nargs="?", metavar="CELL.json", help="a cell description to check")
    p.add_argument("--twin", action="store_true", help="the twin's commissioned description")
    p.add_argument("--truth", action="store_true", help="with --twin: the twin's truth")
    p.add_argument("--out", metavar="CELL.json", help="also write the JSON here")
    p.set_defaults(func=_cmd_cell)
    p = sub.add_parser(
        "commission",
        help="commission a cell on the twin: measure every value a method uses",
        description="Run on the twin the procedures an integrator runs, from its sensors' "
        "outputs only: the probe touches (scanner2robot, Eqs. (1)-(5)), a marker on the belt "
        "(plane, direction, speed), a flat plate (the scanner's noise), a checkerboard target "
        "(cv2.calibrateCamera, cv2.calibrateHandEye's five methods, one joint refinement), a "
        "commanded motion (the delays); for Kwon et al.'s pick cell, timed moves (the arm's "
        "move model), touches of the belt (its height), a strobe (the camera's clock), the belt "
        "encoder. Print the cell description with each value's provenance "
        "{kind, procedure, n, std}.",
    )
    p.add_argument(
        "--twin", required=True, choices=("inspection", "pick"), help="the twin's cell to measure"
    )
    p.add_argument("--seed", type=int, default=0, help="seeds every measurement")
    p.add_argument("--out", metavar="CELL.json", help="also write the JSON here")
    p.set_defaults(func=_cmd_commission)
    p = sub.add_parser("robots", help="list the robots", description="List the 6R robots.")
    p.add_argument("--json", action="store_true", help="print joints and limits as JSON")
    p.set_defaults(func=_cmd_robots)
    p = sub.add_parser(
        "ik",
        help="inverse kinematics of a pose trajectory",
        description='Solve IK for POSES.json, {"frame": "flange" | "camera", "poses": [4x4, ...]} '
        "(robot frame, mm; flange = the arm's ROS-Industrial tool0), as one trajectory "
        "(warm-started, one configuration branch). Prints JSON with joints (rad), success, "
        "position_error_mm and orientation_error_rad per pose. Exit status 0: all poses solved; "
        "1: some could not be; 2: bad input.",
    )
    p.add_argument("poses", metavar="POSES.json")
    p.add_argument("--robot", default="abb_irb2400", help="robot name (see `iiir robots`)")
    p.add_argument("--out", metavar="FILE.json", help="also write the JSON here")
    p.set_defaults(func=_cmd_ik)
    p = sub.add_parser(
        "plan",
        help="plan the inspection of a scanned part (Section 3: Eqs. (6)-(11))",
        description="Register the part in the scan, find its target and normal, place the "
        "camera at P'_c = P'_t + d n'_t (Eq. (8)) in the robot frame through the calibration, and "
        "compute the paper's time window (Eqs. (9)-(11)) for the box --x-range and, beside it, the "
        "window the robot allows. Prints JSON with status, target_in_robot, normal_in_robot, "
        "camera_in_robot, t1, t2, speed_mm_s, direction, poses and robot_window. Exit status 0: "
        "ok; 1: no inspection possible (status says why); 2: bad input.",
    )
    p.add_argument("--part", metavar="NAME", help="a part of the library")
    p.add_argument("--model", metavar="MESH", help="a part's mesh with its part.json beside it")
    p.add_argument("--scan", required=True, metavar="SCAN", help="the scan (PLY, PCD, XYZ; S, mm)")
    p.add_argument(
        "--cell",
        metavar="CELL.json",
        help="the cell description: scanner2robot, the belt (plane, direction, speed), scanner, "
        "robot",
    )
    p.add_argument(
        "--calibration",
        metavar="CAL.json",
        help="instead of a cell: scanner2robot alone (no belt plane: general registration; "
        "the belt's motion from --speed and --direction)",
    )
    p.add_argument(
        "--speed",
        type=float,
        metavar="MM_S",
        help="belt speed (default: the cell's; without a cell the paper's 33.8)",
    )
    p.add_argument(
        "--direction",
        metavar="X,Y,Z",
        help="belt direction in R (default: the cell's; without a cell the paper's +X)",
    )
    p.add_argument(
        "--x-range",
        metavar="XMIN,XMAX",
        help="working range of the camera's X in R (mm), the paper's P_x,min, P_x,max "
        "(default: the cell's; without one, the robot's own window only)",
    )
    p.add_argument("--dt", type=float, metavar="S", help="step between poses (s, default 0.1)")
    p.add_argument(
        "--normal",
        choices=NORMALS,
        default="lsa",
        help="the normal: the paper's LSA plane fit (default), noise-weighted, or "
        "the model's carried by the registration",
    )
    p.add_argument(
        "--method",
        choices=tuple(REGISTRATION_METHODS),
        help="the registration method (default: prior with the cell's belt, else general)",
    )
    p.add_argument("--seed", type=int, default=0, help="seeds the registration")
    p.add_argument(
        "--robot",
        help=f"robot name (see `iiir robots`; default: the cell's, else {DEFAULT_ROBOT})",
    )
    p.add_argument("--out", metavar="FILE.json", help="also write the JSON here")
    p.set_defaults(func=_cmd_plan)
    p = sub.add_parser(
        "inspect",
        help="run one complete simulated inline inspection (Sections 2-4, Table 2)",
        description="Scan, calibrate, register, plan, solve IK, execute (with the twin's error "
        "sources), image the mark every 0.5 s from the camera's actual pose and measure it; the "
        "method sees only what a real cell knows. Print Table 2's statistics as JSON and, with "
        "--out, write the images, images.csv and summary.json. Exit status 0: inspected; 1: no "
        "inspection possible (the JSON's status says why); 2: bad input.",
    )
    p.add_argument("--part", default="plate", help="a part with a printed mark (default plate)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--method", choices=INSPECTION_METHODS, default="paper")
    p.add_argument("--images", type=int, help="stop after this many images")
    p.add_argument(
        "--lighting",
        choices=("clean", "disturbed"),
        default="clean",
        help="clean: uniform light and belt (default); disturbed: an illumination gradient, "
        "vignetting, a seam and a stain on the belt, a highlight on the plate, gain drift",
    )
    p.add_argument(
        "--cell",
        metavar="CELL.json",
        help="what the method is told of the cell (default: the twin's commissioned "
        "description); the twin keeps its own truth",
    )
    p.add_argument("--out", metavar="DIR", help="write images, images.csv and summary.json here")
    p.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="log every message the method receives and every command it sends (MCAP)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_inspect)
    p = sub.add_parser(
        "handeye",
        help="eye-in-hand calibration from photos of a dot grid and the flange's poses",
        description="Calibrate a wrist camera from DIR (an industrial_calibration set: "
        "cal_data.yaml naming pose/image pairs, poses in m with quaternions): the grid found "
        "and ordered by its large dot, cv2.calibrateCamera, cv2.calibrateHandEye's five "
        "methods, a joint refinement of the lens, camera2flange and the grid's pose in the "
        "base, and the grid's consistency. JSON: intrinsics, camera2flange and target2base "
        "(4x4, mm), photos [{image, used, residual_px}], spread_mm {mean, worst} of the grid's "
        "centre in the base, OpenCV's five methods beside it, spacing_supported_mm.",
    )
    p.add_argument("folder", metavar="DIR")
    p.add_argument("--spacing", type=float, required=True, metavar="MM", help="dot spacing (mm)")
    p.add_argument("--out", metavar="handeye.json", help="also write the JSON here")
    p.set_defaults(func=_cmd_handeye)
    p = sub.add_parser(
        "replay",
        help="run an inspection's method again from its MCAP log alone",
        description="Read FILE.mcap (written by iiir inspect --record or iiir pick --record), "
        "run the logged method "
        "on the logged messages, told the logged cell (or CELL.json), and compare its "
        "commands with the logged ones. The process imports no part of the twin. Prints the "
        "summary as iiir inspect does, with replay.commands_match; with --out, writes the same "
        "files. Exit status 0: inspected with the logged commands; 1: no inspection, or the "
        "logged method's commands differ; 2: bad input (not a log, a log cut short).",
    )
    p.add_argument("log", metavar="FILE.mcap")
    p.add_argument("--cell", metavar="CELL.json", help="tell the method this cell instead")
    p.add_argument("--method", choices=INSPECTION_METHODS, help="run another method on the log")
    p.add_argument("--out", metavar="DIR", help="write images, images.csv and summary.json here")
    p.set_defaults(func=_cmd_replay)
