"""amtlog's MCAP readers against the official one, on every layout the official writer makes.

The same messages are written by ``mcap.writer.Writer`` chunked or not, with or without the
summary section, with or without message indexes, chunk indexes, attachment and metadata
indexes, statistics and summary offsets, with attachments and metadata records, compressed
with zstd, lz4 or not at all, at several chunk sizes.  Each file is read by
``mcap.reader.make_reader(f).iter_messages()`` and by amtlog's three paths to the values:
the whole-file read (:func:`amtlog.io.mcap.decoded.read_fields`, what ``load_recording``
uses), the plan (``index_scan``, else ``scan``) and the pieces read in the block reader's
order (:class:`amtlog.io.mcap.pieces.PieceReader`).  Every message is compared: its topic,
log_time and the value of each requested field (a finite number; anything else is skipped by
both), and the message counts per topic.  The 29 conformance files of the MCAP repository
(tests/data/conformance) are compared on their message counts.
"""

from __future__ import annotations

import io
import json
import math
import struct
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, IndexType, Writer

from amtlog.io.mcap.decoded import read_fields
from amtlog.io.mcap.pieces import PieceReader
from amtlog.io.mcap.plan import index_scan, scan
from amtlog.io.mcap.reader import FieldRequest
from amtlog.io.mcap.summary import read_summary

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
CONFORMANCE = Path(__file__).resolve().parent / "data" / "conformance"

REQUESTS = [
    FieldRequest("motor_speed"),
    FieldRequest("nested.torque"),
    FieldRequest("gear", "/tcu/gear"),
]
Values = dict[tuple[str, str], list[tuple[int, float]]]  # (topic, path) -> [(log_time, value)]


