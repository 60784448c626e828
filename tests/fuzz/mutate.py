"""Structure-aware mutations of amtlog's inputs, each a pure function of a seeded RNG.

MCAP files are mutated as records (the framing every reader must survive), inside chunks
(decompressed, changed, compressed again, with or without a fixed CRC), in the summary
section and footer, and as messages rewritten by the official ``mcap`` writer (payload
values, log times, topics, encodings).  CSV files are mutated as cells, rows, bytes and
line endings; bed and clutch TOML files as values (NaN, inf, negative, wrong types), keys
and bytes.  Every mutation returns the new bytes and a short name of what it did.
"""

from __future__ import annotations

import json
import random
import re
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_MESSAGE, OP_CHUNK, OP_CHANNEL = 0x02, 0x05, 0x06, 0x04
OP_CHUNK_INDEX, OP_STATISTICS, OP_MESSAGE_INDEX = 0x08, 0x0B, 0x07

# values a sensor, a logger or a hand editor has been seen to put where a number belongs
EXTREME_NUMBERS = [
    "0", "-0.0", "1e308", "-1e308", "1e400", "-1e400", "5e-324", "65535", "-65535",
    "4294967295", "9223372036854775807", "18446744073709551615", "1e17", "1e8", "1e300",
    "-1e300", "123456789012345678901234567890", "0.1", "-1",
]  # fmt: skip
JSON_JUNK = [
    '"abc"', '""', "{}", "[]", "true", "false", "null", "NaN", "Infinity", "-Infinity",
    '{"a": 1}', "[1, 2]", '"1.5"', "1e400",
]  # fmt: skip
CSV_JUNK = ["", "abc", "nan", "NaN", "inf", "-inf", "1,5", "0x10", " ", '"', "1e", "--1", "\t"]
TOML_JUNK = [
    "nan", "inf", "-inf", "+inf", "-1", "0", "-0.0", "1e308", "1e-320", "true", "false",
    '"x"', '""', "[]", "{}", "[1, 2]", "[nan, 1, 2]", "9223372036854775807", "-9223372036854775808",
    "1979-05-27", '"\\u0000"', "[[1]]", "{ a = 1 }",
]  # fmt: skip
LOG_TIMES = [0, 1, 2**63 - 1, 2**63, 2**64 - 1, 2**62, 10**18, 10**19]


@dataclass(frozen=True)
class Mutated:
    data: bytes
    what: str


# --- MCAP records ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Record:
    pos: int  # byte of its opcode
    op: int
    length: int  # body length

    @property
    def body(self) -> int:
        return self.pos + 9

    @property
    def end(self) -> int:
        return self.pos + 9 + self.length


def records(data: bytes) -> list[Record]:
    """The file's records from after the magic to the footer (as far as they tile)."""
    out: list[Record] = []
    off = len(MAGIC)
    while off + 9 <= len(data) - len(MAGIC):
        op, ln = struct.unpack_from("<BQ", data, off)
        if off + 9 + ln > len(data):
            break
        out.append(Record(off, op, ln))
        off += 9 + ln
        if op == OP_FOOTER:
            break
    return out


def inner_records(raw: bytes) -> list[Record]:
    out: list[Record] = []
    off = 0
    while off + 9 <= len(raw):
        op, ln = struct.unpack_from("<BQ", raw, off)
        if off + 9 + ln > len(raw):
            break
        out.append(Record(off, op, ln))
        off += 9 + ln
    return out


def _decompress(comp: str, data: bytes, size: int) -> bytes:
    if comp == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if comp == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    return data


def _compress(comp: str, raw: bytes) -> bytes:
    if comp == "zstd":
        import zstandard

        return zstandard.ZstdCompressor().compress(raw)
    if comp == "lz4":
        import lz4.frame

        return bytes(lz4.frame.compress(raw))
    return raw


def _chunk_parts(body: bytes) -> tuple[int, int, int, int, str, bytes]:
    start, end, usize, ucrc, clen = struct.unpack_from("<QQQII", body, 0)
    comp = body[32 : 32 + clen].decode()
    (dlen,) = struct.unpack_from("<Q", body, 32 + clen)
    return start, end, usize, ucrc, comp, body[40 + clen : 40 + clen + dlen]


