"""The data section of an MCAP file: its record walk, and the messages inside each chunk.

The file is walked record by record at the top level only (a few hundred chunks,
:func:`read_data`); each chunk is decompressed in one call (:func:`inflate`) and the
messages inside it are located with numpy (:func:`locate`: from the chunk's message indexes
when the writer left them, else by walking the chunk).  :func:`ndjson` joins payloads, one a
line, for the bulk parser (:mod:`amtlog.io.mcap.decode`).

Damage: a record that runs past the end of the file (a truncated recording) ends the walk;
a chunk that does not decompress or fails its CRC is reported to the reader and skipped.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

from amtlog.io.mcap.summary import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    REC,
    parse_channel,
)

if TYPE_CHECKING:
    from amtlog.io.mcap.reader import Walk

MSG_HEADER = 31  # opcode(1) length(8) channel_id(2) sequence(4) log_time(8) publish_time(8)
BATCH_BYTES = 8 * 1024 * 1024  # NDJSON handed to polars at once: bounds memory per read
AHEAD_BYTES = 512 * 1024  # (compressed) chunk bytes a worker fetches and decompresses in one job


# --- locating messages inside a chunk --------------------------------------------------------


def gather(raw: bytes, pos: NDArray[np.int64], dtype: str) -> NDArray[np.int64]:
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
class Located:
    """The messages of a chunk (or of a run of messages outside chunks), found in its bytes."""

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
    unpack = REC.unpack_from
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


def _chain(
    raw: bytes, others: list[tuple[int, bytes]], stops: NDArray[np.int64] | None = None
) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """What ``_walk(raw, 0, len(raw), others)`` finds, as (offsets, lengths) arrays, with
    numpy instead of a Python step per record (a file without message indexes has every
    chunk walked, twice: by the scan and by the read).

    The walk is a chain: each record's successor is at its offset + 9 + its length.  Every
    byte that could start a message record (the opcode, a length that stays in the chunk,
    a successor that could start one too or is the end) is a candidate, and where a
    candidate's successor is the next candidate the chain runs through both.  The chain is
    followed from byte 0 run by run; any record it reaches that is not a candidate (a
    schema or channel record, the last message before one, damage) is walked in Python as
    ``_walk`` walks it.  A candidate the chain does not reach (an opcode byte inside a
    header) splits a run, costing one more step, never a wrong record.

    ``stops`` (ascending byte positions, the starts of the chunks after the first when
    ``raw`` is several chunks joined): ``None`` too if a record runs across one, as a walk
    of each chunk alone would find it running past its chunk's end.
    """
    n = len(raw)
    arr = np.frombuffer(raw, dtype=np.uint8)
    cand = np.flatnonzero(arr[: max(n - 8, 0)] == OP_MESSAGE)
    lens = gather(raw, cand + 1, "<u8")
    ok = (lens >= 0) & (lens <= n - 9 - cand)  # in the chunk (and no wrap-around)
    cand, lens = cand[ok], lens[ok]
    nxt = cand + 9 + lens
    k = np.searchsorted(cand, nxt)
    hit = k < cand.size
    hit[hit] = cand[k[hit]] == nxt[hit]
    keep = hit | (nxt == n)
    cand, lens, nxt = cand[keep], lens[keep], nxt[keep]
    m = int(cand.size)
    # run ends: candidates whose successor is not the next candidate
    ends = np.flatnonzero(nxt[:-1] != cand[1:]) if m else cand
    ends = np.append(ends, m - 1).tolist() if m else []
    spans: list[tuple[int, int]] = []  # runs of candidates [a, b)
    single: list[tuple[int, int, int]] = []  # (place among the runs, offset, length)
    unpack = REC.unpack_from
    off = 0
    while off < n:
        i = int(np.searchsorted(cand, off)) if m else 0
        if i < m and int(cand[i]) == off:
            r = ends[int(np.searchsorted(ends, i))]
            spans.append((i, r + 1))
            off = int(nxt[r])
            continue
        if off + 9 > n:
            return None
        op, ln = unpack(raw, off)
        if off + 9 + ln > n:
            return None
        if _straddles(stops, np.array([off]), np.array([off + 9 + ln])):
            return None
        if op == OP_MESSAGE:
            single.append((len(spans), off, ln))
        elif op in (OP_CHANNEL, OP_SCHEMA):
            others.append((op, raw[off + 9 : off + 9 + ln]))
        off += 9 + ln
    if spans:
        a_b = np.concatenate([np.arange(a, b) for a, b in spans])
        if _straddles(stops, cand[a_b], nxt[a_b]):
            return None
    if not single and len(spans) == 1:
        a, b = spans[0]
        return cand[a:b], lens[a:b]
    offs: list[NDArray[np.int64]] = []
    lns: list[NDArray[np.int64]] = []
    j = 0
    for place in range(len(spans) + 1):
        while j < len(single) and single[j][0] == place:
            offs.append(np.array([single[j][1]], dtype=np.int64))
            lns.append(np.array([single[j][2]], dtype=np.int64))
            j += 1
        if place < len(spans):
            a, b = spans[place]
            offs.append(cand[a:b])
            lns.append(lens[a:b])
    if not offs:
        e = np.empty(0, dtype=np.int64)
        return e, e.copy()
    return np.concatenate(offs), np.concatenate(lns)


def _straddles(
    stops: NDArray[np.int64] | None, starts: NDArray[np.int64], ends: NDArray[np.int64]
) -> bool:
    """Whether a record from ``starts`` to ``ends`` has one of ``stops`` strictly inside."""
    if stops is None or stops.size == 0:
        return False
    k = np.searchsorted(stops, starts, side="right")
    inside = k < stops.size
    return bool(np.any(stops[k[inside]] < ends[inside]))


def locate(raw: bytes, index_offsets: NDArray[np.int64] | None) -> Located | None:
    """Find every message record in a decompressed chunk; ``None`` if the chunk is damaged."""
    if index_offsets is not None and index_offsets.size:
        loc = _located_from_index(raw, np.sort(index_offsets))
        if loc is not None:
            return loc
    others: list[tuple[int, bytes]] = []
    found = _chain(raw, others)
    if found is None:
        return None
    return _with_headers(raw, found[0], found[1], others)


def locate_many(
    raws: Sequence[bytes], indexes: Sequence[NDArray[np.int64] | None]
) -> tuple[bytes, Located, NDArray[np.int64]] | None:
    """The messages of several chunks (their data ``raws``, the offsets of their message
    indexes or None) found at once: (the data joined, their messages in it, the chunk of
    each message).  Exactly what :func:`locate` finds in each, the offsets moved by the
    chunk's place; ``None`` where a chunk is not plain (damaged, an index that is not
    complete, some chunks with an index and some without): then each is located alone.

    On small chunks (a logger that flushes often writes 16 KiB ones) the numpy calls per
    chunk were most of the reading.
    """
    if not raws:
        return None
    sizes = np.array([len(r) for r in raws], dtype=np.int64)
    bases = np.concatenate(([0], np.cumsum(sizes)[:-1])).astype(np.int64)
    joined = b"".join(raws)
    have = [ix is not None and ix.size > 0 for ix in indexes]
    others: list[tuple[int, bytes]] = []
    if not any(have):
        found = _chain(joined, others, bases[1:])
        if found is None:
            return None
        offsets, lengths = found
        loc = _with_headers(joined, offsets, lengths, others)
    elif all(have):
        loc = _located_from_indexes(joined, sizes, bases, indexes, others)
    else:
        return None
    if loc is None:
        return None
    chunk = np.searchsorted(bases, loc.offsets, side="right") - 1
    return joined, loc, chunk


def _located_from_indexes(
    joined: bytes,
    sizes: NDArray[np.int64],
    bases: NDArray[np.int64],
    indexes: Sequence[NDArray[np.int64] | None],
    others: list[tuple[int, bytes]],
) -> Located | None:
    """:func:`_located_from_index` of every chunk at once; ``None`` if it fails on any."""
    counts = np.array([ix.size for ix in indexes if ix is not None], dtype=np.int64)
    which = np.repeat(np.arange(sizes.size), counts)
    lo, n = bases[which], sizes[which]
    rel = np.concatenate([ix for ix in indexes if ix is not None])
    if np.any(rel < 0) or np.any(rel > n - MSG_HEADER):
        return None
    # each chunk's offsets lie in its own range, so one sort sorts each chunk's
    order = np.argsort(rel + lo, kind="stable")
    offsets, which, lo, n = (rel + lo)[order], which[order], lo[order], n[order]
    hi = lo + n
    if np.any(offsets[1:] == offsets[:-1]):
        return None
    if np.any(np.frombuffer(joined, dtype=np.uint8)[offsets] != OP_MESSAGE):
        return None
    lengths = gather(joined, offsets + 1, "<u8")
    if np.any(lengths < 0) or np.any(lengths > n):
        return None
    ends = offsets + 9 + lengths
    if np.any(ends > hi) or np.any(ends[:-1] > offsets[1:]):
        return None
    # the regions between a chunk's indexed messages (and before its first, after its
    # last) must hold no message
    last = np.ones(offsets.size, dtype=bool)
    last[:-1] = which[1:] != which[:-1]
    after = np.empty_like(offsets)
    after[:-1] = offsets[1:]
    after[last] = hi[last]
    first = np.flatnonzero(np.concatenate(([True], last[:-1])))
    gap_from = np.concatenate((bases[which[first]], ends))
    gap_to = np.concatenate((offsets[first], after))
    holes = np.flatnonzero(gap_from != gap_to)
    if holes.size:
        hole_chunk = np.concatenate((which[first], which))[holes]
        if int(np.bincount(hole_chunk).max()) > 64:
            return None  # unusual layout: as _located_from_index, let the walk decide
        holes = holes[np.argsort(gap_from[holes], kind="stable")]
        for h in holes.tolist():
            found = _walk(joined, int(gap_from[h]), int(gap_to[h]), others)
            if found is None or found:
                return None
    return _with_headers(joined, offsets, lengths, others)


def _with_headers(
    raw: bytes,
    offsets: NDArray[np.int64],
    lengths: NDArray[np.int64],
    others: list[tuple[int, bytes]],
) -> Located | None:
    if np.any(lengths < MSG_HEADER - 9):
        return None
    cids = gather(raw, offsets + 9, "<u2")
    lts = gather(raw, offsets + 15, "<u8")
    # a log_time of 2^63 ns or more (292 years after 1970) wraps negative in int64: it is as
    # absurd as 2^63 - 1, which the readers drop as lying beyond the longest recording
    lts[lts < 0] = np.iinfo(np.int64).max
    return Located(offsets, lengths, cids, lts, others)


def _located_from_index(raw: bytes, offsets: NDArray[np.int64]) -> Located | None:
    """Use the chunk's message indexes; check they cover every message, else give up (None)."""
    n = len(raw)
    if offsets[0] < 0 or offsets[-1] > n - MSG_HEADER or np.any(offsets[1:] == offsets[:-1]):
        return None
    if np.any(np.frombuffer(raw, dtype=np.uint8)[offsets] != OP_MESSAGE):
        return None
    lengths = gather(raw, offsets + 1, "<u8")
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


