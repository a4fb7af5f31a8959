"""Sending a sweep's points to be run: in this process (``sequential``) or on a dask cluster
(a local one of single-threaded processes, or a running scheduler), never more points at once
than the cluster has threads; each finished point is passed to ``on_record``."""

from __future__ import annotations

import math
import os
import time

from ..errors import SceneError
from .point import error_record

__all__ = ["NEEDS", "require_table_libraries", "connect", "dispatch_local", "dispatch_dask"]

#: The message when the ``distributed`` extra is missing.
NEEDS = "stickslip sweep needs dask.distributed, pandas and pyarrow: pip install 'stickslip[distributed]'"


def require_table_libraries() -> None:
    """Refuse a sweep when pandas or pyarrow (the table's) cannot be imported."""
    import importlib

    try:
        for name in ("pandas", "pyarrow"):
            importlib.import_module(name)
    except ImportError:
        raise SceneError(NEEDS) from None


def connect(scheduler: str | None, workers: int | None, timeout: float):
    """A dask Client (and the LocalCluster it owns, or None)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SceneError(NEEDS) from None
    if scheduler in (None, "local"):
        n = workers or os.cpu_count() or 1
        # one single-threaded process per core: a point runs on one thread (numbers do not
        # depend on it) and the numba kernels compile once per process
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
        return Client(cluster), cluster
    try:
        client = Client(scheduler, timeout=timeout)
    except ValueError as exc:
        raise SceneError(
            f"--scheduler {scheduler!r}: not an address ({_first_line(exc)}): "
            "allowed are tcp://HOST:PORT (or another dask address), local and "
            "sequential",
            "scheduler",
        ) from None
    except (OSError, TimeoutError) as exc:
        raise SceneError(
            f"--scheduler {scheduler!r}: cannot reach the scheduler within "
            f"{timeout:g} s ({_first_line(exc)})",
            "scheduler",
        ) from None
    try:
        _check_workers(client, scheduler)
    except BaseException:
        client.close()
        raise
    return client, None


def _first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type without one)."""
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _stickslip_version() -> str:
    """The version of stickslip a worker imports (run there by ``client.run``)."""
    from .. import __version__

    return __version__


def _check_workers(client, scheduler: str) -> None:
    """Refuse workers that cannot import stickslip or run another version of it."""
    from .. import __version__

    try:
        versions = client.run(_stickslip_version)
    except Exception as exc:
        raise SceneError(
            f"--scheduler {scheduler!r}: a worker cannot run stickslip "
            f"({type(exc).__name__}: {_first_line(exc)}); "
            "install stickslip[distributed] on every worker",
            "scheduler",
        ) from None
    other = {w: v for w, v in versions.items() if v != __version__}
    if other:
        w, v = next(iter(other.items()))
        raise SceneError(
            f"--scheduler {scheduler!r}: worker {w} runs stickslip {v}, this is "
            f"{__version__}: install the same version on every worker",
            "scheduler",
        )


def dispatch_local(todo, plan, task, on_record):
    """Run the points ``todo`` here, in index order."""
    for index in todo:
        payload = plan.payload(index)
        try:
            record = task(payload)
        except Exception as exc:
            record = error_record(payload, exc)
        on_record(record)


def dispatch_dask(todo, plan, task, on_record, client):
    """Submit the points, never more at once than the cluster has threads, and record each.

    A worker then holds only the point it runs, so a worker that dies (a point that kills it,
    memory) takes no other point's retry budget (the scheduler's allowed-failures) with it.
    """
    from distributed import as_completed

    pending = iter(todo)
    running: dict = {}
    done = as_completed()
    token = f"{time.time_ns():x}"
    threads = {"count": 1, "asked": -math.inf}

    def top_up() -> None:
        now = time.monotonic()
        if now - threads["asked"] > 1.0:  # workers may join or leave; a round trip, so 1/s
            threads.update(count=max(1, sum(client.nthreads().values())), asked=now)
        while len(running) < threads["count"]:
            index = next(pending, None)
            if index is None:
                return
            # pure=False: every submission runs; the key names the point on the dashboard
            fut = client.submit(
                task, plan.payload(index), key=f"stickslip-point-{index}-{token}", pure=False
            )
            running[fut] = index
            done.add(fut)

    try:
        top_up()
        for fut in done:
            index = running.pop(fut)
            top_up()  # before writing this one: no worker waits for the client's disk
            try:
                record = fut.result()
            except Exception as exc:  # raised outside run_point, or the task's worker died
                # more often than the scheduler's allowed-failures (KilledWorker)
                record = error_record(plan.payload(index), exc, where="scheduler")
            fut.release()
            on_record(record)
    finally:
        for fut in running:
            fut.cancel()
