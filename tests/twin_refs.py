"""Whether an object reaches, through its attributes and containers, any object of the twin."""

from __future__ import annotations

import numpy as np


def twin_references(obj, limit: int = 100_000) -> list[str]:
    """The paths (``.a.b[2]``) from ``obj`` to objects whose class lives in ``iiir.twin``."""
    found, seen, stack = [], set(), [(obj, "")]
    while stack and len(seen) < limit:
        o, path = stack.pop()
        if id(o) in seen or isinstance(o, (str, bytes, int, float, bool, np.ndarray, type(None))):
            continue
        seen.add(id(o))
        module = type(o).__module__ or ""
        if module.startswith("iiir.twin"):
            found.append(path or "(itself)")
            continue
        if callable(o) and getattr(o, "__module__", "") and o.__module__.startswith("iiir.twin"):
            found.append(path)
            continue
        if isinstance(o, dict):
            stack += [(v, f"{path}[{k!r}]") for k, v in o.items()]
        elif isinstance(o, (list, tuple, set, frozenset)):
            stack += [(v, f"{path}[{i}]") for i, v in enumerate(o)]
        elif hasattr(o, "__dict__") and module.startswith("iiir"):
            stack += [(v, f"{path}.{k}") for k, v in vars(o).items()]
        elif hasattr(o, "__slots__") and module.startswith("iiir"):
            stack += [(getattr(o, k), f"{path}.{k}") for k in o.__slots__ if hasattr(o, k)]
    return found
