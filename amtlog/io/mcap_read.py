"""A fast, damage-tolerant reader for JSON-encoded MCAP files.

The mcap package decodes one record object per message in Python; a recording of a few
million messages then spends most of its time in that loop.  Here the file is walked record
by record at the top level only (a few hundred chunks), each chunk is decompressed in one
call, the messages inside it are located with numpy (from the chunk's message indexes when
the writer left them, else by walking the chunk), and the JSON payloads of a batch of chunks
go to polars in one ``read_ndjson`` call.  No message is ever decoded by ``json.loads``.

Record framing follows https://mcap.dev/spec: an 8-byte magic, then records of
``opcode:u8, length:u64, body``, all integers little-endian.

Damage: a record that runs past the end of the file (a truncated recording) ends the read;
every complete chunk before it is kept and a warning says what was skipped.  A chunk that
does not decompress or fails its CRC is skipped with a warning and the read goes on.
"""

from __future__ import annotations

import json
import math
import re
import struct
import zlib
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import polars as pl
from numpy.typing import NDArray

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

JSON_ENCODING = "json"

_REC = struct.Struct("<BQ")  # opcode, length
_MSG_HEADER = 31  # opcode(1) length(8) channel_id(2) sequence(4) log_time(8) publish_time(8)
_FOOTER_LEN = 9 + 20  # record header + summary_start, summary_offset_start, summary_crc
_BATCH_BYTES = 8 * 1024 * 1024  # NDJSON handed to polars at once: bounds memory per read
_AHEAD_BYTES = 512 * 1024  # (compressed) chunk bytes a worker fetches and decompresses in one job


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


@dataclass(frozen=True)
class FieldRequest:
    """A JSON field to read: dotted ``path`` into the message, on ``topic`` (None: any topic)."""

    path: str
    topic: str | None = None


@dataclass(frozen=True)
class FieldSamples:
    """Every numeric value of one field on one topic, ordered by log_time."""

    topic: str
    path: str
    log_time_ns: NDArray[np.int64]
    values: NDArray[np.float64]
    out_of_order: int  # messages whose log_time was earlier than a message before them


@dataclass(frozen=True)
class McapData:
    """What a read of an MCAP file gives: channels, the samples asked for, message counts,
    warnings, the summary (if any) and whether the file was damaged."""

    channels: dict[int, McapChannel]
    samples: tuple[FieldSamples, ...]
    message_counts: dict[str, int]  # by topic, counted while reading
    warnings: tuple[str, ...]
    summary: McapSummary | None
    damaged: bool


# --- small record parsers -------------------------------------------------------------------


def _string(buf: bytes, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    return bytes(buf[off : off + n]).decode("utf-8", "replace"), off + n


def _parse_channel(body: bytes) -> McapChannel:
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


def _check_magic(f: BinaryIO, path: Path) -> int:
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
    op, ln = _REC.unpack_from(tail, 0)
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
        op, ln = _REC.unpack_from(data, off)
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
        size = _check_magic(f, p)
        return _read_summary(f, size)


def _read_summary(f: BinaryIO, size: int) -> McapSummary | None:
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
                ch = _parse_channel(body)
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


# --- locating messages inside a chunk --------------------------------------------------------


def _gather(raw: bytes, pos: NDArray[np.int64], dtype: str) -> NDArray[np.int64]:
    """Little-endian integers of ``dtype`` at byte positions ``pos`` of ``raw`` (unaligned).

    A view with a stride of one byte makes every byte position an element, so one fancy
    index reads them all.
    """
    width = np.dtype(dtype).itemsize
    view: NDArray[Any] = np.ndarray(
        shape=(max(len(raw) - width + 1, 0),), dtype=dtype, buffer=raw, strides=(1,)
    )
    return view[pos].astype(np.int64)


@dataclass
class _Located:
    offsets: NDArray[np.int64]  # record start of each message in the chunk
    lengths: NDArray[np.int64]  # record body length
    channel_ids: NDArray[np.int64]
    log_times: NDArray[np.int64]
    others: list[tuple[int, bytes]] = field(default_factory=list)  # schema / channel records


def _walk(
    raw: bytes, start: int, end: int, others: list[tuple[int, bytes]]
) -> list[tuple[int, int]] | None:
    """Walk records in ``raw[start:end]``: messages to the returned (offset, length) list,
    schema and channel records to ``others``.

    ``None`` when the records do not tile the range exactly (damaged chunk).
    """
    msgs: list[tuple[int, int]] = []
    off = start
    unpack = _REC.unpack_from
    while off < end:
        if off + 9 > end:
            return None
        op, ln = unpack(raw, off)
        if off + 9 + ln > end:
            return None
        if op == OP_MESSAGE:
            msgs.append((off, ln))
        elif op in (OP_CHANNEL, OP_SCHEMA):
            others.append((op, raw[off + 9 : off + 9 + ln]))
        off += 9 + ln
    return msgs


def _locate(raw: bytes, index_offsets: NDArray[np.int64] | None) -> _Located | None:
    """Find every message record in a decompressed chunk; ``None`` if the chunk is damaged."""
    if index_offsets is not None and index_offsets.size:
        loc = _located_from_index(raw, np.sort(index_offsets))
        if loc is not None:
            return loc
    others: list[tuple[int, bytes]] = []
    msgs = _walk(raw, 0, len(raw), others)
    if msgs is None:
        return None
    pairs = np.array(msgs, dtype=np.int64).reshape(-1, 2)
    return _with_headers(raw, pairs[:, 0], pairs[:, 1], others)


def _with_headers(
    raw: bytes,
    offsets: NDArray[np.int64],
    lengths: NDArray[np.int64],
    others: list[tuple[int, bytes]],
) -> _Located | None:
    if np.any(lengths < _MSG_HEADER - 9):
        return None
    cids = _gather(raw, offsets + 9, "<u2")
    lts = _gather(raw, offsets + 15, "<u8")
    # a log_time of 2^63 ns or more (292 years after 1970) wraps negative in int64: it is as
    # absurd as 2^63 - 1, which the readers drop as lying beyond the longest recording
    lts[lts < 0] = np.iinfo(np.int64).max
    return _Located(offsets, lengths, cids, lts, others)


def _located_from_index(raw: bytes, offsets: NDArray[np.int64]) -> _Located | None:
    """Use the chunk's message indexes; check they cover every message, else give up (None)."""
    n = len(raw)
    if offsets[0] < 0 or offsets[-1] > n - _MSG_HEADER or np.any(offsets[1:] == offsets[:-1]):
        return None
    if np.any(np.frombuffer(raw, dtype=np.uint8)[offsets] != OP_MESSAGE):
        return None
    lengths = _gather(raw, offsets + 1, "<u8")
    if np.any(lengths < 0) or np.any(lengths > n):  # before the sum below can wrap around
        return None
    ends = offsets + 9 + lengths
    if np.any(ends > n) or np.any(ends[:-1] > offsets[1:]):
        return None
    others: list[tuple[int, bytes]] = []
    # Regions between indexed messages must hold no message: else the index is incomplete.
    starts_of_gaps = np.concatenate(([0], ends))
    ends_of_gaps = np.concatenate((offsets, [n]))
    holes = np.nonzero(starts_of_gaps != ends_of_gaps)[0]
    if holes.size > 64:  # unusual layout: the full walk is just as quick
        return None
    for h in holes.tolist():
        found = _walk(raw, int(starts_of_gaps[h]), int(ends_of_gaps[h]), others)
        if found is None or found:
            return None
    return _with_headers(raw, offsets, lengths, others)


def _ndjson(raw: bytes, starts: NDArray[np.int64], ends: NDArray[np.int64]) -> bytes:
    """The payloads ``raw[starts[i]:ends[i]]`` (ordered, disjoint), each followed by a newline.

    Done with a mask over the chunk rather than a Python loop over messages: the byte after
    each payload (the next record's opcode, or a pad byte) becomes the newline, and the mask
    is built by ``np.repeat`` of alternating False (headers) / True (payload + newline) runs.
    """
    arr = np.frombuffer(raw, dtype=np.uint8)
    n = arr.size
    k = starts.size
    buf = np.empty(n + 1, dtype=np.uint8)
    buf[:n] = arr
    buf[ends] = 10
    runs = np.empty(2 * k + 1, dtype=np.int64)
    runs[0] = starts[0]
    runs[2:-1:2] = starts[1:] - ends[:-1] - 1
    runs[1:-1:2] = ends - starts + 1
    runs[-1] = n - ends[-1]
    keep = np.zeros(2 * k + 1, dtype=np.bool_)
    keep[1:-1:2] = True
    mask = np.repeat(keep, runs)
    out = buf[mask].tobytes()
    if out.count(b"\n") != k:
        # a payload holds raw newlines (pretty-printed JSON): outside strings they are just
        # whitespace, and inside strings JSON forbids them, so blanking them is lossless
        buf[:n][(arr == 10) | (arr == 13)] = 32
        buf[ends] = 10
        out = buf[mask].tobytes()
    return out


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        out: bytes = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        return out
    if compression == "lz4":
        import lz4.frame

        out2: bytes = lz4.frame.decompress(data)
        return out2
    raise ValueError(f"unsupported chunk compression {compression!r}")


# --- decoding payloads in bulk ---------------------------------------------------------------


def _schema_for(paths: Sequence[str]) -> tuple[dict[str, pl.DataType], list[str]]:
    """A polars schema holding exactly the requested (possibly nested) fields as Float64.

    Also returns the usable paths: a path that is the parent of another one is a struct,
    not a number, so it is left out.
    """
    tree: dict[str, Any] = {}
    for path in set(paths):
        parts = path.split(".")
        node = tree
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                node[part] = {}  # a parent wins over a leaf of the same name
            node = node[part]
        node.setdefault(parts[-1], None)

    def build(sub: dict[str, Any]) -> dict[str, pl.DataType]:
        return {k: pl.Float64() if v is None else pl.Struct(build(v)) for k, v in sub.items()}

    def is_leaf(path: str) -> bool:
        node: Any = tree
        for part in path.split("."):
            if not isinstance(node, dict) or part not in node:
                return False
            node = node[part]
        return node is None

    return build(tree), sorted(p for p in set(paths) if is_leaf(p))


def _leaf(path: str) -> pl.Expr:
    parts = path.split(".")
    e = pl.col(parts[0])
    for part in parts[1:]:
        e = e.struct.field(part)
    return e.alias(path)


_NONFINITE = re.compile(rb"-?Infinity|NaN")


_Parsed = tuple[dict[str, NDArray[np.float64]], int]
_Part = tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]


