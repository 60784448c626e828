"""Message payloads to numeric columns: JSON in bulk (polars), protobuf and ROS 2 CDR by schema.

JSON payloads of many chunks go to polars in one ``read_ndjson`` call (:func:`parse_batch`);
no message is decoded by ``json.loads`` unless polars refuses the batch.  Protobuf and CDR
channels are decoded column-wise by a :class:`ColumnDecoder` (:mod:`amtlog.io.protobuf`,
:mod:`amtlog.io.cdr`), made by :func:`make_decoder` from the channel's schema.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog.io.mcap.summary import SchemaRecord

# message encoding -> schema encodings it is read with
DECODED_ENCODINGS: dict[str, tuple[str, ...]] = {
    "protobuf": ("protobuf",),
    "cdr": ("ros2msg", "ros2idl"),
}
READ_ENCODINGS = ("json", *DECODED_ENCODINGS)


# --- decoding payloads in bulk ---------------------------------------------------------------


def json_schema(paths: Sequence[str]) -> tuple[dict[str, pl.DataType], list[str]]:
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


Parsed = tuple[dict[str, NDArray[np.float64]], int]


def parse_batch(
    data: bytes, n: int, schema: dict[str, pl.DataType], paths: Sequence[str]
) -> Parsed:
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


class Lines:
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


Offsets = NDArray[np.int64]  # byte positions in a chunk
Columns = tuple[dict[str, NDArray[np.float64]], int]  # values per path, payloads unreadable


class ColumnDecoder:
    """Decodes one channel's messages (protobuf or ROS 2 CDR) column-wise into numeric fields.

    A subclass sets ``fields`` (dotted path -> type name, every numeric field of its schema)
    and implements :meth:`columns` for the paths it has; :meth:`decode` answers for any.
    """

    fields: dict[str, str]

    def has(self, path: str) -> bool:
        return path in self.fields

    def decode(self, raw: bytes, starts: Offsets, ends: Offsets, paths: list[str]) -> Columns:
        """Values of ``paths`` in the payloads ``raw[starts:ends]`` (NaN where a payload does
        not decode or holds no value on the path, and on paths the schema lacks), and the
        number of payloads that did not decode."""
        cols, bad = self.columns(raw, starts, ends, [p for p in paths if p in self.fields])
        return {p: cols[p] if p in cols else np.full(starts.size, np.nan) for p in paths}, bad

    def columns(self, raw: bytes, starts: Offsets, ends: Offsets, want: list[str]) -> Columns:
        """The columns of ``want`` (paths of ``fields``) it could read, and the payloads that
        did not decode."""
        raise NotImplementedError


def make_decoder(message_encoding: str, schema: SchemaRecord | None) -> ColumnDecoder:
    """The decoder of one channel; ValueError (with the reason) when it cannot be read."""
    if schema is None:
        raise ValueError("its schema is not in the file")
    if schema.encoding not in DECODED_ENCODINGS.get(message_encoding, ()):
        raise ValueError(
            f"schema encoding {schema.encoding!r} does not go with message encoding"
            f" {message_encoding!r}"
        )
    if message_encoding == "protobuf":
        from amtlog.io.protobuf import ProtobufDecoder

        return ProtobufDecoder(schema.id, schema.name, schema.data)
    from amtlog.io.cdr import CdrDecoder

    return CdrDecoder(schema.name, schema.encoding, schema.data)
