"""The supervisor under load and under faults, all on 127.0.0.1.

1. Load: 10 stations with 50 variables each, every variable changing at 10 Hz (5,000 updates
   per second, SignAndEncrypt), served by one station process; the supervisor follows them
   all (permanent mode) for ``--seconds``. Reported: updates stored per second and the
   latency from a variable's change at the station (its source time stamp) to its row in the
   status database: median and p99.
2. Detection: a station killed with SIGKILL, ``--kills`` times; the time from the kill to the
   ``station lost`` event in the database, at a 250 ms keepalive.
3. Faults: the demo plant (simulated work) runs a batch while ``--faults`` faults are
   injected in turn (a station killed and restarted, a stall, a fault, malformed values and a
   re-attach); reported: parts done, lost and done twice.

4. Chaos (``--chaos N``, instead of 1-3): a 200-part batch of the demo plant (simulated
   work) under N random faults, one every ``--every`` seconds: a station SIGKILLed (and
   started again), a station restarted (SIGTERM, then started), a station frozen (SIGSTOP,
   then SIGCONT), the supervisor SIGKILLed and started again on its database, a station's
   connection to the supervisor dropped (the supervisor reaches each station through a TCP
   relay here, which cuts every connection it carries). Reported: ``lost: 0 done_twice: 0
   wrong_program: 0 faults: N`` (a step done by a program other than its cell's, or on a
   station not equipped for it, counts as wrong), and the detection latency (from a fault
   to the supervisor's ``station lost`` or ``station stalled``) median and worst.

The last line is ``p99_ms: X`` of the load test (or the chaos line). Usage:
python benchmarks/bench_supervisor.py [--seconds S] [--kills N] [--faults N]
python benchmarks/bench_supervisor.py --chaos N [--every S] [--seed K]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from iiir.line import control as plantctl
from iiir.line.plant import CELL_PROGRAMS, load_plant
from iiir.line.statusdb import read_status
from iiir.line.supervisor import Supervisor

DEMO = Path(__file__).resolve().parents[1] / "datasets" / "plant" / "plant.yaml"


def load_plant_file(folder: Path, stations: int, variables: int, rate_hz: float) -> Path:
    ports = plantctl.free_ports(stations)
    data = {
        "stations": [
            {
                "name": f"s{k}",
                "endpoint": f"opc.tcp://127.0.0.1:{p}/iiir/",
                "cell": "inspect",
                "supervise": {"mode": "permanent"},
                "work": {"mode": "simulated", "seconds": 600},
                "load": {"variables": variables, "rate_hz": rate_hz},
            }
            for k, p in enumerate(ports)
        ],
        "batch": {"parts": 1, "route": ["inspect"]},
        "security": {"users": {"supervisor": "supervisor"}, "secrets": ".secrets"},
        "supervisor": {"keepalive_ms": 250, "stall_s": 5.0},
    }
    out = folder / "load.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def load_test(seconds: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cfg = load_plant_file(Path(d), 10, 50, 10.0)
        plant = load_plant(cfg)
        names = ",".join(s.name for s in plant.stations)
        procs = plantctl.start_stations(cfg, names=[names], wait=False, log_dir=d)
        try:
            plantctl.wait_ports(plant)
            sup = Supervisor(plant, Path(d) / "status.sqlite", duration=seconds)
            asyncio.run(sup.run())
        finally:
            plantctl.stop(procs)
        warm = sup.latencies[len(sup.latencies) // 10 :]  # after every subscription is up
        lat = np.asarray(warm) * 1e3
        return {
            "updates_per_s": len(sup.latencies) / seconds,
            "median_ms": float(np.median(lat)),
            "p99_ms": float(np.percentile(lat, 99)),
        }


def detection_test(kills: int) -> list[float]:
    out = []
    with tempfile.TemporaryDirectory() as d:
        cfg = plantctl.local_copy(DEMO, d, work_seconds=0.2, parts=10000)
        db = Path(d) / "status.sqlite"
        stations = plantctl.start_stations(cfg, log_dir=d)
        sup = plantctl.start_supervisor(cfg, db, 600, log=Path(d) / "sup.log")
        try:
            for _ in range(kills):
                _wait_connected(db, "insp1")
                time.sleep(0.5)
                before = len(_lost(db))
                t = plantctl.kill(stations["insp1"])
                t0 = time.monotonic()
                while len(_lost(db)) == before and time.monotonic() - t0 < 10:
                    time.sleep(0.02)
                lost = _lost(db)
                out.append(lost[-1]["time"] - t if len(lost) > before else float("inf"))
                stations.update(plantctl.start_stations(cfg, names=["insp1"], log_dir=d))
        finally:
            plantctl.stop([sup])
            plantctl.stop(stations)
    return out


def _wait_connected(db, name, timeout=30.0):
    """Until the supervisor's last word on the station is that it is connected."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if db.exists():
            ev = [
                e
                for e in read_status(db, events=100000)["events"]
                if e["station"] == name
                and e["kind"] in ("connected", "reconnected", "station lost")
            ]
            if ev and ev[-1]["kind"] != "station lost":
                return
        time.sleep(0.05)
    raise RuntimeError(f"the supervisor did not reconnect to {name}")


