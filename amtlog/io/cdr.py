"""ROS 2 CDR payloads decoded column-wise: every message of a channel at once, with numpy.

The official decoder (mcap-ros2-support) builds one Python object per message and reads
``ros2msg`` schemas only.  Here a schema (``ros2msg`` or ``ros2idl``) becomes a list of fields;
the byte offset of each field is then computed for all messages of a chunk together: a
fixed-size field moves every offset by the same amount, a string or sequence by the length
read from each message.  Numeric fields on a requested path are read with one gather.

CDR (XCDR1, the encoding ROS 2 writes): a 4-byte encapsulation header (``00 01``: little
endian, ``00 00``: big endian), then the fields in order, each aligned to its own size (at
most 8) counted from the end of the header.  Strings are a uint32 length (with the NUL) and
the bytes; a sequence is a uint32 count and its elements; a fixed array its elements.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amtlog.io.mcap.decode import ColumnDecoder, Columns, Offsets

# ros2msg / IDL primitive -> numpy dtype (little-endian; big endian is swapped after)
_PRIMITIVES: dict[str, str] = {
    "bool": "u1",
    "boolean": "u1",
    "byte": "u1",
    "octet": "u1",
    "char": "u1",
    "uint8": "u1",
    "int8": "i1",
    "int16": "<i2",
    "uint16": "<u2",
    "short": "<i2",
    "unsigned short": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "long": "<i4",
    "unsigned long": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "long long": "<i8",
    "unsigned long long": "<u8",
    "float32": "<f4",
    "float": "<f4",
    "float64": "<f8",
    "double": "<f8",
}
_STRINGS = {"string", "wstring"}
_BUILTIN = {
    "builtin_interfaces/Time": [("sec", "int32"), ("nanosec", "uint32")],
    "builtin_interfaces/Duration": [("sec", "int32"), ("nanosec", "uint32")],
}


class SchemaError(ValueError):
    """A schema this decoder cannot read (the message names what)."""


@dataclass(frozen=True)
class Field:
    """One field of a ROS 2 message definition: its name, type and array shape."""

    name: str
    type: str  # a primitive, "string", or a struct's normalised name
    array: int | None = None  # fixed length
    sequence: bool = False


Structs = dict[str, list[Field]]


def _norm(name: str) -> str:
    """``pkg/msg/Name``, ``pkg::msg::Name`` and ``pkg/Name`` are one type: ``pkg/Name``."""
    parts = [p for p in re.split(r"/|::", name.strip()) if p]
    if len(parts) == 3 and parts[1] in ("msg", "srv", "action"):
        parts = [parts[0], parts[2]]
    return "/".join(parts)


def _resolve(type_name: str, package: str) -> str:
    if type_name in _PRIMITIVES or type_name in _STRINGS:
        return type_name
    if type_name == "time":
        return "builtin_interfaces/Time"
    if type_name == "duration":
        return "builtin_interfaces/Duration"
    if type_name == "Header":
        return "std_msgs/Header"
    n = _norm(type_name)
    return n if "/" in n else f"{package}/{n}"


def parse_ros2msg(schema_name: str, text: str) -> Structs:
    """The structs of a concatenated ``ros2msg`` definition (the main one under
    ``schema_name``, the others under their ``MSG:`` names)."""
    structs: Structs = {}
    name = _norm(schema_name)
    current: list[Field] = []
    structs[name] = current
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("==="):
            continue
        if line.startswith("MSG:"):
            name = _norm(line[4:])
            current = []
            structs[name] = current
            continue
        tokens = line.split()
        if len(tokens) < 2:
            raise SchemaError(f"cannot read the line {line!r}")
        tname, fname = tokens[0], tokens[1]
        if "=" in fname or (len(tokens) > 2 and tokens[2].startswith("=")):
            continue  # a constant
        package = name.split("/")[0]
        array: int | None = None
        sequence = False
        m = re.fullmatch(r"(.+?)\[(<=)?(\d*)\]", tname)
        if m:
            tname = m.group(1)
            if m.group(3) and not m.group(2):
                array = int(m.group(3))
            else:
                sequence = True
        tname = re.sub(r"<=\d+$", "", tname)  # bounded string
        current.append(Field(fname, _resolve(tname, package), array, sequence))
    return structs


def _strip_idl(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    text = re.sub(r"//[^\n]*", " ", text)
    text = re.sub(r"^\s*#[^\n]*", " ", text, flags=re.M)
    # annotations, with or without arguments: @default (value=0.0), @key
    text = re.sub(r"@\w+(\s*\((?:[^()]|\([^()]*\))*\))?", " ", text)
    return text


def parse_ros2idl(text: str) -> Structs:  # noqa: C901 (a parser of the IDL subset ROS 2 writes: a branch per construct)
    """The structs of a ``ros2idl`` schema (all ``IDL:`` sections), by normalised name."""
    structs: Structs = {}
    typedefs: dict[str, tuple[str, int | None]] = {}
    tokens = re.findall(r"::|[A-Za-z_]\w*|\d+|[{}<>;,\[\]=]|\S", _strip_idl(text))
    scope: list[str] = []
    opened: list[str] = []  # what each open brace belongs to
    i = 0

    def type_at(j: int) -> tuple[str, int, bool]:
        """A type starting at token j: (name, next index, is sequence)."""
        if tokens[j] == "sequence":
            inner, j2, _ = type_at(j + 2)  # skip '<'
            if tokens[j2] == ",":
                j2 += 2
            return inner, j2 + 1, True  # skip '>'
        if tokens[j] == "unsigned":
            if tokens[j + 1] == "long" and tokens[j + 2] == "long":
                return "unsigned long long", j + 3, False
            return f"unsigned {tokens[j + 1]}", j + 2, False
        if tokens[j] == "long" and tokens[j + 1] == "long":
            return "long long", j + 2, False
        if tokens[j] in ("string", "wstring"):
            if tokens[j + 1] == "<":
                return tokens[j], j + 4, False
            return tokens[j], j + 1, False
        name = [tokens[j]]
        j += 1
        while j < len(tokens) and tokens[j] == "::":
            name.append(tokens[j + 1])
            j += 2
        return "::".join(name), j, False

    def resolve(t: str) -> str:
        if t in typedefs:
            return typedefs[t][0]
        if t in _PRIMITIVES or t in _STRINGS:
            return t
        n = _norm(t)
        if "/" not in n and scope:
            return _norm("/".join([*scope, n]))
        return n

    while i < len(tokens):
        tok = tokens[i]
        if tok == "module":
            scope.append(tokens[i + 1])
            opened.append("module")
            i += 3
        elif tok == "struct":
            sname = _norm("/".join([*scope, tokens[i + 1]]))
            if tokens[i + 2] == ";":  # a forward declaration
                i += 3
                continue
            fields: list[Field] = []
            i += 3
            while tokens[i] != "}":
                t, i, seq = type_at(i)
                fname = tokens[i]
                i += 1
                array = None
                if tokens[i] == "[":
                    array = int(tokens[i + 1])
                    i += 3
                base, tdef_array = typedefs.get(t, (resolve(t), None))
                fields.append(Field(fname, base, array or tdef_array, seq))
                i += 1  # ';'
            structs[sname] = fields
            i += 2  # '}' ';'
        elif tok == "typedef":
            t, j, seq = type_at(i + 1)
            if seq:
                raise SchemaError("typedef of a sequence is not supported")
            alias = tokens[j]
            array = int(tokens[j + 2]) if tokens[j + 1] == "[" else None
            typedefs[alias] = (resolve(t), array)
            while tokens[i] != ";":
                i += 1
            i += 1
        elif tok in ("const", "enum", "union"):
            if tok == "enum":
                raise SchemaError("IDL enums are not supported")
            depth = 0
            while True:
                if tokens[i] == "{":
                    depth += 1
                elif tokens[i] == "}":
                    depth -= 1
                elif tokens[i] == ";" and depth == 0:
                    break
                i += 1
            i += 1
        elif tok == "}":
            if opened and opened.pop() == "module":
                scope.pop()
            i += 1
            if i < len(tokens) and tokens[i] == ";":
                i += 1
        else:
            i += 1
    return structs


def parse_schema(schema_name: str, encoding: str, data: bytes) -> Structs:
    """The structs of a ROS 2 schema (``ros2msg`` or ``ros2idl`` text)."""
    text = data.decode("utf-8")
    if encoding == "ros2idl":
        return parse_ros2idl(text)
    return parse_ros2msg(schema_name, text)


def _struct(structs: Structs, name: str) -> list[Field]:
    if name in _BUILTIN:
        return [Field(n, t) for n, t in _BUILTIN[name]]
    if name not in structs:
        raise SchemaError(f"type {name!r} is not defined in the schema")
    return structs[name]


def numeric_fields(structs: Structs, root: str, prefix: str = "") -> list[tuple[str, str]]:
    """(dotted path, type) of every numeric field outside arrays and sequences."""
    out: list[tuple[str, str]] = []
    for f in _struct(structs, _norm(root) if not prefix else root):
        path = f"{prefix}{f.name}"
        if f.array is not None or f.sequence:
            continue
        if f.type in _PRIMITIVES:
            out.append((path, f.type))
        elif f.type not in _STRINGS:
            out.extend(numeric_fields(structs, f.type, path + "."))
    return out


def _at(raw: bytes, pos: NDArray[np.int64], dtype: str) -> NDArray[Any]:
    """Values of ``dtype`` at byte positions ``pos`` of ``raw`` (unaligned, clipped)."""
    width = np.dtype(dtype).itemsize
    n = len(raw) - width + 1
    if n <= 0:
        return np.zeros(pos.size, dtype=dtype)
    view: NDArray[Any] = np.ndarray(shape=(n,), dtype=dtype, buffer=raw, strides=(1,))
    return view[np.clip(pos, 0, n - 1)]


class CdrDecoder(ColumnDecoder):
    """Reads the numeric fields ``paths`` of one schema from many CDR payloads at once."""

    def __init__(self, schema_name: str, encoding: str, data: bytes) -> None:
        self.structs = parse_schema(schema_name, encoding, data)
        self.root = _norm(schema_name)
        if self.root not in self.structs:
            raise SchemaError(f"schema {schema_name!r} does not define {schema_name}")
        self.fields = dict(numeric_fields(self.structs, self.root))

    def columns(self, raw: bytes, starts: Offsets, ends: Offsets, want: list[str]) -> Columns:
        """Values of ``want`` in the payloads ``raw[starts:ends]`` (NaN where a payload is
        too short or not plain CDR), and the number of such unreadable payloads."""
        enc = _at(raw, starts + 1, "u1")
        plain = ((_at(raw, starts, "u1") == 0) & (enc <= 1)) & (ends - starts >= 4)
        big = enc == 0
        base = starts + 4
        state = _Walk(raw, base, big, set(want))
        self._walk(state, self.root, "", base.copy())
        ok = plain & state.ok & (state.end <= ends)
        out = {p: np.where(ok & state.valid[p], v, np.nan) for p, v in state.values.items()}
        return out, int(np.count_nonzero(~ok))

    def _walk(self, st: _Walk, type_name: str, prefix: str, off: NDArray[np.int64]) -> None:
        """Walk one struct from offsets ``off``; ``st.end`` ends where it ends."""
        for f in _struct(self.structs, type_name):
            path = f"{prefix}{f.name}"
            if f.sequence:
                off = _align(off, st.base, 4)
                n = _at(st.raw, off, "<u4").astype(np.int64)
                n = np.where(st.big, _swap32(n), n)
                off = off + 4
                st.ok &= n <= (len(st.raw) - off)
                off = self._elements(st, f, n, off)
            elif f.array is not None:
                off = self._elements(st, f, np.full(off.size, f.array, dtype=np.int64), off)
            else:
                off = self._one(st, f.type, path, off)
        st.end = off

    def _elements(
        self, st: _Walk, f: Field, n: NDArray[np.int64], off: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        if f.type in _PRIMITIVES:
            size = np.dtype(_PRIMITIVES[f.type]).itemsize
            return np.where(n > 0, _align(off, st.base, size) + n * size, off)
        most = int(n.max()) if n.size else 0
        if most > 4096:
            st.ok &= n <= 4096
            most = 4096
        for k in range(most):
            before = st.ok.copy()
            nxt = self._one(st, f.type, None, off)
            has = n > k  # messages without a k-th element read garbage here: not theirs
            st.ok = np.where(has, st.ok, before)
            off = np.where(has, nxt, off)
        return off

    def _one(
        self, st: _Walk, type_name: str, path: str | None, off: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        if type_name in _PRIMITIVES:
            dt = _PRIMITIVES[type_name]
            size = np.dtype(dt).itemsize
            off = _align(off, st.base, size)
            if path is not None and path in st.want:
                v = _at(st.raw, off, dt)
                if size > 1 and st.big.any():
                    v = np.where(st.big, v.byteswap(), v)
                st.values[path] = v.astype(np.float64)
                st.valid[path] = off + size <= len(st.raw)
            return off + size
        if type_name in _STRINGS:
            if type_name == "wstring":
                raise SchemaError("wstring fields are not supported")
            off = _align(off, st.base, 4)
            n = _at(st.raw, off, "<u4").astype(np.int64)
            n = np.where(st.big, _swap32(n), n)
            st.ok &= n <= (len(st.raw) - off)
            return off + 4 + np.minimum(n, len(st.raw))
        sub = _Walk(st.raw, st.base, st.big, st.want, st.values, st.valid, st.ok)
        # inside an array or sequence (path None) no field is read: a prefix no path has
        self._walk(sub, type_name, "\0." if path is None else path + ".", off)
        st.ok = sub.ok
        return sub.end


def _swap32(n: NDArray[np.int64]) -> NDArray[np.int64]:
    return n.astype(np.uint32).byteswap().astype(np.int64)


def _align(off: NDArray[np.int64], base: NDArray[np.int64], size: int) -> NDArray[np.int64]:
    a = min(size, 8)
    if a == 1:
        return off
    return base + ((off - base + a - 1) // a) * a


class _Walk:
    def __init__(
        self,
        raw: bytes,
        base: NDArray[np.int64],
        big: NDArray[np.bool_],
        want: set[str],
        values: dict[str, NDArray[np.float64]] | None = None,
        valid: dict[str, NDArray[np.bool_]] | None = None,
        ok: NDArray[np.bool_] | None = None,
    ) -> None:
        self.raw = raw
        self.base = base
        self.big = big
        self.want = want
        self.values: dict[str, NDArray[np.float64]] = {} if values is None else values
        self.valid: dict[str, NDArray[np.bool_]] = {} if valid is None else valid
        self.ok: NDArray[np.bool_] = np.ones(base.size, dtype=bool) if ok is None else ok
        self.end = base