def _chunk_body(start: int, end: int, raw: bytes, comp: str, crc: int | None) -> bytes:
    data = _compress(comp, raw)
    c = comp.encode()
    ucrc = zlib.crc32(raw) if crc is None else crc
    return (
        struct.pack("<QQQII", start, end, len(raw), ucrc, len(c))
        + c
        + struct.pack("<Q", len(data))
        + data
    )


def _replace(data: bytes, rec: Record, body: bytes) -> bytes:
    return data[: rec.pos] + struct.pack("<BQ", rec.op, len(body)) + body + data[rec.end :]


def _odd_number(rng: random.Random, bits: int = 64) -> int:
    odd: list[int] = [
        0, 1, 2 ** (bits - 1) - 1, 2**bits - 1, rng.randrange(2**bits), rng.randrange(1 << 20)
    ]  # fmt: skip
    return rng.choice(odd)


def mutate_payload(rng: random.Random, payload: bytes) -> tuple[bytes, str]:
    """One JSON message payload changed: a value replaced by junk, a field dropped, the
    text cut, nested deeply, or made binary."""
    try:
        obj = json.loads(payload)
    except ValueError:
        obj = None
    r = rng.random()
    if isinstance(obj, dict) and obj and r < 0.6:
        key = rng.choice(sorted(obj))
        if rng.random() < 0.15:
            del obj[key]
            return json.dumps(obj).encode(), f"payload: dropped {key}"
        value = rng.choice(JSON_JUNK + EXTREME_NUMBERS)
        obj[key] = "@@"
        return json.dumps(obj).replace('"@@"', value).encode(), f"payload: {key} = {value}"
    if r < 0.7:
        return payload[: rng.randrange(len(payload) + 1)], "payload: cut"
    if r < 0.8:
        depth = rng.choice([100, 5000, 100000])
        return b"[" * depth + b"]" * depth, f"payload: nested {depth} deep"
    if r < 0.9:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64))), "payload: binary"
    return payload.replace(b"}", b', "x": "' + b"y" * 100000 + b'"}'), "payload: long string"


def mcap_bitflip(rng: random.Random, data: bytes) -> Mutated:
    b = bytearray(data)
    n = rng.choice([1, 1, 2, 8, 64])
    for _ in range(n):
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
    return Mutated(bytes(b), f"mcap: {n} bit flips")


def mcap_record_length(rng: random.Random, data: bytes) -> Mutated:
    rs = records(data)
    rec = rng.choice(rs)
    new = rng.choice([0, 1, rec.length - 1, rec.length + 1, 2**63 - 1, 2**64 - 1, len(data)])
    b = bytearray(data)
    struct.pack_into("<Q", b, rec.pos + 1, new % 2**64)
    return Mutated(bytes(b), f"mcap: record 0x{rec.op:02x} length {rec.length} -> {new}")


def mcap_truncate(rng: random.Random, data: bytes) -> Mutated:
    rs = records(data)
    if rng.random() < 0.5:
        cut = rng.randrange(len(data))
    else:
        cut = rng.choice(rs).pos + rng.choice([0, 1, 9, 20])
    return Mutated(data[:cut], f"mcap: truncated at {cut}")


def mcap_record_shuffle(rng: random.Random, data: bytes) -> Mutated:
    rs = [r for r in records(data) if r.op != OP_FOOTER]
    i = rng.randrange(len(rs))
    a = rs[i]
    blob = data[a.pos : a.end]
    kind = rng.choice(["delete", "duplicate", "swap"])
    if kind == "delete":
        return Mutated(data[: a.pos] + data[a.end :], f"mcap: deleted record 0x{a.op:02x}")
    if kind == "duplicate":
        return Mutated(data[: a.end] + blob + data[a.end :], f"mcap: duplicated 0x{a.op:02x}")
    b = rs[(i + 1) % len(rs)]
    if b.pos < a.pos:
        a, b = b, a
    if a.end > b.pos:
        return Mutated(data, "mcap: nothing")
    out = data[: a.pos] + data[b.pos : b.end] + data[a.end : b.pos] + data[a.pos : a.end]
    return Mutated(out + data[b.end :], f"mcap: swapped 0x{a.op:02x} and 0x{b.op:02x}")


