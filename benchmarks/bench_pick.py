"""Time per frame of the pick pipelines against the top camera's frame period (10 Hz).

Per frame a pipeline finds the part (blob, its centre), maps it, reads the side camera's
height and, when it commits, solves the intercept. The frames are the twin's, rendered once;
each pipeline analyses them repeatedly on one thread. Medians over the repeats; the ratio of
the frame period to the time per frame is the headroom (above 1: fast enough). The last line
is ``frames_per_s: X``, the improved pipeline's measurement of one frame.

Usage: python benchmarks/bench_pick.py [--repeats N]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from iiir.pick import kwon
from iiir.twin.pickcell import BELT_Z, FRAME_PERIOD_S, PickTwin


def per_frame(fn, frames, repeats: int) -> float:
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        for f in frames:
            fn(f)
        runs.append((time.perf_counter() - t) / len(frames))
    return float(np.median(runs))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    twin = PickTwin(30.0, 0, height=35.0)
    frames = [f for f in twin.link.frames() if not kwon.touches_border(kwon.part_mask(f.top))]
    paper, improved = kwon.teach_paper(twin.link), kwon.teach_improved(twin.link)
    t_paper = per_frame(lambda f: kwon.measure_paper(paper, f, BELT_Z), frames, args.repeats)
    t_imp = per_frame(lambda f: kwon.measure_improved(improved, f, BELT_Z), frames, args.repeats)
    # the intercept: the improved pipeline's whole decision on a fresh twin (teaching excluded)
    solves = []
    for seed in range(args.repeats):
        t = PickTwin(30.0, seed, height=35.0)
        solves.append(kwon.pick_improved(t.link, improved).compute_s)
    print(f"{len(frames)} frames of 640 x 480 (top and side), {args.repeats} repeats, one thread")
    print(f"paper   : {1e3 * t_paper:6.2f} ms per frame  headroom {FRAME_PERIOD_S / t_paper:5.1f}")
    print(f"improved: {1e3 * t_imp:6.2f} ms per frame  headroom {FRAME_PERIOD_S / t_imp:5.1f}")
    print(
        f"improved pick, its frames (the twin rendering them too) and the intercept: "
        f"{1e3 * np.median(solves):.0f} ms"
    )
    print(f"frames_per_s: {1 / t_imp:.0f}")


if __name__ == "__main__":
    main()
