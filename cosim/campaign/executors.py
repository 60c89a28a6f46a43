"""Executors: run many independent tasks (campaign runs) and yield results as they finish.

One interface, two implementations:

* :class:`LocalExecutor` - a process pool over this machine's cores (default: all of them);
* :class:`DaskExecutor` - a Dask distributed cluster at a scheduler address (``tcp://host:8786``)
  or an in-process ``distributed.LocalCluster``.  Dask is an optional extra
  (``pip install ".[dask]"`` in the checkout) imported only when used.

Tasks must be picklable top-level functions with picklable arguments; on a cluster every worker
needs the package installed and the FMU paths readable (a shared file system), or the FMUs shipped
to it (:meth:`DaskExecutor.ship`, :mod:`cosim.campaign.shipping`).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, TypeVar

__all__ = ["Executor", "LocalExecutor", "DaskExecutor", "ExecutorError", "make_executor",
           "default_workers"]

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")


class ExecutorError(RuntimeError):
    """The executor could not be created (Dask missing, scheduler unreachable, bad worker count)."""


def default_workers() -> int:
    """The cores this process may run on (respects CPU affinity and cgroup pinning)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class Executor(ABC):
    """Runs ``fn(item)`` for every item and yields the results in completion order."""

    name = "abstract"
    workers: int

    @abstractmethod
    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """Yields ``fn(item)`` as each finishes.  An exception raised by ``fn`` is re-raised here.

        At most a few tasks per worker are in flight at a time, so stopping the iteration (or
        Ctrl-C) leaves little work to cancel and lazily produced items are not all materialised.
        """

    @abstractmethod
    def close(self) -> None:
        """Cancels what has not started and releases the workers."""

    def drain(self) -> Iterator[Any]:
        """After an interrupted :meth:`map_unordered`: cancels the tasks that have not started and
        yields the results of those already running as they finish (failed ones are skipped)."""
        return iter(())

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> str:
        return f"{self.name} ({self.workers} worker{'s' if self.workers != 1 else ''})"


def _bounded(submit: Callable[[T], Any], items: Iterable[T], in_flight: int,
             wait_any: Callable[[set[Any]], tuple[set[Any], set[Any]]],
             result: Callable[[Any], R]) -> Iterator[R]:
    """Keeps ``in_flight`` tasks submitted, yields results as they complete."""
    it = iter(items)
    pending: set[Any] = set()
    exhausted = False
    while True:
        while not exhausted and len(pending) < in_flight:
            try:
                item = next(it)
            except StopIteration:
                exhausted = True
                break
            pending.add(submit(item))
        if not pending:
            return
        done, pending = wait_any(pending)
        for fut in done:
            yield result(fut)


def _worker_init(initializer: Callable[[], None] | None) -> None:
    # Ctrl-C in a terminal reaches the whole process group: only the parent handles it (it stops
    # submitting, lets the running tasks finish and keeps their results); a worker that got it
    # would die mid-task and break the pool. The worker was started with SIGINT blocked (see
    # _sigint_blocked): ignore it, then unblock, which discards a Ctrl-C that came during start-up.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    if initializer is not None:
        initializer()


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in this thread while worker processes may be started (the pool starts them
    in ``submit``): a child inherits the mask through fork and exec, so a Ctrl-C in its first second
    (importing site, numpy, fmpy) cannot kill it with a "Fatal Python error: init_import_site" and
    break the pool; this process gets the Ctrl-C as soon as the mask is restored."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


