"""A model's preparation kept on disk, so that a new process does not work it out again.

What the first registration against a model works out from the model alone
(its distance grid, views, symmetries, stable poses and near-symmetric
turns) is paid again by every ``iiir register`` call, each a
new process: without this file, about 0.4 s of the real bunny's first
registration (0.78 against 0.36 s) and 0.15 s of a library part's (0.46
against 0.30 s, the median of the 6 from a depth scan;
``benchmarks/bench_first_registration.py`` measures it against the reference). It is kept in
:func:`iiir.config.model_cache_dir` (``IIIR_CACHE_DIR``), one file per
model, named by digests of

- the model's content: samples, normals, mesh, and a library part's mesh and
  rest (what its stable poses come from);
- iiir's source and the versions of numpy, SciPy and Open3D, which compute
  it.

A model, a line of code or a library that changes thus reads another file,
and the files of other code are removed when one is written.
A kept entry is the very object that working it out gives, so a registration
comes out the same to the last bit with or without the file (the tests check
it). A file that cannot be read is worked out afresh and written again; a
folder that cannot be written keeps nothing. The files are Python pickles:
read only what this package wrote in the user's own cache.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
import re
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
import scipy

from iiir.config import model_cache_dir
from iiir.registration.model import Model

#: Bumped when the file's layout changes.
FORMAT = b"iiir model preparation 1"
#: The entries of a model's cache that are kept (by name; a tuple key's first item): each
#: is worked out from the model alone, and costs more than reading it.
KEPT = frozenset({"grid", "near_twins", "stable_poses", "symmetries", "views"})
#: At most this many entries of one name are kept (a grid or views for each voxel the scans
#: gave): a model's file stays a few MB (the bunny's 4.7 MB with one voxel) and is written
#: again a few times at most. Entries drawn per registration seed (the views' and the belt
#: sweep's random samples, 3 to 8 ms each) are not kept: a study of many seeds would add
#: one to the file with each scan.
MAX_KEPT = 3
#: A file this module writes: the code's digest (16 hex digits), then the model's.
_NAME = re.compile(r"[0-9a-f]{16}-[0-9a-f]{64}\.pkl")
#: Where the model's cache says which file it was read from (and what that file held).
_DISK = "prepared on disk"


def _name(key: Any) -> str:
    return key if isinstance(key, str) else key[0]


def _kept(key: Any) -> bool:
    return _name(key) in KEPT


@functools.cache
def _code_digest() -> bytes:
    """A digest of iiir's source and of the libraries that compute a preparation."""
    h = hashlib.sha256(FORMAT)
    root = Path(__file__).resolve().parent.parent
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    for module in (np, scipy, o3d):
        h.update(f"{module.__name__} {module.__version__}".encode())
    return h.digest()


def model_digest(model: Model) -> str:
    """A digest of the model's content (its file's name follows the code's digest)."""
    h = hashlib.sha256()
    arrays = [model.points, model.normals, *(model.mesh or ())]
    if model.part is not None:
        arrays += [model.part.vertices, model.part.triangles]
        h.update(f"rest {model.part.rest!r}".encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str} {a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _read(path: Path) -> dict:
    """The entries a file holds; none when it is missing or cannot be read."""
    try:
        with open(path, "rb") as f:
            entries = pickle.load(f)
    except Exception:  # noqa: BLE001 - a file missing or unreadable is worked out afresh
        return {}
    return entries if isinstance(entries, dict) else {}


def attach(model: Model) -> None:
    """Fill the model's cache from its file, once per model object (nothing when
    ``IIIR_CACHE_DIR`` is ``off``). Entries already worked out in this process stay."""
    c = model.cache()
    if _DISK in c:
        return
    folder = model_cache_dir()
    if folder is None:
        c[_DISK] = None
        return
    path = folder / f"{_code_digest().hex()[:16]}-{model_digest(model)}.pkl"
    for key, value in _read(path).items():
        c.setdefault(key, value)
    c[_DISK] = (path, frozenset(k for k in c if _kept(k)))


def store(model: Model) -> None:
    """Write the model's file again when this process has worked out entries it lacked: the
    file's entries and these (``MAX_KEPT`` of a name at most), written to a temporary file
    that then replaces it (another process reads the old file or the new one, never half of
    one)."""
    c = model.cache()
    disk = c.get(_DISK)
    if not disk:
        return
    path, known = disk
    kept = frozenset(k for k in c if _kept(k))
    if kept <= known:
        return
    c[_DISK] = (path, kept)
    entries = _read(path)  # with what another process added
    count = Counter(_name(k) for k in entries)
    added = False
    for k in sorted(kept - entries.keys(), key=repr):
        if count[_name(k)] < MAX_KEPT:
            entries[k] = c[k]
            count[_name(k)] += 1
            added = True
    if not added:
        return
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(
            dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp", delete=False
        ) as f:
            tmp = f.name
            pickle.dump(entries, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
        # files another version of the code wrote: this one can never read them
        for old in path.parent.glob("*.pkl"):
            if _NAME.fullmatch(old.name) and not old.name.startswith(path.name[:17]):
                old.unlink(missing_ok=True)
    except OSError:  # a folder that cannot be written keeps nothing
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
