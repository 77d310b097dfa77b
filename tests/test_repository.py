"""The repository's own promises: clean notebooks, intact datasets, deterministic data."""

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from iiir.config import DATASETS_DIR, REPO_ROOT
from iiir.inspect import calibration as cal
from iiir.twin import calibration as calib_twin

NOTEBOOKS = sorted((REPO_ROOT / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks found"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebooks_are_committed_without_outputs(path):
    nb = json.loads(path.read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert not cell.get("outputs"), f"{path.name} has outputs"
            assert cell.get("execution_count") is None, f"{path.name} has execution counts"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebooks_record_their_numbers_under_their_own_name(path):
    """SUMMARY.md links each section to the notebook named in its record."""
    cells = json.loads(path.read_text())["cells"]
    code = "".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
    names = re.findall(r"(?<![\w.])record\(\s*\"([^\"]+)\"", code)
    assert names == [path.stem], f"{path.name} records {names}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebooks_import_the_studies_and_figures_only(path):
    """A notebook is prose and calls: it reaches iiir through the studies and the figures
    (and the shared config and paper), never a method package or the twin directly."""
    import ast

    cells = json.loads(path.read_text())["cells"]
    code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
    allowed = ("iiir.studies", "iiir.figures", "iiir.config", "iiir.paper")
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("iiir"):
            names = [f"{node.module}.{a.name}" for a in node.names]
            assert all(n.startswith(allowed) for n in names), f"{path.name}: {names}"
        elif isinstance(node, ast.Import):
            assert not any(a.name.startswith("iiir") for a in node.names), path.name


def _checksums():
    for line in (DATASETS_DIR / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split(maxsplit=1)
        yield digest, name.strip()


@pytest.mark.parametrize("digest, name", list(_checksums()), ids=lambda v: str(v)[:40])
def test_dataset_checksums(digest, name):
    data = (DATASETS_DIR / name).read_bytes()
    assert hashlib.sha256(data).hexdigest() == digest, f"{name} changed; update SHA256SUMS"


def test_bundled_calibration_data_regenerate_from_the_twin():
    p, q = cal.read_pairs(DATASETS_DIR / "calibration" / "pairs_n100_seed0.csv")
    p2, q2, _ = calib_twin.CalibrationTwin().simulate(100, seed=0)
    np.testing.assert_allclose(p, p2, atol=1e-6)
    np.testing.assert_allclose(q, q2, atol=1e-6)
    truth = json.loads((DATASETS_DIR / "calibration" / "truth_seed0.json").read_text())
    np.testing.assert_allclose(truth["scanner2robot"], calib_twin.CalibrationTwin().scanner2robot)


def test_every_dataset_file_is_checksummed():
    listed = {name for _, name in _checksums()}
    on_disk = {
        str(p.relative_to(DATASETS_DIR))
        for p in Path(DATASETS_DIR).rglob("*")
        if p.is_file()
        and p.name not in ("SHA256SUMS", "README.md")
        # generated at first use, never committed: the demo plant's secrets
        and not any(part.startswith(".") for part in p.relative_to(DATASETS_DIR).parts)
    }
    assert on_disk <= listed, f"not in SHA256SUMS: {sorted(on_disk - listed)}"


def test_ruff_is_clean():
    import shutil
    import subprocess
    import sys

    ruff = shutil.which("ruff") or str(Path(sys.executable).parent / "ruff")
    if not Path(ruff).exists():
        pytest.skip("ruff is not installed")
    for args in (["check", "."], ["format", "--check", "."]):
        proc = subprocess.run([ruff, *args], cwd=REPO_ROOT, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr


def test_a_full_run_removes_the_outputs_no_notebook_writes_any_more(tmp_path):
    """What a run wrote stays; a file last written before it, and only such a file, goes."""
    import os
    import time

    from iiir.report import remove_stale

    old, new = tmp_path / "02_bunny.md", tmp_path / "02_fig7a_parts.png"
    (tmp_path / "keep").mkdir()
    old.write_text("stale")
    os.utime(old, (time.time() - 3600, time.time() - 3600))
    since = time.time() - 2.0
    new.write_text("fresh")
    assert remove_stale(tmp_path, since) == [old]
    assert not old.exists() and new.read_text() == "fresh" and (tmp_path / "keep").is_dir()
    assert remove_stale(tmp_path, since) == []


def test_every_committed_figure_is_one_a_notebook_writes():
    """figures/ holds what the notebooks write and nothing older: each file's name, less its
    suffix, is named in a notebook or in the package (a literal, or an f-string's fixed
    start), or is a notebook's record, or SUMMARY.md."""
    sources = [*NOTEBOOKS, *sorted((REPO_ROOT / "iiir").rglob("*.py"))]
    code = "\n".join(p.read_text() for p in sources)
    names = set(re.findall(r'"(\d\d_[a-z0-9_]+)', code))
    starts = set(re.findall(r'f\\?"(\d\d_[a-z0-9_]+)\{', code))  # escaped in a notebook's JSON
    for path in sorted((REPO_ROOT / "figures").iterdir()):
        stem = path.name.split(".")[0]
        if path.name == "SUMMARY.md" or stem.endswith("_summary"):
            continue
        assert stem in names or any(stem.startswith(s) for s in starts), (
            f"figures/{path.name} is written by no notebook"
        )
