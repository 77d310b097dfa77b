"""Plain-file input and output: JSON, CSV, atomic writes, and validated file formats.

Every writer goes through :func:`atomic_write`, so an interrupted or failed
run never leaves a half-written file behind: data goes to a temporary file in
the same folder, which is renamed over the target only when complete.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    For writers that want a file name (Open3D, OpenCV). The temporary file
    keeps ``path``'s extension (or ``suffix``) so format detection still works.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.stem}.", suffix=suffix or target.suffix, dir=target.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def atomic_write(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write text or bytes to ``path`` atomically and return the path."""
    with atomic_path(path) as tmp:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data, encoding="utf-8")
    return Path(path)


def to_jsonable(obj: Any) -> Any:
    """Convert numpy arrays and scalars (nested) to plain Python for ``json``."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        value = float(obj)
        return value if np.isfinite(value) else None
    return obj


_NUMBER_LIST = re.compile(r"\[[-+0-9.eE,\s]*(?:null[-+0-9.eE,\s]*)*\]")


def dumps_json(obj: Any) -> str:
    """JSON text of ``obj`` (numpy-aware), indented, lists of numbers on one line each."""
    text = json.dumps(to_jsonable(obj), indent=2)
    text = _NUMBER_LIST.sub(
        lambda m: re.sub(r"\s+", " ", m.group(0)).replace("[ ", "[").replace(" ]", "]"), text
    )
    return text + "\n"


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as JSON atomically."""
    return atomic_write(path, dumps_json(obj))


def read_json(path: str | os.PathLike, what: str = "JSON file") -> Any:
    """Read a JSON file, raising ``ValueError`` with a one-line reason on failure."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{what} not found: {p}")
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{what} {p} is not valid JSON ({exc})") from None


def read_numeric_csv(
    path: str | os.PathLike, columns: Sequence[str], what: str = "CSV file"
) -> np.ndarray:
    """Read the named columns of a CSV file with a header into a float64 (N, len(columns)) array.

    Raises ``ValueError`` naming the problem: missing file, missing or
    misspelt column, non-numeric, NaN or infinite value (with its row).
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{what} not found: {p}")
    with p.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        header = [h.strip() for h in (reader.fieldnames or [])]
        if not header:
            raise ValueError(f"{what} {p} is empty (no header)")
        reader.fieldnames = header
        missing = [c for c in columns if c not in header]
        if missing:
            raise ValueError(
                f"{what} {p} lacks column(s) {', '.join(missing)}; header is {','.join(header)}"
            )
        rows = []
        for line_no, row in enumerate(reader, start=2):
            values = []
            for c in columns:
                text = (row.get(c) or "").strip()
                try:
                    v = float(text)
                except ValueError:
                    raise ValueError(
                        f"{what} {p} line {line_no}: column {c} is not a number ({text!r})"
                    ) from None
                if not np.isfinite(v):
                    raise ValueError(f"{what} {p} line {line_no}: column {c} is {text}")
                values.append(v)
            rows.append(values)
    return np.array(rows, dtype=float).reshape(-1, len(columns))


def write_numeric_csv(
    path: str | os.PathLike, columns: Sequence[str], data: np.ndarray, fmt: str = "%.6f"
) -> Path:
    """Write a float array with a header as CSV, atomically."""
    lines = [",".join(columns)]
    lines += [",".join(fmt % v for v in row) for row in np.asarray(data, float)]
    return atomic_write(path, "\n".join(lines) + "\n")


def _finite(v):
    if not np.all(np.isfinite(v)):
        raise ValueError("must be finite")
    return v


#: Field types of the validated files: three finite numbers; a finite positive number; a
#: 4 x 4 matrix of finite numbers.
Vec3 = Annotated[tuple[float, float, float], AfterValidator(_finite)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Matrix4 = Annotated[
    tuple[
        tuple[float, float, float, float],
        tuple[float, float, float, float],
        tuple[float, float, float, float],
        tuple[float, float, float, float],
    ],
    AfterValidator(_finite),
]


class FileModel(BaseModel):
    """The base of every validated file format (``cell.json``, ``part.json``, ``PLANT.yaml``):
    unknown fields are refused, values are checked where the file is read."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


def validated(model: type[FileModel], data: Any, what: str) -> Any:
    """``data`` checked against a file format; ``ValueError`` naming the first bad field."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ""
        for x in err["loc"]:
            if isinstance(x, int):
                where += f"[{x}]"
            elif str(x).isidentifier():  # a field (not a union member's or validator's tag)
                where += f".{x}" if where else str(x)
        kind = err["type"]
        if kind == "extra_forbidden":
            text = f"unknown field {where}"
        elif kind == "missing":
            text = f"missing field {where}"
        else:
            msg = err["msg"].removeprefix("Value error, ")
            text = f"{where}: {msg}" if where else msg
        raise ValueError(f"{what}: {text}") from None
