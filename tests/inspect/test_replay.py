"""Record and replay: the method runs again from its MCAP log alone, in a process that never
imports the twin, and gives the same summary, bit for bit, and the same commands.

This is the knowledge boundary's proof: if the method read anything of the twin but its
messages, a replay without the twin could not reproduce it."""

import json
import subprocess
import sys

import numpy as np
import pytest

from iiir.inspect.log import Recorder, read_log, replay
from iiir.io import dumps_json
from iiir.parts.library import load_part
from iiir.twin.inspection import run_inspection


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    folder = tmp_path_factory.mktemp("log")
    path = folder / "run.mcap"
    run = run_inspection(load_part("plate"), seed=2, method="improved", max_images=3, record=path)
    return path, run


def test_a_replay_gives_the_recorded_summary_and_commands(logged, tmp_path):
    path, run = logged
    again = replay(path)
    assert again.commands_match and again.first_mismatch is None and again.ticks > 100
    assert dumps_json(again.run.summary) == dumps_json(run.summary)
    np.testing.assert_array_equal(again.run.areas_mm2, run.areas_mm2)


def test_a_replay_in_a_process_without_the_twin(logged, tmp_path):
    path, run = logged
    run.save(tmp_path / "recorded")
    code = (
        "import sys\n"
        "from iiir.cli import main\n"
        f"rc = main(['replay', {str(path)!r}, '--out', {str(tmp_path / 'replayed')!r}])\n"
        "twin = sorted(m for m in sys.modules if m.startswith('iiir.twin'))\n"
        "print('TWIN', twin, 'RC', rc, file=sys.stderr)\n"
        "sys.exit(rc if not twin else 3)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "TWIN [] RC 0" in out.stderr
    recorded = (tmp_path / "recorded" / "summary.json").read_bytes()
    assert (tmp_path / "replayed" / "summary.json").read_bytes() == recorded
    assert json.loads(out.stdout)["replay"]["commands_match"] is True


def test_the_replay_reads_the_log_not_anything_else(logged, tmp_path):
    """A log whose inspection images are altered gives another answer: the replayed method
    measures what the log holds."""
    path, run = logged
    log = read_log(path, tmp_path)
    altered = tmp_path / "altered.mcap"
    rec = Recorder(altered)
    rec.knowledge(log.knowledge, log.method, log.max_images)
    for c in log.commands.get(-1, []):
        rec.command(c, -1)
    for tick in log.ticks:
        frames = [
            type(f)(
                f.t,
                np.roll(f.image, 3, axis=1) if f.inspection else f.image,
                f.origin_px,
                f.inspection,
            )
            for f in tick.frames
        ]
        rec.tick(type(tick)(tick.index, tick.t, tick.joints, frames))
        for c in log.commands.get(tick.index, []):
            rec.command(c, tick.index)
    rec.close()
    again = replay(altered)
    assert not np.array_equal(again.run.centers_px, run.centers_px)


def test_a_log_cut_short_or_not_a_log_is_refused_in_one_line(logged, tmp_path, capsys):
    from iiir.cli import main

    path, _ = logged
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 3])
    junk = tmp_path / "junk.mcap"
    junk.write_text("not a log")
    for bad in (cut, junk, tmp_path / "missing.mcap"):
        capsys.readouterr()
        assert main(["replay", str(bad)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err and "log" in err


def test_another_method_can_run_on_a_recorded_log(logged):
    """The paper's method on the improved method's log: it runs from the log, and its commands
    are its own (the improved servo's corrections are not among them)."""
    path, run = logged
    other = replay(path, method="paper")
    assert other.run.ok and not other.commands_match
    assert len(other.run.areas_mm2) == len(run.areas_mm2)


def test_a_recording_that_fails_leaves_no_log(tmp_path):
    path = tmp_path / "never.mcap"
    with pytest.raises(ValueError):
        run_inspection(load_part("box"), seed=0, max_images=2, record=path)
    assert not path.exists() and not list(tmp_path.iterdir())
