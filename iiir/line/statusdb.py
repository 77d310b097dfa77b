"""The supervisor's status database: SQLite in WAL mode (Borangiu et al., section 7).

Tables: ``stations`` (name, cell, state, seen), ``variables`` (the last value of each
station's item and its time), ``events`` (every state change and fault, timestamped; a
station's own events keep their key, the station's run (its epoch) and its sequence number in
that run, so that none is stored twice or lost across a station's or the supervisor's
restart), ``actions`` (what was done, on which station, why, the result), ``parts`` (each
part's route, step, state, station and attempt) and ``steps`` (every attempt at a part's step:
the cell, the station that ran it, the cell's program it ran, and how it ended). Every write
is one transaction (``BEGIN IMMEDIATE`` ... ``COMMIT``, rolled back whole on any error),
committed before the supervisor acts on it.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal, get_args

SCHEMA = """
CREATE TABLE IF NOT EXISTS stations (
    name TEXT PRIMARY KEY, cell TEXT NOT NULL, state TEXT NOT NULL, seen REAL);
CREATE TABLE IF NOT EXISTS variables (
    station TEXT NOT NULL, name TEXT NOT NULL, value TEXT, source_time REAL, stored_time REAL,
    PRIMARY KEY (station, name));
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY AUTOINCREMENT, time REAL NOT NULL, station TEXT, kind TEXT NOT NULL,
    detail TEXT, station_epoch TEXT, station_seq INTEGER,
    UNIQUE (station, station_epoch, station_seq));
CREATE TABLE IF NOT EXISTS actions (
    id INTEGER PRIMARY KEY AUTOINCREMENT, time REAL NOT NULL, station TEXT, action TEXT NOT NULL,
    reason TEXT, result TEXT);
CREATE TABLE IF NOT EXISTS parts (
    id INTEGER PRIMARY KEY, route TEXT NOT NULL, step INTEGER NOT NULL, state TEXT NOT NULL,
    station TEXT, attempt INTEGER NOT NULL DEFAULT 0, completions INTEGER NOT NULL DEFAULT 0,
    updated REAL);
CREATE TABLE IF NOT EXISTS steps (
    part INTEGER NOT NULL, step INTEGER NOT NULL, attempt INTEGER NOT NULL, cell TEXT NOT NULL,
    station TEXT NOT NULL, program TEXT NOT NULL, result TEXT NOT NULL, started REAL,
    finished REAL, PRIMARY KEY (part, attempt));
