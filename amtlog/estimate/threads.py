"""A recording's start-ups estimated on several threads, the results in the windows' order.

The C kernel (amtlog/_jointfit.c) releases the GIL while it fits, so two start-ups' fits run on
two cores at once; the Python between them still takes turns.  Each start-up is estimated
alone, by the same code as on one thread, so the results are the same bits in the same order
(tests/test_threads.py).  At most :data:`AHEAD` windows per thread are read ahead of the
result being waited for: memory stays bounded however long the recording is.

Threads, not processes: a spawned process pays the imports (0.4-0.6 s here) and a window's
pickling, and a forked one is unsafe after polars has run its threads (docs/performance.md,
"CSV against read_csv").  With the numpy kernel, which holds the GIL, one thread is used.
"""

from __future__ import annotations

import queue
import threading
from collections import deque
from collections.abc import Callable, Generator, Iterable
from concurrent.futures import Future
from typing import TypeVar

from amtlog.estimate import kernels

T = TypeVar("T")
R = TypeVar("R")

AHEAD = 2  # windows in flight per thread beyond the one being waited for


def useful_threads(wanted: int) -> int:
    """The threads worth running for ``wanted``: 1 with the numpy kernel (it holds the GIL)."""
    return max(1, wanted) if kernels.C_MODULE is not None else 1


def in_order(
    fn: Callable[[T], R], items: Iterable[T], threads: int
) -> Generator[tuple[T, R], None, None]:
    """``(item, fn(item))`` for each item, in order, ``fn`` run on ``threads`` threads (here,
    in the caller's thread, for 1).  An exception of ``fn`` is raised where its item's result
    would have come; stopping early (break, an exception, Ctrl-C) leaves no thread running
    beyond the call each is in."""
    if threads <= 1:
        for it in items:
            yield it, fn(it)
        return
    jobs: queue.SimpleQueue[tuple[Future[R], T] | None] = queue.SimpleQueue()
    workers = [
        threading.Thread(target=_work, args=(fn, jobs), name=f"amtlog-startup-{k}", daemon=True)
        for k in range(threads)
    ]
    for w in workers:
        w.start()
    pending: deque[tuple[T, Future[R]]] = deque()
    source = iter(items)
    try:
        for it in source:
            fut: Future[R] = Future()
            jobs.put((fut, it))
            pending.append((it, fut))
            if len(pending) > threads * (AHEAD + 1):
                done, fut0 = pending.popleft()
                yield done, _result(fut0)
        while pending:
            done, fut0 = pending.popleft()
            yield done, _result(fut0)
    finally:
        for _, f in pending:
            f.cancel()  # a job not started is skipped
        for _ in workers:
            jobs.put(None)
        for w in workers:
            w.join()


def _work(fn: Callable[[T], R], jobs: queue.SimpleQueue[tuple[Future[R], T] | None]) -> None:
    """A worker thread: jobs until the None that ends them, then its C scratch given back."""
    try:
        while (job := jobs.get()) is not None:
            fut, it = job
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn(it))
            except BaseException as exc:  # raised in the caller, in the item's place
                fut.set_exception(exc)
    finally:
        if kernels.C_MODULE is not None:
            kernels.C_MODULE.release_scratch()


POLL_S = 0.1


def _result(fut: Future[R]) -> R:
    """``fut.result()`` waited for in short steps: Ctrl-C is seen between them."""
    while True:
        try:
            return fut.result(timeout=POLL_S)
        except TimeoutError:
            continue
