"""One executor for every batch of runs: a local process pool, or Dask distributed (docs/sweeps.md).

:func:`run_tasks` calls a module-level function on every item and returns the
results in item order, with a rich progress bar (count, elapsed time, ETA).
Where it runs is one string, ``cluster``:

- ``None`` (default): ``workers`` spawned processes on this host (the compiled
  cost and the FMUs load once per process); ``workers <= 1`` runs in-process;
- ``local:K``: a Dask ``LocalCluster`` of K single-threaded worker processes
  whose scheduler and workers listen on 127.0.0.1 only;
- ``tcp://HOST:PORT``: the scheduler of an existing Dask cluster (started by
  hand, or by dask-jobqueue on SLURM; docs/sweeps.md).

An exception in a task ends the batch (callers that want a row per failure,
like :mod:`cosim.sweep`, catch inside the task). ``on_result(index, result)`` is
called in this process as each task finishes, so a caller can cache results
where it runs, whichever host computed them.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import re
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as local_as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack, contextmanager
from typing import Any, Callable, Iterator, Optional, Sequence

from dmpc.errors import InvalidInput, RunError

_LOCAL = re.compile(r"^local:([1-9][0-9]*)$")
_TCP = re.compile(r"^tcp://[^\s:/]+:[0-9]{1,5}$")


def check_cluster(cluster: Optional[str]) -> Optional[str]:
    """``cluster`` if it is ``None``, ``local:K`` or ``tcp://HOST:PORT``; else InvalidInput naming it."""
    if cluster is None or _LOCAL.match(cluster) or _TCP.match(cluster):
        return cluster
    raise InvalidInput(f"--cluster {cluster!r}: expected local:K (K worker processes on this host) "
                       "or tcp://HOST:PORT (a Dask scheduler)")


@contextmanager
def _dask_client(cluster: str) -> Iterator[Any]:
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - the extra is installed by `make install`
        raise InvalidInput(f"--cluster {cluster}: Dask is not installed (pip install 'dmpc-cosim[cluster]')") from None
    with ExitStack() as stack:
        local = _LOCAL.match(cluster)
        if local:
            address = stack.enter_context(LocalCluster(
                n_workers=int(local.group(1)), threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, worker_dashboard_address=None, silence_logs=logging.ERROR))
        else:
            address = cluster
        try:
            client = stack.enter_context(Client(address, timeout="20s"))
        except OSError as err:
            raise InvalidInput(f"--cluster {cluster}: cannot reach the Dask scheduler ({err})") from None
        yield client


def _futures(fn: Callable, items: Sequence, workers: int, cluster: Optional[str],
             stack: ExitStack) -> Iterator[tuple[int, Any]]:
    """(index, future) pairs as they finish; a future's ``result()`` returns or raises."""
    if cluster is not None:
        from distributed import as_completed

        client = stack.enter_context(_dask_client(cluster))
        futures = client.map(fn, list(items), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        return ((index[f.key], f) for f in as_completed(futures))
    pool = ProcessPoolExecutor(min(workers, len(items)), mp_context=mp.get_context("spawn"))
    stack.callback(pool.shutdown, wait=True, cancel_futures=True)  # a failure does not wait for the rest
    futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
    return ((futures[f], f) for f in local_as_completed(futures))


def _result(future: Any) -> Any:
    try:
        return future.result()
    except BrokenProcessPool as err:
        raise RunError(f"a worker process died (killed, or out of memory): {err}") from None


def _bar(title: str):
    import rich.progress as rp

    return rp.Progress(rp.TextColumn(f"[bold]{title}[/]"), rp.BarColumn(), rp.MofNCompleteColumn(),
                       rp.TimeElapsedColumn(), rp.TextColumn("ETA"), rp.TimeRemainingColumn())


def run_tasks(fn: Callable[[Any], Any], items: Sequence, *, workers: int = 2, cluster: Optional[str] = None,
              title: Optional[str] = "runs", on_result: Optional[Callable[[int, Any], None]] = None) -> list:
    """``[fn(item) for item in items]``, computed where ``cluster`` says (module docstring); a progress bar
    titled ``title`` (None: no bar)."""
    cluster = check_cluster(cluster)
    out: list = [None] * len(items)
    if not items:
        return out
    with ExitStack() as stack:
        bar = stack.enter_context(_bar(title)) if title is not None else None
        task = bar.add_task("", total=len(items)) if bar is not None else None
        if cluster is None and (workers <= 1 or len(items) == 1):
            done: Iterator[tuple[int, Any]] = ((i, fn(item)) for i, item in enumerate(items))
        else:
            done = ((i, _result(f)) for i, f in _futures(fn, items, workers, cluster, stack))
        for i, result in done:
            out[i] = result
            if on_result is not None:
                on_result(i, result)
            if bar is not None:
                bar.advance(task)
    return out
