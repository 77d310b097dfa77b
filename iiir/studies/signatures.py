"""Notebook 09's studies of signature analysis on real silhouettes (MPEG-7 CE-Shape-1).

Every rate here is measured on real shapes that the recognizer in question did not
train on: leave-one-out (an instance left out of its object) for recognition, and
leave-one-object-out (an object left out whole) for the void answer to unknown parts;
the held-out splits train on instances 1-7 of 50 classes and test on instances 8-10
and on 10 classes never seen, as a new user's data would be.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from iiir.datasets import MPEG7_DIR
from iiir.parallel import map_tasks
from iiir.signatures import baselines as sig_base
from iiir.signatures import blobs as sig_blobs
from iiir.signatures import improved as sig_improved
from iiir.signatures import model as sig_model
from iiir.signatures import paper as sig_paper
from iiir.signatures.blobs import blob_from_image as blob_from_image
from iiir.signatures.model import train as train

METHODS = ("paper", "improved", "correlation only", "matchShapes")


#: The classes of the fast (test-sized) runs: mechanical ones and the leaf-like heart.
FAST_CLASSES = (
    "Heart",
    "key",
    "hammer",
    "fork",
    "Bone",
    "device0",
    "device1",
    "device3",
    "bell",
    "cup",
    "apple",
    "bottle",
    "spoon",
    "watch",
    "pencil",
    "brick",
)


def load_mpeg7(folder: Path = MPEG7_DIR, classes=None):
    """{class: [(instance number, image)]} of the silhouettes: all classes or those named."""
    files = sig_blobs.read_training_images(folder)
    names = sorted(files) if classes is None else [c for c in classes if c in files]
    number = lambda p: int(p.stem.rsplit("-", 1)[1]) if "-" in p.stem else 0  # noqa: E731
    return {c: sorted((number(p), sig_blobs.read_image(p)) for p in files[c]) for c in names}


def _blobs(images) -> dict[str, list[sig_blobs.Blob]]:
    return {c: [sig_blobs.blob_from_image(img) for _, img in v] for c, v in images.items()}


# --------------------------------------------------------------------------- Table 1


def table1(images, name: str, poses: int = 8, seed: int = 0):
    """the paper's Table 1 for one object: its first instance shown ``poses`` times turned and
    moved (the paper's training: one "perfect" part, several positions), 10 polar rulers from
    the MIA, in px; and beside it each ruler's dispersion over the class's instances."""
    rng = np.random.default_rng(seed)
    first = images[name][0][1]
    shown = [
        sig_blobs.blob_from_image(
            sig_blobs.pose_variant(first, rng.uniform(0, 360), 1.0, rng.uniform(-20, 20, 2))
        )
        for _ in range(poses)
    ]
    rows = sig_paper.polar_table(shown, 10)
    cls = sig_paper.polar_table([sig_blobs.blob_from_image(img) for _, img in images[name]], 10)
    header = [
        "parameter P_i",
        "min (px)",
        "max (px)",
        "mean (px)",
        "dispersion",
        "rulers",
        "dispersion over the class's instances",
    ]
    return header, [r + [c[4]] for r, c in zip(rows, cls, strict=True)]


# --------------------------------------------------------------------------- rates


def paper_roc(blobs, verifications=(50.0, 75.0, 95.0, 100.0)):
    """Per percentage of verification, the paper method's leave-one-out curve over the
    tolerance: rows (tolerance, known recognized, unknown void); and the calibrated
    tolerance at each. One Dask task per percentage (:func:`iiir.parallel.map_tasks`)."""
    objects = [sig_paper.train_object(c, b) for c, b in blobs.items()]
    cases = sig_paper.paper_cases(
        objects, blobs
    )  # the same leave-one-out cases at every verification
    tasks = [(objects, blobs, float(v), cases) for v in verifications]
    out = map_tasks(_paper_calibration, tasks, desc="paper ROC")
    return dict(zip(verifications, out, strict=True))


def _paper_calibration(objects, blobs, verification: float, cases) -> dict:
    tol, cal = sig_paper.calibrate_paper_tolerance(
        objects, blobs, verification=verification, cases=cases
    )
    return {"tolerance": tol, **cal}


def loo_rates(blobs, paper_at_95=None) -> dict[str, dict[str, float]]:
    """Leave-one-out top-1 (with the calibrated reject) and leave-one-object-out void of every
    method on the same shapes, each calibrated the same way for ``TARGET_VOID``."""
    names = [c for c, b in blobs.items() for _ in b]
    flat = [x for b in blobs.values() for x in b]
    sigs = np.stack([sig_improved.improved_signature(b) for b in flat])
    improved = sig_improved.ImprovedRecognizer.from_blobs(names, flat)
    improved.calibrate()
    corr = sig_improved.loo_from_matrix(sig_improved.signature_distances(sigs, sigs), names)
    corr_cal = sig_improved.calibrate_reject(corr)[2]
    hu = sig_base.MatchShapesRecognizer(names, flat)
    hu.calibrate()
    if paper_at_95 is None:
        objects = [sig_paper.train_object(c, b) for c, b in blobs.items()]
        paper_at_95 = sig_paper.calibrate_paper_tolerance(objects, blobs)[1]
    return {
        "paper": {
            "leave_one_out_top1": paper_at_95["leave_one_out_top1"],
            "leave_one_object_out_void": paper_at_95["leave_one_object_out_void"],
        },
        "improved": improved.calibration,
        "correlation only": corr_cal,
        "matchShapes": hu.calibration,
    }


def held_out_splits(images, splits: int = 5, unknown: int = 10, last_train: int = 7):
    """Train on instances 1..``last_train`` of all but ``unknown`` classes (a seeded draw per
    split); recognize the known classes' other instances and every image of the unknown
    classes. Per split and method: (known right, unknown void). One Dask task per split
    (:func:`iiir.parallel.map_tasks`)."""
    tasks = [(images, split, unknown, last_train) for split in range(splits)]
    return map_tasks(_held_out_split, tasks, desc="held-out splits")


def _held_out_split(images, split: int, unknown: int, last_train: int):
    classes = sorted(images)
    rng = np.random.default_rng(split)
    left_out = set(rng.choice(classes, unknown, replace=False))
    train = {
        c: [img for n, img in images[c] if n <= last_train] for c in classes if c not in left_out
    }
    known = [(c, img) for c in train for n, img in images[c] if n > last_train]
    strangers = [img for c in left_out for _, img in images[c]]
    model = sig_model.train(train)
    hu = sig_base.MatchShapesRecognizer(
        [c for c in train for _ in train[c]],
        [sig_blobs.blob_from_image(i) for c in train for i in train[c]],
    )
    hu.calibrate()
    return _rates(model, hu, known, strangers)


def _rates(model, hu, known, strangers) -> dict[str, tuple[float, float]]:
    """Per method: (share of the known right, share of the strangers void)."""
    answers = {
        "paper": lambda img: model.recognize(img, "paper").name,
        "improved": lambda img: model.recognize(img, "improved").name,
        "matchShapes": lambda img: hu.recognize(sig_blobs.blob_from_image(img)).name,
    }
    return {
        m: (
            float(np.mean([f(img) == c for c, img in known])),
            float(np.mean([f(img) is None for img in strangers])),
        )
        for m, f in answers.items()
    }


def pose_twin(images, known: int = 50, train_poses: int = 5, test_poses: int = 4, seed: int = 0):
    """The paper's own setting on real outlines: one part per class (its first instance)
    shown again turned and moved at a fixed camera height (scale within 2 %); train on a few
    showings, recognize new ones (known) and showings of parts never trained (unknown).
    Per method: (known right, unknown void)."""
    rng = np.random.default_rng(seed)
    classes = sorted(images)
    known_c = set(rng.choice(classes, min(known, len(classes) - 1), replace=False))

    def show(c, n):
        first = images[c][0][1]
        return [
            sig_blobs.pose_variant(
                first, rng.uniform(0, 360), rng.uniform(0.98, 1.02), rng.uniform(-20, 20, 2)
            )
            for _ in range(n)
        ]

    train = {c: show(c, train_poses) for c in sorted(known_c)}
    model = sig_model.train(train)
    tests = [(c, img) for c in sorted(known_c) for img in show(c, test_poses)]
    strangers = [img for c in classes if c not in known_c for img in show(c, test_poses)]
    out = {}
    for method in ("paper", "improved"):
        out[method] = (
            float(np.mean([model.recognize(img, method).name == c for c, img in tests])),
            float(np.mean([model.recognize(img, method).name is None for img in strangers])),
        )
    out["paper tolerance"] = model.tolerance
    return out


def recognition_times(
    model: sig_model.SignatureModel, images, hu: sig_base.MatchShapesRecognizer, n: int
):
    """Median time (ms) per recognition of an in-memory image, one thread, for each method:
    the blob, its signature and the decision."""
    cv2.setNumThreads(1)
    flat = [img for v in images.values() for _, img in v][:n]
    out = {}
    for method in ("paper", "improved", "matchShapes"):
        times = []
        for img in flat:
            t = time.perf_counter()
            if method == "matchShapes":
                hu.recognize(sig_blobs.blob_from_image(img, descriptors=False))
            else:
                model.recognize(img, method)
            times.append(time.perf_counter() - t)
        out[method] = 1e3 * float(np.median(times))
    return out


# --------------------------------------------------------------------------- notebook 09's tables


def roc_lines(roc: dict) -> list[str]:
    """One line per verification threshold of :func:`paper_roc`."""
    return [
        f"verification {v:g} %: tolerance {r['tolerance']:.2f}, known right "
        f"{r['leave_one_out_top1']:.3f}, unknown void {r['leave_one_object_out_void']:.3f}"
        for v, r in roc.items()
    ]


def mean_held_out(splits: list[dict]) -> dict[str, tuple[float, float]]:
    """Per method, the (top-1, void) of :func:`held_out_splits` averaged over the splits."""
    return {m: tuple(sum(s[m][k] for s in splits) / len(splits) for k in (0, 1)) for m in splits[0]}


METHODS_HEADER = [
    "method",
    "nearest (no reject)",
    "LOO top-1",
    "LOO void",
    "held-out top-1",
    "held-out void",
]


def methods_table(loo: dict, held: dict) -> list[list]:
    """Rows under ``METHODS_HEADER``: leave-one-out and held-out rates per method."""
    return [
        [
            m,
            loo[m].get("nearest_neighbour_top1"),
            loo[m]["leave_one_out_top1"],
            loo[m]["leave_one_object_out_void"],
            *held.get(m, (None, None)),
        ]
        for m in loo
    ]


def matchshapes_baseline(blobs) -> sig_base.MatchShapesRecognizer:
    """OpenCV's matchShapes over every blob, calibrated like the others."""
    hu = sig_base.MatchShapesRecognizer(
        [c for c, b in blobs.items() for _ in b], [x for b in blobs.values() for x in b]
    )
    hu.calibrate()
    return hu


def signature_records(loo, held, twin, times, classes: int) -> list[dict]:
    """Notebook 09's rows of SUMMARY.md (percent; recognitions per second)."""
    from iiir.studies.summary import summary_row

    def row(q, key, note):
        return summary_row(
            q, "measured", "%", None, 100 * key("paper"), 100 * key("improved"), note
        )

    hu = "matchShapes: {:.1f} %"
    return [
        row(
            "leave-one-out top-1, MPEG-7",
            lambda m: loo[m]["leave_one_out_top1"],
            hu.format(100 * loo["matchShapes"]["leave_one_out_top1"]),
        ),
        row(
            "leave-one-object-out void, MPEG-7",
            lambda m: loo[m]["leave_one_object_out_void"],
            hu.format(100 * loo["matchShapes"]["leave_one_object_out_void"]),
        ),
        row(
            "held-out top-1 (instances 8-10)",
            lambda m: held[m][0],
            hu.format(100 * held["matchShapes"][0]),
        ),
        row(
            "held-out void (unseen classes)",
            lambda m: held[m][1],
            hu.format(100 * held["matchShapes"][1]),
        ),
        row("one part shown again: top-1", lambda m: twin[m][0], "showings constructed"),
        row("one part shown again: void", lambda m: twin[m][1], "showings constructed"),
        summary_row(
            "recognitions per second, one thread",
            "measured",
            "1/s",
            None,
            1000 / times["paper"],
            1000 / times["improved"],
            f"matchShapes: {1000 / times['matchShapes']:.0f}/s; {classes} classes",
        ),
    ]
