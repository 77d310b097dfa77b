"""The plant description (``PLANT.yaml``) of the supervised line (Borangiu et al., section 7),
and its secrets.

``stations``: each with ``name``, ``endpoint`` (``opc.tcp://127.0.0.1:PORT``), ``cell``
(``inspect`` or ``pick``), ``variables`` and ``signals`` (extra items to supervise beside the
standard ones), ``supervise`` (``{mode: periodic, interval_ms: N}`` or ``{mode: permanent}``),
and optionally ``can_run`` (the other cells it is equipped to run: it takes over their
steps when none of their own stations serves) and ``work`` (``{mode: twin}``, the cell twin's
real work, or ``{mode: simulated, seconds: S}``). A cell's work is its program
(:data:`CELL_PROGRAMS`): a station that takes over runs the victim's cell's program.
``rules``: each a ``when`` (an expression, :mod:`iiir.line.rules`) and a ``do`` (an ordered list of
actions). ``batch``: ``parts`` and ``route`` (the cells each part goes through).
``security``: ``policy``, ``users`` and where the generated ``secrets`` live.
``supervisor``: ``keepalive_ms`` and ``stall_s``.

A bad file fails at load with one line naming the field. The secrets (passwords, each
station's certificate and key, the supervisor's, and the stations' trust list: the
certificates a station accepts clients by) are generated at first use beside the plant file
(folders 0700, files 0600), never committed.
"""

from __future__ import annotations

import os
import re
import secrets as _secrets
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import yaml
from pydantic import Field, field_validator

from iiir.io import FileModel, validated

STANDARD_VARIABLES = {
    "state": "idle",
    "busy": False,
    "fault": False,
    "part_id": "",
    "cycle_time_s": 0.0,
    "heartbeat": 0,
    "done_token": "",
    "event_epoch": "",
    "event_seq": 0,
    "event_log": "[]",
}


@dataclass(frozen=True)
class StationSpec:
    name: str
    endpoint: str
    cell: str
    port: int
    variables: dict[str, Any] = field(default_factory=dict)
    signals: dict[str, bool] = field(default_factory=dict)
    mode: str = "periodic"
    interval_ms: int = 250
    also_runs: tuple[str, ...] = ()  # ``can_run`` in the plant file: other cells it can run
    work_mode: str = "twin"
    work_seconds: float = 0.0
    load_variables: int = 0
    load_rate_hz: float = 0.0

    def can_run(self, cell: str) -> bool:
        return cell == self.cell or cell in self.also_runs

    def items(self) -> list[str]:
        """Every item the supervisor follows on this station."""
        extra = [f"v{k}" for k in range(self.load_variables)]
        return [*STANDARD_VARIABLES, *self.variables, *self.signals, *extra]


@dataclass(frozen=True)
class Rule:
    when: str
    do: tuple[dict[str, Any], ...]
    name: str = ""


@dataclass(frozen=True)
class Plant:
    path: Path
    stations: tuple[StationSpec, ...]
    rules: tuple[Rule, ...]
    parts: int
    route: tuple[str, ...]
    policy: str
    users: dict[str, str]  # user name -> role
    secrets_dir: Path
    keepalive_ms: int = 250
    stall_s: float = 2.0

    def station(self, name: str) -> StationSpec:
        for s in self.stations:
            if s.name == name:
                return s
        raise ValueError(f"no station named {name!r} in {self.path}")

    @property
    def supervisor_user(self) -> str:
        return next(u for u, r in self.users.items() if r == "supervisor")


Cell = Literal["inspect", "pick"]
#: Each cell's program: what a station runs for a step of that cell, on its own cell or on
#: one it takes over.
CELL_PROGRAMS: dict[str, str] = {"inspect": "inspect_plate", "pick": "pick_from_belt"}
Action = Literal["Abort", "Kill", "Detach", "Execute", "Call", "takeover", "log"]
Policy = Literal["Basic256Sha256_SignAndEncrypt", "Basic256Sha256_Sign"]
Role = Literal["supervisor", "viewer"]
Identifier = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")]
ENDPOINT = re.compile(r"^opc\.tcp://127\.0\.0\.1:(\d+)(/.*)?$")


class SuperviseFile(FileModel):
    mode: Literal["periodic", "permanent"]
    interval_ms: int | None = Field(default=None, ge=10, le=60000)


