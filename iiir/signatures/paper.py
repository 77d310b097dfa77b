"""The paper's recognition (Borangiu et al., section 6): training over instances of a
perfect object, then each trained object of the blob's class checked ruler by ruler against
its trained value +/- the tolerance, recognized when the percentage of verification is met."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from iiir.signatures.blobs import (
    DESCRIPTORS,
    Blob,
    linear_offset_signature,
    polar_signature,
)
from iiir.signatures.result import TARGET_VOID, Recognition

#: The paper's default percentage of verification.
DEFAULT_VERIFICATION = 95.0


@dataclass(frozen=True)
class TrainedObject:
    """One trained object: its name, its descriptors' range (its class), its polar signature."""

    name: str
    instances: int
    descriptor_mean: dict[str, float]
    descriptor_std: dict[str, float]
    polar_mean: np.ndarray
    polar_min: np.ndarray
    polar_max: np.ndarray
    offset_mean: np.ndarray

    @property
    def dispersion(self) -> np.ndarray:
        """(max - min) / mean per ruler, the paper's Table 1."""
        return (self.polar_max - self.polar_min) / self.polar_mean

    def table1(self) -> list[list]:
        """The paper's Table 1 for this object: per ruler min, max, mean, dispersion."""
        return [
            [k + 1, self.polar_min[k], self.polar_max[k], self.polar_mean[k], self.dispersion[k]]
            for k in range(len(self.polar_mean))
        ]

    def in_class(self, blob: Blob, k: float = 3.0) -> bool:
        """Whether a blob's descriptors fall in this object's class: each within k stds of
        the trained mean (the stds no smaller than 5 % of the mean, or one bay)."""
        for name in DESCRIPTORS:
            v, m = blob.descriptors[name], self.descriptor_mean[name]
            s = max(self.descriptor_std[name], 0.05 * abs(m), 1.0 if name == "bays" else 0.0)
            if abs(v - m) > k * s:
                return False
        return True


def train_object(name: str, blobs: list[Blob]) -> TrainedObject:
    """Train one object from blobs of several positions and orientations (the mean updated
    over them)."""
    if not blobs:
        raise ValueError(f"object {name!r} has no training images")
    polar, offset = [], []
    for b in blobs:
        p, o = polar_signature(b), linear_offset_signature(b)
        # the MIA's sense comes from the part's third moment, which a part symmetric across
        # the axis leaves open: each showing is taken in the sense nearer the first's
        if polar and np.sum((other_sense(p) - polar[0]) ** 2) < np.sum((p - polar[0]) ** 2):
            p, o = other_sense(p), o[::-1]
        polar.append(p)
        offset.append(o)
    polar, offset = np.stack(polar), np.stack(offset)
    d = {n: np.array([b.descriptors[n] for b in blobs]) for n in DESCRIPTORS}
    return TrainedObject(
        name=name,
        instances=len(blobs),
        descriptor_mean={n: float(v.mean()) for n, v in d.items()},
        descriptor_std={n: float(v.std()) for n, v in d.items()},
        polar_mean=polar.mean(axis=0),
        polar_min=polar.min(axis=0),
        polar_max=polar.max(axis=0),
        offset_mean=offset.mean(axis=0),
    )


