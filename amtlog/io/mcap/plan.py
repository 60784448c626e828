"""Which pieces of an MCAP file to read, and which topic holds each field, before any value.

:func:`index_scan` plans from the summary section (chunk indexes checked against the
records) and proves a (channel, field) holds a number by opening chunks only until it has
(the proving layer, :class:`_Prover`); :func:`scan` is the exact fallback, one pass over
every record that decodes no value unless it must.  :func:`count_samples` counts values
where a field is on several topics.  A bed that names each channel's topic asks for fewer
(channel, field) pairs, so the prover opens as few chunks as there are such pairs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from amtlog.io import MCAP_MAGIC
from amtlog.io.mcap.chunks import AHEAD_BYTES, MSG_HEADER, Located, gather, inflate, ndjson
from amtlog.io.mcap.decode import parse_batch
from amtlog.io.mcap.reader import (
    At,
    Channels,
    FieldReader,
    FieldRequest,
    Fields,
    Notes,
    Part,
    Walk,
    open_chunk,
    refuse_unread,
    walking,
)
from amtlog.io.mcap.summary import (
    OP_MESSAGE,
    IndexedChunk,
    McapChannel,
    McapSummary,
    check_magic,
    indexed_chunks,
    records_reach,
    summary_of,
)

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


_Fetched = tuple[bytes, bytes | None, dict[int, NDArray[np.int64]]]  # body, data, index


# runs of chunks smaller than this (compressed, on average) are proved at once: on larger
# ones the chunk by chunk proof was quicker (index_scan of the 2 h recording: 16 KiB chunks
# 2.62 s chunk by chunk, 1.38 at once; 256 KiB 0.88 and 1.03; 1 MiB 0.80 and 1.02)
_SMALL_CHUNK = 32 * 1024


class _Apart(Exception):
    """A run of chunks to be proved one chunk at a time (:meth:`_Prover._prove_joined`)."""


_FEW = 64  # a channel with fewer messages in a chunk has its payloads joined in Python


class _Scanner:
    """Walks the file as read_fields does, but parses no JSON unless needed to prove that a
    field holds a number: a field whose name is nowhere in a channel's payloads holds none."""

    def __init__(self, path: Path, requests: Sequence[FieldRequest]) -> None:
        self.notes = Notes(path)
        self.channels = Channels()
        self.fields = Fields(requests, self.channels, self.notes)
        self.walk = Walk(self.notes, self.channels, self.add_messages, self.add_joined)
        self.confirmed: set[tuple[int, str]] = set()
        self.found: list[Piece] = []
        self._needles = {p: json.dumps(p.split(".")[-1]).encode() for p in self.fields.paths}

    def add_messages(self, raw: bytes, loc: Located) -> None:
        if loc.offsets.size == 0:
            return
        number = len(self.found)
        self.channels.add_records(loc.others)
        first: dict[int, int] = {}
        todo: dict[int, list[str]] = {}
        for cid in self.channels.count(loc):
            wanted = self.fields.wanted(cid)
            if not wanted:
                continue
            first[cid] = int(loc.log_times[loc.channel_ids == cid].min())
            paths = [p for p in wanted if (cid, p) not in self.confirmed]
            if paths:
                todo[cid] = paths
        if todo:
            self._prove(raw, loc, todo)
        pos, end, is_chunk, spans = self.walk.at
        self.found.append(Piece(number, pos, end, is_chunk, spans, first))

    def add_joined(self, raw: bytes, loc: Located, chunk: NDArray[np.int64], ats: list[At]) -> None:
        """:meth:`add_messages` of several plain chunks at once (``chunk``: the chunk of each
        message, ``ats`` each chunk's place; chunks without a message are no piece)."""
        if loc.offsets.size == 0:
            return
        first: list[dict[int, int]] = [{} for _ in ats]
        todo: dict[int, list[str]] = {}
        for cid in self.channels.count(loc):
            wanted = self.fields.wanted(cid)
            if not wanted:
                continue
            on = loc.channel_ids == cid
            ks, lts = chunk[on], loc.log_times[on]
            low = np.full(len(ats), np.iinfo(np.int64).max, dtype=np.int64)
            np.minimum.at(low, ks, lts)
            for k in np.unique(ks).tolist():
                first[k][cid] = int(low[k])
            paths = [p for p in wanted if (cid, p) not in self.confirmed]
            if paths:
                todo[cid] = paths
        if todo:
            self._prove(raw, loc, todo)
        has = np.zeros(len(ats), dtype=bool)
        has[chunk] = True
        for k in np.flatnonzero(has).tolist():
            pos, end, is_chunk, spans = ats[k]
            self.found.append(Piece(len(self.found), pos, end, is_chunk, spans, first[k]))

    def _prove(self, raw: bytes, loc: Located, todo: dict[int, list[str]]) -> None:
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
            sel = (loc.channel_ids == cid) & (loc.lengths > MSG_HEADER - 9 + 1)
            starts = loc.offsets[sel] + MSG_HEADER
            ends = loc.offsets[sel] + 9 + loc.lengths[sel]
            n = int(starts.size)
            if n == 0:
                continue
            if n < _FEW:
                text = b"".join(
                    raw[s:e] + b"\n" for s, e in zip(starts.tolist(), ends.tolist(), strict=True)
                )
            else:
                text = ndjson(raw, starts, ends)
            esc = escaped and b"\\u" in text
            maybe = [p for p in paths if esc or self._needles[p] in text]
            if not maybe:
                continue
            values, _bad = parse_batch(text, n, self.fields.schema, self.fields.paths)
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
    with walking(p, scanner.walk) as summary:
        pass  # the scanner has seen every record: nothing to collect
    refuse_unread(p, scanner.walk)
    channels = scanner.channels
    present = frozenset((channels.by_id[c].topic, path) for c, path in scanner.confirmed)
    return McapScan(
        channels=dict(channels.by_id),
        pieces=tuple(scanner.found),
        present=present,
        message_counts=channels.topic_counts(),
        warnings=(*scanner.notes.warnings, *scanner.fields.skip_warnings(p)),
        summary=summary if not scanner.notes.damaged else None,
    )