class WorkFile(FileModel):
    mode: Literal["twin", "simulated"]
    seconds: float = Field(default=0.5, ge=0, allow_inf_nan=False)


class LoadFile(FileModel):
    variables: int = Field(default=0, ge=0)
    rate_hz: float = Field(default=0.0, ge=0, allow_inf_nan=False)


class StationFile(FileModel):
    name: str
    endpoint: str
    cell: Cell
    variables: dict[Identifier, bool | int | float | str] = {}
    signals: dict[Identifier, bool] = {}
    supervise: SuperviseFile = SuperviseFile(mode="periodic", interval_ms=250)
    can_run: list[Cell] = []
    work: WorkFile = WorkFile(mode="twin")
    load: LoadFile = LoadFile()

    @field_validator("endpoint")
    @classmethod
    def _loopback(cls, v: str) -> str:
        m = ENDPOINT.match(v)
        if m is None or not 0 < int(m[1]) < 65536:
            raise ValueError(f"must be opc.tcp://127.0.0.1:PORT, got {v!r}")
        return v


class ActionFile(FileModel):
    action: Action
    station: str = "self"
    program: str | None = None
    args: int | float | str | None = None


class RuleFile(FileModel):
    when: str
    do: list[ActionFile]
    name: str | None = None


class BatchFile(FileModel):
    parts: int = Field(ge=1, le=100000)
    route: list[Cell] = Field(min_length=1)


class SecurityFile(FileModel):
    policy: Policy = "Basic256Sha256_SignAndEncrypt"
    users: dict[Identifier, Role]
    secrets: str = ".secrets"


class SupervisorFile(FileModel):
    keepalive_ms: int = Field(default=250, ge=50, le=10000)
    stall_s: float = Field(default=2.0, gt=0, allow_inf_nan=False)


class PlantFile(FileModel):
    """``PLANT.yaml`` as written (see the module)."""

    stations: list[StationFile] = Field(min_length=1)
    rules: list[RuleFile] = []
    batch: BatchFile
    security: SecurityFile
    supervisor: SupervisorFile = SupervisorFile()


CELLS: tuple[str, ...] = get_args(Cell)
ACTIONS: tuple[str, ...] = get_args(Action)
POLICIES: tuple[str, ...] = get_args(Policy)
ROLES: tuple[str, ...] = get_args(Role)


def load_plant(path: str | Path) -> Plant:
    """Read and check a plant file (see the module)."""
    from iiir.line.rules import compile_condition

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"plant file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"{p} is not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ValueError(f"plant file {p} must be a mapping")
    f: PlantFile = validated(PlantFile, data, f"plant file {p}")
    stations = []
    for k, s in enumerate(f.stations):
        where = f"stations[{k}]"
        for v in s.variables:
            if v in STANDARD_VARIABLES:
                raise ValueError(f"{where}.variables.{v} is not a free identifier")
        for v in s.signals:
            if v in s.variables:
                raise ValueError(
                    f"{where}.signals.{v} must be a free identifier starting as a bool"
                )
        interval = s.supervise.interval_ms
        if interval is None:
            interval = 250 if s.supervise.mode == "periodic" else 20
        stations.append(
            StationSpec(
                s.name,
                s.endpoint,
                s.cell,
                int(ENDPOINT.match(s.endpoint)[1]),
                dict(s.variables),
                dict(s.signals),
                s.supervise.mode,
                interval,
                tuple(c for c in s.can_run if c != s.cell),
                s.work.mode,
                float(s.work.seconds),
                s.load.variables,
                float(s.load.rate_hz),
            )
        )
    names = [s.name for s in stations]
    if len(set(names)) != len(names):
        raise ValueError("stations: two stations share a name")
    if len({s.port for s in stations}) != len(stations):
        raise ValueError("stations: two stations share an endpoint port")
    rules = []
    for k, r in enumerate(f.rules):
        try:
            compile_condition(r.when, names)
        except ValueError as exc:
            raise ValueError(f"rules[{k}].when: {exc}") from None
        for j, a in enumerate(r.do):
            if a.station not in ("self", *names):
                raise ValueError(f"rules[{k}].do[{j}].station names no station: {a.station!r}")
        do = tuple(a.model_dump(exclude_unset=True) for a in r.do)
        rules.append(Rule(r.when, do, r.name or f"rule {k + 1}"))
    route = tuple(f.batch.route)
    for c in route:
        if not any(s.can_run(c) for s in stations):
            raise ValueError(f"batch.route: no station runs the {c} cell")
    users = dict(f.security.users)
    if list(users.values()).count("supervisor") != 1:
        raise ValueError("security.users must name exactly one supervisor")
    secrets_dir = Path(f.security.secrets)
    if not secrets_dir.is_absolute():
        secrets_dir = p.parent / secrets_dir
    return Plant(
        p,
        tuple(stations),
        tuple(rules),
        f.batch.parts,
        route,
        f.security.policy,
        users,
        secrets_dir,
        f.supervisor.keepalive_ms,
        float(f.supervisor.stall_s),
    )