def other_sense(polar: np.ndarray) -> np.ndarray:
    """A polar signature (an even number of rulers) started from the MIA's other end."""
    n = polar.shape[-1]
    if n % 2:
        raise ValueError("the polar signature needs an even number of rulers")
    return np.roll(polar, -(n // 2), axis=-1)


def verify_signature(
    obj: TrainedObject, signature: np.ndarray, tolerance: float, senses=None
) -> float:
    """The percentage of rulers within the trained mean +/- the tolerance (relative), the
    signature started from the MIA's better end (see :func:`train_object`; ``senses``, the
    signature from both ends, when the caller has them)."""
    best = 0.0
    for sig in senses if senses is not None else (signature, other_sense(signature)):
        ok = np.abs(sig - obj.polar_mean) <= tolerance * obj.polar_mean
        best = max(best, float(100.0 * ok.mean()))
    return best


def recognize_paper(
    objects: list[TrainedObject],
    blob: Blob,
    tolerance: float,
    verification: float = DEFAULT_VERIFICATION,
    signature: np.ndarray | None = None,
) -> Recognition:
    """The paper's run time: the blob's class (the trained objects whose descriptor range holds
    it), each one's polar signature checked; the name with the most rulers in range, if it
    reaches the percentage of verification, else void."""
    if not 0.0 <= verification <= 100.0:
        raise ValueError(f"the percentage of verification must be 0 to 100, got {verification}")
    if not tolerance >= 0:
        raise ValueError(f"the tolerance must be a positive share, got {tolerance}")
    sig = polar_signature(blob) if signature is None else signature
    candidates = [o for o in objects if o.in_class(blob)]
    cls = None
    if candidates:
        nearest = min(
            candidates,
            key=lambda o: sum(
                (
                    (blob.descriptors[n] - o.descriptor_mean[n])
                    / max(abs(o.descriptor_mean[n]), 1e-9)
                )
                ** 2
                for n in DESCRIPTORS
            ),
        )
        cls = nearest.name
    best, best_pct, best_err = None, -1.0, np.inf
    senses = (sig, other_sense(sig))
    for o in candidates:
        pct = verify_signature(o, sig, tolerance, senses)
        err = min(
            float(np.mean(np.abs(x - o.polar_mean) / np.maximum(o.polar_mean, 1e-9)))
            for x in senses
        )
        if pct > best_pct or (pct == best_pct and err < best_err):
            best, best_pct, best_err = o, pct, err
    if best is None or best_pct < verification:
        return Recognition(None, cls, max(best_pct, 0.0), max(best_pct, 0.0), blob.blobs, "paper")
    return Recognition(best.name, cls, best_pct, best_pct, blob.blobs, "paper")


def paper_cases(objects: list[TrainedObject], blobs_by_name: dict[str, list[Blob]]) -> list:
    """The leave-one-out cases of :func:`calibrate_paper_tolerance`: per training instance,
    its name, blob and signature, the objects with its own trained without it, and the
    other objects only; of each, just those whose class holds the blob (no other object
    can answer in :func:`recognize_paper`, at any tolerance)."""
    cases = []
    for name, blobs in blobs_by_name.items():
        others = [o for o in objects if o.name != name]
        for i, b in enumerate(blobs):
            rest = [x for j, x in enumerate(blobs) if j != i]
            own = [train_object(name, rest)] if rest else []
            known = [o for o in own + others if o.in_class(b)]
            unknown = [o for o in others if o.in_class(b)]
            cases.append((name, b, polar_signature(b), known, unknown))
    return cases


def calibrate_paper_tolerance(
    objects: list[TrainedObject],
    blobs_by_name: dict[str, list[Blob]],
    verification: float = DEFAULT_VERIFICATION,
    tolerances: tuple[float, ...] = tuple(k / 50 for k in range(1, 31)),
    target_void: float = TARGET_VOID,
    cases: list | None = None,
) -> tuple[float, dict[str, float]]:
    """The paper method's tolerance at the default percentage of verification: on the training
    instances, each against its own object trained without it (known) and against the other
    objects only (unknown); the tolerance with the most known right among those returning at
    least ``target_void`` of the unknown void (else the one with the most void). ``cases``,
    from :func:`paper_cases`, saves building them again for another verification."""
    if cases is None:
        cases = paper_cases(objects, blobs_by_name)
    results = []
    for tol in tolerances:
        right = sum(
            recognize_paper(known, b, tol, verification, sig).name == name
            for name, b, sig, known, _ in cases
        )
        void = sum(
            recognize_paper(unknown, b, tol, verification, sig).name is None
            for _, b, sig, _, unknown in cases
        )
        results.append((float(tol), right / len(cases), void / len(cases)))
    ok = [r for r in results if r[2] >= target_void]
    tol, acc, v = max(ok, key=lambda r: r[1]) if ok else max(results, key=lambda r: r[2])
    return tol, {
        "leave_one_out_top1": acc,
        "leave_one_object_out_void": v,
        "verification": verification,
        "curve": [list(r) for r in results],
    }


def polar_table(blobs: list[Blob], n_rulers: int = 10, scale: float = 1.0) -> list[list]:
    """The paper's Table 1 for an object shown several times: per parameter P_i (the polar
    signature's ruler i, from the MIA, in px times ``scale``) min, max, mean, the dispersion
    (max - min) / mean, and the number of ruler tools that measure it."""
    P = [polar_signature(b, n_rulers, normalize=False) * scale for b in blobs]
    if n_rulers % 2 == 0:  # each showing in the MIA's sense nearer the first's (train_object)
        P = [
            p if np.sum((p - P[0]) ** 2) <= np.sum((other_sense(p) - P[0]) ** 2) else other_sense(p)
            for p in P
        ]
    P = np.stack(P)
    lo, hi, mean = P.min(axis=0), P.max(axis=0), P.mean(axis=0)
    return [[i + 1, lo[i], hi[i], mean[i], (hi[i] - lo[i]) / mean[i], 1] for i in range(n_rulers)]
