"""Record an inspection's messages to an MCAP log, and replay the method from the log alone.

Every message the method receives and every command it sends is written to an MCAP file
(the robotics log format Foxglove reads), JSON-encoded:

``/iiir/knowledge``
    once, first: the part (its ``part.json`` and mesh file), the scan, the calibration pairs,
    the cell description, the camera's calibrated intrinsics, the rates, the method's seed;
``/iiir/run``
    once: the method's name and its settings;
``/iiir/tick``
    each control tick: its index, time and the encoders' joint readings;
``/iiir/camera``
    each frame that tick delivered: a ``foxglove.CompressedImage`` (PNG, lossless) with the
    frame's time stamp, region-of-interest origin and whether it is an inspection image;
``/iiir/command``
    each command the method sent (``Start``, ``JointCommand``, ``SetRoi``), after the tick
    it answered (tick -1: before the first);
``/iiir/truth``
    optional, last: what only the cell's simulator knows, for scoring (the twin's report).
    The method never reads it; :func:`replay` hands it to the scorer after the method is done.

:func:`replay` rebuilds the knowledge and the ticks, runs the method on them and compares
its commands with the logged ones. It imports nothing of ``iiir.twin``.
"""

from __future__ import annotations

import base64
import json
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from iiir.inspect.cell import Cell, Intrinsics
from iiir.inspect.messages import (
    CellLink,
    Command,
    Frame,
    JointCommand,
    Knowledge,
    SetRoi,
    Start,
    Tick,
)
from iiir.inspect.run import METHODS, InspectionRun, Inspector
from iiir.io import dumps_json
from iiir.mcaplog import JsonLog, array, ns, png, read_topics, unarray, unpng
from iiir.parts.library import Part, load_part

FORMAT = "iiir-inspection-log/1"
TOPICS = ("knowledge", "run", "tick", "camera", "command", "truth")
_array, _unarray = array, unarray


def _command_dict(c: Command) -> dict[str, Any]:
    if isinstance(c, Start):
        return {
            "type": "Start",
            "times_s": _array(c.times_s),
            "joints": _array(c.joints),
            "inspection_times_s": _array(c.inspection_times_s),
        }
    if isinstance(c, JointCommand):
        return {"type": "JointCommand", "index": int(c.index), "joints": _array(c.joints)}
    if isinstance(c, SetRoi):
        return {"type": "SetRoi", "origin_px": list(c.origin_px), "size_px": list(c.size_px)}
    raise ValueError(f"not a command: {c!r}")


def _command(d: dict[str, Any]) -> Command:
    if d["type"] == "Start":
        return Start(
            _unarray(d["times_s"]), _unarray(d["joints"]), _unarray(d["inspection_times_s"])
        )
    if d["type"] == "JointCommand":
        return JointCommand(int(d["index"]), _unarray(d["joints"]))
    if d["type"] == "SetRoi":
        return SetRoi(tuple(d["origin_px"]), tuple(d["size_px"]))
    raise ValueError(f"unknown command type {d['type']!r} in the log")


def same_command(a: Command, b: Command) -> bool:
    """Whether two commands are the same, bit for bit."""
    return json.dumps(_command_dict(a), sort_keys=True) == json.dumps(
        _command_dict(b), sort_keys=True
    )


def _knowledge_dict(k: Knowledge) -> dict[str, Any]:
    part = k.part
    return {
        "part": {
            "spec": part.spec,
            "mesh_name": part.mesh_path.name,
            "mesh": base64.b64encode(part.mesh_path.read_bytes()).decode(),
        },
        "scan_points": _array(k.scan_points),
        "calibration_pairs": [_array(k.calibration_pairs[0]), _array(k.calibration_pairs[1])],
        "cell": json.loads(dumps_json(k.cell.to_dict())),
        "intrinsics": None
        if k.intrinsics is None
        else {**k.intrinsics.to_dict(), "width": k.intrinsics.width, "height": k.intrinsics.height},
        "rate_hz": k.rate_hz,
        "image_interval_s": k.image_interval_s,
        "seed": k.seed,
        "oracle": {name: _array(v) for name, v in k.oracle.items()},
    }