def mcap_chunk_inner(rng: random.Random, data: bytes) -> Mutated:
    """A chunk decompressed, one of its records changed, compressed again; its CRC fixed
    (the reader must then read the change) or, sometimes, left as it was."""
    chunks = [r for r in records(data) if r.op == OP_CHUNK]
    if not chunks:
        return mcap_bitflip(rng, data)
    rec = rng.choice(chunks)
    body = data[rec.body : rec.end]
    start, end, usize, ucrc, comp, cdata = _chunk_parts(body)
    raw = _decompress(comp, cdata, usize)
    inner = inner_records(raw)
    msgs = [r for r in inner if r.op == OP_MESSAGE]
    choice = rng.random()
    what: str
    if msgs and choice < 0.4:  # a message's log_time
        m = rng.choice(msgs)
        lt = rng.choice([*LOG_TIMES, _odd_number(rng)])
        b = bytearray(raw)
        struct.pack_into("<Q", b, m.body + 6, lt % 2**64)
        raw, what = bytes(b), f"chunk: message log_time -> {lt}"
    elif msgs and choice < 0.75:  # a message's payload
        m = rng.choice(msgs)
        payload, what = mutate_payload(rng, raw[m.body + 22 : m.end])
        body_new = raw[m.body : m.body + 22] + payload
        raw = raw[: m.pos] + struct.pack("<BQ", OP_MESSAGE, len(body_new)) + body_new + raw[m.end :]
        what = f"chunk: {what}"
    elif choice < 0.85:  # a channel record's topic or encoding
        chans = [r for r in inner if r.op == OP_CHANNEL]
        if not chans:
            return mcap_bitflip(rng, data)
        c = rng.choice(chans)
        b = bytearray(raw)
        i = c.body + 4 + 4 + rng.randrange(max(c.length - 8, 1))
        b[min(i, c.end - 1)] = rng.randrange(256)
        raw, what = bytes(b), "chunk: channel record byte"
    else:  # an inner record's length
        r = rng.choice(inner)
        b = bytearray(raw)
        struct.pack_into("<Q", b, r.pos + 1, _odd_number(rng))
        raw, what = bytes(b), f"chunk: inner record 0x{r.op:02x} length"
    keep_crc = rng.random() < 0.2
    new = _chunk_body(start, end, raw, comp, ucrc if keep_crc else None)
    return Mutated(_replace(data, rec, new), what + (" (stale CRC)" if keep_crc else ""))


def mcap_chunk_header(rng: random.Random, data: bytes) -> Mutated:
    """A chunk's start/end time, uncompressed size or compression name changed."""
    chunks = [r for r in records(data) if r.op == OP_CHUNK]
    if not chunks:
        return mcap_bitflip(rng, data)
    rec = rng.choice(chunks)
    b = bytearray(data)
    field = rng.choice(["start", "end", "usize", "comp"])
    if field == "comp":
        body = data[rec.body : rec.end]
        start, end, usize, ucrc, _comp, cdata = _chunk_parts(body)
        name = rng.choice(["", "gzip", "zstd", "lz4", "x" * 300, "ZSTD"])
        c = name.encode()
        new = (
            struct.pack("<QQQII", start, end, usize, ucrc, len(c))
            + c
            + struct.pack("<Q", len(cdata))
            + cdata
        )
        return Mutated(_replace(data, rec, new), f"chunk header: compression {name!r}")
    off = {"start": 0, "end": 8, "usize": 16}[field]
    struct.pack_into("<Q", b, rec.body + off, _odd_number(rng))
    return Mutated(bytes(b), f"chunk header: {field}")