def _parse_batch(
    data: bytes, n: int, schema: dict[str, pl.DataType], paths: Sequence[str]
) -> _Parsed:
    """Parse ``n`` NDJSON lines; (values per path with NaN where absent, lines unreadable)."""
    try:
        df = pl.read_ndjson(data, schema=schema, ignore_errors=True)
    except pl.exceptions.PolarsError:
        df = None
    if df is None or df.height != n:
        # Python's json module writes NaN / Infinity, which JSON (and polars) reject
        try:
            df = pl.read_ndjson(_NONFINITE.sub(b"null", data), schema=schema, ignore_errors=True)
        except pl.exceptions.PolarsError:
            df = None
    bad = 0
    if df is None or df.height != n:
        df, bad = _parse_lines(data, n, schema)
    cols = df.select([_leaf(p) for p in paths])
    return {p: cols[p].to_numpy().astype(np.float64, copy=False) for p in paths}, bad


class _Lines:
    """The lines of an NDJSON batch by number (``newlines``: where each line ends)."""

    def __init__(self, data: bytes, newlines: NDArray[np.int64]) -> None:
        self.data = data
        self.ends = newlines

    def __getitem__(self, i: int) -> bytes:
        start = int(self.ends[i - 1]) + 1 if i else 0
        return self.data[start : int(self.ends[i])]


def _parse_lines(data: bytes, n: int, schema: dict[str, pl.DataType]) -> tuple[pl.DataFrame, int]:
    """Slow path for a batch polars refused: each line alone; unreadable lines become nulls,
    and so does a wanted value that is not a number (``"abc"``, ``""``, ``{}``, ``true``): it
    is skipped like polars' fast path skips it, not handed to polars to fail on."""
    rows: list[Any] = []
    bad = 0
    for line in data.split(b"\n")[:n]:
        try:
            obj = json.loads(line)
        except (ValueError, RecursionError):
            obj = None
        if not isinstance(obj, dict):
            bad += 1
            obj = {}
        rows.append(_numbers_only(obj, schema))
    while len(rows) < n:
        rows.append({})
        bad += 1
    return pl.DataFrame(rows, schema=schema, strict=False), bad


def _numbers_only(obj: dict[str, Any], schema: Mapping[str, Any]) -> dict[str, Any]:
    """The wanted fields of a parsed payload, each a finite float, a nested table or None."""
    out: dict[str, Any] = {}
    for key, dtype in schema.items():
        v = obj.get(key)
        if isinstance(dtype, pl.Struct):
            sub = {f.name: f.dtype for f in dtype.fields}
            out[key] = _numbers_only(v, sub) if isinstance(v, dict) else None
        elif isinstance(v, int | float) and not isinstance(v, bool):
            try:
                f = float(v)
            except OverflowError:  # an integer beyond float range
                f = math.nan
            out[key] = f if math.isfinite(f) else None
        else:
            out[key] = None
    return out


# --- the read --------------------------------------------------------------------------------


def _inflate(body: bytes, pos: int) -> tuple[bytes | None, str]:
    """A chunk record's body decompressed and checked: (data, "") or (None, what is wrong).

    Pure, and releases the GIL for most of its time (zstd, lz4, crc32): a thread can run it
    ahead of the reader.
    """
    try:
        _start, _end, usize, ucrc, clen = struct.unpack_from("<QQQII", body, 0)
        comp = bytes(body[32 : 32 + clen]).decode("utf-8")
        (dlen,) = struct.unpack_from("<Q", body, 32 + clen)
        data = body[40 + clen : 40 + clen + dlen]
        if len(data) != dlen:
            raise ValueError("chunk data shorter than its length")
        raw = _decompress(comp, data, usize)
    except Exception as exc:  # any decoder error means the same thing: a damaged chunk
        return None, f"chunk at byte {pos} does not decompress ({exc}); skipped it"
    if len(raw) != usize or (ucrc and zlib.crc32(raw) != ucrc):
        return None, f"chunk at byte {pos} fails its size or CRC check; skipped it"
    return raw, ""


