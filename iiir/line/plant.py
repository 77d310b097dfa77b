"""The plant description (``PLANT.yaml``) of the supervised line (Borangiu et al., section 7),
and its secrets.

``stations``: each with ``name``, ``endpoint`` (``opc.tcp://127.0.0.1:PORT``), ``cell``
(``inspect`` or ``pick``), ``variables`` and ``signals`` (extra items to supervise beside the
standard ones), ``supervise`` (``{mode: periodic, interval_ms: N}`` or ``{mode: permanent}``),
and optionally ``takes_over`` (other cells it can run when their station fails) and ``work``
(``{mode: twin}``, the cell twin's real work, or ``{mode: simulated, seconds: S}``).
``rules``: each a ``when`` (an expression, :mod:`iiir.line.rules`) and a ``do`` (an ordered list of
actions). ``batch``: ``parts`` and ``route`` (the cells each part goes through).
``security``: ``policy``, ``users`` and where the generated ``secrets`` live.
``supervisor``: ``keepalive_ms`` and ``stall_s``.

A bad file fails at load with one line naming the field. The secrets (passwords, each
station's certificate and key, the supervisor's) are generated at first use, never committed.
"""

from __future__ import annotations

import os
import secrets as _secrets
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

CELLS = ("inspect", "pick")
STANDARD_VARIABLES = {
    "state": "idle",
    "busy": False,
    "fault": False,
    "part_id": "",
    "cycle_time_s": 0.0,
    "heartbeat": 0,
    "done_token": "",
    "event_seq": 0,
    "event_log": "[]",
}
ACTIONS = ("Abort", "Kill", "Detach", "Execute", "Call", "takeover", "log")
POLICIES = ("Basic256Sha256_SignAndEncrypt", "Basic256Sha256_Sign")
ROLES = ("supervisor", "viewer")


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
    takes_over: tuple[str, ...] = ()
    work_mode: str = "twin"
    work_seconds: float = 0.0
    load_variables: int = 0
    load_rate_hz: float = 0.0

    def can_run(self, cell: str) -> bool:
        return cell == self.cell or cell in self.takes_over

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


def _path(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


class _Fields:
    """Reads one mapping of the file, naming each field by its path on failure."""

    def __init__(self, data: Any, where: str, allowed: set[str], required: set[str] = frozenset()):
        if not isinstance(data, dict):
            raise ValueError(f"{where} must be a mapping")
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"unknown field {_path(where, unknown[0])}")
        missing = sorted(required - set(data))
        if missing:
            raise ValueError(f"missing field {_path(where, missing[0])}")
        self.data, self.where = data, where

    def get(self, key: str, kind, default=None):
        v = self.data.get(key, default)
        if v is None:
            return v
        ok = isinstance(v, kind) and not (kind in (int, float) and isinstance(v, bool))
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v, ok = float(v), True
        if not ok:
            name = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
            raise ValueError(f"{_path(self.where, key)} must be a {name}, got {v!r}")
        return v


