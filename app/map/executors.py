"""Where a map's chunks run: processes on this machine, or a Dask distributed cluster.

An executor has one method, ``run(fn, tasks)``, that yields ``(index, result)`` for every
task as it completes (any order), and ``close()``. The map's results do not depend on
which executor ran them, nor on the order.

* :class:`LocalExecutor` (``--executor local``, the default): a
  :class:`concurrent.futures.ProcessPoolExecutor` with one process per core
  (``spawn``ed, so it is safe from any parent, threads and numba included).
* :class:`DaskExecutor` (``--executor dask``): ``distributed.Client(address)`` for
  ``--scheduler ADDRESS``, or a ``LocalCluster`` of one single-threaded worker process per
  core when no address is given. Needs the optional extra: ``pip install -e .[cluster]``.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
from typing import Callable, Iterator, Sequence

from app.run import batch1dof
from controllers.errors import PsmcError

EXECUTORS = ("local", "dask")
CONNECT_TIMEOUT_S = 10


class ExecutorError(PsmcError, RuntimeError):
    """The executor cannot start (dask missing, scheduler unreachable): one line."""


class SerialExecutor:
    """Every task in this process, one after the other (tests, one-cell maps)."""

    name = "serial"

    def run(self, fn: Callable, tasks: Sequence) -> Iterator[tuple[int, object]]:
        for i, task in enumerate(tasks):
            yield i, fn(task)

    def close(self) -> None:
        pass


class LocalExecutor:
    """Processes on this machine (``workers`` = number of cores by default)."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self._pool = cf.ProcessPoolExecutor(
            max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init)

    def run(self, fn: Callable, tasks: Sequence) -> Iterator[tuple[int, object]]:
        futures = {self._pool.submit(fn, task): i for i, task in enumerate(tasks)}
        try:
            for fut in cf.as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _worker_init() -> None:
    """Load the compiled kernel once per worker (from numba's cache)."""
    try:
        batch1dof.warm_up(parallel=False)
    except Exception:  # noqa: BLE001 - the task itself will report a real problem
        pass


class DaskExecutor:
    """A Dask distributed cluster: the one at ``scheduler``, or a new LocalCluster."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int | None = None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError(
                "--executor dask needs dask.distributed: pip install -e '.[cluster]'"
            ) from None
        self._cluster = None
        try:
            if scheduler:
                self._client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
            else:
                n = max(1, int(workers or os.cpu_count() or 1))
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                             dashboard_address=None)
                self._client = Client(self._cluster)
        except OSError as exc:
            if self._cluster is not None:
                self._cluster.close()
            raise ExecutorError(f"cannot reach the Dask scheduler {scheduler!r}: {exc}") from None
        self.scheduler = scheduler or self._cluster.scheduler_address
        #: Worker processes now (a caller may cut its work in this many chunks).
        self.workers = max(1, len(self._client.scheduler_info().get("workers", {})))

    def run(self, fn: Callable, tasks: Sequence) -> Iterator[tuple[int, object]]:
        from distributed import as_completed

        futures = self._client.map(fn, list(tasks), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in as_completed(futures):
                yield index[fut.key], fut.result()
        finally:
            self._client.cancel(futures)

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(kind: str, scheduler: str | None = None, workers: int | None = None):
    """``"local"`` -> :class:`LocalExecutor`, ``"dask"`` -> :class:`DaskExecutor`,
    ``"serial"`` -> :class:`SerialExecutor`."""
    if kind == "local":
        if scheduler:
            raise ExecutorError("--scheduler is for --executor dask")
        return LocalExecutor(workers)
    if kind == "dask":
        return DaskExecutor(scheduler, workers)
    if kind == "serial":
        return SerialExecutor()
    raise ExecutorError(f"executor {kind!r} is not one of: {', '.join(EXECUTORS)}")


@contextlib.contextmanager
def executor_for(executor, scheduler: str | None = None,
                 workers: int | None = None) -> Iterator:
    """The executor a compute runs on: one made by name here (:func:`make_executor`) and
    closed at the end, or an executor object given by the caller, kept open."""
    if not isinstance(executor, str):
        yield executor
        return
    ex = make_executor(executor, scheduler, workers)
    try:
        yield ex
    finally:
        ex.close()


class Progress:
    """How far a compute is: a tqdm bar (``progress=True``; ``bar_args`` go to tqdm), or a
    callback ``progress(done, total)``, or nothing. A context manager: the bar closes at the
    end."""

    def __init__(self, progress, total: int, **bar_args) -> None:
        self.done, self.total = 0, total
        self._callback = progress if callable(progress) else None
        self._bar = None
        if progress is True:
            from tqdm import tqdm

            self._bar = tqdm(total=total, leave=False, **bar_args)

    def add(self, n: int) -> None:
        """``n`` more units done."""
        self.done += n
        if self._bar is not None:
            self._bar.update(n)
        elif self._callback is not None:
            self._callback(self.done, self.total)

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.close()