def messages(n: int = 1500) -> list[tuple[str, int, bytes]]:
    """(topic, log_time, payload) in the order written: three JSON topics at their own
    rates, a few values that are no numbers, messages out of log_time order, and a topic
    in an encoding amtlog does not read.  Every log_time is distinct."""
    out: list[tuple[str, int, bytes]] = []
    for i in range(n):
        lt = T0 + i * 10 * MS
        speed: Any = 1480.0 + i if i % 97 else "abc"  # a string: skipped
        out.append(("/tcu/speeds", lt, json.dumps({"motor_speed": speed, "i": i}).encode()))
        if i % 3 == 0:
            torque: Any = {"torque": i * 0.25} if i % 51 else {"torque": None}
            out.append(("/bed", lt + 3 * MS, json.dumps({"nested": torque}).encode()))
        if i % 250 == 0:
            out.append(("/tcu/gear", lt + 5 * MS, json.dumps({"gear": i // 250}).encode()))
        if i % 400 == 399:  # a message 2.5 s late: out of log_time order in the file
            late = {"motor_speed": -float(i)}
            out.append(("/tcu/speeds", lt - 2500 * MS + 7, json.dumps(late).encode()))
        if i % 100 == 0:
            out.append(("/log", lt + 1, b"started a block"))
    return out


def write(path: Path, msgs: list[tuple[str, int, bytes]], summary: bool, **kw: Any) -> Path:
    """The messages by the official writer with its options ``kw``; attachments and
    metadata records among them; without a summary section when ``summary`` is False (the
    file then ends at its data-end record, as a writer that writes no summary leaves it)."""
    buf = io.BytesIO()
    w = Writer(buf, **kw)
    w.start(profile="", library="amtlog tests")
    sid = w.register_schema("m", "jsonschema", b"{}")
    ids: dict[str, int] = {}
    for k, (topic, lt, data) in enumerate(msgs):
        if topic not in ids:
            ids[topic] = w.register_channel(topic, "text" if topic == "/log" else "json", sid)
        w.add_message(ids[topic], lt, data, lt, sequence=k)
        if k % 700 == 350:
            w.add_attachment(lt, lt, f"note{k}.txt", "text/plain", b"x" * 300)
            w.add_metadata(f"meta{k}", {"k": str(k)})
    w.finish()
    data = buf.getvalue()
    if not summary:
        data = without_summary(data)
    path.write_bytes(data)
    return path


def without_summary(data: bytes) -> bytes:
    """The file cut after its data-end record, closed by a footer that points at no summary."""
    pos = 8
    while True:
        op, ln = struct.unpack_from("<BQ", data, pos)
        pos += 9 + ln
        if op == 0x0F:  # data end
            break
    footer = struct.pack("<BQQQI", 0x02, 20, 0, 0, 0)
    return data[:pos] + footer + data[:8]


LAYOUTS: dict[str, tuple[bool, dict[str, Any]]] = {}
for comp in (CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE):
    for size in (512, 8 * 1024, 1024 * 1024):
        c = comp.name.lower()
        LAYOUTS[f"{c}-{size}"] = (True, {"compression": comp, "chunk_size": size})
        LAYOUTS[f"{c}-{size}-no-summary"] = (False, {"compression": comp, "chunk_size": size})
    small = {"compression": comp, "chunk_size": 4096}
    LAYOUTS[f"{c}-no-message-index"] = (
        True,
        {**small, "index_types": IndexType.ALL & ~IndexType.MESSAGE},
    )
    LAYOUTS[f"{c}-no-chunk-index"] = (
        True,
        {**small, "index_types": IndexType.ALL & ~IndexType.CHUNK},
    )
    LAYOUTS[f"{c}-no-index"] = (True, {**small, "index_types": IndexType.NONE})
    LAYOUTS[f"{c}-no-index-no-summary"] = (False, {**small, "index_types": IndexType.NONE})
LAYOUTS.update(
    {
        "no-attachment-metadata-index": (
            True,
            {"index_types": IndexType.CHUNK | IndexType.MESSAGE, "chunk_size": 4096},
        ),
        "no-statistics": (True, {"use_statistics": False, "chunk_size": 4096}),
        "no-summary-offsets": (True, {"use_summary_offsets": False, "chunk_size": 4096}),
        "no-statistics-no-offsets": (
            True,
            {"use_statistics": False, "use_summary_offsets": False, "chunk_size": 4096},
        ),
        "no-repeated-channels-schemas": (
            True,
            {"repeat_channels": False, "repeat_schemas": False, "chunk_size": 4096},
        ),
        "crcs-off": (True, {"enable_crcs": False, "chunk_size": 4096}),
        "data-crc": (True, {"enable_data_crcs": True, "chunk_size": 4096}),
        "unchunked": (True, {"use_chunking": False}),
        "unchunked-no-index": (True, {"use_chunking": False, "index_types": IndexType.NONE}),
        "unchunked-no-summary": (False, {"use_chunking": False}),
    }
)


def official(path: Path) -> tuple[Values, Counter[str]]:
    """What the official reader finds: every requested field's finite numbers, and the
    messages per topic."""
    with path.open("rb") as f:
        try:
            return _official(make_reader(f).iter_messages(log_time_order=False))
        except KeyError:
            # the seeking reader takes each message's channel from the summary, which a
            # writer need not repeat them in: its record-by-record reader then
            f.seek(0)
            return _official(NonSeekingReader(f).iter_messages())


def _official(found: Iterator[tuple[Any, Any, Any]]) -> tuple[Values, Counter[str]]:
    want: Values = {}
    counts: Counter[str] = Counter()
    for _schema, channel, message in found:
        counts[channel.topic] += 1
        if channel.message_encoding != "json":
            continue
        payload = json.loads(message.data)
        for r in REQUESTS:
            if r.topic not in (None, channel.topic):
                continue
            v: Any = payload
            for key in r.path.split("."):
                v = v.get(key) if isinstance(v, dict) else None
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
                want.setdefault((channel.topic, r.path), []).append((message.log_time, v))
    return {k: sorted(v) for k, v in want.items()}, counts


def whole(path: Path) -> tuple[Values, Counter[str]]:
    data = read_fields(path, REQUESTS)
    got: Values = {}
    for s in data.samples:
        assert np.all(np.diff(s.log_time_ns) >= 0), (s.topic, s.path)  # ordered by log_time
        got[(s.topic, s.path)] = list(zip(s.log_time_ns.tolist(), s.values.tolist(), strict=True))
    return got, Counter(data.message_counts)


def by_pieces(path: Path) -> tuple[Values, Counter[str], frozenset[tuple[str, str]]]:
    """The plan, then its pieces read in reverse file order (the block reader reads them in
    the order of their earliest log_time, which need not be the file's)."""
    plan = index_scan(path, REQUESTS) or scan(path, REQUESTS)
    reader = PieceReader(path, REQUESTS, plan)
    order = list(reversed(plan.pieces))
    try:
        for i, piece in enumerate(order):
            reader.read(piece, ahead=order[i + 1 : i + 9])
        parts = reader.sync()
    finally:
        reader.close()
    got: Values = {}
    for (cid, p), pieces in parts.items():
        key = (plan.channels[cid].topic, p)
        for lt, v, _number in pieces:
            got.setdefault(key, []).extend(zip(lt.tolist(), v.tolist(), strict=True))
    return {k: sorted(v) for k, v in got.items()}, Counter(plan.message_counts), plan.present


@pytest.fixture(scope="module")
def msgs() -> list[tuple[str, int, bytes]]:
    return messages()


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_every_message_as_the_official_reader_reads_it(
    tmp_path: Path, layout: str, msgs: list[tuple[str, int, bytes]]
) -> None:
    summary, kw = LAYOUTS[layout]
    p = write(tmp_path / f"{layout}.mcap", msgs, summary, **kw)
    want, want_counts = official(p)
    assert sum(want_counts.values()) == len(msgs)  # the official reader sees every message
    assert set(want) == {("/tcu/speeds", "motor_speed"), ("/bed", "nested.torque")} | {
        ("/tcu/gear", "gear")
    }
    got, counts = whole(p)
    assert counts == want_counts
    assert got == want
    assert (read_summary(p) is not None) == summary
    indexed = IndexType.CHUNK | IndexType.MESSAGE
    planned = (
        summary
        and kw.get("use_chunking", True)
        and kw.get("index_types", IndexType.ALL) & indexed == indexed
        and kw.get("use_statistics", True)
        and kw.get("repeat_channels", True)
    )
    assert (index_scan(p, REQUESTS) is not None) == planned  # else the plan is one pass
    got_p, counts_p, present = by_pieces(p)
    assert counts_p == want_counts
    assert present == set(want)
    assert got_p == want


@pytest.mark.parametrize("name", sorted(p.name for p in CONFORMANCE.glob("*.mcap")))
def test_conformance_file_counts_as_the_official_reader(name: str) -> None:
    p = CONFORMANCE / name
    _values, want = official(p)
    got, counts = whole(p)
    assert got == {}  # no JSON channel
    assert counts == want
    plan = index_scan(p, REQUESTS) or scan(p, REQUESTS)
    assert Counter(plan.message_counts) == want
