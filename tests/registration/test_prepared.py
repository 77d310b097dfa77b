"""A model's preparation kept on disk (iiir.registration.prepared): read back in a new
process, it registers the same scans to the last bit, and nothing a broken or foreign file
holds is trusted."""

import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from iiir.parts.library import load_part
from iiir.registration import Model, prepared, register, search, symmetry
from iiir.registration import model as model_module
from iiir.studies import registration as evaluation


def _bracket() -> Model:
    """The bracket's mesh as a user's file gives it: not a library part (its stable poses are
    the model's own, kept with the rest)."""
    part = load_part("bracket")
    return Model.from_mesh("bracket", part.vertices, part.triangles)


@pytest.fixture(scope="module")
def scans():
    depth = next(iter(evaluation.depth_scans(["bracket"], [1])))
    twin = next(iter(evaluation.twin_scans(["bracket"], [2])))
    return depth, twin


def _both(model, scans):
    depth, twin = scans
    return [
        register(model, depth.points, seed=1),
        register(
            model,
            twin.points,
            "prior",
            seed=2,
            belt2scanner=twin.belt2scanner,
            viewpoint=twin.viewpoint,
        ),
    ]


def _same(a, b):
    assert a.status == b.status
    assert np.array_equal(a.model2scanner, b.model2scanner)
    assert [c.model2scanner.tobytes() for c in a.candidates] == [
        c.model2scanner.tobytes() for c in b.candidates
    ]


def _nothing_worked_out(monkeypatch):
    """Every step that prepares a model fails when it is called."""

    def fail(*args, **kwargs):
        raise AssertionError("worked out again, not read from the file")

    monkeypatch.setattr(search.DistanceGrid, "of_model", fail)
    monkeypatch.setattr(search, "visible_from", fail)
    monkeypatch.setattr(symmetry, "_surface_moments", fail)
    monkeypatch.setattr(model_module, "stable_poses", fail)


def test_a_model_prepared_in_another_process_registers_the_same_to_the_bit(
    tmp_path, monkeypatch, scans
):
    """Without a file, with a file written by this run, and read back by a new model object
    (a new process's) whose preparation steps would all fail if called: the same statuses,
    poses and candidates, bit for bit, for the general method and the belt prior."""
    monkeypatch.setenv("IIIR_CACHE_DIR", "off")  # without any file
    alone = _both(_bracket(), scans)
    monkeypatch.setenv("IIIR_CACHE_DIR", str(tmp_path))
    first = _both(_bracket(), scans)
    files = list(tmp_path.glob("*.pkl"))
    assert len(files) == 1
    with monkeypatch.context() as m:
        _nothing_worked_out(m)
        again = _both(_bracket(), scans)
    for a, b, c in zip(alone, first, again, strict=True):
        _same(a, b)
        _same(a, c)
    # the second model read the file and had nothing new to add to it
    assert list(tmp_path.glob("*.pkl")) == files


