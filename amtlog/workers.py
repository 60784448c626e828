"""Worker processes for jobs spread over the cores (files to estimate, figures to draw).

Ctrl-C goes to the main process only: the workers ignore SIGINT (a terminal sends it to the
whole process group; a worker that took it would print a traceback); the main process waits
on them in short steps (it sees Ctrl-C at once), and the pool, left by an exception, cancels
what is queued and ends its workers now instead of waiting for them to finish.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")

KILL_WAIT_S = 1.0  # a worker that has not stopped this long after SIGTERM is killed


def _init_worker() -> None:
    from amtlog.pywarnings import install

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    install()  # a worker prints library warnings as the CLI does: one amtlog line each


class _Pool(ProcessPoolExecutor):
    def _spawn_process(self) -> None:
        # the worker is started with SIGINT ignored, which it keeps through exec (a handler
        # would not be kept): a Ctrl-C during its start-up, before the initializer runs,
        # cannot print a traceback there.  A Ctrl-C in these milliseconds is not seen here.
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            super()._spawn_process()  # type: ignore[misc]
        finally:
            signal.signal(signal.SIGINT, previous)

    def processes(self) -> list[Any]:
        return list((getattr(self, "_processes", None) or {}).values())


def stop(pool: ProcessPoolExecutor) -> None:
    """Cancel what is queued and end the workers now (SIGTERM, then SIGKILL)."""
    procs = pool.processes() if isinstance(pool, _Pool) else []
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(KILL_WAIT_S)
        if p.is_alive():
            p.kill()
            p.join(KILL_WAIT_S)
    # the pool's manager thread ends once its workers are gone; waited for here, and taken
    # off the list the interpreter wakes at exit (a wake-up of its closed pipe there prints
    # an "Exception ignored" traceback)
    manager = getattr(pool, "_executor_manager_thread", None)
    if manager is not None:
        manager.join(KILL_WAIT_S)
        import concurrent.futures.process as cfp

        getattr(cfp, "_threads_wakeups", {}).pop(manager, None)


POLL_S = 0.1  # waits on workers are this long at most: Ctrl-C is seen between them


def wait_for(fut: Future[R]) -> R:
    """``fut.result()``, waited for in short steps: a wait without a timeout is not always
    woken by Ctrl-C (the signal may be taken by one of the many threads polars runs, and the
    main thread then sleeps on until a worker answers, seconds later)."""
    while True:
        try:
            return fut.result(timeout=POLL_S)
        except TimeoutError:
            continue


def in_order(pool: ProcessPoolExecutor, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
    """``pool.map(fn, items)``, each result waited for by :func:`wait_for`."""
    futures = [pool.submit(fn, it) for it in items]
    for fut in futures:
        yield wait_for(fut)


def as_done(futures: Iterable[Future[R]]) -> Iterator[Future[R]]:
    """``as_completed(futures)``, waited for in short steps (see :func:`wait_for`)."""
    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
        yield from done


@contextmanager
def spawn_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """A pool of ``workers`` spawned (not forked) processes, ended at once if the block is
    left by an exception (Ctrl-C: :class:`KeyboardInterrupt`)."""
    import multiprocessing

    # spawn, not fork: polars and the MCAP reader run threads, and a forked child of a
    # threaded process can deadlock on a lock some thread held at fork time
    pool = _Pool(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
    )
    try:
        yield pool
    except BaseException:
        stop(pool)
        raise
    pool.shutdown(wait=True)
