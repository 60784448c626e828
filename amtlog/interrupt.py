"""Ctrl-C during a step that must not be cut in two (the renames that publish output)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def deferred() -> Iterator[None]:
    """Hold a Ctrl-C (SIGINT) that comes in the block until the block is done, then raise
    it as :class:`KeyboardInterrupt`.  Only for short steps: the user waits for them."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: got.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if got:
        raise KeyboardInterrupt
