"""Small helpers shared by the command modules (output choice, JSON, warnings)."""

from __future__ import annotations

import json
import sys
from typing import Any

import click


def echo_json(doc: Any) -> None:
    click.echo(json.dumps(doc, indent=2, allow_nan=False, default=_json_default))


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def warn(message: str) -> None:
    click.echo(f"amtlog: warning: {message}", err=True)


def stdout_is_terminal() -> bool:
    return sys.stdout.isatty()
