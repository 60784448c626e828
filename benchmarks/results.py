"""Machine-readable results of the benchmarks, gathered by run_all.py into one table.

Each benchmark calls :func:`target` for every target it measures (the issue's wording, the
measured value as text, and whether it is met).  Where ``$AMTLOG_BENCH_RESULTS`` names a
file (run_all.py sets it to one per run), each call appends one JSON line to it::

    {"bench": "bench_report.py", "issue": 13, "target": "HTML <= 10 MB",
     "measured": "4.21 MB", "ok": true, "note": "480 start-ups"}

``ok`` is null where a number has no target to meet (a figure reported for reference).
Without the variable nothing is written: a benchmark run by hand prints its own table only.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

ENV = "AMTLOG_BENCH_RESULTS"


def target(name: str, measured: str, ok: bool | None, *, issue: int = 13, note: str = "") -> None:
    """Record one target's measured value and verdict (no-op without ``$AMTLOG_BENCH_RESULTS``)."""
    path = os.environ.get(ENV)
    if not path:
        return
    row: dict[str, Any] = {
        "bench": Path(sys.argv[0]).name,
        "issue": issue,
        "target": name,
        "measured": measured,
        "ok": None if ok is None else bool(ok),
        "note": note,
    }
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(row) + "\n")


def read(path: Path) -> list[dict[str, Any]]:
    """The rows recorded in ``path`` (none if it does not exist)."""
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def verdict(ok: bool | None) -> str:
    return "—" if ok is None else "met" if ok else "NOT met"
