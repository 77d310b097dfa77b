"""The supervised line: the plant file, the rules, the status database, and the stations and
the supervisor as real processes on 127.0.0.1: a station killed, a station stalled, a
supervisor killed and restarted, malformed values, a wrong password, an anonymous client.
Every test is bounded in time and stops what it started."""

from __future__ import annotations

import asyncio
import json
import time

import pytest
import yaml

from iiir.cli import main
from iiir.config import DATASETS_DIR
from iiir.line import control as plantctl
from iiir.line.plant import load_plant
from iiir.line.rules import compile_condition, evaluate
from iiir.line.statusdb import StatusDB, read_status

DEMO = DATASETS_DIR / "plant" / "plant.yaml"


# --------------------------------------------------------------------------- the plant file


def test_the_demo_plant_loads():
    p = load_plant(DEMO)
    assert [s.cell for s in p.stations] == ["inspect", "inspect", "pick"]
    assert p.route == ("inspect", "pick") and p.supervisor_user == "supervisor"
    assert all(s.endpoint.startswith("opc.tcp://127.0.0.1:") for s in p.stations)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d["stations"][0].update(colour="red"), "unknown field stations[0].colour"),
        (lambda d: d.update(extra=1), "unknown field extra"),
        (
            lambda d: d["stations"][1].update(endpoint="opc.tcp://10.0.0.1:4840"),
            "stations[1].endpoint",
        ),
        (lambda d: d["stations"][0].update(cell="weld"), "stations[0].cell"),
        (lambda d: d["rules"][0].update(when="__import__('os').system('x')"), "rules[0].when"),
        (lambda d: d["rules"][1]["do"][0].update(action="Explode"), "rules[1].do[0].action"),
        (lambda d: d["batch"].update(parts=0), "batch.parts"),
        (lambda d: d["security"]["users"].update(admin2="supervisor"), "exactly one supervisor"),
        (
            lambda d: d["stations"][2]["supervise"].update(mode="sometimes"),
            "stations[2].supervise.mode",
        ),
        (lambda d: d["security"].pop("users"), "missing field security.users"),
    ],
)
def test_a_bad_plant_fails_at_load_naming_the_field(tmp_path, edit, message):
    d = yaml.safe_load(DEMO.read_text())
    edit(d)
    f = tmp_path / "plant.yaml"
    f.write_text(yaml.safe_dump(d))
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_plant(f)


def test_cli_rejects_a_bad_plant_in_one_line(tmp_path, capsys):
    d = yaml.safe_load(DEMO.read_text())
    d["stations"][0]["colour"] = "red"
    f = tmp_path / "plant.yaml"
    f.write_text(yaml.safe_dump(d))
    assert main(["supervise", "--config", str(f), "--db", str(tmp_path / "s.sqlite")]) == 2
    err = capsys.readouterr().err
    assert "unknown field stations[0].colour" in err and len(err.strip().splitlines()) == 1


# --------------------------------------------------------------------------- rules


def test_rules_evaluate_and_refuse_anything_else():
    t = compile_condition(
        'station.fault or (insp1.state == "lost" and not station.busy)', ["insp1"]
    )
    ctx = {"a": {"fault": False, "busy": False}, "insp1": {"state": "lost"}}
    assert evaluate(t, "a", ctx)
    ctx["a"]["busy"] = True
    assert not evaluate(t, "a", ctx)
    assert not evaluate(compile_condition("station.nothing > 3", []), "a", ctx)  # unknown: false
    assert evaluate(
        compile_condition("station.cycle_time_s * 2 >= 1.5", []), "a", {"a": {"cycle_time_s": 0.75}}
    )
    for bad in (
        "__import__('os')",
        "station.x.y",
        "open('f')",
        "[x for x in y]",
        "station",
        "lambda: 1",
        "a.b",
        "station.f()",
        "2 ** 10",
    ):
        with pytest.raises(ValueError):
            compile_condition(bad, ["insp1"])


# --------------------------------------------------------------------------- the database


