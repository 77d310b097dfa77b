"""What every subcommand shares: exit codes, the one-line error, the JSON output."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from iiir.io import dumps_json, write_json

EXIT_OK, EXIT_NOT_OK, EXIT_BAD_INPUT = 0, 1, 2


#: The robot of commands that need one when neither the command line nor the cell names it.
DEFAULT_ROBOT = "abb_irb2400"


class InputError(ValueError):
    """Bad input on the command line (exit status 2)."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


pending: list[str] = []


warnings_source: list[list[str]] = []


def emit(result: dict, out: str | None, warn: bool = False) -> None:
    """Write the result (``--out``) and queue it for stdout; with ``warn``, Open3D's console
    messages of the run so far are listed under ``warnings``."""
    if warn and isinstance(result, dict):
        listed = list(result.get("warnings") or [])
        native = warnings_source[-1] if warnings_source else []
        result = {**result, "warnings": listed + [w for w in native if w not in listed]}
    if out:
        write_json(out, result)
    pending.append(dumps_json(result))


def load_cell(path: str | None):
    from iiir.inspect.cell import Cell

    return Cell.load(path) if path else None


def parse_vector(text: str, name: str, n: int = 3) -> np.ndarray:
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise InputError(f"{name} must be {n} comma-separated numbers, got {text!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be {n} comma-separated finite numbers, got {text!r}")
    return v


def parse_viewpoints(text: str) -> np.ndarray:
    """``X,Y,Z`` or ``X,Y,Z;X,Y,Z``: the scanner's optical centre(s) in the scan frame (mm)."""
    return np.array([parse_vector(v, "--viewpoint") for v in text.split(";") if v.strip()])


#: Options whose value is a comma-separated list that may start with a minus sign.
_VECTOR_OPTIONS = ("--x-range", "--direction", "--viewpoint", "--noise", "--x", "--y", "--yaw")


def join_negative_values(argv: list[str]) -> list[str]:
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
