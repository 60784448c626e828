"""An MCAP file's framing and its summary section, read without touching the data section.

Record framing follows https://mcap.dev/spec: an 8-byte magic, then records of
``opcode:u8, length:u64, body``, all integers little-endian.  The summary section
(statistics, channels, schemas, chunk indexes) is found from the footer; the chunk indexes
a plan reads from (:func:`indexed_chunks`) are checked against the records they point at.
A summary that is damaged or disagrees with the records is not trusted: ``None``.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from amtlog.errors import BadInput
from amtlog.io import MCAP_MAGIC

MAGIC = MCAP_MAGIC

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_STATISTICS = 0x0B
OP_DATA_END = 0x0F


REC = struct.Struct("<BQ")  # opcode, length
_FOOTER_LEN = 9 + 20  # record header + summary_start, summary_offset_start, summary_crc


@dataclass(frozen=True)
class McapChannel:
    """One MCAP channel record (a topic with its encoding)."""

    id: int
    topic: str
    message_encoding: str
    schema_id: int


@dataclass(frozen=True)
class McapSummary:
    """What the summary section holds, read without touching the data section."""

    channels: dict[int, McapChannel]
    schema_encodings: dict[int, str]
    message_count: int | None
    message_counts: dict[str, int]  # by topic, from the statistics record
    start_ns: int | None
    end_ns: int | None
    chunk_count: int
    compressions: tuple[str, ...]


# --- small record parsers -------------------------------------------------------------------


def _string(buf: bytes, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    return bytes(buf[off : off + n]).decode("utf-8", "replace"), off + n


def parse_channel(body: bytes) -> McapChannel:
    """A Channel record's body."""
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, off = _string(body, 4)
    enc, off = _string(body, off)
    return McapChannel(cid, topic, enc, sid)


def _parse_schema(body: bytes) -> tuple[int, str]:
    (sid,) = struct.unpack_from("<H", body, 0)
    _name, off = _string(body, 2)
    enc, off = _string(body, off)
    return sid, enc