class LocalExecutor(Executor):
    """A process pool on this machine.

    Worker processes are started with ``spawn`` (no inherited threads, locks or loaded FMU
    libraries from the parent) and live as long as the executor, so each pays its start-up
    (importing numpy and fmpy, building the compiled loop once) only once.  Workers ignore SIGINT:
    Ctrl-C is the parent's to handle (see :meth:`drain`).
    """

    name = "local process pool"

    def __init__(self, workers: int | None = None, initializer: Callable[[], None] | None = None) -> None:
        if workers is not None and workers < 1:
            raise ExecutorError(f"--workers must be >= 1, got {workers}")
        self.workers = workers or default_workers()
        self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                         mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_worker_init, initargs=(initializer,))
        self._futures: set[Future] = set()

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        def submit(item: T) -> Future:
            with _sigint_blocked():
                fut = self._pool.submit(fn, item)
            self._futures.add(fut)
            return fut

        def wait_any(pending: set[Future]) -> tuple[set[Future], set[Future]]:
            done, rest = wait(pending, return_when=FIRST_COMPLETED)
            self._futures -= done
            return done, rest

        return _bounded(submit, items, 2 * self.workers, wait_any, lambda f: f.result())

    def drain(self) -> Iterator[Any]:
        running = {f for f in self._futures if not f.cancel()}
        self._futures.clear()
        for fut in wait(running).done:
            if not fut.cancelled() and fut.exception() is None:
                yield fut.result()

    def warm_up(self) -> None:
        """Starts every worker process now (for timing the work alone)."""
        with _sigint_blocked():
            futs = [self._pool.submit(os.getpid) for _ in range(2 * self.workers)]
        for fut in futs:
            fut.result()

    def close(self) -> None:
        for fut in self._futures:
            fut.cancel()
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """Tasks on a Dask distributed cluster.

    ``address``: a scheduler address, or a ``distributed.Client``/``LocalCluster`` object (tests).
    """

    name = "dask"

    def __init__(self, address: Any, timeout: float = 30.0) -> None:
        try:
            import distributed
        except ImportError as exc:
            raise ExecutorError("--scheduler needs Dask: in the checkout, .venv/bin/python -m pip install "
                                f"\".[dask]\" (dask[distributed]) ({exc})") from None
        self._distributed = distributed
        self._own_client = not isinstance(address, distributed.Client)
        try:
            self.client = distributed.Client(address, timeout=timeout) if self._own_client else address
        except (OSError, TimeoutError, ValueError) as exc:
            raise ExecutorError(f"cannot connect to the Dask scheduler at {address!r}: {exc}") from None
        info = self.client.scheduler_info()
        threads = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values())
        self.workers = max(1, threads)
        self._address = getattr(self.client.scheduler, "address", str(address))
        self._futures: set[Any] = set()

    def ship(self, paths: list[Any]) -> list[str]:
        """Sends the files to every worker (see :mod:`cosim.campaign.shipping`); returns the names
        tasks use for them."""
        from .worker_plugin import ship
        return ship(self.client, paths)

    def describe(self) -> str:
        return f"dask at {self._address} ({self.workers} worker thread{'s' if self.workers != 1 else ''})"

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        d = self._distributed

        def submit(item: T) -> Any:
            fut = self.client.submit(fn, item, pure=False)
            self._futures.add(fut)
            return fut

        def wait_any(pending: set[Any]) -> tuple[set[Any], set[Any]]:
            res = d.wait(list(pending), return_when="FIRST_COMPLETED")
            return set(res.done), set(res.not_done)

        def result(fut: Any) -> R:
            # forgotten only once its result is taken: a Ctrl-C between two results of one
            # batch leaves the rest to drain()
            self._futures.discard(fut)
            return fut.result()

        return _bounded(submit, items, 2 * self.workers, wait_any, result)

    def drain(self) -> Iterator[Any]:
        # Dask does not say which of the submitted tasks have started; at most two per worker
        # thread are submitted, so waiting for all of them costs about one run per thread.
        # A task whose worker died is rescheduled by the scheduler and arrives here as well.
        for fut in self._distributed.as_completed(list(self._futures)):
            self._futures.discard(fut)  # what is left is cancelled by close() (Ctrl-C again)
            if fut.status == "finished":
                yield fut.result()

    def close(self) -> None:
        if self._futures:
            self.client.cancel(list(self._futures))
            self._futures.clear()
        if self._own_client:
            self.client.close()


def make_executor(workers: int | None = None, scheduler: Any = None,
                  initializer: Callable[[], None] | None = None) -> Executor:
    """A :class:`DaskExecutor` if ``scheduler`` is given, else a :class:`LocalExecutor`."""
    if scheduler is not None:
        if workers is not None:
            log.warning("--workers is ignored with --scheduler: the cluster decides")
        return DaskExecutor(scheduler)
    return LocalExecutor(workers, initializer)
