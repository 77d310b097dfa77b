"""The signature model file: every trained object, the paper's tolerance and the improved
recognizer's templates and thresholds, written by ``iiir signature train``."""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from iiir.io import read_json, write_json
from iiir.signatures.blobs import N_RULERS, blob_from_image
from iiir.signatures.improved import ImprovedRecognizer
from iiir.signatures.paper import (
    DEFAULT_VERIFICATION,
    TrainedObject,
    calibrate_paper_tolerance,
    recognize_paper,
    train_object,
)
from iiir.signatures.result import TARGET_VOID, Recognition

FORMAT = "iiir-signature-model"
#: The recognizers a model holds: the paper's and the improved one.
Recognizer = Literal["paper", "improved"]
RECOGNIZERS: tuple[str, ...] = get_args(Recognizer)


def _encode(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


def _decode(text: str, shape) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype="<f4").astype(float).reshape(shape)


@dataclass
class SignatureModel:
    """Trained objects for both recognizers, their calibrations, and how they were trained."""

    objects: list[TrainedObject]
    improved: ImprovedRecognizer
    tolerance: float  # the paper method's tolerance (relative), calibrated
    paper_calibration: dict[str, float] = field(default_factory=dict)

    def recognize(
        self,
        img: np.ndarray,
        method: Recognizer = "improved",
        tolerance: float | None = None,
        verification: float = DEFAULT_VERIFICATION,
    ) -> Recognition:
        if method not in RECOGNIZERS:
            raise ValueError(f"method must be 'paper' or 'improved', got {method!r}")
        blob = blob_from_image(img, descriptors=method == "paper")
        if method == "paper":
            return recognize_paper(
                self.objects, blob, self.tolerance if tolerance is None else tolerance, verification
            )
        return self.improved.recognize(blob)

    def summary(self) -> dict[str, Any]:
        """What was trained and how the decisions were calibrated (the model's calibration
        rates are leave-one-out estimates on the training images)."""
        return {
            "objects": len(self.objects),
            "instances": int(sum(o.instances for o in self.objects)),
            "improved": {
                "max_distance": self.improved.max_distance,
                "min_ratio": self.improved.min_ratio,
                **self.improved.calibration,
            },
            "paper": {
                "tolerance": self.tolerance,
                "verification": DEFAULT_VERIFICATION,
                **{k: v for k, v in self.paper_calibration.items() if k != "curve"},
            },
        }

    def to_dict(self) -> dict[str, Any]:
        rec = self.improved
        return {
            "format": FORMAT,
            "version": 1,
            "paper": {
                "tolerance": self.tolerance,
                "verification_default": DEFAULT_VERIFICATION,
                "calibration": self.paper_calibration,
                "rulers": N_RULERS,
                "objects": [
                    {
                        "name": o.name,
                        "instances": o.instances,
                        "descriptor_mean": o.descriptor_mean,
                        "descriptor_std": o.descriptor_std,
                        "polar_mean": o.polar_mean,
                        "polar_min": o.polar_min,
                        "polar_max": o.polar_max,
                        "offset_mean": o.offset_mean,
                    }
                    for o in self.objects
                ],
            },
            "improved": {
                "names": rec.names,
                "shape": list(rec.templates.shape),
                "templates_f4_base64": _encode(rec.templates),
                "outlines_f4_base64": _encode(np.stack([rec.shapes.real, rec.shapes.imag], 1)),
                "scales": list(rec.scales),
                "max_distance": rec.max_distance,
                "min_ratio": rec.min_ratio,
                "calibration": rec.calibration,
            },
        }

    def save(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> SignatureModel:
        d = read_json(path, "signature model")
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise ValueError(
                f"{path} is not an iiir signature model (made by iiir signature train)"
            )
        try:
            objects = [
                TrainedObject(
                    name=o["name"],
                    instances=int(o["instances"]),
                    descriptor_mean=dict(o["descriptor_mean"]),
                    descriptor_std=dict(o["descriptor_std"]),
                    polar_mean=np.asarray(o["polar_mean"], float),
                    polar_min=np.asarray(o["polar_min"], float),
                    polar_max=np.asarray(o["polar_max"], float),
                    offset_mean=np.asarray(o["offset_mean"], float),
                )
                for o in d["paper"]["objects"]
            ]
            imp = d["improved"]
            n, points = int(imp["shape"][0]), int(imp["shape"][-1])
            outlines = _decode(imp["outlines_f4_base64"], (n, 2, points))
            rec = ImprovedRecognizer(
                list(imp["names"]),
                _decode(imp["templates_f4_base64"], imp["shape"]),
                outlines[:, 0] + 1j * outlines[:, 1],
                float(imp["max_distance"]),
                float(imp["min_ratio"]),
                dict(imp.get("calibration") or {}),
                (float(imp["scales"][0]), float(imp["scales"][1])),
            )
            return cls(
                objects,
                rec,
                float(d["paper"]["tolerance"]),
                dict(d["paper"].get("calibration") or {}),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"signature model {path} is damaged ({exc})") from None


def train(
    images: dict[str, list[np.ndarray]],
    calibrate_paper: bool = True,
    target_void: float | None = None,
) -> SignatureModel:
    """Train both recognizers on images per object name, and calibrate their decisions so
    that ``target_void`` (default ``TARGET_VOID``) of unknown objects come back void."""
    target = TARGET_VOID if target_void is None else float(target_void)
    if not 0.0 < target < 1.0:
        raise ValueError(f"the target void share must be between 0 and 1, got {target}")
    if not images or any(len(v) == 0 for v in images.values()):
        raise ValueError("every object needs at least one training image")
    blobs = {name: [blob_from_image(img) for img in imgs] for name, imgs in images.items()}
    objects = [train_object(name, bs) for name, bs in blobs.items()]
    names = [name for name, bs in blobs.items() for _ in bs]
    improved = ImprovedRecognizer.from_blobs(names, [b for bs in blobs.values() for b in bs])
    if len(blobs) > 1:
        improved.calibrate(target)
    tolerance, cal = 0.1, {}
    if calibrate_paper and len(blobs) > 1:
        tolerance, cal = calibrate_paper_tolerance(objects, blobs, target_void=target)
    return SignatureModel(objects, improved, tolerance, cal)
