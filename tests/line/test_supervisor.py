"""The supervised line: the plant file, the rules, the status database, and the stations and
the supervisor as real processes on 127.0.0.1: a station killed, a station stalled, a
supervisor killed and restarted, malformed values, a wrong password, an anonymous client.
Every test is bounded in time and stops what it started."""

from __future__ import annotations

import asyncio
import json
import sqlite3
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
    db.assign(1, "insp1", 1, "inspect", "inspect_plate")
    assert db.complete_step(1, 1, "inspect_plate")
    assert not db.complete_step(1, 1, "inspect_plate")  # the same completion again: nothing
    db.assign(1, "pick1", 2, "pick", "pick_from_belt")
    assert not db.complete_step(1, 1)  # a stale attempt: nothing
    assert db.complete_step(1, 2, "pick_from_belt")
    assert db.part(1)["state"] == "done"
    assert db.event("insp1", "x", seq=4, epoch="a") and not db.event("insp1", "x", seq=4, epoch="a")
    assert db.event("insp1", "x", seq=4, epoch="b")  # the station restarted: a new run
    assert db.last_station_seq("insp1", "a") == 4 and db.last_station_seq("insp1", "c") == 0
    s = db.status()
    items = s["parts"].pop("items")
    assert s["parts"] == {
        "total": 3,
        "done": 1,
        "in_flight": 0,
        "queued": 2,
        "lost": 0,
        "done_twice": 0,
    }
    assert items == [
        {
            "part": 1,
            "steps": [
                {
                    "cell": "inspect",
                    "station": "insp1",
                    "program": "inspect_plate",
                    "result": "done",
                    "attempt": 1,
                },
                {
                    "cell": "pick",
                    "station": "pick1",
                    "program": "pick_from_belt",
                    "result": "done",
                    "attempt": 2,
                },
            ],
        }
    ]
    db.close()
    with pytest.raises(ValueError, match="holds a batch of 3"):
        StatusDB(tmp_path / "s.sqlite").init_parts(5, ("inspect",))


def test_a_step_done_by_another_program_does_not_count(tmp_path):
    db = StatusDB(tmp_path / "s.sqlite")
    db.init_parts(1, ("pick",))
    db.assign(1, "insp2", 1, "pick", "pick_from_belt")
    assert not db.complete_step(1, 1, "inspect_plate")  # the station ran its own cell's
    assert db.part(1)["state"] == "queued" and db.part(1)["completions"] == 0
    db.assign(1, "insp2", 2, "pick", "pick_from_belt")
    db.requeue(1)
    results = [x["result"] for x in db.status()["parts"]["items"][0]["steps"]]
    assert results == ["wrong program", "requeued"]
    db.close()


def test_a_write_that_fails_leaves_nothing(tmp_path):
    db = StatusDB(tmp_path / "s.sqlite")
    # the last row's time cannot be bound: executemany fails at it, and none are stored
    rows = [(f"s{k}", "v", k, 0.0) for k in range(10)] + [("s", "v", 1, object())]
    with pytest.raises(sqlite3.ProgrammingError):
        db.variables(rows)
    assert db.con.execute("SELECT COUNT(*) FROM variables").fetchone()[0] == 0
    with pytest.raises(RuntimeError), db.write() as con:
        con.execute("INSERT INTO actions(time, action) VALUES (0, 'a')")
        raise RuntimeError("half way")
    assert db.con.execute("SELECT COUNT(*) FROM actions").fetchone()[0] == 0
    db.close()


_HALF_WRITE = """
import os, sys, time
from iiir.line.statusdb import StatusDB
db = StatusDB(sys.argv[1])
rows = [(time.time(), "s", "e", "", "run", k) for k in range(500)]
with db.write() as con:
    con.executemany(
        "INSERT INTO events(time, station, kind, detail, station_epoch, station_seq) "
        "VALUES (?,?,?,?,?,?)", rows)
    if sys.argv[2] == "kill":
        print("written", flush=True)
        time.sleep(60)  # SIGKILLed here: the 500 rows are written, not committed
print("committed", flush=True)
"""


@pytest.mark.parametrize("how, stored", [("kill", 0), ("finish", 500)])
def test_a_process_killed_in_a_multi_row_write_leaves_all_or_nothing(tmp_path, how, stored):
    import signal
    import subprocess
    import sys

    path = tmp_path / "s.sqlite"
    StatusDB(path).close()
    proc = subprocess.Popen(
        [sys.executable, "-c", _HALF_WRITE, str(path), how], stdout=subprocess.PIPE, text=True
    )
    try:
        line = proc.stdout.readline().strip()
        assert line == ("written" if how == "kill" else "committed")
        if how == "kill":
            proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    db = StatusDB(path)
    assert db.con.execute("SELECT COUNT(*) FROM events").fetchone()[0] == stored
    db.close()


