"""Protobuf payloads of an MCAP channel: numeric fields by dotted path.

The schema (a serialized ``FileDescriptorSet``, MCAP schema encoding ``protobuf``) becomes a
message class through mcap-protobuf-support's decoder factory, the official one; the
payloads of a chunk are parsed by protobuf's C parser (upb) in one call, as the items of
a ``repeated`` field of a wrapper message made for the purpose, then the fields are read.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from amtlog.io.mcap.decode import ColumnDecoder, Columns, Offsets

_NUMERIC = {1, 2, 3, 4, 5, 6, 7, 8, 13, 14, 15, 16, 17, 18}  # FieldDescriptor.TYPE_*
_MESSAGE = 11


PACKAGES = ("mcap-protobuf-support", "protobuf")


class ProtobufUnavailable(ImportError):
    """The protobuf packages cannot be imported (an MCAP file has protobuf channels): the
    message says which and how to install them."""

    def __init__(self, exc: ImportError) -> None:
        module = exc.name or str(exc)
        if "mcap_protobuf" in module:
            lacking = [PACKAGES[0]]
        elif "google" in module:
            lacking = [PACKAGES[1]]
        else:
            lacking = list(PACKAGES)
        s = "s" if len(lacking) > 1 else ""
        super().__init__(
            f"reading protobuf messages needs the package{s} {' and '.join(lacking)}, which"
            f" cannot be imported here ({exc}): pip install {' '.join(lacking)}"
        )


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


class ProtobufDecoder(ColumnDecoder):
    """Reads numeric fields of one protobuf message type from many payloads."""

    def __init__(self, schema_id: int, schema_name: str, data: bytes) -> None:
        try:
            from google.protobuf import descriptor_pb2, message_factory
            from mcap.records import Schema
            from mcap_protobuf.decoder import DecoderFactory
        except ImportError as exc:  # dependencies of amtlog, yet an install may lack them
            raise ProtobufUnavailable(exc) from None
        decode = DecoderFactory().decoder_for(
            "protobuf", Schema(id=schema_id, name=schema_name, encoding="protobuf", data=data)
        )
        if decode is None:
            raise ValueError(f"no protobuf message {schema_name!r} in the schema")
        cls = type(decode(b""))
        self.cls = cls
        self.fields = dict(_numeric(cls.DESCRIPTOR, ""))
        # a wrapper with ``repeated <cls> items = 1`` in the message's own pool: all payloads
        # of a chunk are parsed by one ParseFromString
        desc = cls.DESCRIPTOR
        pool = desc.file.pool
        fd = descriptor_pb2.FileDescriptorProto(
            name=f"amtlog_batch_{desc.full_name}.proto",
            package="amtlog_batch",
            dependency=[desc.file.name],
            syntax="proto3",
        )
        m = fd.message_type.add(name="Batch_" + desc.full_name.replace(".", "_"))
        m.field.add(
            name="items",
            number=1,
            type=descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE,
            label=descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED,
            type_name="." + desc.full_name,
        )
        try:
            pool.Add(fd)
            self.batch: Any = message_factory.GetMessageClass(
                pool.FindMessageTypeByName(f"amtlog_batch.{m.name}")
            )
        except Exception:  # a pool that refuses: parse one payload at a time
            self.batch = None

    def columns(self, raw: bytes, starts: Offsets, ends: Offsets, want: list[str]) -> Columns:
        """Values of ``want`` in ``raw[starts:ends]``; NaN where a payload does not parse
        (counted) or a message on the path is absent."""
        n = starts.size
        out: dict[str, NDArray[np.float64]] = {}
        bad = 0
        mv = memoryview(raw)
        items: list[Any] | None = None
        if self.batch is not None:
            framed = b"".join(
                b"\x0a" + _varint(e - s) + mv[s:e]
                for s, e in zip(starts.tolist(), ends.tolist(), strict=True)
            )
            try:
                items = list(self.batch.FromString(framed).items)
            except Exception:
                items = None  # one bad payload: find it below
        if items is None:
            items = []
            for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
                try:
                    items.append(self.cls.FromString(mv[s:e]))
                except Exception:
                    items.append(None)
                    bad += 1
        for p in want:
            parts = p.split(".")
            col = out[p] = np.full(n, np.nan)
            if len(parts) == 1:
                name = parts[0]
                col[:] = [np.nan if m is None else getattr(m, name) for m in items]
                continue
            vals = []
            for m in items:
                o = m
                for k in parts[:-1]:
                    if o is None or not o.HasField(k):
                        o = None
                        break
                    o = getattr(o, k)
                vals.append(np.nan if o is None else getattr(o, parts[-1]))
            col[:] = vals
        return out, bad


def _numeric(desc: Any, prefix: str, depth: int = 0) -> list[tuple[str, str]]:
    """(dotted path, type name) of each numeric, non-repeated field (messages walked)."""
    out: list[tuple[str, str]] = []
    if depth > 8:
        return out
    for f in desc.fields:
        if getattr(f, "is_repeated", False) or getattr(f, "label", 1) == 3:
            continue
        path = f"{prefix}{f.name}"
        if f.type in _NUMERIC:
            out.append((path, _TYPE_NAMES.get(f.type, str(f.type))))
        elif f.type == _MESSAGE:
            out.extend(_numeric(f.message_type, path + ".", depth + 1))
    return out


_TYPE_NAMES = {
    1: "double",
    2: "float",
    3: "int64",
    4: "uint64",
    5: "int32",
    6: "fixed64",
    7: "fixed32",
    8: "bool",
    13: "uint32",
    14: "enum",
    15: "sfixed32",
    16: "sfixed64",
    17: "sint32",
    18: "sint64",
}
