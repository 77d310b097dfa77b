"""Borangiu et al.'s supervised line: ``iiir station``, ``iiir supervise``, ``iiir status``."""

from __future__ import annotations

import argparse

from iiir.cli.common import (
    EXIT_NOT_OK,
    EXIT_OK,
    InputError,
    emit,
)


def _cmd_station(args: argparse.Namespace) -> int:
    import asyncio

    from iiir.line.plant import load_plant
    from iiir.line.station import serve_stations
    from iiir.twin.plant import cell_work

    plant = load_plant(args.config)
    names = [n.strip() for n in args.name.split(",") if n.strip()]
    for n in names:
        plant.station(n)
    if args.seconds is not None and args.seconds <= 0:
        raise InputError(f"--for must be positive, got {args.seconds}")
    try:
        asyncio.run(serve_stations(plant, names, cell_work, args.seconds))
    except KeyboardInterrupt:
        pass
    except OSError as exc:
        raise InputError(f"cannot serve {args.name}: {exc.strerror or exc}") from None
    return EXIT_OK


def _cmd_supervise(args: argparse.Namespace) -> int:
    from iiir.line.plant import load_plant
    from iiir.line.supervisor import supervise

    plant = load_plant(args.config)
    if args.seconds is not None and args.seconds <= 0:
        raise InputError(f"--for must be positive, got {args.seconds}")
    code = supervise(plant, args.db, args.seconds)
    from iiir.line.statusdb import read_status

    emit(read_status(args.db, events=0)["parts"], None)
    return EXIT_OK if code == 0 else EXIT_NOT_OK


def _cmd_status(args: argparse.Namespace) -> int:
    from iiir.line.statusdb import read_status

    emit(read_status(args.db, events=args.events), None)
    return EXIT_OK


#: The commands this module adds (the parser builds only these for one of them).
COMMANDS = ("station", "supervise", "status")


def add_commands(sub) -> None:
    p = sub.add_parser(
        "station",
        help="serve a station of the plant over OPC UA (Borangiu et al., section 7)",
        description="Serve one station of PLANT.yaml (or several, comma-separated) at its "
        "endpoint: its variables and signals, and the methods Abort, Kill(task), Detach, "
        "Execute and Call; Execute('process', job) runs the job's cell program on a part (its "
        "own cell's, or one it is equipped for: can_run). Clients only by a certificate in "
        "the plant's trust list and a user's password, over a signed and encrypted channel; "
        "each refusal is one line in its log. Secrets are generated beside the plant file at "
        "first use.",
    )
    p.add_argument("--config", metavar="PLANT.yaml", required=True)
    p.add_argument("--name", required=True, help="the station's name (or names, a,b,c)")
    p.add_argument("--for", dest="seconds", type=float, help="stop after this many seconds")
    p.set_defaults(func=_cmd_station)
    p = sub.add_parser(
        "supervise",
        help="supervise the plant's stations and run its batch (Borangiu et al., section 7)",
        description="Connect to every station of PLANT.yaml, follow their variables "
        "(subscriptions: periodic or permanent), detect lost and stalled stations by keepalive, "
        "turn changes into the rules' actions, run the batch of parts through the stations, "
        "taking over a failed station's parts, and record everything in STATUS.sqlite. Exit "
        "status 0 when every part of the batch is done; 1 when --for runs out first; 2 on bad "
        "input. A supervisor restarted on the same database goes on with the batch.",
    )
    p.add_argument("--config", metavar="PLANT.yaml", required=True)
    p.add_argument("--db", metavar="STATUS.sqlite", required=True)
    p.add_argument("--for", dest="seconds", type=float, help="give up after this many seconds")
    p.set_defaults(func=_cmd_supervise)
    p = sub.add_parser(
        "status",
        help="print the status database as JSON",
        description="Print STATUS.sqlite: parts (total, done, in_flight, queued, lost, "
        "done_twice, and items: each part's steps with the cell, station, program, result and "
        "attempt), stations (name, state), and the latest events and actions.",
    )
    p.add_argument("--db", metavar="STATUS.sqlite", required=True)
    p.add_argument("--events", type=int, default=200, help="how many events and actions")
    p.set_defaults(func=_cmd_status)