def _lost(db):
    s = read_status(db, events=100000)
    return [e for e in s["events"] if e["station"] == "insp1" and e["kind"] == "station lost"]


def fault_test(faults: int) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cfg = plantctl.local_copy(DEMO, d, work_seconds=0.25, parts=60, stall_s=1.0)
        plant = load_plant(cfg)
        db = Path(d) / "status.sqlite"
        stations = plantctl.start_stations(cfg, log_dir=d)
        sup = plantctl.start_supervisor(cfg, db, 900, log=Path(d) / "sup.log")
        kinds = ("kill", "stall", "fault", "garble")
        injected = []
        try:
            time.sleep(2.0)
            for k in range(faults):
                kind, name = kinds[k % 4], ("insp1", "insp2", "pick1")[k % 3]
                if kind == "kill":
                    plantctl.kill(stations[name])
                    time.sleep(0.8)
                    stations.update(plantctl.start_stations(cfg, names=[name], log_dir=d))
                else:
                    program = {
                        "stall": ("stall", "2"),
                        "fault": ("fault", "injected"),
                        "garble": ("garble", ""),
                    }[kind]
                    asyncio.run(plantctl.call(plant, name, "Call", *program))
                    if kind == "garble":
                        time.sleep(1.0)
                        asyncio.run(plantctl.call(plant, name, "Call", "reset", ""))
                        asyncio.run(plantctl.call(plant, name, "Execute", "attach", ""))
                injected.append((kind, name))
                time.sleep(1.0)
            code = sup.wait(timeout=600)
        finally:
            plantctl.stop([sup])
            plantctl.stop(stations)
        parts = read_status(db, events=0)["parts"]
        return {"faults": len(injected), "exit": code, **parts}


