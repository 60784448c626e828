"""The fast, damage-tolerant reader of JSON-encoded MCAP files (:func:`read_fields`).

The mcap package decodes one record object per message in Python; a recording of a few
million messages then spends most of its time in that loop.  Here the chunks of the record
walk (:mod:`amtlog.io.mcap.chunks`) have their messages counted per channel and the payloads
of the requested channels handed, a batch of chunks at a time, to the bulk parser
(:mod:`amtlog.io.mcap.decode`) in a worker thread.

A read is made of small parts, each with one job, which the readers compose (none inherits
another's state):

- :class:`Notes`: the warnings and the damage found;
- :class:`Channels`: the channel records and the messages counted per channel;
- :class:`Fields`: which requested paths each channel is read for (JSON, or through the
  decoders of :mod:`amtlog.io.mcap.decoded`);
- :class:`BatchParser`: JSON payloads batched and parsed on its worker thread, what is not
  a number counted;
- :class:`Parts` (a :class:`Store`): the numbers read, per (channel, path);
- :class:`Walk`: what the record walk drives, each piece opened (:func:`open_chunk`) and
  handed on;
- :class:`FieldReader`: all of them, for a read of values (:func:`read_fields`,
  :func:`amtlog.io.mcap.decoded.read_fields`, :class:`amtlog.io.mcap.pieces.PieceReader`).

The scanner and the prover of :mod:`amtlog.io.mcap.plan` keep no values: they take
:class:`Notes`, :class:`Channels`, :class:`Fields` (and a :class:`Walk`) only.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from amtlog.errors import BadInput
from amtlog.io.mcap.chunks import (
    AHEAD_BYTES,
    BATCH_BYTES,
    MSG_HEADER,
    Located,
    inflate,
    locate,
    locate_many,
    ndjson,
    read_data,
)
from amtlog.io.mcap.decode import ColumnDecoder, Lines, Parsed, json_schema, parse_batch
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


class Notes:
    """What a read says about its file: the warnings, in order, and the damage found."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.warnings: list[str] = []
        self.damaged = False
        self.damage_notes: list[str] = []  # the damage, without the file's name

    def warn(self, what: str) -> None:
        self.warnings.append(f"{self.path}: {what}")

    def damage(self, what: str) -> None:
        self.damaged = True
        self.damage_notes.append(what)
        self.warn(what)


class Channels:
    """The channel records seen so far, and the messages counted per channel id."""

    def __init__(self) -> None:
        self.by_id: dict[int, McapChannel] = {}
        self.counts: dict[int, int] = {}
        self.undeclared = 0  # messages on a channel id no channel record declared
        # a reader of planned pieces keeps the plan's channels (PieceReader): they were chosen
        # by their topics, and a record read again must not rename one under the chosen keys
        self.fixed = False

    def add(self, ch: McapChannel) -> None:
        if self.fixed and ch.id in self.by_id:
            return
        if self.by_id.get(ch.id) != ch:
            self.by_id[ch.id] = ch

    def add_records(self, others: list[tuple[int, bytes]]) -> None:
        """The channel records among a chunk's other records (a damaged one is ignored)."""
        for op, body in others:
            if op == OP_CHANNEL:
                try:
                    self.add(parse_channel(body))
                except (struct.error, UnicodeDecodeError):
                    continue

    def count(self, loc: Located) -> list[int]:
        """Count a piece's messages per channel; the declared channels among them."""
        per_channel = np.bincount(loc.channel_ids)
        known: list[int] = []
        for cid in np.flatnonzero(per_channel).tolist():
            c = int(per_channel[cid])
            self.counts[cid] = self.counts.get(cid, 0) + c
            if cid not in self.by_id:
                self.undeclared += c
            else:
                known.append(cid)
        return known

    def topic_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for cid, c in self.counts.items():
            topic = self.by_id[cid].topic if cid in self.by_id else f"<channel {cid}>"
            counts[topic] = counts.get(topic, 0) + c
        return counts


class ChannelDecoders(Protocol):
    """The decoders of channels in encodings other than JSON
    (:class:`amtlog.io.mcap.decoded.Decoders`)."""

    not_decoded: dict[str, str]  # topic -> why its messages cannot be read

    def decoder(self, cid: int) -> ColumnDecoder | None: ...

    def add_records(self, others: list[tuple[int, bytes]]) -> None: ...

    def decode(
        self, raw: bytes, loc: Located, cid: int, paths: list[str], piece: int
    ) -> list[tuple[str, Part]]: ...

    def warnings(self, path: Path) -> list[str]: ...


