"""Keep Open3D's own console messages off the command's output, and hand them back as warnings.

Open3D prints its warnings ("[Open3D WARNING] Too few correspondences ...")
through Python's ``sys.stdout`` (its Python module routes its logger there)
and, from some native paths, straight to the process's file descriptors,
where they would corrupt the JSON that a command prints. Inside
:func:`quiet_open3d` both ``sys.stdout``/``sys.stderr`` and the descriptors 1
and 2 point to a temporary sink; what was written there is returned, one
message a line, without colour codes, to be listed in a result's ``warnings``.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import re
import sys
import tempfile
import threading
from collections.abc import Iterator

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
try:  # C's stdio buffers (std::cout writes through them): flushed before the descriptors return
    _libc = ctypes.CDLL(None)
except OSError:  # pragma: no cover - no C library to flush
    _libc = None
_lock = threading.RLock()
_depth = 0
_session: list[str] | None = None


@contextlib.contextmanager
def collect_warnings() -> Iterator[list[str]]:
    """Gather every message :func:`quiet_open3d` captures while this is open (the command
    line lists them in its JSON under ``warnings``)."""
    global _session
    outer, _session = _session, []
    try:
        yield _session
    finally:
        _session = outer


@contextlib.contextmanager
def quiet_open3d() -> Iterator[list[str]]:
    """Capture what native code prints to stdout and stderr; yield the list it fills on exit.

    Nested uses share the outermost capture (the inner lists stay empty). The
    descriptors are process-wide, so the capture holds a lock for its length.
    """
    global _depth
    messages: list[str] = []
    with _lock:
        if _depth:
            _depth += 1
            try:
                yield messages
            finally:
                _depth -= 1
            return
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        if _libc is not None:
            _libc.fflush(None)
        saved = [os.dup(1), os.dup(2)]
        sink = tempfile.TemporaryFile(mode="w+b")
        text_sink = io.StringIO()
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            _depth = 1
            try:
                with contextlib.redirect_stdout(text_sink), contextlib.redirect_stderr(text_sink):
                    yield messages
            finally:
                _depth = 0
                for stream in (sys.stdout, sys.stderr):
                    with contextlib.suppress(Exception):
                        stream.flush()
                if _libc is not None:
                    _libc.fflush(None)
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
                sink.seek(0)
                text = sink.read().decode("utf-8", errors="replace") + "\n" + text_sink.getvalue()
                for line in _ANSI.sub("", text).splitlines():
                    line = line.strip()
                    if line and line not in messages:
                        messages.append(line)
                if _session is not None:
                    _session.extend(m for m in messages if m not in _session)
        finally:
            for fd in saved:
                os.close(fd)
            sink.close()
