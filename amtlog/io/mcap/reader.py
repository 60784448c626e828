"""The fast, damage-tolerant reader of JSON-encoded MCAP files (:func:`read_fields`).

The mcap package decodes one record object per message in Python; a recording of a few
million messages then spends most of its time in that loop.  Here :class:`Reader` takes the
chunks of the record walk (:mod:`amtlog.io.mcap.chunks`), counts their messages per channel
and hands the payloads of the requested channels, a batch of chunks at a time, to the bulk
parser (:mod:`amtlog.io.mcap.decode`) in a worker thread.

The subclasses change what is done with a chunk: :class:`amtlog.io.mcap.decoded.DecodingReader`
decodes protobuf and CDR channels too, the scanner and the counter of
:mod:`amtlog.io.mcap.plan` keep no values, and :class:`amtlog.io.mcap.pieces.PieceReader`
feeds it the pieces of a plan in any order.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amtlog.errors import BadInput
from amtlog.io.mcap.chunks import (
    BATCH_BYTES,
    MSG_HEADER,
    Located,
    inflate,
    locate,
    ndjson,
    read_data,
)
from amtlog.io.mcap.decode import Lines, Parsed, json_schema, parse_batch
from amtlog.io.mcap.summary import (
    OP_CHANNEL,
    McapChannel,
    McapSummary,
    check_magic,
    parse_channel,
    summary_of,
)

JSON_ENCODING = "json"
Part = tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]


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


class Reader:
    """Reads the requested JSON fields of the chunks handed to it, a batch at a time in a
    worker thread; counts messages per channel and collects what it warns about."""

    def __init__(self, path: Path, requests: Sequence[FieldRequest]) -> None:
        self.path = path
        self.requests = list(requests)
        self.channels: dict[int, McapChannel] = {}
        self.warnings: list[str] = []
        self.counts: dict[int, int] = {}
        self.damaged = False
        self.damage_notes: list[str] = []
        self.schema, self.paths = json_schema([r.path for r in self.requests])
        for r in self.requests:
            if r.path not in self.paths:
                self.warnings.append(
                    f"{path}: field {r.path!r} cannot be read (it is also a parent)"
                )
        # per (channel id, path): list of (log_times, values, piece of each sample)
        self.parts: dict[tuple[int, str], list[Part]] = {}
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
            tuple[Future[Parsed], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], Lines]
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
        # the piece being read: (byte, end byte, a chunk?, its message index records)
        self.at: tuple[int, int, bool, tuple[tuple[int, int], ...]] = (0, 0, True, ())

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
                    self.add_channel(parse_channel(body))
                except (struct.error, UnicodeDecodeError):
                    continue

    def count(self, loc: Located) -> list[int]:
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

    def add_messages(self, raw: bytes, loc: Located) -> None:
        self.add_joined(raw, loc, None)

    def add_joined(self, raw: bytes, loc: Located, pieces: NDArray[np.int64] | None) -> None:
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
        sel &= loc.lengths > MSG_HEADER - 9 + 1
        offs = loc.offsets[sel]
        if offs.size == 0:
            return
        starts = offs + MSG_HEADER
        ends = offs + 9 + loc.lengths[sel]
        data = ndjson(raw, starts, ends)
        self.batch.append(data)
        self.batch_lens.append(ends - starts)
        self.batch_cids.append(loc.channel_ids[sel])
        self.batch_lts.append(loc.log_times[sel])
        self.batch_pieces.append(
            np.full(offs.size, self.piece, dtype=np.int64) if pieces is None else pieces[sel]
        )
        self.batch_size += len(data)
        self.batch_n += int(offs.size)
        if self.batch_size >= BATCH_BYTES:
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
        future = self.pool.submit(parse_batch, data, n, self.schema, self.paths)
        self.collect()
        self.in_flight = (future, cids, lts, pieces, Lines(data, newlines))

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
        self, lines: Lines, cid: int, path: str, rows: NDArray[np.intp], every: bool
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
        """A chunk record's body at byte ``pos``, with its message index records (their
        offsets, and their (byte, length) in the file)."""
        self.at = (pos, pos + 9 + len(body), True, index_spans)
        opened = self.open_chunk(body, index_offsets, pos)
        if opened is not None:
            self.add_messages(*opened)

    def loose(self, raw: bytes, first: int, end: int) -> None:
        """A run of messages outside chunks, ``raw`` their records from file bytes
        ``first`` to ``end`` (other records in that range are not in ``raw``)."""
        self.at = (first, end, False, ())
        loc = locate(raw, None)
        if loc is not None:
            self.add_messages(raw, loc)

    def open_chunk(
        self,
        body: bytes,
        index_offsets: list[NDArray[np.int64]],
        pos: int,
        inflated: tuple[bytes | None, str] | None = None,
    ) -> tuple[bytes, Located] | None:
        """Decompress (unless ``inflated`` is :func:`inflate`'s answer already), check and
        locate the messages of a chunk; None (and a warning) if it is damaged."""
        raw, note = inflate(body, pos) if inflated is None else inflated
        if raw is None:
            self.damage(note)
            return None
        offsets = np.concatenate(index_offsets) if index_offsets else None
        loc = locate(raw, offsets)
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
        by_topic: dict[tuple[str, str], list[Part]] = {}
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
    reader = Reader(p, requests)
    with walking(p, reader) as summary:
        data = reader.result(summary if not reader.damaged else None)
    refuse_unread(p, reader)
    return data


@contextmanager
def walking(p: Path, reader: Reader) -> Iterator[McapSummary | None]:
    """Every data record of the file through ``reader`` (the summary's channels first);
    yields the summary, and shuts the reader's pool down however it ends."""
    try:
        with p.open("rb") as f:
            size = check_magic(f, p)
            summary = summary_of(f, size)
            if summary is not None:
                for ch in summary.channels.values():
                    reader.add_channel(ch)
            read_data(f, size, reader)
        yield summary
    finally:
        reader.pool.shutdown(wait=True, cancel_futures=True)


def refuse_unread(p: Path, reader: Reader) -> None:
    """BadInput when the file is damaged before its first complete chunk."""
    if reader.damaged and reader.chunks_ok == 0 and not reader.counts:
        raise BadInput(f"{p}: damaged before its first complete chunk ({reader.damage_notes[0]})")
