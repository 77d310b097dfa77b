"""The main job: run every notebook headless, then gather ``figures/SUMMARY.md``.

Each notebook records the numbers it reproduces with :func:`record` (a JSON
file per notebook in the figures folder); :func:`write_summary` puts them
side by side with the paper's values in one page. ``python -m iiir.report``
does both; it is what the README's main command runs. The notebooks share one local Dask
cluster (:func:`iiir.parallel.shared_cluster`) unless ``IIIR_SCHEDULER`` names another.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from iiir.config import REPO_ROOT
from iiir.parallel import shared_cluster
from iiir.studies.summary import write_summary

NOTEBOOKS_DIR = REPO_ROOT / "notebooks"
EXECUTED_DIR = REPO_ROOT / "build" / "executed"


def remove_stale(folder: Path, since: float) -> list[Path]:
    """Remove the files of ``folder`` (not its subfolders) last written before ``since`` (a
    ``time.time()``): after a run of every notebook, those are outputs no notebook writes any
    more (a figure renamed or dropped), and the folder would otherwise go on showing them as
    current. Returns the removed paths, sorted."""
    stale = sorted(p for p in Path(folder).iterdir() if p.is_file() and p.stat().st_mtime < since)
    for p in stale:
        p.unlink()
    return stale


def run_notebook(path: Path, timeout: int = 3600) -> float:
    """Execute one notebook headless in its folder; keep the executed copy in build/."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    start = time.perf_counter()
    NotebookClient(
        nb,
        timeout=timeout,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    ).execute()
    EXECUTED_DIR.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, EXECUTED_DIR / path.name)
    return time.perf_counter() - start


#: glibc's allocator kept from returning and re-faulting memory on every large temporary
#: array (images, point clouds, Jacobians). The kernels inherit all three; the Dask workers
#: inherit the first and the last (Dask's nanny sets its own trim threshold for them).
#: What it did to the main job on this machine is in environment.md.
MALLOC_TUNING = {
    "MALLOC_MMAP_THRESHOLD_": str(32 * 2**20),
    "MALLOC_TRIM_THRESHOLD_": str(2**30),
    "MALLOC_TOP_PAD_": str(64 * 2**20),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m iiir.report",
        description="Run the notebooks headless and regenerate figures/ and figures/SUMMARY.md.",
    )
    parser.add_argument("notebooks", nargs="*", help="notebooks to run (default: all)")
    args = parser.parse_args(argv)
    for key, value in MALLOC_TUNING.items():
        os.environ.setdefault(key, value)
    paths = [Path(p) for p in args.notebooks] or sorted(NOTEBOOKS_DIR.glob("[0-9]*.ipynb"))
    # a file system may keep whole seconds: anything written in this run is newer than this
    since = time.time() - 2.0
    with shared_cluster():  # one Dask cluster for every notebook's studies
        for path in paths:
            print(f"running {path.name} ...", flush=True)
            seconds = run_notebook(path.resolve())
            print(f"  done in {seconds:.1f} s", flush=True)
    summary = write_summary()
    print(f"wrote {summary}")
    if not args.notebooks:  # every notebook ran: what none of them wrote is stale
        for p in remove_stale(summary.parent, since):
            print(f"removed {p.name}: no notebook writes it any more")
    return 0


if __name__ == "__main__":
    sys.exit(main())
