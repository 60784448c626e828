"""Memory freed by Python handed back to the system, between the stages of a long run.

glibc keeps what a process frees in its heaps (one per thread that allocated: the MCAP
reader's worker threads have theirs), so after a day's recording is read its blocks' memory
stays counted in the process's RSS, and a memory cap (a cgroup) counts it too: ``fit-clutch``
on 24 h held about 300 MiB of freed heap when its fit began.  :func:`give_back` asks glibc to
return the free pages of every heap (``malloc_trim(0)``); elsewhere it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from collections.abc import Callable


@functools.cache
def _trim() -> Callable[[int], int] | None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
        fn: Callable[[int], int] = libc.malloc_trim
    except (OSError, AttributeError):
        return None  # not glibc (macOS, musl, Windows)
    return fn


def give_back() -> None:
    """Return the freed memory of the process's heaps to the system (glibc only)."""
    fn = _trim()
    if fn is not None:
        fn(0)
