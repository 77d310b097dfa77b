"""Image analysis throughput on one core, and the real-time factor of one whole inspection.

The reference is the paper's analysis (Otsu threshold, the mark's component,
its pixel count and moments). Beside it, on the same images: the improved
analysis of an inspection image (the sub-pixel centre, the mark's and the
face's sub-pixel edges, the face-plane circle), and the servo's analysis of a
60 Hz feedback frame (the centre alone, in the 176 px region of interest).
The images are the twin's 640 x 480 views of the paper's plate under every
belt disturbance, rendered once and analysed repeatedly; OpenCV runs on one
thread. Medians over the repeats, and the ratio to the reference.

The real-time factor is the compute time of one complete simulated
inspection by the improved method (the twin's scan, the method's calibration,
registration, plan and IK, then every 60 Hz feedback frame rendered and
analysed by the servo, and every inspection image) over the time the part
spends in the inspection window: below 1, the simulation keeps up with the
cell. The last line is ``images_per_s: X``, the improved analysis of
inspection images.

Usage: python benchmarks/bench_inspection.py [--repeats N]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from iiir.inspect.measure import measure_centre, measure_mark
from iiir.inspect.servo import ROI_PX
from iiir.parts.library import load_part
from iiir.twin.camera import Lighting
from iiir.twin.inspection import run_inspection


def rate(fn, images, repeats: int) -> float:
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for img in images:
            fn(img)
        per.append(len(images) / (time.perf_counter() - t0))
    return float(np.median(per))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    plate = load_part("plate")
    face = tuple(plate.mark["face_size_mm"])
    light = Lighting.disturbed()
    run = run_inspection(plate, seed=0, method="paper", lighting=light, max_images=20)
    images = run.images
    h, w = images[0].shape
    r0, c0 = h // 2 - ROI_PX // 2, w // 2 - ROI_PX // 2
    rois = [np.ascontiguousarray(img[r0 : r0 + ROI_PX, c0 : c0 + ROI_PX]) for img in images]
    ref = rate(lambda img: measure_mark(img, "paper"), images, args.repeats)
    improved = rate(lambda img: measure_mark(img, "improved", face), images, args.repeats)
    feedback = rate(measure_centre, rois, args.repeats)
    print(f"reference (the paper's analysis): {ref:8.0f} images/s ({1000 / ref:.2f} ms, 640x480)")
    print(
        f"improved, inspection image:       {improved:8.0f} images/s ({1000 / improved:.2f} ms), "
        f"{improved / ref:.2f} x the reference"
    )
    print(
        f"improved, feedback frame ({ROI_PX} px): {feedback:8.0f} frames/s ({1000 / feedback:.2f} "
        f"ms), {feedback / 60:.0f} x the camera's 60 fps"
    )
    t0 = time.perf_counter()
    r = run_inspection(plate, seed=1, method="improved", lighting=light)
    compute = time.perf_counter() - t0
    window = r.times_s[-1] - r.times_s[0] + 1.1  # the identification's lead included
    print(
        f"whole inspection (improved): {compute:.1f} s of compute for {window:.1f} s in the "
        f"window ({len(r.times_s)} images, every 60 Hz frame rendered and analysed): real-time "
        f"factor {compute / window:.2f}"
    )
    print(f"images_per_s: {improved:.0f}")


if __name__ == "__main__":
    main()