def mcap_summary(rng: random.Random, data: bytes) -> Mutated:
    """A field of a summary-section record (chunk index, statistics, channel, offsets) or of
    the footer set to an odd value."""
    if len(data) < 8 + 29:
        return mcap_bitflip(rng, data)
    foot = len(data) - len(MAGIC) - 29
    summary_start, _offset_start, _crc = struct.unpack_from("<QQI", data, foot + 9)
    b = bytearray(data)
    if rng.random() < 0.2 or not 0 < summary_start < foot:
        field = rng.choice([foot + 9, foot + 17])
        struct.pack_into("<Q", b, field, _odd_number(rng))
        return Mutated(bytes(b), "footer: summary offset")
    recs = [r for r in records(data) if r.pos >= summary_start and r.op != OP_FOOTER]
    if not recs:
        return mcap_bitflip(rng, data)
    rec = rng.choice(recs)
    if rec.length < 8:
        return mcap_bitflip(rng, data)
    off = rec.body + rng.randrange(rec.length - 7)
    if rng.random() < 0.5:
        struct.pack_into("<Q", b, off, _odd_number(rng))
    else:
        b[off] = rng.randrange(256)
    return Mutated(bytes(b), f"summary: record 0x{rec.op:02x} field at +{off - rec.body}")


def mcap_messages(rng: random.Random, src: str) -> tuple[Callable[..., object], str]:
    """A mutation of the message stream for the official writer (tests/inputs.rewrite_mcap)."""
    kind = rng.choice(["payload", "log_time", "log_time", "drop", "topic", "many"])
    n = rng.randrange(3000)
    if kind == "payload":

        def mutate(i: int, topic: str, lt: int, d: bytes) -> tuple[int, bytes] | None:
            return (lt, mutate_payload(random.Random(f"{src}{i}"), d)[0]) if i == n else (lt, d)

        return mutate, f"writer: payload of message {n}"
    if kind == "log_time":
        value = rng.choice(LOG_TIMES)
        jump = rng.choice([None, -(10**9), 10**15, -(10**18)])

        def mutate(i: int, topic: str, lt: int, d: bytes) -> tuple[int, bytes] | None:
            if i != n:
                return lt, d
            return (value if jump is None else max(0, min(2**64 - 1, lt + jump))), d

        return mutate, f"writer: log_time of message {n} -> {value if jump is None else jump}"
    if kind == "drop":
        every = rng.choice([2, 3, 10, 100])

        def mutate(i: int, topic: str, lt: int, d: bytes) -> tuple[int, bytes] | None:
            return None if i % every == 0 else (lt, d)

        return mutate, f"writer: every {every}th message dropped"
    if kind == "topic":
        return (lambda i, topic, lt, d: (lt, d)), "writer: rewritten as is"
    glitch = rng.choice(JSON_JUNK + EXTREME_NUMBERS)

    def many(i: int, topic: str, lt: int, d: bytes) -> tuple[int, bytes] | None:
        if i % 97 != n % 97:
            return lt, d
        obj = json.loads(d)
        key = sorted(obj)[i % len(obj)]
        obj[key] = "@@"
        return lt, json.dumps(obj).replace('"@@"', glitch).encode()

    return many, f"writer: every 97th message's field = {glitch}"


MCAP_MUTATIONS = [
    mcap_bitflip,
    mcap_record_length,
    mcap_truncate,
    mcap_record_shuffle,
    mcap_chunk_inner,
    mcap_chunk_inner,
    mcap_chunk_header,
    mcap_summary,
    mcap_summary,
]


# --- CSV ---------------------------------------------------------------------------------------


