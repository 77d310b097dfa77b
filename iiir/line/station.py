"""A station of the supervised line as an OPC UA server (asyncua) (Borangiu et al., section 7).

It exposes its variables and signals (``state``, ``busy``, ``fault``, ``part_id``,
``cycle_time_s``, ``heartbeat``, ``done_token``, its event log with this run's epoch, and the
plant file's own) and the methods the paper's server commands: ``Abort``, ``Kill(task)``,
``Detach``, ``Execute(program, args)`` and ``Call(program, args)``. ``Execute("process",
job)`` runs one step of a part: the job names the cell and its program
(:data:`iiir.line.plant.CELL_PROGRAMS`), which the station runs if it is equipped for that cell
(its own, or one of ``can_run``): the twin cell's work (an inspection of the plate, or a pick
from the belt), or a simulated stand-in of set length. Each accepted job is a numbered task;
``Kill(n)`` stops task n (``Kill(0)`` whichever runs).

Security: the station offers Basic256Sha256 with SignAndEncrypt (or Sign) only, and accepts a
client only by a certificate in the plant's trust list (valid now, its URI matching) and a
user's password; the viewer role reads and subscribes, only the supervisor's role may write or
call. Every refusal is one line in the station's log (its stderr).
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import secrets
import signal
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime
from typing import Any

from asyncua import Server, ua
from asyncua.common.utils import ServiceError
from asyncua.crypto.permission_rules import USER_TYPES as _USER_TYPES
from asyncua.crypto.permission_rules import PermissionRuleset, User, UserRole
from asyncua.crypto.truststore import TrustStore
from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions

from iiir.line.plant import (
    CELL_PROGRAMS,
    STANDARD_VARIABLES,
    Plant,
    StationSpec,
    ensure_secrets,
)

#: A station's work on one part: ``work(cell, part) -> result`` (a module-level function, run
#: in the station's worker process), the cell's own program. The command line hands the
#: twin cells' (:func:`iiir.twin.plant.cell_work`).
Work = Callable[[str, int], dict]

NAMESPACE = "urn:iiir:plant"
#: The station's own log: one line per refused client, on its stderr.
log = logging.getLogger("iiir.station")
EVENT_LOG_SIZE = 200
HEARTBEAT_S = 0.1
_READ_ONLY = {
    ua.NodeId(t)
    for t in _USER_TYPES
    if t
    not in (
        ua.ObjectIds.WriteRequest_Encoding_DefaultBinary,
        ua.ObjectIds.CallRequest_Encoding_DefaultBinary,
    )
}
_ALL = {ua.NodeId(t) for t in _USER_TYPES}


class _Rules(PermissionRuleset):
    """The supervisor's role does anything a client may; a viewer reads, browses and subscribes
    (no writes, no calls); anonymous does nothing."""

    def check_validity(self, user, action_type_id, body):
        if user is None or user.role == UserRole.Anonymous:
            return False
        if user.role == UserRole.Admin:
            return True
        return action_type_id in _READ_ONLY


class _Users:
    """The plant's users: a password each (compared in constant time), a role each, over a
    secured channel only (asyncua would activate a session over security mode None, where the
    channel carries no client certificate). Anonymous tokens reach this check only so that it
    can refuse them with its log line."""

    def __init__(self, plant: Plant, passwords: dict[str, str]):
        self.roles = plant.users
        self.passwords = passwords

    def get_user(self, iserver, username=None, password=None, certificate=None):
        if not certificate:  # the session's channel carries none: security mode None
            log.warning(
                "refused a client: security mode None (a signed, encrypted channel is required)"
            )
            return None
        if username is None:
            log.warning("refused a client: anonymous (a user and password are required)")
            return None
        if username not in self.roles:
            log.warning("refused a client: unknown user %r", username)
            return None
        given = password.encode() if isinstance(password, str) else (password or b"")
        if not secrets.compare_digest(given, self.passwords.get(username, "").encode()):
            log.warning("refused a client: wrong password for user %r", username)
            return None
        role = UserRole.Admin if self.roles[username] == "supervisor" else UserRole.User
        return User(role=role, name=username)


class _Trust:
    """The client certificate check: asyncua's :class:`CertificateValidator` against the
    plant's trust list (valid now, its URI the client's, trusted), each refusal logged."""

    def __init__(self, trusted):
        self.store = TrustStore([trusted], [])
        self.check = CertificateValidator(
            CertificateValidatorOptions.TIME_RANGE
            | CertificateValidatorOptions.URI
            | CertificateValidatorOptions.TRUSTED
            | CertificateValidatorOptions.PEER_CLIENT,
            self.store,
        )

    async def __call__(self, cert, app_description) -> None:
        try:
            await self.check(cert, app_description)
        except ServiceError as exc:
            name = ua.StatusCode(exc.code).name
            log.warning(
                "refused a client: certificate %s of %s (%s)",
                cert.subject.rfc4514_string(),
                app_description.ApplicationUri,
                name,
            )
            raise


def quiet_asyncua() -> None:
    """asyncua's own log lines (refused sessions, closed sockets) stay off stderr."""
    for name in ("asyncua", "asyncuagds", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _value(x):
    """A method argument's value (asyncua hands them over as Variants)."""
    return x.Value if isinstance(x, ua.Variant) else x


def _variant(value) -> ua.Variant:
    if isinstance(value, bool):
        return ua.Variant(value, ua.VariantType.Boolean)
    if isinstance(value, int):
        return ua.Variant(value, ua.VariantType.Int64)
    if isinstance(value, float):
        return ua.Variant(value, ua.VariantType.Double)
    return ua.Variant(str(value), ua.VariantType.String)


class Station:
    """One station: its OPC UA server, its state and its work."""

    def __init__(self, plant: Plant, spec: StationSpec, work: Work):
        self.plant, self.spec, self.cell_work = plant, spec, work
        self.server: Server | None = None
        self.nodes: dict[str, Any] = {}
        self.values: dict[str, Any] = {}
        self.events: list[dict] = []
        self.seq = 0
        self.epoch = secrets.token_hex(8)  # this run's: a restarted station's events are new
        self.work: asyncio.Task | None = None
        self.task = 0  # the running (or last) task's number
        self.token = ""
        self.aborted = False
        self.detached = False
        self.stalled_until = 0.0

    # ----------------------------------------------------------------- setup

    def _pool(self) -> ProcessPoolExecutor:
        if getattr(self, "_executor", None) is None:
            self._executor = ProcessPoolExecutor(
                max_workers=1, initializer=_die_with_parent, initargs=(os.getpid(),)
            )
        return self._executor

    async def start(self) -> None:
        sec = ensure_secrets(self.plant)
        d = sec["dir"]
        self.server = Server(user_manager=_Users(self.plant, sec["passwords"]))
        await self.server.init()
        self.server.set_server_name(f"iiir station {self.spec.name}")
        self.server.set_endpoint(self.spec.endpoint)
        policy = getattr(ua.SecurityPolicyType, self.plant.policy)
        self.server.set_security_policy([policy], permission_ruleset=_Rules())
        self.server.set_security_IDs(["Anonymous", "Username"])  # anonymous: refused, logged
        trust = _Trust(sec["trusted"])
        await trust.store.load()
        self.server.set_certificate_validator(trust)
        await self.server.load_certificate(str(d / f"{self.spec.name}.der"))
        await self.server.load_private_key(str(d / f"{self.spec.name}.pem"))
        idx = await self.server.register_namespace(NAMESPACE)
        obj = await self.server.nodes.objects.add_object(idx, self.spec.name)
        initial = {**STANDARD_VARIABLES, **self.spec.variables, **self.spec.signals}
        initial.update({f"v{k}": 0.0 for k in range(self.spec.load_variables)})
        for name, value in initial.items():
            self.nodes[name] = await obj.add_variable(idx, name, _variant(value))
            self.values[name] = value
        S = ua.VariantType.String
        await obj.add_method(idx, "Abort", self._abort, [], [S])
        await obj.add_method(idx, "Kill", self._kill, [ua.VariantType.Int64], [S])
        await obj.add_method(idx, "Detach", self._detach, [], [S])
        await obj.add_method(idx, "Execute", self._execute, [S, S], [S])
        await obj.add_method(idx, "Call", self._call, [S, S], [S])
        await self.server.start()
        await self._set("event_epoch", self.epoch)
        await self._event("started", {"cell": self.spec.cell, "can_run": self._cells()})

    async def serve(self, seconds: float | None = None) -> None:
        """Run until cancelled (or for ``seconds``): the heartbeat and any load variables."""
        await self.start()
        t0 = time.monotonic()
        tick = 0
        period = (
            HEARTBEAT_S
            if not self.spec.load_rate_hz
            else min(HEARTBEAT_S, 1.0 / self.spec.load_rate_hz)
        )
        try:
            while seconds is None or time.monotonic() - t0 < seconds:
                await asyncio.sleep(period)
                if time.monotonic() < self.stalled_until:
                    continue  # a stalled station: the server answers, nothing moves
                tick += 1
                await self._set("heartbeat", tick)
                if self.spec.load_variables and self.spec.load_rate_hz:
                    await self._load(tick)
        finally:
            await self.server.stop()
            if getattr(self, "_executor", None) is not None:
                self._executor.shutdown(wait=False, cancel_futures=True)

    async def _load(self, tick: int) -> None:
        for k in range(self.spec.load_variables):
            await self._set(f"v{k}", float(tick) + k * 1e-3)

    async def _set(self, name: str, value) -> None:
        self.values[name] = value
        dv = ua.DataValue(_variant(value), SourceTimestamp=datetime.now(UTC))
        await self.server.write_attribute_value(self.nodes[name].nodeid, dv)

    async def _state(self, state: str, **others) -> None:
        for k, v in others.items():
            await self._set(k, v)
        await self._set("state", state)

    def _cells(self) -> list[str]:
        return [self.spec.cell, *self.spec.also_runs]

    async def _event(self, kind: str, detail: Any = "") -> None:
        self.seq += 1
        self.events.append(
            {"epoch": self.epoch, "seq": self.seq, "t": time.time(), "kind": kind, "detail": detail}
        )
        del self.events[:-EVENT_LOG_SIZE]
        await self._set("event_log", json.dumps(self.events))
        await self._set("event_seq", self.seq)

    # ----------------------------------------------------------------- methods

    async def _abort(self, parent):
        self.aborted = True
        if self.work and not self.work.done():
            self.work.cancel()
        await self._state("idle", busy=False, part_id="")
        await self._event("aborted", self.token)
        return [ua.Variant("aborted", ua.VariantType.String)]

    async def _kill(self, parent, task):
        """Kill task ``task`` (0: whichever runs); another task's number is refused and the
        running work goes on."""
        task = int(_value(task))
        running = self.work is not None and not self.work.done()
        if task not in (0, self.task) or not running:
            what = f"task {self.task} runs" if running else "no task runs"
            return [ua.Variant(f"refused: no task {task} to kill ({what})", ua.VariantType.String)]
        killed = self.task
        await self._abort(parent)
        await self._event("killed", {"task": killed})
        return [ua.Variant(f"task {killed} killed", ua.VariantType.String)]

    async def _detach(self, parent):
        self.detached = True
        await self._abort(parent)
        await self._state("detached")
        await self._event("detached")
        return [ua.Variant("detached", ua.VariantType.String)]

    async def _execute(self, parent, program, args):
        program, args = str(_value(program)), str(_value(args))
        if program == "attach":
            self.detached = False
            await self._state("idle")
            await self._event("attached")
            return [ua.Variant("attached", ua.VariantType.String)]
        if program != "process":
            return [ua.Variant(f"refused: unknown program {program!r}", ua.VariantType.String)]
        try:
            job = json.loads(args)
            part, step, attempt = int(job["part"]), int(job["step"]), int(job["attempt"])
            cell, program = str(job["cell"]), str(job["program"])
        except (ValueError, KeyError, TypeError):
            return [
                ua.Variant(
                    "refused: args must be JSON with part, step, attempt, cell, program",
                    ua.VariantType.String,
                )
            ]
        if cell not in self._cells():
            return [ua.Variant(f"refused: not equipped for the {cell} cell", ua.VariantType.String)]
        if CELL_PROGRAMS.get(cell) != program:
            return [
                ua.Variant(
                    f"refused: the {cell} cell's program is {CELL_PROGRAMS.get(cell)!r}, "
                    f"not {program!r}",
                    ua.VariantType.String,
                )
            ]
        if self.detached or self.values.get("fault"):
            return [
                ua.Variant(
                    "refused: " + ("detached" if self.detached else "fault"), ua.VariantType.String
                )
            ]
        if self.work and not self.work.done():
            return [ua.Variant("refused: busy", ua.VariantType.String)]
        self.token = f"{part}#{step}#{attempt}#{program}"
        self.task += 1
        self.aborted = False
        await self._state("busy", busy=True, part_id=self.token)
        await self._event("started part", {"token": self.token, "task": self.task, "cell": cell})
        self.work = asyncio.create_task(self._run(cell, part, self.token))
        return [ua.Variant(f"accepted task {self.task}", ua.VariantType.String)]

    async def _run(self, cell: str, part: int, token: str) -> None:
        t0 = time.monotonic()
        try:
            if self.spec.work_mode == "simulated":
                end = t0 + self.spec.work_seconds
                while time.monotonic() < end or time.monotonic() < self.stalled_until:
                    await asyncio.sleep(0.02)
                result = {"simulated": True}
            else:  # in a worker process: the cell's numerics must not starve the server
                loop = asyncio.get_running_loop()
                result = await loop.run_in_executor(self._pool(), self.cell_work, cell, part)
            while time.monotonic() < self.stalled_until:
                await asyncio.sleep(0.02)
        except asyncio.CancelledError:
            return
        except Exception as exc:  # noqa: BLE001 - the cell's failure is the station's fault
            await self._state("fault", fault=True, busy=False)
            await self._event("fault", str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
            return
        if self.aborted or token != self.token:
            return
        await self._state(
            "idle", busy=False, part_id="", cycle_time_s=time.monotonic() - t0, done_token=token
        )
        await self._event("done part", {"token": token, **result})

    async def _call(self, parent, program, args):
        program, args = str(_value(program)), str(_value(args))
        if program == "reset":
            await self._state("idle", fault=False)
            await self._event("reset")
            return [ua.Variant("reset", ua.VariantType.String)]
        if program == "status":
            return [
                ua.Variant(
                    json.dumps({k: v for k, v in self.values.items() if k != "event_log"}),
                    ua.VariantType.String,
                )
            ]
        if program == "fault":  # inject a fault (tests, the notebook's demonstration)
            if self.work and not self.work.done():
                self.work.cancel()
            await self._state("fault", fault=True, busy=False)
            await self._event("fault", args or "injected")
            return [ua.Variant("fault", ua.VariantType.String)]
        if program == "stall":  # freeze the station, the server still answering
            seconds = float(args or 5.0)
            self.stalled_until = time.monotonic() + seconds
            await self._event("stall injected", seconds)
            return [ua.Variant("stalled", ua.VariantType.String)]
        if program == "garble":  # a malformed value: an unknown state, a NaN cycle time
            await self._set("cycle_time_s", math.nan)
            await self._set("state", "?#%")
            await self._event("garbled")
            return [ua.Variant("garbled", ua.VariantType.String)]
        return [ua.Variant(f"refused: unknown program {program!r}", ua.VariantType.String)]


def _die_with_parent(parent: int) -> None:
    """In the station's worker process: end when the station ends, however it ends (a
    SIGKILL or SIGTERM of the station runs none of its own clean-up). Linux asks the kernel
    for a SIGKILL at the parent's death; elsewhere the worker ends with its pool."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the station died before the request took effect
        os._exit(0)


async def serve_stations(
    plant: Plant, names: list[str], work: Work, seconds: float | None = None
) -> None:
    """Serve these stations of the plant; each runs ``work(cell, part)`` on its parts."""
    quiet_asyncua()
    if not log.handlers:  # the station's own lines (refused clients) on its stderr
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter(f"%(asctime)s {','.join(names)}: %(message)s"))
        log.addHandler(h)
        log.setLevel(logging.INFO)
        log.propagate = False
    stations = [Station(plant, plant.station(n), work) for n in names]
    await asyncio.gather(*(s.serve(seconds) for s in stations))
