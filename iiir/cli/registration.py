"""``iiir register``: a part's pose in a scan (Section 3, Eq. (7))."""

from __future__ import annotations

import argparse

import numpy as np

from iiir.cli.common import (
    EXIT_NOT_OK,
    EXIT_OK,
    InputError,
    emit,
    load_cell,
    parse_viewpoints,
)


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
        v = parse_viewpoints(text)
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
    cell = load_cell(args.cell)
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
    emit(out, args.out, warn=True)
    return EXIT_OK if result.status == "ok" else EXIT_NOT_OK


#: The commands this module adds (the parser builds only these for one of them).
COMMANDS = ("register",)


def add_commands(sub) -> None:
    from iiir.registration import METHODS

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
        choices=tuple(METHODS),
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
