"""Image analysis throughput on one core, and the real-time factor of one whole inspection.

The images are the twin's 640x480 views of the paper's plate (rendered once,
then analysed repeatedly); OpenCV runs on one thread. The paper's analysis
(threshold, component, moments) and the improved one (sub-pixel coverage and
the face reference) are timed side by side; the goal is at least 1000 images/s,
far above the camera's 60 fps. The real-time factor is the compute time of
one complete simulated inspection (scan, registration, plan, IK, execution,
images, analysis) over the time the part spends inside the window. The last
line is ``images_per_s: X`` (the improved analysis, which the 60 Hz visual
servo needs on every frame).

Usage: python benchmarks/bench_inspection.py [--repeats N]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from iiir.inspection import measure_mark
from iiir.parts import load_part
from iiir.pipeline import run_inspection


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    plate = load_part("plate")
    run = run_inspection(plate, seed=0, method="paper", max_images=20)
    images = run.images
    rates = {}
    for method in ("paper", "improved"):
        per = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            for img in images:
                measure_mark(img, method)
            per.append(len(images) / (time.perf_counter() - t0))
        rates[method] = float(np.median(per))
        print(
            f"{method:9s} analysis: median {rates[method]:8.0f} images/s "
            f"({1000 / rates[method]:.2f} ms per 640x480 image, one core)"
        )
    factors = []
    for method in ("paper", "improved"):
        t0 = time.perf_counter()
        r = run_inspection(plate, seed=1, method=method)
        compute = time.perf_counter() - t0
        window = r.times_s[-1] - r.times_s[0]
        factors.append(compute / window)
        print(
            f"{method:9s} whole inspection: {compute:.1f} s of compute for {window:.1f} s in the "
            f"window ({len(r.times_s)} images): real-time factor {compute / window:.2f}"
        )
    print(f"images_per_s: {rates['improved']:.0f}")


if __name__ == "__main__":
    main()
