"""Kwon et al.'s pick cell: ``iiir grid-calibrate`` and ``iiir pick``."""

from __future__ import annotations

import argparse

import numpy as np

from iiir.cli.common import (
    EXIT_OK,
    InputError,
    emit,
    parse_vector,
)
from iiir.io import write_json

PAIR_COLUMNS = ("pixel_u", "pixel_v", "plane_x", "plane_y")


def _cmd_grid_calibrate(args: argparse.Namespace) -> int:
    from iiir.io import read_numeric_csv
    from iiir.pick import planar

    size = None
    if args.image_size:
        size = tuple(int(v) for v in parse_vector(args.image_size, "--image-size", 2))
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
    emit(out, args.out)
    return EXIT_OK


def _cmd_pick(args: argparse.Namespace) -> int:
    from pathlib import Path

    from iiir.io import write_numeric_csv
    from iiir.pick.messages import PickCell
    from iiir.twin.pickcell import run_pick

    if not 0 < args.speed <= 200:
        raise InputError(f"--speed must be above 0 and at most 200 mm/s, got {args.speed}")
    if args.trials < 1:
        raise InputError(f"--trials must be at least 1, got {args.trials}")
    cell = PickCell.load(args.cell) if args.cell else None
    if args.record is not None and not args.record.lower().endswith(".mcap"):
        raise InputError(f"--record must name an .mcap file, got {args.record}")
    rows, summary = run_pick(
        args.speed, args.trials, args.method, args.seed, cell=cell, record=args.record
    )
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
    emit(summary, None)
    return EXIT_OK


#: The commands this module adds (the parser builds only these for one of them).
COMMANDS = ("grid-calibrate", "pick")


def add_commands(sub) -> None:
    from iiir.pick import kwon, planar

    p = sub.add_parser(
        "grid-calibrate",
        help="fit an image-to-plane map from pixel/plane pairs (Kwon et al.)",
        description="Fit a planar map from PAIRS.csv (header pixel_u,pixel_v,plane_x,plane_y; "
        "pixels and mm): grid (Kwon's per-block scale factors), affine, homography, or camera "
        "(a homography after the lens model estimated from the pairs, which needs --image-size, "
        "and a smooth residual correction). JSON: method, the map's parameters, residuals_mm "
        "(mean, worst); with --check, check_mm on pairs that were not fitted.",
    )
    p.add_argument("pairs", metavar="PAIRS.csv")
    p.add_argument("--method", choices=planar.METHODS, default="homography")
    p.add_argument("--image-size", metavar="W,H", help="the image's size (px)")
    p.add_argument("--focal-px", type=float, help="camera: hold the lens's focal length (px)")
    p.add_argument("--check", metavar="HELDOUT.csv", help="pairs to check the map on")
    p.add_argument("--out", metavar="F", help="also write the JSON here")
    p.set_defaults(func=_cmd_grid_calibrate)
    p = sub.add_parser(
        "pick",
        help="run vision-guided picks from the moving belt on the twin (Kwon et al.)",
        description="Teach the twin of Kwon's cell, then pick one part per trial from the belt "
        "with the paper's pipeline or the improved one; the twin judges each pick against its "
        "truth. JSON: trials, picked, xy_error_mm and z_error_mm (mean, std, worst); with --out, "
        "trials.csv and summary.json.",
    )
    p.add_argument("--speed", type=float, default=30.0, help="belt speed (mm/s; default 30)")
    p.add_argument("--trials", type=int, default=35)
    p.add_argument("--method", choices=tuple(kwon.PIPELINES), default="paper")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--cell",
        metavar="PICK.json",
        help="what the pipeline is told of the cell (default: the twin's commissioned one)",
    )
    p.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="log the pipeline's messages and commands (MCAP; replay with iiir replay)",
    )
    p.add_argument("--out", metavar="DIR")
    p.set_defaults(func=_cmd_pick)
