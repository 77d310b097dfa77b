"""OpenCV's ``matchShapes`` (Hu moments) under the improved recognizer's nearest-instance
rule and calibration: the library baseline."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from iiir.signatures.blobs import Blob
from iiir.signatures.improved import calibrate_reject, loo_from_matrix
from iiir.signatures.result import TARGET_VOID, Recognition


def match_shapes_matrix(blobs_a: list[Blob], blobs_b: list[Blob]) -> np.ndarray:
    """OpenCV's ``matchShapes`` (Hu moments, method I1) between every pair of blobs: the
    library baseline's distance."""
    ca = [b.contour.astype(np.float32).reshape(-1, 1, 2) for b in blobs_a]
    cb = [b.contour.astype(np.float32).reshape(-1, 1, 2) for b in blobs_b]
    return np.array([[cv2.matchShapes(x, y, cv2.CONTOURS_MATCH_I1, 0.0) for y in cb] for x in ca])


@dataclass
class MatchShapesRecognizer:
    """The library baseline under the same rules as the improved recognizer: the nearest
    trained instance by ``matchShapes``, void unless near enough and clearly nearer than
    another object, both calibrated the same way on the same training data."""

    names: list[str]
    blobs: list[Blob]
    max_distance: float = np.inf
    min_ratio: float = 1.0
    calibration: dict[str, float] = field(default_factory=dict)

    def calibrate(self, target_void: float = TARGET_VOID) -> dict[str, np.ndarray]:
        loo = loo_from_matrix(match_shapes_matrix(self.blobs, self.blobs), self.names)
        self.max_distance, self.min_ratio, self.calibration = calibrate_reject(loo, target_void)
        return loo

    def recognize(self, blob: Blob) -> Recognition:
        d = match_shapes_matrix([blob], self.blobs)[0]
        names = np.asarray(self.names)
        k = int(np.argmin(d))
        other = d[names != names[k]]
        ratio = float(other.min() / max(d[k], 1e-12)) if len(other) else np.inf
        ok = d[k] <= self.max_distance and ratio >= self.min_ratio
        return Recognition(
            str(names[k]) if ok else None, str(names[k]), float(d[k]), None, blob.blobs, "hu"
        )