class Fields:
    """Which requested paths each channel is read for: JSON ones by the bulk parser (whose
    polars ``schema`` and ``paths`` are made here), the others by ``decoders`` if any."""

    def __init__(
        self,
        requests: Sequence[FieldRequest],
        channels: Channels,
        notes: Notes,
        decoders: ChannelDecoders | None = None,
    ) -> None:
        self.requests = list(requests)
        self.channels = channels
        self.decoders = decoders
        self.schema, self.paths = json_schema([r.path for r in self.requests])
        for r in self.requests:
            if r.path not in self.paths:
                notes.warn(f"field {r.path!r} cannot be read (it is also a parent)")
        self.skipped_encodings: dict[str, str] = {}  # topic -> its encoding, read by no one
        # per channel id: the answer, and the channel record and decoder it was made for
        self._wanted: dict[int, tuple[McapChannel, ColumnDecoder | None, list[str]]] = {}

    def wanted(self, cid: int) -> list[str]:
        """The paths channel ``cid`` is read for (empty: its messages are skipped)."""
        ch = self.channels.by_id.get(cid)
        if ch is None:
            return []
        dec = None
        if self.decoders is not None and ch.message_encoding != JSON_ENCODING:
            dec = self.decoders.decoder(cid)
        hit = self._wanted.get(cid)
        if hit is not None and hit[0] is ch and hit[1] is dec:
            return hit[2]
        out: list[str] = []
        if dec is not None:
            out = sorted(
                {
                    r.path
                    for r in self.requests
                    if dec.has(r.path) and (r.topic is None or r.topic == ch.topic)
                }
            )
        elif ch.message_encoding == JSON_ENCODING:
            out = sorted(
                {
                    r.path
                    for r in self.requests
                    if r.path in self.paths and (r.topic is None or r.topic == ch.topic)
                }
            )
        elif self.decoders is None or ch.topic not in self.decoders.not_decoded:
            self.skipped_encodings[ch.topic] = ch.message_encoding
        self._wanted[cid] = (ch, dec, out)
        return out

    def skip_warnings(self, path: Path) -> list[str]:
        """What was skipped whole: topics in an encoding no one reads, undeclared channels."""
        out = [
            f"{path}: topic {topic} skipped: message encoding {enc!r} is not json"
            for topic, enc in sorted(self.skipped_encodings.items())
        ]
        if self.channels.undeclared:
            out.append(
                f"{path}: {self.channels.undeclared} messages on undeclared channels skipped"
            )
        return out


class Store(Protocol):
    """Where the numbers read go, per (channel id, path)."""

    def add(self, key: tuple[int, str], part: Part) -> None: ...


class Parts:
    """The numbers read, per (channel id, path): (log_times, values, piece of each sample)."""

    def __init__(self) -> None:
        self.parts: dict[tuple[int, str], list[Part]] = {}

    def add(self, key: tuple[int, str], part: Part) -> None:
        self.parts.setdefault(key, []).append(part)

    def take(self) -> dict[tuple[int, str], list[Part]]:
        """Everything added so far, handed over (the store is empty after)."""
        parts, self.parts = self.parts, {}
        return parts

    def samples(self, channels: Channels) -> tuple[FieldSamples, ...]:
        """One :class:`FieldSamples` per (topic, path), ordered by log_time."""
        by_topic: dict[tuple[str, str], list[Part]] = {}
        for (cid, p), parts in self.parts.items():
            by_topic.setdefault((channels.by_id[cid].topic, p), []).extend(parts)
        samples: list[FieldSamples] = []
        for (topic, p), parts in sorted(by_topic.items()):
            lt = np.concatenate([a for a, _, _ in parts])
            v = np.concatenate([b for _, b, _ in parts])
            back = int(np.count_nonzero(lt[1:] < np.maximum.accumulate(lt)[:-1])) if lt.size else 0
            if back:
                order = np.argsort(lt, kind="stable")
                lt, v = lt[order], v[order]
            samples.append(FieldSamples(topic, p, lt, v, back))
        return tuple(samples)


