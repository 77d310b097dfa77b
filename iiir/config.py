"""The few settings read from the environment, in one place.

``IIIR_FAST``
    ``1`` shrinks sample counts so that notebooks run in seconds under test
    (nbmake); unset or ``0`` runs the paper-sized experiments.
``IIIR_FIGURES_DIR``
    Where :func:`iiir.figures.style.savefig` and the result records write. Defaults
    to ``figures/`` at the repository root for full runs and to
    ``build/figures-fast/`` in fast mode, so a test run never overwrites the
    committed record of the full run.
``IIIR_CACHE_DIR``
    Where a registration model's preparation is kept between processes
    (:mod:`iiir.registration.prepared`). Defaults to ``iiir/models`` under
    ``XDG_CACHE_HOME`` (else ``~/.cache``); ``off`` keeps nothing on disk.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
DATASETS_DIR = REPO_ROOT / "datasets"
SHARED_DATA_DIR = REPO_ROOT.parent / "shared" / "data"


def fast_mode() -> bool:
    """True when ``IIIR_FAST`` asks for the shrunken, test-sized runs."""
    return os.environ.get("IIIR_FAST", "0").strip().lower() not in ("", "0", "false", "no")


def sized(full: int, fast: int) -> int:
    """The sample count to use: ``full`` normally, ``fast`` in fast mode."""
    return fast if fast_mode() else full


def figures_dir() -> Path:
    """The folder that figures, tables and result records go to (created)."""
    env = os.environ.get("IIIR_FIGURES_DIR")
    if env:
        path = Path(env)
    elif fast_mode():
        path = REPO_ROOT / "build" / "figures-fast"
    else:
        path = REPO_ROOT / "figures"
    path.mkdir(parents=True, exist_ok=True)
    return path


def model_cache_dir() -> Path | None:
    """The folder a model's preparation is kept in between processes, or None when
    ``IIIR_CACHE_DIR`` is ``off`` (not created here)."""
    env = os.environ.get("IIIR_CACHE_DIR", "").strip()
    if env.lower() == "off":
        return None
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or Path.home() / ".cache"
    return Path(base) / "iiir" / "models"