class Relay:
    """A TCP relay on 127.0.0.1 for each station: the supervisor connects through it, and
    :meth:`drop` cuts every connection it carries to one station (a dropped link)."""

    def __init__(self, targets: dict[str, int]):
        self.targets = targets
        self.ports = dict(zip(targets, plantctl.free_ports(len(targets)), strict=True))
        self.open: dict[str, set] = {n: set() for n in targets}
        self.loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        self._ready.wait(10)

    def _run(self):
        asyncio.set_event_loop(self.loop)
        self.servers = [
            self.loop.run_until_complete(
                asyncio.start_server(
                    lambda r, w, n=n: self._pipe(n, r, w), "127.0.0.1", self.ports[n]
                )
            )
            for n in self.targets
        ]
        self._ready.set()
        self.loop.run_forever()

    async def _pipe(self, name, reader, writer):
        try:
            up_r, up_w = await asyncio.open_connection("127.0.0.1", self.targets[name])
        except OSError:
            writer.close()
            return
        pair = (writer, up_w)
        self.open[name].add(pair)

        async def copy(src, dst):
            try:
                while data := await src.read(65536):
                    dst.write(data)
                    await dst.drain()
            except (OSError, ConnectionError):
                pass
            finally:
                dst.close()

        await asyncio.gather(copy(reader, up_w), copy(up_r, writer))
        self.open[name].discard(pair)

    def drop(self, name: str) -> None:
        def cut():
            for a, b in list(self.open[name]):
                a.transport.abort()
                b.transport.abort()

        self.loop.call_soon_threadsafe(cut)

    def close(self):
        self.loop.call_soon_threadsafe(self.loop.stop)


def _wait_healthy(db: Path, names, faulted, since: float, sup, timeout: float = 60.0) -> None:
    """Until the supervisor holds every station connected (its last word on each a
    connection, not a loss), the ``faulted`` ones connected again since ``since``, or the
    batch is over."""
    link = ("connected", "reconnected", "station lost", "station stalled")
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and sup.poll() is None:
        last = {}
        for e in read_status(db, events=400)["events"]:
            if e["station"] in names and e["kind"] in link:
                last[e["station"]] = e
        up = all(n in last and last[n]["kind"] in link[:2] for n in names)
        if up and all(last[n]["time"] >= since for n in faulted):
            return
        time.sleep(0.1)


