"""The chunked MCAP reader against files written by the mcap package's own writer."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.writer import CompressionType, IndexType, Writer

from amtlog.errors import BadInput
from amtlog.io.mcap.reader import FieldRequest, McapData, read_fields
from amtlog.io.mcap.summary import read_summary

T0 = 1_700_000_000_000_000_000


def write_mcap(
    path: Path,
    topics: dict[str, list[tuple[int, Any]]],
    *,
    compression: CompressionType = CompressionType.ZSTD,
    chunk_size: int = 1024 * 1024,
    encodings: dict[str, str] | None = None,
    raw: bool = False,
    **kw: Any,
) -> Path:
    """topic -> [(log_time_ns, message)], written in log_time order across topics."""
    with path.open("wb") as f:
        w = Writer(f, compression=compression, chunk_size=chunk_size, **kw)
        w.start()
        sid = w.register_schema("msg", "jsonschema", b'{"type": "object"}')
        ids = {t: w.register_channel(t, (encodings or {}).get(t, "json"), sid) for t in topics}
        msgs = sorted(
            ((lt, i, t, m) for t, ms in topics.items() for i, (lt, m) in enumerate(ms)),
            key=lambda x: (x[0], x[2]),
        )
        for lt, _i, t, m in msgs:
            data = m if raw or isinstance(m, bytes) else json.dumps(m).encode()
            w.add_message(ids[t], lt, data, lt)
        w.finish()
    return path


def speeds(n: int, period_ns: int = 10_000_000, start: int = T0) -> list[tuple[int, Any]]:
    return [
        (start + i * period_ns, {"motor_speed": 1000.0 + i, "n": {"out": i * 0.5}})
        for i in range(n)
    ]


def one(data: McapData, topic: str, path: str) -> tuple[np.ndarray, np.ndarray]:
    (s,) = [s for s in data.samples if s.topic == topic and s.path == path]
    return s.log_time_ns, s.values


@pytest.mark.parametrize(
    "compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE]
)
@pytest.mark.parametrize("index", [IndexType.ALL, IndexType.NONE])
def test_round_trip(tmp_path: Path, compression: CompressionType, index: IndexType) -> None:
    p = write_mcap(
        tmp_path / "a.mcap",
        {"/s": speeds(3000), "/g": [(T0, {"gear": 1}), (T0 + 5 * 10**9, {"gear": 2})]},
        compression=compression,
        chunk_size=20_000,
        index_types=index,
    )
    data = read_fields(
        p, [FieldRequest("motor_speed"), FieldRequest("gear"), FieldRequest("n.out")]
    )
    lt, v = one(data, "/s", "motor_speed")
    np.testing.assert_array_equal(lt, T0 + np.arange(3000) * 10_000_000)
    np.testing.assert_array_equal(v, 1000.0 + np.arange(3000))
    _, out = one(data, "/s", "n.out")
    np.testing.assert_array_equal(out, np.arange(3000) * 0.5)
    _, g = one(data, "/g", "gear")
    np.testing.assert_array_equal(g, [1.0, 2.0])
    assert data.message_counts == {"/s": 3000, "/g": 2}
    assert data.warnings == ()
    assert not data.damaged


def test_unchunked_file(tmp_path: Path) -> None:
    p = write_mcap(tmp_path / "u.mcap", {"/s": speeds(50)}, use_chunking=False)
    _, v = one(read_fields(p, [FieldRequest("motor_speed")]), "/s", "motor_speed")
    assert v.size == 50


def test_topic_restriction(tmp_path: Path) -> None:
    p = write_mcap(tmp_path / "a.mcap", {"/a": speeds(10), "/b": speeds(20)})
    data = read_fields(p, [FieldRequest("motor_speed", topic="/b")])
    assert [(s.topic, s.values.size) for s in data.samples] == [("/b", 20)]


def test_pretty_printed_and_nan_payloads(tmp_path: Path) -> None:
    msgs: list[tuple[int, Any]] = [
        (T0, json.dumps({"motor_speed": 1.0}, indent=2).encode()),
        (T0 + 1, json.dumps({"motor_speed": float("nan")}).encode()),
        (T0 + 2, b'{"motor_speed": 3.0}'),
    ]
    p = write_mcap(tmp_path / "a.mcap", {"/s": msgs})
    lt, v = one(read_fields(p, [FieldRequest("motor_speed")]), "/s", "motor_speed")
    np.testing.assert_array_equal(v, [1.0, 3.0])  # NaN is "no value"
    np.testing.assert_array_equal(lt, [T0, T0 + 2])


def test_invalid_json_message_is_skipped_with_warning(tmp_path: Path) -> None:
    msgs: list[tuple[int, Any]] = [
        (T0, b'{"motor_speed": 1.0}'),
        (T0 + 1, b"{not json"),
        (T0 + 2, b'{"motor_speed": 3.0}'),
    ]
    p = write_mcap(tmp_path / "a.mcap", {"/s": msgs})
    data = read_fields(p, [FieldRequest("motor_speed")])
    np.testing.assert_array_equal(one(data, "/s", "motor_speed")[1], [1.0, 3.0])
    assert any("1 messages are not valid JSON" in w for w in data.warnings)


def test_non_json_topic_is_skipped_with_warning(tmp_path: Path) -> None:
    p = write_mcap(
        tmp_path / "a.mcap",
        {"/s": speeds(5), "/pb": [(T0, b"\x08\x01")]},
        encodings={"/pb": "protobuf"},
    )
    data = read_fields(p, [FieldRequest("motor_speed")])
    assert any("/pb" in w and "protobuf" in w for w in data.warnings)
    assert data.message_counts["/pb"] == 1


def test_out_of_order_log_times_are_sorted(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    with p.open("wb") as f:
        w = Writer(f)
        w.start()
        c = w.register_channel("/s", "json", w.register_schema("m", "jsonschema", b"{}"))
        for lt, v in ((T0 + 20, 2.0), (T0, 0.0), (T0 + 10, 1.0)):
            w.add_message(c, lt, json.dumps({"motor_speed": v}).encode(), lt)
        w.finish()
    (s,) = read_fields(p, [FieldRequest("motor_speed")]).samples
    np.testing.assert_array_equal(s.values, [0.0, 1.0, 2.0])
    assert s.out_of_order == 2


def test_summary(tmp_path: Path) -> None:
    p = write_mcap(
        tmp_path / "a.mcap", {"/s": speeds(500), "/g": [(T0, {"gear": 1})]}, chunk_size=5000
    )
    s = read_summary(p)
    assert s is not None
    assert s.message_counts == {"/s": 500, "/g": 1}
    assert s.message_count == 501
    assert s.chunk_count > 1
    assert s.compressions == ("zstd",)
    assert s.start_ns == T0


def test_truncated_file_keeps_complete_chunks(tmp_path: Path) -> None:
    full = write_mcap(tmp_path / "full.mcap", {"/s": speeds(5000)}, chunk_size=20_000)
    blob = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: len(blob) // 2])
    assert read_summary(cut) is None
    data = read_fields(cut, [FieldRequest("motor_speed")])
    assert data.damaged
    assert any("truncated" in w and str(cut) in w for w in data.warnings)
    _, v = one(data, "/s", "motor_speed")
    # what was kept is an exact prefix of the recording
    assert 0 < v.size < 5000
    np.testing.assert_array_equal(v, 1000.0 + np.arange(v.size))


def test_corrupt_chunk_is_skipped(tmp_path: Path) -> None:
    msgs = [(T0 + i, {"motor_speed": float(i), "tag": "x" * 40}) for i in range(600)]
    msgs[300] = (T0 + 300, {"motor_speed": 300.0, "tag": "CORRUPTME" + "x" * 31})
    p = write_mcap(
        tmp_path / "a.mcap", {"/s": msgs}, compression=CompressionType.NONE, chunk_size=4000
    )
    blob = bytearray(p.read_bytes())
    at = blob.index(b"CORRUPTME")
    blob[at] = ord("D")
    p.write_bytes(bytes(blob))
    data = read_fields(p, [FieldRequest("motor_speed")])
    assert any("CRC" in w for w in data.warnings)
    _, v = one(data, "/s", "motor_speed")
    assert 300.0 not in v
    assert 0.0 in v and 599.0 in v


def test_not_mcap(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    p.write_text("time,gear\n0,1\n")
    with pytest.raises(BadInput, match=r"x\.mcap: not an MCAP file"):
        read_fields(p, [FieldRequest("gear")])


def test_damaged_before_first_chunk(tmp_path: Path) -> None:
    full = write_mcap(tmp_path / "full.mcap", {"/s": speeds(100)})
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:200])
    with pytest.raises(BadInput, match=r"cut\.mcap: damaged before its first complete chunk"):
        read_fields(cut, [FieldRequest("motor_speed")])


def test_many_small_batches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import amtlog.io.mcap.chunks as chunks  # loose messages are batched at its size
    import amtlog.io.mcap.reader as reader  # the parser's batch is flushed at its size

    monkeypatch.setattr(chunks, "BATCH_BYTES", 500)
    monkeypatch.setattr(reader, "BATCH_BYTES", 500)
    p = write_mcap(
        tmp_path / "a.mcap", {"/s": speeds(2000), "/t": speeds(700, start=T0 + 3)}, chunk_size=3000
    )
    data = read_fields(p, [FieldRequest("motor_speed")])
    np.testing.assert_array_equal(one(data, "/s", "motor_speed")[1], 1000.0 + np.arange(2000))
    np.testing.assert_array_equal(one(data, "/t", "motor_speed")[1], 1000.0 + np.arange(700))


def _redeclared(path: Path) -> Path:
    """Channel 1 on /s declared ``cbor`` with three messages, then declared again as JSON
    (same id, same topic) with three more: a chunk per message, no summary, no CRCs."""
    import io
    import struct

    buf = io.BytesIO()
    w = Writer(
        buf,
        chunk_size=1,
        compression=CompressionType.NONE,
        index_types=IndexType.NONE,
        repeat_channels=False,
        repeat_schemas=False,
        use_statistics=False,
        use_summary_offsets=False,
        enable_crcs=False,
    )
    w.start()
    first = w.register_channel("/s", "cbor", 0)
    for i in range(3):
        w.add_message(first, T0 + i, json.dumps({"motor_speed": float(i)}).encode(), T0 + i)
    again = w.register_channel("/s", "json", 0)
    for i in range(3, 6):
        w.add_message(again, T0 + i, json.dumps({"motor_speed": float(i)}).encode(), T0 + i)
    w.finish()
    data = bytearray(buf.getvalue())

    def same_id(start: int, end: int) -> None:
        """The second channel record and its messages get the first one's id."""
        pos = start
        while pos + 9 <= end:
            op, ln = struct.unpack_from("<BQ", data, pos)
            if op == 0x06:  # a chunk: its records start after the compression and length
                (clen,) = struct.unpack_from("<I", data, pos + 9 + 28)
                body = pos + 9 + 32 + clen + 8
                same_id(body, pos + 9 + ln)
            elif op in (0x04, 0x05) and struct.unpack_from("<H", data, pos + 9)[0] == again:
                struct.pack_into("<H", data, pos + 9, first)
            pos += 9 + ln

    same_id(8, len(data) - 8)
    path.write_bytes(bytes(data))
    return path


def test_a_channel_declared_again_is_read_as_it_is_declared_now(tmp_path: Path) -> None:
    from amtlog.io.mcap import decoded
    from amtlog.io.mcap.plan import scan

    p = _redeclared(tmp_path / "again.mcap")
    skipped = f"{p}: topic /s skipped: message encoding 'cbor' is not json"
    for read in (read_fields, decoded.read_fields):
        data = read(p, [FieldRequest("motor_speed")])
        lt, v = one(data, "/s", "motor_speed")
        np.testing.assert_array_equal(v, [3.0, 4.0, 5.0])
        np.testing.assert_array_equal(lt, T0 + np.arange(3, 6))
        assert data.message_counts == {"/s": 6}
        assert data.warnings == (skipped,)
        assert [(c.id, c.message_encoding) for c in data.channels.values()] == [(1, "json")]
    found = scan(p, [FieldRequest("motor_speed")])
    assert found.present == {("/s", "motor_speed")}
    assert found.warnings == (skipped,)
