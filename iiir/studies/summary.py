"""The rows of ``figures/SUMMARY.md``: each notebook's record of its numbers, and their kinds.

A notebook ends by recording its rows (:func:`record`, one JSON file per notebook in the
figures folder); :func:`write_summary` assembles them into ``SUMMARY.md``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from iiir.config import figures_dir
from iiir.figures.style import markdown_table
from iiir.io import atomic_write, write_json

#: Where a number comes from: a method's output against the twin's truth (or a real data
#: set's reference); a value we set; a parameter fitted to something (the note says what);
#: or a twin built to the paper's value.
Kind = Literal["measured", "input", "fitted", "constructed"]
KINDS: tuple[str, ...] = get_args(Kind)


def rms(values: Iterable[float]) -> float:
    """Root mean square of the finite values (NaN when there are none)."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    return float(np.sqrt(np.mean(v**2))) if len(v) else float("nan")


@dataclass(frozen=True)
class SummaryRow:
    """One row of SUMMARY.md: the paper's value, the paper's method on the twin (reproduced),
    the improved method beside it, and where the number comes from (``kind``). A ``fitted``
    row's note names the parameter and what it was fitted to."""

    quantity: str
    kind: Kind
    unit: str
    paper: Any
    reproduced: Any
    improved: Any = None
    note: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"summary row kind must be one of {', '.join(KINDS)}: {self}")
        if self.kind == "fitted" and not self.note:
            raise ValueError(f"a fitted row must say what was fitted to what: {self}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SummaryRow:
        if not isinstance(d, dict):
            raise ValueError(f"a summary row must be an object, got {d!r}")
        missing = {"quantity", "unit", "paper", "reproduced", "kind"} - set(d)
        if missing:
            raise ValueError(f"summary row lacks {sorted(missing)}: {d}")
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"summary row has unknown fields {sorted(unknown)}: {d}")
        return cls(**{k: v for k, v in d.items() if k in names})


def summary_row(
    quantity: str, kind: Kind, unit: str, paper_value, reproduced, improved, note: str = ""
) -> SummaryRow:
    """One row of a notebook's record for SUMMARY.md."""
    return SummaryRow(quantity, kind, unit, paper_value, reproduced, improved, note)


def record(notebook: str, title: str, rows: Sequence[SummaryRow | dict[str, Any]]) -> Path:
    """Record a notebook's reproduced numbers for ``SUMMARY.md``.

    Parameters
    ----------
    notebook : the notebook's name, e.g. ``"01_calibration"``; one record per notebook
    title : the section heading in the summary
    rows : :class:`SummaryRow` (or their dict form)
    """
    checked = [r if isinstance(r, SummaryRow) else SummaryRow.from_dict(r) for r in rows]
    return write_json(
        figures_dir() / f"{notebook}_summary.json",
        {"notebook": notebook, "title": title, "rows": [r.to_dict() for r in checked]},
    )


HEADER = ["quantity", "kind", "unit", "paper", "reproduced", "improved", "note"]


def write_summary(folder: Path | None = None) -> Path:
    """Assemble every ``*_summary.json`` of the folder into ``SUMMARY.md``."""
    folder = Path(folder) if folder else figures_dir()
    parts = [
        "# Reproduced numbers beside the paper's\n",
        "Written by `python -m iiir.report` from the notebooks' records; "
        "'reproduced' is the paper's method on the digital twin, 'improved' "
        "the better method beside it on the same simulated data. The kind says "
        "where each number comes from: `measured` (a method's output against the "
        "twin's truth or a real data set's reference), `input` (a value we set), "
        "`fitted` (a parameter fitted to something; the note says to what) or "
        "`constructed` (the twin was built to the paper's value: not a reproduction).\n",
    ]
    for path in sorted(folder.glob("*_summary.json")):
        data = json.loads(path.read_text())
        parts.append(f"\n## {data['title']} (`notebooks/{data['notebook']}.ipynb`)\n\n")
        rows = [SummaryRow.from_dict(r) for r in data["rows"]]
        parts.append(markdown_table(HEADER, [[getattr(r, h) for h in HEADER] for r in rows]))
    return atomic_write(folder / "SUMMARY.md", "".join(parts))