def csv_mutate(rng: random.Random, data: bytes) -> Mutated:  # noqa: C901 (a branch per damage)
    text = data.decode("utf-8", "replace")
    lines = text.split("\n")
    r = rng.random()
    if r < 0.35:  # a cell
        i = rng.randrange(1, max(len(lines) - 1, 2))
        cells = lines[i].split(",")
        j = rng.randrange(len(cells))
        v = rng.choice(EXTREME_NUMBERS + CSV_JUNK)
        cells[j] = v
        lines[i] = ",".join(cells)
        return Mutated("\n".join(lines).encode(), f"csv: line {i + 1} cell {j} = {v!r}")
    if r < 0.45:  # the header
        cells = lines[0].split(",")
        j = rng.randrange(len(cells))
        op = rng.choice(["drop", "dup", "rename", "empty"])
        if op == "drop":
            del cells[j]
        elif op == "dup":
            cells.insert(j, cells[j])
        elif op == "rename":
            cells[j] = cells[j] + rng.choice(["_x", " ", "\x00", "é"])
        else:
            cells[j] = ""
        lines[0] = ",".join(cells)
        return Mutated("\n".join(lines).encode(), f"csv: header {op} column {j}")
    if r < 0.6:  # rows
        i = rng.randrange(1, max(len(lines) - 1, 2))
        op = rng.choice(["delete", "duplicate", "swap", "blank", "ragged"])
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap" and i + 1 < len(lines):
            lines[i], lines[i + 1] = lines[i + 1], lines[i]
        elif op == "blank":
            lines[i] = ""
        else:
            lines[i] = lines[i] + ",1,2,3" if rng.random() < 0.5 else lines[i].rsplit(",", 1)[0]
        return Mutated("\n".join(lines).encode(), f"csv: row {i + 1} {op}")
    if r < 0.7:
        return Mutated(data[: rng.randrange(len(data) + 1)], "csv: truncated")
    if r < 0.8:
        b = bytearray(data)
        for _ in range(rng.choice([1, 4, 32])):
            b[rng.randrange(len(b))] = rng.randrange(256)
        return Mutated(bytes(b), "csv: bytes")
    op = rng.choice(["bom", "crlf", "cr", "semicolon", "quotes", "nul", "long"])
    if op == "bom":
        return Mutated(b"\xef\xbb\xbf" + data, "csv: BOM")
    if op == "crlf":
        return Mutated(data.replace(b"\n", b"\r\n"), "csv: CRLF")
    if op == "cr":
        return Mutated(data.replace(b"\n", b"\r"), "csv: bare CR")
    if op == "semicolon":
        return Mutated(data.replace(b",", b";"), "csv: semicolons")
    if op == "quotes":
        i = rng.randrange(len(lines))
        lines[i] = '"' + lines[i]
        return Mutated("\n".join(lines).encode(), f"csv: open quote on line {i + 1}")
    if op == "nul":
        return Mutated(data.replace(b",", b"\x00", 3), "csv: NUL bytes")
    i = rng.randrange(1, max(len(lines) - 1, 2))
    lines[i] = lines[i] + "," + "9" * 100000
    return Mutated("\n".join(lines).encode(), "csv: a 100 kB cell")


# --- TOML --------------------------------------------------------------------------------------


_KEY_LINE = re.compile(r"^(\s*)([\w.\"]+)(\s*=\s*)(.*)$")


def toml_mutate(rng: random.Random, data: bytes) -> Mutated:
    text = data.decode("utf-8", "replace")
    lines = text.split("\n")
    keyed = [i for i, ln in enumerate(lines) if _KEY_LINE.match(ln)]
    r = rng.random()
    if keyed and r < 0.6:
        i = rng.choice(keyed)
        m = _KEY_LINE.match(lines[i])
        assert m is not None
        v = rng.choice(TOML_JUNK)
        if m.group(4).lstrip().startswith("{") and rng.random() < 0.5:
            # inside an inline table: one entry's value
            # a function, not a template: a value such as "\\u0000" is not an escape
            v2 = re.sub(r"=\s*[^,}]+", lambda _m: f"= {v}", m.group(4), count=1)
            lines[i] = m.group(1) + m.group(2) + m.group(3) + v2
        elif m.group(4).lstrip().startswith("[") and rng.random() < 0.5:
            v2 = re.sub(r"\[\s*[^,\]]+", lambda _m: f"[{v}", m.group(4), count=1)
            lines[i] = m.group(1) + m.group(2) + m.group(3) + v2
        else:
            lines[i] = m.group(1) + m.group(2) + m.group(3) + v
        return Mutated("\n".join(lines).encode(), f"toml: {m.group(2)} = {v}")
    if r < 0.7 and keyed:
        i = rng.choice(keyed)
        op = rng.choice(["delete", "duplicate"])
        if op == "delete":
            del lines[i]
        else:
            lines.insert(i, lines[i])
        return Mutated("\n".join(lines).encode(), f"toml: {op} line {i + 1}")
    if r < 0.8:
        add = rng.choice(
            ["bogus = 1", "[bogus]", "[channels.gear]\nfield = true", "clutch = 5",
             "[limits]\nmax_start_time_s = inf", "[sensors]\noutput_teeth = 0", "[[x]]"]
        )  # fmt: skip
        return Mutated((text + "\n" + add + "\n").encode(), f"toml: added {add.splitlines()[0]}")
    if r < 0.9:
        return Mutated(data[: rng.randrange(len(data) + 1)], "toml: truncated")
    b = bytearray(data)
    for _ in range(rng.choice([1, 3, 16])):
        b[rng.randrange(len(b))] = rng.randrange(256)
    return Mutated(bytes(b), "toml: bytes")


