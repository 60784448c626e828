"""The pieces of a planned MCAP file read in any order (:class:`PieceReader`), for bounded memory.

The block reader (:mod:`amtlog.io.mcap.recording`) reads pieces in the order of their
earliest log_time, which is not the file's; the values come out as
:func:`amtlog.io.mcap.reader.read_fields` reads them, each with its piece number so the
file's order of equal log_times is kept.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from amtlog.io.mcap.chunks import AHEAD_BYTES, Located, add_index, inflate, locate_many
from amtlog.io.mcap.plan import McapScan, Piece
from amtlog.io.mcap.reader import FieldReader, FieldRequest, Part, Parts, open_chunk
from amtlog.io.mcap.summary import OP_MESSAGE, REC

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
        self._parts = Parts()
        # keep: (topic, path) whose values are wanted; None: all
        self._reader = FieldReader(self.path, requests, store=self._parts, keep=keep)
        for ch in found.channels.values():
            self._reader.channels.add(ch)
        # the channels were chosen by their topics in the scan: a record read again (or a
        # summary that disagrees with it) must not rename one under the chosen keys
        self._reader.channels.fixed = True
        self._f: BinaryIO = self.path.open("rb")
        self._g: BinaryIO = self.path.open("rb")  # the decompressing thread's own handle
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="amtlog-inflate")
        # piece number -> the job fetching and decompressing the run of pieces it is in
        self._ahead: dict[int, Future[dict[int, _Fetched]]] = {}
        self._left: dict[Future[dict[int, _Fetched]], int] = {}  # its pieces not yet read
        # chunks read, not yet located and handed to the parser (see _hand_on): number,
        # (no body: it is decompressed), message index, byte, inflate's answer
        self._opened: list[
            tuple[int, bytes, list[NDArray[np.int64]], int, tuple[bytes | None, str]]
        ] = []
        self._opened_bytes = 0

    @staticmethod
    def _fetch(piece: Piece, f: BinaryIO) -> tuple[list[NDArray[np.int64]], bytes]:
        """A chunk's message index offsets and its record body."""
        fd = f.fileno()
        _op, ln = REC.unpack(os.pread(fd, 9, piece.pos))
        body = os.pread(fd, ln, piece.pos + 9)
        index: list[NDArray[np.int64]] = []
        for pos, n in piece.index_spans:
            index = add_index(index, os.pread(fd, n, pos + 9))
        return index, body

    def _fetch_inflated(self, pieces: Sequence[Piece]) -> dict[int, _Fetched]:
        out: dict[int, _Fetched] = {}
        for piece in pieces:
            index, body = self._fetch(piece, self._g)
            out[piece.number] = (index, inflate(body, piece.pos))
        return out

    def read(self, piece: Piece, then: Piece | None = None, ahead: Sequence[Piece] = ()) -> None:
        """Read ``piece``; the pieces read next (``ahead`` in the order they will be read, or
        just ``then``) are decompressed meanwhile.

        The worker takes runs of chunks of at least :data:`AHEAD_BYTES` at a time: handing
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
                inflated = inflate(body, piece.pos)
            if job is not None:
                self._left[job] -= 1
                if not self._left[job]:
                    del self._left[job]
            # at most two runs in flight: the next one starts while this one is being read
            if len(self._left) < 2:
                self._schedule(list(ahead) if ahead else ([then] if then is not None else []))
            self._opened.append((piece.number, b"", index, piece.pos, inflated))
            self._opened_bytes += len(inflated[0]) if inflated[0] is not None else 0
            if self._opened_bytes >= AHEAD_BYTES:
                self._hand_on()
            return
        self._hand_on()
        f.seek(piece.pos)
        recs: list[bytes] = []
        pos = piece.pos
        while pos < piece.end:
            head = f.read(9)
            op, ln = REC.unpack(head)
            if op == OP_MESSAGE:
                recs.append(head + f.read(ln))
            else:
                f.seek(ln, 1)
            pos += 9 + ln
        r.walk.loose(b"".join(recs), piece.pos, piece.end)

    def _schedule(self, nxt: list[Piece]) -> None:
        """A run of the pieces read next, from the first not yet under way, to the worker."""
        k = 0
        while k < len(nxt) and nxt[k].number in self._ahead:
            k += 1
        if k < len(nxt) and nxt[k].chunk:
            run: list[Piece] = []
            size = 0
            for pc in nxt[k:]:
                if not pc.chunk or pc.number in self._ahead or size >= AHEAD_BYTES:
                    break
                run.append(pc)
                size += pc.end - pc.pos
            fut = self._pool.submit(self._fetch_inflated, run)
            self._left[fut] = len(run)
            for pc in run:
                self._ahead[pc.number] = fut

    def _hand_on(self) -> None:
        """The chunks read since the last call, to the parser's batch as one piece of
        joined chunks, each message with its own piece number: per-chunk array work was
        most of the time on small chunks.  Their messages are located at once
        (:func:`locate_many`) unless one of them is not plain: then each chunk is opened
        alone, as the reader of a whole file opens it."""
        pending, self._opened, self._opened_bytes = self._opened, [], 0
        if not pending:
            return
        raws = [inflated[0] for _n, _b, _ix, _pos, inflated in pending]
        if all(raw is not None for raw in raws):
            indexes = [np.concatenate(ix) if ix else None for _n, _b, ix, _pos, _inf in pending]
            many = locate_many([raw for raw in raws if raw is not None], indexes)
            if many is not None:
                joined, loc, chunk = many
                numbers = np.array([n for n, *_rest in pending], dtype=np.int64)[chunk]
                self._reader.piece = pending[-1][0]
                self._reader.add_joined(joined, loc, numbers)
                return
        opened: list[tuple[int, bytes, Located]] = []
        for number, body, index, pos, inflated in pending:
            got = open_chunk(self._reader.notes, body, index, pos, inflated)
            if got is not None and got[1].offsets.size:
                opened.append((number, *got))
        if len(opened) == 1:
            self._reader.piece = opened[0][0]
            self._reader.add_messages(opened[0][1], opened[0][2])
        elif opened:
            raws_ = [raw for _n, raw, _loc in opened]
            bases = np.cumsum([0, *(len(raw) for raw in raws_[:-1])]).tolist()
            locs = [loc for _n, _raw, loc in opened]
            joined_loc = Located(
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
            self._reader.add_joined(b"".join(raws_), joined_loc, numbers)

    def sync(self) -> dict[tuple[int, str], list[Part]]:
        self._hand_on()
        self._reader.parser.drain()
        return self._parts.take()

    @property
    def unreadable_warnings(self) -> list[str]:
        return self._reader.parser.warnings(self.path)

    @property
    def damage_warnings(self) -> list[str]:
        """Pieces found damaged while reading (after :func:`index_scan`, which opens only
        the chunks it must; never after :func:`scan`, which leaves damaged pieces out)."""
        return [f"{self.path}: {note}" for note in self._reader.notes.damage_notes]

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._ahead.clear()
        self._left.clear()
        self._f.close()
        self._g.close()
        self._reader.parser.close()
