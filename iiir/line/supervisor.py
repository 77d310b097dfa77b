"""The supervisor of the line: an OPC UA client of every station (Borangiu et al., section 7).

* Supervision: a subscription per station. Periodic mode publishes at the station's
  ``interval_ms`` (the paper's ``/T`` list and interval); permanent mode monitors every item
  for every change (a 20 ms publishing interval, no sampling delay).
* Keepalive: every ``keepalive_ms`` the station's ``heartbeat`` is read with that timeout;
  two misses in a row (or a closed connection) make the station ``lost``; a heartbeat that
  stops moving for ``stall_s`` while the station still answers makes it ``stalled``.
* Rules: each change is analysed against the plant's rules (:mod:`iiir.line.rules`); a rule that
  turns true runs its actions in order: the station's methods (``Abort``, ``Kill``,
  ``Detach``, ``Execute``, ``Call``), ``takeover`` (the station's parts go back to the queue
  for a station that can run them), ``log``.
* The batch: each part goes through the route's cells; a queued step goes to an idle station
  of its cell, or, when none of the cell's own stations serves (all lost, stalled, faulted or
  detached), to one equipped for it (``can_run``), which runs that cell's program. Each
  assignment is an attempt with its own token (part, step, attempt, program); only the
  completion of the current attempt with the assigned program counts, so no part is done
  twice or by the wrong program, and a part is requeued, never dropped, when its station is
  lost.
* Events: each station's run has its own epoch; its events are stored by (station, epoch,
  sequence number), so that a restarted station's events are kept and none twice.
* The status database (:mod:`iiir.line.statusdb`) is written before anything is acted on; a
  supervisor restarted on it goes on with the batch, reading the stations' event logs for
  what happened while it was away.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from asyncua import Client, ua
from asyncua.client.ua_client import UaClientState
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

from iiir.line.plant import CELL_PROGRAMS, STANDARD_VARIABLES, Plant, StationSpec, ensure_secrets
from iiir.line.rules import compile_condition, evaluate
from iiir.line.station import NAMESPACE, quiet_asyncua
from iiir.line.statusdb import StatusDB

StationState = Literal["idle", "busy", "fault", "detached"]
STATES: tuple[str, ...] = get_args(StationState)
MISSES = 2  # keepalive reads in a row that fail before a station counts as lost


@dataclass
class _Link:
    spec: StationSpec
    client: Client | None = None
    nodes: dict[str, Any] = field(default_factory=dict)
    methods: dict[str, Any] = field(default_factory=dict)
    obj: Any = None
    link: str = "down"  # up, lost, stalled, down
    values: dict[str, Any] = field(default_factory=dict)
    heartbeat: Any = None
    heartbeat_at: float = 0.0
    misses: int = 0
    lost_at: float | None = None


class _Handler:
    def __init__(self, sup: Supervisor, name: str, by_node: dict):
        self.sup, self.name, self.by_node = sup, name, by_node

    def datachange_notification(self, node, val, data):
        dv = data.monitored_item.Value
        src = dv.SourceTimestamp.timestamp() if dv.SourceTimestamp else time.time()
        self.sup._incoming.append((self.name, self.by_node.get(node.nodeid), val, src))

    def status_change_notification(self, status):  # the subscription's own state
        pass


class Supervisor:
    """Supervise the plant's stations and run its batch; see the module."""

    def __init__(self, plant: Plant, db_path, duration: float | None = None):
        self.plant = plant
        self.db = StatusDB(db_path)
        self.duration = duration
        self.links = {s.name: _Link(s) for s in plant.stations}
        self.rules = [(r, compile_condition(r.when, list(self.links))) for r in plant.rules]
        self.fired: set[tuple[int, str]] = set()
        self._incoming: list = []
        self.latencies: list[float] = []
        self.detections: list[float] = []
        self.secrets = ensure_secrets(plant)
        self._stop = asyncio.Event()

    # ----------------------------------------------------------------- connections

    async def _connect(self, link: _Link) -> bool:
        spec, d = link.spec, self.secrets["dir"]
        client = Client(spec.endpoint, timeout=max(1.0, 4 * self.plant.keepalive_ms / 1000))
        client.application_uri = "urn:iiir:supervisor"  # as in its certificate
        client.session_timeout = 600000
        client.set_user(self.plant.supervisor_user)
        client.set_password(self.secrets["passwords"][self.plant.supervisor_user])
        mode = (
            ua.MessageSecurityMode.SignAndEncrypt
            if self.plant.policy.endswith("Encrypt")
            else ua.MessageSecurityMode.Sign
        )
        await client.set_security(
            SecurityPolicyBasic256Sha256,
            certificate=str(d / "supervisor.der"),
            private_key=str(d / "supervisor.pem"),
            server_certificate=str(d / f"{spec.name}.der"),
            mode=mode,
        )
        try:
            await asyncio.wait_for(client.connect(), timeout=3.0)
            idx = await client.get_namespace_index(NAMESPACE)
            obj = await client.nodes.objects.get_child([f"{idx}:{spec.name}"])
            nodes = {n: await obj.get_child([f"{idx}:{n}"]) for n in spec.items()}
            methods = {
                m: await obj.get_child([f"{idx}:{m}"])
                for m in ("Abort", "Kill", "Detach", "Execute", "Call")
            }
        except (TimeoutError, OSError, ua.UaError, ConnectionError):
            try:
                await client.disconnect()
            except Exception:  # noqa: BLE001 - a half-open client: nothing left to close
                pass
            return False
        link.client, link.nodes, link.methods, link.obj = client, nodes, methods, obj
        values = await client.read_values(list(nodes.values()))
        link.values.update({n: v for n, v in zip(nodes, values, strict=True)})
        by_node = {node.nodeid: name for name, node in nodes.items()}
        publish = spec.interval_ms if spec.mode == "periodic" else 20
        sampling = spec.interval_ms if spec.mode == "periodic" else 0
        sub = await client.create_subscription(publish, _Handler(self, spec.name, by_node))
        await sub.subscribe_data_change(
            list(nodes.values()),
            sampling_interval=sampling,
            queuesize=1 if spec.mode == "periodic" else 10,
        )
        link.heartbeat, link.heartbeat_at, link.misses = (
            link.values.get("heartbeat"),
            time.monotonic(),
            0,
        )
        self._import_events(spec.name, link.values.get("event_log"))
        was = link.link
        link.link = "up"
        state = self._state_of(link)
        self.db.station(spec.name, spec.cell, state)
        self.db.event(
            spec.name,
            "connected" if was == "down" else "reconnected",
            {"mode": spec.mode, "interval_ms": publish},
        )
        self._reconcile(link)
        await self._analyse(spec.name)
        return True

    async def _disconnect(self, link: _Link) -> None:
        if link.client is not None:
            try:
                await asyncio.wait_for(link.client.disconnect(), timeout=1.0)
            except Exception:  # noqa: BLE001 - the station is gone: its socket may be too
                pass
        link.client = None

    async def _keepalive(self, link: _Link) -> None:
        period = self.plant.keepalive_ms / 1000.0
        while not self._stop.is_set():
            if link.link in ("down", "lost"):
                if await self._connect(link):
                    continue
                await asyncio.sleep(max(period, 0.2))
                continue
            t0 = time.monotonic()
            try:
                hb = await asyncio.wait_for(link.nodes["heartbeat"].read_value(), timeout=period)
                link.misses = 0
                if hb != link.heartbeat:
                    link.heartbeat, link.heartbeat_at = hb, time.monotonic()
                    if link.link == "stalled":
                        await self._set_link(link, "up", "heartbeat moves again")
                elif (
                    time.monotonic() - link.heartbeat_at > self.plant.stall_s and link.link == "up"
                ):
                    await self._set_link(
                        link, "stalled", f"heartbeat still for {self.plant.stall_s} s"
                    )
            except (TimeoutError, OSError, ua.UaError, ConnectionError, AttributeError):
                link.misses += 1
                closed = link.client is None or not _alive(link.client)
                if link.misses >= MISSES or closed:
                    link.lost_at = time.time()
                    await self._set_link(link, "lost", f"{link.misses} keepalive reads failed")
                    await self._disconnect(link)
                    continue
            await asyncio.sleep(max(0.0, period - (time.monotonic() - t0)))

    async def _set_link(self, link: _Link, state: str, why: str) -> None:
        link.link = state
        self.db.event(link.spec.name, f"station {state}", why)
        self.db.station(link.spec.name, link.spec.cell, self._state_of(link))
        await self._analyse(link.spec.name)

    def _state_of(self, link: _Link) -> str:
        if link.link != "up":
            return link.link
        s = link.values.get("state")
        return s if s in STATES else "malformed"

    # ----------------------------------------------------------------- changes

    async def _drain(self) -> None:
        while not self._stop.is_set():
            await asyncio.sleep(0.005)
            if not self._incoming:
                continue
            batch, self._incoming = self._incoming, []
            rows, changed = [], set()
            for station, name, value, src in batch:
                if name is None:
                    continue
                link = self.links[station]
                old = link.values.get(name)
                link.values[name] = value
                rows.append((station, name, _jsonable(value), src))
                changed.add(station)
                if name == "state" and value != old:
                    kind = "state" if value in STATES else "malformed value"
                    self.db.event(station, kind, {"from": old, "to": value})
                    self.db.station(station, link.spec.cell, self._state_of(link))
                elif name == "fault" and value and not old:
                    self.db.event(station, "fault", "fault signal set")
                elif (
                    name == "cycle_time_s" and isinstance(value, float) and not math.isfinite(value)
                ):
                    self.db.event(station, "malformed value", {"cycle_time_s": str(value)})
                elif name == "done_token" and value and value != old:
                    self._completion(station, str(value))
                elif name == "event_log":
                    self._import_events(station, value)
            self.db.variables(rows)
            now = time.time()
            self.latencies.extend(now - r[3] for r in rows)
            for station in changed:
                await self._analyse(station)

    def _import_events(self, station: str, log) -> None:
        try:
            events = json.loads(log) if isinstance(log, str) else []
            if not isinstance(events, list):
                raise ValueError
        except ValueError:
            self.db.event(station, "malformed value", {"event_log": str(log)[:200]})
            return
        last: dict[str | None, int] = {}
        for e in events:
            if not (isinstance(e, dict) and isinstance(e.get("seq"), int)):
                continue
            epoch = e.get("epoch") if isinstance(e.get("epoch"), str) else None
            if epoch not in last:
                last[epoch] = self.db.last_station_seq(station, epoch)
            if e["seq"] > last[epoch]:
                self.db.event(
                    station,
                    f"station: {e.get('kind')}",
                    e.get("detail", ""),
                    seq=e["seq"],
                    when=float(e.get("t", time.time())),
                    epoch=epoch,
                )
                last[epoch] = e["seq"]

    def _completion(self, station: str, token: str) -> None:
        try:
            p, s, a, program = token.split("#")
            pid, step, attempt = int(p), int(s), int(a)
        except ValueError:
            self.db.event(station, "malformed value", {"done_token": token})
            return
        part = self.db.part(pid) if 1 <= pid <= self.plant.parts else None
        if part is None:
            self.db.event(station, "malformed value", {"done_token": token})
            return
        if part["step"] == step and self.db.complete_step(pid, attempt, program):
            self.db.event(
                station,
                "part step done",
                {"part": pid, "step": step, "attempt": attempt, "program": program},
            )
        else:
            self.db.event(
                station,
                "completion ignored",
                {
                    "part": pid,
                    "step": step,
                    "attempt": attempt,
                    "program": program,
                    "current": part["attempt"],
                    "state": part["state"],
                },
            )

    # ----------------------------------------------------------------- rules

    def _context(self) -> dict[str, dict[str, Any]]:
        out = {}
        for name, link in self.links.items():
            v = dict(link.values)
            v.update(
                link=link.link,
                name=name,
                cell=link.spec.cell,
                malformed=self._state_of(link) == "malformed"
                or (
                    isinstance(v.get("cycle_time_s"), float)
                    and not math.isfinite(v["cycle_time_s"])
                ),
            )
            out[name] = v
        return out

    async def _analyse(self, station: str) -> None:
        ctx = self._context()
        for k, (rule, tree) in enumerate(self.rules):
            key = (k, station)
            if evaluate(tree, station, ctx):
                if key in self.fired:
                    continue
                self.fired.add(key)
                self.db.event(station, "rule fired", rule.name)
                for action in rule.do:
                    await self._act(station, action, rule.name)
            else:
                self.fired.discard(key)

    async def _act(self, station: str, action: dict, reason: str) -> None:
        name = action["action"]
        target = station if action.get("station", "self") == "self" else action["station"]
        link = self.links[target]
        if name == "log":
            self.db.action(target, name, reason, "logged")
            return
        if name == "takeover":
            moved = [p["id"] for p in self.db.parts("assigned") if p["station"] == target]
            for pid in moved:
                self.db.requeue(pid)
            self.db.action(target, name, reason, f"requeued parts {moved}")
            return
        args = {
            "Kill": [ua.Variant(int(action.get("args", 0) or 0), ua.VariantType.Int64)],
            "Execute": [str(action.get("program", "")), str(action.get("args", ""))],
            "Call": [str(action.get("program", "")), str(action.get("args", ""))],
        }.get(name, [])
        result = await self._call(link, name, *args)
        self.db.action(
            target,
            name if name not in ("Execute", "Call") else f"{name}({action.get('program', '')})",
            reason,
            result,
        )

    async def _call(self, link: _Link, method: str, *args) -> str:
        if link.client is None or link.link == "lost":
            return "not sent: the station is not connected"
        try:
            out = await asyncio.wait_for(
                link.obj.call_method(link.methods[method], *args), timeout=2.0
            )
            return str(out)
        except (TimeoutError, OSError, ua.UaError, ConnectionError) as exc:
            return f"failed: {type(exc).__name__}"

    # ----------------------------------------------------------------- the batch

    def _reconcile(self, link: _Link) -> None:
        """After (re)connecting: parts the database holds as assigned to this station are
        checked against what the station says it did."""
        name = link.spec.name
        for p in self.db.parts("assigned"):
            if p["station"] != name:
                continue
            cell = p["route"][p["step"]]
            token = f"{p['id']}#{p['step']}#{p['attempt']}#{CELL_PROGRAMS[cell]}"
            if link.values.get("done_token") == token:
                self._completion(name, token)
            elif link.values.get("busy") and link.values.get("part_id") == token:
                continue
            else:
                self.db.requeue(p["id"])
                self.db.event(name, "requeued", {"part": p["id"], "token": token})

    def _serving(self, link: _Link) -> bool:
        """Whether a station serves its cell: connected, answering, neither faulted nor
        detached (busy counts: its cell's steps wait for it)."""
        return (
            link.link == "up"
            and not link.values.get("fault")
            and link.values.get("state") in ("idle", "busy")
        )

    def _candidates(self, cell: str) -> list[str]:
        """The stations a step of ``cell`` may go to, in order: the cell's own; only when
        none of them serves, those equipped for it (``can_run``)."""
        own = [n for n, k in self.links.items() if k.spec.cell == cell]
        if any(self._serving(self.links[n]) for n in own):
            return own
        return [n for n, k in self.links.items() if k.spec.cell != cell and k.spec.can_run(cell)]

    async def _dispatch(self) -> None:
        while not self._stop.is_set():
            await asyncio.sleep(0.05)
            parts = self.db.parts()
            queued = [p for p in parts if p["state"] == "queued"]
            busy = {p["station"] for p in parts if p["state"] == "assigned"}
            for p in queued:
                cell = p["route"][p["step"]]
                for name in self._candidates(cell):
                    link = self.links[name]
                    if (
                        name in busy
                        or link.link != "up"
                        or link.values.get("state") != "idle"
                        or link.values.get("fault")
                    ):
                        continue
                    attempt = p["attempt"] + 1
                    program = CELL_PROGRAMS[cell]
                    self.db.assign(p["id"], name, attempt, cell, program)
                    job = json.dumps(
                        {
                            "part": p["id"],
                            "step": p["step"],
                            "attempt": attempt,
                            "cell": cell,
                            "program": program,
                        }
                    )
                    result = await self._call(link, "Execute", "process", job)
                    self.db.action(
                        name,
                        "Execute(process)",
                        f"part {p['id']} step {p['step']} ({cell}: {program})",
                        result,
                    )
                    busy.add(name)  # no second try on this station in this pass
                    if "accepted" in result:
                        link.values["state"] = "busy"  # until its own change arrives
                    else:
                        self.db.requeue(p["id"])
                    break

    async def run(self) -> int:
        """Supervise until the batch is accounted for (exit status 0) or ``duration`` runs
        out (1)."""
        quiet_asyncua()
        self.db.init_parts(self.plant.parts, self.plant.route)
        for s in self.plant.stations:
            self.db.station(s.name, s.cell, "down")
        self.db.event(
            None, "supervisor started", {"parts": self.plant.parts, "route": list(self.plant.route)}
        )
        tasks = [asyncio.create_task(self._keepalive(link)) for link in self.links.values()]
        tasks += [asyncio.create_task(self._drain()), asyncio.create_task(self._dispatch())]
        t0 = time.monotonic()
        code = 1
        try:
            while self.duration is None or time.monotonic() - t0 < self.duration:
                await asyncio.sleep(0.1)
                if self.plant.parts and len(self.db.parts("done")) == self.plant.parts:
                    code = 0
                    break
        finally:
            self._stop.set()
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            for link in self.links.values():
                await self._disconnect(link)
            self.db.event(None, "supervisor stopped", "batch done" if code == 0 else "time up")
            self.db.close()
        return code


def _alive(client: Client) -> bool:
    """Whether the client is still connected, by asyncua's public connection state (a killed
    station closes its socket at once, and the state leaves ``CONNECTED``)."""
    return client.state is UaClientState.CONNECTED


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v if isinstance(v, (bool, int, float, str)) or v is None else str(v)


def supervise(plant: Plant, db_path, duration: float | None = None) -> int:
    return asyncio.run(Supervisor(plant, db_path, duration).run())


__all__ = ["STANDARD_VARIABLES", "Supervisor", "supervise"]
