"""Start and stop a plant's processes on this machine (the notebook, the tests, the benchmark).

Every process listens on 127.0.0.1 only; :func:`stop` ends whatever :func:`start_stations` or
:func:`start_supervisor` started.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import yaml

from iiir.line.plant import Plant, load_plant


def free_ports(n: int) -> list[int]:
    """n ports free on 127.0.0.1 now (bound and released)."""
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def local_copy(
    source: str | Path,
    folder: str | Path,
    work_seconds: float | None = None,
    parts: int | None = None,
    **supervisor,
) -> Path:
    """A copy of a plant file in ``folder`` with free ports, its own secrets, and optionally
    simulated work of the given length, another batch size or supervisor settings."""
    data = yaml.safe_load(Path(source).read_text())
    for st, port in zip(data["stations"], free_ports(len(data["stations"])), strict=True):
        st["endpoint"] = f"opc.tcp://127.0.0.1:{port}/iiir/"
        if work_seconds is not None:
            st["work"] = {"mode": "simulated", "seconds": float(work_seconds)}
    if parts is not None:
        data["batch"]["parts"] = int(parts)
    data.setdefault("supervisor", {}).update(supervisor)
    data["security"]["secrets"] = ".secrets"
    out = Path(folder) / "plant.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def _command() -> list[str]:
    return [sys.executable, "-m", "iiir.cli"]


def wait_ports(plant: Plant, names=None, timeout: float = 60.0) -> None:
    """Until every named station accepts connections (``ValueError`` after ``timeout``)."""
    t0 = time.monotonic()
    for s in plant.stations:
        if names is not None and s.name not in names:
            continue
        while True:
            try:
                socket.create_connection(("127.0.0.1", s.port), 0.2).close()
                break
            except OSError:
                if time.monotonic() - t0 > timeout:
                    raise ValueError(f"station {s.name} did not come up in {timeout} s") from None
                time.sleep(0.05)


def start_stations(config: str | Path, names=None, wait: bool = True, log_dir=None):
    """{name: process} of ``iiir station`` for each named station (all by default)."""
    plant = load_plant(config)
    names = [s.name for s in plant.stations] if names is None else list(names)
    procs = {}
    for n in names:
        log = open(Path(log_dir) / f"{n}.log", "ab") if log_dir else subprocess.DEVNULL
        procs[n] = subprocess.Popen(
            [*_command(), "station", "--config", str(config), "--name", n], stdout=log, stderr=log
        )
    if wait:
        wait_ports(plant, names)
    return procs


def start_supervisor(config, db, seconds: float = 120.0, log=None) -> subprocess.Popen:
    out = open(log, "ab") if log else subprocess.DEVNULL
    return subprocess.Popen(
        [*_command(), "supervise", "--config", str(config), "--db", str(db), "--for", str(seconds)],
        stdout=out,
        stderr=out,
    )


def kill(proc: subprocess.Popen) -> float:
    """SIGKILL a process; the time it was sent."""
    t = time.time()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    return t


def stop(procs) -> None:
    """End every process given (a dict or a list): SIGTERM, then SIGKILL."""
    items = list(procs.values()) if isinstance(procs, dict) else list(procs)
    for p in items:
        if p.poll() is None:
            p.terminate()
    for p in items:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)


async def session(
    plant: Plant,
    station: str,
    user: str | None = None,
    password: str | None = None,
    secure: bool = True,
    certificate: str | Path | None = None,
    private_key: str | Path | None = None,
):
    """A connected asyncua client of a station (the supervisor's credentials by default;
    another client certificate and key where given; no security at all without ``secure``)."""
    from asyncua import Client, ua
    from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

    from iiir.line.plant import ensure_secrets
    from iiir.line.station import quiet_asyncua

    sec = ensure_secrets(plant)
    spec = plant.station(station)
    quiet_asyncua()
    client = Client(spec.endpoint, timeout=4.0)
    client.application_uri = "urn:iiir:supervisor"  # as in its certificate
    client.session_timeout = 600000
    if user is not None:
        client.set_user(user)
        client.set_password(sec["passwords"].get(user, "") if password is None else password)
    if secure:
        d = sec["dir"]
        await client.set_security(
            SecurityPolicyBasic256Sha256,
            certificate=str(certificate or d / "supervisor.der"),
            private_key=str(private_key or d / "supervisor.pem"),
            server_certificate=str(d / f"{station}.der"),
            mode=ua.MessageSecurityMode.SignAndEncrypt,
        )
    await client.connect()
    return client


async def call(plant: Plant, station: str, method: str, *args, user: str | None = None):
    """Call a station's method as the supervisor (or ``user``); its text result."""
    from iiir.line.station import NAMESPACE

    client = await session(plant, station, user or plant.supervisor_user)
    try:
        idx = await client.get_namespace_index(NAMESPACE)
        obj = await client.nodes.objects.get_child([f"{idx}:{station}"])
        return str(await obj.call_method(f"{idx}:{method}", *args))
    finally:
        await client.disconnect()
