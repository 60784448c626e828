"""MCAP channels in encodings other than JSON (protobuf, ROS 2 CDR), read beside the JSON ones.

:class:`Decoders` makes a column decoder (:mod:`amtlog.io.mcap.decode`) per protobuf or CDR
channel from its schema, on first use; given to the reader of
:mod:`amtlog.io.mcap.reader` (one walk of the file, chunks decompressed once), it has those
channels' messages taken out of each chunk and decoded column-wise, so a file mixing
encodings is read in one pass.  :func:`read_fields` returns what
:func:`amtlog.io.mcap.reader.read_fields` returns.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from amtlog.io.mcap.chunks import MSG_HEADER, Located
from amtlog.io.mcap.decode import DECODED_ENCODINGS, ColumnDecoder, make_decoder
from amtlog.io.mcap.reader import (
    Channels,
    FieldReader,
    FieldRequest,
    McapData,
    Part,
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


class Decoders:
    """The column decoders of the protobuf and CDR channels of ``channels``, made from the
    schemas on first use (and again when a channel or its schema record changes)."""

    def __init__(self, channels: Channels, schemas: dict[int, SchemaRecord]) -> None:
        self.channels = channels
        self.schemas = dict(schemas)
        # per channel id: the decoder, and the channel and schema records it was made from
        self._made: dict[int, tuple[McapChannel, SchemaRecord | None, ColumnDecoder | None]] = {}
        self.not_decoded: dict[str, str] = {}  # topic -> why its messages cannot be read
        self.bad_payloads: dict[str, int] = {}  # topic -> payloads that did not decode
        self.unavailable: str | None = None  # a decoder's package that cannot be imported

    def decoder(self, cid: int) -> ColumnDecoder | None:
        ch = self.channels.by_id.get(cid)
        if ch is None:
            return None
        schema = self.schemas.get(ch.schema_id)
        hit = self._made.get(cid)
        if hit is not None and hit[0] is ch and hit[1] is schema:
            return hit[2]
        dec: ColumnDecoder | None = None
        if ch.message_encoding in DECODED_ENCODINGS:
            try:
                dec = make_decoder(ch.message_encoding, schema)
            except ImportError as exc:  # the decoder's package: said first, not per topic
                self.unavailable = str(exc).splitlines()[0]
                self.not_decoded[ch.topic] = f"message encoding {ch.message_encoding!r}"
            except Exception as exc:  # any schema the decoder refuses: say why, per topic
                self.not_decoded[ch.topic] = (
                    f"message encoding {ch.message_encoding!r}: {str(exc).splitlines()[0]}"
                )
        self._made[cid] = (ch, schema, dec)
        return dec

    def add_records(self, others: list[tuple[int, bytes]]) -> None:
        """The schema records among a chunk's other records (a damaged one is ignored)."""
        for op, body in others:
            if op == OP_SCHEMA:
                try:
                    s = parse_schema_record(body)
                except (struct.error, UnicodeDecodeError):
                    continue
                if self.schemas.get(s.id) != s:
                    self.schemas[s.id] = s

    def decode(
        self, raw: bytes, loc: Located, cid: int, paths: list[str], piece: int
    ) -> list[tuple[str, Part]]:
        """The numbers of ``paths`` in channel ``cid``'s messages of ``loc``."""
        dec = self.decoder(cid)
        assert dec is not None
        sel = loc.channel_ids == cid
        offs = loc.offsets[sel]
        starts = offs + MSG_HEADER
        ends = offs + 9 + loc.lengths[sel]
        values, bad = dec.decode(raw, starts, ends, paths)
        if bad:
            topic = self.channels.by_id[cid].topic
            self.bad_payloads[topic] = self.bad_payloads.get(topic, 0) + bad
        lts = loc.log_times[sel]
        out: list[tuple[str, Part]] = []
        for p in paths:
            v = values[p]
            m = ~np.isnan(v)
            if m.any():
                pieces = np.full(int(np.count_nonzero(m)), piece, dtype=np.int64)
                out.append((p, (lts[m], v[m], pieces)))
        return out

    def warnings(self, path: Path) -> list[str]:
        out = [
            f"{path}: topic {topic} skipped: {why}"
            for topic, why in sorted(self.not_decoded.items())
        ]
        for topic, n in sorted(self.bad_payloads.items()):
            out.append(f"{path}: topic {topic}: {n} messages do not decode; skipped them")
        return out


@dataclass(frozen=True)
class Unread:
    """What a read could not read at all."""

    topics: dict[str, str]  # topic -> why none of its messages were read
    unavailable: str | None  # a decoder's package that cannot be imported, if any


def read_fields(path: str | Path, requests: Sequence[FieldRequest]) -> McapData:
    """:func:`amtlog.io.mcap.reader.read_fields` for JSON, protobuf and CDR channels alike."""
    data, _unread = read_fields_with(path, requests)
    return data


def read_fields_with(path: str | Path, requests: Sequence[FieldRequest]) -> tuple[McapData, Unread]:
    """Read ``requests`` from an MCAP file whose channels may be protobuf or ROS 2 CDR as well
    as JSON; the data and what could not be read."""
    p = Path(path)
    channels = Channels()
    decoders = Decoders(channels, summary_schemas(p))
    reader = FieldReader(p, requests, decoders=decoders, channels=channels)
    with walking(p, reader.walk, reader.parser.close) as summary:
        data = reader.result(summary if not reader.notes.damaged else None)
    refuse_unread(p, reader.walk)
    topics = {
        t: f"message encoding {e!r} is not one amtlog reads"
        for t, e in sorted(reader.fields.skipped_encodings.items())
    }
    topics.update(decoders.not_decoded)
    return data, Unread(topics, decoders.unavailable)
