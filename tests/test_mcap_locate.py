"""The MCAP reader's fast paths against the plain ones they stand in for.

- ``chunks._chain`` (a chunk's records found with numpy) against ``chunks._walk`` (one
  Python step per record), on the chunks the official writer makes and on damaged ones;
- ``chunks.locate_many`` (the messages of several chunks found at once) against
  ``chunks.locate`` of each chunk alone: the same messages, or None (then each chunk is
  located alone), never other ones;
- the prover's proof of a run of chunks at once (``plan._Prover._prove_joined``) against
  its chunk by chunk proof, on plain and damaged files;
- the scan and the pieces' read, which hand runs of plain chunks on at once, against the
  same chunk by chunk.

tests/test_mcap_differential.py compares every path to the values with the official reader.
"""

from __future__ import annotations

import io
import json
import random
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, IndexType, Writer

from amtlog.io.mcap import chunks as C
from amtlog.io.mcap import pieces as pieces_module
from amtlog.io.mcap import plan
from amtlog.io.mcap import reader as reader_module
from amtlog.io.mcap.pieces import PieceReader
from amtlog.io.mcap.reader import FieldRequest

REQUESTS = [
    FieldRequest("motor_speed"),
    FieldRequest("gear"),
    FieldRequest("clutch_position"),
    FieldRequest("clutch_torque"),
]


