"""The command line builds one system's commands for one of them: each module's COMMANDS is
exactly what its parser adds, and a station or the supervisor starts without the heavy
imports of the other systems."""

import subprocess
import sys

from iiir.cli import SYSTEMS, build_parser
from iiir.cli.common import Parser


def test_each_systems_commands_are_what_it_adds():
    for system in SYSTEMS:
        parser = Parser(prog="iiir")
        sub = parser.add_subparsers(dest="command", parser_class=Parser)
        system.add_commands(sub)
        assert set(sub.choices) == set(system.COMMANDS), system.__name__
    names = [c for s in SYSTEMS for c in s.COMMANDS]
    assert len(names) == len(set(names))
    full = build_parser()
    assert set(full._subparsers._group_actions[0].choices) == set(names)


def test_the_lines_commands_start_without_torch_open3d_or_the_twin():
    code = (
        "import sys\n"
        "from iiir.cli import build_parser\n"
        "build_parser('supervise').parse_args(['status', '--db', 'x'])\n"
        "heavy = [m for m in ('torch', 'open3d', 'iiir.twin', 'iiir.registration') "
        "if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