# --- values a start-up's estimate depends on (plausibility) -----------------------------------

# what a sensor or a logger puts into one sample of a slipping start-up: an error code, a
# dropout, a sign flip, a spike
GLITCH_VALUES = ["65535", "0", "-65535", "4294967295", "-1", "1e6"]
SPEED_FIELDS = ("motor_speed", "input_speed", "output_speed")
# a wrong scale on a channel or on the whole file (a unit, a gain, a sign)
SCALES = [1e6, 1e-6, 1e3, -1.0, 65535.0, 1e-3]


def slipping(rows: list[dict[str, float]]) -> list[int]:
    """The rows (speed samples with the gear they were taken in) of a slipping start-up: in
    gear, the input shaft or the output turning, the clutch not locked."""
    return [
        k
        for k, r in enumerate(rows)
        if r.get("gear", 0) != 0
        and r["input_speed"] < 0.98 * r["motor_speed"]
        and (r["input_speed"] > 0 or r["output_speed"] > 0)
    ]


def mcap_values(
    rng: random.Random, msgs: list[tuple[str, int, int, bytes]]
) -> tuple[Callable[..., object], str]:
    """A mutation of the values a start-up rests on (tests/inputs.rewrite_mcap): one or a few
    glitch samples (65535, a dropout to 0, ...) during a slip, on one speed field or the clutch
    position; or a field, or every value, scaled."""
    gear = 0.0
    rows: list[dict[str, float]] = []
    where: list[int] = []  # message index of each row
    clutch: list[int] = []  # clutch messages while the last speed sample slipped
    slip_now = False
    for i, (_topic, _lt, _pt, d) in enumerate(msgs):
        obj = json.loads(d)
        if "gear" in obj:
            gear = float(obj["gear"])
        elif "motor_speed" in obj:
            rows.append({**obj, "gear": gear})
            where.append(i)
            slip_now = bool(slipping(rows[-1:]))
        elif "clutch_position" in obj and slip_now:
            clutch.append(i)
    slip = [where[k] for k in slipping(rows)]
    kind = rng.choice(["glitch", "glitch", "glitches", "scale field", "scale all"])
    if kind.startswith("glitch") and slip:
        field = rng.choice([*SPEED_FIELDS, "clutch_position"])
        pool = clutch if field == "clutch_position" and clutch else slip
        n = 1 if kind == "glitch" else rng.choice([2, 3, 5])
        at = set(rng.sample(pool, min(n, len(pool))))
        value = rng.choice(GLITCH_VALUES)

        def glitch(i: int, topic: str, lt: int, d: bytes) -> tuple[int, bytes] | None:
            if i not in at:
                return lt, d
            obj = json.loads(d)
            if field not in obj:
                return lt, d
            obj[field] = "@@"
            return lt, json.dumps(obj).replace('"@@"', value).encode()

        return glitch, f"values: {field} = {value} at {len(at)} slip samples"
    factor = rng.choice(SCALES)
    fields = {rng.choice([*SPEED_FIELDS, "clutch_position"])} if kind == "scale field" else None

    def scale(i: int, topic: str, lt: int, d: bytes) -> tuple[int, bytes] | None:
        obj = json.loads(d)
        for k, v in obj.items():
            if k != "gear" and (fields is None or k in fields) and isinstance(v, int | float):
                obj[k] = v * factor
        return lt, json.dumps(obj).encode()

    return scale, f"values: {'every value' if fields is None else min(fields)} x {factor:g}"