def _part(d: dict[str, Any], folder: Path) -> Part:
    spec = dict(d["spec"])
    spec["mesh"] = d["mesh_name"]
    (folder / d["mesh_name"]).write_bytes(base64.b64decode(d["mesh"]))
    (folder / "part.json").write_text(json.dumps(spec))
    return load_part(folder / "part.json")


class Recorder:
    """An MCAP log being written (see the module): :meth:`wrap` a cell's link to record what
    passes through it."""

    def __init__(self, path: str | Path):
        self._log = JsonLog(path, TOPICS, images=("camera",))
        self.path = self._log.path

    def _put(self, topic: str, data: dict[str, Any], t: float | None = None) -> None:
        self._log.put(topic, data, t)

    def knowledge(self, k: Knowledge, method: str, max_images: int | None) -> None:
        self._put("knowledge", _knowledge_dict(k))
        self._put("run", {"method": method, "max_images": max_images, "format": FORMAT})

    def tick(self, tick: Tick) -> None:
        self._put("tick", {"index": int(tick.index), "t": tick.t, "joints": _array(tick.joints)})
        for f in tick.frames:
            sec, nsec = divmod(ns(f.t), 1_000_000_000)
            self._put(
                "camera",
                {
                    "timestamp": {"sec": sec, "nsec": nsec},
                    "frame_id": "camera",
                    "data": png(f.image),
                    "format": "png",
                    "t": f.t,
                    "tick": int(tick.index),
                    "origin_px": [int(v) for v in f.origin_px],
                    "inspection": bool(f.inspection),
                },
            )

    def command(self, c: Command, after_tick: int) -> None:
        self._put("command", {"after_tick": int(after_tick), **_command_dict(c)})

    def truth(self, report: dict[str, Any]) -> None:
        self._put("truth", json.loads(dumps_json(report)))

    def wrap(self, link: CellLink) -> RecordingLink:
        return RecordingLink(link, self)

    def close(self, keep: bool = True) -> None:
        """Finish the log and put it in place (``keep``), or throw it away."""
        self._log.close(keep)


@dataclass
class RecordingLink:
    """A cell's link that records every command sent and every tick received."""

    link: CellLink
    recorder: Recorder
    last_tick: int = -1

    @property
    def rate_hz(self) -> float:
        return self.link.rate_hz

    def start(self, times_s, joints, inspection_times_s) -> None:
        self.recorder.command(Start(times_s, joints, inspection_times_s), self.last_tick)
        self.link.start(times_s, joints, inspection_times_s)

    def command(self, index: int, joints) -> None:
        self.recorder.command(JointCommand(index, np.asarray(joints)), self.last_tick)
        self.link.command(index, joints)

    def set_roi(self, origin_px, size_px) -> None:
        self.recorder.command(SetRoi(tuple(origin_px), tuple(size_px)), self.last_tick)
        self.link.set_roi(origin_px, size_px)

    def advance(self) -> Tick | None:
        tick = self.link.advance()
        if tick is not None:
            self.last_tick = tick.index
            self.recorder.tick(tick)
        return tick


@dataclass
class Log:
    """An inspection log read back: the knowledge, the run's settings, the ticks (with their
    frames), the commands after each tick, and the truth channel if any."""

    knowledge: Knowledge
    method: str
    max_images: int | None
    ticks: list[Tick]
    commands: dict[int, list[Command]] = field(default_factory=dict)
    truth: dict[str, Any] | None = None


