"""The ``iiir`` command line: one module per system, each parser beside its handlers.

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

from iiir.cli import inspection, line, pick, registration, signatures
from iiir.cli.common import (
    EXIT_BAD_INPUT,
    Parser,
    join_negative_values,
    pending,
    warnings_source,
)

SYSTEMS = (inspection, registration, pick, signatures, line)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line's parser: every system's commands, or, for ``command``, only its
    system's (a station or the supervisor then starts without the registration's, the
    kinematics' and the twin's imports that other systems' option choices need)."""
    parser = Parser(
        prog="iiir",
        description="Inline inspection with an industrial robot: the paper's methods on a "
        "digital twin of scanner, conveyor, robot and camera (mm, s).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    systems = [s for s in SYSTEMS if command in s.COMMANDS] or SYSTEMS
    for system in systems:
        system.add_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from iiir.native import collect_warnings

    argv = join_negative_values(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    pending.clear()
    try:
        with collect_warnings() as native, np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # libraries' own warnings stay off stderr
            warnings_source.append(native)
            try:
                code = func(args)
            finally:
                warnings_source.pop()
    except (ValueError, OSError, np.linalg.LinAlgError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        command = " ".join(x for x in (args.command, getattr(args, "action", None)) if x)
        sys.stderr.write(f"iiir {command}: error: {message}\n")
        return EXIT_BAD_INPUT
    for text in pending:
        sys.stdout.write(text)
    pending.clear()
    return code


if __name__ == "__main__":
    sys.exit(main())
