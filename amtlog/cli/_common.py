"""Small helpers shared by the command modules (output choice, JSON, warnings)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import click


def echo_json(doc: Any) -> None:
    from amtlog.fileio import json_text

    click.echo(json_text(doc), nl=False)


def warn(message: str) -> None:
    click.echo(f"amtlog: warning: {message}", err=True)


def stdout_is_terminal() -> bool:
    return sys.stdout.isatty()


@contextmanager
def progress_bar(what: str, total: int) -> Iterator[Callable[[str], None]]:
    """A rich progress bar on stderr when it is a terminal (and more than one item); else quiet.

    Yields ``step(name)``, to call as each item finishes.
    """
    if total <= 1 or not sys.stderr.isatty():
        yield lambda _name: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[last]}"),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        task = bar.add_task(what, total=total, last="")

        def step(name: str) -> None:
            bar.update(task, advance=1, last=name)

        yield step
