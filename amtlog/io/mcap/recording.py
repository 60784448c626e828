"""An MCAP recording -> the canonical channels, read whole or in blocks of bounded memory.

Each canonical channel is a (topic, field) of the bed's mapping (:func:`field_requests`);
:func:`read_with_origin` reads them whole (JSON, protobuf and CDR channels alike), and
:class:`McapBlocks` in blocks (JSON channels): a plan (:mod:`amtlog.io.mcap.plan`) decides the
channels, then the pieces are read in the order of their earliest log_time and a block is
handed out once no unread piece can hold a sample in it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from amtlog import units
from amtlog.config import Bed
from amtlog.errors import BadInput
from amtlog.io.mcap.decode import DECODED_ENCODINGS, READ_ENCODINGS
from amtlog.io.mcap.decoded import read_fields_with
from amtlog.io.mcap.pieces import PieceReader
from amtlog.io.mcap.plan import McapScan, count_samples, index_scan, scan
from amtlog.io.mcap.reader import FieldRequest, FieldSamples
from amtlog.io.mcap.summary import read_summary
from amtlog.io.raw import (
    RawChannel,
    grid_above,
    insane,
    late_note,
    missing_channels,
    sane_samples,
    unit_of,
)
from amtlog.recording import Stream, StreamBlock


def _mcap_mapping() -> list[str]:
    return ['topic = "TOPIC"', 'field = "FIELD"']


def _missing_where(
    name: str, req: FieldRequest, topics: Sequence[str], unread: dict[str, str] | None = None
) -> str:
    """Why a required MCAP channel's (topic, field) holds no number ("" when it was
    looked for under its own name on any topic); ``unread`` names the topics whose messages
    could not be read at all (topic -> why), the likely reason."""
    unread = unread or {}
    if req.topic is not None and req.topic in unread:
        return (
            f"topic {req.topic} cannot be read: {unread[req.topic]}"
            f" (amtlog reads MCAP messages in {', '.join(_read_encodings())})"
        )
    if req.topic is None and req.path == name:
        return ""
    if req.topic is not None and req.topic not in topics:
        return f"topic {req.topic} is not in the file"
    on = f"topic {req.topic}" if req.topic else "any topic"
    return f"no numeric field {req.path!r} on {on}"


def _topics_where(topics: Sequence[str], unread: dict[str, str]) -> str:
    """The topics of a file, and those whose messages could not be read, and why."""
    where = f"topics: {', '.join(topics)}" if topics else "the file has no topic"
    if unread:
        where += "; not read: " + "; ".join(f"{t}: {w}" for t, w in sorted(unread.items()))
    return where


def _read_encodings() -> tuple[str, ...]:

    return READ_ENCODINGS


def field_requests(bed: Bed) -> dict[str, FieldRequest]:
    """Channel name -> the (field, topic) the bed maps it to (the field its own name, any
    topic, unless the bed says otherwise)."""

    wanted: dict[str, FieldRequest] = {}
    for ch in units.CHANNELS:
        cm = bed.channels.get(ch.name)
        topic = cm.topic if cm is not None else None
        fld = cm.field if cm is not None and cm.field else ch.name
        wanted[ch.name] = FieldRequest(fld, topic)
    return wanted


def read(p: Path, bed: Bed) -> tuple[list[RawChannel], dict[str, int], list[str]]:
    """An MCAP recording read whole: its channels, message counts per topic, warnings."""
    raws, counts, warnings, _t0 = read_with_origin(p, bed)
    return raws, counts, warnings


def read_with_origin(p: Path, bed: Bed) -> tuple[list[RawChannel], dict[str, int], list[str], int]:
    """As :func:`read`, and the log_time (ns) that is t = 0 s of its channels."""

    wanted = field_requests(bed)
    data, not_read = read_fields_with(p, list(wanted.values()))
    unread = not_read.topics
    warnings = list(data.warnings)
    counts = dict(data.summary.message_counts) if data.summary else {}
    if not counts or sum(counts.values()) != sum(data.message_counts.values()):
        counts = dict(data.message_counts)
    topics = sorted({c.topic for c in data.channels.values()})

    chosen: dict[str, FieldSamples] = {}
    missing: list[tuple[str, str]] = []
    for ch in units.CHANNELS:
        req = wanted[ch.name]
        cands = [
            s
            for s in data.samples
            if s.path == req.path and (req.topic is None or s.topic == req.topic)
        ]
        if not cands:
            if ch.required:
                missing.append((ch.name, _missing_where(ch.name, req, topics, unread)))
            continue
        cands.sort(key=lambda s: (-s.values.size, s.topic))
        best = cands[0]
        if len(cands) > 1:
            others = ", ".join(f"{s.topic} ({s.values.size})" for s in cands[1:])
            warnings.append(
                f"{p}: channel {ch.name}: field {req.path!r} is on several topics; used"
                f" {best.topic} ({best.values.size} samples), ignored {others}"
                f" (choose with [channels.{ch.name}] topic = ...)"
            )
        if best.out_of_order:
            warnings.append(
                f"{p}: channel {ch.name}: {best.out_of_order} messages on {best.topic} were out of"
                " log_time order; sorted them by log_time"
            )
        chosen[ch.name] = best
    if missing and not_read.unavailable:  # not "not found": a package is missing
        lost = sorted(t for t, why in unread.items() if why.startswith("message encoding"))
        raise BadInput(
            f"{p}: topic{'s' if len(lost) > 1 else ''} {', '.join(lost)} cannot be read:"
            f" {not_read.unavailable}",
            "they are dependencies of amtlog: reinstalling it (pip install amtlog) brings them",
        )
    if missing:
        raise missing_channels(p, missing, _topics_where(topics, unread), _mcap_mapping())

    t0 = min((int(s.log_time_ns[0]) for s in chosen.values()), default=0)
    raws = []
    for name, s in chosen.items():
        unit, factor = unit_of(name, bed, p)
        t = (s.log_time_ns - t0).astype(np.float64) / 1e9
        v = s.values * factor if factor != 1.0 else s.values
        t, v, notes = sane_samples(p, name, s.topic, t, s.log_time_ns, v, bed)
        warnings.extend(notes)
        raws.append(RawChannel(name, f"{s.topic}/{s.path}", unit, Stream(t, v)))
    return raws, counts, warnings, t0


def has_decoded_channels(p: Path) -> bool:
    """Whether an MCAP file has protobuf or CDR channels (or no summary to tell): those are
    read whole by :mod:`amtlog.io.mcap.decoded`, not by the streaming JSON reader."""

    summary = read_summary(p)
    if summary is None:
        return False
    return any(c.message_encoding in DECODED_ENCODINGS for c in summary.channels.values())


class _Order:
    """Counts, as read_fields does over the file's order, samples whose log_time is earlier
    than one before them, while the pieces arrive in another order."""

    def __init__(self, never: set[int]) -> None:
        self.next = 0
        self.max: int | None = None
        self.back = 0
        self.never = never  # piece numbers that hold no sample of this field
        self.pending: dict[int, tuple[int | None, NDArray[np.int64], int]] = {}

    def add(self, number: int, lt: NDArray[np.int64]) -> None:
        if lt.size:
            pm = np.maximum.accumulate(lt)
            rec = np.ones(lt.size, dtype=bool)
            rec[1:] = lt[1:] >= pm[:-1]
            self._pend(number, int(pm[-1]), lt[rec], int(np.count_nonzero(~rec)))
        else:
            self._pend(number, None, lt, 0)

    def add_many(
        self, numbers: list[int], lt: NDArray[np.int64], pieces: NDArray[np.int64]
    ) -> None:
        """:meth:`add` for each of ``numbers``, its samples those of ``lt`` whose ``pieces``
        is that number (in their order): a few array operations for all the pieces at once,
        since a file of small chunks has thousands of them."""
        order = np.argsort(pieces, kind="stable")
        lt_s, pc_s = lt[order], pieces[order]
        cut = np.flatnonzero(pc_s[1:] != pc_s[:-1]) + 1
        starts = np.concatenate(([0], cut)).astype(np.int64) if lt.size else cut
        ends = np.concatenate((cut, [lt.size])).astype(np.int64) if lt.size else cut
        down = np.zeros(lt.size, dtype=bool)
        down[1:] = lt_s[1:] < lt_s[:-1]
        down[starts] = False  # a piece's first sample follows no sample of its piece
        unordered = set(pc_s[down].tolist())
        if not unordered and self._in_turn(numbers, pc_s[starts].tolist()):
            self._all_in_turn(numbers, lt_s, starts, ends, pc_s[starts].tolist())
            return
        spans = {
            g: (a, b)
            for g, a, b in zip(pc_s[starts].tolist(), starts.tolist(), ends.tolist(), strict=True)
        }
        empty = lt[:0]
        for number in numbers:
            a, b = spans.get(number, (0, 0))
            if a == b:
                self._pend(number, None, empty, 0)
            elif number in unordered:
                self.add(number, lt_s[a:b])
            else:  # in order: every sample is a record, the last is the largest
                self._pend(number, int(lt_s[b - 1]), lt_s[a:b], 0)

    def _in_turn(self, numbers: list[int], holding: list[int]) -> bool:
        """Whether ``numbers`` are the next pieces in the file's order (with those that hold
        no sample between them) and hold every sample given: then nothing waits."""
        if self.pending or not numbers or numbers != sorted(numbers) or numbers[0] < self.next:
            return False
        given = set(numbers)
        if not given.issuperset(holding):
            return False
        return all(n in given or n in self.never for n in range(self.next, numbers[-1] + 1))

    def _all_in_turn(
        self,
        numbers: list[int],
        lt_s: NDArray[np.int64],
        starts: NDArray[np.int64],
        ends: NDArray[np.int64],
        holding: list[int],
    ) -> None:
        """:meth:`add_many` of pieces in turn whose samples are each in order (``lt_s`` by
        piece, ``holding`` the pieces that hold the runs ``starts:ends``): the count of
        samples earlier than one of a piece before them, at once (what :meth:`_pend` counts
        one piece after another)."""
        if holding:
            last = lt_s[ends - 1]  # each piece's largest
            before = np.empty(last.size, dtype=np.int64)
            before[0] = np.iinfo(np.int64).min
            before[1:] = np.maximum.accumulate(last)[:-1]
            if self.max is not None:
                before = np.maximum(before, self.max)
            behind = lt_s < np.repeat(before, ends - starts)
            self.back += int(np.count_nonzero(behind))
            mx = int(last.max())
            self.max = mx if self.max is None else max(self.max, mx)
        self.next = numbers[-1] + 1
        while self.next in self.never:
            self.next += 1

    def _pend(self, number: int, mx: int | None, records: NDArray[np.int64], inner: int) -> None:
        self.pending[number] = (mx, records, inner)
        while True:
            if self.next in self.pending:
                mx, records, inner = self.pending.pop(self.next)
                self.back += inner
                if self.max is not None and records.size and records[0] < self.max:
                    self.back += int(np.searchsorted(records, self.max, side="left"))
                if mx is not None:
                    self.max = mx if self.max is None else max(self.max, mx)
            elif self.next not in self.never:
                break
            self.next += 1


@dataclass
class _Buffered:
    """Samples read and not yet handed out: log_time (ns), value, piece number."""

    lt: list[NDArray[np.int64]] = field(default_factory=list)
    v: list[NDArray[np.float64]] = field(default_factory=list)
    piece: list[NDArray[np.int64]] = field(default_factory=list)

    def first(self) -> int | None:
        m = [int(a.min()) for a in self.lt if a.size]
        return min(m) if m else None

    def sorted(self) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
        """In load_recording's order: by log_time, ties in the file's order."""
        if not self.lt:
            e = np.empty(0, dtype=np.int64)
            return e, np.empty(0, dtype=np.float64), e
        lt, v, pc = np.concatenate(self.lt), np.concatenate(self.v), np.concatenate(self.piece)
        if len(self.lt) > 1 or lt.size > 1:
            order = np.lexsort((pc, lt))  # stable: within a piece, the message order
            lt, v, pc = lt[order], v[order], pc[order]
        self.lt, self.v, self.piece = [lt], [v], [pc]
        return lt, v, pc


_AHEAD = 256  # pieces the MCAP reader may decompress ahead of the one it reads


class McapBlocks:
    """An MCAP file in blocks: a scan (no values) decides channels, then the pieces are read
    in the order of their earliest log_time, and a block is handed out once no unread piece
    can hold a sample in it."""

    def __init__(self, p: Path, bed: Bed, block_s: float) -> None:

        self.p, self.bed, self.block_s = p, bed, block_s
        self.wanted = field_requests(bed)
        requests = list(self.wanted.values())
        self.scan: McapScan = index_scan(p, requests) or scan(p, requests)
        self.warnings = list(self.scan.warnings)
        self.chosen = self._choose()  # channel name -> (topic, path)
        self.factor = {n: unit_of(n, bed, p)[1] for n in self.chosen}
        # per channel: kind ("late", "bad") -> (count, (log_time, value) of the first)
        self.insane: dict[str, dict[str, tuple[int, tuple[int, float]]]] = {}

    def _choose(self) -> dict[str, tuple[str, str]]:

        sc, p = self.scan, self.p
        topics = sorted({c.topic for c in sc.channels.values()})
        cands: dict[str, list[tuple[str, str]]] = {}
        for ch in units.CHANNELS:
            req = self.wanted[ch.name]
            cands[ch.name] = sorted(
                k for k in sc.present if k[1] == req.path and req.topic in (None, k[0])
            )
        several = {k for c in cands.values() if len(c) > 1 for k in c}
        counts: dict[tuple[str, str], int] = {}
        if several:  # a full read of those topics: only when a choice depends on it
            counts = count_samples(p, [FieldRequest(pa, t) for t, pa in sorted(several)])
        chosen: dict[str, tuple[str, str]] = {}
        missing: list[tuple[str, str]] = []
        for ch in units.CHANNELS:
            req = self.wanted[ch.name]
            c = cands[ch.name]
            if not c:
                if ch.required:
                    missing.append((ch.name, _missing_where(ch.name, req, topics, self._unread())))
                continue
            if len(c) > 1:
                c = sorted(c, key=lambda k: (-counts.get(k, 0), k[0]))
                best = c[0]
                others = ", ".join(f"{t} ({counts.get((t, pa), 0)})" for t, pa in c[1:])
                self.warnings.append(
                    f"{p}: channel {ch.name}: field {req.path!r} is on several topics; used"
                    f" {best[0]} ({counts.get(best, 0)} samples), ignored {others}"
                    f" (choose with [channels.{ch.name}] topic = ...)"
                )
            chosen[ch.name] = c[0]
        if missing:
            where = _topics_where(topics, self._unread())
            raise missing_channels(p, missing, where, _mcap_mapping())
        return chosen

    def _unread(self) -> dict[str, str]:

        return {
            ch.topic: f"message encoding {ch.message_encoding!r} is not one amtlog reads"
            for ch in self.scan.channels.values()
            if ch.message_encoding not in READ_ENCODINGS
        }

    def blocks(self) -> Iterator[StreamBlock]:  # noqa: C901 (the block loop with its carry and damage handling)

        sc, block_s = self.scan, self.block_s
        chosen_topics = {t for t, _ in self.chosen.values()}
        chosen_cids = {c for c, ch in sc.channels.items() if ch.topic in chosen_topics}
        to_read = [pc for pc in sc.pieces if pc.first_ns]
        keyed = []
        for pc in to_read:
            firsts = [t for c, t in pc.first_ns.items() if c in chosen_cids]
            keyed.append((min(firsts) if firsts else None, pc))
        # pieces without a chosen channel are read last (for their count of bad JSON only)
        keyed.sort(key=lambda kp: (kp[0] is None, kp[0] or 0, kp[1].number))
        unread = {pc.number for pc in sc.pieces} - {pc.number for pc in to_read}
        by_key: dict[tuple[str, str], list[str]] = {}
        for name, k in self.chosen.items():
            by_key.setdefault(k, []).append(name)
        orders = {k: _Order(unread) for k in by_key}
        buf = {name: _Buffered() for name in self.chosen}
        reader = PieceReader(self.p, list(self.wanted.values()), sc, set(by_key))
        self.t0: int | None = None
        self.t_from = 0.0
        self.first_out = True
        read_since: list[int] = []

        def absorb() -> None:
            new: dict[tuple[str, str], list[tuple[NDArray[np.int64], NDArray[np.int64]]]] = {}
            for (cid, path), parts in reader.sync().items():
                key = (sc.channels[cid].topic, path)
                if key not in by_key:
                    continue
                for lt, v, pcs in parts:
                    new.setdefault(key, []).append((lt, pcs))
                    for name in by_key[key]:
                        b = buf[name]
                        b.lt.append(lt)
                        b.v.append(v)
                        b.piece.append(pcs)
            for key, order in orders.items():
                got = new.get(key, [])
                lts = np.concatenate([a for a, _ in got]) if got else np.empty(0, np.int64)
                pcs = np.concatenate([b for _, b in got]) if got else np.empty(0, np.int64)
                order.add_many(read_since, lts, pcs)
            read_since.clear()

        in_order = [pc for _k, pc in keyed]
        try:
            for i, piece in enumerate(in_order):
                reader.read(piece, ahead=in_order[i + 1 : i + 1 + _AHEAD])
                read_since.append(piece.number)
                bound = keyed[i + 1][0] if i + 1 < len(keyed) else None
                if bound is None:  # nothing unread can hold a sample: the rest is one go
                    continue
                if self.t0 is None or self._secs(bound) >= self.t_from + block_s:
                    absorb()
                    if self.t0 is None:
                        firsts = [f for b in buf.values() if (f := b.first()) is not None]
                        if firsts and min(firsts) <= bound:
                            self.t0 = min(firsts)
                    if self.t0 is not None:
                        yield from self._emit(buf, bound, [])
            absorb()
            if self.t0 is None:
                self.t0 = min((f for b in buf.values() if (f := b.first()) is not None), default=0)
            final = [*reader.damage_warnings, *reader.unreadable_warnings]
            for name, key in self.chosen.items():
                if orders[key].back:
                    final.append(
                        f"{self.p}: channel {name}: {orders[key].back} messages on {key[0]} were"
                        " out of log_time order; sorted them by log_time"
                    )
            yield from self._emit(buf, None, final)
        finally:
            reader.close()

    def _secs(self, ns: int) -> float:
        assert self.t0 is not None
        # Python integers: a chunk index's start time may be anything up to 2^64 - 1 ns
        return (int(ns) - int(self.t0)) / 1e9

    def _drop_insane(
        self, name: str, t: NDArray[np.float64], lt: NDArray[np.int64], v: NDArray[np.float64]
    ) -> NDArray[np.bool_] | None:
        """Samples to drop as load_recording does (:func:`sane_samples`), counted."""
        late, bad = insane(name, t, v, self.bed)
        if not (late.any() or bad.any()):
            return None
        notes = self.insane.setdefault(name, {})
        for kind, m in (("late", late), ("bad", bad)):
            if m.any():
                idx = np.flatnonzero(m)
                i = int(idx[np.argmin(lt[idx])])
                first = (int(lt[i]), float(v[i]))
                n = int(np.count_nonzero(m))
                if kind in notes:
                    n0, first0 = notes[kind]
                    n, first = n + n0, min(first0, first, key=lambda f: f[0])
                notes[kind] = (n, first)
        return late | bad

    def _insane_notes(self) -> list[str]:
        out = []
        for name, notes in self.insane.items():
            topic = self.chosen[name][0]
            if "late" in notes:
                n, (lt, _v) = notes["late"]
                where = f"log_time {lt} ns on {topic}"
                out.append(late_note(self.p, n, where, self.bed, name))
            if "bad" in notes:
                n, (lt, v) = notes["bad"]
                out.append(
                    f"{self.p}: channel {name}: dropped {n} samples on {topic} whose value is"
                    f" not a finite number or, for gear, not an integer's (the first {v!r} at"
                    f" log_time {lt} ns)"
                )
        return out

    def _emit(
        self, buf: dict[str, _Buffered], bound: int | None, final_warnings: list[str]
    ) -> Iterator[StreamBlock]:
        """Hand out the blocks that no unread piece can add to (all of them: ``bound`` None)."""
        t0 = self.t0 if self.t0 is not None else 0
        bound_s = math.inf if bound is None else self._secs(bound)
        data = {}
        for name, b in buf.items():
            lt, v, pc = b.sorted()
            t = (lt - t0).astype(np.float64) / 1e9
            drop = self._drop_insane(name, t, lt, v)
            if drop is not None:
                t, lt, v, pc = t[~drop], lt[~drop], v[~drop], pc[~drop]
                b.lt, b.v, b.piece = [lt], [v], [pc]
            data[name] = (t, lt, v, pc)
        if bound is None:
            final_warnings = final_warnings + self._insane_notes()
        while True:
            nxt = [d[0][0] for d in data.values() if d[0].size]
            if not nxt:
                if bound is not None:
                    return
                t_to = grid_above(self.t_from, self.block_s)
            else:
                t_to = grid_above(max(min(nxt), self.t_from), self.block_s)
            if t_to > bound_s:
                return
            streams, rest = {}, False
            for name, (t, lt, v, pc) in data.items():
                i = int(np.searchsorted(t, t_to, side="left"))
                f = self.factor[name]
                streams[name] = Stream(t[:i], v[:i] * f if f != 1.0 else v[:i])
                data[name] = (t[i:], lt[i:], v[i:], pc[i:])
                rest = rest or i < t.size
            last = bound is None and not rest
            warnings: list[str] = []
            if self.first_out:
                warnings, self.warnings, self.first_out = self.warnings, [], False
            if last:
                warnings = warnings + final_warnings
            yield StreamBlock(
                streams={n: streams[n] for n in units.CHANNEL_BY_NAME if n in streams},
                t_from_s=self.t_from,
                t_to_s=t_to,
                final=last,
                warnings=tuple(warnings),
            )
            self.t_from = t_to
            for name, b in buf.items():
                _t, lt, v, pc = data[name]
                b.lt, b.v, b.piece = [lt], [v], [pc]
            if last:
                return
