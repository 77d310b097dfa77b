"""Shared helper of the command-line tests."""

from iiir.cli import main


def run(argv):
    """The exit status of ``iiir ARGV``, whether main returns it or argparse exits."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code
