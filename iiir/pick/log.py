"""Record a pick run's messages to an MCAP log, and replay the pipeline from the log alone.

Channels (JSON, :mod:`iiir.mcaplog`): ``/iiir/cell`` the pick cell's description,
``/iiir/run`` the run's settings, ``/iiir/teaching`` the teaching data (images as PNG),
``/iiir/frame`` every frame a pipeline saw (both cameras' images, the receipt time and
the exposure stamp), ``/iiir/command`` its pick command, ``/iiir/truth`` the twin's
judgement of each pick (read only by the scorer, after the pipeline is done).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from iiir.mcaplog import JsonLog, array, png, read_topics, unarray, unpng
from iiir.pick import kwon
from iiir.pick.messages import PickCell, PickCommand, Teaching, TopFrame

FORMAT = "iiir-pick-log/1"
TOPICS = ("cell", "run", "teaching", "frame", "command", "truth")
IMAGES = ("sheet_image", "side_gauge_image")


class PickRecorder:
    """A pick run's log being written."""

    def __init__(self, path: str | Path, cell: PickCell, settings: dict[str, Any]):
        self._log = JsonLog(path, TOPICS, images=())
        self._log.put("cell", cell.to_dict())
        self._log.put("run", {**settings, "format": FORMAT})

    def teaching(self, trial: int, t: Teaching) -> None:
        d: dict[str, Any] = {"trial": trial}
        for f in fields(t):
            v = getattr(t, f.name)
            if v is not None:
                d[f.name] = {"png": png(v)} if f.name in IMAGES else array(v)
        self._log.put("teaching", d)

    def frame(self, trial: int, index: int, f: TopFrame) -> None:
        self._log.put(
            "frame",
            {
                "trial": trial,
                "index": index,
                "top": png(f.top),
                "side": png(f.side),
                "received_at": f.received_at,
                "exposed_at": f.exposed_at,
            },
            f.received_at,
        )

    def command(self, trial: int, after_frame: int, c: PickCommand) -> None:
        self._log.put(
            "command",
            {
                "trial": trial,
                "after_frame": after_frame,
                "target": array(c.target),
                "speed_percent": c.speed_percent,
                "sent_at": c.sent_at,
                "start_at": c.start_at,
            },
        )

    def truth(self, trial: int, outcome: dict[str, Any]) -> None:
        self._log.put("truth", {"trial": trial, **outcome})

    def close(self, keep: bool = True) -> None:
        self._log.close(keep)


@dataclass(frozen=True)
class PickReplay:
    """A pipeline run again on a pick log: its rows and summary (the logged truth judging its
    commands) and whether every command was the logged one."""

    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    commands_match: bool


def _teaching(d: dict[str, Any]) -> Teaching:
    kw = {}
    for f in fields(Teaching):
        if f.name in d:
            kw[f.name] = unpng(d[f.name]["png"]) if f.name in IMAGES else unarray(d[f.name])
    return Teaching(**kw)


def replay_pick(path: str | Path, cell: PickCell | None = None, method: str | None = None):
    """Run the logged pipeline (or ``method``), told the logged cell (or ``cell``), on the
    logged teaching data and frames; compare its commands with the logged ones."""
    from iiir.pick.summary import pick_row, summarize

    log = read_topics(path, "pick log")
    if not log.get("run") or log["run"][0].get("format") != FORMAT or not log.get("cell"):
        raise ValueError(f"{path} is not an {FORMAT} log")
    run = log["run"][0]
    cell = cell or PickCell.from_dict(log["cell"][0], f"log {path} cell")
    method = method or run["method"]
    teach, pipeline = kwon.PIPELINES[method]
    taught = {d["trial"]: d for d in log.get("teaching", [])}
    if 0 not in taught:
        raise ValueError(f"log {path} is cut short: it holds no teaching data")
    teaching = _teaching(taught[0])
    needs = {
        "sheet": "sheet_image",
        "side_gauge": "side_gauge_image",
        "side_teach": "side_teach_px",
    }
    missing = [i for i in kwon.TEACHING[method] if getattr(teaching, needs[i]) is None]
    if missing:
        raise ValueError(
            f"log {path} holds no {', '.join(missing)} teaching: the {method} pipeline needs it"
        )
    cal = teach(cell, teaching)
    frames: dict[int, list[dict]] = {}
    for d in log.get("frame", []):
        frames.setdefault(d["trial"], []).append(d)
    logged = {d["trial"]: d for d in log.get("command", [])}
    truth = {d["trial"]: d for d in log.get("truth", [])}
    rows, same = [], True
    for trial in range(int(run["trials"])):
        if trial not in truth or trial not in frames:
            raise ValueError(f"log {path} is cut short: trial {trial + 1} is missing")
        picker = pipeline(cell, cal)
        command = None
        for d in frames[trial]:
            f = TopFrame(unpng(d["top"]), unpng(d["side"]), d["received_at"], d["exposed_at"])
            if (command := picker.on_frame(f)) is not None:
                break
        c = logged.get(trial)
        same &= command is not None and c is not None and _same(command, c)
        outcome = {k: v for k, v in truth[trial].items() if k != "trial"}
        if command is not None:
            rows.append(pick_row(trial, outcome, picker.plan))
    summary = summarize(rows, run["speed_mm_s"], method, run["seed"])
    return PickReplay(rows, summary, bool(same))


def _same(c: PickCommand, d: dict[str, Any]) -> bool:
    return (
        np.array_equal(np.asarray(c.target), unarray(d["target"]))
        and c.speed_percent == d["speed_percent"]
        and c.sent_at == d["sent_at"]
        and c.start_at == d["start_at"]
    )
