"""Recognitions per second on one core, with every MPEG-7 class trained (60 classes, 600
silhouettes), against OpenCV's ``matchShapes`` under the same nearest-instance rule.

A recognition is one in-memory 8-bit image to an answer: the blob (Otsu, contours), its
signatures and the decision. OpenCV runs on one thread. Each method recognizes all 600
silhouettes, the pass repeated; the median time per recognition over the passes, and the
ratio of rates to the baseline. The last line is ``recognitions_per_s: X``, the improved
recognizer.

Usage: python benchmarks/bench_signatures.py [--repeats N]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from iiir.signatures import baselines as sig_base
from iiir.signatures import blobs as sig_blobs
from iiir.signatures import model as sig_model
from iiir.studies import signatures as st


def per_recognition(fn, images, repeats: int) -> float:
    """Median over passes of the mean time (s) per image of one pass."""
    passes = []
    for _ in range(repeats):
        t = time.perf_counter()
        for img in images:
            fn(img)
        passes.append((time.perf_counter() - t) / len(images))
    return float(np.median(passes))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    data = st.load_mpeg7()
    images = {c: [img for _, img in v] for c, v in data.items()}
    flat = [img for v in images.values() for img in v]
    model = sig_model.train(images)
    names = [c for c, v in images.items() for _ in v]
    hu = sig_base.MatchShapesRecognizer(
        names, [sig_blobs.blob_from_image(i, descriptors=False) for i in flat]
    )
    hu.calibrate()
    base = per_recognition(
        lambda img: hu.recognize(sig_blobs.blob_from_image(img, descriptors=False)),
        flat,
        args.repeats,
    )
    paper = per_recognition(lambda img: model.recognize(img, "paper"), flat, args.repeats)
    improved = per_recognition(lambda img: model.recognize(img, "improved"), flat, args.repeats)
    print(f"{len(images)} classes, {len(flat)} silhouettes, {args.repeats} passes, one thread")
    print(f"baseline matchShapes: {1 / base:8.0f} recognitions/s")
    print(f"paper signature     : {1 / paper:8.0f} recognitions/s  ratio {base / paper:.2f}")
    print(f"improved            : {1 / improved:8.0f} recognitions/s  ratio {base / improved:.2f}")
    print(f"recognitions_per_s: {1 / improved:.0f}")


if __name__ == "__main__":
    main()
