"""The labelled registration study at a larger size than notebook 02's.

Every source of notebook 02 (the stereo twin with the cell's belt, the
depth-camera twin without one, the real bunny scans and their crops, scans
against a wrong model), ``--seeds`` scans per part and source, registered by
the general method and, where the belt is known, the belt prior. Per source
and method: right poses, ok, ok and right, wrong ok, statuses and median
time. The last line reads ``wrong ok: K of N``.

The scans are registered as one Dask task each (``iiir.parallel``): on a local cluster
sized to this machine by default, on an existing cluster with
``IIIR_SCHEDULER=tcp://HOST:PORT``, in this process with ``IIIR_SCHEDULER=serial``; the
rows are the same either way.

Usage: python benchmarks/study_registration.py [--seeds N] [--crops N] [--methods a,b]
"""

from __future__ import annotations

import argparse

from iiir.figures.style import markdown_table
from iiir.parts.library import list_parts
from iiir.studies import registration as evaluation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=30, help="scans per part and source")
    parser.add_argument("--crops", type=int, default=10, help="crops of each bunny scan")
    parser.add_argument("--methods", default="general,prior", help="comma-separated methods")
    args = parser.parse_args()
    scans = evaluation.labelled_study(list_parts(), args.seeds, args.crops)
    rows = evaluation.run_study(scans, args.methods.split(","))
    summary = evaluation.summarise(rows)
    keys = ["source", "method", "n", "success", "ok", "ok_and_right", "wrong_ok", "ambiguous"]
    keys += ["failed", "seconds_median"]
    print(markdown_table(keys, [[s[k] for k in keys] for s in summary]))
    graded = [r for r in rows if r["status"] is not None]
    print(f"wrong ok: {sum(r['wrong_ok'] for r in graded)} of {len(graded)}")


if __name__ == "__main__":
    main()