class _Reader:
    def __init__(self, path: Path, requests: Sequence[FieldRequest]) -> None:
        self.path = path
        self.requests = list(requests)
        self.channels: dict[int, McapChannel] = {}
        self.warnings: list[str] = []
        self.counts: dict[int, int] = {}
        self.damaged = False
        self.damage_notes: list[str] = []
        self.schema, self.paths = _schema_for([r.path for r in self.requests])
        for r in self.requests:
            if r.path not in self.paths:
                self.warnings.append(
                    f"{path}: field {r.path!r} cannot be read (it is also a parent)"
                )
        # per (channel id, path): list of (log_times, values, piece of each sample)
        self.parts: dict[tuple[int, str], list[_Part]] = {}
        self.batch: list[bytes] = []
        self.batch_cids: list[NDArray[np.int64]] = []
        self.batch_lts: list[NDArray[np.int64]] = []
        self.batch_pieces: list[NDArray[np.int64]] = []
        self.batch_lens: list[NDArray[np.int64]] = []  # each message's payload length
        self.piece = 0  # number of the piece (chunk / run of loose messages) being read
        self.pieces_seen = 0  # pieces handed to add_messages, damaged ones excluded
        self.batch_size = 0
        self.batch_n = 0
        self.unreadable = 0
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="amtlog-ndjson")
        self.in_flight: (
            tuple[Future[_Parsed], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], _Lines]
            | None
        ) = None
        # per (topic, path): payload values that are there but not numbers, and the first
        self.not_numbers: dict[tuple[str, str], tuple[int, str]] = {}
        self.chunks_ok = 0
        self.skipped_encodings: dict[str, str] = {}
        self.unknown_channel = 0
        self._wanted_cache: dict[int, list[str]] = {}
        self.keep: set[tuple[str, str]] | None = None  # (topic, path) to keep; None: all
        self.fixed_channels = False

    # which paths a channel id is asked for (empty: skip its messages)
    def wanted(self, cid: int) -> list[str]:
        if cid in self._wanted_cache:
            return self._wanted_cache[cid]
        ch = self.channels.get(cid)
        out: list[str] = []
        if ch is not None:
            if ch.message_encoding != JSON_ENCODING:
                self.skipped_encodings[ch.topic] = ch.message_encoding
            else:
                out = sorted(
                    {
                        r.path
                        for r in self.requests
                        if r.path in self.paths and (r.topic is None or r.topic == ch.topic)
                    }
                )
            self._wanted_cache[cid] = out
        return out

    def add_channel(self, ch: McapChannel) -> None:
        if self.fixed_channels and ch.id in self.channels:
            return  # a reader of scanned pieces keeps the scan's channels (PieceReader)
        if self.channels.get(ch.id) != ch:
            self.channels[ch.id] = ch
            self._wanted_cache.pop(ch.id, None)

    def add_records(self, others: list[tuple[int, bytes]]) -> None:
        for op, body in others:
            if op == OP_CHANNEL:
                try:
                    self.add_channel(_parse_channel(body))
                except (struct.error, UnicodeDecodeError):
                    continue

    def count(self, loc: _Located) -> list[int]:
        """Count a piece's messages per channel; the channels whose messages are read."""
        self.add_records(loc.others)
        per_channel = np.bincount(loc.channel_ids)
        keep_ids: list[int] = []
        for cid in np.flatnonzero(per_channel).tolist():
            c = int(per_channel[cid])
            self.counts[cid] = self.counts.get(cid, 0) + c
            if cid not in self.channels:
                self.unknown_channel += c
            elif self.wanted(cid):
                keep_ids.append(cid)
        return keep_ids

    def add_messages(self, raw: bytes, loc: _Located) -> None:
        self.add_joined(raw, loc, None)

    def add_joined(self, raw: bytes, loc: _Located, pieces: NDArray[np.int64] | None) -> None:
        """The messages of several pieces joined, ``pieces`` the piece number of each message
        (None: all of the piece being read); :class:`PieceReader` joins small chunks."""
        if loc.offsets.size == 0:
            return
        self.pieces_seen += 1
        keep_ids = self.count(loc)
        if not keep_ids:
            return
        if len(keep_ids) == 1:
            sel = loc.channel_ids == keep_ids[0]
        else:
            sel = np.isin(loc.channel_ids, keep_ids)
        sel &= loc.lengths > _MSG_HEADER - 9 + 1
        offs = loc.offsets[sel]
        if offs.size == 0:
            return
        starts = offs + _MSG_HEADER
        ends = offs + 9 + loc.lengths[sel]
        data = _ndjson(raw, starts, ends)
        self.batch.append(data)
        self.batch_lens.append(ends - starts)
        self.batch_cids.append(loc.channel_ids[sel])
        self.batch_lts.append(loc.log_times[sel])
        self.batch_pieces.append(
            np.full(offs.size, self.piece, dtype=np.int64) if pieces is None else pieces[sel]
        )
        self.batch_size += len(data)
        self.batch_n += int(offs.size)
        if self.batch_size >= _BATCH_BYTES:
            self.flush()

    def flush(self) -> None:
        """Hand the batch to polars in a worker thread; collect the batch before it.

        polars parses without the GIL, so the next chunks decompress meanwhile; one batch in
        flight bounds the memory.
        """
        if not self.batch_n:
            return
        data = b"".join(self.batch)
        cids = np.concatenate(self.batch_cids)
        lts = np.concatenate(self.batch_lts)
        pieces = np.concatenate(self.batch_pieces)
        newlines = np.cumsum(np.concatenate(self.batch_lens) + 1) - 1
        n = self.batch_n
        self.batch, self.batch_cids, self.batch_lts, self.batch_pieces = [], [], [], []
        self.batch_lens = []
        self.batch_size = self.batch_n = 0
        future = self.pool.submit(_parse_batch, data, n, self.schema, self.paths)
        self.collect()
        self.in_flight = (future, cids, lts, pieces, _Lines(data, newlines))

    def collect(self) -> None:
        if self.in_flight is None:
            return
        future, cids, lts, pieces, lines = self.in_flight
        self.in_flight = None
        values, bad = future.result()
        self.unreadable += bad
        for cid in np.unique(cids).tolist():
            on = cids == cid
            for p in self.wanted(cid):
                if self.keep is not None and (self.channels[cid].topic, p) not in self.keep:
                    continue  # parsed all the same: its bad JSON is counted
                v = values[p]
                nan = np.isnan(v)
                m = on & ~nan
                if m.any():
                    self.parts.setdefault((cid, p), []).append((lts[m], v[m], pieces[m]))
                miss = on & nan
                if miss.any():
                    self._not_numbers(lines, cid, p, np.flatnonzero(miss), every=not m.any())

    def _not_numbers(
        self, lines: _Lines, cid: int, path: str, rows: NDArray[np.intp], every: bool
    ) -> None:
        """Count the messages of ``rows`` (channel ``cid``, no number for ``path``) whose
        payload holds ``path`` with a value that is not a finite number (``"abc"``, ``""``,
        ``{}``, ``true``, ``NaN``), as against messages without it (another topic's kind).

        A channel with no number at all in the batch is looked at message by message only
        when its first message holds the field: a field absent from a topic costs one parse.
        """
        keys = path.split(".")
        needle = b'"' + keys[-1].encode() + b'"'
        n, first = self.not_numbers.get((self.channels[cid].topic, path), (0, ""))
        for k, r in enumerate(rows.tolist()):
            line = lines[r]
            if needle not in line and b"\\u" not in line:
                if every and k == 0:
                    return
                continue
            try:
                obj: Any = json.loads(line)
            except (ValueError, RecursionError):
                continue  # not JSON: counted as unreadable
            for key in keys:
                obj = obj.get(key) if isinstance(obj, dict) else None
            if obj is None:
                if every and k == 0:
                    return
                continue
            if not n:
                first = json.dumps(obj)[:24]
            n += 1
        if n:
            self.not_numbers[(self.channels[cid].topic, path)] = (n, first)

    def chunk(
        self,
        body: bytes,
        index_offsets: list[NDArray[np.int64]],
        pos: int,
        index_spans: tuple[tuple[int, int], ...] = (),
    ) -> None:
        opened = self.open_chunk(body, index_offsets, pos)
        if opened is not None:
            self.add_messages(*opened)

    def loose(self, raw: bytes, first: int, end: int) -> None:
        """A run of messages outside chunks, ``raw`` their records from file bytes
        ``first`` to ``end`` (other records in that range are not in ``raw``)."""
        loc = _locate(raw, None)
        if loc is not None:
            self.add_messages(raw, loc)

    def open_chunk(
        self,
        body: bytes,
        index_offsets: list[NDArray[np.int64]],
        pos: int,
        inflated: tuple[bytes | None, str] | None = None,
    ) -> tuple[bytes, _Located] | None:
        """Decompress (unless ``inflated`` is :func:`_inflate`'s answer already), check and
        locate the messages of a chunk; None (and a warning) if it is damaged."""
        raw, note = _inflate(body, pos) if inflated is None else inflated
        if raw is None:
            self.damage(note)
            return None
        offsets = np.concatenate(index_offsets) if index_offsets else None
        loc = _locate(raw, offsets)
        if loc is None:
            self.damage(f"chunk at byte {pos} has damaged records; skipped it")
            return None
        self.chunks_ok += 1
        return raw, loc

    def skip_warnings(self) -> list[str]:
        out = [
            f"{self.path}: topic {topic} skipped: message encoding {enc!r} is not json"
            for topic, enc in sorted(self.skipped_encodings.items())
        ]
        if self.unknown_channel:
            out.append(
                f"{self.path}: {self.unknown_channel} messages on undeclared channels skipped"
            )
        return out

    def unreadable_warnings(self) -> list[str]:
        out = [
            f"{self.path}: topic {topic} field {path}: {n} values are not finite numbers"
            f" (the first: {first}); skipped them"
            for (topic, path), (n, first) in sorted(self.not_numbers.items())
        ]
        if self.unreadable:
            out.append(f"{self.path}: {self.unreadable} messages are not valid JSON; skipped")
        return out

    def topic_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for cid, c in self.counts.items():
            topic = self.channels[cid].topic if cid in self.channels else f"<channel {cid}>"
            counts[topic] = counts.get(topic, 0) + c
        return counts

    def damage(self, what: str) -> None:
        self.damaged = True
        self.damage_notes.append(what)
        self.warnings.append(f"{self.path}: {what}")

    def result(self, summary: McapSummary | None) -> McapData:
        self.flush()
        self.collect()
        by_topic: dict[tuple[str, str], list[_Part]] = {}
        for (cid, p), parts in self.parts.items():
            by_topic.setdefault((self.channels[cid].topic, p), []).extend(parts)
        samples: list[FieldSamples] = []
        for (topic, p), parts in sorted(by_topic.items()):
            lt = np.concatenate([a for a, _, _ in parts])
            v = np.concatenate([b for _, b, _ in parts])
            back = int(np.count_nonzero(lt[1:] < np.maximum.accumulate(lt)[:-1])) if lt.size else 0
            if back:
                order = np.argsort(lt, kind="stable")
                lt, v = lt[order], v[order]
            samples.append(FieldSamples(topic, p, lt, v, back))
        self.warnings.extend(self.skip_warnings())
        self.warnings.extend(self.unreadable_warnings())
        return McapData(
            channels=dict(self.channels),
            samples=tuple(samples),
            message_counts=self.topic_counts(),
            warnings=tuple(self.warnings),
            summary=summary,
            damaged=self.damaged,
        )


