"""Registration over many random placements of every part: the fast and belt-prior methods.

A longer run of notebook 02's study (its 12 placements per part are sized for
the main job): per part and method, the success rate, the wrong poses reported
``ok`` (beyond 5 deg or 5 mm of the truth), the statuses and the median time.
The last line reads ``wrong ok: K of N``. The paper's pipeline is left out
(about a second per scan and always graded ``failed`` on the twin; notebook 02
runs it).

Usage: python benchmarks/study_registration.py [--seeds N] [--first S]
"""

from __future__ import annotations

import argparse

from iiir import evaluation
from iiir.parts import list_parts, load_part
from iiir.plots import markdown_table

METHODS = ("fast", "prior")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=30, help="placements per part (default 30)")
    parser.add_argument("--first", type=int, default=100, help="first seed (default 100)")
    args = parser.parse_args()
    rows = []
    for name in list_parts():
        seeds = range(args.first, args.first + args.seeds)
        rows += evaluation.registration_trials(load_part(name), METHODS, seeds)
    summary = evaluation.summarise(rows)
    keys = ("part", "method", "n", "success", "wrong_ok", "imprecise_ok", "ok", "ambiguous")
    print(
        markdown_table(
            [*keys, "failed", "time median (s)"],
            [[s[k] for k in keys] + [s["failed"], s["seconds_median"]] for s in summary],
        )
    )
    print(f"wrong ok: {sum(s['wrong_ok'] for s in summary)} of {len(rows)}")


if __name__ == "__main__":
    main()
