"""Where the runs of ``telerehab sweep`` and ``telerehab reproduce`` execute: one factory
for the choice, each pool a ``concurrent.futures.Executor`` whose ``map`` yields the
results in the order of its inputs.

* ``local`` (default): a ``ProcessPoolExecutor`` of ``jobs`` processes on this host.
* ``dask``: the workers of a Dask distributed scheduler. With ``scheduler`` (an address
  such as ``tcp://10.0.0.5:8786``) an existing cluster, whose workers must have the same
  telerehab install (they import the task functions by name); without one a
  ``distributed.LocalCluster`` of ``jobs`` worker processes, one thread each, started and
  closed here (the tests use it; on two cores it gives nothing over ``local``).

A run's result depends only on its task (the scenario, its overrides and their seeds),
never on the process that runs it, so every pool gives the same rows in the same order
(tests/unit/test_pools.py). docs/design.md "Pools" says why Dask and not Ray.
"""
from __future__ import annotations

import logging
import signal
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator, Optional

__all__ = ["POOLS", "CONNECT_TIMEOUT_S", "PoolError", "Pool", "open_pool"]

POOLS = ("local", "dask")
CONNECT_TIMEOUT_S = 10.0     # how long to wait for a --scheduler to answer


class PoolError(RuntimeError):
    """The pool cannot be had: an unknown name, no Dask installed, no scheduler at the
    address (message is one line)."""


@dataclass
class Pool:
    """An open pool: the executor and a one-line description of it (for reports)."""

    executor: Executor
    kind: str
    workers: int
    description: str


@contextmanager
def open_pool(kind: str = "local", jobs: int = 1, scheduler: Optional[str] = None,
              connect_timeout_s: Optional[float] = None) -> Iterator[Pool]:
    """The pool ``kind`` (see POOLS), open for the ``with`` block. ``scheduler`` implies
    ``dask``; ``jobs`` is the number of local processes (ignored with ``scheduler``)."""
    if scheduler and kind == "local":
        kind = "dask"
    if kind not in POOLS:
        raise PoolError(f"unknown pool '{kind}' (use {' or '.join(POOLS)})")
    jobs = max(1, int(jobs))
    if kind == "local":
        pool = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_signals)
        try:
            yield Pool(pool, "local", jobs, f"local process pool, {jobs} processes")
        except BaseException:       # (Ctrl-C, SIGTERM, a failed row): the workers stop now
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        return
    timeout = CONNECT_TIMEOUT_S if connect_timeout_s is None else connect_timeout_s
    with _dask_client(jobs, scheduler, timeout) as (client, description):
        workers = len(client.nthreads())
        yield Pool(client.get_executor(pure=False), "dask", workers,
                   f"{description}, {workers} worker{'s' if workers != 1 else ''}")


def _worker_signals() -> None:
    """A local pool worker leaves signals to the command: Ctrl-C (the terminal's process
    group) is the command's to handle, and it stops the workers with SIGTERM, which ends
    one at once, without a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextmanager
def _dask_client(jobs: int, scheduler: Optional[str], timeout_s: float):
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - pinned in requirements.lock
        raise PoolError(f"the dask pool needs dask[distributed] ({exc})") from None
    if scheduler:
        try:
            client = Client(scheduler, timeout=timeout_s)
        except (OSError, TimeoutError, ValueError) as exc:
            first = (str(exc).splitlines() or [type(exc).__name__])[0]
            raise PoolError(f"no Dask scheduler at {scheduler}: {first}") from None
        with client:
            yield client, f"Dask scheduler {scheduler}"
        return
    with LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        client.wait_for_workers(jobs, timeout=60)
        yield client, "Dask LocalCluster"
