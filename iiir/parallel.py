"""Studies at scale on Dask: one task per seed (or per scan), results in input order.

Every Monte Carlo study of the package (the labelled registration study, the Table 2 runs,
the error budget, the calibration, window, normal and pick trials) hands its independent
trials to :func:`map_tasks`. Each trial is a pure function of its arguments and its own
seed, so the results are those of a serial run whatever the worker that ran it, and they
come back in the order of the inputs.

Where the trials run is chosen by ``IIIR_SCHEDULER``:

- unset or ``local`` (default): a ``dask.distributed.LocalCluster`` sized to the machine
  (one single-threaded worker process per core), started at the first study and reused;
- ``tcp://HOST:PORT`` (or any Dask scheduler address): an existing Dask cluster, so a
  study of thousands of placements runs on many machines with no change;
- ``serial``: in this process, one after the other (no Dask).

A progress bar (tqdm) counts the finished trials. The workers are Dask's nanny-spawned
processes, which run their numerical libraries on one thread each.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from tqdm.auto import tqdm

SCHEDULER_ENV = "IIIR_SCHEDULER"

_client = None
_atexit_registered = False


def scheduler() -> str:
    """The scheduler the studies use: ``local``, ``serial`` or a Dask scheduler address."""
    value = os.environ.get(SCHEDULER_ENV, "").strip() or "local"
    if value not in ("local", "serial") and "://" not in value:
        raise ValueError(
            f"{SCHEDULER_ENV} must be 'local', 'serial' or a Dask scheduler address such as "
            f"tcp://HOST:PORT, got {value!r}"
        )
    return value


def local_cluster():
    """A ``LocalCluster`` sized to the machine: one single-threaded worker process per core,
    on 127.0.0.1, no dashboard."""
    from dask.distributed import LocalCluster

    return LocalCluster(
        n_workers=max(1, os.cpu_count() or 1),
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )


@contextlib.contextmanager
def shared_cluster() -> Iterator[str]:
    """One local cluster for every process started inside the block (the main job's notebook
    kernels), through ``IIIR_SCHEDULER``: each kernel's studies then skip starting a cluster
    of their own. Where ``IIIR_SCHEDULER`` already names a cluster, or ``serial``, nothing
    changes. Yields the scheduler in use."""
    if scheduler() != "local":
        yield scheduler()
        return
    before = os.environ.get(SCHEDULER_ENV)
    with local_cluster() as cluster:
        os.environ[SCHEDULER_ENV] = cluster.scheduler_address
        try:
            yield cluster.scheduler_address
        finally:
            if before is None:
                os.environ.pop(SCHEDULER_ENV, None)
            else:
                os.environ[SCHEDULER_ENV] = before


def client():
    """The Dask client of this process's studies (started on first use, then reused)."""
    global _client, _atexit_registered
    if _client is not None and _client.status == "running":
        return _client
    from dask.distributed import Client

    where = scheduler()
    if where == "local":
        _client = Client(local_cluster())
    else:
        _client = Client(where, timeout=30)
    if not _atexit_registered:
        atexit.register(close)
        _atexit_registered = True
    return _client


def close() -> None:
    """Stop this process's local cluster (a remote one is only disconnected from)."""
    global _client
    if _client is None:
        return
    cluster = getattr(_client, "cluster", None)
    try:
        _client.close()
        if cluster is not None:
            cluster.close()
    finally:
        _client = None


def map_tasks(
    fn: Callable[..., Any],
    tasks: Iterable[Sequence[Any]],
    desc: str | None = None,
    progress: bool = True,
) -> list[Any]:
    """``[fn(*task) for task in tasks]``, the tasks run as independent Dask tasks.

    ``fn`` must be a module-level function and its arguments picklable. With one task, or
    with ``IIIR_SCHEDULER=serial``, everything runs here. Results are in the order of
    ``tasks``; an exception in a task is raised here.
    """
    tasks = [tuple(t) for t in tasks]
    show = progress and len(tasks) > 1
    if len(tasks) <= 1 or scheduler() == "serial":
        return [fn(*t) for t in tqdm(tasks, desc=desc, disable=not show, leave=False)]
    from dask.distributed import as_completed

    c = client()
    futures = [c.submit(fn, *t, pure=False) for t in tasks]
    bar = tqdm(total=len(futures), desc=desc, disable=not show, leave=False)
    try:
        for _ in as_completed(futures):
            bar.update()
    finally:
        bar.close()
    return c.gather(futures)