def load_plant(path: str | Path) -> Plant:
    """Read and check a plant file (see the module)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"plant file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"{p} is not valid YAML ({str(exc).splitlines()[0]})") from None
    top = _Fields(
        data,
        "",
        {"stations", "rules", "batch", "security", "supervisor"},
        {"stations", "batch", "security"},
    )
    stations = []
    raw = top.get("stations", list)
    if not raw:
        raise ValueError("stations must list at least one station")
    for k, s in enumerate(raw):
        where = f"stations[{k}]"
        f = _Fields(
            s,
            where,
            {
                "name",
                "endpoint",
                "cell",
                "variables",
                "signals",
                "supervise",
                "takes_over",
                "work",
                "load",
            },
            {"name", "endpoint", "cell"},
        )
        name = f.get("name", str)
        endpoint = f.get("endpoint", str)
        prefix = "opc.tcp://127.0.0.1:"
        port_text = endpoint[len(prefix) :].split("/")[0] if endpoint.startswith(prefix) else ""
        if not port_text.isdigit() or not 0 < int(port_text) < 65536:
            raise ValueError(f"{where}.endpoint must be opc.tcp://127.0.0.1:PORT, got {endpoint!r}")
        cell = f.get("cell", str)
        if cell not in CELLS:
            raise ValueError(f"{where}.cell must be one of {', '.join(CELLS)}, got {cell!r}")
        variables = f.get("variables", dict, {}) or {}
        for v, init in variables.items():
            if v in STANDARD_VARIABLES or not str(v).isidentifier():
                raise ValueError(f"{where}.variables.{v} is not a free identifier")
            if not isinstance(init, (bool, int, float, str)):
                raise ValueError(f"{where}.variables.{v} must start as a number, text or bool")
        signals = f.get("signals", dict, {}) or {}
        for v, init in signals.items():
            if not isinstance(init, bool) or not str(v).isidentifier() or v in variables:
                raise ValueError(
                    f"{where}.signals.{v} must be a free identifier starting as a bool"
                )
        sup = _Fields(
            f.get("supervise", dict, {"mode": "periodic", "interval_ms": 250}),
            f"{where}.supervise",
            {"mode", "interval_ms"},
            {"mode"},
        )
        mode = sup.get("mode", str)
        if mode not in ("periodic", "permanent"):
            raise ValueError(f"{where}.supervise.mode must be periodic or permanent, got {mode!r}")
        interval = sup.get("interval_ms", int, 250 if mode == "periodic" else 20)
        if not 10 <= interval <= 60000:
            raise ValueError(f"{where}.supervise.interval_ms must be 10 to 60000, got {interval}")
        takes = f.get("takes_over", list, []) or []
        for c in takes:
            if c not in CELLS:
                raise ValueError(f"{where}.takes_over holds an unknown cell {c!r}")
        work = _Fields(
            f.get("work", dict, {"mode": "twin"}), f"{where}.work", {"mode", "seconds"}, {"mode"}
        )
        wmode = work.get("mode", str)
        if wmode not in ("twin", "simulated"):
            raise ValueError(f"{where}.work.mode must be twin or simulated, got {wmode!r}")
        seconds = work.get("seconds", float, 0.5)
        load = _Fields(f.get("load", dict, {}), f"{where}.load", {"variables", "rate_hz"})
        stations.append(
            StationSpec(
                name,
                endpoint,
                cell,
                int(port_text),
                dict(variables),
                dict(signals),
                mode,
                interval,
                tuple(takes),
                wmode,
                float(seconds),
                load.get("variables", int, 0),
                load.get("rate_hz", float, 0.0),
            )
        )
    names = [s.name for s in stations]
    if len(set(names)) != len(names):
        raise ValueError("stations: two stations share a name")
    if len({s.port for s in stations}) != len(stations):
        raise ValueError("stations: two stations share an endpoint port")
    rules = []
    from iiir.line.rules import compile_condition

    for k, r in enumerate(top.get("rules", list, []) or []):
        f = _Fields(r, f"rules[{k}]", {"when", "do", "name"}, {"when", "do"})
        when = f.get("when", str)
        try:
            compile_condition(when, names)
        except ValueError as exc:
            raise ValueError(f"rules[{k}].when: {exc}") from None
        do = f.get("do", list)
        for j, a in enumerate(do):
            af = _Fields(
                a, f"rules[{k}].do[{j}]", {"action", "station", "program", "args"}, {"action"}
            )
            if af.get("action", str) not in ACTIONS:
                raise ValueError(f"rules[{k}].do[{j}].action must be one of {', '.join(ACTIONS)}")
            target = af.get("station", str, "self")
            if target not in ("self", *names):
                raise ValueError(f"rules[{k}].do[{j}].station names no station: {target!r}")
        rules.append(Rule(when, tuple(do), f.get("name", str, f"rule {k + 1}")))
    batch = _Fields(top.get("batch", dict), "batch", {"parts", "route"}, {"parts", "route"})
    parts = batch.get("parts", int)
    if not 1 <= parts <= 100000:
        raise ValueError(f"batch.parts must be 1 to 100000, got {parts}")
    route = tuple(batch.get("route", list))
    if not route or any(c not in CELLS for c in route):
        raise ValueError(f"batch.route must list cells ({', '.join(CELLS)}), got {list(route)}")
    for c in route:
        if not any(s.can_run(c) for s in stations):
            raise ValueError(f"batch.route: no station runs the {c} cell")
    sec = _Fields(top.get("security", dict), "security", {"policy", "users", "secrets"}, {"users"})
    policy = sec.get("policy", str, POLICIES[0])
    if policy not in POLICIES:
        raise ValueError(f"security.policy must be one of {', '.join(POLICIES)}, got {policy!r}")
    users = sec.get("users", dict)
    for u, role in users.items():
        if role not in ROLES or not str(u).isidentifier():
            raise ValueError(
                f"security.users.{u} must be an identifier with role {' or '.join(ROLES)}"
            )
    if list(users.values()).count("supervisor") != 1:
        raise ValueError("security.users must name exactly one supervisor")
    secrets_dir = Path(sec.get("secrets", str, ".secrets"))
    if not secrets_dir.is_absolute():
        secrets_dir = p.parent / secrets_dir
    sv = _Fields(top.get("supervisor", dict, {}), "supervisor", {"keepalive_ms", "stall_s"})
    keepalive = sv.get("keepalive_ms", int, 250)
    if not 50 <= keepalive <= 10000:
        raise ValueError(f"supervisor.keepalive_ms must be 50 to 10000, got {keepalive}")
    return Plant(
        p,
        tuple(stations),
        tuple(rules),
        parts,
        route,
        policy,
        dict(users),
        secrets_dir,
        keepalive,
        sv.get("stall_s", float, 2.0),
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
    pw = yaml.safe_load((d / "passwords.yaml").read_text())
    missing = [u for u in plant.users if u not in pw]
    if missing:
        raise ValueError(
            f"the secrets in {d} hold no password for {missing[0]}; delete them to regenerate"
        )
    return {"passwords": pw, "dir": d}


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
    try:
        os.rename(tmp, d)
    except OSError:  # another process made them first (or an old set is there): keep those
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        if not (d / "passwords.yaml").is_file():
            raise ValueError(
                f"the secrets folder {d} exists but is incomplete; delete it"
            ) from None