def test_status_database_counts_each_completion_once(tmp_path):
    db = StatusDB(tmp_path / "s.sqlite")
    assert db.con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    db.init_parts(3, ("inspect", "pick"))
    db.assign(1, "insp1", 1)
    assert db.complete_step(1, 1)
    assert not db.complete_step(1, 1)  # the same completion again: nothing
    db.assign(1, "pick1", 2)
    assert not db.complete_step(1, 1)  # a stale attempt: nothing
    assert db.complete_step(1, 2)
    assert db.part(1)["state"] == "done"
    assert db.event("insp1", "x", seq=4) and not db.event("insp1", "x", seq=4)
    s = db.status()
    assert s["parts"] == {
        "total": 3,
        "done": 1,
        "in_flight": 0,
        "queued": 2,
        "lost": 0,
        "done_twice": 0,
    }
    db.close()
    with pytest.raises(ValueError, match="holds a batch of 3"):
        StatusDB(tmp_path / "s.sqlite").init_parts(5, ("inspect",))


# --------------------------------------------------------------------------- live plants


@pytest.fixture
def plant(tmp_path):
    """A copy of the demo plant on free ports with simulated work, its stations running."""
    cfg = plantctl.local_copy(DEMO, tmp_path, work_seconds=0.3, parts=8, stall_s=1.0)
    procs = plantctl.start_stations(cfg, log_dir=tmp_path)
    started = [procs]
    yield cfg, procs, started
    for p in started:
        plantctl.stop(p)


def _run_supervisor(cfg, db, tmp_path, seconds=60.0):
    return plantctl.start_supervisor(cfg, db, seconds, log=tmp_path / "supervisor.log")


def _wait(pred, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.05)
    return False


def _events(db, kind=None):
    s = read_status(db, events=100000)
    return [e for e in s["events"] if kind is None or e["kind"] == kind]


def _done(db):
    return read_status(db, events=0)["parts"]["done"]


def _batch_with(plant, tmp_path, inject):
    """The batch under a supervisor; once a part is done, ``inject(plant, procs)``. Returns
    the final status and what ``inject`` returned; the supervisor must end with 0."""
    cfg, procs, started = plant
    db = tmp_path / "status.sqlite"
    sup = _run_supervisor(cfg, db, tmp_path)
    started.append([sup])
    assert _wait(lambda: db.exists() and _done(db) >= 1, 30)
    out = inject(load_plant(cfg), procs)
    assert sup.wait(timeout=60) == 0
    return read_status(db, events=100000), out


def test_a_killed_station_is_detected_and_its_parts_taken_over(plant, tmp_path):
    s, killed_at = _batch_with(plant, tmp_path, lambda p, procs: plantctl.kill(procs["insp1"]))
    assert s["parts"]["done"] == 8 and s["parts"]["lost"] == 0 and s["parts"]["done_twice"] == 0
    lost = [e for e in s["events"] if e["station"] == "insp1" and e["kind"] == "station lost"]
    assert lost and lost[0]["time"] - killed_at < 1.0  # within 1 s at a 250 ms keepalive
    assert any(a["action"] == "takeover" and a["station"] == "insp1" for a in s["actions"])


def test_a_stalled_station_is_killed_and_taken_over(plant, tmp_path):
    s, _ = _batch_with(
        plant, tmp_path, lambda p, _: asyncio.run(plantctl.call(p, "insp2", "Call", "stall", "6"))
    )
    assert s["parts"]["done"] == 8 and s["parts"]["done_twice"] == 0
    stalled = [e for e in s["events"] if e["station"] == "insp2" and e["kind"] == "station stalled"]
    assert stalled
    assert any(a["action"] == "Kill" and a["station"] == "insp2" for a in s["actions"])


def test_malformed_values_are_recorded_and_the_station_detached(plant, tmp_path):
    s, _ = _batch_with(
        plant, tmp_path, lambda p, _: asyncio.run(plantctl.call(p, "insp1", "Call", "garble", ""))
    )
    assert s["parts"]["done"] == 8 and s["parts"]["done_twice"] == 0
    assert any(e["kind"] == "malformed value" and e["station"] == "insp1" for e in s["events"])
    assert any(a["action"] == "Detach" and a["station"] == "insp1" for a in s["actions"])


