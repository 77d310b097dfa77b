"""The ``iiir`` command line.

Every subcommand prints its JSON result on stdout and, with ``--out``, also
writes it (atomically). Bad input exits with status 2 and one line on stderr
naming the problem; no traceback, no output file.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from iiir import paper
from iiir.io import dumps_json, write_json
from iiir.twin.cell import scanner_for, twin_cell

EXIT_OK, EXIT_NOT_OK, EXIT_BAD_INPUT = 0, 1, 2
#: The robot of commands that need one when neither the command line nor the cell names it.
DEFAULT_ROBOT = "abb_irb2400"


class InputError(ValueError):
    """Bad input on the command line (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


_pending: list[str] = []
_warnings_source: list[list[str]] = []


def _emit(result: dict, out: str | None, warn: bool = False) -> None:
    """Write the result (``--out``) and queue it for stdout; with ``warn``, Open3D's console
    messages of the run so far are listed under ``warnings``."""
    if warn and isinstance(result, dict):
        listed = list(result.get("warnings") or [])
        native = _warnings_source[-1] if _warnings_source else []
        result = {**result, "warnings": listed + [w for w in native if w not in listed]}
    if out:
        write_json(out, result)
    _pending.append(dumps_json(result))


def _load_cell(path: str | None):
    from iiir.inspect.cell import Cell

    return Cell.load(path) if path else None


# --------------------------------------------------------------------------- calibration


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from iiir.inspect.calibration import calibrate, parse_noise, read_pairs

    noise = parse_noise(args.noise) if args.noise else None
    if noise is not None and args.method != "weighted":
        raise InputError("--noise applies to --method weighted only")
    p, q = read_pairs(args.pairs)
    cal = calibrate(p, q, args.method, noise_mm=noise, n_boot=args.bootstrap, seed=args.seed)
    _emit(cal.to_dict(), args.out)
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


# --------------------------------------------------------------------------- parts, scans, poses


def _parse_vector(text: str, name: str, n: int = 3) -> np.ndarray:
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise InputError(f"{name} must be {n} comma-separated numbers, got {text!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be {n} comma-separated finite numbers, got {text!r}")
    return v


def _parse_viewpoints(text: str) -> np.ndarray:
    """``X,Y,Z`` or ``X,Y,Z;X,Y,Z``: the scanner's optical centre(s) in the scan frame (mm)."""
    return np.array([_parse_vector(v, "--viewpoint") for v in text.split(";") if v.strip()])


def _cmd_parts(args: argparse.Namespace) -> int:
    from iiir.parts import list_parts, load_part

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
    from iiir.parts import load_part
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
    cell = _load_cell(args.cell)
    if args.scanner == "depth":
        from iiir.twin.depthcam import depth_scan_part

        if cell is not None or args.x is not None or args.y is not None:
            raise InputError(
                "--scanner depth takes a part on a table from a random view: no --cell, --x, --y"
            )
        scan = depth_scan_part(part, seed=args.seed, yaw_deg=args.yaw)
    else:
        scanner = scanner_for(cell) if cell is not None else None
        scan = scan_part(part, seed=args.seed, placement=placement, scanner=scanner)
    path, truth = scan.save(args.out)
    _emit(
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


def _noise_option(value: float | None, cell) -> float | None:
    """``--noise``: the scanner's depth noise when known; 0 or absent without a cell's noise
    model: unknown, estimated from the scan."""
    if value is None:
        return None if cell is None else cell.depth_noise_mm
    if value == 0:
        return None
    if not (np.isfinite(value) and value > 0):
        raise InputError(f"--noise must be a positive number of mm (or 0), got {value}")
    return float(value)


def _viewpoint_option(text: str | None, cell, points: np.ndarray) -> np.ndarray | None:
    """``--viewpoint``, else the cell's scanner cameras, else None (estimated from the scan)."""
    if text:
        v = _parse_viewpoints(text)
        if not len(v):
            raise InputError("--viewpoint needs X,Y,Z (or X,Y,Z;X,Y,Z for a stereo pair)")
        centre = points.mean(axis=0)
        size = float(np.linalg.norm(np.ptp(points, axis=0)))
        with np.errstate(over="ignore", invalid="ignore"):
            far = np.linalg.norm(v - centre, axis=1)
        if np.any(far < 0.05 * size) or np.any(far > 1e4 * max(size, 1e-9)):
            raise InputError(
                f"--viewpoint {text!r} must lie outside the scan and within 10^4 scan sizes of "
                f"it (the scan is {size:.3g} across, centred at {np.round(centre, 1).tolist()})"
            )
        return v
    if cell is not None and cell.viewpoints_in_scanner is not None:
        return cell.viewpoints_in_scanner
    return None


def _cmd_register(args: argparse.Namespace) -> int:
    from iiir.registration import load_model, register
    from iiir.registration.scan import read_scan

    if args.voxel is not None and not (np.isfinite(args.voxel) and args.voxel > 0):
        raise InputError(f"--voxel must be a positive number of mm, got {args.voxel}")
    cell = _load_cell(args.cell)
    model = load_model(args.model)
    scan = read_scan(args.scan)
    b2s = cell.belt2scanner() if cell is not None else None
    if args.method == "prior" and b2s is None:
        raise InputError("--method prior needs the belt: give --cell with a belt")
    result = register(
        model,
        scan.points_in_scanner,
        args.method,
        voxel_size=args.voxel,
        seed=args.seed,
        belt2scanner=b2s,
        viewpoint=_viewpoint_option(args.viewpoint, cell, scan.points_in_scanner),
        noise_mm=_noise_option(args.noise, cell),
    )
    out = result.to_dict()
    out["scan"] = {**out["scan"], "points_nan": scan.points_nan}
    _emit(out, args.out, warn=True)
    return EXIT_OK if result.status == "ok" else EXIT_NOT_OK


def _cmd_cell(args: argparse.Namespace) -> int:
    from iiir.inspect.cell import Cell

    if bool(args.twin) == bool(args.cell):
        raise InputError("give exactly one of --twin or CELL.json")
    cell = twin_cell() if args.twin else Cell.load(args.cell)
    _emit(cell.to_dict(), args.out)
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
    _emit(out, args.out)
    return EXIT_OK if bool(np.all(result.success)) else EXIT_NOT_OK


def _cmd_plan(args: argparse.Namespace) -> int:
    from iiir.inspect.calibration import Calibration
    from iiir.inspect.cell import Cell
    from iiir.inspect.plan import PLAN_DT_S, PlanSettings, plan_inspection
    from iiir.kinematics.robot import Robot
    from iiir.parts import load_part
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
        direction = _parse_vector(args.direction, "--direction") if args.direction else (1, 0, 0)
        if np.linalg.norm(direction) == 0:
            raise InputError("--direction must not be zero")
    x_range = None
    if args.x_range:
        x_range = tuple(_parse_vector(args.x_range, "--x-range", 2))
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
    _emit(plan.to_dict(), args.out, warn=True)
    return EXIT_OK if plan.ok else EXIT_NOT_OK


def _cmd_inspect(args: argparse.Namespace) -> int:
    from iiir.io import write_json
    from iiir.parts import load_part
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
        cell=_load_cell(args.cell),
    )
    if not run.ok:
        if args.out:
            from pathlib import Path

            write_json(Path(args.out) / "summary.json", run.summary)
        _emit(run.summary, None)
        return EXIT_NOT_OK
    files = run.save(args.out) if args.out else {}
    _emit({**run.summary, **({"files": files} if files else {})}, None)
    return EXIT_OK


# --------------------------------------------------------------------------- Kwon's pick cell

PAIR_COLUMNS = ("pixel_u", "pixel_v", "plane_x", "plane_y")


def _cmd_grid_calibrate(args: argparse.Namespace) -> int:
    from iiir.io import read_numeric_csv
    from iiir.pick import planar

    size = None
    if args.image_size:
        size = tuple(int(v) for v in _parse_vector(args.image_size, "--image-size", 2))
        if min(size) <= 0 or any(float(v) != int(v) for v in size):
            raise InputError(f"--image-size must be two positive integers, got {args.image_size}")
    pairs = read_numeric_csv(args.pairs, PAIR_COLUMNS, "pairs file")
    m = planar.fit_planar(
        args.method, pairs[:, :2], pairs[:, 2:], image_size=size, focal_px=args.focal_px
    )
    res = planar.errors_mm(m, pairs[:, :2], pairs[:, 2:])
    out = {
        **m.to_dict(),
        "pairs": len(pairs),
        "residuals_mm": {"mean": float(res.mean()), "worst": float(res.max())},
    }
    if args.check:
        held = read_numeric_csv(args.check, PAIR_COLUMNS, "check file")
        if size is not None:
            planar.check_inside(held[:, :2], size)
        err = planar.errors_mm(m, held[:, :2], held[:, 2:])
        out["check_mm"] = {"mean": float(err.mean()), "worst": float(err.max()), "pairs": len(held)}
    _emit(out, args.out)
    return EXIT_OK


def _cmd_pick(args: argparse.Namespace) -> int:
    from pathlib import Path

    from iiir.io import write_json, write_numeric_csv
    from iiir.studies.pick import run_pick

    if not 0 < args.speed <= 200:
        raise InputError(f"--speed must be above 0 and at most 200 mm/s, got {args.speed}")
    if args.trials < 1:
        raise InputError(f"--trials must be at least 1, got {args.trials}")
    rows, summary = run_pick(args.speed, args.trials, args.method, args.seed)
    if args.out:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise InputError(f"--out {out} is a file, not a folder")
        out.mkdir(parents=True, exist_ok=True)
        cols = list(rows[0])
        write_numeric_csv(
            out / "trials.csv",
            cols,
            np.array([[float(r[c]) for c in cols] for r in rows]),
            fmt="%.6g",
        )
        write_json(out / "summary.json", summary)
    _emit(summary, None)
    return EXIT_OK


# --------------------------------------------------------------------------- the supervisor


def _cmd_station(args: argparse.Namespace) -> int:
    import asyncio

    from iiir.line.plant import load_plant
    from iiir.line.station import serve_stations
    from iiir.twin.plant import cell_work

    plant = load_plant(args.config)
    names = [n.strip() for n in args.name.split(",") if n.strip()]
    for n in names:
        plant.station(n)
    if args.seconds is not None and args.seconds <= 0:
        raise InputError(f"--for must be positive, got {args.seconds}")
    try:
        asyncio.run(serve_stations(plant, names, cell_work, args.seconds))
    except KeyboardInterrupt:
        pass
    except OSError as exc:
        raise InputError(f"cannot serve {args.name}: {exc.strerror or exc}") from None
    return EXIT_OK


def _cmd_supervise(args: argparse.Namespace) -> int:
    from iiir.line.plant import load_plant
    from iiir.line.supervisor import supervise

    plant = load_plant(args.config)
    if args.seconds is not None and args.seconds <= 0:
        raise InputError(f"--for must be positive, got {args.seconds}")
    code = supervise(plant, args.db, args.seconds)
    from iiir.line.statusdb import read_status

    _emit(read_status(args.db, events=0)["parts"], None)
    return EXIT_OK if code == 0 else EXIT_NOT_OK


def _cmd_status(args: argparse.Namespace) -> int:
    from iiir.line.statusdb import read_status

    _emit(read_status(args.db, events=args.events), None)
    return EXIT_OK


# --------------------------------------------------------------------------- signatures


def _cmd_signature_train(args: argparse.Namespace) -> int:
    from iiir import signatures as sig

    files = sig.read_training_images(args.folder)
    images = {name: [sig.read_image(p) for p in paths] for name, paths in files.items()}
    for name, paths in files.items():
        for p, img in zip(paths, images[name], strict=True):
            try:
                sig.blob_from_image(img, descriptors=False)
            except ValueError as exc:
                raise InputError(f"{p}: {exc}") from None
    if len(images) < 2:
        raise InputError("training needs at least two objects, to calibrate what is void")
    model = sig.train(images, target_void=args.target_void)
    model.save(args.out)
    _emit(model.summary() | {"model": str(args.out)}, None)
    return EXIT_OK


def _cmd_signature_recognize(args: argparse.Namespace) -> int:
    from iiir import signatures as sig

    if args.method != "paper" and (args.tolerance is not None or args.verification is not None):
        raise InputError("--tolerance and --verification apply to --method paper")
    if args.tolerance is not None and not args.tolerance >= 0:
        raise InputError(f"--tolerance must be a share >= 0, got {args.tolerance}")
    verification = sig.DEFAULT_VERIFICATION if args.verification is None else args.verification
    if not 0.0 <= verification <= 100.0:
        raise InputError(f"--verification must be 0 to 100, got {verification}")
    model = sig.SignatureModel.load(args.model)
    out = []
    for path in args.images:
        try:
            rec = model.recognize(sig.read_image(path), args.method, args.tolerance, verification)
        except ValueError as exc:
            text = str(exc)
            raise InputError(text if path in text else f"{path}: {text}") from None
        out.append(rec.to_dict(path))
    _emit(out, None)
    return EXIT_OK


# --------------------------------------------------------------------------- wiring


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="iiir",
        description="Inline inspection with an industrial robot: the paper's methods on a "
        "digital twin of scanner, conveyor, robot and camera (mm, s).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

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
        choices=("lsa", "rigid", "weighted"),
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
        "register",
        help="find the part's pose in a scan (Section 3, Eq. (7))",
        description="Register MODEL (a part name, a mesh or a point cloud, in the scan's units) "
        "to SCAN (PLY, PCD or XYZ, in its scanner's frame) and print JSON with status, "
        "model2scanner, fitness, inlier_rmse_mm, symmetries, candidates and warnings. Without a "
        "cell (or with a cell without a belt) the general method runs, on scans of any scanner "
        "in any frame; with a cell's belt, the belt prior. Exit status 0: ok; 1: failed or "
        "ambiguous; 2: bad input.",
    )
    p.add_argument("model", metavar="MODEL")
    p.add_argument("scan", metavar="SCAN")
    p.add_argument(
        "--cell",
        metavar="CELL.json",
        help="the cell description: its belt (for the belt prior), scanner noise and cameras",
    )
    p.add_argument(
        "--method",
        choices=("general", "prior", "fast", "paper"),
        help="general: view search, any scanner (default without a belt); prior: belt prior "
        "(default with the cell's belt); fast: FPFH + FGR; paper: FPFH + RANSAC + ICP",
    )
    p.add_argument(
        "--voxel",
        type=float,
        help="coarse voxel size (the scan's units; default 1/40 of the model's size)",
    )
    p.add_argument("--seed", type=int, default=0, help="seeds every random choice")
    p.add_argument(
        "--viewpoint",
        metavar="X,Y,Z[;X,Y,Z]",
        help="the scanner's camera centre(s) in the scan frame; default: the cell's cameras, "
        "else the scan frame's origin when the scan faces it, else estimated from the scan",
    )
    p.add_argument(
        "--noise",
        type=float,
        metavar="MM",
        help="the scanner's per-point depth noise std; default: the cell's scanner noise, else "
        "estimated from the scan (0: estimate it)",
    )
    p.add_argument("--out", metavar="FILE.json", help="also write the JSON here")
    p.set_defaults(func=_cmd_register)

    p = sub.add_parser(
        "cell",
        help="write or check a cell description (cell.json)",
        description="Print the cell description as JSON: with --twin, the twin's own "
        "(scanner2robot from the bundled calibration run, the belt, the scanner's noise and "
        "cameras, the robot); with CELL.json, that file validated.",
    )
    p.add_argument("cell", nargs="?", metavar="CELL.json", help="a cell description to check")
    p.add_argument("--twin", action="store_true", help="the twin's own cell description")
    p.add_argument("--out", metavar="CELL.json", help="also write the JSON here")
    p.set_defaults(func=_cmd_cell)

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
        choices=("lsa", "weighted", "model"),
        default="lsa",
        help="the normal: the paper's LSA plane fit (default), noise-weighted, or "
        "the model's carried by the registration",
    )
    p.add_argument(
        "--method",
        choices=("general", "prior", "fast", "paper"),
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
    p.add_argument("--method", choices=("paper", "improved"), default="paper")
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
        help="simulate this cell: the twin's scanner mounted at its scanner2robot, its belt",
    )
    p.add_argument("--out", metavar="DIR", help="write images, images.csv and summary.json here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_inspect)
    p = sub.add_parser(
        "grid-calibrate",
        help="fit an image-to-plane map from pixel/plane pairs (seed 001, Kwon et al.)",
        description="Fit a planar map from PAIRS.csv (header pixel_u,pixel_v,plane_x,plane_y; "
        "pixels and mm): grid (Kwon's per-block scale factors), affine, homography, or camera "
        "(a homography after the lens model estimated from the pairs, which needs --image-size, "
        "and a smooth residual correction). JSON: method, the map's parameters, residuals_mm "
        "(mean, worst); with --check, check_mm on pairs that were not fitted.",
    )
    p.add_argument("pairs", metavar="PAIRS.csv")
    p.add_argument(
        "--method", choices=("grid", "affine", "homography", "camera"), default="homography"
    )
    p.add_argument("--image-size", metavar="W,H", help="the image's size (px)")
    p.add_argument("--focal-px", type=float, help="camera: hold the lens's focal length (px)")
    p.add_argument("--check", metavar="HELDOUT.csv", help="pairs to check the map on")
    p.add_argument("--out", metavar="F", help="also write the JSON here")
    p.set_defaults(func=_cmd_grid_calibrate)

    p = sub.add_parser(
        "pick",
        help="run vision-guided picks from the moving belt on the twin (seed 001, Kwon et al.)",
        description="Teach the twin of Kwon's cell, then pick one part per trial from the belt "
        "with the paper's pipeline or the improved one; the twin judges each pick against its "
        "truth. JSON: trials, picked, xy_error_mm and z_error_mm (mean, std, worst); with --out, "
        "trials.csv and summary.json.",
    )
    p.add_argument("--speed", type=float, default=30.0, help="belt speed (mm/s; default 30)")
    p.add_argument("--trials", type=int, default=35)
    p.add_argument("--method", choices=("paper", "improved"), default="paper")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", metavar="DIR")
    p.set_defaults(func=_cmd_pick)

    p = sub.add_parser(
        "station",
        help="serve a station of the plant over OPC UA (seed 001, section 7)",
        description="Serve one station of PLANT.yaml (or several, comma-separated) at its "
        "endpoint: its variables and signals, and the methods Abort, Kill, Detach, Execute and "
        "Call; Execute('process', ...) runs its twin cell's work on a part. Authenticated users "
        "only; secrets are generated beside the plant file at first use.",
    )
    p.add_argument("--config", metavar="PLANT.yaml", required=True)
    p.add_argument("--name", required=True, help="the station's name (or names, a,b,c)")
    p.add_argument("--for", dest="seconds", type=float, help="stop after this many seconds")
    p.set_defaults(func=_cmd_station)

    p = sub.add_parser(
        "supervise",
        help="supervise the plant's stations and run its batch (seed 001, section 7)",
        description="Connect to every station of PLANT.yaml, follow their variables "
        "(subscriptions: periodic or permanent), detect lost and stalled stations by keepalive, "
        "turn changes into the rules' actions, run the batch of parts through the stations, "
        "taking over a failed station's parts, and record everything in STATUS.sqlite. Exit "
        "status 0 when every part of the batch is done; 1 when --for runs out first; 2 on bad "
        "input. A supervisor restarted on the same database goes on with the batch.",
    )
    p.add_argument("--config", metavar="PLANT.yaml", required=True)
    p.add_argument("--db", metavar="STATUS.sqlite", required=True)
    p.add_argument("--for", dest="seconds", type=float, help="give up after this many seconds")
    p.set_defaults(func=_cmd_supervise)

    p = sub.add_parser(
        "status",
        help="print the status database as JSON",
        description="Print STATUS.sqlite: parts (total, done, in_flight, queued, lost), "
        "stations (name, state), and the latest events and actions.",
    )
    p.add_argument("--db", metavar="STATUS.sqlite", required=True)
    p.add_argument("--events", type=int, default=200, help="how many events and actions")
    p.set_defaults(func=_cmd_status)

    p = sub.add_parser(
        "signature",
        help="train and recognize parts by shape signatures (seed 001, section 6)",
        description="Signature analysis (Borangiu et al.): train on silhouettes, recognize "
        "parts by name or void.",
    )
    ssub = p.add_subparsers(dest="action", metavar="ACTION", parser_class=_Parser)
    ssub.required = True
    q = ssub.add_parser(
        "train",
        help="train a model from a folder of silhouettes",
        description="Train both recognizers on DIR (one sub-folder per object, or images "
        "named CLASS-N.png) and calibrate what is void by leave-one-out; write MODEL.json.",
    )
    q.add_argument("folder", metavar="DIR")
    q.add_argument("--out", metavar="MODEL.json", required=True, help="the model file")
    q.add_argument(
        "--target-void",
        type=float,
        default=None,
        help="share of unknown objects the calibration returns void (default 0.92)",
    )
    q.set_defaults(func=_cmd_signature_train)
    q = ssub.add_parser(
        "recognize",
        help="recognize the part in each image",
        description="Recognize the largest blob of each image: JSON with image, name (null: "
        "void), class, score and, for the paper's method, in_tolerance_percent.",
    )
    q.add_argument("model", metavar="MODEL.json")
    q.add_argument("images", metavar="IMAGE", nargs="+")
    q.add_argument("--method", choices=("paper", "improved"), default="improved")
    q.add_argument(
        "--tolerance", type=float, help="paper: ruler tolerance, a share of the trained value"
    )
    q.add_argument(
        "--verification", type=float, help="paper: percentage of rulers in range (default 95)"
    )
    q.set_defaults(func=_cmd_signature_recognize)
    return parser


#: Options whose value is a comma-separated list that may start with a minus sign.
_VECTOR_OPTIONS = ("--x-range", "--direction", "--viewpoint", "--noise", "--x", "--y", "--yaw")


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--x-range -300,300`` -> ``--x-range=-300,300`` (argparse would take -300 for an option)."""
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in _VECTOR_OPTIONS:
            value = next(it, None)
            out.append(arg if value is None else f"{arg}={value}")
        else:
            out.append(arg)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from iiir.registration.native import collect_warnings

    parser = build_parser()
    args = parser.parse_args(_join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    func: Callable[[argparse.Namespace], int] = args.func
    _pending.clear()
    try:
        with collect_warnings() as native, np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # libraries' own warnings stay off stderr
            _warnings_source.append(native)
            try:
                code = func(args)
            finally:
                _warnings_source.pop()
    except (ValueError, OSError, np.linalg.LinAlgError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        command = " ".join(x for x in (args.command, getattr(args, "action", None)) if x)
        sys.stderr.write(f"iiir {command}: error: {message}\n")
        return EXIT_BAD_INPUT
    for text in _pending:
        sys.stdout.write(text)
    _pending.clear()
    return code


if __name__ == "__main__":
    sys.exit(main())