def csv_values(rng: random.Random, data: bytes) -> Mutated:
    """The CSV counterpart of :func:`mcap_values` (columns time, motor_speed, input_speed,
    output_speed, clutch_position, gear)."""
    lines = data.decode().split("\n")
    head = lines[0].split(",")
    rows: list[dict[str, float]] = []
    at_line: list[int] = []
    for i, ln in enumerate(lines[1:], 1):
        cells = ln.split(",")
        if len(cells) == len(head):
            rows.append(dict(zip(head, map(float, cells), strict=True)))
            at_line.append(i)
    slip = [at_line[k] for k in slipping(rows)]
    kind = rng.choice(["glitch", "glitch", "glitches", "scale column", "scale all"])
    if kind.startswith("glitch") and slip:
        col = head.index(rng.choice([*SPEED_FIELDS, "clutch_position"]))
        n = 1 if kind == "glitch" else rng.choice([2, 3, 5])
        at = rng.sample(slip, min(n, len(slip)))
        value = rng.choice(GLITCH_VALUES)
        for i in at:
            cells = lines[i].split(",")
            cells[col] = value
            lines[i] = ",".join(cells)
        return Mutated("\n".join(lines).encode(), f"values: {head[col]} = {value} at {n} slip rows")
    factor = rng.choice(SCALES)
    names = [*SPEED_FIELDS, "clutch_position"]
    cols = (
        {head.index(rng.choice(names))}
        if kind == "scale column"
        else {head.index(c) for c in names}
    )
    for i in at_line:
        cells = lines[i].split(",")
        for j in cols:
            cells[j] = repr(float(cells[j]) * factor)
        lines[i] = ",".join(cells)
    what = "every value" if len(cols) > 1 else head[min(cols)]
    return Mutated("\n".join(lines).encode(), f"values: {what} x {factor:g}")


def bed_physics(rng: random.Random, data: bytes) -> Mutated:
    """The bed's physics changed to numbers that parse but may not be true: the clutch
    curve negated or scaled, ratios, efficiencies or the input inertia off by orders."""
    text = data.decode()
    kind = rng.choice(["coefficients", "coefficients", "ratios", "efficiency", "input inertia"])
    factor = rng.choice([-1.0, 1e6, 1e-6, 65535.0, -1e-3, 1e3])

    def scaled(m: re.Match[str]) -> str:
        return repr(float(m.group(0)) * factor)

    def in_table(m: re.Match[str]) -> str:  # a gear's value in an inline table
        return "= " + repr(float(m.group(1)) * factor)

    num = r"-?\d+\.?\d*(?:e[-+]?\d+)?"
    out = []
    for ln in text.split("\n"):
        key = ln.split("=", 1)[0].strip()
        if kind == "coefficients" and key == "coefficients":
            body = ln.partition("#")[0]
            lo, _, hi = body.partition("[")
            if rng.random() < 0.3:  # one coefficient only
                vals = hi.split("]")[0].split(",")
                j = rng.randrange(len(vals))
                vals[j] = repr(float(vals[j]) * factor)
                ln = f"{lo}[{', '.join(v.strip() for v in vals)}]"
            else:
                ln = lo + "[" + re.sub(num, scaled, hi)
        elif kind in ("ratios", "efficiency") and key == kind:
            ln = re.sub(r"=\s*(" + num + ")", in_table, ln)
        elif kind == "input inertia" and key == "input_inertia_kgm2":
            ln = f"input_inertia_kgm2 = {float(ln.split('=')[1]) * abs(factor)!r}"
        out.append(ln)
    return Mutated("\n".join(out).encode(), f"bed physics: {kind} x {factor:g}")
