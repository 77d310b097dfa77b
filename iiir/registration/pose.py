"""Eq. (7): the target carried by the registration; pose errors against a reference."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from iiir.registration.model import Model
from iiir.registration.symmetry import Symmetries


def carry_target(model2scanner: np.ndarray, target_in_model: np.ndarray) -> np.ndarray:
    """The target carried into the scan: P'_t = T_ICP P_t (Eq. (7)), in S (mm)."""
    T = np.asarray(model2scanner, dtype=float)
    return T[:3, :3] @ np.asarray(target_in_model, dtype=float) + T[:3, 3]


def carry_normal(model2scanner: np.ndarray, normal_in_model: np.ndarray) -> np.ndarray:
    """The model normal n_t rotated by T_ICP into S (unit vector)."""
    n = np.asarray(model2scanner, dtype=float)[:3, :3] @ np.asarray(normal_in_model, dtype=float)
    return n / np.linalg.norm(n)


@dataclass(frozen=True)
class PoseErrors:
    """A pose against a reference: rotation (deg), centroid translation (mm) and the carried
    target's error (mm; None when no target was given)."""

    rotation_deg: float
    translation_mm: float
    target_mm: float | None = None

    def within(self, deg: float, mm: float) -> bool:
        """Within ``deg`` and ``mm`` of the reference (rotation and translation)."""
        return self.rotation_deg < deg and self.translation_mm < mm

    def to_dict(self) -> dict[str, float]:
        return {k: v for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> PoseErrors:
        return cls(float(d["rotation_deg"]), float(d["translation_mm"]), d.get("target_mm"))


def pose_errors(
    estimated: np.ndarray,
    truth: np.ndarray,
    model: Model,
    target: np.ndarray | None = None,
    symmetries: Symmetries | None = None,
) -> PoseErrors:
    """Rotation (deg), centroid translation (mm) and carried-target (mm) errors vs the truth.

    With ``symmetries``, against the nearest of the truth's equivalent poses (a
    symmetric part's poses that differ by a symmetry are the same answer; the
    target is then compared with its image under that symmetry).
    """
    options = [truth] if symmetries is None else symmetries.equivalents(truth)
    best = None
    c = model.centroid
    for ref in options:
        R = estimated[:3, :3] @ ref[:3, :3].T
        out = {
            "rotation_deg": float(np.degrees(Rotation.from_matrix(R).magnitude())),
            "translation_mm": float(
                np.linalg.norm(carry_target(estimated, c) - carry_target(ref, c))
            ),
        }
        if target is not None:
            err = carry_target(estimated, target) - carry_target(ref, target)
            out["target_mm"] = float(np.linalg.norm(err))
        key = out["rotation_deg"] / 10.0 + out["translation_mm"] / max(model.scale_mm, 1e-9)
        if best is None or key < best[0]:
            best = (key, out)
    return PoseErrors.from_dict(best[1])