def test_the_parts_are_read_in_one_query(tmp_path):
    db = StatusDB(tmp_path / "s.sqlite")
    db.init_parts(50, ("inspect", "pick"))
    seen = []
    db.con.set_trace_callback(seen.append)
    parts = db.parts()
    db.con.set_trace_callback(None)
    assert len(parts) == 50 and len(seen) == 1 and seen[0].startswith("SELECT")
    db.close()


def test_a_database_of_the_old_layout_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "old.sqlite"
    con = sqlite3.connect(path)
    con.execute(
        "CREATE TABLE events (id INTEGER PRIMARY KEY, time REAL, station TEXT, kind TEXT, "
        "detail TEXT, station_seq INTEGER)"
    )
    con.commit()
    con.close()
    with pytest.raises(ValueError, match="older layout"):
        StatusDB(path)
    assert main(["status", "--db", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "older layout" in err[0]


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


def test_the_only_pick_station_killed_an_equipped_station_runs_the_pick(plant, tmp_path):
    """pick1 is the demo plant's only pick station; insp2 is equipped for the pick cell
    (``can_run``), insp1 is not. With pick1 SIGKILLed, insp2 runs the pick steps, with the pick
    cell's program, and insp1 none."""
    s, killed_at = _batch_with(plant, tmp_path, lambda p, procs: plantctl.kill(procs["pick1"]))
    assert s["parts"]["done"] == 8 and s["parts"]["lost"] == 0 and s["parts"]["done_twice"] == 0
    steps = [x for item in s["parts"]["items"] for x in item["steps"]]
    picks = [x for x in steps if x["cell"] == "pick" and x["result"] == "done"]
    assert len(picks) == 8 and {x["program"] for x in picks} == {"pick_from_belt"}
    assert any(x["station"] == "insp2" for x in picks)
    assert not any(x["station"] == "insp1" for x in steps if x["cell"] == "pick")
    inspections = [x for x in steps if x["cell"] == "inspect"]
    assert {x["program"] for x in inspections} == {"inspect_plate"}
    # every item names its part and the attempts in order
    assert [i["part"] for i in s["parts"]["items"]] == list(range(1, 9))


def test_a_restarted_station_loses_none_of_its_events(tmp_path):
    """insp1 SIGKILLed and started again in a 40-part batch: a new run (epoch) whose events
    count from 1 again; both runs' events are stored, each numbered 1..n without a gap, none
    twice."""
    cfg = plantctl.local_copy(DEMO, tmp_path, work_seconds=0.3, parts=40)
    started = [plantctl.start_stations(cfg, log_dir=tmp_path)]
    db = tmp_path / "status.sqlite"
    try:
        sup = _run_supervisor(cfg, db, tmp_path, seconds=90.0)
        started.append([sup])
        assert _wait(lambda: db.exists() and _done(db) >= 2, 30)
        plantctl.kill(started[0]["insp1"])
        started.append(plantctl.start_stations(cfg, ["insp1"], log_dir=tmp_path))
        assert sup.wait(timeout=90) == 0
    finally:
        for procs in started:
            plantctl.stop(procs)
    s = read_status(db, events=0)
    assert s["parts"]["done"] == 40 and s["parts"]["done_twice"] == 0
    db_ = StatusDB(db)
    runs: dict[str, list[int]] = {}
    for epoch, seq in db_.con.execute(
        "SELECT station_epoch, station_seq FROM events WHERE station='insp1' AND "
        "station_seq IS NOT NULL ORDER BY id"
    ):
        runs.setdefault(epoch, []).append(seq)
    db_.close()
    assert len(runs) == 2, runs.keys()
    for seqs in runs.values():
        assert sorted(seqs) == list(range(1, len(seqs) + 1))
    # the new run did work: its parts' steps were done after the restart
    assert max(len(v) for v in runs.values()) > 3


def _certificate(folder, name: str, expired: bool = False):
    """A client certificate and key as the supervisor's (its URI, client use), not in the
    plant's trust list; ``expired`` ended yesterday."""
    import datetime

    from asyncua.crypto.cert_gen import dump_private_key_as_pem, generate_private_key
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.serialization import Encoding
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = generate_private_key()
    now = datetime.datetime.now(datetime.UTC)
    name_ = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    start, end = (now - datetime.timedelta(days=10), now - datetime.timedelta(days=1))
    if not expired:
        start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=30)
    uri = "urn:iiir:supervisor"
    cert = (
        x509.CertificateBuilder()
        .subject_name(name_)
        .issuer_name(name_)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.SubjectAlternativeName([x509.UniformResourceIdentifier(uri)]), False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), False)
        .add_extension(
            x509.KeyUsage(True, True, True, True, False, False, False, False, False), False
        )
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]), False)
        .sign(key, hashes.SHA256())
    )
    der, pem = folder / f"{name}.der", folder / f"{name}.pem"
    der.write_bytes(cert.public_bytes(Encoding.DER))
    pem.write_bytes(dump_private_key_as_pem(key))
    return der, pem


