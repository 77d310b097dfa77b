"""Notebook 10's figure: the supervised plant's timeline."""

from __future__ import annotations

import json
from collections.abc import Sequence

import matplotlib.pyplot as plt


def _token(detail) -> str:
    """The job's token (part#step#attempt#program) of a "started part" event's detail."""
    try:
        d = json.loads(detail) if isinstance(detail, str) else detail
    except ValueError:
        d = detail
    return str(d.get("token", "")) if isinstance(d, dict) else str(d).strip('"')


def plant_timeline(
    events: list[dict], stations: Sequence[str], killed_at: float | None = None
) -> plt.Figure:
    """Each station's work (bars: a part's step, from its start to its end, labelled with the
    part) and its link (lost, stalled), over the batch's time; the kill marked."""
    t0 = min(e["time"] for e in events)
    fig, ax = plt.subplots(figsize=(12, 1.2 + 0.9 * len(stations)))
    row = {s: k for k, s in enumerate(stations)}
    open_work: dict[str, tuple[float, str]] = {}
    for e in sorted(events, key=lambda e: e["time"]):
        s, kind, t = e["station"], e["kind"], e["time"] - t0
        if s not in row:
            continue
        if kind == "station: started part":
            open_work[s] = (t, _token(e["detail"]))
        elif kind in ("station: done part", "station: aborted") and s in open_work:
            start, token = open_work.pop(s)
            color = "tab:green" if kind == "station: done part" else "tab:red"
            ax.barh(row[s], t - start, left=start, height=0.5, color=color, alpha=0.8)
            ax.text(start + 0.02, row[s], token.split("#")[0], va="center", fontsize=7)
        elif kind in ("station lost", "station stalled"):
            ax.plot(t, row[s], "kx", ms=10, mew=2)
            ax.annotate(kind.split()[1], (t, row[s] + 0.3), fontsize=8)
        elif kind in ("connected", "reconnected"):
            ax.plot(t, row[s], "|", color="tab:blue", ms=14, mew=2)
    for s, (start, _) in open_work.items():  # work cut off by the station's loss
        ax.barh(row[s], 0.3, left=start, height=0.5, color="tab:red", alpha=0.5)
    if killed_at is not None:
        ax.axvline(killed_at - t0, color="tab:red", ls="--", label="SIGKILL")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_yticks(range(len(stations)), stations)
    ax.set_xlabel("time since the supervisor started (s)")
    ax.set_title("The batch: each bar a part's step (green done, red cut off); x a station lost")
    return fig
