"""Record and replay of the pick pipelines: run again from the MCAP log alone, in a process
that imports no part of the twin, they send the same commands and the logged judgement gives
the same summary."""

import json
import subprocess
import sys

import pytest

from iiir.pick.log import replay_pick
from iiir.twin.pickcell import run_pick


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    path = tmp_path_factory.mktemp("pick") / "pick.mcap"
    rows, summary = run_pick(30.0, 3, "improved", seed=2, record=path)
    return path, rows, summary


def test_a_replay_sends_the_logged_commands_and_gives_the_summary(logged):
    path, rows, summary = logged
    again = replay_pick(path)
    assert again.commands_match and again.summary == summary and again.rows == rows


def test_a_pick_replay_runs_without_the_twin(logged, tmp_path):
    path, _, summary = logged
    code = (
        "import sys\n"
        "from iiir.cli import main\n"
        f"rc = main(['replay', {str(path)!r}])\n"
        "twin = sorted(m for m in sys.modules if m.startswith('iiir.twin'))\n"
        "sys.exit(rc if not twin else 3)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-1500:]
    got = json.loads(out.stdout)
    assert got["replay"]["commands_match"] and got["xy_error_mm"] == summary["xy_error_mm"]


def test_another_pipeline_needs_its_own_teaching_in_the_log(logged):
    """The improved pipeline's log holds the teaching it asked for, not the paper's gauge."""
    path, _, _ = logged
    with pytest.raises(ValueError, match="side_gauge teaching"):
        replay_pick(path, method="paper")


def test_a_pick_log_cut_short_is_refused(logged, tmp_path):
    path, _, _ = logged
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(ValueError, match="cut short|not an"):
        replay_pick(cut)