"""
PartState = Literal["queued", "assigned", "done", "lost"]
PART_STATES: tuple[str, ...] = get_args(PartState)
#: How an attempt at a step ended (``running`` while it runs).
StepResult = Literal["running", "done", "requeued", "wrong program"]
_PART_COLUMNS = "id, route, step, state, station, attempt, completions"


def _part(r) -> dict:
    return {
        "id": r[0],
        "route": json.loads(r[1]),
        "step": r[2],
        "state": r[3],
        "station": r[4],
        "attempt": r[5],
        "completions": r[6],
    }


class StatusDB:
    """A connection to the status database (created, in WAL mode, on first open)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_file():
            raise ValueError(f"{self.path} is not a file")
        # autocommit: every transaction is begun and ended here, explicitly (:meth:`write`)
        self.con = sqlite3.connect(str(self.path), timeout=10.0, isolation_level=None)
        try:
            self.con.execute("PRAGMA journal_mode=WAL")
            self.con.execute("PRAGMA synchronous=NORMAL")
            columns = {r[1] for r in self.con.execute("PRAGMA table_info(events)")}
            if columns and "station_epoch" not in columns:
                raise ValueError(
                    f"{self.path} is a status database of an older layout (events without "
                    "station epochs); start a new one"
                )
            self.con.executescript(SCHEMA)
        except sqlite3.DatabaseError as exc:
            self.con.close()
            raise ValueError(f"{self.path} is not a status database ({exc})") from None
        except ValueError:
            self.con.close()
            raise

    def close(self) -> None:
        self.con.close()

    # ----------------------------------------------------------------- writes

    @contextmanager
    def write(self) -> Iterator[sqlite3.Connection]:
        """One transaction: ``BEGIN IMMEDIATE`` (the write lock at once), ``COMMIT`` at the
        end of the block, ``ROLLBACK`` of all of it on any error."""
        self.con.execute("BEGIN IMMEDIATE")
        try:
            yield self.con
        except BaseException:
            self.con.execute("ROLLBACK")
            raise
        self.con.execute("COMMIT")

    def station(self, name: str, cell: str, state: str) -> None:
        with self.write() as con:
            con.execute(
                "INSERT INTO stations(name, cell, state, seen) VALUES (?, ?, ?, ?) "
                "ON CONFLICT(name) DO UPDATE SET state=excluded.state, seen=excluded.seen",
                (name, cell, state, time.time()),
            )

    def variables(self, rows: list[tuple[str, str, Any, float]]) -> None:
        """Upsert (station, name, value, source time) rows in one transaction."""
        now = time.time()
        with self.write() as con:
            con.executemany(
                "INSERT INTO variables(station, name, value, source_time, stored_time) "
                "VALUES (?, ?, ?, ?, ?) ON CONFLICT(station, name) DO UPDATE SET "
                "value=excluded.value, source_time=excluded.source_time, "
                "stored_time=excluded.stored_time",
                [(s, n, json.dumps(v), t, now) for s, n, v, t in rows],
            )

    def event(
        self,
        station: str | None,
        kind: str,
        detail: Any = "",
        seq: int | None = None,
        when: float | None = None,
        epoch: str | None = None,
    ) -> bool:
        """Store an event; a station's event already stored (the same station, run and
        sequence number) is not stored again (False)."""
        try:
            with self.write() as con:
                con.execute(
                    "INSERT INTO events(time, station, kind, detail, station_epoch, station_seq) "
                    "VALUES (?,?,?,?,?,?)",
                    (
                        time.time() if when is None else when,
                        station,
                        kind,
                        detail if isinstance(detail, str) else json.dumps(detail),
                        epoch,
                        seq,
                    ),
                )
            return True
        except sqlite3.IntegrityError:
            return False

    def last_station_seq(self, station: str, epoch: str | None = None) -> int:
        """The highest sequence number stored of the station's run ``epoch``."""
        row = self.con.execute(
            "SELECT MAX(station_seq) FROM events WHERE station = ? AND station_epoch IS ?",
            (station, epoch),
        ).fetchone()
        return int(row[0]) if row and row[0] is not None else 0

    def action(self, station: str | None, action: str, reason: str, result: str) -> None:
        with self.write() as con:
            con.execute(
                "INSERT INTO actions(time, station, action, reason, result) VALUES (?,?,?,?,?)",
                (time.time(), station, action, reason, result),
            )

    def init_parts(self, count: int, route: tuple[str, ...]) -> None:
        """The batch's parts, queued, unless this database already holds a batch."""
        with self.write() as con:
            n = con.execute("SELECT COUNT(*) FROM parts").fetchone()[0]
            if n:
                if n != count:
                    raise ValueError(f"{self.path} holds a batch of {n} parts, not {count}")
                return
            con.executemany(
                "INSERT INTO parts(id, route, step, state, updated) VALUES (?, ?, 0, 'queued', ?)",
                [(k + 1, json.dumps(list(route)), time.time()) for k in range(count)],
            )

    def part(self, pid: int) -> dict | None:
        r = self.con.execute(f"SELECT {_PART_COLUMNS} FROM parts WHERE id = ?", (pid,)).fetchone()
        return None if r is None else _part(r)

    def parts(self, state: str | None = None) -> list[dict]:
        """Every part (of one state), in one query."""
        where = " WHERE state = ?" if state else ""
        sql = f"SELECT {_PART_COLUMNS} FROM parts{where} ORDER BY id"
        return [_part(r) for r in self.con.execute(sql, (state,) if state else ())]

    def assign(self, pid: int, station: str, attempt: int, cell: str, program: str) -> None:
        """The part's current step goes to ``station`` as attempt ``attempt``, to run the
        cell's ``program``: the part and the attempt's row, together."""
        now = time.time()
        with self.write() as con:
            con.execute(
                "UPDATE parts SET state='assigned', station=?, attempt=?, updated=? WHERE id=?",
                (station, attempt, now, pid),
            )
            step = con.execute("SELECT step FROM parts WHERE id = ?", (pid,)).fetchone()[0]
            con.execute(
                "INSERT INTO steps(part, step, attempt, cell, station, program, result, started) "
                "VALUES (?, ?, ?, ?, ?, ?, 'running', ?)",
                (pid, step, attempt, cell, station, program, now),
            )

    def requeue(self, pid: int) -> None:
        """The part back in the queue; its running attempt ends ``requeued``."""
        now = time.time()
        with self.write() as con:
            con.execute(
                "UPDATE steps SET result='requeued', finished=? WHERE part=? AND result='running'",
                (now, pid),
            )
            con.execute(
                "UPDATE parts SET state='queued', station=NULL, updated=? WHERE id=?", (now, pid)
            )

    def complete_step(self, pid: int, attempt: int, program: str | None = None) -> bool:
        """Record the current attempt's completion: the part moves to its next step (or is
        done). A completion of any other attempt changes nothing (False). ``program``, the one
        the station says it ran, is checked against the one assigned: another ends the attempt
        ``wrong program`` and requeues the step (False)."""
        now = time.time()
        with self.write() as con:
            r = con.execute(
                "SELECT route, step, state, attempt FROM parts WHERE id = ?", (pid,)
            ).fetchone()
            if r is None or r[2] != "assigned" or r[3] != attempt:
                return False
            assigned = con.execute(
                "SELECT program FROM steps WHERE part = ? AND attempt = ?", (pid, attempt)
            ).fetchone()
            if program is not None and assigned is not None and assigned[0] != program:
                con.execute(
                    "UPDATE steps SET result='wrong program', finished=? "
                    "WHERE part=? AND attempt=?",
                    (now, pid, attempt),
                )
                con.execute(
                    "UPDATE parts SET state='queued', station=NULL, updated=? WHERE id=?",
                    (now, pid),
                )
                return False
            step = r[1] + 1
            state = "done" if step >= len(json.loads(r[0])) else "queued"
            con.execute(
                "UPDATE parts SET step=?, state=?, station=NULL, completions=completions+1, "
                "updated=? WHERE id=?",
                (step, state, now, pid),
            )
            con.execute(
                "UPDATE steps SET result='done', finished=? WHERE part=? AND attempt=?",
                (now, pid, attempt),
            )
            return True

    # ----------------------------------------------------------------- reads

    def status(self, events: int = 200) -> dict[str, Any]:
        """``iiir status``'s JSON: parts (total, done, in_flight, queued, lost, done_twice, and
        per part its steps' attempts: ``items``), stations, and the latest events and actions."""
        counts = dict(self.con.execute("SELECT state, COUNT(*) FROM parts GROUP BY state"))
        total = sum(counts.values())
        stations = [
            {"name": n, "cell": c, "state": s}
            for n, c, s in self.con.execute("SELECT name, cell, state FROM stations ORDER BY name")
        ]
        ev = [
            {"time": t, "station": s, "kind": k, "detail": d}
            for t, s, k, d in self.con.execute(
                "SELECT time, station, kind, detail FROM events ORDER BY id DESC LIMIT ?", (events,)
            )
        ][::-1]
        ac = [
            {"time": t, "station": s, "action": a, "reason": r, "result": res}
            for t, s, a, r, res in self.con.execute(
                "SELECT time, station, action, reason, result FROM actions "
                "ORDER BY id DESC LIMIT ?",
                (events,),
            )
        ][::-1]
        twice = self.con.execute(
            "SELECT COUNT(*) FROM parts WHERE completions > json_array_length(route)"
        ).fetchone()[0]
        items: dict[int, list[dict]] = {}
        for part, cell, station, program, result, attempt in self.con.execute(
            "SELECT part, cell, station, program, result, attempt FROM steps ORDER BY part, attempt"
        ):
            items.setdefault(part, []).append(
                {
                    "cell": cell,
                    "station": station,
                    "program": program,
                    "result": result,
                    "attempt": attempt,
                }
            )
        return {
            "parts": {
                "total": total,
                "done": counts.get("done", 0),
                "in_flight": counts.get("assigned", 0),
                "queued": counts.get("queued", 0),
                "lost": counts.get("lost", 0),
                "done_twice": twice,
                "items": [{"part": k, "steps": v} for k, v in sorted(items.items())],
            },
            "stations": stations,
            "events": ev,
            "actions": ac,
        }


def query(path: str | Path, sql: str, last: int | None = None) -> tuple[list[str], list[list]]:
    """(column names, rows) of a read-only SQL query on a status database; ``last`` keeps
    only the last rows."""
    con = sqlite3.connect(f"file:{Path(path)}?mode=ro", uri=True)
    try:
        cur = con.execute(sql)
        rows = [list(r) for r in cur.fetchall()]
        return [d[0] for d in cur.description], rows[-last:] if last else rows
    finally:
        con.close()


def read_status(path: str | Path, events: int = 200) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"status database not found: {p}")
    db = StatusDB(p)
    try:
        return db.status(events)
    except sqlite3.DatabaseError as exc:
        raise ValueError(f"{p} is not a status database ({exc})") from None
    finally:
        db.close()
