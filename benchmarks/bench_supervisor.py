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

The last line is ``p99_ms: X`` of the load test. Usage:
python benchmarks/bench_supervisor.py [--seconds S] [--kills N] [--faults N]
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from iiir.line import control as plantctl
from iiir.line.plant import load_plant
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--faults", type=int, default=20)
    args = parser.parse_args()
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