# --------------------------------------------------------------------------- secrets


def ensure_secrets(plant: Plant) -> dict[str, Any]:
    """The plant's secrets, generated at first use: a password per user, a certificate and key
    per station and for the supervisor (asyncua's self-signed certificates). Safe when several
    processes start at once (the folder appears whole, by rename)."""
    d = plant.secrets_dir
    names = [s.name for s in plant.stations] + ["supervisor"]
    if not (d / "passwords.yaml").is_file() or any(not (d / f"{n}.der").is_file() for n in names):
        _generate(plant, d, names)
    trust_list(d)
    pw = yaml.safe_load((d / "passwords.yaml").read_text())
    missing = [u for u in plant.users if u not in pw]
    if missing:
        raise ValueError(
            f"the secrets in {d} hold no password for {missing[0]}; delete them to regenerate"
        )
    return {"passwords": pw, "dir": d, "trusted": d / TRUSTED}


#: The stations' trust list in the secrets folder: the client certificates a station accepts.
TRUSTED = "trusted"


def trust_list(d: Path) -> Path:
    """The trust list in the secrets folder ``d`` (folder 0700, files 0600): the supervisor's
    certificate, the one client every station accepts. Written where missing (secrets made
    before it); a certificate put there by hand is kept."""
    t = d / TRUSTED
    t.mkdir(mode=0o700, exist_ok=True)
    os.chmod(t, 0o700)
    cert = t / "supervisor.der"
    if not cert.is_file():
        tmp = t / ".supervisor.der.tmp"
        tmp.write_bytes((d / "supervisor.der").read_bytes())
        os.chmod(tmp, 0o600)
        os.replace(tmp, cert)
    return t


def _generate(plant: Plant, d: Path, names: list[str]) -> None:
    from asyncua.crypto.cert_gen import (
        dump_private_key_as_pem,
        generate_private_key,
        generate_self_signed_app_certificate,
    )
    from cryptography import x509
    from cryptography.hazmat.primitives.serialization import Encoding
    from cryptography.x509.oid import ExtendedKeyUsageOID

    d.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".secrets-", dir=d.parent))
    os.chmod(tmp, 0o700)
    passwords = {u: _secrets.token_urlsafe(18) for u in plant.users}
    (tmp / "passwords.yaml").write_text(yaml.safe_dump(passwords))
    for n in names:
        use = (
            ExtendedKeyUsageOID.CLIENT_AUTH
            if n == "supervisor"
            else ExtendedKeyUsageOID.SERVER_AUTH
        )
        key = generate_private_key()
        uri = f"urn:iiir:{n}"
        cert = generate_self_signed_app_certificate(
            key,
            uri,
            {},
            [x509.UniformResourceIdentifier(uri), x509.DNSName("127.0.0.1")],
            extended=[use],
            days=3650,
        )
        (tmp / f"{n}.pem").write_bytes(dump_private_key_as_pem(key))
        (tmp / f"{n}.der").write_bytes(cert.public_bytes(encoding=Encoding.DER))
    for f in tmp.iterdir():
        os.chmod(f, 0o600)
    trust_list(tmp)
    try:
        os.rename(tmp, d)
    except OSError:  # another process made them first (or an old set is there): keep those
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        if not (d / "passwords.yaml").is_file():
            raise ValueError(
                f"the secrets folder {d} exists but is incomplete; delete it"
            ) from None