class BatchParser:
    """The JSON payloads of the channels read, joined one a line into batches that polars
    parses in a worker thread; each number to ``store``, each value that is not a number
    counted (per topic and path), each payload that is not JSON counted."""

    def __init__(
        self, fields: Fields, store: Store, keep: set[tuple[str, str]] | None = None
    ) -> None:
        self.fields = fields
        self.store = store
        self.keep = keep  # (topic, path) whose numbers go to the store; None: all
        self.batch: list[bytes] = []
        self.batch_cids: list[NDArray[np.int64]] = []
        self.batch_lts: list[NDArray[np.int64]] = []
        self.batch_pieces: list[NDArray[np.int64]] = []
        self.batch_lens: list[NDArray[np.int64]] = []  # each message's payload length
        self.batch_size = 0
        self.batch_n = 0
        self.unreadable = 0
        # per (topic, path): payload values that are there but not numbers, and the first
        self.not_numbers: dict[tuple[str, str], tuple[int, str]] = {}
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="amtlog-ndjson")
        self.in_flight: (
            tuple[Future[Parsed], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], Lines]
            | None
        ) = None

    def add(
        self, raw: bytes, loc: Located, cids: list[int], pieces: NDArray[np.int64] | int
    ) -> None:
        """The payloads of channels ``cids`` in ``raw`` to the batch, ``pieces`` the piece
        number of each message of ``loc`` (or of all of them)."""
        sel = loc.channel_ids == cids[0] if len(cids) == 1 else np.isin(loc.channel_ids, cids)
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
            np.full(offs.size, pieces, dtype=np.int64) if isinstance(pieces, int) else pieces[sel]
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
        f = self.fields
        future = self.pool.submit(parse_batch, data, n, f.schema, f.paths)
        self.collect()
        self.in_flight = (future, cids, lts, pieces, Lines(data, newlines))

    def collect(self) -> None:
        """Wait for the batch in flight, if any, and take its values."""
        if self.in_flight is None:
            return
        future, cids, lts, pieces, lines = self.in_flight
        self.in_flight = None
        values, bad = future.result()
        self.unreadable += bad
        by_id = self.fields.channels.by_id
        for cid in np.unique(cids).tolist():
            on = cids == cid
            for p in self.fields.wanted(cid):
                if self.keep is not None and (by_id[cid].topic, p) not in self.keep:
                    continue  # parsed all the same: its bad JSON is counted
                v = values[p]
                nan = np.isnan(v)
                m = on & ~nan
                if m.any():
                    self.store.add((cid, p), (lts[m], v[m], pieces[m]))
                miss = on & nan
                if miss.any():
                    self._not_numbers(lines, cid, p, np.flatnonzero(miss), every=not m.any())

    def drain(self) -> None:
        """Parse what is batched and wait for it."""
        self.flush()
        self.collect()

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
        topic = self.fields.channels.by_id[cid].topic
        n, first = self.not_numbers.get((topic, path), (0, ""))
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
            self.not_numbers[(topic, path)] = (n, first)

    def warnings(self, path: Path) -> list[str]:
        """Values that are not numbers, payloads that are not JSON."""
        out = [
            f"{path}: topic {topic} field {p}: {n} values are not finite numbers"
            f" (the first: {first}); skipped them"
            for (topic, p), (n, first) in sorted(self.not_numbers.items())
        ]
        if self.unreadable:
            out.append(f"{path}: {self.unreadable} messages are not valid JSON; skipped")
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


def open_chunk(
    notes: Notes,
    body: bytes,
    index_offsets: list[NDArray[np.int64]],
    pos: int,
    inflated: tuple[bytes | None, str] | None = None,
) -> tuple[bytes, Located] | None:
    """Decompress (unless ``inflated`` is :func:`inflate`'s answer already), check and
    locate the messages of a chunk; None (and the damage noted) if it is damaged."""
    raw, note = inflate(body, pos) if inflated is None else inflated
    if raw is None:
        notes.damage(note)
        return None
    offsets = np.concatenate(index_offsets) if index_offsets else None
    loc = locate(raw, offsets)
    if loc is None:
        notes.damage(f"chunk at byte {pos} has damaged records; skipped it")
        return None
    return raw, loc


At = tuple[int, int, bool, tuple[tuple[int, int], ...]]  # byte, end byte, a chunk?, index records
Joined = Callable[[bytes, Located, NDArray[np.int64], list[At]], None]