def _parse_statistics(body: bytes) -> tuple[int, int, int, int, dict[int, int]]:
    msg_count, _schemas, _channels, _att, _meta, chunk_count, start, end, n = struct.unpack_from(
        "<QHIIIIQQI", body, 0
    )
    counts: dict[int, int] = {}
    off = 8 + 2 + 4 * 4 + 16 + 4
    for _ in range(n // 10):
        cid, c = struct.unpack_from("<HQ", body, off)
        counts[cid] = c
        off += 10
    return msg_count, chunk_count, start, end, counts


def _parse_chunk_index_compression(body: bytes) -> str:
    (n_off,) = struct.unpack_from("<I", body, 32)
    off = 36 + n_off + 8
    comp, _ = _string(body, off)
    return comp


def _file_size(f: BinaryIO) -> int:
    f.seek(0, 2)
    size = f.tell()
    f.seek(0)
    return size


def check_magic(f: BinaryIO, path: Path) -> int:
    """The file's size; BadInput unless it starts with the MCAP magic."""
    size = _file_size(f)
    head = f.read(len(MAGIC))
    if head != MAGIC:
        raise BadInput(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
    return size


def _summary_records(f: BinaryIO, size: int) -> Iterator[tuple[int, bytes]]:
    """The records of the summary section, or nothing when the file has no valid footer."""
    if size < len(MAGIC) * 2 + _FOOTER_LEN:
        return
    f.seek(size - len(MAGIC) - _FOOTER_LEN)
    tail = f.read(_FOOTER_LEN + len(MAGIC))
    if tail[-len(MAGIC) :] != MAGIC:
        return
    op, ln = REC.unpack_from(tail, 0)
    if op != OP_FOOTER or ln != 20:
        return
    summary_start, offset_start, _crc = struct.unpack_from("<QQI", tail, 9)
    footer_pos = size - len(MAGIC) - _FOOTER_LEN
    end = offset_start if offset_start else footer_pos
    if summary_start == 0 or not len(MAGIC) <= summary_start <= end <= footer_pos:
        return
    f.seek(summary_start)
    data = f.read(end - summary_start)
    off = 0
    while off + 9 <= len(data):
        op, ln = REC.unpack_from(data, off)
        if off + 9 + ln > len(data):
            return
        yield op, data[off + 9 : off + 9 + ln]
        off += 9 + ln


def read_summary(path: str | Path) -> McapSummary | None:
    """The summary section of an MCAP file (statistics, channels, chunk indexes), if it has one.

    Reads only the footer and the summary section, never the data.  ``None`` when the file
    has no summary (written without one, or truncated).
    """
    p = Path(path)
    with p.open("rb") as f:
        size = check_magic(f, p)
        return summary_of(f, size)


def summary_of(f: BinaryIO, size: int) -> McapSummary | None:
    """:func:`read_summary` of an open file of ``size`` bytes."""
    channels: dict[int, McapChannel] = {}
    schemas: dict[int, str] = {}
    stats: tuple[int, int, int, int, dict[int, int]] | None = None
    compressions: list[str] = []
    n_chunk_index = 0
    seen = False
    try:
        for op, body in _summary_records(f, size):
            seen = True
            if op == OP_CHANNEL:
                ch = parse_channel(body)
                channels[ch.id] = ch
            elif op == OP_SCHEMA:
                sid, enc = _parse_schema(body)
                schemas[sid] = enc
            elif op == OP_STATISTICS:
                stats = _parse_statistics(body)
            elif op == OP_CHUNK_INDEX:
                n_chunk_index += 1
                comp = _parse_chunk_index_compression(body)
                if comp not in compressions:
                    compressions.append(comp)
    except (struct.error, UnicodeDecodeError):
        return None
    if not seen:
        return None
    counts: dict[str, int] = {}
    if stats is not None:
        for cid, c in stats[4].items():
            topic = channels[cid].topic if cid in channels else f"<channel {cid}>"
            counts[topic] = counts.get(topic, 0) + c
    return McapSummary(
        channels=channels,
        schema_encodings=schemas,
        message_count=stats[0] if stats else None,
        message_counts=counts,
        start_ns=stats[2] if stats else None,
        end_ns=stats[3] if stats else None,
        chunk_count=stats[1] if stats else n_chunk_index,
        compressions=tuple(compressions),
    )


@dataclass(frozen=True)
class SchemaRecord:
    """An MCAP Schema record: id, name, encoding and its data."""

    id: int
    name: str
    encoding: str
    data: bytes


def parse_schema_record(body: bytes) -> SchemaRecord:
    """The fields of a Schema record's body."""
    (sid,) = struct.unpack_from("<H", body, 0)
    name, off = _string(body, 2)
    enc, off = _string(body, off)
    (n,) = struct.unpack_from("<I", body, off)
    data = bytes(body[off + 4 : off + 4 + n])
    if len(data) != n:
        raise struct.error("schema data shorter than its length")
    return SchemaRecord(sid, name, enc, data)


def summary_schemas(path: Path) -> dict[int, SchemaRecord]:
    """The schema records of the summary section (none when the file has no summary)."""
    out: dict[int, SchemaRecord] = {}
    with path.open("rb") as f:
        size = check_magic(f, path)
        try:
            for op, body in _summary_records(f, size):
                if op == OP_SCHEMA:
                    s = parse_schema_record(body)
                    out[s.id] = s
        except (struct.error, UnicodeDecodeError):
            return out
    return out


# --- planning from the summary, without a first pass ------------------------------------------


@dataclass(frozen=True)
class IndexedChunk:
    """A chunk as its chunk index and message index records describe it."""

    pos: int  # byte of the chunk record
    end: int  # byte after it
    start_ns: int  # message_start_time: no message in the chunk is earlier
    spans: dict[int, tuple[int, int, int]]  # channel id -> (byte, body length, messages)


def _parse_chunk_index(body: bytes) -> tuple[int, int, int, dict[int, int]]:
    """(message_start_time, chunk_start_offset, chunk_length, message index offsets)."""
    start, _end, pos, length, n = struct.unpack_from("<QQQQI", body, 0)
    offsets: dict[int, int] = {}
    for i in range(n // 10):
        cid, o = struct.unpack_from("<HQ", body, 36 + 10 * i)
        offsets[cid] = o
    return start, pos, length, offsets


def indexed_chunks(f: BinaryIO, size: int) -> list[IndexedChunk] | None:  # noqa: C901 (the index walk: a branch per kind of damage)
    """The chunks of a file whose summary indexes every message, in file order; ``None``
    when anything is missing or does not add up (then only a full pass is exact).

    Checked against the records themselves: each chunk index points at a chunk record of its
    length and start time, each message index offset at a message index record of its
    channel, and the messages those records index are, channel by channel, the statistics'
    counts (so no message lies outside the indexed chunks).
    """
    stats: tuple[int, int, int, int, dict[int, int]] | None = None
    index: list[tuple[int, int, int, dict[int, int]]] = []
    channels: set[int] = set()
    try:
        for op, body in _summary_records(f, size):
            if op == OP_STATISTICS:
                stats = _parse_statistics(body)
            elif op == OP_CHUNK_INDEX:
                index.append(_parse_chunk_index(body))
            elif op == OP_CHANNEL:
                channels.add(parse_channel(body).id)
        if stats is None or not index or len(index) != stats[1]:
            return None
        chunks: list[IndexedChunk] = []
        counts: dict[int, int] = {}
        last = len(MAGIC)
        fd = f.fileno()
        for start, pos, length, offsets in sorted(index, key=lambda c: c[1]):
            if pos < last or pos + length > size:
                return None
            head = os.pread(fd, 25, pos)  # no seek: thousands of chunks on a logger's file
            if len(head) < 25:
                return None
            op, ln, start_rec = struct.unpack_from("<BQQ", head, 0)
            if op != OP_CHUNK or 9 + ln != length or start_rec != start:
                return None
            spans: dict[int, tuple[int, int, int]] = {}
            last = pos + length
            for cid, off in sorted(offsets.items(), key=lambda o: o[1]):
                if not last <= off <= size - 15 or cid not in channels:
                    return None  # (an offset beyond the file cannot even be seeked to)
                head = os.pread(fd, 15, off)
                if len(head) < 15:
                    return None
                op, ln, cid_rec, rl = struct.unpack_from("<BQHI", head, 0)
                if op != OP_MESSAGE_INDEX or cid_rec != cid or ln != 6 + rl or rl % 16:
                    return None
                last = off + 9 + ln
                if rl:
                    spans[cid] = (off, ln, rl // 16)
                    counts[cid] = counts.get(cid, 0) + rl // 16
            chunks.append(IndexedChunk(pos, pos + length, start, spans))
    except (struct.error, UnicodeDecodeError):
        return None
    if last > size or sum(counts.values()) != stats[0]:
        return None
    if stats[4] and {c: n for c, n in stats[4].items() if n} != counts:
        return None
    return chunks


def records_reach(f: BinaryIO, start: int, target: int) -> bool:
    """Whether the records from byte ``start`` tile the file up to byte ``target`` (the
    first chunk): a damaged length there makes the record walk of :func:`read_fields` stop,
    so the index must not read past it either."""
    pos = start
    while pos < target:
        f.seek(pos)
        head = f.read(9)
        if len(head) < 9:
            return False
        pos += 9 + REC.unpack(head)[1]
    return pos == target