async def _none_mode_session(plant, station: str, password: str) -> None:
    """A client that goes on over security mode None where asyncua's own client stops (it
    refuses itself once it sees no None endpoint): it activates its session anyway."""
    from asyncua import Client, ua

    client = Client(plant.station(station).endpoint, timeout=4.0)
    await client.connect_socket()
    try:
        await client.send_hello()
        await client.open_secure_channel()
        try:
            await client.create_session()
        except ua.UaError:
            pass  # the client's own check: no None endpoint; the session exists server-side
        await client.activate_session(username="supervisor", password=password)
    finally:
        client.disconnect_socket()


def test_each_untrusted_client_is_refused_with_a_line_in_the_stations_log(tmp_path):
    from asyncua import ua

    cfg = plantctl.local_copy(DEMO, tmp_path, work_seconds=0.3, parts=1)
    procs = plantctl.start_stations(cfg, ["insp1"], log_dir=tmp_path)
    try:
        p = load_plant(cfg)
        secrets = yaml.safe_load((p.secrets_dir / "passwords.yaml").read_text())
        untrusted = _certificate(tmp_path, "stranger")
        expired = _certificate(tmp_path, "old", expired=True)
        cases = {
            "anonymous": dict(),
            "wrong password": dict(user="supervisor", password="guess"),
            "untrusted certificate": dict(
                user="supervisor", certificate=untrusted[0], private_key=untrusted[1]
            ),
            "expired certificate": dict(
                user="supervisor", certificate=expired[0], private_key=expired[1]
            ),
        }
        codes = {}
        for what, kw in cases.items():
            with pytest.raises(ua.UaStatusCodeError) as info:
                asyncio.run(plantctl.session(p, "insp1", **kw))
            codes[what] = ua.StatusCode(info.value.code).name
        with pytest.raises(ua.UaStatusCodeError) as info:
            asyncio.run(_none_mode_session(p, "insp1", secrets["supervisor"]))
        codes["security mode None"] = ua.StatusCode(info.value.code).name
        # the station offers no endpoint without security: asyncua's client refuses itself
        with pytest.raises(ua.UaError, match="No matching endpoints"):
            asyncio.run(plantctl.session(p, "insp1", "supervisor", secure=False))

        async def trusted():
            await (await plantctl.session(p, "insp1", "supervisor")).disconnect()

        asyncio.run(trusted())  # and the supervisor's own certificate and password pass
    finally:
        plantctl.stop(procs)
    assert codes == {
        "anonymous": "BadUserAccessDenied",
        "wrong password": "BadUserAccessDenied",
        "untrusted certificate": "BadCertificateUntrusted",
        "expired certificate": "BadCertificateTimeInvalid",
        "security mode None": "BadUserAccessDenied",
    }
    log = (tmp_path / "insp1.log").read_text().splitlines()
    refused = [line.split(": ", 1)[1] for line in log if "refused a client" in line]
    assert len(refused) == 5 and len(log) == 5, log  # one line each, nothing else
    assert "anonymous" in refused[0] and "wrong password for user 'supervisor'" in refused[1]
    assert "CN=stranger" in refused[2] and "BadCertificateUntrusted" in refused[2]
    assert "CN=old" in refused[3] and "BadCertificateTimeInvalid" in refused[3]
    assert "security mode None" in refused[4]


def test_kill_stops_the_task_it_names_and_execute_runs_only_a_cell_it_is_equipped_for(tmp_path):
    cfg = plantctl.local_copy(DEMO, tmp_path, work_seconds=30.0, parts=1)
    procs = plantctl.start_stations(cfg, ["insp1", "insp2"], log_dir=tmp_path)
    try:
        p = load_plant(cfg)

        def job(cell, program, part=1):
            return json.dumps(
                {"part": part, "step": 0, "attempt": 1, "cell": cell, "program": program}
            )

        def call(station, method, *args):
            return asyncio.run(plantctl.call(p, station, method, *args))

        def state(station):
            return json.loads(call(station, "Call", "status", ""))

        assert "not equipped for the pick cell" in call(
            "insp1", "Execute", "process", job("pick", "pick_from_belt")
        )
        assert "program is 'pick_from_belt'" in call(
            "insp2", "Execute", "process", job("pick", "inspect_plate")
        )
        assert call("insp2", "Execute", "process", job("pick", "pick_from_belt")) == (
            "accepted task 1"
        )
        assert state("insp2")["part_id"] == "1#0#1#pick_from_belt"
        from asyncua import ua

        two = ua.Variant(2, ua.VariantType.Int64)
        assert "refused: no task 2" in call("insp2", "Kill", two)
        assert state("insp2")["busy"]  # task 1 goes on
        one = ua.Variant(1, ua.VariantType.Int64)
        assert call("insp2", "Kill", one) == "task 1 killed"
        assert not state("insp2")["busy"]
        assert call("insp2", "Execute", "process", job("inspect", "inspect_plate", 2)) == (
            "accepted task 2"
        )
        zero = ua.Variant(0, ua.VariantType.Int64)
        assert call("insp2", "Kill", zero) == "task 2 killed"
        assert "no task runs" in call("insp2", "Kill", zero)
    finally:
        plantctl.stop(procs)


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
