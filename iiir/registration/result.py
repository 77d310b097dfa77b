"""The registration's answer, as it crosses into the rest of iiir and into files."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from iiir.frames import check_transform
from iiir.io import read_json, write_json
from iiir.registration.verify import Candidate, PoseStd

Status = Literal["ok", "failed", "ambiguous"]
STATUSES: tuple[str, ...] = ("ok", "failed", "ambiguous")


@dataclass(frozen=True)
class RegistrationResult:
    """A status, the pose, its quality, the alternatives, and what the scan said of itself."""

    status: Status
    model2scanner: np.ndarray
    fitness: float
    inlier_rmse_mm: float
    coverage: float
    candidates: list[Candidate]
    method: str
    reason: str = ""
    noise_mm: float = float("nan")
    pose_std: PoseStd | None = None
    seconds: float = float("nan")
    symmetries: dict[str, Any] = field(default_factory=dict)
    scan: dict[str, Any] = field(default_factory=dict)
    viewpoint: dict[str, Any] = field(default_factory=dict)
    voxel_mm: float = float("nan")
    warnings: list[str] = field(default_factory=list)
    # the scan's points on the table or belt under the part, when it held them and was
    # registered again without them: {"share": of the scan, "plane": (a, b, c, d) in S, the
    # normal toward the scanner}; empty otherwise
    support: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict[str, Any]:
        """The JSON form written by ``iiir register``."""
        return {
            "status": self.status,
            "reason": self.reason,
            "method": self.method,
            "model2scanner": self.model2scanner,
            "fitness": self.fitness,
            "inlier_rmse_mm": self.inlier_rmse_mm,
            "coverage": self.coverage,
            "support": self.support,
            "noise_mm": self.noise_mm,
            "pose_std": asdict(self.pose_std) if self.pose_std is not None else {},
            "symmetries": self.symmetries,
            "candidates": [c.to_dict() for c in self.candidates],
            "scan": self.scan,
            "viewpoint": self.viewpoint,
            "voxel_mm": self.voxel_mm,
            "seconds": self.seconds,
            "warnings": self.warnings,
        }

    def save(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, d: dict[str, Any], what: str = "registration") -> RegistrationResult:
        if not isinstance(d, dict) or "status" not in d or "model2scanner" not in d:
            raise ValueError(f"{what} is not a registration result (needs status, model2scanner)")
        if d["status"] not in STATUSES:
            raise ValueError(f"{what}: status must be one of {', '.join(STATUSES)}")

        def num(key):
            v = d.get(key)
            return float("nan") if v is None else float(v)

        cands = []
        for c in d.get("candidates", []):
            cands.append(
                Candidate(
                    model2scanner=check_transform(c["model2scanner"], f"{what} candidate"),
                    fitness=float(c.get("fitness") or 0.0),
                    inlier_rmse_mm=float(c.get("inlier_rmse_mm") or np.nan),
                    coverage=float(c.get("coverage") or 0.0),
                    seen_through=float(c.get("seen_through") or 0.0),
                    cost=float(c.get("cost_mm2") or 0.0),
                    sigma_mm=float(c.get("residual_sigma_mm") or np.nan),
                    evidence=float(c.get("evidence") or 0.0),
                    likelihood_ratio=float(c.get("likelihood_ratio") or 0.0),
                )
            )
        return cls(
            status=d["status"],
            model2scanner=check_transform(d["model2scanner"], f"{what} model2scanner", rigid=True),
            fitness=num("fitness"),
            inlier_rmse_mm=num("inlier_rmse_mm"),
            coverage=num("coverage"),
            candidates=cands,
            method=str(d.get("method", "")),
            reason=str(d.get("reason", "")),
            noise_mm=num("noise_mm"),
            pose_std=PoseStd.from_dict(d.get("pose_std") or {}),
            seconds=num("seconds"),
            symmetries=dict(d.get("symmetries") or {}),
            scan=dict(d.get("scan") or {}),
            viewpoint=dict(d.get("viewpoint") or {}),
            voxel_mm=num("voxel_mm"),
            warnings=list(d.get("warnings") or []),
            support=dict(d.get("support") or {}),
        )

    @classmethod
    def load(cls, path: str | Path) -> RegistrationResult:
        return cls.from_dict(read_json(path, "registration file"), f"registration file {path}")