def read_fields(path: str | Path, requests: Sequence[FieldRequest]) -> McapData:
    """Read the numeric JSON fields ``requests`` from every message of an MCAP file.

    Parameters
    ----------
    path
        The MCAP file.
    requests
        The fields to read.  A request with ``topic=None`` matches that field on any topic.

    Returns
    -------
    McapData
        One :class:`FieldSamples` per (topic, field) that had at least one numeric value,
        log_time in ns (ordered), values as float64 in the file's unit; message counts per
        topic; warnings for anything skipped.

    Raises
    ------
    BadInput
        The file is not MCAP (bad magic), or it is damaged before its first complete chunk.
    """
    p = Path(path)
    reader = _Reader(p, requests)
    with _walking(p, reader) as summary:
        data = reader.result(summary if not reader.damaged else None)
    _refuse_unread(p, reader)
    return data


@contextmanager
def _walking(p: Path, reader: _Reader) -> Iterator[McapSummary | None]:
    """Every data record of the file through ``reader`` (the summary's channels first);
    yields the summary, and shuts the reader's pool down however it ends."""
    try:
        with p.open("rb") as f:
            size = _check_magic(f, p)
            summary = _read_summary(f, size)
            if summary is not None:
                for ch in summary.channels.values():
                    reader.add_channel(ch)
            _read_data(f, size, reader)
        yield summary
    finally:
        reader.pool.shutdown(wait=True, cancel_futures=True)


def _refuse_unread(p: Path, reader: _Reader) -> None:
    """BadInput when the file is damaged before its first complete chunk."""
    if reader.damaged and reader.chunks_ok == 0 and not reader.counts:
        raise BadInput(f"{p}: damaged before its first complete chunk ({reader.damage_notes[0]})")


