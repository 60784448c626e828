"""MCAP channels in encodings other than JSON (protobuf, ROS 2 CDR), read beside the JSON ones.

:class:`DecodingReader` is the JSON reader of :mod:`amtlog.io.mcap.reader` (one walk of the
file, chunks decompressed once), with the messages of protobuf and CDR channels taken out
of each chunk and decoded column-wise (:mod:`amtlog.io.mcap.decode`); a file mixing
encodings is read in one pass.  :func:`read_fields` returns what
:func:`amtlog.io.mcap.reader.read_fields` returns.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from amtlog.io.mcap.chunks import MSG_HEADER, Located
from amtlog.io.mcap.decode import DECODED_ENCODINGS, ColumnDecoder, make_decoder
from amtlog.io.mcap.reader import (
    JSON_ENCODING,
    FieldRequest,
    McapData,
    Reader,
    refuse_unread,
    walking,
)
from amtlog.io.mcap.summary import (
    OP_SCHEMA,
    McapChannel,
    SchemaRecord,
    parse_schema_record,
    summary_schemas,
)


class DecodingReader(Reader):
    """The JSON reader plus protobuf and CDR channels."""

    def __init__(
        self, path: Path, requests: Sequence[FieldRequest], schemas: dict[int, SchemaRecord]
    ) -> None:
        super().__init__(path, requests)
        self.schemas = dict(schemas)
        self.decoders: dict[int, ColumnDecoder | None] = {}
        self.not_decoded: dict[str, str] = {}  # topic -> why its messages cannot be read
        self.bad_payloads: dict[str, int] = {}  # topic -> payloads that did not decode
        self._decoded_now: list[int] = []
        self.unavailable: str | None = None  # a decoder's package that cannot be imported

    def decoder(self, cid: int) -> ColumnDecoder | None:
        if cid in self.decoders:
            return self.decoders[cid]
        ch = self.channels.get(cid)
        dec: ColumnDecoder | None = None
        if ch is not None and ch.message_encoding in DECODED_ENCODINGS:
            try:
                dec = make_decoder(ch.message_encoding, self.schemas.get(ch.schema_id))
            except ImportError as exc:  # the decoder's package: said first, not per topic
                self.unavailable = str(exc).splitlines()[0]
                self.not_decoded[ch.topic] = f"message encoding {ch.message_encoding!r}"
            except Exception as exc:  # any schema the decoder refuses: say why, per topic
                self.not_decoded[ch.topic] = (
                    f"message encoding {ch.message_encoding!r}: {str(exc).splitlines()[0]}"
                )
        self.decoders[cid] = dec
        return dec

    def wanted(self, cid: int) -> list[str]:
        ch = self.channels.get(cid)
        if ch is None or ch.message_encoding == JSON_ENCODING:
            return super().wanted(cid)
        if cid in self._wanted_cache:
            return self._wanted_cache[cid]
        dec = self.decoder(cid)
        if dec is None:
            if ch.topic not in self.not_decoded:
                return super().wanted(cid)
            out: list[str] = []
        else:
            out = sorted(
                {
                    r.path
                    for r in self.requests
                    if dec.has(r.path) and (r.topic is None or r.topic == ch.topic)
                }
            )
        self._wanted_cache[cid] = out
        return out

    def add_channel(self, ch: McapChannel) -> None:
        if self.channels.get(ch.id) != ch:
            self.decoders.pop(ch.id, None)
        super().add_channel(ch)

    def add_records(self, others: list[tuple[int, bytes]]) -> None:
        for op, body in others:
            if op == OP_SCHEMA:
                try:
                    s = parse_schema_record(body)
                except (struct.error, UnicodeDecodeError):
                    continue
                if self.schemas.get(s.id) != s:
                    self.schemas[s.id] = s
                    for cid, ch in self.channels.items():
                        if ch.schema_id == s.id:
                            self.decoders.pop(cid, None)
                            self._wanted_cache.pop(cid, None)
        super().add_records(others)

    def count(self, loc: Located) -> list[int]:
        keep = super().count(loc)
        self._decoded_now = [c for c in keep if self.decoder(c) is not None]
        return [c for c in keep if c not in self._decoded_now]

    def add_messages(self, raw: bytes, loc: Located) -> None:
        self._decoded_now = []
        super().add_messages(raw, loc)
        for cid in self._decoded_now:
            dec = self.decoder(cid)
            assert dec is not None
            sel = loc.channel_ids == cid
            offs = loc.offsets[sel]
            starts = offs + MSG_HEADER
            ends = offs + 9 + loc.lengths[sel]
            paths = self.wanted(cid)
            values, bad = dec.decode(raw, starts, ends, paths)
            if bad:
                topic = self.channels[cid].topic
                self.bad_payloads[topic] = self.bad_payloads.get(topic, 0) + bad
            lts = loc.log_times[sel]
            for p in paths:
                v = values[p]
                m = ~np.isnan(v)
                if m.any():
                    pieces = np.full(int(np.count_nonzero(m)), self.piece, dtype=np.int64)
                    self.parts.setdefault((cid, p), []).append((lts[m], v[m], pieces))
        self._decoded_now = []

    def skip_warnings(self) -> list[str]:
        out = super().skip_warnings()
        for topic, why in sorted(self.not_decoded.items()):
            out.append(f"{self.path}: topic {topic} skipped: {why}")
        for topic, n in sorted(self.bad_payloads.items()):
            out.append(f"{self.path}: topic {topic}: {n} messages do not decode; skipped them")
        return out

    def unreadable_topics(self) -> dict[str, str]:
        """Topics whose messages were not read at all: topic -> why."""
        out = {t: f"message encoding {e!r} is not one amtlog reads" for t, e in self.skipped()}
        out.update(self.not_decoded)
        return out

    def skipped(self) -> list[tuple[str, str]]:
        return sorted(self.skipped_encodings.items())


def read_fields(path: str | Path, requests: Sequence[FieldRequest]) -> McapData:
    """:func:`amtlog.io.mcap.reader.read_fields` for JSON, protobuf and CDR channels alike."""
    data, _reader = read_fields_with(path, requests)
    return data


def read_fields_with(
    path: str | Path, requests: Sequence[FieldRequest]
) -> tuple[McapData, DecodingReader]:
    """Read ``requests`` from an MCAP file whose channels may be protobuf or ROS 2 CDR as well
    as JSON; the data and the reader (which knows what it decoded)."""
    p = Path(path)
    reader = DecodingReader(p, requests, summary_schemas(p))
    with walking(p, reader) as summary:
        data = reader.result(summary if not reader.damaged else None)
    refuse_unread(p, reader)
    return data, reader
