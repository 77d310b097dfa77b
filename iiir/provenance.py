"""Where a value of a cell description came from: measured by a procedure, an input, or truth."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal


@dataclass(frozen=True)
class Provenance:
    """One value's origin: ``measured`` by a procedure (its number of measurements and its
    standard uncertainty), an ``input`` we set, or the twin's ``truth``."""

    kind: Literal["measured", "input", "truth"]
    procedure: str = ""
    n: int | None = None
    std: float | list[float] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "procedure": self.procedure, "n": self.n, "std": self.std}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Provenance:
        return cls(d["kind"], d.get("procedure", ""), d.get("n"), d.get("std"))
