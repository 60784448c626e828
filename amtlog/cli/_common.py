"""Small helpers shared by the command modules (output choice, JSON, warnings)."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import click

from amtlog.progress import Progress


class Option(click.Option):
    """An option whose ``show_default`` text reads as a plain default, ``[default: 25]``,
    like every other default (click puts text in parentheses)."""

    def get_help_extra(self, ctx: click.Context) -> Any:
        extra = super().get_help_extra(ctx)
        if isinstance(self.show_default, str) and "default" in extra:
            extra["default"] = self.show_default
        return extra


class FiniteFloatRange(click.FloatRange):
    """A :class:`click.FloatRange` that refuses nan and inf (which FloatRange lets through: an
    outside trial's ``--horizon-days nan`` passed a failing trend, and ``--format json`` then
    stopped with exit 70)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        """The number, or a usage error (exit 2) naming the option."""
        got = super().convert(value, param, ctx)
        if not math.isfinite(got):
            self.fail(f"{got} is not a finite number", param, ctx)
        return got


class FiniteFloat(click.types.FloatParamType):
    """A float option that refuses nan and inf, as :class:`FiniteFloatRange` does, for an
    option with no bounds."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        """The number, or a usage error (exit 2) naming the option."""
        got = super().convert(value, param, ctx)
        if not math.isfinite(got):
            self.fail(f"{got} is not a finite number", param, ctx)
        return got


def echo_json(doc: Any) -> None:
    from amtlog.io.fileio import json_text

    click.echo(json_text(doc), nl=False)


def warn(message: str, path: str | None = None) -> None:
    """``amtlog: warning: MESSAGE`` on stderr, one line (:func:`amtlog.errors.one_line`);
    with ``path``, the message names that file (in a batch a warning that does not say
    which file is no use)."""
    from amtlog.errors import one_line

    if path is not None and path not in message:
        message = f"{path}: {message}"
    click.echo(f"amtlog: warning: {one_line(message)}", err=True)


def error_lines(path: str, err: Exception) -> list[str]:
    """The lines of one failed input of a batch (its message and what to do)."""
    from amtlog.errors import AmtlogError

    if isinstance(err, AmtlogError):
        return err.lines()
    return [f"amtlog: error: {path}: {err}"]


def stdout_is_terminal() -> bool:
    return sys.stdout.isatty()


def print_tables(groups: list[tuple[str, Any]], cols: Any, hint: str) -> None:
    """Tables fitted to the terminal (:mod:`amtlog.tables`); every column as plain text when
    stdout is not a terminal."""
    from rich.console import Console

    from amtlog.tables import plain_text, rich_tables

    if not stdout_is_terminal():
        for title, items in groups:
            click.echo(plain_text(title, cols, items, "none"), nl=False)
        return
    console = Console(soft_wrap=False)
    tables, f = rich_tables(groups, cols, console.width, hint)
    if f.width > console.width:
        console = Console(soft_wrap=False, width=f.width)  # the terminal wraps, nothing is cut
    for t in tables:
        console.print(t)


@contextmanager
def progress_bar(what: str, total: int, files: list[str] | None = None) -> Iterator[Progress]:
    """A rich progress bar on stderr when it is a terminal, with the time remaining; quiet
    otherwise.

    ``files``: the job is these recordings, weighed by size, and the bar moves within each
    as its start-ups come (:class:`amtlog.progress.Meter`); else ``total`` steps (figures).
    """
    if not sys.stderr.isatty():
        yield Progress()
        return
    from rich.console import Console
    from rich.progress import BarColumn, TaskProgressColumn, TextColumn, TimeRemainingColumn
    from rich.progress import Progress as Bar

    from amtlog.progress import Meter

    weights = spans = None
    if files:
        from amtlog.io.span import recorded_span_s

        weights = {f: float(max(_size(f), 1)) for f in files}
        spans = {f: recorded_span_s(f) for f in files}
    with Bar(
        TextColumn("{task.description}"),
        BarColumn(bar_width=20),
        TaskProgressColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        TextColumn("{task.fields[last]}"),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        task = bar.add_task(what, total=float(sum(weights.values())) if weights else total, last="")

        def show(done: float, total: float, label: str) -> None:
            bar.update(task, completed=done, total=total or None, last=label)

        yield Meter(show, weights, spans)


def _size(path: str) -> int:
    import os

    try:
        return os.path.getsize(path)
    except OSError:
        return 0
