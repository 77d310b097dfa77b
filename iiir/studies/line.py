"""Notebook 10's study: the supervised line on loopback, a station killed midway."""

from __future__ import annotations

import time
from pathlib import Path

from iiir.line.control import kill, start_stations, start_supervisor, stop
from iiir.line.control import local_copy as local_copy
from iiir.line.plant import load_plant as load_plant
from iiir.line.statusdb import query as query
from iiir.line.statusdb import read_status
from iiir.studies.summary import summary_row


def run_with_a_kill(config, db, victim: str, log_dir, seconds: float = 600.0):
    """Run the plant's batch under its supervisor and SIGKILL station ``victim`` once the
    first part is done: (the supervisor's exit status, the kill's time). Stops everything it
    started, whatever happens."""
    db, log_dir = Path(db), Path(log_dir)
    stations = start_stations(config, log_dir=log_dir)
    supervisor = start_supervisor(config, db, seconds, log=log_dir / "supervisor.log")
    try:
        while not db.exists() or read_status(db, events=0)["parts"]["done"] < 1:
            if supervisor.poll() is not None:
                raise RuntimeError(f"the supervisor ended early (see {log_dir})")
            time.sleep(0.1)
        killed_at = kill(stations[victim])
        code = supervisor.wait(timeout=seconds)
    finally:
        stop([supervisor])
        stop(stations)
    return code, killed_at


def detection_delay(events: list[dict], station: str, since: float) -> float:
    """Seconds from ``since`` to the first "station lost" event of ``station`` after it."""
    lost = [
        e["time"]
        for e in events
        if e["station"] == station and e["kind"] == "station lost" and e["time"] >= since
    ]
    if not lost:
        raise ValueError(f"no loss of {station!r} recorded after t = {since}")
    return min(lost) - since


def steps_per_station(events: list[dict], names) -> dict[str, int]:
    """How many part steps each station completed (its "part step done" events)."""
    steps = dict.fromkeys(names, 0)
    for e in events:
        if e["kind"] == "part step done" and e["station"] in steps:
            steps[e["station"]] += 1
    return steps


def supervisor_records(detection_s: float, parts: dict) -> list[dict]:
    """Notebook 10's rows of SUMMARY.md."""

    return [
        summary_row(
            "station loss detected after SIGKILL (250 ms keepalive)",
            "measured",
            "s",
            None,
            detection_s,
            None,
            "the demo plant, one kill",
        ),
        summary_row(
            "parts done of the batch",
            "measured",
            "parts",
            None,
            parts["done"],
            None,
            f"{parts['total']} parts; lost {parts['lost']}, done twice {parts['done_twice']}",
        ),
    ]
