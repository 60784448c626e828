"""Damaged inputs made from the samples: the official mcap writer rewrites a recording with
its messages changed, CSV and TOML text is edited line by line (tests/test_edges.py and
tests/fuzz/ use them)."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

SAMPLES = Path(__file__).resolve().parent.parent / "samples"
BED = SAMPLES / "bed.toml"
CSV = SAMPLES / "new_clutch.csv"
MCAP = SAMPLES / "new_clutch.mcap"

# (index, topic, log_time ns, payload) -> (log_time, payload), or None to leave it out
Mutation = Callable[[int, str, int, bytes], tuple[int, bytes] | None]

_MESSAGES: dict[Path, list[tuple[str, int, int, bytes]]] = {}


def messages(src: Path = MCAP) -> list[tuple[str, int, int, bytes]]:
    """(topic, log_time, publish_time, payload) of every message, in the file's order."""
    if src not in _MESSAGES:
        with src.open("rb") as f:
            _MESSAGES[src] = [
                (ch.topic, m.log_time, m.publish_time, bytes(m.data))
                for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)
            ]
    return _MESSAGES[src]


def rewrite_mcap(
    dst: Path,
    mutate: Mutation | None = None,
    src: Path = MCAP,
    compression: CompressionType = CompressionType.ZSTD,
    **writer: Any,
) -> Path:
    """``src`` written again by the mcap package's writer, each message through ``mutate``."""
    with dst.open("wb") as f:
        w = Writer(f, compression=compression, **writer)
        w.start()
        sid = w.register_schema("msg", "jsonschema", b'{"type": "object"}')
        ids: dict[str, int] = {}
        for i, (topic, lt, pt, data) in enumerate(messages(src)):
            out = (lt, data) if mutate is None else mutate(i, topic, lt, data)
            if out is None:
                continue
            if topic not in ids:
                ids[topic] = w.register_channel(topic, "json", sid)
            w.add_message(ids[topic], out[0], out[1], pt)
        w.finish()
    return dst


def set_field(index: int, field: str, value: Any) -> Mutation:
    """The message ``index`` (counted among those holding ``field``) with ``field = value``,
    written as raw JSON text when ``value`` is a str (``'"abc"'``, ``'{}'``, ``'1e400'``)."""
    seen = [0]

    def mutate(i: int, topic: str, lt: int, data: bytes) -> tuple[int, bytes] | None:
        obj = json.loads(data)
        if field not in obj:
            return lt, data
        seen[0] += 1
        if seen[0] - 1 != index:
            return lt, data
        text = value if isinstance(value, str) else json.dumps(value)
        obj[field] = "@@"
        return lt, json.dumps(obj).replace('"@@"', text).encode()

    return mutate


def set_log_time(index: int, log_time: int) -> Mutation:
    def mutate(i: int, topic: str, lt: int, data: bytes) -> tuple[int, bytes] | None:
        return (log_time if i == index else lt), data

    return mutate


def csv_lines(src: Path = CSV) -> list[str]:
    return src.read_text().splitlines()


def csv_with(dst: Path, line: int, column: str, value: str, src: Path = CSV) -> Path:
    """The CSV with the cell of ``column`` on file line ``line`` (the header is 1) set."""
    lines = csv_lines(src)
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    dst.write_text("\n".join(lines) + "\n")
    return dst


def bed_with(dst: Path, table: str, key: str, value: str, src: Path = BED) -> Path:
    """The bed with ``key = value`` (TOML text) in ``[table]``, replacing the key if there."""
    text = src.read_text()
    head = f"[{table}]"
    line = f"{key} = {value}"
    pat = re.compile(rf"(?m)^{re.escape(key)}\s*=.*$")
    if head in text:
        start = text.index(head)
        end = text.find("\n[", start + 1)
        end = len(text) if end < 0 else end
        section = text[start:end]
        section = pat.sub(line, section, count=1) if pat.search(section) else f"{section}\n{line}\n"
        text = text[:start] + section + text[end:]
    else:
        text += f"\n{head}\n{line}\n"
    dst.write_text(text)
    return dst
