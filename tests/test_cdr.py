"""amtlog's column-wise CDR reader against the official ROS 2 encoder and decoder
(mcap-ros2-support) on random message definitions, and its refusals."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from amtlog.io.cdr import CdrDecoder, parse_ros2idl

_PRIM = {
    "float64": st.floats(allow_nan=False, width=64),
    "float32": st.floats(allow_nan=False, width=32),
    "int8": st.integers(-128, 127),
    "uint8": st.integers(0, 255),
    "int16": st.integers(-(2**15), 2**15 - 1),
    "uint16": st.integers(0, 2**16 - 1),
    "int32": st.integers(-(2**31), 2**31 - 1),
    "uint32": st.integers(0, 2**32 - 1),
    "int64": st.integers(-(2**53), 2**53),
    "bool": st.booleans(),
}
_KINDS = [*_PRIM, "string", "float64[]", "uint8[3]", "Inner", "Inner[]", "string[]"]
_INNER = "string label\nfloat32 a\nint64 b\n"


def _value(kind: str) -> st.SearchStrategy[Any]:
    inner = st.fixed_dictionaries(
        {"label": st.text(max_size=5), "a": _PRIM["float32"], "b": _PRIM["int64"]}
    )
    other: dict[str, st.SearchStrategy[Any]] = {
        "string": st.text(max_size=7),
        "float64[]": st.lists(_PRIM["float64"], max_size=3),
        "uint8[3]": st.lists(_PRIM["uint8"], min_size=3, max_size=3),
        "Inner": inner,
        "Inner[]": st.lists(inner, max_size=2),
        "string[]": st.lists(st.text(max_size=3), max_size=3),
    }
    return other[kind] if kind in other else _PRIM[kind]


@st.composite
def schemas_and_messages(draw: Any) -> tuple[str, list[tuple[str, str]], list[dict[str, Any]]]:
    kinds = draw(st.lists(st.sampled_from(_KINDS), min_size=1, max_size=7))
    fields = [(f"f{i}", k) for i, k in enumerate(kinds)]
    text = "\n".join(f"{k.replace('Inner', 'pkg/Inner')} {n}" for n, k in fields)
    text += "\n" + "=" * 40 + "\nMSG: pkg/Inner\n" + _INNER
    msgs = draw(
        st.lists(st.fixed_dictionaries({n: _value(k) for n, k in fields}), min_size=1, max_size=6)
    )
    return text, fields, msgs


@settings(max_examples=60, deadline=None)
@given(schemas_and_messages())
def test_cdr_reader_matches_the_official_decoder(case: Any) -> None:
    from mcap.records import Schema
    from mcap_ros2._dynamic import serialize_dynamic
    from mcap_ros2.decoder import DecoderFactory

    text, _fields, msgs = case
    encode = serialize_dynamic("pkg/Test", text)["pkg/Test"]
    payloads = [bytes(encode(m)) for m in msgs]
    official = DecoderFactory().decoder_for(
        "cdr", Schema(id=1, name="pkg/Test", encoding="ros2msg", data=text.encode())
    )
    assert official is not None
    dec = CdrDecoder("pkg/Test", "ros2msg", text.encode())
    raw = b"".join(payloads)
    ends = np.cumsum([len(x) for x in payloads]).astype(np.int64)
    starts = ends - np.array([len(x) for x in payloads], dtype=np.int64)
    values, bad = dec.decode(raw, starts, ends, list(dec.fields))
    assert bad == 0
    for k, payload in enumerate(payloads):
        m = official(payload)
        for path, col in values.items():
            o = m
            for part in path.split("."):
                o = getattr(o, part)
            assert col[k] == pytest.approx(float(o), rel=1e-7, abs=0), path


def test_big_endian_and_short_payloads() -> None:
    dec = CdrDecoder("std_msgs/msg/Float64", "ros2msg", b"float64 data")
    le = b"\x00\x01\x00\x00" + struct.pack("<d", 1.5)
    be = b"\x00\x00\x00\x00" + struct.pack(">d", -2.25)
    short = b"\x00\x01\x00\x00" + b"\x01\x02"
    raw = le + be + short
    starts = np.array([0, len(le), len(le) + len(be)], dtype=np.int64)
    ends = np.array([len(le), len(le) + len(be), len(raw)], dtype=np.int64)
    values, bad = dec.decode(raw, starts, ends, ["data"])
    assert values["data"][:2].tolist() == [1.5, -2.25]
    assert np.isnan(values["data"][2]) and bad == 1


def test_idl_modules_typedefs_sequences_and_annotations() -> None:
    idl = b"""
    module pkg { module msg {
      typedef double Triple[3];
      struct Inner { @default (value=1) long n; };
      struct Outer {
        string<8> name;  // bounded
        sequence<pkg::msg::Inner, 4> inners;
        Triple xyz;
        unsigned long long count;
        pkg::msg::Inner last;
      };
    }; };
    """
    structs = parse_ros2idl(idl.decode())
    assert [f.name for f in structs["pkg/Outer"]] == ["name", "inners", "xyz", "count", "last"]
    dec = CdrDecoder("pkg/msg/Outer", "ros2idl", idl)
    assert dec.fields == {"count": "unsigned long long", "last.n": "long"}
    body = bytearray(b"\x00\x01\x00\x00")
    body += struct.pack("<I", 3) + b"ab\x00" + b"\x00"  # name, padded to 4
    body += struct.pack("<I", 2) + struct.pack("<ii", 7, 8)  # two Inner
    body += struct.pack("<ddd", 1.0, 2.0, 3.0)  # xyz at offset 20 -> aligned to 24? no: 20+4
    raw = bytes(body)
    # xyz doubles align to 8 from the header's end: offset 20 -> 24 (4 bytes of padding)
    raw = raw[:24] + b"\x00" * 4 + raw[24:]
    raw += struct.pack("<Q", 99) + struct.pack("<i", 5)
    values, bad = dec.decode(
        raw,
        np.array([0], dtype=np.int64),
        np.array([len(raw)], dtype=np.int64),
        ["count", "last.n"],
    )
    assert bad == 0
    assert values["count"][0] == 99 and values["last.n"][0] == 5
