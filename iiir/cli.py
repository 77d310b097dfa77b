"""The ``iiir`` command line.

Every subcommand prints its JSON result on stdout and, with ``--out``, also
writes it (atomically). Bad input exits with status 2 and one line on stderr
naming the problem; no traceback, no output file.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

import numpy as np

from .io import dumps_json, write_json

EXIT_OK, EXIT_NOT_OK, EXIT_BAD_INPUT = 0, 1, 2


class InputError(ValueError):
    """Bad input on the command line (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


def _emit(result: dict, out: str | None) -> None:
    if out:
        write_json(out, result)
    sys.stdout.write(dumps_json(result))


# --------------------------------------------------------------------------- calibration


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .calibration import calibrate, parse_noise, read_pairs

    noise = parse_noise(args.noise) if args.noise else None
    if noise is not None and args.method != "weighted":
        raise InputError("--noise applies to --method weighted only")
    p, q = read_pairs(args.pairs)
    cal = calibrate(p, q, args.method, noise_mm=noise, n_boot=args.bootstrap, seed=args.seed)
    _emit(cal.to_dict(), args.out)
    return EXIT_OK


def _cmd_simulate_calibration(args: argparse.Namespace) -> int:
    from .calibration import CalibrationTwin, parse_noise, write_pairs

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
        help="fit scanner2robot from calibration pairs (Section 2, Eqs. 1-5)",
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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        with np.errstate(all="ignore"):
            return func(args)
    except (ValueError, OSError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        sys.stderr.write(f"iiir {args.command}: error: {message}\n")
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
