"""MCAP logs of JSON messages: the writer and reader the systems' record and replay share.

Every channel is JSON-encoded (Foxglove reads them); arrays travel bit-exact as base64 of
their bytes, images as lossless PNG (``foxglove.CompressedImage``). A log is written beside
its target and renamed onto it when complete, so a failed run leaves no half a log.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import Writer

COMPRESSED_IMAGE_SCHEMA = {
    "type": "object",
    "title": "foxglove.CompressedImage",
    "properties": {
        "timestamp": {"type": "object"},
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}


def array(a) -> dict[str, Any]:
    """An array as JSON, bit-exact."""
    a = np.ascontiguousarray(a)
    return {"dtype": str(a.dtype), "shape": list(a.shape), "b64": base64.b64encode(a).decode()}


def unarray(d) -> np.ndarray:
    raw = base64.b64decode(d["b64"])
    return np.frombuffer(raw, dtype=np.dtype(d["dtype"])).reshape(d["shape"]).copy()


def png(image: np.ndarray) -> str:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise OSError("an image could not be encoded")
    return base64.b64encode(data.tobytes()).decode()


def unpng(text: str) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(base64.b64decode(text), np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError("an image of the log cannot be decoded")
    return img


def ns(t: float) -> int:
    return max(int(round(t * 1e9)), 0)


class JsonLog:
    """An MCAP file being written: channels ``/iiir/<topic>``, JSON messages in order."""

    def __init__(self, path: str | Path, topics: tuple[str, ...], images: tuple[str, ...] = ()):
        self.path = Path(path)
        if self.path.suffix.lower() != ".mcap":
            raise ValueError(f"a log is an .mcap file, got {self.path}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.part")
        self._file = open(self._tmp, "wb")  # noqa: SIM115 (closed in close())
        self._w = Writer(self._file)
        self._w.start(profile="", library="iiir")
        plain = self._w.register_schema("iiir.json", "jsonschema", b"{}")
        image = self._w.register_schema(
            "foxglove.CompressedImage", "jsonschema", json.dumps(COMPRESSED_IMAGE_SCHEMA).encode()
        )
        self._ch = {
            t: self._w.register_channel(f"/iiir/{t}", "json", image if t in images else plain)
            for t in topics
        }
        self._seq, self._t = 0, 0.0

    def put(self, topic: str, data: dict[str, Any], t: float | None = None) -> None:
        if t is not None:
            self._t = max(self._t, float(t))
        self._seq += 1
        stamp = ns(self._t)
        self._w.add_message(self._ch[topic], stamp, json.dumps(data).encode(), stamp, self._seq)

    def close(self, keep: bool = True) -> None:
        """Finish the log and put it in place (``keep``), or throw it away."""
        try:
            self._w.finish()
        finally:
            self._file.close()
        if keep:
            self._tmp.replace(self.path)
        else:
            self._tmp.unlink(missing_ok=True)


def read_topics(path: str | Path, what: str = "log") -> dict[str, list[dict[str, Any]]]:
    """Every JSON message of an MCAP file by topic (``/iiir/`` dropped), in order;
    ``ValueError`` for a file that is missing, not MCAP, or cut short."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{what} not found: {p}")
    out: dict[str, list[dict[str, Any]]] = {}
    try:
        with open(p, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
                topic = channel.topic.removeprefix("/iiir/")
                out.setdefault(topic, []).append(json.loads(message.data))
    except (McapError, json.JSONDecodeError, EOFError, OSError, ValueError) as exc:
        raise ValueError(
            f"{what} {p} is not a readable MCAP log, or is cut short ({exc})"
        ) from None
    return out


def log_format(path: str | Path) -> str | None:
    """The format its run message names (None when it names none)."""
    run = read_topics(path).get("run", [])
    return run[0].get("format") if run else None