def test_another_model_reads_another_file_and_a_broken_file_is_worked_out_afresh(
    tmp_path, monkeypatch, scans
):
    """A model one vertex apart is another file; a file cut short or holding something else
    is worked out afresh (the same result) and written again, readable."""
    monkeypatch.setenv("IIIR_CACHE_DIR", str(tmp_path))
    depth, _ = scans
    model = _bracket()
    V, F = model.mesh
    moved = V.copy()
    moved[0] += 0.5
    assert prepared.model_digest(model) != prepared.model_digest(Model.from_mesh("b", moved, F))
    assert prepared.model_digest(model) == prepared.model_digest(_bracket())
    good = register(model, depth.points, seed=1)
    (path,) = tmp_path.glob("*.pkl")
    whole = path.read_bytes()
    for broken in (whole[: len(whole) // 2], pickle.dumps([1, 2, 3]), b"not a pickle"):
        path.write_bytes(broken)
        res = register(_bracket(), depth.points, seed=1)
        _same(good, res)
        with open(path, "rb") as f:
            assert isinstance(pickle.load(f), dict)
    with monkeypatch.context() as m:
        _nothing_worked_out(m)
        _same(good, register(_bracket(), depth.points, seed=1))


def test_off_or_a_folder_that_cannot_be_written_keeps_nothing(tmp_path, monkeypatch, scans):
    depth, _ = scans
    good = register(_bracket(), depth.points, seed=1)
    monkeypatch.setenv("IIIR_CACHE_DIR", "off")
    _same(good, register(_bracket(), depth.points, seed=1))
    blocked = tmp_path / "a file"
    blocked.write_text("")
    monkeypatch.setenv("IIIR_CACHE_DIR", str(blocked / "cache"))
    _same(good, register(_bracket(), depth.points, seed=1))
    assert blocked.is_file() and list(tmp_path.iterdir()) == [blocked]


def test_a_file_keeps_a_few_voxels_grids_at_most(tmp_path, monkeypatch, scans):
    """Scans registered at five voxel sizes: the file keeps the grids and views of the first
    ``MAX_KEPT`` (it stays a few MB and is written a few times at most); a new process reads
    those and works out the others again, with the same results."""
    monkeypatch.setenv("IIIR_CACHE_DIR", str(tmp_path))
    depth, _ = scans
    model = _bracket()
    voxels = [model.scale_mm / n for n in (40, 36, 32, 28, 24)]
    first = [register(model, depth.points, voxel_size=v, seed=1) for v in voxels]
    (path,) = tmp_path.glob("*.pkl")
    with open(path, "rb") as f:
        names = [k[0] for k in pickle.load(f) if isinstance(k, tuple)]
    assert names.count("grid") == names.count("views") == prepared.MAX_KEPT < len(voxels)
    again = _bracket()
    for v, a in zip(voxels, first, strict=True):
        _same(a, register(again, depth.points, voxel_size=v, seed=1))


def test_files_of_other_code_are_removed_and_other_files_are_left(tmp_path, monkeypatch, scans):
    """When a file is written, the files that another version of the code wrote go (this
    code can never read them); a file whose name this module never writes stays."""
    monkeypatch.setenv("IIIR_CACHE_DIR", str(tmp_path))
    stale = tmp_path / f"{'0' * 16}-{'1' * 64}.pkl"
    stale.write_bytes(pickle.dumps({}))
    mine = tmp_path / "mine.pkl"
    mine.write_bytes(b"a user's own")
    register(_bracket(), scans[0].points, seed=1)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert stale.name not in names and "mine.pkl" in names and len(names) == 2


def test_two_processes_writing_at_once_leave_a_file_that_reads(tmp_path):
    """Two processes register against the same new model at once and both write its file: each
    writes a whole file and renames it into place, so what is left reads, and a third process
    that reads it gets the pose the two got."""
    code = (
        "import sys, numpy as np\n"
        "from iiir.studies import registration as evaluation\n"
        "from iiir.parts.library import load_part\n"
        "from iiir.registration import Model, register\n"
        "p = load_part('bracket')\n"
        "m = Model.from_mesh('bracket', p.vertices, p.triangles)\n"
        "ls = next(iter(evaluation.depth_scans(['bracket'], [1])))\n"
        "r = register(m, ls.points, seed=1)\n"
        "print(r.status, r.model2scanner.tobytes().hex())\n"
    )
    env = {**os.environ, "IIIR_CACHE_DIR": str(tmp_path)}
    runs = [
        subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300)[0] for p in runs]
    assert all(p.returncode == 0 for p in runs)
    third = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout
    assert outs[0] == outs[1] == third and outs[0].startswith("ok ")
    (path,) = tmp_path.glob("*.pkl")
    with open(path, "rb") as f:
        assert {k if isinstance(k, str) else k[0] for k in pickle.load(f)} >= {
            "grid",
            "views",
            "symmetries",
        }
    assert not list(tmp_path.glob(".*.tmp"))