def _add_index(index: list[NDArray[np.int64]], body: bytes) -> list[NDArray[np.int64]]:
    """A message index record's offsets added to a chunk's; a damaged one voids them all."""
    try:
        (rl,) = struct.unpack_from("<I", body, 2)
        entries = np.frombuffer(body, dtype="<u8", count=rl // 8, offset=6)
        return [*index, entries[1::2].astype(np.int64)]
    except (struct.error, ValueError):
        return []


def _read_data(f: BinaryIO, size: int, reader: _Reader) -> None:  # noqa: C901 (the record walk: a branch per opcode and kind of damage)
    f.seek(len(MAGIC))
    pos = len(MAGIC)
    pending: tuple[bytes, int] | None = None
    pending_index: list[NDArray[np.int64]] = []
    pending_spans: list[tuple[int, int]] = []  # (byte, length) of its message index records
    loose: list[bytes] = []  # messages outside chunks (an unchunked file)
    loose_size = 0
    loose_first = loose_end = 0

    def finish_pending() -> None:
        nonlocal pending, pending_index, pending_spans
        if pending is not None:
            reader.chunk(pending[0], pending_index, pending[1], tuple(pending_spans))
        pending, pending_index, pending_spans = None, [], []

    def finish_loose() -> None:
        nonlocal loose, loose_size
        if loose:
            reader.loose(b"".join(loose), loose_first, loose_end)
        loose, loose_size = [], 0

    while True:
        head = f.read(9)
        if len(head) == 0:
            finish_pending()
            reader.damage(f"ends at byte {pos} without its data-end record (truncated)")
            break
        if len(head) < 9:
            finish_pending()
            reader.damage(
                f"truncated at byte {size}: a partial record header at byte {pos} skipped"
            )
            break
        op, ln = _REC.unpack(head)
        if pos + 9 + ln > size:
            finish_pending()
            what = "chunk" if op == OP_CHUNK else f"record (opcode 0x{op:02x})"
            kept = reader.chunks_ok
            reader.damage(
                f"truncated at byte {size}: incomplete {what} at byte {pos} skipped"
                f" ({size - pos} of {9 + ln} bytes present); kept {kept} complete chunks before it"
            )
            break
        if op == OP_MESSAGE_INDEX and pending is not None:
            pending_spans.append((pos, ln))
            pending_index = _add_index(pending_index, f.read(ln))
        elif op == OP_CHUNK:
            finish_pending()
            pending = (f.read(ln), pos)
        elif op == OP_MESSAGE:
            if not loose:
                loose_first = pos
            loose.append(head + f.read(ln))
            loose_size += 9 + ln
            loose_end = pos + 9 + ln
            if loose_size > _BATCH_BYTES:
                finish_loose()
        elif op == OP_CHANNEL:
            finish_pending()
            try:
                reader.add_channel(_parse_channel(f.read(ln)))
            except (struct.error, UnicodeDecodeError):
                reader.damage(f"channel record at byte {pos} is damaged; skipped it")
        elif op in (OP_DATA_END, OP_FOOTER):
            finish_pending()
            break
        else:
            finish_pending()
            f.seek(ln, 1)
        pos += 9 + ln
    finish_pending()
    finish_loose()


# --- reading in pieces, for bounded memory ---------------------------------------------------


@dataclass(frozen=True)
class Piece:
    """A chunk, or a run of messages outside chunks, that holds messages (found by :func:`scan`).

    ``number`` is the order in which :func:`read_fields` hands the pieces' messages on: the
    file's order, which decides the order of messages with equal log_time.
    """

    number: int
    pos: int  # byte of the chunk record / of the run's first message record
    end: int  # byte after the chunk record / after the run's last message record
    chunk: bool
    index_spans: tuple[tuple[int, int], ...]  # (byte, body length) of its message index records
    first_ns: dict[int, int]  # per channel id whose messages are read: its earliest log_time


@dataclass(frozen=True)
class McapScan:
    """What a pass over the file that decodes no values learns (:func:`scan`)."""

    channels: dict[int, McapChannel]  # as at the end of the file
    pieces: tuple[Piece, ...]  # undamaged, in file order
    present: frozenset[tuple[str, str]]  # (topic, path) with at least one numeric value
    message_counts: dict[str, int]  # by topic
    warnings: tuple[str, ...]  # what read_fields warns about, except unreadable JSON
    summary: McapSummary | None


_FEW = 64  # a channel with fewer messages in a chunk has its payloads joined in Python


class _Scanner(_Reader):
    """Walks the file as read_fields does, but parses no JSON unless needed to prove that a
    field holds a number: a field whose name is nowhere in a channel's payloads holds none."""

    def __init__(self, path: Path, requests: Sequence[FieldRequest]) -> None:
        super().__init__(path, requests)
        self.confirmed: set[tuple[int, str]] = set()
        self.found: list[Piece] = []
        self._at: tuple[int, int, bool, tuple[tuple[int, int], ...]] = (0, 0, True, ())
        self._needles = {p: json.dumps(p.split(".")[-1]).encode() for p in self.paths}

    def chunk(
        self,
        body: bytes,
        index_offsets: list[NDArray[np.int64]],
        pos: int,
        index_spans: tuple[tuple[int, int], ...] = (),
    ) -> None:
        self._at = (pos, pos + 9 + len(body), True, index_spans)
        super().chunk(body, index_offsets, pos, index_spans)

    def loose(self, raw: bytes, first: int, end: int) -> None:
        self._at = (first, end, False, ())
        super().loose(raw, first, end)

    def add_messages(self, raw: bytes, loc: _Located) -> None:
        if loc.offsets.size == 0:
            return
        number = self.pieces_seen
        self.pieces_seen += 1
        first: dict[int, int] = {}
        todo: dict[int, list[str]] = {}
        for cid in self.count(loc):
            first[cid] = int(loc.log_times[loc.channel_ids == cid].min())
            paths = [p for p in self.wanted(cid) if (cid, p) not in self.confirmed]
            if paths:
                todo[cid] = paths
        if todo:
            self._prove(raw, loc, todo)
        pos, end, is_chunk, spans = self._at
        self.found.append(Piece(number, pos, end, is_chunk, spans, first))

    def _prove(self, raw: bytes, loc: _Located, todo: dict[int, list[str]]) -> None:
        """Confirm the (channel, path) of ``todo`` that hold a number in this chunk."""
        # a key may be spelled with escapes: then parse to be sure (binary headers may hold
        # those two bytes too: a needless parse, never a wrong answer)
        escaped = b"\\u" in raw
        needles = {p for ps in todo.values() for p in ps}
        present = {p for p in needles if escaped or self._needles[p] in raw}
        todo = {c: [p for p in ps if p in present] for c, ps in todo.items()}
        todo = {c: ps for c, ps in todo.items() if ps}
        if not todo:
            return
        for cid, paths in todo.items():
            sel = (loc.channel_ids == cid) & (loc.lengths > _MSG_HEADER - 9 + 1)
            starts = loc.offsets[sel] + _MSG_HEADER
            ends = loc.offsets[sel] + 9 + loc.lengths[sel]
            n = int(starts.size)
            if n == 0:
                continue
            if n < _FEW:
                text = b"".join(
                    raw[s:e] + b"\n" for s, e in zip(starts.tolist(), ends.tolist(), strict=True)
                )
            else:
                text = _ndjson(raw, starts, ends)
            esc = escaped and b"\\u" in text
            maybe = [p for p in paths if esc or self._needles[p] in text]
            if not maybe:
                continue
            values, _bad = _parse_batch(text, n, self.schema, self.paths)
            for p in maybe:
                if not np.isnan(values[p]).all():
                    self.confirmed.add((cid, p))


def scan(path: str | Path, requests: Sequence[FieldRequest]) -> McapScan:
    """Walk an MCAP file without keeping any values: its pieces, channels, counts, damage.

    Decompresses every chunk (to find its messages and their earliest log_time per channel)
    but parses JSON only where a requested field's name occurs, until it has proved that the
    field holds a number on that channel.  Memory does not grow with the file.

    Raises
    ------
    BadInput
        As :func:`read_fields`.
    """
    p = Path(path)
    scanner = _Scanner(p, requests)
    with _walking(p, scanner) as summary:
        pass  # the scanner has seen every record: nothing to collect
    _refuse_unread(p, scanner)
    present = frozenset((scanner.channels[c].topic, path) for c, path in scanner.confirmed)
    return McapScan(
        channels=dict(scanner.channels),
        pieces=tuple(scanner.found),
        present=present,
        message_counts=scanner.topic_counts(),
        warnings=(*scanner.warnings, *scanner.skip_warnings()),
        summary=summary if not scanner.damaged else None,
    )


class _Counter(_Reader):
    """Counts the numeric values per (channel, path) and keeps none of them."""

    def __init__(self, path: Path, requests: Sequence[FieldRequest]) -> None:
        super().__init__(path, requests)
        self.n: dict[tuple[int, str], int] = {}

    def collect(self) -> None:
        super().collect()
        for key, parts in self.parts.items():
            self.n[key] = self.n.get(key, 0) + sum(a.size for a, _, _ in parts)
        self.parts.clear()


def count_samples(path: str | Path, requests: Sequence[FieldRequest]) -> dict[tuple[str, str], int]:
    """Numeric values per (topic, path) of ``requests`` in the whole file, in bounded memory
    (a full read of the requested topics: for choosing between topics that share a field)."""
    p = Path(path)
    counter = _Counter(p, requests)
    with _walking(p, counter):
        counter.flush()
        counter.collect()
    out: dict[tuple[str, str], int] = {}
    for (cid, path_), n in counter.n.items():
        key = (counter.channels[cid].topic, path_)
        out[key] = out.get(key, 0) + n
    return out


_Fetched = tuple[list[NDArray[np.int64]], tuple[bytes | None, str]]


class PieceReader:
    """Reads the pieces of a scanned MCAP file in any order, values as read_fields reads them.

    ``read`` hands a piece to the bulk parser (which may still be working on it); ``sync``
    waits for everything read so far and returns it, per (channel id, path):
    (log_time ns, value, piece number) in each piece's message order.
    """

    def __init__(
        self,
        path: str | Path,
        requests: Sequence[FieldRequest],
        found: McapScan,
        keep: set[tuple[str, str]] | None = None,
    ):
        self.path = Path(path)
        self._reader = _Reader(self.path, requests)
        self._reader.keep = keep  # (topic, path) whose values are wanted; None: all
        for ch in found.channels.values():
            self._reader.add_channel(ch)
        # the channels were chosen by their topics in the scan: a record read again (or a
        # summary that disagrees with it) must not rename one under the chosen keys
        self._reader.fixed_channels = True
        self._f: BinaryIO = self.path.open("rb")
        self._g: BinaryIO = self.path.open("rb")  # the decompressing thread's own handle
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="amtlog-inflate")
        # piece number -> the job fetching and decompressing the run of pieces it is in
        self._ahead: dict[int, Future[dict[int, _Fetched]]] = {}
        self._left: dict[Future[dict[int, _Fetched]], int] = {}  # its pieces not yet read
        # chunks opened and checked, not yet handed to the parser (see _hand_on)
        self._opened: list[tuple[int, bytes, _Located]] = []
        self._opened_bytes = 0

    @staticmethod
    def _fetch(piece: Piece, f: BinaryIO) -> tuple[list[NDArray[np.int64]], bytes]:
        """A chunk's message index offsets and its record body."""
        f.seek(piece.pos)
        _op, ln = _REC.unpack(f.read(9))
        body = f.read(ln)
        index: list[NDArray[np.int64]] = []
        for pos, n in piece.index_spans:
            f.seek(pos + 9)
            index = _add_index(index, f.read(n))
        return index, body

    def _fetch_inflated(self, pieces: Sequence[Piece]) -> dict[int, _Fetched]:
        out: dict[int, _Fetched] = {}
        for piece in pieces:
            index, body = self._fetch(piece, self._g)
            out[piece.number] = (index, _inflate(body, piece.pos))
        return out

    def read(self, piece: Piece, then: Piece | None = None, ahead: Sequence[Piece] = ()) -> None:
        """Read ``piece``; the pieces read next (``ahead`` in the order they will be read, or
        just ``then``) are decompressed meanwhile.

        The worker takes runs of chunks of at least :data:`_AHEAD_BYTES` at a time: handing
        it one small chunk at a time (16 KiB, as a logger that flushes often writes them)
        cost more in thread switches than the decompression it moved.
        """
        r, f = self._reader, self._f
        r.piece = piece.number
        if piece.chunk:
            job = self._ahead.pop(piece.number, None)
            if job is not None:
                index, inflated = job.result()[piece.number]
                body = b""
            else:
                index, body = self._fetch(piece, f)
                inflated = None
            if job is not None:
                self._left[job] -= 1
                if not self._left[job]:
                    del self._left[job]
            nxt = list(ahead) if ahead else ([then] if then is not None else [])
            # at most two runs in flight: the next one starts while this one is being read
            k = 0
            while k < len(nxt) and nxt[k].number in self._ahead:
                k += 1
            if len(self._left) < 2 and k < len(nxt) and nxt[k].chunk:
                run: list[Piece] = []
                size = 0
                for pc in nxt[k:]:
                    if not pc.chunk or pc.number in self._ahead or size >= _AHEAD_BYTES:
                        break
                    run.append(pc)
                    size += pc.end - pc.pos
                fut = self._pool.submit(self._fetch_inflated, run)
                self._left[fut] = len(run)
                for pc in run:
                    self._ahead[pc.number] = fut
            opened = r.open_chunk(body, index, piece.pos, inflated)
            if opened is not None and opened[1].offsets.size:
                self._opened.append((piece.number, *opened))
                self._opened_bytes += len(opened[0])
                if self._opened_bytes >= _AHEAD_BYTES:
                    self._hand_on()
            return
        self._hand_on()
        f.seek(piece.pos)
        recs: list[bytes] = []
        pos = piece.pos
        while pos < piece.end:
            head = f.read(9)
            op, ln = _REC.unpack(head)
            if op == OP_MESSAGE:
                recs.append(head + f.read(ln))
            else:
                f.seek(ln, 1)
            pos += 9 + ln
        r.loose(b"".join(recs), piece.pos, piece.end)

    def _hand_on(self) -> None:
        """The chunks opened since the last call, to the parser's batch as one piece of
        joined chunks, each message with its own piece number: per-chunk array work was
        most of the time on small chunks."""
        opened, self._opened, self._opened_bytes = self._opened, [], 0
        if len(opened) == 1:
            self._reader.piece = opened[0][0]
            self._reader.add_messages(opened[0][1], opened[0][2])
        elif opened:
            raws = [raw for _n, raw, _loc in opened]
            bases = np.cumsum([0, *(len(raw) for raw in raws[:-1])]).tolist()
            locs = [loc for _n, _raw, loc in opened]
            joined = _Located(
                np.concatenate([loc.offsets + b for loc, b in zip(locs, bases, strict=True)]),
                np.concatenate([loc.lengths for loc in locs]),
                np.concatenate([loc.channel_ids for loc in locs]),
                np.concatenate([loc.log_times for loc in locs]),
                [rec for loc in locs for rec in loc.others],
            )
            numbers = np.repeat(
                np.array([n for n, _raw, _loc in opened], dtype=np.int64),
                [loc.offsets.size for loc in locs],
            )
            self._reader.add_joined(b"".join(raws), joined, numbers)

    def sync(self) -> dict[tuple[int, str], list[_Part]]:
        r = self._reader
        self._hand_on()
        r.flush()
        r.collect()
        parts, r.parts = r.parts, {}
        return parts

    @property
    def unreadable_warnings(self) -> list[str]:
        return self._reader.unreadable_warnings()

    @property
    def damage_warnings(self) -> list[str]:
        """Pieces found damaged while reading (after :func:`index_scan`, which opens only
        the chunks it must; never after :func:`scan`, which leaves damaged pieces out)."""
        return [f"{self.path}: {note}" for note in self._reader.damage_notes]

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._ahead.clear()
        self._left.clear()
        self._f.close()
        self._g.close()
        self._reader.pool.shutdown(wait=True, cancel_futures=True)