class Walk:
    """What :func:`amtlog.io.mcap.chunks.read_data` drives: each piece of the file (a chunk,
    a run of messages outside chunks) opened, checked and handed to ``messages``; channel
    records to ``channels``; damage to ``notes``.

    With ``joined`` (for a reader that ignores schema records), chunks that follow one
    another are held (up to :data:`~amtlog.io.mcap.chunks.AHEAD_BYTES`) and, when all of
    them are plain and hold no channel record that is not known as it is, handed to it at
    once: the data joined, their messages in it
    (:func:`~amtlog.io.mcap.chunks.locate_many`), the chunk of each message and each
    chunk's place.  Else each goes to ``messages`` alone, as without ``joined``.
    """

    def __init__(
        self,
        notes: Notes,
        channels: Channels,
        messages: Callable[[bytes, Located], None],
        joined: Joined | None = None,
    ) -> None:
        self.notes = notes
        self.channels = channels
        self.messages = messages
        self.joined = joined
        self.chunks_ok = 0
        # the piece being read: (byte, end byte, a chunk?, its message index records)
        self.at: At = (0, 0, True, ())
        self._held: list[tuple[bytes, list[NDArray[np.int64]], int, tuple[tuple[int, int], ...]]]
        self._held = []
        self._held_bytes = 0

    def add_channel(self, ch: McapChannel) -> None:
        self.flush()
        self.channels.add(ch)

    def damage(self, what: str) -> None:
        self.flush()
        self.notes.damage(what)

    def chunk(
        self,
        body: bytes,
        index_offsets: list[NDArray[np.int64]],
        pos: int,
        index_spans: tuple[tuple[int, int], ...] = (),
    ) -> None:
        """A chunk record's body at byte ``pos``, with its message index records (their
        offsets, and their (byte, length) in the file)."""
        if self.joined is None:
            self._open(body, index_offsets, pos, index_spans, None)
            return
        self._held.append((body, index_offsets, pos, index_spans))
        self._held_bytes += len(body)
        if self._held_bytes >= AHEAD_BYTES:
            self.flush()

    def flush(self) -> None:
        """The chunks held, handed on (at once if they can be)."""
        held, self._held, self._held_bytes = self._held, [], 0
        if not held:
            return
        inflated = [inflate(body, pos) for body, _ix, pos, _sp in held]
        raws = [raw for raw, _note in inflated if raw is not None]
        if self.joined is not None and len(held) > 1 and len(raws) == len(held):
            indexes = [np.concatenate(ix) if ix else None for _b, ix, _p, _s in held]
            many = locate_many(raws, indexes)
            if many is not None and self._known(many[1].others):
                joined, loc, chunk = many
                ats = [(pos, pos + 9 + len(body), True, sp) for body, _ix, pos, sp in held]
                self.at = ats[-1]
                self.chunks_ok += len(held)
                self.joined(joined, loc, chunk, ats)
                return
        for (body, index_offsets, pos, index_spans), inf in zip(held, inflated, strict=True):
            self._open(body, index_offsets, pos, index_spans, inf)

    def _known(self, others: list[tuple[int, bytes]]) -> bool:
        """Whether the channel records among a run's other records are all known as they
        are (a summary's, or earlier chunks'): then none changes what a message of the run
        means, whichever chunk of it the message is in (``joined`` ignores schema records)."""
        for op, body in others:
            if op != OP_CHANNEL:
                continue
            try:
                ch = parse_channel(body)
            except (struct.error, UnicodeDecodeError):
                return False
            if self.channels.by_id.get(ch.id) != ch:
                return False
        return True

    def _open(
        self,
        body: bytes,
        index_offsets: list[NDArray[np.int64]],
        pos: int,
        index_spans: tuple[tuple[int, int], ...],
        inflated: tuple[bytes | None, str] | None,
    ) -> None:
        self.at = (pos, pos + 9 + len(body), True, index_spans)
        opened = open_chunk(self.notes, body, index_offsets, pos, inflated)
        if opened is not None:
            self.chunks_ok += 1
            self.messages(*opened)

    def loose(self, raw: bytes, first: int, end: int) -> None:
        """A run of messages outside chunks, ``raw`` their records from file bytes
        ``first`` to ``end`` (other records in that range are not in ``raw``)."""
        self.flush()
        self.at = (first, end, False, ())
        loc = locate(raw, None)
        if loc is not None:
            self.messages(raw, loc)