def test_a_killed_supervisor_restarted_goes_on_losing_nothing(plant, tmp_path):
    cfg, procs, started = plant
    db = tmp_path / "status.sqlite"
    sup = _run_supervisor(cfg, db, tmp_path)
    started.append([sup])
    assert _wait(lambda: db.exists() and _done(db) >= 2, 30)
    plantctl.kill(sup)
    time.sleep(1.0)  # the stations go on: their events wait in their logs
    sup2 = _run_supervisor(cfg, db, tmp_path)
    started.append([sup2])
    assert sup2.wait(timeout=60) == 0
    s = read_status(db, events=100000)
    assert s["parts"]["done"] == 8 and s["parts"]["lost"] == 0 and s["parts"]["done_twice"] == 0
    # every station's own events are stored once each, with no gap in their numbers
    db_ = StatusDB(db)
    for name in ("insp1", "insp2", "pick1"):
        seqs = [
            r[0]
            for r in db_.con.execute(
                "SELECT station_seq FROM events WHERE station=? AND station_seq IS NOT NULL "
                "ORDER BY station_seq",
                (name,),
            )
        ]
        assert seqs == list(range(1, len(seqs) + 1)), name
    db_.close()


def test_access_needs_a_user_and_only_the_supervisor_may_act(plant):
    cfg, _, _ = plant
    p = load_plant(cfg)
    from asyncua import ua

    from iiir.line.station import NAMESPACE

    async def attempt(user, password=None):
        client = await plantctl.session(p, "insp1", user, password)
        try:
            idx = await client.get_namespace_index(NAMESPACE)
            obj = await client.nodes.objects.get_child([f"{idx}:insp1"])
            state = await (await obj.get_child([f"{idx}:state"])).read_value()
            try:
                await obj.call_method(f"{idx}:Abort")
                called = True
            except ua.UaError:
                called = False
            try:
                await (await obj.get_child([f"{idx}:state"])).write_value("hacked")
                wrote = True
            except ua.UaError:
                wrote = False
            return state, called, wrote
        finally:
            await client.disconnect()

    for user, password in ((None, None), ("viewer", "wrong"), ("intruder", "x")):
        with pytest.raises(ua.UaStatusCodeError) as info:
            asyncio.run(attempt(user, password))
        # refused by the server with a Bad status (access denied, identity rejected)
        assert ua.StatusCode(info.value.code).is_bad(), info.value
    state, called, wrote = asyncio.run(attempt("viewer"))
    assert state == "idle" and not called and not wrote
    _, called, _ = asyncio.run(attempt("supervisor"))
    assert called


def test_status_command(tmp_path, capsys):
    db = StatusDB(tmp_path / "s.sqlite")
    db.init_parts(2, ("inspect",))
    db.station("insp1", "inspect", "idle")
    db.event("insp1", "state", {"to": "idle"})
    db.close()
    assert main(["status", "--db", str(tmp_path / "s.sqlite")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["parts"]["total"] == 2 and out["stations"][0] == {
        "name": "insp1",
        "cell": "inspect",
        "state": "idle",
    }
    assert {"events", "actions"} <= set(out)
    assert main(["status", "--db", str(tmp_path / "none.sqlite")]) == 2
    junk = tmp_path / "junk.sqlite"
    junk.write_text("not a database")
    assert main(["status", "--db", str(junk)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "not found" in err[0] and "not a status database" in err[1]


def test_a_stations_worker_dies_with_its_station():
    """The twin work runs in a worker process; a SIGKILLed station leaves no worker behind."""
    import os
    import signal
    import subprocess
    import sys

    import psutil

    script = (
        "import os, sys, time\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from iiir.line.station import _die_with_parent\n"
        "pool = ProcessPoolExecutor(1, initializer=_die_with_parent, initargs=(os.getpid(),))\n"
        "print(pool.submit(os.getpid).result(), flush=True)\n"
        "time.sleep(60)\n"
    )
    station = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(station.stdout.readline())
        assert psutil.pid_exists(worker) and worker != station.pid
        os.kill(station.pid, signal.SIGKILL)
        station.wait(timeout=10)
        deadline = time.monotonic() + 10
        while psutil.pid_exists(worker) and time.monotonic() < deadline:
            try:
                if psutil.Process(worker).status() == psutil.STATUS_ZOMBIE:
                    break
            except psutil.NoSuchProcess:
                break
            time.sleep(0.05)
        gone = not psutil.pid_exists(worker) or (
            psutil.Process(worker).status() == psutil.STATUS_ZOMBIE
        )
        assert gone, "the worker outlived its station"
    finally:
        if station.poll() is None:
            station.kill()
            station.wait(timeout=10)