# --- planning from the summary, without a first pass ------------------------------------------


@dataclass(frozen=True)
class _IndexedChunk:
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


def _indexed_chunks(f: BinaryIO, size: int) -> list[_IndexedChunk] | None:  # noqa: C901 (the index walk: a branch per kind of damage)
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
                channels.add(_parse_channel(body).id)
        if stats is None or not index or len(index) != stats[1]:
            return None
        chunks: list[_IndexedChunk] = []
        counts: dict[int, int] = {}
        last = len(MAGIC)
        for start, pos, length, offsets in sorted(index, key=lambda c: c[1]):
            if pos < last or pos + length > size:
                return None
            f.seek(pos)
            head = f.read(25)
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
                f.seek(off)
                head = f.read(15)
                if len(head) < 15:
                    return None
                op, ln, cid_rec, rl = struct.unpack_from("<BQHI", head, 0)
                if op != OP_MESSAGE_INDEX or cid_rec != cid or ln != 6 + rl or rl % 16:
                    return None
                last = off + 9 + ln
                if rl:
                    spans[cid] = (off, ln, rl // 16)
                    counts[cid] = counts.get(cid, 0) + rl // 16
            chunks.append(_IndexedChunk(pos, pos + length, start, spans))
    except (struct.error, UnicodeDecodeError):
        return None
    if last > size or sum(counts.values()) != stats[0]:
        return None
    if stats[4] and {c: n for c, n in stats[4].items() if n} != counts:
        return None
    return chunks


class _Prover(_Reader):
    """Proves which (channel, path) hold a number, reading only what it must.

    A chunk is decompressed only while some (channel, path) in it is unproved.  A field
    whose name is nowhere in the chunk holds no number there.  Else the payloads of some
    channels are joined (one per line) and searched: for a channel that may hold the field,
    directly; for the others by counting.  ``"name`` cannot overlap itself, so its count in
    the chunk equals the sum of its counts in the payloads, the headers and the bytes that
    straddle them: when the joined channels account for every occurrence, the rest hold
    none.  Messages are parsed only where the name occurs in a channel that may hold it.
    """

    def __init__(self, path: Path, requests: Sequence[FieldRequest]) -> None:
        super().__init__(path, requests)
        names = {p: json.dumps(p.split(".")[-1], ensure_ascii=False) for p in self.paths}
        # searched as "name without its closing quote: frequent in JSON, a poor byte to skip on
        self._open = {p: n[:-1].encode() for p, n in names.items()}
        self._countable = {p: '"' not in n[1:-1] and "\\" not in n for p, n in names.items()}

    def prove(self, f: BinaryIO, chunks: Sequence[_IndexedChunk]) -> set[tuple[int, str]] | None:
        """The (channel id, path) with a number; ``None`` if a chunk it had to open is damaged
        (the full pass then says what a reader of the whole file says about it)."""
        todo = {(c, p) for ch in chunks for c in ch.spans for p in self.wanted(c)}
        present: set[tuple[int, str]] = set()

        def unproved(ch: _IndexedChunk) -> dict[int, list[str]]:
            here = {c: [p for p in self.wanted(c) if (c, p) in todo] for c in ch.spans}
            return {c: ps for c, ps in here.items() if ps}

        def run_from(i: int) -> tuple[list[int], int]:
            """The chunks from the i-th on that hold something unproved, of at least
            _AHEAD_BYTES together (one job for the worker: one job per small chunk cost more
            in thread switches than the decompression it moved); and where it stopped."""
            run: list[int] = []
            size = 0
            while i < len(chunks) and size < _AHEAD_BYTES:
                if unproved(chunks[i]):
                    run.append(i)
                    size += chunks[i].end - chunks[i].pos
                i += 1
            return run, i

        with self.path.open("rb") as g:  # the worker's own handle: it reads while f is used

            def fetch(run: list[int]) -> list[tuple[bytes, bytes | None]]:
                out = []
                for j in run:
                    ch = chunks[j]
                    g.seek(ch.pos + 9)
                    body = g.read(ch.end - ch.pos - 9)
                    out.append((body, self._decompressed(body)))
                return out

            run, nxt = run_from(0)
            ahead = self.pool.submit(fetch, run) if run else None
            while ahead is not None:
                got = ahead.result()
                this = run
                # the next run decompresses while this one is searched
                run, nxt = run_from(nxt)
                ahead = self.pool.submit(fetch, run) if run else None
                for j, (body, raw) in zip(this, got, strict=True):
                    ch = chunks[j]
                    here = unproved(ch)  # fewer than when it was fetched, maybe none
                    if not here:
                        continue
                    if raw is None:
                        return None
                    found = self._prove_chunk(f, raw, ch, here)
                    if found is None:
                        return None
                    if found:
                        # a number counts only from a chunk the read will keep
                        index = [self._offsets(f, span) for span in ch.spans.values()]
                        if self.open_chunk(body, index, ch.pos) is None:
                            return None
                        todo -= found
                        present |= found
        return present

    def _prove_chunk(
        self, f: BinaryIO, raw: bytes, ch: _IndexedChunk, here: dict[int, list[str]]
    ) -> set[tuple[int, str]] | None:
        spans: dict[int, tuple[NDArray[np.int64], NDArray[np.int64]]] = {}
        for cid in ch.spans:
            got = self._payload_spans(f, raw, ch.spans[cid])
            if got is None:
                return None
            spans[cid] = got
        escaped = self._escaped(raw, spans)  # a key may be spelled with escapes there
        live = {p for ps in here.values() for p in ps}
        live = {p for p in live if self._open[p] in raw or any(p in here[c] for c in escaped)}
        if not live:
            return set()
        may = {p: {c for c, ps in here.items() if p in ps} for p in live}  # unproved
        size = {c: int((e - s).sum()) for c, (s, e) in spans.items()}
        joined = self._choose_joined(size, may, bool(escaped))
        texts: dict[int, bytes] = {}

        def text(cid: int) -> bytes:
            if cid not in texts:
                s, e = spans[cid]
                texts[cid] = b"\n".join(
                    [raw[a:b] for a, b in zip(s.tolist(), e.tolist(), strict=True)]
                )
            return texts[cid]

        search: dict[int, set[str]] = {}  # channel -> paths to look for in its payloads
        for p, cs in may.items():
            rest = cs - joined
            if rest & escaped:
                rest = set()  # parsed, not counted
            if rest:
                total = raw.count(self._open[p])
                if total != sum(text(c).count(self._open[p]) for c in joined):
                    rest = set()  # the count does not prove it: look at them too
            for c in cs - rest:
                search.setdefault(c, set()).add(p)
        found: set[tuple[int, str]] = set()
        for cid, paths in search.items():
            t = text(cid)
            starts, ends = spans[cid]
            esc = cid in escaped
            maybe = sorted(p for p in paths if esc or self._open[p] in t)
            if maybe:
                ndjson = _ndjson(raw, starts, ends)
                values, _bad = _parse_batch(ndjson, int(starts.size), self.schema, self.paths)
                found |= {(cid, p) for p in maybe if not np.isnan(values[p]).all()}
        return found

    @staticmethod
    def _escaped(
        raw: bytes, spans: dict[int, tuple[NDArray[np.int64], NDArray[np.int64]]]
    ) -> set[int]:
        """The channels with a ``\\u`` in a payload: not in the binary headers, where those
        two bytes turn up by chance."""
        hit = raw.find(b"\\u")
        if hit < 0:
            return set()
        cids = np.concatenate([np.full(s.size, c, dtype=np.int64) for c, (s, _e) in spans.items()])
        starts = np.concatenate([s for s, _e in spans.values()])
        ends = np.concatenate([e for _s, e in spans.values()])
        order = np.argsort(starts)
        cids, starts, ends = cids[order], starts[order], ends[order]
        out: set[int] = set()
        for _ in range(64):
            k = int(np.searchsorted(starts, hit, side="right")) - 1
            if k >= 0 and hit < ends[k]:
                out.add(int(cids[k]))
            hit = raw.find(b"\\u", hit + 1)
            if hit < 0:
                return out
        return set(spans)  # many: as good as everywhere

    def _choose_joined(
        self, size: dict[int, int], may: dict[str, set[int]], escaped: bool
    ) -> set[int]:
        """The channels with the fewest payload bytes to join such that every field is, on
        every channel that may hold it, either looked for or proved absent by counting."""
        everything: set[int] = set().union(*may.values())
        cids = list(size)
        if escaped or len(cids) > 10 or not all(self._countable[p] for p in may):
            return everything
        best, best_n = everything, sum(size[c] for c in everything)
        for mask in range(1 << len(cids)):
            sub = {c for i, c in enumerate(cids) if mask >> i & 1}
            n = sum(size[c] for c in sub)
            if n < best_n and all(cs <= sub or set(cids) - cs <= sub for cs in may.values()):
                best, best_n = sub, n
        return best

    def _decompressed(self, body: bytes) -> bytes | None:
        try:
            _start, _end, usize, _crc, clen = struct.unpack_from("<QQQII", body, 0)
            comp = bytes(body[32 : 32 + clen]).decode("utf-8")
            (dlen,) = struct.unpack_from("<Q", body, 32 + clen)
            data = body[40 + clen : 40 + clen + dlen]
            raw = _decompress(comp, data, usize) if len(data) == dlen else b""
        except Exception:  # any decoder error: a damaged chunk
            return None
        # the CRC is checked only in a chunk that proves a field (the read checks the rest)
        return raw if len(raw) == usize else None

    @staticmethod
    def _offsets(f: BinaryIO, span: tuple[int, int, int]) -> NDArray[np.int64]:
        f.seek(span[0] + 9)
        body = f.read(span[1])
        entries = np.frombuffer(body, dtype="<u8", count=2 * span[2], offset=6)
        return entries[1::2].astype(np.int64)

    def _payload_spans(
        self, f: BinaryIO, raw: bytes, span: tuple[int, int, int]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
        """(start, end) bytes of a channel's payloads in this chunk, as the read selects
        them; ``None`` if its message index does not fit the chunk."""
        offsets = np.sort(self._offsets(f, span))
        if offsets[0] < 0 or offsets[-1] > len(raw) - _MSG_HEADER:
            return None
        if np.any(np.frombuffer(raw, dtype=np.uint8)[offsets] != OP_MESSAGE):
            return None
        lengths = _gather(raw, offsets + 1, "<u8")
        if np.any(lengths < _MSG_HEADER - 9) or np.any(lengths > len(raw)):
            return None  # (before the sum below can wrap around)
        ends = offsets + 9 + lengths
        if np.any(ends > len(raw)):
            return None
        if np.any(ends[:-1] > offsets[1:]):
            return None
        sel = lengths > _MSG_HEADER - 9 + 1
        return offsets[sel] + _MSG_HEADER, ends[sel]


def _records_reach(f: BinaryIO, start: int, target: int) -> bool:
    """Whether the records from byte ``start`` tile the file up to byte ``target`` (the
    first chunk): a damaged length there makes the record walk of :func:`read_fields` stop,
    so the index must not read past it either."""
    pos = start
    while pos < target:
        f.seek(pos)
        head = f.read(9)
        if len(head) < 9:
            return False
        pos += 9 + _REC.unpack(head)[1]
    return pos == target


def index_scan(path: str | Path, requests: Sequence[FieldRequest]) -> McapScan | None:
    """What :func:`scan` finds, learnt from the summary section wherever it can be.

    The pieces, their earliest log_time (a chunk index's message_start_time, a lower bound
    for every message in the chunk), the channels and the message counts come from the
    summary; which fields hold a number is proved by reading chunks only until every
    requested (channel, field) is proved (a field that never holds one is looked for in
    every chunk, but the chunk is only decompressed and searched for the field's name).
    Damage in a chunk that was not opened is found by the read, not here.

    Returns
    -------
    McapScan or None
        ``None`` when the file has no complete summary with chunk indexes, when the summary
        and the records disagree, or when a chunk that had to be opened is damaged: then
        only :func:`scan` is exact.
    """
    p = Path(path)
    prover = _Prover(p, requests)
    try:
        with p.open("rb") as f:
            size = _check_magic(f, p)
            summary = _read_summary(f, size)
            chunks = _indexed_chunks(f, size) if summary is not None else None
            if summary is None or chunks is None:
                return None
            if chunks and not _records_reach(f, len(MCAP_MAGIC), chunks[0].pos):
                return None  # a damaged header (or schema, channel) record: scan says so
            for channel in summary.channels.values():
                prover.add_channel(channel)
            present = prover.prove(f, chunks)
            if present is None:
                return None
            if any(prover.channels.get(c) != ch for c, ch in summary.channels.items()):
                return None  # a chunk's channel record disagrees with the summary's
    finally:
        prover.pool.shutdown(wait=True, cancel_futures=True)
    pieces = tuple(
        Piece(
            number=i,
            pos=ch.pos,
            end=ch.end,
            chunk=True,
            index_spans=tuple((pos, ln) for pos, ln, _n in ch.spans.values()),
            first_ns={c: ch.start_ns for c in ch.spans if prover.wanted(c)},
        )
        for i, ch in enumerate(chunks)
    )
    for ch in chunks:
        for c, (_pos, _ln, n) in ch.spans.items():
            prover.counts[c] = prover.counts.get(c, 0) + n
    return McapScan(
        channels=dict(prover.channels),
        pieces=pieces,
        present=frozenset((prover.channels[c].topic, path_) for c, path_ in present),
        message_counts=prover.topic_counts(),
        warnings=(*prover.warnings, *prover.skip_warnings()),
        summary=summary,
    )