class _Tally:
    """A reader's store that counts the numbers per (channel, path) and keeps none."""

    def __init__(self) -> None:
        self.n: dict[tuple[int, str], int] = {}

    def add(self, key: tuple[int, str], part: Part) -> None:
        self.n[key] = self.n.get(key, 0) + part[0].size


def count_samples(path: str | Path, requests: Sequence[FieldRequest]) -> dict[tuple[str, str], int]:
    """Numeric values per (topic, path) of ``requests`` in the whole file, in bounded memory
    (a full read of the requested topics: for choosing between topics that share a field)."""
    p = Path(path)
    tally = _Tally()
    counter = FieldReader(p, requests, store=tally)
    with walking(p, counter.walk, counter.parser.close):
        counter.parser.drain()
    out: dict[tuple[str, str], int] = {}
    for (cid, path_), n in tally.n.items():
        key = (counter.channels.by_id[cid].topic, path_)
        out[key] = out.get(key, 0) + n
    return out


class _Prover:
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
        self.path = path
        self.notes = Notes(path)
        self.channels = Channels()
        self.fields = Fields(requests, self.channels, self.notes)
        self.wanted = self.fields.wanted
        # the worker that fetches and decompresses chunks ahead of the search
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="amtlog-inflate")
        names = {p: json.dumps(p.split(".")[-1], ensure_ascii=False) for p in self.fields.paths}
        # searched as "name without its closing quote: frequent in JSON, a poor byte to skip on
        self._open = {p: n[:-1].encode() for p, n in names.items()}
        self._countable = {p: '"' not in n[1:-1] and "\\" not in n for p, n in names.items()}

    def prove(  # noqa: C901 (the runs ahead, and each proved at once or chunk by chunk)
        self, f: BinaryIO, chunks: Sequence[IndexedChunk]
    ) -> set[tuple[int, str]] | None:
        """The (channel id, path) with a number; ``None`` if a chunk it had to open is damaged
        (the full pass then says what a reader of the whole file says about it)."""
        todo = {(c, p) for ch in chunks for c in ch.spans for p in self.wanted(c)}
        present: set[tuple[int, str]] = set()

        # per channel, its unproved paths, while todo is as long as it was (it only shrinks)
        cache: dict[int, list[str]] = {}
        cached_for = [len(todo)]

        def unproved(ch: IndexedChunk) -> dict[int, list[str]]:
            if cached_for[0] != len(todo):
                cache.clear()
                cached_for[0] = len(todo)
            here: dict[int, list[str]] = {}
            for c in ch.spans:
                ps = cache.get(c)
                if ps is None:
                    ps = cache[c] = [p for p in self.wanted(c) if (c, p) in todo]
                if ps:
                    here[c] = ps
            return here

        def _small(run: list[int]) -> bool:
            """Whether a run's chunks are small enough to be proved at once."""
            size = sum(chunks[j].end - chunks[j].pos for j in run)
            return len(run) > 1 and size < _SMALL_CHUNK * len(run)

        def run_from(i: int) -> tuple[list[int], int]:
            """The chunks from the i-th on that hold something unproved, of at least
            AHEAD_BYTES together (one job for the worker: one job per small chunk cost more
            in thread switches than the decompression it moved); and where it stopped."""
            run: list[int] = []
            size = 0
            while i < len(chunks) and size < AHEAD_BYTES:
                if unproved(chunks[i]):
                    run.append(i)
                    size += chunks[i].end - chunks[i].pos
                i += 1
            return run, i

        with self.path.open("rb") as g:  # the worker's own handle: it reads while f is used

            def fetch(run: list[int]) -> list[_Fetched]:
                out = []
                joined = _small(run)  # else proved chunk by chunk: no index read here
                for j in run:
                    ch = chunks[j]
                    body = os.pread(g.fileno(), ch.end - ch.pos - 9, ch.pos + 9)
                    # the CRC is checked only in a chunk that proves a field (the read
                    # checks the rest)
                    raw = inflate(body, ch.pos, crc=False)[0]
                    index = (
                        {c: np.sort(self._offsets(g, span)) for c, span in ch.spans.items()}
                        if joined
                        else {}
                    )
                    out.append((body, raw, index))
                return out

            run, nxt = run_from(0)
            ahead = self.pool.submit(fetch, run) if run else None
            while ahead is not None:
                got = ahead.result()
                this = run
                # the next run decompresses while this one is searched
                run, nxt = run_from(nxt)
                ahead = self.pool.submit(fetch, run) if run else None
                live = [(chunks[j], fetched) for j, fetched in zip(this, got, strict=True)]
                live = [(ch, fetched) for ch, fetched in live if unproved(ch)]
                try:
                    if not _small(this):
                        raise _Apart
                    found = self._prove_joined(live, todo)
                except _Apart:
                    found = self._prove_each(f, live, todo, unproved)
                if found is None:
                    return None
                todo -= found
                present |= found
        return present

    def _prove_each(
        self,
        f: BinaryIO,
        live: list[tuple[IndexedChunk, _Fetched]],
        todo: set[tuple[int, str]],
        unproved: Callable[[IndexedChunk], dict[int, list[str]]],
    ) -> set[tuple[int, str]] | None:
        """What a run of chunks proves, one chunk after another (``todo`` is updated as
        they go, so a chunk looks only for what the ones before it did not prove)."""
        found: set[tuple[int, str]] = set()
        for ch, (body, raw, _index) in live:
            here = unproved(ch)  # fewer than when it was fetched, maybe none
            if not here:
                continue
            if raw is None:
                return None
            got = self._prove_chunk(f, raw, ch, here)
            if got is None:
                return None
            if got:
                # a number counts only from a chunk the read will keep
                index = [self._offsets(f, span) for span in ch.spans.values()]
                if open_chunk(self.notes, body, index, ch.pos) is None:
                    return None
                todo -= got
                found |= got
        return found

    def _prove_joined(  # noqa: C901 (the checks of the chunk by chunk proof, on a run at once)
        self, live: list[tuple[IndexedChunk, _Fetched]], todo: set[tuple[int, str]]
    ) -> set[tuple[int, str]] | None:
        """What the chunk by chunk proof (:meth:`_prove_chunk`, in file order) proves on a
        run of chunks, done on the run at once: as there, some channels' payloads in the run
        joined into one text each, searched for each unproved field's name (the others
        cleared by counting it in the run's data), parsed where it may be.

        A field is proved by the first chunk where it holds a number, as one chunk after
        another would prove it, and that chunk is then checked as the read will check it.
        Anything the chunk by chunk proof would look at more closely (a chunk that does
        not decompress, a message index that does not fit its chunk) raises :class:`_Apart`:
        the run is then proved chunk by chunk.  ``None``: a chunk that proves a field is
        damaged.
        """
        raws: list[bytes] = []
        for _ch, (_body, raw, _index) in live:
            if raw is None:
                raise _Apart
            raws.append(raw)
        sizes = np.array([len(r) for r in raws], dtype=np.int64)
        bases = np.concatenate(([0], np.cumsum(sizes)[:-1]))
        joined = b"".join(raws)
        arr = np.frombuffer(joined, dtype=np.uint8)
        per_cid: dict[int, list[tuple[int, NDArray[np.int64]]]] = {}
        for k, (ch, (_body, _raw, index)) in enumerate(live):
            for cid in ch.spans:
                per_cid.setdefault(cid, []).append((k, index[cid]))
        spans: dict[int, tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]] = {}
        for cid, parts in per_cid.items():
            ks = np.repeat(np.array([k for k, _o in parts]), [o.size for _k, o in parts])
            offs = np.concatenate([o for _k, o in parts]) + bases[ks]
            if offs.size == 0:
                raise _Apart
            lo, hi = bases[ks], bases[ks] + sizes[ks]
            # as _payload_spans checks each chunk's index
            if np.any(offs < lo) or np.any(offs > hi - MSG_HEADER):
                raise _Apart
            if np.any(arr[offs] != OP_MESSAGE):
                raise _Apart
            lengths = gather(joined, offs + 1, "<u8")
            if np.any(lengths < MSG_HEADER - 9) or np.any(lengths > hi - lo):
                raise _Apart
            ends = offs + 9 + lengths
            if np.any(ends > hi) or np.any(ends[:-1] > offs[1:]):
                raise _Apart
            sel = lengths > MSG_HEADER - 9 + 1
            spans[cid] = (offs[sel] + MSG_HEADER, ends[sel], ks[sel])
        # the channels with a \\u in a payload (a key may be spelled with escapes there; in
        # the binary headers those two bytes turn up by chance)
        escaped = self._escaped(joined, {c: (s, e) for c, (s, e, _k) in spans.items()})
        # a name nowhere in the run's data is in no channel's payloads: looked for once
        nowhere = {p for _c, p in todo if not escaped and self._open[p] not in joined}
        here: dict[int, list[str]] = {}
        for cid, (starts, _e, _k) in spans.items():
            paths = [p for p in self.wanted(cid) if (cid, p) in todo and p not in nowhere]
            if paths and starts.size:
                here[cid] = paths
        texts: dict[int, bytes] = {}

        def text(cid: int) -> bytes:
            """A channel's payloads, one a line, to search (ndjson's mask over the whole
            run cost more than joining one channel's payloads)."""
            if cid not in texts:
                s, e = spans[cid][0].tolist(), spans[cid][1].tolist()
                texts[cid] = b"\n".join([joined[a:b] for a, b in zip(s, e, strict=True)])
            return texts[cid]

        # as _prove_chunk: the channels with the fewest payload bytes are joined and looked
        # at; the others are cleared by counting a name's occurrences in the whole run
        may = {p: {c for c, ps in here.items() if p in ps} for ps in here.values() for p in ps}
        size = {c: int((e - s).sum()) for c, (s, e, _k) in spans.items()}
        chosen = self._choose_joined(size, may, bool(escaped)) if may else set()
        search: dict[int, set[str]] = {}  # channel -> paths to look for in its payloads
        for p, cs in may.items():
            rest = cs - chosen
            if rest & escaped:
                rest = set()  # parsed, not counted
            if rest:
                total = joined.count(self._open[p])
                if total != sum(text(c).count(self._open[p]) for c in chosen):
                    rest = set()  # the count does not prove it: look at them too
            for c in cs - rest:
                search.setdefault(c, set()).add(p)
        found: dict[tuple[int, str], int] = {}  # (channel, path) -> the first chunk with a number
        for cid, paths_ in search.items():
            t = text(cid)
            esc = cid in escaped
            maybe = sorted(p for p in paths_ if esc or self._open[p] in t)
            if not maybe:
                continue
            starts, ends, ks = spans[cid]
            lines = ndjson(joined, starts, ends)  # as the read parses them
            f_ = self.fields
            values, _bad = parse_batch(lines, int(starts.size), f_.schema, f_.paths)
            for p in maybe:
                hit = np.flatnonzero(~np.isnan(values[p]))
                if hit.size:
                    found[(cid, p)] = int(ks[hit[0]])
        for k in sorted(set(found.values())):
            ch, (body, _raw, index) = live[k]
            # a number counts only from a chunk the read will keep
            if open_chunk(self.notes, body, list(index.values()), ch.pos) is None:
                return None
        return set(found)

    def _prove_chunk(
        self, f: BinaryIO, raw: bytes, ch: IndexedChunk, here: dict[int, list[str]]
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
                lines = ndjson(raw, starts, ends)
                f_ = self.fields
                values, _bad = parse_batch(lines, int(starts.size), f_.schema, f_.paths)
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

    @staticmethod
    def _offsets(f: BinaryIO, span: tuple[int, int, int]) -> NDArray[np.int64]:
        body = os.pread(f.fileno(), span[1], span[0] + 9)
        entries = np.frombuffer(body, dtype="<u8", count=2 * span[2], offset=6)
        return entries[1::2].astype(np.int64)

    def _payload_spans(
        self, f: BinaryIO, raw: bytes, span: tuple[int, int, int]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
        """(start, end) bytes of a channel's payloads in this chunk, as the read selects
        them; ``None`` if its message index does not fit the chunk."""
        offsets = np.sort(self._offsets(f, span))
        if offsets[0] < 0 or offsets[-1] > len(raw) - MSG_HEADER:
            return None
        if np.any(np.frombuffer(raw, dtype=np.uint8)[offsets] != OP_MESSAGE):
            return None
        lengths = gather(raw, offsets + 1, "<u8")
        if np.any(lengths < MSG_HEADER - 9) or np.any(lengths > len(raw)):
            return None  # (before the sum below can wrap around)
        ends = offsets + 9 + lengths
        if np.any(ends > len(raw)):
            return None
        if np.any(ends[:-1] > offsets[1:]):
            return None
        sel = lengths > MSG_HEADER - 9 + 1
        return offsets[sel] + MSG_HEADER, ends[sel]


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
            size = check_magic(f, p)
            summary = summary_of(f, size)
            chunks = indexed_chunks(f, size) if summary is not None else None
            if summary is None or chunks is None:
                return None
            if chunks and not records_reach(f, len(MCAP_MAGIC), chunks[0].pos):
                return None  # a damaged header (or schema, channel) record: scan says so
            for channel in summary.channels.values():
                prover.channels.add(channel)
            present = prover.prove(f, chunks)
            if present is None:
                return None
            if any(prover.channels.by_id.get(c) != ch for c, ch in summary.channels.items()):
                return None  # a chunk's channel record disagrees with the summary's
    finally:
        prover.pool.shutdown(wait=True, cancel_futures=True)
    read = {c for ch in chunks for c in ch.spans}
    read = {c for c in read if prover.wanted(c)}
    pieces = tuple(
        Piece(
            number=i,
            pos=ch.pos,
            end=ch.end,
            chunk=True,
            index_spans=tuple((pos, ln) for pos, ln, _n in ch.spans.values()),
            first_ns={c: ch.start_ns for c in ch.spans if c in read},
        )
        for i, ch in enumerate(chunks)
    )
    channels = prover.channels
    for ch in chunks:
        for c, (_pos, _ln, n) in ch.spans.items():
            channels.counts[c] = channels.counts.get(c, 0) + n
    return McapScan(
        channels=dict(channels.by_id),
        pieces=pieces,
        present=frozenset((channels.by_id[c].topic, path_) for c, path_ in present),
        message_counts=channels.topic_counts(),
        warnings=(*prover.notes.warnings, *prover.fields.skip_warnings(p)),
        summary=summary,
    )
