"""What a recognizer answers for one blob, and the share of unknown shapes a calibration
aims to return void."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Recognition:
    """One image's answer: the recognized name (None: void), the blob's class, a score."""

    name: str | None
    object_class: str | None
    score: float
    in_tolerance_percent: float | None = None
    blobs: int = 1
    method: str = "paper"

    def to_dict(self, image: str) -> dict[str, Any]:
        out = {
            "image": image,
            "name": self.name,
            "class": self.object_class,
            "score": self.score,
            "method": self.method,
        }
        if self.in_tolerance_percent is not None:
            out["in_tolerance_percent"] = self.in_tolerance_percent
        if self.blobs > 1:
            out["note"] = f"{self.blobs} blobs in the image: the largest was recognized"
        return out


#: The share of unknown objects the calibrations aim to return void.
TARGET_VOID = 0.9
