"""How much time a recording spans, read cheaply (the MCAP summary, a CSV's first and last
rows): what a progress bar needs to say how far into a file the work is."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from amtlog.io import MCAP_MAGIC

TAIL_BYTES = 8192


def recorded_span_s(path: str | Path) -> float | None:
    """Seconds from the first to the last message (MCAP) or row (CSV); None when that cannot
    be told without reading the file (no summary, no ``time`` column, another format)."""
    p = Path(path)
    if not p.is_file():  # a FIFO would block the open; the reader refuses it with its reason
        return None
    try:
        with p.open("rb") as f:
            head = f.read(8)
        if head.startswith(MCAP_MAGIC[:5]):  # any MCAP version
            return _mcap_span_s(p)
        if p.suffix.lower() == ".csv":
            return _csv_span_s(p)
    except (OSError, ValueError):
        return None
    return None


def _mcap_span_s(p: Path) -> float | None:
    from amtlog.errors import AmtlogError
    from amtlog.io.mcap.summary import read_summary

    try:
        s = read_summary(p)
    except AmtlogError:
        return None
    if s is None or s.start_ns is None or s.end_ns is None or s.end_ns <= s.start_ns:
        return None
    return (s.end_ns - s.start_ns) / 1e9


def _csv_span_s(p: Path) -> float | None:
    with p.open("r", encoding="utf-8", errors="replace", newline="") as f:
        rows = csv.reader(f)
        header = [c.strip() for c in next(rows, [])]
        if "time" not in header:
            return None
        k = header.index("time")
        first = next(rows, None)
        size = p.stat().st_size
        f.seek(max(0, size - TAIL_BYTES))
        tail = f.read()
    lines = [ln for ln in tail.splitlines() if ln.strip()]
    if first is None or not lines:
        return None
    last = next(csv.reader(io.StringIO(lines[-1])))
    span = float(last[k]) - float(first[k])
    return span if span > 0 else None