def chaos_test(
    faults: int, every_s: float, seed: int, work_s: float = 2.0, keep: Path | None = None
) -> dict:
    """See the module (4); ``keep`` a path to copy the status database to."""
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        cfg = plantctl.local_copy(DEMO, d, work_seconds=work_s, parts=200, stall_s=1.0)
        data = yaml.safe_load(cfg.read_text())
        data["security"]["secrets"] = str(d / ".secrets")
        cfg.write_text(yaml.safe_dump(data, sort_keys=False))
        plant = load_plant(cfg)
        relay = Relay({s.name: s.port for s in plant.stations})
        (d / "sup").mkdir()
        for st in data["stations"]:  # the supervisor's copy: each station through the relay
            st["endpoint"] = f"opc.tcp://127.0.0.1:{relay.ports[st['name']]}/iiir/"
        sup_cfg = d / "sup" / "plant.yaml"
        sup_cfg.write_text(yaml.safe_dump(data, sort_keys=False))
        db = d / "status.sqlite"
        stations = plantctl.start_stations(cfg, log_dir=d)
        names = list(stations)
        sup = plantctl.start_supervisor(sup_cfg, db, 1800, log=d / "sup.log")
        injected: list[tuple[str, str, float]] = []
        kinds = ("kill", "restart", "freeze", "supervisor", "drop")
        try:
            t0 = time.monotonic()  # faults from the first part done on
            while not (db.exists() and read_status(db, events=0)["parts"]["done"] >= 1):
                if time.monotonic() - t0 > 120 or sup.poll() is not None:
                    raise RuntimeError(f"the batch did not start (see {d / 'sup.log'})")
                time.sleep(0.1)
            while len(injected) < faults and sup.poll() is None:
                kind = str(rng.choice(kinds))
                name = str(rng.choice(names))
                t = time.time()
                if kind == "kill":
                    plantctl.kill(stations[name])
                    time.sleep(float(rng.uniform(0.2, 1.0)))
                    stations.update(plantctl.start_stations(cfg, [name], log_dir=d))
                elif kind == "restart":
                    plantctl.stop([stations[name]])
                    stations.update(plantctl.start_stations(cfg, [name], log_dir=d))
                elif kind == "freeze":
                    os.kill(stations[name].pid, signal.SIGSTOP)
                    time.sleep(float(rng.uniform(1.0, 2.5)))
                    os.kill(stations[name].pid, signal.SIGCONT)
                elif kind == "supervisor":
                    name = "supervisor"
                    plantctl.kill(sup)
                    time.sleep(float(rng.uniform(0.2, 1.0)))
                    sup = plantctl.start_supervisor(sup_cfg, db, 1800, log=d / "sup.log")
                else:
                    relay.drop(name)
                injected.append((kind, name, t))
                faulted = names if kind == "supervisor" else [name]
                _wait_healthy(db, names, faulted, t, sup)  # each fault on a whole plant
                time.sleep(every_s)
            code = sup.wait(timeout=1800)
        finally:
            plantctl.stop([sup])
            plantctl.stop(stations)
            relay.close()
        status = read_status(db, events=1000000)
        if keep is not None:
            import shutil

            shutil.copy(db, keep)
    parts = status["parts"]
    can = {s.name: {s.cell, *s.also_runs} for s in plant.stations}
    wrong = sum(
        1
        for item in parts["items"]
        for x in item["steps"]
        if x["result"] == "wrong program"
        or (
            x["result"] == "done"
            and (x["program"] != CELL_PROGRAMS[x["cell"]] or x["cell"] not in can[x["station"]])
        )
    )
    detected = []
    for kind, name, t in injected:
        if kind in ("kill", "restart", "freeze", "drop"):
            hits = [
                e["time"]
                for e in status["events"]
                if e["station"] == name
                and e["kind"] in ("station lost", "station stalled")
                and e["time"] >= t
            ]
            detected.append(min(hits) - t if hits else float("inf"))
            if not hits:
                print(f"  not detected: {kind} of {name} at {t:.2f}", flush=True)
    return {
        "exit": code,
        "faults": len(injected),
        "kinds": {k: sum(1 for x in injected if x[0] == k) for k in kinds},
        "lost": parts["lost"] + parts["total"] - parts["done"],
        "done_twice": parts["done_twice"],
        "wrong_program": wrong,
        "detection_s": detected,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--faults", type=int, default=20)
    parser.add_argument("--chaos", type=int, help="the chaos soak with this many faults")
    parser.add_argument("--every", type=float, default=1.0, help="seconds between faults")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work", type=float, default=2.0, help="seconds of work per step")
    parser.add_argument("--keep", type=Path, help="copy the chaos run's status database here")
    args = parser.parse_args()
    if args.chaos is not None:
        c = chaos_test(args.chaos, args.every, args.seed, args.work, args.keep)
        det = np.asarray(c["detection_s"])
        print(f"chaos: {json.dumps(c['kinds'])}; supervisor exit {c['exit']}")
        print(
            f"detection over {len(det)} station faults: median {1e3 * np.median(det):.0f} ms, "
            f"worst {1e3 * np.max(det):.0f} ms"
        )
        print(
            f"lost: {c['lost']} done_twice: {c['done_twice']} "
            f"wrong_program: {c['wrong_program']} faults: {c['faults']}"
        )
        return
    faults = fault_test(args.faults)
    print(
        f"faults: {faults['faults']} injected; parts done {faults['done']}/{faults['total']}, "
        f"lost {faults['lost']}, done twice {faults['done_twice']}; exit {faults['exit']}"
    )
    det = detection_test(args.kills)
    print(
        f"detection at 250 ms keepalive over {len(det)} kills: median "
        f"{1e3 * np.median(det):.0f} ms, worst {1e3 * np.max(det):.0f} ms"
    )
    load = load_test(args.seconds)
    print(
        f"load: 10 stations x 50 variables at 10 Hz: {load['updates_per_s']:.0f} updates/s "
        f"stored, latency median {load['median_ms']:.1f} ms, p99 {load['p99_ms']:.1f} ms"
    )
    print(f"p99_ms: {load['p99_ms']:.1f}")


if __name__ == "__main__":
    main()
