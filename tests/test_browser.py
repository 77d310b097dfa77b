"""JupyterLab as a user meets it, in a real browser (Debian's Chromium through Selenium).

One JupyterLab server and one headless Chromium serve the whole module. Every notebook as
nbmake has just run it (``make test`` keeps the executed copies in ``build/nbmake/``; a copy
missing or older than its notebook is executed here first, in fast mode) is opened and
checked: no dialog over it, no error output, no error in the browser console, and its
interactive 3D views drawn from the saved outputs. One notebook is also run end to end in
the browser, through JupyterLab's command registry, with the same checks. A screenshot per
notebook lands in ``build/browser/``. Skipped only where Chromium or its driver is missing
(the README's setup installs both).
"""

from __future__ import annotations

import json
import re

import pytest

from tests.browser import CHROMEDRIVER, CHROMIUM, ROOT, Lab

pytestmark = pytest.mark.skipif(
    CHROMIUM is None or CHROMEDRIVER is None,
    reason="chromium and chromium-driver are not installed (the README's setup installs them)",
)

NOTEBOOKS = sorted(p.name for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
#: Where ``make test``'s nbmake run leaves the notebooks it executed (with their outputs).
EXECUTED = ROOT / "build" / "nbmake"
#: The notebook run end to end in the browser too: a short one with an interactive view.
RUN_IN_BROWSER = "04_time_window.ipynb"
# notebooks that draw interactive 3D scenes with iiir.figures.views, and how many each
VIEWS = {
    "02_registration.ipynb": 1,
    "04_time_window.ipynb": 1,
    "08_pick.ipynb": 1,
    "10_supervisor.ipynb": 1,
}
SHOTS = ROOT / "build" / "browser"
# Chromium's own notices about deprecated web features are not errors of the page.
_BENIGN = re.compile(r"deprecat|chromestatus\.com/feature|\[Violation\]", re.IGNORECASE)


@pytest.fixture(scope="module")
def lab():
    with Lab(env={"IIIR_FAST": "1"}) as lab:
        yield lab


def _errors(console: list[str]) -> list[str]:
    return [m for m in console if not _BENIGN.search(m)]


def test_environment_keeps_the_build_dialog_away():
    """The stale Dash extension is gone and the build check is off in the env's config."""
    venv = ROOT / ".venv"
    assert not list((venv / "share/jupyter/lab/extensions").glob("*.tgz"))
    cfg = json.loads((venv / "etc/jupyter/labconfig/page_config.json").read_text())
    assert cfg["buildCheck"] is False and cfg["buildAvailable"] is False


def test_jupyterlab_opens_clean(lab):
    """No build dialog and no console error when JupyterLab has loaded."""
    assert lab.start_dialogs == 0, "a dialog sits over JupyterLab at start"
    assert not _errors(lab.start_console), f"browser console at start {lab.start_console}"


def _executed(notebook: str) -> str:
    """The executed copy of ``notebook`` (relative to the root): nbmake's from ``make test``,
    or, where that is missing or older than the notebook, one executed now in fast mode."""
    source, copy = ROOT / "notebooks" / notebook, EXECUTED / notebook
    if not copy.is_file() or copy.stat().st_mtime < source.stat().st_mtime:
        import os
        import shutil
        import subprocess
        import sys

        EXECUTED.mkdir(parents=True, exist_ok=True)
        shutil.copy(source, copy)
        env = {
            **os.environ,
            "IIIR_FAST": "1",
            "IIIR_FIGURES_DIR": str(ROOT / "build" / "figures-nbmake"),
        }
        subprocess.run(
            [
                sys.executable,
                "-m",
                "nbconvert",
                "--to",
                "notebook",
                "--execute",
                "--inplace",
                "--ExecutePreprocessor.timeout=1200",
                str(copy),
            ],
            env=env,
            check=True,
            capture_output=True,
        )
    return str(copy.relative_to(ROOT))


def _saved_errors(path: str) -> list[str]:
    cells = json.loads((ROOT / path).read_text())["cells"]
    return [
        f"{o.get('ename')}: {o.get('evalue')}"
        for c in cells
        if c["cell_type"] == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]


@pytest.mark.parametrize("notebook", NOTEBOOKS)
def test_each_executed_notebook_opens_clean_in_jupyterlab(lab, notebook):
    """The notebook as nbmake executed it: every code cell ran, none left an error, and in
    JupyterLab it opens with no dialog and no console error, its interactive views drawn."""
    path = _executed(notebook)
    cells = [c for c in json.loads((ROOT / path).read_text())["cells"] if c["cell_type"] == "code"]
    assert cells and all(c.get("execution_count") for c in cells), f"{notebook}: not all ran"
    assert not _saved_errors(path), f"{notebook}: error output {_saved_errors(path)}"
    rep = lab.open(path, shots=SHOTS)
    assert rep.dialogs == 0, f"{notebook}: a dialog sits over the notebook"
    assert not rep.errors, f"{notebook}: error output {rep.errors}"
    assert not _errors(rep.console), f"{notebook}: browser console {_errors(rep.console)}"
    assert rep.plotly >= VIEWS.get(notebook, 0), (
        f"{notebook}: {rep.plotly} interactive views drawn, expected {VIEWS.get(notebook, 0)}"
    )
    assert rep.screenshot is not None and rep.screenshot.stat().st_size > 10_000


def test_a_notebook_runs_clean_in_jupyterlab(lab):
    """One notebook run end to end in the browser: every cell through JupyterLab's command
    registry, in fast mode, with the same checks."""
    notebook = RUN_IN_BROWSER
    rep = lab.run(f"notebooks/{notebook}", shots=SHOTS / "run")
    assert rep.dialogs == 0, f"{notebook}: a dialog sits over the notebook"
    assert not rep.errors, f"{notebook}: error output {rep.errors}"
    assert rep.cells > 0 and rep.executed == rep.cells, (
        f"{notebook}: {rep.executed} of {rep.cells} cells ran"
    )
    assert not _errors(rep.console), f"{notebook}: browser console {_errors(rep.console)}"
    assert rep.plotly >= VIEWS.get(notebook, 0), (
        f"{notebook}: {rep.plotly} interactive views drawn, expected {VIEWS.get(notebook, 0)}"
    )
    assert rep.screenshot is not None and rep.screenshot.stat().st_size > 10_000


def test_the_checks_can_fail(lab):
    """A notebook that raises is reported, run or opened with its saved error, and an open
    dialog is seen."""
    d = ROOT / "build" / "browser-probe"
    d.mkdir(parents=True, exist_ok=True)
    nb = {
        "cells": [
            {
                "cell_type": "code",
                "execution_count": None,
                "id": "a",
                "metadata": {},
                "outputs": [],
                "source": "x = 1",
            },
            {
                "cell_type": "code",
                "execution_count": None,
                "id": "b",
                "metadata": {},
                "outputs": [],
                "source": "raise ValueError('probe')",
            },
        ],
        "metadata": {
            "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"}
        },
        "nbformat": 4,
        "nbformat_minor": 5,
    }
    path = d / "probe.ipynb"
    path.write_text(json.dumps(nb))
    try:
        rep = lab.run(str(path.relative_to(ROOT)), timeout=60)
    finally:
        path.unlink()
    assert rep.errors == ["ValueError: probe"]
    # the same notebook saved with its error output: opening it reports the error too
    nb["cells"][1]["execution_count"] = 2
    nb["cells"][1]["outputs"] = [
        {"output_type": "error", "ename": "ValueError", "evalue": "saved", "traceback": []}
    ]
    path.write_text(json.dumps(nb))
    try:
        assert _saved_errors(str(path.relative_to(ROOT))) == ["ValueError: saved"]
        rep = lab.open(str(path.relative_to(ROOT)), timeout=60)
    finally:
        path.unlink()
    assert rep.errors == ["ValueError: saved"]
    lab.driver.execute_script("window.jupyterapp.commands.execute('help:about')")
    assert lab.wait_for_dialog(5.0) >= 1
    lab.close_dialogs()
    assert lab.wait_for_dialog(0.5) == 0


def test_nothing_is_left_beside_the_notebooks(lab):
    """Checkpoints go to the server's runtime folder; no notebook is saved (no outputs)."""
    assert not (ROOT / "notebooks" / ".ipynb_checkpoints").exists()
    for nb in NOTEBOOKS:
        cells = json.loads((ROOT / "notebooks" / nb).read_text())["cells"]
        assert not any(c.get("outputs") for c in cells if c["cell_type"] == "code"), nb