class FieldReader:
    """The requested fields of every message handed to it (by its :attr:`walk`, or by
    :class:`amtlog.io.mcap.pieces.PieceReader`): messages counted per channel, JSON
    payloads batched to the parser, other encodings decoded in place by ``decoders``."""

    def __init__(
        self,
        path: Path,
        requests: Sequence[FieldRequest],
        decoders: ChannelDecoders | None = None,
        store: Store | None = None,
        keep: set[tuple[str, str]] | None = None,
        channels: Channels | None = None,
    ) -> None:
        self.notes = Notes(path)
        self.channels = channels if channels is not None else Channels()  # the decoders' too
        self.fields = Fields(requests, self.channels, self.notes, decoders)
        self.decoders = decoders
        self.store: Store = store if store is not None else Parts()
        self.parser = BatchParser(self.fields, self.store, keep)
        # runs of plain chunks at once, unless schema records matter (the decoders')
        run = self._add_run if decoders is None else None
        self.walk = Walk(self.notes, self.channels, self.add_messages, run)
        self.piece = 0  # number of the piece (chunk / run of loose messages) being read

    def add_messages(self, raw: bytes, loc: Located) -> None:
        self.add_joined(raw, loc, None)

    def _add_run(self, raw: bytes, loc: Located, _chunk: NDArray[np.int64], _ats: list[At]) -> None:
        """A run of plain chunks from the walk: one piece of messages (a whole-file read
        numbers no pieces)."""
        self.add_joined(raw, loc, None)

    def add_joined(self, raw: bytes, loc: Located, pieces: NDArray[np.int64] | None) -> None:
        """The messages of several pieces joined, ``pieces`` the piece number of each message
        (None: all of the piece being read); :class:`PieceReader` joins small chunks."""
        if loc.offsets.size == 0:
            return
        if self.decoders is not None:
            self.decoders.add_records(loc.others)
        self.channels.add_records(loc.others)
        cids = [c for c in self.channels.count(loc) if self.fields.wanted(c)]
        decoded: list[int] = []
        if self.decoders is not None:
            decoded = [c for c in cids if self.decoders.decoder(c) is not None]
            cids = [c for c in cids if c not in decoded]
        if cids:
            self.parser.add(raw, loc, cids, self.piece if pieces is None else pieces)
        for cid in decoded:
            assert self.decoders is not None
            for p, part in self.decoders.decode(raw, loc, cid, self.fields.wanted(cid), self.piece):
                self.store.add((cid, p), part)

    def skip_warnings(self) -> list[str]:
        out = self.fields.skip_warnings(self.notes.path)
        if self.decoders is not None:
            out.extend(self.decoders.warnings(self.notes.path))
        return out

    def result(self, summary: McapSummary | None) -> McapData:
        """Everything read, once the walk is over."""
        self.parser.drain()
        assert isinstance(self.store, Parts), "a reader with a store of its own keeps no samples"
        return McapData(
            channels=dict(self.channels.by_id),
            samples=self.store.samples(self.channels),
            message_counts=self.channels.topic_counts(),
            warnings=(
                *self.notes.warnings,
                *self.skip_warnings(),
                *self.parser.warnings(self.notes.path),
            ),
            summary=summary,
            damaged=self.notes.damaged,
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
    reader = FieldReader(p, requests)
    with walking(p, reader.walk, reader.parser.close) as summary:
        data = reader.result(summary if not reader.notes.damaged else None)
    refuse_unread(p, reader.walk)
    return data


@contextmanager
def walking(
    p: Path, walk: Walk, close: Callable[[], None] | None = None
) -> Iterator[McapSummary | None]:
    """Every data record of the file through ``walk`` (the summary's channels first);
    yields the summary, and calls ``close`` (a worker's shutdown) however it ends."""
    try:
        with p.open("rb") as f:
            size = check_magic(f, p)
            summary = summary_of(f, size)
            if summary is not None:
                for ch in summary.channels.values():
                    walk.add_channel(ch)
            read_data(f, size, walk)
        yield summary
    finally:
        if close is not None:
            close()


def refuse_unread(p: Path, walk: Walk) -> None:
    """BadInput when the file is damaged before its first complete chunk."""
    if walk.notes.damaged and walk.chunks_ok == 0 and not walk.channels.counts:
        notes = walk.notes.damage_notes
        raise BadInput(f"{p}: damaged before its first complete chunk ({notes[0]})")
