"""Warnings from numpy, polars and Python itself, as amtlog warnings (issue 17, item 6).

A library warning printed raw (``/path/numpy/lib/_function_base_impl.py:1234:
RuntimeWarning: invalid value encountered in divide`` and the source line under it) is two
lines that name no input and no amtlog code.  :func:`install` (called by the CLI, and in
every worker process) prints each one instead as one line::

    amtlog: warning: run.mcap: RuntimeWarning: invalid value encountered in divide (amtlog/x.py:4)

naming the input being read when it was raised (:func:`reading`) and the amtlog line that
called the library, once per distinct message.  Warnings that are harmless by design are
silenced in :data:`SILENCED` with the reason.
"""

from __future__ import annotations

import contextvars
import os
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from typing import Any, TextIO

# (message regex, category, why it is harmless)
SILENCED: tuple[tuple[str, type[Warning], str], ...] = (
    # matplotlib's Agg backend has no window to show: amtlog only saves figures
    (".*non-interactive.*", UserWarning, "plots are saved, never shown"),
    # the garbage collector's note on a file some code left open: nothing about the input,
    # and printed whenever collection happens to run (Python ignores it by default too)
    ("", ResourceWarning, "unclosed files are the program's, not the input's"),
)
# shown once each: what numpy and polars say about the data (RankWarning is a
# RuntimeWarning); the others keep the filters Python (or a test runner) has set
SHOWN: tuple[type[Warning], ...] = (RuntimeWarning, UserWarning)

_current: contextvars.ContextVar[str | None] = contextvars.ContextVar("amtlog_input", default=None)
# the same for threads that are not the reader's own: polars warns from its Rust threads
# (filename "sys", line 1), where the reader's context is not seen
_process_input: str | None = None
_seen: set[tuple[str | None, str, str]] = set()
_PACKAGE = os.path.dirname(os.path.abspath(__file__))


@contextmanager
def reading(path: str) -> Iterator[None]:
    """Warnings raised inside name ``path`` (the input being read or estimated)."""
    global _process_input
    token = _current.set(path)
    before, _process_input = _process_input, path
    try:
        yield
    finally:
        _current.reset(token)
        _process_input = before


def now_reading(path: str | None) -> None:
    """Warnings from now on name ``path`` (a loop over inputs sets it for each; None: none)."""
    global _process_input
    _current.set(path)
    _process_input = path


def _input() -> str | None:
    """The input being read: this thread's, else the process's (a library's own thread)."""
    path = _current.get()
    return path if path is not None else _process_input


def _where(filename: str, lineno: int) -> str:
    """The amtlog line the warning is attributed to, relative to the package's parent."""
    full = os.path.abspath(filename)
    if full.startswith(_PACKAGE + os.sep):
        return f"{os.path.relpath(full, os.path.dirname(_PACKAGE))}:{lineno}"
    return f"{os.path.basename(filename)}:{lineno}"


def one_line(message: Warning | str, category: type[Warning], filename: str, lineno: int) -> str:
    """A Python warning as one ``amtlog: warning:`` line naming the file being read."""
    from amtlog.errors import one_line as flat

    path = _input()
    text = " ".join(str(message).split())
    head = f"{path}: " if path else ""
    return flat(f"amtlog: warning: {head}{category.__name__}: {text} ({_where(filename, lineno)})")


def _show(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    key = (_input(), category.__name__, str(message))
    if key in _seen:
        return
    _seen.add(key)
    out = sys.stderr if file is None else file
    with suppress(OSError, ValueError):  # stderr closed: nothing to tell
        out.write(one_line(message, category, filename, lineno) + "\n")


def install(*_args: Any) -> None:
    """Route every warning through :func:`_show` (also a ProcessPoolExecutor initializer)."""
    global _process_input
    _seen.clear()  # a run's warnings are told in that run (main() runs again in tests)
    _current.set(None)
    _process_input = None
    warnings.showwarning = _show
    for category in SHOWN:  # each distinct warning once (_show dedupes further)
        warnings.filterwarnings("default", category=category)
    for pattern, category, _why in SILENCED:
        warnings.filterwarnings("ignore", message=pattern, category=category)