def read_log(path: str | Path, workdir: Path) -> Log:
    """Read an inspection log (``ValueError`` for a file that is not one, or is cut short)."""
    p = Path(path)
    found = read_topics(p)
    by_topic: dict[str, list[dict]] = {t: found.get(t, []) for t in TOPICS}
    if not by_topic["knowledge"] or not by_topic["run"]:
        raise ValueError(f"log {p} holds no inspection: its knowledge or run is missing")
    run = by_topic["run"][0]
    if run.get("format") != FORMAT or run.get("method") not in METHODS:
        raise ValueError(f"log {p} is not an {FORMAT} log")
    kd = by_topic["knowledge"][0]
    i = kd["intrinsics"]
    intr = None
    if i is not None:
        intr = Intrinsics(
            i["fx"], i["fy"], i["cx"], i["cy"], tuple(i["dist"]), i["width"], i["height"]
        )
    knowledge = Knowledge(
        part=_part(kd["part"], workdir),
        scan_points=_unarray(kd["scan_points"]),
        calibration_pairs=(
            _unarray(kd["calibration_pairs"][0]),
            _unarray(kd["calibration_pairs"][1]),
        ),
        cell=Cell.from_dict(kd["cell"], what=f"log {p} cell"),
        intrinsics=intr,
        rate_hz=float(kd["rate_hz"]),
        image_interval_s=float(kd["image_interval_s"]),
        seed=int(kd["seed"]),
        oracle={k: _unarray(v) for k, v in kd["oracle"].items()},
    )
    frames: dict[int, list[Frame]] = {}
    for c in by_topic["camera"]:
        img = unpng(c["data"])
        frames.setdefault(int(c["tick"]), []).append(
            Frame(float(c["t"]), img, tuple(c["origin_px"]), bool(c["inspection"]))
        )
    ticks = [
        Tick(int(d["index"]), float(d["t"]), _unarray(d["joints"]), frames.get(int(d["index"]), []))
        for d in by_topic["tick"]
    ]
    commands: dict[int, list[Command]] = {}
    for d in by_topic["command"]:
        commands.setdefault(int(d["after_tick"]), []).append(_command(d))
    truth = by_topic["truth"][0] if by_topic["truth"] else None
    return Log(knowledge, run["method"], run.get("max_images"), ticks, commands, truth)


@dataclass(frozen=True)
class Replay:
    """A method run again on a log: its run, whether it sent the logged commands, and where it
    first did not (the tick it answered; None when all matched)."""

    run: InspectionRun
    commands_match: bool
    first_mismatch: int | None
    ticks: int


def replay(path: str | Path, cell: Cell | None = None, method: str | None = None) -> Replay:
    """Run the logged method (or ``method``) again on the log alone, told the logged cell (or
    ``cell``), and compare its commands with the logged ones. The truth channel, if any, is
    given to the run's summary after the method has finished, as the recording run did."""
    with tempfile.TemporaryDirectory(prefix="iiir-replay-") as tmp:
        log = read_log(path, Path(tmp))
        k = log.knowledge
        if cell is not None:
            intr = cell.camera.intrinsics if cell.camera is not None else k.intrinsics
            k = replace(k, cell=replace(cell, robot=cell.robot or k.cell.robot), intrinsics=intr)
        inspector = Inspector(k, method or log.method, log.max_images)
        mismatch = None

        def compare(sent: list[Command], after: int) -> None:
            nonlocal mismatch
            logged = log.commands.get(after, [])
            same = len(sent) == len(logged) and all(
                same_command(a, b) for a, b in zip(sent, logged, strict=True)
            )
            if not same and mismatch is None:
                mismatch = after

        compare(inspector.begin(), -1)
        if inspector.ticks and not log.ticks:
            raise ValueError(f"log {path} is cut short: it holds no ticks of the inspection")
        for tick in log.ticks:
            compare(inspector.on_tick(tick), tick.index)
        run = inspector.result()
        if log.truth is not None:
            run.summary["twin"] = log.truth
        return Replay(run, mismatch is None, mismatch, len(log.ticks))


def drive_recorded(
    inspector: Inspector, link: CellLink, recorder: Recorder, progress: bool = False
) -> InspectionRun:
    """Run an inspector on a cell's link, recording everything (:func:`iiir.inspect.run.drive`
    through a :class:`RecordingLink`)."""
    from iiir.inspect.run import drive

    recorder.knowledge(inspector.knowledge, inspector.method, inspector.max_images)
    return drive(inspector, recorder.wrap(link), progress)