def ndjson(raw: bytes, starts: NDArray[np.int64], ends: NDArray[np.int64]) -> bytes:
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
    """A chunk's records, decompressed (``size``: their length as the chunk states it)."""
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


def inflate(body: bytes, pos: int, crc: bool = True) -> tuple[bytes | None, str]:
    """A chunk record's body decompressed and checked: (data, "") or (None, what is wrong);
    its CRC is checked unless ``crc`` is False (its size always).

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
    if len(raw) != usize or (crc and ucrc and zlib.crc32(raw) != ucrc):
        return None, f"chunk at byte {pos} fails its size or CRC check; skipped it"
    return raw, ""


def add_index(index: list[NDArray[np.int64]], body: bytes) -> list[NDArray[np.int64]]:
    """A message index record's offsets added to a chunk's; a damaged one voids them all."""
    try:
        (rl,) = struct.unpack_from("<I", body, 2)
        entries = np.frombuffer(body, dtype="<u8", count=rl // 8, offset=6)
        return [*index, entries[1::2].astype(np.int64)]
    except (struct.error, ValueError):
        return []


def read_data(f: BinaryIO, size: int, reader: Walk) -> None:  # noqa: C901 (the record walk: a branch per opcode and kind of damage)
    """Walk the data section's records: each chunk (with its message indexes) and each run
    of messages outside chunks to ``reader``, channel records to it too, damage reported."""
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
        op, ln = REC.unpack(head)
        if pos + 9 + ln > size:
            finish_pending()
            what = "chunk" if op == OP_CHUNK else f"record (opcode 0x{op:02x})"
            reader.flush()
            kept = reader.chunks_ok
            reader.damage(
                f"truncated at byte {size}: incomplete {what} at byte {pos} skipped"
                f" ({size - pos} of {9 + ln} bytes present); kept {kept} complete chunks before it"
            )
            break
        if op == OP_MESSAGE_INDEX and pending is not None:
            pending_spans.append((pos, ln))
            pending_index = add_index(pending_index, f.read(ln))
        elif op == OP_CHUNK:
            finish_pending()
            pending = (f.read(ln), pos)
        elif op == OP_MESSAGE:
            if not loose:
                loose_first = pos
            loose.append(head + f.read(ln))
            loose_size += 9 + ln
            loose_end = pos + 9 + ln
            if loose_size > BATCH_BYTES:
                finish_loose()
        elif op == OP_CHANNEL:
            finish_pending()
            try:
                reader.add_channel(parse_channel(f.read(ln)))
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
    reader.flush()
