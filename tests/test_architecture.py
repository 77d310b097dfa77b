"""The package's architecture: methods never reach the twin, and the layers run one way.

``lint-imports`` checks the contracts of ``pyproject.toml`` over every import of the package,
function-level ones included (grimp's graph). The contracts are shown to bite: a copy of the
package with one deliberate violation breaks them.
"""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from iiir.config import REPO_ROOT

LINT = Path(sys.executable).with_name("lint-imports")


def _lint(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(LINT), "--config", str(root / "pyproject.toml"), "--no-cache"],
        cwd=root,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
        timeout=300,
    )


def test_the_contracts_hold():
    out = _lint(REPO_ROOT)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "2 kept, 0 broken" in out.stdout


@pytest.fixture(scope="module")
def copy(tmp_path_factory):
    root = tmp_path_factory.mktemp("repo")
    shutil.copytree(REPO_ROOT / "iiir", root / "iiir", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO_ROOT / "pyproject.toml", root / "pyproject.toml")
    return root


@pytest.mark.parametrize(
    "module, line, broken",
    [
        # a method module importing the twin at module level
        ("inspect/cell.py", "import iiir.twin.scene\n", "iiir.inspect is not allowed to import"),
        # ... and inside a function
        (
            "pick/kwon.py",
            "\n\ndef _peek():\n    from iiir.twin.pickcell import PickTwin\n\n"
            "    return PickTwin\n",
            "iiir.pick is not allowed to import iiir.twin",
        ),
        # a shared module reaching up into a system
        ("frames.py", "\n\ndef _up():\n    import iiir.registration\n", "iiir.frames"),
    ],
)
def test_a_violation_breaks_the_contracts(copy, module, line, broken):
    path = copy / "iiir" / module
    original = path.read_text()
    try:
        path.write_text(original + line if line.startswith("\n") else line + original)
        out = _lint(copy)
        assert out.returncode != 0 and broken in out.stdout, out.stdout[-3000:]
    finally:
        path.write_text(original)
    assert _lint(copy).returncode == 0