def _file(chunk_size: int, index: bool, n: int = 900) -> bytes:
    """Three JSON topics at their own rates and a topic of text, by the official writer."""
    buf = io.BytesIO()
    types = IndexType.ALL if index else IndexType.ALL & ~IndexType.MESSAGE
    w = Writer(buf, compression=CompressionType.ZSTD, chunk_size=chunk_size, index_types=types)
    w.start(profile="", library="amtlog tests")
    sid = w.register_schema("m", "jsonschema", b"{}")
    ids: dict[str, int] = {}

    def add(topic: str, t: int, data: bytes, k: int) -> None:
        if topic not in ids:
            ids[topic] = w.register_channel(topic, "text" if topic == "/log" else "json", sid)
        w.add_message(ids[topic], t, data, t, sequence=k)

    for i in range(n):
        t = 1_700_000_000_000_000_000 + i * 10_000_000
        add("/speeds", t, json.dumps({"motor_speed": 1480.0 + i, "i": i}).encode(), i)
        add("/clutch", t + 3, json.dumps({"clutch_position": i * 0.01}).encode(), i)
        if i % 50 == 0:
            add("/gear", t + 5, json.dumps({"gear": i // 50 % 4}).encode(), i)
        if i % 97 == 0:
            add("/log", t + 7, b"\x05" * (i % 40) + b"text", i)
    w.finish()
    return buf.getvalue()


def _chunk_data(data: bytes) -> list[tuple[bytes, np.ndarray]]:
    """Every chunk's records decompressed, with its message index offsets."""
    out: list[tuple[bytes, np.ndarray]] = []
    pos = 8
    index: list[np.ndarray] = []
    raw = None
    while pos + 9 <= len(data) - 8:
        op, ln = struct.unpack_from("<BQ", data, pos)
        body = data[pos + 9 : pos + 9 + ln]
        if op == 0x06:
            if raw is not None:
                out.append((raw, np.concatenate(index) if index else np.empty(0, np.int64)))
            raw, index = C.inflate(body, pos)[0], []
        elif op == 0x07 and raw is not None:
            index = C.add_index(index, body)
        pos += 9 + ln
    if raw is not None:
        out.append((raw, np.concatenate(index) if index else np.empty(0, np.int64)))
    return out


ChunkSets = dict[str, list[tuple[bytes, np.ndarray]]]


@pytest.fixture(scope="module")
def chunk_sets() -> ChunkSets:
    return {
        f"{size}-{'idx' if idx else 'noidx'}": _chunk_data(_file(size, idx))
        for size in (512, 4096, 64 * 1024)
        for idx in (True, False)
    }


def _walked(raw: bytes) -> tuple[tuple[np.ndarray, np.ndarray] | None, list[tuple[int, bytes]]]:
    others: list[tuple[int, bytes]] = []
    msgs = C._walk(raw, 0, len(raw), others)
    if msgs is None:
        return None, others
    a = np.array(msgs, dtype=np.int64).reshape(-1, 2)
    return (a[:, 0], a[:, 1]), others


def _same_walk(raw: bytes) -> None:
    others: list[tuple[int, bytes]] = []
    got = C._chain(raw, others)
    want, want_others = _walked(raw)
    if want is None:
        assert got is None
        return
    assert got is not None
    assert got[0].tolist() == want[0].tolist()
    assert got[1].tolist() == want[1].tolist()
    assert others == want_others


def _mutated(rng: random.Random, raw: bytes) -> bytes:
    b = bytearray(raw)
    kind = rng.random()
    if kind < 0.4 and b:
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.choice([5, 3, 4, rng.randrange(256)])
    elif kind < 0.7:
        b = b[: rng.randrange(len(b) + 1)]
    else:
        i = rng.randrange(len(b) + 1)
        b[i:i] = bytes([5] * rng.randint(1, 40))
    return bytes(b)


def test_chain_finds_what_the_walk_finds(chunk_sets: ChunkSets) -> None:
    for chunks in chunk_sets.values():
        for raw, _index in chunks:
            _same_walk(raw)
    rng = random.Random(5)
    small = [raw for raw, _ in chunk_sets["512-noidx"] + chunk_sets["4096-idx"]]
    for _ in range(1500):
        _same_walk(_mutated(rng, rng.choice(small)))
    for _ in range(1500):  # record streams of any opcode, lengths and bytes
        out = bytearray()
        for _ in range(rng.randint(0, 30)):
            body = bytes(
                rng.choice([5, 0, 123, rng.randrange(256)]) for _ in range(rng.randint(0, 50))
            )
            out += struct.pack("<BQ", rng.choice([5, 5, 5, 3, 4, 7]), len(body)) + body
        if out and rng.random() < 0.3:
            out[rng.randrange(len(out))] = rng.randrange(256)
        _same_walk(bytes(out))
    for raw in (b"", b"\x05", b"\x05" * 9, b"\x05" * 40):
        _same_walk(raw)


def _same_as_each(raws: list[bytes], indexes: list[np.ndarray | None]) -> bool:
    """locate_many's answer is each chunk's locate, joined; whether it answered."""
    many = C.locate_many(raws, indexes)
    if many is None:
        return False
    joined, loc, chunk = many
    assert joined == b"".join(raws)
    base = 0
    others: list[tuple[int, bytes]] = []
    for k, (raw, ix) in enumerate(zip(raws, indexes, strict=True)):
        one = C.locate(raw, ix)
        assert one is not None  # it answered: every chunk is plain
        others.extend(one.others)
        mine = chunk == k
        assert (loc.offsets[mine] - base).tolist() == one.offsets.tolist()
        assert loc.lengths[mine].tolist() == one.lengths.tolist()
        assert loc.channel_ids[mine].tolist() == one.channel_ids.tolist()
        assert loc.log_times[mine].tolist() == one.log_times.tolist()
        base += len(raw)
    assert loc.others == others
    return True


@pytest.mark.parametrize("layout", ["512-idx", "512-noidx", "4096-idx", "4096-noidx", "65536-idx"])
def test_locate_many_finds_what_each_locate_finds(chunk_sets: ChunkSets, layout: str) -> None:
    chunks = chunk_sets[layout]
    idx = layout.endswith("-idx")
    raws = [raw for raw, _ in chunks]
    indexes = [ix if idx else None for _, ix in chunks]
    for a in range(0, len(raws), 7):  # runs of plain chunks: always at once
        assert _same_as_each(raws[a : a + 7], indexes[a : a + 7])
    rng = random.Random(11)
    answered = 0
    for _ in range(400):  # a damaged chunk in a run: the same messages, or each alone
        a = rng.randrange(len(raws))
        run, ixs = list(raws[a : a + 5]), list(indexes[a : a + 5])
        k = rng.randrange(len(run))
        run[k] = _mutated(rng, run[k])
        if idx and rng.random() < 0.3:  # an index that misses a message or points astray
            ix = ixs[k]
            assert ix is not None
            ixs[k] = ix[1:] if rng.random() < 0.5 else ix + rng.choice([-1, 1, 9])
        answered += _same_as_each(run, ixs)
    assert answered  # some damage leaves the chunk plain (a byte inside a payload)


def _flip(data: bytes, chunk_no: int, at: float) -> bytes:
    """The file with one byte of its ``chunk_no``-th chunk's compressed data changed (counted
    from the end if negative)."""
    pos, found = 8, []
    while pos + 9 <= len(data) - 8:
        op, ln = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            found.append((pos, ln))
        pos += 9 + ln
    pos, ln = found[chunk_no]
    b = bytearray(data)
    b[pos + 9 + 40 + int(at * (ln - 48))] ^= 0x5A
    return bytes(b)


def _scan(path: Path) -> object:
    r = plan.index_scan(path, REQUESTS)
    return None if r is None else (sorted(r.present), r.pieces, r.message_counts, r.warnings)


@pytest.mark.parametrize("size", [512, 4096, 64 * 1024])
def test_proof_of_a_run_at_once_is_the_chunk_by_chunk_proof(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, size: int
) -> None:
    data = _file(size, True)
    files = [data] + [_flip(data, k, at) for k in (0, 1, -1) for at in (0.1, 0.6, 0.95)]
    got = []
    for i, d in enumerate(files):
        p = tmp_path / f"f{i}.mcap"
        p.write_bytes(d)
        got.append(_scan(p))

    def apart(*_a: object) -> None:
        raise plan._Apart

    monkeypatch.setattr(plan._Prover, "_prove_joined", apart)
    for i, want in enumerate(got):
        assert _scan(tmp_path / f"f{i}.mcap") == want, i
    assert got[0] is not None


def _read(path: Path) -> object:
    """The plan, and the values of its pieces read in file order as the block reader reads
    them (values, piece numbers, damage and unreadable warnings)."""
    found = plan.index_scan(path, REQUESTS) or plan.scan(path, REQUESTS)
    plan_seen = (sorted(found.present), found.pieces, found.message_counts, found.warnings)
    reader = PieceReader(path, REQUESTS, found)
    order = list(found.pieces)
    try:
        for i, piece in enumerate(order):
            reader.read(piece, ahead=order[i + 1 : i + 9])
        parts = reader.sync()
        warnings = (reader.damage_warnings, reader.unreadable_warnings)
    finally:
        reader.close()
    values = {
        key: [(lt.tolist(), v.tolist(), n.tolist()) for lt, v, n in got]
        for key, got in sorted(parts.items())
    }
    whole = reader_module.read_fields(path, REQUESTS)  # the whole-file read, runs at once too
    read = [(s.topic, s.path, s.log_time_ns.tolist(), s.values.tolist()) for s in whole.samples]
    whole_seen = (read, whole.message_counts, whole.warnings, whole.damaged)
    return plan_seen, values, warnings, whole_seen


@pytest.mark.parametrize("index", [True, False])
def test_chunks_read_at_once_as_one_by_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, index: bool
) -> None:
    """The scan (files without message indexes), the pieces' read and the whole-file read
    hand runs of plain chunks on at once: the same plan, values and warnings as chunk by
    chunk, on damaged files too."""
    data = _file(512, index)
    files = [data] + [_flip(data, k, at) for k in (0, 2, 5, -1) for at in (0.1, 0.5, 0.9)]
    got = []
    for i, d in enumerate(files):
        p = tmp_path / f"f{i}.mcap"
        p.write_bytes(d)
        got.append(_read(p))
    monkeypatch.setattr(reader_module, "locate_many", lambda *_a: None)
    monkeypatch.setattr(pieces_module, "locate_many", lambda *_a: None)
    for i, want in enumerate(got):
        assert _read(tmp_path / f"f{i}.mcap") == want, i
